use std::path::PathBuf;

/// Errors of the core types and loaders. Each variant names the offending file
/// or field and, where one exists, the fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An image file is truncated, corrupt or in an unsupported format.
    #[error("cannot decode image {path}: {reason} (expected a valid PNG or JPEG file)")]
    ImageDecode {
        /// The file.
        path: PathBuf,
        /// What the decoder reported.
        reason: String,
    },
    /// A setting (an argument, not a file) is out of range.
    #[error("{name} = {value} is invalid: expected {expected}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is valid.
        expected: &'static str,
    },
    /// An image has a pixel format the loader does not accept.
    #[error("image {path} has pixel format {found}; {expected}")]
    ImageFormat {
        /// The file.
        path: PathBuf,
        /// The format found.
        found: String,
        /// What was expected, and how to fix it.
        expected: String,
    },
    /// An image could not be written.
    #[error("cannot write image {path}: {reason}")]
    ImageEncode {
        /// The file.
        path: PathBuf,
        /// What the encoder reported.
        reason: String,
    },
    /// A mesh file could not be parsed.
    #[error("cannot parse mesh {path}: {reason}")]
    MeshParse {
        /// The file.
        path: PathBuf,
        /// What the parser reported.
        reason: String,
    },
    /// A mesh has invalid content (no triangles, an out-of-range index, a NaN
    /// coordinate, mismatched attribute lengths).
    #[error("invalid mesh{}: {reason}", fmt_origin(.origin))]
    InvalidMesh {
        /// The file the mesh came from, when known.
        origin: Option<PathBuf>,
        /// What is wrong, naming the field.
        reason: String,
    },
    /// Camera intrinsics are unusable.
    #[error("invalid intrinsics: {field} = {value} ({hint})")]
    InvalidIntrinsics {
        /// The field (`fx`, `fy`, `cx`, `cy`, `width`, `height`).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What a valid value looks like.
        hint: &'static str,
    },
    /// Buffer length and image size disagree, or two images that must match
    /// in size do not.
    #[error("size mismatch in {what}: {found} where {expected} was expected")]
    SizeMismatch {
        /// Which buffers or images.
        what: String,
        /// What was found (e.g. `640x480`).
        found: String,
        /// What was expected.
        expected: String,
    },
    /// A transform parameter is invalid (non-positive or non-finite scale,
    /// non-finite translation, a matrix that is not a similarity).
    #[error("invalid transform: {0}")]
    InvalidTransform(String),
    /// A text file (NOCS meta, bbox) has a malformed line.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// One-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A mask without a chosen id has no foreground, or several ids.
    #[error(
        "mask {path}: {}",
        if present.is_empty() {
            "the mask has no foreground (only 0 and 255, which are background)".to_string()
        } else {
            format!("the mask holds instance ids {present:?}; choose one (--mask-id on the command line)")
        }
    )]
    AmbiguousMask {
        /// The mask file.
        path: PathBuf,
        /// The ids other than 0 and 255 that occur.
        present: Vec<u8>,
    },
    /// A requested instance id does not occur in a mask.
    #[error("instance id {id} does not occur in mask {path} (ids present: {present:?})")]
    MissingInstance {
        /// The mask file.
        path: PathBuf,
        /// The id asked for.
        id: u8,
        /// The ids that do occur.
        present: Vec<u8>,
    },
}

fn fmt_origin(origin: &Option<PathBuf>) -> String {
    match origin {
        Some(p) => format!(" from {}", p.display()),
        None => String::new(),
    }
}
