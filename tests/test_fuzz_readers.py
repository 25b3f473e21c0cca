"""Fuzzing the readers: random and corrupted files give a correct load or a clear error, nothing else.

Every reader of a file a user hands octoskill (``load_demonstration`` for
``.npz``, ``.csv`` and ``.mat``; ``DSGMR.load`` and ``RobotPolicy.load`` for
saved models) gets files that hypothesis writes: random arrays and text,
and valid files truncated, bit-flipped, overwritten in places, with keys
dropped or renamed, arrays of another dtype, or an array header that claims
a huge shape. A reader must either load the file or raise ``ValueError`` /
``FileNotFoundError`` whose message names the file; any other exception (or
a crash of the interpreter) fails the test.

``EXAMPLES`` counts the examples each reader ran; run with ``-s`` to see
them printed at the end of the module.
"""

from __future__ import annotations

import collections
import functools
import io
import os
import struct
import tempfile
import warnings
import zipfile

import numpy as np
import octoskill as o
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

EXAMPLES: collections.Counter = collections.Counter()
# Enough to walk every branch of each reader (truncation inside the zip
# directory, the member headers, the data; flips in the npy header and the
# checksum), few enough to keep the module near 10 s.
FUZZ = settings(max_examples=80, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\nfuzzed examples per reader: " + ", ".join(f"{k} {v}" for k, v in sorted(EXAMPLES.items())))


def _demo():
    return o.synthetic_reach(seed=1, n_frames=12, n_points=15)


def _valid_bytes(suffix: str) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"valid{suffix}")
        o.save_demonstration(_demo(), path)
        with open(path, "rb") as fh:
            return fh.read()


VALID = {s: _valid_bytes(s) for s in (".npz", ".csv", ".mat")}


@functools.lru_cache(maxsize=1)
def _model_files():
    """A saved DSGMR model and a saved RobotPolicy, as bytes (not a fixture: hypothesis would print them)."""
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        chain = o.decompose(o.smooth(_demo(), n_s=10, n_t=12, degree=5))
        o.DSGMR(n_components=3, random_state=0).fit(chain).save(tmp / "model.npz")
        tr = o.transfer(chain, o.StiffFlop(), random_state=0)
        o.RobotPolicy.from_transfer(tr).save(tmp / "policy.npz")
        return {"DSGMR": (tmp / "model.npz").read_bytes(), "RobotPolicy": (tmp / "policy.npz").read_bytes()}


