"""octoskill against numpy and the `gmr` package, measured in one run.

    python benches/bench.py [--quick] [--em] [--fit] [--jacobians] [--rollouts]

Prints, for the same inputs: throughput of octoskill's GMR kernel, of a
careful vectorised numpy implementation (chunked, log domain, per-component
matrices precomputed, GEMM-shaped) and of the `gmr` package; rollouts per
second against a numpy rollout of the same policies (the default policy,
the 2 x 16 grid that was the default before, and an EM policy of K = 6), and
the whole 30-run RWR experiment with octoskill's rollouts against the same
experiment with numpy rollouts (``--rollouts``: that section only); the Jacobians of a robot's module ends in closed form
against central differences of the batched kinematics (``--jacobians``:
that section only); one EM iteration and one EM fit of
octoskill.GaussianMixture against scikit-learn's (``--em``: that section
only), on one thread and on two. Every pair is checked to agree before it
is timed.
Timings are the best of several repeats (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import octoskill as o
from octoskill.defaults import ROBOT_MODEL
from octoskill.problem import EVAL_TIMES
from octoskill.refinement import refine, run_seeds


def best_time(fn, repeat=5, min_time=0.2):
    """Fastest single call of ``fn``, over calls for at least ``min_time`` s per round.

    The minimum, not the mean: on a shared machine the other processes only
    ever add time.
    """
    fn()  # warm-up
    best = np.inf
    for _ in range(repeat):
        t_round = time.perf_counter()
        while True:
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
            if time.perf_counter() - t_round >= min_time:
                break
    return best


# --------------------------------------------------------------------------- numpy GMR
class NumpyGMR:
    """GMR in numpy, written to be fast: chunked, queries as columns, each step a GEMM.

    The log weight of component k is a quadratic polynomial in the query,
    ``log w_k = c_k + g_k . q + q^T Q_k q``, so with the features
    ``psi(q) = [1, q_i, q_i q_j (i <= j)]`` all K of them are ``W @ psi``; the
    mean is ``B h + sum_i (A_i h) q_i``; and ``sum_k h_k (C_k + m_k m_k^T)``,
    being linear in the products ``h_k psi_f(q)``, is one more GEMM, from
    which ``mean mean^T`` is subtracted.
    """

    def __init__(self, priors, means, covs, in_dims, out_dims):
        i, oo = np.asarray(in_dims), np.asarray(out_dims)
        k, d_in, d_out = len(priors), len(i), len(oo)
        mu = means[:, i]
        s_ii = covs[:, i][:, :, i]
        s_oi = covs[:, oo][:, :, i]
        prec = np.linalg.inv(s_ii)
        _, logdet = np.linalg.slogdet(s_ii)
        c = np.log(priors / priors.sum()) - 0.5 * logdet - 0.5 * d_in * np.log(2 * np.pi) \
            - 0.5 * np.einsum("ki,kij,kj->k", mu, prec, mu)
        g = np.einsum("kij,kj->ki", prec, mu)
        self.pairs = [(a, b) for a in range(d_in) for b in range(a, d_in)]
        quad = np.stack([-0.5 * prec[:, a, b] * (1 if a == b else 2) for a, b in self.pairs], axis=1)
        self.w = np.ascontiguousarray(np.concatenate([c[:, None], g, quad], axis=1))      # (K, F)
        a_mat = np.linalg.solve(s_ii, np.swapaxes(s_oi, 1, 2)).transpose(0, 2, 1)      # (K, do, di)
        b_vec = means[:, oo] - np.einsum("koi,ki->ko", a_mat, mu)
        # [B; A_1; ...; A_d], each (do, K).
        self.ab = np.ascontiguousarray(
            np.concatenate([b_vec[None], a_mat.transpose(2, 0, 1)], axis=0).transpose(0, 2, 1))
        cond = covs[:, oo][:, :, oo] - np.einsum("koi,kpi->kop", a_mat, s_oi)
        # m_k m_k^T = sum_f psi_f(q) M_kf; the f = 0 term also carries C_k.
        feats = [(None, None)] + [(a, None) for a in range(d_in)] + self.pairs
        m2 = np.zeros((len(feats), k, d_out, d_out))
        for f, (a, b) in enumerate(feats):
            if a is None:
                m2[f] = cond + np.einsum("ko,kp->kop", b_vec, b_vec)
            else:
                t = np.einsum("ko,kp->kop", b_vec if b is None else a_mat[:, :, a],
                              a_mat[:, :, a] if b is None else a_mat[:, :, b])
                m2[f] = t if a == b else t + t.transpose(0, 2, 1)
        self.m2 = np.ascontiguousarray(m2.reshape(len(feats) * k, d_out * d_out).T)  # (do do, F K)
        self.k, self.d_in, self.d_out = k, d_in, d_out

    def __call__(self, x, return_cov=False, chunk=8192):
        n, do, di = len(x), self.d_out, self.d_in
        mean = np.empty((n, do))
        cov = np.empty((n, do, do)) if return_cov else None
        xt = np.ascontiguousarray(x.T)
        for s in range(0, n, chunk):
            q = xt[:, s:s + chunk]                                   # (di, m)
            m = q.shape[1]
            psi = np.empty((1 + di + len(self.pairs), m))
            psi[0] = 1.0
            psi[1:1 + di] = q
            for j, (a, b) in enumerate(self.pairs):
                np.multiply(q[a], q[b], out=psi[1 + di + j])
            h = self.w @ psi                                         # (K, m) log weights
            h -= h.max(axis=0)
            np.exp(h, out=h)
            h *= 1.0 / h.sum(axis=0)
            mt = self.ab[0] @ h                                      # (do, m)
            for i in range(di):
                mt += (self.ab[1 + i] @ h) * q[i]
            mean[s:s + m] = mt.T
            if return_cov:
                hpsi = (psi[:, None, :] * h[None, :, :]).reshape(-1, m)   # (F K, m)
                ct = self.m2 @ hpsi
                ct -= (mt[:, None, :] * mt[None, :, :]).reshape(do * do, m)
                cov[s:s + m] = ct.T.reshape(m, do, do)
        return (mean, cov) if return_cov else mean


# --------------------------------------------------------------------------- numpy rollouts
class NumpyRollouts:
    """The rollout of octoskill's RefinementProblem, in numpy, vectorised over policies and the grid."""

    def __init__(self, problem):
        a = dict(priors=problem.priors, residual_cov=problem.residual_cov, s=problem.s,
                 module_of_link=problem.module_of_link, n_t=problem.n_t, kp=problem.kp, kv=problem.kv,
                 l0=problem.robot.module_length, max_stretch=problem.robot.max_stretch,
                 max_beta=problem.robot.max_bending, targets=problem.targets, gamma=problem.gamma,
                 x0=problem.x0, v0=problem.v0)
        self.problem = problem
        self.a = a
        n_l = len(a["s"])
        tt, ss = np.meshgrid(np.linspace(0, 1, a["n_t"]), a["s"], indexing="ij")
        self.q = np.column_stack([ss.ravel(), tt.ravel()])
        self.mol = np.asarray(a["module_of_link"])
        self.n_m = self.mol.max() + 1
        self.n_l = n_l
        for name in ("policy0", "scale", "targets", "goals", "arm_length", "n_params", "gamma", "refined"):
            setattr(self, name, getattr(problem, name))
        self.exploration_scale = problem.exploration_scale

    def rollouts(self, policies):
        """Every policy at once: batched GMR over (policy, component, grid point), then the
        integration, limits and kinematics vectorised over policies."""
        a, k, d = self.a, len(self.a["priors"]), 5
        p = np.atleast_2d(policies)
        n_p = len(p)
        means = p[:, :k * d].reshape(n_p, k, d)
        w = p[:, k * d:].reshape(n_p, k, d)
        cov = a["residual_cov"] + w[..., :, None] * w[..., None, :]
        # Conditional Gaussians of [u, v, e] given (s, t), per policy and component.
        s_ii, s_oi = cov[..., :2, :2], cov[..., 2:, :2]
        inv = np.linalg.inv(s_ii)                                           # (P, K, 2, 2)
        slope = s_oi @ inv                                                  # (P, K, 3, 2)
        diff = self.q[None, None] - means[..., None, :2]                    # (P, K, G, 2)
        maha = ((diff @ inv) * diff).sum(axis=-1)                           # (P, K, G)
        logw = (np.log(a["priors"] / a["priors"].sum())[None, :, None] - 0.5 * maha
                - 0.5 * np.log(np.linalg.det(s_ii))[..., None])
        h = np.exp(logw - logw.max(axis=1, keepdims=True))
        h /= h.sum(axis=1, keepdims=True)                                   # (P, K, G)
        comp = means[..., None, 2:] + diff @ np.swapaxes(slope, -1, -2)     # (P, K, G, 3)
        y = (h[..., None] * comp).sum(axis=1).reshape(n_p, a["n_t"], self.n_l, 3)
        ym = np.stack([y[:, :, self.mol == m].mean(axis=2) for m in range(self.n_m)], axis=2)
        n_t, dt = a["n_t"], 1.0 / (a["n_t"] - 1)
        kp, kv = a["kp"], a["kv"]
        sub = o._core.substeps(kp, kv, dt)
        hh = dt / sub
        x = np.empty_like(ym)                                               # (P, n_t, n_m, 3)
        x[:, 0] = ym[:, 0] if a["x0"] is None else a["x0"]
        v = np.zeros_like(ym[:, 0]) if a["v0"] is None else np.broadcast_to(a["v0"], ym[:, 0].shape).copy()
        for j in range(n_t - 1):
            xj = x[:, j].copy()
            for _ in range(sub):
                v += hh * (kp * (ym[:, j] - xj) - kv * v)
                xj += hh * v
            x[:, j + 1] = xj
        l0 = a["l0"]
        beta = np.hypot(x[..., 0], x[..., 1])
        scale = np.where(beta > a["max_beta"], a["max_beta"] / np.maximum(beta, 1e-300), 1.0)
        u, vv = x[..., 0] * scale, x[..., 1] * scale
        length = np.clip(l0 * (1 + x[..., 2]), l0, a["max_stretch"] * l0)
        # Linear interpolation in (u, v, L) at the evaluation times, then the tips.
        pos = np.asarray(EVAL_TIMES) * (n_t - 1)
        j0 = np.minimum(np.floor(pos).astype(int), n_t - 2)
        f = (pos - j0)[None, :, None]
        def at(z):
            return (1 - f) * z[:, j0] + f * z[:, j0 + 1]                    # (P, n_eval, n_m)
        ui, vi, li = at(u), at(vv), at(length)
        params = np.stack([np.arctan2(vi, ui), np.hypot(ui, vi), li], axis=-1)
        tips = self.problem.robot.tip(params)                              # (P, n_eval, 3)
        err = np.linalg.norm(tips - a["targets"], axis=-1)
        reward, error = np.exp(-a["gamma"] * err).mean(axis=1), err.mean(axis=1)
        return dict(reward=reward, error=error, error_pct=100 * error / self.arm_length, tips=tips,
                    projected=np.zeros(n_p, bool), violations=np.zeros(n_p, int))


