//! The refinement stage behind one trait: [`PoseRefiner`] takes a coarse
//! pose, the target's observations and the reference, and returns the
//! refined pose and shape with diagnostics ([`Refinement`]).
//!
//! * [`Refiner`] — the paper's 3.3: Adam on pose, per-axis scale and
//!   per-vertex deformation (the default);
//! * [`ScaledIcp`] — the classical baseline: nearest-point matching and
//!   Umeyama, pose and uniform scale only.

use nalgebra::Vector3;
use universal6d_core::{Mesh, Sim3};

use crate::{AlignFeatures, LossTerms, RefineError, RefineTarget, Refinement, Refiner};

/// A refinement of a coarse pose.
///
/// The contract (the generic property suite in `tests/refiners.rs` checks
/// it): deterministic for the same inputs on any number of threads; its own
/// loss (`Refinement::losses`, first before, last after) does not increase;
/// on clean data a pose that is already right stays put; typed errors
/// ([`RefineError::NoTarget`]) when the target has too few points.
pub trait PoseRefiner: Send + Sync {
    /// A short name for reports, e.g. `adam`.
    fn name(&self) -> &str;

    /// Refines `coarse` (object to camera) of `mesh` (NOCS frame) against
    /// `target`; `features` are the alignment loss' 3D features, for the
    /// refiners that use them.
    ///
    /// # Errors
    /// [`RefineError`]s of the implementation.
    fn refine_pose(
        &self,
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        features: Option<&AlignFeatures>,
    ) -> Result<Refinement, RefineError>;
}

impl PoseRefiner for Refiner {
    fn name(&self) -> &str {
        "adam"
    }

    fn refine_pose(
        &self,
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        features: Option<&AlignFeatures>,
    ) -> Result<Refinement, RefineError> {
        self.refine(mesh, coarse, target, features)
    }
}

/// Scaled ICP ([`crate::icp_refine`]) behind [`PoseRefiner`]: the mesh is
/// not deformed, `losses` is the trimmed mean nearest-point distance
/// (metres) at each round and after the last.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct ScaledIcp {
    /// Rounds (the baseline: 20).
    pub iterations: usize,
}

impl Default for ScaledIcp {
    fn default() -> Self {
        Self { iterations: 20 }
    }
}

impl ScaledIcp {
    /// With `iterations` rounds.
    pub const fn new(iterations: usize) -> Self {
        Self { iterations }
    }
}

impl PoseRefiner for ScaledIcp {
    fn name(&self) -> &str {
        "icp"
    }

    fn refine_pose(
        &self,
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        _features: Option<&AlignFeatures>,
    ) -> Result<Refinement, RefineError> {
        let (pose, losses) = crate::icp::icp_trace(mesh, coarse, target, self.iterations)?;
        Ok(Refinement {
            pose,
            axis_scale: Vector3::repeat(1.0),
            mesh: mesh.clone(),
            extents: mesh.extents(),
            steps: losses.len().saturating_sub(1),
            losses,
            terms: (LossTerms::default(), LossTerms::default()),
        })
    }
}
