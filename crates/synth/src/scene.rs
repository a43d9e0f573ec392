//! Seeded tabletop scenes: procedural instances on a tiled table, seen by a
//! REAL275 camera from a random distance, elevation, azimuth and roll, with
//! depth noise, dropouts and perturbed masks.

use nalgebra::{Point3, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::{Category, DepthImage, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_render::{CpuRasterizer, NO_TRIANGLE, Renderer, look_at};

use crate::SynthError;
use crate::paint::Paint;
use crate::shapes::{instance, instance_parts, table};

/// Settings of the generator. The defaults are the benchmark's.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SceneConfig {
    /// Fewest and most objects per scene.
    pub objects: (usize, usize),
    /// Camera distance to the scene centre, metres.
    pub distance: (f64, f64),
    /// Camera elevation above the table, degrees.
    pub elevation_deg: (f64, f64),
    /// Largest camera roll about its viewing axis, degrees (uniform in ±).
    pub roll_deg: f64,
    /// Probability that an object is tilted off upright.
    pub tilt_probability: f64,
    /// Tilt angle range, degrees.
    pub tilt_deg: (f64, f64),
    /// Depth noise standard deviation at 1 m (grows with the square of depth), metres.
    pub depth_noise: f64,
    /// Share of depth pixels dropped at random (plus half of the pixels at depth edges).
    pub dropout: f64,
    /// Largest mask perturbation (dilation or erosion), pixels.
    pub mask_jitter_px: u32,
    /// Objects with fewer visible pixels are left out of the ground truth.
    pub min_visible_px: usize,
    /// Camera intrinsics (image size included).
    pub intrinsics: Intrinsics,
    /// Categories to draw from.
    pub categories: Vec<Category>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            objects: (3, 5),
            distance: (0.5, 1.2),
            elevation_deg: (10.0, 70.0),
            roll_deg: 45.0,
            tilt_probability: 0.3,
            tilt_deg: (10.0, 40.0),
            depth_noise: 0.002,
            dropout: 0.02,
            mask_jitter_px: 3,
            min_visible_px: 300,
            intrinsics: Intrinsics::real275(),
            categories: Category::nocs().to_vec(),
        }
    }
}

/// One annotated object of a scene.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct SceneObject {
    /// Stable identifier: `s<seed>_<index>`.
    pub id: String,
    /// Category.
    pub category: Category,
    /// Perturbed instance mask (what a detector would give).
    pub mask: Mask,
    /// Exact visible mask before perturbation.
    pub true_mask: Mask,
    /// Canonical (NOCS: centred, unit diagonal) object frame to camera.
    pub pose: Sim3,
    /// Canonical-frame box extents (the metric box is `pose.scale * extents`).
    pub extents: Vector3<f64>,
    /// Whether the object was tilted off upright.
    pub tilted: bool,
    /// The instance itself, in metres in its own frame (what a CAD model of
    /// this very object would be; the BOP writer's model).
    pub mesh: Mesh,
    /// `mesh`'s frame to camera: a rigid transform (scale 1).
    pub mesh_pose: Sim3,
    /// For a mug: whether its handle is visible (at least
    /// [`HANDLE_VISIBLE_PX`] pixels of it in the true mask), so that its full
    /// rotation is defined. `false` for other categories.
    pub handle_visible: bool,
}

/// Visible handle pixels from which a mug's handle counts as visible.
pub const HANDLE_VISIBLE_PX: usize = 30;

/// A generated RGB-D frame with its ground truth.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Scene {
    /// The seed that reproduces it.
    pub seed: u64,
    /// Colour, noisy depth (millimetre quantised) and intrinsics.
    pub frame: RgbdFrame,
    /// Visible objects.
    pub objects: Vec<SceneObject>,
    /// Camera elevation (degrees) and roll (degrees) used.
    pub camera: (f64, f64),
}

