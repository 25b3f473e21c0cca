"""octoskill.GaussianMixture against scikit-learn's, which is the oracle.

Both start from scikit-learn's own initialisation (the same ``random_state``
gives the same k-means start) and run the same number of iterations
(``tol=0``), so the parameters must agree to rounding. Tolerances: the
largest differences measured over the agreement cases below were 6.5e-13
(weights), 1.0e-13 (means), 2.5e-12 (covariances) and 3.5e-10 (precisions,
whose rounding the covariances' condition numbers amplify), relative to the
largest entry of the array (per component for covariances and
precisions), and 5.3e-13 for the lower bounds (absolute, on values of order
1-10). 1e-8 and 1e-10, the issue's thresholds, leave a margin of 30 or more;
a wrong formula shows up at 1e-3 or worse.

Fits run under ``threadpool_limits(1)``, as DSGMR fits do: k-means' threads
only slow a small fit on a shared machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import octoskill as o
import pytest
from octoskill import _core
from octoskill.mixture import GaussianMixture
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture
from threadpoolctl import threadpool_limits

PARAM_TOL = 1e-8
BOUND_TOL = 1e-10


def blobs(n, d, k, seed, spread=4.0):
    """n points in d dimensions from k Gaussian clusters of random shape."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=spread, size=(k, d))
    labels = rng.integers(k, size=n)
    shapes = rng.normal(size=(k, d, d)) / np.sqrt(d)
    return centres[labels] + np.einsum("nij,nj->ni", shapes[labels], rng.normal(size=(n, d)))


@pytest.fixture(autouse=True)
def one_blas_thread():
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def dsgmr_data():
    """DS-GMR training data of the synthetic reach, standardised as DSGMR.fit does."""
    from octoskill.dsgmr import _standardise

    chain = o.decompose(o.smooth(o.synthetic_reach()))
    return _standardise(o.DSGMR().training_data(chain.x))[0]


