"""The whole paper in one call: imitation, transfer, refinement, report.

:func:`run_demo` is what ``octoskill demo`` runs, with every setting at
its default (:mod:`octoskill.defaults`); every stage is timed. Besides the
metrics, figures and report it saves the octopus model (``model.npz``,
:meth:`DSGMR.save`) and the best refined RWR policy (``policy.npz``,
:meth:`RobotPolicy.save`).
"""

from __future__ import annotations

import json
import platform
import time
from contextlib import nullcontext

import numpy as np

from ._files import atomic_write, check_out_dir, output_directory
from ._validation import check_int
from .data import Demonstration, load_demonstration, synthetic_reach
from .defaults import EXPERIMENT, REFINEMENT
from .dsgmr import DSGMR
from .experiment import run_experiment
from .link_chain import decompose
from .policy import RobotPolicy
from .robot import StiffFlop
from .robot_transfer import check_mount, check_scale, transfer
from .smoothing import smooth

__all__ = ["run_demo", "imitation_errors", "MODEL_FILE", "POLICY_FILE"]

#: Names of the saved octopus model and robot policy in the output directory.
MODEL_FILE, POLICY_FILE = "model.npz", "policy.npz"

def imitation_errors(chain, reproduction) -> dict:
    """RMS and max 3-D distance between two link chains' points, % of arm length."""
    e = np.linalg.norm(reproduction.positions() - chain.positions(), axis=2)
    length = chain.arm_length
    return dict(rms_pct=float(100 * np.sqrt((e**2).mean()) / length),
                max_pct=float(100 * e.max() / length))


