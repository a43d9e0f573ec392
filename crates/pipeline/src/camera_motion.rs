//! The camera's own motion between the frames of a sequence (the
//! tracker's prediction; the paper has no tracker): a rigid point-to-plane
//! ICP of the frame's depth points against the last frame's,
//! `min sum ((R q + t - p) . n)^2` over pairs of a last-frame point `q`
//! (normal `n`) and this frame's nearest point `p`, with the points drawn
//! over the normals' directions (normal-space sampling, Rusinkiewicz and
//! Levoy 2001) and without the surfaces that moved in front on their own
//! (an occluder passing); then a second, short stage with only the pairs
//! within a few millimetres ([`EGO_FINE_REACH_M`]).

use universal6d_core::{DepthImage, Intrinsics, Mask, RgbdFrame, Sim3};
use universal6d_refine::{
    PlaneStep, RefineTarget, SurfaceSamples, Visibility, icp_point_to_plane_within, target_normals,
};

use crate::tracker::{finite, plausible};

/// ICP rounds of the camera's motion between frames.
const EGO_ROUNDS: usize = 10;
/// A camera-motion fit that differs from the last motion by more than
/// this turn (degrees) or shift (metres) jumped.
const EGO_JUMP_DEG: f64 = 1.0;
/// See [`EGO_JUMP_DEG`].
const EGO_JUMP_M: f64 = 0.01;
/// Frames in a row a jumping fit gives way to the last motion; then it
/// stands (the camera did change its motion).
const EGO_MAX_JUMPS: usize = 10;
/// Pairs of the camera-motion fit farther apart than this (metres) do not
/// count: the fit starts from the last motion, and a camera moving smoothly
/// brings the still scene within it.
const EGO_REACH_M: f64 = 0.03;
/// Damping of the camera-motion fit (see
/// [`universal6d_refine::ICP_DAMPING`]): only the directions the scene
/// leaves free; its points are drawn to constrain all six (measured with
/// it).
const EGO_DAMPING: f64 = 1e-6;
/// Rounds of the camera-motion fit's second stage, from the first's
/// result, with only the pairs within [`EGO_FINE_REACH_M`].
const EGO_FINE_ROUNDS: usize = 4;
/// Pairs of the second stage farther apart than this (metres) do not
/// count. The first stage's pairs reach [`EGO_REACH_M`], so that it locks
/// on from the last motion, and its cut-off stays there: a scene is so
/// much larger than the cut-off's floor (a share of the size) that the
/// floor never tightens. Pairs of a surface only one frame sees (a
/// background uncovered behind an object, the image border) then pull
/// every frame's motion the same way, and the error builds up over a
/// sequence. On the tracking benchmark's 20 sequences (seeds 0-19, 100
/// frames), the whole sequence's motion composed from the measured ones
/// was off by 1.92 degrees and 1.84 cm on average with one stage; with
/// this one (5 mm, 4 rounds), 1.38 degrees and 0.90 cm; with 1 cm, 1.31
/// degrees and 1.25 cm. A single stage of 10 rounds within 1 cm lost the
/// motion of 4 of the 20 sequences partway (sequence 6 from frame 14,
/// sequence 2 from frame 26: more than 1 degree off from there on).
const EGO_FINE_REACH_M: f64 = 0.005;
/// Depth points drawn per fitted point: the fit's points are picked from
/// them by [`normal_space_sample`].
const EGO_CANDIDATES: usize = 3;

/// A surface seen in front of the last frame's along the same ray (under the
/// predicted motion) by more than this (metres), or [`MOVED_SHARE`] of its
/// depth, moved in front on its own.
const MOVED_M: f64 = 0.03;
/// See [`MOVED_M`].
const MOVED_SHARE: f64 = 0.05;
/// Pixels (at 640 pixels of width; in proportion to it) the moved-in-front
/// pixels are eroded by before they seed the moved surface: a still
/// object's edge, off by the prediction's error, leaves a band of a few
/// pixels, an occluder that moves on its own a wide one.
const MOVED_ERODE_PX: f64 = 4.0;
/// Neighbouring pixels whose depths differ by less than this (metres), or
/// [`CONNECT_SHARE`] of the depth, lie on one surface.
const CONNECT_M: f64 = 0.02;
/// See [`CONNECT_M`].
const CONNECT_SHARE: f64 = 0.02;
/// A moved surface over this share of the frame's depth pixels is not an
/// occluder: the prediction is off, and nothing is left out.
const MOVED_MAX_SHARE: f64 = 0.35;

