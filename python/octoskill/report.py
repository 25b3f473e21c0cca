"""The figures and a self-contained HTML report of one pipeline run.

:func:`write_report` is what ``octoskill demo`` calls after the refinement
experiment: it draws every figure of :mod:`octoskill.plots` to PNG, the
animation to GIF, and writes ``report.html`` with every image embedded (no
external files, CSS or scripts), so the report can be mailed or archived
as one file.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np

from . import plots
from ._files import atomic_savefig, atomic_write

__all__ = ["FIGURES", "write_report"]

#: File name -> caption of every figure, in report order.
FIGURES = {
    "smoothing.png": (
        "Pre-processing. Tracked points of the demonstration (dots; base moved to the origin) "
        "and the smoothed polynomial surface (lines) at four instants, in 3-D and projected on "
        "the plane of the motion."),
    "surfaces.png": (
        "Link-chain surfaces (paper Figs. 1 and 4): relative Euler angles θz, θy, θx (ZYX) "
        "and link length ΔL of every link over arm index s (0 base, 1 tip) and time t, for "
        "the smoothed demonstration and for the DS-GMR reproduction. Black lines: the arm's "
        "pose at t = 0, 0.5 and 1."),
    "arm_poses.png": (
        "The demonstration in 3-D at t = 0, 0.5 and 1 with the links' frames (x red, y green, "
        "z blue, z along the link) and the tip trajectory (blue dots)."),
    "primitives.png": (
        "Manually designed primitives (paper Fig. 3): bend propagation and elongation "
        "encoded as DS-GMR models."),
    "robot_surfaces.png": (
        "Transfer to the robot (paper Fig. 5, right): the octopus surfaces at the robot's "
        "scale (grey) and the robot's, piecewise constant over each constant-curvature "
        "module (one colour per module)."),
    "module_parameters.png": (
        "Module parameters over time: bending direction α, bending angle β and length L of "
        "each module as extracted from the octopus (solid), as rolled out by the transferred "
        "DS-GMR policy (dotted) and by the best refined policy (dash-dot); dashed black: the "
        "robot's limits."),
    "tips.png": (
        "Octopus arm and robot at t = 0.2, 0.5 and 1, the instants of the reward (paper "
        "Fig. 6 a-g). Octopus tip blue; robot tip before refinement red (dashed robot), after "
        "refinement black (solid robot, best RWR run); small dots: whole tip trajectories."),
    "tip_error.png": (
        "Self-refinement (paper Fig. 6 h): tip error E, the mean distance between the robot's "
        "and the octopus' tips at t = 0.2, 0.5, 1 of the best policy so far, per iteration; "
        "line: mean over runs, band: ± one standard deviation."),
    "animation.gif": (
        "The octopus arm (left) and the robot driven by the best refined policy (right) over "
        "the motion."),
}

_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.95em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: right; }
th { background: #f2f2f2; }
td:first-child, th:first-child { text-align: left; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.92em; color: #444; margin-top: 0.3em; }
.muted { color: #666; font-size: 0.9em; }
"""


# ---------------------------------------------------------------------------
# Formatting