pub(crate) fn normal(rng: &mut impl Rng) -> f64 {
    // Box-Muller.
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

pub(crate) fn range(rng: &mut impl Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Appends `m` to `acc`, returning the triangle index range it occupies.
fn append(acc: &mut Mesh, m: &Mesh) -> std::ops::Range<u32> {
    let base = acc.positions.len() as u32;
    let t0 = acc.triangles.len() as u32;
    acc.positions.extend_from_slice(&m.positions);
    acc.triangles
        .extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
    let grey = [0.5; 3];
    let colors = acc.colors.get_or_insert_with(Vec::new);
    match &m.colors {
        Some(c) => colors.extend_from_slice(c),
        None => colors.extend(std::iter::repeat_n(grey, m.positions.len())),
    }
    t0..acc.triangles.len() as u32
}

/// An object placed on the table.
pub(crate) struct Placed {
    pub(crate) category: Category,
    /// The instance in metres, in its own frame.
    pub(crate) mesh: Mesh,
    /// Its rest pose on the table.
    pub(crate) metric_to_world: Sim3,
    pub(crate) canon_to_metric: Sim3,
    pub(crate) extents: Vector3<f64>,
    /// The handle's triangles within `mesh`.
    pub(crate) handle: Option<std::ops::Range<u32>>,
    pub(crate) tilted: bool,
}

/// The table and the objects on it, before any camera.
pub(crate) struct Layout {
    pub(crate) table: Mesh,
    pub(crate) placed: Vec<Placed>,
}

/// The world mesh of a layout: the table, each object moved by its
/// `motions` entry (world frame, identity when missing) and `extra`
/// meshes already in world coordinates (occluders, never annotated).
/// Returns the mesh, each object's triangle range and the table's triangles.
pub(crate) struct World {
    pub(crate) mesh: Mesh,
    pub(crate) ranges: Vec<std::ops::Range<u32>>,
    pub(crate) table_tris: u32,
}

impl Layout {
    pub(crate) fn world(&self, motions: &[Sim3], extra: &[Mesh]) -> World {
        let mut mesh = self.table.clone();
        let table_tris = mesh.triangles.len() as u32;
        let ranges = self
            .placed
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let m = motions.get(i).copied().unwrap_or_else(Sim3::identity);
                append(
                    &mut mesh,
                    &p.mesh.transformed(&m.compose(&p.metric_to_world)),
                )
            })
            .collect();
        for e in extra {
            append(&mut mesh, e);
        }
        World {
            mesh,
            ranges,
            table_tris,
        }
    }
}

fn check(cfg: &SceneConfig) -> Result<(), SynthError> {
    if cfg.categories.is_empty() || cfg.objects.0 == 0 || cfg.objects.1 < cfg.objects.0 {
        return Err(SynthError::Config(
            "need at least one category and 1 <= objects.0 <= objects.1".into(),
        ));
    }
    Ok(())
}

/// Draws the table and 3-5 objects on free spots of it.
pub(crate) fn layout(rng: &mut impl Rng, cfg: &SceneConfig) -> Result<Layout, SynthError> {
    check(cfg)?;
    let count = rng.random_range(cfg.objects.0..=cfg.objects.1);
    let table_paint = Paint {
        pattern: crate::Pattern::Checker(1, 1),
        ..Paint::random(rng)
    };
    let table = table(1.6, 16, &table_paint)?;
    let mut placed: Vec<Placed> = Vec::new();
    let mut footprints: Vec<(f64, f64, f64)> = Vec::new();
    for _ in 0..count {
        let category = cfg.categories[rng.random_range(0..cfg.categories.len())].clone();
        let paint = Paint::random(rng);
        let (metric, handle) = instance_parts(&category, rng, &paint)?;
        let (canon, canon_to_metric) = metric.normalized()?;
        let yaw = Rotation3::from_axis_angle(
            &Vector3::y_axis(),
            rng.random_range(0.0..std::f64::consts::TAU),
        );
        let tilted = rng.random_bool(cfg.tilt_probability.clamp(0.0, 1.0));
        let rot = if tilted {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let axis = Unit::new_normalize(Vector3::new(a.cos(), 0.0, a.sin()));
            Rotation3::from_axis_angle(&axis, range(rng, cfg.tilt_deg).to_radians()) * yaw
        } else {
            yaw
        };
        let posed: Vec<Point3<f64>> = metric
            .positions
            .iter()
            .map(|p| rot * p.cast::<f64>())
            .collect();
        let lowest = posed.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        let radius = posed.iter().map(|p| p.x.hypot(p.z)).fold(0.0, f64::max);
        // Rejection-sample a free spot on the table.
        let spot = (0..60).find_map(|_| {
            let (x, z) = (rng.random_range(-0.25..0.25), rng.random_range(-0.25..0.25));
            footprints
                .iter()
                .all(|(fx, fz, fr)| (x - fx).hypot(z - fz) > fr + radius + 0.01)
                .then_some((x, z))
        });
        let Some((x, z)) = spot else { continue };
        footprints.push((x, z, radius));
        placed.push(Placed {
            category,
            mesh: metric,
            metric_to_world: Sim3::rigid(rot, Vector3::new(x, -lowest, z)),
            canon_to_metric,
            extents: canon.extents(),
            handle,
            tilted,
        });
    }
    Ok(Layout { table, placed })
}

