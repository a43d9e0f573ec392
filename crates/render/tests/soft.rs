//! Soft silhouette: finite-difference gradient checks and agreement with the
//! hard rasterizer.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::{Intrinsics, Mesh, Sim3};
use universal6d_render::testmesh::uv_sphere;
use universal6d_render::{CpuRasterizer, Renderer, SoftSilhouette, SoftSilhouetteParams};

/// Projects a posed mesh to pixel coordinates.
fn project(mesh: &Mesh, pose: &Sim3, k: &Intrinsics) -> Vec<[f64; 2]> {
    mesh.positions
        .iter()
        .map(|p| {
            let c = pose.apply(&Point3::from(p.coords.cast::<f64>()));
            let (u, v) = k.project(&c).unwrap();
            [u, v]
        })
        .collect()
}

/// Projected vertices, triangles, per-pixel loss weights, grid size.
type Case = (Vec<[f64; 2]>, Vec<[u32; 3]>, Vec<f64>, u32);

fn random_case(seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A small random mesh: a coarse sphere with jittered vertices, random pose.
    let mut mesh = uv_sphere(0.5, 4, 5);
    for p in &mut mesh.positions {
        *p += Vector3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
        );
    }
    let aa = Vector3::new(
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
    );
    let pose = Sim3::new(
        Rotation3::new(aa),
        Vector3::new(
            rng.random_range(-0.02..0.02),
            rng.random_range(-0.02..0.02),
            rng.random_range(0.8..1.2),
        ),
        0.08,
    )
    .unwrap();
    let size = 32;
    let k = Intrinsics::new(300.0, 300.0, 16.0, 16.0, size, size).unwrap();
    let verts = project(&mesh, &pose, &k);
    let weights: Vec<f64> = (0..size * size)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    (verts, mesh.triangles, weights, size)
}

fn loss(
    verts: &[[f64; 2]],
    tris: &[[u32; 3]],
    w: &[f64],
    size: u32,
    params: SoftSilhouetteParams,
) -> f64 {
    let s = SoftSilhouette::new(verts, tris, size, size, params).unwrap();
    s.coverage().iter().zip(w).map(|(c, w)| c * w).sum()
}

#[test]
fn gradient_matches_finite_differences() {
    // k_nearest above the face count and a tiny epsilon: no selection
    // changes under the perturbation, so the loss is smooth.
    let params = SoftSilhouetteParams::new(2.0, 64, 1e-12);
    let mut worst: f64 = 0.0;
    for seed in 0..8 {
        let (verts, tris, w, size) = random_case(seed);
        let s = SoftSilhouette::new(&verts, &tris, size, size, params).unwrap();
        let grad = s.backward(&verts, &tris, &w).unwrap();
        let h = 1e-5;
        let scale = grad
            .iter()
            .flat_map(|g| g.iter())
            .fold(0.0f64, |a, b| a.max(b.abs()));
        for (i, g) in grad.iter().enumerate() {
            for c in 0..2 {
                let mut vp = verts.clone();
                let mut vm = verts.clone();
                vp[i][c] += h;
                vm[i][c] -= h;
                let fd = (loss(&vp, &tris, &w, size, params) - loss(&vm, &tris, &w, size, params))
                    / (2.0 * h);
                let err = (fd - g[c]).abs() / (fd.abs().max(g[c].abs()).max(1e-3 * scale));
                worst = worst.max(err);
                assert!(
                    err < 1e-3,
                    "seed {seed} vertex {i}.{c}: analytic {} vs fd {fd} (rel {err:e})",
                    g[c]
                );
            }
        }
    }
    eprintln!("worst relative gradient error {worst:e}");
}

#[test]
fn soft_iou_gradient_matches_finite_differences() {
    let params = SoftSilhouetteParams::new(1.0, 64, 1e-12);
    let (verts, tris, _, size) = random_case(99);
    let target: Vec<bool> = (0..size * size)
        .map(|i| (i % size) > 12 && (i / size) > 10 && (i / size) < 24)
        .collect();
    let iou = |v: &[[f64; 2]]| {
        SoftSilhouette::new(v, &tris, size, size, params)
            .unwrap()
            .soft_iou(&target)
            .unwrap()
            .0
    };
    let s = SoftSilhouette::new(&verts, &tris, size, size, params).unwrap();
    let (_, g_s) = s.soft_iou(&target).unwrap();
    let grad = s.backward(&verts, &tris, &g_s).unwrap();
    let h = 1e-5;
    for i in [0, 3, 7, 12] {
        let mut vp = verts.clone();
        let mut vm = verts.clone();
        vp[i][0] += h;
        vm[i][0] -= h;
        let fd = (iou(&vp) - iou(&vm)) / (2.0 * h);
        assert!(
            (fd - grad[i][0]).abs() <= 1e-3 * fd.abs().max(1e-6),
            "{fd} vs {}",
            grad[i][0]
        );
    }
}

#[test]
fn sharp_soft_silhouette_approaches_the_hard_mask() {
    let mesh = uv_sphere(0.5, 16, 24);
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.3, 0.2, 0.1)),
        Vector3::new(0.0, 0.0, 1.0),
        0.1,
    )
    .unwrap();
    let k = Intrinsics::new(400.0, 400.0, 32.0, 32.0, 64, 64).unwrap();
    let hard = CpuRasterizer::default()
        .render(&mesh, &pose, &k)
        .unwrap()
        .mask;
    let soft = SoftSilhouette::new(&project(&mesh, &pose, &k), &mesh.triangles, 64, 64, {
        let mut p = SoftSilhouetteParams::default();
        p.sigma = 0.05;
        p
    })
    .unwrap();
    let agree = hard
        .as_slice()
        .iter()
        .zip(soft.coverage())
        .filter(|(h, s)| **h == (**s > 0.5))
        .count();
    // Only pixels whose centre lies within a fraction of a pixel of the outline may disagree.
    assert!(agree as f64 >= 0.99 * 4096.0, "{agree} of 4096 agree");
    let (iou, _) = soft.soft_iou(hard.as_slice()).unwrap();
    assert!(iou > 0.95, "{iou}");
}

#[test]
fn bad_inputs() {
    let p = SoftSilhouetteParams::default();
    assert!(SoftSilhouette::new(&[[0.0, 0.0]], &[[0, 0, 1]], 4, 4, p).is_err());
    assert!(SoftSilhouette::new(&[[f64::NAN, 0.0]; 3], &[[0, 1, 2]], 4, 4, p).is_err());
    assert!(SoftSilhouette::new(&[[0.0, 0.0]; 3], &[[0, 1, 2]], 0, 4, p).is_err());
    assert!(
        SoftSilhouette::new(
            &[[0.0, 0.0]; 3],
            &[[0, 1, 2]],
            4,
            4,
            SoftSilhouetteParams::new(0.0, p.k_nearest, p.epsilon)
        )
        .is_err()
    );
    let s =
        SoftSilhouette::new(&[[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]], &[[0, 1, 2]], 4, 4, p).unwrap();
    assert!(
        s.backward(&[[0.0, 0.0]; 3], &[[0, 1, 2]], &[0.0; 3])
            .is_err()
    );
    assert!(s.soft_iou(&[true; 3]).is_err());
}
