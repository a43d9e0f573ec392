//! The estimator, its builder and its results (see the crate docs).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Point3, Rotation3, Unit, Vector3};
use rayon::prelude::*;
use universal6d_core::{Category, Mask, Mesh, RgbImage, RgbdFrame, Sim3};
use universal6d_correspond::{CorrespondError, PairConfig, correspond_pair};
use universal6d_features2d::{CropRect, FeatureExtractor, FeatureMap, fuse};
use universal6d_refine::{IcpConfig, PoseRefiner, RefineTarget, icp_fit, size_matched};
use universal6d_registration::support_plane;
use universal6d_registration::{
    Correspondence, RansacConfig, RansacUmeyama, RegistrationError, Solver,
};
use universal6d_render::{
    CpuRasterizer, Renderer, Rendering, ViewPlan, canonical_views, crop_intrinsics,
};

use crate::compare::{CompareScore, CompareTarget, FieldView};
use crate::{EstimatorConfig, PipelineError, RefinementDiagnostics, RefinementSetup};

/// What does not depend on the frame: the reference mesh, its canonical
/// views, their renderings and features. Build once per (mesh, estimator)
/// with [`Estimator::reference`]; `Send + Sync`, reusable across frames and
/// threads.
#[derive(Debug, Clone)]
pub struct ReferenceModel {
    /// The reference mesh, normalised to the NOCS frame (centred on its
    /// box, unit diagonal): the frame every estimated pose maps from.
    pub mesh: Mesh,
    /// Its category.
    pub category: Category,
    /// Normalised to original mesh coordinates: a pose `p` of the
    /// normalised mesh is `p * normalization.inverse()` for the mesh as
    /// loaded.
    pub normalization: Sim3,
    /// The feature backends that built the views ([`Estimator::feature_name`]).
    pub extractor: String,
    /// What is suspicious about the mesh; copied into every estimate.
    pub warnings: Vec<Warning>,
    /// Triangles of the mesh as given, when it was simplified to
    /// [`EstimatorConfig::max_reference_triangles`] (`mesh` has the rest).
    pub simplified_from: Option<usize>,
    views: Vec<(ViewPlan, Rendering, FeatureMap)>,
    /// The views as the hypothesis scorer reads them.
    field: Vec<FieldView>,
}

impl ReferenceModel {
    /// Number of precomputed views.
    pub fn view_count(&self) -> usize {
        self.views.len()
    }

    /// Number of views the hypotheses' feature agreement reads from
    /// ([`crate::HypothesisConfig::feature_views`]).
    pub fn feature_view_count(&self) -> usize {
        self.field.len()
    }

    /// An estimated pose (of the normalised mesh, [`PoseEstimate::pose`])
    /// as the pose of the mesh as loaded: its own origin, axes and units.
    /// With [`EstimatorConfig::known_scale`] its scale is 1 (up to
    /// rounding), the rigid pose of a CAD model in metres.
    pub fn mesh_pose(&self, pose: &Sim3) -> Sim3 {
        pose.compose(&self.normalization.inverse())
    }
}

/// Diagnostics of one reference view.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ViewDiagnostics {
    /// Azimuth of the initial view, degrees.
    pub azimuth_deg: f64,
    /// Confidence after each iteration (0 where no pose was found).
    pub confidences: Vec<f32>,
    /// Lifted correspondences of the kept iteration.
    pub correspondences: usize,
    /// RANSAC inliers of the kept iteration.
    pub inliers: usize,
    /// Iteration kept (0-based).
    pub kept_iteration: usize,
}

/// Where a pose hypothesis came from.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum HypothesisSource {
    /// The final pose of reference view `i`.
    View(usize),
    /// The most confident view's pose turned about the object's up axis.
    Spin {
        /// The view it came from.
        view: usize,
        /// Rotation about the object's `y` axis, degrees.
        degrees: f64,
    },
    /// The most confident view's pose turned upside down: 180° about the
    /// object's `x` or `z` axis.
    Flip {
        /// The view it came from.
        view: usize,
        /// `'x'` or `'z'`.
        axis: char,
    },
    /// The most confident view's pose stood upright on the supporting
    /// plane (its up axis turned onto the plane's normal), then turned about
    /// that axis.
    Upright {
        /// The view it came from.
        view: usize,
        /// Rotation about the object's `y` axis after standing it up, degrees.
        degrees: f64,
    },
}

/// Something about the input that may make the estimate wrong; the
/// estimate is still returned, with these beside it.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Warning {
    /// The mask touches the image border: the object is probably cut off.
    MaskAtBorder,
    /// The mask covers fewer pixels than features can describe well.
    SmallMask {
        /// Mask pixels.
        pixels: usize,
    },
    /// The mask covers most of the image: probably not an object mask.
    MaskCoversFrame {
        /// Share of the image under the mask.
        share: f64,
    },
    /// Little of the mask has valid depth.
    LittleDepth {
        /// Share of mask pixels with valid depth.
        valid_share: f64,
    },
    /// The median depth under the mask is outside what RGB-D sensors
    /// measure (0.1 m to [`EstimatorConfig::max_depth_m`]).
    ImplausibleDepth {
        /// Median depth, metres.
        median_m: f64,
    },
    /// Pixels under the mask had depth beyond [`EstimatorConfig::max_depth_m`]
    /// (a sensor's invalid marker such as 65535 read as 65.5 m) and were
    /// treated as missing.
    DepthBeyondMax {
        /// Mask pixels affected.
        pixels: usize,
        /// The maximum, metres.
        max_m: f64,
    },
    /// The reference mesh can hardly describe a shape: fewer than 4
    /// triangles, or flat (its thinnest box side under 1 % of its diagonal).
    DegenerateReference {
        /// Its triangles.
        triangles: usize,
        /// Thinnest box side over the diagonal.
        thinness: f64,
    },
    /// With [`EstimatorConfig::known_scale`], the reference is outside
    /// 1 cm to 5 m across: it is probably not in metres.
    ImplausibleKnownSize {
        /// Its box diagonal, in its own units.
        diagonal: f64,
    },
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::MaskAtBorder => f.write_str(
                "the mask touches the image border: the object may be cut off, so its size and pose may be wrong",
            ),
            Self::SmallMask { pixels } => write!(
                f,
                "the mask has only {pixels} pixels (fewer than {SMALL_MASK_PX}): features of so small an object are unreliable"
            ),
            Self::MaskCoversFrame { share } => write!(
                f,
                "the mask covers {:.0} % of the image: is it an object mask (pass the instance id)?",
                share * 100.0
            ),
            Self::LittleDepth { valid_share } => write!(
                f,
                "only {:.0} % of the mask has valid depth",
                valid_share * 100.0
            ),
            Self::ImplausibleDepth { median_m } => write!(
                f,
                "the median depth under the mask is {median_m:.2} m, outside what RGB-D sensors measure: check the depth scale"
            ),
            Self::DepthBeyondMax { pixels, max_m } => write!(
                f,
                "{pixels} mask pixels have depth beyond {max_m} m (an invalid-depth marker?) and were treated as missing"
            ),
            Self::ImplausibleKnownSize { diagonal } => write!(
                f,
                "the reference is {diagonal:.3} units across and its size is taken as known (--known-scale): \
                 it must be in metres (a millimetre CAD model needs scaling by 0.001)"
            ),
            Self::DegenerateReference { triangles, thinness } => write!(
                f,
                "the reference mesh has {triangles} triangles and its thinnest side is {:.1} % of its size: \
                 it hardly describes a shape, so the pose and size may be wrong",
                thinness * 100.0
            ),
        }
    }
}

