//! Rendering pose hypotheses of one mesh into depth crops, batched.
//!
//! A [`Renderer`] draws each hypothesis `camera_from_object` of a mesh through a crop's
//! pinhole intrinsics into a depth image in metres (`0.0` where the object is absent;
//! the mask is `depth > 0`). Depth is along the optical axis, as depth sensors report it.
//! [`CpuRenderer`] is the default: a z-buffer rasteriser, deterministic, parallel across
//! hypotheses. [`WgpuRenderer`] draws a whole batch in one instanced draw call on any
//! wgpu adapter (a GPU, or Mesa's lavapipe on a CPU-only machine).

mod cpu;
#[cfg(feature = "gpu")]
mod gpu;
mod reference;

pub use cpu::{CpuRenderer, NEAR_M, PixelRect, RenderedCrop};
#[cfg(feature = "gpu")]
pub use gpu::{FAR_M, WgpuRenderer};
pub use reference::reference_case;

use crate::geometry::{PinholeCamera, Pose};
use crate::mesh::TriangleMesh;

/// A problem with a render request.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// Per-hypothesis intrinsics do not match the hypotheses.
    #[error("{cameras} crop cameras for {hypotheses} hypotheses")]
    CameraCount {
        /// Cameras given.
        cameras: usize,
        /// Hypotheses given.
        hypotheses: usize,
    },
    /// The crop cameras differ in size or are invalid.
    #[error("crop camera {index} is invalid or not {width}×{height}")]
    CameraSize {
        /// Index of the offending camera.
        index: usize,
        /// Expected width.
        width: u32,
        /// Expected height.
        height: u32,
    },
    /// The crop is larger than a renderer draws.
    #[error(
        "a {width}×{height} crop is larger than the {MAX_CROP_PX} pixels a side renderers draw"
    )]
    CropTooLarge {
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
    },
    /// A hypothesis is not a finite pose.
    #[error("hypothesis {index} is not a finite pose")]
    NonFinitePose {
        /// Its index.
        index: usize,
    },
    /// The output slots do not match the hypotheses.
    #[error("{outputs} output slots for {hypotheses} hypotheses")]
    BatchSize {
        /// Hypotheses given.
        hypotheses: usize,
        /// Output slots given.
        outputs: usize,
    },
    /// The GPU backend failed (no adapter, device lost, readback failed).
    #[error("GPU renderer: {0}")]
    Gpu(String),
}

/// The crop intrinsics of a batch: one shared camera, or one per hypothesis (all of the
/// same size).
#[derive(Debug, Clone, Copy)]
pub enum CropCameras<'a> {
    /// Every hypothesis is drawn through the same camera.
    Shared(&'a PinholeCamera),
    /// Hypothesis `i` is drawn through camera `i`.
    PerHypothesis(&'a [PinholeCamera]),
}

impl CropCameras<'_> {
    /// The camera of hypothesis `i`.
    pub fn get(&self, i: usize) -> &PinholeCamera {
        match self {
            CropCameras::Shared(c) => c,
            CropCameras::PerHypothesis(cs) => &cs[i],
        }
    }

    /// Checks the cameras against `n` hypotheses and returns the crop size.
    pub fn validate(&self, n: usize) -> Result<(u32, u32), RenderError> {
        let first = match self {
            CropCameras::Shared(c) => **c,
            CropCameras::PerHypothesis(cs) => {
                if cs.len() != n {
                    return Err(RenderError::CameraCount {
                        cameras: cs.len(),
                        hypotheses: n,
                    });
                }
                match cs.first() {
                    Some(c) => *c,
                    None => return Ok((0, 0)),
                }
            }
        };
        let (w, h) = (first.width, first.height);
        if w > MAX_CROP_PX || h > MAX_CROP_PX {
            return Err(RenderError::CropTooLarge {
                width: w,
                height: h,
            });
        }
        let count = match self {
            CropCameras::Shared(_) => 1,
            CropCameras::PerHypothesis(cs) => cs.len(),
        };
        for index in 0..count {
            let c = self.get(index);
            if !c.is_valid() || c.width != w || c.height != h {
                return Err(RenderError::CameraSize {
                    index,
                    width: w,
                    height: h,
                });
            }
        }
        Ok((w, h))
    }
}

