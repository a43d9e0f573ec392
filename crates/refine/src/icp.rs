//! The classical baseline: scaled ICP of the reference against the
//! target's depth points, started from the coarse pose.

use nalgebra::{Point3, Unit, Vector3};
use universal6d_core::{DepthImage, Mesh, Sim3};
use universal6d_features3d::PointIndex;
use universal6d_registration::Umeyama;
use universal6d_render::CpuRasterizer;

use crate::{RefineError, RefineTarget, may_be_hidden, visible_vertices};

/// How a scaled ICP runs ([`icp_fit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct IcpConfig {
    /// Rounds at most (it stops early when the pose stops moving).
    pub iterations: usize,
    /// Pairs from both sides: besides each visible posed vertex's nearest
    /// target point, each target point's nearest visible posed vertex.
    pub two_sided: bool,
    /// `Some(tolerance)`: a visible posed vertex that lands in the crop
    /// outside the target mask, where the observed depth
    /// ([`RefineTarget::depth`]) lies in front of it or at its depth within
    /// `tolerance` metres, may be hidden (an occluder, a truncated mask)
    /// and takes no part in the pairs; one whose observed surface lies
    /// behind it contradicts the depth and is still pulled in. Re-decided
    /// every round at the current pose. `None`: every visible vertex pairs
    /// (the classical baseline). Needs the target's depth; without it,
    /// nothing is left out.
    pub hidden_tolerance_m: Option<f64>,
    /// `Some(axis)` (camera frame, unit): each refit only turns the pose
    /// about this axis ([`Umeyama::fit_about_axis`]), so a pose whose up
    /// (`y`) axis lies on it, such as a hypothesis stood upright on the
    /// supporting plane, stays upright and only its azimuth, position and
    /// size are fitted. `None`: free rotation.
    pub fixed_axis: Option<Unit<Vector3<f64>>>,
    /// With [`IcpConfig::hidden_tolerance_m`]: a posed vertex that lands
    /// in the crop beyond the frame's border
    /// ([`RefineTarget::beyond_frame`]) may be there too (an object cut off
    /// by the border), and takes no part in the pairs. Without it such a
    /// vertex is pulled back into the image, and a large object cut by the
    /// border is fitted at the size of its visible part. Off by default: a
    /// freely turning fit can then slide a wrong pose out of the image,
    /// where nothing contradicts it (on held-out scenes a laptop cut by the
    /// border went from 6° to 73° off when its free fit could); with
    /// [`IcpConfig::fixed_axis`] it cannot turn that far.
    pub beyond_frame_hidden: bool,
}

impl IcpConfig {
    /// The classical fit: `iterations` rounds, one- or two-sided, every
    /// visible vertex paired, free rotation.
    pub fn classical(iterations: usize, two_sided: bool) -> Self {
        Self {
            iterations,
            two_sided,
            ..Self::default()
        }
    }
}

impl Default for IcpConfig {
    /// 20 one-sided rounds, every visible vertex paired: [`icp_refine`].
    fn default() -> Self {
        Self {
            iterations: 20,
            two_sided: false,
            hidden_tolerance_m: None,
            fixed_axis: None,
            beyond_frame_hidden: false,
        }
    }
}

