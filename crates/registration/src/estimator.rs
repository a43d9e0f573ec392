use nalgebra::Point3;
use universal6d_core::{Aabb, Sim3};

use crate::AnisotropicSim3;
use crate::anisotropic::anisotropic_with;
use crate::ransac::Estimator;
use crate::umeyama::{Umeyama, umeyama3};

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
pub(crate) fn target_extent(data: &[Correspondence]) -> f64 {
    let pts: Vec<Point3<f64>> = data.iter().map(|c| c.dst).collect();
    Aabb::from_points(&pts).map_or(0.0, |b| b.diagonal())
}

/// RANSAC estimator for a similarity (or rigid transform) from 3 points
/// (Umeyama). The residual is the Euclidean distance `|dst − T(src)|`; the
/// refit is the weighted Umeyama fit on the inliers.
///
/// [`SimilarityEstimator::packed`] makes a centred `f32` structure-of-arrays
/// copy of the data that the scoring loop reads (about 5x faster: it
/// vectorises); inlier decisions then carry `f32` rounding (about `1e-7` of
/// the object's size), and the driver's final inliers and score are
/// recomputed exactly.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimilarityEstimator {
    /// The closed-form solver (similarity or rigid).
    pub solver: Umeyama,
    packed: Option<Packed>,
}

/// Centred structure-of-arrays `f32` copy of a correspondence set.
#[derive(Debug, Clone, PartialEq)]
struct Packed {
    /// Address of the data it was made from: it is only used for that slice.
    origin: usize,
    mu_src: nalgebra::Vector3<f64>,
    mu_dst: nalgebra::Vector3<f64>,
    src: [Vec<f32>; 3],
    dst: [Vec<f32>; 3],
}

impl SimilarityEstimator {
    /// An estimator with the given solver, scoring from the data as given.
    pub fn new(solver: Umeyama) -> Self {
        Self {
            solver,
            packed: None,
        }
    }

    /// An estimator that scores `data` from a packed copy. Used with another
    /// slice than `data`, it falls back to the exact path.
    pub fn packed(solver: Umeyama, data: &[Correspondence]) -> Self {
        let n = data.len().max(1) as f64;
        let mu_src = data
            .iter()
            .map(|c| c.src.coords)
            .sum::<nalgebra::Vector3<f64>>()
            / n;
        let mu_dst = data
            .iter()
            .map(|c| c.dst.coords)
            .sum::<nalgebra::Vector3<f64>>()
            / n;
        let col = |f: &dyn Fn(&Correspondence) -> f64| {
            data.iter().map(|c| f(c) as f32).collect::<Vec<f32>>()
        };
        let packed = Packed {
            origin: data.as_ptr() as usize,
            src: [
                col(&|c| c.src.x - mu_src.x),
                col(&|c| c.src.y - mu_src.y),
                col(&|c| c.src.z - mu_src.z),
            ],
            dst: [
                col(&|c| c.dst.x - mu_dst.x),
                col(&|c| c.dst.y - mu_dst.y),
                col(&|c| c.dst.z - mu_dst.z),
            ],
            mu_src,
            mu_dst,
        };
        Self {
            solver,
            packed: Some(packed),
        }
    }
}

impl Packed {
    fn residuals_sq(&self, model: &Sim3, start: usize, out: &mut [f64]) -> Option<()> {
        // x_d - μd ≈ A (x_s - μs) + (A μs + t - μd)
        let a = model.rotation.matrix() * model.scale;
        let t = a * self.mu_src + model.translation - self.mu_dst;
        let a: [f32; 9] = std::array::from_fn(|k| a[(k / 3, k % 3)] as f32);
        let t = [t.x as f32, t.y as f32, t.z as f32];
        let end = start.checked_add(out.len())?;
        let (sx, sy, sz) = (
            self.src[0].get(start..end)?,
            self.src[1].get(start..end)?,
            self.src[2].get(start..end)?,
        );
        let (dx, dy, dz) = (
            self.dst[0].get(start..end)?,
            self.dst[1].get(start..end)?,
            self.dst[2].get(start..end)?,
        );
        let points = sx.iter().zip(sy).zip(sz).zip(dx.iter().zip(dy).zip(dz));
        for (o, (((&x, &y), &z), ((&px, &py), &pz))) in out.iter_mut().zip(points) {
            let ex = a[0] * x + a[1] * y + a[2] * z + t[0] - px;
            let ey = a[3] * x + a[4] * y + a[5] * z + t[1] - py;
            let ez = a[6] * x + a[7] * y + a[8] * z + t[2] - pz;
            *o = f64::from(ex * ex + ey * ey + ez * ez);
        }
        Some(())
    }
}

impl Estimator for SimilarityEstimator {
    type Datum = Correspondence;
    type Model = Sim3;
    const SAMPLE_SIZE: usize = 3;

    fn fit(&self, data: &[Correspondence], sample: &[usize]) -> Option<Sim3> {
        // Minimal samples are fitted unweighted: a weight only ranks
        // evidence once there is more than the minimum.
        if let [a, b, c] = *sample {
            let (a, b, c) = (data.get(a)?, data.get(b)?, data.get(c)?);
            return umeyama3(
                [a.src, b.src, c.src],
                [a.dst, b.dst, c.dst],
                self.solver.with_scale,
            );
        }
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

    fn residuals_sq(&self, model: &Sim3, data: &[Correspondence], start: usize, out: &mut [f64]) {
        if let Some(p) = &self.packed
            && p.origin == data.as_ptr() as usize
            && p.src[0].len() == data.len()
            && p.residuals_sq(model, start, out).is_some()
        {
            return;
        }
        let a = model.rotation.matrix() * model.scale;
        let t = model.translation;
        for (o, c) in out.iter_mut().zip(data.iter().skip(start)) {
            *o = (a * c.src.coords + t - c.dst.coords).norm_squared();
        }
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
