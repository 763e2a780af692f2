//! A PoseRBPF-style baseline (Deng et al.; METHODS.md): particles over translation, each
//! carrying a discrete posterior over a grid of rotations, scored against a codebook.
//!
//! Without an autoencoder, the codebook holds a rendered depth template per rotation bin:
//! the object at a canonical distance on the optical axis, depth relative to its centre.
//! Each particle cuts the observed depth around its projection, scaled by its distance,
//! measures its depths along its viewing ray (each point's depth in a frame turned so that
//! the ray is the optical axis, relative to the particle's range; the crop itself is still
//! sampled along the image's axes, so off the axis it is foreshortened by about the cosine
//! of the ray's angle), and compares it with every template: the score of bin `k` is
//! `(1 − mean clamp(|Δ| / τ, 0, 1)) × visible share` over the template's pixels, as in
//! PoseRBPF's depth term. Per frame: translations move by `N(0, pixel_sigma)` in the
//! image and `N(0, depth_sigma_m)` in depth, rotation posteriors are blurred over each
//! bin's nearest neighbours, multiplied by `exp(−(1 − s/s_max)² / 2σ²)`, and each
//! particle is weighted by its posterior's mass before systematic resampling. The
//! estimate is the weighted mean translation with the rotation bin of largest pooled
//! posterior. The grid is coarse by default (`viewpoints × in_plane` = 80 × 12 bins, ≈ 25°
//! apart, against the original's 191,808 bins of 5°).
//!
//! With an autoencoder ([`RbpfTracker::with_embedding`]; `--evidence embedding`) the
//! codebook is PoseRBPF's own: the code of every bin's view (the learned evidence's
//! rendered crop of the object at the bin's rotation on the optical axis), each of unit
//! length, and the score of bin `k` for a particle the cosine similarity of its observed
//! crop's code (the crop around its translation, sized by its distance, depth relative
//! to it) with bin `k`'s (−1 off the image); the likelihood then as above, `exp(−(1 − s/s_max)² / 2σ²)`,
//! which is PoseRBPF's normalisation of the cosine. The embedding sees no occlusion, so
//! each particle's visible share is 1 (0 off the image), and in RGB it replaces the colour
//! model.
//!
//! A bin is a rotation *relative to the viewing ray*: a template is rendered on the optical
//! axis, so an object seen off-axis with the template's appearance has the template's
//! rotation turned by the ray's angle (`Codebook::rotation_at`). The estimate, the
//! reported particles and the codebook candidates all use that one function.
//!
//! A particle drawn from the detection box (every particle on the first frame, and the
//! share PoseRBPF++ redraws each frame) gets, as a fresh PoseRBPF particle does, the
//! codebook match at its own translation as its rotation posterior (this frame's
//! likelihood, counted once), and as its weight the likelihood expected under that
//! posterior, `Σ l² / Σ l`: comparable with a surviving particle whose posterior has
//! settled, instead of the match averaged over every bin (which starved the redrawn
//! particles). PoseRBPF++'s
//! redrawn slots are chosen uniformly at random, without replacement, from the filter's
//! RNG: systematic resampling lists ancestors in ascending order, so overwriting slots
//! `0..k` would wipe the descendants of last frame's box draws first.
//!
//! The step reports each particle at its most probable bin, with the evidence triple
//! `(posterior mass, 0, 1 − visible share)`: PoseRBPF has no doubt. A particle's
//! [`Origin::Belief`] names its ancestor's index in the previous frame's reported set.

use std::time::Instant;

use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::candidate::{BoxCandidate, BoxCandidateParams, CandidateDistribution};
use super::report::{StepReport, StepTimings};
use super::resample::systematic;
use super::rules::{CandidateSource, Plan};
use super::weights::effective_sample_size;
use super::{FilterRng, Origin, Particle};
use crate::dataset::{DepthImage, Frame, RgbImage};
use crate::evidence::{ColourModel, Evidence};
use crate::geometry::{PinholeCamera, Pose, gaussian_rotation, rotation_grid, standard_normal};
use crate::learn::Embedding;
use crate::learn::codebook::ViewCodebook;
use crate::mesh::{TriangleMesh, simplify_to_budget};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};
use crate::session::Mode;

/// Parameters of [`RbpfTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RbpfParams {
    /// Number of translation particles (set from the config's top-level `particles`).
    #[serde(skip)]
    pub particles: usize,
    /// Viewing directions of the rotation grid (a Fibonacci sphere).
    pub viewpoints: usize,
    /// In-plane angles per viewing direction.
    pub in_plane: usize,
    /// Side of the templates and observation crops, pixels.
    pub crop_px: u32,
    /// Depth tolerance τ of the template comparison, metres.
    pub tolerance_m: f64,
    /// σ of the rotation likelihood on the normalised score.
    pub sigma: f64,
    /// Translation noise in the image, pixels per frame.
    pub pixel_sigma: f64,
    /// Translation noise in depth, metres per frame.
    pub depth_sigma_m: f64,
    /// Share of a bin's posterior moved to its neighbours each frame.
    pub blur: f64,
    /// Share of the particles redrawn from the detection box each frame (set by the
    /// tracker's name: 0 for `rbpf`, 0.5 for `rbpf++`).
    #[serde(skip)]
    pub reinvigorate: f64,
    /// Half-width of the initial spread around the box centre, pixels.
    pub init_pixel_spread: f64,
    /// Half-width of the initial spread around the box's median depth, metres.
    pub init_depth_spread_m: f64,
    /// Distance from the visible surface to the object's centre, metres.
    pub surface_to_center_m: f64,
}

impl Default for RbpfParams {
    fn default() -> Self {
        Self {
            particles: 50,
            viewpoints: 80,
            in_plane: 12,
            crop_px: 32,
            tolerance_m: 0.02,
            sigma: 0.05,
            pixel_sigma: 5.0,
            depth_sigma_m: 0.015,
            blur: 0.3,
            reinvigorate: 0.0,
            init_pixel_spread: 20.0,
            init_depth_spread_m: 0.1,
            surface_to_center_m: 0.02,
        }
    }
}

