//! What the learned models see of one hypothesis: two images of the same square crop
//! around the projection of the hypothesis' bounding sphere (the crop every image
//! evidence model uses), one of the observation and one of the hypothesis' rendering,
//! with the same four channels so that one encoder reads both.
//!
//! | channel | observed | rendered |
//! |---|---|---|
//! | 0–2 | RGB, `v/255 − ½`; 0 off the image | `+½` on the object, `−½` off it |
//! | 3 | RGB-D: depth relative to the hypothesis, `clamp((d − z)/r, −2, 2)/2`; 0 unmeasured; RGB: 0 | the rendered depth the same way on the object, `1` (far) off it |
//!
//! `z` is the depth of the hypothesis' bounding-sphere centre and `r` the sphere's radius,
//! so depth reads "in front of / on / behind the hypothesised object", whatever the
//! object's distance and size: this is what lets one model serve every object.

use crate::dataset::Frame;
use crate::evidence::EvidenceError;
use crate::evidence::crop::{CropRenderer, checked_depth, checked_rgb};
use crate::geometry::{BoxPx, Pose};
use crate::mesh::TriangleMesh;
use crate::session::Mode;

/// Channels of each input image.
pub const INPUT_CHANNELS: usize = 4;

/// Triangle budget of the mesh the inputs are rendered from.
const RENDER_TRIANGLES: usize = 3000;
/// Crop side as a multiple of the bounding sphere's projected diameter (as the depth
/// model's default).
pub(crate) const CROP_MARGIN: f64 = 1.1;

/// Builds the two input images of hypotheses for one mesh.
pub(crate) struct CropInputs {
    crops: CropRenderer,
    mode: Mode,
}

impl std::fmt::Debug for CropInputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CropInputs")
            .field("crops", &self.crops)
            .field("mode", &self.mode)
            .finish()
    }
}

/// The two images of a batch, `[n, INPUT_CHANNELS, side, side]` each, flattened.
#[derive(Debug, Default, Clone)]
pub struct InputBatch {
    /// The observation's crops.
    pub observed: Vec<f32>,
    /// The renderings' crops.
    pub rendered: Vec<f32>,
    /// Whether each hypothesis projects to a crop at all (without one, nothing refutes
    /// it and its doubt is 0).
    pub has_crop: Vec<bool>,
}

impl CropInputs {
    /// Inputs of `side` pixels for `mesh` in `mode`.
    pub(crate) fn new(mesh: &TriangleMesh, side: u32, mode: Mode) -> Self {
        Self {
            crops: CropRenderer::new(mesh, RENDER_TRIANGLES, side, CROP_MARGIN),
            mode,
        }
    }

    /// Renders the hypotheses' crops as [`build`](Self::build) does, and builds nothing.
    pub(crate) fn render_only(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
    ) -> Result<(), EvidenceError> {
        self.crops
            .render_only(&frame.camera, hypotheses, frame.index)
    }

    /// Side of the crops, pixels.
    pub(crate) fn side(&self) -> u32 {
        self.crops.side()
    }

    /// The centre of a hypothesis' bounding sphere, camera frame.
    pub(crate) fn centre_of(&self, hypothesis: &Pose) -> glam::Vec3 {
        hypothesis.transform_point(self.crops.sphere().0)
    }

    /// The crop box of a hypothesis in `frame`.
    pub(crate) fn crop_box(&self, frame: &Frame, hypothesis: &Pose) -> Option<BoxPx> {
        self.crops.crop_box(&frame.camera, hypothesis)
    }

    /// The inputs of every hypothesis on `frame`.
    pub(crate) fn build(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
    ) -> Result<InputBatch, EvidenceError> {
        let rgb = checked_rgb(frame, "the learned evidence")?;
        let depth = match self.mode {
            Mode::Rgb => None,
            Mode::Rgbd => Some(checked_depth(frame, "the RGB-D learned evidence")?),
        };
        let camera = frame.camera;
        let (center, radius) = self.crops.sphere();
        let radius = radius.max(1e-3);
        let pixels = (self.side() * self.side()) as usize;
        let image = INPUT_CHANNELS * pixels;
        // The reference depth of each hypothesis: its sphere centre's.
        let z_ref: Vec<f32> = hypotheses
            .iter()
            .map(|h| h.transform_point(center).z)
            .collect();
        let mut indexed: Vec<Option<Vec<f32>>> = vec![None; hypotheses.len()];
        self.crops.map_each(
            &camera,
            hypotheses,
            &mut indexed,
            frame.index,
            |_, i, b, r| {
                let b = b?;
                let z = z_ref[i];
                let mut out = vec![0.0f32; 2 * image];
                let (obs, ren) = out.split_at_mut(image);
                fill_rendered(ren, r.depth_m, z, radius);
                self.fill_observed(obs, b, &camera, rgb, depth, z, radius);
                Some(out)
            },
        )?;
        let mut observed = vec![0.0f32; hypotheses.len() * image];
        let mut rendered = vec![0.0f32; hypotheses.len() * image];
        let mut has_crop = vec![false; hypotheses.len()];
        for (i, pair) in indexed.into_iter().enumerate() {
            if let Some(pair) = pair {
                observed[i * image..(i + 1) * image].copy_from_slice(&pair[..image]);
                rendered[i * image..(i + 1) * image].copy_from_slice(&pair[image..]);
                has_crop[i] = true;
            }
        }
        Ok(InputBatch {
            observed,
            rendered,
            has_crop,
        })
    }

