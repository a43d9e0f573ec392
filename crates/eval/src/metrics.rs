//! The NOCS metrics (see the crate docs).

use std::collections::BTreeMap;
use std::fmt;

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use universal6d_core::{Category, Sim3};

/// An object's pose and box: `pose` maps the object frame to the camera
/// (metres), `extents` are the object-frame box side lengths (the metric box
/// is `pose.scale * extents`).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectPose {
    /// Category (decides the symmetry handling).
    pub category: Category,
    /// Object-to-camera similarity.
    pub pose: Sim3,
    /// Object-frame box extents.
    pub extents: Vector3<f64>,
    /// Whether a mug's handle is visible (ignored for other categories).
    pub handle_visible: bool,
}

impl ObjectPose {
    /// An object with the handle treated as not visible (the paper's mug convention).
    pub fn new(category: Category, pose: Sim3, extents: Vector3<f64>) -> Self {
        Self {
            category,
            pose,
            extents,
            handle_visible: false,
        }
    }

    /// Whether NOCS evaluates it as symmetric about `y`.
    pub fn symmetric(&self) -> bool {
        match self.category {
            Category::Bottle | Category::Bowl | Category::Can => true,
            Category::Mug => !self.handle_visible,
            _ => false,
        }
    }
}

/// Which 3D IoU computation to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IouMode {
    /// The original NOCS code: extrema over x/y/z per corner (`axis=0` on a 3x8 array).
    Legacy,
    /// Extrema over the 8 corners per axis (Wild6D's fix).
    Corrected,
}

impl fmt::Display for IouMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IouMode::Legacy => "legacy NOCS IoU (axis=0)",
            IouMode::Corrected => "corrected IoU (over corners)",
        })
    }
}

/// The 8 camera-frame corners of a posed box, NOCS corner order.
fn corners(pose: &Sim3, extents: &Vector3<f64>) -> [Point3<f64>; 8] {
    let s = extents / 2.0;
    let signs = [
        (1., 1., 1.),
        (1., 1., -1.),
        (-1., 1., 1.),
        (-1., 1., -1.),
        (1., -1., 1.),
        (1., -1., -1.),
        (-1., -1., 1.),
        (-1., -1., -1.),
    ];
    signs.map(|(a, b, c)| pose.apply(&Point3::new(a * s.x, b * s.y, c * s.z)))
}

fn asymmetric_iou(
    p1: &Sim3,
    e1: &Vector3<f64>,
    p2: &Sim3,
    e2: &Vector3<f64>,
    mode: IouMode,
) -> f64 {
    let (c1, c2) = (corners(p1, e1), corners(p2, e2));
    let extrema = |c: &[Point3<f64>; 8]| -> (Vec<f64>, Vec<f64>) {
        match mode {
            IouMode::Corrected => {
                let lo = (0..3)
                    .map(|k| c.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min))
                    .collect();
                let hi = (0..3)
                    .map(|k| c.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max))
                    .collect();
                (lo, hi)
            }
            IouMode::Legacy => {
                let lo = c.iter().map(|p| p.x.min(p.y).min(p.z)).collect();
                let hi = c.iter().map(|p| p.x.max(p.y).max(p.z)).collect();
                (lo, hi)
            }
        }
    };
    let ((lo1, hi1), (lo2, hi2)) = (extrema(&c1), extrema(&c2));
    let omin: Vec<f64> = lo1.iter().zip(&lo2).map(|(a, b)| a.max(*b)).collect();
    let omax: Vec<f64> = hi1.iter().zip(&hi2).map(|(a, b)| a.min(*b)).collect();
    let sizes: Vec<f64> = omax.iter().zip(&omin).map(|(a, b)| a - b).collect();
    let inter = if sizes.iter().any(|s| *s < 0.0) {
        0.0
    } else {
        sizes.iter().product()
    };
    let vol = |lo: &[f64], hi: &[f64]| hi.iter().zip(lo).map(|(a, b)| a - b).product::<f64>();
    let union = vol(&lo1, &hi1) + vol(&lo2, &hi2) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// NOCS 3D IoU of an estimate against the ground truth (see the crate docs).
