"""Self-refinement of the transferred robot policy (DESIGN step 11).

Three policy-search methods share one rollout budget (``n_init`` random
policies around the transfer, then one rollout per iteration):

``"rwr"``
    Iterative reward-weighted regression (Kormushev et al. 2010, the
    paper's method): keep the M best rollouts, fit a reward-weighted Gaussian
    to ``[outcome; policy]`` (outcome = robot tips at t = 0.2, 0.5, 1), add a
    minimal exploration covariance ``Sigma_0`` and sample the next policy from
    the Gaussian conditioned on the goals, ``P(policy | outcome*)`` (the
    octopus tips, or where one is out of reach the nearest reachable point:
    ``RefinementProblem.goals``).
``"power"``
    EM-based stochastic optimisation (PoWER, Kober & Peters):
    ``theta += sum_m r_m (theta_m - theta) / sum_m r_m`` over the M best, the
    next policy drawn around it with their weighted covariance plus ``Sigma_0``.
``"cmaes"``
    CMA-ES from the ``cma`` package, minimising the tip error.

All methods work in normalised coordinates of the policy entries the
problem refines (``RefinementProblem.refined``), ``z = (theta - theta_0) /
scale`` (``scale``: for the centres the spread of each dimension of the
robot data, so one ``sigma`` means the same for centres in s, t and in
module parameters; for the eigencomponents the same, or the spread within
their own component, each method's choice:
:meth:`RefinementProblem.exploration_scale`).
Runs are vectorised: many independent runs step together, and each step's
rollouts of all runs go to Rust in one call. A run's numbers depend only on
its own seed, never on which other runs share its batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from ._validation import check_choice, check_float, check_int, show
from .defaults import EIGEN_SCALES, METHODS, REFINEMENT

__all__ = ["refine", "RefinementResult", "METHODS", "run_seeds"]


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
        Executed configurations outside the limits, as counted by the rollouts.
    random_state : int
        The seed of the run (drawn from fresh entropy when ``refine`` was
        given ``None``): ``refine(problem, method, ..., random_state=r.random_state,
        run=r.run)`` repeats it.
    run : int
        Index of the run under that seed (run ``r`` of an experiment).
    """

    method: str
    error_pct: np.ndarray
    rollout_error_pct: np.ndarray
    rewards: np.ndarray
    policy: np.ndarray
    tips: np.ndarray
    n_projected: int
    n_violations: int
    random_state: int
    run: int = 0


def run_seeds(random_state, n_runs: int, first: int = 0) -> list[np.random.SeedSequence]:
    """Independent seed sequences of runs ``first..first + n_runs - 1`` of one seed.

    ``random_state=None`` draws fresh entropy (scikit-learn's meaning), which
    the sequences keep, so every run can be repeated from its result.
    """
    base = (np.random.SeedSequence().entropy if random_state is None
            else check_int(random_state, "random_state", minimum=0))
    return [np.random.SeedSequence(base, spawn_key=(r,)) for r in range(first, first + n_runs)]


class _Runs:
    """Book-keeping of a batch of runs: every rollout, in z coordinates of the refined entries."""

    def __init__(self, problem, n_runs, budget, scale):
        self.problem = problem
        self.index = np.flatnonzero(problem.refined)
        self.scale = scale[self.index]
        self.n_free = len(self.index)
        self.n = n_runs
        self.z = np.zeros((n_runs, budget, self.n_free))
        self.tips = np.zeros((n_runs, budget, 9))
        self.reward = np.zeros((n_runs, budget))
        self.error = np.zeros((n_runs, budget))
        self.to_goal = np.zeros((n_runs, budget))
        self.count = 0
        self.projected = np.zeros(n_runs, dtype=int)
        self.violations = np.zeros(n_runs, dtype=int)

    def evaluate(self, z):
        """Roll out policies of every run in one call: z of shape (n_runs, n_params)
        (one step) or (n_runs, n_steps, n_params)."""
        z = z[:, None] if z.ndim == 2 else z
        n_steps = z.shape[1]
        p = self.problem
        out = p.rollouts(self.policies(z).reshape(-1, p.n_params))
        i = slice(self.count, self.count + n_steps)
        self.z[:, i] = z
        self.tips[:, i] = out["tips"].reshape(self.n, n_steps, 9)
        self.reward[:, i] = out["reward"].reshape(self.n, n_steps)
        self.error[:, i] = out["error_pct"].reshape(self.n, n_steps)
        to_goal = np.linalg.norm(out["tips"] - p.goals, axis=2).mean(axis=1)
        self.to_goal[:, i] = (100 * to_goal / p.arm_length).reshape(self.n, n_steps)
        self.projected += out["projected"].reshape(self.n, n_steps).sum(axis=1)
        self.violations += out["violations"].reshape(self.n, n_steps).sum(axis=1).astype(int)
        self.count += n_steps

    def policies(self, z):
        """Policy vectors of z coordinates (..., n_free): the transfer with the refined entries moved."""
        theta = np.broadcast_to(self.problem.policy0, z.shape[:-1] + (self.problem.n_params,)).copy()
        theta[..., self.index] += z * self.scale
        return theta


