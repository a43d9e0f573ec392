//! `universal6d eval bop` and `universal6d synth bop`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use nalgebra::Point3;
use universal6d_bop::metrics::{PoseErrors, Recalls, model_points, symmetries};
use universal6d_bop::{
    BopDataset, ResultRow, check_results_csv, object_categories, results_csv, write_synthetic,
};
use universal6d_core::{Category, Mesh, Sim3};
use universal6d_eval::baseline_of_size;
use universal6d_pipeline::{ForwardUnit, ReferenceModel, UNIT_INPUT_PX};
use universal6d_synth::SceneConfig;

use crate::report::{Progress, peak_rss_mb};
use crate::rows::{Coarse, backend, estimator, refinement};
use crate::{CliError, MethodArgs};

/// References kept at once: a synthetic BOP dataset has a model per object,
/// so an unbounded cache would hold every model's views.
const REFERENCE_CACHE: usize = 16;

/// One model, ready for estimating and scoring.
struct Model {
    reference: ReferenceModel,
    /// The model the metrics use (metres; `models_eval` when the dataset
    /// has it): VSD renders it, MSSD/MSPD use its vertices.
    mesh: Mesh,
    pts: Vec<Point3<f64>>,
    syms: Vec<Sim3>,
    diameter: f64,
}

/// What one method (the baseline or the estimator) produced.
#[derive(Default)]
struct Tally {
    errors: Vec<Option<PoseErrors>>,
    categories: Vec<String>,
    total_ms: Vec<f64>,
}

