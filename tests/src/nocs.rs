//! Ground truth of the NOCS sample frame from its coordinate map, and the
//! correspondence-precision check of issue 5.

use std::path::Path;

use nalgebra::Point3;
use universal6d_core::io::{
    instance_masks, load_depth, load_instance_ids, load_mesh, load_nocs_meta, load_rgb,
};
use universal6d_core::{Category, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_correspond::{MatchConfig, PairConfig, correspond_pair};
use universal6d_features2d::{CropRect, FeatureExtractor};
use universal6d_registration::{Correspondence, RansacConfig, Threshold, ransac_similarity};
use universal6d_render::{CpuRasterizer, Renderer, crop_intrinsics};

/// One annotated object of a NOCS frame with its ground truth.
#[derive(Debug, Clone)]
pub struct GtObject {
    /// Instance id in the mask.
    pub instance_id: u8,
    /// Category.
    pub category: Category,
    /// Model name.
    pub model: String,
    /// Instance mask.
    pub mask: Mask,
    /// NOCS (unit-diagonal object frame) to camera.
    pub pose: Sim3,
    /// Inlier fraction of the coord-map fit.
    pub fit_inliers: f64,
}

/// A NOCS frame: colour + depth + intrinsics, and its objects.
#[derive(Debug, Clone)]
pub struct GtFrame {
    /// The RGB-D frame.
    pub frame: RgbdFrame,
    /// Annotated objects (NOCS categories only).
    pub objects: Vec<GtObject>,
}

/// Loads `PREFIX_{color,depth,mask,coord}.png` and `PREFIX_meta.txt` and
/// recovers each object's pose the way NOCS made its ground truth: a
/// similarity fit (RANSAC + Umeyama) from the coordinate map's NOCS points
/// (`x = r, y = g, z = 1 − b`, minus 0.5) to the depth's camera points.
///
/// # Errors
/// Loader errors, or a message when a fit fails.
pub fn load_gt_frame(
    prefix: &Path,
    intrinsics: Intrinsics,
) -> Result<GtFrame, Box<dyn std::error::Error>> {
    let p = |s: &str| {
        prefix.with_file_name(format!(
            "{}_{s}",
            prefix.file_name().and_then(|f| f.to_str()).unwrap_or("")
        ))
    };
    let color = load_rgb(p("color.png"))?;
    let depth = load_depth(p("depth.png"), 0.001)?;
    let coord = load_rgb(p("coord.png"))?;
    let ids = load_instance_ids(p("mask.png"))?;
    let meta = load_nocs_meta(p("meta.txt"))?;
    let frame = RgbdFrame::new(color, depth, intrinsics)?;
    let masks = instance_masks(&ids);
    let mut objects = Vec::new();
    for inst in meta {
        let (Some(category), Some(mask)) = (inst.category.clone(), masks.get(&inst.instance_id))
        else {
            continue;
        };
        let mut corr = Vec::new();
        for (u, v, &m) in mask.enumerate() {
            let (Some(d), Some(c)) = (frame.depth().get(u, v), coord.get(u, v)) else {
                continue;
            };
            if !m || *d <= 0.0 {
                continue;
            }
            let n = Point3::new(
                f64::from(c[0]) / 255.0 - 0.5,
                f64::from(c[1]) / 255.0 - 0.5,
                (1.0 - f64::from(c[2]) / 255.0) - 0.5,
            );
            corr.push(Correspondence::new(
                n,
                frame.intrinsics().unproject_pixel(u, v, f64::from(*d)),
                1.0,
            ));
        }
        let cfg = RansacConfig {
            threshold: Threshold::Absolute(0.01),
            ..RansacConfig::default()
        };
        let r = ransac_similarity(&corr, &cfg)?;
        let pose = r
            .model
            .ok_or_else(|| format!("coord-map fit failed for instance {}", inst.instance_id))?;
        objects.push(GtObject {
            instance_id: inst.instance_id,
            category,
            model: inst.model,
            mask: mask.clone(),
            pose,
            fit_inliers: r.inliers.len() as f64 / corr.len().max(1) as f64,
        });
    }
    Ok(GtFrame { frame, objects })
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
    obj: &GtObject,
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
    let rendering = CpuRasterizer::default().render(reference, &obj.pose, &crop_k)?;
    let maps = extractor.extract_batch(&[(&target_img, Some(crop)), (&rendering.color, None)])?;
    let (tmap, rmap) = (&maps[0], &maps[1]);
    let pair = PairConfig {
        pca_dims: setup.pca_dims,
        matching: MatchConfig {
            m: setup.m,
            ..MatchConfig::default()
        },
        ..PairConfig::default()
    };
    let (matches, lifted) = correspond_pair(frame, &obj.mask, tmap, rmap, &rendering, &pair)?;
    let inv = obj.pose.inverse();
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

/// The Wild6D template of a category.
///
/// # Errors
/// Loader errors.
pub fn wild6d_template(
    data: &Path,
    category: &Category,
) -> Result<Mesh, universal6d_core::CoreError> {
    load_mesh(data.join(format!("reference/wild6d/{category}.obj")))
}

/// Metric bounding-box extents of a NOCS instance, from
/// `obj_models/real_train/<model>.txt` (its first line).
///
/// # Errors
/// When the file is missing or malformed.
pub fn instance_extents(
    data: &Path,
    model: &str,
) -> Result<nalgebra::Vector3<f64>, Box<dyn std::error::Error>> {
    let path = data.join(format!("nocs/obj_models/real_train/{model}.txt"));
    let txt = std::fs::read_to_string(&path)?;
    let e: Vec<f64> = txt
        .split_whitespace()
        .take(3)
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    match e.as_slice() {
        [x, y, z] => Ok(nalgebra::Vector3::new(*x, *y, *z)),
        _ => Err(format!("{}: expected three extents", path.display()).into()),
    }
}

impl GtObject {
    /// The ground truth for the NOCS metrics: the pose and the NOCS-frame box
    /// (metric extents over the GT scale).
    ///
    /// # Errors
    /// When the instance's extents file cannot be read.
    pub fn eval_pose(
        &self,
        data: &Path,
    ) -> Result<universal6d_eval::ObjectPose, Box<dyn std::error::Error>> {
        let e = instance_extents(data, &self.model)?;
        Ok(universal6d_eval::ObjectPose::new(
            self.category.clone(),
            self.pose,
            e / self.pose.scale,
        ))
    }
}
