//! Preparing an ONNX ViT for dense features, by editing the model's protobuf
//! at the wire level (no ONNX schema crate, every field it does not touch is
//! copied byte for byte):
//!
//! * the image input gets symbolic batch, height and width
//!   (`batch`, `height`, `width`), so any multiple of the patch size works;
//! * the graph outputs become the requested intermediate tensors (for
//!   DINOv2 exported from Hugging Face: `/backbone/encoder/layer.{i}/Add_1_output_0`,
//!   the token sequence after block `i`);
//! * nodes and initializers that do not feed those outputs (the original
//!   head) are dropped.
//!
//! Field numbers follow `onnx.proto` (ModelProto.graph = 7; GraphProto.node
//! = 1, initializer = 5, input = 11, output = 12, value_info = 13;
//! NodeProto.input = 1, output = 2; TensorProto.name = 8; ValueInfoProto.name
//! = 1, type = 2).

use std::collections::HashSet;

use crate::Features2dError;

/// One field of a protobuf message: number, wire type and payload.
#[derive(Debug, Clone)]
struct Field<'a> {
    number: u64,
    wire: u8,
    /// The payload: for varints the encoded varint, for length-delimited the
    /// content (without the length), for fixed types the raw bytes.
    data: &'a [u8],
}

fn bad(msg: &str) -> Features2dError {
    Features2dError::Onnx(format!("malformed ONNX model: {msg}"))
}

fn read_varint(buf: &[u8], pos: &mut usize) -> Result<u64, Features2dError> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf.get(*pos).ok_or_else(|| bad("truncated varint"))?;
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(bad("varint too long"))
}

fn parse(buf: &[u8]) -> Result<Vec<Field<'_>>, Features2dError> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let key = read_varint(buf, &mut pos)?;
        let (number, wire) = (key >> 3, (key & 7) as u8);
        let start = pos;
        let data = match wire {
            0 => {
                read_varint(buf, &mut pos)?;
                buf.get(start..pos)
            }
            1 => {
                pos += 8;
                buf.get(start..pos)
            }
            2 => {
                let len = usize::try_from(read_varint(buf, &mut pos)?)
                    .map_err(|_| bad("length overflow"))?;
                let s = pos;
                pos = pos.checked_add(len).ok_or_else(|| bad("length overflow"))?;
                buf.get(s..pos)
            }
            5 => {
                pos += 4;
                buf.get(start..pos)
            }
            _ => return Err(bad(&format!("unsupported wire type {wire}"))),
        }
        .ok_or_else(|| bad("truncated field"))?;
        out.push(Field { number, wire, data });
    }
    Ok(out)
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn put_field(out: &mut Vec<u8>, number: u64, wire: u8, data: &[u8]) {
    put_varint(out, (number << 3) | u64::from(wire));
    if wire == 2 {
        put_varint(out, data.len() as u64);
    }
    out.extend_from_slice(data);
}

fn put_bytes(out: &mut Vec<u8>, number: u64, data: &[u8]) {
    put_field(out, number, 2, data);
}

fn strings(fields: &[Field<'_>], number: u64) -> Vec<String> {
    fields
        .iter()
        .filter(|f| f.number == number && f.wire == 2)
        .map(|f| String::from_utf8_lossy(f.data).into_owned())
        .collect()
}

/// `TensorShapeProto.Dimension` with a symbolic name.
fn dim_param(name: &str) -> Vec<u8> {
    let mut d = Vec::new();
    put_bytes(&mut d, 2, name.as_bytes());
    d
}

/// `TensorShapeProto.Dimension` with a fixed size.
fn dim_value(v: u64) -> Vec<u8> {
    let mut d = Vec::new();
    put_field(&mut d, 1, 0, &{
        let mut x = Vec::new();
        put_varint(&mut x, v);
        x
    });
    d
}

/// A float `ValueInfoProto` with the given dimensions (None = no shape).
fn value_info(name: &str, dims: Option<&[Vec<u8>]>) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims.unwrap_or(&[]) {
        put_bytes(&mut shape, 1, d);
    }
    let mut tensor = Vec::new();
    put_field(&mut tensor, 1, 0, &[1]); // elem_type FLOAT
    if dims.is_some() {
        put_bytes(&mut tensor, 2, &shape);
    }
    let mut ty = Vec::new();
    put_bytes(&mut ty, 1, &tensor);
    let mut vi = Vec::new();
    put_bytes(&mut vi, 1, name.as_bytes());
    put_bytes(&mut vi, 2, &ty);
    vi
}

