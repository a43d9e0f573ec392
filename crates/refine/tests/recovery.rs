//! Recovery: a target rendered from a known, slightly deformed and
//! anisotropically scaled instance; refinement from a pose 10° and 2 cm
//! off must come back under 3° and 0.5 cm, improve the 3D IoU, keep the
//! mesh sane; the scaled-ICP baseline from the same start is printed
//! beside it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Point3, Rotation3, Unit, Vector3};
use universal6d_core::{Category, Intrinsics, Mesh, RgbdFrame, Sim3};
use universal6d_refine::{RefineConfig, RefineTarget, Refiner, icp_refine};
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::reference_instance;

struct Case {
    reference: Mesh,
    target_mesh: Mesh,
    gt: Sim3,
    start: Sim3,
    target: RefineTarget,
}

fn case(category: Category) -> Case {
    let reference = reference_instance(&category, 3).unwrap();
    // The target instance: anisotropic scale and a slight barrel bulge.
    let mut target_mesh = reference.clone();
    for p in &mut target_mesh.positions {
        let barrel = 1.0 + 0.05 * (1.0 - 4.0 * p.y * p.y).max(0.0);
        *p = Point3::new(p.x * 1.08 * barrel, p.y * 0.95, p.z * 1.04 * barrel);
    }
    let k = Intrinsics::real275();
    let gt = Sim3::new(
        Rotation3::from_euler_angles(2.2, 0.4, 0.3),
        Vector3::new(0.03, -0.02, 0.65),
        0.18,
    )
    .unwrap();
    let r = CpuRasterizer::default()
        .render(&target_mesh, &gt, &k)
        .unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k).unwrap();
    let target = RefineTarget::from_frame(&frame, &r.mask, 64, 500).unwrap();
    let axis = Unit::new_normalize(Vector3::new(0.3, 1.0, -0.4));
    let start = Sim3::new(
        Rotation3::from_axis_angle(&axis, 10f64.to_radians()) * gt.rotation,
        gt.translation + Vector3::new(0.012, -0.01, 0.0125),
        gt.scale,
    )
    .unwrap();
    assert!(((start.translation - gt.translation).norm() - 0.02).abs() < 1e-3);
    Case {
        reference,
        target_mesh,
        gt,
        start,
        target,
    }
}

fn box_iou(a: &Sim3, ea: &Vector3<f64>, b: &Sim3, eb: &Vector3<f64>) -> f64 {
    use universal6d_eval::{IouMode, ObjectPose, iou_3d};
    iou_3d(
        &ObjectPose::new(Category::Camera, *a, *ea),
        &ObjectPose::new(Category::Camera, *b, *eb),
        IouMode::Corrected,
    )
}

#[test]
fn refinement_recovers_pose_and_shape() {
    let c = case(Category::Camera);
    let refiner = Refiner::new(RefineConfig::default()).unwrap();
    let r = refiner
        .refine(&c.reference, &c.start, &c.target, None)
        .unwrap();
    let rot = c.gt.rotation_angle_deg(&r.pose);
    let cm = (r.pose.translation - c.gt.translation).norm() * 100.0;
    let gt_e = c.target_mesh.extents();
    let before = box_iou(&c.gt, &gt_e, &c.start, &c.reference.extents());
    let after = box_iou(&c.gt, &gt_e, &r.pose, &r.extents);
    eprintln!(
        "refined: {rot:.2} deg, {cm:.2} cm, IoU {before:.3} -> {after:.3}, scale {:?}, {} steps, loss {:.4} -> {:.4}",
        r.axis_scale,
        r.steps,
        r.losses[0],
        r.losses[r.losses.len() - 1]
    );
    assert!(rot < 3.0, "rotation error {rot}");
    assert!(cm < 0.5, "translation error {cm}");
    assert!(after > before, "IoU {before} -> {after}");
    assert!(r.losses[r.losses.len() - 1] < r.losses[0]);
    // Mesh sanity: no flipped triangles, bounded edge-length change.
    let rest = &c.reference;
    let normal = |m: &Mesh, t: &[u32; 3]| {
        let p = |i: u32| m.positions[i as usize].cast::<f64>();
        (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])))
    };
    let s = r.axis_scale;
    let mut flipped = 0;
    let mut worst: f64 = 0.0;
    for t in &rest.triangles {
        // Compare against the rest triangle under the same per-axis scale.
        let n0 = normal(rest, t);
        let n0 = Vector3::new(n0.x * s.y * s.z, n0.y * s.x * s.z, n0.z * s.x * s.y);
        let n1 = normal(&r.mesh, t);
        if n0.norm() > 1e-12 && n1.norm() > 1e-12 && n0.dot(&n1) < 0.0 {
            flipped += 1;
        }
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let l0 = (rest.positions[a as usize] - rest.positions[b as usize]).cast::<f64>();
            let l0 = l0.component_mul(&s).norm();
            let l1 = (r.mesh.positions[a as usize] - r.mesh.positions[b as usize])
                .cast::<f64>()
                .norm();
            if l0 > 1e-4 {
                worst = worst.max((l1 / l0 - 1.0).abs());
            }
        }
    }
    eprintln!(
        "flipped {flipped}, worst edge change {:.1} %",
        worst * 100.0
    );
    assert_eq!(flipped, 0);
    assert!(worst < 0.5, "an edge changed by {:.0} %", worst * 100.0);
    // The classical baseline from the same start (reported, not asserted:
    // on this clean rendering it is a strong competitor).
    let icp = icp_refine(&c.reference, &c.start, &c.target, 30).unwrap();
    let icp_rot = c.gt.rotation_angle_deg(&icp);
    let icp_cm = (icp.translation - c.gt.translation).norm() * 100.0;
    let icp_iou = box_iou(&c.gt, &gt_e, &icp, &c.reference.extents());
    eprintln!("scaled ICP: {icp_rot:.2} deg, {icp_cm:.2} cm, IoU {icp_iou:.3}");
    assert!(
        icp_rot < 10.0 && icp_cm < 2.0,
        "ICP should not diverge here"
    );
}

#[test]
fn tracking_follows_a_small_motion_and_is_deterministic() {
    let c = case(Category::Camera);
    let refiner = Refiner::default();
    let small = Sim3::new(
        Rotation3::from_axis_angle(&Vector3::y_axis(), 3f64.to_radians()) * c.gt.rotation,
        c.gt.translation + Vector3::new(0.005, 0.0, 0.0),
        c.gt.scale,
    )
    .unwrap();
    let a = refiner.track(&c.reference, &small, &c.target, 25).unwrap();
    let b = refiner.track(&c.reference, &small, &c.target, 25).unwrap();
    assert_eq!(a.pose, b.pose);
    assert!(a.steps <= 25);
    let cm = (a.pose.translation - c.gt.translation).norm() * 100.0;
    assert!(
        cm < 0.5 - 0.2 || cm < (small.translation - c.gt.translation).norm() * 100.0,
        "{cm}"
    );
}
