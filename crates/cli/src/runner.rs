//! The commands: estimate, eval nocs, bench synthetic, demo.

use std::path::{Path, PathBuf};
use std::time::Instant;

use universal6d_core::io::{load_depth, load_instance_ids, load_rgb, save_rgb};
use universal6d_core::{Category, Intrinsics, Mask, Mesh, RgbdFrame};
use universal6d_eval::records::{
    ColdStartRecord, FailedRecord, GtRecord, PoseRecord, ReferenceRecord, RunRecord,
};
use universal6d_eval::{
    AccuracyTable, IouMode, NocsDataset, ObjectPose, ObjectResult, Perturbation, Shard,
    parse_perturbations, trivial_baseline,
};
use universal6d_pipeline::{ForwardUnit, PoseEstimate, UNIT_INPUT_PX};
use universal6d_synth::{SceneConfig, generate, reference_instance};

use crate::records::{check_writable, estimate_record, file_stem, write_json};
use crate::{CliError, MethodArgs, RefinerChoice, TableArgs, overlay};

use crate::report::{
    Progress, merged_summary, peak_rss_mb, per_object_lines, perturbation_summary, summary,
};
use crate::rows::{Coarse, Loader, Row, backend, estimator, load_reference, refinement, rows};

/// Inputs of `universal6d estimate`.
pub struct EstimateInputs {
    /// Colour image.
    pub color: PathBuf,
    /// Depth image.
    pub depth: PathBuf,
    /// Metres per depth unit.
    pub depth_scale: f64,
    /// Mask image.
    pub mask: PathBuf,
    /// Instance ids, one object each (empty: the mask's one object).
    pub mask_ids: Vec<u8>,
    /// `fx,fy,cx,cy`.
    pub intrinsics: String,
    /// Reference meshes: one for every object, or one per instance id.
    pub references: Vec<PathBuf>,
    /// Category names: none (`other`), one for every object, or one per
    /// instance id.
    pub categories: Vec<String>,
    /// Output JSON (one object) or folder (several).
    pub output: PathBuf,
}

/// One object of an `estimate` call.
struct Job {
    id: Option<u8>,
    mask: Mask,
    reference: PathBuf,
    category: Category,
    output: PathBuf,
}

/// The `i`-th of `n` values given once for all or once per object.
fn per_object<'v, T>(
    values: &'v [T],
    i: usize,
    n: usize,
    flag: &str,
) -> Result<Option<&'v T>, CliError> {
    match values.len() {
        0 => Ok(None),
        1 => Ok(values.first()),
        m if m == n => Ok(values.get(i)),
        m => Err(CliError(format!(
            "{flag} is given {m} times for {n} --mask-id values: give it once for all objects or once per --mask-id, in the same order"
        ))),
    }
}

/// The objects of an `estimate` call, each checked (mask, depth under it,
/// output path) before any estimate runs.
fn jobs(a: &EstimateInputs, frame: &RgbdFrame, max_depth_m: f64) -> Result<Vec<Job>, CliError> {
    let ids = load_instance_ids(&a.mask)?;
    let wanted: Vec<Option<u8>> = if a.mask_ids.is_empty() {
        vec![None]
    } else {
        a.mask_ids.iter().copied().map(Some).collect()
    };
    let n = wanted.len();
    if n > 1 {
        if a.output.is_file() {
            return Err(CliError(format!(
                "{}: is a file; with several --mask-id values --output is a folder (one <mask-id>.json per object)",
                a.output.display()
            )));
        }
        std::fs::create_dir_all(&a.output)
            .map_err(|e| CliError(format!("{}: cannot create folder: {e}", a.output.display())))?;
    }
    let mut out = Vec::with_capacity(n);
    for (i, id) in wanted.iter().enumerate() {
        if wanted[..i].contains(id) {
            return Err(CliError(format!(
                "--mask-id {} is given twice",
                id.map_or(0, u32::from)
            )));
        }
        let mask = ids.object_mask(*id, &a.mask)?;
        let under = frame.masked_depths(&mask)?;
        if !under.iter().any(|d| f64::from(*d) <= max_depth_m) {
            let beyond = if under.is_empty() {
                String::new()
            } else {
                format!(
                    " ({} pixels are beyond --max-depth-m {max_depth_m} m, e.g. a sensor's invalid marker)",
                    under.len()
                )
            };
            let which = id.map_or(String::new(), |id| format!(" {id}"));
            return Err(CliError(format!(
                "{}: no pixel under the mask{which} has valid depth{beyond}; check the depth image and --depth-scale",
                a.depth.display()
            )));
        }
        let reference = per_object(&a.references, i, n, "--reference")?
            .ok_or_else(|| CliError("--reference is required".into()))?
            .clone();
        let category = per_object(&a.categories, i, n, "--category")?
            .map_or(Category::Other("other".into()), |c| {
                c.parse().unwrap_or(Category::Other(c.clone()))
            });
        let output = match id {
            Some(id) if n > 1 => a.output.join(format!("{id}.json")),
            _ => a.output.clone(),
        };
        if n > 1 {
            // A single output was checked before the frame was read.
            check_writable(&output)?;
        }
        out.push(Job {
            id: *id,
            mask,
            reference,
            category,
            output,
        });
    }
    Ok(out)
}

