//! `eval merge`: the tables of any set of output folders (the shards of one
//! run, or a run split by hand), recomputed from their files alone.
//!
//! A folder is one perturbation's output (it holds `gt.json` and
//! `run.json`), or a run's `--output` with one such subfolder per
//! perturbation. Folders of the same perturbation are merged: their
//! `gt.json` must agree (every shard lists every object of the dataset);
//! every object must have exactly one `<id>.json`. Missing and duplicated
//! ids are reported, not skipped: a missing object counts as a miss, a
//! duplicate uses the first folder's file.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::records::{GtRecord, ObjectRecord, RunRecord, TimingsRecord, read_json};
use crate::{EvalError, IouMode, ObjectPose, ObjectResult};

/// One perturbation's merged results.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Merged {
    /// The perturbation.
    pub perturbation: String,
    /// What ran (the first folder's `run.json`).
    pub run: RunRecord,
    /// The folders merged, in the order given.
    pub folders: Vec<PathBuf>,
    /// The shards seen (as `i/n`), sorted.
    pub shards: Vec<String>,
    /// Every object of the dataset, in `gt.json` order.
    pub ids: Vec<String>,
    /// The trivial baseline's result per object.
    pub baseline: Vec<ObjectResult>,
    /// The method's result per object (a miss when failed or missing).
    pub results: Vec<ObjectResult>,
    /// Per object with an estimate: its timings and the time unit of the
    /// folder it came from (milliseconds of one forward).
    pub timings: Vec<(TimingsRecord, f64)>,
    /// Objects whose estimate failed.
    pub failures: usize,
    /// Objects without a `<id>.json` in any folder.
    pub missing: Vec<String>,
    /// Objects with a `<id>.json` in more than one folder, and those folders.
    pub duplicates: Vec<(String, Vec<PathBuf>)>,
}

impl Merged {
    /// Whether every object has exactly one estimate file.
    pub fn complete(&self) -> bool {
        self.missing.is_empty() && self.duplicates.is_empty()
    }
}

/// The entries of `dir` that `keep`, sorted.
fn listed(dir: &Path, keep: impl Fn(&Path) -> bool) -> Result<Vec<PathBuf>, EvalError> {
    let entries = std::fs::read_dir(dir).map_err(|source| EvalError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| keep(p))
        .collect();
    out.sort();
    Ok(out)
}

/// The folders holding `gt.json` under `dir`: itself, or its subfolders.
fn leaves(dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    if dir.join("gt.json").is_file() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let out = listed(dir, |p| p.join("gt.json").is_file())?;
    if out.is_empty() {
        return Err(EvalError::Missing {
            path: dir.join("gt.json"),
            hint: "not an output folder: pass the folders that `--output` wrote (they hold gt.json and run.json, or one subfolder per perturbation)".into(),
        });
    }
    Ok(out)
}

/// The `<id>.json` files of one folder, by id.
fn estimates(dir: &Path) -> Result<BTreeMap<String, ObjectRecord>, EvalError> {
    let paths = listed(dir, |p| {
        p.extension().is_some_and(|x| x == "json")
            && !matches!(
                p.file_name().and_then(|n| n.to_str()),
                Some("gt.json" | "run.json")
            )
    })?;
    let mut out = BTreeMap::new();
    for p in paths {
        let r: ObjectRecord = read_json(&p)?;
        out.insert(r.id().to_string(), r);
    }
    Ok(out)
}

/// One leaf folder, read.
struct Leaf {
    dir: PathBuf,
    run: RunRecord,
    gt: Vec<GtRecord>,
    estimates: BTreeMap<String, ObjectRecord>,
}

