//! Writing the JSON files of the command line (their formats are
//! `universal6d_eval::records`, which `eval merge` reads back).

use std::path::Path;

use serde::Serialize;
use universal6d_eval::records::{EstimateRecord, PoseRecord, TimingsRecord};
use universal6d_pipeline::PoseEstimate;

use crate::CliError;

/// The record of one estimate (the `estimate` command's format).
pub fn estimate_record(id: &str, category: &str, e: &PoseEstimate) -> EstimateRecord {
    let t = &e.timings;
    EstimateRecord {
        id: id.to_string(),
        category: category.to_string(),
        pose: PoseRecord::new(&e.pose),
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
        upright_axis: e.upright_axis.map(Into::into),
        cold_start_ms: None,
        reference: None,
        mesh_pose: None,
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
