//! Hostile inputs: each gets one clear line (exit code 2) or a warning,
//! never a silent wrong result, and long work starts only after every
//! input is checked.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use universal6d_tests::{require_data, scratch_dir};

fn cli() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_universal6d"));
    // Never download in these tests: an empty cache means the descriptor.
    c.env("UNIVERSAL6D_OFFLINE", "1");
    c
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes a 64 x 48 frame: grey colour, constant depth (millimetres) and a
/// mask image from `mask(u, v)`.
fn frame_files(dir: &Path, depth_mm: u16, mask: impl Fn(u32, u32) -> u8) -> [PathBuf; 3] {
    let (w, h) = (64, 48);
    let color = dir.join("color.png");
    image::RgbImage::from_pixel(w, h, image::Rgb([120, 110, 100]))
        .save(&color)
        .unwrap();
    let depth = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([depth_mm]))
        .save(&depth)
        .unwrap();
    let m = dir.join("mask.png");
    image::GrayImage::from_fn(w, h, |u, v| image::Luma([mask(u, v)]))
        .save(&m)
        .unwrap();
    [color, depth, m]
}

fn cube_obj(dir: &Path) -> PathBuf {
    let p = dir.join("cube.obj");
    let mut s = String::new();
    for i in 0..8 {
        s += &format!("v {} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1);
    }
    for f in [
        [1, 3, 4, 2],
        [5, 6, 8, 7],
        [1, 2, 6, 5],
        [3, 7, 8, 4],
        [1, 5, 7, 3],
        [2, 4, 8, 6],
    ] {
        s += &format!(
            "f {} {} {}\nf {} {} {}\n",
            f[0], f[1], f[2], f[0], f[2], f[3]
        );
    }
    std::fs::write(&p, s).unwrap();
    p
}

/// The `estimate` command on the given files with `extra` arguments: the
/// coarse stage, with the descriptor and intrinsics `60,60,32,24` unless
/// `extra` names others.
fn estimate_command(
    files: &[PathBuf; 3],
    reference: &Path,
    output: &Path,
    extra: &[&str],
) -> Command {
    let mut c = cli();
    c.arg("estimate")
        .arg("--color")
        .arg(&files[0])
        .arg("--depth")
        .arg(&files[1])
        .arg("--mask")
        .arg(&files[2])
        .arg("--no-refine")
        .arg("--reference")
        .arg(reference)
        .arg("--output")
        .arg(output)
        .args(extra);
    for (flag, default) in [
        ("--intrinsics", "60,60,32,24"),
        ("--features", "descriptor"),
    ] {
        if !extra.contains(&flag) {
            c.args([flag, default]);
        }
    }
    c
}

/// [`estimate_command`], run.
fn estimate(files: &[PathBuf; 3], reference: &Path, output: &Path, extra: &[&str]) -> Output {
    estimate_command(files, reference, output, extra)
        .output()
        .unwrap()
}

fn block(u: u32, v: u32) -> bool {
    (20..44).contains(&u) && (12..36).contains(&v)
}

fn assert_one_line_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(last.starts_with("error: "), "{err}");
    for n in needles {
        assert!(last.contains(n), "{n:?} not in {last:?}");
    }
    assert!(!err.contains("estimating"), "failed late: {err}");
}

#[test]
fn masks_without_an_id_need_exactly_one_instance() {
    let dir = scratch_dir("hostile-ids").unwrap();
    let cube = cube_obj(&dir);
    let out = dir.join("o.json");
    // 255 is background, not an object: the whole-frame "mug" of before.
    let files = frame_files(&dir, 800, |u, v| if block(u, v) { 255 } else { 0 });
    let o = estimate(&files, &cube, &out, &[]);
    assert_one_line_error(&o, &["no foreground", "0 and 255"]);
    let files = frame_files(&dir, 800, |u, v| match (block(u, v), u < 32) {
        (true, true) => 3,
        (true, false) => 5,
        _ => 0,
    });
    let o = estimate(&files, &cube, &out, &[]);
    assert_one_line_error(&o, &["[3, 5]", "--mask-id"]);
    let o = estimate(&files, &cube, &out, &["--mask-id", "9"]);
    assert_one_line_error(&o, &["instance id 9 does not occur"]);
    assert!(!out.exists());
}