/// The world-to-camera transform of a camera `dist` from `target` at
/// elevation `elev_deg`, azimuth `az_rad` and roll `roll_deg`.
pub(crate) fn camera(
    target: Vector3<f64>,
    dist: f64,
    elev_deg: f64,
    az_rad: f64,
    roll_deg: f64,
) -> Result<Sim3, SynthError> {
    let e = elev_deg.to_radians();
    let eye = target + Vector3::new(e.cos() * az_rad.sin(), e.sin(), e.cos() * az_rad.cos()) * dist;
    Ok(Sim3::rigid(
        Rotation3::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians()),
        Vector3::zeros(),
    )
    .compose(&look_at(eye, target, Vector3::y(), 1.0)?))
}

/// Renders `world` through `world_to_cam` and annotates the layout's
/// objects (ids `<prefix><index>`, each moved by its `motions` entry);
/// depth gets the sensor's noise and dropouts and masks their jitter.
pub(crate) fn shoot(
    layout: &Layout,
    world: &World,
    motions: &[Sim3],
    world_to_cam: &Sim3,
    cfg: &SceneConfig,
    rng: &mut impl Rng,
    prefix: &str,
) -> Result<(RgbdFrame, Vec<SceneObject>), SynthError> {
    let k = cfg.intrinsics;
    let r = CpuRasterizer::default().render(&world.mesh, world_to_cam, &k)?;
    // Depth: noise growing with z^2, random and edge dropouts, mm quantisation.
    let (w, h) = (k.width, k.height);
    let clean = r.depth.clone();
    let depth = DepthImage::from_fn(w, h, |u, v| {
        let d = clean.get(u, v).copied().unwrap_or(0.0);
        if !DepthImage::is_valid_depth(d) {
            return 0.0;
        }
        let edge = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .any(|(du, dv)| {
                let (x, y) = (i64::from(u) + du, i64::from(v) + dv);
                x >= 0
                    && y >= 0
                    && clean
                        .get(x as u32, y as u32)
                        .is_none_or(|n| !DepthImage::is_valid_depth(*n) || (n - d).abs() > 0.03)
            });
        if rng.random_bool(cfg.dropout.clamp(0.0, 1.0)) || (edge && rng.random_bool(0.5)) {
            return 0.0;
        }
        let z = f64::from(d) + normal(rng) * cfg.depth_noise * f64::from(d).powi(2);
        ((z * 1000.0).round() / 1000.0).max(0.0) as f32
    });
    let frame = RgbdFrame::new(r.color, depth, k)?;
    let mut objects = Vec::new();
    for (i, (p, tris)) in layout.placed.iter().zip(&world.ranges).enumerate() {
        let true_mask = r
            .triangle_id
            .map(|t| *t != NO_TRIANGLE && *t >= world.table_tris && tris.contains(t));
        if true_mask.count() < cfg.min_visible_px {
            continue;
        }
        let handle_visible = p.handle.as_ref().is_some_and(|h| {
            let h = h.start + tris.start..h.end + tris.start;
            r.triangle_id
                .as_slice()
                .iter()
                .filter(|t| h.contains(t))
                .count()
                >= HANDLE_VISIBLE_PX
        });
        let j = cfg.mask_jitter_px as i32;
        let mask = true_mask.grown(rng.random_range(-j..=j));
        let metric_to_world = motions
            .get(i)
            .copied()
            .unwrap_or_else(Sim3::identity)
            .compose(&p.metric_to_world);
        objects.push(SceneObject {
            id: format!("{prefix}{i}"),
            category: p.category.clone(),
            mask,
            true_mask,
            pose: world_to_cam.compose(&metric_to_world.compose(&p.canon_to_metric)),
            extents: p.extents,
            tilted: p.tilted,
            mesh: p.mesh.clone(),
            mesh_pose: world_to_cam.compose(&metric_to_world),
            handle_visible,
        });
    }
    Ok((frame, objects))
}

