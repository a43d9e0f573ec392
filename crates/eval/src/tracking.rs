//! Tracking metrics over sequences: the per-frame NOCS accuracies, the
//! mean errors, the jitter (frame-to-frame change of the error), the
//! re-initialisations, drift and time per frame; and the folder layout a
//! sequence is read from (`NNNN_color.png`, `NNNN_depth.png`,
//! `NNNN_mask.png`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use universal6d_core::io::{load_depth, load_instance_ids, load_rgb};
use universal6d_core::{Category, Intrinsics, Mask, RgbdFrame};

use crate::{AccuracyTable, EvalError, FlipStats, IouMode, ObjectResult};

/// One object followed over a sequence: its result in each frame that has
/// its ground truth (`None` where it has none: hidden, out of view, or a
/// frame the method skipped).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Object id.
    pub id: String,
    /// Category.
    pub category: Category,
    /// Per frame.
    pub frames: Vec<Option<ObjectResult>>,
    /// Times the method started again from scratch (after the first frame).
    pub reinitialisations: usize,
    /// Milliseconds of each frame the method ran on.
    pub ms: Vec<f64>,
}

/// Frame of the drift check's early error (0-based: the 10th frame).
pub const DRIFT_EARLY: usize = 9;
/// Slack of the drift check: the last frame's error may exceed the 10th
/// frame's by this much (degrees, centimetres) and still count as no
/// drift — about the noise of a tracked pose, half the 5°2cm bin.
pub const DRIFT_SLACK: (f64, f64) = (2.0, 1.0);

/// The drift check of one track: its errors near the 10th frame and near
/// the last.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Drift {
    /// Rotation (degrees) and translation (centimetres) error near the
    /// 10th frame ([`DRIFT_EARLY`]).
    pub early: (f64, f64),
    /// The same near the last frame.
    pub late: (f64, f64),
    /// Whether the late error exceeds the early one by more than
    /// [`DRIFT_SLACK`] in rotation or translation.
    pub drifted: bool,
}

impl Track {
    /// The same track scored on every `k`-th frame only (0, `k`, 2`k`, …;
    /// every frame for `k` ≤ 1): the frames a method run every `k` frames
    /// was scored on, for a comparison on the same frames. Its times and
    /// re-initialisations are the whole track's.
    ///
    /// ```
    /// use universal6d_core::{Category, Sim3};
    /// use universal6d_eval::{IouMode, ObjectPose, ObjectResult, Track};
    ///
    /// let gt = ObjectPose::new(Category::Can, Sim3::identity(), nalgebra::Vector3::repeat(0.1));
    /// let exact = ObjectResult::new(&gt, &gt, IouMode::Corrected);
    /// let mut frames = vec![Some(exact); 7];
    /// frames[4] = None; // out of view
    /// let track = Track { id: "c".into(), category: Category::Can, frames, reinitialisations: 1, ms: vec![5.0; 7] };
    /// let kept: Vec<bool> = track.every(2).frames.iter().map(Option::is_some).collect();
    /// assert_eq!(kept, [true, false, true, false, false, false, true]);
    /// assert_eq!(track.every(2).ms.len(), 7);
    /// ```
    pub fn every(&self, k: usize) -> Self {
        let k = k.max(1);
        Self {
            frames: self
                .frames
                .iter()
                .enumerate()
                .map(|(i, f)| f.clone().filter(|_| i % k == 0))
                .collect(),
            ..self.clone()
        }
    }

    /// The drift check; `None` when the track is not longer than 10 frames
    /// or has no result within 5 frames of the 10th or of the last.
    ///
    /// ```
    /// use universal6d_core::{Category, Sim3};
    /// use universal6d_eval::{IouMode, ObjectPose, ObjectResult, Track};
    ///
    /// let gt = ObjectPose::new(Category::Bowl, Sim3::identity(), nalgebra::Vector3::repeat(0.2));
    /// let mut off = gt.clone();
    /// off.pose.translation.x = 0.03;
    /// let exact = ObjectResult::new(&gt, &gt, IouMode::Corrected);
    /// let shifted = ObjectResult::new(&gt, &off, IouMode::Corrected);
    /// let mut frames = vec![Some(exact); 12];
    /// frames[11] = Some(shifted);
    /// let track = Track { id: "b".into(), category: Category::Bowl, frames, reinitialisations: 0, ms: vec![] };
    /// let d = track.drift().unwrap();
    /// assert_eq!(d.early, (0.0, 0.0));
    /// assert!((d.late.1 - 3.0).abs() < 1e-9);
    /// assert!(d.drifted);
    /// ```
    pub fn drift(&self) -> Option<Drift> {
        if self.frames.len() <= DRIFT_EARLY + 1 {
            return None;
        }
        let early = near(&self.frames, DRIFT_EARLY)?;
        let late = near(&self.frames, self.frames.len() - 1)?;
        Some(Drift {
            early: (early.rot_deg, early.trans_cm),
            late: (late.rot_deg, late.trans_cm),
            drifted: !(late.rot_deg <= early.rot_deg + DRIFT_SLACK.0
                && late.trans_cm <= early.trans_cm + DRIFT_SLACK.1),
        })
    }
}

