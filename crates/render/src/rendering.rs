use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use universal6d_core::{DepthImage, Image, Intrinsics, Mask, Mesh, RgbImage, Sim3};

/// Triangle id of a pixel no triangle covers.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// What a rasterizer produces per pixel: the nearest triangle, its
/// perspective-correct barycentrics and the camera depth. Both backends
/// produce this; [`resolve`] turns it into a [`Rendering`], so colour,
/// object coordinates and mask follow one definition.
#[derive(Debug, Clone, PartialEq)]
pub struct VisibilityBuffer {
    /// Nearest triangle per pixel, [`NO_TRIANGLE`] where none.
    pub triangle_id: Image<u32>,
    /// Perspective-correct barycentrics of the pixel centre in that triangle.
    pub barycentrics: Image<[f32; 3]>,
    /// Camera `z` (metres) of the surface at the pixel centre, 0 where none.
    pub depth: DepthImage,
}

/// A rendered view of a posed mesh. (No `PartialEq`: the NaN object
/// coordinates of the background would make a rendering unequal to itself.)
#[derive(Debug, Clone)]
pub struct Rendering {
    /// The camera of the view (its width and height are the image size).
    pub intrinsics: Intrinsics,
    /// The pose the mesh was rendered at (object to camera).
    pub pose: Sim3,
    /// Shaded colour: albedo times (ambient + diffuse * |n · view|), a
    /// head-light, so untextured meshes still show their shape.
    pub color: RgbImage,
    /// Camera `z` in metres, 0 on the background.
    pub depth: DepthImage,
    /// Pixels the mesh covers.
    pub mask: Mask,
    /// Object-frame coordinates of the surface point at each pixel centre
    /// (the mesh's own units), NaN on the background.
    pub object_coords: Image<[f32; 3]>,
    /// Nearest triangle per pixel, [`NO_TRIANGLE`] on the background.
    pub triangle_id: Image<u32>,
    /// Perspective-correct barycentrics in that triangle.
    pub barycentrics: Image<[f32; 3]>,
    /// `true` when no pixel is covered (the mesh is off-screen or behind the
    /// camera): callers check this instead of getting an error.
    pub empty: bool,
}

impl Rendering {
    /// Camera-frame point at pixel `(u, v)`, by unprojecting the depth.
    pub fn camera_point(&self, u: u32, v: u32) -> Option<Point3<f64>> {
        let d = *self.depth.get(u, v)?;
        DepthImage::is_valid_depth(d).then(|| self.intrinsics.unproject_pixel(u, v, f64::from(d)))
    }
}

/// Appearance settings shared by the backends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Albedo of meshes with neither texture nor vertex colours (linear RGB in `[0, 1]`).
    pub default_albedo: [f32; 3],
    /// Ambient term.
    pub ambient: f32,
    /// Diffuse (head-light) term.
    pub diffuse: f32,
    /// Background colour.
    pub background: [u8; 3],
}

impl Default for Shading {
    fn default() -> Self {
        Self {
            default_albedo: [0.7, 0.7, 0.7],
            ambient: 0.35,
            diffuse: 0.65,
            background: [0, 0, 0],
        }
    }
}

