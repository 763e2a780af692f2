//! The counter-hypothetical classifier of §3.4.2: one convolutional encoder applied with
//! shared weights to the observed crop and to the hypothesis' rendering in the same crop
//! ("duplicates of the encoder network"), the two embeddings through three fully
//! connected layers to one logit, whose sigmoid is the doubt `C`.
//!
//! The encoder keeps a coarse spatial layout (its last feature map, flattened, is the
//! embedding), so that the head can compare *where* the observation and the rendering
//! agree; the head sees both embeddings and their element-wise product.
//!
//! The same encoder and head, on one depth crop with a link's one-hot code and ending in
//! three logits, are the learned unary of §5.3 ([`super::unary`]).
//!
//! Parameters are plain burn `Param`s initialised from our own seeded generator (not the
//! backend's global one), so that a model is a function of its seed, and they move to and
//! from [`Weights`](super::Weights) by name.

use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::module::{conv2d, linear};
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::weights::{NamedTensor, Weights};
use super::{LearnError, ModelKind};

/// The shape of a [`DoubtNet`]: crop side, encoder channels and head widths.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Side of the input crops, pixels (a multiple of `2^layers`).
    pub side_px: u32,
    /// Channels of each input image.
    pub input_channels: usize,
    /// Output channels of each 3×3, stride-2 convolution of the encoder.
    pub encoder_channels: Vec<usize>,
    /// Widths of the head's two hidden fully connected layers (the third gives the logit).
    pub hidden: [usize; 2],
    /// Length of the augmented autoencoder's code (the embedding likelihood's); the doubt
    /// classifier does not use it. Left out of files where it is the default, so that
    /// a doubt classifier's file reads as before.
    #[serde(
        default = "default_code_len",
        skip_serializing_if = "is_default_code_len"
    )]
    pub code_len: usize,
    /// The learned unary's links (the width of its link one-hot input); 0 for the other
    /// kinds, and then left out of files.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub links: usize,
    /// The learned unary's crop window, millimetres across at the hypothesis' depth; 0 for
    /// the other kinds, and then left out of files.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub window_mm: u32,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_zero_u32(n: &u32) -> bool {
    *n == 0
}

fn default_code_len() -> usize {
    128
}

fn is_default_code_len(n: &usize) -> bool {
    *n == default_code_len()
}

impl Default for Architecture {
    fn default() -> Self {
        Self {
            side_px: 32,
            input_channels: super::INPUT_CHANNELS,
            encoder_channels: vec![16, 32, 32],
            hidden: [128, 64],
            code_len: default_code_len(),
            links: 0,
            window_mm: 0,
        }
    }
}

impl Architecture {
    /// Side of the encoder's last feature map.
    pub fn embedding_side(&self) -> usize {
        let mut s = self.side_px as usize;
        for _ in &self.encoder_channels {
            s = s.div_ceil(2);
        }
        s
    }

    /// Length of one embedding.
    pub fn embedding_len(&self) -> usize {
        let side = self.embedding_side();
        self.encoder_channels.last().copied().unwrap_or(0) * side * side
    }

    /// The name and shape of every parameter of a `kind` model, in order.
    pub fn parameter_shapes_of(&self, kind: ModelKind) -> Vec<(String, Vec<usize>)> {
        match kind {
            ModelKind::ChpfDoubt => self.parameter_shapes(),
            ModelKind::Embedding => super::embed::parameter_shapes(self),
            ModelKind::DnbpUnary => self.trunk_shapes(
                self.embedding_len() + super::unary::extra_inputs(self.links),
                super::unary::HEADS,
            ),
        }
    }

    /// The name and shape of every parameter of the doubt classifier, in order.
    pub fn parameter_shapes(&self) -> Vec<(String, Vec<usize>)> {
        self.trunk_shapes(3 * self.embedding_len(), 1)
    }

    /// The encoder's parameters, then a three-layer head from `head_in` inputs to
    /// `outputs` logits.
    fn trunk_shapes(&self, head_in: usize, outputs: usize) -> Vec<(String, Vec<usize>)> {
        let mut shapes = Vec::new();
        let mut c_in = self.input_channels;
        for (i, &c_out) in self.encoder_channels.iter().enumerate() {
            shapes.push((format!("encoder.{i}.weight"), vec![c_out, c_in, 3, 3]));
            shapes.push((format!("encoder.{i}.bias"), vec![c_out]));
            c_in = c_out;
        }
        let widths = [head_in, self.hidden[0], self.hidden[1], outputs];
        for i in 0..3 {
            shapes.push((format!("head.{i}.weight"), vec![widths[i], widths[i + 1]]));
            shapes.push((format!("head.{i}.bias"), vec![widths[i + 1]]));
        }
        shapes
    }

