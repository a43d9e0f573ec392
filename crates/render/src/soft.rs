//! Differentiable soft silhouette (the mask term of the refinement, paper
//! 3.3): per-pixel coverage
//!
//! ```text
//! S(p) = 1 − Π_{f ∈ K(p)} (1 − D_f(p)),   D_f(p) = sigmoid(δ_f(p) · d_f(p)² / σ)
//! ```
//!
//! where `d_f(p)` is the distance from the pixel centre to the projected
//! triangle `f`, `δ = +1` inside and `−1` outside (as in SoftRas, Liu et al.
//! 2019), and `K(p)` are the `k_nearest` triangles with the largest `D`
//! among those within the cut-off. [`SoftSilhouette::backward`] returns
//! `∂L/∂v` for every projected vertex given `∂L/∂S` per pixel.

use rayon::prelude::*;

use crate::RenderError;

/// Rows per parallel band.
const BAND: usize = 8;

/// Per band: coverage, entries per pixel, and the (triangle, D) entries.
type BandOut = (Vec<f64>, Vec<u32>, Vec<(u32, f64)>);

/// Parameters of the soft silhouette.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct SoftSilhouetteParams {
    /// Sharpness `σ` in squared pixels: the edge blurs over about `√σ` pixels.
    pub sigma: f64,
    /// Most triangles aggregated per pixel (the nearest ones).
    pub k_nearest: usize,
    /// Contributions `D` below this are dropped (sets the influence radius).
    pub epsilon: f64,
}

impl SoftSilhouetteParams {
    /// Settings from their three values.
    pub const fn new(sigma: f64, k_nearest: usize, epsilon: f64) -> Self {
        Self {
            sigma,
            k_nearest,
            epsilon,
        }
    }
}

impl Default for SoftSilhouetteParams {
    fn default() -> Self {
        Self {
            sigma: 1.0,
            k_nearest: 16,
            epsilon: 1e-5,
        }
    }
}

/// A soft silhouette of projected triangles on a `width x height` grid,
/// with what the backward pass needs.
#[derive(Debug, Clone)]
pub struct SoftSilhouette {
    width: u32,
    height: u32,
    params: SoftSilhouetteParams,
    coverage: Vec<f64>,
    /// CSR per pixel: `offsets[p]..offsets[p + 1]` index `entries`.
    offsets: Vec<u32>,
    /// (triangle, D) of the triangles aggregated at each pixel.
    entries: Vec<(u32, f64)>,
}

fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// A projected triangle's edges (precomputed once per triangle in the
/// forward pass): per edge its start `a`, direction `b − a` and squared
/// length.
struct Edges {
    a: [[f64; 2]; 3],
    ab: [[f64; 2]; 3],
    len2: [f64; 3],
}

impl Edges {
    fn new(t: [[f64; 2]; 3]) -> Self {
        let mut e = Self {
            a: t,
            ab: [[0.0; 2]; 3],
            len2: [0.0; 3],
        };
        for i in 0..3 {
            let (a, b) = (t[i], t[(i + 1) % 3]);
            e.ab[i] = [b[0] - a[0], b[1] - a[1]];
            e.len2[i] = e.ab[i][0] * e.ab[i][0] + e.ab[i][1] * e.ab[i][1];
        }
        e
    }

