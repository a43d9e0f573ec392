//! The NOCS / REAL275 / CAMERA25 dataset reader.
//!
//! Layout (NOCS' own, or the flattened one of the sample data):
//! `<root>/<split dir>/<scene>/<frame>_{color,depth,mask,coord}.png` and
//! `<frame>_meta.txt`, with `<split dir>` one of `real_test`, `real/test`,
//! `real_train`, `real/train`, `camera_val`, `camera/val`, `val`. Ground truth
//! comes from `<root>/gts/<split>/results_<split>_<scene>_<frame>.pkl` when it
//! exists (matched to the instance masks by class and box), otherwise from
//! the coordinate map, the way NOCS made it: a similarity fit (RANSAC +
//! Umeyama) from the NOCS points (`x = r, y = g, z = 1 − b`, minus 0.5) to
//! the depth's camera points; the box then comes from
//! `<root>/obj_models/<split>/<model>.txt` (metric extents) when present,
//! else from the fitted NOCS points' extent.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use universal6d_core::io::{
    instance_masks, load_depth, load_instance_ids, load_nocs_meta, load_rgb,
};
use universal6d_core::{Category, Intrinsics, Mask, RgbdFrame};
use universal6d_registration::{Correspondence, RansacConfig, Threshold, ransac_similarity};

use crate::pickle::load_gt_pickle;
use crate::{EvalError, ObjectPose};

/// Where an object's ground truth came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GtSource {
    /// A NOCS GT pickle.
    Pickle,
    /// A similarity fit to the coordinate map.
    CoordMap,
}

/// Coord-map pixels beyond a mug's body from which its handle counts as
/// visible (ground truth from the coord map only; pickles carry the flag).
pub const HANDLE_VISIBLE_PX: usize = 30;

/// One annotated object of a NOCS frame.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct NocsObject {
    /// Instance id in the mask image.
    pub instance_id: u8,
    /// Category.
    pub category: Category,
    /// Model name from the meta file.
    pub model: String,
    /// Instance mask.
    pub mask: Mask,
    /// Ground truth (NOCS frame to camera, NOCS-frame extents).
    pub gt: ObjectPose,
    /// Where `gt` came from.
    pub source: GtSource,
    /// Inlier share of the coord-map fit (1 for pickles).
    pub fit_inliers: f64,
}

/// One NOCS frame with its objects.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct NocsFrame {
    /// `<scene>/<frame>`, e.g. `scene_1/0000`.
    pub id: String,
    /// Colour, depth (metres) and intrinsics.
    pub frame: RgbdFrame,
    /// Objects of the six NOCS categories with ground truth.
    pub objects: Vec<NocsObject>,
    /// Objects of the six categories that could not be evaluated, and why
    /// (listed in `meta.txt` or the GT pickle but absent from the mask).
    pub skipped: Vec<Skipped>,
}

/// An object [`load_frame`] could not evaluate.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct Skipped {
    /// Its instance id in `meta.txt` (`None` for a GT-pickle entry that
    /// matched no instance).
    pub instance_id: Option<u8>,
    /// Its category.
    pub category: Category,
    /// Why.
    pub reason: String,
}

/// The instances of `meta` of a NOCS category without a pixel in the mask.
fn absent_from_mask(
    meta: &[universal6d_core::io::NocsInstance],
    masks: &std::collections::BTreeMap<u8, Mask>,
) -> Vec<Skipped> {
    meta.iter()
        .filter_map(|m| {
            let category = m.category.clone()?;
            (!masks.contains_key(&m.instance_id)).then(|| Skipped {
                instance_id: Some(m.instance_id),
                category,
                reason: format!(
                    "instance {} is listed in meta.txt but has no pixel in mask.png",
                    m.instance_id
                ),
            })
        })
        .collect()
}

/// A split of a NOCS-layout dataset: its frames, loaded on demand.
#[derive(Debug, Clone)]
pub struct NocsDataset {
    root: PathBuf,
    split: String,
    dir: PathBuf,
    prefixes: Vec<PathBuf>,
    intrinsics: Intrinsics,
}

