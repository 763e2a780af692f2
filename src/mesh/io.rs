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
    let (models, _materials) = tobj::load_obj(path, &options).map_err(|e| MeshError::Read {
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
