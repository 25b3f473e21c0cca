"""From the octopus arm to the STIFF-FLOP robot (DESIGN step 10).

The arm's link chain is split into one sub-surface per module; each module's
``(alpha, beta, L)`` per time step comes from the frames at its two ends,
``R = R_start^T R_end``, ``alpha = atan2(R_23, R_13)``, ``beta = arccos(R_33)``,
``L = sum dL``. The robot motion is then learnt as a small DS-GMR model over
``[s, t, u, v, e]`` with the singularity-free module parameters
``u = beta cos(alpha)``, ``v = beta sin(alpha)``, ``e = L / L0 - 1`` (alpha is
undefined at beta = 0; u, v are not), whose GMM is the policy refined by
:func:`octoskill.refine`.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, check_float, check_int
from .dsgmr import DSGMR
from .link_chain import LinkChain, _euler_zyx
from .robot import StiffFlop, cc_transform

__all__ = ["Transfer", "RefinementProblem", "transfer", "extract_modules", "EVAL_TIMES"]

#: Times at which robot and octopus tips are compared (the paper's Fig. 6).
EVAL_TIMES = (0.2, 0.5, 1.0)

#: Extraction methods of :func:`extract_modules`.
METHODS = ("journal", "base", "chord")


def module_of_link(n_links: int, n_modules: int) -> np.ndarray:
    """Module index of every link: equal shares of the arm, base to tip."""
    return (np.arange(n_links) * n_modules) // n_links


def extract_modules(chain: LinkChain, n_modules: int, method: str = "chord",
                    robot: StiffFlop | None = None) -> np.ndarray:
    """Module parameters ``[alpha, beta, L]`` per time step, shape (n_t, n_modules, 3).

    Parameters
    ----------
    chain : LinkChain
        The arm (already at the robot's scale), in its base frame.
    n_modules : int
    method : {"journal", "base", "chord"}
        ``"journal"``: frames at both ends of every module's sub-surface, the
        first module measured from the arm's own first link (which swings
        with the smoothed base). ``"base"``: the same, but the first module
        measured from the fixed base frame, where the robot is mounted.
        ``"chord"``: each module is the arc that starts from the robot's own
        end frame of the previous module (tangent continuous) and ends on the
        arm's point at the module boundary, so the robot's module ends,
        and its tip, lie on the arm.
    robot : StiffFlop, optional
        Only for ``"chord"`` when a module's solution must be projected onto
        the limits before the next module starts from it.
    """
    method = check_choice(method, "method", METHODS)
    pts, frames = chain.positions(return_frames=True)
    rb = chain.base_rotation
    # Everything in the base frame: the robot's z is the arm's base direction.
    pts = pts @ rb
    frames = np.swapaxes(rb, 0, 1) @ frames
    n_t, n_l = chain.n_t, chain.n_links
    mol = module_of_link(n_l, n_modules)
    ends = np.array([np.flatnonzero(mol == m)[-1] for m in range(n_modules)])
    out = np.empty((n_t, n_modules, 3))
    if method in ("journal", "base"):
        for m in range(n_modules):
            if m == 0:
                start = frames[:, 0] if method == "journal" else np.broadcast_to(np.eye(3), (n_t, 3, 3))
            else:
                start = frames[:, ends[m - 1]]
            r = np.swapaxes(start, 1, 2) @ frames[:, ends[m]]
            out[:, m, 0] = np.arctan2(r[:, 1, 2], r[:, 0, 2])
            out[:, m, 1] = np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0))
            out[:, m, 2] = chain.x[:, mol == m, 3].sum(axis=1)
        return out
    frame = np.broadcast_to(np.eye(4), (n_t, 4, 4)).copy()
    for m in range(n_modules):
        target = pts[:, ends[m] + 1]
        d = np.einsum("tji,tj->ti", frame[:, :3, :3], target - frame[:, :3, 3])
        rho = np.hypot(d[:, 0], d[:, 1])
        half = np.arctan2(rho, d[:, 2])  # the chord leaves the start tangent at beta / 2
        chord = np.linalg.norm(d, axis=1)
        out[:, m, 0] = np.arctan2(d[:, 1], d[:, 0])
        out[:, m, 1] = 2 * half
        out[:, m, 2] = chord / np.sinc(half / np.pi)
        if robot is not None:
            out[:, m] = robot.clip_modules(out[:, m])[0]
        frame = frame @ cc_transform(out[:, m, 0], out[:, m, 1], out[:, m, 2])
    return out


def to_uve(params: np.ndarray, l0: float) -> np.ndarray:
    """``[alpha, beta, L]`` -> ``[beta cos alpha, beta sin alpha, L / L0 - 1]``."""
    a, b, l = params[..., 0], params[..., 1], params[..., 2]
    return np.stack([b * np.cos(a), b * np.sin(a), l / l0 - 1.0], axis=-1)


def from_uve(uve: np.ndarray, l0: float) -> np.ndarray:
    """Inverse of :func:`to_uve` (alpha = 0 where beta = 0)."""
    u, v, e = uve[..., 0], uve[..., 1], uve[..., 2]
    return np.stack([np.arctan2(v, u), np.hypot(u, v), l0 * (1.0 + e)], axis=-1)


def link_surfaces(params: np.ndarray, n_links: int) -> np.ndarray:
    """The robot as piecewise-constant link surfaces, shape (n_t, n_links, 4).

    Every link of a module is alike: a discretised arc turning by
    ``beta / n`` about the same in-plane axis, with length ``L / n`` (the
    paper's Fig. 5). The first link of a module takes up the previous
    module's twist-free frame, so the chain stays consistent.
    """
    n_t, n_m, _ = params.shape
    mol = module_of_link(n_links, n_m)
    x = np.empty((n_t, n_links, 4))
    for m in range(n_m):
        links = np.flatnonzero(mol == m)
        n = len(links)
        a, b, l = params[:, m, 0], params[:, m, 1] / n, params[:, m, 2] / n
        # Rz(a) Ry(b/n) Rz(-a): the twist-free step of one link.
        q = cc_transform(a, b, np.ones_like(a))[:, :3, :3]
        x[:, links, :3] = _euler_zyx(q)[:, None, :]
        x[:, links, 3] = l[:, None]
    return x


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


class Transfer:
    """Result of :func:`transfer`.

    Attributes
    ----------
    robot : StiffFlop
    scale : float
        Factor applied to the arm to bring it to the robot's size.
    octopus : LinkChain
        The arm at the robot's scale.
    octopus_tips : ndarray, shape (n_t, 3)
        Its tip in the robot base frame.
    params : ndarray, shape (n_t, n_modules, 3)
        Extracted ``[alpha, beta, L]`` per time step, within the limits.
    n_projected : int
        Time steps whose extracted parameters had to be projected onto the limits.
    link_surfaces : ndarray, shape (n_t, n_links, 4)
        The same motion as piecewise-constant link surfaces.
    model : DSGMR
        Robot DS-GMR over ``[s, t, u, v, e]``.
    problem : RefinementProblem
    extraction_error_pct : float
        Tip error E of ``params`` (before any model), % of arm length.
    initial_tip_error_pct : float
        Tip error E of the transferred policy (the model rolled out), %.
    """


def transfer(chain: LinkChain, robot: StiffFlop | None = None, *, method: str = "chord",
             scale="auto", n_components: int = 3, kp: float = 100.0, gamma: float = 30.0,
             n_links: int | None = None, random_state=0) -> Transfer:
    """Move a learnt arm motion onto a robot of constant-curvature modules.

    Parameters
    ----------
    chain : LinkChain
        The octopus motion (the smoothed demonstration or a reproduction).
    robot : StiffFlop, optional
        Defaults to ``StiffFlop()`` (two 5 cm modules).
    method : {"chord", "base", "journal"}
        Module extraction, see :func:`extract_modules`.
    scale : "auto" or float
        Global rescale of the arm; ``"auto"`` centres the module lengths of
        the whole motion (geometrically) within ``[L0, max_stretch L0]``.
    n_components : int
        K of the robot's DS-GMR model (3 in the paper).
    kp : float
        Stiffness of the robot's dynamical system (normalised time).
    gamma : float
        Reward bandwidth, 1/m.
    n_links : int, optional
        Arm-index resolution of the robot surfaces; defaults to the chain's.
    random_state : int, optional
        Seed of the robot model's EM.
    """
    if not isinstance(chain, LinkChain):
        raise TypeError(f"chain must be a LinkChain, got {type(chain).__name__}")
    robot = StiffFlop() if robot is None else robot
    if not isinstance(robot, StiffFlop):
        raise TypeError(f"robot must be a StiffFlop, got {type(robot).__name__}")
    n_m = robot.n_modules
    n_links = chain.n_links if n_links is None else check_int(n_links, "n_links", minimum=n_m)
    if chain.n_links < n_m:
        raise ValueError(f"chain has {chain.n_links} links, fewer than the robot's {n_m} modules")
    mol_arm = module_of_link(chain.n_links, n_m)
    lengths = np.stack([chain.x[:, mol_arm == m, 3].sum(axis=1) for m in range(n_m)], axis=1)
    if isinstance(scale, str):
        check_choice(scale, "scale", ("auto",))
        l0 = robot.module_length
        scale = np.sqrt(l0 * robot.max_stretch * l0) / np.sqrt(lengths.min() * lengths.max())
    else:
        scale = check_float(scale, "scale", positive=True)
    x = chain.x.copy()
    x[..., 3] *= scale
    octopus = LinkChain(x, chain.base_rotation, duration=chain.duration, frames=chain.frames)

    raw = extract_modules(octopus, n_m, method, robot)
    params, moved = robot.project(raw)
    l0 = robot.module_length
    tips_oct = octopus.positions()[:, -1] @ chain.base_rotation
    t = np.linspace(0, 1, chain.n_t)
    targets = np.stack([np.interp(EVAL_TIMES, t, tips_oct[:, k]) for k in range(3)], axis=1)
    arm_length = octopus.arm_length

    # Robot model: piecewise-constant (u, v, e) surfaces over (t, s).
    mol = module_of_link(n_links, n_m)
    surfaces = to_uve(params, l0)[:, mol, :]
    model = DSGMR(n_components, kp=kp, random_state=random_state).fit(surfaces)
    w, residual = _principal_components(model.covariances_)
    data = model.training_data(surfaces)
    spread = data.std(axis=0)
    spread[spread < 1e-9] = 1.0
    policy0 = np.concatenate([model.means_.ravel(), w.ravel()])
    scale_vec = np.concatenate([np.tile(spread, n_components), np.tile(spread, n_components)])
    problem = RefinementProblem(priors=model.priors_, residual_cov=residual, s=np.linspace(0, 1, n_links),
                                module_of_link=mol, n_t=chain.n_t, kp=model.kp, kv=model.kv_,
                                robot=robot, targets=targets, gamma=gamma, policy0=policy0,
                                scale=scale_vec, arm_length=arm_length)

    res = Transfer()
    res.robot, res.scale, res.octopus, res.octopus_tips = robot, float(scale), octopus, tips_oct
    res.method = method
    res.raw_params, res.params, res.n_projected = raw, params, int(moved.sum())
    res.link_surfaces = link_surfaces(params, n_links)
    res.model, res.problem = model, problem
    res.targets = targets
    tip_t = robot.tip(params)
    e = np.linalg.norm(np.stack([np.interp(EVAL_TIMES, t, tip_t[:, k]) for k in range(3)], 1) - targets, axis=1)
    res.extraction_error_pct = float(100 * e.mean() / arm_length)
    res.initial_tip_error_pct = float(problem.rollouts(policy0)["error_pct"][0])
    return res


def _principal_components(cov: np.ndarray):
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
