//! `universal6d models`: fetch, status and inspect of the model cache.

use std::path::{Path, PathBuf};

use universal6d_features2d::models::{
    FileState, Provision, cache_dir, provision, status as cache_status,
};
use universal6d_features2d::onnx_prep::summarize;

use crate::CliError;

/// `universal6d models fetch`: provision (the offline switch does not apply:
/// fetching is what was asked for).
pub fn fetch(dir: Option<PathBuf>) -> Result<(), CliError> {
    let dir = dir.unwrap_or_else(cache_dir);
    let paths = provision(&dir, Provision::default(), &mut |line| eprintln!("{line}"))?;
    println!("runtime  {}", paths.runtime.display());
    println!("model    {}", paths.prepared.display());
    Ok(())
}

/// `universal6d models status`: every file hashed, with its state; an
/// error when one does not verify.
pub fn status(dir: Option<PathBuf>) -> Result<(), CliError> {
    let dir = dir.unwrap_or_else(cache_dir);
    let st = cache_status(&dir, true)?;
    for (path, state, _) in &st.files {
        let what = match state {
            FileState::Verified => "verified".to_string(),
            FileState::Missing => "missing".to_string(),
            FileState::Corrupt { got } => format!("CORRUPT (sha256 {got})"),
        };
        println!("{what:<10} {}", path.display());
    }
    if st.ready() {
        println!(
            "ready: DINOv2 ViT-S/14 and ONNX Runtime verified in {}",
            dir.display()
        );
        Ok(())
    } else {
        Err(CliError(format!(
            "the cache {} is not ready; run `universal6d models fetch`",
            dir.display()
        )))
    }
}

/// `universal6d models inspect MODEL.onnx`.
pub fn inspect(model: &Path) -> Result<(), CliError> {
    let bytes = std::fs::read(model).map_err(|e| CliError(format!("{}: {e}", model.display())))?;
    let s = summarize(&bytes).map_err(|e| CliError(format!("{}: {e}", model.display())))?;
    println!(
        "inputs:  {:?}\noutputs: {:?}\nnodes:   {}",
        s.inputs, s.outputs, s.nodes
    );
    for t in s
        .produced
        .iter()
        .filter(|t| t.contains("layer.") && t.ends_with("Add_1_output_0"))
    {
        println!("block output: {t}");
    }
    Ok(())
}
