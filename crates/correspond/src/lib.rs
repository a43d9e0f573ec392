//! # universal6d-correspond — matching and lifting (paper 3.2)
//!
//! Given the (fused, PCA-reduced) feature maps of the target crop and of a
//! rendered reference view:
//!
//! * the score matrix of eq. 2, `S(p, q) = cos(F(I_t)_p, F(I_r)_q)`, over the
//!   foreground cells of both maps (one faer matrix product);
//! * the cyclical distance of eq. 3,
//!   `D_p = d(p, argmax_{p'} S(p', argmax_q S(p, q)))` — target cell to its
//!   best reference cell and back to the best target cell, L2 in grid
//!   units — and the `M` cells of smallest `D` (ties: higher similarity);
//!   the view's confidence is the mean similarity of the selected pairs;
//! * optionally mutual nearest neighbours instead ([`Selection::Mutual`]);
//! * [`lift`]: target cells to camera points through the depth (median of
//!   the valid depths in the cell), reference cells to object points through
//!   the rendering's object-coordinate map (median of the valid pixels).
//!
//! ## Example
//!
//! ```
//! use universal6d_correspond::{match_cells, MatchConfig};
//! use universal6d_features2d::{CropRect, FeatureMap};
//!
//! // Two 2x1 grids whose cells swap places: cell 0 matches cell 1 and back.
//! let crop = CropRect::square(0, 0, 28);
//! let t = FeatureMap::new(2, 1, 2, vec![1.0, 0.0, 0.0, 1.0], crop, 28)?;
//! let r = FeatureMap::new(2, 1, 2, vec![0.0, 1.0, 1.0, 0.0], crop, 28)?;
//! let m = match_cells(&t, &[true, true], &r, &[true, true], &MatchConfig::default())?;
//! assert_eq!(m.matches.len(), 2);
//! assert_eq!((m.matches[0].target, m.matches[0].reference), ((0, 0), (1, 0)));
//! assert!((m.confidence - 1.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod lift;
mod matching;
mod pair;

pub use lift::{Correspondence3d, LiftConfig, lift};
pub use matching::{CellMatch, MatchConfig, MatchResult, Selection, match_cells};
pub use pair::{PairConfig, correspond_pair};

/// Errors of matching and lifting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CorrespondError {
    /// The maps or masks disagree in shape.
    #[error("{0}")]
    Mismatch(String),
    /// A mask selects no cell.
    #[error("the {0} mask selects no foreground cell: check the mask and the crop")]
    EmptyMask(&'static str),
    /// No matched target cell has valid depth under the mask.
    #[error(
        "none of the {0} matched target cells has valid depth under the mask: check the depth image (0 or NaN = invalid) and its depth scale"
    )]
    NoValidDepth(usize),
    /// Errors of the feature maps.
    #[error(transparent)]
    Features(#[from] universal6d_features2d::Features2dError),
    /// Errors of the core types.
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
}

impl From<Correspondence3d> for universal6d_registration::Correspondence {
    fn from(c: Correspondence3d) -> Self {
        universal6d_registration::Correspondence::new(
            c.object_point,
            c.camera_point,
            c.similarity.max(0.0),
        )
    }
}
