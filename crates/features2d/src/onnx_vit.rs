//! ONNX Runtime backend for Vision Transformers (feature `onnx`).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::Tensor;
use universal6d_core::RgbImage;

use crate::models::{ModelPaths, block_output, cache_dir};
use crate::{CropRect, FeatureExtractor, FeatureMap, Features2dError, resample_crop};

/// Configuration of an ONNX ViT. The contract a model must meet: one float
/// input `[batch, 3, H, W]` (H, W multiples of `patch`, symbolic), and an
/// output `output` of shape `[batch, skip_tokens + (H/patch)(W/patch),
/// channels]` (a token sequence, patch tokens row-major after
/// `skip_tokens` class/register tokens). Any such export works: DINOv2
/// (the default), an official DINOv2 export with registers (`skip_tokens =
/// 5`), or a Stable Diffusion feature extractor wrapped to emit tokens.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct OnnxVitConfig {
    /// The (prepared) model file.
    pub model: PathBuf,
    /// `libonnxruntime` to load.
    pub runtime: PathBuf,
    /// Input tensor name.
    pub input_name: String,
    /// Output tensor name: the layer and facet to read.
    pub output: String,
    /// Side of the square input (a multiple of `patch`).
    pub input_size: u32,
    /// Patch size of the ViT.
    pub patch: u32,
    /// Tokens before the patch tokens (1 for the class token).
    pub skip_tokens: usize,
    /// Per-channel mean of the input normalisation (on `[0, 1]` values).
    pub mean: [f32; 3],
    /// Per-channel standard deviation of the input normalisation.
    pub std: [f32; 3],
    /// Intra-op threads (0 = ONNX Runtime's default).
    pub threads: usize,
}

impl OnnxVitConfig {
    /// DINOv2 ViT-S/14 from the cache [`crate::models::provision`] fills,
    /// reading the tokens after `block` (8–11 are exposed) at `input_size`.
    pub fn dinov2(block: usize, input_size: u32) -> Self {
        let paths = ModelPaths::in_dir(&cache_dir());
        Self {
            model: paths.prepared,
            runtime: std::env::var_os("ORT_DYLIB_PATH").map_or(paths.runtime, PathBuf::from),
            input_name: "input_image".into(),
            output: block_output(block),
            input_size,
            patch: 14,
            skip_tokens: 1,
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
            threads: 0,
        }
    }
}

impl Default for OnnxVitConfig {
    /// DINOv2 ViT-S/14, block 9 at 224 px (the method's setting).
    fn default() -> Self {
        Self::dinov2(9, 224)
    }
}

/// A ViT run through ONNX Runtime, producing patch-token feature maps.
pub struct OnnxVit {
    session: Mutex<Session>,
    config: OnnxVitConfig,
    name: String,
}

impl std::fmt::Debug for OnnxVit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxVit")
            .field("config", &self.config)
            .finish()
    }
}

fn missing(what: &str, path: &Path) -> Features2dError {
    Features2dError::Onnx(format!(
        "{what} not found at {}: run `universal6d models fetch`, or call \
         `universal6d_features2d::models::provision` (or set UNIVERSAL6D_HOME / ORT_DYLIB_PATH)",
        path.display()
    ))
}

/// The process-wide ONNX Runtime environment: the library is loaded from the
/// first path asked for (ONNX Runtime allows one environment per process).
/// Other ONNX backends (the 3D point networks) share it.
///
/// # Errors
/// [`Features2dError::Onnx`] when the library cannot be loaded.
pub fn onnx_environment(runtime: &Path) -> Result<ort::environment::Environment, Features2dError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        ort::init_from(runtime)
            .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", runtime.display()))?
            .with_name("universal6d")
            .build()
            .map_err(|e| format!("cannot create the ONNX Runtime environment: {e}"))
    })
    .clone()
    .map_err(Features2dError::Onnx)
}

