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
import zipfile
from pathlib import Path

import numpy as np

from ._files import atomic_write

__all__ = ["FORMAT_VERSION", "save_arrays", "load_arrays", "file_kind"]

FORMAT_VERSION = 1


def _path(path) -> Path:
    if not isinstance(path, (str, Path)) and not hasattr(path, "__fspath__"):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    return Path(path)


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


def file_kind(path) -> str:
    """What an octoskill model file holds (``"DSGMR"``, ``"RobotPolicy"``), without verifying it.

    :func:`load_arrays` does the verification when the file is loaded.
    """
    path = _path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "__format__" not in z.files or str(z["__format__"]) != "octoskill" or "__kind__" not in z.files:
                raise ValueError(f"{path} is not an octoskill model file")
            return str(z["__kind__"])
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path} is not a readable octoskill model file ({exc})") from None


def load_arrays(path, kind: str) -> tuple[dict, dict]:
    """Read and verify a model file; returns ``(arrays, meta)``."""
    path = _path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path} is not a readable octoskill model file ({exc})") from None
    try:
        fmt, got_kind = str(data.pop("__format__")), str(data.pop("__kind__"))
        version, meta_s = int(data.pop("__version__")), str(data.pop("__meta__"))
        digest = str(data.pop("__sha256__"))
    except KeyError as exc:
        raise ValueError(f"{path} is not an octoskill model file (missing {exc})") from None
    if fmt != "octoskill":
        raise ValueError(f"{path} is not an octoskill model file")
    if version > FORMAT_VERSION:
        raise ValueError(f"{path} was written by a newer octoskill (format version {version}; "
                         f"this one reads up to {FORMAT_VERSION}): upgrade octoskill")
    if got_kind != kind:
        raise ValueError(f"{path} holds a {got_kind}, not a {kind}")
    if _digest(got_kind, version, meta_s, data) != digest:
        raise ValueError(f"{path} is corrupted or was modified (checksum mismatch)")
    return data, json.loads(meta_s)