pub fn iou_3d(gt: &ObjectPose, est: &ObjectPose, mode: IouMode) -> f64 {
    if !gt.symmetric() {
        return asymmetric_iou(&gt.pose, &gt.extents, &est.pose, &est.extents, mode);
    }
    (0..20)
        .map(|i| {
            let theta = 2.0 * std::f64::consts::PI * f64::from(i) / 19.0;
            let spin = Sim3::rigid(
                Rotation3::from_axis_angle(&Vector3::y_axis(), theta),
                Vector3::zeros(),
            );
            asymmetric_iou(
                &gt.pose,
                &gt.extents,
                &est.pose.compose(&spin),
                &est.extents,
                mode,
            )
        })
        .fold(0.0, f64::max)
}

/// Rotation error (degrees) and translation error (centimetres), NOCS style.
pub fn pose_errors(gt: &ObjectPose, est: &ObjectPose) -> (f64, f64) {
    let unscaled = |p: &Sim3| -> Matrix3<f64> {
        let m = p.rotation.matrix() * p.scale;
        let s = m.determinant().cbrt();
        if s > 0.0 { m / s } else { m }
    };
    let (r1, r2) = (unscaled(&gt.pose), unscaled(&est.pose));
    let cos = if gt.symmetric() {
        let (y1, y2) = (r1 * Vector3::y(), r2 * Vector3::y());
        y1.dot(&y2) / (y1.norm() * y2.norm())
    } else {
        ((r1 * r2.transpose()).trace() - 1.0) / 2.0
    };
    let rot = cos.clamp(-1.0, 1.0).acos().to_degrees();
    let cm = (gt.pose.translation - est.pose.translation).norm() * 100.0;
    (rot, cm)
}

/// Per-object evaluation result.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ObjectResult {
    /// Category.
    pub category: Category,
    /// 3D IoU.
    pub iou: f64,
    /// Rotation error, degrees (symmetric about `y` for symmetric categories).
    pub rot_deg: f64,
    /// Translation error, centimetres.
    pub trans_cm: f64,
    /// The full rotation error, degrees, where the ground truth says it is
    /// defined for a category the NOCS columns treat as symmetric: a mug
    /// whose handle is visible (`None` otherwise).
    pub handle_rot_deg: Option<f64>,
    /// Angle between the estimated and the true up (`y`) axes, degrees: the
    /// tilt part of the rotation error (the rest is azimuth about `y`).
    pub up_deg: f64,
}

/// Rotation error above which an estimate counts as flipped, degrees.
pub const FLIP_DEG: f64 = 45.0;

impl ObjectResult {
    /// Evaluates one estimate. The NOCS columns follow the paper's
    /// convention (mugs symmetric, whatever `gt.handle_visible` says); a mug
    /// with a visible handle also gets its full rotation error in
    /// [`ObjectResult::handle_rot_deg`].
    pub fn new(gt: &ObjectPose, est: &ObjectPose, mode: IouMode) -> Self {
        let paper = ObjectPose {
            handle_visible: false,
            ..gt.clone()
        };
        let (rot_deg, trans_cm) = pose_errors(&paper, est);
        let handle_rot_deg =
            (gt.category == Category::Mug && gt.handle_visible).then(|| pose_errors(gt, est).0);
        let (y1, y2) = (
            gt.pose.rotation * Vector3::y(),
            est.pose.rotation * Vector3::y(),
        );
        let up_deg = y1.angle(&y2).to_degrees();
        Self {
            category: gt.category.clone(),
            iou: iou_3d(&paper, est, mode),
            rot_deg,
            trans_cm,
            handle_rot_deg,
            up_deg,
        }
    }

    /// A failed estimate: a miss in every column and a flip.
    pub fn miss(gt: &ObjectPose) -> Self {
        Self {
            category: gt.category.clone(),
            iou: 0.0,
            rot_deg: 180.0,
            trans_cm: f64::INFINITY,
            handle_rot_deg: (gt.category == Category::Mug && gt.handle_visible).then_some(180.0),
            up_deg: 180.0,
        }
    }
}