impl Tally {
    fn rows(&self, label: &str, unit: Option<&ForwardUnit>, s: &mut String) {
        let mut per: BTreeMap<&str, Vec<Option<PoseErrors>>> = BTreeMap::new();
        for (e, c) in self.errors.iter().zip(&self.categories) {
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
        let n = self.total_ms.len().max(1) as f64;
        let ms = self.total_ms.iter().sum::<f64>() / n;
        let time = match unit {
            Some(u) => format!(" {ms:.0} | {:.2} |", u.units(ms)),
            None => " | |".into(),
        };
        *s += &format!(
            "| {label} | {} |{time}\n",
            cell(&Recalls::new(&self.errors))
        );
        if per.len() > 1 {
            for (c, e) in per {
                *s += &format!("| {label}, {c} | {} | | |\n", cell(&Recalls::new(&e)));
            }
        }
    }
}

/// The rigid pose of the mesh as given from a pose of its normalised
/// frame whose scale is the mesh's diagonal (known scale): the scale is 1
/// up to rounding, and is set to 1.
fn rigid(p: &Sim3) -> Sim3 {
    Sim3::rigid(p.rotation, p.translation)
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
    let categories = object_categories(root)?;
    let mut m = m.clone();
    if !m.known_scale {
        eprintln!("note: BOP gives each object's own model: --known-scale is implied");
        m.known_scale = true;
    }
    let (ex, label) = backend(&m)?;
    let est = estimator(&ex, &m, Coarse::of(&m), refinement(&m)?)?;
    let mut units = vec![est.forward_unit(5)?];
    let mut images: BTreeMap<(u32, u32), Vec<_>> = BTreeMap::new();
    for t in &targets {
        images.entry((t.scene_id, t.im_id)).or_default().push(*t);
    }
    let (mut base, mut ours) = (Tally::default(), Tally::default());
    let mut rows = Vec::new();
    let mut cache: BTreeMap<u32, Model> = BTreeMap::new();
    let (mut skipped, mut failed, mut builds, mut onboarding_ms) = (0usize, 0usize, 0usize, 0.0);
    let progress = Progress::new(images.len());
    for (done, ((scene_id, im_id), ts)) in images.iter().enumerate() {
        let im = ds.image(*scene_id, *im_id)?;
        let k = *im.frame.intrinsics();
        let mut image_rows = Vec::new();
        let mut image_ms = 0.0;
        for t in ts {
            let instances: Vec<_> = im
                .gts
                .iter()
                .filter(|g| g.obj_id == t.obj_id)
                .take(t.inst_count as usize)
                .collect();
            for g in instances {
                if g.visib_fract < universal6d_bop::MIN_VISIB_FRACT {
                    skipped += 1;
                    continue;
                }
                let category = categories
                    .get(&t.obj_id)
                    .cloned()
                    .unwrap_or_else(|| Category::Other(format!("obj_{:06}", t.obj_id)));
                if !cache.contains_key(&t.obj_id) {
                    if cache.len() >= REFERENCE_CACHE {
                        cache.clear();
                    }
                    let info = ds.models().get(&t.obj_id).ok_or_else(|| {
                        CliError(format!(
                            "object {} is not in models/models_info.json",
                            t.obj_id
                        ))
                    })?;
                    let start = Instant::now();
                    let reference = est.reference(ds.model(t.obj_id)?, category.clone())?;
                    onboarding_ms += start.elapsed().as_secs_f64() * 1e3;
                    builds += 1;
                    for w in &reference.warnings {
                        eprintln!("\nwarning: object {}: {w}", t.obj_id);
                    }
                    let mesh = ds.eval_model(t.obj_id)?;
                    cache.insert(
                        t.obj_id,
                        Model {
                            reference,
                            pts: model_points(&mesh),
                            syms: symmetries(info),
                            diameter: info.diameter,
                            mesh,
                        },
                    );
                }
                let model = cache
                    .get(&t.obj_id)
                    .ok_or_else(|| CliError("reference cache".into()))?;
                let mask = im.mask_visib(g.gt_index)?;
                let score = |p: &Sim3| {
                    PoseErrors::new(
                        p,
                        &g.pose,
                        &model.mesh,
                        &model.pts,
                        &model.syms,
                        model.diameter,
                        im.frame.depth(),
                        &k,
                    )
                };
                // The baseline with the model's own box, in the model's frame.
                let guess = model.mesh.aabb().map(|b| (b.max - b.min, b.center()));
                let b = guess.and_then(|(size, centre)| {
                    let p = baseline_of_size(&im.frame, &mask, &category, size)
                        .ok()?
                        .pose;
                    Some(Sim3::rigid(
                        p.rotation,
                        p.translation - p.rotation * centre.coords,
                    ))
                });
                base.errors.push(b.as_ref().map(score).transpose()?);
                base.categories.push(category.name().to_string());
                ours.categories.push(category.name().to_string());
                match est.estimate(&im.frame, &mask, &model.reference) {
                    Ok(e) => {
                        let pose = rigid(&model.reference.mesh_pose(&e.pose));
                        ours.errors.push(Some(score(&pose)?));
                        ours.total_ms.push(e.timings.total_ms);
                        image_ms += e.timings.total_ms;
                        image_rows.push(ResultRow {
                            scene_id: *scene_id,
                            im_id: *im_id,
                            obj_id: t.obj_id,
                            score: f64::from(e.confidence),
                            pose,
                            time_s: 0.0,
                        });
                    }
                    Err(err) => {
                        eprintln!(
                            "\nwarning: scene {scene_id} image {im_id} object {}: {err}",
                            t.obj_id
                        );
                        failed += 1;
                        ours.errors.push(None);
                    }
                }
            }
        }
        for r in &mut image_rows {
            r.time_s = image_ms / 1e3;
        }
        rows.extend(image_rows);
        progress.tick(done + 1, &format!("scene {scene_id} image {im_id}"));
    }
    units.push(est.forward_unit(5)?);
    let unit = ForwardUnit::mean(&units).ok_or_else(|| CliError("no forward was timed".into()))?;
    let csv = results_csv(&rows);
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
        "BOP {} {split}: {} targets, {} instances evaluated ({skipped} under {:.0} % visible not counted), {failed} failed, masks: ground-truth mask_visib\n",
        root.display(),
        targets.len(),
        base.errors.len(),
        100.0 * universal6d_bop::MIN_VISIB_FRACT
    );
    let mut s = "| method | n | AR | AR_VSD | AR_MSSD | AR_MSPD | ms/object | units/object |\n|---|---|---|---|---|---|---|---|\n".to_string();
    base.rows("trivial baseline (model box)", None, &mut s);
    ours.rows(
        &format!("{label}, known scale{}", refine_label(&m)),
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
