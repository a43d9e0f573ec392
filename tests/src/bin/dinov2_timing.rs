//! Milliseconds per DINOv2 ViT-S/14 forward at 224, 336 and 448 pixels
//! (batch 1, ONNX Runtime's default threads) against the FLOP count, and
//! PCA + matching on 32x32 grids.
//!
//! `cargo run --release -p universal6d-tests --features onnx --bin dinov2_timing`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement binary

use std::time::Instant;

use universal6d_core::RgbImage;
use universal6d_correspond::{MatchConfig, match_cells};
use universal6d_features2d::{CropRect, FeatureMap, joint_pca};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// FLOPs of a ViT-S/14 forward (2 per multiply-add): patch embedding plus
/// 12 blocks of attention (QKV, scores, weighted sum, projection) and MLP.
fn vit_s_flops(size: u32) -> f64 {
    let n = f64::from((size / 14) * (size / 14) + 1);
    let (d, blocks) = (384.0, 12.0);
    let embed = 2.0 * n * (14.0 * 14.0 * 3.0) * d;
    let per_block = 2.0 * n * d * 3.0 * d
        + 2.0 * 2.0 * n * n * d
        + 2.0 * n * d * d
        + 2.0 * 2.0 * n * d * 4.0 * d;
    embed + blocks * per_block
}

fn main() {
    let img = RgbImage::from_fn(640, 480, |u, v| {
        [(u % 251) as u8, (v % 241) as u8, ((u + v) % 239) as u8]
    });
    // PCA (384 -> 64, fitted on both maps) + cyclical matching, 32x32 grids.
    let crop = CropRect::square(0, 0, 448);
    let mk = |seed: u32| {
        let data: Vec<f32> = (0..32 * 32 * 384)
            .map(|i| {
                (((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed)) % 1000) as f32 / 1000.0
            })
            .collect();
        FeatureMap::new(32, 32, 384, data, crop, 448).unwrap()
    };
    let (t, r) = (mk(1), mk(2));
    let cells = vec![true; 1024];
    let times: Vec<f64> = (0..7)
        .map(|_| {
            let t0 = Instant::now();
            let (pt, pr) = joint_pca(&t, &cells, &r, &cells, 64).unwrap();
            let _ = match_cells(&pt, &cells, &pr, &cells, &MatchConfig::default()).unwrap();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "PCA 384->64 + cyclical matching, 32x32 vs 32x32 cells: {:.1} ms (median of 7)",
        median(times)
    );
    let (pt, pr) = joint_pca(&t, &cells, &r, &cells, 64).unwrap();
    let times: Vec<f64> = (0..7)
        .map(|_| {
            let t0 = Instant::now();
            let _ = match_cells(&pt, &cells, &pr, &cells, &MatchConfig::default()).unwrap();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "  of which cyclical matching alone: {:.1} ms",
        median(times)
    );
    for size in [224u32, 336, 448] {
        let Some(vit) = universal6d_tests::dinov2(9, size) else {
            return;
        };
        let _ = vit.extract(&img, None).unwrap();
        let times: Vec<f64> = (0..7)
            .map(|_| {
                let t = Instant::now();
                let _ = vit
                    .extract(&img, Some(CropRect::square(100, 50, 300)))
                    .unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let ms = median(times);
        let gflop = vit_s_flops(size) / 1e9;
        println!(
            "DINOv2 ViT-S/14 @{size}: {ms:.1} ms per forward (median of 7), {gflop:.1} GFLOP -> {:.0} GFLOP/s",
            gflop / (ms / 1e3)
        );
    }
}
