//! Finite-difference checks of every loss term's analytic gradient, and of
//! the total, on small random meshes and poses.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::{Intrinsics, Mesh, Sim3};
use universal6d_features3d::PointIndex;
use universal6d_refine::{
    LossWeights, Params, Problem, RefineConfig, RefineTarget, Topology, align_loss, chamfer_loss,
    mask_loss, pose_losses,
};
use universal6d_render::SoftSilhouetteParams;
use universal6d_render::testmesh::uv_sphere;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A lumpy sphere of unit-ish diagonal.
fn blob(seed: u64) -> Mesh {
    let mut r = rng(seed);
    let mut m = uv_sphere(0.35, 8, 12);
    for p in &mut m.positions {
        *p *= r.random_range(0.9f32..1.1);
    }
    m
}

fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-6)
}

/// Central differences of `f` along each coordinate of each point.
fn fd_points(p: &[Point3<f64>], f: &dyn Fn(&[Point3<f64>]) -> f64, h: f64) -> Vec<Vector3<f64>> {
    (0..p.len())
        .map(|i| {
            Vector3::from_fn(|k, _| {
                let mut a = p.to_vec();
                let mut b = p.to_vec();
                a[i][k] += h;
                b[i][k] -= h;
                (f(&a) - f(&b)) / (2.0 * h)
            })
        })
        .collect()
}

fn check(analytic: &[Vector3<f64>], numeric: &[Vector3<f64>], tol: f64, what: &str) {
    let scale = numeric
        .iter()
        .map(|g| g.amax())
        .fold(0.0, f64::max)
        .max(1e-9);
    for (i, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        for k in 0..3 {
            // Relative to the largest component: tiny entries carry FD noise.
            let err = (a[k] - n[k]).abs() / scale;
            assert!(
                err < tol,
                "{what}: vertex {i} axis {k}: analytic {} numeric {}",
                a[k],
                n[k]
            );
        }
    }
}

fn posed(seed: u64) -> Vec<Point3<f64>> {
    let m = blob(seed);
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.3, -0.2, 0.5)),
        Vector3::new(0.02, -0.01, 0.6),
        0.2,
    )
    .unwrap();
    m.positions.iter().map(|p| pose.apply(&p.cast())).collect()
}

