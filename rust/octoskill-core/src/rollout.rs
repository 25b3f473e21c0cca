//! Batched rollouts of robot policies for self-refinement (DESIGN step 11).
//!
//! A policy is the GMM of a robot DS-GMR model over `[s, t, y]`, where `y`
//! holds the singularity-free module parameters
//! `(beta cos(alpha), beta sin(alpha), L/L0 - 1)` of the module that arm
//! index `s` belongs to. Its vector is the K centres followed by the K first
//! eigencomponents `sqrt(lambda_1) v_1` of the covariances; the rest of each
//! covariance is fixed by the problem. One rollout:
//!
//! policy -> covariances rebuilt -> GMR on the (t, s) grid -> module average
//! -> attractor integration over t, from the problem's initial state (by
//! default the attractor at t = 0, at rest) -> module parameters -> hardware limits
//! (projection) -> constant-curvature forward kinematics -> tip at the
//! evaluation times -> reward `mean_t exp(-gamma |x_robot(t) - x_target(t)|)`.
//!
//! Up to the limits, the motion is affine in the centres' outputs
//! `mu_k^O = (u, v, e)_k`: the responsibilities and regression slopes of GMR
//! depend only on the centres' inputs `(s, t)` and the covariances, and the
//! integration is linear. [`Basis`] holds that affine map; every rollout
//! goes through one. Averaging over a module's links commutes with the
//! integration, so the responsibilities and the zero-output attractor are
//! averaged first and only n_modules x (K + 3) channels are integrated. A
//! batch of policies that differ only in their outputs (a grid policy, whose
//! refinement moves nothing else) shares one basis, and each of its
//! rollouts then costs `n_t x n_modules x K x 3` multiply-adds instead of a
//! GMR over the whole grid.

use std::collections::HashMap;

use crate::attractor::{integrate_unchecked, Gains};
pub use crate::constant_curvature::Limits;
use crate::constant_curvature::{from_uve, tip, to_uve};
use crate::error::{check_finite, check_len, invalid, Result};
use crate::gmr::{Blocks, Conditional, BLOCK};
use crate::parallel::for_each_item;

/// Everything a rollout needs besides the policy vector.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Number of GMM components K.
    pub n_components: usize,
    /// Number of modules.
    pub n_modules: usize,
    /// Priors of the policy GMM (fixed), K values.
    pub priors: Vec<f64>,
    /// Covariances minus their first eigencomponent, K x D x D, D = 5.
    pub residual_cov: Vec<f64>,
    /// Arm index of every link of the grid, n_links values.
    pub s: Vec<f64>,
    /// Module of every link, n_links values in `0..n_modules`.
    pub module_of_link: Vec<usize>,
    /// Number of time steps of the grid (t = j / (n_t - 1)).
    pub n_t: usize,
    /// Spring-damper gains, in normalised time.
    pub gains: Gains,
    /// Hardware limits.
    pub limits: Limits,
    /// Evaluation times in [0, 1].
    pub eval_times: Vec<f64>,
    /// Target tip positions at the evaluation times, n_eval x 3.
    pub targets: Vec<f64>,
    /// Reward bandwidth gamma (1/m).
    pub gamma: f64,
    /// Initial module state `[u, v, e]`, n_modules x 3; `None`: the
    /// attractor at t = 0 (which is the pose only for an arm at rest).
    pub x0: Option<Vec<f64>>,
    /// Initial velocity of `[u, v, e]` per unit of normalised time, n_modules
    /// x 3, as the integrator's differences `(x_1 - x_0) / dt` measure it
    /// (see [`crate::attractor`]); `None`: at rest.
    pub v0: Option<Vec<f64>>,
}

/// The rollout grid: GMR queries in blocks, and the runs of consecutive
/// lanes `(row of the module sums, first lane, end lane)` of every block.
struct Grid {
    blocks: Blocks,
    runs: Vec<(usize, usize, usize)>,
    /// Block `b`'s runs are `runs[first_run[b]..first_run[b + 1]]`.
    first_run: Vec<usize>,
    /// `1 / (links of module m)`: module sums to module averages.
    inv_links: Vec<f64>,
}

/// Sum of `v` in eight interleaved partial sums, which vectorise.
#[inline]
fn sum(v: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a += x;
        }
    }
    let rest: f64 = chunks.remainder().iter().sum();
    acc.iter().sum::<f64>() + rest
}

