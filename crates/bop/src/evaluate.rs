//! Running methods over a BOP split: every target instance (at least
//! [`MIN_VISIB_FRACT`] visible) is given to each method with its visible
//! mask and the model, and its estimate scored with the three BOP19
//! errors; each method's estimates become the rows of a results CSV (the
//! time of an image is the sum of its estimates' times). Any estimator
//! plugs in as a closure, so the loop is the same for the trivial baseline
//! and for the pipeline.

use std::collections::BTreeMap;

use universal6d_core::{Category, Mask, Mesh, Sim3};

use crate::metrics::{PoseErrors, model_points, symmetries};
use crate::{
    BopDataset, BopError, BopImage, BopScene, GtInstance, MIN_VISIB_FRACT, ResultRow, Target,
};

/// One instance to estimate.
#[derive(Debug)]
pub struct Query<'a> {
    /// The image (colour, depth, intrinsics, ground truth).
    pub image: &'a BopImage,
    /// The instance's ground truth (what the estimate is scored against).
    pub gt: &'a GtInstance,
    /// Its visible mask.
    pub mask: &'a Mask,
    /// Its category (`universal6d_objects.json`), or `obj_<id>`.
    pub category: &'a Category,
    /// The model the metrics use (metres).
    pub model: &'a Mesh,
}

/// A method's estimate of one instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Guess {
    /// Model to camera, rigid, metres.
    pub pose: Sim3,
    /// Confidence (the CSV's `score`).
    pub score: f64,
    /// Milliseconds spent.
    pub ms: f64,
}

/// What one method produced.
#[derive(Debug, Clone, Default)]
#[non_exhaustive]
pub struct MethodResult {
    /// Per evaluated instance, in order: the errors, `None` when the
    /// method gave no estimate.
    pub errors: Vec<Option<PoseErrors>>,
    /// The milliseconds of each estimate given.
    pub ms: Vec<f64>,
    /// The results CSV's rows.
    pub rows: Vec<ResultRow>,
}

/// The evaluation of some methods on a split.
#[derive(Debug, Clone, Default)]
#[non_exhaustive]
pub struct Evaluation {
    /// Per evaluated instance, its category name.
    pub categories: Vec<String>,
    /// One per method, in the order given.
    pub methods: Vec<MethodResult>,
    /// Target instances under [`MIN_VISIB_FRACT`] visible, not evaluated.
    pub skipped: usize,
}

/// A method: an estimate, `None` when it has none, or an error that stops
/// the run.
pub type Method<'a, E> = dyn FnMut(&Query<'_>) -> Result<Option<Guess>, E> + 'a;

/// The models of the metrics kept at once.
const MODEL_CACHE: usize = 32;

struct Scored {
    mesh: Mesh,
    pts: Vec<nalgebra::Point3<f64>>,
    syms: Vec<Sim3>,
    diameter: f64,
}

/// Runs `methods` on every target (see the module docs); `progress` is
/// told `(images done, images)`.
///
/// # Errors
/// Reading errors ([`BopError`], converted) and the methods' own errors.
pub fn evaluate<E: From<BopError>>(
    ds: &BopDataset,
    targets: &[Target],
    methods: &mut [&mut Method<'_, E>],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Evaluation, E> {
    let categories = crate::object_categories(ds.root())?;
    let mut images: BTreeMap<(u32, u32), Vec<Target>> = BTreeMap::new();
    for t in targets {
        images.entry((t.scene_id, t.im_id)).or_default().push(*t);
    }
    let mut out = Evaluation {
        methods: vec![MethodResult::default(); methods.len()],
        ..Evaluation::default()
    };
    let mut cache: BTreeMap<u32, Scored> = BTreeMap::new();
    let mut scene: Option<BopScene> = None;
    for (done, ((scene_id, im_id), ts)) in images.iter().enumerate() {
        // Images come sorted by scene: each scene's files are read once.
        if scene.as_ref().is_none_or(|s| s.id() != *scene_id) {
            scene = Some(ds.scene(*scene_id)?);
        }
        let Some(current) = &scene else { continue };
        let im = current.image(*im_id)?;
        let k = *im.frame.intrinsics();
        let first_row: Vec<usize> = out.methods.iter().map(|m| m.rows.len()).collect();
        let mut image_ms = vec![0.0; methods.len()];
        for t in ts {
            let instances = im
                .gts
                .iter()
                .filter(|g| g.obj_id == t.obj_id)
                .take(t.inst_count as usize);
            for g in instances {
                if g.visib_fract < MIN_VISIB_FRACT {
                    out.skipped += 1;
                    continue;
                }
                if !cache.contains_key(&t.obj_id) {
                    if cache.len() >= MODEL_CACHE {
                        cache.clear();
                    }
                    let info = ds
                        .models()
                        .get(&t.obj_id)
                        .ok_or_else(|| BopError::Missing {
                            path: ds.root().join("models").join("models_info.json"),
                            hint: format!("no entry for object {}", t.obj_id),
                        })?;
                    let mesh = ds.eval_model(t.obj_id)?;
                    let scored = Scored {
                        pts: model_points(&mesh),
                        syms: symmetries(info),
                        diameter: info.diameter,
                        mesh,
                    };
                    cache.insert(t.obj_id, scored);
                }
                let Some(model) = cache.get(&t.obj_id) else {
                    continue;
                };
                let category = categories
                    .get(&t.obj_id)
                    .cloned()
                    .unwrap_or_else(|| Category::Other(format!("obj_{:06}", t.obj_id)));
                let mask = im.mask_visib(g.gt_index)?;
                let query = Query {
                    image: &im,
                    gt: g,
                    mask: &mask,
                    category: &category,
                    model: &model.mesh,
                };
                for (i, method) in methods.iter_mut().enumerate() {
                    let guess = method(&query)?;
                    let r = &mut out.methods[i];
                    match guess {
                        Some(guess) => {
                            r.errors.push(Some(PoseErrors::new(
                                &guess.pose,
                                &g.pose,
                                &model.mesh,
                                &model.pts,
                                &model.syms,
                                model.diameter,
                                im.frame.depth(),
                                &k,
                            )?));
                            r.ms.push(guess.ms);
                            image_ms[i] += guess.ms;
                            r.rows.push(ResultRow {
                                scene_id: *scene_id,
                                im_id: *im_id,
                                obj_id: t.obj_id,
                                score: guess.score,
                                pose: guess.pose,
                                time_s: 0.0,
                            });
                        }
                        None => r.errors.push(None),
                    }
                }
                out.categories.push(category.name().to_string());
            }
        }
        for (i, r) in out.methods.iter_mut().enumerate() {
            for row in &mut r.rows[first_row[i]..] {
                row.time_s = image_ms[i] / 1e3;
            }
        }
        progress(done + 1, images.len());
    }
    Ok(out)
}
