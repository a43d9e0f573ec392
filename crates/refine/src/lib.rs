//! # universal6d-refine — pixel-level pose and shape refinement (paper 3.3)
//!
//! Starting from the coarse pose `(ŝR̂, T̂)`, [`Refiner::refine`] optimises
//! a rotation increment `ΔR`, a translation `ΔT`, a per-axis log scale `Δs`
//! and a per-vertex deformation `ΔV` of the reference mesh `V` with Adam:
//!
//! ```text
//! V̄ = e^{Δs} ⊙ (V + ΔV),   p = ΔR · ŝR̂ · V̄ + T̂ + ΔT
//! L = α_m L_m + α_c L_c + α_g L_g                     (pose optimisation)
//!   + α_p L_p + α_ce L_ce + α_d L_d                   (regularisation, appendix 1.3)
//!   + α_e L_edge + α_n L_normal + α_l L_laplacian     (PyTorch3D-style mesh terms)
//! ```
//!
//! * `L_m = 1 − softIoU` of the posed mesh's soft silhouette
//!   (`universal6d_render::SoftSilhouette`) and the target mask, in a small
//!   crop around the target;
//! * `L_c`: Chamfer between the target's masked depth points and the posed
//!   vertices: every target point to its nearest vertex, and every
//!   *visible* vertex (z-buffer test, refreshed with the pairs) to its
//!   nearest target point (the vertices are the reference's own samples;
//!   only visible ones can have a depth counterpart);
//! * `L_g = ½ mean |p_i − t|²` over pairs whose 3D features have cosine
//!   above `β_g = 0.8` (pairs recomputed every few steps among spatial
//!   neighbours, so they follow the pose);
//! * `L_p`, `L_ce`, `L_d`: posed vertices near the coarse-posed ones, the
//!   centroid near the coarse centroid, `|ΔV|` small.
//!
//! Distances are in units of the coarse scale `ŝ` (the object's diagonal),
//! squared means rather than the paper's norms (smooth at the start); the
//! weights are the paper's (α_m 1, α_g 1, α_ce 1, α_d 1) except α_c = 10
//! and α_p = 1 (see [`LossWeights`]). Every term has an analytic gradient (finite-difference tested);
//! the rotation is updated on the manifold (`R ← exp(δ) R`, Adam on the
//! tangent gradient). [`Refiner::track`] is the tracking mode of the paper's
//! "Limitations": refinement only, warm-started from the previous pose.
//! [`icp_refine`] is the classical baseline the full refinement must beat;
//! [`icp_refine_two_sided`] (not in the paper) adds the pairs from the
//! target's side and is how the coarse stage fits its pose hypotheses
//! ([`icp_fit`], which also leaves out vertices the depth says may be
//! hidden: [`IcpConfig::hidden_tolerance_m`]).
//! [`icp_point_to_plane`] (not in the paper) is the tracker's fit: rigid,
//! each depth point against the plane of the nearest visible
//! [`SurfaceSamples`] point facing the same way,
//! `min Σ ((R q + t − p) · n)²` by damped Gauss-Newton, holding the
//! shifts, and the spin about the object's up axis, that a seen surface
//! barely constrains ([`PlaneStep`]).
//!
//! Both sit behind the [`PoseRefiner`] trait ([`Refiner`] and
//! [`ScaledIcp`]), so that the pipeline's builder takes either, or a
//! user's own.

mod adam;
mod icp;
mod losses;
mod mesh_reg;
mod pose_refiner;
mod problem;

pub use icp::{
    ICP_DAMPING, ICP_HOLD, IcpConfig, PlaneStep, SurfaceSamples, Visibility, icp_fit,
    icp_point_to_plane, icp_point_to_plane_within, icp_refine, icp_refine_two_sided, size_matched,
    target_normals,
};
pub use losses::{align_loss, chamfer_loss, mask_loss, pose_losses};
pub use mesh_reg::Topology;
pub use pose_refiner::{PoseRefiner, ScaledIcp};
pub use problem::{AlignFeatures, LossTerms, RefineTarget, may_be_hidden, visible_vertices};
/// The optimisation problem itself, for the finite-difference gradient
/// checks (feature `test-utils`); not part of the API.
#[cfg(any(test, feature = "test-utils"))]
pub use problem::{Gradient, Params, Problem};
#[cfg(not(any(test, feature = "test-utils")))]
use problem::{Params, Problem};

use nalgebra::Vector3;
use universal6d_core::{Mesh, Sim3};
use universal6d_render::SoftSilhouetteParams;

