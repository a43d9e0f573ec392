//! 80 refinement steps with a 1,024-vertex reference (the budget:
//! under 300 ms on the 2-core machine). `cargo bench -p universal6d-refine`

#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Rotation3, Vector3};
use universal6d_core::{Intrinsics, RgbdFrame, Sim3};
use universal6d_refine::{RefineConfig, RefineTarget, Refiner};
use universal6d_render::testmesh::uv_sphere;
use universal6d_render::{CpuRasterizer, Renderer};

fn bench(c: &mut Criterion) {
    // 33 rings x 32 segments: 1,026 vertices, 2,048 triangles.
    let mut mesh = uv_sphere(0.4, 33, 32);
    for p in &mut mesh.positions {
        p.x *= 1.3;
    }
    assert!((1000..1100).contains(&mesh.positions.len()));
    let k = Intrinsics::real275();
    let gt = Sim3::new(
        Rotation3::new(Vector3::new(0.2, 0.5, 0.1)),
        Vector3::new(0.0, 0.0, 0.7),
        0.2,
    )
    .unwrap();
    let r = CpuRasterizer::default().render(&mesh, &gt, &k).unwrap();
    let frame = RgbdFrame::new(r.color, r.depth, k).unwrap();
    let target = RefineTarget::from_frame(&frame, &r.mask, 64, 500).unwrap();
    let start = Sim3::new(
        Rotation3::new(Vector3::new(0.0, 0.1, 0.05)) * gt.rotation,
        gt.translation + Vector3::new(0.01, 0.0, 0.01),
        gt.scale,
    )
    .unwrap();
    let mut config = RefineConfig::default();
    config.plateau = 0.0; // always the full 80 steps
    let refiner = Refiner::new(config).unwrap();
    let mut g = c.benchmark_group("refine");
    g.sample_size(10);
    g.bench_function("80 steps, 1026 vertices, 64x64 mask", |b| {
        b.iter(|| refiner.refine(&mesh, &start, &target, None).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