/// Scaled ICP: each iteration matches the visible (z-buffer) posed vertices to
/// their nearest target points, drops pairs farther than 2.5 times the
/// median distance, and refits a similarity (Umeyama) to the kept pairs;
/// `iterations` rounds (e.g. 20), stopping early when the pose stops moving.
///
/// # Errors
/// [`RefineError::NoTarget`] without target points, rendering errors.
pub fn icp_refine(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<Sim3, RefineError> {
    icp_fit(
        mesh,
        coarse,
        target,
        &IcpConfig::classical(iterations, false),
    )
}

/// [`icp_refine`] with pairs from both sides: besides each visible posed
/// vertex's nearest target point, each target point's nearest visible posed
/// vertex (each side trimmed at 2.5 times its own median), so that every
/// observed point pulls, not only those near the model. The coarse stage
/// fits its pose hypotheses with it (through [`icp_fit`], leaving out the
/// vertices the depth says may be hidden): on held-out synthetic scenes it
/// chose better than the one-sided fit (see the closing note of the
/// robust-pose work). Like the one-sided fit, it is not exact on sparse
/// samples: from the true pose on an object's own rendered depth (300
/// points), both lose 5-12 % of the scale in 8 rounds (`tests/two_sided.rs`).
///
/// # Errors
/// As [`icp_refine`].
pub fn icp_refine_two_sided(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<Sim3, RefineError> {
    icp_fit(
        mesh,
        coarse,
        target,
        &IcpConfig::classical(iterations, true),
    )
}

/// Scaled ICP as `cfg` says: [`icp_refine`] and [`icp_refine_two_sided`]
/// are its two classical settings; [`IcpConfig::hidden_tolerance_m`] adds
/// the occlusion rule.
///
/// ```
/// use nalgebra::{Rotation3, Vector3};
/// use universal6d_core::{Category, Intrinsics, RgbdFrame, Sim3};
/// use universal6d_refine::{IcpConfig, RefineTarget, icp_fit};
/// use universal6d_render::{CpuRasterizer, Renderer};
///
/// let mesh = universal6d_synth::reference_instance(&Category::Mug, 0)?;
/// let k = Intrinsics::real275();
/// let gt = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.6), 0.2)?;
/// let r = CpuRasterizer::default().render(&mesh, &gt, &k)?;
/// let frame = RgbdFrame::new(r.color, r.depth, k)?;
/// let target = RefineTarget::from_frame(&frame, &r.mask, 64, 300)?;
/// let mut cfg = IcpConfig::default();
/// cfg.iterations = 8;
/// cfg.two_sided = true;
/// cfg.hidden_tolerance_m = Some(0.02);
/// let start = Sim3 { translation: gt.translation + Vector3::new(0.005, 0.0, 0.0), ..gt };
/// let fit = icp_fit(&mesh, &start, &target, &cfg)?;
/// assert!((fit.translation - gt.translation).norm() < 0.01);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// As [`icp_refine`].
pub fn icp_fit(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    cfg: &IcpConfig,
) -> Result<Sim3, RefineError> {
    icp_rounds(mesh, coarse, target, cfg, false).map(|(pose, _)| pose)
}

/// A start whose size matches the target's: `pose` rescaled so that the
/// surface it shows in the target's crop spreads as far as the target's
/// depth points do, and moved onto their centroid (the rotation is kept).
///
/// A fit started at half the object's size can stay there: its vertices
/// all find target points near them, and the trimming drops the target
/// points its outline misses. This start lets such a hypothesis compete at
/// the right size.
///
/// The shown surface is the posed mesh's depth in the crop
/// ([`RefineTarget::intrinsics`]), back-projected at each covered pixel the
/// observed depth does not excuse: pixels inside the mask, and pixels
/// outside it whose observed surface lies behind the rendered one (the
/// object would be seen there). Covered pixels outside the mask that may be
/// hidden ([`may_be_hidden`] within `hidden_tolerance_m`), or that have no
/// observed depth (beyond the frame, a sensor hole), are left out: the
/// target's points cannot have them either. Both clouds sample the image
/// evenly, and the spread is the median distance to the centroid: the
/// flying pixels of a real sensor's depth edges inflate an RMS spread (on
/// the real REAL275 frame, a bottle's refit came out at 1.2 times its size
/// with it, and 11-12° off after refinement against 7.4° before).
///
/// Returns the pose and the ratio of the spreads (target over shown), or
/// `None` with fewer than 3 shown pixels or target points, or a zero spread.
///
/// ```
/// use nalgebra::{Rotation3, Vector3};
/// use universal6d_core::{Category, Intrinsics, RgbdFrame, Sim3};
/// use universal6d_refine::{RefineTarget, size_matched};
/// use universal6d_render::{CpuRasterizer, Renderer};
///
/// let mesh = universal6d_synth::reference_instance(&Category::Mug, 0)?;
/// let k = Intrinsics::real275();
/// let gt = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.6), 0.2)?;
/// let r = CpuRasterizer::default().render(&mesh, &gt, &k)?;
/// let frame = RgbdFrame::new(r.color, r.depth, k)?;
/// let target = RefineTarget::from_frame(&frame, &r.mask, 64, 300)?;
/// // A pose at half the size: the proposed start is near the true size.
/// let half = Sim3 { scale: 0.1, ..gt };
/// let (start, ratio) = size_matched(&mesh, &half, &target, 0.02)?.expect("a start");
/// assert!(ratio > 1.6 && (start.scale / gt.scale - 1.0).abs() < 0.15);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// Rendering errors (invalid intrinsics).
pub fn size_matched(
    mesh: &Mesh,
    pose: &Sim3,
    target: &RefineTarget,
    hidden_tolerance_m: f64,
) -> Result<Option<(Sim3, f64)>, RefineError> {
    let k = &target.intrinsics;
    let vb = CpuRasterizer::default().rasterize(mesh, pose, k)?;
    let w = k.width as usize;
    let mut shown = Vec::new();
    for (i, &z) in vb.depth.as_slice().iter().enumerate() {
        if !DepthImage::is_valid_depth(z) {
            continue;
        }
        let z = f64::from(z);
        let in_mask = target.mask.get(i).copied().unwrap_or(false);
        let observed = target.depth.get(i).copied().unwrap_or(0.0);
        let excused =
            !DepthImage::is_valid_depth(observed) || may_be_hidden(observed, z, hidden_tolerance_m);
        if in_mask || !excused {
            shown.push(k.unproject_pixel((i % w) as u32, (i / w) as u32, z));
        }
    }
    let (Some((c_shown, r_shown)), Some((c_target, r_target))) =
        (spread(&shown), spread(&target.points))
    else {
        return Ok(None);
    };
    if !(r_shown > 0.0 && r_target > 0.0) {
        return Ok(None);
    }
    let ratio = r_target / r_shown;
    // p' = c_target + ratio (p − c_shown) for every posed point p.
    let moved = Sim3 {
        rotation: pose.rotation,
        translation: pose.translation * ratio + (c_target.coords - c_shown.coords * ratio),
        scale: pose.scale * ratio,
    };
    Ok(Some((moved, ratio)))
}

/// Centroid and median distance to it; `None` below 3 points.
fn spread(points: &[Point3<f64>]) -> Option<(Point3<f64>, f64)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let c = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let mut d: Vec<f64> = points.iter().map(|p| (p - c).norm()).collect();
    d.sort_by(f64::total_cmp);
    Some((c, d[d.len() / 2]))
}

/// [`icp_refine`] with its loss: the trimmed mean nearest-point distance
/// before each round and at the final pose. With
/// [`RefineTarget::upright_axis`] it turns only about that axis.
pub(crate) fn icp_trace(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<(Sim3, Vec<f64>), RefineError> {
    let cfg = IcpConfig {
        fixed_axis: target.upright_axis,
        ..IcpConfig::classical(iterations, false)
    };
    icp_rounds(mesh, coarse, target, &cfg, true)
}

/// The ICP rounds; with `final_loss`, the loss at the final pose is
/// appended (one more visibility pass and pairing, which callers that keep
/// only the pose do not pay).
fn icp_rounds(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    cfg: &IcpConfig,
    final_loss: bool,
) -> Result<(Sim3, Vec<f64>), RefineError> {
    if target.points.len() < 3 {
        return Err(RefineError::NoTarget(
            "ICP needs at least 3 target points".into(),
        ));
    }
    let index = PointIndex::new(&target.points);
    let rest: Vec<Point3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let mut pose = *coarse;
    let mut losses = Vec::with_capacity(cfg.iterations + 1);
    for _ in 0..cfg.iterations {
        let Some((src, dst, loss)) = trimmed_pairs(mesh, &rest, &pose, target, &index, cfg)? else {
            break;
        };
        losses.push(loss);
        // A degenerate refit (coincident pairs) ends the iterations at the
        // last good pose rather than failing the baseline.
        // A known metric size: the rigid fit of the posed-scale points.
        let fit = |u: Umeyama, src: &[Point3<f64>]| match &cfg.fixed_axis {
            Some(axis) => u.fit_about_axis(src, &dst, None, &pose.rotation, axis),
            None => u.fit(src, &dst, None),
        };
        let next = if target.known_scale {
            let scaled: Vec<Point3<f64>> = src.iter().map(|p| p * pose.scale).collect();
            fit(Umeyama::rigid(), &scaled).map(|r| Sim3 {
                scale: pose.scale,
                ..r
            })
        } else {
            fit(Umeyama::similarity(), &src)
        };
        let Ok(next) = next else {
            break;
        };
        let moved = (next.translation - pose.translation).norm()
            + pose.rotation_angle_rad(&next) * pose.scale;
        pose = next;
        if moved < 1e-5 * pose.scale {
            break;
        }
    }
    if final_loss
        && let Some((_, _, loss)) = trimmed_pairs(mesh, &rest, &pose, target, &index, cfg)?
    {
        losses.push(loss);
    }
    Ok((pose, losses))
}

/// Whether the posed point `p` lands in the crop outside the target mask
/// where the observed depth is in front of it or at its depth (within
/// `tolerance`): it may be hidden there. Unlike the refinement's rule
/// ([`RefineTarget::ignore_hidden`]), a point beyond the frame is not,
/// unless `beyond_frame` says so ([`IcpConfig::beyond_frame_hidden`]):
/// there nothing would contradict a wrong hypothesis that slid out of the
/// image (on held-out scenes a laptop cut by the border went from 6° to 73°
/// off when its free fit could).
fn maybe_hidden(
    target: &RefineTarget,
    p: &Point3<f64>,
    tolerance: f64,
    beyond_frame: bool,
) -> bool {
    let k = &target.intrinsics;
    let Some((x, y)) = k.project(p) else {
        return false;
    };
    if !k.contains(x, y) {
        return false;
    }
    let i = y as usize * k.width as usize + x as usize;
    if beyond_frame && target.is_beyond_frame(i) {
        return true;
    }
    let outside = !target.mask.get(i).copied().unwrap_or(true);
    outside
        && target
            .depth
            .get(i)
            .is_some_and(|&o| may_be_hidden(o, p.z, tolerance))
}

/// The pairs of one ICP round at `pose`: visible posed vertices and their
/// nearest target points, those farther than 2.5 times the median dropped;
/// with the kept pairs' mean distance. `None` below 3 kept pairs.
#[allow(clippy::type_complexity)]
fn trimmed_pairs(
    mesh: &Mesh,
    rest: &[Point3<f64>],
    pose: &Sim3,
    target: &RefineTarget,
    index: &PointIndex,
    cfg: &IcpConfig,
) -> Result<Option<(Vec<Point3<f64>>, Vec<Point3<f64>>, f64)>, RefineError> {
    let posed: Vec<Point3<f64>> = rest.iter().map(|v| pose.apply(v)).collect();
    let mut visible = visible_vertices(
        &posed,
        &mesh.triangles,
        &target.intrinsics,
        0.02 * pose.scale,
    )?;
    if let Some(tolerance) = cfg.hidden_tolerance_m {
        for (v, p) in visible.iter_mut().zip(&posed) {
            if *v && maybe_hidden(target, p, tolerance, cfg.beyond_frame_hidden) {
                *v = false;
            }
        }
    }
    let mut pairs: Vec<(Point3<f64>, Point3<f64>, f64)> = Vec::new();
    for ((v, p), vis) in rest.iter().zip(&posed).zip(&visible) {
        let p = *p;
        if !vis {
            continue;
        }
        if let Some((j, d2)) = index.nearest_one(&p) {
            pairs.push((*v, target.points[j], d2.sqrt()));
        }
    }
    if pairs.len() < 3 {
        return Ok(None);
    }
    let mut kept = trimmed(&pairs);
    let back: Vec<(Point3<f64>, Point3<f64>, f64)>;
    if cfg.two_sided {
        let seen: Vec<usize> = (0..rest.len()).filter(|&i| visible[i]).collect();
        let seen_posed: Vec<Point3<f64>> = seen.iter().map(|&i| posed[i]).collect();
        let vindex = PointIndex::new(&seen_posed);
        back = target
            .points
            .iter()
            .filter_map(|t| {
                let (k, d2) = vindex.nearest_one(t)?;
                Some((rest[seen[k]], *t, d2.sqrt()))
            })
            .collect();
        kept.extend(trimmed(&back));
    }
    if kept.len() < 3 {
        return Ok(None);
    }
    let loss = kept.iter().map(|x| x.2).sum::<f64>() / kept.len() as f64;
    let (src, dst) = kept.iter().map(|x| (x.0, x.1)).unzip();
    Ok(Some((src, dst, loss)))
}

/// The pairs within 2.5 times the median distance.
fn trimmed(pairs: &[(Point3<f64>, Point3<f64>, f64)]) -> Vec<&(Point3<f64>, Point3<f64>, f64)> {
    if pairs.is_empty() {
        return Vec::new();
    }
    let mut d: Vec<f64> = pairs.iter().map(|x| x.2).collect();
    d.sort_by(f64::total_cmp);
    let cut = 2.5 * d[d.len() / 2].max(1e-6);
    pairs.iter().filter(|x| x.2 <= cut).collect()
}

/// Points spread over a mesh's surface (in its own frame) with their
/// triangles' normals: what point-to-plane ICP pairs target points with.
/// Vertices alone are too sparse on boxes (a cuboid has 8) and their
/// averaged normals are wrong at edges.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceSamples {
    /// Positions.
    pub points: Vec<Point3<f64>>,
    /// Unit normals of the triangles they lie on.
    pub normals: Vec<nalgebra::Vector3<f64>>,
    /// The triangles they lie on.
    pub triangles: Vec<u32>,
}

impl SurfaceSamples {
    /// About `count` samples, each triangle getting a share proportional to
    /// its area (at least its centroid), on a fixed barycentric pattern:
    /// deterministic. Degenerate triangles are skipped.
    pub fn new(mesh: &Mesh, count: usize) -> Self {
        let tri = |t: &[u32; 3]| t.map(|i| mesh.positions[i as usize].cast::<f64>());
        let areas: Vec<f64> = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = tri(t);
                (b - a).cross(&(c - a)).norm() / 2.0
            })
            .collect();
        let total: f64 = areas.iter().sum();
        let mut out = Self {
            points: Vec::with_capacity(count + mesh.triangles.len()),
            normals: Vec::with_capacity(count + mesh.triangles.len()),
            triangles: Vec::with_capacity(count + mesh.triangles.len()),
        };
        if total.is_nan() || total <= 0.0 {
            return out;
        }
        for (ti, (t, area)) in mesh.triangles.iter().zip(&areas).enumerate() {
            let [a, b, c] = tri(t);
            let n = (b - a).cross(&(c - a));
            if n.norm().is_nan() || n.norm() <= 0.0 {
                continue;
            }
            let n = n.normalize();
            // k x k grid of the triangle's sub-triangles' centroids.
            let k = ((area / total * count as f64).sqrt().round() as usize).max(1);
            for i in 0..k {
                for j in 0..k - i {
                    for up in [false, true] {
                        if up && i + j + 1 >= k {
                            continue;
                        }
                        let (u, v) = if up {
                            (
                                (i as f64 + 2.0 / 3.0) / k as f64,
                                (j as f64 + 2.0 / 3.0) / k as f64,
                            )
                        } else {
                            (
                                (i as f64 + 1.0 / 3.0) / k as f64,
                                (j as f64 + 1.0 / 3.0) / k as f64,
                            )
                        };
                        out.points.push(a + (b - a) * u + (c - a) * v);
                        out.normals.push(n);
                        out.triangles.push(ti as u32);
                    }
                }
            }
        }
        out
    }
}