    /// A check that the shape makes sense for a doubt classifier or an embedding.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_for(ModelKind::ChpfDoubt)
    }

    /// A check that the shape makes sense for a `kind` model.
    pub fn validate_for(&self, kind: ModelKind) -> Result<(), String> {
        if self.encoder_channels.is_empty() {
            return Err("the encoder needs at least one layer".into());
        }
        let channels = match kind {
            ModelKind::DnbpUnary => super::unary::UNARY_CHANNELS,
            _ => super::INPUT_CHANNELS,
        };
        if self.input_channels != channels {
            return Err(format!(
                "{} input channels where the crops have {channels}",
                self.input_channels,
            ));
        }
        if kind == ModelKind::DnbpUnary && (self.links == 0 || self.window_mm == 0) {
            return Err("a learned unary needs its links and its crop window".into());
        }
        if self.side_px < 4 || self.side_px > 512 {
            return Err(format!("crop side {} px is outside 4..=512", self.side_px));
        }
        if self.hidden.contains(&0) || self.encoder_channels.contains(&0) {
            return Err("a layer has no units".into());
        }
        Ok(())
    }
}

/// The classifier's parameters as a burn module (train it on an autodiff device).
#[derive(Module, Debug)]
pub struct DoubtNet {
    encoder_weights: Vec<Param<Tensor<4>>>,
    encoder_biases: Vec<Param<Tensor<1>>>,
    head_weights: Vec<Param<Tensor<2>>>,
    head_biases: Vec<Param<Tensor<1>>>,
}

impl DoubtNet {
    /// A freshly initialised network (He-uniform weights, zero biases) from `seed`.
    pub fn init(architecture: &Architecture, seed: u64, device: &Device) -> Self {
        Self::init_of(ModelKind::ChpfDoubt, architecture, seed, device)
    }

