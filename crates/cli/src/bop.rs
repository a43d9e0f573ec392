//! `universal6d eval bop` and `universal6d synth bop`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use universal6d_bop::metrics::{PoseErrors, Recalls};
use universal6d_bop::{
    BopDataset, Guess, MethodResult, Query, check_results_csv, evaluate, results_csv,
    write_synthetic,
};
use universal6d_core::Sim3;
use universal6d_eval::baseline_of_size;
use universal6d_pipeline::{ForwardUnit, ReferenceModel, UNIT_INPUT_PX};
use universal6d_synth::SceneConfig;

use crate::report::{Progress, peak_rss_mb};
use crate::rows::{Coarse, backend, estimator, refinement};
use crate::{CliError, MethodArgs};

/// References kept at once: a synthetic BOP dataset has a model per object,
/// so an unbounded cache would hold every model's views.
const REFERENCE_CACHE: usize = 16;

/// One method's rows of the table: all, then per category.
fn rows(
    label: &str,
    r: &MethodResult,
    categories: &[String],
    unit: Option<&ForwardUnit>,
    s: &mut String,
) {
    let mut per: BTreeMap<&str, Vec<Option<PoseErrors>>> = BTreeMap::new();
    for (e, c) in r.errors.iter().zip(categories) {
        per.entry(c.as_str()).or_default().push(e.clone());
    }
    let cell = |r: &Recalls| {
        format!(
            "{} | {:.1} | {:.1} | {:.1} | {:.1}",
            r.n,
            100.0 * r.ar(),
            100.0 * r.vsd,
            100.0 * r.mssd,
            100.0 * r.mspd
        )
    };
    let ms = r.ms.iter().sum::<f64>() / r.ms.len().max(1) as f64;
    let time = match unit {
        Some(u) => format!(" {ms:.0} | {:.2} |", u.units(ms)),
        None => " | |".into(),
    };
    *s += &format!("| {label} | {} |{time}\n", cell(&Recalls::new(&r.errors)));
    if per.len() > 1 {
        for (c, e) in per {
            *s += &format!("| {label}, {c} | {} | | |\n", cell(&Recalls::new(&e)));
        }
    }
}

/// The trivial baseline with the model's own box, as a rigid pose of the
/// model (`None` where it cannot guess).
fn baseline(q: &Query<'_>) -> Option<Guess> {
    let b = q.model.aabb()?;
    let p = baseline_of_size(&q.image.frame, q.mask, q.category, b.max - b.min)
        .ok()?
        .pose;
    Some(Guess {
        pose: Sim3::rigid(p.rotation, p.translation - p.rotation * b.center().coords),
        score: 0.0,
        ms: 0.0,
    })
}

