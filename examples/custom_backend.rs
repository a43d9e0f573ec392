//! Plugging your own feature network into universal6d: implement
//! `FeatureExtractor` (one method), and the rest of the stage — fusion,
//! PCA, cyclical-distance matching — works with it unchanged.
//!
//! `cargo run --release -p universal6d-examples --example custom_backend`

use std::process::ExitCode;

use universal6d_core::RgbImage;
use universal6d_correspond::{MatchConfig, match_cells};
use universal6d_features2d::{
    CropRect, DenseDescriptor, FeatureExtractor, FeatureMap, Features2dError, fuse, resample_crop,
};

/// A toy backend: the mean colour of each 16x16 patch of a 128x128
/// resampling of the crop. A real one would run a network here (for example
/// through `ort`, as `OnnxVit` does) and return its patch tokens.
struct PatchColour;

impl FeatureExtractor for PatchColour {
    fn name(&self) -> &str {
        "patch-colour"
    }

    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        let crop = crop.unwrap_or_else(|| CropRect::whole(image));
        let input = resample_crop(image, crop, 128, 128)?;
        let mut data = Vec::with_capacity(8 * 8 * 3);
        for gy in 0..8 {
            for gx in 0..8 {
                let mut sum = [0f32; 3];
                for y in 0..16 {
                    for x in 0..16 {
                        let p = input
                            .get(gx * 16 + x, gy * 16 + y)
                            .copied()
                            .unwrap_or([0; 3]);
                        sum.iter_mut()
                            .zip(p)
                            .for_each(|(s, c)| *s += f32::from(c) / 256.0);
                    }
                }
                data.extend_from_slice(&sum);
            }
        }
        FeatureMap::new(8, 8, 3, data, crop, 128)
    }
}

fn main() -> ExitCode {
    // A colourful test image and a shifted copy of it.
    let a = RgbImage::from_fn(256, 256, |u, v| {
        [(u % 256) as u8, (v % 256) as u8, ((u * v) % 251) as u8]
    });
    let b = RgbImage::from_fn(256, 256, |u, v| {
        a.get((u + 32) % 256, v).copied().unwrap_or([0; 3])
    });
    let run = || -> Result<(), Box<dyn std::error::Error>> {
        // Fuse the custom backend with the embedded descriptor (eq. 1, weights 0.7 / 0.3).
        // Both use the same 8x8 grid here because DenseDescriptor's patch is set to match.
        let dense = DenseDescriptor::new(128, 16);
        let fa = fuse(&[
            (&PatchColour.extract(&a, None)?, 0.7),
            (&dense.extract(&a, None)?, 0.3),
        ])?;
        let fb = fuse(&[
            (&PatchColour.extract(&b, None)?, 0.7),
            (&dense.extract(&b, None)?, 0.3),
        ])?;
        let all = vec![true; 64];
        let m = match_cells(&fa, &all, &fb, &all, &{
            let mut c = MatchConfig::default();
            c.m = 10;
            c
        })?;
        println!(
            "{} matches, confidence {:.3}",
            m.matches.len(),
            m.confidence
        );
        for c in m.matches.iter().take(5) {
            println!(
                "  target cell {:?} -> reference cell {:?} (cos {:.3}, cycle {:.1})",
                c.target, c.reference, c.similarity, c.cycle_distance
            );
        }
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
