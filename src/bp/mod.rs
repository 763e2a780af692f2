//! Nonparametric belief propagation over a robot's kinematic tree, after DNBP and
//! WAGER-DNBP (dissertation ch. 5).
//!
//! Each node is a link; its state is a point of the link in the camera frame, the one
//! the model was learned for ([`PairwiseModel::point`]): the link's centre (the middle of
//! its geometry, [`Robot::link_centres`]) or its joint location (the link frame's origin,
//! where chapter 5 measures), represented by `N` weighted particles. Per frame:
//!
//! 1. **proposal**: the node's new particles come from its previous belief moved by the
//!    learned time sampler, from its neighbours' beliefs moved by the learned pairwise
//!    samplers, or uniformly from the scene bounds. DNBP takes a share `1 − λ^t` from the
//!    belief and the rest uniform; WAGER-DNBP takes `α_s` (eq. 5.4, from the previous
//!    frame's support `L` and doubt `C`), `β_s` from the neighbours in proportion to their
//!    `α` (eq. 5.5) and `γ_s = 1 − α_s − β_s` uniform (eq. 5.6), as integer counts
//!    summing to `N`;
//! 2. **unary**: each particle's evidence triple from the depth image: the learned unary
//!    of §5.3 ([`BpTracker::with_learned_unary`], [`crate::learn::unary`]: a network on a
//!    depth crop around the hypothesis with three heads), or ([`SphereEvidence`]:
//!    the link as a sphere of its size at the tracked point, classified pixel by pixel as the depth
//!    model does: support, doubt where the sensor sees behind it, ambiguity in front or
//!    missing), with the link's learned shape cue ([`LinkShape`], module `shape`) read
//!    around it: how the surface continues at a few distances, which tells a shin from
//!    the torso it may sit on;
//! 3. **messages and beliefs** ([`belief_weights`]): `m_rs(x_s) = Σ_j ω_r^j ψ_rs(x_s −
//!    x_r^j)` with `ω_r^j ∝ φ_r(x_r^j) Π_{u ∈ ρ(r)∖s} m_ur(x_r^j) / q_r(x_r^j)`, times
//!    `(1 − A_r^j)` for WAGER (eq. 5.7), in one sweep up the tree and one down; the
//!    belief weight of a particle is `φ_s(x_s) Π_r m_rs(x_s) / q_s(x_s)` (in log space).
//!    The belief is evaluated on the node's own particles, which are the union of the
//!    belief, neighbour (message) and uniform samples: particle BP in the sense of Ihler
//!    & McAllester, where DNBP keeps separate message particle sets. `q_s` is the density
//!    of the mixture the node's particles were drawn from (its shares times the time
//!    sampler's KDE about the previous belief, the pairwise samplers' KDEs about the
//!    neighbours' beliefs, and the uniform sampler's density), so that a particle drawn
//!    from a message does not count that message twice (the importance correction;
//!    [`BpParams::importance_correction`], on by default). `tests/bp.rs` checks the
//!    weights against the exact posterior of a two-node chain;
//! 4. **estimate**: the weighted mean of the particles near the heaviest one.
//!
//! The pairwise densities `ψ` and samplers, and the time sampler, are kernel density
//! estimates over displacements learned from labelled sequences ([`PairwiseModel`]); the
//! graph knows which links are connected, not how far apart they are. The shape cues are
//! learned from the same sequences' rendered frames and cached with them.

use std::path::Path;
use std::sync::Arc;

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dataset::Frame;
use crate::evidence::{Evidence, unexplained_likelihood};
use crate::filter::FilterRng;
use crate::geometry::{NormalSampler, PinholeCamera};
use crate::learn::LearnedUnary;
use crate::robot::{LinkPoint, Robot};

mod kernel;
mod shape;
use kernel::KernelSum;
pub use shape::{LinkShape, SHAPE_CELLS, SHAPE_SCALES_M, ShapeCounts, shape_cells};

/// Kernel centres kept per learned density.
const KDE_CENTRES: usize = 96;

/// Particles within this distance of a node's heaviest particle make its estimate.
const ESTIMATE_RADIUS_M: f32 = 0.12;

/// Pixels [`BpTracker`]'s uniform sampler tries for one with depth within the bounds.
const UNIFORM_TRIES: usize = 24;

/// The spread of a uniform sample's depth about the surface seen plus the link's radius,
/// in radii (a standard deviation): it gives the proposal a density.
pub const UNIFORM_DEPTH_SPREAD: f32 = 0.5;

/// True when a pixel's depth `d` puts a link of radius `r` behind it within `[lo, hi]`.
fn in_bounds(d: f32, r: f32, lo: f32, hi: f32) -> bool {
    d.is_finite() && d > 0.0 && d >= lo && d + r <= hi
}

/// `Σ_j ω_j k(sign · (x − from_j))` with `ω` the normalised `weights` and `k` the
/// sampler density `sampler` sums ([`KernelSum::sampler`] of a KDE): the density of
/// `from_j + kde.sample(sign)` with `j` drawn in proportion to `weights` (all on the last
/// particle when none has weight, as `pick` draws).
fn mixture_density(sampler: &KernelSum, sign: f32, x: Vec3, from: &[Vec3], weights: &[f64]) -> f64 {
    let total: f64 = weights.iter().sum();
    if total.is_nan() || total <= 0.0 {
        return from
            .last()
            .map_or(0.0, |&f| sampler.weighted(x, sign, &[f], &[1.0], 0.0, 0.0));
    }
    sampler.weighted(x, sign, from, weights, 1e-12 * total, 0.0) / total
}

/// A failure of belief propagation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BpError {
    /// The frame has no depth image, or one of the wrong size.
    #[error("frame {frame}: {message}")]
    Frame {
        /// The frame.
        frame: usize,
        /// What is wrong.
        message: String,
    },
    /// The learned model does not fit the graph.
    #[error("pairwise model: {0}")]
    Model(String),
    /// Reading or writing the model failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// A kernel density estimate over 3D displacements: `K` centres and an isotropic
/// bandwidth. Also a sampler: a centre at random plus Gaussian noise of the bandwidth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kde {
    /// The kernel centres, metres.
    pub centres: Vec<[f32; 3]>,
    /// The bandwidth, metres.
    pub bandwidth_m: f32,
}

impl Kde {
    /// A KDE of at most `max_centres` of `samples` (evenly subsampled), bandwidth by
    /// Scott's rule on them with a floor of `min_bandwidth_m`.
    pub fn fit(samples: &[Vec3], max_centres: usize, min_bandwidth_m: f32) -> Self {
        // A fixed pseudo-random subset: every k-th sample would alias with periodic
        // motions (a gait), keeping one phase only.
        let mut centres: Vec<Vec3> = samples.to_vec();
        let mut rng = FilterRng::seed_from_u64(0x5EED);
        for i in 0..centres.len().min(max_centres) {
            let j = rng.random_range(i..centres.len());
            centres.swap(i, j);
        }
        centres.truncate(max_centres.max(1));
        let n = centres.len().max(1) as f32;
        let mean = centres.iter().copied().sum::<Vec3>() / n;
        let var = centres
            .iter()
            .map(|c| (*c - mean) * (*c - mean))
            .sum::<Vec3>()
            / n;
        let sigma = (var.x.sqrt() + var.y.sqrt() + var.z.sqrt()) / 3.0;
        let bandwidth_m = (sigma * n.powf(-1.0 / 7.0)).max(min_bandwidth_m);
        Self {
            centres: centres.iter().map(|c| c.to_array()).collect(),
            bandwidth_m,
        }
    }

    /// The density at `d`, up to the normalising constant (mean of the kernels), with a
    /// floor of [`Kde::FLOOR`]: a pair far from every training displacement is unlikely,
    /// not impossible (DNBP's pairwise network has a floor too), so that one bad
    /// neighbour cannot veto a node's evidence.
    pub fn density(&self, d: Vec3) -> f64 {
        self.raw_density(d).max(Self::FLOOR)
    }

    /// The floor of [`Kde::density`], relative to a kernel's peak.
    pub const FLOOR: f64 = 1e-8;

    fn raw_density(&self, d: Vec3) -> f64 {
        let inv = 1.0 / (2.0 * self.bandwidth_m * self.bandwidth_m);
        let cut = 9.0 * 2.0 * self.bandwidth_m * self.bandwidth_m;
        let mut s = 0.0f64;
        for c in &self.centres {
            let r2 = (d - Vec3::from(*c)).length_squared();
            if r2 < cut {
                s += f64::from((-r2 * inv).exp());
            }
        }
        s / self.centres.len().max(1) as f64
    }

