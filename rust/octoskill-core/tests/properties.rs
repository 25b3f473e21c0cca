//! Property tests of the public API of octoskill-core (proptest).
//!
//! Two kinds of property:
//!
//! - robustness: any input, including NaN, infinities and buffers of the
//!   wrong length, gives `Ok` or `Err`, never a panic; non-finite data is
//!   always an `Err`;
//! - correctness on valid input: GMR responsibilities sum to one and the
//!   moment-matched covariance is symmetric positive semi-definite (component
//!   condition numbers up to 1e10, queries up to 1e8 away); attractor ->
//!   integrate returns the motion; link-chain forward kinematics keeps the
//!   link lengths; constant-curvature transforms are finite and orthonormal;
//!   rollouts never execute a configuration outside the limits.
//!
//! Sizes in the robustness properties stay below 2^20 per dimension: products
//! of absurd sizes overflow `usize` (see the `known_bug_*` tests at the end).
//!
//! `PROPTEST_CASES=20000 cargo test -p octoskill-core --release --test properties`
//! runs every property with 20000 cases.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::DMatrix;
use octoskill_core::attractor::{attractor, integrate, Gains, MAX_STEP};
use octoskill_core::constant_curvature::{
    backbone, from_uve, module_frames, tip, tips, to_uve, transform, transforms,
};
use octoskill_core::gmr::{Conditional, CovarianceMode};
use octoskill_core::link_chain::{
    decompose, euler_zyx, euler_zyx_angles, euler_zyx_angles_all, forward_kinematics, Frames,
};
use octoskill_core::rollout::{Limits, Problem, DIM};
use octoskill_core::Error;
use proptest::collection::vec;
use proptest::prelude::*;

/// Mostly ordinary numbers, sometimes anything a f64 can hold (NaN, inf, subnormals, huge).
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![6 => -10.0..10.0f64, 1 => prop::num::f64::ANY, 1 => Just(f64::NAN), 1 => Just(0.0)]
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn modes() -> impl Strategy<Value = CovarianceMode> {
    prop_oneof![
        Just(CovarianceMode::MomentMatching),
        Just(CovarianceMode::SquaredWeights)
    ]
}

// ---------------------------------------------------------------------------
// GMR

/// A valid GMM with permuted input / output dimensions and ill-conditioned components.
#[derive(Debug, Clone)]
struct Gmm {
    k: usize,
    d: usize,
    priors: Vec<f64>,
    means: Vec<f64>,
    covs: Vec<f64>,
    in_dims: Vec<usize>,
    out_dims: Vec<usize>,
}

/// Component covariances `sum_{j < rank} a_j a_j^T + 10^-c I` scaled by `scale`:
/// rank-deficient plus a ridge, condition numbers up to about 1e10.
fn gmm() -> impl Strategy<Value = Gmm> {
    (1usize..=6, 1usize..=3, 1usize..=3)
        .prop_flat_map(|(k, d_in, d_out)| {
            let d = d_in + d_out;
            (
                Just((k, d_in, d)),
                vec(0.01..1.0f64, k),
                vec(-5.0..5.0f64, k * d),
                vec(-1.0..1.0f64, k * d * d),
                vec((1usize..=d, 0.0..10.0f64), k),
                prop_oneof![Just(1e-6), Just(1.0), Just(1e4)],
                Just((0..d).collect::<Vec<_>>()).prop_shuffle(),
            )
        })
        .prop_map(|((k, d_in, d), priors, means, a, shape, scale, perm)| {
            let mut covs = vec![0.0; k * d * d];
            for c in 0..k {
                let (rank, log_cond) = shape[c];
                let a = &a[c * d * d..(c + 1) * d * d];
                let ridge = 10f64.powf(-log_cond);
                for i in 0..d {
                    for j in 0..d {
                        let s: f64 = (0..rank).map(|r| a[i * d + r] * a[j * d + r]).sum();
                        let s = if i == j { s + ridge } else { s };
                        covs[c * d * d + i * d + j] = scale * s;
                    }
                }
            }
            // Exactly symmetric.
            for c in 0..k {
                for i in 0..d {
                    for j in 0..i {
                        covs[c * d * d + i * d + j] = covs[c * d * d + j * d + i];
                    }
                }
            }
            let means = means.iter().map(|m| m * scale.sqrt()).collect();
            Gmm {
                k,
                d,
                priors,
                means,
                covs,
                in_dims: perm[..d_in].to_vec(),
                out_dims: perm[d_in..].to_vec(),
            }
        })
}

/// Queries around the components' input means, scattered `far` times their spread.
fn queries(g: &Gmm, unit: &[f64], far: f64) -> Vec<f64> {
    let d_in = g.in_dims.len();
    let n = unit.len() / (d_in + 1);
    let spread = g.covs.iter().fold(0.0f64, |m, v| m.max(v.abs())).sqrt() + 1.0;
    let mut x = Vec::with_capacity(n * d_in);
    for q in 0..n {
        let comp = ((unit[q * (d_in + 1)] + 1.0) * 0.5 * g.k as f64) as usize % g.k;
        for (i, &dim) in g.in_dims.iter().enumerate() {
            let m = g.means[comp * g.d + dim];
            x.push(m + unit[q * (d_in + 1) + 1 + i] * spread * (1.0 + far));
        }
    }
    x
}

fn sym_eigenvalues(m: &[f64], n: usize) -> Vec<f64> {
    DMatrix::from_row_slice(n, n, m)
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .collect()
}

