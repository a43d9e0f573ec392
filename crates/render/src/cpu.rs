use nalgebra::Vector3;
use rayon::prelude::*;
use universal6d_core::{DepthImage, Image, Intrinsics, Mesh, Sim3};

use crate::rendering::{NO_TRIANGLE, Resolver, camera_points, validate_inputs};
use crate::{RenderError, Renderer, Rendering, Shading, VisibilityBuffer};

/// Rows per band: the unit of parallel work (each band owns its rows, so the
/// result does not depend on the number of threads).
const BAND: u32 = 16;

/// The embedded, exact, deterministic CPU rasterizer.
///
/// Z-buffered scan conversion of every triangle (two-sided), sampled at pixel
/// centres with a top-left fill rule, perspective-correct barycentrics,
/// triangles clipped against the near plane, and the image split into row
/// bands rendered in parallel with rayon. Equal depths resolve to the lower
/// triangle id, so the output is bit-identical on any thread count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpuRasterizer {
    /// Near clipping plane (metres, camera `z`).
    pub near: f64,
    /// Appearance settings.
    pub shading: Shading,
    /// Largest image (width x height) accepted.
    pub max_pixels: u64,
}

impl Default for CpuRasterizer {
    fn default() -> Self {
        Self {
            near: 1e-3,
            shading: Shading::default(),
            max_pixels: 1 << 26,
        }
    }
}

/// A triangle after projection (and near-plane clipping): screen positions,
/// inverse depths, and for each corner its barycentrics in the source triangle.
#[derive(Debug, Clone, Copy)]
struct ScreenTri {
    xy: [[f64; 2]; 3],
    inv_z: [f64; 3],
    bary: [[f64; 3]; 3],
    id: u32,
}

/// Barycentrics of the corners of an unclipped triangle.
const EYE: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// An unclipped triangle read from the per-vertex screen data.
fn direct_tri(screen: &[[f64; 3]], tri: &[u32; 3], id: u32) -> Option<ScreenTri> {
    let [a, b, c] = tri.map(|i| screen.get(i as usize).copied());
    let (a, b, c) = (a?, b?, c?);
    Some(ScreenTri {
        xy: [[a[0], a[1]], [b[0], b[1]], [c[0], c[1]]],
        inv_z: [a[2], b[2], c[2]],
        bary: EYE,
        id,
    })
}

/// Where the bands read triangles from: entries below `n_tris` are mesh
/// triangles wholly in front of the near plane, the rest index `clipped`.
struct TriSource<'a> {
    mesh: &'a Mesh,
    screen: &'a [[f64; 3]],
    clipped: &'a [ScreenTri],
    n_tris: u32,
}

impl TriSource<'_> {
    fn get(&self, entry: u32) -> Option<ScreenTri> {
        if entry < self.n_tris {
            direct_tri(self.screen, self.mesh.triangles.get(entry as usize)?, entry)
        } else {
            self.clipped.get((entry - self.n_tris) as usize).copied()
        }
    }
}

/// Clips the polygon of camera-space corners (with their source
/// barycentrics) to `z >= near` (Sutherland–Hodgman, one plane).
fn clip_near(corners: [(Vector3<f64>, [f64; 3]); 3], near: f64) -> Vec<(Vector3<f64>, [f64; 3])> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let (a, ba) = corners[i];
        let (b, bb) = corners[(i + 1) % 3];
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            out.push((a, ba));
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            let p = a + (b - a) * t;
            let bary = std::array::from_fn(|k| ba[k] + (bb[k] - ba[k]) * t);
            out.push((Vector3::new(p.x, p.y, near), bary));
        }
    }
    out
}

impl CpuRasterizer {
    /// Rasterizes the posed mesh into a visibility buffer.
    ///
    /// # Errors
    /// [`RenderError`] for an invalid mesh, pose or intrinsics, or an image
    /// over [`CpuRasterizer::max_pixels`].
    pub fn rasterize(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        k: &Intrinsics,
    ) -> Result<VisibilityBuffer, RenderError> {
        let mut bufs = Buffers::default();
        self.raster_impl(mesh, pose, k, false, &mut bufs)?;
        Ok(VisibilityBuffer {
            triangle_id: Image::from_vec(k.width, k.height, bufs.ids)?,
            barycentrics: Image::from_vec(k.width, k.height, bufs.bary)?,
            depth: DepthImage::from_vec(k.width, k.height, bufs.depth)?,
        })
    }

