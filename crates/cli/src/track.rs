//! Tracking commands: `track` (a sequence folder), `synth sequence` (write
//! a generated one) and `bench tracking` (the tracker against the
//! per-frame estimator on generated sequences).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::ValueEnum;
use nalgebra::Point3;
use serde::Serialize;
use universal6d_core::io::{save_depth, save_gray, save_rgb};
use universal6d_core::{Category, Image, Intrinsics, RgbImage, Sim3};
use universal6d_eval::records::{PoseRecord, TrackFrameRecord, TrackTimingsRecord};
use universal6d_eval::{
    IouMode, ObjectPose, ObjectResult, SequenceDir, TRACKING_COLUMNS, Track, TrackingRow,
    TrackingTable, trivial_baseline,
};
use universal6d_pipeline::{
    CameraMotion, Estimator, ForwardUnit, ReferenceModel, TrackState, TrackStatus, Tracker,
    TrackerConfig,
};
use universal6d_synth::{Sequence, SequenceConfig, reference_instance};

use crate::overlay::{GREEN, RED, draw_box};
use crate::records::{check_writable, write_json};
use crate::report::{Progress, peak_rss_mb};
use crate::rows::{Coarse, backend, estimator, load_reference, refinement};
use crate::runner::parse_intrinsics;
use crate::{CliError, MethodArgs, TrackerArgs};

/// Which frames' masks the tracker is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MaskUse {
    /// The first frame's only: later masks are projected from the tracker's
    /// own estimate (what a robot with one detection has).
    First,
    /// Every frame's (a mask file missing for a frame: none that frame).
    All,
}

/// The tracker's settings from the command line.
fn tracker_config(t: &TrackerArgs) -> TrackerConfig {
    let mut c = TrackerConfig::default();
    c.seen_surface = !t.no_seen_surface;
    c.constant_velocity = t.velocity;
    c.shape_frames = t.shape_frames;
    c.ego_motion = !t.no_ego_motion;
    if let Some(w) = t.reference_weight {
        c.reference_weight = w;
    }
    if let Some(n) = t.track_points {
        c.max_points = n;
    }
    if let Some(k) = t.second_look {
        c.second_look = k;
    }
    if let Some(k) = t.third_look {
        c.third_look = k;
    }
    c
}

/// Box colour of a re-initialised frame in the strip.
const AMBER: [u8; 3] = [250, 170, 20];
/// Box colour of a hidden or lost frame in the strip.
const GREY: [u8; 3] = [150, 150, 150];

fn status_name(s: TrackStatus) -> &'static str {
    match s {
        TrackStatus::Initialised => "initialised",
        TrackStatus::Tracked => "tracked",
        TrackStatus::Reinitialised => "reinitialised",
        TrackStatus::Hidden => "hidden",
        _ => "lost",
    }
}

fn status_colour(s: TrackStatus) -> [u8; 3] {
    match s {
        TrackStatus::Initialised | TrackStatus::Tracked => GREEN,
        TrackStatus::Reinitialised => AMBER,
        _ => GREY,
    }
}

/// Half size, each pixel the mean of a 2 x 2 block.
fn half(img: &RgbImage) -> RgbImage {
    let (w, h) = ((img.width() / 2).max(1), (img.height() / 2).max(1));
    RgbImage::from_fn(w, h, |x, y| {
        let mut acc = [0u32; 3];
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let p = img
                .get(
                    (2 * x + dx).min(img.width() - 1),
                    (2 * y + dy).min(img.height() - 1),
                )
                .copied()
                .unwrap_or([0; 3]);
            for c in 0..3 {
                acc[c] += u32::from(p[c]);
            }
        }
        acc.map(|v| (v / 4) as u8)
    })
}

/// The strip picture: tiles of equal size, `per_row` to a row, with a
/// 4-pixel white margin.
fn tile(tiles: &[RgbImage], per_row: usize) -> RgbImage {
    let Some(first) = tiles.first() else {
        return RgbImage::filled(1, 1, [255; 3]);
    };
    let (tw, th) = first.size();
    let per_row = per_row.clamp(1, tiles.len());
    let rows = tiles.len().div_ceil(per_row);
    let m = 4u32;
    let w = per_row as u32 * (tw + m) + m;
    let h = rows as u32 * (th + m) + m;
    RgbImage::from_fn(w, h, |x, y| {
        let (cx, cy) = (
            x.saturating_sub(m) / (tw + m),
            y.saturating_sub(m) / (th + m),
        );
        let (ox, oy) = (
            x.saturating_sub(m) % (tw + m),
            y.saturating_sub(m) % (th + m),
        );
        let i = cy as usize * per_row + cx as usize;
        if x < m || y < m || ox >= tw || oy >= th || i >= tiles.len() {
            return [255; 3];
        }
        tiles[i].get(ox, oy).copied().unwrap_or([255; 3])
    })
}

