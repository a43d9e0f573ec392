//! # universal6d-render — reference views and silhouettes
//!
//! The coarse stage (paper 3.2 and appendix 1.1) renders the reference mesh
//! from four views (front, back, two sides) and again at every updated pose;
//! the refinement stage (3.3) compares the posed mesh's silhouette with the
//! target mask in its mask loss `L_m = 1 − IoU(M_r, M_t)`. This crate renders
//! both:
//!
//! * [`Renderer`] — the trait: a [`Mesh`] at a
//!   [`Sim3`] pose through
//!   [`Intrinsics`] gives a [`Rendering`]:
//!   colour, depth, mask, per-pixel **object coordinates** (so a reference
//!   keypoint lifts to a model point with no depth noise), triangle id and
//!   barycentrics.
//! * [`CpuRasterizer`] — the exact, deterministic, parallel default.
//! * `WgpuRenderer` — the same outputs from WGSL shaders (cargo feature `wgpu`).
//! * [`canonical_views`], [`crop_intrinsics`] — view planning.
//! * [`SoftSilhouette`] — the differentiable soft silhouette (SoftRas-style
//!   sigmoid of the signed squared distance to the nearest projected
//!   triangles) and its gradient with respect to every projected vertex.
//! * [`lod`] — meshes simplified to a triangle budget (meshoptimizer): the
//!   references' bound on load, and the silhouette's proxy in the refinement.
//!
//! ## Example
//!
//! ```
//! use universal6d_core::{Intrinsics, Mesh, Sim3};
//! use universal6d_render::{CpuRasterizer, Renderer};
//! use nalgebra::{Point3, Rotation3, Vector3};
//!
//! // A square of side 0.2 m, 1 m in front of the camera.
//! let mesh = Mesh::new(
//!     vec![Point3::new(-0.1, -0.1, 0.0), Point3::new(0.1, -0.1, 0.0), Point3::new(0.1, 0.1, 0.0), Point3::new(-0.1, 0.1, 0.0)],
//!     vec![[0, 1, 2], [0, 2, 3]],
//! )?;
//! let k = Intrinsics::new(500.0, 500.0, 64.0, 64.0, 128, 128)?;
//! let pose = Sim3::rigid(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0));
//! let r = CpuRasterizer::default().render(&mesh, &pose, &k)?;
//! assert_eq!(r.mask.count(), 100 * 100); // 0.2 m at 1 m with f = 500 px
//! assert!((r.depth.get(64, 64).copied().unwrap_or(0.0) - 1.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod cpu;
mod error;
pub mod lod;
mod rendering;
mod soft;
#[cfg(any(test, feature = "test-utils"))]
pub mod testmesh;
mod views;
#[cfg(feature = "wgpu")]
mod wgpu_backend;

pub use cpu::CpuRasterizer;
pub use error::RenderError;
pub use rendering::{NO_TRIANGLE, Rendering, Shading, VisibilityBuffer, resolve, sample_texture};
pub use soft::{SoftSilhouette, SoftSilhouetteParams};
pub use views::{ViewPlan, canonical_views, crop_intrinsics, look_at};
#[cfg(feature = "wgpu")]
pub use wgpu_backend::WgpuRenderer;

use universal6d_core::{Intrinsics, Mesh, Sim3};

/// A renderer of posed meshes. Object-safe and `Send + Sync`, so a pipeline
/// can hold `Box<dyn Renderer>` and share it across threads.
pub trait Renderer: Send + Sync {
    /// Renders `mesh` at `pose` (object to camera) through `intrinsics`; the
    /// image size is `intrinsics.width x intrinsics.height`.
    ///
    /// A mesh entirely behind the camera or off-screen is not an error: the
    /// rendering comes back with [`Rendering::empty`] set.
    ///
    /// # Errors
    /// [`RenderError`] for invalid inputs or a failing backend.
    fn render(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        intrinsics: &Intrinsics,
    ) -> Result<Rendering, RenderError>;

    /// A short name of the backend (`cpu`, `wgpu`).
    fn name(&self) -> &'static str;
}
