//! CPU rasterizer: analytic cases, round trips, clipping, bad input, determinism.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::{Point3, Rotation3, Vector3};
use proptest::prelude::*;
use universal6d_core::{Intrinsics, Mesh, Sim3};
use universal6d_render::testmesh::{unit_cube, uv_sphere};
use universal6d_render::{CpuRasterizer, NO_TRIANGLE, RenderError, Renderer, canonical_views};

fn k128() -> Intrinsics {
    Intrinsics::new(500.0, 500.0, 64.0, 64.0, 128, 128).unwrap()
}

#[test]
fn unit_cube_front_face_is_analytic() {
    // Cube of side 0.1 m centred 1 m ahead: the front face z = 0.95 m spans
    // x, y in [-0.05, 0.05] -> pixel centres within 64 ± 500 * 0.05 / 0.95
    // = 64 ± 26.3158, i.e. u in 38..=89: 52 x 52 pixels.
    let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0), 0.1).unwrap();
    let r = CpuRasterizer::default()
        .render(&unit_cube(), &pose, &k128())
        .unwrap();
    assert!(!r.empty);
    assert_eq!(r.mask.count(), 52 * 52);
    assert_eq!(r.mask.bounding_box(), Some((38, 38, 90, 90)));
    for (u, v, &m) in r.mask.enumerate() {
        if !m {
            assert_eq!(*r.depth.get(u, v).unwrap(), 0.0);
            assert_eq!(*r.triangle_id.get(u, v).unwrap(), NO_TRIANGLE);
            assert!(r.object_coords.get(u, v).unwrap()[0].is_nan());
            continue;
        }
        let d = *r.depth.get(u, v).unwrap();
        assert!((d - 0.95).abs() < 1e-6, "depth {d} at {u},{v}");
        let o = r.object_coords.get(u, v).unwrap();
        let ex = (f64::from(u) + 0.5 - 64.0) / 500.0 * 0.95 / 0.1;
        let ey = (f64::from(v) + 0.5 - 64.0) / 500.0 * 0.95 / 0.1;
        assert!(
            (f64::from(o[0]) - ex).abs() < 1e-5 && (f64::from(o[1]) - ey).abs() < 1e-5,
            "{o:?} vs {ex},{ey}"
        );
        assert!((o[2] + 0.5).abs() < 1e-6);
        let t = *r.triangle_id.get(u, v).unwrap();
        assert!(t < 2, "front face triangles are 0 and 1, got {t}");
    }
}

#[test]
fn rotated_cube_silhouette_area() {
    // Rotated 45 degrees about y: the silhouette is a rectangle of width
    // spanning the two visible faces; the nearest edge is at z = 1 - 0.0707.
    let pose = Sim3::new(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_4),
        Vector3::new(0.0, 0.0, 1.0),
        0.1,
    )
    .unwrap();
    let r = CpuRasterizer::default()
        .render(&unit_cube(), &pose, &k128())
        .unwrap();
    let edge = 0.05 * std::f64::consts::SQRT_2;
    let dmin = r
        .depth
        .as_slice()
        .iter()
        .filter(|d| **d > 0.0)
        .fold(f32::INFINITY, |a, &b| a.min(b));
    assert!((f64::from(dmin) - (1.0 - edge)).abs() < 2e-3, "{dmin}");
    // Half-width of the silhouette: the side vertices at x = ±edge, z = 1.
    let (u0, _, u1, _) = r.mask.bounding_box().unwrap();
    let half = 500.0 * edge / 1.0;
    assert_eq!(u0, (64.0 - half - 0.5).ceil() as u32);
    assert_eq!(u1, (64.0 + half - 0.5).floor() as u32 + 1);
}

