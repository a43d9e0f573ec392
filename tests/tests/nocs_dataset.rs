//! The NOCS reader on the sample data: GT pickles read in Rust, the
//! coord-map fallback, and clear errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use universal6d_core::Category;
use universal6d_eval::{EvalError, GtSource, NocsDataset, load_gt_pickle};
use universal6d_tests::require_data;

#[test]
fn gt_pickle_values_match_numpy() {
    let data = require_data!();
    let gts = load_gt_pickle(&data.join("nocs/gts/val/results_val_00000_0000.pkl")).unwrap();
    // Values printed by numpy from the same file.
    assert_eq!(gts.len(), 2);
    assert!(gts.iter().all(|g| g.category == Category::Laptop));
    let m = gts[0].pose.to_matrix();
    assert!((m[(0, 0)] - 0.400_757_16).abs() < 1e-7, "{m}");
    assert!((m[(1, 2)] - 0.288_102_84).abs() < 1e-7);
    assert!((m[(2, 3)] - 0.973_995_86).abs() < 1e-7);
    // gt_scales is float32 in this file.
    assert!((gts[0].extents.x - 0.52288).abs() < 1e-6);
    assert!((gts[1].extents.z - 0.65965).abs() < 1e-6);
    // gt_bboxes (y1, x1, y2, x2) -> (u0, v0, u1, v1).
    assert_eq!(gts[0].bbox, Some((419, 43, 582, 224)));
    assert_eq!(gts[1].bbox, Some((14, 32, 214, 142)));
}

#[test]
fn camera_split_uses_the_pickle_and_matches_instances_by_box() {
    let data = require_data!();
    let ds = NocsDataset::open(&data.join("nocs"), "val").unwrap();
    assert_eq!(ds.len(), 1);
    let f = ds.frame(0).unwrap();
    assert_eq!(f.id, "00000/0000");
    let ids: Vec<u8> = f.objects.iter().map(|o| o.instance_id).collect();
    assert_eq!(ids, vec![1, 2]);
    assert!(f.objects.iter().all(|o| o.source == GtSource::Pickle));
    // The GT box projects onto its mask: the posed centre lies in the mask's box.
    for o in &f.objects {
        let c = o.gt.pose.apply(&nalgebra::Point3::origin());
        let (x, y) = f.frame.intrinsics().project(&c).unwrap();
        let (u0, v0, u1, v1) = o.mask.bounding_box().unwrap();
        assert!((f64::from(u0)..f64::from(u1)).contains(&x), "{x}");
        assert!((f64::from(v0)..f64::from(v1)).contains(&y), "{y}");
    }
}

#[test]
fn real_split_falls_back_to_the_coord_map() {
    let data = require_data!();
    let ds = NocsDataset::open(&data.join("nocs"), "real_train").unwrap();
    let f = ds.frame(0).unwrap();
    assert_eq!(f.id, "scene_1/0000");
    let cats: Vec<&str> = f.objects.iter().map(|o| o.category.name()).collect();
    assert_eq!(cats.len(), 5);
    assert!(f.objects.iter().all(|o| o.source == GtSource::CoordMap));
    assert!(matches!(ds.frame(1), Err(EvalError::Missing { .. })));
}

#[test]
fn missing_split_and_broken_pickle_name_the_path() {
    let data = require_data!();
    let e = NocsDataset::open(&data.join("nocs"), "real_test").unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("real_test") && msg.contains("real/test"),
        "{msg}"
    );
    let dir = universal6d_tests::scratch_dir("broken_pickle").unwrap();
    let p = dir.join("results.pkl");
    std::fs::write(&p, b"\x80\x02}q\x00.").unwrap(); // an empty dict
    let e = load_gt_pickle(&p).unwrap_err().to_string();
    assert!(e.contains("gt_RTs") && e.contains("results.pkl"), "{e}");
    std::fs::write(&p, b"not a pickle").unwrap();
    assert!(
        load_gt_pickle(&p)
            .unwrap_err()
            .to_string()
            .contains("not a readable pickle")
    );
}
