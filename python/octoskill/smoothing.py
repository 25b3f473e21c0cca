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
    name : str or None
        Label.
    """

    def __init__(self, positions, duration, *, residual_rms_pct=np.nan, residual_max_pct=np.nan,
                 scale=1.0, degree=None, base=None, base_tangents=None, short_frames=(),
                 name=None):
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


def _fit(surface, s, t, y, starts, offsets):
    """Least-squares fit of ``surface`` to points ``y`` at (s, t).

    With ``offsets``, each frame (rows ``starts[f]:starts[f+1]``) also gets
    its own translation: the base position of a frame is then estimated from
    all of its points rather than taken from the first, noisy one. The
    offsets are eliminated by centring rows and columns per frame
    (Frisch-Waugh), which leaves an ordinary least-squares problem.

    Returns the per-point model values (translation included) and the
    per-frame translations, shape (n_frames, 3).
    """
    a = surface.design(s, t)
    counts = np.diff(np.append(starts, len(y)))
    frame_of = np.repeat(np.arange(len(starts)), counts)
    if offsets:
        mean_a = np.add.reduceat(a, starts, axis=0) / counts[:, None]
        mean_y = np.add.reduceat(y, starts, axis=0) / counts[:, None]
        coef = np.linalg.lstsq(a - mean_a[frame_of], y - mean_y[frame_of], rcond=None)[0]
        shift = mean_y - mean_a @ coef
    else:
        coef = np.linalg.lstsq(a, y, rcond=None)[0]
        shift = np.zeros((len(starts), 3))
    surface.coef = coef
    return a @ coef + shift[frame_of], shift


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
    dist = np.abs(t[:, None] - t[None, :])
    for _ in range(20):
        trend = _local_quadratic(t, lengths, dist, ~short)
        resid = lengths - trend
        keep = resid[~short]
        mad = np.median(np.abs(keep - np.median(keep)))
        new = resid < -max(_SHORT_SIGMAS * 1.4826 * mad, floor)
        # Stop when stable, and never call most frames short: then the
        # trend itself is what is in doubt.
        if np.array_equal(new, short) or new.sum() > n // 2:
            break
        short = new
    trend = _local_quadratic(t, lengths, dist, ~short)
    return np.where(short, trend, lengths), short


def _local_quadratic(t, y, dist, use):
    """Local quadratic fit of ``y(t)`` at every ``t``, from the frames ``use``.

    Each fit uses the ``k`` nearest usable frames (about 15 % of them, at
    least 7) with tricube weights over 1.5 times the distance to the k-th,
    so that a run of a few bad frames cannot pull it.
    """
    m = int(use.sum())
    k = min(m, max(7, round(0.15 * m)))
    order = min(2, k - 1)
    d = np.where(use[None, :], dist, np.inf)
    reach = 1.5 * np.sort(d, axis=1)[:, k - 1]
    reach = np.where(reach > 0, reach, 1.0)
    u = d / reach[:, None]
    w = np.where(u < 1.0, (1.0 - np.minimum(u, 1.0) ** 3) ** 3, 0.0)
    x = (t[None, :] - t[:, None]) / reach[:, None]          # centred on each frame
    powers = x[:, :, None] ** np.arange(order + 1)          # (n, n, order+1)
    lhs = np.einsum("ij,ija,ijb->iab", w, powers, powers)
    rhs = np.einsum("ij,ija,j->ia", w, powers, y)
    return np.linalg.solve(lhs, rhs[:, :, None])[:, 0, 0]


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
    degree : int
        Polynomial degree in s and in t (>= 1); must be below the number of
        frames and below the fewest points in a frame.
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
    Keeping ``c`` constant in magnitude instead of scaling it with the arm
    length gave 0.36 % against the truth; fitting without the per-frame
    translation raised the residual to 0.99 %.
    """
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo must be a Demonstration, got {type(demo).__name__}")
    n_s = check_int(n_s, "n_s", minimum=3)
    n_t = check_int(n_t, "n_t", minimum=3)
    degree = check_int(degree, "degree", minimum=1)
    base = check_choice(base, "base", _BASES)
    if arm_length is not None:
        arm_length = check_float(arm_length, "arm_length", positive=True)
    if degree >= demo.n_frames:
        raise ValueError(
            f"degree must be below the number of frames ({demo.n_frames}), got {degree}")
    spans = [float(np.linalg.norm(np.diff(f, axis=0), axis=1).sum()) for f in demo.frames]
    if min(spans) <= 1e-12 * max(max(spans), 1e-300):
        raise ValueError(f"demo: frame {int(np.argmin(spans))} has zero length (all its points coincide)")
    fewest = int(demo.n_points.min())
    if degree >= fewest:
        raise ValueError(
            f"degree must be below the fewest points in a frame ({fewest}), got {degree}")

    # The least-squares problems here are small (about 10^4 x 64). A second
    # BLAS thread buys nothing, and on two cores with anything else running
    # it made each lstsq some 50 times slower (1 s instead of 18 ms).
    with threadpool_limits(limits=1, user_api="blas"):
        return _smooth(demo, n_s, n_t, degree, arm_length, base)


