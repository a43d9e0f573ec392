//! The command line driven as a user would: `eval nocs` on the real sample,
//! `estimate` on one of its objects, `bench synthetic`, and exit code 2 on
//! bad input.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::Command;

use universal6d_tests::{require_data, scratch_dir};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_universal6d"))
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `estimate` on the sample frame: its colour, depth, mask and intrinsics.
fn estimate_on_the_sample(data: &std::path::Path) -> Command {
    let p = |s: &str| data.join(format!("nocs/real_train/scene_1/0000_{s}"));
    let mut c = cli();
    c.arg("estimate")
        .arg("--color")
        .arg(p("color.png"))
        .arg("--depth")
        .arg(p("depth.png"))
        .arg("--mask")
        .arg(p("mask.png"))
        .args(["--intrinsics", "591.0125,590.16775,322.525,244.11084"]);
    c
}

#[test]
fn eval_nocs_writes_the_table_and_per_object_files() {
    let data = require_data!();
    let out = scratch_dir("cli-eval").unwrap();
    let o = cli()
        .args([
            "eval",
            "nocs",
            "--split",
            "real_train",
            "--features",
            "descriptor",
            "--root",
        ])
        .arg(data.join("nocs"))
        .arg("--reference-dir")
        .arg(data.join("reference/wild6d"))
        .arg("--output")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("NOCS real_train (1 frames), 5 objects"),
        "{stdout}"
    );
    // The trivial baseline is the first row of the table.
    let first_row = stdout
        .lines()
        .find(|l| l.starts_with("| ") && !l.starts_with("| method"))
        .unwrap();
    assert!(
        first_row.starts_with("| trivial baseline | 5 |"),
        "{first_row}"
    );
    let gt = json(&out.join("gt.json"));
    let gt = gt.as_array().unwrap();
    assert_eq!(gt.len(), 5);
    for g in gt {
        let id = g["id"].as_str().unwrap();
        let e = json(&out.join(format!("{id}.json")));
        assert_eq!(e["category"], g["category"]);
        assert_eq!(e["sRT"].as_array().unwrap().len(), 4);
        assert_eq!(e["sRT"][3][3].as_f64(), Some(1.0));
        let scale = e["scale"].as_f64().unwrap();
        // A real object: 5 cm to 50 cm, in front of the camera.
        assert!((0.05..0.5).contains(&scale), "{id}: {scale}");
        assert!(e["translation"][2].as_f64().unwrap() > 0.2);
        assert!(e["timings_ms"]["total"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn estimate_writes_one_json() {
    let data = require_data!();
    let out = scratch_dir("cli-estimate").unwrap().join("mug.json");
    let p = |s: &str| data.join(format!("nocs/real_train/scene_1/0000_{s}"));
    // The mug is the instance of NOCS class 6 in the meta file.
    let meta = std::fs::read_to_string(p("meta.txt")).unwrap();
    let mug_id = meta
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some("6"))
        .and_then(|l| l.split_whitespace().next())
        .unwrap()
        .to_string();
    let o = estimate_on_the_sample(&data)
        .args(["--mask-id", &mug_id])
        .arg("--reference")
        .arg(data.join("reference/wild6d/mug.obj"))
        .args(["--category", "mug", "--features", "descriptor", "--output"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = json(&out);
    for key in [
        "sRT",
        "rotation",
        "translation",
        "scale",
        "extents",
        "confidence",
        "timings_ms",
    ] {
        assert!(e.get(key).is_some(), "missing {key}");
    }
    assert_eq!(e["category"], "mug");
    // The refinement runs by default and has its own timing entry.
    let t = &e["timings_ms"];
    assert!(t["refine"].as_f64().unwrap() > 0.0, "{t}");
    assert!(
        t["total"].as_f64().unwrap()
            >= t["refine"].as_f64().unwrap() + t["features"].as_f64().unwrap()
    );
    // sRT's upper-left block is scale * rotation.
    let (s, r00, m00) = (
        e["scale"].as_f64().unwrap(),
        e["rotation"][0][0].as_f64().unwrap(),
        e["sRT"][0][0].as_f64().unwrap(),
    );
    assert!((s * r00 - m00).abs() < 1e-9);
}

#[test]
fn estimate_takes_several_objects_in_one_process() {
    let data = require_data!();
    let dir = scratch_dir("cli-estimate-many").unwrap().join("out");
    let _ = std::fs::remove_dir_all(&dir);
    let p = |s: &str| data.join(format!("nocs/real_train/scene_1/0000_{s}"));
    // Instances 1 (mug) and 2 (bowl) of the sample frame's meta file.
    let meta = std::fs::read_to_string(p("meta.txt")).unwrap();
    let class = |id: &str| {
        meta.lines()
            .find(|l| l.split_whitespace().next() == Some(id))
            .and_then(|l| l.split_whitespace().nth(1))
            .unwrap()
            .to_string()
    };
    assert_eq!((class("1").as_str(), class("2").as_str()), ("6", "2"));
    let run = |extra: &[&str], refs: &[&str]| {
        let mut c = estimate_on_the_sample(&data);
        for r in refs {
            c.arg("--reference")
                .arg(data.join(format!("reference/wild6d/{r}.obj")));
        }
        c.args(extra)
            .args(["--features", "descriptor", "--no-refine", "--output"])
            .arg(&dir)
            .output()
            .unwrap()
    };
    let o = run(
        &[
            "--mask-id",
            "1",
            "--mask-id",
            "2",
            "--category",
            "mug",
            "--category",
            "bowl",
        ],
        &["mug", "bowl"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (json(&dir.join("1.json")), json(&dir.join("2.json")));
    assert_eq!(
        (&a["category"], &b["category"]),
        (&"mug".into(), &"bowl".into())
    );
    assert_eq!((&a["id"], &b["id"]), (&"1".into(), &"2".into()));
    // The model is loaded once: the first object pays for it, the second
    // does not; each built its own reference.
    let cold = |e: &serde_json::Value, k: &str| e["cold_start_ms"][k].as_f64().unwrap();
    assert!(cold(&a, "model_load") > 0.0 && cold(&b, "model_load") == 0.0);
    assert!(cold(&a, "reference") > 0.0 && cold(&b, "reference") > 0.0);
    // Two references for three ids: a clear error before any estimate.
    let o = run(
        &["--mask-id", "1", "--mask-id", "2", "--mask-id", "3"],
        &["mug", "bowl"],
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--reference is given 2 times for 3 --mask-id values"),
        "{err}"
    );
}

#[test]
fn bench_synthetic_runs_with_the_baseline_first() {
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--scenes",
            "1",
            "--seed",
            "5",
            "--features",
            "descriptor",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("| trivial baseline |"), "{stdout}");
    assert!(stdout.contains("time per object"), "{stdout}");
    // The per-stage table in ms and forward units, and the unit itself.
    for row in ["| features |", "| refine |", "| total |"] {
        assert!(stdout.contains(row), "missing {row}: {stdout}");
    }
    assert!(stdout.contains("time unit: one forward of"), "{stdout}");
}

#[test]
fn perturbations_print_a_row_each_and_bad_ones_exit_2() {
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--scenes",
            "1",
            "--seed",
            "5",
            "--features",
            "descriptor",
            "--no-refine",
            "--perturb",
            "none,roll=90,occlude=0.35",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // One table per perturbation, then baseline and method rows per perturbation.
    for p in ["as shot", "roll=90", "occlude=0.35"] {
        assert!(stdout.contains(&format!("objects, {p}\n")), "{p}: {stdout}");
        assert!(
            stdout.contains(&format!("| {p}, trivial baseline |")),
            "{p}: {stdout}"
        );
        assert!(stdout.contains(&format!("| {p} |")), "{p}: {stdout}");
    }
    assert!(stdout.contains("| **pooled** |"), "{stdout}");
    assert!(stdout.contains("| flip % | mug handle° (n) |"), "{stdout}");
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--scenes",
            "1",
            "--perturb",
            "scale=3",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: --perturb: ") && err.contains("scale=3"),
        "{err}"
    );
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let o = cli()
        .args([
            "estimate",
            "--color",
            "/nonexistent/c.png",
            "--depth",
            "d.png",
            "--mask",
            "m.png",
        ])
        .args([
            "--intrinsics",
            "1,1,1,1",
            "--reference",
            "r.obj",
            "--output",
            "o.json",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("/nonexistent/c.png"),
        "{err}"
    );
    // Unknown options and bad values: clap's usage error, also code 2.
    let o = cli()
        .args(["bench", "synthetic", "--scenes", "many"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let o = cli()
        .args([
            "eval",
            "nocs",
            "--root",
            "/nonexistent",
            "--reference-dir",
            "/tmp",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent"));
}

#[test]
fn solver_and_refiner_flags_pick_the_rows() {
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--seed",
            "5",
            "--scenes",
            "1",
            "--features",
            "descriptor",
            "--solver",
            "gnc",
            "--refiner",
            "icp",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("GNC-TLS + scaled ICP, full"), "{out}");
    let o = cli()
        .args(["bench", "synthetic", "--scenes", "1", "--solver", "lmeds"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("ransac, gnc, gnc-warm"));
}
