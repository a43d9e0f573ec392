//! Correspondence precision on the NOCS real_train sample (issue 5): for
//! each object, the Wild6D template rendered at the GT pose vs the object's
//! crop of the real image, with each available feature backend.
//!
//! `cargo run --release -p universal6d-tests --bin correspondence_precision`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement binary

use std::time::Instant;

use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_tests::nocs::{
    PrecisionSetup, correspondence_precision, sample_frame, wild6d_template,
};

fn main() {
    let Some(data) = universal6d_tests::data_dir() else {
        return;
    };
    let gt = sample_frame(&data).expect("sample frame");
    let mut backends: Vec<(String, Box<dyn FeatureExtractor>)> = vec![(
        "DenseDescriptor".into(),
        Box::new(DenseDescriptor::default()),
    )];
    for (block, size) in [(9, 224), (8, 224), (10, 224), (11, 224), (9, 336), (9, 448)] {
        if let Some(b) = universal6d_tests::dinov2(block, size) {
            backends.push((format!("DINOv2 block {block} @{size}"), b));
        }
    }
    for (name, ex) in &backends {
        for setup in [PrecisionSetup::default()] {
            let t = Instant::now();
            let mut ratios = Vec::new();
            print!("{name:<28}");
            for obj in &gt.objects {
                let mesh = wild6d_template(&data, &obj.category).unwrap();
                let p =
                    correspondence_precision(&gt.frame, obj, &mesh, ex.as_ref(), &setup).unwrap();
                print!(
                    " {:>6}: {:>5.1}% ({:>2}/{:>2}, med {:.3})",
                    obj.category,
                    100.0 * p.ratio(),
                    p.correct,
                    p.count,
                    p.median_error
                );
                ratios.push(p.ratio());
            }
            let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
            println!(
                " | mean {:.1}% | {:.0} ms",
                100.0 * mean,
                t.elapsed().as_secs_f64() * 1e3
            );
        }
    }
}
