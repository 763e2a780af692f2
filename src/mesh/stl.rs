//! STL, binary and ASCII: the triangle soup many URDFs ship as visuals. Corners with the
//! same coordinates are merged into one vertex, so the mesh is connected as authored.

use std::collections::HashMap;
use std::path::Path;

use glam::Vec3;

use super::{MeshError, TriangleMesh};

/// Loads an STL file, binary or ASCII (told apart by the binary layout's exact size).
/// Positions are taken as written (URDF `scale` applies on top); facet normals are
/// ignored, the winding is kept.
pub fn load_stl(path: &Path) -> Result<TriangleMesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let invalid = |message: String| MeshError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let binary_count = bytes
        .get(80..84)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    let corners = match binary_count {
        Some(n) if n.checked_mul(50).and_then(|s| s.checked_add(84)) == Some(bytes.len()) => {
            binary_corners(&bytes[84..], n)
        }
        _ if bytes.starts_with(b"solid") => ascii_corners(&bytes).map_err(invalid)?,
        _ => {
            return Err(invalid(format!(
                "neither binary STL (size {} for {} triangles) nor ASCII STL (no `solid`)",
                bytes.len(),
                binary_count.unwrap_or(0)
            )));
        }
    };
    if corners.is_empty() {
        return Err(invalid("no triangles".into()));
    }
    let mut index: HashMap<[u32; 3], u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut triangles = Vec::with_capacity(corners.len() / 3);
    for tri in corners.chunks_exact(3) {
        let mut t = [0u32; 3];
        for (slot, p) in t.iter_mut().zip(tri) {
            let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
            *slot = *index.entry(key).or_insert_with(|| {
                positions.push(*p);
                (positions.len() - 1) as u32
            });
        }
        triangles.push(t);
    }
    TriangleMesh::new(positions, triangles).map_err(invalid)
}

/// The corners of `n` binary records (normal, three corners, attribute), three per
/// triangle.
fn binary_corners(records: &[u8], n: usize) -> Vec<Vec3> {
    let f = |b: &[u8], i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let mut corners = Vec::with_capacity(3 * n);
    for r in records.chunks_exact(50).take(n) {
        for k in 0..3 {
            let o = 12 + 12 * k;
            corners.push(Vec3::new(f(r, o), f(r, o + 4), f(r, o + 8)));
        }
    }
    corners
}

/// The `vertex x y z` lines of an ASCII file, three per facet.
fn ascii_corners(bytes: &[u8]) -> Result<Vec<Vec3>, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("ASCII STL, not UTF-8: {e}"))?;
    let mut corners = Vec::new();
    for (line_no, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() != Some("vertex") {
            continue;
        }
        let v: Vec<f32> = words
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| format!("line {}: {e}", line_no + 1))?;
        if v.len() != 3 {
            return Err(format!("line {}: a vertex needs 3 numbers", line_no + 1));
        }
        corners.push(Vec3::new(v[0], v[1], v[2]));
    }
    if corners.len() % 3 != 0 {
        return Err(format!("{} vertices, not a multiple of 3", corners.len()));
    }
    Ok(corners)
}

/// Writes `mesh` as binary STL (facet normals from the winding).
pub fn write_stl(path: &Path, mesh: &TriangleMesh) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(84 + 50 * mesh.triangles.len());
    let mut header = [0u8; 80];
    let tag = b"beliefscope binary STL";
    header[..tag.len()].copy_from_slice(tag);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(mesh.triangles.len() as u32).to_le_bytes());
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
        let normal = (b - a).cross(c - a).normalize_or_zero();
        for v in [normal, a, b, c] {
            for x in v.to_array() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    std::fs::write(path, out)
}
