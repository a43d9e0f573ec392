//! `size_matched`: a start at the target's size for a fit that found the
//! wrong one. The object's own depth, a start at half (or 1.6 times) its
//! size about its own centre: the start it proposes is within a few percent
//! of the true scale and a centimetre of the true centre, and at the true
//! pose it proposes (nearly) no change. Under a truncated mask the pixels
//! the depth says may be hidden are left out, so the truncation shrinks it
//! far less than when they count.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Category, Mask, Sim3};
use universal6d_refine::size_matched;

const TOLERANCE_M: f64 = 0.02;

/// The object's own depth with a wall 0.3 m behind it where nothing was
/// rendered: a real scene has a table or a wall there, whose depth says an
/// outline drawn too large would be seen.
fn with_wall(
    (mesh, gt, mut target): (
        universal6d_core::Mesh,
        Sim3,
        universal6d_refine::RefineTarget,
    ),
) -> (
    universal6d_core::Mesh,
    Sim3,
    universal6d_refine::RefineTarget,
) {
    for d in &mut target.depth {
        if *d <= 0.0 {
            *d = 1.0;
        }
    }
    (mesh, gt, target)
}

/// Category `i` of the ICP tests at its test pose, 0.7 m away, its mask
/// `mask(silhouette)`, a wall behind it.
fn case(
    i: usize,
    category: &Category,
    mask: impl FnOnce(&Mask) -> Mask,
) -> (
    universal6d_core::Mesh,
    Sim3,
    universal6d_refine::RefineTarget,
) {
    with_wall(common::own_depth(
        category,
        3,
        Rotation3::from_euler_angles(2.2 + 0.3 * i as f64, 0.4, 0.1 * i as f64),
        Vector3::new(0.03, -0.02, 0.7),
        mask,
    ))
}

/// `gt` scaled by `factor` about the object's origin (its translation kept).
fn scaled(gt: &Sim3, factor: f64) -> Sim3 {
    Sim3 {
        scale: gt.scale * factor,
        ..*gt
    }
}

#[test]
fn a_mis_scaled_start_is_brought_to_the_target_size() {
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        let (mesh, gt, target) = case(i, &category, Mask::clone);
        let (_, at_gt) = size_matched(&mesh, &gt, &target, TOLERANCE_M)
            .unwrap()
            .unwrap();
        eprintln!("{category}: ratio at the true pose {at_gt:.3}");
        // The target's points come from the mask eroded by 2 pixels, so
        // they spread a few percent less than the whole outline.
        assert!((0.92..1.02).contains(&at_gt), "{category}: {at_gt}");
        for factor in [0.5, 1.6] {
            let start = scaled(&gt, factor);
            let (moved, ratio) = size_matched(&mesh, &start, &target, TOLERANCE_M)
                .unwrap()
                .unwrap();
            let s = moved.scale / gt.scale;
            let cm = (moved.translation - gt.translation).norm() * 100.0;
            eprintln!("{category} x{factor}: ratio {ratio:.3}, scale {s:.3}, {cm:.2} cm");
            assert!((0.9..1.12).contains(&s), "{category} x{factor}: scale {s}");
            assert!(cm < 1.5, "{category} x{factor}: {cm} cm");
            assert_eq!(moved.rotation, gt.rotation);
        }
    }
}

#[test]
fn pixels_the_depth_may_hide_do_not_shrink_a_truncated_target() {
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        let (mesh, gt, target) = case(i, &category, |m| common::cut_left(m, 0.35));
        let (_, kept) = size_matched(&mesh, &gt, &target, TOLERANCE_M)
            .unwrap()
            .unwrap();
        // A negative tolerance excuses no pixel: the cut part then counts as
        // shown, and the target looks smaller than the object.
        let (_, counted) = size_matched(&mesh, &gt, &target, -1.0).unwrap().unwrap();
        eprintln!("{category}: ratio {kept:.3} with the rule, {counted:.3} without");
        assert!(
            (1.0 - kept).abs() < (1.0 - counted).abs(),
            "{category}: {kept} against {counted}"
        );
        assert!((0.9..1.05).contains(&kept), "{category}: {kept}");
    }
}
