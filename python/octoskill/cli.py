"""Command line: ``octoskill demo`` and friends.

``demo`` runs everything; ``fit`` saves the octopus DS-GMR model of a
recording (or of several, with their targets as context), ``transfer`` saves
the (refined) robot policy, ``reach`` takes a model of several reaches to a
new target, ``heldout`` judges one on reaches it did not see, and ``plot``
draws a saved file. Errors in what the user gave (a missing file, bad data, a
non-empty output directory, an existing output file without ``--force``)
print one line on stderr and exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .defaults import EXPERIMENT, EXTRACTIONS, MODEL, REFINEMENT, ROBOT, TRANSFER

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
    d.add_argument("--runs", type=int, default=EXPERIMENT["n_runs"], metavar="N",
                   help=f"refinement runs per method (default {EXPERIMENT['n_runs']})")
    d.add_argument("--iterations", type=int, default=REFINEMENT["n_iter"], metavar="N",
                   help=f"iterations per run (default {REFINEMENT['n_iter']})")
    d.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every random step (default 0)")
    d.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--no-figures", action="store_true", help="skip figures and report (metrics only)")
    _robot_arguments(d)
    s = sub.add_parser("synthetic", help="write the embedded synthetic reach to a file (.npz, .csv, .mat)")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--seed", type=int, default=0, metavar="N")
    s.add_argument("--force", action="store_true", help="overwrite FILE")

    f = sub.add_parser("fit", help="fit the octopus DS-GMR model to one or several recordings and save it")
    f.add_argument("data", nargs="*", metavar="DATA",
                   help="recordings (.npz, .csv, .mat) of one skill, in one frame; several are learnt together")
    f.add_argument("--synthetic", action="store_true", help="use the embedded synthetic reach instead of DATA")
    f.add_argument("--context", choices=("target", "none"), default=None,
                   help="context of several recordings: their reach targets (the default for several), or none")
    f.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    f.add_argument("--components", type=_components, default=MODEL["n_components"], metavar="K",
                   help=f"Gaussians K, 'auto' (chosen by reproduction error) or 'bic' "
                        f"(default {MODEL['n_components']})")
    f.add_argument("--kp", type=_kp, default=MODEL["kp"], metavar="KP",
                   help=f"stiffness kP, or 'auto' (default {MODEL['kp']:g})")
    f.add_argument("--layout", choices=("grid", "em"), default=MODEL["layout"],
                   help=f"where the Gaussians sit: a regular (s, t) grid or EM (default {MODEL['layout']})")
    f.add_argument("--seed", type=int, default=0, metavar="N", help="seed of EM and of --synthetic (default 0)")
    f.add_argument("--force", action="store_true", help="replace MODEL.npz")
    f.add_argument("--quiet", action="store_true", help="no summary line")

    t = sub.add_parser("transfer", help="transfer a recording to the robot, refine it and save the policy")
    _data_arguments(t)
    t.add_argument("--out", required=True, metavar="POLICY.npz", help="policy file to write")
    t.add_argument("--method", choices=EXTRACTIONS, default=TRANSFER["method"],
                   help=f"module extraction (default {TRANSFER['method']})")
    t.add_argument("--refine", choices=(*EXPERIMENT["methods"], "none"), default=REFINEMENT["method"],
                   help=f"refinement method, or none to keep the transferred policy (default {REFINEMENT['method']})")
    t.add_argument("--iterations", type=int, default=REFINEMENT["n_iter"], metavar="N",
                   help=f"refinement iterations (default {REFINEMENT['n_iter']})")
    _robot_arguments(t)
    t.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every random step (default 0)")
    t.add_argument("--force", action="store_true", help="replace POLICY.npz")
    t.add_argument("--quiet", action="store_true", help="no summary line")

    r = sub.add_parser("reach", help="reach a new target with a model fitted on several reaches: reproduce, "
                       "transfer, refine and draw")
    r.add_argument("model", metavar="MODEL.npz", help="a model of several reaches (octoskill fit A B ...)")
    r.add_argument("--target", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="the target in the recordings' coordinates relative to the arm's base, metres")
    r.add_argument("--out", required=True, metavar="DIR", help="directory of the metrics, policy and figures")
    r.add_argument("--runs", type=int, default=10, metavar="N",
                   help="refinement runs of RWR; the best policy is kept (default 10)")
    _robot_arguments(r)
    r.add_argument("--iterations", type=int, default=REFINEMENT["n_iter"], metavar="N",
                   help=f"iterations per run (default {REFINEMENT['n_iter']})")
    r.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every random step (default 0)")
    r.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    r.add_argument("--quiet", action="store_true", help="no summary line")

    h = sub.add_parser("heldout", help="hold each reach out in turn: fit on the others, reproduce for its "
                       "target, compare with two baselines; write metrics, a workspace figure and a report")
    h.add_argument("data", nargs="+", metavar="DATA",
                   help="recordings (.npz, .csv, .mat) of one skill toward different targets, in one frame")
    h.add_argument("--out", required=True, metavar="DIR", help="directory of the metrics, figure and report")
    h.add_argument("--held-out", type=_indices, default=None, metavar="I,J,...",
                   help="which recordings to hold out, by position from 0 (default: those whose target lies "
                        "inside the others')")
    h.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the models (default 0)")
    h.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    h.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    h.set_defaults(synthetic=False)

    g = sub.add_parser("plot", help="draw a saved model (fit, demo) or robot policy (transfer, demo)")
    g.add_argument("file", metavar="MODEL_OR_POLICY.npz")
    g.add_argument("--out", required=True, metavar="DIR", help="directory of the PNG figures")
    g.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    g.add_argument("--quiet", action="store_true", help="no summary line")

    w = sub.add_parser("sweep", help="run a grid of settings x seeds x recordings; write a table and a figure")
    w.add_argument("config", metavar="CONFIG", help="sweep configuration (.json or .toml; see octoskill.sweep)")
    w.add_argument("--out", default="octoskill-sweep", metavar="DIR",
                   help="directory of sweep.csv, sweep.parquet, sweep.png (default: octoskill-sweep)")
    w.add_argument("--jobs", type=int, default=None, metavar="N", help="joblib workers (default: this process)")
    w.add_argument("--force", action="store_true", help="replace sweep.* files in DIR")
    w.add_argument("--quiet", action="store_true", help="no tables on stdout")
    return p


def _data_arguments(p):
    p.add_argument("data", nargs="?", metavar="DATA", help="recording (.npz, .csv, .mat)")
    p.add_argument("--synthetic", action="store_true", help="use the embedded synthetic reach instead of DATA")


def _robot_arguments(p):
    p.add_argument("--modules", type=int, default=ROBOT["n_modules"], metavar="N",
                   help=f"the robot's constant-curvature modules (default {ROBOT['n_modules']})")
    p.add_argument("--module-length", type=float, default=ROBOT["module_length"], metavar="L0",
                   help=f"rest length of a module, metres (default {ROBOT['module_length']:g})")
    p.add_argument("--scale", default="auto", metavar="auto|lengths|FACTOR",
                   help="the arm's scale on the robot: auto (default: where the robot reaches the octopus tips), "
                        "lengths (the module lengths centred in the limits) or a factor")
    p.add_argument("--mount", default="auto", metavar="auto|fixed",
                   help="the robot's base: auto (default: turned only where the robot cannot otherwise reach "
                        "the octopus tips) or fixed (along the arm's base frame, the paper's)")


def _robot(args):
    """The StiffFlop of ``--modules`` / ``--module-length``, checked under the options' names."""
    import math

    from .robot import StiffFlop

    if args.modules < 1:
        raise ValueError(f"--modules must be >= 1, got {args.modules}")
    if not (math.isfinite(args.module_length) and args.module_length > 0):
        raise ValueError(f"--module-length must be a positive length in metres, got {args.module_length:g}")
    return StiffFlop(args.modules, args.module_length)


