//! Helpers shared by the integration tests of universal6d.
//!
//! The licensed sample data (NOCS frames, ShapeNet and Wild6D meshes) is never
//! copied into this repository; tests read it from `../shared/data` next to
//! the checkout, or from the folder named by `UNIVERSAL6D_DATA`.
//! [`data_dir`] fails loudly when the folder is missing under CI (`CI` set)
//! and returns `None`, after printing why, elsewhere.

pub mod nocs;

/// The README's Rust code, compiled as doctests.
#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

use std::path::PathBuf;

/// Root of the sample data: `$UNIVERSAL6D_DATA`, else `../shared/data`
/// relative to the workspace root.
pub fn data_root() -> PathBuf {
    match std::env::var_os("UNIVERSAL6D_DATA") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    }
}

/// The sample-data folder if present. Under CI a missing folder is a test
/// failure (the panic names the path and the variable to set); elsewhere the
/// caller skips, and the reason is printed.
///
/// # Panics
/// When the folder is missing and the `CI` environment variable is set.
#[allow(clippy::panic)]
pub fn data_dir() -> Option<PathBuf> {
    let root = data_root();
    if root.join("README.md").is_file() {
        return Some(root);
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "sample data folder {} is missing: CI needs ../shared/data beside the checkout \
             (or UNIVERSAL6D_DATA pointing at it)",
            root.display()
        );
    }
    eprintln!(
        "SKIPPED: sample data folder {} is missing (set UNIVERSAL6D_DATA)",
        root.display()
    );
    None
}

/// Skips the current test (returns early) when the sample data is absent
/// outside CI; evaluates to the data root otherwise.
#[macro_export]
macro_rules! require_data {
    () => {
        match $crate::data_dir() {
            Some(d) => d,
            None => return,
        }
    };
}

/// A fresh, empty scratch directory under the system temp dir, unique to
/// `name` and this process.
pub fn scratch_dir(name: &str) -> std::io::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("universal6d-{}-{name}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// The model cache, provisioned through the same code path as the
/// command line ([`universal6d_features2d::models::provision`]: downloads
/// on first use unless `UNIVERSAL6D_OFFLINE` is set; a file lock makes
/// parallel tests fetch once). Under CI a failure is a test failure;
/// elsewhere `None` with the reason printed.
///
/// # Panics
/// Under CI, when the models cannot be provisioned.
#[allow(clippy::panic)]
pub fn models() -> Option<universal6d_features2d::models::ModelPaths> {
    use universal6d_features2d::models::{Provision, cache_dir, provision};
    match provision(&cache_dir(), Provision::with_offline(false), &mut |line| {
        eprintln!("models: {line}");
    }) {
        Ok(p) => Some(p),
        Err(e) if std::env::var_os("CI").is_some() => panic!("CI needs DINOv2: {e}"),
        Err(e) => {
            eprintln!("SKIPPED DINOv2: {e}");
            None
        }
    }
}

/// DINOv2 ViT-S/14 at `block` and `size` through ONNX Runtime, when built
/// with the `onnx` feature, from [`models`]. Under CI a model that cannot
/// be provisioned or loaded is a failure; elsewhere `None` with the reason
/// printed.
///
/// # Panics
/// Under CI, when the model cannot be provisioned or loaded.
#[allow(clippy::panic)]
pub fn dinov2(
    block: usize,
    size: u32,
) -> Option<Box<dyn universal6d_features2d::FeatureExtractor>> {
    #[cfg(feature = "onnx")]
    {
        models()?; // `OnnxVitConfig::dinov2` reads the same cache
        match universal6d_features2d::OnnxVit::new(universal6d_features2d::OnnxVitConfig::dinov2(
            block, size,
        )) {
            Ok(v) => Some(Box::new(v)),
            Err(e) if std::env::var_os("CI").is_some() => panic!("CI needs DINOv2: {e}"),
            Err(e) => {
                eprintln!("SKIPPED DINOv2: {e}");
                None
            }
        }
    }
    #[cfg(not(feature = "onnx"))]
    {
        let _ = (block, size);
        eprintln!("SKIPPED DINOv2: built without the `onnx` feature");
        None
    }
}
