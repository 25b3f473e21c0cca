"""The mistakes recordings are made with: each gives a message that says what is wrong and how to fix it.

Every case is a file written the way a user might get it wrong, read
through the Python API (``load_demonstration``) and through the command line
(``octoskill demo --data FILE``: one line on stderr; exit code 2 for an
error, 0 with a warning line for a mistake octoskill repairs or only
suspects). ``python tests/test_mistakes.py`` prints the table of mistakes
(input, message, exit code) that the README's "Mistakes" section shows.
"""

from __future__ import annotations

import re
import sys
import warnings

import numpy as np
import octoskill as o
import pytest
from octoskill.cli import main
from octoskill.data import RecordingWarning


def _reach():
    # Small enough that a whole `octoskill demo` takes about a second.
    return o.synthetic_reach(seed=0, n_frames=30, n_points=40)


def _as_stored(times, frames):
    """A Demonstration holding exactly what a file would hold (no checks, no reordering)."""
    return o.Demonstration(times, frames, order="base-to-tip", check=False)


def _second_arm(d):
    # A neighbouring arm 0.1 m away whose points the tracker appended to this one's.
    return [np.concatenate([f, f + [0.1, 0.0, 0.0]]) for f in d.frames]


def _interleaved(d):
    return [np.stack([f, f + [0.05, 0.0, 0.0]], axis=1).reshape(-1, 3) for f in d.frames]


def _repeated(d):
    frames = [f.copy() for f in d.frames]
    frames[4] = np.repeat(frames[4], 2, axis=0)      # every point twice in a row
    frames[9] = np.concatenate([frames[9], frames[9]])  # the frame written twice
    return frames


def _csv_text(times, frames, order="txyz"):
    idx = ["txyz".index(c) for c in order]
    rows = [",".join(order)]
    for t, f in zip(times, frames):
        for p in f:
            vals = [t, *p]
            rows.append(",".join(repr(float(vals[i])) for i in idx))
    return "\n".join(rows) + "\n"


# name -> (writer(path) -> None, what the user wrote, expected: ("warning"|"error"|"ok", regex))
def _write_npz(demo):
    return lambda path: o.save_demonstration(demo, path, overwrite=True)


def _write_arrays(t, points):
    def write(path):
        with open(path, "wb") as fh:
            np.savez(fh, t=t, points=points)
    return write


def _write_text(text):
    return lambda path: path.write_text(text)


def cases():
    d = _reach()
    out = {
        "tip_to_base": (".npz", _write_npz(_as_stored(d.times, [f[::-1] for f in d.frames])),
                        "points stored tip to base",
                        ("warning", r"stored tip to base.*first point.*moves.*reversed")),
        "millimetres": (".npz", _write_npz(_as_stored(d.times, [1000 * f for f in d.frames])),
                        "coordinates in millimetres",
                        ("warning", r"arm is 2\d\d(\.\d+)? m long.*millimetres.*divide them by 1000")),
        "milliseconds": (".npz", _write_npz(_as_stored(1000 * d.times, d.frames)),
                         "times in milliseconds",
                         ("warning", r"lasts 1000 s.*milliseconds, divide it by 1000")),
        "repeated_points": (".npz", _write_npz(_as_stored(d.times, _repeated(d))),
                            "a frame with repeated points (each point twice; a frame written twice)",
                            ("warning", r"frames\[4, 9\] \(2 of 30\) repeat points.*dropped")),
        "columns_named_xyzt": (".csv", _write_text(_csv_text(d.times, d.frames, "xyzt")),
                               "CSV columns x,y,z,t, named so in the header", ("ok", "")),
        "columns_xyzt_under_txyz": (".csv",
                                    _write_text("t,x,y,z\n" + _csv_text(d.times, d.frames, "xyzt")
                                                .split("\n", 1)[1]),
                                    "CSV columns x,y,z,t under the header t,x,y,z",
                                    ("error", r"line \d+: t decreases.*column 'z' is in time order")),
        "no_header": (".csv", _write_text(_csv_text(d.times, d.frames).split("\n", 1)[1]),
                      "CSV without its header line",
                      ("error", r"first line must be the header 't,x,y,z'.*add the header line")),
        "second_arm": (".npz", _write_npz(_as_stored(d.times, _second_arm(d))),
                       "a second arm's points appended to each frame",
                       ("error", r"jump far along the arm.*second arm")),
        "interleaved_arms": (".npz", _write_npz(_as_stored(d.times, _interleaved(d))),
                             "two arms' points interleaved",
                             ("error", r"zigzag.*two arms interleaved")),
        "time_repeats": (".npz", _write_arrays(np.r_[d.times[:5], d.times[4:-1]], d.to_padded()[1]),
                         "a frame time repeated", ("error", r"times\[5\] = 0\.1379310345 follows")),
    }
    return out


CASES = cases()


