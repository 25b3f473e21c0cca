"""The arm as a chain of links (DESIGN step 3).

Each link ``i`` carries ``x_i = [th_z, th_y, th_x, dL]``: the ZYX Euler
angles of its rotation relative to the previous link's frame,
``Q_i = Rz(th_z) Ry(th_y) Rx(th_x)``, and its length ``dL`` along its local
z axis. The first link is measured from a fixed base frame ``R_b``, kept out
of the learnt surfaces: it is a pose, not a relative rotation.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, check_float

__all__ = ["LinkChain", "decompose", "base_frame"]


class LinkChain:
    """Motion of an arm as link variables over (t, s).

    Parameters
    ----------
    x : ndarray, shape (n_t, n_links, 4)
        ``[th_z, th_y, th_x, dL]`` per time step and link (radians, metres).
    base_rotation : ndarray, shape (3, 3)
        Orientation of the fixed base frame in world coordinates; its z
        column is the direction the first link is measured from.
    duration : float
        Duration of the motion in seconds (``t`` is normalised to [0, 1]).
    frames : str
        How the link frames were chosen (``"parallel"`` or ``"frenet"``);
        informative only, forward kinematics does not depend on it.

    Attributes
    ----------
    s : ndarray, shape (n_links,)
        Arm index of each link, 0 at the base and 1 at the tip.
    t : ndarray, shape (n_t,)
        Normalised time, 0 to 1.
    """

    def __init__(self, x, base_rotation=None, *, duration: float = 1.0, frames: str = "parallel"):
        x = as_float_array(x, "x", ndim=3)
        if x.shape[2] != 4:
            raise ValueError(f"x must have shape (n_t, n_links, 4), got {x.shape}")
        if x.shape[0] < 2 or x.shape[1] < 1:
            raise ValueError(f"x needs at least 2 time steps and 1 link, got shape {x.shape}")
        if base_rotation is None:
            base_rotation = np.eye(3)
        base_rotation = as_float_array(base_rotation, "base_rotation", shape=(3, 3))
        if (np.abs(base_rotation.T @ base_rotation - np.eye(3)).max() > 1e-9
                or np.linalg.det(base_rotation) < 0):
            raise ValueError("base_rotation must be a rotation matrix (orthonormal, det +1)")
        if (x[..., 3] <= 0).any():
            raise ValueError("x: link lengths dL (x[..., 3]) must be > 0")
        self.x = x
        self.base_rotation = base_rotation
        self.duration = check_float(duration, "duration", positive=True)
        self.frames = check_choice(frames, "frames", ("parallel", "frenet"))

    @property
    def n_t(self) -> int:
        return self.x.shape[0]

    @property
    def n_links(self) -> int:
        return self.x.shape[1]

    @property
    def s(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.n_links)

    @property
    def t(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.n_t)

    @property
    def arm_length(self) -> float:
        """Length of the arm at t = 0 (sum of dL), metres."""
        return float(self.x[0, :, 3].sum())

    def positions(self, return_frames: bool = False):
        """Forward kinematics (in Rust).

        Returns
        -------
        points : ndarray, shape (n_t, n_links + 1, 3)
            Base (the origin) to tip.
        frames : ndarray, shape (n_t, n_links, 3, 3)
            World orientation of each link; only if ``return_frames``.
        """
        return _core.chain_positions(self.x, self.base_rotation, return_frames)

    def tip(self) -> np.ndarray:
        """Tip trajectory, shape (n_t, 3)."""
        return self.positions()[:, -1]

    def __repr__(self) -> str:
        return (f"LinkChain(n_t={self.n_t}, n_links={self.n_links}, "
                f"arm_length={self.arm_length:.4g} m, frames={self.frames!r})")


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vectors ``a`` to ``b``, batched (n, 3) -> (n, 3, 3).

    Rodrigues: ``R = I + [v]x + [v]x^2 / (1 + c)`` with ``v = a x b``,
    ``c = a . b``; exact for any angle short of pi, which consecutive links
    never approach.
    """
    v = np.cross(a, b)
    c = np.einsum("ij,ij->i", a, b)
    if (1.0 + c < 1e-9).any():
        raise ValueError("a link turns back by 180 degrees onto the previous one (or onto the base "
                         "direction): no bending is that sharp")
    vx = np.zeros((len(a), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    return np.eye(3) + vx + (vx @ vx) / (1.0 + c)[:, None, None]


def _euler_zyx(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``[th_z, th_y, th_x]`` of rotations ``q`` (..., 3, 3)."""
    thz = np.arctan2(q[..., 1, 0], q[..., 0, 0])
    thy = np.arctan2(-q[..., 2, 0], np.hypot(q[..., 0, 0], q[..., 1, 0]))
    thx = np.arctan2(q[..., 2, 1], q[..., 2, 2])
    return np.stack([thz, thy, thx], axis=-1)


def base_frame(points: np.ndarray) -> np.ndarray:
    """Base orientation for a motion ``points`` (n_t, n_s, 3), base at the origin.

    z is the mean direction of the first link; x is the normal of the plane
    through the base that best fits all points, so that bending in the
    dominant plane appears as rotation about the local x axis (``th_x``), as
    in the paper.
    """
    first = points[:, 1] - points[:, 0]
    z = (first / np.linalg.norm(first, axis=1, keepdims=True)).mean(axis=0)
    z /= np.linalg.norm(z)
    _, _, vt = np.linalg.svd(points.reshape(-1, 3), full_matrices=False)
    n = vt[-1] - (vt[-1] @ z) * z
    if np.linalg.norm(n) < 1e-6:  # straight or degenerate arm: any normal will do
        n = np.cross(z, np.eye(3)[np.argmin(np.abs(z))])
    x = n / np.linalg.norm(n)
    return np.column_stack([x, np.cross(z, x), z])


def decompose(arm, frames: str = "parallel", base_rotation=None) -> LinkChain:
    """Turn an arm motion into a link chain (exactly reversible).

    Parameters
    ----------
    arm : ArmMotion or ndarray, shape (n_t, n_s, 3)
        Points base to tip per time step, base at the origin.
    frames : {"parallel", "frenet"}
        ``"parallel"``: rotation-minimising frames (each link's frame is the
        previous one turned by the smallest rotation onto the new link
        direction), robust through inflections and straight segments.
        ``"frenet"``: Frenet frames as drawn in the paper (local x along the
        binormal); where the arm is straight the normal is undefined and the
        previous frame is transported instead.
    base_rotation : ndarray, shape (3, 3), optional
        Fixed base frame; by default :func:`base_frame` of the motion.

    Returns
    -------
    LinkChain
        With ``n_links = n_s - 1``.
    """
    check_choice(frames, "frames", ("parallel", "frenet"))
    duration = getattr(arm, "duration", 1.0)
    points = as_float_array(getattr(arm, "positions", arm), "arm", ndim=3)
    if points.shape[2] != 3 or points.shape[0] < 2 or points.shape[1] < 3:
        raise ValueError(f"arm positions must have shape (n_t >= 2, n_s >= 3, 3), got {points.shape}")
    if np.abs(points[:, 0]).max() > 1e-12 * max(1.0, np.abs(points).max()):
        raise ValueError("arm must have its base at the origin in every frame (see octoskill.smooth)")
    seg = np.diff(points, axis=1)
    dl = np.linalg.norm(seg, axis=2)
    if (dl <= 1e-12 * dl.max()).any():
        raise ValueError("arm has zero-length links (repeated points); resample it with octoskill.smooth")
    u = seg / dl[..., None]
    n_t, n_l = dl.shape
    rb = base_frame(points) if base_rotation is None else as_float_array(
        base_rotation, "base_rotation", shape=(3, 3))

    rot = np.empty((n_t, n_l, 3, 3))
    prev = np.broadcast_to(rb, (n_t, 3, 3))
    for i in range(n_l):
        try:
            r = _min_rotation(prev[:, :, 2], u[:, i]) @ prev
        except ValueError as exc:
            name = "base_rotation" if i == 0 and base_rotation is not None else "arm"
            raise ValueError(f"{name}: {exc}") from None
        if frames == "frenet":
            r = _frenet_twist(r, u, i)
        # Re-orthonormalise: keeps round-off from accumulating along the chain.
        uu, _, vv = np.linalg.svd(r)
        rot[:, i] = uu @ vv
        prev = rot[:, i]
    q = np.empty_like(rot)
    q[:, 0] = rb.T @ rot[:, 0]
    q[:, 1:] = np.swapaxes(rot[:, :-1], -1, -2) @ rot[:, 1:]
    x = np.concatenate([_euler_zyx(q), dl[..., None]], axis=-1)
    return LinkChain(x, rb, duration=duration, frames=frames)


def _frenet_twist(r: np.ndarray, u: np.ndarray, i: int) -> np.ndarray:
    """Turn transported frames ``r`` (n_t, 3, 3) about their z so that x is the binormal."""
    n_l = u.shape[1]
    a, b = u[:, max(i - 1, 0)], u[:, min(i + 1, n_l - 1)]
    bn = np.cross(a, b)
    norm = np.linalg.norm(bn, axis=1)
    ok = norm > 1e-9
    out = r.copy()
    if ok.any():
        bx = bn[ok] / norm[ok, None]
        z = r[ok, :, 2]
        bx -= np.einsum("ij,ij->i", bx, z)[:, None] * z
        bx /= np.linalg.norm(bx, axis=1, keepdims=True)
        out[ok, :, 0] = bx
        out[ok, :, 1] = np.cross(z, bx)
    return out