/// `universal6d eval bop`.
pub fn eval_bop(
    root: &Path,
    split: &str,
    targets: Option<&Path>,
    output: &Path,
    m: &MethodArgs,
) -> Result<(), CliError> {
    crate::records::check_writable(output)?;
    let ds = BopDataset::open(root, split)?;
    let targets = ds.targets(targets)?;
    let mut m = m.clone();
    if !m.known_scale {
        eprintln!("note: BOP gives each object's own model: --known-scale is implied");
        m.known_scale = true;
    }
    let (ex, label) = backend(&m)?;
    let est = estimator(&ex, &m, Coarse::of(&m), refinement(&m)?)?;
    let mut units = vec![est.forward_unit(5)?];
    let mut cache: BTreeMap<u32, ReferenceModel> = BTreeMap::new();
    let (mut failed, mut builds, mut onboarding_ms) = (0usize, 0usize, 0.0);
    let mut ours = |q: &Query<'_>| -> Result<Option<Guess>, CliError> {
        let obj = q.gt.obj_id;
        if !cache.contains_key(&obj) {
            if cache.len() >= REFERENCE_CACHE {
                cache.clear();
            }
            let start = Instant::now();
            let reference = est.reference(ds.model(obj)?, q.category.clone())?;
            onboarding_ms += start.elapsed().as_secs_f64() * 1e3;
            builds += 1;
            for w in &reference.warnings {
                eprintln!("\nwarning: object {obj}: {w}");
            }
            cache.insert(obj, reference);
        }
        let reference = cache
            .get(&obj)
            .ok_or_else(|| CliError("reference cache".into()))?;
        match est.estimate(&q.image.frame, q.mask, reference) {
            // The scale is the mesh's own (1 up to rounding): set to 1.
            Ok(e) => {
                let p = reference.mesh_pose(&e.pose);
                Ok(Some(Guess {
                    pose: Sim3::rigid(p.rotation, p.translation),
                    score: f64::from(e.confidence),
                    ms: e.timings.total_ms,
                }))
            }
            Err(err) => {
                eprintln!(
                    "\nwarning: scene {} image {} object {obj}: {err}",
                    q.image.scene_id, q.image.im_id
                );
                failed += 1;
                Ok(None)
            }
        }
    };
    let mut base = |q: &Query<'_>| -> Result<Option<Guess>, CliError> { Ok(baseline(q)) };
    let mut progress: Option<Progress> = None;
    let run = evaluate(
        &ds,
        &targets,
        &mut [&mut base, &mut ours],
        &mut |done, n| {
            progress
                .get_or_insert_with(|| Progress::new(n))
                .tick(done, "images");
        },
    )?;
    units.push(est.forward_unit(5)?);
    let unit = ForwardUnit::mean(&units).ok_or_else(|| CliError("no forward was timed".into()))?;
    let [b, o] = &run.methods[..] else {
        return Err(CliError("two methods were run".into()));
    };
    let csv = results_csv(&o.rows);
    std::fs::write(output, &csv)
        .map_err(|e| CliError(format!("{}: cannot write: {e}", output.display())))?;
    let checked = check_results_csv(&csv).map_err(|e| {
        CliError(format!(
            "{}: the results file fails the BOP format check: {e}",
            output.display()
        ))
    })?;
    eprintln!();
    println!(
        "BOP {} {split}: {} targets, {} instances evaluated ({} under {:.0} % visible not counted), {failed} failed, masks: ground-truth mask_visib\n",
        root.display(),
        targets.len(),
        run.categories.len(),
        run.skipped,
        100.0 * universal6d_bop::MIN_VISIB_FRACT
    );
    let mut s = "| method | n | AR | AR_VSD | AR_MSSD | AR_MSPD | ms/object | units/object |\n|---|---|---|---|---|---|---|---|\n".to_string();
    rows(
        "trivial baseline (model box)",
        b,
        &run.categories,
        None,
        &mut s,
    );
    rows(
        &format!("{label}, known scale{}", refine_label(&m)),
        o,
        &run.categories,
        Some(&unit),
        &mut s,
    );
    print!("{s}");
    println!(
        "\n(BOP19: VSD with δ = {:.0} mm and τ, θ ∈ 0.05..0.5; MSSD at 0.05..0.5 of the diameter; MSPD at 5..50 px × width/640; AR = mean of the three; each instance scored against its own estimate)",
        universal6d_bop::metrics::VSD_DELTA * 1e3
    );
    println!(
        "onboarding (building the references' views): {:.0} ms per model, not in the per-image times",
        onboarding_ms / builds.max(1) as f64
    );
    println!(
        "time unit: one forward of {} at {UNIT_INPUT_PX} px, {:.1} ms in this run",
        unit.backend, unit.ms
    );
    println!(
        "wrote {} ({checked} estimates; passes the BOP results format check)",
        output.display()
    );
    if let Some(mb) = peak_rss_mb() {
        println!("peak resident memory: {mb:.0} MB");
    }
    Ok(())
}

fn refine_label(m: &MethodArgs) -> String {
    match refinement(m) {
        Ok(Some(r)) if r.refiner.name() == "icp" => " + ICP (rigid)".into(),
        Ok(Some(r)) => format!(" + {}", r.refiner.name()),
        _ => String::new(),
    }
}

/// `universal6d synth bop`.
pub fn synth_bop(seed: u64, scenes: u64, split: &str, output: &Path) -> Result<(), CliError> {
    if scenes == 0 {
        return Err(CliError("--scenes must be at least 1".into()));
    }
    let end = seed
        .checked_add(scenes)
        .ok_or_else(|| CliError(format!("--seed {seed} with --scenes {scenes} overflows")))?;
    let w = write_synthetic(output, split, seed..end, &SceneConfig::default())?;
    println!(
        "wrote {} in BOP layout: {} scenes (one image each) in {split}/, {} models in models/, {} targets in test_targets_bop19.json",
        output.display(),
        w.scenes,
        w.objects,
        w.targets
    );
    Ok(())
}