/// One strip tile: the frame with boxes, at half size.
fn strip_tile(
    color: &RgbImage,
    k: &Intrinsics,
    boxes: &[(&Sim3, &nalgebra::Vector3<f64>, [u8; 3])],
) -> RgbImage {
    let mut img = color.clone();
    for (pose, extents, c) in boxes {
        draw_box(&mut img, pose, extents, k, *c);
    }
    half(&img)
}

fn frame_record(
    name: &str,
    category: &Category,
    s: &TrackState,
    mask_given: bool,
) -> TrackFrameRecord {
    TrackFrameRecord {
        frame: s.frame,
        name: name.to_string(),
        category: category.name().to_string(),
        status: status_name(s.status).to_string(),
        pose: PoseRecord::new(&s.pose),
        extents: s.extents.into(),
        agreement: s.agreement,
        visible: s.visible,
        mask_given,
        reinitialisations: s.reinitialisations,
        timings_ms: TrackTimingsRecord {
            total: s.timings.total_ms,
            estimate: s.timings.estimate_ms,
        },
        warnings: s.warnings.iter().map(ToString::to_string).collect(),
    }
}

/// Inputs of `universal6d track`.
pub struct TrackInputs {
    /// The sequence folder.
    pub frames: PathBuf,
    /// Reference mesh.
    pub reference: PathBuf,
    /// Category name.
    pub category: String,
    /// `fx,fy,cx,cy`.
    pub intrinsics: String,
    /// Metres per depth unit.
    pub depth_scale: f64,
    /// Instance id of the object in the masks.
    pub mask_id: u8,
    /// Which masks to use.
    pub masks: MaskUse,
    /// Output folder.
    pub output: PathBuf,
    /// Every k-th frame goes into the strip picture.
    pub strip_every: usize,
}

/// `universal6d track`: one object over a sequence folder; one JSON per
/// frame, `strip.png` (every k-th frame with its box: green tracked,
/// amber re-initialised, grey hidden or lost) and a summary.
pub fn track(a: &TrackInputs, t: &TrackerArgs, m: &MethodArgs) -> Result<(), CliError> {
    if !(a.depth_scale.is_finite() && a.depth_scale > 0.0) {
        return Err(CliError(format!(
            "--depth-scale {}: must be a positive number of metres per depth unit",
            a.depth_scale
        )));
    }
    if a.strip_every == 0 {
        return Err(CliError("--strip-every must be at least 1".into()));
    }
    let seq = SequenceDir::open(&a.frames)?;
    check_writable(&a.output.join("strip.png"))?;
    let category: Category = a
        .category
        .parse()
        .unwrap_or(Category::Other(a.category.clone()));
    let (w, h) = seq.size()?;
    let k = parse_intrinsics(&a.intrinsics, w, h)?;
    let mask0 = seq.mask(0, a.mask_id)?.ok_or_else(|| {
        CliError(format!(
            "{}: the first frame needs a mask ({}_mask.png with instance id {})",
            a.frames.display(),
            seq.frames[0],
            a.mask_id
        ))
    })?;
    if mask0.count() == 0 {
        return Err(CliError(format!(
            "{}/{}_mask.png: no pixel has instance id {} (--mask-id)",
            a.frames.display(),
            seq.frames[0],
            a.mask_id
        )));
    }
    let mesh = load_reference(&a.reference)?;
    let (ex, label) = backend(m)?;
    let est = Arc::new(estimator(&ex, m, Coarse::of(m), refinement(m)?)?);
    eprintln!("features: {label}");
    let unit = est.forward_unit(3)?;
    let reference = est
        .reference(mesh, category.clone())
        .map_err(|e| CliError(format!("{}: {e}", a.reference.display())))?;
    let mut tracker = Tracker::new(est.clone(), reference).with_config(tracker_config(t))?;
    let progress = Progress::new(seq.frames.len());
    let mut tiles = Vec::new();
    let mut ms = Vec::new();
    let mut counts = [0usize; 5];
    for (i, name) in seq.frames.iter().enumerate() {
        let frame = seq.frame(i, k, a.depth_scale as f32)?;
        let mask = match (i, a.masks) {
            (0, _) => Some(mask0.clone()),
            (_, MaskUse::All) => seq.mask(i, a.mask_id)?,
            (_, MaskUse::First) => None,
        };
        let s = tracker
            .track(&frame, mask.as_ref())
            .map_err(|e| CliError(format!("frame {name}: {e}")))?;
        for w in &s.warnings {
            eprintln!("warning: frame {name}: {w}");
        }
        counts[match s.status {
            TrackStatus::Initialised => 0,
            TrackStatus::Tracked => 1,
            TrackStatus::Reinitialised => 2,
            TrackStatus::Hidden => 3,
            _ => 4,
        }] += 1;
        ms.push(s.timings.total_ms);
        write_json(
            &a.output.join(format!("{name}.json")),
            &frame_record(name, &category, &s, mask.is_some()),
        )?;
        if i % a.strip_every == 0 {
            tiles.push(strip_tile(
                frame.color(),
                &k,
                &[(&s.pose, &s.extents, status_colour(s.status))],
            ));
        }
        progress.tick(i + 1, &format!("frame {name} {}", status_name(s.status)));
    }
    save_rgb(&tile(&tiles, 5), a.output.join("strip.png"))?;
    let later: Vec<f64> = ms.iter().skip(1).copied().collect();
    let per = later.iter().sum::<f64>() / later.len().max(1) as f64;
    println!(
        "{} frames: {} initialised, {} tracked, {} re-initialised, {} hidden, {} lost",
        ms.len(),
        counts[0],
        counts[1],
        counts[2],
        counts[3],
        counts[4]
    );
    println!(
        "first frame {:.0} ms; later frames {per:.1} ms = {:.2} units each (unit: one {} forward at 224 px, {:.1} ms)",
        ms.first().copied().unwrap_or(0.0),
        unit.units(per),
        unit.backend,
        unit.ms
    );
    println!(
        "wrote {}/NNNN.json and {}",
        a.output.display(),
        a.output.join("strip.png").display()
    );
    Ok(())
}

