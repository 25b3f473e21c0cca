//! Gaussian mixture regression (GMR).
//!
//! For a GMM over `[input; output]` with priors `pi_k`, means `mu_k` and
//! covariances `S_k`, the conditional density of the output given a query
//! `q` is again a mixture:
//!
//! ```text
//! h_k(q)  = pi_k N(q | mu_k^I, S_k^II) / sum_j pi_j N(q | mu_j^I, S_j^II)
//! m_k(q)  = mu_k^O + S_k^OI (S_k^II)^-1 (q - mu_k^I)
//! C_k     = S_k^OO - S_k^OI (S_k^II)^-1 S_k^IO
//! mean(q) = sum_k h_k m_k
//! cov(q)  = sum_k h_k (C_k + (m_k - mean)(m_k - mean)^T)   (moment matching)
//!         | sum_k h_k^2 C_k                                 (the paper's form)
//! ```
//!
//! Everything that depends only on the model (Cholesky factors, regression
//! matrices, conditional covariances, log normalisers) is computed once in
//! [`Conditional::new`]; evaluation then costs `O(K (d_in^2 + d_out d_in))`
//! per query, independent of the training-set size.
//!
//! Evaluation works on blocks of [`BLOCK`] queries stored as structure of
//! arrays, with the point loop innermost so that it vectorises (including the
//! exponential, see [`exp_nonpositive`]), compiled for AVX-512, AVX2/FMA and
//! portable code and chosen at run time. Responsibilities are computed in the
//! log domain and shifted by their maximum: a query far from every component
//! still gets finite weights that sum to one. A block's outputs are gathered
//! in their final layout and written in one pass, past the caches when the
//! output is large.

use std::mem::MaybeUninit;

use crate::parallel::for_each_item;

use crate::dense::{cholesky, half_log_2pi, lower_inverse};
use crate::error::{check_finite, check_len, invalid, Error, Result};

/// Queries processed together; the inner loops run over this many points.
pub const BLOCK: usize = 64;
/// Queries per task handed to one thread.
const CHUNK: usize = 1024;
/// Outputs at least this large (bytes) are written past the caches: they
/// cannot stay cached anyway, and an ordinary store that misses first reads
/// its line from memory, doubling the traffic.
const STREAM_BYTES: usize = 8 << 20;

/// How the output covariance is combined from the components.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CovarianceMode {
    /// Law of total covariance: exact covariance of the conditional mixture.
    MomentMatching,
    /// `sum_k h_k^2 C_k`, the form used by Malekzadeh et al. (2014).
    SquaredWeights,
}

/// A GMM conditioned on a subset of its dimensions, ready for evaluation.
#[derive(Debug, Clone)]
pub struct Conditional {
    k: usize,
    d_in: usize,
    d_out: usize,
    /// `ln pi_k - ln det(L_k) - d_in/2 ln(2 pi)` with normalised priors.
    log_norm: Vec<f64>,
    /// `mu_k^I`, shape (K, d_in).
    mu_in: Vec<f64>,
    /// Inverse Cholesky factor of `S_k^II` (lower triangular), (K, d_in, d_in).
    chol_inv: Vec<f64>,
    /// Regression matrix `S_k^OI (S_k^II)^-1`, (K, d_out, d_in).
    regression: Vec<f64>,
    /// Intercept `mu_k^O - A_k mu_k^I`, (K, d_out).
    intercept: Vec<f64>,
    /// Conditional covariance `C_k`, (K, d_out, d_out).
    cond_cov: Vec<f64>,
    /// Upper-triangle entries `(o1, o2)`, `o1 <= o2`, of an output covariance.
    pairs: Vec<(usize, usize)>,
}

