//! Correspondence precision on the real NOCS sample (issue 5): DINOv2 must
//! beat the classical DenseDescriptor on the mean over the five objects.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_tests::nocs::{
    PrecisionSetup, correspondence_precision, sample_frame, wild6d_template,
};
use universal6d_tests::require_data;

fn mean_precision(ex: &dyn FeatureExtractor) -> f64 {
    let data = universal6d_tests::data_root();
    let gt = sample_frame(&data).unwrap();
    let ratios: Vec<f64> = gt
        .objects
        .iter()
        .map(|o| {
            correspondence_precision(
                &gt.frame,
                o,
                &wild6d_template(&data, &o.category).unwrap(),
                ex,
                &PrecisionSetup::default(),
            )
            .unwrap()
            .ratio()
        })
        .collect();
    eprintln!("{}: {:?}", ex.name(), ratios);
    ratios.iter().sum::<f64>() / ratios.len() as f64
}

#[test]
fn ground_truth_from_the_coord_map_is_consistent() {
    let data = require_data!();
    let gt = sample_frame(&data).unwrap();
    assert_eq!(gt.objects.len(), 5);
    for o in &gt.objects {
        // NOCS normalises by the bounding-box diagonal: the fitted scale is
        // the metric diagonal of the instance mesh (bbox.txt extents).
        // The reader divides the metric extents by the fitted scale, so a
        // unit NOCS diagonal means scale = metric diagonal.
        let diag = o.gt.extents.norm();
        assert!(
            (diag - 1.0).abs() < 0.05,
            "{}: scale {} gives a NOCS diagonal of {diag}",
            o.model,
            o.gt.pose.scale
        );
        assert_eq!(o.source, universal6d_eval::GtSource::CoordMap);
        assert!(
            o.fit_inliers > 0.8,
            "{}: {} inliers",
            o.model,
            o.fit_inliers
        );
        assert!((0.3..2.0).contains(&o.gt.pose.translation.z));
    }
}

#[test]
fn dense_descriptor_beats_chance() {
    let _ = require_data!();
    // Chance: a random reference point within 0.1 of the target point is
    // rare (a ball of radius 0.1 in a unit-diagonal box, well under 10 %).
    let p = mean_precision(&DenseDescriptor::default());
    assert!(p > 0.2, "DenseDescriptor mean precision {p}");
}

#[test]
fn dinov2_beats_the_dense_descriptor() {
    let _ = require_data!();
    let Some(dino) = universal6d_tests::dinov2(9, 224) else {
        return;
    };
    let (d, c) = (
        mean_precision(dino.as_ref()),
        mean_precision(&DenseDescriptor::default()),
    );
    assert!(d > c, "DINOv2 {d:.3} vs DenseDescriptor {c:.3}");
}
