//! The coarse estimator on the NOCS real_train sample (5 objects, GT from
//! the coord map, Wild6D templates as references), with a trivial baseline
//! first: the table of the pipeline issue.
//!
//! `cargo run --release -p universal6d-tests --features onnx --bin nocs_sample_eval`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement binary

use std::sync::Arc;

use universal6d_eval::{AccuracyTable, IouMode, ObjectPose, ObjectResult};
use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_pipeline::{Estimator, EstimatorConfig};
use universal6d_tests::nocs::{sample_frame, wild6d_template};

fn main() {
    let Some(data) = universal6d_tests::data_dir() else {
        return;
    };
    let gt = sample_frame(&data).unwrap();
    let mut backends: Vec<(String, Arc<dyn FeatureExtractor>)> = vec![(
        "DenseDescriptor".into(),
        Arc::new(DenseDescriptor::default()),
    )];
    if let Some(d) = universal6d_tests::dinov2(9, 224) {
        backends.push(("DINOv2 b9@224".into(), Arc::from(d)));
    }
    for (name, ex) in backends {
        for iterations in [1, 2] {
            let est = Estimator::new(ex.clone())
                .with_config(EstimatorConfig {
                    iterations,
                    ..EstimatorConfig::default()
                })
                .unwrap();
            let mut results = Vec::new();
            println!("{name}, {iterations} iteration(s):");
            for o in &gt.objects {
                let mesh = wild6d_template(&data, &o.category).unwrap();
                let gt_obj = o.gt.clone();
                let reference = est.reference(mesh, o.category.clone()).unwrap();
                match est.estimate(&gt.frame, &o.mask, &reference) {
                    Ok(p) => {
                        let r = ObjectResult::new(
                            &gt_obj,
                            &ObjectPose::new(o.category.clone(), p.pose, p.extents),
                            IouMode::Corrected,
                        );
                        println!(
                            "  {:<7} rot {:>6.1} deg  trans {:>5.1} cm  IoU {:.2}  scale {:.3} (gt {:.3})  conf {:.3}  view {}  features {:.0} ms  other {:.0} ms",
                            o.category,
                            r.rot_deg,
                            r.trans_cm,
                            r.iou,
                            p.pose.scale,
                            o.gt.pose.scale,
                            p.confidence,
                            p.view,
                            p.timings.features_ms,
                            p.timings.other_ms()
                        );
                        results.push(r);
                    }
                    Err(e) => println!("  {:<7} failed: {e}", o.category),
                }
            }
            print!(
                "{}",
                AccuracyTable::new(&results, IouMode::Corrected)
                    .to_markdown(&format!("{name}, {iterations} it."))
            );
        }
    }
}