    /// The normalised density at `d` of what [`Kde::sample`] draws (with `sign` 1): the
    /// mean of the kernels as Gaussians that integrate to one, without the floor of
    /// [`Kde::density`] and with the kernels cut beyond five bandwidths (where a kernel is
    /// below 4·10⁻⁶ of its peak and a 3D Gaussian's mass below 2·10⁻⁵). A proposal's
    /// density, for importance weights.
    pub fn sampler_density(&self, d: Vec3) -> f64 {
        let h2 = self.bandwidth_m * self.bandwidth_m;
        let norm = (2.0 * std::f64::consts::PI * f64::from(h2)).powf(-1.5);
        let inv = 1.0 / (2.0 * h2);
        let cut = 25.0 * h2;
        let mut s = 0.0f64;
        for c in &self.centres {
            let r2 = (d - Vec3::from(*c)).length_squared();
            if r2 < cut {
                s += f64::from((-r2 * inv).exp());
            }
        }
        norm * s / self.centres.len().max(1) as f64
    }

    /// The middle of the centres' bounding box and the squared distance from it beyond
    /// which every kernel of [`Kde::density`] (`sampler: false`) or
    /// [`Kde::sampler_density`] (`sampler: true`) is cut: there the density is its floor
    /// (or 0), without summing the kernels.
    fn reach(&self, sampler: bool) -> (Vec3, f32) {
        let (lo, hi) = self.centres.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), c| (lo.min(Vec3::from(*c)), hi.max(Vec3::from(*c))),
        );
        if self.centres.is_empty() {
            return (Vec3::ZERO, f32::INFINITY);
        }
        let middle = 0.5 * (lo + hi);
        let cut = if sampler { 5.0 } else { 18f32.sqrt() } * self.bandwidth_m;
        // A margin for rounding: beyond it every kernel is surely cut.
        let radius = 0.5 * (hi - lo).length() + cut * 1.001 + 1e-5;
        (middle, radius * radius)
    }

    /// A displacement drawn from the estimate (`sign` −1 for the reverse direction).
    pub fn sample(&self, rng: &mut FilterRng, normals: &mut NormalSampler, sign: f32) -> Vec3 {
        if self.centres.is_empty() {
            return Vec3::ZERO;
        }
        let c = Vec3::from(self.centres[rng.random_range(0..self.centres.len())]);
        let (a, b) = normals.pair(rng);
        let noise = Vec3::new(a, b, normals.one(rng)) * self.bandwidth_m;
        sign * c + noise
    }
}

/// What is learned from labelled sequences: per edge (parent → child) a KDE of the child's
/// position minus the parent's, and per node a KDE of its frame-to-frame motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairwiseModel {
    /// The links, by name, in node order.
    pub links: Vec<String>,
    /// The edges `(parent, child)` with their displacement KDEs.
    pub edges: Vec<(usize, usize, Kde)>,
    /// Each node's motion KDE.
    pub time: Vec<Kde>,
    /// Training frames used.
    pub frames: usize,
    /// Each node's learned shape cue ([`LinkShape`]), from rendered training frames; empty
    /// when the model was learned from labels alone.
    #[serde(default)]
    pub shapes: Vec<LinkShape>,
    /// The point of each link the positions are of: what the trackers using the model
    /// track (a file without it is of the centres, as all were before joints).
    #[serde(default)]
    pub point: LinkPoint,
    /// The robot it was learnt for ([`Robot::fingerprint`]): a cache of an edited or
    /// another robot with the same link names is learnt again. A file without it (all
    /// written before robots other than the humanoid) is taken on its link names alone.
    #[serde(default)]
    pub robot: Option<String>,
}

impl PairwiseModel {
    /// Every how many frames of a training sequence are rendered to learn the shape cues.
    pub const SHAPE_STRIDE: usize = 4;

    /// Whether there is one well-formed shape cue per link.
    pub fn shapes_fit(&self) -> bool {
        self.shapes.len() == self.links.len() && self.shapes.iter().all(LinkShape::is_well_formed)
    }

    /// Learns the model from sequences of link positions (each a list of frames, each a
    /// position per link in node order, all of the links' `point`) on the graph of
    /// `robot`.
    pub fn learn(robot: &Robot, sequences: &[Vec<Vec<Vec3>>], point: LinkPoint) -> Self {
        let edges: Vec<(usize, usize)> = robot.edges();
        let n = robot.links.len();
        let mut pair_samples = vec![Vec::new(); edges.len()];
        let mut time_samples = vec![Vec::new(); n];
        let mut frames = 0;
        for seq in sequences {
            for (k, x) in seq.iter().enumerate() {
                frames += 1;
                for (e, &(p, c)) in edges.iter().enumerate() {
                    pair_samples[e].push(x[c] - x[p]);
                }
                if k > 0 {
                    for s in 0..n {
                        time_samples[s].push(x[s] - seq[k - 1][s]);
                    }
                }
            }
        }
        Self {
            links: robot.links.iter().map(|l| l.name.clone()).collect(),
            edges: edges
                .iter()
                .zip(&pair_samples)
                .map(|(&(p, c), s)| (p, c, Kde::fit(s, KDE_CENTRES, 0.02)))
                .collect(),
            time: time_samples
                .iter()
                .map(|s| Kde::fit(s, KDE_CENTRES, 0.01))
                .collect(),
            frames,
            shapes: Vec::new(),
            point,
            robot: Some(robot.fingerprint()),
        }
    }

