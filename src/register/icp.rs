//! Iterative closest point: point-to-point (each step the closed-form alignment of the
//! current correspondences) and point-to-plane (each step the linearised least squares of
//! the distances along the target's normals), with outlier rejection by distance and
//! trimming, and a report of how it converged.

use glam::{DMat3, DQuat, DVec3, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::RegisterError;
use super::align::align_weighted;
use super::cloud::DepthCloud;
use crate::geometry::Pose;

/// The error ICP minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IcpMetric {
    /// `Σ |T p − q|²` over the correspondences.
    #[default]
    PointToPoint,
    /// `Σ ((T p − q) · n_q)²`: slides along flat surfaces, converges in fewer steps; needs
    /// the target's normals (points without one are left out).
    PointToPlane,
}

/// ICP's parameters (serde, with defaults; no command reads them from TOML yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpParams {
    /// Point-to-point or point-to-plane.
    pub metric: IcpMetric,
    /// The most iterations.
    pub max_iterations: usize,
    /// Correspondences farther apart than this are outliers (metres).
    pub max_correspondence_m: f32,
    /// Of the rest, the closest share kept each iteration (trimmed ICP), in (0, 1].
    pub keep_fraction: f32,
    /// Converged when an iteration moves the estimate less than this (metres) …
    pub tolerance_m: f32,
    /// … and turns it less than this (radians).
    pub tolerance_rad: f32,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            metric: IcpMetric::PointToPoint,
            max_iterations: 100,
            max_correspondence_m: 0.15,
            keep_fraction: 0.9,
            tolerance_m: 1e-5,
            tolerance_rad: 1e-5,
        }
    }
}

impl IcpParams {
    /// Checks the ranges, naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let bad = |m: &str| Err(RegisterError::Params(m.into()));
        if self.max_iterations == 0 || self.max_iterations > 10_000 {
            return bad("icp max_iterations must be in 1..=10000");
        }
        if !(self.max_correspondence_m.is_finite() && self.max_correspondence_m > 0.0) {
            return bad("icp max_correspondence_m must be a positive number of metres");
        }
        if !(self.keep_fraction > 0.0 && self.keep_fraction <= 1.0) {
            return bad("icp keep_fraction must be in (0, 1]");
        }
        if !(self.tolerance_m >= 0.0 && self.tolerance_rad >= 0.0) {
            return bad("icp tolerances must be ≥ 0");
        }
        Ok(())
    }
}

/// How a registration went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpReport {
    /// The estimate: maps the source cloud onto the target.
    pub target_from_source: Pose,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the last iteration moved the estimate less than the tolerances (false: it
    /// stopped at `max_iterations`).
    pub converged: bool,
    /// The root-mean-square distance of the kept correspondences at the estimate (metres;
    /// along the normals for point-to-plane).
    pub rmse_m: f32,
    /// The share of source points with a kept correspondence at the estimate.
    pub fitness: f32,
    /// `rmse_m` before each iteration's update, then at the estimate.
    pub rmse_per_iteration_m: Vec<f32>,
}

/// The target of a registration, with its nearest-neighbour index built once.
pub struct IcpTarget {
    cloud: DepthCloud,
    tree: ImmutableKdTree<f32, 3>,
}

impl IcpTarget {
    /// Indexes `cloud`. Errors on an empty cloud or a non-finite point.
    pub fn new(cloud: DepthCloud) -> Result<Self, RegisterError> {
        if cloud.is_empty() {
            return Err(RegisterError::Degenerate(
                "the target cloud is empty".into(),
            ));
        }
        if let Some(index) = cloud.points_in_camera.iter().position(|p| !p.is_finite()) {
            return Err(RegisterError::NonFinite {
                what: "target point",
                index,
            });
        }
        let coords: Vec<[f32; 3]> = cloud
            .points_in_camera
            .iter()
            .map(|p| p.to_array())
            .collect();
        let tree = ImmutableKdTree::new_from_slice(&coords);
        Ok(Self { cloud, tree })
    }

