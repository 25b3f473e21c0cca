"""The robot policy's model: how many components, and where, before and after refinement.

    python benches/robot_policy.py [--runs 30]

On the reaches whose targets the two-module robot can reach (the synthetic
reach, seeds 0 and 1, and the simulated sim-02, 05, 11, 14 and 15), the
transfer is run with robot models of K = 3 (the paper's), 6 and 12
components by EM (refinement changes their centres and the first
eigencomponents of their covariances), and with grids of one cell per
module in s and 8, 16, 24 and 32 in t, or as many as ``n_components="auto"``
chooses per reach (the default; refinement changes what the cells output;
and, for comparison, the 16-cell grid refined in everything, as EM
components are); printed: the number of policy entries refined, the
transferred policy's tip error before refinement and the mean final tip
error of ``--runs`` runs of RWR (40 iterations), per reach, then the median
and the worst (%).
"""

from __future__ import annotations

import argparse

import numpy as np
import octoskill as o
import octoskill.datasets as ds
from octoskill.defaults import ROBOT_MODEL

MODELS = {
    "EM, K = 3": dict(n_components=3, layout="em"),
    "EM, K = 6": dict(n_components=6, layout="em"),
    "EM, K = 12": dict(n_components=12, layout="em"),
    "grid, 2 x 8": dict(n_components=8),
    "grid, 2 x 16": dict(n_components=16),
    "grid, 2 x 24": dict(n_components=24),
    "grid, 2 x 32": dict(n_components=32),
    "grid, 2 x auto (default)": dict(n_components="auto"),
    "grid, 2 x 16, refined in everything": dict(n_components=16, refine_all=True),
}
REACHABLE = ("sim-02", "sim-05", "sim-11", "sim-14", "sim-15")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30)
    args = ap.parse_args()
    named = {d.name: d for d in ds.reaches()}
    recs = [(f"synthetic {s}", o.synthetic_reach(seed=s)) for s in (0, 1)] + [(n, named[n]) for n in REACHABLE]
    chains = [(name, o.decompose(o.smooth(d))) for name, d in recs]
    print("| robot model | entries refined | " + " | ".join(n for n, _ in chains) + " | median | worst |")
    print("|---" * (len(chains) + 4) + "|")
    for label, kw in MODELS.items():
        cells, before, after, refined = [], [], [], []
        settings = dict(kw)
        refine_all = settings.pop("refine_all", False)
        for _, chain in chains:
            tr = o.transfer(chain, policy_model=o.SurfaceDSGMR(**{**ROBOT_MODEL, **settings}), random_state=0)
            # The grid's cells moved and reshaped too, as EM components are.
            problem = tr.problem._replace(refined=None) if refine_all else tr.problem
            e = o.run_experiment(problem, n_runs=args.runs, methods=("rwr",), random_state=0).errors("rwr")
            refined.append(int(problem.refined.sum()))
            before.append(tr.initial_tip_error_pct)
            after.append(float(e[:, -1].mean()))
            cells.append(f"{before[-1]:.2f} -> {after[-1]:.3g}")
        n = f"{min(refined)}" if min(refined) == max(refined) else f"{min(refined)}-{max(refined)}"
        print(f"| {label} | {n} | " + " | ".join(cells)
              + f" | {np.median(before):.2f} -> {np.median(after):.3g} | {max(before):.2f} -> {max(after):.3g} |",
              flush=True)


if __name__ == "__main__":
    main()
