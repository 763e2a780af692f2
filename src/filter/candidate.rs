//! Candidate distributions `φ_cand`: where reinvigorated particles are drawn from.
//!
//! - [`BoxCandidate`] (ch. 3.5): a uniform orientation and a translation through a pixel
//!   drawn uniformly inside the object's 2D detection box, at a depth drawn uniformly in a
//!   range (RGB) or around the measured depth inside the box (RGB-D).
//! - [`EstimateCandidate`] (MCL+E2E): a Gaussian in the tangent space around the frame's
//!   per-frame 6D pose estimate.
//! - [`GaussianCandidate`]: a Gaussian around a fixed pose, used to start a filter from a
//!   given guess.

use glam::Vec2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{FilterRng, Particle};
use crate::dataset::Frame;
use crate::geometry::{Pose, standard_normal, uniform_rotation};

/// Draws candidate particles for a frame.
pub trait CandidateDistribution: Send + Sync {
    /// Appends `n` particles drawn for `frame` to `out`.
    fn sample(&self, frame: &Frame, n: usize, rng: &mut FilterRng, out: &mut Vec<Particle>);
}

/// How [`BoxCandidate`] draws the depth of a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthSource {
    /// Uniform in `[min_depth_m, max_depth_m]` (RGB mode).
    Uniform,
    /// Around the median measured depth inside the box (RGB-D mode).
    #[default]
    Measured,
}

/// Parameters of [`BoxCandidate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxCandidateParams {
    /// Where candidate depths come from.
    pub depth_source: DepthSource,
    /// Lower end of the uniform depth range, metres.
    pub min_depth_m: f64,
    /// Upper end of the uniform depth range, metres.
    pub max_depth_m: f64,
    /// σ of the Gaussian around the measured depth, metres.
    pub depth_sigma_m: f64,
    /// How far behind the visible surface the object's origin lies, metres (added to the
    /// measured median depth).
    pub surface_to_center_m: f64,
    /// Share of the box, around its centre, that candidate pixels are drawn from.
    pub box_scale: f64,
    /// Where candidate rotations come from: `uniform` over SO(3) (ch. 3.5, the default),
    /// or `codebook`: in proportion to how well rendered templates of the object match the
    /// observed depth at the box ([`CodebookCandidate`](super::CodebookCandidate)). The
    /// codebook needs the object's mesh and a depth image: `beliefscope run` and `eval`
    /// use it on RGB-D image sequences and uniform rotations elsewhere (analytic
    /// sequences, RGB mode). A tracker named `RULE+codebook` sets it.
    pub rotations: RotationSource,
}

/// Where [`BoxCandidateParams::rotations`] come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RotationSource {
    /// Uniform over SO(3), as ch. 3.5 draws them.
    #[default]
    Uniform,
    /// From the object's template codebook, matched against the observed depth.
    Codebook,
}

impl Default for BoxCandidateParams {
    fn default() -> Self {
        Self {
            depth_source: DepthSource::Measured,
            min_depth_m: 0.5,
            max_depth_m: 1.5,
            depth_sigma_m: 0.03,
            surface_to_center_m: 0.02,
            box_scale: 0.5,
            rotations: RotationSource::Uniform,
        }
    }
}

/// Uniform orientation × translation through the detection box (ch. 3.5).
///
/// Fallbacks, so that a missed detection or a hole in the depth never stops a run: with no
/// detection of the object in the frame, the whole image is the box; with no valid depth
/// inside the box (or no depth image), the depth is uniform in the range.
#[derive(Debug, Clone)]
pub struct BoxCandidate {
    /// Which object's detections to use.
    pub object: String,
    /// The parameters.
    pub params: BoxCandidateParams,
}

impl CandidateDistribution for BoxCandidate {
    fn sample(&self, frame: &Frame, n: usize, rng: &mut FilterRng, out: &mut Vec<Particle>) {
        // Nothing to draw: skip the box's median depth (a selection over its pixels,
        // every frame a rule asks for no candidates).
        if n == 0 {
            return;
        }
        let p = &self.params;
        let bbox = frame
            .detection(&self.object)
            .map(|d| d.bbox)
            .unwrap_or_else(|| frame.camera.full_box());
        let measured = match p.depth_source {
            DepthSource::Measured => frame
                .depth
                .as_ref()
                .and_then(|d| d.median_in_box(&bbox))
                .map(|d| d + p.surface_to_center_m as f32),
            DepthSource::Uniform => None,
        };
        let (lo, hi) = (
            p.min_depth_m.min(p.max_depth_m) as f32,
            p.min_depth_m.max(p.max_depth_m) as f32,
        );
        let depth_sigma_m = p.depth_sigma_m as f32;
        let center = bbox.center();
        let half = Vec2::new(bbox.width(), bbox.height()) * (0.5 * p.box_scale as f32);
        out.reserve(n);
        for _ in 0..n {
            let pixel = center
                + Vec2::new(
                    half.x * (2.0 * rng.random::<f32>() - 1.0),
                    half.y * (2.0 * rng.random::<f32>() - 1.0),
                );
            let depth_m = match measured {
                Some(d) => (d + depth_sigma_m * standard_normal(rng)).max(0.05),
                None => lo + (hi - lo) * rng.random::<f32>(),
            };
            let translation = frame.camera.back_project(pixel, depth_m);
            out.push(Particle::at_rest(Pose::new(
                uniform_rotation(rng),
                translation,
            )));
        }
    }
}

/// Parameters of a Gaussian in the tangent space.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaussianParams {
    /// Translation σ per axis, metres.
    pub translation_sigma_m: f64,
    /// Rotation σ per axis, radians.
    pub rotation_sigma_rad: f64,
}

impl Default for GaussianParams {
    fn default() -> Self {
        Self {
            translation_sigma_m: 0.02,
            rotation_sigma_rad: 0.2,
        }
    }
}

/// A Gaussian around the frame's per-frame pose estimate of the object (MCL+E2E).
/// Frames without an estimate fall back to `fallback`.
#[derive(Debug, Clone)]
pub struct EstimateCandidate {
    /// Which object's estimate to use.
    pub object: String,
    /// The spread around the estimate.
    pub params: GaussianParams,
    /// Used on frames with no estimate of the object.
    pub fallback: BoxCandidate,
}

impl CandidateDistribution for EstimateCandidate {
    fn sample(&self, frame: &Frame, n: usize, rng: &mut FilterRng, out: &mut Vec<Particle>) {
        match frame.pose_estimate(&self.object) {
            Some(estimate) => {
                let g = GaussianCandidate {
                    mean: *estimate,
                    params: self.params,
                };
                g.sample(frame, n, rng, out);
            }
            None => self.fallback.sample(frame, n, rng, out),
        }
    }
}

/// A Gaussian in the tangent space around a fixed pose.
#[derive(Debug, Clone)]
pub struct GaussianCandidate {
    /// The mean pose.
    pub mean: Pose,
    /// The spread.
    pub params: GaussianParams,
}

impl CandidateDistribution for GaussianCandidate {
    fn sample(&self, _frame: &Frame, n: usize, rng: &mut FilterRng, out: &mut Vec<Particle>) {
        out.reserve(n);
        for _ in 0..n {
            out.push(Particle::at_rest(self.mean.perturb(
                self.params.translation_sigma_m as f32,
                self.params.rotation_sigma_rad as f32,
                rng,
            )));
        }
    }
}
