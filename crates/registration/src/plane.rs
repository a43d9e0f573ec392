//! A plane model for the generic RANSAC driver: the supporting-plane fit of
//! the trivial baseline (the table under an object).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

use crate::{Estimator, Msac, RansacConfig, RansacResult, Result, UniformSampler, ransac};

/// A plane `normal · p + offset = 0` with a unit normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// Signed offset.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` to the plane (positive on the normal's side).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.offset
    }
}

/// Plane hypotheses from 3 points, least-squares refit by PCA (the normal is
/// the covariance's smallest eigenvector).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlaneEstimator;

impl Estimator for PlaneEstimator {
    type Datum = Point3<f64>;
    type Model = Plane;
    const SAMPLE_SIZE: usize = 3;

    fn fit(&self, data: &[Point3<f64>], sample: &[usize]) -> Option<Plane> {
        if sample.len() > 3 {
            return self.refit(data, sample);
        }
        let (a, b, c) = (data[sample[0]], data[sample[1]], data[sample[2]]);
        let n = (b - a).cross(&(c - a));
        let scale = (b - a).norm() * (c - a).norm();
        if scale.is_nan() || scale <= 0.0 || n.norm() < 1e-9 * scale {
            return None;
        }
        let normal = n.normalize();
        Some(Plane {
            normal,
            offset: -normal.dot(&a.coords),
        })
    }

    fn residual(&self, model: &Plane, datum: &Point3<f64>) -> f64 {
        model.signed_distance(datum).abs()
    }

    fn refit(&self, data: &[Point3<f64>], inliers: &[usize]) -> Option<Plane> {
        let n = inliers.len() as f64;
        let mean = inliers
            .iter()
            .map(|&i| data[i].coords)
            .sum::<Vector3<f64>>()
            / n;
        let cov = inliers.iter().fold(Matrix3::zeros(), |acc, &i| {
            let d = data[i].coords - mean;
            acc + d * d.transpose()
        });
        let eig = SymmetricEigen::new(cov);
        let k = eig.eigenvalues.imin();
        let normal = eig.eigenvectors.column(k).into_owned();
        let normal = normal.try_normalize(1e-12)?;
        Some(Plane {
            normal,
            offset: -normal.dot(&mean),
        })
    }

    fn extent(&self, data: &[Point3<f64>]) -> f64 {
        universal6d_core::Aabb::from_points(data).map_or(0.0, |b| b.diagonal())
    }
}

/// Fits a plane to `points` with RANSAC ([`crate::Msac`] scoring, the
/// truncated quadratic) and a final PCA refit on the inliers. (Inlier
/// counting, used before, kept whichever 3-point sample first covered a
/// noisy table ring, several degrees off: the least-squares refit counts
/// no more inliers, so it never won.)
///
/// # Errors
/// An invalid configuration. Too few points give a result without a model.
///
/// ```
/// use nalgebra::Point3;
/// use universal6d_registration::{fit_plane, RansacConfig, Threshold};
///
/// let mut pts: Vec<Point3<f64>> = (0..100)
///     .map(|i| Point3::new(f64::from(i % 10), 2.0, f64::from(i / 10)))
///     .collect();
/// pts.push(Point3::new(0.0, 9.0, 0.0)); // an outlier
/// let mut cfg = RansacConfig::default();
/// cfg.threshold = Threshold::Absolute(0.01);
/// let r = fit_plane(&pts, &cfg).unwrap();
/// let plane = r.model.unwrap();
/// assert!(plane.normal.y.abs() > 0.999 && r.inliers.len() == 100);
/// ```
pub fn fit_plane(points: &[Point3<f64>], config: &RansacConfig) -> Result<RansacResult<Plane>> {
    let mut sampler = UniformSampler::new(config.seed);
    ransac(&PlaneEstimator, &Msac, &mut sampler, points, config)
}

/// The plane an object stands on, fitted around its mask.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct SupportPlane {
    /// The plane, its normal oriented towards the camera (the "up" of a
    /// table seen from above).
    pub plane: Plane,
    /// Share of the ring's depth points within the threshold of the plane.
    pub inlier_share: f64,
    /// Depth points in the ring.
    pub support: usize,
}

/// [`support_plane`]'s inlier threshold, metres: a depth point this near
/// the fitted plane lies on it (the table, not the object on it).
pub const SUPPORT_PLANE_TOLERANCE_M: f64 = 0.01;

