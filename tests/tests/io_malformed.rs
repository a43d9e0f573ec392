//! Malformed inputs produce the documented error variant, never a panic.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may fail loudly

use nalgebra::Point3;
use universal6d_core::io::{
    load_depth, load_instance_ids, load_mesh, load_nocs_meta, load_rgb, save_rgb,
};
use universal6d_core::{CoreError, DepthImage, Image, Intrinsics, Mesh, RgbImage, RgbdFrame};
use universal6d_tests::scratch_dir;

#[test]
fn truncated_png_is_a_decode_error() {
    let dir = scratch_dir("truncated").unwrap();
    let img = RgbImage::from_fn(64, 64, |u, v| [u as u8, v as u8, 7]);
    let good = dir.join("good.png");
    save_rgb(&img, &good).unwrap();
    assert_eq!(load_rgb(&good).unwrap(), img);
    let bytes = std::fs::read(&good).unwrap();
    let bad = dir.join("truncated.png");
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_rgb(&bad).unwrap_err();
    assert!(matches!(e, CoreError::ImageDecode { .. }), "{e}");
    assert!(e.to_string().contains("truncated.png"), "{e}");
}

#[test]
fn missing_file_is_an_io_error() {
    let e = load_rgb("/definitely/not/here.png").unwrap_err();
    assert!(matches!(e, CoreError::Io { .. }), "{e}");
    let e = load_mesh("/definitely/not/here.obj").unwrap_err();
    assert!(matches!(e, CoreError::MeshParse { .. }), "{e}");
    let e = load_mesh("/tmp/mesh.stl").unwrap_err();
    assert!(e.to_string().contains(".obj, .ply, .gltf or .glb"), "{e}");
}

#[test]
fn eight_bit_grey_depth_is_rejected() {
    let dir = scratch_dir("grey-depth").unwrap();
    let p = dir.join("depth.png");
    image::GrayImage::new(8, 8).save(&p).unwrap();
    let e = load_depth(&p, 0.001).unwrap_err();
    assert!(matches!(e, CoreError::ImageFormat { .. }), "{e}");
    // A zero depth scale is a bad argument, not a bad file.
    let e = load_depth(&p, 0.0).unwrap_err();
    assert!(matches!(e, CoreError::InvalidSetting { .. }), "{e}");
    let p16 = dir.join("mask16.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(4, 4)
        .save(&p16)
        .unwrap();
    assert!(matches!(
        load_instance_ids(&p16),
        Err(CoreError::ImageFormat { .. })
    ));
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn obj_errors_name_the_problem() {
    let dir = scratch_dir("obj").unwrap();
    let ok = write(
        &dir,
        "ok.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4\n",
    );
    let m = load_mesh(&ok).unwrap();
    assert_eq!(
        (m.vertex_count(), m.triangle_count()),
        (4, 2),
        "quad triangulated"
    );

    let out_of_range = write(&dir, "oor.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n");
    let e = load_mesh(&out_of_range).unwrap_err();
    assert!(matches!(e, CoreError::MeshParse { .. }), "{e}");
    assert!(e.to_string().contains("oor.obj"), "{e}");

    let no_faces = write(&dir, "points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    let e = load_mesh(&no_faces).unwrap_err();
    assert!(matches!(e, CoreError::InvalidMesh { .. }), "{e}");

    // The file's line, not an index after tobj's re-indexing.
    let nan = write(
        &dir,
        "nan.obj",
        "# a comment\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nf 1 2 3\nf 2 3 4\n",
    );
    match load_mesh(&nan) {
        Err(CoreError::InvalidMesh { reason, .. }) => {
            assert_eq!(
                reason,
                "line 5: vertex `v nan 0 0` has a non-finite coordinate"
            );
        }
        other => panic!("NaN vertex accepted: {other:?}"),
    }
    let e = load_mesh(&dir).unwrap_err().to_string();
    assert!(
        e.contains("is a folder") && !e.contains("unknown mesh format"),
        "{e}"
    );
    let garbage = write(&dir, "garbage.obj", "v a b c\nf 1 2 3\n");
    assert!(load_mesh(&garbage).is_err());
}

#[test]
fn obj_with_missing_mtl_loads_untextured() {
    let dir = scratch_dir("mtl").unwrap();
    let p = write(
        &dir,
        "m.obj",
        "mtllib nothere.mtl\nusemtl red\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n",
    );
    let m = load_mesh(&p).unwrap();
    assert_eq!(m.triangle_count(), 1);
    assert!(m.texture.is_none());
}

#[test]
fn gltf_triangle_loads_with_node_transform() {
    // A one-triangle glTF with an embedded buffer: 3 f32x3 positions, u16 indices.
    let mut bin = Vec::new();
    for v in [0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    for i in [0u16, 1, 2] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    bin.extend_from_slice(&[0, 0]); // pad to 4 bytes
    let b64 = base64_encode(&bin);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
        "nodes":[{{"mesh":0,"translation":[0,0,2]}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,
            "material":0}}]}}],
        "materials":[{{"pbrMetallicRoughness":{{"baseColorFactor":[0.5,0.25,1,1]}}}}],
        "buffers":[{{"byteLength":{len},"uri":"data:application/octet-stream;base64,{b64}"}}],
        "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},
                        {{"buffer":0,"byteOffset":36,"byteLength":6}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3",
                       "min":[0,0,0],"max":[1,1,0]}},
                     {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#,
        len = bin.len()
    );
    let dir = scratch_dir("gltf").unwrap();
    let p = write(&dir, "tri.gltf", &json);
    let m = load_mesh(&p).unwrap();
    assert_eq!((m.vertex_count(), m.triangle_count()), (3, 1));
    assert_eq!(m.positions[1], Point3::new(1.0, 0.0, 2.0));
    assert_eq!(m.colors.as_ref().unwrap()[0], [0.5, 0.25, 1.0]);

    let broken = write(&dir, "broken.gltf", "{\"asset\":");
    assert!(matches!(
        load_mesh(&broken),
        Err(CoreError::MeshParse { .. })
    ));
}

