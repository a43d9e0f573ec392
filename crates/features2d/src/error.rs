/// Errors of the feature backends, fusion and PCA.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Features2dError {
    /// The image (or crop) is smaller than one patch of the backend.
    #[error(
        "{what} is {width}x{height} pixels, smaller than one {patch}x{patch} patch; use a larger crop"
    )]
    TooSmall {
        /// What was too small.
        what: &'static str,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// The patch size.
        patch: u32,
    },
    /// A feature buffer does not match its declared grid.
    #[error("feature map buffer has {found} values, expected {expected} ({grid})")]
    BadShape {
        /// Values found.
        found: usize,
        /// Values expected.
        expected: usize,
        /// The declared grid.
        grid: String,
    },
    /// Maps to fuse or compare have different grids.
    #[error("feature maps disagree: {0}")]
    Mismatch(String),
    /// Not enough data for the operation (e.g. PCA on fewer cells than needed).
    #[error("{0}")]
    NotEnoughData(String),
    /// A numerical routine failed.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// An ONNX model or ONNX Runtime problem; the message says what to do.
    #[error("{0}")]
    Onnx(String),
    /// Errors of the core types.
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
}
