"""Smoothing and resampling of a demonstration onto a regular (s, t) grid.

Each tracked point gets an arc-length coordinate ``s`` in [0, 1] (base to
tip) and a normalised time ``t`` in [0, 1]; every Cartesian coordinate is
then fitted by a surface :math:`X(s, t)`, and each smoothed frame is
resampled at ``n_s`` points evenly spaced in arc length.

Surfaces
--------
``basis="bspline"`` (the default): a tensor product of B-splines of degree
``k`` (3, cubic, by default) on knots evenly spaced in s and in t,

.. math::

    X(s, t) = \\sum_{a, b} C_{ab}\\, B_a(s)\\, B_b(t),

fitted as a penalised least-squares problem (P-splines, Eilers & Marx
1996): the squared distances of the points from the surface plus

.. math::

    \\lambda_s \\sigma \\sum_b \\sum_a (\\Delta^2_a C_{ab})^2
    + \\lambda_t \\sigma \\sum_a \\sum_b (\\Delta^2_b C_{ab})^2,

second differences of the coefficients along s and along t, with
:math:`\\sigma` the mean diagonal of the data's Gram matrix (so that
:math:`\\lambda` weighs the penalty against the data on the same scale
whatever the number of points). The knots are
generous (``knots="auto"``: about one interval per 4 points along the arm,
up to 24, and one per 2.5 frames, up to 40); the smoothness comes from the
penalty, which ``penalty="auto"`` chooses by restricted maximum likelihood
(REML, Wood 2011) and ``penalty="cv"`` by cross-validation on held-out
frames. A B-spline is local, so a sharp bend or a fast moment of the motion
is followed where it happens without the ringing a global polynomial puts
everywhere else; the normal equations are banded (each coefficient touches
its ``(2k + 1)^2`` neighbours only) and are solved by a banded Cholesky
factorisation.

``basis="legendre"``: one polynomial surface of degree ``degree`` (7 by
default) in s and in t,

.. math::

    X(s, t) = \\sum_{a, b} C_{ab}\\, \\phi_a(s)\\, P_b(2t - 1),

with Legendre polynomials :math:`P_b` (orthogonal on [-1, 1], so the least
squares problem stays well conditioned at degree 7 and beyond);
``degree="auto"`` chooses the degree by cross-validation.

The base
--------
The ``base`` option chooses the s-functions:

``"free"``
    All of them (:math:`\\phi_a = P_a(2s - 1)`, ``a = 0..degree``, or every
    B-spline); the fitted base point :math:`X(0, t)` is subtracted
    afterwards.
``"pinned"``
    Only those that vanish at ``s = 0`` (:math:`\\phi_a = s P_a(2s - 1)`,
    or the B-splines but the first): the surface is 0 at ``s = 0`` by
    construction.
``"clamped"``
    :math:`X = \\ell(t)\\, \\psi(s)\\, c + \\sum_{a, b} C_{ab}\\, \\phi_a(s)\\,
    \\chi_b(t)` with functions :math:`\\phi_a` that vanish with their slope
    at ``s = 0`` (:math:`s^2 P_a(2s - 1)`, ``a = 0..degree-1``, or the
    B-splines but the first two) and :math:`\\psi` with
    :math:`\\psi(0) = 0`, :math:`\\psi'(0) = 1` (``s``, or the second
    B-spline scaled so): base at the origin and base tangent ``c`` fixed in
    direction, as on a robot whose base does not turn. :math:`\\ell(t)` is
    the arm's full length over time relative to its mean (fitted with the
    surface's own t-functions; for B-splines with the same penalty
    :math:`\\lambda_t`): with ``s`` normalised arc length,
    :math:`|\\partial X / \\partial s|` is the full length, which grows as
    the arm elongates.

Arc length
----------
``s`` is normalised arc length, but the parameter of a fitted surface is
not exactly arc length (its speed :math:`|\\partial X / \\partial s|`
varies along the arm, more so where the arm curls). So each smoothed frame
:math:`X(\\cdot, t_i)` is drawn as a dense polyline (1,025 nodes) and
resampled at ``n_s`` points evenly spaced along it: the grid points of a
frame are equally far apart along the arm, and the link chain built on
them (:func:`octoskill.decompose`) has links of nearly equal length ``dL``
(chords of equal arcs, equal up to ``(kappa dL)^2 / 24``: within 2 % in a
frame of the clean simulated reaches, 3 % of the tracked ones). The base point is kept exactly at the
origin and the base tangent is that of the surface.

Frames that lost the tip
------------------------
A tracker loses points, most often at the tip. A frame is judged short
once, before any fit, from the lengths of the tracked points themselves
(chords of a moving average, over means of runs of points when a frame has
more than 200, whose chords would measure the noise): a frame more than
3.5 robust standard deviations, and at least 0.5 % of the median length,
shorter than a robust trend of the lengths over time is short. The
decision is not revisited (a poor fit must not turn into lost tips); its
points get ``s`` up to its length over the trend's length, not up to 1,
and the fit extrapolates the rest of that frame from its neighbours.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre as _leg
from scipy.interpolate import BSpline
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded
from threadpoolctl import threadpool_limits

from ._validation import as_float_array, check_choice, check_float, check_int, show
from .data import Demonstration
from .defaults import SMOOTHING

__all__ = ["ArmMotion", "smooth"]

_BASES = ("free", "pinned", "clamped")
_BASES_OF_FIT = ("bspline", "legendre")

# Fit, re-parameterise, fit again: each pass moves every point's s to the
# arc length of its projection onto the fitted arm. On the synthetic reach
# the error against the noise-free arm is lowest after 1-3 passes and flat
# after that; at triple noise 1 pass is clearly worse than 2-5.
_PASSES = 3
# Nodes of the polyline used for projection and arc length; its chord error
# is curvature * spacing^2 / 8, about 1e-6 of the arm length here.
_DENSE = 257
# Nodes of the polyline each smoothed frame is resampled on (evenly in arc
# length): finer than _DENSE because the grid's link angles are read from it.
_GRID_DENSE = 1025
# A frame is "short" (lost its tip) if its length is below the trend by more
# than _SHORT_SIGMAS robust standard deviations and by at least _SHORT_MIN
# of the median frame length. On the shipped families (losses of 10-20 %,
# 0.5-1 mm noise) 3.5 sigmas find every lost tip with one false alarm in 32
# tracked members; 4 sigmas miss a few of the synthetic reach's 3-10 %
# losses. Frames more than _TREND_SIGMAS below the trend are left out of it
# while it is estimated, so that a run of short frames cannot pull it down.
# The floor keeps noise-free recordings free of false alarms (their largest
# dip below the trend is 0.24 % of the length, on sim-06).
_SHORT_SIGMAS = 3.5
_TREND_SIGMAS = 2.0
_SHORT_MIN = 0.005
# Frames of more points than twice this are judged on means of runs of
# points (the shipped families have 85-115 points a frame).
_DECISION_POINTS = 100
# Points per run of frames in the least-squares accumulation: a run's design
# matrix (64 columns at degree 7) is then about 30 MB, whatever the recording.
_CHUNK_POINTS = 65_536
# degree="auto": the degrees tried (upwards, until two in a row do not
# improve), the degree of the passes that fix the parameterisation first,
# the folds of held-out frames, and the most points the CV looks at (a
# larger recording is judged on every m-th frame, to bound the cost).
_AUTO_DEGREES = tuple(range(3, 16))
_AUTO_PILOT = 11
_CV_FOLDS = 5
_CV_MAX_POINTS = 200_000
# B-splines: knot intervals of knots="auto" (points per interval along the
# arm, frames per interval in time, and the most of each), the penalty of
# the passes that fix the parameterisation before penalty="auto" is chosen,
# and the log10 grid that choice walks on.
_POINTS_PER_KNOT = 4
_FRAMES_PER_KNOT = 2.5
_MAX_S_KNOTS = 24
_MAX_T_KNOTS = 40
_PILOT_PENALTY = (1e-2, 1e-2)
_PENALTY_ORDER = (2, 2)
_LOG_PENALTIES = np.arange(-8.0, 2.01, 0.5)
# Ridge added to the normal equations, relative to their mean diagonal: it
# only matters for a coefficient no point and no penalty reaches.
_RIDGE = 1e-12


class ArmMotion:
    """A smoothed arm motion resampled on a regular (s, t) grid.

    Parameters
    ----------
    positions : array_like, shape (n_t, n_s, 3)
        Arm points in metres at ``t[i]``, ``s[j]``; ``positions[:, 0]``
        (the base) must be exactly at the origin in every frame.
    duration : float
        Duration of the motion in seconds (``t = 1`` is ``duration``).
    residual_rms_pct, residual_max_pct : float, optional
        Fit residual, see below. NaN if unknown.
    scale : float
        Global rescale factor that was applied.
    degree : int, optional
        Degree of the fit (polynomial, or of the spline pieces).
    base : str, optional
        Base option of the fit.
    base_tangents : array_like, shape (n_t, 3), optional
        Base tangent directions; by default those of the first grid segment.
    short_frames : array_like of int, optional
        Indices of demonstration frames judged to end short of the tip.
    cv_scores : dict, optional
        Cross-validation scores of the settings tried, when held-out frames
        chose them (``smooth(degree="auto")`` or ``smooth(penalty="cv")``).
    name : str, optional
        Label, usually the demonstration's.
    basis : {"bspline", "legendre"}, optional
        Surface of the fit.
    knots : (int, int), optional
        Knot intervals in s and in t of a B-spline fit.
    penalty : (float, float), optional
        Penalty weights (lambda_s, lambda_t) of a B-spline fit.
    reml_scores : dict of (float, float) -> float, optional
        REML criterion of the penalty pairs tried (``smooth(penalty="auto")``).

    Attributes
    ----------
    positions : ndarray, shape (n_t, n_s, 3)
        Smoothed arm, base exactly at the origin; within a frame the points
        are evenly spaced in arc length when the motion comes from
        :func:`smooth`.
    s : ndarray, shape (n_s,)
        ``linspace(0, 1, n_s)``: normalised arc length, base (0) to tip (1).
    t : ndarray, shape (n_t,)
        ``linspace(0, 1, n_t)``: normalised time.
    duration : float
        Seconds from ``t = 0`` to ``t = 1``.
    arm_length : float
        Length of the smoothed arm at ``t = 0`` in metres: the length of the
        polyline through the ``n_s`` grid points of the first frame (the sum
        of the link lengths a link chain built on the grid will have).
    residual_rms_pct, residual_max_pct : float
        RMS and maximum 3-D distance between the input points (after moving
        their frame's base to the origin and any rescale) and the fitted
        surface at their (s, t), in percent of ``arm_length``.
    scale : float
        The global rescale factor applied to the demonstration (1.0 if none).
    degree : int or None
        Legendre: polynomial degree in s and in t. B-spline: degree of the
        spline pieces (3: cubic).
    base : str or None
        ``"free"``, ``"pinned"`` or ``"clamped"``.
    basis : str or None
        ``"bspline"`` or ``"legendre"``.
    knots : tuple of int or None
        B-spline fit: knot intervals ``(in s, in t)``.
    penalty : tuple of float or None
        B-spline fit: penalty weights ``(lambda_s, lambda_t)`` (module notes).
    base_tangents : ndarray, shape (n_t, 3)
        Unit tangent of the arm at the base, per grid time (from the fitted
        surface's derivative when the motion comes from :func:`smooth`).
    short_frames : ndarray of int
        Demonstration frames judged to have lost the tip; their points were
        given ``s`` up to their estimated fraction of the arm, not up to 1.
    cv_scores : dict or None
        The settings tried when the data chose them, each with the RMS
        distance of held-out frames' points from the surface fitted without
        them, in % of the arm length: ``degree -> score`` for
        ``smooth(degree="auto")`` (each frame keeping its best translation),
        ``(lambda_s, lambda_t) -> score`` for ``smooth(penalty="cv")`` (each
        frame's base at its first tracked point, so the score includes that
        point's noise); the lowest-scoring one was used. ``None`` otherwise.
    reml_scores : dict or None
        With ``smooth(penalty="auto")``: ``(lambda_s, lambda_t) -> V`` for
        every pair tried, V minus twice the restricted log-likelihood less
        its minimum (0 at the chosen pair; a difference of 2 is a
        likelihood ratio of e). ``None`` otherwise.
    name : str or None
        Label.
    """

    def __init__(self, positions, duration, *, residual_rms_pct=np.nan, residual_max_pct=np.nan,
                 scale=1.0, degree=None, base=None, base_tangents=None, short_frames=(),
                 cv_scores=None, name=None, basis=None, knots=None, penalty=None, reml_scores=None):
        positions = as_float_array(positions, "positions", shape=(None, None, 3)).copy()
        if positions.shape[0] < 2 or positions.shape[1] < 2:
            raise ValueError(
                f"positions must have at least 2 times and 2 points, got shape {positions.shape}")
        if np.any(positions[:, 0] != 0.0):
            raise ValueError("positions[:, 0] (the base) must be exactly at the origin in every "
                             "frame; subtract it first")
        self.positions = positions
        n_t, n_s = positions.shape[:2]
        self.s = np.linspace(0.0, 1.0, n_s)
        self.t = np.linspace(0.0, 1.0, n_t)
        self.duration = check_float(duration, "duration", positive=True)
        self.residual_rms_pct = float(residual_rms_pct)
        self.residual_max_pct = float(residual_max_pct)
        self.scale = check_float(scale, "scale", positive=True)
        self.degree = None if degree is None else check_int(degree, "degree", minimum=1)
        self.base = None if base is None else check_choice(base, "base", _BASES)
        self.basis = None if basis is None else check_choice(basis, "basis", _BASES_OF_FIT)
        self.knots = None if knots is None else _check_knots(knots)
        self.penalty = None if penalty is None else _check_penalty(penalty)
        if base_tangents is None:
            base_tangents = positions[:, 1] - positions[:, 0]
        base_tangents = as_float_array(base_tangents, "base_tangents", shape=(n_t, 3))
        norms = np.linalg.norm(base_tangents, axis=1)
        if np.any(norms == 0):
            raise ValueError("base_tangents must be non-zero vectors")
        self.base_tangents = base_tangents / norms[:, None]
        self.short_frames = np.asarray(short_frames, dtype=np.intp).reshape(-1)
        if cv_scores is not None:
            if not isinstance(cv_scores, dict):
                raise TypeError(f"cv_scores must be a dict of setting -> score or None, "
                                f"got {type(cv_scores).__name__}")
            cv_scores = {(_check_penalty(key) if isinstance(key, tuple) else
                          check_int(key, "cv_scores degree", minimum=1)): float(v)
                         for key, v in cv_scores.items()}
        self.cv_scores = cv_scores
        if reml_scores is not None:
            if not isinstance(reml_scores, dict):
                raise TypeError(f"reml_scores must be a dict of (lambda_s, lambda_t) -> score or None, "
                                f"got {type(reml_scores).__name__}")
            reml_scores = {_check_penalty(key): float(v) for key, v in reml_scores.items()}
        self.reml_scores = reml_scores
        self.name = name
        self.arm_length = float(self.lengths()[0])

    @property
    def times(self) -> np.ndarray:
        """Grid times in seconds, shape (n_t,)."""
        return self.t * self.duration

    @property
    def base_swing_deg(self) -> float:
        """Largest angle between the base tangent at any time and at t = 0, degrees."""
        first = self.base_tangents[0]
        # atan2 of sine and cosine stays accurate for tiny angles (arccos
        # of a cosine near 1 does not).
        sin = np.linalg.norm(np.cross(self.base_tangents, first), axis=1)
        return float(np.degrees(np.arctan2(sin, self.base_tangents @ first)).max())

    def lengths(self) -> np.ndarray:
        """Arc length of each frame, ndarray shape (n_t,), metres.

        The length of the polyline through the grid points, as for
        :attr:`arm_length`.
        """
        return np.linalg.norm(np.diff(self.positions, axis=1), axis=2).sum(axis=1)

    def __repr__(self) -> str:
        n_t, n_s = self.positions.shape[:2]
        fit = f"basis={self.basis!r}, " if self.basis is not None else ""
        return (f"ArmMotion(n_t={n_t}, n_s={n_s}, duration={self.duration:.4g} s, "
                f"arm_length={self.arm_length:.4g} m, {fit}base={self.base!r}, degree={self.degree}, "
                f"residual_rms_pct={self.residual_rms_pct:.3g})")


def _check_knots(knots):
    """``knots`` as (intervals in s, intervals in t), each an int >= 1."""
    if isinstance(knots, (tuple, list)):
        if len(knots) != 2:
            raise ValueError(f"knots must be 'auto', an int or a pair (in s, in t), got {show(knots)}")
        return (check_int(knots[0], "knots (in s)", minimum=1), check_int(knots[1], "knots (in t)", minimum=1))
    n = check_int(knots, "knots", minimum=1)
    return (n, n)


def _check_penalty(penalty):
    """``penalty`` as (lambda_s, lambda_t), each a float >= 0."""
    if isinstance(penalty, (tuple, list)):
        if len(penalty) != 2:
            raise ValueError(f"penalty must be 'auto', a number or a pair (lambda_s, lambda_t), "
                             f"got {show(penalty)}")
        return (check_float(penalty[0], "penalty (lambda_s)", nonnegative=True),
                check_float(penalty[1], "penalty (lambda_t)", nonnegative=True))
    lam = check_float(penalty, "penalty", nonnegative=True)
    return (lam, lam)


# ---------------------------------------------------------------------------
# Polynomial surface


def _legendre(x, deg):
    """Legendre values and derivatives on [0, 1]: ``P_a(2x - 1)``, shape (n, deg+1) each."""
    x = np.asarray(x, dtype=float)
    vals = _leg.legvander(2.0 * x - 1.0, deg)
    # Column a of dmat holds the Legendre coefficients of P_a'; chain rule: 2.
    dmat = np.zeros((deg + 1, deg + 1))
    for a in range(1, deg + 1):
        dmat[:deg, a] = _leg.legder(np.eye(deg + 1)[a])
    return vals, 2.0 * vals @ dmat


class _Surface:
    """One polynomial surface model (see the module notes) and its coefficients."""

    def __init__(self, degree, base, length_coef=None):
        self.degree = degree
        self.base = base
        # Legendre coefficients (in t) of the relative full length l(t),
        # used by "clamped" only.
        self.length_coef = length_coef
        self.coef = None  # (n_columns, 3)

    def _s_basis(self, s):
        d = self.degree
        if self.base == "free":
            return _legendre(s, d)
        power = 1 if self.base == "pinned" else 2
        vals, ders = _legendre(s, d if power == 1 else d - 1)
        sp = s[:, None] ** power
        return sp * vals, power * s[:, None] ** (power - 1) * vals + sp * ders

    def _rel_length(self, t):
        return _leg.legval(2.0 * np.asarray(t, dtype=float) - 1.0, self.length_coef)

    def design(self, s, t, derivative=False):
        """Design matrix at points (s_i, t_i), shape (n, n_columns).

        With ``derivative`` the matrix of d/ds instead.
        """
        s = np.asarray(s, dtype=float)
        phi = self._s_basis(s)[1 if derivative else 0]
        psi = _leg.legvander(2.0 * np.asarray(t, dtype=float) - 1.0, self.degree)
        cols = (phi[:, :, None] * psi[:, None, :]).reshape(s.size, -1)
        if self.base == "clamped":
            lin = self._rel_length(t) * (1.0 if derivative else s)
            cols = np.concatenate([lin[:, None], cols], axis=1)
        return cols

    def grid(self, s, t, derivative=False):
        """Surface (or d/ds) on the grid ``t x s``, shape (len(t), len(s), 3)."""
        s = np.asarray(s, dtype=float)
        t = np.asarray(t, dtype=float)
        phi = self._s_basis(s)[1 if derivative else 0]
        psi = _leg.legvander(2.0 * t - 1.0, self.degree)
        n_a = phi.shape[1]
        coef = self.coef
        extra = None
        if self.base == "clamped":
            extra, coef = coef[0], coef[1:]
        out = np.einsum("sa,tb,abc->tsc", phi, psi, coef.reshape(n_a, -1, 3))
        if extra is not None:
            lin = np.ones_like(s) if derivative else s
            out += self._rel_length(t)[:, None, None] * lin[None, :, None] * extra
        return out


def _chunks(counts, size=None):
    """Split frames into runs of whole frames of about ``size`` points: (frame slice, point slice)."""
    size = _CHUNK_POINTS if size is None else size
    ends = np.cumsum(counts)
    out, f0 = [], 0
    while f0 < len(counts):
        p0 = 0 if f0 == 0 else int(ends[f0 - 1])
        # Whole frames up to `size` points, at least one frame.
        f1 = max(f0 + 1, int(np.searchsorted(ends, p0 + size, side="right")))
        out.append((slice(f0, f1), slice(p0, int(ends[f1 - 1]))))
        f0 = f1
    return out


def _centred_design(surface, s, t, counts, offsets):
    """Design rows of whole frames, centred per frame with ``offsets``; also the frame means."""
    a = surface.design(s, t)
    if not offsets:
        return a, None
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    mean_a = np.add.reduceat(a, starts, axis=0) / counts[:, None]
    a -= np.repeat(mean_a, counts, axis=0)
    return a, mean_a


def _fit(surface, s, t, y, starts, offsets, *, values=True, chunk=None):
    """Least-squares fit of ``surface`` to points ``y`` at (s, t).

    With ``offsets``, each frame (rows ``starts[f]:starts[f+1]``) also gets
    its own translation: the base position of a frame is then estimated from
    all of its points rather than taken from the first, noisy one. The
    offsets are eliminated by centring rows and columns per frame
    (Frisch-Waugh), which leaves an ordinary least-squares problem.

    The design matrix is never formed whole (2 million points at degree 7
    would be 1 GB, and a least-squares solver copies it): the normal
    equations are accumulated over runs of whole frames of about
    ``chunk`` points, with the columns scaled to unit norm, solved through an
    SVD of the small Gram matrix (so a rank-deficient design gives the
    minimum-norm solution, as ``lstsq`` does), and refined once with the
    residual of a second pass, which restores the accuracy a QR solve would
    have (the Gram matrix squares the condition number).

    Returns the per-point model values (translation included; ``None``
    unless ``values``) and the per-frame translations, shape (n_frames, 3).
    """
    counts = np.diff(np.append(starts, len(y)))
    parts = _chunks(counts, chunk)
    n_cols = surface.design(s[:1], t[:1]).shape[1]
    mean_y = np.add.reduceat(y, starts, axis=0) / counts[:, None] if offsets else None
    mean_a = np.zeros((len(starts), n_cols)) if offsets else None

    def rows(fs, ps):
        a, m = _centred_design(surface, s[ps], t[ps], counts[fs], offsets)
        yc = y[ps] if not offsets else y[ps] - np.repeat(mean_y[fs], counts[fs], axis=0)
        if offsets:
            mean_a[fs] = m
        return a, yc

    gram = np.zeros((n_cols, n_cols))
    rhs = np.zeros((n_cols, 3))
    for fs, ps in parts:
        a, yc = rows(fs, ps)
        gram += a.T @ a
        rhs += a.T @ yc
    scale = np.sqrt(np.diag(gram))
    scale[scale == 0] = 1.0
    g = gram / np.outer(scale, scale)

    def solve(b):
        return np.linalg.lstsq(g, b / scale[:, None], rcond=None)[0] / scale[:, None]

    coef = solve(rhs)
    # One step of iterative refinement: solve for the correction from the
    # residual's projection, accumulated in a second pass.
    resid_rhs = np.zeros((n_cols, 3))
    for fs, ps in parts:
        a, yc = rows(fs, ps)
        resid_rhs += a.T @ (yc - a @ coef)
    coef = coef + solve(resid_rhs)
    surface.coef = coef
    shift = mean_y - mean_a @ coef if offsets else np.zeros((len(starts), 3))
    if not values:
        return None, shift
    return _values(surface, s, t, shift, counts, parts), shift


def _values(surface, s, t, shift, counts, parts):
    """Model values at every point, translation included, computed by runs of frames."""
    out = np.empty((len(s), 3))
    for fs, ps in parts:
        out[ps] = surface.design(s[ps], t[ps]) @ surface.coef + np.repeat(shift[fs], counts[fs], axis=0)
    return out


# ---------------------------------------------------------------------------
# Tensor-product B-spline surface

_DROP = {"free": 0, "pinned": 1, "clamped": 2}


def _knot_vector(n_intervals, degree):
    """Clamped knot vector of ``n_intervals`` equal intervals of [0, 1]."""
    inner = np.linspace(0.0, 1.0, n_intervals + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def _rows(x, knots, degree):
    """The ``degree + 1`` non-zero B-splines at each x: values (n, degree + 1) and the first index (n,)."""
    dm = BSpline.design_matrix(np.clip(np.asarray(x, dtype=float), 0.0, 1.0), knots, degree)
    dm.sort_indices()
    # scipy stores degree + 1 consecutive functions per row, zeros included.
    return dm.data.reshape(-1, degree + 1), dm.indices[:: degree + 1].copy()


def _matrix(x, knots, degree, derivative=False):
    """Every B-spline (or its derivative) at x, shape (n, n_functions)."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    if not derivative:
        return BSpline.design_matrix(x, knots, degree).toarray()
    n = len(knots) - degree - 1
    return BSpline(knots, np.eye(n), degree).derivative()(x)


def _difference_penalty(n, order):
    """``D^T D`` of differences of order ``order`` of n coefficients (zero if there are too few)."""
    if n <= order:
        return np.zeros((n, n))
    d = np.diff(np.eye(n), order, axis=0)
    return d.T @ d


class _SplineSurface:
    """One tensor B-spline surface model (see the module notes) and its coefficients.

    The free coefficients are ``[c, C]`` for "clamped" and ``C`` otherwise,
    with ``C`` of shape (nb, na, 3) in t-major order (index ``b * na + a``),
    so that the normal equations are banded with ``na (degree + 1)``
    diagonals on either side. Along s, B-spline 0 is dropped for "pinned"
    (the base at the origin), 0 and 1 for "clamped", where B-spline 1,
    scaled to unit slope at s = 0, multiplies ``l(t) c`` instead.
    """

    def __init__(self, knots, degree, base):
        self.degree = degree
        self.base = base
        self.s_knots = _knot_vector(knots[0], degree)
        self.t_knots = _knot_vector(knots[1], degree)
        self.drop = _DROP[base]
        self.c0 = int(base == "clamped")
        self.na = knots[0] + degree - self.drop   # free s-functions
        self.nb = knots[1] + degree               # t-functions
        self.p = self.c0 + self.na                # coefficients of one frame's curve
        # B_1'(0) = degree / (first interior knot); its inverse scales B_1 to unit slope.
        self.c_scale = self.s_knots[degree + 1] / degree
        self.length_coef = np.ones(self.nb)       # l(t) = 1 until set
        self.coef = None                          # (c0 + nb * na, 3)

    def s_rows(self, s):
        """Non-zero s-functions of each point: values and columns (n, degree + 1) of a frame's curve."""
        vals, first = _rows(s, self.s_knots, self.degree)
        index = first[:, None] + np.arange(self.degree + 1)
        cols = index - self.drop + self.c0
        if self.c0:
            vals = np.where(index == 1, vals * self.c_scale, vals)
        # Dropped functions (cols < 0) keep a zero value on column 0.
        return np.where(cols >= 0, vals, 0.0), np.maximum(cols, 0)

    def s_matrix(self, s, derivative=False):
        """A frame curve's functions at s, shape (len(s), p): its points are ``s_matrix @ theta``."""
        b = _matrix(s, self.s_knots, self.degree, derivative)
        out = b[:, self.drop:]
        if self.c0:
            out = np.column_stack([self.c_scale * b[:, 1], out])
        return out

    def t_matrix(self, t):
        return _matrix(t, self.t_knots, self.degree)

    def length(self, t):
        """Relative full length l(t), shape (len(t),)."""
        return self.t_matrix(t) @ self.length_coef

    def frame_coef(self, t):
        """Coefficients of the curves ``X(., t)``, shape (len(t), p, 3)."""
        t = np.asarray(t, dtype=float)
        c = self.coef[self.c0:].reshape(self.nb, self.na * 3)
        th = (self.t_matrix(t) @ c).reshape(len(t), self.na, 3)
        if self.c0:
            th = np.concatenate([(self.length(t)[:, None] * self.coef[0])[:, None, :], th], axis=1)
        return th

    def grid(self, s, t, derivative=False):
        """Surface (or d/ds) on the grid ``t x s``, shape (len(t), len(s), 3)."""
        return np.einsum("sp,tpc->tsc", self.s_matrix(np.asarray(s, dtype=float), derivative),
                         self.frame_coef(t))


class _Moments:
    """Per-frame sums of a fit (see :func:`_spline_moments`)."""

    def __init__(self, gram, cross, sq, mean_row, mean_y, counts, offsets):
        self.gram, self.cross, self.sq = gram, cross, sq
        self.mean_row, self.mean_y, self.counts, self.offsets = mean_row, mean_y, counts, offsets

    def raw(self, frames):
        """The frames' sums about the origin (the base at the first tracked point), not their means."""
        if not self.offsets:
            return self.gram[frames], self.cross[frames], self.sq[frames]
        n, m, my = self.counts[frames], self.mean_row[frames], self.mean_y[frames]
        return (self.gram[frames] + n[:, None, None] * m[:, :, None] * m[:, None, :],
                self.cross[frames] + n[:, None, None] * m[:, :, None] * my[:, None, :],
                self.sq[frames] + n * (my**2).sum(axis=1))


def _spline_moments(surface, pts, s, offsets):
    """Each frame's least-squares sums in the coefficients of its own curve.

    For frame f with design rows ``phi_i`` (``surface.s_rows``) and points
    ``y_i``: ``gram[f] = sum phi phi^T``, ``cross[f] = sum phi y^T`` and
    ``sq[f] = sum |y|^2``, taken about the frame's means when ``offsets``
    (each frame then gets its own translation, eliminated exactly). Every
    later sum, held-out error and solve starts from these, so one pass over
    the points (by runs of whole frames: memory stays bounded) serves all.

    Returns
    -------
    _Moments
        ``gram`` (F, p, p), ``cross`` (F, p, 3), ``sq`` (F,), ``mean_row``
        (F, p) and ``mean_y`` (F, 3).
    """
    n_frames, p = pts.n_frames, surface.p
    counts = pts.counts.astype(float)
    mean_y = np.add.reduceat(pts.y, pts.starts, axis=0) / counts[:, None]
    gram = np.empty((n_frames, p, p))
    cross = np.empty((n_frames, p, 3))
    sq = np.empty(n_frames)
    rowsum = np.empty((n_frames, p))
    for fs, ps in _chunks(pts.counts):
        vals, cols = surface.s_rows(s[ps])
        nf = fs.stop - fs.start
        frame = pts.frame_of[ps] - fs.start
        # Centring y first (rather than subtracting n mean^2 at the end) keeps the sums accurate.
        y = pts.y[ps] - mean_y[pts.frame_of[ps]] if offsets else pts.y[ps]
        pair = (frame[:, None, None] * p + cols[:, :, None]) * p + cols[:, None, :]
        gram[fs] = np.bincount(pair.ravel(), (vals[:, :, None] * vals[:, None, :]).ravel(),
                               minlength=nf * p * p).reshape(nf, p, p)
        one = (frame[:, None] * p + cols).ravel()
        for c in range(3):
            cross[fs, :, c] = np.bincount(one, (vals * y[:, c:c + 1]).ravel(), minlength=nf * p).reshape(nf, p)
        rowsum[fs] = np.bincount(one, vals.ravel(), minlength=nf * p).reshape(nf, p)
        sq[fs] = np.bincount(frame, (y**2).sum(axis=1), minlength=nf)
    mean_row = rowsum / counts[:, None]
    if offsets:
        gram -= counts[:, None, None] * mean_row[:, :, None] * mean_row[:, None, :]
    return _Moments(gram, cross, sq, mean_row, mean_y if offsets else np.zeros_like(mean_y), counts, offsets)


class _Normal:
    """Normal equations of a B-spline surface, kept in its banded block form.

    ``blocks[d, b]`` is the (na, na) block coupling t-function b with
    b + d (``d = 0 .. degree``, and up to 2 for the t-penalty); ``rhs`` is
    (nb, na, 3). For "clamped", the row of ``c`` is kept apart:
    ``border = (gc, g00, r0)``, shapes (nb, na), scalar, (3,).
    """

    def __init__(self, blocks, rhs, border):
        self.blocks, self.rhs, self.border = blocks, rhs, border

    def __add__(self, other):
        border = None if self.border is None else tuple(a + b for a, b in zip(self.border, other.border))
        return _Normal(self.blocks + other.blocks, self.rhs + other.rhs, border)


def _normal_equations(surface, mom, t_vals, t_first, ell, frames=None):
    """Normal equations from the frames ``frames`` (an index array; all if None).

    The design of point i of frame f is ``phi_i (x) b_f`` (Kronecker product
    of its s-row and the frame's t-row), so the Gram matrix is
    ``sum_f (b_f b_f^T) (x) gram_f``: a frame touches the (degree + 1)^2
    blocks of its non-zero t-functions only. Frames are in time order, so
    frames with the same first t-function are consecutive and are summed
    together (``reduceat``).
    """
    k1 = surface.degree + 1
    na, nb, c0 = surface.na, surface.nb, surface.c0
    sel = slice(None) if frames is None else frames
    gram, cross = mom.gram[sel], mom.cross[sel]
    tv, tf = t_vals[sel], t_first[sel]
    blocks = np.zeros((max(k1, _PENALTY_ORDER[1] + 1), nb, na, na))
    rhs = np.zeros((nb, na, 3))
    border = None
    if len(tf):
        starts = np.flatnonzero(np.r_[True, tf[1:] != tf[:-1]])
        first = tf[starts]
        g = gram[:, c0:, c0:]
        r = cross[:, c0:]
        for u in range(k1):
            rhs[first + u] += np.add.reduceat(tv[:, u, None, None] * r, starts, axis=0)
            for v in range(u, k1):
                blocks[v - u, first + u] += np.add.reduceat((tv[:, u] * tv[:, v])[:, None, None] * g,
                                                            starts, axis=0)
    if c0:
        border = _border(surface, mom, t_vals, t_first, ell, frames)
    return _Normal(blocks, rhs, border)


def _border(surface, mom, t_vals, t_first, ell, frames=None):
    """The row of ``c`` ("clamped"): its couplings (nb, na), its diagonal and its right-hand side (3,).

    Apart from the rest because it depends on l(t), which the t-penalty changes.
    """
    sel = slice(None) if frames is None else frames
    gram, cross = mom.gram[sel], mom.cross[sel]
    tv, tf, ell = t_vals[sel], t_first[sel], ell[sel]
    gc = np.zeros((surface.nb, surface.na))
    if len(tf):
        starts = np.flatnonzero(np.r_[True, tf[1:] != tf[:-1]])
        for u in range(surface.degree + 1):
            gc[tf[starts] + u] += np.add.reduceat((ell * tv[:, u])[:, None] * gram[:, 0, 1:], starts, axis=0)
    return gc, float((ell**2 * gram[:, 0, 0]).sum()), (ell[:, None] * cross[:, 0]).sum(axis=0)


@lru_cache(maxsize=16)
def _band_index(na, nb, n_blocks):
    """Where each block entry goes in LAPACK's upper banded storage: (u, [(rows, columns, mask)] per d)."""
    u = n_blocks * na - 1
    out = []
    for d in range(n_blocks):
        b = np.arange(nb - d)[:, None, None]
        a = np.arange(na)[None, :, None]
        a2 = np.arange(na)[None, None, :]
        i = b * na + a
        j = (b + d) * na + a2
        keep = np.broadcast_to(j >= i, (nb - d, na, na))
        i, j = np.broadcast_to(i, keep.shape)[keep], np.broadcast_to(j, keep.shape)[keep]
        out.append((u + i - j, j, keep))
    return u, out


def _solve_spline(surface, eqs, penalty, scale, logdet=False):
    """Coefficients from the normal equations plus the penalty, by a banded Cholesky factorisation.

    For "clamped", ``c`` is eliminated first (a bordered system): with A
    the banded part, ``A [x w] = [r gc]``, then
    ``c = (r0 - gc.x) / (g00 - gc.w)`` and the coefficients are
    ``x - w c``. Returns the coefficients, shape (c0 + nb * na, 3), and
    with ``logdet`` also the log-determinant of the whole penalised matrix
    (that of A plus the log of the Schur complement ``g00 - gc.w``).
    """
    na, nb = surface.na, surface.nb
    lam_s, lam_t = penalty
    blocks = eqs.blocks.copy()
    if lam_s:
        blocks[0] += lam_s * scale * _difference_penalty(na, _PENALTY_ORDER[0])
    if lam_t:
        dt = _difference_penalty(nb, _PENALTY_ORDER[1])
        eye = np.eye(na)
        for d in range(min(_PENALTY_ORDER[1] + 1, nb)):
            blocks[d, : nb - d] += lam_t * scale * np.diagonal(dt, d)[:, None, None] * eye
    u, where = _band_index(na, nb, blocks.shape[0])
    ab = np.zeros((u + 1, nb * na))
    for d, (rows, cols, keep) in enumerate(where):
        ab[rows, cols] = blocks[d, : nb - d][keep]
    rhs = eqs.rhs.reshape(nb * na, 3)
    if surface.c0:
        gc, g00, r0 = eqs.border
        gc = gc.reshape(-1)
        rhs = np.column_stack([rhs, gc])
    ridge = _RIDGE * scale
    for _ in range(3):
        ab[u] += ridge
        try:
            factor = cholesky_banded(ab, lower=False)
            break
        except LinAlgError:
            # Rounding made the matrix of a coefficient that nothing reaches
            # slightly negative: a larger ridge settles it.
            ridge *= 1e4
    else:
        raise ValueError("the smoothing surface is singular; use fewer knots or a larger penalty")
    sol = cho_solve_banded((factor, False), rhs)
    # (Upper banded storage: the diagonal of the factor is its last row.)
    log_det = 2.0 * float(np.log(factor[u]).sum()) if logdet else None
    if surface.c0:
        x, w = sol[:, :3], sol[:, 3]
        schur = g00 - gc @ w
        c = (r0 - gc @ x) / schur
        sol = np.vstack([c, x - w[:, None] * c])
        if logdet:
            log_det += float(np.log(schur))
    return (sol, log_det) if logdet else sol


def _frame_thetas(surface, coef, t_vals, t_first, ell):
    """Curve coefficients of the frames from their t-rows, shape (F, p, 3)."""
    c = coef[surface.c0:].reshape(surface.nb, surface.na, 3)
    idx = t_first[:, None] + np.arange(surface.degree + 1)
    th = np.einsum("fu,fuac->fac", t_vals, c[idx])
    if surface.c0:
        th = np.concatenate([(ell[:, None] * coef[0])[:, None, :], th], axis=1)
    return th


def _held_out_sse(mom, th, frames):
    """Sum of squared distances of the frames' points from curves th, each frame's base at its first point."""
    g, r, q = mom.raw(frames)
    return float(np.einsum("fpc,fpq,fqc->", th, g, th) - 2.0 * np.einsum("fpc,fpc->", th, r) + q.sum())


def _length_coef(surface, t_frame, full, lam_t):
    """Coefficients of l(t): the relative full lengths fitted in the t-basis with penalty lam_t."""
    b = surface.t_matrix(t_frame)
    g = b.T @ b
    scale = float(np.mean(np.diag(g)))
    a = g + lam_t * scale * _difference_penalty(surface.nb, _PENALTY_ORDER[1]) + _RIDGE * scale * np.eye(surface.nb)
    return np.linalg.solve(a, b.T @ (full / np.mean(full)))


def _gram_scale(eqs):
    """Mean diagonal of the data's Gram matrix (the penalty's unit)."""
    diag = np.diagonal(eqs.blocks[0], axis1=1, axis2=2)
    return float(diag.mean()) or 1.0


class _SplineFit:
    """A B-spline surface fitted at fixed s: what the passes and the CV need."""

    def __init__(self, surface, pts, s, full, penalty, offsets):
        surface.length_coef = _length_coef(surface, pts.t_frame, full, penalty[1])
        self.mom = _spline_moments(surface, pts, s, offsets)
        self.n_points = len(s)
        self.t_vals, self.t_first = _rows(pts.t_frame, surface.t_knots, surface.degree)
        self.ell = surface.length(pts.t_frame)
        self.eqs = _normal_equations(surface, self.mom, self.t_vals, self.t_first, self.ell)
        self.scale = _gram_scale(self.eqs)
        surface.coef = _solve_spline(surface, self.eqs, penalty, self.scale)
        self.theta = _frame_thetas(surface, surface.coef, self.t_vals, self.t_first, self.ell)
        self.shift = (self.mom.mean_y - np.einsum("fp,fpc->fc", self.mom.mean_row, self.theta)
                      if offsets else np.zeros((pts.n_frames, 3)))


def _spline_values(surface, pts, s, theta, shift):
    """Fitted points (translation included) at every point's s, by runs of frames."""
    out = np.empty((len(s), 3))
    for _, ps in _chunks(pts.counts):
        vals, cols = surface.s_rows(s[ps])
        frame = pts.frame_of[ps]
        out[ps] = np.einsum("nk,nkc->nc", vals, theta[frame[:, None], cols]) + shift[frame]
    return out


# ---------------------------------------------------------------------------
# Arc length


def _chord_arc(points):
    """Initial arc length of one frame: chords of a moving average.

    Chords of raw noisy points overestimate the length (every noise step adds
    length) and scatter it along the arm; averaging each point with up to 2
    neighbours on either side first removes most of that. The window shrinks symmetrically towards the ends,
    so points evenly spaced on a line are left exactly where they are. The
    passes that follow refine this estimate.
    """
    n = len(points)
    half = np.minimum(np.minimum(np.arange(n), np.arange(n)[::-1]), 2)
    csum = np.concatenate([np.zeros((1, 3)), np.cumsum(points, axis=0)])
    idx = np.arange(n)
    avg = (csum[idx + half + 1] - csum[idx - half]) / (2 * half + 1)[:, None]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(avg, axis=0), axis=1))])


