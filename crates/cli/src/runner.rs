//! The commands: backend choice, estimator rows, evaluation loops, tables.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use universal6d_core::io::{load_depth, load_instance_ids, load_mesh, load_rgb, save_rgb};
use universal6d_core::{Category, DepthImage, Intrinsics, Mask, Mesh, RgbdFrame};
use universal6d_eval::{
    AccuracyTable, COLUMNS, EXTRA_COLUMNS, FLIP_DEG, IouMode, NocsDataset, ObjectPose,
    ObjectResult, Perturbation, parse_perturbations, trivial_baseline,
};
use universal6d_features2d::FeatureExtractor;
use universal6d_features3d::Fpfh;
use universal6d_pipeline::{
    AlignSource, Backend, Estimator, EstimatorConfig, HypothesisConfig, PoseEstimate, Provision,
    ReferenceModel, RefinementSetup, Timings, UprightConfig, choose_backend,
};
use universal6d_refine::{RefineTarget, icp_refine};
use universal6d_synth::{SceneConfig, generate, reference_instance};

use crate::records::{EstimateRecord, GtRecord, check_writable, file_stem, write_json};
use crate::{Align, CliError, Features, MethodArgs, TableArgs, overlay};

/// The 2D feature backend and its label: DINOv2, provisioned on first use
/// (progress on stderr), unless `--features descriptor`; the descriptor only
/// when provisioning is impossible, with the reason and the fix.
fn backend(m: &MethodArgs) -> Result<(Arc<dyn FeatureExtractor>, String), CliError> {
    let choice = match m.features {
        Features::Auto => Backend::Auto,
        Features::Dinov2 => Backend::Dinov2,
        Features::Descriptor => Backend::Descriptor,
    };
    let chosen = choose_backend(choice, Provision::with_offline(m.offline), &mut |line| {
        eprintln!("models: {line}");
    })
    .map_err(|e| CliError(format!("DINOv2 is not available: {e}")))?;
    if let Some(why) = &chosen.fallback {
        eprintln!(
            "note: {why}\nnote: using the classical descriptor instead, which is much less accurate \
             (`--features dinov2` makes this an error)"
        );
    }
    Ok((chosen.extractor, chosen.label))
}

/// A coarse configuration: iterations, hypotheses and the upright turn.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coarse {
    iterations: usize,
    hypotheses: HypothesisConfig,
    upright: UprightConfig,
}

impl Coarse {
    /// The configuration the command line asks for.
    fn of(m: &MethodArgs) -> Self {
        Self {
            iterations: m.iterations,
            hypotheses: if m.no_hypotheses {
                HypothesisConfig::OFF
            } else {
                HypothesisConfig::default()
            },
            upright: if m.no_upright {
                UprightConfig::OFF
            } else {
                UprightConfig::default()
            },
        }
    }
}

fn estimator(
    ex: &Arc<dyn FeatureExtractor>,
    m: &MethodArgs,
    c: Coarse,
    refine: Option<RefinementSetup>,
) -> Result<Estimator, CliError> {
    let mut config = EstimatorConfig {
        iterations: c.iterations,
        hypotheses: c.hypotheses,
        upright: c.upright,
        ..EstimatorConfig::default()
    };
    config.ransac.seed = m.ransac_seed;
    config.max_depth_m = m.max_depth_m;
    let mut b = Estimator::builder().extractor(ex.clone()).config(config);
    if let Some(r) = refine {
        b = b.refinement(r);
    }
    Ok(b.build()?)
}

/// A reference mesh, checked to have an extent (the estimator normalises it
/// to the NOCS frame itself).
fn load_reference(path: &Path) -> Result<Mesh, CliError> {
    let mesh = load_mesh(path)?;
    if !mesh.aabb().is_some_and(|b| b.diagonal() > 0.0) {
        return Err(CliError(format!(
            "{}: the mesh has no extent (all vertices at one point); a reference mesh needs a shape",
            path.display()
        )));
    }
    Ok(mesh)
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
    /// One tally per perturbation.
    tallies: Vec<Tally>,
}

/// What one row produced under one perturbation.
#[derive(Default)]
struct Tally {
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
            tallies: Vec::new(),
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

