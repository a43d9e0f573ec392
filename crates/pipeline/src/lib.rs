//! # universal6d-pipeline — the coarse estimator (paper 3.2)
//!
//! [`Estimator::estimate`] implements the keypoint-level coarse stage:
//!
//! 0. check the input ([`Warning`]: mask at the border, tiny mask, mask over
//!    the whole frame, little or implausible depth) and, when a supporting
//!    plane is found around the mask, turn the target upright: the frame is
//!    re-seen by the camera rolled so that the plane's normal points up in
//!    the image ([`UprightConfig`], [`upright_roll`]; not in the paper,
//!    whose 4 reference views are rendered upright while DINOv2 is not
//!    rotation invariant). The pose is rotated back at the end;
//! 1. crop the target around its mask (square, padded) and extract its
//!    dense features (background blacked out; several backends are fused
//!    with weights, eq. 1);
//! 2. for each reference view (front, back, two sides, precomputed once in a
//!    [`ReferenceModel`]): joint PCA of the pair, cyclical-distance matches
//!    (eq. 3), lifting (target by depth, reference by object coordinates),
//!    RANSAC + Umeyama (eq. 4; any [`Solver`] through [`EstimatorBuilder::solver`]);
//! 3. re-render the reference at that pose in the target crop's framing and
//!    repeat (the paper's 2 iterations; the re-rendered views of all four
//!    are extracted in one batch). The paper does not say what to do when an
//!    iteration gets worse; here an iteration replaces the previous
//!    estimate only when its confidence improves (the guard);
//! 4. pose hypotheses (not in the paper): every view's pose, then turns of
//!    the most confident one (and of the best-scoring one): spins about the
//!    object's up axis (for categories that are not rotationally
//!    symmetric), the two upside-down flips, and the pose stood upright on
//!    the supporting plane with its spins. Each is scored by
//!    render-and-compare: mask IoU that forgives pixels the depth says may
//!    be hidden, depth agreement, agreement of the target's features with
//!    the reference views' features at the same surface points (what tells
//!    a keyboard from the back of a lid, at no extra forward pass) and a
//!    soft upright prior ([`HypothesisConfig`], [`CompareScore`]). Each is
//!    first fitted to the depth points; the upright ones also about the
//!    plane's normal, keeping the better fit
//!    ([`HypothesisConfig::upright_refit`]). The best score wins, after one
//!    more fit from a start at the target's size
//!    ([`HypothesisConfig::size_refit`]). With hypotheses off, the most
//!    confident view wins, as in the paper.
//!
//!    The views' pairs (step 2, and step 3's re-rendered ones) and the
//!    hypotheses' scores and fits run in parallel (rayon); each result keeps
//!    its slot, so an estimate does not depend on the thread count.
//!
//! 5. optionally the refinement of 3.3 ([`EstimatorBuilder::refinement`],
//!    [`Estimator::refine`]; any [`PoseRefiner`] through
//!    [`EstimatorBuilder::refiner`]): Adam on pose, per-axis scale and deformation
//!    (crate `universal6d-refine`), with 3D features for the alignment loss
//!    from FPFH, a point network or the lifted 2D features ([`AlignSource`]).
//!    A winner that stands upright on the plane
//!    ([`PoseEstimate::upright_axis`]) is refined turning only about the
//!    plane's normal ([`RefinementSetup::keep_upright`]; not in the paper).
//!
//! 6. tracking over a sequence ([`Tracker`]; the paper only proposes it):
//!    a full estimate on the first frame, then each frame warm-started
//!    from the previous pose, moved with the camera's measured motion
//!    ([`CameraMotion`]), with a rigid point-to-plane ICP on the depth
//!    near the object — no feature forward — and a depth-agreement check
//!    that starts again from scratch when the object is lost. Later frames
//!    need no mask.
//!
//! One crate is all an embedder needs: it re-exports the frames, meshes
//! and their readers, [`Category`], [`Intrinsics`], [`Sim3`], the feature
//! extractors and [`RansacConfig`]; feature `onnx` adds DINOv2
//! ([`Estimator::dinov2`], provisioned on first use), `wgpu` the GPU
//! renderer.
//!
//! ```no_run
//! use universal6d_pipeline::{io, Category, Estimator, Intrinsics, RgbdFrame};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let estimator = Estimator::dinov2()?;
//! // Normalised to the NOCS frame inside; `reference.normalization` maps back.
//! let reference = estimator.reference(io::load_mesh("mug.obj")?, Category::Mug)?;
//! let frame = RgbdFrame::new(
//!     io::load_rgb("color.png")?,
//!     io::load_depth("depth.png", 0.001)?,
//!     Intrinsics::real275(),
//! )?;
//! let mask = io::load_instance_ids("mask.png")?.map(|id| *id == 1);
//! let est = estimator.estimate(&frame, &mask, &reference)?;
//! println!("{:?} scale {} warnings {:?}", est.pose.translation, est.pose.scale, est.warnings);
//! # Ok(())
//! # }
//! ```
//!
//! Without `onnx`, any [`FeatureExtractor`] goes in through the builder:
//!
//! ```
//! use std::sync::Arc;
//! use universal6d_pipeline::{DenseDescriptor, Estimator};
//!
//! let estimator = Estimator::builder()
//!     .extractor(Arc::new(DenseDescriptor::default()))
//!     .build()?;
//! assert_eq!(estimator.feature_name(), "dense-descriptor");
//! # Ok::<(), universal6d_pipeline::PipelineError>(())
//! ```

