//! Training the learned models on a stream of fresh pairs with Adam, a fixed validation
//! set, checkpoints from which a run resumes exactly, and the card that says how the
//! weights were made:
//!
//! - the doubt classifier: binary cross-entropy of its doubt against the pairs' labels;
//!   validated by the AUROC of `C` (negatives against positives);
//! - the embedding: the augmented autoencoder's mean squared error between its
//!   reconstruction of the observed crop at the true pose and the rendering of that pose
//!   (a stream of positives only); validated by its reconstruction error on the
//!   validation set's positives and by the AUROC of `1 − cos` between the observed and
//!   the rendered crop's codes over the whole set (how well the embedding likelihood
//!   tells negatives from positives).
//!
//! Step `s` trains on pairs `s·batch … (s+1)·batch − 1` of the training stream, so a
//! run is a function of its [`TrainSpec`] (and, through the tensor backend's reductions,
//! of the thread count: the tests train at one thread). Adam is our own few lines on the
//! parameters' values, so that its moments live in the checkpoint beside them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::activation::log_sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::data::{Pair, PairGenerator, PairSpec, PositiveBand, ShapeSet};
use super::input::{CropInputs, INPUT_CHANNELS, InputBatch};
use super::{
    Architecture, DoubtClassifier, DoubtNet, EmbedNet, Embedding, LearnError, ModelKind,
    NamedTensor, Weights,
};
use crate::session::Mode;

/// What to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSpec {
    /// The model.
    pub kind: ModelKind,
    /// The observation it reads.
    pub mode: Mode,
    /// Seed of the initial weights and of the training stream.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: usize,
    /// Pairs per step.
    pub batch: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// The network's shape.
    pub architecture: Architecture,
    /// The shapes the pairs are drawn from.
    pub shapes: ShapeSet,
    /// Mesh files added to the shapes.
    pub mesh_files: Vec<PathBuf>,
    /// Side of the observed windows, pixels.
    pub frame_px: u32,
    /// How far from the truth the doubt classifier's positives may be (its training and
    /// validation pairs alike).
    pub positive: PositiveBand,
    /// Pairs of the validation set (seed `seed + 1_000_003`, the same shapes).
    pub validation_pairs: usize,
    /// Steps between validations (and log lines).
    pub validate_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Weights to start from instead of a fresh initialisation: fine-tuning, e.g. the
    /// shipped object-agnostic model on one object's mesh (`shapes = "files"`). Their
    /// kind, modality and architecture must be this run's.
    pub init: Option<PathBuf>,
}

impl Default for TrainSpec {
    fn default() -> Self {
        Self {
            kind: ModelKind::ChpfDoubt,
            mode: Mode::Rgbd,
            seed: 1,
            steps: 3000,
            batch: 64,
            learning_rate: 1e-3,
            architecture: Architecture::default(),
            shapes: ShapeSet::Training,
            mesh_files: Vec::new(),
            frame_px: 64,
            positive: PositiveBand::default(),
            validation_pairs: 1000,
            validate_every: 100,
            checkpoint_every: 250,
            init: None,
        }
    }
}

impl TrainSpec {
    /// The stream of training pairs (for the embedding, positives only: it learns from
    /// the truth).
    pub fn training_pairs(&self) -> PairSpec {
        PairSpec {
            seed: self.seed,
            mode: self.mode,
            shapes: self.shapes,
            mesh_files: self.mesh_files.clone(),
            frame_px: self.frame_px,
            positive: self.positive,
            negatives: match self.kind {
                ModelKind::ChpfDoubt | ModelKind::DnbpUnary => PairSpec::default().negatives,
                ModelKind::Embedding => 0.0,
            },
            ..PairSpec::default()
        }
    }

    /// The validation pairs: another seed, the same shapes, half of them negatives.
    pub fn validation_spec(&self) -> PairSpec {
        PairSpec {
            seed: self.seed.wrapping_add(1_000_003),
            negatives: PairSpec::default().negatives,
            ..self.training_pairs()
        }
    }