pub(crate) fn parse_intrinsics(s: &str, w: u32, h: u32) -> Result<Intrinsics, CliError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| CliError(format!("--intrinsics {s:?}: {e}; expected fx,fy,cx,cy")))?;
    let [fx, fy, cx, cy] = v[..] else {
        return Err(CliError(format!(
            "--intrinsics {s:?}: expected four numbers fx,fy,cx,cy"
        )));
    };
    Ok(Intrinsics::from_pixel_center_integer(fx, fy, cx, cy, w, h)?)
}

/// `universal6d estimate`: every object of the frame in one process (in
/// parallel, `Estimator::estimate_many`: 1.28x on the dev frame's 5
/// objects with 2 threads, the same poses). Every
/// input is checked before the estimates, which take seconds: the output
/// paths, the masks and the depth under them. The model is loaded once and
/// each distinct reference built once; those cold-start costs are written
/// to the first object that paid them (`cold_start_ms`).
pub fn estimate(a: &EstimateInputs, m: &MethodArgs) -> Result<(), CliError> {
    let start = Instant::now();
    let step = |what: &str| eprintln!("[{:>5.1} s] {what}", start.elapsed().as_secs_f64());
    if !(a.depth_scale.is_finite() && a.depth_scale > 0.0) {
        return Err(CliError(format!(
            "--depth-scale {}: must be a positive number of metres per depth unit (0.001 for millimetres)",
            a.depth_scale
        )));
    }
    if a.mask_ids.len() <= 1 {
        check_writable(&a.output)?;
    }
    let color = load_rgb(&a.color)?;
    let depth = load_depth(&a.depth, a.depth_scale as f32)?;
    let (w, h) = color.size();
    let k = parse_intrinsics(&a.intrinsics, w, h)?;
    let frame = RgbdFrame::new(color, depth, k)?;
    let jobs = jobs(a, &frame, m.max_depth_m)?;
    let t = Instant::now();
    let (ex, label) = backend(m)?;
    let est = estimator(&ex, m, Coarse::of(m), refinement(m)?)?;
    let mut model_load_ms = Some(ms_since(t));
    step(&format!("features: {label}"));
    let mut references: Vec<(PathBuf, String, universal6d_pipeline::ReferenceModel)> = Vec::new();
    // Each job's reference (index into `references`) and the build time it
    // paid (the first job of each distinct reference).
    let mut built: Vec<(usize, Option<f64>)> = Vec::with_capacity(jobs.len());
    for job in &jobs {
        let key = (job.reference.clone(), job.category.name().to_string());
        if let Some(r) = references
            .iter()
            .position(|(p, c, _)| (p, c) == (&key.0, &key.1))
        {
            built.push((r, None));
            continue;
        }
        let mesh = load_reference(&job.reference)?;
        step(&format!(
            "reference {}: {} vertices, {} triangles; rendering and extracting its views",
            job.reference.display(),
            mesh.positions.len(),
            mesh.triangles.len()
        ));
        let t = Instant::now();
        let model = est
            .reference(mesh, job.category.clone())
            .map_err(|e| CliError(format!("{}: {e}", job.reference.display())))?;
        built.push((references.len(), Some(ms_since(t))));
        if let Some(n) = model.simplified_from {
            step(&format!(
                "reference simplified from {n} to {} triangles (the budget; --max-reference-triangles)",
                model.mesh.triangles.len()
            ));
        }
        references.push((key.0, key.1, model));
    }
    let pixels: usize = jobs.iter().map(|j| j.mask.count()).sum();
    step(&format!(
        "estimating ({}{pixels} mask pixels; coarse stage{})",
        if jobs.len() == 1 {
            String::new()
        } else {
            format!("{} objects in parallel, ", jobs.len())
        },
        if m.no_refine || m.refiner() == RefinerChoice::None {
            ""
        } else {
            ", then refinement"
        }
    ));
    let objects: Vec<_> = jobs
        .iter()
        .zip(&built)
        .map(|(job, (r, _))| (&job.mask, &references[*r].2))
        .collect();
    let results = est.estimate_many(&frame, &objects);
    for ((job, (r, reference_ms)), e) in jobs.iter().zip(&built).zip(results) {
        let which = match job.id {
            Some(id) if jobs.len() > 1 => format!("object {id}: "),
            _ => String::new(),
        };
        let e = e.map_err(|e| CliError(format!("{which}{e}")))?;
        for w in &e.warnings {
            eprintln!("warning: {which}{w}");
        }
        let reference = &references[*r].2;
        let id = job.id.map_or(String::new(), |id| id.to_string());
        let mut record = estimate_record(&id, job.category.name(), &e);
        record.cold_start_ms = Some(ColdStartRecord {
            model_load: model_load_ms.take().unwrap_or(0.0),
            reference: reference_ms.unwrap_or(0.0),
        });
        record.reference = Some(ReferenceRecord {
            triangles: reference.mesh.triangles.len(),
            simplified_from: reference.simplified_from,
        });
        if m.known_scale {
            record.mesh_pose = Some(PoseRecord::new(&reference.mesh_pose(&e.pose)));
        }
        write_json(&job.output, &record)?;
        step(&format!(
            "wrote {} (scale {:.3} m, confidence {:.3}, estimate {:.0} ms)",
            job.output.display(),
            e.pose.scale,
            e.confidence,
            e.timings.total_ms
        ));
    }
    Ok(())
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn reference_dir_loader(dir: &Path) -> impl Fn(&Category, &str) -> Result<Mesh, CliError> + '_ {
    move |c: &Category, _: &str| {
        let p = dir.join(format!("{}.obj", c.name()));
        if !p.is_file() {
            return Err(CliError(format!(
                "{}: no reference mesh for category {c} (the folder needs <category>.obj)",
                p.display()
            )));
        }
        load_reference(&p)
    }
}