/// A row of the tracking table: one category, or the mean of categories.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct TrackingRow {
    /// Tracks.
    pub tracks: usize,
    /// Frames with ground truth and a result.
    pub frames: usize,
    /// The six NOCS accuracies over those frames, percent.
    pub accuracy: [f64; 6],
    /// Frames flipped (rotation error over 45 degrees), percent, and the
    /// mugs' median handle-aware rotation error over the frames with the
    /// handle visible (in the mean row: the mean of the categories' flip
    /// shares, and the mug row's handle).
    pub flips: FlipStats,
    /// Mean rotation error (degrees, NOCS symmetric convention) and
    /// translation error (centimetres) over the frames with an estimate.
    pub mean_error: (f64, f64),
    /// Jitter: mean absolute change of the rotation error (degrees) and the
    /// translation error (centimetres) from one evaluated frame of a track
    /// to its next (across frames without a result: a method run on every
    /// k-th frame is measured k frames apart).
    pub jitter: (f64, f64),
    /// Re-initialisations, summed over the tracks.
    pub reinitialisations: usize,
    /// Share of the tracks whose error at their last frame is no worse than
    /// at the 10th ([`DRIFT_EARLY`], within [`DRIFT_SLACK`]), percent;
    /// `None` when no track is long enough.
    pub no_drift_pct: Option<f64>,
    /// Mean milliseconds per frame.
    pub ms_per_frame: f64,
}

/// The tracking table: per category, and the mean of the categories.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct TrackingTable {
    /// Per category.
    pub per_category: BTreeMap<String, TrackingRow>,
    /// Mean over categories (counts summed).
    pub mean: TrackingRow,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// The result nearest to frame `i` (within 5 frames), searching outwards.
fn near(frames: &[Option<ObjectResult>], i: usize) -> Option<&ObjectResult> {
    (0..=5usize).find_map(|d| {
        [i.checked_sub(d), i.checked_add(d)]
            .into_iter()
            .flatten()
            .find_map(|j| frames.get(j).and_then(Option::as_ref))
    })
}

