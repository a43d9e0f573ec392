//! Seeded RGB-D sequences for tracking: one tabletop layout seen by a
//! camera on a smooth path, optionally with an object turning on the table
//! and an occluder crossing the view.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::{Mesh, RgbdFrame, Sim3};

use crate::SynthError;
use crate::scene::{Layout, SceneConfig, SceneObject, camera, layout, range, shoot};

/// Settings of a sequence. The defaults are the tracking benchmark's.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SequenceConfig {
    /// The layout, camera ranges (distance, elevation, roll), depth noise
    /// and mask jitter of every frame.
    pub scene: SceneConfig,
    /// Frames.
    pub frames: usize,
    /// Frames per second. 10 by default: about what the tracker sustains
    /// on 2 CPU cores, so these are the frames it would actually see.
    pub fps: f64,
    /// Largest camera rotation rate, degrees per second: the sum of the
    /// azimuth, elevation and roll rates never exceeds it.
    pub max_rate_deg_s: f64,
    /// Probability that one object turns on the table (a turntable motion
    /// about its own vertical axis at 10-30 degrees per second).
    pub motion_probability: f64,
    /// Probability that an occluder (a bar like an arm) crosses the view in
    /// front of the objects once, for about 2 seconds.
    pub occlusion_probability: f64,
}

impl Default for SequenceConfig {
    fn default() -> Self {
        Self {
            scene: SceneConfig {
                roll_deg: 30.0,
                ..SceneConfig::default()
            },
            frames: 100,
            fps: 10.0,
            max_rate_deg_s: 30.0,
            motion_probability: 0.3,
            occlusion_probability: 0.5,
        }
    }
}

/// One frame of a [`Sequence`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct SequenceFrame {
    /// Index in the sequence.
    pub index: usize,
    /// Time, seconds.
    pub time_s: f64,
    /// Colour, noisy depth and intrinsics.
    pub frame: RgbdFrame,
    /// The objects visible in this frame (at least
    /// [`SceneConfig::min_visible_px`] pixels), with their ground truth.
    /// Ids (`q<seed>_<index>`) are the same in every frame.
    pub objects: Vec<SceneObject>,
    /// Whether the occluder is in view.
    pub occluded: bool,
    /// The camera's pose: world to camera (ground truth; the camera's
    /// motion from frame `a` to `b` is `b.world_to_camera ∘ a.world_to_camera⁻¹`).
    pub world_to_camera: Sim3,
}

/// The camera path: smooth functions of time.
#[derive(Debug, Clone, Copy)]
struct Path {
    target: Vector3<f64>,
    dist: (f64, f64, f64, f64),
    elev: (f64, f64, f64, f64),
    roll: (f64, f64, f64, f64),
    az0: f64,
    az_rate: f64,
}

/// `base + amplitude * sin(2 pi t / period + phase)`.
fn wave((base, amplitude, period, phase): (f64, f64, f64, f64), t: f64) -> f64 {
    base + amplitude * (std::f64::consts::TAU * t / period + phase).sin()
}

/// A seeded sequence: frames are rendered on demand ([`Sequence::frame`]),
/// each deterministic from the seed and its index, so a sequence of any
/// length costs the memory of one frame.
#[derive(Debug)]
pub struct Sequence {
    /// The seed that reproduces it.
    pub seed: u64,
    /// Its settings.
    pub config: SequenceConfig,
    layout: Layout,
    path: Path,
    /// The turning object and its rate (radians per second).
    turning: Option<(usize, f64)>,
    /// Start time (s), duration (s), depth (share of the camera distance),
    /// direction (+1 left to right) of the occluder's pass.
    occluder: Option<(f64, f64, f64, f64)>,
}

impl std::fmt::Debug for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Layout")
            .field("objects", &self.placed.len())
            .finish()
    }
}