/// What a table-printing command accumulates over its objects.
pub(crate) struct Evaluation<'a> {
    pub(crate) rows: Vec<Row>,
    pub(crate) main_row: usize,
    pub(crate) perturbations: Vec<Perturbation>,
    /// Per perturbation: the baseline's results and the ground truth.
    pub(crate) baseline: Vec<Vec<ObjectResult>>,
    pub(crate) gts: Vec<Vec<GtRecord>>,
    pub(crate) table: &'a TableArgs,
    /// The objects this process evaluates (every object's ground truth and
    /// baseline are still written to `gt.json`).
    shard: Shard,
    /// The command, for `run.json`.
    command: &'static str,
    /// One forward of the main estimator's backends, timed at the start
    /// (and, in [`Evaluation::finish`], again at the end).
    pub(crate) unit: Vec<ForwardUnit>,
}

/// One object of a frame: its mask, ground truth and id.
struct Target<'a> {
    mask: &'a Mask,
    gt: ObjectPose,
    id: String,
    /// Which reference model: the category's name, or an instance's model.
    reference: String,
}

impl<'a> Evaluation<'a> {
    fn new(m: &MethodArgs, table: &'a TableArgs, command: &'static str) -> Result<Self, CliError> {
        let perturbations =
            parse_perturbations(&table.perturb).map_err(|e| CliError(format!("--perturb: {e}")))?;
        let shard = match &table.shard {
            Some(spec) => Shard::parse(spec, |k| std::env::var(k).ok())?,
            None => Shard::ALL,
        };
        if shard.count > 1 && table.output.is_none() {
            return Err(CliError(format!(
                "--shard {shard} needs --output DIR: a shard's per-object files are what `universal6d eval merge` combines"
            )));
        }
        let (ex, label) = backend(m)?;
        let (rows, main_row) = rows(&ex, &label, m, table)?;
        let n = perturbations.len();
        let unit = vec![rows[0].forward_unit()?];
        Ok(Self {
            rows,
            main_row,
            perturbations,
            baseline: vec![Vec::new(); n],
            gts: (0..n).map(|_| Vec::new()).collect(),
            table,
            shard,
            command,
            unit,
        })
    }

