//! Tracking over RGB-D sequences (the paper proposes it, section 5, but
//! gives no method): the first frame gets a full estimate; later frames
//! start from the previous pose, moved with the camera's own motion
//! ([`CameraMotion`]: the whole depth image fitted to the last one), and fit
//! it to the depth with a short rigid ICP — no feature forward while the
//! object is still found. The shape and
//! scale of the first frames are kept. A check of the fitted pose against
//! the depth (a rendered surface in front of the observed one contradicts
//! it; one behind it is occluded) decides when to start again from scratch,
//! and a second full estimate a few frames after the first, from another
//! side, replaces a first estimate that came out flipped.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Point3, Rotation3, Vector3};
use universal6d_core::{DepthImage, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_features3d::{PointIndex, estimate_normals};
use universal6d_refine::{RefineTarget, SurfaceSamples, Visibility, icp_point_to_plane};
use universal6d_registration::{SUPPORT_PLANE_TOLERANCE_M, support_plane};

use crate::estimator::ms;
use crate::{CameraMotion, Estimator, PipelineError, PoseEstimate, ReferenceModel, Warning};

/// Settings of the [`Tracker`]. The defaults were set while developing on
/// the synthetic sequences of the tests (seeds 11-13) and the first two
/// of the tracking benchmark (seeds 0-1); the benchmark's closing note
/// also reports held-out seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct TrackerConfig {
    /// Rigid ICP rounds per tracked frame.
    pub icp_iterations: usize,
    /// Most depth points fitted per frame.
    pub max_points: usize,
    /// Without a mask, the object is looked for within this many pixels of
    /// its silhouette at the previous pose.
    pub search_px: i32,
    /// Depth points farther than this share of the object's size (its box
    /// diagonal) from the surface at the previous pose are not the object
    /// (the table, an occluder); at least 1 cm.
    pub gate: f64,
    /// A rendered surface within this many metres of the observed depth
    /// agrees with it.
    pub depth_tolerance_m: f64,
    /// Below this share of agreeing pixels (among those that agree or are
    /// contradicted, i.e. seen behind the surface) the object is lost and
    /// estimated from scratch.
    pub min_agreement: f64,
    /// Below this share of the rendered silhouette seen (agreeing), the
    /// object is hidden: the pose is kept, not re-estimated; unless the
    /// prediction the fit started from showed at least this share, and
    /// more than twice what the fit's pose shows: the fit then slid the
    /// object out of sight, and it is estimated again. Without a mask, a
    /// prediction that shows less than this share while the depth
    /// contradicts less than this share of it is covered by nearer
    /// surfaces: it stands (hidden), whatever its agreement, which then
    /// rests on a few pixels.
    pub min_visible: f64,
    /// With a mask: below this IoU between it and the visible silhouette
    /// at the fitted pose, the object is lost.
    pub min_mask_iou: f64,
    /// Frames that get a full estimate, whose scale and shape are averaged
    /// and then kept.
    pub shape_frames: usize,
    /// Side of the crop around the fitted points that the fit's
    /// visibility is rendered in (at 4 times this), pixels.
    pub check_size: u32,
    /// Surface samples of the reference the fit pairs depth points with.
    pub samples: usize,
    /// Fit against the surface seen so far (the depth points of the
    /// tracked frames, in the object frame) once there is enough of it,
    /// rather than against the reference; off: always the reference.
    pub seen_surface: bool,
    /// With [`TrackerConfig::seen_surface`]: the weight of the reference's
    /// samples fitted beside the seen surface, against the seen surface's
    /// 1 ([`Visibility::MeshAndFacing`]); every depth point near the
    /// object then counts, paired with whichever is nearer. The seen
    /// surface alone inherits the pose error of the frames that built it
    /// (the first estimate's tilt stays for good), and leaves the slides
    /// that only its own edges fix free; the reference fixes both, and
    /// pulls towards its own shape where that differs from the object's.
    /// 0: the seen surface alone, and only the depth points that overlap
    /// it (the default). On the 14 development sequences (seeds
    /// 1000-1013), 1 against 0: 5°5cm 63.2 → 78.4, 10°5cm 82.2 → 84.0,
    /// drifting tracks 8 → 7 of 52 (laptops 3 → 1 of 6), but the mean
    /// translation error 1.41 → 1.65 cm (10°2cm 71.7 → 68.5); 3 pulled
    /// harder (10°5cm 87.3, 10°2cm 64.8, 9 drifting), 0.3 helped nowhere.
    /// On the tracking benchmark's 20 sequences, 1 gained rotation
    /// (5°5cm 67.4 → 70.9; cameras 30.8 → 49.2; the mugs' handle error
    /// 25.1° → 7.2°) but lost translation (10°2cm 71.7 → 70.1; mugs
    /// 80.1 → 65.6), laptops (10°5cm 61.0 → 49.0) and steadiness (no
    /// drift 85 → 82 %), at 17 % more time per tracked frame (87 → 102
    /// ms, 0.83 → 1.02 forwards): so it is off by default. Turn it on
    /// where the orientation matters more than the last centimetre.
    pub reference_weight: f64,
    /// Start each frame from the last frame's motion applied again
    /// (constant velocity); off (the default): from the last pose. On 3
    /// development sequences of 100 frames it drifted: a fit's noise,
    /// predicted again, integrates (10°5cm 58.5 against 79.0 without).
    pub constant_velocity: bool,
    /// Follow the camera's own motion, measured frame to frame by a rigid
    /// point-to-plane ICP of the whole depth image against the last one
    /// (the table and the other objects stand still): each frame starts
    /// from the last pose moved with the camera, and a hidden or lost
    /// object's pose, and the region it is searched in, move with the
    /// camera rather than stay fixed to it. On by default: on 6
    /// development sequences of 100 frames, 10°5cm 81.5 → 85.1 and no
    /// drift 68 → 90 % (with the first version of [`CameraMotion`]; with
    /// the present one, on 14 development sequences, 10 of 52 tracks
    /// drift where 18 did, and 8 with the fit's damping,
    /// [`universal6d_refine::ICP_DAMPING`]). Off: a hidden object's pose
    /// stays where it was in the camera, and an object that leaves the
    /// view is searched for where it left.
    pub ego_motion: bool,
    /// Depth points of the whole frame the camera's motion is fitted to.
    pub ego_points: usize,
    /// A second full estimate this many frames after the first one (or
    /// after [`Tracker::start`]), when the camera has moved on and sees the
    /// object from another side; 0: none. A first estimate that came out
    /// flipped (a camera's lens taken for its back) would otherwise be
    /// tracked, steadily wrong, for the whole sequence. The second estimate
    /// replaces the track only when the two differ by a flip (more than
    /// [`SECOND_LOOK_DEG`]; for bottles, bowls and cans, their up axes)
    /// and it agrees better with the depth; a track it confirms stays as it
    /// is, so that a good pose is not swapped for another one a little off.
    /// It costs one full estimate per track. Not in the paper. On the 14
    /// development sequences (seeds 1000-1013, 52 tracks), 10 against 0:
    /// frames flipped 4.5 → 0.9 %, 10°5cm 81.4 → 84.0 (cameras 87.5 →
    /// 92.5, mugs 75.8 → 86.2, no category lower), no drift on 46 tracks
    /// instead of 45. Taking the second estimate wherever it agreed better,
    /// however near, gained 10°5cm too (86.4) but swapped right poses for
    /// others a little off: no drift on 43 tracks, bowls 5°2cm 75.9 → 68.2.
    pub second_look: usize,
    /// A third full estimate this many frames after the first one, to
    /// settle what the first two disagree on by a vote; 0: none. Each
    /// estimate is kept as its rotation relative to the track at its
    /// frame, so the three can be compared whatever the camera did
    /// between them. When the third is more than [`SECOND_LOOK_DEG`] from
    /// the track and within it of one of the two before, two of three say
    /// the track is flipped, and the third estimate replaces it. The
    /// second look's own rule (it must agree better with the depth) misses
    /// the flips whose depth agrees as well as the right pose's: a
    /// reference of the category rendered at a camera's flip can agree
    /// with the depth better than at the right pose, which the depth of
    /// one frame cannot tell apart. Requires a
    /// [`TrackerConfig::second_look`], and must come after it. It costs
    /// one full estimate more per track. Not in the paper; see the
    /// README for what it changed on the benchmark and the development
    /// sequences.
    pub third_look: usize,
    /// Decide whether the object is lost against the surface seen so far
    /// (its camera-facing points at the fitted pose against the depth at
    /// their pixels: the agreeing share among those that agree or are
    /// contradicted, [`TrackerConfig::min_agreement`] as the bar), rather
    /// than against the reference rendered at the pose; the reference
    /// still decides when the seen surface has too few points in view
    /// (50). A right pose of an object whose shape the category's
    /// reference does not match (a laptop's lid at another angle) agrees
    /// less and less with the depth as the camera moves round it (a
    /// benchmark laptop 7.8° off: 0.68 → 0.60 in 20 frames), until it is
    /// declared lost and estimated again, often flipped; what was seen of
    /// it agrees. Not in the paper. On the tracking benchmark's 20
    /// sequences, against the reference: re-initialisations 25 → 5, no
    /// drift on 72 of 76 tracks instead of 69, IoU50 91.9 → 94.1, 10°5cm
    /// 85.2 → 86.1, flipped frames 6.1 → 4.9 %, 10°2cm 80.7 → 80.5; on the
    /// 14 development sequences, re-initialisations 22 → 10, no drift on
    /// 48 of 52 instead of 46, 10°5cm 86.0 → 85.8, IoU50 92.8 → 92.4 (a
    /// bowl that the reference would have found lost ends 44° off rather
    /// than 21°).
    pub seen_check: bool,
}