fn arb_pose() -> impl Strategy<Value = Sim3> {
    // Within ±42 px of the centre of the 128 px image: always in view.
    (
        prop::array::uniform3(-3.2..3.2f64),
        prop::array::uniform2(-0.05..0.05f64),
        0.6..1.5f64,
        0.05..0.3f64,
    )
        .prop_map(|(aa, xy, z, s)| {
            Sim3::new(
                Rotation3::new(Vector3::from(aa)),
                Vector3::new(xy[0], xy[1], z),
                s,
            )
            .unwrap()
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn depth_unprojects_to_object_coords(pose in arb_pose()) {
        let mesh = uv_sphere(0.5, 12, 16);
        let r = CpuRasterizer::default().render(&mesh, &pose, &k128()).unwrap();
        let inv = pose.inverse();
        let mut n = 0;
        for (u, v, &m) in r.mask.enumerate() {
            if !m { continue; }
            let p = r.camera_point(u, v).unwrap();
            let o = r.object_coords.get(u, v).unwrap();
            let back = inv.apply(&p);
            // Compare in metres: object units times the pose scale.
            let err = (back - Point3::new(f64::from(o[0]), f64::from(o[1]), f64::from(o[2]))).norm() * pose.scale;
            prop_assert!(err < 1e-4, "round trip error {err} m at {u},{v}");
            n += 1;
        }
        prop_assert!(n > 0);
    }
}

#[test]
fn object_behind_camera_gives_empty_rendering() {
    let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, -2.0), 0.1).unwrap();
    let r = CpuRasterizer::default()
        .render(&unit_cube(), &pose, &k128())
        .unwrap();
    assert!(r.empty);
    assert_eq!(r.mask.count(), 0);
    let off_screen = Sim3::new(Rotation3::identity(), Vector3::new(5.0, 0.0, 1.0), 0.1).unwrap();
    assert!(
        CpuRasterizer::default()
            .render(&unit_cube(), &off_screen, &k128())
            .unwrap()
            .empty
    );
}

#[test]
fn near_plane_clipping() {
    // A large quad from z = -1 (behind) to z = 3 (ahead), tilted: only the
    // part with z >= near may render, and depth never goes below near.
    let mesh = Mesh::new(
        vec![
            Point3::new(-1.0, 0.2, -1.0),
            Point3::new(1.0, 0.2, -1.0),
            Point3::new(1.0, 0.2, 3.0),
            Point3::new(-1.0, 0.2, 3.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    let r = CpuRasterizer {
        near: 0.05,
        ..CpuRasterizer::default()
    }
    .render(&mesh, &Sim3::identity(), &k128())
    .unwrap();
    assert!(!r.empty);
    let mut rows = std::collections::BTreeSet::new();
    for (u, v, &m) in r.mask.enumerate() {
        if m {
            let d = *r.depth.get(u, v).unwrap();
            assert!(d >= 0.05 - 1e-6, "{d}");
            // The plane y = 0.2 appears below the principal point only.
            assert!(f64::from(v) + 0.5 > 64.0);
            // Depth of the plane at this row: z = 0.2 * f / (y - cy).
            let expect = 0.2 * 500.0 / (f64::from(v) + 0.5 - 64.0);
            assert!(
                (f64::from(d) - expect).abs() < 1e-4 * expect,
                "{d} vs {expect}"
            );
            rows.insert(v);
        }
    }
    // Rows from the z = 3 end (v = 64 + 33.3) to the bottom of the image.
    assert_eq!(rows.iter().next().copied(), Some(97));
    assert_eq!(rows.iter().last().copied(), Some(127));
}

#[test]
fn winding_does_not_matter() {
    let mut flipped = unit_cube();
    for t in flipped.triangles.iter_mut().step_by(2) {
        t.swap(1, 2);
    }
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.3, 0.5, 0.1)),
        Vector3::new(0.0, 0.0, 1.0),
        0.1,
    )
    .unwrap();
    let a = CpuRasterizer::default()
        .render(&unit_cube(), &pose, &k128())
        .unwrap();
    let b = CpuRasterizer::default()
        .render(&flipped, &pose, &k128())
        .unwrap();
    assert!(a.mask == b.mask, "masks differ");
    assert!(a.depth == b.depth, "depths differ");
}

