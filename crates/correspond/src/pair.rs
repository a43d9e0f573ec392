use universal6d_core::{Mask, RgbdFrame};
use universal6d_features2d::{FeatureMap, joint_pca};
use universal6d_render::Rendering;

use crate::{
    CorrespondError, Correspondence3d, LiftConfig, MatchConfig, MatchResult, lift, match_cells,
};

/// Settings of [`correspond_pair`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct PairConfig {
    /// PCA dimensions of the joint reduction (0: no PCA).
    pub pca_dims: usize,
    /// Matching settings.
    pub matching: MatchConfig,
    /// Lifting settings.
    pub lifting: LiftConfig,
    /// Fraction of a cell's pixels that must be in a mask for the cell to count.
    pub min_cell_fraction: f64,
}

impl Default for PairConfig {
    fn default() -> Self {
        Self {
            pca_dims: 64,
            matching: MatchConfig::default(),
            lifting: LiftConfig::default(),
            min_cell_fraction: 0.5,
        }
    }
}

/// The whole per-pair step of the coarse stage: foreground cells of both
/// maps, joint PCA, cyclical matching and lifting to 3D (target through
/// `frame`'s depth under `mask`, reference through `rendering`'s object
/// coordinates).
///
/// # Errors
/// [`CorrespondError::EmptyMask`] when either side has no foreground cell,
/// and the errors of PCA, matching and lifting.
pub fn correspond_pair(
    frame: &RgbdFrame,
    mask: &Mask,
    target: &FeatureMap,
    reference: &FeatureMap,
    rendering: &Rendering,
    config: &PairConfig,
) -> Result<(MatchResult, Vec<Correspondence3d>), CorrespondError> {
    let tcells = target.downsample_mask(mask, config.min_cell_fraction);
    let rcells = reference.downsample_mask(&rendering.mask, config.min_cell_fraction);
    if !tcells.iter().any(|c| *c) {
        return Err(CorrespondError::EmptyMask("target"));
    }
    if !rcells.iter().any(|c| *c) {
        return Err(CorrespondError::EmptyMask("reference"));
    }
    let (tp, rp) = if config.pca_dims > 0 {
        joint_pca(target, &tcells, reference, &rcells, config.pca_dims)?
    } else {
        (target.clone(), reference.clone())
    };
    let matches = match_cells(&tp, &tcells, &rp, &rcells, &config.matching)?;
    let lifted = lift(
        &matches.matches,
        target,
        frame,
        mask,
        reference,
        rendering,
        &config.lifting,
    )?;
    Ok((matches, lifted))
}