/// `sequence.json` of `synth sequence`.
#[derive(Serialize)]
struct SequenceMeta {
    seed: u64,
    frames: usize,
    fps: f64,
    /// `fx,fy,cx,cy` in the OpenCV convention, for `--intrinsics`.
    intrinsics: String,
    width: u32,
    height: u32,
    depth_scale: f64,
    objects: Vec<SequenceObject>,
}

#[derive(Serialize)]
struct SequenceObject {
    id: String,
    mask_id: u8,
    category: String,
}

/// One object of a frame in `gt.json`.
#[derive(Serialize)]
struct GtObject {
    id: String,
    mask_id: u8,
    category: String,
    #[serde(flatten)]
    pose: PoseRecord,
    extents: [f64; 3],
    handle_visible: bool,
}

#[derive(Serialize)]
struct GtFrame {
    frame: usize,
    objects: Vec<GtObject>,
}

/// Instance id of object `q<seed>_<i>`: `i + 1`.
fn mask_id(id: &str) -> u8 {
    let i: usize = id
        .rsplit('_')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    u8::try_from(i + 1).unwrap_or(u8::MAX)
}

fn opencv(k: &Intrinsics) -> String {
    format!("{},{},{},{}", k.fx, k.fy, k.cx - 0.5, k.cy - 0.5)
}

/// `universal6d synth sequence`: a generated sequence as a folder `track`
/// reads (`NNNN_color.png`, `NNNN_depth.png` in millimetres,
/// `NNNN_mask.png` with instance id `i + 1` for object `q<seed>_<i>`),
/// with `gt.json` (every frame's objects and poses) and `sequence.json`.
pub fn synth_sequence(seed: u64, frames: usize, output: &Path) -> Result<(), CliError> {
    let mut cfg = SequenceConfig::default();
    cfg.frames = frames;
    let seq = Sequence::new(seed, &cfg)?;
    check_writable(&output.join("sequence.json"))?;
    let k = cfg.scene.intrinsics;
    let progress = Progress::new(frames);
    let mut gt = Vec::with_capacity(frames);
    let mut seen: Vec<SequenceObject> = Vec::new();
    for i in 0..frames {
        let f = seq.frame(i)?;
        let name = format!("{i:04}");
        save_rgb(f.frame.color(), output.join(format!("{name}_color.png")))?;
        save_depth(
            f.frame.depth(),
            output.join(format!("{name}_depth.png")),
            0.001,
        )?;
        let mut ids = Image::filled(k.width, k.height, 0u8);
        for o in &f.objects {
            let id = mask_id(&o.id);
            for (p, m) in ids.as_mut_slice().iter_mut().zip(o.mask.as_slice()) {
                if *m {
                    *p = id;
                }
            }
            if !seen.iter().any(|s| s.id == o.id) {
                seen.push(SequenceObject {
                    id: o.id.clone(),
                    mask_id: id,
                    category: o.category.name().to_string(),
                });
            }
        }
        save_gray(&ids, output.join(format!("{name}_mask.png")))?;
        gt.push(GtFrame {
            frame: i,
            objects: f
                .objects
                .iter()
                .map(|o| GtObject {
                    id: o.id.clone(),
                    mask_id: mask_id(&o.id),
                    category: o.category.name().to_string(),
                    pose: PoseRecord::new(&o.pose),
                    extents: o.extents.into(),
                    handle_visible: o.handle_visible,
                })
                .collect(),
        });
        progress.tick(i + 1, &format!("frame {name}"));
    }
    seen.sort_by_key(|s| s.mask_id);
    write_json(&output.join("gt.json"), &gt)?;
    write_json(
        &output.join("sequence.json"),
        &SequenceMeta {
            seed,
            frames,
            fps: cfg.fps,
            intrinsics: opencv(&k),
            width: k.width,
            height: k.height,
            depth_scale: 0.001,
            objects: seen,
        },
    )?;
    println!(
        "wrote {frames} frames to {} (track an object with --intrinsics {} --mask-id <id>; ids in sequence.json)",
        output.display(),
        opencv(&k)
    );
    Ok(())
}

