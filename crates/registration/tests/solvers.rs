//! One property suite that every [`Solver`] runs: exact recovery,
//! equivariance, no reflections, degeneracy errors, determinism, and an
//! outlier-robustness floor (50 % outliers).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;

use nalgebra::{Point3, Rotation3, Unit, Vector3};
use proptest::prelude::*;
use universal6d_core::Sim3;
use universal6d_registration::synthetic::scenario;
use universal6d_registration::{
    Correspondence, Degeneracy, Gnc, RansacConfig, RansacUmeyama, RegistrationError, Solver,
};

fn arb_sim3() -> impl Strategy<Value = Sim3> {
    (
        prop::array::uniform3(-1.0..1.0f64),
        0.0..std::f64::consts::PI,
        prop::array::uniform3(-2.0..2.0f64),
        0.05..4.0f64,
    )
        .prop_filter_map("axis", |(a, angle, t, s)| {
            let axis = Unit::try_new(Vector3::from(a), 1e-3)?;
            Sim3::new(
                Rotation3::from_axis_angle(&axis, angle),
                Vector3::from(t),
                s,
            )
            .ok()
        })
}

/// Source points spread over a box (never near-collinear: 12 to 60 points
/// on a jittered grid).
fn arb_points() -> impl Strategy<Value = Vec<Point3<f64>>> {
    (12usize..60, any::<u64>()).prop_map(|(n, seed)| {
        let mut rng = seed;
        let mut next = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|i| {
                let g = Point3::new(
                    (i % 3) as f64 - 1.0,
                    ((i / 3) % 3) as f64 - 1.0,
                    (i / 9) as f64 * 0.3 - 0.8,
                );
                g + Vector3::new(next(), next(), next()) * 0.3
            })
            .collect()
    })
}

fn correspond(src: &[Point3<f64>], t: &Sim3) -> Vec<Correspondence> {
    src.iter()
        .map(|p| Correspondence::new(*p, t.apply(p), 1.0))
        .collect()
}

fn close(a: &Sim3, b: &Sim3, tol: f64) -> Result<(), TestCaseError> {
    let rot = a.rotation_angle_deg(b);
    let trans = (a.translation - b.translation).norm() / b.scale.max(1e-9);
    let scale = (a.scale / b.scale - 1.0).abs();
    prop_assert!(
        rot < tol * 1e3 && trans < tol && scale < tol,
        "rot {rot} deg, trans {trans}, scale {scale}"
    );
    Ok(())
}

/// The suite, for one solver constructor.
macro_rules! solver_suite {
    ($name:ident, $make:expr) => {
        mod $name {
            use super::*;

            fn solver() -> Box<dyn Solver> {
                Box::new($make)
            }

            proptest! {
                #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

                #[test]
                fn exact_recovery(t in arb_sim3(), src in arb_points()) {
                    let data = correspond(&src, &t);
                    let s = solver().solve(&data).unwrap();
                    close(&s.model.unwrap(), &t, 1e-6)?;
                    prop_assert_eq!(s.inliers.len(), data.len());
                }

                #[test]
                fn equivariant(t in arb_sim3(), g in arb_sim3(), src in arb_points()) {
                    let data = correspond(&src, &t);
                    let moved: Vec<Correspondence> = data
                        .iter()
                        .map(|c| Correspondence::new(c.src, g.apply(&c.dst), c.weight))
                        .collect();
                    let a = solver().solve(&data).unwrap().model.unwrap();
                    let b = solver().solve(&moved).unwrap().model.unwrap();
                    close(&b, &g.compose(&a), 1e-6)?;
                }

                #[test]
                fn no_reflections(src in arb_points()) {
                    // A mirrored target: the best proper rotation, never det -1.
                    let data: Vec<Correspondence> = src
                        .iter()
                        .map(|p| Correspondence::new(*p, Point3::new(-p.x, p.y, p.z + 3.0), 1.0))
                        .collect();
                    if let Some(m) = solver().solve(&data).unwrap().model {
                        prop_assert!((m.rotation.matrix().determinant() - 1.0).abs() < 1e-9);
                    }
                }

                #[test]
                fn deterministic(seed in 0u64..1000) {
                    let s = scenario(seed, 120, 0.5, 0.002);
                    let a = solver().solve(&s.correspondences).unwrap();
                    let b = std::thread::scope(|scope| {
                        scope.spawn(|| solver().solve(&s.correspondences).unwrap()).join().unwrap()
                    });
                    prop_assert_eq!(a, b);
                }

                #[test]
                fn half_outliers_are_rejected(seed in 0u64..1000) {
                    let s = scenario(seed, 200, 0.5, 0.002);
                    let m = solver().solve(&s.correspondences).unwrap().model.unwrap();
                    prop_assert!(m.rotation_angle_deg(&s.truth) < 2.0, "{} deg", m.rotation_angle_deg(&s.truth));
                    prop_assert!((m.translation - s.truth.translation).norm() < 0.02 * s.extent);
                }
            }

            #[test]
            fn degenerate_inputs_are_typed_errors() {
                let t = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0), 0.5).unwrap();
                let two = correspond(&[Point3::origin(), Point3::new(1.0, 0.0, 0.0)], &t);
                assert_eq!(
                    solver().solve(&two).unwrap_err(),
                    RegistrationError::TooFewPoints { needed: 3, got: 2 }
                );
                let line: Vec<Point3<f64>> = (0..10).map(|i| Point3::new(f64::from(i), 0.0, 0.0)).collect();
                assert_eq!(
                    solver().solve(&correspond(&line, &t)).unwrap_err(),
                    RegistrationError::Degenerate(Degeneracy::CollinearPoints)
                );
                let mut nan = correspond(&[Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)], &t);
                nan[1].dst.y = f64::NAN;
                assert_eq!(
                    solver().solve(&nan).unwrap_err(),
                    RegistrationError::NonFinite { which: "dst", index: 1 }
                );
                nan[1].dst.y = 0.0;
                nan[2].weight = -1.0;
                assert!(matches!(solver().solve(&nan), Err(RegistrationError::InvalidWeights(_))));
            }
        }
    };
}

solver_suite!(ransac, RansacUmeyama::default());
solver_suite!(gnc, Gnc::default());
solver_suite!(
    gnc_warm,
    Gnc::warm_started(Arc::new(RansacUmeyama::new(RansacConfig::default())))
);

#[test]
fn gnc_settings_are_checked() {
    let mut g = Gnc::default();
    g.mu_factor = 1.0;
    let s = scenario(1, 50, 0.0, 0.0);
    assert!(matches!(
        g.solve(&s.correspondences),
        Err(RegistrationError::InvalidConfig {
            field: "mu_factor",
            ..
        })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The rigid RANSAC (known metric size) recovers rigid motions exactly
    /// and never fits a scale, even to a target that was scaled.
    #[test]
    fn rigid_ransac_recovers_rigid_motions_and_keeps_scale_one(t in arb_sim3(), src in arb_points()) {
        let rigid = Sim3::rigid(t.rotation, t.translation);
        let solver = RansacUmeyama::rigid(RansacConfig::default());
        let s = solver.solve(&correspond(&src, &rigid)).unwrap();
        let m = s.model.unwrap();
        close(&m, &rigid, 1e-6)?;
        prop_assert_eq!(m.scale, 1.0);
        let scaled = solver.solve(&correspond(&src, &t)).unwrap();
        if let Some(m) = scaled.model {
            prop_assert_eq!(m.scale, 1.0);
        }
    }
}