impl RbpfParams {
    /// Checks the parameters read from a config: every length, σ and spread a finite
    /// number ≥ 0 (NaN would reach every particle), `blur` in `[0, 1]`. On failure returns
    /// the key (`rbpf.…`) and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(self.tolerance_m.is_finite() && self.tolerance_m > 0.0) {
            return Err((
                "rbpf.tolerance_m".into(),
                format!("must be a finite number > 0, got {}", self.tolerance_m),
            ));
        }
        // The grid's neighbour search is quadratic in its bins, and a template is crop²
        // depths per bin: bounds that keep the codebook within a few hundred MB.
        for (key, v, range) in [
            ("viewpoints", self.viewpoints, 1..=20_000),
            ("in_plane", self.in_plane, 1..=360),
            ("crop_px", self.crop_px as usize, 8..=256),
        ] {
            if !range.contains(&v) {
                return Err((
                    format!("rbpf.{key}"),
                    format!("must be in {}..={}, got {v}", range.start(), range.end()),
                ));
            }
        }
        if self.viewpoints * self.in_plane > 50_000 {
            return Err((
                "rbpf.viewpoints".into(),
                format!(
                    "viewpoints × in_plane must be at most 50000 bins, got {}",
                    self.viewpoints * self.in_plane
                ),
            ));
        }
        for (key, v) in [
            ("sigma", self.sigma),
            ("pixel_sigma", self.pixel_sigma),
            ("depth_sigma_m", self.depth_sigma_m),
            ("init_pixel_spread", self.init_pixel_spread),
            ("init_depth_spread_m", self.init_depth_spread_m),
            ("surface_to_center_m", self.surface_to_center_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((
                    format!("rbpf.{key}"),
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.blur) {
            return Err((
                "rbpf.blur".into(),
                format!("must be in [0, 1], got {}", self.blur),
            ));
        }
        Ok(())
    }
}

/// What a frame is scored on.
enum Observation<'a> {
    Depth(&'a DepthImage),
    Colour {
        image: &'a RgbImage,
        object: ColourModel,
        background: ColourModel,
    },
    /// Scored by the embedding's codebook; the depth image of an RGB-D embedding.
    Codes(Option<&'a DepthImage>),
}

/// The depth range initial translations are drawn from without depth, metres.
const RGB_DEPTH_RANGE_M: (f32, f32) = (0.5, 1.5);

/// Number of nearest neighbours each bin's posterior is blurred over.
const NEIGHBOURS: usize = 6;
/// Distance of the templates from the camera, metres.
const CANONICAL_DEPTH_M: f32 = 0.7;

/// The rendered templates of every rotation bin.
struct Codebook {
    rotations: Vec<Quat>,
    /// `bins × side²` depths relative to the object's centre, metres; `NaN` off the object.
    relative_depth_m: Vec<f32>,
    /// Per bin: the crop pixels the object covers.
    pixels: Vec<Vec<u32>>,
    neighbours: Vec<[u32; NEIGHBOURS]>,
    /// Focal length of the template camera, pixels.
    focal: f32,
    side: u32,
}

impl Codebook {
    fn build(mesh: &TriangleMesh, params: &RbpfParams) -> Self {
        let mesh = simplify_to_budget(mesh, 3000);
        let center = mesh.bounds().map(|b| b.center()).unwrap_or(Vec3::ZERO);
        let radius = mesh
            .positions
            .iter()
            .map(|p| p.distance(center))
            .fold(1e-3f32, f32::max);
        let side = params.crop_px.max(8);
        // The bounding sphere spans 90 % of the crop.
        let focal = 0.45 * side as f32 * CANONICAL_DEPTH_M / radius;
        let camera = PinholeCamera {
            fx: focal,
            fy: focal,
            cx: 0.5 * side as f32 - 0.5,
            cy: 0.5 * side as f32 - 0.5,
            width: side,
            height: side,
        };
        let rotations = rotation_grid(params.viewpoints, params.in_plane);
        let poses: Vec<Pose> = rotations
            .iter()
            .map(|q| {
                let t = Vec3::new(0.0, 0.0, CANONICAL_DEPTH_M) - *q * center;
                Pose::new(*q, t)
            })
            .collect();
        let mut crops = DepthCrops::new();
        // The poses are finite and the camera valid: rendering cannot fail.
        let rendered = CpuRenderer::new()
            .render(&mesh, CropCameras::Shared(&camera), &poses, &mut crops)
            .is_ok();
        let n = (side * side) as usize;
        let mut relative_depth_m = vec![f32::NAN; rotations.len() * n];
        let mut pixels = vec![Vec::new(); rotations.len()];
        if rendered {
            for (k, px) in pixels.iter_mut().enumerate() {
                for (i, &d) in crops.crop(k).iter().enumerate() {
                    if d > 0.0 {
                        relative_depth_m[k * n + i] = d - CANONICAL_DEPTH_M;
                        px.push(i as u32);
                    }
                }
            }
        }
        let neighbours = rotations
            .iter()
            .map(|q| {
                let mut by_angle: Vec<(f32, u32)> = rotations
                    .iter()
                    .enumerate()
                    .map(|(k, r)| (q.angle_between(*r), k as u32))
                    .collect();
                by_angle.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let mut out = [0u32; NEIGHBOURS];
                for (o, (_, k)) in out.iter_mut().zip(by_angle.iter().skip(1)) {
                    *o = *k;
                }
                out
            })
            .collect();
        Self {
            rotations,
            relative_depth_m,
            pixels,
            neighbours,
            focal,
            side,
        }
    }

    fn bins(&self) -> usize {
        self.rotations.len()
    }

    /// The score and the visible share of every bin for the object centred at
    /// `translation_m`: the observed depth around its projection, scaled by its distance,
    /// against each template.
    fn scores(
        &self,
        camera: &PinholeCamera,
        depth: &DepthImage,
        translation_m: Vec3,
        tau: f32,
    ) -> (Vec<f32>, Vec<f32>) {
        let side = self.side as usize;
        // Depth relative to the centre along the viewing ray, as the template has it along
        // its optical axis: each observed point in the frame turned so that the ray is z.
        let range = translation_m.length();
        let to_ray = Quat::from_rotation_arc(translation_m.normalize_or(Vec3::Z), Vec3::Z);
        let observed = self.observe(camera, translation_m, |x, y| {
            depth.at(x, y).map(|d| {
                let point = camera.back_project(Vec2::new(x as f32, y as f32), d);
                (to_ray * point).z - range
            })
        });
        let mut score = vec![0f32; self.bins()];
        let mut visible = vec![0f32; self.bins()];
        for k in 0..self.bins() {
            let template = &self.relative_depth_m[k * side * side..(k + 1) * side * side];
            let (mut seen, mut error) = (0u32, 0f32);
            for &i in &self.pixels[k] {
                let o = observed[i as usize];
                let r = template[i as usize];
                // Missing, or something in front of the surface: not seen.
                if o.is_finite() && o > r - tau {
                    seen += 1;
                    error += ((o - r).abs() / tau).min(1.0);
                }
            }
            let total = self.pixels[k].len().max(1) as f32;
            if seen > 0 {
                let share = seen as f32 / total;
                score[k] = (1.0 - error / seen as f32) * share;
                visible[k] = share;
            }
        }
        (score, visible)
    }

    /// The observed crop around the projection of `translation_m`, scaled by its
    /// distance: `sample(x, y)` at each crop pixel's image pixel, `NaN` off the image.
    fn observe(
        &self,
        camera: &PinholeCamera,
        translation_m: Vec3,
        mut sample: impl FnMut(u32, u32) -> Option<f32>,
    ) -> Vec<f32> {
        let side = self.side as usize;
        let t = translation_m;
        let mut observed = vec![f32::NAN; side * side];
        if let Some(uv) = camera.project(t).filter(|_| t.z > 0.05) {
            // Image pixels per template pixel at this distance.
            let scale = camera.fx / self.focal * CANONICAL_DEPTH_M / t.z;
            let c = 0.5 * side as f32 - 0.5;
            for (i, o) in observed.iter_mut().enumerate() {
                let (col, row) = ((i % side) as f32, (i / side) as f32);
                let px = uv + Vec2::new((col - c) * scale, (row - c) * scale);
                if let Some(v) = camera.pixel_of(px).and_then(|(x, y)| sample(x, y)) {
                    *o = v;
                }
            }
        }
        observed
    }

    /// The colour score of every bin: the mean object-colour posterior inside the
    /// template's silhouette minus the mean outside it, in the crop; and the share of the
    /// silhouette on the image.
    fn colour_scores(
        &self,
        camera: &PinholeCamera,
        image: &RgbImage,
        object: &ColourModel,
        background: &ColourModel,
        translation_m: Vec3,
    ) -> (Vec<f32>, Vec<f32>) {
        let width = image.width as usize;
        let other = 8.0 / crate::evidence::COLOUR_BINS as f32;
        let q = self.observe(camera, translation_m, |x, y| {
            let i = 3 * (y as usize * width + x as usize);
            let c = [
                *image.rgb.get(i)?,
                *image.rgb.get(i + 1)?,
                *image.rgb.get(i + 2)?,
            ];
            let (o, b) = (object.probability(c), background.probability(c));
            Some(o / (o + b + other))
        });
        let (total_sum, total_n) = q
            .iter()
            .filter(|v| v.is_finite())
            .fold((0f32, 0u32), |(s, n), v| (s + v, n + 1));
        let mut score = vec![0f32; self.bins()];
        let mut visible = vec![0f32; self.bins()];
        for k in 0..self.bins() {
            let (mut inside, mut n_in) = (0f32, 0u32);
            for &i in &self.pixels[k] {
                let v = q[i as usize];
                if v.is_finite() {
                    inside += v;
                    n_in += 1;
                }
            }
            if n_in == 0 {
                continue;
            }
            let n_out = total_n - n_in;
            let mean_in = inside / n_in as f32;
            let mean_out = if n_out > 0 {
                (total_sum - inside) / n_out as f32
            } else {
                0.0
            };
            score[k] = (mean_in - mean_out).max(0.0);
            visible[k] = n_in as f32 / self.pixels[k].len().max(1) as f32;
        }
        (score, visible)
    }

    /// Bin `k`'s rotation for an object centred at `translation_m`: the template's
    /// rotation turned so that the template's optical axis points along the ray to it.
    /// The only way a bin becomes a camera-frame rotation.
    fn rotation_at(&self, k: usize, translation_m: Vec3) -> Quat {
        let ray = translation_m.normalize_or(Vec3::Z);
        Quat::from_rotation_arc(Vec3::Z, ray) * self.rotations[k]
    }
}

/// The detection-box candidate distribution with rotations from the codebook instead of
/// uniform: translations as [`BoxCandidate`] draws them, rotation bins drawn in
/// proportion to how well their templates match the observed depth at the box centre
/// (the likelihood of [`RbpfTracker`]), each perturbed within its bin. Without a depth
/// image or a detection it falls back to uniform rotations. Clones share one codebook.
///
/// Where the object's centre lies behind the visible surface depends on the view (behind
/// it for a convex side, in front of it when the camera looks into a concavity such as a
/// bowl's opening), so the templates are matched at five centres along the box centre's
/// ray, the median depth plus `surface_to_center_m` plus multiples of the
/// object's bounding radius, and the rotations are drawn from the depth whose best bin
/// scores highest (the earliest on ties).
#[derive(Clone)]
pub struct CodebookCandidate {
    codebook: Arc<Codebook>,
    translations: BoxCandidate,
    /// The centre depths searched, metres from the median depth plus
    /// `surface_to_center_m`.
    depth_offsets_m: Vec<f32>,
    sigma: f64,
    tolerance_m: f32,
    jitter_rad: f32,
}

impl std::fmt::Debug for CodebookCandidate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CodebookCandidate")
            .field("bins", &self.codebook.bins())
            .field("translations", &self.translations)
            .finish()
    }
}