#[test]
fn unknown_categories_are_refused_and_the_help_lists_them() {
    let dir = scratch_dir("hostile-category").unwrap();
    let files = frame_files(&dir, 800, |u, v| u8::from(block(u, v)));
    let o = estimate(
        &files,
        &cube_obj(&dir),
        &dir.join("o.json"),
        &["--category", "teapot"],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("teapot"), "{err}");
    for c in ["bottle", "bowl", "camera", "can", "laptop", "mug", "other"] {
        assert!(err.contains(c), "{c} missing from {err}");
    }
    let help = cli().args(["estimate", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("possible values: bottle, bowl, camera, can, laptop, mug, other"),
        "{help}"
    );
}

#[test]
fn bench_arguments_that_run_nothing_are_errors_naming_the_flag() {
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--seed",
            "18446744073709551615",
            "--scenes",
            "2",
        ])
        .output()
        .unwrap();
    assert_one_line_error(&o, &["--seed 18446744073709551615", "--scenes 2"]);
    let o = cli()
        .args(["bench", "synthetic", "--scenes", "-1"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--scenes"), "{}", stderr(&o));
}

#[test]
fn misleading_messages_now_say_what_is_wrong() {
    let dir = scratch_dir("hostile-messages").unwrap();
    let files = frame_files(&dir, 800, |u, v| u8::from(block(u, v)));
    let cube = cube_obj(&dir);
    let out = dir.join("o.json");
    let o = estimate(&files, &cube, &out, &["--depth-scale", "0"]);
    assert_one_line_error(&o, &["--depth-scale 0", "metres per depth unit"]);
    assert!(!stderr(&o).contains("pixel format"));
    let o = estimate(&files, &cube, &out, &["--intrinsics", "1e9,1e9,32,24"]);
    assert_one_line_error(&o, &["fx", "10^7"]);
    assert!(!stderr(&o).contains("finite positive"), "{}", stderr(&o));
    // A folder as the reference.
    let o = estimate(&files, &dir, &out, &[]);
    assert_one_line_error(&o, &["is a folder", ".obj"]);
    // A one-pixel mask.
    let one = frame_files(&dir, 800, |u, v| u8::from(u == 30 && v == 20));
    let o = estimate(&one, &cube, &out, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("1 pixels, fewer than the 16"), "{err}");
    assert!(!err.contains("2x2"), "{err}");
}

#[test]
fn the_output_path_and_the_depth_are_checked_before_the_estimate() {
    let dir = scratch_dir("hostile-early").unwrap();
    let cube = cube_obj(&dir);
    let files = frame_files(&dir, 800, |u, v| u8::from(block(u, v)));
    let o = estimate(&files, &cube, &dir, &[]);
    assert_one_line_error(&o, &["is a folder", "--output"]);
    // Every depth pixel is a sensor's invalid marker: 65535 mm.
    let files = frame_files(&dir, 65535, |u, v| u8::from(block(u, v)));
    let o = estimate(&files, &cube, &dir.join("o.json"), &[]);
    assert_one_line_error(
        &o,
        &[
            "no pixel under the mask has valid depth",
            "576 pixels are beyond --max-depth-m 10 m",
        ],
    );
    let o = estimate(&files, &cube, &dir.join("o.json"), &["--max-depth-m", "70"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = estimate(
        &files,
        &cube,
        &dir.join("o.json"),
        &["--max-depth-m", "nan"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn suspicious_inputs_give_warnings_in_the_json_and_on_stderr() {
    let dir = scratch_dir("hostile-warnings").unwrap();
    let tri = dir.join("tri.obj");
    std::fs::write(&tri, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    // The mask covers the whole frame, so it also touches the border.
    let files = frame_files(&dir, 800, |_, _| 1);
    let out = dir.join("o.json");
    let o = estimate_command(&files, &tri, &out, &["--features", "auto"])
        .env("UNIVERSAL6D_HOME", dir.join("empty-cache"))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    // Offline with an empty cache: the fallback says why and what to do.
    assert!(err.contains("provisioning is off"), "{err}");
    assert!(err.contains("universal6d models fetch"), "{err}");
    // Progress while it runs.
    assert!(err.contains("estimating (3072 mask pixels"), "{err}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let warnings: Vec<String> = json["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap().to_string())
        .collect();
    for needle in ["image border", "covers 100 %", "1 triangles"] {
        assert!(
            warnings.iter().any(|w| w.contains(needle)),
            "{needle}: {warnings:?}"
        );
        assert!(
            err.lines()
                .any(|l| l.starts_with("warning: ") && l.contains(needle)),
            "{err}"
        );
    }
}

#[test]
fn models_status_on_an_empty_cache_says_what_to_run() {
    let dir = scratch_dir("hostile-models").unwrap();
    let o = cli()
        .args(["models", "status", "--dir"])
        .arg(dir.join("none"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        out.lines().filter(|l| l.starts_with("missing")).count(),
        3,
        "{out}"
    );
    assert!(
        stderr(&o).contains("universal6d models fetch"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn eval_nocs_says_which_listed_objects_it_skips() {
    let data = require_data!();
    let root = scratch_dir("hostile-nocs").unwrap();
    let src = data.join("nocs/real_train/scene_1");
    let dst = root.join("real_train/scene_1");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["color.png", "depth.png", "mask.png", "coord.png"] {
        std::fs::copy(src.join(format!("0000_{f}")), dst.join(format!("0000_{f}"))).unwrap();
    }
    // Only the first object, plus one that the mask does not hold.
    let meta = std::fs::read_to_string(src.join("0000_meta.txt")).unwrap();
    let first = meta.lines().next().unwrap();
    std::fs::write(
        dst.join("0000_meta.txt"),
        format!("{first}\n200 6 ghost_mug\n"),
    )
    .unwrap();
    let o = cli()
        .args([
            "eval",
            "nocs",
            "--split",
            "real_train",
            "--features",
            "descriptor",
            "--no-refine",
        ])
        .arg("--root")
        .arg(&root)
        .arg("--reference-dir")
        .arg(data.join("reference/wild6d"))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains(
            "instance 200 is listed in meta.txt but has no pixel in mask.png (mug) not evaluated"
        ),
        "{err}"
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("1 listed objects not evaluated"), "{out}");
}
