//! A camera rolled about its optical axis: an exact per-pixel remap of the
//! rays, used to perturb frames the way a robot's camera rolls and to
//! turn a target upright before feature extraction.
//!
//! Rolling the camera by `θ` about its `z` axis maps camera points
//! `x' = R_z(θ) x`. Depth (the `z` coordinate) is unchanged by such a
//! rotation, so every output pixel takes the colour, depth and mask of the
//! source pixel its ray came from (nearest pixel). The output canvas holds
//! the whole rotated image (its size swaps for 90° and 270°), keeps the
//! focal lengths and puts the principal point where the rotated one lands.

use nalgebra::{Rotation3, Vector3};

use crate::{Image, Intrinsics, Mask, Result, RgbdFrame, Sim3};

/// A frame seen by the same camera rolled by [`Rolled::degrees`].
#[derive(Debug, Clone)]
pub struct Rolled {
    /// The rolled frame.
    pub frame: RgbdFrame,
    /// Roll angle, degrees (positive turns the camera's `x` axis towards its `y` axis).
    pub degrees: f64,
    /// Source pixel index of each output pixel (`u32::MAX` outside the source image).
    map: Vec<u32>,
    /// Output width and height.
    size: (u32, u32),
}

/// The rotation `R_z(θ)` of a camera roll of `degrees`.
pub fn roll_rotation(degrees: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), degrees.to_radians())
}

impl Rolled {
    /// The camera roll as a rotation of camera coordinates (`x' = R x`).
    pub fn rotation(&self) -> Rotation3<f64> {
        roll_rotation(self.degrees)
    }

    /// A pose of the source camera expressed in the rolled camera.
    pub fn pose_to_rolled(&self, pose: &Sim3) -> Sim3 {
        Sim3::rigid(self.rotation(), Vector3::zeros()).compose(pose)
    }

    /// A pose of the rolled camera expressed in the source camera.
    pub fn pose_from_rolled(&self, pose: &Sim3) -> Sim3 {
        Sim3::rigid(self.rotation().inverse(), Vector3::zeros()).compose(pose)
    }

    /// Remaps any image of the source frame's size (for example a mask)
    /// into the rolled frame; pixels that come from outside are `fill`.
    pub fn remap<T: Clone>(&self, image: &Image<T>, fill: T) -> Image<T> {
        remap(&self.map, self.size, image, fill)
    }

    /// Remaps a mask of the source frame (outside pixels are `false`).
    pub fn mask(&self, mask: &Mask) -> Mask {
        self.remap(mask, false)
    }
}

/// `image` through `map` (a source index per output pixel) onto a `size` canvas.
fn remap<T: Clone>(map: &[u32], (w, h): (u32, u32), image: &Image<T>, fill: T) -> Image<T> {
    let src = image.as_slice();
    let data = map
        .iter()
        .map(|&i| src.get(i as usize).cloned().unwrap_or_else(|| fill.clone()))
        .collect();
    // The map has exactly w x h entries.
    Image::from_vec(w, h, data).unwrap_or_else(|_| Image::filled(0, 0, fill))
}

impl RgbdFrame {
    /// The frame as the same camera rolled by `degrees` about its optical
    /// axis would see it (see the module docs).
    ///
    /// ```
    /// use universal6d_core::{DepthImage, Intrinsics, RgbImage, RgbdFrame};
    /// let k = Intrinsics::new(500.0, 500.0, 32.0, 24.0, 64, 48).unwrap();
    /// let depth = DepthImage::from_fn(64, 48, |u, _| u as f32);
    /// let f = RgbdFrame::new(RgbImage::filled(64, 48, [9; 3]), depth, k).unwrap();
    /// let r = f.rolled(90.0).unwrap();
    /// assert_eq!(r.frame.color().size(), (48, 64)); // width and height swap
    /// ```
    ///
    /// # Errors
    /// [`crate::CoreError::InvalidIntrinsics`] for a non-finite angle.
    pub fn rolled(&self, degrees: f64) -> Result<Rolled> {
        self.rolled_within(degrees, None)
    }

    /// [`RgbdFrame::rolled`], remapping only the output pixels whose rays
    /// come from the source window `(u0, v0, u1, v1)` (exclusive ends);
    /// the rest of the canvas is empty (black, no depth, off every mask).
    /// Cheaper when only the surroundings of one object matter.
    ///
    /// # Errors
    /// As [`RgbdFrame::rolled`].
    pub fn rolled_around(&self, degrees: f64, window: (u32, u32, u32, u32)) -> Result<Rolled> {
        self.rolled_within(degrees, Some(window))
    }