    /// The indexed cloud.
    pub fn cloud(&self) -> &DepthCloud {
        &self.cloud
    }
}

/// A kept correspondence: the source point (as given), the target point and normal.
struct Pair {
    source: DVec3,
    target: DVec3,
    normal: DVec3,
    residual: f64,
}

/// Registers `source` (points in its own frame) to `target`, starting from
/// `target_from_source`. Deterministic: the correspondences are found in parallel but
/// collected and summed in the source's order.
///
/// Errors on bad parameters, a non-finite source point or start, or when fewer than six
/// correspondences remain in some iteration (the start is too far off for
/// `max_correspondence_m`, or the clouds do not overlap).
pub fn icp(
    source: &[Vec3],
    target: &IcpTarget,
    target_from_source: &Pose,
    params: &IcpParams,
) -> Result<IcpReport, RegisterError> {
    params.validate()?;
    if !target_from_source.is_finite() {
        return Err(RegisterError::NonFinite {
            what: "initial pose",
            index: 0,
        });
    }
    if let Some(index) = source.iter().position(|p| !p.is_finite()) {
        return Err(RegisterError::NonFinite {
            what: "source point",
            index,
        });
    }
    let mut rotation = target_from_source.rotation.as_dquat().normalize();
    let mut translation = target_from_source.translation.as_dvec3();
    let mut history = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    for iteration in 0..params.max_iterations {
        let pairs = correspondences(source, target, rotation, translation, params);
        if pairs.len() < 6 {
            return Err(RegisterError::TooFewCorrespondences {
                iteration,
                found: pairs.len(),
                needed: 6,
            });
        }
        history.push(rmse(&pairs));
        let (new_rotation, new_translation) = match params.metric {
            IcpMetric::PointToPoint => {
                align_weighted(pairs.iter().map(|p| (p.source, p.target, 1.0)))?
            }
            IcpMetric::PointToPlane => {
                let (d_rotation, d_translation) = plane_step(&pairs, rotation, translation)?;
                (
                    (d_rotation * rotation).normalize(),
                    d_rotation * translation + d_translation,
                )
            }
        };
        iterations = iteration + 1;
        let turned = new_rotation.angle_between(rotation);
        // How far the update moves the kept source points' centroid.
        let centroid = mean_source(&pairs);
        let moved = ((DMat3::from_quat(new_rotation) * centroid + new_translation)
            - (DMat3::from_quat(rotation) * centroid + translation))
            .length();
        rotation = new_rotation;
        translation = new_translation;
        if moved < f64::from(params.tolerance_m) && turned < f64::from(params.tolerance_rad) {
            converged = true;
            break;
        }
    }
    let pairs = correspondences(source, target, rotation, translation, params);
    let final_rmse = rmse(&pairs);
    history.push(final_rmse);
    Ok(IcpReport {
        target_from_source: Pose::new(rotation.as_quat().normalize(), translation.as_vec3()),
        iterations,
        converged,
        rmse_m: final_rmse as f32,
        fitness: pairs.len() as f32 / source.len().max(1) as f32,
        rmse_per_iteration_m: history.iter().map(|&r| r as f32).collect(),
    })
}

