//! Expectation-maximisation for Gaussian mixtures with full covariances.
//!
//! A [`Mixture`] holds the parameters the way scikit-learn's
//! `GaussianMixture` stores them: weights `w_k`, means `mu_k` and the
//! Cholesky factors `P_k` of the precisions (`S_k^-1 = P_k P_k^T`, `P_k`
//! upper triangular after an M-step), so that
//!
//! ```text
//! ln w_k N(x | mu_k, S_k) = ln w_k + ln det P_k - D/2 ln(2 pi) - |P_k^T (x - mu_k)|^2 / 2
//! ```
//!
//! [`Mixture::em_step`] is one EM iteration, both steps in one pass over the
//! data: the responsibilities `r_nk` under the current parameters (log
//! domain, log-sum-exp per point), the lower bound (the mean log-likelihood
//! under those same parameters, as scikit-learn reports it), and the
//! weighted sums the M-step needs, from which the new weights, means, full
//! covariances (`reg_covar` added to the diagonal) and precision factors
//! follow:
//!
//! ```text
//! n_k = sum_n r_nk + 10 eps,   w_k = n_k / sum_j n_j,   mu_k' = sum_n r_nk x_n / n_k
//! S_k' = sum_n r_nk (x_n - mu_k')(x_n - mu_k')^T / n_k + reg_covar I
//! ```
//!
//! The sums are taken about the current mean `mu_k` and moved to the new
//! one exactly: `sum r (x - mu')(x - mu')^T = S2 - d S1^T - S1 d^T + R d d^T`
//! with `d = mu' - mu`, `R = sum r`, `S1 = sum r (x - mu)`,
//! `S2 = sum r (x - mu)(x - mu)^T`. The current mean is within the data, so
//! nothing cancels as it would in `sum r x x^T - n mu mu^T` for data far
//! from the origin. The E-step takes `P^T (x - mu)` as `P^T x - P^T mu`, as
//! scikit-learn does (the same rounding for data far from the origin).
//!
//! The points go in blocks of [`BLOCK`] as structure of arrays, with the
//! SIMD dispatch and the vectorised exponential of [`crate::gmr`]; chunks of
//! [`CHUNK`] points are shared by the calling thread and the pool, each chunk
//! summing into its own slot, and the slots are added in chunk order: the
//! result does not depend on the number of threads.

use crate::dense::{cholesky, half_log_2pi, lower_inverse};
use crate::error::{all_finite, check_finite, check_len, invalid, size, Error, Result};
use crate::gmr::{exp_nonpositive, madd, simd, simd_variants, transpose, Simd, BLOCK};
use crate::parallel::for_each_item;

/// Points per task. Fixed, so that the order of the sums (within a chunk,
/// then chunk after chunk) is the same whatever the number of threads.
pub const CHUNK: usize = 256;
/// Calls of at least this many point-components wake the pool: 3-6 ns each
/// on one thread (D = 6), so from 0.15-0.3 ms of work on, about what waking
/// a sleeping thread costs on a virtual machine.
const SHARE_MIN: usize = 50_000;
/// A responsibility below `e^-92` (1e-40) of the point's largest is taken
/// as zero: summed over a billion points it stays below 1e-31, a
/// hundred-millionth of the `10 eps` that every component count carries,
/// so no result changes by more than rounding; a block of points in which a
/// component has only such responsibilities skips that component's sums.
const NEGLIGIBLE: f64 = -92.0;
/// Added to every component count, as scikit-learn does, so that an empty
/// component divides by a positive number.
const COUNT_FLOOR: f64 = 10.0 * f64::EPSILON;

/// A Gaussian mixture with full covariances, ready for the E-step.
#[derive(Debug, Clone)]
pub struct Mixture {
    k: usize,
    d: usize,
    /// `ln w_k + ln det P_k - D/2 ln(2 pi)`.
    log_norm: Vec<f64>,
    /// `mu_k`, (K, D).
    means: Vec<f64>,
    /// `P_k^T`, (K, D, D) row major: row `j` holds column `j` of `P_k`.
    prec_t: Vec<f64>,
    /// `P_k^T mu_k`, (K, D): the E-step takes `P^T (x - mu)` as
    /// `P^T x - P^T mu`, as scikit-learn does, without storing `x - mu`.
    shift: Vec<f64>,
    /// Whether every `P_k` is upper triangular (the products skip the zeros).
    upper: bool,
}

/// The result of one EM iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Mean log-likelihood of the data under the parameters the step started from.
    pub lower_bound: f64,
    /// New weights, (K,), summing to one.
    pub weights: Vec<f64>,
    /// New means, (K, D).
    pub means: Vec<f64>,
    /// New covariances, (K, D, D), `reg_covar` included.
    pub covariances: Vec<f64>,
    /// Upper-triangular `P_k` with `P_k P_k^T` the inverse of the new covariance, (K, D, D).
    pub precisions_cholesky: Vec<f64>,
}

