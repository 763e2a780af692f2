//! Reading meshes and point sets from files.

use std::path::Path;

use glam::Vec3;

use super::{MeshError, TriangleMesh};

/// Loads the triangles of an OBJ file (every object and group, triangulated; materials
/// and texture coordinates are ignored). Positions are taken as metres, as in the
/// YCB-Video models.
pub fn load_obj(path: &Path) -> Result<TriangleMesh, MeshError> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let text = std::fs::read_to_string(path).map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    check_obj_indices(&text).map_err(|message| MeshError::Invalid {
        path: path.to_path_buf(),
        message,
    })?;
    // Material libraries are ignored, so they are never opened: an `mtllib` line could
    // name any file (`/dev/zero` would be read without end).
    let (models, _materials) = tobj::load_obj_buf(&mut text.as_bytes(), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut mesh = TriangleMesh::default();
    for model in &models {
        let m = &model.mesh;
        if m.positions.len() % 3 != 0 || m.indices.len() % 3 != 0 {
            return Err(MeshError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "object `{}` has a truncated position or index list",
                    model.name
                ),
            });
        }
        let part = TriangleMesh::new(
            m.positions
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2]))
                .collect(),
            m.indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect(),
        )
        .map_err(|message| MeshError::Invalid {
            path: path.to_path_buf(),
            message: format!("object `{}`: {message}", model.name),
        })?;
        mesh.append(&part);
    }
    if mesh.triangles.is_empty() {
        return Err(MeshError::Invalid {
            path: path.to_path_buf(),
            message: "no triangles".into(),
        });
    }
    Ok(mesh)
}

/// Checks the indices of the face and line records, which `tobj` resolves unchecked: a
/// relative index reaching before the first record, or an absolute one past the last,
/// wraps or overflows there. Indices are 1-based; negative ones count back from the
/// records read so far.
fn check_obj_indices(text: &str) -> Result<(), String> {
    const KINDS: [&str; 3] = ["vertex", "texture coordinate", "normal"];
    let mut total = [0usize; 3];
    for line in text.lines() {
        match line.split_whitespace().next() {
            Some("v") => total[0] += 1,
            Some("vt") => total[1] += 1,
            Some("vn") => total[2] += 1,
            _ => {}
        }
    }
    let mut seen = [0usize; 3];
    for (line_no, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => seen[0] += 1,
            Some("vt") => seen[1] += 1,
            Some("vn") => seen[2] += 1,
            Some("f" | "l") => {
                for word in words {
                    for (k, part) in word.split('/').enumerate().take(3) {
                        // Empty parts (`1//2`) and unparsable ones are tobj's to report;
                        // without any texture coordinates or normals it ignores their
                        // indices.
                        let Ok(i) = part.parse::<i64>() else {
                            continue;
                        };
                        if k > 0 && total[k] == 0 {
                            continue;
                        }
                        let ok = match i {
                            0 => false,
                            i if i < 0 => i.unsigned_abs() <= seen[k] as u64,
                            i => i.unsigned_abs() <= total[k] as u64,
                        };
                        if !ok {
                            return Err(format!(
                                "line {}: {} index {i} is out of range ({} in the file, {} \
                                 before this line)",
                                line_no + 1,
                                KINDS[k],
                                total[k],
                                seen[k]
                            ));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// Loads a YCB-Video `points.xyz` file: one `x y z` point per line, metres, object frame.
pub fn load_xyz(path: &Path) -> Result<Vec<Vec3>, MeshError> {
    let text = std::fs::read_to_string(path).map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut points = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let values: Vec<f32> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| MeshError::Invalid {
                path: path.to_path_buf(),
                message: format!("line {}: {e}", i + 1),
            })?;
        match values[..] {
            [x, y, z, ..] if x.is_finite() && y.is_finite() && z.is_finite() => {
                points.push(Vec3::new(x, y, z))
            }
            _ => {
                return Err(MeshError::Invalid {
                    path: path.to_path_buf(),
                    message: format!(
                        "line {}: expected three finite numbers, got `{line}`",
                        i + 1
                    ),
                });
            }
        }
    }
    if points.is_empty() {
        return Err(MeshError::Invalid {
            path: path.to_path_buf(),
            message: "no points".into(),
        });
    }
    Ok(points)
}

/// Writes the mesh as a Wavefront OBJ file (positions and triangles, metres).
pub fn write_obj(path: &Path, mesh: &TriangleMesh) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from("# written by beliefscope\n");
    for p in &mesh.positions {
        let _ = writeln!(text, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    std::fs::write(path, text)
}

/// Writes points as a YCB-Video `points.xyz` file.
pub fn write_xyz(path: &Path, points: &[Vec3]) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let mut text = String::new();
    for p in points {
        let _ = writeln!(text, "{:.6} {:.6} {:.6}", p.x, p.y, p.z);
    }
    std::fs::write(path, text)
}

/// Loads a mesh by its file's extension: `.obj`, `.stl`, `.gltf` / `.glb`, `.ply`
/// (case-insensitive).
pub fn load_mesh(path: &Path) -> Result<TriangleMesh, MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "obj" => load_obj(path),
        "stl" => super::load_stl(path),
        "gltf" | "glb" => super::load_gltf(path),
        "ply" => super::load_ply(path, 1.0).map(|p| p.mesh),
        _ => Err(MeshError::Invalid {
            path: path.to_path_buf(),
            message: format!("unknown mesh format `.{ext}` (known: .obj, .stl, .gltf, .glb, .ply)"),
        }),
    }
}
