"""Link chain (DESIGN step 3): Rust forward kinematics against numpy, and decomposition.

Tolerances: forward kinematics is a product of n_l rotations; round-off
grows about linearly along the chain (~n_l eps per link length), i.e. about
1e-14 m for these arms, so 1e-12 is a safe bound that any convention error
(angle order, a transposed frame) exceeds by orders of magnitude. The
round trip decompose -> positions goes through Euler angles (arctan2) and
re-orthonormalised frames; 1e-9 of the arm length is the documented bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from octoskill.link_chain import LinkChain, base_frame, decompose, euler_zyx_angles
from reference import (
    chain_frames_reference,
    chain_positions_reference,
    decompose_reference,
    euler_zyx_reference,
    rot_y,
)
from scipy.spatial.transform import Rotation

# Decomposition then forward kinematics gives the points back to round-off:
# measured 1.1e-15 of the arm length at most (synthetic and simulated reaches,
# both frame options); 1e-13 leaves a margin of about 100.
ROUND_TRIP = 1e-13


def random_chain(seed, n_t=6, n_l=25, max_angle=0.5):
    rng = np.random.default_rng(seed)
    x = np.empty((n_t, n_l, 4))
    x[..., :3] = rng.uniform(-max_angle, max_angle, size=(n_t, n_l, 3))
    x[..., 3] = rng.uniform(0.002, 0.02, size=(n_t, n_l))
    base = Rotation.random(random_state=seed).as_matrix()
    return x, base


def smooth_curve(seed, n_t=7, n_s=30, length=0.2, amp=0.6):
    """Random smooth 3-D curves over time, base at the origin, shape (n_t, n_s, 3).

    Built from a smooth tangent field (independent of the chain code): the
    tangent leans away from z by a few low-frequency modes in (s, t), and
    the arm stretches a little over time.
    """
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_s - 1)[None, :]
    t = np.linspace(0.0, 1.0, n_t)[:, None]
    lean = np.zeros((2, n_t, n_s - 1))
    for c in range(2):
        for _ in range(3):
            a, fs, ft, ph = rng.normal(), rng.uniform(0.3, 2.0), rng.uniform(0.2, 1.5), rng.uniform(0, 6.3)
            lean[c] += amp / 3 * a * np.sin(np.pi * fs * s + ph) * np.cos(np.pi * ft * t + ph)
    u = np.stack([lean[0], lean[1], np.ones_like(lean[0])], axis=-1)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    ds = length / (n_s - 1) * (1.0 + 0.3 * t * (1.0 + 0.2 * np.sin(3 * s)))
    pts = np.zeros((n_t, n_s, 3))
    pts[:, 1:] = np.cumsum(ds[..., None] * u, axis=1)
    rot = Rotation.random(random_state=seed).as_matrix()
    return pts @ rot.T


def planar_curve(seed, n_t=6, n_s=25, length=0.2):
    """A bending arm confined to one randomly tilted plane through the origin."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_s - 1)[None, :]
    t = np.linspace(0.0, 1.0, n_t)[:, None]
    # Bending angle grows along the arm and over time, with an inflection.
    phi = 0.2 + rng.uniform(0.5, 1.5) * t * np.sin(np.pi * s * rng.uniform(1.0, 1.8)) + 0.3 * s * t
    u = np.stack([np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
    pts = np.zeros((n_t, n_s, 3))
    pts[:, 1:] = np.cumsum(length / (n_s - 1) * u, axis=1)
    rot = Rotation.random(random_state=100 + seed).as_matrix()
    return pts @ rot.T


def arm_length(points):
    return np.linalg.norm(np.diff(points, axis=1), axis=2).sum(axis=1).max()


# --------------------------------------------------------------------------
# Forward kinematics
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(25))
def test_positions_match_reference(seed):
    x, base = random_chain(seed, n_l=5 + seed)
    got = LinkChain(x, base).positions()
    want = chain_positions_reference(x, base)
    assert got.shape == (x.shape[0], x.shape[1] + 1, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got[:, 0], 0.0)


@pytest.mark.parametrize("seed", range(10))
def test_frames_orthonormal_and_along_links(seed):
    x, base = random_chain(seed)
    pts, frames = LinkChain(x, base).positions(return_frames=True)
    n_t, n_l = x.shape[:2]
    assert frames.shape == (n_t, n_l, 3, 3)
    np.testing.assert_allclose(pts, LinkChain(x, base).positions(), rtol=0, atol=0)
    eye = np.broadcast_to(np.eye(3), frames.shape)
    np.testing.assert_allclose(np.swapaxes(frames, -1, -2) @ frames, eye, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, rtol=0, atol=1e-12)
    seg = np.diff(pts, axis=1)
    np.testing.assert_allclose(frames[..., :, 2], seg / x[..., 3:4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(frames, chain_frames_reference(x, base), rtol=0, atol=1e-12)


def test_positions_by_hand():
    """One link bent by th_y = pi/2 about y then one straight: (0.1, 0, 0) then (0.2, 0, 0).

    Base identity. Link 0: R_0 = Ry(pi/2), whose z column is +x, so p_1 = 0.1 x.
    Link 1: R_1 = R_0 Rx(-pi/2); z column of Rx(-pi/2) is (0, 1, 0) locally,
    i.e. R_0 (0, 1, 0) = +y in the world: p_2 = (0.1, 0.2, 0).
    """
    x = np.array([[[0.0, np.pi / 2, 0.0, 0.1], [0.0, 0.0, -np.pi / 2, 0.2]]] * 2)
    pts = LinkChain(x, np.eye(3)).positions()
    np.testing.assert_allclose(pts[0], [[0, 0, 0], [0.1, 0, 0], [0.1, 0.2, 0]], atol=1e-15)
    # Base rotation rotates everything.
    rb = rot_y(-np.pi / 2)
    np.testing.assert_allclose(LinkChain(x, rb).positions()[1], pts[1] @ rb.T, atol=1e-15)


# --------------------------------------------------------------------------
# Decomposition
# --------------------------------------------------------------------------


@pytest.mark.parametrize("frames", ["parallel", "frenet"])
@pytest.mark.parametrize("seed", range(12))
def test_decompose_round_trip(seed, frames):
    pts = smooth_curve(seed)
    chain = decompose(pts, frames=frames)
    assert chain.x.shape == (pts.shape[0], pts.shape[1] - 1, 4)
    assert np.isfinite(chain.x).all()
    back = chain.positions()
    np.testing.assert_allclose(back, pts, rtol=0, atol=ROUND_TRIP * arm_length(pts))
    # dL are the segment lengths.
    np.testing.assert_allclose(chain.x[..., 3], np.linalg.norm(np.diff(pts, axis=1), axis=2),
                               rtol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_decompose_round_trip_of_random_chain(seed):
    """Decomposing the points of a chain and recomposing gives the points back."""
    x, base = random_chain(seed, max_angle=0.3)
    pts = chain_positions_reference(x, base)
    back = decompose(pts).positions()
    np.testing.assert_allclose(back, pts, rtol=0, atol=ROUND_TRIP * arm_length(pts))


@pytest.mark.parametrize("seed", range(8))
def test_parallel_twist_is_second_order(seed):
    """Rotation-minimising frames: the twist th_z per link is second order in the bend.

    For a small rotation by phi about an axis (cos g, sin g, 0) in the link's
    x-y plane, ZYX angles are th_x ~ phi cos g, th_y ~ phi sin g and
    th_z ~ phi^2 cos g sin g / 2 = th_x th_y / 2: never more than a quarter
    of th_x^2 + th_y^2, plus third-order terms (the bound is tight: measured
    ratios reach 0.2500).
    """
    pts = smooth_curve(seed)
    x = decompose(pts, frames="parallel").x
    thz, thy, thx = x[..., 0], x[..., 1], x[..., 2]
    bend2 = thx ** 2 + thy ** 2
    assert np.sqrt(bend2).max() > 1e-2          # the curve does bend
    assert (np.abs(thz) <= 0.25 * bend2 + 0.1 * bend2 ** 1.5 + 1e-13).all()


@pytest.mark.parametrize("seed", range(8))
def test_parallel_planar_curve_bends_about_x(seed):
    pts = planar_curve(seed)
    x = decompose(pts, frames="parallel").x
    assert np.abs(x[..., 0]).max() < 1e-9      # th_z
    assert np.abs(x[..., 1]).max() < 1e-9      # th_y
    assert np.abs(x[..., 2]).max() > 1e-2      # th_x carries the bend
    np.testing.assert_allclose(decompose(pts).positions(), pts, rtol=0,
                               atol=ROUND_TRIP * arm_length(pts))


@pytest.mark.parametrize("frames", ["parallel", "frenet"])
def test_straight_arm(frames):
    """A straight (elongating) arm: the Frenet normal is undefined; no NaN anyway."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    n_t, n_s = 5, 20
    lengths = np.linspace(0.2, 0.3, n_t)
    pts = np.linspace(0.0, 1.0, n_s)[None, :, None] * lengths[:, None, None] * d
    chain = decompose(pts, frames=frames)
    assert np.isfinite(chain.x).all()
    np.testing.assert_allclose(chain.x[..., :3], 0.0, atol=1e-9)
    np.testing.assert_allclose(chain.x[..., 3], (lengths / (n_s - 1))[:, None] * np.ones(n_s - 1),
                               rtol=1e-12)
    np.testing.assert_allclose(chain.positions(), pts, rtol=0, atol=ROUND_TRIP * lengths.max())


@pytest.mark.parametrize("frames", ["parallel", "frenet"])
def test_static_arm(frames):
    """The same pose at every time step: finite, time-independent link variables."""
    pts = np.repeat(smooth_curve(3, n_t=2)[:1], 6, axis=0)
    chain = decompose(pts, frames=frames)
    assert np.isfinite(chain.x).all()
    np.testing.assert_allclose(chain.x, np.broadcast_to(chain.x[0], chain.x.shape), atol=1e-12)
    np.testing.assert_allclose(chain.positions(), pts, rtol=0, atol=ROUND_TRIP * arm_length(pts))


def test_decompose_accepts_given_base_rotation():
    pts = smooth_curve(5)
    rb = Rotation.random(random_state=9).as_matrix()
    chain = decompose(pts, base_rotation=rb)
    np.testing.assert_array_equal(chain.base_rotation, rb)
    np.testing.assert_allclose(chain.positions(), pts, rtol=0, atol=ROUND_TRIP * arm_length(pts))


@pytest.mark.parametrize("frames", ["parallel", "frenet"])
def test_remounted_is_the_same_arm_seen_from_a_turned_base(frames):
    """``remounted(M)``: base-frame positions turn by M (numpy: ``p @ M``), world positions and
    link lengths stay, and only the first link's angles change."""
    pts = smooth_curve(4)
    chain = decompose(pts, frames=frames, base_rotation=Rotation.random(random_state=2).as_matrix())
    m = Rotation.from_rotvec([0.9, -0.4, 2.5]).as_matrix()    # a turn of 2.7 rad
    new = chain.remounted(m)
    tol = ROUND_TRIP * arm_length(pts)
    np.testing.assert_allclose(new.base_positions(), chain.base_positions() @ m, rtol=0, atol=tol)
    np.testing.assert_allclose(new.positions(), chain.positions(), rtol=0, atol=tol)
    np.testing.assert_allclose(new.base_rotation, chain.base_rotation @ m, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(new.x[:, 1:], chain.x[:, 1:])
    np.testing.assert_array_equal(new.x[..., 3], chain.x[..., 3])
    assert np.abs(new.x[:, 0, :3] - chain.x[:, 0, :3]).max() > 0.1
    np.testing.assert_allclose(chain.remounted(np.eye(3)).x, chain.x, rtol=0, atol=1e-15)
    for bad in (2 * np.eye(3), -np.eye(3), np.eye(2)):
        with pytest.raises(ValueError, match="rotation"):
            chain.remounted(bad)


@pytest.mark.parametrize("frames", ["parallel", "frenet"])
@pytest.mark.parametrize("seed", range(10))
def test_decompose_matches_the_numpy_reference(seed, frames):
    """The Rust decomposition against the numpy one it replaced (SVD re-orthonormalisation).

    Measured over 40 random curves: at most 1.5e-15 rad (parallel) and
    8.5e-16 rad (Frenet) apart, link lengths to 1 ulp; 1e-14 is round-off
    and far below any convention error.
    """
    pts = smooth_curve(seed) if seed % 2 else planar_curve(seed)
    rb = base_frame(pts) if seed % 3 else Rotation.random(random_state=seed).as_matrix()
    got = decompose(pts, frames=frames, base_rotation=None if seed % 3 else rb).x
    want = decompose_reference(pts, rb, frames)
    np.testing.assert_allclose(got[..., :3], want[..., :3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(got[..., 3], want[..., 3], rtol=4e-16, atol=0)


def test_decompose_of_a_long_motion_matches_frame_by_frame():
    """300 frames are shared with the pool in tasks of 64: the same numbers as one frame at a time."""
    pts = smooth_curve(4, n_t=300, n_s=12)
    rb = base_frame(pts)
    x = decompose(pts, base_rotation=rb).x
    for t in (0, 63, 64, 200, 299):
        one = decompose(np.repeat(pts[t:t + 1], 2, axis=0), base_rotation=rb).x[0]
        np.testing.assert_array_equal(x[t], one)


def test_euler_angles_match_the_reference_and_invert_the_rotation():
    """Measured: 4.4e-16 from numpy's arctan2 on 10,000 random rotations (one ulp of pi)."""
    r = Rotation.random(2000, random_state=3).as_matrix()
    got = euler_zyx_angles(r)
    np.testing.assert_allclose(got, euler_zyx_reference(r), rtol=0, atol=1e-15)
    back = Rotation.from_euler("ZYX", got).as_matrix()      # intrinsic z, y', x'' = Rz Ry Rx
    np.testing.assert_allclose(back, r, rtol=0, atol=1e-14)
    assert euler_zyx_angles(r.reshape(40, 50, 3, 3)).shape == (40, 50, 3)
    assert euler_zyx_angles(np.zeros((0, 3, 3))).shape == (0, 3)


@pytest.mark.parametrize("bad, exc", [(np.zeros((3, 3, 2)), ValueError), (np.full((3, 3), np.nan), ValueError),
                                      ("r", TypeError)])
def test_euler_angles_bad_input(bad, exc):
    with pytest.raises(exc, match="rotations"):
        euler_zyx_angles(bad)


def test_a_link_turning_back_names_the_argument():
    """A first link against the given base's z names base_rotation; against a base computed
    from the arm, or any later link, names the arm."""
    n_s = 5
    up = np.zeros((3, n_s, 3))
    up[:, :, 2] = np.linspace(0, 0.2, n_s)
    flip = np.diag([1.0, -1.0, -1.0])       # z pointing down
    with pytest.raises(ValueError, match="^base_rotation: a link turns back"):
        decompose(up, base_rotation=flip)
    # Two frames go up, one straight down: the mean first link is up, the third turns back.
    pts = up.copy()
    pts[2, :, 2] *= -1
    with pytest.raises(ValueError, match="^arm: a link turns back"):
        decompose(pts)
    kink = up.copy()
    kink[1, 3:, 2] = kink[1, 2, 2] - (kink[1, 3:, 2] - kink[1, 2, 2])
    with pytest.raises(ValueError, match="^arm: a link turns back"):
        decompose(kink)


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------


def _with(fn):
    pts = smooth_curve(1)
    fn(pts)
    return pts


@pytest.mark.parametrize("make, name", [
    (lambda: _with(lambda p: p.__setitem__((2, 5, 1), np.nan)), "arm"),
    (lambda: _with(lambda p: p.__setitem__((2, 5, 1), np.inf)), "arm"),
    (lambda: smooth_curve(1) + np.array([0.01, 0.0, 0.0]), "arm"),          # base not at origin
    (lambda: _with(lambda p: p.__setitem__((3, 0), [0.0, 0.0, 1e-3])), "arm"),
    (lambda: _with(lambda p: p.__setitem__((1, 7), p[1, 6])), "arm"),       # repeated point
    (lambda: smooth_curve(1)[..., :2], "arm"),                              # 2-D points
    (lambda: smooth_curve(1)[0], "arm"),                                    # missing time axis
    (lambda: smooth_curve(1)[:1], "arm"),                                   # one time step
    (lambda: smooth_curve(1)[:, :2], "arm"),                                # one link
])
def test_decompose_bad_input(make, name):
    with pytest.raises(ValueError, match=name):
        decompose(make())


def test_decompose_bad_frames_choice():
    with pytest.raises(ValueError, match="frames"):
        decompose(smooth_curve(1), frames="bishop")


@pytest.mark.parametrize("x, base, name", [
    (np.zeros((3, 4, 3)), None, "x"),
    (np.zeros((3, 4)), None, "x"),
    (np.zeros((1, 4, 4)), None, "x"),
    (np.full((3, 4, 4), np.nan), None, "x"),
    (np.zeros((3, 4, 4)), np.diag([1.0, 1.0, -1.0]), "base_rotation"),
    (np.zeros((3, 4, 4)), 2 * np.eye(3), "base_rotation"),
    (np.zeros((3, 4, 4)), np.eye(4), "base_rotation"),
])
def test_link_chain_bad_input(x, base, name):
    with pytest.raises(ValueError, match=name):
        LinkChain(x, base)
