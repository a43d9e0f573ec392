//! Datasets beyond one machine: `--shard i/n` and `eval merge` (a run
//! split into shards and merged gives the same tables and the same
//! per-object files as one run; missing and duplicated objects are
//! reported), and the BOP layout (`synth bop`, `eval bop`).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use universal6d_tests::scratch_dir;

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_universal6d"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A small synthetic run (2 scenes, two perturbations, coarse stage only,
/// the classical descriptor), into `out`, optionally one shard of it.
fn bench(out: &Path, shard: Option<&str>) -> Output {
    bench_with(out, shard, &[])
}

/// [`bench`] with environment variables set.
fn bench_with(out: &Path, shard: Option<&str>, env: &[(&str, &str)]) -> Output {
    let mut c = cli();
    c.envs(env.iter().copied());
    c.args([
        "bench",
        "synthetic",
        "--scenes",
        "2",
        "--seed",
        "5",
        "--features",
        "descriptor",
        "--no-refine",
        "--iterations",
        "1",
        "--perturb",
        "none,occlude=0.35",
        "--output",
    ])
    .arg(out);
    if let Some(s) = shard {
        c.args(["--shard", s]);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    o
}

fn merge(dirs: &[&Path]) -> Output {
    cli().args(["eval", "merge"]).args(dirs).output().unwrap()
}

/// The tables of a merge: everything before the sources and timings (which
/// name the folders and hold measured times).
fn tables(o: &Output) -> String {
    let s = text(&o.stdout);
    s.split("\nsources:\n").next().unwrap().to_string()
}

/// Every JSON file under `dir` (perturbation subfolder / name), with the
/// measured times and the folder's time unit removed.
fn files(dir: &Path) -> BTreeMap<PathBuf, serde_json::Value> {
    let mut out = BTreeMap::new();
    for sub in std::fs::read_dir(dir).unwrap() {
        let sub = sub.unwrap().path();
        for f in std::fs::read_dir(&sub).unwrap() {
            let f = f.unwrap().path();
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
            if let Some(o) = v.as_object_mut() {
                o.remove("timings_ms");
                o.remove("unit_ms");
                o.remove("shard");
            }
            let rel = f.strip_prefix(dir).unwrap().to_path_buf();
            out.insert(rel, v);
        }
    }
    out
}

#[test]
fn shards_merged_equal_one_run_and_gaps_are_reported() {
    let root = scratch_dir("cli-shards").unwrap();
    let (one, s0, s1, s2) = (
        root.join("one"),
        root.join("s0"),
        root.join("s1"),
        root.join("s2"),
    );
    bench(&one, None);
    let shard_out = bench(&s0, Some("0/3"));
    assert!(text(&shard_out.stdout).contains(", shard 0/3, "));
    bench(&s1, Some("1/3"));
    // The last shard from a Slurm job array's environment.
    bench_with(
        &s2,
        Some("auto"),
        &[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ],
    );

    // Every object is in exactly one shard, and the files equal one run's
    // (timings aside): the estimates do not depend on which other objects
    // the process saw.
    let whole = files(&one);
    let mut parts = BTreeMap::new();
    for dir in [&s0, &s1, &s2] {
        for (k, v) in files(dir) {
            let name = k.file_name().unwrap().to_str().unwrap().to_string();
            if name == "gt.json" || name == "run.json" {
                assert_eq!(whole.get(&k), Some(&v), "{}: {k:?}", dir.display());
            } else {
                assert!(parts.insert(k.clone(), v).is_none(), "{k:?} in two shards");
            }
        }
    }
    let objects: BTreeMap<_, _> = whole
        .into_iter()
        .filter(|(k, _)| !k.ends_with("gt.json") && !k.ends_with("run.json"))
        .collect();
    // Every object of the two scenes, once per perturbation.
    let per_scene: usize = (5..7)
        .map(|seed| {
            universal6d_synth::generate(seed, &universal6d_synth::SceneConfig::default())
                .unwrap()
                .objects
                .len()
        })
        .sum();
    assert_eq!(per_scene, 7, "scenes 5 and 6");
    assert_eq!(objects.len(), 2 * per_scene, "objects x 2 perturbations");
    assert_eq!(parts, objects);

    let single = merge(&[&one]);
    assert!(single.status.success(), "{}", text(&single.stderr));
    let merged = merge(&[&s0, &s1, &s2]);
    assert!(merged.status.success(), "{}", text(&merged.stderr));
    assert_eq!(tables(&merged), tables(&single));
    let t = tables(&single);
    assert!(
        t.contains(&format!("| trivial baseline | {per_scene} |")),
        "{t}"
    );
    assert!(t.contains("per perturbation"), "{t}");
    assert!(text(&merged.stdout).contains("shards 0/3, 1/3, 2/3"));

    // A shard not run: its objects are listed and the exit code is 2.
    let gap = merge(&[&s0, &s1]);
    assert_eq!(gap.status.code(), Some(2));
    let out = text(&gap.stdout);
    assert!(out.contains("have no estimate file in any folder"), "{out}");
    assert!(text(&gap.stderr).contains("missing"));
    // A folder given twice: duplicates.
    let dup = merge(&[&one, &s1]);
    assert_eq!(dup.status.code(), Some(2));
    assert!(text(&dup.stdout).contains("more than one folder"));
}

#[test]
fn merge_and_shard_errors_are_one_line() {
    let root = scratch_dir("cli-shard-errors").unwrap();
    let o = merge(&[&root]);
    assert_eq!(o.status.code(), Some(2));
    let e = text(&o.stderr);
    assert!(
        e.contains("gt.json") && e.contains("not an output folder"),
        "{e}"
    );
    let o = cli()
        .args(["bench", "synthetic", "--scenes", "1", "--shard", "0/2"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("needs --output"),
        "{}",
        text(&o.stderr)
    );
    let o = cli()
        .args([
            "bench",
            "synthetic",
            "--scenes",
            "1",
            "--shard",
            "2/2",
            "--output",
        ])
        .arg(root.join("x"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("below the count"),
        "{}",
        text(&o.stderr)
    );
}

/// `synth bop` writes a BOP-layout dataset; `eval bop` estimates its
/// targets, prints the baseline first and the three recalls, and writes a
/// results CSV that passes the format check.
#[test]
fn synth_bop_then_eval_bop_writes_a_valid_results_file() {
    let root = scratch_dir("cli-bop").unwrap();
    let data = root.join("data");
    let o = cli()
        .args(["synth", "bop", "--seed", "5", "--scenes", "1", "--output"])
        .arg(&data)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("in BOP layout: 1 scenes"),
        "{}",
        text(&o.stdout)
    );
    let csv = root.join("out.csv");
    let o = cli()
        .args([
            "eval",
            "bop",
            "--features",
            "descriptor",
            "--no-refine",
            "--iterations",
            "1",
            "--root",
        ])
        .arg(&data)
        .arg("--targets")
        .arg(data.join("test_targets_bop19.json"))
        .arg("--output")
        .arg(&csv)
        .output()
        .unwrap();
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", text(&o.stderr));
    let first = out
        .lines()
        .find(|l| l.starts_with("| ") && !l.starts_with("| method"))
        .unwrap();
    assert!(
        first.starts_with("| trivial baseline (model box) |"),
        "{first}"
    );
    assert!(out.contains("| AR | AR_VSD | AR_MSSD | AR_MSPD |"), "{out}");
    assert!(out.contains("passes the BOP results format check"), "{out}");
    let written = std::fs::read_to_string(&csv).unwrap();
    let n = universal6d_bop::check_results_csv(&written).unwrap();
    let targets: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("test_targets_bop19.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(n, targets.as_array().unwrap().len());
    // A missing dataset is one line naming the folder.
    let o = cli()
        .args(["eval", "bop", "--features", "descriptor", "--root"])
        .arg(root.join("nothing"))
        .arg("--output")
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("no split folder"),
        "{}",
        text(&o.stderr)
    );
}
