//! Error measures of estimates against ground truth: pose errors, ADD, ADD-S and the
//! YCB-Video toolbox's VOCap area under the accuracy curve.

use glam::Vec3;
use serde::Serialize;

use crate::geometry::Pose;

/// ADD: the mean distance between the model points moved by the estimate and by the
/// truth, metres.
pub fn add(points: &[Vec3], estimate: &Pose, truth: &Pose) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let total: f64 = points
        .iter()
        .map(|p| {
            f64::from(
                estimate
                    .transform_point(*p)
                    .distance(truth.transform_point(*p)),
            )
        })
        .sum();
    total / points.len() as f64
}

/// ADD-S: the mean over the model points moved by the truth of the distance to the
/// nearest model point moved by the estimate, metres (exact nearest neighbours, by a k-d
/// tree). For many frames of one object, [`ModelPoints`] builds the tree once.
pub fn add_s(points: &[Vec3], estimate: &Pose, truth: &Pose) -> f64 {
    ModelPoints::new(points.to_vec()).add_s(estimate, truth)
}

/// An object's model points with a k-d tree over them, for ADD and ADD-S over many frames.
pub struct ModelPoints {
    points: Vec<Vec3>,
    tree: kiddo::ImmutableKdTree<f32, 3>,
}

impl std::fmt::Debug for ModelPoints {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelPoints")
            .field("points", &self.points.len())
            .finish()
    }
}

impl ModelPoints {
    /// The tree over `points` (object frame, metres).
    pub fn new(points: Vec<Vec3>) -> Self {
        let coords: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        Self {
            tree: kiddo::ImmutableKdTree::new_from_slice(&coords),
            points,
        }
    }

    /// The model points.
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// ADD, metres.
    pub fn add(&self, estimate: &Pose, truth: &Pose) -> f64 {
        add(&self.points, estimate, truth)
    }

    /// ADD-S, metres. Distances are invariant under the estimate's rigid motion, so each
    /// point moved by the truth is brought back into the object frame by the estimate's
    /// inverse and matched there: the tree is built once. The nearest neighbours are
    /// found in parallel and summed in the points' order, so the figure does not depend
    /// on the thread count.
    pub fn add_s(&self, estimate: &Pose, truth: &Pose) -> f64 {
        use rayon::prelude::*;
        if self.points.is_empty() {
            return f64::NAN;
        }
        let object_from_truth = estimate.inverse().compose(truth);
        let distances: Vec<f64> = self
            .points
            .par_iter()
            .with_min_len(512)
            .map(|p| {
                let q = object_from_truth.transform_point(*p);
                let nearest = self
                    .tree
                    .nearest_one::<kiddo::SquaredEuclidean>(&q.to_array());
                f64::from(nearest.distance.sqrt())
            })
            .collect();
        let total: f64 = distances.iter().sum();
        total / self.points.len() as f64
    }
}

/// The VOCap area under the accuracy–threshold curve up to `max_m` (0.1 m in the
/// YCB-Video protocol), in `[0, 1]`: distances above `max_m` (and non-finite ones, i.e.
/// misses) count as failures; accuracy `k/n` at the k-th smallest distance; the curve is
/// made non-decreasing and summed at its right ends.
pub fn vocap_auc(distances_m: &[f64], max_m: f64) -> f64 {
    let n = distances_m.len();
    let mut kept: Vec<f64> = distances_m
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d <= max_m)
        .collect();
    if n == 0 || kept.is_empty() {
        return 0.0;
    }
    kept.sort_by(f64::total_cmp);
    let m = kept.len();
    let mut thresholds = Vec::with_capacity(m + 2);
    let mut accuracy = Vec::with_capacity(m + 2);
    thresholds.push(0.0);
    accuracy.push(0.0);
    for (k, d) in kept.iter().enumerate() {
        thresholds.push(*d);
        accuracy.push((k + 1) as f64 / n as f64);
    }
    thresholds.push(max_m);
    accuracy.push(m as f64 / n as f64);
    let mut running = 0.0f64;
    for a in accuracy.iter_mut() {
        running = running.max(*a);
        *a = running;
    }
    let mut area = 0.0;
    for i in 1..thresholds.len() {
        if thresholds[i] != thresholds[i - 1] {
            area += (thresholds[i] - thresholds[i - 1]) * accuracy[i];
        }
    }
    area / max_m
}

/// The error of an estimated pose against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseError {
    /// Distance between the translations, metres.
    pub translation_m: f32,
    /// Geodesic angle between the rotations, radians.
    pub rotation_rad: f32,
}

impl PoseError {
    /// The error of `estimate` against `truth`.
    pub fn between(estimate: &Pose, truth: &Pose) -> Self {
        Self {
            translation_m: estimate.translation_distance_to(truth),
            rotation_rad: estimate.rotation_angle_to(truth),
        }
    }

    /// True when both parts are within their bounds.
    pub fn within(&self, translation_m: f32, rotation_rad: f32) -> bool {
        self.translation_m <= translation_m && self.rotation_rad <= rotation_rad
    }
}

