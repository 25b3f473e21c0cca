"""The pipeline with every default across the shipped family of simulated reaches.

    python benches/family.py [--members sim-00,sim-03] [--runs 30] [--no-robot] [--json FILE]
                             [--robot-model '{"n_components": 8}'] [--robot '{"n_modules": 3}']
                             [--scale lengths] [--mount fixed] [--rows a.json,b.json]

For every member of ``octoskill.datasets.reaches()`` and of its tracker-like
variants (``reaches(tracked=True)``), and for ``synthetic_reach(seed)``,
seeds 0 and 1, it runs what ``octoskill demo --data`` runs, with default
settings, and prints one row per member, then the median and the worst
member of each column (all errors in % of the arm length):

* smoothing: residual against the recorded points (RMS / max) and, for a
  tracked variant, the RMS distance of its smoothed grid from its clean
  twin's;
* imitation: reproduction against the smoothed demonstration (RMS / max),
  from the three starts side by side: the demonstration's own first state
  (the default), rest on the attractor at t = 0, and the paper's
  integration along s;
* end to end: RMS distance of every recorded point from the reproduced arm
  at its time;
* fit: seconds of ``DSGMR().fit`` (model selection included) and the K it chose;
* transfer: seconds of ``octoskill.transfer`` (the scale, the base's tilt and
  the policy's grid chosen);
* robot (unless ``--no-robot``): the floor no policy can beat
  (``RefinementProblem.reach_floor_pct``: the closest the robot's limits let
  its tip come to the targets), the transferred policy before refinement,
  and after 40 iterations of RWR, PoWER and CMA-ES, mean of ``--runs`` runs;
  ``--robot-model`` changes settings of the robot's model
  (``octoskill.defaults.ROBOT_MODEL``, given as JSON), ``--robot`` those of
  the robot itself (``octoskill.StiffFlop``; default ``octoskill.defaults.ROBOT``,
  the paper's two 5 cm modules), ``--scale`` the transfer's ``scale`` (``auto``,
  the default, ``lengths`` or a number), ``--mount`` its ``mount`` (``auto``,
  the default, or ``fixed``); the "scale / length scale" column is the
  transfer's scale over the one that centres the module lengths, "base turned"
  the angle the robot's base was turned by (``Transfer.mount_deg``), "policy
  cells in t" the number of cells in t of a grid policy.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import octoskill as o
from members import select, simulated
from octoskill.defaults import ROBOT, ROBOT_MODEL
from octoskill.pipeline import imitation_errors
from transfer_options import add_transfer_options, robot_model_settings

#: A floor below this (% of the arm length) counts as reaching every target.
REACHED_PCT = 0.01


def family(selected=None):
    synthetic = [(f"synthetic {s}", o.synthetic_reach(seed=s), o.synthetic_reach(seed=s, noise=0.0, dropout=False))
                 for s in (0, 1)]
    return select(simulated() + synthetic, selected)


def end_to_end_pct(demo, rep, length):
    """RMS distance of the recorded points (base moved to the origin) from the reproduced arm at their time."""
    pts = rep.positions()                                           # (n_t, n_s, 3)
    t_grid = np.linspace(0.0, 1.0, len(pts))
    t_rec = (demo.times - demo.times[0]) / demo.duration
    sq = []
    for t, frame in zip(t_rec, demo.frames):
        j = min(int(t * (len(pts) - 1)), len(pts) - 2)
        w = (t - t_grid[j]) / (t_grid[j + 1] - t_grid[j])
        arm = (1 - w) * pts[j] + w * pts[j + 1]
        seg = np.diff(arm, axis=0)
        p = frame - frame[0]
        # Distance of every point to every segment of the polyline.
        rel = p[:, None, :] - arm[None, :-1, :]
        u = np.clip(np.einsum("pkc,kc->pk", rel, seg) / np.einsum("kc,kc->k", seg, seg), 0.0, 1.0)
        d = np.linalg.norm(rel - u[..., None] * seg, axis=-1).min(axis=1)
        sq.append(d**2)
    return 100 * np.sqrt(np.concatenate(sq).mean()) / length


def evaluate(name, demo, twin, *, robot=True, runs=30, robot_model=None, stiff_flop=None, scale="auto",
             mount="auto"):
    row = dict(member=name)
    arm = o.smooth(demo)
    row["smooth_rms"], row["smooth_max"] = arm.residual_rms_pct, arm.residual_max_pct
    if twin is not None:
        ref = o.smooth(twin)
        e = np.linalg.norm(arm.positions - ref.positions, axis=-1)
        row["vs_twin"] = 100 * np.sqrt((e**2).mean()) / ref.arm_length
    chain = o.decompose(arm)
    t0 = time.perf_counter()
    model = o.DSGMR(random_state=0).fit(chain)
    row["fit_s"], row["K"] = time.perf_counter() - t0, model.n_components_
    for init in ("demonstration", "attractor", "integrate-s"):
        try:
            e = imitation_errors(chain, model.reproduce(initial=init))
        except ValueError:  # a start so far off that links fold up
            e = dict(rms_pct=np.nan, max_pct=np.nan)
        row[f"{init}_rms"], row[f"{init}_max"] = e["rms_pct"], e["max_pct"]
    try:
        row["end_to_end"] = end_to_end_pct(demo, model.reproduce(), chain.arm_length)
    except ValueError:
        row["end_to_end"] = np.nan
    if robot:
        policy_model = None if not robot_model else o.SurfaceDSGMR(**{**ROBOT_MODEL, **robot_model})
        t0 = time.perf_counter()
        tr = o.transfer(chain, stiff_flop, policy_model=policy_model, scale=scale, mount=mount, random_state=0)
        row["transfer_s"] = time.perf_counter() - t0
        row["robot_scale"] = tr.scale
        row["robot_scale_ratio"] = tr.scale / tr.length_scale     # 1 where the length scale reaches every target
        row["robot_mount_deg"] = tr.mount_deg
        if tr.model.grid_cells_ is not None:
            row["robot_cells"] = tr.model.grid_cells_[1]            # the policy's cells in t
        row["robot_floor"] = tr.problem.reach_floor_pct()
        row["robot_before"] = tr.initial_tip_error_pct
        exp = o.run_experiment(tr.problem, n_runs=runs, random_state=0)
        for m in exp.runs:
            row[m] = float(exp.errors(m)[:, -1].mean())
    return row


COLUMNS = [("smooth_rms", "smoothing RMS"), ("smooth_max", "smoothing max"), ("vs_twin", "vs clean twin"),
           ("demonstration_rms", "imitation RMS"), ("demonstration_max", "imitation max"),
           ("attractor_rms", "from attractor RMS"), ("attractor_max", "from attractor max"),
           ("integrate-s_rms", "along s RMS"), ("integrate-s_max", "along s max"),
           ("end_to_end", "end to end RMS"), ("fit_s", "fit (s)"), ("K", "K"),
           ("transfer_s", "transfer (s)"), ("robot_scale_ratio", "scale / length scale"),
           ("robot_mount_deg", "base turned (deg)"),
           ("robot_cells", "policy cells in t"), ("robot_floor", "robot floor"), ("robot_before", "policy before"), ("rwr", "RWR"), ("power", "PoWER"),
           ("cmaes", "CMA-ES")]


def table(rows):
    cols = [(k, h) for k, h in COLUMNS if any(k in r for r in rows)]
    lines = ["| member | " + " | ".join(h for _, h in cols) + " |", "|---" * (len(cols) + 1) + "|"]

    def cell(v):
        return "" if v is None or (isinstance(v, float) and np.isnan(v)) else (f"{v:.3g}" if isinstance(v, float)
                                                                               else str(v))
    for r in rows:
        lines.append(f"| {r['member']} | " + " | ".join(cell(r.get(k)) for k, _ in cols) + " |")
    for label, f in (("median", np.nanmedian), ("worst", np.nanmax)):
        vals = [f([r[k] for r in rows if k in r]) if any(k in r for r in rows) else None for k, _ in cols]
        lines.append(f"| **{label}** | " + " | ".join(cell(float(v)) if v is not None else "" for v in vals) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", help="comma-separated names (e.g. sim-03,synthetic 0); default: all")
    ap.add_argument("--runs", type=int, default=30, help="refinement runs per method (default 30)")
    ap.add_argument("--no-robot", action="store_true", help="only smoothing and imitation")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    ap.add_argument("--robot", type=json.loads, default=None, metavar="JSON",
                    help="settings of the robot, e.g. '{\"n_modules\": 3}' (octoskill.StiffFlop)")
    add_transfer_options(ap)
    ap.add_argument("--rows", metavar="FILE,...",
                    help="print the tables of rows saved with --json (e.g. of runs over parts of the family), "
                         "running nothing")
    args = ap.parse_args()
    if args.rows:
        rows = [r for f in args.rows.split(",") for r in json.load(open(f))]
    else:
        stiff_flop = o.StiffFlop(**{**ROBOT, **(args.robot or {})})
        robot_model = robot_model_settings(args)
        rows = []
        selected = None if not args.members else set(args.members.split(","))
        for name, demo, twin in family(selected):
            rows.append(evaluate(name, demo, twin, robot=not args.no_robot, runs=args.runs, robot_model=robot_model,
                                 stiff_flop=stiff_flop, scale=args.scale, mount=args.mount))
            print(json.dumps(rows[-1]), flush=True)
    groups = [("clean", [r for r in rows if r["member"].startswith("sim") and "tracked" not in r["member"]]),
              ("tracked", [r for r in rows if "tracked" in r["member"]]),
              ("synthetic", [r for r in rows if r["member"].startswith("synthetic")])]
    for label, g in groups:
        if g:
            print(f"\n### {label}\n\n" + table(g))
    # The robot by what it can do: members whose targets it reaches (floor
    # 0), and the others, whose final error is judged against their floor.
    robot_rows = [r for r in rows if "robot_floor" in r]
    reach = [r for r in robot_rows if r["robot_floor"] < REACHED_PCT]
    beyond = [r for r in robot_rows if r["robot_floor"] >= REACHED_PCT]
    keep = ("member", "transfer_s", "robot_scale_ratio", "robot_mount_deg", "robot_cells", "robot_floor", "robot_before", "rwr", "power", "cmaes")
    for label, g in ((f"robot, floor below {REACHED_PCT} %", reach), (f"robot, floor {REACHED_PCT} % or more", beyond),
                     ("robot, every member", robot_rows)):
        if g:
            print(f"\n### {label} ({len(g)} members)\n\n" + table([{k: r[k] for k in keep if k in r} for r in g]))
    if beyond:
        gap = [r["rwr"] - r["robot_floor"] for r in beyond]
        floors = [r["robot_floor"] for r in beyond]
        print(f"\nfloor {min(floors):.2f}-{max(floors):.2f} %; RWR above the floor: median {np.median(gap):.3g}, "
              f"worst {max(gap):.3g} %")
    if robot_rows:
        n = len(robot_rows)
        print(f"\nwithin reach (floor below {REACHED_PCT} %): {len(reach)} of {n}; "
              f"before refinement <= 3 %: {sum(r['robot_before'] <= 3 for r in robot_rows)} of {n}; "
              f"RWR <= 0.5 %: {sum(r['rwr'] <= 0.5 for r in robot_rows)} of {n}")
    if args.json and not args.rows:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
