"""Smoothing and resampling of a demonstration onto a regular (s, t) grid.

Each tracked point gets an arc-length coordinate ``s`` in [0, 1] (base to
tip) and a normalised time ``t`` in [0, 1]; every Cartesian coordinate is
then fitted by a 2-D polynomial surface

.. math::

    X(s, t) = \\sum_{a, b} C_{ab}\\, \\phi_a(s)\\, P_b(2t - 1),

with Legendre polynomials :math:`P_b` (orthogonal on [-1, 1], so the least
squares problem stays well conditioned at degree 7 and beyond), and the
surface is evaluated on an ``n_t x n_s`` grid. The ``base`` option chooses
the s-basis :math:`\\phi_a`:

``"free"``
    :math:`\\phi_a = P_a(2s - 1)`, ``a = 0..degree``; the fitted base point
    :math:`X(0, t)` is subtracted afterwards.
``"pinned"``
    :math:`\\phi_a = s\\, P_a(2s - 1)`, ``a = 0..degree``: the surface is 0
    at ``s = 0`` by construction.
``"clamped"``
    :math:`X = s\\, \\ell(t)\\, c + s^2 \\sum C_{ab} P_a(2s - 1) P_b(2t - 1)`,
    ``a = 0..degree-1``: base at the origin and base tangent ``c`` fixed in
    direction, as on a robot whose base does not turn. ``\\ell(t)`` is the
    arm's full length over time relative to its mean; it is there because
    with ``s`` normalised arc length, :math:`|\\partial X/\\partial s| =`
    full length, which grows as the arm elongates.

The three bases have nearly the same number of coefficients per coordinate
(``(degree + 1)^2``, or ``degree (degree + 1) + 1`` for "clamped").
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre as _leg
from threadpoolctl import threadpool_limits

from ._validation import as_float_array, check_choice, check_float, check_int
from .data import Demonstration

__all__ = ["ArmMotion", "smooth"]

_BASES = ("free", "pinned", "clamped")

# Fit, re-parameterise, fit again: each pass moves every point's s to the
# arc length of its projection onto the fitted arm. On the synthetic reach
# the error against the noise-free arm is lowest after 1-3 passes and flat
# after that; at triple noise 1 pass is clearly worse than 2-5.
_PASSES = 3
# Nodes of the polyline used for projection and arc length; its chord error
# is curvature * spacing^2 / 8, about 1e-6 of the arm length here.
_DENSE = 257
# A frame is "short" (lost its tip) if its length is below the trend by more
# than this many robust standard deviations, and by at least _SHORT_MIN of
# the median frame length: losing less is hard to tell from noise, and
# stretching such a frame to s = 1 costs less than that fraction anyway.
_SHORT_SIGMAS = 4.0
_SHORT_MIN = 0.005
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
        Polynomial degree of the fit.
    base : str, optional
        Base option of the fit.
    base_tangents : array_like, shape (n_t, 3), optional
        Base tangent directions; by default those of the first grid segment.
    short_frames : array_like of int, optional
        Indices of demonstration frames judged to end short of the tip.
    cv_scores : dict of int -> float, optional
        Cross-validation scores of the degrees tried, when the degree was
        chosen by the data (``smooth(degree="auto")``).
    name : str, optional
        Label, usually the demonstration's.

    Attributes
    ----------
    positions : ndarray, shape (n_t, n_s, 3)
        Smoothed arm, base exactly at the origin.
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
        Polynomial degree in s and in t.
    base : str or None
        ``"free"``, ``"pinned"`` or ``"clamped"``.
    base_tangents : ndarray, shape (n_t, 3)
        Unit tangent of the arm at the base, per grid time (from the fitted
        surface's derivative when the motion comes from :func:`smooth`).
    short_frames : ndarray of int
        Demonstration frames judged to have lost the tip; their points were
        given ``s`` up to their estimated fraction of the arm, not up to 1.
    cv_scores : dict of int -> float, or None
        With ``smooth(degree="auto")``: for each degree tried, the RMS
        distance of held-out frames' points from the surface fitted without
        them, in % of the arm length; ``degree`` is the lowest-scoring one.
        ``None`` when the degree was given.
    name : str or None
        Label.
    """

    def __init__(self, positions, duration, *, residual_rms_pct=np.nan, residual_max_pct=np.nan,
                 scale=1.0, degree=None, base=None, base_tangents=None, short_frames=(),
                 cv_scores=None, name=None):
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
                raise TypeError(f"cv_scores must be a dict of degree -> score or None, "
                                f"got {type(cv_scores).__name__}")
            cv_scores = {check_int(d, "cv_scores degree", minimum=1): float(v) for d, v in cv_scores.items()}
        self.cv_scores = cv_scores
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
        return (f"ArmMotion(n_t={n_t}, n_s={n_s}, duration={self.duration:.4g} s, "
                f"arm_length={self.arm_length:.4g} m, base={self.base!r}, degree={self.degree}, "
                f"residual_rms_pct={self.residual_rms_pct:.3g})")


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


