//! Level of detail: meshes simplified to a triangle budget with
//! meshoptimizer's edge-collapse simplifier (`meshopt`), over the same
//! vertices. The coarse stage and the refinement need a mesh's shape and
//! outline, not its millions of triangles: references are bounded on load
//! ([`simplified_mesh`]), and the refinement's soft silhouette runs on a
//! coarser proxy of the reference ([`simplified_triangles`]).

use universal6d_core::Mesh;

/// Triangles of (`positions`, `triangles`) simplified to at most
/// `max_triangles`, moving the surface by at most `max_error` of the mesh's
/// extent (meshoptimizer stops at whichever bound it meets first), as
/// triples of the same vertex indices. Vertices at the same position are
/// welded first (loaders split them at normal and texture seams). The input triangles when they are
/// within the budget, or when simplification would leave none.
///
/// ```
/// use nalgebra::Point3;
/// use universal6d_render::lod::simplified_triangles;
///
/// // A flat 33 x 33 grid: 2,048 triangles that 2 describe as well.
/// let n = 33u32;
/// let positions: Vec<Point3<f32>> = (0..n * n)
///     .map(|i| Point3::new((i % n) as f32, (i / n) as f32, 0.0))
///     .collect();
/// let mut triangles = Vec::new();
/// for y in 0..n - 1 {
///     for x in 0..n - 1 {
///         let i = y * n + x;
///         triangles.push([i, i + 1, i + n]);
///         triangles.push([i + 1, i + n + 1, i + n]);
///     }
/// }
/// let fewer = simplified_triangles(&positions, &triangles, 500, 0.01);
/// assert!(fewer.len() <= 500 && !fewer.is_empty());
/// ```
pub fn simplified_triangles(
    positions: &[nalgebra::Point3<f32>],
    triangles: &[[u32; 3]],
    max_triangles: usize,
    max_error: f32,
) -> Vec<[u32; 3]> {
    simplify(positions, triangles, max_triangles, max_error, false)
}

/// [`simplified_triangles`]; with `sloppy_fallback`, a result still over
/// the budget (the mesh's topology, open borders or non-manifold edges,
/// stopped the simplifier short) is replaced by meshoptimizer's sloppy
/// simplifier, which ignores topology.
/// How far above the budget a reference is clustered before the edge
/// collapses (see `simplify`).
const SLOPPY_FIRST: usize = 20;

fn simplify(
    positions: &[nalgebra::Point3<f32>],
    triangles: &[[u32; 3]],
    max_triangles: usize,
    max_error: f32,
    sloppy_fallback: bool,
) -> Vec<[u32; 3]> {
    if triangles.len() <= max_triangles
        || positions.is_empty()
        || triangles
            .iter()
            .flatten()
            .any(|&i| i as usize >= positions.len())
    {
        return triangles.to_vec();
    }
    let bytes: Vec<u8> = positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .flat_map(f32::to_le_bytes)
        .collect();
    let Ok(adapter) = meshopt::VertexDataAdapter::new(&bytes, 12, 0) else {
        return triangles.to_vec();
    };
    // Weld vertices at the same position, so that seams are not borders the
    // simplifier must keep.
    // Sorting by (bits, index) puts each position's first vertex first: the
    // same map as a hash of first occurrences, without the hashing (a
    // million-vertex scan hashed for 0.3 s).
    let key = |i: usize| {
        let p = positions[i];
        [p.x.to_bits(), p.y.to_bits(), p.z.to_bits(), i as u32]
    };
    let mut order: Vec<[u32; 4]> = (0..positions.len()).map(key).collect();
    order.sort_unstable();
    let mut welded = vec![0u32; positions.len()];
    let mut first = 0u32;
    for (k, e) in order.iter().enumerate() {
        if k == 0 || e[..3] != order[k - 1][..3] {
            first = e[3];
        }
        welded[e[3] as usize] = first;
    }
    let indices: Vec<u32> = triangles
        .iter()
        .flatten()
        .map(|&i| welded[i as usize])
        .collect();
    let target = max_triangles.max(1) * 3;
    // A mesh far above the budget (a scan or CAD model of millions of
    // triangles) is first clustered down to SLOPPY_FIRST times the budget
    // (meshoptimizer's sloppy simplifier, linear in the triangles), so the
    // edge collapses, which rank every edge, run on a mesh of that size.
    let indices = if sloppy_fallback && indices.len() > SLOPPY_FIRST * target {
        let coarse =
            meshopt::simplify_sloppy(&indices, &adapter, SLOPPY_FIRST * target, max_error, None);
        if coarse.is_empty() { indices } else { coarse }
    } else {
        indices
    };
    let mut out = meshopt::simplify(
        &indices,
        &adapter,
        target,
        max_error,
        meshopt::SimplifyOptions::None,
        None,
    );
    if sloppy_fallback && out.len() > target {
        out = meshopt::simplify_sloppy(&indices, &adapter, target, max_error, None);
    }
    let out: Vec<[u32; 3]> = out.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    if out.is_empty() {
        triangles.to_vec()
    } else {
        out
    }
}

