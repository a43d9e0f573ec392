use nalgebra::Point3;
use universal6d_core::{DepthImage, Mask, RgbdFrame, median};
use universal6d_features2d::FeatureMap;
use universal6d_render::Rendering;

use crate::{CellMatch, CorrespondError};

/// A correspondence lifted to 3D: a point on the reference model (object
/// frame) and the target point it matched (camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence3d {
    /// Reference point, object coordinates.
    pub object_point: Point3<f64>,
    /// Target point, camera coordinates (metres).
    pub camera_point: Point3<f64>,
    /// Cosine similarity of the match.
    pub similarity: f64,
}

/// Lifting settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct LiftConfig {
    /// Fewest valid pixels (masked with valid depth, or covered in the
    /// rendering) a cell needs; cells with fewer are dropped.
    pub min_valid_pixels: usize,
}

impl Default for LiftConfig {
    fn default() -> Self {
        Self {
            min_valid_pixels: 3,
        }
    }
}

/// Integer pixels whose centres fall in a cell's footprint.
fn footprint(map: &FeatureMap, cell: (usize, usize)) -> impl Iterator<Item = (i64, i64)> {
    let (x0, y0, x1, y1) = map.cell_rect(cell.0, cell.1);
    let (u0, u1) = ((x0 - 0.5).ceil() as i64, (x1 - 0.5).ceil() as i64);
    let (v0, v1) = ((y0 - 0.5).ceil() as i64, (y1 - 0.5).ceil() as i64);
    (v0..v1).flat_map(move |v| (u0..u1).map(move |u| (u, v)))
}

/// Lifts cell matches to 3D.
///
/// Target side: the cell's footprint in the frame, pixels inside `mask`
/// with valid depth, their median depth, and the cell centre unprojected at
/// that depth. Reference side: the component-wise median of the object
/// coordinates of the covered pixels in the cell's footprint in
/// `rendering`. Matches with too few valid pixels on either side are
/// dropped.
///
/// # Errors
/// [`CorrespondError::Core`] when the mask does not match the frame,
/// [`CorrespondError::NoValidDepth`] when no matched target cell has any
/// valid depth (an all-invalid depth image, or a wrong depth scale).
pub fn lift(
    matches: &[CellMatch],
    target_map: &FeatureMap,
    frame: &RgbdFrame,
    mask: &Mask,
    reference_map: &FeatureMap,
    rendering: &Rendering,
    config: &LiftConfig,
) -> Result<Vec<Correspondence3d>, CorrespondError> {
    frame.check_mask(mask)?;
    let k = frame.intrinsics();
    let mut out = Vec::with_capacity(matches.len());
    let mut any_depth = false;
    for m in matches {
        let mut depths: Vec<f64> = footprint(target_map, m.target)
            .filter(|&(u, v)| u >= 0 && v >= 0)
            .filter(|&(u, v)| mask.get(u as u32, v as u32).copied().unwrap_or(false))
            .filter_map(|(u, v)| frame.depth().get(u as u32, v as u32).copied())
            .filter(|d| DepthImage::is_valid_depth(*d))
            .map(f64::from)
            .collect();
        any_depth |= !depths.is_empty();
        if depths.len() < config.min_valid_pixels {
            continue;
        }
        let Some(z) = median(&mut depths) else {
            continue;
        };
        let (cx, cy) = target_map.cell_center(m.target.0, m.target.1);
        let camera_point = k.unproject(cx, cy, z);
        let mut coords: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for (u, v) in footprint(reference_map, m.reference) {
            if u < 0 || v < 0 {
                continue;
            }
            if let Some(o) = rendering.object_coords.get(u as u32, v as u32)
                && o[0].is_finite()
            {
                for (c, val) in coords.iter_mut().zip(o) {
                    c.push(f64::from(*val));
                }
            }
        }
        if coords[0].len() < config.min_valid_pixels {
            continue;
        }
        let [Some(x), Some(y), Some(zz)] = coords.each_mut().map(|c| median(c)) else {
            continue;
        };
        out.push(Correspondence3d {
            object_point: Point3::new(x, y, zz),
            camera_point,
            similarity: f64::from(m.similarity),
        });
    }
    if !matches.is_empty() && !any_depth {
        return Err(CorrespondError::NoValidDepth(matches.len()));
    }
    Ok(out)
}
