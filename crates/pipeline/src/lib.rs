//! # universal6d-pipeline — the coarse estimator (paper 3.2)
//!
//! [`Estimator::estimate`] implements the keypoint-level coarse stage:
//!
//! 1. crop the target around its mask (square, padded) and extract its
//!    dense features (background blacked out; several backends are fused
//!    with weights, eq. 1);
//! 2. for each reference view (front, back, two sides, precomputed once in a
//!    [`ReferenceModel`]): joint PCA of the pair, cyclical-distance matches
//!    (eq. 3), lifting (target by depth, reference by object coordinates),
//!    RANSAC + Umeyama (eq. 4);
//! 3. re-render the reference at that pose in the target crop's framing and
//!    repeat (the paper's 2 iterations; the re-rendered views of all four
//!    are extracted in one batch). The paper does not say what to do when an
//!    iteration gets worse; here an iteration replaces the previous
//!    estimate only when its confidence improves (the guard);
//! 4. pose hypotheses (not in the paper): every view's pose, plus rotations
//!    of the most confident one about the object's up axis (for categories
//!    that are not rotationally symmetric), each scored by render-and-compare
//!    against the target mask and depth ([`HypothesisConfig`]); the best
//!    score wins. With hypotheses off, the most confident view wins, as in
//!    the paper.
//!
//! 5. optionally the refinement of 3.3 ([`EstimatorBuilder::refinement`],
//!    [`Estimator::refine`]): Adam on pose, per-axis scale and deformation
//!    (crate `universal6d-refine`), with 3D features for the alignment loss
//!    from FPFH, a point network or the lifted 2D features ([`AlignSource`]).
//!
//! ```no_run
//! use std::sync::Arc;
//! use universal6d_core::{io, Category, Intrinsics, RgbdFrame};
//! use universal6d_features2d::DenseDescriptor;
//! use universal6d_pipeline::Estimator;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let estimator = Estimator::builder()
//!     .extractor(Arc::new(DenseDescriptor::default()))
//!     .build()?;
//! let reference = estimator.reference(io::load_mesh("mug.obj")?, Category::Mug)?;
//! let frame = RgbdFrame::new(
//!     io::load_rgb("color.png")?,
//!     io::load_depth("depth.png", 0.001)?,
//!     Intrinsics::real275(),
//! )?;
//! let mask = io::load_instance_ids("mask.png")?.map(|id| *id == 1);
//! let est = estimator.estimate(&frame, &mask, &reference)?;
//! println!("{:?} scale {}", est.pose.translation, est.pose.scale);
//! # Ok(())
//! # }
//! ```

mod compare;
mod estimator;
mod refinement;

pub use compare::CompareScore;
pub use estimator::{
    Estimator, EstimatorBuilder, Hypothesis, HypothesisSource, PoseEstimate, ReferenceModel,
    Timings, ViewDiagnostics,
};
pub use refinement::{AlignSource, RefinementDiagnostics, RefinementSetup};
pub use universal6d_refine::{LossWeights, RefineConfig};

use universal6d_registration::{RansacConfig, Threshold};