impl Mixture {
    /// Check and precompute a mixture from `weights` (K), `means` (K x D)
    /// and `precisions_cholesky` (K x D x D, row major, any `P_k` with a
    /// positive diagonal; scikit-learn's are upper triangular).
    pub fn new(weights: &[f64], means: &[f64], precisions_cholesky: &[f64]) -> Result<Self> {
        let k = weights.len();
        if k == 0 {
            return Err(invalid("weights", "needs at least one component"));
        }
        if means.is_empty() || !means.len().is_multiple_of(k) {
            return Err(invalid(
                "means",
                format!("expected K x D values with K = {k}, got {}", means.len()),
            ));
        }
        let d = means.len() / k;
        let dd = size("precisions_cholesky", &[d, d])?;
        check_len(
            "precisions_cholesky",
            precisions_cholesky.len(),
            size("precisions_cholesky", &[k, dd])?,
        )?;
        check_finite("weights", weights)?;
        check_finite("means", means)?;
        check_finite("precisions_cholesky", precisions_cholesky)?;
        if weights.iter().any(|&w| w < 0.0) {
            return Err(invalid("weights", "must be non-negative"));
        }
        if !weights.iter().any(|&w| w > 0.0) {
            return Err(invalid("weights", "must not all be zero"));
        }
        let half_log_2pi = half_log_2pi();
        let mut log_norm = Vec::with_capacity(k);
        for (comp, p) in precisions_cholesky.chunks_exact(dd).enumerate() {
            let mut log_det = 0.0;
            for i in 0..d {
                let v = p[i * d + i];
                if v <= 0.0 {
                    return Err(Error::NotPositiveDefinite {
                        name: "precisions_cholesky",
                        component: comp,
                        reason: format!("diagonal entry {i} is {v}, expected > 0"),
                    });
                }
                log_det += v.ln();
            }
            log_norm.push(weights[comp].ln() + log_det - d as f64 * half_log_2pi);
        }
        let upper = precisions_cholesky
            .chunks_exact(dd)
            .all(|p| (0..d).all(|i| (0..i).all(|j| p[i * d + j] == 0.0)));
        let mut shift = Vec::with_capacity(k * d);
        for (p, mu) in precisions_cholesky
            .chunks_exact(dd)
            .zip(means.chunks_exact(d))
        {
            shift.extend((0..d).map(|j| (0..d).map(|i| mu[i] * p[i * d + j]).sum::<f64>()));
        }
        Ok(Mixture {
            k,
            d,
            log_norm,
            shift,
            means: means.to_vec(),
            prec_t: precisions_cholesky
                .chunks_exact(dd)
                .flat_map(|p| (0..dd).map(move |a| p[(a % d) * d + a / d]))
                .collect(),
            upper,
        })
    }

    /// Number of components K.
    pub fn n_components(&self) -> usize {
        self.k
    }

    /// Number of features D.
    pub fn n_features(&self) -> usize {
        self.d
    }

    /// Number of points in `x` (N x D, row major), or an error naming `x`.
    fn points(&self, x: &[f64]) -> Result<usize> {
        if !x.len().is_multiple_of(self.d) {
            return Err(invalid(
                "x",
                format!("expected N x {} values, got {}", self.d, x.len()),
            ));
        }
        check_finite("x", x)?;
        Ok(x.len() / self.d)
    }

    /// Log-probabilities of N points `x` (N x D): `weighted` receives
    /// `ln w_k N(x_n | mu_k, S_k)` (N x K) and `norm` their log-sum-exp over
    /// the components, `ln p(x_n)` (N).
    pub fn log_prob(&self, x: &[f64], weighted: &mut [f64], norm: &mut [f64]) -> Result<()> {
        let n = self.points(x)?;
        check_len("weighted", weighted.len(), size("x", &[n, self.k])?)?;
        check_len("norm", norm.len(), n)?;
        let kernel = eval_kernel(simd());
        let chunks: Vec<_> = x
            .chunks(CHUNK * self.d)
            .zip(weighted.chunks_mut(CHUNK * self.k))
            .zip(norm.chunks_mut(CHUNK))
            .collect();
        for_each_item(chunks, self.share(n), |((xc, wc), nc)| {
            let mut s = Scratch::new(self, false);
            for ((xb, wb), nb) in xc
                .chunks(BLOCK * self.d)
                .zip(wc.chunks_mut(BLOCK * self.k))
                .zip(nc.chunks_mut(BLOCK))
            {
                // SAFETY: `eval_kernel` only returns an AVX2 or AVX-512 variant
                // after checking at run time that the CPU supports it.
                unsafe { kernel(self, &mut s, xb, wb, nb) };
            }
        });
        Ok(())
    }

