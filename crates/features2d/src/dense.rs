use rayon::prelude::*;
use universal6d_core::RgbImage;

use crate::{CropRect, FeatureExtractor, FeatureMap, Features2dError, resample_crop};

/// Orientation bins (unsigned gradients, 0..π).
const BINS: usize = 8;

/// The embedded dense descriptor: a **classical, non-semantic fallback**
/// that needs no weights.
///
/// Per cell of a `patch x patch` grid over the resampled crop:
/// * 32 values: unsigned gradient-orientation histograms (8 bins, linear
///   bin interpolation, magnitude-weighted) of the cell's 2x2 sub-cells;
/// * 32 values: the same over the 3x3-cell neighbourhood (split 2x2), for
///   context;
/// * 3 values: mean chromaticity (r, g) and brightness contrast.
///
/// Each block is L2-normalised and weighted (1, 1, 0.5). It matches local
/// shape and appearance, which helps when reference and target look alike;
/// it carries no semantics, so expect it to lose to DINOv2 across instances.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct DenseDescriptor {
    /// Side of the square input the crop is resampled to (pixels).
    pub input_size: u32,
    /// Cell side (pixels of the input): 14 gives the same grid as ViT-S/14.
    pub patch: u32,
}

impl DenseDescriptor {
    /// A descriptor resampling crops to `input_size` pixels with `patch`-pixel cells.
    pub const fn new(input_size: u32, patch: u32) -> Self {
        Self { input_size, patch }
    }
}

impl Default for DenseDescriptor {
    fn default() -> Self {
        Self {
            input_size: 224,
            patch: 14,
        }
    }
}

/// Per-pixel orientation histograms' inputs: (bin, weight) pairs for the two
/// neighbouring bins.
fn gradients(img: &RgbImage) -> Vec<[(u8, f32); 2]> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let grey = |x: i64, y: i64| {
        let (x, y) = (x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32);
        img.get(x, y).map_or(0.0, |p| {
            0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])
        })
    };
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let gx = grey(x + 1, y) - grey(x - 1, y);
            let gy = grey(x, y + 1) - grey(x, y - 1);
            let mag = (gx * gx + gy * gy).sqrt();
            let theta = gy.atan2(gx).rem_euclid(std::f32::consts::PI);
            let pos = theta / std::f32::consts::PI * BINS as f32 - 0.5;
            let b0 = pos.floor();
            let f = pos - b0;
            let i0 = (b0 as i64).rem_euclid(BINS as i64) as u8;
            let i1 = ((b0 as i64 + 1).rem_euclid(BINS as i64)) as u8;
            out.push([(i0, mag * (1.0 - f)), (i1, mag * f)]);
        }
    }
    out
}

fn normalize(v: &mut [f32], weight: f32) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        v.iter_mut().for_each(|x| *x *= weight / n);
    }
}

