//! Depth free-space evidence (DESIGN.md, "The evidence triple"; ch. 3.4.2).
//!
//! Each hypothesis is rendered into a square crop around the projection of the object's
//! bounding sphere, and every object pixel of the rendering is compared with the observed
//! depth at the same place, with tolerance τ:
//!
//! - **support**: `|d − r| ≤ τ` — the sensor sees the hypothesised surface;
//! - **doubt**: `d > r + τ` — the sensor sees *behind* it: free space where the hypothesis
//!   claims a surface, which no occlusion explains away;
//! - **ambiguity**: `d < r − τ` (something in front) or no measurement.
//!
//! With `s`, `c`, `a` the three fractions of the hypothesis' object pixels (`s + c + a = 1`),
//! the model returns `C = c`, `A = a` and a likelihood from the share of the hypothesis
//! the observation does not explain, `u = c + w_a·a` (ambiguity counts with a weight
//! `w_a < 1`: an occluder explains a pixel, but less well than a matching surface):
//! `L = N(u; 0, σ) = exp(−u²/2σ²) / (σ√2π)`, a density with its peak `1/(σ√2π)` (≈ 2.7
//! for σ = 0.15) at full agreement. As with PoseRBPF's likelihood, `L` is a density, not a
//! fraction, so its scale against the doubt `C ∈ [0, 1]` is what makes CH-PF's rate
//! (eq. 3.8) low for a converged set and high for a refuted one. A hypothesis that
//! renders no pixel (behind the camera, or off the image) gets `(0, 0, 1)`: nothing
//! supports or refutes it.

use std::sync::Mutex;

use glam::{Vec2, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Evidence, EvidenceError, EvidenceModel};
use crate::dataset::Frame;
use crate::geometry::{BoxPx, PinholeCamera, Pose};
use crate::mesh::{TriangleMesh, simplify_to_budget};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

/// Parameters of [`DepthEvidence`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthEvidenceParams {
    /// Side of each hypothesis' crop, pixels.
    pub crop_px: u32,
    /// Depth tolerance τ, metres.
    pub tolerance_m: f64,
    /// σ of the likelihood's Gaussian on the unexplained share.
    pub support_sigma: f64,
    /// Weight `w_a` of ambiguous pixels in the unexplained share.
    pub ambiguity_weight: f64,
    /// Crop side as a multiple of the bounding sphere's projected diameter.
    pub margin: f64,
    /// Triangle budget of the mesh used for rendering (simplified when larger).
    pub render_triangles: usize,
}

impl Default for DepthEvidenceParams {
    fn default() -> Self {
        Self {
            crop_px: 64,
            tolerance_m: 0.01,
            support_sigma: 0.15,
            ambiguity_weight: 0.3,
            margin: 1.1,
            render_triangles: 3000,
        }
    }
}

/// The reusable buffers of one scoring call.
struct Buffers {
    renderer: CpuRenderer,
    crops: DepthCrops,
    cameras: Vec<PinholeCamera>,
    boxes: Vec<Option<BoxPx>>,
}

/// Depth free-space evidence for one object mesh.
pub struct DepthEvidence {
    params: DepthEvidenceParams,
    mesh: TriangleMesh,
    center: Vec3,
    radius_m: f32,
    buffers: Mutex<Buffers>,
}

impl std::fmt::Debug for DepthEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthEvidence")
            .field("params", &self.params)
            .field("triangles", &self.mesh.triangle_count())
            .finish()
    }
}

