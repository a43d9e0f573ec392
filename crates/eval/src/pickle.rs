//! The NOCS ground-truth pickles (`gts/<split>/results_*.pkl`) read in
//! Rust: Python pickles of dicts of numpy arrays.
//!
//! `serde-pickle` decodes a numpy array (with unresolved globals replaced)
//! into its reconstruct state `(version, shape, dtype, fortran_order,
//! raw_bytes)`; the dtype is a replaced global, so its kind is lost. Each
//! key's kind is known (poses and scales are floats, ids and boxes integers)
//! and the element width follows from the byte length over the element
//! count: the sample has `gt_scales` as float32 and `gt_RTs` as float64,
//! `gt_class_ids` as int64 and `gt_bboxes` as int32.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix4, Vector3};
use serde_pickle::{DeOptions, HashableValue, Value};
use universal6d_core::{Category, Sim3};

use crate::EvalError;

/// A decoded numpy array: shape and raw little-endian bytes.
#[derive(Debug, Clone, PartialEq)]
struct Array {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl Array {
    fn from_value(v: &Value) -> Option<Array> {
        let Value::Tuple(items) = v else { return None };
        if items.len() != 5 {
            return None;
        }
        let shape = match &items[1] {
            Value::Tuple(dims) | Value::List(dims) => dims
                .iter()
                .map(|d| match d {
                    Value::I64(n) => usize::try_from(*n).ok(),
                    _ => None,
                })
                .collect::<Option<Vec<usize>>>()?,
            _ => return None,
        };
        let bytes = match &items[4] {
            Value::Bytes(b) => b.clone(),
            // Python 2 `str` raw data decoded as text (valid UTF-8 only
            // when the bytes were): the original bytes are its encoding.
            Value::String(s) => s.as_bytes().to_vec(),
            _ => return None,
        };
        Some(Array { shape, bytes })
    }

    fn len(&self) -> usize {
        self.shape.iter().product()
    }

    fn width(&self, key: &str, path: &Path) -> Result<usize, EvalError> {
        let n = self.len();
        match (n, self.bytes.len()) {
            (0, _) => Ok(8),
            (n, b) if b == 8 * n => Ok(8),
            (n, b) if b == 4 * n => Ok(4),
            (n, b) => Err(EvalError::Format {
                path: path.to_path_buf(),
                reason: format!("{key}: {b} bytes for {n} elements is neither 4 nor 8 bytes each"),
            }),
        }
    }

    fn floats(&self, key: &str, path: &Path) -> Result<Vec<f64>, EvalError> {
        Ok(match self.width(key, path)? {
            8 => self
                .bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
            _ => self
                .bytes
                .chunks_exact(4)
                .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
        })
    }

    fn ints(&self, key: &str, path: &Path) -> Result<Vec<i64>, EvalError> {
        Ok(match self.width(key, path)? {
            8 => self
                .bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
            _ => self
                .bytes
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
        })
    }
}

/// One ground-truth object of a NOCS pickle.
#[derive(Debug, Clone, PartialEq)]
pub struct PickleObject {
    /// Category from `gt_class_ids`.
    pub category: Category,
    /// `gt_RTs[i]`: NOCS frame to camera (metres).
    pub pose: Sim3,
    /// `gt_scales[i]`: NOCS-frame box extents.
    pub extents: Vector3<f64>,
    /// `gt_bboxes[i]` as `(u0, v0, u1, v1)` (NOCS stores `y1, x1, y2, x2`).
    pub bbox: Option<(u32, u32, u32, u32)>,
    /// `gt_handle_visibility[i]` when present (mugs), else `false`.
    pub handle_visible: bool,
}

fn key_array(dict: &BTreeMap<HashableValue, Value>, key: &str) -> Option<Array> {
    let v = dict
        .get(&HashableValue::String(key.to_string()))
        .or_else(|| dict.get(&HashableValue::Bytes(key.as_bytes().to_vec())))?;
    Array::from_value(v)
}

/// Reads a NOCS GT pickle (`gt_RTs`, `gt_scales`, `gt_class_ids`, and when
/// present `gt_bboxes` and `gt_handle_visibility`).
///
/// # Errors
/// [`EvalError::Io`] for an unreadable file, [`EvalError::Format`] naming
/// the key for anything that is not the expected array.
pub fn load_gt_pickle(path: &Path) -> Result<Vec<PickleObject>, EvalError> {
    let bytes = std::fs::read(path).map_err(|e| EvalError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let fmt = |reason: String| EvalError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let value = serde_pickle::value_from_slice(
        &bytes,
        DeOptions::new()
            .replace_unresolved_globals()
            .decode_strings(),
    )
    .map_err(|e| fmt(format!("not a readable pickle: {e}")))?;
    let Value::Dict(dict) = value else {
        return Err(fmt("the pickle is not a dict".into()));
    };
    let need = |key: &str| {
        key_array(&dict, key)
            .ok_or_else(|| fmt(format!("missing or malformed numpy array `{key}`")))
    };
    let (rts, scales, ids) = (need("gt_RTs")?, need("gt_scales")?, need("gt_class_ids")?);
    let n = ids.len();
    if rts.len() != 16 * n || scales.len() != 3 * n {
        return Err(fmt(format!(
            "gt_RTs {:?}, gt_scales {:?} do not match {n} gt_class_ids",
            rts.shape, scales.shape
        )));
    }
    let (rt, sc, id) = (
        rts.floats("gt_RTs", path)?,
        scales.floats("gt_scales", path)?,
        ids.ints("gt_class_ids", path)?,
    );
    let boxes = match key_array(&dict, "gt_bboxes") {
        Some(b) if b.len() == 4 * n => Some(b.ints("gt_bboxes", path)?),
        _ => None,
    };
    let handles = match key_array(&dict, "gt_handle_visibility") {
        Some(h) if h.len() == n => Some(h.ints("gt_handle_visibility", path)?),
        _ => None,
    };
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let category = u32::try_from(id[i])
            .ok()
            .and_then(Category::from_nocs_id)
            .ok_or_else(|| fmt(format!("gt_class_ids[{i}] = {} is not a NOCS class", id[i])))?;
        let m = Matrix4::from_row_slice(&rt[16 * i..16 * i + 16]);
        let pose = Sim3::from_matrix(&m).map_err(|e| fmt(format!("gt_RTs[{i}]: {e}")))?;
        let bbox = boxes.as_ref().and_then(|b| {
            let c: Vec<u32> = b[4 * i..4 * i + 4]
                .iter()
                .map(|v| u32::try_from(*v).unwrap_or(0))
                .collect();
            (c[3] > c[1] && c[2] > c[0]).then(|| (c[1], c[0], c[3], c[2]))
        });
        out.push(PickleObject {
            category,
            pose,
            extents: Vector3::new(sc[3 * i], sc[3 * i + 1], sc[3 * i + 2]),
            bbox,
            handle_visible: handles.as_ref().is_some_and(|h| h[i] != 0),
        });
    }
    Ok(out)
}
