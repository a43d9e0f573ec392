//! PyTorch3D-style mesh regularisers on the deformed vertices `W = V + ΔV`
//! (object frame, before the per-axis scale), with their gradients:
//!
//! * edge length: `mean ((|w_a − w_b| − l_ab) / l_ab)²`, the relative change
//!   of each edge's rest length `l_ab` (PyTorch3D's `mesh_edge_loss` pulls
//!   edges towards a fixed length, which would shrink the reference);
//! * uniform Laplacian of the deformation: `mean |ΔV_i − mean_{j~i} ΔV_j|²`
//!   (smooth deformations; PyTorch3D's Laplacian of the positions would
//!   flatten the reference's own detail);
//! * normal consistency: `mean (n_f · n_g − c_fg)²` over edges shared by
//!   two faces, `c_fg` the rest mesh's value: PyTorch3D's
//!   `mesh_normal_consistency` (`1 − n_f · n_g`) measured against the rest
//!   shape, so sharp edges of the reference (a laptop's, a camera's) and
//!   inconsistent winding are not penalised, only bending.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

/// Edges, neighbours and face adjacency of a mesh, precomputed once.
#[derive(Debug, Clone)]
pub struct Topology {
    edges: Vec<(usize, usize, f64)>,
    neighbours: Vec<Vec<usize>>,
    face_pairs: Vec<(usize, usize, f64)>,
    triangles: Vec<[usize; 3]>,
}

impl Topology {
    /// From the rest positions and triangles (degenerate edges, of zero rest
    /// length, are left out of the edge term).
    pub fn new(rest: &[Point3<f64>], triangles: &[[u32; 3]]) -> Self {
        let mut edge_faces: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
        let tris: Vec<[usize; 3]> = triangles.iter().map(|t| t.map(|i| i as usize)).collect();
        for (f, t) in tris.iter().enumerate() {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                if a != b {
                    edge_faces.entry((a.min(b), a.max(b))).or_default().push(f);
                }
            }
        }
        let mut neighbours = vec![Vec::new(); rest.len()];
        let mut edges = Vec::with_capacity(edge_faces.len());
        let mut face_pairs = Vec::new();
        for (&(a, b), faces) in &edge_faces {
            neighbours[a].push(b);
            neighbours[b].push(a);
            let l = (rest[a] - rest[b]).norm();
            if l > 1e-12 {
                edges.push((a, b, l));
            }
            if let [f, g] = faces[..] {
                face_pairs.push((f, g, 0.0));
            }
        }
        let mut topo = Self {
            edges,
            neighbours,
            face_pairs,
            triangles: tris,
        };
        let (normals, _) = topo.face_normals(rest);
        for fp in &mut topo.face_pairs {
            fp.2 = match (normals[fp.0], normals[fp.1]) {
                (Some(a), Some(b)) => a.dot(&b),
                _ => 1.0,
            };
        }
        topo
    }

    /// Unit normals (`None` for degenerate faces) and raw cross products.
    fn face_normals(&self, w: &[Point3<f64>]) -> (Vec<Option<Vector3<f64>>>, Vec<Vector3<f64>>) {
        let raw: Vec<Vector3<f64>> = self
            .triangles
            .iter()
            .map(|t| (w[t[1]] - w[t[0]]).cross(&(w[t[2]] - w[t[0]])))
            .collect();
        (raw.iter().map(|c| c.try_normalize(1e-15)).collect(), raw)
    }

    /// Edge-length term and its gradient with respect to `w`.
    pub fn edge_loss(&self, w: &[Point3<f64>]) -> (f64, Vec<Vector3<f64>>) {
        let mut g = vec![Vector3::zeros(); w.len()];
        if self.edges.is_empty() {
            return (0.0, g);
        }
        let n = self.edges.len() as f64;
        let mut v = 0.0;
        for &(a, b, l) in &self.edges {
            let d = w[a] - w[b];
            let len = d.norm();
            let r = (len - l) / l;
            v += r * r / n;
            if len > 1e-15 {
                let dir = d / len;
                let c = 2.0 * r / (l * n);
                g[a] += dir * c;
                g[b] -= dir * c;
            }
        }
        (v, g)
    }

    /// Uniform Laplacian of the deformation `dv` and its gradient.
    pub fn laplacian_loss(&self, dv: &[Vector3<f64>]) -> (f64, Vec<Vector3<f64>>) {
        let n = dv.len().max(1) as f64;
        let lap: Vec<Vector3<f64>> = dv
            .iter()
            .zip(&self.neighbours)
            .map(|(d, nb)| {
                if nb.is_empty() {
                    Vector3::zeros()
                } else {
                    d - nb.iter().map(|&j| dv[j]).sum::<Vector3<f64>>() / nb.len() as f64
                }
            })
            .collect();
        let v = lap.iter().map(|l| l.norm_squared()).sum::<f64>() / n;
        let mut g = vec![Vector3::zeros(); dv.len()];
        for (i, nb) in self.neighbours.iter().enumerate() {
            if nb.is_empty() {
                continue;
            }
            let li = 2.0 * lap[i] / n;
            g[i] += li;
            let share = li / nb.len() as f64;
            for &j in nb {
                g[j] -= share;
            }
        }
        (v, g)
    }

    /// Normal consistency and its gradient with respect to `w`.
    pub fn normal_loss(&self, w: &[Point3<f64>]) -> (f64, Vec<Vector3<f64>>) {
        let mut g = vec![Vector3::zeros(); w.len()];
        if self.face_pairs.is_empty() {
            return (0.0, g);
        }
        let (unit, raw) = self.face_normals(w);
        let mut d_unit = vec![Vector3::zeros(); raw.len()];
        let n = self.face_pairs.len() as f64;
        let mut v = 0.0;
        for &(f, h, c0) in &self.face_pairs {
            let (Some(a), Some(b)) = (unit[f], unit[h]) else {
                continue;
            };
            let r = a.dot(&b) - c0;
            v += r * r / n;
            d_unit[f] += b * (2.0 * r / n);
            d_unit[h] += a * (2.0 * r / n);
        }
        for (f, t) in self.triangles.iter().enumerate() {
            let Some(u) = unit[f] else { continue };
            let c = raw[f];
            // d(c/|c|) = (I − u uᵀ) dc / |c|.
            let gc = (d_unit[f] - u * u.dot(&d_unit[f])) / c.norm();
            let (e1, e2) = (w[t[1]] - w[t[0]], w[t[2]] - w[t[0]]);
            let g1 = e2.cross(&gc);
            let g2 = gc.cross(&e1);
            g[t[0]] -= g1 + g2;
            g[t[1]] += g1;
            g[t[2]] += g2;
        }
        (v, g)
    }

    /// Vertex neighbours (for diagnostics and tests).
    pub fn neighbours(&self, i: usize) -> &[usize] {
        self.neighbours.get(i).map_or(&[], Vec::as_slice)
    }
}
