//! Perturbations of real frames: what a robot's camera sees that a dataset
//! shot upright, close and unoccluded does not.
//!
//! * [`Perturbation::Roll`]: the camera rolled about its optical axis, an
//!   exact per-pixel remap of the rays ([`RgbdFrame::rolled`]); the ground
//!   truth rotates with the camera.
//! * [`Perturbation::Scale`]: colour (box-filtered), depth and masks
//!   (nearest pixel) downsampled by the factor, intrinsics scaled to match:
//!   the object as seen from `1 / factor` times as far.
//! * [`Perturbation::Occlude`]: each mask loses the outer `fraction` of its
//!   column span, on the side towards the nearer image border (as if an
//!   object in front hid it; colour and depth are left as they are).

use std::fmt;
use std::str::FromStr;

use universal6d_core::{Image, Mask, RgbImage, RgbdFrame};

use crate::{EvalError, ObjectPose};

/// One perturbation of a frame (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Perturbation {
    /// The frame as shot.
    None,
    /// Camera roll, degrees.
    Roll(f64),
    /// Downscaling factor in `(0, 1]`.
    Scale(f64),
    /// Share of each mask's column span cut away, in `[0, 1)`.
    Occlude(f64),
}

impl fmt::Display for Perturbation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => f.write_str("as shot"),
            Self::Roll(d) => write!(f, "roll={d}"),
            Self::Scale(s) => write!(f, "scale={s}"),
            Self::Occlude(o) => write!(f, "occlude={o}"),
        }
    }
}

impl FromStr for Perturbation {
    type Err = EvalError;

    /// `none`, `roll=DEG`, `scale=FACTOR` (0 < f <= 1) or `occlude=FRACTION` (0 <= f < 1).
    fn from_str(s: &str) -> Result<Self, EvalError> {
        let bad = |why: &str| {
            EvalError::Perturbation(format!(
                "perturbation {s:?}: {why}; expected none, roll=DEG, scale=FACTOR (0 < f <= 1) or occlude=FRACTION (0 <= f < 1)"
            ))
        };
        let s = s.trim();
        if s == "none" {
            return Ok(Self::None);
        }
        let (name, value) = s.split_once('=').ok_or_else(|| bad("no '='"))?;
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| bad("the value is not a number"))?;
        if !v.is_finite() {
            return Err(bad("the value is not finite"));
        }
        match name.trim() {
            "roll" => Ok(Self::Roll(v)),
            "scale" if v > 0.0 && v <= 1.0 => Ok(Self::Scale(v)),
            "occlude" if (0.0..1.0).contains(&v) => Ok(Self::Occlude(v)),
            "scale" | "occlude" => Err(bad("the value is out of range")),
            _ => Err(bad("unknown perturbation")),
        }
    }
}

/// Parses a comma-separated list of perturbations.
///
/// ```
/// use universal6d_eval::{Perturbation, parse_perturbations};
/// let p = parse_perturbations("none,roll=90,scale=0.5,occlude=0.35").unwrap();
/// assert_eq!(p, [Perturbation::None, Perturbation::Roll(90.0), Perturbation::Scale(0.5), Perturbation::Occlude(0.35)]);
/// assert!(parse_perturbations("scale=2").is_err());
/// ```
///
/// # Errors
/// [`EvalError::Perturbation`] naming the bad item.
pub fn parse_perturbations(list: &str) -> Result<Vec<Perturbation>, EvalError> {
    list.split(',').map(str::parse).collect()
}

/// A perturbed frame and its objects' masks and ground truth.
#[derive(Debug, Clone)]
pub struct Perturbed {
    /// The frame.
    pub frame: RgbdFrame,
    /// Per object: the mask and the ground truth, in the input's order.
    pub objects: Vec<(Mask, ObjectPose)>,
}