mod backend;
mod camera_motion;
mod compare;
mod cost;
mod estimator;
mod refinement;
mod tracker;

pub use backend::{Backend, ChosenBackend, DINOV2_BLOCK, DINOV2_INPUT, choose_backend, dinov2};

pub use camera_motion::CameraMotion;
pub use compare::CompareScore;
pub use cost::{ForwardUnit, STAGES, UNIT_INPUT_PX, stage_ms};
pub use estimator::{
    Estimator, EstimatorBuilder, Hypothesis, HypothesisSource, MIN_MASK_PX, PoseEstimate,
    ReferenceModel, SMALL_MASK_PX, Timings, ViewDiagnostics, Warning, input_warnings,
    reference_warnings, upright_roll,
};
pub use refinement::{AlignSource, RefinementDiagnostics, RefinementSetup};
pub use tracker::{SECOND_LOOK_DEG, TrackState, TrackStatus, TrackTimings, Tracker, TrackerConfig};
pub use universal6d_refine::{
    LossWeights, PoseRefiner, RefineConfig, Refiner, SILHOUETTE_TRIANGLES, ScaledIcp,
};

// What an embedder needs, so that `universal6d-pipeline` is the one crate to add.
pub use universal6d_core::{
    Aabb, Category, CoreError, DepthImage, Image, Intrinsics, Mask, Mesh, PointCloud, RgbImage,
    RgbdFrame, Sim3, io, rotation_angle,
};
pub use universal6d_features2d::models::{self, Provision, ProvisionError};
pub use universal6d_features2d::{
    CropRect, DenseDescriptor, FeatureExtractor, FeatureMap, Features2dError,
};
#[cfg(feature = "onnx")]
pub use universal6d_features2d::{OnnxVit, OnnxVitConfig};
pub use universal6d_registration::{
    Correspondence, Gnc, RansacConfig, RansacUmeyama, RegistrationError, Solution, Solver,
    Threshold, check_input, umeyama,
};
#[cfg(feature = "wgpu")]
pub use universal6d_render::WgpuRenderer;
pub use universal6d_render::{CpuRasterizer, Renderer};

