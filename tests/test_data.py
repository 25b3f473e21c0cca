"""Demonstration container, file formats and the synthetic reach."""

import os

import numpy as np
import pytest
from octoskill import data as data_module
from octoskill.data import Demonstration, load_demonstration, save_demonstration, synthetic_reach

FORMATS = [".npz", ".csv", ".mat"]


@pytest.fixture(scope="module")
def small_demo():
    # Varying point counts, a short frame or two and interior drops.
    return synthetic_reach(seed=3, n_frames=20, n_points=40)


@pytest.fixture(scope="module")
def clean_reach():
    return synthetic_reach(seed=0, noise=0.0, dropout=False)


def assert_same(a, b):
    assert a.n_frames == b.n_frames
    np.testing.assert_array_equal(a.times, b.times)
    for fa, fb in zip(a.frames, b.frames):
        np.testing.assert_array_equal(fa, fb)


# ---------------------------------------------------------------------------
# Demonstration


def test_demonstration_basic():
    frames = [np.zeros((3, 3)), np.ones((5, 3)), np.full((4, 3), 2.0)]
    demo = Demonstration([0.0, 0.5, 1.5], frames, name="x")
    assert demo.n_frames == 3
    np.testing.assert_array_equal(demo.n_points, [3, 5, 4])
    assert demo.duration == 1.5
    frames[1][0, 0] = 99.0  # the demonstration holds copies
    assert demo.frames[1][0, 0] == 1.0
    assert "'x'" in repr(demo) and "3 frames" in repr(demo) and "3-5 points" in repr(demo)


def test_nan_rows_are_dropped_anywhere():
    frame = np.arange(15.0).reshape(5, 3)
    frame[2, 1] = np.nan  # interior, one coordinate only
    demo = Demonstration([0, 1, 2], [frame, frame[:4], np.ones((3, 3))])
    np.testing.assert_array_equal(demo.frames[0], frame[[0, 1, 3, 4]])
    np.testing.assert_array_equal(demo.n_points, [4, 3, 3])


@pytest.mark.parametrize("times, frames, match", [
    ([0, 1], [np.zeros((3, 3))] * 2, "times"),
    ([0, 1, 1], [np.zeros((3, 3))] * 3, "strictly increasing"),
    ([0, 2, 1], [np.zeros((3, 3))] * 3, "strictly increasing"),
    ([0, np.nan, 2], [np.zeros((3, 3))] * 3, "times"),
    ([0, 1, 2], [np.zeros((3, 3))] * 2, "one array per time"),
    ([0, 1, 2], [np.zeros((3, 3)), np.zeros((3, 2)), np.zeros((3, 3))], r"frames\[1\]"),
    ([0, 1, 2], [np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((3, 3))], r"frames\[1\].*3 points"),
    ([0, 1, 2], [np.zeros((3, 3)), np.zeros((3, 3)), [[0, 0, 0], [1, 1, 1], [np.nan] * 3]],
     r"frames\[2\].*3 points"),
    ([0, 1, 2], [np.zeros((3, 3)), np.full((3, 3), np.inf), np.zeros((3, 3))], r"frames\[1\]"),
])
def test_demonstration_rejects(times, frames, match):
    with pytest.raises(ValueError, match=match):
        Demonstration(times, frames)


def test_demonstration_type_errors():
    with pytest.raises(TypeError, match="frames"):
        Demonstration([0, 1, 2], 5)
    with pytest.raises(TypeError, match="name"):
        Demonstration([0, 1, 2], [np.zeros((3, 3))] * 3, name=3)


def test_padded_round_trip(small_demo):
    t, points = small_demo.to_padded()
    counts = small_demo.n_points
    assert points.shape == (small_demo.n_frames, counts.max(), 3)
    for k, n in enumerate(counts):
        assert np.isnan(points[k, n:]).all() and np.isfinite(points[k, :n]).all()
    assert_same(Demonstration.from_padded(t, points), small_demo)


# ---------------------------------------------------------------------------
# Files


@pytest.mark.parametrize("suffix", FORMATS)
def test_file_round_trip_is_exact(tmp_path, small_demo, suffix):
    assert len(set(small_demo.n_points)) > 1  # varying counts are exercised
    path = tmp_path / f"demo{suffix}"
    assert save_demonstration(small_demo, path) == path
    back = load_demonstration(path)
    assert_same(back, small_demo)
    assert back.name == path.name
    assert sorted(os.listdir(tmp_path)) == [path.name]  # no temporary left


