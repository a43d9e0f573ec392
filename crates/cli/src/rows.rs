//! The backend, the estimator configurations of a table (its rows) and
//! what each row recorded.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use universal6d_core::io::load_mesh;
use universal6d_core::{Category, Mask, Mesh, RgbdFrame};
use universal6d_eval::{IouMode, ObjectPose, ObjectResult};
use universal6d_features2d::FeatureExtractor;
use universal6d_features3d::Fpfh;
use universal6d_pipeline::{
    AlignSource, Backend, Estimator, EstimatorConfig, ForwardUnit, Gnc, HypothesisConfig,
    PoseEstimate, PoseRefiner, Provision, RansacUmeyama, ReferenceModel, RefinementSetup, Refiner,
    ScaledIcp, Timings, UprightConfig, choose_backend,
};

use crate::{Align, CliError, Features, MethodArgs, RefinerChoice, SolverChoice, TableArgs};

/// The 2D feature backend and its label: DINOv2, provisioned on first use
/// (progress on stderr), unless `--features descriptor`; the descriptor only
/// when provisioning is impossible, with the reason and the fix.
pub(crate) fn backend(m: &MethodArgs) -> Result<(Arc<dyn FeatureExtractor>, String), CliError> {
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
pub(crate) struct Coarse {
    pub(crate) iterations: usize,
    pub(crate) hypotheses: HypothesisConfig,
    pub(crate) upright: UprightConfig,
}

impl Coarse {
    /// The configuration the command line asks for.
    pub(crate) fn of(m: &MethodArgs) -> Self {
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

pub(crate) fn estimator(
    ex: &Arc<dyn FeatureExtractor>,
    m: &MethodArgs,
    c: Coarse,
    refine: Option<Refinement>,
) -> Result<Estimator, CliError> {
    let mut config = EstimatorConfig::default();
    config.iterations = c.iterations;
    config.hypotheses = c.hypotheses;
    if let Some(n) = m.feature_views {
        config.hypotheses.feature_views = n;
    }
    config.upright = c.upright;
    config.ransac.seed = m.ransac_seed;
    config.max_depth_m = m.max_depth_m;
    config.reiterate_views = m.reiterate_views;
    config.max_reference_triangles = m.max_reference_triangles;
    config.known_scale = m.known_scale;
    let ransac = config.ransac;
    let mut b = Estimator::builder().extractor(ex.clone()).config(config);
    match m.solver {
        SolverChoice::Ransac => {}
        SolverChoice::Gnc => {
            let mut g = Gnc::default();
            g.threshold = ransac.threshold;
            g.rigid = m.known_scale;
            b = b.solver(Arc::new(g));
        }
        SolverChoice::GncWarm => {
            let start = if m.known_scale {
                RansacUmeyama::rigid(ransac)
            } else {
                RansacUmeyama::new(ransac)
            };
            let mut g = Gnc::warm_started(Arc::new(start));
            g.threshold = ransac.threshold;
            g.rigid = m.known_scale;
            b = b.solver(Arc::new(g));
        }
    }
    if let Some(r) = refine {
        b = b.refinement(r.setup).refiner(r.refiner);
    }
    Ok(b.build()?)
}

/// A refinement step: how the target is prepared and which refiner runs.
#[derive(Clone)]
pub(crate) struct Refinement {
    pub(crate) setup: RefinementSetup,
    pub(crate) refiner: Arc<dyn PoseRefiner>,
}

impl Refinement {
    /// The Adam refinement of 3.3 with `setup`.
    fn adam(setup: RefinementSetup) -> Result<Self, CliError> {
        Ok(Self {
            refiner: Arc::new(Refiner::new(setup.config)?),
            setup,
        })
    }

    /// The scaled-ICP baseline (20 rounds; no alignment features, every
    /// target point used, free rotation).
    fn icp() -> Self {
        let mut setup = RefinementSetup::default();
        setup.align = AlignSource::None;
        setup.occlusion_aware = false;
        setup.keep_upright = false;
        Self {
            setup,
            refiner: Arc::new(ScaledIcp::default()),
        }
    }
}

/// A reference mesh, checked to have an extent (the estimator normalises it
/// to the NOCS frame itself).
pub(crate) fn load_reference(path: &Path) -> Result<Mesh, CliError> {
    let mesh = load_mesh(path)?;
    if !mesh.aabb().is_some_and(|b| b.diagonal() > 0.0) {
        return Err(CliError(format!(
            "{}: the mesh has no extent (all vertices at one point); a reference mesh needs a shape",
            path.display()
        )));
    }
    Ok(mesh)
}

/// Loads a reference mesh: of the category, or (for instance references)
/// the one named by the key.
pub(crate) type Loader<'a> = dyn Fn(&Category, &str) -> Result<Mesh, CliError> + 'a;

/// One configuration of the method and what it produced. A coarse row owns
/// an estimator and its reference models; a row built on the main coarse
/// estimate (`Post`) uses the main row's, which are the same.
pub(crate) struct Row {
    pub(crate) label: String,
    pub(crate) kind: Kind,
    pub(crate) references: BTreeMap<String, ReferenceModel>,
    /// One tally per perturbation.
    pub(crate) tallies: Vec<Tally>,
}

/// What one row produced under one perturbation.
#[derive(Default)]
pub(crate) struct Tally {
    pub(crate) results: Vec<ObjectResult>,
    pub(crate) timings: Vec<Timings>,
    pub(crate) failures: usize,
    pub(crate) ids: Vec<String>,
}

/// A coarse configuration, or a step on top of the main coarse estimate.
pub(crate) enum Kind {
    Coarse(Box<Estimator>),
    Post(Box<Refinement>),
}

impl Row {
    pub(crate) fn new(label: String, kind: Kind) -> Self {
        Self {
            label,
            kind,
            references: BTreeMap::new(),
            tallies: Vec::new(),
        }
    }

    /// Builds the reference model `key` (a category's, or an instance's
    /// own) on first use (coarse rows).
    pub(crate) fn ensure_reference(
        &mut self,
        key: &str,
        category: &Category,
        load: &Loader<'_>,
    ) -> Result<(), CliError> {
        if let Kind::Coarse(estimator) = &self.kind
            && !self.references.contains_key(key)
        {
            let model = estimator.reference(load(category, key)?, category.clone())?;
            self.references.insert(key.to_string(), model);
        }
        Ok(())
    }

    /// The estimator and reference model of a coarse row.
    pub(crate) fn model(&self, key: &str) -> Result<(&Estimator, &ReferenceModel), CliError> {
        match (&self.kind, self.references.get(key)) {
            (Kind::Coarse(e), Some(model)) => Ok((e, model)),
            _ => Err(CliError(format!("no reference model {key}"))),
        }
    }

    /// This row's estimate of one object. `main` is the main coarse row
    /// and `coarse` its estimate (for the rows built on it).
    pub(crate) fn estimate(
        &self,
        main: &Row,
        frame: &RgbdFrame,
        mask: &Mask,
        key: &str,
        coarse: Option<&PoseEstimate>,
    ) -> Result<PoseEstimate, CliError> {
        let post = match &self.kind {
            Kind::Coarse(_) => {
                let (estimator, model) = self.model(key)?;
                return Ok(estimator.estimate(frame, mask, model)?);
            }
            Kind::Post(post) => post,
        };
        let (estimator, model) = main.model(key)?;
        let coarse = coarse.ok_or_else(|| CliError("the coarse estimate failed".into()))?;
        let Refinement { setup, refiner } = post.as_ref();
        Ok(estimator.refine_with(frame, mask, model, coarse, setup, refiner.as_ref())?)
    }

    /// Records one estimate under perturbation `p` (a failure counts as a
    /// miss in every column).
    pub(crate) fn record(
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
                eprintln!(
                    "\nwarning: {label} failed on {} {id}: {}",
                    gt.category, err.0
                );
                t.failures += 1;
                t.results.push(ObjectResult::miss(gt));
                None
            }
        }
    }

    /// One forward of this row's feature backends (a coarse row's own; a
    /// row built on the main coarse estimate has none).
    pub(crate) fn forward_unit(&self) -> Result<ForwardUnit, CliError> {
        match &self.kind {
            Kind::Coarse(e) => Ok(e.forward_unit(5)?),
            Kind::Post(_) => Err(CliError(format!(
                "row {} has no feature backend to time",
                self.label
            ))),
        }
    }

    /// The tally of perturbation `p` (empty when nothing was recorded).
    pub(crate) fn tally(&self, p: usize) -> Option<&Tally> {
        self.tallies.get(p)
    }
}

/// The refinement of the command line (`--refiner`, `--align`; none with
/// `--no-refine` or `--refiner none`).
pub(crate) fn refinement(m: &MethodArgs) -> Result<Option<Refinement>, CliError> {
    if m.no_refine {
        return Ok(None);
    }
    match m.refiner() {
        RefinerChoice::None => Ok(None),
        RefinerChoice::Icp => Ok(Some(Refinement::icp())),
        RefinerChoice::Adam => {
            let mut setup = RefinementSetup::default();
            setup.align = match m.align {
                Align::Fpfh => AlignSource::Fpfh(Fpfh::default()),
                Align::Lifted2d => AlignSource::Lifted2d,
                Align::None => AlignSource::None,
            };
            setup.config.silhouette_triangles = m.silhouette_triangles;
            setup.config.steps = m.refine_steps;
            Refinement::adam(setup).map(Some)
        }
    }
}

/// The rows: the main coarse configuration first, then (with `ablation`)
/// the other coarse configurations, then the rows built on the main coarse
/// estimate (scaled ICP and the refinement variants). Returns the rows and
/// the index of the main row (the full method).
pub(crate) fn rows(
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
            "{label}, {} it.{hyp}{}{}{}",
            c.iterations,
            if c.upright.enabled {
                ", upright roll"
            } else {
                ""
            },
            match m.solver {
                SolverChoice::Ransac => "",
                SolverChoice::Gnc => ", GNC-TLS",
                SolverChoice::GncWarm => ", GNC-TLS from RANSAC",
            },
            if m.known_scale { ", known scale" } else { "" }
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
        let mut turns = first;
        turns.flips = true;
        turns.upright = true;
        turns.expand_top = true;
        let mut visible = turns;
        visible.visible_iou = true;
        // Until the last step the feature term counts fully, as it did
        // when those steps were made.
        let mut two_rings = HypothesisConfig::default();
        two_rings.upright_refit = false;
        let mut plain = two_rings;
        plain.feature_exponent = 1.0;
        plain.feature_views = 0;
        let mut sqrt = two_rings;
        sqrt.feature_views = 0;
        let mut one_ring = two_rings;
        one_ring.feature_upper_elevation_deg = None;
        let mut best4 = plain;
        best4.local_fit = 4;
        best4.two_sided_fit = false;
        best4.visible_fit = false;
        best4.upright_fit = false;
        best4.size_refit = false;
        let mut one_sided = plain;
        one_sided.two_sided_fit = false;
        one_sided.visible_fit = false;
        one_sided.upright_fit = false;
        one_sided.size_refit = false;
        let mut two_sided = plain;
        two_sided.visible_fit = false;
        two_sided.upright_fit = false;
        two_sided.size_refit = false;
        let mut visible_fit = plain;
        visible_fit.size_refit = false;
        let mut upright_fit = HypothesisConfig::default();
        upright_fit.upright_fit = true;
        let steps = [
            (
                first,
                UprightConfig::OFF,
                "first release (spins, no upright roll)",
            ),
            (first, UprightConfig::default(), "+ upright roll"),
            (
                turns,
                UprightConfig::default(),
                "+ flip and upright hypotheses, upright prior",
            ),
            (visible, UprightConfig::default(), "+ occlusion-aware IoU"),
            (
                best4,
                UprightConfig::default(),
                "+ feature agreement, local fit of the 4 best",
            ),
            (
                one_sided,
                UprightConfig::default(),
                "+ local fit of every hypothesis",
            ),
            (two_sided, UprightConfig::default(), "+ two-sided local fit"),
            (
                visible_fit,
                UprightConfig::default(),
                "+ occlusion-aware local fit",
            ),
            (
                plain,
                UprightConfig::default(),
                "+ the winner refitted at the target's size",
            ),
            (
                sqrt,
                UprightConfig::default(),
                "+ the feature term weighed by its square root",
            ),
            (
                one_ring,
                UprightConfig::default(),
                "+ the feature term read from 8 reference views",
            ),
            (
                two_rings,
                UprightConfig::default(),
                "+ and from 8 more at 50° elevation",
            ),
            (
                HypothesisConfig::default(),
                UprightConfig::default(),
                "+ upright hypotheses also fitted upright at the target's size (default)",
            ),
            (
                upright_fit,
                UprightConfig::default(),
                "+ upright hypotheses fitted about the plane's normal (off by default)",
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
    let mut post: Vec<(String, Refinement)> = Vec::new();
    if table.ablation || table.refine_ablation {
        post.push((format!("{base} + scaled ICP"), Refinement::icp()));
        let mut full = RefinementSetup::default();
        full.config.silhouette_triangles = m.silhouette_triangles;
        full.config.steps = m.refine_steps;
        let mut no_align = full.clone();
        no_align.align = AlignSource::None;
        post.push((
            format!("{base} + refinement w/o L_g"),
            Refinement::adam(no_align)?,
        ));
        let mut no_deform = full.clone();
        no_deform.config.deform = false;
        post.push((
            format!("{base} + refinement w/o deformation"),
            Refinement::adam(no_deform)?,
        ));
        let mut tilting = full.clone();
        tilting.keep_upright = false;
        post.push((
            format!("{base} + refinement w/o keeping upright winners upright"),
            Refinement::adam(tilting)?,
        ));
        let mut lifted = full.clone();
        lifted.align = AlignSource::Lifted2d;
        post.push((
            format!("{base} + refinement, L_g on lifted 2D features"),
            Refinement::adam(lifted)?,
        ));
    }
    let mut main_row = 0;
    if let Some(r) = refinement(m)? {
        let what = match (r.refiner.name(), &r.setup.align) {
            ("icp", _) if m.known_scale => "ICP (rigid: known scale)".to_string(),
            ("icp", _) => "scaled ICP".to_string(),
            (name, AlignSource::Lifted2d) => {
                format!("refinement ({name}, L_g on lifted 2D features)")
            }
            (name, AlignSource::None) => format!("refinement ({name}, w/o L_g)"),
            (name, _) => format!("refinement ({name}, L_g on FPFH)"),
        };
        post.push((format!("{base} + {what}, full"), r));
        main_row = rows.len() + post.len() - 1;
    }
    for (label, p) in post {
        rows.push(Row::new(label, Kind::Post(Box::new(p))));
    }
    Ok((rows, main_row))
}
