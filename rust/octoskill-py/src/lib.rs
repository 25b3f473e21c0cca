//! Python binding of octoskill-core: the private module `octoskill._core`.
//!
//! This crate only converts arrays, releases the GIL around the kernels and
//! maps errors: core errors become `ValueError`, and a panic (which the core
//! should never raise) becomes `RuntimeError` instead of aborting Python.
//! The public, validated API is the Python package `octoskill`.

use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::ndarray::{Array1, Array2, Array3, Array4};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArray4, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use octoskill_core::attractor::{self as dynamics, Gains};
use octoskill_core::em::Mixture;
use octoskill_core::error::size;
use octoskill_core::gmr::{Conditional, CovarianceMode};
use octoskill_core::link_chain::Frames;
use octoskill_core::rollout::{Limits, Problem, DIM};
use octoskill_core::{constant_curvature, link_chain, Error};
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyTuple, PyType};

fn to_py(err: Error) -> PyErr {
    PyValueError::new_err(err.to_string())
}

/// Run `f` without the GIL; a panic becomes `RuntimeError`.
fn run<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(e)),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!(
                "internal error in octoskill's native core: {msg}"
            )))
        }
    }
}

/// A contiguous view of a numpy array, or `TypeError`.
fn slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
    name: &str,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| PyTypeError::new_err(format!("{name} must be a C-contiguous array")))
}

/// An empty buffer with room for exactly `n` values, to be filled by a
/// kernel through `spare_capacity_mut` (no zeroing pass over a large output);
/// an impossible size is `MemoryError`, not an abort.
fn with_room(n: usize) -> PyResult<Vec<f64>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| PyMemoryError::new_err(format!("cannot allocate an output of {n} values")))?;
    Ok(v)
}

/// A zeroed buffer of `n` values (see [`with_room`]).
fn zeros(n: usize) -> PyResult<Vec<f64>> {
    let mut v = with_room(n)?;
    v.resize(n, 0.0);
    Ok(v)
}

/// `a * b * ...` for an output size, or `ValueError` naming `name`.
fn out_size(name: &'static str, factors: &[usize]) -> PyResult<usize> {
    size(name, factors).map_err(to_py)
}

fn shape_err(name: &str, want: &str, got: &[usize]) -> PyErr {
    PyValueError::new_err(format!("{name} must have shape {want}, got {got:?}"))
}

fn parse_cov_mode(name: &str) -> PyResult<CovarianceMode> {
    match name {
        "moment" => Ok(CovarianceMode::MomentMatching),
        "weighted" => Ok(CovarianceMode::SquaredWeights),
        other => Err(PyValueError::new_err(format!(
            "cov_mode must be 'moment' or 'weighted', got {other:?}"
        ))),
    }
}

/// GMR mean (N, d_out) and, if `return_cov`, covariance (N, d_out, d_out).
#[pyfunction]
#[pyo3(signature = (priors, means, covariances, x, in_dims, out_dims, return_cov=false, cov_mode="moment"))]
#[allow(clippy::too_many_arguments)]
fn gmr<'py>(
    py: Python<'py>,
    priors: PyReadonlyArray1<'py, f64>,
    means: PyReadonlyArray2<'py, f64>,
    covariances: PyReadonlyArray3<'py, f64>,
    x: PyReadonlyArray2<'py, f64>,
    in_dims: Vec<usize>,
    out_dims: Vec<usize>,
    return_cov: bool,
    cov_mode: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let k = priors.len();
    let d = means.shape()[1];
    if means.shape()[0] != k {
        return Err(shape_err("means", "(K, D)", means.shape()));
    }
    if covariances.shape() != [k, d, d] {
        return Err(shape_err("covariances", "(K, D, D)", covariances.shape()));
    }
    if x.shape()[1] != in_dims.len() {
        return Err(shape_err("x", "(N, len(in_dims))", x.shape()));
    }
    let mode = parse_cov_mode(cov_mode)?;
    let n = x.shape()[0];
    let d_out = out_dims.len();
    let (p, m, c, q) = (
        slice(&priors, "priors")?,
        slice(&means, "means")?,
        slice(&covariances, "covariances")?,
        slice(&x, "x")?,
    );
    let n_mean = out_size("x", &[n, d_out])?;
    let n_cov = match return_cov {
        true => out_size("x", &[n, d_out, d_out])?,
        false => 0,
    };
    let mut mean = with_room(n_mean)?;
    let mut cov = match return_cov {
        true => Some(with_room(n_cov)?),
        false => None,
    };
    let (mean, cov) = run(py, move || {
        let cond = Conditional::new(p, m, c, &in_dims, &out_dims)?;
        let cov_out = cov
            .as_mut()
            .map(|c| (&mut c.spare_capacity_mut()[..n_cov], mode));
        cond.predict_into(q, &mut mean.spare_capacity_mut()[..n_mean], cov_out)?;
        // SAFETY: `predict_into` succeeded, so it wrote every value.
        unsafe {
            mean.set_len(n_mean);
            if let Some(c) = cov.as_mut() {
                c.set_len(n_cov);
            }
        }
        Ok((mean, cov))
    })?;
    let mean = Array2::from_shape_vec((n, d_out), mean)
        .expect("shape matches length")
        .into_pyarray(py);
    match cov {
        None => Ok(mean.into_any()),
        Some(cov) => {
            let cov = Array3::from_shape_vec((n, d_out, d_out), cov)
                .expect("shape matches length")
                .into_pyarray(py);
            Ok((mean, cov).into_pyobject(py)?.into_any())
        }
    }
}

