"""GMR (DESIGN step 6): the Rust kernel against the `gmr` package and a numpy reference.

Tolerances. Every comparison is norm-wise relative per query,
max|got - want| / max|want| (elementwise relative error is meaningless for
entries that are zero up to cancellation, e.g. an off-diagonal covariance).
The random models have well-conditioned input blocks (eigenvalues in about
[0.1, 10]), so both sides evaluate the same formulas with different
operation order (Cholesky vs. LU, fused multiply-adds, a custom exp) and
differ by a small multiple of cond * eps, about 1e-14..1e-13. 1e-10 leaves
three orders of margin and still catches any error in a formula, which
shows up at O(1e-3) or worse. Far from the data the log-weights are ~1e12
and carry ~1e-4 absolute round-off, but there one component dominates by
e^(1e6) so the responsibilities are one-hot on both sides and the same
1e-10 holds.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gmr import GMM
from hypothesis import given, settings
from hypothesis import strategies as st
from octoskill.regression import gmr, responsibilities
from reference import gmr_reference, responsibilities_reference

RTOL = 1e-10


def rel_err(got, want):
    """Norm-wise relative error per query (leading axis), maximised over queries."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (got.shape, want.shape)
    n = want.shape[0]
    diff = np.abs(got - want).reshape(n, -1).max(axis=1)
    scale = np.abs(want).reshape(n, -1).max(axis=1)
    return float((diff / np.maximum(scale, 1e-300)).max())


def random_spd(rng, d, lo=0.1, hi=10.0):
    """Random SPD matrix with eigenvalues in [lo, hi]."""
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    lam = np.exp(rng.uniform(np.log(lo), np.log(hi), size=d))
    c = (q * lam) @ q.T
    return 0.5 * (c + c.T)


def random_model(rng, k, d_in, d_out, extra=0, shuffle=True):
    """Random GMM over D = d_in + d_out + extra dims and a random split of the dims."""
    d = d_in + d_out + extra
    priors = rng.uniform(0.05, 1.0, size=k)
    means = rng.normal(scale=3.0, size=(k, d))
    covs = np.stack([random_spd(rng, d) for _ in range(k)])
    perm = rng.permutation(d) if shuffle else np.arange(d)
    in_dims = [int(i) for i in perm[:d_in]]
    out_dims = [int(i) for i in perm[d_in:d_in + d_out]]
    return priors, means, covs, in_dims, out_dims


def queries_near(rng, means, covs, in_dims, n):
    """Queries scattered around random components (within a few std)."""
    k = means.shape[0]
    comp = rng.integers(k, size=n)
    idx = np.ix_(in_dims, in_dims)
    out = np.empty((n, len(in_dims)))
    for j in range(n):
        c = comp[j]
        out[j] = rng.multivariate_normal(means[c, in_dims], 4.0 * covs[c][idx])
    return out


SEEDS = range(60)


def _model_for_seed(seed, extra=0, shuffle=True):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 21))
    d_in = int(rng.integers(1, 4))
    d_out = int(rng.integers(1, 6))
    return rng, random_model(rng, k, d_in, d_out, extra=extra, shuffle=shuffle)


# --------------------------------------------------------------------------
# Against the `gmr` package
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_mean_matches_gmr_package(seed):
    rng, (priors, means, covs, in_dims, out_dims) = _model_for_seed(seed)
    # The package returns the outputs in increasing index order.
    out_sorted = sorted(out_dims)
    x = queries_near(rng, means, covs, in_dims, 64)
    ref = GMM(len(priors), priors=priors / priors.sum(), means=means,
              covariances=covs).predict(np.array(in_dims), x)
    got = gmr(priors, means, covs, x, in_dims, out_sorted)
    assert rel_err(got, ref) < RTOL