    fn rolled_within(&self, degrees: f64, window: Option<(u32, u32, u32, u32)>) -> Result<Rolled> {
        if !degrees.is_finite() {
            return Err(crate::CoreError::InvalidIntrinsics {
                field: "roll",
                value: degrees,
                hint: "a finite roll angle in degrees",
            });
        }
        let k = self.intrinsics();
        let r = roll_rotation(degrees);
        // Normalised image-plane coordinates of the source corners, rotated.
        let corners = [
            (0.0, 0.0),
            (f64::from(k.width), 0.0),
            (0.0, f64::from(k.height)),
        ]
        .into_iter()
        .chain([(f64::from(k.width), f64::from(k.height))])
        .map(|(x, y)| {
            let p = r * Vector3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);
            (p.x, p.y)
        })
        .collect::<Vec<_>>();
        let (x0, x1) = corners
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, c| {
                (a.0.min(c.0), a.1.max(c.0))
            });
        let (y0, y1) = corners
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, c| {
                (a.0.min(c.1), a.1.max(c.1))
            });
        // Round away sub-pixel noise so an exact roll of 0 keeps the size.
        let side = |lo: f64, hi: f64, f: f64| ((hi - lo) * f - 1e-6).ceil().max(1.0) as u32;
        let (w, h) = (side(x0, x1, k.fx), side(y0, y1, k.fy));
        let out = Intrinsics::new(k.fx, k.fy, -x0 * k.fx, -y0 * k.fy, w, h)?;
        let inv = r.inverse();
        let (wu0, wv0, wu1, wv1) = window.unwrap_or((0, 0, k.width, k.height));
        // Output pixels whose rays can come from the window: the box of its
        // rotated corners, a pixel wider for rounding.
        let (mut ou0, mut ov0, mut ou1, mut ov1) = (f64::INFINITY, f64::INFINITY, 0f64, 0f64);
        for (x, y) in [(wu0, wv0), (wu1, wv0), (wu0, wv1), (wu1, wv1)] {
            let p = r * Vector3::new(
                (f64::from(x) - k.cx) / k.fx,
                (f64::from(y) - k.cy) / k.fy,
                1.0,
            );
            let (x, y) = (p.x * out.fx + out.cx, p.y * out.fy + out.cy);
            (ou0, ov0, ou1, ov1) = (ou0.min(x), ov0.min(y), ou1.max(x), ov1.max(y));
        }
        let clamp = |a: f64, hi: u32| a.clamp(0.0, f64::from(hi)) as u32;
        let (ou0, ov0) = (clamp(ou0.floor() - 1.0, w), clamp(ov0.floor() - 1.0, h));
        let (ou1, ov1) = (clamp(ou1.ceil() + 1.0, w), clamp(ov1.ceil() + 1.0, h));
        let mut map = vec![u32::MAX; w as usize * h as usize];
        for v in ov0..ov1 {
            for u in ou0..ou1 {
                let d = Vector3::new(
                    (f64::from(u) + 0.5 - out.cx) / out.fx,
                    (f64::from(v) + 0.5 - out.cy) / out.fy,
                    1.0,
                );
                let s = inv * d;
                let (x, y) = (k.fx * s.x / s.z + k.cx, k.fy * s.y / s.z + k.cy);
                if k.contains(x, y) {
                    let (su, sv) = (x.floor() as u32, y.floor() as u32);
                    if (wu0..wu1).contains(&su) && (wv0..wv1).contains(&sv) {
                        map[v as usize * w as usize + u as usize] = sv * k.width + su;
                    }
                }
            }
        }
        let frame = RgbdFrame::new(
            remap(&map, (w, h), self.color(), [0; 3]),
            remap(&map, (w, h), self.depth(), 0.0),
            out,
        )?;
        Ok(Rolled {
            frame,
            degrees,
            map,
            size: (w, h),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DepthImage, RgbImage};
    use nalgebra::Point3;
    use proptest::prelude::*;

    fn frame() -> RgbdFrame {
        let k = Intrinsics::new(100.0, 100.0, 32.0, 24.0, 64, 48).unwrap();
        let color = RgbImage::from_fn(64, 48, |u, v| [u as u8, v as u8, 7]);
        let depth = DepthImage::from_fn(64, 48, |u, v| 1.0 + (u + 64 * v) as f32 * 1e-4);
        RgbdFrame::new(color, depth, k).unwrap()
    }

    #[test]
    fn zero_roll_is_the_identity() {
        let f = frame();
        let r = f.rolled(0.0).unwrap();
        assert_eq!(r.frame.intrinsics(), f.intrinsics());
        assert_eq!(r.frame.color().as_slice(), f.color().as_slice());
        assert_eq!(r.frame.depth().as_slice(), f.depth().as_slice());
    }

    #[test]
    fn quarter_rolls_swap_the_canvas_and_move_pixels_exactly() {
        let f = frame();
        let r = f.rolled(90.0).unwrap();
        let k = r.frame.intrinsics();
        assert_eq!((k.width, k.height), (48, 64));
        // Camera x' = R_z(90) x: the source's +x axis becomes +y'.
        // Source pixel (50, 24) (right of centre) lands below the centre.
        let p = f.intrinsics().unproject_pixel(50, 24, 1.0);
        let q = roll_rotation(90.0) * p;
        let (x, y) = k.project(&q).unwrap();
        let (u, v) = (x.floor() as u32, y.floor() as u32);
        assert_eq!(r.frame.color().get(u, v), Some(&[50, 24, 7]));
        assert!(y > k.cy + 10.0, "{y}");
        // Half a turn keeps the size and maps the corner pixels onto each other.
        let h = f.rolled(180.0).unwrap();
        assert_eq!(h.frame.color().size(), (64, 48));
        assert_eq!(h.frame.color().get(0, 0), Some(&[63, 47, 7]));
    }

    #[test]
    fn poses_and_masks_follow_the_roll() {
        let f = frame();
        let r = f.rolled(33.0).unwrap();
        let pose = Sim3::new(
            Rotation3::new(Vector3::new(0.1, 0.2, 0.3)),
            Vector3::new(0.02, -0.01, 1.0),
            0.1,
        )
        .unwrap();
        let back = r.pose_from_rolled(&r.pose_to_rolled(&pose));
        assert!((back.translation - pose.translation).norm() < 1e-12);
        // The object's centre projects to the pixel whose ray the remap takes
        // from the source pixel under the centre.
        let c = pose.apply(&Point3::origin());
        let (x, y) = f.intrinsics().project(&c).unwrap();
        let mask = Mask::from_fn(64, 48, |u, v| {
            u == x.floor() as u32 && v == y.floor() as u32
        });
        let rolled = r.mask(&mask);
        let rc = r.pose_to_rolled(&pose).apply(&Point3::origin());
        let (xr, yr) = r.frame.intrinsics().project(&rc).unwrap();
        let (u0, v0, u1, v1) = rolled.bounding_box().unwrap();
        assert!(
            f64::from(u0) - 1.5 <= xr && xr <= f64::from(u1) + 1.5,
            "{xr}"
        );
        assert!(
            f64::from(v0) - 1.5 <= yr && yr <= f64::from(v1) + 1.5,
            "{yr}"
        );
    }

    #[test]
    fn rolling_around_a_window_equals_the_full_roll_there() {
        let f = frame();
        let full = f.rolled(37.0).unwrap();
        let part = f.rolled_around(37.0, (20, 10, 40, 30)).unwrap();
        assert_eq!(full.frame.intrinsics(), part.frame.intrinsics());
        let mask = Mask::from_fn(64, 48, |u, v| {
            (20..40).contains(&u) && (10..30).contains(&v)
        });
        let m = full.mask(&mask);
        assert_eq!(part.mask(&mask).as_slice(), m.as_slice());
        let mut inside = 0;
        for (u, v, &on) in m.enumerate() {
            if on {
                inside += 1;
                assert_eq!(full.frame.depth().get(u, v), part.frame.depth().get(u, v));
                assert_eq!(full.frame.color().get(u, v), part.frame.color().get(u, v));
            }
        }
        assert!(inside > 350, "{inside}");
        // Outside the window the canvas is empty.
        let empty = part
            .frame
            .depth()
            .as_slice()
            .iter()
            .filter(|d| **d == 0.0)
            .count();
        assert!(empty > part.frame.depth().as_slice().len() / 2);
    }

    proptest! {
        /// Depth is unchanged by a roll: every rolled pixel holds the depth
        /// of a source pixel within a pixel of its ray.
        #[test]
        fn rolled_depth_comes_from_the_ray(deg in -180.0..180.0f64, u in 0u32..40, v in 0u32..40) {
            let f = frame();
            let r = f.rolled(deg).unwrap();
            let k = *r.frame.intrinsics();
            prop_assume!(u < k.width && v < k.height);
            let d = *r.frame.depth().get(u, v).unwrap();
            prop_assume!(d > 0.0);
            let ray = k.unproject_pixel(u, v, 1.0);
            let src = roll_rotation(deg).inverse() * ray;
            let (x, y) = f.intrinsics().project(&src).unwrap();
            let want = *f.depth().get(x.floor() as u32, y.floor() as u32).unwrap();
            prop_assert_eq!(d, want);
        }
    }
}
