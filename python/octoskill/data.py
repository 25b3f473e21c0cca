"""Arm demonstrations: the container, its file formats and a synthetic reach.

A demonstration is what a tracker delivers: at each of ``T`` time steps, a
list of Cartesian points along the arm, ordered from the base to the tip.
The number of points may differ from frame to frame (trackers lose points,
most often at the tip), so frames are kept as a list of ``(P_f, 3)`` arrays
rather than one rectangular array.

File formats (chosen by suffix):

``.npz``
    ``t`` shape ``(T,)`` in seconds; ``points`` shape ``(T, P, 3)`` in
    metres, base to tip, rows of NaN where a frame has fewer than ``P``
    points.
``.csv``
    Header ``t,x,y,z``; one row per point; frames in time order, the points
    of a frame base to tip. A frame is a run of consecutive rows with the
    same ``t``.
``.mat``
    MATLAB file with the same variables as the ``.npz``.
"""

from __future__ import annotations

import csv
import errno
import io
import os
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ._files import atomic_write
from ._validation import as_float_array, check_choice, check_float, check_int, one_line
from .persistence import ARCHIVE_ERRORS, check_npz_members

__all__ = [
    "Demonstration",
    "RecordingWarning",
    "load_demonstration",
    "save_demonstration",
    "synthetic_reach",
]

_SUFFIXES = (".npz", ".csv", ".mat")
_ORDERS = ("auto", "base-to-tip", "tip-to-base")


class RecordingWarning(UserWarning):
    """A recording looks mistaken (units, point order, repeated points) but can be used.

    Raised as a warning by :class:`Demonstration` and
    :func:`load_demonstration`; the message says what was found and how to
    fix the file. Filter it with ``warnings.simplefilter("ignore", RecordingWarning)``.
    """