/// [`TrackerConfig::second_look`]: a second estimate farther than this
/// (degrees) from the track is another pose, not the same one with noise —
/// the flip of the benchmarks (rotation error above 45°).
pub const SECOND_LOOK_DEG: f64 = 45.0;

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            icp_iterations: 10,
            max_points: 600,
            search_px: 8,
            gate: 0.05,
            depth_tolerance_m: 0.015,
            min_agreement: 0.6,
            min_visible: 0.15,
            min_mask_iou: 0.3,
            shape_frames: 1,
            check_size: 64,
            samples: 10_000,
            seen_surface: true,
            reference_weight: REFERENCE_WEIGHT,
            constant_velocity: false,
            ego_motion: true,
            ego_points: 3000,
            second_look: 10,
            third_look: 30,
            seen_check: true,
        }
    }
}

impl TrackerConfig {
    fn validate(&self) -> Result<(), PipelineError> {
        let bad =
            |field, value: f64, hint| Err(PipelineError::InvalidConfig { field, value, hint });
        if self.shape_frames == 0 {
            return bad("shape_frames", 0.0, "at least 1 frame");
        }
        if self.max_points < MIN_OVERLAP {
            return bad(
                "max_points",
                self.max_points as f64,
                "at least 50 points (fewer never overlap the seen surface enough to fit it)",
            );
        }
        if self.ego_motion && self.ego_points < 100 {
            return bad(
                "ego_points",
                self.ego_points as f64,
                "at least 100 points (or ego_motion off)",
            );
        }
        if self.check_size < 8 {
            return bad(
                "check_size",
                f64::from(self.check_size),
                "at least 8 pixels",
            );
        }
        if self.third_look > 0 && self.third_look <= self.second_look {
            return bad(
                "third_look",
                self.third_look as f64,
                "0 (none), or more frames than second_look (the vote needs the second estimate)",
            );
        }
        if !(self.reference_weight.is_finite() && self.reference_weight >= 0.0) {
            return bad(
                "reference_weight",
                self.reference_weight,
                "a finite weight >= 0 (0: the seen surface alone)",
            );
        }
        for (field, v) in [
            ("gate", self.gate),
            ("depth_tolerance_m", self.depth_tolerance_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "a finite value > 0");
            }
        }
        for (field, v) in [
            ("min_agreement", self.min_agreement),
            ("min_visible", self.min_visible),
            ("min_mask_iou", self.min_mask_iou),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, v, "a share in [0, 1]");
            }
        }
        Ok(())
    }
}

/// What happened to the object in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TrackStatus {
    /// A full estimate (the first frames).
    Initialised,
    /// Fitted from the previous pose, no forward pass.
    Tracked,
    /// Estimated from scratch: lost, or a later look found the track
    /// flipped ([`TrackerConfig::second_look`],
    /// [`TrackerConfig::third_look`]).
    Reinitialised,
    /// Mostly hidden (occluded or out of view): the previous pose is kept.
    Hidden,
    /// Lost, and estimating from scratch did not find it either; the pose
    /// is the best guess.
    Lost,
}

/// Milliseconds of one tracked frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[non_exhaustive]
pub struct TrackTimings {
    /// The whole frame.
    pub total_ms: f64,
    /// Of which full estimates (first frames, re-initialisations).
    pub estimate_ms: f64,
}

/// The tracker's output for one frame.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct TrackState {
    /// Frames seen before this one.
    pub frame: usize,
    /// Object-to-camera similarity (of [`ReferenceModel::mesh`]).
    pub pose: Sim3,
    /// Object-frame box extents (the metric box is `pose.scale * extents`).
    pub extents: Vector3<f64>,
    /// What happened.
    pub status: TrackStatus,
    /// Share of the silhouette's pixels with depth at the pose that agree
    /// with it, among those that agree or are contradicted.
    pub agreement: f64,
    /// Share of the silhouette seen (agreeing with the depth).
    pub visible: f64,
    /// The object's visible silhouette at the pose, in the frame: what the
    /// next frame is searched around when it comes without a mask.
    pub mask: Mask,
    /// Re-initialisations so far.
    pub reinitialisations: usize,
    /// The full estimate, when one ran this frame.
    pub estimate: Option<PoseEstimate>,
    /// Timings.
    pub timings: TrackTimings,
    /// Suspicious inputs of the full estimates.
    pub warnings: Vec<Warning>,
}

/// Shape and scale kept across frames.
#[derive(Debug, Clone)]
struct Shape {
    /// The reference with the estimated per-axis scale.
    mesh: Mesh,
    /// Its surface samples (the fit's model points).
    samples: Arc<SurfaceSamples>,
    scale: f64,
    extents: Vector3<f64>,
    axis_scale: Vector3<f64>,
    /// Estimates averaged.
    count: usize,
}

/// A full estimate and what it would make the track.
struct Estimated {
    est: PoseEstimate,
    estimate_ms: f64,
    shape: Shape,
    /// Its pose with the kept scale.
    pose: Sim3,
    agreement: f64,
    visible: f64,
    seen: Mask,
}

/// [`TrackerConfig::reference_weight`]'s default: the seen surface alone.
const REFERENCE_WEIGHT: f64 = 0.0;

/// Frames a lost track coasts before it tries a full estimate again after
/// a failed one (each costs about 8 forwards).
const RETRY_FRAMES: usize = 10;

/// A fit whose pose shows less than this share of what its start showed
/// (and less than [`TrackerConfig::min_visible`]) slid the object out of
/// sight: see [`slid`]. Without it, the rule also fired where an occluder
/// was coming over an object and the share in view fell only a little
/// during the fit (a development bottle, 17 % → 14 %, measured beside a
/// change not kept), and the object was estimated again in vain.
const SLID_SHARE: f64 = 0.5;

