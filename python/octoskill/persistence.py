"""Saved models: a documented, versioned, non-pickle file format.

A model file is a NumPy ``.npz`` archive (loaded with ``allow_pickle=False``,
so loading never runs code) holding

- ``__format__``: the string ``"octoskill"``;
- ``__kind__``: what it holds (``"DSGMR"``, ``"RobotPolicy"``);
- ``__version__``: the format version, an integer (this is version 1);
- ``__meta__``: a JSON object of scalar settings;
- ``__sha256__``: SHA-256 over the kind, version, metadata and every array
  (name, dtype, shape and bytes, in name order);
- the arrays themselves.

A truncated, corrupted or edited file fails the checksum (or the archive
check) and is refused with a ``ValueError`` naming the file; a file written
by a newer octoskill is refused with a message saying so.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import struct
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ._files import atomic_write
from ._validation import one_line

__all__ = ["FORMAT_VERSION", "ARCHIVE_ERRORS", "save_arrays", "load_arrays", "file_kind", "check_npz_members"]

FORMAT_VERSION = 1

#: What reading a damaged ``.npz`` archive raises besides ``ValueError``:
#: zipfile's own error, and on some corruptions zlib's, struct's,
#: ``NotImplementedError`` (an unknown compression) or ``KeyError`` (a member
#: the directory names but does not hold); ``MemoryError`` for a header that
#: slipped past :func:`check_npz_members`.
ARCHIVE_ERRORS = (zipfile.BadZipFile, OSError, EOFError, MemoryError, zlib.error, NotImplementedError,
                  KeyError, struct.error)


def _path(path) -> Path:
    if not isinstance(path, (str, Path)) and not hasattr(path, "__fspath__"):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    return Path(path)


def check_npz_members(path) -> None:
    """Check every array header of an ``.npz`` archive before anything is loaded.

    ``np.load`` allocates an array of the shape a member's header claims
    before it reads the data, so a corrupted or hostile header (a shape of
    10^12) would ask for terabytes. Here each claimed size is compared with
    the bytes the member holds, and object arrays (which need pickle) are
    refused. Raises ``ValueError`` naming the file; archive errors
    (``zipfile.BadZipFile``, ``OSError``, ...) are left to the caller.
    """
    from numpy.lib import format as npy

    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with zf.open(info) as fh:
                version = npy.read_magic(fh)
                if version == (1, 0):
                    shape, _, dtype = npy.read_array_header_1_0(fh)
                elif version in ((2, 0), (3, 0)):
                    shape, _, dtype = npy.read_array_header_2_0(fh)
                else:
                    raise ValueError(f"{path}: {info.filename} has an unknown .npy format version {version}")
                if dtype.hasobject:
                    raise ValueError(f"{path}: {info.filename} holds Python objects, which are not "
                                     "loaded (they would need pickle)")
                claimed = math.prod(int(n) for n in shape) * dtype.itemsize
                held = info.file_size - fh.tell()
                if claimed > held:
                    raise ValueError(f"{path}: {info.filename} claims an array of shape {tuple(shape)} "
                                     f"({claimed:,} bytes) but holds {max(held, 0):,} bytes")


def _digest(kind: str, version: int, meta: str, arrays: dict) -> str:
    h = hashlib.sha256()
    h.update(f"{kind}\0{version}\0{meta}\0".encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_arrays(path, kind: str, arrays: dict, meta: dict, *, overwrite: bool = False) -> Path:
    """Write a model file atomically; refuse to replace a file unless ``overwrite``."""
    path = _path(path)
    if not isinstance(overwrite, bool):
        raise TypeError(f"overwrite must be True or False, got {overwrite!r}")
    if path.suffix != ".npz":
        raise ValueError(f"path must end in .npz, got {str(path)!r}")
    meta_s = json.dumps(meta, sort_keys=True)
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    buf = io.BytesIO()
    np.savez(buf, __format__=np.array("octoskill"), __kind__=np.array(kind),
             __version__=np.array(FORMAT_VERSION), __meta__=np.array(meta_s),
             __sha256__=np.array(_digest(kind, FORMAT_VERSION, meta_s, arrays)), **arrays)
    atomic_write(path, buf.getvalue(), overwrite=overwrite)
    return path


@contextmanager
def _archive(path):
    """The checked archive at ``path``, open; what damage raises becomes a ``ValueError`` naming the file."""
    path = _path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    try:
        check_npz_members(path)
        with np.load(path, allow_pickle=False) as z:
            yield z
    except (ValueError, *ARCHIVE_ERRORS) as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path} is not a readable octoskill model file ({one_line(exc)})") from None


def file_kind(path) -> str:
    """What an octoskill model file holds (``"DSGMR"``, ``"RobotPolicy"``), without verifying it.

    :func:`load_arrays` does the verification when the file is loaded.
    """
    with _archive(path) as z:
        if "__format__" not in z.files or str(z["__format__"]) != "octoskill" or "__kind__" not in z.files:
            raise ValueError(f"{_path(path)} is not an octoskill model file")
        return str(z["__kind__"])


def load_arrays(path, kind: str) -> tuple[dict, dict]:
    """Read and verify a model file; returns ``(arrays, meta)``."""
    with _archive(path) as z:
        data = {k: z[k] for k in z.files}
    path = _path(path)
    fmt = _field(path, data, "__format__", "U")
    got_kind = _field(path, data, "__kind__", "U")
    version = int(_field(path, data, "__version__", "iu"))
    meta_s = _field(path, data, "__meta__", "U")
    digest = _field(path, data, "__sha256__", "U")
    if fmt != "octoskill":
        raise ValueError(f"{path} is not an octoskill model file")
    if version > FORMAT_VERSION:
        raise ValueError(f"{path} was written by a newer octoskill (format version {version}; "
                         f"this one reads up to {FORMAT_VERSION}): upgrade octoskill")
    if got_kind != kind:
        raise ValueError(f"{path} holds a {got_kind}, not a {kind}")
    if _digest(got_kind, version, meta_s, data) != digest:
        raise ValueError(f"{path} is corrupted or was modified (checksum mismatch)")
    try:
        meta = json.loads(meta_s)
    except ValueError as exc:
        raise ValueError(f"{path}: its metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: its metadata must be a JSON object, got {type(meta).__name__}")
    return _Arrays(path, data), meta


class _Arrays(dict):
    """The arrays of a model file; a missing one is a ``ValueError`` naming the file, not a ``KeyError``."""

    def __init__(self, path, data):
        super().__init__(data)
        self.path = path

    def __missing__(self, key):
        raise ValueError(f"{self.path} is not a valid model file (no array {key!r}; it holds "
                         f"{', '.join(sorted(self)) or 'none'})")


def _field(path, data: dict, key: str, kinds: str):
    """A 0-d header field of a model file, of dtype kind in ``kinds``, as a Python scalar."""
    if key not in data:
        raise ValueError(f"{path} is not an octoskill model file (missing {key!r})")
    value = data.pop(key)
    if value.shape != () or value.dtype.kind not in kinds:
        raise ValueError(f"{path} is not an octoskill model file ({key!r} has dtype {value.dtype} "
                         f"and shape {value.shape})")
    return value.item()
