//! The project's own objects, built procedurally: they are the embedded default, so
//! everything runs without any dataset.
//!
//! | name | shape | what it is for |
//! |---|---|---|
//! | `box` | 6 × 10 × 16 cm cuboid | a plain object with three symmetries |
//! | `can` | cylinder, r 3.4 cm, h 10 cm | rotation about its axis is unobservable |
//! | `mug` | open cup with a handle | ambiguous while the handle is hidden |
//! | `bowl` | open hemispherical shell | symmetric about its axis (ADD-S) |
//! | `banana` | tapered tube along an arc | looks alike when flipped 180° about its y axis |
//!
//! Every mesh is closed and wound counter-clockwise seen from outside, with its origin at
//! the centre of its bounding box (the mug at the centre of its cup).

use std::collections::BTreeMap;
use std::f32::consts::{PI, TAU};

use glam::{Quat, Vec3};

use super::{MeshError, TriangleMesh};

/// The names of the built-in objects.
pub const NAMES: [&str; 5] = ["box", "can", "mug", "bowl", "banana"];

/// Segments around each surface of revolution.
const SEGMENTS: usize = 48;

/// The built-in object called `name`.
pub fn by_name(name: &str) -> Result<TriangleMesh, MeshError> {
    match name {
        "box" => Ok(cuboid(Vec3::new(0.06, 0.10, 0.16))),
        "can" => Ok(can(0.034, 0.10)),
        "mug" => Ok(mug()),
        "bowl" => Ok(bowl(0.08, 0.005)),
        "banana" => Ok(banana()),
        other => Err(MeshError::UnknownBuiltin(other.to_string())),
    }
}

/// The axis (object frame) about which the built-in object looks alike after a 180°
/// turn, where it has one that matters for tracking.
pub fn flip_axis(name: &str) -> Option<Vec3> {
    match name {
        "banana" => Some(Vec3::Y),
        "box" => Some(Vec3::Z),
        _ => None,
    }
}

/// A cuboid of the given size centred at the origin.
pub fn cuboid(size: Vec3) -> TriangleMesh {
    let h = 0.5 * size;
    let positions = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect();
    // Two triangles per face, counter-clockwise seen from outside.
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3], // −z
        [4, 5, 6],
        [5, 7, 6], // +z
        [0, 1, 4],
        [1, 5, 4], // −y
        [2, 6, 3],
        [3, 6, 7], // +y
        [0, 4, 2],
        [2, 4, 6], // −x
        [1, 3, 5],
        [3, 7, 5], // +x
    ];
    TriangleMesh {
        positions,
        triangles,
    }
}

/// Joins consecutive rings of points into a closed surface. A ring of one point is a
/// pole; every other ring has the same number of points. The winding is made outward
/// from the sign of the enclosed volume.
fn stitch_rings(rings: &[Vec<Vec3>]) -> TriangleMesh {
    let mut mesh = TriangleMesh::default();
    let mut starts = Vec::with_capacity(rings.len());
    for ring in rings {
        starts.push(mesh.positions.len() as u32);
        mesh.positions.extend_from_slice(ring);
    }
    for (k, pair) in rings.windows(2).enumerate() {
        let (a, b) = (starts[k], starts[k + 1]);
        match (pair[0].len(), pair[1].len()) {
            (1, 1) => {}
            (1, m) => {
                for j in 0..m as u32 {
                    mesh.triangles.push([a, b + j, b + (j + 1) % m as u32]);
                }
            }
            (m, 1) => {
                for j in 0..m as u32 {
                    mesh.triangles.push([a + j, b, a + (j + 1) % m as u32]);
                }
            }
            (m, _) => {
                for j in 0..m as u32 {
                    let j1 = (j + 1) % m as u32;
                    mesh.triangles.push([a + j, b + j, b + j1]);
                    mesh.triangles.push([a + j, b + j1, a + j1]);
                }
            }
        }
    }
    if mesh.signed_volume() < 0.0 {
        mesh.flip_winding();
    }
    mesh
}