proptest! {
    /// Arbitrary buffers and indices: Ok or Err, never a panic; non-finite data is an Err.
    #[test]
    fn gmr_never_panics(
        priors in vec(wild(), 0..5),
        means in vec(wild(), 0..40),
        covs in vec(wild(), 0..200),
        in_dims in vec(0usize..8, 0..4),
        out_dims in vec(0usize..8, 0..4),
        x in vec(wild(), 0..30),
        n_mean in 0usize..40,
        n_cov in 0usize..200,
        mode in modes(),
    ) {
        if let Ok(c) = Conditional::new(&priors, &means, &covs, &in_dims, &out_dims) {
            prop_assert!(all_finite(&priors) && all_finite(&means) && all_finite(&covs));
            let mut mean = vec![0.0; n_mean];
            let mut cov = vec![0.0; n_cov];
            let r1 = c.predict(&x, &mut mean, None);
            let r2 = c.predict(&x, &mut mean, Some((&mut cov, mode)));
            let mut h = vec![0.0; n_mean];
            let r3 = c.responsibilities(&x, &mut h);
            if !all_finite(&x) {
                prop_assert!(r1.is_err() && r2.is_err() && r3.is_err());
            }
            if r1.is_ok() {
                prop_assert!(all_finite(&mean));
            }
        }
    }

    /// A valid model with one NaN or inf planted anywhere: an Err, never a panic.
    #[test]
    fn gmr_non_finite_is_an_error(
        g in gmm(),
        which in 0usize..4,
        pos in any::<prop::sample::Index>(),
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        unit in vec(-1.0..1.0f64, 8..64),
    ) {
        let (mut priors, mut means, mut covs) = (g.priors.clone(), g.means.clone(), g.covs.clone());
        let mut x = queries(&g, &unit, 0.0);
        prop_assume!(!x.is_empty());
        match which {
            0 => priors[pos.index(g.k)] = bad,
            1 => {
                let i = pos.index(means.len());
                means[i] = bad;
            }
            2 => {
                let i = pos.index(covs.len());
                covs[i] = bad;
            }
            _ => {
                let n = x.len();
                x[pos.index(n)] = bad;
            }
        }
        let n = x.len() / g.in_dims.len();
        let c = Conditional::new(&priors, &means, &covs, &g.in_dims, &g.out_dims);
        if which < 3 {
            prop_assert!(c.is_err());
        } else {
            let c = c.unwrap();
            let mut mean = vec![0.0; n * g.out_dims.len()];
            let mut h = vec![0.0; n * g.k];
            prop_assert!(c.predict(&x, &mut mean, None).is_err());
            prop_assert!(c.responsibilities(&x, &mut h).is_err());
        }
    }

    /// A valid model with one size or index broken: an Err, never a panic.
    #[test]
    fn gmr_wrong_sizes_are_errors(
        g in gmm(),
        damage in 0usize..13,
        unit in vec(-1.0..1.0f64, 8..64),
        mode in modes(),
    ) {
        let (mut priors, mut means, mut covs) = (g.priors.clone(), g.means.clone(), g.covs.clone());
        let (mut in_dims, mut out_dims) = (g.in_dims.clone(), g.out_dims.clone());
        let mut x = queries(&g, &unit, 0.0);
        prop_assume!(!x.is_empty());
        let n = x.len() / g.in_dims.len();
        let (mut n_mean, mut n_cov) = (n * g.out_dims.len(), n * g.out_dims.len().pow(2));
        let d = g.d;
        let build_error = damage <= 9;
        match damage {
            0 => { priors.pop(); }
            1 => { means.pop(); }
            2 => { covs.pop(); }
            3 => covs.push(1.0),
            4 => in_dims.push(d),
            5 => in_dims.push(in_dims[0]),
            6 => out_dims.push(in_dims[0]),
            7 => out_dims.clear(),
            8 => {
                // Asymmetric: one off-diagonal entry of the first component.
                let (i, j) = (g.in_dims[0], g.out_dims[0]);
                covs[i * d + j] += 1.0 + covs[i * d + j].abs();
            }
            9 => {
                let i = g.in_dims[0];
                covs[i * d + i] = -covs[i * d + i];
            }
            10 => { x.pop(); }
            11 => n_mean += 1,
            _ => n_cov = n_cov.saturating_sub(1),
        }
        let c = Conditional::new(&priors, &means, &covs, &in_dims, &out_dims);
        if build_error {
            prop_assert!(c.is_err(), "damage {damage}");
        } else {
            let c = c.unwrap();
            let mut mean = vec![0.0; n_mean];
            let mut cov = vec![0.0; n_cov];
            let r = c.predict(&x, &mut mean, Some((&mut cov, mode)));
            prop_assert!(r.is_err(), "damage {damage}");
            if damage == 10 && g.in_dims.len() > 1 {
                let mut h = vec![0.0; n * g.k];
                prop_assert!(c.responsibilities(&x, &mut h).is_err());
            }
        }
    }

    /// Responsibilities are a probability vector per query, near or far.
    #[test]
    fn gmr_responsibilities_sum_to_one(
        g in gmm(),
        unit in vec(-1.0..1.0f64, 8..400),
        far in prop_oneof![Just(0.0), Just(10.0), Just(1e3), Just(1e5), Just(1e8)],
    ) {
        let x = queries(&g, &unit, far);
        prop_assume!(!x.is_empty());
        let n = x.len() / g.in_dims.len();
        let c = Conditional::new(&g.priors, &g.means, &g.covs, &g.in_dims, &g.out_dims).unwrap();
        let mut h = vec![0.0; n * g.k];
        c.responsibilities(&x, &mut h).unwrap();
        for row in h.chunks(g.k) {
            prop_assert!(row.iter().all(|&v| (0.0..=1.0 + 1e-15).contains(&v)), "{row:?}");
            let s: f64 = row.iter().sum();
            prop_assert!((s - 1.0).abs() <= 1e-12, "sum {s}");
        }
    }

    /// Scaling every prior by the same factor changes nothing (priors are normalised).
    #[test]
    fn gmr_priors_scale_free(
        g in gmm(),
        unit in vec(-1.0..1.0f64, 8..64),
        log_scale in -300.0..300.0f64,
    ) {
        let x = queries(&g, &unit, 1.0);
        prop_assume!(!x.is_empty());
        let n = x.len() / g.in_dims.len();
        let scaled: Vec<f64> = g.priors.iter().map(|p| p * 10f64.powf(log_scale)).collect();
        prop_assume!(all_finite(&scaled) && scaled.iter().all(|&p| p > 0.0));
        let a = Conditional::new(&g.priors, &g.means, &g.covs, &g.in_dims, &g.out_dims).unwrap();
        let b = Conditional::new(&scaled, &g.means, &g.covs, &g.in_dims, &g.out_dims).unwrap();
        let (mut ha, mut hb) = (vec![0.0; n * g.k], vec![0.0; n * g.k]);
        a.responsibilities(&x, &mut ha).unwrap();
        b.responsibilities(&x, &mut hb).unwrap();
        for (u, v) in ha.iter().zip(&hb) {
            prop_assert!((u - v).abs() <= 1e-9, "{u} vs {v}");
        }
    }

    /// The output covariance is symmetric and positive semi-definite, both modes.
    #[test]
    fn gmr_covariance_symmetric_psd(
        g in gmm(),
        unit in vec(-1.0..1.0f64, 8..200),
        far in prop_oneof![Just(0.0), Just(10.0), Just(1e3), Just(1e8)],
        mode in modes(),
    ) {
        let x = queries(&g, &unit, far);
        prop_assume!(!x.is_empty());
        let (n, d_out) = (x.len() / g.in_dims.len(), g.out_dims.len());
        let c = Conditional::new(&g.priors, &g.means, &g.covs, &g.in_dims, &g.out_dims).unwrap();
        let mut mean = vec![0.0; n * d_out];
        let mut cov = vec![0.0; n * d_out * d_out];
        c.predict(&x, &mut mean, Some((&mut cov, mode))).unwrap();
        prop_assert!(all_finite(&mean) && all_finite(&cov));
        // Scale: the largest eigenvalue of any component's output block.
        let mut scale = 0.0f64;
        for comp in 0..g.k {
            let (covs, d) = (&g.covs, g.d);
            let blk: Vec<f64> = g.out_dims.iter().flat_map(|&i| {
                g.out_dims.iter().map(move |&j| covs[comp * d * d + i * d + j])
            }).collect();
            scale = scale.max(sym_eigenvalues(&blk, d_out).iter().fold(0.0f64, |m, v| m.max(v.abs())));
        }
        for q in cov.chunks(d_out * d_out) {
            let eig = sym_eigenvalues(q, d_out);
            let top = eig.iter().fold(scale, |m, v| m.max(v.abs()));
            for i in 0..d_out {
                for j in 0..d_out {
                    prop_assert!((q[i * d_out + j] - q[j * d_out + i]).abs() <= 1e-14 * top);
                }
            }
            let low = eig.iter().fold(f64::INFINITY, |m, &v| m.min(v));
            prop_assert!(low >= -1e-12 * top, "eigenvalue {low} at scale {top}");
        }
    }
}

