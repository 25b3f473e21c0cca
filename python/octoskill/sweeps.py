"""Sweeps: a grid of settings x seeds x recordings through the pipeline, as one tidy table.

A *setting* names the function argument it sets, as ``"stage.argument"``:

========== ================================================================
stage      the call it goes to
========== ================================================================
smooth     :func:`octoskill.smooth` (``smooth.degree``, ``smooth.base``, ...)
dsgmr      :class:`octoskill.DSGMR` (``dsgmr.n_components``, ``dsgmr.kp``, ...)
robot      :class:`octoskill.StiffFlop`, the robot the transfer goes to
           (``robot.n_modules``, ``robot.module_length``, ...; the paper's by default)
transfer   :func:`octoskill.transfer` (``transfer.method``, ``transfer.gamma``, ...)
refine     :func:`octoskill.refine` (``refine.method``, ``refine.sigma_init``, ...)
========== ================================================================

Every combination of the grid's values runs for every seed and recording;
the seed is the ``random_state`` of DS-GMR, the transfer and the
refinement. The pipeline runs as far as the last stage a setting names (at
least to DS-GMR; ``until=`` to go further). Each run is one joblib task, so
``n_jobs`` or a ``joblib.parallel_config`` backend (``"dask"`` on a cluster)
spreads them; the numbers depend only on the settings, the seed and the
recording.

Recordings are file paths (``.npz``, ``.csv``, ``.mat``) or names of
built-in data, ``"SOURCE:NAME"``: ``"synthetic:3"`` is
``synthetic_reach(seed=3)``; ``"datasets:sim-03"`` and
``"datasets:sim-03 (tracked)"`` are members of
``octoskill.datasets.reaches()`` / ``reaches(tracked=True)``. A new source
is one entry of :data:`SOURCES`.

The table has one row per run: ``recording``, ``seed``, one column per
setting, then the metrics (:data:`METRICS`).
"""

from __future__ import annotations

import csv
import inspect
import io
import itertools
import json
import math
import numbers
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ._validation import check_choice, check_int, one_line, show

__all__ = ["sweep", "SweepResult", "SOURCES", "METRICS", "STAGES", "load_config"]

STAGES = ("smooth", "dsgmr", "transfer", "refine")
#: What a setting may name: the stages and, for the transfer, its robot.
_SETTING_STAGES = ("smooth", "dsgmr", "robot", "transfer", "refine")

#: Metrics of a run, in table order; a stage's metrics are NaN when it did not run.
METRICS = (
    "smoothing.rms_pct",        # fit residual against the raw points, % of arm length
    "smoothing.degree",         # the surface degree used (chosen by CV with smooth.degree = "auto")
    "imitation.rms_pct",        # DS-GMR reproduction against the smoothed arm, % of arm length
    "imitation.max_pct",
    "transfer.tip_error_pct",   # robot tip error before refinement, %
    "transfer.reach_floor_pct",  # the least tip error within the robot's limits, % (0: every target reached)
    "transfer.shape_error_pct",  # the robot's module ends from the arm, % of arm length (NaN: one module)
    "refine.tip_error_pct",     # best tip error after the last iteration, %
    "seconds",                  # wall time of the run
)


def _synthetic(name: str):
    from .data import synthetic_reach

    try:
        seed = int(name)
    except ValueError:
        raise ValueError(f"recordings: 'synthetic:{name}' must name a seed, e.g. 'synthetic:0'") from None
    return synthetic_reach(seed=seed)


def _dataset(name: str):
    from . import datasets

    demos = datasets.reaches(tracked=name.endswith("(tracked)"))
    for d in demos:
        if d.name == name:
            return d
    raise ValueError(f"recordings: 'datasets:{name}' is not a member of octoskill.datasets.reaches(); "
                     f"members are {demos[0].name!r} ... {demos[-1].name!r}, with ' (tracked)' for "
                     "the tracker-like variants")


#: Built-in recordings: ``"SOURCE:NAME"`` -> ``SOURCES[SOURCE](NAME)``, a Demonstration.
SOURCES = {"synthetic": _synthetic, "datasets": _dataset}


