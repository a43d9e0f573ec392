//! The objects of one frame estimated one after another against in
//! parallel (`Estimator::estimate_many`, rayon; `OnnxVit` runs one forward
//! at a time behind its mutex, with ONNX Runtime's own threads inside), on
//! the dev frame's 5 objects with DINOv2 and the full method: ms per frame
//! and in units of one 224-px forward timed in the same run, and whether
//! both give the same poses.
//!
//! `cargo run --release -p universal6d-tests --features onnx --bin parallel_objects`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement binary

use std::time::Instant;

use universal6d_core::io::load_mesh;
use universal6d_eval::NocsDataset;
use universal6d_pipeline::{EstimatorBuilder, ReferenceModel};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = universal6d_tests::data_root();
    let ds = NocsDataset::open(&root.join("nocs"), "real_train").expect("the sample data");
    let f = ds.frame(0).unwrap();
    let est = EstimatorBuilder::dinov2().unwrap().build().unwrap();
    let refs: Vec<ReferenceModel> = f
        .objects
        .iter()
        .map(|o| {
            let c = &o.gt.category;
            let mesh = load_mesh(root.join(format!("reference/wild6d/{}.obj", c.name()))).unwrap();
            est.reference(mesh, c.clone()).unwrap()
        })
        .collect();
    let objects: Vec<_> = f.objects.iter().map(|o| &o.mask).zip(&refs).collect();
    let unit = est.forward_unit(5).unwrap();
    let (mut seq, mut par) = (Vec::new(), Vec::new());
    let mut same = true;
    for _ in 0..3 {
        let t = Instant::now();
        let a: Vec<_> = objects
            .iter()
            .map(|(m, r)| est.estimate(&f.frame, m, r).unwrap().pose)
            .collect();
        seq.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let b: Vec<_> = est
            .estimate_many(&f.frame, &objects)
            .into_iter()
            .map(|e| e.unwrap().pose)
            .collect();
        par.push(t.elapsed().as_secs_f64() * 1e3);
        same &= a == b;
    }
    let (s, p) = (median(seq), median(par));
    println!(
        "{} objects, {} threads: sequential {s:.0} ms ({:.2} units), estimate_many {p:.0} ms ({:.2} units), speed-up {:.2}x, identical poses: {same} (medians of 3; unit {:.1} ms)",
        objects.len(),
        rayon::current_num_threads(),
        unit.units(s),
        unit.units(p),
        s / p,
        unit.ms
    );
}
