use crate::{CoreError, Intrinsics, Result};

/// A row-major image of `width x height` pixels of type `T`.
///
/// The named aliases [`RgbImage`], [`DepthImage`] and [`Mask`] are what the
/// pipeline exchanges; the generic type keeps their bookkeeping in one place.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<T> {
    width: u32,
    height: u32,
    data: Vec<T>,
}

/// 8-bit sRGB colour image.
pub type RgbImage = Image<[u8; 3]>;
/// Depth in metres along the camera `z` axis; `0` or `NaN` marks an invalid pixel.
pub type DepthImage = Image<f32>;
/// Binary object mask: `true` on the object.
pub type Mask = Image<bool>;

impl<T> Default for Image<T> {
    /// The empty (0x0) image.
    fn default() -> Self {
        Self {
            width: 0,
            height: 0,
            data: Vec::new(),
        }
    }
}

impl<T: Clone> Image<T> {
    /// An image filled with `value`.
    pub fn filled(width: u32, height: u32, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }
}

impl<T: Clone> Image<T> {
    /// The image with every pixel outside `mask` replaced by `fill` (for
    /// example the target's background blacked out before feature
    /// extraction).
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] when the mask size differs.
    pub fn masked(&self, mask: &Mask, fill: T) -> Result<Self> {
        self.check_same_size(mask, "mask vs image")?;
        Ok(Self {
            width: self.width,
            height: self.height,
            data: self
                .data
                .iter()
                .zip(&mask.data)
                .map(|(p, &m)| if m { p.clone() } else { fill.clone() })
                .collect(),
        })
    }

    /// Nearest-pixel resampling of the square window `(x0, y0, side)` (which
    /// may extend past the borders; outside pixels become `fill`) to
    /// `size x size`: output pixel `(i, j)` takes the source pixel under its
    /// centre. Pairs with `Intrinsics::crop_resize(x0, y0, side, side, size, size)`.
    ///
    /// ```
    /// use universal6d_core::Image;
    /// let img = Image::from_fn(4, 4, |u, v| u + 10 * v);
    /// let w = img.resample_window((2, 2, 4), 2, 99);
    /// assert_eq!(w.as_slice(), &[33, 99, 99, 99]); // source pixel (3, 3) under the first centre
    /// ```
    pub fn resample_window(&self, window: (i64, i64, u32), size: u32, fill: T) -> Self {
        Self::from_fn(size, size, |i, j| {
            self.window_source(window, size, i, j)
                .and_then(|(x, y)| self.get(x, y))
                .cloned()
                .unwrap_or_else(|| fill.clone())
        })
    }
}

impl<T> Image<T> {
    /// The source pixel under the centre of output pixel `(i, j)` of
    /// [`Image::resample_window`], `None` when it lies outside the image.
    fn window_source(
        &self,
        (x0, y0, side): (i64, i64, u32),
        size: u32,
        i: u32,
        j: u32,
    ) -> Option<(u32, u32)> {
        let scale = f64::from(side) / f64::from(size.max(1));
        let x = x0 + ((f64::from(i) + 0.5) * scale).floor() as i64;
        let y = y0 + ((f64::from(j) + 0.5) * scale).floor() as i64;
        let inside =
            (0..i64::from(self.width)).contains(&x) && (0..i64::from(self.height)).contains(&y);
        inside.then_some((x as u32, y as u32))
    }

    /// Which output pixels of [`Image::resample_window`] come from inside
    /// this image (the others take its `fill`).
    ///
    /// ```
    /// use universal6d_core::Image;
    /// let img = Image::from_fn(4, 4, |u, v| u + 10 * v);
    /// let inside = img.window_inside((2, 2, 4), 2);
    /// assert_eq!(inside.as_slice(), &[true, false, false, false]);
    /// ```
    pub fn window_inside(&self, window: (i64, i64, u32), size: u32) -> Mask {
        Image::from_fn(size, size, |i, j| {
            self.window_source(window, size, i, j).is_some()
        })
    }

