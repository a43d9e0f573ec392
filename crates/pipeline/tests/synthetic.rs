//! The estimator on a generated scene: determinism, `estimate_many` equal
//! to the sequential result, hypotheses, and builder errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;

use universal6d_core::Mask;
use universal6d_features2d::DenseDescriptor;
use universal6d_pipeline::{
    Estimator, EstimatorConfig, HypothesisConfig, HypothesisSource, PipelineError,
};
use universal6d_synth::{SceneConfig, generate};

mod common;

fn estimator(hypotheses: HypothesisConfig) -> Estimator {
    Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config({
            let mut c = EstimatorConfig::default();
            c.hypotheses = hypotheses;
            c
        })
        .build()
        .unwrap()
}

#[test]
fn deterministic_and_parallel_equals_sequential() {
    let scene = generate(11, &SceneConfig::default()).unwrap();
    assert!(scene.objects.len() >= 2);
    let est = estimator(HypothesisConfig::default());
    let refs: Vec<_> = scene
        .objects
        .iter()
        .map(|o| common::procedural(&est, &o.category))
        .collect();
    let jobs: Vec<(&Mask, _)> = scene
        .objects
        .iter()
        .map(|o| &o.mask)
        .zip(refs.iter())
        .collect();
    let sequential: Vec<_> = jobs
        .iter()
        .map(|(m, r)| est.estimate(&scene.frame, m, r).unwrap())
        .collect();
    let again = est.estimate(&scene.frame, jobs[0].0, jobs[0].1).unwrap();
    assert_eq!(again.pose, sequential[0].pose);
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let parallel = pool.install(|| est.estimate_many(&scene.frame, &jobs));
        for (p, s) in parallel.iter().zip(&sequential) {
            let p = p.as_ref().unwrap();
            assert_eq!(p.pose, s.pose, "{threads} threads");
            assert_eq!(p.confidence, s.confidence);
            assert_eq!(p.hypotheses, s.hypotheses);
        }
    }
    for (o, p) in scene.objects.iter().zip(&sequential) {
        // Hypotheses: every view with a pose, then for each turned view
        // (the most confident, and the best scoring when another) 7 spins
        // for objects that are not rotationally symmetric, 2 flips and,
        // on a supporting plane, the upright pose with its 7 spins; the
        // chosen one has the best score.
        let count =
            |f: fn(&HypothesisSource) -> bool| p.hypotheses.iter().filter(|h| f(&h.source)).count();
        let bases = count(|s| matches!(s, HypothesisSource::Flip { axis: 'x', .. }));
        assert!(bases == 1 || bases == 2, "{bases}");
        let spins = count(|s| matches!(s, HypothesisSource::Spin { .. }));
        let symmetric = matches!(o.category.name(), "bottle" | "bowl" | "can");
        assert_eq!(
            spins,
            if symmetric { 0 } else { 7 * bases },
            "{}",
            o.category
        );
        assert_eq!(
            count(|s| matches!(s, HypothesisSource::Flip { .. })),
            2 * bases
        );
        let upright = count(|s| matches!(s, HypothesisSource::Upright { .. }));
        assert_eq!(
            upright,
            if p.support_plane {
                bases * if symmetric { 1 } else { 8 }
            } else {
                0
            }
        );
        let best = p
            .hypotheses
            .iter()
            .map(|h| h.compare.unwrap().score())
            .fold(f64::MIN, f64::max);
        assert_eq!(p.hypotheses[p.chosen].compare.unwrap().score(), best);
        assert_eq!(p.hypotheses[p.chosen].pose, p.pose);
        assert!(p.timings.total_ms >= p.timings.features_ms);
    }
}

