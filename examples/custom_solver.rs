//! Your own robust solver in the coarse stage: implement `Solver` and hand
//! it to the builder. This one is a trimmed least-squares fit (refit on the
//! best 70 % of the residuals, five times); the estimator then uses it for
//! every reference view.
//!
//! ```sh
//! cargo run --release -p universal6d-examples --example custom_solver
//! ```

use std::sync::Arc;

use universal6d_pipeline::{
    Correspondence, DenseDescriptor, Estimator, RegistrationError, Solution, Solver, check_input,
    umeyama,
};

/// Least squares on the best 70 % of the residuals, refitted five times.
struct Trimmed;

impl Solver for Trimmed {
    fn name(&self) -> &str {
        "trimmed-ls"
    }

    fn solve(&self, data: &[Correspondence]) -> Result<Solution, RegistrationError> {
        check_input(data, false)?; // the contract's typed errors
        let (src, dst): (Vec<_>, Vec<_>) = data.iter().map(|c| (c.src, c.dst)).unzip();
        let mut keep: Vec<usize> = (0..data.len()).collect();
        let mut model = umeyama(&src, &dst, None)?;
        for _ in 0..5 {
            let r = |i: &usize| (dst[*i] - model.apply(&src[*i])).norm();
            keep = (0..data.len()).collect();
            keep.sort_by(|a, b| r(a).total_cmp(&r(b)));
            keep.truncate((data.len() * 7 / 10).max(3));
            keep.sort_unstable();
            let (s, d): (Vec<_>, Vec<_>) = keep.iter().map(|&i| (src[i], dst[i])).unzip();
            model = umeyama(&s, &d, None)?;
        }
        Ok(Solution::new(Some(model), keep, 0.0, 0.0))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let estimator = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .solver(Arc::new(Trimmed))
        .build()?;
    let scene = universal6d_synth::generate(7, &universal6d_synth::SceneConfig::default())?;
    for o in &scene.objects {
        let mesh = universal6d_synth::reference_instance(&o.category, 0)?;
        let reference = estimator.reference(mesh, o.category.clone())?;
        let e = estimator.estimate(&scene.frame, &o.mask, &reference)?;
        println!(
            "{:<7} with {}: rotation error {:5.1} deg, translation error {:4.1} cm",
            o.category.name(),
            estimator.solver_name(),
            e.pose.rotation_angle_deg(&o.pose),
            (e.pose.translation - o.pose.translation).norm() * 100.0
        );
    }
    Ok(())
}