    /// The folder of perturbation `p`'s per-object files: `--output` itself
    /// when the frames are evaluated as shot only, else a subfolder per
    /// perturbation.
    fn output_dir(&self, p: usize) -> Option<PathBuf> {
        let dir = self.table.output.as_ref()?;
        Some(if self.perturbations == [Perturbation::None] {
            dir.clone()
        } else {
            dir.join(self.perturbations[p].to_string().replace([' ', '='], "_"))
        })
    }

    /// Every perturbation of one frame: the baseline and every row on each
    /// object; the main row's estimates are written to `<output>/<id>.json`.
    fn frame(
        &mut self,
        frame: &RgbdFrame,
        objects: &[Target<'_>],
        reference: &Loader<'_>,
    ) -> Result<(), CliError> {
        let inputs: Vec<(&Mask, &ObjectPose)> = objects.iter().map(|o| (o.mask, &o.gt)).collect();
        for p in 0..self.perturbations.len() {
            let perturbed = self.perturbations[p].apply(frame, &inputs)?;
            for ((mask, gt), o) in perturbed.objects.iter().zip(objects) {
                self.object(p, &perturbed.frame, mask, gt, o, reference)?;
            }
        }
        Ok(())
    }

    fn object(
        &mut self,
        p: usize,
        frame: &RgbdFrame,
        mask: &Mask,
        gt: &ObjectPose,
        target: &Target<'_>,
        reference: &Loader<'_>,
    ) -> Result<(), CliError> {
        let (id, key) = (target.id.as_str(), target.reference.as_str());
        let baseline = trivial_baseline(frame, mask, &gt.category).ok();
        self.gts[p].push(GtRecord::new(id, gt, baseline.as_ref()));
        if !self.shard.contains(id) {
            return Ok(());
        }
        self.baseline[p].push(match &baseline {
            Some(b) => ObjectResult::new(gt, b, IouMode::Corrected),
            None => ObjectResult::miss(gt),
        });
        let dir = self.output_dir(p);
        let mut coarse: Option<PoseEstimate> = None;
        for ri in 0..self.rows.len() {
            self.rows[ri].ensure_reference(key, &gt.category, reference)?;
            let (main, row) = (&self.rows[0], &self.rows[ri]);
            let result = row.estimate(main, frame, mask, key, coarse.as_ref());
            let error = result.as_ref().err().map(|e| e.0.clone());
            let e = self.rows[ri].record(p, id, gt, result);
            if let (true, Some(dir)) = (ri == self.main_row, &dir) {
                let path = dir.join(format!("{}.json", file_stem(id)));
                match (&e, error) {
                    (Some(e), _) => write_json(&path, &estimate_record(id, gt.category.name(), e))?,
                    (None, error) => write_json(
                        &path,
                        &FailedRecord {
                            id: id.to_string(),
                            category: gt.category.name().to_string(),
                            error: error.unwrap_or_else(|| "the coarse estimate failed".into()),
                        },
                    )?,
                }
            }
            if ri == 0 {
                coarse = e;
            }
        }
        Ok(())
    }

    /// Writes `gt.json` and prints the header, the tables (one per
    /// perturbation, then the per-perturbation summary) and (on request) the
    /// per-object errors.
    fn finish(mut self, header: &str) -> Result<(), CliError> {
        eprintln!();
        self.unit.push(self.rows[0].forward_unit()?);
        let unit =
            ForwardUnit::mean(&self.unit).ok_or_else(|| CliError("no forward was timed".into()))?;
        for p in 0..self.perturbations.len() {
            if let Some(dir) = self.output_dir(p) {
                write_json(&dir.join("gt.json"), &self.gts[p])?;
                let run = RunRecord {
                    command: self.command.to_string(),
                    dataset: header.to_string(),
                    method: self.rows[self.main_row].label.clone(),
                    perturbation: self.perturbations[p].to_string(),
                    shard: self.shard.to_string(),
                    unit_ms: unit.ms,
                    unit_backend: unit.backend.clone(),
                    version: env!("CARGO_PKG_VERSION").to_string(),
                };
                write_json(&dir.join("run.json"), &run)?;
            }
        }
        let header = if self.shard.count > 1 {
            format!("{header}, shard {}", self.shard)
        } else {
            header.to_string()
        };
        for (p, pert) in self.perturbations.iter().enumerate() {
            println!("{header}, {} objects, {pert}\n", self.baseline[p].len());
            print!(
                "{}",
                summary(&self.baseline[p], &self.rows, self.main_row, p, &unit)
            );
            if self.table.per_object {
                print!("{}", per_object_lines(&self.rows[self.main_row], p));
            }
            println!();
        }
        if self.perturbations.len() > 1 {
            print!("{}", perturbation_summary(&self));
        }
        println!(
            "time unit: one forward of {} at {UNIT_INPUT_PX} px, {:.1} ms in this run (median of {} at the start: {:.1} ms, at the end: {:.1} ms)",
            unit.backend,
            unit.ms,
            self.unit[0].samples,
            self.unit[0].ms,
            self.unit[self.unit.len() - 1].ms
        );
        if let Some(mb) = peak_rss_mb() {
            println!("peak resident memory: {mb:.0} MB");
        }
        Ok(())
    }
}

/// `universal6d eval nocs`.
/// `universal6d eval nocs`: with `reference_dir`, the category meshes in
/// it; without, each object's own mesh (`--instance-references`).
pub fn eval_nocs(
    root: &Path,
    split: &str,
    reference_dir: Option<&Path>,
    m: &MethodArgs,
    table: &TableArgs,
) -> Result<(), CliError> {
    if let Some(dir) = reference_dir.filter(|d| !d.is_dir()) {
        return Err(CliError(format!(
            "--reference-dir {}: not a folder",
            dir.display()
        )));
    }
    let instance_references = reference_dir.is_none();
    let ds = NocsDataset::open(root, split)?;
    let mut ev = Evaluation::new(m, table, "eval nocs")?;
    let from_dir = reference_dir.map(reference_dir_loader);
    let own = |_: &Category, model: &str| -> Result<Mesh, CliError> {
        let p = ds.model_path(model);
        if !p.is_file() {
            return Err(CliError(format!(
                "{}: no mesh for instance {model} (--instance-references reads obj_models/<split>/<model>.obj)",
                p.display()
            )));
        }
        load_reference(&p)
    };
    let loader: &Loader<'_> = match &from_dir {
        Some(l) => l,
        None => &own,
    };
    let progress = Progress::new(ds.len());
    let mut skipped = 0;
    for i in 0..ds.len() {
        let f = ds.frame(i)?;
        for sk in &f.skipped {
            eprintln!(
                "note: {}: {} ({}) not evaluated",
                f.id, sk.reason, sk.category
            );
        }
        skipped += f.skipped.len();
        let targets: Vec<Target<'_>> = f
            .objects
            .iter()
            .map(|o| Target {
                mask: &o.mask,
                gt: o.gt.clone(),
                id: format!("{}_{}", file_stem(&f.id), o.instance_id),
                reference: if instance_references {
                    o.model.clone()
                } else {
                    o.gt.category.name().to_string()
                },
            })
            .collect();
        ev.frame(&f.frame, &targets, loader)?;
        progress.tick(i + 1, &f.id);
    }
    let skipped = if skipped > 0 {
        format!(", {skipped} listed objects not evaluated (see the notes above)")
    } else {
        String::new()
    };
    let refs = if instance_references {
        ", references: each instance's own mesh"
    } else {
        ""
    };
    ev.finish(&format!(
        "NOCS {split} ({} frames{skipped}{refs})",
        ds.len()
    ))
}

