"""How well ``octoskill.smooth`` holds across the shipped families: median and worst member.

    python benches/smoothing_family.py [--set KEY=VALUE ...] [--families NAME ...] [--per-member]

Every member is smoothed with ``n_s = 50`` and ``n_t`` = its frame count (so
that each grid time is a frame time and a noise-free twin can be compared
frame by frame), with ``smooth``'s defaults unless ``--set`` overrides one
(``--set basis=legendre --set degree=7``; values are read as Python
literals when they are, e.g. ``knots=12``, ``knots=(10,14)``). Families:

``reaches``
    ``octoskill.datasets.reaches()``: 16 noise-free simulated reaches.
``reaches-tracked``
    ``reaches(tracked=True)``: their tracker-like variants; the noise-free
    twin is the clean reach.
``targets`` / ``targets-tracked``
    ``target_family()`` and ``target_family(tracked=True)``.
``synthetic``
    ``synthetic_reach(seed)`` for seeds 0-4; the noise-free twin is
    ``synthetic_reach(seed, noise=0, dropout=False)``.

Columns (each "median / worst" over the family's members, % of the arm
length unless said):

- residual: RMS and max 3-D distance of the input points from the fitted
  surface (``ArmMotion.residual_rms_pct``, ``residual_max_pct``);
- vs twin's smoothing: RMS distance of the grid from the grid of the
  noise-free twin smoothed the same way (tracked and synthetic families);
- vs twin's points: RMS distance of the grid from the noise-free twin's
  points at the same normalised arc length (for a clean member, from its own
  points: the representation error);
- link angle: the largest relative rotation between consecutive links of
  ``octoskill.decompose(arm)`` (radians; the first link, measured from the
  base frame, excluded);
- dL spread: the largest ``max(dL) / min(dL) - 1`` over the frames, %;
- short frames: frames flagged as having lost the tip. For a clean member
  every flag is a false alarm; for a tracked member, "missed / false": the
  frames that lost their tip (whose last point projects onto the clean
  frame below 95 % of its arc length; ``datasets.track`` drops 10-20 %) and
  were not flagged, and those flagged that did not lose it;
- seconds: CPU time of one ``smooth`` call (this process's, so that the
  machine's other load does not count), and its wall time.
"""

from __future__ import annotations

import argparse
import ast
import time
import warnings

import numpy as np

FAMILIES = ("reaches", "reaches-tracked", "targets", "targets-tracked", "synthetic")


def arc_of(points):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def at_s(points, s):
    """Points of a polyline (P, 3) at normalised arc lengths s (n,), shape (n, 3)."""
    arc = arc_of(points)
    return np.column_stack([np.interp(s * arc[-1], arc, points[:, c]) for c in range(3)])


def lost_tip(tracked, clean):
    """Frames of ``tracked`` whose last point lies below 95 % of the clean frame's arc length."""
    out = []
    for k, (ft, fc) in enumerate(zip(tracked.frames, clean.frames)):
        fc = fc - fc[0]
        arc = arc_of(fc)
        # The clean frames have 100 points: the nearest one is within 0.5 % of the arm.
        j = int(np.argmin(np.linalg.norm(fc - (ft[-1] - ft[0]), axis=1)))
        if arc[j] < 0.95 * arc[-1]:
            out.append(k)
    return set(out)


def rotation_angles(x):
    """Rotation angle of each link's relative rotation Rz Ry Rx from x (..., 4), radians."""
    a, b, c = x[..., 0], x[..., 1], x[..., 2]
    trace = np.cos(a) * np.cos(b) + np.sin(a) * np.sin(b) * np.sin(c) + np.cos(a) * np.cos(c) + np.cos(b) * np.cos(c)
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def members(name):
    import octoskill as o
    from octoskill import datasets

    if name == "reaches":
        return [(d, None) for d in datasets.reaches()]
    if name == "reaches-tracked":
        return list(zip(datasets.reaches(tracked=True), datasets.reaches()))
    if name == "targets":
        return [(d, None) for d in datasets.target_family().demos]
    if name == "targets-tracked":
        return list(zip(datasets.target_family(tracked=True).demos, datasets.target_family().demos))
    if name == "synthetic":
        return [(o.synthetic_reach(seed), o.synthetic_reach(seed, noise=0.0, dropout=False)) for seed in range(5)]
    raise SystemExit(f"unknown family {name!r}; choose from {', '.join(FAMILIES)}")


