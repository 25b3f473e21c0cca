"""octoskill.datasets: the shipped simulated reaches load as documented."""

import subprocess
import sys

import numpy as np
import octoskill as o
import pytest
from octoskill import datasets as D


@pytest.fixture(scope="module")
def clean():
    return D.reaches()


@pytest.fixture(scope="module")
def tracked():
    return D.reaches(tracked=True)


def _distance_to_curve(points, curve, n_dense=20):
    """Distance of each point to the polyline ``curve`` refined n_dense times per segment."""
    w = np.linspace(0.0, 1.0, n_dense, endpoint=False)
    dense = (curve[:-1, None] * (1 - w)[:, None] + curve[1:, None] * w[:, None]).reshape(-1, 3)
    dense = np.vstack([dense, curve[-1]])
    return np.sqrt(((points[:, None] - dense[None]) ** 2).sum(axis=2).min(axis=1))


def test_reaches_shapes_and_names(clean):
    assert len(clean) == 16
    assert [d.name for d in clean] == [f"sim-{i:02d}" for i in range(16)]
    for d in clean:
        assert isinstance(d, o.Demonstration)
        assert d.n_frames == 100 and set(d.n_points) == {100}
        assert d.times[0] == 0.0 and 0.5 < d.duration < 2.0
        length = np.linalg.norm(np.diff(d.frames[0], axis=0), axis=1).sum()
        assert 0.1 < length < 0.35  # metres: an arm of order 0.2 m
        assert np.abs(d.frames[0][0]).max() < 1e-7  # base at the origin (float32 storage)


def test_reaches_vary_as_documented(clean):
    params = D.reach_params()
    assert len(params) == 16
    start = np.array([p["start_phase"] for p in params])
    elongation = np.array([p["elongation"] for p in params])
    sharp = np.array([p["bend_sharpness"] for p in params])
    assert (start > 0).sum() >= 4 and (elongation >= 0.8).sum() >= 4 and (sharp >= 15).sum() >= 3
    # The recorded motion shows it: reaches recorded from the onset start at
    # rest (first step of any point measured below 0.7 um: the wave starts
    # with zero speed and acceleration), the others already move (0.12 mm for
    # start_phase 0.1, 0.4-3.2 mm for 0.15-0.3).
    first_step = np.array([np.linalg.norm(d.frames[1] - d.frames[0], axis=1).max() for d in clean])
    assert first_step[start == 0].max() < 1e-5
    assert first_step[start > 0].min() > 5e-5
    # Elongation: the arm grows by about the integrated rest strain when asked
    # and keeps its length (within 1.5 %) when not.
    growth = np.array([np.linalg.norm(np.diff(d.frames[-1], axis=0), axis=1).sum()
                       / np.linalg.norm(np.diff(d.frames[0], axis=0), axis=1).sum() for d in clean])
    assert np.abs(growth[elongation == 0] - 1.0).max() < 0.015
    assert growth[elongation >= 0.8].min() > 1.15


def test_tracked_variants_are_noisy_twins(clean, tracked):
    assert [t.name for t in tracked] == [f"{d.name} (tracked)" for d in clean]
    counts = np.concatenate([t.n_points for t in tracked])
    assert counts.min() >= 85 and counts.max() <= 115 and len(set(counts)) > 20
    short, rms = 0, []
    for d, t in zip(clean, tracked):
        np.testing.assert_array_equal(d.times, t.times)
        for fc, ft in zip(d.frames, t.frames):
            lc = np.linalg.norm(np.diff(fc, axis=0), axis=1).sum()
            # Distance of the tip point from the clean tip: a frame that lost
            # its distal 10-20 % ends 0.1-0.2 arm lengths short of it.
            short += np.linalg.norm(ft[-1] - fc[-1]) > 0.05 * lc
        # The points lie on their clean twin up to the noise: the distance to
        # the curve is the noise across the arm (2 of 3 components), RMS
        # sqrt(2) sigma with sigma in 0.5-1 mm.
        dist = np.concatenate([_distance_to_curve(ft, fc) for fc, ft in zip(d.frames[::10], t.frames[::10])])
        rms.append(np.sqrt((dist**2).mean()))
    rms = np.array(rms)
    assert rms.min() > 0.85 * np.sqrt(2) * 0.5e-3 and rms.max() < 1.15 * np.sqrt(2) * 1.0e-3
    # About 15 % of the 1,600 frames lose their tip.
    assert 0.08 < short / 1600 < 0.25


