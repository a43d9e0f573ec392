//! Writing the synthetic benchmark's scenes in BOP layout: every generated
//! object is its own model (`obj_<id>.ply`, millimetres, with its
//! diameter and, for bottles, bowls and cans, the continuous symmetry
//! about its lathe axis in `models_info.json`); every scene one BOP scene
//! (scene id = seed) with one image (id 0): `rgb/`, `depth/` (16 bit,
//! `depth_scale` 0.1 mm), `mask/` and `mask_visib/`, `scene_camera.json`,
//! `scene_gt.json`, `scene_gt_info.json`; and `test_targets_bop19.json`
//! with the objects at least 10 % visible. `universal6d_objects.json`
//! (not part of BOP) names each object's category.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};
use universal6d_core::io::{save_gray, save_ply, save_rgb};
use universal6d_core::{Category, DepthImage, Intrinsics, Mask, Mesh, Sim3};
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::{SceneConfig, generate};

use crate::BopError;
use crate::dataset::{id, read_json};

/// Millimetres per depth unit of the written depth images.
pub const DEPTH_SCALE_MM: f64 = 0.1;

/// Least visible share of an object listed as a target (BOP19's 0.1).
pub const MIN_VISIB_FRACT: f64 = 0.1;

/// What [`write_synthetic`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct Written {
    /// Scenes (one image each).
    pub scenes: usize,
    /// Objects (= models).
    pub objects: usize,
    /// Objects listed as targets (at least 10 % visible).
    pub targets: usize,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> BopError + '_ {
    move |source| BopError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_json(path: &Path, v: &Value) -> Result<(), BopError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| BopError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(io(path))
}

fn save_mask(path: &Path, m: &Mask) -> Result<(), BopError> {
    Ok(save_gray(&m.map(|v| if *v { 255u8 } else { 0 }), path)?)
}

fn save_depth(path: &Path, d: &DepthImage) -> Result<(), BopError> {
    Ok(universal6d_core::io::save_depth(
        d,
        path,
        DEPTH_SCALE_MM * 1e-3,
    )?)
}

/// `[x, y, w, h]` of a mask (`[-1, -1, -1, -1]` when empty, as BOP writes).
fn bbox(m: &Mask) -> [i64; 4] {
    m.bounding_box().map_or([-1; 4], |(u0, v0, u1, v1)| {
        [
            i64::from(u0),
            i64::from(v0),
            i64::from(u1 - u0),
            i64::from(v1 - v0),
        ]
    })
}

/// The largest distance between two vertices, in the mesh's units.
pub fn diameter(mesh: &Mesh) -> f64 {
    let p = &mesh.positions;
    let mut d2 = 0.0f64;
    for (i, a) in p.iter().enumerate() {
        for b in &p[i + 1..] {
            d2 = d2.max(f64::from((a - b).norm_squared()));
        }
    }
    d2.sqrt()
}

/// BOP's `cam_K` (OpenCV convention) of our intrinsics.
fn cam_k(k: &Intrinsics) -> [f64; 9] {
    [k.fx, 0.0, k.cx - 0.5, 0.0, k.fy, k.cy - 0.5, 0.0, 0.0, 1.0]
}

fn r_t(p: &Sim3) -> (Vec<f64>, Vec<f64>) {
    let m = p.rotation.matrix();
    (
        (0..3)
            .flat_map(|i| (0..3).map(move |j| m[(i, j)]))
            .collect(),
        p.translation.iter().map(|v| v * 1e3).collect(),
    )
}