/// Bins of the normal directions' polar angle; the azimuth gets twice as many.
const NORMAL_BINS: usize = 8;

/// Indices of `count` of the points with `normals` (all when fewer): half
/// an even spread over them, half spread evenly over the directions of
/// their normals (the same number from each direction's bin, as far as it
/// has points), so that the few points of small objects' sides, which fix
/// the motion along a table that fills the view, are not outnumbered by
/// the table's. In the order of the points; deterministic.
fn normal_space_sample(normals: &[nalgebra::Vector3<f64>], count: usize) -> Vec<usize> {
    let n = normals.len();
    if n <= count {
        return (0..n).collect();
    }
    let mut taken = vec![false; n];
    let even = count / 2;
    for k in 0..even {
        taken[k * n / even] = true;
    }
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); 2 * NORMAL_BINS * NORMAL_BINS];
    for (i, m) in normals.iter().enumerate() {
        if taken[i] {
            continue;
        }
        let polar = m.z.clamp(-1.0, 1.0).acos() / std::f64::consts::PI;
        let azimuth = (m.y.atan2(m.x) / std::f64::consts::TAU).rem_euclid(1.0);
        let a = ((polar * NORMAL_BINS as f64) as usize).min(NORMAL_BINS - 1);
        let b = ((azimuth * (2 * NORMAL_BINS) as f64) as usize).min(2 * NORMAL_BINS - 1);
        bins[a * 2 * NORMAL_BINS + b].push(i);
    }
    // Water-filling: the largest quota q with sum min(len, q) <= the rest.
    let rest = count - even;
    let mut sizes: Vec<usize> = bins.iter().map(Vec::len).filter(|l| *l > 0).collect();
    sizes.sort_unstable();
    let (mut left, mut q) = (rest, 0);
    for (j, &len) in sizes.iter().enumerate() {
        let share = left / (sizes.len() - j);
        if len <= share {
            left -= len;
        } else {
            q = share;
            break;
        }
        q = len;
    }
    for bin in &bins {
        let take = bin.len().min(q);
        for k in 0..take {
            taken[bin[k * bin.len() / take]] = true;
        }
    }
    (0..n).filter(|&i| taken[i]).collect()
}

/// The pixels of the surfaces that moved in front on their own between the
/// last frame (`last`, its depth in intrinsics `k`) and `frame`, under the
/// predicted motion `motion` (last camera to this one): pixels whose
/// surface lies in front of what the last frame saw along the same ray
/// (a still scene seen from a moving camera hides nothing nearer; a
/// passing occluder does), eroded so that a still object's edge (off by
/// the prediction's error) does not count, then grown over the surfaces
/// they lie on (neighbours of continuous depth). Empty when that would
/// cover more than [`MOVED_MAX_SHARE`] of the depth pixels.
fn moved_in_front(frame: &RgbdFrame, last: &DepthImage, k: &Intrinsics, motion: &Sim3) -> Mask {
    let depth = frame.depth();
    let (w, h) = depth.size();
    let back = motion.inverse();
    let at = |u: u32, v: u32| {
        depth
            .get(u, v)
            .copied()
            .filter(|d| DepthImage::is_valid_depth(*d))
    };
    let front = Mask::from_fn(w, h, |u, v| {
        let Some(d) = at(u, v) else { return false };
        let p = back.apply(&frame.intrinsics().unproject_pixel(u, v, f64::from(d)));
        let Some((x, y)) = k.project(&p) else {
            return false;
        };
        if x < 0.0 || y < 0.0 {
            return false;
        }
        match last.get(x as u32, y as u32).copied() {
            Some(before) if DepthImage::is_valid_depth(before) => {
                p.z < f64::from(before) - MOVED_M.max(MOVED_SHARE * p.z)
            }
            _ => false,
        }
    });
    let erode = (MOVED_ERODE_PX * f64::from(w) / 640.0).round().max(1.0) as i32;
    let seeds = front.grown(-erode);
    // Grow the seeds over continuous depth (4-neighbours).
    let mut moved = Mask::filled(w, h, false);
    let mut stack: Vec<(u32, u32)> = Vec::new();
    for v in 0..h {
        for u in 0..w {
            if seeds.get(u, v) == Some(&true)
                && let Some(m) = moved.get_mut(u, v).filter(|m| !**m)
            {
                *m = true;
                stack.push((u, v));
            }
        }
    }
    while let Some((u, v)) = stack.pop() {
        let Some(d) = at(u, v) else { continue };
        let near = [
            (u.wrapping_sub(1), v),
            (u + 1, v),
            (u, v.wrapping_sub(1)),
            (u, v + 1),
        ];
        for (a, b) in near {
            let Some(e) = at(a, b) else { continue };
            let gap = f64::from((e - d).abs());
            if gap >= CONNECT_M.max(CONNECT_SHARE * f64::from(d)) {
                continue;
            }
            if let Some(m) = moved.get_mut(a, b).filter(|m| !**m) {
                *m = true;
                stack.push((a, b));
            }
        }
    }
    let valid = depth
        .as_slice()
        .iter()
        .filter(|d| DepthImage::is_valid_depth(**d))
        .count();
    if moved.count() as f64 > MOVED_MAX_SHARE * valid as f64 {
        return Mask::filled(w, h, false);
    }
    moved
}