def _stage_targets():
    from . import DSGMR, StiffFlop, refine, smooth, transfer

    return {"smooth": smooth, "dsgmr": DSGMR, "robot": StiffFlop, "transfer": transfer, "refine": refine}


# Arguments a sweep sets itself (or that make no sense in a table).
_RESERVED = {"smooth": {"demo"}, "dsgmr": {"random_state"}, "robot": set(),
             "transfer": {"chain_or_model", "robot", "context", "random_state"},
             "refine": {"problem", "random_state", "seeds", "progress", "run"}}


def _check_grid(grid) -> list[dict]:
    """``grid`` (dict of setting -> values, or list of such dicts of scalars) -> list of settings."""
    if isinstance(grid, dict):
        keys = list(grid)
        values = []
        for k in keys:
            v = grid[k]
            if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
                raise TypeError(f"grid[{k!r}] must be a list of values, got {type(v).__name__}")
            v = list(v)
            if not v:
                raise ValueError(f"grid[{k!r}] must hold at least one value")
            values.append(v)
        settings = [dict(zip(keys, combo)) for combo in itertools.product(*values)]
    elif isinstance(grid, (list, tuple)):
        if not all(isinstance(g, dict) for g in grid):
            raise TypeError("grid must be a dict of setting -> list of values, or a list of dicts")
        settings = [dict(g) for g in grid]
    else:
        raise TypeError(f"grid must be a dict of setting -> list of values, or a list of dicts, "
                        f"got {type(grid).__name__}")
    if not settings:
        raise ValueError("grid must hold at least one setting")
    targets = _stage_targets()
    for setting in settings:
        for key, value in setting.items():
            if not isinstance(key, str) or key.count(".") != 1:
                raise ValueError(f"grid: a setting is named 'stage.argument' with stage one of "
                                 f"{', '.join(_SETTING_STAGES)}; got {key!r}")
            stage, arg = key.split(".")
            if stage not in _SETTING_STAGES:
                raise ValueError(f"grid: {key!r}: stage must be one of {', '.join(_SETTING_STAGES)}")
            params = inspect.signature(targets[stage]).parameters
            allowed = [p for p in params if p not in _RESERVED[stage] and p != "self"
                       and params[p].kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)]
            if arg not in allowed:
                raise ValueError(f"grid: {key!r}: {arg!r} is not an argument a sweep can set on {stage}; "
                                 f"it takes {', '.join(allowed)}")
            if isinstance(value, (list, tuple)) and value and all(
                    isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value):
                # A tuple of numbers (a JSON list), e.g. dsgmr.n_components = [16, 28] grid cells.
                setting[key] = value = tuple(value)
            elif not (value is None or isinstance(value, (str, bool, numbers.Real))):
                raise TypeError(f"grid: {key!r}: values must be numbers, strings, booleans, lists of "
                                f"numbers or None, got {type(value).__name__}")
    return settings


def _check_recordings(recordings) -> list[str]:
    if isinstance(recordings, (str, os.PathLike)):
        recordings = [recordings]
    try:
        recordings = [os.fspath(r) if isinstance(r, os.PathLike) else r for r in recordings]
    except TypeError:
        raise TypeError(f"recordings must be a list of file paths or 'SOURCE:NAME' strings, "
                        f"got {type(recordings).__name__}") from None
    if not recordings:
        raise ValueError("recordings must name at least one recording")
    for r in recordings:
        if not isinstance(r, str):
            raise TypeError(f"recordings must be file paths or 'SOURCE:NAME' strings, got {type(r).__name__}")
        source = r.split(":", 1)[0] if ":" in r else None
        if source in SOURCES:
            continue
        if not Path(r).is_file():
            raise FileNotFoundError(f"recordings: {r!r} is neither a file nor a built-in recording "
                                    f"({', '.join(f'{s}:NAME' for s in SOURCES)})")
    return recordings


