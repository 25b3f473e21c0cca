"""Time load_demonstration on a CSV of a million rows (the target: 2 s or less).

    python benches/csv_load.py [--frames 1000] [--points 1000] [--repeat 3]

Writes ``synthetic_reach(n_frames=FRAMES, n_points=POINTS)`` (about
FRAMES x POINTS rows) to a temporary CSV, then times ``load_demonstration``
(numpy's parser, then the plausibility checks) and, for comparison, the
row-by-row reader that the loader keeps for the messages of malformed files.
Prints the fastest of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--points", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    import octoskill as o
    from octoskill import data

    demo = o.synthetic_reach(seed=0, n_frames=args.frames, n_points=args.points)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "large.csv")
        o.save_demonstration(demo, path)
        rows = int(demo.n_points.sum())
        size = os.path.getsize(path) / 2**20
        secs, back = best(lambda: o.load_demonstration(path), args.repeat)
        assert back.n_frames == demo.n_frames and int(back.n_points.sum()) == rows
        print(f"load_demonstration: {rows:,} rows ({size:.0f} MiB): {secs:.2f} s (fastest of {args.repeat})")
        from pathlib import Path
        secs_rows, _ = best(lambda: data._load_csv_rows(Path(path), [0, 1, 2, 3], "x"), 1)
        print(f"row-by-row reader (kept for the messages of malformed files): {secs_rows:.2f} s")


if __name__ == "__main__":
    main()
