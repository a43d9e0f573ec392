use nalgebra::Point3;
use universal6d_core::{Aabb, Sim3};

use crate::anisotropic::anisotropic_with;
use crate::ransac::Estimator;
use crate::umeyama::Umeyama;
use crate::AnisotropicSim3;

/// One 3D–3D correspondence: a reference (object-frame) point, the target
/// (camera-frame) point it matched, and a confidence used as its weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Source point (the reference object's coordinates).
    pub src: Point3<f64>,
    /// Target point (camera frame).
    pub dst: Point3<f64>,
    /// Non-negative weight (for example the cosine similarity of the match).
    pub weight: f64,
}

impl Correspondence {
    /// Bundles a correspondence.
    pub fn new(src: Point3<f64>, dst: Point3<f64>, weight: f64) -> Self {
        Self { src, dst, weight }
    }
}

/// Bounding-box diagonal of the target points: the yardstick of
/// [`crate::Threshold::Relative`].
fn target_extent(data: &[Correspondence]) -> f64 {
    let pts: Vec<Point3<f64>> = data.iter().map(|c| c.dst).collect();
    Aabb::from_points(&pts).map_or(0.0, |b| b.diagonal())
}

/// RANSAC estimator for a similarity (or rigid transform) from 3 points
/// (Umeyama). The residual is the Euclidean distance `|dst − T(src)|`; the
/// refit is the weighted Umeyama fit on the inliers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimilarityEstimator {
    /// The closed-form solver (similarity or rigid).
    pub solver: Umeyama,
}

impl Estimator for SimilarityEstimator {
    type Datum = Correspondence;
    type Model = Sim3;
    const SAMPLE_SIZE: usize = 3;

    fn fit(&self, data: &[Correspondence], sample: &[usize]) -> Option<Sim3> {
        // Minimal samples are fitted unweighted: a weight only ranks
        // evidence once there is more than the minimum.
        self.solver
            .fit_with(sample.len(), |i| {
                let c = data[sample[i]];
                (c.src, c.dst, 1.0)
            })
            .ok()
    }

    fn residual(&self, model: &Sim3, datum: &Correspondence) -> f64 {
        (model.apply(&datum.src) - datum.dst).norm()
    }

    fn refit(&self, data: &[Correspondence], inliers: &[usize]) -> Option<Sim3> {
        self.solver
            .fit_with(inliers.len(), |i| {
                let c = data[inliers[i]];
                (c.src, c.dst, c.weight)
            })
            .ok()
    }

    fn extent(&self, data: &[Correspondence]) -> f64 {
        target_extent(data)
    }
}

/// RANSAC estimator for the anisotropic model `R diag(s) x + t`: minimal
/// samples of 4 points, alternation for the fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AnisotropicEstimator {
    /// Alternation steps per fit.
    pub max_iters: usize,
}

impl Default for AnisotropicEstimator {
    fn default() -> Self {
        Self { max_iters: 20 }
    }
}

impl Estimator for AnisotropicEstimator {
    type Datum = Correspondence;
    type Model = AnisotropicSim3;
    const SAMPLE_SIZE: usize = 4;

    fn fit(&self, data: &[Correspondence], sample: &[usize]) -> Option<AnisotropicSim3> {
        anisotropic_with(sample.len(), self.max_iters, |i| {
            let c = data[sample[i]];
            (c.src, c.dst, 1.0)
        })
        .ok()
    }

    fn residual(&self, model: &AnisotropicSim3, datum: &Correspondence) -> f64 {
        (model.apply(&datum.src) - datum.dst).norm()
    }

    fn refit(&self, data: &[Correspondence], inliers: &[usize]) -> Option<AnisotropicSim3> {
        anisotropic_with(inliers.len(), self.max_iters, |i| {
            let c = data[inliers[i]];
            (c.src, c.dst, c.weight)
        })
        .ok()
    }

    fn extent(&self, data: &[Correspondence]) -> f64 {
        target_extent(data)
    }
}
