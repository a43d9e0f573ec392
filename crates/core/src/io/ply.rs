//! PLY meshes (the BOP datasets' model format): ASCII and binary (little
//! and big endian) readers for `vertex` (`x y z`, optional `nx ny nz`,
//! `red green blue` and `texture_u texture_v` / `s t`) and `face`
//! (`vertex_indices` or `vertex_index` lists, polygons fanned into
//! triangles); other elements and properties are skipped. The writer
//! writes binary little-endian PLY with positions, normals and colours.

use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::{CoreError, Mesh, Result};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Binary { little: bool },
}

/// Values of one element, read one at a time.
trait Source {
    fn scalar(&mut self, t: Scalar) -> std::result::Result<f64, String>;
}

struct Ascii<'a> {
    words: std::str::SplitAsciiWhitespace<'a>,
}

impl Source for Ascii<'_> {
    fn scalar(&mut self, _: Scalar) -> std::result::Result<f64, String> {
        let w = self
            .words
            .next()
            .ok_or_else(|| "the data ends before the header's elements do".to_string())?;
        w.parse::<f64>()
            .map_err(|e| format!("{w:?} is not a number ({e})"))
    }
}

struct Binary<'a> {
    bytes: &'a [u8],
    at: usize,
    little: bool,
}

impl Source for Binary<'_> {
    fn scalar(&mut self, t: Scalar) -> std::result::Result<f64, String> {
        let n = t.size();
        let b = self
            .bytes
            .get(self.at..self.at + n)
            .ok_or_else(|| "the data ends before the header's elements do".to_string())?;
        self.at += n;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if !self.little {
            a[..n].reverse();
        }
        Ok(match t {
            Scalar::I8 => f64::from(a[0] as i8),
            Scalar::U8 => f64::from(a[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([a[0], a[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([a[0], a[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }
}

fn header(bytes: &[u8]) -> std::result::Result<(Format, Vec<Element>, usize), String> {
    const END: &[u8] = b"end_header";
    let end = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or("no end_header line: not a PLY file")?;
    let mut body = end + END.len();
    // The header ends with the line break after end_header (\n or \r\n).
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let text = std::str::from_utf8(&bytes[..end]).map_err(|_| "the header is not text")?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err("the first line is not `ply`: not a PLY file".into());
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let w: Vec<&str> = line.split_ascii_whitespace().collect();
        match w.as_slice() {
            [] | ["comment" | "obj_info", ..] => {}
            ["format", f, _] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Binary { little: true },
                    "binary_big_endian" => Format::Binary { little: false },
                    _ => return Err(format!("unknown format {f:?}")),
                });
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_string(),
                count: count
                    .parse()
                    .map_err(|_| format!("element {name}: count {count:?} is not a number"))?,
                properties: Vec::new(),
            }),
            ["property", "list", n, t, name] => {
                let e = elements.last_mut().ok_or("a property before any element")?;
                let (n, t) = Scalar::parse(n)
                    .zip(Scalar::parse(t))
                    .ok_or_else(|| format!("property list {name}: unknown type"))?;
                e.properties.push(Property::List((*name).to_string(), n, t));
            }
            ["property", t, name] => {
                let e = elements.last_mut().ok_or("a property before any element")?;
                let t = Scalar::parse(t)
                    .ok_or_else(|| format!("property {name}: unknown type {t:?}"))?;
                e.properties.push(Property::Scalar((*name).to_string(), t));
            }
            _ => return Err(format!("unexpected header line {line:?}")),
        }
    }
    let format = format.ok_or("no format line in the header")?;
    Ok((format, elements, body))
}

/// Parses PLY bytes (see the module docs).
fn parse(bytes: &[u8]) -> std::result::Result<Mesh, String> {
    let (format, elements, body) = header(bytes)?;
    let rest = &bytes[body..];
    let text;
    let mut ascii;
    let mut binary;
    let src: &mut dyn Source = match format {
        Format::Ascii => {
            text = std::str::from_utf8(rest).map_err(|_| "the ASCII data is not text")?;
            ascii = Ascii {
                words: text.split_ascii_whitespace(),
            };
            &mut ascii
        }
        Format::Binary { little } => {
            binary = Binary {
                bytes: rest,
                at: 0,
                little,
            };
            &mut binary
        }
    };
    let mut mesh = Mesh {
        positions: Vec::new(),
        triangles: Vec::new(),
        normals: None,
        uvs: None,
        colors: None,
        texture: None,
    };
    let (mut normals, mut colors, mut uvs) = (Vec::new(), Vec::new(), Vec::new());
    for e in &elements {
        // Every value of an element costs at least one byte (or one word),
        // so a count beyond the data is an error, not an allocation.
        if e.count > rest.len() {
            return Err(format!(
                "element {} claims {} entries in {} bytes of data",
                e.name,
                e.count,
                rest.len()
            ));
        }
        let is_vertex = e.name == "vertex";
        for _ in 0..e.count {
            let mut v = [f64::NAN; 11]; // x y z nx ny nz r g b u v
            for p in &e.properties {
                match p {
                    Property::Scalar(name, t) => {
                        let x = src.scalar(*t)?;
                        let slot = match name.as_str() {
                            "x" => 0,
                            "y" => 1,
                            "z" => 2,
                            "nx" => 3,
                            "ny" => 4,
                            "nz" => 5,
                            "red" | "r" => 6,
                            "green" | "g" => 7,
                            "blue" | "b" => 8,
                            "texture_u" | "s" | "u" => 9,
                            "texture_v" | "t" | "v" => 10,
                            _ => continue,
                        };
                        if is_vertex {
                            v[slot] = if (6..9).contains(&slot)
                                && !matches!(t, Scalar::F32 | Scalar::F64)
                            {
                                x / 255.0
                            } else {
                                x
                            };
                        }
                    }
                    Property::List(name, n, t) => {
                        let n = src.scalar(*n)?;
                        if !(n >= 0.0 && n <= rest.len() as f64 && n.fract() == 0.0) {
                            return Err(format!(
                                "a list of {n} entries in {} bytes of data",
                                rest.len()
                            ));
                        }
                        let mut ids = Vec::with_capacity(n as usize);
                        for _ in 0..n as usize {
                            ids.push(src.scalar(*t)?);
                        }
                        if e.name == "face" && (name == "vertex_indices" || name == "vertex_index")
                        {
                            let ids: Vec<u32> = ids
                                .iter()
                                .map(|&i| {
                                    (i >= 0.0 && i <= f64::from(u32::MAX) && i.fract() == 0.0)
                                        .then_some(i as u32)
                                        .ok_or_else(|| {
                                            format!("face index {i} is not a vertex index")
                                        })
                                })
                                .collect::<std::result::Result<_, _>>()?;
                            for k in 1..ids.len().saturating_sub(1) {
                                mesh.triangles.push([ids[0], ids[k], ids[k + 1]]);
                            }
                        }
                    }
                }
            }
            if is_vertex {
                mesh.positions
                    .push(Point3::new(v[0] as f32, v[1] as f32, v[2] as f32));
                normals.push(Vector3::new(v[3] as f32, v[4] as f32, v[5] as f32));
                colors.push([v[6] as f32, v[7] as f32, v[8] as f32]);
                uvs.push([v[9] as f32, v[10] as f32]);
            }
        }
    }
    let all =
        |f: &dyn Fn(usize) -> bool| !mesh.positions.is_empty() && (0..mesh.positions.len()).all(f);
    if all(&|i| normals[i].iter().all(|c| c.is_finite())) {
        mesh.normals = Some(normals);
    }
    if all(&|i| colors[i].iter().all(|c| c.is_finite())) {
        mesh.colors = Some(colors);
    }
    if uvs.iter().any(|u| u.iter().all(|c| c.is_finite())) {
        mesh.uvs = Some(
            uvs.into_iter()
                .map(|u| {
                    if u.iter().all(|c| c.is_finite()) {
                        u
                    } else {
                        Mesh::NO_UV
                    }
                })
                .collect(),
        );
    }
    if mesh.positions.iter().any(|p| p.iter().any(|c| c.is_nan())) {
        return Err("a vertex lacks x, y or z".into());
    }
    Ok(mesh)
}

/// Loads a PLY mesh (ASCII or binary; see the module docs). Texture
/// images are not loaded.
///
/// # Errors
/// [`CoreError::MeshParse`] naming the file and what is wrong,
/// [`CoreError::InvalidMesh`] for invalid content (out-of-range indices).
pub fn load_ply(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CoreError::MeshParse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let mesh = parse(&bytes).map_err(|reason| CoreError::MeshParse {
        path: path.to_path_buf(),
        reason,
    })?;
    mesh.validate()?;
    Ok(mesh)
}

/// The PLY bytes of `mesh`: binary little endian, positions (float),
/// normals when present (float) and colours when present (uchar).
pub fn ply_bytes(mesh: &Mesh) -> Vec<u8> {
    let normals = mesh.normals.as_ref();
    let colors = mesh.colors.as_ref();
    let mut h = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by universal6d\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        mesh.positions.len()
    );
    if normals.is_some() {
        h += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if colors.is_some() {
        h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    h += &format!(
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.triangles.len()
    );
    let mut out = h.into_bytes();
    for (i, p) in mesh.positions.iter().enumerate() {
        for c in p.iter() {
            out.extend(c.to_le_bytes());
        }
        if let Some(n) = normals.and_then(|n| n.get(i)) {
            for c in n.iter() {
                out.extend(c.to_le_bytes());
            }
        }
        if let Some(c) = colors.and_then(|c| c.get(i)) {
            out.extend(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            out.extend((*i as i32).to_le_bytes());
        }
    }
    out
}

/// Writes `mesh` as binary little-endian PLY ([`ply_bytes`]).
///
/// # Errors
/// [`CoreError::MeshParse`] naming the file when it cannot be written.
pub fn save_ply(mesh: &Mesh, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, ply_bytes(mesh)).map_err(|e| CoreError::MeshParse {
        path: path.to_path_buf(),
        reason: format!("cannot write: {e}"),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proptest::prelude::*;

    /// A square in ASCII, as BOP's tools write models: a quad fanned into
    /// two triangles, uchar colours, an extra element skipped.
    const SQUARE: &str = "ply\nformat ascii 1.0\ncomment a square\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n0 0 0 0 0 1 255 0 0\n10 0 0 0 0 1 0 255 0\n10 10 0 0 0 1 0 0 255\n0 10 0 0 0 1 51 51 51\n4 0 1 2 3\n0 1\n";

    #[test]
    fn an_ascii_square_reads_with_its_values() {
        let m = parse(SQUARE.as_bytes()).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.positions[2], Point3::new(10.0, 10.0, 0.0));
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.normals.as_ref().unwrap()[1], Vector3::new(0.0, 0.0, 1.0));
        assert_eq!(m.colors.as_ref().unwrap()[3], [0.2, 0.2, 0.2]);
        assert!(m.uvs.is_none());
    }

    #[test]
    fn binary_round_trips_and_big_endian_reads() {
        let mut m = parse(SQUARE.as_bytes()).unwrap();
        m.positions[1].x = -1.25e-3;
        let back = parse(&ply_bytes(&m)).unwrap();
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.normals, m.normals);
        assert_eq!(back.colors, m.colors);
        let mut be = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar uint vertex_index\nend_header\n".to_vec();
        for v in [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.5] {
            be.extend(v.to_be_bytes());
        }
        be.push(3);
        for i in [2u32, 1, 0] {
            be.extend(i.to_be_bytes());
        }
        let m = parse(&be).unwrap();
        assert_eq!(m.positions[2], Point3::new(7.0, 8.0, 9.5));
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
    }

    #[test]
    fn broken_files_say_what_is_wrong() {
        let e = |b: &[u8]| parse(b).unwrap_err();
        assert!(e(b"solid x").contains("end_header"));
        assert!(e(b"ply\nformat weird 1.0\nend_header\n").contains("unknown format"));
        let short = SQUARE.replace("4 0 1 2 3\n0 1\n", "4 0 1");
        assert!(e(short.as_bytes()).contains("ends before"));
        let huge = "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nend_header\n";
        assert!(e(huge.as_bytes()).contains("claims"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let _ = parse(&bytes);
        }

        #[test]
        fn arbitrary_bodies_after_a_valid_header_never_panic(body in proptest::collection::vec(any::<u8>(), 0..200), ascii in any::<bool>()) {
            let mut b = if ascii {
                SQUARE.split("end_header\n").next().unwrap().to_string() + "end_header\n"
            } else {
                "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n".to_string()
            }.into_bytes();
            b.extend(body);
            let _ = parse(&b);
        }
    }
}
