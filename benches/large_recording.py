"""A high-speed tracker's recording through the pipeline: time and peak memory per stage.

    python benches/large_recording.py [--frames 2000] [--points 1000] [--grid 50 100]
                                      [--basis bspline|legendre] [--degree D|auto]
                                      [--fit-grids 50 100]

Synthesises ``synthetic_reach(n_frames=FRAMES, n_points=POINTS)`` (1 mm
tracking noise, tracker losses), writes it as ``.npz`` to a temporary
directory, loads it, smooths it onto each ``--grid`` (n_s = n_t = G), and
decomposes and fits a DS-GMR model (K = 15, kP = 600) on each ``--fit-grids``
grid. Prints wall time and the process's peak resident memory after each
stage (``resource.getrusage``: the peak never goes down, so a stage that
does not raise it shows the same figure as the stage before), and the
process's CPU time for the smoothing (on a shared machine the wall time
also counts the others' work).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
import warnings


def peak_mib() -> float:
    # ru_maxrss is in KiB on Linux, bytes on macOS.
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (2**20 if sys.platform == "darwin" else 2**10)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--points", type=int, default=1000)
    p.add_argument("--grid", type=int, nargs="+", default=[50, 100])
    p.add_argument("--basis", default=None, help="smoothing surface, 'bspline' or 'legendre' (default: smooth's)")
    p.add_argument("--degree", default=None, help="smoothing degree, or 'auto' with --basis legendre "
                   "(default: smooth's)")
    p.add_argument("--fit-grids", type=int, nargs="*", default=[50, 100])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    fit = {} if args.basis is None else {"basis": args.basis}
    if args.degree is not None:
        fit["degree"] = args.degree if args.degree == "auto" else int(args.degree)

    import numpy as np
    import octoskill as o

    print(f"start: peak {peak_mib():.0f} MiB")
    t0 = time.perf_counter()
    demo = o.synthetic_reach(seed=args.seed, n_frames=args.frames, n_points=args.points)
    print(f"synthesise {demo}: {time.perf_counter() - t0:.2f} s, peak {peak_mib():.0f} MiB")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "large.npz")
        o.save_demonstration(demo, path)
        del demo
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a clean recording must raise no warning
            demo = o.load_demonstration(path)
        print(f"load .npz ({int(demo.n_points.sum()):,} points): {time.perf_counter() - t0:.2f} s, "
              f"peak {peak_mib():.0f} MiB")
    arms = {}
    for g in args.grid:
        t0, c0 = time.perf_counter(), time.process_time()
        arms[g] = arm = o.smooth(demo, n_s=g, n_t=g, **fit)
        print(f"smooth {g} x {g} ({arm.basis}, degree {arm.degree}): {time.perf_counter() - t0:.2f} s "
              f"(CPU {time.process_time() - c0:.2f} s), "
              f"residual RMS {arm.residual_rms_pct:.3f} %, peak {peak_mib():.0f} MiB")
    if args.fit_grids:
        # One fit first, so that the timings below leave out imports and first-call set-up.
        o.DSGMR(n_components=15, kp=600.0, random_state=0).fit(o.decompose(o.smooth(o.synthetic_reach(), 20, 20)))
    for g in args.fit_grids:
        arm = arms.get(g) or o.smooth(demo, n_s=g, n_t=g, **fit)
        t0, c0 = time.perf_counter(), time.process_time()
        chain = o.decompose(arm)
        model = o.DSGMR(n_components=15, kp=600.0, random_state=0).fit(chain)
        t_fit, c_fit = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        rep = model.reproduce()
        err = np.linalg.norm(rep.positions() - chain.positions(), axis=-1)
        t_rep = time.perf_counter() - t0
        print(f"DS-GMR fit on {g} x {g}: {t_fit:.2f} s (CPU {c_fit:.2f} s; reproduce {t_rep:.2f} s), imitation RMS "
              f"{100 * np.sqrt((err**2).mean()) / chain.arm_length:.2f} %, peak {peak_mib():.0f} MiB")
        t0 = time.perf_counter()
        tr = o.transfer(chain, o.StiffFlop(), random_state=0)
        print(f"transfer on {g} x {g}: {time.perf_counter() - t0:.2f} s, initial tip error "
              f"{tr.initial_tip_error_pct:.2f} %, peak {peak_mib():.0f} MiB")


if __name__ == "__main__":
    main()