/// Masks with fewer pixels get [`Warning::SmallMask`].
pub const SMALL_MASK_PX: usize = 400;
/// Masks with fewer pixels are an error ([`PipelineError::MaskTooSmall`]).
pub const MIN_MASK_PX: usize = 16;

/// The warnings of a reference mesh ([`Warning::DegenerateReference`]).
pub fn reference_warnings(mesh: &Mesh) -> Vec<Warning> {
    let Some(b) = mesh.aabb() else {
        return Vec::new();
    };
    let e = b.max - b.min;
    let thinness = e.min() / b.diagonal().max(f64::MIN_POSITIVE);
    if mesh.triangles.len() < 4 || thinness < 0.01 {
        vec![Warning::DegenerateReference {
            triangles: mesh.triangles.len(),
            thinness,
        }]
    } else {
        Vec::new()
    }
}

/// The warnings of an input (see [`Warning`]).
pub fn input_warnings(frame: &RgbdFrame, mask: &Mask) -> Vec<Warning> {
    let mut w = Vec::new();
    let Some((u0, v0, u1, v1)) = mask.bounding_box() else {
        return w;
    };
    let (width, height) = mask.size();
    if u0 == 0 || v0 == 0 || u1 == width || v1 == height {
        w.push(Warning::MaskAtBorder);
    }
    let n = mask.count();
    if n < SMALL_MASK_PX {
        w.push(Warning::SmallMask { pixels: n });
    }
    let share = n as f64 / (f64::from(width) * f64::from(height)).max(1.0);
    if share > 0.5 {
        w.push(Warning::MaskCoversFrame { share });
    }
    let mut depths = frame.masked_depths(mask).unwrap_or_default();
    let valid_share = depths.len() as f64 / n.max(1) as f64;
    if valid_share < 0.3 {
        w.push(Warning::LittleDepth { valid_share });
    }
    if !depths.is_empty() {
        let mid = depths.len() / 2;
        let (_, median, _) = depths.select_nth_unstable_by(mid, f32::total_cmp);
        let median_m = f64::from(*median);
        if !(0.1..=10.0).contains(&median_m) {
            w.push(Warning::ImplausibleDepth { median_m });
        }
    }
    w
}

/// The camera roll (degrees) that turns the supporting plane's normal at
/// the object to point straight up in the image; `None` when the camera
/// looks along the normal (up is then undefined in the image) or the mask
/// has no depth.
pub fn upright_roll(frame: &RgbdFrame, mask: &Mask, up: &Vector3<f64>) -> Option<f64> {
    let pts = frame.masked_points(mask).ok()?;
    if pts.is_empty() {
        return None;
    }
    let c = Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
    let k = frame.intrinsics();
    let (x0, y0) = k.project(&c)?;
    let (x1, y1) = k.project(&(c + up * 0.05))?;
    let (dx, dy) = (x1 - x0, y1 - y0);
    if dx.hypot(dy) < 2.0 {
        return None;
    }
    // Rolling by θ turns image directions by θ; up must end at -90°.
    let phi = dy.atan2(dx).to_degrees();
    let mut theta = -90.0 - phi;
    while theta <= -180.0 {
        theta += 360.0;
    }
    while theta > 180.0 {
        theta -= 360.0;
    }
    Some(theta)
}

/// A scored pose hypothesis.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Hypothesis {
    /// Where it came from.
    pub source: HypothesisSource,
    /// Object-to-camera similarity.
    pub pose: Sim3,
    /// Feature confidence of its view.
    pub confidence: f32,
    /// Render-and-compare scores (`None` when hypotheses are off).
    pub compare: Option<CompareScore>,
    /// Whether `pose` was fitted to the target's depth points before
    /// scoring ([`crate::HypothesisConfig::local_fit`]).
    pub fitted: bool,
}

/// Where the time of one estimate went, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[non_exhaustive]
pub struct Timings {
    /// Feature extraction (network forward passes).
    pub features_ms: f64,
    /// Rendering the re-rendered views.
    pub render_ms: f64,
    /// Joint PCA, matching and lifting.
    pub correspond_ms: f64,
    /// RANSAC + Umeyama.
    pub ransac_ms: f64,
    /// Render-and-compare scoring of the hypotheses.
    pub scoring_ms: f64,
    /// The refinement (paper 3.3), its feature extraction excluded.
    pub refine_ms: f64,
    /// Wall time of the whole estimate.
    pub total_ms: f64,
}

impl Timings {
    /// Everything but the forward passes.
    pub fn other_ms(&self) -> f64 {
        (self.total_ms - self.features_ms).max(0.0)
    }
}

/// The result of [`Estimator::estimate`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct PoseEstimate {
    /// Object-to-camera similarity.
    pub pose: Sim3,
    /// Object-frame box extents (the metric box is `pose.scale * extents`).
    pub extents: Vector3<f64>,
    /// Feature confidence of the chosen hypothesis' view.
    pub confidence: f32,
    /// Index of the view the chosen hypothesis came from.
    pub view: usize,
    /// Per-view diagnostics.
    pub views: Vec<ViewDiagnostics>,
    /// The hypotheses considered (one when hypotheses are off).
    pub hypotheses: Vec<Hypothesis>,
    /// Index of the chosen one in `hypotheses`.
    pub chosen: usize,
    /// Per-stage timings.
    pub timings: Timings,
    /// The refinement's diagnostics (`None` for a coarse-only estimate).
    pub refinement: Option<RefinementDiagnostics>,
    /// Suspicious inputs (see [`Warning`]).
    pub warnings: Vec<Warning>,
    /// The camera roll (degrees) the target was turned upright by before
    /// the coarse stage; `None` when it was used as shot.
    pub upright_roll_deg: Option<f64>,
    /// Whether a supporting plane was found around the mask.
    pub support_plane: bool,
    /// The supporting plane's normal (camera frame) when the chosen
    /// hypothesis stands upright on it: its kept fit turned only about the
    /// normal ([`crate::HypothesisConfig::upright_refit`],
    /// [`crate::HypothesisConfig::upright_fit`]). The refinement then keeps
    /// it upright ([`crate::RefinementSetup::keep_upright`]). `None`
    /// otherwise.
    pub upright_axis: Option<Vector3<f64>>,
}

