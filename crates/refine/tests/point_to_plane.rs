//! Point-to-plane ICP (the tracker's fit) and the surface samples it
//! pairs with: properties over random starts, categories and poses.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Rotation3, Unit, Vector3};
use proptest::prelude::*;
use universal6d_core::{Category, Intrinsics, Mesh, RgbdFrame, Sim3};
use universal6d_refine::{RefineTarget, SurfaceSamples, Visibility, icp_point_to_plane};
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::reference_instance;

fn target_of(mesh: &Mesh, gt: &Sim3) -> RefineTarget {
    let k = Intrinsics::real275();
    let r = CpuRasterizer::default().render(mesh, gt, &k).unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k).unwrap();
    let mut target = RefineTarget::from_frame(&frame, &r.mask, 64, 600).unwrap();
    // Every masked point, edges included (the tracker gates its points in
    // 3D instead of eroding the mask), evenly subsampled.
    let all = frame.masked_points(&r.mask).unwrap();
    let stride = all.len().div_ceil(600);
    target.points = all.into_iter().step_by(stride).collect();
    target
}

#[test]
fn samples_cover_the_surface_by_area_with_unit_normals_on_it() {
    // A unit cube (12 triangles, 8 vertices): samples on every face, none
    // off the surface, normals along the axes.
    let mesh = universal6d_render::testmesh::unit_cube();
    let s = SurfaceSamples::new(&mesh, 1200);
    assert!(
        (1000..=1500).contains(&s.points.len()),
        "{}",
        s.points.len()
    );
    for (p, n) in s.points.iter().zip(&s.normals) {
        assert!((n.norm() - 1.0).abs() < 1e-12);
        let on_face = (0..3).any(|a| (p[a].abs() - 0.5).abs() < 1e-9 && n[a].abs() > 1.0 - 1e-12);
        assert!(on_face, "{p:?} {n:?}");
        assert!(p.coords.amax() <= 0.5 + 1e-9);
    }
    // Each of the 6 faces gets a sixth.
    for a in 0..3 {
        for side in [-0.5, 0.5] {
            let on = s
                .points
                .iter()
                .filter(|p| (p[a] - side).abs() < 1e-9)
                .count();
            assert!(
                on * 6 > s.points.len() * 9 / 10 && on * 6 < s.points.len() * 11 / 10,
                "{on}"
            );
        }
    }
    assert_eq!(SurfaceSamples::new(&mesh, 1200), s, "deterministic");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// From up to 3 degrees and 5 mm per axis off (a tracked frame's
    /// offset), on noiseless depth, the fit puts the surface back where the
    /// depth says: the target points are no farther from the fitted surface
    /// than from the true one (+0.2 mm), with a falling loss and the scale
    /// untouched. The lathe shapes' axes and centres, which their curved
    /// surfaces determine, are back within 1 degree and 2 mm. Depth alone
    /// does not determine the pose of every view (a mug whose handle is
    /// hidden can spin; a laptop seen from behind or a camera seen side-on
    /// is nearly a plate, free to turn and slide in its plane), so for the
    /// other categories only the surface counts.
    #[test]
    fn converges_from_a_small_offset(
        cat in 0usize..6,
        ax in -1.0f64..1.0, ay in -1.0f64..1.0, az in 0.2f64..1.0,
        deg in 0.5f64..3.0,
        dx in -0.005f64..0.005, dy in -0.005f64..0.005, dz in -0.005f64..0.005,
        yaw in 0.0f64..std::f64::consts::TAU,
    ) {
        let category = Category::nocs()[cat].clone();
        let mesh = reference_instance(&category, 5).unwrap();
        let gt = Sim3::new(
            Rotation3::from_euler_angles(-0.5, yaw, 0.1),
            Vector3::new(0.02, -0.01, 0.7),
            0.2,
        ).unwrap();
        let target = target_of(&mesh, &gt);
        let axis = Unit::new_normalize(Vector3::new(ax, ay, az));
        let start = Sim3 {
            rotation: Rotation3::from_axis_angle(&axis, deg.to_radians()) * gt.rotation,
            translation: gt.translation + Vector3::new(dx, dy, dz),
            scale: gt.scale,
        };
        let samples = SurfaceSamples::new(&mesh, 10000);
        let (pose, losses) = icp_point_to_plane(&samples, Visibility::Mesh(&mesh), &start, &target, 30).unwrap();
        prop_assert_eq!(pose.scale, gt.scale);
        prop_assert!(losses.last().unwrap() < losses.first().unwrap());
        let off = |p: &Sim3| surface_distance(&samples, p, &target.points);
        prop_assert!(off(&pose) <= off(&gt) + 2e-4, "{}: {} m against {} m", category.name(), off(&pose), off(&gt));
        if matches!(category, Category::Bottle | Category::Bowl | Category::Can) {
            let t_err = (pose.translation - gt.translation).norm();
            prop_assert!(t_err < 0.002, "{} translation {} m", category.name(), t_err);
            let r_err = (gt.rotation * Vector3::y()).angle(&(pose.rotation * Vector3::y()));
            prop_assert!(r_err.to_degrees() < 1.0, "{} axis {} deg", category.name(), r_err.to_degrees());
        }
    }
}

