//! The dynamical system of DS-GMR: a spring-damper pulled by an attractor,
//!
//! ```text
//! x'' = kP (y - x) - kV x'    <=>    y = x + (kV x' + x'') / kP
//! ```
//!
//! integrated with semi-implicit Euler on a uniform grid:
//! `v_{j+1} = v_j + dt a_j`, `x_{j+1} = x_j + dt v_{j+1}`, with
//! `a_j = kP (y_j - x_j) - kV v_j` and `y` held over each step.
//! [`attractor`] inverts exactly that scheme: its velocities are the
//! backward differences `v_j = (x_j - x_{j-1}) / dt` and its accelerations
//! `a_j = (v_{j+1} - v_j) / dt`, starting at rest (`v_0 = 0`, as a reach
//! does). Integrating the attractor of a motion therefore gives the motion
//! back to round-off, and any remaining error of a learnt model is the
//! model's own.
//!
//! Data are laid out as (n_steps, n_channels), row major: every channel (an
//! arm index and a link variable) is an independent scalar system, and the
//! channel loop is innermost so that it vectorises.

use crate::error::{check_finite, check_len, invalid, size, Result};

/// Most Euler sub-steps per grid step; more means gains absurd for the grid.
pub const MAX_SUBSTEPS: usize = 100_000;

/// Largest `sqrt(kP) dt` of one Euler step; coarser steps are sub-divided.
///
/// Semi-implicit Euler on a critically damped oscillator is stable up to
/// `sqrt(kP) dt = 2 (sqrt 2 - 1) = 0.83`; half a unit keeps it accurate too.
pub const MAX_STEP: f64 = 0.5;

/// Spring-damper gains of the dynamical system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Stiffness kP (1/time^2).
    pub kp: f64,
    /// Damping kV (1/time).
    pub kv: f64,
}

impl Gains {
    /// Check the gains: kP > 0, kV >= 0, both finite.
    pub fn new(kp: f64, kv: f64) -> Result<Self> {
        if !(kp.is_finite() && kp > 0.0) {
            return Err(invalid(
                "kp",
                format!("must be a finite number > 0, got {kp}"),
            ));
        }
        if !(kv.is_finite() && kv >= 0.0) {
            return Err(invalid(
                "kv",
                format!("must be a finite number >= 0, got {kv}"),
            ));
        }
        Ok(Gains { kp, kv })
    }

    /// Critical damping, `kV = 2 sqrt(kP)`.
    pub fn critical(kp: f64) -> Result<Self> {
        Gains::new(kp, 2.0 * kp.abs().sqrt())
    }

    /// Number of Euler sub-steps needed for a grid step `dt`.
    ///
    /// The fastest rate of the system is `sqrt(kP)`, or `kV / 2` when it is
    /// over-damped; either must stay within [`MAX_STEP`] per sub-step. More
    /// than [`MAX_SUBSTEPS`] is an error: the gains do not fit the grid.
    pub fn substeps(&self, dt: f64) -> Result<usize> {
        let rate = self.kp.sqrt().max(0.5 * self.kv);
        let n = ((rate * dt) / MAX_STEP).ceil().max(1.0);
        if n.is_finite() && n <= MAX_SUBSTEPS as f64 {
            Ok(n as usize)
        } else {
            let what = if self.kp.sqrt() >= 0.5 * self.kv {
                "kp"
            } else {
                "kv"
            };
            Err(invalid(
                what,
                format!(
                    "needs more than {MAX_SUBSTEPS} Euler sub-steps per grid step dt = {dt:.3e}: \
                     kp = {:.3e}, kv = {:.3e} are too stiff for the time grid",
                    self.kp, self.kv
                ),
            ))
        }
    }
}

fn check_grid(x_len: usize, n_steps: usize, n_channels: usize, dt: f64) -> Result<()> {
    if n_steps < 2 {
        return Err(invalid(
            "n_steps",
            format!("needs at least 2 steps, got {n_steps}"),
        ));
    }
    if n_channels == 0 {
        return Err(invalid("n_channels", "needs at least one channel"));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(invalid(
            "dt",
            format!("must be a finite number > 0, got {dt}"),
        ));
    }
    check_len("x", x_len, size("n_steps", &[n_steps, n_channels])?)
}

/// Attractor `y` of a motion `x`, both (n_steps, n_channels).
pub fn attractor(
    x: &[f64],
    n_steps: usize,
    n_channels: usize,
    dt: f64,
    gains: Gains,
    y: &mut [f64],
) -> Result<()> {
    check_grid(x.len(), n_steps, n_channels, dt)?;
    check_len("y", y.len(), x.len())?;
    check_finite("x", x)?;
    let (kp, kv) = (gains.kp, gains.kv);
    let nc = n_channels;
    for j in 0..n_steps {
        let xj = &x[j * nc..(j + 1) * nc];
        let yj = &mut y[j * nc..(j + 1) * nc];
        for c in 0..nc {
            let v = if j == 0 {
                0.0
            } else {
                (xj[c] - x[(j - 1) * nc + c]) / dt
            };
            // The last sample has no successor: take it as the end of the motion.
            let a = if j + 1 < n_steps {
                ((x[(j + 1) * nc + c] - xj[c]) / dt - v) / dt
            } else {
                0.0
            };
            yj[c] = xj[c] + (kv * v + a) / kp;
        }
    }
    Ok(())
}

