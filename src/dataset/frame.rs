//! The `Frame` type and its parts.

use serde::{Deserialize, Serialize};

use super::{LabelImage, RgbImage, SourceImages};
use crate::geometry::{BoxPx, PinholeCamera, Pose};

/// A problem with a frame's contents.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The depth buffer's length does not match its declared size.
    #[error("depth image is {width}×{height} but holds {len} values")]
    DepthSize {
        /// Declared width, pixels.
        width: u32,
        /// Declared height, pixels.
        height: u32,
        /// Number of values held.
        len: usize,
    },
}

/// A depth image in metres, row-major. Missing measurements are `0.0` or non-finite.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    width: u32,
    height: u32,
    depth_m: Vec<f32>,
}

impl DepthImage {
    /// Wraps a row-major buffer of `width × height` depths in metres.
    pub fn new(width: u32, height: u32, depth_m: Vec<f32>) -> Result<Self, FrameError> {
        if depth_m.len() != width as usize * height as usize {
            return Err(FrameError::DepthSize {
                width,
                height,
                len: depth_m.len(),
            });
        }
        Ok(Self {
            width,
            height,
            depth_m,
        })
    }

    /// An image of `width × height` pixels with every depth missing.
    pub fn missing(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            depth_m: vec![0.0; width as usize * height as usize],
        }
    }

    /// The row-major depths in metres, for writing.
    pub fn depth_m_mut(&mut self) -> &mut [f32] {
        &mut self.depth_m
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The row-major depths in metres.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// The depth at pixel `(x, y)`, `None` outside the image or where it is missing.
    pub fn at(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let d = self.depth_m[y as usize * self.width as usize + x as usize];
        (d.is_finite() && d > 0.0).then_some(d)
    }

    /// The median of the valid depths of the pixels whose centres lie inside `bbox`
    /// (clipped to the image), `None` when the box holds no valid depth.
    pub fn median_in_box(&self, bbox: &BoxPx) -> Option<f32> {
        let (xs, ys) = bbox.pixel_ranges(self.width, self.height)?;
        let mut values: Vec<f32> = ys
            .flat_map(|y| xs.clone().map(move |x| (x, y)))
            .filter_map(|(x, y)| self.at(x, y))
            .collect();
        if values.is_empty() {
            return None;
        }
        let mid = values.len() / 2;
        let (_, median, _) = values.select_nth_unstable_by(mid, f32::total_cmp);
        Some(*median)
    }
}

/// A 2D detection of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Which object the box is for.
    pub object: String,
    /// The box in the frame's image, pixels.
    pub bbox: BoxPx,
    /// The detector's confidence in `[0, 1]`.
    pub score: f32,
}

/// A 6D pose of one object (a detector's per-frame estimate, or the ground truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPose {
    /// Which object.
    pub object: String,
    /// The object's pose in the camera frame, metres.
    pub camera_from_object: Pose,
}

/// One time step of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Index in the sequence, from 0.
    pub index: usize,
    /// Sensor time, seconds from the start of the sequence.
    pub time_s: f64,
    /// The camera intrinsics of this frame's images.
    pub camera: PinholeCamera,
    /// The depth image, when the sequence has one (RGB-D).
    pub depth: Option<DepthImage>,
    /// The colour image, when the sequence has one.
    pub rgb: Option<RgbImage>,
    /// A per-pixel label image, when the dataset provides one.
    pub labels: Option<LabelImage>,
    /// The files `rgb` and `depth` were decoded from, where the reader kept them, so that
    /// a recording logs them as they are. Empty for generated frames.
    pub source: SourceImages,
    /// The detector's 2D boxes.
    pub detections: Vec<Detection>,
    /// A per-frame 6D pose estimator's output (for MCL+E2E).
    pub pose_estimates: Vec<ObjectPose>,
    /// Ground-truth poses, for evaluation only: trackers never read them.
    pub ground_truth: Vec<ObjectPose>,
}

impl Frame {
    /// The highest-scoring detection of `object`, if any.
    pub fn detection(&self, object: &str) -> Option<&Detection> {
        self.detections
            .iter()
            .filter(|d| d.object == object && d.bbox.is_valid())
            .max_by(|a, b| a.score.total_cmp(&b.score))
    }

    /// The per-frame pose estimate of `object`, if any.
    pub fn pose_estimate(&self, object: &str) -> Option<&Pose> {
        self.pose_estimates
            .iter()
            .find(|p| p.object == object && p.camera_from_object.is_finite())
            .map(|p| &p.camera_from_object)
    }

    /// The ground-truth pose of `object`, if known.
    pub fn ground_truth(&self, object: &str) -> Option<&Pose> {
        self.ground_truth
            .iter()
            .find(|p| p.object == object)
            .map(|p| &p.camera_from_object)
    }

    /// A copy without the depth image (what an RGB-only tracker may see).
    pub fn without_depth(&self) -> Frame {
        Frame {
            index: self.index,
            time_s: self.time_s,
            camera: self.camera,
            depth: None,
            rgb: self.rgb.clone(),
            labels: self.labels.clone(),
            source: SourceImages {
                rgb: self.source.rgb.clone(),
                depth: None,
            },
            detections: self.detections.clone(),
            pose_estimates: self.pose_estimates.clone(),
            ground_truth: self.ground_truth.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_ignores_missing_depth() {
        let depth =
            DepthImage::new(3, 2, vec![0.0, 1.0, f32::NAN, 2.0, 3.0, 0.0]).expect("sizes match");
        assert_eq!(
            depth.median_in_box(&BoxPx::new(0.0, 0.0, 3.0, 2.0)),
            Some(2.0)
        );
        assert_eq!(depth.median_in_box(&BoxPx::new(0.0, 0.0, 1.0, 1.0)), None);
    }

    #[test]
    fn wrong_depth_size_is_an_error() {
        assert!(DepthImage::new(4, 4, vec![1.0; 15]).is_err());
    }
}
