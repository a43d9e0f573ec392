use nalgebra::{Matrix3, Rotation3, Vector3};
use universal6d_core::{Intrinsics, Mesh, Sim3};

use crate::RenderError;

/// Focal length of the canonical views, as a multiple of the crop size: a
/// field of view of about 23 degrees, close to how a 0.5–1.2 m object fills
/// a crop of a 600-pixel-focal RGB-D camera.
pub const CANONICAL_FOCAL_RATIO: f64 = 2.5;

/// One planned view: where the camera is and what it sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewPlan {
    /// Object-to-camera pose.
    pub pose: Sim3,
    /// Square-crop intrinsics.
    pub intrinsics: Intrinsics,
    /// Azimuth about the object's `y` (up) axis, degrees; 0 looks at the
    /// object's `+z` face.
    pub azimuth_deg: f64,
    /// Elevation above the object's equator, degrees.
    pub elevation_deg: f64,
}

/// Object-to-camera pose of a camera at `eye` (object frame) looking at
/// `target`, with the object's `up` direction pointing up in the image
/// (OpenCV camera: `y` down). `scale` is the pose's uniform scale.
///
/// # Errors
/// [`RenderError::InvalidPose`] when `eye == target` or `up` is parallel to
/// the viewing direction.
pub fn look_at(
    eye: Vector3<f64>,
    target: Vector3<f64>,
    up: Vector3<f64>,
    scale: f64,
) -> Result<Sim3, RenderError> {
    let z = (target - eye)
        .try_normalize(1e-12)
        .ok_or_else(|| RenderError::InvalidPose("look_at: eye and target coincide".into()))?;
    let y = -(up - z * up.dot(&z));
    let y = y.try_normalize(1e-9).ok_or_else(|| {
        RenderError::InvalidPose("look_at: up is parallel to the viewing direction".into())
    })?;
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]));
    Ok(Sim3 {
        rotation: r,
        translation: -(r * eye) * scale,
        scale,
    })
}

/// The paper's initial reference views (appendix 1.1): `n` cameras around
/// the object's up (`y`) axis at `elevation_deg`, all looking at the
/// bounding-box centre, each at the distance where the bounding sphere
/// fills `fill` of a `size x size` square crop. For `n = 4` the order is
/// front (azimuth 0), back (180), and the two sides (90, 270); other `n`
/// are evenly spaced from 0.
///
/// # Errors
/// [`RenderError::InvalidOption`] for `n = 0`, `fill` outside `(0, 1]` or
/// `size = 0`; [`RenderError::Core`] for an invalid mesh.
pub fn canonical_views(
    mesh: &Mesh,
    n: usize,
    elevation_deg: f64,
    fill: f64,
    size: u32,
) -> Result<Vec<ViewPlan>, RenderError> {
    mesh.validate()?;
    if n == 0 {
        return Err(RenderError::InvalidOption {
            field: "n",
            value: 0.0,
            hint: "at least one view",
        });
    }
    if !(fill > 0.0 && fill <= 1.0) {
        return Err(RenderError::InvalidOption {
            field: "fill",
            value: fill,
            hint: "a fraction in (0, 1]",
        });
    }
    if size == 0 || !elevation_deg.is_finite() || elevation_deg.abs() >= 90.0 {
        return Err(RenderError::InvalidOption {
            field: if size == 0 { "size" } else { "elevation_deg" },
            value: if size == 0 { 0.0 } else { elevation_deg },
            hint: "a positive crop size and an elevation strictly between -90 and 90 degrees",
        });
    }
    let bbox = mesh.aabb().ok_or(RenderError::InvalidOption {
        field: "mesh",
        value: 0.0,
        hint: "a mesh with finite vertices",
    })?;
    let radius = (bbox.diagonal() / 2.0).max(1e-9);
    let centre = bbox.center().coords;
    let f = CANONICAL_FOCAL_RATIO * f64::from(size);
    let half_angle = (fill * f64::from(size) / 2.0 / f).atan();
    let distance = radius / half_angle.sin();
    let c = f64::from(size) / 2.0;
    let intrinsics = Intrinsics::new(f, f, c, c, size, size)?;
    let azimuths: Vec<f64> = if n == 4 {
        vec![0.0, 180.0, 90.0, 270.0]
    } else {
        (0..n).map(|i| 360.0 * i as f64 / n as f64).collect()
    };
    let el = elevation_deg.to_radians();
    azimuths
        .into_iter()
        .map(|az| {
            let a = az.to_radians();
            let dir = Vector3::new(a.sin() * el.cos(), el.sin(), a.cos() * el.cos());
            let pose = look_at(centre + dir * distance, centre, Vector3::y(), 1.0)?;
            Ok(ViewPlan {
                pose,
                intrinsics,
                azimuth_deg: az,
                elevation_deg,
            })
        })
        .collect()
}

