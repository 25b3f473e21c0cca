"""From the octopus arm to the STIFF-FLOP robot in one call (DESIGN step 10).

:func:`transfer` scales the arm to the robot, extracts every module's
``(alpha, beta, L)`` over time (:mod:`octoskill.extraction`), learns the
robot's motion as a small DS-GMR model over ``[s, t, u, v, e]`` and sets up
the refinement problem (:mod:`octoskill.problem`) whose policy is that
model's GMM. The result is a :class:`Transfer` record.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ._validation import as_float_array, check_choice, check_float, check_int
from .defaults import ROBOT_MODEL, TRANSFER
from .dynamics import initial_velocity
from .extraction import extract_modules, from_uve, link_surfaces, module_ends, module_of_link, to_uve
from .link_chain import LinkChain, _check_rotation, cross_matrix
from .problem import (
    EVAL_TIMES,
    OUTPUTS,
    REACHED,
    RefinementProblem,
    policy_vector,
    split_covariances,
    tip_error_pct,
)
from .robot import StiffFlop

__all__ = ["Transfer", "transfer"]


@dataclass(frozen=True, eq=False)
class Transfer:
    """Result of :func:`transfer`: the octopus motion on the robot, before refinement.

    Attributes
    ----------
    robot : StiffFlop
        The robot the arm was transferred to.
    problem : RefinementProblem
        The refinement problem; its ``policy0`` is the transferred policy.
    method : str or None
        Module extraction method (see :func:`octoskill.extraction.extract_modules`).
    scale : float or None
        Factor applied to the arm's lengths to bring it to the robot's size.
    octopus : LinkChain or None
        The arm at the robot's scale.
    context : ndarray or None
        The context the octopus model generalised to, if one was given.
    octopus_tips : ndarray, shape (n_t, 3), or None
        Its tip over time in the robot base frame, metres.
    targets : ndarray, shape (3, 3)
        Octopus tips at the evaluation times t = 0.2, 0.5, 1 (robot base frame).
    raw_params : ndarray, shape (n_t, n_modules, 3), or None
        Extracted ``[alpha, beta, L]`` per time step, before the limits.
    params : ndarray, shape (n_t, n_modules, 3), or None
        The same, projected onto the robot's limits.
    n_projected : int or None
        Time steps whose extracted parameters had to be projected onto the limits.
    link_surfaces : ndarray, shape (n_t, n_links, 4), or None
        ``params`` as piecewise-constant link surfaces (the paper's Fig. 5).
    model : SurfaceDSGMR or None
        The robot DS-GMR model over ``[s, t, u, v, e]`` as fitted (``None``
        for a transfer rebuilt from a saved policy); for a grid layout the
        policy's outputs are then re-chosen (``policy_model``).
    extraction_error_pct : float or None
        Tip error E of ``params`` itself (before any model), % of arm length,
        with the robot between time steps where a rollout puts it.
    reach_gaps_pct, reach_floor_pct : ndarray, shape (n_eval,); float
        How far each target lies beyond the robot's reach, and the least E
        any policy can reach (their mean), % of arm length (properties).
    shape_error_pct : float or None
        The module ends' mean distance from the arm, % of arm length (a
        property, see there).
    initial_tip_error_pct : float
        Tip error E of the transferred policy rolled out, % of arm length.
    length_scale : float or None
        The scale that centres the module lengths within the limits
        (``scale="lengths"``): ``scale / length_scale`` is how far
        ``scale="auto"`` moved the arm to bring the targets within reach.
    policy_selection : list of dict or None
        With a grid policy of ``n_components="auto"``: every grid tried,
        smallest first (``cells``, ``n_components``,
        ``initial_tip_error_pct``); ``None`` otherwise.
    mount : ndarray, shape (3, 3), or None
        The robot's base axes in the arm's base frame (``transfer(...,
        mount=...)``): the identity unless the base was turned. ``targets``,
        ``octopus`` and ``octopus_tips`` are in the robot's frame; ``targets
        @ mount.T`` are the same targets in the arm's.
    continuity : float or None
        The extraction's pull between time steps (``transfer(...,
        continuity=...)``; 0 by default, ``None`` where unknown).

    The refinement aims at ``problem.goals``: the targets, or where one is
    out of reach, the nearest point the robot's tip can reach.
    """

    robot: StiffFlop
    problem: RefinementProblem
    method: str | None
    scale: float | None
    octopus: LinkChain | None
    context: np.ndarray | None
    octopus_tips: np.ndarray | None
    targets: np.ndarray
    raw_params: np.ndarray | None
    params: np.ndarray | None
    n_projected: int | None
    link_surfaces: np.ndarray | None
    model: object | None
    extraction_error_pct: float | None
    initial_tip_error_pct: float
    length_scale: float | None = None
    policy_selection: list | None = None
    mount: np.ndarray | None = None
    continuity: float | None = None

    @property
    def mount_deg(self) -> float:
        """The angle the robot's base is turned by from the arm's base frame (``mount``), degrees."""
        if self.mount is None:
            return 0.0
        return float(np.degrees(np.arccos(np.clip((np.trace(self.mount) - 1) / 2, -1.0, 1.0))))

    @property
    def reach_gaps_pct(self) -> np.ndarray:
        """How far each target lies beyond the robot's reach, (n_eval,), % of the arm length: its
        distance from ``problem.goals``, the nearest point the robot's tip reaches within its limits
        (0 where it reaches it), at :data:`~octoskill.problem.EVAL_TIMES`."""
        return 100 * np.linalg.norm(self.problem.goals - self.targets, axis=1) / self.problem.arm_length

    @property
    def reach_floor_pct(self) -> float:
        """The least tip error E any policy can reach, % of the arm length: the mean of
        :attr:`reach_gaps_pct`, as E averages (0 where the robot reaches every target;
        :meth:`RefinementProblem.reach_floor_pct <octoskill.problem.RefinementProblem.reach_floor_pct>`
        solves for the nearest points again)."""
        return float(self.reach_gaps_pct.mean())

    @property
    def shape_error_pct(self) -> float | None:
        """How far the robot is from the arm's shape: the mean distance of its module ends (the tip
        left out) from the arm's points at the module boundaries (:func:`~octoskill.extraction.module_ends`),
        over the time steps of ``params``, % of the arm length.

        ``None`` for a single module (no end but the tip), or where ``params`` or ``octopus`` is missing.
        The ``"tip"`` extraction keeps it small where the limits allow; a pull between time
        steps (``transfer(..., continuity=...)``) raises it.
        """
        if self.params is None or self.octopus is None or self.robot.n_modules == 1:
            return None
        ends = module_ends(self.octopus.n_links, self.robot.n_modules)[:-1]
        off = self.robot.module_frames(self.params)[:, :-1, :3, 3] - self.octopus.base_positions()[:, ends]
        return float(100 * np.linalg.norm(off, axis=-1).mean() / self.octopus.arm_length)


def _at_eval_times(values):
    """Values (n_t, ...) over normalised time [0, 1], interpolated at :data:`EVAL_TIMES`: (n_eval, ...)."""
    v = np.asarray(values, dtype=float)
    t = np.linspace(0, 1, len(v))
    columns = v.reshape(len(v), -1).T
    return np.stack([np.interp(EVAL_TIMES, t, c) for c in columns], axis=1).reshape((len(EVAL_TIMES),) + v.shape[1:])


def _robot_tips(robot: StiffFlop, params: np.ndarray) -> np.ndarray:
    """The robot's tips (n_eval, 3) at :data:`EVAL_TIMES` for a motion ``[alpha, beta, L]`` (n_t, n_m, 3), as
    a rollout places them: between time steps the robot moves along the line between their ``(u, v, e)``
    (not between their tips: an arm's tip between two poses is not the mean of theirs)."""
    l0 = robot.module_length
    return robot.tip(from_uve(_at_eval_times(to_uve(params, l0)), l0))


def _targets(chain: LinkChain, scale: float, goal) -> np.ndarray:
    """The targets of E at the arm's scale ``scale``: its tips at the evaluation times, or at t = 1
    the goal asked for (a reach target, base frame, at the arm's own scale), not the model's estimate of it."""
    targets = _at_eval_times(scale * chain.base_positions()[:, -1])
    if goal is not None:
        targets[-1] = scale * goal
    return targets


#: The arm's scales on the robot by name (:func:`transfer`).
SCALES = ("auto", "lengths")

#: How far (in log scale) ``scale="auto"`` steps inside the scales at which
#: the robot reaches every target (at most half their range), so that the
#: targets do not sit on its limits.
REACH_MARGIN = 0.05

#: The scales ``scale="auto"`` first tries, relative to the length scale.
_SCAN = np.exp(np.linspace(np.log(0.4), np.log(2.5), 21))


def _reach_scale(robot: StiffFlop, targets: np.ndarray, arm_length: float, start: np.ndarray, *,
                 random_state=0) -> tuple[float, bool]:
    """The factor ``m`` nearest 1 at which ``robot`` reaches ``m * targets``, or comes closest to them,
    and whether it reaches them.

    First a scan: the targets' distances from the robot's reach at each
    factor of :data:`_SCAN` (:meth:`StiffFlop.nearest_reachable`, started
    from the neighbouring factor's configurations, outward from ``start``,
    those nearest the targets at ``m = 1``, (n_targets, n_modules, 3)). Then,
    from the scanned factor that reaches them nearest 1, or else comes
    closest, bounded least squares over a configuration per target and ``u
    = log m``: the residuals are each target's distance from its tip,
    ``tip(c_i) / m - target_i``, in arm lengths (so that scaling does not
    pay by itself), and a weak ``1e-3 (u - u*)`` that picks, among the
    scales that reach every target, the one nearest ``u*``; reweighted
    (Weiszfeld) so that, where none reaches them all, the mean distance is
    least, as in the tip error E. With ``u* = 0`` it finds the edge of the
    scales that reach them nearest 1, then, towards twice as far, the far
    edge. The result lies :data:`REACH_MARGIN` inside the near edge, or
    halfway to the far one where they are closer than twice that.
    """
    from scipy.optimize import least_squares

    n_m, n_e = robot.n_modules, len(targets)
    n_c = 3 * n_m
    lo, hi = robot.bounds()
    lo = np.concatenate([np.tile(lo, n_e), [np.log(0.25 * _SCAN[0])]])
    hi = np.concatenate([np.tile(hi, n_e), [np.log(4.0 * _SCAN[-1])]])
    weight = 1e-3

    def distances(m, x0, quick=True):
        """Distances of ``m * targets`` from the robot's reach (arm lengths), and the configurations."""
        pts = m * targets
        near, at = robot.nearest_reachable(pts, atol=REACHED * m * arm_length, starts=4 if quick else 12,
                                           polish=not quick, random_state=random_state, x0=x0,
                                           return_params=True)
        return np.linalg.norm(near - pts, axis=1) / (m * arm_length), at

    # The scan, outward from m = 1 both ways, each factor started from its
    # neighbour's configurations. A way stops where the robot reaches every
    # target, beyond where the other way did, or once the mean distance has
    # grown three times running.
    centre = int(np.argmin(np.abs(np.log(_SCAN))))
    scanned = {centre: (np.linalg.norm(robot.tip(start) - targets, axis=1) / arm_length, start)}
    ways = {1: [centre], -1: [centre]}
    reached_at = np.inf
    for step in range(1, len(_SCAN)):
        for way, path in ways.items():
            k = centre + way * step
            if path is None or not 0 <= k < len(_SCAN) or step > reached_at:
                continue
            scanned[k] = distances(_SCAN[k], scanned[path[-1]][1])
            path.append(k)
            means = [scanned[j][0].mean() for j in path[-4:]]
            if scanned[k][0].max() <= 10 * REACHED:
                reached_at = min(reached_at, step)
                ways[way] = None
            elif len(means) == 4 and all(np.diff(means) > 0):
                ways[way] = None
    keys = sorted(scanned)
    dist = np.array([scanned[j][0] for j in keys])
    reach = dist.max(axis=1) <= 10 * REACHED
    k = keys[int(np.argmin(np.where(reach, np.abs(np.log(_SCAN[keys])), np.inf))) if reach.any()
             else int(np.argmin(dist.mean(axis=1)))]

    def configs(z):
        return z[:-1].reshape(n_e, n_m, 3)

    def residuals(z, w, pull):
        d = (robot.tip(configs(z)) / np.exp(z[-1]) - targets) / arm_length
        return np.concatenate([(w[:, None] * d).ravel(), [weight * (z[-1] - pull)]])

    def jacobian(z, w, pull):
        m = np.exp(z[-1])
        c = configs(z)
        jac = np.zeros((3 * n_e + 1, n_c * n_e + 1))
        tips_jac = robot.end_jacobians(c)[:, -1] / (m * arm_length)       # (n_e, 3, n_c)
        for i in range(n_e):
            jac[3 * i:3 * i + 3, n_c * i:n_c * (i + 1)] = w[i] * tips_jac[i]
        jac[:-1, -1] = -(w[:, None] * robot.tip(c) / (m * arm_length)).ravel()
        jac[-1, -1] = weight
        return jac

    def solve(z, pull):
        w = np.ones(n_e)
        for _ in range(8):
            fit = least_squares(residuals, z, jac=jacobian, bounds=(lo, hi), args=(w, pull))
            off = np.linalg.norm(fit.fun[:-1].reshape(n_e, 3), axis=1) / w  # each target's distance
            done = abs(fit.x[-1] - z[-1]) < 1e-4
            z = fit.x
            if off.max() <= 10 * REACHED or done:
                break
            w = 1 / np.sqrt(np.maximum(off, 10 * REACHED))
        return z, bool(off.max() <= 10 * REACHED)

    near, ok = solve(np.append(np.clip(scanned[k][1].ravel(), lo[:-1], hi[:-1]), np.log(_SCAN[k])), 0.0)
    u = near[-1]
    if not ok:
        return float(np.exp(u)), False  # no scale reaches them all: this one comes closest
    away = np.sign(u)
    far, ok = solve(near, u + away * np.log(2.0))
    width = abs(far[-1] - u) if ok else 0.0
    inside = u + away * min(REACH_MARGIN, width / 2)
    if not distances(np.exp(inside), configs(near), quick=False)[0].any():  # every target returned as it is
        return float(np.exp(inside)), True
    return float(np.exp(u)), True


#: How far (radians) ``mount="auto"`` turns the robot's base beyond the least
#: tilt at which it reaches every target, so that they do not sit on its limits.
MOUNT_MARGIN = 0.05

#: The tilts ``mount="auto"`` starts from besides none: (x, y) of rotation
#: vectors about axes across the base direction.
_MOUNT_STARTS = np.array([[a * np.cos(p), a * np.sin(p)]
                          for a in (np.pi / 4, np.pi / 2, 3 * np.pi / 4)
                          for p in np.arange(4) * np.pi / 2])


def _mount(robot: StiffFlop, targets: np.ndarray, arm_length: float, start: np.ndarray, *,
           scale_pull: float | None = None) -> tuple[np.ndarray, float]:
    """The tilt of the robot's base, and unless ``scale_pull`` is None the factor ``m``, at which it reaches
    ``targets``.

    A tilt is a turn about an axis across the base direction: the robot
    reaches the same points turned about its own base axis (its first
    module's alpha is free), so no other turn reaches more. Bounded least
    squares over a configuration per target, the tilt's rotation vector
    ``w = (w_x, w_y, 0)`` (the base axes ``M`` in the arm's base frame) and,
    given ``scale_pull``, ``u = log m``: the residuals are each target's
    distance from the robot's tip brought into the arm's frame, ``M tip(c_i)
    / m - target_i``, in arm lengths, and weak ``1e-3 w`` and ``1e-3 (u -
    scale_pull)`` that pick, among the tilts (and scales) that reach every
    target, the one nearest none (and ``u = scale_pull``), in radians and
    log scale alike. From no tilt (configurations ``start``, (n_targets,
    n_modules, 3)) and from :data:`_MOUNT_STARTS`. The least tilt that
    reaches them all, continued :data:`MOUNT_MARGIN` (or half, or a quarter
    of it) further where the robot still reaches them there; where none
    does, the one that comes closest (reweighted, as in :func:`_reach_scale`),
    if closer than none. Returns ``(M, m)``; ``(identity, 1)`` where nothing
    is closer.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    n_e, n_m = len(targets), robot.n_modules
    n_c = 3 * n_m * n_e
    lo, hi = robot.bounds()
    n_u = int(scale_pull is not None)
    pull = np.zeros(2 + n_u)
    pull[2:] = scale_pull if n_u else 0.0
    lb = np.concatenate([np.tile(lo, n_e), np.full(2, -np.pi), np.full(n_u, np.log(0.25 * _SCAN[0]))])
    ub = np.concatenate([np.tile(hi, n_e), np.full(2, np.pi), np.full(n_u, np.log(4.0 * _SCAN[-1]))])
    weight = 1e-3

    def parts(z):
        return (z[:n_c].reshape(n_e, n_m, 3), Rotation.from_rotvec(np.append(z[n_c:n_c + 2], 0.0)).as_matrix(),
                np.exp(z[n_c + 2:].sum()))

    def off(z):
        """Each target's distance from the robot's tip in the arm's frame, arm lengths, (n_e, 3)."""
        c, m_rot, m = parts(z)
        return (robot.tip(c) @ m_rot.T / m - targets) / arm_length

    def residuals(z, w):
        return np.concatenate([(w[:, None] * off(z)).ravel(), weight * (z[n_c:] - pull)])

    def distances(z):
        return np.linalg.norm(off(z), axis=1)

    def jacobian(z, w):
        c, m_rot, m = parts(z)
        rot = np.append(z[n_c:n_c + 2], 0.0)
        jac = np.zeros((3 * n_e + 2 + n_u, len(z)))
        tips = robot.tip(c) @ m_rot.T / (m * arm_length)                    # (n_e, 3), arm's frame
        ends = m_rot @ robot.end_jacobians(c)[:, -1] / (m * arm_length)     # (n_e, 3, 3 n_m)
        # d(M p)/dw = -[M p]_x J_l(w), J_l the left Jacobian of the rotation vector.
        a = np.linalg.norm(rot)
        k = cross_matrix(rot)
        left = np.eye(3) + (0.5 * k if a < 1e-8 else (1 - np.cos(a)) / a ** 2 * k + (a - np.sin(a)) / a ** 3 * k @ k)
        for i in range(n_e):
            jac[3 * i:3 * i + 3, 3 * n_m * i:3 * n_m * (i + 1)] = w[i] * ends[i]
            jac[3 * i:3 * i + 3, n_c:n_c + 2] = -w[i] * (cross_matrix(tips[i]) @ left)[:, :2]
            if n_u:
                jac[3 * i:3 * i + 3, -1] = -w[i] * tips[i]
        jac[3 * n_e:, n_c:] = weight * np.eye(2 + n_u)
        return jac

    def fit(z, w=None):
        w = np.ones(n_e) if w is None else w
        return least_squares(residuals, z, jac=jacobian, bounds=(lb, ub), args=(w,)).x

    c0 = np.clip(start.ravel(), lb[:n_c], ub[:n_c])
    none = distances(np.concatenate([c0, np.zeros(2 + n_u)])).mean()
    found = [fit(np.concatenate([c0, w0, np.zeros(n_u)])) for w0 in np.vstack([np.zeros(2), _MOUNT_STARTS])]
    reach = [z for z in found if distances(z).max() <= 10 * REACHED]
    if reach:
        z = min(reach, key=lambda z: float(np.sum((z[n_c:] - pull) ** 2)))
    else:
        # None reaches them all: the mean distance least, as in the tip error E, by reweighting
        # (Weiszfeld) the three that come closest in least squares.
        def closest(z):
            for _ in range(8):
                z = fit(z, 1 / np.sqrt(np.maximum(distances(z), 10 * REACHED)))
            return z

        z = min((closest(z) for z in sorted(found, key=lambda z: distances(z).mean())[:3]),
                key=lambda z: distances(z).mean())
        if distances(z).mean() >= none - 10 * REACHED:
            return np.eye(3), 1.0
        _, m_rot, m = parts(z)
        return m_rot, float(m)
    # A little further along the same turn, where the robot still reaches every target.
    c, m_rot, m = parts(z)
    w = np.append(z[n_c:n_c + 2], 0.0)
    angle = np.linalg.norm(w)
    for margin in MOUNT_MARGIN / 2.0 ** np.arange(3) if angle > 0 else ():
        further = Rotation.from_rotvec(w * (angle + margin) / angle).as_matrix()
        pts = m * targets @ further
        if np.array_equal(robot.nearest_reachable(pts, atol=REACHED * m * arm_length, x0=c), pts):
            return further, float(m)
    return m_rot, float(m)


#: The robot's base mounts by name (:func:`transfer`).
MOUNTS = ("auto", "fixed")


def check_mount(mount):
    """``mount`` of :func:`transfer` checked: ``"auto"``, ``"fixed"`` or a rotation matrix (3, 3)."""
    if isinstance(mount, str):
        return check_choice(mount, "mount", MOUNTS)
    m = as_float_array(mount, "mount", shape=(3, 3))
    _check_rotation(m, "mount")
    return m


def _remounted(chain: LinkChain, goal, mount: np.ndarray):
    """``chain`` and ``goal`` (or None) measured from the base turned by ``mount``."""
    if np.array_equal(mount, np.eye(3)):
        return chain, goal
    return chain.remounted(mount), None if goal is None else goal @ mount


def check_scale(scale):
    """``scale`` of :func:`transfer` checked: ``"auto"``, ``"lengths"`` or a positive factor."""
    if isinstance(scale, str):
        return check_choice(scale, "scale", SCALES)
    return check_float(scale, "scale", positive=True)


def transfer(chain_or_model, robot: StiffFlop | None = None, context=None, *,
             method: str = TRANSFER["method"], scale="auto", mount="auto", policy_model=None,
             gamma: float = TRANSFER["gamma"], continuity: float = TRANSFER["continuity"],
             n_links: int | None = None, random_state=0) -> Transfer:
    """Move a learnt arm motion onto a robot of constant-curvature modules.

    Parameters
    ----------
    chain_or_model : LinkChain or DSGMR
        The octopus motion (the smoothed demonstration or a reproduction),
        or a fitted octopus model, whose reproduction (for ``context``) is
        transferred.
    robot : StiffFlop, optional
        Defaults to ``StiffFlop()`` (two 5 cm modules).
    context : array_like, shape (n_context,), optional
        For a model fitted with a context: the context to reach, e.g. a new
        target (base frame, metres). The octopus motion is the model's
        generalisation for it, and when the context is the reach target
        (``fit(..., context="target")``) the refinement's goal at t = 1 is
        the target itself, the goals at t = 0.2 and 0.5 the generalised
        motion's tips.
    method : {"tip", "chord", "base", "journal"}
        Module extraction, see :func:`octoskill.extraction.extract_modules`.
    scale : {"auto", "lengths"} or float
        Global rescale of the arm (the tip error is in % of the arm's length,
        so the scale changes what the robot can reach, not the measure). ``"lengths"``
        centres the module lengths of the whole motion (geometrically)
        within ``[L0, max_stretch L0]``. ``"auto"``: that scale, unless the
        robot cannot reach the targets at it (an arm that coils further than
        the modules bend brings its tip closer to its base than they can);
        then the scale nearest to it, by ratio, at which the robot reaches
        every target, :data:`REACH_MARGIN` inside that range (at most halfway
        across it), or where none does, the scale at which the robot comes
        closest to them (the least floor of E,
        :meth:`~octoskill.problem.RefinementProblem.reach_floor_pct`).
    mount : {"auto", "fixed"} or array_like, shape (3, 3)
        How the robot's base is turned from the arm's base frame (its axes
        in that frame; the robot's base stays at the arm's). ``"fixed"``: not
        at all, the paper's transfer. ``"auto"``: not at all where the robot
        reaches the targets at the chosen scale; otherwise the least tilt (a
        turn about an axis across the base direction; with ``scale="auto"``,
        together with the scale nearest the length scale) at which it
        reaches every target, :data:`MOUNT_MARGIN` further where it still
        does, or where none does, the tilt that brings it closest (a
        STIFF-FLOP sits on a positioning arm; an arm that coils further than
        the modules bend asks for its base turned). A rotation matrix: that
        turn, and the scale chosen from it. The targets, the octopus motion
        and the goal are then all measured in the turned frame;
        ``Transfer.mount`` records the turn.
    policy_model : SurfaceDSGMR, optional
        The robot's DS-GMR model over ``[s, t, u, v, e]``, unfitted: its
        settings are used (it is cloned, and given ``random_state``). By
        default ``SurfaceDSGMR(**octoskill.defaults.ROBOT_MODEL)``; its GMM is
        the policy that refinement changes. With ``layout="grid"`` an int
        ``n_components`` is the number of cells in t, with one cell per
        module in s; ``"auto"`` tries the numbers of cells in t of the
        octopus model's candidates (:func:`~octoskill.dsgmr.grid_candidates`),
        smallest first, and judges each by its policy's tip error before
        refinement above the floor no policy can beat (the targets'
        distances from ``problem.goals``): it stops at one within
        :data:`~octoskill.dsgmr.CLOSE_PCT` % of the arm length of that floor
        and keeps the smallest as good as the best
        (:func:`~octoskill.dsgmr.close_to_best`, the rule the octopus
        model's ``"auto"`` applies to its reproduction). Refinement changes
        only what the cells output (the centres' u, v, e:
        ``problem.refined``); their place and shape are
        the layout's; those outputs start where the robot's motion, from its
        initial state, follows the extracted motion in least squares
        (:meth:`RefinementProblem.imitate
        <octoskill.problem.RefinementProblem.imitate>`), not at the fit to
        the attractor. With ``layout="em"`` it changes the centres and the
        first eigencomponents of the covariances (the paper's policy).
    gamma : float
        Reward bandwidth, 1/m.
    continuity : float, default 0
        For ``method="tip"``, a pull of every time step's module parameters
        towards the previous step's (see
        :func:`~octoskill.extraction.extract_modules`): the robot between
        time steps comes closer to the arm's tip, its module ends farther
        from the arm (``Transfer.shape_error_pct``). 0, the default, keeps
        the shape.
    n_links : int, optional
        Arm-index resolution of the robot surfaces; defaults to the chain's.
    random_state : int, optional
        Seed of the robot model's EM.

    Returns
    -------
    Transfer
    """
    from sklearn.base import clone

    from .dsgmr import CLOSE_PCT, DSGMR, SurfaceDSGMR, close_to_best, grid_candidates

    goal = None
    if isinstance(chain_or_model, DSGMR):
        chain = chain_or_model.reproduce(context=context)
        if context is not None and chain_or_model.context_kind_ == "target":
            goal = np.asarray(context, dtype=float)
    elif isinstance(chain_or_model, LinkChain):
        if context is not None:
            raise ValueError("context needs a DSGMR model fitted with a context, not a LinkChain")
        chain = chain_or_model
    else:
        raise TypeError(f"chain_or_model must be a LinkChain or a fitted DSGMR, got {type(chain_or_model).__name__}")
    gamma = check_float(gamma, "gamma", positive=True)
    continuity = check_float(continuity, "continuity", nonnegative=True)
    robot = StiffFlop() if robot is None else robot
    if not isinstance(robot, StiffFlop):
        raise TypeError(f"robot must be a StiffFlop, got {type(robot).__name__}")
    n_m = robot.n_modules
    n_links = chain.n_links if n_links is None else check_int(n_links, "n_links", minimum=n_m)
    if chain.n_links < n_m:
        raise ValueError(f"chain has {chain.n_links} links, fewer than the robot's {n_m} modules")
    mol_arm = module_of_link(chain.n_links, n_m)
    lengths = np.stack([chain.x[:, mol_arm == m, 3].sum(axis=1) for m in range(n_m)], axis=1)
    reached = False
    scale, mount = check_scale(scale), check_mount(mount)
    l0 = robot.module_length
    by_lengths = float(np.sqrt(l0 * robot.max_stretch * l0) / np.sqrt(lengths.min() * lengths.max()))
    choice, scale = (scale, by_lengths) if isinstance(scale, str) else (None, scale)
    turn = isinstance(mount, str) and mount == "auto"
    if isinstance(mount, str):
        mount = np.eye(3)
    else:  # the turn given: the scale is chosen from it
        chain, goal = _remounted(chain, goal, mount)
    if choice == "auto" or turn:
        targets = _targets(chain, scale, goal)
        near, configs = robot.nearest_reachable(targets, atol=REACHED * scale * chain.arm_length,
                                                return_params=True)
        reached = np.array_equal(near, targets)  # and at round-off from these, the targets below
        if not reached and choice == "auto":
            factor, by_scale = _reach_scale(robot, targets, scale * chain.arm_length, configs)
            scale *= factor
            turn = turn and not by_scale
            if turn:  # no scale reaches every target: the base is turned, from the nearest at this one
                targets = _targets(chain, scale, goal)
                configs = robot.nearest_reachable(targets, atol=REACHED * scale * chain.arm_length,
                                                  return_params=True)[1]
        if not reached and turn:
            mount, factor = _mount(robot, targets, scale * chain.arm_length, configs,
                                   scale_pull=np.log(by_lengths / scale) if choice == "auto" else None)
            scale *= factor
            chain, goal = _remounted(chain, goal, mount)
    x = chain.x.copy()
    x[..., 3] *= scale
    octopus = LinkChain(x, chain.base_rotation, duration=chain.duration, frames=chain.frames)

    raw = extract_modules(octopus, n_m, method, robot, continuity)
    params, moved = robot.project(raw)
    tips_oct = octopus.base_positions()[:, -1]
    targets = _targets(chain, scale, goal)
    arm_length = octopus.arm_length

    # Robot model: piecewise-constant (u, v, e) surfaces over (t, s).
    mol = module_of_link(n_links, n_m)
    uve = to_uve(params, l0)
    surfaces = uve[:, mol, :]
    # The robot starts where the transferred motion starts, moving as it does:
    # a reproduction is an initial-value problem (the attractor at t = 0 is
    # the pose only for an arm at rest).
    template = SurfaceDSGMR(**ROBOT_MODEL) if policy_model is None else policy_model
    if not isinstance(template, SurfaceDSGMR):
        raise TypeError(f"policy_model must be a SurfaceDSGMR (unfitted settings), got {type(template).__name__}")
    template = clone(template).set_params(initial="demonstration", random_state=random_state)
    # Where a target is out of the robot's reach, refinement aims at the
    # nearest point it can reach; the error is still measured to the target.
    goals = targets.copy() if reached else robot.nearest_reachable(targets, atol=REACHED * arm_length)

    def policy(model):
        """The fitted robot model and its refinement problem."""
        model.fit(surfaces)
        x0, v0 = uve[0], initial_velocity(uve, 1.0 / (chain.n_t - 1))
        w, residual = split_covariances(model.covariances_)
        spread = model.training_data(surfaces).std(axis=0)
        spread[spread < 1e-9] = 1.0
        per_centre = np.broadcast_to(spread, model.means_.shape)
        refined = None
        if model.layout == "grid":
            # The cells' place and shape are the layout; refinement changes what they output.
            outputs = np.zeros_like(model.means_, dtype=bool)
            outputs[:, OUTPUTS] = True
            refined = policy_vector(outputs, np.zeros_like(outputs)) > 0
        problem = RefinementProblem(priors=model.priors_, residual_cov=residual, s=np.linspace(0, 1, n_links),
                                    module_of_link=mol, n_t=chain.n_t, kp=model.kp_, kv=model.kv_,
                                    robot=robot, targets=targets, gamma=gamma,
                                    policy0=policy_vector(model.means_, w),
                                    scale=policy_vector(per_centre, per_centre), arm_length=arm_length,
                                    x0=x0, v0=v0, goals=goals, refined=refined)
        if model.layout == "grid":
            # The attractor the cells were fitted to carries the motion's second
            # differences, finer than the cells resolve; their outputs are chosen
            # instead so that the robot's own motion follows the extracted one.
            problem.policy0 = problem.imitate(uve)
        return model, problem, float(problem.rollouts(problem.policy0)["error_pct"][0])

    n = template.n_components
    if template.layout == "grid" and n == "auto":
        # Cells in t from the octopus model's candidates, no finer than the frames; each is
        # judged by the tip error of its policy before refinement, which refinement must remove.
        cells = [g[1] for g in grid_candidates(None, chain.n_t)]
    elif template.layout == "grid" and isinstance(n, numbers.Integral) and not isinstance(n, bool):
        cells = [int(n)]
    else:
        cells = [None]  # the model's own n_components
    # Judged above the floor no policy can beat: where a target is out of reach, what is left
    # for refinement to remove.
    floor = tip_error_pct(goals, targets, arm_length)
    tried = []
    for n_t_cells in cells:
        model = clone(template)
        if n_t_cells is not None:
            model.set_params(n_components=(n_m, n_t_cells))  # one cell per module in s
        tried.append(policy(model))
        if len(cells) > 1 and tried[-1][2] - floor <= CLOSE_PCT:
            break  # as close as any larger grid would count as
    keep = int(np.flatnonzero(close_to_best([t[2] - floor for t in tried]))[0])  # the smallest as good as the best
    model, problem, initial_error = tried[keep]
    selection = [dict(cells=m.grid_cells_, n_components=m.n_components_, initial_tip_error_pct=err)
                 for m, _, err in tried] if len(cells) > 1 else None
    return Transfer(robot=robot, problem=problem, method=method, scale=float(scale), octopus=octopus,
                    context=None if context is None else np.asarray(context, dtype=float),
                    octopus_tips=tips_oct, targets=targets, raw_params=raw, params=params,
                    n_projected=int(moved.sum()), link_surfaces=link_surfaces(params, n_links),
                    model=model, extraction_error_pct=tip_error_pct(_robot_tips(robot, params), targets, arm_length),
                    initial_tip_error_pct=initial_error, length_scale=by_lengths, policy_selection=selection,
                    mount=mount, continuity=continuity)
