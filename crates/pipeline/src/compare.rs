//! Render-and-compare scoring of pose hypotheses.
//!
//! Feature matching leaves the azimuth of objects that are nearly symmetric
//! ambiguous (a mug's handle covers few cells). Each hypothesis is rendered
//! in a small square crop around the target and compared with the target's
//! mask and depth resampled into the same crop:
//!
//! `score = IoU(rendered mask, target mask) × agreement`, where `agreement`
//! is the share of pixels inside both masks with valid depth whose rendered
//! and observed depths differ by less than the tolerance.

use universal6d_core::{DepthImage, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_render::Renderer;

use crate::PipelineError;

/// The target's mask and depth resampled into the comparison crop.
#[derive(Debug, Clone)]
pub(crate) struct CompareTarget {
    intrinsics: Intrinsics,
    mask: Mask,
    depth: DepthImage,
}

/// Scores of one hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompareScore {
    /// IoU of the rendered and target masks in the comparison crop.
    pub iou: f64,
    /// Share of overlapping pixels whose depths agree.
    pub depth_agreement: f64,
}

impl CompareScore {
    /// `iou × depth_agreement`.
    pub fn score(&self) -> f64 {
        self.iou * self.depth_agreement
    }
}

impl CompareTarget {
    /// Nearest-pixel resampling of `mask` and the frame's depth into a
    /// `size x size` crop of the window `(x0, y0, side)`.
    pub(crate) fn new(
        frame: &RgbdFrame,
        mask: &Mask,
        window: (i64, i64, u32),
        size: u32,
    ) -> Result<Self, PipelineError> {
        let (x0, y0, side) = window;
        let intrinsics = frame
            .intrinsics()
            .crop_resize(x0, y0, side, side, size, size)?;
        let m = mask.resample_window(window, size, false);
        let depth = frame.depth().resample_window(window, size, 0.0);
        Ok(Self {
            intrinsics,
            mask: m,
            depth,
        })
    }

    /// Renders `mesh` at `pose` and compares it with the target.
    pub(crate) fn score(
        &self,
        renderer: &dyn Renderer,
        mesh: &Mesh,
        pose: &Sim3,
        tolerance: f64,
    ) -> Result<CompareScore, PipelineError> {
        let r = renderer.render(mesh, pose, &self.intrinsics)?;
        let iou = r.mask.iou(&self.mask)?;
        let (mut both, mut agree) = (0usize, 0usize);
        for ((rm, tm), (rd, td)) in r
            .mask
            .as_slice()
            .iter()
            .zip(self.mask.as_slice())
            .zip(r.depth.as_slice().iter().zip(self.depth.as_slice()))
        {
            if *rm && *tm && DepthImage::is_valid_depth(*td) {
                both += 1;
                agree += usize::from(f64::from((rd - td).abs()) < tolerance);
            }
        }
        Ok(CompareScore {
            iou,
            depth_agreement: if both == 0 {
                0.0
            } else {
                agree as f64 / both as f64
            },
        })
    }
}
