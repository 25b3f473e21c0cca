//! Constant-curvature modules (Webster & Jones, 2010), twist-free form, and
//! their hardware limits.
//!
//! A module with bending direction `alpha`, bending angle `beta` and length
//! `L` (backbone along local z) ends at
//!
//! ```text
//! p = L sinc(beta/2) [cos(alpha) sin(beta/2), sin(alpha) sin(beta/2), cos(beta/2)]
//! R = Rz(alpha) Ry(beta) Rz(-alpha)
//! ```
//!
//! with `sinc(u) = sin(u)/u`, which has no branch at `beta = 0`. `R` turns
//! by `beta` about the in-plane axis `(-sin(alpha), cos(alpha), 0)`, so its
//! unit quaternion is `[cos(beta/2), sin(beta/2) (-sin(alpha), cos(alpha), 0)]`.
//! A module is therefore an [`Isometry3`] (unit quaternion and translation),
//! and a chain of modules is the product `T = T_1 T_2 ...`, each `alpha`
//! measured in the previous module's tip frame. The batched functions write
//! 4 x 4 homogeneous matrices row major, as numpy reads them (nalgebra
//! stores its matrices column major).
//!
//! The robot learns over the singularity-free module parameters
//! `[u, v, e] = [beta cos(alpha), beta sin(alpha), L/L0 - 1]` ([`to_uve`],
//! [`from_uve`]); [`Limits`] holds the hardware limits and projects onto them.

use nalgebra::{Isometry3, Matrix4, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::{check_finite, check_len, invalid, size, Result};
use crate::parallel::for_each_item;

/// Configurations per task of the batched kinematics (a task is 15-25 us).
const PAR_TASK: usize = 256;

/// Batches of fewer configurations (under about 250 us of work, what waking
/// the pool can cost on a virtual machine) run on the calling thread alone.
const PAR_MIN_CONFIGS: usize = 4096;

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

/// The tip frame of one module relative to its base.
///
/// No checks (see [`transforms`] for the checked, batched form): `length`
/// should be finite and `>= 0`.
#[inline]
pub fn transform(alpha: f64, beta: f64, length: f64) -> Isometry3<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (sh, ch) = (0.5 * beta).sin_cos();
    let k = length * sinc(0.5 * beta);
    let rotation = UnitQuaternion::new_unchecked(Quaternion::new(ch, -sa * sh, ca * sh, 0.0));
    Isometry3::from_parts(
        Translation3::new(k * ca * sh, k * sa * sh, k * ch),
        rotation,
    )
}

/// Write a transform as a row-major 4 x 4 homogeneous matrix.
#[inline]
fn write_row_major(t: &Isometry3<f64>, out: &mut [f64]) {
    let m: Matrix4<f64> = t.to_homogeneous();
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
}

/// Refuse a negative module length (an arc cannot run backwards).
fn check_lengths(name: &'static str, lengths: impl Iterator<Item = f64>) -> Result<()> {
    for l in lengths {
        if l < 0.0 {
            return Err(invalid(
                name,
                format!("module lengths must be >= 0, got {l}"),
            ));
        }
    }
    Ok(())
}

/// Transforms of many modules: `alpha`, `beta`, `length` of equal length n,
/// `out` n x 16 (row-major 4 x 4 matrices).
pub fn transforms(alpha: &[f64], beta: &[f64], length: &[f64], out: &mut [f64]) -> Result<()> {
    let n = alpha.len();
    check_len("beta", beta.len(), n)?;
    check_len("length", length.len(), n)?;
    check_len("out", out.len(), size("alpha", &[n, 16])?)?;
    check_finite("alpha", alpha)?;
    check_finite("beta", beta)?;
    check_finite("length", length)?;
    check_lengths("length", length.iter().copied())?;
    for (i, o) in out.chunks_exact_mut(16).enumerate() {
        write_row_major(&transform(alpha[i], beta[i], length[i]), o);
    }
    Ok(())
}

/// Check a batch of configurations `params` (n, n_modules, 3) of
/// `[alpha, beta, L]`; returns n.
fn check_params(params: &[f64], n_modules: usize) -> Result<usize> {
    if n_modules == 0 {
        return Err(invalid("n_modules", "needs at least one module"));
    }
    let per_cfg = size("n_modules", &[n_modules, 3])?;
    if params.is_empty() || !params.len().is_multiple_of(per_cfg) {
        return Err(invalid(
            "params",
            format!("expected n x {n_modules} x 3 values, got {}", params.len()),
        ));
    }
    check_finite("params", params)?;
    check_lengths("params", params.chunks_exact(3).map(|m| m[2]))?;
    Ok(params.len() / per_cfg)
}