impl Conditional {
    /// Precompute the conditional model.
    ///
    /// `priors` has K values, `means` K x D, `covariances` K x D x D (row
    /// major); `in_dims` and `out_dims` index into the D dimensions and must
    /// be disjoint.
    pub fn new(
        priors: &[f64],
        means: &[f64],
        covariances: &[f64],
        in_dims: &[usize],
        out_dims: &[usize],
    ) -> Result<Self> {
        let k = priors.len();
        if k == 0 {
            return Err(invalid("priors", "needs at least one component"));
        }
        if !means.len().is_multiple_of(k) || means.is_empty() {
            return Err(invalid(
                "means",
                format!("expected K x D values with K = {k}, got {}", means.len()),
            ));
        }
        let d = means.len() / k;
        check_len("covariances", covariances.len(), k * d * d)?;
        check_finite("priors", priors)?;
        check_finite("means", means)?;
        check_finite("covariances", covariances)?;
        if priors.iter().any(|&p| p < 0.0) {
            return Err(invalid("priors", "must be non-negative"));
        }
        // Normalise by the largest prior first: the sum of priors near
        // f64::MAX would overflow.
        let largest = priors.iter().fold(0.0f64, |a, &b| a.max(b));
        if largest <= 0.0 {
            return Err(invalid("priors", "must not all be zero"));
        }
        let total: f64 = priors.iter().map(|p| p / largest).sum();
        if in_dims.is_empty() {
            return Err(invalid("in_dims", "needs at least one input dimension"));
        }
        if out_dims.is_empty() {
            return Err(invalid("out_dims", "needs at least one output dimension"));
        }
        for (name, dims) in [("in_dims", in_dims), ("out_dims", out_dims)] {
            if let Some(&bad) = dims.iter().find(|&&i| i >= d) {
                return Err(invalid(
                    name,
                    format!("index {bad} out of range for D = {d}"),
                ));
            }
            for (a, &i) in dims.iter().enumerate() {
                if dims[..a].contains(&i) {
                    return Err(invalid(name, format!("index {i} repeated")));
                }
            }
        }
        if let Some(&i) = in_dims.iter().find(|i| out_dims.contains(i)) {
            return Err(invalid(
                "out_dims",
                format!("index {i} is also an input dimension"),
            ));
        }
        let (d_in, d_out) = (in_dims.len(), out_dims.len());
        let mut c = Conditional {
            k,
            d_in,
            d_out,
            log_norm: Vec::with_capacity(k),
            mu_in: Vec::with_capacity(k * d_in),
            chol_inv: Vec::with_capacity(k * d_in * d_in),
            regression: Vec::with_capacity(k * d_out * d_in),
            intercept: Vec::with_capacity(k * d_out),
            cond_cov: Vec::with_capacity(k * d_out * d_out),
            pairs: (0..d_out)
                .flat_map(|o1| (o1..d_out).map(move |o2| (o1, o2)))
                .collect(),
        };
        let half_log_2pi = half_log_2pi();
        // Small dense algebra by hand, in buffers shared by the components:
        // a rollout builds one of these per policy, and nalgebra's dynamic
        // matrices cost dozens of allocations each time.
        let not_pd = |comp| Error::NotPositiveDefinite {
            name: "covariances",
            component: comp,
            reason: "input block".into(),
        };
        let mut l = vec![0.0; d_in * d_in]; // Cholesky factor of S_II, lower
        let mut a_t = vec![0.0; d_in * d_out]; // S_II^-1 S_IO
        let mut cc = vec![0.0; d_out * d_out];
        for comp in 0..k {
            let mu = &means[comp * d..(comp + 1) * d];
            let cov = &covariances[comp * d * d..(comp + 1) * d * d];
            let at = |r: usize, q: usize| cov[r * d + q];
            let largest = cov.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let asymmetry = (0..d)
                .flat_map(|r| (0..r).map(move |q| (r, q)))
                .fold(0.0f64, |m, (r, q)| m.max((at(r, q) - at(q, r)).abs()));
            if asymmetry > 1e-10 * largest.max(f64::MIN_POSITIVE) {
                return Err(invalid(
                    "covariances",
                    format!("component {comp} is not symmetric"),
                ));
            }
            // S_II = L L^T, from the lower triangle.
            if !cholesky(d_in, |r, q| at(in_dims[r], in_dims[q]), &mut l) {
                return Err(not_pd(comp));
            }
            let log_det_half: f64 = (0..d_in).map(|i| l[i * d_in + i].ln()).sum();
            // A^T = S_II^-1 S_IO: forward, then backward substitution.
            for o in 0..d_out {
                for r in 0..d_in {
                    let mut v = at(in_dims[r], out_dims[o]);
                    for p in 0..r {
                        v -= l[r * d_in + p] * a_t[p * d_out + o];
                    }
                    a_t[r * d_out + o] = v / l[r * d_in + r];
                }
                for r in (0..d_in).rev() {
                    let mut v = a_t[r * d_out + o];
                    for p in r + 1..d_in {
                        v -= l[p * d_in + r] * a_t[p * d_out + o];
                    }
                    a_t[r * d_out + o] = v / l[r * d_in + r];
                }
            }
            // C = S_OO - A S_IO, symmetrised.
            for o1 in 0..d_out {
                for o2 in 0..d_out {
                    let explained: f64 = (0..d_in)
                        .map(|r| a_t[r * d_out + o1] * at(in_dims[r], out_dims[o2]))
                        .sum();
                    cc[o1 * d_out + o2] = at(out_dims[o1], out_dims[o2]) - explained;
                }
            }

            c.log_norm
                .push((priors[comp] / total).ln() - log_det_half - d_in as f64 * half_log_2pi);
            c.mu_in.extend(in_dims.iter().map(|&i| mu[i]));
            // L^-1 (lower triangular; the upper triangle stays zero).
            let start = c.chol_inv.len();
            c.chol_inv.resize(start + d_in * d_in, 0.0);
            lower_inverse(d_in, &l, &mut c.chol_inv[start..]);
            for o in 0..d_out {
                c.regression.extend((0..d_in).map(|r| a_t[r * d_out + o]));
            }
            for o in 0..d_out {
                let explained: f64 = (0..d_in).map(|r| a_t[r * d_out + o] * mu[in_dims[r]]).sum();
                c.intercept.push(mu[out_dims[o]] - explained);
            }
            for o1 in 0..d_out {
                for o2 in 0..d_out {
                    let v = 0.5 * (cc[o1 * d_out + o2] + cc[o2 * d_out + o1]);
                    c.cond_cov.push(v);
                }
            }
        }
        Ok(c)
    }

    /// Number of components.
    pub fn n_components(&self) -> usize {
        self.k
    }

    /// Number of input dimensions.
    pub fn n_inputs(&self) -> usize {
        self.d_in
    }

    /// Number of output dimensions.
    pub fn n_outputs(&self) -> usize {
        self.d_out
    }

    /// Evaluate the conditional mean (and optionally covariance) at `x`.
    ///
    /// `x` holds N x d_in queries (row major); `mean` receives N x d_out
    /// values and `cov`, when given, N x d_out x d_out.
    pub fn predict(
        &self,
        x: &[f64],
        mean: &mut [f64],
        cov: Option<(&mut [f64], CovarianceMode)>,
    ) -> Result<()> {
        self.predict_with(
            simd(),
            x,
            as_uninit(mean),
            cov.map(|(c, m)| (as_uninit(c), m)),
        )
    }

