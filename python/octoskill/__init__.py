"""octoskill: teach continuum robots by demonstration.

An octopus arm's reaching motion is encoded as a statistical dynamical
system (DS-GMR over arm index s and time t) and transferred to a robot of
constant-curvature modules (STIFF-FLOP), then refined by reward-weighted
self-improvement (Malekzadeh, Calinon, Bruno & Caldwell, 2014).

Pipeline: :func:`load_demonstration` / :func:`synthetic_reach` ->
:func:`smooth` -> :func:`decompose` (:class:`LinkChain`) -> :class:`DSGMR`
-> :func:`transfer` (:class:`StiffFlop`) -> :func:`refine` /
:func:`run_experiment` -> ``octoskill demo``.

Names are imported on first use, so that ``import octoskill`` stays cheap
(scikit-learn, SciPy and matplotlib load only with what needs them).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Public name -> the module that defines it.
_EXPORTS = {
    "Demonstration": "data", "load_demonstration": "data", "save_demonstration": "data",
    "synthetic_reach": "data",
    "ArmMotion": "smoothing", "smooth": "smoothing",
    "LinkChain": "link_chain", "decompose": "link_chain", "reach_target": "link_chain",
    "attractor": "dynamics", "integrate": "dynamics",
    "gmr": "regression",
    "GaussianMixture": "mixture",
    "DSGMR": "dsgmr", "SurfaceDSGMR": "dsgmr",
    "StiffFlop": "robot", "cc_transform": "robot",
    "RefinementProblem": "problem",
    "Transfer": "robot_transfer", "transfer": "robot_transfer",
    "RobotPolicy": "policy",
    "RefinementResult": "refinement", "refine": "refinement",
    "ExperimentResult": "experiment", "run_experiment": "experiment",
    "sweep": "sweeps",
}

# Submodules reachable as attributes (``octoskill.primitives.bend_propagation()``).
_SUBMODULES = ("primitives", "datasets", "simulate", "generalisation")

__all__ = sorted([*_EXPORTS, "primitives"])


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'octoskill' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted({*globals(), *_EXPORTS, *_SUBMODULES})
