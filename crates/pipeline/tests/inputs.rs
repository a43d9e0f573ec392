//! What the estimator does with inputs a user gets wrong: a reference from
//! another estimator, a mask of a few pixels, invalid-depth markers, a
//! reference mesh in its own units.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;

use universal6d_pipeline::{
    DenseDescriptor, Estimator, EstimatorConfig, FeatureExtractor, FeatureMap, Features2dError,
    HypothesisConfig, MIN_MASK_PX, Mask, PipelineError, ReferenceModel, RgbImage, RgbdFrame, Sim3,
    Warning,
};
use universal6d_synth::{SceneConfig, generate, reference_instance};

mod common;
use common::Counting;

/// The first scene from seed 3 whose first object raises no input warning
/// (inside the frame, not tiny, with depth), the coarse estimator and that
/// object's reference. (Scene 3's first object was such an object until
/// the laptop's shape changed the layouts; it is now a bowl cut off by
/// the image border.)
fn first_object() -> (universal6d_synth::Scene, Estimator, ReferenceModel) {
    let scene = (3..)
        .map(|seed| generate(seed, &SceneConfig::default()).unwrap())
        .find(|s| universal6d_pipeline::input_warnings(&s.frame, &s.objects[0].mask).is_empty())
        .unwrap();
    let est = coarse();
    let o = &scene.objects[0];
    let reference = common::procedural(&est, &o.category);
    (scene, est, reference)
}

fn coarse() -> Estimator {
    let config = {
        let mut c = EstimatorConfig::default();
        c.hypotheses = HypothesisConfig::OFF;
        c.upright = universal6d_pipeline::UprightConfig::OFF;
        c
    };
    Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config(config)
        .build()
        .unwrap()
}

/// The descriptor under another name: another backend, as far as a
/// reference model can tell.
struct Renamed(DenseDescriptor);

impl FeatureExtractor for Renamed {
    fn name(&self) -> &str {
        "renamed"
    }
    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<universal6d_pipeline::CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        self.0.extract(image, crop)
    }
}

#[test]
fn a_reference_from_another_estimator_is_refused() {
    let scene = generate(3, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let a = coarse();
    let b = Estimator::builder()
        .extractor(Arc::new(Renamed(DenseDescriptor::default())))
        .build()
        .unwrap();
    let reference = common::procedural(&a, &o.category);
    assert_eq!(reference.extractor, a.feature_name());
    match b.estimate(&scene.frame, &o.mask, &reference) {
        Err(PipelineError::ReferenceMismatch {
            reference,
            estimator,
        }) => {
            assert_eq!(estimator, "renamed");
            assert_eq!(reference, a.feature_name());
        }
        other => panic!("accepted: {other:?}"),
    }
}

/// A backend whose target features are orthogonal to the reference's: one
/// channel set in the reference views, another in everything extracted
/// once `target` is set, so no match is similar at all (every weight, the
/// clamped cosine, is zero).
struct Orthogonal {
    target: std::sync::atomic::AtomicBool,
}

impl FeatureExtractor for Orthogonal {
    fn name(&self) -> &str {
        "orthogonal"
    }
    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<universal6d_pipeline::CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        let map = DenseDescriptor::default().extract(image, crop)?;
        let (w, h, c) = (map.grid_width(), map.grid_height(), map.channels());
        let on = usize::from(self.target.load(std::sync::atomic::Ordering::SeqCst));
        let data = (0..w * h * c)
            .map(|i| f32::from(u8::from(i % c == on)))
            .collect();
        FeatureMap::new(w, h, c, data, map.crop(), map.input_size())
    }
}