    /// [`Conditional::predict`] into buffers that need not be initialised
    /// (say `Vec::spare_capacity_mut`): on success every value of `mean`
    /// and `cov` has been written. Saves a large output the pass that would
    /// zero it first.
    pub fn predict_into(
        &self,
        x: &[f64],
        mean: &mut [MaybeUninit<f64>],
        cov: Option<(&mut [MaybeUninit<f64>], CovarianceMode)>,
    ) -> Result<()> {
        self.predict_with(simd(), x, mean, cov)
    }

    /// [`Conditional::predict_into`] with the kernel of `level`, which the
    /// CPU must support.
    fn predict_with(
        &self,
        level: Simd,
        x: &[f64],
        mean: &mut [MaybeUninit<f64>],
        cov: Option<(&mut [MaybeUninit<f64>], CovarianceMode)>,
    ) -> Result<()> {
        if !x.len().is_multiple_of(self.d_in) {
            return Err(invalid(
                "x",
                format!("expected N x {} values, got {}", self.d_in, x.len()),
            ));
        }
        let n = x.len() / self.d_in;
        check_len("mean", mean.len(), n * self.d_out)?;
        check_finite("x", x)?;
        let (d_in, d_out) = (self.d_in, self.d_out);
        let kernel = block_kernel(level);
        let w = if cov.is_some() { d_out * d_out } else { 0 };
        let stream = n.saturating_mul(d_out + w).saturating_mul(8) >= STREAM_BYTES;
        if let Some((c, _)) = &cov {
            check_len("cov", c.len(), n * w)?;
        }
        // Chunks of CHUNK queries, each handed whole to one thread.
        let mut covs = cov.map(|(c, mode)| (c.chunks_mut(CHUNK * w.max(1)), mode));
        let chunks: Vec<_> = x
            .chunks(CHUNK * d_in)
            .zip(mean.chunks_mut(CHUNK * d_out))
            .map(|(xc, mc)| {
                let cc = covs
                    .as_mut()
                    .map(|(it, mode)| (it.next().unwrap_or_default(), *mode));
                (xc, mc, cc)
            })
            .collect();
        // About 2 ns per query and component on one thread: from 1e5 of
        // them (0.2 ms) the pool is worth waking.
        let share = n.saturating_mul(self.k) >= 100_000;
        for_each_item(chunks, share, |(xc, mc, cc)| {
            self.run_chunk(kernel, stream, xc, mc, cc)
        });
        Ok(())
    }

    /// Responsibilities `h_k(q)` for N queries, written as N x K.
    pub fn responsibilities(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        if !x.len().is_multiple_of(self.d_in) {
            return Err(invalid(
                "x",
                format!("expected N x {} values, got {}", self.d_in, x.len()),
            ));
        }
        let n = x.len() / self.d_in;
        check_len("out", out.len(), n * self.k)?;
        check_finite("x", x)?;
        let mut s = Scratch::new(self, false);
        for (xb, ob) in x
            .chunks(BLOCK * self.d_in)
            .zip(out.chunks_mut(BLOCK * self.k))
        {
            let nb = xb.len() / self.d_in;
            transpose(xb, &mut s.q);
            log_weights::<false>(self, &mut s);
            normalise::<false>(&mut s);
            for b in 0..nb {
                for comp in 0..self.k {
                    ob[b * self.k + comp] = s.h[comp][b];
                }
            }
        }
        Ok(())
    }

    fn run_chunk(
        &self,
        kernel: BlockFn,
        stream: bool,
        x: &[f64],
        mean: &mut [MaybeUninit<f64>],
        mut cov: Option<(&mut [MaybeUninit<f64>], CovarianceMode)>,
    ) {
        let mut s = Scratch::new(self, cov.is_some());
        s.stream = stream;
        let (d_in, d_out) = (self.d_in, self.d_out);
        for (i, xb) in x.chunks(BLOCK * d_in).enumerate() {
            let nb = xb.len() / d_in;
            let mb = &mut mean[i * BLOCK * d_out..i * BLOCK * d_out + nb * d_out];
            let cb = cov.as_mut().map(|(c, mode)| {
                let w = d_out * d_out;
                (&mut c[i * BLOCK * w..i * BLOCK * w + nb * w], *mode)
            });
            // SAFETY: `block_kernel` only returns an AVX2 or AVX-512 variant after
            // checking at run time that the CPU supports those features.
            unsafe { kernel(self, &mut s, xb, nb, mb, cb) };
        }
        if stream {
            store_fence();
        }
    }
}

/// Queries laid out once in blocks of [`BLOCK`] (structure of arrays), for a
/// grid that many models are evaluated on (the rollouts).
#[derive(Debug, Clone)]
pub struct Blocks {
    d_in: usize,
    n: usize,
    rows: Vec<[f64; BLOCK]>,
}

impl Blocks {
    /// Arrange N x d_in queries (row major); the last block is padded with
    /// the last query.
    pub fn new(x: &[f64], d_in: usize) -> Result<Self> {
        if d_in == 0 || x.is_empty() || !x.len().is_multiple_of(d_in) {
            return Err(invalid(
                "x",
                format!("expected N >= 1 x {d_in} values, got {}", x.len()),
            ));
        }
        check_finite("x", x)?;
        let n = x.len() / d_in;
        let mut rows = vec![[0.0; BLOCK]; n.div_ceil(BLOCK) * d_in];
        for (xb, rb) in x.chunks(BLOCK * d_in).zip(rows.chunks_exact_mut(d_in)) {
            transpose(xb, rb);
        }
        Ok(Blocks { d_in, n, rows })
    }

