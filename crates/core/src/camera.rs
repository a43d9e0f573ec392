use nalgebra::{Matrix3, Point3};

use crate::{CoreError, Result};

/// Pinhole camera intrinsics for an image of `width x height` pixels.
///
/// `cx`, `cy` are in continuous pixel coordinates, where the centre of pixel
/// `(u, v)` is `(u + 0.5, v + 0.5)` (see the crate-level conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along `x`, in pixels.
    pub fx: f64,
    /// Focal length along `y`, in pixels.
    pub fy: f64,
    /// Principal point `x`, continuous pixel coordinates.
    pub cx: f64,
    /// Principal point `y`, continuous pixel coordinates.
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Validated constructor (principal point in continuous coordinates).
    ///
    /// # Errors
    /// [`CoreError::InvalidIntrinsics`] for a zero, negative or non-finite
    /// focal length, a non-finite principal point or a zero image size.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self> {
        let k = Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        };
        k.validate()?;
        Ok(k)
    }

    /// Constructor for calibrations in the OpenCV / NOCS convention, where the
    /// centre of pixel `(u, v)` is at integer coordinates `(u, v)`: adds the
    /// half pixel to the principal point.
    ///
    /// # Errors
    /// As [`Intrinsics::new`].
    pub fn from_pixel_center_integer(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Self> {
        Self::new(fx, fy, cx + 0.5, cy + 0.5, width, height)
    }

    /// The REAL275 camera (640x480) of the NOCS dataset.
    pub fn real275() -> Self {
        Self {
            fx: 591.0125,
            fy: 590.16775,
            cx: 322.525 + 0.5,
            cy: 244.11084 + 0.5,
            width: 640,
            height: 480,
        }
    }

    /// The CAMERA25 synthetic camera (640x480) of the NOCS dataset.
    pub fn camera25() -> Self {
        Self {
            fx: 577.5,
            fy: 577.5,
            cx: 319.5 + 0.5,
            cy: 239.5 + 0.5,
            width: 640,
            height: 480,
        }
    }

    /// Checks every field; called by the constructors.
    ///
    /// # Errors
    /// [`CoreError::InvalidIntrinsics`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let focal = |field, value: f64| {
            if value.is_finite() && value > 0.0 && value < 1e7 {
                Ok(())
            } else {
                Err(CoreError::InvalidIntrinsics {
                    field,
                    value,
                    hint: if value.is_finite() && value >= 1e7 {
                        "a focal length above 10^7 pixels is not a real camera's (is it in other units?)"
                    } else {
                        "a focal length must be a finite positive number of pixels"
                    },
                })
            }
        };
        focal("fx", self.fx)?;
        focal("fy", self.fy)?;
        for (field, value) in [("cx", self.cx), ("cy", self.cy)] {
            if !value.is_finite() || value.abs() > 1e7 {
                return Err(CoreError::InvalidIntrinsics {
                    field,
                    value,
                    hint: "the principal point must be a finite pixel coordinate within 10^7 pixels",
                });
            }
        }
        for (field, value) in [("width", self.width), ("height", self.height)] {
            if value == 0 {
                return Err(CoreError::InvalidIntrinsics {
                    field,
                    value: 0.0,
                    hint: "the image must be at least one pixel wide and high",
                });
            }
        }
        Ok(())
    }

    /// The 3x3 calibration matrix `K` (continuous-coordinate convention).
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a camera-frame point to continuous pixel coordinates; `None`
    /// when the point is not in front of the camera (`z <= 0`) or not finite.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        if p.z <= 0.0 || !p.coords.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Back-projects continuous pixel coordinates `(x, y)` at depth `z`
    /// (metres along the optical axis) to a camera-frame point.
    pub fn unproject(&self, x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new((x - self.cx) / self.fx * z, (y - self.cy) / self.fy * z, z)
    }

    /// Back-projects the centre of pixel `(u, v)` at depth `z`.
    pub fn unproject_pixel(&self, u: u32, v: u32, z: f64) -> Point3<f64> {
        self.unproject(f64::from(u) + 0.5, f64::from(v) + 0.5, z)
    }

    /// Intrinsics of the sub-window with top-left pixel `(x0, y0)` and size
    /// `width x height` (the window may extend past the image).
    ///
    /// # Errors
    /// [`CoreError::InvalidIntrinsics`] for a zero-size window.
    pub fn crop(&self, x0: i64, y0: i64, width: u32, height: u32) -> Result<Self> {
        Self::new(
            self.fx,
            self.fy,
            self.cx - x0 as f64,
            self.cy - y0 as f64,
            width,
            height,
        )
    }

    /// Intrinsics after resizing the image to `width x height` pixels
    /// (continuous coordinates scale exactly by the size ratio).
    ///
    /// # Errors
    /// [`CoreError::InvalidIntrinsics`] for a zero target size.
    pub fn resize(&self, width: u32, height: u32) -> Result<Self> {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self::new(
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            width,
            height,
        )
    }

    /// Crop then resize: the intrinsics of window `(x0, y0, w, h)` of this
    /// image resampled to `out_width x out_height`, as used to render a
    /// reference at the framing of a target crop.
    ///
    /// # Errors
    /// [`CoreError::InvalidIntrinsics`] for zero sizes.
    pub fn crop_resize(
        &self,
        x0: i64,
        y0: i64,
        w: u32,
        h: u32,
        out_width: u32,
        out_height: u32,
    ) -> Result<Self> {
        self.crop(x0, y0, w, h)?.resize(out_width, out_height)
    }

    /// Whether continuous coordinates `(x, y)` lie inside the image.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && y >= 0.0 && x < f64::from(self.width) && y < f64::from(self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rejects_bad_focal_lengths() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = Intrinsics::new(bad, 500.0, 320.0, 240.0, 640, 480).unwrap_err();
            assert!(
                matches!(e, CoreError::InvalidIntrinsics { field: "fx", .. }),
                "{e}"
            );
        }
        let e = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 0, 480).unwrap_err();
        assert!(matches!(
            e,
            CoreError::InvalidIntrinsics { field: "width", .. }
        ));
    }

    #[test]
    fn pixel_centre_convention() {
        let k =
            Intrinsics::from_pixel_center_integer(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        // In the integer convention the centre of pixel (320, 240) is on the axis.
        let p = k.unproject_pixel(320, 240, 2.0);
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12 && p.z == 2.0);
        let k2 = Intrinsics::real275();
        assert_eq!(k2.cx, 323.025);
    }

    #[test]
    fn crop_resize_maps_points_consistently() {
        let k = Intrinsics::new(600.0, 610.0, 320.0, 240.0, 640, 480).unwrap();
        let c = k.crop_resize(100, 50, 200, 200, 224, 224).unwrap();
        let p = Point3::new(0.1, -0.05, 0.8);
        let (u, v) = k.project(&p).unwrap();
        let (uc, vc) = c.project(&p).unwrap();
        assert!((uc - (u - 100.0) * 224.0 / 200.0).abs() < 1e-9);
        assert!((vc - (v - 50.0) * 224.0 / 200.0).abs() < 1e-9);
    }

    #[test]
    fn project_behind_camera_is_none() {
        let k = Intrinsics::real275();
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(k.project(&Point3::new(0.0, 0.0, 0.0)).is_none());
        assert!(k.project(&Point3::new(f64::NAN, 0.0, 1.0)).is_none());
    }

    proptest! {
        #[test]
        fn project_unproject_round_trip(
            fx in 50.0..2000.0f64, fy in 50.0..2000.0f64,
            cx in 0.0..1000.0f64, cy in 0.0..1000.0f64,
            x in -2.0..2.0f64, y in -2.0..2.0f64, z in 0.05..20.0f64,
        ) {
            let k = Intrinsics::new(fx, fy, cx, cy, 1000, 1000).unwrap();
            let p = Point3::new(x, y, z);
            let (u, v) = k.project(&p).unwrap();
            let q = k.unproject(u, v, z);
            prop_assert!((p - q).norm() < 1e-9 * (1.0 + p.coords.norm()));
        }
    }
}
