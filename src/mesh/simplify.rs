//! Simplification by vertex clustering: vertices are grouped by the cells of a uniform
//! grid and each group is replaced by its member farthest from the mesh's centre (so the
//! outline, and with it the silhouette, does not shrink); triangles that collapse are
//! dropped. The grid is refined by bisection until the triangle count fits the budget.

use std::collections::BTreeMap;

use super::TriangleMesh;

/// A simplified copy of `mesh` with at most `budget` triangles (the mesh itself when it
/// already fits). Deterministic.
pub fn simplify_to_budget(mesh: &TriangleMesh, budget: usize) -> TriangleMesh {
    if mesh.triangle_count() <= budget {
        return mesh.clone();
    }
    let Some(bounds) = mesh.bounds() else {
        return mesh.clone();
    };
    let size = bounds.extent().max_element().max(f32::MIN_POSITIVE);
    // Bisect the number of cells along the longest side.
    let (mut lo, mut hi) = (1u32, 1024u32);
    let center = bounds.center();
    let mut best = cluster(mesh, bounds.min, size / lo as f32, center);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        let candidate = cluster(mesh, bounds.min, size / mid as f32, center);
        if candidate.triangle_count() <= budget {
            lo = mid;
            best = candidate;
        } else {
            hi = mid;
        }
    }
    best
}

fn cluster(mesh: &TriangleMesh, origin: glam::Vec3, cell: f32, center: glam::Vec3) -> TriangleMesh {
    let mut cells: BTreeMap<(i32, i32, i32), u32> = BTreeMap::new();
    // Per cluster: the representative so far and its squared distance from the centre.
    let mut reps: Vec<(glam::Vec3, f32)> = Vec::new();
    let remap: Vec<u32> = mesh
        .positions
        .iter()
        .map(|&p| {
            let c = ((p - origin) / cell).floor();
            let key = (c.x as i32, c.y as i32, c.z as i32);
            let id = *cells.entry(key).or_insert_with(|| {
                reps.push((p, -1.0));
                (reps.len() - 1) as u32
            });
            let d = p.distance_squared(center);
            let rep = &mut reps[id as usize];
            if d > rep.1 {
                *rep = (p, d);
            }
            id
        })
        .collect();
    let positions = reps.iter().map(|(p, _)| *p).collect();
    let mut seen = std::collections::BTreeSet::new();
    let triangles = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|[a, b, c]| a != b && b != c && a != c)
        .filter(|t| {
            // Drop exact duplicates (same cyclic order).
            let m = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
            seen.insert([t[m], t[(m + 1) % 3], t[(m + 2) % 3]])
        })
        .collect();
    TriangleMesh {
        positions,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::builtin;

    #[test]
    fn fits_the_budget_and_keeps_the_extent() {
        let mesh = builtin::icosphere(4, glam::Vec3::new(0.06, 0.10, 0.20));
        for budget in [2000, 500, 200] {
            let s = simplify_to_budget(&mesh, budget);
            assert!(
                s.triangle_count() <= budget,
                "{} > {budget}",
                s.triangle_count()
            );
            assert!(
                s.triangle_count() > budget / 4,
                "{} for {budget}",
                s.triangle_count()
            );
            let (a, b) = (mesh.bounds().expect("v"), s.bounds().expect("v"));
            // The outline stays within a few percent of the extent.
            let gap = (a.extent() - b.extent()).abs().max_element();
            assert!(
                gap < 0.05 * a.extent().max_element(),
                "budget {budget}: extent gap {gap}"
            );
            let ratio = s.signed_volume() / mesh.signed_volume();
            assert!(
                (ratio - 1.0).abs() < 0.2,
                "budget {budget}: volume ratio {ratio}"
            );
        }
    }
}