/// Fits the supporting plane of the object under `mask`: RANSAC
/// ([`SUPPORT_PLANE_TOLERANCE_M`], 1 cm) on
/// the depth points in a ring 4 to 20 pixels around the mask, with the
/// normal turned towards the camera. `None` with fewer than 50 ring points
/// or no plane. The trivial baseline's "up" and the estimator's gravity
/// alignment both come from here.
///
/// An object rises from its support: a plane with more of the object's
/// own depth points behind it (on the side away from the camera) than
/// above it, each by more than the tolerance, is not under the object. It
/// is the face of something in front, such as a larger object that hides
/// part of the ring. Such a plane is set aside with its inliers and the
/// rest of the ring fitted again, up to [`SUPPORT_PLANE_FITS`] planes in
/// all; `None` when none of them is under the object.
/// [`SupportPlane::inlier_share`] is always a share of the whole ring. (On
/// generated scenes, seeds 0–99, 8 of 369 objects had such a plane first,
/// 20–90° off the table, each a can, bottle or mug beside a larger object:
/// none of their points stood above it, and 49–100 % lay behind it. Over
/// its true table no object had a point behind it, and at least 48 % of
/// every object's points stood above it.)
///
/// # Errors
/// [`universal6d_core::CoreError::SizeMismatch`] for a mask of another size
/// than the frame.
pub fn support_plane(
    frame: &universal6d_core::RgbdFrame,
    mask: &universal6d_core::Mask,
) -> std::result::Result<Option<SupportPlane>, universal6d_core::CoreError> {
    let ring = mask.grown(20);
    let inner = mask.grown(4);
    let ring = universal6d_core::Mask::from_fn(ring.width(), ring.height(), |u, v| {
        ring.get(u, v).copied().unwrap_or(false) && !inner.get(u, v).copied().unwrap_or(true)
    });
    let support = frame.masked_points(&ring)?;
    if support.len() < 50 {
        return Ok(None);
    }
    let cfg = RansacConfig {
        threshold: crate::Threshold::Absolute(SUPPORT_PLANE_TOLERANCE_M),
        ..RansacConfig::default()
    };
    let object = frame.masked_points(mask)?;
    let ring_points = support.len();
    let mut left = support;
    for _ in 0..SUPPORT_PLANE_FITS {
        if left.len() < 50 {
            break;
        }
        let Ok(r) = fit_plane(&left, &cfg) else {
            return Ok(None);
        };
        let Some(p) = r.model else {
            break;
        };
        // Towards the camera: the camera (origin) is on the positive side.
        let plane = if p.offset < 0.0 {
            Plane {
                normal: -p.normal,
                offset: -p.offset,
            }
        } else {
            p
        };
        if object_above(&plane, &object) {
            return Ok(Some(SupportPlane {
                plane,
                inlier_share: r.inliers.len() as f64 / ring_points as f64,
                support: ring_points,
            }));
        }
        let mut inlier = vec![false; left.len()];
        for &i in &r.inliers {
            inlier[i] = true;
        }
        left = left
            .iter()
            .zip(&inlier)
            .filter_map(|(q, &on)| (!on).then_some(*q))
            .collect();
    }
    Ok(None)
}

/// Planes [`support_plane`] fits at most, one after another, before it
/// gives up on finding one under the object: the ring's dominant plane and
/// two more. A ring seldom holds more than the table and one or two faces of
/// the objects beside the target.
pub const SUPPORT_PLANE_FITS: usize = 3;

