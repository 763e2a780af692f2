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
//! - [`DoubtClassifier`]: batched inference (on the CPU, or where [`NetworkDevice`] says);
//! - [`EmbedNet`] and [`Embedding`]: the augmented autoencoder whose codes give the
//!   embedding likelihood (PoseRBPF's), its training on the same scenes, and inference;
//! - `codebook`: the codes of a rotation grid's views, PoseRBPF's codebook;
//! - [`mod@unary`]: the articulated trackers' learned three-head unary (§5.3), its
//!   training on `builtin:lumber-train` and inference ([`LearnedUnary`]).
//!
//! Networks run on burn's pure-Rust CPU backend (`flex`) unless told otherwise: with the
//! `learn-wgpu` feature, inference can run on burn's wgpu backend ([`NetworkDevice`]).
//! Training always runs on the CPU, so that a model is a function of its seed.

pub(crate) mod codebook;
pub mod data;
mod embed;
pub mod input;
mod net;
pub mod train;
pub mod unary;
mod weights;

use std::path::PathBuf;

use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

pub use data::{NegativeKind, Pair, PairGenerator, PairSpec, PositiveBand, ShapeSet};
pub use embed::EmbedNet;
pub use input::{INPUT_CHANNELS, InputBatch};
pub use net::{Architecture, DoubtNet};
pub use train::{Card, TrainSpec, auroc, train};
pub use unary::{LearnedUnary, UnarySpec};
pub use weights::{NamedTensor, WEIGHTS_VERSION, Weights};

/// What a learned model computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// The counter-hypothetical classifier: the doubt `C` of a hypothesis (§3.4.2).
    ChpfDoubt,
    /// The augmented autoencoder whose codes give the embedding likelihood `L`
    /// (PoseRBPF's, which ch. 3 gives every tracker).
    Embedding,
    /// The learned unary of the articulated trackers (§5.3): `L`, `C` and `A` of a link
    /// hypothesis from the depth image.
    DnbpUnary,
}

impl ModelKind {
    /// Parses the command-line name.
    pub fn parse(s: &str) -> Result<Self, LearnError> {
        match s {
            "chpf-doubt" => Ok(Self::ChpfDoubt),
            "embedding" => Ok(Self::Embedding),
            "dnbp-unary" => Ok(Self::DnbpUnary),
            other => Err(LearnError::Spec(format!(
                "--kind `{other}`: expected chpf-doubt, embedding or dnbp-unary"
            ))),
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::ChpfDoubt => "chpf-doubt",
            Self::Embedding => "embedding",
            Self::DnbpUnary => "dnbp-unary",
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

/// Where the networks' inference runs: the same names in TOML (`network_device`) and on
/// the command line (`--network-device`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetworkDevice {
    /// burn's pure-Rust CPU backend (`flex`): the results are the same, bit for bit, at
    /// any thread count.
    #[default]
    Cpu,
    /// burn's wgpu backend on the adapter wgpu picks (a build with the `learn-wgpu`
    /// feature). Its outputs agree with the CPU's to within float rounding, not bit for
    /// bit, so a run on it is not the CPU run's twin.
    Wgpu,
}

impl NetworkDevice {
    /// Both, in the order of their names.
    pub const ALL: [NetworkDevice; 2] = [NetworkDevice::Cpu, NetworkDevice::Wgpu];

    /// The name in TOML and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            NetworkDevice::Cpu => "cpu",
            NetworkDevice::Wgpu => "wgpu",
        }
    }

    /// The burn device: for wgpu, the runtime initialised once per process on the
    /// adapter wgpu picks; an error where the build has no wgpu backend or the machine
    /// no adapter.
    pub fn device(self) -> Result<Device, LearnError> {
        match self {
            NetworkDevice::Cpu => Ok(cpu_device()),
            NetworkDevice::Wgpu => wgpu_device(),
        }
    }
}

impl std::fmt::Display for NetworkDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for NetworkDevice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| format!("`{s}` is not a network device (cpu or wgpu)"))
    }
}

/// burn's CPU device, named explicitly: `Device::default()` would follow the
/// `BURN_DEVICE` environment variable and prefer any GPU backend compiled in.
pub(crate) fn cpu_device() -> Device {
    Device::flex()
}

#[cfg(feature = "learn-wgpu")]
fn wgpu_device() -> Result<Device, LearnError> {
    // burn's wgpu runtime is initialised once per process; later calls reuse it.
    static DEVICE: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    DEVICE
        .get_or_init(|| Device::wgpu_options().init().map_err(|e| format!("{e}")))
        .clone()
        .map_err(|e| LearnError::Backend(format!("no wgpu adapter for the networks: {e}")))
}

