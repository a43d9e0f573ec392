//! The BOP19 pose errors and recalls (Hodaň et al., "BOP Challenge 2020",
//! and bop_toolkit's `pose_error.py`, `misc.py` and `eval_calc_scores.py`):
//!
//! * **MSSD**, maximum symmetry-aware surface distance:
//!   `min_S max_x ‖(R̂x + t̂) − (R S x + t)‖` over the model's vertices `x`
//!   and symmetries `S`; correct below `θ·d`, `θ ∈ {0.05, …, 0.5}`, `d`
//!   the model's diameter.
//! * **MSPD**, maximum symmetry-aware projection distance: the same in
//!   pixels after projecting; correct below `θ·w/640` px,
//!   `θ ∈ {5, 10, …, 50}`.
//! * **VSD**, visible surface discrepancy: on the union of the estimated
//!   and true visible masks (from rendered distance images against the
//!   test image's, tolerance `δ`), the share of pixels that are not
//!   visible in both or whose distances differ by `τ·d` or more;
//!   `τ ∈ {0.05, …, 0.5}`; correct below `θ ∈ {0.05, …, 0.5}`.
//!
//! The average recall of a metric is the share of correct estimates
//! averaged over its thresholds; `AR` is the mean of the three.
//! Symmetries: the identity, the discrete ones, and each continuous one
//! sampled every `2π/315` rad (bop_toolkit's `max_sym_disc_step = 0.01`).
//! bop_toolkit's loop over the continuous steps starts at the first step
//! and so leaves the identity out; here it is kept (an exact pose then has
//! error 0, not the 1.1° step's displacement).

use nalgebra::{Point3, Rotation3, Unit};
use universal6d_core::{DepthImage, Intrinsics, Mesh, Sim3};
use universal6d_render::{CpuRasterizer, Renderer};

use crate::{BopError, ModelInfo};

/// Steps of a continuous symmetry over a full turn (`ceil(π / 0.01)`).
pub const CONTINUOUS_STEPS: usize = 315;

/// The VSD misalignment tolerance `δ`, metres (BOP19: 15 mm).
pub const VSD_DELTA: f64 = 0.015;

/// `{0.05, 0.10, …, 0.50}`: MSSD's thresholds (× diameter), VSD's `τ`
/// (× diameter) and VSD's `θ`.
pub fn fractions() -> [f64; 10] {
    std::array::from_fn(|i| 0.05 * (i + 1) as f64)
}

/// MSPD's thresholds in pixels for an image `width` wide: `{5, …, 50} × width / 640`.
pub fn mspd_thresholds(width: u32) -> [f64; 10] {
    let r = f64::from(width) / 640.0;
    std::array::from_fn(|i| 5.0 * (i + 1) as f64 * r)
}

/// The model's symmetry transforms (model frame), the identity first.
pub fn symmetries(info: &ModelInfo) -> Vec<Sim3> {
    let mut discrete = vec![Sim3::identity()];
    discrete.extend(info.symmetries_discrete.iter().copied());
    let mut continuous = Vec::new();
    for c in &info.symmetries_continuous {
        let axis = Unit::new_normalize(c.axis);
        for i in 0..CONTINUOUS_STEPS {
            let angle = i as f64 * std::f64::consts::TAU / CONTINUOUS_STEPS as f64;
            let r = Rotation3::from_axis_angle(&axis, angle);
            continuous.push(Sim3::rigid(r, c.offset - r * c.offset));
        }
    }
    if continuous.is_empty() {
        return discrete;
    }
    discrete
        .iter()
        .flat_map(|d| continuous.iter().map(move |c| c.compose(d)))
        .collect()
}

fn max_over<'a>(pts: &'a [Point3<f64>], f: impl Fn(&Point3<f64>) -> f64 + 'a) -> f64 {
    pts.iter().map(f).fold(0.0, f64::max)
}

/// MSSD, metres: see the module docs. `est` and `gt` map the model to the
/// camera; `syms` from [`symmetries`].
pub fn mssd(est: &Sim3, gt: &Sim3, pts: &[Point3<f64>], syms: &[Sim3]) -> f64 {
    syms.iter()
        .map(|s| {
            let g = gt.compose(s);
            max_over(pts, |p| (est.apply(p) - g.apply(p)).norm())
        })
        .fold(f64::INFINITY, f64::min)
}

