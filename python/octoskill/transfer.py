"""From the octopus arm to the STIFF-FLOP robot (DESIGN step 10).

The arm's link chain is split into one sub-surface per module; each module's
``(alpha, beta, L)`` per time step comes from the frames at its two ends,
``R = R_start^T R_end``, ``alpha = atan2(R_23, R_13)``, ``beta = arccos(R_33)``,
``L = sum dL``. The robot motion is then learnt as a small DS-GMR model over
``[s, t, u, v, e]`` with the singularity-free module parameters
``u = beta cos(alpha)``, ``v = beta sin(alpha)``, ``e = L / L0 - 1`` (alpha is
undefined at beta = 0; u, v are not), whose GMM is the policy refined by
:func:`octoskill.refine`.

A robot policy (transferred or refined) is kept as a :class:`RobotPolicy`:
the :class:`RefinementProblem` it runs in, the policy vector and a few
facts about how it was found, optionally with the octopus motion it imitates.
``RobotPolicy.save(path)`` writes it in the format of
:mod:`octoskill.persistence` (kind ``"RobotPolicy"``, no pickle) and
``RobotPolicy.load(path)`` gives it back; ``rollout()`` and ``motion()`` of
the loaded policy are bit-identical to the original's::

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

from . import _core
from ._validation import as_float_array, check_choice, check_float, check_int
from .dsgmr import DSGMR
from .link_chain import LinkChain, _euler_zyx
from .robot import StiffFlop, cc_transform

__all__ = ["Transfer", "RefinementProblem", "RobotPolicy", "transfer", "extract_modules", "EVAL_TIMES"]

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
             scale="auto", n_components: int = 3, kp: float = 400.0, gamma: float = 30.0,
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
        Stiffness of the robot's dynamical system (normalised time); 400
        gave the transferred K = 3 policy 1.84 % tip error against 3.64 % at
        100 (README, "Choosing the defaults").
    gamma : float
        Reward bandwidth, 1/m.
    n_links : int, optional
        Arm-index resolution of the robot surfaces; defaults to the chain's.
    random_state : int, optional
        Seed of the robot model's EM.
    """
    if not isinstance(chain, LinkChain):
        raise TypeError(f"chain must be a LinkChain, got {type(chain).__name__}")
    gamma = check_float(gamma, "gamma", positive=True)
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
        (:meth:`from_transfer` fills ``method``, ``seed``, ``error_pct``,
        ``initial_error_pct``, ``n_iter``, ``transfer_method``, ...).
    octopus : LinkChain, optional
        The octopus motion at the robot's scale (``Transfer.octopus``), kept
        for drawing and comparison.
    params : ndarray, shape (n_t, n_modules, 3), optional
        The module parameters extracted from it (``Transfer.params``).

    Notes
    -----
    File format (:mod:`octoskill.persistence`, kind ``"RobotPolicy"``):
    arrays ``policy``, ``policy0``, ``scale``, ``priors``, ``residual_cov``,
    ``s``, ``module_of_link``, ``targets``, ``eval_times`` and, if present,
    ``octopus_x``, ``octopus_base_rotation``, ``extracted_params``; the
    metadata holds ``robot`` (the :class:`StiffFlop` settings), ``problem``
    (``n_t``, ``kp``, ``kv``, ``gamma``, ``arm_length``), ``octopus``
    (``duration``, ``frames``) and ``info`` (``meta``).
    """

    problem: RefinementProblem
    policy: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    octopus: LinkChain | None = None
    params: np.ndarray | None = None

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

    @classmethod
    def from_transfer(cls, tr: "Transfer", result=None, **meta) -> "RobotPolicy":
        """The transferred policy, or ``result.policy`` of a :func:`octoskill.refine` run on ``tr.problem``.

        Extra keyword arguments are added to ``meta``.
        """
        if not isinstance(tr, Transfer):
            raise TypeError(f"tr must be a Transfer (octoskill.transfer), got {type(tr).__name__}")
        info = dict(transfer_method=tr.method, transfer_scale=tr.scale,
                    initial_error_pct=tr.initial_tip_error_pct,
                    extraction_error_pct=tr.extraction_error_pct,
                    method=None, seed=None, n_iter=0, error_pct=tr.initial_tip_error_pct)
        policy = None
        if result is not None:
            policy = result.policy
            info.update(method=result.method, seed=int(result.seed), n_iter=len(result.error_pct) - 1,
                        error_pct=float(result.error_pct[-1]))
        info.update(meta)
        return cls(tr.problem, policy, info, tr.octopus, tr.params)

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
        tr = Transfer()
        p = self.problem
        tr.robot, tr.problem, tr.model, tr.targets = p.robot, p, None, p.targets
        tr.octopus = self.octopus
        tr.octopus_tips = (None if self.octopus is None
                           else self.octopus.positions()[:, -1] @ self.octopus.base_rotation)
        tr.params = tr.raw_params = self.params
        tr.n_projected = None
        tr.link_surfaces = None if self.params is None else link_surfaces(self.params, len(p._args["s"]))
        tr.method = self.meta.get("transfer_method")
        tr.scale = self.meta.get("transfer_scale")
        tr.extraction_error_pct = self.meta.get("extraction_error_pct")
        tr.initial_tip_error_pct = float(p.rollouts(p.policy0)["error_pct"][0])
        return tr

    # -- persistence -------------------------------------------------------
    def save(self, path, *, overwrite: bool = False):
        """Save the policy and its problem (format: :mod:`octoskill.persistence`, no pickle)."""
        from .persistence import save_arrays

        p, r, a = self.problem, self.problem.robot, self.problem._args
        arrays = dict(policy=self.policy, policy0=p.policy0, scale=p.scale, priors=a["priors"],
                      residual_cov=a["residual_cov"], s=a["s"],
                      module_of_link=np.asarray(a["module_of_link"], dtype=np.int64),
                      targets=a["targets"], eval_times=np.asarray(a["eval_times"], float))
        meta = dict(robot=dict(n_modules=r.n_modules, module_length=r.module_length,
                               max_stretch=r.max_stretch, max_bending=r.max_bending, diameter=r.diameter),
                    problem=dict(n_t=a["n_t"], kp=a["kp"], kv=a["kv"], gamma=a["gamma"],
                                 arm_length=p.arm_length),
                    info=self.meta)
        if self.octopus is not None:
            arrays["octopus_x"] = self.octopus.x
            arrays["octopus_base_rotation"] = self.octopus.base_rotation
            meta["octopus"] = dict(duration=self.octopus.duration, frames=self.octopus.frames)
        if self.params is not None:
            arrays["extracted_params"] = self.params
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
                scale=a["scale"], arm_length=q["arm_length"])
            eval_times = [float(v) for v in a["eval_times"]]
            if eval_times != problem._args["eval_times"]:  # written with other evaluation times
                problem._args["eval_times"] = eval_times
                problem._core = _core.RolloutProblem(**problem._args)
            if problem.policy0.shape != (problem.n_params,) or problem.scale.shape != (problem.n_params,):
                raise ValueError("inconsistent shapes")
            octopus = None
            if "octopus_x" in a:
                octopus = LinkChain(a["octopus_x"], a["octopus_base_rotation"], **meta["octopus"])
            return cls(problem, a["policy"], meta["info"], octopus, a.get("extracted_params"))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} is not a valid RobotPolicy file ({exc})") from None