/// Whether `object` rises from `plane` rather than lying behind it: at
/// least as many of its points stand more than the tolerance above the
/// plane (on the camera's side) as lie more than the tolerance behind it.
/// Points on the plane (the object's foot, table pixels inside a loose
/// mask, a flat object) count for neither, so a sheet on a table still has
/// the table as its support, and so does an object without depth points.
fn object_above(plane: &Plane, object: &[Point3<f64>]) -> bool {
    let (mut above, mut behind) = (0usize, 0usize);
    for q in object {
        let h = plane.signed_distance(q);
        if h > SUPPORT_PLANE_TOLERANCE_M {
            above += 1;
        } else if h < -SUPPORT_PLANE_TOLERANCE_M {
            behind += 1;
        }
    }
    above >= behind
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Threshold;
    use rand::{Rng, SeedableRng};

    /// A table seen by a noisy sensor: every point lies within the
    /// threshold of the plane, so any 3-point sample counts them all. The
    /// fit must still be the least-squares plane, not the first sample.
    #[test]
    fn a_noisy_plane_inside_the_threshold_is_fitted_by_least_squares() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let normal = Vector3::new(0.1, 1.0, 0.4).normalize();
        let (u, v) = (
            normal.cross(&Vector3::x()).normalize(),
            normal.cross(&Vector3::z()).normalize(),
        );
        for trial in 0..10 {
            let mut pts: Vec<Point3<f64>> = (0..2000)
                .map(|_| {
                    Point3::from(
                        u * rng.random_range(-0.05..0.05)
                            + v * rng.random_range(-0.05..0.05)
                            + normal * (0.6 + rng.random_range(-0.002..0.002)),
                    )
                })
                .collect();
            // 1 % of the ring on something standing 1.5 cm proud.
            for p in pts.iter_mut().take(20) {
                *p += normal * 0.015;
            }
            let cfg = RansacConfig {
                threshold: Threshold::Absolute(0.01),
                seed: trial,
                ..RansacConfig::default()
            };
            let plane = fit_plane(&pts, &cfg).unwrap().model.unwrap();
            let err = plane.normal.dot(&normal).abs().min(1.0).acos().to_degrees();
            assert!(err < 0.3, "trial {trial}: {err} deg");
        }
    }

    /// A camera looking straight down on a table 1.2 m away, at an object
    /// whose top is at 1.0 m, beside a taller box whose top (0.8 m) fills
    /// most of the ring round the object's mask. The box top is the ring's
    /// dominant plane, but the object lies behind it; the plane under the
    /// object is the table.
    #[test]
    fn a_plane_the_object_lies_behind_is_not_its_support() {
        use universal6d_core::{DepthImage, Intrinsics, Mask, RgbImage, RgbdFrame};
        let k = Intrinsics::new(100.0, 100.0, 50.0, 50.0, 100, 100).unwrap();
        let object = |u: u32, v: u32| (40..60).contains(&u) && (40..60).contains(&v);
        let frame = |box_depth: f32| {
            let depth = DepthImage::from_fn(100, 100, |u, v| {
                if object(u, v) {
                    1.0
                } else if u < 56 {
                    box_depth
                } else {
                    1.2
                }
            });
            RgbdFrame::new(RgbImage::filled(100, 100, [128; 3]), depth, k).unwrap()
        };
        let mask = Mask::from_fn(100, 100, object);
        // The ring: 4 to 20 px round the mask (60 x 60 less 28 x 28
        // pixels), of which the box holds every one left of u = 56.
        let on_box = |u: u32, v: u32| {
            let ring = (20..80).contains(&u) && (20..80).contains(&v);
            let inner = (36..64).contains(&u) && (36..64).contains(&v);
            ring && !inner && u < 56
        };
        let ring_px = 60 * 60 - 28 * 28;
        let box_px = (0..100)
            .flat_map(|v| (0..100).map(move |u| (u, v)))
            .filter(|&(u, v)| on_box(u, v))
            .count();
        assert!(box_px * 2 > ring_px, "{box_px} of {ring_px}");
        let s = support_plane(&frame(0.8), &mask).unwrap().unwrap();
        assert!(s.plane.normal.z < -0.9999, "{:?}", s.plane.normal);
        assert!((s.plane.offset - 1.2).abs() < 1e-6, "{}", s.plane.offset);
        assert_eq!(s.support, ring_px);
        let share = (ring_px - box_px) as f64 / ring_px as f64;
        assert!((s.inlier_share - share).abs() < 1e-9, "{}", s.inlier_share);
        // A box lower than the object (a step down from the table's level
        // seen from above) is below it: its top is taken as it was.
        let s = support_plane(&frame(1.1), &mask).unwrap().unwrap();
        assert!((s.plane.offset - 1.1).abs() < 1e-6, "{}", s.plane.offset);
        assert!((s.inlier_share - (1.0 - share)).abs() < 1e-9);
    }

    #[test]
    fn recovers_a_tilted_plane_among_outliers() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let normal = Vector3::new(0.2, 1.0, -0.3).normalize();
        let offset = -0.7;
        let (u, v) = (
            normal.cross(&Vector3::x()).normalize(),
            normal.cross(&Vector3::z()).normalize(),
        );
        let mut pts: Vec<Point3<f64>> = (0..300)
            .map(|_| {
                let p = u * rng.random_range(-1.0..1.0) + v * rng.random_range(-1.0..1.0)
                    - normal * offset
                    + normal * rng.random_range(-0.002..0.002);
                Point3::from(p)
            })
            .collect();
        for _ in 0..100 {
            pts.push(Point3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ));
        }
        let cfg = RansacConfig {
            threshold: Threshold::Absolute(0.005),
            ..RansacConfig::default()
        };
        let r = fit_plane(&pts, &cfg).unwrap();
        let p = r.model.unwrap();
        let sign = p.normal.dot(&normal).signum();
        assert!((p.normal * sign - normal).norm() < 0.01, "{:?}", p.normal);
        assert!((p.offset * sign - offset).abs() < 0.005, "{}", p.offset);
        assert!(r.inliers.len() >= 300 && r.inliers.len() < 320);
        // Collinear points are degenerate: no plane.
        let line: Vec<Point3<f64>> = (0..10)
            .map(|i| Point3::new(f64::from(i), 0.0, 0.0))
            .collect();
        assert!(fit_plane(&line, &cfg).unwrap().model.is_none());
    }
}
