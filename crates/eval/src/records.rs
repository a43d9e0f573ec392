//! The files a run writes with `--output`, and reads back in `eval merge`:
//! one `<id>.json` per object (the `estimate` command's format, or a
//! failure), `gt.json` (ground truth and the trivial baseline of every
//! object of the dataset) and `run.json` (what ran, on which shard, and the
//! run's time unit). Poses are stored as their rotation, translation and
//! scale (and the 4×4 `sRT` for other tools); `serde_json` writes `f64`s
//! so that they read back bit for bit, which is what makes a merged table
//! equal to a single run's.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use universal6d_core::{Category, Sim3};

use crate::{EvalError, ObjectPose};

/// A similarity as stored: `sRT` (4×4 row-major, metres) for other tools,
/// and its rotation (3×3 row-major), translation (metres) and uniform
/// scale, from which it is read back exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Object-to-camera similarity, 4×4 row-major, metres.
    #[serde(rename = "sRT")]
    pub srt: [[f64; 4]; 4],
    /// Rotation, 3×3 row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Uniform scale (metric size of the unit-diagonal object frame).
    pub scale: f64,
}

impl PoseRecord {
    /// The record of `p`.
    pub fn new(p: &Sim3) -> Self {
        let m = p.to_matrix();
        let r = p.rotation.matrix();
        Self {
            srt: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
            translation: p.translation.into(),
            scale: p.scale,
        }
    }

    /// The similarity, exactly as it was written.
    ///
    /// # Errors
    /// [`EvalError::Format`] naming `path` when the scale or translation is
    /// not finite, or the rotation is not one (off by more than 1e-6).
    pub fn to_sim3(&self, path: &Path) -> Result<Sim3, EvalError> {
        let r = Matrix3::from_fn(|i, j| self.rotation[i][j]);
        let orthonormal = (r.transpose() * r - Matrix3::identity()).amax() < 1e-6;
        if !(orthonormal && r.determinant() > 0.0) {
            return Err(EvalError::Format {
                path: path.to_path_buf(),
                reason: format!("\"rotation\" {:?} is not a rotation matrix", self.rotation),
            });
        }
        Sim3::new(
            Rotation3::from_matrix_unchecked(r),
            Vector3::from(self.translation),
            self.scale,
        )
        .map_err(|e| EvalError::Format {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

/// Per-stage timings, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingsRecord {
    /// Network forward passes.
    pub features: f64,
    /// Re-rendering.
    pub render: f64,
    /// PCA, matching, lifting.
    pub correspond: f64,
    /// RANSAC + Umeyama.
    pub ransac: f64,
    /// Hypothesis scoring.
    pub scoring: f64,
    /// The refinement (paper 3.3), its feature extraction excluded (that is
    /// in `features`); 0 for the coarse stage alone.
    pub refine: f64,
    /// Whole estimate.
    pub total: f64,
}

/// What an `estimate` process paid before its first estimate, milliseconds:
/// written to the first object that paid it, 0 on the others (so that the
/// sum over a call's files is the call's cold-start cost).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColdStartRecord {
    /// Loading the feature backends (the ONNX session) and building the
    /// estimator.
    pub model_load: f64,
    /// Building the reference model (normalising the mesh, rendering and
    /// extracting its views).
    pub reference: f64,
}

/// The reference an `estimate` used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRecord {
    /// Its triangles as used.
    pub triangles: usize,
    /// Its triangles as given, when it was simplified to the budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simplified_from: Option<usize>,
}

/// One estimate, the `estimate` command's output format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord {
    /// Object id (empty for `estimate`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub id: String,
    /// Category name.
    pub category: String,
    /// The object-to-camera similarity.
    #[serde(flatten)]
    pub pose: PoseRecord,
    /// Object-frame box extents (metric box = scale * extents).
    pub extents: [f64; 3],
    /// Feature confidence.
    pub confidence: f32,
    /// Per-stage timings.
    pub timings_ms: TimingsRecord,
    /// Suspicious inputs (object cut off by the border, a tiny mask,
    /// implausible depth...), one sentence each.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// The camera roll (degrees) the target was turned upright by before
    /// matching; absent when it was used as shot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upright_roll_deg: Option<f64>,
    /// The supporting plane's normal (camera frame, unit) when the estimate
    /// stands upright on it: the coarse winner was fitted turning only
    /// about it, and the refinement kept it so; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upright_axis: Option<[f64; 3]>,
    /// Cold-start costs (`estimate` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_start_ms: Option<ColdStartRecord>,
    /// The reference used (`estimate` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceRecord>,
    /// With a known scale (`estimate --known-scale`): the rigid pose of
    /// the reference mesh as given (its own origin, axes and metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh_pose: Option<PoseRecord>,
}

