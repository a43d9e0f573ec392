//! `IcpConfig::beyond_frame_hidden`: a bowl cut near its middle by the
//! image border. Its posed vertices beyond the border have nothing to pair
//! with; pulled back into the image they shrink an upright fit (about the
//! up axis) towards the visible part. Left out, the fit keeps more of the
//! bowl's size, from the true size and from half of it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Unit, Vector3};
use universal6d_core::{Category, Sim3};
use universal6d_refine::{IcpConfig, RefineTarget, icp_fit};

/// The bowl seen from 50° above, its centre 0.36 m right of the axis at
/// 0.7 m: the REAL275 frame's right border (0.38 m there) cuts it near the
/// middle. A table lies behind it wherever nothing was rendered inside the
/// frame.
fn cut_bowl() -> (universal6d_core::Mesh, Sim3, RefineTarget) {
    let (mesh, gt, mut target) = common::own_depth(
        &Category::Bowl,
        2,
        Rotation3::from_euler_angles(2.3, 0.0, 0.0),
        Vector3::new(0.36, 0.0, 0.7),
        Clone::clone,
    );
    for (d, beyond) in target.depth.iter_mut().zip(&target.beyond_frame) {
        if *d <= 0.0 && !beyond {
            *d = 1.0;
        }
    }
    (mesh, gt, target)
}

/// Scale (over the truth) and centre error (cm) of the upright fit from
/// the true pose at `start` times the size, 1 cm off; beyond-frame
/// vertices pulled in, then left out.
fn fits(start: f64) -> [(f64, f64); 2] {
    let (mesh, gt, target) = cut_bowl();
    assert!(
        target.beyond_frame.iter().filter(|b| **b).count() > 500,
        "the crop must reach well past the border"
    );
    let from = Sim3 {
        translation: gt.translation + Vector3::new(-0.01, 0.0, 0.0),
        scale: gt.scale * start,
        ..gt
    };
    let mut cfg = IcpConfig::classical(8, true);
    cfg.hidden_tolerance_m = Some(0.02);
    cfg.fixed_axis = Some(Unit::new_normalize(gt.rotation * Vector3::y()));
    [false, true].map(|beyond| {
        cfg.beyond_frame_hidden = beyond;
        let fit = icp_fit(&mesh, &from, &target, &cfg).unwrap();
        (
            fit.scale / gt.scale,
            (fit.translation - gt.translation).norm() * 100.0,
        )
    })
}

#[test]
fn a_bowl_cut_by_the_border_keeps_its_size_when_the_border_may_hide_it() {
    // Measured when written: from the true size 0.876 (1.08 cm) pulled in,
    // 0.930 (0.63 cm) left out.
    let [(pulled, _), (kept, cm)] = fits(1.0);
    assert!(pulled < 0.9, "pulled in: scale {pulled}");
    assert!(kept > 0.9 && kept < 1.05, "left out: scale {kept}");
    assert!(cm < 1.0, "left out: {cm} cm");
}

#[test]
fn from_half_its_size_the_fit_grows_further_when_the_border_may_hide_it() {
    // Measured when written: 0.639 (2.21 cm) pulled in, 0.734 (1.55 cm)
    // left out.
    let [(pulled, far), (kept, cm)] = fits(0.5);
    assert!(kept > pulled + 0.05, "left out {kept} against {pulled}");
    assert!(cm < far, "left out {cm} cm against {far} cm");
}