/// Mean distance from `points` to the nearest of the samples posed by `pose`.
fn surface_distance(
    samples: &SurfaceSamples,
    pose: &Sim3,
    points: &[nalgebra::Point3<f64>],
) -> f64 {
    let posed: Vec<_> = samples.points.iter().map(|p| pose.apply(p)).collect();
    let index = universal6d_features3d::PointIndex::new(&posed);
    points
        .iter()
        .map(|p| (posed[index.nearest(p, 1)[0]] - p).norm())
        .sum::<f64>()
        / points.len() as f64
}

#[test]
fn too_few_points_is_a_typed_error() {
    let mesh = reference_instance(&Category::Mug, 1).unwrap();
    let gt = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.7), 0.2).unwrap();
    let mut target = target_of(&mesh, &gt);
    target.points.truncate(5);
    let samples = SurfaceSamples::new(&mesh, 500);
    let e = icp_point_to_plane(&samples, Visibility::Facing, &gt, &target, 5).unwrap_err();
    assert!(e.to_string().contains("at least 6"), "{e}");
}

/// The depth points of `mesh` at `gt` as a fit target, and the same points
/// with normals towards the camera, in the object frame: a seen surface.
fn seen_from(mesh: &Mesh, gt: &Sim3) -> (RefineTarget, SurfaceSamples) {
    use universal6d_features3d::{PointIndex, estimate_normals};
    let first = target_of(mesh, gt);
    let normals = estimate_normals(
        &first.points,
        &PointIndex::new(&first.points),
        10,
        &nalgebra::Point3::origin(),
    );
    let inv = gt.inverse();
    let cloud = SurfaceSamples {
        points: first.points.iter().map(|p| inv.apply(p)).collect(),
        normals: normals.iter().map(|n| gt.rotation.inverse() * n).collect(),
        triangles: Vec::new(),
    };
    (first, cloud)
}

/// A seen surface (points with normals towards the camera that saw them,
/// `Visibility::Facing`) as the model: the depth of a second view, 4
/// degrees round the object, fits back onto it from a start 2 degrees and
/// 4 mm off, every category.
#[test]
fn a_seen_surface_is_a_model_too() {
    for category in Category::nocs() {
        let mesh = reference_instance(&category, 2).unwrap();
        let gt = Sim3::new(
            Rotation3::from_euler_angles(-0.6, 0.7, 0.0),
            Vector3::new(0.0, 0.0, 0.7),
            0.2,
        )
        .unwrap();
        // The cloud, from the first view, in the object frame.
        let (_, cloud) = seen_from(&mesh, &gt);
        // The second view: the object turned by 4 degrees about its up axis.
        let turned = Sim3 {
            rotation: gt.rotation
                * Rotation3::from_axis_angle(&Vector3::y_axis(), 4f64.to_radians()),
            ..gt
        };
        let target = target_of(&mesh, &turned);
        let start = Sim3 {
            rotation: Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians())
                * turned.rotation,
            translation: turned.translation + Vector3::new(0.004, 0.0, 0.0),
            ..turned
        };
        let (pose, _) =
            icp_point_to_plane(&cloud, Visibility::Facing, &start, &target, 20).unwrap();
        let off = |p: &Sim3| surface_distance(&cloud, p, &target.points);
        assert!(
            off(&pose) <= off(&turned) + 2e-4,
            "{}: {} m against {} m",
            category.name(),
            off(&pose),
            off(&turned)
        );
    }
}

/// A laptop seen obliquely, `distance` metres ahead, `scale` times its
/// normalised size.
fn laptop_at(distance: f64, scale: f64) -> (Mesh, Sim3) {
    let mesh = reference_instance(&Category::Laptop, 2).unwrap();
    let gt = Sim3::new(
        Rotation3::from_euler_angles(-0.6, 0.7, 0.0),
        Vector3::new(0.0, 0.0, distance),
        scale,
    )
    .unwrap();
    (mesh, gt)
}