impl Sequence {
    /// The sequence of `seed`.
    ///
    /// ```
    /// use universal6d_synth::{Sequence, SequenceConfig};
    ///
    /// let mut cfg = SequenceConfig::default();
    /// cfg.frames = 3;
    /// let seq = Sequence::new(5, &cfg).unwrap();
    /// let (a, b) = (seq.frame(0).unwrap(), seq.frame(1).unwrap());
    /// assert_eq!(b.time_s, 0.1);
    /// // The same objects, seen from a slightly different place.
    /// assert_eq!(a.objects[0].id, b.objects[0].id);
    /// assert!(seq.frame(3).is_err());
    /// ```
    ///
    /// # Errors
    /// [`SynthError::Config`] for an invalid configuration.
    pub fn new(seed: u64, cfg: &SequenceConfig) -> Result<Self, SynthError> {
        let ok = cfg.frames > 0
            && cfg.fps.is_finite()
            && cfg.fps > 0.0
            && cfg.max_rate_deg_s.is_finite()
            && cfg.max_rate_deg_s >= 0.0;
        if !ok {
            return Err(SynthError::Config(
                "a sequence needs frames >= 1, fps > 0 and max_rate_deg_s >= 0".into(),
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e9_0e9c_e5e9_0e9c);
        let layout = layout(&mut rng, &cfg.scene)?;
        let s = &cfg.scene;
        let max = cfg.max_rate_deg_s;
        // Rates: azimuth 30-60 % of the maximum, elevation and roll waves
        // whose peak rates (2 pi A / T) are at most 25 % and 15 % of it.
        let az_rate =
            rng.random_range(0.3..=0.6) * max * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (e_lo, e_hi) = s.elevation_deg;
        let elev_period = rng.random_range(6.0..12.0);
        let elev_amp = (0.25 * max * elev_period / std::f64::consts::TAU).min((e_hi - e_lo) / 2.0);
        let elev_base = range(
            &mut rng,
            (e_lo + elev_amp, (e_hi - elev_amp).max(e_lo + elev_amp)),
        );
        let roll_period = rng.random_range(6.0..12.0);
        let roll_amp = (0.15 * max * roll_period / std::f64::consts::TAU).min(s.roll_deg);
        let roll_base = rng.random_range(-1.0..=1.0) * (s.roll_deg - roll_amp).max(0.0);
        let (d_lo, d_hi) = s.distance;
        let dist_amp = ((d_hi - d_lo) / 2.0).min(0.15);
        let dist_base = range(
            &mut rng,
            (d_lo + dist_amp, (d_hi - dist_amp).max(d_lo + dist_amp)),
        );
        let mut phase = || rng.random_range(0.0..std::f64::consts::TAU);
        let path = Path {
            target: Vector3::new(0.0, 0.04, 0.0),
            dist: (dist_base, dist_amp, 9.0, phase()),
            elev: (elev_base, elev_amp, elev_period, phase()),
            roll: (roll_base, roll_amp, roll_period, phase()),
            az0: phase(),
            az_rate: az_rate.to_radians(),
        };
        let turning = (!layout.placed.is_empty()
            && rng.random_bool(cfg.motion_probability.clamp(0.0, 1.0)))
        .then(|| {
            let i = rng.random_range(0..layout.placed.len());
            let rate = rng.random_range(10.0..=30.0f64).to_radians();
            (i, if rng.random_bool(0.5) { rate } else { -rate })
        });
        let duration = cfg.frames as f64 / cfg.fps;
        let occluder = rng
            .random_bool(cfg.occlusion_probability.clamp(0.0, 1.0))
            .then(|| {
                let pass = 2.0f64.min(duration);
                let start = rng.random_range(0.0..=(duration - pass).max(0.0));
                let depth = rng.random_range(0.45..0.6);
                let dir = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                (start, pass, depth, dir)
            });
        Ok(Self {
            seed,
            config: cfg.clone(),
            layout,
            path,
            turning,
            occluder,
        })
    }

    /// The id of the object that turns on the table (as in
    /// [`SequenceFrame::objects`]), if one does.
    pub fn turning_object(&self) -> Option<String> {
        self.turning
            .map(|(i, _)| format!("{}{i}", self.id_prefix()))
    }

    /// What the objects' ids start with: `q<seed>_`, then the index.
    fn id_prefix(&self) -> String {
        format!("q{}_", self.seed)
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.config.frames
    }

    /// Whether it has no frames (never: [`Sequence::new`] refuses 0).
    pub fn is_empty(&self) -> bool {
        self.config.frames == 0
    }

    /// The world-to-camera transform at time `t` (seconds).
    fn world_to_cam(&self, t: f64) -> Result<Sim3, SynthError> {
        let p = &self.path;
        camera(
            p.target,
            wave(p.dist, t),
            wave(p.elev, t),
            p.az0 + p.az_rate * t,
            wave(p.roll, t),
        )
    }

    /// Each object's motion at time `t` (world frame).
    fn motions(&self, t: f64) -> Vec<Sim3> {
        (0..self.layout.placed.len())
            .map(|i| match self.turning {
                Some((j, rate)) if j == i => {
                    let c = self.layout.placed[i].metric_to_world.translation;
                    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), rate * t);
                    Sim3::rigid(r, c - r * c)
                }
                _ => Sim3::identity(),
            })
            .collect()
    }

