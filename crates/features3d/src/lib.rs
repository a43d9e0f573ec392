//! # universal6d-features3d — 3D universal features (paper 3.3)
//!
//! The refinement's universal alignment loss `L_g` pairs target points and
//! reference vertices whose 3D features agree (cosine > `beta_g`). The paper
//! takes them from *conv6* of a pre-trained DGCNN (1024-d, reduced to 64 by
//! PCA, appendix 1.2). No pretrained DGCNN weights can be had from the
//! package registries, so the embedded default is classical:
//!
//! * [`PointFeatureExtractor`]: the backend trait (object-safe, `Send +
//!   Sync`): points (+ optional normals) → per-point features `N x C`;
//! * [`Fpfh`]: Fast Point Feature Histograms (Rusu et al. 2009), 33-d, with
//!   normals from neighbourhood PCA ([`estimate_normals`]) and radii relative
//!   to the object's size, on an exact k-d tree ([`KdTree`], also named
//!   [`PointIndex`]);
//! * `OnnxPointNet` (feature `onnx`): any ONNX point network with input
//!   `[1, N, 3]` or `[1, 3, N]` and per-point outputs;
//! * [`lift_2d`]: features sampled from a 2D feature map at each point's
//!   projection (not in the paper; the 2D universal features on 3D points);
//! * [`reduce_jointly`]: joint PCA of two feature sets to `dims`
//!   (1024 → 64 in the paper), through `universal6d_features2d::Pca`.
//!
//! ```
//! use nalgebra::Point3;
//! use universal6d_features3d::{Fpfh, PointFeatureExtractor};
//!
//! let pts: Vec<Point3<f64>> = (0..200)
//!     .map(|i| {
//!         let t = f64::from(i) * 0.1;
//!         Point3::new(t.cos(), t.sin(), 0.01 * f64::from(i))
//!     })
//!     .collect();
//! let f = Fpfh::default().extract(&pts, None).unwrap();
//! assert_eq!((f.len(), f.dims()), (200, 33));
//! ```

mod fpfh;
mod kdtree;
mod lifted;
#[cfg(feature = "onnx")]
mod onnx_pointnet;

pub use fpfh::{Fpfh, PointIndex, estimate_normals};
pub use kdtree::KdTree;
pub use lifted::lift_2d;
#[cfg(feature = "onnx")]
pub use onnx_pointnet::{OnnxPointNet, PointLayout};

use nalgebra::{Point3, Vector3};

/// Errors of the 3D feature backends.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Features3dError {
    /// No points, non-finite points, or normals of the wrong count.
    #[error("invalid point input: {0}")]
    InvalidInput(String),
    /// Invalid settings.
    #[error("invalid 3D feature settings: {0}")]
    InvalidConfig(String),
    /// A model could not be loaded or run.
    #[error("point network: {0}")]
    Model(String),
    /// PCA failed.
    #[error(transparent)]
    Pca(#[from] universal6d_features2d::Features2dError),
}

/// Per-point features, row-major `N x dims`.
#[derive(Debug, Clone, PartialEq)]
pub struct PointFeatures {
    dims: usize,
    data: Vec<f32>,
}

impl PointFeatures {
    /// Wraps row-major data.
    ///
    /// # Errors
    /// [`Features3dError::InvalidInput`] when `data.len()` is not a multiple of `dims > 0`.
    pub fn new(dims: usize, data: Vec<f32>) -> Result<Self, Features3dError> {
        if dims == 0 || !data.len().is_multiple_of(dims) {
            return Err(Features3dError::InvalidInput(format!(
                "{} values are not rows of {dims}",
                data.len()
            )));
        }
        Ok(Self { dims, data })
    }

    /// Feature dimensions.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.data.len() / self.dims
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The features of point `i`.
    pub fn row(&self, i: usize) -> Option<&[f32]> {
        self.data.get(i * self.dims..(i + 1) * self.dims)
    }