/// Integrate the system driven by `y` (n_steps, n_channels) from the state
/// `x0`, `v0` (n_channels each), into `x` (n_steps, n_channels).
///
/// `substeps` Euler steps are taken per grid step, with `y` held; pass
/// [`Gains::substeps`] for a stable choice.
#[allow(clippy::too_many_arguments)]
pub fn integrate(
    y: &[f64],
    n_steps: usize,
    n_channels: usize,
    dt: f64,
    gains: Gains,
    substeps: usize,
    x0: &[f64],
    v0: &[f64],
    x: &mut [f64],
) -> Result<()> {
    check_grid(y.len(), n_steps, n_channels, dt)?;
    check_len("x0", x0.len(), n_channels)?;
    check_len("v0", v0.len(), n_channels)?;
    check_len("out", x.len(), y.len())?;
    if substeps == 0 || substeps > MAX_SUBSTEPS {
        return Err(invalid(
            "substeps",
            format!("must be between 1 and {MAX_SUBSTEPS}, got {substeps}"),
        ));
    }
    check_finite("y", y)?;
    check_finite("x0", x0)?;
    check_finite("v0", v0)?;
    let mut v = v0.to_vec();
    integrate_unchecked(y, n_channels, dt, gains, substeps, x0, &mut v, x);
    Ok(())
}

/// [`integrate`] without argument checks, for callers that validated once
/// (the batched rollouts). `v` holds `v0` on entry and is overwritten.
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate_unchecked(
    y: &[f64],
    nc: usize,
    dt: f64,
    gains: Gains,
    substeps: usize,
    x0: &[f64],
    v: &mut [f64],
    x: &mut [f64],
) {
    let (kp, kv) = (gains.kp, gains.kv);
    let h = dt / substeps as f64;
    x[..nc].copy_from_slice(x0);
    let n_steps = y.len() / nc;
    for j in 0..n_steps - 1 {
        let (done, next) = x.split_at_mut((j + 1) * nc);
        let xn = &mut next[..nc];
        xn.copy_from_slice(&done[j * nc..]);
        let yj = &y[j * nc..(j + 1) * nc];
        for _ in 0..substeps {
            for c in 0..nc {
                let a = kp * (yj[c] - xn[c]) - kv * v[c];
                v[c] += h * a;
                xn[c] += h * v[c];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_attractor_reproduces_motion() {
        let (n, nc, dt) = (50, 3, 1.0 / 49.0);
        let x: Vec<f64> = (0..n * nc)
            .map(|i| {
                let (j, c) = ((i / nc) as f64 * dt, (i % nc) as f64);
                (3.0 * j + c).sin() * (1.0 + c) + j * j
            })
            .collect();
        let g = Gains::critical(200.0).unwrap();
        assert_eq!(g.substeps(dt).unwrap(), 1);
        let mut y = vec![0.0; x.len()];
        attractor(&x, n, nc, dt, g, &mut y).unwrap();
        let mut back = vec![0.0; x.len()];
        integrate(&y, n, nc, dt, g, 1, &x[..nc], &[0.0; 3], &mut back).unwrap();
        let err = x
            .iter()
            .zip(&back)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "max error {err}");
    }

    #[test]
    fn constant_attractor_converges_with_substeps() {
        let g = Gains::critical(1e4).unwrap();
        let (n, dt) = (50, 1.0 / 49.0);
        let sub = g.substeps(dt).unwrap();
        assert!(sub > 1);
        let y = vec![1.0; n];
        let mut x = vec![0.0; n];
        integrate(&y, n, 1, dt, g, sub, &[0.0], &[0.0], &mut x).unwrap();
        assert!((x[n - 1] - 1.0).abs() < 1e-6);
        assert!(
            x.iter().all(|v| *v <= 1.0 + 1e-9),
            "critically damped: no overshoot"
        );
    }

    #[test]
    fn heavy_damping_substeps_stay_stable() {
        let g = Gains::new(100.0, 100.0).unwrap();
        let (n, dt) = (500, 0.04);
        let y = vec![1.0; n];
        let mut x = vec![0.0; n];
        integrate(
            &y,
            n,
            1,
            dt,
            g,
            g.substeps(dt).unwrap(),
            &[0.0],
            &[0.0],
            &mut x,
        )
        .unwrap();
        assert!((x[n - 1] - 1.0).abs() < 1e-6, "{}", x[n - 1]);
    }

    #[test]
    fn bad_arguments_are_errors() {
        assert!(Gains::new(0.0, 1.0).is_err());
        assert!(Gains::new(1.0, f64::NAN).is_err());
        let g = Gains::critical(10.0).unwrap();
        let mut y = vec![0.0; 4];
        assert!(attractor(&[0.0; 4], 1, 4, 0.1, g, &mut y).is_err());
        assert!(attractor(&[0.0; 4], 2, 2, -0.1, g, &mut y).is_err());
        assert!(attractor(&[0.0; 3], 2, 2, 0.1, g, &mut y).is_err());
        let mut x = vec![0.0; 4];
        assert!(integrate(&[0.0; 4], 2, 2, 0.1, g, 1, &[0.0], &[0.0; 2], &mut x).is_err());
    }
}