    /// Wraps a row-major buffer.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] when `data.len() != width * height`.
    pub fn from_vec(width: u32, height: u32, data: Vec<T>) -> Result<Self> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(CoreError::SizeMismatch {
                what: "image buffer".into(),
                found: format!("{} pixels", data.len()),
                expected: format!("{width}x{height} = {expected} pixels"),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Builds an image from a function of the pixel coordinates `(u, v)`.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> T) -> Self {
        let mut data = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height {
            for u in 0..width {
                data.push(f(u, v));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The row-major pixel buffer.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }

    /// The mutable row-major pixel buffer.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the image, returning its buffer.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The pixel at column `u`, row `v`, or `None` outside the image.
    pub fn get(&self, u: u32, v: u32) -> Option<&T> {
        if u < self.width && v < self.height {
            self.data.get(v as usize * self.width as usize + u as usize)
        } else {
            None
        }
    }

    /// Mutable access to the pixel at `(u, v)`, or `None` outside the image.
    pub fn get_mut(&mut self, u: u32, v: u32) -> Option<&mut T> {
        if u < self.width && v < self.height {
            self.data
                .get_mut(v as usize * self.width as usize + u as usize)
        } else {
            None
        }
    }

    /// Applies `f` to every pixel.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Image<U> {
        Image {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(f).collect(),
        }
    }

    /// Iterates `(u, v, &pixel)` in row-major order.
    pub fn enumerate(&self) -> impl Iterator<Item = (u32, u32, &T)> {
        let w = self.width.max(1);
        self.data
            .iter()
            .enumerate()
            .map(move |(i, p)| ((i as u32) % w, (i as u32) / w, p))
    }

    fn check_same_size<U>(&self, other: &Image<U>, what: &str) -> Result<()> {
        if self.size() != other.size() {
            return Err(CoreError::SizeMismatch {
                what: what.into(),
                found: format!("{}x{}", other.width, other.height),
                expected: format!("{}x{}", self.width, self.height),
            });
        }
        Ok(())
    }
}

impl Image<f32> {
    /// Whether the depth at a pixel is usable (finite and positive).
    pub fn is_valid_depth(d: f32) -> bool {
        d.is_finite() && d > 0.0
    }
}

impl Image<bool> {
    /// Number of `true` pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Tight bounding box `(u_min, v_min, u_max_exclusive, v_max_exclusive)`
    /// of the `true` pixels, `None` for an empty mask.
    pub fn bounding_box(&self) -> Option<(u32, u32, u32, u32)> {
        let mut bb: Option<(u32, u32, u32, u32)> = None;
        for (u, v, &m) in self.enumerate() {
            if m {
                bb = Some(match bb {
                    None => (u, v, u + 1, v + 1),
                    Some((a, b, c, d)) => (a.min(u), b.min(v), c.max(u + 1), d.max(v + 1)),
                });
            }
        }
        bb
    }

    /// The mask grown (`r > 0`, dilation) or shrunk (`r < 0`, erosion) by
    /// `|r|` pixels with a square structuring element; pixels outside the
    /// image count as unset. Separable: two 1D passes of windowed counts
    /// (prefix sums), linear in the pixels for any radius.
    ///
    /// ```
    /// use universal6d_core::Mask;
    /// let m = Mask::from_fn(10, 10, |u, v| (3..6).contains(&u) && (3..6).contains(&v));
    /// assert_eq!(m.grown(1).count(), 25);
    /// assert_eq!(m.grown(-1).count(), 1);
    /// ```
    pub fn grown(&self, r: i32) -> Mask {
        if r == 0 {
            return self.clone();
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let k = r.unsigned_abs() as usize;
        let grow = r > 0;
        // Each 1D pass counts the set pixels of every window from prefix
        // sums: O(pixels) whatever the radius. A window is the pixels
        // lo..=hi clipped to the line; erosion needs the whole unclipped
        // window set (outside pixels count as unset).
        let decide = |count: u32, i: usize, len: usize| {
            if grow {
                count > 0
            } else {
                i >= k && i + k < len && count as usize == 2 * k + 1
            }
        };
        let mut rows = vec![false; w * h];
        let mut prefix = vec![0u32; w + 1];
        for v in 0..h {
            let line = &self.data[v * w..(v + 1) * w];
            for (u, b) in line.iter().enumerate() {
                prefix[u + 1] = prefix[u] + u32::from(*b);
            }
            for u in 0..w {
                let (lo, hi) = (u.saturating_sub(k), (u + k).min(w - 1));
                rows[v * w + u] = decide(prefix[hi + 1] - prefix[lo], u, w);
            }
        }
        // Columns: prefix sums over rows, kept row-major (cache friendly).
        let mut cols = vec![0u32; (h + 1) * w];
        for v in 0..h {
            for u in 0..w {
                cols[(v + 1) * w + u] = cols[v * w + u] + u32::from(rows[v * w + u]);
            }
        }
        let mut data = vec![false; w * h];
        for v in 0..h {
            let (lo, hi) = (v.saturating_sub(k), (v + k).min(h - 1));
            for u in 0..w {
                data[v * w + u] = decide(cols[(hi + 1) * w + u] - cols[lo * w + u], v, h);
            }
        }
        Mask {
            width: self.width,
            height: self.height,
            data,
        }
    }

    /// Intersection over union with another mask of the same size
    /// (`1.0` when both are empty).
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] for masks of different sizes.
    pub fn iou(&self, other: &Mask) -> Result<f64> {
        self.check_same_size(other, "mask IoU")?;
        let (mut inter, mut union) = (0usize, 0usize);
        for (&a, &b) in self.data.iter().zip(&other.data) {
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
        Ok(if union == 0 {
            1.0
        } else {
            inter as f64 / union as f64
        })
    }
}

/// One RGB-D frame: colour, registered depth and the camera that took them.
#[derive(Debug, Clone)]
pub struct RgbdFrame {
    color: RgbImage,
    depth: DepthImage,
    intrinsics: Intrinsics,
}

impl RgbdFrame {
    /// Bundles colour, depth and intrinsics after checking that all three
    /// agree in size.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] when colour, depth and intrinsics sizes
    /// differ; [`CoreError::InvalidIntrinsics`] for bad intrinsics.
    pub fn new(color: RgbImage, depth: DepthImage, intrinsics: Intrinsics) -> Result<Self> {
        intrinsics.validate()?;
        color.check_same_size(&depth, "depth image vs colour image")?;
        if color.size() != (intrinsics.width, intrinsics.height) {
            return Err(CoreError::SizeMismatch {
                what: "colour image vs intrinsics".into(),
                found: format!("{}x{}", color.width, color.height),
                expected: format!("{}x{}", intrinsics.width, intrinsics.height),
            });
        }
        Ok(Self {
            color,
            depth,
            intrinsics,
        })
    }

    /// The colour image.
    pub fn color(&self) -> &RgbImage {
        &self.color
    }

    /// The depth image (metres).
    pub fn depth(&self) -> &DepthImage {
        &self.depth
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Checks that a mask matches the frame in size.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] otherwise.
    pub fn check_mask(&self, mask: &Mask) -> Result<()> {
        self.color.check_same_size(mask, "mask vs frame")
    }

    /// The valid depths (metres) under `mask`, in pixel order.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] when the mask does not match the frame.
    pub fn masked_depths(&self, mask: &Mask) -> Result<Vec<f32>> {
        self.check_mask(mask)?;
        Ok(self
            .depth
            .as_slice()
            .iter()
            .zip(mask.as_slice())
            .filter(|(d, m)| **m && DepthImage::is_valid_depth(**d))
            .map(|(d, _)| *d)
            .collect())
    }

    /// Camera-frame points of the valid-depth pixels under `mask`.
    ///
    /// # Errors
    /// [`CoreError::SizeMismatch`] when the mask does not match the frame.
    pub fn masked_points(&self, mask: &Mask) -> Result<Vec<nalgebra::Point3<f64>>> {
        self.check_mask(mask)?;
        Ok(self
            .depth
            .enumerate()
            .zip(mask.as_slice())
            .filter(|((_, _, d), m)| **m && DepthImage::is_valid_depth(**d))
            .map(|((u, v, d), _)| self.intrinsics.unproject_pixel(u, v, f64::from(*d)))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The separable growth equals the direct square-window definition.
        #[test]
        fn grown_matches_the_window_definition(
            bits in (0.05f64..0.95).prop_flat_map(|p| proptest::collection::vec(prop::bool::weighted(p), 13 * 11)),
            r in -7i32..=7,
        ) {
            let m = Mask::from_vec(13, 11, bits).unwrap();
            let g = m.grown(r);
            let k = i64::from(r.abs());
            for (u, v, &got) in g.enumerate() {
                let window = (-k..=k).flat_map(|dv| (-k..=k).map(move |du| (du, dv))).map(|(du, dv)| {
                    let (x, y) = (i64::from(u) + du, i64::from(v) + dv);
                    x >= 0 && y >= 0 && m.get(x as u32, y as u32).copied().unwrap_or(false)
                });
                let want = if r >= 0 { window.clone().any(|b| b) } else { window.clone().all(|b| b) };
                let want = if r == 0 { *m.get(u, v).unwrap() } else { want };
                prop_assert_eq!(got, want, "pixel ({}, {}) r {}", u, v, r);
            }
        }
    }

    #[test]
    fn from_vec_checks_length() {
        let e = Image::from_vec(3, 2, vec![0u8; 5]).unwrap_err();
        assert!(matches!(e, CoreError::SizeMismatch { .. }));
        let img = Image::from_vec(3, 2, (0..6u8).collect()).unwrap();
        assert_eq!(img.get(2, 1), Some(&5));
        assert_eq!(img.get(3, 0), None);
    }

    #[test]
    fn mask_bbox_count_iou() {
        let m = Mask::from_fn(10, 8, |u, v| (2..5).contains(&u) && (3..7).contains(&v));
        assert_eq!(m.count(), 12);
        assert_eq!(m.bounding_box(), Some((2, 3, 5, 7)));
        let n = Mask::from_fn(10, 8, |u, v| (3..5).contains(&u) && (3..7).contains(&v));
        assert!((m.iou(&n).unwrap() - 8.0 / 12.0).abs() < 1e-12);
        assert_eq!(Mask::filled(4, 4, false).bounding_box(), None);
    }

    #[test]
    fn masked_replaces_the_outside() {
        let img = Image::from_vec(2, 2, vec![1u8, 2, 3, 4]).unwrap();
        let m = Mask::from_vec(2, 2, vec![true, false, false, true]).unwrap();
        assert_eq!(img.masked(&m, 0).unwrap().into_vec(), vec![1, 0, 0, 4]);
        assert!(img.masked(&Mask::filled(3, 2, true), 0).is_err());
    }

    #[test]
    fn frame_rejects_mismatched_sizes() {
        let k = Intrinsics::new(500.0, 500.0, 32.0, 24.0, 64, 48).unwrap();
        let e = RgbdFrame::new(
            RgbImage::filled(64, 48, [0; 3]),
            DepthImage::filled(64, 47, 1.0),
            k,
        )
        .unwrap_err();
        assert!(matches!(e, CoreError::SizeMismatch { .. }), "{e}");
        let e = RgbdFrame::new(
            RgbImage::filled(32, 48, [0; 3]),
            DepthImage::filled(32, 48, 1.0),
            k,
        )
        .unwrap_err();
        assert!(e.to_string().contains("intrinsics"), "{e}");
    }

    #[test]
    fn masked_points_skip_invalid_depth() {
        let k = Intrinsics::new(100.0, 100.0, 2.0, 2.0, 4, 4).unwrap();
        let mut depth = DepthImage::filled(4, 4, 1.0);
        *depth.get_mut(0, 0).unwrap() = 0.0;
        *depth.get_mut(1, 0).unwrap() = f32::NAN;
        let f = RgbdFrame::new(RgbImage::filled(4, 4, [0; 3]), depth, k).unwrap();
        let m = Mask::from_fn(4, 4, |_, v| v == 0);
        let pts = f.masked_points(&m).unwrap();
        assert_eq!(pts.len(), 2);
        assert!((pts[0].x - 0.005).abs() < 1e-12); // pixel (2,0): centre 2.5 - cx 2 = 0.5 px
    }
}