def _length_trend(t, lengths):
    """Full arm length over time, robust to frames that lost their tip.

    The trend is a local quadratic regression (tricube weights over the
    nearest frames in time), which follows any smooth length profile up to
    the first and last frame. Frames markedly *shorter* than the trend are
    flagged and the trend is refitted without them, until nothing changes.
    The rejection is one-sided: a tracker loses points, it does not invent
    them.

    Parameters
    ----------
    t : ndarray, shape (n_frames,)
    lengths : ndarray, shape (n_frames,)
        Measured length of each frame (base to last point).

    Returns
    -------
    full : ndarray, shape (n_frames,)
        Full arm length per frame: its own length, or the trend if flagged.
    short : ndarray of bool, shape (n_frames,)
    """
    n = len(t)
    short = np.zeros(n, dtype=bool)
    floor = _SHORT_MIN * np.median(lengths)
    for _ in range(20):
        trend = _local_quadratic(t, lengths, ~short)
        resid = lengths - trend
        keep = resid[~short]
        mad = np.median(np.abs(keep - np.median(keep)))
        new = resid < -max(_SHORT_SIGMAS * 1.4826 * mad, floor)
        # Stop when stable, and never call most frames short: then the
        # trend itself is what is in doubt.
        if np.array_equal(new, short) or new.sum() > n // 2:
            break
        short = new
    trend = _local_quadratic(t, lengths, ~short)
    return np.where(short, trend, lengths), short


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