impl FeatureExtractor for DenseDescriptor {
    fn name(&self) -> &str {
        "dense-descriptor"
    }

    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        let crop = crop.unwrap_or_else(|| CropRect::whole(image));
        if self.patch < 2 || self.input_size < self.patch {
            return Err(Features2dError::TooSmall {
                what: "descriptor input",
                width: self.input_size,
                height: self.input_size,
                patch: self.patch,
            });
        }
        if crop.width < self.patch || crop.height < self.patch {
            return Err(Features2dError::TooSmall {
                what: "crop",
                width: crop.width,
                height: crop.height,
                patch: self.patch,
            });
        }
        let input = resample_crop(image, crop, self.input_size, self.input_size)?;
        let g = gradients(&input);
        let (n, p) = ((self.input_size / self.patch) as usize, self.patch as usize);
        let size = self.input_size as usize;
        let hist = |x0: i64, y0: i64, side: i64| -> [f32; BINS] {
            let mut hst = [0f32; BINS];
            for y in y0.max(0)..(y0 + side).min(size as i64) {
                for x in x0.max(0)..(x0 + side).min(size as i64) {
                    if let Some(px) = g.get(y as usize * size + x as usize) {
                        for (b, wgt) in px {
                            hst[*b as usize] += wgt;
                        }
                    }
                }
            }
            hst
        };
        let dims = 4 * BINS + 4 * BINS + 3;
        let cells: Vec<Vec<f32>> = (0..n * n)
            .into_par_iter()
            .map(|c| {
                let (gx, gy) = ((c % n) as i64, (c / n) as i64);
                let (x0, y0, ps) = (gx * p as i64, gy * p as i64, p as i64);
                let mut f = Vec::with_capacity(dims);
                let half = ps / 2;
                for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                    f.extend_from_slice(&hist(x0 + dx, y0 + dy, ps - half));
                }
                normalize(&mut f[..4 * BINS], 1.0);
                let ctx = 3 * ps / 2;
                let start = f.len();
                for (dx, dy) in [
                    (-ps, -ps),
                    (-ps + ctx, -ps),
                    (-ps, -ps + ctx),
                    (-ps + ctx, -ps + ctx),
                ] {
                    f.extend_from_slice(&hist(x0 + dx, y0 + dy, ctx));
                }
                normalize(&mut f[start..], 1.0);
                let (mut rgb, mut lum2, mut cnt) = ([0f32; 3], 0f32, 0f32);
                for y in y0..y0 + ps {
                    for x in x0..x0 + ps {
                        if let Some(q) = input.get(x as u32, y as u32) {
                            let q = q.map(f32::from);
                            rgb.iter_mut().zip(q).for_each(|(a, b)| *a += b);
                            lum2 += (q[0] + q[1] + q[2]).powi(2);
                            cnt += 1.0;
                        }
                    }
                }
                let s = (rgb[0] + rgb[1] + rgb[2]).max(1e-3);
                let mean_l = s / cnt.max(1.0);
                let contrast = (lum2 / cnt.max(1.0) - mean_l * mean_l).max(0.0).sqrt() / 765.0;
                let start = f.len();
                f.extend_from_slice(&[rgb[0] / s, rgb[1] / s, contrast]);
                normalize(&mut f[start..], 0.5);
                f
            })
            .collect();
        FeatureMap::new(n, n, dims, cells.concat(), crop, self.input_size)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_and_dimensions() {
        let img = RgbImage::from_fn(300, 200, |u, v| [(u % 256) as u8, (v % 256) as u8, 7]);
        let m = DenseDescriptor::default()
            .extract(&img, Some(CropRect::square(50, 20, 150)))
            .unwrap();
        assert_eq!(
            (m.grid_width(), m.grid_height(), m.channels()),
            (16, 16, 67)
        );
        assert_eq!(m.cell_rect(0, 0).0, 50.0);
        assert!((m.stride().0 - 150.0 / 16.0).abs() < 1e-12);
        // Blocks are normalised: the histogram block has unit norm where gradients exist.
        let f = m.feature(8, 8).unwrap();
        let n: f32 = f[..32].iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "{n}");
    }

    #[test]
    fn rotating_the_image_rotates_the_histogram() {
        // A vertical edge has horizontal gradients (bin 0 or 7); a horizontal edge vertical ones (bins 3/4).
        let vert = RgbImage::from_fn(224, 224, |u, _| if u < 112 { [0; 3] } else { [255; 3] });
        let hor = RgbImage::from_fn(224, 224, |_, v| if v < 112 { [0; 3] } else { [255; 3] });
        let d = DenseDescriptor::default();
        let (a, b) = (
            d.extract(&vert, None).unwrap(),
            d.extract(&hor, None).unwrap(),
        );
        let fa = a.feature(8, 5).unwrap();
        let fb = b.feature(5, 8).unwrap();
        let peak = |f: &[f32]| {
            (0..8)
                .max_by(|&i, &j| (f[i] + f[8 + i]).total_cmp(&(f[j] + f[8 + j])))
                .unwrap()
        };
        assert!([0, 7].contains(&peak(fa)), "{:?}", &fa[..16]);
        assert!([3, 4].contains(&peak(fb)), "{:?}", &fb[..16]);
    }

    #[test]
    fn too_small_inputs_are_errors() {
        let img = RgbImage::filled(10, 10, [0; 3]);
        let d = DenseDescriptor {
            input_size: 8,
            patch: 14,
        };
        assert!(matches!(
            d.extract(&img, None),
            Err(Features2dError::TooSmall { .. })
        ));
        assert!(
            DenseDescriptor::default()
                .extract(&img, Some(CropRect::square(0, 0, 0)))
                .is_err()
        );
    }
}
