//! Seeded synthetic correspondence sets for tests, benchmarks and peer
//! comparisons: a random similarity, source points in a cube, a fraction of
//! the targets replaced by uniform outliers in the target's bounding box.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::Sim3;

use crate::Correspondence;

/// A standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A generated problem: the true transform, the correspondences (outliers
/// first), and the target extent (bounding-box diagonal of the inliers).
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The transform that maps inlier sources to their targets.
    pub truth: Sim3,
    /// Correspondences; the first `outliers` are outliers.
    pub correspondences: Vec<Correspondence>,
    /// Number of outliers.
    pub outliers: usize,
    /// Bounding-box diagonal of the clean target points.
    pub extent: f64,
}

/// `n` correspondences under a random similarity (rotation uniform in angle
/// up to π, scale 0.05–0.4, object 0.5–1.5 m in front of the camera), a
/// fraction `outlier_ratio` replaced by uniform points in the target box,
/// the rest with isotropic Gaussian noise of `noise` times the extent.
pub fn scenario(seed: u64, n: usize, outlier_ratio: f64, noise: f64) -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let axis = Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng));
    let angle = rng.random_range(0.0..std::f64::consts::PI);
    let rotation = Rotation3::new(axis.try_normalize(1e-12).unwrap_or_else(Vector3::z) * angle);
    let truth = Sim3 {
        rotation,
        translation: Vector3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.5..1.5),
        ),
        scale: rng.random_range(0.05..0.4),
    };
    let src: Vec<Point3<f64>> = (0..n)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
            )
        })
        .collect();
    let mut dst: Vec<Point3<f64>> = src.iter().map(|p| truth.apply(p)).collect();
    let lo = dst
        .iter()
        .fold(Point3::from(Vector3::repeat(f64::INFINITY)), |a, b| {
            a.inf(b)
        });
    let hi = dst
        .iter()
        .fold(Point3::from(Vector3::repeat(f64::NEG_INFINITY)), |a, b| {
            a.sup(b)
        });
    let extent = (hi - lo).norm();
    let outliers = ((outlier_ratio * n as f64).round() as usize).min(n);
    for (i, d) in dst.iter_mut().enumerate() {
        if i < outliers {
            let pick = |rng: &mut ChaCha8Rng, a: f64, b: f64| {
                if a < b { rng.random_range(a..b) } else { a }
            };
            *d = Point3::new(
                pick(&mut rng, lo.x, hi.x),
                pick(&mut rng, lo.y, hi.y),
                pick(&mut rng, lo.z, hi.z),
            );
        } else {
            *d += Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng))
                * noise
                * extent;
        }
    }
    Scenario {
        truth,
        correspondences: src
            .into_iter()
            .zip(dst)
            .map(|(s, d)| Correspondence::new(s, d, 1.0))
            .collect(),
        outliers,
        extent,
    }
}
