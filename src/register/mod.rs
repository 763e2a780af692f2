//! Rigid registration, the first step of labelling recorded robot sequences
//! (dissertation §4.5.1): the closed-form alignment of three or more clicked point pairs
//! ([`align_pairs`]), and iterative closest point ([`icp`], point-to-point or
//! point-to-plane, with outlier rejection and a convergence report) between the robot's
//! visible surface rendered at the recorded joint values ([`robot_surface_in_base`]) and
//! a frame's back-projected depth ([`DepthCloud::from_depth`]).
//!
//! With the model cloud in the robot's base frame and the frame's cloud in the camera's,
//! the registration's `target_from_source` is the `camera_from_base` pose from which
//! forward kinematics gives every link's label.

mod align;
mod cloud;
mod icp;

pub use align::align_pairs;
pub use cloud::{
    DepthCloud, NORMAL_HALF_WINDOW_STEPS, NORMAL_MIN_POINTS, render_robot, render_robot_depth,
    robot_surface_in_base,
};
pub use icp::{IcpMetric, IcpParams, IcpReport, IcpTarget, icp};

/// Why a registration could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RegisterError {
    /// Fewer point pairs than a rigid alignment needs.
    #[error("{given} point pairs given, at least {needed} are needed for a rigid alignment")]
    TooFewPairs {
        /// Pairs given.
        given: usize,
        /// Pairs needed.
        needed: usize,
    },
    /// Source and target lists of different lengths.
    #[error("{source_len} source points but {target_len} target points: they must pair up")]
    Mismatch {
        /// Source points.
        source_len: usize,
        /// Target points.
        target_len: usize,
    },
    /// A NaN or infinite coordinate.
    #[error("{what} {index} is not finite")]
    NonFinite {
        /// What it is (`point pair`, `source point`, …).
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// The geometry does not determine a pose.
    #[error("{0}")]
    Degenerate(String),
    /// Too few correspondences survived the outlier rejection.
    #[error(
        "ICP iteration {iteration}: {found} correspondences within reach, {needed} needed \
         (is the start too far off, or do the clouds not overlap?)"
    )]
    TooFewCorrespondences {
        /// The iteration (0 is the start).
        iteration: usize,
        /// Correspondences kept.
        found: usize,
        /// Correspondences needed.
        needed: usize,
    },
    /// A depth image whose size is not the camera's.
    #[error("a {}×{} depth image for a {}×{} camera", image.0, image.1, camera.0, camera.1)]
    ImageSize {
        /// The image's width and height.
        image: (u32, u32),
        /// The camera's.
        camera: (u32, u32),
    },
    /// A parameter out of range.
    #[error("{0}")]
    Params(String),
    /// The robot could not be posed (a joint vector of the wrong length, a NaN joint).
    #[error("robot: {0}")]
    Robot(String),
}