/// A model sample, its normal, its target point, their distance and the
/// pair's weight.
type Pair = (Point3<f64>, nalgebra::Vector3<f64>, Point3<f64>, f64, f64);

/// Largest rotation of one point-to-plane round, radians (about 3 degrees).
const MAX_TURN_RAD: f64 = 0.05;
/// Largest translation of one point-to-plane round, share of the object's size.
const MAX_SHIFT: f64 = 0.03;

/// Upsampling of the crop the point-to-plane fit tests mesh visibility in.
const VIS_UPSAMPLE: u32 = 4;

/// How [`icp_point_to_plane`] decides which model samples the camera sees.
#[derive(Debug, Clone, Copy)]
pub enum Visibility<'m> {
    /// The samples lie on this mesh ([`SurfaceSamples::new`]): a sample is
    /// seen where its own triangle is the nearest at its pixel of the posed
    /// mesh's z-buffer, or a surface within 0.3 % of the object's size (a
    /// neighbour across an edge); the back of a thin part (a laptop's lid)
    /// is not. Any winding.
    Mesh(&'m Mesh),
    /// The samples' normals point outwards (a point cloud whose normals
    /// were oriented towards the cameras that saw it): a sample is seen
    /// where its normal faces the camera.
    Facing,
    /// The first `on_mesh` samples lie on `mesh` (as [`Visibility::Mesh`]),
    /// the rest are a point cloud with outward normals (as
    /// [`Visibility::Facing`]): the reference and the surface seen so far,
    /// each target point paired with whichever sample is nearer. The
    /// mesh's visibility is decided once, at the start pose (a tracked
    /// frame's start is within a few degrees; each test rasterises the
    /// mesh), and the cloud's every round.
    MeshAndFacing {
        /// The mesh of the first samples.
        mesh: &'m Mesh,
        /// How many samples lie on it.
        on_mesh: usize,
        /// Weight of the pairs with those samples (the cloud's pairs weigh 1).
        weight: f64,
    },
}

