"""DS-GMR: a continuum-arm motion as a GMM over [s, t, attractor] (DESIGN steps 4-7).

The link variables ``x(s, t)`` of a demonstration are turned into attractor
surfaces ``y = x + (kV x' + x'') / kP`` (time derivatives per arm index); a
GMM of the joint density of ``[s, t, y]`` is fitted by EM (scikit-learn,
k-means initialisation); GMR gives ``y(s, t)`` back, and double integration
over t for every link reproduces the motion.
"""

from __future__ import annotations

import numbers

import numpy as np
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from ._validation import as_float_array, check_choice, check_float, check_int
from .dynamics import attractor as attractor_of
from .dynamics import critical_damping, integrate
from .regression import gmr
from .link_chain import LinkChain

__all__ = ["DSGMR"]


class DSGMR:
    """Dynamical system with a GMR attractor over arm index and time.

    Parameters
    ----------
    n_components : int or "bic"
        Number of Gaussians K; ``"bic"`` picks K in ``1..max_components`` by
        the Bayesian information criterion.
    kp : float
        Stiffness of the spring pulling each link variable to its attractor,
        in units of normalised time (t in [0, 1]).
    kv : float, optional
        Damping; ``None`` is critical damping ``2 sqrt(kp)``.
    initial : {"attractor", "integrate-s"}
        Initial pose of a reproduction: the attractor at t = 0 itself (an arm
        at rest sits on its attractor), or the paper's spring-damper
        integrated along s at t = 0.
    n_init : int
        EM restarts, each from its own k-means initialisation.
    selection : {"reproduction", "likelihood"}
        Which restart to keep: the one whose reproduction is closest to the
        demonstration (3-D point error for a link chain, standardised
        surface error otherwise), or the one of highest likelihood. EM's
        optima differ little in likelihood but a lot in reproduction
        (measured in the README), so the default selects by reproduction.
    max_components : int
        Largest K tried by ``n_components="bic"``.
    reg_covar : float
        Added to the diagonal of every covariance, in standardised units.
    random_state : int, optional
        Seed of the k-means initialisation; the same seed gives the same model.

    Attributes
    ----------
    priors_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, 6)
        Over ``[s, t, y_th_z, y_th_y, y_th_x, y_dL]``, in data units.
    covariances_ : ndarray, shape (K, 6, 6)
    n_components_ : int
        K actually used.
    kv_ : float
    base_rotation_ : ndarray, shape (3, 3)
        Base frame of the training chain (a pose, not learnt).
    grid_shape_ : tuple of int
        ``(n_t, n_links)`` of the training chain; reproductions use it.
    duration_ : float
    bic_ : dict, only with ``n_components="bic"``
        BIC per K tried.
    """

    def __init__(self, n_components=15, kp: float = 600.0, kv: float | None = None, *,
                 initial: str = "attractor", n_init: int = 3, selection: str = "reproduction",
                 max_components: int = 30,
                 reg_covar: float = 1e-6, random_state=None):
        self.n_components = n_components
        self.kp = kp
        self.kv = kv
        self.initial = initial
        self.n_init = n_init
        self.selection = selection
        self.max_components = max_components
        self.reg_covar = reg_covar
        self.random_state = random_state

    # -- fitting -----------------------------------------------------------
    def _check_params(self):
        if isinstance(self.n_components, str):
            if self.n_components != "bic":
                raise ValueError(f"n_components must be a positive integer or 'bic', got {self.n_components!r}")
        else:
            check_int(self.n_components, "n_components", minimum=1)
        check_float(self.kp, "kp", positive=True)
        if self.kv is not None:
            check_float(self.kv, "kv", nonnegative=True)
        check_choice(self.initial, "initial", ("attractor", "integrate-s"))
        check_int(self.n_init, "n_init", minimum=1)
        check_choice(self.selection, "selection", ("reproduction", "likelihood"))
        check_int(self.max_components, "max_components", minimum=1)
        check_float(self.reg_covar, "reg_covar", positive=True)
        if self.random_state is not None and not isinstance(self.random_state, (numbers.Integral, np.random.RandomState)):
            raise TypeError(f"random_state must be an int or None, got {self.random_state!r}")

    def training_data(self, x) -> np.ndarray:
        """The joint data ``[s, t, y]`` of surfaces ``x`` (n_t, n_s, d), shape (n_t * n_s, 2 + d)."""
        x = _surfaces(x)
        n_t, n_s, d = x.shape
        y = attractor_of(x, 1.0 / (n_t - 1), self.kp, self._damping())
        tt, ss = np.meshgrid(np.linspace(0, 1, n_t), np.linspace(0, 1, n_s), indexing="ij")
        return np.column_stack([ss.ravel(), tt.ravel(), y.reshape(-1, d)])

    def fit(self, chain) -> "DSGMR":
        """Learn the attractor surfaces of a motion.

        Parameters
        ----------
        chain : LinkChain or ndarray, shape (n_t, n_s, d)
            The demonstration: a link chain (``x`` of shape (n_t, n_links,
            4)) or any surfaces over (t, s), e.g. robot module parameters.
        """
        self._check_params()
        x = _surfaces(chain)
        data = self.training_data(x)
        n = len(data)
        if isinstance(self.n_components, str):
            ks = range(1, min(self.max_components, n // 7) + 1)
        else:
            if self.n_components > n:
                raise ValueError(f"n_components={self.n_components} is larger than the {n} training points")
            ks = [self.n_components]
        # EM works in standardised units: angles (~0.01 rad), lengths
        # (~mm) and s, t in [0, 1] would otherwise differ by orders of magnitude.
        centre = data.mean(axis=0)
        scale = data.std(axis=0)
        scale[scale < 1e-12 * max(1.0, np.abs(centre).max())] = 1.0
        z = (data - centre) / scale
        best, self.bic_ = None, {}
        with threadpool_limits(1):
            for k in ks:
                gm = self._em(z, k, centre, scale, x, chain)
                if isinstance(self.n_components, str):
                    self.bic_[k] = float(gm.bic(z))
                    if best is None or self.bic_[k] < self.bic_[best[0]]:
                        best = (k, gm)
                else:
                    best = (k, gm)
        if not isinstance(self.n_components, str):
            del self.bic_
        k, gm = best
        self._set_gmm(gm, centre, scale)
        self.n_components_ = k
        is_chain = isinstance(chain, LinkChain)
        self.base_rotation_ = chain.base_rotation.copy() if is_chain else None
        self.grid_shape_ = x.shape[:2]
        self.duration_ = chain.duration if is_chain else 1.0
        return self

    def _set_gmm(self, gm, centre, scale):
        self.priors_ = gm.weights_.copy()
        self.means_ = gm.means_ * scale + centre
        cov = gm.covariances_ * np.outer(scale, scale)
        self.covariances_ = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        self.kv_ = self._damping()

    def _damping(self) -> float:
        """kV: the given one, or critical damping."""
        return critical_damping(self.kp) if self.kv is None else float(self.kv)

    def _em(self, z, k, centre, scale, x, chain):
        """EM restarts on standardised data ``z``; the kept one per ``selection``."""
        def em(seed, n_init):
            return GaussianMixture(k, covariance_type="full", init_params="kmeans", n_init=n_init,
                                   reg_covar=self.reg_covar, max_iter=500, random_state=seed).fit(z)

        if self.selection == "likelihood" or self.n_init == 1:
            return em(self.random_state, self.n_init)
        seeds = np.random.RandomState(self.random_state).randint(2**31 - 1, size=self.n_init)
        base = chain.base_rotation if isinstance(chain, LinkChain) else None
        target = LinkChain(x, base).positions() if base is not None else None
        best, best_err = None, np.inf
        for seed in seeds:
            gm = em(int(seed), 1)
            self._set_gmm(gm, centre, scale)
            self.grid_shape_ = x.shape[:2]
            rep = self.integrate_attractor(self.attractor_surfaces(), self.initial)
            if target is not None:
                err = np.mean(np.sum((LinkChain(rep, base).positions() - target) ** 2, axis=-1))
            else:
                err = np.mean(((rep - x) / scale[2:]) ** 2)
            if err < best_err:
                best, best_err = gm, err
        return best

    # -- prediction --------------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, "means_"):
            raise RuntimeError("this DSGMR is not fitted yet: call fit(chain) first")

    def attractor(self, s, t, *, return_cov: bool = False, cov_mode: str = "moment"):
        """Attractor ``y(s, t)`` by GMR.

        Parameters
        ----------
        s, t : array_like
            Arm index and normalised time, broadcast against each other.
        return_cov : bool
            Also return the GMR covariance.

        Returns
        -------
        mean : ndarray, shape broadcast(s, t).shape + (d,)
            ``d = 4`` (the link variables) for a model of a link chain.
        cov : ndarray, shape broadcast(s, t).shape + (d, d)
            Only if ``return_cov``.
        """
        self._check_fitted()
        s = as_float_array(s, "s", min_size=0)
        t = as_float_array(t, "t", min_size=0)
        try:
            s, t = np.broadcast_arrays(s, t)
        except ValueError:
            raise ValueError(f"s and t must broadcast together, got shapes {np.shape(s)} and {np.shape(t)}") from None
        q = np.column_stack([s.ravel(), t.ravel()])
        d = self.means_.shape[1] - 2
        out = gmr(self.priors_, self.means_, self.covariances_, q, [0, 1], list(range(2, 2 + d)),
                  return_cov=return_cov, cov_mode=cov_mode)
        if return_cov:
            return out[0].reshape(s.shape + (d,)), out[1].reshape(s.shape + (d, d))
        return out.reshape(s.shape + (d,))

    def attractor_surfaces(self) -> np.ndarray:
        """The attractor on the training grid, shape (n_t, n_s, d)."""
        self._check_fitted()
        n_t, n_l = self.grid_shape_
        tt, ss = np.meshgrid(np.linspace(0, 1, n_t), np.linspace(0, 1, n_l), indexing="ij")
        return self.attractor(ss, tt)

    def reproduce(self, initial: str | None = None) -> LinkChain:
        """Reproduce the motion by double integration of the GMR attractor.

        Parameters
        ----------
        initial : {"attractor", "integrate-s"}, optional
            Overrides the estimator's ``initial``.

        Returns
        -------
        LinkChain or ndarray, shape (n_t, n_s, d)
            On the training grid: a link chain with the training base frame
            if the model was fitted on one, else the surfaces.
        """
        self._check_fitted()
        initial = check_choice(self.initial if initial is None else initial, "initial",
                               ("attractor", "integrate-s"))
        x = self.integrate_attractor(self.attractor_surfaces(), initial)
        if self.base_rotation_ is None:
            return x
        return LinkChain(x, self.base_rotation_, duration=self.duration_)

    def integrate_attractor(self, y: np.ndarray, initial: str = "attractor") -> np.ndarray:
        """Double integration of attractor surfaces ``y`` (n_t, n_s, d) over t."""
        n_t, n_l = y.shape[:2]
        if initial == "attractor":
            x0 = y[0]
        else:  # the paper: a spring-damper along s at t = 0, from the base at rest
            x0 = integrate(y[0], 1.0 / (n_l - 1), self.kp, self.kv_)
        return integrate(y, 1.0 / (n_t - 1), self.kp, self.kv_, x0=x0)

    # -- persistence -------------------------------------------------------
    def save(self, path, *, overwrite: bool = False):
        """Save the fitted model (format: :mod:`octoskill.persistence`, no pickle)."""
        from .persistence import save_arrays

        self._check_fitted()
        arrays = dict(priors=self.priors_, means=self.means_, covariances=self.covariances_,
                      grid_shape=np.asarray(self.grid_shape_))
        if self.base_rotation_ is not None:
            arrays["base_rotation"] = self.base_rotation_
        meta = dict(n_components=self.n_components, kp=self.kp, kv=self.kv, initial=self.initial,
                    n_init=self.n_init, selection=self.selection, max_components=self.max_components,
                    reg_covar=self.reg_covar, random_state=self.random_state
                    if self.random_state is None or isinstance(self.random_state, numbers.Integral) else None,
                    kv_=self.kv_, duration=self.duration_, n_components_=self.n_components_)
        return save_arrays(path, "DSGMR", arrays, meta, overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "DSGMR":
        """Load a model saved by :meth:`save`; refuses corrupted, edited or newer files."""
        from .persistence import load_arrays

        a, meta = load_arrays(path, "DSGMR")
        try:
            m = cls(meta["n_components"], kp=meta["kp"], kv=meta["kv"], initial=meta["initial"],
                    n_init=meta["n_init"], selection=meta["selection"], max_components=meta["max_components"],
                    reg_covar=meta["reg_covar"], random_state=meta["random_state"])
            m._check_params()
            m.priors_, m.means_, m.covariances_ = a["priors"], a["means"], a["covariances"]
            m.grid_shape_ = tuple(int(v) for v in a["grid_shape"])
            m.base_rotation_ = a.get("base_rotation")
            m.kv_, m.duration_, m.n_components_ = meta["kv_"], meta["duration"], meta["n_components_"]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path} is not a valid DSGMR file ({exc})") from None
        k, d = m.means_.shape
        if m.priors_.shape != (k,) or m.covariances_.shape != (k, d, d) or len(m.grid_shape_) != 2:
            raise ValueError(f"{path} is not a valid DSGMR file (inconsistent shapes)")
        return m

    def __repr__(self) -> str:
        return f"DSGMR(n_components={self.n_components!r}, kp={self.kp!r}, kv={self.kv!r})"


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