/// Errors of the estimator, naming the stage that failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The mask selects nothing.
    #[error("the target mask is empty: nothing to estimate")]
    EmptyMask,
    /// The mask selects too few pixels to describe an object.
    #[error(
        "the target mask has {pixels} pixels, fewer than the {min} a pose needs: is it the right instance id, at the frame's resolution?"
    )]
    MaskTooSmall {
        /// Mask pixels.
        pixels: usize,
        /// The minimum.
        min: usize,
    },
    /// No view produced a pose (too few valid correspondences everywhere).
    #[error("no reference view produced a pose: {0}")]
    NoPose(String),
    /// The builder was given no feature extractor.
    #[error("the estimator needs at least one feature extractor: call EstimatorBuilder::extractor")]
    NoExtractor,
    /// An invalid setting.
    #[error("invalid setting {field} = {value}: expected {hint}")]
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
    /// The models could not be provisioned (the message names the fix).
    #[error(transparent)]
    Provision(#[from] universal6d_features2d::models::ProvisionError),
    /// A backend this build does not have.
    #[error("{0}")]
    Unavailable(String),
    /// The reference was built by an estimator with other feature backends.
    #[error(
        "the reference model was built with features `{reference}` but this estimator uses `{estimator}`; \
         build it with this estimator's `reference`"
    )]
    ReferenceMismatch {
        /// The reference's backends.
        reference: String,
        /// The estimator's.
        estimator: String,
    },
}

