//! Loading meshes (OBJ with MTL textures, PLY, glTF 2.0 / GLB), colour and depth
//! images (PNG, JPEG, 16-bit depth PNG), and NOCS-format instance masks and
//! meta files.
//!
//! Every loader names the file in its error and never panics on malformed
//! input.

mod gltf_io;
mod image_io;
mod nocs;
mod obj;
mod ply;

pub use gltf_io::load_gltf;
pub use image_io::{load_depth, load_rgb, save_depth, save_gray, save_rgb};
pub use nocs::{NocsInstance, instance_masks, load_instance_ids, load_nocs_meta};
pub use obj::load_obj;
pub use ply::{load_ply, ply_bytes, save_ply};

use std::path::Path;

use crate::{CoreError, Mesh, Result};

/// Loads a mesh, choosing the reader by extension (`.obj`, `.ply`, `.gltf`, `.glb`).
///
/// # Errors
/// [`CoreError::MeshParse`] for an unknown extension or unparsable file,
/// [`CoreError::InvalidMesh`] for invalid content.
pub fn load_mesh(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    if path.is_dir() {
        return Err(CoreError::MeshParse {
            path: path.to_path_buf(),
            reason: "is a folder; expected a mesh file (.obj, .ply, .gltf or .glb)".into(),
        });
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("obj") => load_obj(path),
        Some("gltf" | "glb") => load_gltf(path),
        Some("ply") => load_ply(path),
        _ => Err(CoreError::MeshParse {
            path: path.to_path_buf(),
            reason: "unknown mesh format: use a .obj, .ply, .gltf or .glb file".into(),
        }),
    }
}
