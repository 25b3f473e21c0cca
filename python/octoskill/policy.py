"""A robot policy that can be saved, reloaded and rolled out.

A :class:`RobotPolicy` is the :class:`~octoskill.problem.RefinementProblem`
it runs in, the policy vector and a few facts about how it was found,
optionally with the octopus motion it imitates. ``RobotPolicy.save(path)``
writes it in the format of :mod:`octoskill.persistence` (kind
``"RobotPolicy"``, no pickle) and ``RobotPolicy.load(path)`` gives it back;
``rollout()`` and ``motion()`` of the loaded policy are bit-identical to the
original's::

    tr = transfer(chain)
    best = refine(tr.problem, "rwr", random_state=0)
    RobotPolicy.from_transfer(tr, best).save("policy.npz")
    pol = RobotPolicy.load("policy.npz")
    pol.motion()              # [alpha, beta, L] per time step and module
    pol.rollout()["error_pct"]
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from ._validation import as_float_array
from .extraction import link_surfaces
from .link_chain import LinkChain
from .problem import RefinementProblem
from .robot import StiffFlop
from .robot_transfer import Transfer, check_mount

__all__ = ["RobotPolicy"]


_SCALARS = (str, bool, numbers.Integral, numbers.Real, type(None))


@dataclass(eq=False)
class RobotPolicy:
    """A robot policy (transferred or refined) that can be saved, reloaded and rolled out.

    Parameters
    ----------
    problem : RefinementProblem
        Where the policy runs: the robot, the policy's fixed parts (priors,
        residual covariances), the grid, the dynamical system and the targets.
    policy : ndarray, shape (problem.n_params,), optional
        The policy vector; defaults to ``problem.policy0`` (the transfer).
    meta : dict, optional
        Facts about how the policy was found, JSON scalars only
        (:meth:`from_transfer` fills ``method``, ``random_state`` and ``run`` (which
        repeat the refinement run), ``error_pct``,
        ``initial_error_pct``, ``n_iter``, ``transfer_method``, ...).
    octopus : LinkChain, optional
        The octopus motion at the robot's scale (``Transfer.octopus``), kept
        for drawing and comparison.
    params : ndarray, shape (n_t, n_modules, 3), optional
        The module parameters extracted from it (``Transfer.params``).
    mount : ndarray, shape (3, 3), optional
        The robot's base axes in the arm's base frame (``Transfer.mount``):
        the frame of ``targets`` and ``octopus``.

    Notes
    -----
    File format (:mod:`octoskill.persistence`, kind ``"RobotPolicy"``):
    arrays ``policy``, ``policy0``, ``scale``, ``priors``, ``residual_cov``,
    ``s``, ``module_of_link``, ``targets``, ``eval_times`` and, if present,
    ``x0``, ``v0`` (the rollouts' initial state; files without them start
    from the attractor at rest), ``octopus_x``, ``octopus_base_rotation``,
    ``extracted_params``, ``mount``; the
    metadata holds ``robot`` (the :class:`StiffFlop` settings), ``problem``
    (``n_t``, ``kp``, ``kv``, ``gamma``, ``arm_length``), ``octopus``
    (``duration``, ``frames``) and ``info`` (``meta``).
    """

    problem: RefinementProblem
    policy: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    octopus: LinkChain | None = None
    params: np.ndarray | None = None
    mount: np.ndarray | None = None

    def __post_init__(self):
        if not isinstance(self.problem, RefinementProblem):
            raise TypeError(f"problem must be a RefinementProblem (Transfer.problem), "
                            f"got {type(self.problem).__name__}")
        n = self.problem.n_params
        self.policy = (self.problem.policy0.copy() if self.policy is None
                       else as_float_array(self.policy, "policy", shape=(n,)))
        if not isinstance(self.meta, dict):
            raise TypeError(f"meta must be a dict, got {type(self.meta).__name__}")
        self.meta = {str(k): v.item() if isinstance(v, np.generic) else v for k, v in self.meta.items()}
        bad = [k for k, v in self.meta.items() if not isinstance(v, _SCALARS)]
        if bad:
            raise TypeError(f"meta values must be str, int, float, bool or None; {bad[0]!r} is not")
        if self.octopus is not None and not isinstance(self.octopus, LinkChain):
            raise TypeError(f"octopus must be a LinkChain, got {type(self.octopus).__name__}")
        if self.params is not None:
            self.params = as_float_array(self.params, "params",
                                         shape=(None, self.problem.robot.n_modules, 3))
        if self.mount is not None:
            self.mount = check_mount(as_float_array(self.mount, "mount", shape=(3, 3)))

    @classmethod
    def from_transfer(cls, tr: "Transfer", result=None, **meta) -> "RobotPolicy":
        """The transferred policy, or ``result.policy`` of a :func:`octoskill.refine` run on ``tr.problem``.

        Extra keyword arguments are added to ``meta``.
        """
        if not isinstance(tr, Transfer):
            raise TypeError(f"tr must be a Transfer (octoskill.transfer), got {type(tr).__name__}")
        info = dict(transfer_method=tr.method, transfer_continuity=tr.continuity,
                    transfer_scale=tr.scale, transfer_length_scale=tr.length_scale,
                    initial_error_pct=tr.initial_tip_error_pct,
                    extraction_error_pct=tr.extraction_error_pct,
                    method=None, random_state=None, run=None, n_iter=0,
                    error_pct=tr.initial_tip_error_pct)
        policy = None
        if result is not None:
            policy = result.policy
            info.update(method=result.method, random_state=int(result.random_state), run=int(result.run),
                        n_iter=len(result.error_pct) - 1,
                        error_pct=float(result.error_pct[-1]))
        info.update(meta)
        return cls(tr.problem, policy, info, tr.octopus, tr.params, tr.mount)

    @property
    def robot(self) -> StiffFlop:
        return self.problem.robot

    def rollout(self) -> dict:
        """The policy rolled out: ``reward``, ``error`` (m), ``error_pct``, ``tips`` (3, 3), ``projected``, ``violations``."""
        return {k: v[0] for k, v in self.problem.rollouts(self.policy).items()}

    def motion(self) -> np.ndarray:
        """Module parameters ``[alpha, beta, L]`` over the grid, (n_t, n_modules, 3)."""
        return self.problem.motion(self.policy)

    def tips(self) -> np.ndarray:
        """Robot tip over the grid in its base frame, (n_t, 3), metres."""
        return self.robot.tip(self.motion())

    def as_transfer(self) -> "Transfer":
        """A :class:`Transfer` view of the policy's problem, for :mod:`octoskill.plots`.

        ``model`` is ``None``; ``octopus``, ``octopus_tips``, ``params`` and
        ``link_surfaces`` are ``None`` unless the octopus motion and the
        extracted parameters were kept.
        """
        p = self.problem
        tips = None if self.octopus is None else self.octopus.base_positions()[:, -1]
        return Transfer(
            robot=p.robot, problem=p, method=self.meta.get("transfer_method"),
            scale=self.meta.get("transfer_scale"), octopus=self.octopus, context=None, octopus_tips=tips,
            targets=p.targets, raw_params=self.params, params=self.params, n_projected=None,
            link_surfaces=None if self.params is None else link_surfaces(self.params, len(p.s)),
            model=None, extraction_error_pct=self.meta.get("extraction_error_pct"),
            initial_tip_error_pct=float(p.rollouts(p.policy0)["error_pct"][0]),
            length_scale=self.meta.get("transfer_length_scale"), continuity=self.meta.get("transfer_continuity"),
            mount=self.mount)

    # -- persistence -------------------------------------------------------
    def save(self, path, *, overwrite: bool = False):
        """Save the policy and its problem (format: :mod:`octoskill.persistence`, no pickle)."""
        from .persistence import save_arrays

        p, r = self.problem, self.problem.robot
        arrays = dict(policy=self.policy, policy0=p.policy0, scale=p.scale, priors=p.priors,
                      residual_cov=p.residual_cov, s=p.s,
                      module_of_link=np.asarray(p.module_of_link, dtype=np.int64),
                      targets=p.targets, eval_times=np.asarray(p.eval_times, float), goals=p.goals,
                      refined=p.refined)
        for name in ("x0", "v0"):
            if getattr(p, name) is not None:
                arrays[name] = getattr(p, name)
        meta = dict(robot=r.settings(),
                    problem=dict(n_t=p.n_t, kp=p.kp, kv=p.kv, gamma=p.gamma,
                                 arm_length=p.arm_length),
                    info=self.meta)
        if self.octopus is not None:
            arrays["octopus_x"] = self.octopus.x
            arrays["octopus_base_rotation"] = self.octopus.base_rotation
            meta["octopus"] = dict(duration=self.octopus.duration, frames=self.octopus.frames)
        if self.params is not None:
            arrays["extracted_params"] = self.params
        if self.mount is not None:
            arrays["mount"] = self.mount
        return save_arrays(path, "RobotPolicy", arrays, meta, overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "RobotPolicy":
        """Load a policy saved by :meth:`save`; refuses corrupted, edited or newer files."""
        from .persistence import load_arrays

        a, meta = load_arrays(path, "RobotPolicy")
        try:
            robot = StiffFlop(**meta["robot"])
            q = meta["problem"]
            problem = RefinementProblem(
                priors=a["priors"], residual_cov=a["residual_cov"], s=a["s"],
                module_of_link=a["module_of_link"].tolist(), n_t=q["n_t"], kp=q["kp"], kv=q["kv"],
                robot=robot, targets=a["targets"], gamma=q["gamma"], policy0=a["policy0"],
                scale=a["scale"], arm_length=q["arm_length"],
                eval_times=[float(v) for v in a["eval_times"]], x0=a.get("x0"), v0=a.get("v0"),
                goals=a.get("goals"), refined=a.get("refined"))
            if problem.policy0.shape != (problem.n_params,) or problem.scale.shape != (problem.n_params,):
                raise ValueError("inconsistent shapes")
            octopus = None
            if "octopus_x" in a:
                octopus = LinkChain(a["octopus_x"], a["octopus_base_rotation"], **meta["octopus"])
            return cls(problem, a["policy"], meta["info"], octopus, a.get("extracted_params"), a.get("mount"))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} is not a valid RobotPolicy file ({exc})") from None