@pytest.mark.parametrize("suffix", FORMATS)
def test_padded_file_layout(tmp_path, small_demo, suffix):
    """The stored arrays are the documented ones (not just self-consistent)."""
    path = tmp_path / f"demo{suffix}"
    save_demonstration(small_demo, path)
    t, points = small_demo.to_padded()
    if suffix == ".npz":
        with np.load(path) as z:
            np.testing.assert_array_equal(z["t"], t)
            np.testing.assert_array_equal(z["points"], points)
    elif suffix == ".mat":
        from scipy.io import loadmat
        m = loadmat(path)
        np.testing.assert_array_equal(m["t"].ravel(), t)
        np.testing.assert_array_equal(m["points"], points)
    else:
        lines = path.read_text().splitlines()
        assert lines[0] == "t,x,y,z"
        rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
        assert len(rows) == small_demo.n_points.sum()
        np.testing.assert_array_equal(rows[:, 1:], np.concatenate(small_demo.frames))
        np.testing.assert_array_equal(np.unique(rows[:, 0]), t)


def test_load_padded_npz_with_interior_gap(tmp_path):
    points = np.random.default_rng(0).normal(size=(4, 6, 3))
    points[1, 2] = np.nan       # interior gap
    points[2, 4:] = np.nan      # short frame
    path = tmp_path / "gap.npz"
    np.savez(path, t=np.arange(4.0), points=points)
    demo = load_demonstration(path)
    np.testing.assert_array_equal(demo.n_points, [6, 5, 4, 6])
    np.testing.assert_array_equal(demo.frames[1], points[1, [0, 1, 3, 4, 5]])


