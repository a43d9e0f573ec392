//! Why did the estimator choose that pose? Runs the coarse stage on every
//! object of a generated scene (or of a NOCS frame), optionally perturbed,
//! and prints each pose hypothesis with its render-and-compare terms and
//! its error against the ground truth.
//!
//! ```text
//! cargo run --release -p universal6d-examples --features onnx --example explain -- synthetic 7 roll=90
//! cargo run --release -p universal6d-examples --features onnx --example explain -- \
//!     nocs ../shared/data/nocs real_train ../shared/data/reference/wild6d occlude=0.35
//! ```
//!
//! Without the `onnx` feature (or without provisioned models) it uses the
//! classical descriptor.
//!
//! With `EXPLAIN_DUMP=DIR`, it also writes `DIR/<object>.png` for each
//! object: the frame around the target, once with the chosen hypothesis and
//! once with the one nearest the ground truth, rendered over the target
//! mask (yellow: both, green: the mask only, red: the rendering only).

use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use universal6d_core::{Category, Mask, Mesh, RgbdFrame};
use universal6d_eval::{NocsDataset, ObjectPose, Perturbation, pose_errors};
use universal6d_features2d::{DenseDescriptor, FeatureExtractor};
use universal6d_pipeline::Estimator;
use universal6d_synth::{SceneConfig, generate, reference_instance};

fn extractor() -> Arc<dyn FeatureExtractor> {
    #[cfg(feature = "onnx")]
    if let Ok(v) =
        universal6d_features2d::OnnxVit::new(universal6d_features2d::OnnxVitConfig::dinov2(9, 224))
    {
        return Arc::new(v);
    }
    eprintln!("note: using the classical descriptor (no DINOv2)");
    Arc::new(DenseDescriptor::default())
}

fn explain(
    est: &Estimator,
    frame: &RgbdFrame,
    objects: &[(Mask, ObjectPose, String)],
    reference: &dyn Fn(&Category) -> Result<Mesh, String>,
) -> Result<(), String> {
    for (mask, gt, id) in objects {
        let mesh = reference(&gt.category)?;
        let model = est
            .reference(mesh, gt.category.clone())
            .map_err(|e| e.to_string())?;
        let e = match est.estimate_coarse(frame, mask, &model) {
            Ok(e) => e,
            Err(err) => {
                println!("{id} {}: failed: {err}", gt.category);
                continue;
            }
        };
        let full = |p: &ObjectPose| {
            pose_errors(
                &ObjectPose {
                    handle_visible: true,
                    ..gt.clone()
                },
                p,
            )
            .0
        };
        let sym = |p: &ObjectPose| {
            pose_errors(
                &ObjectPose {
                    handle_visible: false,
                    ..gt.clone()
                },
                p,
            )
            .0
        };
        println!(
            "{id} {} (handle visible {}): upright roll {:?}, plane {}, winner upright on it {}, warnings {:?}",
            gt.category,
            gt.handle_visible,
            e.upright_roll_deg.map(|r| r.round()),
            e.support_plane,
            e.upright_axis.is_some(),
            e.warnings
        );
        println!(
            "  {:<28} {:>6} {:>6} {:>6} {:>6} {:>7} {:>7} {:>7} {:>6} {:>6}",
            "hypothesis", "iou", "depth", "feat", "up", "score", "full°", "sym°", "cm", "s/gt"
        );
        if let Ok(dir) = std::env::var("EXPLAIN_DUMP") {
            let nearest = (0..e.hypotheses.len())
                .min_by(|&a, &b| {
                    let err = |i: usize| {
                        full(&ObjectPose::new(
                            gt.category.clone(),
                            e.hypotheses[i].pose,
                            e.extents,
                        ))
                    };
                    err(a).total_cmp(&err(b))
                })
                .unwrap_or(e.chosen);
            let poses = [e.hypotheses[e.chosen].pose, e.hypotheses[nearest].pose];
            let img = overlay(frame, mask, &model.mesh, &poses)?;
            let path = Path::new(&dir).join(format!("{id}.png"));
            universal6d_core::io::save_rgb(&img, &path).map_err(|e| e.to_string())?;
        }
        for (i, h) in e.hypotheses.iter().enumerate() {
            let p = ObjectPose::new(gt.category.clone(), h.pose, e.extents);
            let c = h.compare;
            let f =
                |g: fn(&universal6d_pipeline::CompareScore) -> f64| c.map_or(f64::NAN, |c| g(&c));
            println!(
                "{} {:<28} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>7.4} {:>7.1} {:>7.1} {:>6.1} {:>6.2}",
                if i == e.chosen { "*" } else { " " },
                format!("{:?}", h.source),
                f(|c| c.iou),
                f(|c| c.depth_agreement),
                f(|c| c.feature_agreement),
                f(|c| c.upright),
                f(|c| c.score()),
                full(&p),
                sym(&p),
                (h.pose.translation - gt.pose.translation).norm() * 100.0,
                h.pose.scale * e.extents.norm() / (gt.pose.scale * gt.extents.norm())
            );
        }
    }
    Ok(())
}