def smooth(demo, n_s: int = 50, n_t: int = 50, degree: int = 7, *, arm_length=None,
           base: str = "clamped") -> ArmMotion:
    """Smooth a demonstration and resample it on a regular (s, t) grid.

    Steps:

    1. Move each frame's base to the origin (for "pinned" and "clamped" the
       base position of a frame is refined jointly with the fit, see below).
    2. Give every point ``s`` = arc length from the base / full arm length
       of its frame, and ``t = (time - t0) / (t_end - t0)``. A frame that
       lost its tip is detected from its length against a robust trend of
       the frame lengths over time; its full length is taken from the trend,
       so its last point gets ``s < 1`` instead of being stretched to 1.
    3. Fit each coordinate with a tensor-product Legendre surface of degree
       ``degree`` in s and in t (least squares), see the module notes for
       the ``base`` options.
    4. Re-parameterise: each point's arc length is re-measured at its
       closest point on the fitted arm of its frame (which removes the
       tracking noise along the arm and the length bias of noisy chords),
       and steps 2-4 are repeated a few times.
    5. Evaluate the surface on ``linspace(0, 1, n_t) x linspace(0, 1, n_s)``
       and optionally rescale the whole motion.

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
    degree : int or "auto"
        Polynomial degree in s and in t (>= 1); must be below the number of
        frames and below the fewest points in a frame. "auto" chooses it by
        cross-validation on held-out frames (see the notes): the degrees
        3, 4, ... are tried upwards until two in a row do not improve on
        the best, after pilot passes at degree 11 that fix the points' s;
        the chosen degree and every score are kept in
        :attr:`ArmMotion.degree` and :attr:`ArmMotion.cv_scores`, and the
        result is exactly ``smooth(demo, degree=chosen)``.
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

    Notes
    -----
    Measured on ``synthetic_reach(seed)`` for seeds 0-9 (0.2 m arm, 1 mm
    tracking noise), degree 7, residual RMS / max in % of arm length, base
    tangent swing = largest angle between the base tangent at any time and
    at t = 0:

    ========= =============== ============= ============= ==============
    base      residual RMS    residual max  swing (deg)   error vs truth
    ========= =============== ============= ============= ==============
    "free"    0.991 +- 0.028  3.05 +- 0.18  12.7 +- 3.7   0.33 % RMS
    "pinned"  0.734 +- 0.007  2.32 +- 0.10  14.5 +- 4.8   0.30 % RMS
    "clamped" 0.735 +- 0.008  2.31 +- 0.10  0             0.27 % RMS
    ========= =============== ============= ============= ==============

    The noise floor of the residual is sqrt(3) * noise / arm length = 0.87 %
    for points whose s is fixed, and sqrt(2) * 0.5 % = 0.71 % once the
    projection absorbs the noise along the arm. "pinned" and "clamped" fit
    equally well (without noise both leave 0.16 %), but the swing of the
    "pinned" base tangent is fitted noise (without noise it is 0.7 deg), and
    "clamped" is closer to the true arm ("error vs truth": RMS distance of
    the grid from the noise-free arm at the same s). Hence the default.

    ``degree="auto"`` against ``degree=7`` (``python benches/smoothing_degree.py``;
    RMS distance from the noise-free arm at the same s, % of arm length,
    median / worst member; each member smoothed on n_t = its frame count):

    ================================= ============= ============= ===========
    members                           degree 7      "auto"        auto chose
    ================================= ============= ============= ===========
    synthetic_reach, 1 mm, seeds 0-9  0.265 / 0.299 0.219 / 0.261 8-11
    synthetic_reach, 3 mm, seeds 0-9  0.605 / 0.769 0.608 / 0.951 6-11
    noise-free twins, seeds 0-9       0.176 / 0.176 0.002 / 0.002 15
    datasets.reaches(tracked=True)    2.47 / 3.47   0.74 / 2.32   9-15
    datasets.reaches() (clean)        2.44 / 3.85   0.70 / 3.12   8-15
    ================================= ============= ============= ===========

    On the physically simulated reaches (sharp bends, strong elongation)
    degree 7 flattens the arm and "auto" is closer to the truth for all 16
    tracked members; with 3 mm noise the two tie in the median and "auto"
    has the worse worst member; "auto" costs 3-6 times the smoothing time
    of degree 7 in the median (up to 18 times on noise-free data, where it
    goes to degree 15). Hence degree 7 stays the default and "auto" is the
    option. Not even degree 15 brings the simulated reaches to 0.5 % of the
    truth: that needs a smoother other than one polynomial surface.
    Keeping ``c`` constant in magnitude instead of scaling it with the arm
    length gave 0.36 % against the truth; fitting without the per-frame
    translation raised the residual to 0.99 %.
    """
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo must be a Demonstration, got {type(demo).__name__}")
    n_s = check_int(n_s, "n_s", minimum=3)
    n_t = check_int(n_t, "n_t", minimum=3)
    if isinstance(degree, str):
        if degree != "auto":
            raise TypeError(f"degree must be a positive integer or 'auto', got {degree!r}")
    else:
        degree = check_int(degree, "degree", minimum=1)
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

    # The least-squares problems here are small (about 10^4 x 64). A second
    # BLAS thread buys nothing, and on two cores with anything else running
    # it made each lstsq some 50 times slower (1 s instead of 18 ms).
    with threadpool_limits(limits=1, user_api="blas"):
        return _smooth(demo, n_s, n_t, degree, arm_length, base)