class Demonstration:
    """A recorded (or simulated) arm motion: points along the arm over time.

    Parameters
    ----------
    times : array_like, shape (n_frames,)
        Frame times in seconds, finite and strictly increasing; at least 3.
    frames : sequence of array_like, each shape (n_points_f, 3)
        Points along the arm in metres, base to tip, one array per frame.
        Rows containing NaN are missing points and are dropped; every frame
        must keep at least 3 points. The point count may vary per frame.
    name : str, optional
        Free-form label used in reports.
    order : {"auto", "base-to-tip", "tip-to-base"}
        Order of the points in a frame. "auto" (default) takes them as base
        to tip unless the recording says otherwise: if the first point of
        the frames moves over the recording while the last one stays put
        (a fixed base stored last), every frame is reversed, with a
        :class:`RecordingWarning`. "tip-to-base" reverses every frame.
    check : bool
        Look for the mistakes recordings are made with and say so: a
        :class:`RecordingWarning` for lengths that look like millimetres or
        centimetres, times that look like milliseconds and points repeated
        within a frame (dropped); a ``ValueError`` for a frame that holds
        points of more than one arm (a jump far longer than the spacing of
        its points, or points alternating between two curves). Frames with
        fewer than 8 points and recordings of fewer than 5 frames are too
        small for these checks and are not judged.

    Attributes
    ----------
    times : ndarray, shape (n_frames,)
        Frame times in seconds.
    frames : list of ndarray, each shape (n_points_f, 3)
        Finite points of each frame, base to tip (copies of the input).
    name : str or None
        The label given.
    """

    def __init__(self, times, frames, name: str | None = None, *, order: str = "auto",
                 check: bool = True):
        order = check_choice(order, "order", _ORDERS)
        if not isinstance(check, bool):
            raise TypeError(f"check must be True or False, got {type(check).__name__}")
        times = as_float_array(times, "times", ndim=1).copy()
        if times.size < 3:
            raise ValueError(f"times must hold at least 3 frames, got {times.size}")
        steps = np.diff(times)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0))
            raise ValueError(
                f"times must be strictly increasing, but times[{k + 1}] = {times[k + 1]:.10g} "
                f"follows times[{k}] = {times[k]:.10g}")
        if isinstance(frames, (str, bytes)):
            raise TypeError("frames must be a sequence of (n_points, 3) arrays")
        try:
            frames = list(frames)
        except TypeError:
            raise TypeError(
                f"frames must be a sequence of (n_points, 3) arrays, got {type(frames).__name__}"
            ) from None
        if len(frames) != times.size:
            raise ValueError(
                f"frames must hold one array per time ({times.size}), got {len(frames)}")
        clean = []
        for k, frame in enumerate(frames):
            arr = as_float_array(frame, f"frames[{k}]", shape=(None, 3), allow_nan=True)
            # Boolean indexing copies, so the caller's arrays are never shared.
            arr = arr[~np.isnan(arr).any(axis=1)]
            if arr.shape[0] < 3:
                raise ValueError(
                    f"frames[{k}] must have at least 3 points (after dropping rows with NaN), "
                    f"got {arr.shape[0]}")
            clean.append(arr)
        if name is not None and not isinstance(name, str):
            raise TypeError(f"name must be a string or None, got {type(name).__name__}")
        if order == "tip-to-base":
            clean = [f[::-1].copy() for f in clean]
        if check:
            clean = _drop_repeated_points(clean)
            _check_one_arm(clean)
        if order == "auto" and _looks_tip_to_base(clean):
            clean = [f[::-1].copy() for f in clean]
        if check:
            _check_units(times, clean)
        self.times = times
        self.frames = clean
        self.name = name

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return len(self.frames)

    @property
    def n_points(self) -> np.ndarray:
        """Number of points in each frame, ndarray of int, shape (n_frames,)."""
        return np.array([f.shape[0] for f in self.frames], dtype=np.intp)

    @property
    def duration(self) -> float:
        """Time from the first to the last frame, in seconds."""
        return float(self.times[-1] - self.times[0])

    def to_padded(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the frames as one NaN-padded array.

        Returns
        -------
        t : ndarray, shape (n_frames,)
            Frame times in seconds.
        points : ndarray, shape (n_frames, max_points, 3)
            Points base to tip; frames with fewer than ``max_points`` points
            are padded at the end with rows of NaN.
        """
        counts = self.n_points
        points = np.full((self.n_frames, int(counts.max()), 3), np.nan)
        for k, frame in enumerate(self.frames):
            points[k, : frame.shape[0]] = frame
        return self.times.copy(), points

    @classmethod
    def from_padded(cls, t, points, name: str | None = None, **kwargs) -> Demonstration:
        """Build a demonstration from a NaN-padded array.

        Parameters
        ----------
        t : array_like, shape (n_frames,)
            Frame times in seconds.
        points : array_like, shape (n_frames, max_points, 3)
            Points base to tip. A row with any NaN is a missing point and is
            dropped, wherever it is (trailing padding or an interior gap).
        name : str, optional
            Label.
        **kwargs
            ``order`` and ``check``, as for :class:`Demonstration`.
        """
        t = as_float_array(t, "t", ndim=1)
        points = as_float_array(points, "points", shape=(t.size, None, 3), allow_nan=True)
        return cls(t, list(points), name=name, **kwargs)

    def __repr__(self) -> str:
        counts = self.n_points
        span = f"{counts.min()}" if counts.min() == counts.max() else f"{counts.min()}-{counts.max()}"
        label = "" if self.name is None else f"{self.name!r}, "
        return (f"Demonstration({label}{self.n_frames} frames, {span} points per frame, "
                f"{self.duration:.4g} s)")


# ---------------------------------------------------------------------------
# The mistakes recordings are made with

# Checks that judge the shape of a frame need enough points for a median
# spacing to mean something, and the point-order check enough frames.
_CHECK_MIN_POINTS = 8
_CHECK_MIN_FRAMES = 5
# A jump between consecutive points is "another arm" when it is longer than
# this many median spacings of its frame and than this fraction of the rest
# of the frame. A tracker that loses a stretch of points leaves a gap of
# (lost points + 1) spacings, so only losses of a fifth of the arm come close.
_JUMP_SPACINGS = 20.0
_JUMP_FRACTION = 0.2
# Points alternating between two curves: each step is long, while every
# second point is close. On one noisy curve the median step is at most twice
# half the median two-step (2 when noise dominates the spacing, 1 without).
_ZIGZAG = 4.0
# The first point moves at least this fraction of the arm while the last
# moves less than _FIXED_END times as much: a fixed base stored last.
_MOVING_END = 0.05
_FIXED_END = 0.2
# An octopus arm or a continuum robot is 0.05-2 m long and reaches in about
# a second; in millimetres (centimetres) it is 1000 (100) times longer.
_LONGEST_ARM_M = 5.0
_LONGEST_RECORDING_S = 60.0


def _warn(message: str) -> None:
    # stacklevel 4: the caller of Demonstration(...) (or of load_demonstration).
    warnings.warn(message, RecordingWarning, stacklevel=4)


def _frame_list(indices, n_frames) -> str:
    shown = ", ".join(str(int(k)) for k in indices[:5])
    more = f" and {len(indices) - 5} more" if len(indices) > 5 else ""
    return f"frames[{shown}{more}] ({len(indices)} of {n_frames})"


def _drop_repeated_points(frames):
    """Drop exact repeats of a point within a frame (keeping the first), with a warning.

    Trackers and exports repeat points (a point twice in a row, a frame
    written twice); a repeat adds nothing but breaks the ordering from base
    to tip. Frames with fewer than 3 distinct points are left to the checks
    that reject them.
    """
    out, hit, dropped = [], [], 0
    for k, f in enumerate(frames):
        # Cheap screen: exact repeats of a point repeat its x.
        if len(f) < 4 or np.unique(f[:, 0]).size == len(f):
            out.append(f)
            continue
        _, first = np.unique(f, axis=0, return_index=True)
        if first.size == len(f) or first.size < 3:
            out.append(f)
            continue
        out.append(f[np.sort(first)])
        hit.append(k)
        dropped += len(f) - first.size
    if hit:
        _warn(f"{_frame_list(hit, len(frames))} repeat points ({dropped} repeats in all: the same "
              "point more than once in a frame, e.g. a frame written twice); the repeats were dropped")
    return out


def _check_one_arm(frames) -> None:
    """Refuse frames that hold the points of more than one arm (see :class:`Demonstration`)."""
    jumps, zigzags = [], []
    for k, f in enumerate(frames):
        if len(f) < _CHECK_MIN_POINTS:
            continue
        steps = np.linalg.norm(np.diff(f, axis=0), axis=1)
        spacing = float(np.median(steps))
        j = int(np.argmax(steps))
        rest = float(steps.sum() - steps[j])
        if steps[j] > _JUMP_SPACINGS * spacing and steps[j] > _JUMP_FRACTION * rest:
            jumps.append((k, j, float(steps[j]), spacing))
            continue
        half_two = 0.5 * float(np.median(np.linalg.norm(f[2:] - f[:-2], axis=1)))
        if spacing > _ZIGZAG * half_two:
            zigzags.append((k, spacing, half_two))
    how = "store one arm per recording, base to tip (in Python, check=False loads it as it is)"
    if jumps:
        k, j, jump, spacing = jumps[0]
        raise ValueError(
            f"{_frame_list([x[0] for x in jumps], len(frames))} jump far along the arm: frames[{k}] "
            f"jumps {jump:.3g} m between points {j} and {j + 1}, while its points are {spacing:.3g} m "
            f"apart; are points of a second arm (or object) mixed in? {how}")
    if zigzags:
        k, spacing, half_two = zigzags[0]
        raise ValueError(
            f"{_frame_list([x[0] for x in zigzags], len(frames))} zigzag: in frames[{k}] consecutive "
            f"points are {spacing:.3g} m apart but every second point only {2 * half_two:.3g} m; are the "
            f"points of two arms interleaved? {how}")


def _rough_length(frame) -> float:
    """Length of a frame's polyline through at most 20 of its points, metres.

    Chords between neighbouring noisy points add the noise to the length
    (a 0.2 m arm of 100 points with 1 mm noise measures 0.31 m); chords
    between points 5 % of the arm apart add a few percent.
    """
    pick = np.linspace(0, len(frame) - 1, min(len(frame), 20)).round().astype(np.intp)
    return float(np.linalg.norm(np.diff(frame[pick], axis=0), axis=1).sum())


def _end_spread(points) -> float:
    """Median distance of one end's points (n_frames, 3) from their median position."""
    return float(np.median(np.linalg.norm(points - np.median(points, axis=0), axis=1)))


def _looks_tip_to_base(frames) -> bool:
    """Whether the base (fixed) was stored last; warns and returns True if so."""
    if len(frames) < _CHECK_MIN_FRAMES:
        return False
    first = _end_spread(np.array([f[0] for f in frames]))
    last = _end_spread(np.array([f[-1] for f in frames]))
    length = float(np.median([_rough_length(f) for f in frames]))
    if not (first > _MOVING_END * length and last < _FIXED_END * first):
        return False
    _warn(f"the points look stored tip to base: over the recording the first point of the frames "
          f"moves {first:.3g} m (median distance from its median position) and the last only "
          f"{last:.3g} m, for an arm {length:.3g} m long; every frame was reversed to run base to tip. "
          "Store the points base to tip (in Python, order='base-to-tip' keeps them as stored)")
    return True


def _check_units(times, frames) -> None:
    """Warn when lengths look like millimetres or centimetres, or times like milliseconds."""
    length = float(np.median([_rough_length(f) for f in frames]))
    if length > _LONGEST_ARM_M:
        unit, factor = ("millimetres", 1000) if length > 10 * _LONGEST_ARM_M else ("centimetres", 100)
        _warn(f"the arm is {length:.4g} m long: the coordinates look like {unit}, and octoskill "
              f"reads metres; divide them by {factor}")
    duration = float(times[-1] - times[0])
    if duration > _LONGEST_RECORDING_S:
        step = float(np.median(np.diff(times)))
        _warn(f"the recording lasts {duration:.4g} s (a frame every {step:.4g} s), and a reach about a "
              "second: if t is in milliseconds, divide it by 1000")


# ---------------------------------------------------------------------------
# Files


def _path_and_suffix(path) -> tuple[Path, str]:
    try:
        path = Path(os.fspath(path))
    except TypeError:
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}") from None
    suffix = path.suffix.lower()
    if suffix not in _SUFFIXES:
        raise ValueError(
            f"{path}: unknown file type {path.suffix or '(no suffix)'!r}; "
            f"expected one of {', '.join(_SUFFIXES)}")
    return path, suffix