    /// Number of queries.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no queries (never: [`Blocks::new`] refuses that).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

impl Conditional {
    /// Responsibilities and conditional mean of every block of `q`, handed
    /// to `f(first_query, n_valid, weights, mean)` with `weights` the K rows
    /// `h_k` and `mean` the d_out output rows of [`BLOCK`] lanes (lanes past
    /// `n_valid` are padding). Runs on the calling thread.
    pub fn for_each_block(
        &self,
        q: &Blocks,
        mut f: impl FnMut(usize, usize, &[[f64; BLOCK]], &[[f64; BLOCK]]),
    ) -> Result<()> {
        if q.d_in != self.d_in {
            return Err(invalid(
                "x",
                format!(
                    "blocks hold {} inputs, the model takes {}",
                    q.d_in, self.d_in
                ),
            ));
        }
        let kernel = rows_kernel(simd());
        let mut s = Scratch::new(self, false);
        for (i, rows) in q.rows.chunks_exact(self.d_in).enumerate() {
            s.q.copy_from_slice(rows);
            // SAFETY: `rows_kernel` only returns an AVX2 or AVX-512 variant after
            // checking at run time that the CPU supports those features.
            unsafe { kernel(self, &mut s) };
            let first = i * BLOCK;
            f(first, BLOCK.min(q.n - first), &s.h, &s.mean);
        }
        Ok(())
    }
}

/// Per-thread buffers for one block, allocated once per chunk.
///
/// The arithmetic itself works on stack arrays (see [`block`]): LLVM cannot
/// prove that two heap rows do not overlap, and would not vectorise loops
/// that read one and write another.
struct Scratch {
    q: Vec<[f64; BLOCK]>,
    h: Vec<[f64; BLOCK]>,
    mean: Vec<[f64; BLOCK]>,
    /// Deviations `m_k - mean` of every component, K x d_out rows; only when
    /// a covariance is asked for.
    dev: Vec<[f64; BLOCK]>,
    /// Upper-triangle covariance entries before they are scattered out.
    pair: Vec<[f64; BLOCK]>,
    /// One block of output in its final (row-major) layout, gathered here
    /// and then written out in one sequential pass.
    stage: Vec<f64>,
    /// Whether that pass bypasses the caches (see [`STREAM_BYTES`]).
    stream: bool,
}

impl Scratch {
    fn new(c: &Conditional, with_cov: bool) -> Self {
        Scratch {
            q: vec![[0.0; BLOCK]; c.d_in],
            h: vec![[0.0; BLOCK]; c.k],
            mean: vec![[0.0; BLOCK]; c.d_out],
            dev: vec![[0.0; BLOCK]; if with_cov { c.k * c.d_out } else { 0 }],
            pair: vec![[0.0; BLOCK]; if with_cov { c.pairs.len() } else { 0 }],
            stage: vec![0.0; BLOCK * if with_cov { c.d_out * c.d_out } else { c.d_out }],
            stream: false,
        }
    }
}

/// Up to [`BLOCK`] queries `xb` (row major, `rows.len()` inputs each) into
/// structure-of-arrays rows; padding lanes repeat the last query so that
/// they stay finite.
pub(crate) fn transpose(xb: &[f64], rows: &mut [[f64; BLOCK]]) {
    let d_in = rows.len();
    let nb = xb.len() / d_in;
    for (i, row) in rows.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            *v = xb[b.min(nb - 1) * d_in + i];
        }
    }
}

type RowsFn = unsafe fn(&Conditional, &mut Scratch);

type BlockFn = unsafe fn(
    &Conditional,
    &mut Scratch,
    &[f64],
    usize,
    &mut [MaybeUninit<f64>],
    Option<(&mut [MaybeUninit<f64>], CovarianceMode)>,
);

/// Levels of SIMD the kernels are compiled for, in order: a CPU that has
/// one level has every level below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Simd {
    Portable,
    Avx2Fma,
    Avx512,
}

/// The widest level this CPU offers, checked once.
pub(crate) fn simd() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        static LEVEL: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
        *LEVEL.get_or_init(|| {
            let avx2 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
                Simd::Avx512
            } else if avx2 {
                Simd::Avx2Fma
            } else {
                Simd::Portable
            }
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Simd::Portable
    }
}

