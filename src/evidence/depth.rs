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

use serde::{Deserialize, Serialize};

use super::crop::{CropRenderer, PixelMap};
use super::{Evidence, EvidenceError, EvidenceModel, check_param, unexplained_likelihood};
use crate::dataset::{DepthImage, Frame};
use crate::geometry::{BoxPx, Pose};
use crate::mesh::TriangleMesh;
use crate::render::{PixelRect, RenderedCrop};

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

impl DepthEvidenceParams {
    /// Checks every value; on failure returns the key and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        super::check_crop_px(self.crop_px)?;
        check_param(
            "tolerance_m",
            self.tolerance_m,
            "a finite number > 0",
            |v: f64| v.is_finite() && v > 0.0,
        )?;
        super::check_sigma(self.support_sigma)?;
        super::check_margin(self.margin)?;
        super::check_weight("ambiguity_weight", self.ambiguity_weight)?;
        super::check_triangles(self.render_triangles)
    }
}

/// Depth free-space evidence for one object mesh.
pub struct DepthEvidence {
    params: DepthEvidenceParams,
    crops: CropRenderer,
}

impl std::fmt::Debug for DepthEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthEvidence")
            .field("params", &self.params)
            .field("crops", &self.crops)
            .finish()
    }
}

impl DepthEvidence {
    /// The model for `mesh` (object frame, metres), simplified to the triangle budget.
    pub fn new(mesh: &TriangleMesh, params: DepthEvidenceParams) -> Self {
        let crops = CropRenderer::new(mesh, params.render_triangles, params.crop_px, params.margin);
        Self { params, crops }
    }

    /// The parameters.
    pub fn params(&self) -> &DepthEvidenceParams {
        &self.params
    }

    /// Classifies every object pixel of one hypothesis' rendered crop against the observed
    /// depth (`map`, the crop pixels' places in the image), calls `visit(pixel, class)` for
    /// each, and returns the hypothesis' evidence triple. Pixels outside the rectangle the
    /// crop was drawn in are background and not visited.
    fn classify_crop(
        &self,
        depth: &DepthImage,
        map: &mut PixelMap,
        rendered: RenderedCrop<'_>,
        mut visit: impl FnMut(usize, PixelClass),
    ) -> Evidence {
        let tau = self.params.tolerance_m as f32;
        let Some(rect) = rendered.drawn else {
            return Evidence::new(0.0, 0.0, 1.0);
        };
        let (side, image_width) = (rendered.width, depth.width() as usize);
        let on = map.on_columns();
        let (on_start, on_end) = (
            on.start.clamp(rect.x0, rect.x1 + 1),
            on.end.clamp(rect.x0, rect.x1 + 1),
        );
        // Object pixels, and of them those supporting and those doubting; the rest are
        // ambiguous.
        let (mut objects, mut support, mut doubt) = (0u32, 0u32, 0u32);
        for y in rect.y0..=rect.y1 {
            let row = &rendered.depth_m[y * side..(y + 1) * side];
            // Columns `x0..on_start` and `on_end..=x1` are off the image, and so is the
            // whole row when its image row is: nothing measured there.
            let image_row = map.row(y);
            let (compared, off) = match image_row {
                Some(_) => (on_start..on_end, [rect.x0..on_start, on_end..rect.x1 + 1]),
                None => (0..0, [rect.x0..rect.x1 + 1, 0..0]),
            };
            for x in off.into_iter().flatten() {
                if is_object(row[x]) {
                    objects += 1;
                    visit(y * side + x, PixelClass::Ambiguity);
                }
            }
            let Some(image_row) = image_row else {
                continue;
            };
            let observed = map.gather_depth(
                &depth.depth_m()[image_row * image_width..(image_row + 1) * image_width],
                compared.clone(),
            );
            // Branch-free, over two contiguous slices, so that it vectorises.
            for (x, (&r, &d)) in compared.zip(row[on_start..on_end].iter().zip(observed)) {
                // As `DepthImage::at`: a measurement is finite and positive.
                let measured = (d > 0.0) & (d < f32::INFINITY);
                let object = is_object(r);
                let supports = object & measured & ((d - r).abs() <= tau);
                let doubts = object & measured & !supports & (d > r + tau);
                objects += u32::from(object);
                support += u32::from(supports);
                doubt += u32::from(doubts);
                if object {
                    visit(
                        y * side + x,
                        if supports {
                            PixelClass::Support
                        } else if doubts {
                            PixelClass::Doubt
                        } else {
                            PixelClass::Ambiguity
                        },
                    );
                }
            }
        }
        if objects == 0 {
            return Evidence::new(0.0, 0.0, 1.0);
        }
        let n = f64::from(objects);
        let ambiguity = objects - support - doubt;
        let (c, a) = (f64::from(doubt) / n, f64::from(ambiguity) / n);
        let u = c + self.params.ambiguity_weight * a;
        Evidence::new(unexplained_likelihood(u, self.params.support_sigma), c, a)
    }