/// Run `f(configuration, its output)` over a batch, in tasks of [`PAR_TASK`]
/// configurations (the pool only from [`PAR_MIN_CONFIGS`]).
fn for_each_config(
    params: &[f64],
    n_modules: usize,
    out: &mut [f64],
    out_per_cfg: usize,
    f: impl Fn(&[f64], &mut [f64]) + Sync,
) {
    let n_cfg = params.len() / (n_modules * 3);
    let tasks: Vec<_> = params
        .chunks(PAR_TASK * n_modules * 3)
        .zip(out.chunks_mut(PAR_TASK * out_per_cfg))
        .collect();
    for_each_item(tasks, n_cfg >= PAR_MIN_CONFIGS, |(p, o)| {
        for (cfg, oc) in p
            .chunks_exact(n_modules * 3)
            .zip(o.chunks_exact_mut(out_per_cfg))
        {
            f(cfg, oc);
        }
    });
}

/// The frame at the end of every module of a chain, `cfg` = n_modules x
/// `[alpha, beta, L]`, each in the robot's base frame.
pub fn chain_frames(cfg: &[f64]) -> impl Iterator<Item = Isometry3<f64>> + '_ {
    cfg.chunks_exact(3).scan(Isometry3::identity(), |acc, m| {
        *acc *= transform(m[0], m[1], m[2]);
        Some(*acc)
    })
}

/// Module end frames of many chains: `params` (n, n_modules, 3) of
/// `[alpha, beta, L]` -> `out` (n, n_modules, 4, 4), row major, cumulative
/// (`out[i, m] = T_1 ... T_m`).
pub fn module_frames(params: &[f64], n_modules: usize, out: &mut [f64]) -> Result<()> {
    let n_cfg = check_params(params, n_modules)?;
    check_len("out", out.len(), size("params", &[n_cfg, n_modules, 16])?)?;
    for_each_config(params, n_modules, out, n_modules * 16, |cfg, o| {
        for (t, om) in chain_frames(cfg).zip(o.chunks_exact_mut(16)) {
            write_row_major(&t, om);
        }
    });
    Ok(())
}

/// Tip positions of many chains: `params` (n, n_modules, 3) -> `out` (n, 3).
pub fn tips(params: &[f64], n_modules: usize, out: &mut [f64]) -> Result<()> {
    let n_cfg = check_params(params, n_modules)?;
    check_len("out", out.len(), size("params", &[n_cfg, 3])?)?;
    for_each_config(params, n_modules, out, 3, |cfg, o| {
        o.copy_from_slice(&tip(cfg));
    });
    Ok(())
}

/// `(1 - cos(beta)) / beta`, `sin(beta) / beta` (the module's end point per
/// unit length, off and along its base axis) and their derivatives in beta.
#[inline]
fn arc_profile(beta: f64) -> [f64; 4] {
    if beta.abs() < 0.1 {
        // Taylor series; the first terms left out are below 3e-16 here.
        let b2 = beta * beta;
        let off = beta * (0.5 - b2 / 24.0 + b2 * b2 / 720.0 - b2 * b2 * b2 / 40320.0);
        let along =
            1.0 - b2 / 6.0 + b2 * b2 / 120.0 - b2 * b2 * b2 / 5040.0 + b2 * b2 * b2 * b2 / 362880.0;
        let d_off =
            0.5 - b2 / 8.0 + b2 * b2 / 144.0 - b2 * b2 * b2 / 5760.0 + b2 * b2 * b2 * b2 / 403200.0;
        let d_along = beta * (-1.0 / 3.0 + b2 / 30.0 - b2 * b2 / 840.0 + b2 * b2 * b2 / 45360.0);
        [off, along, d_off, d_along]
    } else {
        let (s, c) = beta.sin_cos();
        let half = (0.5 * beta).sin();
        let off = 2.0 * half * half / beta;
        let along = s / beta;
        [off, along, (s - off) / beta, (c - along) / beta]
    }
}

