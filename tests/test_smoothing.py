"""Smoothing / resampling onto the (s, t) grid."""

from types import SimpleNamespace

import numpy as np
import octoskill as o
import pytest
from octoskill import datasets
from octoskill.data import Demonstration, _base_rotation, _reach_shapes, synthetic_reach
from octoskill.smoothing import (
    ArmMotion,
    _fit,
    _penalty_reml,
    _Points,
    _rows,
    _SplineFit,
    _SplineSurface,
    _Surface,
    smooth,
)

BASES = ["free", "pinned", "clamped"]


@pytest.fixture(scope="module")
def reach():
    return synthetic_reach()


@pytest.fixture(scope="module")
def motions(reach):
    return {base: smooth(reach, base=base) for base in BASES}


@pytest.fixture(scope="module")
def small_reach():
    return synthetic_reach(seed=5, n_frames=30, n_points=40)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def at_s(points, s):
    """Points of a polyline (P, 3) at normalised arc lengths s."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return np.column_stack([np.interp(s * arc[-1], arc, points[:, c]) for c in range(3)])


def rms_pct(a, b, length):
    return 100 * np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))) / length


def link_angles(chain):
    """Rotation angle of every link's rotation relative to the previous link (the first, from the base, left out)."""
    a, b, c = (chain.x[:, 1:, k] for k in range(3))
    trace = (np.cos(a) * np.cos(b) + np.sin(a) * np.sin(b) * np.sin(c) + np.cos(a) * np.cos(c)
             + np.cos(b) * np.cos(c))
    return np.arccos(np.clip((trace - 1) / 2, -1, 1))


def dl_spread(chain):
    """Largest max(dL) / min(dL) - 1 over the frames."""
    dl = chain.x[..., 3]
    return float((dl.max(axis=1) / dl.min(axis=1) - 1).max())


def test_default_on_synthetic_reach(reach, motions):
    m = smooth(reach)
    # The defaults: a cubic B-spline surface, clamped base, penalty by REML.
    assert m.base == "clamped" and m.basis == "bspline" and m.degree == 3
    assert m.penalty in m.reml_scores and m.reml_scores[m.penalty] == 0.0
    np.testing.assert_array_equal(m.positions, motions["clamped"].positions)
    assert m.positions.shape == (50, 50, 3)
    np.testing.assert_array_equal(m.s, np.linspace(0, 1, 50))
    np.testing.assert_array_equal(m.t, np.linspace(0, 1, 50))
    assert m.duration == reach.duration and m.scale == 1.0
    # Below 1 %, but not below the tracking-noise floor of about
    # sqrt(2) * 1 mm / 0.2 m = 0.71 % (noise across the arm; the projection
    # absorbs the noise along it): measured 0.70 % (Legendre degree 7: 0.74 %).
    # Trusting each frame's noisy first point as its base would add
    # sqrt(3) * 1 mm / 0.2 m in quadrature: 0.99 %.
    assert 0.6 < m.residual_rms_pct < 0.8
    assert m.residual_max_pct > 2 * m.residual_rms_pct
    assert abs(m.arm_length - 0.2) < 0.004
    assert m.arm_length == m.lengths()[0]


def test_close_to_the_true_arm(motions):
    """Against the noise-free arm the error is well below the noise."""
    m = motions["clamped"]
    true_pos, true_arc = _reach_shapes(m.t, 0.2)
    truth = np.stack([
        np.column_stack([np.interp(m.s * a[-1], a, p[:, c]) for c in range(3)])
        for p, a in zip(true_pos, true_arc)])
    err = np.linalg.norm(m.positions - truth, axis=2) / 0.2
    # Measured 0.265 % (Legendre degree 7: 0.28 %); the noise is 0.5 %.
    assert np.sqrt(np.mean(err**2)) < 0.0035
    assert err.max() < 0.02


def test_reparameterisation_converges(reach, motions, monkeypatch):
    """More fit / re-parameterise passes change little: they do not drift."""
    from octoskill import smoothing
    monkeypatch.setattr(smoothing, "_PASSES", 10)
    longer = smooth(reach, penalty=motions["clamped"].penalty)
    diff = np.linalg.norm(longer.positions - motions["clamped"].positions, axis=2) / 0.2
    assert np.sqrt(np.mean(diff**2)) < 0.0005


@pytest.mark.parametrize("base", BASES)
def test_base_exactly_at_origin(motions, base):
    m = motions[base]
    assert np.all(m.positions[:, 0] == 0.0)
    assert m.residual_rms_pct < (1.1 if base == "free" else 1.0)
    # The arm elongates by about a quarter during the reach.
    assert 1.15 < m.lengths()[-1] / m.lengths()[0] < 1.35