#: The distance from the goals (% of the arm length) at which annealed
#: exploration is ``sigma0``.
ANNEAL_PCT = 1.0


def _weighted_deviations(x, w):
    """Weighted mean (R, D) of x (R, M, D) and deviations ``E = sqrt(w) (x - mean)`` (R, M, D).

    ``E^T E`` is the weighted covariance; ``E^T xi`` with ``xi ~ N(0, I_M)`` samples
    from it, with no factorisation.
    """
    mu = np.einsum("rm,rmd->rd", w, x)
    return mu, (x - mu[:, None]) * np.sqrt(w)[:, :, None]


def _conditioned(y, z, w, target):
    """Reward-weighted Gaussian of ``[y; z]`` conditioned on ``y = target``.

    Parameters
    ----------
    y : ndarray, shape (R, M, 9)
        Outcomes of the M kept rollouts of R runs.
    z : ndarray, shape (R, M, P)
        Their policies.
    w : ndarray, shape (R, M)
        Weights summing to one per run.
    target : ndarray, shape (9,)

    Returns
    -------
    m : ndarray, shape (R, P)
        ``mu_z + S_zy S_yy^-1 (target - mu_y)``.
    e : ndarray, shape (R, M + 9, P)
        Rows with ``e^T e = S_zz - S_zy S_yy^-1 S_yz`` exactly: the weighted
        residuals of the linear regression of z on y, where ``S_yy`` carries
        a ridge of 1e-8 (it keeps the solve regular), as 9 pseudo-observations
        ``sqrt(1e-8) I``: hence the 9 extra rows.
    """
    ridge = 1e-8
    mu_y, ey = _weighted_deviations(y, w)
    mu_z, ez = _weighted_deviations(z, w)
    ey_t = np.swapaxes(ey, 1, 2)
    # 9 x 9, positive definite: the batched inverse takes half the time of a
    # batched solve.
    coef = np.linalg.inv(ey_t @ ey + ridge * np.eye(y.shape[2])) @ (ey_t @ ez)   # (R, 9, P)
    e = np.concatenate([ez - ey @ coef, -np.sqrt(ridge) * coef], axis=1)
    return mu_z + ((target - mu_y)[:, None, :] @ coef)[:, 0], e


