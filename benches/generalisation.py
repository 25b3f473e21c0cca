"""Reaching targets never shown: leave-one-out over the interior of the shipped target family.

    python benches/generalisation.py [--tracked] [--robot] [--runs N]

For each interior member of ``octoskill.datasets.target_family()`` (one arm,
16 reaches toward a 4 x 4 grid of targets), a DS-GMR model with the reach
target as context (``DSGMR().fit(chains, context="target")``, every setting
at its default) is fitted on the other 15 and reproduces the motion for the
held-out member's target; it is compared with the held-out (smoothed)
demonstration. Two baselines get the same information (the 15 other
demonstrations and their targets) and are computed in the same run:

* nearest: the demonstration whose target is nearest to the held-out one;
* blend: a barycentric blend, in point space, of the demonstrations of the
  three nearest targets, with weights summing to one that put the blended
  target closest to the held-out one.

Printed per member, then the median and the worst: the tip at the end
against the held-out target, and the RMS 3-D error of the whole motion,
both in % of the held-out arm's length; the model's K and fit time. With
``--robot``, also the robot's tip error for the held-out target before and
after 40 iterations of RWR (mean of ``--runs`` runs), the refinement goal
being the generalised octopus motion's tips at t = 0.2 and 0.5 and the
target itself at t = 1.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import octoskill as o
import octoskill.datasets as ds


def blend_weights(targets, target):
    """Weights summing to one of the rows of ``targets`` (3, 3) whose blend is closest to ``target``."""
    d = targets[1:] - targets[0]
    w, *_ = np.linalg.lstsq(d.T, target - targets[0], rcond=None)
    return np.concatenate([[1.0 - w.sum()], w])


def pct(a, b, length):
    e = np.linalg.norm(a - b, axis=-1)
    return 100 * np.sqrt((e**2).mean()) / length


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tracked", action="store_true", help="the tracker-like variants of the family")
    ap.add_argument("--robot", action="store_true", help="also transfer to the robot and refine")
    ap.add_argument("--runs", type=int, default=30, help="refinement runs per member (default 30)")
    args = ap.parse_args()

    fam = ds.target_family(tracked=args.tracked)
    chains = [o.decompose(o.smooth(d), base_rotation=fam.base_rotation) for d in fam.demos]
    targets = np.stack([o.reach_target(c) for c in chains])
    rows = []
    for i in fam.interior:
        train = [k for k in range(len(chains)) if k != i]
        held, target = chains[i], targets[i]
        length = held.arm_length
        t0 = time.perf_counter()
        model = o.DSGMR().fit([chains[k] for k in train], context=targets[train])
        fit_s = time.perf_counter() - t0
        rep = model.reproduce(context=target)
        truth = held.positions()
        row = dict(member=fam.demos[i].name, K=model.n_components_, fit_s=fit_s)
        row["model_tip"] = 100 * np.linalg.norm(o.reach_target(rep) - target) / length
        row["model_rms"] = pct(rep.positions(), truth, length)
        dist = np.linalg.norm(targets[train] - target, axis=1)
        near = [train[k] for k in np.argsort(dist)[:3]]
        pts = chains[near[0]].positions()
        row["nearest_tip"] = 100 * np.linalg.norm(targets[near[0]] - target) / length
        row["nearest_rms"] = pct(pts, truth, length)
        w = blend_weights(targets[near], target)
        blend = sum(wk * chains[k].positions() for wk, k in zip(w, near))
        end = blend[-1, -1] @ held.base_rotation
        row["blend_tip"] = 100 * np.linalg.norm(end - target) / length
        row["blend_rms"] = pct(blend, truth, length)
        if args.robot:
            tr = o.transfer(model, context=target, random_state=0)
            exp = o.run_experiment(tr.problem, n_runs=args.runs, methods=("rwr",), random_state=0)
            row["robot_before"] = tr.initial_tip_error_pct
            row["robot_rwr"] = float(exp.errors("rwr")[:, -1].mean())
        rows.append(row)
        print(row, flush=True)

    cols = ["model_tip", "model_rms", "nearest_tip", "nearest_rms", "blend_tip", "blend_rms"]
    cols += ["robot_before", "robot_rwr"] if args.robot else []
    print("\n| member | K | fit (s) | " + " | ".join(cols) + " |")
    print("|---" * (3 + len(cols)) + "|")
    for r in rows:
        print(f"| {r['member']} | {r['K']} | {r['fit_s']:.1f} | " + " | ".join(f"{r[c]:.2f}" for c in cols) + " |")
    for label, f in (("median", np.median), ("worst", np.max)):
        print(f"| {label} | | | " + " | ".join(f"{f([r[c] for r in rows]):.2f}" for c in cols) + " |")


if __name__ == "__main__":
    main()