/// Rigid point-to-plane ICP, the tracker's fit: each round pairs every
/// target point with the nearest model sample the camera sees
/// ([`Visibility`]) whose normal is within 60 degrees of the target
/// point's own (so that a point near a thin part's edge does not pair
/// across it), keeps the pairs within 2.5 times the median distance (at
/// least 5 % of the object's size at first, the floor halving every 3
/// rounds: a start off along one face's normal must not lose that face),
/// and takes the damped Gauss-Newton step of `sum w ((R q + t - p) . n)^2`
/// over them (`n` the sample's normal, `w` its weight: 1, or the mesh's
/// in [`Visibility::MeshAndFacing`]; rotation about the pairs' centroid,
/// linearised; at most about 3 degrees and 3 % of the size per round),
/// keeping the scale. The step is damped by [`ICP_DAMPING`]; against a
/// point cloud ([`Visibility::Facing`]: the surface seen so far), the
/// shifts the surface barely constrains (a laptop's slide along its hinge,
/// which only the base's and the lid's side edges fix) are also held
/// ([`PlaneStep::default`], [`ICP_HOLD`]): they stay where the caller's
/// prediction put them, rather than wander with the noise from frame to
/// frame. So is the spin about the object's own up axis where the seen
/// surface leaves it free ([`PlaneStep::hold_spin`]: a mug whose handle is
/// out of sight turns about its body's axis at no cost, and its origin,
/// off that axis, turns round with it).
/// Against a mesh (alone or beside a cloud) nothing is held: its
/// edges are the reference's, not noise, and fix those shifts.
/// `iterations` rounds, stopping when the step is below
/// 1e-6 of the object's size. Returns the pose and the mean point-to-plane
/// distance of the kept pairs before each round.
///
/// # Errors
/// [`RefineError::NoTarget`] with fewer than 6 target points; rendering
/// errors.
pub fn icp_point_to_plane(
    samples: &SurfaceSamples,
    visibility: Visibility<'_>,
    from: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<(Sim3, Vec<f64>), RefineError> {
    // Too few points: the fit says so before any normal is estimated.
    let normals = if target.points.len() < 6 {
        Vec::new()
    } else {
        target_normals(target)
    };
    icp_point_to_plane_within(
        samples,
        visibility,
        from,
        target,
        &normals,
        iterations,
        f64::INFINITY,
        match visibility {
            Visibility::Facing => PlaneStep::default(),
            Visibility::Mesh(_) | Visibility::MeshAndFacing { .. } => {
                PlaneStep::damped(ICP_DAMPING)
            }
        },
    )
}

/// How each round of [`icp_point_to_plane_within`] steps.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct PlaneStep {
    /// Levenberg-Marquardt damping (see [`ICP_DAMPING`]); 1e-6 only guards
    /// the directions the surface leaves free.
    pub damping: f64,
    /// Shifts whose curvature is below this share of the largest shift's
    /// take no step at all: they stay where the start put them (see
    /// [`ICP_HOLD`]). The shifts are the eigenvectors of the normal
    /// equations' shift block; the turn is never held (turning a bowl's
    /// or a can's shape about its axis changes nothing the metric sees,
    /// and a weakly fixed tilt is better fitted than kept). 0: none held.
    pub hold_below: f64,
    /// Also hold, under the same bar, the spin about the object's own up
    /// (`y`) axis wherever that axis runs, with the shifts: the weak
    /// directions are then those of the normal equations' block of the
    /// shifts and that spin (in metres at the pairs' RMS distance from
    /// the axis). A mug whose handle is out of sight is a surface of
    /// revolution about an axis that misses its origin (the box centre,
    /// towards the handle): its spin is free, and as it wanders the origin
    /// turns round the axis (a benchmark mug spun 70° in 95 frames, its
    /// origin 1.9 cm off). Only the spin about `y` is held; the other
    /// turns stay free.
    pub hold_spin: bool,
}

