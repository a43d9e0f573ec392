//! Peer-comparison driver (run by `compare.py` beside this file): generates
//! the correspondence sets, writes them for the peers, and times this crate's
//! RANSAC + Umeyama on exactly the same data.
//!
//! `cargo bench -p universal6d-registration --bench peers -- OUT_DIR [SEEDS]`
//!
//! Writes `OUT_DIR/m{M}_s{seed}.txt` (first line: the true sRT row-major,
//! the extent and the absolute threshold; then `sx sy sz dx dy dz` per
//! correspondence) and `OUT_DIR/universal6d.tsv` with one timing and accuracy
//! row per set.

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::time::Instant;

use universal6d_registration::{RansacConfig, Threshold, ransac_similarity, synthetic};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let out = std::path::PathBuf::from(args.first().map_or("target/peers", String::as_str));
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    std::fs::create_dir_all(&out).expect("create output dir");
    let mut tsv = std::fs::File::create(out.join("universal6d.tsv")).expect("tsv");
    writeln!(tsv, "m\tseed\tms\trot_deg\ttrans_rel\tscale_rel\tinliers").unwrap();
    for m in [50usize, 100, 500] {
        for seed in 0..seeds {
            let s = synthetic::scenario(1000 + seed, m, 0.5, 0.001);
            let threshold = 0.01 * s.extent;
            let mut f = std::fs::File::create(out.join(format!("m{m}_s{seed}.txt"))).unwrap();
            let t = s.truth.to_matrix();
            let head: Vec<String> = (0..4)
                .flat_map(|r| (0..4).map(move |c| (r, c)))
                .map(|(r, c)| format!("{:.17e}", t[(r, c)]))
                .collect();
            writeln!(f, "{} {:.17e} {:.17e}", head.join(" "), s.extent, threshold).unwrap();
            for c in &s.correspondences {
                writeln!(
                    f,
                    "{:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
                    c.src.x, c.src.y, c.src.z, c.dst.x, c.dst.y, c.dst.z
                )
                .unwrap();
            }
            let config = {
                let mut c = RansacConfig::default();
                c.threshold = Threshold::Absolute(threshold);
                c.confidence = 1.0; // exactly max_iters hypotheses, like the peers
                c.seed = seed;
                c
            };
            // Median of 15 timed runs.
            let mut times = Vec::new();
            let mut result = None;
            for _ in 0..15 {
                let t0 = Instant::now();
                let r = ransac_similarity(&s.correspondences, &config).unwrap();
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                result = Some(r);
            }
            times.sort_by(f64::total_cmp);
            let r = result.unwrap();
            let (rot, tr, sc) = match r.model {
                Some(e) => (
                    e.rotation_angle_deg(&s.truth),
                    (e.translation - s.truth.translation).norm() / s.extent,
                    (e.scale / s.truth.scale - 1.0).abs(),
                ),
                None => (f64::NAN, f64::NAN, f64::NAN),
            };
            writeln!(
                tsv,
                "{m}\t{seed}\t{:.4}\t{rot:.5}\t{tr:.6}\t{sc:.6}\t{}",
                times[7],
                r.inliers.len()
            )
            .unwrap();
        }
    }
    println!("wrote {}", out.display());
}