/// Pose hypotheses and their render-and-compare scoring (not in the paper).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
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
    pub depth_tolerance_m: f64,
    /// Also try the most confident pose upside down (180° about the
    /// object's `x` and `z` axes).
    pub flips: bool,
    /// With a supporting plane: also try the most confident pose stood
    /// upright on it (and its spins), and score every hypothesis with the
    /// soft upright prior `(1 + cos α) / 2`.
    pub upright: bool,
    /// Score with the feature agreement between the target and the
    /// reference views (no extra forward pass; see the `compare` docs).
    pub features: bool,
    /// Exponent of the feature agreement in the score (1: a plain product
    /// of the four terms; 0: the features do not count). Of the four terms
    /// the feature agreement is the noisiest, and with some 38 hypotheses
    /// the best one often wins on its noise: on the tracking benchmark, in
    /// 43 of the 45 checks where a fresh estimate's winner, more than 45°
    /// off, outscored a tracked pose within 45° of the truth, the feature
    /// term favoured the winner. 0.5 by default. On held-out synthetic seeds
    /// 300-329 (114 objects), full method, as shot: 1 → 10°5cm 83.5, flips
    /// 3.2 % (cameras 12 %); 0.5 → 84.2, 1.9 % (cameras 4 %); 0.25 → 83.0,
    /// 3.0 %; 0 → 82.3, 4.4 %: the features still settle front and back,
    /// weighed less.
    pub feature_exponent: f64,
    /// Reference views the feature agreement reads from, per ring: this
    /// many azimuths, evenly spaced at the matching views' elevation (and
    /// as many at [`HypothesisConfig::feature_upper_elevation_deg`]),
    /// rendered and extracted once when the reference is built (a matching
    /// view is reused where it is one of them: 8 azimuths on two rings cost
    /// 12 more forwards per reference, none per object); at most
    /// [`EstimatorConfig::views`]: the matching views only. The feature
    /// agreement of a hypothesis mixes, at each surface point, the views
    /// that see it from its side, and DINOv2 features depend on the view: a
    /// hypothesis seen from one of the few views' directions reads features
    /// of its own context and agrees more than one seen from between them.
    /// With the 4 matching views, spins by multiples of 90° of a view's pose
    /// won on that bias: on seed 4's mug the pose 131° off had feature
    /// agreement 0.663 against 0.535-0.571 for the poses within 7°; with 8
    /// views, 0.652 against 0.632-0.640. 8 by default. Synthetic seeds 0-99
    /// as shot, full method, one ring, 4 → 8 (12, 24) views: mug
    /// handle-aware median error 56.4° → 15.7° (15.7°, 14.7°), flips 8.8 →
    /// 7.9 % (8.2, 8.5), cameras' 10°5cm 60.0 → 65.5 (63.6, 63.6; the
    /// 4-view run also lacked the fix of a view whose matches all weigh
    /// zero, one camera); held-out seeds 300-329: handle 5.8° → 4.6°,
    /// 10°5cm 84.2 → 83.5, one more camera flipped (1 of 25).
    pub feature_views: usize,
    /// Elevation of a second ring of [`HypothesisConfig::feature_views`]
    /// feature views, degrees (`None`: one ring, at the matching views'
    /// 20°). The targets are seen from above at many elevations (the
    /// synthetic scenes 10-70°), and the ring at 20° is far from the higher
    /// ones. 50° by default. Seeds 0-99 as shot, full method, 8 views on
    /// one ring → two: mug handle-aware median error 15.7° → 7.0°, mugs'
    /// 10°2cm 74.2 → 80.3, mean 5°2cm 51.7 → 52.5, flips 7.9 % either way,
    /// cameras' 10°5cm 65.5 → 63.6 (one camera).
    pub feature_upper_elevation_deg: Option<f64>,
    /// Do not count rendered pixels outside the mask that the observed
    /// depth says may be hidden (occlusion, truncated masks).
    pub visible_iou: bool,
    /// Also turn (spin, flip, stand up) the pose of the view that scores
    /// best, when it is not the most confident one.
    pub expand_top: bool,
    /// Fit this many of the best-scoring hypotheses to the target's depth
    /// points with a short scaled ICP (8 rounds) and score them again
    /// before choosing (0: off). A turned pose starts off-centre and
    /// mis-scaled; fitted, it competes on its best footing. The default,
    /// [`HypothesisConfig::FIT_ALL`], fits every hypothesis: a spin keeps
    /// the translation and scale its view's fit found for another
    /// rotation, so unfitted, the right rotation often loses to a wrong
    /// one that was fitted (a mug's handle, a camera's lens).
    pub local_fit: usize,
    /// Fit hypotheses with pairs from both sides (every observed point
    /// pulls: [`universal6d_refine::icp_refine_two_sided`]) instead of
    /// only from the model's visible vertices.
    pub two_sided_fit: bool,
    /// In those fits, leave out the posed vertices that land outside the
    /// mask where the observed depth says they may be hidden (in front of
    /// them or at their depth, within `depth_tolerance_m`: an occluder or a
    /// truncated mask), as the occlusion-aware IoU does for pixels
    /// ([`universal6d_refine::IcpConfig::hidden_tolerance_m`]). Without it,
    /// those vertices pull the fit towards the visible part and shrink it.
    pub visible_fit: bool,
    /// Fit the hypotheses stood upright on the supporting plane turning
    /// only about the plane's normal
    /// ([`universal6d_refine::IcpConfig::fixed_axis`]): they stay upright,
    /// and only their azimuth, position and size move. A free fit on a
    /// partial view (an object cut by the border or by its mask) can tilt
    /// them far from upright. The other hypotheses are fitted freely, so a
    /// tilted object still has poses that can win. Off by default: on
    /// held-out synthetic scenes (30 % of the objects tilted by 10-40°) it
    /// made the coarse stage more precise (5°5cm +8 points), but upright
    /// poses then beat the right tilted ones on the upright prior, and
    /// after the refinement the method lost 5°5cm as shot (-7.7 points) for
    /// a gain under occlusion (+3.5 on 10°5cm); see the closing note of the
    /// robust-pose work. For objects known to stand on the plane, turn it
    /// on.
    pub upright_fit: bool,
    /// Fit each hypothesis stood upright a second way, and keep whichever
    /// of its two fits scores higher: turning only about the plane's
    /// normal, from a start at the target's size
    /// ([`universal6d_refine::size_matched`]), with the posed vertices
    /// beyond the frame's border left out of the pairs
    /// ([`universal6d_refine::IcpConfig::beyond_frame_hidden`]). The free
    /// fit of [`HypothesisConfig::local_fit`] can tilt an upright object
    /// and shrink it to the part it sees (an object cut by the border, or
    /// by its mask); this fit cannot, and a tilted object keeps its free
    /// fit when that scores higher. Unlike
    /// [`HypothesisConfig::upright_fit`], no free fit is lost. One more
    /// fit and score per upright hypothesis (8 per view, 1 for bottles,
    /// bowls and cans); not in the paper. Synthetic seeds 0-99 (369
    /// objects), full method, 10°5cm and flip rate, off → on: as shot
    /// 80.4 → 82.2, 7.9 → 6.0 %; rolled 90°, half resolution and 35 %
    /// occlusion pooled 73.2 → 75.5, 9.9 → 7.7 %; see the robust-pose
    /// closing note for every table.
    pub upright_refit: bool,
    /// Fit the winning hypothesis once more, from a start rescaled so that
    /// the surface it shows spreads as far as the target's depth points
    /// ([`universal6d_refine::size_matched`]), and keep that fit when it
    /// scores higher. A fit started at half the object's size can stay
    /// there: every vertex finds target points near it, and the trimming
    /// drops the points its outline misses. One more render, fit and score
    /// per object. Not in the paper. On held-out synthetic scenes, full
    /// method (with the refinement's beyond-frame rule): seeds 300-329
    /// IoU50 86.1 → 89.3, 10°5cm 81.4 → 83.5, 5°5cm 65.1 → 64.2; seeds
    /// 200-209 IoU50 90.9 → 96.1, 5°5cm 43.6 → 59.2; see the robust-pose
    /// closing note for every column. A winner of
    /// [`HypothesisConfig::upright_refit`] is not refitted: that fit
    /// already started at the target's size, and a free refit would undo
    /// the constraint its free fit lost to (it tilted the real frame's
    /// bottle by 8°).
    pub size_refit: bool,
}