impl CodebookCandidate {
    /// Candidates for `object` with `mesh`'s codebook (grid, tolerance and σ from
    /// `rbpf`), translations from `params`.
    pub fn new(
        object: impl Into<String>,
        mesh: &TriangleMesh,
        params: BoxCandidateParams,
        rbpf: &RbpfParams,
    ) -> Self {
        let codebook = Codebook::build(mesh, rbpf);
        let radius_m = mesh.bounds().map_or(0.0, |b| 0.5 * b.extent().length());
        let depth_offsets_m = DEPTH_SEARCH.iter().map(|f| f * radius_m).collect();
        // Half the typical spacing of the grid's viewing directions.
        let spacing = (4.0 * std::f32::consts::PI / rbpf.viewpoints.max(1) as f32).sqrt();
        Self {
            codebook: Arc::new(codebook),
            translations: BoxCandidate {
                object: object.into(),
                params,
            },
            sigma: rbpf.sigma,
            tolerance_m: rbpf.tolerance_m as f32,
            jitter_rad: 0.5 * spacing,
            depth_offsets_m,
        }
    }
}

/// The centre depths [`CodebookCandidate`] matches its templates at, in bounding radii
/// from the median depth plus `surface_to_center_m`: the default guess first.
const DEPTH_SEARCH: [f32; 5] = [0.0, -0.3, -0.6, 0.3, 0.6];