#[test]
fn without_hypotheses_the_most_confident_view_wins() {
    let scene = generate(11, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let est = estimator(HypothesisConfig::OFF);
    let r = common::procedural(&est, &o.category);
    let p = est.estimate(&scene.frame, &o.mask, &r).unwrap();
    assert_eq!(p.hypotheses.len(), 1);
    assert!(p.hypotheses[0].compare.is_none());
    let top = p
        .views
        .iter()
        .map(|v| v.confidences[v.kept_iteration])
        .fold(f32::MIN, f32::max);
    assert_eq!(p.confidence, top);
    assert_eq!(p.timings.scoring_ms, 0.0);
}

#[test]
fn builder_and_inputs_fail_clearly() {
    assert!(matches!(
        Estimator::builder().build(),
        Err(PipelineError::NoExtractor)
    ));
    let e = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config({
            let mut c = EstimatorConfig::default();
            c.iterations = 0;
            c
        })
        .build()
        .unwrap_err();
    assert!(e.to_string().contains("iterations"), "{e}");
    let e = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config({
            let mut c = EstimatorConfig::default();
            c.hypotheses.feature_exponent = -1.0;
            c
        })
        .build()
        .unwrap_err();
    assert!(e.to_string().contains("hypotheses.feature_exponent"), "{e}");
    let e = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config({
            let mut c = EstimatorConfig::default();
            c.hypotheses.feature_upper_elevation_deg = Some(90.0);
            c
        })
        .build()
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("hypotheses.feature_upper_elevation_deg"),
        "{e}"
    );
    let e = Estimator::builder()
        .weighted_extractor(Arc::new(DenseDescriptor::default()), f32::NAN)
        .build()
        .unwrap_err();
    assert!(e.to_string().contains("fusion weight"), "{e}");
    let scene = generate(11, &SceneConfig::default()).unwrap();
    let est = estimator(HypothesisConfig::OFF);
    let o = &scene.objects[0];
    let r = common::procedural(&est, &o.category);
    let (w, h) = scene.frame.color().size();
    let empty = Mask::filled(w, h, false);
    assert!(matches!(
        est.estimate(&scene.frame, &empty, &r),
        Err(PipelineError::EmptyMask)
    ));
    let small = Mask::filled(10, 10, true);
    assert!(est.estimate(&scene.frame, &small, &r).is_err());
}

#[test]
fn two_fused_backends_run() {
    let scene = generate(11, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .weighted_extractor(Arc::new(DenseDescriptor::default()), 0.5)
        .build()
        .unwrap();
    assert_eq!(est.feature_name(), "dense-descriptor+dense-descriptor");
    let r = common::procedural(&est, &o.category);
    assert!(est.estimate(&scene.frame, &o.mask, &r).is_ok());
}

#[test]
fn refinement_stage_runs_deterministically_with_every_feature_source() {
    use universal6d_features3d::Fpfh;
    use universal6d_pipeline::{AlignSource, RefinementSetup};
    let scene = generate(11, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .refinement(RefinementSetup::default())
        .build()
        .unwrap();
    let r = common::procedural(&est, &o.category);
    let a = est.estimate(&scene.frame, &o.mask, &r).unwrap();
    let b = est.estimate(&scene.frame, &o.mask, &r).unwrap();
    assert_eq!(a.pose, b.pose);
    assert_eq!(a.extents, b.extents);
    let d = a.refinement.as_ref().unwrap();
    assert!(d.steps >= 1 && d.steps <= 80);
    assert!(
        d.losses.last().unwrap() < d.losses.first().unwrap(),
        "{:?}",
        d.losses
    );
    assert!(a.timings.refine_ms > 0.0);
    // The coarse estimate is what the refinement started from.
    let coarse = est.estimate_coarse(&scene.frame, &o.mask, &r).unwrap();
    assert!(coarse.refinement.is_none());
    assert_eq!(coarse.hypotheses, a.hypotheses);
    for align in [
        AlignSource::None,
        AlignSource::Lifted2d,
        AlignSource::Fpfh(Fpfh::default()),
    ] {
        let setup = {
            let mut c = RefinementSetup::default();
            c.align = align;
            c
        };
        let x = est
            .refine(&scene.frame, &o.mask, &r, &coarse, &setup)
            .unwrap();
        assert!(x.refinement.is_some());
    }
    // Invalid refinement settings are a build error.
    let mut bad = RefinementSetup::default();
    bad.config.lr_rotation = f64::NAN;
    let e = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .refinement(bad)
        .build()
        .unwrap_err();
    assert!(e.to_string().contains("lr_rotation"), "{e}");
}