def _smooth(demo, n_s, n_t, degree, arm_length, base):
    frames = [f - f[0] for f in demo.frames]
    y = np.concatenate(frames)
    counts = demo.n_points
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    frame_of = np.repeat(np.arange(demo.n_frames), counts)
    index = np.arange(len(y)) - starts[frame_of]
    t_frame = (demo.times - demo.times[0]) / demo.duration
    t = t_frame[frame_of]
    offsets = base != "free"

    arc = np.concatenate([_chord_arc(f) for f in frames])
    shift = np.zeros((demo.n_frames, 3))
    s_dense = np.linspace(0.0, 1.0, _DENSE)
    for k in range(_PASSES + 1):
        lengths = arc[starts + counts - 1]
        full, short = _length_trend(t_frame, lengths)
        s = arc / full[frame_of]
        # l(t) for "clamped": a polynomial of the surface's own degree in t.
        # It must be smooth: a trend that follows the frame-to-frame scatter
        # of the measured lengths feeds that scatter back into the fit (the
        # base tangent came out 2-4 deg off instead of 0.1-0.5 deg).
        length_coef = _leg.legfit(2.0 * t_frame - 1.0, full, degree)
        surface = _Surface(degree, base, length_coef / length_coef[0])
        model, shift = _fit(surface, s, t, y, starts, offsets)
        if k == _PASSES:
            break
        curves = surface.grid(s_dense, t_frame)
        steps = np.linalg.norm(np.diff(curves, axis=1), axis=2)
        dense_arc = np.concatenate([np.zeros((demo.n_frames, 1)), np.cumsum(steps, axis=1)],
                                   axis=1)
        padded = np.zeros((demo.n_frames, counts.max(), 3))
        padded[frame_of, index] = y - shift[frame_of]
        arc = _project_arc(curves, dense_arc, padded)
        # Arc length is measured from the first tracked point (the base by
        # definition). Without this anchor a frame could slide along itself
        # (translation plus a shift of all its s), and repeated passes drift.
        arc -= arc[:, :1]
        arc = arc[frame_of, index]

    s_grid = np.linspace(0.0, 1.0, n_s)
    t_grid = np.linspace(0.0, 1.0, n_t)
    positions = surface.grid(s_grid, t_grid)
    tangents = surface.grid(np.zeros(1), t_grid, derivative=True)[:, 0]
    if base == "free":
        # Subtracting the value at s = 0 itself makes the base exactly 0.0.
        positions -= positions[:, :1]
    resid = np.linalg.norm(y - model, axis=1)
    length0 = float(np.linalg.norm(np.diff(positions[0], axis=0), axis=1).sum())
    scale = 1.0 if arm_length is None else arm_length / length0
    positions *= scale
    rms = 100.0 * np.sqrt(np.mean(resid**2)) / length0
    worst = 100.0 * resid.max() / length0
    return ArmMotion(positions, demo.duration, residual_rms_pct=rms, residual_max_pct=worst,
                     scale=scale, degree=degree, base=base, base_tangents=tangents,
                     short_frames=np.flatnonzero(short), name=demo.name)