    /// Learns each link's shape cue from rendered, labelled frames of `robot`: positives
    /// where a link is seen at its true `point` (the pixel there shows the link, or for a
    /// joint location the link or its parent), negatives on the other links' pixels and
    /// on random surface points (see [`LinkShape`]). Deterministic in the frames.
    pub fn learn_shapes(
        robot: &Robot,
        point: LinkPoint,
        frames: impl IntoIterator<Item = Frame>,
    ) -> Vec<LinkShape> {
        let radii = link_radii(robot);
        let n = robot.links.len();
        let mut positive = vec![ShapeCounts::default(); n];
        let mut negative = vec![ShapeCounts::default(); n];
        let mut rng = FilterRng::seed_from_u64(0x5_4A9E);
        let bounds = BpParams::default();
        // The labels of the pixels that show link s at its point: its own, and for a joint
        // location (on the boundary with the parent, often inside the parent's geometry)
        // its parent's too.
        let own: Vec<Vec<u16>> = (0..n)
            .map(|s| {
                let mut ids = vec![s as u16 + 1];
                if point == LinkPoint::Joint {
                    ids.extend(
                        robot
                            .joints
                            .iter()
                            .filter(|j| j.child == s)
                            .map(|j| j.parent as u16 + 1),
                    );
                }
                ids
            })
            .collect();
        for frame in frames {
            let (Some(depth), Some(labels)) = (frame.depth.as_ref(), frame.labels.as_ref()) else {
                continue;
            };
            let camera = frame.camera;
            let (w, h) = (camera.width as usize, camera.height as usize);
            let depth_m = depth.depth_m();
            if depth_m.len() != w * h || labels.labels.len() != w * h {
                continue;
            }
            let poses: Option<Vec<crate::Pose>> = robot
                .links
                .iter()
                .map(|l| frame.ground_truth(&l.name).copied())
                .collect();
            let Some(poses) = poses else { continue };
            let truth = robot.link_points(&poses, point);
            // A surface point at pixel (x, y), as the point of link s: behind the surface by
            // the link's radius, as the trackers' particles sit.
            let at = |x: usize, y: usize, s: usize| -> Option<Vec3> {
                let d = depth_m[y * w + x];
                (d.is_finite() && d > 0.0)
                    .then(|| camera.back_project(glam::Vec2::new(x as f32, y as f32), d + radii[s]))
            };
            let robot_pixels: Vec<usize> = (0..w * h).filter(|&i| labels.labels[i] > 0).collect();
            let random: Vec<usize> = (0..24)
                .map(|_| rng.random_range(0..w * h))
                .filter(|&i| {
                    let d = depth_m[i];
                    d.is_finite() && d >= bounds.bounds_min_m[2] && d <= bounds.bounds_max_m[2]
                })
                .collect();
            let on_robot: Vec<usize> = if robot_pixels.is_empty() {
                Vec::new()
            } else {
                (0..64)
                    .map(|_| robot_pixels[rng.random_range(0..robot_pixels.len())])
                    .collect()
            };
            for s in 0..n {
                let Some(c_px) = camera.project(truth[s]) else {
                    continue;
                };
                let (x, y) = (c_px.x.round(), c_px.y.round());
                if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                    let (x, y) = (x as usize, y as usize);
                    let seen = own[s].contains(&labels.labels[y * w + x]);
                    if let Some(cells) = at(x, y, s)
                        .filter(|_| seen)
                        .and_then(|c| shape_cells(&camera, depth_m, c, radii[s]))
                    {
                        positive[s].add(&cells);
                    }
                }
                for &i in on_robot.iter().chain(&random) {
                    if own[s].contains(&labels.labels[i]) {
                        continue;
                    }
                    if let Some(cells) =
                        at(i % w, i / w, s).and_then(|c| shape_cells(&camera, depth_m, c, radii[s]))
                    {
                        negative[s].add(&cells);
                    }
                }
            }
        }
        positive
            .iter()
            .zip(&negative)
            .map(|(p, q)| LinkShape::from_counts(p, q))
            .collect()
    }

    /// Learns the model of the links' `point` from the built-in training split
    /// (`builtin:lumber-train`: the eight training setups, every motion) of `robot`: the
    /// potentials and time samplers from every frame's labels, the shape cues from every
    /// [`Self::SHAPE_STRIDE`]-th frame rendered.
    pub fn learn_lumber_train(robot: &Robot, point: LinkPoint) -> Result<Self, BpError> {
        use crate::dataset::Sequence;
        use crate::dataset::lumber::{LumberScenario, LumberSynthSequence};
        let mut sequences = Vec::new();
        let mut rendered = Vec::new();
        for name in LumberScenario::split("lumber-train").unwrap_or_default() {
            let Some(scenario) = LumberScenario::named(&name) else {
                continue;
            };
            let seq = LumberSynthSequence::new(scenario, robot.clone());
            let mut frames = Vec::with_capacity(seq.len());
            for k in 0..seq.len() {
                let (poses, _) = seq
                    .labels(k)
                    .map_err(|e| BpError::Model(format!("{name}: {e}")))?;
                frames.push(robot.link_points(&poses, point));
            }
            sequences.push(frames);
            rendered.push(seq);
        }
        let mut model = Self::learn(robot, &sequences, point);
        // The shape cues need depth: every `SHAPE_STRIDE`-th frame of each sequence,
        // rendered one at a time as the learning takes them (not all held at once).
        let mut failure = None;
        let frames = rendered
            .iter()
            .flat_map(|seq| {
                (0..seq.len())
                    .step_by(Self::SHAPE_STRIDE)
                    .map(move |k| (seq, k))
            })
            .map_while(|(seq, k)| match seq.frame(k) {
                Ok(frame) => Some(frame),
                Err(e) => {
                    failure = Some(BpError::Model(format!("{}: {e}", seq.name())));
                    None
                }
            });
        model.shapes = Self::learn_shapes(robot, point, frames);
        match failure {
            Some(e) => Err(e),
            None => Ok(model),
        }
    }

    /// The model of the links' `point` cached at `path`, or learnt from
    /// `builtin:lumber-train` and written there when the file is absent, is for another
    /// robot (other link names or [`Robot::fingerprint`]) or point, or lacks well-formed
    /// shape cues (so that runs and evals do not
    /// retrain); `true` when it was learnt.
    pub fn cached(path: &Path, robot: &Robot, point: LinkPoint) -> Result<(Self, bool), BpError> {
        if path.exists() {
            let model = Self::load(path)?;
            let same_robot = model
                .robot
                .as_deref()
                .is_none_or(|f| f == robot.fingerprint());
            if model.links == robot.link_names()
                && same_robot
                && model.point == point
                && model.shapes_fit()
            {
                return Ok((model, false));
            }
        }
        let model = Self::learn_lumber_train(robot, point)?;
        model.save(path)?;
        Ok((model, true))
    }

    /// Reads a model written by [`PairwiseModel::save`].
    pub fn load(path: &Path) -> Result<Self, BpError> {
        let text = std::fs::read_to_string(path).map_err(|e| BpError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text).map_err(|e| BpError::Io {
            path: path.to_path_buf(),
            message: format!("not a pairwise model: {e}"),
        })
    }

    /// Writes the model as JSON.
    pub fn save(&self, path: &Path) -> Result<(), BpError> {
        let io = |e: &dyn std::fmt::Display| BpError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io(&e))?;
        }
        let json = serde_json::to_string(self).map_err(|e| io(&e))?;
        // Written beside and renamed into place, so that a run reading the cache while
        // another writes it never sees half a file.
        let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
        std::fs::write(&tmp, json).map_err(|e| io(&e))?;
        std::fs::rename(&tmp, path).map_err(|e| io(&e))
    }
}

/// The unary evidence of a link position: the link as a sphere of radius `r` at the
/// position, sampled on a grid of pixels over its projected disc, and the link's learned
/// shape cue ([`LinkShape`]) read around it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SphereEvidence {
    /// Support tolerance τ, metres.
    pub tolerance_m: f64,
    /// Width of the likelihood in the unexplained share.
    pub support_sigma: f64,
    /// Weight of ambiguous pixels in the unexplained share.
    pub ambiguity_weight: f64,
    /// Grid samples per side of the disc.
    pub samples: usize,
    /// The shape cue's log ratio is divided by this before it becomes a probability (the
    /// distances it sums are not independent).
    pub shape_temperature: f64,
}

impl Default for SphereEvidence {
    fn default() -> Self {
        Self {
            tolerance_m: 0.04,
            support_sigma: 0.2,
            ambiguity_weight: 0.3,
            samples: 7,
            shape_temperature: 2.0,
        }
    }
}

impl SphereEvidence {
    /// `(L, C, A)` of a sphere of `radius_m` at `centre` (camera frame) on `depth_m`. With
    /// a `shape` cue, the cue's probability `p` that the surface around is this link's
    /// weighs the supported share `s`: `L` is multiplied by `1 − s + 2ps` (even odds leave
    /// it unchanged, a sure "another part" removes the support) and `s (1 − p)` is added
    /// to the doubt (the sensor sees a surface there, but one shaped like another part).
    pub fn score(
        &self,
        camera: &PinholeCamera,
        depth_m: &[f32],
        centre: Vec3,
        radius_m: f32,
        shape: Option<&LinkShape>,
    ) -> Evidence {
        let none = Evidence::new(0.0, 0.0, 1.0);
        if centre.z <= radius_m + 0.05 {
            return none;
        }
        let Some(c_px) = camera.project(centre) else {
            return none;
        };
        let rho = camera.fx * radius_m / centre.z;
        let k = self.samples.max(2);
        let (w, h) = (camera.width as i64, camera.height as i64);
        let tau = self.tolerance_m as f32;
        let (mut support, mut doubt, mut ambiguity) = (0u32, 0u32, 0u32);
        let c2 = centre.length_squared() - radius_m * radius_m;
        for a in 0..k {
            for b in 0..k {
                // The disc's core (half its radius): a thin link seen a little off its
                // axis still has its core on the link, where the rim would be background.
                let u = (2.0 * (a as f32 + 0.5) / k as f32 - 1.0) * 0.5;
                let v = (2.0 * (b as f32 + 0.5) / k as f32 - 1.0) * 0.5;
                if u * u + v * v > 0.25 {
                    continue;
                }
                let px = c_px + glam::Vec2::new(u, v) * rho;
                let (x, y) = (px.x.round() as i64, px.y.round() as i64);
                if x < 0 || y < 0 || x >= w || y >= h {
                    ambiguity += 1;
                    continue;
                }
                // The ray through the pixel meets the sphere's front at depth z.
                let ray = camera.back_project(px, 1.0).normalize_or_zero();
                let dc = ray.dot(centre);
                let disc = dc * dc - c2;
                if disc < 0.0 {
                    continue;
                }
                let z = (dc - disc.sqrt()) * ray.z;
                let d = depth_m[(y * w + x) as usize];
                if !(d.is_finite() && d > 0.0) {
                    ambiguity += 1;
                } else if (d - z).abs() <= tau {
                    support += 1;
                } else if d > z + tau {
                    doubt += 1;
                } else {
                    ambiguity += 1;
                }
            }
        }
        let total = support + doubt + ambiguity;
        if total == 0 {
            return none;
        }
        let n = f64::from(total);
        let (s, mut c, a) = (
            f64::from(support) / n,
            f64::from(doubt) / n,
            f64::from(ambiguity) / n,
        );
        let l = unexplained_likelihood(c + self.ambiguity_weight * a, self.support_sigma);
        let shaped = shape.filter(|_| support > 0).and_then(|shape| {
            shape_cells(camera, depth_m, centre, radius_m)
                .map(|cells| shape.probability(&cells, self.shape_temperature))
        });
        let Some(p) = shaped else {
            return Evidence::new(l, c, a);
        };
        // The supported share's weight moves by 2p (even odds leave it as it is); its
        // 1 − p becomes doubt.
        c += s * (1.0 - p);
        Evidence::new(l * (1.0 - s + 2.0 * p * s), c, a)
    }
}

