//! Criterion benches of the octoskill-core kernels.
//!
//! `cargo bench -p octoskill-benches`; the Python benchmark
//! `python benches/bench.py` compares the same kernels with numpy and the
//! `gmr` package in one run.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use octoskill_core::attractor::{attractor, integrate, Gains};
use octoskill_core::constant_curvature::{
    backbone, end_jacobians, module_frames, tip, tips, transforms,
};
use octoskill_core::em::Mixture;
use octoskill_core::gmr::{Conditional, CovarianceMode};
use octoskill_core::link_chain::{decompose, forward_kinematics, Frames};
use octoskill_core::rollout::{is_output, Limits, Problem, DIM};

/// Deterministic pseudo-random numbers in [-1, 1) (no dependency needed).
fn noise(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

fn model(k: usize, d: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let priors = vec![1.0 / k as f64; k];
    let means = noise(k * d, 1);
    let mut covs = vec![0.0; k * d * d];
    let a = noise(k * d * d, 2);
    for c in 0..k {
        for i in 0..d {
            for j in 0..d {
                let v: f64 = (0..d)
                    .map(|l| a[c * d * d + i * d + l] * a[c * d * d + j * d + l])
                    .sum();
                covs[c * d * d + i * d + j] = v + if i == j { 0.1 } else { 0.0 };
            }
        }
    }
    (priors, means, covs)
}

fn bench_gmr(c: &mut Criterion) {
    let mut g = c.benchmark_group("gmr");
    for &k in &[3usize, 10] {
        let (p, m, s) = model(k, 6);
        let cond = Conditional::new(&p, &m, &s, &[0, 1], &[2, 3, 4, 5]).unwrap();
        for &n in &[2_500usize, 250_000] {
            let x = noise(n * 2, 3);
            let mut mean = vec![0.0; n * 4];
            let mut cov = vec![0.0; n * 16];
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::new(format!("mean_k{k}"), n), &n, |b, _| {
                b.iter(|| cond.predict(black_box(&x), &mut mean, None).unwrap())
            });
            g.bench_with_input(BenchmarkId::new(format!("mean_cov_k{k}"), n), &n, |b, _| {
                b.iter(|| {
                    cond.predict(
                        black_box(&x),
                        &mut mean,
                        Some((&mut cov, CovarianceMode::MomentMatching)),
                    )
                    .unwrap()
                })
            });
        }
    }
    g.finish();
}

fn bench_dynamics(c: &mut Criterion) {
    let (n_t, nc) = (50, 49 * 4);
    let x: Vec<f64> = noise(n_t * nc, 4);
    let g = Gains::critical(600.0).unwrap();
    let dt = 1.0 / 49.0;
    let mut y = vec![0.0; x.len()];
    let mut out = vec![0.0; x.len()];
    let zeros = vec![0.0; nc];
    c.bench_function("attractor_50x49x4", |b| {
        b.iter(|| attractor(black_box(&x), n_t, nc, dt, g, 1, &zeros, &mut y).unwrap())
    });
    c.bench_function("integrate_50x49x4", |b| {
        b.iter(|| integrate(black_box(&y), n_t, nc, dt, g, 1, &x[..nc], &zeros, &mut out).unwrap())
    });
    let links: Vec<f64> = noise(n_t * 49 * 4, 5).iter().map(|v| 0.05 * v).collect();
    let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let mut pts = vec![0.0; n_t * 50 * 3];
    c.bench_function("chain_fk_50x49", |b| {
        b.iter(|| forward_kinematics(black_box(&links), 49, &eye, &mut pts, None).unwrap())
    });
    let params: Vec<f64> = noise(1000 * 2 * 3, 6)
        .iter()
        .map(|v| 0.05 + 0.02 * v.abs())
        .collect();
    let mut bb = vec![0.0; 1000 * 41 * 3];
    c.bench_function("cc_backbone_1000x2x20", |b| {
        b.iter(|| backbone(black_box(&params), 2, 20, &mut bb).unwrap())
    });
}

