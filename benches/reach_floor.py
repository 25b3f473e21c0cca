"""The least floor of E over every scale and every tilt of the robot's base, by exhaustive search, per member.

    python benches/reach_floor.py [--modules 2] [--samples 2000000] [--members sim-09,sim-03] [--jobs 2]

Where the arm's tips at t = 0.2, 0.5 and 1 are out of the robot's reach, no
policy can bring E below a floor (``RefinementProblem.reach_floor_pct``).
:func:`octoskill.transfer` chooses the arm's scale on the robot and, where
no scale reaches every target, the least tilt of the robot's base, by
local searches from a few starts. This bench checks those choices against
a search that leaves nothing out:

* The robot's workspace is sampled: ``--samples`` configurations within
  the limits (every parameter uniform, or at one of its bounds with
  probability 1/4 each, since the edge of the workspace is where the
  limits bind). The workspace is symmetric about the base axis (the first
  module's bending direction is free), so a target's distance from it is
  its distance, in the plane through the axis, from the samples' (rho, z).
* For every arm scale (81, log-spaced over 0.3-3 times the robot's
  length at rest) and every direction of the base axis (2000, evenly over
  the whole sphere, about 4.5 degrees apart; a turn about the axis changes
  nothing), E's floor is the mean distance of the three targets from the
  workspace, in % of the arm length. The grid's eight least cells are
  then polished by Nelder-Mead.
* The search is repeated with a quarter of the samples: the two floors
  differ by what the sampling leaves unresolved. Sampled distances are
  never below the true ones (the samples are reachable), so the exhaustive
  floor is an upper bound on the true least floor, to within that
  resolution.

It prints per member the transfer's floor (defaults: ``scale="auto"``,
``mount="auto"``), the exhaustive least floor (all samples, a quarter),
and the scale (relative to the transfer's) and tilt at which it is found.
A transfer floor well above the exhaustive one would mean the transfer's
search misses a better scale or tilt; an exhaustive floor above zero means
no scale and no tilt brings every target within the robot's reach.
"""

from __future__ import annotations

import argparse

import numpy as np
import octoskill as o
from joblib import Parallel, delayed
from members import select, simulated
from octoskill.robot_transfer import _at_eval_times
from scipy.optimize import minimize
from scipy.spatial import cKDTree


def workspace(robot: o.StiffFlop, n: int, seed: int = 0) -> np.ndarray:
    """(rho, z) of ``n`` sampled tips within the limits, in units of the module length, shape (n, 2)."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.bounds()
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    p = rng.uniform(lo, hi, size=(n, lo.size))
    pick = rng.uniform(size=p.shape)
    p = np.where(pick < 0.25, lo, np.where(pick > 0.75, hi, p))
    p[:, 0] = 0.0  # the first bending direction: a turn about the base axis
    tips = robot.tip(p.reshape(n, robot.n_modules, 3)) / robot.module_length
    return np.column_stack([np.hypot(tips[:, 0], tips[:, 1]), tips[:, 2]])


def sphere(n: int) -> np.ndarray:
    """``n`` unit vectors evenly over the sphere (a Fibonacci lattice), shape (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z ** 2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def least_floor(tree: cKDTree, targets: np.ndarray, scales: np.ndarray, axes: np.ndarray):
    """The least mean distance (fraction of the arm length) of ``targets`` (3, 3; arm lengths) from the
    workspace over ``scales`` (arm lengths in module lengths) and base ``axes``: (floor, scale, axis)."""

    def floor(c, axis):
        z = axis @ targets.T  # (n_axes, 3): along the axis, and off it
        rho = np.sqrt(np.maximum(np.sum(targets ** 2, axis=1) - z ** 2, 0.0))
        d, _ = tree.query(np.stack([c * rho, c * z], axis=-1).reshape(-1, 2))
        return d.reshape(z.shape).mean(axis=-1) / c

    grid = np.array([floor(c, axes) for c in scales])  # (n_scales, n_axes)

    def objective(x):
        axis = np.array([np.sin(x[1]) * np.cos(x[2]), np.sin(x[1]) * np.sin(x[2]), np.cos(x[1])])
        return float(floor(np.exp(x[0]), axis[None])[0])

    best = (float(grid.min()), None)
    # Polished from the grid's eight least cells: the floor has several valleys (mirror tilts).
    for i, j in zip(*np.unravel_index(np.argsort(grid, axis=None)[:8], grid.shape)):
        a = axes[j]
        x0 = [np.log(scales[i]), np.arccos(np.clip(a[2], -1, 1)), np.arctan2(a[1], a[0])]
        res = minimize(objective, x0, method="Nelder-Mead", options=dict(xatol=1e-6, fatol=1e-9))
        x = res.x if res.fun < grid[i, j] else x0
        best = min(best, (min(float(res.fun), float(grid[i, j])), tuple(x)), key=lambda b: b[0])
    x = best[1]
    return best[0], float(np.exp(x[0])), float(np.degrees(x[1]))


def row(name, demo, n_modules, samples):
    robot = o.StiffFlop(n_modules=n_modules)
    chain = o.decompose(o.smooth(demo))
    tr = o.transfer(chain, robot, random_state=0)
    floor = tr.reach_floor_pct
    # The targets in the arm's own base frame (before any tilt), in arm lengths.
    targets = _at_eval_times(chain.base_positions()[:, -1]) / chain.arm_length
    rest = n_modules  # the robot's length at rest, in module lengths
    scales = rest * np.exp(np.linspace(np.log(0.3), np.log(3.0), 81))
    axes = sphere(2000)
    found = [least_floor(cKDTree(workspace(robot, n)), targets, scales, axes) for n in (samples // 4, samples)]
    # The transfer's scale as arm lengths in module lengths, to compare with.
    chosen = tr.octopus.arm_length / robot.module_length
    return dict(member=name, floor=floor, least=100 * found[1][0], coarse=100 * found[0][0],
                scale=found[1][1] / chosen, tilt=found[1][2])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", type=int, default=2, help="modules of the robot (default 2)")
    ap.add_argument("--samples", type=int, default=2_000_000, help="workspace samples (default 2,000,000)")
    ap.add_argument("--members", help="comma-separated names (e.g. sim-03,sim-09 tracked); default: all 32")
    ap.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    args = ap.parse_args()
    todo = select(simulated(), set(args.members.split(",")) if args.members else None)
    rows = Parallel(n_jobs=args.jobs)(delayed(row)(n, d, args.modules, args.samples) for n, d, _ in todo)
    print(f"{args.modules} modules; floors in % of the arm length\n")
    print("| member | transfer's floor | least floor (all samples / a quarter) | its scale / transfer's "
          "| its tilt (deg) |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['member']} | {r['floor']:.3g} | {r['least']:.3g} / {r['coarse']:.3g} | {r['scale']:.3g} "
              f"| {r['tilt']:.1f} |")


if __name__ == "__main__":
    main()