    /// Rasterizes into `bufs`, and with `shade` also resolves each band
    /// (mask, colour, object coordinates) right after rasterizing it, while
    /// it is in cache. Returns whether any pixel is covered.
    fn raster_impl(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        k: &Intrinsics,
        shade: bool,
        bufs: &mut Buffers,
    ) -> Result<bool, RenderError> {
        validate_inputs(mesh, pose, k, self.max_pixels)?;
        if !(self.near.is_finite() && self.near > 0.0) {
            return Err(RenderError::InvalidOption {
                field: "near",
                value: self.near,
                hint: "a positive distance in metres",
            });
        }
        let (w, h) = (k.width, k.height);
        let near = self.near;
        // Per vertex: camera point, screen position and inverse depth (shared
        // by all the vertex's triangles).
        let cam = camera_points(mesh, pose);
        let project = |p: &Vector3<f64>| [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy];
        let screen: Vec<[f64; 3]> = cam
            .par_iter()
            .map(|p| {
                let q = project(p);
                [q[0], q[1], 1.0 / p.z]
            })
            .collect();
        // Triangles wholly in front of the near plane are read straight from
        // the vertex arrays; the few that cross it are clipped here.
        let mut clipped: Vec<ScreenTri> = Vec::new();
        let n_tris = u32::try_from(mesh.triangles.len()).unwrap_or(u32::MAX);
        let n_bands = h.div_ceil(BAND) as usize;
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); n_bands];
        let (wf, hf) = (f64::from(w), f64::from(h));
        let bin = |entry: u32, t: &ScreenTri, bins: &mut Vec<Vec<u32>>| {
            let (ymin, ymax) = (
                t.xy[0][1].min(t.xy[1][1]).min(t.xy[2][1]),
                t.xy[0][1].max(t.xy[1][1]).max(t.xy[2][1]),
            );
            let (xmin, xmax) = (
                t.xy[0][0].min(t.xy[1][0]).min(t.xy[2][0]),
                t.xy[0][0].max(t.xy[1][0]).max(t.xy[2][0]),
            );
            let visible = xmax >= 0.0 && ymax >= 0.0 && xmin <= wf && ymin <= hf;
            if !visible || ![xmin, xmax, ymin, ymax].iter().all(|v| v.is_finite()) {
                return;
            }
            let b0 = (ceil_i(ymin - 0.5).clamp(0, i64::from(h) - 1) as u32 / BAND) as usize;
            let b1 = (floor_i(ymax - 0.5).clamp(0, i64::from(h) - 1) as u32 / BAND) as usize;
            for list in bins.iter_mut().take(b1 + 1).skip(b0) {
                list.push(entry);
            }
        };
        for (id, tri) in mesh.triangles.iter().enumerate().take(n_tris as usize) {
            let id = id as u32;
            let idx = tri.map(|i| i as usize);
            let (Some(a), Some(b), Some(c)) = (cam.get(idx[0]), cam.get(idx[1]), cam.get(idx[2]))
            else {
                continue;
            };
            let zs = [a.z, b.z, c.z];
            if zs.iter().all(|&z| z >= near) {
                if let Some(t) = direct_tri(&screen, tri, id) {
                    bin(id, &t, &mut bins);
                }
            } else if zs.iter().any(|&z| z >= near) {
                let poly = clip_near([(*a, EYE[0]), (*b, EYE[1]), (*c, EYE[2])], near);
                for j in 1..poly.len().saturating_sub(1) {
                    let [p0, p1, p2] = [poly[0], poly[j], poly[j + 1]];
                    let t = ScreenTri {
                        xy: [project(&p0.0), project(&p1.0), project(&p2.0)],
                        inv_z: [1.0 / p0.0.z, 1.0 / p1.0.z, 1.0 / p2.0.z],
                        bary: [p0.1, p1.1, p2.1],
                        id,
                    };
                    let entry = n_tris.saturating_add(clipped.len() as u32);
                    bin(entry, &t, &mut bins);
                    clipped.push(t);
                }
            }
        }
        let source = TriSource {
            mesh,
            screen: &screen,
            clipped: &clipped,
            n_tris,
        };
        // Each band owns its rows of the output: no copies, no locks, and
        // every element is rewritten, so buffers of a previous frame can be
        // reused as they are.
        let (wu, n) = (w as usize, (w as usize) * (h as usize));
        let chunk = (wu * BAND as usize).max(1);
        let n_chunks = n.div_ceil(chunk);
        fit(&mut bufs.ids, n, 0);
        fit(&mut bufs.depth, n, 0.0);
        fit(&mut bufs.bary, n, [0.0; 3]);
        let (cn, mn) = if shade { (n, n) } else { (0, 0) };
        fit(&mut bufs.color, cn, [0; 3]);
        fit(&mut bufs.obj, cn, [0.0; 3]);
        fit(&mut bufs.mask, mn, false);
        let resolver = Resolver::new(mesh, pose, k, &self.shading);
        let mut color_chunks: Vec<&mut [[u8; 3]]> = bufs.color.chunks_mut(chunk).collect();
        let mut obj_chunks: Vec<&mut [[f32; 3]]> = bufs.obj.chunks_mut(chunk).collect();
        let mut mask_chunks: Vec<&mut [bool]> = bufs.mask.chunks_mut(chunk).collect();
        color_chunks.resize_with(n_chunks, || &mut []);
        obj_chunks.resize_with(n_chunks, || &mut []);
        mask_chunks.resize_with(n_chunks, || &mut []);
        let any = bufs
            .ids
            .par_chunks_mut(chunk)
            .zip(bufs.depth.par_chunks_mut(chunk))
            .zip(bufs.bary.par_chunks_mut(chunk))
            .zip(
                color_chunks
                    .into_par_iter()
                    .zip(obj_chunks.into_par_iter())
                    .zip(mask_chunks.into_par_iter()),
            )
            .zip(bins.par_iter())
            .enumerate()
            .map(
                |(b, ((((ids, depth), bary), ((color, obj), mask)), list))| {
                    let y0 = b as u32 * BAND;
                    raster_band(&source, list, w, y0, ids, depth, bary, self.near);
                    if !shade {
                        return false;
                    }
                    for (m, &t) in mask.iter_mut().zip(ids.iter()) {
                        *m = t != NO_TRIANGLE;
                    }
                    let mut any = false;
                    for (r, (((irow, brow), crow), orow)) in ids
                        .chunks(wu)
                        .zip(bary.chunks(wu))
                        .zip(color.chunks_mut(wu))
                        .zip(obj.chunks_mut(wu))
                        .enumerate()
                    {
                        any |= resolver.row(y0 as usize + r, irow, brow, crow, orow);
                    }
                    any
                },
            )
            .reduce(|| false, |a, b| a || b);
        Ok(any)
    }

    /// Renders into `out`, reusing its image buffers when the size matches:
    /// the steady-state path for code that renders many frames or
    /// hypotheses (it saves the page faults of fresh allocations, about a
    /// third of a 640x480 render).
    ///
    /// # Errors
    /// As [`Renderer::render`]; `out` is left as an empty rendering then.
    pub fn render_into(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        k: &Intrinsics,
        out: &mut Rendering,
    ) -> Result<(), RenderError> {
        let mut bufs = Buffers {
            ids: take_vec(&mut out.triangle_id),
            depth: take_vec(&mut out.depth),
            bary: take_vec(&mut out.barycentrics),
            color: take_vec(&mut out.color),
            obj: take_vec(&mut out.object_coords),
            mask: take_vec(&mut out.mask),
        };
        let result = self.raster_impl(mesh, pose, k, true, &mut bufs);
        let (w, h) = if result.is_ok() {
            (k.width, k.height)
        } else {
            (0, 0)
        };
        if result.is_err() {
            bufs = Buffers::default();
        }
        let any = result.as_ref().is_ok_and(|a| *a);
        out.intrinsics = *k;
        out.pose = *pose;
        out.triangle_id = Image::from_vec(w, h, bufs.ids)?;
        out.depth = Image::from_vec(w, h, bufs.depth)?;
        out.barycentrics = Image::from_vec(w, h, bufs.bary)?;
        out.color = Image::from_vec(w, h, bufs.color)?;
        out.object_coords = Image::from_vec(w, h, bufs.obj)?;
        out.mask = Image::from_vec(w, h, bufs.mask)?;
        out.empty = !any;
        result.map(|_| ())
    }
}