@lru_cache(maxsize=16)
def _recording(spec: str):
    source, _, name = spec.partition(":")
    if source in SOURCES and name:
        return SOURCES[source](name)
    from .data import load_demonstration

    return load_demonstration(spec)


@lru_cache(maxsize=16)
def _smoothed(spec: str, smooth_items: tuple):
    from . import decompose, smooth

    arm = smooth(_recording(spec), **dict(smooth_items))
    return arm, decompose(arm)


def _run(spec: str, setting: dict, seed: int, until: str) -> dict:
    """One run of the pipeline; returns its row of the table (without the setting columns)."""
    from . import DSGMR, StiffFlop, refine, transfer
    from .pipeline import imitation_errors

    t0 = time.perf_counter()
    by_stage = {s: {} for s in _SETTING_STAGES}
    for key, value in setting.items():
        stage, arg = key.split(".")
        by_stage[stage][arg] = value
    row = dict.fromkeys(METRICS, math.nan)
    arm, chain = _smoothed(spec, tuple(sorted(by_stage["smooth"].items())))
    row["smoothing.rms_pct"] = arm.residual_rms_pct
    row["smoothing.degree"] = arm.degree
    model = DSGMR(**{**by_stage["dsgmr"], "random_state": seed}).fit(chain)
    imitation = imitation_errors(chain, model.reproduce())
    row["imitation.rms_pct"], row["imitation.max_pct"] = imitation["rms_pct"], imitation["max_pct"]
    if STAGES.index(until) >= STAGES.index("transfer"):
        tr = transfer(chain, StiffFlop(**by_stage["robot"]), **{**by_stage["transfer"], "random_state": seed})
        row["transfer.tip_error_pct"] = float(tr.initial_tip_error_pct)
        row["transfer.reach_floor_pct"] = tr.reach_floor_pct
        shape = tr.shape_error_pct  # a property that computes
        row["transfer.shape_error_pct"] = math.nan if shape is None else shape
        if until == "refine":
            res = refine(tr.problem, **{**by_stage["refine"], "random_state": seed})
            row["refine.tip_error_pct"] = float(res.error_pct[-1])
    row["seconds"] = time.perf_counter() - t0
    return row


