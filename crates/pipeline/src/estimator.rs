//! The estimator, its builder and its results (see the crate docs).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use rayon::prelude::*;
use universal6d_core::{Category, Mask, Mesh, RgbImage, RgbdFrame, Sim3};
use universal6d_correspond::{CorrespondError, MatchConfig, PairConfig, correspond_pair};
use universal6d_features2d::{CropRect, FeatureExtractor, FeatureMap, fuse};
use universal6d_registration::{Correspondence, RansacConfig, ransac_similarity};
use universal6d_render::{
    CpuRasterizer, Renderer, Rendering, ViewPlan, canonical_views, crop_intrinsics,
};

use crate::compare::{CompareScore, CompareTarget};
use crate::{EstimatorConfig, PipelineError, RefinementDiagnostics, RefinementSetup};

/// What does not depend on the frame: the reference mesh, its canonical
/// views, their renderings and features. Build once per (mesh, estimator)
/// with [`Estimator::reference`]; `Send + Sync`, reusable across frames and
/// threads.
#[derive(Debug, Clone)]
pub struct ReferenceModel {
    /// The reference mesh (object frame: NOCS-canonical).
    pub mesh: Mesh,
    /// Its category.
    pub category: Category,
    views: Vec<(ViewPlan, Rendering, FeatureMap)>,
}

impl ReferenceModel {
    /// Number of precomputed views.
    pub fn view_count(&self) -> usize {
        self.views.len()
    }
}

/// Diagnostics of one reference view.
#[derive(Debug, Clone, PartialEq)]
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
}

/// A scored pose hypothesis.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    /// Where it came from.
    pub source: HypothesisSource,
    /// Object-to-camera similarity.
    pub pose: Sim3,
    /// Feature confidence of its view.
    pub confidence: f32,
    /// Render-and-compare scores (`None` when hypotheses are off).
    pub compare: Option<CompareScore>,
}

/// Where the time of one estimate went, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
    /// Adds a feature backend with fusion weight 1.
    pub fn extractor(self, extractor: Arc<dyn FeatureExtractor>) -> Self {
        self.weighted_extractor(extractor, 1.0)
    }

    /// Adds a feature backend with a fusion weight (the paper's `alpha`).
    pub fn weighted_extractor(mut self, extractor: Arc<dyn FeatureExtractor>, weight: f32) -> Self {
        self.extractors.push((extractor, weight));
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
        })
    }
}

/// The estimator: feature backends, a renderer and the settings.
pub struct Estimator {
    extractors: Vec<(Arc<dyn FeatureExtractor>, f32)>,
    pub(crate) renderer: Arc<dyn Renderer>,
    pub(crate) config: EstimatorConfig,
    refinement: Option<RefinementSetup>,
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

/// Bottles, bowls and cans: shapes a spin about `y` cannot tell apart.
fn rotationally_symmetric(c: &Category) -> bool {
    matches!(c, Category::Bottle | Category::Bowl | Category::Can)
}

impl Estimator {
    /// A builder with the paper's defaults.
    pub fn builder() -> EstimatorBuilder {
        EstimatorBuilder::default()
    }