/// Jacobians of the module end points of one chain, `cfg` = n_modules x
/// `[alpha, beta, L]`, written to `out` (n_modules, 3, 3 n_modules) row
/// major: `out[m, i, 3 k + j]` is d(end of module m)_i / d(parameter j of
/// module k), zero for k > m.
///
/// Module k moves the ends from its own on by its end point `p_k` and by
/// turning what follows: in the frame of its base, with `w` the vector from
/// its end to the end of module m, d/d(theta) = dp_k/d(theta) + omega x w,
/// where omega = `e_z - R e_z` for alpha and the bending axis
/// `(-sin(alpha), cos(alpha), 0)` for beta; L does not turn.
fn end_jacobian_one(cfg: &[f64], out: &mut [f64]) {
    let n_m = cfg.len() / 3;
    let cols = 3 * n_m;
    out.fill(0.0);
    // The frame at the base of every module and at the tip: module k runs from
    // frames[k] to frames[k + 1].
    let mut frames = Vec::with_capacity(n_m + 1);
    frames.push(Isometry3::identity());
    frames.extend(chain_frames(cfg));
    for (k, m) in cfg.chunks_exact(3).enumerate() {
        let (a, b, l) = (m[0], m[1], m[2]);
        let (sa, ca) = a.sin_cos();
        let [off, along, d_off, d_along] = arc_profile(b);
        let base = &frames[k];
        let rot = base.rotation;
        let p = Vector3::new(ca * off, sa * off, along) * l;
        let dp = [
            Vector3::new(-sa * off, ca * off, 0.0) * l,
            Vector3::new(ca * d_off, sa * d_off, d_along) * l,
            Vector3::new(ca * off, sa * off, along),
        ];
        let ez = Vector3::z();
        let tilt = rot.inverse() * frames[k + 1].rotation * ez; // module k's end axis, in its base frame
        let omega = [ez - tilt, Vector3::new(-sa, ca, 0.0), Vector3::zeros()];
        for (e, end) in frames[k + 1..].iter().enumerate() {
            // From module k's end to the end of module k + e, in module k's base frame.
            let w = rot
                .inverse_transform_vector(&(end.translation.vector - base.translation.vector))
                - p;
            for j in 0..3 {
                let d = rot * (dp[j] + omega[j].cross(&w));
                for i in 0..3 {
                    out[((k + e) * 3 + i) * cols + 3 * k + j] = d[i];
                }
            }
        }
    }
}

/// Jacobians of the module end points of many chains: `params` (n,
/// n_modules, 3) -> `out` (n, n_modules, 3, 3 n_modules), row major; see
/// [`end_jacobian_one`]. The tip's is the last module's.
pub fn end_jacobians(params: &[f64], n_modules: usize, out: &mut [f64]) -> Result<()> {
    let n_cfg = check_params(params, n_modules)?;
    let per_cfg = size("n_modules", &[n_modules, 3, 3, n_modules])?;
    check_len("out", out.len(), size("params", &[n_cfg, per_cfg])?)?;
    for_each_config(params, n_modules, out, per_cfg, end_jacobian_one);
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
    if per_module == 0 {
        return Err(invalid("per_module", "needs at least one point per module"));
    }
    let n_cfg = check_params(params, n_modules)?;
    let n_pts = size("per_module", &[n_modules, per_module])?
        .checked_add(1)
        .ok_or_else(|| invalid("per_module", "size too large"))?;
    check_len("out", out.len(), size("per_module", &[n_cfg, n_pts, 3])?)?;
    for (cfg, o) in params
        .chunks_exact(n_modules * 3)
        .zip(out.chunks_exact_mut(n_pts * 3))
    {
        backbone_one(cfg, per_module, o);
    }
    Ok(())
}

fn backbone_one(cfg: &[f64], per_module: usize, out: &mut [f64]) {
    let mut base = Isometry3::identity();
    out[..3].fill(0.0);
    let mut idx = 1;
    for m in cfg.chunks_exact(3) {
        for j in 1..=per_module {
            // The arc fraction f of a module is the module (f beta, f L).
            let f = j as f64 / per_module as f64;
            let t = transform(m[0], f * m[1], f * m[2]);
            let p = base.transform_point(&Point3::from(t.translation.vector));
            out[idx * 3..idx * 3 + 3].copy_from_slice(p.coords.as_slice());
            idx += 1;
            if j == per_module {
                base *= t;
            }
        }
    }
}

