use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};

use super::image_io::load_rgb;
use crate::{CoreError, Mesh, Result, RgbImage};

/// A plain OBJ (only `v x y z` and `f` lines with vertex indices, plus
/// comments, blank, `s` lines, and `o`/`g` before the first face: what
/// scanners and CAD exporters write for millions of triangles) read as
/// tobj reads it (one model, polygons fanned, vertices in the order faces
/// first use them, unused ones dropped), without tobj's hashing of every
/// face corner. `None` for anything else, which tobj then reads (and
/// reports).
fn plain_obj(bytes: &[u8]) -> Option<tobj::Model> {
    let text = std::str::from_utf8(bytes).ok()?;
    let mut pos: Vec<f32> = Vec::new();
    let mut corners: Vec<usize> = Vec::new();
    let mut face: Vec<usize> = Vec::new();
    let mut name = None;
    for line in text.lines() {
        let mut w = line.split_whitespace();
        match w.next() {
            None => {}
            Some(t) if t.starts_with('#') => {}
            Some("s") => {}
            Some("o" | "g") if corners.is_empty() => {
                name = Some(w.collect::<Vec<_>>().join(" "));
            }
            Some("v") => {
                for _ in 0..3 {
                    pos.push(w.next()?.parse().ok()?);
                }
                if w.next().is_some() {
                    return None;
                }
            }
            Some("f") => {
                face.clear();
                let n = pos.len() / 3;
                for t in w {
                    let i: i64 = t.parse().ok()?;
                    let i = match i {
                        1.. => usize::try_from(i - 1).ok()?,
                        ..0 => n.checked_sub(usize::try_from(-i).ok()?)?,
                        0 => return None,
                    };
                    face.push(i);
                }
                if face.len() < 3 {
                    return None;
                }
                for k in 2..face.len() {
                    corners.extend([face[0], face[k - 1], face[k]]);
                }
            }
            Some(_) => return None,
        }
    }
    let n = pos.len() / 3;
    let mut remap = vec![u32::MAX; n];
    let mut mesh = tobj::Mesh::default();
    for &i in &corners {
        let r = remap.get_mut(i)?;
        if *r == u32::MAX {
            *r = u32::try_from(mesh.positions.len() / 3).ok()?;
            mesh.positions.extend_from_slice(&pos[3 * i..3 * i + 3]);
        }
        mesh.indices.push(*r);
    }
    Some(tobj::Model::new(
        mesh,
        name.unwrap_or_else(|| "unnamed_object".into()),
    ))
}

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
    let plain = std::fs::read(path).ok().and_then(|b| plain_obj(&b));
    let (models, materials) = match plain {
        Some(model) => (vec![model], Ok(Vec::new())),
        None => tobj::load_obj(path, &opts).map_err(|e| CoreError::MeshParse {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?,
    };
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn via_tobj(text: &str) -> tobj::Model {
        let p = std::env::temp_dir().join(format!(
            "u6d-plain-{}-{}.obj",
            std::process::id(),
            text.len()
        ));
        std::fs::write(&p, text).unwrap();
        let opts = tobj::LoadOptions {
            single_index: true,
            triangulate: true,
            ignore_points: true,
            ignore_lines: true,
        };
        let (mut models, _) = tobj::load_obj(&p, &opts).unwrap();
        let _ = std::fs::remove_file(&p);
        assert_eq!(models.len(), 1);
        models.remove(0)
    }

    #[test]
    fn plain_files_read_as_tobj_reads_them() {
        // Quads, a pentagon, negative indices, an unused vertex (7), a
        // comment, smoothing and an object name before the faces.
        let text = "# scan\no part\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\nv 2 2 2\nv 9 9 9\ns off\nf 1 2 3 4\nf 4 3 -3 -4\nf 2 3 5 4 1\n\nf 6 1 2\n";
        let ours = plain_obj(text.as_bytes()).unwrap();
        let theirs = via_tobj(text);
        assert_eq!(ours.mesh.positions, theirs.mesh.positions);
        assert_eq!(ours.mesh.indices, theirs.mesh.indices);
        assert!(ours.mesh.normals.is_empty() && ours.mesh.texcoords.is_empty());
        assert_eq!(
            ours.mesh.positions.len() / 3,
            6,
            "the unused vertex is dropped"
        );
    }

    #[test]
    fn anything_else_goes_to_tobj() {
        for text in [
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n",
            "v 0 0 0 1 0 0\nv 1 0 0 1 0 0\nv 0 1 0 1 0 0\nf 1 2 3\n",
            "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\ng second\nf 3 2 1\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            "v 0 0 0\nv 1 0 0\nf 1 2\n",
            "v 0 0 x\n",
        ] {
            assert!(plain_obj(text.as_bytes()).is_none(), "{text}");
        }
    }
}