impl HypothesisConfig {
    /// [`HypothesisConfig::local_fit`] for "every hypothesis": more than
    /// the default configuration makes (4 views, then 7 spins, 2 flips and
    /// 8 upright poses around each of at most 2 views: 38).
    pub const FIT_ALL: usize = 64;

    /// No hypotheses: the most confident view wins (the paper's rule).
    pub const OFF: Self = Self {
        per_view: false,
        spins: 0,
        compare_size: 96,
        depth_tolerance_m: 0.02,
        flips: false,
        upright: false,
        features: false,
        visible_iou: false,
        expand_top: false,
        local_fit: 0,
        two_sided_fit: false,
        visible_fit: false,
        upright_fit: false,
        upright_refit: false,
        size_refit: false,
        feature_exponent: 1.0,
        feature_views: 0,
        feature_upper_elevation_deg: None,
    };

    /// The hypotheses and scoring of the first release: every view and 7
    /// spins, scored by mask IoU and depth only.
    pub const SPINS_ONLY: Self = Self {
        per_view: true,
        spins: 7,
        ..Self::OFF
    };

    /// Whether any scoring happens.
    pub fn enabled(&self) -> bool {
        self.per_view || self.spins > 0 || self.flips || self.upright
    }
}

impl Default for HypothesisConfig {
    /// Every view, 7 spins, the flips and the upright hypotheses, scored
    /// with mask, depth, features and the upright prior.
    fn default() -> Self {
        Self {
            flips: true,
            upright: true,
            features: true,
            visible_iou: true,
            expand_top: true,
            local_fit: Self::FIT_ALL,
            two_sided_fit: true,
            visible_fit: true,
            upright_fit: false,
            upright_refit: true,
            size_refit: true,
            feature_exponent: 0.5,
            feature_views: 8,
            feature_upper_elevation_deg: Some(50.0),
            ..Self::SPINS_ONLY
        }
    }
}

/// Turning the target upright before matching (not in the paper): DINOv2
/// features are not rotation invariant and the reference views are
/// rendered upright, so a rolled camera breaks matching. When a supporting
/// plane is found around the mask, the frame is re-seen by the camera
/// rolled so that the plane's normal points up in the image at the object
/// (an exact ray remap, `RgbdFrame::rolled`), estimated there, and the pose
/// rotated back. Without a plane the frame is used as shot.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct UprightConfig {
    /// Turn the target upright.
    pub enabled: bool,
    /// Smallest roll worth a remap, degrees (smaller ones are left as shot).
    pub min_roll_deg: f64,
    /// Smallest share of the ring's depth points on the plane for it to
    /// count as a supporting plane.
    pub min_inlier_share: f64,
}

impl Default for UprightConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_roll_deg: 10.0,
            min_inlier_share: 0.5,
        }
    }
}

impl UprightConfig {
    /// Never turn the target (the frame as shot, the first release's behaviour).
    pub const OFF: Self = Self {
        enabled: false,
        min_roll_deg: 10.0,
        min_inlier_share: 0.5,
    };
}