/// Each link's size for the unary: half its bounding box's middle extent, within
/// [3, 10] cm.
pub fn link_radii(robot: &Robot) -> Vec<f32> {
    robot
        .links
        .iter()
        .map(|l| (0.5 * sorted_extents(&l.mesh)[1]).clamp(0.03, 0.1))
        .collect()
}

/// The reinvigoration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "lowercase")]
pub enum BpRule {
    /// DNBP's fixed schedule: a share `1 − λ^t` from the belief, the rest uniform.
    Dnbp {
        /// λ.
        lambda: f64,
    },
    /// WAGER-DNBP: α, β, γ from the evidence (eqs. 5.4–5.6), messages weighted by 1 − A.
    Wager,
}

impl BpRule {
    /// The rule's name (`dnbp`, `wager`).
    pub fn name(&self) -> &'static str {
        match self {
            BpRule::Dnbp { .. } => "dnbp",
            BpRule::Wager => "wager",
        }
    }

    /// The rule called `name`, with defaults.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "dnbp" => Some(BpRule::Dnbp { lambda: 0.9 }),
            "wager" => Some(BpRule::Wager),
            _ => None,
        }
    }
}

/// Parameters of a BP tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BpParams {
    /// Particles per node.
    pub particles: usize,
    /// Pairs of message sweeps per frame (leaves → root → leaves; one is exact on a tree
    /// for the current particles).
    pub passes: usize,
    /// The scene bounds of uniform samples (camera frame), metres: min corner.
    pub bounds_min_m: [f32; 3],
    /// Max corner.
    pub bounds_max_m: [f32; 3],
    /// The unary evidence.
    pub evidence: SphereEvidence,
    /// Divide each particle's belief and message weight by the density of the proposal
    /// it was drawn from (particle BP's importance weights, see [`belief_weights`]), so
    /// that particles drawn from a neighbour's message or from the node's own previous
    /// belief do not count that message or belief twice. Off, a particle weighs
    /// `φ Π m` alone, as eq. 5.1 reads without a proposal.
    pub importance_correction: bool,
}

impl Default for BpParams {
    fn default() -> Self {
        Self {
            particles: 100,
            passes: 1,
            bounds_min_m: [-1.6, -1.2, 1.6],
            bounds_max_m: [1.6, 1.3, 4.0],
            evidence: SphereEvidence::default(),
            importance_correction: true,
        }
    }
}

/// The shares of eq. 5.4–5.6 for a node: `α` from its support and doubt sums, `β` from its
/// neighbours' `α`, `γ = 1 − α − β`.
pub fn wager_shares(sum_l: f64, sum_c: f64, neighbour_alphas: &[f64]) -> (f64, f64, f64) {
    let alpha = if sum_l + sum_c > 0.0 {
        (sum_l / (sum_l + sum_c)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mean_n = if neighbour_alphas.is_empty() {
        0.0
    } else {
        neighbour_alphas.iter().sum::<f64>() / neighbour_alphas.len() as f64
    };
    let beta = (1.0 - alpha) * mean_n.clamp(0.0, 1.0);
    let gamma = (1.0 - alpha - beta).max(0.0);
    (alpha, beta, gamma)
}

/// The first index whose cumulative weight exceeds `threshold` (the last one when none
/// does; 0 for no weights): sampling in proportion to `weights` with a uniform
/// `threshold` in `[0, Σ weights)`.
fn pick(weights: impl IntoIterator<Item = f64>, threshold: f64) -> usize {
    let mut acc = 0.0;
    let mut last = 0;
    for (i, w) in weights.into_iter().enumerate() {
        acc += w;
        last = i;
        if threshold < acc {
            return i;
        }
    }
    last
}

/// A mesh's bounding-box extents, smallest first.
fn sorted_extents(mesh: &crate::mesh::TriangleMesh) -> [f32; 3] {
    let e = mesh.bounds().map_or(Vec3::splat(0.06), |b| b.extent());
    let mut v = [e.x, e.y, e.z];
    v.sort_by(f32::total_cmp);
    v
}

/// Integer counts for shares summing to one, summing to `n` (largest remainders; ties to
/// the earlier share).
pub fn split_counts(shares: [f64; 3], n: usize) -> [usize; 3] {
    let total: f64 = shares.iter().map(|s| s.max(0.0)).sum();
    if total <= 0.0 {
        return [0, 0, n];
    }
    let exact: Vec<f64> = shares
        .iter()
        .map(|s| s.max(0.0) / total * n as f64)
        .collect();
    let mut counts = [0usize; 3];
    for k in 0..3 {
        counts[k] = exact[k].floor() as usize;
    }
    let mut left = n - counts.iter().sum::<usize>();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| {
        let ra = exact[a] - exact[a].floor();
        let rb = exact[b] - exact[b].floor();
        rb.total_cmp(&ra).then(a.cmp(&b))
    });
    for &k in order.iter().cycle() {
        if left == 0 {
            break;
        }
        counts[k] += 1;
        left -= 1;
    }
    counts
}

/// A tree over the nodes, with the order its messages are computed in.
#[derive(Debug, Clone)]
pub struct BpTree {
    /// Per node: (neighbour, edge, sign of the edge's displacement from the neighbour).
    neighbours: Vec<Vec<(usize, usize, f32)>>,
    /// Directed messages `(from, to)` in the order they are computed: leaves to root,
    /// then root to leaves.
    schedule: Vec<(usize, usize)>,
    /// Nodes breadth-first from the root.
    bfs: Vec<usize>,
    /// Each node's parent with the edge to it.
    parent: Vec<Option<(usize, usize)>>,
}

impl BpTree {
    /// The tree of `nodes` nodes with the directed `edges` `(parent, child)`; edge `e`'s
    /// displacement is child − parent. An edge naming a missing node is an error.
    pub fn new(nodes: usize, edges: &[(usize, usize)]) -> Result<Self, BpError> {
        let mut neighbours = vec![Vec::new(); nodes];
        for (e, &(p, c)) in edges.iter().enumerate() {
            if p >= nodes || c >= nodes {
                return Err(BpError::Model(format!("edge {e} names a missing link")));
            }
            // Child = parent + δ: from the parent's side the sign is +1.
            neighbours[c].push((p, e, 1.0));
            neighbours[p].push((c, e, -1.0));
        }
        // Breadth-first from the root (the node that is no edge's child).
        let root = (0..nodes)
            .find(|&v| edges.iter().all(|&(_, c)| c != v))
            .unwrap_or(0);
        let mut bfs = Vec::with_capacity(nodes);
        let mut seen = vec![false; nodes];
        if nodes > 0 {
            bfs.push(root);
            seen[root] = true;
        }
        let mut k = 0;
        while k < bfs.len() {
            let v = bfs[k];
            for &(u, _, _) in &neighbours[v] {
                if !seen[u] {
                    seen[u] = true;
                    bfs.push(u);
                }
            }
            k += 1;
        }
        let parent: Vec<Option<(usize, usize)>> = (0..nodes)
            .map(|v| {
                edges
                    .iter()
                    .position(|&(_, c)| c == v)
                    .map(|e| (edges[e].0, e))
            })
            .collect();
        let mut schedule: Vec<(usize, usize)> = bfs
            .iter()
            .rev()
            .filter_map(|&v| parent[v].map(|(p, _)| (v, p)))
            .collect();
        schedule.extend(bfs.iter().filter_map(|&v| parent[v].map(|(p, _)| (p, v))));
        Ok(Self {
            neighbours,
            schedule,
            bfs,
            parent,
        })
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.neighbours.len()
    }

    /// True for a tree of no nodes.
    pub fn is_empty(&self) -> bool {
        self.neighbours.is_empty()
    }
}

/// One frame's particles with their scores: what [`belief_weights`] weighs.
#[derive(Debug, Clone, Copy)]
pub struct BeliefInputs<'a> {
    /// Per edge of the tree, the pairwise density `ψ` of the child's position minus the
    /// parent's.
    pub pairwise: &'a [&'a Kde],
    /// Per node, its particles.
    pub particles: &'a [Vec<Vec3>],
    /// Per node and particle, `ln φ` (the unary's `L`).
    pub log_unary: &'a [Vec<f64>],
    /// Per node and particle, the log of the extra weight it carries as a message's
    /// sender: `ln(1 − A)` for WAGER (eq. 5.7), 0 for DNBP.
    pub log_sender: &'a [Vec<f64>],
    /// Per node and particle, the log density of the proposal the particle was drawn
    /// from, so that a particle weighs `target / proposal`; `None` weighs each particle
    /// by the target alone, as though the particles had been drawn uniformly.
    pub log_proposal: Option<&'a [Vec<f64>]>,
    /// Pairs of sweeps (one is exact on a tree for the given particles).
    pub passes: usize,
}