    /// Records one estimate under perturbation `p` (a failure counts as a
    /// miss in every column).
    fn record(
        &mut self,
        p: usize,
        id: &str,
        gt: &ObjectPose,
        e: Result<PoseEstimate, CliError>,
    ) -> Option<PoseEstimate> {
        if self.tallies.len() <= p {
            self.tallies.resize_with(p + 1, Tally::default);
        }
        let label = &self.label;
        let t = &mut self.tallies[p];
        t.ids.push(id.to_string());
        match e {
            Ok(e) => {
                let est = ObjectPose::new(gt.category.clone(), e.pose, e.extents);
                t.results
                    .push(ObjectResult::new(gt, &est, IouMode::Corrected));
                t.timings.push(e.timings);
                Some(e)
            }
            Err(err) => {
                eprintln!("\nwarning: {label} failed on a {}: {}", gt.category, err.0);
                t.failures += 1;
                t.results.push(ObjectResult::miss(gt));
                None
            }
        }
    }

    /// The tally of perturbation `p` (empty when nothing was recorded).
    fn tally(&self, p: usize) -> Option<&Tally> {
        self.tallies.get(p)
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
    let main = Coarse::of(m);
    let name = |c: &Coarse| {
        let h = c.hypotheses;
        let hyp = if h == HypothesisConfig::OFF {
            String::new()
        } else if h == HypothesisConfig::SPINS_ONLY {
            " + spin hypotheses".to_string()
        } else if h == HypothesisConfig::default() {
            " + hypotheses".to_string()
        } else {
            format!(
                " + spins{}{}{}",
                if h.flips || h.upright {
                    ", flips, upright"
                } else {
                    ""
                },
                if h.visible_iou { ", visible IoU" } else { "" },
                if h.features { ", features" } else { "" },
            )
        };
        format!(
            "{label}, {} it.{hyp}{}",
            c.iterations,
            if c.upright.enabled {
                ", upright roll"
            } else {
                ""
            }
        )
    };
    let mut configs = vec![(name(&main), main)];
    let mut add = |c: Coarse, label: Option<&str>| {
        if !configs.iter().any(|(_, x)| *x == c) {
            configs.push((label.map_or_else(|| name(&c), str::to_string), c));
        }
    };
    if table.ablation {
        for (iterations, h) in [(1, false), (2, false), (1, true), (2, true)] {
            add(
                Coarse {
                    iterations,
                    hypotheses: if h {
                        HypothesisConfig::default()
                    } else {
                        HypothesisConfig::OFF
                    },
                    ..main
                },
                None,
            );
        }
    }
    if table.robust_ablation {
        // Each step adds one change of the robust-pose work to the first release.
        let first = HypothesisConfig::SPINS_ONLY;
        let steps = [
            (
                first,
                UprightConfig::OFF,
                "first release (spins, no upright roll)",
            ),
            (first, UprightConfig::default(), "+ upright roll"),
            (
                HypothesisConfig {
                    flips: true,
                    upright: true,
                    expand_top: true,
                    ..first
                },
                UprightConfig::default(),
                "+ flip and upright hypotheses, upright prior",
            ),
            (
                HypothesisConfig {
                    flips: true,
                    upright: true,
                    expand_top: true,
                    visible_iou: true,
                    ..first
                },
                UprightConfig::default(),
                "+ occlusion-aware IoU",
            ),
            (
                HypothesisConfig::default(),
                UprightConfig::default(),
                "+ feature agreement (default)",
            ),
        ];
        for (hypotheses, upright, what) in steps {
            let c = Coarse {
                iterations: main.iterations,
                hypotheses,
                upright,
            };
            add(c, Some(&format!("{label}, {what}")));
        }
    }
    let mut rows = configs
        .into_iter()
        .map(|(label, c)| {
            let e = estimator(ex, m, c, None)?;
            Ok(Row::new(label, Kind::Coarse(Box::new(e))))
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let base = name(&main);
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
        if !self.tty && !done.is_multiple_of(step) && done != self.total {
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
        "| {label} | {} | {} | {} |{extra}\n",
        table.per_category.values().map(|(n, _)| n).sum::<usize>(),
        table
            .mean
            .iter()
            .map(|v| format!("{v:.1}"))
            .collect::<Vec<_>>()
            .join(" | "),
        table.extra_cells()
    )
}

fn table_header(first: &str, more: &[&str]) -> String {
    let cols: Vec<&str> = COLUMNS.iter().chain(&EXTRA_COLUMNS).copied().collect();
    format!(
        "| {first} | n | {}{} |\n|---|---|{}\n",
        cols.join(" | "),
        more.iter().map(|m| format!(" | {m}")).collect::<String>(),
        "---|".repeat(cols.len() + more.len())
    )
}

const EMPTY: &Tally = &Tally {
    results: Vec::new(),
    timings: Vec::new(),
    failures: 0,
    ids: Vec::new(),
};

fn summary(baseline: &[ObjectResult], rows: &[Row], main_row: usize, p: usize) -> String {
    let mut s = table_header("method", &["failed", "features ms", "other ms"]);
    s += &fmt_row(
        "trivial baseline",
        &AccuracyTable::new(baseline, IouMode::Corrected),
        " | | |",
    );
    for r in rows {
        let t = r.tally(p).unwrap_or(EMPTY);
        let n = t.timings.len().max(1) as f64;
        let f = t.timings.iter().map(|t| t.features_ms).sum::<f64>() / n;
        let o = t.timings.iter().map(|t| t.other_ms()).sum::<f64>() / n;
        s += &fmt_row(
            &r.label,
            &AccuracyTable::new(&t.results, IouMode::Corrected),
            &format!(" {} | {f:.0} | {o:.0} |", t.failures),
        );
    }
    s += &format!(
        "\n(mean over categories; {}; flip: rotation error above {FLIP_DEG}°; mug handle°: median full rotation error of mugs whose handle is visible)\n",
        IouMode::Corrected
    );
    if let Some(main) = rows.get(main_row) {
        let mt = main.tally(p).unwrap_or(EMPTY);
        let n = mt.timings.len().max(1) as f64;
        let mean = |g: fn(&Timings) -> f64| mt.timings.iter().map(g).sum::<f64>() / n;
        s += &format!(
            "\ntrivial baseline per category:\n{}\n{} per category:\n{}",
            AccuracyTable::new(baseline, IouMode::Corrected).to_markdown("category"),
            main.label,
            AccuracyTable::new(&mt.results, IouMode::Corrected).to_markdown("category")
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
    s
}

/// One row per perturbation for the baseline and the main row, then both
/// pooled over the perturbations.
fn perturbation_summary(ev: &Evaluation<'_>) -> String {
    let main = &ev.rows[ev.main_row];
    let mut s = format!(
        "\nper perturbation ({}; baseline first):\n{}",
        main.label,
        table_header("perturbation", &[])
    );
    let (mut all_b, mut all_m) = (Vec::new(), Vec::new());
    for (p, pert) in ev.perturbations.iter().enumerate() {
        let b = &ev.baseline[p];
        let m = &main.tally(p).unwrap_or(EMPTY).results;
        s += &fmt_row(
            &format!("{pert}, trivial baseline"),
            &AccuracyTable::new(b, IouMode::Corrected),
            "",
        );
        s += &fmt_row(
            &format!("{pert}"),
            &AccuracyTable::new(m, IouMode::Corrected),
            "",
        );
        all_b.extend(b.iter().cloned());
        all_m.extend(m.iter().cloned());
    }
    s += &fmt_row(
        "pooled, trivial baseline",
        &AccuracyTable::new(&all_b, IouMode::Corrected),
        "",
    );
    s += &fmt_row(
        "**pooled**",
        &AccuracyTable::new(&all_m, IouMode::Corrected),
        "",
    );
    s += &format!(
        "\npooled per category:\n{}",
        AccuracyTable::new(&all_m, IouMode::Corrected).to_markdown("category")
    );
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

/// The object mask of an id mask: `id`, or without one the single value
/// other than the background values 0 and 255.
fn select_mask(
    ids: &universal6d_core::Image<u8>,
    id: Option<u8>,
    path: &Path,
) -> Result<Mask, CliError> {
    let id = match id {
        Some(k) => k,
        None => {
            let mut present = [false; 256];
            for v in ids.as_slice() {
                present[usize::from(*v)] = true;
            }
            let found: Vec<usize> = (1..255).filter(|&v| present[v]).collect();
            match found[..] {
                [k] => k as u8,
                [] => {
                    return Err(CliError(format!(
                        "{}: the mask has no foreground (only 0 and 255, which are background)",
                        path.display()
                    )));
                }
                _ => {
                    return Err(CliError(format!(
                        "{}: the mask holds instance ids {found:?}; choose one with --mask-id",
                        path.display()
                    )));
                }
            }
        }
    };
    let mask = ids.map(|v| *v == id);
    if mask.count() == 0 {
        return Err(CliError(format!(
            "{}: no pixel has --mask-id {id}",
            path.display()
        )));
    }
    Ok(mask)
}

/// `universal6d estimate`. Every input is checked before the estimate,
/// which takes seconds: the output path, the depth under the mask.
pub fn estimate(a: &EstimateInputs, m: &MethodArgs) -> Result<(), CliError> {
    let start = Instant::now();
    let step = |what: &str| eprintln!("[{:>5.1} s] {what}", start.elapsed().as_secs_f64());
    if !(a.depth_scale.is_finite() && a.depth_scale > 0.0) {
        return Err(CliError(format!(
            "--depth-scale {}: must be a positive number of metres per depth unit (0.001 for millimetres)",
            a.depth_scale
        )));
    }
    check_writable(&a.output)?;
    let color = load_rgb(&a.color)?;
    let depth = load_depth(&a.depth, a.depth_scale as f32)?;
    let mask = select_mask(&load_instance_ids(&a.mask)?, a.mask_id, &a.mask)?;
    let (w, h) = color.size();
    let k = parse_intrinsics(&a.intrinsics, w, h)?;
    let frame = RgbdFrame::new(color, depth, k)?;
    frame.check_mask(&mask)?;
    let under: Vec<f32> = frame
        .depth()
        .as_slice()
        .iter()
        .zip(mask.as_slice())
        .filter(|(d, m)| **m && DepthImage::is_valid_depth(**d))
        .map(|(d, _)| *d)
        .collect();
    if !under.iter().any(|d| f64::from(*d) <= m.max_depth_m) {
        let beyond = if under.is_empty() {
            String::new()
        } else {
            format!(
                " ({} pixels are beyond --max-depth-m {} m, e.g. a sensor's invalid marker)",
                under.len(),
                m.max_depth_m
            )
        };
        return Err(CliError(format!(
            "{}: no pixel under the mask has valid depth{beyond}; check the depth image and --depth-scale",
            a.depth.display()
        )));
    }
    let category: Category = a
        .category
        .parse()
        .unwrap_or(Category::Other(a.category.clone()));
    let (ex, label) = backend(m)?;
    step(&format!("features: {label}"));
    let est = estimator(&ex, m, Coarse::of(m), refinement(m))?;
    let mesh = load_reference(&a.reference)?;
    step(&format!(
        "reference {}: {} vertices, {} triangles; rendering and extracting its views",
        a.reference.display(),
        mesh.positions.len(),
        mesh.triangles.len()
    ));
    let reference = est
        .reference(mesh, category.clone())
        .map_err(|e| CliError(format!("{}: {e}", a.reference.display())))?;
    step(&format!(
        "estimating ({} mask pixels; coarse stage{})",
        mask.count(),
        if m.no_refine { "" } else { ", then refinement" }
    ));
    let e = est.estimate(&frame, &mask, &reference)?;
    for w in &e.warnings {
        eprintln!("warning: {w}");
    }
    write_json(&a.output, &EstimateRecord::new("", category.name(), &e))?;
    step(&format!(
        "wrote {} (scale {:.3} m, confidence {:.3}, estimate {:.0} ms)",
        a.output.display(),
        e.pose.scale,
        e.confidence,
        e.timings.total_ms
    ));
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
    perturbations: Vec<Perturbation>,
    /// Per perturbation: the baseline's results and the ground truth.
    baseline: Vec<Vec<ObjectResult>>,
    gts: Vec<Vec<GtRecord>>,
    table: &'a TableArgs,
}

/// One object of a frame: its mask, ground truth and id.
struct Target<'a> {
    mask: &'a Mask,
    gt: ObjectPose,
    id: String,
}

impl<'a> Evaluation<'a> {
    fn new(m: &MethodArgs, table: &'a TableArgs) -> Result<Self, CliError> {
        let perturbations =
            parse_perturbations(&table.perturb).map_err(|e| CliError(format!("--perturb: {e}")))?;
        let (ex, label) = backend(m)?;
        let (rows, main_row) = rows(&ex, &label, m, table)?;
        let n = perturbations.len();
        Ok(Self {
            rows,
            main_row,
            perturbations,
            baseline: vec![Vec::new(); n],
            gts: (0..n).map(|_| Vec::new()).collect(),
            table,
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
        reference: &dyn Fn(&Category) -> Result<Mesh, CliError>,
    ) -> Result<(), CliError> {
        let inputs: Vec<(&Mask, &ObjectPose)> = objects.iter().map(|o| (o.mask, &o.gt)).collect();
        for p in 0..self.perturbations.len() {
            let perturbed = self.perturbations[p].apply(frame, &inputs)?;
            for ((mask, gt), o) in perturbed.objects.iter().zip(objects) {
                self.object(p, &perturbed.frame, mask, gt, &o.id, reference)?;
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
        id: &str,
        reference: &dyn Fn(&Category) -> Result<Mesh, CliError>,
    ) -> Result<(), CliError> {
        self.baseline[p].push(match trivial_baseline(frame, mask, &gt.category) {
            Ok(b) => ObjectResult::new(gt, &b, IouMode::Corrected),
            Err(_) => ObjectResult::miss(gt),
        });
        self.gts[p].push(GtRecord::new(id, gt.category.name(), &gt.pose, &gt.extents));
        let dir = self.output_dir(p);
        let mut coarse: Option<PoseEstimate> = None;
        for ri in 0..self.rows.len() {
            self.rows[ri].ensure_reference(&gt.category, reference)?;
            let (main, row) = (&self.rows[0], &self.rows[ri]);
            let result = row.estimate(main, frame, mask, &gt.category, coarse.as_ref());
            let e = self.rows[ri].record(p, id, gt, result);
            if let (true, Some(dir), Some(e)) = (ri == self.main_row, &dir, &e) {
                let record = EstimateRecord::new(id, gt.category.name(), e);
                write_json(&dir.join(format!("{}.json", file_stem(id))), &record)?;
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
    fn finish(self, header: &str) -> Result<(), CliError> {
        eprintln!();
        for p in 0..self.perturbations.len() {
            if let Some(dir) = self.output_dir(p) {
                write_json(&dir.join("gt.json"), &self.gts[p])?;
            }
        }
        for (p, pert) in self.perturbations.iter().enumerate() {
            println!("{header}, {} objects, {pert}\n", self.baseline[p].len());
            print!(
                "{}",
                summary(&self.baseline[p], &self.rows, self.main_row, p)
            );
            if self.table.per_object {
                print!("{}", per_object_lines(&self.rows[self.main_row], p));
            }
            println!();
        }
        if self.perturbations.len() > 1 {
            print!("{}", perturbation_summary(&self));
        }
        if let Some(mb) = peak_rss_mb() {
            println!("peak resident memory: {mb:.0} MB");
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
            })
            .collect();
        ev.frame(&f.frame, &targets, &loader)?;
        progress.tick(i + 1, &f.id);
    }
    let skipped = if skipped > 0 {
        format!(", {skipped} listed objects not evaluated (see the notes above)")
    } else {
        String::new()
    };
    ev.finish(&format!("NOCS {split} ({} frames{skipped})", ds.len()))
}

/// Per-object errors of the main row under perturbation `p`.
fn per_object_lines(main: &Row, p: usize) -> String {
    let mut s = format!("\nper object ({}):\n", main.label);
    let t = main.tally(p).unwrap_or(EMPTY);
    for (id, r) in t.ids.iter().zip(&t.results) {
        let handle = r
            .handle_rot_deg
            .map_or(String::new(), |h| format!("  handle-aware {h:.1} deg"));
        s += &format!(
            "  {id:<24} {:<7} rotation {:>6.1} deg  translation {:>5.1} cm  3D IoU {:.2}{handle}\n",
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
    let Some(end) = seed.checked_add(scenes) else {
        return Err(CliError(format!(
            "--seed {seed} with --scenes {scenes} runs past the largest seed {}; use a smaller --seed",
            u64::MAX
        )));
    };
    let mut ev = Evaluation::new(m, table)?;
    let procedural = |c: &Category| -> Result<Mesh, CliError> { Ok(reference_instance(c, 0)?) };
    let from_dir = reference_dir.map(reference_dir_loader);
    let loader: &dyn Fn(&Category) -> Result<Mesh, CliError> = match &from_dir {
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
    let est = estimator(&ex, m, Coarse::of(m), refinement(m))?;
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
