"""Gaussian mixtures fitted by EM in Rust, a drop-in for scikit-learn's ``GaussianMixture``.

:class:`GaussianMixture` is :class:`sklearn.mixture.GaussianMixture` with
full covariances: the same constructor, attributes and methods, the same
initialisation (scikit-learn's own k-means, k-means++, random or
random-from-data, so one ``random_state`` starts both from the same
parameters), the same loop, convergence test and restarts, and the same
numbers to rounding. What changes is the arithmetic: each EM iteration is
one call into octoskill's native core, which computes the responsibilities
and the lower bound under the current parameters and the new parameters
from them in one pass over the data, and the log-probabilities behind
``predict``, ``predict_proba``, ``score_samples`` and ``score`` come from
the same kernel.

Importing this module imports scikit-learn; ``import octoskill`` does not
(``octoskill.GaussianMixture`` is resolved on first use).
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as _SkGaussianMixture
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from . import _core

__all__ = ["GaussianMixture"]

# What differs between the scikit-learn versions octoskill supports (>= 1.1).
try:  # 1.3 and later: parameter validation around fit
    from sklearn.base import _fit_context
except ImportError:  # pragma: no cover
    def _fit_context(prefer_skip_nested_validation):
        def wrap(fit):
            def fit_checked(self, *args, **kwargs):
                if hasattr(self, "_validate_params"):
                    self._validate_params()
                return fit(self, *args, **kwargs)
            return fit_checked
        return wrap

try:  # 1.6 and later
    from sklearn.utils.validation import validate_data as _validate_data
except ImportError:  # pragma: no cover
    def _validate_data(estimator, X, **kwargs):
        return estimator._validate_data(X, **kwargs)

# The array-API namespace argument of the parameter checks (1.8 and later).
_TAKES_XP = "xp" in inspect.signature(_SkGaussianMixture._check_parameters).parameters
# Whether the installed version reports each iteration's lower bound.
_HAS_LOWER_BOUNDS = "lower_bounds_" in (_SkGaussianMixture.__doc__ or "")
_VERBOSE_END_TAKES_CONVERGED = len(
    inspect.signature(_SkGaussianMixture._print_verbose_msg_init_end).parameters) > 2

# scikit-learn's message when a covariance fails its Cholesky factorisation
# (its tests match it), followed here by the component the kernel names.
_ILL_DEFINED = (
    "Fitting the mixture model failed because some components have ill-defined empirical "
    "covariance (for instance caused by singleton or collapsed samples). Try to decrease the "
    "number of components, increase reg_covar, or scale the input data."
)


def _xp_kwargs(X):
    if not _TAKES_XP:  # pragma: no cover
        return {}
    from sklearn.utils._array_api import get_namespace
    return {"xp": get_namespace(X)[0]}


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


class GaussianMixture(_SkGaussianMixture):
    """Gaussian mixture with full covariances, fitted by EM in Rust.

    A drop-in for :class:`sklearn.mixture.GaussianMixture` with
    ``covariance_type="full"``: the parameters, attributes and methods are
    scikit-learn's and mean the same (see its documentation); only
    ``"full"`` covariances are offered. Initialisation is scikit-learn's, so
    the same ``random_state`` gives the same starting parameters, and from
    the same start the same iterations give the same weights, means and
    covariances to about 1e-12 relative, and the same lower bounds to about
    1e-12 (precisions to about 1e-10: their condition numbers amplify the
    rounding).

    Parameters
    ----------
    n_components : int, default=1
    covariance_type : {"full"}, default="full"
        Any other value is refused when fitting.
    tol : float, default=1e-3
        EM stops when the lower bound (mean log-likelihood) gains less.
    reg_covar : float, default=1e-6
        Added to the diagonal of every covariance.
    max_iter : int, default=100
    n_init : int, default=1
        Restarts; the one with the largest lower bound is kept.
    init_params : {"kmeans", "k-means++", "random", "random_from_data"}, default="kmeans"
    weights_init : array-like of shape (n_components,), optional
    means_init : array-like of shape (n_components, n_features), optional
    precisions_init : array-like of shape (n_components, n_features, n_features), optional
    random_state : int, RandomState instance or None, default=None
        Seeds the initialisation and :meth:`sample`.
    warm_start : bool, default=False
    verbose : int, default=0
    verbose_interval : int, default=10

    Attributes
    ----------
    weights_ : ndarray, shape (n_components,)
    means_ : ndarray, shape (n_components, n_features)
    covariances_ : ndarray, shape (n_components, n_features, n_features)
    precisions_ : ndarray, shape (n_components, n_features, n_features)
    precisions_cholesky_ : ndarray, shape (n_components, n_features, n_features)
        Upper-triangular ``P_k`` with ``precisions_[k] = P_k @ P_k.T``.
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
        Mean log-likelihood of the training data under the parameters the
        last iteration of the best restart started from.
    lower_bounds_ : list of float
        Every iteration's lower bound (when the installed scikit-learn has
        this attribute).
    n_features_in_ : int

    Notes
    -----
    The data and parameters are used in float64; float32 input gives
    float32 attributes, as in scikit-learn. Responsibilities below 1e-40 of
    a point's largest are taken as zero (their total stays far below the
    ``10 eps`` every component count carries), and the results do not
    depend on the number of threads.

    Examples
    --------
    >>> import numpy as np
    >>> from octoskill.mixture import GaussianMixture
    >>> X = np.array([[1, 2], [1, 4], [1, 0], [10, 2], [10, 4], [10, 0]])
    >>> gm = GaussianMixture(n_components=2, random_state=0).fit(X)
    >>> gm.means_
    array([[10.,  2.],
           [ 1.,  2.]])
    >>> gm.predict([[0, 0], [12, 3]])
    array([1, 0])
    """

    def _check_parameters(self, X, xp=None):
        if self.covariance_type != "full":
            raise ValueError(
                "octoskill.GaussianMixture fits full covariances only: covariance_type must be "
                f"'full', got {self.covariance_type!r} (sklearn.mixture.GaussianMixture offers "
                "the others)")
        if _TAKES_XP:
            super()._check_parameters(X, xp=xp)
        else:  # pragma: no cover
            super()._check_parameters(X)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # The native kernels take numpy arrays only.
        tags.array_api_support = False
        return tags

    @_fit_context(prefer_skip_nested_validation=True)
    def fit_predict(self, X, y=None):
        """Estimate the parameters by EM and return the label of every point.

        scikit-learn's loop: ``n_init`` restarts (one with ``warm_start``
        after the first fit), each at most ``max_iter`` iterations until the
        lower bound gains less than ``tol``; the restart with the largest
        lower bound is kept, and a last E-step under its parameters labels
        the points, so that ``fit_predict(X)`` equals ``fit(X).predict(X)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : ignored

        Returns
        -------
        labels : ndarray of shape (n_samples,)
        """
        X = _validate_data(self, X, dtype=[np.float64, np.float32], ensure_min_samples=2)
        if X.shape[0] < self.n_components:
            raise ValueError(
                "Expected n_samples >= n_components "
                f"but got n_components = {self.n_components}, n_samples = {X.shape[0]}")
        xp = _xp_kwargs(X)
        self._check_parameters(X, **xp)
        x = _f64(X)

        do_init = not (self.warm_start and hasattr(self, "converged_"))
        n_init = self.n_init if do_init else 1
        max_lower_bound = -np.inf
        best_lower_bounds = []
        self.converged_ = False
        random_state = check_random_state(self.random_state)

        for init in range(n_init):
            self._print_verbose_msg_init_beg(init)
            if do_init:
                self._initialize_parameters(X, random_state, **xp)
            lower_bound = -np.inf if do_init else self.lower_bound_
            current_lower_bounds = []
            if self.max_iter == 0:
                best_params = self._get_parameters()
                best_n_iter = 0
                continue
            converged = False
            weights, means, prec_chol = (_f64(a) for a in (
                self.weights_, self.means_, self.precisions_cholesky_))
            for n_iter in range(1, self.max_iter + 1):
                prev_lower_bound = lower_bound
                # One native call: E-step under the current parameters (its
                # mean log-likelihood is this iteration's lower bound), then
                # the M-step.
                lower_bound, weights, means, covariances, prec_chol = self._em_step(
                    x, weights, means, prec_chol)
                self.weights_, self.means_ = weights, means
                self.covariances_, self.precisions_cholesky_ = covariances, prec_chol
                current_lower_bounds.append(lower_bound)
                change = lower_bound - prev_lower_bound
                self._print_verbose_msg_iter_end(n_iter, change)
                if abs(change) < self.tol:
                    converged = True
                    break
            if _VERBOSE_END_TAKES_CONVERGED:
                self._print_verbose_msg_init_end(lower_bound, converged)
            else:  # pragma: no cover
                self._print_verbose_msg_init_end(lower_bound)
            if lower_bound > max_lower_bound or max_lower_bound == -np.inf:
                max_lower_bound = lower_bound
                best_params = self._get_parameters()
                best_n_iter = n_iter
                best_lower_bounds = current_lower_bounds
                self.converged_ = converged

        # Only after iterations: max_iter=0 asks for the initialisation alone.
        if not self.converged_ and self.max_iter > 0:
            warnings.warn(
                "Best performing initialization did not converge. Try different init "
                "parameters, or increase max_iter, tol, or check for degenerate data.",
                ConvergenceWarning, stacklevel=2)

        if X.dtype != np.float64:
            best_params = tuple(None if p is None else np.asarray(p, dtype=X.dtype)
                                for p in best_params)
        self._set_parameters(best_params, **xp)
        self.n_iter_ = best_n_iter
        self.lower_bound_ = max_lower_bound
        if _HAS_LOWER_BOUNDS:
            self.lower_bounds_ = best_lower_bounds

        # A last E-step, so that fit_predict(X) agrees with fit(X).predict(X).
        _, log_resp = self._e_step(X, **xp)
        return log_resp.argmax(axis=1)

    def _em_step(self, x, weights, means, prec_chol):
        try:
            lower_bound, *params = _core.gmm_em_step(x, weights, means, prec_chol, float(self.reg_covar))
        except ValueError as err:
            if "not positive definite" in str(err):
                raise ValueError(f"{_ILL_DEFINED} ({err})") from None
            raise
        return (np.float64(lower_bound), *params)

    def _log_prob(self, X):
        """Weighted log-probabilities (n_samples, n_components) and their log-sum-exp (n_samples,)."""
        weighted, norm = _core.gmm_log_prob(_f64(X), _f64(self.weights_), _f64(self.means_),
                                            _f64(self.precisions_cholesky_))
        if X.dtype != np.float64:
            weighted, norm = weighted.astype(X.dtype), norm.astype(X.dtype)
        return weighted, norm

    def _estimate_weighted_log_prob(self, X, xp=None):
        return self._log_prob(X)[0]

    def _estimate_log_prob_resp(self, X, xp=None):
        weighted, norm = self._log_prob(X)
        with np.errstate(under="ignore"):
            log_resp = weighted - norm[:, np.newaxis]
        return norm, log_resp

    def score_samples(self, X):
        """Log-likelihood of each point.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        log_prob : ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        X = _validate_data(self, X, reset=False)
        return self._log_prob(X)[1]
