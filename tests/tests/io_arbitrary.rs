//! Every reader (OBJ, glTF/GLB, PNG colour/depth/mask, NOCS meta, GT
//! pickle) fed arbitrary and truncated bytes returns a typed error, or a
//! valid result, and never panics.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use universal6d_core::CoreError;
use universal6d_core::io::{load_depth, load_instance_ids, load_mesh, load_nocs_meta, load_rgb};
use universal6d_eval::{EvalError, load_gt_pickle};

fn dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| universal6d_tests::scratch_dir("io-arbitrary").unwrap())
}

/// Writes `bytes` to a file named `name` unique to this case.
fn file(name: &str, bytes: &[u8]) -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let p = dir().join(format!("{}-{name}", N.fetch_add(1, Ordering::Relaxed)));
    std::fs::write(&p, bytes).unwrap();
    p
}

fn png_bytes(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn depth_png() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        png_bytes(image::DynamicImage::ImageLuma16(
            image::ImageBuffer::from_fn(23, 17, |u, v| image::Luma([(u * 40 + v * 7) as u16])),
        ))
    })
}

fn mask_png() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        png_bytes(image::DynamicImage::ImageLuma8(
            image::ImageBuffer::from_fn(23, 17, |u, v| image::Luma([((u / 8) * 3 + v / 6) as u8])),
        ))
    })
}

const OBJ: &str =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 1\nvt 0 0\nf 1/1/1 2/1/1 3/1/1\nf 1 3 4\nf 2 3 4\n";

/// A mesh result is a valid mesh or an error of the mesh kinds.
fn mesh_ok_or_typed(r: Result<universal6d_core::Mesh, CoreError>) -> Result<(), TestCaseError> {
    match r {
        Ok(m) => prop_assert!(m.validate().is_ok(), "an invalid mesh was returned"),
        Err(e) => prop_assert!(
            matches!(
                e,
                CoreError::MeshParse { .. } | CoreError::InvalidMesh { .. } | CoreError::Io { .. }
            ),
            "{e:?}"
        ),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn obj_arbitrary_and_truncated(bytes in proptest::collection::vec(any::<u8>(), 0..300), cut in 0usize..OBJ.len()) {
        mesh_ok_or_typed(load_mesh(file("a.obj", &bytes)))?;
        mesh_ok_or_typed(load_mesh(file("t.obj", &OBJ.as_bytes()[..cut])))?;
        let mut spliced = OBJ.as_bytes()[..cut].to_vec();
        spliced.extend_from_slice(&bytes);
        mesh_ok_or_typed(load_mesh(file("s.obj", &spliced)))?;
    }

    #[test]
    fn gltf_and_glb_arbitrary(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        mesh_ok_or_typed(load_mesh(file("a.gltf", &bytes)))?;
        let mut glb = b"glTF\x02\x00\x00\x00".to_vec();
        glb.extend_from_slice(&(bytes.len() as u32 + 12).to_le_bytes());
        glb.extend_from_slice(&bytes);
        mesh_ok_or_typed(load_mesh(file("a.glb", &glb)))?;
        let mut json = br#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"accessors":"#.to_vec();
        json.extend_from_slice(&bytes);
        mesh_ok_or_typed(load_mesh(file("j.gltf", &json)))?;
    }

    #[test]
    fn png_readers_arbitrary_and_truncated(bytes in proptest::collection::vec(any::<u8>(), 0..200), cut in 0usize..1000) {
        // Cut anywhere before the 12-byte end chunk, the image is incomplete:
        // an error. (Cut inside the end chunk, every pixel is there and the
        // decoder accepts it: then it must be the whole image.)
        let depth = depth_png();
        let cut_d = cut % depth.len();
        match load_depth(file("t-depth.png", &depth[..cut_d]), 0.001) {
            Err(e) => prop_assert!(matches!(e, CoreError::ImageDecode { .. }), "{e:?}"),
            Ok(d) => {
                prop_assert!(cut_d >= depth.len() - 12, "cut {cut_d} of {} accepted", depth.len());
                prop_assert_eq!(d, load_depth(file("depth.png", depth), 0.001).unwrap());
            }
        }
        let mask = mask_png();
        let cut_m = cut % mask.len();
        match load_instance_ids(file("t-mask.png", &mask[..cut_m])) {
            Err(e) => prop_assert!(matches!(e, CoreError::ImageDecode { .. }), "{e:?}"),
            Ok(m) => {
                prop_assert!(cut_m >= mask.len() - 12, "cut {cut_m} of {} accepted", mask.len());
                prop_assert_eq!(m, load_instance_ids(file("mask.png", mask)).unwrap());
            }
        }
        let mut junk = b"\x89PNG\r\n\x1a\n".to_vec();
        junk.extend_from_slice(&bytes);
        for p in [file("a.png", &bytes), file("j.png", &junk)] {
            prop_assert!(load_rgb(&p).is_err());
            prop_assert!(load_depth(&p, 0.001).is_err());
            prop_assert!(load_instance_ids(&p).is_err());
        }
    }

    #[test]
    fn nocs_meta_arbitrary(text in "([0-9 a-z_/\\-]{0,12}\n){0,6}", bytes in proptest::collection::vec(any::<u8>(), 0..100)) {
        for p in [file("meta.txt", text.as_bytes()), file("b-meta.txt", &bytes)] {
            match load_nocs_meta(&p) {
                Ok(v) => prop_assert!(v.iter().all(|i| i.class_id <= 6 || i.category.is_none())),
                Err(e) => prop_assert!(matches!(e, CoreError::Parse { .. } | CoreError::Io { .. }), "{e:?}"),
            }
        }
    }

    #[test]
    fn gt_pickle_arbitrary(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let mut framed = b"\x80\x02}q\x00(".to_vec();
        framed.extend_from_slice(&bytes);
        for p in [file("a.pkl", &bytes), file("f.pkl", &framed)] {
            if let Err(e) = load_gt_pickle(&p) {
                prop_assert!(matches!(e, EvalError::Format { .. } | EvalError::Io { .. }), "{e:?}");
            }
        }
    }
}

#[test]
fn gt_pickle_truncated_at_every_length_is_an_error() {
    let data = universal6d_tests::require_data!();
    let src = data.join("nocs/gts/val/results_val_00000_0000.pkl");
    let bytes = std::fs::read(&src).unwrap();
    assert!(load_gt_pickle(&src).is_ok());
    let step = (bytes.len() / 97).max(1);
    for cut in (0..bytes.len()).step_by(step) {
        let e = load_gt_pickle(&file("cut.pkl", &bytes[..cut])).unwrap_err();
        assert!(matches!(e, EvalError::Format { .. }), "cut {cut}: {e:?}");
    }
}