/// Tip position of a chain of modules, `cfg` = n_modules x `[alpha, beta, L]`
/// (no checks; see [`tips`]).
#[inline]
pub fn tip(cfg: &[f64]) -> [f64; 3] {
    // The last module's rotation does not move the tip: only its end point.
    let (head, last) = cfg.split_at(cfg.len().saturating_sub(3));
    let base = chain_frames(head)
        .last()
        .unwrap_or_else(Isometry3::identity);
    match last {
        [a, b, l] => {
            let p = transform(*a, *b, *l).translation.vector;
            let p = base.transform_point(&Point3::from(p));
            [p.x, p.y, p.z]
        }
        _ => [0.0; 3],
    }
}

/// `[alpha, beta, L]` -> `[u, v, e] = [beta cos(alpha), beta sin(alpha), L/L0 - 1]`.
#[inline]
pub fn to_uve(m: [f64; 3], l0: f64) -> [f64; 3] {
    let (sa, ca) = m[0].sin_cos();
    [m[1] * ca, m[1] * sa, m[2] / l0 - 1.0]
}

/// `[u, v, e]` -> `[alpha, beta, L]`, the inverse of [`to_uve`] for
/// `beta >= 0` (`alpha = atan2(v, u)`, 0 where `beta = 0`).
#[inline]
pub fn from_uve(y: [f64; 3], l0: f64) -> [f64; 3] {
    [y[1].atan2(y[0]), y[0].hypot(y[1]), l0 * (1.0 + y[2])]
}

/// [`to_uve`] (or, with `inverse`, [`from_uve`]) of n triples, `values` and
/// `out` n x 3.
pub fn map_uve(values: &[f64], l0: f64, inverse: bool, out: &mut [f64]) -> Result<()> {
    let name = if inverse { "uve" } else { "params" };
    if !values.len().is_multiple_of(3) {
        return Err(invalid(
            name,
            format!("expected n x 3 values, got {}", values.len()),
        ));
    }
    check_len("out", out.len(), values.len())?;
    if !(l0.is_finite() && l0 > 0.0) {
        return Err(invalid(
            "l0",
            format!("must be a finite number > 0, got {l0}"),
        ));
    }
    check_finite(name, values)?;
    for (v, o) in values.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
        let v = [v[0], v[1], v[2]];
        o.copy_from_slice(&if inverse {
            from_uve(v, l0)
        } else {
            to_uve(v, l0)
        });
    }
    Ok(())
}

/// Hardware limits of a constant-curvature module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Rest (minimum) length L0.
    pub l0: f64,
    /// Maximum length as a multiple of L0 (1.8 for STIFF-FLOP).
    pub max_stretch: f64,
    /// Maximum bending angle (2 pi / 3 for STIFF-FLOP).
    pub max_beta: f64,
}

/// Relative slack of [`Limits::contains`] for round-off.
pub const LIMITS_RTOL: f64 = 1e-12;

impl Limits {
    /// Check the limits: `L0 > 0`, `max_stretch >= 1`, `max_beta > 0`, all finite.
    pub fn validate(&self) -> Result<()> {
        let positive = self.l0 > 0.0 && self.max_stretch >= 1.0 && self.max_beta > 0.0;
        let finite =
            self.l0.is_finite() && self.max_stretch.is_finite() && self.max_beta.is_finite();
        if positive && finite {
            Ok(())
        } else {
            Err(invalid(
                "limits",
                "need L0 > 0, max_stretch >= 1, max_beta > 0",
            ))
        }
    }

    /// The nearest module `[alpha, beta, L]` within the limits, and whether
    /// it had to move.
    ///
    /// A negative `beta` is first written as the same arc, `|beta|` towards
    /// `alpha + pi` (that alone is no move); then `beta` is clipped to
    /// `[0, max_beta]` and `L` to `[L0, max_stretch L0]`.
    #[inline]
    pub fn clip(&self, m: [f64; 3]) -> ([f64; 3], bool) {
        let [mut alpha, beta, len] = m;
        if beta < 0.0 {
            alpha += std::f64::consts::PI;
        }
        let beta = beta.abs();
        let b = if beta > self.max_beta {
            self.max_beta
        } else {
            beta
        };
        let (lo, hi) = (self.l0, self.max_stretch * self.l0);
        let l = if len < lo {
            lo
        } else if len > hi {
            hi
        } else {
            len
        };
        // `!=` rather than flags: a NaN counts as moved, as in numpy.
        ([alpha, b, l], b != beta || l != len)
    }

    /// Project `[u, v, e]` onto the limits, returning `[alpha, beta, L]` and
    /// whether anything had to move: [`Limits::clip`] of [`from_uve`].
    #[inline]
    pub fn project(&self, u: f64, v: f64, e: f64) -> ([f64; 3], bool) {
        self.clip(from_uve([u, v, e], self.l0))
    }

