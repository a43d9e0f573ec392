//! One suite that every [`PoseRefiner`] runs: on clean data a right pose
//! stays put, from a perturbed pose the refiner's own loss does not
//! increase (and the pose gets closer), and too few target points is a
//! typed error.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Category, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_refine::{
    PoseRefiner, RefineConfig, RefineError, RefineTarget, Refiner, ScaledIcp,
};
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::reference_instance;

fn k() -> Intrinsics {
    Intrinsics::new(640.0, 640.0, 160.0, 120.0, 320, 240).unwrap()
}

fn truth() -> Sim3 {
    Sim3::new(
        Rotation3::new(Vector3::new(0.4, 0.9, -0.2)),
        Vector3::new(0.01, -0.02, 0.7),
        0.22,
    )
    .unwrap()
}

/// The mug rendered at the true pose: a clean frame, its mask and a densely
/// sampled target (at 64 px and 500 points the vertex-to-sample bias alone
/// moves a right pose by 1-2 degrees and 2-3 mm).
fn clean() -> (Mesh, RefineTarget) {
    let mesh = reference_instance(&Category::Mug, 3).unwrap();
    let r = CpuRasterizer::default()
        .render(&mesh, &truth(), &k())
        .unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k()).unwrap();
    let target = RefineTarget::from_frame(&frame, &r.mask, 128, 4000).unwrap();
    (mesh, target)
}

fn errors(a: &Sim3, b: &Sim3) -> (f64, f64) {
    (
        a.rotation_angle_deg(b),
        (a.translation - b.translation).norm(),
    )
}

macro_rules! refiner_suite {
    ($name:ident, $make:expr) => {
        mod $name {
            use super::*;

            fn refiner() -> Box<dyn PoseRefiner> {
                Box::new($make)
            }

            #[test]
            fn a_right_pose_stays_put_on_clean_data() {
                let (mesh, target) = clean();
                let r = refiner()
                    .refine_pose(&mesh, &truth(), &target, None)
                    .unwrap();
                let (rot, trans) = errors(&r.pose, &truth());
                assert!(rot < 1.0 && trans < 0.003, "moved {rot} deg, {trans} m");
                assert!((r.pose.scale / truth().scale - 1.0).abs() < 0.02);
            }

            #[test]
            fn the_loss_does_not_increase_and_the_pose_improves() {
                let (mesh, target) = clean();
                let t = truth();
                let start = Sim3::new(
                    Rotation3::new(Vector3::new(0.0, 0.12, 0.05)) * t.rotation,
                    t.translation + Vector3::new(0.012, -0.008, 0.01),
                    t.scale,
                )
                .unwrap();
                let r = refiner().refine_pose(&mesh, &start, &target, None).unwrap();
                let (first, last) = (r.losses[0], *r.losses.last().unwrap());
                assert!(last <= first, "loss {first} -> {last}");
                let before = errors(&start, &t);
                let after = errors(&r.pose, &t);
                assert!(
                    after.1 < before.1,
                    "translation {} -> {} m",
                    before.1,
                    after.1
                );
                assert!(
                    after.0 < before.0,
                    "rotation {} -> {} deg",
                    before.0,
                    after.0
                );
            }

            #[test]
            fn a_known_scale_is_kept_and_the_shape_not_changed() {
                let (mesh, mut target) = clean();
                target.known_scale = true;
                let t = truth();
                // Start at a wrong scale: a known size must not be refitted.
                let start = Sim3::new(
                    Rotation3::new(Vector3::new(0.0, 0.1, 0.0)) * t.rotation,
                    t.translation + Vector3::new(0.01, 0.0, 0.0),
                    t.scale * 1.1,
                )
                .unwrap();
                let r = refiner().refine_pose(&mesh, &start, &target, None).unwrap();
                assert_eq!(r.pose.scale, start.scale);
                assert_eq!(r.axis_scale, Vector3::repeat(1.0));
                assert_eq!(r.mesh.positions, mesh.positions);
                // Without the flag the same start refits the scale.
                target.known_scale = false;
                let free = refiner().refine_pose(&mesh, &start, &target, None).unwrap();
                let size = |r: &universal6d_refine::Refinement| r.pose.scale * r.axis_scale.max();
                assert!(
                    size(&free) < start.scale,
                    "{} vs {}",
                    size(&free),
                    start.scale
                );
            }

            #[test]
            fn deterministic() {
                let (mesh, target) = clean();
                let a = refiner()
                    .refine_pose(&mesh, &truth(), &target, None)
                    .unwrap();
                let b = refiner()
                    .refine_pose(&mesh, &truth(), &target, None)
                    .unwrap();
                assert_eq!(a.pose, b.pose);
                assert_eq!(a.losses, b.losses);
            }

            #[test]
            fn too_few_target_points_is_a_typed_error() {
                let mesh = reference_instance(&Category::Mug, 3).unwrap();
                let frame = RgbdFrame::new(
                    universal6d_core::RgbImage::filled(320, 240, [0; 3]),
                    universal6d_core::DepthImage::filled(320, 240, 0.0),
                    k(),
                )
                .unwrap();
                let mut mask = Mask::filled(320, 240, false);
                *mask.get_mut(80, 60).unwrap() = true;
                let e = RefineTarget::from_frame(&frame, &mask, 64, 500)
                    .and_then(|t| refiner().refine_pose(&mesh, &truth(), &t, None).map(|_| ()));
                assert!(matches!(e, Err(RefineError::NoTarget(_))), "{e:?}");
            }
        }
    };
}

refiner_suite!(adam, Refiner::new(RefineConfig::default()).unwrap());
refiner_suite!(icp, ScaledIcp::default());