def _mount(args):
    """``--mount`` as transfer's ``mount``, checked under the option's name."""
    from .robot_transfer import MOUNTS

    if args.mount not in MOUNTS:
        raise ValueError(f"--mount must be auto or fixed, got {args.mount!r}")
    return args.mount


def _scale(args):
    """``--scale`` as transfer's ``scale``, checked under the option's name."""
    import math

    from .robot_transfer import SCALES

    if args.scale in SCALES:
        return args.scale
    try:
        factor = float(args.scale)
    except ValueError:
        factor = math.nan
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"--scale must be auto, lengths or a positive factor, got {args.scale!r}")
    return factor


def _components(text):
    if text in ("auto", "bic"):
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid K: {text!r} (a positive integer, 'auto' or 'bic')") from None


def _kp(text):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid kP: {text!r} (a positive number or 'auto')") from None


def _out_file(path, force) -> Path:
    """Check an output model file before the work: .npz, its directory exists, no clobbering."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"--out must end in .npz, got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"--out {path} is a directory")
    if not path.parent.is_dir():
        raise ValueError(f"--out {path}: directory {path.parent} does not exist")
    if path.exists() and not force:
        raise ValueError(f"--out {path} exists; use --force to replace it")
    return path


def _chains(args):
    """The smoothed recordings of ``fit`` / ``transfer``, decomposed in one base frame: that of all their points."""
    import numpy as np

    from .data import load_demonstration, synthetic_reach
    from .link_chain import base_frame, decompose
    from .smoothing import smooth

    data = [args.data] if isinstance(args.data, str) else list(args.data or [])
    if args.synthetic == bool(data):
        raise ValueError("give a recording DATA or --synthetic (one of them)")
    demos = [synthetic_reach(seed=args.seed)] if args.synthetic else [load_demonstration(d) for d in data]
    arms = [smooth(d) for d in demos]  # one grid: smooth's defaults
    frame = base_frame(np.concatenate([a.positions for a in arms]))
    return [decompose(a, base_rotation=frame) for a in arms]


def _fit(args):
    import numpy as np

    from .dsgmr import DSGMR
    from .pipeline import imitation_errors

    out = _out_file(args.out, args.force)
    chains = _chains(args)
    context = args.context or ("target" if len(chains) > 1 else "none")
    if context == "target" and len(chains) < 2:
        raise ValueError("--context target needs several recordings (one reach has one target)")
    model = DSGMR(args.components, kp=args.kp, layout=args.layout, random_state=args.seed).fit(
        chains, context=None if context == "none" else "target")
    if context == "none":
        reps = [model.reproduce()] * len(chains)
    else:
        reps = [model.reproduce(context=c) for c in model.contexts_]
    errs = [imitation_errors(c, r) for c, r in zip(chains, reps)]
    model.save(out, overwrite=args.force)
    if not args.quiet:
        rms = [e["rms_pct"] for e in errs]
        worst = max(e["max_pct"] for e in errs)
        what = (f"imitation RMS {rms[0]:.2f} %, max {worst:.2f} %" if len(errs) == 1 else
                f"{len(errs)} recordings{', context: their targets' if context == 'target' else ''}; imitation "
                f"RMS median {np.median(rms):.2f} %, worst {max(rms):.2f} %, max {worst:.2f} %")
        print(f"{what} of arm length (K = {model.n_components_}, kP = {model.kp_:g}); model written to {out}",
              file=sys.stderr)


def _reach(args):
    import json

    import numpy as np

    from . import plots
    from ._files import atomic_write, check_out_dir, output_directory
    from .dsgmr import DSGMR, ExtrapolationWarning
    from .experiment import run_experiment
    from .link_chain import reach_target
    from .policy import RobotPolicy
    from .robot_transfer import transfer

    out = check_out_dir(args.out, args.force)
    robot, scale, mount = _robot(args), _scale(args), _mount(args)
    if args.runs < 1 or args.iterations < 0:
        raise ValueError(f"--runs must be >= 1 and --iterations >= 0, got {args.runs} and {args.iterations}")
    model = DSGMR.load(args.model)
    if model.context_kind_ != "target":
        raise ValueError(f"{args.model} is not a model of several reaches with their targets as context "
                         "(fit it with octoskill fit A B ...)")
    # The context is the target in the base frame; users give it in their recordings' axes.
    rb = model.base_rotation_
    target_axes = np.array(args.target, dtype=float)
    target = target_axes @ rb
    octopus = model.reproduce(context=target)
    end = reach_target(octopus)
    demonstrated = model.contexts_ @ rb.T
    with warnings.catch_warnings():  # said once, just above
        warnings.simplefilter("ignore", ExtrapolationWarning)
        tr = transfer(model, robot, context=target, scale=scale, mount=mount, random_state=args.seed)
    exp = run_experiment(tr.problem, n_runs=args.runs, n_iter=args.iterations, methods=("rwr",),
                         random_state=args.seed)
    final = exp.errors("rwr")[:, -1]
    best = exp.runs["rwr"][int(np.argmin(final))]
    metrics = dict(target_m=args.target, target_base_frame_m=target.tolist(),
                   demonstrated_targets_m=demonstrated.tolist(),
                   octopus_end_tip_error_pct=float(100 * np.linalg.norm(end - target) / octopus.arm_length),
                   robot_tip_error_pct_before=tr.initial_tip_error_pct,
                   robot_reach_floor_pct=tr.reach_floor_pct, robot_reach_gaps_pct=tr.reach_gaps_pct.tolist(),
                   robot_tip_error_pct_after=float(final.min()),
                   robot_tip_error_pct_mean=float(final.mean()), robot=robot.settings(),
                   robot_mount=tr.mount.tolist(), robot_mount_deg=tr.mount_deg,
                   n_runs=args.runs, n_iterations=args.iterations, seed=args.seed)
    figures = [("arm_poses.png", lambda: plots.plot_arm_poses(octopus)),
               ("tips.png", lambda: plots.plot_tips(tr, best.policy)),
               ("tip_error.png", lambda: plots.plot_errors(exp, tr.reach_floor_pct)),
               ("workspace.png", lambda: plots.plot_workspace(
                   demonstrated, target_axes[None], end @ rb.T, labels=["octopus model"]))]
    with output_directory(out, force=args.force) as tmp:  # out changes only once all is written
        RobotPolicy.from_transfer(tr, best).save(tmp / "policy.npz", overwrite=True)
        _draw_figures(figures, tmp)
        atomic_write(tmp / "metrics.json", json.dumps(metrics, indent=2).encode())
    if not args.quiet:
        print(f"octopus model ends {metrics['octopus_end_tip_error_pct']:.2f} % of arm length from the target; "
              f"robot tip error {tr.initial_tip_error_pct:.2f} % -> {best.error_pct[-1]:.3g} %"
              f"{_floor_text(tr.reach_gaps_pct, tr.reach_floor_pct)} after "
              f"{args.iterations} iterations of RWR (best of {args.runs} runs); written to {out}", file=sys.stderr)


def _indices(text):
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positions like 1,4,7, got {text!r}") from None


def _heldout(args):
    import json

    import numpy as np
    from tqdm import tqdm

    from . import plots
    from ._files import atomic_write, check_out_dir, output_directory
    from .dsgmr import DSGMR
    from .generalisation import interior, leave_one_out
    from .link_chain import reach_target
    from .report import HELD_OUT_COLUMNS, held_out_html

    out = check_out_dir(args.out, args.force)
    if len(args.data) < 4:
        raise ValueError(f"heldout needs at least 4 recordings (3 to blend, 1 to hold out), got {len(args.data)}")
    chains = _chains(args)
    names = [Path(d).name for d in args.data]
    targets = np.stack([reach_target(c) for c in chains])
    if args.held_out is None:
        held = [int(i) for i in interior(targets)]
        if not held:
            raise ValueError("no recording's target lies inside the others': name the ones to hold out "
                             "with --held-out")
    else:
        held = list(dict.fromkeys(args.held_out))
        bad = [i for i in held if not 0 <= i < len(chains)]
        if bad:
            raise ValueError(f"--held-out positions must be in 0..{len(chains) - 1}, got {bad}")
    results = []
    with tqdm(total=len(held), desc="held out", unit="reach", leave=False, disable=args.quiet) as bar:
        for i in held:  # one at a time, for the bar: each is a fit on all the others
            results += leave_one_out(chains, [i], model=DSGMR(random_state=args.seed))
            bar.update()
    rb = chains[0].base_rotation  # base frame -> the recordings' axes: x @ rb.T
    rows = [dict(recording=names[r.index], target_m=(r.target @ rb.T).tolist(), n_components=r.n_components,
                 fit_seconds=r.fit_seconds, **{k: getattr(r, k) for k, _ in HELD_OUT_COLUMNS})
            for r in results]
    metrics = dict(recordings=names, held_out=rows, seed=args.seed,
                   median={k: float(np.median([r[k] for r in rows])) for k, _ in HELD_OUT_COLUMNS},
                   worst={k: float(np.max([r[k] for r in rows])) for k, _ in HELD_OUT_COLUMNS})
    figure = ("workspace.png", lambda: plots.plot_workspace(
        targets @ rb.T, np.stack([r.target for r in results]) @ rb.T,
        np.stack([r.model_end_tip for r in results]) @ rb.T, labels=[names[r.index] for r in results],
        kind="held-out", title="Held-out targets: where the model of the other reaches ends"))
    with output_directory(out, force=args.force) as tmp:  # out changes only once all is written
        _draw_figures([figure], tmp)
        atomic_write(tmp / "metrics.json", json.dumps(metrics, indent=2).encode())
        atomic_write(tmp / "report.html", held_out_html(metrics, tmp / "workspace.png").encode())
    if not args.quiet:
        med, worst = metrics["median"], metrics["worst"]
        print(f"{len(rows)} held out of {len(chains)}: end tip {med['model_tip_pct']:.2f} % median, "
              f"{worst['model_tip_pct']:.2f} % worst (nearest {med['nearest_tip_pct']:.2f}, blend "
              f"{med['blend_tip_pct']:.2f}); motion RMS {med['model_rms_pct']:.2f} / {worst['model_rms_pct']:.2f} % "
              f"(nearest {med['nearest_rms_pct']:.2f}, blend {med['blend_rms_pct']:.2f}); written to {out}",
              file=sys.stderr)


def _floor_text(gaps_pct, floor_pct: float) -> str:
    """What the one-line summaries add where a target is beyond the robot's reach: when
    (``Transfer.reach_gaps_pct``), and the floor of E (``Transfer.reach_floor_pct``)."""
    from .problem import beyond_reach

    beyond = beyond_reach(gaps_pct)
    if not beyond:
        return ""
    when = ", ".join(f"{t:g}" for t, _ in beyond)
    return f" (beyond the robot's reach at t = {when}: no policy below {floor_pct:.2f} %)"


def _transfer(args):
    from .policy import RobotPolicy
    from .refinement import refine
    from .robot_transfer import transfer

    out = _out_file(args.out, args.force)
    robot, scale, mount = _robot(args), _scale(args), _mount(args)
    if args.iterations < 0:
        raise ValueError(f"--iterations must be >= 0, got {args.iterations}")
    (chain,) = _chains(args)
    tr = transfer(chain, robot, method=args.method, scale=scale, mount=mount, random_state=args.seed)
    result = None
    if args.refine != "none":
        result = refine(tr.problem, args.refine, n_iter=args.iterations, random_state=args.seed)
    policy = RobotPolicy.from_transfer(tr, result)
    policy.save(out, overwrite=args.force)
    if not args.quiet:
        msg = (f"transfer ({tr.method}) tip error {tr.initial_tip_error_pct:.2f} %"
               f"{_floor_text(tr.reach_gaps_pct, tr.reach_floor_pct)}")
        if result is not None:
            msg += f"; after {args.iterations} iterations of {args.refine}: {result.error_pct[-1]:.3g} %"
        print(f"{msg} of arm length; policy written to {out}", file=sys.stderr)


def _plot(args):
    import numpy as np

    from . import plots
    from ._files import check_out_dir, output_directory
    from .dsgmr import DSGMR
    from .persistence import file_kind
    from .policy import RobotPolicy

    out = check_out_dir(args.out, args.force)
    kind = file_kind(args.file)
    jobs = []
    if kind == "DSGMR":
        chain = DSGMR.load(args.file).reproduce()
        jobs = [("surfaces.png", lambda: plots.plot_surfaces({"reproduction": chain},
                                                             "DS-GMR reproduction over (s, t)")),
                ("arm_poses.png", lambda: plots.plot_arm_poses(chain))]
    elif kind == "RobotPolicy":
        pol = RobotPolicy.load(args.file)
        tr = pol.as_transfer()
        refined = None if np.array_equal(pol.policy, pol.problem.policy0) else pol.policy
        jobs = [("module_parameters.png", lambda: plots.plot_module_parameters(tr, refined))]
        if tr.octopus is not None:
            jobs.append(("tips.png", lambda: plots.plot_tips(tr, refined)))
            if tr.link_surfaces is not None:
                jobs.append(("robot_surfaces.png", lambda: plots.plot_robot_surfaces(tr)))
    else:
        raise ValueError(f"{args.file} holds a {kind}; plot draws DSGMR models and RobotPolicy files")
    with output_directory(out, force=args.force) as tmp:  # out changes only once all are drawn
        _draw_figures(jobs, tmp)
    if not args.quiet:
        print(f"wrote {', '.join(name for name, _ in jobs)} to {out}", file=sys.stderr)


def _draw_figures(figures, directory):
    """Draw each ``(file name, function returning a figure)`` into ``directory``, as wide as the report shows it."""
    from . import plots
    from ._files import atomic_savefig

    for name, draw in figures:
        fig = draw()
        atomic_savefig(fig, directory / name, plots.figure_dpi(fig))


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr, like the errors (no source line)."""
    from ._validation import one_line

    print(f"octoskill: warning: {one_line(message)}", file=sys.stderr)


