use nalgebra::{Point3, Vector3};

use crate::{Aabb, CoreError, Result};

/// A point cloud with optional per-point normals and colours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Points.
    pub points: Vec<Point3<f64>>,
    /// Unit normals, one per point, when known.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Linear RGB colours in `[0, 1]`, one per point, when known.
    pub colors: Option<Vec<[f32; 3]>>,
}

impl PointCloud {
    /// A cloud of bare points.
    pub fn new(points: Vec<Point3<f64>>) -> Self {
        Self {
            points,
            normals: None,
            colors: None,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks attribute lengths and finiteness.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] for attribute arrays of the wrong length
    /// or a non-finite point (the message names its index).
    pub fn validate(&self) -> Result<()> {
        let n = self.points.len();
        let check = |what: &str, len: Option<usize>| match len {
            Some(l) if l != n => Err(CoreError::SizeMismatch {
                what: format!("point cloud {what}"),
                found: format!("{l} entries"),
                expected: format!("{n} (one per point)"),
            }),
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("colors", self.colors.as_ref().map(Vec::len))?;
        if let Some(i) = self
            .points
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(CoreError::SizeMismatch {
                what: "point cloud points".into(),
                found: format!("a non-finite point at index {i}"),
                expected: "finite coordinates".into(),
            });
        }
        Ok(())
    }

    /// Mean of the points, `None` when empty.
    pub fn centroid(&self) -> Option<Point3<f64>> {
        if self.points.is_empty() {
            return None;
        }
        let sum: Vector3<f64> = self.points.iter().map(|p| p.coords).sum();
        Some(Point3::from(sum / self.points.len() as f64))
    }

    /// Tight bounding box.
    pub fn aabb(&self) -> Option<Aabb> {
        Aabb::from_points(&self.points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_and_validation() {
        let mut pc = PointCloud::new(vec![Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 4.0, 6.0)]);
        assert_eq!(pc.centroid(), Some(Point3::new(1.0, 2.0, 3.0)));
        pc.validate().unwrap();
        pc.colors = Some(vec![[0.0; 3]]);
        assert!(matches!(pc.validate(), Err(CoreError::SizeMismatch { .. })));
        assert_eq!(PointCloud::default().centroid(), None);
    }
}