#[test]
fn bad_inputs_are_typed_errors() {
    let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0), 0.1).unwrap();
    let empty = Mesh {
        positions: vec![],
        triangles: vec![],
        normals: None,
        uvs: None,
        colors: None,
        texture: None,
    };
    assert!(matches!(
        CpuRasterizer::default().render(&empty, &pose, &k128()),
        Err(RenderError::Core(_))
    ));
    let mut nan = unit_cube();
    nan.positions[3].x = f32::NAN;
    assert!(matches!(
        CpuRasterizer::default().render(&nan, &pose, &k128()),
        Err(RenderError::Core(_))
    ));
    let bad_pose = Sim3 {
        scale: f64::NAN,
        ..pose
    };
    assert!(matches!(
        CpuRasterizer::default().render(&unit_cube(), &bad_pose, &k128()),
        Err(RenderError::InvalidPose(_))
    ));
    let zero = Intrinsics { width: 0, ..k128() };
    assert!(matches!(
        CpuRasterizer::default().render(&unit_cube(), &pose, &zero),
        Err(RenderError::Core(_))
    ));
    let huge = Intrinsics {
        width: 100_000,
        height: 100_000,
        ..k128()
    };
    assert!(matches!(
        CpuRasterizer::default().render(&unit_cube(), &pose, &huge),
        Err(RenderError::ImageTooLarge { .. })
    ));
    // Absurd but valid focal lengths render without panicking.
    for f in [1e-6, 1e6] {
        let k = Intrinsics {
            fx: f,
            fy: f,
            ..k128()
        };
        let r = CpuRasterizer::default()
            .render(&unit_cube(), &pose, &k)
            .unwrap();
        assert!(r.mask.count() <= 128 * 128);
    }
}

#[test]
fn identical_on_any_thread_count() {
    let mesh = uv_sphere(0.5, 40, 60);
    let pose = Sim3::new(
        Rotation3::new(Vector3::new(0.2, 0.4, -0.3)),
        Vector3::new(0.01, -0.02, 0.8),
        0.2,
    )
    .unwrap();
    let k = Intrinsics::new(591.0, 590.0, 320.0, 240.0, 640, 480).unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| CpuRasterizer::default().render(&mesh, &pose, &k).unwrap())
    };
    let a = run(1);
    assert!(bit_identical(&a, &run(3)));
    assert!(bit_identical(&a, &run(8)));
}

/// Field-by-field bitwise equality (NaN object coordinates on the background
/// make `==` useless).
fn bit_identical(a: &universal6d_render::Rendering, b: &universal6d_render::Rendering) -> bool {
    let bits3 = |img: &universal6d_core::Image<[f32; 3]>| {
        img.as_slice()
            .iter()
            .map(|p| p.map(f32::to_bits))
            .collect::<Vec<_>>()
    };
    let bits = |img: &universal6d_core::DepthImage| {
        img.as_slice()
            .iter()
            .map(|d| d.to_bits())
            .collect::<Vec<_>>()
    };
    a.color == b.color
        && a.mask == b.mask
        && a.triangle_id == b.triangle_id
        && bits(&a.depth) == bits(&b.depth)
        && bits3(&a.object_coords) == bits3(&b.object_coords)
        && bits3(&a.barycentrics) == bits3(&b.barycentrics)
}

#[test]
fn canonical_views_frame_the_object() {
    let mesh = unit_cube();
    let views = canonical_views(&mesh, 4, 20.0, 0.8, 128).unwrap();
    assert_eq!(
        views.iter().map(|v| v.azimuth_deg).collect::<Vec<_>>(),
        vec![0.0, 180.0, 90.0, 270.0]
    );
    for v in &views {
        let r = CpuRasterizer::default()
            .render(&mesh, &v.pose, &v.intrinsics)
            .unwrap();
        let (u0, v0, u1, v1) = r.mask.bounding_box().unwrap();
        // Inside the crop, roughly centred, filling at most `fill` of it.
        assert!(
            u0 > 0 && v0 > 0 && u1 < 128 && v1 < 128,
            "{:?}",
            (u0, v0, u1, v1)
        );
        let cx = f64::from(u0 + u1) / 2.0;
        assert!((cx - 64.0).abs() < 3.0, "{cx}");
        assert!(u1 - u0 <= 103 && u1 - u0 > 60, "{}", u1 - u0);
    }
    // Front looks at +z: the front view sees the z = +0.5 face (triangles 2, 3) in the centre.
    let r = CpuRasterizer::default()
        .render(&mesh, &views[0].pose, &views[0].intrinsics)
        .unwrap();
    assert!([2, 3].contains(r.triangle_id.get(64, 64).unwrap()));
    let r = CpuRasterizer::default()
        .render(&mesh, &views[1].pose, &views[1].intrinsics)
        .unwrap();
    assert!([0, 1].contains(r.triangle_id.get(64, 64).unwrap()));
}