/// Errors of the refinement.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RefineError {
    /// Invalid settings.
    #[error("invalid refinement setting {field} = {value}: expected {hint}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is valid.
        hint: &'static str,
    },
    /// Too little target data.
    #[error("refinement needs target data: {0}")]
    NoTarget(String),
    /// The soft silhouette failed.
    #[error(transparent)]
    Render(#[from] universal6d_render::RenderError),
    /// Core errors (mesh, intrinsics).
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// 3D feature errors.
    #[error(transparent)]
    Features(#[from] universal6d_features3d::Features3dError),
    /// Registration errors (ICP).
    #[error(transparent)]
    Registration(#[from] universal6d_registration::RegistrationError),
}

/// Loss weights: the paper's `α_m`, `α_g`, `α_ce`, `α_d`; `α_c = 10` and
/// `α_p = 1` instead of its 0.1 and 20, because these terms are squared
/// means in units of the object's size here (the paper leaves the units
/// open): measured on the recovery case, the paper's values leave the
/// Chamfer term without effect and hold the pose at its start.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct LossWeights {
    /// Mask `α_m`.
    pub mask: f64,
    /// Chamfer `α_c`.
    pub chamfer: f64,
    /// Universal alignment `α_g`.
    pub align: f64,
    /// Pose regularisation `α_p`.
    pub pose: f64,
    /// Centre regularisation `α_ce`.
    pub centre: f64,
    /// Deformation magnitude `α_d`.
    pub deform: f64,
    /// Edge length (not given by the paper).
    pub edge: f64,
    /// Normal consistency (not given by the paper).
    pub normal: f64,
    /// Laplacian smoothness of the deformation (not given by the paper).
    pub laplacian: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            mask: 1.0,
            chamfer: 10.0,
            align: 1.0,
            pose: 1.0,
            centre: 1.0,
            deform: 1.0,
            edge: 1.0,
            normal: 0.1,
            laplacian: 10.0,
        }
    }
}

/// The default [`RefineConfig::silhouette_triangles`].
pub const SILHOUETTE_TRIANGLES: usize = 400;

/// Settings of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RefineConfig {
    /// Adam steps (the paper: 80).
    pub steps: usize,
    /// Learning rate of the rotation, radians per step.
    pub lr_rotation: f64,
    /// Learning rate of the translation, in units of the coarse scale.
    pub lr_translation: f64,
    /// Learning rate of the log scale.
    pub lr_scale: f64,
    /// Learning rate of the deformation (object units, unit diagonal).
    pub lr_deform: f64,
    /// Loss weights.
    pub weights: LossWeights,
    /// Feature cosine threshold of `L_g` (the paper's `β_g`).
    pub beta_g: f32,
    /// Recompute the `L_g` pairs every this many steps.
    pub pair_every: usize,
    /// Candidate vertices per target point for the pairs (nearest at the current pose).
    pub pair_candidates: usize,
    /// Optimise the per-vertex deformation (ablation: off).
    pub deform: bool,
    /// Use the alignment loss (ablation: off).
    pub use_align: bool,
    /// Stop when the loss improved by less than this fraction over `patience` steps.
    pub plateau: f64,
    /// Window of the plateau test.
    pub patience: usize,
    /// Most triangles of the mask term's mesh: the soft silhouette is drawn
    /// with the reference simplified to this budget over the same vertices
    /// (`universal6d_render::lod`, at most 1 % of its size off), since only
    /// its outline matters there; the other terms use every vertex. 0: the
    /// full mesh. Not in the paper.
    pub silhouette_triangles: usize,
    /// Soft silhouette of the mask term. Its `k_nearest` and `epsilon`
    /// truncate the aggregation for speed; the analytic gradient is exact
    /// for the truncated function up to those dropped contributions (about
    /// 0.4 % with the defaults, measured against finite differences).
    pub silhouette: SoftSilhouetteParams,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            steps: 80,
            lr_rotation: 0.004,
            lr_translation: 0.003,
            lr_scale: 0.004,
            lr_deform: 0.0002,
            weights: LossWeights::default(),
            beta_g: 0.8,
            pair_every: 10,
            pair_candidates: 16,
            deform: true,
            use_align: true,
            plateau: 1e-4,
            patience: 15,
            silhouette_triangles: SILHOUETTE_TRIANGLES,
            silhouette: SoftSilhouetteParams::new(1.0, 8, 1e-4),
        }
    }
}

impl RefineConfig {
    fn validate(&self) -> Result<(), RefineError> {
        let bad = |field, value: f64, hint| Err(RefineError::InvalidConfig { field, value, hint });
        for (field, v) in [
            ("lr_rotation", self.lr_rotation),
            ("lr_translation", self.lr_translation),
            ("lr_scale", self.lr_scale),
            ("lr_deform", self.lr_deform),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "a finite learning rate >= 0");
            }
        }
        if self.pair_every == 0 {
            return bad("pair_every", 0.0, "at least 1 step");
        }
        Ok(())
    }
}