#[test]
fn data_terms_match_finite_differences() {
    let p = posed(1);
    let mesh = blob(1);
    // Triangles several pixels wide: the soft silhouette's distance has
    // kinks on each triangle's medial axis, which then lies where the
    // coverage is saturated, so the loss is smooth where it matters.
    let k = Intrinsics::new(300.0, 300.0, 48.0, 48.0, 96, 96).unwrap();
    // Target mask: a disc a little off the projection.
    let target: Vec<bool> = (0..96 * 96)
        .map(|i| {
            let (u, v) = ((i % 96) as f64 + 0.5, (i / 96) as f64 + 0.5);
            (u - 52.0).powi(2) + (v - 44.0).powi(2) < 900.0
        })
        .collect();
    // Untruncated aggregation: the loss is smooth and the gradient exact.
    let params = SoftSilhouetteParams::new(1.0, 64, 1e-9);
    let f = |q: &[Point3<f64>]| {
        mask_loss(q, &mesh.triangles, &k, &target, &[], params)
            .unwrap()
            .0
    };
    let (v, g) = mask_loss(&p, &mesh.triangles, &k, &target, &[], params).unwrap();
    assert!(v > 0.05 && v < 0.95, "{v}");
    check(&g, &fd_points(&p, &f, 1e-6), 1e-3, "mask");
    // With the right third of the crop ignored (as if an occluder hid it).
    let ignore: Vec<bool> = (0..96 * 96).map(|i| i % 96 >= 64).collect();
    let fi = |q: &[Point3<f64>]| {
        mask_loss(q, &mesh.triangles, &k, &target, &ignore, params)
            .unwrap()
            .0
    };
    let (vi, gi) = mask_loss(&p, &mesh.triangles, &k, &target, &ignore, params).unwrap();
    assert!(
        (vi - v).abs() > 1e-3,
        "ignoring pixels changes the loss: {vi} vs {v}"
    );
    check(
        &gi,
        &fd_points(&p, &fi, 1e-6),
        1e-3,
        "mask with ignored pixels",
    );

    let mut r = rng(2);
    let tgt: Vec<Point3<f64>> = (0..40)
        .map(|_| {
            Point3::new(
                r.random_range(-0.06..0.06),
                r.random_range(-0.06..0.06),
                r.random_range(0.55..0.62),
            )
        })
        .collect();
    let index = PointIndex::new(&tgt);
    let facing: Vec<bool> = p.iter().map(|q| q.z < 0.6).collect();
    let f = |q: &[Point3<f64>]| chamfer_loss(q, &facing, &tgt, &index, 0.2).0;
    let (_, g) = chamfer_loss(&p, &facing, &tgt, &index, 0.2);
    check(&g, &fd_points(&p, &f, 1e-7), 1e-3, "chamfer");

    let pairs: Vec<(usize, Point3<f64>)> = (0..10).map(|i| (i * 3, tgt[i])).collect();
    let f = |q: &[Point3<f64>]| align_loss(q, &pairs, 0.2).0;
    let (_, g) = align_loss(&p, &pairs, 0.2);
    check(&g, &fd_points(&p, &f, 1e-6), 1e-4, "align");

    let p0 = posed(3);
    let f = |q: &[Point3<f64>]| pose_losses(q, &p0, 0.2).0.0;
    check(
        &pose_losses(&p, &p0, 0.2).0.1,
        &fd_points(&p, &f, 1e-6),
        1e-4,
        "pose",
    );
    let f = |q: &[Point3<f64>]| pose_losses(q, &p0, 0.2).1.0;
    check(
        &pose_losses(&p, &p0, 0.2).1.1,
        &fd_points(&p, &f, 1e-6),
        1e-4,
        "centre",
    );
}

#[test]
fn mesh_regularisers_match_finite_differences() {
    let mesh = blob(4);
    let rest: Vec<Point3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let topo = Topology::new(&rest, &mesh.triangles);
    let mut r = rng(5);
    let w: Vec<Point3<f64>> = rest
        .iter()
        .map(|p| p + Vector3::from_fn(|_, _| r.random_range(-0.02..0.02)))
        .collect();
    let f = |q: &[Point3<f64>]| topo.edge_loss(q).0;
    let (v, g) = topo.edge_loss(&w);
    assert!(v > 0.0);
    check(&g, &fd_points(&w, &f, 1e-7), 1e-3, "edge");
    let f = |q: &[Point3<f64>]| topo.normal_loss(q).0;
    let (v, g) = topo.normal_loss(&w);
    assert!(v > 0.0);
    assert!(topo.normal_loss(&rest).0 < 1e-20);
    check(&g, &fd_points(&w, &f, 1e-7), 1e-3, "normal");
    let dv: Vec<Vector3<f64>> = w.iter().zip(&rest).map(|(a, b)| a - b).collect();
    let f = |q: &[Point3<f64>]| {
        let d: Vec<Vector3<f64>> = q.iter().map(|p| p.coords).collect();
        topo.laplacian_loss(&d).0
    };
    let as_pts: Vec<Point3<f64>> = dv.iter().map(|d| Point3::from(*d)).collect();
    check(
        &topo.laplacian_loss(&dv).1,
        &fd_points(&as_pts, &f, 1e-7),
        1e-3,
        "laplacian",
    );
    // At rest every regulariser is zero.
    assert!(topo.edge_loss(&rest).0 < 1e-20);
    assert!(topo.laplacian_loss(&vec![Vector3::zeros(); rest.len()]).0 == 0.0);
}

