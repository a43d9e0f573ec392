//! Criterion benchmark of RANSAC + Umeyama: M = 50, 100, 500 correspondences,
//! 50 % outliers, exactly 1,000 hypotheses (early stop disabled), plus the
//! closed-form fit alone.

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use universal6d_registration::{RansacConfig, Threshold, ransac_similarity, synthetic, umeyama};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("ransac_umeyama_1000");
    for m in [50usize, 100, 500] {
        let s = synthetic::scenario(1, m, 0.5, 0.001);
        let config = {
            let mut c = RansacConfig::default();
            c.threshold = Threshold::Relative(0.01);
            c.confidence = 1.0;
            c
        };
        g.bench_with_input(
            BenchmarkId::from_parameter(m),
            &s.correspondences,
            |b, corr| b.iter(|| ransac_similarity(black_box(corr), &config).unwrap()),
        );
    }
    g.finish();
    let s = synthetic::scenario(2, 100, 0.0, 0.001);
    let src: Vec<_> = s.correspondences.iter().map(|c| c.src).collect();
    let dst: Vec<_> = s.correspondences.iter().map(|c| c.dst).collect();
    c.bench_function("umeyama_3_points", |b| {
        b.iter(|| umeyama(black_box(&src[..3]), black_box(&dst[..3]), None))
    });
    c.bench_function("umeyama_100_points", |b| {
        b.iter(|| umeyama(black_box(&src), black_box(&dst), None))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