/// An object whose estimate failed: a miss in every column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedRecord {
    /// Object id.
    pub id: String,
    /// Category name.
    pub category: String,
    /// Why it failed.
    pub error: String,
}

/// One `<id>.json` of a run: an estimate or a failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ObjectRecord {
    /// The estimate.
    Estimate(Box<EstimateRecord>),
    /// The failure.
    Failed(FailedRecord),
}

impl ObjectRecord {
    /// The object's id.
    pub fn id(&self) -> &str {
        match self {
            Self::Estimate(e) => &e.id,
            Self::Failed(f) => &f.id,
        }
    }
}

/// A box guess: pose and object-frame extents (the trivial baseline's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxRecord {
    /// The object-to-camera similarity.
    #[serde(flatten)]
    pub pose: PoseRecord,
    /// Object-frame box extents.
    pub extents: [f64; 3],
}

/// One ground-truth object of `gt.json`, with the trivial baseline's guess.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtRecord {
    /// Object id (`<id>.json` holds its estimate).
    pub id: String,
    /// Category name.
    pub category: String,
    /// The object-to-camera similarity.
    #[serde(flatten)]
    pub pose: PoseRecord,
    /// Object-frame box extents.
    pub extents: [f64; 3],
    /// Whether a mug's handle is visible (the handle-aware error is
    /// reported only then).
    #[serde(default)]
    pub handle_visible: bool,
    /// The trivial baseline's guess (`null` where it could not guess).
    #[serde(default)]
    pub baseline: Option<BoxRecord>,
}

impl GtRecord {
    /// The record of one ground-truth object and the baseline's guess.
    pub fn new(id: &str, gt: &ObjectPose, baseline: Option<&ObjectPose>) -> Self {
        Self {
            id: id.to_string(),
            category: gt.category.name().to_string(),
            pose: PoseRecord::new(&gt.pose),
            extents: gt.extents.into(),
            handle_visible: gt.handle_visible,
            baseline: baseline.map(|b| BoxRecord {
                pose: PoseRecord::new(&b.pose),
                extents: b.extents.into(),
            }),
        }
    }

    /// The ground truth as evaluated.
    ///
    /// # Errors
    /// A malformed pose, naming `path`.
    pub fn object_pose(&self, path: &Path) -> Result<ObjectPose, EvalError> {
        let mut gt = ObjectPose::new(
            self.category(),
            self.pose.to_sim3(path)?,
            Vector3::from(self.extents),
        );
        gt.handle_visible = self.handle_visible;
        Ok(gt)
    }

    /// The category.
    pub fn category(&self) -> Category {
        self.category
            .parse()
            .unwrap_or(Category::Other(String::new()))
    }
}

/// `run.json`: what produced a folder of per-object files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The command (`bench synthetic`, `eval nocs`).
    pub command: String,
    /// What was evaluated (dataset, split or seeds).
    pub dataset: String,
    /// The row whose estimates the folder holds.
    pub method: String,
    /// The perturbation applied to every frame.
    pub perturbation: String,
    /// The shard, `i/n` (`0/1`: everything).
    pub shard: String,
    /// One forward of the feature backend in this run, milliseconds (the
    /// time unit of this folder's timings).
    pub unit_ms: f64,
    /// The backend the unit was timed on.
    pub unit_backend: String,
    /// The version of universal6d that wrote it.
    pub version: String,
}

