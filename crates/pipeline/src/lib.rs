//! # universal6d-pipeline — the coarse estimator (paper 3.2)
//!
//! [`Estimator::estimate`] implements the keypoint-level coarse stage:
//!
//! 1. crop the target around its mask (square, padded) and extract its
//!    dense features (background blacked out);
//! 2. for each reference view (front, back, two sides, precomputed once in a
//!    [`ReferenceModel`]): joint PCA of the pair, cyclical-distance matches
//!    (eq. 3), lifting (target by depth, reference by object coordinates),
//!    RANSAC + Umeyama (eq. 4);
//! 3. re-render the reference at that pose in the target crop's framing and
//!    repeat (the paper's 2 iterations). The paper does not say what to do
//!    when an iteration gets worse; here an iteration replaces the previous
//!    estimate only when its confidence improves (the guard);
//! 4. keep the view with the highest confidence (mean cosine similarity of
//!    its matches).
//!
//! The refinement of 3.3 plugs in after this stage (its own crate, to come).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector3;
use universal6d_core::{Category, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_correspond::{CorrespondError, MatchConfig, PairConfig, correspond_pair};
use universal6d_features2d::{CropRect, FeatureExtractor, FeatureMap};
use universal6d_registration::{Correspondence, RansacConfig, Threshold, ransac_similarity};
use universal6d_render::{
    CpuRasterizer, Renderer, Rendering, ViewPlan, canonical_views, crop_intrinsics,
};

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
        }
    }
}

/// What does not depend on the frame: the reference mesh, its canonical
/// views, their renderings and features. Build once per (mesh, extractor)
/// with [`Estimator::reference`]; `Send + Sync`, reusable across frames.
#[derive(Debug, Clone)]
pub struct ReferenceModel {
    /// The reference mesh (object frame: NOCS-canonical).
    pub mesh: Mesh,
    /// Its category.
    pub category: Category,
    views: Vec<(ViewPlan, Rendering, FeatureMap)>,
}

/// Diagnostics of one reference view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewDiagnostics {
    /// Azimuth of the initial view, degrees.
    pub azimuth_deg: f64,
    /// Confidence after each iteration.
    pub confidences: Vec<f32>,
    /// Lifted correspondences of the kept iteration.
    pub correspondences: usize,
    /// RANSAC inliers of the kept iteration.
    pub inliers: usize,
    /// Iteration kept (0-based).
    pub kept_iteration: usize,
}

/// The result of [`Estimator::estimate`].
#[derive(Debug, Clone)]
pub struct PoseEstimate {
    /// Object-to-camera similarity.
    pub pose: Sim3,
    /// Object-frame box extents (the metric box is `pose.scale * extents`).
    pub extents: Vector3<f64>,
    /// Confidence of the chosen view.
    pub confidence: f32,
    /// Index of the chosen view.
    pub view: usize,
    /// Per-view diagnostics.
    pub views: Vec<ViewDiagnostics>,
    /// Milliseconds spent in feature extraction (network forwards).
    pub features_ms: f64,
    /// Milliseconds spent elsewhere (rendering, PCA, matching, RANSAC).
    pub other_ms: f64,
}

/// The estimator: a feature backend, a renderer and the settings.
pub struct Estimator {
    extractor: Arc<dyn FeatureExtractor>,
    renderer: Arc<dyn Renderer>,
    /// Settings.
    pub config: EstimatorConfig,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator")
            .field("extractor", &self.extractor.name())
            .field("renderer", &self.renderer.name())
            .field("config", &self.config)
            .finish()
    }
}

struct ViewPose {
    pose: Sim3,
    confidence: f32,
    correspondences: usize,
    inliers: usize,
}

impl Estimator {
    /// An estimator with the given feature backend (shared, e.g. one
    /// network for several estimators), the CPU rasterizer and default
    /// settings.
    pub fn new(extractor: Arc<dyn FeatureExtractor>) -> Self {
        Self {
            extractor,
            renderer: Arc::new(CpuRasterizer::default()),
            config: EstimatorConfig::default(),
        }
    }

    /// Replaces the renderer.
    pub fn with_renderer(mut self, renderer: Arc<dyn Renderer>) -> Self {
        self.renderer = renderer;
        self
    }

    /// Replaces the settings.
    pub fn with_config(mut self, config: EstimatorConfig) -> Self {
        self.config = config;
        self
    }

