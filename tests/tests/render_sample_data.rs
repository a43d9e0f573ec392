//! Rendering the sample meshes of ../shared/data.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use universal6d_core::io::load_mesh;
use universal6d_render::{CpuRasterizer, Renderer, Shading, canonical_views};
use universal6d_tests::require_data;

/// Mean colour of the object in the texture image. This texture is a photo
/// of a bottle on a white background (UVs outside the bottle land on white,
/// on hidden inner walls), so the object's pixels are those with a channel
/// below 200 (27 % of the image).
fn texture_object_mean(tex: &universal6d_core::RgbImage) -> [f64; 3] {
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for p in tex.as_slice() {
        if p.iter().any(|&c| c < 200) {
            for k in 0..3 {
                sum[k] += f64::from(p[k]);
            }
            n += 1;
        }
    }
    sum.map(|s| s / n as f64)
}

#[test]
fn textured_shapenet_bottle_renders_with_its_texture() {
    let root = require_data!();
    let mesh = load_mesh(
        root.join("reference/shapenet/02876657/ab6792cddc7c4c83afbf338b16b43f53/model.obj"),
    )
    .unwrap();
    let expected = texture_object_mean(mesh.texture.as_ref().unwrap());
    // Unlit, so the rendered colour is the texture sample itself.
    let unlit = CpuRasterizer {
        shading: Shading {
            ambient: 1.0,
            diffuse: 0.0,
            ..Shading::default()
        },
        ..CpuRasterizer::default()
    };
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for view in canonical_views(&mesh, 4, 15.0, 0.8, 256).unwrap() {
        let r = unlit.render(&mesh, &view.pose, &view.intrinsics).unwrap();
        assert!(r.mask.count() > 5000, "the bottle fills the view");
        for (c, &m) in r.color.as_slice().iter().zip(r.mask.as_slice()) {
            if m {
                for k in 0..3 {
                    sum[k] += f64::from(c[k]);
                }
                n += 1;
            }
        }
    }
    let mean = sum.map(|s| s / n as f64);
    eprintln!("rendered mean {mean:.1?}, mean of the bottle in the texture {expected:.1?}");
    for k in 0..3 {
        assert!(
            (mean[k] - expected[k]).abs() < 10.0,
            "channel {k}: rendered {:.1} vs texture {:.1}",
            mean[k],
            expected[k]
        );
    }
    // And it is not the untextured default albedo (0.7 grey = 178.5).
    assert!(mean.iter().any(|c| (c - 178.5).abs() > 20.0), "{mean:?}");
}

#[test]
fn wild6d_templates_render_from_four_views() {
    let root = require_data!();
    for c in ["bottle", "bowl", "camera", "can", "laptop", "mug"] {
        let mesh = load_mesh(root.join(format!("reference/wild6d/{c}.obj"))).unwrap();
        let views = canonical_views(&mesh, 4, 20.0, 0.8, 224).unwrap();
        for v in &views {
            let r = CpuRasterizer::default()
                .render(&mesh, &v.pose, &v.intrinsics)
                .unwrap();
            assert!(!r.empty, "{c} at azimuth {}", v.azimuth_deg);
            // Every covered pixel lifts to a point on the template (within its box).
            let b = mesh.aabb().unwrap();
            for (o, &m) in r.object_coords.as_slice().iter().zip(r.mask.as_slice()) {
                if m {
                    let p =
                        nalgebra::Point3::new(f64::from(o[0]), f64::from(o[1]), f64::from(o[2]));
                    assert!(
                        (0..3).all(|k| p[k] >= b.min[k] - 1e-4 && p[k] <= b.max[k] + 1e-4),
                        "{c}: {p:?}"
                    );
                }
            }
        }
    }
}