/// MSPD, pixels: see the module docs. A point behind the camera under
/// either pose makes that symmetry's error infinite.
pub fn mspd(est: &Sim3, gt: &Sim3, pts: &[Point3<f64>], syms: &[Sim3], k: &Intrinsics) -> f64 {
    syms.iter()
        .map(|s| {
            let g = gt.compose(s);
            max_over(pts, |p| {
                match (k.project(&est.apply(p)), k.project(&g.apply(p))) {
                    (Some(a), Some(b)) => (a.0 - b.0).hypot(a.1 - b.1),
                    _ => f64::INFINITY,
                }
            })
        })
        .fold(f64::INFINITY, f64::min)
}

/// The distance from the camera centre of each pixel's depth (0 stays 0).
fn distances(depth: &DepthImage, k: &Intrinsics) -> Vec<f64> {
    depth
        .enumerate()
        .map(|(u, v, d)| {
            let x = (f64::from(u) + 0.5 - k.cx) / k.fx;
            let y = (f64::from(v) + 0.5 - k.cy) / k.fy;
            if DepthImage::is_valid_depth(*d) && *d > 0.0 {
                f64::from(*d) * (1.0 + x * x + y * y).sqrt()
            } else {
                0.0
            }
        })
        .collect()
}

/// VSD errors, one per `taus` (fractions of `diameter`), from the test
/// depth and the depths rendered at the estimated and the true pose (all
/// metres, 0 where empty): bop_toolkit's `vsd` with `bop19` visibility and
/// the step cost.
///
/// # Errors
/// [`BopError::Format`] when the images differ in size.
pub fn vsd_from_depths(
    test: &DepthImage,
    est: &DepthImage,
    gt: &DepthImage,
    k: &Intrinsics,
    delta: f64,
    taus: &[f64],
    diameter: f64,
) -> Result<Vec<f64>, BopError> {
    if test.size() != est.size() || test.size() != gt.size() {
        return Err(BopError::Format {
            path: "vsd".into(),
            reason: format!(
                "depth images of different sizes: {:?}, {:?}, {:?}",
                test.size(),
                est.size(),
                gt.size()
            ),
        });
    }
    let (dt, de, dg) = (distances(test, k), distances(est, k), distances(gt, k));
    // bop19: visible where the model is rendered and not behind the test
    // surface by more than delta (or the test has no depth there).
    let visible = |d: f64, t: f64| d > 0.0 && (d - t <= delta || t == 0.0);
    let (mut union, mut inter) = (0usize, Vec::new());
    for i in 0..dt.len() {
        let vg = visible(dg[i], dt[i]);
        let ve = visible(de[i], dt[i]) || (vg && de[i] > 0.0);
        if vg || ve {
            union += 1;
        }
        if vg && ve {
            inter.push((dg[i] - de[i]).abs() / diameter);
        }
    }
    if union == 0 {
        return Ok(vec![1.0; taus.len()]);
    }
    let only_one = union - inter.len();
    Ok(taus
        .iter()
        .map(|tau| {
            let far = inter.iter().filter(|d| **d >= *tau).count();
            (far + only_one) as f64 / union as f64
        })
        .collect())
}

/// VSD errors of an estimate, rendering `mesh` (metres) at both poses with
/// the CPU rasteriser.
///
/// # Errors
/// Rendering errors; see [`vsd_from_depths`].
pub fn vsd(
    est: &Sim3,
    gt: &Sim3,
    mesh: &Mesh,
    test: &DepthImage,
    k: &Intrinsics,
    diameter: f64,
) -> Result<Vec<f64>, BopError> {
    let r = CpuRasterizer::default();
    let de = r.render(mesh, est, k)?.depth;
    let dg = r.render(mesh, gt, k)?.depth;
    vsd_from_depths(test, &de, &dg, k, VSD_DELTA, &fractions(), diameter)
}

/// The three errors of one estimate; `None` for an object without an
/// estimate (incorrect at every threshold).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseErrors {
    /// MSSD, metres.
    pub mssd: f64,
    /// MSPD, pixels.
    pub mspd: f64,
    /// VSD at each `τ` of [`fractions`].
    pub vsd: Vec<f64>,
    /// The model's diameter, metres.
    pub diameter: f64,
    /// The image width, pixels (MSPD's threshold scale).
    pub width: u32,
}

impl PoseErrors {
    /// The three errors of `est` against `gt` (both model to camera,
    /// rigid, metres) of `model` (metres; `pts` its vertices, `syms` from
    /// [`symmetries`]) in an image with depth `test` and intrinsics `k`.
    ///
    /// # Errors
    /// Rendering errors (VSD).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        est: &Sim3,
        gt: &Sim3,
        model: &Mesh,
        pts: &[Point3<f64>],
        syms: &[Sim3],
        diameter: f64,
        test: &DepthImage,
        k: &Intrinsics,
    ) -> Result<Self, BopError> {
        Ok(Self {
            mssd: mssd(est, gt, pts, syms),
            mspd: mspd(est, gt, pts, syms, k),
            vsd: vsd(est, gt, model, test, k, diameter)?,
            diameter,
            width: k.width,
        })
    }
}