/// Bilinear texture lookup with wrap-around (UVs in the OpenGL convention,
/// `v = 0` at the bottom row), in `[0, 1]`.
pub fn sample_texture(tex: &RgbImage, uv: [f32; 2]) -> [f32; 3] {
    let (w, h) = (tex.width() as f32, tex.height() as f32);
    let x = uv[0].rem_euclid(1.0) * w - 0.5;
    let y = (1.0 - uv[1].rem_euclid(1.0)) * h - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let wrap = |v: f32, n: f32| (v.rem_euclid(n)) as u32;
    let px = |xx: f32, yy: f32| {
        tex.get(wrap(xx, w), wrap(yy, h))
            .map_or([0.0; 3], |p| p.map(|c| f32::from(c) / 255.0))
    };
    let (a, b, c, d) = (
        px(x0, y0),
        px(x0 + 1.0, y0),
        px(x0, y0 + 1.0),
        px(x0 + 1.0, y0 + 1.0),
    );
    std::array::from_fn(|k| {
        (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
    })
}

/// Albedo of the surface at barycentrics `b` of triangle `tri`: vertex
/// colour (white when absent) times the texture where the triangle is
/// textured; [`Shading::default_albedo`] when it has neither.
pub(crate) fn albedo(mesh: &Mesh, tri: [u32; 3], b: [f32; 3], shading: &Shading) -> [f32; 3] {
    let idx = tri.map(|i| i as usize);
    let colour = mesh
        .colors
        .as_ref()
        .and_then(|colors| match idx.map(|i| colors.get(i)) {
            [Some(c0), Some(c1), Some(c2)] => Some(std::array::from_fn(|k| {
                b[0] * c0[k] + b[1] * c1[k] + b[2] * c2[k]
            })),
            _ => None,
        });
    let texel = match (&mesh.texture, &mesh.uvs) {
        (Some(tex), Some(uvs)) => match idx.map(|i| uvs.get(i)) {
            [Some(t0), Some(t1), Some(t2)]
                if [t0, t1, t2]
                    .iter()
                    .all(|t| t[0].is_finite() && t[1].is_finite()) =>
            {
                let uv = [
                    b[0] * t0[0] + b[1] * t1[0] + b[2] * t2[0],
                    b[0] * t0[1] + b[1] * t1[1] + b[2] * t2[1],
                ];
                Some(sample_texture(tex, uv))
            }
            _ => None,
        },
        _ => None,
    };
    match (colour, texel) {
        (Some(c), Some(t)) => std::array::from_fn(|k| c[k] * t[k]),
        (Some(c), None) => c,
        (None, Some(t)) => t,
        (None, None) => shading.default_albedo,
    }
}

/// Per-frame shading state: turns rows of a visibility buffer into rows of
/// colour and object coordinates. Shared by [`resolve`] and the CPU
/// rasterizer, which calls it on each band while the band is in cache.
pub(crate) struct Resolver<'a> {
    mesh: &'a Mesh,
    rot: nalgebra::Rotation3<f32>,
    k: Intrinsics,
    shading: Shading,
}

impl<'a> Resolver<'a> {
    pub(crate) fn new(mesh: &'a Mesh, pose: &Sim3, k: &Intrinsics, shading: &Shading) -> Self {
        Self {
            mesh,
            rot: pose.rotation.cast::<f32>(),
            k: *k,
            shading: *shading,
        }
    }

    /// Resolves row `v`; returns whether any pixel of it is covered.
    pub(crate) fn row(
        &self,
        v: usize,
        ids: &[u32],
        bary: &[[f32; 3]],
        color: &mut [[u8; 3]],
        obj: &mut [[f32; 3]],
    ) -> bool {
        let (mesh, shading) = (self.mesh, &self.shading);
        let mut any = false;
        let ray_y = ((v as f64 + 0.5 - self.k.cy) / self.k.fy) as f32;
        let (inv_fx, cx) = ((1.0 / self.k.fx) as f32, self.k.cx as f32);
        for (u, ((c, o), (&t, b))) in color
            .iter_mut()
            .zip(obj.iter_mut())
            .zip(ids.iter().zip(bary))
            .enumerate()
        {
            *c = shading.background;
            *o = [f32::NAN; 3];
            let Some(&tri) = mesh.triangles.get(t as usize) else {
                continue;
            };
            let [Some(p0), Some(p1), Some(p2)] = tri.map(|k| mesh.positions.get(k as usize)) else {
                continue;
            };
            any = true;
            let p = p0.coords * b[0] + p1.coords * b[1] + p2.coords * b[2];
            *o = [p.x, p.y, p.z];
            // Head-light: the light travels along the viewing ray.
            let normal_obj = match &mesh.normals {
                Some(ns) => match tri.map(|k| ns.get(k as usize)) {
                    [Some(n0), Some(n1), Some(n2)] => n0 * b[0] + n1 * b[1] + n2 * b[2],
                    _ => (p1 - p0).cross(&(p2 - p0)),
                },
                None => (p1 - p0).cross(&(p2 - p0)),
            };
            let n = self.rot * normal_obj;
            let ray = Vector3::new((u as f32 + 0.5 - cx) * inv_fx, ray_y, 1.0);
            let denom = (n.norm_squared() * ray.norm_squared()).sqrt();
            let lambert = if denom > 0.0 {
                (n.dot(&ray) / denom).abs()
            } else {
                1.0
            };
            let a = albedo(mesh, tri, *b, shading);
            let light = shading.ambient + shading.diffuse * lambert;
            *c = a.map(|x| (x * light * 255.0 + 0.5).clamp(0.0, 255.0) as u8);
        }
        any
    }
}

