"""Constant-curvature robot (DESIGN step 9): Rust transforms against the textbook arc.

Tolerances: one module transform is a handful of trigonometric evaluations
and products (a few ulps); chains of up to 3 modules add a few more, so
1e-12 (absolute, lengths are O(0.1..1) m and rotations O(1)) is loose for
round-off and tight for any formula or convention error.
"""

from __future__ import annotations

import numpy as np
import pytest
from octoskill.robot import StiffFlop, cc_transform
from reference import (
    cc_chain_reference,
    cc_end_jacobians_reference,
    cc_transform_reference,
    clip_modules_reference,
    rot_y,
    rot_z,
    within_limits_reference,
)

ATOL = 1e-12


def cc1(alpha, beta, length):
    """One transform (4, 4) from scalars, through a batch of one (see test_cc_transform_scalar_shape)."""
    return cc_transform([alpha], [beta], [length])[0]


def ref_many(alpha, beta, length):
    a, b, ell = np.broadcast_arrays(alpha, beta, length)
    out = np.empty(a.shape + (4, 4))
    for idx in np.ndindex(a.shape):
        out[idx] = cc_transform_reference(a[idx], b[idx], ell[idx])
    return out


# --------------------------------------------------------------------------
# cc_transform
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_cc_transform_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = 200
    alpha = rng.uniform(-2 * np.pi, 2 * np.pi, n)
    beta = rng.uniform(-np.pi, np.pi, n)
    # Special values: exactly 0, +-tiny, the joint limit, and tiny after rounding.
    beta[:12] = [0.0, -0.0, 1e-8, -1e-8, 3e-9, -7e-10, 1e-12, 5e-16, 2 * np.pi / 3,
                 -2 * np.pi / 3, 1e-4, 2.000001e-4]
    length = rng.uniform(0.01, 1.0, n)
    got = cc_transform(alpha, beta, length)
    assert got.shape == (n, 4, 4)
    np.testing.assert_allclose(got, ref_many(alpha, beta, length), rtol=0, atol=ATOL)


def test_cc_transform_near_zero_beta():
    """beta within 1e-8 of zero, every direction: finite and equal to the series."""
    a = np.linspace(-np.pi, np.pi, 37)[:, None]
    b = np.concatenate([-np.logspace(-8, -16, 9), [0.0], np.logspace(-16, -8, 9)])[None, :]
    got = cc_transform(a, b, 0.05)
    assert got.shape == (37, 19, 4, 4)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, ref_many(a, b, 0.05), rtol=0, atol=ATOL)
    # The limit: a straight module.
    straight = np.eye(4)
    straight[2, 3] = 0.05
    np.testing.assert_allclose(got[:, 9], np.broadcast_to(straight, (37, 4, 4)), atol=0)


def test_cc_transform_scalar_shape():
    t = cc_transform(0.3, 0.7, 0.05)
    assert t.shape == (4, 4)


def test_cc_transform_broadcasting():
    t = cc1(0.3, 0.7, 0.05)
    np.testing.assert_allclose(t, cc_transform_reference(0.3, 0.7, 0.05), atol=ATOL)
    assert cc_transform(0.3, [[0.7]], 0.05).shape == (1, 1, 4, 4)
    a = np.linspace(0, 1, 3)[:, None, None]
    b = np.linspace(0.1, 2, 4)[None, :, None]
    ell = np.array([0.05, 0.07])
    got = cc_transform(a, b, ell)
    assert got.shape == (3, 4, 2, 4, 4)
    np.testing.assert_allclose(got, ref_many(a, b, ell), rtol=0, atol=ATOL)
    # Lists are fine, and an empty batch gives an empty result.
    np.testing.assert_allclose(cc_transform([0.3], [0.7], [0.05])[0], t, atol=0)
    assert cc_transform(np.zeros(0), np.zeros(0), np.zeros(0)).shape == (0, 4, 4)