# --------------------------------------------------------------------------- EM against scikit-learn
def em_data(n_side):
    """DS-GMR training data (6-D) of the synthetic reach on an n_side x n_side grid, standardised
    as DSGMR.fit does."""
    chain = o.decompose(o.smooth(o.synthetic_reach(), n_side, n_side))
    from octoskill.dsgmr import _standardise

    return _standardise(o.DSGMR().training_data(chain.x))[0]


def best_cpu_time(fn, calls):
    """Least CPU time of this thread over ``calls`` calls of ``fn``."""
    fn()
    best = np.inf
    for _ in range(calls):
        t0 = time.thread_time()
        fn()
        best = min(best, time.thread_time() - t0)
    return best


def em_bench(quick, threads):
    """One EM iteration and one fit, octoskill.GaussianMixture against scikit-learn's.

    Run in a process of its own per thread count: rayon's pool has
    RAYON_NUM_THREADS threads, and scikit-learn gets as many BLAS and
    OpenMP threads through threadpoolctl.
    """
    import copy
    import warnings

    from octoskill.mixture import GaussianMixture
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture as SkGaussianMixture
    from threadpoolctl import threadpool_limits

    def rel(a, b):
        return np.abs(a - b).max() / np.abs(b).max()

    cases = [(50, 3), (50, 15), (50, 30)] + ([] if quick else [(200, 15)])
    data = {side: em_data(side) for side in {side for side, _ in cases}}
    with threadpool_limits(threads), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for side, k in cases:
            x = data[side]
            # A state a few iterations in, reached by scikit-learn; both sides step from it.
            sk = SkGaussianMixture(k, max_iter=3, tol=0, random_state=0).fit(x)
            start = [np.ascontiguousarray(a) for a in (sk.weights_, sk.means_, sk.precisions_cholesky_)]
            ours = GaussianMixture(k)

            def sk_step():
                log_prob_norm, log_resp = sk._e_step(x)
                sk._m_step(x, log_resp)
                return log_prob_norm

            ref = copy.deepcopy(sk)
            lb_s = ref._e_step(x)[0]
            ref._m_step(x, ref._e_step(x)[1])
            lb_o, w, m, c, _ = ours._em_step(x, *start)
            assert abs(lb_o - lb_s) < 1e-12 and rel(w, ref.weights_) < 1e-10
            assert rel(m, ref.means_) < 1e-10 and rel(c, ref.covariances_) < 1e-10
            t_o = best_time(lambda: ours._em_step(x, *start))
            t_s = best_time(sk_step, repeat=3 if quick else 5)
            if threads == 1:
                # On one thread, CPU time too: it leaves out the time other
                # processes take from a shared machine, which wall time counts.
                c_o = best_cpu_time(lambda: ours._em_step(x, *start), 200)
                c_s = best_cpu_time(sk_step, 20)
            # Whole fits, scikit-learn's defaults (k-means start, tol 1e-3): the same on both sides.
            fit_o = GaussianMixture(k, random_state=0).fit(x)
            fit_s = SkGaussianMixture(k, random_state=0).fit(x)
            assert fit_o.n_iter_ == fit_s.n_iter_ and rel(fit_o.means_, fit_s.means_) < 1e-8
            f_o = best_time(lambda: GaussianMixture(k, random_state=0).fit(x), repeat=3, min_time=0)
            f_s = best_time(lambda: SkGaussianMixture(k, random_state=0).fit(x), repeat=3, min_time=0)
            # The k-means start alone (max_iter=0), which both sides share.
            f_0 = best_time(lambda: SkGaussianMixture(k, random_state=0, max_iter=0).fit(x),
                            repeat=3, min_time=0)
            print(f"  threads {threads}  N={len(x):6d} K={k:2d}  per iteration:"
                  f" octoskill {1e6 * t_o:7.1f} us,"
                  f" scikit-learn {1e3 * t_s:6.2f} ms, ratio {t_s / t_o:5.1f}x;  per fit ({fit_o.n_iter_:2d}"
                  f" iterations): {1e3 * f_o:6.1f} ms vs {1e3 * f_s:7.1f} ms, ratio {f_s / f_o:4.1f}x"
                  f" (of which the k-means start {1e3 * f_0:5.1f} ms)"
                  + (f"\n      CPU time per iteration: octoskill {1e6 * c_o:7.1f} us, scikit-learn"
                     f" {1e3 * c_s:6.2f} ms, ratio {c_s / c_o:5.1f}x" if threads == 1 else ""), flush=True)


