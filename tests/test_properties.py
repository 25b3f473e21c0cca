"""Properties of the public functions on random input (hypothesis), and thread safety.

- gmr: responsibilities are a probability vector per query and the output
  covariance is symmetric positive semi-definite, for random models
  (K = 1..6, component condition numbers up to 1e10) and queries up to 1e8
  away from every component; K = 1 is the Gaussian conditional; scaling all
  priors by 10**(+-300) changes nothing, nor do priors near the float
  maximum.
- decompose -> LinkChain.positions returns the arm to 1e-9 x its length, for
  random smooth, straight and static arms, parallel and Frenet frames.
- cc_transform is finite with an orthonormal, proper rotation for any finite
  alpha, beta in [0, pi] and length > 0.
- integrate with critical damping approaches a constant attractor from rest
  without overshooting it.
- StiffFlop.project always lands within_limits, for any robot and any
  finite parameters.
- RefinementProblem.rollouts of random policies, up to 1e6 x the natural
  scale away from the transfer, never executes a configuration outside the
  limits and never returns a NaN.
- gmr, rollouts and LinkChain.positions from 4 threads at once give the
  same bits as sequential calls.

Tolerances: PSD is ``eigvalsh >= -1e-12 * scale`` with ``scale`` the
largest eigenvalue of the output or of any component's output block;
responsibilities sum to one within 1e-12; rotations are orthonormal within
1e-12 (a handful of trigonometric evaluations and products).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import octoskill as o
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from octoskill.regression import gmr, responsibilities

# database=None: nothing is written next to the tests. OCTOSKILL_PROPERTY_SCALE=50 runs
# every property with 50 times as many examples.
SETTINGS = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
SCALE = float(os.environ.get("OCTOSKILL_PROPERTY_SCALE", "1"))


def examples(n: int) -> int:
    return max(1, int(n * SCALE))
seeds = st.integers(0, 2**32 - 1)


# ---------------------------------------------------------------------------
# GMR


def random_gmm(rng, k, d, log_cond):
    """K components over d dims; component covariances with condition number 10**log_cond."""
    priors = rng.uniform(0.05, 1.0, k)
    means = rng.standard_normal((k, d)) * rng.choice([1e-3, 1.0, 1e3])
    scale = rng.choice([1e-6, 1.0, 1e4])
    cov = np.empty((k, d, d))
    for j in range(k):
        q, _ = np.linalg.qr(rng.standard_normal((d, d)))
        lam = scale * np.logspace(0, -log_cond, d)
        rng.shuffle(lam)
        c = (q * lam) @ q.T
        cov[j] = 0.5 * (c + c.T)
    return priors, means, cov


@st.composite
def gmr_problem(draw):
    seed = draw(seeds)
    k = draw(st.integers(1, 6))
    d_in = draw(st.integers(1, 3))
    d_out = draw(st.integers(1, 3))
    log_cond = draw(st.sampled_from([0.0, 3.0, 6.0, 8.0, 10.0]))
    far = draw(st.sampled_from([0.0, 10.0, 1e3, 1e5, 1e8]))
    rng = np.random.default_rng(seed)
    d = d_in + d_out
    priors, means, cov = random_gmm(rng, k, d, log_cond)
    dims = rng.permutation(d)
    in_dims, out_dims = [int(i) for i in dims[:d_in]], [int(i) for i in dims[d_in:]]
    n = 40
    centre = means[rng.integers(k, size=n)][:, in_dims]
    spread = np.sqrt(np.max(np.abs(cov))) + np.abs(means).max()
    x = centre + rng.standard_normal((n, d_in)) * spread * (1.0 + far)
    return priors, means, cov, x, in_dims, out_dims


@settings(max_examples=examples(400), **SETTINGS)
@given(gmr_problem())
def test_gmr_responsibilities_are_probabilities(problem):
    priors, means, cov, x, in_dims, out_dims = problem
    h = responsibilities(priors, means, cov, x, in_dims)
    assert h.shape == (len(x), len(priors))
    assert np.isfinite(h).all()
    assert (h >= 0).all() and (h <= 1 + 1e-15).all()
    np.testing.assert_allclose(h.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@settings(max_examples=examples(400), **SETTINGS)
@given(gmr_problem(), st.sampled_from(["moment", "weighted"]))
def test_gmr_covariance_symmetric_psd(problem, cov_mode):
    priors, means, cov, x, in_dims, out_dims = problem
    mean, c = gmr(priors, means, cov, x, in_dims, out_dims, return_cov=True, cov_mode=cov_mode)
    assert np.isfinite(mean).all() and np.isfinite(c).all()
    np.testing.assert_array_equal(c, np.swapaxes(c, 1, 2))
    eig = np.linalg.eigvalsh(c)
    block = cov[:, out_dims][:, :, out_dims]
    scale = max(np.abs(eig).max(), np.linalg.eigvalsh(block).max())
    assert eig.min() >= -1e-12 * scale, (eig.min(), scale)


@settings(max_examples=examples(100), **SETTINGS)
@given(seeds, st.integers(1, 4), st.sampled_from([1e2, 1e5, 1e8]))
def test_gmr_single_component_is_the_conditional_gaussian(seed, d_out, far):
    """K = 1: mean and covariance are the Gaussian conditional, wherever the query is."""
    rng = np.random.default_rng(seed)
    priors, means, cov = random_gmm(rng, 1, 2 + d_out, log_cond=4.0)
    x = means[0, :2] + far * rng.standard_normal((10, 2))
    mean, c = gmr(priors, means, cov, x, [0, 1], list(range(2, 2 + d_out)), return_cov=True)
    s_ii, s_oi = cov[0, :2, :2], cov[0, 2:, :2]
    a = np.linalg.solve(s_ii, s_oi.T).T
    want = means[0, 2:] + (x - means[0, :2]) @ a.T
    np.testing.assert_allclose(mean, want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    cond = cov[0, 2:, 2:] - a @ s_oi.T
    np.testing.assert_allclose(c, np.broadcast_to(cond, c.shape), rtol=1e-6, atol=1e-9 * np.abs(cov).max())
    np.testing.assert_array_equal(responsibilities(priors, means, cov, x, [0, 1]), 1.0)


@settings(max_examples=examples(100), **SETTINGS)
@given(gmr_problem(), st.floats(-300, 300))
def test_gmr_priors_are_scale_free(problem, log_scale):
    """priors are normalised: scaling them all by 10**log_scale changes nothing.

    Checked at the queries within 1000 sigma of their nearest component. Farther
    out the log weights are about -d^2/2 and carry rounding errors of
    eps d^2 / 2 (about 1 at d = 1e8 sigma), so the responsibilities there move
    with any change of rounding, this one included; that they stay finite and
    normalised is checked above. Within that range the log weights reach d^2/2 =
    5e5, whose rounding, eps d^2/2 = 1e-10 of each weight, moves the output by as
    much of the conditional means it mixes; those reach far beyond the centres
    (the slopes carry the query's distance), so the absolute tolerance is 1e-9
    of the largest output, not of the centres (1e-9 of the centres failed at
    2.8e-9 relative on an output of -0.002 mixed from outputs of up to 93).
    """
    priors, means, cov, x, in_dims, out_dims = problem
    scaled = priors * 10.0**log_scale
    assume(np.isfinite(scaled).all() and (scaled > 1e-290).all())
    s_ii = cov[:, in_dims][:, :, in_dims]
    diff = x[:, None, :] - means[None, :, in_dims]
    d2 = np.einsum("nki,kij,nkj->nk", diff, np.linalg.inv(s_ii), diff)
    near = d2.min(axis=1) <= 1e6
    assume(near.any())
    want = gmr(priors, means, cov, x, in_dims, out_dims)[near]
    np.testing.assert_allclose(gmr(scaled, means, cov, x, in_dims, out_dims)[near], want, rtol=1e-9,
                               atol=1e-9 * np.abs(want).max())


def test_gmr_huge_priors():
    p = np.array([1.0, 1.0, 0.1])
    m = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    c = np.stack([np.eye(2)] * 3)
    x = np.array([[0.5], [1.9]])
    np.testing.assert_allclose(responsibilities(p * 1e308, m, c, x, [0]), responsibilities(p, m, c, x, [0]),
                               rtol=1e-9)


# ---------------------------------------------------------------------------
# Link chain round trip


@st.composite
def smooth_arm(draw):
    """A smooth arm (n_t, n_s, 3) with its base at the origin: bent, straight or static."""
    seed = draw(seeds)
    kind = draw(st.sampled_from(["bent", "straight", "static", "static-straight"]))
    n_t = draw(st.integers(2, 12))
    n_s = draw(st.integers(3, 40))
    length = draw(st.sampled_from([1e-3, 0.2, 5.0]))
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_s - 1)[None, :]
    t = np.linspace(0.0, 1.0, 1 if kind.startswith("static") else n_t)[:, None]
    # Direction angles as low-order polynomials in (s, t): a smooth curve
    # whose consecutive links turn by well under pi.
    c = rng.uniform(-1.5, 1.5, (2, 6))
    if kind.endswith("straight"):
        c[:, 1:3] = c[:, 4:] = 0.0
    th = c[0, 0] + c[0, 1] * s + c[0, 2] * s**2 + c[0, 3] * t + c[0, 4] * s * t + c[0, 5] * t * s**2
    ph = c[1, 0] + c[1, 1] * s + c[1, 2] * s**2 + c[1, 3] * t + c[1, 4] * s * t + c[1, 5] * t * s**2
    u = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    dl = length / (n_s - 1) * (1.0 + 0.5 * rng.uniform(-1, 1) * s * (1.0 + t))
    dl = np.broadcast_to(dl, u.shape[:2])
    pts = np.concatenate([np.zeros((len(t), 1, 3)), np.cumsum(dl[..., None] * u, axis=1)], axis=1)
    if kind.startswith("static"):
        pts = np.repeat(pts, n_t, axis=0)
    return pts


@settings(max_examples=examples(300), **SETTINGS)
@given(smooth_arm(), st.sampled_from(["parallel", "frenet"]))
def test_decompose_positions_round_trip(pts, frames):
    chain = o.decompose(pts, frames=frames)
    assert chain.x.shape == (pts.shape[0], pts.shape[1] - 1, 4)
    assert np.isfinite(chain.x).all()
    length = np.linalg.norm(np.diff(pts[0], axis=0), axis=1).sum()
    err = np.abs(chain.positions() - pts).max()
    assert err <= 1e-9 * length, err / length
    np.testing.assert_allclose(chain.arm_length, length, rtol=1e-12)


@settings(max_examples=examples(100), **SETTINGS)
@given(smooth_arm())
def test_decompose_round_trip_with_given_base(pts):
    """Any base rotation that is not opposite to the first link gives the arm back as well."""
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    first = pts[:, 1] / np.linalg.norm(pts[:, 1], axis=1, keepdims=True)
    assume((first @ q[:, 2]).min() > -0.9)
    chain = o.decompose(pts, base_rotation=q)
    length = np.linalg.norm(np.diff(pts[0], axis=0), axis=1).sum()
    assert np.abs(chain.positions() - pts).max() <= 1e-9 * length


# ---------------------------------------------------------------------------
# Constant-curvature kinematics and limits

finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=examples(500), **SETTINGS)
@given(st.lists(st.tuples(finite, st.floats(0.0, np.pi), st.floats(1e-300, 1e300)), min_size=1, max_size=20))
def test_cc_transform_finite_and_orthonormal(abl):
    a, b, ell = (np.array(v) for v in zip(*abl))
    t = o.cc_transform(a, b, ell)
    assert t.shape == (len(a), 4, 4)
    assert np.isfinite(t).all()
    r = t[:, :3, :3]
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(a), 4)))
    # The tangent at the tip is the bend: angle beta from the base z axis.
    np.testing.assert_allclose(r[:, 2, 2], np.cos(b), rtol=0, atol=1e-12)
    # The chord is no longer than the arc.
    assert (np.linalg.norm(t[:, :3, 3] / ell[:, None], axis=1) <= 1 + 1e-12).all()


robots = st.builds(o.StiffFlop, n_modules=st.integers(1, 4), module_length=st.floats(1e-3, 1.0),
                   max_stretch=st.floats(1.0, 5.0), max_bending=st.floats(1e-3, np.pi))


@settings(max_examples=examples(400), **SETTINGS)
@given(robots, seeds, st.sampled_from([1e-3, 1.0, 1e3, 1e300]), st.integers(1, 30))
def test_project_lands_within_limits(robot, seed, spread, n):
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, robot.n_modules, 3)) * spread
    p[..., 2] = robot.module_length * (1 + rng.standard_normal((n, robot.n_modules)) * min(spread, 1e300))
    p[rng.random(p.shape) < 0.1] = 0.0
    p[rng.random(p.shape) < 0.05] = -0.0
    q, moved = robot.project(p)
    assert q.shape == p.shape and moved.shape == (n,)
    assert np.isfinite(q).all()
    assert robot.within_limits(q).all()
    # A negative beta is the same arc as |beta| towards alpha + pi: rewritten, but not "moved".
    same_arc = p.copy()
    same_arc[..., 1] = np.abs(p[..., 1])
    np.testing.assert_array_equal(moved, ~robot.within_limits(same_arc))
    if (~moved).any():
        np.testing.assert_allclose(robot.tip(q[~moved]), robot.tip(p[~moved]), rtol=0,
                                   atol=1e-12 * robot.max_length)
    # Projecting twice changes nothing; the same arc is kept where no limit binds.
    q2, moved2 = robot.project(q)
    np.testing.assert_array_equal(q2, q)
    assert not moved2.any()
    tips = robot.tip(q)
    assert np.isfinite(tips).all()
    bb = robot.backbone(q, per_module=3)
    np.testing.assert_allclose(bb[..., -1, :], tips, rtol=0, atol=1e-12 * robot.max_length)


# ---------------------------------------------------------------------------
# Dynamical system


@settings(max_examples=examples(400), **SETTINGS)
@given(seeds, st.floats(1e-2, 1e6), st.floats(1e-3, 1.0), st.integers(2, 200))
def test_integrate_critically_damped_never_overshoots(seed, kp, dt, n_steps):
    rng = np.random.default_rng(seed)
    n_ch = 5
    target = rng.standard_normal(n_ch) * rng.choice([1e-6, 1.0, 1e6])
    x0 = target + rng.standard_normal(n_ch) * rng.choice([1e-6, 1.0, 1e6])
    y = np.broadcast_to(target, (n_steps, n_ch))
    x = o.integrate(y, dt, kp, x0=x0)  # kv=None: critical damping, automatic sub-steps
    assert np.isfinite(x).all()
    gap = (x - target) * np.sign(x0 - target)
    tol = 1e-12 * (np.abs(x0 - target) + np.abs(target))
    assert (gap >= -tol).all(), "crossed the attractor"
    assert (np.diff(gap, axis=0) <= tol).all(), "moved away from the attractor"


# ---------------------------------------------------------------------------
# Rollouts


@settings(max_examples=examples(150), **SETTINGS)
@given(seeds, st.sampled_from([1e-3, 0.1, 1.0, 10.0, 1e3, 1e6]), st.sampled_from(["all", "means", "components"]),
       st.integers(1, 64))
def test_rollouts_never_violate_limits(transferred, seed, magnitude, part, n):
    problem = transferred.problem
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, problem.n_params)) * magnitude
    half = problem.n_params // 2
    if part == "means":
        z[:, half:] = 0.0
    elif part == "components":
        z[:, :half] = 0.0
    out = problem.rollouts(problem.policy0 + z * problem.scale)
    assert (out["violations"] == 0).all()
    for key in ("reward", "error", "error_pct", "tips"):
        assert np.isfinite(out[key]).all(), key
    assert ((out["reward"] >= 0) & (out["reward"] <= 1)).all()
    assert (out["error"] >= 0).all()
    for policy in problem.policy0 + z[:2] * problem.scale:
        assert problem.robot.within_limits(problem.motion(policy)).all()


def test_rollouts_huge_eigencomponents(transferred):
    problem = transferred.problem
    z = np.random.default_rng(1).standard_normal((200, problem.n_params)) * 1e8
    z[:, : problem.n_params // 2] = 0.0
    out = problem.rollouts(problem.policy0 + z * problem.scale)
    assert (out["violations"] == 0).all() and np.isfinite(out["reward"]).all()


# ---------------------------------------------------------------------------
# Thread safety


def test_concurrent_calls_are_bit_identical(transferred, chain):
    """gmr (200k queries), rollouts (500 policies) and positions from 4 threads = sequential results."""
    rng = np.random.default_rng(7)
    priors, means, cov = random_gmm(rng, 10, 6, log_cond=4.0)
    q = rng.uniform(-3, 3, (200_000, 2))
    problem = transferred.problem
    policies = problem.policy0 + rng.standard_normal((500, problem.n_params)) * problem.scale
    big = o.LinkChain(np.tile(chain.x, (8, 1, 1)), chain.base_rotation)

    calls = {
        "gmr": lambda: gmr(priors, means, cov, q, [0, 1], [2, 3, 4, 5], return_cov=True),
        "rollouts": lambda: problem.rollouts(policies),
        "positions": lambda: big.positions(return_frames=True),
    }

    def flat(name, result):
        if name == "rollouts":
            return [result[k] for k in sorted(result)]
        return list(result)

    want = {name: flat(name, f()) for name, f in calls.items()}
    jobs = [name for name in calls for _ in range(4)] * 2
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = [(name, pool.submit(calls[name])) for name in jobs]
        got = [(name, flat(name, fut.result())) for name, fut in futures]
    for name, arrays in got:
        for g, w in zip(arrays, want[name]):
            np.testing.assert_array_equal(g, w, err_msg=name)
