"""The refinement problem: rollouts of robot policy vectors (DESIGN step 11).

A policy is the GMM of the robot's DS-GMR model over ``[s, t, u, v, e]``;
its vector holds the K centres followed by the K first eigencomponents
``sqrt(lambda_1) v_1`` of the covariances (:func:`split_covariances`), and
the rest of each covariance stays as transferred. Rollouts run in Rust.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, check_float
from .defaults import EIGEN_SCALES

__all__ = ["EVAL_TIMES", "RefinementProblem", "split_covariances", "policy_vector", "policy_parts"]

#: Times at which robot and octopus tips are compared (the paper's Fig. 6).
EVAL_TIMES = (0.2, 0.5, 1.0)


def tip_error_pct(tips, targets, arm_length: float) -> float:
    """E in % of ``arm_length``: the mean distance of ``tips`` (n_eval, 3) from ``targets`` (n_eval, 3)."""
    return 100 * float(np.linalg.norm(np.asarray(tips) - targets, axis=1).mean()) / arm_length


#: A policy centre's entries: the inputs (s, t), then the outputs (u, v, e) (the core's).
DIM = _core.POLICY_DIM
OUTPUTS = slice(2, DIM)


def policy_vector(means, components) -> np.ndarray:
    """The policy vector of K centres (K, 5) and first eigencomponents (K, 5): all centres, then all components."""
    return np.concatenate([np.asarray(means, dtype=float).ravel(), np.asarray(components, dtype=float).ravel()])


def policy_parts(policy, n_components: int):
    """Centres (K, 5) and first eigencomponents (K, 5) of a policy vector, as views of it (:func:`policy_vector`)."""
    k = n_components
    return policy[:k * DIM].reshape(k, DIM), policy[k * DIM:].reshape(k, DIM)


class RefinementProblem:
    """What a refinement method needs: rollouts of policy vectors and the start point.

    A policy vector holds the K centres of the robot GMM over
    ``[s, t, u, v, e]`` followed by the K first eigencomponents
    ``sqrt(lambda_1) v_1`` of their covariances (``2 K 5`` numbers); the rest
    of each covariance stays as transferred. Everything a rollout needs is
    held once, by the native rollout problem; the attributes below read it.

    Parameters
    ----------
    priors : array_like, shape (K,)
        Priors of the policy GMM (fixed).
    residual_cov : array_like, shape (K, 5, 5)
        Covariances minus their first eigencomponent (fixed).
    s : array_like, shape (n_links,)
        Arm index of every link of the grid.
    module_of_link : sequence of int, shape (n_links,)
        Module of every link, contiguous runs from 0 at the base.
    n_t : int
        Time steps of the grid over t in [0, 1].
    kp, kv : float
        Stiffness and damping of the robot's dynamical system (normalised time).
    robot : StiffFlop
        The robot; its limits hold on every rollout.
    targets : array_like, shape (n_eval, 3)
        Octopus tips at the evaluation times, robot base frame, metres: the
        tip error E is measured against them.
    gamma : float
        Reward bandwidth, 1/m.
    policy0 : array_like, shape (n_params,)
        Policy of the initial transfer.
    scale : array_like, shape (n_params,)
        Natural scale of each policy entry.
    arm_length : float
        Arm length the tip errors are expressed in, metres.
    eval_times : sequence of float
        Times in [0, 1] at which tips are compared (:data:`EVAL_TIMES`).
    x0 : array_like, shape (n_modules, 3), optional
        Initial module state ``[u, v, e]`` of every rollout; by default the
        attractor at t = 0, which is the pose only for an arm at rest. A
        reproduction is an initial-value problem: a robot starts where it is.
    v0 : array_like, shape (n_modules, 3), optional
        Initial velocity of ``[u, v, e]`` per unit of normalised time, as the
        integrator's differences ``(x[1] - x[0]) / dt`` measure it
        (:func:`octoskill.dynamics.initial_velocity`); by default at rest.
    goals : array_like, shape (n_eval, 3), optional
        What the reward (and RWR's conditioning) aims at; by default the
        targets. :func:`octoskill.transfer` gives the nearest points the
        robot's limits let its tip reach (:meth:`reachable_goals`), so that
        where a target is out of reach refinement pursues the best it can
        do rather than a pose no rollout comes near.
    refined : array_like of bool, shape (n_params,), optional
        The policy entries refinement changes; by default all. A policy on
        a grid of cells refines what its cells output, the centres' (u, v, e),
        and keeps where the cells sit and their shapes, which are the
        layout's (:func:`octoskill.transfer` sets this).

    Attributes
    ----------
    policy0 : ndarray, shape (n_params,)
        Policy of the initial transfer.
    scale : ndarray, shape (n_params,)
        Natural scale of each policy entry (the spread of its dimension in
        the training data); exploration covariances are expressed in it.
    robot : StiffFlop
    arm_length : float
        Arm length the tip errors are expressed in, metres.
    n_params : int
        Length of a policy vector.
    refined : ndarray of bool, shape (n_params,)
        The entries refinement changes.

    The constructor arguments ``priors``, ``residual_cov``, ``s``,
    ``module_of_link``, ``n_t``, ``kp``, ``kv``, ``targets``, ``gamma``,
    ``eval_times``, ``x0`` and ``v0`` read back as properties (copies), and
    ``n_components``, ``n_modules``; ``goals`` reads back the goals.
    """

    def __init__(self, *, priors, residual_cov, s, module_of_link, n_t, kp, kv, robot,
                 targets, gamma, policy0, scale, arm_length, eval_times=EVAL_TIMES, x0=None, v0=None,
                 goals=None, refined=None):
        n_m = robot.n_modules
        x0, v0 = (None if v is None else as_float_array(v, name, shape=(n_m, 3))
                  for v, name in ((x0, "x0"), (v0, "v0")))
        c = np.ascontiguousarray
        targets = c(targets, dtype=float)
        if goals is not None:
            goals = as_float_array(goals, "goals", shape=targets.shape)
            if np.array_equal(goals, targets):
                goals = None
        # The native problem rewards the goals; the error against the
        # targets is then measured here, from the tips.
        self._core = _core.RolloutProblem(
            c(priors, dtype=float), c(residual_cov, dtype=float), c(s, dtype=float),
            [int(m) for m in module_of_link], int(n_t), float(kp), float(kv), robot.module_length,
            robot.max_stretch, robot.max_bending, [float(t) for t in eval_times],
            targets if goals is None else c(goals), float(gamma), x0=x0, v0=v0)
        self._targets = None if goals is None else targets.copy()
        self.robot = robot
        self.policy0 = np.asarray(policy0, float)
        self.scale = np.asarray(scale, float)
        self.arm_length = float(arm_length)
        self.n_params = self._core.policy_len
        if refined is None:
            self.refined = np.ones(self.n_params, dtype=bool)
        else:
            r = np.asarray(refined)
            if r.dtype != bool or r.shape != (self.n_params,):
                raise ValueError(f"refined must be a boolean array of shape ({self.n_params},), "
                                 f"got {r.dtype} {r.shape}")
            if not r.any():
                raise ValueError("refined must mark at least one policy entry")
            self.refined = r.copy()

    # Read-only views of what the native problem holds.
    priors = property(lambda self: self._core.priors, doc="Priors of the policy GMM, (K,).")
    residual_cov = property(lambda self: self._core.residual_cov,
                            doc="Covariances minus their first eigencomponent, (K, 5, 5).")
    s = property(lambda self: self._core.s, doc="Arm index of every link, (n_links,).")
    module_of_link = property(lambda self: self._core.module_of_link, doc="Module of every link.")
    n_t = property(lambda self: self._core.n_t, doc="Time steps of the grid.")
    kp = property(lambda self: self._core.kp, doc="Stiffness of the robot's dynamical system.")
    kv = property(lambda self: self._core.kv, doc="Damping of the robot's dynamical system.")
    targets = property(lambda self: self._core.targets if self._targets is None else self._targets.copy(),
                       doc="Octopus tips at the evaluation times, (n_eval, 3), robot base frame.")
    goals = property(lambda self: self._core.targets,
                     doc="What the reward aims at, (n_eval, 3): the targets, or the nearest reachable points.")
    gamma = property(lambda self: self._core.gamma, doc="Reward bandwidth, 1/m.")
    eval_times = property(lambda self: self._core.eval_times, doc="Evaluation times in [0, 1].")
    x0 = property(lambda self: self._core.x0,
                  doc="Initial module state [u, v, e], (n_modules, 3), or None (the attractor at t = 0).")
    v0 = property(lambda self: self._core.v0,
                  doc="Initial velocity of [u, v, e], (n_modules, 3), or None (at rest).")
    n_components = property(lambda self: self._core.n_components, doc="K of the policy GMM.")
    n_modules = property(lambda self: self._core.n_modules, doc="Number of modules.")

    def exploration_scale(self, eigen_scale: str = "data") -> np.ndarray:
        """The scale of every policy entry that exploration is expressed in, (n_params,).

        The centres keep :attr:`scale`. The eigencomponents ``sqrt(lambda_1) v_1``
        take, with ``eigen_scale="data"``, :attr:`scale` too (the spread of
        their dimension in the data) and, with ``"component"``, the spread of
        their dimension within their own component,
        ``sqrt(diag(residual_cov + w w^T))``: a narrow component explored on
        the data's scale changes shape entirely with every step.
        """
        check_choice(eigen_scale, "eigen_scale", EIGEN_SCALES)
        if eigen_scale == "data":
            return self.scale.copy()
        _, w = policy_parts(self.policy0, self.n_components)
        own = np.sqrt(np.diagonal(self.residual_cov, axis1=1, axis2=2) + w**2)
        centres, data = policy_parts(self.scale, self.n_components)
        return policy_vector(centres, np.where(own > 1e-9 * data, own, data))

    def _replace(self, **changes) -> "RefinementProblem":
        """The same problem rebuilt with some constructor arguments changed."""
        args = dict(priors=self.priors, residual_cov=self.residual_cov, s=self.s,
                    module_of_link=self.module_of_link, n_t=self.n_t, kp=self.kp, kv=self.kv,
                    robot=self.robot, targets=self.targets, gamma=self.gamma, policy0=self.policy0,
                    scale=self.scale, arm_length=self.arm_length, eval_times=self.eval_times,
                    x0=self.x0, v0=self.v0, goals=self.goals if "targets" not in changes else None,
                    refined=self.refined)
        return type(self)(**{**args, **changes})

    def with_gamma(self, gamma: float) -> "RefinementProblem":
        """The same problem with another reward bandwidth."""
        return self._replace(gamma=check_float(gamma, "gamma", positive=True))

    def rollouts(self, policies) -> dict:
        """Evaluate policies (n, n_params) in one call (Rust, parallel over policies).

        Returns
        -------
        dict with ``reward`` (n,) (towards the goals), ``error`` (n,) in
        metres and ``error_pct`` (n,) (against the targets), ``tips``
        (n, 3, 3), ``projected`` (n,) bool and ``violations`` (n,) int.
        """
        p = as_float_array(policies, "policies")
        if p.ndim == 1:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != self.n_params:
            raise ValueError(f"policies must have shape (n, {self.n_params}), got {p.shape}")
        reward, error, tips, projected, violations = self._core.rollouts(p)
        if self._targets is not None:
            error = np.linalg.norm(tips - self._targets, axis=2).mean(axis=1)
        return dict(reward=reward, error=error, error_pct=100 * error / self.arm_length,
                    tips=tips, projected=projected, violations=violations)

    def motion(self, policy) -> np.ndarray:
        """Module parameters ``[alpha, beta, L]`` of a policy over the grid, (n_t, n_modules, 3)."""
        p = as_float_array(policy, "policy", shape=(self.n_params,))
        return self._core.motion(p)[0]

    def basis(self, policy=None):
        r"""The motion of a policy before the limits as an affine function of its centres' outputs.

        GMR's responsibilities and slopes depend only on the centres' inputs
        ``(s, t)`` and the covariances, and the integration is linear, so
        the module motion ``[u, v, e]`` over the grid is

        .. math:: x(t_j, m) = h(t_j, m) + \sum_k g(t_j, m, k)\, \mu_k^O,

        with :math:`\mu_k^O` the (u, v, e) of centre k. Rollouts of policies
        that differ only there share one basis.

        Parameters
        ----------
        policy : array_like, shape (n_params,), optional
            Defaults to :attr:`policy0`; its outputs are not used.

        Returns
        -------
        g : ndarray, shape (n_t, n_modules, K)
        h : ndarray, shape (n_t, n_modules, 3)
            The motion with every output at zero, from the initial state.
        """
        p = self.policy0 if policy is None else as_float_array(policy, "policy", shape=(self.n_params,))
        return self._core.basis(p)

    def imitate(self, motion, policy=None) -> np.ndarray:
        """The policy whose centres' outputs make its motion follow ``motion`` best.

        Least squares over every time step and module of the motion before
        the limits (:meth:`basis`); every other entry stays as in ``policy``.

        Parameters
        ----------
        motion : array_like, shape (n_t, n_modules, 3)
            Module parameters ``[u, v, e]`` (:func:`octoskill.extraction.to_uve`) over the grid.
        policy : array_like, shape (n_params,), optional
            Defaults to :attr:`policy0`.

        Returns
        -------
        ndarray, shape (n_params,)
        """
        target = as_float_array(motion, "motion", shape=(self.n_t, self.n_modules, 3))
        p = (self.policy0 if policy is None else as_float_array(policy, "policy", shape=(self.n_params,))).copy()
        g, h = self.basis(p)
        outputs = policy_parts(p, self.n_components)[0][:, OUTPUTS]  # a view: changed in place below
        # The least change of the outputs: a cell that moves nothing keeps its own.
        change, *_ = np.linalg.lstsq(g.reshape(-1, self.n_components), (target - h - g @ outputs).reshape(-1, 3),
                                     rcond=None)
        outputs += change
        return p

    def reachable_goals(self, starts: int = 12, random_state=0) -> np.ndarray:
        """The point nearest to each target that the robot's tip can reach, (n_eval, 3).

        :meth:`StiffFlop.nearest_reachable <octoskill.StiffFlop.nearest_reachable>`
        of the targets; a target within reach (to :data:`REACHED` of the arm
        length, where least squares stops) is kept as it is.
        """
        return self.robot.nearest_reachable(self.targets, atol=REACHED * self.arm_length, starts=starts,
                                            random_state=random_state)

    def reach_floor_pct(self, starts: int = 12, random_state=0) -> float:
        """The least tip error E any configuration within the limits achieves, % of ``arm_length``.

        The distance of each target from its :meth:`reachable_goals`,
        averaged as E is. No policy can do better: where the arm curls
        tighter than the modules may bend, this floor is above zero.
        """
        return tip_error_pct(self.reachable_goals(starts, random_state), self.targets, self.arm_length)


#: A target this close to a reachable tip (fraction of the arm length) is reached.
REACHED = 1e-6

#: From how far beyond the robot's reach (% of the arm length) a target is said to be, in the
#: summaries and the report (which print % to two decimals).
SHOWN_GAP_PCT = 0.005


def beyond_reach(gaps_pct) -> list[tuple[float, float]]:
    """``(t, gap)`` of the :data:`EVAL_TIMES` whose target lies at least :data:`SHOWN_GAP_PCT` beyond
    the robot's reach, given every target's gap (``Transfer.reach_gaps_pct``)."""
    return [(t, float(g)) for t, g in zip(EVAL_TIMES, gaps_pct) if g >= SHOWN_GAP_PCT]


def split_covariances(cov: np.ndarray):
    """First eigencomponents ``sqrt(lambda_1) v_1`` (K, D) and the remaining covariances.

    The sign of ``v_1`` is fixed (largest entry positive) so that the same
    model always gives the same policy vector.
    """
    lam, vec = np.linalg.eigh(cov)
    v1 = vec[:, :, -1]
    sign = np.sign(v1[np.arange(len(v1)), np.abs(v1).argmax(axis=1)])
    w = np.sqrt(lam[:, -1])[:, None] * v1 * sign[:, None]
    residual = cov - w[:, :, None] * w[:, None, :]
    # Keep the remainder positive definite whatever the refined w becomes.
    residual += 1e-9 * np.trace(cov, axis1=1, axis2=2)[:, None, None] * np.eye(cov.shape[1])
    return w, residual