fn base64_encode(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(T[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn meta_errors_name_the_line() {
    let dir = scratch_dir("meta").unwrap();
    let p = write(&dir, "meta.txt", "1 6 mug\n2 x bowl\n");
    match load_nocs_meta(&p).unwrap_err() {
        CoreError::Parse { line, reason, .. } => {
            assert_eq!(line, 2);
            assert!(reason.contains("class id"), "{reason}");
        }
        e => panic!("wrong variant {e}"),
    }
}

#[test]
fn mismatched_sizes_and_bad_intrinsics() {
    let k = Intrinsics::new(500.0, 500.0, 16.0, 16.0, 32, 32).unwrap();
    let e = RgbdFrame::new(
        Image::filled(32, 32, [0; 3]),
        DepthImage::filled(31, 32, 1.0),
        k,
    )
    .unwrap_err();
    assert!(matches!(e, CoreError::SizeMismatch { .. }));
    let e = Intrinsics::new(0.0, 500.0, 16.0, 16.0, 32, 32).unwrap_err();
    assert!(matches!(
        e,
        CoreError::InvalidIntrinsics { field: "fx", .. }
    ));
    let e = Intrinsics::new(500.0, -3.0, 16.0, 16.0, 32, 32).unwrap_err();
    assert!(matches!(
        e,
        CoreError::InvalidIntrinsics { field: "fy", .. }
    ));
    // A focal length of 10^9 is finite and positive: the message says why it is refused.
    let e = Intrinsics::new(1e9, 500.0, 16.0, 16.0, 32, 32)
        .unwrap_err()
        .to_string();
    assert!(e.contains("10^7") && !e.contains("finite positive"), "{e}");
    let e = load_depth("any.png", 0.0).unwrap_err();
    assert!(
        matches!(
            e,
            CoreError::InvalidSetting {
                name: "depth scale",
                ..
            }
        ),
        "{e}"
    );
    assert!(!e.to_string().contains("pixel format"), "{e}");
    let e = Mesh::new(vec![Point3::origin(); 3], vec![]).unwrap_err();
    assert!(matches!(e, CoreError::InvalidMesh { .. }));
}