@pytest.mark.parametrize("seed", range(3))
def test_cc_rotation_is_proper_and_matches_arc(seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-np.pi, np.pi, 500)
    b = np.concatenate([rng.uniform(-np.pi, np.pi, 490), np.zeros(5), np.full(5, 1e-9)])
    ell = rng.uniform(0.01, 0.5, 500)
    t = cc_transform(a, b, ell)
    r = t[:, :3, :3]
    assert np.isfinite(t).all()
    np.testing.assert_allclose(np.swapaxes(r, 1, 2) @ r, np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    np.testing.assert_array_equal(t[:, 3], np.broadcast_to([0, 0, 0, 1], (500, 4)))
    # Twist-free arc: the tip tangent R e_z lies in the bending plane, at angle beta
    # from z, and the chord makes half that angle (tangent-chord angle).
    z = r[:, :, 2]
    np.testing.assert_allclose(z[:, 2], np.cos(b), atol=1e-14)
    chord = t[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(chord, axis=1),
                               ell * np.abs(np.sinc(b / (2 * np.pi))), rtol=1e-13)


def _d_dbeta_exact(alpha, beta, ell):
    """Exact d T / d beta, from p = L [ca f, sa f, g], f = (1 - cos b)/b, g = sin b / b."""
    b = beta
    if abs(b) < 1e-2:
        fp = 0.5 - b ** 2 / 8 + b ** 4 / 144 - b ** 6 / 5760
        gp = -b / 3 + b ** 3 / 30 - b ** 5 / 840
    else:
        fp = (b * np.sin(b) - (1 - np.cos(b))) / b ** 2
        gp = (b * np.cos(b) - np.sin(b)) / b ** 2
    d = np.zeros((4, 4))
    d[:3, 3] = ell * np.array([np.cos(alpha) * fp, np.sin(alpha) * fp, gp])
    dry = np.array([[-np.sin(b), 0, np.cos(b)], [0, 0, 0], [-np.cos(b), 0, -np.sin(b)]])
    d[:3, :3] = rot_z(alpha) @ dry @ rot_z(-alpha)
    return d


@pytest.mark.parametrize("alpha", [0.0, 0.7, -2.5])
def test_cc_derivative_smooth_through_zero(alpha):
    """Central differences in beta: equal on both sides of 0 and to the exact derivative,
    across the whole small-beta range (any series / branch switch inside it)."""
    ell, h = 0.05, 1e-6

    def fd(b):
        return (cc1(alpha, b + h, ell) - cc1(alpha, b - h, ell)) / (2 * h)

    plus, minus = fd(1e-7), fd(-1e-7)
    exact0 = _d_dbeta_exact(alpha, 0.0, ell)
    # FD error: h^2 |T^(3)| ~ 1e-12 plus eps / h ~ 1e-10 round-off. The two sides
    # differ by about 2e-7 T'' (|T''| <= 1); a kink would differ by O(1).
    np.testing.assert_allclose(plus, minus, atol=3e-7)
    np.testing.assert_allclose(plus, _d_dbeta_exact(alpha, 1e-7, ell), atol=1e-9)
    np.testing.assert_allclose(minus, _d_dbeta_exact(alpha, -1e-7, ell), atol=1e-9)
    np.testing.assert_allclose(0.5 * (plus + minus), exact0, atol=1e-9)
    np.testing.assert_allclose(exact0[:3, 3], [ell * np.cos(alpha) / 2, ell * np.sin(alpha) / 2, 0])
    for b in np.concatenate([np.logspace(-7, -1, 25), -np.logspace(-7, -1, 25)]):
        np.testing.assert_allclose(fd(b), _d_dbeta_exact(alpha, b, ell), atol=1e-9,
                                   err_msg=f"beta={b}")


def test_cc_transform_by_hand():
    """Quarter circle towards +x: r = L / (pi/2), tip (r, 0, r), tangent +x."""
    ell = 0.05
    r = ell / (np.pi / 2)
    t = cc1(0.0, np.pi / 2, ell)
    np.testing.assert_allclose(t[:3, 3], [r, 0.0, r], atol=1e-15)
    np.testing.assert_allclose(t[:3, :3], rot_y(np.pi / 2), atol=1e-15)
    # Towards +y (alpha = pi/2): tip (0, r, r), tangent +y.
    t = cc1(np.pi / 2, np.pi / 2, ell)
    np.testing.assert_allclose(t[:3, 3], [0.0, r, r], atol=1e-15)
    np.testing.assert_allclose(t[:3, 2], [0.0, 1.0, 0.0], atol=1e-15)
    # Half circle: tip at (2r', 0, 0) with r' = L / pi, pointing back down.
    t = cc1(0.0, np.pi, ell)
    np.testing.assert_allclose(t[:3, 3], [2 * ell / np.pi, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(t[:3, 2], [0.0, 0.0, -1.0], atol=1e-15)


@pytest.mark.parametrize("args, name", [
    ((np.nan, 0.1, 0.05), "alpha"),
    ((0.1, np.inf, 0.05), "beta"),
    ((0.1, 0.2, np.nan), "length"),
    ((np.zeros(3), np.zeros(4), 0.05), "broadcast"),
])
def test_cc_transform_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        cc_transform(*args)


def test_cc_transform_refuses_a_negative_length():
    with pytest.raises(ValueError, match="length"):
        cc_transform(0.1, 0.5, -0.05)
    with pytest.raises(ValueError, match="length"):
        cc_transform([0.1, 0.2], 0.5, [0.05, -1e-300])
    # Zero is a degenerate module, not an impossible one.
    np.testing.assert_array_equal(cc_transform(0.1, 0.0, 0.0), np.eye(4))


def test_cc_transform_bad_type():
    with pytest.raises(TypeError, match="alpha"):
        cc_transform("a", 0.1, 0.05)


# --------------------------------------------------------------------------
# StiffFlop
# --------------------------------------------------------------------------


def random_params(rng, shape, n_modules, l0=0.05, within=True):
    p = np.empty(shape + (n_modules, 3))
    p[..., 0] = rng.uniform(-np.pi, np.pi, shape + (n_modules,))
    if within:
        p[..., 1] = rng.uniform(0, 2 * np.pi / 3, shape + (n_modules,))
        p[..., 2] = rng.uniform(l0, 1.8 * l0, shape + (n_modules,))
    else:
        p[..., 1] = rng.uniform(-3, 3, shape + (n_modules,))
        p[..., 2] = rng.uniform(0.2 * l0, 3 * l0, shape + (n_modules,))
    return p


@pytest.mark.parametrize("n_modules", [1, 2, 3, 5])
def test_tip_matches_chain_of_reference_transforms(n_modules):
    rng = np.random.default_rng(n_modules)
    robot = StiffFlop(n_modules=n_modules, module_length=0.05)
    params = random_params(rng, (4, 6), n_modules, within=False)
    params[0, 0, :, 1] = 0.0                 # straight modules in the batch too
    tip = robot.tip(params)
    assert tip.shape == (4, 6, 3)
    frames = robot.module_frames(params)
    assert frames.shape == (4, 6, n_modules, 4, 4)
    for idx in np.ndindex(4, 6):
        chain = cc_chain_reference(params[idx])
        np.testing.assert_allclose(tip[idx], chain[-1][:3, 3], rtol=0, atol=ATOL)
        np.testing.assert_allclose(frames[idx], np.array(chain), rtol=0, atol=ATOL)
    # A single configuration (n_modules, 3) gives a single tip.
    assert robot.tip(params[0, 0]).shape == (3,)


def test_tip_by_hand_two_modules():
    robot = StiffFlop(n_modules=2, module_length=0.05)
    # Two straight modules: 0.05 + 0.05 along z.
    np.testing.assert_allclose(robot.tip([[0.0, 0.0, 0.05], [1.3, 0.0, 0.05]]), [0, 0, 0.1],
                               atol=1e-16)
    # Module 1: alpha = 0, beta = pi/2, L = 0.05. A quarter circle in the x-z plane
    # of radius r = L / beta = 0.05 / (pi/2), centre (r, 0, 0): it ends at
    # (r - r cos(pi/2), 0, r sin(pi/2)) = (r, 0, r), with tangent R e_z = Ry(pi/2) e_z = +x.
    # Module 2: straight, L = 0.05, along that tangent: tip = (r + 0.05, 0, r).
    r = 0.05 / (np.pi / 2)
    np.testing.assert_allclose(robot.tip([[0.0, np.pi / 2, 0.05], [0.0, 0.0, 0.05]]),
                               [r + 0.05, 0.0, r], atol=1e-15)
    # Same first module, second module stretched to 0.09 and bent by pi/2 back
    # towards the world +z: in module 1's tip frame (x1 = -z_w, y1 = y_w, z1 = x_w)
    # world +z is local -x, i.e. alpha = pi. Its arc (radius r2 = 0.09/(pi/2)) ends
    # at local (-r2, 0, r2) = world r2 (1, 0, 1) from the joint: tip (r + r2, 0, r + r2).
    r2 = 0.09 / (np.pi / 2)
    np.testing.assert_allclose(robot.tip([[0.0, np.pi / 2, 0.05], [np.pi, np.pi / 2, 0.09]]),
                               [r + r2, 0.0, r + r2], atol=1e-15)


def test_tip_by_hand_three_modules():
    """alpha = 0, pi/2, - with beta = pi/2, pi/2, 0 and L = 0.05 each; r = 0.05 / (pi/2).

    Module 1 (towards +x): ends at (r, 0, r); frame R1 = Ry(pi/2), whose
    columns are x1 = (0, 0, -1), y1 = (0, 1, 0), z1 = (1, 0, 0).
    Module 2 (alpha = pi/2: towards the local +y1): local arc end (0, r, r),
    i.e. r y1 + r z1 = (r, r, 0) in the world: joint 2 at (2r, r, r); its
    tangent is the local +y1 = world +y.
    Module 3, straight L = 0.05 along +y: tip = (2r, r + 0.05, r).
    """
    robot = StiffFlop(n_modules=3, module_length=0.05)
    r = 0.05 / (np.pi / 2)
    params = [[0.0, np.pi / 2, 0.05], [np.pi / 2, np.pi / 2, 0.05], [0.7, 0.0, 0.05]]
    np.testing.assert_allclose(robot.tip(params), [2 * r, r + 0.05, r], atol=1e-15)
    frames = robot.module_frames(params)
    np.testing.assert_allclose(frames[1, :3, 3], [2 * r, r, r], atol=1e-15)
    np.testing.assert_allclose(frames[2, :3, 2], [0.0, 1.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("per_module", [1, 2, 7, 20])
def test_backbone(per_module):
    rng = np.random.default_rng(per_module)
    robot = StiffFlop(n_modules=3, module_length=0.05)
    params = random_params(rng, (2, 3), 3)
    pts = robot.backbone(params, per_module)
    assert pts.shape == (2, 3, 3 * per_module + 1, 3)
    np.testing.assert_array_equal(pts[..., 0, :], 0.0)
    np.testing.assert_allclose(pts[..., -1, :], robot.tip(params), rtol=0, atol=ATOL)
    frames = robot.module_frames(params)
    for idx in np.ndindex(2, 3):
        # Module ends, and every intermediate point: the arc fraction f of a module
        # is the module with (f beta, f L), after the previous modules.
        np.testing.assert_allclose(pts[idx][per_module::per_module], frames[idx][:, :3, 3],
                                   atol=ATOL)
        base = np.eye(4)
        for m, (a, b, ell) in enumerate(params[idx]):
            for j in range(1, per_module + 1):
                f = j / per_module
                want = (base @ cc_transform_reference(a, f * b, f * ell))[:3, 3]
                np.testing.assert_allclose(pts[idx][m * per_module + j], want, atol=ATOL)
            base = base @ cc_transform_reference(a, b, ell)
        # Consecutive points are arc samples: chord <= arc length (= f L).
        steps = np.linalg.norm(np.diff(pts[idx], axis=0), axis=1)
        arc = np.repeat(params[idx][:, 2] / per_module, per_module)
        assert (steps <= arc * (1 + 1e-12)).all()


def test_within_limits_and_project():
    rng = np.random.default_rng(0)
    robot = StiffFlop(n_modules=2, module_length=0.05)
    inside = random_params(rng, (50,), 2)
    inside[0] = [[0.0, 0.0, 0.05], [1.0, 2 * np.pi / 3, 0.09]]   # on the limits
    assert robot.within_limits(inside).shape == (50,)
    assert robot.within_limits(inside).all()
    proj, moved = robot.project(inside)
    np.testing.assert_array_equal(proj, inside)
    assert not moved.any()

    outside = random_params(rng, (200,), 2, within=False)
    ok = robot.within_limits(outside)
    assert not ok.all() and ok.shape == (200,)
    proj, moved = robot.project(outside)
    assert robot.within_limits(proj).all()
    # `moved` reports a change of shape: a negative beta is only re-expressed
    # (|beta| towards alpha + pi), so it counts as moved only if clipping was needed.
    b0, l0 = np.abs(outside[..., 1]), outside[..., 2]
    clip = ((b0 > 2 * np.pi / 3) | (l0 < 0.05) | (l0 > 0.09)).any(axis=-1)
    np.testing.assert_array_equal(moved, clip)
    assert moved.any() and (~moved & ~ok).any()     # both kinds occur
    np.testing.assert_allclose(robot.tip(proj[~moved]), robot.tip(outside[~moved]), atol=ATOL)
    b, ell = proj[..., 1], proj[..., 2]
    assert (b >= 0).all() and (b <= 2 * np.pi / 3).all()
    assert (ell >= 0.05).all() and (ell <= 0.09 + 1e-17).all()
    # Projecting is idempotent.
    again, moved2 = robot.project(proj)
    np.testing.assert_array_equal(again, proj)
    assert not moved2.any()


def test_within_limits_each_limit():
    robot = StiffFlop(n_modules=2, module_length=0.05)
    good = np.array([[0.3, 1.0, 0.06], [0.0, 0.5, 0.05]])
    assert robot.within_limits(good)
    for m, j, v in [(0, 1, -0.01), (1, 1, 2 * np.pi / 3 + 1e-6), (0, 2, 0.0499),
                    (1, 2, 0.0901)]:
        p = good.copy()
        p[m, j] = v
        assert not robot.within_limits(p), (m, j, v)


def test_project_negative_beta_is_the_same_arc():
    """A negative beta is the arc |beta| towards alpha + pi: projection keeps the shape."""
    rng = np.random.default_rng(4)
    robot = StiffFlop(n_modules=2, module_length=0.05)
    p = random_params(rng, (30,), 2)
    p[..., 1] *= -1
    assert not robot.within_limits(p).any()
    proj, moved = robot.project(p)
    assert robot.within_limits(proj).all() and not moved.any()
    np.testing.assert_allclose(robot.tip(proj), robot.tip(p), atol=ATOL)
    np.testing.assert_allclose(robot.module_frames(proj), robot.module_frames(p), atol=ATOL)


@pytest.mark.parametrize("call, name", [
    (lambda r: r.tip(np.zeros((3, 3))), "params"),
    (lambda r: r.tip(np.zeros((2, 2))), "params"),
    (lambda r: r.tip(np.zeros(3)), "params"),
    (lambda r: r.tip([[0.0, np.nan, 0.05], [0.0, 0.0, 0.05]]), "params"),
    (lambda r: r.backbone(np.zeros((2, 3)), 0), "per_module"),
    (lambda r: r.backbone(np.zeros((4, 3))), "params"),
    (lambda r: r.within_limits(np.zeros((2, 4))), "params"),
    (lambda r: r.project(np.zeros((1, 3))), "params"),
])
def test_stiff_flop_bad_input(call, name):
    with pytest.raises(ValueError, match=name):
        call(StiffFlop(n_modules=2, module_length=0.05))


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_modules=0), "n_modules"),
    (dict(module_length=0.0), "module_length"),
    (dict(module_length=-0.05), "module_length"),
    (dict(max_stretch=0.5), "max_stretch"),
    (dict(max_bending=4.0), "max_bending"),
])
def test_stiff_flop_bad_construction(kwargs, name):
    with pytest.raises(ValueError, match=name):
        StiffFlop(**kwargs)


# --------------------------------------------------------------------------
# One implementation, in Rust, against the numpy references
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n_modules", [1, 2, 3, 8])
def test_frames_and_tips_of_many_modules_match_reference_to_round_off(n_modules):
    """Module frames and tips (any number of modules, batched) against the textbook chain.

    Measured: at most 2.6e-15 over 1,000 chains of 1-8 modules with lengths
    up to 0.15 m and bending up to 3 rad; 1e-14 leaves room for longer chains.
    """
    rng = np.random.default_rng(10 + n_modules)
    robot = StiffFlop(n_modules=n_modules, module_length=0.05)
    params = random_params(rng, (5, 40), n_modules, within=False)
    frames = robot.module_frames(params)
    tips = robot.tip(params)
    for idx in np.ndindex(5, 40):
        want = np.array(cc_chain_reference(params[idx]))
        np.testing.assert_allclose(frames[idx], want, rtol=0, atol=1e-14)
        np.testing.assert_allclose(tips[idx], want[-1, :3, 3], rtol=0, atol=1e-14)
    # The tip is the last frame's translation to the last bit.
    np.testing.assert_array_equal(tips, frames[..., -1, :3, 3])


@pytest.mark.parametrize("n_modules", [1, 2, 3, 6])
def test_end_jacobians_match_the_complex_step(n_modules):
    """The closed-form Jacobians of the module ends against the complex step of the numpy chain.

    The complex step is exact to round-off, so the two differ by round-off
    alone: measured at most 9.5e-16 over these chains (derivatives up to
    about 0.3 m/rad); 1e-14 leaves room for longer chains. Straight,
    nearly straight and strongly bent modules are all in the batch (the
    closed form switches to a series below beta = 0.1).
    """
    rng = np.random.default_rng(20 + n_modules)
    robot = StiffFlop(n_modules=n_modules, module_length=0.05)
    params = random_params(rng, (30,), n_modules, within=False)
    params[0, :, 1] = 0.0
    params[1, :, 1] = 1e-7
    params[2, :, 1] = 0.0999999
    params[3, :, 1] = 0.1000001
    params[4, :, 1] = -0.05
    jac = robot.end_jacobians(params)
    assert jac.shape == (30, n_modules, 3, 3 * n_modules)
    for i in range(len(params)):
        np.testing.assert_allclose(jac[i], cc_end_jacobians_reference(params[i]), rtol=0, atol=1e-14)
    # A later module does not move an earlier end.
    for m in range(n_modules):
        assert not jac[:, m, :, 3 * (m + 1):].any()
    # One configuration or a batch of them, as the other kinematics.
    np.testing.assert_array_equal(robot.end_jacobians(params[7]), jac[7])
    with pytest.raises(ValueError, match="params"):
        robot.end_jacobians(np.zeros((n_modules + 1, 2)))


def test_nearest_reachable_gives_the_configurations_and_takes_starts():
    robot = StiffFlop(n_modules=2, module_length=0.05)
    rng = np.random.default_rng(3)
    cfg = random_params(rng, (4,), 2)
    pts = np.vstack([robot.tip(cfg), 3 * robot.tip(cfg[:2])])      # four within reach, two beyond
    # 0.1 um: least squares at its default tolerances stops within about 1e-8 m of a reachable point.
    near, params = robot.nearest_reachable(pts, atol=1e-7, return_params=True)
    assert params.shape == (6, 2, 3) and robot.within_limits(params).all()
    np.testing.assert_array_equal(near[:4], pts[:4])
    np.testing.assert_allclose(robot.tip(params[:4]), pts[:4], rtol=0, atol=1e-7)
    np.testing.assert_array_equal(robot.tip(params[4:]), near[4:])   # the tip it is, exactly
    assert (np.linalg.norm(near[4:] - pts[4:], axis=1) > 0.01).all()
    # A start that reaches the point is taken as it is, before any random one.
    _, taken = robot.nearest_reachable(pts[:4], atol=1e-9, starts=1, random_state=9, x0=cfg, return_params=True)
    np.testing.assert_array_equal(taken, cfg)
    with pytest.raises(ValueError, match="x0"):
        robot.nearest_reachable(pts, x0=cfg)


def test_negative_module_length_is_refused_by_the_kinematics():
    robot = StiffFlop(n_modules=2, module_length=0.05)
    bad = [[0.1, 0.5, 0.05], [0.0, 0.2, -0.05]]
    for call in (robot.tip, robot.module_frames, robot.backbone):
        with pytest.raises(ValueError, match="params"):
            call(bad)
    # The limits still take it: it is projected onto L0.
    proj, moved = robot.project(bad)
    assert moved and proj[1, 2] == 0.05


def test_limits_match_the_numpy_reference_exactly():
    """Clipping and the limit check are the same arithmetic as numpy's: bit-identical."""
    rng = np.random.default_rng(5)
    robot = StiffFlop(n_modules=3, module_length=0.04, max_stretch=1.5, max_bending=2.0)
    params = random_params(rng, (300,), 3, l0=0.04, within=False)
    params[:20] = random_params(rng, (20,), 3, l0=0.04, within=True)
    params[0, 0] = [0.3, 2.0, 0.06]            # on the limits
    params[1, 0] = [0.3, -0.0, 0.04]
    lim = (0.04, 1.5, 2.0)
    clipped, moved = robot.clip_modules(params)
    want_c, want_m = clip_modules_reference(params, *lim)
    np.testing.assert_array_equal(clipped, want_c)
    np.testing.assert_array_equal(moved, want_m)
    assert moved.any() and not moved.all()
    proj, any_moved = robot.project(params)
    np.testing.assert_array_equal(proj, want_c)
    np.testing.assert_array_equal(any_moved, want_m.any(axis=-1))
    for rtol in (0.0, 1e-12, 1e-3):
        np.testing.assert_array_equal(robot.within_limits(params, rtol=rtol),
                                      within_limits_reference(params, *lim, rtol=rtol))
    assert robot.within_limits(proj).all()


@pytest.mark.parametrize("rtol, exc", [(-1e-3, ValueError), (np.nan, ValueError), ("x", TypeError)])
def test_within_limits_bad_rtol(rtol, exc):
    with pytest.raises(exc, match="rtol"):
        StiffFlop().within_limits(np.zeros((2, 3)) + 0.05, rtol=rtol)


def test_kinematics_of_a_large_batch_runs_in_parallel_and_agrees():
    """Batches of 4,096 configurations or more are shared with the pool: same numbers."""
    rng = np.random.default_rng(7)
    robot = StiffFlop(n_modules=2, module_length=0.05)
    params = random_params(rng, (5000,), 2, within=False)
    tips = robot.tip(params)
    one_by_one = np.array([robot.tip(p) for p in params[::97]])
    np.testing.assert_array_equal(tips[::97], one_by_one)
    np.testing.assert_array_equal(robot.module_frames(params)[:, -1, :3, 3], tips)