impl PlaneStep {
    /// Damped by `damping`, nothing held: a fit whose start is not a
    /// prediction worth keeping in any direction.
    pub fn damped(damping: f64) -> Self {
        Self {
            damping,
            hold_below: 0.0,
            hold_spin: false,
        }
    }
}

impl Default for PlaneStep {
    /// The tracker's: [`ICP_DAMPING`] and [`ICP_HOLD`].
    fn default() -> Self {
        Self {
            damping: ICP_DAMPING,
            hold_below: ICP_HOLD,
            hold_spin: true,
        }
    }
}

/// [`PlaneStep::hold_below`] of [`icp_point_to_plane`]. Damping alone only
/// slows a barely constrained direction within one frame: over a fit's 10
/// rounds it still goes most of the way to wherever the noise puts it, and
/// over a sequence the tracked pose random-walks along it (a laptop
/// opened nearly flat wandered 2 cm along its hinge in 100 frames, ±0.5
/// cm from frame to frame), because each frame's points join the seen
/// surface at the pose they were fitted at. Held, such a direction
/// follows the caller's prediction (the camera's own motion, fitted to
/// the whole scene) instead. Chosen on the tracker's 14 development
/// sequences (seeds 1000-1013, 52 tracks) against none: 10°2cm 74.3 →
/// 79.6, 10°5cm 84.0 → 86.0, 5°2cm 60.6 → 65.7, mean translation error
/// 1.43 → 1.15 cm (laptops 4.24 → 2.46 cm), no drift on 46 tracks either
/// way; IoU50 93.4 → 92.8 and flipped frames 0.9 → 3.8 % (one laptop,
/// lost and estimated again 5 times, ended on a flipped estimate). That
/// was 0.01; 0.025, against it, kept three laptops of the tracking
/// benchmark from drifting 2-7 cm between frames 10 and 100 (the slide
/// along the hinge of one of them, measured, was fixed at 1.2-2 % of the
/// best-fixed shift's curvature): there 10°5cm 87.4 →
/// 88.1 and 10°2cm 79.6 → 81.8, no drift on 68 of 76 tracks instead of
/// 67 (two mugs more drift), and on the development sequences 10°5cm
/// 86.5 → 86.9, 10°2cm 77.7 → 79.8, no drift on 48 tracks instead of 47
/// (the README has every column). 0.05
/// held the mugs' slides too (2 of them drifted); holding the turns as
/// well (the 6 x 6 system's weak directions, turns in metres at the
/// object's size) kept the bowls' and cameras' tilt errors (10°2cm 88.0
/// → 77.8 and 92.0 → 85.8).
pub const ICP_HOLD: f64 = 0.025;

/// The damping of [`icp_point_to_plane`]: this share of the mean
/// curvature of the step's normal equations is added to their diagonal
/// (Levenberg-Marquardt), for the turn and the shift each in its own
/// units, so that a shift constrained a hundred times less than the mean
/// shift takes about half its step each round. Chosen against 1e-6 (which
/// only guards singular directions) on the tracker's 14 development
/// sequences, where laptops slid along their hinge: 10°5cm 79.3 → 82.2,
/// drifting tracks 10 → 8 of 52, re-initialisations 21 → 16. One
/// damping for the whole 6 x 6 system (turns and shifts in one mean)
/// held the turns too: a bowl 1.7 degrees off no longer came back
/// within 1 degree in 30 rounds.
pub const ICP_DAMPING: f64 = 1e-2;

/// Normals of the target points (10 neighbours, towards the camera), as
/// [`icp_point_to_plane`] estimates them.
pub fn target_normals(target: &RefineTarget) -> Vec<nalgebra::Vector3<f64>> {
    universal6d_features3d::estimate_normals(
        &target.points,
        &PointIndex::new(&target.points),
        10,
        &Point3::origin(),
    )
}

