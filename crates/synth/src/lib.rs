//! # universal6d-synth — the synthetic benchmark's scenes
//!
//! The evaluation side of the pipeline issue, kept out of
//! `universal6d-eval` (metrics only) so each crate reads in one sitting.
//! The paper evaluates on REAL275 only; a benchmark that can be regenerated
//! on any machine needs scenes whose ground truth is exact, so this crate
//! builds them:
//!
//! * [`instance`]: procedural instances of the six NOCS categories with
//!   intra-category variation — lathe profiles for bottle, bowl, can and
//!   mug bodies, a handle for mugs, base + screen with a random hinge angle
//!   for laptops, body + lens + grip for cameras — painted with a random
//!   [`Paint`] (plain, stripes, checker, label);
//! * [`generate`]: a seeded tabletop scene (3–5 objects on a tiled table,
//!   some tilted off upright), seen by a REAL275 camera 0.5–1.2 m away at
//!   10–70° elevation with up to ±45° roll; depth gets noise growing with
//!   `z²`, random and edge dropouts and millimetre quantisation; masks are
//!   dilated or eroded by up to 3 pixels;
//! * [`Sequence`]: a seeded RGB-D sequence for tracking — one layout seen
//!   by a camera on a smooth path (up to 30 degrees per second, 0.5-1.2 m),
//!   optionally with an object turning on the table and an occluder
//!   crossing the view; frames are rendered on demand with their ground
//!   truth;
//! * [`reference_instance`]: the reference mesh of a category — a
//!   *different* instance with its own paint, normalised to the NOCS frame.
//!
//! ```
//! use universal6d_synth::{generate, SceneConfig};
//!
//! let scene = generate(3, &SceneConfig::default()).unwrap();
//! assert!(!scene.objects.is_empty());
//! for o in &scene.objects {
//!     // metric box = scale * extents; canonical extents have unit diagonal
//!     assert!((o.extents.norm() - 1.0).abs() < 1e-5);
//! }
//! ```

mod paint;
mod scene;
mod sequence;
mod shapes;

pub use paint::{Paint, Pattern};
pub use scene::{HANDLE_VISIBLE_PX, Scene, SceneConfig, SceneObject, generate, reference_instance};
pub use sequence::{Sequence, SequenceConfig, SequenceFrame};
pub use shapes::{instance, table};

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// A category without a procedural model.
    #[error("no procedural model for category {0:?}; use one of the six NOCS categories")]
    Unsupported(String),
    /// An invalid [`SceneConfig`].
    #[error("invalid scene configuration: {0}")]
    Config(String),
    /// Mesh or image construction failed.
    #[error(transparent)]
    Core(#[from] universal6d_core::CoreError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] universal6d_render::RenderError),
}
