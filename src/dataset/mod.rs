//! Sequences and frames: what a tracker sees at each time step.
//!
//! A [`Frame`] holds the camera, the sensor images it has, the detector's 2D boxes and
//! (for MCL+E2E) per-frame 6D estimates, and the ground truth used only by evaluation.
//! Trackers never read `ground_truth`. Readers for YCB-Video, BOP and the LUMBER layout
//! produce these frames; [`analytic`] builds sequences for the analytic evidence model.

pub mod analytic;
mod frame;

pub use frame::{DepthImage, Detection, Frame, FrameError, ObjectPose};
