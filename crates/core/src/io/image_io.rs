use std::path::Path;

use image::{DynamicImage, ImageReader};

use crate::{CoreError, DepthImage, Image, Result, RgbImage};

pub(crate) fn decode(path: &Path) -> Result<DynamicImage> {
    let reader = ImageReader::open(path).map_err(|source| CoreError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = reader
        .with_guessed_format()
        .map_err(|source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    reader.decode().map_err(|e| CoreError::ImageDecode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

pub(crate) fn from_dynamic_rgb(img: &DynamicImage) -> RgbImage {
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    let data: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    Image::from_vec(w, h, data).unwrap_or_else(|_| Image::filled(w, h, [0; 3]))
}

/// Loads a colour image (PNG or JPEG, any channel layout) as 8-bit RGB.
///
/// # Errors
/// [`CoreError::Io`] when the file cannot be read, [`CoreError::ImageDecode`]
/// when it is truncated or not an image.
pub fn load_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    Ok(from_dynamic_rgb(&decode(path.as_ref())?))
}

/// Saves an RGB image; the format follows the extension (`.png`, `.jpg`).
///
/// # Errors
/// [`CoreError::ImageEncode`] when writing fails.
pub fn save_rgb(img: &RgbImage, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    let raw: Vec<u8> = img.as_slice().iter().flatten().copied().collect();
    let buf = image::RgbImage::from_raw(img.width(), img.height(), raw).ok_or_else(|| {
        CoreError::ImageEncode {
            path: path.to_path_buf(),
            reason: "buffer does not match the image size".into(),
        }
    })?;
    buf.save(path).map_err(|e| CoreError::ImageEncode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Loads a depth image and converts it to metres: `depth_m = raw * depth_scale`
/// (NOCS and most RGB-D sensors store millimetres: `depth_scale = 0.001`).
///
/// Accepted encodings: 16-bit single-channel PNG (the common one), and the
/// NOCS CAMERA25 8-bit RGB(A) encoding `raw = 256 * G + R`. A raw value of 0
/// becomes 0 (invalid).
///
/// # Errors
/// [`CoreError::Io`]/[`CoreError::ImageDecode`] for unreadable files,
/// [`CoreError::ImageFormat`] for other pixel formats (for example an 8-bit
/// grey PNG, which cannot hold millimetre depth) or a non-positive scale.
pub fn load_depth(path: impl AsRef<Path>, depth_scale: f32) -> Result<DepthImage> {
    let path = path.as_ref();
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(CoreError::InvalidSetting {
            name: "depth scale",
            value: depth_scale.to_string(),
            expected: "a positive number of metres per depth unit (0.001 for millimetres)",
        });
    }
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    let data: Vec<f32> = match &img {
        DynamicImage::ImageLuma16(g) => g
            .pixels()
            .map(|p| f32::from(p.0[0]) * depth_scale)
            .collect(),
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => img
            .to_rgb8()
            .pixels()
            .map(|p| (256.0 * f32::from(p.0[1]) + f32::from(p.0[0])) * depth_scale)
            .collect(),
        other => {
            return Err(CoreError::ImageFormat {
                path: path.to_path_buf(),
                found: format!("{:?}", other.color()),
                expected:
                    "expected a 16-bit single-channel depth PNG (or the NOCS 8-bit RGB encoding)"
                        .into(),
            });
        }
    };
    Image::from_vec(w, h, data)
}