/// `mesh` with at most `max_triangles` triangles: simplified (any error,
/// the budget decides; the sloppy simplifier when the mesh's topology stops
/// the edge collapses short of it) when it has more, then compacted to the vertices
/// its triangles use, their normals, texture coordinates and colours
/// carried along. Returns the mesh unchanged when it is within the budget.
///
/// ```
/// use nalgebra::Point3;
/// use universal6d_core::Mesh;
/// use universal6d_render::lod::simplified_mesh;
///
/// let n = 33u32;
/// let positions: Vec<Point3<f32>> = (0..n * n)
///     .map(|i| Point3::new((i % n) as f32, (i / n) as f32, 0.0))
///     .collect();
/// let mut triangles = Vec::new();
/// for y in 0..n - 1 {
///     for x in 0..n - 1 {
///         let i = y * n + x;
///         triangles.push([i, i + 1, i + n]);
///         triangles.push([i + 1, i + n + 1, i + n]);
///     }
/// }
/// let grid = Mesh::new(positions, triangles)?;
/// let small = simplified_mesh(&grid, 100);
/// assert!(small.triangles.len() <= 100);
/// assert!(small.positions.len() < grid.positions.len());
/// small.validate()?;
/// # Ok::<(), universal6d_core::CoreError>(())
/// ```
pub fn simplified_mesh(mesh: &Mesh, max_triangles: usize) -> Mesh {
    if mesh.triangles.len() <= max_triangles {
        return mesh.clone();
    }
    let tris = simplify(&mesh.positions, &mesh.triangles, max_triangles, 1.0, true);
    // Keep the used vertices in their original order.
    let mut remap = vec![u32::MAX; mesh.positions.len()];
    for &i in tris.iter().flatten() {
        remap[i as usize] = 0;
    }
    let kept: Vec<usize> = (0..mesh.positions.len())
        .filter(|&i| remap[i] == 0)
        .collect();
    for (new, &old) in kept.iter().enumerate() {
        remap[old] = new as u32;
    }
    Mesh {
        positions: kept.iter().map(|&i| mesh.positions[i]).collect(),
        triangles: tris.iter().map(|t| t.map(|i| remap[i as usize])).collect(),
        normals: mesh
            .normals
            .as_ref()
            .map(|v| kept.iter().map(|&i| v[i]).collect()),
        uvs: mesh
            .uvs
            .as_ref()
            .map(|v| kept.iter().map(|&i| v[i]).collect()),
        colors: mesh
            .colors
            .as_ref()
            .map(|v| kept.iter().map(|&i| v[i]).collect()),
        texture: mesh.texture.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testmesh::uv_sphere;

    #[test]
    fn within_budget_is_unchanged() {
        let s = uv_sphere(1.0, 9, 8);
        assert_eq!(
            simplified_triangles(&s.positions, &s.triangles, s.triangles.len(), 0.01),
            s.triangles
        );
        assert_eq!(
            simplified_mesh(&s, s.triangles.len()).positions,
            s.positions
        );
    }

    #[test]
    fn a_mesh_far_above_the_budget_is_clustered_first_and_keeps_its_shape() {
        // 32k triangles to 400: 80 times the budget, past SLOPPY_FIRST.
        let s = uv_sphere(1.0, 129, 128);
        assert!(s.triangles.len() > SLOPPY_FIRST * 400);
        let small = simplified_mesh(&s, 400);
        assert!(small.triangles.len() <= 400, "{}", small.triangles.len());
        assert!(small.triangles.len() >= 200, "{}", small.triangles.len());
        small.validate().unwrap();
        for p in &small.positions {
            assert!((p.coords.norm() - 1.0).abs() < 1e-5, "{p}");
        }
        assert_unit_box(&small, 0.1);
    }

    /// The mesh's box is the unit sphere's, within `tol` on every side.
    fn assert_unit_box(m: &Mesh, tol: f64) {
        let b = m.aabb().unwrap();
        for k in 0..3 {
            assert!(
                (b.max[k] - 1.0).abs() < tol && (b.min[k] + 1.0).abs() < tol,
                "{b:?}"
            );
        }
    }

    #[test]
    fn simplified_sphere_keeps_its_shape_and_attributes() {
        let mut s = uv_sphere(1.0, 65, 64);
        let n = s.positions.len();
        s.colors = Some((0..n).map(|i| [i as f32 / n as f32, 0.5, 0.25]).collect());
        let small = simplified_mesh(&s, 800);
        assert!(small.triangles.len() <= 800, "{}", small.triangles.len());
        assert!(small.triangles.len() >= 400, "{}", small.triangles.len());
        small.validate().unwrap();
        // Every kept vertex is an original one, with its own colour.
        let colors = small.colors.as_ref().unwrap();
        for (p, c) in small.positions.iter().zip(colors) {
            let i = s.positions.iter().position(|q| q == p).unwrap();
            assert_eq!(*c, s.colors.as_ref().unwrap()[i]);
            assert!((p.coords.norm() - 1.0).abs() < 1e-5);
        }
        // Its box is the sphere's, within a few percent.
        assert_unit_box(&small, 0.05);
    }

    #[test]
    fn bad_indices_leave_the_triangles_alone() {
        let s = uv_sphere(1.0, 9, 8);
        let mut tris = s.triangles.clone();
        tris[0][0] = 10_000;
        assert_eq!(simplified_triangles(&s.positions, &tris, 10, 1.0), tris);
    }
}