/// The camera's own motion between consecutive frames, measured by a rigid
/// point-to-plane ICP of the frame's depth points against the last frame's
/// (the scene mostly stands still). The points are drawn half evenly over
/// the image, half evenly over their normals' directions (a table filling
/// the view must not outnumber the objects' sides, which fix the slide
/// along it), and leave out the surfaces that moved in front of what the
/// last frame saw (an occluder passing); a second stage refits with only
/// the pairs within 5 mm. One per camera: several [`Tracker`](crate::Tracker)s of the objects of one
/// sequence can share it through [`Tracker::track_moved`](crate::Tracker::track_moved).
///
/// ```
/// use universal6d_pipeline::{CameraMotion, Sim3};
/// use universal6d_synth::{Sequence, SequenceConfig};
///
/// let mut cfg = SequenceConfig::default();
/// cfg.frames = 2;
/// let seq = Sequence::new(2, &cfg).unwrap();
/// let mut ego = CameraMotion::new(2000);
/// // The first frame has nothing to move from.
/// assert_eq!(ego.update(&seq.frame(0).unwrap().frame), Sim3::identity());
/// let m = ego.update(&seq.frame(1).unwrap().frame);
/// assert!(m.rotation_angle_deg(&Sim3::identity()) < 15.0);
/// ```
#[derive(Debug, Clone, Default)]
pub struct CameraMotion {
    points: usize,
    /// The last frame.
    last: Option<Last>,
    /// Frames in a row whose fit jumped away from the last motion.
    jumps: usize,
    /// Whether the last motion was fitted (not the first frame's identity).
    fitted: bool,
}

/// What [`CameraMotion`] keeps of the last frame.
#[derive(Debug, Clone)]
struct Last {
    /// Its depth points with normals (camera frame): the next fit's model.
    samples: SurfaceSamples,
    /// The motion measured into it (the next fit's start).
    motion: Sim3,
    /// Its depth and intrinsics (what moved in front is found against it).
    depth: DepthImage,
    intrinsics: Intrinsics,
}

/// One stage of the camera-motion fit: the last frame's points fitted to
/// this frame's `target` from `from`, `rounds` rounds, only the pairs
/// within `reach_m` counting; `None` when the fit fails.
fn stage(
    last: &Last,
    from: &Sim3,
    target: &RefineTarget,
    normals: &[nalgebra::Vector3<f64>],
    rounds: usize,
    reach_m: f64,
) -> Option<Sim3> {
    match icp_point_to_plane_within(
        &last.samples,
        Visibility::Facing,
        from,
        target,
        normals,
        rounds,
        reach_m,
        PlaneStep::damped(EGO_DAMPING),
    ) {
        Ok((m, _)) if finite(&m) => Some(m),
        _ => None,
    }
}