/// The buffers one frame writes (reused across frames by `render_into`).
#[derive(Default)]
struct Buffers {
    ids: Vec<u32>,
    depth: Vec<f32>,
    bary: Vec<[f32; 3]>,
    color: Vec<[u8; 3]>,
    obj: Vec<[f32; 3]>,
    mask: Vec<bool>,
}

/// Sets the length to `n`, writing `value` only when the length changes.
fn fit<T: Clone>(v: &mut Vec<T>, n: usize, value: T) {
    if v.len() != n {
        v.clear();
        v.resize(n, value);
    }
}

/// Moves an image's buffer out, leaving an empty image.
fn take_vec<T>(img: &mut Image<T>) -> Vec<T> {
    std::mem::take(img).into_vec()
}

/// `floor` as an integer without a libm call (finite inputs; saturates).
fn floor_i(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t - 1 } else { t }
}

/// `ceil` as an integer without a libm call (finite inputs; saturates).
fn ceil_i(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) < x { t + 1 } else { t }
}

/// Edge function coefficients: `E(p) = a x + b y + c`, positive inside for a
/// positively oriented triangle.
#[derive(Clone, Copy)]
struct Edge {
    a: f64,
    b: f64,
    c: f64,
    /// Whether pixels exactly on the edge belong to this triangle (top-left rule).
    owns_boundary: bool,
}