/// The tracker's fit against the seen surface `cloud` (as
/// [`Visibility::Facing`]) from `start`, 10 rounds with pairs at most
/// `reach` apart, stepping by `step`: the fitted pose.
fn fit_seen(
    cloud: &SurfaceSamples,
    start: &Sim3,
    target: &RefineTarget,
    reach: f64,
    step: universal6d_refine::PlaneStep,
) -> Sim3 {
    use universal6d_refine::{icp_point_to_plane_within, target_normals};
    icp_point_to_plane_within(
        cloud,
        Visibility::Facing,
        start,
        target,
        &target_normals(target),
        10,
        reach,
        step,
    )
    .unwrap()
    .0
}

/// A reach bounds the pairs: a quarter of a large surface's target points
/// 6 cm in front of it (an occluder) pull the unbounded fit, whose first
/// rounds keep pairs up to 5 % of the size (7.5 cm here) apart, and not
/// the one whose pairs may be at most 2 cm apart. (Points moved along the
/// surface stay within reach of it: the reach does not help there.)
#[test]
fn pairs_beyond_the_reach_do_not_pull_the_fit() {
    // A surface the size of a table top, 2.5 m away.
    let (mesh, gt) = laptop_at(2.5, 1.5);
    let (first, cloud) = seen_from(&mesh, &gt);
    let mut target = first.clone();
    let n = target.points.len();
    for p in target.points.iter_mut().take(n / 4) {
        p.z -= 0.06;
    }
    let moved = |p: &Sim3| (p.translation - gt.translation).norm() + p.rotation_angle_rad(&gt);
    // The spin about the up axis free: the plates seen face-on fix it only
    // by their edges, and held (the default) the occluder's pull on the
    // unbounded fit falls from 0.077 to 0.005; the reach is what is tested.
    let mut step = universal6d_refine::PlaneStep::default();
    step.hold_spin = false;
    let fit = |reach: f64| fit_seen(&cloud, &gt, &target, reach, step);
    let (free, bounded) = (fit(f64::INFINITY), fit(0.02));
    // Measured: 0.077 (metres plus radians) against 2e-16.
    assert!(moved(&free) > 0.01, "{}", moved(&free));
    assert!(moved(&bounded) < 1e-6, "{}", moved(&bounded));
}

/// A laptop 0.8 m ahead and the middle of its plates as the camera sees
/// them, without their ends (the hinge runs along the object's `z` axis):
/// a seen strip, in the object frame.
fn seen_strip() -> (Mesh, Sim3, SurfaceSamples) {
    let (mesh, gt) = laptop_at(0.8, 0.4);
    let (_, seen) = seen_from(&mesh, &gt);
    let reach = mesh.extents().z / 4.0;
    let strip: Vec<usize> = (0..seen.points.len())
        .filter(|&i| seen.points[i].z.abs() < reach)
        .collect();
    let cloud = SurfaceSamples {
        points: strip.iter().map(|&i| seen.points[i]).collect(),
        normals: strip.iter().map(|&i| seen.normals[i]).collect(),
        triangles: Vec::new(),
    };
    (mesh, gt, cloud)
}

/// The seen surface with the reference beside it
/// (`Visibility::MeshAndFacing`): a seen strip of a laptop, the middle of
/// its plates without their ends, leaves the slide along the hinge free,
/// so a start 1 cm off along the hinge stays off when fitted to the strip
/// alone. With the reference's samples beside it, at a third of the
/// strip's weight, the plates' ends bring it back: a fit against a mesh
/// holds nothing ([`universal6d_refine::ICP_HOLD`]).
#[test]
fn the_reference_beside_a_seen_strip_fixes_the_slide_along_it() {
    let (mesh, gt, cloud) = seen_strip();
    let target = target_of(&mesh, &gt);
    let hinge = gt.rotation * Vector3::z();
    let start = Sim3 {
        translation: gt.translation + hinge * 0.01,
        ..gt
    };
    let slide = |p: &Sim3| (p.translation - gt.translation).dot(&hinge);
    let (alone, _) = icp_point_to_plane(&cloud, Visibility::Facing, &start, &target, 10).unwrap();
    let reference = SurfaceSamples::new(&mesh, 10_000);
    let mut both = reference.clone();
    both.points.extend_from_slice(&cloud.points);
    both.normals.extend_from_slice(&cloud.normals);
    let mixed = Visibility::MeshAndFacing {
        mesh: &mesh,
        on_mesh: reference.points.len(),
        weight: 0.3,
    };
    let (fixed, _) = icp_point_to_plane(&both, mixed, &start, &target, 10).unwrap();
    // Measured: 10.0 mm alone (the seen strip's slide is held: see the
    // next test), 0.03 mm with the reference (a mesh's edges are not held).
    assert!(slide(&alone).abs() > 0.005, "alone: {} m", slide(&alone));
    assert!(
        slide(&fixed).abs() < 0.001,
        "with the reference: {} m",
        slide(&fixed)
    );
}