/// Each source point's nearest target point under the current estimate, outliers
/// rejected by distance, then trimmed to the closest `keep_fraction`; in source order.
/// Point-to-plane leaves out targets without a normal and measures along the normal.
fn correspondences(
    source: &[Vec3],
    target: &IcpTarget,
    rotation: DQuat,
    translation: DVec3,
    params: &IcpParams,
) -> Vec<Pair> {
    let r = DMat3::from_quat(rotation);
    let max_sq = f64::from(params.max_correspondence_m).powi(2);
    let plane = params.metric == IcpMetric::PointToPlane;
    let found: Vec<Option<Pair>> = source
        .par_iter()
        .map(|p| {
            let moved = r * p.as_dvec3() + translation;
            let nearest = target
                .tree
                .nearest_one::<SquaredEuclidean>(&moved.as_vec3().to_array());
            let k = usize::try_from(nearest.item).ok()?;
            let q = target.cloud.points_in_camera.get(k)?.as_dvec3();
            let n = target.cloud.normals_in_camera.get(k)?.as_dvec3();
            let d = moved - q;
            if d.length_squared() > max_sq || (plane && n == DVec3::ZERO) {
                return None;
            }
            Some(Pair {
                source: p.as_dvec3(),
                target: q,
                normal: n,
                residual: if plane { d.dot(n).abs() } else { d.length() },
            })
        })
        .collect();
    let mut pairs: Vec<Pair> = found.into_iter().flatten().collect();
    let keep = ((pairs.len() as f64) * f64::from(params.keep_fraction)).ceil() as usize;
    if keep < pairs.len() {
        // The keep-th smallest residual is the cut; ties are broken by source order, so
        // the kept set is the same at any thread count.
        let mut order: Vec<(f64, usize)> = pairs
            .iter()
            .enumerate()
            .map(|(i, p)| (p.residual, i))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut kept = vec![false; pairs.len()];
        for &(_, i) in &order[..keep] {
            kept[i] = true;
        }
        let mut k = 0;
        pairs.retain(|_| {
            k += 1;
            kept[k - 1]
        });
    }
    pairs
}

fn rmse(pairs: &[Pair]) -> f64 {
    if pairs.is_empty() {
        return 0.0;
    }
    (pairs.iter().map(|p| p.residual * p.residual).sum::<f64>() / pairs.len() as f64).sqrt()
}

fn mean_source(pairs: &[Pair]) -> DVec3 {
    pairs.iter().map(|p| p.source).sum::<DVec3>() / pairs.len().max(1) as f64
}

