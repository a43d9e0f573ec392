use std::path::PathBuf;

use nalgebra::{Point3, Vector3};

use crate::{Aabb, CoreError, Result, RgbImage, Sim3};

/// A triangle mesh with optional per-vertex normals, texture coordinates,
/// colours and one diffuse texture.
///
/// Appearance model used by the renderers: albedo = vertex colour (white when
/// absent) times the texture sample (when the mesh has a texture and all three
/// UVs of the triangle are finite). Vertices of untextured parts of a mixed
/// mesh carry [`Mesh::NO_UV`].
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions (object frame, metres or NOCS units).
    pub positions: Vec<Point3<f32>>,
    /// Triangles as vertex-index triples (any winding: treat as two-sided).
    pub triangles: Vec<[u32; 3]>,
    /// Unit vertex normals, when known.
    pub normals: Option<Vec<Vector3<f32>>>,
    /// Texture coordinates (OpenGL convention: `v = 0` at the bottom row of
    /// the texture), [`Mesh::NO_UV`] for untextured vertices.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Linear RGB vertex colours in `[0, 1]`.
    pub colors: Option<Vec<[f32; 3]>>,
    /// The diffuse texture, sampled through [`Mesh::uvs`].
    pub texture: Option<RgbImage>,
}

impl Mesh {
    /// UV value of a vertex that is not textured.
    pub const NO_UV: [f32; 2] = [f32::NAN, f32::NAN];