/// What the NOCS columns hide: per category, the share of flipped
/// estimates (rotation error above [`FLIP_DEG`]) and, for mugs with a
/// visible handle, the median full rotation error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct FlipStats {
    /// Flipped estimates, percent.
    pub flip_pct: f64,
    /// Median handle-aware rotation error (degrees) and how many objects
    /// it is over; `None` without a visible handle.
    pub handle_median_deg: Option<(f64, usize)>,
}

impl FlipStats {
    fn of(rs: &[&ObjectResult]) -> Self {
        let n = rs.len().max(1) as f64;
        let mut handles: Vec<f64> = rs.iter().filter_map(|r| r.handle_rot_deg).collect();
        let count = handles.len();
        Self {
            flip_pct: 100.0 * rs.iter().filter(|r| r.rot_deg > FLIP_DEG).count() as f64 / n,
            handle_median_deg: universal6d_core::median(&mut handles).map(|m| (m, count)),
        }
    }

    pub(crate) fn cells(&self) -> String {
        format!(
            "{:.1} | {}",
            self.flip_pct,
            self.handle_median_deg
                .map_or("".to_string(), |(m, n)| format!("{m:.1} ({n})"))
        )
    }
}

/// Accuracies in the layout of the paper's Table 1 (percent), averaged per
/// category and then over categories.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct AccuracyTable {
    /// Per category: objects and the six accuracies.
    pub per_category: BTreeMap<String, (usize, [f64; 6])>,
    /// Mean over categories.
    pub mean: [f64; 6],
    /// Per category: flip rate and handle-aware error.
    pub flips: BTreeMap<String, FlipStats>,
    /// Flip rate averaged over categories, and the handle statistics over
    /// every object.
    pub mean_flips: FlipStats,
    /// The IoU computation used.
    pub mode: IouMode,
}

/// Column names of [`AccuracyTable::extra_cells`].
pub const EXTRA_COLUMNS: [&str; 2] = ["flip %", "mug handle° (n)"];

/// Column names of [`AccuracyTable`].
pub const COLUMNS: [&str; 6] = ["IoU25", "IoU50", "5°2cm", "5°5cm", "10°2cm", "10°5cm"];

impl AccuracyTable {
    /// Builds the table from per-object results.
    pub fn new(results: &[ObjectResult], mode: IouMode) -> Self {
        let mut groups: BTreeMap<String, Vec<&ObjectResult>> = BTreeMap::new();
        for r in results {
            groups
                .entry(r.category.name().to_string())
                .or_default()
                .push(r);
        }
        let hit = |r: &ObjectResult, k: usize| match k {
            0 => r.iou > 0.25,
            1 => r.iou > 0.5,
            2 => r.rot_deg < 5.0 && r.trans_cm < 2.0,
            3 => r.rot_deg < 5.0 && r.trans_cm < 5.0,
            4 => r.rot_deg < 10.0 && r.trans_cm < 2.0,
            _ => r.rot_deg < 10.0 && r.trans_cm < 5.0,
        };
        let flips: BTreeMap<String, FlipStats> = groups
            .iter()
            .map(|(c, rs)| (c.clone(), FlipStats::of(rs)))
            .collect();
        let all: Vec<&ObjectResult> = results.iter().collect();
        let mut mean_flips = FlipStats::of(&all);
        mean_flips.flip_pct =
            flips.values().map(|f| f.flip_pct).sum::<f64>() / flips.len().max(1) as f64;
        let per_category: BTreeMap<String, (usize, [f64; 6])> = groups
            .into_iter()
            .map(|(c, rs)| {
                let acc = std::array::from_fn(|k| {
                    100.0 * rs.iter().filter(|r| hit(r, k)).count() as f64 / rs.len() as f64
                });
                (c, (rs.len(), acc))
            })
            .collect();
        let n = per_category.len().max(1) as f64;
        let mean =
            std::array::from_fn(|k| per_category.values().map(|(_, a)| a[k]).sum::<f64>() / n);
        Self {
            per_category,
            mean,
            flips,
            mean_flips,
            mode,
        }
    }

    /// The flip-rate and handle cells of the mean row (` | `-joined, in
    /// the order of [`EXTRA_COLUMNS`]).
    pub fn extra_cells(&self) -> String {
        self.mean_flips.cells()
    }

