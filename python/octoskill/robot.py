"""The STIFF-FLOP robot: a chain of constant-curvature modules (DESIGN step 9).

A module bends by ``beta`` (radians) towards the direction ``alpha`` and has
length ``L``; its tip frame is (twist-free form, Webster & Jones 2010)

.. math::

    p = L\\,\\mathrm{sinc}(\\beta/2)\\,[\\cos\\alpha \\sin(\\beta/2),\\ \\sin\\alpha \\sin(\\beta/2),\\ \\cos(\\beta/2)],
    \\qquad R = R_z(\\alpha) R_y(\\beta) R_z(-\\alpha),

so ``beta = 0`` needs no special case. The kinematics (module transforms,
the frames and tips of chains of modules, backbones) and the hardware limits
(their check and the projection onto them) are octoskill-core's
``constant_curvature`` module, in Rust; this module validates and reshapes.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_float_array, check_float, check_int
from .defaults import ROBOT

__all__ = ["cc_transform", "StiffFlop"]


def cc_transform(alpha, beta, length) -> np.ndarray:
    """Homogeneous transform of constant-curvature modules.

    Parameters
    ----------
    alpha, beta, length : array_like
        Bending direction and angle (radians) and arc length; broadcast
        against each other, any shape.

    Returns
    -------
    T : ndarray, shape broadcast_shape + (4, 4)

    Raises
    ------
    ValueError
        For non-finite values or a negative ``length``.
    """
    a, b, l = (as_float_array(v, n, min_size=0) for v, n in
               ((alpha, "alpha"), (beta, "beta"), (length, "length")))
    try:
        a, b, l = np.broadcast_arrays(a, b, l)
    except ValueError:
        raise ValueError(f"alpha, beta and length must broadcast together, got shapes "
                         f"{np.shape(alpha)}, {np.shape(beta)}, {np.shape(length)}") from None
    shape = a.shape
    out = _core.cc_transforms(*(np.ascontiguousarray(v).ravel() for v in (a, b, l)))
    return out.reshape(shape + (4, 4))


class StiffFlop:
    """A STIFF-FLOP arm: ``n_modules`` constant-curvature modules in series.

    Parameters
    ----------
    n_modules : int
        Number of modules (2 in the paper; any number works).
    module_length : float
        Rest (minimum) length L0 of a module, metres (about 0.05 m).
    max_stretch : float
        Maximum length as a multiple of L0 (1.8: L0 <= L <= 1.8 L0).
    max_bending : float
        Maximum bending angle beta per module, radians (2 pi / 3).
    diameter : float
        Module diameter, metres (for drawing; about 0.04 m).

    Notes
    -----
    Module parameters are arrays ``params[..., m, :] = [alpha, beta, L]``.
    """

    def __init__(self, n_modules: int = ROBOT["n_modules"], module_length: float = ROBOT["module_length"], *,
                 max_stretch: float = 1.8, max_bending: float = 2 * np.pi / 3,
                 diameter: float = 0.04):
        self.n_modules = check_int(n_modules, "n_modules", minimum=1)
        self.module_length = check_float(module_length, "module_length", positive=True)
        self.max_stretch = check_float(max_stretch, "max_stretch", minimum=1.0)
        self.max_bending = check_float(max_bending, "max_bending", positive=True, maximum=np.pi)
        self.diameter = check_float(diameter, "diameter", positive=True)

    def settings(self) -> dict:
        """The constructor's arguments: ``StiffFlop(**robot.settings())`` is the same robot."""
        return dict(n_modules=self.n_modules, module_length=self.module_length, max_stretch=self.max_stretch,
                    max_bending=self.max_bending, diameter=self.diameter)

    @property
    def min_length(self) -> float:
        """Shortest total length, ``n_modules L0``."""
        return self.n_modules * self.module_length

    @property
    def max_length(self) -> float:
        """Longest total length, ``n_modules max_stretch L0``."""
        return self.min_length * self.max_stretch

    @property
    def _limits(self) -> tuple[float, float, float]:
        return self.module_length, self.max_stretch, self.max_bending

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of a configuration flattened to ``[alpha, beta, L] * n_modules``.

        ``alpha`` is unbounded (+-inf), ``0 <= beta <= max_bending``,
        ``L0 <= L <= max_stretch L0``: the box of bounded least squares. For
        modules that do not stretch (``max_stretch = 1``) the box is
        ``1e-6 L0`` wide in ``L``, as least squares needs some width; what
        it finds is projected onto the limits where it matters.
        """
        l0 = self.module_length
        lo = np.tile([-np.inf, 0.0, l0], self.n_modules)
        hi = np.tile([np.inf, self.max_bending, max(self.max_stretch * l0, (1 + 1e-6) * l0)], self.n_modules)
        return lo, hi

    def _params(self, params, name: str = "params") -> np.ndarray:
        p = as_float_array(params, name)
        if p.ndim < 2 or p.shape[-2:] != (self.n_modules, 3):
            raise ValueError(f"{name} must have shape (..., {self.n_modules}, 3) "
                             f"= [alpha, beta, L] per module, got {p.shape}")
        return p

    def within_limits(self, params, *, rtol: float = 1e-12) -> np.ndarray:
        """Whether each configuration respects every module's limits, shape params.shape[:-2].

        ``0 <= beta <= max_bending`` and ``L0 <= L <= max_stretch L0``, each
        bound with a relative slack ``rtol`` for round-off.
        """
        p = self._params(params)
        rtol = check_float(rtol, "rtol", nonnegative=True)
        ok = _core.cc_within_limits(p.reshape(-1, 3), *self._limits, rtol)
        return ok.reshape(p.shape[:-1]).all(axis=-1)

    def project(self, params):
        """Nearest configuration within the limits and whether it moved.

        ``beta`` is clipped to ``[0, max_bending]`` (a negative beta is the
        same arc as ``|beta|`` towards ``alpha + pi``) and ``L`` to
        ``[L0, max_stretch L0]``.
        """
        clipped, moved = self.clip_modules(self._params(params))
        return clipped, moved.any(axis=-1)

    def clip_modules(self, params):
        """:meth:`project` for module parameters of any shape (..., 3), module by module."""
        p = as_float_array(params, "params")
        if p.shape[-1:] != (3,):
            raise ValueError(f"params must have shape (..., 3) = [alpha, beta, L], got {p.shape}")
        clipped, moved = _core.cc_clip(p.reshape(-1, 3), *self._limits)
        return clipped.reshape(p.shape), moved.reshape(p.shape[:-1])

    def module_frames(self, params) -> np.ndarray:
        """Frames at the end of each module, shape params.shape[:-1] + (4, 4) (cumulative)."""
        p = self._params(params)
        frames = _core.cc_frames(p.reshape(-1, self.n_modules, 3))
        return frames.reshape(p.shape[:-1] + (4, 4))

    def tip(self, params) -> np.ndarray:
        """Tip position, shape params.shape[:-2] + (3,)."""
        p = self._params(params)
        return _core.cc_tips(p.reshape(-1, self.n_modules, 3)).reshape(p.shape[:-2] + (3,))

    def end_jacobians(self, params) -> np.ndarray:
        r"""Jacobians of the module end points, shape params.shape[:-2] + (n_modules, 3, 3 n_modules).

        ``J[..., m, i, 3 k + j]`` is the derivative of coordinate ``i`` of the
        end of module ``m`` with respect to parameter ``j`` (``alpha``,
        ``beta``, ``L``) of module ``k``, zero for ``k > m``; the tip's is
        ``J[..., -1, :, :]``. Module ``k`` moves every end from its own on,
        by its end point ``p_k`` and by turning what follows it: in the frame
        at its base, with ``w`` from its end to the end of module ``m``,

        .. math:: \partial/\partial\theta = \partial p_k/\partial\theta + \omega_\theta \times w,

        with :math:`\omega_\alpha = e_z - R_k e_z`, :math:`\omega_\beta` the
        bending axis ``(-sin alpha, cos alpha, 0)`` and :math:`\omega_L = 0`.
        """
        p = self._params(params)
        jac = _core.cc_end_jacobians(p.reshape(-1, self.n_modules, 3))
        return jac.reshape(p.shape[:-2] + jac.shape[1:])

    def nearest_reachable(self, points, *, atol: float = 0.0, starts: int = 12, random_state=0, x0=None,
                          polish: bool = True, return_params: bool = False):
        """The tip position within the limits nearest to each point, (n, 3).

        Bounded least squares over every module's ``[alpha, beta, L]``, from
        ``starts`` random configurations, keeping the best; a point the tip
        reaches to ``atol`` (metres) is returned as it is.

        Parameters
        ----------
        points : array_like, shape (n, 3)
        atol : float
        starts : int
        random_state : int, optional
            Seed of the random starts.
        x0 : array_like, shape (n, n_modules, 3), optional
            A configuration per point, tried before the random starts.
        polish : bool
            Finish the best start of a point not yet reached at tight
            tolerances: where a limit is active, least squares at its default
            ones can stop short (about 1e-8 m) of a point within reach.
        return_params : bool
            Also return the configuration whose tip each result is, (n, n_modules, 3).
        """
        from scipy.optimize import least_squares

        pts = as_float_array(points, "points", ndim=2)
        if pts.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
        atol = check_float(atol, "atol", nonnegative=True)
        starts = check_int(starts, "starts", minimum=1)
        n_m = self.n_modules
        lo, hi = self.bounds()
        if x0 is not None:
            x0 = self._params(x0, "x0")
            if x0.shape != (len(pts), n_m, 3):
                raise ValueError(f"x0 must have shape ({len(pts)}, {n_m}, 3), one configuration per point, "
                                 f"got {x0.shape}")
            x0 = np.clip(x0.reshape(len(pts), -1), lo, hi)
        rng = np.random.default_rng(random_state)
        x0s = rng.uniform(np.clip(lo, -np.pi, None), np.clip(hi, None, np.pi), (starts, 3 * n_m))
        out, params = pts.copy(), np.empty((len(pts), n_m, 3))

        def jac(q):
            return self.end_jacobians(q.reshape(n_m, 3))[-1]

        for e, target in enumerate(pts):
            def res(q, t=target):
                return self.tip(q.reshape(n_m, 3)) - t

            best = np.inf
            for x in x0s if x0 is None else np.vstack([x0[e], x0s]):
                r = least_squares(res, x, bounds=(lo, hi), jac=jac)
                d = float(np.linalg.norm(r.fun))
                if d < best:
                    best, params[e] = d, r.x.reshape(n_m, 3)
                if d <= atol:
                    break
            if best > atol and polish:
                r = least_squares(res, params[e].ravel(), bounds=(lo, hi), jac=jac,
                                  xtol=1e-12, ftol=1e-12, gtol=1e-12)
                if np.linalg.norm(r.fun) < best:
                    best, params[e] = float(np.linalg.norm(r.fun)), r.x.reshape(n_m, 3)
            if best > atol:
                out[e] = self.tip(params[e])
        return (out, params) if return_params else out

    def backbone(self, params, per_module: int = 20) -> np.ndarray:
        """Points along the backbone, shape params.shape[:-2] + (n_modules * per_module + 1, 3)."""
        p = self._params(params)
        per_module = check_int(per_module, "per_module", minimum=1, maximum=100_000)
        lead = p.shape[:-2]
        flat = p.reshape(-1, self.n_modules, 3)
        pts = _core.cc_backbone(flat, per_module)
        return pts.reshape(lead + pts.shape[1:])

    def __repr__(self) -> str:
        return (f"StiffFlop(n_modules={self.n_modules}, module_length={self.module_length}, "
                f"max_stretch={self.max_stretch}, max_bending={self.max_bending:.4g})")
