//! `RefineTarget::upright_axis`: the Adam refinement and the scaled ICP
//! turn a pose that stands upright only about the plane's normal, and
//! still refine its azimuth and position.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Unit, Vector3};
use universal6d_core::{Category, Sim3};
use universal6d_refine::{PoseRefiner, RefineConfig, Refiner, ScaledIcp};
use universal6d_synth::reference_instance;

/// Tilt (degrees between the posed up axis and the normal), rotation error
/// and centre error (cm) of each refiner, free and upright, from an
/// upright start 8° off in azimuth and 1 cm off; the reference is another
/// instance of the category than the observed one, whose mask is cut on
/// one side by `cut`.
fn refined(category: &Category, cut: f64) -> Vec<(f64, f64, f64)> {
    let (_, gt, mut target) = common::own_depth(
        category,
        4,
        Rotation3::from_euler_angles(2.2, 0.0, 0.0)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.6),
        Vector3::new(0.02, -0.01, 0.7),
        |m| common::cut_left(m, cut),
    );
    let mesh = reference_instance(category, 9).unwrap();
    let up = Unit::new_normalize(gt.rotation * Vector3::y());
    let start = Sim3 {
        rotation: Rotation3::from_axis_angle(&up, 8f64.to_radians()) * gt.rotation,
        translation: gt.translation + Vector3::new(0.01, 0.0, 0.0),
        ..gt
    };
    let refiners: [Box<dyn PoseRefiner>; 2] = [
        Box::new(Refiner::new(RefineConfig::default()).unwrap()),
        Box::new(ScaledIcp::default()),
    ];
    let mut out = Vec::new();
    for r in &refiners {
        for axis in [None, Some(up)] {
            target.upright_axis = axis;
            let p = r.refine_pose(&mesh, &start, &target, None).unwrap().pose;
            let tilt = (p.rotation * Vector3::y()).angle(&up).to_degrees();
            let deg = gt.rotation_angle_deg(&p);
            let cm = (p.translation - gt.translation).norm() * 100.0;
            eprintln!(
                "{category} cut {cut} {} upright {}: tilt {tilt:.2e}, {deg:.2} deg, {cm:.2} cm",
                r.name(),
                axis.is_some()
            );
            out.push((tilt, deg, cm));
        }
    }
    out
}

#[test]
fn an_upright_pose_is_refined_about_the_normal_only() {
    // Measured when written (tilt, rotation error from the truth):
    // camera: adam free 12.0° tilt, 13.2°; adam upright 0°, 7.4°;
    //         icp free 6.3°, 12.3°; icp upright 0°, 13.3°.
    // laptop: adam free 4.8°, 8.2°; adam upright 0°, 3.5°;
    //         icp free 4.7°, 10.2°; icp upright 0°, 11.4°.
    for category in [Category::Camera, Category::Laptop] {
        let fits = refined(&category, 0.35);
        let [adam_free, adam_up, _, icp_up] = [fits[0], fits[1], fits[2], fits[3]];
        // Upright to rounding, with either refiner.
        assert!(
            adam_up.0 < 1e-6,
            "{category}: adam tilted by {}°",
            adam_up.0
        );
        assert!(icp_up.0 < 1e-6, "{category}: icp tilted by {}°", icp_up.0);
        // The failure the axis prevents: the free refinement of another
        // instance under a cut mask tilts the upright start.
        assert!(adam_free.0 > 3.0, "{category}: free tilt {}°", adam_free.0);
        // Kept upright, the refinement ends nearer the truth.
        assert!(
            adam_up.1 < adam_free.1,
            "{category}: upright {}° against free {}°",
            adam_up.1,
            adam_free.1
        );
        assert!(adam_up.2 < 2.5, "{category}: {} cm", adam_up.2);
    }
}

#[test]
fn the_laptop_kept_upright_is_still_turned_towards_its_azimuth() {
    // 8° off in azimuth at the start; measured when written: 3.5°.
    let adam_up = refined(&Category::Laptop, 0.35)[1];
    assert!(adam_up.1 < 5.0, "{}°", adam_up.1);
}