/// The fit's hold ([`universal6d_refine::ICP_HOLD`]): a seen strip of a
/// laptop, the middle of its plates without their ends, barely fixes the
/// slide along the hinge. From a start 1 cm off along the hinge and 5 mm
/// off along the base's normal, the held fit takes the normal offset
/// away and leaves the slide where the start put it (the caller's
/// prediction); the damped fit alone lets the strip's edges pull the
/// slide by millimetres.
#[test]
fn a_slide_the_surface_leaves_free_stays_where_the_start_put_it() {
    use universal6d_refine::PlaneStep;
    let (mesh, gt, cloud) = seen_strip();
    let target = target_of(&mesh, &gt);
    let (hinge, up) = (gt.rotation * Vector3::z(), gt.rotation * Vector3::y());
    let start = Sim3 {
        translation: gt.translation + hinge * 0.01 + up * 0.005,
        ..gt
    };
    let fit = |step| fit_seen(&cloud, &start, &target, f64::INFINITY, step);
    let off = |p: &Sim3, axis: &Vector3<f64>| (p.translation - gt.translation).dot(axis);
    let held = fit(PlaneStep::default());
    let damped = fit(PlaneStep::damped(universal6d_refine::ICP_DAMPING));
    // Measured: 10.004 mm of slide held, 8.25 mm damped; 0.07 mm left
    // along the normal by both.
    assert!(
        (off(&held, &hinge) - 0.01).abs() < 1e-4,
        "{}",
        off(&held, &hinge)
    );
    assert!(off(&held, &up).abs() < 5e-4, "{}", off(&held, &up));
    assert!(
        (off(&damped, &hinge) - 0.01).abs() > 1e-3,
        "{}",
        off(&damped, &hinge)
    );
}

/// The spin hold ([`universal6d_refine::PlaneStep::hold_spin`], on by
/// default) holds only a spin the seen surface leaves free: a camera's
/// faces fix its spin about its up axis, so, seen from 8 directions round
/// it, from a start turned 3 degrees about that axis the held fit turns
/// back as the unheld one does (measured: at most 0.04 degrees off).
/// With the spin measured at the object's size instead of at the pairs'
/// own distance from the axis, a compact body's spin fell below the bar:
/// seen side-on (the 7th view) the held fit stayed 2.7 degrees off, and a
/// camera turning on the table was left behind (the tracker's tests: 23.6
/// degrees off after 8 frames).
#[test]
fn a_spin_the_surface_fixes_is_not_held() {
    use universal6d_refine::PlaneStep;
    let mesh = reference_instance(&Category::Camera, 2).unwrap();
    for k in 0..8 {
        let yaw = f64::from(k) * std::f64::consts::FRAC_PI_4;
        let gt = Sim3::new(
            Rotation3::from_euler_angles(-0.4, 0.0, 0.0)
                * Rotation3::from_euler_angles(0.0, yaw, 0.0),
            Vector3::new(0.02, -0.01, 0.7),
            0.12,
        )
        .unwrap();
        let (target, cloud) = seen_from(&mesh, &gt);
        let up = Unit::new_normalize(gt.rotation * Vector3::y());
        let start = Sim3 {
            rotation: Rotation3::from_axis_angle(&up, 3f64.to_radians()) * gt.rotation,
            ..gt
        };
        let fit = |step| fit_seen(&cloud, &start, &target, f64::INFINITY, step);
        let mut free = PlaneStep::default();
        free.hold_spin = false;
        let (held, free) = (fit(PlaneStep::default()), fit(free));
        let deg = |p: &Sim3| p.rotation_angle_rad(&gt).to_degrees();
        assert!(deg(&held) < 0.5, "view {k}: held {}°", deg(&held));
        assert!(
            (deg(&held) - deg(&free)).abs() < 0.1,
            "view {k}: {} {}",
            deg(&held),
            deg(&free)
        );
    }
}
