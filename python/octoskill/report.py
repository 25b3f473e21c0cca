"""The figures and a self-contained HTML report of one pipeline run.

:func:`write_report` is what ``octoskill demo`` calls after the refinement
experiment: it draws every figure of :mod:`octoskill.plots` to PNG, the
animation to GIF and an interactive 3-D view (plotly), in worker processes
(joblib), and writes ``report.html`` with every image, the view and
plotly's JavaScript embedded (no external files, CSS or scripts), so the
report opens offline and can be mailed or archived as one file.
"""

from __future__ import annotations

import base64
import html
import math
import os
import shutil
import signal
import tempfile
import threading
import time
import weakref
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ._files import atomic_savefig, atomic_write, signals_deferred
from ._validation import check_int

__all__ = ["FIGURES", "VIEW_CAPTION", "FigureWork", "write_report", "held_out_html"]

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
        "line: mean over runs, band: ± one standard deviation. RWR regresses the policy on the "
        "robot's tips of every rollout and conditions on the octopus's (or, out of reach, the "
        "nearest reachable points); PoWER and CMA-ES see only the scalar reward."),
    "animation.gif": (
        "The octopus arm (left) and the robot driven by the best refined policy (right) over "
        "the motion."),
}

#: Caption of the interactive 3-D view.
VIEW_CAPTION = (
    "The octopus arm (grey, blue tip) and the robot before refinement (dashed, red tip) and "
    "after it (solid, black tip; the best RWR run), modules coloured as in the figures above, "
    "with the tips' whole trajectories. Drag to turn, scroll to zoom, the slider or play to move "
    "in time; a click on a legend entry hides it.")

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
#view3d { border: 1px solid #eee; }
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


def _scale_text(scale, length_scale) -> str:
    """The arm's scale on the robot, and how it stands to the one that centres the module lengths."""
    text = _num(scale, ".4g")
    if scale is None or length_scale is None or not (math.isfinite(scale) and math.isfinite(length_scale)):
        return text
    ratio = float(scale) / float(length_scale)
    if abs(ratio - 1) < 1e-9:
        return text + " (the scale that centres the module lengths within their limits)"
    return text + f" ({ratio:.3g} × the scale that centres the module lengths)"


def _mount_text(deg) -> str:
    """How far the robot's base is turned from the arm's, and why."""
    if deg is None:
        return _num(None)  # a metrics.json of an older octoskill
    if float(deg) == 0.0:
        return "0° (mounted along the arm's base frame)"
    return f"{_num(deg, '.3g')}° from the arm's base frame, so that the robot's tip reaches the targets"


def _policy_text(policy) -> str:
    """The robot policy's model: its layout and size, and the grids tried when it was chosen."""
    if not policy:
        return _num(None)  # a metrics.json of an older octoskill
    if policy.get("layout") != "grid" or not policy.get("grid_cells"):
        layout = "EM" if policy.get("layout") == "em" else _num(policy.get("layout"))
        return f"{layout} components, K = {_num(policy.get('n_components'))}"
    n_s, n_t = policy["grid_cells"]
    text = f"a grid of {n_s} × {n_t} cells (K = {_num(policy.get('n_components'))})"
    tried = policy.get("cells_t_tried")
    if tried and len(tried) > 1:
        text += (f", the fewest in t as good as the best of {', '.join(str(t) for t in tried)} "
                 "by the tip error before refinement")
    return text


def _pct(value) -> str:
    return _num(value, ".3g", "%")


def _floor_text(floor, gaps) -> str:
    """The floor of E, and the targets beyond the robot's reach with their gaps."""
    from .problem import beyond_reach

    beyond = beyond_reach(gaps or [])
    where = "; ".join(f"t = {t:g}: {_pct(g)}" for t, g in beyond)
    return _pct(floor) + (f" (beyond reach at {where})" if where else "")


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
    from .plots import METHOD_LABELS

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
        rows.append([html.escape(METHOD_LABELS.get(method, method)), first, last, best,
                     _num(s.get("rollouts_per_run")), _num(s.get("projected_rollouts"))])
    return rows