    fn validate(&self) -> Result<(), LearnError> {
        if self.kind == ModelKind::DnbpUnary {
            return Err(LearnError::Spec(
                "the learned unary trains on labelled robot frames: `learn::unary::train`".into(),
            ));
        }
        self.architecture.validate().map_err(LearnError::Spec)?;
        self.positive.validate()?;
        if self.kind == ModelKind::Embedding && self.positive != PositiveBand::default() {
            return Err(LearnError::Spec(
                "the positives' band labels the doubt classifier's pairs; the embedding learns from the truth alone".into(),
            ));
        }
        if self.kind == ModelKind::Embedding {
            super::embed::validate(&self.architecture).map_err(LearnError::Spec)?;
        }
        if self.batch == 0 || self.steps == 0 {
            return Err(LearnError::Spec(
                "--steps and --batch must be at least 1".into(),
            ));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(LearnError::Spec(format!(
                "learning rate {} is not a positive number",
                self.learning_rate
            )));
        }
        Ok(())
    }
}

/// One log line of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogPoint {
    /// Steps done.
    pub step: usize,
    /// Mean training loss over the steps since the last line.
    pub train_loss: f64,
    /// Validation loss (the doubt classifier: mean binary cross-entropy; the embedding:
    /// mean squared reconstruction error on the positives).
    pub validation_loss: f64,
    /// Validation AUROC, negatives against positives, of `C` (the doubt classifier) or
    /// of `1 − cos` between the codes (the embedding).
    pub validation_auroc: f64,
}

/// What a weights file's card says: how the weights were made and how good they are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Card {
    /// The weights file's name.
    pub weights: String,
    /// The command that made them.
    pub command: String,
    /// What was trained.
    pub spec: TrainSpec,
    /// The training pairs.
    pub training_pairs: PairSpec,
    /// The validation pairs.
    pub validation_pairs: PairSpec,
    /// The log, one point per validation.
    pub log: Vec<LogPoint>,
    /// The final validation figures.
    pub validation_auroc: f64,
    /// The final validation loss.
    pub validation_loss: f64,
    /// An embedding's likelihood width (see [`Weights::likelihood_sigma`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub likelihood_sigma: Option<f64>,
    /// Threads of the training run.
    pub threads: usize,
    /// Wall-clock seconds of this run (not counting resumed-from parts).
    pub elapsed_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    spec: TrainSpec,
    step: usize,
    log: Vec<LogPoint>,
    losses_since_log: Vec<f64>,
}

/// Adam's moments and step count.
pub(crate) struct Adam {
    m: Vec<NamedTensor>,
    v: Vec<NamedTensor>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPSILON: f64 = 1e-8;

impl Adam {
    pub(crate) fn zeros_like(tensors: &[NamedTensor]) -> Self {
        let zeros = || {
            tensors
                .iter()
                .map(|t| NamedTensor {
                    values: vec![0.0; t.values.len()],
                    ..t.clone()
                })
                .collect::<Vec<_>>()
        };
        Self {
            m: zeros(),
            v: zeros(),
        }
    }

    /// One update of `params` with `grads`, at step `t ≥ 1`.
    pub(crate) fn step(
        &mut self,
        params: &mut [NamedTensor],
        grads: &[Vec<f32>],
        t: usize,
        lr: f64,
    ) {
        let c1 = 1.0 - BETA1.powi(t as i32);
        let c2 = 1.0 - BETA2.powi(t as i32);
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            for (((pk, &gk), mk), vk) in p
                .values
                .iter_mut()
                .zip(g)
                .zip(&mut m.values)
                .zip(&mut v.values)
            {
                let gk = f64::from(gk);
                let m_new = BETA1 * f64::from(*mk) + (1.0 - BETA1) * gk;
                let v_new = BETA2 * f64::from(*vk) + (1.0 - BETA2) * gk * gk;
                *mk = m_new as f32;
                *vk = v_new as f32;
                let update = lr * (m_new / c1) / ((v_new / c2).sqrt() + EPSILON);
                *pk = (f64::from(*pk) - update) as f32;
            }
        }
    }
}

