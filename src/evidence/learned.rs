//! Learned evidence: the doubt `C` from the counter-hypothetical classifier
//! ([`crate::learn::DoubtClassifier`], §3.4.2), estimated independently of the
//! likelihood: a network that compares the observed crop with the hypothesis' rendering
//! and was trained only to tell hypotheses near the truth from hypotheses far from it.
//!
//! The likelihood `L` is the base model's (the depth free-space model in RGB-D, the
//! colour model in RGB): the same `L` every tracker of a run uses, as ch. 3 gives every
//! variant the same likelihood. The ambiguity `A`:
//!
//! - RGB-D: the depth model's, the share of the hypothesis' pixels that neither support
//!   nor refute it (occluded or unmeasured);
//! - RGB: ch. 5's form, how far `L̂ + C` is from 1, with `L̂ = L / L_max` the likelihood as a
//!   share of its peak (`|1 − L̂ − C|`, at most 1): high where the two disagree, support
//!   and doubt both low (nothing seen) or both high (a contradiction).
//!
//! CH-PF's rate (eq. 3.8) reads only `L` and `C`.

use std::sync::Arc;

use super::{Evidence, EvidenceError, EvidenceModel};
use crate::dataset::Frame;
use crate::geometry::Pose;
use crate::learn::DoubtClassifier;
use crate::learn::input::CropInputs;
use crate::mesh::TriangleMesh;
use crate::session::Mode;

/// The learned evidence of one object.
pub struct LearnedEvidence {
    base: Arc<dyn EvidenceModel>,
    peak_likelihood: f64,
    inputs: CropInputs,
    classifier: Arc<DoubtClassifier>,
    mode: Mode,
}

impl std::fmt::Debug for LearnedEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedEvidence")
            .field("base", &self.base.name())
            .field("inputs", &self.inputs)
            .field("mode", &self.mode)
            .finish()
    }
}

impl LearnedEvidence {
    /// The model for `mesh`: `L` (and in RGB-D `A`) from `base`, whose likelihood peaks
    /// at `peak_likelihood`; `C` from `classifier`, which must be for `mode`.
    pub fn new(
        base: Arc<dyn EvidenceModel>,
        peak_likelihood: f64,
        mesh: &TriangleMesh,
        classifier: Arc<DoubtClassifier>,
        mode: Mode,
    ) -> Self {
        let side = classifier.architecture().side_px;
        Self {
            base,
            peak_likelihood: peak_likelihood.max(f64::MIN_POSITIVE),
            inputs: CropInputs::new(mesh, side, mode),
            classifier,
            mode,
        }
    }

    /// The classifier.
    pub fn classifier(&self) -> &DoubtClassifier {
        &self.classifier
    }

    /// The inputs the classifier sees of `hypotheses` on `frame`.
    pub fn inputs(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
    ) -> Result<crate::learn::InputBatch, EvidenceError> {
        self.inputs.build(frame, hypotheses)
    }

    /// Why `hypothesis` is doubted: its learned `C` and the gradient of `C` with respect
    /// to each pixel of the observed crop (summed over the channels), `side × side`,
    /// with the crop box. `None` without a crop.
    pub fn explain(
        &self,
        frame: &Frame,
        hypothesis: &Pose,
    ) -> Result<Option<DoubtExplanation>, EvidenceError> {
        let batch = self.inputs.build(frame, std::slice::from_ref(hypothesis))?;
        if !batch.has_crop[0] {
            return Ok(None);
        }
        let Some(crop) = self.inputs.crop_box(frame, hypothesis) else {
            return Ok(None);
        };
        let model = |e: crate::learn::LearnError| EvidenceError::MissingInput {
            frame: frame.index,
            what: format!("the doubt classifier failed: {e}"),
        };
        let doubt = self.classifier.doubt(&batch).map_err(model)?[0];
        let gradient = self.classifier.doubt_gradient(&batch, 0).map_err(model)?;
        let side = self.inputs.side() as usize;
        let plane = side * side;
        let per_pixel: Vec<f32> = (0..plane)
            .map(|k| {
                (0..crate::learn::INPUT_CHANNELS)
                    .map(|c| gradient[c * plane + k].abs())
                    .sum()
            })
            .collect();
        Ok(Some(DoubtExplanation {
            crop,
            side_px: side as u32,
            doubt: f64::from(doubt),
            gradient: per_pixel,
        }))
    }
}

/// Why a hypothesis got its learned doubt ([`LearnedEvidence::explain`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DoubtExplanation {
    /// The crop in image coordinates, pixels.
    pub crop: crate::geometry::BoxPx,
    /// Side of the square crop, pixels.
    pub side_px: u32,
    /// The learned doubt `C`.
    pub doubt: f64,
    /// `Σ_c |∂C/∂x_c|` per crop pixel, row-major: which pixels drive the doubt.
    pub gradient: Vec<f32>,
}

impl DoubtExplanation {
    /// The gradient as a grey image (`side × side` bytes), brightest where it is largest.
    pub fn gradient_grey(&self) -> Vec<u8> {
        let max = self.gradient.iter().copied().fold(0.0f32, f32::max);
        self.gradient
            .iter()
            .map(|&g| {
                if max > 0.0 {
                    (255.0 * g / max).round() as u8
                } else {
                    0
                }
            })
            .collect()
    }
}

impl EvidenceModel for LearnedEvidence {
    fn name(&self) -> &str {
        "learned"
    }

    fn score(
        &self,
        frame: &Frame,
        hypotheses: &[Pose],
        out: &mut [Evidence],
    ) -> Result<(), EvidenceError> {
        EvidenceError::check_buffer(hypotheses.len(), out.len())?;
        self.base.score(frame, hypotheses, out)?;
        let batch = self.inputs.build(frame, hypotheses)?;
        let doubt = self
            .classifier
            .doubt(&batch)
            .map_err(|e| EvidenceError::MissingInput {
                frame: frame.index,
                what: format!("the doubt classifier failed: {e}"),
            })?;
        for (e, &c) in out.iter_mut().zip(&doubt) {
            // A NaN from the network passes on, for the filter to refuse with its usual
            // error naming the frame and the hypothesis.
            e.doubt = f64::from(c);
            if self.mode == Mode::Rgb {
                let l = (e.likelihood / self.peak_likelihood).min(1.0);
                e.ambiguity = (1.0 - l - e.doubt).abs().min(1.0);
            }
        }
        Ok(())
    }

    /// The base model's renderings and the classifier's.
    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        self.base.render_only(frame, hypotheses)?;
        self.inputs.render_only(frame, hypotheses)?;
        Ok(true)
    }
}