/// The BOP19 average recalls of a set of ground-truth objects.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Recalls {
    /// Objects evaluated.
    pub n: usize,
    /// AR of VSD (over 10 τ × 10 θ).
    pub vsd: f64,
    /// AR of MSSD (over 10 thresholds).
    pub mssd: f64,
    /// AR of MSPD (over 10 thresholds).
    pub mspd: f64,
}

impl Recalls {
    /// The mean of the three: BOP's `AR`.
    pub fn ar(&self) -> f64 {
        (self.vsd + self.mssd + self.mspd) / 3.0
    }

    /// The recalls of `errors` (one per ground-truth object; `None`:
    /// not estimated).
    pub fn new(errors: &[Option<PoseErrors>]) -> Self {
        let n = errors.len();
        if n == 0 {
            return Self {
                n,
                vsd: 0.0,
                mssd: 0.0,
                mspd: 0.0,
            };
        }
        let f = fractions();
        let (mut vsd, mut mssd, mut mspd) = (0usize, 0usize, 0usize);
        for e in errors.iter().flatten() {
            mssd += f.iter().filter(|t| e.mssd < **t * e.diameter).count();
            mspd += mspd_thresholds(e.width)
                .iter()
                .filter(|t| e.mspd < **t)
                .count();
            for v in &e.vsd {
                vsd += f.iter().filter(|theta| *v < **theta).count();
            }
        }
        let taus = f.len();
        Self {
            n,
            vsd: vsd as f64 / (n * taus * f.len()) as f64,
            mssd: mssd as f64 / (n * f.len()) as f64,
            mspd: mspd as f64 / (n * f.len()) as f64,
        }
    }
}

