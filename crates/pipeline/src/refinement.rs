//! The refinement stage (paper 3.3) after the coarse estimate: the 3D
//! features of the alignment loss, then `universal6d_refine`.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Point3;
use universal6d_core::{Mask, RgbdFrame};
use universal6d_features2d::CropRect;
use universal6d_features3d::{
    Fpfh, PointFeatureExtractor, PointFeatures, PointIndex, estimate_normals, lift_2d,
    reduce_jointly,
};
use universal6d_refine::{
    AlignFeatures, LossTerms, PoseRefiner, RefineConfig, RefineTarget, Refiner,
};
use universal6d_render::crop_intrinsics;

use crate::{Estimator, PipelineError, PoseEstimate, ReferenceModel};

/// Where the 3D features of the alignment loss `L_g` come from.
#[derive(Clone)]
pub enum AlignSource {
    /// No alignment loss.
    None,
    /// FPFH on the target points and the coarse-posed reference vertices
    /// (normals oriented towards the camera); the embedded default.
    Fpfh(Fpfh),
    /// Any point network (the paper: DGCNN conv6), PCA-reduced to 64.
    Network(Arc<dyn PointFeatureExtractor>),
    /// The 2D features lifted onto the points: the target crop's map at the
    /// target points, and the map of a rendering at the coarse pose at the
    /// visible reference vertices (not in the paper).
    Lifted2d,
}

impl std::fmt::Debug for AlignSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::None => f.write_str("None"),
            Self::Fpfh(x) => write!(f, "Fpfh({x:?})"),
            Self::Network(n) => write!(f, "Network({})", n.name()),
            Self::Lifted2d => f.write_str("Lifted2d"),
        }
    }
}

/// Settings of the refinement stage.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct RefinementSetup {
    /// The optimiser's settings.
    pub config: RefineConfig,
    /// The alignment loss' features.
    pub align: AlignSource,
    /// Side of the mask crop, pixels.
    pub mask_size: u32,
    /// Most target points used.
    pub max_points: usize,
    /// Leave out of the silhouette and Chamfer terms the pixels outside
    /// the mask where the coarse pose's rendering is not contradicted by
    /// the observed depth (an occluder or a truncated mask may hide the
    /// object there; `RefineTarget::ignore_hidden`). Not in the paper.
    pub occlusion_aware: bool,
    /// Keep a coarse estimate that stands upright on the supporting plane
    /// ([`PoseEstimate::upright_axis`]) upright: the refiner turns it only
    /// about the plane's normal (`RefineTarget::upright_axis`). The coarse
    /// stage chose that fit over the free one by its score; without this,
    /// the silhouette and Chamfer terms tilt it again where the reference's
    /// shape differs or the mask is cut. Not in the paper. On seeds 0-99
    /// with the camera rolled, at half resolution and under 35 % occlusion
    /// (pooled), 5°5cm 55.2 → 60.7 and 10°5cm 75.5 → 76.2; as shot 5°5cm
    /// 60.7 → 65.0 and 10°5cm 82.2 → 81.6, where tilted objects that won
    /// upright keep their tilt error (README, robustness).
    pub keep_upright: bool,
}