/// The default [`EstimatorConfig::reiterate_views`]: every view. Two views
/// save 1.5 forwards per object but, measured on 30 synthetic scenes, lose
/// 4.5 points of 5°2cm in the coarse stage and double the mugs' handle error.
pub const REITERATE_VIEWS: usize = 0;

/// Settings of the coarse stage; the defaults follow the paper where it
/// gives a value (4 views, PCA 64, up to 1,000 RANSAC hypotheses, 2
/// iterations).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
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
    /// Re-render and fit again (the iterations after the first) only the
    /// this many most confident views (ties to the lower index); 0: every
    /// view, as in the paper. Each re-rendered view costs a forward pass;
    /// the others keep their first pose as a hypothesis. Not in the paper.
    pub reiterate_views: usize,
    /// RANSAC settings.
    pub ransac: RansacConfig,
    /// Pose hypotheses.
    pub hypotheses: HypothesisConfig,
    /// Turning the target upright on its supporting plane.
    pub upright: UprightConfig,
    /// Depth beyond this many metres is treated as missing (sensors mark
    /// invalid depth with their largest value, 65535 = 65.5 m in mm).
    pub max_depth_m: f64,
    /// References with more triangles are simplified to this many on load
    /// ([`Estimator::reference`], meshoptimizer through
    /// `universal6d_render::lod`), for rendering, matching and refinement
    /// alike; 0: no bound. The default is above every sample reference
    /// (Wild6D templates 1.4k-1.9k, ShapeNet models up to 3.1k) and keeps
    /// a scanned or CAD mesh of millions of triangles at the cost of a
    /// template.
    pub max_reference_triangles: usize,
    /// The reference is this very object's model in metres (a CAD model, a
    /// BOP model scaled to metres, a robot's own part): its size is known.
    /// RANSAC fits rigid poses to the reference scaled to metres, the
    /// local fits are rigid, and refiners see
    /// [`universal6d_refine::RefineTarget::known_scale`] (no per-axis scale,
    /// no deformation). The mesh is still normalised inside, for the view
    /// planning and the refinement's tolerances; the estimate's scale is
    /// then its metric diagonal, and [`ReferenceModel::mesh_pose`] gives the
    /// rigid pose of the mesh as loaded. A reference outside 1 cm to 5 m
    /// across gets [`crate::Warning::ImplausibleKnownSize`]. With a known
    /// scale, refine with [`ScaledIcp`] (rigid there) rather than the Adam
    /// [`Refiner`]: on the objects' own models ICP kept the dev frame's
    /// 5°2cm at 100 % where Adam tilted every object by 6–10°, and on 100
    /// synthetic BOP scenes it gave AR 83.3 against 74.1.
    pub known_scale: bool,
}

/// The default [`EstimatorConfig::max_reference_triangles`].
pub const MAX_REFERENCE_TRIANGLES: usize = 5_000;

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
            reiterate_views: REITERATE_VIEWS,
            ransac: {
                let mut c = RansacConfig::default();
                c.threshold = Threshold::Relative(0.05);
                c
            },
            hypotheses: HypothesisConfig::default(),
            upright: UprightConfig::default(),
            max_depth_m: 10.0,
            max_reference_triangles: MAX_REFERENCE_TRIANGLES,
            known_scale: false,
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
        if !(self.max_depth_m.is_finite() && self.max_depth_m > 0.1) {
            return bad("max_depth_m", self.max_depth_m, "a distance above 0.1 m");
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
        let w = self.hypotheses.feature_exponent;
        if !(w.is_finite() && w >= 0.0) {
            return bad(
                "hypotheses.feature_exponent",
                w,
                "a finite exponent >= 0 (0: features do not count)",
            );
        }
        if let Some(e) = self.hypotheses.feature_upper_elevation_deg
            && !(e.is_finite() && e.abs() < 90.0)
        {
            return bad(
                "hypotheses.feature_upper_elevation_deg",
                e,
                "an elevation strictly between -90 and 90 degrees, or None",
            );
        }
        let t = self.hypotheses.depth_tolerance_m;
        if !(t.is_finite() && t > 0.0) {
            return bad(
                "hypotheses.depth_tolerance_m",
                t,
                "a positive distance in metres",
            );
        }
        Ok(())
    }
}