/// One Gauss–Newton step of point-to-plane ICP around the current estimate: with
/// `m = R p + t`, minimises `Σ ((m + ω × m + δ − q) · n)²` over the small rotation `ω` and
/// the shift `δ` (6 × 6 normal equations, solved with partial pivoting) and returns the
/// increment as a rotation and a translation to apply on the left.
fn plane_step(
    pairs: &[Pair],
    rotation: DQuat,
    translation: DVec3,
) -> Result<(DQuat, DVec3), RegisterError> {
    let r = DMat3::from_quat(rotation);
    let mut a = [[0.0f64; 6]; 6];
    let mut b = [0.0f64; 6];
    for p in pairs {
        let m = r * p.source + translation;
        let residual = (m - p.target).dot(p.normal);
        let j = {
            let c = m.cross(p.normal);
            [c.x, c.y, c.z, p.normal.x, p.normal.y, p.normal.z]
        };
        for row in 0..6 {
            for col in 0..6 {
                a[row][col] += j[row] * j[col];
            }
            b[row] -= j[row] * residual;
        }
    }
    // A little damping keeps a flat target (which leaves sliding along it free) solvable
    // without moving the well-determined directions.
    let trace: f64 = (0..6).map(|i| a[i][i]).sum();
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += 1e-9 * trace.max(f64::MIN_POSITIVE);
    }
    let x = solve6(a, b).ok_or_else(|| {
        RegisterError::Degenerate("the point-to-plane normal equations are singular".into())
    })?;
    let omega = DVec3::new(x[0], x[1], x[2]);
    let angle = omega.length();
    let d_rotation = if angle > 0.0 {
        DQuat::from_axis_angle(omega / angle, angle)
    } else {
        DQuat::IDENTITY
    };
    Ok((d_rotation, DVec3::new(x[3], x[4], x[5])))
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting; `None` when singular.
#[allow(clippy::needless_range_loop)] // rows of `a` and entries of `b` indexed alike
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() <= 1e-14 * scale || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for k in col..6 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use glam::Quat;

    /// Points on three faces of a box corner with their outward normals: a shape ICP can
    /// lock onto in every direction.
    fn corner(spacing_m: f32) -> DepthCloud {
        let mut cloud = DepthCloud::default();
        let n = (0.3 / spacing_m).round() as usize;
        for i in 0..n {
            for j in 0..n {
                let (u, v) = (i as f32 * spacing_m, j as f32 * spacing_m);
                for (p, n) in [
                    (Vec3::new(u, v, 0.0), Vec3::Z),
                    (Vec3::new(u, 0.0, v), Vec3::Y),
                    (Vec3::new(0.0, u, v), Vec3::X),
                ] {
                    cloud.points_in_camera.push(p);
                    cloud.normals_in_camera.push(n);
                }
            }
        }
        cloud
    }

    #[test]
    fn both_metrics_undo_a_known_offset() {
        let target = IcpTarget::new(corner(0.003)).unwrap();
        let offset = Pose::new(
            Quat::from_axis_angle(Vec3::new(1.0, 2.0, -1.0).normalize_or_zero(), 0.12),
            Vec3::new(0.02, -0.015, 0.01),
        );
        // The source is the corner moved away by `offset`; ICP must find its inverse.
        let source: Vec<Vec3> = corner(0.01)
            .points_in_camera
            .iter()
            .map(|&p| offset.transform_point(p))
            .collect();
        for metric in [IcpMetric::PointToPoint, IcpMetric::PointToPlane] {
            let params = IcpParams {
                metric,
                max_iterations: 200,
                // Every correspondence: the source overhangs the target's edges, and
                // trimming would let a slid pose hide its overhang.
                keep_fraction: 1.0,
                ..IcpParams::default()
            };
            let report = icp(&source, &target, &Pose::IDENTITY, &params).unwrap();
            let want = offset.inverse();
            let angle = report
                .target_from_source
                .rotation
                .angle_between(want.rotation);
            let shift = (report.target_from_source.translation - want.translation).length();
            // Point-to-point ends within the target's sampling (3 mm): its nearest
            // neighbours snap to the samples. Point-to-plane measures along the normals
            // and does not.
            let (max_rad, max_m) = match metric {
                IcpMetric::PointToPoint => (0.01, 0.003),
                IcpMetric::PointToPlane => (1e-3, 5e-4),
            };
            assert!(report.converged, "{metric:?}: {report:?}");
            assert!(
                angle < max_rad && shift < max_m,
                "{metric:?}: {angle} rad, {shift} m"
            );
            assert!(report.rmse_m < max_m, "{metric:?}: {}", report.rmse_m);
            let first = report.rmse_per_iteration_m[0];
            assert!(first > 0.005, "{metric:?} started at {first}");
        }
    }

    #[test]
    fn no_overlap_and_bad_parameters_are_errors() {
        let target = IcpTarget::new(corner(0.003)).unwrap();
        let far: Vec<Vec3> = corner(0.01)
            .points_in_camera
            .iter()
            .map(|&p| p + Vec3::splat(5.0))
            .collect();
        let e = icp(&far, &target, &Pose::IDENTITY, &IcpParams::default()).unwrap_err();
        assert!(
            matches!(e, RegisterError::TooFewCorrespondences { iteration: 0, .. }),
            "{e}"
        );
        let bad = IcpParams {
            keep_fraction: 0.0,
            ..IcpParams::default()
        };
        let e = icp(&far, &target, &Pose::IDENTITY, &bad).unwrap_err();
        assert!(e.to_string().contains("keep_fraction"), "{e}");
        assert!(IcpTarget::new(DepthCloud::default()).is_err());
    }

    #[test]
    fn solve6_matches_a_known_solution() {
        let mut a = [[0.0f64; 6]; 6];
        for (i, row) in a.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = 1.0 / (1.0 + i as f64 + j as f64) + if i == j { 1.0 } else { 0.0 };
            }
        }
        let x = [1.0, -2.0, 0.5, 3.0, 0.0, -1.0];
        let b: [f64; 6] = std::array::from_fn(|i| (0..6).map(|j| a[i][j] * x[j]).sum());
        let got = solve6(a, b).unwrap();
        for k in 0..6 {
            assert!((got[k] - x[k]).abs() < 1e-10);
        }
        assert!(solve6([[0.0; 6]; 6], b).is_none());
    }
}