/// GMR responsibilities h_k(x), shape (N, K).
#[pyfunction]
fn gmr_responsibilities<'py>(
    py: Python<'py>,
    priors: PyReadonlyArray1<'py, f64>,
    means: PyReadonlyArray2<'py, f64>,
    covariances: PyReadonlyArray3<'py, f64>,
    x: PyReadonlyArray2<'py, f64>,
    in_dims: Vec<usize>,
    out_dims: Vec<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let k = priors.len();
    let n = x.shape()[0];
    let (p, m, c, q) = (
        slice(&priors, "priors")?,
        slice(&means, "means")?,
        slice(&covariances, "covariances")?,
        slice(&x, "x")?,
    );
    let mut h = zeros(out_size("x", &[n, k])?)?;
    let h = run(py, move || {
        let cond = Conditional::new(p, m, c, &in_dims, &out_dims)?;
        cond.responsibilities(q, &mut h)?;
        Ok(h)
    })?;
    Ok(Array2::from_shape_vec((n, k), h)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// A full-covariance GMM's shapes: K and D from weights (K,) and means (K, D),
/// checked against precisions_cholesky (K, D, D) and x (N, D); then (N, K, D)
/// and the views of x, weights, means and precisions_cholesky.
#[allow(clippy::type_complexity)]
fn gmm_args<'a>(
    weights: &'a PyReadonlyArray1<'_, f64>,
    means: &'a PyReadonlyArray2<'_, f64>,
    precisions_cholesky: &'a PyReadonlyArray3<'_, f64>,
    x: &'a PyReadonlyArray2<'_, f64>,
) -> PyResult<((usize, usize, usize), [&'a [f64]; 4])> {
    let (k, d) = (weights.len(), means.shape()[1]);
    if means.shape()[0] != k {
        return Err(shape_err("means", "(K, D)", means.shape()));
    }
    if precisions_cholesky.shape() != [k, d, d] {
        return Err(shape_err(
            "precisions_cholesky",
            "(K, D, D)",
            precisions_cholesky.shape(),
        ));
    }
    if x.shape()[1] != d {
        return Err(shape_err("x", "(N, D)", x.shape()));
    }
    let views = [
        slice(x, "x")?,
        slice(weights, "weights")?,
        slice(means, "means")?,
        slice(precisions_cholesky, "precisions_cholesky")?,
    ];
    Ok(((x.shape()[0], k, d), views))
}

/// One EM iteration of a full-covariance GMM on x (N, D), E and M steps fused:
/// (lower_bound, weights (K,), means (K, D), covariances (K, D, D), precisions_cholesky (K, D, D)).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn gmm_em_step<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
    means: PyReadonlyArray2<'py, f64>,
    precisions_cholesky: PyReadonlyArray3<'py, f64>,
    reg_covar: f64,
) -> PyResult<(
    f64,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
)> {
    let ((_, k, d), [xs, w, m, p]) = gmm_args(&weights, &means, &precisions_cholesky, &x)?;
    let step = run(py, move || Mixture::new(w, m, p)?.em_step(xs, reg_covar))?;
    let square = |v: Vec<f64>| {
        Array3::from_shape_vec((k, d, d), v)
            .expect("shape matches length")
            .into_pyarray(py)
    };
    Ok((
        step.lower_bound,
        Array1::from_vec(step.weights).into_pyarray(py),
        Array2::from_shape_vec((k, d), step.means)
            .expect("shape matches length")
            .into_pyarray(py),
        square(step.covariances),
        square(step.precisions_cholesky),
    ))
}