/// Whether a fit slid an object out of sight: its start (the prediction)
/// shows `before` of the object's silhouette, at least `min_visible`, and
/// the fitted pose less than `min_visible` and less than [`SLID_SHARE`] of
/// `before`. The fit has then pushed the object behind a nearer surface,
/// where nothing contradicts it, and called it hidden; but the object was
/// in view where the fit started, so the fit lost it. On a benchmark
/// bottle that came out from behind an occluder tilted 9.6 degrees (its
/// prediction showed 38 % of it, the fit took it to 8 %), the track was
/// called hidden, the tilted pose kept, for the 17 frames left.
fn slid(before: f64, after: f64, min_visible: f64) -> bool {
    before >= min_visible && after < min_visible.min(SLID_SHARE * before)
}

/// Whether nearer surfaces cover the prediction, which shows `visible` of
/// its silhouette while the depth contradicts `contradicted` of it: both
/// less than `min_visible`. Its agreement (the agreeing share of the pixels
/// that agree or are contradicted) then rests on a few pixels round the
/// occluder's edge, and says nothing: a benchmark camera behind a passing
/// occluder had 1 agreeing and 69 contradicted of its 4690 rendered pixels
/// (agreement 0.014), was called lost, and was estimated again on the 443
/// pixels of the region near its depth, mostly the occluder: 12 cm off,
/// and tracked there to the end (33° off); covered, it coasts 2 frames
/// and is found again (3.8° off at the end). An object gone from where it
/// was predicted leaves its silhouette on the surface behind, which
/// contradicts it.
fn covered(visible: f64, contradicted: f64, min_visible: f64) -> bool {
    visible < min_visible && contradicted < min_visible
}

/// A pose against the depth of a frame ([`Tracker::check`]).
struct DepthCheck {
    /// The agreeing share of the rendered pixels that agree or are
    /// contradicted (1 with none of either).
    agreement: f64,
    /// The agreeing share of all rendered pixels.
    visible: f64,
    /// The contradicted share of all rendered pixels.
    contradicted: f64,
    /// The silhouette's pixels not hidden by a nearer surface.
    seen: Mask,
}

/// A fit of one frame: the pose and the depth points it was fitted to.
struct Fitted {
    pose: Sim3,
    /// Camera frame.
    points: Vec<Point3<f64>>,
    /// Their normals, towards the camera.
    normals: Vec<Vector3<f64>>,
}

impl Fitted {
    fn new(pose: Sim3, points: Vec<Point3<f64>>) -> Self {
        let normals = estimate_normals(&points, &PointIndex::new(&points), 10, &Point3::origin());
        Self {
            pose,
            points,
            normals,
        }
    }
}

/// `motion` (a rigid motion over one frame) as a rigid motion, or the
/// identity when it turns more than `max_deg` or shifts more than `max_m`:
/// a bad fit must not be extrapolated or thrown onto every pose.
pub(crate) fn plausible(motion: &Sim3, max_deg: f64, max_m: f64) -> Sim3 {
    let turn = motion.rotation_angle_rad(&Sim3::identity());
    if turn <= max_deg.to_radians() && motion.translation.norm() <= max_m {
        Sim3 {
            scale: 1.0,
            ..*motion
        }
    } else {
        Sim3::identity()
    }
}

/// Whether every entry of `p` is finite.
pub(crate) fn finite(p: &Sim3) -> bool {
    p.scale.is_finite()
        && p.translation.iter().all(|v| v.is_finite())
        && p.rotation.matrix().iter().all(|v| v.is_finite())
}

/// Half of a rigid motion: half the rotation angle about the same axis,
/// half the translation.
fn halved(motion: &Sim3) -> Sim3 {
    // The log map, halved; a rotation whose log is not finite (rounding
    // off the rotation group) fades to the identity.
    let half = motion.rotation.scaled_axis() / 2.0;
    let rotation = if half.iter().all(|v| v.is_finite()) {
        nalgebra::Rotation3::new(half)
    } else {
        nalgebra::Rotation3::identity()
    };
    Sim3 {
        rotation,
        translation: motion.translation / 2.0,
        scale: 1.0,
    }
}

/// Voxel side of the seen surface, in reference units (unit diagonal).
const CLOUD_VOXEL: f64 = 0.02;
/// Most points of the seen surface.
const CLOUD_MAX: usize = 60_000;

/// Points of the seen surface from which the fit uses it instead of the
/// reference.
const MIN_CLOUD: usize = 200;
/// Seen-surface points in view (agreeing or contradicted) from which
/// [`TrackerConfig::seen_check`] judges by them.
const MIN_SEEN_CHECK: usize = 50;
/// Depth points overlapping the seen surface from which the fit uses it.
const MIN_OVERLAP: usize = 50;

/// The object's surface as the tracker has seen it, in the reference's
/// (normalised) frame: depth points of the tracked frames, one per voxel
/// (the first to land in it), with outward normals. Tracking against what
/// was seen, not against the reference, keeps a category-level reference
/// whose shape differs (a mug's inner bottom higher than the reference's)
/// from pulling the pose along the difference frame after frame.
#[derive(Debug, Clone, Default)]
struct Cloud {
    samples: SurfaceSamples,
    cells: std::collections::HashSet<(i64, i64, i64)>,
    /// Voxel side, reference units.
    voxel: f64,
    /// Most points kept.
    max: usize,
}

impl Cloud {
    fn new(voxel: f64, max: usize) -> Self {
        Self {
            voxel,
            max,
            ..Self::default()
        }
    }

    /// Adds camera-frame points and normals seen at `pose`.
    fn add(&mut self, points: &[Point3<f64>], normals: &[Vector3<f64>], pose: &Sim3) {
        let inv = pose.inverse();
        for (p, n) in points.iter().zip(normals) {
            if self.samples.points.len() >= self.max {
                return;
            }
            let q = inv.apply(p);
            let key = (q.coords / self.voxel).map(f64::floor);
            let key = (key.x as i64, key.y as i64, key.z as i64);
            if self.cells.insert(key) {
                self.samples.points.push(q);
                self.samples.normals.push(pose.rotation.inverse() * n);
            }
        }
    }
}

/// Tracks one object over the frames of a sequence: a full estimate on
/// the first frame(s), then a warm start from the previous pose with a
/// short rigid ICP on the depth, and a check that triggers a new full
/// estimate when the object is lost. Masks after the first frame are
/// optional: without one, the object is looked for around its silhouette
/// at the previous pose. Deterministic; `Send`.
///
/// ```
/// use std::sync::Arc;
/// use universal6d_pipeline::{Category, DenseDescriptor, Estimator, TrackStatus, Tracker};
/// use universal6d_synth::{Sequence, SequenceConfig, reference_instance};
///
/// let estimator = Arc::new(Estimator::new(Arc::new(DenseDescriptor::default())));
/// let mut cfg = SequenceConfig::default();
/// cfg.frames = 3;
/// let seq = Sequence::new(2, &cfg).unwrap();
/// let first = seq.frame(0).unwrap();
/// let object = &first.objects[0];
/// let reference = estimator
///     .reference(reference_instance(&object.category, 0).unwrap(), object.category.clone())?;
/// let mut tracker = Tracker::new(estimator, reference);
/// let s = tracker.track(&first.frame, Some(&object.mask))?;
/// assert_eq!(s.status, TrackStatus::Initialised);
/// // Later frames need no mask.
/// let s = tracker.track(&seq.frame(1).unwrap().frame, None)?;
/// assert_eq!(s.frame, 1);
/// # Ok::<(), universal6d_pipeline::PipelineError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Tracker {
    estimator: Arc<Estimator>,
    reference: Arc<ReferenceModel>,
    config: TrackerConfig,
    shape: Option<Shape>,
    cloud: Cloud,
    last: Option<(Sim3, Mask)>,
    /// The camera-frame motion of the last tracked frame (constant-velocity
    /// prediction); identity after a full estimate.
    velocity: Sim3,
    /// Frames until a lost track may try a full estimate again.
    retry_in: usize,
    frames: usize,
    reinitialisations: usize,
    /// The camera's motion between frames ([`TrackerConfig::ego_motion`]).
    ego: CameraMotion,
    /// The later looks at a first estimate.
    looks: Looks,
}