/// The result of a refinement.
#[derive(Debug, Clone)]
pub struct Refinement {
    /// Refined object-to-camera pose; its uniform scale is the coarse one,
    /// the per-axis scale and deformation live in `mesh`.
    pub pose: Sim3,
    /// Per-axis scale `e^{Δs}`.
    pub axis_scale: Vector3<f64>,
    /// The deformed reference `e^{Δs} ⊙ (V + ΔV)` in the object frame.
    pub mesh: Mesh,
    /// Object-frame box extents of the deformed mesh (metric box = `pose.scale * extents`).
    pub extents: Vector3<f64>,
    /// Total loss before each step and after the last.
    pub losses: Vec<f64>,
    /// Loss terms at the start and at the end.
    pub terms: (LossTerms, LossTerms),
    /// Steps taken (fewer than configured after an early stop).
    pub steps: usize,
}

/// The refinement: settings plus the optional 3D features of `L_g`.
#[derive(Debug, Clone, Default)]
pub struct Refiner {
    /// Settings.
    pub config: RefineConfig,
}

impl Refiner {
    /// A refiner with `config`.
    ///
    /// # Errors
    /// [`RefineError::InvalidConfig`].
    pub fn new(config: RefineConfig) -> Result<Self, RefineError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// Refines `coarse` (object to camera, uniform scale) of `mesh`
    /// (NOCS frame) against `target`, with the features of `L_g` when given.
    /// With [`RefineTarget::upright_axis`] the rotation steps only about
    /// that axis (Adam on the one angle), so an upright pose stays upright.
    ///
    /// # Errors
    /// [`RefineError::NoTarget`] when the target has no points near the
    /// coarse object; soft-silhouette errors.
    pub fn refine(
        &self,
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        features: Option<&AlignFeatures>,
    ) -> Result<Refinement, RefineError> {
        self.run(mesh, coarse, target, features, self.config.steps)
    }

    /// Tracking mode: refinement only, from the previous frame's `pose`,
    /// with `steps` steps (e.g. 20).
    ///
    /// # Errors
    /// As [`Refiner::refine`].
    pub fn track(
        &self,
        mesh: &Mesh,
        previous: &Sim3,
        target: &RefineTarget,
        steps: usize,
    ) -> Result<Refinement, RefineError> {
        self.run(mesh, previous, target, None, steps)
    }

    fn run(
        &self,
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        features: Option<&AlignFeatures>,
        steps: usize,
    ) -> Result<Refinement, RefineError> {
        let cfg = &self.config;
        let problem = Problem::new(mesh, coarse, target, cfg)?;
        let mut params = Params::zero(mesh.positions.len());
        let mut adam = adam::Adam::new(mesh.positions.len());
        let mut pairs = Vec::new();
        let mut visible = Vec::new();
        let mut losses = Vec::with_capacity(steps + 1);
        let mut first = None;
        let mut taken = 0;
        for step in 0..steps {
            if step % cfg.pair_every == 0 {
                visible = problem.visibility(&params)?;
                if cfg.use_align {
                    pairs = problem.pairs(&params, features);
                }
            }
            let (terms, grad) = problem.evaluate(&params, &pairs, &visible, true)?;
            let total = terms.total(&cfg.weights);
            losses.push(total);
            first.get_or_insert(terms);
            // A known metric size: no per-axis scale, no deformation.
            let shape = !target.known_scale;
            let lr = adam::Rates {
                rotation: cfg.lr_rotation,
                translation: cfg.lr_translation * coarse.scale,
                scale: if shape { cfg.lr_scale } else { 0.0 },
                deform: if cfg.deform && shape {
                    cfg.lr_deform
                } else {
                    0.0
                },
            };
            // With an upright axis, only the turn about it: the left
            // increment `exp(δ)` then keeps `R y` on the axis.
            adam.step(&mut params, &grad, &lr, target.upright_axis.as_ref());
            taken = step + 1;
            if step >= cfg.patience {
                let before = losses[step - cfg.patience];
                if before - total < cfg.plateau * before.abs() {
                    break;
                }
            }
        }
        let (last, _) = problem.evaluate(&params, &pairs, &visible, false)?;
        losses.push(last.total(&cfg.weights));
        let (pose, deformed, axis_scale) = problem.result(&params)?;
        let extents = deformed.extents();
        Ok(Refinement {
            pose,
            axis_scale,
            mesh: deformed,
            extents,
            losses,
            terms: (first.unwrap_or(last), last),
            steps: taken,
        })
    }
}
