//! Property tests of Umeyama and RANSAC (proptest), as users asked for.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::Sim3;
use universal6d_registration::*;

fn arb_rotation() -> impl Strategy<Value = Rotation3<f64>> {
    // Any axis; angles over the whole range, with extra weight near 180 deg
    // where naive axis-angle and quaternion code breaks.
    let angle = prop_oneof![
        0.0..std::f64::consts::PI,
        (std::f64::consts::PI - 1e-4)..=std::f64::consts::PI
    ];
    (prop::array::uniform3(-1.0..1.0f64), angle).prop_filter_map("axis", |(a, t)| {
        Unit::try_new(Vector3::from(a), 1e-3).map(|axis| Rotation3::from_axis_angle(&axis, t))
    })
}

fn arb_sim3() -> impl Strategy<Value = Sim3> {
    (
        arb_rotation(),
        prop::array::uniform3(-3.0..3.0f64),
        0.05..5.0f64,
    )
        .prop_map(|(r, t, s)| Sim3::new(r, Vector3::from(t), s).unwrap())
}

/// Points whose covariance is well conditioned (smallest eigenvalue at least
/// 1e-3 of the largest), so the problem is not degenerate.
fn arb_points(min: usize, max: usize) -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(
        prop::array::uniform3(-1.0..1.0f64).prop_map(Point3::from),
        min..max,
    )
    .prop_filter("well conditioned", |pts| {
        let n = pts.len() as f64;
        let mu: Vector3<f64> = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
        let c: Matrix3<f64> = pts
            .iter()
            .map(|p| (p.coords - mu) * (p.coords - mu).transpose())
            .sum::<Matrix3<f64>>()
            / n;
        let e = c.symmetric_eigenvalues();
        // Planar is fine for a similarity, collinear is not.
        let mut v = [e[0], e[1], e[2]];
        v.sort_by(f64::total_cmp);
        v[1] > 1e-3 * v[2]
    })
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    synthetic::gaussian(rng)
}

