//! Tracking from the command line: a generated sequence written by
//! `synth sequence`, tracked by `track` with a mask for the first frame
//! only, and `bench tracking`'s table.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;

use universal6d_tests::{require_data, scratch_dir};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_universal6d"))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn translation(v: &serde_json::Value) -> [f64; 3] {
    std::array::from_fn(|i| v["translation"][i].as_f64().unwrap())
}

#[test]
fn a_sequence_is_tracked_from_its_first_mask_and_follows_the_object() {
    let data = require_data!();
    let seq = scratch_dir("cli-seq").unwrap();
    let o = cli()
        .args([
            "synth", "sequence", "--seed", "2", "--frames", "8", "--output",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "0000_color.png",
        "0007_depth.png",
        "0007_mask.png",
        "gt.json",
    ] {
        assert!(seq.join(f).is_file(), "{f}");
    }
    let meta = json(&seq.join("sequence.json"));
    assert_eq!(meta["frames"], 8);
    let object = &meta["objects"][0];
    let (id, category) = (
        object["id"].as_str().unwrap().to_string(),
        object["category"].as_str().unwrap().to_string(),
    );
    let out = scratch_dir("cli-track").unwrap();
    let o = cli()
        .args(["track", "--frames"])
        .arg(&seq)
        .arg("--reference")
        .arg(data.join(format!("reference/wild6d/{category}.obj")))
        .args(["--category", &category, "--intrinsics"])
        .arg(meta["intrinsics"].as_str().unwrap())
        .args(["--mask-id", &object["mask_id"].to_string()])
        .args(["--features", "descriptor", "--strip-every", "2", "--output"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("8 frames: 1 initialised"), "{stdout}");
    // One JSON per frame; the mask was given on the first only.
    let frames: Vec<serde_json::Value> = (0..8)
        .map(|i| json(&out.join(format!("{i:04}.json"))))
        .collect();
    assert_eq!(frames[0]["status"], "initialised");
    assert!(frames[0]["mask_given"].as_bool().unwrap());
    for f in &frames[1..] {
        assert!(!f["mask_given"].as_bool().unwrap());
        assert!(
            ["tracked", "hidden"].contains(&f["status"].as_str().unwrap()),
            "{f}"
        );
        // No full estimate after the first frame.
        assert_eq!(f["timings_ms"]["estimate"].as_f64().unwrap(), 0.0, "{f}");
    }
    // The track moves with the object: its displacement from frame 0
    // matches the ground truth's within 1.5 cm in every frame.
    let gt = json(&seq.join("gt.json"));
    let gt_t = |i: usize| {
        let objects = gt[i]["objects"].as_array().unwrap();
        objects
            .iter()
            .find(|o| o["id"] == id.as_str())
            .map(translation)
    };
    let (t0, g0) = (translation(&frames[0]), gt_t(0).unwrap());
    for (i, f) in frames.iter().enumerate().skip(1) {
        let Some(g) = gt_t(i) else { continue };
        let t = translation(f);
        let d: f64 = (0..3)
            .map(|k| ((t[k] - t0[k]) - (g[k] - g0[k])).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.015, "frame {i}: {d} m off the true motion");
    }
    // The strip: frames 0, 2, 4, 6 at half size in one row, 4 px margins.
    let strip = universal6d_core::io::load_rgb(out.join("strip.png")).unwrap();
    assert_eq!(strip.size(), (4 * (320 + 4) + 4, 240 + 8));
}

#[test]
fn tracking_inputs_fail_clearly() {
    let seq = scratch_dir("cli-seq-bad").unwrap();
    let o = cli()
        .args([
            "synth", "sequence", "--seed", "3", "--frames", "2", "--output",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(seq.join("0000_mask.png")).unwrap();
    let track = |extra: &[&str]| {
        let mut c = cli();
        c.args(["track", "--frames"])
            .arg(&seq)
            .args([
                "--reference",
                "nope.obj",
                "--intrinsics",
                "591,590,322,244",
                "--features",
                "descriptor",
                "--output",
            ])
            .arg(seq.join("out"))
            .args(extra);
        c.output().unwrap()
    };
    let o = track(&["--mask-id", "1"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the first frame needs a mask"), "{err}");
    let o = track(&["--mask-id", "1", "--strip-every", "0"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--strip-every must be at least 1"));
    let o = cli()
        .args(["track", "--frames", "/nonexistent", "--reference", "x.obj"])
        .args([
            "--intrinsics",
            "1,1,1,1",
            "--mask-id",
            "1",
            "--output",
            "/tmp/x",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no such sequence folder"));
}

#[test]
fn bench_tracking_prints_the_baseline_first_then_the_estimator_and_the_tracker() {
    let o = cli()
        .args([
            "bench",
            "tracking",
            "--sequences",
            "1",
            "--frames",
            "4",
            "--baseline-every",
            "2",
            "--features",
            "descriptor",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<&str> = s.lines().filter(|l| l.starts_with("| ")).collect();
    assert!(
        rows[0].contains("jitter°") && rows[0].contains("units/frame"),
        "{s}"
    );
    assert!(rows[1].starts_with("| trivial baseline |"), "{s}");
    assert!(
        rows[2].starts_with("| per-frame estimator, from scratch |"),
        "{s}"
    );
    assert!(rows[3].starts_with("| tracker |"), "{s}");
    assert!(
        rows[4].starts_with("| tracker, on the per-frame estimator's frames |"),
        "{s}"
    );
    // Every object of the first frame is tracked over its 4 frames, the
    // per-frame rows on frames 0 and 2.
    let cells = |r: &str| -> Vec<String> { r.split('|').map(|c| c.trim().to_string()).collect() };
    let (tracker, scratch) = (cells(rows[3]), cells(rows[2]));
    let tracks: usize = tracker[2].parse().unwrap();
    assert!(tracks >= 1);
    assert_eq!(scratch[2], tracker[2]);
    assert!(tracker[3].parse::<usize>().unwrap() <= 4 * tracks);
    assert!(scratch[3].parse::<usize>().unwrap() <= 2 * tracks);
    // The tracker scored on the same frames as the per-frame estimator.
    assert_eq!(cells(rows[4])[3], scratch[3], "{s}");
    assert!(s.contains("units per object-frame"), "{s}");
}