/// Merges output folders, one [`Merged`] per perturbation (in the order
/// first seen).
///
/// # Errors
/// A folder that is not an output folder, an unreadable or malformed file,
/// or folders that cannot be merged: a different `gt.json` or method for
/// the same perturbation. Missing and duplicated ids are not errors: they
/// are in [`Merged::missing`] and [`Merged::duplicates`].
pub fn merge(dirs: &[PathBuf]) -> Result<Vec<Merged>, EvalError> {
    let mut groups: Vec<Vec<Leaf>> = Vec::new();
    for dir in dirs {
        for leaf in leaves(dir)? {
            let run: RunRecord = read_json(&leaf.join("run.json"))?;
            let gt: Vec<GtRecord> = read_json(&leaf.join("gt.json"))?;
            let estimates = estimates(&leaf)?;
            let leaf = Leaf {
                dir: leaf,
                run,
                gt,
                estimates,
            };
            match groups
                .iter_mut()
                .find(|g| g[0].run.perturbation == leaf.run.perturbation)
            {
                Some(g) => g.push(leaf),
                None => groups.push(vec![leaf]),
            }
        }
    }
    groups.iter().map(|g| merge_group(g)).collect()
}

fn merge_group(leaves: &[Leaf]) -> Result<Merged, EvalError> {
    let first = &leaves[0];
    for l in &leaves[1..] {
        let differs = |what: &str| EvalError::Format {
            path: l.dir.clone(),
            reason: format!(
                "its {what} differs from {}'s: only the outputs of one run (the same dataset, method and perturbation) can be merged",
                first.dir.display()
            ),
        };
        if l.gt != first.gt {
            return Err(differs("gt.json"));
        }
        if (&l.run.command, &l.run.dataset, &l.run.method)
            != (&first.run.command, &first.run.dataset, &first.run.method)
        {
            return Err(differs("run.json (command, dataset or method)"));
        }
    }
    let gt_path = first.dir.join("gt.json");
    let mut m = Merged {
        perturbation: first.run.perturbation.clone(),
        run: first.run.clone(),
        folders: leaves.iter().map(|l| l.dir.clone()).collect(),
        shards: leaves
            .iter()
            .map(|l| l.run.shard.clone())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
        ids: Vec::new(),
        baseline: Vec::new(),
        results: Vec::new(),
        timings: Vec::new(),
        failures: 0,
        missing: Vec::new(),
        duplicates: Vec::new(),
    };
    let known: BTreeSet<&str> = first.gt.iter().map(|g| g.id.as_str()).collect();
    for l in leaves {
        if let Some(stray) = l.estimates.keys().find(|id| !known.contains(id.as_str())) {
            return Err(EvalError::Format {
                path: l.dir.join(format!("{stray}.json")),
                reason: format!("object {stray:?} is not in {}", gt_path.display()),
            });
        }
    }
    for g in &first.gt {
        let gt = g.object_pose(&gt_path)?;
        let baseline = match &g.baseline {
            Some(b) => {
                let pose = b.pose.to_sim3(&gt_path)?;
                let est = ObjectPose::new(gt.category.clone(), pose, b.extents.into());
                ObjectResult::new(&gt, &est, IouMode::Corrected)
            }
            None => ObjectResult::miss(&gt),
        };
        let found: Vec<(&Leaf, &ObjectRecord)> = leaves
            .iter()
            .filter_map(|l| l.estimates.get(&g.id).map(|r| (l, r)))
            .collect();
        if found.len() > 1 {
            m.duplicates.push((
                g.id.clone(),
                found.iter().map(|(l, _)| l.dir.clone()).collect(),
            ));
        }
        let result = match found.first() {
            None => {
                m.missing.push(g.id.clone());
                ObjectResult::miss(&gt)
            }
            Some((_, ObjectRecord::Failed(_))) => {
                m.failures += 1;
                ObjectResult::miss(&gt)
            }
            Some((l, ObjectRecord::Estimate(e))) => {
                let path = l.dir.join(format!("{}.json", g.id));
                let pose = e.pose.to_sim3(&path)?;
                let est = ObjectPose::new(gt.category.clone(), pose, e.extents.into());
                m.timings.push((e.timings_ms, l.run.unit_ms));
                ObjectResult::new(&gt, &est, IouMode::Corrected)
            }
        };
        m.ids.push(g.id.clone());
        m.baseline.push(baseline);
        m.results.push(result);
    }
    Ok(m)
}
