"""Module extraction: the octopus arm as constant-curvature modules (DESIGN step 10).

The arm's link chain is split into one sub-surface per module; each module's
``(alpha, beta, L)`` per time step comes from the frames at its two ends
(the journal's ``R = R_start^T R_end``, ``alpha = atan2(R_23, R_13)``,
``beta = arccos(R_33)``, ``L = sum dL``), from the chord to the arm's point
at the module boundary (the robot's module ends lie on the arm), or, as
:func:`octoskill.transfer` does by default, from the configuration within
the limits whose tip is closest to the arm's (``"tip"``).
The robot policy is learnt over the singularity-free module parameters
``u = beta cos(alpha)``, ``v = beta sin(alpha)``, ``e = L / L0 - 1`` (alpha
is undefined at beta = 0; u, v are not); the maps both ways are
octoskill-core's, in Rust, as are the kinematics of the modules.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, check_float, check_int
from .defaults import EXTRACTIONS
from .link_chain import LinkChain, euler_zyx_angles
from .robot import StiffFlop, cc_transform

__all__ = ["EXTRACTIONS", "module_of_link", "module_ends", "extract_modules", "to_uve", "from_uve", "link_surfaces"]


# Weight of the module-boundary points against the tip in the "tip"
# extraction: small, so that the tip lands on the octopus tip wherever the
# robot can reach it, large enough to choose among the robot's redundant
# solutions (six numbers for three coordinates) the one shaped like the arm.
_SHAPE_WEIGHT = 0.02


def module_of_link(n_links: int, n_modules: int) -> np.ndarray:
    """Module index of every link: equal shares of the arm, base to tip."""
    return (np.arange(n_links) * n_modules) // n_links


def module_ends(n_links: int, n_modules: int) -> np.ndarray:
    """Index of the arm's point (of ``n_links + 1``, base first) at the end of every module, shape (n_modules,).

    The last is the tip (``n_links``); the others are where the next module starts.
    """
    n_links = check_int(n_links, "n_links", minimum=1)
    n_modules = check_int(n_modules, "n_modules", minimum=1)
    if n_modules > n_links:
        raise ValueError(f"n_modules must be at most n_links ({n_links}): every module needs a link, got {n_modules}")
    mol = module_of_link(n_links, n_modules)
    return np.array([np.flatnonzero(mol == m)[-1] + 1 for m in range(n_modules)], dtype=int)


def extract_modules(chain: LinkChain, n_modules: int, method: str = "chord",
                    robot: StiffFlop | None = None, continuity: float = 0.0) -> np.ndarray:
    """Module parameters ``[alpha, beta, L]`` per time step, shape (n_t, n_modules, 3).

    Parameters
    ----------
    chain : LinkChain
        The arm (already at the robot's scale), in its base frame.
    n_modules : int
    method : {"chord", "tip", "base", "journal"}
        ``"journal"``: frames at both ends of every module's sub-surface, the
        first module measured from the arm's own first link (which swings
        with the smoothed base). ``"base"``: the same, but the first module
        measured from the fixed base frame, where the robot is mounted.
        ``"chord"``: each module is the arc that starts from the robot's own
        end frame of the previous module (tangent continuous) and ends on the
        arm's point at the module boundary, so the robot's module ends,
        and its tip, lie on the arm (when no limit is in the way).
        ``"tip"``: per time step, the configuration within the robot's
        limits whose tip is closest to the arm's tip, and among those the
        one whose module ends are closest to the arm's points at the module
        boundaries (bounded least squares, started from the previous time
        step's solution and from the chord's). Where the arm bends
        further than the limits allow, the chord's modules are clipped one
        by one and the tip error accumulates; this one spends the limits
        where the tip needs them.
    robot : StiffFlop, optional
        For ``"chord"``, the limits each module's solution is projected onto
        before the next module starts from it; required by ``"tip"``.
    continuity : float, default 0
        For ``"tip"``: the weight of a time step's change of ``(u, v, e)``
        from the previous step's solution (times L0, against the tip's
        distance); 0 for none. A pull chooses, among the robot's redundant
        configurations, one nearer the previous step's (a last, far weaker
        pull towards that choice puts the tip back where the limits let
        it): the robot moves between time steps along the line between
        their ``(u, v, e)``, so its tip between two steps comes closer to
        the arm's path. It does so at the cost of the shape: across the
        shipped family (``benches/continuity.py``) 0.1 brought the policy's
        error before refinement from 0.088 to 0.071 % in the median (two
        modules) and put the module ends 12.3 instead of 7.2 % of the arm
        length from the arm's (:attr:`Transfer.shape_error_pct
        <octoskill.robot_transfer.Transfer.shape_error_pct>`), and the
        paper's three-component policy started farther away (8.6 against
        6.2 %).
    """
    method = check_choice(method, "method", EXTRACTIONS)
    continuity = check_float(continuity, "continuity", nonnegative=True)
    if continuity > 0 and method != "tip":
        raise ValueError(f"continuity applies to method='tip' only, got method={method!r} with continuity={continuity:g}")
    if method == "tip":
        if not isinstance(robot, StiffFlop):
            raise TypeError("method='tip' needs the robot (its limits): pass robot=StiffFlop(...)")
        return _tip_first(chain, n_modules, robot, continuity)
    pts, frames = chain.positions(return_frames=True)
    rb = chain.base_rotation
    # Everything in the base frame: the robot's z is the arm's base direction.
    pts = pts @ rb
    frames = np.swapaxes(rb, 0, 1) @ frames
    n_t, n_l = chain.n_t, chain.n_links
    mol = module_of_link(n_l, n_modules)
    ends = module_ends(n_l, n_modules)
    out = np.empty((n_t, n_modules, 3))
    if method in ("journal", "base"):
        for m in range(n_modules):
            if m == 0:
                start = frames[:, 0] if method == "journal" else np.broadcast_to(np.eye(3), (n_t, 3, 3))
            else:
                start = frames[:, ends[m - 1] - 1]  # the previous module's last link
            r = np.swapaxes(start, 1, 2) @ frames[:, ends[m] - 1]
            out[:, m, 0] = np.arctan2(r[:, 1, 2], r[:, 0, 2])
            out[:, m, 1] = np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0))
            out[:, m, 2] = chain.x[:, mol == m, 3].sum(axis=1)
        return out
    frame = np.broadcast_to(np.eye(4), (n_t, 4, 4))
    for m in range(n_modules):
        if m > 0:  # the robot's own end frame of the modules so far
            frame = _core.cc_frames(np.ascontiguousarray(out[:, :m]))[:, -1]
        target = pts[:, ends[m]]
        d = np.einsum("tji,tj->ti", frame[:, :3, :3], target - frame[:, :3, 3])
        rho = np.hypot(d[:, 0], d[:, 1])
        half = np.arctan2(rho, d[:, 2])  # the chord leaves the start tangent at beta / 2
        chord = np.linalg.norm(d, axis=1)
        out[:, m, 0] = np.arctan2(d[:, 1], d[:, 0])
        out[:, m, 1] = 2 * half
        out[:, m, 2] = chord / np.sinc(half / np.pi)
        if robot is not None:
            out[:, m] = robot.clip_modules(out[:, m])[0]
    return out


def _uve_jacobian(params: np.ndarray, l0: float) -> np.ndarray:
    """Derivatives of :func:`to_uve` by ``[alpha, beta, L]``, shape params.shape[:-1] + (3, 3)."""
    a, b = params[..., 0], params[..., 1]
    jac = np.zeros(params.shape[:-1] + (3, 3))
    jac[..., 0, 0], jac[..., 0, 1] = -b * np.sin(a), np.cos(a)
    jac[..., 1, 0], jac[..., 1, 1] = b * np.cos(a), np.sin(a)
    jac[..., 2, 2] = 1.0 / l0
    return jac


def _fit_configuration(robot: StiffFlop, x: np.ndarray, target: np.ndarray, boundary=None, towards=None,
                       pull: float = 0.0):
    """Bounded least squares from ``x`` (flat ``[alpha, beta, L]``): the tip on ``target`` (3,), the module
    ends near ``boundary`` (n_modules - 1, 3; None: not at all), weighted by ``_SHAPE_WEIGHT``, and
    ``(u, v, e)`` near ``towards`` (n_modules, 3; None: not at all), ``pull`` L0 a unit.

    The ``"tip"`` extraction's step; a ``scipy.optimize.least_squares`` result.
    """
    from scipy.linalg import block_diag
    from scipy.optimize import least_squares

    n_modules, l0 = robot.n_modules, robot.module_length
    lo, hi = robot.bounds()
    # Rows as the residuals': the tip, then the weighted module ends before it.
    rows = np.concatenate([[n_modules - 1], np.arange(n_modules - 1)])[:1 if boundary is None else n_modules]
    weight = np.concatenate([[1.0], np.full(n_modules - 1, _SHAPE_WEIGHT)])[:len(rows), None, None]

    def residuals(p):
        q = p.reshape(n_modules, 3)
        frames = robot.module_frames(q)[:, :3, 3]
        r = [frames[-1] - target]
        if boundary is not None:
            r.append(_SHAPE_WEIGHT * (frames[:-1] - boundary).ravel())
        if towards is not None:
            r.append(pull * l0 * (to_uve(q, l0) - towards).ravel())
        return np.concatenate(r)

    def jacobian(p):
        q = p.reshape(n_modules, 3)
        jac = (weight * robot.end_jacobians(q)[rows]).reshape(-1, 3 * n_modules)
        if towards is None:
            return jac
        return np.vstack([jac, pull * l0 * block_diag(*_uve_jacobian(q, l0))])

    return least_squares(residuals, x, jac=jacobian, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)


def _tip_first(chain: LinkChain, n_modules: int, robot: StiffFlop, continuity: float = 0.0) -> np.ndarray:
    """The ``"tip"`` extraction of :func:`extract_modules`."""
    pts = chain.base_positions()
    ends = module_ends(chain.n_links, n_modules)[:-1]
    chord = extract_modules(chain, n_modules, "chord", robot)
    lo, hi = robot.bounds()
    # Starts nudged off the bounds.
    inside = (lo + 1e-9, hi - 1e-9)
    out = np.empty_like(chord)
    prev = None
    l0 = robot.module_length
    for j in range(chain.n_t):
        target, boundary = pts[j, -1], pts[j, ends]
        before = None if prev is None or continuity == 0 else to_uve(prev.reshape(n_modules, 3), l0)
        starts = [np.clip(chord[j].ravel(), *inside)] + ([] if prev is None else [prev])
        best = min((_fit_configuration(robot, x, target, boundary, before, continuity) for x in starts),
                   key=lambda r: r.cost)
        if before is not None:
            # The pull towards the previous frame chose among the robot's redundant
            # configurations; a far weaker one towards that choice, without the shape
            # term, puts the tip back on the arm's where the limits let it.
            best = _fit_configuration(robot, np.clip(best.x, *inside), target, None,
                                      to_uve(best.x.reshape(n_modules, 3), l0), 1e-2 * continuity)
        prev = np.clip(best.x, *inside)
        out[j] = best.x.reshape(n_modules, 3)
    return robot.clip_modules(out)[0]


def _triples(values, name: str) -> np.ndarray:
    v = as_float_array(values, name, min_size=0, check_values=False)  # the core checks finiteness
    if v.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape (..., 3), got {v.shape}")
    return v


def to_uve(params, l0: float) -> np.ndarray:
    """``[alpha, beta, L]`` -> ``[beta cos alpha, beta sin alpha, L / L0 - 1]``, any shape (..., 3)."""
    p = _triples(params, "params")
    return _core.cc_to_uve(p.reshape(-1, 3), check_float(l0, "l0", positive=True)).reshape(p.shape)


def from_uve(uve, l0: float) -> np.ndarray:
    """Inverse of :func:`to_uve` (alpha = atan2(v, u), 0 where beta = 0), any shape (..., 3)."""
    y = _triples(uve, "uve")
    return _core.cc_from_uve(y.reshape(-1, 3), check_float(l0, "l0", positive=True)).reshape(y.shape)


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
        x[:, links, :3] = euler_zyx_angles(q)[:, None, :]
        x[:, links, 3] = l[:, None]
    return x