/// The surface swept by revolving a profile `(r, z)` about the z axis; profile points
/// with `r = 0` become poles.
pub fn revolve(profile: &[(f32, f32)], segments: usize) -> TriangleMesh {
    let rings: Vec<Vec<Vec3>> = profile
        .iter()
        .map(|&(r, z)| {
            if r <= 0.0 {
                vec![Vec3::new(0.0, 0.0, z)]
            } else {
                (0..segments)
                    .map(|j| {
                        let (s, c) = (TAU * j as f32 / segments as f32).sin_cos();
                        Vec3::new(r * c, r * s, z)
                    })
                    .collect()
            }
        })
        .collect();
    stitch_rings(&rings)
}

/// A closed cylinder of radius `r` and height `h`, axis z, centred at the origin.
pub fn can(r: f32, h: f32) -> TriangleMesh {
    let z = 0.5 * h;
    revolve(&[(0.0, -z), (r, -z), (r, z), (0.0, z)], SEGMENTS)
}

/// An open hemispherical bowl of outer radius `r` and wall `wall`, opening towards +z,
/// centred on its bounding box.
pub fn bowl(r: f32, wall: f32) -> TriangleMesh {
    let steps = 16;
    let mut profile = Vec::new();
    // Outer surface from the bottom pole up to the rim, then the inner surface back down.
    for i in 0..=steps {
        let a = 0.5 * PI * i as f32 / steps as f32;
        profile.push((r * a.sin(), -r * a.cos()));
    }
    let ri = r - wall;
    for i in (0..=steps).rev() {
        let a = 0.5 * PI * i as f32 / steps as f32;
        profile.push((ri * a.sin(), -ri * a.cos()));
    }
    let mesh = revolve(&profile, SEGMENTS);
    let shift = Vec3::new(0.0, 0.0, 0.5 * r);
    translated(mesh, shift)
}

/// A mug: an open cup (r 4 cm, h 9.5 cm, wall 4 mm, closed bottom) with a ring handle on
/// the +x side.
pub fn mug() -> TriangleMesh {
    let (r, h, wall) = (0.04, 0.095, 0.004);
    let z = 0.5 * h;
    let mut mesh = revolve(
        &[
            (0.0, -z),
            (r, -z),
            (r, z),
            (r - wall, z),
            (r - wall, -z + wall),
            (0.0, -z + wall),
        ],
        SEGMENTS,
    );
    // The handle: a torus in the xz plane, its inner part buried in the wall.
    let handle = torus(0.028, 0.006, 32, 12);
    let handle = rotated(handle, Quat::from_rotation_x(0.5 * PI));
    mesh.append(&translated(handle, Vec3::new(r + 0.012, 0.0, 0.0)));
    mesh
}

/// A torus about the z axis with major radius `major` and tube radius `minor`.
pub fn torus(major: f32, minor: f32, segments: usize, sides: usize) -> TriangleMesh {
    let mut mesh = TriangleMesh::default();
    for i in 0..segments {
        let (su, cu) = (TAU * i as f32 / segments as f32).sin_cos();
        for j in 0..sides {
            let (sv, cv) = (TAU * j as f32 / sides as f32).sin_cos();
            let rr = major + minor * cv;
            mesh.positions.push(Vec3::new(rr * cu, rr * su, minor * sv));
        }
    }
    let idx = |i: usize, j: usize| ((i % segments) * sides + (j % sides)) as u32;
    for i in 0..segments {
        for j in 0..sides {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            mesh.triangles.push([a, b, c]);
            mesh.triangles.push([a, c, d]);
        }
    }
    if mesh.signed_volume() < 0.0 {
        mesh.flip_winding();
    }
    mesh
}

