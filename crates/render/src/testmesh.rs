//! Procedural meshes for tests, examples and benchmarks.

use nalgebra::Point3;
use universal6d_core::Mesh;

/// Axis-aligned cube of side 1 centred at the origin: 8 vertices, 12
/// triangles, outward winding.
pub fn unit_cube() -> Mesh {
    let p = |x: f32, y: f32, z: f32| Point3::new(x - 0.5, y - 0.5, z - 0.5);
    let positions = vec![
        p(0.0, 0.0, 0.0),
        p(1.0, 0.0, 0.0),
        p(1.0, 1.0, 0.0),
        p(0.0, 1.0, 0.0),
        p(0.0, 0.0, 1.0),
        p(1.0, 0.0, 1.0),
        p(1.0, 1.0, 1.0),
        p(0.0, 1.0, 1.0),
    ];
    let triangles = vec![
        [0, 2, 1],
        [0, 3, 2], // z = -0.5
        [4, 5, 6],
        [4, 6, 7], // z = +0.5
        [0, 1, 5],
        [0, 5, 4], // y = -0.5
        [3, 7, 6],
        [3, 6, 2], // y = +0.5
        [0, 4, 7],
        [0, 7, 3], // x = -0.5
        [1, 2, 6],
        [1, 6, 5], // x = +0.5
    ];
    Mesh {
        positions,
        triangles,
        normals: None,
        uvs: None,
        colors: None,
        texture: None,
    }
}

/// UV sphere of radius `r` with `rings` latitude bands and `segments`
/// longitude segments: `2 * segments * (rings - 1)` triangles.
pub fn uv_sphere(r: f32, rings: u32, segments: u32) -> Mesh {
    let (rings, segments) = (rings.max(2), segments.max(3));
    let mut positions = vec![Point3::new(0.0, r, 0.0)];
    for i in 1..rings {
        let theta = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            positions.push(Point3::new(
                r * theta.sin() * phi.cos(),
                r * theta.cos(),
                r * theta.sin() * phi.sin(),
            ));
        }
    }
    positions.push(Point3::new(0.0, -r, 0.0));
    let bottom = positions.len() as u32 - 1;
    let ring = |i: u32, j: u32| 1 + (i - 1) * segments + (j % segments);
    let mut triangles = Vec::new();
    for j in 0..segments {
        triangles.push([0, ring(1, j + 1), ring(1, j)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j + 1),
                ring(i + 1, j),
            );
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    for j in 0..segments {
        triangles.push([bottom, ring(rings - 1, j), ring(rings - 1, j + 1)]);
    }
    Mesh {
        positions,
        triangles,
        normals: None,
        uvs: None,
        colors: None,
        texture: None,
    }
}