impl CameraMotion {
    /// Fitting `points` depth points of each frame (at least 100).
    pub fn new(points: usize) -> Self {
        Self {
            points: points.max(100),
            last: None,
            jumps: 0,
            fitted: false,
        }
    }

    /// The camera's motion from the last frame into `frame` — a world
    /// point seen at `x` then is seen at `motion.apply(x)` now — and
    /// `frame` kept for the next call. The identity on the first frame, and
    /// when the fit fails or moves more than a camera does between frames
    /// (15 degrees, 30 cm). Surfaces that moved in front on their own since
    /// the last frame (an occluder passing; see the module) are left out of
    /// the fit. The camera moves smoothly: a fit that jumps from the last
    /// motion (by more than 1 degree or 1 cm) gives way to the last motion,
    /// for at most 10 frames in a row.
    pub fn update(&mut self, frame: &RgbdFrame) -> Sim3 {
        let (w, h) = frame.depth().size();
        let keep = match &self.last {
            Some(l) => moved_in_front(frame, &l.depth, &l.intrinsics, &l.motion).map(|m| !m),
            None => Mask::filled(w, h, true),
        };
        let Ok(mut target) =
            RefineTarget::from_frame(frame, &keep, 64, self.points * EGO_CANDIDATES)
        else {
            self.reset();
            return Sim3::identity();
        };
        // This frame's normals: the fit's target normals now, the model's
        // next frame.
        let mut normals = target_normals(&target);
        let pick = normal_space_sample(&normals, self.points);
        target.points = pick.iter().map(|&i| target.points[i]).collect();
        normals = pick.iter().map(|&i| normals[i]).collect();
        let motion = match &self.last {
            // From the last motion: the camera moves smoothly.
            Some(l) if target.points.len() >= 100 => {
                match stage(l, &l.motion, &target, &normals, EGO_ROUNDS, EGO_REACH_M) {
                    Some(m) => {
                        // The second stage from the first's result (kept
                        // when it fails).
                        let fine =
                            stage(l, &m, &target, &normals, EGO_FINE_ROUNDS, EGO_FINE_REACH_M)
                                .unwrap_or(m);
                        // More than a hand-held or robot camera moves
                        // between frames: a failed fit.
                        plausible(&fine, 15.0, 0.3)
                    }
                    None => Sim3::identity(),
                }
            }
            _ => Sim3::identity(),
        };
        // A camera moves smoothly: a fit that jumps from the last motion
        // gives way to the last motion, for at most EGO_MAX_JUMPS frames in
        // a row.
        let motion = match &self.last {
            Some(l)
                if self.fitted
                    && self.jumps < EGO_MAX_JUMPS
                    && (motion.rotation_angle_deg(&l.motion) > EGO_JUMP_DEG
                        || (motion.translation - l.motion.translation).norm() > EGO_JUMP_M) =>
            {
                self.jumps += 1;
                l.motion
            }
            _ => {
                self.jumps = 0;
                self.fitted = self.last.is_some();
                motion
            }
        };
        self.last = Some(Last {
            samples: SurfaceSamples {
                points: target.points,
                normals,
                triangles: Vec::new(),
            },
            motion,
            depth: frame.depth().clone(),
            intrinsics: *frame.intrinsics(),
        });
        motion
    }