def main(argv=None) -> int:
    from ._files import Terminated, sigterm_raises

    with warnings.catch_warnings():
        warnings.showwarning = _warning_line
        try:
            with sigterm_raises():  # SIGTERM cleans up as Ctrl-C does (no half-written output)
                return _main(argv)
        except BaseException as exc:
            signal_exc = _interruption(exc)
            if signal_exc is None:
                raise
            _clear_progress()
            if isinstance(signal_exc, Terminated):
                print("octoskill: terminated", file=sys.stderr)
                return 143
            print("octoskill: interrupted", file=sys.stderr)
            return 130


def _interruption(exc):
    """The ``KeyboardInterrupt`` or ``Terminated`` behind ``exc``, or None.

    A signal that arrives while an extension module initialises (matplotlib's
    backend, imported when the first figure is drawn) reaches us wrapped, as
    an ``ImportError`` whose cause is the interrupt: it is still the user's
    interrupt, not an error of ours.
    """
    from ._files import Terminated

    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, (KeyboardInterrupt, Terminated)):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _clear_progress():
    """Close the progress bars an interrupt or error left open, so the message gets its own line.

    tqdm keeps every open bar in ``tqdm._instances``; a bar that is closed
    clears its line (the bars are ``leave=False``).
    """
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        try:
            bar.close()
        except Exception:  # a bar the interrupt caught half-made
            pass