    /// The nearest edge to `p`: its squared distance, index, the
    /// parameter `s` of the closest point `a + s (b − a)` and the residual
    /// `p − (a + s (b − a))` (the first edge on ties).
    fn nearest(&self, p: [f64; 2]) -> (f64, usize, f64, [f64; 2]) {
        let mut best = (f64::INFINITY, 0usize, 0.0f64, [0.0f64; 2]);
        for e in 0..3 {
            let (a, ab, len2) = (self.a[e], self.ab[e], self.len2[e]);
            let s = if len2 > 0.0 {
                (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let r = [p[0] - (a[0] + s * ab[0]), p[1] - (a[1] + s * ab[1])];
            let d2 = r[0] * r[0] + r[1] * r[1];
            if d2 < best.0 {
                best = (d2, e, s, r);
            }
        }
        best
    }

    /// Whether `p` is inside (or on) the triangle, of either winding: the
    /// edge functions `(b − a) × (p − a)` share a sign.
    fn inside(&self, p: [f64; 2]) -> bool {
        let w: [f64; 3] = std::array::from_fn(|e| {
            let (a, ab) = (self.a[e], self.ab[e]);
            ab[0] * (p[1] - a[1]) - ab[1] * (p[0] - a[0])
        });
        (w[0] >= 0.0 && w[1] >= 0.0 && w[2] >= 0.0) || (w[0] <= 0.0 && w[1] <= 0.0 && w[2] <= 0.0)
    }

    /// Signed squared distance from `p` (`δ · d²`, positive inside).
    fn signed_dist_sq(&self, p: [f64; 2]) -> f64 {
        let d2 = self.nearest(p).0;
        if self.inside(p) { d2 } else { -d2 }
    }

    /// [`Edges::signed_dist_sq`] and its gradient with respect to the three
    /// corners.
    fn signed_dist_sq_grad(&self, p: [f64; 2]) -> (f64, [[f64; 2]; 3]) {
        let (d2, e, s, r) = self.nearest(p);
        let sign = if self.inside(p) { 1.0 } else { -1.0 };
        // d² = |p − (a + s (b − a))|²; at the optimal s (interior or clamped)
        // the derivative with respect to s vanishes or s is constant, so
        // ∂d²/∂a = −2 (1 − s) r and ∂d²/∂b = −2 s r.
        let mut g = [[0.0; 2]; 3];
        let (ia, ib) = (e, (e + 1) % 3);
        for k in 0..2 {
            g[ia][k] = -2.0 * (1.0 - s) * r[k] * sign;
            g[ib][k] = -2.0 * s * r[k] * sign;
        }
        (sign * d2, g)
    }
}

/// Keeps `top[..*count]` the (at most `top.len()`) largest contributions,
/// ordered by `D` descending, ties by triangle id ascending; candidates
/// arrive in ascending triangle id.
fn insert_top(top: &mut [(u32, f64)], count: &mut u32, cand: (u32, f64)) {
    let n = *count as usize;
    let k = top.len();
    // After every kept entry with D >= cand's (equal D: lower id first).
    let pos = top[..n].partition_point(|&(_, d)| d >= cand.1);
    if pos >= k {
        return;
    }
    let end = n.min(k - 1);
    top.copy_within(pos..end, pos + 1);
    top[pos] = cand;
    *count = (n + 1).min(k) as u32;
}

impl SoftSilhouette {
    /// Computes the soft silhouette of triangles `tris` over projected
    /// vertices `verts` (pixel coordinates, pixel centres at `+0.5`).
    ///
    /// # Errors
    /// [`RenderError::SoftSilhouette`] for a zero-size grid, out-of-range
    /// indices, non-finite vertices or invalid parameters.
    pub fn new(
        verts: &[[f64; 2]],
        tris: &[[u32; 3]],
        width: u32,
        height: u32,
        params: SoftSilhouetteParams,
    ) -> Result<Self, RenderError> {
        let bad = |m: String| Err(RenderError::SoftSilhouette(m));
        if width == 0 || height == 0 {
            return bad("the grid must be at least 1x1".into());
        }
        if !(params.sigma.is_finite() && params.sigma > 0.0)
            || params.k_nearest == 0
            || !(params.epsilon > 0.0 && params.epsilon < 0.5)
        {
            return bad(format!(
                "invalid parameters {params:?}: sigma > 0, k_nearest >= 1, 0 < epsilon < 0.5"
            ));
        }
        if let Some(i) = verts
            .iter()
            .position(|v| !(v[0].is_finite() && v[1].is_finite()))
        {
            return bad(format!("verts[{i}] is not finite"));
        }
        if let Some((t, _)) = tris
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as usize >= verts.len()))
        {
            return bad(format!(
                "tris[{t}] indexes past the {} vertices",
                verts.len()
            ));
        }
        // Influence radius: D < epsilon beyond d² > σ ln((1 − ε) / ε).
        let radius = (params.sigma * ((1.0 - params.epsilon) / params.epsilon).ln()).sqrt();
        let corners: Vec<[[f64; 2]; 3]> =
            tris.iter().map(|t| t.map(|i| verts[i as usize])).collect();
        let (w, h) = (width as usize, height as usize);
        let n_bands = h.div_ceil(BAND);
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); n_bands];
        let mut boxes = Vec::with_capacity(corners.len());
        for (f, c) in corners.iter().enumerate() {
            let xmin = c[0][0].min(c[1][0]).min(c[2][0]) - radius;
            let xmax = c[0][0].max(c[1][0]).max(c[2][0]) + radius;
            let ymin = c[0][1].min(c[1][1]).min(c[2][1]) - radius;
            let ymax = c[0][1].max(c[1][1]).max(c[2][1]) + radius;
            boxes.push([xmin, xmax, ymin, ymax]);
            if xmax < 0.0 || ymax < 0.0 || xmin > w as f64 || ymin > h as f64 {
                continue;
            }
            let r0 = ((ymin - 0.5).ceil().max(0.0) as usize).min(h - 1);
            let r1 = ((ymax - 0.5).floor().max(0.0) as usize).min(h - 1);
            for bin in bins.iter_mut().take(r1 / BAND + 1).skip(r0 / BAND) {
                bin.push(f as u32);
            }
        }
        let k = params.k_nearest;
        let edges: Vec<Edges> = corners.iter().map(|c| Edges::new(*c)).collect();
        // D >= epsilon exactly when δ d² / σ >= logit(epsilon); pixels well
        // below skip the sigmoid (the exact test below still decides).
        let logit_eps = (params.epsilon / (1.0 - params.epsilon)).ln();
        let reject_below = params.sigma * (logit_eps - 1e-6 * (1.0 + logit_eps.abs()));
        let bands: Vec<BandOut> = bins
            .par_iter()
            .enumerate()
            .map(|(b, list)| {
                let y0 = b * BAND;
                let rows = BAND.min(h - y0);
                let mut cov = vec![0.0; rows * w];
                let mut counts = vec![0u32; rows * w];
                // Per pixel its top k, kept sorted as candidates arrive (no
                // per-pixel lists; the same entries and order as sorting).
                let mut top = vec![(0u32, 0.0f64); rows * w * k];
                for &f in list {
                    let bx = boxes[f as usize];
                    let e = &edges[f as usize];
                    let u0 = (bx[0] - 0.5).ceil().max(0.0) as usize;
                    let u1 = ((bx[1] - 0.5).floor().min(w as f64 - 1.0)).max(-1.0);
                    let v0 = ((bx[2] - 0.5).ceil().max(y0 as f64)) as usize;
                    let v1 = (bx[3] - 0.5).floor().min((y0 + rows - 1) as f64);
                    if u1 < 0.0 || v1 < v0 as f64 {
                        continue;
                    }
                    for v in v0..=(v1 as usize) {
                        for u in u0..=(u1 as usize) {
                            let sd = e.signed_dist_sq([u as f64 + 0.5, v as f64 + 0.5]);
                            if sd < reject_below {
                                continue;
                            }
                            let d = sigmoid(sd / params.sigma);
                            if d >= params.epsilon {
                                let i = (v - y0) * w + u;
                                insert_top(&mut top[i * k..(i + 1) * k], &mut counts[i], (f, d));
                            }
                        }
                    }
                }
                let mut entries = Vec::new();
                for (i, c) in cov.iter_mut().enumerate() {
                    let list = &top[i * k..i * k + counts[i] as usize];
                    let keep: f64 = list.iter().map(|(_, d)| 1.0 - d).product();
                    *c = 1.0 - keep;
                    entries.extend_from_slice(list);
                }
                (cov, counts, entries)
            })
            .collect();
        let mut coverage = Vec::with_capacity(w * h);
        let mut offsets = Vec::with_capacity(w * h + 1);
        let mut entries = Vec::new();
        offsets.push(0u32);
        for (cov, counts, ent) in bands {
            coverage.extend(cov);
            let mut acc = *offsets.last().unwrap_or(&0);
            for c in counts {
                acc += c;
                offsets.push(acc);
            }
            entries.extend(ent);
        }
        Ok(Self {
            width,
            height,
            params,
            coverage,
            offsets,
            entries,
        })
    }

    /// Per-pixel coverage in `[0, 1]`, row-major.
    pub fn coverage(&self) -> &[f64] {
        &self.coverage
    }

    /// Grid size `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Soft IoU with a binary target mask (row-major, same grid):
    /// `Σ S t / Σ (S + t − S t)`, and its gradient with respect to `S`.
    ///
    /// # Errors
    /// [`RenderError::SoftSilhouette`] when the mask size differs.
    pub fn soft_iou(&self, target: &[bool]) -> Result<(f64, Vec<f64>), RenderError> {
        self.soft_iou_ignoring(target, &[])
    }

    /// [`SoftSilhouette::soft_iou`] over the pixels not set in `ignore`
    /// (an empty `ignore` ignores none): ignored pixels add nothing to the
    /// intersection or the union and get a zero gradient. The refinement
    /// ignores rendered pixels outside the target mask that the observed
    /// depth says may be hidden by an occluder.
    ///
    /// # Errors
    /// [`RenderError::SoftSilhouette`] when a mask size differs.
    pub fn soft_iou_ignoring(
        &self,
        target: &[bool],
        ignore: &[bool],
    ) -> Result<(f64, Vec<f64>), RenderError> {
        if target.len() != self.coverage.len()
            || !(ignore.is_empty() || ignore.len() == self.coverage.len())
        {
            return Err(RenderError::SoftSilhouette(format!(
                "target has {} pixels, ignore {}, grid {}",
                target.len(),
                ignore.len(),
                self.coverage.len()
            )));
        }
        let skip = |i: usize| ignore.get(i).copied().unwrap_or(false);
        let (mut inter, mut union) = (0.0, 0.0);
        for (i, (&s, &t)) in self.coverage.iter().zip(target).enumerate() {
            if skip(i) {
                continue;
            }
            let t = f64::from(u8::from(t));
            inter += s * t;
            union += s + t - s * t;
        }
        if union <= 0.0 {
            return Ok((1.0, vec![0.0; self.coverage.len()]));
        }
        let iou = inter / union;
        // d(I/U)/dS = (t U − I (1 − t)) / U²
        let grad = target
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                if skip(i) {
                    return 0.0;
                }
                let t = f64::from(u8::from(t));
                (t * union - inter * (1.0 - t)) / (union * union)
            })
            .collect();
        Ok((iou, grad))
    }

    /// Back-propagates `grad_coverage` (`∂L/∂S` per pixel) to the projected
    /// vertices: returns `∂L/∂v` for every vertex of `verts`. `verts` and
    /// `tris` must be those given to [`SoftSilhouette::new`].
    ///
    /// # Errors
    /// [`RenderError::SoftSilhouette`] when the gradient's length differs
    /// from the grid or an index is out of range.
    pub fn backward(
        &self,
        verts: &[[f64; 2]],
        tris: &[[u32; 3]],
        grad_coverage: &[f64],
    ) -> Result<Vec<[f64; 2]>, RenderError> {
        if grad_coverage.len() != self.coverage.len() {
            return Err(RenderError::SoftSilhouette(format!(
                "gradient has {} entries, grid {}",
                grad_coverage.len(),
                self.coverage.len()
            )));
        }
        // Each triangle's edges once (a triangle indexing past `verts` is
        // an error only if some pixel aggregates it).
        let edges: Vec<Option<Edges>> = tris
            .iter()
            .map(|t| match t.map(|i| verts.get(i as usize)) {
                [Some(&v0), Some(&v1), Some(&v2)] => Some(Edges::new([v0, v1, v2])),
                _ => None,
            })
            .collect();
        let w = self.width as usize;
        let n = grad_coverage.len();
        // Per band of rows, in parallel, the (vertex, ∂L/∂v) contributions
        // in pixel order; summed below in that order, so the gradient is
        // the same on any thread count.
        let bands: Vec<Vec<(u32, [f64; 2])>> = (0..n.div_ceil(BAND * w))
            .into_par_iter()
            .map(|b| {
                let mut out = Vec::new();
                let first = b * BAND * w;
                let band = &grad_coverage[first..((b + 1) * BAND * w).min(n)];
                for (p, &g) in band.iter().enumerate().map(|(i, g)| (first + i, g)) {
                    if g == 0.0 {
                        continue;
                    }
                    let (Some(&a), Some(&e)) = (self.offsets.get(p), self.offsets.get(p + 1))
                    else {
                        continue;
                    };
                    let Some(list) = self.entries.get(a as usize..e as usize) else {
                        continue;
                    };
                    let px = [(p % w) as f64 + 0.5, (p / w) as f64 + 0.5];
                    for (j, &(f, d)) in list.iter().enumerate() {
                        // ∂S/∂D_j = Π_{i≠j} (1 − D_i)
                        let others: f64 = list
                            .iter()
                            .enumerate()
                            .filter(|(i, _)| *i != j)
                            .map(|(_, (_, di))| 1.0 - di)
                            .product();
                        let Some(tri) = tris.get(f as usize) else {
                            return Err(RenderError::SoftSilhouette(format!(
                                "triangle {f} is missing from tris"
                            )));
                        };
                        let Some(Some(edge)) = edges.get(f as usize) else {
                            return Err(RenderError::SoftSilhouette(format!(
                                "triangle {f} indexes past verts"
                            )));
                        };
                        let (_, gd) = edge.signed_dist_sq_grad(px);
                        let scale = g * others * d * (1.0 - d) / self.params.sigma;
                        for (c, &vi) in tri.iter().enumerate() {
                            out.push((vi, [scale * gd[c][0], scale * gd[c][1]]));
                        }
                    }
                }
                Ok(out)
            })
            .collect::<Result<_, RenderError>>()?;
        let mut grad = vec![[0.0; 2]; verts.len()];
        for (vi, d) in bands.iter().flatten() {
            if let Some(gv) = grad.get_mut(*vi as usize) {
                gv[0] += d[0];
                gv[1] += d[1];
            }
        }
        Ok(grad)
    }
}