    /// A freshly initialised `kind` network (a doubt classifier or a unary).
    pub fn init_of(
        kind: ModelKind,
        architecture: &Architecture,
        seed: u64,
        device: &Device,
    ) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6E65_745F_696E_6974);
        let tensors = architecture
            .parameter_shapes_of(kind)
            .into_iter()
            .map(|(name, shape)| {
                let len: usize = shape.iter().product();
                let values = if name.ends_with(".bias") {
                    vec![0.0; len]
                } else {
                    let fan_in: usize = shape[1..].iter().product::<usize>().max(1);
                    // Head weights are [in, out]: their fan-in is the first dimension.
                    let fan_in = if shape.len() == 2 { shape[0] } else { fan_in };
                    let k = (6.0 / fan_in as f32).sqrt();
                    (0..len).map(|_| rng.random_range(-k..k)).collect()
                };
                NamedTensor {
                    name,
                    shape,
                    values,
                }
            })
            .collect();
        let weights = Weights {
            kind,
            tensors,
            ..Weights::empty(architecture.clone())
        };
        // The tensors were made for this architecture: loading cannot fail.
        Self::from_weights_unchecked(&weights, device)
    }

    /// The network holding `weights`, which must match their architecture.
    pub fn from_weights(weights: &Weights, device: &Device) -> Result<Self, LearnError> {
        if weights.kind == ModelKind::Embedding {
            return Err(LearnError::Format(format!(
                "a `{}` model is not a doubt classifier or a unary",
                weights.kind.name()
            )));
        }
        weights.check_shapes().map_err(LearnError::Format)?;
        Ok(Self::from_weights_unchecked(weights, device))
    }

    fn from_weights_unchecked(weights: &Weights, device: &Device) -> Self {
        let mut net = DoubtNet {
            encoder_weights: Vec::new(),
            encoder_biases: Vec::new(),
            head_weights: Vec::new(),
            head_biases: Vec::new(),
        };
        for t in &weights.tensors {
            let data = TensorData::new(t.values.clone(), t.shape.clone());
            let is_bias = t.name.ends_with(".bias");
            if t.name.starts_with("encoder.") {
                if is_bias {
                    net.encoder_biases
                        .push(Param::from_tensor(Tensor::from_data(data, device)));
                } else {
                    net.encoder_weights
                        .push(Param::from_tensor(Tensor::from_data(data, device)));
                }
            } else if is_bias {
                net.head_biases
                    .push(Param::from_tensor(Tensor::from_data(data, device)));
            } else {
                net.head_weights
                    .push(Param::from_tensor(Tensor::from_data(data, device)));
            }
        }
        net
    }

    /// The parameters as named tensors, in [`Architecture::parameter_shapes`] order.
    pub fn tensors(&self, architecture: &Architecture) -> Result<Vec<NamedTensor>, LearnError> {
        self.tensors_of(ModelKind::ChpfDoubt, architecture)
    }

    /// The parameters of a `kind` network as named tensors, in
    /// [`Architecture::parameter_shapes_of`] order.
    pub fn tensors_of(
        &self,
        kind: ModelKind,
        architecture: &Architecture,
    ) -> Result<Vec<NamedTensor>, LearnError> {
        let mut values: Vec<Vec<f32>> = Vec::new();
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            values.push(param_values(w)?);
            values.push(param_values(b)?);
        }
        for (w, b) in self.head_weights.iter().zip(&self.head_biases) {
            values.push(param_values(w)?);
            values.push(param_values(b)?);
        }
        Ok(named(architecture.parameter_shapes_of(kind), values))
    }

    /// The gradient of every parameter in `grads`, in [`Architecture::parameter_shapes`]
    /// order (zeros for a parameter the loss does not reach).
    pub fn gradients(&self, grads: &Gradients) -> Result<Vec<Vec<f32>>, LearnError> {
        let mut out = Vec::new();
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            out.push(param_gradient(w, grads)?);
            out.push(param_gradient(b, grads)?);
        }
        for (w, b) in self.head_weights.iter().zip(&self.head_biases) {
            out.push(param_gradient(w, grads)?);
            out.push(param_gradient(b, grads)?);
        }
        Ok(out)
    }

    /// Embeddings `[n, E]` of `n` images `[n, channels, side, side]`.
    pub fn encode(&self, images: Tensor<4>) -> Tensor<2> {
        let options = ConvOptions::new([2, 2], [1, 1], [1, 1], 1);
        let mut h = images;
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            h = relu(conv2d(h, w.val(), Some(b.val()), options.clone()));
        }
        let [n, c, y, x] = h.dims();
        h.reshape([n, c * y * x])
    }

    /// Logits `[n, 1]` of the doubt of `n` (observation, rendering) pairs, each
    /// `[n, channels, side, side]`; `C = sigmoid(logit)`.
    pub fn logits(&self, observed: Tensor<4>, rendered: Tensor<4>) -> Tensor<2> {
        let n = observed.dims()[0];
        // One pass of the shared encoder over both halves.
        let both = self.encode(Tensor::cat(vec![observed, rendered], 0));
        let e = both.dims()[1];
        let eo = both.clone().slice([0..n, 0..e]);
        let eh = both.slice([n..2 * n, 0..e]);
        self.head(Tensor::cat(vec![eo.clone(), eh.clone(), eo * eh], 1))
    }

    /// The learned unary's logits `[n, 3]` (likelihood, doubt, ambiguity) of `n` depth
    /// crops `[n, 2, side, side]` with their extra inputs `[n, links + 1]` (see
    /// [`super::unary`]).
    pub fn unary_logits(&self, crops: Tensor<4>, extras: Tensor<2>) -> Tensor<2> {
        self.head(Tensor::cat(vec![self.encode(crops), extras], 1))
    }

    /// The three fully connected layers (ReLU between them).
    fn head(&self, mut h: Tensor<2>) -> Tensor<2> {
        let layers = self.head_weights.len();
        for (i, (w, b)) in self.head_weights.iter().zip(&self.head_biases).enumerate() {
            h = linear(h, w.val(), Some(b.val()));
            if i + 1 < layers {
                h = relu(h);
            }
        }
        h
    }
}

/// The values of a parameter, row-major.
pub(crate) fn param_values<const D: usize>(p: &Param<Tensor<D>>) -> Result<Vec<f32>, LearnError> {
    p.val()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Backend(format!("{e:?}")))
}

/// The gradient of a parameter in `grads`: zeros where the loss does not reach it.
pub(crate) fn param_gradient<const D: usize>(
    p: &Param<Tensor<D>>,
    grads: &Gradients,
) -> Result<Vec<f32>, LearnError> {
    let t = p.val();
    match t.grad(grads) {
        Some(g) => g
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| LearnError::Backend(format!("{e:?}"))),
        None => Ok(vec![0.0; t.shape().num_elements()]),
    }
}

/// `values` named and shaped by `shapes`, in order.
pub(crate) fn named(shapes: Vec<(String, Vec<usize>)>, values: Vec<Vec<f32>>) -> Vec<NamedTensor> {
    shapes
        .into_iter()
        .zip(values)
        .map(|((name, shape), values)| NamedTensor {
            name,
            shape,
            values,
        })
        .collect()
}
