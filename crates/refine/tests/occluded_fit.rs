//! The occlusion rule of the hypothesis fit (`IcpConfig::hidden_tolerance_m`):
//! with the mask cut on one side while the depth still shows the whole
//! object (a truncated mask, as `eval`'s `occlude=` perturbation makes), the
//! posed vertices on the cut part find no target points near them. Paired
//! anyway, they pull the fit towards the visible part; left out, the fit
//! stays where the visible part says.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Category, Sim3};
use universal6d_refine::{IcpConfig, icp_fit};

#[test]
fn leaving_out_maybe_hidden_vertices_keeps_a_truncated_fit_in_place() {
    let mut worst_on = 0.0f64;
    let mut best_off = f64::INFINITY;
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        let (mesh, gt, target) = common::own_depth(
            &category,
            3,
            Rotation3::from_euler_angles(2.2 + 0.3 * i as f64, 0.4, 0.1 * i as f64),
            Vector3::new(0.03, -0.02, 0.7),
            |m| common::cut_left(m, 0.35),
        );
        let mut cfg = IcpConfig::default();
        cfg.iterations = 8;
        cfg.two_sided = true;
        let off = icp_fit(&mesh, &gt, &target, &cfg).unwrap();
        cfg.hidden_tolerance_m = Some(0.02);
        let on = icp_fit(&mesh, &gt, &target, &cfg).unwrap();
        let cm = |p: &Sim3| (p.translation - gt.translation).norm() * 100.0;
        eprintln!(
            "{category}: hidden left out {:.2} cm, scale {:.3}; paired {:.2} cm, scale {:.3}",
            cm(&on),
            on.scale / gt.scale,
            cm(&off),
            off.scale / gt.scale
        );
        worst_on = worst_on.max(cm(&on));
        best_off = best_off.min(cm(&off));
        assert!(
            cm(&on) < cm(&off),
            "{category}: {} >= {}",
            cm(&on),
            cm(&off)
        );
        assert!(
            on.scale / gt.scale > off.scale / gt.scale,
            "{category}: the rule should shrink the fit less"
        );
        // Measured when written: camera 0.33 cm / 0.962, mug 0.28 cm /
        // 0.957 with the rule (0.56 cm / 0.93 and 0.56 cm / 0.92 paired).
        // The laptop, a few cuboids with few vertices, fits poorly either
        // way (1.4 cm / 0.77 against 1.9 cm / 0.76).
        if category != Category::Laptop {
            assert!(cm(&on) < 0.45, "{category}: {} cm", cm(&on));
            assert!(
                on.scale / gt.scale > 0.945,
                "{category}: {}",
                on.scale / gt.scale
            );
        }
    }
    eprintln!("worst with the rule {worst_on:.2} cm, best without {best_off:.2} cm");
}

#[test]
fn the_refinement_lets_an_object_cut_by_the_border_extend_beyond_it() {
    use universal6d_refine::{RefineConfig, Refiner};
    use universal6d_render::{CpuRasterizer, Renderer};
    let refiner = Refiner::new(RefineConfig::default()).unwrap();
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        // About 0.36 m left of the axis at 0.7 m: the left border of the
        // REAL275 image cuts the object; the depth shows nothing there.
        let (mesh, gt, target) = common::own_depth(
            &category,
            3,
            Rotation3::from_euler_angles(2.2 + 0.3 * i as f64, 0.4, 0.1 * i as f64),
            Vector3::new(-0.36, -0.02, 0.7),
            Clone::clone,
        );
        assert!(
            target.beyond_frame.iter().any(|&b| b),
            "{category}: the crop should reach past the border"
        );
        let rendered = CpuRasterizer::default()
            .render(&mesh, &gt, &target.intrinsics)
            .unwrap()
            .depth;
        let mut aware = target.clone();
        aware.ignore_hidden(&rendered, 0.02).unwrap();
        let mut blind = target.clone();
        blind.beyond_frame.clear();
        blind.ignore_hidden(&rendered, 0.02).unwrap();
        let size = |t| {
            let r = refiner.refine(&mesh, &gt, t, None).unwrap();
            let s = r.pose.scale * r.axis_scale.mean() / gt.scale;
            (s, (r.pose.translation - gt.translation).norm() * 100.0)
        };
        let (on, on_cm) = size(&aware);
        let (off, off_cm) = size(&blind);
        eprintln!(
            "{category}: beyond the frame hidden: size {on:.3}, {on_cm:.2} cm; counted: {off:.3}, {off_cm:.2} cm"
        );
        assert!(
            (on - 1.0).abs() < (off - 1.0).abs(),
            "{category}: size {on} against {off}"
        );
        assert!(on_cm < off_cm, "{category}: {on_cm} cm against {off_cm}");
        // Measured when written: size 0.931 / 0.943 / 0.945 and 0.61 / 0.25 /
        // 0.58 cm (camera, mug, laptop); counted, 0.813 / 0.791 / 0.920 and
        // 2.68 / 1.95 / 1.22 cm.
        assert!(on > 0.92 && on_cm < 1.0, "{category}: {on}, {on_cm} cm");
    }
}

#[test]
fn ignore_hidden_leaves_out_occluded_pixels_and_those_beyond_the_frame() {
    use universal6d_core::{DepthImage, Intrinsics};
    use universal6d_refine::RefineTarget;
    // Five crop pixels, the object rendered at 0.6 m on all but the last:
    // in the mask; outside it with something in front (0.5 m); outside it
    // with the table seen behind (0.9 m); outside it beyond the frame (no
    // depth there); outside it, not rendered.
    let mut target = RefineTarget {
        points: Vec::new(),
        intrinsics: Intrinsics::new(100.0, 100.0, 2.5, 0.5, 5, 1).unwrap(),
        mask: vec![true, false, false, false, false],
        depth: vec![0.6, 0.5, 0.9, 0.0, 0.9],
        ignore: Vec::new(),
        beyond_frame: vec![false, false, false, true, false],
        known_scale: false,
        upright_axis: None,
    };
    let rendered = DepthImage::from_fn(5, 1, |u, _| if u < 4 { 0.6 } else { 0.0 });
    target.ignore_hidden(&rendered, 0.02).unwrap();
    assert_eq!(target.ignore, vec![false, true, false, true, false]);
    // Not known to lie beyond the frame, a pixel without depth contradicts.
    target.beyond_frame.clear();
    target.ignore_hidden(&rendered, 0.02).unwrap();
    assert_eq!(target.ignore, vec![false, true, false, false, false]);
}