def _num(value, fmt: str = ".3g", unit: str = "") -> str:
    """Format a number (or pass text through), '–' for missing/NaN."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, np.integer)):
        out = f"{int(value):d}"
    elif isinstance(value, (float, np.floating)):
        if not math.isfinite(float(value)):
            return "–"
        out = format(float(value), fmt)
    else:
        return html.escape(str(value))
    return out + (f" {unit}" if unit else "")


def _pct(value) -> str:
    return _num(value, ".3g", "%")


def _table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _kv_table(rows) -> str:
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f"<table><tbody>{body}</tbody></table>"


def _data_uri(path: Path) -> str:
    mime = "image/gif" if path.suffix.lower() == ".gif" else "image/png"
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _figure(path: Path, caption: str) -> str:
    return (f'<figure id="{html.escape(path.stem)}"><img src="{_data_uri(path)}" '
            f'alt="{html.escape(path.name)}"><figcaption>{html.escape(caption)}'
            f"</figcaption></figure>")


# ---------------------------------------------------------------------------
# Report


def _best_policy(experiment):
    runs = getattr(experiment, "runs", None) or {}
    method = "rwr" if "rwr" in runs else next(iter(runs), None)
    if method is None or not runs[method]:
        return None, None
    return min(runs[method], key=lambda r: r.error_pct[-1]).policy, method


def _refinement_rows(metrics, experiment):
    ref = metrics.get("refinement") or {}
    rows = []
    for method, s in ref.items():
        mean = list(s.get("tip_error_pct_mean") or [])
        std = list(s.get("tip_error_pct_std") or [])
        if not mean:
            continue
        std = std + [float("nan")] * (len(mean) - len(std))
        first = f"{_num(mean[0])} ± {_num(std[0], '.2g')} %"
        last = f"{_num(mean[-1])} ± {_num(std[-1], '.2g')} %"
        best = "–"
        if experiment is not None and method in getattr(experiment, "runs", {}):
            e = np.asarray(experiment.errors(method))
            if e.size:
                best = _pct(float(e[:, -1].min()))
        rows.append([html.escape(plots.METHOD_LABELS.get(method, method)), first, last, best,
                     _num(s.get("rollouts_per_run")), _num(s.get("projected_rollouts"))])
    return rows


def _html(metrics: dict, figures: list[Path], best_method, experiment=None) -> str:
    m = metrics
    data = m.get("data") or {}
    sm = m.get("smoothing") or {}
    im = m.get("imitation") or {}
    tr = m.get("transfer") or {}
    n_it = m.get("n_iterations")
    ppf = data.get("points_per_frame")
    if isinstance(ppf, (list, tuple)) and len(ppf) == 2:
        ppf = f"{ppf[0]}–{ppf[1]}" if ppf[0] != ppf[1] else f"{ppf[0]}"
    arm_mm = m.get("arm_length_m")
    arm_mm = None if arm_mm is None else 1e3 * float(arm_mm)
    parts = []
    parts.append("<h1>octoskill: octopus reaching skill transferred to a STIFF-FLOP robot</h1>")
    parts.append(
        '<p class="muted">Imitation of an octopus reaching motion with a dynamical-system '
        "Gaussian mixture regression (DS-GMR) over arm index and time, transfer to a robot of "
        "constant-curvature modules and self-refinement of the transferred policy "
        "(after Malekzadeh, Calinon, Bruno &amp; Caldwell, 2014). Errors are 3-D distances "
        "in percent of the demonstration's arm length.</p>")

    # headline numbers
    ref = m.get("refinement") or {}
    headline = [("arm length", _num(arm_mm, ".1f", "mm")),
                ("imitation error (RMS / max)",
                 f"{_pct(im.get('rms_pct'))} / {_pct(im.get('max_pct'))}"),
                ("transfer tip error before refinement", _pct(tr.get("initial_tip_error_pct")))]
    for method, s in ref.items():
        mean, std = s.get("tip_error_pct_mean") or [], s.get("tip_error_pct_std") or []
        if mean:
            sd = std[-1] if std else float("nan")
            label = plots.METHOD_LABELS.get(method, method)
            headline.append((f"tip error after {len(mean) - 1} iterations, {label}",
                             f"{_num(mean[-1])} ± {_num(sd, '.2g')} %"))
    headline.append(("constraint violations over every rollout",
                     _num(m.get("constraint_violations"))))
    parts.append("<h2>Summary</h2>" + _kv_table(headline))

    # data and smoothing
    parts.append("<h2>Demonstration and smoothing</h2>")
    parts.append(_kv_table([
        ("data", _num(data.get("name"))),
        ("frames", _num(data.get("n_frames"))),
        ("points per frame", _num(ppf)),
        ("duration", _num(data.get("duration_s"), ".3g", "s")),
        ("arm length", _num(arm_mm, ".1f", "mm")),
        ("polynomial degree", _num(sm.get("degree"))),
        ("base condition", _num(sm.get("base"))),
        ("fit residual RMS", _pct(sm.get("rms_pct"))),
        ("fit residual max", _pct(sm.get("max_pct"))),
        ("link-chain round trip, max", _num(m.get("chain_roundtrip_max_m"), ".2e", "m")),
    ]))
    figs = {p.name: p for p in figures}

    def fig(name):
        if name in figs:
            parts.append(_figure(figs[name], FIGURES[name]))

    fig("smoothing.png")

    # imitation
    parts.append("<h2>Imitation (DS-GMR)</h2>")
    integ = im.get("integrate_s") or {}
    parts.append(_kv_table([
        ("Gaussian components K", _num(im.get("n_components"))),
        ("stiffness kP", _num(im.get("kp"), ".4g")),
        ("reproduction error RMS", _pct(im.get("rms_pct"))),
        ("reproduction error max", _pct(im.get("max_pct"))),
        ("initial pose integrated along s (paper's recipe): RMS / max",
         f"{_pct(integ.get('rms_pct'))} / {_pct(integ.get('max_pct'))}"),
    ]))
    fig("surfaces.png")
    fig("arm_poses.png")
    fig("primitives.png")

    # transfer
    parts.append("<h2>Transfer to the robot</h2>")
    parts.append(_kv_table([
        ("module extraction", _num(tr.get("method"))),
        ("arm rescaled by", _num(tr.get("scale"), ".4g")),
        ("tip error of the extracted module parameters", _pct(tr.get("extraction_tip_error_pct"))),
        ("tip error of the transferred policy (iteration 0 baseline)",
         _pct(tr.get("initial_tip_error_pct"))),
        ("time steps projected onto the limits", _num(tr.get("projected_time_steps"))),
    ]))
    fig("robot_surfaces.png")
    fig("module_parameters.png")

    # refinement
    parts.append("<h2>Self-refinement</h2>")
    runs, seed = m.get("n_runs"), m.get("seed")
    parts.append(f"<p>{_num(runs)} independent runs per method, {_num(n_it)} iterations each, "
                 f"seed {_num(seed)}. Tip error E in % of arm length, mean ± std over the runs; "
                 "iteration 0 is the best of the initial rollouts.</p>")
    rows = _refinement_rows(m, experiment)
    if rows:
        parts.append(_table(["method", "iteration 0", f"iteration {_num(n_it)}", "best run",
                             "rollouts per run", "projected rollouts"], rows))
    fig("tip_error.png")
    fig("tips.png")
    fig("animation.gif")
    if best_method is not None:
        label = plots.METHOD_LABELS.get(best_method, best_method)
        parts.append(f'<p class="muted">Refined policy shown: the best {html.escape(label)} '
                     "run.</p>")

    # timing and versions
    seconds = m.get("seconds") or {}
    if seconds:
        parts.append("<h2>Run time</h2>")
        parts.append(_table(["stage", "seconds"],
                            [[html.escape(str(k)), _num(v, ".3g")] for k, v in seconds.items()]))
    versions = m.get("versions") or {}
    if versions:
        parts.append("<h2>Versions</h2>")
        parts.append(_kv_table([(str(k), _num(v)) for k, v in versions.items()]))

    body = "\n".join(parts)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>octoskill report</title><style>{_CSS}</style></head>"
            f"<body>\n{body}\n</body></html>\n")


def write_report(out, metrics: dict, *, demo, arm, chain, model, reproduction, transfer,
                 experiment, primitives=None, dpi: int = plots.DPI) -> list[Path]:
    """Draw every figure into ``out`` and write a self-contained ``report.html``.

    Parameters
    ----------
    out : path
        Output directory (created if needed).
    metrics : dict
        The run's metrics (as written to ``metrics.json``); the report's numbers.
    demo, arm, chain, model, reproduction, transfer, experiment
        The pipeline's objects: :class:`Demonstration`, :class:`ArmMotion`,
        :class:`LinkChain`, :class:`DSGMR`, the reproduced :class:`LinkChain`,
        :class:`Transfer`, :class:`ExperimentResult`.
    primitives : dict of str -> DSGMR, optional
        Manually designed primitives to draw.
    dpi : int
        Resolution of the PNG figures.

    Returns
    -------
    list of Path
        Every file written, ``report.html`` last. Each is written through a
        temporary file in ``out`` and renamed, so none is ever half-written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy, best_method = _best_policy(experiment)
    jobs = [
        ("smoothing.png", lambda: plots.plot_smoothing(demo, arm)),
        ("surfaces.png", lambda: plots.plot_surfaces(
            {"demonstration": chain, "reproduction": reproduction})),
        ("arm_poses.png", lambda: plots.plot_arm_poses(chain)),
    ]
    if primitives:
        jobs.append(("primitives.png", lambda: plots.plot_primitives(primitives)))
    jobs += [
        ("robot_surfaces.png", lambda: plots.plot_robot_surfaces(transfer)),
        ("module_parameters.png", lambda: plots.plot_module_parameters(transfer, policy)),
        ("tips.png", lambda: plots.plot_tips(transfer, policy)),
        ("tip_error.png", lambda: plots.plot_errors(experiment)),
    ]
    written = []
    for name, draw in jobs:
        written.append(atomic_savefig(draw(), out / name, dpi))
    written.append(plots.animate(transfer, out / "animation.gif", policy))
    text = _html(metrics, written, best_method, experiment)
    written.append(atomic_write(out / "report.html", text))
    return written