/// The inputs and labels of pairs `range` of `generator` for `side`-pixel crops, made in
/// parallel (each pair depends only on its index).
pub fn batch_of(
    generator: &PairGenerator,
    range: std::ops::Range<u64>,
    side: u32,
) -> Result<(InputBatch, Vec<f32>, Vec<Pair>), LearnError> {
    let mode = generator.spec().mode;
    let made: Vec<(Pair, InputBatch)> = range
        .into_par_iter()
        .map(|i| {
            let pair = generator.pair(i)?;
            let inputs = CropInputs::new(&pair.mesh, side, mode)
                .build(&pair.frame, std::slice::from_ref(&pair.hypothesis))
                .map_err(|e| LearnError::Data(format!("pair {i}: {e}")))?;
            Ok((pair, inputs))
        })
        .collect::<Result<_, LearnError>>()?;
    let mut batch = InputBatch::default();
    let mut labels = Vec::with_capacity(made.len());
    let mut pairs = Vec::with_capacity(made.len());
    for (pair, inputs) in made {
        batch.observed.extend(inputs.observed);
        batch.rendered.extend(inputs.rendered);
        batch.has_crop.extend(inputs.has_crop);
        labels.push(pair.doubt_label());
        pairs.push(pair);
    }
    Ok((batch, labels, pairs))
}

/// The inputs of pairs `range` of `generator` at their *true* poses: the observed crop
/// (what the autoencoder reads) and the rendered crop (what it reconstructs), of the
/// positives only when `positives_only`.
pub fn truth_batch_of(
    generator: &PairGenerator,
    range: std::ops::Range<u64>,
    side: u32,
    positives_only: bool,
) -> Result<InputBatch, LearnError> {
    let mode = generator.spec().mode;
    let made: Vec<Option<InputBatch>> = range
        .into_par_iter()
        .map(|i| {
            let pair = generator.pair(i)?;
            if positives_only && pair.negative.is_some() {
                return Ok(None);
            }
            CropInputs::new(&pair.mesh, side, mode)
                .build(&pair.frame, std::slice::from_ref(&pair.truth))
                .map(Some)
                .map_err(|e| LearnError::Data(format!("pair {i}: {e}")))
        })
        .collect::<Result<_, LearnError>>()?;
    let mut batch = InputBatch::default();
    for inputs in made.into_iter().flatten() {
        batch.observed.extend(inputs.observed);
        batch.rendered.extend(inputs.rendered);
        batch.has_crop.extend(inputs.has_crop);
    }
    Ok(batch)
}

/// Mean squared error between reconstructions and targets `[n, c, s, s]`.
fn mse(reconstruction: Tensor<4>, target: Tensor<4>) -> Tensor<1> {
    let d = reconstruction - target;
    (d.clone() * d).mean()
}

/// Mean binary cross-entropy of logits against labels, and its tensor for backward.
fn bce(logits: Tensor<2>, labels: &[f32], device: &Device) -> Tensor<1> {
    let n = labels.len();
    let y = Tensor::<2>::from_data(TensorData::new(labels.to_vec(), [n, 1]), device);
    // −[y log σ(z) + (1 − y) log σ(−z)]
    let pos = log_sigmoid(logits.clone()) * y.clone();
    let neg = log_sigmoid(logits.neg()) * (y.neg() + 1.0);
    (pos + neg).neg().mean()
}

