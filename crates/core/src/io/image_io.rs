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

fn save_luma<P: image::Pixel + image::PixelWithColorType>(
    path: &Path,
    (w, h): (u32, u32),
    data: Vec<P::Subpixel>,
) -> Result<()>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let encode = |reason: String| CoreError::ImageEncode {
        path: path.to_path_buf(),
        reason,
    };
    let img = image::ImageBuffer::<P, Vec<P::Subpixel>>::from_raw(w, h, data)
        .ok_or_else(|| encode("buffer does not match the image size".into()))?;
    img.save(path).map_err(|e| encode(e.to_string()))
}

/// Saves a depth image (metres) as a 16-bit PNG of `raw = depth / depth_scale`
/// (the inverse of [`load_depth`]; 0.001 writes millimetres), rounded and
/// clamped to 0..=65535; invalid depth becomes 0.
///
/// # Errors
/// [`CoreError::InvalidSetting`] for a non-positive scale,
/// [`CoreError::ImageEncode`] when writing fails.
pub fn save_depth(depth: &DepthImage, path: impl AsRef<Path>, depth_scale: f64) -> Result<()> {
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(CoreError::InvalidSetting {
            name: "depth scale",
            value: depth_scale.to_string(),
            expected: "a positive number of metres per depth unit (0.001 for millimetres)",
        });
    }
    let data = depth
        .as_slice()
        .iter()
        .map(|z| {
            if DepthImage::is_valid_depth(*z) && *z > 0.0 {
                (f64::from(*z) / depth_scale).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    save_luma::<image::Luma<u16>>(path.as_ref(), depth.size(), data)
}

/// Saves an 8-bit single-channel image (an instance-id mask, as
/// [`crate::io::load_instance_ids`] reads it) as PNG.
///
/// # Errors
/// [`CoreError::ImageEncode`] when writing fails.
pub fn save_gray(img: &Image<u8>, path: impl AsRef<Path>) -> Result<()> {
    save_luma::<image::Luma<u8>>(path.as_ref(), img.size(), img.as_slice().to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_and_gray_images_round_trip() {
        let dir = std::env::temp_dir().join(format!("u6d_depth_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let depth = Image::from_vec(3, 1, vec![0.5004f32, 0.0, 70.0]).unwrap();
        let p = dir.join("d.png");
        save_depth(&depth, &p, 0.001).unwrap();
        // Millimetres, rounded; 0 stays invalid; beyond 65.535 m clamps.
        assert_eq!(
            load_depth(&p, 0.001).unwrap().as_slice(),
            &[0.5, 0.0, 65.535]
        );
        assert!(save_depth(&depth, &p, 0.0).is_err());
        let ids = Image::from_vec(2, 2, vec![0u8, 1, 2, 255]).unwrap();
        let g = dir.join("m.png");
        save_gray(&ids, &g).unwrap();
        assert_eq!(crate::io::load_instance_ids(&g).unwrap(), ids);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