// ---------------------------------------------------------------------------
// Attractor and integration

proptest! {
    /// attractor -> integrate (one Euler step per grid step, from x[0] at rest) returns the motion.
    #[test]
    fn attractor_integrate_round_trip(
        n_steps in 2usize..60,
        nc in 1usize..6,
        seed in vec(-1.0..1.0f64, 6 * 60),
        step in 0.01..0.4f64,
        kp in 1e-2..1e6f64,
        zeta in 0.0..1.25f64,
        amp in prop_oneof![Just(1e-6), Just(1.0), Just(1e6)],
    ) {
        let x: Vec<f64> = seed[..n_steps * nc].iter().map(|v| v * amp).collect();
        let dt = step / kp.sqrt();
        let g = Gains::new(kp, 2.0 * zeta * kp.sqrt()).unwrap();
        let mut y = vec![0.0; x.len()];
        // Any initial velocity, and the sub-steps the integrator would choose.
        let v0: Vec<f64> = x[..nc].iter().map(|v| -v / dt).collect();
        let sub = g.substeps(dt).unwrap();
        attractor(&x, n_steps, nc, dt, g, sub, &v0, &mut y).unwrap();
        prop_assert!(all_finite(&y));
        let mut back = vec![0.0; x.len()];
        integrate(&y, n_steps, nc, dt, g, sub, &x[..nc], &v0, &mut back).unwrap();
        // Round-off grows with |y| ~ |x| / (kP dt^2) = |x| / step^2 and with the steps.
        let tol = 1e-13 * amp * n_steps as f64 / (step * step);
        for (a, b) in x.iter().zip(&back) {
            prop_assert!((a - b).abs() <= tol, "{a} vs {b}, tol {tol}");
        }
    }

    /// A constant attractor, critical damping, automatic sub-steps: no overshoot, ever.
    #[test]
    fn integrate_critical_no_overshoot(
        kp in 1e-2..1e8f64,
        dt in 1e-4..1.0f64,
        n_steps in 2usize..100,
        target in -1e3..1e3f64,
        start in -1e3..1e3f64,
    ) {
        let g = Gains::critical(kp).unwrap();
        let sub = g.substeps(dt).unwrap();
        prop_assert!(kp.sqrt() * dt / sub as f64 <= MAX_STEP * (1.0 + 1e-12));
        let y = vec![target; n_steps];
        let mut x = vec![0.0; n_steps];
        integrate(&y, n_steps, 1, dt, g, sub, &[start], &[0.0], &mut x).unwrap();
        let sign = (start - target).signum();
        let tol = 1e-12 * (start.abs() + target.abs());
        let mut prev = (start - target) * sign;
        for &v in &x {
            let gap = (v - target) * sign;
            prop_assert!(gap >= -tol, "crossed: {v} (target {target})");
            prop_assert!(gap <= prev + tol, "moved away");
            prev = gap;
        }
    }

    /// Arbitrary sizes and values: Ok or Err, never a panic; bad lengths are errors.
    #[test]
    fn attractor_and_integrate_never_panic(
        data in vec(wild(), 0..64),
        n_steps in 0usize..20,
        nc in 0usize..8,
        dt in wild(),
        kp in wild(),
        kv in wild(),
        x0 in vec(wild(), 0..10),
        v0 in vec(wild(), 0..10),
        out_len in 0usize..70,
        substeps in 0usize..4,
    ) {
        if let Ok(g) = Gains::new(kp, kv) {
            prop_assert!(kp.is_finite() && kp > 0.0 && kv.is_finite() && kv >= 0.0);
            let mut out = vec![0.0; out_len];
            let r = attractor(&data, n_steps, nc, dt, g, substeps, &v0, &mut out);
            if data.len() != n_steps * nc || out_len != data.len() || !all_finite(&data) || n_steps < 2
                || v0.len() != nc || substeps == 0 || !all_finite(&v0) {
                prop_assert!(r.is_err());
            }
            let r = integrate(&data, n_steps, nc, dt, g, substeps, &x0, &v0, &mut out);
            let ok_sizes = data.len() == n_steps * nc && out_len == data.len() && x0.len() == nc
                && v0.len() == nc && substeps > 0 && n_steps >= 2;
            if !ok_sizes || !all_finite(&data) || !all_finite(&x0) || !all_finite(&v0) {
                prop_assert!(r.is_err());
            }
        } else {
            prop_assert!(!(kp.is_finite() && kp > 0.0 && kv.is_finite() && kv >= 0.0));
        }
    }
}