def _html(metrics: dict, figures: list[Path], best_method, experiment=None, view: str | None = None) -> str:
    from .plots import METHOD_LABELS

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
            label = METHOD_LABELS.get(method, method)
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
        ("surface", _num(sm.get("basis"))),
        ("degree", _num(sm.get("degree"))),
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
    rb = m.get("robot") or {}
    l0_mm = None if rb.get("module_length") is None else 1e3 * float(rb["module_length"])
    beta_deg = None if rb.get("max_bending") is None else math.degrees(float(rb["max_bending"]))
    robot_rows = [] if not rb else [
        ("robot modules", _num(rb.get("n_modules"))),
        ("module rest length L0", _num(l0_mm, ".3g", "mm")),
        ("limits", f"L0 ≤ L ≤ {_num(rb.get('max_stretch'), '.3g')} L0, β ≤ {_num(beta_deg, '.3g')}°")]
    parts.append(_kv_table(robot_rows + [
        ("module extraction", _num(tr.get("method"))),
        ("robot policy", _policy_text(tr.get("policy"))),
        ("arm rescaled by", _scale_text(tr.get("scale"), tr.get("length_scale"))),
        ("robot base turned by", _mount_text(tr.get("mount_deg"))),
        ("tip error of the extracted module parameters", _pct(tr.get("extraction_tip_error_pct"))),
        ("module ends' mean distance from the arm (shape)", _pct(tr.get("shape_error_pct"))),
        ("tip error of the transferred policy (iteration 0 baseline)",
         _pct(tr.get("initial_tip_error_pct"))),
        ("least tip error within the robot's limits (no policy does better)",
         _floor_text(tr.get("reach_floor_pct"), tr.get("reach_gaps_pct"))),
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
        label = METHOD_LABELS.get(best_method, best_method)
        parts.append(f'<p class="muted">Refined policy shown: the best {html.escape(label)} '
                     "run.</p>")
    if view is not None:
        parts.append("<h2>Interactive 3-D view</h2>")
        parts.append(f'<figure id="interactive">{view}<figcaption>{html.escape(VIEW_CAPTION)}'
                     "</figcaption></figure>")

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

    return _page("octoskill report", parts)


def _page(title: str, parts: list[str]) -> str:
    """A self-contained HTML page of the report's style."""
    body = "\n".join(parts)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>"
            f"<body>\n{body}\n</body></html>\n")


#: Caption of the held-out page's workspace figure.
HELD_OUT_CAPTION = (
    "Reach targets in the recordings' coordinates relative to the arm's base: the demonstrated "
    "ones (grey) and each held-out one (star), joined to where the model fitted on the other "
    "reaches ends for it, with the distance in millimetres.")

#: Columns of the held-out table: (metrics key, header).
HELD_OUT_COLUMNS = [("model_tip_pct", "model: end tip"), ("model_rms_pct", "model: motion RMS"),
                    ("nearest_tip_pct", "nearest: end tip"), ("nearest_rms_pct", "nearest: motion RMS"),
                    ("blend_tip_pct", "blend: end tip"), ("blend_rms_pct", "blend: motion RMS")]


def held_out_html(metrics: dict, figure: Path | None = None) -> str:
    """The leave-one-out page of ``octoskill heldout``: one row per held-out reach, median, worst, figure.

    ``metrics`` is what the command writes to ``metrics.json``: ``held_out``
    (one dict per held-out reach with ``recording``, ``target_m``,
    ``n_components``, ``fit_seconds`` and the :data:`HELD_OUT_COLUMNS`),
    ``median`` and ``worst`` (the columns' summaries) and ``recordings``.
    """
    rows = metrics.get("held_out") or []
    header = ["held out", "target (mm)", "K", "fit (s)"] + [h for _, h in HELD_OUT_COLUMNS]
    body = []
    for r in rows:
        target = " ".join(_num(1e3 * v, ".1f") for v in r.get("target_m") or [])
        body.append([_num(r.get("recording")), target, _num(r.get("n_components")),
                     _num(r.get("fit_seconds"), ".2g")] + [_pct(r.get(k)) for k, _ in HELD_OUT_COLUMNS])
    for label in ("median", "worst"):
        summary = metrics.get(label) or {}
        body.append([f"<b>{label}</b>", "", "", ""] + [_pct(summary.get(k)) for k, _ in HELD_OUT_COLUMNS])
    parts = ["<h1>octoskill: reaching targets never shown</h1>",
             '<p class="muted">Each held-out reach is left out in turn: a DS-GMR model with the reach '
             "targets as context is fitted on the other recordings and reproduced for the held-out "
             "target, then compared with the held-out recording. The baselines get the same "
             "information: the recording whose target is nearest, and a blend of the three nearest in "
             "point space with weights summing to one. End tip: distance from the target at the end; "
             "motion RMS: 3-D distance over the whole motion; both in percent of the held-out arm's "
             "length.</p>",
             f"<p>{len(metrics.get('recordings') or [])} recordings, {len(rows)} held out.</p>",
             _table(header, body)]
    if figure is not None:
        parts.append(_figure(Path(figure), HELD_OUT_CAPTION))
    return _page("octoskill held-out reaches", parts)


def write_report(out, metrics: dict, *, demo, arm, chain, model, reproduction, transfer,
                 experiment, primitives=None, dpi: float | None = None, n_jobs: int | None = None,
                 progress=None) -> list[Path]:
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
    dpi : float, optional
        Resolution of the PNG figures; by default each is drawn as wide as
        the report shows it (:func:`octoskill.plots.figure_dpi`).
    n_jobs : int, optional
        Processes drawing the figures, this one included (the others are
        joblib's loky workers); by default one per core. 1 draws them all in
        this process.
    progress : callable, optional
        Called with each file's name as it is finished (e.g. a progress bar's update).

    Returns
    -------
    list of Path
        Every file written, in report order, ``report.html`` last. Each is
        written through a temporary file and renamed, so none is ever
        half-written. An interrupt (``KeyboardInterrupt`` or any other
        exception) stops the workers before it propagates.

    See Also
    --------
    FigureWork : the same, with figures handed out while the pipeline still computes.
    """
    work = FigureWork(n_jobs=n_jobs, dpi=dpi)
    return work.finish(out, metrics, demo=demo, arm=arm, chain=chain, model=model,
                       reproduction=reproduction, transfer=transfer, experiment=experiment,
                       primitives=primitives, progress=progress)


# ---------------------------------------------------------------------------
# Drawing in worker processes

_VIEW = "interactive view"
#: Report order of the files.
_ORDER = [*FIGURES, _VIEW]
#: Cost of each file in seconds of one core (measured on the synthetic reach),
#: by which the work is shared between this process and the workers.
_COST = {"surfaces.png": 0.6, "primitives.png": 0.55, "animation.gif": 0.4, "robot_surfaces.png": 0.37,
         "tips.png": 0.34, _VIEW: 0.3, "module_parameters.png": 0.2, "tip_error.png": 0.2,
         "smoothing.png": 0.17, "arm_poses.png": 0.15}
#: What each file is drawn from.
_INPUTS = {"smoothing.png": ("demo", "arm"), "surfaces.png": ("chain", "reproduction"),
           "arm_poses.png": ("chain",), "primitives.png": ("primitives",),
           "robot_surfaces.png": ("transfer",), "module_parameters.png": ("transfer", "experiment"),
           "tips.png": ("transfer", "experiment"), "tip_error.png": ("transfer", "experiment"),
           "animation.gif": ("transfer", "experiment"), _VIEW: ("transfer", "experiment")}


def _job(name: str, objects: dict):
    """(function of :mod:`octoskill.plots`, arguments) of one file."""
    o = objects
    policy = _best_policy(o.get("experiment"))[0] if "experiment" in _INPUTS[name] else None
    jobs = {
        "smoothing.png": lambda: ("plot_smoothing", (o["demo"], o["arm"])),
        "surfaces.png": lambda: ("plot_surfaces", ({"demonstration": o["chain"],
                                                    "reproduction": o["reproduction"]},)),
        "arm_poses.png": lambda: ("plot_arm_poses", (o["chain"],)),
        "primitives.png": lambda: ("plot_primitives", (o.get("primitives"),)),
        "robot_surfaces.png": lambda: ("plot_robot_surfaces", (o["transfer"],)),
        "module_parameters.png": lambda: ("plot_module_parameters", (o["transfer"], policy)),
        "tips.png": lambda: ("plot_tips", (o["transfer"], policy)),
        "tip_error.png": lambda: ("plot_errors", (o["experiment"], o["transfer"].reach_floor_pct)),
        "animation.gif": lambda: ("animate", (o["transfer"], policy)),
        _VIEW: lambda: ("interactive_view", (o["transfer"], policy)),
    }
    return jobs[name]()


class FigureWork:
    """The report's figures, each handed to a worker as soon as what it shows exists.

    ``octoskill demo`` creates one at the start: its workers start Python
    while the pipeline computes, and each figure whose inputs are ready
    (:meth:`submit_ready`: the smoothing and the surfaces after the DS-GMR
    fit, the robot's surfaces after the transfer) is drawn on the core the
    pipeline leaves idle. :meth:`finish` draws the rest, this process taking
    its share, moves every file into place and writes ``report.html``.

    Parameters
    ----------
    n_jobs : int, optional
        Processes drawing, this one included; by default one per core.
    dpi : float, optional
        Resolution of the PNG figures; by default each as wide as it is shown.
    near : path, optional
        Files drawn early wait in a temporary directory beside this path
        (``.NAME.figures.*.tmp``; the system's temporary directory if its
        folder does not exist yet). It is removed by :meth:`finish`, by
        :meth:`cancel`, at the end of a ``with`` block, or when this object
        is collected or Python exits.
    """

    def __init__(self, n_jobs: int | None = None, *, dpi: float | None = None, near=None):
        self._processes = _processes(n_jobs)
        self._dpi = dpi
        self._objects = {}
        # Names for the workers not handed over yet, and those handed over.
        # Each worker holds one figure at a time: the next goes when one is
        # done (a queue in loky would be lost, noisily, if it were stopped).
        self._waiting, self._futures = [], {}
        self._stopped = False
        self._lock = threading.Condition()
        near = None if near is None else Path(near).absolute()
        if near is not None and near.parent.is_dir():
            self._staging = Path(tempfile.mkdtemp(prefix=f".{near.name}.figures.", suffix=".tmp",
                                                  dir=near.parent))
        else:
            self._staging = Path(tempfile.mkdtemp(prefix="octoskill-figures-"))
        self._executor, self._warm = None, []
        if self._processes > 1:
            self._executor = _executor(self._processes - 1)
            with _handing_over():  # the workers start here
                self._warm = [self._executor.submit(_warm) for _ in range(self._processes - 1)]
            for future in self._warm:
                future.add_done_callback(_weakly(self._feed))
        # Clean up whatever way the run ends (error, interrupt, exit).
        self._cleanup = weakref.finalize(self, _remove, self._executor, str(self._staging),
                                         self._warm, self._futures)

    def submit_ready(self, **objects) -> list[str]:
        """Hand out every figure whose inputs are now all given; the names handed out.

        Keywords are those of :func:`write_report` (``demo``, ``arm``,
        ``chain``, ``reproduction``, ``primitives``, ``transfer``,
        ``experiment``). Without workers (one process) nothing is handed out
        early: :meth:`finish` draws everything.
        """
        with self._lock:
            self._objects.update({k: v for k, v in objects.items() if v is not None})
            if self._executor is None:
                return []
            ready = [name for name in sorted(_COST, key=lambda n: -_COST[n])
                     if name not in self._futures and name not in self._waiting
                     and all(k in self._objects for k in _INPUTS[name])]
            self._waiting += ready
        self._feed()
        return ready

    def _feed(self, *_) -> None:
        """Hand the next waiting figures to the workers that are free (also a done-callback)."""
        with self._lock:
            # The workers' warm-up counts: never more jobs out than workers (see _remove).
            busy = sum(not f.done() for f in (*self._warm, *self._futures.values()))
            while self._waiting and busy < self._processes - 1 and not self._stopped:
                name = self._waiting.pop(0)
                function, args = _job(name, self._objects)
                try:
                    with _handing_over():  # the job is handed over and recorded, or neither
                        future = self._executor.submit(_draw, name, function, args, str(self._staging),
                                                       self._dpi)
                        self._futures[name] = future
                        future.add_done_callback(_weakly(self._feed))
                except RuntimeError:  # shut down meanwhile (Python exiting)
                    self._stopped = True
                    break
                busy += 1
            self._lock.notify_all()

    def cancel(self) -> None:
        """Stop the workers at once and remove what was drawn."""
        self._stop()

    def __enter__(self) -> FigureWork:
        return self

    def __exit__(self, *exc_info) -> None:
        """Whatever way the block ends (error, interrupt), the workers stop and the drawn files go."""
        self._stop()

    def _stop(self) -> None:
        # Held signals: an interrupt between here and the end of the clean-up
        # would leave the figures' directory behind.
        with signals_deferred():
            with self._lock:
                self._stopped = True
                self._waiting.clear()
            self._cleanup()

    def finish(self, out, metrics: dict, *, progress=None, **objects) -> list[Path]:
        """Draw what is left, move every file into ``out``, write ``report.html``.

        Keywords as for :func:`write_report`; the returned list too.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with self._lock:
            self._objects.update(objects)
        best_method = _best_policy(self._objects.get("experiment"))[1]
        names = [n for n in _ORDER if n != "primitives.png" or self._objects.get("primitives")]
        try:
            done = self._draw_rest(names, progress)
            for name in names:
                if name != _VIEW:
                    shutil.move(self._staging / name, out / name)
        finally:
            self._stop()
        written = [out / name for name in names if name != _VIEW]
        text = _html(metrics, written, best_method, self._objects.get("experiment"), view=done[_VIEW])
        written.append(atomic_write(out / "report.html", text))
        if progress is not None:
            progress("report.html")
        return written

    def _draw_rest(self, names, progress) -> dict:
        with self._lock:
            handed = set(self._futures) | set(self._waiting)
            rest = [name for name in sorted(names, key=lambda n: -_COST[n]) if name not in handed]
            # Share the rest between this process and the workers (what they
            # still have to draw counts as their load), longest first, each
            # to the least loaded.
            loads = [0.0, sum(_COST[n] for n in self._waiting)
                     + sum(_COST[n] for n, f in self._futures.items() if not f.done())]
            mine = []
            for name in rest:
                if self._executor is None or loads[0] <= loads[1] / (self._processes - 1):
                    mine.append(name)
                    loads[0] += _COST[name]
                else:
                    self._waiting.append(name)
                    loads[1] += _COST[name]
            theirs = set(self._futures) | set(self._waiting)
        if self._executor is not None:
            self._feed()
        done = {}
        for name in mine:
            function, args = _job(name, self._objects)
            done[name] = _draw(name, function, args, str(self._staging), self._dpi)[1]
            if progress is not None:
                progress(name)
        reported = set()
        while len(reported) < len(theirs):
            with self._lock:
                while not any(f.done() for n, f in self._futures.items() if n not in reported):
                    self._feed()
                    self._lock.wait(0.5)
                finished = [(n, f) for n, f in self._futures.items() if n not in reported and f.done()]
            for name, future in finished:
                done[name] = future.result()[1]
                reported.add(name)
                if progress is not None:
                    progress(name)
        return done


def _remove(executor, staging: str, warm: list, futures: dict) -> None:
    """Stop the workers (now, mid-figure if need be) and remove the figures' temporary directory.

    Ctrl-C and SIGTERM wait until both are done: an interrupt here would
    leave the directory behind. ``warm`` and ``futures`` are the jobs handed
    out (the warm-ups, the figures by name).
    """
    with signals_deferred():
        if executor is not None:
            _until_taken([*warm, *futures.values()])
            # wait: loky's manager thread must see its workers go before this
            # process does, or it reports their end as an error of its own
            executor.shutdown(wait=True, kill_workers=True)
        shutil.rmtree(staging, ignore_errors=True)


def _until_taken(jobs, timeout: float = 2.0) -> None:
    """Wait until loky's manager thread has taken every job of ``jobs`` (futures) from its queue.

    Stopped with ``kill_workers`` while a job still waits there, that thread
    fails on it (a ``KeyError``, whose traceback would follow a Ctrl-C on
    stderr; 5 in 100 stops right after a hand-over, measured). It takes each
    at once (it runs, or is done) while no more jobs are out than workers,
    as :meth:`FigureWork._feed` keeps it; ``timeout`` (s) bounds the wait.
    """
    deadline = time.monotonic() + timeout
    while any(not (job.running() or job.done()) for job in jobs) and time.monotonic() < deadline:
        time.sleep(0.001)


def _processes(n_jobs) -> int:
    """Processes that draw, this one included: one per core by default (joblib's
    meaning of ``n_jobs``: -1 is every core), never more than there are files."""
    import joblib

    if n_jobs is None:
        n = joblib.cpu_count()
    else:
        n = check_int(n_jobs, "n_jobs")
        if n == 0:
            raise ValueError("n_jobs must be a number of processes, or negative (-1: every core), got 0")
        n = joblib.effective_n_jobs(n)
    return max(1, min(len(_COST), n))


def _executor(workers: int):
    """Worker processes of one :class:`FigureWork`: joblib's process executor (loky).

    Always local processes, whatever joblib backend a caller chose for other
    work: the figures are files in a local directory. Each FigureWork has its
    own, so that stopping it (an interrupt) stops no one else's. Workers
    ignore SIGINT (a Ctrl-C reaches the whole process group): this process
    stops them instead, so that a Ctrl-C prints one line, not one traceback
    per worker.
    """
    from joblib.externals.loky import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)


@contextmanager
def _handing_over():
    """Ctrl-C and SIGTERM held while work is handed to the workers (and they start).

    An interrupt raised inside loky's ``submit`` can leave a job registered
    but never queued: the executor then waits for it for ever when Python
    exits (a Ctrl-C that hangs). The signals' handlers are therefore swapped
    meanwhile (:func:`signals_deferred`): one that arrives, whichever thread
    the system wakes, is raised once the job is handed over. SIGINT is also
    blocked in this thread, and a blocked signal stays blocked across fork
    and exec: a worker started meanwhile never sees a Ctrl-C to the process
    group (which would kill it, still starting Python, with a traceback of
    its own), and its initializer then ignores SIGINT.
    """
    with signals_deferred():  # in the main thread; elsewhere no handler runs
        if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _weakly(method):
    """``method`` as a future's done-callback that does not keep its object alive.

    A bound method held by a future that its object holds is a cycle: the
    object would go only when the cyclic garbage collector runs, in whatever
    thread allocates then; in loky's own, stopping the executor deadlocks.
    """
    ref = weakref.WeakMethod(method)

    def call(*args):
        bound = ref()
        if bound is not None:
            bound(*args)

    return call


def _warm():
    """In a worker: import what the figures need (the modules of the objects they receive)."""
    import octoskill

    from . import plots  # noqa: F401

    for name in ("Demonstration", "ArmMotion", "LinkChain", "DSGMR", "Transfer", "ExperimentResult"):
        getattr(octoskill, name)
    return os.getpid()


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _draw(name: str, function: str, args: tuple, out: str, dpi):
    """One job, in a worker: draw ``name`` into ``out``; (name, the view's HTML or None)."""
    from . import plots  # here, not at the top: importing this module stays cheap

    path = Path(out) / name
    if function == "interactive_view":
        return name, _view_html(plots.interactive_view(*args))
    if function == "animate":  # writes its file itself
        transfer, policy = args
        plots.animate(transfer, path, policy)
        return name, None
    fig = getattr(plots, function)(*args)
    atomic_savefig(fig, path, plots.figure_dpi(fig) if dpi is None else dpi)
    return name, None


def _view_html(figure: dict) -> str:
    """The interactive view as an HTML fragment with plotly's JavaScript inlined (no CDN)."""
    import plotly.io as pio

    return pio.to_html(figure, include_plotlyjs=True, full_html=False, validate=False,
                       auto_play=False, div_id="view3d", default_height="680px",
                       config={"displaylogo": False, "responsive": True,
                               "toImageButtonOptions": {"filename": "octoskill-view"}})
