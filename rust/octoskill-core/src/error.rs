//! Errors of the numerical core.
//!
//! Every fallible path returns [`Error`]; the Python binding maps
//! [`Error::InvalidArgument`] to `ValueError` and the rest to `RuntimeError`,
//! so nothing in the core needs to panic on bad input.

/// Error returned by the kernels of octoskill-core.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An argument has the wrong size or an impossible value.
    #[error("{name}: {reason}")]
    InvalidArgument {
        /// Name of the argument, as the Python API spells it.
        name: &'static str,
        /// What was expected.
        reason: String,
    },
    /// A covariance matrix is not positive definite.
    #[error("{name}: component {component} is not positive definite ({reason})")]
    NotPositiveDefinite {
        /// Name of the argument holding the covariances.
        name: &'static str,
        /// Index of the offending component.
        component: usize,
        /// Which block failed.
        reason: String,
    },
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, Error>;

/// Build an [`Error::InvalidArgument`].
pub(crate) fn invalid(name: &'static str, reason: impl Into<String>) -> Error {
    Error::InvalidArgument {
        name,
        reason: reason.into(),
    }
}

/// Check that a buffer holds exactly `expected` values.
pub(crate) fn check_len(name: &'static str, len: usize, expected: usize) -> Result<()> {
    if len == expected {
        Ok(())
    } else {
        Err(invalid(
            name,
            format!("expected {expected} values, got {len}"),
        ))
    }
}

/// Whether every value is finite, in vector-sized steps: `v * 0` is zero
/// for a finite `v` and NaN otherwise. (An EM fit checks the same data every
/// iteration; a value-by-value test cost a tenth of a step.)
pub(crate) fn all_finite(values: &[f64]) -> bool {
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let mut chunks = values.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            acc[l] += c[l] * 0.0;
        }
    }
    acc.iter().all(|&a| a == 0.0) && chunks.remainder().iter().all(|v| v.is_finite())
}

/// Check that every value is finite.
pub(crate) fn check_finite(name: &'static str, values: &[f64]) -> Result<()> {
    if all_finite(values) {
        Ok(())
    } else {
        Err(invalid(name, "must be finite (no NaN or inf)"))
    }
}

/// Product of sizes, or an error naming `name` if it overflows `usize`.
pub fn size(name: &'static str, factors: &[usize]) -> Result<usize> {
    factors
        .iter()
        .try_fold(1usize, |acc, &f| acc.checked_mul(f))
        .ok_or_else(|| invalid(name, "size too large"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_non_finite_value_is_found() {
        for len in [0, 1, 7, 8, 9, 17, 64] {
            assert!(all_finite(&vec![-3.5; len]));
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for at in 0..len {
                    let mut v = vec![1e300; len];
                    v[at] = bad;
                    assert!(!all_finite(&v), "{bad} at {at} of {len}");
                }
            }
        }
    }
}