/// Builds an [`Estimator`]: feature backends (fused with weights when
/// there are several, eq. 1), a renderer (default: the CPU rasterizer) and
/// the settings (default: the paper's).
#[derive(Default)]
pub struct EstimatorBuilder {
    extractors: Vec<(Arc<dyn FeatureExtractor>, f32)>,
    renderer: Option<Arc<dyn Renderer>>,
    config: EstimatorConfig,
    refinement: Option<RefinementSetup>,
    solver: Option<Arc<dyn Solver>>,
    refiner: Option<Arc<dyn PoseRefiner>>,
}

impl std::fmt::Debug for EstimatorBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EstimatorBuilder")
            .field(
                "extractors",
                &self
                    .extractors
                    .iter()
                    .map(|(e, w)| (e.name().to_string(), *w))
                    .collect::<Vec<_>>(),
            )
            .field("config", &self.config)
            .finish()
    }
}

impl EstimatorBuilder {
    /// The command line's method: DINOv2 ViT-S/14 (block 9 at 224 px),
    /// the paper's coarse settings with the robust hypotheses, and the
    /// refinement with FPFH alignment features. The models are provisioned
    /// into the cache on first use (progress on stderr; set
    /// `UNIVERSAL6D_OFFLINE=1` to forbid downloads). Needs the `onnx`
    /// feature.
    ///
    /// # Errors
    /// As [`crate::dinov2`].
    pub fn dinov2() -> Result<Self, PipelineError> {
        let ex = crate::dinov2(
            universal6d_features2d::models::Provision::with_offline(false),
            &mut |line| eprintln!("universal6d models: {line}"),
        )?;
        Ok(Self::default()
            .extractor(ex)
            .refinement(RefinementSetup::default()))
    }

    /// Adds a feature backend with fusion weight 1.
    pub fn extractor(self, extractor: Arc<dyn FeatureExtractor>) -> Self {
        self.weighted_extractor(extractor, 1.0)
    }

    /// Adds a feature backend with a fusion weight (the paper's `alpha`).
    pub fn weighted_extractor(mut self, extractor: Arc<dyn FeatureExtractor>, weight: f32) -> Self {
        self.extractors.push((extractor, weight));
        self
    }

    /// Replaces the coarse stage's similarity solver (default: RANSAC +
    /// Umeyama with [`EstimatorConfig::ransac`]).
    pub fn solver(mut self, solver: Arc<dyn Solver>) -> Self {
        self.solver = Some(solver);
        self
    }

    /// Replaces the refiner that [`EstimatorBuilder::refinement`] runs
    /// (default: the Adam refinement of 3.3 with the setup's settings).
    pub fn refiner(mut self, refiner: Arc<dyn PoseRefiner>) -> Self {
        self.refiner = Some(refiner);
        self
    }

    /// Replaces the renderer.
    pub fn renderer(mut self, renderer: Arc<dyn Renderer>) -> Self {
        self.renderer = Some(renderer);
        self
    }

    /// Replaces the settings.
    pub fn config(mut self, config: EstimatorConfig) -> Self {
        self.config = config;
        self
    }

    /// Replaces the RANSAC settings.
    pub fn ransac(mut self, ransac: RansacConfig) -> Self {
        self.config.ransac = ransac;
        self
    }

    /// Adds the refinement stage (paper 3.3) after the coarse estimate.
    pub fn refinement(mut self, setup: RefinementSetup) -> Self {
        self.refinement = Some(setup);
        self
    }

    /// The estimator.
    ///
    /// # Errors
    /// [`PipelineError::NoExtractor`] without a feature backend,
    /// [`PipelineError::InvalidConfig`] for invalid settings or a
    /// non-finite or negative fusion weight.
    pub fn build(self) -> Result<Estimator, PipelineError> {
        if self.extractors.is_empty() {
            return Err(PipelineError::NoExtractor);
        }
        if let Some((_, w)) = self
            .extractors
            .iter()
            .find(|(_, w)| !(w.is_finite() && *w >= 0.0))
        {
            return Err(PipelineError::InvalidConfig {
                field: "fusion weight",
                value: f64::from(*w),
                hint: "a finite weight >= 0",
            });
        }
        self.config.validate()?;
        if let Some(r) = &self.refinement {
            universal6d_refine::Refiner::new(r.config)?;
        }
        Ok(Estimator {
            extractors: self.extractors,
            renderer: self
                .renderer
                .unwrap_or_else(|| Arc::new(CpuRasterizer::default())),
            config: self.config,
            refinement: self.refinement,
            solver: self.solver,
            refiner: self.refiner,
        })
    }
}

/// The estimator: feature backends, a renderer and the settings.
pub struct Estimator {
    extractors: Vec<(Arc<dyn FeatureExtractor>, f32)>,
    pub(crate) renderer: Arc<dyn Renderer>,
    pub(crate) config: EstimatorConfig,
    refinement: Option<RefinementSetup>,
    solver: Option<Arc<dyn Solver>>,
    pub(crate) refiner: Option<Arc<dyn PoseRefiner>>,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator")
            .field("features", &self.feature_name())
            .field("renderer", &self.renderer.name())
            .field("config", &self.config)
            .finish()
    }
}

#[derive(Clone)]
struct ViewPose {
    pose: Sim3,
    confidence: f32,
    correspondences: usize,
    inliers: usize,
}

/// A pose to score: where it came from, the pose, its view's confidence
/// and the view.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    source: HypothesisSource,
    pose: Sim3,
    confidence: f32,
    view: usize,
}

impl Candidate {
    /// The hypothesis without render-and-compare scores.
    fn unscored(&self) -> Hypothesis {
        Hypothesis {
            source: self.source,
            pose: self.pose,
            confidence: self.confidence,
            compare: None,
            fitted: false,
        }
    }
}

/// The target's crop: its intrinsics, its window in the frame and its features.
struct TargetCrop {
    intrinsics: universal6d_core::Intrinsics,
    /// Left, top (may be negative: the crop may leave the frame) and side.
    window: (i64, i64, u32),
    features: FeatureMap,
}

/// The most confident view's index and pose (the paper's choice); ties go
/// to the lower index.
fn most_confident(views: &[Option<ViewPose>]) -> Option<(usize, &ViewPose)> {
    views
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.as_ref().map(|c| (i, c)))
        .fold(None::<(usize, &ViewPose)>, |acc, (i, c)| match acc {
            Some((_, b)) if b.confidence >= c.confidence => acc,
            _ => Some((i, c)),
        })
}

/// Which views to re-render and fit again: the `n` most confident (ties
/// to the lower index); every view for `n = 0`.
fn reiterated(views: &[Option<ViewPose>], n: usize) -> Vec<bool> {
    if n == 0 || n >= views.len() {
        return vec![true; views.len()];
    }
    let mut order: Vec<usize> = (0..views.len()).filter(|&i| views[i].is_some()).collect();
    let conf = |i: usize| {
        views[i]
            .as_ref()
            .map_or(f32::NEG_INFINITY, |v| v.confidence)
    };
    order.sort_by(|&a, &b| conf(b).total_cmp(&conf(a)).then(a.cmp(&b)));
    let mut keep = vec![false; views.len()];
    for &i in order.iter().take(n) {
        keep[i] = true;
    }
    keep
}