    /// One EM iteration on N >= 1 points `x` (N x D), from these parameters.
    ///
    /// Fails with [`Error::NotPositiveDefinite`] naming the component whose
    /// new covariance is not positive definite (say a component left with
    /// one point, or collapsed points, and `reg_covar` zero).
    pub fn em_step(&self, x: &[f64], reg_covar: f64) -> Result<Step> {
        let n = self.points(x)?;
        if n == 0 {
            return Err(invalid("x", "needs at least one point"));
        }
        if !(reg_covar.is_finite() && reg_covar >= 0.0) {
            return Err(invalid(
                "reg_covar",
                format!("must be finite and >= 0, got {reg_covar}"),
            ));
        }
        let stride = self.stride();
        let width = 1 + self.k * stride;
        let n_chunks = n.div_ceil(CHUNK);
        let mut partial = vec![0.0; size("x", &[n_chunks, width])?];
        let level = simd();
        let chunks: Vec<_> = x
            .chunks(CHUNK * self.d)
            .zip(partial.chunks_mut(width))
            .collect();
        for_each_item(chunks, self.share(n), |(xc, acc)| {
            self.chunk_sums(level, xc, acc)
        });
        // Chunk after chunk, in order: the same sums on any number of threads.
        let mut total = vec![0.0; width];
        for acc in partial.chunks_exact(width) {
            for (t, v) in total.iter_mut().zip(acc) {
                *t += v;
            }
        }
        self.maximise(total[0] / n as f64, &total[1..], reg_covar)
    }

    /// The E-step and M-step sums of the points `xc` into `acc`: the sum
    /// of their log-likelihoods, then [`Mixture::stride`] values per component.
    /// `level` must be one the CPU supports.
    fn chunk_sums(&self, level: Simd, xc: &[f64], acc: &mut [f64]) {
        let (e_step, sums) = (responsibility_kernel(level), moments_kernel(level));
        let mut s = Scratch::new(self, true);
        for xb in xc.chunks(BLOCK * self.d) {
            // SAFETY: the callers pass `simd()` or a lower level, and the
            // dispatchers return an AVX2 or AVX-512 variant only for those.
            unsafe {
                e_step(self, &mut s, xb, &mut acc[0]);
                sums(self, &mut s);
            }
        }
        for (a, l) in acc[1..].iter_mut().zip(&s.lanes) {
            *a = fold(l);
        }
    }

    /// Values summed per component: the count, D first moments and the
    /// D (D + 1) / 2 entries of the upper triangle of the second moments.
    fn stride(&self) -> usize {
        1 + self.d + self.d * (self.d + 1) / 2
    }

    /// Whether a call on `n` points is worth waking the pool for.
    fn share(&self, n: usize) -> bool {
        n.saturating_mul(self.k) >= SHARE_MIN
    }

    /// The M-step from the sums about the current means.
    fn maximise(&self, lower_bound: f64, sums: &[f64], reg_covar: f64) -> Result<Step> {
        let (k, d) = (self.k, self.d);
        let stride = self.stride();
        let counts: Vec<f64> = sums
            .chunks_exact(stride)
            .map(|s| s[0] + COUNT_FLOOR)
            .collect();
        let total: f64 = counts.iter().sum();
        let mut step = Step {
            lower_bound,
            weights: counts.iter().map(|c| c / total).collect(),
            means: Vec::with_capacity(k * d),
            covariances: vec![0.0; k * d * d],
            precisions_cholesky: vec![0.0; k * d * d],
        };
        let mut shift = vec![0.0; d];
        let mut l = vec![0.0; d * d];
        let mut li = vec![0.0; d * d];
        for comp in 0..k {
            let s = &sums[comp * stride..(comp + 1) * stride];
            let (r, s1, s2) = (s[0], &s[1..1 + d], &s[1 + d..]);
            let nk = counts[comp];
            let old = &self.means[comp * d..(comp + 1) * d];
            for i in 0..d {
                // sum r x / n_k, as sum r (x - mu) + mu sum r.
                let m = (s1[i] + old[i] * r) / nk;
                step.means.push(m);
                shift[i] = m - old[i];
            }
            let cov = &mut step.covariances[comp * d * d..(comp + 1) * d * d];
            let mut p = 0;
            for i in 0..d {
                for j in i..d {
                    let centred =
                        s2[p] - shift[i] * s1[j] - s1[i] * shift[j] + r * shift[i] * shift[j];
                    let v = centred / nk + if i == j { reg_covar } else { 0.0 };
                    cov[i * d + j] = v;
                    cov[j * d + i] = v;
                    p += 1;
                }
            }
            // S = L L^T, and P = L^-T.
            if !cholesky(d, |i, j| cov[i * d + j], &mut l) {
                return Err(Error::NotPositiveDefinite {
                    name: "covariances",
                    component: comp,
                    reason: "the M-step's estimate from its responsibilities, \
                             reg_covar included"
                        .into(),
                });
            }
            lower_inverse(d, &l, &mut li);
            let pc = &mut step.precisions_cholesky[comp * d * d..(comp + 1) * d * d];
            for i in 0..d {
                for j in i..d {
                    pc[i * d + j] = li[j * d + i];
                }
            }
        }
        if !(lower_bound.is_finite()
            && all_finite(&step.means)
            && all_finite(&step.precisions_cholesky))
        {
            return Err(invalid(
                "x",
                "the EM step overflowed: scale the data to a moderate range",
            ));
        }
        Ok(step)
    }
}

/// Per-chunk buffers, rows of [`BLOCK`] lanes.
struct Scratch {
    /// The block's points, D rows.
    x: Vec<[f64; BLOCK]>,
    /// `x - mu_k` of the current component, D rows.
    diff: Vec<[f64; BLOCK]>,
    /// Log weights of every component, then (EM) their responsibilities, K rows.
    lw: Vec<[f64; BLOCK]>,
    /// Log-sum-exp of the log weights, per point.
    lse: [f64; BLOCK],
    /// Per component, whether any point of the block has a responsibility
    /// that is not negligible.
    active: Vec<bool>,
    /// The chunk's M-step sums so far, [`LANES`] partial sums each, K x stride.
    lanes: Vec<[f64; LANES]>,
}

