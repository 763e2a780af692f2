//! Observation models: each scores a batch of pose hypotheses against a frame and returns
//! the evidence triple per hypothesis.
//!
//! - **likelihood** `L` (support): how much of the observation agrees with the hypothesis;
//! - **doubt** `C` (the counter-hypothetical likelihood): how much of it refutes the
//!   hypothesis, independently of `L`;
//! - **ambiguity** `A`: how much neither supports nor refutes it (occlusion, missing data).
//!
//! The three are non-negative and need not sum to one (ch. 3.4 of the dissertation).
//! [`DepthEvidence`] compares rendered hypotheses with the observed depth (free-space
//! reasoning); [`RgbEvidence`] compares their silhouettes with the image's colours
//! against an object and a background colour model (RGB-only sequences); [`LearnedEvidence`]
//! takes its doubt from a trained counter-hypothetical classifier, independently of the
//! likelihood; [`AnalyticEvidence`] is a closed-form model around a hidden true pose, for
//! tests and simulation. Others plug in behind the same [`EvidenceModel`] trait.

mod analytic;
pub(crate) mod crop;
mod depth;
mod learned;
mod rgb;

pub use analytic::{AnalyticEvidence, AnalyticEvidenceParams};
pub use depth::{DepthEvidence, DepthEvidenceParams, Explanation, PixelClass};
pub use learned::{DoubtExplanation, LearnedEvidence};
pub use rgb::{COLOUR_BINS, ColourModel, RgbEvidence, RgbEvidenceParams, colour_bin};

use serde::{Deserialize, Serialize};

use crate::dataset::Frame;
use crate::geometry::Pose;

/// Checks one parameter: `Err((key, reason))` unless `ok(value)`, the reason saying what
/// was wanted (`wanted`, e.g. "a finite number > 0") and what was given.
pub(crate) fn check_param<T: std::fmt::Display + Copy>(
    key: &str,
    value: T,
    wanted: &str,
    ok: impl FnOnce(T) -> bool,
) -> Result<(), (String, String)> {
    if ok(value) {
        Ok(())
    } else {
        Err((key.to_string(), format!("must be {wanted}, got {value}")))
    }
}

/// The crop sides the image evidence accepts, pixels.
pub const CROP_PX_RANGE: std::ops::RangeInclusive<u32> = 8..=512;

/// The crop side, in [`CROP_PX_RANGE`].
pub(crate) fn check_crop_px(crop_px: u32) -> Result<(), (String, String)> {
    let (lo, hi) = (*CROP_PX_RANGE.start(), *CROP_PX_RANGE.end());
    check_param("crop_px", crop_px, &format!("in [{lo}, {hi}]"), |v| {
        CROP_PX_RANGE.contains(&v)
    })
}

/// The smallest σ of the image models' likelihood (the density clamps below it).
const MIN_SIGMA: f64 = 1e-6;

/// σ of the likelihood: finite and at least [`MIN_SIGMA`].
pub(crate) fn check_sigma(sigma: f64) -> Result<(), (String, String)> {
    check_param(
        "support_sigma",
        sigma,
        &format!("a finite number ≥ {MIN_SIGMA}"),
        |v| v.is_finite() && v >= MIN_SIGMA,
    )
}

/// The crop side as a multiple of the silhouette's projected diameter: at least 1 (a
/// smaller crop would cut the silhouette off) and at most 10.
pub(crate) fn check_margin(margin: f64) -> Result<(), (String, String)> {
    check_param("margin", margin, "in [1, 10]", |v| {
        (1.0..=10.0).contains(&v)
    })
}

/// A weight of one class of pixels against another, in [0, 1] (the models count an
/// ambiguous or an outside pixel as at most a doubtful one).
pub(crate) fn check_weight(key: &str, weight: f64) -> Result<(), (String, String)> {
    check_param(key, weight, "in [0, 1]", |v| (0.0..=1.0).contains(&v))
}

/// The rendering mesh's triangle budget: the crop renderer draws at least 4.
pub(crate) fn check_triangles(budget: usize) -> Result<(), (String, String)> {
    check_param("render_triangles", budget, "≥ 4", |v| v >= 4)
}

