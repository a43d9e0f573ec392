//! Loading the sample files of ../shared/data: concrete values, checked
//! against independent readings of the files (Python/PIL, line counts).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use universal6d_core::io::{
    instance_masks, load_depth, load_instance_ids, load_mesh, load_nocs_meta, load_rgb,
};
use universal6d_core::{Category, Intrinsics, RgbdFrame};
use universal6d_tests::require_data;

#[test]
fn wild6d_mug_template() {
    let root = require_data!();
    let mesh = load_mesh(root.join("reference/wild6d/mug.obj")).unwrap();
    // The file lists 1024 vertices, of which faces reference 745: the
    // unreferenced ones carry no surface and are dropped.
    assert_eq!(mesh.vertex_count(), 745);
    assert_eq!(mesh.triangle_count(), 1425);
    assert!(mesh.normals.is_some(), "the file has vn lines");
    assert!(mesh.texture.is_none() && mesh.uvs.is_none());
    // bbox diagonal of the referenced vertices: 0.838525
    assert!(
        (mesh.diagonal() - 0.838_525).abs() < 1e-5,
        "{}",
        mesh.diagonal()
    );
    let b = mesh.aabb().unwrap();
    assert!((b.min.x + 0.200_377).abs() < 1e-6 && (b.max.y - 0.229_816).abs() < 1e-6);
}

#[test]
fn every_wild6d_template_loads() {
    let root = require_data!();
    // (referenced vertices, faces) counted from the files.
    let expected = [
        (892, 1775),
        (869, 1673),
        (971, 1903),
        (969, 1873),
        (966, 1809),
        (745, 1425),
    ];
    for (c, (nv, nf)) in Category::nocs().into_iter().zip(expected) {
        let mesh = load_mesh(root.join(format!("reference/wild6d/{c}.obj"))).unwrap();
        assert_eq!(
            (mesh.vertex_count(), mesh.triangle_count()),
            (nv, nf),
            "{c}"
        );
        assert!(
            (0.5..1.5).contains(&mesh.diagonal()),
            "{c}: {}",
            mesh.diagonal()
        );
    }
}

#[test]
fn shapenet_bottle_with_texture() {
    let root = require_data!();
    let mesh = load_mesh(
        root.join("reference/shapenet/02876657/ab6792cddc7c4c83afbf338b16b43f53/model.obj"),
    )
    .unwrap();
    // Unique v/vt/vn tuples and triangles, counted from the file.
    assert_eq!(mesh.vertex_count(), 2152);
    assert_eq!(mesh.triangle_count(), 1436);
    let tex = mesh.texture.as_ref().expect("texture0.jpg is loaded");
    assert_eq!(tex.size(), (300, 400));
    let uvs = mesh.uvs.as_ref().unwrap();
    assert!(uvs.iter().all(|uv| uv[0].is_finite() && uv[1].is_finite()));
    // Kd 1 1 1 on the only material.
    assert!(mesh.colors.as_ref().unwrap().iter().all(|c| *c == [1.0; 3]));
    let e = mesh.extents();
    // bbox.txt: 2 * (0.119256, 0.470697, 0.119256)
    assert!((e.y - 0.941_394).abs() < 2e-3, "{e:?}");
}

#[test]
fn shapenet_bowl_mixed_materials() {
    let root = require_data!();
    let dir = root.join("reference/shapenet/02880940/7d7bdea515818eb844638317e9e4ff18");
    let mesh = load_mesh(dir.join("model.obj")).unwrap();
    assert_eq!(mesh.vertex_count(), 2632);
    assert_eq!(mesh.triangle_count(), 2714);
    assert_eq!(mesh.texture.as_ref().unwrap().size(), (256, 256));
    // Only the 48 vertices of the textured material keep UVs.
    let textured = mesh
        .uvs
        .as_ref()
        .unwrap()
        .iter()
        .filter(|uv| uv[0].is_finite())
        .count();
    assert_eq!(textured, 48);
    // The first material's Kd is 0.317647 0.317647 0.4.
    assert_eq!(
        mesh.colors.as_ref().unwrap()[0],
        [0.317_647, 0.317_647, 0.4]
    );
}

#[test]
fn shapenet_laptop_many_textures() {
    let root = require_data!();
    let mesh = load_mesh(
        root.join("reference/shapenet/03642806/fdec2b8af5dd988cef56c22fd326c67/model.obj"),
    )
    .unwrap();
    assert_eq!(mesh.triangle_count(), 842);
    assert_eq!(mesh.vertex_count(), 1068);
    assert!(mesh.texture.is_some());
}

