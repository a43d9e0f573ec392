//! The robust-pose parts of the coarse stage: the upright roll, warnings on
//! suspicious inputs, equivariance under a rolled camera, the upright
//! refit of an object cut by the border, and the refinement of an upright
//! winner.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use universal6d_core::{Category, DepthImage, Intrinsics, Mask, RgbImage, RgbdFrame};
use universal6d_features2d::DenseDescriptor;
use universal6d_pipeline::{
    Estimator, EstimatorConfig, RefinementSetup, SMALL_MASK_PX, Warning, input_warnings,
    upright_roll,
};
use universal6d_registration::support_plane;
use universal6d_synth::{SceneConfig, generate};

mod common;

#[test]
fn upright_roll_stands_the_ground_truth_up_axis_up() {
    // For untilted objects the table's normal is the object's up axis: the
    // roll found from the depth ring must turn the ground truth's up axis,
    // projected at the object, to point straight up in the image. (This is
    // not minus the camera's roll: off the image centre perspective tilts
    // "up", by up to 30 degrees at 70 degrees elevation.)
    let mut checked = 0;
    for seed in 0..12 {
        let scene = generate(seed, &SceneConfig::default()).unwrap();
        let k = *scene.frame.intrinsics();
        for o in scene.objects.iter().filter(|o| !o.tilted) {
            let Some(plane) = support_plane(&scene.frame, &o.mask).unwrap() else {
                continue;
            };
            if plane.inlier_share < 0.5 {
                continue;
            }
            let Some(r) = upright_roll(&scene.frame, &o.mask, &plane.plane.normal) else {
                continue;
            };
            let pts = scene.frame.masked_points(&o.mask).unwrap();
            let c =
                Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
            let up = o.pose.rotation * Vector3::y();
            let (x0, y0) = k.project(&c).unwrap();
            let (x1, y1) = k.project(&(c + up * 0.05)).unwrap();
            let want = -90.0 - (y1 - y0).atan2(x1 - x0).to_degrees();
            let mut d = r - want;
            d -= 360.0 * (d / 360.0).round();
            assert!(
                d.abs() < 5.0,
                "seed {seed} {}: want {want:.1}, got {r:.1}",
                o.id
            );
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked}");
}

#[test]
fn the_support_plane_is_the_table_not_a_neighbour_s_face() {
    // A small object beside a larger one can have the larger one's face
    // fill most of its depth ring; that face is not under it. Every plane
    // `support_plane` finds must be the table: the normal of the scene's
    // untilted objects (their up axis). Seeds 20-29 hold three objects
    // whose ring's dominant plane is such a face (cans s20_1 and s25_2,
    // 72 and 79 degrees off the table, and mug s27_2, 58 degrees). Set
    // aside, the rest of the ring gives the table, or for s20_1 no plane
    // under it at all.
    let (mut planes, mut none) = (0, 0);
    for seed in 20..30 {
        let scene = generate(seed, &SceneConfig::default()).unwrap();
        let Some(table) = scene
            .objects
            .iter()
            .find(|o| !o.tilted)
            .map(|o| o.pose.rotation * Vector3::y())
        else {
            continue;
        };
        for o in &scene.objects {
            let Some(plane) = support_plane(&scene.frame, &o.mask).unwrap() else {
                none += 1;
                continue;
            };
            let off = plane.plane.normal.angle(&table).to_degrees();
            assert!(off < 5.0, "seed {seed} {}: {off:.1} deg", o.id);
            planes += 1;
        }
    }
    assert_eq!((planes, none), (35, 1));
}

#[test]
fn suspicious_inputs_are_named() {
    let k = Intrinsics::new(200.0, 200.0, 40.0, 30.0, 80, 60).unwrap();
    let frame = |d: f32| {
        RgbdFrame::new(
            RgbImage::filled(80, 60, [9; 3]),
            DepthImage::filled(80, 60, d),
            k,
        )
        .unwrap()
    };
    let inner = Mask::from_fn(80, 60, |u, v| {
        (10..40).contains(&u) && (10..40).contains(&v)
    });
    assert_eq!(input_warnings(&frame(1.0), &inner), vec![]);
    let at_border = Mask::from_fn(80, 60, |u, v| u < 30 && (10..40).contains(&v));
    assert_eq!(
        input_warnings(&frame(1.0), &at_border),
        vec![Warning::MaskAtBorder]
    );
    let tiny = Mask::from_fn(80, 60, |u, v| {
        (10..15).contains(&u) && (10..15).contains(&v)
    });
    assert_eq!(
        input_warnings(&frame(1.0), &tiny),
        vec![Warning::SmallMask { pixels: 25 }]
    );
    const { assert!(25 < SMALL_MASK_PX) };
    let all = Mask::filled(80, 60, true);
    let w = input_warnings(&frame(1.0), &all);
    assert_eq!(w[0], Warning::MaskAtBorder);
    assert!(
        matches!(w[1], Warning::MaskCoversFrame { share } if share == 1.0),
        "{w:?}"
    );
    // 65.535 m: a 16-bit sensor's invalid marker read as millimetres.
    assert_eq!(
        input_warnings(&frame(65.535), &inner),
        vec![Warning::ImplausibleDepth {
            median_m: f64::from(65.535f32)
        }]
    );
    assert_eq!(
        input_warnings(&frame(0.0), &inner),
        vec![Warning::LittleDepth { valid_share: 0.0 }]
    );
    assert!(Warning::MaskAtBorder.to_string().contains("cut off"));
}

#[test]
fn a_rolled_camera_gives_the_same_pose() {
    // The frame rolled by 180 degrees is turned upright again before
    // matching, by a roll 180 degrees larger, so the estimate is the same
    // pose up to resampling.
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .build()
        .unwrap();
    let scene = generate(3, &SceneConfig::default()).unwrap();
    let rolled = scene.frame.rolled(180.0).unwrap();
    let mut symmetric = 0;
    for o in &scene.objects {
        let r = common::procedural(&est, &o.category);
        let a = est.estimate_coarse(&scene.frame, &o.mask, &r).unwrap();
        let b = est
            .estimate_coarse(&rolled.frame, &rolled.mask(&o.mask), &r)
            .unwrap();
        // The rolled frame is turned back by 180 degrees more, up to the
        // plane fit (RANSAC on the remapped ring pixels draws other samples).
        let mut d = b.upright_roll_deg.unwrap() - a.upright_roll_deg.unwrap_or(0.0) + 180.0;
        d -= 360.0 * (d / 360.0).round();
        assert!(
            d.abs() < 5.0,
            "{}: rolls {:?} and {:?}",
            o.id,
            a.upright_roll_deg,
            b.upright_roll_deg
        );
        // Symmetric categories have no near-tied front and back: their
        // axis and centre agree up to resampling.
        if matches!(o.category.name(), "bottle" | "bowl" | "can") {
            let b_back = rolled.pose_from_rolled(&b.pose);
            let (ya, yb) = (
                a.pose.rotation * Vector3::y(),
                b_back.rotation * Vector3::y(),
            );
            let angle = ya.angle(&yb).to_degrees();
            let shift = (a.pose.translation - b_back.translation).norm();
            assert!(
                angle < 5.0,
                "{} {} vs rolled: {angle:.1} deg",
                o.id,
                o.category
            );
            assert!(shift < 0.01, "{} {shift} m", o.id);
            symmetric += 1;
        }
    }
    assert!(symmetric >= 1);
}

#[test]
fn a_bowl_cut_by_the_border_is_refitted_upright_at_its_size() {
    // Scene 26's fourth object: an untilted bowl that the image's right
    // border cuts near its middle. The free fits of its hypotheses shrink
    // it to the part in view and tilt it; the upright refit
    // (`HypothesisConfig::upright_refit`) stands it on the table at nearly
    // its size, and wins.
    let scene = generate(26, &SceneConfig::default()).unwrap();
    let o = &scene.objects[3];
    assert_eq!(o.category, Category::Bowl);
    assert!(!o.tilted);
    assert!(input_warnings(&scene.frame, &o.mask).contains(&Warning::MaskAtBorder));
    // Tilt of the up axis (degrees), size over the truth's, centre error (cm).
    let run = |refit: bool| {
        let mut config = EstimatorConfig::default();
        config.hypotheses.upright_refit = refit;
        let est = Estimator::builder()
            .extractor(Arc::new(DenseDescriptor::default()))
            .config(config)
            .build()
            .unwrap();
        let r = common::procedural(&est, &o.category);
        let e = est.estimate_coarse(&scene.frame, &o.mask, &r).unwrap();
        let tilt = (e.pose.rotation * Vector3::y())
            .angle(&(o.pose.rotation * Vector3::y()))
            .to_degrees();
        let size = e.pose.scale * e.extents.norm() / (o.pose.scale * o.extents.norm());
        let cm = (e.pose.translation - o.pose.translation).norm() * 100.0;
        eprintln!("upright refit {refit}: tilt {tilt:.1} deg, size {size:.3}, {cm:.1} cm");
        (tilt, size, cm)
    };
    // Measured when written: 51.3 deg, 0.431 of the size, 7.5 cm without;
    // 0.0 deg, 0.885, 1.6 cm with.
    let (tilt, size, cm) = run(false);
    assert!(
        tilt > 45.0 && size < 0.5 && cm > 5.0,
        "without: {tilt} {size} {cm}"
    );
    let (tilt, size, cm) = run(true);
    assert!(tilt < 1.0, "with: tilted {tilt} deg");
    assert!(size > 0.8 && size < 1.0, "with: size {size}");
    assert!(cm < 2.0, "with: {cm} cm");
}

#[test]
fn the_refinement_keeps_an_upright_winner_upright() {
    // Scene 6's first object, an untilted camera whose coarse winner stands
    // upright on the table (`PoseEstimate::upright_axis`). Refined freely,
    // the silhouette and Chamfer terms against the reference's other
    // proportions tilt it; `RefinementSetup::keep_upright` turns it about
    // the normal only.
    let scene = generate(6, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    assert_eq!(o.category, Category::Camera);
    assert!(!o.tilted);
    let truth_up = o.pose.rotation * Vector3::y();
    // Tilt from the truth's up axis and from the estimate's own normal
    // (degrees), rotation error (degrees), centre error (cm).
    let run = |keep: bool| {
        let mut setup = RefinementSetup::default();
        setup.keep_upright = keep;
        let est = Estimator::builder()
            .extractor(Arc::new(DenseDescriptor::default()))
            .refinement(setup)
            .build()
            .unwrap();
        let r = common::procedural(&est, &o.category);
        let e = est.estimate(&scene.frame, &o.mask, &r).unwrap();
        let normal = e.upright_axis.expect("the coarse winner stands upright");
        let up = e.pose.rotation * Vector3::y();
        let tilt = up.angle(&truth_up).to_degrees();
        let off_normal = up.angle(&normal).to_degrees();
        let deg = o.pose.rotation_angle_deg(&e.pose);
        let cm = (e.pose.translation - o.pose.translation).norm() * 100.0;
        eprintln!(
            "keep upright {keep}: tilt {tilt:.2} deg, {off_normal:.2e} off the normal, {deg:.2} deg, {cm:.2} cm"
        );
        (tilt, off_normal, deg, cm)
    };
    // Measured when written: free, tilted 9.11 deg, 9.31 deg off, 4.01 cm;
    // kept, 0.02 deg from the truth's up axis, 2.81 deg off, 3.94 cm.
    let (free_tilt, _, free_deg, _) = run(false);
    let (tilt, off_normal, deg, cm) = run(true);
    assert!(off_normal < 1e-6, "kept: {off_normal} deg off the normal");
    assert!(
        free_tilt > 5.0 && free_deg > 5.0,
        "free: tilted {free_tilt} deg, {free_deg} deg off"
    );
    assert!(
        tilt < 1.0 && deg < 5.0 && cm < 5.0,
        "kept: {tilt} {deg} deg {cm} cm"
    );
}