// ---------------------------------------------------------------------------
// Link chain

const ID3: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

proptest! {
    /// Any buffers: Ok or Err, never a panic; wrong lengths and non-finite values are errors.
    #[test]
    fn forward_kinematics_never_panics(
        x in vec(wild(), 0..100),
        n_links in 0usize..(1 << 20),
        small in 0usize..6,
        base in vec(wild(), 0..12),
        points_len in 0usize..120,
        frames_len in prop::option::of(0usize..250),
        use_small in any::<bool>(),
    ) {
        let n_links = if use_small { small } else { n_links };
        let mut points = vec![0.0; points_len];
        let mut frames = frames_len.map(|n| vec![0.0; n]);
        let r = forward_kinematics(&x, n_links, &base, &mut points, frames.as_deref_mut());
        let n_frames = if n_links > 0 { x.len() / (n_links * 4) } else { 0 };
        let sizes_ok = n_links > 0 && !x.is_empty() && x.len().is_multiple_of(n_links * 4) && base.len() == 9
            && points_len == n_frames * (n_links + 1) * 3
            && frames_len.is_none_or(|n| n == n_frames * n_links * 9);
        if !sizes_ok || !all_finite(&x) || !all_finite(&base) {
            prop_assert!(r.is_err());
        }
    }

    /// Valid chains: the base at the origin, every link as long as |dL|, frames orthonormal.
    #[test]
    fn forward_kinematics_keeps_link_lengths(
        n_frames in 1usize..8,
        n_links in 1usize..30,
        seed in vec(-4.0..4.0f64, 8 * 30 * 4),
        lengths in vec(1e-6..10.0f64, 8 * 30),
        yaw in -3.0..3.0f64,
    ) {
        let mut x = seed[..n_frames * n_links * 4].to_vec();
        for i in 0..n_frames * n_links {
            x[i * 4 + 3] = lengths[i];
        }
        let (s, c) = yaw.sin_cos();
        let base = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
        let mut points = vec![0.0; n_frames * (n_links + 1) * 3];
        let mut frames = vec![0.0; n_frames * n_links * 9];
        forward_kinematics(&x, n_links, &base, &mut points, Some(&mut frames)).unwrap();
        prop_assert!(all_finite(&points) && all_finite(&frames));
        for f in 0..n_frames {
            let p = &points[f * (n_links + 1) * 3..(f + 1) * (n_links + 1) * 3];
            prop_assert_eq!(&p[..3], &[0.0, 0.0, 0.0]);
            for i in 0..n_links {
                let d = ((p[i * 3 + 3] - p[i * 3]).powi(2) + (p[i * 3 + 4] - p[i * 3 + 1]).powi(2)
                    + (p[i * 3 + 5] - p[i * 3 + 2]).powi(2)).sqrt();
                let want = x[(f * n_links + i) * 4 + 3];
                prop_assert!((d - want).abs() <= 1e-12 * (1.0 + want) * (i + 1) as f64, "{d} vs {want}");
                let r = DMatrix::from_row_slice(3, 3, &frames[(f * n_links + i) * 9..(f * n_links + i + 1) * 9]);
                let err = (r.transpose() * &r - DMatrix::identity(3, 3)).amax();
                prop_assert!(err <= 1e-12 * (i + 1) as f64, "orthonormality {err}");
            }
        }
        // The identity base gives the same chain turned by the base.
        let mut p0 = vec![0.0; points.len()];
        forward_kinematics(&x, n_links, &ID3, &mut p0, None).unwrap();
        for (a, b) in p0.chunks(3).zip(points.chunks(3)) {
            let turned = [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]];
            for k in 0..3 {
                prop_assert!((turned[k] - b[k]).abs() <= 1e-11 * (1.0 + a[k].abs()));
            }
        }
    }

    /// A base that is not a rotation is an error.
    #[test]
    fn forward_kinematics_rejects_non_rotations(
        base in vec(-2.0..2.0f64, 9),
        flip in any::<bool>(),
    ) {
        let b = DMatrix::from_row_slice(3, 3, &base);
        let orth = (b.transpose() * &b - DMatrix::identity(3, 3)).amax();
        let mut base = base;
        if flip {
            base = vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0];
        } else {
            prop_assume!(orth > 1e-6);
        }
        let mut points = vec![0.0; 6];
        prop_assert!(forward_kinematics(&[0.0, 0.0, 0.0, 1.0], 1, &base, &mut points, None).is_err());
    }
}

// ---------------------------------------------------------------------------
// Constant curvature