def test_tracked_variants_are_deterministic(tracked):
    again = D.reaches(tracked=True)
    for a, b in zip(tracked, again):
        for fa, fb in zip(a.frames, b.frames):
            np.testing.assert_array_equal(fa, fb)


def test_target_family():
    fam = D.target_family()
    assert len(fam.demos) == 16 and fam.targets.shape == (16, 3) and fam.grid.shape == (16, 2)
    assert [d.name for d in fam.demos] == [f"target-{i:02d}" for i in range(16)]
    np.testing.assert_allclose(fam.base_rotation, D.BASE_ROTATION)
    np.testing.assert_array_equal(fam.interior, [5, 6, 9, 10])
    # A regular 4 x 4 grid of (plane, extent).
    assert len(np.unique(fam.grid[:, 0])) == 4 and len(np.unique(fam.grid[:, 1])) == 4
    # Targets are the clean reaches' final tips in the base frame (float32 storage).
    tips = np.array([d.frames[-1][-1] for d in fam.demos]) @ fam.base_rotation
    np.testing.assert_allclose(tips, fam.targets, atol=1e-6)
    # One arm: every physical parameter but the two varied is the same.
    params = D.reach_params("targets")
    for name in params[0]:
        if name not in ("plane", "reach_extent"):
            assert len({p[name] for p in params}) == 1, name
    # Neighbours on the grid are 28-54 mm apart (0.2 m arm).
    grid = np.stack(np.meshgrid(np.unique(fam.grid[:, 1]), np.unique(fam.grid[:, 0]), indexing="ij"), -1)
    order = [int(np.flatnonzero((fam.grid[:, 0] == g[1]) & (fam.grid[:, 1] == g[0]))[0])
             for g in grid.reshape(-1, 2)]
    t = fam.targets[order].reshape(4, 4, 3)
    gaps = np.concatenate([np.linalg.norm(np.diff(t, axis=0), axis=2).ravel(),
                           np.linalg.norm(np.diff(t, axis=1), axis=2).ravel()])
    assert gaps.min() > 0.028 and gaps.max() < 0.054


def test_target_family_tracked():
    fam, noisy = D.target_family(), D.target_family(tracked=True)
    np.testing.assert_array_equal(fam.targets, noisy.targets)
    assert [d.name for d in noisy.demos] == [f"{d.name} (tracked)" for d in fam.demos]
    tips = np.array([d.frames[-1][-1] for d in noisy.demos]) @ noisy.base_rotation
    # A tracked tip lies within noise of the target unless the frame lost it.
    assert np.median(np.linalg.norm(tips - fam.targets, axis=1)) < 0.004


def test_bad_arguments():
    with pytest.raises(TypeError, match="tracked"):
        D.reaches(tracked="yes")
    with pytest.raises(ValueError, match="family"):
        D.reach_params("nope")
    with pytest.raises(ValueError, match="n_points"):
        D.track(D.reaches()[0], n_points=(2, 10))
    with pytest.raises(ValueError, match="loss_rate"):
        D.track(D.reaches()[0], loss_rate=1.5)


def test_loading_needs_no_simulator_and_import_stays_lazy():
    code = ("import sys, octoskill; assert 'octoskill.datasets' not in sys.modules; "
            "assert 'octoskill.simulate' not in sys.modules; import octoskill.datasets as D; "
            "D.reaches(tracked=True); D.target_family(); assert 'elastica' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