impl Scratch {
    /// Buffers for the E-step, and with `sums` for the M-step's sums.
    fn new(m: &Mixture, sums: bool) -> Self {
        Scratch {
            x: vec![[0.0; BLOCK]; m.d],
            diff: vec![[0.0; BLOCK]; m.d],
            lw: vec![[0.0; BLOCK]; m.k],
            lse: [0.0; BLOCK],
            active: vec![true; m.k],
            lanes: vec![[0.0; LANES]; if sums { m.k * m.stride() } else { 0 }],
        }
    }
}

type ResponsibilityFn = unsafe fn(&Mixture, &mut Scratch, &[f64], &mut f64);
type MomentsFn = unsafe fn(&Mixture, &mut Scratch);
type EvalFn = unsafe fn(&Mixture, &mut Scratch, &[f64], &mut [f64], &mut [f64]);

// The E-step and the M-step sums are separate functions: inlined into one,
// the M-step's register-held sums made LLVM keep the E-step's rows on the
// stack (a third slower).
simd_variants!(responsibilities => responsibility_kernel -> ResponsibilityFn:
    resp_portable, resp_avx2, resp_avx512; (m: &Mixture, s: &mut Scratch, xb: &[f64], total: &mut f64));
simd_variants!(moments => moments_kernel -> MomentsFn: moments_portable, moments_avx2, moments_avx512;
    (m: &Mixture, s: &mut Scratch));
simd_variants!(eval_block => eval_kernel -> EvalFn: eval_portable, eval_avx2, eval_avx512;
    (m: &Mixture, s: &mut Scratch, xb: &[f64], weighted: &mut [f64], norm: &mut [f64]));

/// E-step of one block of points `xb` (row major): the points into `s.x`,
/// their responsibilities into `s.lw`, and the block's sum of
/// log-likelihoods added to `total`.
#[inline(always)]
fn responsibilities<const FMA: bool>(m: &Mixture, s: &mut Scratch, xb: &[f64], total: &mut f64) {
    let nb = xb.len() / m.d;
    transpose(xb, &mut s.x);
    log_weights::<FMA>(m, s);
    *total += normalise::<FMA, true>(s, nb);
}

/// Weighted log-probabilities (row major, K per point) and their
/// log-sum-exp of one block of points.
#[inline(always)]
fn eval_block<const FMA: bool>(
    m: &Mixture,
    s: &mut Scratch,
    xb: &[f64],
    weighted: &mut [f64],
    norm: &mut [f64],
) {
    let nb = xb.len() / m.d;
    transpose(xb, &mut s.x);
    log_weights::<FMA>(m, s);
    for (comp, row) in s.lw.iter().enumerate() {
        for (out, v) in weighted.chunks_exact_mut(m.k).zip(&row[..nb]) {
            out[comp] = *v;
        }
    }
    normalise::<FMA, false>(s, nb);
    norm.copy_from_slice(&s.lse[..nb]);
}

/// `x - mu` for every lane, into `out`.
#[inline(always)]
fn centre(x: &[[f64; BLOCK]], mu: &[f64], out: &mut [[f64; BLOCK]]) {
    for ((row, xi), &mi) in out.iter_mut().zip(x).zip(mu) {
        let mut e = [0.0f64; BLOCK];
        for b in 0..BLOCK {
            e[b] = xi[b] - mi;
        }
        *row = e;
    }
}

/// Lanes the E-step works on at a time: its rows of `z` and `|z|^2` fit in
/// registers (four AVX-512 ones each; AVX2's sixteen registers hold them
/// only just, and some spill). Over whole rows of [`BLOCK`] LLVM kept `z`
/// in memory, a load and a store per product; eight lanes at a time, loop
/// control cost more than the products. (A version with the dimension fixed
/// at compile time and the products unrolled was no faster.)
const GROUP: usize = 32;

/// `ln w_k N(x | mu_k, S_k)` for every component and lane, into `s.lw`.
#[inline(always)]
fn log_weights<const FMA: bool>(m: &Mixture, s: &mut Scratch) {
    let d = m.d;
    for comp in 0..m.k {
        let pt = &m.prec_t[comp * d * d..(comp + 1) * d * d];
        let shift = &m.shift[comp * d..(comp + 1) * d];
        let ln = m.log_norm[comp];
        let out = &mut s.lw[comp];
        for g in (0..BLOCK).step_by(GROUP) {
            let mut sq = [0.0f64; GROUP];
            for (j, (&c, column)) in shift.iter().zip(pt.chunks_exact(d)).enumerate() {
                // z_j = sum_i x_i P_ij - (P^T mu)_j: rows i <= j when P is upper triangular.
                let end = if m.upper { j + 1 } else { d };
                let mut z = [-c; GROUP];
                for (&pij, xi) in column[..end].iter().zip(&s.x) {
                    let xg = &xi[g..g + GROUP];
                    for l in 0..GROUP {
                        z[l] = madd::<FMA>(pij, xg[l], z[l]);
                    }
                }
                for l in 0..GROUP {
                    sq[l] = madd::<FMA>(z[l], z[l], sq[l]);
                }
            }
            for (o, v) in out[g..g + GROUP].iter_mut().zip(sq) {
                // Capped so that absurdly far points stay finite.
                *o = madd::<FMA>(-0.5, v.min(1e300), ln);
            }
        }
    }
}

