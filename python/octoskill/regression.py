"""Gaussian mixture regression (DESIGN step 6), evaluated in Rust.

With responsibilities ``h_k(q) = pi_k N(q | mu_k^I, S_k^II) / sum_j ...``,

.. math::

    \\hat y(q) = \\sum_k h_k(q) \\left[\\mu_k^O + S_k^{OI} (S_k^{II})^{-1} (q - \\mu_k^I)\\right]

The covariance is the exact covariance of the conditional mixture (law of
total covariance) or, with ``cov_mode="weighted"``, the paper's
``sum_k h_k^2 (S_k^OO - S_k^OI (S_k^II)^-1 S_k^IO)``.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_choice, show

__all__ = ["gmr", "responsibilities"]


def _dims(value, name, d):
    raw = value if isinstance(value, (list, tuple)) else np.atleast_1d(np.asarray(value, dtype=object)).ravel()
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in raw):
        raise TypeError(f"{name} must be a sequence of integer indices, got {show(value)}")
    dims = [int(i) for i in raw]
    if not dims:
        raise ValueError(f"{name} must name at least one dimension")
    if any(i < 0 or i >= d for i in dims):
        raise ValueError(f"{name} must hold indices in [0, {d}), got {dims}")
    if len(set(dims)) != len(dims):
        raise ValueError(f"{name} must not repeat an index, got {dims}")
    return dims


def _model(priors, means, covariances, in_dims, out_dims, x):
    # Shapes here; values (finite, non-negative priors, symmetric and positive
    # definite covariances, finite queries) are checked by the native kernel,
    # whose errors name the argument too.
    priors = as_float_array(priors, "priors", ndim=1, check_values=False)
    k = priors.shape[0]
    means = as_float_array(means, "means", ndim=2, check_values=False)
    if means.shape[0] != k:
        raise ValueError(f"means must have shape (K={k}, D), got {means.shape}")
    d = means.shape[1]
    covariances = as_float_array(covariances, "covariances", shape=(k, d, d), check_values=False)
    in_dims = _dims(in_dims, "in_dims", d)
    out_dims = _dims(out_dims, "out_dims", d)
    if set(in_dims) & set(out_dims):
        raise ValueError(f"in_dims and out_dims must be disjoint, got {in_dims} and {out_dims}")
    x = as_float_array(x, "x", check_values=False)
    if x.ndim == 1 and len(in_dims) == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[1] != len(in_dims) or x.shape[0] == 0:
        raise ValueError(f"x must have shape (N >= 1, {len(in_dims)}) to match in_dims, got {x.shape}")
    return priors, means, covariances, in_dims, out_dims, x


def gmr(priors, means, covariances, x, in_dims, out_dims, *, return_cov: bool = False,
        cov_mode: str = "moment"):
    """Conditional mean (and covariance) of a GMM at query points.

    Parameters
    ----------
    priors : ndarray, shape (K,)
        Mixing weights (normalised internally).
    means : ndarray, shape (K, D)
    covariances : ndarray, shape (K, D, D)
        Symmetric; the input block of each must be positive definite.
    x : ndarray, shape (N, d_in)
        Queries on the dimensions ``in_dims``.
    in_dims, out_dims : sequence of int
        Disjoint indices into the D dimensions.
    return_cov : bool
        Also return the conditional covariance.
    cov_mode : {"moment", "weighted"}
        ``"moment"``: exact mixture covariance; ``"weighted"``: the paper's
        ``sum_k h_k^2 C_k``.

    Returns
    -------
    mean : ndarray, shape (N, d_out)
    cov : ndarray, shape (N, d_out, d_out)
        Only if ``return_cov``.
    """
    check_choice(cov_mode, "cov_mode", ("moment", "weighted"))
    p, m, c, i, o, q = _model(priors, means, covariances, in_dims, out_dims, x)
    return _core.gmr(p, m, c, q, i, o, bool(return_cov), cov_mode)


def responsibilities(priors, means, covariances, x, in_dims) -> np.ndarray:
    """Posterior weight ``h_k(x)`` of each component, shape (N, K); rows sum to one."""
    means_ = as_float_array(means, "means", ndim=2)
    d = means_.shape[1]
    in_dims_ = _dims(in_dims, "in_dims", d)
    out_dims = [j for j in range(d) if j not in in_dims_] or None
    if out_dims is None:  # every dimension is an input: add a dummy output
        p, m, c, i, _, q = _model(priors, np.pad(means_, ((0, 0), (0, 1))),
                                  _pad_cov(covariances, d), in_dims_, [d], x)
        return _core.gmr_responsibilities(p, m, c, q, i, [d])
    p, m, c, i, o, q = _model(priors, means_, covariances, in_dims_, out_dims, x)
    return _core.gmr_responsibilities(p, m, c, q, i, o)


def _pad_cov(covariances, d):
    c = as_float_array(covariances, "covariances", ndim=3)
    out = np.zeros((c.shape[0], d + 1, d + 1))
    out[:, :d, :d] = c
    out[:, d, d] = 1.0
    return out