/// Replaces each log weight by `exp(v − max)` (all by 1 when no weight is finite) and
/// returns their sum: unnormalised weights that neither overflow nor all underflow.
/// Unlike [`crate::filter::normalize_log_weights`] it leaves the division to the caller,
/// which the messages need (they sum `w ψ` first and divide once).
fn exp_from_max(log_weights: &mut [f64]) -> f64 {
    let max = log_weights
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let mut total = 0.0;
    for v in log_weights {
        *v = if max.is_finite() {
            (*v - max).exp()
        } else {
            1.0
        };
        total += *v;
    }
    total
}

/// Particle BP on a tree: the belief weights (summing to one per node) of eq. 5.1,
/// `bel(x_s) ∝ φ_s(x_s) Π_r m_rs(x_s)`, with the messages of eq. 5.2 (5.7 with the
/// sender weights) `m_rs(x_s) = Σ_j ω_r^j ψ_rs(x_s − x_r^j)`,
/// `ω_r^j ∝ φ_r(x_r^j) Π_{u ∈ ρ(r)∖s} m_ur(x_r^j) / q_r(x_r^j)`, where `q` is the density
/// of each node's proposal (Ihler & McAllester's particle BP). Dividing by `q` is what
/// keeps a particle drawn from a neighbour's message from counting that message twice,
/// once in where it was drawn and once in its weight; the belief weight is divided by `q`
/// likewise. Computed in log space.
pub fn belief_weights(tree: &BpTree, inputs: &BeliefInputs<'_>) -> Vec<Vec<f64>> {
    let n_nodes = tree.len();
    let len = |s: usize| inputs.particles[s].len();
    let log_q = |s: usize, i: usize| inputs.log_proposal.map_or(0.0, |q| q[s][i]);
    let mut log_messages: Vec<Vec<Vec<f64>>> = (0..n_nodes)
        .map(|s| vec![vec![0.0; len(s)]; tree.neighbours[s].len()])
        .collect();
    let densities: Vec<KernelSum> = inputs
        .pairwise
        .iter()
        .map(|k| KernelSum::density(k))
        .collect();
    for _ in 0..inputs.passes.max(1) {
        for &(r, s) in &tree.schedule {
            let Some(k) = tree.neighbours[s].iter().position(|&(u, _, _)| u == r) else {
                continue;
            };
            let (_, e, sign) = tree.neighbours[s][k];
            // Sender weights: unary × messages from r's other neighbours (× 1 − A) ÷ q.
            let mut log_w: Vec<f64> = (0..len(r))
                .map(|j| {
                    let mut v = inputs.log_unary[r][j] + inputs.log_sender[r][j] - log_q(r, j);
                    for (kk, &(u, _, _)) in tree.neighbours[r].iter().enumerate() {
                        if u != s {
                            v += log_messages[r][kk][j];
                        }
                    }
                    v
                })
                .collect();
            let total = exp_from_max(&mut log_w);
            let kernels = &densities[e];
            let senders = &inputs.particles[r];
            // δ from r to s: child − parent = sign · (x_s − x_r).
            let message: Vec<f64> = inputs.particles[s]
                .par_iter()
                .with_min_len(8)
                .map(|&xs| {
                    let m = kernels.weighted(xs, sign, senders, &log_w, 1e-12 * total, Kde::FLOOR);
                    (m / total.max(1e-300)).max(1e-300).ln()
                })
                .collect();
            log_messages[s][k] = message;
        }
    }
    (0..n_nodes)
        .map(|s| {
            let mut log_b: Vec<f64> = (0..len(s))
                .map(|i| {
                    inputs.log_unary[s][i] - log_q(s, i)
                        + log_messages[s].iter().map(|m| m[i]).sum::<f64>()
                })
                .collect();
            let total = exp_from_max(&mut log_b);
            log_b.iter().map(|v| v / total.max(1e-300)).collect()
        })
        .collect()
}

/// One node's outcome of a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeReport {
    /// The link.
    pub link: String,
    /// Its particles (camera frame, metres).
    pub particles: Vec<[f32; 3]>,
    /// Their belief weights (summing to one).
    pub weights: Vec<f64>,
    /// Their evidence triples.
    pub evidence: Vec<Evidence>,
    /// Share of the particles from the node's own belief.
    pub alpha: f64,
    /// Share from the neighbours.
    pub beta: f64,
    /// Share uniform.
    pub gamma: f64,
    /// The estimate (camera frame, metres).
    pub estimate: [f32; 3],
}

/// One frame of a BP tracker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BpReport {
    /// The tracker's name.
    pub tracker: String,
    /// The frame.
    pub frame: usize,
    /// Its time, seconds.
    pub time_s: f64,
    /// The point of each link the nodes' particles and estimates are of.
    pub point: LinkPoint,
    /// Per node.
    pub nodes: Vec<NodeReport>,
}

/// A component of a node's proposal.
#[derive(Debug, Clone, Copy)]
enum Component {
    /// The node's previous belief moved by its time sampler.
    Own,
    /// A neighbour's particles moved by the edge's pairwise sampler: the neighbour's
    /// current particles in proportion to their `L` (`current`, the first frame) or its
    /// previous belief.
    Pair {
        node: usize,
        edge: usize,
        sign: f32,
        current: bool,
    },
    /// [`BpTracker::uniform`].
    Uniform,
}

/// The samplers' kernels of a frame's proposal densities, per node (time) and per edge.
struct Samplers {
    time: Vec<KernelSum>,
    edges: Vec<KernelSum>,
}

#[derive(Debug, Clone, Default)]
struct NodeSet {
    particles: Vec<Vec3>,
    weights: Vec<f64>,
    evidence: Vec<Evidence>,
}

/// The state of a [`BpTracker`] after a frame: every node's particle set, the RNG and the
/// frame count. Restoring it and stepping on gives, bit for bit, what the tracker gave
/// after the frame it was taken at.
#[derive(Debug, Clone)]
pub struct BpCheckpoint {
    nodes: Vec<NodeSet>,
    rng: FilterRng,
    frames_done: usize,
}

/// Belief propagation tracking of a robot's links.
pub struct BpTracker {
    name: String,
    rule: BpRule,
    params: BpParams,
    model: PairwiseModel,
    radii_m: Vec<f32>,
    tree: BpTree,
    nodes: Vec<NodeSet>,
    seed: u64,
    rng: FilterRng,
    normals: NormalSampler,
    frames_done: usize,
    unary: Option<Arc<LearnedUnary>>,
}

impl BpTracker {
    /// A tracker of `robot`'s links with a learned `model` (its links must be the robot's).
    pub fn new(
        name: impl Into<String>,
        robot: &Robot,
        model: PairwiseModel,
        rule: BpRule,
        params: BpParams,
        seed: u64,
    ) -> Result<Self, BpError> {
        let names: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        if model.links != names || model.time.len() != names.len() {
            return Err(BpError::Model(
                "it was learned for another robot (its links differ)".into(),
            ));
        }
        let edges: Vec<(usize, usize)> = model.edges.iter().map(|(p, c, _)| (*p, *c)).collect();
        let tree = BpTree::new(names.len(), &edges)?;
        let radii_m = link_radii(robot);
        if !model.shapes.is_empty() && !model.shapes_fit() {
            return Err(BpError::Model(
                "its shape cues do not match the robot's links".into(),
            ));
        }
        Ok(Self {
            name: name.into(),
            rule,
            params,
            model,
            radii_m,
            tree,
            nodes: vec![NodeSet::default(); names.len()],
            seed,
            rng: FilterRng::seed_from_u64(seed),
            normals: NormalSampler::new(),
            frames_done: 0,
            unary: None,
        })
    }

