use crate::{CropRect, Features2dError};

/// Dense features on a grid of cells, row-major `[grid_h][grid_w][channels]`.
///
/// Each cell covers a square of the backend's input; [`FeatureMap::cell_rect`]
/// maps it back to continuous source-image pixel coordinates through the crop
/// the input was resampled from.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    grid_w: usize,
    grid_h: usize,
    channels: usize,
    data: Vec<f32>,
    crop: CropRect,
    input_size: u32,
}

impl FeatureMap {
    /// Wraps features computed on a square `input_size x input_size` resampling
    /// of `crop`.
    ///
    /// # Errors
    /// [`Features2dError::BadShape`] when `data.len() != grid_w * grid_h * channels`
    /// or a dimension is zero.
    pub fn new(
        grid_w: usize,
        grid_h: usize,
        channels: usize,
        data: Vec<f32>,
        crop: CropRect,
        input_size: u32,
    ) -> Result<Self, Features2dError> {
        let expected = grid_w * grid_h * channels;
        if data.len() != expected || expected == 0 || input_size == 0 {
            return Err(Features2dError::BadShape {
                found: data.len(),
                expected,
                grid: format!("{grid_w}x{grid_h}x{channels}"),
            });
        }
        Ok(Self {
            grid_w,
            grid_h,
            channels,
            data,
            crop,
            input_size,
        })
    }

    /// Cells per row.
    pub fn grid_width(&self) -> usize {
        self.grid_w
    }

    /// Cells per column.
    pub fn grid_height(&self) -> usize {
        self.grid_h
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.grid_w * self.grid_h
    }

    /// Feature dimension.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The crop of the source image the features describe.
    pub fn crop(&self) -> CropRect {
        self.crop
    }

    /// Side of the backend's square input in pixels.
    pub fn input_size(&self) -> u32 {
        self.input_size
    }

    /// All features, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Features of cell `(gx, gy)`.
    pub fn feature(&self, gx: usize, gy: usize) -> Option<&[f32]> {
        if gx >= self.grid_w || gy >= self.grid_h {
            return None;
        }
        let i = (gy * self.grid_w + gx) * self.channels;
        self.data.get(i..i + self.channels)
    }

    /// Features of cell index `i` (row-major).
    pub fn feature_at(&self, i: usize) -> Option<&[f32]> {
        self.data.get(i * self.channels..(i + 1) * self.channels)
    }

    /// Source-image pixels per cell along each axis.
    pub fn stride(&self) -> (f64, f64) {
        (
            f64::from(self.crop.width) / self.grid_w as f64,
            f64::from(self.crop.height) / self.grid_h as f64,
        )
    }

    /// Footprint of cell `(gx, gy)` in continuous source-image coordinates:
    /// `(x0, y0, x1, y1)`.
    pub fn cell_rect(&self, gx: usize, gy: usize) -> (f64, f64, f64, f64) {
        let (sx, sy) = self.stride();
        let x0 = self.crop.x0 as f64 + gx as f64 * sx;
        let y0 = self.crop.y0 as f64 + gy as f64 * sy;
        (x0, y0, x0 + sx, y0 + sy)
    }

    /// Centre of cell `(gx, gy)` in continuous source-image coordinates.
    pub fn cell_center(&self, gx: usize, gy: usize) -> (f64, f64) {
        let (x0, y0, x1, y1) = self.cell_rect(gx, gy);
        ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
    }

    /// A copy with every cell's feature L2-normalised (zero cells stay zero).
    pub fn normalized(&self) -> FeatureMap {
        let mut out = self.clone();
        for f in out.data.chunks_mut(self.channels) {
            let n = f.iter().map(|v| v * v).sum::<f32>().sqrt();
            if n > 0.0 {
                f.iter_mut().for_each(|v| *v /= n);
            }
        }
        out
    }

    /// The same grid with new features of `channels` per cell.
    pub(crate) fn with_data(
        &self,
        channels: usize,
        data: Vec<f32>,
    ) -> Result<FeatureMap, Features2dError> {
        FeatureMap::new(
            self.grid_w,
            self.grid_h,
            channels,
            data,
            self.crop,
            self.input_size,
        )
    }

    /// Which cells are foreground: a cell counts when at least `min_fraction`
    /// of the source pixels whose centres fall in its footprint are set in
    /// `mask` (pixels outside the image count as background).
    pub fn downsample_mask(&self, mask: &universal6d_core::Mask, min_fraction: f64) -> Vec<bool> {
        let mut out = Vec::with_capacity(self.cells());
        for gy in 0..self.grid_h {
            for gx in 0..self.grid_w {
                let (x0, y0, x1, y1) = self.cell_rect(gx, gy);
                let (u0, u1) = ((x0 - 0.5).ceil() as i64, (x1 - 0.5).ceil() as i64);
                let (v0, v1) = ((y0 - 0.5).ceil() as i64, (y1 - 0.5).ceil() as i64);
                let (mut on, mut total) = (0usize, 0usize);
                for v in v0..v1 {
                    for u in u0..u1 {
                        total += 1;
                        let inside = u >= 0
                            && v >= 0
                            && mask.get(u as u32, v as u32).copied().unwrap_or(false);
                        on += usize::from(inside);
                    }
                }
                out.push(total > 0 && on as f64 >= min_fraction * total as f64);
            }
        }
        out
    }
}