@pytest.mark.parametrize("seed", SEEDS)
def test_moment_covariance_matches_gmr_package(seed):
    rng, (priors, means, covs, in_dims, out_dims) = _model_for_seed(seed)
    out_sorted = sorted(out_dims)
    x = queries_near(rng, means, covs, in_dims, 6)
    model = GMM(len(priors), priors=priors / priors.sum(), means=means, covariances=covs)
    want_m, want_c = [], []
    for row in x:
        # to_mvn: mean = sum h m_k, cov = sum h C_k + sum h m_k m_k^T - m m^T,
        # the moment-matched (law of total covariance) Gaussian.
        mvn = model.condition(np.array(in_dims), row).to_mvn()
        want_m.append(mvn.mean)
        want_c.append(mvn.covariance)
    got_m, got_c = gmr(priors, means, covs, x, in_dims, out_sorted, return_cov=True)
    assert rel_err(got_m, np.array(want_m)) < RTOL
    assert rel_err(got_c, np.array(want_c)) < RTOL


# --------------------------------------------------------------------------
# Against the numpy reference
# --------------------------------------------------------------------------


@pytest.mark.parametrize("cov_mode", ["moment", "weighted"])
@pytest.mark.parametrize("seed", range(40))
def test_matches_reference(seed, cov_mode):
    # Unused extra dimensions (marginalised out) and outputs in any order.
    rng, (priors, means, covs, in_dims, out_dims) = _model_for_seed(1000 + seed, extra=seed % 3)
    x = queries_near(rng, means, covs, in_dims, 70)   # 70: a full block, a partial one
    want_m, want_c = gmr_reference(priors, means, covs, x, in_dims, out_dims, cov_mode)
    got_m, got_c = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True,
                       cov_mode=cov_mode)
    assert rel_err(got_m, want_m) < RTOL
    assert rel_err(got_c, want_c) < RTOL
    # The covariance is symmetric and, being a covariance, PSD.
    np.testing.assert_array_equal(got_c, np.swapaxes(got_c, 1, 2))
    assert np.linalg.eigvalsh(got_c).min() > -1e-12 * np.abs(got_c).max()
    # Without return_cov the same mean comes back alone.
    np.testing.assert_array_equal(gmr(priors, means, covs, x, in_dims, out_dims), got_m)


def test_weighted_and_moment_differ():
    """The two covariance modes are different quantities (guards a mode being ignored)."""
    rng, (priors, means, covs, in_dims, out_dims) = _model_for_seed(7)
    priors, means, covs, in_dims, out_dims = random_model(rng, 5, 1, 2)
    x = queries_near(rng, means, covs, in_dims, 20)
    _, cm = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True, cov_mode="moment")
    _, cw = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True, cov_mode="weighted")
    assert rel_err(cw, cm) > 1e-3


@pytest.mark.parametrize("n", [9001, 60001])
def test_many_queries_parallel_path(n):
    """Enough queries to split into parallel chunks, N not a multiple of any block size;
    N = 60,001 also shares the chunks with the thread pool, and its output (9.6 MB) is
    written past the caches."""
    rng = np.random.default_rng(5)
    priors, means, covs, in_dims, out_dims = random_model(rng, 10, 2, 4)
    x = queries_near(rng, means, covs, in_dims, n)
    want_m, want_c = gmr_reference(priors, means, covs, x, in_dims, out_dims, "moment")
    got_m, got_c = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True)
    assert rel_err(got_m, want_m) < RTOL
    assert rel_err(got_c, want_c) < RTOL


def test_single_component_is_linear_regression():
    """K = 1: the conditional of one Gaussian, by hand: y = 1 + 2 x, var = 4.5 - 2*2/1."""
    mean, cov = gmr([1.0], [[0.0, 1.0]], [[[1.0, 2.0], [2.0, 4.5]]],
                    [[-2.0], [0.5], [3.0]], [0], [1], return_cov=True)
    np.testing.assert_allclose(mean[:, 0], [-3.0, 2.0, 7.0], rtol=1e-14)
    np.testing.assert_allclose(cov[:, 0, 0], 0.5, rtol=1e-13)


def test_priors_are_normalised_internally():
    rng = np.random.default_rng(11)
    priors, means, covs, in_dims, out_dims = random_model(rng, 4, 2, 2)
    x = queries_near(rng, means, covs, in_dims, 10)
    a = gmr(priors, means, covs, x, in_dims, out_dims)
    b = gmr(37.0 * priors, means, covs, x, in_dims, out_dims)
    assert rel_err(b, a) < 1e-13


