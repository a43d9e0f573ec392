//! The trivial baseline every table starts with: what a guess that knows
//! only the category and the depth gets, so a reader sees what the method
//! adds over the prior.
//!
//! * up axis: the normal of the supporting plane, fitted with RANSAC to the
//!   depth points in a ring around the mask (4 to 20 pixels out), oriented
//!   towards the camera; the camera's up (`-y`) when no plane is found;
//! * azimuth: the object's `+z` faces the camera;
//! * centre: the centroid of the masked depth points, moved back along the
//!   viewing ray by a quarter of the category's mean box diagonal;
//! * size: the category's mean size ([`mean_size`]).

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use universal6d_core::{Category, Mask, RgbdFrame, Sim3};
use universal6d_registration::support_plane;

use crate::{EvalError, ObjectPose};

/// Typical metric box extents (x, y, z in the NOCS frame, metres) of a
/// category: round numbers at the scale of REAL275's instances, which are
/// also the centres of the synthetic generator's size distributions.
/// `None` for categories outside NOCS.
pub fn mean_size(category: &Category) -> Option<Vector3<f64>> {
    Some(match category {
        Category::Bottle => Vector3::new(0.085, 0.22, 0.085),
        Category::Bowl => Vector3::new(0.17, 0.055, 0.17),
        Category::Camera => Vector3::new(0.125, 0.10, 0.14),
        Category::Can => Vector3::new(0.073, 0.13, 0.073),
        Category::Laptop => Vector3::new(0.30, 0.20, 0.31),
        Category::Mug => Vector3::new(0.115, 0.10, 0.085),
        Category::Other(_) => return None,
    })
}

/// The baseline's guess for the object under `mask` (see the module docs).
///
/// # Errors
/// [`EvalError::Baseline`] for a category without a mean size or a mask
/// without valid depth; core errors for a mask of the wrong size.
pub fn trivial_baseline(
    frame: &RgbdFrame,
    mask: &Mask,
    category: &Category,
) -> Result<ObjectPose, EvalError> {
    let size = mean_size(category)
        .ok_or_else(|| EvalError::Baseline(format!("no mean size for category {category}")))?;
    baseline_of_size(frame, mask, category, size)
}

/// The baseline's guess for an object whose metric box is known (`size`,
/// metres; a CAD model's): the same up, facing and centre, that box.
///
/// # Errors
/// [`EvalError::Baseline`] for a mask without valid depth or a box
/// without extent; core errors for a mask of the wrong size.
pub fn baseline_of_size(
    frame: &RgbdFrame,
    mask: &Mask,
    category: &Category,
    size: Vector3<f64>,
) -> Result<ObjectPose, EvalError> {
    if !(size.iter().all(|v| v.is_finite()) && size.norm() > 0.0) {
        return Err(EvalError::Baseline(format!(
            "the box {size:?} has no extent"
        )));
    }
    let pts = frame.masked_points(mask)?;
    if pts.is_empty() {
        return Err(EvalError::Baseline("no valid depth under the mask".into()));
    }
    let centroid = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    let plane = support_plane(frame, mask)?.map(|s| s.plane);
    let to_camera = -centroid;
    let up = match plane {
        Some(p) if p.normal.dot(&to_camera) < 0.0 => -p.normal,
        Some(p) => p.normal,
        None => -Vector3::y(),
    };
    // +z towards the camera, projected onto the plane orthogonal to up.
    let facing = to_camera - up * up.dot(&to_camera);
    let z = facing
        .try_normalize(1e-9)
        .unwrap_or_else(|| up.cross(&Vector3::x()).normalize());
    let x = up.cross(&z);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, up, z]));
    let diagonal = size.norm();
    let ray = centroid.normalize();
    let centre = Point3::from(centroid + ray * diagonal / 4.0);
    let pose = Sim3::new(rotation, centre.coords, diagonal)?;
    Ok(ObjectPose::new(category.clone(), pose, size / diagonal))
}

#[cfg(test)]
mod tests {
    use super::*;
    use universal6d_core::{DepthImage, Intrinsics, RgbImage};

    #[test]
    fn baseline_on_a_flat_table_stands_the_object_up_and_faces_the_camera() {
        // A table seen head-on (the plane z = 1 m, so its normal is the
        // viewing axis) and an object patch at 0.9 m in the image centre.
        let k = Intrinsics::new(100.0, 100.0, 32.0, 32.0, 64, 64).unwrap();
        let mask = Mask::from_fn(64, 64, |u, v| {
            (28..36).contains(&u) && (28..36).contains(&v)
        });
        let depth = DepthImage::from_fn(64, 64, |u, v| {
            if mask.get(u, v).copied().unwrap_or(false) {
                0.9
            } else {
                1.0
            }
        });
        let frame = RgbdFrame::new(RgbImage::filled(64, 64, [0; 3]), depth, k).unwrap();
        let est = trivial_baseline(&frame, &mask, &Category::Can).unwrap();
        // Up = the table normal towards the camera = -z camera.
        let y = est.pose.rotation * Vector3::y();
        assert!((y - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6, "{y}");
        // Centre: the patch centroid pushed back by a quarter diagonal.
        let d = mean_size(&Category::Can).unwrap().norm();
        assert!((est.pose.translation.z - (0.9 + d / 4.0)).abs() < 1e-3);
        assert!((est.pose.scale - d).abs() < 1e-12);
        assert!((est.extents.norm() - 1.0).abs() < 1e-12);
        assert!(trivial_baseline(&frame, &mask, &Category::Other("x".into())).is_err());
        let empty = Mask::filled(64, 64, false);
        assert!(trivial_baseline(&frame, &empty, &Category::Can).is_err());
    }
}