fn split_dirs(split: &str) -> Vec<String> {
    let mut v = vec![split.to_string()];
    match split {
        "real_test" => v.push("real/test".into()),
        "real_train" => v.push("real/train".into()),
        "val" => v.extend(["camera_val".into(), "camera/val".into()]),
        "train" => v.extend(["camera_train".into(), "camera/train".into()]),
        _ => {}
    }
    v
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
    move |source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl NocsDataset {
    /// Opens `split` (`real_test`, `real_train`, `val`, ...) under `root`:
    /// finds its folder and lists every `*_color.png` (sorted). Real splits
    /// use the REAL275 intrinsics, the others CAMERA25's.
    ///
    /// # Errors
    /// [`EvalError::Missing`] when no folder of the split exists or it holds
    /// no frames.
    pub fn open(root: &Path, split: &str) -> Result<Self, EvalError> {
        let candidates = split_dirs(split);
        let dir = candidates
            .iter()
            .map(|d| root.join(d))
            .find(|p| p.is_dir())
            .ok_or_else(|| EvalError::Missing {
                path: root.join(split),
                hint: format!(
                    "no split folder; looked for {} under {}",
                    candidates.join(", "),
                    root.display()
                ),
            })?;
        let mut prefixes = Vec::new();
        for scene in std::fs::read_dir(&dir).map_err(io_err(&dir))? {
            let scene = scene.map_err(io_err(&dir))?.path();
            if !scene.is_dir() {
                continue;
            }
            for f in std::fs::read_dir(&scene).map_err(io_err(&scene))? {
                let f = f.map_err(io_err(&scene))?.path();
                let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
                if let Some(stem) = name.strip_suffix("_color.png") {
                    prefixes.push(scene.join(stem));
                }
            }
        }
        prefixes.sort();
        if prefixes.is_empty() {
            return Err(EvalError::Missing {
                path: dir,
                hint: "no <scene>/<frame>_color.png files in the split folder".into(),
            });
        }
        let intrinsics = if split.starts_with("real") {
            Intrinsics::real275()
        } else {
            Intrinsics::camera25()
        };
        Ok(Self {
            root: root.to_path_buf(),
            split: split.to_string(),
            dir,
            prefixes,
            intrinsics,
        })
    }

    /// The instance mesh of `model` (a meta file's model name):
    /// `<root>/obj_models/<split>/<model>.obj`, metric for REAL275.
    pub fn model_path(&self, model: &str) -> PathBuf {
        self.root
            .join("obj_models")
            .join(&self.split)
            .join(format!("{model}.obj"))
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.prefixes.len()
    }

    /// Whether the split has no frames (never true after [`NocsDataset::open`]).
    pub fn is_empty(&self) -> bool {
        self.prefixes.is_empty()
    }

    /// The split folder found.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Loads frame `i` with its ground truth.
    ///
    /// # Errors
    /// Loader errors naming the file; [`EvalError::Missing`] for `i` out of range.
    pub fn frame(&self, i: usize) -> Result<NocsFrame, EvalError> {
        let prefix = self.prefixes.get(i).ok_or_else(|| EvalError::Missing {
            path: self.dir.clone(),
            hint: format!("frame {i} of {}", self.prefixes.len()),
        })?;
        load_frame(&self.root, &self.split, prefix, self.intrinsics)
    }
}

fn sibling(prefix: &Path, suffix: &str) -> PathBuf {
    let stem = prefix.file_name().and_then(|f| f.to_str()).unwrap_or("");
    prefix.with_file_name(format!("{stem}_{suffix}"))
}

/// Loads one frame `PREFIX_*` of `split` under `root` with its ground truth
/// (see the module docs).
///
/// # Errors
/// Loader errors naming the file; [`EvalError::Format`] when a coord-map fit fails.
pub fn load_frame(
    root: &Path,
    split: &str,
    prefix: &Path,
    intrinsics: Intrinsics,
) -> Result<NocsFrame, EvalError> {
    let color = load_rgb(sibling(prefix, "color.png"))?;
    let depth = load_depth(sibling(prefix, "depth.png"), 0.001)?;
    let ids = load_instance_ids(sibling(prefix, "mask.png"))?;
    let meta = load_nocs_meta(sibling(prefix, "meta.txt"))?;
    let frame = RgbdFrame::new(color, depth, intrinsics)?;
    let masks = instance_masks(&ids);
    let scene = prefix
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|f| f.to_str())
        .unwrap_or("");
    let stem = prefix.file_name().and_then(|f| f.to_str()).unwrap_or("");
    let id = format!("{scene}/{stem}");
    let pickle = root
        .join("gts")
        .join(split)
        .join(format!("results_{split}_{scene}_{stem}.pkl"));
    let mut objects = Vec::new();
    let mut skipped = absent_from_mask(&meta, &masks);
    if pickle.is_file() {
        let gts = load_gt_pickle(&pickle)?;
        for g in gts {
            // The instance of the same class whose mask box best overlaps the GT box.
            let best = meta
                .iter()
                .filter(|m| m.category.as_ref() == Some(&g.category))
                .filter_map(|m| masks.get(&m.instance_id).map(|mask| (m, mask)))
                .map(|(m, mask)| {
                    let iou = match (g.bbox, mask.bounding_box()) {
                        (Some(a), Some(b)) => box_iou(a, b),
                        _ => 0.0,
                    };
                    (iou, m, mask)
                })
                .max_by(|a, b| a.0.total_cmp(&b.0));
            let Some((_, m, mask)) = best else {
                skipped.push(Skipped {
                    instance_id: None,
                    category: g.category.clone(),
                    reason: format!(
                        "the GT pickle has a {} with no instance of its class in mask.png",
                        g.category
                    ),
                });
                continue;
            };
            objects.push(NocsObject {
                instance_id: m.instance_id,
                category: g.category.clone(),
                model: m.model.clone(),
                mask: mask.clone(),
                gt: ObjectPose {
                    category: g.category,
                    pose: g.pose,
                    extents: g.extents,
                    handle_visible: g.handle_visible,
                },
                source: GtSource::Pickle,
                fit_inliers: 1.0,
            });
        }
        return Ok(NocsFrame {
            id,
            frame,
            objects,
            skipped,
        });
    }
    let coord = load_rgb(sibling(prefix, "coord.png"))?;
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
        let mut cfg = RansacConfig::default();
        cfg.threshold = Threshold::Absolute(0.01);
        let r = ransac_similarity(&corr, &cfg)?;
        let pose = r.model.ok_or_else(|| EvalError::Format {
            path: sibling(prefix, "coord.png"),
            reason: format!(
                "the coord-map fit of instance {} found no pose ({} valid pixels)",
                inst.instance_id,
                corr.len()
            ),
        })?;
        let model_txt = root
            .join("obj_models")
            .join(split)
            .join(format!("{}.txt", inst.model));
        let extents = match read_extents(&model_txt)? {
            Some(metric) => metric / pose.scale,
            None => {
                let mut e = Vector3::zeros();
                for &i in &r.inliers {
                    e = e.sup(&corr[i].src.coords.abs());
                }
                e * 2.0
            }
        };
        // A mug's handle sits on +x: its box is the body's (as wide in x as
        // in z) plus the handle. Coord-map pixels beyond the body are handle.
        let handle_px = corr
            .iter()
            .filter(|c| c.src.x > -extents.x / 2.0 + extents.z + 0.02)
            .count();
        let mut gt = ObjectPose::new(category.clone(), pose, extents);
        gt.handle_visible = category == Category::Mug && handle_px >= HANDLE_VISIBLE_PX;
        objects.push(NocsObject {
            instance_id: inst.instance_id,
            category: category.clone(),
            model: inst.model,
            mask: mask.clone(),
            gt,
            source: GtSource::CoordMap,
            fit_inliers: r.inliers.len() as f64 / corr.len().max(1) as f64,
        });
    }
    Ok(NocsFrame {
        id,
        frame,
        objects,
        skipped,
    })
}