impl OnnxVit {
    /// Loads the runtime library and the model.
    ///
    /// # Errors
    /// [`Features2dError::Onnx`] when the library or model is missing, not
    /// loadable, or the configuration is inconsistent.
    pub fn new(config: OnnxVitConfig) -> Result<Self, Features2dError> {
        if config.patch == 0
            || config.input_size < config.patch
            || !config.input_size.is_multiple_of(config.patch)
        {
            return Err(Features2dError::Onnx(format!(
                "input_size {} must be a positive multiple of the patch size {}",
                config.input_size, config.patch
            )));
        }
        if !config.runtime.is_file() {
            return Err(missing("ONNX Runtime library", &config.runtime));
        }
        if !config.model.is_file() {
            return Err(missing("model", &config.model));
        }
        let env = onnx_environment(&config.runtime)?;
        let err = |e: &dyn std::fmt::Display| {
            Features2dError::Onnx(format!("{}: {e}", config.model.display()))
        };
        let mut builder = Session::builder(&env).map_err(|e| err(&e))?;
        builder = builder
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| err(&e))?;
        // Idle ONNX Runtime threads would otherwise spin and steal the cores
        // from the rest of the pipeline (rendering, PCA, RANSAC).
        builder = builder.with_intra_op_spinning(false).map_err(|e| err(&e))?;
        if config.threads > 0 {
            builder = builder
                .with_intra_threads(config.threads)
                .map_err(|e| err(&e))?;
        }
        let session = builder
            .commit_from_file(&config.model)
            .map_err(|e| err(&e))?;
        let outputs: Vec<String> = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        if !outputs.contains(&config.output) {
            return Err(Features2dError::Onnx(format!(
                "{} has no output `{}` (it has {outputs:?})",
                config.model.display(),
                config.output
            )));
        }
        let name = format!("onnx-vit:{}@{}", config.output, config.input_size);
        Ok(Self {
            session: Mutex::new(session),
            config,
            name,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OnnxVitConfig {
        &self.config
    }

    fn input_tensor(
        &self,
        inputs: &[(&RgbImage, Option<CropRect>)],
    ) -> Result<(Vec<CropRect>, Vec<f32>), Features2dError> {
        let s = self.config.input_size;
        let n = (s * s) as usize;
        let mut data = vec![0f32; inputs.len() * 3 * n];
        let mut crops = Vec::with_capacity(inputs.len());
        for (b, (img, crop)) in inputs.iter().enumerate() {
            let crop = crop.unwrap_or_else(|| CropRect::whole(img));
            if crop.width < self.config.patch || crop.height < self.config.patch {
                return Err(Features2dError::TooSmall {
                    what: "crop",
                    width: crop.width,
                    height: crop.height,
                    patch: self.config.patch,
                });
            }
            let resized = resample_crop(img, crop, s, s)?;
            for (i, p) in resized.as_slice().iter().enumerate() {
                for (c, &value) in p.iter().enumerate() {
                    if let Some(slot) = data.get_mut((b * 3 + c) * n + i) {
                        *slot =
                            (f32::from(value) / 255.0 - self.config.mean[c]) / self.config.std[c];
                    }
                }
            }
            crops.push(crop);
        }
        Ok((crops, data))
    }
}

impl FeatureExtractor for OnnxVit {
    fn name(&self) -> &str {
        &self.name
    }

    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        self.extract_batch(&[(image, crop)])?
            .pop()
            .ok_or_else(|| Features2dError::Onnx("empty batch".into()))
    }

    fn extract_batch(
        &self,
        inputs: &[(&RgbImage, Option<CropRect>)],
    ) -> Result<Vec<FeatureMap>, Features2dError> {
        if inputs.is_empty() {
            return Ok(Vec::new());
        }
        let (crops, data) = self.input_tensor(inputs)?;
        let s = i64::from(self.config.input_size);
        let tensor = Tensor::from_array(([inputs.len() as i64, 3, s, s], data))
            .map_err(|e| Features2dError::Onnx(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| Features2dError::Onnx("the session lock is poisoned".into()))?;
        let outputs = session
            .run(ort::inputs![self.config.input_name.as_str() => tensor])
            .map_err(|e| Features2dError::Onnx(format!("inference failed: {e}")))?;
        let value = outputs
            .get(self.config.output.as_str())
            .ok_or_else(|| Features2dError::Onnx(format!("no output `{}`", self.config.output)))?;
        let (shape, tokens) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| Features2dError::Onnx(e.to_string()))?;
        let g = (self.config.input_size / self.config.patch) as usize;
        let dims: Vec<i64> = shape.iter().copied().collect();
        let [batch, count, channels] = dims.as_slice() else {
            return Err(Features2dError::Onnx(format!(
                "output `{}` has shape {dims:?}, expected [batch, tokens, channels]",
                self.config.output
            )));
        };
        let (batch, count, channels) = (*batch as usize, *count as usize, *channels as usize);
        if batch != inputs.len() || count != self.config.skip_tokens + g * g {
            return Err(Features2dError::Onnx(format!(
                "output `{}` has shape {dims:?}; expected [{}, {} + {g}x{g}, C]: check patch and skip_tokens",
                self.config.output,
                inputs.len(),
                self.config.skip_tokens
            )));
        }
        crops
            .iter()
            .enumerate()
            .map(|(b, crop)| {
                let start = (b * count + self.config.skip_tokens) * channels;
                let feats = tokens
                    .get(start..start + g * g * channels)
                    .ok_or_else(|| Features2dError::Onnx("output too short".into()))?;
                FeatureMap::new(
                    g,
                    g,
                    channels,
                    feats.to_vec(),
                    *crop,
                    self.config.input_size,
                )
            })
            .collect()
    }
}
