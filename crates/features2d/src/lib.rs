//! # universal6d-features2d — dense 2D universal features
//!
//! Stage 3.1 of the method: dense features of the target crop and of each
//! rendered reference view, on a patch grid, fused across backends per the
//! paper's eq. 1
//!
//! ```text
//! F = (α_D1 ‖F_D1‖₂, α_D2 ‖F_D2‖₂, α_SD ‖F_SD‖₂)
//! ```
//!
//! (each backend's per-cell features L2-normalised, weighted, concatenated)
//! and reduced to 64 dimensions by a PCA fitted jointly on each
//! (target, reference) pair (appendix 1.2).
//!
//! * [`FeatureExtractor`] — the trait a backend implements: an image and an
//!   optional square crop in, a [`FeatureMap`] out (grid of cells, each with
//!   its footprint in source-image pixels).
//! * [`DenseDescriptor`] — the embedded backend that needs no weights: a
//!   **classical, non-semantic fallback** (gradient-orientation histograms at
//!   two scales plus colour statistics). It matches appearance, not meaning.
//! * [`fuse`] (eq. 1) and [`joint_pca`].
//!
//! ## Example: your own backend in a few lines
//!
//! ```
//! use universal6d_core::RgbImage;
//! use universal6d_features2d::{CropRect, FeatureExtractor, FeatureMap, Features2dError, resample_crop};
//!
//! /// Mean colour of 8x8 patches of a 64x64 resampled crop.
//! struct MeanColour;
//!
//! impl FeatureExtractor for MeanColour {
//!     fn name(&self) -> &str { "mean-colour" }
//!     fn extract(&self, image: &RgbImage, crop: Option<CropRect>) -> Result<FeatureMap, Features2dError> {
//!         let crop = crop.unwrap_or_else(|| CropRect::whole(image));
//!         let input = resample_crop(image, crop, 64, 64)?;
//!         let mut data = Vec::new();
//!         for gy in 0..8 {
//!             for gx in 0..8 {
//!                 let mut m = [0f32; 3];
//!                 for y in 0..8 { for x in 0..8 {
//!                     let p = input.get(gx * 8 + x, gy * 8 + y).copied().unwrap_or([0; 3]);
//!                     for k in 0..3 { m[k] += f32::from(p[k]) / 64.0; }
//!                 }}
//!                 data.extend_from_slice(&m);
//!             }
//!         }
//!         FeatureMap::new(8, 8, 3, data, crop, 64)
//!     }
//! }
//!
//! let img = RgbImage::filled(100, 80, [10, 20, 30]);
//! let map = MeanColour.extract(&img, None)?;
//! assert_eq!((map.grid_width(), map.grid_height(), map.channels()), (8, 8, 3));
//! # Ok::<(), Features2dError>(())
//! ```

mod dense;
mod error;
mod extractor;
mod feature_map;
mod fusion;
pub mod models;
pub mod onnx_prep;
#[cfg(feature = "onnx")]
mod onnx_vit;

pub use dense::DenseDescriptor;
pub use error::Features2dError;
pub use extractor::{CropRect, FeatureExtractor, resample_crop};
pub use feature_map::FeatureMap;
pub use fusion::{Pca, fuse, joint_pca};
#[cfg(feature = "onnx")]
pub use onnx_vit::{OnnxVit, OnnxVitConfig, onnx_environment};