/// The first index from which `ok` holds for `hold` consecutive entries (the recovery
/// frame), or `None` when it never does.
pub fn first_sustained(ok: &[bool], hold: usize) -> Option<usize> {
    let hold = hold.max(1);
    let mut run = 0;
    for (i, &good) in ok.iter().enumerate() {
        run = if good { run + 1 } else { 0 };
        if run >= hold {
            return Some(i + 1 - hold);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vocap_matches_the_worked_example() {
        // 19 of 20 errors spread evenly over 0–1 cm and one over 10 cm give ≈ 0.906.
        let mut d: Vec<f64> = (1..=19).map(|i| 0.01 * i as f64 / 19.0).collect();
        d.push(0.2);
        let auc = vocap_auc(&d, 0.1);
        assert!((auc - 0.906).abs() < 0.002, "{auc}");
        assert_eq!(vocap_auc(&[f64::NAN, 0.5], 0.1), 0.0);
        assert!((vocap_auc(&[0.0; 4], 0.1) - 1.0).abs() < 1e-12);
    }

    /// ADD-S by comparing every pair of points, as the tests' independent reference.
    fn brute_force_add_s(cloud: &[Vec3], estimate: &Pose, truth: &Pose) -> f64 {
        cloud
            .iter()
            .map(|p| {
                let q = truth.transform_point(*p);
                let d = cloud
                    .iter()
                    .map(|m| estimate.transform_point(*m).distance(q))
                    .fold(f32::INFINITY, f32::min);
                f64::from(d)
            })
            .sum::<f64>()
            / cloud.len() as f64
    }

    #[test]
    fn add_s_is_at_most_add_and_zero_for_a_symmetry() {
        let points: Vec<Vec3> = (0..8)
            .map(|i| {
                let a = i as f32 * std::f32::consts::TAU / 8.0;
                Vec3::new(a.cos(), a.sin(), 0.0) * 0.05
            })
            .collect();
        let truth = Pose::from_translation(Vec3::new(0.0, 0.0, 0.8));
        // A turn by 45° about z maps the ring onto itself.
        let turned = Pose::new(
            glam::Quat::from_rotation_z(std::f32::consts::FRAC_PI_4),
            truth.translation,
        );
        assert!(add(&points, &turned, &truth) > 0.03);
        assert!(add_s(&points, &turned, &truth) < 1e-6);
        let shifted = Pose::from_translation(Vec3::new(0.01, 0.0, 0.8));
        assert!((add(&points, &shifted, &truth) - 0.01).abs() < 1e-6);
        // Against brute-force nearest neighbours on an irregular cloud and pose.
        let cloud: Vec<Vec3> = (0..300)
            .map(|i| {
                let t = i as f32 * 0.37;
                Vec3::new(
                    t.sin() * 0.05,
                    (1.7 * t).cos() * 0.03,
                    (0.3 * t).sin() * 0.08,
                )
            })
            .collect();
        let est = Pose::new(
            glam::Quat::from_rotation_y(0.4),
            Vec3::new(0.01, -0.02, 0.75),
        );
        let brute = brute_force_add_s(&cloud, &est, &truth);
        assert!((add_s(&cloud, &est, &truth) - brute).abs() < 1e-6);
        assert!(add_s(&points, &shifted, &truth) <= add(&points, &shifted, &truth) + 1e-9);
    }

    #[test]
    fn add_s_on_many_points_matches_brute_force_at_any_thread_count() {
        // Enough points for the nearest-neighbour search to be split between threads.
        let cloud: Vec<Vec3> = (0..3000)
            .map(|i| {
                let t = i as f32 * 0.113;
                Vec3::new(
                    t.sin() * 0.06,
                    (2.3 * t).cos() * 0.02,
                    (0.7 * t).sin() * 0.09,
                )
            })
            .collect();
        let truth = Pose::from_translation(Vec3::new(0.0, 0.0, 0.8));
        let est = Pose::new(
            glam::Quat::from_rotation_x(0.3),
            Vec3::new(-0.01, 0.02, 0.82),
        );
        let brute = brute_force_add_s(&cloud, &est, &truth);
        let model = ModelPoints::new(cloud);
        let at = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map(|pool| pool.install(|| model.add_s(&est, &truth)))
                .unwrap_or(f64::NAN)
        };
        let one = at(1);
        assert!((one - brute).abs() < 1e-6, "{one} against {brute}");
        assert_eq!(at(3).to_bits(), one.to_bits());
        assert_eq!(at(2).to_bits(), one.to_bits());
    }

    #[test]
    fn sustained_run_is_found_at_its_start() {
        let ok = [false, true, false, true, true, true, false];
        assert_eq!(first_sustained(&ok, 3), Some(3));
        assert_eq!(first_sustained(&ok, 4), None);
        assert_eq!(first_sustained(&ok, 1), Some(1));
    }
}
