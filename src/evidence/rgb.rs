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

use std::sync::Mutex;

use rayon::prelude::*;

use super::crop::{CropRenderer, PixelMap};
use super::{Evidence, EvidenceError, EvidenceModel, check_param, unexplained_likelihood};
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

impl RgbEvidenceParams {
    /// Checks every value; on failure returns the key and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        super::check_crop_px(self.crop_px)?;
        let share =
            |key: &str, v: f64| check_param(key, v, "in (0, 1]", |v: f64| v > 0.0 && v <= 1.0);
        share("object_posterior", self.object_posterior)?;
        share("background_posterior", self.background_posterior)?;
        check_param(
            "other_weight",
            self.other_weight,
            "a finite number ≥ 0",
            |v: f64| v.is_finite() && v >= 0.0,
        )?;
        super::check_sigma(self.support_sigma)?;
        super::check_margin(self.margin)?;
        super::check_weight("outside_weight", self.outside_weight)?;
        super::check_weight("ambiguity_weight", self.ambiguity_weight)?;
        super::check_triangles(self.render_triangles)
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
    /// The last frame's [`ClassMap`] cells, reused.
    cells: Mutex<Vec<u8>>,
}

impl RgbEvidence {
    /// The model for `mesh` (object frame, metres) with the object's colour model.
    pub fn new(mesh: &TriangleMesh, object: ColourModel, params: RgbEvidenceParams) -> Self {
        let crops = CropRenderer::new(mesh, params.render_triangles, params.crop_px, params.margin);
        Self {
            params,
            object,
            crops,
            cells: Mutex::new(Vec::new()),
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
        // Each image pixel's class, once, over the pixels the crops can reach.
        let side = self.crops.side();
        let reach = hypotheses
            .iter()
            .filter_map(|h| self.crops.crop_box(&camera, h))
            .map(|b| PixelMap::bounds(&b, side, camera.width, camera.height))
            .reduce(|a, b| {
                [
                    a[0].min(b[0]),
                    a[1].max(b[1]),
                    a[2].min(b[2]),
                    a[3].max(b[3]),
                ]
            });
        // The buffer is taken out of its lock, not held across the parallel work below.
        let mut buffer = std::mem::take(
            &mut *self
                .cells
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        );
        let cells = ClassMap::fill(&mut buffer, image, &classes, reach);
        let scored =
            self.crops
                .score_each(&camera, hypotheses, out, frame.index, |_, map, rendered| {
                    let (mut inside, mut doubt, mut ambiguous, mut outside) =
                        (0u32, 0u32, 0u32, 0u32);
                    let side = rendered.width;
                    let on = map.on_columns();
                    for (y, row) in rendered.depth_m.chunks_exact(side).enumerate() {
                        let image_row = map.row(y).map(|iy| cells.row(iy));
                        let (compared, off) = match image_row {
                            Some(_) => (on.clone(), [0..on.start, on.end..side]),
                            None => (0..0, [0..side, 0..0]),
                        };
                        // Off the image: nothing seen either way.
                        for x in off.into_iter().flatten() {
                            let object = u32::from(row[x] > 0.0);
                            inside += object;
                            ambiguous += object;
                        }
                        let Some(image_row) = image_row else {
                            continue;
                        };
                        let seen = map.gather_cells(
                            image_row,
                            cells.x0,
                            compared.clone(),
                            CLASS_AMBIGUOUS,
                        );
                        // Branch-free, over two contiguous slices, so that it vectorises.
                        for (&r, &cell) in row[compared].iter().zip(seen) {
                            let object = r > 0.0;
                            let class = cell & CLASS_BITS;
                            inside += u32::from(object);
                            doubt += u32::from(object & (class == 1));
                            ambiguous += u32::from(object & (class == 2));
                            outside += u32::from(!object & (cell & OBJECT_COLOURED != 0));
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
                });
        *self
            .cells
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = buffer;
        scored
    }

    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        self.crops
            .render_only(&frame.camera, hypotheses, frame.index)?;
        Ok(true)
    }
}

/// The bits of a [`ClassMap`] cell that hold the class inside a silhouette (0 support,
/// 1 doubt, 2 ambiguity).
const CLASS_BITS: u8 = 0b11;
/// The bit of a [`ClassMap`] cell set when the pixel is object-coloured.
const OBJECT_COLOURED: u8 = 0b100;

/// The class table's verdict on every pixel of a rectangle of the image, computed once per
/// scoring call instead of once per crop pixel.
struct ClassMap<'a> {
    cells: &'a [u8],
    x0: usize,
    y0: usize,
    width: usize,
}

impl<'a> ClassMap<'a> {
    /// The cells of `image`'s pixels in `reach` (`[x0, x1, y0, y1]`, inclusive; nothing
    /// when `None`), in `buffer`, rows in parallel.
    fn fill(
        buffer: &'a mut Vec<u8>,
        image: &RgbImage,
        classes: &[(u8, bool)],
        reach: Option<[u32; 4]>,
    ) -> Self {
        let [x0, x1, y0, y1] = reach.map_or([0, 0, 0, 0], |r| r.map(|v| v as usize));
        let (width, height) = if reach.is_some() {
            (x1 + 1 - x0, y1 + 1 - y0)
        } else {
            (0, 0)
        };
        buffer.clear();
        buffer.resize(width * height, CLASS_AMBIGUOUS);
        let stride = image.width as usize;
        if width > 0 {
            buffer
                .par_chunks_mut(width)
                .enumerate()
                .for_each(|(dy, cells)| {
                    let start = 3 * ((y0 + dy) * stride + x0);
                    let pixels = image.rgb.get(start..start + 3 * width).unwrap_or_default();
                    for (cell, p) in cells.iter_mut().zip(pixels.chunks_exact(3)) {
                        let (class, object_coloured) = classes[colour_bin([p[0], p[1], p[2]])];
                        *cell = class | if object_coloured { OBJECT_COLOURED } else { 0 };
                    }
                });
        }
        Self {
            cells: buffer,
            x0,
            y0,
            width,
        }
    }