/// `universal6d eval merge`.
pub fn eval_merge(dirs: &[PathBuf]) -> Result<(), CliError> {
    let merged = universal6d_eval::merge(dirs)?;
    print!("{}", merged_summary(&merged));
    let (missing, duplicated) = merged.iter().fold((0, 0), |(a, b), m| {
        (a + m.missing.len(), b + m.duplicates.len())
    });
    if missing + duplicated > 0 {
        return Err(CliError(format!(
            "the folders are incomplete: {missing} object(s) missing, {duplicated} duplicated (listed above); run the missing shards, or remove the repeated folder"
        )));
    }
    Ok(())
}

/// `universal6d bench synthetic`.
pub fn bench_synthetic(
    seed: u64,
    scenes: u64,
    reference_dir: Option<&Path>,
    m: &MethodArgs,
    table: &TableArgs,
) -> Result<(), CliError> {
    if scenes == 0 {
        return Err(CliError("--scenes must be at least 1".into()));
    }
    let Some(end) = seed.checked_add(scenes) else {
        return Err(CliError(format!(
            "--seed {seed} with --scenes {scenes} runs past the largest seed {}; use a smaller --seed",
            u64::MAX
        )));
    };
    let mut ev = Evaluation::new(m, table, "bench synthetic")?;
    let procedural =
        |c: &Category, _: &str| -> Result<Mesh, CliError> { Ok(reference_instance(c, 0)?) };
    let from_dir = reference_dir.map(reference_dir_loader);
    let loader: &Loader<'_> = match &from_dir {
        Some(l) => l,
        None => &procedural,
    };
    let cfg = SceneConfig::default();
    let progress = Progress::new(scenes as usize);
    for (k, s) in (seed..end).enumerate() {
        let scene = generate(s, &cfg)?;
        let targets: Vec<Target<'_>> = scene
            .objects
            .iter()
            .map(|o| {
                let mut gt = ObjectPose::new(o.category.clone(), o.pose, o.extents);
                gt.handle_visible = o.handle_visible;
                Target {
                    mask: &o.mask,
                    reference: o.category.name().to_string(),
                    gt,
                    id: o.id.clone(),
                }
            })
            .collect();
        ev.frame(&scene.frame, &targets, loader)?;
        progress.tick(k + 1, &format!("scene {s}"));
    }
    let refs = reference_dir.map_or("procedural instances (seed 0)".to_string(), |d| {
        d.display().to_string()
    });
    ev.finish(&format!(
        "synthetic benchmark: {scenes} scenes from seed {seed}, references: {refs}"
    ))
}