#[test]
fn total_gradient_matches_finite_differences_for_every_parameter() {
    let mesh = blob(6);
    let coarse = Sim3::new(
        Rotation3::new(Vector3::new(0.1, 0.4, -0.2)),
        Vector3::new(0.01, 0.0, 0.6),
        0.2,
    )
    .unwrap();
    let k = Intrinsics::new(300.0, 300.0, 48.0, 48.0, 96, 96).unwrap();
    let mut r = rng(7);
    // Target points near every 4th posed vertex (a few millimetres off):
    // nearest neighbours are unique, so the Chamfer term is smooth here
    // (it has kinks where an assignment switches).
    let target = RefineTarget {
        points: mesh
            .positions
            .iter()
            .step_by(4)
            .map(|v| {
                coarse.apply(&v.cast()) + Vector3::from_fn(|_, _| r.random_range(-0.003..0.003))
            })
            .collect(),
        intrinsics: k,
        mask: (0..96 * 96)
            .map(|i| (i % 96) > 28 && (i % 96) < 70 && i / 96 > 24 && i / 96 < 68)
            .collect(),
        depth: Vec::new(),
        ignore: Vec::new(),
        beyond_frame: Vec::new(),
        known_scale: false,
        upright_axis: None,
    };
    let cfg = {
        let mut c = RefineConfig::default();
        c.silhouette = SoftSilhouetteParams::new(1.0, 64, 1e-9);
        c
    };
    let problem = Problem::new(&mesh, &coarse, &target, &cfg).unwrap();
    let mut x = Params::zero(mesh.positions.len());
    x.rotation = Rotation3::new(Vector3::new(0.02, -0.03, 0.01));
    x.translation = Vector3::new(0.003, -0.002, 0.004);
    x.log_scale = Vector3::new(0.05, -0.03, 0.02);
    for d in &mut x.deform {
        *d = Vector3::from_fn(|_, _| r.random_range(-0.01..0.01));
    }
    let pairs: Vec<(usize, Point3<f64>)> = (0..8).map(|i| (i * 5, target.points[i])).collect();
    let w = LossWeights::default();
    let visible = problem.visibility(&x).unwrap();
    assert!(visible.iter().any(|v| *v) && !visible.iter().all(|v| *v));
    let loss = |x: &Params| {
        problem
            .evaluate(x, &pairs, &visible, false)
            .unwrap()
            .0
            .total(&w)
    };
    let (_, g) = problem.evaluate(&x, &pairs, &visible, true).unwrap();
    let h = 1e-6;
    for k in 0..3 {
        let e = Vector3::ith(k, h);
        let (mut a, mut b) = (x.clone(), x.clone());
        a.rotation = Rotation3::new(e) * x.rotation;
        b.rotation = Rotation3::new(-e) * x.rotation;
        let n = (loss(&a) - loss(&b)) / (2.0 * h);
        assert!(
            rel_err(g.rotation[k], n) < 1e-3,
            "rotation {k}: {} vs {n}",
            g.rotation[k]
        );
        let (mut a, mut b) = (x.clone(), x.clone());
        a.translation[k] += h;
        b.translation[k] -= h;
        let n = (loss(&a) - loss(&b)) / (2.0 * h);
        assert!(
            rel_err(g.translation[k], n) < 1e-3,
            "translation {k}: {} vs {n}",
            g.translation[k]
        );
        let (mut a, mut b) = (x.clone(), x.clone());
        a.log_scale[k] += h;
        b.log_scale[k] -= h;
        let n = (loss(&a) - loss(&b)) / (2.0 * h);
        assert!(
            rel_err(g.log_scale[k], n) < 1e-3,
            "scale {k}: {} vs {n}",
            g.log_scale[k]
        );
    }
    let gmax = g.deform.iter().map(|v| v.amax()).fold(0.0, f64::max);
    for i in [0, 17, 40, mesh.positions.len() - 1] {
        for k in 0..3 {
            let (mut a, mut b) = (x.clone(), x.clone());
            a.deform[i][k] += h;
            b.deform[i][k] -= h;
            let n = (loss(&a) - loss(&b)) / (2.0 * h);
            assert!(
                (g.deform[i][k] - n).abs() / gmax < 1e-3,
                "deform {i},{k}: {} vs {n}",
                g.deform[i][k]
            );
        }
    }
}