/// The first hypothesis with the highest score (ties to the lower index).
fn argmax(scored: &[Hypothesis]) -> Option<usize> {
    scored
        .iter()
        .enumerate()
        .filter_map(|(i, h)| h.compare.map(|c| (i, c.score())))
        .fold(None::<(usize, f64)>, |acc, (i, s)| match acc {
            Some((_, b)) if b >= s => acc,
            _ => Some((i, s)),
        })
        .map(|(i, _)| i)
}

/// The turns of one view's pose (see [`HypothesisSource`]): `spins` spins
/// about its up axis, the two upside-down flips, and, with a supporting
/// plane's normal `up`, the pose stood upright with its spins.
fn expansions(
    view: usize,
    base: &ViewPose,
    spins: usize,
    hyp: &crate::HypothesisConfig,
    up: Option<Vector3<f64>>,
) -> Vec<Candidate> {
    let turn = |axis: Unit<Vector3<f64>>, degrees: f64| {
        Sim3::rigid(
            Rotation3::from_axis_angle(&axis, degrees.to_radians()),
            Vector3::zeros(),
        )
    };
    let (pose, conf) = (base.pose, base.confidence);
    // Turns of `p` about its up axis, from the `first`-th of `spins + 1`.
    let spun = |p: &Sim3, first: usize, source: &dyn Fn(f64) -> HypothesisSource| {
        (first..=spins)
            .map(|k| {
                let degrees = 360.0 * k as f64 / (spins + 1) as f64;
                let turned = p.compose(&turn(Vector3::y_axis(), degrees));
                Candidate {
                    source: source(degrees),
                    pose: turned,
                    confidence: conf,
                    view,
                }
            })
            .collect::<Vec<Candidate>>()
    };
    let mut out = spun(&pose, 1, &|degrees| HypothesisSource::Spin {
        view,
        degrees,
    });
    if hyp.flips {
        for (axis, a) in [('x', Vector3::x_axis()), ('z', Vector3::z_axis())] {
            out.push(Candidate {
                source: HypothesisSource::Flip { view, axis },
                pose: pose.compose(&turn(a, 180.0)),
                confidence: conf,
                view,
            });
        }
    }
    if let (true, Some(n)) = (hyp.upright, up) {
        let y = pose.rotation * Vector3::y();
        let align = Rotation3::rotation_between(&y, &n).unwrap_or_else(|| {
            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        let stood = Sim3 {
            rotation: align * pose.rotation,
            ..pose
        };
        out.extend(spun(&stood, 0, &|degrees| HypothesisSource::Upright {
            view,
            degrees,
        }));
    }
    out
}

/// Bottles, bowls and cans: shapes a spin about `y` cannot tell apart.
pub(crate) fn rotationally_symmetric(c: &Category) -> bool {
    matches!(c, Category::Bottle | Category::Bowl | Category::Can)
}

impl Estimator {
    /// A builder with the paper's defaults.
    pub fn builder() -> EstimatorBuilder {
        EstimatorBuilder::default()
    }

    /// [`EstimatorBuilder::dinov2`], built: the method as the command line
    /// runs it, in one line.
    ///
    /// ```no_run
    /// # fn main() -> Result<(), universal6d_pipeline::PipelineError> {
    /// let estimator = universal6d_pipeline::Estimator::dinov2()?;
    /// # Ok(()) }
    /// ```
    ///
    /// # Errors
    /// As [`crate::dinov2`].
    pub fn dinov2() -> Result<Self, PipelineError> {
        EstimatorBuilder::dinov2()?.build()
    }

    /// An estimator with one feature backend, the CPU rasterizer and
    /// default settings (shorthand for the builder).
    pub fn new(extractor: Arc<dyn FeatureExtractor>) -> Self {
        Self {
            extractors: vec![(extractor, 1.0)],
            renderer: Arc::new(CpuRasterizer::default()),
            config: EstimatorConfig::default(),
            refinement: None,
            solver: None,
            refiner: None,
        }
    }

    /// Replaces the settings.
    ///
    /// # Errors
    /// [`PipelineError::InvalidConfig`] for invalid settings.
    pub fn with_config(mut self, config: EstimatorConfig) -> Result<Self, PipelineError> {
        config.validate()?;
        self.config = config;
        Ok(self)
    }

    /// The settings.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The coarse stage's solver, e.g. `ransac`.
    pub fn solver_name(&self) -> String {
        self.solver
            .as_ref()
            .map_or_else(|| "ransac".to_string(), |s| s.name().to_string())
    }

    /// The feature backends' names, `+`-joined.
    pub fn feature_name(&self) -> String {
        self.extractors
            .iter()
            .map(|(e, _)| e.name())
            .collect::<Vec<_>>()
            .join("+")
    }

    /// Features of a batch of images from every backend, fused when several.
    pub(crate) fn extract(
        &self,
        inputs: &[(&RgbImage, Option<CropRect>)],
    ) -> Result<Vec<FeatureMap>, PipelineError> {
        let mut per_backend = Vec::with_capacity(self.extractors.len());
        for (e, _) in &self.extractors {
            per_backend.push(e.extract_batch(inputs)?);
        }
        if per_backend.len() == 1 {
            return Ok(per_backend.pop().unwrap_or_default());
        }
        (0..inputs.len())
            .map(|i| {
                let maps: Vec<(&FeatureMap, f32)> = per_backend
                    .iter()
                    .zip(&self.extractors)
                    .map(|(maps, (_, w))| (&maps[i], *w))
                    .collect();
                Ok(fuse(&maps)?)
            })
            .collect()
    }

    /// Precomputes a reference model: simplifies a mesh of more than
    /// [`EstimatorConfig::max_reference_triangles`] triangles to that
    /// budget ([`ReferenceModel::simplified_from`] says so), normalises it to
    /// the NOCS frame (centred on its box, unit diagonal; the refinement's
    /// tolerances assume it), then renders and extracts the canonical views. The model
    /// records the backends that built it; estimating with another
    /// estimator's model is an error.
    ///
    /// # Errors
    /// [`PipelineError::Core`] for an empty or zero-size mesh, rendering or
    /// feature errors.
    pub fn reference(
        &self,
        mesh: Mesh,
        category: Category,
    ) -> Result<ReferenceModel, PipelineError> {
        let budget = self.config.max_reference_triangles;
        let (mesh, simplified_from) = if budget > 0 && mesh.triangles.len() > budget {
            mesh.validate()?;
            let n = mesh.triangles.len();
            (
                universal6d_render::lod::simplified_mesh(&mesh, budget),
                Some(n),
            )
        } else {
            (mesh, None)
        };
        let (mesh, normalization) = mesh.normalized()?;
        let mut warnings = reference_warnings(&mesh);
        if self.config.known_scale && !(0.01..=5.0).contains(&normalization.scale) {
            warnings.push(Warning::ImplausibleKnownSize {
                diagonal: normalization.scale,
            });
        }
        let plans = canonical_views(
            &mesh,
            self.config.views,
            self.config.elevation_deg,
            self.config.fill,
            self.config.crop_size,
        )?;
        let rendered = self.render_features(&mesh, &plans.iter().collect::<Vec<_>>())?;
        let views: Vec<(ViewPlan, Rendering, FeatureMap)> = plans
            .into_iter()
            .zip(rendered)
            .map(|(p, (r, f))| (p, r, f))
            .collect();
        let field = self.feature_field(&mesh, &views)?;
        Ok(ReferenceModel {
            mesh,
            category,
            normalization,
            extractor: self.feature_name(),
            warnings,
            simplified_from,
            views,
            field,
        })
    }

    /// Renders `mesh` in each of `plans` and extracts the renderings'
    /// features in one batch.
    fn render_features(
        &self,
        mesh: &Mesh,
        plans: &[&ViewPlan],
    ) -> Result<Vec<(Rendering, FeatureMap)>, PipelineError> {
        let renders: Vec<Rendering> = plans
            .iter()
            .map(|p| self.renderer.render(mesh, &p.pose, &p.intrinsics))
            .collect::<Result<_, _>>()?;
        let inputs: Vec<(&RgbImage, Option<CropRect>)> =
            renders.iter().map(|r| (&r.color, None)).collect();
        let feats = self.extract(&inputs)?;
        Ok(renders.into_iter().zip(feats).collect())
    }

    /// The views the hypotheses' feature agreement reads from
    /// ([`crate::HypothesisConfig::feature_views`]): the matching views, or
    /// that many azimuths at their elevation (and as many at
    /// [`crate::HypothesisConfig::feature_upper_elevation_deg`]), each
    /// matching view reused where it is one of them.
    fn feature_field(
        &self,
        mesh: &Mesh,
        views: &[(ViewPlan, Rendering, FeatureMap)],
    ) -> Result<Vec<FieldView>, PipelineError> {
        let hyp = &self.config.hypotheses;
        let n = hyp.feature_views;
        if !hyp.features || n <= views.len() {
            return Ok(views
                .iter()
                .map(|(p, r, f)| FieldView::new(p, r, f))
                .collect());
        }
        let mut plans = canonical_views(
            mesh,
            n,
            self.config.elevation_deg,
            self.config.fill,
            self.config.crop_size,
        )?;
        if let Some(e) = hyp.feature_upper_elevation_deg {
            plans.extend(canonical_views(
                mesh,
                n,
                e,
                self.config.fill,
                self.config.crop_size,
            )?);
        }
        let reused: Vec<Option<usize>> = plans
            .iter()
            .map(|p| {
                views.iter().position(|(q, _, _)| {
                    (q.azimuth_deg - p.azimuth_deg).abs() < 1e-9
                        && (q.elevation_deg - p.elevation_deg).abs() < 1e-9
                })
            })
            .collect();
        let missing: Vec<&ViewPlan> = plans
            .iter()
            .zip(&reused)
            .filter_map(|(p, r)| r.is_none().then_some(p))
            .collect();
        let mut extra = self.render_features(mesh, &missing)?.into_iter();
        let mut field = Vec::with_capacity(plans.len());
        for (p, r) in plans.iter().zip(&reused) {
            match r {
                Some(i) => {
                    let (q, render, f) = &views[*i];
                    field.push(FieldView::new(q, render, f));
                }
                None => {
                    if let Some((render, f)) = extra.next() {
                        field.push(FieldView::new(p, &render, &f));
                    }
                }
            }
        }
        Ok(field)
    }

    /// [`Estimator::fit_pair`] on every (reference map, rendering) pair, in
    /// parallel (each result in its slot: the same on any thread count).
    /// The stage times of the pairs, summed over threads, are scaled to
    /// the wall time of the whole, so the stages still add up to it.
    #[allow(clippy::too_many_arguments)]
    fn fit_pairs(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        tmap: &FeatureMap,
        pairs: &[(&FeatureMap, &Rendering)],
        known: Option<f64>,
        timings: &mut Timings,
    ) -> Result<Vec<Option<ViewPose>>, PipelineError> {
        let t = Instant::now();
        let fits = pairs
            .par_iter()
            .map(|(rmap, render)| {
                let mut own = Timings::default();
                self.fit_pair(frame, mask, tmap, rmap, render, known, &mut own)
                    .map(|c| (c, own))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let wall = ms(t);
        let (c, r) = fits.iter().fold((0.0, 0.0), |(c, r), (_, o)| {
            (c + o.correspond_ms, r + o.ransac_ms)
        });
        let share = if c + r > 0.0 { wall / (c + r) } else { 0.0 };
        timings.correspond_ms += c * share;
        timings.ransac_ms += r * share;
        Ok(fits.into_iter().map(|(c, _)| c).collect())
    }

    /// Match, lift and fit one (target, reference rendering) pair. With a
    /// known scale (`known`: the reference's metric diagonal), the
    /// reference points are scaled to metres and fitted rigidly.
    #[allow(clippy::too_many_arguments)]
    fn fit_pair(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        tmap: &FeatureMap,
        rmap: &FeatureMap,
        render: &Rendering,
        known: Option<f64>,
        timings: &mut Timings,
    ) -> Result<Option<ViewPose>, PipelineError> {
        let mut pair = PairConfig::default();
        pair.pca_dims = self.config.pca_dims;
        pair.matching.m = self.config.matches;
        let t = Instant::now();
        let result = correspond_pair(frame, mask, tmap, rmap, render, &pair);
        timings.correspond_ms += ms(t);
        let (m, lifted) = match result {
            Ok(r) => r,
            // A rendering whose object covers no cell gives no pose for this view.
            Err(CorrespondError::EmptyMask("reference")) => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let mut corr: Vec<Correspondence> = lifted.into_iter().map(Correspondence::from).collect();
        if let Some(s0) = known {
            for c in &mut corr {
                c.src.coords *= s0;
            }
        }
        // Matches none of which is similar at all (every weight, the
        // clamped cosine similarity, is zero) give no pose for this view:
        // there is nothing to fit.
        if corr.iter().all(|c| c.weight <= 0.0) {
            return Ok(None);
        }
        let t = Instant::now();
        let default = if known.is_some() {
            RansacUmeyama::rigid(self.config.ransac)
        } else {
            RansacUmeyama::new(self.config.ransac)
        };
        let solver: &dyn Solver = self.solver.as_deref().unwrap_or(&default);
        let r = solver.solve(&corr);
        timings.ransac_ms += ms(t);
        let r = match r {
            Ok(r) => r,
            // Too few or degenerate matches give no pose for this view.
            Err(RegistrationError::TooFewPoints { .. } | RegistrationError::Degenerate(_)) => {
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        Ok(r.model.map(|pose| ViewPose {
            pose: Sim3 {
                scale: pose.scale * known.unwrap_or(1.0),
                ..pose
            },
            confidence: m.confidence,
            correspondences: corr.len(),
            inliers: r.inliers.len(),
        }))
    }

    /// Estimates the pose and size of the object under `mask` in `frame`:
    /// the coarse stage, then the refinement when the builder added one.
    /// Deterministic: the same inputs give bit-identical poses.
    ///
    /// # Errors
    /// [`PipelineError::EmptyMask`], [`PipelineError::NoPose`] when no view
    /// yields a pose, and the errors of the stages.
    pub fn estimate(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
    ) -> Result<PoseEstimate, PipelineError> {
        let start = Instant::now();
        let (frame, beyond) = self.within_max_depth(frame, mask)?;
        let coarse = self.coarse_checked(start, &frame, beyond, mask, reference)?;
        match &self.refinement {
            Some(setup) => self.refine(&frame, mask, reference, &coarse, setup),
            None => Ok(coarse),
        }
    }

    /// The frame with depth beyond [`EstimatorConfig::max_depth_m`] set to
    /// missing (a copy only when there is such depth), and how many mask
    /// pixels had it.
    fn within_max_depth<'f>(
        &self,
        frame: &'f RgbdFrame,
        mask: &Mask,
    ) -> Result<(std::borrow::Cow<'f, RgbdFrame>, usize), PipelineError> {
        let max = self.config.max_depth_m as f32;
        let beyond = |d: &f32| d.is_finite() && *d > max;
        if !frame.depth().as_slice().iter().any(beyond) {
            return Ok((std::borrow::Cow::Borrowed(frame), 0));
        }
        frame.check_mask(mask)?;
        let in_mask = frame
            .depth()
            .as_slice()
            .iter()
            .zip(mask.as_slice())
            .filter(|(d, m)| **m && beyond(d))
            .count();
        let depth = frame.depth().map(|d| if beyond(d) { 0.0 } else { *d });
        let clean = RgbdFrame::new(frame.color().clone(), depth, *frame.intrinsics())?;
        Ok((std::borrow::Cow::Owned(clean), in_mask))
    }

    /// The coarse stage only (paper 3.2), whatever the builder added:
    /// checks the input (warnings), finds the supporting plane, turns the
    /// target upright when the camera is rolled against it
    /// ([`EstimatorConfig::upright`]), then matches, fits and scores the
    /// hypotheses. The returned poses are in the frame's own camera.
    ///
    /// # Errors
    /// As [`Estimator::estimate`].
    pub fn estimate_coarse(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
    ) -> Result<PoseEstimate, PipelineError> {
        let start = Instant::now();
        let (frame, beyond) = self.within_max_depth(frame, mask)?;
        self.coarse_checked(start, &frame, beyond, mask, reference)
    }

    /// [`Estimator::estimate_coarse`] on a frame already within the maximum
    /// depth, `beyond` mask pixels having been beyond it.
    fn coarse_checked(
        &self,
        start: Instant,
        frame: &RgbdFrame,
        beyond: usize,
        mask: &Mask,
        reference: &ReferenceModel,
    ) -> Result<PoseEstimate, PipelineError> {
        if reference.extractor != self.feature_name() {
            return Err(PipelineError::ReferenceMismatch {
                reference: reference.extractor.clone(),
                estimator: self.feature_name(),
            });
        }
        frame.check_mask(mask)?;
        if mask.count() == 0 {
            return Err(PipelineError::EmptyMask);
        }
        if mask.count() < MIN_MASK_PX {
            return Err(PipelineError::MaskTooSmall {
                pixels: mask.count(),
                min: MIN_MASK_PX,
            });
        }
        let mut warnings = input_warnings(frame, mask);
        if beyond > 0 {
            warnings.push(Warning::DepthBeyondMax {
                pixels: beyond,
                max_m: self.config.max_depth_m,
            });
        }
        warnings.extend(reference.warnings.iter().cloned());
        let hyp = self.config.hypotheses;
        let plane = if self.config.upright.enabled || hyp.upright {
            support_plane(frame, mask)?
                .filter(|p| p.inlier_share >= self.config.upright.min_inlier_share)
                .map(|p| p.plane.normal)
        } else {
            None
        };
        let roll = if self.config.upright.enabled {
            plane
                .and_then(|n| upright_roll(frame, mask, &n))
                .filter(|r| r.abs() >= self.config.upright.min_roll_deg)
        } else {
            None
        };
        let mut est = match roll {
            Some(deg) => {
                let t = Instant::now();
                let (u0, v0, u1, v1) = mask.bounding_box().ok_or(PipelineError::EmptyMask)?;
                let margin = (u1 - u0).max(v1 - v0) + 24;
                let (w, h) = mask.size();
                let window = (
                    u0.saturating_sub(margin),
                    v0.saturating_sub(margin),
                    (u1 + margin).min(w),
                    (v1 + margin).min(h),
                );
                let rolled = frame.rolled_around(deg, window)?;
                let rmask = rolled.mask(mask);
                let up = plane.map(|n| rolled.rotation() * n);
                let roll_ms = ms(t);
                let mut e = self.coarse_in_view(&rolled.frame, &rmask, reference, up)?;
                e.timings.render_ms += roll_ms;
                e.pose = rolled.pose_from_rolled(&e.pose);
                // The same plane, in the frame's own camera.
                e.upright_axis = e.upright_axis.and(plane);
                for h in &mut e.hypotheses {
                    h.pose = rolled.pose_from_rolled(&h.pose);
                }
                e
            }
            None => self.coarse_in_view(frame, mask, reference, plane)?,
        };
        est.upright_roll_deg = roll;
        est.support_plane = plane.is_some();
        est.warnings = warnings;
        est.timings.total_ms = ms(start);
        Ok(est)
    }

    /// The coarse stage in the camera the frame is given in; `up` is the
    /// supporting plane's normal in that camera. The steps: the target's
    /// crop and features, a pose per reference view (with the re-rendered
    /// iterations), then the hypotheses and the one that wins.
    fn coarse_in_view(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
        up: Option<Vector3<f64>>,
    ) -> Result<PoseEstimate, PipelineError> {
        let start = Instant::now();
        let mut timings = Timings::default();
        frame.check_mask(mask)?;
        let target = self.target_crop(frame, mask, &mut timings)?;
        let (views, diags) = self.fit_views(frame, mask, &target, reference, &mut timings)?;
        let (candidates, scored, chosen, upright) =
            self.choose(frame, mask, &target, reference, &views, up, &mut timings)?;
        timings.total_ms = ms(start);
        Ok(PoseEstimate {
            pose: scored[chosen].pose,
            extents: reference.mesh.extents(),
            confidence: scored[chosen].confidence,
            view: candidates[chosen].view,
            views: diags,
            hypotheses: scored,
            chosen,
            timings,
            refinement: None,
            warnings: Vec::new(),
            upright_roll_deg: None,
            support_plane: false,
            upright_axis: up.filter(|_| upright),
        })
    }

    /// Step 1: the square crop around the mask (padded) and its features,
    /// the background blacked out.
    fn target_crop(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        timings: &mut Timings,
    ) -> Result<TargetCrop, PipelineError> {
        let bbox = mask.bounding_box().ok_or(PipelineError::EmptyMask)?;
        let (intrinsics, window) = crop_intrinsics(
            frame.intrinsics(),
            bbox,
            self.config.padding,
            self.config.crop_size,
        )?;
        let crop = CropRect::square(window.0, window.1, window.2);
        let masked = frame.color().masked(mask, [0; 3])?;
        let t = Instant::now();
        let features = self
            .extract(&[(&masked, Some(crop))])?
            .pop()
            .ok_or_else(|| PipelineError::NoPose("the feature backend returned no map".into()))?;
        timings.features_ms += ms(t);
        Ok(TargetCrop {
            intrinsics,
            window,
            features,
        })
    }

    /// Step 2: a pose per reference view, from the precomputed views, then
    /// re-rendered at that pose and fitted again (the paper's iterations;
    /// the views' forward passes batched), keeping an iteration only when
    /// its confidence improves (the guard).
    fn fit_views(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        target: &TargetCrop,
        reference: &ReferenceModel,
        timings: &mut Timings,
    ) -> Result<(Vec<Option<ViewPose>>, Vec<ViewDiagnostics>), PipelineError> {
        let tmap = &target.features;
        let known = self
            .config
            .known_scale
            .then_some(reference.normalization.scale);
        let pairs: Vec<(&FeatureMap, &Rendering)> =
            reference.views.iter().map(|(_, r, m)| (m, r)).collect();
        let mut current = self.fit_pairs(frame, mask, tmap, &pairs, known, timings)?;
        let mut diags: Vec<ViewDiagnostics> = Vec::with_capacity(reference.views.len());
        for ((plan, _, _), c) in reference.views.iter().zip(&current) {
            diags.push(ViewDiagnostics {
                azimuth_deg: plan.azimuth_deg,
                confidences: vec![c.as_ref().map_or(0.0, |c| c.confidence)],
                correspondences: 0,
                inliers: 0,
                kept_iteration: 0,
            });
        }
        for it in 1..self.config.iterations {
            let t = Instant::now();
            let mut renders: Vec<(usize, Rendering)> = Vec::new();
            let again = reiterated(&current, self.config.reiterate_views);
            for (vi, c) in current.iter().enumerate() {
                if let (true, Some(c)) = (again[vi], c) {
                    let r = self
                        .renderer
                        .render(&reference.mesh, &c.pose, &target.intrinsics)?;
                    if !r.empty {
                        renders.push((vi, r));
                    }
                }
            }
            timings.render_ms += ms(t);
            if renders.is_empty() {
                break;
            }
            let t = Instant::now();
            let inputs: Vec<(&RgbImage, Option<CropRect>)> =
                renders.iter().map(|(_, r)| (&r.color, None)).collect();
            let maps = self.extract(&inputs)?;
            timings.features_ms += ms(t);
            let pairs: Vec<(&FeatureMap, &Rendering)> = maps
                .iter()
                .zip(&renders)
                .map(|(m, (_, r))| (m, r))
                .collect();
            let fitted = self.fit_pairs(frame, mask, tmap, &pairs, known, timings)?;
            for ((vi, _), next) in renders.iter().zip(fitted) {
                diags[*vi]
                    .confidences
                    .push(next.as_ref().map_or(0.0, |n| n.confidence));
                let better = match (&next, &current[*vi]) {
                    (Some(n), Some(c)) => !self.config.guard || n.confidence > c.confidence,
                    (Some(_), None) => true,
                    (None, _) => false,
                };
                if better {
                    current[*vi] = next;
                    diags[*vi].kept_iteration = it;
                }
            }
        }
        for (d, c) in diags.iter_mut().zip(&current) {
            if let Some(c) = c {
                d.correspondences = c.correspondences;
                d.inliers = c.inliers;
            }
        }
        Ok((current, diags))
    }

    /// Step 3: the hypotheses and the winner. Without scoring, the most
    /// confident view's pose. With it: every view's pose, then turns (spins,
    /// flips, stood upright) of the most confident view's pose and of the
    /// best-scoring one's, each scored by render-and-compare, the best few
    /// fitted to the depth and scored again. Returns the candidates, their
    /// hypotheses (same order), the chosen index, and whether the chosen
    /// hypothesis' kept fit turned only about `up` (it stands upright on
    /// the plane).
    #[allow(clippy::too_many_arguments)]
    fn choose(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        target: &TargetCrop,
        reference: &ReferenceModel,
        views: &[Option<ViewPose>],
        up: Option<Vector3<f64>>,
        timings: &mut Timings,
    ) -> Result<(Vec<Candidate>, Vec<Hypothesis>, usize, bool), PipelineError> {
        let best = most_confident(views).ok_or_else(|| {
            PipelineError::NoPose(format!("{} views tried", reference.views.len()))
        })?;
        let hyp = self.config.hypotheses;
        let of_view = |i: usize, c: &ViewPose| Candidate {
            source: HypothesisSource::View(i),
            pose: c.pose,
            confidence: c.confidence,
            view: i,
        };
        let mut candidates: Vec<Candidate> = if hyp.per_view {
            views
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.as_ref().map(|c| of_view(i, c)))
                .collect()
        } else {
            vec![of_view(best.0, best.1)]
        };
        let chosen = candidates
            .iter()
            .position(|h| h.source == HypothesisSource::View(best.0))
            .unwrap_or(0);
        if !hyp.enabled() {
            // Scoring is off only without spins, flips or upright poses:
            // the hypotheses are the views' poses.
            let scored = candidates.iter().map(Candidate::unscored).collect();
            return Ok((candidates, scored, chosen, false));
        }
        let spins = if rotationally_symmetric(&reference.category) {
            0
        } else {
            hyp.spins
        };
        let t = Instant::now();
        let compare = CompareTarget::new(
            frame,
            mask,
            target.window,
            hyp.compare_size,
            hyp.features.then_some(&target.features),
            up.filter(|_| hyp.upright),
            hyp.visible_iou,
        )?
        .with_feature_exponent(hyp.feature_exponent);
        let field: &[FieldView] = if hyp.features { &reference.field } else { &[] };
        let score = |c: &Candidate| -> Result<Hypothesis, PipelineError> {
            let s = compare.score(
                self.renderer.as_ref(),
                &reference.mesh,
                &c.pose,
                hyp.depth_tolerance_m,
                field,
            )?;
            Ok(Hypothesis {
                compare: Some(s),
                ..c.unscored()
            })
        };
        // Hypotheses are scored and fitted independently: in parallel, each
        // result in its own slot, so the outcome does not depend on the
        // thread count.
        let mut scored = candidates
            .par_iter()
            .map(score)
            .collect::<Result<Vec<_>, _>>()?;
        let top = argmax(&scored).map(|i| candidates[i].view);
        let mut bases = vec![best.0];
        if let Some(v) = top.filter(|v| hyp.expand_top && *v != best.0) {
            bases.push(v);
        }
        for v in bases {
            if let Some(c) = &views[v] {
                let more = expansions(v, c, spins, &hyp, up);
                let more_scored = more.par_iter().map(score).collect::<Result<Vec<_>, _>>()?;
                scored.extend(more_scored);
                candidates.extend(more);
            }
        }
        let key = |h: &Hypothesis| h.compare.map_or(f64::NEG_INFINITY, |c| c.score());
        let mut points = None;
        // Which hypotheses the upright refit won, and which kept a fit
        // that turned only about the plane's normal (either way).
        let mut refitted_upright = vec![false; scored.len()];
        let mut about_normal = vec![false; scored.len()];
        if hyp.local_fit > 0 {
            let mut target = RefineTarget::from_frame(frame, mask, 64, 300)?;
            target.known_scale = self.config.known_scale;
            let points = &*points.insert(target);
            // The plane's normal as the axis of the fits about it.
            let axis = up.and_then(|n| Unit::try_new(n, 1e-9));
            let mut order: Vec<usize> = (0..scored.len()).collect();
            order.sort_by(|a, b| key(&scored[*b]).total_cmp(&key(&scored[*a])).then(a.cmp(b)));
            let fits = order[..hyp.local_fit.min(order.len())]
                .par_iter()
                .map(|&i| {
                    let stood = matches!(candidates[i].source, HypothesisSource::Upright { .. });
                    let mut icp = hypothesis_fit(&hyp);
                    icp.fixed_axis = axis.filter(|_| hyp.upright_fit && stood);
                    let fixed = icp.fixed_axis.is_some();
                    let fitted = icp_fit(&reference.mesh, &scored[i].pose, points, &icp)?;
                    let mut h = score(&Candidate {
                        pose: fitted,
                        ..candidates[i]
                    })?;
                    let mut upright = false;
                    if let Some(refit) = upright_refit(
                        &reference.mesh,
                        &scored[i].pose,
                        points,
                        &hyp,
                        axis.filter(|_| hyp.upright_refit && stood),
                    )? {
                        let again = score(&Candidate {
                            pose: refit,
                            ..candidates[i]
                        })?;
                        if key(&again) > key(&h) {
                            h = again;
                            upright = true;
                        }
                    }
                    h.fitted = true;
                    Ok((i, h, upright, fixed || upright))
                })
                .collect::<Result<Vec<_>, PipelineError>>()?;
            for (i, h, upright, about) in fits {
                scored[i] = h;
                refitted_upright[i] = upright;
                about_normal[i] = about;
            }
        }
        let chosen = argmax(&scored).unwrap_or(chosen);
        // The winner refitted from a start at the target's size, kept if it
        // scores higher (`HypothesisConfig::size_refit`). Not a winner of
        // the upright refit: that fit already started at the target's size,
        // and a free refit would undo the constraint its free fit lost to.
        if let Some(points) = points
            .as_ref()
            .filter(|p| hyp.size_refit && !p.known_scale && !refitted_upright[chosen])
        {
            let pose = &scored[chosen].pose;
            if let Some((start, _)) =
                size_matched(&reference.mesh, pose, points, hyp.depth_tolerance_m)?
            {
                let refit = icp_fit(&reference.mesh, &start, points, &hypothesis_fit(&hyp))?;
                let mut h = score(&Candidate {
                    pose: refit,
                    ..candidates[chosen]
                })?;
                if key(&h) > key(&scored[chosen]) {
                    h.fitted = true;
                    scored[chosen] = h;
                    about_normal[chosen] = false;
                }
            }
        }
        timings.scoring_ms += ms(t);
        Ok((candidates, scored, chosen, about_normal[chosen]))
    }

    /// Estimates several objects of one frame in parallel (rayon). The
    /// result equals calling [`Estimator::estimate`] on each in order.
    pub fn estimate_many(
        &self,
        frame: &RgbdFrame,
        objects: &[(&Mask, &ReferenceModel)],
    ) -> Vec<Result<PoseEstimate, PipelineError>> {
        objects
            .par_iter()
            .map(|(mask, reference)| self.estimate(frame, mask, reference))
            .collect()
    }
}

/// The short scaled ICP that fits hypotheses to the target's depth points
/// (8 rounds; [`HypothesisConfig::two_sided_fit`] and
/// [`HypothesisConfig::visible_fit`]).
fn hypothesis_fit(hyp: &crate::HypothesisConfig) -> IcpConfig {
    let mut icp = IcpConfig::classical(8, hyp.two_sided_fit);
    icp.hidden_tolerance_m = hyp.visible_fit.then_some(hyp.depth_tolerance_m);
    icp
}

/// [`HypothesisConfig::upright_refit`]'s fit of an upright hypothesis at
/// `pose`: about `axis` (the plane's normal) only, from a start at the
/// target's size, the posed vertices beyond the frame left out. `None`
/// without an axis.
///
/// [`HypothesisConfig::upright_refit`]: crate::HypothesisConfig::upright_refit
fn upright_refit(
    mesh: &Mesh,
    pose: &Sim3,
    points: &RefineTarget,
    hyp: &crate::HypothesisConfig,
    axis: Option<Unit<Vector3<f64>>>,
) -> Result<Option<Sim3>, PipelineError> {
    let Some(axis) = axis else {
        return Ok(None);
    };
    let start = if points.known_scale {
        *pose
    } else {
        size_matched(mesh, pose, points, hyp.depth_tolerance_m)?.map_or(*pose, |(s, _)| s)
    };
    let mut icp = hypothesis_fit(hyp);
    icp.fixed_axis = Some(axis);
    icp.beyond_frame_hidden = true;
    Ok(Some(icp_fit(mesh, &start, points, &icp)?))
}

/// Milliseconds since `t`.
pub(crate) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(confidence: f32) -> Option<ViewPose> {
        Some(ViewPose {
            pose: Sim3::identity(),
            confidence,
            correspondences: 10,
            inliers: 5,
        })
    }

    #[test]
    fn the_most_confident_views_are_reiterated() {
        let views = vec![view(0.5), None, view(0.7), view(0.5), view(0.2)];
        assert_eq!(reiterated(&views, 2), vec![true, false, true, false, false]);
        // Ties go to the lower index; views without a pose never count.
        assert_eq!(reiterated(&views, 3), vec![true, false, true, true, false]);
        assert_eq!(reiterated(&views, 0), vec![true; 5]);
        assert_eq!(reiterated(&views, 9), vec![true; 5]);
    }
}