/// Dimension of the policy GMM: `[s, t, u, v, e]`.
pub const DIM: usize = 5;

/// Result of one rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// `mean_t exp(-gamma E_t)`.
    pub reward: f64,
    /// Mean tip distance over the evaluation times (m).
    pub error: f64,
    /// Tip positions at the evaluation times, n_eval x 3.
    pub tips: Vec<f64>,
    /// Whether the policy asked for parameters outside the limits (and was projected).
    pub projected: bool,
    /// Executed configurations outside the limits after projection (always 0
    /// unless the projection is broken; counted, not assumed).
    pub violations: usize,
}

/// The motion of a policy before the limits as an affine function of its
/// centres' outputs: `x(t_j, m) = h(t_j, m) + sum_k g(t_j, m, k) mu_k^O`, the
/// same `g` for each of the three channels `(u, v, e)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    /// Number of components K.
    pub n_components: usize,
    /// `g`, (n_t, n_modules, K): the motion's response to a unit output of
    /// component k (the integrated module average of its responsibility).
    pub g: Vec<f64>,
    /// `h`, (n_t, n_modules, 3): the motion with every output at zero,
    /// started from the problem's initial state.
    pub h: Vec<f64>,
}

impl Basis {
    /// The motion `[u, v, e]` before the limits, (n_t, n_modules, 3), for
    /// the outputs of `policy` (its other entries are the basis's).
    fn motion(&self, policy: &[f64]) -> Vec<f64> {
        let k = self.n_components;
        let mut out = self.h.clone();
        for (x, g) in out.chunks_exact_mut(3).zip(self.g.chunks_exact(k)) {
            for (c, gc) in g.iter().enumerate() {
                let mu = &policy[c * DIM + 2..c * DIM + DIM];
                x[0] += gc * mu[0];
                x[1] += gc * mu[1];
                x[2] += gc * mu[2];
            }
        }
        out
    }
}

/// Whether entry `i` of a policy of `k` components is a centre's output
/// `(u, v, e)`: the entries a batch may vary and still share one basis.
pub fn is_output(i: usize, k: usize) -> bool {
    i < k * DIM && i % DIM >= 2
}

impl Problem {
    /// Length of a policy vector, `2 K D`.
    pub fn policy_len(&self) -> usize {
        2 * self.n_components * DIM
    }