/// Depth crops of a batch of hypotheses, hypothesis-major, row-major within a crop. Two
/// batches are equal when their sizes and depths are.
#[derive(Debug, Clone, Default)]
pub struct DepthCrops {
    width: u32,
    height: u32,
    len: usize,
    depth_m: Vec<f32>,
    /// Per crop, the pixels outside of which it is known to be all zeros: first and last
    /// column, first and last row (empty when the first is past the last). A renderer
    /// that keeps it up to date clears only this rectangle before drawing.
    support: Vec<[i32; 4]>,
}

/// The largest crop side renderers draw, pixels (the CPU rasteriser's integer pixel
/// bounds are computed in `f32`, exact up to 2²²).
pub const MAX_CROP_PX: u32 = 1 << 16;

/// A support rectangle with no pixels.
pub(crate) const NO_SUPPORT: [i32; 4] = [0, -1, 0, -1];

impl PartialEq for DepthCrops {
    fn eq(&self, other: &Self) -> bool {
        (self.width, self.height, self.len) == (other.width, other.height, other.len)
            && self.depth_m[..self.len * self.width as usize * self.height as usize]
                == other.depth_m[..other.len * other.width as usize * other.height as usize]
    }
}

impl DepthCrops {
    /// An empty batch; buffers grow on first use and are reused after.
    pub fn new() -> Self {
        Self::default()
    }

    /// Makes room for `len` crops of `width × height` (contents unspecified).
    pub fn resize(&mut self, len: usize, width: u32, height: u32) {
        let whole = [0, width as i32 - 1, 0, height as i32 - 1];
        if (width, height) != (self.width, self.height) {
            // The crops' pixels have moved: nothing is known about them any more.
            self.support.iter_mut().for_each(|s| *s = whole);
        }
        self.width = width;
        self.height = height;
        self.len = len;
        self.depth_m
            .resize(len * width as usize * height as usize, 0.0);
        // New crops are zero-filled.
        self.support.resize(len, NO_SUPPORT);
    }

    /// Number of crops.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no crops.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Crop width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Crop height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The depths of crop `i`, metres, `0.0` where the object is absent.
    pub fn crop(&self, i: usize) -> &[f32] {
        let n = self.width as usize * self.height as usize;
        &self.depth_m[i * n..(i + 1) * n]
    }

    /// All crops' depths, for writing.
    pub fn depth_m_mut(&mut self) -> &mut [f32] {
        let whole = [0, self.width as i32 - 1, 0, self.height as i32 - 1];
        self.support.iter_mut().for_each(|s| *s = whole);
        &mut self.depth_m
    }

    /// All crops' depths and their support rectangles, for a renderer that keeps the
    /// rectangles true.
    pub(crate) fn depth_m_and_support_mut(&mut self) -> (&mut [f32], &mut [[i32; 4]]) {
        (&mut self.depth_m, &mut self.support[..self.len])
    }

    /// The number of object pixels of crop `i`.
    pub fn mask_count(&self, i: usize) -> usize {
        self.crop(i).iter().filter(|&&d| d > 0.0).count()
    }
}

/// Checks a batch (cameras against hypotheses, finite poses) and sizes `out` for it;
/// returns the crop size. Every backend starts a render with this.
pub fn prepare_batch(
    cameras: &CropCameras<'_>,
    camera_from_object: &[Pose],
    out: &mut DepthCrops,
) -> Result<(u32, u32), RenderError> {
    let (width, height) = validate_batch(cameras, camera_from_object)?;
    out.resize(camera_from_object.len(), width, height);
    Ok((width, height))
}

/// Checks a batch (cameras against hypotheses, finite poses); returns the crop size.
pub fn validate_batch(
    cameras: &CropCameras<'_>,
    camera_from_object: &[Pose],
) -> Result<(u32, u32), RenderError> {
    let (width, height) = cameras.validate(camera_from_object.len())?;
    if let Some(index) = camera_from_object.iter().position(|p| !p.is_finite()) {
        return Err(RenderError::NonFinitePose { index });
    }
    Ok((width, height))
}

/// Draws hypotheses of a mesh into depth crops.
pub trait Renderer: Send {
    /// A short name for reports (`cpu`, `wgpu`).
    fn name(&self) -> &str;

    /// Renders every hypothesis into `out` (resized to the batch).
    fn render(
        &mut self,
        mesh: &TriangleMesh,
        cameras: CropCameras<'_>,
        camera_from_object: &[Pose],
        out: &mut DepthCrops,
    ) -> Result<(), RenderError>;
}