/// Generates the scene of `seed`.
///
/// # Errors
/// [`SynthError`] for an invalid configuration (no categories, empty
/// ranges) or a rendering failure.
pub fn generate(seed: u64, cfg: &SceneConfig) -> Result<Scene, SynthError> {
    check(cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ce4_e5ce_4e5c_e4e5);
    let layout = layout(&mut rng, cfg)?;
    // Camera.
    let dist = range(&mut rng, cfg.distance);
    let elev = range(&mut rng, cfg.elevation_deg);
    let az = rng.random_range(0.0..std::f64::consts::TAU);
    let roll = rng.random_range(-cfg.roll_deg..=cfg.roll_deg);
    let target = Vector3::new(
        rng.random_range(-0.05..0.05),
        0.04,
        rng.random_range(-0.05..0.05),
    );
    let world_to_cam = camera(target, dist, elev, az, roll)?;
    let world = layout.world(&[], &[]);
    let (frame, objects) = shoot(
        &layout,
        &world,
        &[],
        &world_to_cam,
        cfg,
        &mut rng,
        &format!("s{seed}_"),
    )?;
    Ok(Scene {
        seed,
        frame,
        objects,
        camera: (elev, roll),
    })
}

/// One reference mesh per category: a procedural instance drawn from a
/// seed stream disjoint from every scene's, normalised to the NOCS
/// canonical frame (centred, unit diagonal), with its own paint (never a
/// target's texture).
///
/// # Errors
/// [`SynthError::Unsupported`] for a non-NOCS category.
pub fn reference_instance(category: &Category, seed: u64) -> Result<Mesh, SynthError> {
    let id = category.nocs_id().unwrap_or(0);
    let mut rng = ChaCha8Rng::seed_from_u64(
        seed.wrapping_mul(31).wrapping_add(u64::from(id)) ^ 0x7e7e_7e7e_0000_0000,
    );
    let paint = Paint::random(&mut rng);
    Ok(instance(category, &mut rng, &paint)?.normalized()?.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_and_annotated_consistently() {
        let cfg = SceneConfig::default();
        let a = generate(7, &cfg).unwrap();
        let b = generate(7, &cfg).unwrap();
        assert_eq!(a.frame.depth().as_slice(), b.frame.depth().as_slice());
        assert_eq!(a.frame.color().as_slice(), b.frame.color().as_slice());
        assert!(!a.objects.is_empty());
        for o in &a.objects {
            // The GT pose projects the canonical box centre inside the true mask's box.
            let c = o.pose.apply(&Point3::origin());
            let (x, y) = cfg.intrinsics.project(&c).unwrap();
            let (u0, v0, u1, v1) = o.true_mask.bounding_box().unwrap();
            assert!(
                x > f64::from(u0) - 5.0 && x < f64::from(u1) + 5.0,
                "{} {x}",
                o.id
            );
            assert!(
                y > f64::from(v0) - 5.0 && y < f64::from(v1) + 5.0,
                "{} {y}",
                o.id
            );
            // Canonical box: unit diagonal; metric size a few centimetres to half a metre.
            assert!((o.extents.norm() - 1.0).abs() < 1e-5);
            assert!((0.05..0.6).contains(&o.pose.scale), "{}", o.pose.scale);
            // Depth under the mask agrees with the pose's depth of the centre within the object's size.
            let pts = a.frame.masked_points(&o.true_mask).unwrap();
            let mean_z = pts.iter().map(|p| p.z).sum::<f64>() / pts.len() as f64;
            assert!(
                (mean_z - c.z).abs() < o.pose.scale,
                "{} {mean_z} {}",
                o.id,
                c.z
            );
            // The perturbed mask overlaps the true one.
            assert!(o.mask.iou(&o.true_mask).unwrap() > 0.5);
        }
        let other = generate(8, &cfg).unwrap();
        assert_ne!(other.frame.depth().as_slice(), a.frame.depth().as_slice());
    }

    #[test]
    fn references_differ_from_targets_and_are_canonical() {
        let a = reference_instance(&Category::Mug, 0).unwrap();
        assert!((a.diagonal() - 1.0).abs() < 1e-5);
        let b = reference_instance(&Category::Mug, 1).unwrap();
        assert!((a.extents() - b.extents()).norm() > 1e-3);
        assert!(reference_instance(&Category::Other("chair".into()), 0).is_err());
        let bad = SceneConfig {
            categories: vec![],
            ..SceneConfig::default()
        };
        assert!(generate(0, &bad).is_err());
    }
}