def measure(demo, twin, kwargs):
    import octoskill as o

    t0, c0 = time.perf_counter(), time.process_time()
    m = o.smooth(demo, n_s=50, n_t=demo.n_frames, **kwargs)
    secs, cpu = time.perf_counter() - t0, time.process_time() - c0
    L = m.arm_length
    row = dict(resid=m.residual_rms_pct, resid_max=m.residual_max_pct, cpu=cpu, secs=secs)
    ref = demo if twin is None else twin
    truth = np.stack([at_s(f - f[0], m.s) for f in ref.frames])
    row["vs_points"] = 100 * np.sqrt(np.mean(np.sum((m.positions - truth) ** 2, axis=2))) / L
    if twin is not None:
        mt = o.smooth(twin, n_s=50, n_t=twin.n_frames, **kwargs)
        row["vs_smooth"] = 100 * np.sqrt(np.mean(np.sum((m.positions - mt.positions) ** 2, axis=2))) / L
    chain = o.decompose(m)
    row["angle"] = float(rotation_angles(chain.x[:, 1:]).max())
    dl = chain.x[..., 3]
    row["spread"] = float(100 * (dl.max(axis=1) / dl.min(axis=1) - 1).max())
    flagged = set(m.short_frames.tolist())
    if twin is None:
        row["false"] = len(flagged)
    elif "synthetic" in (demo.name or ""):
        row["false"] = np.nan  # the generator's losses (3-10 %) are judged by the tests, not here
        row["missed"] = np.nan
    else:
        lost = lost_tip(demo, twin)
        row["missed"], row["false"] = len(lost - flagged), len(flagged - lost)
    return row


def cell(values, fmt):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "-"
    return f"{fmt.format(np.median(v))} / {fmt.format(v.max())}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a keyword argument of smooth, e.g. basis=legendre")
    p.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    p.add_argument("--per-member", action="store_true", help="also print one line per member")
    args = p.parse_args(argv)
    kwargs = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            kwargs[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            kwargs[key] = value
    warnings.simplefilter("ignore")
    setting = ", ".join(f"{k}={v!r}" for k, v in kwargs.items()) or "defaults"
    print(f"smooth({setting}), n_s = 50, n_t = frames; median / worst member\n")
    print("| family | residual RMS % | residual max % | vs twin's smoothing % | vs twin's points % "
          "| link angle (rad) | dL spread % | short frames (missed / false) | CPU s | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.families:
        rows = []
        for demo, twin in members(name):
            r = measure(demo, twin, kwargs)
            rows.append(r)
            if args.per_member:
                print(f"  {demo.name}: " + ", ".join(f"{k} {v:.3g}" for k, v in r.items()), flush=True)

        def col(key):
            return [r.get(key, np.nan) for r in rows]

        if "tracked" in name:
            short = f"{cell(col('missed'), '{:.0f}')} missed, {cell(col('false'), '{:.0f}')} false"
        elif name == "synthetic":
            short = "-"
        else:
            short = f"{cell(col('false'), '{:.0f}')} false"
        print(f"| {name} ({len(rows)}) | {cell(col('resid'), '{:.2f}')} | {cell(col('resid_max'), '{:.2f}')} "
              f"| {cell(col('vs_smooth'), '{:.2f}')} | {cell(col('vs_points'), '{:.2f}')} "
              f"| {cell(col('angle'), '{:.2f}')} | {cell(col('spread'), '{:.0f}')} | {short} "
              f"| {cell(col('cpu'), '{:.2f}')} | {cell(col('secs'), '{:.2f}')} |", flush=True)


if __name__ == "__main__":
    main()
