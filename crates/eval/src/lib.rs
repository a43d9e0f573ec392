//! # universal6d-eval — NOCS metrics, datasets and the trivial baseline
//!
//! The category-level metrics of NOCS (Wang et al. 2019, `utils.py` of
//! hughw19/NOCS_CVPR2019) used by the paper's Table 1:
//!
//! * [`iou_3d`]: IoU of the camera-frame axis-aligned boxes of the two posed
//!   object boxes (8 corners of `extents` centred at the origin through each
//!   `sRT`). For symmetric categories the estimate is rotated about its `y`
//!   axis over 20 angles in `[0, 2π]` (NOCS' `linspace(0, 2π, 20)`) and the
//!   best IoU kept. [`IouMode::Legacy`] reproduces the original code, which
//!   reduces `np.amax(axis=0)` over x/y/z instead of over the corners (NOCS
//!   issue #47); [`IouMode::Corrected`] reduces over the corners, as Wild6D
//!   fixed it. Tables say which they used.
//! * [`pose_errors`]: rotation error in degrees (scale removed by
//!   `cbrt(det)`; symmetric categories: the angle between the rotated `y`
//!   axes; others: the geodesic angle; the arccos argument clamped) and
//!   translation error in centimetres.
//! * [`AccuracyTable`]: accuracies at IoU 0.25/0.5, 5°2cm, 5°5cm, 10°2cm and
//!   10°5cm, averaged per category and then over categories.
//!
//! Datasets and baselines:
//!
//! * [`NocsDataset`]: the NOCS / REAL275 / CAMERA25 reader (colour, 16-bit
//!   depth in mm, instance mask, meta) with ground truth from the GT pickles
//!   (`gts/<split>/results_*.pkl`, numpy arrays read in Rust by
//!   [`load_gt_pickle`]) or, without a pickle, from the coordinate map (how
//!   NOCS made its GT). Mask R-CNN detection pickles are not read yet: masks
//!   come from the dataset's instance masks.
//! * [`trivial_baseline`]: the first row of every table (plane normal as up,
//!   facing the camera, depth centroid pushed back, mean size).
//! * The synthetic benchmark's scenes live in `universal6d-synth`.
//!
//! Runs across machines:
//!
//! * [`Shard`]: shard `i` of `n` of a dataset's objects, by a fixed hash of
//!   the object id (also from a Slurm job array's or a Kubernetes Indexed
//!   Job's environment);
//! * [`records`]: the per-object files a run writes (`<id>.json`,
//!   `gt.json` with the baseline, `run.json`), read back exactly;
//! * [`merge`]: the tables of any set of output folders, with missing and
//!   duplicated objects reported.
//!
//! Symmetry: bottle, bowl and can always; mug when its handle is not
//! visible (`handle_visible = false`). The paper treats mugs as symmetric;
//! pass `handle_visible = false` for every mug to follow it.
//!
//! ```
//! use universal6d_core::{Category, Sim3};
//! use universal6d_eval::{iou_3d, pose_errors, IouMode, ObjectPose};
//! use nalgebra::Vector3;
//!
//! let gt = ObjectPose::new(Category::Laptop, Sim3::identity(), Vector3::new(1.0, 2.0, 3.0));
//! let mut est = gt.clone();
//! est.pose.translation.x = 0.5;
//! assert!((iou_3d(&gt, &est, IouMode::Corrected) - 1.0 / 3.0).abs() < 1e-12);
//! let (rot, cm) = pose_errors(&gt, &est);
//! assert!(rot.abs() < 1e-9 && (cm - 50.0).abs() < 1e-9);
//! ```

mod baseline;
mod merge;
mod metrics;
mod nocs;
mod perturb;
mod pickle;
pub mod records;
mod shard;
mod tracking;

pub use baseline::{baseline_of_size, mean_size, trivial_baseline};
pub use merge::{Merged, merge};
pub use metrics::{
    AccuracyTable, COLUMNS, EXTRA_COLUMNS, FLIP_DEG, FlipStats, IouMode, ObjectPose, ObjectResult,
    iou_3d, pose_errors,
};
pub use nocs::{GtSource, NocsDataset, NocsFrame, NocsObject, Skipped, load_frame};
pub use perturb::{Perturbation, Perturbed, parse_perturbations};
pub use pickle::{PickleObject, load_gt_pickle};
pub use shard::Shard;
pub use tracking::{
    DRIFT_EARLY, DRIFT_SLACK, Drift, SequenceDir, TRACKING_COLUMNS, Track, TrackingRow,
    TrackingTable,
};

use std::path::PathBuf;

/// Errors of the dataset readers and the baseline, naming the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file's content is not what the format says.
    #[error("{}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A required file or folder does not exist.
    #[error("{}: {hint}", path.display())]
    Missing {
        /// What was looked for.
        path: PathBuf,
        /// What to do.
        hint: String,
    },
    /// A perturbation that cannot be parsed.
    #[error("{0}")]
    Perturbation(String),
    /// A shard that cannot be parsed or is out of range.
    #[error("{0}")]
    Shard(String),
    /// The baseline could not guess.
    #[error("trivial baseline: {0}")]
    Baseline(String),
    /// Image, mesh or geometry errors.
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// Fitting errors.
    #[error(transparent)]
    Registration(#[from] universal6d_registration::RegistrationError),
}