/// Settings of `bench tracking`.
pub struct BenchTracking {
    /// First sequence's seed.
    pub seed: u64,
    /// Sequences.
    pub sequences: u64,
    /// Frames per sequence.
    pub frames: usize,
    /// The per-frame estimator runs on every k-th frame.
    pub baseline_every: usize,
    /// Give the trackers the sequence's exact camera motion.
    pub exact_camera_motion: bool,
    /// Masks given to the tracker.
    pub masks: MaskUse,
    /// Strip picture of the first sequence, when given.
    pub strip: Option<PathBuf>,
    /// List every track.
    pub per_track: bool,
}

/// Per-frame errors of one method on one object.
struct Series {
    id: String,
    category: Category,
    frames: Vec<Option<ObjectResult>>,
    reinitialisations: usize,
    ms: Vec<f64>,
    /// What the track listing shows beyond the [`Track`] (the tracker's
    /// series only).
    stats: TrackStats,
}

impl Series {
    fn new(id: &str, category: &Category, frames: usize) -> Self {
        Self {
            id: id.to_string(),
            category: category.clone(),
            frames: vec![None; frames],
            reinitialisations: 0,
            ms: Vec::new(),
            stats: TrackStats::default(),
        }
    }

    fn into_track(self) -> Track {
        Track {
            id: self.id,
            category: self.category,
            frames: self.frames,
            reinitialisations: self.reinitialisations,
            ms: self.ms,
        }
    }
}

fn row(label: &str, r: &TrackingRow, unit: &ForwardUnit) -> String {
    format!("| {label} | {} |\n", r.cells(Some(unit.ms)))
}

fn header(first: &str) -> String {
    let cols = &TRACKING_COLUMNS[..TRACKING_COLUMNS.len() - 1];
    format!(
        "| {first} | {} |\n|---|{}\n",
        cols.join(" | "),
        "---|".repeat(cols.len())
    )
}

