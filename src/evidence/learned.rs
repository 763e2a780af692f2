//! Learned evidence: the doubt `C` from the counter-hypothetical classifier
//! ([`crate::learn::DoubtClassifier`], §3.4.2), estimated independently of the
//! likelihood: a network that compares the observed crop with the hypothesis' rendering
//! and was trained only to tell hypotheses near the truth from hypotheses far from it.
//!
//! The likelihood `L` is the same for every tracker of a run, as ch. 3 gives every
//! variant the same likelihood. It is either
//!
//! - the base model's (the depth free-space model in RGB-D, the colour model in RGB):
//!   `--evidence learned`; or
//! - the **embedding likelihood** (`--evidence embedding`), PoseRBPF's in kind: the
//!   cosine similarity `cos` of the augmented autoencoder's code ([`crate::learn::Embedding`])
//!   of the observed crop with the code of the hypothesis' rendering in the same crop,
//!   and `L = exp(−½ ((1 − cos) / σ)²)` with σ the model's own width
//!   ([`Embedding::sigma`]: the median `1 − cos` of its validation positives). Where we
//!   differ from PoseRBPF: its codebook holds the codes of renderings at the grid's
//!   rotation bins, precomputed, and a particle reads its bin's; here each hypothesis'
//!   own rendering (which the doubt classifier needs anyway) is encoded, at its exact
//!   pose. PoseRBPF divides `cos` by the frame's best and takes a fixed σ of 0.035–0.05;
//!   we do neither, so that `L` stays an absolute support that the reset rules (SRL's
//!   β, Augmented MCL's averages) can read, and so that one form serves both modalities,
//!   whose codes agree to very different degrees (a right hypothesis' median `cos` is
//!   0.85 in RGB-D, 0.41 in RGB on held-out shapes). A hypothesis without a crop (off
//!   the image) has `cos = −1`, the least alike codes.
//!
//! The ambiguity `A`:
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
use crate::learn::codebook::ViewCodebook;
use crate::learn::input::CropInputs;
use crate::learn::{DoubtClassifier, Embedding};
use crate::mesh::TriangleMesh;
use crate::session::Mode;

/// The learned evidence of one object.
pub struct LearnedEvidence {
    base: Arc<dyn EvidenceModel>,
    peak_likelihood: f64,
    inputs: CropInputs,
    classifier: Arc<DoubtClassifier>,
    mode: Mode,
    embedding: Option<EmbeddingLikelihood>,
}

/// The embedding likelihood's model, and its own crops where its side is not the
/// classifier's; with a codebook, the codes of the grid's views that a hypothesis' bin
/// reads instead of its own rendering's.
struct EmbeddingLikelihood {
    model: Arc<Embedding>,
    inputs: Option<CropInputs>,
    codebook: Option<Arc<ViewCodebook>>,
}