impl CandidateDistribution for CodebookCandidate {
    fn sample(&self, frame: &Frame, n: usize, rng: &mut FilterRng, out: &mut Vec<Particle>) {
        // Nothing to draw: skip the template match (every frame a rule asks for no
        // candidates).
        if n == 0 {
            return;
        }
        let first = out.len();
        self.translations.sample(frame, n, rng, out);
        let (Some(depth), Some(detection)) = (
            frame.depth.as_ref(),
            frame.detection(&self.translations.object),
        ) else {
            return;
        };
        let Some(median) = depth.median_in_box(&detection.bbox) else {
            return;
        };
        let guess = median + self.translations.params.surface_to_center_m as f32;
        let mut best: Option<(Vec<f32>, f32)> = None;
        for offset in &self.depth_offsets_m {
            let centre = frame
                .camera
                .back_project(detection.bbox.center(), (guess + offset).max(0.05));
            let (score, _) = self
                .codebook
                .scores(&frame.camera, depth, centre, self.tolerance_m);
            let s_max = score.iter().copied().fold(0f32, f32::max);
            if best.as_ref().is_none_or(|(_, b)| s_max > *b) {
                best = Some((score, s_max));
            }
        }
        let Some((score, s_max)) = best.filter(|(_, s_max)| *s_max > 0.0) else {
            return;
        };
        let sigma = self.sigma.max(1e-6);
        let mut cumulative = Vec::with_capacity(score.len());
        let mut total = 0.0;
        for &s in &score {
            let x = 1.0 - f64::from(s / s_max);
            total += (-(x * x) / (2.0 * sigma * sigma)).exp();
            cumulative.push(total);
        }
        for p in &mut out[first..] {
            let u = rng.random::<f64>() * total;
            let k = cumulative.partition_point(|&c| c <= u).min(score.len() - 1);
            let t = p.camera_from_object.translation;
            p.camera_from_object.rotation = (self.codebook.rotation_at(k, t)
                * gaussian_rotation(self.jitter_rad, rng))
            .normalize();
        }
    }
}

/// One translation particle and its rotation posterior.
#[derive(Debug, Clone)]
struct RbParticle {
    translation_m: Vec3,
    posterior: Vec<f64>,
}

/// The state of an [`RbpfTracker`] after a frame: its RNG and its translation particles
/// with their rotation posteriors. Restoring it and stepping on gives, bit for bit, what
/// the tracker gave after the frame it was taken at.
#[derive(Debug, Clone)]
pub struct RbpfCheckpoint {
    rng: FilterRng,
    particles: Vec<RbParticle>,
    ancestors: Vec<u32>,
}

/// The PoseRBPF-style tracker ([`RbpfParams`]).
pub struct RbpfTracker {
    name: String,
    object: String,
    params: RbpfParams,
    codebook: Codebook,
    seed: u64,
    rng: FilterRng,
    particles: Vec<RbParticle>,
    /// Per particle: its ancestor's index in the set the last step reported.
    ancestors: Vec<u32>,
    /// The set being resampled into, swapped with `particles` (its posteriors reused).
    next: Vec<RbParticle>,
    /// One posterior's copy while it is blurred.
    scratch: Vec<f64>,
    /// The object's colours, for RGB-only frames.
    colours: Option<ColourModel>,
    /// The embedding's codebook, which replaces the templates' depth and colour scores.
    code_table: Option<Arc<ViewCodebook>>,
}

impl std::fmt::Debug for RbpfTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RbpfTracker")
            .field("name", &self.name)
            .field("params", &self.params)
            .field("bins", &self.codebook.bins())
            .finish()
    }
}

/// Why the baseline cannot run on a frame.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RbpfError {
    /// The frame has no depth image (the codebook compares depth).
    #[error(
        "frame {frame}: the PoseRBPF baseline needs a depth image, or a colour image and the object's colours (RbpfTracker::with_colours) for RGB mode"
    )]
    NoDepth {
        /// Frame index.
        frame: usize,
    },
    /// The embedding's codebook could not be built, or its code of a frame's crop failed.
    #[error("{}the PoseRBPF baseline's embedding: {message}", frame.map(|f| format!("frame {f}: ")).unwrap_or_default())]
    Embedding {
        /// Frame index, `None` while the codebook is built.
        frame: Option<usize>,
        /// What went wrong.
        message: String,
    },
    /// The first frame has no detection box to start from.
    #[error("frame {frame}: no detection box of `{object}` to initialise the PoseRBPF baseline")]
    NoDetection {
        /// Frame index.
        frame: usize,
        /// The object.
        object: String,
    },
}