#[cfg(not(feature = "learn-wgpu"))]
fn wgpu_device() -> Result<Device, LearnError> {
    Err(LearnError::Backend(
        "this build has no wgpu backend for the networks: build with `--features learn-wgpu`"
            .into(),
    ))
}

/// The doubt classifier ready for inference (on the CPU unless moved with
/// [`DoubtClassifier::on`]).
#[derive(Debug)]
pub struct DoubtClassifier {
    weights: Weights,
    net: DoubtNet,
    device: Device,
    /// Where `device` is.
    on: NetworkDevice,
}

/// Hypotheses per network call: bounds the activations held at once.
const INFERENCE_BATCH: usize = 128;

impl DoubtClassifier {
    /// The classifier holding `weights`.
    pub fn new(weights: Weights) -> Result<Self, LearnError> {
        if weights.kind != ModelKind::ChpfDoubt {
            return Err(LearnError::Format(format!(
                "a `{}` model is not a doubt classifier",
                weights.kind.name()
            )));
        }
        let device = cpu_device();
        let net = DoubtNet::from_weights(&weights, &device)?;
        Ok(Self {
            weights,
            net,
            device,
            on: NetworkDevice::Cpu,
        })
    }

    /// Loads a doubt classifier for `mode` from `path`.
    pub fn load(path: &std::path::Path, mode: crate::session::Mode) -> Result<Self, LearnError> {
        Self::new(Weights::load(path, ModelKind::ChpfDoubt, mode)?)
    }

    /// The same classifier with its inference on `device` (itself where it is already
    /// there).
    pub fn on(self, device: NetworkDevice) -> Result<Self, LearnError> {
        if device == self.on {
            return Ok(self);
        }
        let on = device;
        let device = device.device()?;
        let net = DoubtNet::from_weights(&self.weights, &device)?;
        Ok(Self {
            weights: self.weights,
            net,
            device,
            on,
        })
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

/// The augmented autoencoder ready for inference (on the CPU unless moved with
/// [`Embedding::on`]): codes of crops, and how alike an observed crop's code is to its
/// hypothesis' rendering's.
#[derive(Debug)]
pub struct Embedding {
    weights: Weights,
    net: EmbedNet,
    device: Device,
    /// Where `device` is.
    on: NetworkDevice,
    sigma: f64,
}

impl Embedding {
    /// The autoencoder holding `weights`, with their likelihood width (an error if they
    /// have none: weights of an unfinished training run).
    pub fn new(weights: Weights) -> Result<Self, LearnError> {
        let sigma = weights.likelihood_sigma.ok_or_else(|| {
            LearnError::Format(
                "the embedding has no likelihood width (made by an unfinished training run?)"
                    .into(),
            )
        })?;
        Self::with_sigma(weights, sigma)
    }

    /// The autoencoder holding `weights`, with likelihood width `sigma`.
    pub fn with_sigma(weights: Weights, sigma: f64) -> Result<Self, LearnError> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(LearnError::Format(format!(
                "likelihood width {sigma} is not a positive number"
            )));
        }
        let device = cpu_device();
        let net = EmbedNet::from_weights(&weights, &device)?;
        Ok(Self {
            weights,
            net,
            device,
            on: NetworkDevice::Cpu,
            sigma,
        })
    }

    /// The same autoencoder with its inference on `device` (itself where it is already
    /// there).
    pub fn on(self, device: NetworkDevice) -> Result<Self, LearnError> {
        if device == self.on {
            return Ok(self);
        }
        let on = device;
        let device = device.device()?;
        let net = EmbedNet::from_weights(&self.weights, &device)?;
        Ok(Self {
            weights: self.weights,
            net,
            device,
            on,
            sigma: self.sigma,
        })
    }

    /// The likelihood of a cosine similarity `cos` of codes: `exp(−½ ((1 − cos) / σ)²)`.
    pub fn likelihood(&self, cos: f32) -> f64 {
        let d = (1.0 - f64::from(cos)) / self.sigma;
        (-0.5 * d * d).exp()
    }