    /// Precomputes a reference model: canonical views, renderings, features.
    ///
    /// # Errors
    /// Rendering or feature errors.
    pub fn reference(
        &self,
        mesh: Mesh,
        category: Category,
    ) -> Result<ReferenceModel, PipelineError> {
        let plans = canonical_views(
            &mesh,
            self.config.views,
            self.config.elevation_deg,
            self.config.fill,
            self.config.crop_size,
        )?;
        let renders: Vec<Rendering> = plans
            .iter()
            .map(|p| self.renderer.render(&mesh, &p.pose, &p.intrinsics))
            .collect::<Result<_, _>>()?;
        let inputs: Vec<(&universal6d_core::RgbImage, Option<CropRect>)> =
            renders.iter().map(|r| (&r.color, None)).collect();
        let feats = self.extractor.extract_batch(&inputs)?;
        let views = plans
            .into_iter()
            .zip(renders)
            .zip(feats)
            .map(|((p, r), f)| (p, r, f))
            .collect();
        Ok(ReferenceModel {
            mesh,
            category,
            views,
        })
    }

    /// Match, lift and fit one (target, reference rendering) pair.
    #[allow(clippy::too_many_arguments)]
    fn fit_pair(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        tmap: &FeatureMap,
        rmap: &FeatureMap,
        render: &Rendering,
    ) -> Result<Option<ViewPose>, PipelineError> {
        let pair = PairConfig {
            pca_dims: self.config.pca_dims,
            matching: MatchConfig {
                m: self.config.matches,
                ..MatchConfig::default()
            },
            ..PairConfig::default()
        };
        let (m, lifted) = match correspond_pair(frame, mask, tmap, rmap, render, &pair) {
            Ok(r) => r,
            // A rendering whose object covers no cell gives no pose for this view.
            Err(CorrespondError::EmptyMask("reference")) => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let corr: Vec<Correspondence> = lifted.into_iter().map(Correspondence::from).collect();
        let r = ransac_similarity(&corr, &self.config.ransac)?;
        Ok(r.model.map(|pose| ViewPose {
            pose,
            confidence: m.confidence,
            correspondences: corr.len(),
            inliers: r.inliers.len(),
        }))
    }

    /// Estimates the pose and size of the object under `mask` in `frame`.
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
        frame.check_mask(mask)?;
        let bbox = mask.bounding_box().ok_or(PipelineError::EmptyMask)?;
        let (crop_k, (x0, y0, side)) = crop_intrinsics(
            frame.intrinsics(),
            bbox,
            self.config.padding,
            self.config.crop_size,
        )?;
        let crop = CropRect::square(x0, y0, side);
        let masked = frame.color().masked(mask, [0; 3])?;
        let t0 = Instant::now();
        let tmap = self.extractor.extract(&masked, Some(crop))?;
        let mut features_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut diags = Vec::new();
        let mut best: Option<(usize, ViewPose)> = None;
        for (vi, (plan, render0, rmap0)) in reference.views.iter().enumerate() {
            let mut current = self.fit_pair(frame, mask, &tmap, rmap0, render0)?;
            let mut confidences = vec![current.as_ref().map_or(0.0, |c| c.confidence)];
            let mut kept = 0;
            for it in 1..self.config.iterations {
                let Some(cur) = &current else { break };
                let render = self.renderer.render(&reference.mesh, &cur.pose, &crop_k)?;
                if render.empty {
                    break;
                }
                let tf = Instant::now();
                let rmap = self.extractor.extract(&render.color, None)?;
                features_ms += tf.elapsed().as_secs_f64() * 1e3;
                let next = self.fit_pair(frame, mask, &tmap, &rmap, &render)?;
                confidences.push(next.as_ref().map_or(0.0, |c| c.confidence));
                match next {
                    Some(n) if !self.config.guard || n.confidence > cur.confidence => {
                        current = Some(n);
                        kept = it;
                    }
                    _ => {}
                }
            }
            diags.push(ViewDiagnostics {
                azimuth_deg: plan.azimuth_deg,
                confidences,
                correspondences: current.as_ref().map_or(0, |c| c.correspondences),
                inliers: current.as_ref().map_or(0, |c| c.inliers),
                kept_iteration: kept,
            });
            if let Some(c) = current
                && best
                    .as_ref()
                    .is_none_or(|(_, b)| c.confidence > b.confidence)
            {
                best = Some((vi, c));
            }
        }
        let (view, chosen) = best.ok_or_else(|| {
            PipelineError::NoPose(format!("{} views tried", reference.views.len()))
        })?;
        let other_ms = t0.elapsed().as_secs_f64() * 1e3 - features_ms;
        Ok(PoseEstimate {
            pose: chosen.pose,
            extents: reference.mesh.extents(),
            confidence: chosen.confidence,
            view,
            views: diags,
            features_ms,
            other_ms: other_ms.max(0.0),
        })
    }
}