/// The later looks at a first estimate ([`TrackerConfig::second_look`],
/// [`TrackerConfig::third_look`]): the frames they are due at, and the
/// estimates so far, each as its rotation relative to the track's at its
/// frame (the track's own first estimate: the identity).
#[derive(Debug, Clone, Default)]
struct Looks {
    second: Option<usize>,
    third: Option<usize>,
    votes: Vec<Rotation3<f64>>,
}

impl Looks {
    /// Records the estimate of `look`, `vote` (its rotation relative to
    /// the track), and says whether it replaces the track. The second
    /// look: when it is more than [`SECOND_LOOK_DEG`] from the track
    /// ([`apart`] from the identity; `symmetric`: by the up axes only) and
    /// `agrees_better` (with the depth than the track). The third: when it is more than that from the
    /// track and within it of an earlier estimate (two of three); it is
    /// the last, so the votes go. On a replacement the votes are
    /// re-expressed relative to the new track.
    fn decide(
        &mut self,
        look: Look,
        vote: Rotation3<f64>,
        agrees_better: bool,
        symmetric: bool,
    ) -> bool {
        let away = apart(symmetric, &Rotation3::identity(), &vote) > SECOND_LOOK_DEG;
        let flipped = away
            && match look {
                Look::Second => agrees_better,
                Look::Third => self
                    .votes
                    .iter()
                    .any(|v| apart(symmetric, v, &vote) <= SECOND_LOOK_DEG),
            };
        self.votes.push(vote);
        if flipped {
            let to_new = vote.inverse();
            for v in &mut self.votes {
                *v = to_new * *v;
            }
        }
        if look == Look::Third {
            self.votes.clear();
        }
        flipped
    }

    /// The look due at frame `frame` (the earliest not taken), marking it
    /// taken.
    fn due(&mut self, frame: usize) -> Option<Look> {
        if self.second.is_some_and(|f| frame >= f) {
            self.second = None;
            Some(Look::Second)
        } else if self.second.is_none() && self.third.is_some_and(|f| frame >= f) {
            self.third = None;
            Some(Look::Third)
        } else {
            None
        }
    }
}

/// How far apart two orientations of the object are, degrees: the whole
/// rotation between them, or for a shape a spin about its `y` axis does
/// not change (`symmetric`: bottle, bowl, can), the angle between their
/// `y` axes.
fn apart(symmetric: bool, a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    if symmetric {
        (a * Vector3::y()).angle(&(b * Vector3::y())).to_degrees()
    } else {
        // Not `angle_to`: a product of rotations rounds its trace past 3,
        // and `acos` of that is NaN.
        universal6d_core::rotation_angle(&(a.inverse() * b)).to_degrees()
    }
}

/// Which of the later looks is due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Look {
    Second,
    Third,
}

/// Rendered pixels of the object that agree with the observed depth, that
/// are contradicted by it (the observed surface lies behind), and all
/// rendered pixels.
fn agreement(rendered: &DepthImage, observed: &[f32], tolerance: f64) -> (usize, usize, usize) {
    let (mut agree, mut contra, mut all) = (0, 0, 0);
    for (r, o) in rendered.as_slice().iter().zip(observed) {
        if !DepthImage::is_valid_depth(*r) {
            continue;
        }
        all += 1;
        match depth_verdict(*o, f64::from(*r), tolerance) {
            Some(true) => agree += 1,
            Some(false) => contra += 1,
            None => {}
        }
    }
    (agree, contra, all)
}

/// What the observed depth `observed` says of a surface at depth `z`
/// (metres): it agrees (`Some(true)`, within `tolerance`), it contradicts
/// it (`Some(false)`: the observed surface lies behind, so the surface
/// would be seen), or nothing (`None`: no depth, or a nearer surface that
/// may hide it).
fn depth_verdict(observed: f32, z: f64, tolerance: f64) -> Option<bool> {
    if !DepthImage::is_valid_depth(observed) {
        return None;
    }
    let d = f64::from(observed) - z;
    if d.abs() <= tolerance {
        Some(true)
    } else {
        (d > tolerance).then_some(false)
    }
}

/// `mask` less its pixels on the plane the object stands on or below it
/// (within [`SUPPORT_PLANE_TOLERANCE_M`] of it, the plane fit's own inlier
/// threshold, or behind it), when [`support_plane`]
/// finds one that holds at least `min_share` of the ring around the mask;
/// else `mask` as it is. The tracker's own masks (its silhouette grown,
/// the depths near the object's) take in the table round the object's
/// foot, and a full estimate on them fits the table too.
fn off_support(frame: &RgbdFrame, mask: &Mask, min_share: f64) -> Result<Mask, PipelineError> {
    let Some(plane) = support_plane(frame, mask)?.filter(|p| p.inlier_share >= min_share) else {
        return Ok(mask.clone());
    };
    let k = frame.intrinsics();
    let depth = frame.depth();
    Ok(Mask::from_fn(mask.width(), mask.height(), |u, v| {
        let d = depth.get(u, v).copied().unwrap_or(0.0);
        mask.get(u, v).copied().unwrap_or(false)
            && DepthImage::is_valid_depth(d)
            && plane
                .plane
                .signed_distance(&k.unproject_pixel(u, v, f64::from(d)))
                > SUPPORT_PLANE_TOLERANCE_M
    }))
}

/// The rendered pixels (`rendered`, 0 where empty) that no nearer
/// observed surface hides (by more than `tolerance` metres).
fn not_hidden(rendered: &DepthImage, observed: &DepthImage, tolerance: f64) -> Mask {
    let (w, h) = rendered.size();
    Mask::from_fn(w, h, |u, v| {
        let rd = rendered.get(u, v).copied().unwrap_or(0.0);
        if !DepthImage::is_valid_depth(rd) {
            return false;
        }
        let o = observed.get(u, v).copied().unwrap_or(0.0);
        !(DepthImage::is_valid_depth(o) && f64::from(o) < f64::from(rd) - tolerance)
    })
}

impl Tracker {
    /// A tracker of `reference` with `estimator` (which builds the full
    /// estimates), with the default [`TrackerConfig`].
    pub fn new(
        estimator: impl Into<Arc<Estimator>>,
        reference: impl Into<Arc<ReferenceModel>>,
    ) -> Self {
        Self {
            estimator: estimator.into(),
            reference: reference.into(),
            config: TrackerConfig::default(),
            shape: None,
            cloud: Cloud::default(),
            last: None,
            velocity: Sim3::identity(),
            retry_in: 0,
            frames: 0,
            reinitialisations: 0,
            ego: CameraMotion::new(TrackerConfig::default().ego_points),
            looks: Looks::default(),
        }
    }

