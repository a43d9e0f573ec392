//! The outlier sweep of the solvers behind `Solver`: RANSAC + Umeyama, GNC-TLS
//! standalone and GNC-TLS warm-started from RANSAC, on the same seeded
//! correspondence sets (200 correspondences, noise 0.2 % of the extent,
//! uniform outliers in the target box) at 50, 80, 90 and 95 % outliers.
//!
//! `cargo bench -p universal6d-registration --bench solvers [-- SEEDS]`
//!
//! Prints one row per (outlier ratio, solver): success rate (rotation error
//! under 2° and translation error under 2 % of the extent), median rotation
//! and translation errors, and the median time per solve.

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Instant;

use universal6d_registration::synthetic::scenario;
use universal6d_registration::{Gnc, RansacConfig, RansacUmeyama, Solver, Threshold};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() {
    let seeds: u64 = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .find_map(|a| a.parse().ok())
        .unwrap_or(100);
    // The same threshold for every solver: 1 % of the target's extent.
    let mut ransac = RansacConfig::default();
    ransac.threshold = Threshold::Relative(0.01);
    let mut gnc = Gnc::default();
    gnc.threshold = ransac.threshold;
    let mut warm = Gnc::warm_started(Arc::new(RansacUmeyama::new(ransac)));
    warm.threshold = ransac.threshold;
    let solvers: Vec<(&str, Box<dyn Solver>)> = vec![
        ("RANSAC + Umeyama", Box::new(RansacUmeyama::new(ransac))),
        ("GNC-TLS", Box::new(gnc)),
        ("GNC-TLS from RANSAC", Box::new(warm)),
    ];
    println!("{seeds} sets of 200 correspondences per outlier ratio\n");
    println!(
        "| outliers | solver | success % | median rot ° | median trans % extent | median µs |"
    );
    println!("|---|---|---|---|---|---|");
    for ratio in [0.5, 0.8, 0.9, 0.95] {
        for (name, solver) in &solvers {
            let (mut rot, mut trans, mut time) = (Vec::new(), Vec::new(), Vec::new());
            let mut ok = 0;
            for seed in 0..seeds {
                let s = scenario(5000 + seed, 200, ratio, 0.002);
                let t = Instant::now();
                let r = solver.solve(&s.correspondences);
                time.push(t.elapsed().as_secs_f64() * 1e6);
                let (re, te) = match r.ok().and_then(|r| r.model) {
                    Some(m) => (
                        m.rotation_angle_deg(&s.truth),
                        (m.translation - s.truth.translation).norm() / s.extent * 100.0,
                    ),
                    None => (180.0, 100.0),
                };
                if re < 2.0 && te < 2.0 {
                    ok += 1;
                }
                rot.push(re);
                trans.push(te);
            }
            println!(
                "| {:.0} % | {name} | {:.0} | {:.2} | {:.2} | {:.0} |",
                ratio * 100.0,
                100.0 * f64::from(ok) / seeds as f64,
                median(&mut rot),
                median(&mut trans),
                median(&mut time)
            );
        }
    }
}