@dataclass
class SweepResult:
    """The table of a sweep: one row per (recording, setting, seed).

    Attributes
    ----------
    rows : list of dict
        Column -> value; columns are :attr:`columns`.
    settings : list of str
        The setting columns, in grid order.
    """

    rows: list
    settings: list
    files: dict = field(default_factory=dict)

    @property
    def columns(self) -> list:
        """``recording``, ``seed``, the settings, then :data:`METRICS`."""
        return ["recording", "seed", *self.settings, *METRICS]

    def column(self, name: str) -> np.ndarray:
        """One column as an array (object dtype for settings and recordings)."""
        if name not in self.columns:
            raise ValueError(f"name must be one of {', '.join(self.columns)}; got {name!r}")
        values = [r[name] for r in self.rows]
        return np.array(values, dtype=float if name in METRICS else object)

    def to_csv(self) -> str:
        """The table as CSV text (header line, then one line per run)."""
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow(["" if r[c] is None else r[c] for c in self.columns])
        return out.getvalue()

    def table(self, metric: str = "imitation.rms_pct", rows: str | None = None, columns: str | None = None,
              *, stat: str = "mean", digits: int = 3) -> str:
        """A Markdown table of ``stat`` of ``metric`` over seeds and recordings, per setting.

        Parameters
        ----------
        metric : str
            One of :data:`METRICS`.
        rows, columns : str, optional
            Settings whose values label the rows and the columns (default:
            the first and second setting that takes more than one value;
            without a second, one column).
        stat : {"mean", "median", "max", "min", "std"}
        digits : int
            Significant digits.
        """
        metric = check_choice(metric, "metric", METRICS)
        stat = check_choice(stat, "stat", ("mean", "median", "max", "min", "std"))
        digits = check_int(digits, "digits", minimum=1)
        # By default the axes are the settings that vary, in grid order.
        varying = [k for k in self.settings if len(_unique([r[k] for r in self.rows])) > 1] or self.settings[:1]
        rows = rows if rows is not None else (varying[0] if varying else None)
        columns = columns if columns is not None else next((k for k in varying if k != rows), None)
        for name, key in (("rows", rows), ("columns", columns)):
            if key is not None and key not in self.settings:
                raise ValueError(f"{name} must be one of the settings {self.settings}; got {key!r}")
        r_vals = _unique([r[rows] for r in self.rows]) if rows else [None]
        c_vals = _unique([r[columns] for r in self.rows]) if columns else [None]
        fn = getattr(np, stat)
        head = f"| {rows or ''} \\ {columns} |" if columns else f"| {rows or ''} |"
        lines = [head + "".join(f" {c} |" if columns else f" {metric} |" for c in c_vals),
                 "|---|" + "---|" * len(c_vals)]
        for rv in r_vals:
            cells = []
            for cv in c_vals:
                vals = [r[metric] for r in self.rows
                        if (rows is None or r[rows] == rv) and (columns is None or r[columns] == cv)]
                vals = np.array([v for v in vals if not math.isnan(v)], dtype=float)
                cells.append(f"{fn(vals):.{digits}g}" if vals.size else "")
            lines.append(f"| {rv} |" + "".join(f" {c} |" for c in cells))
        return "\n".join(lines)

    def figure(self, metric: str = "imitation.rms_pct"):
        """A matplotlib figure: ``metric`` per setting, mean over seeds and recordings, with their range."""
        import matplotlib.pyplot as plt

        metric = check_choice(metric, "metric", METRICS)
        labels, means, lo, hi = [], [], [], []
        keys = _unique([tuple(r[s] for s in self.settings) for r in self.rows])
        for key in keys:
            vals = np.array([r[metric] for r in self.rows if tuple(r[s] for s in self.settings) == key])
            vals = vals[~np.isnan(vals)]
            labels.append(", ".join(f"{s.split('.')[1]}={v}" for s, v in zip(self.settings, key)) or "defaults")
            m = vals.mean() if vals.size else np.nan
            means.append(m)
            lo.append(m - vals.min() if vals.size else 0.0)
            hi.append(vals.max() - m if vals.size else 0.0)
        fig, ax = plt.subplots(figsize=(max(5.0, 0.35 * len(keys) + 2), 3.6), layout="constrained")
        x = np.arange(len(keys))
        ax.errorbar(x, means, yerr=[lo, hi], fmt="o", capsize=3)
        ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(metric)
        n_seeds = len(_unique([r["seed"] for r in self.rows]))
        n_rec = len(_unique([r["recording"] for r in self.rows]))
        ax.set_title(f"{metric}: mean and range over {n_seeds} seed(s) x {n_rec} recording(s)", fontsize=9)
        ax.grid(alpha=0.3)
        return fig


