"""DS-GMR: a continuum-arm motion as a GMM over [s, t, (context), attractor] (DESIGN steps 4-7, 12).

The link variables ``x(s, t)`` of a demonstration are turned into attractor
surfaces ``y = x + (kV x' + x'') / kP`` (time derivatives per arm index, by
the integrator's own differences, :func:`octoskill.dynamics.attractor`); a
GMM of the joint density of ``[s, t, c, y]`` is learnt; GMR gives
``y(s, t | c)`` back, and double integration over t for every link, from an
initial state, reproduces the motion.

Two layouts of the GMM:

``"grid"``
    Components on a regular ``n_s x n_t`` grid in (s, t), input
    covariances fixed by the grid spacing, and each component's output mean
    and input-output covariance from a weighted least-squares fit of ``y`` on
    ``(s, t, c)``, the input responsibilities as weights: GMR with a fixed
    partition of the input space, i.e. locally weighted regression written
    as a GMM (so GMR, saving and the robot policy work unchanged). Every
    component spans all demonstrations, linear or quadratic in the context
    (``context_degree``) with kernels on the demonstrated contexts added
    (``context_kernel``), so it interpolates between them.
``"em"``
    EM (scikit-learn's initialisation; E and M steps in Rust,
    :class:`octoskill.mixture.GaussianMixture`) on standardised data, with
    restarts kept by how well they reproduce the demonstration.

A reproduction is an initial-value problem, as a DMP's is: by default it
starts from the demonstration's own first state (``x0_``, ``v0_``), or from
any state given; starting on the attractor at t = 0 (``initial="attractor"``)
or from the paper's integration along s (``"integrate-s"``) is correct only
for an arm at rest and not accelerating.
"""

from __future__ import annotations

import numbers
import time
import warnings
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from ._validation import as_float_array, check_choice, check_float, check_int, show
from .defaults import MODEL
from .dynamics import attractor as attractor_of
from .dynamics import critical_damping, initial_velocity, integrate
from .link_chain import LinkChain, reach_target
from .regression import gmr, responsibilities

__all__ = ["DSGMR", "SurfaceDSGMR", "ExtrapolationWarning", "LAYOUTS", "INITIAL_STATES", "GRID_SIZES"]

LAYOUTS = ("grid", "em")
INITIAL_STATES = ("demonstration", "attractor", "integrate-s")

#: Candidate ``(n_s, n_t)`` cell counts of ``layout="grid"``, smallest first,
#: tried by ``n_components="auto"``.
GRID_SIZES = ((4, 6), (6, 10), (8, 14), (12, 20), (16, 28), (20, 36), (24, 44), (32, 56))
#: Candidate K of ``layout="em"`` tried by ``n_components="auto"``.
EM_SIZES = (5, 10, 15, 20, 30, 40)


#: ``n_components="auto"``: RMS reproduction error (% of the arm length, or
#: standardised %) within which a smaller candidate is as good as the best;
#: the search stops at the first candidate this good.
CLOSE_PCT = 0.05


def grid_candidates(n_s: int | None, n_t: int) -> list:
    """The :data:`GRID_SIZES` no finer than the data: at most about one cell per point in s
    (``n_s=None``: any) and per time step; the coarsest where none is."""
    fine = [g for g in GRID_SIZES if (n_s is None or g[0] <= 1.2 * n_s) and g[1] - 1 <= 1.2 * (n_t - 1)]
    return fine or [GRID_SIZES[0]]


def close_to_best(errors) -> np.ndarray:
    """Which candidates are as good as the best: error (%) within 10 % of the best's, or :data:`CLOSE_PCT` of it.

    ``n_components="auto"`` keeps the smallest of them: more components then
    buy nothing but size.
    """
    e = np.asarray(errors, dtype=float)
    best = e.min()
    return e <= max(1.1 * best, best + CLOSE_PCT)


class ExtrapolationWarning(UserWarning):
    """A context outside the range of the demonstrated ones: the model extrapolates."""


@dataclass(frozen=True)
class _Candidate:
    """One fitted GMM, compared with the others before any attribute is set."""

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    n_components: int
    cells: tuple | None
    kp: float
    rms_pct: float
    max_pct: float
    seconds: float