    /// An estimator with one feature backend, the CPU rasterizer and
    /// default settings (shorthand for the builder).
    pub fn new(extractor: Arc<dyn FeatureExtractor>) -> Self {
        Self {
            extractors: vec![(extractor, 1.0)],
            renderer: Arc::new(CpuRasterizer::default()),
            config: EstimatorConfig::default(),
            refinement: None,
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
        let inputs: Vec<(&RgbImage, Option<CropRect>)> =
            renders.iter().map(|r| (&r.color, None)).collect();
        let feats = self.extract(&inputs)?;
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
    fn fit_pair(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        tmap: &FeatureMap,
        rmap: &FeatureMap,
        render: &Rendering,
        timings: &mut Timings,
    ) -> Result<Option<ViewPose>, PipelineError> {
        let pair = PairConfig {
            pca_dims: self.config.pca_dims,
            matching: MatchConfig {
                m: self.config.matches,
                ..MatchConfig::default()
            },
            ..PairConfig::default()
        };
        let t = Instant::now();
        let result = correspond_pair(frame, mask, tmap, rmap, render, &pair);
        timings.correspond_ms += ms(t);
        let (m, lifted) = match result {
            Ok(r) => r,
            // A rendering whose object covers no cell gives no pose for this view.
            Err(CorrespondError::EmptyMask("reference")) => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let corr: Vec<Correspondence> = lifted.into_iter().map(Correspondence::from).collect();
        let t = Instant::now();
        let r = ransac_similarity(&corr, &self.config.ransac)?;
        timings.ransac_ms += ms(t);
        Ok(r.model.map(|pose| ViewPose {
            pose,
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
        let coarse = self.estimate_coarse(frame, mask, reference)?;
        match &self.refinement {
            Some(setup) => self.refine(frame, mask, reference, &coarse, setup),
            None => Ok(coarse),
        }
    }

    /// The coarse stage only (paper 3.2), whatever the builder added.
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
        let mut timings = Timings::default();
        frame.check_mask(mask)?;
        let bbox = mask.bounding_box().ok_or(PipelineError::EmptyMask)?;
        let (crop_k, window) = crop_intrinsics(
            frame.intrinsics(),
            bbox,
            self.config.padding,
            self.config.crop_size,
        )?;
        let crop = CropRect::square(window.0, window.1, window.2);
        let masked = frame.color().masked(mask, [0; 3])?;
        let t = Instant::now();
        let tmap = self
            .extract(&[(&masked, Some(crop))])?
            .pop()
            .ok_or_else(|| PipelineError::NoPose("the feature backend returned no map".into()))?;
        timings.features_ms += ms(t);

        // Iteration 0 on the precomputed views.
        let mut current: Vec<Option<ViewPose>> = Vec::with_capacity(reference.views.len());
        let mut diags: Vec<ViewDiagnostics> = Vec::with_capacity(reference.views.len());
        for (plan, render0, rmap0) in &reference.views {
            let c = self.fit_pair(frame, mask, &tmap, rmap0, render0, &mut timings)?;
            diags.push(ViewDiagnostics {
                azimuth_deg: plan.azimuth_deg,
                confidences: vec![c.as_ref().map_or(0.0, |c| c.confidence)],
                correspondences: 0,
                inliers: 0,
                kept_iteration: 0,
            });
            current.push(c);
        }
        // Re-rendered iterations, the views' forward passes batched.
        for it in 1..self.config.iterations {
            let t = Instant::now();
            let mut renders: Vec<(usize, Rendering)> = Vec::new();
            for (vi, c) in current.iter().enumerate() {
                if let Some(c) = c {
                    let r = self.renderer.render(&reference.mesh, &c.pose, &crop_k)?;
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
            for ((vi, render), rmap) in renders.iter().zip(&maps) {
                let next = self.fit_pair(frame, mask, &tmap, rmap, render, &mut timings)?;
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
        // The most confident view (the paper's choice); ties to the lower index.
        let best = current
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.as_ref().map(|c| (i, c)))
            .fold(None::<(usize, &ViewPose)>, |acc, (i, c)| match acc {
                Some((_, b)) if b.confidence >= c.confidence => acc,
                _ => Some((i, c)),
            })
            .ok_or_else(|| {
                PipelineError::NoPose(format!("{} views tried", reference.views.len()))
            })?;
        let hyp = self.config.hypotheses;
        let mut hypotheses = Vec::new();
        if hyp.per_view {
            for (i, c) in current.iter().enumerate() {
                if let Some(c) = c {
                    hypotheses.push((HypothesisSource::View(i), c.pose, c.confidence, i));
                }
            }
        } else {
            hypotheses.push((
                HypothesisSource::View(best.0),
                best.1.pose,
                best.1.confidence,
                best.0,
            ));
        }
        if hyp.spins > 0 && !rotationally_symmetric(&reference.category) {
            for k in 1..=hyp.spins {
                let degrees = 360.0 * k as f64 / (hyp.spins + 1) as f64;
                let spin = Sim3::rigid(
                    Rotation3::from_axis_angle(&Vector3::y_axis(), degrees.to_radians()),
                    Vector3::zeros(),
                );
                hypotheses.push((
                    HypothesisSource::Spin {
                        view: best.0,
                        degrees,
                    },
                    best.1.pose.compose(&spin),
                    best.1.confidence,
                    best.0,
                ));
            }
        }
        let mut scored: Vec<Hypothesis> = Vec::with_capacity(hypotheses.len());
        let mut chosen = hypotheses
            .iter()
            .position(|h| h.0 == HypothesisSource::View(best.0))
            .unwrap_or(0);
        if hyp.enabled() {
            let t = Instant::now();
            let target = CompareTarget::new(frame, mask, window, hyp.compare_size)?;
            let mut best_score = f64::NEG_INFINITY;
            for (i, (source, pose, confidence, _)) in hypotheses.iter().enumerate() {
                let s = target.score(
                    self.renderer.as_ref(),
                    &reference.mesh,
                    pose,
                    hyp.depth_tolerance,
                )?;
                if s.score() > best_score {
                    best_score = s.score();
                    chosen = i;
                }
                scored.push(Hypothesis {
                    source: *source,
                    pose: *pose,
                    confidence: *confidence,
                    compare: Some(s),
                });
            }
            timings.scoring_ms += ms(t);
        } else {
            scored.extend(
                hypotheses
                    .iter()
                    .map(|(source, pose, confidence, _)| Hypothesis {
                        source: *source,
                        pose: *pose,
                        confidence: *confidence,
                        compare: None,
                    }),
            );
        }
        let (pose, confidence, view) = (
            scored[chosen].pose,
            scored[chosen].confidence,
            hypotheses[chosen].3,
        );
        timings.total_ms = ms(start);
        Ok(PoseEstimate {
            pose,
            extents: reference.mesh.extents(),
            confidence,
            view,
            views: diags,
            hypotheses: scored,
            chosen,
            timings,
            refinement: None,
        })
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

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