impl Perturbation {
    /// Applies the perturbation to a frame and its objects.
    ///
    /// # Errors
    /// Core errors for masks of another size than the frame.
    pub fn apply(
        &self,
        frame: &RgbdFrame,
        objects: &[(&Mask, &ObjectPose)],
    ) -> Result<Perturbed, EvalError> {
        for (m, _) in objects {
            frame.check_mask(m)?;
        }
        let objects_as = |f: &dyn Fn(&Mask, &ObjectPose) -> (Mask, ObjectPose)| {
            objects.iter().map(|(m, g)| f(m, g)).collect()
        };
        Ok(match *self {
            Self::None => Perturbed {
                frame: frame.clone(),
                objects: objects_as(&|m, g| (m.clone(), g.clone())),
            },
            Self::Roll(deg) => {
                let r = frame.rolled(deg)?;
                let objects = objects_as(&|m, g| {
                    let mut gt = g.clone();
                    gt.pose = r.pose_to_rolled(&g.pose);
                    (r.mask(m), gt)
                });
                Perturbed {
                    frame: r.frame,
                    objects,
                }
            }
            Self::Scale(s) => {
                let k = frame.intrinsics();
                let w = ((f64::from(k.width) * s).floor() as u32).max(1);
                let h = ((f64::from(k.height) * s).floor() as u32).max(1);
                let k2 = k.resize(w, h)?;
                let (sx, sy) = (
                    f64::from(k.width) / f64::from(w),
                    f64::from(k.height) / f64::from(h),
                );
                let depth = nearest(frame.depth(), w, h, sx, sy, 0.0f32);
                let color = box_filter(frame.color(), w, h, sx, sy);
                let objects = objects_as(&|m, g| (nearest(m, w, h, sx, sy, false), g.clone()));
                Perturbed {
                    frame: RgbdFrame::new(color, depth, k2)?,
                    objects,
                }
            }
            Self::Occlude(fraction) => {
                let width = frame.intrinsics().width;
                let objects = objects_as(&|m, g| (occluded(m, fraction, width), g.clone()));
                Perturbed {
                    frame: frame.clone(),
                    objects,
                }
            }
        })
    }
}

/// A `w x h` image taking, per pixel, the source pixel under its centre
/// (`sx`, `sy` source pixels per output pixel).
fn nearest<T: Copy>(img: &Image<T>, w: u32, h: u32, sx: f64, sy: f64, fill: T) -> Image<T> {
    Image::from_fn(w, h, |i, j| {
        let u = ((f64::from(i) + 0.5) * sx).floor() as u32;
        let v = ((f64::from(j) + 0.5) * sy).floor() as u32;
        img.get(u, v).copied().unwrap_or(fill)
    })
}

/// Mean colour of the source pixels whose centres fall in each output pixel.
fn box_filter(c: &RgbImage, w: u32, h: u32, sx: f64, sy: f64) -> RgbImage {
    RgbImage::from_fn(w, h, |i, j| {
        let (u0, u1) = (
            (f64::from(i) * sx).round() as u32,
            (f64::from(i + 1) * sx).round() as u32,
        );
        let (v0, v1) = (
            (f64::from(j) * sy).round() as u32,
            (f64::from(j + 1) * sy).round() as u32,
        );
        let mut acc = [0u32; 3];
        let mut n = 0u32;
        for v in v0..v1.max(v0 + 1) {
            for u in u0..u1.max(u0 + 1) {
                if let Some(p) = c.get(u, v) {
                    for k in 0..3 {
                        acc[k] += u32::from(p[k]);
                    }
                    n += 1;
                }
            }
        }
        let n = n.max(1);
        acc.map(|a| ((a + n / 2) / n) as u8)
    })
}