def _from_arrays(path: Path, t, points, name, **kwargs) -> Demonstration:
    """Check the ``t`` / ``points`` pair read from ``path`` and build the demo."""
    t = np.asarray(t)
    points = np.asarray(points)
    for key, arr in (("t", t), ("points", points)):
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise ValueError(f"{path}: {key!r} must hold real numbers, got dtype {arr.dtype}")
    # MATLAB has no 1-D arrays: a time vector comes back as (T, 1) or (1, T).
    if t.ndim == 2 and 1 in t.shape:
        t = t.ravel()
    if t.ndim != 1:
        raise ValueError(f"{path}: 't' must have shape (T,), got {t.shape}")
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"{path}: 'points' must have shape (T, P, 3), got {points.shape}")
    if points.shape[0] != t.size:
        raise ValueError(
            f"{path}: 't' has {t.size} frames but 'points' has {points.shape[0]}")
    points = points.astype(np.float64)
    if t.size and (points.size == 0 or np.isnan(points).all()):
        raise ValueError(f"{path}: no valid points ('points' is empty or all NaN)")
    return _build(path, t, list(points), name, **kwargs)


def _build(path: Path, t, frames, name, **kwargs) -> Demonstration:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            demo = Demonstration(t, frames, name=name, **kwargs)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}: {one_line(exc)}") from None
    for w in caught:
        if issubclass(w.category, RecordingWarning):
            # stacklevel 4: the caller of load_demonstration.
            warnings.warn(f"{path}: {w.message}", RecordingWarning, stacklevel=4)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return demo


