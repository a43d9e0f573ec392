//! The coarse estimator on the five objects of the real NOCS sample, with
//! the Wild6D templates as references (the table: `universal6d eval nocs
//! --root ../shared/data/nocs --split real_train --reference-dir
//! ../shared/data/reference/wild6d`). Floors are set below the measured values.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use std::sync::Arc;

use universal6d_eval::{IouMode, ObjectPose, ObjectResult};
use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_pipeline::Estimator;
use universal6d_tests::nocs::{sample_frame, wild6d_template};
use universal6d_tests::require_data;

fn run(ex: Arc<dyn FeatureExtractor>) -> Vec<ObjectResult> {
    let data = universal6d_tests::data_root();
    let gt = sample_frame(&data).unwrap();
    let est = Estimator::new(ex);
    gt.objects
        .iter()
        .map(|o| {
            let gt_obj = o.gt.clone();
            let reference = est
                .reference(
                    wild6d_template(&data, &o.category).unwrap(),
                    o.category.clone(),
                )
                .unwrap();
            let p = est.estimate(&gt.frame, &o.mask, &reference).unwrap();
            let r = ObjectResult::new(
                &gt_obj,
                &ObjectPose::new(o.category.clone(), p.pose, p.extents),
                IouMode::Corrected,
            );
            eprintln!(
                "{}: rot {:.1} deg, trans {:.1} cm, IoU {:.2}",
                o.category, r.rot_deg, r.trans_cm, r.iou
            );
            r
        })
        .collect()
}

#[test]
fn coarse_stage_with_the_dense_descriptor() {
    let _ = require_data!();
    let r = run(Arc::new(DenseDescriptor::default()));
    assert_eq!(r.len(), 5);
    // Measured: translation errors 0.3-5.0 cm, IoU > 0.25 for 4 of 5.
    assert!(r.iter().all(|x| x.trans_cm < 8.0), "{r:?}");
    assert!(r.iter().filter(|x| x.iou > 0.25).count() >= 3, "{r:?}");
}

#[test]
fn coarse_stage_with_dinov2() {
    let _ = require_data!();
    let Some(d) = universal6d_tests::dinov2(9, 224) else {
        return;
    };
    let r = run(Arc::from(d));
    // Measured: every IoU > 0.45, translation <= 2.6 cm, rotation 0.4-21 deg.
    assert!(r.iter().all(|x| x.iou > 0.25 && x.trans_cm < 5.0), "{r:?}");
    let mean_rot = r.iter().map(|x| x.rot_deg).sum::<f64>() / r.len() as f64;
    assert!(mean_rot < 20.0, "mean rotation error {mean_rot}");
}

#[test]
fn the_real_bottle_refitted_upright_is_not_tilted_again() {
    // The bottle's hypotheses stood upright win after their upright refit
    // (about the table's normal, at the target's size). The winner's size
    // refit used to fit it again freely, which tilted it by 8.0° and won by
    // a few percent of score; a winner of the upright refit is kept as it
    // is (measured when written, classical descriptor: 0.3°, 0.9 cm).
    let _ = require_data!();
    let data = universal6d_tests::data_root();
    let gt = sample_frame(&data).unwrap();
    let est = Estimator::new(Arc::new(DenseDescriptor::default()));
    let o = gt
        .objects
        .iter()
        .find(|o| o.category.name() == "bottle")
        .unwrap();
    let reference = est
        .reference(
            wild6d_template(&data, &o.category).unwrap(),
            o.category.clone(),
        )
        .unwrap();
    let e = est.estimate_coarse(&gt.frame, &o.mask, &reference).unwrap();
    let r = ObjectResult::new(
        &o.gt,
        &ObjectPose::new(o.category.clone(), e.pose, e.extents),
        IouMode::Corrected,
    );
    eprintln!(
        "bottle: rot {:.2} deg, trans {:.2} cm",
        r.rot_deg, r.trans_cm
    );
    assert!(r.rot_deg < 2.0, "tilted {:.2} deg", r.rot_deg);
    assert!(r.trans_cm < 2.0, "{:.2} cm", r.trans_cm);
}
