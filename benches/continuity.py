"""The "tip" extraction's pull towards the previous time step (0 by default), weight by weight, across the family.

    python benches/continuity.py [--weights 0,0.03,0.1,0.3,1] [--modules 2,3,4] [--members sim-03,sim-09]
                                 [--jobs 2]

For every simulated member of the shipped family and its tracker-like
variant (32 reaches), every robot of ``--modules`` two-, three- or
four-module STIFF-FLOPs (5 cm modules) and every weight
(``octoskill.transfer(..., continuity=...)``, 0: no pull), it transfers the
smoothed demonstration with every other default and prints, per robot and
weight, the median and the worst member of (errors in % of the arm length):

* the policy before refinement (``Transfer.initial_tip_error_pct``), what
  refinement must remove and what the weight was chosen by;
* E of the extracted motion itself (``Transfer.extraction_error_pct``): the
  robot between time steps where a rollout puts it;
* the tip's distance from the arm's at the time steps where the robot
  reaches it without the pull (the pull must leave it there);
* the shape (``Transfer.shape_error_pct``): the mean distance of the
  module ends (the tip left out) from the arm's points at the module
  boundaries, which the extraction otherwise keeps close;
* the paper's policy (EM, K = 3 components) before refinement;
* the transfer's seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import octoskill as o
from joblib import Parallel, delayed
from members import select, simulated
from octoskill.defaults import ROBOT_MODEL
from octoskill.extraction import extract_modules


def row(name, demo, n_modules, weight):
    chain = o.decompose(o.smooth(demo))
    t0 = time.perf_counter()
    tr = o.transfer(chain, o.StiffFlop(n_modules=n_modules), continuity=weight, random_state=0)
    seconds = time.perf_counter() - t0
    at_steps = np.linalg.norm(tr.robot.tip(tr.params) - tr.octopus_tips, axis=1)
    free = tr.params if weight == 0 else extract_modules(tr.octopus, n_modules, "tip", tr.robot)
    reached = np.linalg.norm(tr.robot.tip(free) - tr.octopus_tips, axis=1) < 1e-6 * tr.octopus.arm_length
    paper = o.transfer(chain, o.StiffFlop(n_modules=n_modules), continuity=weight, random_state=0,
                       policy_model=o.SurfaceDSGMR(**{**ROBOT_MODEL, "n_components": 3, "layout": "em"}))
    length = tr.octopus.arm_length
    return dict(member=name, modules=n_modules, weight=weight, before=tr.initial_tip_error_pct,
                extracted=tr.extraction_error_pct, seconds=seconds,
                at_steps=100 * float(at_steps[reached].max(initial=0.0)) / length,
                shape=tr.shape_error_pct, paper=paper.initial_tip_error_pct)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default="0,0.03,0.1,0.3,1", help="comma-separated weights (default 0,0.03,0.1,0.3,1)")
    ap.add_argument("--modules", default="2,3,4", help="comma-separated numbers of modules (default 2,3,4)")
    ap.add_argument("--members", help="comma-separated names (e.g. sim-03,sim-09 tracked); default: all 32")
    ap.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    modules = [int(m) for m in args.modules.split(",")]
    todo = [(n, d, m, w) for m in modules for w in weights
            for n, d, _ in select(simulated(), set(args.members.split(",")) if args.members else None)]
    rows = Parallel(n_jobs=args.jobs)(delayed(row)(*t) for t in todo)
    print(f"{len(rows) // (len(weights) * len(modules))} members; median / worst, % of the arm length\n")
    print("| modules | weight | policy before | extracted motion | tip at reached steps | module ends off the arm "
          "| paper's policy (EM, K = 3) before | transfer (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for m in modules:
        for w in weights:
            g = [r for r in rows if r["modules"] == m and r["weight"] == w]
            cells = [f"{np.median([r[k] for r in g]):.3g} / {max(r[k] for r in g):.3g}"
                     for k in ("before", "extracted", "at_steps", "shape", "paper", "seconds")]
            print(f"| {m} | {w:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