def _outcome(reader, data: bytes, suffix: str, label: str):
    """Write ``data``, read it with ``reader``; return the object or None after a clear error."""
    EXAMPLES[label] += 1
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"fuzzed-file{suffix}")
        with open(path, "wb") as fh:
            fh.write(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return reader(path)
            except (ValueError, FileNotFoundError) as exc:
                message = f"{exc} {getattr(exc, 'filename', '') or ''}"
                assert "fuzzed-file" in message, f"{type(exc).__name__} without the file name: {exc}"
                return None


# ---------------------------------------------------------------------------
# Corruptions of valid bytes


@st.composite
def corrupted(draw, data: bytes):
    """A valid file truncated, bit-flipped, overwritten in a slice, or with bytes inserted."""
    mode = draw(st.sampled_from(["truncate", "flip", "overwrite", "insert"]))
    n = len(data)
    if mode == "truncate":
        return data[:draw(st.integers(0, n - 1))]
    buf = bytearray(data)
    if mode == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, n - 1))
            buf[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(buf)
    i = draw(st.integers(0, n - 1))
    junk = draw(st.binary(min_size=1, max_size=64))
    if mode == "overwrite":
        buf[i:i + len(junk)] = junk
        return bytes(buf[:n])
    return bytes(buf[:i]) + junk + bytes(buf[i:])


def _members(data: bytes) -> dict:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {name: z.read(name) for name in z.namelist()}


def _zip(members: dict) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return out.getvalue()


def _npy(array) -> bytes:
    out = io.BytesIO()
    np.save(out, array, allow_pickle=False)
    return out.getvalue()


def _huge_npy(shape, dtype="<f8") -> bytes:
    """An .npy member whose header claims ``shape`` but which holds 16 bytes of data."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)}).encode("latin1")
    header += b" " * (63 - (10 + len(header)) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + b"\0" * 16


@st.composite
def edited_archive(draw, data: bytes):
    """An .npz with one member dropped, renamed, replaced by another dtype or shape, or a huge header."""
    members = _members(data)
    names = sorted(members)
    name = draw(st.sampled_from(names))
    mode = draw(st.sampled_from(["drop", "rename", "dtype", "shape", "huge", "pickle", "extra"]))
    if mode == "drop":
        del members[name]
    elif mode == "rename":
        members[name[:-4] + "_x.npy"] = members.pop(name)
    elif mode == "dtype":
        members[name] = _npy(draw(st.sampled_from([np.array(["text"] * 3), np.zeros(3, np.complex128),
                                                    np.zeros(3, bool), np.array(7, np.int8),
                                                    np.zeros((2, 2), np.float32)])))
    elif mode == "shape":
        members[name] = _npy(np.zeros(draw(st.lists(st.integers(0, 4), max_size=4)), dtype=float))
    elif mode == "huge":
        members[name] = _huge_npy(draw(st.sampled_from([(10**12,), (2**31, 2**31), (10**6, 10**6, 3),
                                                         (2**62,)])))
    elif mode == "pickle":
        # An object array needs pickle to load; readers load without it.
        out = io.BytesIO()
        np.save(out, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        members[name] = out.getvalue()
    else:
        members["zzz.npy"] = _npy(np.arange(3.0))
    return _zip(members)


# ---------------------------------------------------------------------------
# Demonstrations


def _load(path):
    demo = o.load_demonstration(path)
    assert isinstance(demo, o.Demonstration) and demo.n_frames >= 3
    assert all(np.isfinite(f).all() and f.shape[1] == 3 and len(f) >= 3 for f in demo.frames)
    return demo


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".mat"])
@FUZZ
@given(data=st.data())
def test_corrupted_recordings(suffix, data):
    _outcome(_load, data.draw(corrupted(VALID[suffix])), suffix, f"load_demonstration {suffix} corrupted")


@FUZZ
@given(data=st.data())
def test_edited_npz_recordings(data):
    _outcome(_load, data.draw(edited_archive(VALID[".npz"])), ".npz", "load_demonstration .npz edited")


_DTYPES = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128, np.uint16])


@FUZZ
@given(t=hnp.arrays(_DTYPES, hnp.array_shapes(min_dims=0, max_dims=3, max_side=6)),
       points=hnp.arrays(_DTYPES, hnp.array_shapes(min_dims=0, max_dims=4, max_side=6)),
       suffix=st.sampled_from([".npz", ".mat"]))
def test_random_arrays(t, points, suffix):
    out = io.BytesIO()
    if suffix == ".npz":
        np.savez(out, t=t, points=points)
    else:
        from scipy.io import savemat
        savemat(out, {"t": t, "points": points})
    _outcome(_load, out.getvalue(), suffix, f"load_demonstration {suffix} random arrays")


_TOKENS = st.sampled_from(["0", "1", "0.5", "-2e-3", "nan", "inf", "-inf", "", " ", "abc", "1e400",
                           " 3 ", '"4"', "0x10", "1_0", "١", "+1", "--1"])
_HEADERS = st.sampled_from(["t,x,y,z", "x,y,z,t", "T, X, Y, Z", "t,x,y", "t,x,y,z,w", "", "0,0,0,0",
                            "\ufefft,x,y,z", "t;x;y;z"])


@FUZZ
@given(header=_HEADERS,
       rows=st.lists(st.lists(_TOKENS, min_size=2, max_size=5), max_size=40),
       blank=st.booleans(), crlf=st.booleans())
def test_random_csv(header, rows, blank, crlf):
    lines = [header] + [",".join(r) for r in rows]
    if blank:
        lines.insert(len(lines) // 2, "")
    text = ("\r\n" if crlf else "\n").join(lines)
    _outcome(_load, text.encode("utf-8"), ".csv", "load_demonstration .csv random text")


@FUZZ
@given(frames=st.lists(st.integers(3, 8), min_size=3, max_size=8), seed=st.integers(0, 2**32 - 1),
       order=st.sampled_from(["txyz", "xyzt", "zyxt"]))
def test_valid_csv_loads_exactly(frames, seed, order):
    """Well-formed CSV in any column order loads to exactly the numbers written."""
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 1.0, len(frames)))
    pts = [np.cumsum(rng.normal(size=(n, 3)), axis=0) for n in frames]
    lines = [",".join(order)]
    for t, f in zip(times, pts):
        for p in f:
            vals = dict(zip("xyz", p.tolist()), t=float(t))
            lines.append(",".join(repr(vals[c]) for c in order))
    demo = _outcome(lambda path: o.load_demonstration(path, check=False), ("\n".join(lines) + "\n").encode(),
                    ".csv", "load_demonstration .csv valid")
    assert demo is not None
    np.testing.assert_array_equal(demo.times, times)
    for a, b in zip(demo.frames, pts):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------
# Saved models


def _load_model(kind):
    def read(path):
        obj = getattr(o, kind).load(path)
        assert isinstance(obj, getattr(o, kind))
        return obj
    return read


@pytest.mark.parametrize("kind", ["DSGMR", "RobotPolicy"])
@FUZZ
@given(data=st.data())
def test_corrupted_models(kind, data):
    raw = _model_files()[kind]
    got = _outcome(_load_model(kind), data.draw(corrupted(raw)), ".npz", f"{kind}.load corrupted")
    # A change that the archive and the checksum both miss is a change of nothing.
    if got is not None:
        EXAMPLES[f"{kind}.load corrupted, still loaded"] += 1


@pytest.mark.parametrize("kind", ["DSGMR", "RobotPolicy"])
@FUZZ
@given(data=st.data())
def test_edited_models(kind, data):
    got = _outcome(_load_model(kind), data.draw(edited_archive(_model_files()[kind])), ".npz",
                   f"{kind}.load edited")
    assert got is None  # every edit changes an array or a key the checksum covers


@pytest.mark.parametrize("kind", ["DSGMR", "RobotPolicy"])
def test_models_load_and_read_back(kind):
    """The unfuzzed files load (so the errors above are about the fuzzing, not the fixture)."""
    assert _outcome(_load_model(kind), _model_files()[kind], ".npz", f"{kind}.load valid") is not None
