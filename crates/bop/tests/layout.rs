//! The BOP reader on a hand-written fixture with known values, on a round
//! trip through the synthetic writer, and on hostile bytes.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use universal6d_bop::{BopDataset, BopError, Target, object_categories, write_synthetic};
use universal6d_core::Category;
use universal6d_synth::{SceneConfig, generate};

/// A fresh folder per call (tests run in parallel).
fn scratch(name: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("u6d-bop-{}-{name}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn put(root: &Path, rel: &str, bytes: &[u8]) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, bytes).unwrap();
}

fn png_gray16(w: u32, h: u32, v: u16) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([v]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn png_gray8(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u8>, Vec<u8>>::from_fn(w, h, |u, v| {
        image::Luma([f(u, v)])
    });
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// A one-image dataset written by hand, as the BOP docs describe it.
fn fixture() -> PathBuf {
    let root = scratch("fixture");
    put(&root, "models/models_info.json", br#"{"7": {"diameter": 200.0, "min_x": -50, "min_y": -50, "min_z": -50, "size_x": 100, "size_y": 100, "size_z": 100,
        "symmetries_discrete": [[-1, 0, 0, 20, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]],
        "symmetries_continuous": [{"axis": [0, 0, 2], "offset": [0, 10, 0]}]}}"#);
    put(&root, "models/obj_000007.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n100 0 0\n0 50 0\n3 0 1 2\n");
    put(&root, "test/000002/scene_camera.json", br#"{"4": {"cam_K": [500.0, 0.0, 31.5, 0.0, 510.0, 23.5, 0.0, 0.0, 1.0], "depth_scale": 0.1}}"#);
    put(&root, "test/000002/scene_gt.json", br#"{"4": [{"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [100, -50, 700], "obj_id": 7}]}"#);
    put(&root, "test/000002/scene_gt_info.json", br#"{"4": [{"bbox_obj": [0, 0, 10, 10], "bbox_visib": [0, 0, 10, 10], "px_count_all": 200, "px_count_valid": 150, "px_count_visib": 100, "visib_fract": 0.5}]}"#);
    put(
        &root,
        "test/000002/depth/000004.png",
        &png_gray16(64, 48, 7000),
    );
    put(
        &root,
        "test/000002/rgb/000004.png",
        &png_gray8(64, 48, |_, _| 128),
    );
    put(
        &root,
        "test/000002/mask_visib/000004_000000.png",
        &png_gray8(64, 48, |u, v| if u < 10 && v < 10 { 255 } else { 0 }),
    );
    root
}

#[test]
fn a_hand_written_fixture_reads_in_metres() {
    let root = fixture();
    let ds = BopDataset::open(&root, "test").unwrap();
    assert_eq!(ds.scenes(), &[2]);
    assert_eq!(ds.images(2).unwrap(), vec![4]);
    let info = &ds.models()[&7];
    assert!((info.diameter - 0.2).abs() < 1e-12);
    // The discrete symmetry: a half turn about z, translation 20 mm in x.
    let s = info.symmetries_discrete[0];
    assert!((s.translation - Vector3::new(0.02, 0.0, 0.0)).norm() < 1e-12);
    assert!((s.rotation * Vector3::x() + Vector3::x()).norm() < 1e-12);
    let c = &info.symmetries_continuous[0];
    assert_eq!(c.axis, Vector3::z());
    assert!((c.offset - Vector3::new(0.0, 0.01, 0.0)).norm() < 1e-12);
    let im = ds.image(2, 4).unwrap();
    let k = im.frame.intrinsics();
    // OpenCV's cx = 31.5 is the centre of pixel 31.5: 32.0 in continuous coordinates.
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (500.0, 510.0, 32.0, 24.0));
    // 7000 units of 0.1 mm.
    assert!((im.frame.depth().get(5, 5).unwrap() - 0.7).abs() < 1e-6);
    let g = &im.gts[0];
    assert_eq!(
        (g.obj_id, g.gt_index, g.visib_fract, g.px_count_visib),
        (7, 0, 0.5, Some(100))
    );
    assert!((g.pose.translation - Vector3::new(0.1, -0.05, 0.7)).norm() < 1e-12);
    // Row-major: the first row is (0, -1, 0), so x maps to y.
    assert!((g.pose.rotation * Vector3::x() - Vector3::y()).norm() < 1e-12);
    assert_eq!(g.pose.scale, 1.0);
    assert_eq!(im.mask_visib(0).unwrap().count(), 100);
    let m = ds.model(7).unwrap();
    assert!((m.positions[1] - Point3::new(0.1, 0.0, 0.0)).norm() < 1e-7);
    // Without models_eval/ the metrics use models/; with it, models_eval/.
    assert_eq!(ds.eval_model(7).unwrap().positions, m.positions);
    put(&root, "models_eval/obj_000007.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n50 0 0\n0 25 0\n3 0 1 2\n");
    assert!((ds.eval_model(7).unwrap().positions[1] - Point3::new(0.05, 0.0, 0.0)).norm() < 1e-7);
    assert_eq!(
        ds.targets(None).unwrap(),
        vec![Target {
            scene_id: 2,
            im_id: 4,
            obj_id: 7,
            inst_count: 1
        }]
    );
    // Errors name the file and the fix.
    let e = BopDataset::open(&root, "val").unwrap_err().to_string();
    assert!(e.contains("val") && e.contains("no split folder"), "{e}");
    let e = ds.image(2, 5).unwrap_err().to_string();
    assert!(
        e.contains("scene_camera.json") && e.contains("image 5"),
        "{e}"
    );
}

#[test]
fn synthetic_scenes_round_trip_through_the_layout() {
    let root = scratch("roundtrip");
    let cfg = SceneConfig::default();
    let w = write_synthetic(&root, "test", 3..5, &cfg).unwrap();
    assert_eq!(w.scenes, 2);
    let ds = BopDataset::open(&root, "test").unwrap();
    assert_eq!(ds.scenes(), &[3, 4]);
    let categories = object_categories(&root).unwrap();
    assert_eq!(categories.len(), w.objects);
    let mut seen = 0;
    for seed in 3..5u64 {
        let scene = generate(seed, &cfg).unwrap();
        let im = ds.image(seed as u32, 0).unwrap();
        assert_eq!(im.frame.intrinsics(), scene.frame.intrinsics());
        assert_eq!(im.frame.color().as_slice(), scene.frame.color().as_slice());
        for (a, b) in im
            .frame
            .depth()
            .as_slice()
            .iter()
            .zip(scene.frame.depth().as_slice())
        {
            // 0.1 mm units.
            assert!((a - b).abs() <= 5.1e-5, "{a} vs {b}");
        }
        assert_eq!(im.gts.len(), scene.objects.len());
        for (g, o) in im.gts.iter().zip(&scene.objects) {
            assert!(g.pose.rotation_angle_deg(&o.mesh_pose) < 1e-6);
            assert!((g.pose.translation - o.mesh_pose.translation).norm() < 1e-9);
            assert_eq!(im.mask_visib(g.gt_index).unwrap(), o.true_mask);
            assert_eq!(categories[&g.obj_id], o.category);
            let m = ds.model(g.obj_id).unwrap();
            assert_eq!(m.triangles, o.mesh.triangles);
            for (p, q) in m.positions.iter().zip(&o.mesh.positions) {
                assert!((p - q).norm() < 1e-6, "{p} vs {q}");
            }
            let info = &ds.models()[&g.obj_id];
            let symmetric = matches!(
                o.category,
                Category::Bottle | Category::Bowl | Category::Can
            );
            assert_eq!(info.symmetries_continuous.len(), usize::from(symmetric));
            assert!((info.diameter - universal6d_bop::diameter(&o.mesh)).abs() < 1e-6);
            seen += 1;
        }
    }
    assert_eq!(seen, w.objects);
    let targets = ds
        .targets(Some(&root.join("test_targets_bop19.json")))
        .unwrap();
    assert_eq!(targets.len(), w.targets);
    assert!(targets.iter().all(|t| t.inst_count == 1 && t.im_id == 0));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn hostile_json_is_a_typed_error(bytes in proptest::collection::vec(any::<u8>(), 0..200), which in 0usize..4) {
        let root = fixture();
        let file = ["test/000002/scene_gt.json", "test/000002/scene_camera.json", "test/000002/scene_gt_info.json", "models/models_info.json"][which];
        put(&root, file, &bytes);
        let r = BopDataset::open(&root, "test").and_then(|ds| ds.image(2, 4).map(|_| ()));
        match r {
            Ok(()) => {}
            Err(BopError::Format { path, .. } | BopError::Io { path, .. } | BopError::Missing { path, .. }) => {
                prop_assert!(path.ends_with(Path::new(file)) || path.starts_with(&root), "{}", path.display());
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
        let _ = std::fs::remove_dir_all(&root);
    }
}

/// The evaluation loop on a written scene: the true pose scores AR 1, no
/// estimate scores 0, and the rows carry each image's summed time.
#[test]
fn the_true_pose_scores_full_recall_and_none_scores_zero() {
    let root = scratch("evaluate");
    let w = write_synthetic(&root, "test", 7..8, &SceneConfig::default()).unwrap();
    let ds = BopDataset::open(&root, "test").unwrap();
    let targets = ds
        .targets(Some(&root.join("test_targets_bop19.json")))
        .unwrap();
    let mut truth = |q: &universal6d_bop::Query<'_>| -> Result<_, BopError> {
        Ok(Some(universal6d_bop::Guess {
            pose: q.gt.pose,
            score: 1.0,
            ms: 250.0,
        }))
    };
    let mut nothing = |_: &universal6d_bop::Query<'_>| -> Result<_, BopError> { Ok(None) };
    let mut calls = 0;
    let run = universal6d_bop::evaluate(
        &ds,
        &targets,
        &mut [&mut truth, &mut nothing],
        &mut |done, n| {
            calls += 1;
            assert_eq!((done, n), (1, 1));
        },
    )
    .unwrap();
    assert_eq!(calls, 1);
    assert_eq!(run.categories.len(), w.targets);
    let r = universal6d_bop::metrics::Recalls::new(&run.methods[0].errors);
    assert_eq!((r.vsd, r.mssd, r.mspd), (1.0, 1.0, 1.0));
    assert_eq!(
        universal6d_bop::metrics::Recalls::new(&run.methods[1].errors).ar(),
        0.0
    );
    assert!(run.methods[1].rows.is_empty());
    let rows = &run.methods[0].rows;
    assert_eq!(rows.len(), w.targets);
    assert!(
        rows.iter()
            .all(|r| (r.time_s - 0.25 * w.targets as f64).abs() < 1e-12)
    );
}