impl Edge {
    fn new(p: [f64; 2], q: [f64; 2]) -> Self {
        // Coefficients from the lexicographically ordered endpoints, negated
        // when the edge runs the other way: the two triangles sharing an edge
        // then see exactly opposite values, so no pixel is lost or doubled.
        let flip = (q[0], q[1]) < (p[0], p[1]);
        let (s, t) = if flip { (q, p) } else { (p, q) };
        let (dx, dy) = (t[0] - s[0], t[1] - s[1]);
        let sign = if flip { -1.0 } else { 1.0 };
        let (odx, ody) = (q[0] - p[0], q[1] - p[1]);
        Self {
            a: -dy * sign,
            b: dx * sign,
            c: (dy * s[0] - dx * s[1]) * sign,
            owns_boundary: ody > 0.0 || (ody == 0.0 && odx < 0.0),
        }
    }

    fn eval(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }

    fn inside(&self, e: f64) -> bool {
        e > 0.0 || (e == 0.0 && self.owns_boundary)
    }
}

/// Rasterizes the triangles of one band into its rows (`ids`, `depth`,
/// `bary` are the band's slices, `w` pixels per row, first row `y0`).
#[allow(clippy::too_many_arguments)]
fn raster_band(
    tris: &TriSource<'_>,
    list: &[u32],
    w: u32,
    y0: u32,
    ids: &mut [u32],
    depth: &mut [f32],
    bary: &mut [[f32; 3]],
    near: f64,
) {
    ids.fill(NO_TRIANGLE);
    depth.fill(f32::INFINITY);
    bary.fill([0.0; 3]);
    let rows = (ids.len() / (w as usize).max(1)) as u32;
    let near32 = near as f32 * (1.0 - 1e-6);
    for &ti in list {
        let Some(mut t) = tris.get(ti) else {
            continue;
        };
        let area = (t.xy[1][0] - t.xy[0][0]) * (t.xy[2][1] - t.xy[0][1])
            - (t.xy[1][1] - t.xy[0][1]) * (t.xy[2][0] - t.xy[0][0]);
        if area == 0.0 || !area.is_finite() {
            continue;
        }
        if area < 0.0 {
            // Two-sided: reorder to positive orientation.
            t.xy.swap(1, 2);
            t.inv_z.swap(1, 2);
            t.bary.swap(1, 2);
        }
        let area = area.abs();
        // e_i is opposite vertex i.
        let edges = [
            Edge::new(t.xy[1], t.xy[2]),
            Edge::new(t.xy[2], t.xy[0]),
            Edge::new(t.xy[0], t.xy[1]),
        ];
        let xmin = t.xy[0][0].min(t.xy[1][0]).min(t.xy[2][0]);
        let xmax = t.xy[0][0].max(t.xy[1][0]).max(t.xy[2][0]);
        let u0 = ceil_i(xmin - 0.5).max(0);
        let u1 = floor_i(xmax - 0.5).min(i64::from(w) - 1);
        let ymin = t.xy[0][1].min(t.xy[1][1]).min(t.xy[2][1]);
        let ymax = t.xy[0][1].max(t.xy[1][1]).max(t.xy[2][1]);
        let v0 = ceil_i(ymin - 0.5).max(i64::from(y0));
        let v1 = floor_i(ymax - 0.5).min(i64::from(y0 + rows) - 1);
        if u1 < u0 || v1 < v0 {
            continue;
        }
        let inv_area = 1.0 / area;
        for v in v0..=v1 {
            let y = v as f64 + 0.5;
            // The span of the row where every edge function is non-negative,
            // widened by a pixel: the exact test below has the last word.
            let (mut lo, mut hi) = (u0, u1);
            for e in &edges {
                let r = e.b * y + e.c;
                if e.a > 0.0 {
                    lo = lo.max(floor_i(-r / e.a - 0.5));
                } else if e.a < 0.0 {
                    hi = hi.min(ceil_i(-r / e.a - 0.5));
                }
            }
            let row = (v as usize - y0 as usize) * w as usize;
            for u in lo..=hi {
                let x = u as f64 + 0.5;
                let e = [
                    edges[0].eval(x, y),
                    edges[1].eval(x, y),
                    edges[2].eval(x, y),
                ];
                if !(edges[0].inside(e[0]) && edges[1].inside(e[1]) && edges[2].inside(e[2])) {
                    continue;
                }
                let l = e.map(|ei| ei * inv_area);
                let iz = l[0] * t.inv_z[0] + l[1] * t.inv_z[1] + l[2] * t.inv_z[2];
                if iz.is_nan() || iz <= 0.0 {
                    continue;
                }
                let z = 1.0 / iz;
                let z32 = z as f32;
                let idx = row + u as usize;
                let (Some(zb), Some(idb)) = (depth.get_mut(idx), ids.get_mut(idx)) else {
                    continue;
                };
                if z32 < near32 || z32 > *zb || (z32 == *zb && t.id >= *idb) {
                    continue;
                }
                *zb = z32;
                *idb = t.id;
                let pc = [
                    l[0] * t.inv_z[0] * z,
                    l[1] * t.inv_z[1] * z,
                    l[2] * t.inv_z[2] * z,
                ];
                let b: [f64; 3] = std::array::from_fn(|k| {
                    pc[0] * t.bary[0][k] + pc[1] * t.bary[1][k] + pc[2] * t.bary[2][k]
                });
                if let Some(bb) = bary.get_mut(idx) {
                    *bb = b.map(|x| x as f32);
                }
            }
        }
    }
    for d in depth.iter_mut() {
        if !d.is_finite() {
            *d = 0.0;
        }
    }
}

impl Renderer for CpuRasterizer {
    fn render(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        intrinsics: &Intrinsics,
    ) -> Result<Rendering, RenderError> {
        let mut out = Rendering {
            intrinsics: *intrinsics,
            pose: *pose,
            color: Image::default(),
            depth: Image::default(),
            mask: Image::default(),
            object_coords: Image::default(),
            triangle_id: Image::default(),
            barycentrics: Image::default(),
            empty: true,
        };
        self.render_into(mesh, pose, intrinsics, &mut out)?;
        Ok(out)
    }

    fn name(&self) -> &'static str {
        "cpu"
    }
}