#[test]
fn features_that_match_nothing_give_no_pose_not_a_weights_error() {
    let scene = generate(3, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let mut config = EstimatorConfig::default();
    config.hypotheses = HypothesisConfig::OFF;
    config.iterations = 1;
    let backend = Arc::new(Orthogonal {
        target: false.into(),
    });
    let est = Estimator::builder()
        .extractor(backend.clone())
        .config(config)
        .build()
        .unwrap();
    let reference = common::procedural(&est, &o.category);
    backend
        .target
        .store(true, std::sync::atomic::Ordering::SeqCst);
    // Each view whose matches all weigh zero gives no pose (it used to fail
    // the whole estimate with "all weights are zero", even when another
    // view had a pose); with every view so, the estimate says no view did.
    let e = est
        .estimate_coarse(&scene.frame, &o.mask, &reference)
        .unwrap_err();
    assert!(matches!(e, PipelineError::NoPose(_)), "{e:?}");
    assert!(e.to_string().contains("4 views tried"), "{e}");
}

#[test]
fn the_feature_field_has_its_views_and_reuses_the_matching_ones() {
    let mesh = reference_instance(&universal6d_pipeline::Category::Mug, 0).unwrap();
    // (feature_views, second ring, views in the field, images extracted).
    // The 4 matching views are at azimuths 0, 90, 180 and 270 and 20°
    // elevation: 8 and 12 azimuths include all four, 6 (every 60°) only 0
    // and 180, and a second ring none.
    for (n, upper, field, extracted) in [
        (0, None, 4, 4),
        (4, None, 4, 4),
        (6, None, 6, 8),
        (8, None, 8, 8),
        (12, None, 12, 12),
        (8, Some(50.0), 16, 16),
        (4, Some(50.0), 4, 4),
    ] {
        let backend = Arc::new(Counting::default());
        let mut config = EstimatorConfig::default();
        config.hypotheses.feature_views = n;
        config.hypotheses.feature_upper_elevation_deg = upper;
        let est = Estimator::builder()
            .extractor(backend.clone())
            .config(config)
            .build()
            .unwrap();
        let r = est
            .reference(mesh.clone(), universal6d_pipeline::Category::Mug)
            .unwrap();
        assert_eq!(r.view_count(), 4, "feature_views = {n}");
        assert_eq!(r.feature_view_count(), field, "feature_views = {n}");
        assert_eq!(backend.seen(), extracted, "feature_views = {n}");
    }
    // Without the feature term there is nothing to read: no extra views.
    let mut config = EstimatorConfig::default();
    config.hypotheses.feature_views = 12;
    config.hypotheses.features = false;
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config(config)
        .build()
        .unwrap();
    let r = est
        .reference(mesh, universal6d_pipeline::Category::Mug)
        .unwrap();
    assert_eq!(r.feature_view_count(), 4);
}

#[test]
fn a_few_pixel_mask_is_an_error_that_says_so() {
    let (scene, est, reference) = first_object();
    let o = &scene.objects[0];
    let (w, h) = scene.frame.color().size();
    let (u0, v0, _, _) = o.mask.bounding_box().unwrap();
    let mut few = Mask::filled(w, h, false);
    for (u, v) in [(u0 + 2, v0 + 2), (u0 + 3, v0 + 2), (u0 + 2, v0 + 3)] {
        *few.get_mut(u, v).unwrap() = true;
    }
    let e = est.estimate(&scene.frame, &few, &reference).unwrap_err();
    assert!(
        matches!(
            e,
            PipelineError::MaskTooSmall {
                pixels: 3,
                min: MIN_MASK_PX
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("3 pixels"), "{e}");
}

#[test]
fn invalid_depth_markers_are_missing_depth_with_a_warning() {
    let (scene, est, reference) = first_object();
    let o = &scene.objects[0];
    let clean = est.estimate(&scene.frame, &o.mask, &reference).unwrap();
    // Every 4th mask pixel reads 65.535 m: the sensor's "no depth" marker.
    let mut depth = scene.frame.depth().clone();
    let mut marked = 0;
    for (i, (d, m)) in depth
        .as_mut_slice()
        .iter_mut()
        .zip(o.mask.as_slice())
        .enumerate()
    {
        if *m && i % 4 == 0 {
            *d = 65.535;
            marked += 1;
        }
    }
    let frame = RgbdFrame::new(
        scene.frame.color().clone(),
        depth,
        *scene.frame.intrinsics(),
    )
    .unwrap();
    let e = est.estimate(&frame, &o.mask, &reference).unwrap();
    assert!(
        e.warnings.contains(&Warning::DepthBeyondMax {
            pixels: marked,
            max_m: 10.0
        }),
        "{:?}",
        e.warnings
    );
    assert!(
        !clean
            .warnings
            .iter()
            .any(|w| matches!(w, Warning::DepthBeyondMax { .. }))
    );
    // With the markers read as 65 m the object would be metres long; as
    // missing depth the estimate stays near the clean one.
    let dt = (e.pose.translation - clean.pose.translation).norm();
    assert!(dt < 0.02, "moved {dt} m");
    assert!(
        (e.pose.scale / clean.pose.scale - 1.0).abs() < 0.1,
        "{} vs {}",
        e.pose.scale,
        clean.pose.scale
    );
}

#[test]
fn the_reference_is_normalised_and_the_map_back_recorded() {
    let est = coarse();
    let unit = reference_instance(&universal6d_pipeline::Category::Mug, 0).unwrap();
    // The same mesh in millimetres, off-centre.
    let mm = Sim3::new(
        nalgebra::Rotation3::identity(),
        nalgebra::Vector3::new(100.0, -20.0, 5.0),
        1000.0,
    )
    .unwrap();
    let r = est
        .reference(unit.transformed(&mm), universal6d_pipeline::Category::Mug)
        .unwrap();
    let b = r.mesh.aabb().unwrap();
    assert!((b.diagonal() - 1.0).abs() < 1e-6, "{}", b.diagonal());
    assert!(b.center().coords.norm() < 1e-6);
    // normalised -> as loaded: the unit mesh's box centre lands at mm's offset.
    let back = r.normalization;
    assert!(
        (back.scale - 1000.0 * unit.aabb().unwrap().diagonal()).abs() < 1e-3,
        "{}",
        back.scale
    );
    let q = back.apply_f32(&r.mesh.positions[7]);
    let expect = mm.apply_f32(&unit.positions[7]);
    assert!((q - expect).norm() < 1e-2, "{q} vs {expect} (mm)");
    assert!(r.warnings.is_empty());
}

#[test]
fn the_solver_and_the_refiner_are_chosen_in_the_builder() {
    use universal6d_pipeline::{Gnc, RansacUmeyama, RefinementSetup, ScaledIcp};
    let scene = generate(3, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let mut config = EstimatorConfig::default();
    config.hypotheses = HypothesisConfig::OFF;
    config.upright = universal6d_pipeline::UprightConfig::OFF;
    let mut icp_setup = RefinementSetup::default();
    icp_setup.align = universal6d_pipeline::AlignSource::None;
    let build = |gnc: bool| {
        let mut b = Estimator::builder()
            .extractor(Arc::new(DenseDescriptor::default()))
            .config(config)
            .refinement(icp_setup.clone())
            .refiner(Arc::new(ScaledIcp::new(5)));
        if gnc {
            b = b.solver(Arc::new(Gnc::warm_started(Arc::new(RansacUmeyama::new(
                config.ransac,
            )))));
        }
        b.build().unwrap()
    };
    let (ransac, gnc) = (build(false), build(true));
    assert_eq!(ransac.solver_name(), "ransac");
    assert_eq!(gnc.solver_name(), "gnc (warm)");
    let reference = common::procedural(&ransac, &o.category);
    for est in [&ransac, &gnc] {
        let e = est.estimate(&scene.frame, &o.mask, &reference).unwrap();
        let r = e.refinement.unwrap();
        // ICP: at most 5 rounds, no per-axis scale, its loss recorded.
        assert!(r.steps <= 5, "{}", r.steps);
        assert_eq!(r.axis_scale, nalgebra::Vector3::repeat(1.0));
        assert!(
            r.losses.len() >= 2 && r.losses.last() <= r.losses.first(),
            "{:?}",
            r.losses
        );
    }
}

/// A dense copy of a mesh: every triangle split into `n * n` (midpoint
/// grid), the same surface with `n²` times the triangles.
fn densified(mesh: &universal6d_pipeline::Mesh, n: u32) -> universal6d_pipeline::Mesh {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize].coords);
        let base = positions.len() as u32;
        // Grid points p(i, j) = a + (b - a) i / n + (c - a) j / n, i + j <= n.
        let mut id = std::collections::HashMap::new();
        for i in 0..=n {
            for j in 0..=(n - i) {
                id.insert((i, j), base + id.len() as u32);
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                positions.push(nalgebra::Point3::from(a + (b - a) * u + (c - a) * v));
            }
        }
        for i in 0..n {
            for j in 0..(n - i) {
                triangles.push([id[&(i, j)], id[&(i + 1, j)], id[&(i, j + 1)]]);
                if i + j + 1 < n {
                    triangles.push([id[&(i + 1, j)], id[&(i + 1, j + 1)], id[&(i, j + 1)]]);
                }
            }
        }
    }
    universal6d_pipeline::Mesh::new(positions, triangles).unwrap()
}

#[test]
fn a_dense_reference_is_simplified_to_the_budget_and_still_estimated() {
    let scene = generate(3, &SceneConfig::default()).unwrap();
    let o = &scene.objects[0];
    let mesh = reference_instance(&o.category, 0).unwrap();
    let dense = densified(&mesh, 4);
    assert_eq!(dense.triangles.len(), 16 * mesh.triangles.len());
    let mut config = EstimatorConfig::default();
    config.hypotheses = HypothesisConfig::OFF;
    config.max_reference_triangles = 3_000;
    assert!(mesh.triangles.len() <= 3_000);
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config(config)
        .build()
        .unwrap();
    let r = est.reference(dense.clone(), o.category.clone()).unwrap();
    assert_eq!(r.simplified_from, Some(dense.triangles.len()));
    assert!(
        r.mesh.triangles.len() <= 3_000,
        "{}",
        r.mesh.triangles.len()
    );
    assert!(
        r.mesh.triangles.len() >= 1_500,
        "{}",
        r.mesh.triangles.len()
    );
    // The simplified mesh keeps the shape: the same box (after normalising
    // both) within 2 % of the diagonal.
    let (full, _) = dense.normalized().unwrap();
    let (a, b) = (full.aabb().unwrap(), r.mesh.aabb().unwrap());
    assert!((a.max - b.max).norm() < 0.02 && (a.min - b.min).norm() < 0.02);
    let e = est.estimate(&scene.frame, &o.mask, &r).unwrap();
    assert!((e.pose.translation - o.pose.translation).norm() < 0.05);
    // Within the budget, the mesh is used as given.
    let r = est.reference(mesh.clone(), o.category.clone()).unwrap();
    assert_eq!(r.simplified_from, None);
    assert_eq!(r.mesh.triangles.len(), mesh.triangles.len());
}

/// With the object's own model in metres and `known_scale`, the estimate's
/// scale is the model's metric diagonal exactly, `mesh_pose` is the rigid
/// pose of the model as given, and it is close to the truth; the same
/// model in millimetres is flagged.
#[test]
fn a_known_scale_is_kept_and_the_model_frame_pose_is_rigid() {
    // The first can of the scenes from seed 0.
    let scene = (0..)
        .map(|seed| generate(seed, &SceneConfig::default()).unwrap())
        .find(|s| {
            s.objects
                .iter()
                .any(|o| o.category == universal6d_pipeline::Category::Can)
        })
        .unwrap();
    let mut config = EstimatorConfig::default();
    config.known_scale = true;
    let est = Estimator::builder()
        .extractor(Arc::new(DenseDescriptor::default()))
        .config(config)
        .build()
        .unwrap();
    let o = scene
        .objects
        .iter()
        .find(|o| o.category == universal6d_pipeline::Category::Can)
        .unwrap();
    let r = est.reference(o.mesh.clone(), o.category.clone()).unwrap();
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    let diagonal = o.mesh.aabb().unwrap().diagonal();
    let e = est.estimate(&scene.frame, &o.mask, &r).unwrap();
    assert_eq!(e.pose.scale, r.normalization.scale);
    assert!((e.pose.scale - diagonal).abs() < 1e-9 * diagonal);
    let m = r.mesh_pose(&e.pose);
    assert!((m.scale - 1.0).abs() < 1e-12, "{}", m.scale);
    // Against the true rigid pose of the model (symmetric categories: the
    // model's centre; others: the rotation too).
    let c = o.mesh.aabb().unwrap().center();
    let off = (m.apply(&c) - o.mesh_pose.apply(&c)).norm();
    assert!(
        off < 0.02,
        "{off} m from the true centre ({:?})",
        o.category
    );
    // The same model in millimetres is not a metric model (vertices are
    // f32: the diagonals agree to about 1e-7).
    let mm = o.mesh.transformed(
        &Sim3::new(
            nalgebra::Rotation3::identity(),
            nalgebra::Vector3::zeros(),
            1000.0,
        )
        .unwrap(),
    );
    let r = est.reference(mm, o.category.clone()).unwrap();
    assert!(
        matches!(r.warnings[..], [Warning::ImplausibleKnownSize { diagonal: d }] if (d / diagonal / 1000.0 - 1.0).abs() < 1e-5),
        "{:?}",
        r.warnings
    );
}