/// Intrinsics of a square crop around the pixel box `(u0, v0, u1, v1)`
/// (exclusive maxima, e.g. a mask's bounding box), enlarged by `padding`
/// (0.1 = 10 % on each side) and resampled to `size x size`. Returns the
/// crop's intrinsics and its window `(x0, y0, side)` in the source image;
/// the window may extend past the image borders.
///
/// # Errors
/// [`RenderError::InvalidOption`] for an empty box, a negative padding or
/// `size = 0`.
pub fn crop_intrinsics(
    k: &Intrinsics,
    bbox: (u32, u32, u32, u32),
    padding: f64,
    size: u32,
) -> Result<(Intrinsics, (i64, i64, u32)), RenderError> {
    let (u0, v0, u1, v1) = bbox;
    if u1 <= u0 || v1 <= v0 {
        return Err(RenderError::InvalidOption {
            field: "bbox",
            value: 0.0,
            hint: "a box with u1 > u0 and v1 > v0",
        });
    }
    if !(padding.is_finite() && padding >= 0.0) || size == 0 {
        return Err(RenderError::InvalidOption {
            field: if size == 0 { "size" } else { "padding" },
            value: padding,
            hint: "padding >= 0 and size > 0",
        });
    }
    let side_f = f64::from((u1 - u0).max(v1 - v0)) * (1.0 + 2.0 * padding);
    let side = side_f.ceil().max(1.0) as u32;
    let cx = (f64::from(u0) + f64::from(u1)) / 2.0;
    let cy = (f64::from(v0) + f64::from(v1)) / 2.0;
    let x0 = (cx - f64::from(side) / 2.0).round() as i64;
    let y0 = (cy - f64::from(side) / 2.0).round() as i64;
    let crop = k.crop_resize(x0, y0, side, side, size, size)?;
    Ok((crop, (x0, y0, side)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn look_at_puts_target_on_axis_and_up_up() {
        let pose = look_at(
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::zeros(),
            Vector3::y(),
            1.0,
        )
        .unwrap();
        let c = pose.apply(&Point3::origin());
        assert!((c - Point3::new(0.0, 0.0, 2.0)).norm() < 1e-12);
        // A point above the target appears above it: smaller image y.
        let up = pose.apply(&Point3::new(0.0, 0.1, 0.0));
        assert!(up.y < 0.0);
        assert!((pose.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(look_at(Vector3::zeros(), Vector3::zeros(), Vector3::y(), 1.0).is_err());
        assert!(
            look_at(
                Vector3::new(0.0, 2.0, 0.0),
                Vector3::zeros(),
                Vector3::y(),
                1.0
            )
            .is_err()
        );
    }

    #[test]
    fn crop_window_is_square_and_padded() {
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        let (c, (x0, y0, side)) = crop_intrinsics(&k, (100, 200, 150, 220), 0.1, 224).unwrap();
        assert_eq!(side, 60);
        assert_eq!((x0, y0), (95, 180));
        assert_eq!((c.width, c.height), (224, 224));
        assert!((c.fx - 600.0 * 224.0 / 60.0).abs() < 1e-9);
        assert!(crop_intrinsics(&k, (10, 10, 10, 20), 0.1, 224).is_err());
    }
}
