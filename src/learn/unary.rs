//! The learned unary of the articulated trackers (dissertation §5.3): one network that
//! reads a link hypothesis and the depth image and gives three sigmoid heads, the
//! likelihood `L`, the counter-hypothetical likelihood (doubt) `C` and the ambiguity `A`.
//!
//! **Input.** A depth crop around the hypothesis' projection, a fixed metric window
//! ([`Architecture::window_mm`]) across at the hypothesis' depth, sampled on a
//! `side × side` grid: the observed depth minus the hypothesis' depth (in 25 cm units,
//! clipped to ±3) and whether the pixel has depth. Beside the crop, the head reads the
//! link's one-hot code (one network for every link, as DNBP has one unary per node) and
//! the hypothesis' depth. The encoder and head are the doubt classifier's
//! ([`DoubtNet::unary_logits`]), ending in three logits.
//!
//! **Training** (`beliefscope train --kind dnbp-unary`, [`train`]) on frames of
//! `builtin:lumber-train` rendered as the trackers see them. Each step takes a few frames
//! and, per frame, groups of hypotheses of one link around its labelled point: a quarter
//! Gaussian about it (1 cm per axis: three in four within [`NEAR_M`]), a quarter 2–10 cm
//! off, a quarter 10–60 cm off, a quarter at other links' points or on random surfaces
//! (the confusions a tracker meets). The loss per
//! group is:
//!
//! - `L`: eq. 5.8, `−log bel(x_GT)`, the belief being the group's hypotheses weighted by
//!   their normalised `L` with a Gaussian kernel of [`UnarySpec::kernel_m`]. That loss
//!   sets only `L`'s ratios within a group, not its level, and WAGER's `α` (eq. 5.4)
//!   compares `L`'s sum with `C`'s: a binary cross-entropy of `L` (near = 1, far = 0),
//!   weighted by [`UnarySpec::calibration_weight`], anchors the level. This term is ours.
//! - `C`: eq. 5.9, `−log C` on hypotheses more than [`FAR_M`] from the label, plus
//!   `−log(1 − C)` on those within [`NEAR_M`]. Without the second term `C ≡ 1` minimises
//!   eq. 5.9, and a doubt that is high everywhere would make every node reinvigorate
//!   every frame; the dissertation's CH-PF classifier (§3.4.2) is trained on positives
//!   and negatives alike, which this term follows. Between 2 and 10 cm `C` is free.
//! - `A`: the squared error between `A` and `|L + C − 1|` (the heads' values, held
//!   fixed), as §5.4.1 says: how far the two are from consistent.
//!
//! Validation uses frames of `builtin:lumber-test` (the two whiteboard setups, which
//! training never sees) and reports the mean `C` far and near, its AUROC, and the share
//! of pairs in which a link's `L` at its label beats its `L` at another link's point.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::activation::{log_sigmoid, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};
use glam::{Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::net::DoubtNet;
use super::train::{
    Adam, LogPoint, Progress, check_loss, checkpoint_dir, finish, resume, save_checkpoint, scalar,
};
use super::{Architecture, LearnError, ModelKind, NamedTensor, Weights, auroc};
use crate::dataset::Sequence;
use crate::dataset::lumber::{LumberScenario, LumberSynthSequence};
use crate::evidence::Evidence;
use crate::geometry::PinholeCamera;
use crate::robot::{LinkPoint, Robot};
use crate::session::Mode;

/// Channels of a unary crop: relative depth, and whether the pixel has depth.
pub const UNARY_CHANNELS: usize = 2;
/// Outputs of the unary: `L`, `C`, `A`.
pub const HEADS: usize = 3;
/// Hypotheses within this distance of the label are "near" (`C` trained low, `L` high).
pub const NEAR_M: f32 = 0.02;
/// Hypotheses beyond this distance are "far" (eq. 5.9's 0.1 m).
pub const FAR_M: f32 = 0.1;
/// A label with a surface more than this in front of it at its pixel is hidden.
pub const HIDDEN_M: f32 = 0.15;
/// The unit of the crop's relative depth, metres.
const DEPTH_UNIT_M: f32 = 0.25;
/// The crop's relative depth is clipped to ± this many units.
const DEPTH_CLIP: f32 = 3.0;
/// The unit of the hypothesis' depth among the extra inputs, metres.
const Z_UNIT_M: f32 = 4.0;
/// Hypotheses per network call at inference.
const INFERENCE_BATCH: usize = 512;

/// The extra inputs beside the crop: the link's one-hot code and the hypothesis' depth.
pub fn extra_inputs(links: usize) -> usize {
    links + 1
}

impl Architecture {
    /// The learned unary's default shape for a robot of `links` links: 24-pixel crops of a
    /// 60 cm window, the doubt classifier's encoder and head widths.
    pub fn unary(links: usize) -> Self {
        Self {
            side_px: 24,
            input_channels: UNARY_CHANNELS,
            links,
            window_mm: 600,
            ..Self::default()
        }
    }
}

/// The network inputs of a list of (link, hypothesis) pairs on one or more depth images.
#[derive(Debug, Clone, Default)]
pub struct UnaryBatch {
    /// Crops `[n, 2, side, side]`, row-major.
    pub crops: Vec<f32>,
    /// Extra inputs `[n, links + 1]`.
    pub extras: Vec<f32>,
    /// False where the hypothesis does not project into the image (no evidence).
    pub has_crop: Vec<bool>,
}

impl UnaryBatch {
    /// Number of hypotheses.
    pub fn len(&self) -> usize {
        self.has_crop.len()
    }

    /// True when the batch holds none.
    pub fn is_empty(&self) -> bool {
        self.has_crop.is_empty()
    }

    /// Appends link `link`'s hypothesis `x` (camera frame, metres) on `depth_m`.
    pub fn push(
        &mut self,
        architecture: &Architecture,
        camera: &PinholeCamera,
        depth_m: &[f32],
        link: usize,
        x: Vec3,
    ) {
        let side = architecture.side_px as usize;
        let start = self.crops.len();
        self.crops.resize(start + UNARY_CHANNELS * side * side, 0.0);
        let links = architecture.links;
        let mut extras = vec![0.0; extra_inputs(links)];
        if link < links {
            extras[link] = 1.0;
        }
        extras[links] = if x.z.is_finite() { x.z / Z_UNIT_M } else { 0.0 };
        self.extras.extend(extras);
        let (w, h) = (camera.width as i64, camera.height as i64);
        let centre = (x.z > 0.05)
            .then(|| camera.project(x))
            .flatten()
            .filter(|c| c.x >= 0.0 && c.y >= 0.0 && c.x < w as f32 && c.y < h as f32);
        let Some(c) = centre else {
            self.has_crop.push(false);
            return;
        };
        if depth_m.len() as i64 != w * h {
            self.has_crop.push(false);
            return;
        }
        let half_m = architecture.window_mm as f32 / 2000.0;
        let half = Vec2::new(camera.fx, camera.fy) * half_m / x.z;
        let crop = &mut self.crops[start..];
        for j in 0..side {
            let v = c.y + ((j as f32 + 0.5) / side as f32 * 2.0 - 1.0) * half.y;
            for i in 0..side {
                let u = c.x + ((i as f32 + 0.5) / side as f32 * 2.0 - 1.0) * half.x;
                let (px, py) = (u.round() as i64, v.round() as i64);
                if px < 0 || py < 0 || px >= w || py >= h {
                    continue;
                }
                let d = depth_m[(py * w + px) as usize];
                if d.is_finite() && d > 0.0 {
                    crop[j * side + i] = ((d - x.z) / DEPTH_UNIT_M).clamp(-DEPTH_CLIP, DEPTH_CLIP);
                    crop[side * side + j * side + i] = 1.0;
                }
            }
        }
        self.has_crop.push(true);
    }
}

/// The learned unary ready for inference (on the CPU unless moved with
/// [`LearnedUnary::on`]).
#[derive(Debug)]
pub struct LearnedUnary {
    weights: Weights,
    net: DoubtNet,
    device: Device,
    /// Where `device` is.
    on: super::NetworkDevice,
}

impl LearnedUnary {
    /// The unary holding `weights` (a `dnbp-unary` model).
    pub fn new(weights: Weights) -> Result<Self, LearnError> {
        if weights.kind != ModelKind::DnbpUnary {
            return Err(LearnError::Format(format!(
                "a `{}` model is not a learned unary",
                weights.kind.name()
            )));
        }
        let device = super::cpu_device();
        let net = DoubtNet::from_weights(&weights, &device)?;
        Ok(Self {
            weights,
            net,
            device,
            on: super::NetworkDevice::Cpu,
        })
    }

    /// The same unary with its inference on `device` (itself where it is already there).
    pub fn on(self, device: super::NetworkDevice) -> Result<Self, LearnError> {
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

    /// Loads a unary from `path` (a file `beliefscope train --kind dnbp-unary` wrote).
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        Self::new(Weights::load(path, ModelKind::DnbpUnary, Mode::Rgbd)?)
    }

    /// The unary shipped for the built-in humanoid's links' `point`
    /// (`assets/dnbp-unary-POINT.bsw`, compiled in).
    pub fn shipped(point: LinkPoint) -> Result<Self, LearnError> {
        let (bytes, name): (&[u8], &str) = match point {
            LinkPoint::Centre => (SHIPPED_CENTRE, "assets/dnbp-unary-centre.bsw"),
            LinkPoint::Joint => (SHIPPED_JOINT, "assets/dnbp-unary-joint.bsw"),
        };
        let weights = Weights::from_bytes(bytes, Path::new(name))?;
        Self::new(weights)
    }

    /// Its weights.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Its architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.weights.architecture
    }

    /// `Ok` when it was trained for `robot`'s links' `point`.
    pub fn check_for(&self, robot: &Robot, point: LinkPoint) -> Result<(), String> {
        self.check_robot(robot)?;
        match self.weights.point {
            Some(p) if p == point => Ok(()),
            Some(p) => Err(format!(
                "it was trained for the links' {}s, and the run tracks their {}s",
                p.noun(),
                point.noun()
            )),
            None => Err("it does not say which point of the links it was trained for".into()),
        }
    }

    /// `Ok` when it was trained for `robot` (the same links, by fingerprint).
    pub fn check_robot(&self, robot: &Robot) -> Result<(), String> {
        let links = self.weights.architecture.links;
        if links != robot.links.len() {
            return Err(format!(
                "it was trained for a robot of {links} links, and {} has {}",
                robot.name,
                robot.links.len()
            ));
        }
        match &self.weights.robot {
            Some(f) if *f == robot.fingerprint() => Ok(()),
            _ => Err(format!(
                "it was trained for another robot than {} (its links or joints differ)",
                robot.name
            )),
        }
    }

    /// The logits `[L, C, A]` of every hypothesis of `batch` (those without a crop
    /// included).
    pub fn logits(&self, batch: &UnaryBatch) -> Result<Vec<[f32; HEADS]>, LearnError> {
        let arch = &self.weights.architecture;
        let side = arch.side_px as usize;
        let image = UNARY_CHANNELS * side * side;
        let extra = extra_inputs(arch.links);
        let n = batch.len();
        if batch.crops.len() != n * image || batch.extras.len() != n * extra {
            return Err(LearnError::Format(format!(
                "a unary batch of {n} hypotheses holds {} crop and {} extra values where {} and {} are needed",
                batch.crops.len(),
                batch.extras.len(),
                n * image,
                n * extra
            )));
        }
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(INFERENCE_BATCH) {
            let m = INFERENCE_BATCH.min(n - start);
            let crops = Tensor::<4>::from_data(
                TensorData::new(
                    batch.crops[start * image..(start + m) * image].to_vec(),
                    [m, UNARY_CHANNELS, side, side],
                ),
                &self.device,
            );
            let extras = Tensor::<2>::from_data(
                TensorData::new(
                    batch.extras[start * extra..(start + m) * extra].to_vec(),
                    [m, extra],
                ),
                &self.device,
            );
            let z = self
                .net
                .unary_logits(crops, extras)
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| LearnError::Backend(format!("{e:?}")))?;
            out.extend(z.chunks_exact(HEADS).map(|c| [c[0], c[1], c[2]]));
        }
        Ok(out)
    }

    /// The evidence triple `(L, C, A)` of every hypothesis of `batch`: `(0, 0, 1)` where
    /// there is no crop (out of view); an error when the network's output is not a number.
    pub fn evidence(&self, batch: &UnaryBatch) -> Result<Vec<Evidence>, LearnError> {
        let logits = self.logits(batch)?;
        logits
            .iter()
            .zip(&batch.has_crop)
            .map(|(z, &has)| {
                if z.iter().any(|v| v.is_nan()) {
                    return Err(LearnError::Backend(
                        "the learned unary's output is not a number".into(),
                    ));
                }
                Ok(if has {
                    let s = |v: f32| f64::from(1.0 / (1.0 + (-v).exp()));
                    Evidence::new(s(z[0]), s(z[1]), s(z[2]))
                } else {
                    Evidence::new(0.0, 0.0, 1.0)
                })
            })
            .collect()
    }

    /// The evidence of link `link`'s hypotheses `xs` on `depth_m`.
    pub fn score(
        &self,
        camera: &PinholeCamera,
        depth_m: &[f32],
        link: usize,
        xs: &[Vec3],
    ) -> Result<Vec<Evidence>, LearnError> {
        let mut batch = UnaryBatch::default();
        for &x in xs {
            batch.push(self.architecture(), camera, depth_m, link, x);
        }
        self.evidence(&batch)
    }
}

