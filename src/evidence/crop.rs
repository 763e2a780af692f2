//! What the image evidence models share: a square crop per hypothesis around the
//! projection of the object's bounding sphere, the hypothesis rendered into it (fused
//! with the model's per-crop comparison), and the mapping from crop pixels to image
//! pixels.

use std::sync::Mutex;

use glam::{Vec2, Vec3};

use super::{Evidence, EvidenceError};
use crate::dataset::{DepthImage, Frame, RgbImage};
use crate::geometry::{BoxPx, PinholeCamera, Pose};
use crate::mesh::{TriangleMesh, simplify_to_budget};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

/// A mesh ready for crop rendering, with reusable per-batch buffers.
pub(crate) struct CropRenderer {
    pub(crate) mesh: TriangleMesh,
    center: Vec3,
    radius_m: f32,
    margin: f32,
    side: u32,
    buffers: Mutex<(Vec<PinholeCamera>, Vec<Option<BoxPx>>)>,
}

impl CropRenderer {
    /// `mesh` simplified to `triangles`, crops of `side` pixels spanning `margin` times
    /// the bounding sphere's projected diameter.
    pub(crate) fn new(mesh: &TriangleMesh, triangles: usize, side: u32, margin: f64) -> Self {
        let mesh = simplify_to_budget(mesh, triangles.max(4));
        let (center, radius_m) = mesh.bounding_sphere();
        Self {
            mesh,
            center,
            radius_m,
            margin: margin as f32,
            side: side.max(1),
            buffers: Mutex::new((Vec::new(), Vec::new())),
        }
    }

    /// Side of the crops, pixels.
    pub(crate) fn side(&self) -> u32 {
        self.side
    }

    /// The crop box of a hypothesis in image coordinates, `None` when its bounding
    /// sphere does not lie in front of the camera or the crop is off the image.
    pub(crate) fn crop_box(&self, camera: &PinholeCamera, hypothesis: &Pose) -> Option<BoxPx> {
        let c = hypothesis.transform_point(self.center);
        if c.z <= self.radius_m + 0.01 {
            return None;
        }
        let uv = camera.project(c)?;
        let half = self.margin * camera.fx.max(camera.fy) * self.radius_m / c.z;
        let b = BoxPx::new(uv.x - half, uv.y - half, uv.x + half, uv.y + half);
        b.clipped(camera.width, camera.height).map(|_| b)
    }

    /// The image position of the centre of crop pixel `k` (row-major) of crop `b`.
    #[inline]
    pub(crate) fn pixel_centre(&self, b: &BoxPx, k: usize) -> Vec2 {
        let scale = b.width() / self.side as f32;
        let (col, row) = ((k as u32 % self.side) as f32, (k as u32 / self.side) as f32);
        Vec2::new(b.x1 + (col + 0.5) * scale, b.y1 + (row + 0.5) * scale)
    }

    /// Renders every hypothesis into its crop and sets `out[i] = compare(box, crop)`;
    /// hypotheses without a crop get `(0, 0, 1)`: nothing supports or refutes them.
    pub(crate) fn score_each(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        out: &mut [Evidence],
        frame: usize,
        compare: impl Fn(&BoxPx, &[f32]) -> Evidence + Sync,
    ) -> Result<(), EvidenceError> {
        self.map_each(camera, hypotheses, out, frame, |_, b, rendered| match b {
            Some(b) => compare(b, rendered),
            None => Evidence::new(0.0, 0.0, 1.0),
        })
    }

    /// Renders every hypothesis into its crop and sets `out[i] = f(i, box, crop)`, the box
    /// `None` (and the crop empty of the object) for hypotheses without a crop.
    pub(crate) fn map_each<T: Send>(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        out: &mut [T],
        frame: usize,
        f: impl Fn(usize, Option<&BoxPx>, &[f32]) -> T + Sync,
    ) -> Result<(), EvidenceError> {
        let mut guard = self
            .buffers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let (cameras, boxes) = &mut *guard;
        let side = self.side;
        boxes.clear();
        boxes.extend(hypotheses.iter().map(|h| self.crop_box(camera, h)));
        cameras.clear();
        cameras.extend(boxes.iter().map(|b| match b {
            Some(b) => camera.crop(b, side, side),
            // A valid camera whose crop is never compared.
            None => PinholeCamera {
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
                width: side,
                height: side,
            },
        }));
        let boxes = &*boxes;
        // Rendering fused with the comparison: each crop is compared while in cache.
        CpuRenderer::new()
            .render_reduce(
                &self.mesh,
                CropCameras::PerHypothesis(cameras),
                hypotheses,
                out,
                |i, rendered| f(i, boxes[i].as_ref(), rendered),
            )
            .map_err(|e| EvidenceError::MissingInput {
                frame,
                what: format!("rendering failed: {e}"),
            })
    }

