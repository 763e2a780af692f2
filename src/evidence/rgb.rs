//! Colour evidence for RGB-only sequences (no depth, no trained network).
//!
//! The object is described by a colour model: a histogram of its model colours (texture or
//! vertex colours of the mesh, or the colour a built-in object is made of) under the
//! brightness changes shading causes. Each frame gives a background model: the histogram
//! of the whole image. Both are over the same bins — rg chromaticity (brightness-free) ×
//! a coarse intensity — with a floor so no colour is impossible. A third, "other"
//! explanation is uniform over the bins with weight `other_weight` (an occluder or clutter
//! of a colour neither model knows). For an image colour `c` the posteriors are
//! `q_obj = P_obj(c) / Z` and `q_bg = P_bg(c) / Z` with
//! `Z = P_obj(c) + P_bg(c) + other_weight / bins`: a colour common in the image and foreign
//! to the object is confidently background, a rare one is explained by neither.
//!
//! Each hypothesis is rendered into a crop (as for the depth model) and every crop pixel
//! is classified:
//!
//! - inside the rendered silhouette: **support** when the pixel is confidently
//!   object-coloured (`q_obj ≥ object_posterior`), **doubt** when it is confidently
//!   background-coloured (`q_bg ≥ background_posterior`): the hypothesis claims the object
//!   where the image shows what the rest of the image is made of; **ambiguity** otherwise
//!   (colours both could have, or an occluder of a colour rare in the image). Colour
//!   cannot tell a large occluder from the background: one covering much of the image
//!   becomes part of the background model and counts as doubt;
//! - outside the silhouette, in the crop's margin: a confidently object-coloured pixel is
//!   **doubt** as well, weighted by `outside_weight` (< 1, since another object may share
//!   the colour): the object is seen where the hypothesis says there is none — what a
//!   shifted, flipped or too-small hypothesis leaves uncovered.
//!
//! With `n_in` silhouette pixels, `d_in` / `a_in` of them doubted / ambiguous and `o_out`
//! object-coloured pixels outside, the model returns
//! `C = (d_in + w·o_out) / (n_in + w·o_out)`, `A = a_in / (n_in + w·o_out)`, and, as the
//! depth model does, `L = N(u; 0, σ)` on the unexplained share `u = C + w_a·A`.

use serde::{Deserialize, Serialize};

use super::crop::CropRenderer;
use super::{Evidence, EvidenceError, EvidenceModel, unexplained_likelihood};
use crate::dataset::{Frame, RgbImage};
use crate::geometry::{BoxPx, Pose};
use crate::mesh::TriangleMesh;

/// Parameters of [`RgbEvidence`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RgbEvidenceParams {
    /// Side of each hypothesis' crop, pixels.
    pub crop_px: u32,
    /// Object posterior at or above which a pixel counts as object-coloured.
    pub object_posterior: f64,
    /// Background posterior at or above which a pixel counts as background-coloured.
    pub background_posterior: f64,
    /// Weight of the uniform "other colour" explanation (in units of one bin's share).
    pub other_weight: f64,
    /// Weight of object-coloured pixels outside the silhouette in the doubt.
    pub outside_weight: f64,
    /// σ of the likelihood's Gaussian on the unexplained share.
    pub support_sigma: f64,
    /// Weight `w_a` of ambiguous pixels in the unexplained share.
    pub ambiguity_weight: f64,
    /// Crop side as a multiple of the bounding sphere's projected diameter.
    pub margin: f64,
    /// Triangle budget of the mesh used for rendering.
    pub render_triangles: usize,
}

impl Default for RgbEvidenceParams {
    fn default() -> Self {
        Self {
            crop_px: 64,
            object_posterior: 0.6,
            background_posterior: 0.6,
            other_weight: 8.0,
            outside_weight: 0.5,
            support_sigma: 0.15,
            ambiguity_weight: 0.3,
            margin: 1.3,
            render_triangles: 3000,
        }
    }
}

