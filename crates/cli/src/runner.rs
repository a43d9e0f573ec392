//! The commands: backend choice, estimator rows, evaluation loops, tables.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use universal6d_core::io::{load_depth, load_instance_ids, load_mesh, load_rgb, save_rgb};
use universal6d_core::{Category, Intrinsics, Mask, Mesh, RgbdFrame};
use universal6d_eval::{
    AccuracyTable, COLUMNS, IouMode, NocsDataset, ObjectPose, ObjectResult, trivial_baseline,
};
use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_features3d::Fpfh;
use universal6d_pipeline::{
    AlignSource, Estimator, EstimatorConfig, HypothesisConfig, PoseEstimate, ReferenceModel,
    RefinementSetup, Timings,
};
use universal6d_refine::{RefineTarget, icp_refine};
use universal6d_synth::{SceneConfig, generate, reference_instance};

use crate::records::{EstimateRecord, GtRecord, file_stem, write_json};
use crate::{Align, CliError, Features, MethodArgs, TableArgs, overlay};

const PROVISION: &str =
    "cargo run --release -p universal6d-features2d --bin universal6d-models -- fetch";

/// The 2D feature backend and its label.
fn backend(f: Features) -> Result<(Arc<dyn FeatureExtractor>, &'static str), CliError> {
    let descriptor = || -> (Arc<dyn FeatureExtractor>, &'static str) {
        (
            Arc::new(DenseDescriptor::default()),
            "descriptor (classical fallback)",
        )
    };
    match f {
        Features::Descriptor => Ok(descriptor()),
        Features::Dinov2 => dinov2().map_err(|e| {
            CliError(format!(
                "DINOv2 is not available: {e}; provision it with `{PROVISION}`"
            ))
        }),
        Features::Auto => Ok(dinov2().unwrap_or_else(|e| {
            eprintln!(
                "note: DINOv2 is not available ({e}); using the classical descriptor, \
                 which is much less accurate. Provision DINOv2 with `{PROVISION}`."
            );
            descriptor()
        })),
    }
}

#[cfg(feature = "onnx")]
fn dinov2() -> Result<(Arc<dyn FeatureExtractor>, &'static str), String> {
    universal6d_features2d::OnnxVit::new(universal6d_features2d::OnnxVitConfig::dinov2(9, 224))
        .map(|v| {
            (
                Arc::new(v) as Arc<dyn FeatureExtractor>,
                "DINOv2 ViT-S/14 b9@224",
            )
        })
        .map_err(|e| e.to_string())
}

#[cfg(not(feature = "onnx"))]
fn dinov2() -> Result<(Arc<dyn FeatureExtractor>, &'static str), String> {
    Err("built without the `onnx` feature".into())
}

fn estimator(
    ex: &Arc<dyn FeatureExtractor>,
    m: &MethodArgs,
    iterations: usize,
    hypotheses: bool,
    refine: Option<RefinementSetup>,
) -> Result<Estimator, CliError> {
    let mut config = EstimatorConfig {
        iterations,
        hypotheses: if hypotheses {
            HypothesisConfig::default()
        } else {
            HypothesisConfig::OFF
        },
        ..EstimatorConfig::default()
    };
    config.ransac.seed = m.ransac_seed;
    let mut b = Estimator::builder().extractor(ex.clone()).config(config);
    if let Some(r) = refine {
        b = b.refinement(r);
    }
    Ok(b.build()?)
}

/// A reference mesh normalised to the NOCS frame (centred, unit diagonal).
fn load_reference(path: &Path) -> Result<Mesh, CliError> {
    let mesh = load_mesh(path)?;
    Ok(mesh
        .normalized()
        .map_err(|e| CliError(format!("{}: {e}", path.display())))?
        .0)
}

/// What a row adds on top of the main coarse estimate.
enum Post {
    /// The refinement (paper 3.3) with these settings.
    Refine(Box<RefinementSetup>),
    /// The classical scaled-ICP baseline (20 iterations).
    Icp,
}

/// One configuration of the method and what it produced. A coarse row owns
/// an estimator and its reference models; a row built on the main coarse
/// estimate (`Post`) uses the main row's, which are the same.
struct Row {
    label: String,
    kind: Kind,
    references: BTreeMap<String, ReferenceModel>,
    results: Vec<ObjectResult>,
    timings: Vec<Timings>,
    failures: usize,
    ids: Vec<String>,
}