/// The model's vertices in metres, as points.
pub fn model_points(mesh: &Mesh) -> Vec<Point3<f64>> {
    mesh.positions.iter().map(|p| p.cast()).collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::ContinuousSymmetry;
    use nalgebra::Vector3;

    fn rigid(axis_angle: Vector3<f64>, t: Vector3<f64>) -> Sim3 {
        Sim3::rigid(Rotation3::new(axis_angle), t)
    }

    fn info(d: f64, continuous: bool) -> ModelInfo {
        ModelInfo {
            diameter: d,
            symmetries_discrete: Vec::new(),
            symmetries_continuous: if continuous {
                vec![ContinuousSymmetry {
                    axis: Vector3::y(),
                    offset: Vector3::zeros(),
                }]
            } else {
                Vec::new()
            },
        }
    }

    /// The 8 corners of a 0.1 x 0.2 x 0.1 m box: diameter sqrt(0.06).
    fn corners() -> Vec<Point3<f64>> {
        (0..8)
            .map(|i| {
                Point3::new(
                    if i & 1 == 0 { -0.05 } else { 0.05 },
                    if i & 2 == 0 { -0.1 } else { 0.1 },
                    if i & 4 == 0 { -0.05 } else { 0.05 },
                )
            })
            .collect()
    }

    fn k() -> Intrinsics {
        Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap()
    }

    #[test]
    fn the_true_pose_has_no_error_and_full_recall() {
        let gt = rigid(Vector3::new(0.2, 0.5, -0.1), Vector3::new(0.0, 0.0, 0.8));
        let pts = corners();
        let syms = symmetries(&info(0.245, false));
        assert_eq!(syms.len(), 1);
        assert_eq!(mssd(&gt, &gt, &pts, &syms), 0.0);
        assert_eq!(mspd(&gt, &gt, &pts, &syms, &k()), 0.0);
        let e = PoseErrors {
            mssd: 0.0,
            mspd: 0.0,
            vsd: vec![0.0; 10],
            diameter: 0.245,
            width: 640,
        };
        let r = Recalls::new(&[Some(e)]);
        assert_eq!((r.vsd, r.mssd, r.mspd, r.ar()), (1.0, 1.0, 1.0, 1.0));
        assert_eq!(Recalls::new(&[None]).ar(), 0.0);
    }

    #[test]
    fn a_known_offset_lands_on_the_threshold_grid() {
        // 12 % of the diameter along x: MSSD = 0.12 d, correct at
        // 0.15, ..., 0.5 (8 of 10 thresholds).
        let d = 0.06f64.sqrt();
        let gt = rigid(Vector3::zeros(), Vector3::new(0.0, 0.0, 1.0));
        let est = rigid(Vector3::zeros(), Vector3::new(0.12 * d, 0.0, 1.0));
        let pts = corners();
        let syms = symmetries(&info(d, false));
        let m = mssd(&est, &gt, &pts, &syms);
        assert!((m - 0.12 * d).abs() < 1e-12, "{m}");
        // A lateral shift moves a point at depth z by f * shift / z px; the
        // corners are at 0.95 and 1.05 m, the largest at z = 0.95.
        let p = mspd(&est, &gt, &pts, &syms, &k());
        assert!((p - 500.0 * 0.12 * d / 0.95).abs() < 1e-9, "{p}");
        let e = PoseErrors {
            mssd: m,
            mspd: p,
            vsd: vec![1.0; 10],
            diameter: d,
            width: 640,
        };
        let r = Recalls::new(&[Some(e)]);
        assert!((r.mssd - 0.8).abs() < 1e-12, "{}", r.mssd);
        // p = 15.47 px: correct at 20, 25, ..., 50 (7 of 10).
        assert!((r.mspd - 0.7).abs() < 1e-12, "{}", r.mspd);
        assert_eq!(r.vsd, 0.0);
    }

    #[test]
    fn a_symmetric_object_turned_by_its_symmetry_has_no_error() {
        let pts: Vec<Point3<f64>> = (0..36)
            .map(|i| {
                let a = f64::from(i) * 10f64.to_radians();
                Point3::new(
                    0.04 * a.cos(),
                    if i % 2 == 0 { 0.06 } else { -0.06 },
                    0.04 * a.sin(),
                )
            })
            .collect();
        let gt = rigid(Vector3::new(0.3, 0.0, 0.2), Vector3::new(0.05, 0.0, 0.7));
        // Turned about the model's y axis by 8 steps of the sampling.
        let turn = 8.0 * std::f64::consts::TAU / CONTINUOUS_STEPS as f64;
        let est = gt.compose(&Sim3::rigid(
            Rotation3::from_axis_angle(&Vector3::y_axis(), turn),
            Vector3::zeros(),
        ));
        let sym = symmetries(&info(0.14, true));
        assert_eq!(sym.len(), CONTINUOUS_STEPS);
        assert!(mssd(&est, &gt, &pts, &sym) < 1e-12);
        assert!(mspd(&est, &gt, &pts, &sym, &k()) < 1e-9);
        // Without the symmetry the same estimate is off.
        let none = symmetries(&info(0.14, false));
        assert!(mssd(&est, &gt, &pts, &none) > 0.005);
        // A discrete symmetry with an offset (a half turn about an axis
        // through x = 0.01) maps its image back exactly.
        let half = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let c = Vector3::new(0.01, 0.0, 0.0);
        let s = Sim3::rigid(half, c - half * c);
        let mut i = info(0.14, false);
        i.symmetries_discrete.push(s);
        let est = gt.compose(&s);
        assert!(mssd(&est, &gt, &pts, &symmetries(&i)) < 1e-12);
    }

    #[test]
    fn vsd_counts_pixels_seen_by_one_pose_only() {
        let k = Intrinsics::new(10.0, 10.0, 2.0, 2.0, 4, 4).unwrap();
        let px = |v: [f32; 16]| DepthImage::from_vec(4, 4, v.to_vec()).unwrap();
        // The test image: a plane at 1 m; the object covers the left half.
        let test = px([1.0; 16]);
        let mut g = [0.0; 16];
        let mut e = [0.0; 16];
        for r in 0..4 {
            g[r * 4] = 1.0;
            g[r * 4 + 1] = 1.0;
            // The estimate is one column to the right.
            e[r * 4 + 1] = 1.0;
            e[r * 4 + 2] = 1.0;
        }
        let v = vsd_from_depths(&test, &px(e), &px(g), &k, 0.015, &[0.05], 0.2).unwrap();
        // Union 12 pixels, intersection 4 with equal depth: 8 / 12.
        assert!((v[0] - 8.0 / 12.0).abs() < 1e-12, "{v:?}");
        // Identical renderings: no error; nothing rendered: error 1.
        assert_eq!(
            vsd_from_depths(&test, &px(g), &px(g), &k, 0.015, &[0.05], 0.2).unwrap(),
            vec![0.0]
        );
        assert_eq!(
            vsd_from_depths(
                &test,
                &px([0.0; 16]),
                &px([0.0; 16]),
                &k,
                0.015,
                &[0.05],
                0.2
            )
            .unwrap(),
            vec![1.0]
        );
        assert!(
            vsd_from_depths(
                &test,
                &px(g),
                &DepthImage::filled(2, 2, 0.0),
                &k,
                0.015,
                &[0.05],
                0.2
            )
            .is_err()
        );
    }
}