/// The mask without the outer `fraction` of its column span, cut on the
/// side nearer the image border.
fn occluded(m: &Mask, fraction: f64, image_width: u32) -> Mask {
    let Some((u0, _, u1, _)) = m.bounding_box() else {
        return m.clone();
    };
    let cut = (f64::from(u1 - u0) * fraction).round() as u32;
    let left = u0 + u1 < image_width; // the object lies in the left half: cut its left side
    Mask::from_fn(m.width(), m.height(), |u, v| {
        let keep = if left { u >= u0 + cut } else { u + cut < u1 };
        keep && m.get(u, v).copied().unwrap_or(false)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Rotation3, Vector3};
    use universal6d_core::{Category, DepthImage, Intrinsics, Sim3};

    fn scene() -> (RgbdFrame, Mask, ObjectPose) {
        let k = Intrinsics::new(200.0, 200.0, 40.0, 30.0, 80, 60).unwrap();
        let mask = Mask::from_fn(80, 60, |u, v| {
            (10..30).contains(&u) && (20..40).contains(&v)
        });
        let depth = DepthImage::from_fn(80, 60, |u, _| 1.0 + u as f32 * 0.001);
        let color = RgbImage::from_fn(80, 60, |u, v| [u as u8, v as u8, 0]);
        let gt = ObjectPose::new(
            Category::Mug,
            Sim3::new(
                Rotation3::new(Vector3::new(0.3, 0.1, 0.0)),
                Vector3::new(-0.1, 0.0, 1.0),
                0.1,
            )
            .unwrap(),
            Vector3::new(0.6, 0.5, 0.6),
        );
        (RgbdFrame::new(color, depth, k).unwrap(), mask, gt)
    }

    #[test]
    fn occlusion_cuts_the_outer_columns() {
        let (f, m, g) = scene();
        let p = Perturbation::Occlude(0.35).apply(&f, &[(&m, &g)]).unwrap();
        // Columns 10..30 in the left half: 7 columns cut from the left.
        assert_eq!(p.objects[0].0.bounding_box(), Some((17, 20, 30, 40)));
        assert_eq!(p.objects[0].0.count(), 13 * 20);
        assert_eq!(p.objects[0].1, g);
    }

    #[test]
    fn scaling_halves_sizes_and_keeps_projections() {
        let (f, m, g) = scene();
        let p = Perturbation::Scale(0.5).apply(&f, &[(&m, &g)]).unwrap();
        let k = p.frame.intrinsics();
        assert_eq!((k.width, k.height, k.fx, k.cx), (40, 30, 100.0, 20.0));
        assert_eq!(p.objects[0].0.count(), 10 * 10);
        assert_eq!(p.frame.color().get(0, 0), Some(&[1, 1, 0])); // mean of 0,1 rounded up
        let d = *p.frame.depth().get(3, 0).unwrap(); // source pixel (7, 1)
        assert!((d - 1.007).abs() < 1e-6, "{d}");
        let c = g.pose.apply(&Point3::origin());
        let (x, _) = f.intrinsics().project(&c).unwrap();
        let (x2, _) = k.project(&c).unwrap();
        assert!((x2 - x / 2.0).abs() < 1e-9);
    }

    #[test]
    fn roll_rotates_the_ground_truth_with_the_camera() {
        let (f, m, g) = scene();
        let p = Perturbation::Roll(90.0).apply(&f, &[(&m, &g)]).unwrap();
        let (m2, g2) = &p.objects[0];
        assert_eq!(m2.count(), m.count());
        // The box centre still projects inside the remapped mask's box.
        let c = g2.pose.apply(&Point3::new(0.0, 0.0, 0.0));
        let (x, y) = p.frame.intrinsics().project(&c).unwrap();
        let (u0, v0, u1, v1) = m2.bounding_box().unwrap();
        let c0 = g.pose.apply(&Point3::origin());
        let (x0, y0) = f.intrinsics().project(&c0).unwrap();
        let inside0 = m.bounding_box().unwrap();
        let rel = |a: f64, lo: u32, hi: u32| (a - f64::from(lo)) / f64::from(hi - lo);
        // Rolled by +90 degrees, x' = -y and y' = x: relative positions swap.
        assert!((rel(x, u0, u1) - (1.0 - rel(y0, inside0.1, inside0.3))).abs() < 0.1);
        assert!((rel(y, v0, v1) - rel(x0, inside0.0, inside0.2)).abs() < 0.1);
        let angle = (g2.pose.rotation * g.pose.rotation.inverse()).angle();
        assert!((angle - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn parsing_rejects_bad_items() {
        for bad in [
            "roll",
            "roll=x",
            "scale=0",
            "occlude=1",
            "blur=2",
            "roll=inf",
        ] {
            assert!(bad.parse::<Perturbation>().is_err(), "{bad}");
        }
        assert_eq!(Perturbation::Roll(90.0).to_string(), "roll=90");
    }
}