    /// Forgets the last frame.
    pub fn reset(&mut self) {
        self.last = None;
        self.jumps = 0;
        self.fitted = false;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use nalgebra::Vector3;
    use universal6d_core::RgbImage;

    /// The motions measured over `frames` frames of sequence `seed`,
    /// composed, against the exact one: (degrees, cm at the look-at point).
    fn composed_error(seed: u64, frames: usize) -> (f64, f64) {
        use universal6d_synth::{Sequence, SequenceConfig};
        let mut cfg = SequenceConfig::default();
        cfg.frames = frames;
        let seq = Sequence::new(seed, &cfg).unwrap();
        let mut ego = CameraMotion::new(3000);
        let mut composed = Sim3::identity();
        let first = seq.frame(0).unwrap();
        ego.update(&first.frame);
        let mut last = first.world_to_camera;
        for i in 1..frames {
            let f = seq.frame(i).unwrap();
            composed = ego.update(&f.frame).compose(&composed);
            last = f.world_to_camera;
        }
        let exact = last.compose(&first.world_to_camera.inverse());
        // The point the camera looks at, in the first camera's frame.
        let c = first
            .world_to_camera
            .apply(&nalgebra::Point3::new(0.0, 0.04, 0.0));
        (
            composed.rotation_angle_deg(&exact),
            (composed.apply(&c) - exact.apply(&c)).norm() * 100.0,
        )
    }

    #[test]
    fn the_second_stage_keeps_the_error_from_building_up() {
        // 40 frames (4 s) of two benchmark sequences. With the first stage
        // alone the composed motion was off by 5.59 degrees and 1.66 cm
        // (sequence 1) and 1.24 degrees and 2.59 cm (sequence 19); with
        // both, 0.19 degrees and 0.70 cm, and 1.05 degrees and 0.66 cm.
        let (deg, cm) = composed_error(1, 40);
        assert!(deg < 0.5 && cm < 1.0, "sequence 1: {deg} degrees, {cm} cm");
        let (deg, cm) = composed_error(19, 40);
        assert!(deg < 1.2 && cm < 1.0, "sequence 19: {deg} degrees, {cm} cm");
    }

    #[test]
    fn normal_space_sampling_gives_the_rare_directions_their_share() {
        // 900 points of a table (normals along z) and 100 of an object's
        // side (along x), the side last.
        let normals: Vec<Vector3<f64>> = (0..1000)
            .map(|i| if i < 900 { Vector3::z() } else { Vector3::x() })
            .collect();
        let pick = normal_space_sample(&normals, 200);
        assert_eq!(pick.len(), 200);
        assert!(pick.windows(2).all(|w| w[0] < w[1]));
        // Half evenly (every 10th: 10 of the side), half by direction: 50
        // from each of the two directions' bins.
        assert_eq!(pick.iter().filter(|&&i| i >= 900).count(), 60);
        // Fewer points than asked for: all of them.
        assert_eq!(normal_space_sample(&normals[..150], 200).len(), 150);
    }

    fn frame(depth: impl Fn(u32, u32) -> f32) -> RgbdFrame {
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        RgbdFrame::new(
            RgbImage::filled(640, 480, [100, 100, 100]),
            DepthImage::from_fn(640, 480, depth),
            k,
        )
        .unwrap()
    }

    #[test]
    fn a_surface_that_moved_in_front_is_found_and_a_still_edge_is_not() {
        // The last frame: a wall at 1 m with a box at 0.8 m in columns
        // 300-339. This frame, the camera still: the box seen 2 pixels to
        // the right (the prediction's error at a still object's edge), and
        // a bar at 0.5 m in columns 100-159 that was not there.
        let last = frame(|u, _| if (300..340).contains(&u) { 0.8 } else { 1.0 });
        let now = frame(|u, _| {
            if (100..160).contains(&u) {
                0.5
            } else if (302..342).contains(&u) {
                0.8
            } else {
                1.0
            }
        });
        let k = *last.intrinsics();
        let moved = moved_in_front(&now, last.depth(), &k, &Sim3::identity());
        // All of the bar, grown from its eroded core over its depth, and
        // nothing else.
        assert_eq!(moved.count(), 60 * 480);
        assert!((100..160).all(|u| moved.get(u, 240) == Some(&true)));
        assert_eq!(moved.get(340, 240), Some(&false));
        assert_eq!(moved.get(99, 240), Some(&false));
        // The camera moved: the same scene, predicted with that motion,
        // moved nothing in front.
        let motion = Sim3 {
            translation: Vector3::new(0.0, 0.0, -0.1),
            ..Sim3::identity()
        };
        let nearer = frame(|_, _| 0.9);
        let flat = frame(|_, _| 1.0);
        let none = moved_in_front(&nearer, flat.depth(), &k, &motion);
        assert_eq!(none.count(), 0);
        // Without the motion, the whole view came 10 cm nearer: more than
        // an occluder covers, so nothing is left out.
        let all = moved_in_front(&nearer, flat.depth(), &k, &Sim3::identity());
        assert_eq!(all.count(), 0);
    }
}
