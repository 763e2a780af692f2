//! The embedding of PoseRBPF's likelihood: an augmented autoencoder (Sundermeyer et al.,
//! as PoseRBPF trains it) whose code of a crop says what object view the crop shows,
//! whatever hides or surrounds it.
//!
//! The encoder is the doubt classifier's ([`super::DoubtNet`]): 3×3 stride-2
//! convolutions, then one fully connected layer to a code of
//! [`Architecture::code_len`] values. The decoder mirrors it: a fully connected layer
//! back to the last feature map, then 4×4 stride-2 transposed convolutions up to the
//! crop. It learns to map an *observed* crop of the object at its true pose (occluders,
//! clutter, lighting, depth noise, as the training pairs make them) to the *rendered*
//! crop of the same pose (mask, shading, relative depth: [`super::input`]), with a mean
//! squared error. What reaches the code is then what the rendering shows, and the
//! cosine similarity of two codes compares views rather than pixels.
//!
//! Parameters are plain burn `Param`s, initialised from our own seeded generator and
//! moved to and from [`Weights`] by name, as the doubt classifier's.

use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::module::{conv_transpose2d, conv2d, linear};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::net::{named, param_gradient, param_values};
use super::weights::{NamedTensor, Weights};
use super::{Architecture, LearnError, ModelKind};

/// The name and shape of every parameter of an autoencoder of `architecture`, in order:
/// the encoder's convolutions, the code layer, the expanding layer, the decoder's
/// transposed convolutions.
pub(crate) fn parameter_shapes(architecture: &Architecture) -> Vec<(String, Vec<usize>)> {
    let mut shapes = Vec::new();
    let mut c_in = architecture.input_channels;
    for (i, &c_out) in architecture.encoder_channels.iter().enumerate() {
        shapes.push((format!("encoder.{i}.weight"), vec![c_out, c_in, 3, 3]));
        shapes.push((format!("encoder.{i}.bias"), vec![c_out]));
        c_in = c_out;
    }
    let e = architecture.embedding_len();
    let code = architecture.code_len;
    shapes.push(("code.weight".into(), vec![e, code]));
    shapes.push(("code.bias".into(), vec![code]));
    shapes.push(("expand.weight".into(), vec![code, e]));
    shapes.push(("expand.bias".into(), vec![e]));
    // Back through the encoder's channels: the last layer gives the input's channels.
    let channels = &architecture.encoder_channels;
    for i in 0..channels.len() {
        let from = channels[channels.len() - 1 - i];
        let to = if i + 1 == channels.len() {
            architecture.input_channels
        } else {
            channels[channels.len() - 2 - i]
        };
        shapes.push((format!("decoder.{i}.weight"), vec![from, to, 4, 4]));
        shapes.push((format!("decoder.{i}.bias"), vec![to]));
    }
    shapes
}

/// A check that an autoencoder of `architecture` reconstructs crops of its own size.
pub(crate) fn validate(architecture: &Architecture) -> Result<(), String> {
    architecture.validate()?;
    let step = 1usize << architecture.encoder_channels.len().min(16);
    if !(architecture.side_px as usize).is_multiple_of(step) {
        return Err(format!(
            "the autoencoder needs a crop side that is a multiple of {step} (2 to the number of encoder layers); it is {} px",
            architecture.side_px
        ));
    }
    if architecture.code_len == 0 {
        return Err("the code has no values".into());
    }
    Ok(())
}

/// The autoencoder's parameters as a burn module (train it on an autodiff device).
#[derive(Module, Debug)]
pub struct EmbedNet {
    encoder_weights: Vec<Param<Tensor<4>>>,
    encoder_biases: Vec<Param<Tensor<1>>>,
    linear_weights: Vec<Param<Tensor<2>>>,
    linear_biases: Vec<Param<Tensor<1>>>,
    decoder_weights: Vec<Param<Tensor<4>>>,
    decoder_biases: Vec<Param<Tensor<1>>>,
}

