//! Matching and lifting on degenerate inputs: typed errors, no panics.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{DepthImage, Intrinsics, Mask, RgbImage, RgbdFrame, Sim3};
use universal6d_correspond::{
    CorrespondError, LiftConfig, MatchConfig, Selection, lift, match_cells,
};
use universal6d_features2d::{CropRect, DenseDescriptor, FeatureExtractor};
use universal6d_render::testmesh::unit_cube;
use universal6d_render::{CpuRasterizer, Renderer};

#[test]
fn empty_masks_are_errors() {
    let img = RgbImage::from_fn(112, 112, |u, v| [(u * 2) as u8, (v * 2) as u8, 50]);
    let m = DenseDescriptor::default().extract(&img, None).unwrap();
    let all = vec![true; m.cells()];
    let none = vec![false; m.cells()];
    assert!(matches!(
        match_cells(&m, &none, &m, &all, &MatchConfig::default()),
        Err(CorrespondError::EmptyMask("target"))
    ));
    assert!(matches!(
        match_cells(&m, &all, &m, &none, &MatchConfig::default()),
        Err(CorrespondError::EmptyMask("reference"))
    ));
    assert!(matches!(
        match_cells(&m, &all[1..], &m, &all, &MatchConfig::default()),
        Err(CorrespondError::Mismatch(_))
    ));
    // Matching a map with itself: every cell is its own mutual nearest neighbour.
    let r = match_cells(&m, &all, &m, &all, &{
        let mut c = MatchConfig::default();
        c.m = 1000;
        c.selection = Selection::Mutual;
        c
    })
    .unwrap();
    assert!(
        r.matches
            .iter()
            .all(|c| c.target == c.reference && c.cycle_distance == 0.0)
    );
    assert!((r.confidence - 1.0).abs() < 1e-4);
}

#[test]
fn all_invalid_depth_is_an_error() {
    let k = Intrinsics::new(300.0, 300.0, 56.0, 56.0, 112, 112).unwrap();
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.3, 0.4, 0.0)),
        Vector3::new(0.0, 0.0, 0.6),
        0.15,
    )
    .unwrap();
    let render = CpuRasterizer::default()
        .render(&unit_cube(), &pose, &k)
        .unwrap();
    let mask: Mask = render.mask.clone();
    let crop = CropRect::whole(&render.color);
    let d = DenseDescriptor::default();
    let (t, r) = (
        d.extract(&render.color, Some(crop)).unwrap(),
        d.extract(&render.color, None).unwrap(),
    );
    let (tc, rc) = (
        t.downsample_mask(&mask, 0.5),
        r.downsample_mask(&render.mask, 0.5),
    );
    let matches = match_cells(&t, &tc, &r, &rc, &MatchConfig::default()).unwrap();
    // With the rendered depth the matches lift; with no valid depth they cannot.
    let good = RgbdFrame::new(render.color.clone(), render.depth.clone(), k).unwrap();
    let lifted = lift(
        &matches.matches,
        &t,
        &good,
        &mask,
        &r,
        &render,
        &LiftConfig::default(),
    )
    .unwrap();
    assert!(!lifted.is_empty());
    // Self-matches of a rendering lift to points that agree with the pose.
    let err = lifted
        .iter()
        .map(|c| (pose.inverse().apply(&c.camera_point) - c.object_point).norm())
        .fold(0.0, f64::max);
    assert!(err < 0.15, "max object-coordinate disagreement {err}");
    let bad = RgbdFrame::new(render.color.clone(), DepthImage::filled(112, 112, 0.0), k).unwrap();
    let e = lift(
        &matches.matches,
        &t,
        &bad,
        &mask,
        &r,
        &render,
        &LiftConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(e, CorrespondError::NoValidDepth(_)), "{e}");
    assert!(e.to_string().contains("depth scale"));
}