def _unique(values):
    out = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def sweep(grid, recordings=("synthetic:0",), seeds=(0,), *, until: str | None = None, n_jobs=None,
          out=None, overwrite: bool = False, figure_metric: str = "imitation.rms_pct") -> SweepResult:
    """Run every setting of ``grid`` for every seed and recording.

    Parameters
    ----------
    grid : dict of str -> list, or list of dict
        ``{"dsgmr.n_components": [6, 15], "dsgmr.kp": [200, 600]}`` runs the
        4 combinations; a list of dicts runs exactly those settings. Keys
        are ``"stage.argument"`` (see the module notes); values are numbers,
        strings, booleans or None.
    recordings : sequence of str or path
        File paths or built-in names (``"synthetic:0"``, ``"datasets:sim-03"``).
    seeds : sequence of int
        ``random_state`` of every random step of a run.
    until : {"dsgmr", "transfer", "refine"}, optional
        Last stage to run; default: the last stage any setting names, at least "dsgmr".
    n_jobs : int, optional
        joblib workers; ``None`` runs here, or on every worker of a backend
        chosen with ``joblib.parallel_config`` (see :func:`octoskill.run_experiment`).
    out : path, optional
        Directory to write ``sweep.csv``, ``sweep.parquet`` (with pyarrow
        installed) and ``sweep.png`` into; it is created if missing. Existing
        files of those names are replaced only with ``overwrite``.
    overwrite : bool
        Replace existing output files.
    figure_metric : str
        Metric drawn in ``sweep.png``.

    Returns
    -------
    SweepResult
        ``files`` maps "csv", "parquet", "png" to the paths written.
    """
    from joblib import Parallel, delayed

    from .experiment import parallel_jobs

    settings = _check_grid(grid)
    recordings = _check_recordings(recordings)
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        seeds = [seeds]
    try:
        seeds = [check_int(s, "seeds", minimum=0) for s in seeds]
    except TypeError:
        raise TypeError(f"seeds must be a list of non-negative integers, got [{', '.join(show(s) for s in seeds)}]") from None
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    # A robot setting is the transfer's.
    named = [k.split(".")[0].replace("robot", "transfer") for s in settings for k in s]
    last = max([STAGES.index(s) for s in named] + [STAGES.index("dsgmr")])
    if until is None:
        until = STAGES[last]
    until = check_choice(until, "until", STAGES[1:])
    if STAGES.index(until) < last:
        raise ValueError(f"until={until!r} stops before a stage the grid sets ({STAGES[last]})")
    if n_jobs is not None:
        n_jobs = check_int(n_jobs, "n_jobs")
        if n_jobs == 0:
            raise ValueError("n_jobs must be a positive number of workers, -1 for all, or None")
    if not isinstance(overwrite, bool):
        raise TypeError(f"overwrite must be True or False, got {type(overwrite).__name__}")
    figure_metric = check_choice(figure_metric, "figure_metric", METRICS)
    files = _out_files(out, overwrite) if out is not None else {}

    columns = _unique([k for s in settings for k in s])
    # Workers (another process, another machine's working directory) get absolute paths;
    # the table keeps what the user wrote.
    where = {r: r if r.split(":", 1)[0] in SOURCES and ":" in r else str(Path(r).resolve())
             for r in recordings}
    tasks = [(rec, setting, seed) for rec in recordings for setting in settings for seed in seeds]
    jobs = parallel_jobs(n_jobs)
    if jobs is None:
        results = [_run(where[rec], setting, seed, until) for rec, setting, seed in tasks]
    else:
        results = Parallel(n_jobs=jobs)(delayed(_run)(where[rec], setting, seed, until)
                                        for rec, setting, seed in tasks)
    rows = []
    for (rec, setting, seed), metrics in zip(tasks, results):
        rows.append({"recording": rec, "seed": seed, **{c: setting.get(c) for c in columns}, **metrics})
    result = SweepResult(rows=rows, settings=columns)
    if files:
        _write(result, files, overwrite, figure_metric)
    return result


def _out_files(out, overwrite) -> dict:
    try:
        out = Path(os.fspath(out))
    except TypeError:
        raise TypeError(f"out must be a path, got {type(out).__name__}") from None
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a directory")
    files = {"csv": out / "sweep.csv", "png": out / "sweep.png"}
    try:
        import pyarrow  # noqa: F401
        files["parquet"] = out / "sweep.parquet"
    except ImportError:
        pass
    if not overwrite:
        taken = [str(p) for p in files.values() if p.exists()]
        if taken:
            raise FileExistsError(f"out: {', '.join(taken)} exist(s); pass overwrite=True (--force) to replace")
    return files


def _write(result: SweepResult, files: dict, overwrite: bool, figure_metric: str) -> None:
    from ._files import atomic_savefig, atomic_write
    from .plots import DPI

    files["csv"].parent.mkdir(parents=True, exist_ok=True)
    atomic_write(files["csv"], result.to_csv(), overwrite=overwrite)
    if "parquet" in files:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({c: [None if (isinstance(v, float) and math.isnan(v)) else v for v in
                              (r[c] for r in result.rows)] for c in result.columns})
        atomic_write(files["parquet"], lambda fh: pq.write_table(table, fh), overwrite=overwrite)
    atomic_savefig(result.figure(figure_metric), files["png"], DPI)
    result.files = {k: str(v) for k, v in files.items()}


