//! The NOCS sample frame, and the correspondence-precision check of issue 5.

use std::path::Path;

use universal6d_core::io::load_mesh;
use universal6d_core::{Category, Mesh, RgbdFrame};
use universal6d_correspond::{MatchConfig, PairConfig, correspond_pair};
use universal6d_eval::{NocsDataset, NocsFrame, NocsObject};
use universal6d_features2d::{CropRect, FeatureExtractor};
use universal6d_render::{CpuRasterizer, Renderer, crop_intrinsics};

/// The real NOCS sample frame (`nocs/real_train/scene_1/0000`) with its
/// ground truth from the coordinate map, through the dataset reader.
///
/// # Errors
/// Reader errors.
pub fn sample_frame(data: &Path) -> Result<NocsFrame, universal6d_eval::EvalError> {
    NocsDataset::open(&data.join("nocs"), "real_train")?.frame(0)
}

/// Precision of one object's correspondences.
#[derive(Debug, Clone, PartialEq)]
pub struct Precision {
    /// Correspondences after lifting.
    pub count: usize,
    /// Those whose object-coordinate error is under 0.1 of the diagonal.
    pub correct: usize,
    /// Median object-coordinate error (NOCS units, diagonal 1).
    pub median_error: f64,
    /// View confidence (mean similarity).
    pub confidence: f32,
}

impl Precision {
    /// `correct / count`.
    pub fn ratio(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.correct as f64 / self.count as f64
        }
    }
}

/// Settings of the precision check.
#[derive(Debug, Clone, Copy)]
pub struct PrecisionSetup {
    /// Side of the square crop fed to the extractor (its input size).
    pub crop_size: u32,
    /// Padding of the crop around the mask box.
    pub padding: f64,
    /// Black out the target's background before extraction.
    pub black_background: bool,
    /// PCA dimensions (0 = none).
    pub pca_dims: usize,
    /// Correspondences per pair.
    pub m: usize,
}

impl Default for PrecisionSetup {
    fn default() -> Self {
        Self {
            crop_size: 224,
            padding: 0.15,
            black_background: true,
            pca_dims: 64,
            m: 50,
        }
    }
}

/// The check of issue 5: the reference mesh rendered at the object's GT pose
/// in the target crop's framing; target = the object's crop of the real
/// image; precision = share of the selected correspondences whose target
/// point, mapped through the inverse GT pose, lies within 0.1 (of the unit
/// NOCS diagonal) of the matched reference point.
///
/// # Errors
/// Rendering, feature or matching errors.
pub fn correspondence_precision(
    frame: &RgbdFrame,
    obj: &NocsObject,
    reference: &Mesh,
    extractor: &dyn FeatureExtractor,
    setup: &PrecisionSetup,
) -> Result<Precision, Box<dyn std::error::Error>> {
    let bbox = obj.mask.bounding_box().ok_or("empty mask")?;
    let (crop_k, (x0, y0, side)) =
        crop_intrinsics(frame.intrinsics(), bbox, setup.padding, setup.crop_size)?;
    let crop = CropRect::square(x0, y0, side);
    let target_img = if setup.black_background {
        frame.color().masked(&obj.mask, [0; 3])?
    } else {
        frame.color().clone()
    };
    let rendering = CpuRasterizer::default().render(reference, &obj.gt.pose, &crop_k)?;
    let maps = extractor.extract_batch(&[(&target_img, Some(crop)), (&rendering.color, None)])?;
    let (tmap, rmap) = (&maps[0], &maps[1]);
    let pair = {
        let mut c = PairConfig::default();
        c.pca_dims = setup.pca_dims;
        c.matching = {
            let mut c = MatchConfig::default();
            c.m = setup.m;
            c
        };
        c
    };
    let (matches, lifted) = correspond_pair(frame, &obj.mask, tmap, rmap, &rendering, &pair)?;
    let inv = obj.gt.pose.inverse();
    let mut errors: Vec<f64> = lifted
        .iter()
        .map(|c| (inv.apply(&c.camera_point) - c.object_point).norm())
        .collect();
    let correct = errors.iter().filter(|e| **e < 0.1).count();
    errors.sort_by(f64::total_cmp);
    Ok(Precision {
        count: errors.len(),
        correct,
        median_error: errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN),
        confidence: matches.confidence,
    })
}

/// The Wild6D template of a category, normalised to the NOCS frame
/// (centred on its box, unit diagonal: the mug template's box is off
/// centre by its handle).
///
/// # Errors
/// Loader errors.
pub fn wild6d_template(
    data: &Path,
    category: &Category,
) -> Result<Mesh, universal6d_core::CoreError> {
    Ok(
        load_mesh(data.join(format!("reference/wild6d/{category}.obj")))?
            .normalized()?
            .0,
    )
}
