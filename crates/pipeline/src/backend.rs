//! Choosing the 2D feature backend: DINOv2 ViT-S/14, provisioned into the
//! cache on first use ([`universal6d_features2d::models::provision`]), or
//! the embedded classical descriptor when DINOv2 cannot be had.

use std::sync::Arc;

use universal6d_features2d::models::Provision;
use universal6d_features2d::{DenseDescriptor, FeatureExtractor};

use crate::PipelineError;

/// The DINOv2 block whose tokens are read (the paper's layer 9 of 12).
pub const DINOV2_BLOCK: usize = 9;
/// The DINOv2 input side, pixels.
pub const DINOV2_INPUT: u32 = 224;

/// Which 2D feature backend to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// DINOv2 (provisioned when absent); the descriptor only when
    /// provisioning is impossible here (offline, no Python or pip, no
    /// network, no wheel for the platform, built without `onnx`).
    #[default]
    Auto,
    /// DINOv2 or an error.
    Dinov2,
    /// The classical descriptor (a fallback, not the paper's features).
    Descriptor,
}

/// The backend [`choose_backend`] settled on.
#[derive(Clone)]
#[non_exhaustive]
pub struct ChosenBackend {
    /// The extractor.
    pub extractor: Arc<dyn FeatureExtractor>,
    /// A label for reports, e.g. `DINOv2 ViT-S/14 b9@224`.
    pub label: String,
    /// Why DINOv2 was not used and what to do, when [`Backend::Auto`] fell
    /// back to the descriptor.
    pub fallback: Option<String>,
}

impl std::fmt::Debug for ChosenBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChosenBackend")
            .field("label", &self.label)
            .field("fallback", &self.fallback)
            .finish()
    }
}

/// DINOv2 ViT-S/14 (block [`DINOV2_BLOCK`] at [`DINOV2_INPUT`] px) from the
/// model cache, provisioned first when absent (unless `how.offline`).
/// Progress lines go to `log`.
///
/// # Errors
/// [`PipelineError::Provision`] when the models cannot be had,
/// [`PipelineError::Unavailable`] when built without the `onnx` feature,
/// [`PipelineError::Features`] when ONNX Runtime or the model fail to load.
pub fn dinov2(
    how: Provision,
    log: &mut dyn FnMut(&str),
) -> Result<Arc<dyn FeatureExtractor>, PipelineError> {
    #[cfg(feature = "onnx")]
    {
        use universal6d_features2d::models::{cache_dir, provision};
        use universal6d_features2d::{OnnxVit, OnnxVitConfig};
        // `OnnxVitConfig::dinov2` reads the same cache (or `ORT_DYLIB_PATH`).
        provision(&cache_dir(), how, log)?;
        let config = OnnxVitConfig::dinov2(DINOV2_BLOCK, DINOV2_INPUT);
        Ok(Arc::new(OnnxVit::new(config)?))
    }
    #[cfg(not(feature = "onnx"))]
    {
        let _ = (how, log);
        Err(PipelineError::Unavailable(
            "DINOv2 needs the `onnx` feature of universal6d-pipeline (or of universal6d-cli, on by default)"
                .into(),
        ))
    }
}

fn descriptor(fallback: Option<String>) -> ChosenBackend {
    ChosenBackend {
        extractor: Arc::new(DenseDescriptor::default()),
        label: "descriptor (classical fallback)".into(),
        fallback,
    }
}

/// The backend `backend` asks for. [`Backend::Auto`] falls back to the
/// descriptor only when provisioning is impossible; a corrupt cache or a
/// runtime that does not load is an error, not a silent downgrade.
///
/// # Errors
/// As [`dinov2`], for [`Backend::Dinov2`] always and for [`Backend::Auto`]
/// when the failure is not one of unavailability.
pub fn choose_backend(
    backend: Backend,
    how: Provision,
    log: &mut dyn FnMut(&str),
) -> Result<ChosenBackend, PipelineError> {
    let label = format!("DINOv2 ViT-S/14 b{DINOV2_BLOCK}@{DINOV2_INPUT}");
    match backend {
        Backend::Descriptor => Ok(descriptor(None)),
        Backend::Dinov2 => Ok(ChosenBackend {
            extractor: dinov2(how, log)?,
            label,
            fallback: None,
        }),
        Backend::Auto => match dinov2(how, log) {
            Ok(extractor) => Ok(ChosenBackend {
                extractor,
                label,
                fallback: None,
            }),
            Err(PipelineError::Provision(e)) if e.is_unavailable() => Ok(descriptor(Some(
                format!("DINOv2 cannot be provisioned here: {e}"),
            ))),
            Err(e @ PipelineError::Unavailable(_)) => Ok(descriptor(Some(e.to_string()))),
            Err(e) => Err(e),
        },
    }
}