/// Chromaticity bins per axis.
const CHROMA_BINS: usize = 12;
/// Intensity bins.
const INTENSITY_BINS: usize = 4;
/// Number of bins of a colour histogram.
pub const COLOUR_BINS: usize = CHROMA_BINS * CHROMA_BINS * INTENSITY_BINS;

/// The bin of an RGB colour: rg chromaticity × intensity.
#[inline]
pub fn colour_bin([r, g, b]: [u8; 3]) -> usize {
    let (r, g, b) = (f32::from(r), f32::from(g), f32::from(b));
    let sum = r + g + b;
    let i = ((sum / 766.0) * INTENSITY_BINS as f32) as usize;
    // Near black the chromaticity is noise: those colours share one chromaticity bin.
    let (cr, cg) = if sum < 30.0 {
        (0, 0)
    } else {
        let q = |v: f32| ((v / sum) * CHROMA_BINS as f32).min(CHROMA_BINS as f32 - 1.0) as usize;
        (q(r), q(g))
    };
    (cr * CHROMA_BINS + cg) * INTENSITY_BINS + i.min(INTENSITY_BINS - 1)
}

/// A normalised colour histogram with a floor (no colour has probability zero).
#[derive(Debug, Clone, PartialEq)]
pub struct ColourModel {
    probability: Vec<f32>,
}

impl ColourModel {
    /// The histogram of `colours`, mixed with a uniform share `floor`. `None` without
    /// colours.
    pub fn from_colours(colours: impl IntoIterator<Item = [u8; 3]>, floor: f32) -> Option<Self> {
        let mut counts = vec![0f32; COLOUR_BINS];
        let mut n = 0f32;
        for c in colours {
            counts[colour_bin(c)] += 1.0;
            n += 1.0;
        }
        if n == 0.0 {
            return None;
        }
        let floor = floor.clamp(1e-6, 1.0);
        let uniform = floor / COLOUR_BINS as f32;
        Some(Self {
            probability: counts
                .iter()
                .map(|c| (1.0 - floor) * c / n + uniform)
                .collect(),
        })
    }

    /// The model of an object made of `base` colours, under shading that scales the
    /// brightness between 35 % and 100 % (what Lambertian light does to one material).
    pub fn from_material(base: &[[u8; 3]]) -> Option<Self> {
        let shades = (0..14).map(|k| 0.35 + 0.05 * k as f32);
        let colours: Vec<[u8; 3]> = base
            .iter()
            .flat_map(|c| {
                shades.clone().map(move |s| {
                    let f = |v: u8| (f32::from(v) * s).round().clamp(0.0, 255.0) as u8;
                    [f(c[0]), f(c[1]), f(c[2])]
                })
            })
            .collect();
        Self::from_colours(colours, 0.02)
    }

    /// The background model of an image: the histogram of every third pixel in both
    /// directions.
    pub fn of_image(image: &RgbImage) -> Option<Self> {
        let (w, h) = (image.width as usize, image.height as usize);
        let pixels = (0..h)
            .step_by(3)
            .flat_map(move |y| (0..w).step_by(3).map(move |x| y * w + x))
            .filter_map(|k| image.rgb.get(3 * k..3 * k + 3))
            .map(|p| [p[0], p[1], p[2]]);
        Self::from_colours(pixels, 0.02)
    }

    /// The model of what a detection shows: the pixels of the central `share` (per side)
    /// of `bbox` (an object's appearance learnt from the first detection when its model
    /// has no colours). `None` when the box holds no pixel.
    pub fn from_box(image: &RgbImage, bbox: &BoxPx, share: f32) -> Option<Self> {
        let c = bbox.center();
        let (hw, hh) = (0.5 * share * bbox.width(), 0.5 * share * bbox.height());
        let inner = BoxPx::new(c.x - hw, c.y - hh, c.x + hw, c.y + hh);
        let (xs, ys) = inner.pixel_ranges(image.width, image.height)?;
        let w = image.width as usize;
        let pixels = ys.flat_map(move |y| xs.clone().map(move |x| y as usize * w + x as usize));
        Self::from_colours(
            pixels.filter_map(|k| image.rgb.get(3 * k..3 * k + 3).map(|p| [p[0], p[1], p[2]])),
            0.02,
        )
    }