/// The frame around `mask`, once per pose, with the mesh rendered at the
/// pose over the mask (yellow: both, green: mask only, red: render only).
fn overlay(
    frame: &RgbdFrame,
    mask: &Mask,
    mesh: &Mesh,
    poses: &[universal6d_core::Sim3],
) -> Result<universal6d_core::RgbImage, String> {
    use universal6d_render::{CpuRasterizer, Renderer};
    let (u0, v0, u1, v1) = mask.bounding_box().ok_or("empty mask")?;
    let pad = (u1 - u0).max(v1 - v0) / 4 + 4;
    let (w, h) = mask.size();
    let (x0, y0) = (u0.saturating_sub(pad), v0.saturating_sub(pad));
    let (x1, y1) = ((u1 + pad).min(w - 1), (v1 + pad).min(h - 1));
    let (cw, ch) = (x1 - x0 + 1, y1 - y0 + 1);
    let renders = poses
        .iter()
        .map(|p| CpuRasterizer::default().render(mesh, p, frame.intrinsics()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let n = renders.len() as u32;
    Ok(universal6d_core::RgbImage::from_fn(
        cw * n + 4 * (n - 1),
        ch,
        |x, y| {
            let (k, xx) = ((x / (cw + 4)) as usize, x % (cw + 4));
            if xx >= cw {
                return [255, 255, 255];
            }
            let (u, v) = (x0 + xx, y0 + y);
            let c = frame.color().get(u, v).copied().unwrap_or([0, 0, 0]);
            let m = mask.get(u, v).copied().unwrap_or(false);
            let r = renders[k].mask.get(u, v).copied().unwrap_or(false);
            let tint = match (m, r) {
                (true, true) => Some([255u8, 255, 0]),
                (true, false) => Some([0, 255, 0]),
                (false, true) => Some([255, 0, 0]),
                (false, false) => None,
            };
            tint.map_or(c.map(|a| a / 2), |t| {
                [0, 1, 2].map(|i| ((u16::from(c[i]) + 2 * u16::from(t[i])) / 3) as u8)
            })
        },
    ))
}

fn run(args: &[String]) -> Result<(), String> {
    let est = Estimator::builder()
        .extractor(extractor())
        .build()
        .map_err(|e| e.to_string())?;
    let perturb = |s: Option<&String>| -> Result<Perturbation, String> {
        s.map_or(Ok(Perturbation::None), |s| {
            s.parse().map_err(|e| format!("{e}"))
        })
    };
    match args.first().map(String::as_str) {
        Some("synthetic") => {
            let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).ok_or("synthetic SEED [perturbation]")?;
            let p = perturb(args.get(2))?;
            let scene = generate(seed, &SceneConfig::default()).map_err(|e| e.to_string())?;
            let gts: Vec<ObjectPose> = scene
                .objects
                .iter()
                .map(|o| ObjectPose { handle_visible: o.handle_visible, ..ObjectPose::new(o.category.clone(), o.pose, o.extents) })
                .collect();
            let inputs: Vec<(&Mask, &ObjectPose)> = scene.objects.iter().map(|o| &o.mask).zip(&gts).collect();
            let out = p.apply(&scene.frame, &inputs).map_err(|e| e.to_string())?;
            let objects: Vec<(Mask, ObjectPose, String)> = out
                .objects
                .into_iter()
                .zip(&scene.objects)
                .map(|((m, g), o)| (m, g, o.id.clone()))
                .collect();
            explain(&est, &out.frame, &objects, &|c| reference_instance(c, 0).map_err(|e| e.to_string()))
        }
        Some("nocs") => {
            let [root, split, refs] = [1, 2, 3].map(|i| args.get(i).cloned().unwrap_or_default());
            let p = perturb(args.get(4))?;
            let ds = NocsDataset::open(Path::new(&root), &split).map_err(|e| e.to_string())?;
            for i in 0..ds.len() {
                let f = ds.frame(i).map_err(|e| e.to_string())?;
                let inputs: Vec<(&Mask, &ObjectPose)> = f.objects.iter().map(|o| (&o.mask, &o.gt)).collect();
                let out = p.apply(&f.frame, &inputs).map_err(|e| e.to_string())?;
                let objects: Vec<(Mask, ObjectPose, String)> = out
                    .objects
                    .into_iter()
                    .zip(&f.objects)
                    .map(|((m, g), o)| (m, g, format!("{}_{}", f.id, o.instance_id)))
                    .collect();
                let load = |c: &Category| -> Result<Mesh, String> {
                    let path = Path::new(&refs).join(format!("{}.obj", c.name()));
                    let mesh = universal6d_core::io::load_mesh(&path).map_err(|e| e.to_string())?;
                    Ok(mesh.normalized().map_err(|e| e.to_string())?.0)
                };
                explain(&est, &out.frame, &objects, &load)?;
            }
            Ok(())
        }
        _ => Err("usage: explain synthetic SEED [perturbation] | explain nocs ROOT SPLIT REFERENCE_DIR [perturbation]".into()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
