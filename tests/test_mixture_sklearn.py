"""scikit-learn's own GaussianMixture tests, run against octoskill.GaussianMixture.

The installed ``sklearn/mixture/tests/test_gaussian_mixture.py`` is imported,
its ``GaussianMixture`` rebound to octoskill's for each test and its list of
covariance types cut to ``["full"]``; its test functions are re-exported
here with every parametrisation over covariance types cut to ``"full"``.
So each of them exercises octoskill's class exactly as it exercises
scikit-learn's, except the ones in :data:`DESELECTED`, each with its reason.
scikit-learn's generic estimator checks run on the class too.

``global_dtype`` and ``global_random_seed`` are scikit-learn's fixtures
(defined in its conftest, which pytest does not load here), with the same
defaults: float64 (and float32 with ``SKLEARN_RUN_FLOAT32_TESTS=1``), seed 42.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest
from octoskill.mixture import GaussianMixture
from sklearn.utils.estimator_checks import parametrize_with_checks
from threadpoolctl import threadpool_limits

sk_tests = pytest.importorskip("sklearn.mixture.tests.test_gaussian_mixture")

# test_regularisation asks k-means for 10 clusters of 2 distinct points.
pytestmark = pytest.mark.filterwarnings(
    "ignore:Number of distinct clusters:sklearn.exceptions.ConvergenceWarning")

DESELECTED = {
    # About other covariance types only, which octoskill refuses.
    "test_gaussian_mixture_precisions_init_diag": "diagonal covariances only",
    "test_gaussian_mixture_setting_best_params": "spherical covariances only",
    "test_bic_1d_1component": (
        "compares 'full' with fits of the other three types; test_mixture.py compares "
        "octoskill's fit with scikit-learn's four instead"),
    # About scikit-learn's implementation rather than the estimator's behaviour.
    "test_gaussian_mixture_all_init_does_not_estimate_gaussian_parameters": (
        "counts calls of scikit-learn's numpy M-step, which octoskill replaces; "
        "test_mixture.py::test_each_iteration_is_one_native_call checks the same point"),
    "test_suffstat_sk_full": "tests a private helper of scikit-learn, not the estimator",
    "test_suffstat_sk_tied": "tests a private helper of scikit-learn, not the estimator",
    "test_suffstat_sk_diag": "tests a private helper of scikit-learn, not the estimator",
    "test_gaussian_suffstat_sk_spherical": "tests a private helper of scikit-learn, not the estimator",
    "test_compute_log_det_cholesky": "tests a private helper of scikit-learn, not the estimator",
    "test_gaussian_mixture_log_probabilities": "tests a private helper of scikit-learn, not the estimator",
    # Array-API inputs (torch, CuPy, array_api_strict): octoskill's kernels take numpy arrays.
    "test_gaussian_mixture_array_api_compliance": "array-API inputs",
    "test_gaussian_mixture_raises_where_array_api_not_implemented": "array-API inputs, diagonal covariances",
}

_COVARIANCE_ARGS = ("covar_type", "covariance_type")


@pytest.fixture(params=[
    pytest.param(np.float32, marks=pytest.mark.skipif(
        os.environ.get("SKLEARN_RUN_FLOAT32_TESTS", "0") != "1",
        reason="Set SKLEARN_RUN_FLOAT32_TESTS=1 to run float32 dtype tests")),
    np.float64,
])
def global_dtype(request):
    return request.param


@pytest.fixture
def global_random_seed():
    return 42


@pytest.fixture(autouse=True)
def octoskill_class(monkeypatch):
    monkeypatch.setattr(sk_tests, "GaussianMixture", GaussianMixture)
    monkeypatch.setattr(sk_tests, "COVARIANCE_TYPE", ["full"])
    # As in DSGMR: k-means' threads only slow small fits on a shared machine.
    with threadpool_limits(1):
        yield


def _full_only(test):
    """``test`` with its covariance-type parametrisations cut to ``"full"``."""
    @functools.wraps(test)
    def run(*args, **kwargs):
        return test(*args, **kwargs)

    marks = []
    for mark in getattr(test, "pytestmark", []):
        if mark.name == "parametrize":
            names = mark.args[0]
            names = [n.strip() for n in names.split(",")] if isinstance(names, str) else list(names)
            if any(n in _COVARIANCE_ARGS for n in names):
                at = next(i for i, n in enumerate(names) if n in _COVARIANCE_ARGS)
                values = [v for v in mark.args[1] if (v if len(names) == 1 else v[at]) == "full"]
                mark = pytest.mark.parametrize(mark.args[0], values, **mark.kwargs).mark
        marks.append(mark)
    run.pytestmark = marks
    return run


_names = sorted(n for n in dir(sk_tests) if n.startswith("test_") and callable(getattr(sk_tests, n)))
for _name in _names:
    if _name not in DESELECTED:
        globals()[_name] = _full_only(getattr(sk_tests, _name))


@parametrize_with_checks([GaussianMixture()])
def test_scikit_learn_estimator_checks(estimator, check):
    # scikit-learn's checks of any estimator (cloning, fitting lists and
    # float32, pickling, n_features_in_, idempotent fits, ...): 41 here, the
    # array-API one skipping without SCIPY_ARRAY_API, as for scikit-learn's class.
    check(estimator)


def test_the_deselected_tests_exist():
    # A list that has drifted from the installed scikit-learn says so.
    assert set(DESELECTED) <= set(_names)
    assert len(_names) - len(DESELECTED) >= 25