class _Points:
    """The demonstration's points as flat arrays, base of each frame at the origin."""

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


def _passes(pts, degree, base, values=True):
    """Fit, re-parameterise, fit again (steps 2-4 of :func:`smooth`).

    Returns the surface, every point's s, the model values at the points
    (``None`` unless ``values``), the frames judged short and the full
    length of every frame.
    """
    offsets = base != "free"
    arc = pts.chord_arc
    s_dense = np.linspace(0.0, 1.0, _DENSE)
    for k in range(_PASSES + 1):
        lengths = arc[pts.starts + pts.counts - 1]
        full, short = _length_trend(pts.t_frame, lengths)
        s = arc / full[pts.frame_of]
        surface = _surface(degree, base, pts.t_frame, full)
        last = k == _PASSES
        model, shift = _fit(surface, s, pts.t, pts.y, pts.starts, offsets, values=last and values)
        if last:
            break
        curves = surface.grid(s_dense, pts.t_frame)
        steps = np.linalg.norm(np.diff(curves, axis=1), axis=2)
        dense_arc = np.concatenate([np.zeros((pts.n_frames, 1)), np.cumsum(steps, axis=1)], axis=1)
        padded = np.zeros((pts.n_frames, pts.counts.max(), 3))
        padded[pts.frame_of, pts.index] = pts.y - shift[pts.frame_of]
        arc = _project_arc(curves, dense_arc, padded)
        # Arc length is measured from the first tracked point (the base by
        # definition). Without this anchor a frame could slide along itself
        # (translation plus a shift of all its s), and repeated passes drift.
        arc -= arc[:, :1]
        arc = arc[pts.frame_of, pts.index]
    return surface, s, model, short, full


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


def _smooth(demo, n_s, n_t, degree, arm_length, base):
    cv_scores = None
    if degree == "auto":
        # The pilot passes and the CV look at every m-th frame (and the last)
        # of a recording of more than _CV_MAX_POINTS points, so that their
        # cost stays that of a recording of that size.
        step, counts = 1, demo.n_points
        use = np.arange(demo.n_frames)
        while counts[use].sum() > _CV_MAX_POINTS and len(use) > 6 * _CV_FOLDS:
            step += 1
            use = np.unique(np.r_[np.arange(0, demo.n_frames, step), demo.n_frames - 1])
        sub = demo if step == 1 else Demonstration(demo.times[use], [demo.frames[i] for i in use],
                                                   order="base-to-tip", check=False)
        sub_pts = _Points(sub)
        top = min(_AUTO_DEGREES[-1], int(sub.n_points.min()) - 1, sub.n_frames - -(-sub.n_frames // _CV_FOLDS) - 1)
        pilot = min(_AUTO_PILOT, top)
        _, s, _, _, full = _passes(sub_pts, pilot, base, values=False)
        degrees = [d for d in _AUTO_DEGREES if d <= top] or [pilot]
        cv_scores = _cv_scores(sub_pts, s, full, base, degrees, _CV_FOLDS, _CV_MAX_POINTS)
        degree = min(cv_scores, key=cv_scores.get)
        cv_ratio = float(np.median(full))
    pts = _Points(demo)
    surface, s, model, short, full = _passes(pts, degree, base)

    s_grid = np.linspace(0.0, 1.0, n_s)
    t_grid = np.linspace(0.0, 1.0, n_t)
    positions = surface.grid(s_grid, t_grid)
    tangents = surface.grid(np.zeros(1), t_grid, derivative=True)[:, 0]
    if base == "free":
        # Subtracting the value at s = 0 itself makes the base exactly 0.0.
        positions -= positions[:, :1]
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
                     scale=scale, degree=degree, base=base, base_tangents=tangents,
                     short_frames=np.flatnonzero(short), cv_scores=cv_scores, name=demo.name)