/// A coarse configuration, or a step on top of the main coarse estimate.
enum Kind {
    Coarse(Box<Estimator>),
    Post(Post),
}

impl Row {
    fn new(label: String, kind: Kind) -> Self {
        Self {
            label,
            kind,
            references: BTreeMap::new(),
            results: Vec::new(),
            timings: Vec::new(),
            failures: 0,
            ids: Vec::new(),
        }
    }

    /// Builds the reference model of a category on first use (coarse rows).
    fn ensure_reference(
        &mut self,
        category: &Category,
        load: &dyn Fn(&Category) -> Result<Mesh, CliError>,
    ) -> Result<(), CliError> {
        let key = category.name().to_string();
        if let Kind::Coarse(estimator) = &self.kind
            && !self.references.contains_key(&key)
        {
            let model = estimator.reference(load(category)?, category.clone())?;
            self.references.insert(key, model);
        }
        Ok(())
    }

    /// The estimator and reference model of a coarse row.
    fn model(&self, category: &Category) -> Result<(&Estimator, &ReferenceModel), CliError> {
        match (&self.kind, self.references.get(category.name())) {
            (Kind::Coarse(e), Some(model)) => Ok((e, model)),
            _ => Err(CliError(format!("no reference model for {category}"))),
        }
    }

    /// This row's estimate of one object. `main` is the main coarse row
    /// and `coarse` its estimate (for the rows built on it).
    fn estimate(
        &self,
        main: &Row,
        frame: &RgbdFrame,
        mask: &Mask,
        category: &Category,
        coarse: Option<&PoseEstimate>,
    ) -> Result<PoseEstimate, CliError> {
        let post = match &self.kind {
            Kind::Coarse(_) => {
                let (estimator, model) = self.model(category)?;
                return Ok(estimator.estimate(frame, mask, model)?);
            }
            Kind::Post(post) => post,
        };
        let (estimator, model) = main.model(category)?;
        let coarse = coarse.ok_or_else(|| CliError("the coarse estimate failed".into()))?;
        match post {
            Post::Refine(setup) => Ok(estimator.refine(frame, mask, model, coarse, setup)?),
            Post::Icp => {
                let start = Instant::now();
                let target = RefineTarget::from_frame(frame, mask, 64, 500)
                    .map_err(|e| CliError(e.to_string()))?;
                let pose = icp_refine(&model.mesh, &coarse.pose, &target, 20)
                    .map_err(|e| CliError(e.to_string()))?;
                let mut out = coarse.clone();
                out.pose = pose;
                let ms = start.elapsed().as_secs_f64() * 1e3;
                out.timings.refine_ms += ms;
                out.timings.total_ms += ms;
                Ok(out)
            }
        }
    }

    /// Records one estimate (a failure counts as a miss in every column).
    fn record(
        &mut self,
        id: &str,
        gt: &ObjectPose,
        e: Result<PoseEstimate, CliError>,
    ) -> Option<PoseEstimate> {
        self.ids.push(id.to_string());
        match e {
            Ok(e) => {
                let est = ObjectPose::new(gt.category.clone(), e.pose, e.extents);
                self.results
                    .push(ObjectResult::new(gt, &est, IouMode::Corrected));
                self.timings.push(e.timings);
                Some(e)
            }
            Err(err) => {
                eprintln!(
                    "\nwarning: {} failed on a {}: {}",
                    self.label, gt.category, err.0
                );
                self.failures += 1;
                self.results.push(miss(gt));
                None
            }
        }
    }
}

fn miss(gt: &ObjectPose) -> ObjectResult {
    ObjectResult {
        category: gt.category.clone(),
        iou: 0.0,
        rot_deg: 180.0,
        trans_cm: f64::INFINITY,
    }
}

/// The refinement settings of the command line.
fn refinement(m: &MethodArgs) -> Option<RefinementSetup> {
    if m.no_refine {
        return None;
    }
    Some(RefinementSetup {
        align: match m.align {
            Align::Fpfh => AlignSource::Fpfh(Fpfh::default()),
            Align::Lifted2d => AlignSource::Lifted2d,
            Align::None => AlignSource::None,
        },
        ..RefinementSetup::default()
    })
}