    /// Whether `[alpha, beta, L]` is within the limits, with a relative
    /// slack of `rtol` on each bound.
    #[inline]
    pub fn contains_within(&self, m: &[f64], rtol: f64) -> bool {
        m[1] >= 0.0
            && m[1] <= self.max_beta * (1.0 + rtol)
            && m[2] >= self.l0 * (1.0 - rtol)
            && m[2] <= self.max_stretch * self.l0 * (1.0 + rtol)
    }

    /// Whether `[alpha, beta, L]` is within the limits (slack [`LIMITS_RTOL`]).
    #[inline]
    pub fn contains(&self, m: &[f64]) -> bool {
        self.contains_within(m, LIMITS_RTOL)
    }

    /// [`Limits::clip`] of n modules: `params` and `out` n x 3, `moved` n.
    pub fn clip_all(&self, params: &[f64], out: &mut [f64], moved: &mut [bool]) -> Result<()> {
        self.validate()?;
        if !params.len().is_multiple_of(3) {
            return Err(invalid(
                "params",
                format!("expected n x 3 values, got {}", params.len()),
            ));
        }
        check_len("out", out.len(), params.len())?;
        check_len("moved", moved.len(), params.len() / 3)?;
        check_finite("params", params)?;
        for ((p, o), mv) in params
            .chunks_exact(3)
            .zip(out.chunks_exact_mut(3))
            .zip(moved.iter_mut())
        {
            let (c, m) = self.clip([p[0], p[1], p[2]]);
            o.copy_from_slice(&c);
            *mv = m;
        }
        Ok(())
    }