impl RbpfTracker {
    /// A tracker of `object` with `mesh`'s templates, seeded by `seed`.
    pub fn new(
        name: impl Into<String>,
        object: impl Into<String>,
        mesh: &TriangleMesh,
        params: RbpfParams,
        seed: u64,
    ) -> Self {
        let codebook = Codebook::build(mesh, &params);
        Self {
            name: name.into(),
            object: object.into(),
            params,
            codebook,
            seed,
            rng: FilterRng::seed_from_u64(seed),
            particles: Vec::new(),
            ancestors: Vec::new(),
            next: Vec::new(),
            scratch: Vec::new(),
            colours: None,
            code_table: None,
        }
    }

    /// Scores frames without depth by colour: the object-colour posterior of the image
    /// (as [`RgbEvidence`](crate::evidence::RgbEvidence) has it, against the frame's own
    /// colours) inside each template's silhouette against outside it.
    pub fn with_colours(mut self, colours: ColourModel) -> Self {
        self.colours = Some(colours);
        self
    }

    /// Scores every frame with the augmented autoencoder `embedding`, as PoseRBPF does: a
    /// codebook of the codes of every bin's template, rendered once here, and a particle's
    /// likelihood of a bin from the cosine similarity of its observed crop's code with the
    /// bin's (normalised by the frame's best, with `sigma`). The embedding's modality
    /// decides what the frames need: colour, and depth for an RGB-D embedding (which
    /// also gives the first particles their depth); the colour model is then unused.
    pub fn with_embedding(
        self,
        mesh: &TriangleMesh,
        embedding: Arc<Embedding>,
    ) -> Result<Self, RbpfError> {
        let table = ViewCodebook::build(mesh, self.codebook.rotations.clone(), embedding).map_err(
            |message| RbpfError::Embedding {
                frame: None,
                message,
            },
        )?;
        self.with_view_codebook(Arc::new(table))
    }

    /// [`with_embedding`](Self::with_embedding) with the embedding's codebook already
    /// built (of this tracker's mesh), shared with whoever else reads it; an error if
    /// its rotations are not this tracker's grid.
    pub(crate) fn with_view_codebook(
        mut self,
        table: Arc<ViewCodebook>,
    ) -> Result<Self, RbpfError> {
        if table.rotations() != self.grid_rotations() {
            return Err(RbpfError::Embedding {
                frame: None,
                message: format!(
                    "its codebook's {} rotations are not the tracker's grid of {} rotations",
                    table.bins(),
                    self.grid_rotations().len()
                ),
            });
        }
        self.code_table = Some(table);
        Ok(self)
    }

    /// The rotations of the tracker's grid, one per bin.
    pub(crate) fn grid_rotations(&self) -> &[Quat] {
        &self.codebook.rotations
    }

    /// The tracker's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of rotation bins.
    pub fn bins(&self) -> usize {
        self.codebook.bins()
    }

    /// Forgets the belief and re-seeds.
    pub fn reset(&mut self) {
        self.rng = FilterRng::seed_from_u64(self.seed);
        self.particles.clear();
        self.ancestors.clear();
    }

    /// The state after the last step (see [`RbpfCheckpoint`]).
    pub fn checkpoint(&self) -> RbpfCheckpoint {
        RbpfCheckpoint {
            rng: self.rng.clone(),
            particles: self.particles.clone(),
            ancestors: self.ancestors.clone(),
        }
    }

    /// Puts the tracker back in the state of `checkpoint`.
    pub fn restore(&mut self, checkpoint: &RbpfCheckpoint) {
        self.rng = checkpoint.rng.clone();
        self.particles.clone_from(&checkpoint.particles);
        self.ancestors.clone_from(&checkpoint.ancestors);
    }

    /// A particle drawn around the detection box; its rotation posterior is set from the
    /// codebook match when the frame is scored.
    fn draw_from_box(
        &mut self,
        frame: &Frame,
        depth_m: Option<f32>,
        center_px: Vec2,
    ) -> RbParticle {
        let p = &self.params;
        let u = center_px.x + self.rng.random_range(-1.0..=1.0) * p.init_pixel_spread as f32;
        let v = center_px.y + self.rng.random_range(-1.0..=1.0) * p.init_pixel_spread as f32;
        let z = match depth_m {
            Some(d) => {
                d + p.surface_to_center_m as f32
                    + self.rng.random_range(-1.0..=1.0) * p.init_depth_spread_m as f32
            }
            // RGB: uniform over the range, as the box candidates draw it.
            None => self
                .rng
                .random_range(RGB_DEPTH_RANGE_M.0..=RGB_DEPTH_RANGE_M.1),
        };
        let bins = self.codebook.bins();
        RbParticle {
            translation_m: frame.camera.back_project(Vec2::new(u, v), z.max(0.05)),
            posterior: vec![1.0 / bins as f64; bins],
        }
    }

