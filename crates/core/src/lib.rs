//! # universal6d-core — the types every stage of universal6d shares
//!
//! This crate is the foundation of the zero-shot category-level pose estimator
//! of "Universal Features Guided Zero-Shot Category-Level Object Pose
//! Estimation" (AAAI 2025). It implements no equation of the paper itself; it
//! fixes the data every stage exchanges: the RGB-D frame and mask of the
//! target, the reference mesh, and the similarity transform `(s, R, T)` of the
//! paper's eq. 4 that the coarse and refinement stages estimate.
//!
//! ## Conventions (followed by every crate of the workspace)
//!
//! * **Camera frame**: OpenCV — `x` right, `y` down, `z` forward, in metres.
//! * **Pixels**: pixel `(u, v)` (column, row, zero-based) covers the square
//!   `[u, u+1) x [v, v+1)`; its centre is at continuous coordinates
//!   `(u + 0.5, v + 0.5)`. [`Intrinsics::cx`]/[`Intrinsics::cy`] are given in
//!   these continuous coordinates. Calibrations written in the OpenCV/NOCS
//!   convention (pixel centres at integers) enter through
//!   [`Intrinsics::from_pixel_center_integer`], which adds the half pixel.
//! * **Poses**: a [`Sim3`] maps object (model) coordinates to camera
//!   coordinates, `x_cam = s * R * x_obj + t`.
//! * **Object frame** of a category reference mesh: NOCS-canonical — `y` up,
//!   centred, bounding-box diagonal about 1. The metric box of an estimate is
//!   `scale * extents` (the NOCS convention).
//! * **Depth**: `f32` metres along the camera `z` axis; `0` or `NaN` means
//!   invalid.
//!
//! ## Example
//!
//! ```
//! use universal6d_core::{Intrinsics, Sim3};
//! use nalgebra::{Point3, Rotation3, Vector3};
//!
//! let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
//! let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0), 0.2)?;
//! let p_cam = pose.apply(&Point3::new(0.5, 0.0, 0.0)); // 0.1 m right of the axis, 1 m away
//! let (u, v) = k.project(&p_cam).expect("in front of the camera");
//! assert!((u - 380.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
//! # Ok::<(), universal6d_core::CoreError>(())
//! ```

mod bbox;
mod camera;
mod category;
mod error;
mod image;
pub mod io;
mod mesh;
mod pointcloud;
mod roll;
mod sim3;

pub use bbox::Aabb;
pub use camera::Intrinsics;
pub use category::Category;
pub use error::CoreError;
pub use image::{DepthImage, Image, Mask, RgbImage, RgbdFrame};
pub use mesh::Mesh;
pub use pointcloud::PointCloud;
pub use roll::{Rolled, roll_rotation};
pub use sim3::{Sim3, rotation_angle};

/// The median of `values` (sorted in place; the mean of the two middle
/// values for an even count); `None` when empty.
///
/// ```
/// let mut v = [3.0, 1.0, 4.0, 2.0];
/// assert_eq!(universal6d_core::median(&mut v), Some(2.5));
/// assert_eq!(universal6d_core::median(&mut []), None);
/// ```
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// Re-export of the linear-algebra crate used in public signatures.
pub use nalgebra;

/// Result alias with [`CoreError`].
pub type Result<T, E = CoreError> = std::result::Result<T, E>;
