//! Normals by neighbourhood PCA and Fast Point Feature Histograms (Rusu,
//! Blodow and Beetz, ICRA 2009), on a k-d tree ([`crate::KdTree`]).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

use crate::kdtree::KdTree;
use crate::{Features3dError, PointFeatureExtractor, PointFeatures};

/// A spatial index over a point set: the exact [`KdTree`], under the name
/// the rest of the workspace uses.
pub type PointIndex = KdTree;

/// Unit normals from the PCA of each point's `k` nearest neighbours (the
/// covariance's smallest eigenvector), oriented towards `viewpoint`.
pub fn estimate_normals(
    points: &[Point3<f64>],
    index: &PointIndex,
    k: usize,
    viewpoint: &Point3<f64>,
) -> Vec<Vector3<f64>> {
    points
        .iter()
        .map(|p| {
            let nb = index.nearest(p, k.max(3));
            let n = nb.len() as f64;
            let mean = nb.iter().map(|&i| points[i].coords).sum::<Vector3<f64>>() / n;
            let cov = nb.iter().fold(Matrix3::zeros(), |acc, &i| {
                let d = points[i].coords - mean;
                acc + d * d.transpose()
            });
            let eig = SymmetricEigen::new(cov);
            let normal = eig
                .eigenvectors
                .column(eig.eigenvalues.imin())
                .into_owned()
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::z);
            if normal.dot(&(viewpoint - p)) < 0.0 {
                -normal
            } else {
                normal
            }
        })
        .collect()
}

/// FPFH settings; radii are fractions of the point set's bounding-box
/// diagonal, so one setting serves objects of any size.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Fpfh {
    /// Neighbours for the normal estimate (when normals are not given).
    pub normal_k: usize,
    /// Feature radius over the diagonal.
    pub radius: f64,
    /// Bins per angle (the feature has `3 * bins` dimensions).
    pub bins: usize,
}

impl Default for Fpfh {
    /// 10 neighbours for normals, radius 0.15 of the diagonal, 11 bins (33 dimensions, as PCL).
    fn default() -> Self {
        Self {
            normal_k: 10,
            radius: 0.15,
            bins: 11,
        }
    }
}

/// The Darboux-frame angles `(alpha, phi, theta)` of a point pair (PCL's
/// `computePairFeatures`), each mapped to `[0, 1]`.
fn pair_features(
    p1: &Point3<f64>,
    n1: &Vector3<f64>,
    p2: &Point3<f64>,
    n2: &Vector3<f64>,
) -> Option<[f64; 3]> {
    let mut dp = p2 - p1;
    let d = dp.norm();
    if d < 1e-12 {
        return None;
    }
    let (mut a, mut b) = ((*p1, *n1), (*p2, *n2));
    // Source: the point whose normal makes the smaller angle with the line.
    if n1.dot(&dp).abs() / d < n2.dot(&dp).abs() / d {
        std::mem::swap(&mut a, &mut b);
        dp = -dp;
    }
    let u = a.1;
    let v = dp.cross(&u).try_normalize(1e-12)?;
    let w = u.cross(&v);
    let alpha = v.dot(&b.1); // in [-1, 1]
    let phi = u.dot(&dp) / d; // in [-1, 1]
    let theta = w.dot(&b.1).atan2(u.dot(&b.1)); // in [-pi, pi]
    Some([
        (alpha + 1.0) / 2.0,
        (phi + 1.0) / 2.0,
        (theta + std::f64::consts::PI) / std::f64::consts::TAU,
    ])
}

impl Fpfh {
    fn spfh(
        &self,
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        neighbours: &[Vec<usize>],
        i: usize,
    ) -> Vec<f64> {
        let b = self.bins;
        let mut h = vec![0.0; 3 * b];
        let mut count = 0.0;
        for &j in &neighbours[i] {
            if j == i {
                continue;
            }
            if let Some(f) = pair_features(&points[i], &normals[i], &points[j], &normals[j]) {
                for (k, v) in f.iter().enumerate() {
                    let bin = ((v * b as f64).floor() as usize).min(b - 1);
                    h[k * b + bin] += 1.0;
                }
                count += 1.0;
            }
        }
        if count > 0.0 {
            // Each of the three histograms sums to 100 (PCL's convention).
            h.iter_mut().for_each(|v| *v *= 100.0 / count);
        }
        h
    }
}

impl PointFeatureExtractor for Fpfh {
    fn name(&self) -> &str {
        "fpfh"
    }