    /// The occluder in world coordinates at time `t`, when in view: a
    /// 6 x 40 x 6 cm bar, upright in the image, sweeping across it in front
    /// of the objects.
    fn occluder(&self, t: f64, world_to_cam: &Sim3) -> Result<Option<Mesh>, SynthError> {
        let Some((start, pass, depth, dir)) = self.occluder else {
            return Ok(None);
        };
        let s = (t - start) / pass;
        if !(0.0..=1.0).contains(&s) {
            return Ok(None);
        }
        let z = depth * wave(self.path.dist, t);
        let k = &self.config.scene.intrinsics;
        // Across the image's width at that depth, plus the bar's width.
        let half = z * f64::from(k.width) / (2.0 * k.fx) + 0.05;
        let x = dir * (2.0 * s - 1.0) * half;
        let cam_to_world = world_to_cam.inverse();
        let (w, h) = (0.03, 0.2);
        let corners: Vec<Point3<f32>> = (0..8)
            .map(|c| {
                let p = Point3::new(
                    x + if c & 1 == 0 { -w } else { w },
                    if c & 2 == 0 { -h } else { h },
                    z + if c & 4 == 0 { -w } else { w },
                );
                cam_to_world.apply(&p).cast()
            })
            .collect();
        let faces = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        let triangles = faces
            .iter()
            .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
            .collect();
        let mut bar = Mesh::new(corners, triangles)?;
        bar.colors = Some(vec![[0.80, 0.62, 0.50]; 8]);
        Ok(Some(bar))
    }

