"""Reaching targets never shown: leave-one-out over the interior of the shipped target family.

    python benches/generalisation.py [--family shipped|validation] [--tracked] [--robot] [--runs N]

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
both in % of the held-out arm's length; the model's K and fit time, and
its end-tip error on the reaches it was fitted on (median; train_tip_pct). With
``--robot``, also the robot's tip error E for the held-out target before and
after 40 iterations of RWR (mean of ``--runs`` runs), and after RWR its tip
at t = 1 against the target alone; the refinement goal
being the generalised octopus motion's tips at t = 0.2 and 0.5 and the
target itself at t = 1, and the floor no policy can beat (the closest the
robot's limits let its tip come to those goals), and the transfer's scale
over the one that centres the module lengths (robot_scale_ratio).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import octoskill as o
import octoskill.datasets as ds
from octoskill.generalisation import leave_one_out

#: ``--family validation``: another arm (shorter, stiffer, tapering more,
#: curling less, elongating less, more out of plane) reaching toward another
#: 4 x 4 grid of bending plane (degrees) x reach extent, its targets closer
#: together (23-30 mm): simulated here (PyElastica, about 30 s), never used
#: to choose a default.
VALIDATION_ARM = dict(arm_length=0.16, taper=0.3, youngs_modulus=1.5e5, curl=3.0, bend_onset=0.2,
                      elongation=0.2, out_of_plane=0.12)
VALIDATION_PLANES = (-50.0, -20.0, 10.0, 40.0)
VALIDATION_EXTENTS = (0.5, 0.64, 0.78, 0.92)
VALIDATION_SEED = 300


def validation_family(tracked=False) -> ds.TargetFamily:
    import octoskill.simulate as sim
    from octoskill.datasets._families import TARGET_ARM

    grid = [(math.radians(p), e) for e in VALIDATION_EXTENTS for p in VALIDATION_PLANES]
    demos = [sim.reach(VALIDATION_SEED, name=f"validation-{i:02d}",
                       **{**TARGET_ARM, **VALIDATION_ARM, "plane": p, "reach_extent": e})
             for i, (p, e) in enumerate(grid)]
    targets = np.stack([d.frames[-1][-1] for d in demos]) @ sim.BASE_ROTATION    # last tip, base frame
    if tracked:
        demos = [ds.track(d, 3000 + i) for i, d in enumerate(demos)]
    return ds.TargetFamily(demos=demos, base_rotation=sim.BASE_ROTATION.copy(), targets=targets, grid=np.array(grid))


COLUMNS = ["model_tip_pct", "model_rms_pct", "nearest_tip_pct", "nearest_rms_pct", "blend_tip_pct",
           "blend_rms_pct", "train_tip_pct"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", choices=("shipped", "validation"), default="shipped",
                    help="datasets.target_family(), or a second family simulated here (needs PyElastica)")
    ap.add_argument("--tracked", action="store_true", help="the tracker-like variants of the family")
    ap.add_argument("--robot", action="store_true", help="also transfer to the robot and refine")
    ap.add_argument("--runs", type=int, default=30, help="refinement runs per member (default 30)")
    ap.add_argument("--context-degree", type=int, default=None,
                    help="DSGMR(context_degree=...) instead of the default")
    ap.add_argument("--context-kernel", default=None, metavar="H|none",
                    help="DSGMR(context_kernel=H) (metres), or none, instead of the default")
    args = ap.parse_args()

    fam = (ds.target_family if args.family == "shipped" else validation_family)(tracked=args.tracked)
    chains = [o.decompose(o.smooth(d), base_rotation=fam.base_rotation) for d in fam.demos]
    rows = []
    settings = {} if args.context_degree is None else dict(context_degree=args.context_degree)
    if args.context_kernel is not None:
        settings["context_kernel"] = None if args.context_kernel == "none" else float(args.context_kernel)
    for h in leave_one_out(chains, fam.interior, model=o.DSGMR(**settings)):
        row = {k: getattr(h, k) for k in COLUMNS}
        row.update(member=fam.demos[h.index].name, K=h.n_components, fit_s=h.fit_seconds)
        if args.robot:
            tr = o.transfer(h.model, context=h.target, random_state=0)
            exp = o.run_experiment(tr.problem, n_runs=args.runs, methods=("rwr",), random_state=0)
            row["robot_scale_ratio"] = tr.scale / tr.length_scale
            row["robot_floor"] = tr.problem.reach_floor_pct()
            row["robot_before"] = tr.initial_tip_error_pct
            row["robot_rwr"] = float(exp.errors("rwr")[:, -1].mean())
            # The tip at t = 1 alone, against the target asked for.
            p = tr.problem
            row["robot_rwr_end"] = float(np.mean([100 * np.linalg.norm(r.tips[-1] - p.targets[-1]) / p.arm_length
                                                  for r in exp.runs["rwr"]]))
        rows.append(row)
        print(row, flush=True)

    cols = COLUMNS + (["robot_scale_ratio", "robot_floor", "robot_before", "robot_rwr", "robot_rwr_end"]
                      if args.robot else [])
    print("\n| member | K | fit (s) | " + " | ".join(cols) + " |")
    print("|---" * (3 + len(cols)) + "|")
    for r in rows:
        print(f"| {r['member']} | {r['K']} | {r['fit_s']:.1f} | " + " | ".join(f"{r[c]:.2f}" for c in cols) + " |")
    for label, f in (("median", np.median), ("worst", np.max)):
        print(f"| {label} | | | " + " | ".join(f"{f([r[c] for r in rows]):.2f}" for c in cols) + " |")


if __name__ == "__main__":
    main()