    /// The likelihood width σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Loads an embedding for `mode` from `path`.
    pub fn load(path: &std::path::Path, mode: crate::session::Mode) -> Result<Self, LearnError> {
        let weights = Weights::load(path, ModelKind::Embedding, mode)?;
        Self::new(weights).map_err(|e| LearnError::Weights {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Its weights.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Its architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.weights.architecture
    }

    /// The codes of `n` crops `[n, INPUT_CHANNELS, side, side]` (flattened), each
    /// `code_len` values, in a row.
    pub fn codes(&self, images: &[f32]) -> Result<Vec<f32>, LearnError> {
        let side = self.weights.architecture.side_px as usize;
        let image = INPUT_CHANNELS * side * side;
        if !images.len().is_multiple_of(image) {
            return Err(LearnError::Format(format!(
                "{} values are not whole crops of {image}",
                images.len()
            )));
        }
        let n = images.len() / image;
        let mut out = Vec::with_capacity(n * self.weights.architecture.code_len);
        for start in (0..n).step_by(INFERENCE_BATCH) {
            let m = INFERENCE_BATCH.min(n - start);
            let x = Tensor::<4>::from_data(
                TensorData::new(
                    images[start * image..(start + m) * image].to_vec(),
                    [m, INPUT_CHANNELS, side, side],
                ),
                &self.device,
            );
            let codes = self
                .net
                .encode(x)
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| LearnError::Backend(format!("{e:?}")))?;
            out.extend(codes);
        }
        Ok(out)
    }

    /// The cosine similarity of the observed crop's code with the rendered crop's, for
    /// every pair of `batch`; −1 (the least alike) for hypotheses without a crop, of
    /// which nothing is seen.
    pub fn similarity(&self, batch: &InputBatch) -> Result<Vec<f32>, LearnError> {
        let n = batch.has_crop.len();
        let observed = self.codes(&batch.observed)?;
        let rendered = self.codes(&batch.rendered)?;
        let len = self.weights.architecture.code_len;
        if observed.len() != n * len || rendered.len() != n * len {
            return Err(LearnError::Format(format!(
                "an input batch of {n} pairs gave {} and {} code values where {} each are needed",
                observed.len(),
                rendered.len(),
                n * len
            )));
        }
        Ok((0..n)
            .map(|i| {
                if !batch.has_crop[i] {
                    return -1.0;
                }
                let a = &observed[i * len..(i + 1) * len];
                let b = &rendered[i * len..(i + 1) * len];
                cosine(a, b)
            })
            .collect())
    }
}

/// The cosine of the angle between `a` and `b`; 0 when either is zero. A NaN in either
/// passes on.
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (f64::from(x), f64::from(y));
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa == 0.0 || bb == 0.0 {
        return 0.0;
    }
    (ab / (aa.sqrt() * bb.sqrt())) as f32
}

/// The weights compiled in as `name` from `bytes`, checked to be a `kind` model for
/// `mode`.
fn shipped_weights(
    bytes: &[u8],
    name: &str,
    kind: ModelKind,
    mode: crate::session::Mode,
) -> Result<Weights, LearnError> {
    let weights = Weights::from_bytes(bytes, std::path::Path::new(name))?;
    if weights.kind != kind || weights.mode != mode {
        return Err(LearnError::Weights {
            path: name.into(),
            message: format!("it is not the {} model of its mode", kind.name()),
        });
    }
    Ok(weights)
}

/// The doubt classifier shipped for `mode` (`assets/chpf-doubt-MODE.bsw`, compiled in).
pub fn shipped_doubt_classifier(mode: crate::session::Mode) -> Result<DoubtClassifier, LearnError> {
    let (bytes, name): (&[u8], &str) = match mode {
        crate::session::Mode::Rgbd => (SHIPPED_RGBD, "assets/chpf-doubt-rgbd.bsw"),
        crate::session::Mode::Rgb => (SHIPPED_RGB, "assets/chpf-doubt-rgb.bsw"),
    };
    DoubtClassifier::new(shipped_weights(bytes, name, ModelKind::ChpfDoubt, mode)?)
}

/// The embedding shipped for `mode` (`assets/embedding-MODE.bsw`, compiled in).
pub fn shipped_embedding(mode: crate::session::Mode) -> Result<Embedding, LearnError> {
    let (bytes, name): (&[u8], &str) = match mode {
        crate::session::Mode::Rgbd => (SHIPPED_EMBEDDING_RGBD, "assets/embedding-rgbd.bsw"),
        crate::session::Mode::Rgb => (SHIPPED_EMBEDDING_RGB, "assets/embedding-rgb.bsw"),
    };
    Embedding::new(shipped_weights(bytes, name, ModelKind::Embedding, mode)?)
}

/// The shipped RGB-D embedding's file.
const SHIPPED_EMBEDDING_RGBD: &[u8] = include_bytes!("../../assets/embedding-rgbd.bsw");
/// The shipped RGB embedding's file.
const SHIPPED_EMBEDDING_RGB: &[u8] = include_bytes!("../../assets/embedding-rgb.bsw");

/// The shipped RGB-D classifier's file (see `assets/README.md`).
const SHIPPED_RGBD: &[u8] = include_bytes!("../../assets/chpf-doubt-rgbd.bsw");
/// The shipped RGB classifier's file.
const SHIPPED_RGB: &[u8] = include_bytes!("../../assets/chpf-doubt-rgb.bsw");
