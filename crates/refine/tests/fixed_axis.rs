//! `IcpConfig::fixed_axis`: a fit that may only turn about one axis keeps
//! a pose's up axis on it, and still finds the azimuth, position and size.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use nalgebra::{Rotation3, Unit, Vector3};
use universal6d_core::{Category, Sim3};
use universal6d_refine::{IcpConfig, icp_fit};

#[test]
fn a_fit_about_the_up_axis_stays_upright_and_closes_the_azimuth() {
    for (i, category) in common::CATEGORIES.into_iter().enumerate() {
        // Seen from above at 40-60°: the object's up axis is the plane's
        // normal, which points up and towards the camera.
        let (mesh, gt, target) = common::own_depth(
            &category,
            4,
            Rotation3::from_euler_angles(2.3 + 0.1 * i as f64, 0.0, 0.0)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.8 * i as f64),
            Vector3::new(0.02, -0.01, 0.7),
            Clone::clone,
        );
        let up = Unit::new_normalize(gt.rotation * Vector3::y());
        // 12° off in azimuth, 1 cm off and 10 % small.
        let start = Sim3 {
            rotation: Rotation3::from_axis_angle(&up, 12f64.to_radians()) * gt.rotation,
            translation: gt.translation + Vector3::new(0.01, 0.0, 0.0),
            scale: gt.scale * 0.9,
        };
        let mut cfg = IcpConfig::default();
        cfg.iterations = 8;
        cfg.two_sided = true;
        cfg.fixed_axis = Some(up);
        let fit = icp_fit(&mesh, &start, &target, &cfg).unwrap();
        cfg.fixed_axis = None;
        let free = icp_fit(&mesh, &start, &target, &cfg).unwrap();
        let tilt = (fit.rotation * Vector3::y()).angle(&up).to_degrees();
        let deg = gt.rotation_angle_deg(&fit);
        let cm = (fit.translation - gt.translation).norm() * 100.0;
        eprintln!(
            "{category}: tilt {tilt:.2e} deg, {deg:.2} deg, {cm:.2} cm, scale {:.3}; free fit: tilt {:.2} deg, {:.2} deg",
            fit.scale / gt.scale,
            (free.rotation * Vector3::y()).angle(&up).to_degrees(),
            gt.rotation_angle_deg(&free)
        );
        // Upright to rounding, inside the 2 cm bin (measured when written:
        // 0.41 / 0.79 / 1.60 cm for camera / mug / laptop).
        assert!(tilt < 1e-6, "{category}: tilted by {tilt} deg");
        assert!(cm < 2.0, "{category}: {cm} cm");
        // The camera's and the laptop's boxes fix the azimuth: closed to a
        // third or better, and nearer than the free fit, which also tilts
        // (measured: 3.3° and 1.9° constrained, 4.7° and 9.5° free). A mug's body is a surface of revolution and its
        // handle has few of the 300 target points: neither fit finds its
        // azimuth (measured when written: 20.2° constrained, 20.9° free,
        // from 12°), which is why the coarse stage scores spins instead.
        if category != Category::Mug {
            assert!(deg < 4.0, "{category}: {deg} deg");
            assert!(deg < gt.rotation_angle_deg(&free), "{category}");
        }
    }
}