def test_clamped_base_tangent(motions):
    clamped = motions["clamped"]
    assert clamped.base_swing_deg < 1e-9
    # ... and it is the true base tangent of the synthetic arm.
    assert angle_deg(clamped.base_tangents[0], _base_rotation()[:, 2]) < 2.0
    # The unconstrained fits let noise swing the base tangent.
    assert motions["pinned"].base_swing_deg > 2.0


def test_grid_sizes(small_reach):
    m = smooth(small_reach, n_s=7, n_t=11, degree=5)
    assert m.positions.shape == (11, 7, 3) and m.degree == 5
    np.testing.assert_allclose(m.times, np.linspace(0, small_reach.duration, 11))


# ---------------------------------------------------------------------------
# The grid is evenly spaced in arc length


@pytest.mark.parametrize("basis", ["bspline", "legendre"])
def test_grid_is_even_in_arc_length(reach, motions, basis):
    m = motions["clamped"] if basis == "bspline" else smooth(reach, basis="legendre")
    chain = o.decompose(m)
    # Chords of equal arcs: equal up to (curvature dL)^2 / 24. Measured 0.32 %
    # (B-spline) and 0.03 % (Legendre) at worst; evaluated at equal steps of s
    # instead, the Legendre surface's links varied by 8 % within a frame.
    assert dl_spread(chain) < 0.01
    np.testing.assert_allclose(chain.positions(), m.positions, atol=1e-12)


# ---------------------------------------------------------------------------
# Exactness


@pytest.mark.parametrize("base", BASES)
def test_surface_fit_is_exact_on_its_own_polynomials(base):
    rng = np.random.default_rng(1)
    degree, n_frames = 7, 12
    counts = rng.integers(15, 25, n_frames)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    s = rng.uniform(0, 1, counts.sum())
    t = np.repeat(np.sort(rng.uniform(0, 1, n_frames)), counts)
    surface = _Surface(degree, base, np.array([1.0, 0.3, -0.2]))
    n_cols = surface.design(s[:2], t[:2]).shape[1]
    surface.coef = rng.normal(size=(n_cols, 3))
    y = surface.design(s, t) @ surface.coef
    offsets = base != "free"
    shift = rng.normal(size=(n_frames, 3)) if offsets else np.zeros((n_frames, 3))
    y = y + np.repeat(shift, counts, axis=0)
    truth = surface.coef.copy()

    fitted = _Surface(degree, base, np.array([1.0, 0.3, -0.2]))
    model, got_shift = _fit(fitted, s, t, y, starts, offsets)
    np.testing.assert_allclose(model, y, atol=1e-10)
    np.testing.assert_allclose(got_shift, shift, atol=1e-10)
    np.testing.assert_allclose(fitted.coef, truth, atol=1e-8)
    if base != "free":
        np.testing.assert_array_equal(fitted.grid(np.zeros(1), np.linspace(0, 1, 5)), 0.0)


def _spline_points(rng, n_frames=25):
    """Random points in (s, t), frames in time order, as the fit's input (see smoothing._Points)."""
    counts = rng.integers(30, 40, n_frames)
    t_frame = np.sort(rng.uniform(0, 1, n_frames))
    t_frame[[0, -1]] = 0.0, 1.0
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    frame_of = np.repeat(np.arange(n_frames), counts)
    s = np.concatenate([np.sort(rng.uniform(0, 1, c)) for c in counts])
    return SimpleNamespace(counts=counts, starts=starts, frame_of=frame_of, t_frame=t_frame, n_frames=n_frames), s


def _spline_design(surface, pts, s):
    """The dense design matrix of a B-spline surface, one row per point (independent of the fit's sums)."""
    ell = surface.length(pts.t_frame)[pts.frame_of]
    b_t = surface.t_matrix(pts.t_frame)[pts.frame_of]
    phi = surface.s_matrix(s)
    rows = (phi[:, surface.c0:, None] * b_t[:, None, :]).transpose(0, 2, 1).reshape(len(s), -1)  # t-major
    if surface.c0:
        rows = np.column_stack([phi[:, 0] * ell, rows])
    return rows


@pytest.mark.parametrize("base", BASES)
def test_spline_fit_is_exact_on_its_own_splines(base):
    """Points on a surface of the model (plus a translation per frame) are fitted exactly without penalty."""
    rng = np.random.default_rng(7)
    pts, s = _spline_points(rng)
    full = 0.2 * (1 + 0.3 * pts.t_frame**2)
    surface = _SplineSurface((5, 6), 3, base)
    from octoskill.smoothing import _length_coef
    surface.length_coef = _length_coef(surface, pts.t_frame, full, 0.0)
    coef = rng.normal(size=(surface.c0 + surface.nb * surface.na, 3))
    y = _spline_design(surface, pts, s) @ coef
    shift = rng.normal(size=(pts.n_frames, 3)) if base != "free" else np.zeros((pts.n_frames, 3))
    pts.y = y + shift[pts.frame_of]

    fitted = _SplineSurface((5, 6), 3, base)
    fit = _SplineFit(fitted, pts, s, full, (0.0, 0.0), base != "free")
    np.testing.assert_allclose(fitted.coef, coef, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fit.shift, shift, rtol=0, atol=1e-9)
    if base != "free":
        np.testing.assert_array_equal(fitted.grid(np.zeros(1), np.linspace(0, 1, 5)), 0.0)
    if base == "clamped":
        # The slope at the base is l(t) c: one direction at every time.
        slope = fitted.grid(np.zeros(1), np.linspace(0, 1, 7), derivative=True)[:, 0]
        np.testing.assert_allclose(slope, fitted.length(np.linspace(0, 1, 7))[:, None] * fitted.coef[0],
                                   rtol=1e-12)


