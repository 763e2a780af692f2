//! A closed-form evidence model around a hidden true pose, with a symmetry and occlusion.
//!
//! It mimics what a depth free-space model reports for a banana-like object that looks
//! the same (in silhouette) after a 180° turn about one of its axes:
//!
//! - `g_t = exp(−d²/2σ_t²)` with `d` the translation error;
//! - `s_true = exp(−θ²/2σ_r²)` with `θ` the geodesic angle to the true rotation, and
//!   `s_flip` the same for the true pose turned by 180° about `symmetry_axis`;
//! - support `L = v · λ · g_t · max(s_true, κ · s_flip)`: the flip is a local optimum with a
//!   fraction `κ` of the support of the truth. `L` is a likelihood, not a fraction: its
//!   peak `λ` (`peak_likelihood`) sets its scale against the doubt, and with it the rate
//!   at which CH-PF (eq. 3.8) settles once the set has converged;
//! - doubt `C = v · (1 − g'_t · s'_true)`, the same shapes with the wider scales
//!   `σ'_t = doubt_scale · σ_t`, `σ'_r = doubt_scale · σ_r`: the visible part of the object
//!   refutes every pose that is clearly wrong, the flip included (the sensor sees free
//!   space where the flipped hypothesis claims a surface), and stays quiet near the truth
//!   (a doubt model can be cruder than a likelihood, ch. 3.4.2);
//! - ambiguity `A = 1 − v`: the occluded share neither supports nor refutes;
//!
//! where `v ∈ [0, 1]` is the frame's visible fraction. Occlusion thus moves mass from
//! support (and doubt) to ambiguity.

use glam::{Quat, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Evidence, EvidenceError, EvidenceModel};
use crate::dataset::Frame;
use crate::geometry::Pose;

/// Parameters of [`AnalyticEvidence`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnalyticEvidenceParams {
    /// Translation scale of the support, metres.
    pub sigma_translation_m: f64,
    /// Rotation scale of the support, radians.
    pub sigma_rotation_rad: f64,
    /// Axis (object frame) of the 180° symmetry of the silhouette.
    pub symmetry_axis: [f64; 3],
    /// Support of the flipped pose relative to the true one, `κ ∈ [0, 1]`.
    pub flip_support: f64,
    /// Likelihood of the true pose when fully visible, `λ > 0`.
    pub peak_likelihood: f64,
    /// How much wider the doubt's scales are than the support's, `≥ 1`.
    pub doubt_scale: f64,
}

impl Default for AnalyticEvidenceParams {
    fn default() -> Self {
        Self {
            sigma_translation_m: 0.02,
            sigma_rotation_rad: 0.35,
            symmetry_axis: [0.0, 0.0, 1.0],
            flip_support: 0.7,
            peak_likelihood: 4.0,
            doubt_scale: 2.0,
        }
    }
}

/// The analytic model: a true pose and a visible fraction per frame index.
#[derive(Debug, Clone)]
pub struct AnalyticEvidence {
    params: AnalyticEvidenceParams,
    truth: Vec<Pose>,
    visible: Vec<f32>,
    flip: Quat,
}

impl AnalyticEvidence {
    /// A model whose frame `i` has true pose `truth[i]` and visible fraction `visible[i]`
    /// (clamped to `[0, 1]`).
    pub fn new(params: AnalyticEvidenceParams, truth: Vec<Pose>, visible: Vec<f32>) -> Self {
        let [x, y, z] = params.symmetry_axis;
        let axis = Vec3::new(x as f32, y as f32, z as f32)
            .try_normalize()
            .unwrap_or(Vec3::Z);
        Self {
            flip: Quat::from_axis_angle(axis, std::f32::consts::PI),
            params,
            truth,
            visible,
        }
    }

    /// The pose that the symmetry makes look like `pose`: turned by 180° about the
    /// symmetry axis in the object frame.
    pub fn flipped(&self, pose: &Pose) -> Pose {
        Pose::new((pose.rotation * self.flip).normalize(), pose.translation)
    }

    /// The parameters.
    pub fn params(&self) -> &AnalyticEvidenceParams {
        &self.params
    }

    fn evidence_for(&self, truth: &Pose, flipped: &Pose, visible: f32, hyp: &Pose) -> Evidence {
        let p = &self.params;
        let d = f64::from(hyp.translation_distance_to(truth));
        let theta = f64::from(hyp.rotation_angle_to(truth));
        let theta_flip = f64::from(hyp.rotation_angle_to(flipped));
        // Exponents of the Gaussian shapes: e_t for translation, e_r for rotation.
        let e_t = d * d / (2.0 * p.sigma_translation_m * p.sigma_translation_m);
        let r2 = 2.0 * p.sigma_rotation_rad * p.sigma_rotation_rad;
        let e_r = theta * theta / r2;
        let e_flip = theta_flip * theta_flip / r2;
        let v = f64::from(visible);
        let support =
            p.peak_likelihood * (-e_t).exp() * (-e_r).exp().max(p.flip_support * (-e_flip).exp());
        let k2 = p.doubt_scale * p.doubt_scale;
        let exact = (-(e_t + e_r) / k2).exp();
        Evidence::new(v * support, v * (1.0 - exact), 1.0 - v)
    }
}

impl EvidenceModel for AnalyticEvidence {
    fn name(&self) -> &str {
        "analytic"
    }

    fn score(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
        out: &mut [Evidence],
    ) -> Result<(), EvidenceError> {
        EvidenceError::check_buffer(hypotheses.len(), out.len())?;
        let truth = self
            .truth
            .get(frame.index)
            .ok_or_else(|| EvidenceError::MissingInput {
                frame: frame.index,
                what: format!("the analytic model knows {} frames only", self.truth.len()),
            })?;
        let visible = self
            .visible
            .get(frame.index)
            .copied()
            .unwrap_or(1.0)
            .clamp(0.0, 1.0);
        let flipped = self.flipped(truth);
        out.par_iter_mut()
            .zip(hypotheses.par_iter())
            .with_min_len(64)
            .for_each(|(e, hyp)| *e = self.evidence_for(truth, &flipped, visible, hyp));
        Ok(())
    }
}
