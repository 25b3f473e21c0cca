"""Module extraction: the octopus arm as constant-curvature modules (DESIGN step 10).

The arm's link chain is split into one sub-surface per module; each module's
``(alpha, beta, L)`` per time step comes either from the frames at its two
ends (the journal's ``R = R_start^T R_end``, ``alpha = atan2(R_23, R_13)``,
``beta = arccos(R_33)``, ``L = sum dL``) or from the chord to the arm's point
at the module boundary (the default: the robot's module ends lie on the arm).
The robot policy is learnt over the singularity-free module parameters
``u = beta cos(alpha)``, ``v = beta sin(alpha)``, ``e = L / L0 - 1`` (alpha
is undefined at beta = 0; u, v are not).
"""

from __future__ import annotations

import numpy as np

from ._validation import check_choice
from .link_chain import LinkChain, _euler_zyx
from .robot import StiffFlop, cc_transform

__all__ = ["EXTRACTIONS", "module_of_link", "extract_modules", "to_uve", "from_uve", "link_surfaces"]

#: Extraction methods of :func:`extract_modules`.
EXTRACTIONS = ("journal", "base", "chord")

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
    method = check_choice(method, "method", EXTRACTIONS)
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