/// `universal6d bench tracking`: every object visible in a generated
/// sequence's first frame is tracked from its (perturbed) mask there; the
/// per-frame estimator (from scratch, with each frame's mask) and the
/// trivial baseline run on every k-th frame. Prints the tracking table,
/// trivial baseline first, per category and the mean.
pub fn bench_tracking(b: &BenchTracking, t: &TrackerArgs, m: &MethodArgs) -> Result<(), CliError> {
    if b.sequences == 0 || b.frames == 0 || b.baseline_every == 0 {
        return Err(CliError(
            "--sequences, --frames and --baseline-every must be at least 1".into(),
        ));
    }
    let (ex, label) = backend(m)?;
    let est = Arc::new(estimator(&ex, m, Coarse::of(m), refinement(m)?)?);
    let mut units = vec![est.forward_unit(5)?];
    let mut references: Vec<(Category, Arc<ReferenceModel>)> = Vec::new();
    let mut reference = |c: &Category, est: &Estimator| -> Result<Arc<ReferenceModel>, CliError> {
        if let Some((_, r)) = references.iter().find(|(k, _)| k == c) {
            return Ok(r.clone());
        }
        let r = Arc::new(est.reference(reference_instance(c, 0)?, c.clone())?);
        references.push((c.clone(), r.clone()));
        Ok(r)
    };
    let mut cfg = SequenceConfig::default();
    cfg.frames = b.frames;
    let mut tracked: Vec<Track> = Vec::new();
    let mut scratch: Vec<Track> = Vec::new();
    let mut trivial: Vec<Track> = Vec::new();
    let mut listing: Vec<(u64, TrackStats)> = Vec::new();
    // Per sequence: the error of the camera motion the trackers were given.
    let mut motion_lines: Vec<String> = Vec::new();
    let progress = Progress::new(b.sequences as usize * b.frames);
    let mut tiles = Vec::new();
    let wall = Instant::now();
    for (q, seed) in (b.seed..b.seed.saturating_add(b.sequences)).enumerate() {
        let seq = Sequence::new(seed, &cfg)?;
        let first = seq.frame(0)?;
        let mut objects = Vec::new();
        let turning = seq.turning_object();
        for o in &first.objects {
            let r = reference(&o.category, &est)?;
            objects.push((
                o.id.clone(),
                o.category.clone(),
                Tracker::new(est.clone(), r.clone()).with_config(tracker_config(t))?,
                r,
                Series::new(&o.id, &o.category, b.frames),
                Series::new(&o.id, &o.category, b.frames),
                Series::new(&o.id, &o.category, b.frames),
            ));
        }
        // One measure of the camera's motion for all the objects in view.
        let config = tracker_config(t);
        let mut ego = CameraMotion::new(config.ego_points);
        let mut motion_errors = MotionErrors::default();
        for i in 0..b.frames {
            let f = if i == 0 { first.clone() } else { seq.frame(i)? };
            let t0 = Instant::now();
            let motion = if b.exact_camera_motion {
                motion_errors.exact(&f)
            } else if config.ego_motion {
                ego.update(&f.frame)
            } else {
                Sim3::identity()
            };
            // Shared by the objects: each frame's time carries its share.
            let motion_ms = t0.elapsed().as_secs_f64() * 1e3 / objects.len().max(1) as f64;
            motion_errors.add(i, &motion, &f);
            let mut boxes = Vec::new();
            for (id, category, tracker, r, tr, sc, tv) in &mut objects {
                let gt = f.objects.iter().find(|o| &o.id == id);
                let mask = match (i, b.masks) {
                    (0, _) | (_, MaskUse::All) => gt.map(|o| &o.mask),
                    (_, MaskUse::First) => None,
                };
                let t0 = Instant::now();
                let s = tracker.track_moved(&f.frame, mask, &motion)?;
                tr.ms.push(t0.elapsed().as_secs_f64() * 1e3 + motion_ms);
                tr.reinitialisations = s.reinitialisations;
                tr.stats.add(i, &s);
                let Some(gt) = gt else { continue };
                let mut truth = ObjectPose::new(category.clone(), gt.pose, gt.extents);
                truth.handle_visible = gt.handle_visible;
                let result =
                    |pose: &ObjectPose| ObjectResult::new(&truth, pose, IouMode::Corrected);
                tr.frames[i] = Some(result(&ObjectPose::new(
                    category.clone(),
                    s.pose,
                    s.extents,
                )));
                if q == 0 && b.strip.is_some() && i % 10 == 0 {
                    boxes.push((gt.pose, gt.extents, RED));
                    boxes.push((s.pose, s.extents, status_colour(s.status)));
                }
                if i % b.baseline_every == 0 {
                    let t = Instant::now();
                    sc.frames[i] = Some(match est.estimate(&f.frame, &gt.mask, r) {
                        Ok(e) => result(&ObjectPose::new(category.clone(), e.pose, e.extents)),
                        Err(_) => ObjectResult::miss(&truth),
                    });
                    sc.ms.push(t.elapsed().as_secs_f64() * 1e3);
                    tv.frames[i] = Some(match trivial_baseline(&f.frame, &gt.mask, category) {
                        Ok(p) => result(&p),
                        Err(_) => ObjectResult::miss(&truth),
                    });
                }
            }
            if !boxes.is_empty() {
                let refs: Vec<(&Sim3, &nalgebra::Vector3<f64>, [u8; 3])> =
                    boxes.iter().map(|(p, e, c)| (p, e, *c)).collect();
                tiles.push(strip_tile(f.frame.color(), f.frame.intrinsics(), &refs));
            }
            progress.tick(q * b.frames + i + 1, &format!("sequence {seed} frame {i}"));
        }
        motion_lines.push(format!("| {seed} | {} |", motion_errors.cells()));
        for (_, _, _, _, mut tr, sc, tv) in objects {
            tr.stats.turns = turning.as_deref() == Some(tr.id.as_str());
            listing.push((seed, tr.stats.clone()));
            tracked.push(tr.into_track());
            scratch.push(sc.into_track());
            trivial.push(tv.into_track());
        }
    }
    units.push(est.forward_unit(5)?);
    let unit = ForwardUnit::mean(&units).unwrap_or_else(|| units[0].clone());
    if let Some(p) = &b.strip {
        save_rgb(&tile(&tiles, 5), p)?;
    }
    let tables = [
        ("trivial baseline", TrackingTable::new(&trivial)),
        (
            "per-frame estimator, from scratch",
            TrackingTable::new(&scratch),
        ),
        ("tracker", TrackingTable::new(&tracked)),
        (
            "tracker, on the per-frame estimator's frames",
            TrackingTable::new(
                &tracked
                    .iter()
                    .map(|t| t.every(b.baseline_every))
                    .collect::<Vec<_>>(),
            ),
        ),
    ];
    println!(
        "tracking benchmark: {} sequences of {} frames from seed {}, features {label}, masks {}, \
         per-frame estimator and trivial baseline on every {} frame(s); camera motion {}; tracker: {:?}",
        b.sequences,
        b.frames,
        b.seed,
        match b.masks {
            MaskUse::First => "first frame only",
            MaskUse::All => "every frame",
        },
        b.baseline_every,
        if b.exact_camera_motion {
            "exact (oracle)"
        } else if tracker_config(t).ego_motion {
            "measured from the depth"
        } else {
            "not used"
        },
        tracker_config(t)
    );
    println!(
        "unit: one {} forward at 224 px = {:.1} ms (mean of the start and the end of the run)\n",
        unit.backend, unit.ms
    );
    let mut s = header("method (mean of categories)");
    for (l, t) in &tables {
        s += &row(l, &t.mean, &unit);
    }
    println!("{s}");
    let mut s = header("category / method");
    for c in tables[2].1.per_category.keys() {
        for (l, t) in &tables {
            if let Some(r) = t.per_category.get(c) {
                s += &row(&format!("{c}: {l}"), r, &unit);
            }
        }
    }
    println!("{s}");
    println!(
        "rot°/trans cm: mean per-frame errors; jitter: mean change of the error from one evaluated frame to the next \
         (the per-frame rows are measured {} frames apart); no drift: share of tracks whose last-frame error is within \
         2° and 1 cm of their 10th frame's; ms/frame of the tracker includes its first-frame estimate and re-initialisations.",
        b.baseline_every
    );
    let tracked_frames: Vec<f64> = tracked
        .iter()
        .flat_map(|t| t.ms.iter().skip(1).copied())
        .collect();
    let per = tracked_frames.iter().sum::<f64>() / tracked_frames.len().max(1) as f64;
    // The table's no-drift share is the mean of the categories'; this is
    // the share of all tracks.
    let drifts: Vec<bool> = tracked
        .iter()
        .filter_map(|t| t.drift().map(|d| d.drifted))
        .collect();
    let steady = drifts.iter().filter(|d| !**d).count();
    println!(
        "tracker, frames after the first: {per:.1} ms = {:.2} units per object-frame; \
         no drift on {steady} of {} tracks ({:.1} %); wall {:.0} s{}",
        unit.units(per),
        drifts.len(),
        100.0 * steady as f64 / drifts.len().max(1) as f64,
        wall.elapsed().as_secs_f64(),
        peak_rss_mb().map_or(String::new(), |r| format!("; peak RSS {r:.0} MB"))
    );
    if b.per_track {
        println!("\n{}", track_listing(&tracked, &listing));
        println!(
            "camera motion given to the trackers against the exact one:\n\n{}",
            motion_table(&motion_lines)
        );
    }
    if let Some(p) = &b.strip {
        println!(
            "strip of sequence {} (every 10th frame; red truth, green tracked, amber re-initialised, grey hidden/lost): {}",
            b.seed,
            p.display()
        );
    }
    Ok(())
}

