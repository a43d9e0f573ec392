//! ONNX backend: missing, truncated and wrong-shaped models, and tiny
//! inputs give typed errors with actionable messages.

#![cfg(feature = "onnx")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use universal6d_core::RgbImage;
use universal6d_features2d::models::ModelPaths;
use universal6d_features2d::{CropRect, FeatureExtractor, Features2dError, OnnxVit, OnnxVitConfig};
use universal6d_tests::scratch_dir;

fn provisioned() -> Option<ModelPaths> {
    universal6d_tests::models()
}

#[test]
fn missing_runtime_and_model_name_the_fix() {
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.runtime = "/nonexistent/libonnxruntime.so".into();
    let e = OnnxVit::new(cfg).unwrap_err().to_string();
    assert!(
        e.contains("universal6d models fetch") && e.contains("/nonexistent"),
        "{e}"
    );
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.model = "/nonexistent/model.onnx".into();
    cfg.runtime = std::env::current_exe().unwrap(); // exists; the model check fails first or the load fails
    assert!(OnnxVit::new(cfg).is_err());
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.input_size = 230; // not a multiple of 14
    assert!(
        OnnxVit::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("multiple")
    );
}

#[test]
fn truncated_and_wrong_models_are_errors() {
    let Some(paths) = provisioned() else { return };
    let dir = scratch_dir("onnx").unwrap();
    let bytes = std::fs::read(&paths.prepared).unwrap();
    let truncated = dir.join("truncated.onnx");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.model = truncated;
    assert!(matches!(OnnxVit::new(cfg), Err(Features2dError::Onnx(_))));
    // A tensor name the model does not have.
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.output = "/backbone/encoder/layer.3/Add_1_output_0".into();
    let e = OnnxVit::new(cfg).unwrap_err().to_string();
    assert!(e.contains("has no output"), "{e}");
    // The original model's output is a saliency map [B, 1, H, W], not tokens.
    let mut cfg = OnnxVitConfig::dinov2(9, 224);
    cfg.model = paths.original.clone();
    cfg.output = "output_importance".into();
    let vit = OnnxVit::new(cfg).unwrap();
    let img = RgbImage::filled(224, 224, [128; 3]);
    let e = vit.extract(&img, None).unwrap_err().to_string();
    assert!(e.contains("expected [batch, tokens, channels]"), "{e}");
}

#[test]
fn dinov2_grid_and_small_inputs() {
    let Some(_) = provisioned() else { return };
    let vit = OnnxVit::new(OnnxVitConfig::dinov2(9, 224)).unwrap();
    let img = RgbImage::from_fn(300, 200, |u, v| [(u % 256) as u8, (v % 256) as u8, 100]);
    let m = vit
        .extract(&img, Some(CropRect::square(10, 10, 150)))
        .unwrap();
    assert_eq!(
        (m.grid_width(), m.grid_height(), m.channels()),
        (16, 16, 384)
    );
    assert!(m.as_slice().iter().all(|v| v.is_finite()));
    let e = vit
        .extract(&img, Some(CropRect::square(0, 0, 10)))
        .unwrap_err();
    assert!(matches!(e, Features2dError::TooSmall { .. }), "{e}");
    // Batch equals one-by-one.
    let b = vit
        .extract_batch(&[(&img, None), (&img, Some(CropRect::square(10, 10, 150)))])
        .unwrap();
    let diff = b[1]
        .as_slice()
        .iter()
        .zip(m.as_slice())
        .map(|(a, c)| (a - c).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-3, "batched and single results differ by {diff}");
    let vit336 = OnnxVit::new(OnnxVitConfig::dinov2(9, 336)).unwrap();
    assert_eq!(vit336.extract(&img, None).unwrap().grid_width(), 24);
}
