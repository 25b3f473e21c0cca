"""The arm as a chain of links (DESIGN step 3).

Each link ``i`` carries ``x_i = [th_z, th_y, th_x, dL]``: the ZYX Euler
angles of its rotation relative to the previous link's frame,
``Q_i = Rz(th_z) Ry(th_y) Rx(th_x)``, and its length ``dL`` along its local
z axis. The first link is measured from a fixed base frame ``R_b``, kept out
of the learnt surfaces: it is a pose, not a relative rotation.

Forward kinematics, the decomposition of points into links and the Euler
angles of rotations are octoskill-core's ``link_chain`` module, in Rust.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, check_float

__all__ = ["LinkChain", "decompose", "base_frame", "euler_zyx_angles", "reach_target"]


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
        _check_rotation(base_rotation, "base_rotation")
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

    def base_positions(self) -> np.ndarray:
        """:meth:`positions` in the base frame (along its axes: z is the base direction), (n_t, n_links + 1, 3).

        The frame of the robot mounted at the base, and of reach targets.
        """
        return self.positions() @ self.base_rotation

    def remounted(self, rotation) -> "LinkChain":
        """The same motion measured from a base frame turned by ``rotation`` (3, 3).

        ``rotation``'s columns are the new base axes in the old base frame
        (a robot mounted at the base, tilted): the result's
        :meth:`base_positions` are ``self.base_positions() @ rotation``. Only
        the first link's angles change (its rotation from the base becomes
        ``rotation^T R_1``) and ``base_rotation`` becomes ``base_rotation @
        rotation``: the arm's shape and its world positions are the same.
        """
        m = as_float_array(rotation, "rotation", shape=(3, 3))
        _check_rotation(m, "rotation")
        _, frames = self.positions(return_frames=True)
        x = self.x.copy()
        x[:, 0, :3] = euler_zyx_angles(m.T @ self.base_rotation.T @ frames[:, 0])
        return LinkChain(x, self.base_rotation @ m, duration=self.duration, frames=self.frames)

    def __repr__(self) -> str:
        return (f"LinkChain(n_t={self.n_t}, n_links={self.n_links}, "
                f"arm_length={self.arm_length:.4g} m, frames={self.frames!r})")


def cross_matrix(v) -> np.ndarray:
    """``[v]_x``, shape (3, 3): ``cross_matrix(v) @ p == np.cross(v, p)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _check_rotation(r: np.ndarray, name: str) -> None:
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-9 or np.linalg.det(r) < 0:
        raise ValueError(f"{name} must be a rotation matrix (orthonormal, det +1)")


def euler_zyx_angles(rotations) -> np.ndarray:
    """ZYX Euler angles ``[th_z, th_y, th_x]`` of rotations (..., 3, 3), shape (..., 3).

    The inverse of ``R = Rz(th_z) Ry(th_y) Rx(th_x)`` for ``|th_y| < pi / 2``:
    ``th_z = atan2(R21, R11)``, ``th_y = atan2(-R31, hypot(R11, R21))``,
    ``th_x = atan2(R32, R33)`` (in Rust).
    """
    r = as_float_array(rotations, "rotations", min_size=0)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must have shape (..., 3, 3), got {r.shape}")
    return _core.euler_zyx_angles(r.reshape(-1, 3, 3)).reshape(r.shape[:-2] + (3,))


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
        previous frame is transported instead. Either way each frame is
        re-orthonormalised, and the relative rotations of consecutive frames
        are read as ZYX Euler angles (in Rust).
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
    if base_rotation is None:
        rb = base_frame(points)
    else:
        rb = as_float_array(base_rotation, "base_rotation", shape=(3, 3))
        _check_rotation(rb, "base_rotation")
    try:
        x = _core.chain_decompose(points, rb, frames)
    except ValueError as exc:
        # The core names the base for a first link that turns back onto its z;
        # a base computed here from the arm is the arm's fault.
        msg = str(exc)
        if base_rotation is None and msg.startswith("base_rotation:"):
            msg = "arm:" + msg[len("base_rotation:"):]
        raise ValueError(msg) from None
    return LinkChain(x, rb, duration=duration, frames=frames)


def reach_target(chain: LinkChain) -> np.ndarray:
    """The target of a reach: the tip at the end of the motion in the base frame, shape (3,), metres.

    The default context of several demonstrations of one reaching skill
    (``DSGMR.fit(chains, context="target")``): coordinates along the base
    frame's axes, so that it does not depend on where the recording's
    world axes point.
    """
    if not isinstance(chain, LinkChain):
        raise TypeError(f"chain must be a LinkChain, got {type(chain).__name__}")
    return chain.base_positions()[-1, -1]