    /// With `config`.
    ///
    /// # Errors
    /// [`PipelineError::InvalidConfig`] naming the bad field.
    pub fn with_config(mut self, config: TrackerConfig) -> Result<Self, PipelineError> {
        config.validate()?;
        self.config = config;
        self.ego = CameraMotion::new(config.ego_points);
        Ok(self)
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Starts from a known pose and size (another estimator's, or ground
    /// truth) instead of a full estimate: the next frame is tracked from it.
    /// `mask` is the object's mask in the frame of that pose. The later
    /// looks ([`TrackerConfig::second_look`], [`TrackerConfig::third_look`])
    /// check that pose as they check a first estimate; set the second to 0
    /// to trust the pose as given. Without that
    /// frame the surface seen so far starts empty: [`Tracker::start_in`]
    /// starts it from the frame's depth.
    pub fn start(&mut self, pose: Sim3, extents: Vector3<f64>, mask: Mask) {
        self.shape = Some(Shape {
            mesh: self.reference.mesh.clone(),
            samples: Arc::new(SurfaceSamples::new(
                &self.reference.mesh,
                self.config.samples,
            )),
            scale: pose.scale,
            extents,
            axis_scale: Vector3::repeat(1.0),
            count: self.config.shape_frames,
        });
        self.cloud = Cloud::new(CLOUD_VOXEL, CLOUD_MAX);
        self.last = Some((pose, mask));
        self.velocity = Sim3::identity();
        self.frames = 1;
        // Its frame was frame 0.
        self.looks = self.looks_after(0);
        // The frame of that pose was not seen here: the next frame's
        // motion is not measured against an older one.
        self.ego.reset();
    }

    /// [`Tracker::start`] in `frame`, the frame of that pose: the surface
    /// seen so far starts from `frame`'s depth points under `mask` (those
    /// near the object's surface at `pose`), so the next frames are fitted
    /// to ([`TrackerConfig::seen_surface`]) and judged against
    /// ([`TrackerConfig::seen_check`]) what was seen, not the reference
    /// alone, and the camera's motion to the next frame is measured
    /// ([`TrackerConfig::ego_motion`]). Where the category's reference is
    /// not the object's shape, [`Tracker::start`] can lose the track on the
    /// first frame.
    ///
    /// # Errors
    /// [`PipelineError::Core`] when `mask` does not fit `frame`.
    ///
    /// # Example
    /// ```no_run
    /// # fn demo(
    /// #     tracker: &mut universal6d_pipeline::Tracker,
    /// #     first: &universal6d_core::RgbdFrame,
    /// #     next: &universal6d_core::RgbdFrame,
    /// #     pose: universal6d_core::Sim3,
    /// #     mask: universal6d_core::Mask,
    /// # ) -> Result<(), universal6d_pipeline::PipelineError> {
    /// // A pose from elsewhere (another estimator, a fiducial) on the first frame.
    /// let extents = nalgebra::Vector3::new(0.12, 0.09, 0.12);
    /// tracker.start_in(first, pose, extents, mask)?;
    /// let state = tracker.track(next, None)?;
    /// println!("{:?}", state.status);
    /// # Ok(())
    /// # }
    /// ```
    pub fn start_in(
        &mut self,
        frame: &RgbdFrame,
        pose: Sim3,
        extents: Vector3<f64>,
        mask: Mask,
    ) -> Result<(), PipelineError> {
        frame.check_mask(&mask)?;
        self.start(pose, extents, mask.clone());
        self.seed_cloud(frame, &mask, &pose)?;
        if self.config.ego_motion {
            self.ego.update(frame);
        }
        Ok(())
    }

    /// Forgets the object: the next frame gets a full estimate.
    pub fn reset(&mut self) {
        self.shape = None;
        self.cloud = Cloud::default();
        self.last = None;
        self.frames = 0;
        self.looks = Looks::default();
        self.ego.reset();
    }

    /// Tracks the object in `frame`. `mask` is required on the first frame
    /// (and after [`Tracker::reset`]); later it is optional. With
    /// [`TrackerConfig::ego_motion`], the tracker measures the camera's
    /// motion itself ([`CameraMotion`]).
    ///
    /// # Errors
    /// [`PipelineError::EmptyMask`] when the first frame has no mask (or an
    /// empty one); [`PipelineError::Core`] when the mask does not fit the
    /// frame; the full estimate's errors.
    pub fn track(
        &mut self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
    ) -> Result<TrackState, PipelineError> {
        let motion = if self.config.ego_motion {
            self.ego.update(frame)
        } else {
            Sim3::identity()
        };
        self.track_moved(frame, mask, &motion)
    }

    /// [`Tracker::track`] with the camera's motion since the last frame
    /// given (a world point seen at `x` then is seen at
    /// `camera_motion.apply(x)` now): from the robot's odometry, or one
    /// [`CameraMotion`] shared by the trackers of every object in view.
    /// The identity says the camera stood still.
    ///
    /// # Errors
    /// As [`Tracker::track`].
    pub fn track_moved(
        &mut self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
        camera_motion: &Sim3,
    ) -> Result<TrackState, PipelineError> {
        let start = Instant::now();
        if let Some(m) = mask {
            frame.check_mask(m)?;
        }
        let index = self.frames;
        let camera_motion = *camera_motion;
        let averaging = self
            .shape
            .as_ref()
            .is_none_or(|s| s.count < self.config.shape_frames);
        let mut state = match (&self.last, mask) {
            (None, None) => return Err(PipelineError::EmptyMask),
            (None, Some(m)) => self.initialise(frame, m)?,
            (Some(_), Some(m)) if averaging => self.initialise(frame, m)?,
            (Some(_), _) => self.follow(frame, mask, &camera_motion)?,
        };
        self.frames += 1;
        state.frame = index;
        state.reinitialisations = self.reinitialisations;
        state.timings.total_ms = ms(start);
        Ok(state)
    }

    /// A full estimate, and the shape it leaves: its scale and shape are
    /// averaged into the kept ones while fewer than `shape_frames` have
    /// been, else the kept ones stand. Changes nothing.
    fn full_estimate(&self, frame: &RgbdFrame, mask: &Mask) -> Result<Estimated, PipelineError> {
        let t = Instant::now();
        let est = self.estimator.estimate(frame, mask, &self.reference)?;
        let estimate_ms = ms(t);
        let axis = est
            .refinement
            .as_ref()
            .map_or(Vector3::repeat(1.0), |r| r.axis_scale);
        let shape = match self.shape.clone() {
            Some(s) if s.count >= self.config.shape_frames => s,
            previous => {
                let (scale, extents, axis_scale, count) = match previous {
                    Some(s) => {
                        let n = s.count as f64;
                        (
                            (s.scale * n + est.pose.scale) / (n + 1.0),
                            (s.extents * n + est.extents) / (n + 1.0),
                            (s.axis_scale * n + axis) / (n + 1.0),
                            s.count + 1,
                        )
                    }
                    None => (est.pose.scale, est.extents, axis, 1),
                };
                let mut mesh = self.reference.mesh.clone();
                for p in &mut mesh.positions {
                    p.coords.component_mul_assign(&axis_scale.cast());
                }
                Shape {
                    samples: Arc::new(SurfaceSamples::new(&mesh, self.config.samples)),
                    mesh,
                    scale,
                    extents,
                    axis_scale,
                    count,
                }
            }
        };
        let pose = Sim3 {
            scale: shape.scale,
            ..est.pose
        };
        let DepthCheck {
            agreement,
            visible,
            seen,
            ..
        } = self.check(&shape, frame, &pose)?;
        Ok(Estimated {
            est,
            estimate_ms,
            shape,
            pose,
            agreement,
            visible,
            seen,
        })
    }

    /// Makes a full estimate the track's state: the shape, the pose, the
    /// seen surface started afresh from its frame.
    fn commit(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        e: Estimated,
        status: TrackStatus,
    ) -> Result<TrackState, PipelineError> {
        let extents = e.shape.extents;
        self.shape = Some(e.shape);
        self.seed_cloud(frame, mask, &e.pose)?;
        self.last = Some((e.pose, e.seen.clone()));
        self.velocity = Sim3::identity();
        self.retry_in = 0;
        Ok(TrackState {
            frame: 0,
            pose: e.pose,
            extents,
            status,
            agreement: e.agreement,
            visible: e.visible,
            mask: e.seen,
            reinitialisations: 0,
            warnings: e.est.warnings.clone(),
            estimate: Some(e.est),
            timings: TrackTimings {
                total_ms: 0.0,
                estimate_ms: e.estimate_ms,
            },
        })
    }

    /// The first frame(s): a full estimate, whatever it scores.
    fn initialise(&mut self, frame: &RgbdFrame, mask: &Mask) -> Result<TrackState, PipelineError> {
        let e = self.full_estimate(frame, mask)?;
        self.looks = self.looks_after(self.frames);
        self.commit(frame, mask, e, TrackStatus::Initialised)
    }

    /// Fits the predicted pose to this frame, or starts again when lost.
    fn follow(
        &mut self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
        camera_motion: &Sim3,
    ) -> Result<TrackState, PipelineError> {
        let (last, silhouette) = self.last.clone().ok_or(PipelineError::EmptyMask)?;
        let Some(shape) = self.shape.clone() else {
            return Err(PipelineError::EmptyMask);
        };
        // The camera's own motion, then (constant velocity) the last
        // frame's motion again.
        let predicted = self.velocity.compose(&camera_motion.compose(&last));
        // A silhouette that moved with the camera is searched where it is
        // now.
        let shift = frame
            .intrinsics()
            .project(&Point3::from(last.translation))
            .zip(
                frame
                    .intrinsics()
                    .project(&Point3::from(predicted.translation)),
            )
            .map_or(0.0, |(a, b)| (a.0 - b.0).hypot(a.1 - b.1));
        let silhouette = if shift > f64::from(self.config.search_px) / 2.0 {
            self.silhouette(&shape, frame, &predicted)?
        } else {
            silhouette
        };
        let cfg = self.config;
        let region = match mask {
            Some(m) => m.clone(),
            None => silhouette.grown(cfg.search_px),
        };
        let fitted = self.fit(frame, &region, &shape, &predicted)?;
        let pose = fitted.as_ref().map_or(predicted, |f| f.pose);
        let DepthCheck {
            agreement: agree,
            visible,
            contradicted,
            seen,
        } = self.check(&shape, frame, &pose)?;
        let mask_iou = match mask {
            Some(m) => seen.iou(m)?,
            None => 1.0,
        };
        let state = |status, pose, agreement, visible, mask| TrackState {
            frame: 0,
            pose,
            extents: shape.extents,
            status,
            agreement,
            visible,
            mask,
            reinitialisations: 0,
            estimate: None,
            timings: TrackTimings::default(),
            warnings: Vec::new(),
        };
        let judged = if cfg.seen_check {
            self.seen_agreement(frame, &pose).unwrap_or(agree)
        } else {
            agree
        };
        let lost = judged < cfg.min_agreement || mask_iou < cfg.min_mask_iou;
        let mut look_ms = 0.0;
        if fitted.is_some()
            && !lost
            && visible >= cfg.min_visible
            && let Some(look) = self.looks.due(self.frames)
        {
            let again = self.estimate_mask(frame, mask, &region, &shape, &pose)?;
            // Whatever stops the estimate, the track goes on.
            if again.count() >= crate::SMALL_MASK_PX
                && let Ok(e) = self.full_estimate(frame, &again)
            {
                look_ms = e.estimate_ms;
                if self.looks_flipped(look, &pose, &e, agree) {
                    self.reinitialisations += 1;
                    return self.commit(frame, &again, e, TrackStatus::Reinitialised);
                }
            }
        }
        if let Some(f) = fitted
            .as_ref()
            .filter(|_| !lost && visible >= cfg.min_visible)
        {
            self.cloud.add(&f.points, &f.normals, &pose);
            if cfg.constant_velocity {
                let moved = camera_motion.compose(&last);
                // More than an object moves between frames (10 degrees,
                // half its size).
                self.velocity = plausible(&pose.compose(&moved.inverse()), 10.0, 0.5 * pose.scale);
            }
            self.last = Some((pose, seen.clone()));
            self.retry_in = 0;
            let mut s = state(TrackStatus::Tracked, pose, agree, visible, seen);
            s.timings.estimate_ms = look_ms;
            return Ok(s);
        }
        // Coast on the prediction (it stands until the object is seen):
        // when nothing contradicts it (what is seen there is in front of
        // it, or agrees), the object is hidden, not gone — an occluder
        // passing in front of it can drag the fit off; and after a failed
        // re-initialisation, for RETRY_FRAMES frames.
        // Without a fit the pose is the prediction, already checked.
        let (agree_before, visible_before, contradicted_before) = if fitted.is_some() {
            let c = self.check(&shape, frame, &predicted)?;
            (c.agreement, c.visible, c.contradicted)
        } else {
            (agree, visible, contradicted)
        };
        // A fit that slid an object in view at its prediction out of sight
        // lost it ([`slid`]). Without a fit the pose is the prediction, and
        // nothing slid.
        let slid_away = !lost && slid(visible_before, visible, cfg.min_visible);
        // Without a mask, a prediction that agrees, or that nearer surfaces
        // cover ([`covered`]), stands.
        let stands = agree_before >= cfg.min_agreement
            || covered(visible_before, contradicted_before, cfg.min_visible);
        let hidden = !slid_away && (!lost || (mask.is_none() && stands));
        // Coasting, the motion fades (halves each frame): a prediction
        // extrapolated for many frames runs away.
        self.velocity = halved(&self.velocity);
        if hidden || self.retry_in > 0 {
            self.retry_in = self.retry_in.saturating_sub(1);
            self.last = Some((predicted, silhouette.clone()));
            let status = if hidden {
                TrackStatus::Hidden
            } else {
                TrackStatus::Lost
            };
            return Ok(state(
                status,
                predicted,
                agree_before,
                visible_before,
                silhouette,
            ));
        }
        // Lost: from scratch, on the given mask or the searched region's
        // pixels near the object's depth. Adopted only when it agrees with
        // the depth; else the prediction stands and the next attempt waits.
        let restart = self.estimate_mask(frame, mask, &region, &shape, &predicted)?;
        let lost_state = |this: &mut Self| {
            this.retry_in = RETRY_FRAMES;
            this.last = Some((predicted, silhouette.clone()));
            state(
                TrackStatus::Lost,
                predicted,
                agree_before,
                visible_before,
                silhouette.clone(),
            )
        };
        if restart.count() < crate::SMALL_MASK_PX {
            return Ok(lost_state(self));
        }
        self.reinitialisations += 1;
        match self.full_estimate(frame, &restart) {
            Ok(e) if e.agreement >= cfg.min_agreement && e.visible >= cfg.min_visible => {
                // A look still due votes against this estimate, not the
                // lost one.
                self.looks.votes = vec![Rotation3::identity()];
                self.commit(frame, &restart, e, TrackStatus::Reinitialised)
            }
            Ok(e) => {
                let mut s = lost_state(self);
                s.timings.estimate_ms = e.estimate_ms;
                s.warnings = e.est.warnings;
                Ok(s)
            }
            // Whatever stopped the estimate (no pose, a region too small to
            // describe), the track goes on coasting.
            Err(_) => Ok(lost_state(self)),
        }
    }

    /// The object's whole silhouette at `pose` in `frame`.
    fn silhouette(
        &self,
        shape: &Shape,
        frame: &RgbdFrame,
        pose: &Sim3,
    ) -> Result<Mask, PipelineError> {
        let r = self
            .estimator
            .renderer
            .render(&shape.mesh, pose, frame.intrinsics())?;
        Ok(r.mask)
    }

    /// The depth points of `region` near the object's surface at `from`
    /// (the reference's, and the surface seen so far), as a fit target;
    /// `None` with too few.
    fn near_target(
        &self,
        frame: &RgbdFrame,
        region: &Mask,
        shape: &Shape,
        from: &Sim3,
    ) -> Result<Option<RefineTarget>, PipelineError> {
        let cfg = self.config;
        // Gate against surface samples, not vertices: a big triangle's
        // vertices can be far from points in its middle.
        let posed: Vec<Point3<f64>> = shape
            .samples
            .points
            .iter()
            .chain(&self.cloud.samples.points)
            .map(|v| from.apply(v))
            .collect();
        let index = PointIndex::new(&posed);
        let gate = self.gate(shape, from);
        let k = frame.intrinsics();
        let depth = frame.depth();
        let near = Mask::from_fn(region.width(), region.height(), |u, v| {
            let d = depth.get(u, v).copied().unwrap_or(0.0);
            if !(region.get(u, v).copied().unwrap_or(false) && DepthImage::is_valid_depth(d)) {
                return false;
            }
            let p = k.unproject_pixel(u, v, f64::from(d));
            index
                .nearest_one(&p)
                .is_some_and(|(_, d2)| d2.sqrt() <= gate)
        });
        if near.count() < crate::MIN_MASK_PX {
            return Ok(None);
        }
        Ok(Some(RefineTarget::from_frame(
            frame,
            &near,
            cfg.check_size,
            cfg.max_points,
        )?))
    }

    /// Rigid point-to-plane ICP from `from` to the depth points of
    /// [`Tracker::near_target`]. Against the surface seen so far, with the
    /// points that overlap it (within the gate of it at `from`), once it
    /// has [`MIN_CLOUD`] points and the overlap [`MIN_OVERLAP`]: a part
    /// coming into view is not pulled onto the seen part's edge, and joins
    /// the seen surface after the fit. With a
    /// [`TrackerConfig::reference_weight`], against the seen surface and
    /// the reference together, with all the near points. Else against the
    /// reference. Returns
    /// the pose and all the near points; `None` with too few.
    fn fit(
        &self,
        frame: &RgbdFrame,
        region: &Mask,
        shape: &Shape,
        from: &Sim3,
    ) -> Result<Option<Fitted>, PipelineError> {
        let Some(target) = self.near_target(frame, region, shape, from)? else {
            return Ok(None);
        };
        let rounds = self.config.icp_iterations;
        let cloud = &self.cloud.samples;
        let overlap = (self.config.seen_surface && cloud.points.len() >= MIN_CLOUD).then(|| {
            let posed: Vec<Point3<f64>> = cloud.points.iter().map(|p| from.apply(p)).collect();
            let index = PointIndex::new(&posed);
            let gate = self.gate(shape, from);
            let mut t = target.clone();
            t.points.retain(|p| {
                index
                    .nearest_one(p)
                    .is_some_and(|(_, d2)| d2.sqrt() <= gate)
            });
            t
        });
        let weight = self.config.reference_weight;
        let (pose, _) = match overlap.filter(|t| t.points.len() >= MIN_OVERLAP) {
            Some(_) if weight > 0.0 => {
                let mut both = (*shape.samples).clone();
                both.points.extend_from_slice(&cloud.points);
                both.normals.extend_from_slice(&cloud.normals);
                let visibility = Visibility::MeshAndFacing {
                    mesh: &shape.mesh,
                    on_mesh: shape.samples.points.len(),
                    weight,
                };
                icp_point_to_plane(&both, visibility, from, &target, rounds)?
            }
            Some(t) => icp_point_to_plane(cloud, Visibility::Facing, from, &t, rounds)?,
            None => icp_point_to_plane(
                &shape.samples,
                Visibility::Mesh(&shape.mesh),
                from,
                &target,
                rounds,
            )?,
        };
        if !finite(&pose) {
            return Ok(None);
        }
        Ok(Some(Fitted::new(pose, target.points)))
    }

    /// The later looks at a pose of frame `frame`
    /// ([`TrackerConfig::second_look`], [`TrackerConfig::third_look`]),
    /// with that pose as the first vote.
    fn looks_after(&self, frame: usize) -> Looks {
        let at = |k: usize| (k > 0).then_some(frame + k);
        Looks {
            second: at(self.config.second_look),
            third: at(self.config.second_look).and(at(self.config.third_look)),
            votes: vec![Rotation3::identity()],
        }
    }

    /// Whether the estimate `e` of a later look finds the track at `pose`
    /// flipped, so that it replaces it ([`Looks::decide`]); an estimate
    /// that sees less of the object than [`TrackerConfig::min_visible`]
    /// neither replaces the track nor votes.
    fn looks_flipped(&mut self, look: Look, pose: &Sim3, e: &Estimated, agree: f64) -> bool {
        if e.visible < self.config.min_visible {
            return false;
        }
        let vote = pose.rotation.inverse() * e.pose.rotation;
        let symmetric = crate::estimator::rotationally_symmetric(&self.reference.category);
        self.looks
            .decide(look, vote, e.agreement > agree, symmetric)
    }

    /// The mask a full estimate of this frame runs on: the given one, or
    /// the searched region's pixels near the object's depth at `pose`, off
    /// the table ([`off_support`]).
    fn estimate_mask(
        &self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
        region: &Mask,
        shape: &Shape,
        pose: &Sim3,
    ) -> Result<Mask, PipelineError> {
        match mask {
            Some(m) => Ok(m.clone()),
            None => {
                let near = self.near_depth(frame, region, shape, pose)?;
                off_support(frame, &near, self.estimator.config.upright.min_inlier_share)
            }
        }
    }

    /// Depth points farther than this from the object's surface at `pose`
    /// are not the object: `gate` of its size, at least 1 cm.
    fn gate(&self, shape: &Shape, pose: &Sim3) -> f64 {
        (self.config.gate * pose.scale * shape.mesh.diagonal()).max(0.01)
    }

    /// Starts the seen surface afresh from the depth points of `mask` near
    /// the reference at `pose`.
    fn seed_cloud(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        pose: &Sim3,
    ) -> Result<(), PipelineError> {
        self.cloud = Cloud::new(CLOUD_VOXEL, CLOUD_MAX);
        let Some(shape) = self.shape.clone() else {
            return Ok(());
        };
        if let Some(t) = self.near_target(frame, mask, &shape, pose)? {
            let f = Fitted::new(*pose, t.points);
            self.cloud.add(&f.points, &f.normals, pose);
        }
        Ok(())
    }

    /// Pixels of `region` whose depth lies within the object's depth range
    /// at `pose`, widened by a quarter of its size: where to look for it
    /// again.
    fn near_depth(
        &self,
        frame: &RgbdFrame,
        region: &Mask,
        shape: &Shape,
        pose: &Sim3,
    ) -> Result<Mask, PipelineError> {
        // A quarter of the size in front and behind: an occluder nearer
        // than that is not taken for the object.
        let size = 0.25 * pose.scale * shape.mesh.diagonal();
        let zs = shape.mesh.positions.iter().map(|v| pose.apply(&v.cast()).z);
        let (lo, hi) = zs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| {
            (a.min(z), b.max(z))
        });
        let depth = frame.depth();
        Ok(Mask::from_fn(region.width(), region.height(), |u, v| {
            let d = f64::from(depth.get(u, v).copied().unwrap_or(0.0));
            region.get(u, v).copied().unwrap_or(false) && d > lo - size && d < hi + size
        }))
    }

    /// The seen surface's camera-facing points at `pose` against the depth
    /// at their pixels ([`TrackerConfig::seen_check`]): the share that
    /// agrees (within the depth tolerance) among those that agree or are
    /// contradicted (the observed surface behind them); `None` with fewer
    /// than [`MIN_SEEN_CHECK`] of those.
    fn seen_agreement(&self, frame: &RgbdFrame, pose: &Sim3) -> Option<f64> {
        let k = frame.intrinsics();
        let depth = frame.depth();
        let tol = self.config.depth_tolerance_m;
        let (mut agree, mut contra) = (0usize, 0usize);
        for (p, n) in self
            .cloud
            .samples
            .points
            .iter()
            .zip(&self.cloud.samples.normals)
        {
            let q = pose.apply(p);
            let n = pose.rotation * n;
            if n.dot(&q.coords) >= 0.0 {
                continue;
            }
            let Some((x, y)) = k.project(&q) else {
                continue;
            };
            if x < 0.0 || y < 0.0 {
                continue;
            }
            let Some(o) = depth.get(x as u32, y as u32).copied() else {
                continue;
            };
            match depth_verdict(o, q.z, tol) {
                Some(true) => agree += 1,
                Some(false) => contra += 1,
                None => {}
            }
        }
        (agree + contra >= MIN_SEEN_CHECK).then(|| agree as f64 / (agree + contra) as f64)
    }

    /// The pose against the depth ([`DepthCheck`]).
    fn check(
        &self,
        shape: &Shape,
        frame: &RgbdFrame,
        pose: &Sim3,
    ) -> Result<DepthCheck, PipelineError> {
        let k = frame.intrinsics();
        let r = self.estimator.renderer.render(&shape.mesh, pose, k)?;
        let tol = self.config.depth_tolerance_m;
        let observed = frame.depth().as_slice();
        let (agree, contra, all) = agreement(&r.depth, observed, tol);
        let seen = not_hidden(&r.depth, frame.depth(), tol);
        // Nothing to compare (all hidden or without depth) contradicts nothing.
        let share = |a: usize, b: usize, none| if b == 0 { none } else { a as f64 / b as f64 };
        Ok(DepthCheck {
            agreement: share(agree, agree + contra, 1.0),
            visible: share(agree, all, 0.0),
            contradicted: share(contra, all, 0.0),
            seen,
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Rotation3, Vector3};

    use universal6d_core::{DepthImage, Intrinsics, Mask, RgbImage, RgbdFrame};

    use super::{Look, Looks, apart, covered, depth_verdict, off_support, slid};

    fn about_y(deg: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::y_axis(), deg.to_radians())
    }

    fn looks() -> Looks {
        Looks {
            second: Some(10),
            third: Some(30),
            votes: vec![Rotation3::identity()],
        }
    }

    #[test]
    fn the_looks_fall_due_in_turn_and_once() {
        let mut l = looks();
        assert_eq!(l.due(9), None);
        assert_eq!(l.due(10), Some(Look::Second));
        assert_eq!(l.due(11), None);
        assert_eq!(l.due(30), Some(Look::Third));
        assert_eq!(l.due(31), None);
        // A second look put off past the third's frame comes first.
        let mut late = looks();
        assert_eq!(late.due(35), Some(Look::Second));
        assert_eq!(late.due(35), Some(Look::Third));
    }

    #[test]
    fn two_of_three_estimates_replace_the_track() {
        let whole = false;
        // The second estimate is a flip (180 degrees about up) but agrees
        // less with the depth: the track stays, the vote is kept.
        let mut l = looks();
        assert!(!l.decide(Look::Second, about_y(180.0), false, whole));
        assert_eq!(l.votes.len(), 2);
        // The third agrees with the second (within 45 degrees): replaced,
        // and the votes are gone.
        assert!(l.decide(Look::Third, about_y(150.0), false, whole));
        assert!(l.votes.is_empty());
        // A third estimate that agrees with neither, or near the track,
        // leaves it.
        for third in [about_y(90.0), about_y(20.0)] {
            let mut l = looks();
            assert!(!l.decide(Look::Second, about_y(180.0), false, whole));
            assert!(!l.decide(Look::Third, third, false, whole));
        }
        // Near the track, the second estimate replaces nothing, however
        // well it agrees.
        assert!(!looks().decide(Look::Second, about_y(30.0), true, whole));
    }

    #[test]
    fn after_a_replacement_the_votes_are_relative_to_the_new_track() {
        let whole = false;
        // The second look replaces the track by its estimate, 120 degrees
        // about up from it: relative to the new track the first estimate
        // is at -120 degrees and the second at 0.
        let mut l = looks();
        assert!(l.decide(Look::Second, about_y(120.0), true, whole));
        assert!(apart(whole, &l.votes[0], &about_y(-120.0)) < 1e-6);
        // (Its own vote times its inverse rounds past the identity: the
        // angle must still be a number.)
        assert!(apart(whole, &l.votes[1], &Rotation3::identity()) < 1e-6);
        // A third estimate at +120 degrees from the new track agrees with
        // neither (with the votes left as they were, it would have agreed
        // with the second's +120 and replaced the track).
        assert!(!l.decide(Look::Third, about_y(120.0), false, whole));
        // One back at the first estimate's orientation does: two of three.
        let mut l = looks();
        assert!(l.decide(Look::Second, about_y(120.0), true, whole));
        assert!(l.decide(Look::Third, about_y(-110.0), false, whole));
    }

    #[test]
    fn a_lathe_shape_s_votes_compare_up_axes_only() {
        let up = true;
        // A spin about up is the same pose of a bottle.
        let mut l = looks();
        assert!(!l.decide(Look::Second, about_y(180.0), true, up));
        // Upside down (180 degrees about x) is not.
        let down = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        assert!((apart(true, &Rotation3::identity(), &down) - 180.0).abs() < 1e-9);
        assert!(looks().decide(Look::Second, down, true, up));
    }

    #[test]
    fn a_fit_that_hides_what_its_start_showed_slid_the_object_out_of_sight() {
        // The benchmark bottle: seen at 38 % where the fit started, 8 %
        // where it ended.
        assert!(slid(0.38, 0.08, 0.15));
        // Barely in view at the start and a little less after: the
        // occluder is coming over it, nothing slid.
        assert!(!slid(0.17, 0.14, 0.15));
        assert!(!slid(0.10, 0.0, 0.15));
        // Still in view after the fit.
        assert!(!slid(0.9, 0.2, 0.15));
    }

    #[test]
    fn a_prediction_behind_nearer_surfaces_is_covered_not_lost() {
        // The benchmark camera behind the occluder: nothing of it in view,
        // 69 of its 4690 pixels contradicted.
        assert!(covered(0.0, 69.0 / 4690.0, 0.15));
        // In view (a fifth of it agrees): its agreement is worth reading.
        assert!(!covered(0.2, 0.01, 0.15));
        // Gone: the table behind it shows through half its silhouette.
        assert!(!covered(0.02, 0.5, 0.15));
        assert!(!covered(0.0, 0.15, 0.15));
    }

    #[test]
    fn the_depth_agrees_contradicts_or_says_nothing() {
        // Within 1.5 cm of the surface either way: it agrees.
        assert_eq!(depth_verdict(0.510, 0.5, 0.015), Some(true));
        assert_eq!(depth_verdict(0.490, 0.5, 0.015), Some(true));
        // The table 10 cm behind: the surface would be seen, it is not there.
        assert_eq!(depth_verdict(0.6, 0.5, 0.015), Some(false));
        // Something 10 cm in front may hide it; no depth says nothing.
        assert_eq!(depth_verdict(0.4, 0.5, 0.015), None);
        assert_eq!(depth_verdict(0.0, 0.5, 0.015), None);
        assert_eq!(depth_verdict(f32::NAN, 0.5, 0.015), None);
    }

    /// A table 1 m away facing the camera, a box standing 10 cm in front
    /// of it over pixels 40..60 (both ways), and `depth_of` for the rest.
    fn table_and_box(depth_of: impl Fn(u32, u32) -> f32) -> RgbdFrame {
        let k = Intrinsics::new(100.0, 100.0, 50.0, 50.0, 100, 100).unwrap();
        let inside = |u: u32, v: u32| (40..60).contains(&u) && (40..60).contains(&v);
        let depth = DepthImage::from_fn(
            100,
            100,
            |u, v| {
                if inside(u, v) { 0.9 } else { depth_of(u, v) }
            },
        );
        RgbdFrame::new(RgbImage::filled(100, 100, [128; 3]), depth, k).unwrap()
    }

    #[test]
    fn the_table_round_the_foot_leaves_the_tracker_s_mask() {
        let frame = table_and_box(|_, _| 1.0);
        // The box's pixels and 6 pixels of table round them.
        let mask = Mask::from_fn(100, 100, |u, v| {
            (34..66).contains(&u) && (34..66).contains(&v)
        });
        let off = off_support(&frame, &mask, 0.5).unwrap();
        assert_eq!(mask.count(), 32 * 32);
        assert_eq!(off.count(), 20 * 20);
        assert_eq!(off.get(40, 40), Some(&true));
        assert_eq!(off.get(59, 59), Some(&true));
        assert_eq!(off.get(39, 50), Some(&false));
        // No plane round the mask (no depth there): the mask as it is.
        let frame = table_and_box(|_, _| 0.0);
        assert_eq!(off_support(&frame, &mask, 0.5).unwrap(), mask);
        // A plane holding less of the ring than asked: as it is too.
        let rough = table_and_box(|u, v| if (u + v) % 2 == 0 { 1.0 } else { 1.3 });
        assert_eq!(off_support(&rough, &mask, 0.6).unwrap(), mask);
    }
}
