//! The machine-learning stack: the counter-hypothetical classifier of §3.4.2 that gives
//! the learned evidence its doubt, the training pairs it learns from, its trainer and its
//! weight files.
//!
//! - [`input`]: the two images of one hypothesis (observed crop, rendered crop);
//! - [`PairGenerator`]: (observation, hypothesis, label) pairs rendered from random
//!   synthetic scenes, deterministic in a seed, made one at a time;
//! - [`DoubtNet`]: the shared-weight encoder and the three-layer head (burn);
//! - [`mod@train`]: binary cross-entropy with Adam, checkpoints, resumption, validation AUROC,
//!   a JSON card beside the weights;
//! - [`Weights`]: the file format, checked on load against kind, modality and shape;
//! - [`DoubtClassifier`]: batched inference on the CPU backend.
//!
//! Networks run on burn's pure-Rust CPU backend (`flex`).

pub mod data;
pub mod input;
mod net;
pub mod train;
mod weights;

use std::path::PathBuf;

use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

pub use data::{NegativeKind, Pair, PairGenerator, PairSpec, ShapeSet};
pub use input::{INPUT_CHANNELS, InputBatch};
pub use net::{Architecture, DoubtNet};
pub use train::{Card, TrainSpec, auroc, train};
pub use weights::{NamedTensor, WEIGHTS_VERSION, Weights};

/// What a learned model computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// The counter-hypothetical classifier: the doubt `C` of a hypothesis (§3.4.2).
    ChpfDoubt,
}

impl ModelKind {
    /// Parses the command-line name.
    pub fn parse(s: &str) -> Result<Self, LearnError> {
        match s {
            "chpf-doubt" => Ok(Self::ChpfDoubt),
            "embedding" => Err(LearnError::Spec(
                "--kind embedding (PoseRBPF's augmented autoencoder as the likelihood) is not built yet; the one kind is chpf-doubt".into(),
            )),
            other => Err(LearnError::Spec(format!(
                "--kind `{other}`: expected chpf-doubt"
            ))),
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::ChpfDoubt => "chpf-doubt",
        }
    }
}

/// A failure of the learning stack.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A weights file is not what it should be.
    #[error("weights file {}: {message}", path.display())]
    Weights {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Parameters do not fit their architecture.
    #[error("network parameters: {0}")]
    Format(String),
    /// The training specification is unusable.
    #[error("{0}")]
    Spec(String),
    /// The tensor backend failed.
    #[error("tensor backend: {0}")]
    Backend(String),
    /// Training was stopped, its state saved in a checkpoint.
    #[error("training stopped at step {step}; the same command resumes from {}", checkpoint.display())]
    Interrupted {
        /// Steps done.
        step: usize,
        /// The checkpoint folder.
        checkpoint: PathBuf,
    },
    /// Rendering a training pair failed.
    #[error("training pair: {0}")]
    Data(String),
}

/// The doubt classifier ready for inference on the CPU backend.
#[derive(Debug)]
pub struct DoubtClassifier {
    weights: Weights,
    net: DoubtNet,
    device: Device,
}

/// Hypotheses per network call: bounds the activations held at once.
const INFERENCE_BATCH: usize = 128;

impl DoubtClassifier {
    /// The classifier holding `weights`.
    pub fn new(weights: Weights) -> Result<Self, LearnError> {
        let device = Device::default();
        let net = DoubtNet::from_weights(&weights, &device)?;
        Ok(Self {
            weights,
            net,
            device,
        })
    }

    /// Loads a doubt classifier for `mode` from `path`.
    pub fn load(path: &std::path::Path, mode: crate::session::Mode) -> Result<Self, LearnError> {
        Self::new(Weights::load(path, ModelKind::ChpfDoubt, mode)?)
    }

