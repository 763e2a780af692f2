//! Error measures of estimates against ground truth.
//!
//! This module holds the pose errors used by simulations and summaries; ADD, ADD-S and
//! the AUC tables over real sequences build on it.

use serde::Serialize;

use crate::geometry::Pose;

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
    fn sustained_run_is_found_at_its_start() {
        let ok = [false, true, false, true, true, true, false];
        assert_eq!(first_sustained(&ok, 3), Some(3));
        assert_eq!(first_sustained(&ok, 4), None);
        assert_eq!(first_sustained(&ok, 1), Some(1));
    }
}
