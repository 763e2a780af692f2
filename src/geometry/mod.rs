//! Rigid-body geometry for pose tracking: SE(3) poses on glam, sampling on SO(3),
//! tangent-space perturbations (with a fast exact normal sampler), and the pinhole camera
//! with crops.
//!
//! Conventions: transforms are named `target_from_source` (a `camera_from_object` pose maps
//! points in the object frame into the camera frame), lengths are metres, angles radians.
//! Pixel coordinates follow OpenCV (and so YCB-Video and BOP): the centre of pixel
//! `(i, j)` is at `(i, j)`, so pixel `(i, j)` covers `[i − ½, i + ½) × [j − ½, j + ½)` and
//! the image spans `[−½, W − ½) × [−½, H − ½)`. [`PinholeCamera::pixel_of`] rounds.

mod camera;
mod linalg;
mod normal;
mod pose;
mod so3;

pub use camera::{BoxPx, PinholeCamera};
pub(crate) use linalg::symmetric_eigen;
pub use normal::{NormalSampler, standard_normal, standard_normal_pair, standard_normal6};
pub use pose::{Pose, average_poses, heaviest_cluster_mean};
pub use so3::{gaussian_rotation, rotation_grid, so3_exp, so3_log, uniform_rotation};