@pytest.mark.parametrize("base", ["clamped", "pinned"])
def test_penalised_fit_and_reml_match_dense_algebra(base):
    """The banded, bordered solve and the REML criterion against numpy on the whole design."""
    rng = np.random.default_rng(8)
    pts, s = _spline_points(rng)
    pts.y = np.column_stack([np.sin(3 * s + pts.t_frame[pts.frame_of]), s**2, np.cos(2 * s)])
    pts.y = pts.y + rng.normal(0, 0.05, pts.y.shape)
    # The full length varies from frame to frame, so that l(t) depends on lambda_t.
    full = 0.2 * (1 + 0.1 * np.sin(2 * np.pi * pts.t_frame)) + rng.normal(0, 0.004, pts.n_frames)
    lam = (0.1, 0.01)   # on the grid the REML search walks
    surface = _SplineSurface((6, 7), 3, base)
    fit = _SplineFit(surface, pts, s, full, lam, True)

    # l(t): the relative lengths fitted in the t-basis with penalty lambda_t on their
    # second differences (scipy's basis, numpy's differences), relative to the
    # basis' mean diagonal as the fit's own penalty, with the fit's ridge.
    from octoskill.smoothing import _RIDGE
    from scipy.interpolate import BSpline
    b = BSpline.design_matrix(pts.t_frame, surface.t_knots, surface.degree).toarray()
    d2 = np.diff(np.eye(b.shape[1]), 2, axis=0)
    g = b.T @ b
    unit = np.mean(np.diag(g))
    ell = b @ np.linalg.solve(g + unit * (lam[1] * d2.T @ d2 + _RIDGE * np.eye(len(g))), b.T @ (full / full.mean()))
    np.testing.assert_allclose(surface.length(pts.t_frame), ell, rtol=1e-10)
    assert np.ptp(ell) > 0.1  # it does vary

    x = _spline_design(surface, pts, s)
    # Each frame's translation eliminated by centring rows and columns per frame.
    mean_x = np.add.reduceat(x, pts.starts, axis=0) / pts.counts[:, None]
    mean_y = np.add.reduceat(pts.y, pts.starts, axis=0) / pts.counts[:, None]
    xc, yc = x - mean_x[pts.frame_of], pts.y - mean_y[pts.frame_of]
    from octoskill.smoothing import _difference_penalty
    na, nb, c0 = surface.na, surface.nb, surface.c0
    pen = np.zeros((x.shape[1],) * 2)
    pen[c0:, c0:] = fit.scale * (lam[0] * np.kron(np.eye(nb), _difference_penalty(na, 2))
                                 + lam[1] * np.kron(_difference_penalty(nb, 2), np.eye(na)))
    a = xc.T @ xc + pen
    ref = np.linalg.solve(a, xc.T @ yc)
    np.testing.assert_allclose(surface.coef, ref, rtol=0, atol=1e-9 * np.abs(ref).max())

    scores = _penalty_reml(_SplineSurface((6, 7), 3, base), pts, full, fit, lam)
    eig = np.linalg.eigvalsh(pen[c0:, c0:])
    nonzero = eig > 1e-9 * eig.max()
    m0 = int((~nonzero).sum()) + c0
    rss = float((yc**2).sum() - (ref * (xc.T @ yc)).sum())
    n_eff = len(s) - pts.n_frames
    v = 3 * (n_eff - m0) * np.log(rss) + 3 * (np.linalg.slogdet(a)[1] - np.log(eig[nonzero]).sum())
    key = min(scores, key=lambda k: abs(k[0] - lam[0]) + abs(k[1] - lam[1]))
    assert key == pytest.approx(lam, rel=1e-12)
    assert scores[key] == pytest.approx(v, rel=1e-9)


def _straight_demo(direction, rng, n_frames=30):
    """Straight arm with polynomial a(t): exactly arc-length parameterised."""
    times = np.linspace(0.0, 2.0, n_frames)
    frames = []
    for tau in times / 2.0:
        s = np.linspace(0, 1, rng.integers(20, 26))
        # The body moves: every frame has its own base position.
        frames.append(s[:, None] * direction(tau) + rng.normal(size=3))
    return Demonstration(times, frames)


