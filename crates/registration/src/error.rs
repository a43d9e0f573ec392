/// Why a point configuration cannot determine a transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Degeneracy {
    /// All source (or all target) points coincide: no rotation or scale.
    CoincidentPoints,
    /// The points lie on a line: the rotation about it is undetermined.
    CollinearPoints,
}

/// Errors of the registration solvers and the RANSAC driver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RegistrationError {
    /// Fewer correspondences than the solver needs.
    #[error("need at least {needed} correspondences, got {got}")]
    TooFewPoints {
        /// Minimum count.
        needed: usize,
        /// Count given.
        got: usize,
    },
    /// Source and target lists (or weights) differ in length.
    #[error("{what}: {left} vs {right} entries; give one per correspondence")]
    LengthMismatch {
        /// Which lists.
        what: &'static str,
        /// First length.
        left: usize,
        /// Second length.
        right: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{which}[{index}] is not finite")]
    NonFinite {
        /// `src`, `dst` or `weights`.
        which: &'static str,
        /// The index.
        index: usize,
    },
    /// A weight is negative, or all weights are zero.
    #[error("weights must be non-negative with a positive sum ({0})")]
    InvalidWeights(String),
    /// The points do not determine the transform.
    #[error("degenerate point configuration: {0:?}")]
    Degenerate(Degeneracy),
    /// The SVD did not converge (only seen with extreme magnitudes).
    #[error("the 3x3 SVD did not converge")]
    SvdFailed,
    /// A RANSAC configuration value is out of range.
    #[error("invalid RANSAC config: {field} = {value} ({hint})")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The valid range.
        hint: &'static str,
    },
}