    /// Its weights.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Its architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.weights.architecture
    }

    /// The doubt `C = sigmoid(logit)` of every pair of `batch`; 0 for hypotheses without a
    /// crop.
    pub fn doubt(&self, batch: &InputBatch) -> Result<Vec<f32>, LearnError> {
        let logits = self.logits(batch)?;
        Ok(logits
            .iter()
            .zip(&batch.has_crop)
            .map(|(&z, &has)| if has { 1.0 / (1.0 + (-z).exp()) } else { 0.0 })
            .collect())
    }

    /// The logits of every pair of `batch` (those without a crop included).
    pub fn logits(&self, batch: &InputBatch) -> Result<Vec<f32>, LearnError> {
        let side = self.weights.architecture.side_px as usize;
        let image = INPUT_CHANNELS * side * side;
        let n = batch.has_crop.len();
        if batch.observed.len() != n * image || batch.rendered.len() != n * image {
            return Err(LearnError::Format(format!(
                "an input batch of {n} pairs holds {} and {} values where {} each are needed (crops of {side} px)",
                batch.observed.len(),
                batch.rendered.len(),
                n * image
            )));
        }
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(INFERENCE_BATCH) {
            let m = INFERENCE_BATCH.min(n - start);
            let slice = |v: &[f32]| -> Tensor<4> {
                Tensor::from_data(
                    TensorData::new(
                        v[start * image..(start + m) * image].to_vec(),
                        [m, INPUT_CHANNELS, side, side],
                    ),
                    &self.device,
                )
            };
            let z = self
                .net
                .logits(slice(&batch.observed), slice(&batch.rendered));
            let v = z
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| LearnError::Backend(format!("{e:?}")))?;
            out.extend(v);
        }
        Ok(out)
    }

    /// The gradient of the doubt of pair `i` of `batch` with respect to its observed
    /// crop, `[INPUT_CHANNELS, side, side]`: which pixels drive `C` ("why it was
    /// doubted").
    pub fn doubt_gradient(&self, batch: &InputBatch, i: usize) -> Result<Vec<f32>, LearnError> {
        let side = self.weights.architecture.side_px as usize;
        let image = INPUT_CHANNELS * side * side;
        if i >= batch.has_crop.len() || batch.observed.len() < (i + 1) * image {
            return Err(LearnError::Format(format!("no pair {i} in the batch")));
        }
        let device = self.device.clone().autodiff();
        let net = DoubtNet::from_weights(&self.weights, &device)?;
        let tensor = |v: &[f32]| -> Tensor<4> {
            Tensor::from_data(
                TensorData::new(
                    v[i * image..(i + 1) * image].to_vec(),
                    [1, INPUT_CHANNELS, side, side],
                ),
                &device,
            )
        };
        let observed = tensor(&batch.observed).require_grad();
        let c = sigmoid(net.logits(observed.clone(), tensor(&batch.rendered)));
        let grads = c.sum().backward();
        let g = observed
            .grad(&grads)
            .ok_or_else(|| LearnError::Backend("no gradient for the observed crop".into()))?;
        g.into_data()
            .try_to_vec::<f32>()
            .map_err(|e| LearnError::Backend(format!("{e:?}")))
    }
}

/// The doubt classifier shipped for `mode` (`assets/chpf-doubt-MODE.bsw`, compiled in).
pub fn shipped_doubt_classifier(mode: crate::session::Mode) -> Result<DoubtClassifier, LearnError> {
    let (bytes, name): (&[u8], &str) = match mode {
        crate::session::Mode::Rgbd => (SHIPPED_RGBD, "assets/chpf-doubt-rgbd.bsw"),
        crate::session::Mode::Rgb => (SHIPPED_RGB, "assets/chpf-doubt-rgb.bsw"),
    };
    let weights = Weights::from_bytes(bytes, std::path::Path::new(name))?;
    if weights.kind != ModelKind::ChpfDoubt || weights.mode != mode {
        return Err(LearnError::Weights {
            path: name.into(),
            message: "it is not the doubt classifier of its mode".into(),
        });
    }
    DoubtClassifier::new(weights)
}

/// The shipped RGB-D classifier's file (see `assets/README.md`).
const SHIPPED_RGBD: &[u8] = include_bytes!("../../assets/chpf-doubt-rgbd.bsw");
/// The shipped RGB classifier's file.
const SHIPPED_RGB: &[u8] = include_bytes!("../../assets/chpf-doubt-rgb.bsw");