/// [`icp_point_to_plane`] with the target's normals given (one per target
/// point, as [`target_normals`] estimates them; a caller that needs them
/// too computes them once), where a pair farther apart than `reach_m`
/// (camera units) never counts, whatever the median: for a start known to
/// be close (the camera's motion from the last one), so that a surface that
/// moved on its own (an occluder passing) does not pull the fit; and with
/// the step given ([`PlaneStep`]).
///
/// # Errors
/// As [`icp_point_to_plane`]; [`RefineError::NoTarget`] when the normals
/// do not match the target points.
#[allow(clippy::too_many_arguments)]
pub fn icp_point_to_plane_within(
    samples: &SurfaceSamples,
    visibility: Visibility<'_>,
    from: &Sim3,
    target: &RefineTarget,
    target_normals: &[nalgebra::Vector3<f64>],
    iterations: usize,
    reach_m: f64,
    step: PlaneStep,
) -> Result<(Sim3, Vec<f64>), RefineError> {
    use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};
    use universal6d_render::CpuRasterizer;
    if target.points.len() < 6 {
        return Err(RefineError::NoTarget(
            "point-to-plane ICP needs at least 6 target points".into(),
        ));
    }
    if target_normals.len() != target.points.len() {
        return Err(RefineError::NoTarget(format!(
            "{} target normals for {} target points: estimate them with target_normals",
            target_normals.len(),
            target.points.len()
        )));
    }
    // Visibility at 4 times the crop's resolution, so that small triangles
    // own their pixels.
    let t = &target.intrinsics;
    let fine = t.crop_resize(
        0,
        0,
        t.width,
        t.height,
        t.width * VIS_UPSAMPLE,
        t.height * VIS_UPSAMPLE,
    )?;
    let k = &fine;
    let extent = match visibility {
        Visibility::Mesh(mesh) | Visibility::MeshAndFacing { mesh, .. } => mesh.diagonal(),
        Visibility::Facing => samples_diagonal(&samples.points),
    };
    let size = from.scale * extent.max(1e-12);
    let mut pose = *from;
    let mut losses = Vec::with_capacity(iterations);
    let (mesh, on_mesh, mesh_weight, once) = match visibility {
        Visibility::Mesh(mesh) => (Some(mesh), samples.points.len(), 1.0, false),
        Visibility::MeshAndFacing {
            mesh,
            on_mesh,
            weight,
        } => (Some(mesh), on_mesh.min(samples.points.len()), weight, true),
        Visibility::Facing => (None, 0, 1.0, false),
    };
    // The mesh samples the camera sees: every round, or (with a point
    // cloud beside them) once, at the start.
    let mut visible: Option<Vec<usize>> = None;
    for round in 0..iterations {
        if let Some(mesh) = mesh
            && (visible.is_none() || !once)
        {
            let vb = CpuRasterizer::default().rasterize(mesh, &pose, k)?;
            let tolerance = 0.003 * size;
            visible = Some(
                (0..on_mesh)
                    .filter(|&i| {
                        let q = pose.apply(&samples.points[i]);
                        let Some((x, y)) = k.project(&q) else {
                            return false;
                        };
                        if x < 0.0 || y < 0.0 {
                            return false;
                        }
                        let (x, y) = (x as u32, y as u32);
                        let Some(z) = vb.depth.get(x, y).map(|z| f64::from(*z)) else {
                            return false;
                        };
                        let own = samples
                            .triangles
                            .get(i)
                            .is_some_and(|t| vb.triangle_id.get(x, y) == Some(t));
                        z > 0.0 && (own || (q.z - z).abs() <= tolerance)
                    })
                    .collect(),
            );
        }
        let facing = samples.points[on_mesh..]
            .iter()
            .zip(samples.normals.get(on_mesh..).unwrap_or(&[]))
            .filter_map(|(p, n)| {
                let (q, n) = (pose.apply(p), pose.rotation * n);
                (n.dot(&q.coords) < 0.0).then_some((q, n, 1.0))
            });
        // (posed sample, its normal, its weight)
        let seen: Vec<(Point3<f64>, Vector3<f64>, f64)> = visible
            .iter()
            .flatten()
            .map(|&i| {
                (
                    pose.apply(&samples.points[i]),
                    pose.rotation * samples.normals[i],
                    mesh_weight,
                )
            })
            .chain(facing)
            .collect();
        if seen.len() < 6 {
            break;
        }
        let seen_pts: Vec<Point3<f64>> = seen.iter().map(|x| x.0).collect();
        let index = PointIndex::new(&seen_pts);
        // (sample, its normal, target point, their distance, weight)
        let mut pairs: Vec<Pair> = target
            .points
            .iter()
            .zip(target_normals)
            .filter_map(|(p, tn)| {
                let j = index
                    .nearest(p, 6)
                    .into_iter()
                    .find(|&j| seen[j].1.dot(tn).abs() >= 0.5)?;
                let (q, n, w) = seen[j];
                Some((q, n, *p, (q - p).norm(), w))
            })
            .collect();
        if pairs.len() < 6 {
            break;
        }
        let mut d: Vec<f64> = pairs.iter().map(|x| x.3).collect();
        d.sort_by(f64::total_cmp);
        // Coarse to fine: pairs up to 5 % of the object's size apart count
        // at first (a start off along one face's normal must not lose that
        // face), the floor halving every 3 rounds down to 2.5 medians.
        let cut = (2.5 * d[d.len() / 2])
            .max(0.05 * size * 0.5f64.powi((round / 3) as i32))
            .min(reach_m);
        pairs.retain(|x| x.3 <= cut);
        if pairs.len() < 6 {
            break;
        }
        let c = pairs.iter().map(|x| x.0.coords).sum::<Vector3<f64>>() / pairs.len() as f64;
        let mut a = Matrix6::<f64>::zeros();
        let mut b = Vector6::<f64>::zeros();
        let mut loss = 0.0;
        for (q, n, p, _, w) in &pairs {
            let arm = (q.coords - c).cross(n);
            let j = Vector6::new(arm.x, arm.y, arm.z, n.x, n.y, n.z);
            let r = (q - p).dot(n);
            a += *w * j * j.transpose();
            b += *w * j * r;
            loss += r.abs();
        }
        losses.push(loss / pairs.len() as f64);
        // Damped (Levenberg-Marquardt): directions the surface does not
        // constrain (a cylinder's spin, a plane's slide) take no step, and
        // those it barely constrains a small one.
        // Per block, in its own units: the turn's (radians; its curvature
        // scales with the object's size squared) and the shift's (metres).
        let (turn, shift) = (
            (a[(0, 0)] + a[(1, 1)] + a[(2, 2)]) / 3.0,
            (a[(3, 3)] + a[(4, 4)] + a[(5, 5)]) / 3.0,
        );
        let undamped = a;
        for i in 0..6 {
            a[(i, i)] += step.damping * if i < 3 { turn } else { shift } + 1e-12;
        }
        let x = if step.hold_below > 0.0 {
            // The spin about the object's up axis, a turn of 1/lever radians
            // per unit, the lever the pairs' RMS distance from that axis
            // through their centroid: a unit moves them by a metre (RMS),
            // as a unit shift does, so that a box's spin, which its faces
            // fix, compares with its shifts as their curvatures do.
            if step.hold_spin {
                let axis = pose.rotation * Vector3::y();
                let lever = (pairs
                    .iter()
                    .map(|x| (x.0.coords - c).cross(&axis).norm_squared())
                    .sum::<f64>()
                    / pairs.len() as f64)
                    .sqrt();
                let spin = axis / lever.max(1e-6 * size);
                held_spin_step(&undamped, &a, &b, step.hold_below, &spin)
            } else {
                held_step(&undamped, &a, &b, step.hold_below)
            }
        } else {
            a.cholesky().map(|ch| -ch.solve(&b))
        };
        let Some(x) = x else {
            break;
        };
        if !x.iter().all(|v| v.is_finite()) {
            break;
        }
        let (w, t) = (
            Vector3::new(x[0], x[1], x[2]),
            Vector3::new(x[3], x[4], x[5]),
        );
        // A trust region: at most MAX_TURN_RAD and MAX_SHIFT of the size per
        // round, so that a badly conditioned round (few pairs on one face)
        // cannot throw the pose off.
        let shrink = 1f64
            .min(MAX_TURN_RAD / w.norm().max(1e-300))
            .min(MAX_SHIFT * size / t.norm().max(1e-300));
        let (w, t) = (w * shrink, t * shrink);
        let turn = Rotation3::new(w);
        pose = Sim3 {
            rotation: turn * pose.rotation,
            translation: turn * (pose.translation - c) + c + t,
            scale: pose.scale,
        };
        if t.norm() + w.norm() * size < 1e-6 * size {
            break;
        }
    }
    Ok((pose, losses))
}