    /// One frame: move, score against the codebook, weigh, resample.
    pub fn step(
        &mut self,
        frame: &Frame,
    ) -> Result<StepReport, Box<dyn std::error::Error + Send + Sync>> {
        let start = Instant::now();
        let observation = match (&frame.depth, &frame.rgb, self.colours.clone()) {
            _ if self.code_table.is_some() => Observation::Codes(
                match self.code_table.as_ref().map(|t| t.model().weights().mode) {
                    Some(Mode::Rgbd) => frame.depth.as_ref(),
                    _ => None,
                },
            ),
            (_, Some(image), Some(colours)) => {
                let background = ColourModel::of_image(image)
                    .ok_or(RbpfError::NoDepth { frame: frame.index })?;
                Observation::Colour {
                    image,
                    object: colours,
                    background,
                }
            }
            (Some(depth), _, _) => Observation::Depth(depth),
            _ => return Err(RbpfError::NoDepth { frame: frame.index }.into()),
        };
        let camera = frame.camera;
        let n = self.params.particles.max(1);
        let detection = frame.detection(&self.object).map(|d| {
            let depth = match &observation {
                Observation::Depth(depth) | Observation::Codes(Some(depth)) => {
                    Some(depth.median_in_box(&d.bbox).unwrap_or(1.0))
                }
                Observation::Colour { .. } | Observation::Codes(None) => None,
            };
            (depth, d.bbox.center())
        });
        let mut origins = vec![Origin::Belief { ancestor: 0 }; n];
        // Particles drawn from the box this frame: their posterior starts from the match.
        let mut fresh = vec![false; n];
        let mut from_candidates = 0;
        if self.particles.is_empty() {
            let (d, c) = detection.ok_or_else(|| RbpfError::NoDetection {
                frame: frame.index,
                object: self.object.clone(),
            })?;
            self.particles = (0..n).map(|_| self.draw_from_box(frame, d, c)).collect();
            origins.fill(Origin::Candidate);
            fresh.fill(true);
            from_candidates = n;
        } else {
            // Motion: translation noise, and a blur of each rotation posterior.
            let (ps, zs) = (
                self.params.pixel_sigma as f32,
                self.params.depth_sigma_m as f32,
            );
            let blur = self.params.blur.clamp(0.0, 1.0);
            let neighbours = &self.codebook.neighbours;
            for (i, p) in self.particles.iter_mut().enumerate() {
                let t = p.translation_m;
                let uv = camera.project(t).unwrap_or(Vec2::new(camera.cx, camera.cy));
                let du = standard_normal(&mut self.rng) * ps;
                let dv = standard_normal(&mut self.rng) * ps;
                let dz = standard_normal(&mut self.rng) * zs;
                p.translation_m = camera.back_project(uv + Vec2::new(du, dv), (t.z + dz).max(0.05));
                self.scratch.clone_from(&p.posterior);
                let old = &self.scratch;
                for (k, post) in p.posterior.iter_mut().enumerate() {
                    let spread: f64 = neighbours[k].iter().map(|&j| old[j as usize]).sum::<f64>()
                        / NEIGHBOURS as f64;
                    *post = (1.0 - blur) * old[k] + blur * spread;
                }
                origins[i] = Origin::Belief {
                    ancestor: self.ancestors.get(i).copied().unwrap_or(i as u32),
                };
            }
            // PoseRBPF++: a share redrawn from the detection box, into slots chosen
            // uniformly at random.
            let redraw = ((self.params.reinvigorate.clamp(0.0, 1.0)) * n as f64).round() as usize;
            if let Some((d, c)) = detection {
                for i in random_slots(n, redraw.min(n), &mut self.rng) {
                    self.particles[i] = self.draw_from_box(frame, d, c);
                    origins[i] = Origin::Candidate;
                    fresh[i] = true;
                }
                from_candidates = redraw.min(n);
            }
        }
        let rule_done = start.elapsed();

        // Score every particle against every bin.
        let cb = &self.codebook;
        let tau = self.params.tolerance_m as f32;
        let scores: Vec<(Vec<f32>, Vec<f32>)> = match (&observation, &self.code_table) {
            (Observation::Codes(_), Some(table)) => {
                let translations: Vec<Vec3> =
                    self.particles.iter().map(|p| p.translation_m).collect();
                let bins = table.bins();
                table
                    .cosines_around(frame, &translations)
                    .map_err(|message| RbpfError::Embedding {
                        frame: Some(frame.index),
                        message,
                    })?
                    .into_iter()
                    .map(|cos| match cos {
                        // The embedding sees no occlusion: the whole view is seen.
                        Some(cos) => (cos, vec![1.0; bins]),
                        // Nothing seen: the least alike codes, as the evidence has it.
                        None => (vec![-1.0; bins], vec![0.0; bins]),
                    })
                    .collect()
            }
            _ => self
                .particles
                .par_iter()
                .map(|p| match &observation {
                    Observation::Depth(depth) => cb.scores(&camera, depth, p.translation_m, tau),
                    Observation::Colour {
                        image,
                        object,
                        background,
                    } => cb.colour_scores(&camera, image, object, background, p.translation_m),
                    // Built only with a code table, scored above.
                    Observation::Codes(_) => (vec![0.0; cb.bins()], vec![0.0; cb.bins()]),
                })
                .collect(),
        };
        let score_done = start.elapsed();
        let s_max = scores
            .iter()
            .flat_map(|(s, _)| s.iter().copied())
            .fold(0f32, f32::max)
            .max(1e-6);
        let sigma = self.params.sigma.max(1e-6);
        let mut masses = Vec::with_capacity(n);
        let mut evidence = Vec::with_capacity(n);
        let mut likelihood = Vec::with_capacity(cb.bins());
        for ((p, (score, visible)), &fresh) in self.particles.iter_mut().zip(&scores).zip(&fresh) {
            likelihood.clear();
            likelihood.extend(score.iter().map(|&s| {
                let x = 1.0 - f64::from(s / s_max);
                (-(x * x) / (2.0 * sigma * sigma)).exp()
            }));
            let mut mass = 0.0;
            if fresh {
                // A fresh particle's posterior is this frame's codebook match at its
                // translation, counted once; its weight is the likelihood expected under
                // that posterior, Σ l² / Σ l, as a settled particle's would be.
                let sum: f64 = likelihood.iter().sum();
                let bins = likelihood.len() as f64;
                for (post, &l) in p.posterior.iter_mut().zip(&likelihood) {
                    *post = if sum > 0.0 { l / sum } else { 1.0 / bins };
                    mass += *post * l;
                }
                // The posterior is normalised below by `mass`: give it the match's scale.
                p.posterior.iter_mut().for_each(|q| *q *= mass);
            } else {
                for (post, &l) in p.posterior.iter_mut().zip(&likelihood) {
                    *post *= l;
                    mass += *post;
                }
            }
            if mass > 0.0 {
                p.posterior.iter_mut().for_each(|q| *q /= mass);
            } else {
                let bins = p.posterior.len() as f64;
                p.posterior.iter_mut().for_each(|q| *q = 1.0 / bins);
            }
            let best = argmax(&p.posterior);
            masses.push(mass);
            evidence.push(Evidence::new(mass, 0.0, 1.0 - f64::from(visible[best])));
        }
        let total: f64 = masses.iter().sum();
        let weights: Vec<f64> = if total > 0.0 {
            masses.iter().map(|m| m / total).collect()
        } else {
            vec![1.0 / n as f64; n]
        };
        let ess = effective_sample_size(&weights);
        // The estimate: weighted mean translation, the bin with the largest pooled posterior.
        let translation = self
            .particles
            .iter()
            .zip(&weights)
            .fold(Vec3::ZERO, |acc, (p, &w)| acc + p.translation_m * w as f32);
        let mut pooled = vec![0f64; cb.bins()];
        for (p, &w) in self.particles.iter().zip(&weights) {
            for (a, q) in pooled.iter_mut().zip(&p.posterior) {
                *a += w * q;
            }
        }
        let rotation = self.codebook.rotation_at(argmax(&pooled), translation);
        let estimate = Pose::new(rotation, translation);
        // Each particle as its translation with its best bin's rotation, and that bin's
        // share of its rotation posterior.
        let (reported, rotation_mass): (Vec<Particle>, Vec<f64>) = self
            .particles
            .iter()
            .map(|p| {
                let best = argmax(&p.posterior);
                (
                    Particle::at_rest(Pose::new(
                        self.codebook.rotation_at(best, p.translation_m),
                        p.translation_m,
                    )),
                    p.posterior[best],
                )
            })
            .unzip();
        let best_index = argmax(&weights);
        // Resample (systematic), carrying each particle's posterior.
        let mut picks = Vec::with_capacity(n);
        systematic(&weights, n, &mut self.rng, &mut picks);
        self.ancestors.clear();
        self.ancestors.extend(picks.iter().map(|&i| i as u32));
        self.next.truncate(n);
        for (j, &i) in picks.iter().enumerate() {
            let from = &self.particles[i];
            match self.next.get_mut(j) {
                // `clone_from` reuses the slot's posterior buffer.
                Some(slot) => {
                    slot.translation_m = from.translation_m;
                    slot.posterior.clone_from(&from.posterior);
                }
                None => self.next.push(from.clone()),
            }
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        let total_us = start.elapsed().as_secs_f64() * 1e6;
        Ok(StepReport {
            tracker: self.name.clone(),
            frame: frame.index,
            time_s: frame.time_s,
            particles: Arc::new(reported),
            rotation_mass,
            origins: Arc::new(origins),
            evidence: Arc::new(evidence),
            weights: Arc::new(weights),
            plan: Plan {
                rate: from_candidates as f64 / n as f64,
                source: CandidateSource::DetectionBox,
                temperature: 1.0,
                diagnostics: vec![("max_score", f64::from(s_max))],
            },
            from_candidates,
            from_belief: n - from_candidates,
            ess,
            log_mean_weight: (total > 0.0).then(|| (total / n as f64).ln()),
            estimate,
            best_index,
            timings: StepTimings {
                rule_us: rule_done.as_secs_f64() * 1e6,
                score_us: (score_done - rule_done).as_secs_f64() * 1e6,
                total_us,
                ..StepTimings::default()
            },
        })
    }
}

/// `k` distinct slots of `0..n`, uniformly at random (a partial Fisher–Yates shuffle), in
/// the order drawn.
fn random_slots(n: usize, k: usize, rng: &mut FilterRng) -> Vec<usize> {
    let mut slots: Vec<usize> = (0..n).collect();
    for j in 0..k.min(n) {
        let pick = rng.random_range(j..n);
        slots.swap(j, pick);
    }
    slots.truncate(k.min(n));
    slots
}

fn argmax(values: &[f64]) -> usize {
    values
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;
    use crate::dataset::Sequence;
    use crate::dataset::synth::{SynthScenario, SynthSequence, Trajectory};

    /// The depth image of the banana alone at `camera_from_object`, seen by a wide
    /// camera (f = 400 px at 640×480).
    fn banana_depth(camera_from_object: Pose) -> (PinholeCamera, DepthImage, TriangleMesh) {
        let (frame, mesh) = banana_frame(camera_from_object);
        (frame.camera, frame.depth.unwrap(), mesh)
    }

    /// The frame of the banana alone at `camera_from_object`, seen by the same camera.
    fn banana_frame(camera_from_object: Pose) -> (Frame, TriangleMesh) {
        let mut scenario = SynthScenario::named("banana-flip").unwrap();
        scenario.camera = PinholeCamera {
            fx: 400.0,
            fy: 400.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
        };
        scenario.occluders.clear();
        scenario.objects[0].trajectory = Trajectory::fixed(camera_from_object);
        let sequence = SynthSequence::new(scenario).unwrap();
        let mesh = sequence.mesh("banana").unwrap().clone();
        (sequence.frame(0).unwrap(), mesh)
    }

    #[test]
    fn the_embedding_codebook_scores_a_bin_by_the_cosine_of_its_view_with_the_crop() {
        let embedding = Arc::new(crate::learn::shipped_embedding(Mode::Rgbd).unwrap());
        let params = RbpfParams {
            viewpoints: 20,
            in_plane: 6,
            ..RbpfParams::default()
        };
        let mesh = banana_frame(Pose::IDENTITY).1;
        let codebook = Codebook::build(&mesh, &params);
        let table =
            ViewCodebook::build(&mesh, codebook.rotations.clone(), embedding.clone()).unwrap();
        let side = embedding.architecture().side_px;
        let inputs = crate::learn::input::CropInputs::new(&mesh, side, Mode::Rgbd);
        let (center, _) = mesh.bounding_sphere();
        let mut ranks = Vec::new();
        for (k, t) in [
            (5, Vec3::new(0.0, 0.0, 0.6)),
            (37, Vec3::new(0.05, -0.03, 0.7)),
            (64, Vec3::new(-0.1, 0.04, 0.65)),
            (101, Vec3::new(0.0, 0.08, 0.55)),
            // About 32° off the axis: the bin is the view turned onto the ray.
            (77, Vec3::new(200.5 / 400.0, 150.5 / 400.0, 1.0) * 0.6),
            (15, Vec3::new(-220.0 / 400.0, 160.0 / 400.0, 1.0) * 0.65),
        ] {
            let truth = codebook.rotation_at(k, t);
            let pose = Pose::new(truth, t - truth * center);
            let frame = banana_frame(pose).0;
            let score = table
                .cosines_around(&frame, &[t])
                .unwrap()
                .remove(0)
                .unwrap();
            assert_eq!(score.len(), codebook.bins());
            // The view's bin is the bin of the object seen along the ray.
            assert_eq!(table.bin_of(truth, t), k);
            // The same crop as the learned evidence cuts for the hypothesis at the truth.
            let batch = inputs.build(&frame, &[pose]).unwrap();
            let observed = embedding.codes(&batch.observed).unwrap();
            let template = inputs.templates(&[codebook.rotations[k]]).unwrap();
            let bin = embedding.codes(&template).unwrap();
            let cos = crate::learn::cosine(&observed, &bin);
            assert!(
                (score[k] - cos).abs() < 1e-4,
                "bin {k}: {} against {cos}",
                score[k]
            );
            // The bin's template is the view the hypothesis' own crop renders: the same
            // silhouette, up to the ray's perspective (off the axis the image stretches
            // the object along the ray's direction by about 1 / cos, 1.2 at 33°, so for a
            // thin banana a third of its pixels may differ).
            let off_axis = t.angle_between(Vec3::Z) > 0.3;
            let share = if off_axis { 2 } else { 10 };
            let plane = (side * side) as usize;
            let differ = (0..plane)
                .filter(|&i| (template[i] > 0.0) != (batch.rendered[i] > 0.0))
                .count();
            let on = (0..plane).filter(|&i| template[i] > 0.0).count();
            assert!(
                on > plane / 20 && differ * share < on,
                "bin {k}: {differ} of {on} pixels differ"
            );
            // And the same depths relative to the centre, where both show the object.
            let depth = 3 * plane;
            let both: Vec<f32> = (0..plane)
                .filter(|&i| template[i] > 0.0 && batch.rendered[i] > 0.0)
                .map(|i| (template[depth + i] - batch.rendered[depth + i]).abs())
                .collect();
            let mean = both.iter().sum::<f32>() / both.len().max(1) as f32;
            // (Off the axis depth is along the optical axis, not the ray, in both crops'
            // inputs, the observed ones too.)
            let tolerance = if off_axis { 0.15 } else { 0.05 };
            assert!(
                mean < tolerance,
                "bin {k}: relative depths differ by {mean} on average"
            );
            let own = embedding.codes(&batch.rendered).unwrap();
            assert!(crate::learn::cosine(&own, &bin) > 0.9, "bin {k}");
            ranks.push(score.iter().filter(|&&s| s > score[k]).count());
        }
        println!(
            "ranks of the true bins among {}: {ranks:?}",
            codebook.bins()
        );
        // Of 120 bins ≈ 50° apart, the true one is among the best few.
        assert!(ranks.iter().all(|&r| r < 12), "{ranks:?}");
    }

    #[test]
    fn an_embedding_that_gives_nan_is_refused_when_its_codebook_is_built() {
        let mut weights = crate::learn::shipped_embedding(Mode::Rgbd)
            .unwrap()
            .weights()
            .clone();
        let bias = weights
            .tensors
            .iter_mut()
            .find(|t| t.name == "code.bias")
            .unwrap();
        bias.values[0] = f32::NAN;
        let embedding = Arc::new(Embedding::new(weights).unwrap());
        let mesh = banana_frame(Pose::IDENTITY).1;
        let params = RbpfParams {
            viewpoints: 4,
            in_plane: 2,
            ..RbpfParams::default()
        };
        let err = RbpfTracker::new("rbpf", "banana", &mesh, params, 0)
            .with_embedding(&mesh, embedding)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("embedding") && err.contains("not finite"),
            "{err}"
        );
    }