proptest! {
    /// Any finite alpha, beta in [0, pi], length > 0: finite, proper orthonormal rotation.
    #[test]
    fn cc_transform_finite_orthonormal(
        alpha in prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL,
        beta in 0.0..=std::f64::consts::PI,
        length in prop_oneof![1e-300..1e-3f64, 1e-3..10.0f64, 10.0..1e300f64],
    ) {
        // Row major, as the binding writes it.
        let m = transform(alpha, beta, length).to_homogeneous().transpose();
        let t = m.as_slice();
        prop_assert!(all_finite(t));
        let r = DMatrix::from_fn(3, 3, |i, j| t[i * 4 + j]);
        prop_assert!((r.transpose() * &r - DMatrix::identity(3, 3)).amax() <= 1e-12);
        prop_assert!((r.determinant() - 1.0).abs() <= 1e-12);
        prop_assert_eq!(&t[12..], &[0.0, 0.0, 0.0, 1.0]);
        prop_assert!((t[10] - beta.cos()).abs() <= 1e-15);
        let chord = (t[3] / length).hypot(t[7] / length).hypot(t[11] / length);
        prop_assert!(chord <= 1.0 + 1e-12);
    }

    /// Batched transforms equal single ones; bad lengths, non-finite values and
    /// negative module lengths are errors.
    #[test]
    fn cc_transforms_batch_and_errors(
        a in vec(wild(), 0..8),
        b in vec(wild(), 0..8),
        l in vec(wild(), 0..8),
        out_len in 0usize..140,
    ) {
        let mut out = vec![0.0; out_len];
        let r = transforms(&a, &b, &l, &mut out);
        let ok = b.len() == a.len() && l.len() == a.len() && out_len == 16 * a.len()
            && all_finite(&a) && all_finite(&b) && all_finite(&l) && l.iter().all(|v| *v >= 0.0);
        prop_assert_eq!(r.is_ok(), ok);
        if ok {
            for i in 0..a.len() {
                let m = transform(a[i], b[i], l[i]).to_homogeneous().transpose();
                prop_assert_eq!(&out[i * 16..(i + 1) * 16], m.as_slice());
            }
        }
    }

    /// Backbone: any buffers give Ok or Err, never a panic; the last point is the tip.
    #[test]
    fn backbone_never_panics(
        params in vec(wild(), 0..40),
        n_modules in 0usize..5,
        per_module in 0usize..6,
        out_len in 0usize..400,
        exact in any::<bool>(),
    ) {
        let n_pts = n_modules * per_module + 1;
        let n_cfg = if n_modules > 0 { params.len() / (n_modules * 3) } else { 0 };
        let out_len = if exact { n_cfg * n_pts * 3 } else { out_len };
        let mut out = vec![0.0; out_len];
        let r = backbone(&params, n_modules, per_module, &mut out);
        let valid = n_modules > 0 && !params.is_empty() && params.len().is_multiple_of(n_modules * 3)
            && all_finite(&params) && params.chunks(3).all(|m| m.len() < 3 || m[2] >= 0.0);
        let ok = valid && per_module > 0 && out_len == n_cfg * n_pts * 3;
        prop_assert_eq!(r.is_ok(), ok);
        // Module frames and tips of the same batch: the same checks, and the
        // same points as the backbone's module ends.
        let mut frames = vec![0.0; if exact { n_cfg * n_modules * 16 } else { out_len }];
        let rf = module_frames(&params, n_modules, &mut frames);
        prop_assert_eq!(rf.is_ok(), valid && frames.len() == n_cfg * n_modules * 16);
        let mut tp = vec![0.0; if exact { n_cfg * 3 } else { out_len }];
        let rt = tips(&params, n_modules, &mut tp);
        prop_assert_eq!(rt.is_ok(), valid && tp.len() == n_cfg * 3);
        if ok {
            for (c, (cfg, pts)) in params.chunks(n_modules * 3).zip(out.chunks(n_pts * 3)).enumerate() {
                let t = tip(cfg);
                let last = &pts[(n_pts - 1) * 3..];
                for k in 0..3 {
                    let scale = 1.0 + t[k].abs();
                    prop_assert!((t[k] - last[k]).abs() <= 1e-12 * scale);
                    if rt.is_ok() {
                        prop_assert_eq!(tp[c * 3 + k], t[k]);
                    }
                    if rf.is_ok() {
                        for m in 0..n_modules {
                            let end = &pts[((m + 1) * per_module) * 3..];
                            let f = frames[(c * n_modules + m) * 16 + 4 * k + 3];
                            prop_assert!((f - end[k]).abs() <= 1e-12 * (1.0 + f.abs()));
                        }
                    }
                }
            }
        }
    }

    /// The (u, v, e) maps invert each other (for beta >= 0, alpha in (-pi, pi]).
    #[test]
    fn uve_maps_round_trip(
        alpha in -0.9999 * PI..0.9999 * PI,
        beta in 1e-6..3.0f64,
        len in 1e-3..1.0f64,
        l0 in 1e-3..1.0f64,
    ) {
        // A few ulps of each value: scaling (cos, sin) by beta leaves atan2's
        // angle exact but for rounding; e = L / L0 - 1 carries eps L / L0.
        let back = from_uve(to_uve([alpha, beta, len], l0), l0);
        prop_assert!((back[0] - alpha).abs() <= 2e-15);
        prop_assert!((back[1] - beta).abs() <= 4e-16 * beta);
        prop_assert!((back[2] - len).abs() <= 1e-15 * (len + l0));
    }

    /// Limits: clipping lands inside, is idempotent, and keeps what is inside.
    #[test]
    fn limits_clip_lands_inside(
        l in limits(),
        m in vec(-10.0..10.0f64, 3),
    ) {
        let (c, moved) = l.clip([m[0], m[1], m[2]]);
        prop_assert!(l.contains(&c));
        prop_assert_eq!(l.clip(c), (c, false));
        let inside = m[1].abs() <= l.max_beta && m[2] >= l.l0 && m[2] <= l.max_stretch * l.l0;
        prop_assert_eq!(moved, !inside);
    }
}

// ---------------------------------------------------------------------------
// Rollouts

