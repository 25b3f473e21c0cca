"""The paper's Fig. 6(h) protocol: many independent refinement runs per method.

Runs are split into batches that :func:`joblib.Parallel` executes; inside a
batch the runs step in lockstep so that each step is one Rust call. Switch
the joblib backend (``with joblib.parallel_config(backend="dask"): ...``)
to spread the batches over a cluster (with ``n_jobs=None``, the default,
they then go to every worker); nothing else changes, and each run's numbers
depend only on the experiment seed and the run's index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from joblib import Parallel, delayed, effective_n_jobs
from joblib.parallel import get_active_backend

from ._validation import check_int, show
from .defaults import EXPERIMENT, REFINEMENT
from .refinement import METHODS, refine, run_seeds

__all__ = ["run_experiment", "ExperimentResult"]


@dataclass
class ExperimentResult:
    """Tip errors of every run and method.

    Attributes
    ----------
    runs : dict of str -> list of RefinementResult
    n_init, n_iter, seed : int
    """

    runs: dict
    n_init: int
    n_iter: int
    seed: int

    def errors(self, method: str) -> np.ndarray:
        """Best-so-far tip error per run and iteration, % of arm length, (n_runs, n_iter + 1)."""
        if method not in self.runs:
            raise ValueError(f"method must be one of {sorted(self.runs)}, got {show(method)}")
        return np.array([r.error_pct for r in self.runs[method]])

    def mean_std(self, method: str):
        """Mean and standard deviation of :meth:`errors` over the runs, (n_iter + 1,) each.

        A spread at round-off (runs that all keep the same policy, the
        transfer, say) is reported as 0.
        """
        e = self.errors(method)
        mean, std = e.mean(axis=0), e.std(axis=0)
        std[std <= 1e-12 * np.abs(mean)] = 0.0
        return mean, std

    def summary(self) -> dict:
        """Per method: mean and std over runs per iteration, budget and limit counts."""
        out = {}
        for m, runs in self.runs.items():
            mean, std = self.mean_std(m)
            out[m] = dict(tip_error_pct_mean=mean.tolist(),
                          tip_error_pct_std=std.tolist(),
                          rollouts_per_run=self.n_init + self.n_iter,
                          projected_rollouts=int(sum(r.n_projected for r in runs)),
                          violations=int(sum(r.n_violations for r in runs)))
        return out


def parallel_jobs(n_jobs):
    """The ``n_jobs`` to give :class:`joblib.Parallel`, or ``None`` to run in this process.

    ``n_jobs=None`` runs in this process with joblib's default backend, and
    on every worker of any other backend a user activated with
    ``joblib.parallel_config`` (dask, ray, ...; also ``n_jobs=`` set there):
    ``Parallel(n_jobs=None)`` would fall back to one job in this process, and
    the cluster would never see the work. ``n_jobs=1`` always runs here.
    """
    if n_jobs == 1:
        return None
    if n_jobs is not None:
        return n_jobs
    backend, config_jobs = get_active_backend()
    if config_jobs not in (None, 1):
        return config_jobs
    if type(backend).__name__ in ("LokyBackend", "SequentialBackend"):
        return None  # the default: no worker processes for a call that did not ask for them
    return -1


def _batches(n_runs, n_jobs, batch_size):
    if batch_size is None:
        workers = effective_n_jobs(n_jobs)  # -1: every CPU, as in joblib
        batch_size = -(-n_runs // workers)
    idx = np.arange(n_runs)
    return [idx[i:i + batch_size] for i in range(0, n_runs, batch_size)]


def _scaled(progress, n):
    """A progress callback counting each lockstep step as ``n`` rollouts."""
    if progress is None:
        return None
    return lambda k: progress(k * n)


def run_experiment(problem=None, n_runs: int = EXPERIMENT["n_runs"], n_init: int = REFINEMENT["n_init"],
                   n_iter: int = REFINEMENT["n_iter"], *, methods=EXPERIMENT["methods"], random_state=0, n_jobs=None, batch_size=None,
                   progress=None, **refine_kwargs) -> ExperimentResult:
    """Run ``n_runs`` independent refinements per method.

    Parameters
    ----------
    problem : RefinementProblem, optional
        Defaults to the transfer of the default pipeline on ``synthetic_reach()``.
    n_runs, n_init, n_iter : int
        Runs per method, initial rollouts and iterations per run.
    methods : sequence of str
        Any of ``"rwr"``, ``"power"``, ``"cmaes"``.
    random_state : int
        Experiment seed; run ``r`` of every method uses the seed sequence
        ``(random_state, r)``.
    n_jobs : int, optional
        joblib workers. ``None``: one batch in this process, unless a
        backend was chosen with ``joblib.parallel_config`` (e.g.
        ``backend="dask"`` on a cluster), whose workers then get the batches;
        1: always in this process.
    batch_size : int, optional
        Runs per joblib task (default: the runs split evenly over workers).
    progress : callable, optional
        Called with the number of rollouts done (in this process) as they finish.
    **refine_kwargs
        Passed to :func:`octoskill.refine` (``n_best``, ``sigma_init``, ...).
    """
    n_runs = check_int(n_runs, "n_runs", minimum=1)
    if n_jobs is not None:
        n_jobs = check_int(n_jobs, "n_jobs")
        if n_jobs == 0:
            raise ValueError("n_jobs must be a positive number of workers, -1 for all, or None")
    if random_state is not None:
        random_state = check_int(random_state, "random_state", minimum=0)
    if isinstance(methods, str):
        methods = (methods,)
    methods = tuple(methods)
    if not methods:
        raise ValueError(f"methods must name at least one of {METHODS}")
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"methods must be among {METHODS}, got {show(m)}")
    if problem is None:
        from .data import synthetic_reach
        from .link_chain import decompose
        from .robot_transfer import transfer
        from .smoothing import smooth
        problem = transfer(decompose(smooth(synthetic_reach())), random_state=random_state).problem
    seeds = run_seeds(random_state, n_runs)
    jobs = parallel_jobs(n_jobs)
    batches = _batches(n_runs, 1 if jobs is None else jobs,
                       None if batch_size is None else check_int(batch_size, "batch_size", minimum=1))
    runs = {}
    for m in methods:
        if jobs is None:
            out = [refine(problem, m, n_init, n_iter, seeds=[seeds[i] for i in b],
                          progress=_scaled(progress, len(b)), **refine_kwargs) for b in batches]
        else:
            out = Parallel(n_jobs=jobs)(
                delayed(refine)(problem, m, n_init, n_iter, seeds=[seeds[i] for i in b], **refine_kwargs)
                for b in batches)
            if progress:
                progress(n_runs * (n_init + n_iter))
        runs[m] = [r for batch in out for r in batch]
    # With random_state=None the runs' seed is fresh entropy: record it, so the
    # experiment can be repeated.
    return ExperimentResult(runs=runs, n_init=n_init, n_iter=n_iter, seed=int(seeds[0].entropy))

