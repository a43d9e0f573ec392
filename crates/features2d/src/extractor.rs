use universal6d_core::RgbImage;

use crate::{FeatureMap, Features2dError};

/// A square (or rectangular) window of a source image, in pixels; it may
/// extend past the image borders (padding is black).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CropRect {
    /// Left column.
    pub x0: i64,
    /// Top row.
    pub y0: i64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl CropRect {
    /// The whole image.
    pub fn whole(image: &RgbImage) -> Self {
        Self {
            x0: 0,
            y0: 0,
            width: image.width(),
            height: image.height(),
        }
    }

    /// A square window of side `side` with top-left `(x0, y0)`.
    pub fn square(x0: i64, y0: i64, side: u32) -> Self {
        Self {
            x0,
            y0,
            width: side,
            height: side,
        }
    }
}

/// A dense feature backend.
///
/// Contract, so that any network can be plugged in:
/// * `extract` resamples `crop` (default: the whole image) to the backend's
///   input and returns a [`FeatureMap`] whose cells tile that input; the map
///   records the crop and input size, so every cell maps back to source
///   pixels ([`FeatureMap::cell_rect`]).
/// * Features need not be normalised; [`crate::fuse`] normalises per cell.
/// * Implementations are `Send + Sync` (shared across threads) and
///   deterministic for a given input.
/// * `extract_batch` may run several inputs through one forward pass; the
///   default calls `extract` in turn.
pub trait FeatureExtractor: Send + Sync {
    /// A short name of the backend (for logs and diagnostics).
    fn name(&self) -> &str;

    /// Features of `crop` of `image` (the whole image when `None`).
    ///
    /// # Errors
    /// [`Features2dError`] when the input is smaller than one patch or the
    /// backend fails.
    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<CropRect>,
    ) -> Result<FeatureMap, Features2dError>;

    /// Features of several inputs (default: one at a time).
    ///
    /// # Errors
    /// As [`FeatureExtractor::extract`].
    fn extract_batch(
        &self,
        inputs: &[(&RgbImage, Option<CropRect>)],
    ) -> Result<Vec<FeatureMap>, Features2dError> {
        inputs
            .iter()
            .map(|(img, crop)| self.extract(img, *crop))
            .collect()
    }
}

/// Bilinear resampling of `crop` of `image` to `out_w x out_h` (pixel
/// centres aligned, black outside the image).
///
/// # Errors
/// [`Features2dError::TooSmall`] for an empty crop or output.
pub fn resample_crop(
    image: &RgbImage,
    crop: CropRect,
    out_w: u32,
    out_h: u32,
) -> Result<RgbImage, Features2dError> {
    if crop.width == 0 || crop.height == 0 || out_w == 0 || out_h == 0 {
        return Err(Features2dError::TooSmall {
            what: "crop",
            width: crop.width,
            height: crop.height,
            patch: 1,
        });
    }
    let sx = f64::from(crop.width) / f64::from(out_w);
    let sy = f64::from(crop.height) / f64::from(out_h);
    let px = |x: i64, y: i64| -> [f32; 3] {
        if x < 0 || y < 0 {
            return [0.0; 3];
        }
        image
            .get(x as u32, y as u32)
            .map_or([0.0; 3], |p| p.map(f32::from))
    };
    Ok(RgbImage::from_fn(out_w, out_h, |u, v| {
        let x = crop.x0 as f64 + (f64::from(u) + 0.5) * sx - 0.5;
        let y = crop.y0 as f64 + (f64::from(v) + 0.5) * sy - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let (xi, yi) = (x0 as i64, y0 as i64);
        let (a, b, c, d) = (
            px(xi, yi),
            px(xi + 1, yi),
            px(xi, yi + 1),
            px(xi + 1, yi + 1),
        );
        std::array::from_fn(|k| {
            let top = a[k] * (1.0 - fx) + b[k] * fx;
            let bottom = c[k] * (1.0 - fx) + d[k] * fx;
            (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8
        })
    }))
}