def _main(argv) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .pipeline import run_demo
            m = run_demo(args.data, args.out, runs=args.runs, iterations=args.iterations,
                         seed=args.seed, force=args.force, progress=not args.quiet,
                         figures=not args.no_figures, robot=_robot(args), scale=_scale(args),
                         mount=_mount(args))
            if not args.quiet:
                r, t = m["refinement"], m["transfer"]
                print(f"imitation RMS {m['imitation']['rms_pct']:.2f} % of arm length; transfer "
                      f"{t['initial_tip_error_pct']:.2f} %{_floor_text(t['reach_gaps_pct'], t['reach_floor_pct'])}; "
                      f"after {m['n_iterations']} "
                      "iterations: " + ", ".join(
                          f"{k} {v['tip_error_pct_mean'][-1]:.2f} +- {v['tip_error_pct_std'][-1]:.2f} %"
                          for k, v in r.items()) + f"; written to {args.out}", file=sys.stderr)
        elif args.command == "synthetic":
            from .data import save_demonstration, synthetic_reach
            save_demonstration(synthetic_reach(seed=args.seed), args.file, overwrite=args.force)
        elif args.command == "fit":
            _fit(args)
        elif args.command == "transfer":
            _transfer(args)
        elif args.command == "reach":
            _reach(args)
        elif args.command == "heldout":
            _heldout(args)
        elif args.command == "plot":
            _plot(args)
        elif args.command == "sweep":
            from .sweeps import run_config
            run_config(args.config, args.out, n_jobs=args.jobs, force=args.force, quiet=args.quiet)
    except (ValueError, TypeError, OSError) as exc:
        if _interruption(exc) is not None:
            raise  # an interrupt wrapped on its way up: main() reports it
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        _clear_progress()
        print(f"octoskill: error: {msg}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
