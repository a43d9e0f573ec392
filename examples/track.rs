//! Tracking an object over a generated RGB-D sequence with a mask for the
//! first frame only: a full estimate there, then warm starts without a
//! forward pass. Prints each frame's status and its error against the
//! ground truth.
//!
//! `cargo run --release -p universal6d-examples --example track -- [seed] [frames]`
//! (DINOv2 with `--features onnx`, else the embedded descriptor).

use std::process::ExitCode;
use std::sync::Arc;

#[cfg(not(feature = "onnx"))]
use universal6d_pipeline::DenseDescriptor;
use universal6d_pipeline::{Estimator, Tracker};
use universal6d_synth::{Sequence, SequenceConfig, reference_instance};

fn run(seed: u64, frames: usize) -> Result<(), Box<dyn std::error::Error>> {
    #[cfg(feature = "onnx")]
    let estimator = Estimator::dinov2()?;
    #[cfg(not(feature = "onnx"))]
    let estimator = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .build()?;
    let mut cfg = SequenceConfig::default();
    cfg.frames = frames;
    let seq = Sequence::new(seed, &cfg)?;
    let first = seq.frame(0)?;
    let object = first
        .objects
        .first()
        .ok_or("no object in the first frame")?;
    // A category-level reference: another instance of the category.
    let reference = estimator.reference(
        reference_instance(&object.category, 0)?,
        object.category.clone(),
    )?;
    let mut tracker = Tracker::new(Arc::new(estimator), reference);
    println!("tracking {} ({})", object.id, object.category);
    for i in 0..seq.len() {
        let f = if i == 0 { first.clone() } else { seq.frame(i)? };
        let mask = (i == 0).then_some(&object.mask);
        let s = tracker.track(&f.frame, mask)?;
        let error =
            f.objects
                .iter()
                .find(|o| o.id == object.id)
                .map_or("not visible".to_string(), |gt| {
                    format!(
                        "{:5.1} deg {:5.2} cm",
                        gt.pose.rotation_angle_rad(&s.pose).to_degrees(),
                        (gt.pose.translation - s.pose.translation).norm() * 100.0
                    )
                });
        println!(
            "frame {i:3} {:>13} {:6.1} ms  {error}",
            format!("{:?}", s.status),
            s.timings.total_ms
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let seed = args.next().and_then(|s| s.parse().ok()).unwrap_or(3);
    let frames = args.next().and_then(|s| s.parse().ok()).unwrap_or(30);
    match run(seed, frames) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
