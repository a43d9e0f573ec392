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