#[test]
fn render_into_reuses_buffers_without_stale_pixels() {
    let r = CpuRasterizer::default();
    let k = Intrinsics::new(591.0, 590.0, 160.0, 120.0, 320, 240).unwrap();
    let big = Sim3::new(
        Rotation3::new(Vector3::new(0.1, 0.2, 0.3)),
        Vector3::new(0.0, 0.0, 0.5),
        0.3,
    )
    .unwrap();
    let small = Sim3::new(
        Rotation3::new(Vector3::new(-0.4, 0.2, 0.0)),
        Vector3::new(0.05, 0.0, 1.0),
        0.1,
    )
    .unwrap();
    let mesh = uv_sphere(0.5, 20, 24);
    let mut out = r.render(&mesh, &big, &k).unwrap();
    r.render_into(&unit_cube(), &small, &k, &mut out).unwrap();
    let fresh = r.render(&unit_cube(), &small, &k).unwrap();
    assert!(bit_identical(&out, &fresh));
    // A different size reallocates.
    r.render_into(&unit_cube(), &small, &k128(), &mut out)
        .unwrap();
    assert!(bit_identical(
        &out,
        &r.render(&unit_cube(), &small, &k128()).unwrap()
    ));
    // An error leaves an empty rendering.
    let bad = Sim3 {
        scale: -1.0,
        ..small
    };
    assert!(r.render_into(&unit_cube(), &bad, &k, &mut out).is_err());
    assert_eq!(out.mask.size(), (0, 0));
}

#[test]
fn texture_is_sampled_with_opengl_uvs() {
    // A fronto-parallel quad with a 4x4 texture: left half red, right half
    // green, top rows (v near 1 in OpenGL UVs) brighter. Pixel colours must follow.
    let shade = |v: u32| if v < 2 { 200 } else { 100 };
    let tex = universal6d_core::RgbImage::from_fn(4, 4, |u, v| {
        if u < 2 {
            [shade(v), 0, 0]
        } else {
            [0, shade(v), 0]
        }
    });
    let mut mesh = Mesh::new(
        vec![
            Point3::new(-0.1, -0.1, 0.0),
            Point3::new(0.1, -0.1, 0.0),
            Point3::new(0.1, 0.1, 0.0),
            Point3::new(-0.1, 0.1, 0.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    // Image y is down, object y up here is image-down too (identity pose):
    // vertex 0 (-0.1, -0.1) is the top-left of the image, UV (0, 1).
    mesh.uvs = Some(vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]);
    mesh.texture = Some(tex);
    let unlit = CpuRasterizer {
        shading: universal6d_render::Shading {
            ambient: 1.0,
            diffuse: 0.0,
            ..Default::default()
        },
        ..CpuRasterizer::default()
    };
    let r = unlit
        .render(
            &mesh,
            &Sim3::rigid(Rotation3::identity(), Vector3::new(0.0, 0.0, 1.0)),
            &k128(),
        )
        .unwrap();
    // The quad spans pixels 14..114, so texel centres (k + 0.5) / 4 fall on
    // pixel centres 26.5, 51.5, 76.5, 101.5: no bilinear blending there.
    assert_eq!(
        *r.color.get(26, 26).unwrap(),
        [200, 0, 0],
        "top-left: red, bright row"
    );
    assert_eq!(
        *r.color.get(101, 51).unwrap(),
        [0, 200, 0],
        "top-right: green, bright row"
    );
    assert_eq!(
        *r.color.get(51, 76).unwrap(),
        [100, 0, 0],
        "bottom-left: red, dark row"
    );
    assert_eq!(
        *r.color.get(76, 101).unwrap(),
        [0, 100, 0],
        "bottom-right: green, dark row"
    );
}