/// Reads and parses one JSON file.
///
/// # Errors
/// [`EvalError::Io`] or [`EvalError::Format`], naming the file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, EvalError> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| EvalError::Format {
        path: path.to_path_buf(),
        reason: format!("not a universal6d record: {e}"),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Unit;

    #[test]
    fn poses_read_back_bit_for_bit() {
        let p = Sim3::new(
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.7)), 2.1),
            Vector3::new(0.1, -0.023_456_789, 0.912_345_678_9),
            0.187_654_321,
        )
        .unwrap();
        let text = serde_json::to_string(&PoseRecord::new(&p)).unwrap();
        let back: PoseRecord = serde_json::from_str(&text).unwrap();
        let q = back.to_sim3(Path::new("x.json")).unwrap();
        assert_eq!(q, p);
        assert!(text.contains("\"sRT\""));
    }

    #[test]
    fn an_estimate_and_a_failure_are_told_apart() {
        let f = r#"{"id":"a","category":"mug","error":"no depth"}"#;
        let r: ObjectRecord = serde_json::from_str(f).unwrap();
        assert!(matches!(&r, ObjectRecord::Failed(x) if x.error == "no depth"));
        assert_eq!(r.id(), "a");
        let e = EstimateRecord {
            id: "b".into(),
            category: "can".into(),
            pose: PoseRecord::new(&Sim3::identity()),
            extents: [1.0, 2.0, 3.0],
            confidence: 0.5,
            timings_ms: TimingsRecord::default(),
            warnings: vec![],
            upright_roll_deg: Some(12.5),
            upright_axis: Some([0.0, -0.6, -0.8]),
            cold_start_ms: None,
            reference: None,
            mesh_pose: None,
        };
        let text = serde_json::to_string(&e).unwrap();
        assert!(text.contains(r#""upright_axis":[0.0,-0.6,-0.8]"#), "{text}");
        let r: ObjectRecord = serde_json::from_str(&text).unwrap();
        assert_eq!(r, ObjectRecord::Estimate(Box::new(e)));
        // Files written before the field existed still read.
        let old = text.replace(r#","upright_axis":[0.0,-0.6,-0.8]"#, "");
        let r: ObjectRecord = serde_json::from_str(&old).unwrap();
        assert!(matches!(r, ObjectRecord::Estimate(x) if x.upright_axis.is_none()));
    }

    #[test]
    fn a_reflection_is_not_read_as_a_rotation() {
        let mut r = PoseRecord::new(&Sim3::identity());
        r.rotation[2][2] = -1.0;
        let e = r.to_sim3(Path::new("g.json")).unwrap_err().to_string();
        assert!(
            e.starts_with("g.json:") && e.contains("not a rotation"),
            "{e}"
        );
    }
}

/// One frame of `universal6d track`'s output (`<NNNN>.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackFrameRecord {
    /// Frame index in the sequence (0-based).
    pub frame: usize,
    /// The frame's file prefix (`NNNN`).
    pub name: String,
    /// Category name.
    pub category: String,
    /// `initialised`, `tracked`, `reinitialised`, `hidden` or `lost`.
    pub status: String,
    /// The object-to-camera similarity.
    #[serde(flatten)]
    pub pose: PoseRecord,
    /// Object-frame box extents (metric box = scale * extents).
    pub extents: [f64; 3],
    /// Share of the silhouette's pixels with depth that agree with it.
    pub agreement: f64,
    /// Share of the silhouette seen.
    pub visible: f64,
    /// Whether a mask was given for this frame.
    pub mask_given: bool,
    /// Re-initialisations so far.
    pub reinitialisations: usize,
    /// Milliseconds: the whole frame, and of it the full estimate (0 when
    /// tracked).
    pub timings_ms: TrackTimingsRecord,
    /// Suspicious inputs of a full estimate.
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// [`TrackFrameRecord::timings_ms`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackTimingsRecord {
    /// The whole frame.
    pub total: f64,
    /// The full estimate in it.
    pub estimate: f64,
}