@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8), d_in=st.integers(1, 3),
       d_out=st.integers(1, 3))
def test_matches_reference_hypothesis(seed, k, d_in, d_out):
    rng = np.random.default_rng(seed)
    priors, means, covs, in_dims, out_dims = random_model(rng, k, d_in, d_out)
    x = queries_near(rng, means, covs, in_dims, 5)
    want_m, want_c = gmr_reference(priors, means, covs, x, in_dims, out_dims)
    got_m, got_c = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True)
    assert rel_err(got_m, want_m) < RTOL
    assert rel_err(got_c, want_c) < RTOL


# --------------------------------------------------------------------------
# Far from every component
# --------------------------------------------------------------------------


@pytest.mark.parametrize("distance", [1e3, 1e4, 1e5, 1e6])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("cov_mode", ["moment", "weighted"])
def test_far_queries_finite_and_match_reference(seed, distance, cov_mode):
    rng = np.random.default_rng(300 + seed)
    priors, means, covs, in_dims, out_dims = random_model(rng, 8, 2, 3)
    # Queries `distance` standard deviations (of the widest input spread) away
    # from every component, in random directions.
    centre = means[:, in_dims].mean(axis=0)
    spread = np.sqrt(max(np.linalg.eigvalsh(c[np.ix_(in_dims, in_dims)]).max() for c in covs))
    spread += np.abs(means[:, in_dims] - centre).max()
    u = rng.normal(size=(16, len(in_dims)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x = centre + distance * spread * u
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got_m, got_c = gmr(priors, means, covs, x, in_dims, out_dims, return_cov=True,
                           cov_mode=cov_mode)
        h = responsibilities(priors, means, covs, x, in_dims)
    assert np.isfinite(got_m).all() and np.isfinite(got_c).all() and np.isfinite(h).all()
    np.testing.assert_allclose(h.sum(axis=1), 1.0, rtol=1e-14)
    want_m, want_c = gmr_reference(priors, means, covs, x, in_dims, out_dims, cov_mode)
    assert rel_err(got_m, want_m) < RTOL
    assert rel_err(got_c, want_c) < RTOL


def test_far_query_naive_density_would_underflow():
    """Sanity check of the test itself: far away every plain density is exactly 0."""
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(1)
    priors, means, covs, in_dims, out_dims = random_model(rng, 3, 1, 1)
    xq = np.array([[means[0, in_dims[0]] + 1e4 * 10]])
    dens = [multivariate_normal(means[k, in_dims], covs[k][np.ix_(in_dims, in_dims)]).pdf(xq)
            for k in range(3)]
    assert np.all(np.array(dens) == 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = gmr(priors, means, covs, xq, in_dims, out_dims)
    assert np.isfinite(m).all()


# --------------------------------------------------------------------------
# Responsibilities
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(20))
def test_responsibilities_match_reference(seed):
    rng, (priors, means, covs, in_dims, out_dims) = _model_for_seed(2000 + seed)
    x = queries_near(rng, means, covs, in_dims, 40)
    h = responsibilities(priors, means, covs, x, in_dims)
    assert h.shape == (40, len(priors))
    assert (h >= 0).all()
    np.testing.assert_allclose(h.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    want = responsibilities_reference(priors, means, covs, x, in_dims)
    # Absolute: responsibilities are in [0, 1] and sum to one.
    np.testing.assert_allclose(h, want, rtol=0, atol=1e-12)


def test_responsibilities_all_dims_input():
    """Every dimension an input (no output left): still the posterior over components."""
    rng = np.random.default_rng(3)
    priors, means, covs, _, _ = random_model(rng, 5, 2, 1)
    in_dims = [2, 0, 1]
    x = queries_near(rng, means, covs, in_dims, 30)
    h = responsibilities(priors, means, covs, x, in_dims)
    np.testing.assert_allclose(h, responsibilities_reference(priors, means, covs, x, in_dims),
                               rtol=0, atol=1e-12)


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------


def _good():
    rng = np.random.default_rng(0)
    priors, means, covs, _, _ = random_model(rng, 3, 2, 2, shuffle=False)
    x = rng.normal(size=(5, 2))
    return dict(priors=priors, means=means, covariances=covs, x=x, in_dims=[0, 1],
                out_dims=[2, 3])


def _call(**over):
    kw = _good()
    kw.update(over)
    return gmr(kw.pop("priors"), kw.pop("means"), kw.pop("covariances"), kw.pop("x"),
               kw.pop("in_dims"), kw.pop("out_dims"), **kw)


def test_good_call_works():
    assert _call().shape == (5, 2)


def _bad_cov(kind):
    c = _good()["covariances"].copy()
    if kind == "asym":
        c[1, 0, 1] += 0.5
    elif kind == "not_pd":
        c[2, :2, :2] = [[1.0, 2.0], [2.0, 1.0]]        # eigenvalues 3 and -1
    elif kind == "neg_var":
        c[0, 1, 1] = -1.0
    elif kind == "shape":
        c = c[:, :3, :3]
    elif kind == "nan":
        c[0, 0, 0] = np.nan
    return c


def _bad_means(kind):
    m = _good()["means"].copy()
    if kind == "nan":
        m[1, 2] = np.nan
    elif kind == "k":
        m = m[:2]
    elif kind == "1d":
        m = m[0]
    return m


@pytest.mark.parametrize("over, exc, name", [
    (dict(x=np.full((5, 3), 0.0)), ValueError, "x"),
    (dict(x=np.zeros((0, 2))), ValueError, "x"),
    (dict(x=np.array([[0.0, np.nan]])), ValueError, "x"),
    (dict(x=np.array([[0.0, np.inf]])), ValueError, "x"),
    (dict(x="abc"), TypeError, "x"),
    (dict(means=_bad_means("nan")), ValueError, "means"),
    (dict(means=_bad_means("k")), ValueError, "means"),
    (dict(means=_bad_means("1d")), ValueError, "means"),
    (dict(covariances=_bad_cov("asym")), ValueError, "covariances"),
    (dict(covariances=_bad_cov("not_pd")), ValueError, "covariances"),
    (dict(covariances=_bad_cov("neg_var")), ValueError, "covariances"),
    (dict(covariances=_bad_cov("shape")), ValueError, "covariances"),
    (dict(covariances=_bad_cov("nan")), ValueError, "covariances"),
    (dict(priors=np.array([0.5, -0.1, 0.6])), ValueError, "priors"),
    (dict(priors=np.zeros(3)), ValueError, "priors"),
    (dict(priors=np.ones(4)), ValueError, "means"),
    (dict(in_dims=[0, 1], out_dims=[1, 2]), ValueError, "dims"),
    (dict(in_dims=[0, 1], out_dims=[2, 4]), ValueError, "out_dims"),
    (dict(in_dims=[0, -1], out_dims=[2, 3]), ValueError, "in_dims"),
    (dict(in_dims=[0, 0], out_dims=[2, 3]), ValueError, "in_dims"),
    (dict(in_dims=[], out_dims=[2, 3]), ValueError, "in_dims"),
    (dict(in_dims=[0.5, 1], out_dims=[2, 3]), (TypeError, ValueError), "in_dims"),
    (dict(cov_mode="paper"), ValueError, "cov_mode"),
])
def test_bad_input_raises_naming_argument(over, exc, name):
    with pytest.raises(exc, match=name):
        _call(**over)


def test_bad_input_responsibilities():
    g = _good()
    with pytest.raises(ValueError, match="x"):
        responsibilities(g["priors"], g["means"], g["covariances"], np.zeros((0, 2)), [0, 1])
    with pytest.raises(ValueError, match="in_dims"):
        responsibilities(g["priors"], g["means"], g["covariances"], g["x"], [0, 9])
    with pytest.raises(ValueError, match="covariances"):
        responsibilities(g["priors"], g["means"], _bad_cov("not_pd"), g["x"], [0, 1])