/// Errors of the estimator, naming the stage that failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The mask selects nothing.
    #[error("the target mask is empty: nothing to estimate")]
    EmptyMask,
    /// No view produced a pose (too few valid correspondences everywhere).
    #[error("no reference view produced a pose: {0}")]
    NoPose(String),
    /// The builder was given no feature extractor.
    #[error("the estimator needs at least one feature extractor: call EstimatorBuilder::extractor")]
    NoExtractor,
    /// An invalid setting.
    #[error("invalid estimator setting {field} = {value}: expected {hint}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is valid.
        hint: &'static str,
    },
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] universal6d_render::RenderError),
    /// Feature extraction failed.
    #[error(transparent)]
    Features(#[from] universal6d_features2d::Features2dError),
    /// Matching or lifting failed.
    #[error(transparent)]
    Correspond(#[from] universal6d_correspond::CorrespondError),
    /// Registration failed.
    #[error(transparent)]
    Registration(#[from] universal6d_registration::RegistrationError),
    /// Core errors (sizes, intrinsics).
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// Refinement errors.
    #[error(transparent)]
    Refine(#[from] universal6d_refine::RefineError),
    /// 3D feature errors.
    #[error(transparent)]
    Features3d(#[from] universal6d_features3d::Features3dError),
}

/// Pose hypotheses and their render-and-compare scoring (not in the paper).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HypothesisConfig {
    /// Score every view's pose, not only the most confident one's.
    pub per_view: bool,
    /// Rotations of the most confident pose about the object's up (`y`)
    /// axis, evenly spaced (7 = every 45°); skipped for bottles, bowls and
    /// cans, whose shapes cannot tell them apart.
    pub spins: usize,
    /// Side of the comparison crop, pixels.
    pub compare_size: u32,
    /// Depth agreement tolerance, metres.
    pub depth_tolerance: f64,
}

impl HypothesisConfig {
    /// No hypotheses: the most confident view wins (the paper's rule).
    pub const OFF: Self = Self {
        per_view: false,
        spins: 0,
        compare_size: 96,
        depth_tolerance: 0.02,
    };

    /// Whether any scoring happens.
    pub fn enabled(&self) -> bool {
        self.per_view || self.spins > 0
    }
}

impl Default for HypothesisConfig {
    fn default() -> Self {
        Self {
            per_view: true,
            spins: 7,
            compare_size: 96,
            depth_tolerance: 0.02,
        }
    }
}

/// Settings of the coarse stage; the defaults follow the paper where it
/// gives a value (4 views, PCA 64, up to 1,000 RANSAC hypotheses, 2
/// iterations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Reference views.
    pub views: usize,
    /// Elevation of the reference cameras (degrees; not given by the paper).
    pub elevation_deg: f64,
    /// Fraction of the crop the reference fills in its canonical views.
    pub fill: f64,
    /// Side of the square crop fed to the feature extractor.
    pub crop_size: u32,
    /// Padding of the target crop around the mask box.
    pub padding: f64,
    /// PCA dimensions.
    pub pca_dims: usize,
    /// Correspondences per view (the paper's `M`).
    pub matches: usize,
    /// Coarse iterations (1 = no re-rendering).
    pub iterations: usize,
    /// Keep a re-rendered iteration only when its confidence improves.
    pub guard: bool,
    /// RANSAC settings.
    pub ransac: RansacConfig,
    /// Pose hypotheses.
    pub hypotheses: HypothesisConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            views: 4,
            elevation_deg: 20.0,
            fill: 0.85,
            crop_size: 224,
            padding: 0.15,
            pca_dims: 64,
            matches: 50,
            iterations: 2,
            guard: true,
            ransac: RansacConfig {
                threshold: Threshold::Relative(0.05),
                ..RansacConfig::default()
            },
            hypotheses: HypothesisConfig::default(),
        }
    }
}

impl EstimatorConfig {
    pub(crate) fn validate(&self) -> Result<(), PipelineError> {
        let bad =
            |field, value: f64, hint| Err(PipelineError::InvalidConfig { field, value, hint });
        if self.views == 0 {
            return bad("views", 0.0, "at least 1 reference view");
        }
        if self.iterations == 0 {
            return bad("iterations", 0.0, "at least 1 coarse iteration");
        }
        if self.matches < 3 {
            return bad("matches", self.matches as f64, "at least 3 correspondences");
        }
        if self.crop_size < 14 {
            return bad("crop_size", f64::from(self.crop_size), "at least 14 pixels");
        }
        if self.hypotheses.enabled() && self.hypotheses.compare_size < 8 {
            return bad(
                "hypotheses.compare_size",
                f64::from(self.hypotheses.compare_size),
                "at least 8 pixels",
            );
        }
        let t = self.hypotheses.depth_tolerance;
        if !(t.is_finite() && t > 0.0) {
            return bad(
                "hypotheses.depth_tolerance",
                t,
                "a positive distance in metres",
            );
        }
        Ok(())
    }
}
