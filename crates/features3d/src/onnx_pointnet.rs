//! Point networks through ONNX Runtime (feature `onnx`).
//!
//! Contract: one float input of shape `[1, N, 3]` ([`PointLayout::PointsFirst`])
//! or `[1, 3, N]` ([`PointLayout::ChannelsFirst`]) with `N` symbolic, and an
//! output (named, or the first) of shape `[1, N, C]` or `[1, C, N]` in the
//! same layout: per-point features, e.g. DGCNN's *conv6* (C = 1024, the
//! paper's choice). Points are centred on their box and scaled to unit
//! diagonal before the forward pass (the normalisation DGCNN was trained
//! with, up to the sphere-vs-box choice), so the features do not depend on
//! where the object is in the camera frame.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use nalgebra::{Point3, Vector3};
use ort::session::Session;
use ort::value::Tensor;

use crate::{Features3dError, PointFeatureExtractor, PointFeatures};

/// The axis order of the network's input and output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointLayout {
    /// `[1, N, 3]` in, `[1, N, C]` out.
    PointsFirst,
    /// `[1, 3, N]` in, `[1, C, N]` out (DGCNN's PyTorch layout).
    ChannelsFirst,
}

/// An ONNX point network.
pub struct OnnxPointNet {
    session: Mutex<Session>,
    layout: PointLayout,
    input: String,
    output: String,
    name: String,
}

impl std::fmt::Debug for OnnxPointNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxPointNet")
            .field("name", &self.name)
            .field("layout", &self.layout)
            .finish()
    }
}

fn model_err(path: &Path, e: &dyn std::fmt::Display) -> Features3dError {
    Features3dError::Model(format!("{}: {e}", path.display()))
}

impl OnnxPointNet {
    /// Loads `model` with the ONNX Runtime library at `runtime` (the one
    /// `universal6d models fetch` (or `universal6d_features2d::models::provision`) provisions:
    /// `universal6d_features2d::models::ModelPaths::in_dir(&cache_dir()).runtime`).
    /// `output` names the feature output (`None`: the first output).
    ///
    /// # Errors
    /// [`Features3dError::Model`] when a file is missing, the runtime cannot
    /// load, or the model has no such output.
    pub fn new(
        runtime: &Path,
        model: &Path,
        layout: PointLayout,
        output: Option<&str>,
    ) -> Result<Self, Features3dError> {
        if !model.is_file() {
            return Err(Features3dError::Model(format!(
                "{}: no such model file",
                model.display()
            )));
        }
        let env = universal6d_features2d::onnx_environment(runtime)
            .map_err(|e| Features3dError::Model(e.to_string()))?;
        let builder = Session::builder(&env).map_err(|e| model_err(model, &e))?;
        let session = builder
            .with_intra_op_spinning(false)
            .map_err(|e| model_err(model, &e))?
            .commit_from_file(model)
            .map_err(|e| model_err(model, &e))?;
        let input = session
            .inputs()
            .first()
            .map(|i| i.name().to_string())
            .ok_or_else(|| model_err(model, &"the model has no input"))?;
        let outputs: Vec<String> = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        let output = match output {
            Some(o) if outputs.iter().any(|n| n == o) => o.to_string(),
            Some(o) => {
                return Err(model_err(
                    model,
                    &format!("no output `{o}` (it has {outputs:?})"),
                ));
            }
            None => outputs
                .first()
                .cloned()
                .ok_or_else(|| model_err(model, &"the model has no output"))?,
        };
        let name = format!(
            "onnx-points:{}",
            model
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("model")
        );
        Ok(Self {
            session: Mutex::new(session),
            layout,
            input,
            output,
            name,
        })
    }

    /// The runtime library in the model cache (`universal6d models fetch`).
    pub fn provisioned_runtime() -> PathBuf {
        universal6d_features2d::models::ModelPaths::in_dir(
            &universal6d_features2d::models::cache_dir(),
        )
        .runtime
    }
}

impl PointFeatureExtractor for OnnxPointNet {
    fn name(&self) -> &str {
        &self.name
    }

    fn extract(
        &self,
        points: &[Point3<f64>],
        normals: Option<&[Vector3<f64>]>,
    ) -> Result<PointFeatures, Features3dError> {
        crate::check_points(points, normals)?;
        let n = points.len();
        let (lo, hi) = crate::bounds(points);
        let (c, d) = ((lo + hi) / 2.0, (hi - lo).norm().max(1e-12));
        let norm: Vec<[f32; 3]> = points
            .iter()
            .map(|p| {
                let q = (p.coords - c) / d;
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let (shape, data): ([i64; 3], Vec<f32>) = match self.layout {
            PointLayout::PointsFirst => {
                ([1, n as i64, 3], norm.iter().flatten().copied().collect())
            }
            PointLayout::ChannelsFirst => (
                [1, 3, n as i64],
                (0..3)
                    .flat_map(|k| norm.iter().map(move |p| p[k]))
                    .collect(),
            ),
        };
        let tensor =
            Tensor::from_array((shape, data)).map_err(|e| Features3dError::Model(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| Features3dError::Model("the session lock is poisoned".into()))?;
        let outputs = session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| Features3dError::Model(format!("inference failed: {e}")))?;
        let value = outputs
            .get(self.output.as_str())
            .ok_or_else(|| Features3dError::Model(format!("no output `{}`", self.output)))?;
        let (oshape, out) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| Features3dError::Model(e.to_string()))?;
        let dims: Vec<i64> = oshape.iter().copied().collect();
        let bad = || {
            Features3dError::Model(format!(
                "output `{}` has shape {dims:?}; expected [1, {n}, C] or [1, C, {n}] for layout {:?}",
                self.output, self.layout
            ))
        };
        let &[1, a, b] = dims.as_slice() else {
            return Err(bad());
        };
        match self.layout {
            PointLayout::PointsFirst if a as usize == n => {
                PointFeatures::new(b as usize, out.to_vec())
            }
            PointLayout::ChannelsFirst if b as usize == n => {
                let ch = a as usize;
                let mut rows = vec![0f32; n * ch];
                for k in 0..ch {
                    for i in 0..n {
                        rows[i * ch + k] = out[k * n + i];
                    }
                }
                PointFeatures::new(ch, rows)
            }
            _ => Err(bad()),
        }
    }
}