    /// One image's observed channels (`INPUT_CHANNELS` planes) of crop `b`, depth
    /// relative to the centre depth `z` and the sphere's `radius`.
    #[allow(clippy::too_many_arguments)]
    fn fill_observed(
        &self,
        obs: &mut [f32],
        b: &BoxPx,
        camera: &crate::geometry::PinholeCamera,
        rgb: &crate::dataset::RgbImage,
        depth: Option<&crate::dataset::DepthImage>,
        z: f32,
        radius: f32,
    ) {
        let plane = (self.side() * self.side()) as usize;
        for k in 0..plane {
            let p = self.crops.pixel_centre(b, k);
            if let Some((x, y)) = camera.pixel_of(p) {
                let at = 3 * (y as usize * rgb.width as usize + x as usize);
                for c in 0..3 {
                    obs[c * plane + k] = f32::from(rgb.rgb[at + c]) / 255.0 - 0.5;
                }
                if let Some(d) = depth.and_then(|d| d.at(x, y)) {
                    obs[3 * plane + k] = relative_depth(d, z, radius);
                }
            }
        }
    }

    /// The rendered images of the object at each of `rotations`, its bounding sphere's
    /// centre on the optical axis of a camera whose image is the crop: the views of a
    /// rotation grid, as a codebook holds them (`[n, INPUT_CHANNELS, side, side]`,
    /// flattened). Off the axis, a hypothesis' crop shows about the same image when its
    /// rotation is turned by the viewing ray's angle.
    pub(crate) fn templates(&self, rotations: &[glam::Quat]) -> Result<Vec<f32>, EvidenceError> {
        let side = self.side();
        let (center, radius) = self.crops.sphere();
        let radius = radius.max(1e-3);
        // Any distance gives the same relative depths up to perspective: one at which
        // the crop is the whole image.
        let distance = 0.7f32.max(3.0 * radius);
        let half = 0.5 * side as f32;
        let focal = half * distance / (CROP_MARGIN as f32 * radius);
        let camera = crate::geometry::PinholeCamera {
            fx: focal,
            fy: focal,
            cx: half - 0.5,
            cy: half - 0.5,
            width: side,
            height: side,
        };
        let poses: Vec<Pose> = rotations
            .iter()
            .map(|q| Pose::new(*q, glam::Vec3::new(0.0, 0.0, distance) - *q * center))
            .collect();
        let image = INPUT_CHANNELS * (side * side) as usize;
        let mut out = vec![Vec::new(); poses.len()];
        self.crops
            .map_each(&camera, &poses, &mut out, 0, |_, _, _, r| {
                let mut ren = vec![0.0f32; image];
                fill_rendered(&mut ren, r.depth_m, distance, radius);
                ren
            })?;
        Ok(out.concat())
    }

    /// The observed images of crops around the bounding sphere centred at each of
    /// `centres_m` (camera frame), depth relative to each centre's; and whether each
    /// has a crop (an image of zeros where not).
    pub(crate) fn observed_around(
        &self,
        frame: &Frame,
        centres_m: &[glam::Vec3],
    ) -> Result<(Vec<f32>, Vec<bool>), EvidenceError> {
        use rayon::prelude::*;
        let rgb = checked_rgb(frame, "the learned evidence")?;
        let depth = match self.mode {
            Mode::Rgb => None,
            Mode::Rgbd => Some(checked_depth(frame, "the RGB-D learned evidence")?),
        };
        let camera = frame.camera;
        let (_, radius) = self.crops.sphere();
        let radius = radius.max(1e-3);
        let image = INPUT_CHANNELS * (self.side() * self.side()) as usize;
        let mut observed = vec![0.0f32; centres_m.len() * image];
        let has_crop: Vec<bool> = observed
            .par_chunks_mut(image.max(1))
            .zip(centres_m.par_iter())
            .map(|(obs, &c)| match self.crops.sphere_box(&camera, c) {
                Some(b) => {
                    self.fill_observed(obs, &b, &camera, rgb, depth, c.z, radius);
                    true
                }
                None => false,
            })
            .collect();
        Ok((observed, has_crop))
    }
}

/// One image's rendered channels (`INPUT_CHANNELS` planes) from a crop's rendered depths
/// (`> 0` on the object), relative to the centre depth `z` and the sphere's `radius`.
fn fill_rendered(ren: &mut [f32], depth_m: &[f32], z: f32, radius: f32) {
    let plane = depth_m.len();
    for (k, &r) in depth_m.iter().enumerate() {
        let on = r > 0.0;
        let m = if on { 0.5 } else { -0.5 };
        ren[k] = m;
        ren[plane + k] = m;
        ren[2 * plane + k] = m;
        ren[3 * plane + k] = if on {
            relative_depth(r, z, radius)
        } else {
            1.0
        };
    }
}

/// Depth `d` relative to the hypothesis' centre depth `z`, in sphere radii, squashed to
/// `[−1, 1]`.
#[inline]
fn relative_depth(d: f32, z: f32, radius: f32) -> f32 {
    ((d - z) / radius).clamp(-2.0, 2.0) / 2.0
}