class SurfaceDSGMR(BaseEstimator):
    """DS-GMR of surfaces ``x(t, s)`` of any dimension over arm index and time.

    :class:`DSGMR` is the same model for the link chains of an arm; this
    class learns any surfaces, e.g. the robot's module parameters.

    Parameters
    ----------
    n_components : "auto", int, (int, int) or "bic"
        Size of the GMM. ``"auto"`` chooses it (and kP if ``kp="auto"``)
        by the reproduction's error among a fixed list of candidates (see
        :meth:`fit`; the list, not a clock, bounds the cost, so that the
        same data always give the same model). An int is K; with
        ``layout="grid"`` a pair ``(n_s, n_t)`` gives the cells (an int K
        is laid out as about K cells with ``n_t ~ 1.7 n_s``, as the candidates).
        ``"bic"`` (``layout="em"`` only) picks K in ``1..max_components``
        by the Bayesian information criterion.
    kp : float or "auto"
        Stiffness of the spring pulling each variable to its attractor, in
        units of normalised time (t in [0, 1]). ``"auto"`` tries 300, 600
        and 1200 with ``n_components="auto"``.
    kv : float, optional
        Damping; ``None`` is critical damping ``2 sqrt(kp)``.
    layout : {"grid", "em"}
        Where the components sit, see the module notes.
    initial : {"demonstration", "attractor", "integrate-s"}
        Initial state of a reproduction. ``"demonstration"``: the
        demonstration's first pose and velocity (``x0_``, ``v0_``), and the
        attractor is computed from that velocity. ``"attractor"``: at rest
        on the attractor at t = 0, and ``"integrate-s"``: the paper's
        spring-damper integrated along s at t = 0; both are right only for
        an arm at rest and not accelerating at t = 0, and the attractor is
        then computed from rest.
    width : float or (float, float)
        ``layout="grid"``: standard deviation of the input Gaussians in
        units of the grid spacing, in s and t (one number for both).
    n_init : int
        ``layout="em"``: EM restarts, each from its own k-means initialisation.
    selection : {"reproduction", "likelihood"}
        ``layout="em"``: which restart to keep. EM's optima differ little in
        likelihood but a lot in reproduction, so the default keeps the one
        that reproduces the demonstration best.
    max_components : int
        Largest K tried by ``n_components="bic"``.
    reg_covar : float
        Added to the diagonal of every covariance (standardised units for
        EM; the residual covariance of a grid cell, in data units).
    em : {"octoskill", "sklearn"}
        EM implementation for ``layout="em"``: octoskill's Rust E and M
        steps or scikit-learn's (for comparison; the same initialisation).
    context_degree : {1, 2}
        The GMM's inputs for a context ``c``: its standardised value ``z``
        (1), or ``z`` and the products ``z_i z_j`` (2), so that each
        component is linear or quadratic in the context. A reach's link
        variables are not linear in its target (a bend that travels further
        changes every link behind it); on the shipped target family the
        quadratic inputs took the held-out end-tip error from 9.7 % to 3.2 %
        of the arm length, the motion's from 5.5 % to 1.5 % (median,
        benches/generalisation.py, without the kernel inputs).
    context_kernel : "auto", float or None
        Also give the GMM one kernel input per demonstration,
        ``exp(-|c - c_n|^2 / (2 h^2))`` for its context ``c_n``, so that the
        polynomial's misfit is interpolated between the demonstrations
        (universal kriging's trend plus kernel): ``h`` in the context's own
        units, ``"auto"`` the median distance from a demonstrated context to
        its nearest other one, None for the polynomial alone. On the shipped
        target family the kernel inputs took the held-out end tip from 3.2 %
        to 0.99 % and the motion from 1.5 % to 0.51 % (median); at 0.8 and
        2 times the spacing, 2.3 % / 1.2 % and 1.5 % / 0.57 %
        (``benches/generalisation.py --context-kernel H``). On a second
        family, simulated by the same script (``--family validation``)
        and used for nothing else, they changed little (1.63 -> 1.58 %,
        0.81 -> 0.80 %).
    random_state : int, RandomState or None
        Seed of EM's initialisation (scikit-learn's meaning: ``None`` is
        fresh entropy); the grid layout is deterministic.

    Attributes
    ----------
    priors_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, 2 + n_f + d)
        Over ``[s, t, f..., y...]``, in data units, where ``f`` are the
        ``n_f`` context inputs (``context_degree``, ``context_kernel``; none
        without a context).
    covariances_ : ndarray, shape (K, 2 + n_f + d, 2 + n_f + d)
    n_components_ : int
        K actually used.
    grid_cells_ : tuple of int or None
        ``(n_s, n_t)`` cells of the grid layout.
    kp_, kv_ : float
        Stiffness and damping used.
    grid_shape_ : tuple of int
        ``(n_t, n_s)`` of the training surfaces; reproductions use it.
    x0_, v0_ : ndarray, shape (n_s, d)
        Initial state of the demonstration (at the mean context when there
        is one): the first frame and its velocity by the integrator's own
        differences, ``(x(dt) - x(0)) / dt``.
    n_context_ : int
        Number of context variables (0: none).
    context_kind_ : {"target", "given"} or None
        What the context is: the reach targets (``context="target"``), or
        vectors the user gave.
    context_range_ : ndarray, shape (2, n_c)
        Smallest and largest demonstrated context.
    contexts_ : ndarray, shape (n_demos, n_c)
        The demonstrated contexts (the kernel inputs' centres).
    context_width_ : float or None
        Width ``h`` of the kernel inputs (None: none).
    selection_ : list of dict
        Every candidate fitted: size, kP, RMS and max error (%), seconds.
    fit_seconds_ : float
        Wall time of :meth:`fit`.
    bic_ : dict, only with ``n_components="bic"``
        BIC per K tried.
    """

    def __init__(self, n_components=MODEL["n_components"], kp=MODEL["kp"], kv=None, *,
                 layout=MODEL["layout"], initial=MODEL["initial"], width=MODEL["width"], n_init=3,
                 selection="reproduction",
                 max_components=30, reg_covar=1e-6, em="octoskill", context_degree=2,
                 context_kernel=MODEL["context_kernel"], random_state=None):
        self.n_components = n_components
        self.kp = kp
        self.kv = kv
        self.layout = layout
        self.initial = initial
        self.width = width
        self.n_init = n_init
        self.selection = selection
        self.max_components = max_components
        self.reg_covar = reg_covar
        self.em = em
        self.context_degree = context_degree
        self.context_kernel = context_kernel
        self.random_state = random_state

    # -- parameters ----------------------------------------------------------
    def _check_params(self):
        check_choice(self.layout, "layout", LAYOUTS)
        n = self.n_components
        if isinstance(n, str):
            allowed = ("auto", "bic") if self.layout == "em" else ("auto",)
            if n not in allowed:
                raise ValueError(f"n_components must be a positive integer or one of {allowed} with "
                                 f"layout={self.layout!r}, got {show(n)}")
        elif isinstance(n, (tuple, list)):
            if self.layout != "grid" or len(n) != 2:
                raise ValueError(f"n_components as a pair (n_s, n_t) needs layout='grid', got {show(n)}")
            for v, name in zip(n, ("n_components[0]", "n_components[1]")):
                check_int(v, name, minimum=1)
        else:
            check_int(n, "n_components", minimum=1)
        if isinstance(self.kp, str):
            check_choice(self.kp, "kp", ("auto",))
        else:
            check_float(self.kp, "kp", positive=True)
        if self.kv is not None:
            check_float(self.kv, "kv", nonnegative=True)
        check_choice(self.initial, "initial", INITIAL_STATES)
        if isinstance(self.width, (tuple, list)):
            if len(self.width) != 2:
                raise ValueError(f"width must be a number or a pair (s, t), got {show(self.width)}")
            for v in self.width:
                check_float(v, "width", positive=True)
        else:
            check_float(self.width, "width", positive=True)
        check_int(self.n_init, "n_init", minimum=1)
        check_choice(self.selection, "selection", ("reproduction", "likelihood"))
        check_int(self.max_components, "max_components", minimum=1)
        check_float(self.reg_covar, "reg_covar", positive=True)
        check_choice(self.em, "em", ("octoskill", "sklearn"))
        check_int(self.context_degree, "context_degree", minimum=1, maximum=2)
        if isinstance(self.context_kernel, str):
            check_choice(self.context_kernel, "context_kernel", ("auto",))
        elif self.context_kernel is not None:
            check_float(self.context_kernel, "context_kernel", positive=True)
        rs = self.random_state
        if rs is not None and (isinstance(rs, bool) or not isinstance(rs, (numbers.Integral,
                                                                          np.random.RandomState))):
            raise TypeError(f"random_state must be an int, a numpy RandomState or None, got {show(rs)}")

    def _widths(self):
        w = self.width
        return (float(w), float(w)) if np.ndim(w) == 0 else (float(w[0]), float(w[1]))

    def _damping(self, kp) -> float:
        return critical_damping(kp) if self.kv is None else float(self.kv)

    # -- the demonstrations ------------------------------------------------------
    def _surfaces(self, demos):
        """Check demonstrations; returns a list of (n_t, n_s, d) arrays."""
        if isinstance(demos, np.ndarray) or not isinstance(demos, (list, tuple)):
            demos = [demos]
        if not demos:
            raise ValueError("chain must hold at least one demonstration")
        xs = [_surfaces(d) for d in demos]
        if any(x.shape != xs[0].shape for x in xs):
            raise ValueError(f"all demonstrations must share one grid (n_t, n_s, d); got shapes "
                             f"{sorted({x.shape for x in xs})}")
        return xs

    def _contexts(self, context, demos, n):
        if context is None:
            return np.zeros((n, 0))
        if isinstance(context, str):
            check_choice(context, "context", ("target",))
            if not all(isinstance(d, LinkChain) for d in demos):
                raise TypeError("context='target' needs link chains (the reach target is the tip at the end)")
            return np.stack([reach_target(d) for d in demos])
        c = as_float_array(context, "context")
        if c.ndim == 1 and n == 1:
            c = c[None]
        if c.ndim != 2 or c.shape[0] != n or c.shape[1] < 1:
            raise ValueError(f"context must have shape (n_demos={n}, n_c >= 1), got {c.shape}")
        return c

    def _initial_states(self, xs, dt):
        x0 = np.stack([x[0] for x in xs])
        v0 = np.stack([initial_velocity(x, dt) for x in xs])
        return x0, v0

    def training_data(self, x, context=None, *, kp=None, v0=None) -> np.ndarray:
        """The joint data ``[s, t, c, y]`` of surfaces, shape (n_demos * n_t * n_s, 2 + n_c + d).

        Parameters
        ----------
        x : ndarray, shape (n_t, n_s, d), LinkChain, or a list of them
            Demonstrations on one grid.
        context : ndarray, shape (n_demos, n_c), optional
            The context inputs ``c`` as they are (:meth:`fit` gives the
            features of ``context_degree`` and ``context_kernel``).
        kp : float, optional
            Stiffness of the attractor; the estimator's ``kp`` by default.
        v0 : ndarray, shape (n_demos, n_s, d), optional
            Initial velocities; by default per ``initial``: the
            demonstrations' own for ``"demonstration"``, else zero.
        """
        xs = self._surfaces(x)
        c = self._contexts(context, x if isinstance(x, (list, tuple)) else [x], len(xs))
        kp = (MODEL["kp"] if isinstance(self.kp, str) else self.kp) if kp is None else kp
        n_t, n_s, d = xs[0].shape
        dt = 1.0 / (n_t - 1)
        if v0 is None:
            v0 = (self._initial_states(xs, dt)[1] if self.initial == "demonstration"
                  else np.zeros((len(xs), n_s, d)))
        rows = []
        for x, ci, vi in zip(xs, c, v0):
            y = attractor_of(x, dt, kp, self._damping(kp), v0=vi)
            rows.append(np.column_stack([_grid_inputs((n_t, n_s), ci), y.reshape(-1, d)]))
        return np.concatenate(rows)

    # -- fitting -------------------------------------------------------------------
    def fit(self, chain, context=None):
        """Learn the attractor surfaces of one or several demonstrations.

        Parameters
        ----------
        chain : ndarray, shape (n_t, n_s, d), or a sequence of them
            Demonstrations on one grid (:class:`DSGMR` takes link chains).
        context : ndarray, shape (n_demos, n_c), optional
            A context vector per demonstration (e.g. the reach target); the
            GMM is then over ``[s, t, c, y]`` and every prediction is
            conditioned on a context.

        Returns
        -------
        self

        Notes
        -----
        With ``n_components="auto"`` the candidates (:data:`GRID_SIZES` or
        :data:`EM_SIZES`, times the kP candidates with ``kp="auto"``) are
        fitted smallest first; each is scored by reproducing every
        demonstration from its own initial state and measuring the 3-D
        point error (link chains) or the standardised surface error, until
        one reproduces within 0.05 % of the arm length. The smallest
        candidate whose RMS error is within 10 % (or 0.05 % of the arm
        length) of the best one fitted is kept: more components then buy
        nothing but size.
        """
        self._check_params()
        demos = chain if isinstance(chain, (list, tuple)) else [chain]
        if not demos:
            raise ValueError("chain must hold at least one demonstration")
        self._check_demos(demos)
        xs = self._surfaces(demos)
        raw = self._contexts(context, demos, len(xs))
        c_mean, c_scale = _context_scaling(raw)
        c_width = self._kernel_width(raw)
        c = _feature_map(raw, c_mean, c_scale, self.context_degree, raw, c_width)
        n_t, n_s, d = xs[0].shape
        dt = 1.0 / (n_t - 1)
        x0, v0 = self._initial_states(xs, dt)
        # The attractor of a start at rest (the paper's) or of the demonstration's own start.
        v0_att = v0 if self.initial == "demonstration" else np.zeros_like(v0)
        targets = self._targets(demos, xs)
        kps = (300.0, 600.0, 1200.0) if self.kp == "auto" else (float(self.kp),)
        auto = self.n_components == "auto"
        if self.layout == "grid":
            sizes = grid_candidates(n_s, n_t) if auto else [self._grid_cells(self.n_components)]
        elif auto:
            sizes = list(EM_SIZES)
        elif self.n_components == "bic":
            sizes = ["bic"]
        else:
            sizes = [int(self.n_components)]
        n_points = len(xs) * n_t * n_s
        k_asked = None if auto or sizes[0] == "bic" else int(np.prod(sizes[0]))
        if k_asked is not None and k_asked > n_points:
            raise ValueError(f"n_components={show(self.n_components)} is larger than the {n_points} training points")

        rng = np.random.RandomState(self.random_state) if not isinstance(
            self.random_state, np.random.RandomState) else self.random_state
        start = time.perf_counter()
        tried, bic = [], {}
        with threadpool_limits(1):
            for kp in kps:
                data = self.training_data(xs, c if c.shape[1] else None, kp=kp, v0=v0_att)
                for size in sizes:
                    t0 = time.perf_counter()
                    if self.layout == "grid":
                        gmms = [self._fit_grid(data, size, c, d)]
                    else:
                        gmms = self._fit_em(data, size, rng, bic)
                    for priors, means, covs, k, cells in gmms:
                        rms, mx = self._score(priors, means, covs, kp, xs, x0, v0, c, targets, demos)
                        tried.append(_Candidate(priors, means, covs, k, cells, kp, rms, mx,
                                                time.perf_counter() - t0))
                    # A candidate this close is kept by any outcome of the larger
                    # ones, which cost the most: stop there.
                    if auto and len(kps) == 1 and min(t.rms_pct for t in tried) <= CLOSE_PCT:
                        break
        best = self._choose(tried, auto)
        self._set_fitted(best, (n_t, n_s), x0, v0, c)
        self.n_context_ = raw.shape[1]
        self.context_mean_, self.context_scale_ = c_mean, c_scale
        self.context_width_ = c_width
        self.context_range_ = np.stack([raw.min(axis=0), raw.max(axis=0)]) if raw.shape[1] else np.zeros((2, 0))
        self.contexts_ = raw.copy()
        self.context_kind_ = None if context is None else ("target" if isinstance(context, str) else "given")
        self.selection_ = [dict(n_components=t.n_components, cells=t.cells, kp=t.kp, rms_pct=t.rms_pct,
                                max_pct=t.max_pct, seconds=t.seconds) for t in tried]
        if bic:
            self.bic_ = bic
        self.fit_seconds_ = time.perf_counter() - start
        return self

    def _check_demos(self, demos):
        pass

    def _kernel_width(self, raw):
        """Width of the kernel inputs (the context's units), or None for none.

        ``"auto"``: the median distance from a demonstrated context to its
        nearest other one, the spacing of the demonstrations.
        """
        if self.context_kernel is None or raw.shape[1] == 0 or len(raw) < 2:
            return None
        if not isinstance(self.context_kernel, str):
            return float(self.context_kernel)
        width = _median_spacing(raw)
        return width if width > 0 else None

    def _targets(self, demos, xs):
        return None

    def _grid_cells(self, n):
        """``(n_s, n_t)`` cells: as given, or about K of them shaped like :data:`GRID_SIZES` (n_t ~ 1.7 n_s)."""
        if isinstance(n, (tuple, list)):
            return tuple(int(v) for v in n)
        n_s = max(1, round(np.sqrt(n / 1.7)))
        return n_s, max(1, round(n / n_s))

    def _fit_grid(self, data, cells, c, d):
        """Components on a (s, t) grid, each a weighted least-squares fit of y on (s, t, c).

        Every demonstration has the same (s, t) grid (rows demonstration by
        demonstration), so a cell's weights are those of one grid repeated,
        and with the context centred on its mean the normal equations split
        into an (s, t) block and a context block: all cells come from a few
        matrix products over the grid, without a pass per cell over the data.
        """
        n_cs, n_ct = cells
        n_c = c.shape[1]
        # Cells of equal width in s (centres at their middles, so that with one
        # cell per module they are the robot's modules) and centres from the
        # first to the last frame in t.
        s_k, t_k = (np.arange(n_cs) + 0.5) / n_cs, np.linspace(0, 1, n_ct)
        w_s, w_t = self._widths()
        cov_st = np.diag([(w_s / n_cs) ** 2, (w_t / max(n_ct - 1, 1)) ** 2])
        centres = np.array([(a, b) for b in t_k for a in s_k])               # (K, 2), s inner
        k = len(centres)
        n_demos = len(c)
        n_grid = len(data) // n_demos
        st = data[:n_grid, :2]
        h = responsibilities(np.full(k, 1.0 / k), centres, np.broadcast_to(cov_st, (k, 2, 2)),
                             st, [0, 1])                                     # (n_grid, K)
        # Weights far from a cell underflow to subnormal numbers, which make
        # the products below ten times slower; below 1e-15 they change no fit.
        h[h < 1e-15] = 0.0
        ys = data[:, 2 + n_c:].reshape(n_demos, n_grid, d)
        weight = n_demos * h.sum(axis=0)                                      # (K,)

        # Every weighted sum a cell needs, as one product with the weights:
        # moments of a = [1, s, t] (the (s, t) block's regressors, re-centred
        # per cell below), of a y, of y y^T, and of y per demonstration.
        a = np.column_stack([np.ones(n_grid), st])                            # (n_grid, 3)
        y_sum = ys.sum(axis=0)                                                # (n_grid, d)
        parts = [(a[:, :, None] * a[:, None, :]).reshape(n_grid, 9),
                 (a[:, :, None] * y_sum[:, None, :]).reshape(n_grid, 3 * d),
                 np.einsum("ngi,ngj->gij", ys, ys).reshape(n_grid, d * d),
                 ys.transpose(1, 0, 2).reshape(n_grid, n_demos * d)]
        moments = (np.concatenate(parts, axis=1).T @ h).T                     # (K, m)
        cut = np.cumsum([p.shape[1] for p in parts])[:-1]
        m_aa, m_ay, m_yy, m_hy = np.split(moments, cut, axis=1)
        s_aa = m_aa.reshape(k, 3, 3) * n_demos
        s_ay = m_ay.reshape(k, 3, d)
        shift = np.zeros((k, 3, 3))
        shift[:, 0, 0] = shift[:, 1, 1] = shift[:, 2, 2] = 1.0
        shift[:, 1, 0], shift[:, 2, 0] = -centres[:, 0], -centres[:, 1]
        gram = shift @ s_aa @ np.swapaxes(shift, 1, 2)
        # Minimum norm where a cell's data do not determine a slope (cells
        # finer than the data's own grid): that slope is 0.
        beta_a = np.linalg.pinv(gram, rcond=1e-12, hermitian=True) @ (shift @ s_ay)   # (K, 3, d)

        # Context block: the demonstrated directions of the centred context
        # (none across them), the same Gram matrix for every cell but its weight.
        c_mean = c.mean(axis=0) if n_c else np.zeros(0)
        basis = _context_basis(c)                                             # (n_c, r)
        z = (c - c_mean) @ basis                                              # (n_demos, r)
        s_zy = np.einsum("nr,knd->krd", z, m_hy.reshape(k, n_demos, d))       # (K, r, d)
        beta_z = np.linalg.solve(z.T @ z, s_zy) / h.sum(axis=0)[:, None, None] if z.shape[1] else s_zy

        # Residual covariance from the same moments: sum w y y^T minus the fit's part.
        s_yy = m_yy.reshape(k, d, d)
        explained = np.swapaxes(beta_a, 1, 2) @ (shift @ s_ay) + np.swapaxes(beta_z, 1, 2) @ s_zy
        resid = (s_yy - explained) / weight[:, None, None]
        resid = 0.5 * (resid + np.swapaxes(resid, 1, 2))
        # Cancellation can leave round-off below zero: clip, then regularise.
        lam, vec = np.linalg.eigh(resid)
        resid = (vec * np.maximum(lam, 0.0)[:, None, :]) @ np.swapaxes(vec, 1, 2) + self.reg_covar * np.eye(d)

        # Every component shares the context's Gaussian, so it cancels in the
        # responsibilities: each cell spans all contexts.
        c_cov = (np.cov(c.T, bias=True).reshape(n_c, n_c) + 1e-12 * np.eye(n_c)) if n_c else np.zeros((0, 0))
        if n_c:
            c_cov += np.diag(np.maximum(np.diag(c_cov), 1e-12) * 1e-6)
        p_in = 2 + n_c
        s_in = np.zeros((p_in, p_in))
        s_in[:2, :2] = cov_st
        s_in[2:, 2:] = c_cov
        # Slopes in the context's own coordinates (none across the basis).
        b = np.concatenate([np.swapaxes(beta_a[:, 1:], 1, 2), np.swapaxes(beta_z, 1, 2) @ basis.T], axis=2)
        means = np.concatenate([centres, np.broadcast_to(c_mean, (k, n_c)), beta_a[:, 0]], axis=1)
        covs = np.zeros((k, p_in + d, p_in + d))
        covs[:, :p_in, :p_in] = s_in
        covs[:, p_in:, :p_in] = b @ s_in
        covs[:, :p_in, p_in:] = np.swapaxes(b @ s_in, 1, 2)
        covs[:, p_in:, p_in:] = resid + b @ s_in @ np.swapaxes(b, 1, 2)
        return np.full(k, 1.0 / k), means, covs, k, (n_cs, n_ct)

    def _mixture(self, k, seed, n_init):
        if self.em == "sklearn":
            from sklearn.mixture import GaussianMixture
        else:
            from .mixture import GaussianMixture
        return GaussianMixture(k, covariance_type="full", init_params="kmeans", n_init=n_init,
                               reg_covar=self.reg_covar, max_iter=500, random_state=seed)

    def _fit_em(self, data, k, rng, bic):
        """EM fits on standardised data, back in data units: [(priors, means, covs, K, tag), ...]."""
        z, centre, scale = _standardise(data)

        def back(gm):
            cov = gm.covariances_ * np.outer(scale, scale)
            return gm.weights_.copy(), gm.means_ * scale + centre, 0.5 * (cov + np.swapaxes(cov, 1, 2))

        if k == "bic":
            best = None
            for kk in range(1, min(self.max_components, len(z) // 7) + 1):
                gm = self._mixture(kk, rng.randint(2**31 - 1), self.n_init).fit(z)
                bic[kk] = float(gm.bic(z))
                if best is None or bic[kk] < bic[best[0]]:
                    best = (kk, gm)
            return [(*back(best[1]), best[0], None)]
        if self.selection == "likelihood" or self.n_init == 1:
            return [(*back(self._mixture(k, rng, self.n_init).fit(z)), k, None)]
        # Every restart is scored by reproduction; the caller keeps the best.
        return [(*back(self._mixture(k, int(seed), 1).fit(z)), k, None)
                for seed in rng.randint(2**31 - 1, size=self.n_init)]

    def _reproduce_surfaces(self, priors, means, covs, kp, shape, x0, v0, c, initial):
        """Integrate the GMR attractor of one model from one initial state."""
        n_t, n_s = shape
        y = _attractor_on_grid(priors, means, covs, shape, c)
        kv = self._damping(kp)
        if initial == "demonstration":
            start, vel = x0, v0
        elif initial == "attractor":
            start, vel = y[0], np.zeros_like(y[0])
        else:  # the paper: a spring-damper along s at t = 0, from the base at rest
            start, vel = integrate(y[0], 1.0 / (n_s - 1), kp, kv), np.zeros_like(y[0])
        return integrate(y, 1.0 / (n_t - 1), kp, kv, x0=start, v0=vel)

    def _score(self, priors, means, covs, kp, xs, x0, v0, c, targets, demos):
        """RMS and max reproduction error over the demonstrations (% of arm length, or standardised)."""
        sq, worst = [], 0.0
        spread = np.concatenate(xs).reshape(-1, xs[0].shape[-1]).std(axis=0)
        spread[spread < 1e-12] = 1.0
        for i, x in enumerate(xs):
            rep = self._reproduce_surfaces(priors, means, covs, kp, x.shape[:2], x0[i], v0[i], c[i],
                                           self.initial)
            e = self._errors(rep, x, i, targets, demos, spread)
            sq.append(np.mean(e**2))
            worst = max(worst, float(e.max()))
        return float(np.sqrt(np.mean(sq))), worst

    def _errors(self, rep, x, i, targets, demos, spread):
        return np.sqrt(np.mean(((rep - x) / spread) ** 2, axis=-1)) * 100.0

    @staticmethod
    def _choose(tried, auto):
        """The candidate to keep: the best, or with ``auto`` the smallest one close to the best."""
        best = min(tried, key=lambda t: t.rms_pct)
        if not auto:
            return best
        close = [t for t, ok in zip(tried, close_to_best([t.rms_pct for t in tried])) if ok]
        return min(close, key=lambda t: (t.n_components, t.rms_pct))

    def _set_fitted(self, best, shape, x0, v0, c):
        self.priors_ = best.priors / best.priors.sum()
        self.means_ = best.means
        self.covariances_ = best.covariances
        self.n_components_ = best.n_components
        self.grid_cells_ = best.cells
        self.kp_ = float(best.kp)
        self.kv_ = self._damping(best.kp)
        self.grid_shape_ = tuple(shape)
        self._set_initial_states(x0, v0, c)

    def _set_initial_states(self, x0, v0, c):
        """Initial states as an affine function of the context's features ``c`` (constant without them)."""
        n = len(x0)
        if c.shape[1] == 0:
            self.x0_, self.v0_ = x0.mean(axis=0), v0.mean(axis=0)
            self.x0_coef_ = self.v0_coef_ = np.zeros((0,) + x0.shape[1:])
            self.features_mean_ = np.zeros(0)
            return
        mean = c.mean(axis=0)
        basis = _context_basis(c)
        a = (c - mean) @ basis
        # Least squares of minimum norm in the demonstrated directions of the
        # context; the slopes across them are 0.
        coef = [(basis @ np.linalg.lstsq(a, z.reshape(n, -1), rcond=1e-10)[0]).reshape((-1,) + z.shape[1:])
                for z in (x0, v0)]
        self.x0_, self.v0_ = x0.mean(axis=0), v0.mean(axis=0)
        self.x0_coef_, self.v0_coef_ = coef
        self.features_mean_ = mean

    # -- construction from a given GMM -------------------------------------------------
    @classmethod
    def from_gmm(cls, priors, means, covariances, *, kp, grid_shape, kv=None, x0=None, v0=None,
                 n_context=0, **params):
        """A fitted model from a given GMM over ``[s, t, c, y]`` (as ``gmr.GMM`` offers).

        Parameters
        ----------
        priors : array_like, shape (K,)
        means : array_like, shape (K, 2 + n_context + d)
        covariances : array_like, shape (K, D, D)
        kp : float
            Stiffness of the dynamical system.
        grid_shape : (int, int)
            ``(n_t, n_s)`` of reproductions.
        kv : float, optional
            Damping; critical by default.
        x0, v0 : array_like, shape (n_s, d), optional
            Initial state of reproductions; without ``x0`` they start at rest
            on the attractor at t = 0 (``initial="attractor"``).
        n_context : int
            Number of context variables among the inputs.
        **params
            Other estimator parameters (``layout``, ...), kept for reference.
        """
        priors = as_float_array(priors, "priors", ndim=1)
        if (priors < 0).any() or priors.sum() <= 0:
            raise ValueError("priors must be non-negative with a positive sum")
        k = len(priors)
        means = as_float_array(means, "means", ndim=2)
        if means.shape[0] != k:
            raise ValueError(f"means must have shape (K={k}, D), got {means.shape}")
        dim = means.shape[1]
        covs = as_float_array(covariances, "covariances", shape=(k, dim, dim))
        n_context = check_int(n_context, "n_context", minimum=0)
        d = dim - 2 - n_context
        if d < 1:
            raise ValueError(f"means have {dim} dimensions: too few for [s, t], {n_context} context "
                             "variables and at least one output")
        n_t, n_s = (check_int(v, "grid_shape", minimum=2) for v in grid_shape)
        params.setdefault("initial", "attractor" if x0 is None else "demonstration")
        m = cls(n_components=k, kp=kp, kv=kv, **params)
        m._check_params()
        m.priors_ = priors / priors.sum()
        m.means_, m.covariances_ = means, 0.5 * (covs + np.swapaxes(covs, 1, 2))
        m.n_components_, m.grid_cells_ = k, None
        m.kp_, m.kv_ = float(kp), m._damping(float(kp))
        m.grid_shape_ = (n_t, n_s)
        m.n_context_ = n_context
        shape = (n_s, d)
        z = np.zeros(shape)
        x0 = z if x0 is None else as_float_array(x0, "x0", shape=shape)
        v0 = z if v0 is None else as_float_array(v0, "v0", shape=shape)
        m.x0_, m.v0_ = x0, v0
        m.x0_coef_ = m.v0_coef_ = np.zeros((n_context,) + shape)
        # The GMM's context inputs are the context itself.
        m.set_params(context_degree=1, context_kernel=None)
        m.context_mean_, m.context_scale_, m.features_mean_ = np.zeros(n_context), 1.0, np.zeros(n_context)
        m.context_width_ = None
        m.context_range_ = np.full((2, n_context), [[-np.inf], [np.inf]]) if n_context else np.zeros((2, 0))
        m.context_kind_ = "given" if n_context else None
        m.contexts_ = np.zeros((0, n_context))
        return m

    # -- prediction ------------------------------------------------------------------
    def _check_context(self, context):
        check_is_fitted(self, "means_")
        if self.n_context_ == 0:
            if context is not None:
                raise ValueError("this model was fitted without a context; call without context=")
            return np.zeros(0)
        if context is None:
            raise ValueError(f"this model is conditioned on a context of {self.n_context_} values: "
                             "pass context=")
        c = as_float_array(context, "context", shape=(self.n_context_,))
        lo, hi = self.context_range_
        if ((c < lo) | (c > hi)).any():
            warnings.warn(f"context {np.round(c, 6).tolist()} lies outside the demonstrated range "
                          f"[{np.round(lo, 6).tolist()}, {np.round(hi, 6).tolist()}]: the model extrapolates",
                          ExtrapolationWarning, stacklevel=3)
        return _feature_map(c[None], self.context_mean_, self.context_scale_, self.context_degree,
                            self.contexts_, self.context_width_)[0]

    def attractor(self, s, t, context=None, *, return_cov: bool = False, cov_mode: str = "moment"):
        """Attractor ``y(s, t | c)`` by GMR.

        Parameters
        ----------
        s, t : array_like
            Arm index and normalised time, broadcast against each other.
        context : array_like, shape (n_context_,), optional
            Required for a model fitted with a context.
        return_cov : bool
            Also return the GMR covariance.
        cov_mode : {"moment", "weighted"}
            See :func:`octoskill.gmr`.

        Returns
        -------
        mean : ndarray, shape broadcast(s, t).shape + (d,)
        cov : ndarray, shape broadcast(s, t).shape + (d, d)
            Only if ``return_cov``.
        """
        c = self._check_context(context)
        s = as_float_array(s, "s", min_size=0)
        t = as_float_array(t, "t", min_size=0)
        try:
            s, t = np.broadcast_arrays(s, t)
        except ValueError:
            raise ValueError(f"s and t must broadcast together, got shapes {np.shape(s)} and {np.shape(t)}") from None
        q = np.column_stack([s.ravel(), t.ravel(), np.tile(c, (s.size, 1))])
        n_in = 2 + len(c)
        dim = self.means_.shape[1]
        d = dim - n_in
        out = gmr(self.priors_, self.means_, self.covariances_, q, list(range(n_in)), list(range(n_in, dim)),
                  return_cov=return_cov, cov_mode=cov_mode)
        if return_cov:
            return out[0].reshape(s.shape + (d,)), out[1].reshape(s.shape + (d, d))
        return out.reshape(s.shape + (d,))

    def attractor_surfaces(self, context=None) -> np.ndarray:
        """The attractor on the training grid, shape (n_t, n_s, d)."""
        c = self._check_context(context)
        return _attractor_on_grid(self.priors_, self.means_, self.covariances_, self.grid_shape_, c)

    def initial_state(self, context=None):
        """The demonstrations' initial pose and velocity (for a context: their affine fit), (n_s, d) each."""
        return self._initial_state(self._check_context(context))

    def _initial_state(self, c):
        dc = c - self.features_mean_
        return (self.x0_ + np.tensordot(dc, self.x0_coef_, axes=1),
                self.v0_ + np.tensordot(dc, self.v0_coef_, axes=1))

    def _reproduce(self, context, x0, v0, initial):
        check_is_fitted(self, "means_")
        initial = check_choice(self.initial if initial is None else initial, "initial", INITIAL_STATES)
        c = self._check_context(context)
        shape = self.x0_.shape
        if x0 is not None:
            x0 = as_float_array(x0, "x0", shape=shape)
            v0 = np.zeros(shape) if v0 is None else as_float_array(v0, "v0", shape=shape)
            initial = "demonstration"
        elif v0 is not None:
            raise ValueError("v0 needs x0: give the initial pose with its velocity")
        else:
            x0, v0 = self._initial_state(c)
        return self._reproduce_surfaces(self.priors_, self.means_, self.covariances_, self.kp_,
                                        self.grid_shape_, x0, v0, c, initial)

    def reproduce(self, context=None, x0=None, v0=None, *, initial=None) -> np.ndarray:
        """Reproduce the motion by double integration of the GMR attractor.

        Parameters
        ----------
        context : array_like, shape (n_context_,), optional
            Required for a model fitted with a context.
        x0, v0 : array_like, shape (n_s, d), optional
            Initial state. By default the demonstration's (``x0_``,
            ``v0_``; for a context, their affine fit over the
            demonstrations); a given ``x0`` without ``v0`` starts at rest.
        initial : {"demonstration", "attractor", "integrate-s"}, optional
            Overrides the estimator's ``initial`` (ignored when ``x0`` is given).

        Returns
        -------
        ndarray, shape (n_t, n_s, d)
        """
        return self._reproduce(context, x0, v0, initial)

    # -- persistence ---------------------------------------------------------------
    def _arrays(self):
        return dict(priors=self.priors_, means=self.means_, covariances=self.covariances_,
                    grid_shape=np.asarray(self.grid_shape_), x0=self.x0_, v0=self.v0_,
                    x0_coef=self.x0_coef_, v0_coef=self.v0_coef_, context_mean=self.context_mean_,
                    context_scale=np.asarray(self.context_scale_), features_mean=self.features_mean_,
                    context_range=self.context_range_, contexts=self.contexts_)

    def save(self, path, *, overwrite: bool = False):
        """Save the fitted model (format: :mod:`octoskill.persistence`, no pickle)."""
        from .persistence import save_arrays

        check_is_fitted(self, "means_")
        params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.get_params().items()}
        if not isinstance(params["random_state"], (numbers.Integral, type(None))):
            params["random_state"] = None
        meta = dict(params=params, kp_=self.kp_, kv_=self.kv_, n_components_=self.n_components_,
                    grid_cells_=None if self.grid_cells_ is None else list(self.grid_cells_),
                    n_context_=self.n_context_, context_kind_=self.context_kind_,
                    context_width_=self.context_width_, **self._meta())
        return save_arrays(path, type(self).__name__, self._arrays(), meta, overwrite=overwrite)

    def _meta(self):
        return {}

    @classmethod
    def load(cls, path):
        """Load a model saved by :meth:`save`; refuses corrupted, edited or newer files."""
        from .persistence import load_arrays

        a, meta = load_arrays(path, cls.__name__)
        try:
            params = dict(meta["params"])
            if isinstance(params.get("n_components"), list):
                params["n_components"] = tuple(params["n_components"])
            given = {k: params.pop(k) for k in ("n_components", "kp", "kv", "context_degree", "context_kernel")
                     if k in params}
            m = cls.from_gmm(a["priors"], a["means"], a["covariances"], kp=meta["kp_"], kv=meta["kv_"],
                             grid_shape=tuple(int(v) for v in a["grid_shape"]), x0=a["x0"], v0=a["v0"],
                             n_context=a["features_mean"].shape[0], **cls._load_kwargs(meta, a), **params)
            # The hyper-parameters as given ("auto" stays "auto"), the fitted values as fitted.
            m.set_params(**given)
            m.n_components_ = meta["n_components_"]
            m.grid_cells_ = None if meta["grid_cells_"] is None else tuple(meta["grid_cells_"])
            m.x0_coef_, m.v0_coef_ = a["x0_coef"], a["v0_coef"]
            m.n_context_ = meta["n_context_"]
            m.context_mean_, m.context_range_ = a["context_mean"], a["context_range"]
            m.context_scale_, m.features_mean_ = float(a["context_scale"]), a["features_mean"]
            m.context_kind_ = meta["context_kind_"]
            m.contexts_ = a["contexts"]
            # Files from before the kernel inputs have none.
            m.context_width_ = meta.get("context_width_")
            m._restore(meta, a)
            m._check_params()
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path} is not a valid {cls.__name__} file ({exc})") from None
        return m

    @staticmethod
    def _load_kwargs(meta, arrays):
        """Extra keyword arguments of :meth:`from_gmm` from a saved file."""
        return {}

    def _restore(self, meta, arrays):
        """Fitted attributes of a subclass from a saved file."""