    /// Why `hypothesis` gets the evidence it gets on `frame`: its rendered depth crop and
    /// the class of every crop pixel. `None` when the hypothesis projects to no crop
    /// (behind the camera or off the image).
    pub fn explain(
        &self,
        frame: &Frame,
        hypothesis: &Pose,
    ) -> Result<Option<Explanation>, EvidenceError> {
        let depth = Self::checked_depth(frame)?;
        let Some((b, rendered)) = self
            .crops
            .render_one(&frame.camera, hypothesis, frame.index)?
        else {
            return Ok(None);
        };
        let side = self.crops.side();
        let mut map = PixelMap::default();
        map.fill(&b, side, frame.camera.width, frame.camera.height);
        let whole = RenderedCrop {
            depth_m: &rendered,
            width: side as usize,
            drawn: Some(PixelRect {
                x0: 0,
                x1: side as usize - 1,
                y0: 0,
                y1: side as usize - 1,
            }),
        };
        let mut classes = vec![PixelClass::Background; rendered.len()];
        let evidence = self.classify_crop(depth, &mut map, whole, |k, c| classes[k] = c);
        Ok(Some(Explanation {
            crop: b,
            side_px: side,
            rendered_depth_m: rendered,
            classes,
            evidence,
        }))
    }

    /// The frame's depth image, checked against its camera.
    fn checked_depth(frame: &Frame) -> Result<&DepthImage, EvidenceError> {
        super::crop::checked_depth(frame, "the depth evidence model")
    }
}

/// Whether a rendered depth is an object pixel: anything but a depth `≤ 0` (the
/// renderer's "absent"), so that a NaN would count, as a pixel nothing explains.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // the negation is what keeps NaN in
#[inline]
fn is_object(rendered_m: f32) -> bool {
    !(rendered_m <= 0.0)
}

/// What one pixel of a hypothesis' rendered crop says about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelClass {
    /// The hypothesis renders nothing here.
    Background,
    /// The sensor sees the hypothesised surface (within τ).
    Support,
    /// The sensor sees behind the hypothesised surface: free space refutes it.
    Doubt,
    /// Something is in front of it, or there is no measurement.
    Ambiguity,
}

impl PixelClass {
    /// The colour a person looks at: support green, doubt red, ambiguity grey,
    /// background black.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            PixelClass::Background => [0, 0, 0],
            PixelClass::Support => [40, 200, 70],
            PixelClass::Doubt => [220, 40, 40],
            PixelClass::Ambiguity => [150, 150, 150],
        }
    }
}

/// Why a hypothesis got its evidence triple ([`DepthEvidence::explain`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    /// The crop in image coordinates, pixels.
    pub crop: BoxPx,
    /// Side of the square crop, pixels.
    pub side_px: u32,
    /// The rendered depth, metres, row-major; `0` where the hypothesis renders nothing.
    pub rendered_depth_m: Vec<f32>,
    /// The class of each crop pixel, row-major.
    pub classes: Vec<PixelClass>,
    /// The evidence triple these classes give.
    pub evidence: Evidence,
}

impl Explanation {
    /// The classes as an RGB image (`side × side × 3` bytes), [`PixelClass::rgb`] colours.
    pub fn class_rgb(&self) -> Vec<u8> {
        self.classes.iter().flat_map(|c| c.rgb()).collect()
    }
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
        let depth = Self::checked_depth(frame)?;
        self.crops.score_each(
            &frame.camera,
            hypotheses,
            out,
            frame.index,
            |_, map, rendered| self.classify_crop(depth, map, rendered, |_, _| {}),
        )?;
        Ok(())
    }

    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        self.crops
            .render_only(&frame.camera, hypotheses, frame.index)?;
        Ok(true)
    }
}