/// Summary of a model: its input names and the names of every tensor its
/// nodes produce (to choose outputs from).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OnnxSummary {
    /// Graph input names (initializers excluded).
    pub inputs: Vec<String>,
    /// Graph output names.
    pub outputs: Vec<String>,
    /// Number of nodes.
    pub nodes: usize,
    /// Every tensor produced by a node, in graph order.
    pub produced: Vec<String>,
}

fn graph_of<'a>(model: &'a [Field<'a>]) -> Result<&'a [u8], Features2dError> {
    model
        .iter()
        .find(|f| f.number == 7 && f.wire == 2)
        .map(|f| f.data)
        .ok_or_else(|| bad("no graph"))
}

/// Reads the structure of an ONNX model.
///
/// # Errors
/// [`Features2dError::Onnx`] for bytes that are not an ONNX model.
pub fn summarize(model_bytes: &[u8]) -> Result<OnnxSummary, Features2dError> {
    let model = parse(model_bytes)?;
    let graph = parse(graph_of(&model)?)?;
    let inits: HashSet<String> = graph
        .iter()
        .filter(|f| f.number == 5)
        .filter_map(|f| parse(f.data).ok())
        .flat_map(|t| strings(&t, 8))
        .collect();
    let names = |n: u64| -> Vec<String> {
        graph
            .iter()
            .filter(|f| f.number == n)
            .filter_map(|f| parse(f.data).ok())
            .flat_map(|v| strings(&v, 1))
            .collect()
    };
    let mut produced = Vec::new();
    let mut nodes = 0;
    for f in graph.iter().filter(|f| f.number == 1) {
        nodes += 1;
        produced.extend(strings(&parse(f.data)?, 2));
    }
    Ok(OnnxSummary {
        inputs: names(11)
            .into_iter()
            .filter(|n| !inits.contains(n))
            .collect(),
        outputs: names(12),
        nodes,
        produced,
    })
}

/// Rewrites an image model for dense features: symbolic `[batch, 3,
/// height, width]` input `input_name`, graph outputs `outputs` (float
/// tensors the nodes produce), and everything that does not feed them
/// dropped.
///
/// # Errors
/// [`Features2dError::Onnx`] when the bytes are not an ONNX model, the input
/// does not exist, or a requested output is produced by no node.
pub fn prepare_vit(
    model_bytes: &[u8],
    input_name: &str,
    outputs: &[String],
) -> Result<Vec<u8>, Features2dError> {
    let model = parse(model_bytes)?;
    let graph = parse(graph_of(&model)?)?;
    // Nodes with their inputs and outputs.
    let nodes: Vec<(&Field<'_>, Vec<String>, Vec<String>)> = graph
        .iter()
        .filter(|f| f.number == 1)
        .map(|f| parse(f.data).map(|n| (f, strings(&n, 1), strings(&n, 2))))
        .collect::<Result<_, _>>()?;
    let produced: HashSet<&str> = nodes
        .iter()
        .flat_map(|(_, _, o)| o.iter().map(String::as_str))
        .collect();
    if let Some(missing) = outputs.iter().find(|o| !produced.contains(o.as_str())) {
        return Err(Features2dError::Onnx(format!(
            "no node produces `{missing}`; list candidates with `universal6d models inspect`"
        )));
    }
    let input_exists = graph.iter().filter(|f| f.number == 11).any(|f| {
        parse(f.data)
            .map(|v| strings(&v, 1).iter().any(|n| n == input_name))
            .unwrap_or(false)
    });
    if !input_exists {
        return Err(Features2dError::Onnx(format!(
            "the model has no input `{input_name}`"
        )));
    }
    // Backward reachability from the requested outputs.
    let mut needed: HashSet<String> = outputs.iter().cloned().collect();
    let mut keep = vec![false; nodes.len()];
    for (i, (_, ins, outs)) in nodes.iter().enumerate().rev() {
        if outs.iter().any(|o| needed.contains(o)) {
            keep[i] = true;
            needed.extend(ins.iter().cloned());
        }
    }
    let mut g = Vec::with_capacity(model_bytes.len());
    for (i, (f, _, _)) in nodes.iter().enumerate() {
        if keep[i] {
            put_bytes(&mut g, 1, f.data);
        }
    }
    for f in &graph {
        match f.number {
            1 | 12 | 13 => {}
            5 => {
                let name = strings(&parse(f.data)?, 8);
                if name.iter().any(|n| needed.contains(n)) {
                    put_field(&mut g, f.number, f.wire, f.data);
                }
            }
            11 => {
                let vi = parse(f.data)?;
                let name = strings(&vi, 1);
                if name.iter().any(|n| n == input_name) {
                    let dims = [
                        dim_param("batch"),
                        dim_value(3),
                        dim_param("height"),
                        dim_param("width"),
                    ];
                    put_bytes(&mut g, 11, &value_info(input_name, Some(&dims)));
                } else if name.iter().any(|n| needed.contains(n)) {
                    put_field(&mut g, f.number, f.wire, f.data);
                }
            }
            _ => put_field(&mut g, f.number, f.wire, f.data),
        }
    }
    // Token sequences [batch, tokens, channels], all symbolic.
    let out_dims = [
        dim_param("batch"),
        dim_param("tokens"),
        dim_param("channels"),
    ];
    for o in outputs {
        put_bytes(&mut g, 12, &value_info(o, Some(&out_dims)));
    }
    let mut out = Vec::with_capacity(g.len() + 1024);
    for f in &model {
        if f.number == 7 {
            put_bytes(&mut out, 7, &g);
        } else {
            put_field(&mut out, f.number, f.wire, f.data);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny model: x -> Relu -> a -> Neg -> b (graph output b), plus an
    /// unused initializer; checks edits by re-parsing.
    fn tiny() -> Vec<u8> {
        let node = |op: &str, i: &str, o: &str| {
            let mut n = Vec::new();
            put_bytes(&mut n, 1, i.as_bytes());
            put_bytes(&mut n, 2, o.as_bytes());
            put_bytes(&mut n, 4, op.as_bytes());
            n
        };
        let mut init = Vec::new();
        put_bytes(&mut init, 8, b"unused_w");
        let mut g = Vec::new();
        put_bytes(&mut g, 1, &node("Relu", "x", "a"));
        put_bytes(&mut g, 1, &node("Neg", "a", "b"));
        put_bytes(&mut g, 2, b"tiny");
        put_bytes(&mut g, 5, &init);
        put_bytes(
            &mut g,
            11,
            &value_info(
                "x",
                Some(&[dim_value(1), dim_value(3), dim_value(4), dim_value(4)]),
            ),
        );
        put_bytes(&mut g, 12, &value_info("b", None));
        let mut m = Vec::new();
        put_field(&mut m, 1, 0, &[7]);
        put_bytes(&mut m, 7, &g);
        m
    }

    #[test]
    fn keeps_only_what_feeds_the_new_outputs() {
        let m = tiny();
        let s = summarize(&m).unwrap();
        assert_eq!(
            (s.nodes, s.inputs.clone(), s.outputs.clone()),
            (2, vec!["x".to_string()], vec!["b".to_string()])
        );
        let p = prepare_vit(&m, "x", &["a".to_string()]).unwrap();
        let s2 = summarize(&p).unwrap();
        assert_eq!(s2.nodes, 1);
        assert_eq!(s2.outputs, vec!["a".to_string()]);
        assert_eq!(s2.produced, vec!["a".to_string()]);
        // The unused initializer is gone, the ir_version kept.
        let model = parse(&p).unwrap();
        assert_eq!(model[0].number, 1);
        let graph = parse(graph_of(&model).unwrap()).unwrap();
        assert!(graph.iter().all(|f| f.number != 5));
        // Symbolic H and W.
        let input = graph.iter().find(|f| f.number == 11).unwrap();
        let text = String::from_utf8_lossy(input.data);
        assert!(text.contains("height") && text.contains("width") && text.contains("batch"));
    }

    #[test]
    fn errors_name_the_problem() {
        let m = tiny();
        assert!(
            prepare_vit(&m, "x", &["nope".to_string()])
                .unwrap_err()
                .to_string()
                .contains("nope")
        );
        assert!(prepare_vit(&m, "y", &["a".to_string()]).is_err());
        assert!(summarize(&m[..m.len() / 2]).is_err());
        assert!(summarize(b"not a model at all").is_err());
    }
}
