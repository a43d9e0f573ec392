//! CPU vs wgpu parity (run with `--features wgpu`; CI runs it under Mesa's
//! lavapipe). Without an adapter the test fails under CI and skips elsewhere.

#![cfg(feature = "wgpu")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Intrinsics, Mesh, Sim3};
use universal6d_render::testmesh::{unit_cube, uv_sphere};
use universal6d_render::{CpuRasterizer, Renderer, WgpuRenderer};

fn gpu() -> Option<WgpuRenderer> {
    match WgpuRenderer::new() {
        Ok(r) => {
            eprintln!("wgpu adapter: {}", r.adapter_name());
            Some(r)
        }
        Err(e) if std::env::var_os("CI").is_some() => {
            panic!("CI must provide a wgpu adapter (lavapipe): {e}")
        }
        Err(e) => {
            eprintln!("SKIPPED: {e}");
            None
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

#[test]
fn cpu_and_wgpu_agree() {
    let Some(gpu) = gpu() else { return };
    let cpu = CpuRasterizer::default();
    let k = Intrinsics::real275();
    let mut jitter = uv_sphere(0.5, 30, 40);
    for (i, p) in jitter.positions.iter_mut().enumerate() {
        let f = (i as f32 * 12.9898).sin() * 0.04;
        p.coords *= 1.0 + f;
    }
    let scenes: Vec<(&str, Mesh, Sim3)> = vec![
        (
            "cube",
            unit_cube(),
            Sim3::new(
                Rotation3::new(Vector3::new(0.4, 0.7, 0.1)),
                Vector3::new(0.02, -0.01, 0.6),
                0.12,
            )
            .unwrap(),
        ),
        (
            "sphere",
            uv_sphere(0.5, 40, 60),
            Sim3::new(
                Rotation3::new(Vector3::new(-0.3, 0.2, 0.5)),
                Vector3::new(-0.05, 0.03, 0.8),
                0.25,
            )
            .unwrap(),
        ),
        (
            "jittered",
            jitter,
            Sim3::new(
                Rotation3::new(Vector3::new(1.3, -0.2, 2.5)),
                Vector3::new(0.0, 0.0, 0.5),
                0.2,
            )
            .unwrap(),
        ),
    ];
    for (name, mesh, pose) in scenes {
        let a = cpu.render(&mesh, &pose, &k).unwrap();
        let b = gpu.render(&mesh, &pose, &k).unwrap();
        let iou = a.mask.iou(&b.mask).unwrap();
        let (mut dz, mut dobj) = (Vec::new(), Vec::new());
        for (i, (&ma, &mb)) in a.mask.as_slice().iter().zip(b.mask.as_slice()).enumerate() {
            if ma && mb {
                dz.push(f64::from(
                    (a.depth.as_slice()[i] - b.depth.as_slice()[i]).abs(),
                ));
                let (oa, ob) = (a.object_coords.as_slice()[i], b.object_coords.as_slice()[i]);
                let d =
                    ((oa[0] - ob[0]).powi(2) + (oa[1] - ob[1]).powi(2) + (oa[2] - ob[2]).powi(2))
                        .sqrt();
                dobj.push(f64::from(d) / mesh.diagonal());
            }
        }
        let (mdz, mobj) = (median(dz.clone()), median(dobj.clone()));
        dobj.sort_by(f64::total_cmp);
        let p95 = dobj[dobj.len() * 95 / 100];
        eprintln!(
            "{name}: mask IoU {iou:.5}, median |dz| {:.3e} m, object coords median {:.2e} / p95 {:.2e} of the diagonal ({} px)",
            mdz,
            mobj,
            p95,
            dz.len()
        );
        assert!(iou > 0.995, "{name}: IoU {iou}");
        assert!(mdz < 1e-3, "{name}: median depth difference {mdz}");
        assert!(
            mobj < 1e-3 && p95 < 1e-2,
            "{name}: object coordinates differ: median {mobj}, p95 {p95}"
        );
    }
}

#[test]
fn wgpu_handles_empty_and_clipped_views() {
    let Some(gpu) = gpu() else { return };
    let k = Intrinsics::new(500.0, 500.0, 64.0, 64.0, 128, 128).unwrap();
    let behind = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, -2.0), 0.1).unwrap();
    assert!(gpu.render(&unit_cube(), &behind, &k).unwrap().empty);
    // Camera inside the cube: both backends clip at the near plane and see the inside.
    let inside = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.0), 1.0).unwrap();
    let a = CpuRasterizer::default()
        .render(&unit_cube(), &inside, &k)
        .unwrap();
    let b = gpu.render(&unit_cube(), &inside, &k).unwrap();
    assert!(a.mask.iou(&b.mask).unwrap() > 0.995);
}