impl EmbedNet {
    /// A freshly initialised autoencoder (He-uniform weights, zero biases) from `seed`;
    /// an error if `architecture` cannot reconstruct its crops.
    pub fn init(
        architecture: &Architecture,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnError> {
        validate(architecture).map_err(LearnError::Spec)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6165_5F69_6E69_7421);
        let tensors = parameter_shapes(architecture)
            .into_iter()
            .map(|(name, shape)| {
                let len: usize = shape.iter().product();
                let values = if name.ends_with(".bias") {
                    vec![0.0; len]
                } else {
                    let fan_in = match shape.len() {
                        // [in, out]
                        2 => shape[0],
                        // A transposed convolution [in, out, 4, 4] at stride 2: each
                        // output sees a quarter of the kernel's taps.
                        _ if name.starts_with("decoder.") => shape[0] * 4,
                        _ => shape[1..].iter().product(),
                    }
                    .max(1);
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
            kind: ModelKind::Embedding,
            tensors,
            ..Weights::empty(architecture.clone())
        };
        // The tensors were made for this architecture: loading cannot fail.
        Ok(Self::from_weights_unchecked(&weights, device))
    }

    /// The autoencoder holding `weights`, which must be an embedding's and match their
    /// architecture.
    pub fn from_weights(weights: &Weights, device: &Device) -> Result<Self, LearnError> {
        if weights.kind != ModelKind::Embedding {
            return Err(LearnError::Format(format!(
                "a `{}` model is not an embedding",
                weights.kind.name()
            )));
        }
        validate(&weights.architecture).map_err(LearnError::Format)?;
        weights.check_shapes().map_err(LearnError::Format)?;
        Ok(Self::from_weights_unchecked(weights, device))
    }

    fn from_weights_unchecked(weights: &Weights, device: &Device) -> Self {
        let mut net = EmbedNet {
            encoder_weights: Vec::new(),
            encoder_biases: Vec::new(),
            linear_weights: Vec::new(),
            linear_biases: Vec::new(),
            decoder_weights: Vec::new(),
            decoder_biases: Vec::new(),
        };
        for t in &weights.tensors {
            let data = || TensorData::new(t.values.clone(), t.shape.clone());
            let bias = t.name.ends_with(".bias");
            let part = t.name.split('.').next().unwrap_or_default();
            match (part, bias) {
                ("encoder", false) => net
                    .encoder_weights
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
                ("encoder", true) => net
                    .encoder_biases
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
                ("decoder", false) => net
                    .decoder_weights
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
                ("decoder", true) => net
                    .decoder_biases
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
                (_, false) => net
                    .linear_weights
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
                (_, true) => net
                    .linear_biases
                    .push(Param::from_tensor(Tensor::from_data(data(), device))),
            }
        }
        net
    }

    /// The parameters as named tensors, in [`Architecture::parameter_shapes_of`] order.
    pub fn tensors(&self, architecture: &Architecture) -> Result<Vec<NamedTensor>, LearnError> {
        let mut values: Vec<Vec<f32>> = Vec::new();
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            values.push(param_values(w)?);
            values.push(param_values(b)?);
        }
        for (w, b) in self.linear_weights.iter().zip(&self.linear_biases) {
            values.push(param_values(w)?);
            values.push(param_values(b)?);
        }
        for (w, b) in self.decoder_weights.iter().zip(&self.decoder_biases) {
            values.push(param_values(w)?);
            values.push(param_values(b)?);
        }
        Ok(named(parameter_shapes(architecture), values))
    }

    /// The gradient of every parameter in `grads`, in
    /// [`Architecture::parameter_shapes_of`] order (zeros for a parameter the loss does
    /// not reach).
    pub fn gradients(&self, grads: &Gradients) -> Result<Vec<Vec<f32>>, LearnError> {
        let mut out = Vec::new();
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            out.push(param_gradient(w, grads)?);
            out.push(param_gradient(b, grads)?);
        }
        for (w, b) in self.linear_weights.iter().zip(&self.linear_biases) {
            out.push(param_gradient(w, grads)?);
            out.push(param_gradient(b, grads)?);
        }
        for (w, b) in self.decoder_weights.iter().zip(&self.decoder_biases) {
            out.push(param_gradient(w, grads)?);
            out.push(param_gradient(b, grads)?);
        }
        Ok(out)
    }

    /// Codes `[n, code_len]` of `n` crops `[n, channels, side, side]`.
    pub fn encode(&self, images: Tensor<4>) -> Tensor<2> {
        let options = ConvOptions::new([2, 2], [1, 1], [1, 1], 1);
        let mut h = images;
        for (w, b) in self.encoder_weights.iter().zip(&self.encoder_biases) {
            h = relu(conv2d(h, w.val(), Some(b.val()), options.clone()));
        }
        let [n, c, y, x] = h.dims();
        let h = h.reshape([n, c * y * x]);
        linear(
            h,
            self.linear_weights[0].val(),
            Some(self.linear_biases[0].val()),
        )
    }

    /// The reconstructions `[n, channels, side, side]` of codes `[n, code_len]`.
    pub fn decode(&self, codes: Tensor<2>) -> Tensor<4> {
        let n = codes.dims()[0];
        let h = relu(linear(
            codes,
            self.linear_weights[1].val(),
            Some(self.linear_biases[1].val()),
        ));
        // The encoder's last feature map: its channels are the first decoder layer's
        // input, and it is square.
        let e = h.dims()[1];
        let c = self.decoder_weights[0].val().dims()[0].max(1);
        let s = ((e / c) as f64).sqrt().round() as usize;
        let mut h = h.reshape([n, c, s, s]);
        let options = ConvTransposeOptions::new([2, 2], [1, 1], [0, 0], [1, 1], 1);
        let layers = self.decoder_weights.len();
        for (i, (w, b)) in self
            .decoder_weights
            .iter()
            .zip(&self.decoder_biases)
            .enumerate()
        {
            h = conv_transpose2d(h, w.val(), Some(b.val()), options.clone());
            if i + 1 < layers {
                h = relu(h);
            }
        }
        h
    }
}