def _rotating(tau):
    return np.stack([0.1 + 0.05 * tau, 0.02 - 0.03 * tau**2 + 0.01 * tau**3,
                     0.15 + 0.02 * tau**3], axis=-1)


_TANGENT = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])


def _elongating(tau):
    return (0.2 * (1 + 0.3 * tau**2 - 0.1 * tau**3))[..., None] * _TANGENT


# A cubic B-spline surface holds these arms exactly; its penalty does not
# (it shrinks them towards surfaces linear in t), so the B-spline runs without.
@pytest.mark.parametrize("fit", [dict(basis="legendre"), dict(basis="bspline", penalty=0.0)])
@pytest.mark.parametrize("base, direction", [("free", _rotating), ("pinned", _rotating),
                                             ("clamped", _elongating)])
def test_exact_on_noise_free_polynomial_arm(base, direction, fit):
    demo = _straight_demo(direction, np.random.default_rng(2))
    m = smooth(demo, n_s=20, n_t=25, base=base, **fit)
    truth = m.s[None, :, None] * direction(m.t)[:, None, :]
    np.testing.assert_allclose(m.positions, truth, rtol=0, atol=1e-10)
    assert m.residual_rms_pct < 1e-8
    assert m.short_frames.size == 0
    np.testing.assert_allclose(m.lengths(), np.linalg.norm(direction(m.t), axis=-1), rtol=1e-10)


# ---------------------------------------------------------------------------
# Short frames


def test_frames_that_lost_the_tip_are_not_stretched():
    demo = synthetic_reach(seed=1, noise=0.0, dropout=False)
    chopped = [f.copy() for f in demo.frames]
    cut = [0, 40, 99]         # both ends of the time range and the fastest part
    for k in cut:
        chopped[k] = chopped[k][:-8]   # the last 8 % of the arm
    # n_t = n_frames puts the grid times exactly on the frames; one penalty
    # for both, so that only the lost points differ.
    full = smooth(demo, n_t=demo.n_frames)
    short = smooth(Demonstration(demo.times, chopped), n_t=demo.n_frames, penalty=full.penalty)
    np.testing.assert_array_equal(short.short_frames, cut)
    assert full.short_frames.size == 0
    L = full.arm_length
    # Stretching a frame that ends at 92 % to s = 1 would misplace its
    # middle by about 4 % of the arm length: the point at s = 0.5 would be
    # the true point at s = 0.46.
    mid = np.argmin(np.abs(full.s - 0.5))
    for k in cut:
        diff = np.linalg.norm(short.positions[k] - full.positions[k], axis=1) / L
        stretch = np.linalg.norm(
            np.interp(0.46, full.s, full.positions[k, :, 0]) - full.positions[k, mid, 0]) / L
        assert stretch > 0.01
        # Only 8 of 10,000 points are gone, so the surface barely moves; at
        # the first and last frame the missing corner (s > 0.92) of the
        # (s, t) domain is extrapolated, which moves the tip a little more
        # (measured: 6e-5, 8e-7 and 0.0002 at s <= 0.5; 0.0002, 3e-6 and
        # 0.0003 at the tip).
        assert diff[: mid + 1].max() < 0.002
        assert diff.max() < (0.0005 if k == 40 else 0.01)


def test_short_frames_found_among_noise(reach, motions):
    clean = synthetic_reach(noise=0.0, dropout=False)
    # Frames whose last point is far (> 5 mm, 5 noise sigmas) from the true
    # tip lost part of the arm: all of them must be flagged.
    gap = np.linalg.norm(np.array([f[-1] for f in reach.frames])
                         - np.array([f[-1] for f in clean.frames]), axis=1)
    lost = set(np.flatnonzero(gap > 0.005).tolist())
    assert len(lost) >= 5
    flagged = set(motions["clamped"].short_frames.tolist())
    assert lost <= flagged
    assert len(flagged - lost) <= 5  # few false alarms


@pytest.fixture(scope="module")
def sims():
    return datasets.reaches()


def test_no_short_frames_on_clean_members(sims):
    """Noise-free reaches lose no tip: not one frame of the 32 clean members is judged short."""
    # (Decided from the tracked points alone, so the decision is checked
    # without a fit; before, it was re-decided from each pass's projections
    # and flagged 6-34 of 100 frames on sim-01, -02, -06 and -09.)
    for demo in sims + datasets.target_family().demos:
        assert not _Points(demo).short.any(), demo.name


def lost_tips(tracked, clean):
    """Frames of ``tracked`` whose last point lies below 95 % of the clean frame's arc length.

    ``datasets.track`` drops the distal 10-20 % of a frame or nothing; with
    0.5-1 mm noise the cut is 20-50 mm from 95 % either way.
    """
    out = set()
    for k, (ft, fc) in enumerate(zip(tracked.frames, clean.frames)):
        fc = fc - fc[0]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fc, axis=0), axis=1))])
        if arc[np.argmin(np.linalg.norm(fc - (ft[-1] - ft[0]), axis=1))] < 0.95 * arc[-1]:
            out.add(k)
    return out


