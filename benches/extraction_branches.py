"""The robot's configurations the "tip" extraction chooses among, time step by time step, for one member.

    python benches/extraction_branches.py [--member sim-09] [--modules 3] [--steps 6-13] [--starts 60]

The "tip" extraction (``octoskill.extraction.extract_modules``) takes, per
time step, the configuration within the limits whose tip is closest to
the arm's and, among those, whose module ends are closest to the arm's
points at the module boundaries, by bounded least squares from the
previous step's solution and from the chord's. Where the extracted motion
jumps between two time steps, the question is whether another choice, one
that stays near the previous step's configuration, would have reached the
arm's tip as well. This bench answers it by brute force: for every time
step in ``--steps`` it runs the same least squares from ``--starts``
random configurations within the limits (seeded) and prints every
distinct local solution (distinct: more than 1e-3 apart in (u, v, e)),
best first, with

* its tip's distance from the arm's (% of the arm length);
* the mean distance of its module ends from the arm's points at the
  module boundaries (the shape, %);
* its distance in (u, v, e) from the configuration the extraction chose at
  the step before (``Transfer.params``), and from the nearest of all the
  step before's solutions;

and marks the extraction's own choice. A jump no choice avoids shows as a
step where every solution that reaches the tip is far from all of the
step before's.
"""

from __future__ import annotations

import argparse

import numpy as np
import octoskill as o
from members import select, simulated
from octoskill.extraction import _fit_configuration, module_ends, to_uve


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--member", default="sim-09", help="a member's name (default sim-09)")
    ap.add_argument("--modules", type=int, default=3, help="modules of the robot (default 3)")
    ap.add_argument("--steps", default="6-13", help="first-last time step (default 6-13)")
    ap.add_argument("--starts", type=int, default=60, help="random starts per time step (default 60)")
    args = ap.parse_args()
    found = select(simulated(), {args.member})
    if len(found) == 0:
        raise SystemExit(f"no member named {args.member!r}")
    name, demo, _ = found[0]
    tr = o.transfer(o.decompose(o.smooth(demo)), o.StiffFlop(n_modules=args.modules), random_state=0)
    robot, arm, l0 = tr.robot, tr.octopus, tr.robot.module_length
    length = arm.arm_length
    pts = arm.base_positions()
    ends = module_ends(arm.n_links, args.modules)[:-1]
    chosen = to_uve(tr.params, l0).reshape(arm.n_t, -1)
    lo, hi = robot.bounds()
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    rng = np.random.default_rng(0)
    first, last = (int(k) for k in args.steps.split("-"))
    t = np.linspace(0.0, 1.0, arm.n_t)
    print(f"{name}, {args.modules} modules; distances in % of the arm length\n")
    print("| step | t | tip | module ends off the arm | (u, v, e) from the step before's choice "
          "| from its nearest solution | chosen |")
    print("|---|---|---|---|---|---|---|")
    before = []
    for j in range(first, last + 1):
        sols = []
        for x in [tr.params[j].ravel()] + list(rng.uniform(lo, hi, size=(args.starts, lo.size))):
            q = _fit_configuration(robot, np.clip(x, lo + 1e-9, hi - 1e-9), pts[j, -1], pts[j, ends]).x
            uve = to_uve(q.reshape(args.modules, 3), l0).ravel()
            if not any(np.linalg.norm(uve - s[0]) < 1e-3 for s in sols):
                frames = robot.module_frames(q.reshape(args.modules, 3))[:, :3, 3]
                sols.append((uve, np.linalg.norm(frames[-1] - pts[j, -1]),
                             np.linalg.norm(frames[:-1] - pts[j, ends], axis=1).mean()))
        sols.sort(key=lambda s: (s[1], s[2]))
        for uve, tip, shape in sols:
            jump = np.linalg.norm(uve - chosen[j - 1]) if j > 0 else 0.0
            nearest = min((np.linalg.norm(uve - b[0]) for b in before), default=float("nan"))
            mark = "yes" if np.linalg.norm(uve - chosen[j]) < 1e-3 else ""
            print(f"| {j} | {t[j]:.3f} | {100 * tip / length:.3g} | {100 * shape / length:.3g} | {jump:.3g} "
                  f"| {nearest:.3g} | {mark} |")
        before = sols


if __name__ == "__main__":
    main()
