"""Attractor and double integration (DESIGN steps 4 and 7): Rust against numpy.

Tolerances: the reference performs the Euler updates the scheme defines
and finds the attractor by probing them (the core composes the sub-steps
into one affine map), so the two sides differ only by operation order (a
few ulps per step, growing at most linearly over the ~100 steps); 1e-12
norm-wise relative is well above that and far below any change of scheme
(e.g. explicit instead of semi-implicit Euler changes results at O(dt),
and ignoring the sub-steps by 17 % here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from octoskill.dynamics import attractor, critical_damping, integrate
from reference import attractor_reference, default_substeps, integrate_reference

RTOL = 1e-12


def rel_err(got, want):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (got.shape, want.shape)
    return float(np.abs(got - want).max() / np.abs(want).max())


def smooth_motion(seed, shape, n_t=60):
    """Random smooth motion, shape (n_t,) + shape, starting at rest-ish."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_t).reshape((n_t,) + (1,) * len(shape))
    out = rng.normal(size=shape)
    for _ in range(3):
        a = rng.normal(size=shape)
        f = rng.uniform(0.5, 3.0, size=shape)
        ph = rng.uniform(0, 2 * np.pi, size=shape)
        out = out + a * np.sin(np.pi * f * t + ph)
    return out


SHAPES = [(), (3,), (7, 4), (5, 6, 4)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("seed", range(6))
def test_attractor_matches_reference(seed, shape):
    rng = np.random.default_rng(seed)
    x = smooth_motion(seed, shape)
    dt = 1.0 / (x.shape[0] - 1)
    kp = float(rng.uniform(10, 2000))
    kv = float(rng.uniform(0, 80))
    got = attractor(x, dt, kp, kv)
    assert got.shape == x.shape
    n = default_substeps(kp, kv, dt)
    assert rel_err(got, attractor_reference(x, dt, kp, kv, substeps=n)) < RTOL
    # kv=None is critical damping 2 sqrt(kp).
    kc = 2 * np.sqrt(kp)
    want = attractor_reference(x, dt, kp, kc, substeps=default_substeps(kp, kc, dt))
    assert rel_err(attractor(x, dt, kp), want) < RTOL
    # From a moving start, with an explicit sub-step count.
    v0 = rng.normal(size=shape)
    for sub in (1, 3):
        assert rel_err(attractor(x, dt, kp, kv, v0=v0, substeps=sub),
                       attractor_reference(x, dt, kp, kv, v0=v0, substeps=sub)) < RTOL


def test_attractor_by_hand():
    """x = [0, 1, 3], dt = 1, kp = 2, kv = 1, one Euler step per grid step:
    v = [0, 1, 2], a = [1, 1, 0], y = x + (v + a)/2."""
    np.testing.assert_allclose(attractor([0.0, 1.0, 3.0], 1.0, 2.0, 1.0, substeps=1), [0.5, 2.0, 4.0],
                               rtol=1e-15)


def test_critical_damping_value():
    assert critical_damping(400.0) == pytest.approx(40.0, rel=1e-15)


@pytest.mark.parametrize("substeps", [1, 3, 10])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("seed", range(4))
def test_integrate_matches_reference(seed, shape, substeps):
    rng = np.random.default_rng(50 + seed)
    y = smooth_motion(50 + seed, shape)
    dt = 1.0 / (y.shape[0] - 1)
    kp = float(rng.uniform(10, 1000))
    kv = float(rng.uniform(0, 60))
    x0 = rng.normal(size=shape)
    v0 = rng.normal(size=shape)
    got = integrate(y, dt, kp, kv, x0=x0, v0=v0, substeps=substeps)
    assert got.shape == y.shape
    want = integrate_reference(y, dt, kp, kv, x0, v0, substeps)
    assert rel_err(got, want) < RTOL
    np.testing.assert_array_equal(got[0], x0)


@pytest.mark.parametrize("seed", range(4))
def test_integrate_defaults(seed):
    """x0 defaults to y[0], v0 to zero, kv to critical damping."""
    y = smooth_motion(70 + seed, (4, 4))
    dt, kp = 0.02, 300.0                       # sqrt(kp) dt = 0.35: one sub-step
    want = integrate_reference(y, dt, kp, 2 * np.sqrt(kp), y[0], np.zeros(y.shape[1:]), 1)
    assert rel_err(integrate(y, dt, kp), want) < RTOL


@pytest.mark.parametrize("kp, dt", [(1e4, 0.02), (2.5e3, 0.05), (900.0, 0.1), (4e4, 0.01)])
def test_integrate_automatic_substeps_are_just_enough(kp, dt):
    """Default sub-stepping: the fewest n with sqrt(kp) dt / n <= 0.5, as documented."""
    y = smooth_motion(3, (5,), n_t=40)
    n = math.ceil(np.sqrt(kp) * dt / 0.5)
    assert n > 1
    kv = 2 * np.sqrt(kp)
    want = integrate_reference(y, dt, kp, kv, y[0], np.zeros(5), n)
    assert rel_err(integrate(y, dt, kp), want) < RTOL


@pytest.mark.parametrize("n_t", [20, 30, 40, 50, 100])
@pytest.mark.parametrize("kp", [100.0, 600.0, 2000.0])
def test_exact_attractor_round_trip_at_every_grid(n_t, kp):
    """attractor -> integrate gives the motion back at any grid size and stiffness,
    whatever the sub-steps (2-5 of them in this table), from a moving start.

    Measured: at most 2.7e-16 relative; the 1e-12 bound is the file's round-off
    budget. An attractor that ignores the sub-steps misses by 4.3 % relative here
    at n_t = 40, kP = 600 (and by 1.4 % of the arm length on the synthetic reach).
    """
    x = smooth_motion(7, (49, 4), n_t=n_t)
    dt = 1.0 / (n_t - 1)
    v0 = (x[1] - x[0]) / dt
    y = attractor(x, dt, kp, v0=v0)
    back = integrate(y, dt, kp, x0=x[0], v0=v0)
    assert rel_err(back, x) < RTOL


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("seed", range(5))
def test_exact_attractor_reproduces_motion(seed, shape):
    """attractor -> integrate(x0 = x[0], v0 = 0) gives the motion back to round-off
    (here sqrt(kp) dt <= 0.45: one Euler step per grid step)."""
    rng = np.random.default_rng(seed)
    x = smooth_motion(200 + seed, shape, n_t=100)
    dt = 1.0 / 99
    kp = float(rng.uniform(10, 2000))       # sqrt(kp) dt <= 0.45
    for kv in (None, float(rng.uniform(0, 50))):
        y = attractor(x, dt, kp, kv)
        back = integrate(y, dt, kp, kv, x0=x[0], v0=np.zeros(shape))
        assert rel_err(back, x) < RTOL
    # The reference attractor, integrated by the reference, does the same.
    kv = 2 * np.sqrt(kp)
    back_ref = integrate_reference(attractor_reference(x, dt, kp, kv), dt, kp, kv, x[0],
                                   np.zeros(shape), 1)
    assert rel_err(back_ref, x) < RTOL


@settings(max_examples=30, deadline=None, database=None)
@given(seed=st.integers(0, 2**32 - 1), n_t=st.integers(2, 40),
       kp=st.floats(1.0, 3000.0), zeta=st.floats(0.0, 1.25),
       shape=st.sampled_from(SHAPES))
# kv dt = 1 exactly, computed as 1 + 2e-16: one sub-step, as the reference takes.
@example(seed=0, n_t=2, kp=1.375, zeta=1.25, shape=())
def test_round_trip_hypothesis(seed, n_t, kp, zeta, shape):
    # kv dt <= 1 (zeta <= 1.25 at sqrt(kp) dt = 0.4): beyond kv dt = 2 the
    # velocity update v <- (1 - kv dt) v + ... amplifies round-off; see
    # test_heavy_damping_default_substeps_stable.
    kv = 2.0 * zeta * np.sqrt(kp)
    x = smooth_motion(seed, shape, n_t=n_t)
    dt = 0.4 / np.sqrt(kp)
    y = attractor(x, dt, kp, kv)
    assert rel_err(y, attractor_reference(x, dt, kp, kv)) < RTOL
    back = integrate(y, dt, kp, kv, x0=x[0], v0=np.zeros(shape))
    # Growth of round-off: y ~ x''/kp ~ |x| / (kp dt^2), at most ~6 here.
    assert rel_err(back, x) < 1e-11


# --------------------------------------------------------------------------
# Stability with large gains
# --------------------------------------------------------------------------


@pytest.mark.parametrize("kp, dt", [(1e4, 0.02), (4e4, 0.05), (1e6, 0.01)])
def test_large_gain_is_stable_and_does_not_overshoot(kp, dt):
    assert np.sqrt(kp) * dt > 0.5
    n_t = 400
    target = np.array([1.0, -2.0, 0.5])
    y = np.broadcast_to(target, (n_t, 3)).copy()
    x = integrate(y, dt, kp, x0=np.zeros(3), v0=np.zeros(3))
    assert np.isfinite(x).all()
    np.testing.assert_allclose(x[-1], target, rtol=1e-9)
    # Critical damping from rest: approaches monotonically, never crosses.
    e = (x - target) / (0.0 - target)            # 1 at the start, -> 0
    assert (e >= -1e-12).all() and (e <= 1.0 + 1e-12).all()
    assert (np.diff(e, axis=0) <= 1e-12).all()
    # Without sub-stepping the same explicit scheme blows up: the default did something.
    bad = integrate(y, dt, kp, x0=np.zeros(3), v0=np.zeros(3), substeps=1)
    assert not (np.abs(bad[-1] - target) < 1e-3).all()


def test_heavy_damping_default_substeps_stable():
    """Overdamped (zeta = 5) spring with sqrt(kp) dt = 0.4 but kv dt = 4."""
    kp, kv, dt = 100.0, 100.0, 0.04
    y = np.ones((500, 1))
    x = integrate(y, dt, kp, kv, x0=[0.0], v0=[0.0])
    # Continuous solution: poles -1.01 and -98.99, converged after 20 s,
    # monotone (overdamped). Four sub-steps give exactly that.
    ok = integrate(y, dt, kp, kv, x0=[0.0], v0=[0.0], substeps=4)
    assert np.abs(ok[-1] - 1.0).max() < 1e-6 and (np.diff(ok[:, 0]) >= 0).all()
    assert np.isfinite(x).all()
    np.testing.assert_allclose(x[-1], 1.0, atol=1e-6)


def test_large_gain_underdamped_stays_bounded():
    kp, dt = 1e4, 0.05
    y = np.ones((300, 2))
    x = integrate(y, dt, kp, 20.0, x0=np.zeros(2), v0=np.zeros(2))
    assert np.isfinite(x).all() and np.abs(x).max() < 2.0
    np.testing.assert_allclose(x[-1], 1.0, atol=1e-6)


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------

_X = smooth_motion(0, (3,), n_t=10)


@pytest.mark.parametrize("call, name", [
    (lambda: attractor(_X, 0.1, 0.0), "kp"),
    (lambda: attractor(_X, 0.1, -5.0), "kp"),
    (lambda: attractor(_X, 0.1, np.nan), "kp"),
    (lambda: attractor(_X, 0.1, 10.0, -1.0), "kv"),
    (lambda: attractor(_X, -0.1, 10.0), "dt"),
    (lambda: attractor(_X, 0.0, 10.0), "dt"),
    (lambda: attractor(_X[:1], 0.1, 10.0), "x"),
    (lambda: attractor(np.where(np.arange(30).reshape(10, 3) == 4, np.nan, _X), 0.1, 10.0), "x"),
    (lambda: integrate(_X, 0.1, 0.0), "kp"),
    (lambda: integrate(_X, 0.1, -1.0), "kp"),
    (lambda: integrate(_X, -0.1, 10.0), "dt"),
    (lambda: integrate(_X[:1], 0.1, 10.0), "y"),
    (lambda: integrate(np.where(np.arange(30).reshape(10, 3) == 4, np.nan, _X), 0.1, 10.0), "y"),
    (lambda: integrate(_X, 0.1, 10.0, x0=np.zeros(4)), "x0"),
    (lambda: integrate(_X, 0.1, 10.0, x0=np.zeros((3, 1))), "x0"),
    (lambda: integrate(_X, 0.1, 10.0, x0=[0.0, np.nan, 0.0]), "x0"),
    (lambda: integrate(_X, 0.1, 10.0, v0=np.zeros(2)), "v0"),
    (lambda: integrate(_X, 0.1, 10.0, substeps=0), "substeps"),
])
def test_bad_input_raises(call, name):
    with pytest.raises(ValueError, match=name):
        call()