/// Log-sum-exp of the log weights per lane into `s.lse`; with `RESP`, the
/// log weights become responsibilities (zero in the padding lanes from
/// `nb` on). Returns the sum of the log-sum-exp over the `nb` valid lanes.
#[inline(always)]
fn normalise<const FMA: bool, const RESP: bool>(s: &mut Scratch, nb: usize) -> f64 {
    let mut max = [f64::NEG_INFINITY; BLOCK];
    for h in &s.lw {
        for b in 0..BLOCK {
            max[b] = if h[b] > max[b] { h[b] } else { max[b] };
        }
    }
    let mut sum = [0.0f64; BLOCK];
    for (row, active) in s.lw.iter_mut().zip(s.active.iter_mut()) {
        let mut h = *row;
        // A component negligible at every point of the block (a third to a
        // half of them in DS-GMR fits with K = 15 to 30) needs no exponential.
        let mut top = [f64::NEG_INFINITY; LANES];
        for (hg, mg) in h.chunks_exact(LANES).zip(max.chunks_exact(LANES)) {
            for l in 0..LANES {
                let t = hg[l] - mg[l];
                top[l] = if t > top[l] { t } else { top[l] };
            }
        }
        *active = top.iter().any(|&t| t > NEGLIGIBLE);
        if !*active {
            if RESP {
                *row = [0.0; BLOCK];
            }
            continue;
        }
        for b in 0..BLOCK {
            let t = h[b] - max[b];
            let e = exp_nonpositive::<FMA>(t);
            h[b] = if t > NEGLIGIBLE { e } else { 0.0 };
            sum[b] += h[b];
        }
        if RESP {
            *row = h;
        }
    }
    let mut total = 0.0;
    for b in 0..nb {
        // The largest term is exp(0) = 1: the sum lies in [1, K].
        s.lse[b] = max[b] + sum[b].ln();
        total += s.lse[b];
    }
    if RESP {
        let mut inv = [0.0f64; BLOCK];
        for b in 0..nb {
            inv[b] = 1.0 / sum[b];
        }
        for (row, _) in s.lw.iter_mut().zip(&s.active).filter(|(_, a)| **a) {
            let mut h = *row;
            for b in 0..BLOCK {
                h[b] *= inv[b];
            }
            *row = h;
        }
    }
    total
}

/// Per component, the count, first and second moments about its current
/// mean of the block's responsibilities in `s.lw`, added to the 8-lane
/// partial sums `s.lanes`.
///
/// Each sum over the block is reduced to [`LANES`] lanes on its own (a
/// fixed tree of vector additions). A version with the dimension fixed at
/// compile time, keeping all the sums in registers, came out slower: LLVM
/// scalarised parts of it and zero-filled its arrays on every block.
#[inline(always)]
fn moments<const FMA: bool>(m: &Mixture, s: &mut Scratch) {
    let d = m.d;
    let stride = m.stride();
    for comp in 0..m.k {
        // Nothing to add (see NEGLIGIBLE): far components cost only their E-step.
        if !s.active[comp] {
            continue;
        }
        let r = s.lw[comp];
        centre(&s.x, &m.means[comp * d..(comp + 1) * d], &mut s.diff);
        let lanes = &mut s.lanes[comp * stride..(comp + 1) * stride];
        add(&mut lanes[0], halve(&r));
        let mut p = 1 + d;
        for i in 0..d {
            let di = &s.diff[i];
            let mut rd = [0.0f64; BLOCK];
            for b in 0..BLOCK {
                rd[b] = r[b] * di[b];
            }
            add(&mut lanes[1 + i], halve(&rd));
            for dj in &s.diff[i..] {
                add(&mut lanes[p], halve_products::<FMA>(&rd, dj));
                p += 1;
            }
        }
    }
}

/// Partial sums kept in this many lanes (one AVX-512 register, two AVX2),
/// folded to one value per chunk.
const LANES: usize = 8;
const _: () = assert!(BLOCK == 64, "the halving below is written for 64 lanes");
const _: () = assert!(BLOCK.is_multiple_of(GROUP));

/// Lanes `l, l + 8, l + 16, ...` of `a` summed into lane `l`, as a tree.
#[inline(always)]
fn halve(a: &[f64; BLOCK]) -> [f64; LANES] {
    let mut h = [0.0f64; 32];
    for b in 0..32 {
        h[b] = a[b] + a[b + 32];
    }
    quarter(h)
}

