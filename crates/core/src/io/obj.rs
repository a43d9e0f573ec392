use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};

use super::image_io::load_rgb;
use crate::{CoreError, Mesh, Result, RgbImage};

/// Loads a Wavefront OBJ mesh with its MTL materials.
///
/// All objects and groups of the file are merged into one [`Mesh`]
/// (triangulated, one index per vertex). Appearance is carried as follows:
/// * every vertex gets the diffuse colour `Kd` of its material as vertex
///   colour (white when the material has none; no colours at all when the
///   file has no materials and no per-vertex colours);
/// * the diffuse texture (`map_Kd`) used by the most triangles becomes
///   [`Mesh::texture`], and the vertices of that material keep their UVs;
/// * vertices of other textured materials get `Kd` times the mean colour of
///   their texture (one texture per mesh is what the renderers take), and
///   [`Mesh::NO_UV`].
///
/// A missing MTL file or texture is not an error: the mesh loads untextured.
///
/// # Errors
/// [`CoreError::MeshParse`] when the file is missing or malformed (for
/// example an out-of-range face index), [`CoreError::InvalidMesh`] when it
/// parses to no triangles or non-finite coordinates.
pub fn load_obj(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj(path, &opts).map_err(|e| CoreError::MeshParse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let materials = materials.unwrap_or_default();
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();

    // Pick the texture that covers most triangles.
    let mut tri_per_texture: HashMap<&str, usize> = HashMap::new();
    for m in &models {
        if let Some(tex) = m
            .mesh
            .material_id
            .and_then(|id| materials.get(id))
            .and_then(|mat| mat.diffuse_texture.as_deref())
            && m.mesh.texcoords.len() == m.mesh.positions.len() / 3 * 2
        {
            *tri_per_texture.entry(tex).or_default() += m.mesh.indices.len() / 3;
        }
    }
    let mut ranked: Vec<(&str, usize)> = tri_per_texture.into_iter().collect();
    ranked.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let main_texture: Option<(String, RgbImage)> = ranked.first().and_then(|(name, _)| {
        load_rgb(texture_path(&dir, name))
            .ok()
            .map(|t| ((*name).to_string(), t))
    });
    let mut mean_colours: HashMap<String, [f32; 3]> = HashMap::new();

    let any_colour =
        !materials.is_empty() || models.iter().any(|m| !m.mesh.vertex_color.is_empty());
    let mut mesh = Mesh {
        positions: Vec::new(),
        triangles: Vec::new(),
        normals: Some(Vec::new()),
        uvs: main_texture.as_ref().map(|_| Vec::new()),
        colors: any_colour.then(Vec::new),
        texture: None,
    };
    for m in &models {
        let tm = &m.mesh;
        let n = tm.positions.len() / 3;
        let base = u32::try_from(mesh.positions.len()).map_err(|_| too_big(path))?;
        mesh.positions.extend(
            tm.positions
                .chunks_exact(3)
                .map(|c| Point3::new(c[0], c[1], c[2])),
        );
        for tri in tm.indices.chunks_exact(3) {
            if tri.iter().any(|&i| i as usize >= n) {
                return Err(CoreError::MeshParse {
                    path: path.to_path_buf(),
                    reason: format!("object `{}` has a face index past its {n} vertices", m.name),
                });
            }
            mesh.triangles
                .push([tri[0] + base, tri[1] + base, tri[2] + base]);
        }
        // Normals: keep only when every object has them.
        if tm.normals.len() == n * 3 {
            if let Some(ns) = &mut mesh.normals {
                ns.extend(tm.normals.chunks_exact(3).map(|c| {
                    Vector3::new(c[0], c[1], c[2])
                        .try_normalize(1e-12)
                        .unwrap_or_else(Vector3::zeros)
                }));
            }
        } else {
            mesh.normals = None;
        }
        let material = tm.material_id.and_then(|id| materials.get(id));
        let tex_name = material.and_then(|mat| mat.diffuse_texture.as_deref());
        let is_main = matches!((&main_texture, tex_name), (Some((main, _)), Some(t)) if main == t)
            && tm.texcoords.len() == n * 2;
        if let Some(uvs) = &mut mesh.uvs {
            if is_main {
                uvs.extend(tm.texcoords.chunks_exact(2).map(|c| [c[0], c[1]]));
            } else {
                uvs.extend(std::iter::repeat_n(Mesh::NO_UV, n));
            }
        }
        if let Some(colors) = &mut mesh.colors {
            if material.is_none() && tm.vertex_color.len() == n * 3 {
                colors.extend(tm.vertex_color.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
            } else {
                let kd = material.and_then(|mat| mat.diffuse).unwrap_or([1.0; 3]);
                let tint = match tex_name {
                    Some(t) if !is_main => *mean_colours
                        .entry(t.to_string())
                        .or_insert_with(|| mean_texture_colour(&dir, t)),
                    _ => [1.0; 3],
                };
                let c = [kd[0] * tint[0], kd[1] * tint[1], kd[2] * tint[2]];
                colors.extend(std::iter::repeat_n(c, n));
            }
        }
    }
    mesh.texture = main_texture.map(|(_, t)| t);
    let non_finite = mesh
        .positions
        .iter()
        .any(|p| !p.iter().all(|v| v.is_finite()));
    if let Some((line, text)) = non_finite.then(|| first_non_finite_vertex(path)).flatten() {
        return Err(CoreError::InvalidMesh {
            origin: Some(path.to_path_buf()),
            reason: format!("line {line}: vertex `{text}` has a non-finite coordinate"),
        });
    }
    mesh.validate_from(Some(path.to_path_buf()))?;
    Ok(mesh)
}

/// The file's first `v` line (1-based number and text) with a coordinate
/// that is not a finite number, so that the error names the file's line
/// rather than an index after re-indexing.
fn first_non_finite_vertex(path: &Path) -> Option<(usize, String)> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines().enumerate().find_map(|(i, l)| {
        let mut it = l.split_whitespace();
        if it.next() != Some("v") {
            return None;
        }
        let bad = it
            .take(3)
            .any(|t| !t.parse::<f32>().is_ok_and(f32::is_finite));
        bad.then(|| (i + 1, l.trim().chars().take(80).collect()))
    })
}

fn too_big(path: &Path) -> CoreError {
    CoreError::InvalidMesh {
        origin: Some(path.to_path_buf()),
        reason: "more than 2^32 vertices".into(),
    }
}

fn texture_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(name.replace('\\', "/"))
}

/// Mean colour in `[0, 1]` of a texture; white when it cannot be read.
fn mean_texture_colour(dir: &Path, name: &str) -> [f32; 3] {
    match load_rgb(texture_path(dir, name)) {
        Ok(img) if !img.as_slice().is_empty() => {
            let mut sum = [0f64; 3];
            for p in img.as_slice() {
                for (s, &c) in sum.iter_mut().zip(p) {
                    *s += f64::from(c);
                }
            }
            let n = img.as_slice().len() as f64 * 255.0;
            sum.map(|s| (s / n) as f32)
        }
        _ => [1.0; 3],
    }
}