def fit_both(x, k, n_iter, seed, **params):
    """The same fit by octoskill and by scikit-learn: same start, same iterations."""
    params = dict(n_components=k, tol=0.0, max_iter=n_iter, random_state=seed, **params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return GaussianMixture(**params).fit(x), SkGaussianMixture(**params).fit(x)


def rel(got, want):
    """Largest difference relative to the largest entry."""
    return float(np.abs(got - want).max() / np.abs(want).max())


def assert_same_model(ours, ref):
    assert ours.n_iter_ == ref.n_iter_
    assert ours.converged_ == ref.converged_
    assert rel(ours.weights_, ref.weights_) < PARAM_TOL
    assert rel(ours.means_, ref.means_) < PARAM_TOL
    for got, want in zip(ours.covariances_, ref.covariances_):
        assert rel(got, want) < PARAM_TOL
    for got, want in zip(ours.precisions_, ref.precisions_):
        assert rel(got, want) < PARAM_TOL
    assert abs(ours.lower_bound_ - ref.lower_bound_) < BOUND_TOL
    np.testing.assert_allclose(ours.lower_bounds_, ref.lower_bounds_, rtol=0, atol=BOUND_TOL)


@pytest.mark.parametrize("d", [2, 3, 5, 8])
@pytest.mark.parametrize("k", [1, 2, 7, 15, 30])
def test_same_iterations_as_scikit_learn_on_random_data(d, k):
    x = blobs(1000, d, max(k // 2, 1), seed=10 * d + k)
    ours, ref = fit_both(x, k, n_iter=10, seed=k)
    assert_same_model(ours, ref)


@pytest.mark.parametrize("k", [3, 15, 30])
def test_same_iterations_as_scikit_learn_on_dsgmr_data(dsgmr_data, k):
    ours, ref = fit_both(dsgmr_data, k, n_iter=12, seed=0)
    assert_same_model(ours, ref)


@pytest.mark.parametrize("init_params", ["kmeans", "k-means++", "random", "random_from_data"])
def test_every_initialisation_is_scikit_learns(init_params):
    x = blobs(400, 3, 4, seed=1)
    ours, ref = fit_both(x, 4, n_iter=6, seed=3, init_params=init_params, n_init=2)
    assert_same_model(ours, ref)


def test_converged_fit_matches_and_predicts_the_same(dsgmr_data):
    # scikit-learn's default tol: both stop at the same iteration.
    ours = GaussianMixture(15, random_state=1).fit(dsgmr_data)
    ref = SkGaussianMixture(15, random_state=1).fit(dsgmr_data)
    assert ours.converged_ and ours.n_iter_ > 5
    assert_same_model(ours, ref)
    np.testing.assert_array_equal(ours.predict(dsgmr_data), ref.predict(dsgmr_data))


def test_methods_agree_on_the_same_parameters():
    x = blobs(600, 4, 5, seed=2)
    ours = GaussianMixture(5, random_state=0).fit(x)
    ref = SkGaussianMixture(5, random_state=0)
    for name in ("weights_", "means_", "covariances_", "precisions_", "precisions_cholesky_",
                 "converged_", "n_iter_", "lower_bound_", "n_features_in_"):
        setattr(ref, name, getattr(ours, name))
    q = np.vstack([blobs(300, 4, 5, seed=3), [[1e3, -1e3, 0.0, 5.0]]])   # and one far point
    # Same formulas, other order of the operations: 1e-15 relative seen.
    np.testing.assert_allclose(ours.score_samples(q), ref.score_samples(q), rtol=1e-12)
    np.testing.assert_allclose(ours.predict_proba(q), ref.predict_proba(q), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours.predict(q), ref.predict(q))
    assert ours.score(q) == pytest.approx(ref.score(q), rel=1e-12)
    assert ours.bic(q) == pytest.approx(ref.bic(q), rel=1e-12)
    assert ours.aic(q) == pytest.approx(ref.aic(q), rel=1e-12)
    ours_x, ours_y = ours.sample(50)
    ref_x, ref_y = ref.sample(50)
    np.testing.assert_array_equal(ours_y, ref_y)
    np.testing.assert_allclose(ours_x, ref_x, rtol=1e-12)


def test_fit_predict_labels_the_points_as_predict_does(dsgmr_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm = GaussianMixture(10, max_iter=3, random_state=0)
        labels = gm.fit_predict(dsgmr_data)
    np.testing.assert_array_equal(labels, gm.predict(dsgmr_data))


def test_each_iteration_is_one_native_call(monkeypatch):
    import sklearn.mixture._gaussian_mixture as skgm

    calls = {"step": 0, "numpy_m_step": 0}
    native, numpy_m_step = _core.gmm_em_step, skgm._estimate_gaussian_parameters

    def count_step(*args):
        calls["step"] += 1
        return native(*args)

    def count_numpy(*args, **kwargs):
        calls["numpy_m_step"] += 1
        return numpy_m_step(*args, **kwargs)

    monkeypatch.setattr(_core, "gmm_em_step", count_step)
    monkeypatch.setattr(skgm, "_estimate_gaussian_parameters", count_numpy)
    x = blobs(500, 3, 3, seed=4, spread=1.0)
    gm = GaussianMixture(3, n_init=2, tol=1e-6, random_state=0).fit(x)
    assert gm.n_iter_ >= 5
    # Every iteration of both restarts is native; scikit-learn's numpy M-step
    # only turns each k-means start into parameters.
    assert calls["step"] >= gm.n_iter_ + 1
    assert calls["numpy_m_step"] == 2
    # With every initial parameter given, not even that.
    calls.update(step=0, numpy_m_step=0)
    gm2 = GaussianMixture(3, weights_init=gm.weights_, means_init=gm.means_ + 0.1,
                          precisions_init=gm.precisions_).fit(x)
    assert calls == {"step": gm2.n_iter_, "numpy_m_step": 0}


def test_bic_of_one_component_in_one_dimension_equals_every_scikit_learn_type():
    # scikit-learn's test_bic_1d_1component, against its own four covariance types.
    x = np.random.RandomState(0).randn(100, 1)
    ours = GaussianMixture(1, random_state=0).fit(x).bic(x)
    for covariance_type in ["full", "tied", "diag", "spherical"]:
        ref = SkGaussianMixture(1, covariance_type=covariance_type, random_state=0).fit(x).bic(x)
        assert ours == pytest.approx(ref, rel=1e-12)


def test_scikit_learn_estimator_conventions():
    gm = GaussianMixture(4, reg_covar=1e-4, random_state=7)
    assert gm.get_params() == SkGaussianMixture(4, reg_covar=1e-4, random_state=7).get_params()
    twin = clone(gm)
    assert type(twin) is GaussianMixture and twin.get_params() == gm.get_params()
    assert o.GaussianMixture is GaussianMixture


def test_float32_data_gives_float32_attributes():
    x = blobs(300, 3, 2, seed=5)
    gm32 = GaussianMixture(2, random_state=0).fit(x.astype(np.float32))
    gm64 = GaussianMixture(2, random_state=0).fit(x)
    for name in ("weights_", "means_", "covariances_", "precisions_", "precisions_cholesky_"):
        assert getattr(gm32, name).dtype == np.float32
    assert gm32.score_samples(x.astype(np.float32)).dtype == np.float32
    # The same EM in float64 from a start rounded to float32.
    np.testing.assert_allclose(gm32.means_, gm64.means_, rtol=1e-4, atol=1e-4)


def test_other_covariance_types_are_refused():
    x = blobs(50, 2, 2, seed=6)
    for covariance_type in ["diag", "tied", "spherical"]:
        with pytest.raises(ValueError, match=f"covariance_type must be 'full', got '{covariance_type}'"):
            GaussianMixture(2, covariance_type=covariance_type).fit(x)


def test_bad_data_is_a_value_error():
    x = blobs(50, 2, 2, seed=6)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        GaussianMixture(2).fit(bad)
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        GaussianMixture(2).fit(bad)
    with pytest.raises(ValueError, match="n_samples >= n_components but got n_components = 5, n_samples = 4"):
        GaussianMixture(5).fit(x[:4])
    fitted = GaussianMixture(2, random_state=0).fit(x)
    with pytest.raises(ValueError, match="NaN"):
        fitted.predict(bad[:5] * np.nan)
    with pytest.raises(ValueError, match="features"):
        fitted.score_samples(np.ones((3, 5)))


def test_a_component_that_loses_its_points_is_a_clear_error():
    # Component 1 starts 50 standard deviations from every point: the first
    # step leaves it no responsibility, so with reg_covar = 0 its covariance
    # is zero. scikit-learn's message, and the component.
    x = blobs(200, 2, 1, seed=7, spread=0.0)
    start = dict(weights_init=[0.5, 0.5], means_init=[[0.0, 0.0], [50.0, 50.0]],
                 precisions_init=np.stack([np.eye(2), np.eye(2)]))
    with pytest.raises(ValueError, match=r"ill-defined empirical covariance.*\(covariances: component 1 is"):
        GaussianMixture(2, reg_covar=0.0, **start).fit(x)
    with pytest.raises(ValueError, match="ill-defined empirical covariance"):
        SkGaussianMixture(2, reg_covar=0.0, **start).fit(x)
    gm = GaussianMixture(2, reg_covar=1e-6, **start).fit(x)
    assert np.isfinite(gm.covariances_).all() and gm.weights_[1] < 1e-12


def test_the_native_step_checks_its_arguments():
    x = blobs(20, 2, 1, seed=8)
    w, m, p = np.ones(1), np.zeros((1, 2)), np.eye(2)[None]
    with pytest.raises(ValueError, match="precisions_cholesky must have shape"):
        _core.gmm_em_step(x, w, m, np.eye(3)[None], 1e-6)
    with pytest.raises(ValueError, match="x must have shape"):
        _core.gmm_em_step(x[:, :1].copy(), w, m, p, 1e-6)
    with pytest.raises(ValueError, match="reg_covar"):
        _core.gmm_em_step(x, w, m, p, -1.0)
    with pytest.raises(ValueError, match="weights: must be non-negative"):
        _core.gmm_em_step(x, -w, m, p, 1e-6)
    with pytest.raises(ValueError, match="precisions_cholesky: component 0 is not positive definite"):
        _core.gmm_em_step(x, w, m, -p, 1e-6)
    bad = x.copy()
    bad[-1, -1] = np.inf
    with pytest.raises(ValueError, match="x: must be finite"):
        _core.gmm_log_prob(bad, w, m, p)


_THREADS_SCRIPT = """
import hashlib, numpy as np
from octoskill.mixture import GaussianMixture
from threadpoolctl import threadpool_limits
rng = np.random.default_rng(0)
x = rng.normal(size=(6000, 6)) + rng.integers(4, size=(6000, 1))
with threadpool_limits(1):  # the start is scikit-learn's; the iterations are what is tested
    gm = GaussianMixture(12, init_params="random_from_data", random_state=0, max_iter=15, tol=0).fit(x)
h = hashlib.sha256()
for a in (gm.weights_, gm.means_, gm.covariances_, gm.precisions_cholesky_, gm.score_samples(x)):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest(), repr(gm.lower_bound_))
"""


def test_the_same_seed_gives_the_same_model_on_one_thread_and_two():
    # 6,000 points x 12 components is past the size from which the native
    # core shares a call with rayon's pool, so two threads split the chunks;
    # their sums are added in chunk order, so not a bit may change.
    def run(threads):
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
        out = subprocess.run([sys.executable, "-W", "ignore", "-c", _THREADS_SCRIPT], env=env,
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()

    one, two = run(1), run(2)
    assert one == two
    assert len(one.split()[0]) == 64