def test_dropped_tips_found_on_tracked_members(sims):
    """Every frame the tracker cut short is found, on all 16 tracked reaches, with at most one false alarm."""
    lost_total, false = 0, []
    for i, clean in enumerate(sims):
        tracked = datasets.track(clean, 1000 + i)   # = datasets.reaches(tracked=True)[i]
        lost = lost_tips(tracked, clean)
        flagged = set(np.flatnonzero(_Points(tracked).short).tolist())
        assert lost <= flagged, (tracked.name, sorted(lost - flagged))
        false += [(tracked.name, k) for k in sorted(flagged - lost)]
        lost_total += len(lost)
    # About 15 % of 1,600 frames lose their tip (measured 233); one complete
    # frame (sim-15 frame 36, more than 3.5 robust sigmas below the length
    # trend: the noise of its last point) is flagged as well.
    assert 150 < lost_total < 330
    assert len(false) <= 1, false


# ---------------------------------------------------------------------------
# Physically simulated reaches


@pytest.fixture(scope="module")
def sim_09(sims):
    """The member that broke the polynomial surface (frames 0-34 judged short, first frame 1.38 m long)."""
    clean = sims[9]
    return clean, smooth(clean, n_t=clean.n_frames)


def test_clean_simulated_reach(sim_09):
    clean, m = sim_09
    truth = np.stack([at_s(f - f[0], m.s) for f in clean.frames])
    true_length = np.linalg.norm(np.diff(truth[0], axis=0), axis=1).sum()
    assert m.short_frames.size == 0
    assert abs(m.arm_length / true_length - 1) < 1e-3   # measured 3e-4
    # Its own (noise-free) points at the same arc length: measured 0.064 %
    # RMS, 0.042 % residual (Legendre degree 7: 2.76 % and 0.36 %).
    assert rms_pct(m.positions, truth, true_length) < 0.15
    assert m.residual_rms_pct < 0.1
    chain = o.decompose(m)
    # Links: no kinks (the largest relative angle 0.53 rad against the
    # noise-free points' own 0.50 rad; Legendre degree 7: 2.77 rad) and
    # equal lengths within a frame (chords of equal arcs: measured 1.2 %,
    # the points' own 1.5 %; Legendre degree 7: 700-fold).
    truth_chain = o.decompose(ArmMotion(truth, clean.duration))
    assert link_angles(chain).max() < 1.15 * link_angles(truth_chain).max()
    assert dl_spread(chain) < 0.025
    # The base exactly at the origin, its tangent fixed.
    assert np.all(m.positions[:, 0] == 0.0) and m.base_swing_deg < 1e-9


def test_tracked_simulated_reach_against_its_noise_free_twin(sims, sim_09):
    clean, m_clean = sim_09
    tracked = datasets.track(clean, 1009)   # = datasets.reaches(tracked=True)[9]
    m = smooth(tracked, n_t=tracked.n_frames)
    truth = np.stack([at_s(f - f[0], m.s) for f in clean.frames])
    # 0.5-1 mm noise, 13 frames without their tip. Measured: 0.22 % RMS from
    # the twin's points, 0.20 % from the twin's own smoothing (Legendre degree
    # 7: 3.1 % and 18.9 %); the goal is 0.5 %, and the bound leaves 35 %.
    assert rms_pct(m.positions, truth, m_clean.arm_length) < 0.3
    assert rms_pct(m.positions, m_clean.positions, m_clean.arm_length) < 0.3
    assert set(m.short_frames.tolist()) == lost_tips(tracked, clean)
    assert np.all(m.positions[:, 0] == 0.0) and m.base_swing_deg < 1e-9


# ---------------------------------------------------------------------------
# Invariances and rescale


def test_invariant_to_time_offset_and_per_frame_translation(small_reach):
    rng = np.random.default_rng(3)
    moved = Demonstration(small_reach.times + 7.5,
                          [f + rng.normal(size=3) for f in small_reach.frames])
    a, b = smooth(small_reach, degree=5), smooth(moved, degree=5)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-12)
    assert b.duration == pytest.approx(a.duration)


def test_rotation_equivariant(small_reach):
    q, _ = np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))
    rotated = Demonstration(small_reach.times, [f @ q.T for f in small_reach.frames])
    a, b = smooth(small_reach, degree=5), smooth(rotated, degree=5)
    np.testing.assert_allclose(b.positions, a.positions @ q.T, atol=1e-12)
    assert b.residual_rms_pct == pytest.approx(a.residual_rms_pct, rel=1e-9)