class DSGMR(SurfaceDSGMR):
    """Dynamical system with a GMR attractor over arm index and time, for the link chains of an arm.

    Learns one or several demonstrations of a skill (:class:`LinkChain`
    objects on one grid and in one base frame), optionally with a context
    per demonstration (``context="target"``: each reach's target,
    :func:`octoskill.reach_target`), and reproduces the motion as a
    :class:`LinkChain`. Parameters, attributes and methods are those of
    :class:`SurfaceDSGMR` (which learns any surfaces, e.g. the robot's),
    with the surfaces ``x = [th_z, th_y, th_x, dL]`` over (t, link):
    ``n_s`` there is the number of links, ``d = 4``, and the errors that
    choose and score models are 3-D point errors in % of the arm length.

    Attributes
    ----------
    base_rotation_ : ndarray, shape (3, 3)
        Base frame of the training chains (a pose, not learnt).
    duration_ : float
        Mean duration of the demonstrations, seconds.
    arm_length_ : float
        Mean arm length of the demonstrations at t = 0, metres (NaN for a
        model built by :meth:`from_gmm`).

    Examples
    --------
    >>> import octoskill as o
    >>> chain = o.decompose(o.smooth(o.synthetic_reach(seed=0)))
    >>> model = o.DSGMR().fit(chain)
    >>> rep = model.reproduce()                  # a LinkChain on the training grid
    >>> rep.positions().shape
    (50, 50, 3)
    """

    def _check_demos(self, demos):
        if not all(isinstance(d, LinkChain) for d in demos):
            raise TypeError("chain must be a LinkChain (see octoskill.decompose) or a sequence of them, got "
                            + ", ".join(sorted({type(d).__name__ for d in demos})))
        base = demos[0].base_rotation
        for i, d in enumerate(demos[1:], 1):
            if np.abs(d.base_rotation - base).max() > 1e-9:
                raise ValueError(
                    f"chains 0 and {i} have different base frames: demonstrations of one skill must share "
                    "the recording's frame; decompose every arm with the same base_rotation= (for example "
                    "octoskill.link_chain.base_frame of all their points)")

    def _targets(self, demos, xs):
        base = demos[0].base_rotation
        return [_chain_points(x, base) for x in xs]

    def _errors(self, rep, x, i, targets, demos, spread):
        pts = _chain_points(rep, demos[0].base_rotation)
        return 100.0 * np.linalg.norm(pts - targets[i], axis=-1) / demos[i].arm_length

    def fit(self, chain, context=None):
        """Learn one or several demonstrations of a skill.

        Parameters
        ----------
        chain : LinkChain or sequence of LinkChain
            Demonstrations on one grid and in one base frame.
        context : "target" or ndarray, shape (n_demos, n_c), optional
            A context vector per demonstration; ``"target"`` is each
            chain's reach target (:func:`octoskill.reach_target`).

        Returns
        -------
        self
        """
        super().fit(chain, context)  # checks the chains (_check_demos)
        demos = chain if isinstance(chain, (list, tuple)) else [chain]
        self.base_rotation_ = demos[0].base_rotation.copy()
        self.duration_ = float(np.mean([d.duration for d in demos]))
        self.arm_length_ = float(np.mean([d.arm_length for d in demos]))
        return self

    @classmethod
    def from_gmm(cls, priors, means, covariances, *, kp, grid_shape, kv=None, x0=None, v0=None,
                 n_context=0, base_rotation=None, duration=1.0, **params):
        """A fitted model from a given GMM over ``[s, t, c, th_z, th_y, th_x, dL]``.

        As :meth:`SurfaceDSGMR.from_gmm`, plus ``base_rotation`` (3, 3), the
        base frame of reproductions (identity by default), and ``duration``,
        their duration in seconds.
        """
        m = super().from_gmm(priors, means, covariances, kp=kp, grid_shape=grid_shape, kv=kv, x0=x0,
                             v0=v0, n_context=n_context, **params)
        if m.means_.shape[1] - 2 - n_context != 4:
            raise ValueError("a DSGMR models link chains: its GMM needs 4 outputs [th_z, th_y, th_x, dL]")
        m.base_rotation_ = np.eye(3) if base_rotation is None else as_float_array(
            base_rotation, "base_rotation", shape=(3, 3))
        m.duration_ = check_float(duration, "duration", positive=True)
        m.arm_length_ = float("nan")
        return m

    def reproduce(self, context=None, x0=None, v0=None, *, initial=None) -> LinkChain:
        """Reproduce the motion by double integration of the GMR attractor.

        Parameters
        ----------
        context : array_like, shape (n_context_,), optional
            Required for a model fitted with a context (e.g. a reach target
            in the base frame, metres).
        x0, v0 : array_like, shape (n_links, 4), optional
            Initial link state. By default the demonstration's (``x0_``,
            ``v0_``; for a context, their affine fit over the
            demonstrations); a given ``x0`` without ``v0`` starts at rest.
        initial : {"demonstration", "attractor", "integrate-s"}, optional
            Overrides the estimator's ``initial`` (ignored when ``x0`` is given).

        Returns
        -------
        LinkChain
            On the training grid, in the training base frame.
        """
        x = self._reproduce(context, x0, v0, initial)
        if (x[..., 3] <= 0).any():
            raise ValueError("the reproduction has links of zero or negative length: the model is used "
                             "far from its demonstrations (a context or initial state outside their range?)")
        return LinkChain(x, self.base_rotation_, duration=self.duration_)

    def _arrays(self):
        return {**super()._arrays(), "base_rotation": self.base_rotation_}

    def _meta(self):
        return dict(duration=self.duration_, arm_length=self.arm_length_)

    @staticmethod
    def _load_kwargs(meta, arrays):
        return dict(base_rotation=arrays["base_rotation"], duration=meta["duration"])

    def _restore(self, meta, arrays):
        self.arm_length_ = meta["arm_length"]


