//! The two-sided scaled ICP the coarse stage fits its pose hypotheses with,
//! beside the one-sided baseline, on an object's own rendered depth (300
//! target points, as the coarse stage uses). Neither is exact on sparse
//! samples: from the true pose both lose some scale in 8 rounds (one-sided:
//! boundary vertices pair with target points inside the silhouette;
//! two-sided: also target points pair with the nearest, sparse, vertex).
//! What the coarse stage relies on is that a fit from a pose 1 cm off and
//! 0.8 of the size lands near the truth.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Category, Intrinsics, RgbdFrame, Sim3};
use universal6d_refine::{RefineTarget, icp_refine, icp_refine_two_sided};
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::reference_instance;

#[test]
fn two_sided_icp_fits_a_shifted_small_start_near_the_truth() {
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        let (mesh, gt, target) = common::own_depth(
            &category,
            5,
            Rotation3::from_euler_angles(2.0 + 0.3 * i as f64, 0.5, 0.2 * i as f64),
            Vector3::new(0.02, -0.03, 0.7),
            Clone::clone,
        );
        let small = Sim3 {
            scale: gt.scale * 0.8,
            translation: gt.translation + Vector3::new(0.006, -0.008, 0.0),
            ..gt
        };
        let rel = |p: &Sim3| p.scale / gt.scale;
        let cm = |p: &Sim3| (p.translation - gt.translation).norm() * 100.0;
        let fit = icp_refine_two_sided(&mesh, &small, &target, 8).unwrap();
        let one = icp_refine(&mesh, &small, &target, 8).unwrap();
        let (s, c, deg) = (rel(&fit), cm(&fit), gt.rotation_angle_deg(&fit));
        eprintln!(
            "{category}: two-sided scale {s:.3}, {c:.2} cm, {deg:.2} deg; one-sided scale {:.3}, {:.2} cm, {:.2} deg",
            rel(&one),
            cm(&one),
            gt.rotation_angle_deg(&one)
        );
        // Measured when written (two-sided): scale 0.88 / 0.91 / 0.85,
        // 0.93 / 0.61 / 0.98 cm, 0.7 / 2.8 / 1.4 deg for camera / mug /
        // laptop (one-sided: 0.90 / 0.92 / 0.90, up to 1.0 cm and 4.6 deg).
        // The bounds are what a hypothesis fit must deliver before the
        // refinement: inside the 5 deg / 2 cm bin, the scale grown from 0.8.
        assert!((0.83..1.0).contains(&s), "{category}: scale {s}");
        assert!(c < 2.0, "{category}: {c} cm");
        assert!(deg < 5.0, "{category}: {deg} deg");
        // From the truth itself it keeps near it, a little smaller
        // (measured: 0.95 / 0.94 / 0.88 of the scale, under 0.8 cm).
        let stay = icp_refine_two_sided(&mesh, &gt, &target, 8).unwrap();
        assert!(
            (0.83..=1.0).contains(&rel(&stay)),
            "{category}: {}",
            rel(&stay)
        );
        assert!(cm(&stay) < 1.0, "{category}: {} cm", cm(&stay));
    }
}

/// Too few target points are a typed error, not a panic.
#[test]
fn two_sided_icp_needs_target_points() {
    let mesh = reference_instance(&Category::Can, 0).unwrap();
    let k = Intrinsics::real275();
    let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.6), 0.2).unwrap();
    let r = CpuRasterizer::default().render(&mesh, &pose, &k).unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k).unwrap();
    let mut target = RefineTarget::from_frame(&frame, &r.mask, 64, 300).unwrap();
    target.points.truncate(2);
    assert!(icp_refine_two_sided(&mesh, &pose, &target, 8).is_err());
}