def _load(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        demo = o.load_demonstration(path)
    return demo, [str(w.message) for w in caught if issubclass(w.category, RecordingWarning)]


@pytest.mark.parametrize("name", sorted(CASES))
def test_python_api(tmp_path, name):
    suffix, write, _, (kind, pattern) = CASES[name]
    path = tmp_path / f"{name}{suffix}"
    write(path)
    if kind == "error":
        with pytest.raises(ValueError, match=pattern) as info:
            o.load_demonstration(path)
        msg = str(info.value)
        assert msg.startswith(str(path)) and "\n" not in msg
        assert "np.float64" not in msg
        return
    demo, messages = _load(path)
    if kind == "ok":
        assert messages == []
    else:
        assert len(messages) == 1 and re.search(pattern, messages[0]), messages
        assert messages[0].startswith(str(path)) and "np.float64" not in messages[0]


def test_repairs_give_the_right_recording(tmp_path):
    """What octoskill repairs comes out exactly as the recording should have been."""
    d = _reach()
    for name in ("tip_to_base", "repeated_points", "columns_named_xyzt"):
        suffix, write, _, _ = CASES[name]
        path = tmp_path / f"{name}{suffix}"
        write(path)
        demo, _ = _load(path)
        np.testing.assert_array_equal(demo.times, d.times)
        for a, b in zip(demo.frames, d.frames):
            np.testing.assert_array_equal(a, b)
    # The suspected unit mistakes are left as they are (only the user knows).
    demo, _ = _load(_written(tmp_path, "millimetres"))
    np.testing.assert_array_equal(demo.frames[3], 1000 * d.frames[3])


def _written(tmp_path, name):
    suffix, write, _, _ = CASES[name]
    path = tmp_path / f"{name}{suffix}"
    write(path)
    return path


def test_tip_to_base_smooths_like_the_original():
    """The reversed recording, once reversed back, smooths to the same arm (it used to fail in decompose)."""
    d = _reach()
    with pytest.warns(RecordingWarning, match="tip to base"):
        rev = o.Demonstration(d.times, [f[::-1] for f in d.frames])
    np.testing.assert_array_equal(o.smooth(rev).positions, o.smooth(d).positions)
    # Declared order: no guessing, no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        declared = o.Demonstration(d.times, [f[::-1] for f in d.frames], order="tip-to-base")
    np.testing.assert_array_equal(declared.frames[7], d.frames[7])


def test_clean_recordings_raise_nothing():
    """The checks stay quiet on recordings that are right, noisy or not, with tracker losses or not."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for seed in range(3):
            o.synthetic_reach(seed=seed)
            o.synthetic_reach(seed=seed, noise=0.003)
            o.synthetic_reach(seed=seed, noise=0.0, dropout=False)
            # Noise larger than the spacing of the points (a high-speed tracker's 500 points).
            o.synthetic_reach(seed=seed, n_frames=20, n_points=500)


def test_an_occluded_stretch_is_not_a_second_arm():
    """A tracker that loses a tenth of the arm in the middle leaves a gap, not an error."""
    d = _reach()
    frames = [np.delete(f, np.s_[15:19], axis=0) for f in d.frames]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        o.Demonstration(d.times, frames)


@pytest.mark.parametrize("name", sorted(CASES))
def test_cli(tmp_path, capsys, name):
    suffix, write, _, (kind, pattern) = CASES[name]
    path = _written(tmp_path, name)
    rc = main(["demo", "--data", str(path), "--out", str(tmp_path / "out"), "--runs", "1",
               "--iterations", "1", "--no-figures", "--quiet"])
    err = capsys.readouterr().err
    lines = err.splitlines()
    if kind == "error":
        assert rc == 2
        assert len(lines) == 1 and lines[0].startswith("octoskill: error: ") and re.search(pattern, lines[0])
        assert not (tmp_path / "out").exists()
    else:
        assert rc == 0, err
        want = [] if kind == "ok" else [f"octoskill: warning: {path}"]
        assert [ln[:len(want[0])] for ln in lines] == want if want else lines == [], err
        if kind == "warning":
            assert re.search(pattern, lines[0])


def table() -> str:
    """The table of mistakes: input, message, exit code of ``octoskill demo --data FILE``."""
    import contextlib
    import io
    import tempfile
    from pathlib import Path

    rows = ["| mistake in the recording | what octoskill says | exit code |", "|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for name, (suffix, write, what, _) in CASES.items():
            path = Path(tmp) / f"rec{suffix}"
            write(path)
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                rc = main(["demo", "--data", str(path), "--out", str(Path(tmp) / name), "--runs", "1",
                           "--iterations", "1", "--no-figures", "--quiet"])
            msg = err.getvalue().strip().replace(str(path), "FILE") or "(none: read as intended)"
            rows.append(f"| {what} | {msg.replace('|', '/')} | {rc} |")
    return "\n".join(rows)



def test_numbers_in_messages_are_numbers():
    """numpy scalars in a message read as the number, not as np.float64(...)."""
    with pytest.raises(TypeError) as info:
        o.synthetic_reach(seed=np.float64(0.5))
    assert str(info.value) == "seed must be an integer, got 0.5"
    with pytest.raises(ValueError) as info:
        o.smooth(o.synthetic_reach(n_frames=10, n_points=20), base=np.float64(1.5))
    assert "got 1.5" in str(info.value) and "np." not in str(info.value)
    with pytest.raises(TypeError) as info:
        o.sweep({"dsgmr.kp": [600.0]}, seeds=[np.float64(0.5)])
    assert "got [0.5]" in str(info.value)


if __name__ == "__main__":
    sys.stdout.write(table() + "\n")