/// The portable, AVX2/FMA and AVX-512 entry points of a kernel generic over
/// FMA (the same code, compiled three times), and `$dispatch(level)`, the
/// entry point of a level.
macro_rules! simd_variants {
    ($kernel:ident => $dispatch:ident -> $fn_ty:ty: $portable:ident, $avx2:ident, $avx512:ident;
     ($($arg:ident: $ty:ty),*)) => {
        fn $dispatch(level: Simd) -> $fn_ty {
            #[cfg(target_arch = "x86_64")]
            match level {
                Simd::Avx512 => return $avx512,
                Simd::Avx2Fma => return $avx2,
                Simd::Portable => {}
            }
            let _ = level;
            $portable
        }

        unsafe fn $portable($($arg: $ty),*) {
            $kernel::<false>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $avx2($($arg: $ty),*) {
            $kernel::<true>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn $avx512($($arg: $ty),*) {
            $kernel::<true>($($arg),*)
        }
    };
}

// The EM kernels (`em.rs`) are compiled the same way.
pub(crate) use simd_variants;

simd_variants!(mean_rows => rows_kernel -> RowsFn: rows_portable, rows_avx2, rows_avx512;
    (c: &Conditional, s: &mut Scratch));
simd_variants!(block => block_kernel -> BlockFn: block_portable, block_avx2, block_avx512; (
    c: &Conditional,
    s: &mut Scratch,
    xb: &[f64],
    nb: usize,
    mean: &mut [MaybeUninit<f64>],
    cov: Option<(&mut [MaybeUninit<f64>], CovarianceMode)>
));

/// `a * b + c`, fused where the caller was compiled with FMA.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `exp(x)` for `x <= 0`, branch-free so that it vectorises.
///
/// Range reduction `x = n ln 2 + r`, `|r| <= ln 2 / 2`, then a degree-12
/// Taylor polynomial (truncation error below 2e-16 relative) and `2^n` built
/// from the exponent bits. Arguments below -708 are clamped: their weight
/// (about 1e-308) is negligible next to the largest term, which is 1.
#[inline(always)]
pub fn exp_nonpositive<const FMA: bool>(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 * 2^52: adding it rounds to the nearest integer.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const C: [f64; 13] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362880.0,
        1.0 / 3628800.0,
        1.0 / 39916800.0,
        1.0 / 479001600.0,
    ];
    let x = if x > -708.0 { x } else { -708.0 };
    let t = madd::<FMA>(x, std::f64::consts::LOG2_E, SHIFT);
    let n = t - SHIFT;
    let r = madd::<FMA>(-n, LN2_LO, madd::<FMA>(-n, LN2_HI, x));
    let mut p = C[12];
    for &ci in C[..12].iter().rev() {
        p = madd::<FMA>(p, r, ci);
    }
    let ni = t.to_bits() as i64 - SHIFT.to_bits() as i64;
    p * f64::from_bits(((ni + 1023) << 52) as u64)
}

/// Log of `pi_k N(q | mu_k^I, S_k^II)` for every component and lane, into `s.h`.
#[inline(always)]
fn log_weights<const FMA: bool>(c: &Conditional, s: &mut Scratch) {
    let d_in = c.d_in;
    for comp in 0..c.k {
        let mu = &c.mu_in[comp * d_in..(comp + 1) * d_in];
        let li = &c.chol_inv[comp * d_in * d_in..(comp + 1) * d_in * d_in];
        let mut sq = [0.0f64; BLOCK];
        for r in 0..d_in {
            let mut z = [0.0f64; BLOCK];
            for q in 0..=r {
                let (l, m, qq) = (li[r * d_in + q], mu[q], &s.q[q]);
                for b in 0..BLOCK {
                    z[b] = madd::<FMA>(l, qq[b] - m, z[b]);
                }
            }
            for b in 0..BLOCK {
                sq[b] = madd::<FMA>(z[b], z[b], sq[b]);
            }
        }
        let ln = c.log_norm[comp];
        let mut h = [0.0f64; BLOCK];
        for b in 0..BLOCK {
            // Cap the distance so that absurdly far queries stay finite.
            h[b] = madd::<FMA>(-0.5, sq[b].min(1e300), ln);
        }
        s.h[comp] = h;
    }
}

/// Turn the log weights in `s.h` into responsibilities that sum to one.
#[inline(always)]
fn normalise<const FMA: bool>(s: &mut Scratch) {
    let mut max = [f64::NEG_INFINITY; BLOCK];
    for h in &s.h {
        for b in 0..BLOCK {
            max[b] = if h[b] > max[b] { h[b] } else { max[b] };
        }
    }
    let mut sum = [0.0f64; BLOCK];
    for row in s.h.iter_mut() {
        let mut h = *row;
        for b in 0..BLOCK {
            h[b] = exp_nonpositive::<FMA>(h[b] - max[b]);
            sum[b] += h[b];
        }
        *row = h;
    }
    for v in sum.iter_mut() {
        *v = 1.0 / *v;
    }
    for row in s.h.iter_mut() {
        let mut h = *row;
        for b in 0..BLOCK {
            h[b] *= sum[b];
        }
        *row = h;
    }
}

/// Output `o` of component `comp`'s regression, `m_k(q)_o`, for every lane.
#[inline(always)]
fn component_row<const FMA: bool>(
    c: &Conditional,
    comp: usize,
    o: usize,
    q: &[[f64; BLOCK]],
) -> [f64; BLOCK] {
    let (d_in, d_out) = (c.d_in, c.d_out);
    let a = &c.regression[(comp * d_out + o) * d_in..(comp * d_out + o + 1) * d_in];
    let mut row = [c.intercept[comp * d_out + o]; BLOCK];
    for (ai, qi) in a.iter().zip(q) {
        for b in 0..BLOCK {
            row[b] = madd::<FMA>(*ai, qi[b], row[b]);
        }
    }
    row
}

/// Responsibilities and conditional mean of the queries in `s.q`, into `s.h`
/// and `s.mean` (structure of arrays).
#[inline(always)]
fn mean_rows<const FMA: bool>(c: &Conditional, s: &mut Scratch) {
    log_weights::<FMA>(c, s);
    normalise::<FMA>(s);
    for o in 0..c.d_out {
        let mut acc = [0.0f64; BLOCK];
        for comp in 0..c.k {
            let m = component_row::<FMA>(c, comp, o, &s.q);
            let h = &s.h[comp];
            for b in 0..BLOCK {
                acc[b] = madd::<FMA>(h[b], m[b], acc[b]);
            }
        }
        s.mean[o] = acc;
    }
}

#[inline(always)]
fn block<const FMA: bool>(
    c: &Conditional,
    s: &mut Scratch,
    xb: &[f64],
    nb: usize,
    mean: &mut [MaybeUninit<f64>],
    cov: Option<(&mut [MaybeUninit<f64>], CovarianceMode)>,
) {
    let (k, d_out) = (c.k, c.d_out);
    transpose(xb, &mut s.q);
    let moment = matches!(cov, Some((_, CovarianceMode::MomentMatching)));
    if moment {
        // Component means kept for the spread term, each computed once, in a
        // loop of its own: a store inside the accumulation below would stop
        // it from vectorising.
        log_weights::<FMA>(c, s);
        normalise::<FMA>(s);
        for comp in 0..k {
            for o in 0..d_out {
                s.dev[comp * d_out + o] = component_row::<FMA>(c, comp, o, &s.q);
            }
        }
        for o in 0..d_out {
            let mut acc = [0.0f64; BLOCK];
            for comp in 0..k {
                let (h, m) = (s.h[comp], s.dev[comp * d_out + o]);
                for b in 0..BLOCK {
                    acc[b] = madd::<FMA>(h[b], m[b], acc[b]);
                }
            }
            s.mean[o] = acc;
        }
    } else {
        mean_rows::<FMA>(c, s);
    }
    for (o, row) in s.mean.iter().enumerate() {
        for (v, out) in row.iter().zip(s.stage.chunks_exact_mut(d_out)) {
            out[o] = *v;
        }
    }
    store(mean, &s.stage[..nb * d_out], s.stream);

    let Some((cov, mode)) = cov else { return };
    let w = d_out * d_out;
    if moment {
        // Deviations from the mixture mean. Centred: no cancellation in the
        // spread term.
        for comp in 0..k {
            for o in 0..d_out {
                let (mut e, centre) = (s.dev[comp * d_out + o], s.mean[o]);
                for b in 0..BLOCK {
                    e[b] -= centre[b];
                }
                s.dev[comp * d_out + o] = e;
            }
        }
    }
    // Entry by entry, the sum over components in a local accumulator kept
    // apart from the strided stores: mixed into one loop, LLVM shuffled the
    // accumulator through the stack lane by lane.
    for (p, &(o1, o2)) in c.pairs.iter().enumerate() {
        s.pair[p] = match mode {
            CovarianceMode::SquaredWeights => cov_entry::<FMA, false>(c, s, o1, o2),
            CovarianceMode::MomentMatching => cov_entry::<FMA, true>(c, s, o1, o2),
        };
    }
    for (row, &(o1, o2)) in s.pair.iter().zip(&c.pairs) {
        let (upper, lower) = (o1 * d_out + o2, o2 * d_out + o1);
        assert!(upper < w && lower < w);
        for (v, out) in row.iter().zip(s.stage.chunks_exact_mut(w)) {
            out[upper] = *v;
            out[lower] = *v;
        }
    }
    store(cov, &s.stage[..nb * w], s.stream);
}

/// `v` as a buffer to be written; the kernels only ever write initialised
/// values into it.
fn as_uninit(v: &mut [f64]) -> &mut [MaybeUninit<f64>] {
    // SAFETY: `MaybeUninit<f64>` has the layout of `f64`, and nothing
    // writes an uninitialised value through the result.
    unsafe { &mut *(v as *mut [f64] as *mut [MaybeUninit<f64>]) }
}

/// Copy `src` into `dst`; with `stream`, by non-temporal stores, which the
/// caller must follow with [`store_fence`] before the data is read.
#[inline(always)]
fn store(dst: &mut [MaybeUninit<f64>], src: &[f64], stream: bool) {
    #[cfg(target_arch = "x86_64")]
    if stream {
        use std::arch::x86_64::{_mm_loadu_pd, _mm_stream_pd};
        // One value first if `dst` is not 16-byte aligned (it is 8-byte).
        let head = ((dst.as_ptr() as usize / 8) % 2).min(dst.len());
        copy(&mut dst[..head], &src[..head]);
        let (dst, src) = (&mut dst[head..], &src[head..]);
        let mut pairs = dst.chunks_exact_mut(2);
        for (d, v) in (&mut pairs).zip(src.chunks_exact(2)) {
            // SAFETY: SSE2 is part of x86_64; `d` holds two values and is
            // 16-byte aligned, `v` holds two values.
            unsafe { _mm_stream_pd(d.as_mut_ptr() as *mut f64, _mm_loadu_pd(v.as_ptr())) };
        }
        let tail = pairs.into_remainder();
        let n = tail.len();
        copy(tail, &src[src.len() - n..]);
        return;
    }
    let _ = stream;
    copy(dst, src);
}

#[inline(always)]
fn copy(dst: &mut [MaybeUninit<f64>], src: &[f64]) {
    for (d, v) in dst.iter_mut().zip(src) {
        d.write(*v);
    }
}

/// Order this thread's non-temporal stores before anything it does next.
fn store_fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of x86_64.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}