/// A banana-like object: a tube along an arc in the xy plane (about 19 cm long), tapering
/// to a point at one end and to a short stem at the other, with its flip axis along y.
pub fn banana() -> TriangleMesh {
    let (arc_radius, half_angle, thickness) = (0.12f32, 0.8f32, 0.018f32);
    let (along, around) = (40usize, 20usize);
    let mut rings = Vec::with_capacity(along + 1);
    for i in 0..=along {
        let s = i as f32 / along as f32;
        let phi = -half_angle + 2.0 * half_angle * s;
        let center = Vec3::new(arc_radius * phi.sin(), arc_radius * (1.0 - phi.cos()), 0.0);
        // Nearly symmetric taper; the stem end (s = 1) keeps a little thickness.
        let taper = (PI * s).sin().max(0.0).powf(0.6);
        let r = thickness
            * if s > 0.5 {
                taper.max(0.25 * (1.0 - s) * 4.0 * 0.5)
            } else {
                taper
            };
        if i == 0 || i == along {
            rings.push(vec![center]);
            continue;
        }
        let normal = Vec3::new(-phi.sin(), phi.cos(), 0.0);
        rings.push(
            (0..around)
                .map(|j| {
                    let (sn, cs) = (TAU * j as f32 / around as f32).sin_cos();
                    center + r * (cs * normal + sn * Vec3::Z)
                })
                .collect(),
        );
    }
    let mesh = stitch_rings(&rings);
    let center = mesh.bounds().map(|b| b.center()).unwrap_or(Vec3::ZERO);
    translated(mesh, -center)
}

/// A unit icosphere subdivided `subdivisions` times (20 · 4ⁿ triangles), scaled to the
/// ellipsoid with the given full extents.
pub fn icosphere(subdivisions: u32, extent: Vec3) -> TriangleMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize_or_zero())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints: BTreeMap<(u32, u32), u32> = BTreeMap::new();
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<Vec3>| {
            let key = (a.min(b), a.max(b));
            *midpoints.entry(key).or_insert_with(|| {
                let m = (positions[a as usize] + positions[b as usize]).normalize_or_zero();
                positions.push(m);
                (positions.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for [a, b, c] in triangles {
            let ab = midpoint(a, b, &mut positions);
            let bc = midpoint(b, c, &mut positions);
            let ca = midpoint(c, a, &mut positions);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    let mut mesh = TriangleMesh {
        positions,
        triangles,
    };
    if mesh.signed_volume() < 0.0 {
        mesh.flip_winding();
    }
    mesh.scaled(0.5 * extent)
}

fn translated(mut mesh: TriangleMesh, offset: Vec3) -> TriangleMesh {
    for p in &mut mesh.positions {
        *p += offset;
    }
    mesh
}

fn rotated(mut mesh: TriangleMesh, rotation: Quat) -> TriangleMesh {
    for p in &mut mesh.positions {
        *p = rotation * *p;
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every edge of a closed, consistently wound mesh appears once in each direction.
    fn is_closed_and_consistent(mesh: &TriangleMesh) -> bool {
        let mut edges = BTreeMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        edges
            .iter()
            .all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn every_builtin_is_closed_outward_and_sized_like_the_object() {
        for name in NAMES {
            let mesh = by_name(name).expect("built-in");
            assert!(mesh.signed_volume() > 0.0, "{name} winds inward");
            let d = mesh.diameter();
            assert!((0.08..0.25).contains(&d), "{name}: diameter {d} m");
            if name != "mug" {
                // The mug's handle overlaps its wall, so it is two closed parts.
                assert!(is_closed_and_consistent(&mesh), "{name} is not closed");
            }
        }
    }

    #[test]
    fn analytic_volumes_are_approached() {
        let can = can(0.034, 0.10);
        let exact = PI as f64 * 0.034f64.powi(2) * 0.10;
        assert!((can.signed_volume() / exact - 1.0).abs() < 0.01);
        let sphere = icosphere(4, Vec3::splat(2.0));
        assert_eq!(sphere.triangle_count(), 5120);
        assert!(is_closed_and_consistent(&sphere));
        assert!((sphere.signed_volume() / (4.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() < 0.01);
    }

    #[test]
    fn the_banana_looks_alike_after_its_flip() {
        let mesh = banana();
        let flip = Quat::from_axis_angle(flip_axis("banana").expect("axis"), PI);
        let b = mesh.bounds().expect("vertices");
        let flipped = rotated(mesh.clone(), flip).bounds().expect("vertices");
        assert!((b.min - flipped.min).length() < 0.005 && (b.max - flipped.max).length() < 0.005);
    }

    #[test]
    fn unknown_names_are_errors() {
        assert!(by_name("teapot").is_err());
    }
}
