//! The dynamical system of DS-GMR: a spring-damper pulled by an attractor,
//!
//! ```text
//! x'' = kP (y - x) - kV x'    <=>    y = x + (kV x' + x'') / kP
//! ```
//!
//! integrated with semi-implicit Euler on a uniform grid:
//! `v_{j+1} = v_j + h a_j`, `x_{j+1} = x_j + h v_{j+1}`, with
//! `a_j = kP (y_j - x_j) - kV v_j`, `y` held over each grid step of `dt`, and
//! `dt / h` sub-steps per grid step when the gains are stiff for the grid
//! ([`Gains::substeps`]). [`attractor`] inverts exactly that scheme: over one
//! grid step the state moves by an affine map
//! `[x, v]_{j+1} = A [x, v]_j + b y_j` (the sub-steps composed), so
//! `y_j = (x_{j+1} - A_11 x_j - A_12 v_j) / b_1` makes the integrator land on
//! `x_{j+1}`, and `v_{j+1}` follows from the map. With one sub-step this is
//! `y = x + (kV v + a) / kP` with the backward differences
//! `v_j = (x_j - x_{j-1}) / dt` and `a_j = (v_{j+1} - v_j) / dt`. The
//! initial velocity `v_0` is given (zero for an arm at rest). Integrating the
//! attractor of a motion from its own `x_0`, `v_0` with the same sub-steps
//! therefore gives the motion back to round-off, and any remaining error of a
//! learnt model is the model's own. (The recursion for `v` is stable: its
//! factor `A_22 - b_2 A_12 / b_1` is 0 for one sub-step and below 0.2 in
//! magnitude for the sub-step counts [`Gains::substeps`] chooses.)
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
    /// than [`MAX_SUBSTEPS`] is an error: the gains do not fit the grid. A
    /// step at the limit up to round-off counts as within it (`kv dt = 1`
    /// computed as `1 + 2e-16` is one sub-step, not two).
    pub fn substeps(&self, dt: f64) -> Result<usize> {
        let rate = self.kp.sqrt().max(0.5 * self.kv);
        let n = ((rate * dt) / MAX_STEP * (1.0 - 1e-12)).ceil().max(1.0);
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

/// The affine map of one grid step of `substeps` Euler sub-steps with the
/// attractor held: `[x, v, y] -> [x', v']`, as rows `[[A11, A12, b1], [A21, A22, b2]]`.
fn step_map(gains: Gains, dt: f64, substeps: usize) -> [[f64; 3]; 2] {
    let h = dt / substeps as f64;
    let (kp, kv) = (gains.kp, gains.kv);
    // Coefficients of the initial [x, v, y] in the current x and v; y is held,
    // so its own coefficient in y stays [0, 0, 1].
    let (mut rx, mut rv) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let ry = [0.0, 0.0, 1.0];
    for _ in 0..substeps {
        for i in 0..3 {
            rv[i] += h * (kp * (ry[i] - rx[i]) - kv * rv[i]);
            rx[i] += h * rv[i];
        }
    }
    [rx, rv]
}

/// Attractor `y` of a motion `x`, both (n_steps, n_channels), for an
/// integrator taking `substeps` Euler steps per grid step and starting with
/// velocity `v0` (n_channels).
#[allow(clippy::too_many_arguments)]
pub fn attractor(
    x: &[f64],
    n_steps: usize,
    n_channels: usize,
    dt: f64,
    gains: Gains,
    substeps: usize,
    v0: &[f64],
    y: &mut [f64],
) -> Result<()> {
    check_grid(x.len(), n_steps, n_channels, dt)?;
    check_len("y", y.len(), x.len())?;
    check_len("v0", v0.len(), n_channels)?;
    check_substeps(substeps)?;
    check_finite("x", x)?;
    check_finite("v0", v0)?;
    let (kp, kv) = (gains.kp, gains.kv);
    let nc = n_channels;
    let mut v = v0.to_vec();
    if substeps == 1 {
        // The closed form of the map below, with the backward differences.
        for j in 0..n_steps {
            let xj = &x[j * nc..(j + 1) * nc];
            for c in 0..nc {
                // The last sample has no successor: take it as the end of the motion.
                let a = match j + 1 < n_steps {
                    true => ((x[(j + 1) * nc + c] - xj[c]) / dt - v[c]) / dt,
                    false => 0.0,
                };
                y[j * nc + c] = xj[c] + (kv * v[c] + a) / kp;
                v[c] += dt * a;
            }
        }
        return Ok(());
    }
    let [[a11, a12, b1], [a21, a22, b2]] = step_map(gains, dt, substeps);
    for j in 0..n_steps {
        for c in 0..nc {
            let (xj, vj) = (x[j * nc + c], v[c]);
            if j + 1 == n_steps {
                y[j * nc + c] = xj + kv * vj / kp;
                continue;
            }
            let yj = (x[(j + 1) * nc + c] - a11 * xj - a12 * vj) / b1;
            y[j * nc + c] = yj;
            v[c] = a21 * xj + a22 * vj + b2 * yj;
        }
    }
    Ok(())
}

fn check_substeps(substeps: usize) -> Result<()> {
    if substeps == 0 || substeps > MAX_SUBSTEPS {
        return Err(invalid(
            "substeps",
            format!("must be between 1 and {MAX_SUBSTEPS}, got {substeps}"),
        ));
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
    check_substeps(substeps)?;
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
    fn a_step_at_the_limit_up_to_round_off_is_one_substep() {
        // kv dt = 2 * 1.25 * 0.4 = 1 exactly, computed as 1 + 2.2e-16.
        let kp: f64 = 1.375;
        let (kv, dt) = (2.0 * 1.25 * kp.sqrt(), 0.4 / kp.sqrt());
        assert!(0.5 * kv * dt > MAX_STEP);
        assert_eq!(Gains::new(kp, kv).unwrap().substeps(dt).unwrap(), 1);
        assert_eq!(Gains::new(kp, 1.01 * kv).unwrap().substeps(dt).unwrap(), 2);
    }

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
        attractor(&x, n, nc, dt, g, 1, &[0.0; 3], &mut y).unwrap();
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
    fn exact_attractor_with_substeps_and_initial_velocity() {
        // Stiff gains on coarse grids (several sub-steps), a motion that is
        // already moving at t = 0.
        for (kp, n) in [
            (600.0, 40),
            (600.0, 20),
            (2000.0, 30),
            (1e4, 100),
            (100.0, 20),
        ] {
            let (nc, dt) = (3, 1.0 / (n - 1) as f64);
            let x: Vec<f64> = (0..n * nc)
                .map(|i| {
                    let (j, c) = ((i / nc) as f64 * dt, (i % nc) as f64);
                    (3.0 * j + c).sin() * (1.0 + c) + j
                })
                .collect();
            let g = Gains::critical(kp).unwrap();
            let sub = g.substeps(dt).unwrap();
            let v0: Vec<f64> = (0..nc).map(|c| (x[nc + c] - x[c]) / dt).collect();
            let mut y = vec![0.0; x.len()];
            attractor(&x, n, nc, dt, g, sub, &v0, &mut y).unwrap();
            let mut back = vec![0.0; x.len()];
            integrate(&y, n, nc, dt, g, sub, &x[..nc], &v0, &mut back).unwrap();
            let err = x
                .iter()
                .zip(&back)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            // Measured 4e-15 at most; the values are of order 1.
            assert!(
                err < 1e-12,
                "kp {kp}, n {n}, {sub} sub-steps: max error {err}"
            );
        }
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
        assert!(attractor(&[0.0; 4], 1, 4, 0.1, g, 1, &[0.0; 4], &mut y).is_err());
        assert!(attractor(&[0.0; 4], 2, 2, -0.1, g, 1, &[0.0; 2], &mut y).is_err());
        assert!(attractor(&[0.0; 3], 2, 2, 0.1, g, 1, &[0.0; 2], &mut y).is_err());
        assert!(attractor(&[0.0; 4], 2, 2, 0.1, g, 1, &[0.0; 3], &mut y).is_err());
        assert!(attractor(&[0.0; 4], 2, 2, 0.1, g, 0, &[0.0; 2], &mut y).is_err());
        let mut x = vec![0.0; 4];
        assert!(integrate(&[0.0; 4], 2, 2, 0.1, g, 1, &[0.0], &[0.0; 2], &mut x).is_err());
    }
}