impl Default for RefinementSetup {
    /// The paper's 80 Adam steps, FPFH alignment features, a 64 x 64 mask crop, 500 points.
    fn default() -> Self {
        Self {
            config: RefineConfig::default(),
            align: AlignSource::Fpfh(Fpfh::default()),
            mask_size: 64,
            max_points: 500,
            occlusion_aware: true,
            keep_upright: true,
        }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct RefinementDiagnostics {
    /// Total loss before each step and after the last.
    pub losses: Vec<f64>,
    /// Loss terms at the start and the end.
    pub terms: (LossTerms, LossTerms),
    /// Steps taken.
    pub steps: usize,
    /// Per-axis scale found.
    pub axis_scale: nalgebra::Vector3<f64>,
}

fn posed_vertices(reference: &ReferenceModel, pose: &universal6d_core::Sim3) -> Vec<Point3<f64>> {
    reference
        .mesh
        .positions
        .iter()
        .map(|v| pose.apply(&v.cast()))
        .collect()
}

impl Estimator {
    fn align_features(
        &self,
        align: &AlignSource,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
        coarse: &PoseEstimate,
        target: &RefineTarget,
    ) -> Result<(Option<AlignFeatures>, f64), PipelineError> {
        let model_pts = posed_vertices(reference, &coarse.pose);
        let origin = Point3::origin();
        let mut network_ms = 0.0;
        let (t, m) = match align {
            AlignSource::None => return Ok((None, 0.0)),
            AlignSource::Fpfh(f) => {
                let tn = estimate_normals(
                    &target.points,
                    &PointIndex::new(&target.points),
                    f.normal_k,
                    &origin,
                );
                let mn = estimate_normals(
                    &model_pts,
                    &PointIndex::new(&model_pts),
                    f.normal_k,
                    &origin,
                );
                (
                    f.extract(&target.points, Some(&tn))?,
                    f.extract(&model_pts, Some(&mn))?,
                )
            }
            AlignSource::Network(n) => (
                n.extract(&target.points, None)?,
                n.extract(&model_pts, None)?,
            ),
            AlignSource::Lifted2d => {
                let bbox = mask.bounding_box().ok_or(PipelineError::EmptyMask)?;
                let (crop_k, (x0, y0, side)) = crop_intrinsics(
                    frame.intrinsics(),
                    bbox,
                    self.config.padding,
                    self.config.crop_size,
                )?;
                let render = self
                    .renderer
                    .render(&reference.mesh, &coarse.pose, &crop_k)?;
                let masked = frame.color().masked(mask, [0; 3])?;
                let t0 = Instant::now();
                let maps = self.extract(&[
                    (&masked, Some(CropRect::square(x0, y0, side))),
                    (&render.color, None),
                ])?;
                network_ms = t0.elapsed().as_secs_f64() * 1e3;
                let tol = 0.02 * coarse.pose.scale;
                let tf = lift_2d(&maps[0], frame.intrinsics(), &target.points, None, tol)?;
                let mf = lift_2d(&maps[1], &crop_k, &model_pts, Some(&render.depth), tol)?;
                (tf, mf)
            }
        };
        let (t, m): (PointFeatures, PointFeatures) = reduce_jointly(&t, &m, 64)?;
        Ok((
            Some(AlignFeatures {
                target: t,
                model: m,
            }),
            network_ms,
        ))
    }

    /// Runs the refinement `setup` on a coarse estimate of the object under
    /// `mask` with the estimator's refiner ([`crate::EstimatorBuilder::refiner`];
    /// by default the Adam refinement of 3.3 with `setup.config`): the
    /// returned estimate carries the refined pose, the extents of the
    /// deformed reference and the refinement's diagnostics.
    ///
    /// # Errors
    /// Refinement, feature and rendering errors.
    pub fn refine(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
        coarse: &PoseEstimate,
        setup: &RefinementSetup,
    ) -> Result<PoseEstimate, PipelineError> {
        match &self.refiner {
            Some(r) => self.refine_with(frame, mask, reference, coarse, setup, r.as_ref()),
            None => {
                let adam = Refiner::new(setup.config)?;
                self.refine_with(frame, mask, reference, coarse, setup, &adam)
            }
        }
    }

    /// [`Estimator::refine`] with the given refiner: the target is prepared
    /// by `setup` (mask crop, points, pixels that may hide the object,
    /// alignment features), then `refiner` runs.
    ///
    /// # Errors
    /// Refinement, feature and rendering errors.
    pub fn refine_with(
        &self,
        frame: &RgbdFrame,
        mask: &Mask,
        reference: &ReferenceModel,
        coarse: &PoseEstimate,
        setup: &RefinementSetup,
        refiner: &dyn PoseRefiner,
    ) -> Result<PoseEstimate, PipelineError> {
        let start = Instant::now();
        let mut target = RefineTarget::from_frame(frame, mask, setup.mask_size, setup.max_points)?;
        target.known_scale = self.config.known_scale;
        if setup.keep_upright {
            target.upright_axis = coarse
                .upright_axis
                .and_then(|n| nalgebra::Unit::try_new(n, 1e-9));
        }
        if setup.occlusion_aware {
            let rendered =
                self.renderer
                    .render(&reference.mesh, &coarse.pose, &target.intrinsics)?;
            target.ignore_hidden(&rendered.depth, self.config.hypotheses.depth_tolerance_m)?;
        }
        let (features, features_ms) =
            self.align_features(&setup.align, frame, mask, reference, coarse, &target)?;
        let r = refiner.refine_pose(&reference.mesh, &coarse.pose, &target, features.as_ref())?;
        let mut out = coarse.clone();
        out.pose = r.pose;
        out.extents = r.extents;
        out.refinement = Some(RefinementDiagnostics {
            losses: r.losses,
            terms: r.terms,
            steps: r.steps,
            axis_scale: r.axis_scale,
        });
        let ms = start.elapsed().as_secs_f64() * 1e3;
        out.timings.features_ms += features_ms;
        out.timings.refine_ms += ms - features_ms;
        out.timings.total_ms += ms;
        Ok(out)
    }
}