/// The likelihood the image models give a hypothesis whose observation leaves a share `u`
/// unexplained: the Gaussian density `N(u; 0, σ)`, peak `1/(σ√2π)` at full agreement.
pub(crate) fn unexplained_likelihood(u: f64, sigma: f64) -> f64 {
    let sigma = sigma.max(MIN_SIGMA);
    (-(u * u) / (2.0 * sigma * sigma)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

/// The evidence triple of one hypothesis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Evidence {
    /// Support, `L(x) ≥ 0`.
    pub likelihood: f64,
    /// Doubt, the counter-hypothetical likelihood `C(x) ≥ 0`.
    pub doubt: f64,
    /// Ambiguity `A(x) ≥ 0`.
    pub ambiguity: f64,
}

impl Evidence {
    /// A triple from its parts.
    pub fn new(likelihood: f64, doubt: f64, ambiguity: f64) -> Self {
        Self {
            likelihood,
            doubt,
            ambiguity,
        }
    }

    /// True when all three components are finite and non-negative.
    #[inline]
    pub fn is_valid(&self) -> bool {
        let ok = |v: f64| (0.0..f64::INFINITY).contains(&v);
        ok(self.likelihood) & ok(self.doubt) & ok(self.ambiguity)
    }

    /// True when every triple of `set` is [valid](Evidence::is_valid): the same answer,
    /// from the values' bits without a branch per value, so that the check vectorises
    /// (a value is a finite number ≥ 0 when its bits lie below those of `+∞`, or it is
    /// `−0`).
    #[inline]
    pub fn all_valid(set: &[Evidence]) -> bool {
        const INFINITY_BITS: u64 = 0x7ff0_0000_0000_0000;
        const NEGATIVE_ZERO_BITS: u64 = 0x8000_0000_0000_0000;
        let bad = |v: f64| {
            let b = v.to_bits();
            u64::from(b >= INFINITY_BITS) & u64::from(b != NEGATIVE_ZERO_BITS)
        };
        set.iter().fold(0u64, |any, e| {
            any | bad(e.likelihood) | bad(e.doubt) | bad(e.ambiguity)
        }) == 0
    }

    /// The first component that is not a finite non-negative number, as
    /// `(field name, value)`.
    pub fn invalid_field(&self) -> Option<(&'static str, f64)> {
        [
            ("likelihood", self.likelihood),
            ("doubt", self.doubt),
            ("ambiguity", self.ambiguity),
        ]
        .into_iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
    }
}

/// A failure of an evidence model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvidenceError {
    /// The model was handed an output buffer of the wrong length.
    #[error("evidence buffer holds {got} entries for {expected} hypotheses")]
    BufferLength {
        /// Number of hypotheses.
        expected: usize,
        /// Length of the output buffer.
        got: usize,
    },
    /// The frame lacks what the model needs.
    #[error("frame {frame}: {what}")]
    MissingInput {
        /// Frame index.
        frame: usize,
        /// What is missing.
        what: String,
    },
}

impl EvidenceError {
    /// `Ok` when the output buffer has one entry per hypothesis.
    pub fn check_buffer(hypotheses: usize, out: usize) -> Result<(), EvidenceError> {
        if hypotheses == out {
            Ok(())
        } else {
            Err(EvidenceError::BufferLength {
                expected: hypotheses,
                got: out,
            })
        }
    }
}

/// An observation model: scores hypotheses `camera_from_object` against a frame.
///
/// Implementations must be deterministic functions of their inputs (they may use threads
/// internally, but each output must not depend on the thread count).
pub trait EvidenceModel: Send + Sync {
    /// A short name for reports.
    fn name(&self) -> &str;

    /// Writes one [`Evidence`] per hypothesis into `out` (same length as `hypotheses`).
    fn score(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
        out: &mut [Evidence],
    ) -> Result<(), EvidenceError>;

    /// Renders what [`score`](Self::score) renders for `hypotheses` on `frame`, and
    /// compares nothing: the cost of rendering alone, which `bench` sets against the
    /// whole step. `Ok(false)` (the default) for a model that renders nothing.
    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        let _ = (frame, hypotheses);
        Ok(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_is_valid_exactly_when_each_triple_is() {
        let values = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            5e-324,
            1.0,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            -5e-324,
            -1.0,
        ];
        for &a in &values {
            for &b in &values {
                for &c in &values {
                    let e = Evidence::new(a, b, c);
                    let set = [Evidence::new(1.0, 0.5, 0.0), e, Evidence::default()];
                    assert_eq!(Evidence::all_valid(&set), e.is_valid(), "{e:?}");
                }
            }
        }
        assert!(Evidence::all_valid(&[]));
    }
}