def test_csv_frames_are_runs_of_equal_t(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("t,x,y,z\n0,0,0,0\n0,1,0,0\n0,2,0,0\n"
                    "0.5,0,0,0\n0.5,0,1,0\n0.5,0,2,0\n0.5,0,3,0\n"
                    "1,0,0,0\n1,0,0,1\n1,0,0,2\n\n")
    demo = load_demonstration(path)
    np.testing.assert_array_equal(demo.times, [0, 0.5, 1])
    np.testing.assert_array_equal(demo.n_points, [3, 4, 3])
    np.testing.assert_array_equal(demo.frames[1][:, 1], [0, 1, 2, 3])


def test_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        load_demonstration(path)


def test_bad_suffix(tmp_path, small_demo):
    path = tmp_path / "demo.txt"
    path.write_text("t,x,y,z\n")
    with pytest.raises(ValueError, match=r"demo\.txt.*\.npz"):
        load_demonstration(path)
    with pytest.raises(ValueError, match=r"demo\.json"):
        save_demonstration(small_demo, tmp_path / "demo.json")
    assert os.listdir(tmp_path) == ["demo.txt"]


CSV_CASES = {
    "wrong header": ("t,x,y\n0,1,2\n", "header"),
    "extra column": ("t,x,y,z\n0,1,2,3\n0,1,2,3,4\n", "line 3.*4 values"),
    "bad number": ("t,x,y,z\n0,1,2,3\n0,1,abc,3\n", "line 3.*'abc'"),
    "nan everywhere": ("t,x,y,z\n0,nan,nan,nan\n1,nan,nan,nan\n2,nan,nan,nan\n", "all NaN"),
    "single frame": ("t,x,y,z\n0,0,0,0\n0,1,0,0\n0,2,0,0\n", "at least 3 frames"),
    "time goes back": ("t,x,y,z\n" + "".join(f"{t},{i},0,0\n" for t in (0, 1, 0.5) for i in range(3)),
                       "line 8.*time order"),
    "empty": ("", "empty"),
    "header only": ("t,x,y,z\n", "no data"),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv(tmp_path, case):
    text, match = CSV_CASES[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_demonstration(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message


def _write_npz(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _write_mat(path, **arrays):
    from scipy.io import savemat
    savemat(path, arrays)


ARRAY_CASES = {
    "missing key": ({"t": np.arange(3.0)}, "missing 'points'"),
    "wrong key": ({"time": np.arange(3.0), "points": np.zeros((3, 4, 3))}, "missing 't'"),
    "nan everywhere": ({"t": np.arange(3.0), "points": np.full((3, 4, 3), np.nan)}, "all NaN"),
    "single frame": ({"t": np.zeros(1), "points": np.zeros((1, 4, 3))}, "at least 3 frames"),
    "bad shape": ({"t": np.arange(3.0), "points": np.zeros((3, 4, 2))}, r"\(T, P, 3\)"),
    "length mismatch": ({"t": np.arange(4.0), "points": np.zeros((3, 4, 3))}, "4 frames"),
}


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
@pytest.mark.parametrize("case", sorted(ARRAY_CASES))
def test_bad_arrays(tmp_path, suffix, case):
    arrays, match = ARRAY_CASES[case]
    path = tmp_path / f"bad{suffix}"
    (_write_npz if suffix == ".npz" else _write_mat)(path, **arrays)
    with pytest.raises(ValueError, match=match) as info:
        load_demonstration(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_not_an_archive(tmp_path, suffix):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(b"this is not a binary array file at all\n" * 4)
    with pytest.raises(ValueError, match="junk") as info:
        load_demonstration(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("suffix", FORMATS)
def test_no_overwrite_without_flag(tmp_path, small_demo, suffix):
    path = tmp_path / f"demo{suffix}"
    save_demonstration(small_demo, path)
    before = path.read_bytes()
    other = synthetic_reach(seed=4, n_frames=5, n_points=10)
    with pytest.raises(FileExistsError, match=f"demo\\{suffix}"):
        save_demonstration(other, path)
    assert path.read_bytes() == before
    save_demonstration(other, path, overwrite=True)
    assert_same(load_demonstration(path), other)
    assert os.listdir(tmp_path) == [path.name]


def test_failed_write_leaves_nothing(tmp_path, small_demo, monkeypatch):
    def broken(demo, fh):
        fh.write(b"half a file")
        raise RuntimeError("disk full")
    monkeypatch.setitem(data_module._WRITERS, ".npz", broken)
    path = tmp_path / "demo.npz"
    with pytest.raises(RuntimeError, match="disk full"):
        save_demonstration(small_demo, path)
    assert os.listdir(tmp_path) == []
    # An existing file survives a failed overwrite untouched.
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        save_demonstration(small_demo, path, overwrite=True)
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["demo.npz"]


def test_save_argument_errors(tmp_path, small_demo):
    with pytest.raises(TypeError, match="demo"):
        save_demonstration("not a demo", tmp_path / "x.npz")
    with pytest.raises(FileNotFoundError, match="no_such_dir"):
        save_demonstration(small_demo, tmp_path / "no_such_dir" / "x.npz")


# ---------------------------------------------------------------------------
# Synthetic reach


def test_synthetic_reproducible_per_seed():
    a, b, c = (synthetic_reach(seed=s, n_frames=30, n_points=40) for s in (7, 7, 8))
    assert_same(a, b)
    assert a.name == "synthetic reach (seed=7)"
    assert not (np.array_equal(a.n_points, c.n_points)
                and all(np.array_equal(x, y) for x, y in zip(a.frames, c.frames)))
    # The noise differs between seeds, the underlying arm does not.
    quiet = [synthetic_reach(seed=s, n_frames=30, n_points=40, noise=0.0, dropout=False)
             for s in (7, 8)]
    assert_same(*quiet)


def test_synthetic_dropout_and_noise():
    demo = synthetic_reach(seed=1)
    clean = synthetic_reach(seed=1, noise=0.0, dropout=False)
    counts = demo.n_points
    assert counts.min() >= 94 and counts.max() <= 105 and len(set(counts)) > 5
    np.testing.assert_array_equal(clean.n_points, 100)
    # Frames that lost their tip: the last point is far from the true tip.
    true_tips = np.array([f[-1] for f in clean.frames])
    gaps = np.linalg.norm(np.array([f[-1] for f in demo.frames]) - true_tips, axis=1)
    n_short = int((gaps > 0.02 * 0.2).sum())
    assert 5 <= n_short <= 30
    # Tracking noise of the requested size on complete frames (base points).
    bases = np.array([f[0] for f in demo.frames])
    assert 0.0007 < bases.std() < 0.0013


def _base_tangents(demo):
    """Second-order one-sided difference at the base of every frame."""
    out = []
    for f in demo.frames:
        t = -3 * f[0] + 4 * f[1] - f[2]
        out.append(t / np.linalg.norm(t))
    return np.array(out)


def test_synthetic_base_clamped(clean_reach):
    for f in clean_reach.frames:
        np.testing.assert_array_equal(f[0], 0.0)
    tangents = _base_tangents(clean_reach)
    angles = np.degrees(np.arccos(np.clip(tangents @ tangents[0], -1, 1)))
    assert angles.max() < 0.1
    # A tilted base: no world axis is special.
    assert np.abs(tangents[0]).max() < 0.9
    # ... while the tip swings through tens of degrees.
    tips = np.array([f[-1] - f[-2] for f in clean_reach.frames])
    tips /= np.linalg.norm(tips, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(tips @ tips[0], -1, 1))).max() > 60


def _arc(frame):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(frame, axis=0), axis=1))])


def test_synthetic_elongation(clean_reach):
    lengths = np.array([_arc(f)[-1] for f in clean_reach.frames])
    assert abs(lengths[0] - 0.2) < 1e-4
    assert 1.15 < lengths[-1] / lengths[0] < 1.40
    assert np.all(np.diff(lengths) > -1e-9)


def _bend_point(frame, arm_length=0.2, level=1.0):
    """Arc length where the curvature (rad per arm length) first exceeds ``level``."""
    seg = np.diff(frame, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    unit = seg / lengths[:, None]
    turn = np.arccos(np.clip((unit[1:] * unit[:-1]).sum(1), -1, 1))
    kappa = turn / (0.5 * (lengths[1:] + lengths[:-1])) * arm_length
    arc = _arc(frame)[1:-1]
    above = np.flatnonzero(kappa > level)
    if above.size == 0 or above[0] == 0:
        return np.nan
    j = above[0]
    w = (level - kappa[j - 1]) / (kappa[j] - kappa[j - 1])
    return (arc[j - 1] + w * (arc[j] - arc[j - 1])) / _arc(frame)[-1]


def test_synthetic_bend_travels_base_to_tip(clean_reach):
    bend = np.array([_bend_point(f) for f in clean_reach.frames])
    seen = np.isfinite(bend)
    assert seen[:80].all()
    bend = bend[seen]
    assert bend[0] < 0.2 and bend.max() > 0.9
    assert np.all(np.diff(bend) > -0.005)  # it only moves outwards
    # Bell-shaped progress: slow at the start, fastest mid-reach.
    rate = np.diff(bend)
    assert rate[:5].max() < 0.1 * rate.max()
    assert 0.25 < np.argmax(rate) / len(clean_reach.frames) < 0.75


def test_synthetic_starts_and_ends_at_rest(clean_reach):
    frames = np.array(clean_reach.frames)  # dropout off: all frames alike
    dt = np.diff(clean_reach.times)[:, None]
    speed = np.linalg.norm(np.diff(frames, axis=0), axis=2) / dt   # (T-1, P)
    tip = speed[:, -1]
    assert tip[0] < 0.02 * tip.max() and tip[-1] < 0.02 * tip.max()
    peak = int(np.argmax(tip))
    assert 0.3 < peak / len(tip) < 0.7
    # Unimodal: rises to the peak, then falls (bell-shaped).
    assert np.all(np.diff(tip[:peak + 1]) > -1e-9) and np.all(np.diff(tip[peak:]) < 1e-9)
    assert speed[0].max() < 0.02 * speed.max() and speed[-1].max() < 0.02 * speed.max()


def test_synthetic_nearly_planar_but_3d(clean_reach):
    points = np.concatenate(clean_reach.frames)
    sv = np.linalg.svd(points - points.mean(0), compute_uv=False) / np.sqrt(len(points))
    out_of_plane = sv[2] / 0.2
    assert 5e-4 < out_of_plane < 0.02
    bends = [_bend_point(f) for f in clean_reach.frames]
    path = np.array([np.array([np.interp(b * _arc(f)[-1], _arc(f), f[:, c]) for c in range(3)])
                     for b, f in zip(bends, clean_reach.frames) if np.isfinite(b)])
    sv = np.linalg.svd(path - path.mean(0), compute_uv=False)
    assert sv[2] < 0.01 * sv[0]


def test_synthetic_scales_with_arguments():
    demo = synthetic_reach(seed=2, n_frames=12, n_points=30, duration=2.5, arm_length=0.5,
                           noise=0.0, dropout=False)
    assert demo.n_frames == 12 and set(demo.n_points) == {30}
    np.testing.assert_allclose(demo.times[[0, -1]], [0.0, 2.5])
    assert abs(_arc(demo.frames[0])[-1] - 0.5) < 1e-3


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"n_frames": 2}, ValueError, "n_frames"),
    ({"n_points": 2}, ValueError, "n_points"),
    ({"duration": 0.0}, ValueError, "duration"),
    ({"arm_length": -1.0}, ValueError, "arm_length"),
    ({"noise": -0.1}, ValueError, "noise"),
    ({"seed": -1}, ValueError, "seed"),
    ({"seed": "a"}, TypeError, "seed"),
    ({"n_frames": 10.5}, TypeError, "n_frames"),
    ({"dropout": "yes"}, TypeError, "dropout"),
])
def test_synthetic_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        synthetic_reach(**kwargs)