/// Metric extents from a NOCS `<model>.txt` (its first three numbers);
/// `None` when the file does not exist.
fn read_extents(path: &Path) -> Result<Option<Vector3<f64>>, EvalError> {
    if !path.is_file() {
        return Ok(None);
    }
    let txt = std::fs::read_to_string(path).map_err(io_err(path))?;
    let e: Vec<f64> = txt
        .split_whitespace()
        .take(3)
        .map(str::parse)
        .collect::<Result<_, _>>()
        .map_err(|e| EvalError::Format {
            path: path.to_path_buf(),
            reason: format!("extents are not numbers: {e}"),
        })?;
    match e.as_slice() {
        [x, y, z] => Ok(Some(Vector3::new(*x, *y, *z))),
        _ => Err(EvalError::Format {
            path: path.to_path_buf(),
            reason: "expected three extents".into(),
        }),
    }
}

fn box_iou(a: (u32, u32, u32, u32), b: (u32, u32, u32, u32)) -> f64 {
    let area = |(u0, v0, u1, v1): (u32, u32, u32, u32)| f64::from(u1 - u0) * f64::from(v1 - v0);
    let (u0, v0) = (a.0.max(b.0), a.1.max(b.1));
    let (u1, v1) = (a.2.min(b.2), a.3.min(b.3));
    if u1 <= u0 || v1 <= v0 {
        return 0.0;
    }
    let inter = area((u0, v0, u1, v1));
    inter / (area(a) + area(b) - inter)
}