    /// The same tracker scoring its particles with the learned unary of §5.3 instead of
    /// the sphere and shape cue; it must have been trained for `robot`.
    pub fn with_learned_unary(
        mut self,
        robot: &Robot,
        unary: Arc<LearnedUnary>,
    ) -> Result<Self, BpError> {
        unary
            .check_for(robot, self.model.point)
            .map_err(|e| BpError::Model(format!("the learned unary: {e}")))?;
        if robot.link_names() != self.model.links {
            return Err(BpError::Model(
                "the learned unary's robot is not the tracker's (its links differ)".into(),
            ));
        }
        self.unary = Some(unary);
        Ok(self)
    }

    /// The learned unary, when the tracker scores with it.
    pub fn learned_unary(&self) -> Option<&LearnedUnary> {
        self.unary.as_deref()
    }

    /// The tracker's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The rule.
    pub fn rule(&self) -> BpRule {
        self.rule
    }

    /// The parameters.
    pub fn params(&self) -> &BpParams {
        &self.params
    }

    /// Forgets every frame and restores the RNG to the seed.
    pub fn reset(&mut self) {
        self.nodes.iter_mut().for_each(|n| *n = NodeSet::default());
        self.rng = FilterRng::seed_from_u64(self.seed);
        self.frames_done = 0;
    }

    /// The state after the last step (see [`BpCheckpoint`]).
    pub fn checkpoint(&self) -> BpCheckpoint {
        BpCheckpoint {
            nodes: self.nodes.clone(),
            rng: self.rng.clone(),
            frames_done: self.frames_done,
        }
    }

    /// Puts the tracker back in the state of `checkpoint`.
    pub fn restore(&mut self, checkpoint: &BpCheckpoint) {
        self.nodes.clone_from(&checkpoint.nodes);
        self.rng = checkpoint.rng.clone();
        self.frames_done = checkpoint.frames_done;
    }

    /// Moves every particle of the given nodes by `offset_m` (to start them far from the
    /// truth in experiments).
    pub fn displace(&mut self, nodes: &[usize], offset_m: Vec3) {
        for &s in nodes {
            if let Some(n) = self.nodes.get_mut(s) {
                for p in &mut n.particles {
                    *p += offset_m;
                }
            }
        }
    }

    /// A "random" sample of node `s`: a pixel uniformly over the image (a point
    /// uniformly within it), at the sensor's depth there plus the link's radius (the
    /// tracked point one radius behind the surface seen: a link's centre, or roughly
    /// where a joint inside the body sits) with a spread of
    /// [`UNIFORM_DEPTH_SPREAD`] radii; where no pixel of a few tries has depth within the
    /// bounds, the last pixel at a depth uniformly within them. The analogue of DNBP's
    /// uniform samples over the image, for a 3D state; [`BpTracker::uniform_density`] is
    /// its density.
    fn uniform(&mut self, s: usize, camera: &PinholeCamera, depth_m: &[f32]) -> Vec3 {
        let lo = Vec3::from(self.params.bounds_min_m);
        let hi = Vec3::from(self.params.bounds_max_m);
        let r = self.radii_m.get(s).copied().unwrap_or(0.05);
        // Pixels whose surface lies inside the bounds, by rejection (a few tries).
        let (mut x, mut y, mut d) = (0, 0, 0.0f32);
        for _ in 0..UNIFORM_TRIES {
            x = self.rng.random_range(0..camera.width.max(1));
            y = self.rng.random_range(0..camera.height.max(1));
            d = depth_m
                .get((y * camera.width + x) as usize)
                .copied()
                .unwrap_or(0.0);
            if in_bounds(d, r, lo.z, hi.z) {
                break;
            }
        }
        let z = if in_bounds(d, r, lo.z, hi.z) {
            d + r + UNIFORM_DEPTH_SPREAD * r * self.normals.one(&mut self.rng)
        } else {
            lo.z + (hi.z - lo.z) * self.rng.random::<f32>()
        };
        let jitter = glam::Vec2::new(
            self.rng.random::<f32>() - 0.5,
            self.rng.random::<f32>() - 0.5,
        );
        camera.back_project(glam::Vec2::new(x as f32, y as f32) + jitter, z)
    }

