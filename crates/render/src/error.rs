/// Errors of the renderers.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// The mesh, pose or intrinsics are invalid (the message names the field).
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// The pose has a non-finite or non-positive component.
    #[error("invalid pose: {0}")]
    InvalidPose(String),
    /// The requested image is larger than the renderer allows.
    #[error(
        "image of {width}x{height} pixels exceeds the limit of {limit} pixels; render a crop instead"
    )]
    ImageTooLarge {
        /// Width asked for.
        width: u32,
        /// Height asked for.
        height: u32,
        /// The limit (pixels).
        limit: u64,
    },
    /// An option is out of range.
    #[error("invalid render option {field} = {value} ({hint})")]
    InvalidOption {
        /// The option.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The valid range.
        hint: &'static str,
    },
    /// Soft-silhouette inputs disagree (vertex count vs gradient length...).
    #[error("soft silhouette: {0}")]
    SoftSilhouette(String),
    /// No GPU adapter or device could be obtained (wgpu backend). Callers
    /// fall back to [`crate::CpuRasterizer`].
    #[error(
        "no GPU adapter available ({0}); use CpuRasterizer, or install a Vulkan driver (on Debian: apt-get install mesa-vulkan-drivers)"
    )]
    NoAdapter(String),
    /// A GPU operation failed (wgpu backend).
    #[error("GPU error: {0}")]
    Gpu(String),
}
