//! Set-up shared by the ICP tests: an object rendered on its own, and the
//! refinement target of its own depth under a mask derived from its
//! silhouette.

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Category, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_refine::RefineTarget;
use universal6d_render::{CpuRasterizer, Renderer};
use universal6d_synth::reference_instance;

/// The camera, mug and laptop the ICP tests fit.
#[allow(dead_code)] // not every test file uses it
pub const CATEGORIES: [Category; 3] = [Category::Camera, Category::Mug, Category::Laptop];

/// The reference instance `seed` of `category` at `rotation`, 0.25 m in
/// size at `translation`, rendered in the REAL275 camera; the target of its
/// depth under `mask(silhouette)` (300 points, a 64-pixel crop).
pub fn own_depth(
    category: &Category,
    seed: u64,
    rotation: Rotation3<f64>,
    translation: Vector3<f64>,
    mask: impl FnOnce(&Mask) -> Mask,
) -> (Mesh, Sim3, RefineTarget) {
    let k = Intrinsics::real275();
    let mesh = reference_instance(category, seed).unwrap();
    let gt = Sim3::new(rotation, translation, 0.25).unwrap();
    let r = CpuRasterizer::default().render(&mesh, &gt, &k).unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k).unwrap();
    let target = RefineTarget::from_frame(&frame, &mask(&r.mask), 64, 300).unwrap();
    (mesh, gt, target)
}

/// The mask without the left `fraction` of its column span (a truncated
/// mask, as `eval`'s `occlude=` perturbation makes).
#[allow(dead_code)] // not every test file uses it
pub fn cut_left(m: &Mask, fraction: f64) -> Mask {
    let (u0, _, u1, _) = m.bounding_box().unwrap();
    let cut = u0 + (f64::from(u1 - u0) * fraction).round() as u32;
    Mask::from_fn(m.width(), m.height(), |u, v| {
        u >= cut && m.get(u, v).copied().unwrap_or(false)
    })
}