    /// The density (per cubic metre) at `x` of [`BpTracker::uniform`]'s samples of node
    /// `s`, given the number of pixels `valid` whose depth lies within the bounds for the
    /// node's radius ([`BpTracker::valid_pixels`]).
    fn uniform_density(
        &self,
        s: usize,
        x: Vec3,
        camera: &PinholeCamera,
        depth_m: &[f32],
        valid: usize,
    ) -> f64 {
        let lo = self.params.bounds_min_m[2];
        let hi = self.params.bounds_max_m[2];
        let r = self.radii_m.get(s).copied().unwrap_or(0.05);
        let Some(px) = camera.project(x) else {
            return 0.0;
        };
        let (u, v) = ((px.x + 0.5).floor(), (px.y + 0.5).floor());
        if u < 0.0 || v < 0.0 || u >= camera.width as f32 || v >= camera.height as f32 {
            return 0.0;
        }
        let pixels = (camera.width as usize * camera.height as usize).max(1);
        let d = depth_m
            .get(v as usize * camera.width as usize + u as usize)
            .copied()
            .unwrap_or(0.0);
        // Every try misses the bounds with this probability; the last pixel is then one
        // uniformly of those that miss.
        let miss = (1.0 - valid as f64 / pixels as f64).powi(UNIFORM_TRIES as i32);
        // Pixel coordinates and depth to metres: |∂(u, v, z)/∂(x, y, z)| = fx fy / z².
        let z = f64::from(x.z);
        let jacobian = f64::from(camera.fx) * f64::from(camera.fy) / (z * z);
        if in_bounds(d, r, lo, hi) {
            let sigma = f64::from(UNIFORM_DEPTH_SPREAD * r);
            let t = (z - f64::from(d + r)) / sigma;
            let normal = (-0.5 * t * t).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt());
            (1.0 - miss) / valid.max(1) as f64 * jacobian * normal
        } else if (f64::from(lo)..=f64::from(hi)).contains(&z) && valid < pixels {
            miss / (pixels - valid) as f64 * jacobian / f64::from(hi - lo)
        } else {
            0.0
        }
    }

    /// Per node, the pixels of `depth_m` whose depth lies within the bounds for its radius
    /// (what [`BpTracker::uniform`] accepts).
    fn valid_pixels(&self, depth_m: &[f32]) -> Vec<usize> {
        let lo = self.params.bounds_min_m[2];
        let hi = self.params.bounds_max_m[2];
        let mut known: Vec<(u32, usize)> = Vec::new();
        self.radii_m
            .iter()
            .map(|&r| {
                if let Some(&(_, n)) = known.iter().find(|(bits, _)| *bits == r.to_bits()) {
                    return n;
                }
                let n = depth_m.iter().filter(|&&d| in_bounds(d, r, lo, hi)).count();
                known.push((r.to_bits(), n));
                n
            })
            .collect()
    }

    /// The unary evidence of node `s`'s particles `xs` on frame `frame`.
    fn score_node(
        &self,
        s: usize,
        xs: &[Vec3],
        camera: &PinholeCamera,
        depth_m: &[f32],
        frame: usize,
    ) -> Result<Vec<Evidence>, BpError> {
        if let Some(unary) = &self.unary {
            return unary
                .score(camera, depth_m, s, xs)
                .map_err(|e| BpError::Frame {
                    frame,
                    message: format!("link {}: {e}", self.model.links[s]),
                });
        }
        Ok(xs
            .iter()
            .map(|&x| {
                self.params.evidence.score(
                    camera,
                    depth_m,
                    x,
                    self.radii_m[s],
                    self.model.shapes.get(s),
                )
            })
            .collect())
    }

    /// The density at `x` of component `c` of node `s`'s proposal this frame.
    #[allow(clippy::too_many_arguments)]
    fn component_density(
        &self,
        s: usize,
        c: Component,
        samplers: &Samplers,
        x: Vec3,
        proposed: &[Vec<Vec3>],
        evidence: &[Vec<Evidence>],
        camera: &PinholeCamera,
        depth_m: &[f32],
        valid: usize,
    ) -> f64 {
        match c {
            Component::Own => {
                let set = &self.nodes[s];
                mixture_density(&samplers.time[s], 1.0, x, &set.particles, &set.weights)
            }
            Component::Pair {
                node,
                edge,
                sign,
                current,
            } => {
                let kde = &samplers.edges[edge];
                if current {
                    let l: Vec<f64> = evidence[node].iter().map(|e| e.likelihood).collect();
                    mixture_density(kde, sign, x, &proposed[node], &l)
                } else {
                    let set = &self.nodes[node];
                    mixture_density(kde, sign, x, &set.particles, &set.weights)
                }
            }
            Component::Uniform => self.uniform_density(s, x, camera, depth_m, valid),
        }
    }

    fn draw_from(&mut self, s: usize) -> Vec3 {
        let u: f64 = self.rng.random();
        let set = &self.nodes[s];
        let i = pick(set.weights.iter().copied(), u);
        set.particles.get(i).copied().unwrap_or(Vec3::ZERO)
    }

    /// One frame: proposal, unary, messages, beliefs, estimates.
    pub fn step(&mut self, frame: &Frame) -> Result<BpReport, BpError> {
        let depth = frame.depth.as_ref().ok_or_else(|| BpError::Frame {
            frame: frame.index,
            message: "belief propagation needs a depth image".into(),
        })?;
        let camera = frame.camera;
        if (depth.width(), depth.height()) != (camera.width, camera.height) {
            return Err(BpError::Frame {
                frame: frame.index,
                message: format!(
                    "depth image is {}×{} but the camera is {}×{}",
                    depth.width(),
                    depth.height(),
                    camera.width,
                    camera.height
                ),
            });
        }
        let n_nodes = self.nodes.len();
        let n = self.params.particles.max(1);
        let first = self.frames_done == 0;
        // 1. Shares and proposals, from the previous frame's sets.
        // Each node's support and doubt sums of the previous frame, and its α (eq. 5.4).
        let sums: Vec<(f64, f64)> = self
            .nodes
            .iter()
            .map(|set| {
                set.evidence
                    .iter()
                    .fold((0.0, 0.0), |(l, c), e| (l + e.likelihood, c + e.doubt))
            })
            .collect();
        let alphas_prev: Vec<f64> = sums
            .iter()
            .map(|&(l, c)| wager_shares(l, c, &[]).0)
            .collect();
        let shares: Vec<(f64, f64, f64)> = (0..n_nodes)
            .map(|s| match (first, self.rule) {
                (true, _) => (0.0, 0.0, 1.0),
                (false, BpRule::Dnbp { lambda }) => {
                    let keep = 1.0 - lambda.powi(self.frames_done as i32);
                    (keep, 0.0, 1.0 - keep)
                }
                (false, BpRule::Wager) => {
                    let na: Vec<f64> = self.tree.neighbours[s]
                        .iter()
                        .map(|&(r, _, _)| alphas_prev[r])
                        .collect();
                    wager_shares(sums[s].0, sums[s].1, &na)
                }
            })
            .collect();
        let mut proposed: Vec<Vec<Vec3>> = vec![Vec::new(); n_nodes];
        // What each node's particles were drawn from: (share, component).
        let mut mixtures: Vec<Vec<(f64, Component)>> = vec![Vec::new(); n_nodes];
        // The first frame scores its particles as it draws them; later frames score after.
        let mut first_evidence: Option<Vec<Vec<Evidence>>> = None;
        if first {
            // The first frame, from the root down: the root uniformly, each other node
            // half uniformly and half from its parent's particles (in proportion to their
            // likelihood) moved by the learned pairwise sampler, so that the first beliefs
            // are chains hanging from a located root rather than scattered parts.
            let mut scored: Vec<Vec<Evidence>> = vec![Vec::new(); n_nodes];
            for k in 0..self.tree.bfs.len() {
                let s = self.tree.bfs[k];
                let mut next = Vec::with_capacity(n);
                if let Some((p, e)) = self.tree.parent[s] {
                    let total: f64 = scored[p].iter().map(|x| x.likelihood).sum();
                    for _ in 0..n / 2 {
                        let u = self.rng.random::<f64>() * total;
                        let j = pick(scored[p].iter().map(|x| x.likelihood), u);
                        let from = proposed[p].get(j).copied().unwrap_or(Vec3::ZERO);
                        let d = self.model.edges[e]
                            .2
                            .sample(&mut self.rng, &mut self.normals, 1.0);
                        next.push(from + d);
                    }
                    mixtures[s].push((
                        (n / 2) as f64 / n as f64,
                        Component::Pair {
                            node: p,
                            edge: e,
                            sign: 1.0,
                            current: true,
                        },
                    ));
                }
                let uniform = n - next.len();
                while next.len() < n {
                    let x = self.uniform(s, &camera, depth.depth_m());
                    next.push(x);
                }
                mixtures[s].push((uniform as f64 / n as f64, Component::Uniform));
                scored[s] = self.score_node(s, &next, &camera, depth.depth_m(), frame.index)?;
                proposed[s] = next;
            }
            first_evidence = Some(scored);
        }
        for s in 0..n_nodes {
            if first {
                break;
            }
            let (a, b, g) = shares[s];
            let [n_prop, n_pair, _] = split_counts([a, b, g], n);
            let mut next = Vec::with_capacity(n);
            for _ in 0..n_prop {
                let x = self.draw_from(s);
                let d = self.model.time[s].sample(&mut self.rng, &mut self.normals, 1.0);
                next.push(x + d);
            }
            mixtures[s].push((n_prop as f64 / n as f64, Component::Own));
            // Neighbours are chosen in proportion to their α (uniformly when all are 0).
            let total: f64 = self.tree.neighbours[s]
                .iter()
                .map(|&(r, _, _)| alphas_prev[r])
                .sum();
            let weights: Vec<f64> = self.tree.neighbours[s]
                .iter()
                .map(|&(r, _, _)| if total > 0.0 { alphas_prev[r] } else { 1.0 })
                .collect();
            let span = if total > 0.0 {
                total
            } else {
                weights.len() as f64
            };
            for _ in 0..n_pair {
                let u: f64 = self.rng.random::<f64>() * span;
                let x = if weights.is_empty() {
                    self.uniform(s, &camera, depth.depth_m())
                } else {
                    let (r, e, sign) = self.tree.neighbours[s][pick(weights.iter().copied(), u)];
                    let from = self.draw_from(r);
                    from + self.model.edges[e]
                        .2
                        .sample(&mut self.rng, &mut self.normals, sign)
                };
                next.push(x);
            }
            let mut uniform = n - next.len();
            if weights.is_empty() {
                uniform += n_pair;
            } else {
                for (&(r, e, sign), w) in self.tree.neighbours[s].iter().zip(&weights) {
                    mixtures[s].push((
                        n_pair as f64 / n as f64 * w / span,
                        Component::Pair {
                            node: r,
                            edge: e,
                            sign,
                            current: false,
                        },
                    ));
                }
            }
            mixtures[s].push((uniform as f64 / n as f64, Component::Uniform));
            while next.len() < n {
                let x = self.uniform(s, &camera, depth.depth_m());
                next.push(x);
            }
            proposed[s] = next;
        }
        // 2. Unary evidence.
        let evidence: Vec<Vec<Evidence>> = match first_evidence {
            Some(e) => e,
            None => proposed
                .iter()
                .enumerate()
                .map(|(s, ps)| self.score_node(s, ps, &camera, depth.depth_m(), frame.index))
                .collect::<Result<_, _>>()?,
        };
        // 3. The proposal's density at each particle, for the importance weights.
        let log_proposal: Option<Vec<Vec<f64>>> = self.params.importance_correction.then(|| {
            let valid = self.valid_pixels(depth.depth_m());
            let samplers = Samplers {
                time: self.model.time.iter().map(KernelSum::sampler).collect(),
                edges: self
                    .model
                    .edges
                    .iter()
                    .map(|(_, _, k)| KernelSum::sampler(k))
                    .collect(),
            };
            (0..n_nodes)
                .into_par_iter()
                .map(|s| {
                    proposed[s]
                        .par_iter()
                        .with_min_len(8)
                        .map(|&x| {
                            let q: f64 = mixtures[s]
                                .iter()
                                .filter(|(share, _)| *share > 0.0)
                                .map(|&(share, c)| {
                                    share
                                        * self.component_density(
                                            s,
                                            c,
                                            &samplers,
                                            x,
                                            &proposed,
                                            &evidence,
                                            &camera,
                                            depth.depth_m(),
                                            valid[s],
                                        )
                                })
                                .sum();
                            q.max(1e-300).ln()
                        })
                        .collect()
                })
                .collect()
        });
        // 4. Messages and beliefs.
        let wager = self.rule == BpRule::Wager;
        let log_unary: Vec<Vec<f64>> = evidence
            .iter()
            .map(|es| es.iter().map(|e| e.likelihood.max(1e-300).ln()).collect())
            .collect();
        let log_sender: Vec<Vec<f64>> = evidence
            .iter()
            .map(|es| {
                es.iter()
                    .map(|e| {
                        if wager {
                            (1.0 - e.ambiguity).max(1e-6).ln()
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let pairwise: Vec<&Kde> = self.model.edges.iter().map(|(_, _, k)| k).collect();
        let beliefs = belief_weights(
            &self.tree,
            &BeliefInputs {
                pairwise: &pairwise,
                particles: &proposed,
                log_unary: &log_unary,
                log_sender: &log_sender,
                log_proposal: log_proposal.as_deref(),
                passes: self.params.passes,
            },
        );
        // 5. Estimates.
        let mut reports = Vec::with_capacity(n_nodes);
        for (s, weights) in beliefs.into_iter().enumerate() {
            // The estimate: the weighted mean of the particles near the heaviest one (a
            // mode, not the mean of several).
            let best = weights
                .iter()
                .enumerate()
                .fold((0, f64::NEG_INFINITY), |(bi, bw), (i, &w)| {
                    if w > bw { (i, w) } else { (bi, bw) }
                })
                .0;
            let mode = proposed[s][best];
            let (sum, mass) =
                proposed[s]
                    .iter()
                    .zip(&weights)
                    .fold((Vec3::ZERO, 0.0f64), |(acc, m), (x, w)| {
                        if (*x - mode).length() <= ESTIMATE_RADIUS_M {
                            (acc + *x * (*w as f32), m + w)
                        } else {
                            (acc, m)
                        }
                    });
            let estimate = if mass > 0.0 { sum / mass as f32 } else { mode };
            let (a, b, g) = shares[s];
            reports.push(NodeReport {
                link: self.model.links[s].clone(),
                particles: proposed[s].iter().map(|p| p.to_array()).collect(),
                weights: weights.clone(),
                evidence: evidence[s].clone(),
                alpha: a,
                beta: b,
                gamma: g,
                estimate: estimate.to_array(),
            });
            self.nodes[s] = NodeSet {
                particles: proposed[s].clone(),
                weights,
                evidence: evidence[s].clone(),
            };
        }
        self.frames_done += 1;
        Ok(BpReport {
            tracker: self.name.clone(),
            frame: frame.index,
            time_s: frame.time_s,
            point: self.model.point,
            nodes: reports,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code

    use super::*;

    /// The share of `samples` in the box `[lo, hi]`, and the integral of `density` over
    /// it by Monte Carlo with `m` uniform points (its own generator).
    fn share_and_integral(
        samples: &[Vec3],
        lo: Vec3,
        hi: Vec3,
        m: usize,
        density: impl Fn(Vec3) -> f64,
    ) -> (f64, f64) {
        let inside = |x: &Vec3| x.cmpge(lo).all() && x.cmplt(hi).all();
        let share = samples.iter().filter(|x| inside(x)).count() as f64 / samples.len() as f64;
        let mut rng = FilterRng::seed_from_u64(99);
        let volume = f64::from((hi - lo).x * (hi - lo).y * (hi - lo).z);
        let sum: f64 = (0..m)
            .map(|_| {
                let u = Vec3::new(rng.random(), rng.random(), rng.random());
                density(lo + (hi - lo) * u)
            })
            .sum();
        (share, volume * sum / m as f64)
    }

    /// The uniform sampler's density is its samples' density: over boxes around the
    /// surface it lands on and far behind it (where the fallback depths go), the share of
    /// samples in the box matches the density's integral over it.
    #[test]
    fn the_uniform_density_is_the_samplers() {
        let robot = crate::robot::humanoid().unwrap();
        let names: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        let kde = Kde {
            centres: vec![[0.0, 0.1, 0.0]],
            bandwidth_m: 0.03,
        };
        let model = PairwiseModel {
            links: names.clone(),
            edges: robot
                .edges()
                .into_iter()
                .map(|(p, c)| (p, c, kde.clone()))
                .collect(),
            time: vec![kde.clone(); names.len()],
            frames: 0,
            shapes: Vec::new(),
            point: LinkPoint::Centre,
            robot: None,
        };
        let mut tracker =
            BpTracker::new("t", &robot, model, BpRule::Wager, BpParams::default(), 3).unwrap();
        let camera = PinholeCamera {
            fx: 60.0,
            fy: 60.0,
            cx: 32.0,
            cy: 24.0,
            width: 64,
            height: 48,
        };
        // A 10 × 6 pixel block at 2 m (2 % of the image), the rest beyond the bounds or
        // missing: most tries miss, so both branches are drawn.
        let depth: Vec<f32> = (0..64 * 48)
            .map(|i| {
                let (x, y) = (i % 64, i / 64);
                if (40..50).contains(&x) && (10..16).contains(&y) {
                    2.0
                } else if x < 8 {
                    f32::NAN
                } else {
                    5.0
                }
            })
            .collect();
        let s = 0;
        let valid = tracker.valid_pixels(&depth)[s];
        assert_eq!(valid, 60);
        let samples: Vec<Vec3> = (0..200_000)
            .map(|_| tracker.uniform(s, &camera, &depth))
            .collect();
        let density = |x: Vec3| tracker.uniform_density(s, x, &camera, &depth, valid);
        let boxes = [
            // The block's surface, pushed back by the radius.
            (Vec3::new(0.2, -0.55, 1.9), Vec3::new(0.7, -0.2, 2.35)),
            // Its front half only.
            (
                Vec3::new(0.2, -0.55, 1.9),
                Vec3::new(0.7, -0.2, 2.0 + tracker.radii_m[s]),
            ),
            // Far behind, all over the image.
            (Vec3::new(-2.4, -1.8, 2.5), Vec3::new(2.4, 1.8, 4.1)),
            // The left quarter, every depth.
            (Vec3::new(-2.4, -1.8, 1.5), Vec3::new(-0.5, 1.8, 4.1)),
        ];
        for (lo, hi) in boxes {
            let (share, integral) = share_and_integral(&samples, lo, hi, 400_000, density);
            assert!(share > 0.05, "{lo} {hi}: {share}");
            assert!(
                (share - integral).abs() < 0.01 + 0.03 * share,
                "{lo}–{hi}: samples {share:.4}, density {integral:.4}"
            );
        }
    }

    /// A KDE's sampler density is what its sampler draws, in either direction.
    #[test]
    fn the_kde_sampler_density_is_the_samplers() {
        let kde = Kde {
            centres: vec![[0.2, 0.0, 0.0], [0.0, -0.1, 0.05]],
            bandwidth_m: 0.04,
        };
        let mut rng = FilterRng::seed_from_u64(5);
        let normals = NormalSampler::new();
        let mut normals = normals;
        for sign in [1.0f32, -1.0] {
            let samples: Vec<Vec3> = (0..100_000)
                .map(|_| kde.sample(&mut rng, &mut normals, sign))
                .collect();
            let density = |x: Vec3| kde.sampler_density(sign * x);
            for (lo, hi) in [
                (Vec3::splat(-0.5), Vec3::splat(0.5)),
                (Vec3::new(0.1, -0.1, -0.1), Vec3::new(0.3, 0.1, 0.1)),
                (Vec3::new(-0.3, -0.1, -0.1), Vec3::new(-0.1, 0.1, 0.1)),
            ] {
                let (share, integral) = share_and_integral(&samples, lo, hi, 400_000, density);
                assert!(
                    (share - integral).abs() < 0.01 + 0.03 * share,
                    "sign {sign}, {lo}–{hi}: samples {share:.4}, density {integral:.4}"
                );
            }
        }
    }
}