impl TrackingRow {
    fn of(tracks: &[&Track]) -> Self {
        let results: Vec<ObjectResult> = tracks
            .iter()
            .flat_map(|t| t.frames.iter().flatten().cloned())
            .collect();
        let table = AccuracyTable::new(&results, IouMode::Corrected);
        let finite: Vec<&ObjectResult> =
            results.iter().filter(|r| r.trans_cm.is_finite()).collect();
        let steps: Vec<(f64, f64)> = tracks
            .iter()
            .flat_map(|t| {
                let seen: Vec<&ObjectResult> = t
                    .frames
                    .iter()
                    .flatten()
                    .filter(|r| r.trans_cm.is_finite())
                    .collect();
                seen.windows(2)
                    .map(|w| {
                        (
                            (w[1].rot_deg - w[0].rot_deg).abs(),
                            (w[1].trans_cm - w[0].trans_cm).abs(),
                        )
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let kept: Vec<bool> = tracks
            .iter()
            .filter_map(|t| t.drift().map(|d| !d.drifted))
            .collect();
        Self {
            tracks: tracks.len(),
            frames: results.len(),
            accuracy: table.mean,
            flips: table.mean_flips,
            mean_error: (
                mean(finite.iter().map(|r| r.rot_deg)),
                mean(finite.iter().map(|r| r.trans_cm)),
            ),
            jitter: (
                mean(steps.iter().map(|s| s.0)),
                mean(steps.iter().map(|s| s.1)),
            ),
            reinitialisations: tracks.iter().map(|t| t.reinitialisations).sum(),
            no_drift_pct: (!kept.is_empty())
                .then(|| 100.0 * kept.iter().filter(|k| **k).count() as f64 / kept.len() as f64),
            ms_per_frame: mean(tracks.iter().flat_map(|t| t.ms.iter().copied())),
        }
    }

    /// The row's cells after its label, ` | `-separated: n, frames, the
    /// six accuracies, the flip share and the mug handle's error, errors,
    /// jitter, re-initialisations, no-drift share,
    /// ms per frame and (with `unit_ms`) units per frame.
    pub fn cells(&self, unit_ms: Option<f64>) -> String {
        let acc: Vec<String> = self.accuracy.iter().map(|v| format!("{v:.1}")).collect();
        format!(
            "{} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {:.1} | {}",
            self.tracks,
            self.frames,
            acc.join(" | "),
            self.flips.cells(),
            self.mean_error.0,
            self.mean_error.1,
            self.jitter.0,
            self.jitter.1,
            self.reinitialisations,
            self.no_drift_pct.map_or("".into(), |p| format!("{p:.0}")),
            self.ms_per_frame,
            unit_ms.map_or("".into(), |u| format!("{:.2}", self.ms_per_frame / u)),
        )
    }
}

/// Column names of [`TrackingRow::cells`].
pub const TRACKING_COLUMNS: [&str; 19] = [
    "tracks",
    "frames",
    "IoU25",
    "IoU50",
    "5°2cm",
    "5°5cm",
    "10°2cm",
    "10°5cm",
    "flip %",
    "mug handle° (n)",
    "rot°",
    "trans cm",
    "jitter°",
    "jitter cm",
    "re-inits",
    "no drift %",
    "ms/frame",
    "units/frame",
    "",
];

impl TrackingTable {
    /// The table of `tracks`.
    ///
    /// ```
    /// use universal6d_core::{Category, Sim3};
    /// use universal6d_eval::{IouMode, ObjectPose, ObjectResult, Track, TrackingTable};
    ///
    /// let gt = ObjectPose::new(Category::Laptop, Sim3::identity(), nalgebra::Vector3::repeat(0.5));
    /// let exact = ObjectResult::new(&gt, &gt, IouMode::Corrected);
    /// let track = Track {
    ///     id: "a".into(),
    ///     category: Category::Laptop,
    ///     frames: vec![Some(exact.clone()), None, Some(exact)],
    ///     reinitialisations: 0,
    ///     ms: vec![10.0, 20.0, 30.0],
    /// };
    /// let t = TrackingTable::new(&[track]);
    /// assert_eq!(t.mean.frames, 2);
    /// assert_eq!(t.mean.accuracy[5], 100.0);
    /// assert_eq!(t.mean.ms_per_frame, 20.0);
    /// // One step, from frame 0 to frame 2, of no change.
    /// assert_eq!(t.mean.jitter, (0.0, 0.0));
    /// ```
    pub fn new(tracks: &[Track]) -> Self {
        let mut groups: BTreeMap<String, Vec<&Track>> = BTreeMap::new();
        for t in tracks {
            groups
                .entry(t.category.name().to_string())
                .or_default()
                .push(t);
        }
        let per_category: BTreeMap<String, TrackingRow> = groups
            .iter()
            .map(|(c, ts)| (c.clone(), TrackingRow::of(ts)))
            .collect();
        let rows: Vec<&TrackingRow> = per_category.values().collect();
        let m = |f: &dyn Fn(&TrackingRow) -> f64| mean(rows.iter().map(|r| f(r)));
        let drift: Vec<f64> = rows.iter().filter_map(|r| r.no_drift_pct).collect();
        let mean_row = TrackingRow {
            tracks: tracks.len(),
            frames: rows.iter().map(|r| r.frames).sum(),
            accuracy: std::array::from_fn(|k| m(&|r| r.accuracy[k])),
            flips: FlipStats {
                flip_pct: m(&|r| r.flips.flip_pct),
                handle_median_deg: rows.iter().find_map(|r| r.flips.handle_median_deg),
            },
            mean_error: (m(&|r| r.mean_error.0), m(&|r| r.mean_error.1)),
            jitter: (m(&|r| r.jitter.0), m(&|r| r.jitter.1)),
            reinitialisations: rows.iter().map(|r| r.reinitialisations).sum(),
            no_drift_pct: (!drift.is_empty()).then(|| mean(drift.iter().copied())),
            ms_per_frame: mean(tracks.iter().flat_map(|t| t.ms.iter().copied())),
        };
        Self {
            per_category,
            mean: mean_row,
        }
    }
}

/// A sequence folder: `NNNN_color.png`, `NNNN_depth.png` and, optionally,
/// `NNNN_mask.png` (instance ids) per frame, `NNNN` any run of digits;
/// frames in numeric order.
#[derive(Debug, Clone)]
pub struct SequenceDir {
    dir: PathBuf,
    /// The frames' `NNNN` prefixes, in order.
    pub frames: Vec<String>,
}

impl SequenceDir {
    /// Lists the frames of `dir`.
    ///
    /// # Errors
    /// [`EvalError::Missing`] for a folder that does not exist, has no
    /// `*_color.png`, or lacks a colour image's depth.
    pub fn open(dir: &Path) -> Result<Self, EvalError> {
        let entries = std::fs::read_dir(dir).map_err(|_| EvalError::Missing {
            path: dir.to_path_buf(),
            hint:
                "no such sequence folder (it needs NNNN_color.png, NNNN_depth.png, NNNN_mask.png)"
                    .into(),
        })?;
        let mut frames: Vec<(u64, String)> = entries
            .filter_map(Result::ok)
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let stem = name.strip_suffix("_color.png")?;
                let n = (!stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()))
                    .then(|| stem.parse::<u64>().ok())??;
                Some((n, stem.to_string()))
            })
            .collect();
        frames.sort();
        if frames.is_empty() {
            return Err(EvalError::Missing {
                path: dir.to_path_buf(),
                hint: "no NNNN_color.png frames in this folder".into(),
            });
        }
        for (_, f) in &frames {
            let depth = dir.join(format!("{f}_depth.png"));
            if !depth.is_file() {
                return Err(EvalError::Missing {
                    path: depth,
                    hint: format!("frame {f} has a colour image but no depth"),
                });
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            frames: frames.into_iter().map(|(_, f)| f).collect(),
        })
    }

    /// Frame `i` as an RGB-D frame with intrinsics `k` (whose size must
    /// match the images) and depth in `depth_scale` metres per unit.
    ///
    /// # Errors
    /// Image read errors naming the file; a size mismatch.
    pub fn frame(&self, i: usize, k: Intrinsics, depth_scale: f32) -> Result<RgbdFrame, EvalError> {
        let f = self.name(i)?;
        let color = load_rgb(self.dir.join(format!("{f}_color.png")))?;
        let depth = load_depth(self.dir.join(format!("{f}_depth.png")), depth_scale)?;
        Ok(RgbdFrame::new(color, depth, k)?)
    }

    /// Width and height of the first frame's colour image.
    ///
    /// # Errors
    /// Image read errors naming the file.
    pub fn size(&self) -> Result<(u32, u32), EvalError> {
        Ok(load_rgb(self.dir.join(format!("{}_color.png", self.name(0)?)))?.size())
    }

    /// The mask of instance `id` in frame `i`: `None` when the frame has no
    /// mask file; an empty mask when the file does not hold `id`.
    ///
    /// # Errors
    /// Image read errors naming the file.
    pub fn mask(&self, i: usize, id: u8) -> Result<Option<Mask>, EvalError> {
        let p = self.dir.join(format!("{}_mask.png", self.name(i)?));
        if !p.is_file() {
            return Ok(None);
        }
        Ok(Some(load_instance_ids(&p)?.map(|v| *v == id)))
    }

    fn name(&self, i: usize) -> Result<&str, EvalError> {
        self.frames
            .get(i)
            .map(String::as_str)
            .ok_or_else(|| EvalError::Missing {
                path: self.dir.clone(),
                hint: format!("frame {i} of {}", self.frames.len()),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ObjectPose;
    use nalgebra::Vector3;
    use universal6d_core::Sim3;

    fn result(rot_deg: f64, cm: f64) -> ObjectResult {
        let gt = ObjectPose::new(Category::Camera, Sim3::identity(), Vector3::repeat(0.5));
        let mut r = ObjectResult::new(&gt, &gt, IouMode::Corrected);
        r.rot_deg = rot_deg;
        r.trans_cm = cm;
        r
    }

    #[test]
    fn jitter_drift_and_means_are_counted_as_defined() {
        // 12 frames: errors 1,3,1,3,... degrees and 0.5 cm; the last frame
        // 4 degrees (within the 2-degree slack of the 10th frame's 3).
        let mut frames: Vec<Option<ObjectResult>> = (0..12)
            .map(|i| Some(result(if i % 2 == 0 { 1.0 } else { 3.0 }, 0.5)))
            .collect();
        frames[11] = Some(result(4.0, 0.5));
        let a = Track {
            id: "a".into(),
            category: Category::Camera,
            frames: frames.clone(),
            reinitialisations: 1,
            ms: vec![2.0; 12],
        };
        // A drifting track: the last frame 6 degrees off.
        frames[11] = Some(result(6.0, 0.5));
        let b = Track {
            id: "b".into(),
            reinitialisations: 0,
            frames,
            ..a.clone()
        };
        // A steady track (a kept share of 2 in 3 tells "kept" from
        // "drifted"), of another category.
        let c = Track {
            id: "c".into(),
            category: Category::Can,
            frames: vec![Some(result(2.0, 1.0)); 12],
            reinitialisations: 0,
            ms: vec![2.0; 12],
        };
        assert!(!a.drift().unwrap().drifted);
        assert!(b.drift().unwrap().drifted);
        assert_eq!(b.drift().unwrap().late, (6.0, 0.5));
        let t = TrackingTable::new(&[a, b, c]);
        let row = &t.per_category["camera"];
        assert_eq!((row.tracks, row.frames, row.reinitialisations), (2, 24, 1));
        assert_eq!(row.no_drift_pct, Some(50.0));
        assert_eq!(t.per_category["can"].no_drift_pct, Some(100.0));
        // The mean of the categories' shares.
        assert_eq!(t.mean.no_drift_pct, Some(75.0));
        // Jitter: 10 steps of 2 degrees, then 1 -> 4 (a) and 1 -> 6 (b).
        assert!((row.jitter.0 - (20.0 + 3.0 + 20.0 + 5.0) / 22.0).abs() < 1e-12);
        assert_eq!(row.jitter.1, 0.0);
        // 5°2cm: every frame but b's last.
        assert!((row.accuracy[2] - 100.0 * 23.0 / 24.0).abs() < 1e-9);
        assert_eq!(t.per_category["can"].accuracy[2], 100.0);
    }

    #[test]
    fn flipped_frames_are_counted_per_category_and_averaged() {
        // A laptop track with 1 frame in 4 flipped (170 degrees), a can
        // track with none: 25 % and 0 %, mean 12.5 %.
        let laptop = Track {
            id: "l".into(),
            category: Category::Laptop,
            frames: [3.0, 170.0, 4.0, 2.0]
                .iter()
                .map(|d| Some(result(*d, 0.5)))
                .collect(),
            reinitialisations: 0,
            ms: vec![1.0; 4],
        };
        let can = Track {
            id: "c".into(),
            category: Category::Can,
            frames: vec![Some(result(1.0, 0.5)); 4],
            ..laptop.clone()
        };
        let t = TrackingTable::new(&[laptop, can]);
        assert_eq!(t.per_category["laptop"].flips.flip_pct, 25.0);
        assert_eq!(t.per_category["can"].flips.flip_pct, 0.0);
        assert_eq!(t.mean.flips.flip_pct, 12.5);
        assert_eq!(t.mean.flips.handle_median_deg, None);
        assert!(t.mean.cells(None).contains("| 12.5 |"));
    }

    #[test]
    fn a_sequence_folder_lists_frames_in_order_and_names_what_is_missing() {
        let dir = std::env::temp_dir().join(format!("u6d_seq_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let k = Intrinsics::new(10.0, 10.0, 2.0, 2.0, 4, 4).unwrap();
        let img = universal6d_core::Image::filled(4, 4, [9u8; 3]);
        let depth = universal6d_core::Image::filled(4, 4, 0.5f32);
        for f in ["10", "9", "0011"] {
            universal6d_core::io::save_rgb(&img, dir.join(format!("{f}_color.png"))).unwrap();
            universal6d_core::io::save_depth(&depth, dir.join(format!("{f}_depth.png")), 0.001)
                .unwrap();
        }
        let ids = universal6d_core::Image::from_fn(4, 4, |u, _| u as u8);
        universal6d_core::io::save_gray(&ids, dir.join("9_mask.png")).unwrap();
        let s = SequenceDir::open(&dir).unwrap();
        assert_eq!(s.frames, ["9", "10", "0011"]);
        assert_eq!(s.frame(2, k, 0.001).unwrap().depth().as_slice()[0], 0.5);
        assert_eq!(s.mask(0, 2).unwrap().unwrap().count(), 4);
        assert!(s.mask(1, 2).unwrap().is_none());
        assert!(s.frame(3, k, 0.001).is_err());
        std::fs::remove_file(dir.join("10_depth.png")).unwrap();
        let e = SequenceDir::open(&dir).unwrap_err().to_string();
        assert!(e.contains("10_depth.png") && e.contains("no depth"), "{e}");
        assert!(SequenceDir::open(&dir.join("nope")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