def random_model(rng, k, d):
    a = rng.normal(size=(k, d, d))
    covs = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(d)
    return rng.dirichlet(np.ones(k)), rng.normal(size=(k, d)), covs


def fit_section(quick: bool):
    """``DSGMR().fit`` as the pipeline calls it: the default grid layout with its automatic size, and
    EM with K = 15 (octoskill's E and M steps against scikit-learn's), at 50 x 50 and larger grids."""
    print("\nDS-GMR fit of the synthetic reach (seconds, fastest of 3; the default: grid, automatic size)")
    demo = o.synthetic_reach(seed=0)
    for side in ((50, 100) if quick else (50, 100, 200)):
        chain = o.decompose(o.smooth(demo, n_s=side, n_t=side))
        t_grid = best_time(lambda: o.DSGMR().fit(chain), repeat=3, min_time=0.0)
        t_em = best_time(lambda: o.DSGMR(15, layout="em", n_init=1, random_state=0).fit(chain), repeat=3, min_time=0.0)
        t_sk = best_time(lambda: o.DSGMR(15, layout="em", em="sklearn", n_init=1, random_state=0).fit(chain),
                         repeat=3, min_time=0.0)
        k = o.DSGMR().fit(chain).n_components_
        print(f"  {side} x {side}: grid, automatic (K = {k}) {t_grid:.3f} s; EM K = 15, one run: octoskill "
              f"{t_em:.3f} s, scikit-learn {t_sk:.3f} s ({t_sk / t_em:.1f}x)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    ap.add_argument("--em", action="store_true", help="only the EM section")
    ap.add_argument("--fit", action="store_true", help="only the DS-GMR fit section")
    ap.add_argument("--jacobians", action="store_true", help="only the module-end Jacobians section")
    ap.add_argument("--rollouts", action="store_true", help="only the rollouts section")
    ap.add_argument("--em-threads", type=int, help=argparse.SUPPRESS)  # one EM run, in a child process
    args = ap.parse_args()
    if args.em_threads:
        return em_bench(args.quick, args.em_threads)
    if args.jacobians:
        return jacobian_section(args.quick)
    if args.rollouts:
        return rollout_section(args.quick, np.random.default_rng(0))
    if args.em:
        return em_section(args.quick)
    if args.fit:
        return fit_section(args.quick)
    rng = np.random.default_rng(0)
    rows = []

    print("GMR, 2 inputs, 4 outputs (M points/s; ratio = octoskill / other)")
    n_big = 50_000 if args.quick else 250_000
    for k in (3, 10):
        pri, mu, cov = random_model(rng, k, 6)
        for n in (2_500, n_big):
            x = rng.normal(size=(n, 2))
            ref = NumpyGMR(pri, mu, cov, [0, 1], [2, 3, 4, 5])
            m_o, c_o = o.gmr(pri, mu, cov, x, [0, 1], [2, 3, 4, 5], return_cov=True)
            m_n, c_n = ref(x, return_cov=True)
            assert np.allclose(m_o, m_n, rtol=1e-10, atol=1e-12) and np.allclose(c_o, c_n, rtol=1e-9, atol=1e-12)
            # Both sides may use every core: rayon for octoskill, BLAS threads for numpy.
            t_o = best_time(lambda: o.gmr(pri, mu, cov, x, [0, 1], [2, 3, 4, 5]))
            t_oc = best_time(lambda: o.gmr(pri, mu, cov, x, [0, 1], [2, 3, 4, 5], return_cov=True))
            t_n = best_time(lambda: ref(x))
            t_nc = best_time(lambda: ref(x, return_cov=True))
            line = (f"  K={k:2d} N={n:7d}  octoskill {n / t_o / 1e6:7.1f} (cov {n / t_oc / 1e6:6.1f})"
                    f"  numpy {n / t_n / 1e6:6.1f} (cov {n / t_nc / 1e6:5.1f})"
                    f"  ratio {t_n / t_o:5.1f}x (cov {t_nc / t_oc:4.1f}x)")
            if n == 2_500:
                # What a call costs besides its arithmetic: the same call for one query.
                t_1 = best_time(lambda: o.gmr(pri, mu, cov, x[:1], [0, 1], [2, 3, 4, 5]))
                line += f"  one call {1e6 * t_o:6.1f} us (of which {1e6 * t_1:4.1f} us for N = 1)"
            if k == 10 and n == n_big:
                import gmr as gmr_pkg
                g = gmr_pkg.GMM(k, priors=pri, means=mu, covariances=cov)
                xs = x[:20_000]
                assert np.allclose(g.predict(np.array([0, 1]), xs), m_o[:20_000], rtol=1e-10, atol=1e-12)
                t_g = best_time(lambda: g.predict(np.array([0, 1]), xs), repeat=3) * n / len(xs)
                xc = x[:200]
                t_gc = best_time(lambda: [g.condition([0, 1], q).to_mvn() for q in xc], repeat=2) * n / len(xc)
                line += (f"\n  gmr package: {n / t_g / 1e6:.2f} M points/s mean ({t_g / t_o:.0f}x slower),"
                         f" {n / t_gc:.0f} points/s with covariance ({t_gc / t_oc:.0f}x slower)")
            print(line)
            rows.append((k, n, t_o, t_n))

    rollout_section(args.quick, rng)
    jacobian_section(args.quick)
    em_section(args.quick)
    fit_section(args.quick)


def rollout_section(quick, rng):
    """Rollouts of robot policies and one RWR experiment, against the numpy rollout."""
    chain = o.decompose(o.smooth(o.synthetic_reach()))
    policies = [("the default policy, a grid", None),
                ("a grid of 2 x 16 cells, the default before",
                 o.SurfaceDSGMR(**{**ROBOT_MODEL, "n_components": 16})),
                ("the paper's kind, EM", o.SurfaceDSGMR(n_components=6, layout="em", kp=400.0))]
    for label, model in policies:
        prob = o.transfer(chain, policy_model=model).problem
        print(f"\nRollouts ({label}: K = {prob.n_components}, 50 x 50 grid, {prob.n_modules} modules)")
        npr = NumpyRollouts(prob)
        # Policies as refinement explores them: the refined entries moved (for
        # the grid, the cells' outputs only, so that a batch shares one basis).
        pol = np.tile(prob.policy0, (2000 if not quick else 500, 1))
        pol[:, prob.refined] += rng.normal(0, 0.05, (len(pol), prob.refined.sum())) * prob.scale[prob.refined]
        out_o, out_n = prob.rollouts(pol[:50]), npr.rollouts(pol[:50])
        assert np.allclose(out_o["error"], out_n["error"], rtol=1e-9, atol=1e-12)
        t_n1 = best_time(lambda: npr.rollouts(pol[:20]), repeat=2) / 20
        for n in (len(pol), 30):
            t_o = best_time(lambda: prob.rollouts(pol[:n]), repeat=3) / n
            print(f"  batch of {n:4d}: octoskill {1 / t_o:9.0f} rollouts/s ({1e6 * t_o:.1f} us each); "
                  f"numpy {1 / t_n1:7.0f} rollouts/s ({1e3 * t_n1:.2f} ms each); ratio {t_n1 / t_o:.0f}x")

        print("RWR experiment, 30 runs x 60 rollouts (20 initial + 40 iterations)")
        seeds = run_seeds(0, 30)
        res_o = refine(prob, "rwr", seeds=seeds)
        res_n = refine(npr, "rwr", seeds=seeds)
        diff = max(np.abs(a.error_pct - b.error_pct).max() for a, b in zip(res_o, res_n))
        t_o = best_time(lambda: refine(prob, "rwr", seeds=seeds), repeat=3, min_time=0)
        t_n = best_time(lambda: refine(npr, "rwr", seeds=seeds), repeat=1, min_time=0)
        print(f"  octoskill {t_o:.3f} s, numpy rollouts {t_n:.2f} s: ratio {t_n / t_o:.1f}x "
              f"(largest difference of the error curves: {diff:.1e} %)")


def jacobian_section(quick):
    """Closed-form Jacobians of the module ends against central differences of the batched kinematics."""
    n_m, n = 10, 200 if quick else 1000
    robot = o.StiffFlop(n_modules=n_m)
    rng = np.random.default_rng(3)
    cfg = np.stack([rng.uniform(-np.pi, np.pi, (n, n_m)), rng.uniform(0, robot.max_bending, (n, n_m)),
                    rng.uniform(robot.module_length, robot.max_stretch * robot.module_length, (n, n_m))], axis=-1)
    h, cols = 1e-6, 3 * n_m
    steps = h * np.eye(cols).reshape(cols, n_m, 3)

    def central(c):
        # What the extraction's least squares did before: 2 x 3 n_modules evaluations per
        # configuration, here of octoskill's own kinematics in one batched call each.
        ends = [robot.module_frames(c[:, None] + sign * steps)[..., :3, 3] for sign in (1, -1)]
        return np.moveaxis((ends[0] - ends[1]) / (2 * h), 1, -1)           # (n, n_m, 3, cols)

    jac = robot.end_jacobians(cfg)
    assert np.allclose(jac, central(cfg), rtol=0, atol=1e-7)
    t_o = best_time(lambda: robot.end_jacobians(cfg))
    t_n = best_time(lambda: central(cfg))
    print(f"\nJacobians of the module ends, {n_m} modules, {n} configurations: octoskill closed form "
          f"{n / t_o:,.0f} /s ({1e6 * t_o / n:.1f} us each); central differences of the batched kinematics "
          f"{n / t_n:,.0f} /s ({1e6 * t_n / n:.1f} us each); ratio {t_n / t_o:.1f}x")


def em_section(quick):
    print("\nEM, full covariances, DS-GMR training data (6-D, standardised); octoskill.GaussianMixture"
          " against scikit-learn's, each on the same number of threads", flush=True)
    for threads in (1, 2):
        cmd = [sys.executable, __file__, "--em-threads", str(threads)] + (["--quick"] if quick else [])
        subprocess.run(cmd, env=dict(os.environ, RAYON_NUM_THREADS=str(threads)), check=True)


if __name__ == "__main__":
    main()
