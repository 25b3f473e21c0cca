"""smooth(basis="legendre"): degree 7 against degree="auto": error against the noise-free arm, residual, cost.

    python benches/smoothing_degree.py [--seeds 10] [--no-datasets]

Members: ``synthetic_reach(seed)`` for seeds 0..SEEDS-1 (1 mm tracking
noise, tracker losses; the truth is the generator's noise-free arm), the
same with 3 mm noise, their noise-free twins ``synthetic_reach(seed,
noise=0, dropout=False)``, and the 16 tracker-like variants
``octoskill.datasets.reaches(tracked=True)`` against their clean twins
``reaches()``. Every member is smoothed with ``n_t`` = its frame count, so
that each grid time is a frame time and the truth is the clean arm at the
same normalised arc length. Prints per family the median and the worst
member (RMS distance from the truth in % of arm length), the residual
against the raw points, the chosen degrees and the time of "auto" relative
to degree 7.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np


def _at_s(points, s):
    """Points of a polyline (P, 3) at normalised arc lengths s."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return np.column_stack([np.interp(s * arc[-1], arc, points[:, c]) for c in range(3)])


def truth_synthetic(demo_clean_shapes, m, arm_length=0.2):
    from octoskill.data import _reach_shapes

    pos, arc = _reach_shapes(m.t, arm_length)
    return np.stack([np.column_stack([np.interp(m.s * a[-1], a, p[:, c]) for c in range(3)])
                     for p, a in zip(pos, arc)])


def truth_from_clean(clean, m):
    return np.stack([_at_s(f - f[0], m.s) for f in clean.frames])


def measure(demo, truth_of):
    import octoskill as o

    out = {}
    for degree in (7, "auto"):
        t0 = time.perf_counter()
        m = o.smooth(demo, n_s=50, n_t=demo.n_frames, basis="legendre", degree=degree)
        secs = time.perf_counter() - t0
        truth = truth_of(m)
        err = np.linalg.norm(m.positions - truth, axis=2)
        out[degree] = dict(truth=100 * np.sqrt((err**2).mean()) / m.arm_length,
                           resid=m.residual_rms_pct, degree=m.degree, secs=secs)
    return out


def report(name, rows):
    def col(key, deg):
        return np.array([r[deg][key] for r in rows])

    line = [f"{name} ({len(rows)} members):"]
    for deg in (7, "auto"):
        tr, rs = col("truth", deg), col("resid", deg)
        line.append(f"  degree {deg!s:>4}: vs truth median {np.median(tr):.3f} % worst {tr.max():.3f} %; "
                    f"residual median {np.median(rs):.3f} % worst {rs.max():.3f} %")
    degs = col("degree", "auto").astype(int)
    ratio = col("secs", "auto") / col("secs", 7)
    better = int((col("truth", "auto") < col("truth", 7)).sum())
    line.append(f"  auto chose degrees {sorted(degs.tolist())}; closer to the truth than 7 in "
                f"{better} of {len(rows)}; time of auto / degree 7: median {np.median(ratio):.1f}x, "
                f"worst {ratio.max():.1f}x")
    print("\n".join(line), flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--no-datasets", action="store_true")
    args = p.parse_args(argv)
    import octoskill as o

    warnings.simplefilter("ignore")
    for name, kw in (("synthetic_reach, 1 mm noise", {}), ("synthetic_reach, 3 mm noise", dict(noise=0.003)),
                     ("synthetic_reach, noise-free", dict(noise=0.0, dropout=False))):
        rows = [measure(o.synthetic_reach(seed, **kw), lambda m: truth_synthetic(None, m))
                for seed in range(args.seeds)]
        report(name, rows)
    if not args.no_datasets:
        from octoskill import datasets

        clean, tracked = datasets.reaches(), datasets.reaches(tracked=True)
        rows = [measure(tr, lambda m, c=c: truth_from_clean(c, m)) for c, tr in zip(clean, tracked)]
        report("datasets.reaches(tracked=True)", rows)
        rows = [measure(c, lambda m, c=c: truth_from_clean(c, m)) for c in clean]
        report("datasets.reaches() (clean)", rows)


if __name__ == "__main__":
    main()