    /// A validated mesh with positions and triangles only.
    ///
    /// # Errors
    /// As [`Mesh::validate`].
    pub fn new(positions: Vec<Point3<f32>>, triangles: Vec<[u32; 3]>) -> Result<Self> {
        let m = Self {
            positions,
            triangles,
            normals: None,
            uvs: None,
            colors: None,
            texture: None,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks the invariants every consumer relies on: at least one vertex
    /// and one triangle, indices in range, finite positions, and attribute
    /// arrays with one entry per vertex.
    ///
    /// # Errors
    /// [`CoreError::InvalidMesh`] naming the field.
    pub fn validate(&self) -> Result<()> {
        self.validate_from(None)
    }

    pub(crate) fn validate_from(&self, origin: Option<PathBuf>) -> Result<()> {
        let err = |reason: String| {
            Err(CoreError::InvalidMesh {
                origin: origin.clone(),
                reason,
            })
        };
        let n = self.positions.len();
        if n == 0 {
            return err("the mesh has no vertices".into());
        }
        if self.triangles.is_empty() {
            return err("the mesh has no triangles (a point cloud is not a mesh)".into());
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return err(format!(
                "positions[{i}] is not finite: {:?}",
                self.positions[i]
            ));
        }
        if let Some((t, tri)) = self
            .triangles
            .iter()
            .enumerate()
            .find(|(_, tri)| tri.iter().any(|&i| i as usize >= n))
        {
            return err(format!(
                "triangles[{t}] = {tri:?} indexes past the {n} vertices"
            ));
        }
        let lens = [
            ("normals", self.normals.as_ref().map(Vec::len)),
            ("uvs", self.uvs.as_ref().map(Vec::len)),
            ("colors", self.colors.as_ref().map(Vec::len)),
        ];
        for (field, len) in lens {
            if let Some(l) = len
                && l != n
            {
                return err(format!("{field} has {l} entries for {n} vertices"));
            }
        }
        if let Some(tex) = &self.texture
            && (tex.width() == 0 || tex.height() == 0)
        {
            return err("the texture image is empty".into());
        }
        Ok(())
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Tight bounding box in `f64`, `None` for an empty mesh.
    pub fn aabb(&self) -> Option<Aabb> {
        let pts: Vec<Point3<f64>> = self.positions.iter().map(|p| p.cast()).collect();
        Aabb::from_points(&pts)
    }

    /// Bounding-box side lengths (zero for an empty mesh).
    pub fn extents(&self) -> Vector3<f64> {
        self.aabb().map_or_else(Vector3::zeros, |b| b.extents())
    }

    /// Bounding-box diagonal length (zero for an empty mesh).
    pub fn diagonal(&self) -> f64 {
        self.extents().norm()
    }

    /// Area-weighted vertex normals (orientation follows the triangle
    /// winding; zero vectors for isolated vertices).
    pub fn compute_vertex_normals(&self) -> Vec<Vector3<f32>> {
        let mut acc = vec![Vector3::<f32>::zeros(); self.positions.len()];
        for tri in &self.triangles {
            let [a, b, c] = tri.map(|i| self.positions.get(i as usize).copied());
            if let (Some(a), Some(b), Some(c)) = (a, b, c) {
                let n = (b - a).cross(&(c - a));
                for &i in tri {
                    if let Some(slot) = acc.get_mut(i as usize) {
                        *slot += n;
                    }
                }
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize(1e-20).unwrap_or_else(Vector3::zeros))
            .collect()
    }

    /// The mesh with every position mapped through `t` (normals rotated).
    pub fn transformed(&self, t: &Sim3) -> Mesh {
        let mut m = self.clone();
        for p in &mut m.positions {
            *p = t.apply_f32(p);
        }
        if let Some(ns) = &mut m.normals {
            let r = t.rotation.cast::<f32>();
            for n in ns {
                *n = r * *n;
            }
        }
        m
    }

    /// Centres the mesh on its bounding box and scales it to unit diagonal
    /// (the NOCS canonical frame). Returns the normalised mesh and the
    /// transform that maps normalised coordinates back to the original ones.
    ///
    /// # Errors
    /// [`CoreError::InvalidMesh`] for an empty or zero-size mesh.
    pub fn normalized(&self) -> Result<(Mesh, Sim3)> {
        let b = self.aabb().ok_or_else(|| CoreError::InvalidMesh {
            origin: None,
            reason: "cannot normalise an empty mesh".into(),
        })?;
        let d = b.diagonal();
        if d.is_nan() || d <= 0.0 {
            return Err(CoreError::InvalidMesh {
                origin: None,
                reason: "cannot normalise a mesh of zero size".into(),
            });
        }
        let back = Sim3::new(nalgebra::Rotation3::identity(), b.center().coords, d)?;
        Ok((self.transformed(&back.inverse()), back))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        Mesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 2.0, 0.0),
                Point3::new(0.0, 0.0, 3.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn validation_names_the_field() {
        let e = Mesh::new(vec![Point3::origin()], vec![]).unwrap_err();
        assert!(e.to_string().contains("no triangles"), "{e}");
        let e = Mesh::new(vec![Point3::origin(); 3], vec![[0, 1, 3]]).unwrap_err();
        assert!(e.to_string().contains("triangles[0]"), "{e}");
        let e = Mesh::new(
            vec![
                Point3::origin(),
                Point3::new(f32::NAN, 0.0, 0.0),
                Point3::origin(),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap_err();
        assert!(e.to_string().contains("positions[1]"), "{e}");
        let mut m = tetra();
        m.colors = Some(vec![[1.0; 3]; 3]);
        assert!(
            m.validate()
                .unwrap_err()
                .to_string()
                .contains("colors has 3 entries")
        );
    }

    #[test]
    fn geometry_helpers() {
        let m = tetra();
        assert_eq!(m.extents(), Vector3::new(1.0, 2.0, 3.0));
        let (n, back) = m.normalized().unwrap();
        assert!((n.diagonal() - 1.0).abs() < 1e-6);
        assert!((back.scale - 14f64.sqrt()).abs() < 1e-12);
        let c = n.aabb().unwrap().center();
        assert!(c.coords.norm() < 1e-6);
        let normals = m.compute_vertex_normals();
        assert!(normals.iter().all(|n| (n.norm() - 1.0).abs() < 1e-5));
    }
}
