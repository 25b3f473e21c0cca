"""The dynamical system of DS-GMR (DESIGN steps 4 and 7), kernels in Rust.

A spring-damper ``x'' = kP (y - x) - kV x'`` is pulled by an attractor
``y``. :func:`attractor` computes ``y`` from a motion with exactly the finite
differences that :func:`integrate` uses (semi-implicit Euler, starting at
rest), so integrating the attractor of a motion returns the motion to
round-off.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_float, check_int

__all__ = ["attractor", "integrate", "critical_damping"]


def critical_damping(kp: float) -> float:
    """``kV = 2 sqrt(kP)``: the fastest approach to the attractor without overshoot."""
    return 2.0 * np.sqrt(kp)


def _gains(kp, kv):
    kp = check_float(kp, "kp", positive=True)
    kv = critical_damping(kp) if kv is None else check_float(kv, "kv", nonnegative=True)
    return kp, kv


def attractor(x, dt: float, kp: float, kv: float | None = None) -> np.ndarray:
    """Attractor of a motion, ``y = x + (kV x' + x'') / kP``.

    Parameters
    ----------
    x : ndarray, shape (n_steps, ...)
        Motion sampled every ``dt``; trailing axes are independent channels.
    dt : float
        Time step.
    kp, kv : float
        Stiffness and damping; ``kv=None`` is critical damping.

    Returns
    -------
    y : ndarray, same shape as ``x``
    """
    x = as_float_array(x, "x")
    if x.ndim < 1 or x.shape[0] < 2:
        raise ValueError(f"x needs at least 2 time steps along axis 0, got shape {x.shape}")
    dt = check_float(dt, "dt", positive=True)
    kp, kv = _gains(kp, kv)
    flat = x.reshape(x.shape[0], -1)
    return _core.attractor(flat, dt, kp, kv).reshape(x.shape)


def integrate(y, dt: float, kp: float, kv: float | None = None, *, x0=None, v0=None,
              substeps: int | None = None) -> np.ndarray:
    """Double integration of ``x'' = kP (y - x) - kV x'``.

    Parameters
    ----------
    y : ndarray, shape (n_steps, ...)
        Attractor, held over each step.
    dt : float
        Time step.
    kp, kv : float
        Stiffness and damping; ``kv=None`` is critical damping.
    x0 : ndarray, shape y.shape[1:], optional
        Initial state; defaults to ``y[0]`` (an arm at rest sits on its attractor).
    v0 : ndarray, shape y.shape[1:], optional
        Initial velocity; defaults to zero.
    substeps : int, optional
        Euler steps per grid step; by default just enough for stability and
        accuracy (``sqrt(kP) dt / substeps <= 0.5``).

    Returns
    -------
    x : ndarray, same shape as ``y``
    """
    y = as_float_array(y, "y")
    if y.ndim < 1 or y.shape[0] < 2:
        raise ValueError(f"y needs at least 2 time steps along axis 0, got shape {y.shape}")
    dt = check_float(dt, "dt", positive=True)
    kp, kv = _gains(kp, kv)
    x0 = y[0] if x0 is None else as_float_array(x0, "x0", shape=y.shape[1:] or None)
    v0 = np.zeros(y.shape[1:]) if v0 is None else as_float_array(v0, "v0", shape=y.shape[1:] or None)
    if substeps is not None:
        substeps = check_int(substeps, "substeps", minimum=1, maximum=_core.MAX_SUBSTEPS)
    flat = y.reshape(y.shape[0], -1)
    out = _core.integrate(flat, dt, kp, kv, np.ravel(x0), np.ravel(v0), substeps)
    return out.reshape(y.shape)
