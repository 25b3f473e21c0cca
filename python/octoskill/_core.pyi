"""Native kernels of octoskill (Rust, via pyo3). Private: use the ``octoskill`` API.

Arrays are float64 and C-contiguous (the Python layer converts); errors in
the arguments raise ``ValueError``, an internal panic ``RuntimeError``.
"""

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

MAX_STEP: float
MAX_SUBSTEPS: int
#: Dimension of the robot policy's GMM, ``[s, t, u, v, e]``.
POLICY_DIM: int

def gmr(priors: F64, means: F64, covariances: F64, x: F64, in_dims: list[int], out_dims: list[int],
        return_cov: bool = False, cov_mode: str = "moment") -> F64 | tuple[F64, F64]:
    """Mean (N, d_out) and, if ``return_cov``, covariance (N, d_out, d_out)."""

def gmr_responsibilities(priors: F64, means: F64, covariances: F64, x: F64, in_dims: list[int],
                         out_dims: list[int]) -> F64:
    """Responsibilities (N, K); rows sum to one."""

def attractor(x: F64, dt: float, kp: float, kv: float, v0: F64, substeps: int | None = None) -> F64:
    """Attractor of x (n_steps, n_channels) for an integrator starting at velocity v0 (n_channels)."""

def integrate(y: F64, dt: float, kp: float, kv: float, x0: F64, v0: F64,
              substeps: int | None = None) -> F64:
    """Semi-implicit Euler driven by y (n_steps, n_channels) from x0, v0 (n_channels,)."""

def substeps(kp: float, kv: float, dt: float) -> int:
    """Euler sub-steps per grid step chosen by ``integrate``."""

def chain_positions(x: F64, base: F64, return_frames: bool = False) -> F64 | tuple[F64, F64]:
    """Points (n_t, n_links + 1, 3) [and frames (n_t, n_links, 3, 3)] of x (n_t, n_links, 4)."""

def chain_decompose(points: F64, base: F64, frames: str) -> F64:
    """Link variables x (n_t, n_s - 1, 4) of points (n_t, n_s, 3) from the base (3, 3);
    ``frames`` is ``"parallel"`` or ``"frenet"``."""

def euler_zyx_angles(r: F64) -> F64:
    """ZYX Euler angles [th_z, th_y, th_x] (n, 3) of rotations r (n, 3, 3)."""

def cc_transforms(alpha: F64, beta: F64, length: F64) -> F64:
    """Module transforms (n, 4, 4) from three (n,) arrays; a negative length is an error."""

def cc_backbone(params: F64, per_module: int) -> F64:
    """Points (n, n_modules * per_module + 1, 3) along chains params (n, n_modules, 3)."""

def cc_frames(params: F64) -> F64:
    """Module end frames (n, n_modules, 4, 4), cumulative, of chains params (n, n_modules, 3)."""

def cc_tips(params: F64) -> F64:
    """Tip positions (n, 3) of chains params (n, n_modules, 3)."""

def cc_end_jacobians(params: F64) -> F64:
    """Jacobians (n, n_modules, 3, 3 n_modules) of the module end points of chains params (n, n_modules, 3).

    ``out[c, m, i, 3 k + j]`` is d(end of module m)_i / d(parameter j = alpha,
    beta, L of module k); zero for k > m.
    """

def cc_clip(params: F64, l0: float, max_stretch: float,
            max_beta: float) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Modules (n, 3) of [alpha, beta, L] clipped onto the limits, and whether each moved (n,)."""

def cc_within_limits(params: F64, l0: float, max_stretch: float, max_beta: float,
                     rtol: float) -> npt.NDArray[np.bool_]:
    """Whether each module (n, 3) of [alpha, beta, L] is within the limits (n,)."""

def cc_to_uve(params: F64, l0: float) -> F64:
    """[alpha, beta, L] (n, 3) -> [beta cos alpha, beta sin alpha, L / l0 - 1] (n, 3)."""

def cc_from_uve(uve: F64, l0: float) -> F64:
    """[u, v, e] (n, 3) -> [atan2(v, u), hypot(u, v), l0 (1 + e)] (n, 3)."""

class RolloutProblem:
    """Everything a rollout needs but the policy vectors."""

    def __init__(self, priors: F64, residual_cov: F64, s: F64, module_of_link: list[int], n_t: int,
                 kp: float, kv: float, l0: float, max_stretch: float, max_beta: float,
                 eval_times: list[float], targets: F64, gamma: float, x0: F64 | None = None,
                 v0: F64 | None = None) -> None: ...
    def __reduce__(self) -> tuple[type[RolloutProblem], tuple[object, ...]]: ...
    @property
    def policy_len(self) -> int: ...
    @property
    def priors(self) -> F64: ...
    @property
    def residual_cov(self) -> F64: ...
    @property
    def s(self) -> F64: ...
    @property
    def module_of_link(self) -> list[int]: ...
    @property
    def n_t(self) -> int: ...
    @property
    def kp(self) -> float: ...
    @property
    def kv(self) -> float: ...
    @property
    def l0(self) -> float: ...
    @property
    def max_stretch(self) -> float: ...
    @property
    def max_beta(self) -> float: ...
    @property
    def limits(self) -> tuple[float, float, float]: ...
    @property
    def eval_times(self) -> list[float]: ...
    @property
    def targets(self) -> F64: ...
    @property
    def gamma(self) -> float: ...
    @property
    def n_components(self) -> int: ...
    @property
    def n_modules(self) -> int: ...
    @property
    def x0(self) -> F64 | None:
        """Initial module state [u, v, e] (n_modules, 3), or None: the attractor at t = 0."""
    @property
    def v0(self) -> F64 | None:
        """Initial velocity of [u, v, e] (n_modules, 3), or None: at rest."""
    def rollouts(self, policies: F64) -> tuple[F64, F64, F64, npt.NDArray[np.bool_],
                                                npt.NDArray[np.uint64]]:
        """(reward (n,), error (n,), tips (n, n_eval, 3), projected (n,), violations (n,))."""
    def motion(self, policy: F64) -> tuple[F64, bool]:
        """Module parameters (n_t, n_modules, 3) and whether anything was projected."""
    def basis(self, policy: F64) -> tuple[F64, F64]:
        """The motion [u, v, e] before the limits, h + g @ outputs: (g (n_t, n_modules, K), h (n_t, n_modules, 3))."""

def gmm_em_step(x: F64, weights: F64, means: F64, precisions_cholesky: F64,
                reg_covar: float) -> tuple[float, F64, F64, F64, F64]:
    """One EM iteration on x (N, D) from a full-covariance GMM (K,), (K, D), (K, D, D).

    Returns (lower_bound, weights (K,), means (K, D), covariances (K, D, D),
    precisions_cholesky (K, D, D)); the lower bound is the mean log-likelihood
    under the parameters given. A new covariance that is not positive
    definite raises ``ValueError`` naming its component.
    """

def gmm_log_prob(x: F64, weights: F64, means: F64, precisions_cholesky: F64) -> tuple[F64, F64]:
    """Weighted log-probabilities (N, K) of x (N, D) and their log-sum-exp (N,)."""
