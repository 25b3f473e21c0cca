"""The refinement problem: rollouts of robot policy vectors (DESIGN step 11).

A policy is the GMM of the robot's DS-GMR model over ``[s, t, u, v, e]``;
its vector holds the K centres followed by the K first eigencomponents
``sqrt(lambda_1) v_1`` of the covariances (:func:`split_covariances`), and
the rest of each covariance stays as transferred. Rollouts run in Rust.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_float

__all__ = ["EVAL_TIMES", "RefinementProblem", "split_covariances"]

#: Times at which robot and octopus tips are compared (the paper's Fig. 6).
EVAL_TIMES = (0.2, 0.5, 1.0)


class RefinementProblem:
    """What a refinement method needs: rollouts of policy vectors and the start point.

    A policy vector holds the K centres of the robot GMM over
    ``[s, t, u, v, e]`` followed by the K first eigencomponents
    ``sqrt(lambda_1) v_1`` of their covariances (``2 K 5`` numbers); the rest
    of each covariance stays as transferred.

    Attributes
    ----------
    policy0 : ndarray, shape (n_params,)
        Policy of the initial transfer.
    scale : ndarray, shape (n_params,)
        Natural scale of each policy entry (the spread of its dimension in
        the training data); exploration covariances are expressed in it.
    targets : ndarray, shape (3, 3)
        Octopus tips at t = 0.2, 0.5, 1 in the robot base frame.
    arm_length : float
        Arm length the tip errors are expressed in, metres.
    gamma : float
        Reward bandwidth, 1/m.
    """

    def __init__(self, *, priors, residual_cov, s, module_of_link, n_t, kp, kv, robot,
                 targets, gamma, policy0, scale, arm_length):
        self._args = dict(priors=np.asarray(priors, float), residual_cov=np.asarray(residual_cov, float),
                          s=np.asarray(s, float), module_of_link=[int(m) for m in module_of_link],
                          n_t=int(n_t), kp=float(kp), kv=float(kv), l0=robot.module_length,
                          max_stretch=robot.max_stretch, max_beta=robot.max_bending,
                          eval_times=list(EVAL_TIMES), targets=np.asarray(targets, float),
                          gamma=float(gamma))
        self._core = _core.RolloutProblem(**self._args)
        self.robot = robot
        self.targets = self._args["targets"]
        self.gamma = self._args["gamma"]
        self.policy0 = np.asarray(policy0, float)
        self.scale = np.asarray(scale, float)
        self.arm_length = float(arm_length)
        self.n_params = self._core.policy_len

    # Picklable (for joblib backends): rebuild the native problem on load.
    def __getstate__(self):
        state = self.__dict__.copy()
        del state["_core"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._core = _core.RolloutProblem(**self._args)

    def with_gamma(self, gamma: float) -> "RefinementProblem":
        """The same problem with another reward bandwidth."""
        new = self.__class__.__new__(self.__class__)
        new.__setstate__({**self.__getstate__(), "_args": {**self._args, "gamma": check_float(gamma, "gamma", positive=True)},
                          "gamma": float(gamma)})
        return new

    def rollouts(self, policies) -> dict:
        """Evaluate policies (n, n_params) in one call (Rust, parallel over policies).

        Returns
        -------
        dict with ``reward`` (n,), ``error`` (n,) in metres, ``error_pct`` (n,),
        ``tips`` (n, 3, 3), ``projected`` (n,) bool and ``violations`` (n,) int.
        """
        p = as_float_array(policies, "policies")
        if p.ndim == 1:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != self.n_params:
            raise ValueError(f"policies must have shape (n, {self.n_params}), got {p.shape}")
        reward, error, tips, projected, violations = self._core.rollouts(p)
        return dict(reward=reward, error=error, error_pct=100 * error / self.arm_length,
                    tips=tips, projected=projected, violations=violations)

    def motion(self, policy) -> np.ndarray:
        """Module parameters ``[alpha, beta, L]`` of a policy over the grid, (n_t, n_modules, 3)."""
        p = as_float_array(policy, "policy", shape=(self.n_params,))
        return self._core.motion(p)[0]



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