    /// Frame `index`, rendered now.
    ///
    /// # Errors
    /// [`SynthError::Config`] past the last frame; rendering failures.
    pub fn frame(&self, index: usize) -> Result<SequenceFrame, SynthError> {
        if index >= self.config.frames {
            return Err(SynthError::Config(format!(
                "frame {index} of a sequence of {} frames",
                self.config.frames
            )));
        }
        let t = index as f64 / self.config.fps;
        let world_to_cam = self.world_to_cam(t)?;
        let motions = self.motions(t);
        let bar = self.occluder(t, &world_to_cam)?;
        let world = self.layout.world(&motions, bar.as_slice());
        let mut rng = ChaCha8Rng::seed_from_u64(
            (self.seed ^ 0x0f4a_3e00_0000_0000).wrapping_add(index as u64),
        );
        let (frame, objects) = shoot(
            &self.layout,
            &world,
            &motions,
            &world_to_cam,
            &self.config.scene,
            &mut rng,
            &self.id_prefix(),
        )?;
        Ok(SequenceFrame {
            index,
            time_s: t,
            frame,
            objects,
            occluded: bar.is_some(),
            world_to_camera: world_to_cam,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_camera_moves_smoothly_within_the_rate() {
        let cfg = SequenceConfig::default();
        for seed in 0..20 {
            let seq = Sequence::new(seed, &cfg).unwrap();
            let mut prev = seq.world_to_cam(0.0).unwrap();
            for i in 1..cfg.frames {
                let t = i as f64 / cfg.fps;
                let now = seq.world_to_cam(t).unwrap();
                let turned = prev.rotation_angle_rad(&now).to_degrees();
                assert!(
                    turned <= cfg.max_rate_deg_s / cfg.fps + 1e-9,
                    "seed {seed} frame {i}: {turned} deg"
                );
                // The scene centre stays 0.5-1.2 m away.
                let d = now.apply(&Point3::new(0.0, 0.04, 0.0)).coords.norm();
                assert!((0.5 - 1e-9..=1.2 + 1e-9).contains(&d), "{d}");
                prev = now;
            }
        }
    }

    #[test]
    fn frames_are_deterministic_and_tracked_objects_keep_their_ids() {
        let cfg = SequenceConfig {
            frames: 12,
            motion_probability: 1.0,
            occlusion_probability: 1.0,
            ..SequenceConfig::default()
        };
        let seq = Sequence::new(3, &cfg).unwrap();
        let a = seq.frame(5).unwrap();
        let b = Sequence::new(3, &cfg).unwrap().frame(5).unwrap();
        assert_eq!(a.frame.depth().as_slice(), b.frame.depth().as_slice());
        assert_eq!(a.objects.len(), b.objects.len());
        let first = seq.frame(0).unwrap();
        for o in &a.objects {
            assert!(o.id.starts_with("q3_"));
            // An object keeps its id, category and shape from frame to frame,
            // and moves by at most a few centimetres in 0.5 s.
            if let Some(f) = first.objects.iter().find(|f| f.id == o.id) {
                assert_eq!(f.category, o.category);
                assert_eq!(f.extents, o.extents);
                let moved = (f.pose.translation - o.pose.translation).norm();
                assert!(moved < 0.2, "{} moved {moved} m", o.id);
            }
        }
        // The turning object turns in the world by its rate.
        let (j, rate) = seq.turning.unwrap();
        assert_eq!(seq.turning_object(), Some(format!("q3_{j}")));
        let m = seq.motions(1.0)[j];
        assert!((m.rotation_angle_rad(&Sim3::identity()) - rate.abs()).abs() < 1e-9);
        assert!(seq.frame(12).is_err());
        assert!(
            Sequence::new(
                0,
                &SequenceConfig {
                    fps: 0.0,
                    ..SequenceConfig::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn the_occluder_crosses_the_view_and_hides_objects() {
        let cfg = SequenceConfig {
            frames: 100,
            occlusion_probability: 1.0,
            motion_probability: 0.0,
            ..SequenceConfig::default()
        };
        let seq = Sequence::new(1, &cfg).unwrap();
        let (start, pass, _, _) = seq.occluder.unwrap();
        let mid = ((start + pass / 2.0) * cfg.fps).round() as usize;
        let f = seq.frame(mid).unwrap();
        assert!(f.occluded);
        // In front of everything: its pixels are the nearest in the frame.
        let before = seq
            .frame(((start * cfg.fps) as usize).saturating_sub(1))
            .unwrap();
        assert!(!before.occluded || start == 0.0);
        let near = |fr: &SequenceFrame| {
            fr.frame
                .depth()
                .as_slice()
                .iter()
                .filter(|d| **d > 0.0)
                .fold(f32::INFINITY, |a, d| a.min(*d))
        };
        assert!(near(&f) < near(&before), "{} {}", near(&f), near(&before));
    }
}
