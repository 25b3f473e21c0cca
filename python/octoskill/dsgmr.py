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

from ._validation import check_choice, check_float, check_int
from .attractor import attractor as attractor_of, critical_damping, integrate
from .gmr import gmr
from .link_chain import LinkChain

__all__ = ["DSGMR"]

#: Output dimensions of the joint model: the four link variables.
VARIABLES = ("th_z", "th_y", "th_x", "dL")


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
        EM restarts (scikit-learn keeps the best likelihood).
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

    def __init__(self, n_components=10, kp: float = 400.0, kv: float | None = None, *,
                 initial: str = "attractor", n_init: int = 1, max_components: int = 30,
                 reg_covar: float = 1e-6, random_state=None):
        self.n_components = n_components
        self.kp = kp
        self.kv = kv
        self.initial = initial
        self.n_init = n_init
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
        check_int(self.max_components, "max_components", minimum=1)
        check_float(self.reg_covar, "reg_covar", positive=True)
        if self.random_state is not None and not isinstance(self.random_state, (numbers.Integral, np.random.RandomState)):
            raise TypeError(f"random_state must be an int or None, got {self.random_state!r}")

    def training_data(self, chain: LinkChain) -> np.ndarray:
        """The joint data ``[s, t, y]`` of a chain, shape (n_t * n_links, 6)."""
        kv = critical_damping(self.kp) if self.kv is None else self.kv
        y = attractor_of(chain.x, 1.0 / (chain.n_t - 1), self.kp, kv)
        tt, ss = np.meshgrid(chain.t, chain.s, indexing="ij")
        return np.column_stack([ss.ravel(), tt.ravel(), y.reshape(-1, 4)])

    def fit(self, chain: LinkChain) -> "DSGMR":
        """Learn the attractor surfaces of a link chain.

        Parameters
        ----------
        chain : LinkChain
            The demonstration, ``x`` of shape (n_t, n_links, 4).
        """
        self._check_params()
        if not isinstance(chain, LinkChain):
            raise TypeError(f"chain must be a LinkChain (see octoskill.decompose), got {type(chain).__name__}")
        data = self.training_data(chain)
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
                gm = GaussianMixture(k, covariance_type="full", init_params="kmeans",
                                     n_init=self.n_init, reg_covar=self.reg_covar,
                                     max_iter=500, random_state=self.random_state).fit(z)
                if isinstance(self.n_components, str):
                    self.bic_[k] = float(gm.bic(z))
                    if best is None or self.bic_[k] < self.bic_[best[0]]:
                        best = (k, gm)
                else:
                    best = (k, gm)
        if not isinstance(self.n_components, str):
            del self.bic_
        k, gm = best
        self.n_components_ = k
        self.priors_ = gm.weights_.copy()
        self.means_ = gm.means_ * scale + centre
        self.covariances_ = gm.covariances_ * np.outer(scale, scale)
        self.kv_ = critical_damping(self.kp) if self.kv is None else float(self.kv)
        self.base_rotation_ = chain.base_rotation.copy()
        self.grid_shape_ = (chain.n_t, chain.n_links)
        self.duration_ = chain.duration
        return self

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
        mean : ndarray, shape broadcast(s, t).shape + (4,)
        cov : ndarray, shape broadcast(s, t).shape + (4, 4)
            Only if ``return_cov``.
        """
        self._check_fitted()
        s, t = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(t, dtype=float))
        q = np.column_stack([s.ravel(), t.ravel()])
        out = gmr(self.priors_, self.means_, self.covariances_, q, [0, 1], [2, 3, 4, 5],
                  return_cov=return_cov, cov_mode=cov_mode)
        if return_cov:
            return out[0].reshape(s.shape + (4,)), out[1].reshape(s.shape + (4, 4))
        return out.reshape(s.shape + (4,))

    def attractor_surfaces(self) -> np.ndarray:
        """The attractor on the training grid, shape (n_t, n_links, 4)."""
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
        LinkChain
            On the training grid, with the training base frame.
        """
        self._check_fitted()
        initial = check_choice(self.initial if initial is None else initial, "initial",
                               ("attractor", "integrate-s"))
        y = self.attractor_surfaces()
        return LinkChain(self.integrate_attractor(y, initial), self.base_rotation_,
                         duration=self.duration_)

    def integrate_attractor(self, y: np.ndarray, initial: str = "attractor") -> np.ndarray:
        """Double integration of attractor surfaces ``y`` (n_t, n_links, 4) over t."""
        n_t, n_l = y.shape[:2]
        if initial == "attractor":
            x0 = y[0]
        else:  # the paper: a spring-damper along s at t = 0, from the base at rest
            x0 = integrate(y[0], 1.0 / (n_l - 1), self.kp, self.kv_)
        return integrate(y, 1.0 / (n_t - 1), self.kp, self.kv_, x0=x0)

    def __repr__(self) -> str:
        return f"DSGMR(n_components={self.n_components!r}, kp={self.kp!r}, kv={self.kv!r})"