/// Builds the full [`Rendering`] from a visibility buffer: object
/// coordinates and shading from the barycentrics of the visible triangle.
/// Rows are resolved in parallel; the result does not depend on the number
/// of threads.
pub fn resolve(
    mesh: &Mesh,
    pose: &Sim3,
    intrinsics: &Intrinsics,
    vis: VisibilityBuffer,
    shading: &Shading,
) -> Rendering {
    let (w, h) = vis.triangle_id.size();
    let wu = (w as usize).max(1);
    let n = wu * h as usize;
    let mut color = vec![[0u8; 3]; n];
    let mut obj = vec![[0f32; 3]; n];
    let resolver = Resolver::new(mesh, pose, intrinsics, shading);
    let any = color
        .par_chunks_mut(wu)
        .zip(obj.par_chunks_mut(wu))
        .zip(
            vis.triangle_id
                .as_slice()
                .par_chunks(wu)
                .zip(vis.barycentrics.as_slice().par_chunks(wu)),
        )
        .enumerate()
        .map(|(v, ((crow, orow), (irow, brow)))| resolver.row(v, irow, brow, crow, orow))
        .reduce(|| false, |a, b| a || b);
    let mask = vis.triangle_id.map(|&t| t != NO_TRIANGLE);
    Rendering {
        intrinsics: *intrinsics,
        pose: *pose,
        color: Image::from_vec(w, h, color)
            .unwrap_or_else(|_| RgbImage::filled(w, h, shading.background)),
        depth: vis.depth,
        mask,
        object_coords: Image::from_vec(w, h, obj)
            .unwrap_or_else(|_| Image::filled(w, h, [f32::NAN; 3])),
        triangle_id: vis.triangle_id,
        barycentrics: vis.barycentrics,
        empty: !any,
    }
}

/// Camera-frame positions of the mesh's vertices under `pose` (f64), in parallel.
pub(crate) fn camera_points(mesh: &Mesh, pose: &Sim3) -> Vec<Vector3<f64>> {
    mesh.positions
        .par_iter()
        .map(|p| pose.apply(&Point3::from(p.coords.cast::<f64>())).coords)
        .collect()
}

/// Checks the inputs every backend needs: a valid mesh, a finite pose with
/// positive scale, valid intrinsics, and an image of at most `limit` pixels.
pub(crate) fn validate_inputs(
    mesh: &Mesh,
    pose: &Sim3,
    k: &Intrinsics,
    limit: u64,
) -> Result<(), crate::RenderError> {
    mesh.validate()?;
    k.validate()?;
    let finite = pose
        .translation
        .iter()
        .chain(pose.rotation.matrix().iter())
        .all(|v| v.is_finite());
    if !(finite && pose.scale.is_finite() && pose.scale > 0.0) {
        return Err(crate::RenderError::InvalidPose(format!(
            "the pose must be finite with a positive scale (scale {}, translation {:?})",
            pose.scale, pose.translation
        )));
    }
    let px = u64::from(k.width) * u64::from(k.height);
    if px > limit {
        return Err(crate::RenderError::ImageTooLarge {
            width: k.width,
            height: k.height,
            limit,
        });
    }
    Ok(())
}