fn bench_kinematics(c: &mut Criterion) {
    let cfg = [0.3, 1.0, 0.06, -2.0, 0.5, 0.07];
    c.bench_function("cc_tip_2modules", |b| b.iter(|| tip(black_box(&cfg))));
    let n = 1000;
    let a = noise(n, 8);
    let beta: Vec<f64> = noise(n, 9).iter().map(|v| 2.0 * v.abs()).collect();
    let len: Vec<f64> = noise(n, 10).iter().map(|v| 0.05 + 0.04 * v.abs()).collect();
    let mut out = vec![0.0; n * 16];
    c.bench_function("cc_transforms_1000", |b| {
        b.iter(|| transforms(black_box(&a), &beta, &len, &mut out).unwrap())
    });
    let params: Vec<f64> = (0..n * 2)
        .flat_map(|i| [a[i % n], beta[(i + 1) % n], len[(i + 2) % n]])
        .collect();
    let mut tp = vec![0.0; n * 3];
    c.bench_function("cc_tips_1000x2", |b| {
        b.iter(|| tips(black_box(&params), 2, &mut tp).unwrap())
    });
    let mut frames = vec![0.0; n * 2 * 16];
    c.bench_function("cc_module_frames_1000x2", |b| {
        b.iter(|| module_frames(black_box(&params), 2, &mut frames).unwrap())
    });
    let mut jac = vec![0.0; n * 2 * 3 * 6];
    c.bench_function("cc_end_jacobians_1000x2", |b| {
        b.iter(|| end_jacobians(black_box(&params), 2, &mut jac).unwrap())
    });
    // Decomposition of a 50 x 50 motion (the demo's grid): points from a chain.
    let (n_t, n_l) = (50, 49);
    let x: Vec<f64> = noise(n_t * n_l * 4, 11)
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if i % 4 == 3 {
                0.004 + 0.001 * v
            } else {
                0.1 * v
            }
        })
        .collect();
    let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let mut pts = vec![0.0; n_t * (n_l + 1) * 3];
    forward_kinematics(&x, n_l, &eye, &mut pts, None).unwrap();
    let mut back = vec![0.0; x.len()];
    for (name, frames) in [("parallel", Frames::Parallel), ("frenet", Frames::Frenet)] {
        c.bench_function(&format!("chain_decompose_50x50_{name}"), |b| {
            b.iter(|| decompose(black_box(&pts), n_l + 1, &eye, frames, &mut back).unwrap())
        });
    }
}

fn bench_rollouts(c: &mut Criterion) {
    let (k, n_l, n_t) = (3usize, 50usize, 50usize);
    let mut residual = vec![0.0; k * DIM * DIM];
    for comp in 0..k {
        for i in 0..DIM {
            residual[comp * DIM * DIM + i * DIM + i] = 0.05;
        }
    }
    let prob = Problem {
        n_components: k,
        n_modules: 2,
        priors: vec![1.0 / 3.0; 3],
        residual_cov: residual,
        s: (0..n_l).map(|i| i as f64 / (n_l - 1) as f64).collect(),
        module_of_link: (0..n_l).map(|i| i * 2 / n_l).collect(),
        n_t,
        gains: Gains::critical(400.0).unwrap(),
        limits: Limits {
            l0: 0.05,
            max_stretch: 1.8,
            max_beta: 2.0 * std::f64::consts::PI / 3.0,
        },
        eval_times: vec![0.2, 0.5, 1.0],
        targets: vec![0.02, 0.0, 0.1, 0.04, 0.0, 0.1, 0.06, 0.0, 0.08],
        gamma: 30.0,
        x0: None,
        v0: None,
    };
    let n_pol = 1000;
    let policies: Vec<f64> = noise(n_pol * prob.policy_len(), 7)
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if i % prob.policy_len() < k * DIM {
                0.5 + 0.4 * v
            } else {
                0.2 * v
            }
        })
        .collect();
    let mut g = c.benchmark_group("rollouts");
    g.throughput(Throughput::Elements(n_pol as u64));
    g.bench_function("k3_50x50_2modules_x1000", |b| {
        b.iter(|| prob.rollouts(black_box(&policies)).unwrap())
    });
    // As a grid policy is refined: only the centres' outputs (u, v, e)
    // differ, so the batch shares one basis.
    let p = prob.policy_len();
    let outputs_only: Vec<f64> = policies
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let j = i % p;
            if is_output(j, k) {
                *v
            } else {
                policies[j]
            }
        })
        .collect();
    g.bench_function("k3_50x50_2modules_x1000_outputs_only", |b| {
        b.iter(|| prob.rollouts(black_box(&outputs_only)).unwrap())
    });
    g.finish();
}