/// The area under the ROC curve of `scores` for `positives` (true) against the rest:
/// the probability that a random positive scores above a random negative, ties half.
pub fn auroc(scores: &[f64], positives: &[bool]) -> f64 {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Average ranks (1-based) over ties.
    let mut ranks = vec![0.0f64; scores.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && scores[order[j + 1]] == scores[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    let n_pos = positives.iter().filter(|&&p| p).count() as f64;
    let n_neg = positives.len() as f64 - n_pos;
    if n_pos == 0.0 || n_neg == 0.0 {
        return f64::NAN;
    }
    let rank_sum: f64 = ranks
        .iter()
        .zip(positives)
        .filter(|(_, p)| **p)
        .map(|(r, _)| r)
        .sum();
    (rank_sum - n_pos * (n_pos + 1.0) / 2.0) / (n_pos * n_neg)
}

/// Validation loss and AUROC of `weights` on `inputs`.
pub fn evaluate(
    weights: &Weights,
    inputs: &InputBatch,
    labels: &[f32],
) -> Result<(f64, f64), LearnError> {
    let classifier = DoubtClassifier::new(weights.clone())?;
    let logits = classifier.logits(inputs)?;
    let loss = logits
        .iter()
        .zip(labels)
        .map(|(&z, &y)| {
            let z = f64::from(z);
            // softplus(z) − y z, stably.
            z.max(0.0) + (-z.abs()).exp().ln_1p() - f64::from(y) * z
        })
        .sum::<f64>()
        / labels.len().max(1) as f64;
    let doubt = classifier.doubt(inputs)?;
    let scores: Vec<f64> = doubt.iter().map(|&c| f64::from(c)).collect();
    let negatives: Vec<bool> = labels.iter().map(|&y| y > 0.5).collect();
    Ok((loss, auroc(&scores, &negatives)))
}

/// Validation loss (mean squared reconstruction error on `truths`, the positives at
/// their true poses) and AUROC (of `1 − cos` between the codes of `inputs`' observed and
/// rendered crops, negatives against positives) of embedding `weights`.
pub fn evaluate_embedding(
    weights: &Weights,
    inputs: &InputBatch,
    labels: &[f32],
    truths: &InputBatch,
) -> Result<(f64, f64), LearnError> {
    let embedding = Embedding::with_sigma(weights.clone(), 1.0)?;
    let cos = embedding.similarity(inputs)?;
    let scores: Vec<f64> = cos.iter().map(|&c| 1.0 - f64::from(c)).collect();
    let negatives: Vec<bool> = labels.iter().map(|&y| y > 0.5).collect();
    let auroc = auroc(&scores, &negatives);
    let side = weights.architecture.side_px as usize;
    let image = INPUT_CHANNELS * side * side;
    let device = super::cpu_device();
    let net = EmbedNet::from_weights(weights, &device)?;
    let n = truths.has_crop.len();
    let (mut sum, mut count) = (0.0f64, 0usize);
    for start in (0..n).step_by(128) {
        let m = 128.min(n - start);
        let tensor = |v: &[f32]| -> Tensor<4> {
            Tensor::from_data(
                TensorData::new(
                    v[start * image..(start + m) * image].to_vec(),
                    [m, INPUT_CHANNELS, side, side],
                ),
                &device,
            )
        };
        let r = net.decode(net.encode(tensor(&truths.observed)));
        let loss = scalar(mse(r, tensor(&truths.rendered)))?;
        sum += f64::from(loss) * m as f64;
        count += m;
    }
    Ok((sum / count.max(1) as f64, auroc))
}

/// An embedding's likelihood width: the median of `1 − cos` over the positives of
/// `inputs` (at least 10⁻³).
pub fn likelihood_sigma(
    weights: &Weights,
    inputs: &InputBatch,
    labels: &[f32],
) -> Result<f64, LearnError> {
    let embedding = Embedding::with_sigma(weights.clone(), 1.0)?;
    let cos = embedding.similarity(inputs)?;
    let mut distance: Vec<f64> = cos
        .iter()
        .zip(labels)
        .zip(&inputs.has_crop)
        .filter(|((_, y), has)| **y < 0.5 && **has)
        .map(|((&c, _), _)| 1.0 - f64::from(c))
        .collect();
    if distance.is_empty() || distance.iter().any(|d| !d.is_finite()) {
        return Err(LearnError::Backend(
            "no finite similarity of a validation positive to calibrate the likelihood on".into(),
        ));
    }
    distance.sort_by(f64::total_cmp);
    let n = distance.len();
    let median = if n % 2 == 1 {
        distance[n / 2]
    } else {
        0.5 * (distance[n / 2 - 1] + distance[n / 2])
    };
    Ok(median.max(1e-3))
}

/// The one value of a loss tensor.
pub(crate) fn scalar(loss: Tensor<1>) -> Result<f32, LearnError> {
    Ok(loss
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Backend(format!("{e:?}")))?
        .first()
        .copied()
        .unwrap_or(f32::NAN))
}

/// Progress of a training run, handed to the caller, who answers whether to go on: a
/// `false` stops the run after writing a checkpoint ([`LearnError::Interrupted`]).
#[derive(Debug, Clone)]
pub enum Progress<'a> {
    /// Resuming from a checkpoint at this step.
    Resumed(usize),
    /// A validation point.
    Logged(&'a LogPoint),
    /// A checkpoint was written.
    Checkpoint(usize, &'a Path),
}

pub(crate) fn checkpoint_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".checkpoint");
    out.with_file_name(name)
}