def _project_arc(curves, arcs, points):
    """Arc length of each point's closest point on a dense polyline.

    Parameters
    ----------
    curves : ndarray, shape (n_frames, K, 3)
        Dense polyline of each frame's fitted arm.
    arcs : ndarray, shape (n_frames, K)
        Cumulative length along each polyline.
    points : ndarray, shape (n_frames, n, 3)
        Points of each frame (padding rows are harmless).

    Returns
    -------
    ndarray, shape (n_frames, n)
    """
    seg = np.diff(curves, axis=1)                                   # (F, K-1, 3)
    seg_len2 = np.maximum(np.einsum("fkc,fkc->fk", seg, seg), 1e-300)
    out = np.empty(points.shape[:2])
    # Chunks of frames keep the (frames, points, nodes) distance array small.
    chunk = max(1, 4_000_000 // (points.shape[1] * curves.shape[1]))
    for lo in range(0, len(points), chunk):
        sl = slice(lo, lo + chunk)
        c, p, sg, l2, a = curves[sl], points[sl], seg[sl], seg_len2[sl], arcs[sl]
        d2 = (np.einsum("fnc,fnc->fn", p, p)[:, :, None] + np.einsum("fkc,fkc->fk", c, c)[:, None]
              - 2.0 * p @ c.transpose(0, 2, 1))
        nearest = np.argmin(d2, axis=2)
        rows = np.arange(len(p))[:, None]
        best = np.full(p.shape[:2], np.inf)
        res = np.empty(p.shape[:2])
        # The closest point lies on one of the two segments next to the nearest node.
        for k in (nearest - 1, nearest):
            k = np.clip(k, 0, sg.shape[1] - 1)
            d = p - c[rows, k]
            u = np.clip(np.einsum("fnc,fnc->fn", d, sg[rows, k]) / l2[rows, k], 0.0, 1.0)
            dist = ((d - u[..., None] * sg[rows, k]) ** 2).sum(-1)
            take = dist < best
            best[take] = dist[take]
            along = a[rows, k] + u * (a[rows, k + 1] - a[rows, k])
            res[take] = along[take]
        out[sl] = res
    return out


def _tracked_length(points):
    """Length of one frame's tracked points (base to last point), for judging whether it lost the tip.

    The chords of a moving average (:func:`_chord_arc`). A frame of more
    than ``2 _DECISION_POINTS`` points is first reduced to
    ``_DECISION_POINTS`` means of consecutive runs of points: where the
    points are much closer together than the tracking noise (1,000 points
    on a 0.2 m arm with 1 mm noise), the chords measure the noise, and
    their sum varies with the point count by more than a lost tip.
    """
    n = len(points)
    if n > 2 * _DECISION_POINTS:
        edges = np.linspace(0, n, _DECISION_POINTS + 1).round().astype(int)
        points = np.add.reduceat(points, edges[:-1], axis=0) / np.diff(edges)[:, None]
    return float(_chord_arc(points)[-1])


def _short_frames(t, lengths):
    """Frames that lost their tip, judged once from their measured lengths.

    The trend is a local quadratic regression of the lengths over time
    (tricube weights over the nearest frames), which follows any smooth
    length profile up to the first and last frame. Frames more than
    ``_TREND_SIGMAS`` robust standard deviations below it are left out of
    it and it is refitted, until nothing changes; then a frame more than
    ``_SHORT_SIGMAS`` below it (and at least ``_SHORT_MIN`` of the median
    length) is short. The test is one-sided: a tracker loses points, it
    does not invent them. The robust standard deviation is 1.4826 times the
    median absolute deviation of all the residuals.

    Parameters
    ----------
    t : ndarray, shape (n_frames,)
    lengths : ndarray, shape (n_frames,)
        Length of each frame's tracked points (base to last point).

    Returns
    -------
    ndarray of bool, shape (n_frames,)
    """
    n = len(t)
    floor = _SHORT_MIN * np.median(lengths)

    def residuals(out):
        resid = lengths - _local_quadratic(t, lengths, ~out)
        return resid, 1.4826 * np.median(np.abs(resid - np.median(resid)))

    out = np.zeros(n, dtype=bool)
    for _ in range(20):
        resid, sigma = residuals(out)
        new = resid < -max(_TREND_SIGMAS * sigma, floor)
        # Stop when stable, and never leave most frames out: then the trend
        # itself is what is in doubt.
        if np.array_equal(new, out) or new.sum() > n // 2:
            break
        out = new
    else:  # twenty rounds without settling: the residuals of the last set
        resid, sigma = residuals(out)
    short = resid < -max(_SHORT_SIGMAS * sigma, floor)
    return short if short.sum() <= n // 2 else np.zeros(n, dtype=bool)


def _full_lengths(t, lengths, short):
    """Full arm length of each frame: its own, or for a short frame the trend of the others.

    A short frame's full length is never below its own measured length
    (the trend is a local quadratic of the other frames' lengths, which
    near a run of short frames at the start or end extrapolates).
    """
    if not short.any():
        return lengths
    trend = _local_quadratic(t, lengths, ~short)
    return np.where(short, np.maximum(trend, lengths), lengths)


def _reproject(pts, curves, shift):
    """Each point's arc length along its frame's fitted curve (curves (F, K, 3)), base anchored at 0."""
    steps = np.linalg.norm(np.diff(curves, axis=1), axis=2)
    dense_arc = np.concatenate([np.zeros((pts.n_frames, 1)), np.cumsum(steps, axis=1)], axis=1)
    padded = np.zeros((pts.n_frames, pts.counts.max(), 3))
    padded[pts.frame_of, pts.index] = pts.y - shift[pts.frame_of]
    arc = _project_arc(curves, dense_arc, padded)
    # Arc length is measured from the first tracked point (the base by
    # definition). Without this anchor a frame could slide along itself
    # (translation plus a shift of all its s), and repeated passes drift.
    arc -= arc[:, :1]
    return arc[pts.frame_of, pts.index]


def _arc_length_grid(curves, t_grid, n_s):
    """Each frame of a fitted surface resampled at ``n_s`` points evenly spaced in arc length.

    Parameters
    ----------
    curves : callable
        ``curves(t)`` -> the fitted frames at times t on a dense s-grid,
        shape (len(t), _GRID_DENSE, 3).
    t_grid : ndarray, shape (n_t,)
    n_s : int

    Returns
    -------
    ndarray, shape (n_t, n_s, 3)
        Point j of frame i at arc length ``j / (n_s - 1)`` of the dense
        polyline's length (linear interpolation between its nodes).
    """
    s_grid = np.linspace(0.0, 1.0, n_s)
    out = np.empty((len(t_grid), n_s, 3))
    chunk = max(1, 2_000_000 // (3 * _GRID_DENSE))   # bounded memory for long grids
    for lo in range(0, len(t_grid), chunk):
        cur = curves(t_grid[lo:lo + chunk])
        arc = np.concatenate([np.zeros((len(cur), 1)),
                              np.cumsum(np.linalg.norm(np.diff(cur, axis=1), axis=2), axis=1)], axis=1)
        frac = arc / np.maximum(arc[:, -1:], 1e-300)
        for i in range(len(cur)):
            for c in range(3):
                out[lo + i, :, c] = np.interp(s_grid, frac[i], cur[i, :, c])
    return out


def _local_quadratic(t, y, use):
    """Local quadratic fit of ``y(t)`` at every ``t``, from the frames ``use``.

    Each fit uses the ``k`` nearest usable frames (about 15 % of them, at
    least 7) with tricube weights over 1.5 times the distance to the k-th,
    so that a run of a few bad frames cannot pull it. Rows of frames are
    done in blocks (memory stays at a block times the frame count), and
    each fit's weighted moments are sums of powers of the time offsets.
    """
    m = int(use.sum())
    k = min(m, max(7, round(0.15 * m)))
    order = min(2, k - 1)
    out = np.empty(len(t))
    block = max(1, 2_000_000 // max(len(t), 1))
    for lo in range(0, len(t), block):
        ti = t[lo:lo + block]
        d = np.where(use[None, :], np.abs(t[None, :] - ti[:, None]), np.inf)
        reach = 1.5 * np.partition(d, k - 1, axis=1)[:, k - 1]
        reach = np.where(reach > 0, reach, 1.0)
        u = d / reach[:, None]
        w = np.where(u < 1.0, (1.0 - np.minimum(u, 1.0) ** 3) ** 3, 0.0)
        x = (t[None, :] - ti[:, None]) / reach[:, None]       # centred on each frame
        xp = [w]
        for _ in range(2 * order):
            xp.append(xp[-1] * x)
        sums = np.stack([p.sum(axis=1) for p in xp], axis=1)  # (block, 2 order + 1)
        idx = np.arange(order + 1)
        lhs = sums[:, idx[:, None] + idx[None, :]]
        rhs = np.stack([xp[a] @ y for a in range(order + 1)], axis=1)
        out[lo:lo + block] = np.linalg.solve(lhs, rhs[:, :, None])[:, 0, 0]
    return out


# ---------------------------------------------------------------------------


def smooth(demo, n_s: int = SMOOTHING["n_s"], n_t: int = SMOOTHING["n_t"], degree=SMOOTHING["degree"], *,
           basis: str = SMOOTHING["basis"], knots=SMOOTHING["knots"], penalty=SMOOTHING["penalty"],
           arm_length=None, base: str = SMOOTHING["base"]) -> ArmMotion:
    """Smooth a demonstration and resample it on a regular (s, t) grid.

    Steps:

    1. Move each frame's base to the origin (for "pinned" and "clamped" the
       base position of a frame is refined jointly with the fit, see below).
    2. Judge once, from the tracked points, which frames lost the tip: a
       frame markedly shorter than a robust trend of the frame lengths over
       time (module notes). Give every point ``s`` = arc length from the
       base / full arm length of its frame (for a short frame, the trend's
       length, so its last point gets ``s < 1`` instead of being stretched
       to 1), and ``t = (time - t0) / (t_end - t0)``.
    3. Fit each coordinate with a surface in (s, t) (least squares; a
       penalised one for B-splines), see the module notes for the
       ``basis`` and ``base`` options.
    4. Re-parameterise: each point's arc length is re-measured at its
       closest point on the fitted arm of its frame (which removes the
       tracking noise along the arm and the length bias of noisy chords),
       and steps 3-4 are repeated a few times.
    5. Evaluate each frame ``t = linspace(0, 1, n_t)[i]`` of the surface on
       a dense polyline and resample it at ``n_s`` points evenly spaced in
       arc length; optionally rescale the whole motion.

    For "pinned" and "clamped" every frame also gets a free translation in
    the least squares (eliminated exactly, so it costs nothing): the base is
    placed where the whole frame says it is, so tracking noise on the first
    point does not shift the frame. "free" keeps the measured first point and
    then subtracts the fitted base point of each frame.

    Parameters
    ----------
    demo : Demonstration
        Points along the arm over time.
    n_s : int
        Number of grid points along the arm (>= 3).
    n_t : int
        Number of grid times (>= 3).
    degree : int, "auto" or None
        ``basis="bspline"``: degree of the spline pieces (None: 3, cubic).
        ``basis="legendre"``: polynomial degree in s and in t (None: 7), or
        "auto" to choose it by cross-validation on held-out frames: the
        degrees 3, 4, ... are tried upwards until two in a row do not
        improve on the best, after pilot passes at degree 11 that fix the
        points' s; the chosen degree and every score are kept in
        :attr:`ArmMotion.degree` and :attr:`ArmMotion.cv_scores`, and the
        result is exactly ``smooth(demo, basis="legendre", degree=chosen)``.
        Either way it must be below the number of frames and below the
        fewest points in a frame.
    basis : {"bspline", "legendre"}
        The surface: a tensor-product B-spline with a roughness penalty, or
        one Legendre polynomial surface (module notes).
    knots : "auto", int or (int, int)
        ``basis="bspline"`` only: the number of knot intervals along s and
        along t (one int: the same for both). "auto": one interval per 4
        points of the frame with the fewest (at most 24) and one per 2.5
        frames (at most 40), at least 1.
    penalty : "auto", "cv", float or (float, float)
        ``basis="bspline"`` only: the penalty weights ``(lambda_s,
        lambda_t)`` on second differences of the coefficients along s and
        along t, relative to the mean diagonal of the data's Gram matrix
        (one float: the same for both; 0 is plain least squares). "auto"
        chooses them by restricted maximum likelihood (REML: the penalty as
        a Gaussian prior on the coefficients, the noise variance profiled
        out), "cv" by cross-validation on held-out frames (every fifth frame
        held out in turn, judged with its base at its first tracked point).
        Both walk a grid of powers of 10 (10^-8 to 10^2), by whole decades
        and then by half decades, from ``(1e-2, 1e-2)``, after pilot passes at that penalty that
        fix the points' s; the chosen pair is kept in
        :attr:`ArmMotion.penalty` and every pair tried in
        :attr:`ArmMotion.reml_scores` or :attr:`ArmMotion.cv_scores`, and
        the result is exactly ``smooth(demo, penalty=chosen)``. A recording
        of more than 200,000 points is judged on every m-th frame (m the
        smallest that brings it under that).
    arm_length : float, optional
        Rescale the whole motion (about the base) so that the smoothed arm's
        length at t = 0 is ``arm_length`` metres, e.g. to a robot's size.
    base : {"clamped", "pinned", "free"}
        How the surface treats the base, see the module notes. "clamped"
        fixes the direction of the base tangent; use "pinned" if the base of
        the recorded arm turns during the motion (its residual is then
        clearly lower than "clamped"'s).

    Returns
    -------
    ArmMotion
        ``positions`` of shape (n_t, n_s, 3), each frame's points evenly
        spaced in arc length, the base exactly at the origin.

    Raises
    ------
    TypeError
        ``demo`` is not a :class:`~octoskill.Demonstration`, or an argument
        has the wrong type.
    ValueError
        An argument is out of range, a setting does not apply to the chosen
        ``basis``, or a frame has zero length.

    Notes
    -----
    The defaults across the shipped families (``python
    benches/smoothing_family.py``; each member smoothed onto 50 points x
    its 100 frames; median / worst member, % of the arm length; "vs twin":
    RMS distance of the grid from the noise-free twin's points at the same
    normalised arc length, a clean member being its own twin; link angle:
    the largest rotation between consecutive links of
    :func:`~octoskill.decompose`, radians; dL: the largest
    ``max(dL) / min(dL) - 1`` within a frame; CPU seconds per call):

    ============================= ============ ============ ============ ======== ===========
    members                       residual     vs twin      link angle   dL       CPU s
    ============================= ============ ============ ============ ======== ===========
    datasets.reaches()            0.02 / 0.14  0.03 / 0.35  0.30 / 0.71  0 / 2 %  0.35 / 0.41
    reaches(tracked=True)         0.46 / 0.72  0.23 / 0.48  0.35 / 0.75  1 / 3 %  0.32 / 0.37
    target_family()               0.01 / 0.02  0.01 / 0.04  0.22 / 0.25  0 / 0 %  0.28 / 0.30
    target_family(tracked=True)   0.57 / 0.68  0.25 / 0.39  0.33 / 0.45  1 / 2 %  0.29 / 0.33
    synthetic_reach, seeds 0-4    0.70 / 0.72  0.23 / 0.26  0.19 / 0.24  0 / 0 %  0.29 / 0.30
    ============================= ============ ============ ============ ======== ===========

    No clean frame is judged short and no dropped tip is missed (one false
    alarm in the 16 tracked reaches). One Legendre surface of degree 7, as
    before (evaluated at equal steps of s, short frames re-judged in every
    pass), left 2.44 / 3.85 % against the clean reaches' own points and
    2.47 / 3.47 % against the tracked reaches' twins, link angles up to
    2.9 rad, links up to 700 times longer than others in the same frame,
    and 8 / 32 of 100 clean frames judged short (synthetic reaches: 0.73 /
    0.74 % residual, 0.28 / 0.30 % against the twin). ``penalty="cv"``
    gives 0.23 / 0.56 % on the tracked reaches and 0.28 / 0.32 % on the
    synthetic ones. "clamped" and "pinned" fit equally well (residual
    0.70 % on ``synthetic_reach(0)``), but the "pinned" base tangent, set
    by the first knot interval's few points, swings with the noise; hence
    "clamped".
    """
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo must be a Demonstration, got {type(demo).__name__}")
    n_s = check_int(n_s, "n_s", minimum=3)
    n_t = check_int(n_t, "n_t", minimum=3)
    basis = check_choice(basis, "basis", _BASES_OF_FIT)
    if degree is None:
        degree = 3 if basis == "bspline" else 7
    elif isinstance(degree, str):
        if degree != "auto":
            raise TypeError(f"degree must be a positive integer, 'auto' or None, got {degree!r}")
        if basis == "bspline":
            raise ValueError("degree='auto' chooses the degree of a Legendre surface (basis='legendre'); "
                             "a B-spline surface's smoothness is chosen by penalty='auto'")
    else:
        degree = check_int(degree, "degree", minimum=1)
    for name, value, words in (("knots", knots, ("auto",)), ("penalty", penalty, ("auto", "cv"))):
        if basis == "legendre" and not (isinstance(value, str) and value == "auto"):
            raise ValueError(f"{name} applies to basis='bspline' only, got {name}={show(value)} "
                             f"with basis='legendre'")
        if isinstance(value, str) and value not in words:
            raise ValueError(f"{name} must be {' or '.join(map(repr, words))}, a number or a pair of them, "
                             f"got {value!r}")
    if not isinstance(knots, str):
        knots = _check_knots(knots)
    if not isinstance(penalty, str):
        penalty = _check_penalty(penalty)
    base = check_choice(base, "base", _BASES)
    if arm_length is not None:
        arm_length = check_float(arm_length, "arm_length", positive=True)
    if degree != "auto" and degree >= demo.n_frames:
        raise ValueError(
            f"degree must be below the number of frames ({demo.n_frames}), got {degree}")
    spans = [float(np.linalg.norm(np.diff(f, axis=0), axis=1).sum()) for f in demo.frames]
    if min(spans) <= 1e-12 * max(max(spans), 1e-300):
        raise ValueError(f"demo: frame {int(np.argmin(spans))} has zero length (all its points coincide)")
    fewest = int(demo.n_points.min())
    # (degree="auto" tries only the degrees the data allows: below the fewest
    # points and below the frames left when a fold is held out.)
    if degree != "auto" and degree >= fewest:
        raise ValueError(
            f"degree must be below the fewest points in a frame ({fewest}), got {degree}")
    if basis == "bspline":
        if knots == "auto":
            knots = (int(np.clip(round(fewest / _POINTS_PER_KNOT), 1, _MAX_S_KNOTS)),
                     int(np.clip(round(demo.n_frames / _FRAMES_PER_KNOT), 1, _MAX_T_KNOTS)))
        if knots[0] + degree - _DROP[base] < 1:
            raise ValueError(f"knots: {knots[0]} interval(s) along s leave no free B-spline of degree "
                             f"{degree} with base={base!r}; use more")

    # The least-squares problems here are small (about 10^4 x 64). A second
    # BLAS thread buys nothing, and on two cores with anything else running
    # it made each lstsq some 50 times slower (1 s instead of 18 ms).
    with threadpool_limits(limits=1, user_api="blas"):
        if basis == "bspline":
            return _smooth_spline(demo, n_s, n_t, degree, knots, penalty, arm_length, base)
        return _smooth(demo, n_s, n_t, degree, arm_length, base)


class _Points:
    """The demonstration's points as flat arrays, base of each frame at the origin.

    Also the frames judged short, once, from the tracked points' own lengths.
    """

    def __init__(self, demo):
        frames = [f - f[0] for f in demo.frames]
        self.y = np.concatenate(frames)
        self.counts = demo.n_points
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
        self.frame_of = np.repeat(np.arange(demo.n_frames), self.counts)
        self.index = np.arange(len(self.y)) - self.starts[self.frame_of]
        self.t_frame = (demo.times - demo.times[0]) / demo.duration
        self.t = self.t_frame[self.frame_of]
        self.chord_arc = np.concatenate([_chord_arc(f) for f in frames])
        self.n_frames = demo.n_frames
        self.short = _short_frames(self.t_frame, np.array([_tracked_length(f) for f in frames]))

    def lengths(self, arc):
        """Length of each frame: the largest arc length of its points, shape (n_frames,).

        That of the last point, unless a poor fit curls back near the tip and
        the last point projects onto an earlier part of it: its largest then
        keeps every point's s at most 1 (with the last point's, a frame of a
        degree-7 surface of sim-09 shrank to 0.055 m and the passes diverged).
        """
        return np.maximum.reduceat(arc, self.starts)


def _passes(pts, degree, base, values=True):
    """Fit, re-parameterise, fit again (steps 2-4 of :func:`smooth`), Legendre surface.

    Returns the surface, every point's s, the model values at the points
    (``None`` unless ``values``) and the full length of every frame.
    """
    offsets = base != "free"
    arc = pts.chord_arc
    s_dense = np.linspace(0.0, 1.0, _DENSE)
    for k in range(_PASSES + 1):
        full = _full_lengths(pts.t_frame, pts.lengths(arc), pts.short)
        s = arc / full[pts.frame_of]
        surface = _surface(degree, base, pts.t_frame, full)
        last = k == _PASSES
        model, shift = _fit(surface, s, pts.t, pts.y, pts.starts, offsets, values=last and values)
        if last:
            break
        arc = _reproject(pts, surface.grid(s_dense, pts.t_frame), shift)
    return surface, s, model, full


def _spline_passes(pts, knots, degree, base, penalty, values=True):
    """Steps 2-4 of :func:`smooth` with a B-spline surface.

    Returns the surface, every point's s, the model values at the points
    (``None`` unless ``values``), the full length of every frame and the
    last fit (:class:`_SplineFit`).
    """
    offsets = base != "free"
    arc = pts.chord_arc
    surface = _SplineSurface(knots, degree, base)
    phi_dense = surface.s_matrix(np.linspace(0.0, 1.0, _DENSE))
    for k in range(_PASSES + 1):
        full = _full_lengths(pts.t_frame, pts.lengths(arc), pts.short)
        s = arc / full[pts.frame_of]
        fit = _SplineFit(surface, pts, s, full, penalty, offsets)
        if k == _PASSES:
            break
        arc = _reproject(pts, np.einsum("dp,fpc->fdc", phi_dense, fit.theta), fit.shift)
    model = _spline_values(surface, pts, s, fit.theta, fit.shift) if values else None
    return surface, s, model, full, fit


def _surface(degree, base, t_frame, full):
    # l(t) for "clamped": a polynomial of the surface's own degree in t.
    # It must be smooth: a trend that follows the frame-to-frame scatter
    # of the measured lengths feeds that scatter back into the fit (the
    # base tangent came out 2-4 deg off instead of 0.1-0.5 deg).
    length_coef = _leg.legfit(2.0 * t_frame - 1.0, full, degree)
    return _Surface(degree, base, length_coef / length_coef[0])


def _cv_scores(pts, s, full, base, degrees, folds, max_points):
    """Held-out-frame error of each degree, RMS % of the median full length.

    Frames go to ``folds`` folds in turn (frame i to fold i mod folds), so
    that every fold spans the motion; the surface of each degree is fitted
    to the other folds' frames and judged on the held-out ones, each
    held-out frame keeping its own best translation (its base position is a
    nuisance parameter, as in the fit). Each degree costs one pass over the
    points: per fold, the centred normal equations and sum of squares are
    accumulated, and a held-out fold's residual is got from its own sums.
    Recordings of more than ``max_points`` points are judged on every m-th
    frame (m the smallest that brings them under it; :func:`_smooth` has
    already thinned a large recording so).

    Returns a dict ``degree -> score``. Degrees are tried upwards and the
    search stops once two degrees in a row have not improved the best score.
    """
    offsets = base != "free"
    use = np.arange(pts.n_frames)
    step = 1
    while pts.counts[use].sum() > max_points and len(use) >= 2 * 3 * folds:
        step += 1
        use = np.arange(0, pts.n_frames, step)
    fold_of_frame = np.full(pts.n_frames, -1)
    fold_of_frame[use] = np.arange(len(use)) % folds
    rows = np.repeat(fold_of_frame, pts.counts)
    scores, best, worse = {}, np.inf, 0
    for d in degrees:
        surface = _surface(d, base, pts.t_frame, full)
        n_cols = surface.design(s[:1], pts.t[:1]).shape[1]
        gram = np.zeros((folds, n_cols, n_cols))
        rhs = np.zeros((folds, n_cols, 3))
        yy = np.zeros(folds)
        npts = np.zeros(folds)
        for f in range(folds):
            pick = rows == f
            frames = np.flatnonzero(fold_of_frame == f)
            counts = pts.counts[frames]
            ss, tt, y = s[pick], pts.t[pick], pts.y[pick]
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            for fs, ps in _chunks(counts):
                a, _ = _centred_design(surface, ss[ps], tt[ps], counts[fs], offsets)
                yc = y[ps]
                if offsets:
                    st = starts[fs] - starts[fs][0]
                    yc = yc - np.repeat(np.add.reduceat(yc, st, axis=0) / counts[fs][:, None],
                                        counts[fs], axis=0)
                gram[f] += a.T @ a
                rhs[f] += a.T @ yc
                yy[f] += float((yc**2).sum())
            npts[f] = pick.sum()
        sse = 0.0
        for f in range(folds):
            g, b = gram.sum(0) - gram[f], rhs.sum(0) - rhs[f]
            scale = np.sqrt(np.diag(g))
            scale[scale == 0] = 1.0
            coef = np.linalg.lstsq(g / np.outer(scale, scale), b / scale[:, None], rcond=None)[0]
            coef /= scale[:, None]
            sse += max(yy[f] - 2.0 * float((coef * rhs[f]).sum()) + float((coef * (gram[f] @ coef)).sum()),
                       0.0)
        scores[d] = 100.0 * np.sqrt(sse / npts.sum()) / float(np.median(full))
        if scores[d] < best:
            best, worse = scores[d], 0
        else:
            worse += 1
            if worse == 2:
                break
    return scores


def _penalty_scores(surface, pts, full, fit, folds, start):
    """Held-out-frame error of penalty pairs, RMS % of the median full length.

    Frames go to ``folds`` folds in turn (frame i to fold i mod folds), so
    that every fold spans the motion. The per-frame sums of ``fit`` (at the
    points' s from the pilot passes) give each fold's normal equations
    once; a penalty pair then costs one banded solve per fold, and a
    held-out fold's error comes from its own sums. A held-out frame is
    judged with its base at its first tracked point, not with the
    translation that fits it best: that translation would absorb exactly
    the error a too smooth surface makes (the frame's shape is then wrong
    near the base and the rest of it displaced), which the fit's own
    per-frame translations hide too. On ``synthetic_reach(0)`` the best
    translation made the CV choose lambda_t = 10, 0.51 % RMS from the
    noise-free arm instead of 0.25 %. The first point's noise adds the same
    amount to every pair's score. The t-penalty also smooths l(t), so the
    row of ``c`` is rebuilt for each lambda_t.

    The pairs are those :func:`_walk` visits from ``start``. Returns a dict
    ``(lambda_s, lambda_t) -> score``.
    """
    fold_of = np.arange(pts.n_frames) % folds
    members = [np.flatnonzero(fold_of == f) for f in range(folds)]
    parts = [_normal_equations(surface, fit.mom, fit.t_vals, fit.t_first, fit.ell, m) for m in members]
    total = parts[0]
    for p in parts[1:]:
        total = total + p
    n_points = fit.n_points
    median = float(np.median(full))
    ells = {}

    def score(lam, j):
        if j not in ells:
            surface.length_coef = _length_coef(surface, pts.t_frame, full, lam[1])
            ell = surface.length(pts.t_frame)
            borders = ([_border(surface, fit.mom, fit.t_vals, fit.t_first, ell, m) for m in members]
                       if surface.c0 else [None] * folds)
            ells[j] = ell, borders
        ell, borders = ells[j]
        whole = None if borders[0] is None else tuple(sum(b[q] for b in borders) for q in range(3))
        sse = 0.0
        for f, m in enumerate(members):
            border = None if whole is None else tuple(w - b for w, b in zip(whole, borders[f]))
            train = _Normal(total.blocks - parts[f].blocks, total.rhs - parts[f].rhs, border)
            coef = _solve_spline(surface, train, lam, fit.scale)
            th = _frame_thetas(surface, coef, fit.t_vals[m], fit.t_first[m], ell[m])
            sse += _held_out_sse(fit.mom, th, m)
        return 100.0 * np.sqrt(max(sse, 0.0) / n_points) / median

    return _walk(score, start)


def _walk(criterion, start) -> dict:
    """Walk a penalty criterion downhill over ``_LOG_PENALTIES`` from ``start``; every pair scored.

    ``criterion(lam, j)`` scores the pair ``lam = (lambda_s, lambda_t)``,
    ``j`` the index of lambda_t (what depends on lambda_t alone is cached
    by it); each pair is scored once. From the grid point nearest
    ``start``, lambda_t and then lambda_s move to the better of their two
    neighbours while that improves the score, and the two are repeated
    until neither moves: first by whole decades, then by half decades (the
    grid's step). Returns ``(lambda_s, lambda_t) -> score`` of every pair
    scored.
    """
    grid = _LOG_PENALTIES
    scores = {}

    def score(i, j):
        lam = (float(10.0 ** grid[i]), float(10.0 ** grid[j]))
        if lam not in scores:
            scores[lam] = criterion(lam, j)
        return scores[lam]

    i = int(np.argmin(np.abs(grid - np.log10(start[0]))))
    j = int(np.argmin(np.abs(grid - np.log10(start[1]))))
    best = score(i, j)
    for step in (2, 1):
        moved = True
        while moved:
            moved = False
            for axis in (1, 0):
                while True:
                    steps = [(i, j + d) if axis else (i + d, j) for d in (-step, step)]
                    trial = {ab: score(*ab) for ab in steps
                             if 0 <= ab[0] < len(grid) and 0 <= ab[1] < len(grid)}
                    ab = min(trial, key=trial.get)
                    if trial[ab] >= best:
                        break
                    (i, j), best, moved = ab, trial[ab], True
    return scores


def _penalty_reml(surface, pts, full, fit, start):
    r"""Restricted (REML) criterion of penalty pairs; lower is better.

    The penalised fit is the posterior mean of a Gaussian model in which
    the coefficients have the improper prior ``exp(-beta^T S beta / 2 phi)``
    (S the penalty) and the points independent noise of variance phi, the
    same for the three coordinates; the frames' translations and ``c`` are
    fixed effects. With phi profiled out, minus twice the restricted
    log-likelihood is, up to a constant (Wood 2011, JRSS B 73, 3-36),

    .. math::

        V = 3 (n' - M_0) \log(|y|^2 - \hat\beta^T X^T y)
            + 3 \log|X^T X + S| - 3 \log|S|_+,

    with ``n'`` the points less one per frame (the translations), ``M_0``
    the dimension of the penalty's null space plus ``c``, and
    :math:`|S|_+` the product of its non-zero eigenvalues, here
    ``sigma (lambda_s mu_a + lambda_t nu_b)`` over the eigenvalues mu of the
    s-difference penalty and nu of the t-one. One banded factorisation per
    pair gives both the fit and the log-determinant.

    Returns a dict ``(lambda_s, lambda_t) -> V``.
    """
    na, nb, c0 = surface.na, surface.nb, surface.c0
    mu = np.linalg.eigvalsh(_difference_penalty(na, _PENALTY_ORDER[0]))
    nu = np.linalg.eigvalsh(_difference_penalty(nb, _PENALTY_ORDER[1]))
    # The null spaces (polynomials of degree below the order) have exact zeros; rounding leaves 1e-15.
    mu[mu < 1e-9 * max(mu.max(), 1.0)] = 0.0
    nu[nu < 1e-9 * max(nu.max(), 1.0)] = 0.0
    n_eff = fit.n_points - (pts.n_frames if surface.base != "free" else 0)
    yy = float(fit.mom.sq.sum())
    borders = {}

    def score(lam, j):
        if c0 and j not in borders:
            surface.length_coef = _length_coef(surface, pts.t_frame, full, lam[1])
            borders[j] = _border(surface, fit.mom, fit.t_vals, fit.t_first, surface.length(pts.t_frame))
        eqs = _Normal(fit.eqs.blocks, fit.eqs.rhs, borders.get(j))
        coef, log_det = _solve_spline(surface, eqs, lam, fit.scale, logdet=True)
        bxy = float((coef[c0:] * eqs.rhs.reshape(-1, 3)).sum())
        if c0:
            bxy += float(coef[0] @ eqs.border[2])
        eig = fit.scale * (lam[0] * mu[:, None] + lam[1] * nu[None, :])
        nonzero = eig > 0
        m0 = int((~nonzero).sum()) + c0
        rss = max(yy - bxy, 1e-300 * max(yy, 1.0))
        return 3.0 * (n_eff - m0) * np.log(rss) + 3.0 * (log_det - float(np.log(eig[nonzero]).sum()))

    return _walk(score, start)


def _subsample(demo):
    """Every m-th frame (and the last) of a recording of more than ``_CV_MAX_POINTS`` points, else it."""
    step, counts = 1, demo.n_points
    use = np.arange(demo.n_frames)
    while counts[use].sum() > _CV_MAX_POINTS and len(use) > 6 * _CV_FOLDS:
        step += 1
        use = np.unique(np.r_[np.arange(0, demo.n_frames, step), demo.n_frames - 1])
    if step == 1:
        return demo
    return Demonstration(demo.times[use], [demo.frames[i] for i in use], order="base-to-tip", check=False)


def _smooth_spline(demo, n_s, n_t, degree, knots, penalty, arm_length, base):
    cv_scores = reml_scores = cv_ratio = sub = None
    if isinstance(penalty, str):
        # The pilot passes and the choice look at every m-th frame of a large
        # recording, so that their cost stays that of _CV_MAX_POINTS points.
        sub = _subsample(demo)
        sub_pts = _Points(sub)
        surface, s, _, full, fit = _spline_passes(sub_pts, knots, degree, base, _PILOT_PENALTY, values=False)
        if penalty == "cv":
            cv_scores = _penalty_scores(surface, sub_pts, full, fit, _CV_FOLDS, _PILOT_PENALTY)
            penalty = min(cv_scores, key=cv_scores.get)
            cv_ratio = float(np.median(full))
        else:
            reml_scores = _penalty_reml(surface, sub_pts, full, fit, _PILOT_PENALTY)
            penalty = min(reml_scores, key=reml_scores.get)
            best = reml_scores[penalty]
            reml_scores = {lam: v - best for lam, v in reml_scores.items()}
    # The same points when the choice looked at every frame.
    pts = sub_pts if sub is demo else _Points(demo)
    surface, s, model, full, fit = _spline_passes(pts, knots, degree, base, penalty)

    s_dense = np.linspace(0.0, 1.0, _GRID_DENSE)
    phi_dense = surface.s_matrix(s_dense)
    t_grid = np.linspace(0.0, 1.0, n_t)
    positions = _arc_length_grid(lambda t: np.einsum("dp,tpc->tdc", phi_dense, surface.frame_coef(t)),
                                 t_grid, n_s)
    tangents = surface.grid(np.zeros(1), t_grid, derivative=True)[:, 0]
    return _finish(demo, pts, positions, tangents, model, arm_length, base, cv_scores, cv_ratio,
                   dict(degree=degree, basis="bspline", knots=knots, penalty=penalty, reml_scores=reml_scores))


def _finish(demo, pts, positions, tangents, model, arm_length, base, cv_scores, cv_ratio, fit_info):
    """The ArmMotion: base exactly at the origin, residual, rescale, CV scores in % of the arm length."""
    if base == "free":
        # Subtracting the value at s = 0 itself makes the base exactly 0.0.
        positions -= positions[:, :1]
    # Otherwise the surface is 0 at s = 0 by construction and the resampling
    # keeps it (ArmMotion refuses a base that is not exactly at the origin).
    resid = np.linalg.norm(pts.y - model, axis=1)
    length0 = float(np.linalg.norm(np.diff(positions[0], axis=0), axis=1).sum())
    scale = 1.0 if arm_length is None else arm_length / length0
    positions *= scale
    rms = 100.0 * np.sqrt(np.mean(resid**2)) / length0
    worst = 100.0 * resid.max() / length0
    if cv_scores is not None:
        # In % of the arm length, as the residual (they were of the median frame length).
        ratio = cv_ratio / length0
        cv_scores = {d: v * ratio for d, v in cv_scores.items()}
    return ArmMotion(positions, demo.duration, residual_rms_pct=rms, residual_max_pct=worst,
                     scale=scale, base=base, base_tangents=tangents, short_frames=np.flatnonzero(pts.short),
                     cv_scores=cv_scores, name=demo.name, **fit_info)


def _smooth(demo, n_s, n_t, degree, arm_length, base):
    cv_scores = cv_ratio = sub = None
    if degree == "auto":
        # The pilot passes and the CV look at every m-th frame (and the last)
        # of a recording of more than _CV_MAX_POINTS points, so that their
        # cost stays that of a recording of that size.
        sub = _subsample(demo)
        sub_pts = _Points(sub)
        top = min(_AUTO_DEGREES[-1], int(sub.n_points.min()) - 1, sub.n_frames - -(-sub.n_frames // _CV_FOLDS) - 1)
        pilot = min(_AUTO_PILOT, top)
        _, s, _, full = _passes(sub_pts, pilot, base, values=False)
        degrees = [d for d in _AUTO_DEGREES if d <= top] or [pilot]
        cv_scores = _cv_scores(sub_pts, s, full, base, degrees, _CV_FOLDS, _CV_MAX_POINTS)
        degree = min(cv_scores, key=cv_scores.get)
        cv_ratio = float(np.median(full))
    pts = sub_pts if sub is demo else _Points(demo)  # the same points when the CV saw every frame
    surface, s, model, full = _passes(pts, degree, base)

    s_dense = np.linspace(0.0, 1.0, _GRID_DENSE)
    t_grid = np.linspace(0.0, 1.0, n_t)
    positions = _arc_length_grid(lambda t: surface.grid(s_dense, t), t_grid, n_s)
    tangents = surface.grid(np.zeros(1), t_grid, derivative=True)[:, 0]
    return _finish(demo, pts, positions, tangents, model, arm_length, base, cv_scores, cv_ratio,
                   dict(degree=degree, basis="legendre"))
