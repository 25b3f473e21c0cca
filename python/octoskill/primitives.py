"""Hand-designed motion primitives (the paper's "Manual Design of Motion Primitives").

A primitive is a :class:`~octoskill.DSGMR` whose GMM over ``[s, t, y]`` is
written by hand instead of learnt, then reproduced like any other:

- **bend propagation**: a Gaussian whose (s, t) covariance is tilted
  (s and t strongly correlated) pulls ``th_x`` (the curvature of the main
  bending plane) to a bend value along the line ``s = t``: GMR hands the
  bend from base to tip as time goes on. A broad background Gaussian holds
  the rest of the arm straight.
- **elongation**: a Gaussian translated along ``dL`` over the proximal part
  late in the motion stretches it.
- :func:`combine` mixes primitives with weights (a broader spectrum of
  reaches, as the paper suggests).

Example
-------
>>> import octoskill as o
>>> bend = o.primitives.bend_propagation()
>>> arm = bend.reproduce().positions()          # (50, 50, 3), the bend travels out
>>> reach = o.primitives.combine({bend: 1.0, o.primitives.elongation(): 0.5})
"""

from __future__ import annotations

import numpy as np

from ._validation import check_float, check_int
from .dsgmr import DSGMR

__all__ = ["bend_propagation", "elongation", "combine"]


def _model(priors, means, covs, kp, n_t, n_links):
    # A primitive starts at rest on its attractor at t = 0: it has no demonstration.
    return DSGMR.from_gmm(priors, means, covs, kp=kp, grid_shape=(n_t, n_links))


def _grid_and_gain(n_t, kp):
    return check_int(n_t, "n_t", minimum=3), check_float(kp, "kp", positive=True)


def _background(link_length):
    mean = [0.5, 0.5, 0.0, 0.0, 0.0, link_length]
    cov = np.diag([0.3, 0.3, 1e-4, 1e-4, 1e-4, (0.02 * link_length) ** 2])
    return mean, cov


def bend_propagation(bend: float = 0.08, width: float = 0.06, *, arm_length: float = 0.2,
                     n_links: int = 49, n_t: int = 50, kp: float = 600.0) -> DSGMR:
    """A bend travelling from base to tip.

    Parameters
    ----------
    bend : float
        Relative rotation ``th_x`` per link at the bend point, radians.
    width : float
        Width of the bend along s (standard deviation across the ``s = t`` line).
    arm_length : float
        Rest length of the arm, metres.
    n_links, n_t : int
        Grid of the reproduction.
    kp : float
        Stiffness of the dynamical system.
    """
    bend = check_float(bend, "bend")
    n_t, kp = _grid_and_gain(n_t, kp)
    width = check_float(width, "width", positive=True)
    n_links = check_int(n_links, "n_links", minimum=2)
    dl = check_float(arm_length, "arm_length", positive=True) / n_links
    bg_mean, bg_cov = _background(dl)
    # Tilted ellipse in (s, t): long along s = t, narrow across it.
    along, across = 0.5, width
    rot = np.array([[1.0, -1.0], [1.0, 1.0]]) / np.sqrt(2)
    st = rot @ np.diag([along**2, across**2]) @ rot.T
    cov = np.diag([0.0, 0.0, 1e-6, 1e-6, 1e-6, (0.02 * dl) ** 2])
    cov[:2, :2] = st
    mean = [0.5, 0.5, 0.0, 0.0, bend, dl]
    return _model([0.5, 0.5], [mean, bg_mean], [cov, bg_cov], kp, n_t, n_links)


def elongation(strain: float = 0.5, region: float = 0.4, *, arm_length: float = 0.2,
               n_links: int = 49, n_t: int = 50, kp: float = 600.0) -> DSGMR:
    """The proximal part of the arm stretching late in the motion.

    Parameters
    ----------
    strain : float
        Relative elongation of the links in the stretched region (0.5: 50 %).
    region : float
        Extent of the stretched part from the base, as a fraction of s.
    """
    strain = check_float(strain, "strain", minimum=-0.9)
    n_t, kp = _grid_and_gain(n_t, kp)
    region = check_float(region, "region", positive=True, maximum=1.0)
    n_links = check_int(n_links, "n_links", minimum=2)
    dl = check_float(arm_length, "arm_length", positive=True) / n_links
    bg_mean, bg_cov = _background(dl)
    # The background Gaussian translated along dL, over the proximal part and late in time.
    mean = [region / 2, 0.85, 0.0, 0.0, 0.0, dl * (1 + strain)]
    cov = np.diag([(region / 3) ** 2, 0.1**2, 1e-4, 1e-4, 1e-4, (0.02 * dl) ** 2])
    return _model([0.5, 0.5], [mean, bg_mean], [cov, bg_cov], kp, n_t, n_links)


def combine(weights: dict) -> DSGMR:
    """Weighted mixture of primitives: ``{model: weight}`` -> one model.

    The components of every primitive are pooled, their priors scaled by the
    primitive's weight; all primitives must share their grid and gains.
    """
    if not weights:
        raise ValueError("weights must name at least one primitive")
    if not isinstance(weights, dict):
        raise TypeError(f"weights must be a dict of DSGMR model -> weight, got {type(weights).__name__}")
    models = list(weights)
    for m in models:
        if not isinstance(m, DSGMR) or not hasattr(m, "means_"):
            raise TypeError("weights must map fitted DSGMR models to numbers")
    w = [check_float(weights[m], "weights", positive=True) for m in models]
    first = models[0]
    if any(m.grid_shape_ != first.grid_shape_ or m.kp_ != first.kp_ for m in models):
        raise ValueError("primitives to combine must share grid_shape_ and kp")
    priors = np.concatenate([wi * m.priors_ for wi, m in zip(w, models)])
    means = np.concatenate([m.means_ for m in models])
    covs = np.concatenate([m.covariances_ for m in models])
    return _model(priors, means, covs, first.kp_, *first.grid_shape_)