def refine(problem, method: str = REFINEMENT["method"], n_init: int = REFINEMENT["n_init"],
           n_iter: int = REFINEMENT["n_iter"], random_state=None, *, run: int = 0,
           n_best: int = REFINEMENT["n_best"], sigma_init: float | None = None,
           sigma0: float | None = None, eigen_scale: str | None = None,
           anneal: bool = REFINEMENT["anneal"], seeds=None, progress=None):
    """Refine a transferred policy by policy search.

    Only the policy entries ``problem.refined`` marks move (for the default
    grid policy, what its cells output); the others stay as transferred.

    Parameters
    ----------
    problem : RefinementProblem
        From :func:`octoskill.transfer` (``Transfer.problem``).
    method : {"rwr", "power", "cmaes"}
    n_init : int
        Random initial policies around the transfer (the first is the
        transfer itself; CMA-ES rolls out the transfer first too, then
        its own generations).
    n_iter : int
        Iterations, one rollout each (CMA-ES: the same number of rollouts).
    random_state : int, optional
        Seed; the same seed gives the same numbers, ``None`` fresh entropy
        (recorded in the result).
    run : int
        Run index under that seed: run ``r`` of
        :func:`octoskill.run_experiment` with the same seed is
        ``refine(..., random_state=seed, run=r)``.
    n_best : int
        M, rollouts kept by RWR and PoWER (>= 20: the conditioning regresses
        the policy on 9 outcome numbers).
    sigma_init : float, optional
        Spread of the initial policies, in normalised policy units; CMA-ES
        starts with this step size. By default the method's own
        (``octoskill.defaults.REFINEMENT["sigma_init"]``: each method tuned
        with the same budget).
    sigma0 : float, optional
        Minimal exploration ``Sigma_0 = sigma0^2 I`` of RWR and PoWER
        (normalised units); by default the method's own.
    eigen_scale : {"data", "component"}, optional
        The unit of the eigencomponents in the normalised policy
        coordinates (:meth:`RefinementProblem.exploration_scale`), for a
        policy that refines them (EM components; a grid policy refines only
        its cells' outputs); by default the method's own. Exploring a narrow
        component on the data's scale reshapes it at every step: RWR's
        regression on the outcomes suffers from that (K = 6 by EM: 0.022 %
        with ``"component"`` against 0.062 % with ``"data"``, the median
        above the floor of ``benches/refinement_tuning.py --policy em``);
        for PoWER the two tie (1.59 against 1.60 %), and CMA-ES does
        better with ``"data"`` (1.50 against 1.58 %).
    anneal : bool
        Shrink ``Sigma_0`` in proportion to how far the best rollout so far
        is from the goals (RWR and PoWER), ``sigma0`` being its size at 1 %
        of the arm length: a fixed ``Sigma_0`` sets the error floor. The
        distance is to the goals, not to the targets, so that where a
        target is out of reach exploration still shrinks as the policy
        nears the best it can do; and it is absolute, not relative to the
        start, so that a better transferred policy is not refined less
        finely.
    seeds : list of SeedSequence, optional
        Run a batch of independent runs in lockstep (used by
        :func:`octoskill.run_experiment`; from :func:`run_seeds`); overrides
        ``random_state`` and ``run``.
    progress : callable, optional
        Called with the number of rollouts done after each step.

    Returns
    -------
    RefinementResult, or a list of them when ``seeds`` is given.
    """
    check_choice(method, "method", METHODS)
    n_init = check_int(n_init, "n_init", minimum=2)
    n_iter = check_int(n_iter, "n_iter", minimum=0)
    n_best = check_int(n_best, "n_best", minimum=2)
    sigma_init = check_float(REFINEMENT["sigma_init"][method] if sigma_init is None else sigma_init,
                             "sigma_init", positive=True)
    sigma0 = check_float(REFINEMENT["sigma0"][method] if sigma0 is None else sigma0, "sigma0", nonnegative=True)
    eigen_scale = check_choice(REFINEMENT["eigen_scale"][method] if eigen_scale is None else eigen_scale,
                               "eigen_scale", EIGEN_SCALES)
    if not isinstance(anneal, bool):
        raise TypeError(f"anneal must be True or False, got {show(anneal)}")
    run = check_int(run, "run", minimum=0)
    if not hasattr(problem, "rollouts") or not hasattr(problem, "policy0"):
        raise TypeError(f"problem must be a RefinementProblem (Transfer.problem), got {type(problem).__name__}")
    single = seeds is None
    if single:
        seeds = run_seeds(random_state, 1, first=run)
    rngs = [np.random.default_rng(s) for s in seeds]
    n_runs, budget = len(seeds), n_init + n_iter
    runs = _Runs(problem, n_runs, budget, problem.exploration_scale(eigen_scale))
    n_par = runs.n_free
    # One BLAS thread: the batched algebra here is small, and idle BLAS threads
    # spinning between calls would take the cores from the Rust rollouts.
    with threadpool_limits(1):
        target = problem.goals.ravel() / problem.arm_length  # the outcome RWR conditions on

        if method == "cmaes":
            _cmaes(runs, rngs, sigma_init, budget, progress)
        else:
            # Initial rollouts: the transfer itself, then random policies around it,
            # all in one call (each run draws its own, in order).
            z0 = np.zeros((n_runs, n_init, n_par))
            for r, g in enumerate(rngs):
                for i in range(1, n_init):
                    z0[r, i] = g.normal(0.0, sigma_init, n_par)
            runs.evaluate(z0)
            if progress:
                progress(n_init)
            theta = np.zeros((n_runs, n_par))  # PoWER's current policy
            rows = np.arange(n_runs)[:, None]
            for _ in range(n_iter):
                n = runs.count
                # All runs at once (batched linear algebra); each run's numbers
                # still depend only on its own rollouts and generator.
                best = np.argsort(-runs.reward[:, :n], axis=1, kind="stable")[:, :n_best]
                w = runs.reward[rows, best]
                w = w / w.sum(axis=1, keepdims=True)
                s0 = np.full(n_runs, sigma0)
                if anneal:
                    s0 *= runs.to_goal[:, :n].min(axis=1) / ANNEAL_PCT
                zb = runs.z[rows, best]                                         # (R, M, P)
                if method == "rwr":
                    m, e = _conditioned(runs.tips[rows, best] / problem.arm_length, zb, w, target)
                else:
                    theta = theta + (w[:, None, :] @ (zb - theta[:, None]))[:, 0]
                    m = theta
                    _, e = _weighted_deviations(zb, w)
                # Next policy ~ N(m, C + s0^2 I), drawn as m + e^T xi + s0 xi' from
                # rows e with e^T e = C: no factorisation of C, which need not
                # be positive definite.
                n_rows = e.shape[1]
                xi = np.stack([g.standard_normal(n_rows + n_par) for g in rngs])
                step = (xi[:, None, :n_rows] @ e)[:, 0] + s0[:, None] * xi[:, n_rows:]
                runs.evaluate(m + step)
                if progress:
                    progress(1)

    results = []
    for r in range(n_runs):
        err = runs.error[r]
        best_so_far = np.minimum.accumulate(err)[n_init - 1:]
        b = int(np.argmin(err))
        results.append(RefinementResult(
            method=method, error_pct=best_so_far, rollout_error_pct=err.copy(),
            rewards=runs.reward[r].copy(), policy=runs.policies(runs.z[r, b]),
            tips=runs.tips[r, b].reshape(3, 3), n_projected=int(runs.projected[r]),
            n_violations=int(runs.violations[r]),
            random_state=int(seeds[r].entropy), run=int(seeds[r].spawn_key[0])))
    return results[0] if single else results


