"""octoskill: teach continuum robots by demonstration.

An octopus arm's reaching motion is encoded as a statistical dynamical
system (DS-GMR over arm index s and time t) and transferred to a robot of
constant-curvature modules (STIFF-FLOP), then refined by reward-weighted
self-improvement (Malekzadeh, Calinon, Bruno & Caldwell, 2014).

Pipeline: :func:`load_demonstration` / :func:`synthetic_reach` ->
:func:`smooth` -> :func:`decompose` (:class:`LinkChain`) -> :class:`DSGMR`
-> :func:`transfer` (:class:`StiffFlop`) -> :func:`refine` /
:func:`run_experiment` -> ``octoskill demo``.
"""

__version__ = "0.1.0"

from . import primitives
from .attractor import attractor, integrate
from .data import Demonstration, load_demonstration, save_demonstration, synthetic_reach
from .dsgmr import DSGMR
from .experiment import ExperimentResult, run_experiment
from .gmr import gmr
from .link_chain import LinkChain, decompose
from .refinement import RefinementResult, refine
from .robot import StiffFlop, cc_transform
from .smoothing import ArmMotion, smooth
from .transfer import RefinementProblem, RobotPolicy, Transfer, transfer

__all__ = [
    "ArmMotion", "DSGMR", "Demonstration", "ExperimentResult", "LinkChain", "RefinementProblem",
    "RefinementResult", "RobotPolicy", "StiffFlop", "Transfer", "attractor", "cc_transform",
    "decompose", "gmr", "integrate", "load_demonstration", "primitives", "refine", "run_experiment",
    "save_demonstration", "smooth", "synthetic_reach", "transfer",
]