/// [`halve`] of the lane-wise products `a_b c_b`: two chains of
/// multiply-adds over alternate groups of [`LANES`], then their sum.
#[inline(always)]
fn halve_products<const FMA: bool>(a: &[f64; BLOCK], c: &[f64; BLOCK]) -> [f64; LANES] {
    let (mut u, mut v) = ([0.0f64; LANES], [0.0f64; LANES]);
    for l in 0..LANES {
        u[l] = a[l] * c[l];
        v[l] = a[LANES + l] * c[LANES + l];
    }
    for g in (2 * LANES..BLOCK).step_by(2 * LANES) {
        for l in 0..LANES {
            u[l] = madd::<FMA>(a[g + l], c[g + l], u[l]);
            v[l] = madd::<FMA>(a[g + LANES + l], c[g + LANES + l], v[l]);
        }
    }
    for l in 0..LANES {
        u[l] += v[l];
    }
    u
}

#[inline(always)]
fn quarter(h: [f64; 32]) -> [f64; LANES] {
    let mut q = [0.0f64; 16];
    for b in 0..16 {
        q[b] = h[b] + h[b + 16];
    }
    let mut o = [0.0f64; LANES];
    for b in 0..LANES {
        o[b] = q[b] + q[b + LANES];
    }
    o
}

#[inline(always)]
fn add(row: &mut [f64; LANES], v: [f64; LANES]) {
    for l in 0..LANES {
        row[l] += v[l];
    }
}