def run_demo(data=None, out="octoskill-out", *, runs: int = EXPERIMENT["n_runs"],
             iterations: int = REFINEMENT["n_iter"], seed: int = 0,
             force: bool = False, progress: bool = False, figures: bool = True,
             robot: StiffFlop | None = None, scale="auto", mount="auto") -> dict:
    """Run the whole pipeline; write ``metrics.json``, ``model.npz``, ``policy.npz``, figures, report.

    Parameters
    ----------
    data : path or Demonstration, optional
        A recording (``.npz``, ``.csv``, ``.mat``); the embedded synthetic
        reach by default.
    out : path
        Output directory; a non-empty one is refused unless ``force``.
    runs, iterations : int
        Refinement runs per method and iterations per run.
    seed : int
        Seed of every random step.
    force : bool
        Write into a non-empty directory: the files of this run replace those
        of the same names, every other file in it is kept.
    progress : bool
        Show progress bars on stderr: the stages, the refinement's rollouts, the figures.
    figures : bool
        Also draw the figures and the HTML report.
    robot : StiffFlop, optional
        The robot to transfer to; ``StiffFlop()`` (the paper's two 5 cm
        modules) by default.
    scale : {"auto", "lengths"} or float
        The arm's scale on the robot, see :func:`octoskill.transfer`.
    mount : {"auto", "fixed"} or array_like, shape (3, 3)
        How the robot's base is turned, see :func:`octoskill.transfer`.

    Returns
    -------
    dict
        The metrics written to ``metrics.json``.

    Notes
    -----
    Everything is written into a temporary directory beside ``out``, which
    becomes ``out`` in one move at the end (:func:`octoskill._files.output_directory`):
    an interrupt or an error leaves ``out`` as it was, and no temporary files.
    """
    runs = check_int(runs, "runs", minimum=1)
    iterations = check_int(iterations, "iterations", minimum=0)
    seed = check_int(seed, "seed", minimum=0)
    if robot is not None and not isinstance(robot, StiffFlop):  # said before the work, not after it
        raise TypeError(f"robot must be a StiffFlop, got {type(robot).__name__}")
    scale, mount = check_scale(scale), check_mount(mount)
    out = check_out_dir(out, force)
    figure_work = nullcontext()
    if figures:
        from .report import FigureWork
        # Workers start now and draw each figure once what it shows exists, on
        # the core the pipeline leaves idle (the DS-GMR fit keeps one busy);
        # an error or interrupt stops them at once, where the block ends.
        figure_work = FigureWork(near=out)
    with figure_work as work:
        seconds = {}
        clock = time.perf_counter()
        stages = _StageBar(progress, figures)

        def lap(stage):
            nonlocal clock
            now = time.perf_counter()
            seconds[stage] = round(now - clock, 4)
            clock = now
            stages.done(stage)

        if data is None:
            demo = synthetic_reach(seed=seed)
        elif isinstance(data, Demonstration):
            demo = data
        else:
            demo = load_demonstration(data)
        lap("data")
        arm = smooth(demo)
        lap("smoothing")
        chain = decompose(arm)
        roundtrip = float(np.abs(chain.positions() - arm.positions).max())
        lap("link_chain")
        model = DSGMR(random_state=seed).fit(chain)
        reproduction = model.reproduce()
        imitation = imitation_errors(chain, reproduction)
        # The paper's starts, for comparison: at rest on the attractor, and integrated along s.
        imitation["attractor"] = imitation_errors(chain, model.reproduce(initial="attractor"))
        imitation["integrate_s"] = imitation_errors(chain, model.reproduce(initial="integrate-s"))
        lap("dsgmr")
        if work:
            from .primitives import bend_propagation, combine, elongation
            bend, stretch = bend_propagation(), elongation()
            work.submit_ready(demo=demo, arm=arm, chain=chain, reproduction=reproduction,
                              primitives={"bend propagation": bend, "elongation": stretch,
                                          "bend + 0.5 elongation": combine({bend: 1.0, stretch: 0.5})})
        tr = transfer(chain, robot, scale=scale, mount=mount, random_state=seed)
        lap("transfer")
        if work:
            work.submit_ready(transfer=tr)
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=runs * (REFINEMENT["n_init"] + iterations) * len(EXPERIMENT["methods"]),
                       desc="refinement rollouts", unit="rollout", leave=False, position=1)
        exp = run_experiment(tr.problem, n_runs=runs, n_iter=iterations, random_state=seed,
                             progress=bar.update if bar else None)
        if bar:
            bar.close()
        summary = exp.summary()
        lap("refinement")

        metrics = {
            "arm_length_m": float(arm.arm_length),
            "data": {"name": getattr(demo, "name", None), "n_frames": int(demo.n_frames),
                     "points_per_frame": [int(np.min(demo.n_points)), int(np.max(demo.n_points))],
                     "duration_s": float(demo.duration)},
            "smoothing": {"rms_pct": float(arm.residual_rms_pct), "max_pct": float(arm.residual_max_pct),
                          "basis": arm.basis, "degree": arm.degree, "knots": arm.knots, "base": arm.base},
            "chain_roundtrip_max_m": roundtrip,
            "imitation": {**imitation, "n_components": model.n_components_, "kp": model.kp_,
                          "layout": model.layout, "grid_cells": model.grid_cells_, "initial": model.initial},
            "robot": tr.robot.settings(),  # lengths in metres, angles in radians
            "transfer": {"initial_tip_error_pct": tr.initial_tip_error_pct,
                         "extraction_tip_error_pct": tr.extraction_error_pct,
                         "reach_floor_pct": tr.reach_floor_pct,
                         "reach_gaps_pct": tr.reach_gaps_pct.tolist(),  # at t = 0.2, 0.5, 1
                         "shape_error_pct": tr.shape_error_pct,
                         "method": tr.method, "scale": tr.scale, "length_scale": tr.length_scale,
                         "mount": tr.mount.tolist(), "mount_deg": tr.mount_deg,
                         "projected_time_steps": tr.n_projected,
                         "policy": {"layout": tr.model.layout, "n_components": tr.model.n_components_,
                                    "grid_cells": tr.model.grid_cells_,
                                    "cells_t_tried": None if tr.policy_selection is None
                                    else [sel["cells"][1] for sel in tr.policy_selection]}},
            "refinement": {m: {k: v for k, v in s.items() if k != "violations"} for m, s in summary.items()},
            "constraint_violations": int(sum(s["violations"] for s in summary.values())),
            "n_runs": runs, "n_iterations": iterations, "seed": seed,
            "versions": _versions(),
        }
        best = min(exp.runs["rwr"], key=lambda r: r.error_pct[-1])
        with output_directory(out, force=force) as tmp:  # out itself changes only at the end
            model.save(tmp / MODEL_FILE)
            RobotPolicy.from_transfer(tr, best).save(tmp / POLICY_FILE)
            if figures:
                from .report import FIGURES
                bar = None
                if progress:
                    from tqdm.auto import tqdm
                    # the figures, the interactive view and the page itself
                    bar = tqdm(total=len(FIGURES) + 2, desc="figures and report", unit="file",
                               leave=False, position=1)
                try:
                    work.finish(tmp, metrics, experiment=exp, progress=(lambda name: bar.update()) if bar else None)
                finally:
                    if bar:
                        bar.close()
                lap("report")
            stages.close()
            seconds["total"] = round(sum(seconds.values()), 4)
            metrics["seconds"] = seconds
            atomic_write(tmp / "metrics.json", json.dumps(metrics, indent=2).encode())
        return metrics


class _StageBar:
    """A progress bar over the demo's stages, naming the one running (tqdm, on stderr)."""

    NAMES = {"data": "data", "smoothing": "smoothing", "link_chain": "link chain", "dsgmr": "DS-GMR",
             "transfer": "transfer", "refinement": "refinement", "report": "figures and report"}

    def __init__(self, show: bool, figures: bool):
        self._order = list(self.NAMES)[:None if figures else -1]
        self._bar = None
        if show:
            from tqdm.auto import tqdm
            self._bar = tqdm(total=len(self._order), unit="stage", leave=False, position=0,
                             bar_format="{desc} |{bar}| {n}/{total} stages")
            self._name(0)

    def _name(self, k: int):
        self._bar.set_description_str(f"octoskill demo: {self.NAMES[self._order[k]]}")

    def done(self, stage: str):
        if self._bar is None:
            return
        following = self._order.index(stage) + 1
        self._bar.update()
        if following < len(self._order):
            self._name(following)

    def close(self):
        if self._bar is not None:
            self._bar.close()


def _versions() -> dict:
    import sklearn

    from . import __version__
    return {"octoskill": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "scikit-learn": sklearn.__version__}