/// The rows: the main coarse configuration first, then (with `ablation`)
/// the other coarse configurations, then the rows built on the main coarse
/// estimate (scaled ICP and the refinement variants). Returns the rows and
/// the index of the main row (the full method).
fn rows(
    ex: &Arc<dyn FeatureExtractor>,
    label: &str,
    m: &MethodArgs,
    table: &TableArgs,
) -> Result<(Vec<Row>, usize), CliError> {
    let main = (m.iterations, !m.no_hypotheses);
    let mut configs = vec![main];
    if table.ablation {
        for c in [(1, false), (2, false), (1, true), (2, true)] {
            if !configs.contains(&c) {
                configs.push(c);
            }
        }
    }
    let name = |(it, hyp): (usize, bool)| {
        format!(
            "{label}, {it} it.{}",
            if hyp { " + hypotheses" } else { "" }
        )
    };
    let mut rows = configs
        .into_iter()
        .map(|c| {
            let e = estimator(ex, m, c.0, c.1, None)?;
            Ok(Row::new(name(c), Kind::Coarse(Box::new(e))))
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let base = name(main);
    let mut post: Vec<(String, Post)> = Vec::new();
    if table.ablation || table.refine_ablation {
        post.push((format!("{base} + scaled ICP"), Post::Icp));
        let full = RefinementSetup::default();
        let mut no_align = full.clone();
        no_align.align = AlignSource::None;
        post.push((
            format!("{base} + refinement w/o L_g"),
            Post::Refine(Box::new(no_align)),
        ));
        let mut no_deform = full.clone();
        no_deform.config.deform = false;
        post.push((
            format!("{base} + refinement w/o deformation"),
            Post::Refine(Box::new(no_deform)),
        ));
        let mut lifted = full.clone();
        lifted.align = AlignSource::Lifted2d;
        post.push((
            format!("{base} + refinement, L_g on lifted 2D features"),
            Post::Refine(Box::new(lifted)),
        ));
    }
    let mut main_row = 0;
    if let Some(setup) = refinement(m) {
        let what = match setup.align {
            AlignSource::Lifted2d => "L_g on lifted 2D features",
            AlignSource::None => "w/o L_g",
            _ => "L_g on FPFH",
        };
        post.push((
            format!("{base} + refinement ({what}), full"),
            Post::Refine(Box::new(setup)),
        ));
        main_row = rows.len() + post.len() - 1;
    }
    for (label, p) in post {
        rows.push(Row::new(label, Kind::Post(p)));
    }
    Ok((rows, main_row))
}

/// Prints a progress line (rewritten in place on a terminal, every 10 % otherwise).
struct Progress {
    total: usize,
    start: Instant,
    tty: bool,
}

impl Progress {
    fn new(total: usize) -> Self {
        Self {
            total,
            start: Instant::now(),
            tty: std::io::stderr().is_terminal(),
        }
    }

    fn tick(&self, done: usize, what: &str) {
        let step = (self.total / 10).max(1);
        if !self.tty && done % step != 0 && done != self.total {
            return;
        }
        let el = self.start.elapsed().as_secs_f64();
        let eta = if done > 0 {
            el / done as f64 * (self.total - done) as f64
        } else {
            0.0
        };
        let end = if self.tty { "\r" } else { "\n" };
        eprint!(
            "[{done}/{}] {what} elapsed {el:.0} s, eta {eta:.0} s   {end}",
            self.total
        );
        let _ = std::io::stderr().flush();
    }
}

fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn fmt_row(label: &str, table: &AccuracyTable, extra: &str) -> String {
    format!(
        "| {label} | {} | {} |{extra}\n",
        table.per_category.values().map(|(n, _)| n).sum::<usize>(),
        table
            .mean
            .iter()
            .map(|v| format!("{v:.1}"))
            .collect::<Vec<_>>()
            .join(" | ")
    )
}

fn summary(baseline: &[ObjectResult], rows: &[Row], main_row: usize) -> String {
    let mut s = format!(
        "| method | n | {} | failed | features ms | other ms |\n|---|---|{}---|---|---|\n",
        COLUMNS.join(" | "),
        "---|".repeat(COLUMNS.len())
    );
    s += &fmt_row(
        "trivial baseline",
        &AccuracyTable::new(baseline, IouMode::Corrected),
        " | | |",
    );
    for r in rows {
        let n = r.timings.len().max(1) as f64;
        let f = r.timings.iter().map(|t| t.features_ms).sum::<f64>() / n;
        let o = r.timings.iter().map(|t| t.other_ms()).sum::<f64>() / n;
        s += &fmt_row(
            &r.label,
            &AccuracyTable::new(&r.results, IouMode::Corrected),
            &format!(" {} | {f:.0} | {o:.0} |", r.failures),
        );
    }
    s += &format!("\n(mean over categories; {})\n", IouMode::Corrected);
    if let Some(main) = rows.get(main_row) {
        let n = main.timings.len().max(1) as f64;
        let mean = |g: fn(&Timings) -> f64| main.timings.iter().map(g).sum::<f64>() / n;
        s += &format!(
            "\n{} per category:\n{}",
            main.label,
            AccuracyTable::new(&main.results, IouMode::Corrected).to_markdown("category")
        );
        s += &format!(
            "\ntime per object ({}): total {:.0} ms = features {:.0} + render {:.0} + correspond {:.0} + ransac {:.0} + scoring {:.0} + refine {:.0} (+ rest); non-network share {:.1} %\n",
            main.label,
            mean(|t| t.total_ms),
            mean(|t| t.features_ms),
            mean(|t| t.render_ms),
            mean(|t| t.correspond_ms),
            mean(|t| t.ransac_ms),
            mean(|t| t.scoring_ms),
            mean(|t| t.refine_ms),
            100.0 * mean(Timings::other_ms) / mean(|t| t.total_ms).max(1e-9),
        );
    }
    if let Some(mb) = peak_rss_mb() {
        s += &format!("peak resident memory: {mb:.0} MB\n");
    }
    s
}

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
    /// Instance id.
    pub mask_id: Option<u8>,
    /// `fx,fy,cx,cy`.
    pub intrinsics: String,
    /// Reference mesh.
    pub reference: PathBuf,
    /// Category name.
    pub category: String,
    /// Output JSON.
    pub output: PathBuf,
}

fn parse_intrinsics(s: &str, w: u32, h: u32) -> Result<Intrinsics, CliError> {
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

/// `universal6d estimate`.
pub fn estimate(a: &EstimateInputs, m: &MethodArgs) -> Result<(), CliError> {
    let color = load_rgb(&a.color)?;
    let depth = load_depth(&a.depth, a.depth_scale as f32)?;
    let ids = load_instance_ids(&a.mask)?;
    let mask = ids.map(|v| match a.mask_id {
        Some(k) => *v == k,
        None => *v > 0,
    });
    if mask.count() == 0 {
        return Err(CliError(format!(
            "{}: the mask selects no pixel{}",
            a.mask.display(),
            if a.mask_id.is_some() {
                " with that --mask-id"
            } else {
                " (for instance-id masks pass --mask-id K)"
            }
        )));
    }
    let (w, h) = color.size();
    let k = parse_intrinsics(&a.intrinsics, w, h)?;
    let frame = RgbdFrame::new(color, depth, k)?;
    let category: Category = a
        .category
        .parse()
        .unwrap_or(Category::Other(a.category.clone()));
    let (ex, _) = backend(m.features)?;
    let est = estimator(&ex, m, m.iterations, !m.no_hypotheses, refinement(m))?;
    let reference = est.reference(load_reference(&a.reference)?, category.clone())?;
    let e = est.estimate(&frame, &mask, &reference)?;
    write_json(&a.output, &EstimateRecord::new("", category.name(), &e))?;
    eprintln!(
        "wrote {} (scale {:.3} m, confidence {:.3}, {:.0} ms)",
        a.output.display(),
        e.pose.scale,
        e.confidence,
        e.timings.total_ms
    );
    Ok(())
}

fn reference_dir_loader(dir: &Path) -> impl Fn(&Category) -> Result<Mesh, CliError> + '_ {
    move |c: &Category| {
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
struct Evaluation<'a> {
    rows: Vec<Row>,
    main_row: usize,
    baseline: Vec<ObjectResult>,
    gts: Vec<GtRecord>,
    table: &'a TableArgs,
}

impl<'a> Evaluation<'a> {
    fn new(m: &MethodArgs, table: &'a TableArgs) -> Result<Self, CliError> {
        let (ex, label) = backend(m.features)?;
        let (rows, main_row) = rows(&ex, label, m, table)?;
        Ok(Self {
            rows,
            main_row,
            baseline: Vec::new(),
            gts: Vec::new(),
            table,
        })
    }

    /// The baseline and every row on one object; the main row's estimate
    /// is written to `<output>/<id>.json`.
    fn object(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        gt: &ObjectPose,
        id: &str,
        reference: &dyn Fn(&Category) -> Result<Mesh, CliError>,
    ) -> Result<(), CliError> {
        self.baseline
            .push(match trivial_baseline(frame, mask, &gt.category) {
                Ok(b) => ObjectResult::new(gt, &b, IouMode::Corrected),
                Err(_) => miss(gt),
            });
        self.gts
            .push(GtRecord::new(id, gt.category.name(), &gt.pose, &gt.extents));
        let mut coarse: Option<PoseEstimate> = None;
        for ri in 0..self.rows.len() {
            self.rows[ri].ensure_reference(&gt.category, reference)?;
            let (main, row) = (&self.rows[0], &self.rows[ri]);
            let result = row.estimate(main, frame, mask, &gt.category, coarse.as_ref());
            let e = self.rows[ri].record(id, gt, result);
            if let (true, Some(dir), Some(e)) = (ri == self.main_row, &self.table.output, &e) {
                let record = EstimateRecord::new(id, gt.category.name(), e);
                write_json(&dir.join(format!("{}.json", file_stem(id))), &record)?;
            }
            if ri == 0 {
                coarse = e;
            }
        }
        Ok(())
    }

    /// Writes `gt.json` and prints the header, the table and (on request)
    /// the per-object errors.
    fn finish(self, header: &str) -> Result<(), CliError> {
        eprintln!();
        if let Some(dir) = &self.table.output {
            write_json(&dir.join("gt.json"), &self.gts)?;
        }
        println!("{header}, {} objects\n", self.baseline.len());
        print!("{}", summary(&self.baseline, &self.rows, self.main_row));
        if self.table.per_object {
            print!("{}", per_object_lines(&self.rows[self.main_row]));
        }
        Ok(())
    }
}

/// `universal6d eval nocs`.
pub fn eval_nocs(
    root: &Path,
    split: &str,
    reference_dir: &Path,
    m: &MethodArgs,
    table: &TableArgs,
) -> Result<(), CliError> {
    if !reference_dir.is_dir() {
        return Err(CliError(format!(
            "--reference-dir {}: not a folder",
            reference_dir.display()
        )));
    }
    let ds = NocsDataset::open(root, split)?;
    let mut ev = Evaluation::new(m, table)?;
    let loader = reference_dir_loader(reference_dir);
    let progress = Progress::new(ds.len());
    for i in 0..ds.len() {
        let f = ds.frame(i)?;
        for o in &f.objects {
            let id = format!("{}_{}", file_stem(&f.id), o.instance_id);
            ev.object(&f.frame, &o.mask, &o.gt, &id, &loader)?;
        }
        progress.tick(i + 1, &f.id);
    }
    ev.finish(&format!("NOCS {split} ({} frames)", ds.len()))
}

/// Per-object errors of the main row.
fn per_object_lines(main: &Row) -> String {
    let mut s = format!("\nper object ({}):\n", main.label);
    for (id, r) in main.ids.iter().zip(&main.results) {
        s += &format!(
            "  {id:<24} {:<7} rotation {:>6.1} deg  translation {:>5.1} cm  3D IoU {:.2}\n",
            r.category.name(),
            r.rot_deg,
            r.trans_cm,
            r.iou
        );
    }
    s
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
    let mut ev = Evaluation::new(m, table)?;
    let procedural = |c: &Category| -> Result<Mesh, CliError> { Ok(reference_instance(c, 0)?) };
    let from_dir = reference_dir.map(reference_dir_loader);
    let loader: &dyn Fn(&Category) -> Result<Mesh, CliError> = match &from_dir {
        Some(l) => l,
        None => &procedural,
    };
    let cfg = SceneConfig::default();
    let progress = Progress::new(scenes as usize);
    for (k, s) in (seed..seed + scenes).enumerate() {
        let scene = generate(s, &cfg)?;
        for o in &scene.objects {
            let gt = ObjectPose::new(o.category.clone(), o.pose, o.extents);
            ev.object(&scene.frame, &o.mask, &gt, &o.id, loader)?;
        }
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
    let (ex, label) = backend(m.features)?;
    let est = estimator(&ex, m, m.iterations, !m.no_hypotheses, refinement(m))?;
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
        let gt = ObjectPose::new(o.category.clone(), o.pose, o.extents);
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
                results.push(miss(&gt));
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
