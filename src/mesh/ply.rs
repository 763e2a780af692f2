//! PLY meshes (ASCII and binary little-endian): vertex positions, optional vertex colours,
//! and triangle faces, as the BOP datasets ship their models (in millimetres).

use std::io::{BufRead, Read};
use std::path::Path;

use glam::Vec3;

use super::{MeshError, TriangleMesh};

#[derive(Clone, Copy, PartialEq)]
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
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// A PLY mesh with its vertex colours (when the file has them).
#[derive(Debug, Clone, PartialEq)]
pub struct PlyMesh {
    /// The mesh, positions scaled by the factor given to [`load_ply`].
    pub mesh: TriangleMesh,
    /// Per-vertex RGB, when the file has `red`, `green`, `blue`.
    pub colors: Option<Vec<[u8; 3]>>,
}

/// Loads a PLY file, multiplying positions by `scale` (0.001 for BOP's millimetres).
/// Polygons with more than three corners are fanned into triangles.
pub fn load_ply(path: &Path, scale: f32) -> Result<PlyMesh, MeshError> {
    let invalid = |message: String| MeshError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut reader = std::io::BufReader::new(file);
    let mut line = String::new();
    let read_line = |reader: &mut std::io::BufReader<std::fs::File>, line: &mut String| {
        line.clear();
        reader
            .read_line(line)
            .map_err(|e| invalid(format!("header: {e}")))
            .and_then(|n| {
                if n == 0 {
                    Err(invalid("header ends early".into()))
                } else {
                    Ok(())
                }
            })
    };
    read_line(&mut reader, &mut line)?;
    if line.trim() != "ply" {
        return Err(invalid("not a PLY file (no `ply` magic)".into()));
    }
    let mut binary = false;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        read_line(&mut reader, &mut line)?;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", "ascii", _] => binary = false,
            ["format", "binary_little_endian", _] => binary = true,
            ["format", other, _] => {
                return Err(invalid(format!("format `{other}` is not supported")));
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| invalid(format!("bad element count `{count}`")))?,
                properties: Vec::new(),
            }),
            ["property", "list", count, item, name] => {
                let (c, i) = (Scalar::parse(count), Scalar::parse(item));
                let (Some(c), Some(i), Some(e)) = (c, i, elements.last_mut()) else {
                    return Err(invalid(format!("bad list property `{}`", line.trim())));
                };
                e.properties.push(Property::List(name.to_string(), c, i));
            }
            ["property", kind, name] => {
                let (Some(k), Some(e)) = (Scalar::parse(kind), elements.last_mut()) else {
                    return Err(invalid(format!("bad property `{}`", line.trim())));
                };
                e.properties.push(Property::Scalar(name.to_string(), k));
            }
            ["end_header"] => break,
            _ => return Err(invalid(format!("unexpected header line `{}`", line.trim()))),
        }
    }
    let mut rest = Vec::new();
    reader
        .read_to_end(&mut rest)
        .map_err(|e| invalid(format!("body: {e}")))?;
    // Every entry of an element with properties takes at least one byte of the body, so
    // more entries than bytes is a corrupt header; the bound also keeps an element without
    // properties (whose entries take nothing) from looping or allocating without end.
    let entries = elements
        .iter()
        .try_fold(0usize, |sum, e| sum.checked_add(e.count));
    if entries.is_none_or(|n| n > rest.len()) {
        let claims: Vec<String> = elements
            .iter()
            .map(|e| format!("{} {}", e.count, e.name))
            .collect();
        return Err(invalid(format!(
            "the header claims {} entries, more than the body's {} bytes can hold",
            claims.join(" + "),
            rest.len()
        )));
    }
    let body_len = rest.len();
    let text;
    let mut tokens: Box<dyn Iterator<Item = &str>> = if binary {
        Box::new(std::iter::empty())
    } else {
        text = String::from_utf8_lossy(&rest).into_owned();
        Box::new(text.split_ascii_whitespace())
    };
    let mut offset = 0usize;
    let mut next =
        |kind: Scalar, tokens: &mut Box<dyn Iterator<Item = &str>>| -> Result<f64, MeshError> {
            if binary {
                let n = kind.size();
                let bytes = rest
                    .get(offset..offset + n)
                    .ok_or_else(|| invalid("the body is truncated".into()))?;
                offset += n;
                Ok(kind.read_le(bytes))
            } else {
                tokens
                    .next()
                    .ok_or_else(|| invalid("the body is truncated".into()))?
                    .parse::<f64>()
                    .map_err(|e| invalid(format!("body: {e}")))
            }
        };
    let mut positions = Vec::new();
    let mut colors = Vec::new();
    let mut has_colors = false;
    let mut triangles = Vec::new();
    for element in &elements {
        for _ in 0..element.count {
            let mut xyz = [0.0f32; 3];
            let mut rgb = [0u8; 3];
            for p in &element.properties {
                match p {
                    Property::Scalar(name, kind) => {
                        let v = next(*kind, &mut tokens)?;
                        match (element.name.as_str(), name.as_str()) {
                            ("vertex", "x") => xyz[0] = v as f32,
                            ("vertex", "y") => xyz[1] = v as f32,
                            ("vertex", "z") => xyz[2] = v as f32,
                            ("vertex", "red") => rgb[0] = v as u8,
                            ("vertex", "green") => rgb[1] = v as u8,
                            ("vertex", "blue") => rgb[2] = v as u8,
                            _ => {}
                        }
                    }
                    Property::List(name, count, item) => {
                        let c = next(*count, &mut tokens)?;
                        // Each item takes at least one byte, so a count past the body's
                        // length is corrupt (and must not size an allocation).
                        if !(c >= 0.0 && c.fract() == 0.0 && c <= body_len as f64) {
                            return Err(invalid(format!(
                                "a `{name}` list claims {c} items, but the body has \
                                 {body_len} bytes"
                            )));
                        }
                        let n = c as usize;
                        let indices = element.name == "face"
                            && (name == "vertex_indices" || name == "vertex_index");
                        let mut corners = Vec::with_capacity(n);
                        for _ in 0..n {
                            let v = next(*item, &mut tokens)?;
                            if indices
                                && !(v >= 0.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX))
                            {
                                return Err(invalid(format!(
                                    "a face lists {v}, not a vertex index"
                                )));
                            }
                            corners.push(v as u32);
                        }
                        if indices {
                            for k in 1..n.saturating_sub(1) {
                                triangles.push([corners[0], corners[k], corners[k + 1]]);
                            }
                        }
                    }
                }
            }
            if element.name == "vertex" {
                positions.push(Vec3::from(xyz) * scale);
                colors.push(rgb);
            }
        }
        if element.name == "vertex" {
            has_colors = element
                .properties
                .iter()
                .any(|p| matches!(p, Property::Scalar(n, _) if n == "red"));
        }
    }
    let mesh = TriangleMesh::new(positions, triangles).map_err(invalid)?;
    if mesh.triangles.is_empty() {
        return Err(invalid("no faces".into()));
    }
    Ok(PlyMesh {
        mesh,
        colors: has_colors.then_some(colors),
    })
}

/// Writes a binary little-endian PLY with positions divided by `scale` and optional vertex
/// colours (the inverse of [`load_ply`]).
pub fn write_ply(
    path: &Path,
    mesh: &TriangleMesh,
    colors: Option<&[[u8; 3]]>,
    scale: f32,
) -> std::io::Result<()> {
    let mut out = Vec::new();
    out.extend_from_slice(
        b"ply\nformat binary_little_endian 1.0\ncomment written by beliefscope\n",
    );
    out.extend_from_slice(format!("element vertex {}\n", mesh.positions.len()).as_bytes());
    out.extend_from_slice(b"property float x\nproperty float y\nproperty float z\n");
    if colors.is_some() {
        out.extend_from_slice(b"property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    out.extend_from_slice(format!("element face {}\n", mesh.triangles.len()).as_bytes());
    out.extend_from_slice(b"property list uchar int vertex_indices\nend_header\n");
    for (i, p) in mesh.positions.iter().enumerate() {
        for v in (*p / scale).to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(c) = colors {
            out.extend_from_slice(&c.get(i).copied().unwrap_or([128, 128, 128]));
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    std::fs::write(path, out)
}
