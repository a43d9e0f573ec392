use nalgebra::{Point3, Vector3};

/// Axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Point3<f64>,
    /// Maximum corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The tight box of a set of points; `None` when there are none or any is
    /// not finite.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Point3<f64>>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = *it.next()?;
        let mut b = Aabb {
            min: first,
            max: first,
        };
        for p in it {
            b.min = b.min.inf(p);
            b.max = b.max.sup(p);
        }
        let finite = b.min.iter().chain(b.max.iter()).all(|v| v.is_finite());
        finite.then_some(b)
    }

    /// A box centred at the origin with the given full extents (the NOCS
    /// object-frame box).
    pub fn centered(extents: Vector3<f64>) -> Self {
        Aabb {
            min: Point3::from(-extents / 2.0),
            max: Point3::from(extents / 2.0),
        }
    }

    /// Side lengths.
    pub fn extents(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// Centre point.
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }

    /// Length of the diagonal.
    pub fn diagonal(&self) -> f64 {
        self.extents().norm()
    }

    /// Volume (zero for a degenerate box).
    pub fn volume(&self) -> f64 {
        let e = self.extents();
        e.x.max(0.0) * e.y.max(0.0) * e.z.max(0.0)
    }

    /// The 8 corners, `x` varying fastest.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let (a, b) = (self.min, self.max);
        std::array::from_fn(|i| {
            Point3::new(
                if i & 1 == 0 { a.x } else { b.x },
                if i & 2 == 0 { a.y } else { b.y },
                if i & 4 == 0 { a.z } else { b.z },
            )
        })
    }

    /// Intersection box, `None` when the boxes do not overlap.
    pub fn intersection(&self, other: &Aabb) -> Option<Aabb> {
        let b = Aabb {
            min: self.min.sup(&other.min),
            max: self.max.inf(&other.max),
        };
        (b.min.x < b.max.x && b.min.y < b.max.y && b.min.z < b.max.z).then_some(b)
    }

    /// 3D intersection over union of two axis-aligned boxes.
    pub fn iou(&self, other: &Aabb) -> f64 {
        let inter = self.intersection(other).map_or(0.0, |b| b.volume());
        let union = self.volume() + other.volume() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_helpers() {
        let b = Aabb::centered(Vector3::new(2.0, 4.0, 6.0));
        assert_eq!(b.volume(), 48.0);
        assert_eq!(b.corners()[7], Point3::new(1.0, 2.0, 3.0));
        assert_eq!(b.corners()[0], Point3::new(-1.0, -2.0, -3.0));
        let shifted = Aabb {
            min: b.min + Vector3::new(1.0, 0.0, 0.0),
            max: b.max + Vector3::new(1.0, 0.0, 0.0),
        };
        // overlap 1 x 4 x 6 = 24, union 48 + 48 - 24 = 72
        assert!((b.iou(&shifted) - 24.0 / 72.0).abs() < 1e-12);
        assert_eq!(Aabb::from_points(&b.corners()), Some(b));
        assert!(Aabb::from_points(&[Point3::new(f64::NAN, 0.0, 0.0)]).is_none());
    }
}