impl std::fmt::Debug for LearnedEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedEvidence")
            .field("base", &self.base.name())
            .field("inputs", &self.inputs)
            .field("mode", &self.mode)
            .field("embedding", &self.embedding.is_some())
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
            embedding: None,
        }
    }

    /// The same model with `L` from `embedding` (the embedding likelihood) instead of
    /// the base model's; the base model still gives `A` in RGB-D.
    pub fn with_embedding(mut self, mesh: &TriangleMesh, embedding: Arc<Embedding>) -> Self {
        let side = embedding.architecture().side_px;
        let inputs = (side != self.inputs.side()).then(|| CropInputs::new(mesh, side, self.mode));
        self.peak_likelihood = 1.0;
        self.embedding = Some(EmbeddingLikelihood {
            model: embedding,
            inputs,
            codebook: None,
        });
        self
    }

    /// The same model with `L` from `embedding` read from its codebook over `rotations`,
    /// as PoseRBPF reads it: the cosine of the observed crop's code with the code of the
    /// view of the hypothesis' bin (the grid rotation nearest to its rotation relative to
    /// the viewing ray), instead of its own rendering's. An error saying what failed if
    /// the views cannot be rendered or encoded.
    pub fn with_embedding_codebook(
        self,
        mesh: &TriangleMesh,
        embedding: Arc<Embedding>,
        rotations: Vec<glam::Quat>,
    ) -> Result<Self, String> {
        let codebook = ViewCodebook::build(mesh, rotations, embedding)?;
        Ok(self.with_view_codebook(mesh, Arc::new(codebook)))
    }

    /// [`with_embedding_codebook`](Self::with_embedding_codebook) with a codebook already
    /// built (of `mesh`), shared with whoever else reads it.
    pub(crate) fn with_view_codebook(
        self,
        mesh: &TriangleMesh,
        codebook: Arc<ViewCodebook>,
    ) -> Self {
        let mut model = self.with_embedding(mesh, codebook.shared_model().clone());
        if let Some(e) = model.embedding.as_mut() {
            e.codebook = Some(codebook);
        }
        model
    }

    /// The embedding of the embedding likelihood, if `L` is it.
    pub fn embedding(&self) -> Option<&Embedding> {
        self.embedding.as_ref().map(|e| e.model.as_ref())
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
        if let Some(e) = &self.embedding {
            if e.codebook.is_some() {
                "embedding-codebook"
            } else {
                "embedding"
            }
        } else {
            "learned"
        }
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
        if let Some(embedding) = &self.embedding {
            let own;
            let crops = match &embedding.inputs {
                Some(inputs) => {
                    own = inputs.build(frame, hypotheses)?;
                    &own
                }
                None => &batch,
            };
            let failed = |what: String| EvidenceError::MissingInput {
                frame: frame.index,
                what,
            };
            let cos = match &embedding.codebook {
                None => embedding
                    .model
                    .similarity(crops)
                    .map_err(|e| failed(format!("the embedding failed: {e}")))?,
                Some(codebook) => {
                    let codes = codebook
                        .unit_codes(&crops.observed, hypotheses.len())
                        .map_err(failed)?;
                    let len = codes.len() / hypotheses.len().max(1);
                    let inputs = embedding.inputs.as_ref().unwrap_or(&self.inputs);
                    hypotheses
                        .iter()
                        .enumerate()
                        .map(|(i, h)| {
                            if !crops.has_crop[i] {
                                return -1.0;
                            }
                            let k = codebook.bin_of(h.rotation, inputs.centre_of(h));
                            codebook.cosine_with(&codes[i * len..(i + 1) * len], k)
                        })
                        .collect()
                }
            };
            for (e, &c) in out.iter_mut().zip(&cos) {
                // A NaN passes on, for the filter to refuse.
                e.likelihood = embedding.model.likelihood(c);
            }
        }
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

    /// The base model's renderings and the networks'.
    fn render_only(&self, frame: &Frame, hypotheses: &[Pose]) -> Result<bool, EvidenceError> {
        self.base.render_only(frame, hypotheses)?;
        self.inputs.render_only(frame, hypotheses)?;
        if let Some(inputs) = self.embedding.as_ref().and_then(|e| e.inputs.as_ref()) {
            inputs.render_only(frame, hypotheses)?;
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;
    use crate::dataset::Sequence;
    use crate::dataset::synth::{SynthScenario, SynthSequence};
    use crate::evidence::{DepthEvidence, DepthEvidenceParams};
    use glam::{Quat, Vec3};

    #[test]
    fn the_codebook_likelihood_reads_the_code_of_the_nearest_views_bin() {
        let sequence = SynthSequence::new(SynthScenario::named("bench-00").unwrap()).unwrap();
        let frame = sequence.frame(3).unwrap();
        let mesh = sequence.mesh("box").unwrap().clone();
        let truth = *frame.ground_truth("box").unwrap();
        let hypotheses: Vec<Pose> = (0..24)
            .map(|i| {
                let a = i as f32 * 0.61;
                Pose::new(
                    (Quat::from_rotation_x(0.2 * (i % 5) as f32) * truth.rotation).normalize(),
                    truth.translation + Vec3::new(a.sin(), a.cos(), 0.5) * 0.004 * (i % 7) as f32,
                )
            })
            .collect();
        let embedding = Arc::new(crate::learn::shipped_embedding(Mode::Rgbd).unwrap());
        let classifier = Arc::new(crate::learn::shipped_doubt_classifier(Mode::Rgbd).unwrap());
        let base: Arc<dyn EvidenceModel> =
            Arc::new(DepthEvidence::new(&mesh, DepthEvidenceParams::default()));
        let grid = crate::geometry::rotation_grid(20, 6);
        let model = LearnedEvidence::new(base, 1.0, &mesh, classifier, Mode::Rgbd)
            .with_embedding_codebook(&mesh, embedding.clone(), grid.clone())
            .unwrap();
        assert_eq!(model.name(), "embedding-codebook");
        let mut out = vec![Evidence::new(0.0, 0.0, 0.0); hypotheses.len()];
        model.score(&frame, &hypotheses, &mut out).unwrap();
        // Independently: the bin whose rotation, turned onto the ray to the hypothesis'
        // centre, is nearest to the hypothesis' by angle; that bin's view rendered and
        // encoded alone; the cosine in f64.
        let inputs = CropInputs::new(&mesh, embedding.architecture().side_px, Mode::Rgbd);
        let batch = inputs.build(&frame, &hypotheses).unwrap();
        let image = batch.observed.len() / hypotheses.len();
        for (i, h) in hypotheses.iter().enumerate() {
            let ray = inputs.centre_of(h).normalize_or_zero();
            let turn = Quat::from_rotation_arc(Vec3::Z, ray);
            let k = (0..grid.len())
                .min_by(|&a, &b| {
                    let d = |k: usize| (turn * grid[k]).angle_between(h.rotation);
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let view = embedding
                .codes(&inputs.templates(&[grid[k]]).unwrap())
                .unwrap();
            let observed = embedding
                .codes(&batch.observed[i * image..(i + 1) * image])
                .unwrap();
            let want = crate::learn::cosine(&observed, &view);
            // The cosine behind L (which is 1 − σ √(−2 ln L), since cos ≤ 1), so that
            // hypotheses far from their view, whose L is near 0, are checked too.
            let l = out[i].likelihood;
            assert!(l > 0.0, "hypothesis {i}: L {l}");
            let cos = 1.0 - embedding.sigma() * (-2.0 * l.ln()).sqrt();
            assert!(
                (cos - f64::from(want)).abs() < 1e-3,
                "hypothesis {i}: L {l} is that of cos {cos}, its bin's view gives {want} (bin {k})"
            );
        }
    }
}