/// The table of [`MotionErrors::cells`] lines.
fn motion_table(lines: &[String]) -> String {
    format!(
        "turn error (degrees), and how far the motion moves the objects' centres from where the exact motion \
         does (cm), per frame; and the whole sequence's motion, composed from the measured ones, against the \
         exact one\n\n\
         | sequence | mean° | worst° | mean cm | worst cm | worst frame | frames over 1° or 1 cm | whole sequence° | whole sequence cm |\n\
         |---|---|---|---|---|---|---|---|---|\n{}",
        lines.join("\n")
    )
}

/// `universal6d bench camera-motion`: [`CameraMotion`] over generated
/// sequences against their exact motion.
pub fn bench_camera_motion(
    seed: u64,
    sequences: u64,
    frames: usize,
    points: usize,
) -> Result<(), CliError> {
    if sequences == 0 || frames < 2 {
        return Err(CliError(
            "--sequences must be at least 1 and --frames at least 2".into(),
        ));
    }
    let mut cfg = SequenceConfig::default();
    cfg.frames = frames;
    let progress = Progress::new(sequences as usize * frames);
    let wall = Instant::now();
    let mut lines = Vec::new();
    let mut all = MotionErrors::default();
    let mut fit_ms = 0.0;
    for (q, s) in (seed..seed.saturating_add(sequences)).enumerate() {
        let seq = Sequence::new(s, &cfg)?;
        let mut ego = CameraMotion::new(points);
        let mut errors = MotionErrors::default();
        for i in 0..frames {
            let f = seq.frame(i)?;
            let t = Instant::now();
            let motion = ego.update(&f.frame);
            fit_ms += t.elapsed().as_secs_f64() * 1e3;
            errors.add(i, &motion, &f);
            progress.tick(q * frames + i + 1, &format!("sequence {s} frame {i}"));
        }
        lines.push(format!("| {s} | {} |", errors.cells()));
        let over: Vec<String> = errors
            .frames
            .iter()
            .filter(|f| f.1 > 1.0 || f.2 > 1.0)
            .map(|f| format!("{} ({:.2}°, {:.1} cm)", f.0, f.1, f.2))
            .collect();
        if !over.is_empty() {
            eprintln!("sequence {s}, frames over 1° or 1 cm: {}", over.join(", "));
        }
        all.ends.push(errors.end());
        all.frames.extend(errors.frames);
    }
    lines.push(format!("| all | {} |", all.cells()));
    println!(
        "camera motion ({points} depth points a frame) over {sequences} sequences of {frames} frames from seed {seed}: {}",
        motion_table(&lines)
    );
    println!(
        "{:.1} ms per fit; wall {:.0} s",
        fit_ms / (sequences as f64 * frames as f64),
        wall.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Errors of a sequence's camera motion against the exact one.
#[derive(Default)]
struct MotionErrors {
    /// Per frame after the first: the turn error (degrees) and the mean
    /// distance (cm) between where the two motions carry the objects.
    frames: Vec<(usize, f64, f64)>,
    /// The last frame's world-to-camera.
    last: Option<Sim3>,
    /// The first frame's world-to-camera, and its objects' centres (in
    /// that camera).
    first: Option<(Sim3, Vec<Point3<f64>>)>,
    /// The measured motions composed from the first frame to the last.
    composed: Sim3,
    /// Of several sequences pooled: their [`MotionErrors::end`]s.
    ends: Vec<(f64, f64)>,
}

impl MotionErrors {
    /// The generator's exact camera motion from the last frame added into
    /// `f` (the identity before the first).
    fn exact(&self, f: &universal6d_synth::SequenceFrame) -> Sim3 {
        self.last.map_or(Sim3::identity(), |b| {
            f.world_to_camera.compose(&b.inverse())
        })
    }

    /// Frame `frame`'s `motion` against the exact one: where it carries
    /// the objects seen in the last frame, against where the exact motion
    /// does. The first frame only starts the sequence.
    fn add(&mut self, frame: usize, motion: &Sim3, f: &universal6d_synth::SequenceFrame) {
        if let Some(before) = self.last {
            let exact = self.exact(f);
            let to_world = f.world_to_camera.inverse();
            let centres: Vec<Point3<f64>> = f
                .objects
                .iter()
                .map(|o| before.apply(&to_world.apply(&Point3::from(o.pose.translation))))
                .collect();
            let cm = centres
                .iter()
                .map(|c| (motion.apply(c) - exact.apply(c)).norm() * 100.0)
                .sum::<f64>()
                / centres.len().max(1) as f64;
            self.frames
                .push((frame, motion.rotation_angle_deg(&exact), cm));
            self.composed = motion.compose(&self.composed);
        } else {
            let centres = f
                .objects
                .iter()
                .map(|o| Point3::from(o.pose.translation))
                .collect();
            self.first = Some((f.world_to_camera, centres));
            self.composed = Sim3::identity();
        }
        self.last = Some(f.world_to_camera);
    }

    /// The whole sequence's motion, composed from the measured ones,
    /// against the exact one: its turn error (degrees) and how far it
    /// carries the first frame's objects from where the exact one does
    /// (cm, mean).
    fn end(&self) -> (f64, f64) {
        match (&self.first, &self.last) {
            (Some((w0, centres)), Some(w1)) => {
                let exact = w1.compose(&w0.inverse());
                let cm = centres
                    .iter()
                    .map(|c| (self.composed.apply(c) - exact.apply(c)).norm() * 100.0)
                    .sum::<f64>()
                    / centres.len().max(1) as f64;
                (self.composed.rotation_angle_deg(&exact), cm)
            }
            _ => (0.0, 0.0),
        }
    }

    fn cells(&self) -> String {
        let n = self.frames.len().max(1) as f64;
        let mean = |k: fn(&(usize, f64, f64)) -> f64| self.frames.iter().map(k).sum::<f64>() / n;
        let worst = self
            .frames
            .iter()
            .max_by(|a, b| (a.1 + a.2).total_cmp(&(b.1 + b.2)));
        let over = self
            .frames
            .iter()
            .filter(|f| f.1 > 1.0 || f.2 > 1.0)
            .count();
        let (end_deg, end_cm) = if self.ends.is_empty() {
            self.end()
        } else {
            let n = self.ends.len() as f64;
            self.ends
                .iter()
                .fold((0.0, 0.0), |(a, b), e| (a + e.0 / n, b + e.1 / n))
        };
        format!(
            "{:.2} | {:.2} | {:.2} | {:.2} | {} | {over} | {end_deg:.2} | {end_cm:.2}",
            mean(|f| f.1),
            self.frames.iter().map(|f| f.1).fold(0.0, f64::max),
            mean(|f| f.2),
            self.frames.iter().map(|f| f.2).fold(0.0, f64::max),
            worst.map_or(String::new(), |w| w.0.to_string()),
        )
    }
}

/// What the track listing shows of a track beyond its [`Track`].
#[derive(Clone)]
struct TrackStats {
    /// Frames the tracker reported the object hidden, and lost.
    hidden: usize,
    lost: usize,
    /// The first frame it started again from scratch.
    first_reinit: Option<usize>,
    /// The depth agreement of the first frame's estimate, and the lowest
    /// of the tracked frames'.
    agreement: (f64, f64),
    /// Whether the object turns on the table in its sequence.
    turns: bool,
}

impl Default for TrackStats {
    fn default() -> Self {
        Self {
            hidden: 0,
            lost: 0,
            first_reinit: None,
            agreement: (f64::NAN, f64::INFINITY),
            turns: false,
        }
    }
}

impl TrackStats {
    /// Counts frame `i`'s state.
    fn add(&mut self, i: usize, s: &TrackState) {
        match s.status {
            TrackStatus::Initialised => self.agreement.0 = s.agreement,
            TrackStatus::Tracked => self.agreement.1 = self.agreement.1.min(s.agreement),
            TrackStatus::Hidden => self.hidden += 1,
            TrackStatus::Lost => self.lost += 1,
            TrackStatus::Reinitialised => {
                self.first_reinit.get_or_insert(i);
            }
            _ => {}
        }
    }
}

/// One line per tracked track: its sequence, id and category, its errors
/// at the 10th and the last frame (the drift check), re-initialisations
/// (and the first one's frame), hidden and lost frames, and the depth
/// agreement of the first estimate and the lowest of a tracked frame.
fn track_listing(tracks: &[Track], listing: &[(u64, TrackStats)]) -> String {
    let mut s = String::from(
        "| sequence | object | category | turns | rot° @10 | cm @10 | rot° last | cm last | drifted | re-inits (first) | hidden | lost | agreement first / lowest tracked |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (t, (seed, l)) in tracks.iter().zip(listing) {
        let (early, late, drifted) =
            t.drift()
                .map_or(("|".to_string(), "|".to_string(), ""), |d| {
                    (
                        format!("{:.1} | {:.1}", d.early.0, d.early.1),
                        format!("{:.1} | {:.1}", d.late.0, d.late.1),
                        if d.drifted { "yes" } else { "no" },
                    )
                });
        let first = l.first_reinit.map_or(String::new(), |f| format!(" ({f})"));
        s += &format!(
            "| {} | {} | {} | {} | {early} | {late} | {drifted} | {}{first} | {} | {} | {:.2} / {:.2} |\n",
            seed,
            t.id,
            t.category,
            if l.turns { "yes" } else { "no" },
            t.reinitialisations,
            l.hidden,
            l.lost,
            l.agreement.0,
            l.agreement.1
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_are_laid_out_in_rows_with_margins() {
        let a = RgbImage::filled(6, 4, [10, 20, 30]);
        let t = tile(&[a.clone(), a.clone(), a], 2);
        // 2 per row, 2 rows: (6 + 4) * 2 + 4 by (4 + 4) * 2 + 4.
        assert_eq!(t.size(), (24, 20));
        assert_eq!(t.get(4, 4), Some(&[10, 20, 30]));
        assert_eq!(t.get(3, 4), Some(&[255; 3]));
        // The fourth place is empty.
        assert_eq!(t.get(14, 12), Some(&[255; 3]));
        assert_eq!(t.get(4, 12), Some(&[10, 20, 30]));
        let h = half(&RgbImage::from_fn(4, 2, |x, _| [x as u8 * 10; 3]));
        assert_eq!(h.size(), (2, 1));
        assert_eq!(h.get(0, 0), Some(&[5; 3]));
        assert_eq!(mask_id("q12_3"), 4);
    }

    #[test]
    fn the_whole_sequence_error_composes_the_frames_errors() {
        let mut cfg = SequenceConfig::default();
        cfg.frames = 3;
        let seq = Sequence::new(4, &cfg).unwrap();
        let frames: Vec<_> = (0..3).map(|i| seq.frame(i).unwrap()).collect();
        // The exact motions: no error, per frame or over the sequence.
        let mut exact = MotionErrors::default();
        // Each motion shifted by 1 mm along the camera's x.
        let mut shifted = MotionErrors::default();
        for (i, f) in frames.iter().enumerate() {
            let m = exact.exact(f);
            exact.add(i, &m, f);
            let mut s = m;
            if i > 0 {
                s.translation.x += 0.001;
            }
            shifted.add(i, &s, f);
        }
        let (deg, cm) = exact.end();
        assert!(deg < 1e-6 && cm < 1e-6, "{deg} {cm}");
        // Two shifts of 1 mm, the first turned by the second frame's small
        // turn: 2 mm less a hair, and no turn.
        let (deg, cm) = shifted.end();
        assert!(deg < 1e-6, "{deg}");
        assert!((0.199..=0.2).contains(&cm), "{cm}");
        assert!(shifted.frames.iter().all(|f| (f.2 - 0.1).abs() < 1e-9));
        // Pooled, the mean of the sequences' ends.
        let all = MotionErrors {
            ends: vec![exact.end(), shifted.end()],
            ..MotionErrors::default()
        };
        assert!(
            all.cells()
                .ends_with(&format!("| {:.2} | {:.2}", 0.0, cm / 2.0))
        );
    }
}
