"""The three refinement methods tuned with the same budget, on the same reaches.

    python benches/refinement_tuning.py [--runs 30] [--members sim-02,sim-05,...] [--policy default|em]
                                        [--methods rwr,power,cmaes] [--scale lengths] [--mount fixed]
                                        [--robot-model '{"n_components": 16}']

Each method gets six settings of its own exploration (the same number for
each); every setting runs the paper's experiment (``--runs`` independent
runs of 20 initial rollouts and 40 iterations) on the same transferred
policies: ``synthetic_reach`` seeds 0 and 1, four simulated reaches of the
shipped family whose targets the robot reaches and four whose targets it
cannot all reach. Printed: the final tip error (mean +- std over the runs,
% of arm length) per setting and reach, and each method's best setting by
the median over the reaches of the mean final error above the reach's
floor (``RefinementProblem.reach_floor_pct``, 0 where the robot reaches
every target).

``--policy default`` tunes the default robot policy (cells on a grid,
refined in what they output); ``--policy em`` the paper's kind, K = 6
components by EM refined in their centres and covariances, where each
setting is tried with the eigencomponents explored on the data's scale and
on their own component's (``RefinementProblem.exploration_scale``): twelve
settings per method.

What each method sees: RWR (the paper's) regresses the policy on the
9-number outcome of every rollout (the robot's tips at t = 0.2, 0.5, 1) and
conditions on the goals; PoWER and CMA-ES see only the scalar reward (or
the error) of each rollout.

``--scale`` is the transfer's (``auto``, the default, ``lengths`` or a
number), ``--mount`` its mount (``auto``, the default, or ``fixed``). The
defaults were chosen with ``--scale lengths``, the base fixed (``--mount
fixed``) and a grid of 16 cells in t (``--robot-model '{"n_components":
16}'``), the transfer's then: at ``auto`` the robot reaches the targets of
sim-00, 04, 10 and 12 too, and with its base turned those of sim-03, 07,
08 and 13.
``--robot-model`` changes settings of the default policy's model
(``octoskill.defaults.ROBOT_MODEL``, as JSON).
"""

from __future__ import annotations

import argparse

import numpy as np
import octoskill as o
import octoskill.datasets as ds
from octoskill.defaults import EIGEN_SCALES, ROBOT_MODEL
from transfer_options import add_transfer_options, robot_model_settings

SIGMAS = {
    "rwr": [dict(sigma_init=a, sigma0=b) for a in (0.02, 0.05) for b in (0.005, 0.01, 0.02)],
    "power": [dict(sigma_init=a, sigma0=b) for a in (0.02, 0.05) for b in (0.005, 0.01, 0.02)],
    "cmaes": [dict(sigma_init=a) for a in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)],
}

#: Simulated reaches whose three targets the two-module robot reaches exactly
#: (benches/family.py, "robot floor" 0), and four it cannot at the length
#: scale (floor 0.46-2.3 %).
REACHABLE = ("sim-02", "sim-05", "sim-11", "sim-14")
BEYOND = ("sim-00", "sim-04", "sim-10", "sim-12")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--members", default=",".join(REACHABLE + BEYOND))
    ap.add_argument("--policy", choices=("default", "em"), default="default")
    ap.add_argument("--methods", default="rwr,power,cmaes", help="the methods to tune (default: all three)")
    add_transfer_options(ap)
    args = ap.parse_args()
    if args.robot_model and args.policy == "em":
        ap.error("--robot-model changes the default policy; --policy em is its own")
    named = {d.name: d for d in ds.reaches()}
    recs = [(f"synthetic {s}", o.synthetic_reach(seed=s)) for s in (0, 1)]
    recs += [(n, named[n]) for n in args.members.split(",") if n]
    model = (o.SurfaceDSGMR(n_components=6, layout="em", kp=400.0) if args.policy == "em"
             else o.SurfaceDSGMR(**{**ROBOT_MODEL, **robot_model_settings(args)}))
    grids = ({m: [dict(eigen_scale=e, **g) for e in EIGEN_SCALES for g in grid] for m, grid in SIGMAS.items()}
             if args.policy == "em" else SIGMAS)
    problems = [(name, o.transfer(o.decompose(o.smooth(d)), policy_model=model, scale=args.scale,
                                  mount=args.mount, random_state=0).problem)
                for name, d in recs]
    floors = [p.reach_floor_pct() for _, p in problems]
    best = {}
    for method, grid in grids.items():
        if method not in args.methods.split(","):
            continue
        print(f"\n### {method}\n\n| setting | " + " | ".join(n for n, _ in problems) + " | median above the floor |")
        print("|---" * (len(problems) + 2) + "|")
        print("| floor | " + " | ".join(f"{f:.3g}" for f in floors) + " | |")
        scores = []
        for setting in grid:
            cells, above = [], []
            for (_, prob), floor in zip(problems, floors):
                e = o.run_experiment(prob, n_runs=args.runs, methods=(method,), random_state=0,
                                     **setting).errors(method)[:, -1]
                cells.append(f"{e.mean():.3g} +- {e.std():.2g}")
                above.append(e.mean() - floor)
            scores.append((float(np.median(above)), setting))
            label = ", ".join(f"{k} {v}" for k, v in setting.items())
            print(f"| {label} | " + " | ".join(cells) + f" | {np.median(above):.3g} |", flush=True)
        best[method] = min(scores, key=lambda s: s[0])
    print("\nbest setting per method (median over the reaches of the mean final tip error above the floor, %):")
    for method, (score, setting) in best.items():
        print(f"  {method}: {setting} -> {score:.3g}")


if __name__ == "__main__":
    main()
