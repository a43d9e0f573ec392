//! Loads a NOCS-format RGB-D frame and prints, per annotated instance, its
//! category, mask size, valid depth and the metric extent of its depth points.
//!
//! `cargo run --release -p universal6d-examples --example inspect_frame -- ../shared/data/nocs/real_train/scene_1/0000`

use std::process::ExitCode;

use universal6d_core::io::{
    instance_masks, load_depth, load_instance_ids, load_nocs_meta, load_rgb,
};
use universal6d_core::{Aabb, Intrinsics, RgbdFrame};

fn run(prefix: &str) -> Result<(), universal6d_core::CoreError> {
    let color = load_rgb(format!("{prefix}_color.png"))?;
    let depth = load_depth(format!("{prefix}_depth.png"), 0.001)?;
    let ids = load_instance_ids(format!("{prefix}_mask.png"))?;
    let meta = load_nocs_meta(format!("{prefix}_meta.txt"))?;
    let frame = RgbdFrame::new(color, depth, Intrinsics::real275())?;
    let masks = instance_masks(&ids);
    println!(
        "{:>4} {:<8} {:<24} {:>7} {:>7} {:>22}",
        "id", "category", "model", "pixels", "depth", "extent of points (cm)"
    );
    for inst in &meta {
        let Some(mask) = masks.get(&inst.instance_id) else {
            continue;
        };
        let pts = frame.masked_points(mask)?;
        let ext = Aabb::from_points(&pts)
            .map(|b| b.extents() * 100.0)
            .unwrap_or_default();
        println!(
            "{:>4} {:<8} {:<24} {:>7} {:>7} {:>6.1} {:>6.1} {:>6.1}",
            inst.instance_id,
            inst.category.as_ref().map_or("-", |c| c.name()),
            inst.model,
            mask.count(),
            pts.len(),
            ext.x,
            ext.y,
            ext.z
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let Some(prefix) = std::env::args().nth(1) else {
        eprintln!(
            "usage: inspect_frame PREFIX   (reads PREFIX_color.png, _depth.png, _mask.png, _meta.txt)"
        );
        return ExitCode::from(2);
    };
    match run(&prefix) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
