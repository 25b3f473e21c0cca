"""Command line: ``octoskill demo`` and friends.

Errors in what the user gave (a missing file, bad data, a non-empty output
directory) print one line on stderr and exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit 2
        print(f"octoskill: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="octoskill", description="Imitation of octopus reaching by a STIFF-FLOP robot: "
                "DS-GMR learning, constant-curvature transfer and self-refinement.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser("demo", help="run the whole pipeline and write metrics, figures and a report")
    d.add_argument("--data", metavar="FILE", help="recording (.npz, .csv, .mat); default: the embedded synthetic reach")
    d.add_argument("--out", metavar="DIR", default="octoskill-out", help="output directory (default: octoskill-out)")
    d.add_argument("--runs", type=int, default=30, metavar="N", help="refinement runs per method (default 30)")
    d.add_argument("--iterations", type=int, default=40, metavar="N", help="iterations per run (default 40)")
    d.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every random step (default 0)")
    d.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--no-figures", action="store_true", help="skip figures and report (metrics only)")
    s = sub.add_parser("synthetic", help="write the embedded synthetic reach to a file (.npz, .csv, .mat)")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--seed", type=int, default=0, metavar="N")
    s.add_argument("--force", action="store_true", help="overwrite FILE")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .pipeline import run_demo
            m = run_demo(args.data, args.out, runs=args.runs, iterations=args.iterations,
                         seed=args.seed, force=args.force, progress=not args.quiet,
                         figures=not args.no_figures)
            if not args.quiet:
                r = m["refinement"]
                print(f"imitation RMS {m['imitation']['rms_pct']:.2f} % of arm length; transfer "
                      f"{m['transfer']['initial_tip_error_pct']:.2f} %; after {m['n_iterations']} "
                      "iterations: " + ", ".join(
                          f"{k} {v['tip_error_pct_mean'][-1]:.2f} +- {v['tip_error_pct_std'][-1]:.2f} %"
                          for k, v in r.items()) + f"; written to {args.out}", file=sys.stderr)
        elif args.command == "synthetic":
            from .data import save_demonstration, synthetic_reach
            save_demonstration(synthetic_reach(seed=args.seed), args.file, overwrite=args.force)
    except (ValueError, TypeError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"octoskill: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("octoskill: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
