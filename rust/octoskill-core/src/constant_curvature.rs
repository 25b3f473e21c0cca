//! Constant-curvature modules (Webster & Jones, 2010), twist-free form.
//!
//! A module with bending direction `alpha`, bending angle `beta` and length
//! `L` (backbone along local z) ends at
//!
//! ```text
//! p = L sinc(beta/2) [cos(alpha) sin(beta/2), sin(alpha) sin(beta/2), cos(beta/2)]
//! R = Rz(alpha) Ry(beta) Rz(-alpha)
//! ```
//!
//! with `sinc(u) = sin(u)/u`, which has no branch at `beta = 0`. A chain of
//! modules is `T = T_1 T_2 ...`, each `alpha` measured in the previous
//! module's tip frame.

use crate::error::{check_finite, check_len, invalid, size, Result};

/// `sin(u) / u`, smooth and exact to round-off through `u = 0`.
#[inline]
pub fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        // Taylor series; the next term, u^6/5040, is below 1e-27.
        let u2 = u * u;
        1.0 - u2 / 6.0 + u2 * u2 / 120.0
    } else {
        u.sin() / u
    }
}

/// Homogeneous transform of one module, row major 4 x 4.
#[inline]
pub fn transform(alpha: f64, beta: f64, length: f64) -> [f64; 16] {
    let (sa, ca) = alpha.sin_cos();
    let (sh, ch) = (0.5 * beta).sin_cos();
    let (sb, cb) = beta.sin_cos();
    // cos(beta) - 1 = -2 sin^2(beta/2), without cancellation near beta = 0.
    let cbm1 = -2.0 * sh * sh;
    let k = length * sinc(0.5 * beta);
    [
        1.0 + ca * ca * cbm1,
        ca * sa * cbm1,
        ca * sb,
        k * ca * sh,
        ca * sa * cbm1,
        1.0 + sa * sa * cbm1,
        sa * sb,
        k * sa * sh,
        -ca * sb,
        -sa * sb,
        cb,
        k * ch,
        0.0,
        0.0,
        0.0,
        1.0,
    ]
}

/// `a * b` for row-major 4 x 4 homogeneous transforms.
#[inline]
pub fn compose(a: &[f64; 16], b: &[f64; 16]) -> [f64; 16] {
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = (0..4).map(|k| a[r * 4 + k] * b[k * 4 + c]).sum();
        }
    }
    out
}

/// Transforms of many modules: `alpha`, `beta`, `length` of equal length n,
/// `out` n x 16.
pub fn transforms(alpha: &[f64], beta: &[f64], length: &[f64], out: &mut [f64]) -> Result<()> {
    let n = alpha.len();
    check_len("beta", beta.len(), n)?;
    check_len("length", length.len(), n)?;
    check_len("out", out.len(), n * 16)?;
    check_finite("alpha", alpha)?;
    check_finite("beta", beta)?;
    check_finite("length", length)?;
    for (i, o) in out.chunks_exact_mut(16).enumerate() {
        o.copy_from_slice(&transform(alpha[i], beta[i], length[i]));
    }
    Ok(())
}

/// Points along a chain of modules, for drawing and for tip positions.
///
/// `params` is (n_configs, n_modules, 3) with `[alpha, beta, L]` per module;
/// each module is sampled at `per_module` evenly spaced arc fractions
/// `1/per_module, ..., 1`, after the base point, so `out` is (n_configs,
/// n_modules * per_module + 1, 3) and its last point is the tip.
pub fn backbone(
    params: &[f64],
    n_modules: usize,
    per_module: usize,
    out: &mut [f64],
) -> Result<()> {
    if n_modules == 0 {
        return Err(invalid("n_modules", "needs at least one module"));
    }
    if per_module == 0 {
        return Err(invalid("per_module", "needs at least one point per module"));
    }
    let per_cfg = size("n_modules", &[n_modules, 3])?;
    if params.is_empty() || !params.len().is_multiple_of(per_cfg) {
        return Err(invalid(
            "params",
            format!("expected n x {n_modules} x 3 values, got {}", params.len()),
        ));
    }
    let n_cfg = params.len() / per_cfg;
    let n_pts = size("per_module", &[n_modules, per_module])?
        .checked_add(1)
        .ok_or_else(|| invalid("per_module", "size too large"))?;
    check_len("out", out.len(), size("per_module", &[n_cfg, n_pts, 3])?)?;
    check_finite("params", params)?;
    for (cfg, o) in params
        .chunks_exact(n_modules * 3)
        .zip(out.chunks_exact_mut(n_pts * 3))
    {
        backbone_one(cfg, per_module, o);
    }
    Ok(())
}

pub(crate) fn backbone_one(cfg: &[f64], per_module: usize, out: &mut [f64]) {
    let mut base = IDENTITY;
    out[..3].fill(0.0);
    let mut idx = 1;
    for m in cfg.chunks_exact(3) {
        for j in 1..=per_module {
            let f = j as f64 / per_module as f64;
            let t = compose(&base, &transform(m[0], f * m[1], f * m[2]));
            out[idx * 3..idx * 3 + 3].copy_from_slice(&[t[3], t[7], t[11]]);
            idx += 1;
            if j == per_module {
                base = t;
            }
        }
    }
}

/// Tip position of a chain of modules, `cfg` = n_modules x `[alpha, beta, L]`.
#[inline]
pub fn tip(cfg: &[f64]) -> [f64; 3] {
    let mut t = IDENTITY;
    for m in cfg.chunks_exact(3) {
        t = compose(&t, &transform(m[0], m[1], m[2]));
    }
    [t[3], t[7], t[11]]
}

/// The 4 x 4 identity.
pub const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_module() {
        let t = transform(0.7, 0.0, 0.05);
        let want = [
            1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0.05, 0., 0., 0., 1.,
        ];
        for (a, b) in t.iter().zip(want) {
            assert!((a - b).abs() < 1e-16);
        }
    }

    #[test]
    fn half_circle_in_xz_plane() {
        // beta = pi, alpha = 0: a half circle of radius L/pi ending at x = 2L/pi.
        let l = 1.0;
        let t = transform(0.0, std::f64::consts::PI, l);
        let r = l / std::f64::consts::PI;
        assert!((t[3] - 2.0 * r).abs() < 1e-15);
        assert!(t[7].abs() < 1e-15);
        assert!(t[11].abs() < 1e-15);
        assert!((t[10] + 1.0).abs() < 1e-15, "tip tangent points back down");
    }

    #[test]
    fn rotation_is_orthonormal() {
        for &(a, b) in &[(0.3, 1e-9), (2.0, 2.0), (-1.0, 2.0943951023931953)] {
            let t = transform(a, b, 0.1);
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f64 = (0..3).map(|k| t[k * 4 + i] * t[k * 4 + j]).sum();
                    assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-15);
                }
            }
        }
    }

    #[test]
    fn backbone_ends_at_tip() {
        let cfg = [0.3, 1.0, 0.06, -2.0, 0.5, 0.07];
        let mut pts = vec![0.0; (2 * 5 + 1) * 3];
        backbone(&cfg, 2, 5, &mut pts).unwrap();
        let tp = tip(&cfg);
        for k in 0..3 {
            assert!((pts[30 + k] - tp[k]).abs() < 1e-15);
        }
    }
}
