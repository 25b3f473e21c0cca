"""Every default setting of the pipeline, in one place.

The functions' signatures take their defaults from here, ``octoskill demo``
runs with them, and the command line's help prints them; each was chosen by
measurement across the shipped families of recordings (README, "Choosing
the defaults", and the command that produced each table). This module
imports nothing heavy, so that ``octoskill --help`` stays fast.
"""

from __future__ import annotations

__all__ = ["SMOOTHING", "MODEL", "ROBOT", "TRANSFER", "EXTRACTIONS", "ROBOT_MODEL", "REFINEMENT", "EXPERIMENT", "METHODS",
           "EIGEN_SCALES"]

#: :func:`octoskill.smooth`: the paper's 50 x 50 grid; a cubic B-spline
#: surface (degree None: 3 for "bspline", 7 for "legendre") on knots from the
#: data's size, its roughness penalty chosen by REML; the base
#: clamped (its tangent fixed, as on a robot).
SMOOTHING = dict(n_s=50, n_t=50, degree=None, basis="bspline", knots="auto", penalty="auto", base="clamped")

#: :class:`octoskill.DSGMR`: components on a regular (s, t) grid, their number
#: chosen per demonstration, started from the demonstration's own first state;
#: with a context, kernel inputs as wide as the demonstrations' spacing.
MODEL = dict(n_components="auto", kp=600.0, layout="grid", initial="demonstration", width=0.5,
             context_kernel="auto")

#: :class:`octoskill.StiffFlop`: two 5 cm modules (Bruno et al., ICRA 2014).
ROBOT = dict(n_modules=2, module_length=0.05)

#: :func:`octoskill.transfer`: module extraction (the tip first, within the
#: limits); reward bandwidth gamma (1/m); no pull between time steps in the
#: extraction (it costs the arm's shape, ``benches/continuity.py``).
TRANSFER = dict(method="tip", gamma=30.0, continuity=0.0)

#: Module extraction methods of :func:`octoskill.extraction.extract_modules`.
EXTRACTIONS = ("tip", "chord", "base", "journal")

#: The robot's DS-GMR model (:class:`octoskill.SurfaceDSGMR`), whose GMM is the
#: policy that refinement changes: a grid of cells, one per module in s and
#: ``n_components`` in t (:func:`octoskill.transfer`; "auto": the fewest as good
#: as the best by the tip error before refinement), narrow in s so that each
#: cell covers its own module; refinement changes what the cells output.
#: Stiffness kP.
ROBOT_MODEL = dict(n_components="auto", layout="grid", width=(0.05, 0.5), kp=400.0)

#: Refinement methods, in report order.
METHODS = ("rwr", "power", "cmaes")

#: What the policy's eigencomponents are explored in units of
#: (:meth:`octoskill.RefinementProblem.exploration_scale`): the spread of
#: their dimension in the robot data, or within their own component.
EIGEN_SCALES = ("data", "component")

#: :func:`octoskill.refine`: the paper's 20 initial rollouts and 40
#: iterations; M best rollouts kept; exploration annealed with the best
#: rollout's distance from the goals.
#: The initial spread and the minimal exploration (normalised policy units)
#: are each method's own best of six settings tried with the same budget on
#: the same reaches (benches/refinement_tuning.py; CMA-ES has no minimal
#: exploration, its step size is sigma_init); the scale of the
#: eigencomponents, which only a policy of EM components refines, each
#: method's best of twelve settings (the same, ``--policy em``).
REFINEMENT = dict(method="rwr", n_init=20, n_iter=40, n_best=20, anneal=True,
                  sigma_init=dict(rwr=0.05, power=0.02, cmaes=0.01),
                  sigma0=dict(rwr=0.005, power=0.005, cmaes=0.0),
                  eigen_scale=dict(rwr="component", power="component", cmaes="data"))

#: :func:`octoskill.run_experiment`: independent runs per method (the paper's 30).
EXPERIMENT = dict(n_runs=30, methods=METHODS)