def test_rescale(small_reach):
    plain = smooth(small_reach, degree=5)
    scaled = smooth(small_reach, degree=5, arm_length=0.05)
    assert scaled.arm_length == pytest.approx(0.05, rel=1e-12)
    assert scaled.scale == pytest.approx(0.05 / plain.arm_length, rel=1e-12)
    np.testing.assert_allclose(scaled.positions, plain.positions * scaled.scale, atol=1e-15)
    np.testing.assert_allclose(scaled.lengths(), plain.lengths() * scaled.scale, rtol=1e-12)
    assert scaled.residual_rms_pct == pytest.approx(plain.residual_rms_pct, rel=1e-9)
    assert scaled.residual_max_pct == pytest.approx(plain.residual_max_pct, rel=1e-9)


# ---------------------------------------------------------------------------
# Arguments


@pytest.mark.parametrize("kwargs, match", [
    ({"n_s": 2}, "n_s"),
    ({"n_t": 2}, "n_t"),
    ({"degree": 0}, "degree"),
    ({"degree": 30}, "degree.*frames"),
    ({"degree": 30, "basis": "legendre"}, "degree.*frames"),
    ({"degree": "auto"}, "degree='auto'.*legendre"),
    ({"base": "bogus"}, "base"),
    ({"basis": "fourier"}, "basis"),
    ({"knots": 0}, "knots"),
    ({"knots": (4, 0)}, r"knots \(in t\)"),
    ({"knots": (4, 5, 6)}, "knots"),
    ({"knots": "many"}, "knots"),
    ({"knots": 8, "basis": "legendre"}, "knots applies to basis='bspline'"),
    ({"knots": (1, 4), "degree": 1}, "knots.*along s"),
    ({"penalty": -1.0}, "penalty"),
    ({"penalty": (0.1, -2.0)}, r"penalty \(lambda_t\)"),
    ({"penalty": "gcv"}, "penalty must be 'auto' or 'cv'"),
    ({"penalty": 0.1, "basis": "legendre"}, "penalty applies to basis='bspline'"),
    ({"arm_length": 0.0}, "arm_length"),
    ({"arm_length": -1.0}, "arm_length"),
])
def test_bad_arguments(small_reach, kwargs, match):
    with pytest.raises(ValueError, match=match):
        smooth(small_reach, **kwargs)


def test_degree_needs_enough_points():
    frames = [np.column_stack([np.linspace(0, 1, n), np.zeros(n), np.zeros(n)])
              for n in (12, 5, 12, 12, 12, 12, 12, 12, 12, 12)]
    demo = Demonstration(np.arange(10.0), frames)
    for basis in ("bspline", "legendre"):
        with pytest.raises(ValueError, match="degree.*fewest points.*5"):
            smooth(demo, degree=5, basis=basis)
        assert smooth(demo, degree=4, basis=basis).degree == 4


@pytest.mark.parametrize("kwargs", [{"n_s": 3.0}, {"degree": "7"}, {"arm_length": "1"}, {"knots": 4.5},
                                    {"penalty": [0.1, "x"]}])
