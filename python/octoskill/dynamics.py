"""The dynamical system of DS-GMR (DESIGN steps 4 and 7), kernels in Rust.

A spring-damper ``x'' = kP (y - x) - kV x'`` is pulled by an attractor
``y``. :func:`attractor` computes ``y`` from a motion by inverting exactly
the scheme :func:`integrate` uses (semi-implicit Euler, with its sub-steps,
from a given initial velocity), so integrating the attractor of a motion
from the motion's own first state returns the motion to round-off.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_float, check_int

__all__ = ["attractor", "integrate", "critical_damping", "initial_velocity"]


def critical_damping(kp: float) -> float:
    """``kV = 2 sqrt(kP)``: the fastest approach to the attractor without overshoot."""
    return 2.0 * np.sqrt(kp)


def _series(x, name: str) -> np.ndarray:
    """``x`` as a float array of at least two time steps along axis 0."""
    x = as_float_array(x, name)
    if x.ndim < 1 or x.shape[0] < 2:
        raise ValueError(f"{name} needs at least 2 time steps along axis 0, got shape {x.shape}")
    return x


def _gains(kp, kv):
    kp = check_float(kp, "kp", positive=True)
    kv = critical_damping(kp) if kv is None else check_float(kv, "kv", nonnegative=True)
    return kp, kv


def attractor(x, dt: float, kp: float, kv: float | None = None, *, v0=None,
              substeps: int | None = None) -> np.ndarray:
    """Attractor of a motion, ``y = x + (kV x' + x'') / kP``, exact for :func:`integrate`.

    The derivatives are the integrator's own: ``y`` is the attractor with
    which :func:`integrate`, started from ``x[0]`` with velocity ``v0`` and
    the same sub-steps, returns ``x`` to round-off (see
    ``octoskill-core``'s ``attractor`` module for the inversion).

    Parameters
    ----------
    x : ndarray, shape (n_steps, ...)
        Motion sampled every ``dt``; trailing axes are independent channels.
    dt : float
        Time step.
    kp, kv : float
        Stiffness and damping; ``kv=None`` is critical damping.
    v0 : ndarray, shape x.shape[1:], optional
        Velocity at ``x[0]``; zero (an arm at rest) by default. A motion
        that is already moving at its first sample needs its own, e.g.
        ``(x[1] - x[0]) / dt``; with zero the attractor at t = 0 must
        absorb the whole start-up acceleration.
    substeps : int, optional
        Euler steps per grid step of the integrator to invert; by default
        the count :func:`integrate` chooses.

    Returns
    -------
    y : ndarray, same shape as ``x``
    """
    x = _series(x, "x")
    dt = check_float(dt, "dt", positive=True)
    kp, kv = _gains(kp, kv)
    v0 = np.zeros(x.shape[1:]) if v0 is None else as_float_array(v0, "v0", shape=x.shape[1:] or None)
    if substeps is not None:
        substeps = check_int(substeps, "substeps", minimum=1, maximum=_core.MAX_SUBSTEPS)
    flat = x.reshape(x.shape[0], -1)
    return _core.attractor(flat, dt, kp, kv, np.ravel(v0), substeps).reshape(x.shape)


def initial_velocity(x, dt: float) -> np.ndarray:
    """Velocity of a motion at its first sample by the integrator's differences, ``(x[1] - x[0]) / dt``.

    The attractor of ``x`` computed with this ``v0`` has no start-up spike:
    its acceleration at the first step is zero.
    """
    x = _series(x, "x")
    return (x[1] - x[0]) / check_float(dt, "dt", positive=True)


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
    y = _series(y, "y")
    dt = check_float(dt, "dt", positive=True)
    kp, kv = _gains(kp, kv)
    x0 = y[0] if x0 is None else as_float_array(x0, "x0", shape=y.shape[1:] or None)
    v0 = np.zeros(y.shape[1:]) if v0 is None else as_float_array(v0, "v0", shape=y.shape[1:] or None)
    if substeps is not None:
        substeps = check_int(substeps, "substeps", minimum=1, maximum=_core.MAX_SUBSTEPS)
    flat = y.reshape(y.shape[0], -1)
    out = _core.integrate(flat, dt, kp, kv, np.ravel(x0), np.ravel(v0), substeps)
    return out.reshape(y.shape)
