//! Every object of a NOCS-layout frame, estimated with `universal6d-pipeline`
//! alone: `Estimator::dinov2()` (DINOv2 provisioned on first use), one
//! reference per category, and a check that each estimate is where the
//! depth says the object is (within its own size of the observed surface).
//!
//! ```sh
//! cargo run --release -p universal6d-examples --features onnx --example estimate
//! # another frame and other references:
//! cargo run --release -p universal6d-examples --features onnx --example estimate -- \
//!     ../shared/data/nocs/real_train/scene_1/0000 ../shared/data/reference/wild6d
//! # only the first 2 objects (CI runs an unoptimised build):
//! cargo run --release -p universal6d-examples --features onnx --example estimate -- \
//!     ../shared/data/nocs/real_train/scene_1/0000 ../shared/data/reference/wild6d 2
//! ```
//!
//! `tests/embed` builds this same file outside the workspace (CI runs it).
//! Exit code 0 when every object was estimated where its depth is, 1
//! otherwise, 2 on an error.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use universal6d_pipeline::{Estimator, Intrinsics, ReferenceModel, RgbdFrame, io};

fn data_root() -> PathBuf {
    std::env::var_os("UNIVERSAL6D_DATA")
        .map_or_else(|| PathBuf::from("../shared/data"), PathBuf::from)
}

fn run() -> Result<bool, Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let prefix = args.next().map_or_else(
        || data_root().join("nocs/real_train/scene_1/0000"),
        PathBuf::from,
    );
    let references = args
        .next()
        .map_or_else(|| data_root().join("reference/wild6d"), PathBuf::from);
    let max_objects = match args.next() {
        Some(n) => n
            .parse::<usize>()
            .map_err(|e| format!("the third argument (most objects) {n:?}: {e}"))?,
        None => usize::MAX,
    };
    let file = |s: &str| PathBuf::from(format!("{}_{s}", prefix.display()));

    let estimator = Estimator::dinov2()?;
    eprintln!("features: {}", estimator.feature_name());
    let frame = RgbdFrame::new(
        io::load_rgb(file("color.png"))?,
        io::load_depth(file("depth.png"), 0.001)?,
        Intrinsics::real275(),
    )?;
    let ids = io::load_instance_ids(file("mask.png"))?;
    let mut models: BTreeMap<String, ReferenceModel> = BTreeMap::new();
    let mut all_good = true;
    let mut estimated = 0;
    for inst in io::load_nocs_meta(file("meta.txt"))? {
        if estimated == max_objects {
            break;
        }
        let Some(category) = inst.category else {
            continue;
        };
        let mask = ids.map(|id| *id == inst.instance_id);
        if mask.count() == 0 {
            continue;
        }
        if !models.contains_key(category.name()) {
            let mesh = io::load_mesh(references.join(format!("{}.obj", category.name())))?;
            models.insert(
                category.name().into(),
                estimator.reference(mesh, category.clone())?,
            );
        }
        let reference = &models[category.name()];
        let e = estimator.estimate(&frame, &mask, reference)?;
        estimated += 1;
        // The box centre must lie within the box's own size of the observed
        // surface (its median depth; in front of it for a bowl seen from
        // above, behind it for a can).
        let mut depths = frame.masked_depths(&mask)?;
        depths.sort_by(f32::total_cmp);
        let median = depths
            .get(depths.len() / 2)
            .map_or(f64::NAN, |d| f64::from(*d));
        let size = e.extents * e.pose.scale;
        let z = e.pose.translation.z;
        let good = (z - median).abs() < size.max() && size.max() > 0.02 && size.max() < 1.0;
        all_good &= good;
        println!(
            "{:<7} instance {:>2}: t = ({:+.3}, {:+.3}, {:+.3}) m, size {:.3} x {:.3} x {:.3} m, \
             median depth {median:.3} m{}{}",
            category.name(),
            inst.instance_id,
            e.pose.translation.x,
            e.pose.translation.y,
            z,
            size.x,
            size.y,
            size.z,
            if good {
                ""
            } else {
                "  <- not where the depth is"
            },
            if e.warnings.is_empty() {
                String::new()
            } else {
                format!(
                    "  warnings: {:?}",
                    e.warnings
                        .iter()
                        .map(ToString::to_string)
                        .collect::<Vec<_>>()
                )
            }
        );
    }
    Ok(all_good && !models.is_empty())
}

fn main() -> ExitCode {
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
