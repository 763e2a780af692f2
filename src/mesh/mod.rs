//! Triangle meshes of the tracked objects: loading (OBJ, STL, glTF, PLY, YCB-Video `points.xyz`), the
//! project's own built-in objects, bounds and diameters, area-uniform surface samples
//! (for ADD/ADD-S), and simplification to a triangle budget for rendering.
//!
//! Vertices are in the object frame, metres. Triangles wind counter-clockwise seen from
//! outside (outward normals), which the renderer relies on for back-face culling.

pub mod builtin;
mod gltf;
mod io;
mod ply;
mod simplify;
mod stl;

pub use gltf::load_gltf;
pub use io::{load_mesh, load_obj, load_xyz, write_obj, write_xyz};
pub use ply::{PlyMesh, load_ply, write_ply};
pub use simplify::simplify_to_budget;
pub use stl::{load_stl, write_stl};

use glam::Vec3;
use rand::Rng;

/// A problem reading or building a mesh.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The file could not be read.
    #[error("cannot read mesh {path}: {message}")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The file was read but its contents are unusable.
    #[error("mesh {path}: {message}")]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A built-in object name is unknown.
    #[error("unknown built-in object `{0}`; known: {known}", known = builtin::NAMES.join(", "))]
    UnknownBuiltin(String),
}

/// An axis-aligned box, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// The smallest corner.
    pub min: Vec3,
    /// The largest corner.
    pub max: Vec3,
}

impl Aabb {
    /// The size along each axis.
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// The centre.
    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }
}

/// An indexed triangle mesh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriangleMesh {
    /// Vertex positions in the object frame, metres.
    pub positions: Vec<Vec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriangleMesh {
    /// A mesh from its parts; fails when an index is out of range or a position is not
    /// finite.
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<Self, String> {
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(format!("vertex {i} is not finite: {}", positions[i]));
        }
        let n = positions.len() as u32;
        if let Some(t) = triangles.iter().position(|t| t.iter().any(|&i| i >= n)) {
            return Err(format!(
                "triangle {t} indexes vertex {:?} of {n}",
                triangles[t]
            ));
        }
        Ok(Self {
            positions,
            triangles,
        })
    }

    /// The sphere about the centre of the bounding box (the origin for an empty mesh)
    /// through the farthest vertex: its centre and radius, metres.
    pub fn bounding_sphere(&self) -> (Vec3, f32) {
        let center = self.bounds().map(|b| b.center()).unwrap_or(Vec3::ZERO);
        let radius = self
            .positions
            .iter()
            .map(|p| p.distance(center))
            .fold(0.0f32, f32::max);
        (center, radius)
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The corners of triangle `t`.
    pub fn corners(&self, t: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// The bounding box of the vertices (`None` for an empty mesh).
    pub fn bounds(&self) -> Option<Aabb> {
        let first = *self.positions.first()?;
        let (min, max) = self
            .positions
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        Some(Aabb { min, max })
    }

    /// The largest distance between two vertices, metres (exact, O(n²); for the
    /// thousands of vertices of an object model this takes milliseconds).
    pub fn diameter(&self) -> f32 {
        point_set_diameter(&self.positions)
    }

    /// The signed volume enclosed (positive for outward-wound closed meshes), m³.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// The total surface area, m².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| f64::from(triangle_area(self.corners(t))))
            .sum()
    }

    /// Reverses every triangle's winding.
    pub fn flip_winding(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }

    /// Appends another mesh's triangles.
    pub fn append(&mut self, other: &TriangleMesh) {
        let offset = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + offset)));
    }

    /// Scales every vertex.
    pub fn scaled(mut self, scale: Vec3) -> Self {
        for p in &mut self.positions {
            *p *= scale;
        }
        if scale.x * scale.y * scale.z < 0.0 {
            self.flip_winding();
        }
        self
    }

    /// `n` points drawn uniformly over the surface (area-weighted triangle choice, then
    /// uniform barycentric coordinates), as used for ADD and ADD-S.
    pub fn sample_surface<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<Vec3> {
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0f64;
        for t in 0..self.triangles.len() {
            total += f64::from(triangle_area(self.corners(t)));
            cumulative.push(total);
        }
        if total <= 0.0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let u = rng.random::<f64>() * total;
                let t = cumulative
                    .partition_point(|&c| c <= u)
                    .min(cumulative.len() - 1);
                let [a, b, c] = self.corners(t);
                let (mut r1, mut r2): (f32, f32) = (rng.random(), rng.random());
                if r1 + r2 > 1.0 {
                    r1 = 1.0 - r1;
                    r2 = 1.0 - r2;
                }
                a + (b - a) * r1 + (c - a) * r2
            })
            .collect()
    }
}

/// The area of a triangle, m².
pub fn triangle_area([a, b, c]: [Vec3; 3]) -> f32 {
    0.5 * (b - a).cross(c - a).length()
}

/// The largest distance between two points of a set, metres (exact, O(n²)).
pub fn point_set_diameter(points: &[Vec3]) -> f32 {
    let mut best = 0.0f32;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            best = best.max(p.distance_squared(*q));
        }
    }
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_volume_area_and_diameter() {
        let m = builtin::cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert!((m.signed_volume() - 0.006).abs() < 1e-9);
        assert!((m.area() - 2.0 * (0.02 + 0.03 + 0.06)).abs() < 1e-7);
        let d = (0.01f32 + 0.04 + 0.09).sqrt();
        assert!((m.diameter() - d).abs() < 1e-6);
        let b = m.bounds().expect("vertices");
        assert!((b.extent() - Vec3::new(0.1, 0.2, 0.3)).length() < 1e-6);
    }

    #[test]
    fn bad_indices_and_nan_vertices_are_rejected() {
        assert!(TriangleMesh::new(vec![Vec3::ZERO; 2], vec![[0, 1, 2]]).is_err());
        assert!(TriangleMesh::new(vec![Vec3::NAN; 3], vec![[0, 1, 2]]).is_err());
    }
}