/// The damped Gauss-Newton step `-a⁻¹ b` with no shift along the
/// directions whose curvature in `undamped`'s shift block is below
/// `hold_below` of its largest ([`PlaneStep::hold_below`]); the turn stays
/// free. `None` when the system is singular.
fn held_step(
    undamped: &nalgebra::Matrix6<f64>,
    a: &nalgebra::Matrix6<f64>,
    b: &nalgebra::Vector6<f64>,
    hold_below: f64,
) -> Option<nalgebra::Vector6<f64>> {
    use nalgebra::{DMatrix, Matrix3};
    let shift: Matrix3<f64> = undamped.fixed_view::<3, 3>(3, 3).into_owned();
    let eig = shift.symmetric_eigen();
    let largest = eig.eigenvalues.max();
    let kept: Vec<usize> = (0..3)
        .filter(|&i| eig.eigenvalues[i] >= hold_below * largest)
        .collect();
    // The step lies in the turns and the kept shifts.
    let basis = DMatrix::from_fn(6, 3 + kept.len(), |r, c| match (r, c) {
        (r, c) if c < 3 => f64::from(u8::from(r == c)),
        (r, _) if r < 3 => 0.0,
        (r, c) => eig.eigenvectors[(r - 3, kept[c - 3])],
    });
    solve_within(&basis, a, b)
}

/// [`held_step`] with the spin `spin` (a turn: the object's up axis over
/// a lever) held with the shifts: the weak directions are those of the
/// block of the shifts and this spin, and the two turns orthogonal to it
/// stay free ([`PlaneStep::hold_spin`]). `None` when the system is
/// singular.
fn held_spin_step(
    undamped: &nalgebra::Matrix6<f64>,
    a: &nalgebra::Matrix6<f64>,
    b: &nalgebra::Vector6<f64>,
    hold_below: f64,
    spin: &nalgebra::Vector3<f64>,
) -> Option<nalgebra::Vector6<f64>> {
    use nalgebra::{DMatrix, Matrix4, Matrix6x4, Vector3, Vector6};
    let axis = spin.try_normalize(1e-300)?;
    // The holdable directions: the spin, then the three shifts.
    let mut h = Matrix6x4::<f64>::zeros();
    h.fixed_view_mut::<3, 1>(0, 0).copy_from(spin);
    for i in 0..3 {
        h[(3 + i, 1 + i)] = 1.0;
    }
    let block: Matrix4<f64> = h.transpose() * undamped * h;
    let eig = block.symmetric_eigen();
    let largest = eig.eigenvalues.max();
    let kept: Vec<usize> = (0..4)
        .filter(|&i| eig.eigenvalues[i] >= hold_below * largest)
        .collect();
    // The free turns: the two orthogonal to the spin.
    let u = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = axis.cross(&u).normalize();
    let t2 = axis.cross(&t1);
    let columns: Vec<Vector6<f64>> = [t1, t2]
        .iter()
        .map(|t| Vector6::new(t.x, t.y, t.z, 0.0, 0.0, 0.0))
        .chain(kept.iter().map(|&k| h * eig.eigenvectors.column(k)))
        .collect();
    let basis = DMatrix::from_fn(6, columns.len(), |r, c| columns[c][r]);
    solve_within(&basis, a, b)
}

/// The damped step `-a⁻¹ b` restricted to the span of `basis`'s columns
/// (6 rows): `basis z` with `z` solving `(Bᵀ a B) z = -Bᵀ b`. `None` when
/// that system is singular.
fn solve_within(
    basis: &nalgebra::DMatrix<f64>,
    a: &nalgebra::Matrix6<f64>,
    b: &nalgebra::Vector6<f64>,
) -> Option<nalgebra::Vector6<f64>> {
    use nalgebra::{DMatrix, DVector, Vector6};
    let a = DMatrix::from_column_slice(6, 6, a.as_slice());
    let b = DVector::from_column_slice(b.as_slice());
    let reduced = basis.transpose() * &a * basis;
    let z = reduced
        .cholesky()
        .map(|ch| -ch.solve(&(basis.transpose() * b)))?;
    Some(Vector6::from_column_slice((basis * z).as_slice()))
}