    /// Renders every hypothesis into its crop as [`map_each`](Self::map_each) does, and
    /// compares nothing.
    pub(crate) fn render_only(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        frame: usize,
    ) -> Result<(), EvidenceError> {
        let mut out = vec![0.0f32; hypotheses.len()];
        // One pixel read per crop, so that the rendering cannot be optimised away.
        self.map_each(camera, hypotheses, &mut out, frame, |_, _, rendered| {
            std::hint::black_box(rendered)
                .first()
                .copied()
                .unwrap_or(0.0)
        })
    }

    /// The centre of the object's bounding sphere (object frame) and its radius, metres.
    pub(crate) fn sphere(&self) -> (Vec3, f32) {
        (self.center, self.radius_m)
    }

    /// One hypothesis' crop box and rendered crop, `None` without a crop.
    pub(crate) fn render_one(
        &self,
        camera: &PinholeCamera,
        hypothesis: &Pose,
        frame: usize,
    ) -> Result<Option<(BoxPx, Vec<f32>)>, EvidenceError> {
        let Some(b) = self.crop_box(camera, hypothesis) else {
            return Ok(None);
        };
        let mut crops = DepthCrops::new();
        CpuRenderer::new()
            .render(
                &self.mesh,
                CropCameras::Shared(&camera.crop(&b, self.side, self.side)),
                std::slice::from_ref(hypothesis),
                &mut crops,
            )
            .map_err(|e| EvidenceError::MissingInput {
                frame,
                what: format!("rendering failed: {e}"),
            })?;
        Ok(Some((b, crops.crop(0).to_vec())))
    }
}

impl std::fmt::Debug for CropRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CropRenderer")
            .field("triangles", &self.mesh.triangle_count())
            .field("side", &self.side)
            .finish()
    }
}

/// The frame's colour image, checked against its camera; `model` names who needs it in
/// the error (`the RGB evidence model`).
pub(crate) fn checked_rgb<'a>(
    frame: &'a Frame,
    model: &str,
) -> Result<&'a RgbImage, EvidenceError> {
    let image = frame
        .rgb
        .as_ref()
        .ok_or_else(|| EvidenceError::MissingInput {
            frame: frame.index,
            what: format!("{model} needs a colour image"),
        })?;
    let camera = frame.camera;
    if (image.width, image.height) != (camera.width, camera.height)
        || image.rgb.len() != 3 * image.width as usize * image.height as usize
    {
        return Err(EvidenceError::MissingInput {
            frame: frame.index,
            what: format!(
                "colour image is {}×{} ({} bytes) but the camera is {}×{}",
                image.width,
                image.height,
                image.rgb.len(),
                camera.width,
                camera.height
            ),
        });
    }
    Ok(image)
}

/// The frame's depth image, checked against its camera; `model` names who needs it in
/// the error.
pub(crate) fn checked_depth<'a>(
    frame: &'a Frame,
    model: &str,
) -> Result<&'a DepthImage, EvidenceError> {
    let depth = frame
        .depth
        .as_ref()
        .ok_or_else(|| EvidenceError::MissingInput {
            frame: frame.index,
            what: format!("{model} needs a depth image (this sequence is RGB-only; use an RGB evidence model or --mode rgb)"),
        })?;
    let camera = frame.camera;
    if (depth.width(), depth.height()) != (camera.width, camera.height) {
        return Err(EvidenceError::MissingInput {
            frame: frame.index,
            what: format!(
                "depth image is {}×{} but the camera is {}×{}",
                depth.width(),
                depth.height(),
                camera.width,
                camera.height
            ),
        });
    }
    Ok(depth)
}