/// The lanes of a partial sum added in a fixed order.
fn fold(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic numbers in [-1, 1).
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    /// K clusters in D dimensions, N points, and a starting mixture near them.
    fn problem(n: usize, k: usize, d: usize) -> (Vec<f64>, Mixture) {
        let centres: Vec<f64> = noise(k * d, 1).iter().map(|v| 4.0 * v).collect();
        let e = noise(n * d, 2);
        let x: Vec<f64> = (0..n * d)
            .map(|i| centres[(i / d % k) * d + i % d] + 0.7 * e[i])
            .collect();
        let means: Vec<f64> = centres
            .iter()
            .zip(noise(k * d, 3))
            .map(|(c, v)| c + 0.3 * v)
            .collect();
        let mut pc = vec![0.0; k * d * d];
        let off = noise(k * d * d, 4);
        for comp in 0..k {
            for i in 0..d {
                pc[comp * d * d + i * d + i] = 1.5 + 0.5 * off[comp * d * d + i * d + i];
                for j in i + 1..d {
                    pc[comp * d * d + i * d + j] = 0.3 * off[comp * d * d + i * d + j];
                }
            }
        }
        let w: Vec<f64> = (0..k).map(|c| 1.0 + c as f64).collect();
        let total: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|v| v / total).collect();
        (x, Mixture::new(&w, &means, &pc).unwrap())
    }

    /// scikit-learn's E and M steps written out plainly (two-pass covariance).
    fn reference(m: &Mixture, x: &[f64], reg: f64) -> (Vec<f64>, Step) {
        let (k, d) = (m.k, m.d);
        let n = x.len() / d;
        let mut lw = vec![0.0; n * k];
        let mut lpn = vec![0.0; n];
        for p in 0..n {
            for c in 0..k {
                let mut sq = 0.0;
                for j in 0..d {
                    let z: f64 = (0..d)
                        .map(|i| {
                            (x[p * d + i] - m.means[c * d + i]) * m.prec_t[c * d * d + j * d + i]
                        })
                        .sum();
                    sq += z * z;
                }
                lw[p * k + c] = m.log_norm[c] - 0.5 * sq;
            }
            let mx = lw[p * k..(p + 1) * k]
                .iter()
                .cloned()
                .fold(f64::NEG_INFINITY, f64::max);
            let s: f64 = lw[p * k..(p + 1) * k].iter().map(|v| (v - mx).exp()).sum();
            lpn[p] = mx + s.ln();
        }
        let resp: Vec<f64> = (0..n * k).map(|i| (lw[i] - lpn[i / k]).exp()).collect();
        let nk: Vec<f64> = (0..k)
            .map(|c| (0..n).map(|p| resp[p * k + c]).sum::<f64>() + COUNT_FLOOR)
            .collect();
        let total: f64 = nk.iter().sum();
        let mut means = vec![0.0; k * d];
        let mut covs = vec![0.0; k * d * d];
        for c in 0..k {
            for i in 0..d {
                means[c * d + i] =
                    (0..n).map(|p| resp[p * k + c] * x[p * d + i]).sum::<f64>() / nk[c];
            }
            for i in 0..d {
                for j in 0..d {
                    let v: f64 = (0..n)
                        .map(|p| {
                            resp[p * k + c]
                                * (x[p * d + i] - means[c * d + i])
                                * (x[p * d + j] - means[c * d + j])
                        })
                        .sum();
                    covs[c * d * d + i * d + j] = v / nk[c] + if i == j { reg } else { 0.0 };
                }
            }
        }
        let lb = lpn.iter().sum::<f64>() / n as f64;
        let step = Step {
            lower_bound: lb,
            weights: nk.iter().map(|v| v / total).collect(),
            means,
            covariances: covs,
            precisions_cholesky: vec![],
        };
        (lw, step)
    }

    fn worst(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
            / scale
    }

    #[test]
    fn step_matches_the_plain_formulas() {
        for (n, k, d) in [
            (1, 1, 1),
            (70, 3, 2),
            (CHUNK * 2 + 9, 4, 3),
            (90, 2, 4),
            (100, 3, 5),
            (300, 5, 6),
            (80, 2, 7),
            (150, 3, 8),
            (130, 2, 9),
            (200, 3, 11),
        ] {
            let (x, m) = problem(n, k, d);
            let step = m.em_step(&x, 1e-6).unwrap();
            let (_, want) = reference(&m, &x, 1e-6);
            // Same formulas, other order of the sums: rounding only (1e-15 seen).
            assert!(
                (step.lower_bound - want.lower_bound).abs()
                    < 1e-13 * want.lower_bound.abs().max(1.0)
            );
            assert!(worst(&step.weights, &want.weights) < 1e-12, "{n} {k} {d}");
            assert!(worst(&step.means, &want.means) < 1e-12, "{n} {k} {d}");
            assert!(
                worst(&step.covariances, &want.covariances) < 1e-12,
                "{n} {k} {d}"
            );
            // P P^T S = I for every component.
            for c in 0..k {
                let p = &step.precisions_cholesky[c * d * d..(c + 1) * d * d];
                let s = &step.covariances[c * d * d..(c + 1) * d * d];
                for i in 0..d {
                    for j in 0..d {
                        let v: f64 = (0..d)
                            .map(|a| {
                                (0..d).map(|b| p[i * d + b] * p[a * d + b]).sum::<f64>()
                                    * s[a * d + j]
                            })
                            .sum();
                        let want = if i == j { 1.0 } else { 0.0 };
                        assert!((v - want).abs() < 1e-10, "{v} at {i},{j}");
                    }
                    for j in 0..i {
                        assert_eq!(p[i * d + j], 0.0);
                    }
                }
            }
        }
    }

    #[test]
    fn components_far_from_whole_blocks_match_the_plain_formulas() {
        // Points ordered by cluster, clusters 30 apart: in most blocks all but
        // one component is negligible and skipped; blocks 1 and 3 straddle two
        // clusters.
        let (n, d) = (4 * BLOCK + 10, 2);
        let e = noise(n * d, 6);
        let x: Vec<f64> = (0..n * d)
            .map(|i| 30.0 * ((i / d) * 3 / n) as f64 + e[i])
            .collect();
        let means = [0.5, 0.0, 29.0, 31.0, 61.0, 60.0];
        let pc = [1.0, 0.2, 0.0, 1.1].repeat(3);
        let m = Mixture::new(&[0.3, 0.3, 0.4], &means, &pc).unwrap();
        let step = m.em_step(&x, 1e-6).unwrap();
        let (_, want) = reference(&m, &x, 1e-6);
        assert!((step.lower_bound - want.lower_bound).abs() < 1e-13 * want.lower_bound.abs());
        assert!(worst(&step.weights, &want.weights) < 1e-12);
        assert!(worst(&step.means, &want.means) < 1e-12);
        assert!(worst(&step.covariances, &want.covariances) < 1e-12);
    }

    #[test]
    fn log_prob_matches_the_plain_formulas() {
        let (x, m) = problem(CHUNK + 77, 4, 3);
        let (want, _) = reference(&m, &x, 0.0);
        let mut got = vec![0.0; want.len()];
        let mut norm = vec![0.0; x.len() / 3];
        m.log_prob(&x, &mut got, &mut norm).unwrap();
        assert!(worst(&got, &want) < 1e-13);
        for (p, &v) in norm.iter().enumerate() {
            let direct: f64 = got[p * 4..(p + 1) * 4]
                .iter()
                .map(|w| w.exp())
                .sum::<f64>()
                .ln();
            assert!((v - direct).abs() < 1e-12 * direct.abs().max(1.0));
        }
    }

    #[test]
    fn a_general_precision_factor_is_used_whole() {
        // P lower triangular instead of upper: the same precisions as its
        // upper-triangular counterpart give the same log-probabilities.
        let s: [f64; 4] = [2.0, 0.6, 0.6, 1.0]; // precision matrix
        let l11 = s[0].sqrt();
        let lower = [l11, 0.0, s[1] / l11, (s[3] - s[1] * s[1] / s[0]).sqrt()];
        let u22 = s[3].sqrt();
        let upper = [(s[0] - s[1] * s[1] / s[3]).sqrt(), s[1] / u22, 0.0, u22];
        let x = noise(2 * 50, 9);
        let run = |p: &[f64]| {
            let m = Mixture::new(&[1.0], &[0.1, -0.2], p).unwrap();
            let (mut w, mut nn) = (vec![0.0; 50], vec![0.0; 50]);
            m.log_prob(&x, &mut w, &mut nn).unwrap();
            w
        };
        assert!(worst(&run(&lower), &run(&upper)) < 1e-14);
    }

    #[test]
    fn every_simd_level_agrees() {
        let (x, m) = problem(CHUNK + 45, 5, 4);
        let run = |level: Simd| {
            let eval = eval_kernel(level);
            let mut acc = vec![0.0; 1 + m.k * m.stride()];
            m.chunk_sums(level, &x, &mut acc);
            let mut s = Scratch::new(&m, false);
            let mut w = vec![0.0; x.len() / m.d * m.k];
            let mut nn = vec![0.0; x.len() / m.d];
            for ((xb, wb), nb) in x
                .chunks(BLOCK * m.d)
                .zip(w.chunks_mut(BLOCK * m.k))
                .zip(nn.chunks_mut(BLOCK))
            {
                // SAFETY: only levels the CPU supports are run.
                unsafe { eval(&m, &mut s, xb, wb, nb) };
            }
            (acc, w, nn)
        };
        let want = run(Simd::Portable);
        for level in [Simd::Avx2Fma, Simd::Avx512] {
            if level > simd() {
                continue;
            }
            let got = run(level);
            // Fused and unfused multiply-adds round differently (3.6e-16 measured).
            assert!(worst(&got.0, &want.0) < 1e-14, "{level:?}");
            assert!(worst(&got.1, &want.1) < 1e-14, "{level:?}");
            assert!(worst(&got.2, &want.2) < 1e-14, "{level:?}");
        }
    }

    #[test]
    fn same_result_on_any_number_of_threads() {
        // Large enough for the pool (SHARE_MIN point-components).
        let (x, m) = problem(20 * CHUNK + 3, 12, 3);
        assert!(m.share(x.len() / 3));
        let on = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| m.em_step(&x, 1e-6).unwrap())
        };
        let one = on(1);
        for threads in [2, 3] {
            let many = on(threads);
            assert_eq!(one.lower_bound.to_bits(), many.lower_bound.to_bits());
            assert_eq!(one, many, "{threads} threads");
        }
    }

    #[test]
    fn far_points_and_empty_weights_stay_finite() {
        let (mut x, _) = problem(100, 2, 2);
        x[0] = 1e150;
        x[3] = -1e8;
        let m = Mixture::new(
            &[0.0, 1.0],
            &[0.0, 0.0, 3.0, 3.0],
            &[1.0, 0.0, 0.0, 1.0, 2.0, 0.5, 0.0, 2.0],
        )
        .unwrap();
        let (mut w, mut nn) = (vec![0.0; 200], vec![0.0; 100]);
        m.log_prob(&x, &mut w, &mut nn).unwrap();
        assert!(nn.iter().all(|v| v.is_finite()));
        // A component of weight zero has log weight -inf and no responsibility.
        assert!(w
            .chunks(2)
            .all(|p| p[0] == f64::NEG_INFINITY && p[1].is_finite()));
        let step = m.em_step(&x[4..], 1e-6).unwrap();
        assert!(step.weights[0] < 1e-14);
        assert!(step
            .means
            .iter()
            .chain(&step.covariances)
            .all(|v| v.is_finite()));
    }

    #[test]
    fn an_empty_component_is_an_error_naming_it() {
        // Component 1 sits 50 standard deviations from every point: it gets
        // no responsibility, so with reg_covar = 0 its covariance is zero
        // (scikit-learn fails there too, its responsibilities underflow).
        // A collapsed cluster is not enough: the 10 eps in the count moves
        // its mean off the points by 1e-15, leaving a variance of 1e-29.
        let x = noise(40, 5);
        let m = Mixture::new(
            &[0.5, 0.5],
            &[0.0, 0.0, 50.0, 50.0],
            &[1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0],
        )
        .unwrap();
        let err = m.em_step(&x, 0.0).unwrap_err();
        assert!(
            matches!(
                err,
                Error::NotPositiveDefinite {
                    name: "covariances",
                    component: 1,
                    ..
                }
            ),
            "{err}"
        );
        assert!(m.em_step(&x, 1e-6).is_ok());
    }

    #[test]
    fn bad_arguments_are_errors() {
        let pc = [1.0, 0.0, 0.0, 1.0];
        assert!(Mixture::new(&[], &[], &[]).is_err());
        assert!(Mixture::new(&[1.0], &[0.0, 0.0], &pc[..3]).is_err());
        assert!(Mixture::new(&[-1.0], &[0.0, 0.0], &pc).is_err());
        assert!(Mixture::new(&[0.0], &[0.0, 0.0], &pc).is_err());
        assert!(Mixture::new(&[1.0], &[f64::NAN, 0.0], &pc).is_err());
        assert!(matches!(
            Mixture::new(&[1.0], &[0.0, 0.0], &[1.0, 0.0, 0.0, 0.0]),
            Err(Error::NotPositiveDefinite {
                name: "precisions_cholesky",
                component: 0,
                ..
            })
        ));
        let m = Mixture::new(&[1.0], &[0.0, 0.0], &pc).unwrap();
        assert!(m.em_step(&[1.0, f64::NAN], 0.0).is_err());
        assert!(m.em_step(&[1.0, 2.0, 3.0], 0.0).is_err());
        assert!(m.em_step(&[], 0.0).is_err());
        assert!(m.em_step(&[1.0, 2.0], -1.0).is_err());
        assert!(m.em_step(&[1.0, 2.0], f64::NAN).is_err());
        let (mut w, mut nn) = (vec![0.0; 1], vec![0.0; 2]);
        assert!(m.log_prob(&[1.0, 2.0], &mut w, &mut nn).is_err());
    }
}