    /// The table as Markdown, with an optional label for the mean row.
    pub fn to_markdown(&self, label: &str) -> String {
        let mut s = format!(
            "| {label} | n | {} | {} |\n|---|---|{}\n",
            COLUMNS.join(" | "),
            EXTRA_COLUMNS.join(" | "),
            "---|".repeat(8)
        );
        for (c, (n, a)) in &self.per_category {
            s += &format!(
                "| {c} | {n} | {} | {} |\n",
                a.iter()
                    .map(|v| format!("{v:.1}"))
                    .collect::<Vec<_>>()
                    .join(" | "),
                self.flips.get(c).copied().unwrap_or_default().cells()
            );
        }
        let total: usize = self.per_category.values().map(|(n, _)| n).sum();
        s += &format!(
            "| **mean** | {total} | {} | {} |\n",
            self.mean
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(" | "),
            self.extra_cells()
        );
        s += &format!("\n({})\n", self.mode);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(c: Category, pose: Sim3, e: [f64; 3]) -> ObjectPose {
        ObjectPose::new(c, pose, Vector3::from(e))
    }

    #[test]
    fn identity_has_iou_one_and_no_error() {
        let a = obj(
            Category::Camera,
            Sim3::new(
                Rotation3::new(Vector3::new(0.3, 0.2, 0.1)),
                Vector3::new(0.1, 0.0, 0.8),
                0.2,
            )
            .unwrap(),
            [1.0, 0.7, 0.4],
        );
        for mode in [IouMode::Legacy, IouMode::Corrected] {
            assert!((iou_3d(&a, &a, mode) - 1.0).abs() < 1e-12);
        }
        let (r, t) = pose_errors(&a, &a);
        assert!(r < 1e-5 && t < 1e-12, "{r} {t}");
    }

    #[test]
    fn known_offset_and_legacy_difference() {
        // Boxes 1x2x3, the estimate 0.5 along x: corrected IoU 3 / 9;
        // the legacy (axis=0) computation gives 0.28235 (checked with the
        // NOCS numpy code).
        let gt = obj(Category::Laptop, Sim3::identity(), [1.0, 2.0, 3.0]);
        let est = obj(
            Category::Laptop,
            Sim3::rigid(Rotation3::identity(), Vector3::new(0.5, 0.0, 0.0)),
            [1.0, 2.0, 3.0],
        );
        assert!((iou_3d(&gt, &est, IouMode::Corrected) - 1.0 / 3.0).abs() < 1e-12);
        assert!((iou_3d(&gt, &est, IouMode::Legacy) - 0.282_352_941_176_470_6).abs() < 1e-12);
        // Another case from the numpy reference: smaller estimate, offset (0.1, -0.2, 0.3).
        let est2 = obj(
            Category::Laptop,
            Sim3::rigid(Rotation3::identity(), Vector3::new(0.1, -0.2, 0.3)),
            [0.8, 1.6, 2.4],
        );
        assert!((iou_3d(&gt, &est2, IouMode::Corrected) - 0.512).abs() < 1e-9);
        assert!((iou_3d(&gt, &est2, IouMode::Legacy) - 0.115_868_777_417_509_09).abs() < 1e-9);
        let (r, t) = pose_errors(&gt, &est);
        assert!(r < 1e-6 && (t - 50.0).abs() < 1e-9);
    }

    #[test]
    fn symmetric_bottle_rotated_about_y_has_no_rotation_error() {
        let gt = obj(
            Category::Bottle,
            Sim3::new(
                Rotation3::new(Vector3::new(0.2, 0.0, 0.1)),
                Vector3::new(0.0, 0.0, 1.0),
                0.3,
            )
            .unwrap(),
            [0.3, 1.0, 0.3],
        );
        let spin = Sim3::rigid(
            Rotation3::from_axis_angle(&Vector3::y_axis(), 1.1),
            Vector3::zeros(),
        );
        let est = ObjectPose {
            pose: gt.pose.compose(&spin),
            ..gt.clone()
        };
        let (r, _) = pose_errors(&gt, &est);
        assert!(r < 1e-6, "{r}");
        // A laptop with the same rotation is 1.1 rad = 63 degrees off.
        let lg = ObjectPose {
            category: Category::Laptop,
            ..gt.clone()
        };
        let le = ObjectPose {
            category: Category::Laptop,
            ..est.clone()
        };
        assert!((pose_errors(&lg, &le).0 - 1.1f64.to_degrees()).abs() < 1e-6);
        // A symmetric square-section bottle keeps IoU 1 under the best y spin.
        assert!(iou_3d(&gt, &est, IouMode::Corrected) > 0.9);
        // A visible mug handle makes the mug asymmetric.
        let mug = ObjectPose {
            category: Category::Mug,
            handle_visible: true,
            ..gt.clone()
        };
        let mug_est = ObjectPose {
            pose: est.pose,
            ..mug.clone()
        };
        assert!(pose_errors(&mug, &mug_est).0 > 60.0);
    }

    #[test]
    fn table_averages_per_category_then_over_categories() {
        let r = |c: Category, iou, rot, cm| ObjectResult {
            category: c,
            iou,
            rot_deg: rot,
            trans_cm: cm,
            handle_rot_deg: None,
            up_deg: rot,
        };
        let results = [
            r(Category::Mug, 0.6, 4.0, 1.0),
            r(Category::Mug, 0.3, 20.0, 10.0),
            r(Category::Can, 0.1, 8.0, 3.0),
        ];
        let t = AccuracyTable::new(&results, IouMode::Corrected);
        assert_eq!(
            t.per_category["mug"],
            (2, [100.0, 50.0, 50.0, 50.0, 50.0, 50.0])
        );
        assert_eq!(t.per_category["can"], (1, [0.0, 0.0, 0.0, 0.0, 0.0, 100.0]));
        assert_eq!(t.mean, [50.0, 25.0, 25.0, 25.0, 25.0, 75.0]);
        assert!(
            t.to_markdown("method")
                .contains("| **mean** | 3 | 50.0 | 25.0 |")
        );
        assert_eq!(t.flips["mug"].flip_pct, 0.0);
        assert!(t.flips["mug"].handle_median_deg.is_none());
    }

    #[test]
    fn flip_rate_and_handle_error_show_what_the_symmetric_columns_hide() {
        // A mug with a visible handle, estimated turned 120 degrees about y:
        // perfect under the paper's symmetric columns, 120 degrees handle-aware.
        let gt = ObjectPose {
            handle_visible: true,
            ..obj(Category::Mug, Sim3::identity(), [0.6, 0.5, 0.6])
        };
        let spin = Sim3::rigid(
            Rotation3::from_axis_angle(&Vector3::y_axis(), 120f64.to_radians()),
            Vector3::zeros(),
        );
        let est = obj(Category::Mug, spin, [0.6, 0.5, 0.6]);
        let r = ObjectResult::new(&gt, &est, IouMode::Corrected);
        assert!(r.rot_deg < 1e-6, "{}", r.rot_deg);
        assert!((r.handle_rot_deg.unwrap() - 120.0).abs() < 1e-9);
        // A laptop turned front to back is a flip.
        let lgt = obj(Category::Laptop, Sim3::identity(), [1.0, 0.6, 1.0]);
        let flip = Sim3::rigid(
            Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        let back = ObjectResult::new(
            &lgt,
            &obj(Category::Laptop, flip, [1.0, 0.6, 1.0]),
            IouMode::Corrected,
        );
        let good = ObjectResult::new(&lgt, &lgt, IouMode::Corrected);
        let t = AccuracyTable::new(
            &[r, back, good.clone(), good.clone(), ObjectResult::miss(&gt)],
            IouMode::Corrected,
        );
        assert_eq!(t.flips["laptop"].flip_pct, 100.0 / 3.0);
        // Mugs: one at 0 symmetric error, one failed (180).
        assert_eq!(t.flips["mug"].flip_pct, 50.0);
        assert_eq!(t.flips["mug"].handle_median_deg, Some((150.0, 2)));
        assert_eq!(t.mean_flips.flip_pct, (100.0 / 3.0 + 50.0) / 2.0);
        assert!(
            t.to_markdown("c").contains("| 50.0 | 150.0 (2) |"),
            "{}",
            t.to_markdown("c")
        );
    }
}