fn limits() -> impl Strategy<Value = Limits> {
    (1e-3..1.0f64, 1.0..3.0f64, 1e-3..=std::f64::consts::PI).prop_map(
        |(l0, max_stretch, max_beta)| Limits {
            l0,
            max_stretch,
            max_beta,
        },
    )
}

/// A valid problem: K components, M modules over n_links links, residual covariances PD.
fn problem() -> impl Strategy<Value = Problem> {
    (1usize..=4, 1usize..=3, 0usize..20, 2usize..40)
        .prop_flat_map(|(k, m, extra, n_t)| {
            let n_l = m + extra;
            (
                Just((k, m, n_l, n_t)),
                vec(0.05..1.0f64, k),
                vec(-0.5..0.5f64, k * DIM * DIM),
                vec(-3.0..0.0f64, k),
                1.0..1e4f64,
                0.0..1.5f64,
                limits(),
                vec(-0.2..0.2f64, 9),
                0.1..100.0f64,
            )
        })
        .prop_map(
            |((k, m, n_l, n_t), priors, a, ridge, kp, zeta, limits, targets, gamma)| {
                let mut residual = vec![0.0; k * DIM * DIM];
                for c in 0..k {
                    let a = &a[c * DIM * DIM..(c + 1) * DIM * DIM];
                    for i in 0..DIM {
                        for j in 0..DIM {
                            let s: f64 = (0..DIM).map(|r| a[i * DIM + r] * a[j * DIM + r]).sum();
                            residual[c * DIM * DIM + i * DIM + j] =
                                s + if i == j { 10f64.powf(ridge[c]) } else { 0.0 };
                        }
                    }
                    for i in 0..DIM {
                        for j in 0..i {
                            residual[c * DIM * DIM + i * DIM + j] =
                                residual[c * DIM * DIM + j * DIM + i];
                        }
                    }
                }
                Problem {
                    n_components: k,
                    n_modules: m,
                    priors,
                    residual_cov: residual,
                    s: (0..n_l)
                        .map(|i| i as f64 / (n_l.max(2) - 1) as f64)
                        .collect(),
                    module_of_link: (0..n_l).map(|i| i * m / n_l).collect(),
                    n_t,
                    gains: Gains::new(kp, 2.0 * zeta * kp.sqrt()).unwrap(),
                    limits,
                    eval_times: vec![0.2, 0.5, 1.0],
                    targets,
                    gamma,
                    x0: None,
                    v0: None,
                }
            },
        )
}