    /// The probability of the bin of `colour`.
    #[inline]
    pub fn probability(&self, colour: [u8; 3]) -> f32 {
        self.probability[colour_bin(colour)]
    }
}

/// Colour evidence for one object: support, doubt and ambiguity from the image colours
/// inside and around each hypothesis' silhouette (see `src/evidence/rgb.rs` for the terms).
#[derive(Debug)]
pub struct RgbEvidence {
    params: RgbEvidenceParams,
    object: ColourModel,
    crops: CropRenderer,
}

impl RgbEvidence {
    /// The model for `mesh` (object frame, metres) with the object's colour model.
    pub fn new(mesh: &TriangleMesh, object: ColourModel, params: RgbEvidenceParams) -> Self {
        let crops = CropRenderer::new(mesh, params.render_triangles, params.crop_px, params.margin);
        Self {
            params,
            object,
            crops,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &RgbEvidenceParams {
        &self.params
    }

    /// The per-bin class of a pixel inside a silhouette (0 support, 1 doubt,
    /// 2 ambiguity) and whether it is object-coloured.
    fn class_table(&self, background: &ColourModel) -> Vec<(u8, bool)> {
        let other = (self.params.other_weight.max(0.0) / COLOUR_BINS as f64) as f32;
        let (hi_obj, hi_bg) = (
            self.params.object_posterior as f32,
            self.params.background_posterior as f32,
        );
        self.object
            .probability
            .iter()
            .zip(&background.probability)
            .map(|(&o, &b)| {
                let z = o + b + other;
                let (q_obj, q_bg) = (o / z, b / z);
                let class = if q_obj >= hi_obj {
                    0
                } else if q_bg >= hi_bg {
                    1
                } else {
                    2
                };
                (class, q_obj >= hi_obj)
            })
            .collect()
    }
}

impl EvidenceModel for RgbEvidence {
    fn name(&self) -> &str {
        "rgb"
    }

    fn score(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
        out: &mut [Evidence],
    ) -> Result<(), EvidenceError> {
        EvidenceError::check_buffer(hypotheses.len(), out.len())?;
        let image = super::crop::checked_rgb(frame, "the RGB evidence model")?;
        let camera = frame.camera;
        let background =
            ColourModel::of_image(image).ok_or_else(|| EvidenceError::MissingInput {
                frame: frame.index,
                what: "the colour image is empty".into(),
            })?;
        let classes = self.class_table(&background);
        let w_out = self.params.outside_weight;
        let (w_a, sigma) = (self.params.ambiguity_weight, self.params.support_sigma);
        let width = image.width as usize;
        self.crops
            .score_each(&camera, hypotheses, out, frame.index, |b, rendered| {
                let (mut inside, mut doubt, mut ambiguous, mut outside) = (0u32, 0u32, 0u32, 0u32);
                for (k, &r) in rendered.iter().enumerate() {
                    let p = self.crops.pixel_centre(b, k);
                    let Some((x, y)) = camera.pixel_of(p) else {
                        if r > 0.0 {
                            // Off the image: nothing seen either way.
                            inside += 1;
                            ambiguous += 1;
                        }
                        continue;
                    };
                    let i = 3 * (y as usize * width + x as usize);
                    let (class, object_coloured) =
                        classes[colour_bin([image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]])];
                    if r > 0.0 {
                        inside += 1;
                        doubt += u32::from(class == 1);
                        ambiguous += u32::from(class == 2);
                    } else {
                        outside += u32::from(object_coloured);
                    }
                }
                if inside == 0 {
                    return Evidence::new(0.0, 0.0, 1.0);
                }
                let o = w_out * f64::from(outside);
                let n = f64::from(inside) + o;
                let c = (f64::from(doubt) + o) / n;
                let a = f64::from(ambiguous) / n;
                let u = c + w_a * a;
                Evidence::new(unexplained_likelihood(u, sigma), c, a)
            })
    }

    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        self.crops
            .render_only(&frame.camera, hypotheses, frame.index)?;
        Ok(true)
    }
}
