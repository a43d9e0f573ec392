//! 2D universal features lifted onto 3D points (not in the paper).

use nalgebra::Point3;
use universal6d_core::{DepthImage, Intrinsics};
use universal6d_features2d::FeatureMap;

use crate::{Features3dError, PointFeatures};

/// The feature of the map's cell under each point's projection through
/// `intrinsics` (the camera of the image the map was computed from; the
/// points in that camera's frame). With `depth` (the same camera's depth, a
/// rendering's or a sensor's), points more than `tolerance` metres behind
/// the surface there are occluded and get a zero feature, as do points
/// outside the map; zero features never pass a cosine threshold.
///
/// Target points lift through the target crop's map (their own depth makes
/// them visible by construction); reference vertices lift through a
/// rendering at the coarse pose and its depth.
///
/// # Errors
/// [`Features3dError::InvalidInput`] for no points.
pub fn lift_2d(
    map: &FeatureMap,
    intrinsics: &Intrinsics,
    points: &[Point3<f64>],
    depth: Option<&DepthImage>,
    tolerance: f64,
) -> Result<PointFeatures, Features3dError> {
    crate::check_points(points, None)?;
    let c = map.channels();
    let crop = map.crop();
    let (sx, sy) = map.stride();
    let mut data = vec![0f32; points.len() * c];
    for (i, p) in points.iter().enumerate() {
        let Some((x, y)) = intrinsics.project(p) else {
            continue;
        };
        if let Some(d) = depth {
            let (u, v) = (x.floor(), y.floor());
            if u < 0.0 || v < 0.0 {
                continue;
            }
            match d.get(u as u32, v as u32) {
                Some(z) if DepthImage::is_valid_depth(*z) && p.z <= f64::from(*z) + tolerance => {}
                _ => continue,
            }
        }
        let gx = ((x - crop.x0 as f64) / sx).floor();
        let gy = ((y - crop.y0 as f64) / sy).floor();
        if gx < 0.0 || gy < 0.0 {
            continue;
        }
        if let Some(f) = map.feature(gx as usize, gy as usize) {
            data[i * c..(i + 1) * c].copy_from_slice(f);
        }
    }
    PointFeatures::new(c, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use universal6d_features2d::CropRect;

    #[test]
    fn points_take_the_feature_of_their_cell_unless_occluded() {
        // A 2x2 map over a 20x20 crop at (10, 10), features = cell index.
        let map = FeatureMap::new(
            2,
            2,
            1,
            vec![0.0, 1.0, 2.0, 3.0],
            CropRect::square(10, 10, 20),
            28,
        )
        .unwrap();
        let k = Intrinsics::new(100.0, 100.0, 0.0, 0.0, 64, 64).unwrap();
        // Pixel (x, y) = (100 X / Z, 100 Y / Z) at Z = 1.
        let pts = [
            Point3::new(0.12, 0.12, 1.0), // (12, 12): cell (0, 0)
            Point3::new(0.25, 0.12, 1.0), // (25, 12): cell (1, 0)
            Point3::new(0.25, 0.25, 1.0), // (25, 25): cell (1, 1)
            Point3::new(0.05, 0.05, 1.0), // (5, 5): outside the crop
        ];
        let f = lift_2d(&map, &k, &pts, None, 0.01).unwrap();
        assert_eq!(f.as_slice(), &[0.0, 1.0, 3.0, 0.0]);
        // A surface at 0.5 m hides the points at 1 m.
        let depth = DepthImage::filled(64, 64, 0.5);
        let f = lift_2d(&map, &k, &pts, Some(&depth), 0.01).unwrap();
        assert!(f.as_slice().iter().all(|v| *v == 0.0));
        assert!(lift_2d(&map, &k, &[], None, 0.01).is_err());
    }
}