# ---------------------------------------------------------------------------
# Configuration files (``octoskill sweep CONFIG``)

_CONFIG_KEYS = {"grid", "recordings", "seeds", "until", "tables", "figure_metric"}


def load_config(path) -> dict:
    """Read a sweep configuration (``.json`` or ``.toml``) and check its keys.

    The file holds ``grid`` (required), ``recordings``, ``seeds``, ``until``,
    ``figure_metric`` (the arguments of :func:`sweep`) and ``tables``: a list
    of ``{"metric": ..., "rows": ..., "columns": ..., "stat": ...}`` for
    :meth:`SweepResult.table`, printed after the run.
    """
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"no sweep configuration at {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            config = json.loads(path.read_text(encoding="utf-8"))
        elif suffix == ".toml":
            try:
                import tomllib
            except ImportError:  # Python < 3.11
                try:
                    import tomli as tomllib
                except ImportError:
                    raise ValueError(f"{path}: reading TOML needs Python 3.11 or the tomli package; "
                                     "use a .json configuration") from None
            config = tomllib.loads(path.read_text(encoding="utf-8"))
        else:
            raise ValueError(f"{path}: a sweep configuration is a .json or .toml file")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    except Exception as exc:
        if type(exc).__name__ == "TOMLDecodeError":
            raise ValueError(f"{path}: not valid TOML ({one_line(exc)})") from None
        raise
    if not isinstance(config, dict):
        raise ValueError(f"{path}: the configuration must be an object with a 'grid'")
    unknown = sorted(set(config) - _CONFIG_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; "
                         f"a sweep configuration holds {', '.join(sorted(_CONFIG_KEYS))}")
    if "grid" not in config:
        raise ValueError(f"{path}: no 'grid' (settings -> lists of values)")
    tables = config.get("tables", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ValueError(f"{path}: 'tables' must be a list of {{metric, rows, columns, stat}} objects")
    for t in tables:
        bad = sorted(set(t) - {"metric", "rows", "columns", "stat", "digits"})
        if bad:
            raise ValueError(f"{path}: a table takes metric, rows, columns, stat, digits; got {bad}")
    return config


def run_config(config_path, out, *, n_jobs=None, force: bool = False, quiet: bool = False) -> SweepResult:
    """What ``octoskill sweep CONFIG`` runs: the sweep, its files in ``out`` and its tables on stdout.

    Each table is printed as Markdown under the command that made it, so it
    can be pasted into a document as it stands.
    """
    import sys

    config = load_config(config_path)
    kwargs = {k: config[k] for k in ("recordings", "seeds", "until", "figure_metric") if k in config}
    tables = config.get("tables", [])
    # Check the tables' names before the work, not after it.
    settings = _unique([k for s in _check_grid(config["grid"]) for k in s])
    for t in tables:
        check_choice(t.get("metric", "imitation.rms_pct"), "tables: metric", METRICS)
        for key in ("rows", "columns"):
            if t.get(key) is not None and t[key] not in settings:
                raise ValueError(f"{config_path}: tables: {key} must be one of the settings {settings}; "
                                 f"got {t[key]!r}")
    result = sweep(config["grid"], out=out, n_jobs=n_jobs, overwrite=force, **kwargs)
    if not quiet:
        lines = []
        for t in tables:
            lines += [f"`octoskill sweep {config_path}`: {t.get('stat', 'mean')} of "
                      f"{t.get('metric', 'imitation.rms_pct')} over {len(_unique(result.column('seed')))} "
                      f"seed(s) x {len(_unique(result.column('recording')))} recording(s)", "",
                      result.table(**t), ""]
        lines.append(f"{len(result.rows)} runs; wrote {', '.join(result.files.values())}")
        sys.stdout.write("\n".join(lines) + "\n")
    return result