/// `universal6d demo`.
pub fn demo(seed: u64, m: &MethodArgs, output: &Path) -> Result<(), CliError> {
    let (ex, label) = backend(m)?;
    let est = estimator(&ex, m, Coarse::of(m), refinement(m)?)?;
    let scene = generate(seed, &SceneConfig::default())?;
    println!(
        "demo: generated scene {seed} ({} objects, camera elevation {:.0} deg, roll {:.0} deg), features: {label}",
        scene.objects.len(),
        scene.camera.0,
        scene.camera.1
    );
    let k = *scene.frame.intrinsics();
    let mut img = scene.frame.color().clone();
    let mut results = Vec::new();
    for o in &scene.objects {
        let mut gt = ObjectPose::new(o.category.clone(), o.pose, o.extents);
        gt.handle_visible = o.handle_visible;
        overlay::draw_box(&mut img, &o.pose, &o.extents, &k, overlay::RED);
        let reference = est.reference(reference_instance(&o.category, 0)?, o.category.clone())?;
        match est.estimate(&scene.frame, &o.mask, &reference) {
            Ok(e) => {
                overlay::draw_box(&mut img, &e.pose, &e.extents, &k, overlay::GREEN);
                let r = ObjectResult::new(
                    &gt,
                    &ObjectPose::new(o.category.clone(), e.pose, e.extents),
                    IouMode::Corrected,
                );
                println!(
                    "  {:<7} rotation error {:>6.1} deg  translation error {:>5.1} cm  3D IoU {:.2}  ({:.0} ms)",
                    o.category.name(),
                    r.rot_deg,
                    r.trans_cm,
                    r.iou,
                    e.timings.total_ms
                );
                results.push(r);
            }
            Err(e) => {
                println!("  {:<7} failed: {e}", o.category.name());
                results.push(ObjectResult::miss(&gt));
            }
        }
    }
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| CliError(format!("{}: {e}", dir.display())))?;
    }
    save_rgb(&img, output)?;
    print!(
        "{}",
        AccuracyTable::new(&results, IouMode::Corrected).to_markdown("category")
    );
    println!(
        "wrote {} (ground truth red, estimate green)",
        output.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_parse_and_fail_clearly() {
        let k = parse_intrinsics("591.0125, 590.16775, 322.525, 244.11084", 640, 480).unwrap();
        assert!((k.cx - 323.025).abs() < 1e-9);
        let e = parse_intrinsics("1,2,3", 640, 480).unwrap_err();
        assert!(e.0.contains("four numbers"), "{}", e.0);
        let e = parse_intrinsics("a,2,3,4", 640, 480).unwrap_err();
        assert!(e.0.contains("--intrinsics"), "{}", e.0);
        assert!(parse_intrinsics("0,1,2,3", 640, 480).is_err());
    }
}
