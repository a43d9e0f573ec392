//! Generates one synthetic benchmark scene and writes its colour image, its
//! depth (as grey) and its perturbed masks (as false colour) side by side.
//!
//! `cargo run --release -p universal6d-examples --example synthetic_scene -- 7 out/scene7.png`

use universal6d_core::RgbImage;
use universal6d_core::io::save_rgb;
use universal6d_synth::{SceneConfig, generate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().as_deref().unwrap_or("0").parse()?;
    let out = args.next().unwrap_or_else(|| "scene.png".into());
    let scene = generate(seed, &SceneConfig::default())?;
    let (w, h) = scene.frame.color().size();
    let depth = scene.frame.depth();
    let palette = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
    ];
    let img = RgbImage::from_fn(w * 3, h, |u, v| {
        let (panel, x) = (u / w, u % w);
        match panel {
            0 => *scene.frame.color().get(x, v).unwrap_or(&[0; 3]),
            1 => {
                let d = depth.get(x, v).copied().unwrap_or(0.0);
                let g = if d > 0.0 {
                    (255.0 * (1.5 - d).clamp(0.0, 1.0)) as u8
                } else {
                    0
                };
                [g; 3]
            }
            _ => scene
                .objects
                .iter()
                .enumerate()
                .find(|(_, o)| o.mask.get(x, v).copied().unwrap_or(false))
                .map_or([0; 3], |(i, _)| palette[i % palette.len()]),
        }
    });
    if let Some(dir) = std::path::Path::new(&out).parent() {
        std::fs::create_dir_all(dir)?;
    }
    save_rgb(&img, &out)?;
    println!(
        "seed {seed}: elevation {:.0} deg, roll {:.0} deg",
        scene.camera.0, scene.camera.1
    );
    for o in &scene.objects {
        println!(
            "  {} {:<7} {} px, metric diagonal {:.3} m{}",
            o.id,
            o.category,
            o.mask.count(),
            o.pose.scale,
            if o.tilted { ", tilted" } else { "" }
        );
    }
    println!("wrote {out}");
    Ok(())
}