    #[test]
    fn an_embedding_error_names_its_frame_once() {
        // The RGB-D embedding on a frame without a depth image: the error names the
        // frame once, not once more from the crop builder's own error.
        let embedding = Arc::new(crate::learn::shipped_embedding(Mode::Rgbd).unwrap());
        let (mut frame, mesh) = banana_frame(Pose::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 0.6)));
        let params = RbpfParams {
            particles: 8,
            viewpoints: 4,
            in_plane: 2,
            ..RbpfParams::default()
        };
        let mut tracker = RbpfTracker::new("rbpf", "banana", &mesh, params, 0)
            .with_embedding(&mesh, embedding)
            .unwrap();
        tracker.step(&frame).unwrap();
        frame.index = 1;
        frame.depth = None;
        let err = tracker.step(&frame).unwrap_err().to_string();
        assert!(err.contains("depth image"), "{err}");
        assert_eq!(err.matches("frame 1").count(), 1, "{err}");
    }

    #[test]
    fn a_bin_seen_off_the_axis_scores_best_at_its_own_bin() {
        // The object at a bin's rotation turned onto the viewing ray, on the axis and 32°
        // off it: the observed crop, measured along the ray, matches that bin's template.
        let mesh = banana_depth(Pose::IDENTITY).2;
        let params = RbpfParams::default();
        let codebook = Codebook::build(&mesh, &params);
        let ray = Vec3::new(200.5 / 400.0, 150.5 / 400.0, 1.0).normalize_or_zero();
        for k in [7, 100, 333, 500, 777] {
            for t in [Vec3::new(0.0, 0.0, 0.6), ray * 0.6] {
                let truth = codebook.rotation_at(k, t);
                // The centre of the mesh's bounds at `t`, as the templates have it.
                let center = mesh.bounds().unwrap().center();
                let pose = Pose::new(truth, t - truth * center);
                let (camera, depth, _) = banana_depth(pose);
                let (score, _) = codebook.scores(&camera, &depth, t, params.tolerance_m as f32);
                let best = argmax(&score.iter().map(|&s| f64::from(s)).collect::<Vec<_>>());
                let off = codebook.rotation_at(best, t).angle_between(truth);
                assert!(
                    off < 0.05,
                    "bin {k} at {t}: bin {best} scores best ({} against {}), {:.1}° away",
                    score[best],
                    score[k],
                    off.to_degrees()
                );
            }
        }
    }
}