    /// Check the problem once before many rollouts.
    pub fn validate(&self) -> Result<()> {
        let k = self.n_components;
        if k == 0 {
            return Err(invalid("n_components", "needs at least one component"));
        }
        if self.n_modules == 0 {
            return Err(invalid("n_modules", "needs at least one module"));
        }
        check_len("priors", self.priors.len(), k)?;
        check_len("residual_cov", self.residual_cov.len(), k * DIM * DIM)?;
        check_finite("residual_cov", &self.residual_cov)?;
        if self.s.is_empty() {
            return Err(invalid("s", "needs at least one link"));
        }
        check_len("module_of_link", self.module_of_link.len(), self.s.len())?;
        if let Some(m) = self.module_of_link.iter().find(|&&m| m >= self.n_modules) {
            return Err(invalid(
                "module_of_link",
                format!("module {m} out of range"),
            ));
        }
        for m in 0..self.n_modules {
            if !self.module_of_link.contains(&m) {
                return Err(invalid("module_of_link", format!("module {m} has no link")));
            }
        }
        if self.module_of_link.windows(2).any(|w| w[1] < w[0]) {
            return Err(invalid(
                "module_of_link",
                "modules must be contiguous runs of links, base to tip",
            ));
        }
        if self.n_t < 2 {
            return Err(invalid("n_t", "needs at least 2 time steps"));
        }
        self.gains.substeps(1.0 / (self.n_t - 1) as f64)?;
        self.limits.validate()?;
        if self.eval_times.is_empty() || self.eval_times.iter().any(|t| !(0.0..=1.0).contains(t)) {
            return Err(invalid(
                "eval_times",
                "need at least one time, each in [0, 1]",
            ));
        }
        check_len("targets", self.targets.len(), self.eval_times.len() * 3)?;
        check_finite("targets", &self.targets)?;
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return Err(invalid("gamma", "must be a finite number > 0"));
        }
        for (name, state) in [("x0", &self.x0), ("v0", &self.v0)] {
            if let Some(v) = state {
                check_len(name, v.len(), self.n_modules * 3)?;
                check_finite(name, v)?;
            }
        }
        Ok(())
    }

    /// GMM means and covariances of a policy vector.
    fn gmm(&self, policy: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let k = self.n_components;
        let (means, comps) = policy.split_at(k * DIM);
        let mut cov = self.residual_cov.clone();
        for c in 0..k {
            let w = &comps[c * DIM..(c + 1) * DIM];
            // A tiny ridge keeps R + w w^T numerically positive definite
            // however far the search pushes w (relative size 1e-12).
            let ridge = 1e-12 * w.iter().map(|v| v * v).sum::<f64>();
            for i in 0..DIM {
                for j in 0..DIM {
                    cov[c * DIM * DIM + i * DIM + j] += w[i] * w[j];
                }
                cov[c * DIM * DIM + i * DIM + i] += ridge;
            }
        }
        (means.to_vec(), cov)
    }

    /// The GMR queries `(s, t)` of the grid (t outer, links inner), in
    /// blocks, with the runs of lanes that share a module and a time.
    fn grid(&self) -> Result<Grid> {
        let (n_t, n_l, n_m) = (self.n_t, self.s.len(), self.n_modules);
        let mut q = Vec::with_capacity(n_t * n_l * 2);
        for j in 0..n_t {
            let t = j as f64 / (n_t - 1) as f64;
            for &s in &self.s {
                q.push(s);
                q.push(t);
            }
        }
        let blocks = Blocks::new(&q, 2)?;
        let mut runs: Vec<(usize, usize, usize)> = Vec::new();
        let mut first_run = vec![0];
        for (b, first) in (0..n_t * n_l).step_by(BLOCK).enumerate() {
            for lane in 0..BLOCK.min(n_t * n_l - first) {
                let (j, i) = ((first + lane) / n_l, (first + lane) % n_l);
                let row = j * n_m + self.module_of_link[i];
                let in_block = runs.len() > first_run[b];
                match runs.last_mut() {
                    Some(r) if in_block && r.0 == row && r.2 == lane => r.2 += 1,
                    _ => runs.push((row, lane, lane + 1)),
                }
            }
            first_run.push(runs.len());
        }
        let mut inv_links = vec![0.0; n_m];
        for &m in &self.module_of_link {
            inv_links[m] += 1.0;
        }
        for v in inv_links.iter_mut() {
            *v = 1.0 / *v;
        }
        Ok(Grid {
            blocks,
            runs,
            first_run,
            inv_links,
        })
    }

    /// Module parameters `[alpha, beta, L]` over the grid, (n_t, n_modules, 3),
    /// after projection onto the limits; also whether anything was projected.
    pub fn motion(&self, policy: &[f64]) -> Result<(Vec<f64>, bool)> {
        self.validate()?;
        let basis = self.basis_on(&self.grid()?, policy)?;
        Ok(self.motion_on(&basis, policy))
    }

    /// The affine map from `policy`'s centres' outputs to its motion before
    /// the limits (see [`Basis`]); the policy's own outputs are not used.
    pub fn basis(&self, policy: &[f64]) -> Result<Basis> {
        self.validate()?;
        self.basis_on(&self.grid()?, policy)
    }

    fn basis_on(&self, grid: &Grid, policy: &[f64]) -> Result<Basis> {
        check_len("policy", policy.len(), self.policy_len())?;
        check_finite("policy", policy)?;
        let (mut means, cov) = self.gmm(policy);
        let k = self.n_components;
        for (i, m) in means.iter_mut().enumerate() {
            if is_output(i, k) {
                *m = 0.0;
            }
        }
        let cond = Conditional::new(&self.priors, &means, &cov, &[0, 1], &[2, 3, 4])?;
        let (n_t, n_m) = (self.n_t, self.n_modules);
        // Module sums of the responsibilities (n_t, n_m, K) and of the
        // attractor with zero outputs (n_t, n_m, 3).
        let mut w = vec![0.0; n_t * n_m * k];
        let mut y = vec![0.0; n_t * n_m * 3];
        cond.for_each_block(&grid.blocks, |first, _, h, rows| {
            let b = first / BLOCK;
            for &(row, a, z) in &grid.runs[grid.first_run[b]..grid.first_run[b + 1]] {
                for (c, lanes) in h.iter().enumerate() {
                    w[row * k + c] += sum(&lanes[a..z]);
                }
                for (o, lanes) in rows.iter().enumerate() {
                    y[row * 3 + o] += sum(&lanes[a..z]);
                }
            }
        })?;
        for (row, (wr, yr)) in w.chunks_exact_mut(k).zip(y.chunks_exact_mut(3)).enumerate() {
            let inv = grid.inv_links[row % n_m];
            wr.iter_mut().chain(yr.iter_mut()).for_each(|v| *v *= inv);
        }
        let dt = 1.0 / (n_t - 1) as f64;
        let substeps = self.gains.substeps(dt)?;
        // The initial state belongs to `h`; `g` starts from rest at zero,
        // or, when the problem starts on the attractor, on its own share of it.
        let nw = n_m * k;
        let mut g = vec![0.0; w.len()];
        let g0 = if self.x0.is_some() {
            vec![0.0; nw]
        } else {
            w[..nw].to_vec()
        };
        integrate_unchecked(
            &w,
            nw,
            dt,
            self.gains,
            substeps,
            &g0,
            &mut vec![0.0; nw],
            &mut g,
        );
        let nc = n_m * 3;
        let mut h = vec![0.0; y.len()];
        let mut v = self.v0.clone().unwrap_or_else(|| vec![0.0; nc]);
        let h0 = self.x0.as_deref().unwrap_or(&y[..nc]);
        integrate_unchecked(&y, nc, dt, self.gains, substeps, h0, &mut v, &mut h);
        Ok(Basis {
            n_components: k,
            g,
            h,
        })
    }

    /// The module parameters of a motion `[u, v, e]`, projected onto the limits.
    fn onto_limits(&self, x: &[f64]) -> (Vec<f64>, bool) {
        let mut projected = false;
        let mut params = vec![0.0; x.len()];
        for (xm, pm) in x.chunks_exact(3).zip(params.chunks_exact_mut(3)) {
            let (p, moved) = self.limits.project(xm[0], xm[1], xm[2]);
            pm.copy_from_slice(&p);
            projected |= moved;
        }
        (params, projected)
    }

    /// Module parameters over the grid (see [`Problem::motion`]) of a policy
    /// that `basis` was made for.
    fn motion_on(&self, basis: &Basis, policy: &[f64]) -> (Vec<f64>, bool) {
        self.onto_limits(&basis.motion(policy))
    }

    /// One rollout.
    pub fn rollout(&self, policy: &[f64]) -> Result<Outcome> {
        self.validate()?;
        let basis = self.basis_on(&self.grid()?, policy)?;
        Ok(self.rollout_on(&basis, policy))
    }

    fn rollout_on(&self, basis: &Basis, policy: &[f64]) -> Outcome {
        let (params, projected) = self.motion_on(basis, policy);
        let n_m = self.n_modules;
        let violations = params
            .chunks_exact(3)
            .filter(|m| !self.limits.contains(m))
            .count();
        let mut tips = Vec::with_capacity(self.eval_times.len() * 3);
        let (mut reward, mut error) = (0.0, 0.0);
        let mut cfg = vec![0.0; n_m * 3];
        let l0 = self.limits.l0;
        for (e, &t) in self.eval_times.iter().enumerate() {
            // Interpolate (u, v, e) linearly: the limits are convex in them.
            let pos = t * (self.n_t - 1) as f64;
            let j = (pos.floor() as usize).min(self.n_t - 2);
            let w = pos - j as f64;
            for m in 0..n_m {
                let at = |j: usize| {
                    let p = &params[(j * n_m + m) * 3..(j * n_m + m + 1) * 3];
                    to_uve([p[0], p[1], p[2]], l0)
                };
                let (a, b) = (at(j), at(j + 1));
                let y = [0, 1, 2].map(|c| a[c] + w * (b[c] - a[c]));
                cfg[m * 3..m * 3 + 3].copy_from_slice(&from_uve(y, l0));
            }
            let p = tip(&cfg);
            let target = &self.targets[e * 3..e * 3 + 3];
            let d = ((p[0] - target[0]).powi(2)
                + (p[1] - target[1]).powi(2)
                + (p[2] - target[2]).powi(2))
            .sqrt();
            reward += (-self.gamma * d).exp();
            error += d;
            tips.extend_from_slice(&p);
        }
        let n_eval = self.eval_times.len() as f64;
        Outcome {
            reward: reward / n_eval,
            error: error / n_eval,
            tips,
            projected,
            violations,
        }
    }

    /// Rollouts of many policies (n_policies x policy_len, row major), in parallel.
    pub fn rollouts(&self, policies: &[f64]) -> Result<Vec<Outcome>> {
        self.validate()?;
        let p = self.policy_len();
        if policies.is_empty() || !policies.len().is_multiple_of(p) {
            return Err(invalid(
                "policies",
                format!("expected n x {p} values, got {}", policies.len()),
            ));
        }
        let grid = self.grid()?;
        let n = policies.len() / p;
        check_finite("policies", policies)?;
        // Policies that differ only in their centres' outputs share a basis.
        let k = self.n_components;
        let mut group_of_key: HashMap<Vec<u64>, usize> = HashMap::new();
        let mut members: Vec<Vec<usize>> = Vec::new();
        let mut group_of = vec![0; n];
        for (i, policy) in policies.chunks(p).enumerate() {
            let key: Vec<u64> = policy
                .iter()
                .enumerate()
                .filter(|&(j, _)| !is_output(j, k))
                .map(|(_, v)| v.to_bits())
                .collect();
            let g = *group_of_key.entry(key).or_insert_with(|| {
                members.push(Vec::new());
                members.len() - 1
            });
            members[g].push(i);
            group_of[i] = g;
        }
        // One basis per group (a GMR over the grid each), then every rollout
        // from its group's; the same policy gives the same numbers in any
        // batch. A policy alone in its group is rolled out where its basis is
        // made, so that a batch of EM policies never holds all their bases.
        let mut outcomes: Vec<Option<Result<Outcome>>> = (0..n).map(|_| None).collect();
        let mut slots: Vec<Vec<&mut Option<Result<Outcome>>>> = members
            .iter()
            .map(|m| Vec::with_capacity(m.len()))
            .collect();
        for (slot, &g) in outcomes.iter_mut().zip(&group_of) {
            slots[g].push(slot);
        }
        let policy = |i: usize| &policies[i * p..(i + 1) * p];
        let mut shared: Vec<Option<Result<Basis>>> = (0..members.len()).map(|_| None).collect();
        let items: Vec<_> = members
            .iter()
            .zip(slots.iter_mut())
            .zip(shared.iter_mut())
            .collect();
        for_each_item(items, members.len() >= 16, |((m, slots), basis)| {
            let b = self.basis_on(&grid, policy(m[0]));
            if let [slot] = slots.as_mut_slice() {
                **slot = Some(b.map(|b| self.rollout_on(&b, policy(m[0]))));
            } else {
                *basis = Some(b);
            }
        });
        // A rollout from a basis takes a few microseconds: only a large batch
        // pays for waking the pool.
        let mut items = Vec::new();
        for ((m, slots), basis) in members.iter().zip(slots).zip(&shared) {
            if let Some(basis) = basis {
                let basis = basis.as_ref().map_err(Clone::clone)?;
                items.extend(m.iter().zip(slots).map(|(&i, slot)| (i, basis, slot)));
            }
        }
        let n_shared = items.len();
        for_each_item(items, n_shared >= 64, |(i, basis, slot)| {
            *slot = Some(Ok(self.rollout_on(basis, policy(i))));
        });
        outcomes
            .into_iter()
            .map(|o| o.expect("every rollout ran"))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            l0: 0.05,
            max_stretch: 1.8,
            max_beta: 2.0 * std::f64::consts::PI / 3.0,
        }
    }

    /// Two modules of five links and a policy of one component per module,
    /// constant in time (targets at the origin).
    fn holding_problem() -> (Problem, Vec<f64>) {
        let n_l = 10;
        let s: Vec<f64> = (0..n_l).map(|i| i as f64 / (n_l - 1) as f64).collect();
        let module_of_link: Vec<usize> = (0..n_l).map(|i| i * 2 / n_l).collect();
        let mut residual = vec![0.0; 2 * DIM * DIM];
        for c in 0..2 {
            for i in 0..DIM {
                residual[c * DIM * DIM + i * DIM + i] = if i == 0 { 1e-3 } else { 1.0 };
            }
        }
        let prob = Problem {
            n_components: 2,
            n_modules: 2,
            priors: vec![0.5, 0.5],
            residual_cov: residual,
            s,
            module_of_link,
            n_t: 20,
            gains: Gains::critical(100.0).unwrap(),
            limits: limits(),
            eval_times: vec![0.2, 0.5, 1.0],
            targets: vec![0.0; 9],
            gamma: 30.0,
            x0: None,
            v0: None,
        };
        let mut policy = vec![0.0; prob.policy_len()];
        for m in 0..2 {
            let mean = [0.25 + 0.5 * m as f64, 0.5, 0.3, -0.2 * m as f64, 0.4];
            policy[m * DIM..(m + 1) * DIM].copy_from_slice(&mean);
        }
        (prob, policy)
    }

    /// A rollout from a given state starts exactly there, and its initial
    /// velocity moves the first step as the integrator's map says.
    #[test]
    fn rollout_starts_from_the_given_state() {
        let (mut prob, policy) = holding_problem();
        let (rest, _) = prob.motion(&policy).unwrap();
        let x0 = vec![0.1, -0.2, 0.3, 0.0, 0.5, 0.1];
        prob.x0 = Some(x0.clone());
        let (from_x0, _) = prob.motion(&policy).unwrap();
        for m in 0..2 {
            let want = prob
                .limits
                .project(x0[m * 3], x0[m * 3 + 1], x0[m * 3 + 2])
                .0;
            assert_eq!(&from_x0[m * 3..m * 3 + 3], &want);
        }
        assert_ne!(rest[..6], from_x0[..6]);
        let v0 = vec![0.5, 0.25, -0.5, 1.0, 0.0, 0.2];
        prob.v0 = Some(v0.clone());
        let (moving, _) = prob.motion(&policy).unwrap();
        assert_eq!(moving[..6], from_x0[..6]);
        // x_1 is affine in v0 with slope A_12: that of the scalar system
        // started from x = 0, v = 1 with the attractor at 0.
        let dt = 1.0 / 19.0;
        let sub = prob.gains.substeps(dt).unwrap();
        let h = dt / sub as f64;
        let (mut x, mut v) = (0.0, 1.0);
        for _ in 0..sub {
            v += h * (-prob.gains.kp * x - prob.gains.kv * v);
            x += h * v;
        }
        let l0 = prob.limits.l0;
        for m in 0..2 {
            let at = |p: &[f64]| {
                let q = &p[6 + m * 3..6 + m * 3 + 3];
                to_uve([q[0], q[1], q[2]], l0)
            };
            let (a, b) = (at(&moving), at(&from_x0));
            for c in 0..3 {
                let want = x * v0[m * 3 + c];
                assert!(
                    (a[c] - b[c] - want).abs() < 1e-15,
                    "{m} {c}: {} vs {want}",
                    a[c] - b[c]
                );
            }
        }
        prob.v0 = Some(vec![0.0; 5]);
        assert!(prob.motion(&policy).is_err());
        prob.v0 = None;
        prob.x0 = Some(vec![f64::NAN; 6]);
        assert!(prob.validate().unwrap_err().to_string().starts_with("x0:"));
    }

    /// The motion the straightforward way: GMR of the policy's GMM at every
    /// link and time, averaged over each module's links, then integrated.
    fn direct_motion(prob: &Problem, policy: &[f64]) -> Vec<f64> {
        let (means, cov) = prob.gmm(policy);
        let cond = Conditional::new(&prob.priors, &means, &cov, &[0, 1], &[2, 3, 4]).unwrap();
        let (n_t, n_l, n_m) = (prob.n_t, prob.s.len(), prob.n_modules);
        let q: Vec<f64> = (0..n_t)
            .flat_map(|j| {
                let t = j as f64 / (n_t - 1) as f64;
                prob.s.iter().flat_map(move |&s| [s, t])
            })
            .collect();
        let mut y = vec![0.0; n_t * n_l * 3];
        cond.predict(&q, &mut y, None).unwrap();
        let mut ym = vec![0.0; n_t * n_m * 3];
        for j in 0..n_t {
            for (i, &m) in prob.module_of_link.iter().enumerate() {
                let links = prob.module_of_link.iter().filter(|&&x| x == m).count() as f64;
                for c in 0..3 {
                    ym[(j * n_m + m) * 3 + c] += y[(j * n_l + i) * 3 + c] / links;
                }
            }
        }
        let nc = n_m * 3;
        let dt = 1.0 / (n_t - 1) as f64;
        let x0 = prob.x0.clone().unwrap_or_else(|| ym[..nc].to_vec());
        let v0 = prob.v0.clone().unwrap_or_else(|| vec![0.0; nc]);
        let mut x = vec![0.0; ym.len()];
        let sub = prob.gains.substeps(dt).unwrap();
        crate::attractor::integrate(&ym, n_t, nc, dt, prob.gains, sub, &x0, &v0, &mut x).unwrap();
        x
    }

    /// The motion through a basis is the direct one for any outputs, from
    /// rest on the attractor and from a moving state; policies that differ
    /// only in their outputs, rolled out together, give exactly what each
    /// gives alone, and a batch of policies that differ elsewhere too.
    #[test]
    fn basis_motion_matches_the_direct_motion() {
        let (mut prob, base) = holding_problem();
        // Components that overlap in t and in s, so that every output
        // reaches every module through the responsibilities.
        let mut base = base;
        base[DIM..DIM + 2].copy_from_slice(&[0.6, 0.8]);
        base[2 * DIM..2 * DIM + 5].copy_from_slice(&[0.1, 0.3, 0.05, 0.0, 0.02]);
        let noise = |i: usize| ((i as f64 * 0.754877666).fract() - 0.5) * 0.4;
        let batch: Vec<f64> = (0..8)
            .flat_map(|r| {
                let mut p = base.clone();
                for (i, v) in p.iter_mut().enumerate() {
                    if is_output(i, prob.n_components) {
                        *v += noise(r * 31 + i);
                    }
                }
                p
            })
            .collect();
        let p = prob.policy_len();
        for state in [
            None,
            Some((
                vec![0.1, -0.2, 0.3, 0.0, 0.5, 0.1],
                vec![0.5, 0.25, -0.5, 1.0, 0.0, 0.2],
            )),
        ] {
            (prob.x0, prob.v0) = state.map_or((None, None), |(x, v)| (Some(x), Some(v)));
            let together = prob.rollouts(&batch).unwrap();
            let basis = prob.basis(&batch[..p]).unwrap();
            for (policy, got) in batch.chunks(p).zip(&together) {
                assert_eq!(got, &prob.rollout(policy).unwrap());
                let want = direct_motion(&prob, policy);
                for (a, b) in basis.motion(policy).iter().zip(&want) {
                    assert!((a - b).abs() < 1e-13, "{a} vs {b}");
                }
                let (got, projected) = prob.motion(policy).unwrap();
                let (want, moved) = prob.onto_limits(&want);
                assert_eq!(projected, moved);
                for (a, b) in got.iter().zip(&want) {
                    assert!((a - b).abs() < 1e-13, "{a} vs {b}");
                }
            }
        }
        // A policy that differs elsewhere gets a basis of its own.
        let mut mixed = batch.clone();
        mixed[p] += 0.01;
        let out = prob.rollouts(&mixed).unwrap();
        assert_eq!(out[1], prob.rollout(&mixed[p..2 * p]).unwrap());
        assert_ne!(out[1], prob.rollout(&batch[p..2 * p]).unwrap());
    }

    /// One component per module, constant in time: the robot holds a pose.
    #[test]
    fn constant_policy_holds_its_pose() {
        let (mut prob, mut policy) = holding_problem();
        let cfg = [0.3, 0.5, 0.06, -1.0, 0.8, 0.07];
        prob.targets = (0..3).flat_map(|_| tip(&cfg)).collect();
        for (m, c) in cfg.chunks(3).enumerate() {
            let y = to_uve([c[0], c[1], c[2]], prob.limits.l0);
            let mean = [0.25 + 0.5 * m as f64, 0.5, y[0], y[1], y[2]];
            policy[m * DIM..(m + 1) * DIM].copy_from_slice(&mean);
        }
        let out = prob.rollouts(&policy).unwrap();
        // Module boundaries blur a little through GMR; the error stays tiny.
        assert!(out[0].error < 1e-4, "error {}", out[0].error);
        assert!(out[0].reward > 0.99);
        assert_eq!(out[0].violations, 0);
        assert!(!out[0].projected);
    }
}