def test_wrong_types(small_reach, kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        smooth(small_reach, **kwargs)


def test_demo_must_be_a_demonstration(small_reach):
    with pytest.raises(TypeError, match="demo"):
        smooth(small_reach.to_padded()[1])


# ---------------------------------------------------------------------------
# ArmMotion


def test_arm_motion_by_hand():
    s = np.linspace(0, 1, 5)
    angles = np.radians([0.0, 10.0, 25.0])
    pos = np.stack([np.column_stack([np.sin(a) * s, np.zeros(5), np.cos(a) * s]) * 0.3
                    for a in angles])
    m = ArmMotion(pos, 2.0)
    np.testing.assert_allclose(m.lengths(), 0.3)
    assert m.arm_length == pytest.approx(0.3)
    assert m.base_swing_deg == pytest.approx(25.0)
    np.testing.assert_allclose(m.times, [0.0, 1.0, 2.0])
    assert "arm_length=0.3" in repr(m)
    with pytest.raises(ValueError, match="origin"):
        ArmMotion(pos + 1e-9, 2.0)
    with pytest.raises(ValueError, match="positions"):
        ArmMotion(pos[..., :2], 2.0)
    with pytest.raises(ValueError, match="basis"):
        ArmMotion(pos, 2.0, basis="fourier")


# ---------------------------------------------------------------------------
# Large recordings and the settings chosen by the data


def test_chunked_fit_equals_one_block(small_reach):
    """Runs of frames of a few hundred points give the fit of one block, to round-off."""
    from octoskill import smoothing
    rng = np.random.default_rng(4)
    counts = rng.integers(20, 40, 30)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    s = rng.uniform(0, 1, counts.sum())
    t = np.repeat(np.linspace(0, 1, 30), counts)
    y = rng.normal(size=(counts.sum(), 3))
    for base in BASES:
        one = _Surface(7, base, np.array([1.0, 0.2]))
        many = _Surface(7, base, np.array([1.0, 0.2]))
        m1, s1 = _fit(one, s, t, y, starts, base != "free", chunk=10**9)
        m2, s2 = _fit(many, s, t, y, starts, base != "free", chunk=100)
        assert len(smoothing._chunks(counts, 100)) > 5
        # Random data far from any surface: coefficients up to about 30, and the
        # two summation orders differ by 7e-13 of that (measured).
        tol = 1e-11 * np.abs(one.coef).max()
        np.testing.assert_allclose(many.coef, one.coef, rtol=0, atol=tol)
        np.testing.assert_allclose(m2, m1, rtol=0, atol=1e-11)
        np.testing.assert_allclose(s2, s1, rtol=0, atol=1e-11)
        # ... and the least-squares solution itself (numpy's SVD solver on the whole design).
        a = one.design(s, t)
        if base == "free":
            ref = np.linalg.lstsq(a, y, rcond=None)[0]
            np.testing.assert_allclose(one.coef, ref, rtol=0, atol=tol)


def test_spline_sums_by_runs_of_frames(small_reach, monkeypatch):
    """The B-spline fit's per-frame sums taken by runs of a few frames give the same surface."""
    from octoskill import smoothing
    whole = smooth(small_reach, penalty=0.01)
    monkeypatch.setattr(smoothing, "_CHUNK_POINTS", 100)
    assert len(smoothing._chunks(small_reach.n_points)) > 5  # the patched size is the one used
    np.testing.assert_allclose(smooth(small_reach, penalty=0.01).positions, whole.positions, rtol=0, atol=1e-13)


def test_chunks_cover_whole_frames():
    from octoskill.smoothing import _chunks
    counts = np.array([5, 7, 300, 2, 2, 9])
    parts = _chunks(counts, 10)
    # Whole frames up to 10 points; a frame larger than that is a run of its own.
    assert [(f.start, f.stop) for f, _ in parts] == [(0, 1), (1, 2), (2, 3), (3, 5), (5, 6)]
    assert [(p.start, p.stop) for _, p in parts] == [(0, 5), (5, 12), (12, 312), (312, 316), (316, 325)]


def test_b_spline_rows():
    """Each point's degree + 1 non-zero B-splines, where scipy's full design matrix has them."""
    from octoskill.smoothing import _knot_vector, _matrix
    x = np.array([0.0, 0.03, 0.5, 0.77, 1.0])
    knots = _knot_vector(6, 3)
    vals, first = _rows(x, knots, 3)
    dense = _matrix(x, knots, 3)
    for i in range(len(x)):
        np.testing.assert_array_equal(dense[i, first[i]:first[i] + 4], vals[i])
        assert dense[i].sum() == pytest.approx(1.0) and np.count_nonzero(dense[i]) <= 4


def test_large_grid(small_reach):
    """Grids above 50 x 50 go through smoothing, the link chain and DS-GMR like any other."""
    m = smooth(small_reach, n_s=120, n_t=80, degree=5)
    assert m.positions.shape == (80, 120, 3)
    small = smooth(small_reach, n_s=7, n_t=11, degree=5)
    # The same surface: the coarse grid's points lie on the fine one's where they meet.
    np.testing.assert_allclose(m.positions[::79, ::119], small.positions[::10, ::6], atol=1e-15)
    chain = o.decompose(m)
    assert chain.x.shape == (80, 119, 4)
    np.testing.assert_allclose(chain.positions(), m.positions, atol=1e-12)
    rep = o.DSGMR(n_components=6, random_state=0).fit(chain).reproduce()
    assert rep.x.shape == (80, 119, 4)
    np.testing.assert_array_equal(rep.positions()[0], chain.positions()[0])  # starts where the arm starts
    tr = o.transfer(chain, o.StiffFlop(), random_state=0)
    assert tr.problem.n_t == 80
    # The "tip" extraction puts the robot's tip on the arm's at every time step: the solver's
    # tolerance (measured 6e-10 of the arm length at most).
    assert np.linalg.norm(tr.robot.tip(tr.params) - tr.octopus_tips, axis=1).max() < 1e-6 * tr.octopus.arm_length


def _truth_rms_pct(m, arm_length=0.2):
    """RMS distance of a smoothed synthetic reach from the noise-free arm at the same s, %."""
    true_pos, true_arc = _reach_shapes(m.t, arm_length)
    truth = np.stack([
        np.column_stack([np.interp(m.s * a[-1], a, p[:, c]) for c in range(3)])
        for p, a in zip(true_pos, true_arc)])
    return 100 * np.sqrt(np.mean(np.sum((m.positions - truth) ** 2, axis=2))) / arm_length


def test_penalty_chosen_by_the_data(reach, motions):
    """penalty="auto" (REML) and "cv" record what they tried and give exactly the fit of their choice."""
    m = motions["clamped"]
    assert min(m.reml_scores, key=m.reml_scores.get) == m.penalty and m.cv_scores is None
    # REML's criterion rises on either side of the choice along both axes (a minimum, not an edge).
    lam_s, lam_t = m.penalty
    for other in [(lam_s * 10**d, lam_t) for d in (-0.5, 0.5)] + [(lam_s, lam_t * 10**d) for d in (-0.5, 0.5)]:
        key = min(m.reml_scores, key=lambda k: abs(np.log10(k[0] / other[0])) + abs(np.log10(k[1] / other[1])))
        assert m.reml_scores[key] > 0
    np.testing.assert_array_equal(smooth(reach, penalty=m.penalty).positions, m.positions)
    cv = smooth(reach, penalty="cv")
    assert cv.reml_scores is None and min(cv.cv_scores, key=cv.cv_scores.get) == cv.penalty
    # Held-out frames' RMS error, % of the arm length: at the noise floor
    # (about 1.1 % with the first point's noise, measured 1.06 %).
    assert 0.9 < min(cv.cv_scores.values()) < 1.3
    np.testing.assert_array_equal(smooth(reach, penalty=cv.penalty).positions, cv.positions)
    # On this reach both choose (0.1, 1): 0.265 % from the truth.
    assert _truth_rms_pct(m) < 0.3 and _truth_rms_pct(cv) < 0.3


def test_penalty_follows_the_noise():
    """No noise: a far smaller penalty than with 6 mm noise, and closer to the truth than Legendre's degree 7."""
    kw = dict(n_frames=40, n_points=50)
    clean = smooth(synthetic_reach(seed=0, noise=0.0, dropout=False, **kw))
    noisy = smooth(synthetic_reach(seed=0, noise=0.006, **kw))
    assert clean.penalty[1] < 1e-2 * noisy.penalty[1]
    seven = smooth(synthetic_reach(seed=0, noise=0.0, dropout=False, **kw), basis="legendre")
    # Measured: penalties (1e-7, 1e-6) and (0.32, 0.32); 0.0006 % from the
    # truth, Legendre degree 7 0.18 %.
    assert _truth_rms_pct(clean) < 0.1 * _truth_rms_pct(seven)


def test_auto_degree_records_its_choice(reach):
    m = smooth(reach, basis="legendre", degree="auto")
    assert m.cv_scores is not None and m.degree in m.cv_scores
    assert m.degree == min(m.cv_scores, key=m.cv_scores.get)
    degrees = sorted(m.cv_scores)
    assert degrees[0] == 3 and degrees == list(range(3, degrees[-1] + 1))
    # Scores fall steeply from degree 3 (1.2 %, the bend flattened) to a floor
    # at the noise (0.66 % measured on seed 0); the search stops two degrees
    # past the best.
    assert m.cv_scores[3] > 1.5 * m.cv_scores[m.degree]
    assert degrees[-1] <= m.degree + 2
    # The chosen degree's result is exactly what asking for it gives.
    np.testing.assert_array_equal(m.positions, smooth(reach, basis="legendre", degree=m.degree).positions)
    assert smooth(reach, basis="legendre").cv_scores is None


def test_auto_degree_follows_the_noise():
    """No noise: the highest degree tried, far closer to the truth; more noise, a lower degree."""
    kw = dict(n_frames=40, n_points=50)  # small: each "auto" tries up to 13 degrees
    fit = dict(basis="legendre", degree="auto")
    clean = smooth(synthetic_reach(seed=0, noise=0.0, dropout=False, **kw), **fit)
    seven_clean = smooth(synthetic_reach(seed=0, noise=0.0, dropout=False, **kw), basis="legendre", degree=7)
    # Measured: degree 15, 0.002 % from the truth against 0.18 % for degree 7.
    assert clean.degree == 15
    assert _truth_rms_pct(clean) < 0.1 * _truth_rms_pct(seven_clean)
    tracked = smooth(synthetic_reach(seed=0, **kw), **fit)
    noisy = smooth(synthetic_reach(seed=0, noise=0.006, **kw), **fit)
    # Measured: 1 mm noise -> degree 6, 6 mm -> 5, and at 6 mm 1.64 % from the
    # truth against 1.93 % for degree 7 (which fits part of the noise).
    assert noisy.degree < tracked.degree < 7
    seven_noisy = smooth(synthetic_reach(seed=0, noise=0.006, **kw), basis="legendre", degree=7)
    assert _truth_rms_pct(noisy) < 0.95 * _truth_rms_pct(seven_noisy)


def test_auto_degree_bad_input():
    with pytest.raises(TypeError, match="degree"):
        smooth(synthetic_reach(seed=0, n_frames=20, n_points=30), degree="best")
    # A recording too small for the usual degrees gets one it allows.
    tiny = synthetic_reach(seed=0, n_frames=6, n_points=5, dropout=False)
    m = smooth(tiny, basis="legendre", degree="auto")
    assert max(m.cv_scores) <= 3 and m.degree <= 3
    # ... and so does the B-spline surface (one knot interval along s, two in time).
    m = smooth(tiny)
    assert m.knots == (1, 2) and np.all(np.isfinite(m.positions))
