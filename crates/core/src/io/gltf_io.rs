use std::path::Path;

use nalgebra::{Matrix4, Point3, Vector3};

use crate::{CoreError, Image, Mesh, Result, RgbImage};

/// Loads a glTF 2.0 (`.gltf` with its buffers, or binary `.glb`) scene as one
/// mesh: every triangle primitive of the default scene (or the first), with
/// node transforms applied. Base-colour factors become vertex colours; the
/// base-colour texture used by the most triangles becomes [`Mesh::texture`]
/// (UVs converted to the OpenGL convention `v = 1 - v_gltf`), other
/// primitives get [`Mesh::NO_UV`].
///
/// # Errors
/// [`CoreError::MeshParse`] for unreadable or invalid files,
/// [`CoreError::InvalidMesh`] when no triangles result.
pub fn load_gltf(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    let parse_err = |reason: String| CoreError::MeshParse {
        path: path.to_path_buf(),
        reason,
    };
    let (doc, buffers, images) = gltf::import(path).map_err(|e| parse_err(e.to_string()))?;
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| parse_err("the file has no scene".into()))?;

    // Gather (primitive, world transform) pairs.
    let mut stack: Vec<(gltf::Node, Matrix4<f32>)> =
        scene.nodes().map(|n| (n, Matrix4::identity())).collect();
    let mut prims = Vec::new();
    while let Some((node, parent)) = stack.pop() {
        let local = Matrix4::from(node.transform().matrix());
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            for p in mesh.primitives() {
                if p.mode() == gltf::mesh::Mode::Triangles {
                    prims.push((p, world));
                }
            }
        }
        stack.extend(node.children().map(|c| (c, world)));
    }

    // Choose the texture covering the most triangles.
    let mut counts: Vec<(usize, usize)> = Vec::new();
    for (p, _) in &prims {
        if let Some(info) = p.material().pbr_metallic_roughness().base_color_texture() {
            let img = info.texture().source().index();
            let tris = p.indices().map_or(0, |a| a.count() / 3);
            match counts.iter_mut().find(|(i, _)| *i == img) {
                Some(c) => c.1 += tris,
                None => counts.push((img, tris)),
            }
        }
    }
    counts.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let main_image = counts.first().map(|c| c.0);
    let texture = main_image.and_then(|i| images.get(i)).and_then(to_rgb);

    let mut out = Mesh {
        positions: Vec::new(),
        triangles: Vec::new(),
        normals: Some(Vec::new()),
        uvs: texture.as_ref().map(|_| Vec::new()),
        colors: Some(Vec::new()),
        texture: None,
    };
    for (p, world) in prims {
        let reader = p.reader(|b| buffers.get(b.index()).map(|d| d.0.as_slice()));
        let Some(positions) = reader.read_positions() else {
            continue;
        };
        let base = u32::try_from(out.positions.len())
            .map_err(|_| parse_err("more than 2^32 vertices".into()))?;
        let pos: Vec<Point3<f32>> = positions
            .map(|q| world.transform_point(&Point3::from(q)))
            .collect();
        let n = pos.len();
        let indices: Vec<u32> = match reader.read_indices() {
            Some(ix) => ix.into_u32().collect(),
            None => (0..u32::try_from(n).unwrap_or(u32::MAX)).collect(),
        };
        if let Some(bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(parse_err(format!(
                "a primitive index {bad} is past its {n} vertices"
            )));
        }
        out.triangles.extend(
            indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
        out.positions.extend(pos);
        let normal_matrix = world
            .fixed_view::<3, 3>(0, 0)
            .try_inverse()
            .map(|m| m.transpose());
        match (reader.read_normals(), &mut out.normals, normal_matrix) {
            (Some(ns), Some(dst), Some(nm)) => dst.extend(ns.map(|v| {
                (nm * Vector3::from(v))
                    .try_normalize(1e-12)
                    .unwrap_or_else(Vector3::zeros)
            })),
            _ => out.normals = None,
        }
        let material = p.material();
        let pbr = material.pbr_metallic_roughness();
        let factor = pbr.base_color_factor();
        let is_main = pbr
            .base_color_texture()
            .is_some_and(|t| Some(t.texture().source().index()) == main_image);
        if let Some(uvs) = &mut out.uvs {
            match reader.read_tex_coords(0) {
                Some(tc) if is_main => uvs.extend(tc.into_f32().map(|[u, v]| [u, 1.0 - v])),
                _ => uvs.extend(std::iter::repeat_n(Mesh::NO_UV, n)),
            }
        }
        if let Some(colors) = &mut out.colors {
            let tint = [factor[0], factor[1], factor[2]];
            match reader.read_colors(0) {
                Some(c) => colors.extend(
                    c.into_rgb_f32()
                        .map(|c| [c[0] * tint[0], c[1] * tint[1], c[2] * tint[2]]),
                ),
                None => colors.extend(std::iter::repeat_n(tint, n)),
            }
        }
        let lens = [
            out.normals.as_ref().map(Vec::len),
            out.uvs.as_ref().map(Vec::len),
            out.colors.as_ref().map(Vec::len),
        ];
        if lens.iter().flatten().any(|&l| l != out.positions.len()) {
            return Err(parse_err(
                "vertex attribute counts disagree with positions".into(),
            ));
        }
    }
    out.texture = texture;
    out.validate_from(Some(path.to_path_buf()))?;
    Ok(out)
}

fn to_rgb(img: &gltf::image::Data) -> Option<RgbImage> {
    let channels = match img.format {
        gltf::image::Format::R8G8B8 => 3,
        gltf::image::Format::R8G8B8A8 => 4,
        _ => return None,
    };
    let data: Vec<[u8; 3]> = img
        .pixels
        .chunks_exact(channels)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    Image::from_vec(img.width, img.height, data).ok()
}
