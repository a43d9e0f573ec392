//! Renders the four canonical reference views of a mesh (paper appendix 1.1)
//! and writes, per view, the shaded colour and a false-colour
//! object-coordinate image (NOCS-style: x, y, z in the mesh's bounding box
//! mapped to red, green, blue), plus a contact sheet of all of them.
//!
//! `cargo run --release -p universal6d-examples --example render_views -- MESH [OUT_DIR] [SIZE]`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use universal6d_core::io::{load_mesh, save_rgb};
use universal6d_core::{Image, RgbImage};
use universal6d_render::{CpuRasterizer, Renderer, Rendering, canonical_views};

/// NOCS-style false colour of the object coordinates (background black).
fn coords_image(r: &Rendering, lo: [f64; 3], hi: [f64; 3]) -> RgbImage {
    r.object_coords.map(|o| {
        if o[0].is_nan() {
            return [0, 0, 0];
        }
        std::array::from_fn(|k| {
            let t = (f64::from(o[k]) - lo[k]) / (hi[k] - lo[k]).max(1e-12);
            (t.clamp(0.0, 1.0) * 255.0).round() as u8
        })
    })
}

/// Tiles images of equal size into `cols` columns.
fn contact_sheet(tiles: &[RgbImage], cols: usize) -> RgbImage {
    let (w, h) = tiles.first().map_or((1, 1), |t| t.size());
    let rows = tiles.len().div_ceil(cols);
    Image::from_fn(w * cols as u32, h * rows as u32, |x, y| {
        let (c, r) = ((x / w) as usize, (y / h) as usize);
        tiles
            .get(r * cols + c)
            .and_then(|t| t.get(x % w, y % h))
            .copied()
            .unwrap_or([0, 0, 0])
    })
}

fn run(mesh_path: &Path, out: &Path, size: u32) -> Result<(), Box<dyn std::error::Error>> {
    let mesh = load_mesh(mesh_path)?;
    std::fs::create_dir_all(out)?;
    let b = mesh.aabb().ok_or("the mesh has no finite vertices")?;
    let (lo, hi) = ([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z]);
    let renderer = CpuRasterizer::default();
    let names = ["front", "back", "left", "right"];
    let mut colours = Vec::new();
    let mut coords = Vec::new();
    for (i, view) in canonical_views(&mesh, 4, 20.0, 0.85, size)?
        .iter()
        .enumerate()
    {
        let t = std::time::Instant::now();
        let r = renderer.render(&mesh, &view.pose, &view.intrinsics)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let name = names.get(i).copied().unwrap_or("view");
        save_rgb(&r.color, out.join(format!("{name}_color.png")))?;
        let c = coords_image(&r, lo, hi);
        save_rgb(&c, out.join(format!("{name}_coords.png")))?;
        println!(
            "{name:>5}: azimuth {:>5.1} deg, {} px covered, {ms:.1} ms",
            view.azimuth_deg,
            r.mask.count()
        );
        colours.push(r.color);
        coords.push(c);
    }
    colours.extend(coords);
    let sheet = out.join("views.png");
    save_rgb(&contact_sheet(&colours, 4), &sheet)?;
    println!(
        "wrote {} (top: colour, bottom: object coordinates)",
        sheet.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(mesh) = args.first() else {
        eprintln!("usage: render_views MESH [OUT_DIR] [SIZE]   (MESH: .obj, .ply, .gltf or .glb)");
        return ExitCode::from(2);
    };
    let out = PathBuf::from(args.get(1).map_or("out/views", String::as_str));
    let size = match args.get(2).map(|s| s.parse::<u32>()) {
        None => 256,
        Some(Ok(s)) if s > 0 => s,
        Some(_) => {
            eprintln!("error: SIZE must be a positive integer");
            return ExitCode::from(2);
        }
    };
    match run(Path::new(mesh), &out, size) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