    /// [`Limits::contains_within`] of n modules: `params` n x 3, `out` n.
    pub fn contains_all(&self, params: &[f64], rtol: f64, out: &mut [bool]) -> Result<()> {
        self.validate()?;
        if !(rtol.is_finite() && rtol >= 0.0) {
            return Err(invalid(
                "rtol",
                format!("must be a finite number >= 0, got {rtol}"),
            ));
        }
        if !params.len().is_multiple_of(3) {
            return Err(invalid(
                "params",
                format!("expected n x 3 values, got {}", params.len()),
            ));
        }
        check_len("out", out.len(), params.len() / 3)?;
        check_finite("params", params)?;
        for (p, o) in params.chunks_exact(3).zip(out.iter_mut()) {
            *o = self.contains_within(p, rtol);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row_major(t: &Isometry3<f64>) -> [f64; 16] {
        let mut out = [0.0; 16];
        write_row_major(t, &mut out);
        out
    }

    #[test]
    fn end_jacobians_match_central_differences() {
        // Straight, gently and strongly bent modules, one at zero length.
        let cfg = [
            0.3, 0.0, 0.05, -1.2, 0.07, 0.06, 2.5, 1.9, 0.0, 0.9, 0.6, 0.04,
        ];
        let n_m = cfg.len() / 3;
        let mut jac = vec![0.0; n_m * 3 * 3 * n_m];
        end_jacobians(&cfg, n_m, &mut jac).unwrap();
        let ends = |c: &[f64]| -> Vec<f64> {
            chain_frames(c)
                .flat_map(|t| [t.translation.x, t.translation.y, t.translation.z])
                .collect()
        };
        let h = 1e-6;
        for col in 0..3 * n_m {
            let (mut up, mut down) = (cfg, cfg);
            up[col] += h;
            down[col] -= h;
            if col % 3 == 2 && cfg[col] == 0.0 {
                down[col] = 0.0; // a length cannot go negative: one-sided
            }
            let (eu, ed) = (ends(&up), ends(&down));
            for row in 0..3 * n_m {
                let fd = (eu[row] - ed[row]) / (up[col] - down[col]);
                let got = jac[row * 3 * n_m + col];
                // Central differences at h = 1e-6 on lengths of 0.05: error ~ h^2 + eps / h.
                assert!(
                    (got - fd).abs() < 1e-8,
                    "row {row} col {col}: {got} vs {fd}"
                );
            }
        }
    }

    #[test]
    fn straight_module() {
        let t = row_major(&transform(0.7, 0.0, 0.05));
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
        let t = row_major(&transform(0.0, std::f64::consts::PI, l));
        let r = l / std::f64::consts::PI;
        assert!((t[3] - 2.0 * r).abs() < 1e-15);
        assert!(t[7].abs() < 1e-15);
        assert!(t[11].abs() < 1e-15);
        assert!((t[10] + 1.0).abs() < 1e-15, "tip tangent points back down");
    }

    #[test]
    fn rotation_is_the_twist_free_arc() {
        // R = Rz(a) Ry(b) Rz(-a), written out; the quaternion gives it to round-off.
        for &(a, b) in &[(0.3, 1e-9), (2.0, 2.0), (-1.0, 2.0943951023931953)] {
            let t = row_major(&transform(a, b, 0.1));
            let (sa, ca, sb, cb) = (f64::sin(a), f64::cos(a), f64::sin(b), f64::cos(b));
            let want = [
                [1.0 + ca * ca * (cb - 1.0), ca * sa * (cb - 1.0), ca * sb],
                [ca * sa * (cb - 1.0), 1.0 + sa * sa * (cb - 1.0), sa * sb],
                [-ca * sb, -sa * sb, cb],
            ];
            for i in 0..3 {
                for j in 0..3 {
                    assert!((t[i * 4 + j] - want[i][j]).abs() < 1e-15, "{a} {b} {i} {j}");
                }
            }
        }
    }

    #[test]
    fn tip_is_the_last_frame_and_the_backbone_end() {
        let cfg = [0.3, 1.0, 0.06, -2.0, 0.5, 0.07, 1.0, 0.0, 0.05];
        let mut pts = vec![0.0; (3 * 5 + 1) * 3];
        backbone(&cfg, 3, 5, &mut pts).unwrap();
        let mut frames = vec![0.0; 3 * 16];
        module_frames(&cfg, 3, &mut frames).unwrap();
        let tp = tip(&cfg);
        for k in 0..3 {
            assert!((pts[45 + k] - tp[k]).abs() < 1e-15);
            assert!((frames[32 + 4 * k + 3] - tp[k]).abs() < 1e-15);
            // The end of module 1 is the 5th backbone point.
            assert!((frames[4 * k + 3] - pts[15 + k]).abs() < 1e-15);
        }
        assert_eq!(tip(&[]), [0.0; 3]);
    }

    #[test]
    fn negative_length_is_refused() {
        let mut out = [0.0; 16];
        let err = transforms(&[0.1], &[0.5], &[-0.05], &mut out).unwrap_err();
        assert!(err.to_string().starts_with("length:"), "{err}");
        let mut tp = [0.0; 3];
        let err = tips(&[0.1, 0.5, -0.05], 1, &mut tp).unwrap_err();
        assert!(err.to_string().starts_with("params:"), "{err}");
        assert!(transforms(&[0.1], &[0.5], &[0.0], &mut out).is_ok());
    }

    #[test]
    fn uve_maps_invert_each_other() {
        let l0 = 0.05;
        for &m in &[[0.3, 0.7, 0.06], [-2.0, 1e-9, 0.05], [0.0, 0.0, 0.09]] {
            let back = from_uve(to_uve(m, l0), l0);
            for k in 0..3 {
                assert!((back[k] - m[k]).abs() < 1e-15, "{m:?} {back:?}");
            }
        }
    }

    #[test]
    fn clipping_and_projection() {
        let l = Limits {
            l0: 0.05,
            max_stretch: 1.8,
            max_beta: 2.0 * std::f64::consts::PI / 3.0,
        };
        for &(u, v, e) in &[(3.0, 4.0, 2.0), (0.0, 0.0, -0.5), (0.1, -0.2, 0.3)] {
            let (m, _) = l.project(u, v, e);
            assert!(l.contains(&m), "{m:?}");
        }
        assert!(!l.project(0.1, -0.2, 0.3).1);
        assert!(l.project(3.0, 4.0, 0.3).1);
        // A negative beta is the same arc: re-expressed, not moved.
        let (m, moved) = l.clip([0.5, -1.0, 0.06]);
        assert_eq!(m, [0.5 + std::f64::consts::PI, 1.0, 0.06]);
        assert!(!moved);
        let (m, moved) = l.clip([0.5, 3.0, 0.01]);
        assert_eq!(m, [0.5, l.max_beta, 0.05]);
        assert!(moved);
        assert!(l.contains_within(&[0.0, l.max_beta * (1.0 + 1e-9), 0.05], 1e-8));
        assert!(!l.contains(&[0.0, l.max_beta * (1.0 + 1e-9), 0.05]));
    }
}