/// What to train: the learned unary of one robot's links' point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnarySpec {
    /// Seed of the initial weights and of the training stream.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: usize,
    /// Frames rendered per step.
    pub frames_per_step: usize,
    /// Groups (one link each) per frame.
    pub groups_per_frame: usize,
    /// Hypotheses per group (a multiple of 4: near, middle, far, confusions).
    pub hypotheses: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// The network's shape (its `links` are set from the robot).
    pub architecture: Architecture,
    /// The point of each link.
    pub point: LinkPoint,
    /// The robot, a URDF file (default: the built-in humanoid).
    pub robot: Option<PathBuf>,
    /// Width of the belief's Gaussian kernel in eq. 5.8, metres.
    pub kernel_m: f64,
    /// Weight of the binary cross-entropy that anchors `L`'s level.
    pub calibration_weight: f64,
    /// Frames of `builtin:lumber-test` in the validation set.
    pub validation_frames: usize,
    /// Steps between validations (and log lines).
    pub validate_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
}

impl Default for UnarySpec {
    fn default() -> Self {
        Self {
            seed: 1,
            steps: 6000,
            frames_per_step: 2,
            groups_per_frame: 8,
            hypotheses: 16,
            learning_rate: 1e-3,
            architecture: Architecture::unary(0),
            point: LinkPoint::Centre,
            robot: None,
            kernel_m: 0.03,
            calibration_weight: 0.1,
            validation_frames: 24,
            validate_every: 100,
            checkpoint_every: 250,
        }
    }
}

