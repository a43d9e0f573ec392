//! Reading a BOP-layout dataset, following bop_toolkit's conventions:
//!
//! ```text
//! <root>/models/models_info.json, obj_<id:06>.ply      millimetres
//! <root>/<split>/<scene:06>/scene_camera.json          cam_K (row-major), depth_scale
//!                          /scene_gt.json              cam_R_m2c (row-major), cam_t_m2c (mm), obj_id
//!                          /scene_gt_info.json         px_count_*, visib_fract
//!                          /rgb|gray/<im:06>.png|jpg, depth/<im:06>.png
//!                          /mask_visib/<im:06>_<gt:06>.png
//! ```
//!
//! Inside, everything is in metres: depth is `raw × depth_scale` mm, poses
//! and models are scaled by 0.001. `cam_K` follows OpenCV (pixel centres at
//! integers); [`Intrinsics::from_pixel_center_integer`] converts it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Deserialize;
use universal6d_core::io::{load_depth, load_instance_ids, load_mesh, load_rgb};
use universal6d_core::{Intrinsics, Mask, Mesh, RgbdFrame, Sim3};

use crate::BopError;

/// A continuous rotational symmetry: any rotation about `axis` through
/// `offset` (metres) maps the model onto itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSymmetry {
    /// Unit axis, model frame.
    pub axis: Vector3<f64>,
    /// A point on the axis, metres.
    pub offset: Vector3<f64>,
}

/// One model's entry of `models_info.json`, in metres.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ModelInfo {
    /// The largest distance between two model vertices, metres.
    pub diameter: f64,
    /// Discrete symmetries: rigid transforms of the model frame (the
    /// identity not included).
    pub symmetries_discrete: Vec<Sim3>,
    /// Continuous symmetries.
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

impl ModelInfo {
    /// A model of `diameter` metres without symmetries.
    pub fn new(diameter: f64) -> Self {
        Self {
            diameter,
            symmetries_discrete: Vec::new(),
            symmetries_continuous: Vec::new(),
        }
    }
}

#[derive(Deserialize)]
struct RawContinuous {
    axis: [f64; 3],
    offset: [f64; 3],
}

#[derive(Deserialize)]
struct RawInfo {
    diameter: f64,
    #[serde(default)]
    symmetries_discrete: Vec<Vec<f64>>,
    #[serde(default)]
    symmetries_continuous: Vec<RawContinuous>,
}

#[derive(Debug, Clone, Deserialize)]
struct RawCamera {
    #[serde(rename = "cam_K")]
    cam_k: [f64; 9],
    depth_scale: f64,
}

#[derive(Debug, Clone, Deserialize)]
struct RawGt {
    #[serde(rename = "cam_R_m2c")]
    cam_r_m2c: [f64; 9],
    #[serde(rename = "cam_t_m2c")]
    cam_t_m2c: [f64; 3],
    obj_id: u32,
}

#[derive(Debug, Clone, Deserialize)]
struct RawGtInfo {
    #[serde(default)]
    px_count_visib: Option<u64>,
    #[serde(default)]
    visib_fract: Option<f64>,
}

/// A target of `test_targets_bop19.json`: how many instances of an object
/// to estimate in an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize, serde::Serialize)]
pub struct Target {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Instances of the object to estimate.
    pub inst_count: u32,
}

/// One ground-truth instance of an image.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct GtInstance {
    /// Its index in the image's `scene_gt.json` list (names its masks).
    pub gt_index: usize,
    /// Object id.
    pub obj_id: u32,
    /// Model to camera, rigid, metres.
    pub pose: Sim3,
    /// Visible share of its silhouette (`scene_gt_info.json`; 1 when absent).
    pub visib_fract: f64,
    /// Visible pixels (`scene_gt_info.json`).
    pub px_count_visib: Option<u64>,
}

/// One image with its ground truth.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct BopImage {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Colour, depth (metres) and intrinsics.
    pub frame: RgbdFrame,
    /// The ground-truth instances.
    pub gts: Vec<GtInstance>,
    /// Its scene folder.
    pub scene_dir: PathBuf,
}