def _load_npz(path: Path, name, **kwargs) -> Demonstration:
    try:
        if zipfile.is_zipfile(path):
            check_npz_members(path)
        data = np.load(path, allow_pickle=False)
    except (ValueError, *ARCHIVE_ERRORS) as exc:
        msg = one_line(exc)
        if msg.startswith(str(path)):
            raise ValueError(msg) from None
        raise ValueError(f"{path}: not a readable .npz archive ({msg})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        # Bad file content, not a bad argument: ValueError, as for all formats.
        raise ValueError(f"{path}: not an .npz archive (a single array was found)")  # noqa: TRY004
    with data:
        missing = [k for k in ("t", "points") if k not in data.files]
        if missing:
            raise ValueError(
                f"{path}: missing {', '.join(map(repr, missing))}; an .npz demonstration holds "
                f"'t' and 'points', found {', '.join(map(repr, data.files)) or 'nothing'}")
        try:
            t, points = data["t"], data["points"]
        except (ValueError, *ARCHIVE_ERRORS) as exc:
            raise ValueError(f"{path}: cannot read arrays ({one_line(exc)})") from None
    return _from_arrays(path, t, points, name, **kwargs)


def _load_mat(path: Path, name, **kwargs) -> Demonstration:
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    try:
        data = loadmat(path)
    except (MatReadError, ValueError, TypeError, EOFError, NotImplementedError, IndexError,
            KeyError, OverflowError, OSError, MemoryError, zlib.error) as exc:
        # (OSError: scipy's stream reader on a truncated file; MemoryError: a
        # corrupted header that claims a huge array.)
        raise ValueError(f"{path}: not a readable MATLAB file ({one_line(exc)})") from None
    found = [k for k in data if not k.startswith("__")]
    missing = [k for k in ("t", "points") if k not in data]
    if missing:
        raise ValueError(
            f"{path}: missing {', '.join(map(repr, missing))}; a .mat demonstration holds the "
            f"variables 't' and 'points', found {', '.join(map(repr, found)) or 'nothing'}")
    return _from_arrays(path, data["t"], data["points"], name, **kwargs)


_COLUMNS = ("t", "x", "y", "z")


def _csv_columns(path: Path, header) -> list[int]:
    """Positions of t, x, y, z in the file's columns, from its header line."""
    if header is None:
        raise ValueError(f"{path}: empty file; expected the header 't,x,y,z'")
    names = [h.strip().lower() for h in header]
    if sorted(names) == sorted(_COLUMNS):
        # Columns named in another order (x,y,z,t) are read by their names.
        return [names.index(c) for c in _COLUMNS]
    if header and all(_is_float(h) for h in header):
        raise ValueError(f"{path}: the first line must be the header 't,x,y,z', but the file starts "
                         f"with numbers ({','.join(header)!r}); add the header line")
    raise ValueError(f"{path}: header must be 't,x,y,z' (in any order), got {','.join(header)!r}")


def _load_csv(path: Path, name, **kwargs) -> Demonstration:
    # numpy's C parser reads a well-formed file (1,000,000 rows in about
    # 0.7 s, against 3 s for the csv module). Anything it refuses or that
    # fails a check below is read again row by row, which finds the line at
    # fault and says what is wrong with it; for a valid file both give the
    # same numbers (each value is parsed to the nearest double).
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            header = next(csv.reader(fh), None)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file ({one_line(exc)})") from None
    columns = _csv_columns(path, header)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data" on a header-only file
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, comments=None,
                              encoding="utf-8", dtype=np.float64)
    except (ValueError, UnicodeDecodeError):
        data = None
    if data is not None and data.shape[1] == 4 and len(data):
        data = data[:, columns]
        t = data[:, 0]
        if np.isfinite(t).all() and (np.diff(t) >= 0).all():
            return _csv_frames(path, data, name, **kwargs)
    return _load_csv_rows(path, columns, name, **kwargs)


