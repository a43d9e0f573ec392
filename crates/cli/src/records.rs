//! The JSON files the command line writes: one estimate per object (the
//! `estimate` format) and `gt.json`, so any NOCS evaluator can recompute a
//! table from them.

use std::path::Path;

use nalgebra::Vector3;
use serde::Serialize;
use universal6d_core::Sim3;
use universal6d_pipeline::PoseEstimate;

use crate::CliError;

fn rows4(p: &Sim3) -> [[f64; 4]; 4] {
    let m = p.to_matrix();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Per-stage timings, milliseconds.
#[derive(Debug, Serialize)]
pub struct TimingsRecord {
    /// Network forward passes.
    pub features: f64,
    /// Re-rendering.
    pub render: f64,
    /// PCA, matching, lifting.
    pub correspond: f64,
    /// RANSAC + Umeyama.
    pub ransac: f64,
    /// Hypothesis scoring.
    pub scoring: f64,
    /// The refinement (paper 3.3), its feature extraction excluded (that is
    /// in `features`); 0 for the coarse stage alone.
    pub refine: f64,
    /// Whole estimate.
    pub total: f64,
}

/// What an `estimate` process paid before its first estimate, milliseconds:
/// written to the first object that paid it, 0 on the others (so that the
/// sum over a call's files is the call's cold-start cost).
#[derive(Debug, Serialize)]
pub struct ColdStartRecord {
    /// Loading the feature backends (the ONNX session) and building the
    /// estimator.
    pub model_load: f64,
    /// Building the reference model (normalising the mesh, rendering and
    /// extracting its views).
    pub reference: f64,
}

/// The reference an `estimate` used.
#[derive(Debug, Serialize)]
pub struct ReferenceRecord {
    /// Its triangles as used.
    pub triangles: usize,
    /// Its triangles as given, when it was simplified to the budget.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simplified_from: Option<usize>,
}

/// One estimate, the `estimate` command's output format.
#[derive(Debug, Serialize)]
pub struct EstimateRecord {
    /// Object id (empty for `estimate`).
    #[serde(skip_serializing_if = "String::is_empty")]
    pub id: String,
    /// Category name.
    pub category: String,
    /// Object-to-camera similarity, 4x4 row-major, metres.
    #[serde(rename = "sRT")]
    pub srt: [[f64; 4]; 4],
    /// Rotation, 3x3 row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Uniform scale (metric size of the unit-diagonal object frame).
    pub scale: f64,
    /// Object-frame box extents (metric box = scale * extents).
    pub extents: [f64; 3],
    /// Feature confidence.
    pub confidence: f32,
    /// Per-stage timings.
    pub timings_ms: TimingsRecord,
    /// Suspicious inputs (object cut off by the border, a tiny mask,
    /// implausible depth...), one sentence each.
    pub warnings: Vec<String>,
    /// The camera roll (degrees) the target was turned upright by before
    /// matching; absent when it was used as shot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upright_roll_deg: Option<f64>,
    /// Cold-start costs (`estimate` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cold_start_ms: Option<ColdStartRecord>,
    /// The reference used (`estimate` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceRecord>,
}

impl EstimateRecord {
    /// The record of one estimate.
    pub fn new(id: &str, category: &str, e: &PoseEstimate) -> Self {
        let r = e.pose.rotation.matrix();
        let t = &e.timings;
        Self {
            id: id.to_string(),
            category: category.to_string(),
            srt: rows4(&e.pose),
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
            translation: e.pose.translation.into(),
            scale: e.pose.scale,
            extents: e.extents.into(),
            confidence: e.confidence,
            timings_ms: TimingsRecord {
                features: t.features_ms,
                render: t.render_ms,
                correspond: t.correspond_ms,
                ransac: t.ransac_ms,
                scoring: t.scoring_ms,
                refine: t.refine_ms,
                total: t.total_ms,
            },
            warnings: e.warnings.iter().map(ToString::to_string).collect(),
            upright_roll_deg: e.upright_roll_deg,
            cold_start_ms: None,
            reference: None,
        }
    }
}

/// One ground-truth object of `gt.json`.
#[derive(Debug, Serialize)]
pub struct GtRecord {
    /// Object id (`<id>.json` holds its estimate).
    pub id: String,
    /// Category name.
    pub category: String,
    /// Object-to-camera similarity, 4x4 row-major, metres.
    #[serde(rename = "sRT")]
    pub srt: [[f64; 4]; 4],
    /// Object-frame box extents.
    pub extents: [f64; 3],
}

impl GtRecord {
    /// The record of one ground-truth object.
    pub fn new(id: &str, category: &str, pose: &Sim3, extents: &Vector3<f64>) -> Self {
        Self {
            id: id.to_string(),
            category: category.to_string(),
            srt: rows4(pose),
            extents: (*extents).into(),
        }
    }
}

/// Writes `value` as pretty JSON to `path`, creating the parent folder.
///
/// # Errors
/// A message naming the file.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), CliError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError(format!("{}: cannot create folder: {e}", dir.display())))?;
    }
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| CliError(format!("{}: cannot serialise: {e}", path.display())))?;
    std::fs::write(path, text + "\n")
        .map_err(|e| CliError(format!("{}: cannot write: {e}", path.display())))
}

/// Fails now, not after a long estimate, when `path` cannot be written: a
/// folder, or a place where the file cannot be created. Leaves no file
/// behind that was not there.
pub fn check_writable(path: &Path) -> Result<(), CliError> {
    if path.is_dir() {
        return Err(CliError(format!(
            "{}: is a folder; --output needs a file name such as out.json",
            path.display()
        )));
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError(format!("{}: cannot create folder: {e}", dir.display())))?;
    }
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|e| CliError(format!("{}: cannot write: {e}", path.display())))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// A file name for an object id (path separators replaced).
pub fn file_stem(id: &str) -> String {
    id.replace(['/', '\\'], "_")
}