/// Diagonal of the points' bounding box.
fn samples_diagonal(points: &[Point3<f64>]) -> f64 {
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if points.is_empty() {
        0.0
    } else {
        (hi - lo).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::{held_spin_step, held_step};
    use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};
    use proptest::prelude::*;

    /// Normal equations whose shift block has curvatures `shift` along the
    /// axes turned by `turn`, the first two shifts coupled to two turns.
    fn system(shift: [f64; 3], turn: [f64; 3], coupling: f64) -> Matrix6<f64> {
        let mut local =
            Matrix6::from_diagonal(&Vector6::new(2.0, 2.0, 2.0, shift[0], shift[1], shift[2]));
        for i in 0..2 {
            local[(i, 3 + i)] = coupling;
            local[(3 + i, i)] = coupling;
        }
        let r = Rotation3::from_euler_angles(turn[0], turn[1], turn[2]);
        let mut basis = Matrix6::identity();
        basis.fixed_view_mut::<3, 3>(3, 3).copy_from(r.matrix());
        basis * local * basis.transpose()
    }

    /// The tracker's bar ([`super::ICP_HOLD`]) holds a shift fixed at 1.5 %
    /// of the best-fixed one's curvature (a benchmark laptop's slide along
    /// its hinge was at 1.2-2 %), and lets one at 5 % step.
    #[test]
    fn the_tracker_s_bar_holds_a_hinge_slide_and_not_a_fixed_shift() {
        let turn = [0.3, -0.2, 0.1];
        let weak = Rotation3::from_euler_angles(turn[0], turn[1], turn[2]) * Vector3::z();
        let b = Vector6::new(0.1, -0.2, 0.3, 0.4, -0.5, 0.6);
        let along = |weakest: f64| {
            let a = system([1.0, 0.5, weakest], turn, 0.1);
            let x = held_step(&a, &a, &b, super::ICP_HOLD).unwrap();
            Vector3::new(x[3], x[4], x[5]).dot(&weak)
        };
        assert!(along(0.015).abs() < 1e-9, "{}", along(0.015));
        assert!(along(0.05).abs() > 1.0, "{}", along(0.05));
    }

    /// Point-to-plane normal equations (damped as the fit damps them) of a
    /// cylinder of radius 0.04 about the line through `p` along `axis`,
    /// seen from one side, with its cap; `handle`: also a fin standing out
    /// of it, whose side faces turn with the spin. Returns the undamped and
    /// damped systems and the pairs' centroid.
    fn cylinder(
        p: Vector3<f64>,
        axis: Vector3<f64>,
        handle: bool,
    ) -> (Matrix6<f64>, Matrix6<f64>, Vector3<f64>) {
        let axis = axis.normalize();
        let u = axis.cross(&Vector3::new(0.3, 0.5, 0.7)).normalize();
        let v = axis.cross(&u);
        let mut pts: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
        for i in 0..12 {
            let th = -1.2 + 2.4 * f64::from(i) / 11.0;
            let radial = u * th.cos() + v * th.sin();
            for k in 0..6 {
                let q = p + radial * 0.04 + axis * (0.015 * f64::from(k));
                pts.push((q, radial));
            }
            pts.push((p + radial * 0.02 + axis * 0.09, axis));
        }
        if handle {
            for k in 0..6 {
                let q = p + u * (0.05 + 0.005 * f64::from(k)) + axis * 0.04;
                pts.push((q + v * 0.004, v));
                pts.push((q - v * 0.004, -v));
            }
        }
        let c = pts.iter().map(|x| x.0).sum::<Vector3<f64>>() / pts.len() as f64;
        let mut a = Matrix6::zeros();
        for (q, n) in &pts {
            let arm = (q - c).cross(n);
            let j = Vector6::new(arm.x, arm.y, arm.z, n.x, n.y, n.z);
            a += j * j.transpose();
        }
        let (turn, shift) = (
            (a[(0, 0)] + a[(1, 1)] + a[(2, 2)]) / 3.0,
            (a[(3, 3)] + a[(4, 4)] + a[(5, 5)]) / 3.0,
        );
        let mut damped = a;
        for i in 0..6 {
            damped[(i, i)] += super::ICP_DAMPING * if i < 3 { turn } else { shift } + 1e-12;
        }
        (a, damped, c)
    }

    /// How far step `x` spins about the line through `p` along `axis`, in
    /// metres at the object's size `size`: its component along that
    /// motion (the spin and the shift it carries the origin by), the
    /// holdable coordinates of [`super::held_spin_step`].
    fn spin_along(
        x: &Vector6<f64>,
        p: Vector3<f64>,
        axis: Vector3<f64>,
        c: Vector3<f64>,
        size: f64,
    ) -> f64 {
        let axis = axis.normalize();
        let shift = axis.cross(&(c - p));
        let flat = nalgebra::Vector4::new(size, shift.x, shift.y, shift.z).normalize();
        let coords = nalgebra::Vector4::new(
            Vector3::new(x[0], x[1], x[2]).dot(&axis) * size,
            x[3],
            x[4],
            x[5],
        );
        coords.dot(&flat)
    }

    /// A mug seen without its handle: the spin about its body's axis, a
    /// line 3 cm from where the pairs' centroid is, costs nothing; held, the
    /// fit does not spin (nor carry its origin round the axis); with its
    /// handle in view nothing is held and the step is the plain solve.
    #[test]
    fn the_spin_of_a_mug_without_its_handle_is_held() {
        let (p, axis, size) = (
            Vector3::new(0.03, -0.02, 0.6),
            Vector3::new(0.1, 1.0, -0.3),
            0.12,
        );
        let b = Vector6::new(0.01, -0.02, 0.03, 0.04, -0.05, 0.06);
        let spin = axis.normalize() / size;
        let (u, a, c) = cylinder(p, axis, false);
        let free = held_step(&u, &a, &b, super::ICP_HOLD).unwrap();
        let held = held_spin_step(&u, &a, &b, super::ICP_HOLD, &spin).unwrap();
        let (free, held) = (
            spin_along(&free, p, axis, c, size),
            spin_along(&held, p, axis, c, size),
        );
        assert!(free.abs() > 0.01, "{free}");
        assert!(held.abs() < 1e-9, "{held}");
        let (u, a, _) = cylinder(p, axis, true);
        let plain = -a.cholesky().unwrap().solve(&b);
        let held = held_spin_step(&u, &a, &b, super::ICP_HOLD, &spin).unwrap();
        assert!(
            (held - plain).norm() < 1e-9 * plain.norm(),
            "{held} {plain}"
        );
    }

    proptest! {
        /// Wherever the body's axis runs and however it leans, the held
        /// step has no spin about it, and it solves the system within the
        /// directions it keeps: the residual `a x + b` has no part along
        /// the two free turns.
        #[test]
        fn a_held_spin_takes_no_step_about_any_axis(
            p in prop::array::uniform3(-0.1f64..0.1),
            axis in prop::array::uniform3(-1.0f64..1.0),
            b in prop::array::uniform6(-1.0f64..1.0),
        ) {
            let axis = Vector3::from(axis);
            prop_assume!(axis.norm() > 0.2);
            let p = Vector3::from(p) + Vector3::new(0.0, 0.0, 0.6);
            let size = 0.12;
            let (u, a, c) = cylinder(p, axis, false);
            let b = Vector6::from_column_slice(&b);
            let held = held_spin_step(&u, &a, &b, super::ICP_HOLD, &(axis.normalize() / size)).unwrap();
            prop_assert!(spin_along(&held, p, axis, c, size).abs() < 1e-9);
            let r = a * held + b;
            let turn = r.fixed_rows::<3>(0).into_owned();
            let n = axis.normalize();
            prop_assert!((turn - n * n.dot(&turn)).norm() < 1e-9 * (1.0 + b.norm()));
        }

        /// Nothing held, the step is the plain solve; held, it has no
        /// shift along the held direction (the weakest one, 1e-4 of the
        /// largest) and solves the system within the rest.
        #[test]
        fn a_held_shift_takes_no_step_and_the_rest_solves(
            turn in prop::array::uniform3(-3.0f64..3.0),
            coupling in -0.2f64..0.2,
            b in prop::array::uniform6(-1.0f64..1.0),
        ) {
            let a = system([1.0, 0.5, 1e-4], turn, coupling);
            let b = Vector6::from_column_slice(&b);
            let free = held_step(&a, &a, &b, 0.0).unwrap();
            let plain = -a.cholesky().unwrap().solve(&b);
            prop_assert!((free - plain).norm() < 1e-9 * (1.0 + plain.norm()));
            let held = held_step(&a, &a, &b, 1e-2).unwrap();
            let weak = Rotation3::from_euler_angles(turn[0], turn[1], turn[2]) * Vector3::z();
            let shift = Vector3::new(held[3], held[4], held[5]);
            prop_assert!(shift.dot(&weak).abs() < 1e-9, "{}", shift.dot(&weak));
            // The residual a x + b has no part along the free directions.
            let r = a * held + b;
            let along = r.fixed_rows::<3>(3).into_owned();
            prop_assert!(r.fixed_rows::<3>(0).norm() < 1e-9);
            prop_assert!((along - weak * weak.dot(&along)).norm() < 1e-9);
        }
    }
}