    /// The row-major data.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Cosine similarity of point `i` here and point `j` of `other` (0 when
    /// either is zero or out of range, or the dimensions differ).
    pub fn cosine(&self, i: usize, other: &PointFeatures, j: usize) -> f32 {
        let (Some(a), Some(b)) = (self.row(i), other.row(j)) else {
            return 0.0;
        };
        if a.len() != b.len() {
            return 0.0;
        }
        let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let na: f32 = a.iter().map(|x| x * x).sum::<f32>().sqrt();
        let nb: f32 = b.iter().map(|x| x * x).sum::<f32>().sqrt();
        if na > 0.0 && nb > 0.0 {
            dot / (na * nb)
        } else {
            0.0
        }
    }
}

/// A 3D feature backend: per-point features of a point set. Object-safe
/// and `Send + Sync`, so an estimator can hold one behind an `Arc`.
pub trait PointFeatureExtractor: Send + Sync {
    /// A short name (logs, diagnostics).
    fn name(&self) -> &str;

    /// Features of `points` (object or camera frame; backends must not
    /// depend on the frame beyond what they document), with optional unit
    /// normals, one per point.
    ///
    /// # Errors
    /// [`Features3dError::InvalidInput`] for empty or non-finite points or
    /// a normal count that differs from the point count.
    fn extract(
        &self,
        points: &[Point3<f64>],
        normals: Option<&[Vector3<f64>]>,
    ) -> Result<PointFeatures, Features3dError>;
}

pub(crate) fn check_points(
    points: &[Point3<f64>],
    normals: Option<&[Vector3<f64>]>,
) -> Result<(), Features3dError> {
    if points.is_empty() {
        return Err(Features3dError::InvalidInput("no points".into()));
    }
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(Features3dError::InvalidInput(format!(
            "points[{i}] is not finite"
        )));
    }
    if let Some(n) = normals
        && n.len() != points.len()
    {
        return Err(Features3dError::InvalidInput(format!(
            "{} normals for {} points",
            n.len(),
            points.len()
        )));
    }
    Ok(())
}

/// Per-axis minimum and maximum of `points` (infinite for none).
pub(crate) fn bounds(points: &[Point3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)),
    )
}

/// Joint PCA of two feature sets to `dims` (fitted on both, rows
/// L2-normalised), for features wider than `dims`; narrower ones are
/// returned unchanged.
///
/// # Errors
/// [`Features3dError::InvalidInput`] for differing dimensions, PCA errors.
pub fn reduce_jointly(
    a: &PointFeatures,
    b: &PointFeatures,
    dims: usize,
) -> Result<(PointFeatures, PointFeatures), Features3dError> {
    if a.dims() != b.dims() {
        return Err(Features3dError::InvalidInput(format!(
            "feature dimensions differ: {} vs {}",
            a.dims(),
            b.dims()
        )));
    }
    if a.dims() <= dims {
        return Ok((a.clone(), b.clone()));
    }
    let rows: Vec<&[f32]> = (0..a.len())
        .filter_map(|i| a.row(i))
        .chain((0..b.len()).filter_map(|i| b.row(i)))
        .collect();
    let pca = universal6d_features2d::Pca::fit(&rows, dims)?;
    Ok((
        PointFeatures::new(pca.dims(), pca.project(a.as_slice()))?,
        PointFeatures::new(pca.dims(), pca.project(b.as_slice()))?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reduction_keeps_narrow_features_and_shrinks_wide_ones() {
        let wide = |n: usize, s: f32| {
            PointFeatures::new(
                100,
                (0..n * 100)
                    .map(|i| ((i * 7 % 13) as f32 + s) * 0.1)
                    .collect(),
            )
            .unwrap()
        };
        let (a, b) = (wide(30, 0.0), wide(20, 1.0));
        let (ra, rb) = reduce_jointly(&a, &b, 8).unwrap();
        assert_eq!((ra.dims(), ra.len(), rb.len()), (8, 30, 20));
        let norm: f32 = ra.row(3).unwrap().iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-4);
        let narrow = PointFeatures::new(4, vec![1.0; 8]).unwrap();
        assert_eq!(reduce_jointly(&narrow, &narrow, 64).unwrap().0, narrow);
        assert!(PointFeatures::new(3, vec![0.0; 4]).is_err());
        assert!(reduce_jointly(&a, &narrow, 8).is_err());
    }
}
