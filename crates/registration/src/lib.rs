//! # universal6d-registration — the similarity fit of the coarse stage
//!
//! Stage 3.2 of the method ("Iterative Coarse Pose Estimation"): given the
//! `M` lifted correspondences between reference object points `P_r` and
//! target camera points `P_t`, estimate the similarity of the paper's eq. 4,
//!
//! ```text
//! (R, T, s) = argmin 1/2 Σ_m || P_t^m − (s R P_r^m + T) ||²
//! ```
//!
//! in closed form with Umeyama's method ([`umeyama`]), inside RANSAC
//! ([`ransac`]) to reject wrong matches (the paper runs up to 1,000
//! hypotheses per iteration).
//!
//! * [`umeyama`] — weighted least-squares similarity or rigid fit, with the
//!   reflection handled as `R = U diag(1, 1, det(U) det(V)) Vᵀ` and typed
//!   degeneracy errors (fewer than 3 points, coincident or collinear points).
//! * [`umeyama_anisotropic`] — per-axis scale in the object frame
//!   (`x' = R diag(s) x + t`), solved by alternation; category instances
//!   differ in aspect ratio.
//! * [`ransac`] — a generic driver over three traits: an [`Estimator`]
//!   (minimal fit, residual, non-minimal refit), a [`Consensus`] policy
//!   ([`InlierCount`], [`Msac`]) and a [`Sampler`] ([`UniformSampler`],
//!   seeded). Local optimisation on improvement, adaptive early stop at a
//!   confidence, and a final weighted refit on all inliers.
//!
//! * [`Solver`] — the fit behind a trait, so that the estimator can take
//!   any robust solver: [`RansacUmeyama`] (the default) and [`Gnc`],
//!   graduated non-convexity with a truncated least-squares cost (Yang et
//!   al. 2020), standalone or warm-started.
//!
//! The driver is sequential on purpose: a 3x3 SVD costs well under a
//! microsecond, so 1,000 hypotheses on 500 correspondences take about a
//! millisecond, and a sequential loop is bit-identical for a given seed on
//! any number of threads.
//!
//! ## Example
//!
//! ```
//! use universal6d_registration::{ransac_similarity, Correspondence, RansacConfig, Threshold};
//! use universal6d_core::Sim3;
//! use nalgebra::{Point3, Rotation3, Vector3};
//!
//! let truth = Sim3::new(Rotation3::new(Vector3::new(0.3, -1.0, 0.5)), Vector3::new(0.1, 0.0, 0.8), 0.2)?;
//! let mut corr: Vec<Correspondence> = (0..60)
//!     .map(|i| {
//!         let f = i as f64;
//!         let p = Point3::new((f * 0.37).sin(), (f * 0.91).cos(), (f * 0.13).sin() * 0.5);
//!         Correspondence::new(p, truth.apply(&p), 1.0)
//!     })
//!     .collect();
//! for c in corr.iter_mut().take(20) {
//!     c.dst.x += 0.5; // gross outliers
//! }
//! let mut config = RansacConfig::default();
//! config.threshold = Threshold::Relative(0.02);
//! let result = ransac_similarity(&corr, &config)?;
//! let est = result.model.expect("a model");
//! assert!(est.rotation_angle_deg(&truth) < 1e-6);
//! assert_eq!(result.inliers.len(), 40);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod anisotropic;
mod error;
mod estimator;
mod plane;
mod ransac;
mod solver;
pub mod synthetic;
mod umeyama;

pub use anisotropic::{AnisotropicSim3, umeyama_anisotropic};
pub use error::{Degeneracy, RegistrationError};
pub use estimator::{AnisotropicEstimator, Correspondence, SimilarityEstimator};
pub use plane::{
    Plane, PlaneEstimator, SUPPORT_PLANE_FITS, SUPPORT_PLANE_TOLERANCE_M, SupportPlane, fit_plane,
    support_plane,
};
pub use ransac::{
    Consensus, Estimator, InlierCount, Msac, RansacConfig, RansacResult, Sampler, Threshold,
    UniformSampler, ransac, ransac_similarity, ransac_umeyama,
};
pub use solver::{Gnc, RansacUmeyama, Solution, Solver, check_input};
pub use umeyama::{Umeyama, umeyama};

/// Result alias with [`RegistrationError`].
pub type Result<T, E = RegistrationError> = std::result::Result<T, E>;