/// Writes the synthetic scenes `seeds` in BOP layout under `root`: models
/// in `root/models`, scenes in `root/<split>`, targets in
/// `root/test_targets_bop19.json`.
///
/// # Errors
/// Generation, rendering and file errors, naming the file.
pub fn write_synthetic(
    root: &Path,
    split: &str,
    seeds: std::ops::Range<u64>,
    cfg: &SceneConfig,
) -> Result<Written, BopError> {
    let models = root.join("models");
    std::fs::create_dir_all(&models).map_err(io(&models))?;
    let mut infos = serde_json::Map::new();
    let mut categories = serde_json::Map::new();
    let mut targets = Vec::new();
    let mut next_id = 1u32;
    let mut scenes = 0;
    let raster = CpuRasterizer::default();
    for seed in seeds {
        let scene_id = u32::try_from(seed).map_err(|_| BopError::Format {
            path: root.to_path_buf(),
            reason: format!("seed {seed} does not fit a BOP scene id (32 bits)"),
        })?;
        let scene = generate(seed, cfg)?;
        let dir = root.join(split).join(format!("{scene_id:06}"));
        for sub in ["rgb", "depth", "mask", "mask_visib"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
        let k = *scene.frame.intrinsics();
        save_rgb(scene.frame.color(), dir.join("rgb/000000.png"))?;
        save_depth(&dir.join("depth/000000.png"), scene.frame.depth())?;
        let (mut gts, mut gt_infos) = (Vec::new(), Vec::new());
        for (i, o) in scene.objects.iter().enumerate() {
            let obj_id = next_id;
            next_id += 1;
            let mm = o.mesh.transformed(&Sim3::new(
                nalgebra::Rotation3::identity(),
                nalgebra::Vector3::zeros(),
                1e3,
            )?);
            save_ply(&mm, models.join(format!("obj_{obj_id:06}.ply")))?;
            let b = mm.aabb().ok_or_else(|| BopError::Format {
                path: models.clone(),
                reason: format!("object {} has no vertices", o.id),
            })?;
            let symmetric = matches!(
                o.category,
                Category::Bottle | Category::Bowl | Category::Can
            );
            let mut info = json!({
                "diameter": diameter(&mm),
                "min_x": b.min.x, "min_y": b.min.y, "min_z": b.min.z,
                "size_x": b.max.x - b.min.x, "size_y": b.max.y - b.min.y, "size_z": b.max.z - b.min.z,
            });
            if symmetric {
                info["symmetries_continuous"] = json!([{"axis": [0, 1, 0], "offset": [0, 0, 0]}]);
            }
            infos.insert(obj_id.to_string(), info);
            categories.insert(
                obj_id.to_string(),
                json!({"category": o.category.name(), "scene_id": scene_id, "synthetic_id": o.id}),
            );
            let full = raster.render(&o.mesh, &o.mesh_pose, &k)?.mask;
            save_mask(&dir.join(format!("mask/000000_{i:06}.png")), &full)?;
            save_mask(
                &dir.join(format!("mask_visib/000000_{i:06}.png")),
                &o.true_mask,
            )?;
            let (all, visib) = (full.count(), o.true_mask.count());
            let valid = full
                .enumerate()
                .filter(|(u, v, m)| {
                    **m && scene
                        .frame
                        .depth()
                        .get(*u, *v)
                        .is_some_and(|d| DepthImage::is_valid_depth(*d) && *d > 0.0)
                })
                .count();
            let visib_fract = if all > 0 {
                visib as f64 / all as f64
            } else {
                0.0
            };
            let (r, t) = r_t(&o.mesh_pose);
            gts.push(json!({"cam_R_m2c": r, "cam_t_m2c": t, "obj_id": obj_id}));
            gt_infos.push(json!({
                "bbox_obj": bbox(&full), "bbox_visib": bbox(&o.true_mask),
                "px_count_all": all, "px_count_valid": valid, "px_count_visib": visib,
                "visib_fract": visib_fract,
            }));
            if visib_fract >= MIN_VISIB_FRACT {
                targets.push(
                    json!({"im_id": 0, "inst_count": 1, "obj_id": obj_id, "scene_id": scene_id}),
                );
            }
        }
        write_json(
            &dir.join("scene_camera.json"),
            &json!({"0": {"cam_K": cam_k(&k), "depth_scale": DEPTH_SCALE_MM}}),
        )?;
        write_json(&dir.join("scene_gt.json"), &json!({ "0": gts }))?;
        write_json(&dir.join("scene_gt_info.json"), &json!({ "0": gt_infos }))?;
        scenes += 1;
    }
    let objects = infos.len();
    write_json(&models.join("models_info.json"), &Value::Object(infos))?;
    write_json(
        &root.join("universal6d_objects.json"),
        &Value::Object(categories),
    )?;
    let n_targets = targets.len();
    write_json(
        &root.join("test_targets_bop19.json"),
        &Value::Array(targets),
    )?;
    Ok(Written {
        scenes,
        objects,
        targets: n_targets,
    })
}

/// The categories of a dataset written by [`write_synthetic`]
/// (`universal6d_objects.json`), by object id; empty when absent.
///
/// # Errors
/// A malformed file, naming it.
pub fn object_categories(root: &Path) -> Result<BTreeMap<u32, Category>, BopError> {
    let p = root.join("universal6d_objects.json");
    if !p.is_file() {
        return Ok(BTreeMap::new());
    }
    let v: BTreeMap<String, Value> = read_json(&p)?;
    v.into_iter()
        .map(|(k, e)| {
            let c = e["category"].as_str().unwrap_or("other");
            Ok((
                id(&k, &p)?,
                c.parse().unwrap_or(Category::Other(c.to_string())),
            ))
        })
        .collect()
}