/// Weighted log-probabilities ln w_k N(x | mu_k, S_k) (N, K) of x (N, D) and
/// their log-sum-exp over the components (N,).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn gmm_log_prob<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
    means: PyReadonlyArray2<'py, f64>,
    precisions_cholesky: PyReadonlyArray3<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
    let ((n, k, _), [xs, w, m, p]) = gmm_args(&weights, &means, &precisions_cholesky, &x)?;
    let mut weighted = zeros(out_size("x", &[n, k])?)?;
    let mut norm = zeros(n)?;
    let (weighted, norm) = run(py, move || {
        Mixture::new(w, m, p)?.log_prob(xs, &mut weighted, &mut norm)?;
        Ok((weighted, norm))
    })?;
    Ok((
        Array2::from_shape_vec((n, k), weighted)
            .expect("shape matches length")
            .into_pyarray(py),
        Array1::from_vec(norm).into_pyarray(py),
    ))
}

/// `substeps` if given, else the stable count `integrate` chooses.
fn substeps_or_stable(g: Gains, dt: f64, substeps: Option<usize>) -> Result<usize, Error> {
    substeps.map_or_else(|| g.substeps(dt), Ok)
}

/// Attractor of a motion x (n_steps, n_channels) on a uniform grid, for an
/// integrator starting with velocity v0 and taking `substeps` Euler steps per
/// grid step (default: the stable count `integrate` chooses).
#[pyfunction]
#[pyo3(signature = (x, dt, kp, kv, v0, substeps=None))]
fn attractor<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    dt: f64,
    kp: f64,
    kv: f64,
    v0: PyReadonlyArray1<'py, f64>,
    substeps: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (n, nc) = (x.shape()[0], x.shape()[1]);
    let (xs, v0s) = (slice(&x, "x")?, slice(&v0, "v0")?);
    let mut y = zeros(xs.len())?;
    let y = run(py, move || {
        let g = Gains::new(kp, kv)?;
        let sub = substeps_or_stable(g, dt, substeps)?;
        dynamics::attractor(xs, n, nc, dt, g, sub, v0s, &mut y)?;
        Ok(y)
    })?;
    Ok(Array2::from_shape_vec((n, nc), y)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Double integration of the system driven by y (n_steps, n_channels).
#[pyfunction]
#[pyo3(signature = (y, dt, kp, kv, x0, v0, substeps=None))]
#[allow(clippy::too_many_arguments)]
fn integrate<'py>(
    py: Python<'py>,
    y: PyReadonlyArray2<'py, f64>,
    dt: f64,
    kp: f64,
    kv: f64,
    x0: PyReadonlyArray1<'py, f64>,
    v0: PyReadonlyArray1<'py, f64>,
    substeps: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (n, nc) = (y.shape()[0], y.shape()[1]);
    let (ys, x0s, v0s) = (slice(&y, "y")?, slice(&x0, "x0")?, slice(&v0, "v0")?);
    let mut x = zeros(ys.len())?;
    let x = run(py, move || {
        let g = Gains::new(kp, kv)?;
        let sub = substeps_or_stable(g, dt, substeps)?;
        dynamics::integrate(ys, n, nc, dt, g, sub, x0s, v0s, &mut x)?;
        Ok(x)
    })?;
    Ok(Array2::from_shape_vec((n, nc), x)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Number of Euler sub-steps the integrator takes per grid step.
#[pyfunction]
fn substeps(kp: f64, kv: f64, dt: f64) -> PyResult<usize> {
    Gains::new(kp, kv)
        .and_then(|g| g.substeps(dt))
        .map_err(to_py)
}

/// Link-chain forward kinematics: points (n_t, n_links + 1, 3) [, frames].
#[pyfunction]
#[pyo3(signature = (x, base, return_frames=false))]
fn chain_positions<'py>(
    py: Python<'py>,
    x: PyReadonlyArray3<'py, f64>,
    base: PyReadonlyArray2<'py, f64>,
    return_frames: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let s = x.shape();
    let (nt, nl) = (s[0], s[1]);
    if s[2] != 4 {
        return Err(shape_err("x", "(n_t, n_links, 4)", s));
    }
    if base.shape() != [3, 3] {
        return Err(shape_err("base", "(3, 3)", base.shape()));
    }
    let (xs, bs) = (slice(&x, "x")?, slice(&base, "base")?);
    let mut pts = zeros(out_size("x", &[nt, nl + 1, 3])?)?;
    let mut frames = match return_frames {
        true => Some(zeros(out_size("x", &[nt, nl, 9])?)?),
        false => None,
    };
    let (pts, frames) = run(py, move || {
        link_chain::forward_kinematics(xs, nl, bs, &mut pts, frames.as_deref_mut())?;
        Ok((pts, frames))
    })?;
    let pts: Bound<'py, PyArray3<f64>> = Array3::from_shape_vec((nt, nl + 1, 3), pts)
        .expect("shape matches length")
        .into_pyarray(py);
    match frames {
        None => Ok(pts.into_any()),
        Some(f) => {
            let f: Bound<'py, PyArray4<f64>> = Array4::from_shape_vec((nt, nl, 3, 3), f)
                .expect("shape matches length")
                .into_pyarray(py);
            Ok((pts, f).into_pyobject(py)?.into_any())
        }
    }
}

/// Constant-curvature module transforms, (n, 4, 4), from three (n,) arrays.
#[pyfunction]
fn cc_transforms<'py>(
    py: Python<'py>,
    alpha: PyReadonlyArray1<'py, f64>,
    beta: PyReadonlyArray1<'py, f64>,
    length: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let n = alpha.len();
    let (a, b, l) = (
        slice(&alpha, "alpha")?,
        slice(&beta, "beta")?,
        slice(&length, "length")?,
    );
    let mut out = zeros(out_size("alpha", &[n, 16])?)?;
    let out = run(py, move || {
        constant_curvature::transforms(a, b, l, &mut out)?;
        Ok(out)
    })?;
    Ok(Array3::from_shape_vec((n, 4, 4), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Points along chains of modules: params (n, n_modules, 3) -> (n, n_modules * per_module + 1, 3).
#[pyfunction]
fn cc_backbone<'py>(
    py: Python<'py>,
    params: PyReadonlyArray3<'py, f64>,
    per_module: usize,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let (n, nm, ps) = chains(&params)?;
    let n_pts = out_size("per_module", &[nm, per_module])?
        .checked_add(1)
        .ok_or_else(|| PyValueError::new_err("per_module: output size too large"))?;
    let mut out = zeros(out_size("per_module", &[n, n_pts, 3])?)?;
    let out = run(py, move || {
        constant_curvature::backbone(ps, nm, per_module, &mut out)?;
        Ok(out)
    })?;
    Ok(Array3::from_shape_vec((n, n_pts, 3), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// The (n, 3) shape of module triples, or `ValueError`.
fn triples<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<(usize, &'a [f64])> {
    if a.shape()[1] != 3 {
        return Err(shape_err(name, "(n, 3)", a.shape()));
    }
    Ok((a.shape()[0], slice(a, name)?))
}

/// Chains of modules (n, n_modules, 3), or `ValueError`.
fn chains<'a>(a: &'a PyReadonlyArray3<'_, f64>) -> PyResult<(usize, usize, &'a [f64])> {
    let s = a.shape();
    if s[2] != 3 {
        return Err(shape_err("params", "(n, n_modules, 3)", s));
    }
    Ok((s[0], s[1], slice(a, "params")?))
}

/// A kernel over chains params (n, n_modules, 3), run with the GIL released, into
/// n x `per_chain` values (a 0 in `per_chain` stands for n_modules); returns
/// (n, n_modules, the values).
fn on_chains(
    py: Python<'_>,
    params: &PyReadonlyArray3<'_, f64>,
    per_chain: &[usize],
    kernel: impl FnOnce(&[f64], usize, &mut [f64]) -> Result<(), Error> + Send,
) -> PyResult<(usize, usize, Vec<f64>)> {
    let (n, nm, ps) = chains(params)?;
    let mut shape = vec![n];
    shape.extend(per_chain.iter().map(|&d| if d == 0 { nm } else { d }));
    let mut out = zeros(out_size("params", &shape)?)?;
    let out = run(py, move || {
        kernel(ps, nm, &mut out)?;
        Ok(out)
    })?;
    Ok((n, nm, out))
}

/// Module end frames (n, n_modules, 4, 4), cumulative, of chains params (n, n_modules, 3).
#[pyfunction]
fn cc_frames<'py>(
    py: Python<'py>,
    params: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray4<f64>>> {
    let (n, nm, out) = on_chains(py, &params, &[0, 16], constant_curvature::module_frames)?;
    Ok(Array4::from_shape_vec((n, nm, 4, 4), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Tip positions (n, 3) of chains params (n, n_modules, 3).
#[pyfunction]
fn cc_tips<'py>(
    py: Python<'py>,
    params: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (n, _, out) = on_chains(py, &params, &[3], constant_curvature::tips)?;
    Ok(Array2::from_shape_vec((n, 3), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Jacobians (n, n_modules, 3, 3 n_modules) of the module end points of chains
/// params (n, n_modules, 3) with respect to every [alpha, beta, L].
#[pyfunction]
fn cc_end_jacobians<'py>(
    py: Python<'py>,
    params: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray4<f64>>> {
    let (n, nm, out) = on_chains(
        py,
        &params,
        &[0, 3, 3, 0],
        constant_curvature::end_jacobians,
    )?;
    Ok(Array4::from_shape_vec((n, nm, 3, 3 * nm), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Modules (n, 3) of [alpha, beta, L] clipped onto the limits, and whether each moved.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn cc_clip<'py>(
    py: Python<'py>,
    params: PyReadonlyArray2<'py, f64>,
    l0: f64,
    max_stretch: f64,
    max_beta: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<bool>>)> {
    let (n, ps) = triples(&params, "params")?;
    let limits = Limits {
        l0,
        max_stretch,
        max_beta,
    };
    let mut out = zeros(out_size("params", &[n, 3])?)?;
    let mut moved = vec![false; n];
    let (out, moved) = run(py, move || {
        limits.clip_all(ps, &mut out, &mut moved)?;
        Ok((out, moved))
    })?;
    let out = Array2::from_shape_vec((n, 3), out)
        .expect("shape matches length")
        .into_pyarray(py);
    Ok((out, Array1::from_vec(moved).into_pyarray(py)))
}

/// Whether each module (n, 3) of [alpha, beta, L] is within the limits (relative slack rtol).
#[pyfunction]
fn cc_within_limits<'py>(
    py: Python<'py>,
    params: PyReadonlyArray2<'py, f64>,
    l0: f64,
    max_stretch: f64,
    max_beta: f64,
    rtol: f64,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let (n, ps) = triples(&params, "params")?;
    let limits = Limits {
        l0,
        max_stretch,
        max_beta,
    };
    let mut ok = vec![false; n];
    let ok = run(py, move || {
        limits.contains_all(ps, rtol, &mut ok)?;
        Ok(ok)
    })?;
    Ok(Array1::from_vec(ok).into_pyarray(py))
}

fn map_uve<'py>(
    py: Python<'py>,
    values: PyReadonlyArray2<'py, f64>,
    l0: f64,
    inverse: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (n, vs) = triples(&values, if inverse { "uve" } else { "params" })?;
    let mut out = zeros(out_size("params", &[n, 3])?)?;
    let out = run(py, move || {
        constant_curvature::map_uve(vs, l0, inverse, &mut out)?;
        Ok(out)
    })?;
    Ok(Array2::from_shape_vec((n, 3), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// [alpha, beta, L] (n, 3) -> [beta cos alpha, beta sin alpha, L / l0 - 1].
#[pyfunction]
fn cc_to_uve<'py>(
    py: Python<'py>,
    params: PyReadonlyArray2<'py, f64>,
    l0: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    map_uve(py, params, l0, false)
}

/// [u, v, e] (n, 3) -> [atan2(v, u), hypot(u, v), l0 (1 + e)].
#[pyfunction]
fn cc_from_uve<'py>(
    py: Python<'py>,
    uve: PyReadonlyArray2<'py, f64>,
    l0: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    map_uve(py, uve, l0, true)
}

/// ZYX Euler angles [th_z, th_y, th_x] (n, 3) of rotations r (n, 3, 3).
#[pyfunction]
fn euler_zyx_angles<'py>(
    py: Python<'py>,
    r: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let s = r.shape();
    if s[1..] != [3, 3] {
        return Err(shape_err("r", "(n, 3, 3)", s));
    }
    let n = s[0];
    let rs = slice(&r, "r")?;
    let mut out = zeros(out_size("r", &[n, 3])?)?;
    let out = run(py, move || {
        link_chain::euler_zyx_angles_all(rs, &mut out)?;
        Ok(out)
    })?;
    Ok(Array2::from_shape_vec((n, 3), out)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// Link variables x (n_t, n_s - 1, 4) of points (n_t, n_s, 3) from the base orientation (3, 3).
#[pyfunction]
fn chain_decompose<'py>(
    py: Python<'py>,
    points: PyReadonlyArray3<'py, f64>,
    base: PyReadonlyArray2<'py, f64>,
    frames: &str,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let frames = match frames {
        "parallel" => Frames::Parallel,
        "frenet" => Frames::Frenet,
        other => {
            return Err(PyValueError::new_err(format!(
                "frames must be 'parallel' or 'frenet', got {other:?}"
            )))
        }
    };
    let s = points.shape();
    let (nt, ns) = (s[0], s[1]);
    if s[2] != 3 || ns < 2 {
        return Err(shape_err("arm", "(n_t, n_s >= 2, 3)", s));
    }
    if base.shape() != [3, 3] {
        return Err(shape_err("base_rotation", "(3, 3)", base.shape()));
    }
    let (ps, bs) = (slice(&points, "arm")?, slice(&base, "base_rotation")?);
    let mut x = zeros(out_size("arm", &[nt, ns - 1, 4])?)?;
    let x = run(py, move || {
        link_chain::decompose(ps, ns, bs, frames, &mut x)?;
        Ok(x)
    })?;
    Ok(Array3::from_shape_vec((nt, ns - 1, 4), x)
        .expect("shape matches length")
        .into_pyarray(py))
}

/// A rollout problem: everything but the policy vectors (see octoskill-core's `rollout`).
#[pyclass(module = "octoskill._core", frozen)]
struct RolloutProblem {
    inner: Problem,
}

impl RolloutProblem {
    /// An initial state as an (n_modules, 3) array.
    fn state<'py>(
        &self,
        py: Python<'py>,
        v: &Option<Vec<f64>>,
    ) -> Option<Bound<'py, PyArray2<f64>>> {
        v.as_ref().map(|v| {
            Array2::from_shape_vec((self.inner.n_modules, 3), v.clone())
                .expect("validated length")
                .into_pyarray(py)
        })
    }
}

#[pymethods]
impl RolloutProblem {
    #[new]
    #[pyo3(signature = (priors, residual_cov, s, module_of_link, n_t, kp, kv, l0, max_stretch, max_beta, eval_times, targets, gamma, x0=None, v0=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        priors: PyReadonlyArray1<'_, f64>,
        residual_cov: PyReadonlyArray3<'_, f64>,
        s: PyReadonlyArray1<'_, f64>,
        module_of_link: Vec<usize>,
        n_t: usize,
        kp: f64,
        kv: f64,
        l0: f64,
        max_stretch: f64,
        max_beta: f64,
        eval_times: Vec<f64>,
        targets: PyReadonlyArray2<'_, f64>,
        gamma: f64,
        x0: Option<PyReadonlyArray2<'_, f64>>,
        v0: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<Self> {
        let n_modules = module_of_link.iter().max().map_or(0, |m| m + 1);
        let state =
            |a: &Option<PyReadonlyArray2<'_, f64>>, name: &str| -> PyResult<Option<Vec<f64>>> {
                match a {
                    None => Ok(None),
                    Some(a) if a.shape() != [n_modules, 3] => {
                        Err(shape_err(name, &format!("({n_modules}, 3)"), a.shape()))
                    }
                    Some(a) => Ok(Some(slice(a, name)?.to_vec())),
                }
            };
        let inner = Problem {
            n_components: priors.len(),
            n_modules,
            priors: slice(&priors, "priors")?.to_vec(),
            residual_cov: slice(&residual_cov, "residual_cov")?.to_vec(),
            s: slice(&s, "s")?.to_vec(),
            module_of_link,
            n_t,
            gains: Gains::new(kp, kv).map_err(to_py)?,
            limits: Limits {
                l0,
                max_stretch,
                max_beta,
            },
            eval_times,
            targets: slice(&targets, "targets")?.to_vec(),
            gamma,
            x0: state(&x0, "x0")?,
            v0: state(&v0, "v0")?,
        };
        inner.validate().map_err(to_py)?;
        Ok(RolloutProblem { inner })
    }

    /// Pickled as its constructor arguments (every one is a getter).
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let p = slf.get();
        let args: Vec<Bound<'py, PyAny>> = vec![
            p.priors(py).into_any(),
            p.residual_cov(py).into_any(),
            p.s(py).into_any(),
            p.module_of_link().into_pyobject(py)?.into_any(),
            p.n_t().into_pyobject(py)?.into_any(),
            p.kp().into_pyobject(py)?.into_any(),
            p.kv().into_pyobject(py)?.into_any(),
            p.l0().into_pyobject(py)?.into_any(),
            p.max_stretch().into_pyobject(py)?.into_any(),
            p.max_beta().into_pyobject(py)?.into_any(),
            p.eval_times().into_pyobject(py)?.into_any(),
            p.targets(py).into_any(),
            p.gamma().into_pyobject(py)?.into_any(),
            p.x0(py).into_pyobject(py)?.into_any(),
            p.v0(py).into_pyobject(py)?.into_any(),
        ];
        Ok((slf.get_type(), PyTuple::new(py, args)?))
    }

    /// Priors of the policy GMM, (K,).
    #[getter]
    fn priors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.priors)
    }

    /// Covariances minus their first eigencomponent, (K, 5, 5).
    #[getter]
    fn residual_cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let k = self.inner.n_components;
        Array3::from_shape_vec((k, DIM, DIM), self.inner.residual_cov.clone())
            .expect("validated length")
            .into_pyarray(py)
    }

    /// Arm index of every link of the grid, (n_links,).
    #[getter]
    fn s<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.s)
    }

    /// Module of every link.
    #[getter]
    fn module_of_link(&self) -> Vec<usize> {
        self.inner.module_of_link.clone()
    }

    /// Time steps of the grid.
    #[getter]
    fn n_t(&self) -> usize {
        self.inner.n_t
    }

    /// Stiffness kP (normalised time).
    #[getter]
    fn kp(&self) -> f64 {
        self.inner.gains.kp
    }

    /// Damping kV (normalised time).
    #[getter]
    fn kv(&self) -> f64 {
        self.inner.gains.kv
    }

    /// Rest (minimum) module length L0.
    #[getter]
    fn l0(&self) -> f64 {
        self.inner.limits.l0
    }

    /// Maximum module length as a multiple of L0.
    #[getter]
    fn max_stretch(&self) -> f64 {
        self.inner.limits.max_stretch
    }

    /// Maximum bending angle.
    #[getter]
    fn max_beta(&self) -> f64 {
        self.inner.limits.max_beta
    }

    /// The limits as (l0, max_stretch, max_beta).
    #[getter]
    fn limits(&self) -> (f64, f64, f64) {
        let l = self.inner.limits;
        (l.l0, l.max_stretch, l.max_beta)
    }

    /// Evaluation times.
    #[getter]
    fn eval_times(&self) -> Vec<f64> {
        self.inner.eval_times.clone()
    }

    /// Target tips at the evaluation times, (n_eval, 3).
    #[getter]
    fn targets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        Array2::from_shape_vec((self.inner.eval_times.len(), 3), self.inner.targets.clone())
            .expect("validated length")
            .into_pyarray(py)
    }

    /// Reward bandwidth gamma (1/m).
    #[getter]
    fn gamma(&self) -> f64 {
        self.inner.gamma
    }

    /// Number of GMM components K.
    #[getter]
    fn n_components(&self) -> usize {
        self.inner.n_components
    }

    /// Number of modules.
    #[getter]
    fn n_modules(&self) -> usize {
        self.inner.n_modules
    }

    /// Initial module state [u, v, e], (n_modules, 3), or None (the attractor at t = 0).
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.state(py, &self.inner.x0)
    }

    /// Initial velocity of [u, v, e], (n_modules, 3), or None (at rest).
    #[getter]
    fn v0<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.state(py, &self.inner.v0)
    }

    /// Length of a policy vector.
    #[getter]
    fn policy_len(&self) -> usize {
        self.inner.policy_len()
    }

    /// Roll out policies (n, policy_len): (reward, error, tips, projected, violations).
    #[allow(clippy::type_complexity)]
    fn rollouts<'py>(
        &self,
        py: Python<'py>,
        policies: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray3<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<u64>>,
    )> {
        let p = self.inner.policy_len();
        if policies.shape()[1] != p {
            return Err(shape_err(
                "policies",
                &format!("(n, {p})"),
                policies.shape(),
            ));
        }
        let ps = slice(&policies, "policies")?;
        let prob = &self.inner;
        let outs = run(py, || prob.rollouts(ps))?;
        let n = outs.len();
        let n_eval = prob.eval_times.len();
        let reward = Array1::from_iter(outs.iter().map(|o| o.reward)).into_pyarray(py);
        let error = Array1::from_iter(outs.iter().map(|o| o.error)).into_pyarray(py);
        let tips = Array3::from_shape_vec(
            (n, n_eval, 3),
            outs.iter().flat_map(|o| o.tips.iter().copied()).collect(),
        )
        .expect("shape matches length")
        .into_pyarray(py);
        let projected = Array1::from_iter(outs.iter().map(|o| o.projected)).into_pyarray(py);
        let violations =
            Array1::from_iter(outs.iter().map(|o| o.violations as u64)).into_pyarray(py);
        Ok((reward, error, tips, projected, violations))
    }

    /// The motion [u, v, e] before the limits as an affine function of the
    /// centres' outputs: (g (n_t, n_modules, K), h (n_t, n_modules, 3)).
    #[allow(clippy::type_complexity)]
    fn basis<'py>(
        &self,
        py: Python<'py>,
        policy: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>)> {
        let ps = slice(&policy, "policy")?;
        let prob = &self.inner;
        let b = run(py, || prob.basis(ps))?;
        let (n_t, n_m) = (prob.n_t, prob.n_modules);
        let g = Array3::from_shape_vec((n_t, n_m, b.n_components), b.g)
            .expect("shape matches length")
            .into_pyarray(py);
        let h = Array3::from_shape_vec((n_t, n_m, 3), b.h)
            .expect("shape matches length")
            .into_pyarray(py);
        Ok((g, h))
    }

    /// Module parameters [alpha, beta, L] of one policy over the grid, (n_t, n_modules, 3).
    fn motion<'py>(
        &self,
        py: Python<'py>,
        policy: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray3<f64>>, bool)> {
        let ps = slice(&policy, "policy")?;
        let prob = &self.inner;
        let (params, projected) = run(py, || prob.motion(ps))?;
        let arr = Array3::from_shape_vec((prob.n_t, prob.n_modules, 3), params)
            .expect("shape matches length")
            .into_pyarray(py);
        Ok((arr, projected))
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(gmr, m)?)?;
    m.add_function(wrap_pyfunction!(gmr_responsibilities, m)?)?;
    m.add_function(wrap_pyfunction!(gmm_em_step, m)?)?;
    m.add_function(wrap_pyfunction!(gmm_log_prob, m)?)?;
    m.add_function(wrap_pyfunction!(attractor, m)?)?;
    m.add_function(wrap_pyfunction!(integrate, m)?)?;
    m.add_function(wrap_pyfunction!(substeps, m)?)?;
    m.add_function(wrap_pyfunction!(chain_positions, m)?)?;
    m.add_function(wrap_pyfunction!(cc_transforms, m)?)?;
    m.add_function(wrap_pyfunction!(cc_backbone, m)?)?;
    m.add_function(wrap_pyfunction!(cc_frames, m)?)?;
    m.add_function(wrap_pyfunction!(cc_tips, m)?)?;
    m.add_function(wrap_pyfunction!(cc_end_jacobians, m)?)?;
    m.add_function(wrap_pyfunction!(cc_clip, m)?)?;
    m.add_function(wrap_pyfunction!(cc_within_limits, m)?)?;
    m.add_function(wrap_pyfunction!(cc_to_uve, m)?)?;
    m.add_function(wrap_pyfunction!(cc_from_uve, m)?)?;
    m.add_function(wrap_pyfunction!(euler_zyx_angles, m)?)?;
    m.add_function(wrap_pyfunction!(chain_decompose, m)?)?;
    m.add_class::<RolloutProblem>()?;
    m.add("MAX_STEP", dynamics::MAX_STEP)?;
    m.add("MAX_SUBSTEPS", dynamics::MAX_SUBSTEPS)?;
    m.add("POLICY_DIM", DIM)?;
    Ok(())
}