#[test]
fn nocs_real_frame() {
    let root = require_data!();
    let scene = root.join("nocs/real_train/scene_1");
    let color = load_rgb(scene.join("0000_color.png")).unwrap();
    assert_eq!(color.size(), (640, 480));
    assert_eq!(color.get(320, 240), Some(&[101, 97, 86]));
    let depth = load_depth(scene.join("0000_depth.png"), 0.001).unwrap();
    assert!((depth.get(320, 240).unwrap() - 1.318).abs() < 1e-6);
    let invalid = depth.as_slice().iter().filter(|&&d| d == 0.0).count();
    assert_eq!(invalid, 41_876);
    let max = depth.as_slice().iter().copied().fold(0.0f32, f32::max);
    assert!((max - 4.231).abs() < 1e-6);

    let ids = load_instance_ids(scene.join("0000_mask.png")).unwrap();
    let masks = instance_masks(&ids);
    let counts: Vec<(u8, usize)> = masks.iter().map(|(id, m)| (*id, m.count())).collect();
    assert_eq!(
        counts,
        vec![(1, 3399), (2, 3891), (3, 5188), (4, 3896), (5, 3249)]
    );

    let meta = load_nocs_meta(scene.join("0000_meta.txt")).unwrap();
    assert_eq!(meta.len(), 5);
    assert_eq!(meta[0].category, Some(Category::Mug));
    assert_eq!(meta[0].model, "mug2_scene3_norm");
    assert_eq!(meta[4].category, Some(Category::Can));

    let frame = RgbdFrame::new(color, depth, Intrinsics::real275()).unwrap();
    let mug = &masks[&1];
    let pts = frame.masked_points(mug).unwrap();
    assert!(pts.len() > 3000 && pts.len() <= 3399, "{}", pts.len());
    let z = pts.iter().map(|p| p.z).sum::<f64>() / pts.len() as f64;
    assert!((0.3..3.0).contains(&z), "mug depth {z}");
}

#[test]
fn nocs_camera_frame_rgba_encodings() {
    let root = require_data!();
    let scene = root.join("nocs/camera_val/00000");
    // 8-bit RGBA depth, raw = 256 * G + R (the NOCS loader's decoding).
    let depth = load_depth(scene.join("0000_depth.png"), 0.001).unwrap();
    assert!((depth.get(320, 240).unwrap() - 32.001).abs() < 1e-4);
    let ids = load_instance_ids(scene.join("0000_mask.png")).unwrap();
    let counts: Vec<(u8, usize)> = instance_masks(&ids)
        .iter()
        .map(|(i, m)| (*i, m.count()))
        .collect();
    assert_eq!(counts, vec![(1, 11_849), (2, 16_350), (6, 2686), (13, 365)]);
    let meta = load_nocs_meta(scene.join("0000_meta.txt")).unwrap();
    assert_eq!(meta.len(), 15);
    assert_eq!(meta[0].model, "03642806/fdec2b8af5dd988cef56c22fd326c67");
    assert_eq!(meta[0].category, Some(Category::Laptop));
    assert_eq!(meta[4].category, None);
}

/// The instance meshes are plain OBJ files (`v` and `f` lines only), which
/// `load_obj` reads without tobj: the result equals tobj's reading of the
/// same file (forced by an `l` line, which tobj ignores and the plain
/// reader does not take).
#[test]
fn plain_obj_files_read_the_same_as_through_tobj() {
    let root = require_data!();
    let dir = root.join("nocs/obj_models/real_train");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "obj") {
            continue;
        }
        let fast = load_mesh(&p).unwrap();
        let forced = std::env::temp_dir().join(format!(
            "u6d-forced-{}-{}",
            std::process::id(),
            p.file_name().unwrap().to_str().unwrap()
        ));
        let mut text = std::fs::read_to_string(&p).unwrap();
        text += "\nl 1 2\n";
        std::fs::write(&forced, text).unwrap();
        let slow = load_mesh(&forced).unwrap();
        let _ = std::fs::remove_file(&forced);
        assert_eq!(fast.positions, slow.positions, "{}", p.display());
        assert_eq!(fast.triangles, slow.triangles, "{}", p.display());
        assert_eq!(fast.normals, slow.normals, "{}", p.display());
        assert_eq!(fast.colors, slow.colors, "{}", p.display());
        n += 1;
    }
    assert_eq!(n, 5);
}