/// EM on `n` points of a K-cluster mixture in 6-D: the points and a start
/// (weights equal, means on every (n / k)-th point, unit precisions).
fn em_problem(n: usize, k: usize) -> (Vec<f64>, Mixture) {
    let d = 6;
    let centres: Vec<f64> = noise(k * d, 8).iter().map(|v| 2.0 * v).collect();
    let e = noise(n * d, 9);
    let x: Vec<f64> = (0..n * d)
        .map(|i| centres[(i / d * 7 % k) * d + i % d] + 0.3 * e[i])
        .collect();
    let means: Vec<f64> = (0..k)
        .flat_map(|c| x[c * (n / k) * d..(c * (n / k) + 1) * d].to_vec())
        .collect();
    let pc: Vec<f64> = (0..k * d * d)
        .map(|i| if i % (d * d) % (d + 1) == 0 { 1.0 } else { 0.0 })
        .collect();
    (
        x,
        Mixture::new(&vec![1.0 / k as f64; k], &means, &pc).unwrap(),
    )
}

/// One EM iteration, the E-step's log-probabilities alone, and a whole fit (iterations until the lower bound
/// gains less than 1e-3, scikit-learn's default `tol`, at most 100). The
/// pool's size is rayon's default or `RAYON_NUM_THREADS`:
/// `RAYON_NUM_THREADS=1 cargo bench -p octoskill-benches -- em` for one thread.
fn bench_em(c: &mut Criterion) {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into());
    let mut g = c.benchmark_group(format!("em_threads_{threads}"));
    for &(n, k) in &[(2_500usize, 3usize), (2_500, 15), (2_500, 30), (40_000, 15)] {
        let (x, start) = em_problem(n, k);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new(format!("step_k{k}"), n), &n, |b, _| {
            b.iter(|| start.em_step(black_box(&x), 1e-6).unwrap())
        });
        let (mut weighted, mut norm) = (vec![0.0; n * k], vec![0.0; n]);
        g.bench_with_input(BenchmarkId::new(format!("log_prob_k{k}"), n), &n, |b, _| {
            b.iter(|| {
                start
                    .log_prob(black_box(&x), &mut weighted, &mut norm)
                    .unwrap()
            })
        });
        let fit = || {
            let (mut m, mut lb, mut iters) = (start.clone(), f64::NEG_INFINITY, 0);
            while iters < 100 {
                let s = m.em_step(&x, 1e-6).unwrap();
                iters += 1;
                let done = (s.lower_bound - lb).abs() < 1e-3;
                lb = s.lower_bound;
                m = Mixture::new(&s.weights, &s.means, &s.precisions_cholesky).unwrap();
                if done {
                    break;
                }
            }
            (lb, iters)
        };
        let (_, iters) = fit();
        g.bench_with_input(
            BenchmarkId::new(format!("fit_{iters}_iterations_k{k}"), n),
            &n,
            |b, _| b.iter(fit),
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_gmr, bench_dynamics, bench_kinematics, bench_rollouts, bench_em
}
criterion_main!(benches);
