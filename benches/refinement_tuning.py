"""The three refinement methods tuned with the same budget, on the same reaches.

    python benches/refinement_tuning.py [--runs 30] [--members sim-02,sim-05,...]

Each method gets twelve settings of its own exploration (the same number
for each): six spreads, each with the policy's eigencomponents explored on
the data's scale or on their own component's
(``RefinementProblem.exploration_scale``); every setting runs the paper's experiment (``--runs`` independent
runs of 20 initial rollouts and 40 iterations) on the same transferred
policies: ``synthetic_reach`` seeds 0 and 1 and simulated reaches of the
shipped family whose targets the robot can reach. Printed: the final tip
error (mean +- std over the runs, % of arm length) per setting and reach,
and each method's best setting by the median over the reaches.

What each method sees: RWR (the paper's) regresses the policy on the
9-number outcome of every rollout (the robot's tips at t = 0.2, 0.5, 1) and
conditions on the octopus's tips; PoWER and CMA-ES see only the scalar
reward (or the error) of each rollout.
"""

from __future__ import annotations

import argparse

import numpy as np
import octoskill as o
import octoskill.datasets as ds
from octoskill.defaults import EIGEN_SCALES

SIGMAS = {
    "rwr": [dict(sigma_init=a, sigma0=b) for a in (0.02, 0.05, 0.1) for b in (0.005, 0.01)],
    "power": [dict(sigma_init=a, sigma0=b) for a in (0.02, 0.05, 0.1) for b in (0.005, 0.01)],
    "cmaes": [dict(sigma_init=a) for a in (0.01, 0.02, 0.05, 0.1, 0.2, 0.4)],
}
#: Every method's six exploration settings, with its eigencomponents on either scale.
GRIDS = {m: [dict(eigen_scale=e, **g) for e in EIGEN_SCALES for g in grid] for m, grid in SIGMAS.items()}

#: Simulated reaches whose three targets the two-module robot reaches exactly
#: (benches/family.py, "robot floor" 0).
REACHABLE = ("sim-02", "sim-05", "sim-11", "sim-14")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--members", default=",".join(REACHABLE))
    args = ap.parse_args()
    named = {d.name: d for d in ds.reaches()}
    recs = [(f"synthetic {s}", o.synthetic_reach(seed=s)) for s in (0, 1)]
    recs += [(n, named[n]) for n in args.members.split(",") if n]
    problems = [(name, o.transfer(o.decompose(o.smooth(d)), random_state=0).problem) for name, d in recs]
    best = {}
    for method, grid in GRIDS.items():
        print(f"\n### {method}\n\n| setting | " + " | ".join(n for n, _ in problems) + " | median |")
        print("|---" * (len(problems) + 2) + "|")
        scores = []
        for setting in grid:
            cells, means = [], []
            for _, prob in problems:
                e = o.run_experiment(prob, n_runs=args.runs, methods=(method,), random_state=0,
                                     **setting).errors(method)[:, -1]
                cells.append(f"{e.mean():.3g} +- {e.std():.2g}")
                means.append(e.mean())
            scores.append((float(np.median(means)), setting))
            label = ", ".join(f"{k} {v}" for k, v in setting.items())
            print(f"| {label} | " + " | ".join(cells) + f" | {np.median(means):.3g} |", flush=True)
        best[method] = min(scores, key=lambda s: s[0])
    print("\nbest setting per method (median over the reaches of the mean final tip error, %):")
    for method, (score, setting) in best.items():
        print(f"  {method}: {setting} -> {score:.3g}")


if __name__ == "__main__":
    main()