fn sim_err(a: &Sim3, b: &Sim3) -> (f64, f64, f64) {
    (
        a.rotation_angle_rad(b),
        (a.translation - b.translation).norm(),
        (a.scale / b.scale - 1.0).abs(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn exact_recovery(t in arb_sim3(), src in arb_points(3, 60)) {
        let dst: Vec<_> = src.iter().map(|p| t.apply(p)).collect();
        let est = umeyama(&src, &dst, None).unwrap();
        let (r, tr, s) = sim_err(&est, &t);
        prop_assert!(r < 1e-9 && tr < 1e-9 && s < 1e-9, "rot {r:e} trans {tr:e} scale {s:e}");
        prop_assert!((est.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn exact_recovery_weighted_and_rigid(r in arb_rotation(), t in prop::array::uniform3(-3.0..3.0f64),
                                          src in arb_points(4, 40), wseed in any::<u64>()) {
        let truth = Sim3::rigid(r, Vector3::from(t));
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(wseed);
        let w: Vec<f64> = src.iter().map(|_| rng.random_range(0.1..1.0)).collect();
        let est = Umeyama::rigid().fit(&src, &dst, Some(&w)).unwrap();
        prop_assert_eq!(est.scale, 1.0);
        let (re, te, _) = sim_err(&est, &truth);
        prop_assert!(re < 1e-9 && te < 1e-9);
    }

    #[test]
    fn noise_error_scales_with_noise(t in arb_sim3(), src in arb_points(100, 101),
                                     sigma_rel in 1e-5..1e-2f64, seed in any::<u64>()) {
        // Noise of standard deviation sigma = sigma_rel * s (target units) on
        // 100 points spread over about a unit cube: the LS estimate's errors
        // are O(sigma / sqrt(n)); the bound below has a generous constant but
        // still scales linearly with sigma.
        let sigma = sigma_rel * t.scale;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dst: Vec<_> = src
            .iter()
            .map(|p| t.apply(p) + Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * sigma)
            .collect();
        let est = umeyama(&src, &dst, None).unwrap();
        let (r, tr, s) = sim_err(&est, &t);
        prop_assert!(r < 10.0 * sigma_rel, "rot {r:e} vs sigma_rel {sigma_rel:e}");
        prop_assert!(s < 10.0 * sigma_rel, "scale {s:e}");
        // Translation also absorbs the rotation error times the centroid lever arm.
        let lever = 1.0 + t.translation.norm();
        prop_assert!(tr < 10.0 * sigma * lever, "trans {tr:e} vs sigma {sigma:e}");
    }

    #[test]
    fn reflection_is_never_returned(r in arb_rotation(), src in arb_points(4, 40), axis in 0usize..3) {
        // dst is a mirror image of src: the naive U Vᵀ is a reflection.
        let mut m = Matrix3::identity();
        m[(axis, axis)] = -1.0;
        let dst: Vec<_> = src.iter().map(|p| Point3::from(r * (m * p.coords))).collect();
        let est = umeyama(&src, &dst, None).unwrap();
        prop_assert!((est.rotation.matrix().determinant() - 1.0).abs() < 1e-9);
        prop_assert!(est.scale.is_finite() && est.scale > 0.0);
        // And it is the best *rotation*: no worse than the true rotation part.
        let cost = |t: &Sim3| src.iter().zip(&dst).map(|(p, q)| (t.apply(p) - q).norm_squared()).sum::<f64>();
        let rigid = Umeyama::rigid().fit(&src, &dst, None).unwrap();
        prop_assert!(cost(&est) <= cost(&rigid) + 1e-9);
    }

    #[test]
    fn equivariance(t in arb_sim3(), g in arb_sim3(), h in arb_sim3(), src in arb_points(10, 40), seed in any::<u64>()) {
        // Noisy data, so the estimate is not just the truth.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dst: Vec<_> = src.iter().map(|p| t.apply(p) + Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * 0.01 * t.scale).collect();
        let base = umeyama(&src, &dst, None).unwrap();
        // Source moved by g: the estimate becomes base ∘ g⁻¹.
        let src_g: Vec<_> = src.iter().map(|p| g.apply(p)).collect();
        let est_g = umeyama(&src_g, &dst, None).unwrap();
        let expect_g = base.compose(&g.inverse());
        let (r1, t1, s1) = sim_err(&est_g, &expect_g);
        prop_assert!(r1 < 1e-8 && s1 < 1e-8 && t1 < 1e-7 * (1.0 + expect_g.translation.norm()), "{r1:e} {t1:e} {s1:e}");
        // Target moved by h: the estimate becomes h ∘ base.
        let dst_h: Vec<_> = dst.iter().map(|p| h.apply(p)).collect();
        let est_h = umeyama(&src, &dst_h, None).unwrap();
        let expect_h = h.compose(&base);
        let (r2, t2, s2) = sim_err(&est_h, &expect_h);
        prop_assert!(r2 < 1e-8 && s2 < 1e-8 && t2 < 1e-7 * (1.0 + expect_h.translation.norm()), "{r2:e} {t2:e} {s2:e}");
    }

    #[test]
    fn degenerate_configurations_are_errors(a in prop::array::uniform3(-1.0..1.0f64),
                                            d in prop::array::uniform3(-1.0..1.0f64),
                                            ks in prop::collection::vec(-2.0..2.0f64, 3..20),
                                            t in arb_sim3()) {
        let a = Vector3::from(a);
        let dir = Vector3::from(d);
        prop_assume!(dir.norm() > 0.1);
        let line: Vec<_> = ks.iter().map(|k| Point3::from(a + dir * *k)).collect();
        prop_assume!(ks.iter().any(|k| (k - ks[0]).abs() > 0.1));
        let dst: Vec<_> = line.iter().map(|p| t.apply(p)).collect();
        prop_assert_eq!(umeyama(&line, &dst, None).unwrap_err(), RegistrationError::Degenerate(Degeneracy::CollinearPoints));
        let same = vec![Point3::from(a); ks.len()];
        let dst2: Vec<_> = same.iter().map(|p| t.apply(p)).collect();
        prop_assert_eq!(umeyama(&same, &dst2, None).unwrap_err(), RegistrationError::Degenerate(Degeneracy::CoincidentPoints));
        // RANSAC over degenerate data: no panic, no model.
        let corr: Vec<_> = line.iter().zip(&dst).map(|(s, d)| Correspondence::new(*s, *d, 1.0)).collect();
        let r = ransac_similarity(&corr, &{
            let mut c = RansacConfig::default();
            c.max_iters = 50;
            c
        }).unwrap();
        prop_assert!(r.model.is_none());
        prop_assert_eq!(r.iterations, 50);
    }

    #[test]
    fn anisotropic_exact_recovery(r in arb_rotation(), t in prop::array::uniform3(-3.0..3.0f64),
                                  s in prop::array::uniform3(0.2..3.0f64), src in arb_points(8, 60)) {
        let truth = AnisotropicSim3 { rotation: r, translation: Vector3::from(t), scale: Vector3::from(s) };
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let est = umeyama_anisotropic(&src, &dst, None, 500).unwrap();
        let err = src.iter().zip(&dst).map(|(p, q)| (est.apply(p) - q).norm()).fold(0.0, f64::max);
        prop_assert!(err < 1e-6, "max residual {err:e}, est {:?} truth {:?}", est.scale, truth.scale);
    }
}

#[test]
fn too_few_and_mismatched_inputs() {
    let p = vec![Point3::origin(); 2];
    assert_eq!(
        umeyama(&p, &p, None).unwrap_err(),
        RegistrationError::TooFewPoints { needed: 3, got: 2 }
    );
    let q = vec![Point3::origin(); 3];
    assert!(matches!(
        umeyama(&p, &q, None),
        Err(RegistrationError::LengthMismatch { .. })
    ));
    let pts = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
    ];
    assert!(matches!(
        umeyama(&pts, &pts, Some(&[1.0, -1.0, 1.0])),
        Err(RegistrationError::InvalidWeights(_))
    ));
    assert!(matches!(
        umeyama(&pts, &pts, Some(&[0.0; 3])),
        Err(RegistrationError::InvalidWeights(_))
    ));
    let mut bad = pts.clone();
    bad[1].y = f64::NAN;
    assert_eq!(
        umeyama(&bad, &pts, None).unwrap_err(),
        RegistrationError::NonFinite {
            which: "src",
            index: 1
        }
    );
}

fn scenario(seed: u64, n: usize, outlier_ratio: f64) -> (Sim3, Vec<Correspondence>) {
    // Inliers carry noise of 0.1 % of the target extent.
    let s = synthetic::scenario(seed, n, outlier_ratio, 0.001);
    (s.truth, s.correspondences)
}

#[test]
fn robust_to_80_percent_outliers() {
    let config = {
        let mut c = RansacConfig::default();
        c.threshold = Threshold::Relative(0.01);
        c
    };
    let seeds = 200;
    let mut ok = 0;
    for seed in 0..seeds {
        let (truth, corr) = scenario(seed, 200, 0.8);
        let extent = {
            let pts: Vec<_> = corr.iter().skip(160).map(|c| c.dst).collect();
            universal6d_core::Aabb::from_points(&pts)
                .unwrap()
                .diagonal()
        };
        let mut seeded = config;
        seeded.seed = seed;
        let r = ransac_similarity(&corr, &seeded).unwrap();
        if let Some(m) = r.model {
            let rot_deg = m.rotation_angle_deg(&truth);
            let trans = (m.translation - truth.translation).norm();
            if rot_deg < 1.0 && trans < 0.01 * extent {
                ok += 1;
            }
        }
    }
    eprintln!("80 % outliers: recovered {ok} of {seeds} seeds");
    assert!(ok * 100 >= seeds * 99, "recovered {ok} of {seeds}");
}

#[test]
fn deterministic_given_seed_on_any_thread() {
    let (_, corr) = scenario(42, 300, 0.5);
    let config = {
        let mut c = RansacConfig::default();
        c.seed = 9;
        c.confidence = 1.0;
        c
    };
    let a = ransac_similarity(&corr, &config).unwrap();
    let b = ransac_similarity(&corr, &config).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.iterations, 1000);
    let from_threads: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|_| s.spawn(|| ransac_similarity(&corr, &config).unwrap()))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(from_threads.iter().all(|r| *r == a));
    // Another seed draws other samples, yet local optimisation and the
    // final refit converge to the same inlier set.
    let mut reseeded = config;
    reseeded.seed = 10;
    let other = ransac_similarity(&corr, &reseeded).unwrap();
    assert_eq!(other.inliers, a.inliers);
}

#[test]
fn final_refit_uses_weights() {
    // Two clusters of inliers consistent with slightly different transforms:
    // heavier weights pull the refit towards their transform.
    let (truth, mut corr) = scenario(3, 100, 0.0);
    let shifted = Sim3 {
        translation: truth.translation + Vector3::new(0.0005, 0.0, 0.0),
        ..truth
    };
    for c in corr.iter_mut().take(50) {
        c.dst = shifted.apply(&c.src);
        c.weight = 10.0;
    }
    let r = ransac_similarity(&corr, &{
        let mut c = RansacConfig::default();
        c.threshold = Threshold::Relative(0.05);
        c
    })
    .unwrap();
    let m = r.model.unwrap();
    let d_heavy = (m.translation - shifted.translation).norm();
    let d_light = (m.translation - truth.translation).norm();
    assert!(d_heavy < d_light, "heavy {d_heavy:e} light {d_light:e}");
    assert_eq!(r.inliers.len(), 100);
}

#[test]
fn packed_scoring_matches_exact_scoring() {
    for seed in 0..20 {
        let (_, corr) = scenario(seed, 300, 0.5);
        let config = {
            let mut c = RansacConfig::default();
            c.seed = seed;
            c.threshold = Threshold::Relative(0.01);
            c
        };
        let fast = ransac_similarity(&corr, &config).unwrap();
        let exact = ransac(
            &SimilarityEstimator::new(Umeyama::similarity()),
            &Msac,
            &mut UniformSampler::new(seed),
            &corr,
            &config,
        )
        .unwrap();
        assert_eq!(fast.inliers, exact.inliers, "seed {seed}");
        let (a, b) = (fast.model.unwrap(), exact.model.unwrap());
        assert!(a.rotation_angle_deg(&b) < 1e-6 && (a.translation - b.translation).norm() < 1e-9);
        // A packed estimator used on other data falls back to exact scoring.
        let other: Vec<_> = corr.iter().rev().copied().collect();
        let stale = SimilarityEstimator::packed(Umeyama::similarity(), &corr);
        let r = ransac(
            &stale,
            &Msac,
            &mut UniformSampler::new(seed),
            &other,
            &config,
        )
        .unwrap();
        let e = ransac(
            &SimilarityEstimator::default(),
            &Msac,
            &mut UniformSampler::new(seed),
            &other,
            &config,
        )
        .unwrap();
        assert_eq!(r, e);
    }
}