/// The card's path beside a weights file: `NAME.json` for `NAME.bsw`.
pub fn card_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// Trains `spec`, writing the weights to `out` and the card beside them, and resuming
/// from `out`'s checkpoint when one of the same spec exists. `command` is recorded in
/// the card.
pub fn train(
    spec: &TrainSpec,
    out: &Path,
    command: &str,
    progress: &mut dyn FnMut(Progress<'_>) -> bool,
) -> Result<Card, LearnError> {
    spec.validate()?;
    let started = Instant::now();
    let side = spec.architecture.side_px;
    let image = INPUT_CHANNELS * (side * side) as usize;
    let generator = PairGenerator::new(spec.training_pairs())?;
    let validation = PairGenerator::new(spec.validation_spec())?;
    let (val_inputs, val_labels, _) = batch_of(&validation, 0..spec.validation_pairs as u64, side)?;
    let val_truths = match spec.kind {
        ModelKind::ChpfDoubt | ModelKind::DnbpUnary => InputBatch::default(),
        ModelKind::Embedding => {
            truth_batch_of(&validation, 0..spec.validation_pairs as u64, side, true)?
        }
    };
    let evaluate_weights = |weights: &Weights| match spec.kind {
        ModelKind::ChpfDoubt | ModelKind::DnbpUnary => evaluate(weights, &val_inputs, &val_labels),
        ModelKind::Embedding => evaluate_embedding(weights, &val_inputs, &val_labels, &val_truths),
    };

    let device = super::cpu_device().autodiff();
    let ckpt = checkpoint_dir(out);
    let resumed = resume::<CheckpointState>(&ckpt, spec.kind, spec.mode, |s| s.spec == *spec)?;
    let (mut params, mut adam, mut step, mut log, mut since) = match resumed {
        Some((params, adam, state)) => {
            let _ = progress(Progress::Resumed(state.step));
            (params, adam, state.step, state.log, state.losses_since_log)
        }
        None => {
            let params = match &spec.init {
                Some(path) => {
                    let start = Weights::load(path, spec.kind, spec.mode)?;
                    if start.architecture != spec.architecture {
                        return Err(LearnError::Weights {
                            path: path.clone(),
                            message: format!(
                                "its architecture {:?} is not this run's {:?} (--crop-px must match)",
                                start.architecture, spec.architecture
                            ),
                        });
                    }
                    start.tensors
                }
                None => match spec.kind {
                    ModelKind::ChpfDoubt | ModelKind::DnbpUnary => {
                        DoubtNet::init(&spec.architecture, spec.seed, &device)
                            .tensors(&spec.architecture)?
                    }
                    ModelKind::Embedding => EmbedNet::init(&spec.architecture, spec.seed, &device)?
                        .tensors(&spec.architecture)?,
                },
            };
            let adam = Adam::zeros_like(&params);
            (params, adam, 0, Vec::new(), Vec::new())
        }
    };
    let weights_of = |tensors: &[NamedTensor]| Weights {
        kind: spec.kind,
        mode: spec.mode,
        architecture: spec.architecture.clone(),
        tensors: tensors.to_vec(),
        likelihood_sigma: None,
        robot: None,
        point: None,
    };
    let checkpoint = |params: &[NamedTensor],
                      adam: &Adam,
                      step: usize,
                      log: &[LogPoint],
                      since: &[f64]|
     -> Result<(), LearnError> {
        save_checkpoint(
            &ckpt,
            &weights_of(params),
            adam,
            &CheckpointState {
                spec: spec.clone(),
                step,
                log: log.to_vec(),
                losses_since_log: since.to_vec(),
            },
        )
    };
    while step < spec.steps {
        let start = (step * spec.batch) as u64;
        let range = start..start + spec.batch as u64;
        let tensor = |v: &[f32]| -> Tensor<4> {
            let n = v.len() / image;
            Tensor::from_data(
                TensorData::new(
                    v.to_vec(),
                    [n, INPUT_CHANNELS, side as usize, side as usize],
                ),
                &device,
            )
        };
        let (loss_value, grad_values) = match spec.kind {
            ModelKind::ChpfDoubt | ModelKind::DnbpUnary => {
                let (inputs, labels, _) = batch_of(&generator, range, side)?;
                let net = DoubtNet::from_weights(&weights_of(&params), &device)?;
                debug_assert_eq!(inputs.observed.len(), labels.len() * image);
                let logits = net.logits(tensor(&inputs.observed), tensor(&inputs.rendered));
                let loss = bce(logits, &labels, &device);
                let value = scalar(loss.clone())?;
                check_loss(value, step)?;
                (value, net.gradients(&loss.backward())?)
            }
            ModelKind::Embedding => {
                let inputs = truth_batch_of(&generator, range, side, false)?;
                let net = EmbedNet::from_weights(&weights_of(&params), &device)?;
                let reconstruction = net.decode(net.encode(tensor(&inputs.observed)));
                let loss = mse(reconstruction, tensor(&inputs.rendered));
                let value = scalar(loss.clone())?;
                check_loss(value, step)?;
                (value, net.gradients(&loss.backward())?)
            }
        };
        step += 1;
        adam.step(&mut params, &grad_values, step, spec.learning_rate);
        since.push(f64::from(loss_value));
        if step % spec.validate_every.max(1) == 0 || step == spec.steps {
            let (validation_loss, validation_auroc) = evaluate_weights(&weights_of(&params))?;
            let point = LogPoint {
                step,
                train_loss: since.iter().sum::<f64>() / since.len().max(1) as f64,
                validation_loss,
                validation_auroc,
            };
            since.clear();
            let go_on = progress(Progress::Logged(&point));
            log.push(point);
            if !go_on && step < spec.steps {
                checkpoint(&params, &adam, step, &log, &since)?;
                return Err(LearnError::Interrupted {
                    step,
                    checkpoint: ckpt,
                });
            }
        }
        if step % spec.checkpoint_every.max(1) == 0 && step < spec.steps {
            checkpoint(&params, &adam, step, &log, &since)?;
            let _ = progress(Progress::Checkpoint(step, &ckpt));
        }
    }
    let mut weights = weights_of(&params);
    if spec.kind == ModelKind::Embedding {
        match likelihood_sigma(&weights, &val_inputs, &val_labels) {
            Ok(sigma) => weights.likelihood_sigma = Some(sigma),
            Err(e) => {
                // Keep the trained weights (without a width, which loading refuses).
                weights.save(out)?;
                return Err(LearnError::Spec(format!(
                    "the trained weights are in {}, but their likelihood width could not be set: {e}",
                    out.display()
                )));
            }
        }
    }
    weights.save(out)?;
    let last = log.last().cloned();
    let card = Card {
        weights: out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        command: command.to_string(),
        spec: spec.clone(),
        training_pairs: spec.training_pairs(),
        validation_pairs: spec.validation_spec(),
        log,
        validation_auroc: last.as_ref().map_or(f64::NAN, |p| p.validation_auroc),
        validation_loss: last.as_ref().map_or(f64::NAN, |p| p.validation_loss),
        likelihood_sigma: weights.likelihood_sigma,
        threads: rayon::current_num_threads(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    finish(out, &card, &ckpt)?;
    Ok(card)
}

/// The end of a complete training run: its card written beside the weights `out` (the
/// path [`card_path`] gives), and its checkpoint, no longer needed, removed.
pub(crate) fn finish<C: Serialize>(
    out: &Path,
    card: &C,
    checkpoint: &Path,
) -> Result<(), LearnError> {
    let card_file = card_path(out);
    let json = serde_json::to_string_pretty(card).map_err(|e| LearnError::Io {
        path: card_file.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&card_file, json + "\n").map_err(|e| LearnError::Io {
        path: card_file.clone(),
        message: e.to_string(),
    })?;
    let _ = std::fs::remove_dir_all(checkpoint);
    Ok(())
}

/// A training loss that is not a number stops the run.
pub(crate) fn check_loss(value: f32, step: usize) -> Result<(), LearnError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LearnError::Backend(format!(
            "the training loss is {value} at step {step}"
        )))
    }
}

pub(crate) fn save_checkpoint<S: Serialize>(
    dir: &Path,
    params: &Weights,
    adam: &Adam,
    state: &S,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(|e| LearnError::Io {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    params.save(&dir.join("params.bsw"))?;
    Weights {
        tensors: adam.m.clone(),
        ..params.clone()
    }
    .save(&dir.join("adam_m.bsw"))?;
    Weights {
        tensors: adam.v.clone(),
        ..params.clone()
    }
    .save(&dir.join("adam_v.bsw"))?;
    let path = dir.join("state.json");
    let json = serde_json::to_string_pretty(state).map_err(|e| LearnError::Io {
        path: path.clone(),
        message: e.to_string(),
    })?;
    // The state is written last: a checkpoint without it is ignored.
    std::fs::write(&path, json).map_err(|e| LearnError::Io {
        path,
        message: e.to_string(),
    })
}

/// The checkpoint in `dir` of a `kind` model for `mode`, when there is one; an error when
/// its state is not `same` run's.
pub(crate) fn resume<S: serde::de::DeserializeOwned>(
    dir: &Path,
    kind: ModelKind,
    mode: Mode,
    same: impl Fn(&S) -> bool,
) -> Result<Option<(Vec<NamedTensor>, Adam, S)>, LearnError> {
    let path = dir.join("state.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let state: S = serde_json::from_str(&text).map_err(|e| LearnError::Io {
        path: path.clone(),
        message: format!(
            "a checkpoint state that cannot be read ({e}); delete {} to start again",
            dir.display()
        ),
    })?;
    if !same(&state) {
        return Err(LearnError::Spec(format!(
            "{} holds a checkpoint of another training run; delete it or train to another --out",
            dir.display()
        )));
    }
    let params = Weights::load(&dir.join("params.bsw"), kind, mode)?;
    let m = Weights::load(&dir.join("adam_m.bsw"), kind, mode)?;
    let v = Weights::load(&dir.join("adam_v.bsw"), kind, mode)?;
    Ok(Some((
        params.tensors,
        Adam {
            m: m.tensors,
            v: v.tensors,
        },
        state,
    )))
}