/// Entry `(o1, o2)` of the output covariance: with `MOMENT`,
/// `sum_k h_k (C_k + d_k d_k^T)`, `d_k = m_k - mean`; otherwise
/// `sum_k h_k^2 C_k`.
#[inline(always)]
fn cov_entry<const FMA: bool, const MOMENT: bool>(
    c: &Conditional,
    s: &Scratch,
    o1: usize,
    o2: usize,
) -> [f64; BLOCK] {
    let (d_out, w) = (c.d_out, c.d_out * c.d_out);
    let mut acc = [0.0f64; BLOCK];
    for comp in 0..c.k {
        // Rows copied into locals: read through references, LLVM left this
        // loop scalar.
        let (c12, h) = (c.cond_cov[comp * w + o1 * d_out + o2], s.h[comp]);
        if MOMENT {
            let (d1, d2) = (s.dev[comp * d_out + o1], s.dev[comp * d_out + o2]);
            for b in 0..BLOCK {
                acc[b] = madd::<FMA>(h[b], madd::<FMA>(d1[b], d2[b], c12), acc[b]);
            }
        } else {
            for b in 0..BLOCK {
                acc[b] = madd::<FMA>(h[b] * h[b], c12, acc[b]);
            }
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_std() {
        for i in 0..20000 {
            let x = -745.0 * (i as f64 / 20000.0);
            let want = x.max(-708.0).exp();
            for got in [exp_nonpositive::<false>(x), exp_nonpositive::<true>(x)] {
                assert!(
                    ((got - want) / want).abs() < 4e-16,
                    "x={x} got={got} want={want}"
                );
            }
        }
        assert_eq!(exp_nonpositive::<false>(0.0), 1.0);
    }

    fn one_d_model() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        // Two components over [x, y] with y = 2x + 1 and y = -x.
        let priors = vec![0.3, 0.7];
        let means = vec![0.0, 1.0, 3.0, -3.0];
        let covs = vec![1.0, 2.0, 2.0, 4.5, 0.5, -0.5, -0.5, 1.0];
        (priors, means, covs)
    }

    #[test]
    fn single_component_is_linear_regression() {
        let c = Conditional::new(&[1.0], &[0.0, 1.0], &[1.0, 2.0, 2.0, 4.5], &[0], &[1]).unwrap();
        let x = [-2.0, 0.5, 3.0];
        let mut m = [0.0; 3];
        let mut v = [0.0; 3];
        c.predict(&x, &mut m, Some((&mut v, CovarianceMode::MomentMatching)))
            .unwrap();
        for (xi, mi) in x.iter().zip(m) {
            assert!((mi - (1.0 + 2.0 * xi)).abs() < 1e-14);
        }
        for vi in v {
            assert!((vi - 0.5).abs() < 1e-14);
        }
    }

    #[test]
    fn responsibilities_sum_to_one_far_away() {
        let (p, m, s) = one_d_model();
        let c = Conditional::new(&p, &m, &s, &[0], &[1]).unwrap();
        let x = [1e6, -1e8, 0.0, 1e150];
        let mut h = [0.0; 8];
        c.responsibilities(&x, &mut h).unwrap();
        for row in h.chunks(2) {
            assert!(row.iter().all(|v| v.is_finite() && *v >= 0.0));
            assert!((row[0] + row[1] - 1.0).abs() < 1e-15);
        }
        let mut mean = [0.0; 4];
        c.predict(&x, &mut mean, None).unwrap();
        assert!(mean.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn parallel_and_sequential_paths_agree() {
        let (p, m, s) = one_d_model();
        let c = Conditional::new(&p, &m, &s, &[0], &[1]).unwrap();
        let n = CHUNK * 3 + 17;
        let x: Vec<f64> = (0..n).map(|i| (i as f64 / n as f64) * 10.0 - 5.0).collect();
        let mut big = vec![0.0; n];
        c.predict(&x, &mut big, None).unwrap();
        for (i, xi) in x.iter().enumerate().step_by(97) {
            let mut one = [0.0];
            c.predict(&[*xi], &mut one, None).unwrap();
            assert_eq!(one[0], big[i]);
        }
    }

    #[test]
    fn every_simd_level_agrees() {
        // Three components over [x1, x2, y1, y2, y3]: a full 2-in, 3-out case.
        let (k, d) = (3, 5);
        // S = A A^T + I with a fixed, dense A per component.
        let mut covs = vec![0.0; k * d * d];
        for comp in 0..k {
            let a = |i: usize, j: usize| ((comp * 7 + i * 3 + j * 5) % 11) as f64 / 11.0 - 0.4;
            for i in 0..d {
                for j in 0..d {
                    let aat: f64 = (0..d).map(|m| a(i, m) * a(j, m)).sum();
                    covs[comp * d * d + i * d + j] = aat + if i == j { 1.0 } else { 0.0 };
                }
            }
        }
        let means: Vec<f64> = (0..k * d).map(|i| (i as f64 * 0.37).sin()).collect();
        let c = Conditional::new(&[0.2, 0.5, 0.3], &means, &covs, &[0, 1], &[2, 3, 4]).unwrap();
        let n = CHUNK + 45;
        let x: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.11).cos() * 3.0).collect();
        let run = |level| {
            let mut mean = vec![0.0; n * 3];
            let mut cov = vec![0.0; n * 9];
            let mut wcov = vec![0.0; n * 9];
            let moment = Some((as_uninit(&mut cov), CovarianceMode::MomentMatching));
            c.predict_with(level, &x, as_uninit(&mut mean), moment)
                .unwrap();
            let weighted = Some((as_uninit(&mut wcov), CovarianceMode::SquaredWeights));
            c.predict_with(level, &x, as_uninit(&mut mean), weighted)
                .unwrap();
            (mean, cov, wcov)
        };
        let want = run(Simd::Portable);
        for level in [Simd::Avx2Fma, Simd::Avx512] {
            if level > simd() {
                continue;
            }
            let got = run(level);
            for (a, b) in [(&got.0, &want.0), (&got.1, &want.1), (&got.2, &want.2)] {
                // Fused and unfused multiply-adds round differently: a few
                // ulps of the values' scale (5e-16 seen), nothing more.
                let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let worst = a
                    .iter()
                    .zip(b)
                    .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
                assert!(worst <= 1e-14 * scale, "{level:?}: {worst:e} of {scale:e}");
            }
        }
    }

    #[test]
    fn streamed_output_is_complete_and_identical() {
        // Large enough for non-temporal stores; compared with small calls,
        // which store through the cache. NaN-filled: every value is written.
        let (p, m, s) = one_d_model();
        let c = Conditional::new(&p, &m, &s, &[0], &[1]).unwrap();
        let n = STREAM_BYTES / 16 + 77;
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.013).sin() * 6.0).collect();
        let (mut mean, mut var) = (vec![f64::NAN; n], vec![f64::NAN; n]);
        let cov = Some((&mut var[..], CovarianceMode::MomentMatching));
        c.predict(&x, &mut mean, cov).unwrap();
        let mut uninit = Vec::with_capacity(n);
        c.predict_into(&x, &mut uninit.spare_capacity_mut()[..n], None)
            .unwrap();
        // SAFETY: `predict_into` wrote all n values.
        unsafe { uninit.set_len(n) };
        for start in (0..n).step_by(CHUNK - 3) {
            let end = (start + CHUNK - 3).min(n);
            let (mut m1, mut v1) = (vec![0.0; end - start], vec![0.0; end - start]);
            let cov = Some((&mut v1[..], CovarianceMode::MomentMatching));
            c.predict(&x[start..end], &mut m1, cov).unwrap();
            assert_eq!(m1, mean[start..end]);
            assert_eq!(m1, uninit[start..end]);
            assert_eq!(v1, var[start..end]);
        }
    }

    #[test]
    fn stores_at_any_alignment_and_length() {
        // Streamed stores go two values at a time from a 16-byte boundary:
        // odd starts and odd lengths take the scalar head and tail.
        let src: Vec<f64> = (0..67).map(|i| i as f64 * 0.5 - 3.0).collect();
        for start in 0..3 {
            for len in [0, 1, 2, 3, 64, 65, 67 - start] {
                for stream in [false, true] {
                    let mut buf = vec![f64::NAN; 70];
                    store(as_uninit(&mut buf[start..start + len]), &src[..len], stream);
                    store_fence();
                    assert_eq!(&buf[start..start + len], &src[..len]);
                    assert!(buf[..start]
                        .iter()
                        .chain(&buf[start + len..])
                        .all(|v| v.is_nan()));
                }
            }
        }
    }

    #[test]
    fn blocks_give_the_same_means_and_weights() {
        let (p, m, s) = one_d_model();
        let c = Conditional::new(&p, &m, &s, &[0], &[1]).unwrap();
        let x: Vec<f64> = (0..77).map(|i| i as f64 * 0.1 - 3.0).collect();
        let mut want = vec![0.0; x.len()];
        c.predict(&x, &mut want, None).unwrap();
        let blocks = Blocks::new(&x, 1).unwrap();
        let mut got = vec![f64::NAN; x.len()];
        let mut weights = vec![f64::NAN; x.len() * c.n_components()];
        c.for_each_block(&blocks, |first, nb, h, rows| {
            got[first..first + nb].copy_from_slice(&rows[0][..nb]);
            for (i, w) in weights[first * c.n_components()..(first + nb) * c.n_components()]
                .chunks_exact_mut(c.n_components())
                .enumerate()
            {
                for (k, hk) in h.iter().enumerate() {
                    w[k] = hk[i];
                }
            }
        })
        .unwrap();
        assert_eq!(got, want);
        let mut resp = vec![0.0; weights.len()];
        c.responsibilities(&x, &mut resp).unwrap();
        for (a, b) in weights.iter().zip(&resp) {
            assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        }
        assert!(Blocks::new(&[], 1).is_err());
    }

    #[test]
    fn bad_arguments_are_errors() {
        let (p, m, s) = one_d_model();
        assert!(Conditional::new(&p, &m, &s, &[0], &[0]).is_err());
        assert!(Conditional::new(&p, &m, &s, &[2], &[1]).is_err());
        assert!(Conditional::new(&[], &m, &s, &[0], &[1]).is_err());
        let bad = vec![1.0, 2.0, 2.0, 1.0, 0.5, -0.5, -0.5, 1.0];
        assert!(matches!(
            Conditional::new(&p, &m, &bad, &[0, 1], &[]),
            Err(Error::InvalidArgument { .. })
        ));
        let neg = vec![-1.0, 0.0, 0.0, 1.0, 0.5, -0.5, -0.5, 1.0];
        assert!(matches!(
            Conditional::new(&p, &m, &neg, &[0], &[1]),
            Err(Error::NotPositiveDefinite { component: 0, .. })
        ));
        let c = Conditional::new(&p, &m, &s, &[0], &[1]).unwrap();
        let mut out = [0.0; 1];
        assert!(c.predict(&[f64::NAN], &mut out, None).is_err());
        assert!(c.predict(&[1.0, 2.0], &mut out, None).is_err());
    }
}