#: Directions of the demonstrated contexts (of their features) whose spread is
#: below this fraction of the largest are not learnt. Four targets of one row
#: of the shipped family are nearly coplanar (spreads 0.047 : 0.029 : 0.0005),
#: and a slope fitted across that plane sent a target 1 mm off it 49 mm astray;
#: with all 15 other reaches, cutting at 0.05 instead of 0.02 lost directions
#: that mattered (held-out motion RMS 2.1 % instead of 1.5 %).
CONTEXT_RANK_TOL = 0.02


def _standardise(data):
    """``(data - centre) / scale`` per column, a constant column left unscaled: (z, centre, scale).

    EM works in standardised units: angles (~0.01 rad), lengths (~mm) and
    s, t in [0, 1] would otherwise differ by orders of magnitude.
    """
    centre = data.mean(axis=0)
    scale = data.std(axis=0)
    scale[scale < 1e-12 * max(1.0, np.abs(centre).max())] = 1.0
    return (data - centre) / scale, centre, scale


def _median_spacing(points):
    """The median distance from each of ``points`` (n, d) to its nearest other one."""
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    np.fill_diagonal(dist, np.inf)
    return float(np.median(dist.min(axis=1)))


def _context_scaling(c):
    """Centre and scale (one number: the RMS spread) of contexts ``c`` (n, n_c)."""
    if c.shape[1] == 0:
        return np.zeros(0), 1.0
    mean = c.mean(axis=0)
    scale = float(np.sqrt(((c - mean) ** 2).sum(axis=1).mean()))
    return mean, scale if scale > 0 else 1.0


