//! # universal6d-bop — the BOP benchmark format and its metrics
//!
//! Evaluation (stage 6 of the method) on the datasets where unseen-object
//! pose estimators are compared today (YCB-V, T-LESS, HOPE, HANDAL…),
//! following bop_toolkit's documented conventions:
//!
//! * [`BopDataset`]: the reader of a BOP-layout split (millimetres in the
//!   files, metres inside; `cam_R_m2c` row-major; `depth_scale` per image;
//!   `mask_visib/`; symmetries from `models/models_info.json`);
//! * [`write_synthetic`]: the synthetic benchmark's scenes written in that
//!   layout, so that the reader is tested on a round trip;
//! * [`results_csv`] / [`check_results_csv`]: the results file that the
//!   BOP toolkit and evaluation server accept
//!   (`scene_id,im_id,obj_id,score,R,t,time`);
//! * [`metrics`]: the BOP19 errors MSSD, MSPD and VSD (VSD rendered with
//!   the project's CPU rasteriser) and their average recalls,
//!   `AR = (AR_VSD + AR_MSSD + AR_MSPD) / 3`;
//! * [`evaluate`]: any estimators (closures) run over a split's targets,
//!   scored, with their results CSV rows.
//!
//! ```
//! use universal6d_bop::metrics::{mssd, symmetries};
//! use universal6d_bop::ModelInfo;
//! use universal6d_core::Sim3;
//! use nalgebra::{Point3, Vector3};
//!
//! let pts = [Point3::new(0.05, 0.0, 0.0), Point3::new(-0.05, 0.02, 0.01)];
//! let gt = Sim3::rigid(nalgebra::Rotation3::identity(), Vector3::new(0.0, 0.0, 0.7));
//! let mut est = gt;
//! est.translation.x += 0.01;
//! let info = ModelInfo::new(0.1);
//! let e = mssd(&est, &gt, &pts, &symmetries(&info));
//! assert!((e - 0.01).abs() < 1e-12);
//! ```

mod dataset;
mod evaluate;
pub mod metrics;
mod results;
mod write;

pub use dataset::{
    BopDataset, BopImage, BopScene, ContinuousSymmetry, GtInstance, ModelInfo, Target,
};
pub use evaluate::{Evaluation, Guess, Method, MethodResult, Query, evaluate};
pub use results::{HEADER, ResultRow, check_results_csv, results_csv};
pub use write::{
    DEPTH_SCALE_MM, MIN_VISIB_FRACT, Written, diameter, object_categories, write_synthetic,
};

use std::path::PathBuf;

/// Errors of the BOP reader, writer and metrics, naming the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BopError {
    /// A file could not be read or written.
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
    /// Image, mesh or geometry errors.
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// Rendering errors (VSD, the writer's masks).
    #[error(transparent)]
    Render(#[from] universal6d_render::RenderError),
    /// Scene generation errors.
    #[error(transparent)]
    Synth(#[from] universal6d_synth::SynthError),
}