def _cmaes(runs, rngs, sigma_init, budget, progress):
    import cma

    n_par = runs.n_free
    # Each run's strategy samples from the run's own generator (cma's
    # ``randn`` option; ``seed=nan`` keeps cma from seeding NumPy's global
    # one), so runs sharing a batch never change each other's numbers.
    strategies = [cma.CMAEvolutionStrategy(
        np.zeros(n_par), sigma_init,
        {"randn": (lambda *shape, g=g: g.standard_normal(shape)), "seed": float("nan"), "verbose": -9})
        for g in rngs]
    # The transfer itself is the first rollout, as it is RWR's and PoWER's:
    # every method knows what it starts from.
    runs.evaluate(np.zeros((runs.n, n_par)))
    if progress:
        progress(1)
    while runs.count < budget:
        pops = [np.asarray(es.ask()) for es in strategies]
        lam = len(pops[0])
        take = min(lam, budget - runs.count)
        for j in range(take):
            runs.evaluate(np.stack([p[j] for p in pops]))
            if progress:
                progress(1)
        # The last generation may be cut short by the budget; it is still
        # told (cma accepts at least mu of its lambda solutions), so that
        # the strategy's state reflects every rollout it was given.
        if take == lam or take >= strategies[0].sp.weights.mu:
            start = runs.count - take
            for r, es in enumerate(strategies):
                es.tell(list(pops[r][:take]), list(runs.error[r, start:runs.count]))
