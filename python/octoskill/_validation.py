"""Argument checks shared by every public entry point.

Each helper raises ``TypeError`` (wrong kind of object) or ``ValueError``
(right kind, wrong content) with a message that names the argument and says
what was expected, so that a user sees at once which input to fix.
"""

from __future__ import annotations

import numbers
from typing import Sequence

import numpy as np


def as_float_array(value, name: str, *, ndim: int | None = None,
                   shape: Sequence[int | None] | None = None,
                   allow_nan: bool = False, min_size: int = 1, check_values: bool = True) -> np.ndarray:
    """Convert ``value`` to a C-contiguous float64 array and check it.

    Parameters
    ----------
    value : array_like
        Lists, integer or float32 arrays, Fortran-ordered or strided views are
        accepted and converted.
    name : str
        Argument name used in error messages.
    ndim : int, optional
        Required number of dimensions.
    shape : sequence of int or None, optional
        Required shape; ``None`` entries are free.
    allow_nan : bool
        Whether NaN entries are allowed (inf never is).
    min_size : int
        Minimum number of elements.
    check_values : bool
        Check for NaN and inf here; ``False`` where the native kernel checks
        them anyway (and names the argument), to keep small calls cheap.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.flags.c_contiguous:
        arr = value  # the common case: nothing to convert
    else:
        arr = _convert(value, name)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(w is not None and w != a for w, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("n" if w is None else str(w) for w in shape) + ")"
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if arr.size < min_size:
        raise ValueError(f"{name} must have at least {min_size} element(s), got shape {arr.shape}")
    if not check_values:
        return arr
    if allow_nan:
        if np.isinf(arr).any():
            raise ValueError(f"{name} must not contain inf")
    elif not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _convert(value, name: str) -> np.ndarray:
    """Lists, integer, float32, Fortran-ordered or strided arrays -> C float64."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be an array of numbers, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name} must be an array of numbers: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"{name} must be real, got complex dtype {arr.dtype}")
    return np.asarray(arr, dtype=np.float64, order="C")  # keeps 0-d arrays 0-d


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type's name if it has none), for error messages."""
    return " ".join(str(exc).split()) or type(exc).__name__


def show(value) -> str:
    """``value`` for a message: numpy scalars as the plain number (``2.5``, not ``np.float64(2.5)``),
    also inside tuples and lists."""
    return repr(_plain(value))


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list)):
        return type(value)(_plain(v) for v in value)
    return value


def check_int(value, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Check that ``value`` is an integer within ``[minimum, maximum]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {show(value)}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_float(value, name: str, *, positive: bool = False, nonnegative: bool = False,
                minimum: float | None = None, maximum: float | None = None) -> float:
    """Check that ``value`` is a finite real number within the given bounds."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {show(value)}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if nonnegative and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_choice(value, name: str, choices: Sequence[str]) -> str:
    """Check that ``value`` is one of the strings in ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}; got {show(value)}")
    return value
