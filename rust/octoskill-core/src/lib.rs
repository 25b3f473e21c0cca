//! Numerical core of octoskill.
//!
//! Pure Rust, no Python: the kernels that run millions of times when a
//! continuum-arm skill is learnt by demonstration and transferred to a robot
//! of constant-curvature modules (Malekzadeh et al., 2014).
//!
//! The modules follow the pipeline:
//! [`link_chain`] (arm as a chain of links) -> [`attractor`] (DS attractor
//! and its double integration) -> [`gmr`] (Gaussian mixture regression, whose GMM [`em`] fits) ->
//! [`constant_curvature`] (robot kinematics) -> [`rollout`] (policy
//! evaluation for self-refinement); [`parallel`] shares their work between
//! the calling thread and rayon's pool.

pub mod attractor;
pub mod constant_curvature;
mod dense;
pub mod em;
pub mod error;
pub mod gmr;
pub mod link_chain;
pub mod parallel;
pub mod rollout;

pub use error::{Error, Result};
