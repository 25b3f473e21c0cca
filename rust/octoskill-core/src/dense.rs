//! Small dense algebra on row-major buffers, shared by [`crate::gmr`] and
//! [`crate::em`] (a few components of low dimension: loops by hand, no
//! allocation).

/// `ln(2 pi) / 2`, the per-dimension term of a Gaussian's log normaliser.
pub(crate) fn half_log_2pi() -> f64 {
    0.5 * (2.0 * std::f64::consts::PI).ln()
}

/// Cholesky factor `L` (lower triangular, `n` x `n`, into `l`) of the
/// symmetric matrix with entries `entry(r, q)`, read in the lower triangle
/// only. False if the matrix is not positive definite (a pivot not positive
/// or not finite), with `l` partly written.
#[must_use]
#[inline]
pub(crate) fn cholesky(n: usize, entry: impl Fn(usize, usize) -> f64, l: &mut [f64]) -> bool {
    for r in 0..n {
        for q in 0..=r {
            let mut v = entry(r, q);
            for p in 0..q {
                v -= l[r * n + p] * l[q * n + p];
            }
            if r == q {
                if !(v > 0.0 && v.is_finite()) {
                    return false;
                }
                l[r * n + r] = v.sqrt();
            } else {
                l[r * n + q] = v / l[q * n + q];
            }
        }
    }
    true
}

/// `L^-1` of a lower-triangular `l` (`n` x `n`) into the lower triangle of
/// `li`, column by column; the strict upper triangle of `li` is left as is.
#[inline]
pub(crate) fn lower_inverse(n: usize, l: &[f64], li: &mut [f64]) {
    for q in 0..n {
        li[q * n + q] = 1.0 / l[q * n + q];
        for r in q + 1..n {
            let v: f64 = (q..r).map(|p| l[r * n + p] * li[p * n + q]).sum();
            li[r * n + q] = -v / l[r * n + r];
        }
    }
}