    fn extract(
        &self,
        points: &[Point3<f64>],
        normals: Option<&[Vector3<f64>]>,
    ) -> Result<PointFeatures, Features3dError> {
        crate::check_points(points, normals)?;
        if self.bins == 0 || !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(Features3dError::InvalidConfig(format!(
                "FPFH needs bins > 0 and a positive radius, got {} and {}",
                self.bins, self.radius
            )));
        }
        let index = PointIndex::new(points);
        let (lo, hi) = crate::bounds(points);
        let diagonal = (hi - lo).norm();
        let radius = self.radius * diagonal.max(1e-9);
        let estimated;
        let normals = match normals {
            Some(n) => n,
            None => {
                // Without a viewpoint, orient away from the centroid.
                let c = Point3::from((lo + hi) / 2.0);
                let mut n = estimate_normals(points, &index, self.normal_k, &c);
                n.iter_mut().for_each(|v| *v = -*v);
                estimated = n;
                &estimated
            }
        };
        let neighbours: Vec<Vec<usize>> = points.iter().map(|p| index.within(p, radius)).collect();
        let spfh: Vec<Vec<f64>> = (0..points.len())
            .map(|i| self.spfh(points, normals, &neighbours, i))
            .collect();
        let dims = 3 * self.bins;
        let mut data = Vec::with_capacity(points.len() * dims);
        for i in 0..points.len() {
            let mut f = spfh[i].clone();
            let mut wsum = 0.0;
            let mut acc = vec![0.0; dims];
            for &j in &neighbours[i] {
                let d = (points[j] - points[i]).norm();
                if j == i || d < 1e-12 {
                    continue;
                }
                let w = 1.0 / d;
                wsum += w;
                acc.iter_mut().zip(&spfh[j]).for_each(|(a, s)| *a += w * s);
            }
            if wsum > 0.0 {
                f.iter_mut().zip(&acc).for_each(|(v, a)| *v += a / wsum);
            }
            data.extend(f.iter().map(|v| *v as f32));
        }
        PointFeatures::new(dims, data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(n: usize, r: f64, c: Vector3<f64>) -> Vec<Point3<f64>> {
        // Fibonacci sphere.
        (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let rad = (1.0 - y * y).sqrt();
                let th = std::f64::consts::PI * (3.0 - 5f64.sqrt()) * i as f64;
                Point3::from(c + Vector3::new(rad * th.cos(), y, rad * th.sin()) * r)
            })
            .collect()
    }

    #[test]
    fn non_finite_points_are_left_out_of_the_index() {
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(f64::NAN, 0.0, 0.0),
            Point3::new(1.0, 0.0, f64::INFINITY),
            Point3::new(2.0, 0.0, 0.0),
        ];
        let index = PointIndex::new(&pts);
        assert_eq!(index.nearest(&Point3::new(0.9, 0.0, 0.0), 4), vec![0, 3]);
        assert_eq!(index.within(&Point3::new(1.0, 0.0, 0.0), 5.0), vec![0, 3]);
    }

    #[test]
    fn normals_of_a_sphere_point_outwards_from_its_centre() {
        let pts = sphere(400, 1.0, Vector3::zeros());
        let index = PointIndex::new(&pts);
        let far = Point3::new(0.0, 0.0, 0.0);
        let n = estimate_normals(&pts, &index, 10, &far);
        // Oriented towards the centre (the viewpoint) = -radial.
        for (p, n) in pts.iter().zip(&n) {
            assert!(n.dot(&(-p.coords)) > 0.98, "{p} {n}");
        }
        assert_eq!(index.nearest(&pts[7], 1), vec![7]);
        assert!(index.within(&pts[7], 0.3).contains(&7));
    }

    #[test]
    fn fpfh_is_invariant_to_rigid_motion_and_scale_and_tells_shapes_apart() {
        let f = Fpfh::default();
        let a = sphere(300, 1.0, Vector3::zeros());
        let rot = nalgebra::Rotation3::new(Vector3::new(0.3, -0.5, 0.9));
        let b: Vec<Point3<f64>> = a
            .iter()
            .map(|p| Point3::from(rot * p.coords * 0.2 + Vector3::new(1.0, 2.0, 3.0)))
            .collect();
        let fa = f.extract(&a, None).unwrap();
        let fb = f.extract(&b, None).unwrap();
        assert_eq!(fa.dims(), 33);
        assert_eq!(fa.len(), 300);
        for i in [0, 50, 299] {
            assert!(fa.cosine(i, &fb, i) > 0.999, "point {i}");
        }
        // A plane's histograms differ from a sphere's.
        let plane: Vec<Point3<f64>> = (0..300)
            .map(|i| Point3::new(f64::from(i % 20) * 0.1, f64::from(i / 20) * 0.1, 0.0))
            .collect();
        let fp = f.extract(&plane, None).unwrap();
        assert!(fa.cosine(150, &fp, 150) < 0.9);
        // Bad input is an error, not a panic.
        assert!(f.extract(&[], None).is_err());
        assert!(f.extract(&a, Some(&[Vector3::z()])).is_err());
    }
}