proptest! {
    /// Random policies, up to 1e6 from a sensible one: finite rewards, zero violations.
    #[test]
    fn rollouts_respect_limits(
        p in problem(),
        z in vec(-1.0..1.0f64, 2 * 4 * DIM * 16),
        n in 1usize..16,
        mag in prop_oneof![Just(1e-3), Just(1.0), Just(10.0), Just(1e3), Just(1e6)],
    ) {
        let len = p.policy_len();
        let k = p.n_components;
        // Centres spread over (s, t), (u, v, e) near zero, components of unit size.
        let mut policies = vec![0.0; n * len];
        for (q, pol) in policies.chunks_mut(len).enumerate() {
            for c in 0..k {
                pol[c * DIM] = (c as f64 + 0.5) / k as f64;
                pol[c * DIM + 1] = 0.5;
                pol[k * DIM + c * DIM + 2] = 0.3;
            }
            for (i, v) in pol.iter_mut().enumerate() {
                *v += mag * z[(q * len + i) % z.len()];
            }
        }
        match p.rollouts(&policies) {
            Ok(out) => {
                prop_assert_eq!(out.len(), n);
                for o in &out {
                    prop_assert_eq!(o.violations, 0);
                    prop_assert!(o.reward.is_finite() && (0.0..=1.0).contains(&o.reward), "{}", o.reward);
                    prop_assert!(o.error.is_finite() && o.error >= 0.0);
                    prop_assert!(all_finite(&o.tips));
                }
            }
            // A rebuilt covariance can be numerically singular far out (mag 1e6): an Err, not a panic.
            Err(Error::NotPositiveDefinite { .. }) => prop_assert!(mag >= 1e3),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    /// Wrong policy lengths, non-finite policies and broken problems are errors, never panics.
    #[test]
    fn rollouts_errors_never_panic(
        p in problem(),
        len_delta in -3i64..3,
        n in 0usize..4,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(1.0)],
        damage in 0usize..12,
        junk in wild(),
    ) {
        let mut p = p;
        match damage {
            0 => { p.priors.pop(); }
            1 => p.priors[0] = junk,
            2 => { p.residual_cov.pop(); }
            3 => p.residual_cov[0] = f64::NAN,
            4 => p.module_of_link[0] = p.n_modules,
            5 => p.s.clear(),
            6 => p.n_t = 1,
            7 => p.eval_times[0] = junk,
            8 => p.targets[0] = f64::NAN,
            9 => p.gamma = junk,
            10 => p.limits.l0 = junk,
            _ => {}
        }
        let len = (p.policy_len() as i64 + len_delta).max(0) as usize;
        let mut policies = vec![0.1; n * len];
        if let Some(v) = policies.first_mut() {
            *v = bad;
        }
        let r = p.rollouts(&policies);
        let must_fail = p.validate().is_err() || policies.is_empty() || !policies.len().is_multiple_of(p.policy_len())
            || !all_finite(&policies);
        if must_fail {
            prop_assert!(r.is_err());
        }
        if let Ok(out) = r {
            for o in &out {
                prop_assert_eq!(o.violations, 0);
                prop_assert!(o.reward.is_finite());
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Decomposition of points into link variables

proptest! {
    /// Any buffers: Ok or Err, never a panic; wrong sizes and non-finite values are errors.
    #[test]
    fn decompose_never_panics(
        points in vec(wild(), 0..60),
        n_s in 0usize..8,
        base in vec(wild(), 0..12),
        x_len in 0usize..80,
        frenet in any::<bool>(),
    ) {
        let mut x = vec![0.0; x_len];
        let frames = if frenet { Frames::Frenet } else { Frames::Parallel };
        let r = decompose(&points, n_s, &base, frames, &mut x);
        let n_t = if n_s > 0 { points.len() / (n_s * 3) } else { 0 };
        let sizes_ok = n_s >= 2 && !points.is_empty() && points.len().is_multiple_of(n_s * 3)
            && base.len() == 9 && x_len == n_t * (n_s - 1) * 4;
        if !sizes_ok || !all_finite(&points) || !all_finite(&base) {
            prop_assert!(r.is_err());
        }
        if r.is_ok() {
            prop_assert!(all_finite(&x));
        }
    }

    /// Points of a chain decompose into variables whose forward kinematics
    /// gives the points back, with either kind of frame.
    #[test]
    fn decompose_round_trips(
        n_frames in 1usize..5,
        n_links in 1usize..20,
        seed in vec(-0.8..0.8f64, 5 * 20 * 4),
        lengths in vec(1e-3..1.0f64, 5 * 20),
        yaw in -3.0..3.0f64,
        frenet in any::<bool>(),
    ) {
        let mut x = seed[..n_frames * n_links * 4].to_vec();
        for i in 0..n_frames * n_links {
            x[i * 4 + 3] = lengths[i];
        }
        let base = euler_zyx(yaw, 0.3, -0.2);
        let b: Vec<f64> = base.matrix().transpose().as_slice().to_vec();
        let mut points = vec![0.0; n_frames * (n_links + 1) * 3];
        forward_kinematics(&x, n_links, &b, &mut points, None).unwrap();
        let frames = if frenet { Frames::Frenet } else { Frames::Parallel };
        let mut back = vec![0.0; x.len()];
        decompose(&points, n_links + 1, &b, frames, &mut back).unwrap();
        let mut again = vec![0.0; points.len()];
        forward_kinematics(&back, n_links, &b, &mut again, None).unwrap();
        // Round-off grows along the chain: a few eps per link, times the arm length.
        let arm = lengths[..n_frames * n_links].iter().sum::<f64>();
        let tol = 4.0 * f64::EPSILON * n_links as f64 * arm;
        for (p, q) in points.iter().zip(&again) {
            prop_assert!((p - q).abs() <= tol, "{} vs {} (tol {})", p, q, tol);
        }
    }

    /// The ZYX angles invert `euler_zyx` for |th_y| < pi / 2, and any matrix gives finite angles.
    #[test]
    fn euler_angles_invert_euler_zyx(
        a in -0.9999 * PI..0.9999 * PI,
        b in -0.9999 * FRAC_PI_2..0.9999 * FRAC_PI_2,
        c in -0.9999 * PI..0.9999 * PI,
        any_matrix in vec(wild(), 9),
    ) {
        // th_z and th_x come from entries that shrink with cos(th_y) (>= 1.6e-4
        // here): their round-off is about eps / cos(th_y), up to 1.4e-12.
        let got = euler_zyx_angles(euler_zyx(a, b, c).matrix());
        let tol = 4.0 * f64::EPSILON / b.cos();
        for (g, w) in got.iter().zip([a, b, c]) {
            prop_assert!((g - w).abs() <= tol, "{:?} vs {:?}", got, [a, b, c]);
        }
        let mut out = [0.0; 3];
        let r = euler_zyx_angles_all(&any_matrix, &mut out);
        prop_assert_eq!(r.is_ok(), all_finite(&any_matrix));
        if r.is_ok() {
            prop_assert!(all_finite(&out));
        }
    }
}

// ---------------------------------------------------------------------------
// Former bugs, now errors (or right answers) instead of panics

/// `forward_kinematics` with an absurd `n_links` is an error, in any build.
#[test]
fn forward_kinematics_size_overflow_is_error() {
    let mut points = vec![0.0; 6];
    let r = forward_kinematics(
        &[0.0, 0.0, 0.0, 1.0],
        usize::MAX / 2,
        &ID3,
        &mut points,
        None,
    );
    assert!(r.is_err(), "{r:?}");
}

/// `backbone` with `per_module = 2^63 + 1` is an error naming `per_module`, not a
/// wrapped size that indexes past `out`.
#[test]
fn backbone_size_overflow_is_error() {
    let mut out = vec![0.0; 9];
    let params = [0.1, 0.2, 0.05, 0.1, 0.2, 0.05];
    let r = backbone(&params[..6], 2, (1usize << 63) + 1, &mut out);
    assert!(
        matches!(
            r,
            Err(octoskill_core::Error::InvalidArgument {
                name: "per_module",
                ..
            })
        ),
        "{r:?}"
    );
}

/// `attractor` / `integrate` with `n_steps = usize::MAX` are errors.
#[test]
fn attractor_size_overflow_is_error() {
    let g = Gains::critical(10.0).unwrap();
    let mut y = vec![0.0; 4];
    assert!(attractor(&[0.0; 4], usize::MAX, 2, 0.1, g, 1, &[0.0; 2], &mut y).is_err());
    let mut x = vec![0.0; 4];
    let r = integrate(
        &[0.0; 4],
        usize::MAX,
        2,
        0.1,
        g,
        1,
        &[0.0; 2],
        &[0.0; 2],
        &mut x,
    );
    assert!(r.is_err());
}

/// Priors near f64::MAX give the same responsibilities as the same priors scaled down.
#[test]
fn huge_priors_are_normalised_without_overflow() {
    let means = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
    let covs = [1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0];
    let x = [0.5, 1.9];
    let mut h = [[0.0; 6]; 2];
    for (priors, out) in [[1.0, 1.0, 0.1], [1e308, 1e308, 1e307]]
        .iter()
        .zip(h.iter_mut())
    {
        let c = Conditional::new(priors, &means, &covs, &[0], &[1]).unwrap();
        c.responsibilities(&x, out).unwrap();
    }
    assert!((h[0][2] - 0.018).abs() < 1e-3, "{:?}", h[0]);
    for (a, b) in h[0].iter().zip(&h[1]) {
        assert!((a - b).abs() < 1e-14, "{:?} vs {:?}", h[0], h[1]);
    }
}

/// Gains far too stiff for the grid are an error, not an endless loop.
#[test]
fn absurd_gains_are_error() {
    for (kp, kv, dt) in [(1e300, 1.0, 0.1), (1.0, 1e300, 0.1), (1.0, 1.0, 1e300)] {
        let g = Gains::new(kp, kv).unwrap();
        assert!(g.substeps(dt).is_err(), "kp={kp} kv={kv} dt={dt}");
    }
}

// ---------------------------------------------------------------------------
// EM

/// A valid full-covariance mixture and data: K <= 5 components (some of zero
/// weight), D <= 4, upper-triangular precision factors whose diagonals span
/// five orders of magnitude, up to 200 points.
#[derive(Debug, Clone)]
struct EmCase {
    weights: Vec<f64>,
    means: Vec<f64>,
    prec_chol: Vec<f64>,
    x: Vec<f64>,
    k: usize,
    d: usize,
}

fn em_case() -> impl Strategy<Value = EmCase> {
    (1usize..6, 1usize..5, 1usize..200)
        .prop_flat_map(|(k, d, n)| {
            (
                vec(prop_oneof![3 => 0.01..1.0f64, 1 => Just(0.0)], k),
                vec(-5.0..5.0f64, k * d),
                vec(-1.0..1.0f64, k * d * d),
                vec(-3.0..2.0f64, k * d),
                vec(-6.0..6.0f64, n * d),
                Just((k, d)),
            )
        })
        .prop_map(|(mut weights, means, off, log_diag, x, (k, d))| {
            weights[0] += 0.1; // at least one component with weight
            let mut prec_chol = vec![0.0; k * d * d];
            for c in 0..k {
                for i in 0..d {
                    let diag = 10f64.powf(log_diag[c * d + i]);
                    prec_chol[c * d * d + i * d + i] = diag;
                    for j in i + 1..d {
                        prec_chol[c * d * d + i * d + j] = diag * off[c * d * d + i * d + j];
                    }
                }
            }
            EmCase {
                weights,
                means,
                prec_chol,
                x,
                k,
                d,
            }
        })
}

proptest! {
    /// One EM step from any valid mixture gives a valid mixture: weights
    /// summing to one, finite means, symmetric covariances whose precision
    /// factors are upper triangular and invert them; the log-probabilities
    /// are finite where the weight is and their log-sum-exp is the norm.
    #[test]
    fn em_step_gives_a_valid_mixture(case in em_case(), log_reg in -9.0..-3.0f64) {
        use octoskill_core::em::Mixture;
        let (k, d) = (case.k, case.d);
        let m = Mixture::new(&case.weights, &case.means, &case.prec_chol).unwrap();
        let step = m.em_step(&case.x, 10f64.powf(log_reg)).unwrap();
        prop_assert!(step.lower_bound.is_finite());
        prop_assert!((step.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(step.weights.iter().all(|&w| w > 0.0));
        prop_assert!(all_finite(&step.means));
        for c in 0..k {
            let s = &step.covariances[c * d * d..(c + 1) * d * d];
            let p = &step.precisions_cholesky[c * d * d..(c + 1) * d * d];
            // Round-off grows with the condition number (a component left with
            // a few points has reg_covar, down to 1e-9, as its smallest variance).
            let eig = sym_eigenvalues(s, d);
            let cond = eig.iter().cloned().fold(0.0, f64::max) / eig.iter().cloned().fold(f64::INFINITY, f64::min);
            for i in 0..d {
                for j in 0..d {
                    prop_assert_eq!(s[i * d + j], s[j * d + i]);
                    if j < i {
                        prop_assert_eq!(p[i * d + j], 0.0);
                    }
                    // P^T S P = I: P = L^-T for S = L L^T.
                    let v: f64 = (0..d)
                        .map(|a| (0..d).map(|b| p[a * d + i] * s[a * d + b] * p[b * d + j]).sum::<f64>())
                        .sum();
                    let err = (v - if i == j { 1.0 } else { 0.0 }).abs();
                    prop_assert!(err < 1e-13 * cond.max(1.0), "{} at {},{} (cond {:e})", v, i, j, cond);
                }
            }
        }
        let n = case.x.len() / d;
        let (mut weighted, mut norm) = (vec![0.0; n * k], vec![0.0; n]);
        m.log_prob(&case.x, &mut weighted, &mut norm).unwrap();
        for (row, &lse) in weighted.chunks(k).zip(&norm) {
            prop_assert!(lse.is_finite());
            let top = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let direct = top + row.iter().map(|w| (w - top).exp()).sum::<f64>().ln();
            prop_assert!((lse - direct).abs() <= 1e-12 * direct.abs().max(1.0));
            for (w, &pi) in row.iter().zip(&case.weights) {
                // Zero weight: ln 0 = -inf, as in scikit-learn.
                let expected = if pi == 0.0 { *w == f64::NEG_INFINITY } else { w.is_finite() };
                prop_assert!(expected, "log weight {} for weight {}", w, pi);
            }
        }
    }

    /// Any input, of any length, gives Ok or Err, never a panic; a
    /// non-finite value anywhere is an Err.
    #[test]
    fn em_never_panics(
        weights in vec(wild(), 0..5),
        means in vec(wild(), 0..14),
        prec_chol in vec(wild(), 0..40),
        x in vec(wild(), 0..40),
        reg in wild(),
    ) {
        use octoskill_core::em::Mixture;
        let r = Mixture::new(&weights, &means, &prec_chol).and_then(|m| m.em_step(&x, reg));
        let finite = [&weights, &means, &prec_chol, &x].iter().all(|v| all_finite(v)) && reg.is_finite();
        if !finite {
            prop_assert!(r.is_err());
        }
        if let Ok(m) = Mixture::new(&weights, &means, &prec_chol) {
            let (mut w, mut nn) = (vec![0.0; x.len() * weights.len()], vec![0.0; x.len()]);
            let _ = m.log_prob(&x, &mut w, &mut nn);
        }
    }
}