    /// The cells of image row `y` (they start at image column `x0`); empty outside the
    /// map, which holds every pixel a crop maps to.
    fn row(&self, y: usize) -> &'a [u8] {
        y.checked_sub(self.y0)
            .map(|dy| dy * self.width)
            .and_then(|s| self.cells.get(s..s + self.width))
            .unwrap_or_default()
    }
}

/// An ambiguous pixel that is not object-coloured.
const CLASS_AMBIGUOUS: u8 = 2;

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed expectation is the failure

    use glam::{Quat, Vec3};

    use super::*;
    use crate::geometry::PinholeCamera;
    use crate::mesh::builtin;

    /// The triple of one hypothesis as the model's documentation defines it, one crop pixel
    /// at a time: each pixel's centre mapped to its image pixel, its colour binned there.
    fn per_pixel(model: &RgbEvidence, frame: &Frame, hypothesis: &Pose) -> Evidence {
        let camera = frame.camera;
        let image = frame.rgb.as_ref().unwrap();
        let classes = model.class_table(&ColourModel::of_image(image).unwrap());
        let Some((b, rendered)) = model.crops.render_one(&camera, hypothesis, 0).unwrap() else {
            return Evidence::new(0.0, 0.0, 1.0);
        };
        let (mut inside, mut doubt, mut ambiguous, mut outside) = (0u32, 0u32, 0u32, 0u32);
        for (k, &r) in rendered.iter().enumerate() {
            let Some((x, y)) = camera.pixel_of(model.crops.pixel_centre(&b, k)) else {
                if r > 0.0 {
                    inside += 1;
                    ambiguous += 1;
                }
                continue;
            };
            let i = 3 * (y as usize * image.width as usize + x as usize);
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
        let p = &model.params;
        let o = p.outside_weight * f64::from(outside);
        let n = f64::from(inside) + o;
        let c = (f64::from(doubt) + o) / n;
        let a = f64::from(ambiguous) / n;
        Evidence::new(
            unexplained_likelihood(c + p.ambiguity_weight * a, p.support_sigma),
            c,
            a,
        )
    }

    /// A 160 × 120 frame of stripes: the object's red, grey, and colours neither model
    /// knows.
    fn striped_frame() -> Frame {
        let camera = PinholeCamera {
            fx: 300.0,
            fy: 300.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
        };
        // Stripes of the object's red, of grey and of a colour neither model knows.
        let mut state = 7u32;
        let mut noise = move || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        };
        let rgb: Vec<u8> = (0..160 * 120)
            .flat_map(|k| match (k % 160 / 7 + k / 160 / 9) % 3 {
                0 => [200, 40, 30],
                1 => [100, 100, 110],
                _ => [noise(), noise(), noise()],
            })
            .collect();
        Frame {
            index: 0,
            time_s: 0.0,
            camera,
            depth: None,
            rgb: Some(RgbImage {
                width: 160,
                height: 120,
                rgb,
            }),
            labels: None,
            source: Default::default(),
            detections: Vec::new(),
            pose_estimates: Vec::new(),
            ground_truth: Vec::new(),
        }
    }

    fn model(crop_px: u32) -> RgbEvidence {
        RgbEvidence::new(
            &builtin::by_name("mug").unwrap(),
            ColourModel::from_material(&[[200, 40, 30]]).unwrap(),
            RgbEvidenceParams {
                crop_px,
                ..RgbEvidenceParams::default()
            },
        )
    }

    #[test]
    fn scoring_gives_the_triple_a_per_pixel_comparison_gives_on_and_off_the_image() {
        let frame = striped_frame();
        let model = model(37);
        // In the middle, across each edge and corner, and one off the image.
        let mut hypotheses = Vec::new();
        for (k, (x, y)) in [
            (0.0, 0.0),
            (0.19, 0.0),
            (-0.19, 0.0),
            (0.0, 0.14),
            (0.0, -0.14),
            (0.18, 0.13),
            (-0.2, -0.15),
            (0.9, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let rotation = Quat::from_rotation_x(0.7 * k as f32) * Quat::from_rotation_z(0.3);
            hypotheses.push(Pose::new(rotation, Vec3::new(x, y, 0.7)));
        }
        let mut scored = vec![Evidence::default(); hypotheses.len()];
        model.score(&frame, &hypotheses, &mut scored).unwrap();
        let mut partial = 0;
        for (h, got) in hypotheses.iter().zip(&scored) {
            assert_eq!(*got, per_pixel(&model, &frame, h), "{h:?}");
            partial += usize::from(got.doubt > 0.0 && got.ambiguity > 0.0);
        }
        assert!(
            partial >= 4,
            "too few hypotheses see both doubt and ambiguity"
        );
    }

    #[test]
    fn scoring_gives_the_per_pixel_triple_where_the_crops_reach_part_of_the_image() {
        let frame = striped_frame();
        let camera = frame.camera;
        let mut state = 99u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut offset_reach = 0;
        for crop_px in [1u32, 5, 37, 64] {
            let model = model(crop_px);
            // Clustered inside the image, at its bottom right only, and anywhere.
            for (x, y, spread) in [
                (0.04f32, 0.03f32, 0.02f32),
                (0.17, 0.12, 0.03),
                (0.0, 0.0, 0.4),
            ] {
                let hypotheses: Vec<Pose> = (0..30)
                    .map(|_| {
                        let rotation = Quat::from_euler(
                            glam::EulerRot::XYZ,
                            6.3 * uniform(),
                            6.3 * uniform(),
                            6.3 * uniform(),
                        );
                        let offset = Vec3::new(
                            x + (uniform() - 0.5) * spread,
                            y + (uniform() - 0.5) * spread,
                            0.7 + 0.3 * uniform(),
                        );
                        Pose::new(rotation, offset)
                    })
                    .collect();
                let reach = hypotheses
                    .iter()
                    .filter_map(|h| model.crops.crop_box(&camera, h))
                    .map(|b| PixelMap::bounds(&b, crop_px, 160, 120))
                    .reduce(|a, b| {
                        [
                            a[0].min(b[0]),
                            a[1].max(b[1]),
                            a[2].min(b[2]),
                            a[3].max(b[3]),
                        ]
                    })
                    .unwrap();
                offset_reach += usize::from(reach[0] > 0 && reach[2] > 0);
                let mut scored = vec![Evidence::default(); hypotheses.len()];
                model.score(&frame, &hypotheses, &mut scored).unwrap();
                for (h, got) in hypotheses.iter().zip(&scored) {
                    assert_eq!(*got, per_pixel(&model, &frame, h), "{h:?}, crop {crop_px}");
                }
            }
        }
        assert!(
            offset_reach >= 8,
            "the class map started at the image's corner too often"
        );
    }
}