/// One group: hypotheses of one link about its label on one frame.
#[derive(Debug, Clone)]
pub struct Group {
    /// The link.
    pub link: usize,
    /// Its labelled point (camera frame).
    pub truth: Vec3,
    /// The hypotheses.
    pub hypotheses: Vec<Vec3>,
}

/// The frames of a split of the built-in LUMBER-like sequences, rendered on demand.
pub struct LumberFrames {
    robot: Robot,
    point: LinkPoint,
    sequences: Vec<LumberSynthSequence>,
    index: Vec<(usize, usize)>,
}

impl LumberFrames {
    /// Every frame of `split` (`lumber-train` or `lumber-test`) generated with `robot`.
    pub fn new(split: &str, robot: &Robot, point: LinkPoint) -> Result<Self, LearnError> {
        let names = LumberScenario::split(split)
            .ok_or_else(|| LearnError::Spec(format!("no split `{split}`")))?;
        let mut sequences = Vec::new();
        let mut index = Vec::new();
        for name in names {
            let scenario = LumberScenario::named(&name)
                .ok_or_else(|| LearnError::Spec(format!("no sequence `{name}`")))?;
            let seq = LumberSynthSequence::new(scenario, robot.clone());
            index.extend((0..seq.len()).map(|k| (sequences.len(), k)));
            sequences.push(seq);
        }
        Ok(Self {
            robot: robot.clone(),
            point,
            sequences,
            index,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Frame `i`: its camera, depth and every link's labelled point.
    pub fn frame(&self, i: usize) -> Result<LabelledDepth, LearnError> {
        let &(s, k) = self
            .index
            .get(i)
            .ok_or_else(|| LearnError::Data(format!("no frame {i} of {}", self.index.len())))?;
        let seq = &self.sequences[s];
        let frame = seq
            .frame(k)
            .map_err(|e| LearnError::Data(format!("{} frame {k}: {e}", seq.name())))?;
        let depth = frame
            .depth
            .as_ref()
            .ok_or_else(|| LearnError::Data(format!("{} frame {k} has no depth", seq.name())))?;
        let (poses, _) = seq
            .labels(k)
            .map_err(|e| LearnError::Data(format!("{} frame {k}: {e}", seq.name())))?;
        Ok(LabelledDepth {
            camera: frame.camera,
            depth_m: depth.depth_m().to_vec(),
            truth: self.robot.link_points(&poses, self.point),
        })
    }
}

/// A depth frame with every link's labelled point.
#[derive(Debug, Clone)]
pub struct LabelledDepth {
    /// The camera.
    pub camera: PinholeCamera,
    /// Depth, metres, row-major.
    pub depth_m: Vec<f32>,
    /// Each link's labelled point (camera frame).
    pub truth: Vec<Vec3>,
}

impl LabelledDepth {
    /// The links whose labelled point projects into the image.
    pub fn links_in_view(&self) -> Vec<usize> {
        (0..self.truth.len())
            .filter(|&s| self.in_view(self.truth[s]))
            .collect()
    }

    /// True when no surface lies more than [`HIDDEN_M`] in front of `x` at its pixel (the
    /// camera sees the link there, or the pixel has no depth).
    pub fn seen(&self, x: Vec3) -> bool {
        let Some(c) = self.camera.project(x) else {
            return false;
        };
        let (px, py) = (c.x.round() as i64, c.y.round() as i64);
        let (w, h) = (i64::from(self.camera.width), i64::from(self.camera.height));
        if px < 0 || py < 0 || px >= w || py >= h {
            return false;
        }
        let d = self
            .depth_m
            .get((py * w + px) as usize)
            .copied()
            .unwrap_or(f32::NAN);
        !(d.is_finite() && d > 0.0 && d < x.z - HIDDEN_M)
    }

    fn in_view(&self, x: Vec3) -> bool {
        x.z > 0.2
            && self.camera.project(x).is_some_and(|c| {
                c.x >= 0.0
                    && c.y >= 0.0
                    && c.x < self.camera.width as f32
                    && c.y < self.camera.height as f32
            })
    }

    /// `groups` groups of `k` hypotheses each, of links in view (see the module docs).
    pub fn groups(
        &self,
        groups: usize,
        k: usize,
        radii_m: &[f32],
        rng: &mut Xoshiro256PlusPlus,
    ) -> Vec<Group> {
        let links = self.links_in_view();
        if links.is_empty() {
            return Vec::new();
        }
        let gauss = |rng: &mut Xoshiro256PlusPlus, sigma: f32| {
            let u1: f32 = rng.random_range(f32::EPSILON..1.0);
            let u2: f32 = rng.random();
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f32::consts::TAU * u2;
            let u3: f32 = rng.random_range(f32::EPSILON..1.0);
            let u4: f32 = rng.random();
            let r2 = (-2.0 * u3.ln()).sqrt();
            Vec3::new(
                r * a.cos(),
                r * a.sin(),
                r2 * (std::f32::consts::TAU * u4).cos(),
            ) * sigma
        };
        let direction = |rng: &mut Xoshiro256PlusPlus| {
            let z: f32 = rng.random_range(-1.0..1.0);
            let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let r = (1.0 - z * z).max(0.0).sqrt();
            Vec3::new(r * a.cos(), r * a.sin(), z)
        };
        let (w, h) = (self.camera.width, self.camera.height);
        (0..groups)
            .map(|_| {
                let s = links[rng.random_range(0..links.len())];
                let truth = self.truth[s];
                let hypotheses = (0..k)
                    .map(|i| {
                        let x = match 4 * i / k.max(1) {
                            0 => truth + gauss(rng, 0.01),
                            1 => truth + direction(rng) * rng.random_range(0.02..FAR_M),
                            2 => truth + direction(rng) * rng.random_range(FAR_M..0.6),
                            _ if i % 2 == 0 && self.truth.len() > 1 => {
                                let mut r = rng.random_range(0..self.truth.len() - 1);
                                if r >= s {
                                    r += 1;
                                }
                                self.truth[r] + gauss(rng, 0.01)
                            }
                            _ => {
                                let px = Vec2::new(
                                    rng.random_range(0..w) as f32,
                                    rng.random_range(0..h) as f32,
                                );
                                let d = self
                                    .depth_m
                                    .get((px.y as u32 * w + px.x as u32) as usize)
                                    .copied()
                                    .unwrap_or(f32::NAN);
                                let r = radii_m.get(s).copied().unwrap_or(0.05);
                                if d.is_finite() && d > 0.0 {
                                    self.camera.back_project(px, d + r)
                                } else {
                                    truth + direction(rng) * rng.random_range(FAR_M..0.6)
                                }
                            }
                        };
                        if self.in_view(x) {
                            x
                        } else {
                            truth + gauss(rng, 0.01)
                        }
                    })
                    .collect();
                Group {
                    link: s,
                    truth,
                    hypotheses,
                }
            })
            .collect()
    }
}

/// The validation figures of a learned unary on held-out frames.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UnaryFigures {
    /// Mean of the training loss over the validation groups.
    pub loss: f64,
    /// Mean `C` of hypotheses more than [`FAR_M`] from their label.
    pub doubt_far: f64,
    /// Mean `C` of hypotheses within [`NEAR_M`] of their label.
    pub doubt_near: f64,
    /// The same for labels the camera sees ([`LabelledDepth::seen`]): no surface more than
    /// [`HIDDEN_M`] in front of the label.
    pub doubt_near_seen: f64,
    /// The same for hidden labels (behind an occluder or another link).
    pub doubt_near_hidden: f64,
    /// AUROC of `C`, far against near.
    pub doubt_auroc: f64,
    /// Mean `A` over every hypothesis.
    pub ambiguity: f64,
    /// Share of pairs in which a link in view has a higher `L` at its label than at
    /// another link's labelled point (in view, more than [`FAR_M`] away).
    pub label_rank: f64,
    /// Pairs behind `label_rank`.
    pub rank_pairs: usize,
    /// Hypotheses far and near.
    pub far: usize,
    /// Near.
    pub near: usize,
    /// Near, of labels seen.
    pub near_seen: usize,
}

/// The validation set: frames of `builtin:lumber-test`, evenly spread, with their groups.
pub struct UnaryValidation {
    frames: Vec<LabelledDepth>,
    groups: Vec<Vec<Group>>,
}

impl UnaryValidation {
    /// `frames` held-out frames of `robot` (the `lumber-test` split), groups from `seed`.
    pub fn new(
        robot: &Robot,
        spec: &UnarySpec,
        frames: usize,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let all = LumberFrames::new("lumber-test", robot, spec.point)?;
        let n = frames.min(all.len()).max(1);
        let stride = (all.len() / n).max(1);
        let picked: Vec<usize> = (0..n).map(|j| j * stride + stride / 2).collect();
        let frames: Vec<LabelledDepth> = picked
            .par_iter()
            .map(|&i| all.frame(i))
            .collect::<Result<_, _>>()?;
        let radii = crate::bp::link_radii(robot);
        let groups = frames
            .iter()
            .enumerate()
            .map(|(j, f)| {
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ (j as u64 * 0x9E37));
                f.groups(spec.groups_per_frame, spec.hypotheses, &radii, &mut rng)
            })
            .collect();
        Ok(Self { frames, groups })
    }

    /// The figures of `unary` on this set; `loss` with the spec's loss weights.
    pub fn figures(
        &self,
        unary: &LearnedUnary,
        spec: &UnarySpec,
    ) -> Result<UnaryFigures, LearnError> {
        let arch = unary.architecture().clone();
        let (mut far_c, mut near_c, mut all_a) = (Vec::new(), Vec::new(), Vec::new());
        let (mut seen_c, mut hidden_c) = (Vec::new(), Vec::new());
        let mut loss_sum = 0.0;
        let mut loss_n = 0usize;
        let (mut wins, mut pairs) = (0.0f64, 0usize);
        for (frame, groups) in self.frames.iter().zip(&self.groups) {
            let batch = group_batch(&arch, frame, groups);
            if !batch.is_empty() {
                let logits = unary.logits(&batch)?;
                loss_sum += group_loss_value(&logits, groups, spec);
                loss_n += groups.len();
                for (g, chunk) in groups.iter().zip(logits.chunks(spec.hypotheses.max(1))) {
                    let seen = frame.seen(g.truth);
                    for (x, z) in g.hypotheses.iter().zip(chunk) {
                        let d = (*x - g.truth).length();
                        let c = f64::from(sig(z[1]));
                        all_a.push(f64::from(sig(z[2])));
                        if d > FAR_M {
                            far_c.push(c);
                        } else if d < NEAR_M {
                            near_c.push(c);
                            if seen {
                                seen_c.push(c);
                            } else {
                                hidden_c.push(c);
                            }
                        }
                    }
                }
            }
            // L at the label against L at other links' points.
            let in_view = frame.links_in_view();
            let mut batch = UnaryBatch::default();
            let mut pair_of = Vec::new();
            for &s in &in_view {
                let at_label = batch.len();
                batch.push(&arch, &frame.camera, &frame.depth_m, s, frame.truth[s]);
                for &r in &in_view {
                    if r != s && (frame.truth[r] - frame.truth[s]).length() > FAR_M {
                        pair_of.push((at_label, batch.len()));
                        batch.push(&arch, &frame.camera, &frame.depth_m, s, frame.truth[r]);
                    }
                }
            }
            if !batch.is_empty() {
                let logits = unary.logits(&batch)?;
                for (a, b) in pair_of {
                    pairs += 1;
                    wins += match logits[a][0].total_cmp(&logits[b][0]) {
                        std::cmp::Ordering::Greater => 1.0,
                        std::cmp::Ordering::Equal => 0.5,
                        std::cmp::Ordering::Less => 0.0,
                    };
                }
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let scores: Vec<f64> = far_c.iter().chain(&near_c).copied().collect();
        let labels: Vec<bool> = (0..scores.len()).map(|i| i < far_c.len()).collect();
        Ok(UnaryFigures {
            loss: loss_sum / loss_n.max(1) as f64,
            doubt_far: mean(&far_c),
            doubt_near: mean(&near_c),
            doubt_near_seen: mean(&seen_c),
            doubt_near_hidden: mean(&hidden_c),
            doubt_auroc: auroc(&scores, &labels),
            ambiguity: mean(&all_a),
            label_rank: wins / pairs.max(1) as f64,
            rank_pairs: pairs,
            far: far_c.len(),
            near: near_c.len(),
            near_seen: seen_c.len(),
        })
    }
}

fn sig(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// The inputs of every hypothesis of `groups` on `frame`, group after group.
fn group_batch(arch: &Architecture, frame: &LabelledDepth, groups: &[Group]) -> UnaryBatch {
    let mut batch = UnaryBatch::default();
    for g in groups {
        for &x in &g.hypotheses {
            batch.push(arch, &frame.camera, &frame.depth_m, g.link, x);
        }
    }
    batch
}

/// The per-hypothesis constants of the loss: the belief kernel's log at the label, and
/// the near and far masks.
fn loss_constants(groups: &[Group], kernel_m: f64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut log_k = Vec::new();
    let mut near = Vec::new();
    let mut far = Vec::new();
    let s2 = (2.0 * kernel_m * kernel_m) as f32;
    for g in groups {
        for x in &g.hypotheses {
            let d = (*x - g.truth).length();
            log_k.push(-(d * d) / s2);
            near.push(if d < NEAR_M { 1.0 } else { 0.0 });
            far.push(if d > FAR_M { 1.0 } else { 0.0 });
        }
    }
    (log_k, near, far)
}

/// The loss of the module docs on logits `[G·K, 3]` (a tensor, for training).
fn loss_tensor(
    logits: Tensor<2>,
    groups: &[Group],
    spec: &UnarySpec,
    device: &Device,
) -> Tensor<1> {
    let g = groups.len();
    let k = spec.hypotheses;
    let m = g * k;
    let (log_k, near, far) = loss_constants(groups, spec.kernel_m);
    let column = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [m, 1]), device);
    let zl = logits.clone().slice([0..m, 0..1]);
    let zc = logits.clone().slice([0..m, 1..2]);
    let za = logits.slice([0..m, 2..3]);
    // Eq. 5.8: −log Σ_i w_i k(x_GT − x_i) with w = L / Σ L, per group, in log space.
    let log_l = log_sigmoid(zl.clone()).reshape([g, k]);
    let lse = |t: Tensor<2>| {
        let top = t.clone().max_dim(1).detach();
        (t - top.clone().expand([g, k])).exp().sum_dim(1).log() + top
    };
    let log_w = log_l.clone() - lse(log_l).expand([g, k]);
    let log_kernel = Tensor::<2>::from_data(TensorData::new(log_k, [g, k]), device);
    let belief = lse(log_w + log_kernel).mean().neg();
    // L's level: near → 1, far → 0.
    let near_t = column(near);
    let far_t = column(far);
    let calibration = (log_sigmoid(zl.clone()) * near_t.clone()
        + log_sigmoid(zl.clone().neg()) * far_t.clone())
    .neg()
    .mean();
    // Eq. 5.9 on the far, and its counterpart on the near.
    let doubt = (log_sigmoid(zc.clone()) * far_t + log_sigmoid(zc.clone().neg()) * near_t)
        .neg()
        .mean();
    // A regresses |L + C − 1|, the heads held fixed.
    let target = (sigmoid(zl).detach() + sigmoid(zc).detach() - 1.0).abs();
    let d = sigmoid(za) - target;
    let ambiguity = (d.clone() * d).mean();
    belief + calibration * spec.calibration_weight + doubt + ambiguity
}

/// The same loss computed on plain numbers (for validation).
fn group_loss_value(logits: &[[f32; HEADS]], groups: &[Group], spec: &UnarySpec) -> f64 {
    let k = spec.hypotheses.max(1);
    let (log_k, near, far) = loss_constants(groups, spec.kernel_m);
    let ls = |z: f32| -> f64 {
        // log σ(z), stably.
        let z = f64::from(z);
        -((-z.abs()).exp().ln_1p() + (-z).max(0.0))
    };
    let lse = |v: &[f64]| {
        let top = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        top + v.iter().map(|x| (x - top).exp()).sum::<f64>().ln()
    };
    let m = logits.len().min(groups.len() * k);
    let mut total = 0.0;
    for (gi, chunk) in logits[..m].chunks(k).enumerate() {
        let log_l: Vec<f64> = chunk.iter().map(|z| ls(z[0])).collect();
        let norm = lse(&log_l);
        let terms: Vec<f64> = log_l
            .iter()
            .enumerate()
            .map(|(i, l)| l - norm + f64::from(log_k[gi * k + i]))
            .collect();
        let mut group = -lse(&terms);
        let (mut cal, mut doubt, mut amb) = (0.0, 0.0, 0.0);
        for (i, z) in chunk.iter().enumerate() {
            let j = gi * k + i;
            let (n, f) = (f64::from(near[j]), f64::from(far[j]));
            cal -= ls(z[0]) * n + ls(-z[0]) * f;
            doubt -= ls(z[1]) * f + ls(-z[1]) * n;
            let target = (f64::from(sig(z[0])) + f64::from(sig(z[1])) - 1.0).abs();
            let d = f64::from(sig(z[2])) - target;
            amb += d * d;
        }
        let kf = k as f64;
        group += spec.calibration_weight * cal / kf + doubt / kf + amb / kf;
        total += group;
    }
    total
}

/// What a learned unary's card says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnaryCard {
    /// The weights file's name.
    pub weights: String,
    /// The command that made them.
    pub command: String,
    /// What was trained.
    pub spec: UnarySpec,
    /// The robot's name.
    pub robot: String,
    /// Its fingerprint (as in the weights).
    pub robot_fingerprint: String,
    /// Frames of `builtin:lumber-train` the steps drew from.
    pub training_frames: usize,
    /// The log, one point per validation (`validation_auroc` is `C`'s, far against near).
    pub log: Vec<LogPoint>,
    /// The final validation figures (on `builtin:lumber-test`).
    pub validation: UnaryFigures,
    /// Threads of the training run.
    pub threads: usize,
    /// Wall-clock seconds of this run (not counting resumed-from parts).
    pub elapsed_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct UnaryCheckpoint {
    spec: UnarySpec,
    robot_fingerprint: String,
    step: usize,
    log: Vec<LogPoint>,
    losses_since_log: Vec<f64>,
}

/// The seed of the validation groups, from the spec's.
fn validation_seed(seed: u64) -> u64 {
    seed.wrapping_add(1_000_003)
}

/// Trains `spec`, writing the weights to `out` and the card beside them, resuming from
/// `out`'s checkpoint when one of the same spec exists. Step `s` renders frames and draws
/// groups from a generator seeded by `(seed, s)` alone, so a run is a function of its
/// spec (and of the thread count, through the backend's reductions).
pub fn train(
    spec: &UnarySpec,
    out: &Path,
    command: &str,
    progress: &mut dyn FnMut(Progress<'_>) -> bool,
) -> Result<UnaryCard, LearnError> {
    if spec.hypotheses < 4 || !spec.hypotheses.is_multiple_of(4) {
        return Err(LearnError::Spec(format!(
            "--hypotheses must be a positive multiple of 4, got {}",
            spec.hypotheses
        )));
    }
    if spec.steps == 0 || spec.frames_per_step == 0 || spec.groups_per_frame == 0 {
        return Err(LearnError::Spec(
            "--steps, frames per step and groups per frame must be at least 1".into(),
        ));
    }
    for (name, value, zero_ok) in [
        ("learning rate", spec.learning_rate, false),
        ("kernel_m", spec.kernel_m, false),
        ("calibration_weight", spec.calibration_weight, true),
    ] {
        if !(value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0))) {
            return Err(LearnError::Spec(format!(
                "{name} {value} is not a {} number",
                if zero_ok { "non-negative" } else { "positive" }
            )));
        }
    }
    if spec.validation_frames == 0 {
        return Err(LearnError::Spec(
            "--validation-frames must be at least 1".into(),
        ));
    }
    let started = Instant::now();
    let robot = Robot::from_urdf_or_humanoid(spec.robot.as_deref())
        .map_err(|e| LearnError::Spec(format!("the robot: {e}")))?;
    let mut spec = spec.clone();
    spec.architecture.links = robot.links.len();
    spec.architecture
        .validate_for(ModelKind::DnbpUnary)
        .map_err(LearnError::Spec)?;
    let spec = &spec;
    let arch = &spec.architecture;
    let radii = crate::bp::link_radii(&robot);
    let frames = LumberFrames::new("lumber-train", &robot, spec.point)?;
    if frames.is_empty() {
        return Err(LearnError::Spec(
            "builtin:lumber-train has no frames to train on".into(),
        ));
    }
    let validation = UnaryValidation::new(
        &robot,
        spec,
        spec.validation_frames,
        validation_seed(spec.seed),
    )?;
    let weights_of = |tensors: &[NamedTensor]| Weights {
        kind: ModelKind::DnbpUnary,
        mode: Mode::Rgbd,
        architecture: arch.clone(),
        tensors: tensors.to_vec(),
        likelihood_sigma: None,
        robot: Some(robot.fingerprint()),
        point: Some(spec.point),
    };
    let device = super::cpu_device().autodiff();
    let ckpt = checkpoint_dir(out);
    let fingerprint = robot.fingerprint();
    let resumed = resume::<UnaryCheckpoint>(&ckpt, ModelKind::DnbpUnary, Mode::Rgbd, |s| {
        s.spec == *spec && s.robot_fingerprint == fingerprint
    })?;
    let (mut params, mut adam, mut step, mut log, mut since) = match resumed {
        Some((params, adam, state)) => {
            let _ = progress(Progress::Resumed(state.step));
            (params, adam, state.step, state.log, state.losses_since_log)
        }
        None => {
            let params = DoubtNet::init_of(ModelKind::DnbpUnary, arch, spec.seed, &device)
                .tensors_of(ModelKind::DnbpUnary, arch)?;
            let adam = Adam::zeros_like(&params);
            (params, adam, 0, Vec::new(), Vec::new())
        }
    };
    let side = arch.side_px as usize;
    let extra = extra_inputs(arch.links);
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
            &UnaryCheckpoint {
                spec: spec.clone(),
                robot_fingerprint: fingerprint.clone(),
                step,
                log: log.to_vec(),
                losses_since_log: since.to_vec(),
            },
        )
    };
    let mut figures = UnaryFigures::default();
    while step < spec.steps {
        // This step's frames and groups, from (seed, step) alone.
        let mut rng =
            Xoshiro256PlusPlus::seed_from_u64(spec.seed ^ (step as u64).wrapping_mul(0x9E37_79B9));
        let picks: Vec<(usize, u64)> = (0..spec.frames_per_step)
            .map(|_| (rng.random_range(0..frames.len()), rng.random()))
            .collect();
        let made: Vec<(LabelledDepth, Vec<Group>)> = picks
            .par_iter()
            .map(|&(i, seed)| {
                let frame = frames.frame(i)?;
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
                let groups = frame.groups(spec.groups_per_frame, spec.hypotheses, &radii, &mut rng);
                Ok((frame, groups))
            })
            .collect::<Result<_, LearnError>>()?;
        let mut batch = UnaryBatch::default();
        let mut groups = Vec::new();
        for (frame, gs) in &made {
            let b = group_batch(arch, frame, gs);
            batch.crops.extend(b.crops);
            batch.extras.extend(b.extras);
            batch.has_crop.extend(b.has_crop);
            groups.extend(gs.iter().cloned());
        }
        step += 1;
        if !groups.is_empty() {
            let n = batch.len();
            let net = DoubtNet::from_weights(&weights_of(&params), &device)?;
            let crops = Tensor::<4>::from_data(
                TensorData::new(batch.crops, [n, UNARY_CHANNELS, side, side]),
                &device,
            );
            let extras = Tensor::<2>::from_data(TensorData::new(batch.extras, [n, extra]), &device);
            let loss = loss_tensor(net.unary_logits(crops, extras), &groups, spec, &device);
            let value = scalar(loss.clone())?;
            check_loss(value, step)?;
            let grads = net.gradients(&loss.backward())?;
            adam.step(&mut params, &grads, step, spec.learning_rate);
            since.push(f64::from(value));
        }
        if step % spec.validate_every.max(1) == 0 || step == spec.steps {
            let unary = LearnedUnary::new(weights_of(&params))?;
            figures = validation.figures(&unary, spec)?;
            let point = LogPoint {
                step,
                train_loss: since.iter().sum::<f64>() / since.len().max(1) as f64,
                validation_loss: figures.loss,
                validation_auroc: figures.doubt_auroc,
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
    let weights = weights_of(&params);
    weights.save(out)?;
    let card = UnaryCard {
        weights: out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        command: command.to_string(),
        spec: spec.clone(),
        robot: robot.name.clone(),
        robot_fingerprint: robot.fingerprint(),
        training_frames: frames.len(),
        log,
        validation: figures,
        threads: rayon::current_num_threads(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    finish(out, &card, &ckpt)?;
    Ok(card)
}

/// The shipped unary of the humanoid's link centres (see `assets/README.md`).
const SHIPPED_CENTRE: &[u8] = include_bytes!("../../assets/dnbp-unary-centre.bsw");
/// The shipped unary of the humanoid's joint locations.
const SHIPPED_JOINT: &[u8] = include_bytes!("../../assets/dnbp-unary-joint.bsw");

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code

    use super::*;

    /// The loss the trainer differentiates and the one validation computes on plain
    /// numbers agree (the trainer's is the mean over groups).
    #[test]
    fn the_training_and_validation_losses_agree() {
        let spec = UnarySpec {
            hypotheses: 8,
            ..UnarySpec::default()
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let groups: Vec<Group> = (0..3)
            .map(|g| {
                let truth = Vec3::new(0.1 * g as f32, 0.0, 2.0);
                Group {
                    link: g,
                    truth,
                    hypotheses: (0..8)
                        .map(|i| {
                            let r = [0.005, 0.015, 0.05, 0.08, 0.2, 0.4, 0.01, 0.3][i];
                            truth + Vec3::new(r, rng.random_range(-0.01..0.01), 0.0)
                        })
                        .collect(),
                }
            })
            .collect();
        let logits: Vec<[f32; HEADS]> = (0..24)
            .map(|_| [(); HEADS].map(|_| rng.random_range(-4.0f32..4.0)))
            .collect();
        let device = crate::learn::cpu_device();
        let flat: Vec<f32> = logits.iter().flatten().copied().collect();
        let tensor = Tensor::<2>::from_data(TensorData::new(flat, [24, HEADS]), &device);
        let trained = f64::from(scalar(loss_tensor(tensor, &groups, &spec, &device)).unwrap());
        let validated = group_loss_value(&logits, &groups, &spec) / groups.len() as f64;
        assert!(
            (trained - validated).abs() < 1e-4 * validated.abs().max(1.0),
            "{trained} against {validated}"
        );
    }
}