impl DepthEvidence {
    /// The model for `mesh` (object frame, metres), simplified to the triangle budget.
    pub fn new(mesh: &TriangleMesh, params: DepthEvidenceParams) -> Self {
        let mesh = simplify_to_budget(mesh, params.render_triangles.max(4));
        let center = mesh.bounds().map(|b| b.center()).unwrap_or(Vec3::ZERO);
        let radius_m = mesh
            .positions
            .iter()
            .map(|p| p.distance(center))
            .fold(0.0f32, f32::max);
        Self {
            params,
            mesh,
            center,
            radius_m,
            buffers: Mutex::new(Buffers {
                renderer: CpuRenderer::new(),
                crops: DepthCrops::new(),
                cameras: Vec::new(),
                boxes: Vec::new(),
            }),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &DepthEvidenceParams {
        &self.params
    }

    /// The crop box of a hypothesis in image coordinates, `None` when its bounding
    /// sphere does not lie in front of the camera.
    fn crop_box(&self, camera: &PinholeCamera, hypothesis: &Pose) -> Option<BoxPx> {
        let c = hypothesis.transform_point(self.center);
        if c.z <= self.radius_m + 0.01 {
            return None;
        }
        let uv = camera.project(c)?;
        let half = (self.params.margin as f32) * camera.fx.max(camera.fy) * self.radius_m / c.z;
        let b = BoxPx::new(uv.x - half, uv.y - half, uv.x + half, uv.y + half);
        // A crop entirely off the image has nothing to compare with.
        b.clipped(camera.width, camera.height).map(|_| b)
    }
}

/// Counts of the three kinds of object pixels.
#[derive(Default)]
struct Counts {
    support: u32,
    doubt: u32,
    ambiguity: u32,
}

impl EvidenceModel for DepthEvidence {
    fn name(&self) -> &str {
        "depth"
    }

    fn score(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
        out: &mut [Evidence],
    ) -> Result<(), EvidenceError> {
        EvidenceError::check_buffer(hypotheses.len(), out.len())?;
        let depth = frame
            .depth
            .as_ref()
            .ok_or_else(|| EvidenceError::MissingInput {
                frame: frame.index,
                what: "the depth evidence model needs a depth image (this sequence is RGB-only; use an RGB evidence model or --mode rgb)".into(),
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
        let mut guard = self
            .buffers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let Buffers {
            renderer,
            crops,
            cameras,
            boxes,
        } = &mut *guard;
        let side = self.params.crop_px.max(1);
        boxes.clear();
        boxes.extend(hypotheses.iter().map(|h| self.crop_box(&camera, h)));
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
        renderer
            .render(
                &self.mesh,
                CropCameras::PerHypothesis(cameras),
                hypotheses,
                crops,
            )
            .map_err(|e| EvidenceError::MissingInput {
                frame: frame.index,
                what: format!("rendering failed: {e}"),
            })?;
        let tau = self.params.tolerance_m as f32;
        let sigma = self.params.support_sigma.max(1e-6);
        let peak = 1.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt());
        let w_a = self.params.ambiguity_weight;
        let crops = &*crops;
        out.par_iter_mut()
            .enumerate()
            .zip(boxes.par_iter())
            .with_min_len(16)
            .for_each(|((i, e), b)| {
                let Some(b) = b else {
                    *e = Evidence::new(0.0, 0.0, 1.0);
                    return;
                };
                let scale = b.width() / side as f32;
                let rendered = crops.crop(i);
                let mut counts = Counts::default();
                for (k, &r) in rendered.iter().enumerate() {
                    if r <= 0.0 {
                        continue;
                    }
                    let (col, row) = ((k as u32 % side) as f32, (k as u32 / side) as f32);
                    // Centre of crop pixel (col, row) in image coordinates.
                    let p = Vec2::new(b.x1 + (col + 0.5) * scale, b.y1 + (row + 0.5) * scale);
                    let observed = camera.pixel_of(p).and_then(|(x, y)| depth.at(x, y));
                    match observed {
                        Some(d) if (d - r).abs() <= tau => counts.support += 1,
                        Some(d) if d > r + tau => counts.doubt += 1,
                        _ => counts.ambiguity += 1,
                    }
                }
                let total = counts.support + counts.doubt + counts.ambiguity;
                *e = if total == 0 {
                    Evidence::new(0.0, 0.0, 1.0)
                } else {
                    let n = f64::from(total);
                    let (c, a) = (f64::from(counts.doubt) / n, f64::from(counts.ambiguity) / n);
                    let u = c + w_a * a;
                    Evidence::new(peak * (-(u * u) / (2.0 * sigma * sigma)).exp(), c, a)
                };
            });
        Ok(())
    }
}