impl BopImage {
    /// The visible mask of ground-truth instance `gt_index`
    /// (`mask_visib/<im>_<gt>.png`).
    ///
    /// # Errors
    /// [`BopError::Core`] naming the file when it is missing or unreadable,
    /// [`BopError::Format`] when its size is not the image's.
    pub fn mask_visib(&self, gt_index: usize) -> Result<Mask, BopError> {
        let p = self
            .scene_dir
            .join("mask_visib")
            .join(format!("{:06}_{gt_index:06}.png", self.im_id));
        let ids = load_instance_ids(&p)?;
        if ids.size() != self.frame.color().size() {
            return Err(BopError::Format {
                path: p,
                reason: format!(
                    "{:?} pixels, the image has {:?}",
                    ids.size(),
                    self.frame.color().size()
                ),
            });
        }
        Ok(ids.map(|v| *v > 0))
    }
}

/// A BOP dataset split and its models.
#[derive(Debug, Clone)]
pub struct BopDataset {
    root: PathBuf,
    split_dir: PathBuf,
    models: BTreeMap<u32, ModelInfo>,
    scenes: Vec<u32>,
}

/// Reads and parses one JSON file, naming it in the error.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, BopError> {
    let bytes = std::fs::read(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| BopError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// A JSON key (scene, image or object id) as an id.
pub(crate) fn id(key: &str, path: &Path) -> Result<u32, BopError> {
    key.trim().parse().map_err(|_| BopError::Format {
        path: path.to_path_buf(),
        reason: format!("key {key:?} is not an id"),
    })
}

/// A BOP rotation (row-major, nearly orthonormal after the files'
/// rounding) as a rotation.
fn rotation(r: &[f64], path: &Path) -> Result<Rotation3<f64>, BopError> {
    let m = Matrix3::from_row_slice(r);
    let off = (m.transpose() * m - Matrix3::identity()).amax();
    if !(off < 1e-3 && m.determinant() > 0.0) {
        return Err(BopError::Format {
            path: path.to_path_buf(),
            reason: format!("{r:?} is not a rotation matrix (R^T R off the identity by {off:.2e})"),
        });
    }
    Ok(Rotation3::from_matrix(&m))
}

impl BopDataset {
    /// Opens `<root>/<split>` and `<root>/models/models_info.json`.
    ///
    /// # Errors
    /// [`BopError::Missing`] when the split folder, its scenes or the
    /// models' info are missing; [`BopError::Format`] for malformed JSON.
    pub fn open(root: &Path, split: &str) -> Result<Self, BopError> {
        let split_dir = root.join(split);
        if !split_dir.is_dir() {
            return Err(BopError::Missing {
                path: split_dir,
                hint: "no split folder: pass the dataset root (holding models/ and the split folders) and a split such as test".into(),
            });
        }
        let info_path = root.join("models").join("models_info.json");
        if !info_path.is_file() {
            return Err(BopError::Missing {
                path: info_path,
                hint: "no models/models_info.json under the dataset root".into(),
            });
        }
        let raw: BTreeMap<String, RawInfo> = read_json(&info_path)?;
        let mut models = BTreeMap::new();
        for (k, r) in raw {
            let bad = |reason: String| BopError::Format {
                path: info_path.clone(),
                reason: format!("object {k}: {reason}"),
            };
            if !(r.diameter.is_finite() && r.diameter > 0.0) {
                return Err(bad(format!(
                    "diameter {} is not a positive length",
                    r.diameter
                )));
            }
            let mut discrete = Vec::new();
            for s in &r.symmetries_discrete {
                if s.len() != 16 {
                    return Err(bad(format!(
                        "a discrete symmetry has {} values, not 16",
                        s.len()
                    )));
                }
                let rot = rotation(
                    &[s[0], s[1], s[2], s[4], s[5], s[6], s[8], s[9], s[10]],
                    &info_path,
                )?;
                discrete.push(Sim3::rigid(rot, Vector3::new(s[3], s[7], s[11]) * 1e-3));
            }
            let mut continuous = Vec::new();
            for c in &r.symmetries_continuous {
                let axis = Vector3::from(c.axis)
                    .try_normalize(1e-12)
                    .ok_or_else(|| bad("a continuous symmetry has a zero axis".into()))?;
                continuous.push(ContinuousSymmetry {
                    axis,
                    offset: Vector3::from(c.offset) * 1e-3,
                });
            }
            models.insert(
                id(&k, &info_path)?,
                ModelInfo {
                    diameter: r.diameter * 1e-3,
                    symmetries_discrete: discrete,
                    symmetries_continuous: continuous,
                },
            );
        }
        let mut scenes = Vec::new();
        for e in std::fs::read_dir(&split_dir).map_err(|source| BopError::Io {
            path: split_dir.clone(),
            source,
        })? {
            let p = e
                .map_err(|source| BopError::Io {
                    path: split_dir.clone(),
                    source,
                })?
                .path();
            if let Some(n) = p.file_name().and_then(|n| n.to_str())
                && p.join("scene_gt.json").is_file()
                && let Ok(s) = n.parse::<u32>()
            {
                scenes.push(s);
            }
        }
        scenes.sort_unstable();
        if scenes.is_empty() {
            return Err(BopError::Missing {
                path: split_dir,
                hint: "no scene folders (<scene:06>/scene_gt.json) in the split".into(),
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            split_dir,
            models,
            scenes,
        })
    }

    /// The dataset root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The scene ids, ascending.
    pub fn scenes(&self) -> &[u32] {
        &self.scenes
    }

    /// The models' info, by object id.
    pub fn models(&self) -> &BTreeMap<u32, ModelInfo> {
        &self.models
    }

    /// A scene's folder.
    pub fn scene_dir(&self, scene_id: u32) -> PathBuf {
        self.split_dir.join(format!("{scene_id:06}"))
    }

    /// The model of `obj_id` in metres (`models/obj_<id:06>.ply`).
    ///
    /// # Errors
    /// [`BopError::Core`] naming the file.
    pub fn model(&self, obj_id: u32) -> Result<Mesh, BopError> {
        self.model_in("models", obj_id)
    }

    /// `<root>/<dir>/obj_<id:06>.ply`, millimetres, in metres.
    fn model_in(&self, dir: &str, obj_id: u32) -> Result<Mesh, BopError> {
        let p = self.root.join(dir).join(format!("obj_{obj_id:06}.ply"));
        let mm = load_mesh(&p)?;
        let to_m = Sim3::new(Rotation3::identity(), Vector3::zeros(), 1e-3)?;
        Ok(mm.transformed(&to_m))
    }

    /// The model the metrics use for `obj_id`, in metres:
    /// `models_eval/obj_<id:06>.ply` when the dataset has it (bop_toolkit
    /// evaluates on these uniformly resampled models), else
    /// [`BopDataset::model`].
    ///
    /// # Errors
    /// [`BopError::Core`] naming the file.
    pub fn eval_model(&self, obj_id: u32) -> Result<Mesh, BopError> {
        let dir = if self
            .root
            .join("models_eval")
            .join(format!("obj_{obj_id:06}.ply"))
            .is_file()
        {
            "models_eval"
        } else {
            "models"
        };
        self.model_in(dir, obj_id)
    }

    /// A scene's annotation files, read once (`scene_camera.json`,
    /// `scene_gt.json`, `scene_gt_info.json`): a scene of thousands of
    /// images is parsed once, not once per image.
    ///
    /// # Errors
    /// Unreadable or malformed files, naming them.
    pub fn scene(&self, scene_id: u32) -> Result<BopScene, BopError> {
        let dir = self.scene_dir(scene_id);
        let info_path = dir.join("scene_gt_info.json");
        let infos = if info_path.is_file() {
            read_json(&info_path)?
        } else {
            BTreeMap::new()
        };
        Ok(BopScene {
            scene_id,
            cams: read_json(&dir.join("scene_camera.json"))?,
            gts: read_json(&dir.join("scene_gt.json"))?,
            infos,
            dir,
        })
    }

    /// The image ids of a scene (the keys of its `scene_gt.json`), ascending.
    ///
    /// # Errors
    /// As [`BopDataset::scene`].
    pub fn images(&self, scene_id: u32) -> Result<Vec<u32>, BopError> {
        self.scene(scene_id)?.images()
    }

    /// One image: colour, depth in metres, intrinsics and ground truth
    /// ([`BopDataset::scene`], then [`BopScene::image`]).
    ///
    /// # Errors
    /// [`BopError::Missing`], [`BopError::Format`] or [`BopError::Core`],
    /// naming the file.
    pub fn image(&self, scene_id: u32, im_id: u32) -> Result<BopImage, BopError> {
        self.scene(scene_id)?.image(im_id)
    }

    /// The targets: `targets` (a `test_targets_bop19.json`) when given,
    /// else every object of every image once per instance, sorted.
    ///
    /// # Errors
    /// Unreadable or malformed files, naming them.
    pub fn targets(&self, targets: Option<&Path>) -> Result<Vec<Target>, BopError> {
        if let Some(p) = targets {
            let mut t: Vec<Target> = read_json(p)?;
            t.sort();
            return Ok(t);
        }
        let mut out = Vec::new();
        for &s in &self.scenes {
            let scene = self.scene(s)?;
            let p = scene.dir.join("scene_gt.json");
            for (k, list) in &scene.gts {
                let im_id = id(k, &p)?;
                let mut counts: BTreeMap<u32, u32> = BTreeMap::new();
                for g in list {
                    *counts.entry(g.obj_id).or_default() += 1;
                }
                out.extend(counts.into_iter().map(|(obj_id, inst_count)| Target {
                    scene_id: s,
                    im_id,
                    obj_id,
                    inst_count,
                }));
            }
        }
        out.sort();
        Ok(out)
    }
}

/// One scene's annotations ([`BopDataset::scene`]).
#[derive(Debug, Clone)]
pub struct BopScene {
    scene_id: u32,
    dir: PathBuf,
    cams: BTreeMap<String, RawCamera>,
    gts: BTreeMap<String, Vec<RawGt>>,
    infos: BTreeMap<String, Vec<RawGtInfo>>,
}

impl BopScene {
    /// The scene id.
    pub fn id(&self) -> u32 {
        self.scene_id
    }

    /// The image ids (the keys of `scene_gt.json`), ascending.
    ///
    /// # Errors
    /// A key that is not an id, naming the file.
    pub fn images(&self) -> Result<Vec<u32>, BopError> {
        let p = self.dir.join("scene_gt.json");
        let mut ids = self
            .gts
            .keys()
            .map(|k| id(k, &p))
            .collect::<Result<Vec<_>, _>>()?;
        ids.sort_unstable();
        Ok(ids)
    }

    /// One image: colour, depth in metres, intrinsics and ground truth.
    ///
    /// # Errors
    /// [`BopError::Missing`], [`BopError::Format`] or [`BopError::Core`],
    /// naming the file.
    pub fn image(&self, im_id: u32) -> Result<BopImage, BopError> {
        let dir = &self.dir;
        let key = im_id.to_string();
        let missing = |p: &Path, what: &str| BopError::Missing {
            path: p.to_path_buf(),
            hint: format!("no entry for image {im_id} ({what})"),
        };
        let cam_path = dir.join("scene_camera.json");
        let cam = self
            .cams
            .get(&key)
            .ok_or_else(|| missing(&cam_path, "cam_K, depth_scale"))?;
        let gt_path = dir.join("scene_gt.json");
        let raw = self
            .gts
            .get(&key)
            .ok_or_else(|| missing(&gt_path, "ground truth"))?;
        let infos: &[RawGtInfo] = self.infos.get(&key).map_or(&[], Vec::as_slice);
        let name = format!("{im_id:06}");
        let color_path = ["rgb", "gray"]
            .iter()
            .flat_map(|d| ["png", "jpg", "tif"].map(|e| dir.join(d).join(format!("{name}.{e}"))))
            .find(|p| p.is_file())
            .ok_or_else(|| {
                missing(
                    &dir.join("rgb").join(format!("{name}.png")),
                    "no rgb/ or gray/ image",
                )
            })?;
        let color = load_rgb(&color_path)?;
        let depth_path = dir.join("depth").join(format!("{name}.png"));
        if !(cam.depth_scale.is_finite() && cam.depth_scale > 0.0) {
            return Err(BopError::Format {
                path: cam_path.clone(),
                reason: format!(
                    "image {im_id}: depth_scale {} is not positive",
                    cam.depth_scale
                ),
            });
        }
        let depth = load_depth(&depth_path, (cam.depth_scale * 1e-3) as f32)?;
        let (w, h) = color.size();
        let k = cam.cam_k;
        let intrinsics = Intrinsics::from_pixel_center_integer(k[0], k[4], k[2], k[5], w, h)?;
        let frame = RgbdFrame::new(color, depth, intrinsics)?;
        let gts = raw
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let info = infos.get(i);
                Ok(GtInstance {
                    gt_index: i,
                    obj_id: g.obj_id,
                    pose: Sim3::rigid(
                        rotation(&g.cam_r_m2c, &gt_path)?,
                        Vector3::from(g.cam_t_m2c) * 1e-3,
                    ),
                    visib_fract: info.and_then(|i| i.visib_fract).unwrap_or(1.0),
                    px_count_visib: info.and_then(|i| i.px_count_visib),
                })
            })
            .collect::<Result<Vec<_>, BopError>>()?;
        Ok(BopImage {
            scene_id: self.scene_id,
            im_id,
            frame,
            gts,
            scene_dir: dir.clone(),
        })
    }
}
