//! Criterion benchmarks of the CPU rasterizer (640x480, 20k triangles) and
//! the soft silhouette (128x128 crop, a 1.4k-triangle mesh; and the
//! refinement's 64x64 crop of a 400-triangle proxy).

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Rotation3, Vector3};
use std::hint::black_box;
use universal6d_core::{Intrinsics, Mesh, Sim3};
use universal6d_render::testmesh::uv_sphere;
use universal6d_render::{CpuRasterizer, Renderer, SoftSilhouette, SoftSilhouetteParams};

/// The mesh's vertices posed by `pose` and projected by `k`, in pixels.
fn projected(mesh: &Mesh, pose: &Sim3, k: &Intrinsics) -> Vec<[f64; 2]> {
    mesh.positions
        .iter()
        .map(|p| {
            let (u, v) = k
                .project(&pose.apply(&Point3::from(p.coords.cast::<f64>())))
                .unwrap();
            [u, v]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mesh = uv_sphere(0.5, 101, 100);
    assert_eq!(mesh.triangle_count(), 20_000);
    let k = Intrinsics::real275();
    // Diameter 0.3 m at 0.7 m: about 250 px across, 40 % of the image height.
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.3, 0.5, 0.1)),
        Vector3::new(0.02, -0.01, 0.7),
        0.3,
    )
    .unwrap();
    let r = CpuRasterizer::default();
    c.bench_function("cpu_rasterize_640x480_20k_tris", |b| {
        b.iter(|| r.rasterize(black_box(&mesh), &pose, &k).unwrap())
    });
    c.bench_function("cpu_render_640x480_20k_tris", |b| {
        b.iter(|| r.render(black_box(&mesh), &pose, &k).unwrap())
    });
    #[cfg(feature = "wgpu")]
    match universal6d_render::WgpuRenderer::new() {
        Ok(gpu) => {
            println!("wgpu adapter: {}", gpu.adapter_name());
            c.bench_function("wgpu_render_640x480_20k_tris", |b| {
                b.iter(|| gpu.render(black_box(&mesh), &pose, &k).unwrap())
            });
        }
        Err(e) => println!("wgpu benchmark skipped: {e}"),
    }
    let mut out = r.render(&mesh, &pose, &k).unwrap();
    c.bench_function("cpu_render_into_640x480_20k_tris", |b| {
        b.iter(|| {
            r.render_into(black_box(&mesh), &pose, &k, &mut out)
                .unwrap()
        })
    });

    let small = uv_sphere(0.5, 25, 30); // 1,440 triangles, like a Wild6D template
    let kc = Intrinsics::new(320.0, 320.0, 64.0, 64.0, 128, 128).unwrap();
    let pc = Sim3::new(
        Rotation3::new(Vector3::new(0.3, 0.5, 0.1)),
        Vector3::new(0.0, 0.0, 1.0),
        0.3,
    )
    .unwrap();
    let verts = projected(&small, &pc, &kc);
    let params = SoftSilhouetteParams::default();
    c.bench_function("soft_silhouette_128x128_1440_tris", |b| {
        b.iter(|| {
            SoftSilhouette::new(black_box(&verts), &small.triangles, 128, 128, params).unwrap()
        })
    });
    // The refinement's setting: a 400-triangle proxy filling a 64 x 64
    // mask crop, sigma 1, the 8 nearest, epsilon 1e-4.
    let proxy = uv_sphere(0.5, 11, 20);
    let kp = Intrinsics::new(160.0, 160.0, 32.0, 32.0, 64, 64).unwrap();
    let pverts = projected(&proxy, &pc, &kp);
    let refine_params = SoftSilhouetteParams::new(1.0, 8, 1e-4);
    c.bench_function("soft_silhouette_64x64_400_tris", |b| {
        b.iter(|| {
            SoftSilhouette::new(black_box(&pverts), &proxy.triangles, 64, 64, refine_params)
                .unwrap()
        })
    });
    let s = SoftSilhouette::new(&verts, &small.triangles, 128, 128, params).unwrap();
    let g = vec![1.0; 128 * 128];
    c.bench_function("soft_silhouette_backward_128x128", |b| {
        b.iter(|| s.backward(&verts, &small.triangles, black_box(&g)).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
