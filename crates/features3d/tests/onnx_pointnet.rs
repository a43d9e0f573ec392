//! `OnnxPointNet` on the tiny models of `tests/data` (built by
//! `make_tiny_pointnet.py`): features = relu(normalised points · W + b).

#![cfg(feature = "onnx")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use nalgebra::Point3;
use universal6d_features3d::{OnnxPointNet, PointFeatureExtractor, PointLayout};

const W: [[f32; 8]; 3] = [
    [1.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.5, 2.0],
    [0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.5, -1.0],
    [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, -1.0, 0.5],
];
const B: [f32; 8] = [0.0, 0.0, 0.0, -0.5, 0.1, 0.2, 0.0, -0.3];

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// ONNX Runtime from the model cache, provisioned on first use through the
/// same code path as the command line.
fn runtime() -> Option<PathBuf> {
    use universal6d_features2d::models::{Provision, cache_dir, provision};
    match provision(&cache_dir(), Provision::with_offline(false), &mut |l| {
        eprintln!("models: {l}");
    }) {
        Ok(p) => Some(p.runtime),
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI needs ONNX Runtime: {e}"
            );
            eprintln!("SKIPPED: {e}");
            None
        }
    }
}

#[test]
fn both_layouts_compute_the_reference_features() {
    let Some(rt) = runtime() else { return };
    let pts: Vec<Point3<f64>> = (0..37)
        .map(|i| {
            let t = f64::from(i);
            Point3::new(
                0.3 + (t * 0.37).sin() * 0.1,
                -0.2 + (t * 0.11).cos() * 0.05,
                1.0 + t * 0.004,
            )
        })
        .collect();
    // Expected: the same box normalisation, then relu(q W + b).
    let lo = pts.iter().fold([f64::INFINITY; 3], |a, p| {
        [a[0].min(p.x), a[1].min(p.y), a[2].min(p.z)]
    });
    let hi = pts.iter().fold([f64::NEG_INFINITY; 3], |a, p| {
        [a[0].max(p.x), a[1].max(p.y), a[2].max(p.z)]
    });
    let d = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let expected: Vec<f32> = pts
        .iter()
        .flat_map(|p| {
            let q = [p.x, p.y, p.z];
            let q: Vec<f32> = (0..3)
                .map(|k| ((q[k] - (lo[k] + hi[k]) / 2.0) / d) as f32)
                .collect();
            (0..8).map(move |j| (q[0] * W[0][j] + q[1] * W[1][j] + q[2] * W[2][j] + B[j]).max(0.0))
        })
        .collect();
    for (file, layout) in [
        ("tiny_pointnet_nc.onnx", PointLayout::PointsFirst),
        ("tiny_pointnet_cn.onnx", PointLayout::ChannelsFirst),
    ] {
        let net = OnnxPointNet::new(&rt, &data(file), layout, Some("features")).unwrap();
        let f = net.extract(&pts, None).unwrap();
        assert_eq!((f.len(), f.dims()), (37, 8), "{file}");
        for (a, b) in f.as_slice().iter().zip(&expected) {
            assert!((a - b).abs() < 1e-5, "{file}: {a} vs {b}");
        }
    }
    // The wrong layout is caught by the shape check, a missing output by name.
    let wrong = OnnxPointNet::new(
        &rt,
        &data("tiny_pointnet_nc.onnx"),
        PointLayout::ChannelsFirst,
        None,
    )
    .unwrap();
    assert!(wrong.extract(&pts, None).is_err());
    let e = OnnxPointNet::new(
        &rt,
        &data("tiny_pointnet_nc.onnx"),
        PointLayout::PointsFirst,
        Some("conv6"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("conv6"), "{e}");
    assert!(OnnxPointNet::new(&rt, &data("missing.onnx"), PointLayout::PointsFirst, None).is_err());
}
