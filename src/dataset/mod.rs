//! Sequences and frames: what a tracker sees at each time step.
//!
//! A [`Frame`] holds the camera, the sensor images it has, the detector's 2D boxes and
//! (for MCL+E2E) per-frame 6D estimates, and the ground truth used only by evaluation.
//! Trackers never read `ground_truth`. A [`Sequence`] reads frames on demand: [`ycb`] reads
//! the YCB-Video layout; [`analytic`] builds sequences for the analytic evidence model.

pub mod analytic;
pub mod bop;
pub mod detector;
mod frame;
mod image;
pub mod lumber;
pub mod mat;
pub mod recorded;
pub mod shared;
pub mod synth;
pub mod ycb;

pub use frame::{DepthImage, Detection, Frame, FrameError, ObjectPose};
pub use image::{
    EncodedDepth, EncodedPng, FramePngs, ImageError, LabelImage, RgbImage, SourceImages,
    load_depth_png, load_depth_png_with_source, load_frame_pngs, load_label_png, load_rgb_png,
    load_rgb_png_with_source, write_rgb_png, write_u8_png, write_u16_png,
};

use std::path::PathBuf;

/// A problem reading a sequence.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file or folder could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An image is missing, corrupt or of the wrong size.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// A metadata file lacks a field or holds bad values.
    #[error("{path}: {message}")]
    Meta {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file or folder is not laid out as the format says.
    #[error("{path}: {message}")]
    Layout {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A frame index past the end.
    #[error("sequence {sequence} has {len} frames; there is no frame {index}")]
    NoSuchFrame {
        /// The sequence's name.
        sequence: String,
        /// The index asked for.
        index: usize,
        /// The number of frames.
        len: usize,
    },
}

/// An object of a sequence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObjectInfo {
    /// Its name (for YCB-Video the model folder, e.g. `011_banana`).
    pub name: String,
    /// Its value in the frames' label images, if they have them.
    pub label: Option<u16>,
}

/// A sequence of frames, read on demand.
pub trait Sequence: Send + Sync {
    /// A short name for reports and file names.
    fn name(&self) -> &str;
    /// Number of frames.
    fn len(&self) -> usize;
    /// True when the sequence has no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The objects in the sequence.
    fn objects(&self) -> &[ObjectInfo];
    /// Reads frame `index`.
    fn frame(&self, index: usize) -> Result<Frame, DatasetError>;
}
