//! A particle: a pose hypothesis with the velocity the constant-velocity model carries.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;

/// One hypothesis of the tracked object's state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Particle {
    /// The hypothesised object pose in the camera frame.
    pub camera_from_object: Pose,
    /// Linear velocity in the camera frame, metres per second.
    pub linear_velocity_m_s: Vec3,
    /// Angular velocity (rotation vector rate, camera frame), radians per second.
    pub angular_velocity_rad_s: Vec3,
}

impl Particle {
    /// A particle at rest at `camera_from_object`.
    pub fn at_rest(camera_from_object: Pose) -> Self {
        Self {
            camera_from_object,
            linear_velocity_m_s: Vec3::ZERO,
            angular_velocity_rad_s: Vec3::ZERO,
        }
    }
}

/// Where a particle of the current set came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// Resampled from the previous belief (index of the ancestor) and moved.
    Belief {
        /// Index of the ancestor in the previous set.
        ancestor: u32,
    },
    /// Drawn from the detection-box candidate distribution (or the initialiser).
    Candidate,
    /// Drawn around the per-frame pose estimate (MCL+E2E).
    Estimate,
}
