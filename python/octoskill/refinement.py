"""Self-refinement of the transferred robot policy (DESIGN step 11).

Three policy-search methods share one rollout budget (``n_init`` random
policies around the transfer, then one rollout per iteration):

``"rwr"``
    Iterative reward-weighted regression (Kormushev et al. 2010, the
    paper's method): keep the M best rollouts, fit a reward-weighted Gaussian
    to ``[outcome; policy]`` (outcome = robot tips at t = 0.2, 0.5, 1), add a
    minimal exploration covariance ``Sigma_0`` and sample the next policy from
    the Gaussian conditioned on the octopus tips, ``P(policy | outcome*)``.
``"power"``
    EM-based stochastic optimisation (PoWER, Kober & Peters):
    ``theta += sum_m r_m (theta_m - theta) / sum_m r_m`` over the M best, the
    next policy drawn around it with their weighted covariance plus ``Sigma_0``.
``"cmaes"``
    CMA-ES from the ``cma`` package, minimising the tip error.

All methods work in normalised policy coordinates ``z = (theta - theta_0) /
scale`` (``scale``: the spread of each dimension of the robot data), so one
``sigma`` means the same for centres in s, t and in module parameters.
Runs are vectorised: many independent runs step together, and each step's
rollouts of all runs go to Rust in one call. A run's numbers depend only on
its own seed, never on which other runs share its batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import check_choice, check_float, check_int

__all__ = ["refine", "RefinementResult", "METHODS", "DEFAULTS", "run_seeds"]

METHODS = ("rwr", "power", "cmaes")

#: Defaults chosen by measurement on ``synthetic_reach()`` (see the README).
DEFAULTS = dict(n_best=20, sigma_init=0.05, sigma0=0.01, anneal=True)


@dataclass
class RefinementResult:
    """One refinement run.

    Attributes
    ----------
    method : str
    error_pct : ndarray, shape (n_iter + 1,)
        Tip error E (mean over t = 0.2, 0.5, 1) of the best policy found so
        far, % of arm length; entry 0 is after the ``n_init`` initial rollouts.
    rollout_error_pct : ndarray, shape (n_init + n_iter,)
        Tip error of every rollout in order.
    rewards : ndarray, shape (n_init + n_iter,)
    policy : ndarray, shape (n_params,)
        Best policy found.
    tips : ndarray, shape (3, 3)
        Its robot tips at t = 0.2, 0.5, 1.
    n_projected : int
        Rollouts whose policy asked for parameters outside the limits
        (projected onto them before execution).
    n_violations : int
        Executed configurations outside the limits (0: counted, not assumed).
    seed : int
    """

    method: str
    error_pct: np.ndarray
    rollout_error_pct: np.ndarray
    rewards: np.ndarray
    policy: np.ndarray
    tips: np.ndarray
    n_projected: int
    n_violations: int
    seed: int = 0


def run_seeds(random_state, n_runs: int) -> list[np.random.SeedSequence]:
    """Independent seed sequences for runs ``0..n_runs-1`` of one experiment seed."""
    base = 0 if random_state is None else check_int(random_state, "random_state", minimum=0)
    return [np.random.SeedSequence(base, spawn_key=(r,)) for r in range(n_runs)]


class _Runs:
    """Book-keeping of a batch of runs: every rollout, in z coordinates."""

    def __init__(self, problem, n_runs, budget):
        self.problem = problem
        self.n = n_runs
        self.z = np.zeros((n_runs, budget, problem.n_params))
        self.tips = np.zeros((n_runs, budget, 9))
        self.reward = np.zeros((n_runs, budget))
        self.error = np.zeros((n_runs, budget))
        self.count = 0
        self.projected = np.zeros(n_runs, dtype=int)
        self.violations = np.zeros(n_runs, dtype=int)

    def evaluate(self, z):
        """Roll out one policy per run, z of shape (n_runs, n_params)."""
        p = self.problem
        out = p.rollouts(p.policy0 + z * p.scale)
        i = self.count
        self.z[:, i] = z
        self.tips[:, i] = out["tips"].reshape(self.n, 9)
        self.reward[:, i] = out["reward"]
        self.error[:, i] = out["error_pct"]
        self.projected += out["projected"].astype(int)
        self.violations += out["violations"].astype(int)
        self.count += 1


def _weighted_gaussian(x, w):
    w = w / w.sum()
    mu = w @ x
    d = x - mu
    return mu, (d * w[:, None]).T @ d


def refine(problem, method: str = "rwr", n_init: int = 20, n_iter: int = 40, random_state=None, *,
           n_best: int | None = None, sigma_init: float | None = None, sigma0: float | None = None,
           anneal: bool | None = None, seeds=None, progress=None):
    """Refine a transferred policy by policy search.

    Parameters
    ----------
    problem : RefinementProblem
        From :func:`octoskill.transfer` (``Transfer.problem``).
    method : {"rwr", "power", "cmaes"}
    n_init : int
        Random initial policies around the transfer (the first is the
        transfer itself).
    n_iter : int
        Iterations, one rollout each (CMA-ES: the same number of rollouts).
    random_state : int, optional
        Seed; the same seed gives the same numbers.
    n_best : int
        M, rollouts kept by RWR and PoWER (>= 20: the conditioning regresses
        the policy on 9 outcome numbers).
    sigma_init : float
        Spread of the initial policies, in normalised policy units.
    sigma0 : float
        Minimal exploration ``Sigma_0 = sigma0^2 I`` (normalised units); CMA-ES
        starts with step size ``sigma_init``.
    anneal : bool
        Shrink ``Sigma_0`` with the best error so far relative to the first
        (RWR and PoWER): a fixed ``Sigma_0`` sets the error floor.
    seeds : list of SeedSequence, optional
        Run a batch of independent runs in lockstep (used by
        :func:`octoskill.run_experiment`); overrides ``random_state``.
    progress : callable, optional
        Called with the number of rollouts done after each step.

    Returns
    -------
    RefinementResult, or a list of them when ``seeds`` is given.
    """
    check_choice(method, "method", METHODS)
    n_init = check_int(n_init, "n_init", minimum=2)
    n_iter = check_int(n_iter, "n_iter", minimum=0)
    n_best = check_int(DEFAULTS["n_best"] if n_best is None else n_best, "n_best", minimum=2)
    sigma_init = check_float(DEFAULTS["sigma_init"] if sigma_init is None else sigma_init,
                             "sigma_init", positive=True)
    sigma0 = check_float(DEFAULTS["sigma0"] if sigma0 is None else sigma0, "sigma0", nonnegative=True)
    anneal = DEFAULTS["anneal"] if anneal is None else anneal
    if not isinstance(anneal, bool):
        raise TypeError(f"anneal must be True or False, got {anneal!r}")
    if random_state is not None:
        random_state = check_int(random_state, "random_state", minimum=0)
    if not hasattr(problem, "rollouts") or not hasattr(problem, "policy0"):
        raise TypeError(f"problem must be a RefinementProblem (Transfer.problem), got {type(problem).__name__}")
    single = seeds is None
    if single:
        seeds = run_seeds(random_state, 1)
    rngs = [np.random.default_rng(s) for s in seeds]
    n_runs, n_par, budget = len(seeds), problem.n_params, n_init + n_iter
    runs = _Runs(problem, n_runs, budget)
    target = problem.targets.ravel() / problem.arm_length

    if method == "cmaes":
        _cmaes(runs, rngs, sigma_init, budget, progress)
    else:
        # Initial rollouts: the transfer itself, then random policies around it.
        for i in range(n_init):
            z = np.zeros((n_runs, n_par)) if i == 0 else np.stack(
                [g.normal(0.0, sigma_init, n_par) for g in rngs])
            runs.evaluate(z)
            if progress:
                progress(1)
        theta = np.zeros((n_runs, n_par))  # PoWER's current policy
        for _ in range(n_iter):
            n = runs.count
            z_new = np.empty((n_runs, n_par))
            for r in range(n_runs):
                best = np.argsort(-runs.reward[r, :n], kind="stable")[:n_best]
                w = runs.reward[r, best]
                s0 = sigma0
                if anneal:
                    s0 *= runs.error[r, :n].min() / runs.error[r, 0]
                if method == "rwr":
                    xi = np.hstack([runs.tips[r, best] / problem.arm_length, runs.z[r, best]])
                    mu, cov = _weighted_gaussian(xi, w)
                    cov[np.diag_indices(9)] += 1e-8  # outcome block: regularise only
                    cov[9:, 9:] += s0**2 * np.eye(n_par)
                    sii, sio = cov[:9, :9], cov[:9, 9:]
                    gain = np.linalg.solve(sii, sio).T
                    m = mu[9:] + gain @ (target - mu[:9])
                    c = cov[9:, 9:] - gain @ sio
                else:
                    d = runs.z[r, best] - theta[r]
                    theta[r] = theta[r] + (w @ d) / w.sum()
                    m = theta[r]
                    _, c = _weighted_gaussian(runs.z[r, best], w)
                    c += s0**2 * np.eye(n_par)
                c = 0.5 * (c + c.T)
                z_new[r] = rngs[r].multivariate_normal(m, c, method="cholesky") if _is_pd(c) else \
                    rngs[r].multivariate_normal(m, c, method="eigh")
            runs.evaluate(z_new)
            if progress:
                progress(1)

    results = []
    for r in range(n_runs):
        err = runs.error[r]
        best_so_far = np.minimum.accumulate(err)[n_init - 1:]
        b = int(np.argmin(err))
        results.append(RefinementResult(
            method=method, error_pct=best_so_far, rollout_error_pct=err.copy(),
            rewards=runs.reward[r].copy(), policy=problem.policy0 + runs.z[r, b] * problem.scale,
            tips=runs.tips[r, b].reshape(3, 3), n_projected=int(runs.projected[r]),
            n_violations=int(runs.violations[r]),
            seed=int(seeds[r].generate_state(1)[0])))
    return results[0] if single else results


def _is_pd(c):
    try:
        np.linalg.cholesky(c)
        return True
    except np.linalg.LinAlgError:
        return False


def _cmaes(runs, rngs, sigma_init, budget, progress):
    import cma

    n_par = runs.problem.n_params
    # cma samples from NumPy's global generator: give every run its own
    # state, swapped in around its ask(), so that runs sharing a batch do not
    # change each other's numbers (and the caller's global state is kept).
    saved = np.random.get_state()
    strategies, states = [], []
    try:
        for g in rngs:
            seed = int(g.integers(1, 2**31 - 1))
            strategies.append(cma.CMAEvolutionStrategy(np.zeros(n_par), sigma_init,
                                                       {"seed": seed, "verbose": -9}))
            states.append(np.random.RandomState(seed).get_state())
        while runs.count < budget:
            pops = []
            for r, es in enumerate(strategies):
                np.random.set_state(states[r])
                pops.append(np.asarray(es.ask()))
                states[r] = np.random.get_state()
            lam = len(pops[0])
            take = min(lam, budget - runs.count)
            for j in range(take):
                runs.evaluate(np.stack([p[j] for p in pops]))
                if progress:
                    progress(1)
            if take == lam:
                start = runs.count - lam
                for r, es in enumerate(strategies):
                    es.tell(list(pops[r]), list(runs.error[r, start:runs.count]))
    finally:
        np.random.set_state(saved)