def _csv_frames(path: Path, data, name, **kwargs) -> Demonstration:
    """Split rows [t, x, y, z] (t finite and non-decreasing) into frames of equal t."""
    t, xyz = data[:, 0], data[:, 1:]
    if np.isnan(xyz).all():
        raise ValueError(f"{path}: no valid points (x, y, z are all NaN)")
    starts = np.concatenate([[0], np.flatnonzero(np.diff(t) != 0) + 1])
    frames = np.split(xyz, starts[1:])
    return _build(path, t[starts], frames, name, **kwargs)


def _load_csv_rows(path: Path, columns, name, **kwargs) -> Demonstration:
    """Read a CSV file row by row; every malformed row is named by its line number."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            next(reader, None)
            rows, lines = [], []
            for row in reader:
                if not any(c.strip() for c in row):
                    continue  # tolerate blank lines, e.g. a trailing one
                if len(row) != 4:
                    raise ValueError(
                        f"{path}: line {reader.line_num}: expected 4 values (t,x,y,z), got {len(row)}")
                try:
                    rows.append([float(c) for c in row])
                except ValueError:
                    bad = next(c for c in row if not _is_float(c))
                    raise ValueError(
                        f"{path}: line {reader.line_num}: cannot parse {bad.strip()!r} as a number"
                    ) from None
                lines.append(reader.line_num)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file ({one_line(exc)})") from None
    if not rows:
        raise ValueError(f"{path}: no data rows after the header")
    data = np.array(rows)[:, columns]
    t = data[:, 0]
    if not np.isfinite(t).all():
        k = int(np.argmin(np.isfinite(t)))
        raise ValueError(f"{path}: line {lines[k]}: t must be a finite number, got {t[k]:.10g}")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        k = int(back[0]) + 1
        hint = ""
        # A time column under another name: in time order, in runs of equal values.
        for c, label in ((1, "x"), (2, "y"), (3, "z")):
            col = data[:, c]
            if (np.diff(col) >= 0).all() and np.unique(col).size < len(col):
                hint = (f"; column {label!r} is in time order: is it the time? Name the columns "
                        "in the header as they are stored")
                break
        raise ValueError(
            f"{path}: line {lines[k]}: t decreases ({t[k]:.10g} after {t[k - 1]:.10g}); "
            f"frames must be in time order{hint}")
    return _csv_frames(path, data, name, **kwargs)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_LOADERS = {".npz": _load_npz, ".csv": _load_csv, ".mat": _load_mat}


def load_demonstration(path, *, name: str | None = None, order: str = "auto",
                       check: bool = True) -> Demonstration:
    """Read a demonstration from an ``.npz``, ``.csv`` or ``.mat`` file.

    Parameters
    ----------
    path : str or os.PathLike
        File to read; the suffix selects the format (see the module notes).
    name : str, optional
        Label for the demonstration; defaults to the file name.
    order : {"auto", "base-to-tip", "tip-to-base"}
        Order of the points in a frame; "auto" detects a recording stored
        tip to base and reverses it, with a warning (see :class:`Demonstration`).
    check : bool
        Look for the usual mistakes (units, repeated points, a second arm
        mixed in), see :class:`Demonstration`. Warnings name the file.

    Returns
    -------
    Demonstration

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the suffix is unknown or the content is not a valid demonstration
        (wrong header, columns or keys, unparsable numbers, all points NaN,
        fewer than 3 frames, times not increasing, ...). The message names
        the file and says what is wrong, on one line.
    """
    path, suffix = _path_and_suffix(path)
    if not path.exists():
        raise FileNotFoundError(errno.ENOENT, "demonstration file not found", str(path))
    order = check_choice(order, "order", _ORDERS)
    if not isinstance(check, bool):
        raise TypeError(f"check must be True or False, got {type(check).__name__}")
    return _LOADERS[suffix](path, path.name if name is None else name, order=order, check=check)


def _write_npz(demo: Demonstration, fh) -> None:
    t, points = demo.to_padded()
    np.savez(fh, t=t, points=points)


def _write_mat(demo: Demonstration, fh) -> None:
    from scipy.io import savemat

    t, points = demo.to_padded()
    savemat(fh, {"t": t, "points": points}, oned_as="column")


def _write_csv(demo: Demonstration, fh) -> None:
    # repr() is the shortest string that reads back to the same double, so the
    # round trip is exact.
    out = io.StringIO()
    out.write("t,x,y,z\n")
    for t, frame in zip(demo.times.tolist(), demo.frames):
        ts = repr(t)
        for x, y, z in frame.tolist():
            out.write(f"{ts},{x!r},{y!r},{z!r}\n")
    fh.write(out.getvalue().encode("utf-8"))


_WRITERS = {".npz": _write_npz, ".csv": _write_csv, ".mat": _write_mat}


def save_demonstration(demo: Demonstration, path, *, overwrite: bool = False) -> Path:
    """Write a demonstration to an ``.npz``, ``.csv`` or ``.mat`` file.

    The file is written to a temporary file in the same directory and moved
    into place in one step, so an interrupted save never leaves a
    half-written file behind.

    Parameters
    ----------
    demo : Demonstration
        What to write.
    path : str or os.PathLike
        Destination; the suffix selects the format.
    overwrite : bool
        Replace an existing file. Without it an existing file is an error.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is false.
    FileNotFoundError
        If the destination directory does not exist.
    ValueError
        If the suffix is unknown.
    """
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo must be a Demonstration, got {type(demo).__name__}")
    path, suffix = _path_and_suffix(path)
    if not isinstance(overwrite, bool):
        raise TypeError(f"overwrite must be True or False, got {overwrite!r}")
    atomic_write(path, lambda fh: _WRITERS[suffix](demo, fh), overwrite=overwrite)
    return path


# ---------------------------------------------------------------------------
# Synthetic reach

# Shape of the reach, in material coordinates u in [0, 1] (0 = base) and
# normalised time tau in [0, 1]. Curvatures are in radians per arm length.
_BEND_START = 0.12     # bend point (u) at tau = 0: a short straight base, rest curled
_BEND_END = 1.05       # past the tip at tau = 1: the arm has unrolled
_BEND_WIDTH = 0.20     # width (u) of the straight-to-curled transition
_CURL_BASE = 1.6       # curl curvature distal to the bend, at u = 0 ...
_CURL_SLOPE = 1.2      # ... rising towards the tip (the tip curls most)
_PROXIMAL_BEND = 0.25  # slight curvature of the "straight" proximal part
_OUT_OF_PLANE = 0.06   # out-of-plane curvature as a fraction of the in-plane one
_STRAIN_PEAK = 0.8     # local strain at the base at the end of the reach
_STRAIN_EXTENT = 0.6   # strain fades to zero at this u
_N_MATERIAL = 1001     # integration nodes along the arm


def _base_rotation() -> np.ndarray:
    """Fixed base frame: tilted so that no world axis is special."""
    def rot(axis, deg):
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        r = np.eye(3)
        r[i, i] = r[j, j] = c
        r[i, j], r[j, i] = (-s, s) if axis != 1 else (s, -s)
        return r
    return rot(2, 35.0) @ rot(1, 40.0) @ rot(0, -25.0)


def _minimum_jerk(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _reach_fields(tau, u):
    """Curvature (about local x and y) and strain on the (tau, u) grid.

    Returns ``kx, ky, strain``, each shape (len(tau), len(u)).
    """
    m = _minimum_jerk(np.asarray(tau, dtype=float))[:, None]
    u_b = _BEND_START + (_BEND_END - _BEND_START) * m[:, 0]
    # distal: 0 proximal to the bend, 1 distal to it; smooth in u and tau.
    distal = 0.5 * (1.0 + np.tanh((u[None, :] - u_b[:, None]) / _BEND_WIDTH))
    curl = _CURL_BASE + _CURL_SLOPE * u[None, :]
    kx = _PROXIMAL_BEND + curl * distal
    # Out-of-plane part that changes sign along the arm: the shape is slightly
    # 3-D (not a planar curve in some tilted plane).
    ky = _OUT_OF_PLANE * kx * np.cos(np.pi * u)[None, :]
    x = np.clip(u / _STRAIN_EXTENT, 0.0, 1.0)
    profile = _STRAIN_PEAK * np.cos(0.5 * np.pi * x) ** 2
    strain = m * profile[None, :] * (1.0 - distal)
    return kx, ky, strain


def _rodrigues(w):
    """Rotation matrices exp([w]_x) for rotation vectors w, shape (n, 3)."""
    theta = np.linalg.norm(w, axis=1)
    safe = np.where(theta > 0, theta, 1.0)
    k = w / safe[:, None]
    kx = np.zeros((w.shape[0], 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * kx + (1.0 - c) * kx @ kx


def _reach_shapes(tau, arm_length, n_material=_N_MATERIAL):
    """Centre line of the synthetic arm at normalised times ``tau``.

    The rod is integrated from the clamped base (origin, fixed base frame)
    along material coordinate u with the body-frame rotation rate
    ``(kx, ky, 0)`` per unit u and stretch ``arm_length * (1 + strain)``,
    using midpoint values and exact rotation steps.

    Returns
    -------
    positions : ndarray, shape (len(tau), n_material, 3)
    arc : ndarray, shape (len(tau), n_material)
        Arc length from the base, metres.
    """
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    u = np.linspace(0.0, 1.0, n_material)
    h = u[1] - u[0]
    u_mid = 0.5 * (u[1:] + u[:-1])
    kx, ky, strain = _reach_fields(tau, u_mid)
    n_t = tau.size
    rot = np.repeat(_base_rotation()[None], n_t, axis=0)
    pos = np.zeros((n_t, n_material, 3))
    stretch = arm_length * (1.0 + strain) * h
    for k in range(n_material - 1):
        w = np.column_stack([kx[:, k], ky[:, k], np.zeros(n_t)]) * h
        half = rot @ _rodrigues(0.5 * w)
        pos[:, k + 1] = pos[:, k] + stretch[:, k, None] * half[:, :, 2]
        rot = rot @ _rodrigues(w)
    arc = np.concatenate([np.zeros((n_t, 1)), np.cumsum(stretch, axis=1)], axis=1)
    return pos, arc


def synthetic_reach(seed: int = 0, n_frames: int = 100, n_points: int = 100,
                    duration: float = 1.0, arm_length: float = 0.2,
                    noise: float = 0.001, dropout: bool = True) -> Demonstration:
    """Simulate a tracked octopus reaching movement.

    The arm is modelled in material coordinates ``u`` in [0, 1] (base to
    tip) following the observed kinematics of octopus reaching:

    * a bend travels from base to tip (Gutfreund et al. 1996). The bend
      point moves as ``u_b(tau) = u0 + (u1 - u0) m(tau)`` with the
      minimum-jerk profile ``m = 10 tau^3 - 15 tau^4 + 6 tau^5``, so its
      speed is bell-shaped and the whole arm starts and ends at rest;
    * proximal to the bend the arm is nearly straight; distal to it the arm
      is curled (2-3 rad in total) and unrolls as the bend passes
      (Yekutieli et al. 2005). The curvature is mainly about one body axis
      (a planar bend, so the bend point moves nearly in one plane) with an
      out-of-plane part of a few percent that makes the motion slightly 3-D;
    * the proximal part elongates behind the bend (Hanassy et al. 2015):
      strain up to 0.8 at the base, about 0.5 on average over the proximal
      half, giving a final arm about 1.24 times its initial length.

    The centre line is integrated from curvature and strain with the base
    clamped at the origin and a fixed, tilted base tangent (the arm is
    attached to the body). Each frame is then "tracked": about ``n_points``
    points evenly spaced in arc length, with isotropic Gaussian noise.

    Parameters
    ----------
    seed : int
        Seed for ``numpy.random.default_rng``; the same seed gives the same
        demonstration.
    n_frames : int
        Number of frames (>= 3), evenly spaced over ``duration``.
    n_points : int
        Nominal number of tracked points per frame (>= 3).
    duration : float
        Duration of the reach in seconds.
    arm_length : float
        Rest length of the arm in metres (the length at t = 0).
    noise : float
        Standard deviation of the tracking noise in metres, per coordinate.
    dropout : bool
        Imitate tracker losses: the point count varies by up to +-5 % per
        frame; about 15 % of frames lose the last 3-10 % of the arm (they end
        short of the tip); about 10 % of frames miss one interior point.

    Returns
    -------
    Demonstration
        Named ``"synthetic reach (seed=...)"``.
    """
    seed = check_int(seed, "seed", minimum=0)
    n_frames = check_int(n_frames, "n_frames", minimum=3)
    n_points = check_int(n_points, "n_points", minimum=3)
    duration = check_float(duration, "duration", positive=True)
    arm_length = check_float(arm_length, "arm_length", positive=True)
    noise = check_float(noise, "noise", nonnegative=True)
    if not isinstance(dropout, bool):
        raise TypeError(f"dropout must be True or False, got {dropout!r}")

    rng = np.random.default_rng(seed)
    times = np.linspace(0.0, duration, n_frames)
    pos, arc = _reach_shapes(times / duration, arm_length)
    frames = []
    for k in range(n_frames):
        count, reach = n_points, 1.0
        if dropout:
            count = max(3, round(n_points * rng.uniform(0.95, 1.05)))
            if rng.random() < 0.15:
                reach = 1.0 - rng.uniform(0.03, 0.10)
        along = np.linspace(0.0, reach * arc[k, -1], count)
        # Linear interpolation on the fine integration grid: its chord error
        # (curvature * spacing^2 / 8) is below 1e-6 of the arm length.
        pts = np.column_stack([np.interp(along, arc[k], pos[k, :, c]) for c in range(3)])
        if noise > 0:
            pts = pts + rng.normal(0.0, noise, pts.shape)
        if dropout and count >= 6 and rng.random() < 0.10:
            pts = np.delete(pts, rng.integers(1, count - 1), axis=0)
        frames.append(pts)
    return Demonstration(times, frames, name=f"synthetic reach (seed={seed})")
