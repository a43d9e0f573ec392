//! `merge` on hostile folders: arbitrary bytes in its files are typed
//! errors naming the file, never a panic; a stray estimate is refused.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use proptest::prelude::*;
use universal6d_core::{Category, Sim3};
use universal6d_eval::records::{GtRecord, RunRecord};
use universal6d_eval::{EvalError, ObjectPose, merge};

fn folder(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("u6d-merge-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run() -> RunRecord {
    RunRecord {
        command: "bench synthetic".into(),
        dataset: "test".into(),
        method: "m".into(),
        perturbation: "as shot".into(),
        shard: "0/1".into(),
        unit_ms: 100.0,
        unit_backend: "b".into(),
        version: "0".into(),
    }
}

fn write(dir: &std::path::Path, name: &str, v: &impl serde::Serialize) {
    std::fs::write(dir.join(name), serde_json::to_string(v).unwrap()).unwrap();
}

#[test]
fn a_stray_estimate_and_a_missing_one_are_reported() {
    let d = folder("stray");
    let gt = ObjectPose::new(Category::Can, Sim3::identity(), [1.0, 1.0, 1.0].into());
    write(&d, "gt.json", &vec![GtRecord::new("a", &gt, Some(&gt))]);
    write(&d, "run.json", &run());
    let m = merge(std::slice::from_ref(&d)).unwrap();
    assert_eq!(m[0].missing, vec!["a".to_string()]);
    assert_eq!(m[0].baseline[0].iou, 1.0);
    assert_eq!(m[0].results[0].iou, 0.0);
    std::fs::write(
        d.join("b.json"),
        r#"{"id":"b","category":"can","error":"x"}"#,
    )
    .unwrap();
    let e = merge(std::slice::from_ref(&d)).unwrap_err().to_string();
    assert!(e.contains("b.json") && e.contains("not in"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn arbitrary_bytes_are_typed_errors(bytes in proptest::collection::vec(any::<u8>(), 0..300), which in 0usize..3) {
        let d = folder("bytes");
        let gt = ObjectPose::new(Category::Mug, Sim3::identity(), [1.0, 2.0, 3.0].into());
        write(&d, "gt.json", &vec![GtRecord::new("a", &gt, None)]);
        write(&d, "run.json", &run());
        let name = ["gt.json", "run.json", "a.json"][which];
        std::fs::write(d.join(name), &bytes).unwrap();
        match merge(std::slice::from_ref(&d)) {
            Ok(_) => {}
            Err(EvalError::Format { path, .. }) => prop_assert!(path.ends_with(name)),
            Err(e) => prop_assert!(false, "{e}"),
        }
    }
}