def _feature_map(c, mean, scale, degree, centres=None, width=None):
    """The GMM's context inputs of contexts ``c`` (n, n_c).

    ``z = (c - mean) / scale`` [, the products ``z_i z_j``] [, the kernels
    ``exp(-|c - c_n|^2 / (2 width^2))`` of the demonstrated contexts ``c_n``].
    """
    z = (c - mean) / scale
    if c.shape[1] == 0:
        return z
    parts = [z]
    if degree == 2:
        i, j = np.triu_indices(c.shape[1])
        parts.append(z[:, i] * z[:, j])
    if width is not None:
        sq = ((c[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1)
        parts.append(np.exp(-sq / (2.0 * width**2)))
    return np.concatenate(parts, axis=1)


def _context_basis(c):
    """Orthonormal basis (n_c, r) of the directions the contexts ``c`` (n, n_c) span."""
    if c.shape[1] == 0 or len(c) < 2:
        return np.zeros((c.shape[1], 0))
    _, sv, vt = np.linalg.svd(c - c.mean(axis=0), full_matrices=False)
    return vt[sv > CONTEXT_RANK_TOL * max(sv[0], 1e-300)].T


def _grid_inputs(shape, c):
    """GMR inputs ``[s, t, c]`` of every node of a grid ``(n_t, n_s)``, t outer: (n_t * n_s, 2 + n_c)."""
    n_t, n_s = shape
    tt, ss = np.meshgrid(np.linspace(0, 1, n_t), np.linspace(0, 1, n_s), indexing="ij")
    return np.column_stack([ss.ravel(), tt.ravel(), np.tile(c, (n_t * n_s, 1))])


def _attractor_on_grid(priors, means, covs, shape, c):
    """GMR of the attractor over a grid ``(n_t, n_s)`` for context features ``c``: (n_t, n_s, d)."""
    q = _grid_inputs(shape, c)
    n_in = q.shape[1]
    return gmr(priors, means, covs, q, list(range(n_in)), list(range(n_in, means.shape[1]))).reshape(
        *shape, -1)


def _chain_points(x, base):
    """Points of link surfaces ``x`` (n_t, n_links, 4), unchecked (a poor model may shorten a link)."""
    from . import _core

    return _core.chain_positions(np.ascontiguousarray(x), base, False)


def _surfaces(x) -> np.ndarray:
    """Surfaces (n_t, n_s, d) of a LinkChain or an array, checked."""
    if isinstance(x, LinkChain):
        return x.x
    if not isinstance(x, np.ndarray):
        raise TypeError(f"chain must be a LinkChain (see octoskill.decompose) or an array "
                        f"(n_t, n_s, d), got {type(x).__name__}")
    x = as_float_array(x, "chain", ndim=3)
    if x.shape[0] < 3 or x.shape[1] < 1:
        raise ValueError(f"chain needs at least 3 time steps, got shape {x.shape}")
    return x
