//! [`RunSpec`]: everything a run is a function of, as one serde struct, and its resolution
//! into a [`Run`] ([`RunSpec::open`]), done here once for every front end.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use super::{DetectorSetup, Prepare, Run, Tracker};
use crate::bp::{BpParams, BpReport, BpRule, BpTracker, PairwiseModel};
use crate::config::{ConfigError, EvidenceConfig, TrackerConfig};
use crate::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use crate::dataset::detector::{DetectorParams, SimulatedDetector, longest_axis};
use crate::dataset::lumber::{AZURE_KINECT, LumberScenario, LumberSequence, LumberSynthSequence};
use crate::dataset::{DatasetError, Frame, ObjectInfo, Sequence};
use crate::eval::ModelPoints;
use crate::evidence::{DepthEvidence, EvidenceModel};
use crate::filter::{
    CodebookCandidate, DepthSource, GaussianCandidate, GaussianParams, ParticleFilter, RbpfParams,
    RbpfTracker, ResamplingScheme, RotationSource, StepReport,
};
use crate::learn::NetworkDevice;
use crate::mesh::TriangleMesh;
use crate::robot::{LinkPoint, Robot};
use crate::session::{Mode, SessionError, evidence_model, learn_colours, open_sequence};

/// Why a spec could not be resolved into a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpecError {
    /// The spec asks for something that does not exist or does not fit together.
    #[error("{0}")]
    Invalid(String),
    /// The sequence or its object could not be opened.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A tracker config file is bad.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A tracker could not be built.
    #[error("tracker `{tracker}`: {message}")]
    Tracker {
        /// The tracker.
        tracker: String,
        /// What is wrong.
        message: String,
    },
    /// The sequence could not be read to resolve the spec (frame 0 for the colours).
    #[error("{0}")]
    Dataset(#[from] DatasetError),
    /// The articulated trackers' potentials could not be read, learnt or written.
    #[error("the pairwise potentials: {0}")]
    Potentials(String),
    /// A spec file could not be read, parsed or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn invalid(message: impl Into<String>) -> SpecError {
    SpecError::Invalid(message.into())
}

/// Where the boxes and per-frame pose estimates of recorded sequences come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectorSource {
    /// The dataset's own box files (no pose estimates).
    #[default]
    Dataset,
    /// The simulated detector ([`SimulatedDetector`]) calibrated to PoseCNN
    /// ([`DetectorParams::posecnn`]), seeded by the run's seed; replaces the dataset's
    /// boxes and estimates.
    Sim,
    /// The simulated detector with the near-perfect estimates of earlier versions
    /// ([`DetectorParams::ideal`]), seeded by the run's seed.
    Ideal,
}

impl DetectorSource {
    /// Parses `dataset`, `sim` or `ideal`.
    pub fn parse(s: &str) -> Result<Self, SpecError> {
        match s {
            "dataset" => Ok(Self::Dataset),
            "sim" => Ok(Self::Sim),
            "ideal" => Ok(Self::Ideal),
            other => Err(invalid(format!(
                "--detector `{other}`: expected dataset, sim or ideal"
            ))),
        }
    }

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dataset => "dataset",
            Self::Sim => "sim",
            Self::Ideal => "ideal",
        }
    }

    /// The simulated detector's parameters, `None` for the dataset's own files.
    pub fn params(self) -> Option<DetectorParams> {
        match self {
            Self::Dataset => None,
            Self::Sim => Some(DetectorParams::posecnn()),
            Self::Ideal => Some(DetectorParams::ideal()),
        }
    }
}

/// The evidence model scoring the 6D trackers' hypotheses. In TOML and on the command
/// line: `depth`, `rgb`, `learned` (the shipped classifier of the run's mode),
/// `learned:FILE` (a weights file made by `beliefscope train`), `embedding` or
/// `embedding:FILE` (the same doubt with the embedding likelihood: the shipped
/// autoencoder of the mode, or this one), `embedding-codebook` or
/// `embedding-codebook:FILE` (that likelihood read from a codebook of the grid's views).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum EvidenceChoice {
    /// Depth free-space reasoning on rendered crops ([`DepthEvidence`]); RGB-D only.
    Depth,
    /// Colour evidence against object and background histograms
    /// ([`crate::evidence::RgbEvidence`]).
    Rgb,
    /// The mode's model for `L`, the doubt from the counter-hypothetical classifier
    /// ([`crate::evidence::LearnedEvidence`]): the shipped weights of the mode, or these.
    Learned(Option<PathBuf>),
    /// The shipped doubt classifier of the mode with `L` from the embedding likelihood
    /// (PoseRBPF's kind: [`crate::evidence::LearnedEvidence::with_embedding`]): the
    /// shipped autoencoder of the mode, or this one.
    Embedding(Option<PathBuf>),
    /// As [`Self::Embedding`], the embedding read from its codebook over the PoseRBPF
    /// baselines' default rotation grid (80 × 12 bins), as PoseRBPF reads it
    /// ([`crate::evidence::LearnedEvidence::with_embedding_codebook`]).
    EmbeddingCodebook(Option<PathBuf>),
}

impl TryFrom<String> for EvidenceChoice {
    type Error = SpecError;
    fn try_from(s: String) -> Result<Self, SpecError> {
        Self::parse(&s)
    }
}

impl From<EvidenceChoice> for String {
    fn from(e: EvidenceChoice) -> String {
        e.name()
    }
}

impl EvidenceChoice {
    /// Parses `depth`, `rgb`, `learned`, `learned:FILE`, `embedding`, `embedding:FILE`,
    /// `embedding-codebook` or `embedding-codebook:FILE`.
    pub fn parse(s: &str) -> Result<Self, SpecError> {
        let file = |prefix: &str| {
            s.strip_prefix(prefix)
                .filter(|f| !f.is_empty())
                .map(PathBuf::from)
        };
        match s {
            "depth" => Ok(Self::Depth),
            "rgb" => Ok(Self::Rgb),
            "learned" => Ok(Self::Learned(None)),
            "embedding" => Ok(Self::Embedding(None)),
            "embedding-codebook" => Ok(Self::EmbeddingCodebook(None)),
            other => {
                if let Some(f) = file("learned:") {
                    Ok(Self::Learned(Some(f)))
                } else if let Some(f) = file("embedding:") {
                    Ok(Self::Embedding(Some(f)))
                } else if let Some(f) = file("embedding-codebook:") {
                    Ok(Self::EmbeddingCodebook(Some(f)))
                } else {
                    Err(invalid(format!(
                        "--evidence `{other}`: expected depth, rgb, learned, learned:FILE, embedding, embedding:FILE, embedding-codebook or embedding-codebook:FILE"
                    )))
                }
            }
        }
    }

    /// The default of a mode: depth for RGB-D, colour for RGB.
    pub fn of_mode(mode: Mode) -> Self {
        match mode {
            Mode::Rgbd => Self::Depth,
            Mode::Rgb => Self::Rgb,
        }
    }

    /// The name used on the command line.
    pub fn name(&self) -> String {
        match self {
            Self::Depth => "depth".into(),
            Self::Rgb => "rgb".into(),
            Self::Learned(None) => "learned".into(),
            Self::Learned(Some(file)) => format!("learned:{}", file.display()),
            Self::Embedding(None) => "embedding".into(),
            Self::Embedding(Some(file)) => format!("embedding:{}", file.display()),
            Self::EmbeddingCodebook(None) => "embedding-codebook".into(),
            Self::EmbeddingCodebook(Some(file)) => {
                format!("embedding-codebook:{}", file.display())
            }
        }
    }

    /// True for the learned evidence (with either likelihood).
    pub fn is_learned(&self) -> bool {
        matches!(
            self,
            Self::Learned(_) | Self::Embedding(_) | Self::EmbeddingCodebook(_)
        )
    }
}

/// The unary of the articulated trackers. In TOML and on the command line: `shape` (the
/// sphere with the learned shape cue, [`crate::bp::SphereEvidence`]), `learned` (the
/// shipped learned unary of §5.3 for the built-in humanoid and the run's point) or
/// `learned:FILE` (one `beliefscope train --kind dnbp-unary` made).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum UnaryChoice {
    /// The sphere of the link's size with its shape cue.
    #[default]
    Shape,
    /// The learned three-head unary ([`crate::learn::LearnedUnary`]): the shipped
    /// weights, or these.
    Learned(Option<PathBuf>),
}

impl TryFrom<String> for UnaryChoice {
    type Error = SpecError;
    fn try_from(s: String) -> Result<Self, SpecError> {
        Self::parse(&s)
    }
}

impl From<UnaryChoice> for String {
    fn from(u: UnaryChoice) -> String {
        u.name()
    }
}

impl UnaryChoice {
    /// Parses `shape`, `learned` or `learned:FILE`.
    pub fn parse(s: &str) -> Result<Self, SpecError> {
        match s {
            "shape" => Ok(Self::Shape),
            "learned" => Ok(Self::Learned(None)),
            other => match other.strip_prefix("learned:").filter(|f| !f.is_empty()) {
                Some(f) => Ok(Self::Learned(Some(PathBuf::from(f)))),
                None => Err(invalid(format!(
                    "--unary `{other}`: expected shape, learned or learned:FILE"
                ))),
            },
        }
    }

    /// The name used on the command line.
    pub fn name(&self) -> String {
        match self {
            Self::Shape => "shape".into(),
            Self::Learned(None) => "learned".into(),
            Self::Learned(Some(f)) => format!("learned:{}", f.display()),
        }
    }

    /// The learned unary this choice names for `robot`'s links' `point` (`None` for the
    /// shape cue), its inference on `device`.
    pub fn load(
        &self,
        robot: &Robot,
        point: LinkPoint,
        device: NetworkDevice,
    ) -> Result<Option<Arc<crate::learn::LearnedUnary>>, SpecError> {
        use crate::learn::LearnedUnary;
        let unary = match self {
            Self::Shape => return Ok(None),
            Self::Learned(Some(path)) => {
                let unary =
                    LearnedUnary::load(path).map_err(|e| invalid(format!("--unary: {e}")))?;
                unary
                    .check_for(robot, point)
                    .map_err(|e| invalid(format!("--unary {}: {e}", path.display())))?;
                unary
            }
            Self::Learned(None) => {
                let unary = LearnedUnary::shipped(point)
                    .map_err(|e| invalid(format!("--unary learned: {e}")))?;
                if unary.check_robot(robot).is_err() {
                    return Err(invalid(format!(
                        "--unary learned is the built-in humanoid's; for {} train one with `beliefscope train --kind dnbp-unary --robot FILE.urdf --point {} --out U.bsw` and pass --unary learned:U.bsw",
                        robot.name,
                        point.name()
                    )));
                }
                unary
            }
        };
        let unary = unary
            .on(device)
            .map_err(|e| invalid(format!("--network-device {device}: {e}")))?;
        Ok(Some(Arc::new(unary)))
    }
}

/// One tracker of a run: its kind, its name (unique within the run) and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum TrackerSpec {
    /// A particle filter with a reinvigoration rule (`chpf`, `srl`, …).
    Filter {
        /// Its name.
        name: String,
        /// Its config (particles, resampling, rule, motion, candidates).
        config: TrackerConfig,
    },
    /// A PoseRBPF-style baseline (`rbpf`, `rbpf++`).
    Rbpf {
        /// Its name.
        name: String,
        /// Translation particles.
        particles: usize,
        /// The share redrawn from the detection box each frame.
        reinvigorate: f64,
        /// The rotation grid and likelihood.
        params: RbpfParams,
    },
    /// A BP tracker of an articulated robot (`dnbp`, `wager`).
    Bp {
        /// Its name.
        name: String,
        /// Its reinvigoration scheme.
        rule: BpRule,
        /// Its parameters.
        params: BpParams,
    },
}

/// How tracker names become [`TrackerSpec`]s (the command line's `--config`,
/// `--particles`, `--resampling`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackerOptions {
    /// The base config read from a file: its rule applies to the tracker of that rule,
    /// its `particles` and `[rbpf]` section to the PoseRBPF baselines.
    pub config: Option<TrackerConfig>,
    /// Particles per tracker (per node for articulated ones), overriding everything.
    pub particles: Option<usize>,
    /// The resampling scheme of the particle filters, overriding the config.
    pub resampling: Option<ResamplingScheme>,
}

impl TrackerOptions {
    /// Only a particle count.
    pub fn particles(n: usize) -> Self {
        Self {
            particles: Some(n),
            ..Self::default()
        }
    }
}

/// The suffix of a rule's variant that draws candidate rotations from the template
/// codebook (`chpf+codebook`) instead of uniformly as ch. 3.5 does.
pub const CODEBOOK_SUFFIX: &str = "+codebook";

/// The articulated trackers' names.
const BP_NAMES: [&str; 2] = ["dnbp", "wager"];

impl TrackerSpec {
    /// The tracker called `name` — a rule of `beliefscope rules` (drawing candidate
    /// rotations uniformly, ch. 3.5's protocol, or as `RULE+codebook` from the template
    /// codebook), `rbpf`, `rbpf++`, `dnbp` or `wager` — with `options` applied.
    pub fn named(name: &str, options: &TrackerOptions) -> Result<Self, SpecError> {
        let from_file = options.config.is_some();
        let base = options.config.clone().unwrap_or_default();
        let spec = match name {
            "rbpf" | "rbpf++" => TrackerSpec::Rbpf {
                name: name.to_string(),
                particles: options.particles.unwrap_or(if from_file {
                    base.particles
                } else {
                    RbpfParams::default().particles
                }),
                reinvigorate: if name == "rbpf" { 0.0 } else { 0.5 },
                params: base.rbpf,
            },
            _ if BP_NAMES.contains(&name) => TrackerSpec::Bp {
                name: name.to_string(),
                rule: BpRule::named(name).ok_or_else(|| invalid(format!("unknown `{name}`")))?,
                params: BpParams {
                    particles: options.particles.unwrap_or(BpParams::default().particles),
                    ..BpParams::default()
                },
            },
            _ => {
                let (rule, codebook) = match name.strip_suffix(CODEBOOK_SUFFIX) {
                    Some(rule) => (rule, true),
                    None => (name, false),
                };
                let mut config = base.for_rule(rule, from_file).ok_or_else(|| {
                    invalid(format!(
                        "unknown tracker `{name}`; `beliefscope rules` lists the rules (each also as RULE{CODEBOOK_SUFFIX}, with the codebook's candidate rotations), and rbpf, rbpf++, dnbp and wager are the baselines and articulated trackers"
                    ))
                })?;
                if codebook {
                    config.candidate.rotations = RotationSource::Codebook;
                }
                if let Some(n) = options.particles {
                    config.particles = n;
                }
                if let Some(scheme) = options.resampling {
                    config.resampling = scheme;
                }
                TrackerSpec::Filter {
                    name: name.to_string(),
                    config,
                }
            }
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Comma-separated names (as `--tracker` takes them).
    pub fn from_names(names: &str, options: &TrackerOptions) -> Result<Vec<Self>, SpecError> {
        let specs = names
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|n| Self::named(n, options))
            .collect::<Result<Vec<_>, _>>()?;
        if specs.is_empty() {
            return Err(invalid("--tracker names no tracker"));
        }
        Ok(specs)
    }

    /// Its name.
    pub fn name(&self) -> &str {
        match self {
            TrackerSpec::Filter { name, .. }
            | TrackerSpec::Rbpf { name, .. }
            | TrackerSpec::Bp { name, .. } => name,
        }
    }

    /// Its particle count (per node for articulated trackers).
    pub fn particles(&self) -> usize {
        match self {
            TrackerSpec::Filter { config, .. } => config.particles,
            TrackerSpec::Rbpf { particles, .. } => *particles,
            TrackerSpec::Bp { params, .. } => params.particles,
        }
    }

    /// Sets its particle count.
    pub fn set_particles(&mut self, n: usize) {
        match self {
            TrackerSpec::Filter { config, .. } => config.particles = n,
            TrackerSpec::Rbpf { particles, .. } => *particles = n,
            TrackerSpec::Bp { params, .. } => params.particles = n,
        }
    }

    /// True for the articulated trackers.
    pub fn is_articulated(&self) -> bool {
        matches!(self, TrackerSpec::Bp { .. })
    }

    /// Checks the parameters; the error names the tracker and the key.
    pub fn validate(&self) -> Result<(), SpecError> {
        let fail = |message: String| SpecError::Tracker {
            tracker: self.name().to_string(),
            message,
        };
        match self {
            TrackerSpec::Filter { config, .. } => config
                .validate()
                .map_err(|(key, reason)| fail(format!("key `{key}` {reason}"))),
            TrackerSpec::Rbpf {
                particles,
                reinvigorate,
                params,
                ..
            } => {
                if let Err(reason) = crate::config::check_particles(*particles) {
                    return Err(fail(format!("`particles` {reason}")));
                }
                // Each particle carries a posterior over every rotation bin, twice (the
                // set and the next one): bound the entries, not just the particles.
                let bins = params.viewpoints.saturating_mul(params.in_plane);
                let entries = particles.saturating_mul(bins);
                if entries > MAX_RBPF_POSTERIOR_ENTRIES {
                    return Err(fail(format!(
                        "`particles` × rotation bins must be at most {MAX_RBPF_POSTERIOR_ENTRIES} \
                         (8 bytes each, two sets), got {particles} × {bins} = {entries}"
                    )));
                }
                if !(0.0..=1.0).contains(reinvigorate) {
                    return Err(fail(format!(
                        "`reinvigorate` must be in [0, 1], got {reinvigorate}"
                    )));
                }
                Ok(())
            }
            TrackerSpec::Bp { params, rule, .. } => {
                if let Err(reason) = crate::config::check_particles(params.particles) {
                    return Err(fail(format!("`particles` {reason}")));
                }
                if let BpRule::Dnbp { lambda } = rule
                    && !(0.0..=1.0).contains(lambda)
                {
                    return Err(fail(format!("`lambda` must be in [0, 1], got {lambda}")));
                }
                Ok(())
            }
        }
    }
}

/// Everything a run is a function of (with the sequence's files): what to open, how to
/// track it and with which seed. The same names as the command line's flags and as
/// TOML keys (`beliefscope run --write-spec`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSpec {
    /// The sequence: a YCB-Video, BOP or LUMBER folder, `builtin:NAME` or
    /// `analytic:NAME`.
    pub sequence: String,
    /// The object to track (default: the sequence's first).
    pub object: Option<String>,
    /// Folder of the object models (default: the layout's own).
    pub models: Option<PathBuf>,
    /// RGB-D or RGB.
    pub mode: Mode,
    /// Where the boxes and pose estimates come from.
    pub detector: DetectorSource,
    /// The evidence model (default: the mode's).
    pub evidence: Option<EvidenceChoice>,
    /// The side of the crops the image evidence renders and compares, pixels (default
    /// 64).
    pub crop_px: Option<u32>,
    /// The evidence models' parameters (`--evidence-config FILE.toml`; left out of a
    /// written spec when every value is the default).
    #[serde(skip_serializing_if = "EvidenceConfig::is_default")]
    pub evidence_config: EvidenceConfig,
    /// The trackers, side by side.
    pub trackers: Vec<TrackerSpec>,
    /// The seed of every tracker (and of the simulated detector).
    pub seed: u64,
    /// Only the first N frames (analytic sequences: N frames generated).
    pub frames: Option<usize>,
    /// The articulated trackers' learned potentials: read from this file, or learnt
    /// from `builtin:lumber-train` and written there when absent (default
    /// [`RunSpec::DEFAULT_POTENTIALS`], or [`RunSpec::DEFAULT_JOINT_POTENTIALS`] for the
    /// joint locations; prefixed by the robot's file stem for a [`RunSpec::robot`]: see
    /// [`RunSpec::potentials_path`]).
    pub potentials: Option<PathBuf>,
    /// The point of each link the articulated trackers track and are measured at: its
    /// centre or its joint location.
    pub point: LinkPoint,
    /// The articulated robot, a URDF file (default: the built-in humanoid). The built-in
    /// LUMBER-like sequences are generated with it, its potentials learnt from
    /// `builtin:lumber-train` generated with it, and its links tracked.
    pub robot: Option<PathBuf>,
    /// The articulated trackers' unary: the shape cue or the learned one (§5.3).
    pub unary: UnaryChoice,
    /// Where the learned models' networks run (the doubt classifier, the embedding, the
    /// learned unary): `cpu`, or `wgpu` in a build with the `learn-wgpu` feature.
    pub network_device: NetworkDevice,
}

impl Default for RunSpec {
    /// `beliefscope run`'s built-in default: every rule on `analytic:flip`.
    fn default() -> Self {
        Self {
            sequence: "analytic:flip".into(),
            object: None,
            models: None,
            mode: Mode::Rgbd,
            detector: DetectorSource::Dataset,
            evidence: None,
            crop_px: None,
            evidence_config: EvidenceConfig::default(),
            trackers: TrackerSpec::from_names(
                "chpf,none,fixed,srl,augmcl,anneal,e2e",
                &TrackerOptions::default(),
            )
            .unwrap_or_default(),
            seed: 0,
            frames: None,
            potentials: None,
            point: LinkPoint::default(),
            robot: None,
            unary: UnaryChoice::Shape,
            network_device: NetworkDevice::Cpu,
        }
    }
}

/// An opened run: of one object's 6D pose, or of an articulated robot's links.
#[derive(Debug)]
pub enum AnyRun {
    /// 6D trackers of one object.
    Object(Run<StepReport>),
    /// BP trackers of a robot.
    Robot(Run<BpReport>),
}

/// The most posterior entries (particles × rotation bins) a PoseRBPF baseline may hold:
/// 2²⁷, 1 GiB of `f64` per particle set (it keeps two).
pub const MAX_RBPF_POSTERIOR_ENTRIES: usize = 1 << 27;

/// The object of a 6D run: what its ground truth is compared through, and what the
/// front ends draw.
pub struct ObjectSubject {
    /// Its name.
    pub object: String,
    /// Its mesh (object frame, metres).
    pub mesh: TriangleMesh,
    /// Its model points for ADD / ADD-S.
    pub model_points: ModelPoints,
    /// The depth evidence model of the run, for explaining one hypothesis' pixels (RGB-D
    /// runs with depth evidence, or with learned evidence on the depth model's `L`).
    pub depth_evidence: Option<Arc<DepthEvidence>>,
    /// The learned evidence of the run, for explaining a hypothesis' learned doubt.
    pub learned_evidence: Option<Arc<crate::evidence::LearnedEvidence>>,
    /// The evidence model the run's particle filters score with (`bench` times its
    /// rendering alone against their steps).
    pub evidence: Arc<dyn EvidenceModel>,
}

/// True when `sequence` is an articulated one (`builtin:lumber…`, or a folder in the
/// LUMBER layout).
pub fn articulated_sequence(sequence: &str) -> bool {
    sequence.starts_with("builtin:lumber") || Path::new(sequence).join("joints").is_dir()
}

/// The trackers run when none are named: every rule on object sequences, both
/// articulated trackers on articulated ones.
pub fn default_trackers(sequence: &str) -> &'static str {
    if articulated_sequence(sequence) {
        "dnbp,wager"
    } else {
        "chpf,none,fixed,srl,augmcl,anneal,e2e"
    }
}

/// A sequence held in memory (the analytic ones).
struct Frames {
    name: String,
    objects: Vec<ObjectInfo>,
    frames: Vec<Frame>,
}

impl Sequence for Frames {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.frames.len()
    }
    fn objects(&self) -> &[ObjectInfo] {
        &self.objects
    }
    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        self.frames
            .get(index)
            .cloned()
            .ok_or_else(|| DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: self.frames.len(),
            })
    }
}

impl RunSpec {
    /// Whether the run has a learned model, whose networks run on
    /// [`network_device`](Self::network_device): learned evidence, or the learned unary.
    pub fn uses_networks(&self) -> bool {
        self.evidence
            .as_ref()
            .is_some_and(EvidenceChoice::is_learned)
            || !matches!(self.unary, UnaryChoice::Shape)
    }

    /// Where the articulated trackers' potentials of the links' centres are cached by
    /// default.
    pub const DEFAULT_POTENTIALS: &'static str = "potentials/lumber-train.json";

    /// The same for the links' joint locations.
    pub const DEFAULT_JOINT_POTENTIALS: &'static str = "potentials/lumber-train-joint.json";

    /// Where this run's potentials are read or cached: [`RunSpec::potentials`], else the
    /// default of its [`RunSpec::point`]; for a [`RunSpec::robot`] file `R.urdf`, the
    /// same file names prefixed `R-` (`potentials/R-lumber-train.json`), so that robots
    /// do not overwrite each other's caches.
    pub fn potentials_path(&self) -> PathBuf {
        self.potentials.clone().unwrap_or_else(|| {
            let default = Path::new(match self.point {
                LinkPoint::Centre => Self::DEFAULT_POTENTIALS,
                LinkPoint::Joint => Self::DEFAULT_JOINT_POTENTIALS,
            });
            match self.robot.as_deref().and_then(Path::file_stem) {
                Some(stem) => {
                    let name = default.file_name().unwrap_or_default();
                    let mut prefixed = stem.to_os_string();
                    prefixed.push("-");
                    prefixed.push(name);
                    default.with_file_name(prefixed)
                }
                None => default.to_path_buf(),
            }
        })
    }

    /// The articulated robot: [`RunSpec::robot`]'s URDF, or the built-in humanoid.
    pub fn load_robot(&self) -> Result<Robot, SpecError> {
        Robot::from_urdf_or_humanoid(self.robot.as_deref())
            .map_err(|e| invalid(format!("the robot: {e}")))
    }

    /// The debugger's built-in default: CH-PF, SRL and AugMCL (N = 200) on the occluded
    /// mug.
    pub fn debugger_default() -> Self {
        Self {
            sequence: "builtin:occluded-mug".into(),
            trackers: TrackerSpec::from_names("chpf,srl,augmcl", &TrackerOptions::particles(200))
                .unwrap_or_default(),
            ..Self::default()
        }
    }

    /// True when the run tracks an articulated robot.
    pub fn is_articulated(&self) -> bool {
        articulated_sequence(&self.sequence) || self.trackers.iter().any(|t| t.is_articulated())
    }

    /// The evidence model it uses.
    pub fn evidence_choice(&self) -> EvidenceChoice {
        self.evidence
            .clone()
            .unwrap_or_else(|| EvidenceChoice::of_mode(self.mode))
    }

    /// Reads a spec from TOML.
    pub fn load(path: &Path) -> Result<Self, SpecError> {
        let file = |message: String| SpecError::File {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
        let spec: Self =
            toml::from_str(&text).map_err(|e| file(e.to_string().trim_end().into()))?;
        for t in &spec.trackers {
            t.validate()?;
        }
        spec.evidence_config
            .validate()
            .map_err(|(key, reason)| file(format!("key `evidence_config.{key}` {reason}")))?;
        Ok(spec)
    }

    /// The spec as TOML.
    pub fn to_toml(&self) -> Result<String, SpecError> {
        toml::to_string(self).map_err(|e| invalid(format!("writing the spec as TOML: {e}")))
    }

    /// Writes the spec as TOML.
    pub fn save(&self, path: &Path) -> Result<(), SpecError> {
        std::fs::write(path, self.to_toml()?).map_err(|e| SpecError::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    fn check_trackers(&self) -> Result<(), SpecError> {
        if self.trackers.is_empty() {
            return Err(invalid("the run names no tracker"));
        }
        for (k, t) in self.trackers.iter().enumerate() {
            t.validate()?;
            if self.trackers[..k].iter().any(|u| u.name() == t.name()) {
                return Err(invalid(format!(
                    "two trackers are called `{}`; names must be unique",
                    t.name()
                )));
            }
        }
        if self.frames == Some(0) {
            return Err(invalid("--frames 0: a run needs at least one frame"));
        }
        Ok(())
    }

    /// Resolves the spec into a run: an object run or an articulated one, by the
    /// sequence and the trackers.
    pub fn open(&self) -> Result<AnyRun, SpecError> {
        if self.is_articulated() {
            Ok(AnyRun::Robot(self.open_articulated(None)?))
        } else {
            Ok(AnyRun::Object(self.open_object()?))
        }
    }

    /// Resolves a run of one object's 6D pose.
    pub fn open_object(&self) -> Result<Run<StepReport>, SpecError> {
        self.check_trackers()?;
        if let Some(t) = self.trackers.iter().find(|t| t.is_articulated()) {
            return Err(invalid(format!(
                "`{}` tracks articulated robots (builtin:lumber/…, LUMBER folders), not {}",
                t.name(),
                self.sequence
            )));
        }
        if let Some(path) = &self.robot {
            return Err(invalid(format!(
                "--robot {} applies to articulated sequences (builtin:lumber/…, LUMBER folders), not {}",
                path.display(),
                self.sequence
            )));
        }
        if self.unary != UnaryChoice::Shape {
            return Err(invalid(format!(
                "--unary {} applies to articulated sequences (builtin:lumber/…, LUMBER folders), not {}",
                self.unary.name(),
                self.sequence
            )));
        }
        if let Some(name) = self.sequence.strip_prefix("analytic:") {
            return self.open_analytic(name);
        }
        let opened = open_sequence(
            &self.sequence,
            self.object.as_deref(),
            self.models.as_deref(),
            self.mode,
        )?;
        let label = opened.label();
        let evidence_kind = self.evidence_choice();
        if evidence_kind == EvidenceChoice::Depth && self.mode == Mode::Rgb {
            return Err(invalid(
                "--evidence depth needs depth images: it cannot be used with --mode rgb",
            ));
        }
        let detector = self.detector.params().map(|params| DetectorSetup {
            detector: SimulatedDetector {
                params,
                seed: self.seed,
            },
            object: opened.object.clone(),
            mesh: opened.mesh.clone(),
            label,
            flip_axis: longest_axis(&opened.mesh),
        });
        let prepare = Prepare {
            detector,
            hide_depth: self.mode == Mode::Rgb,
        };
        let object = opened.object.clone();
        let mesh = opened.mesh.clone();
        // The colours of RGB evidence (and of the PoseRBPF baselines in RGB mode): the
        // model's own, else learnt from frame 0's detection.
        let needs_colours = evidence_kind == EvidenceChoice::Rgb || self.mode == Mode::Rgb;
        // Learned evidence takes its likelihood from the mode's model: colour in RGB.
        let colour_evidence = evidence_kind == EvidenceChoice::Rgb
            || (evidence_kind.is_learned() && self.mode == Mode::Rgb);
        let colours = if needs_colours {
            Some(match &opened.colours {
                Some(c) => c.clone(),
                None => {
                    let mut first = opened.sequence.frame(0)?;
                    prepare.apply(&mut first);
                    learn_colours(&first, &object)?
                }
            })
        } else {
            None
        };
        let evidence_colours = colours.as_ref().filter(|_| colour_evidence);
        if self
            .crop_px
            .is_some_and(|c| !crate::evidence::CROP_PX_RANGE.contains(&c))
        {
            return Err(invalid("--crop-px must be in [8, 512]"));
        }
        self.evidence_config
            .validate()
            .map_err(|(key, reason)| invalid(format!("evidence_config.{key} {reason}")))?;
        let (evidence, depth_evidence) =
            evidence_model(&mesh, evidence_colours, self.crop_px, &self.evidence_config);
        // The autoencoder of `--evidence embedding`, which the PoseRBPF baselines use too,
        // and its codebooks, one per grid, shared by the evidence and the baselines.
        let mut rbpf_embedding: Option<Arc<crate::learn::Embedding>> = None;
        let mut view_codebooks = ViewCodebooks::default();
        let (evidence, learned) = match &evidence_kind {
            EvidenceChoice::Learned(file) => {
                let learned = learned_evidence(
                    evidence,
                    evidence_colours.is_some(),
                    &self.evidence_config,
                    &mesh,
                    file.as_deref(),
                    self.mode,
                    self.network_device,
                )?;
                let learned = Arc::new(learned);
                (learned.clone() as Arc<dyn EvidenceModel>, Some(learned))
            }
            EvidenceChoice::Embedding(file) | EvidenceChoice::EmbeddingCodebook(file) => {
                // The embedding's `L` has its own σ, in its weights: the base model's
                // would be silently ignored.
                let (section, sigma, default) = if evidence_colours.is_some() {
                    (
                        "rgb",
                        self.evidence_config.rgb.support_sigma,
                        crate::evidence::RgbEvidenceParams::default().support_sigma,
                    )
                } else {
                    (
                        "depth",
                        self.evidence_config.depth.support_sigma,
                        crate::evidence::DepthEvidenceParams::default().support_sigma,
                    )
                };
                if sigma != default {
                    return Err(invalid(format!(
                        "--evidence {}: the embedding's likelihood has its own σ (in its weights), so the evidence config's `{section}.support_sigma` ({sigma}) does not apply",
                        evidence_kind.name()
                    )));
                }
                let learned = learned_evidence(
                    evidence,
                    evidence_colours.is_some(),
                    &self.evidence_config,
                    &mesh,
                    None,
                    self.mode,
                    self.network_device,
                )?;
                let embedding = match file {
                    Some(path) => crate::learn::Embedding::load(path, self.mode),
                    None => crate::learn::shipped_embedding(self.mode),
                }
                .map_err(|e| invalid(e.to_string()))?
                .on(self.network_device)
                .map_err(|e| invalid(format!("--network-device {}: {e}", self.network_device)))?;
                let embedding = Arc::new(embedding);
                rbpf_embedding = Some(embedding.clone());
                let learned = if matches!(evidence_kind, EvidenceChoice::EmbeddingCodebook(_)) {
                    let grid = RbpfParams::default();
                    let rotations = crate::geometry::rotation_grid(grid.viewpoints, grid.in_plane);
                    let codebook = view_codebooks
                        .get(&mesh, &embedding, &rotations)
                        .map_err(|e| invalid(format!("the embedding's codebook: {e}")))?;
                    learned.with_view_codebook(&mesh, codebook)
                } else {
                    learned.with_embedding(&mesh, embedding)
                };
                let learned = Arc::new(learned);
                (learned.clone() as Arc<dyn EvidenceModel>, Some(learned))
            }
            _ => (evidence, None),
        };
        let depth_source = match self.mode {
            Mode::Rgbd => DepthSource::Measured,
            Mode::Rgb => DepthSource::Uniform,
        };
        // One codebook per distinct candidate and grid parameters, shared by the trackers
        // that use them.
        let mut codebooks: Vec<(TrackerConfig, CodebookCandidate)> = Vec::new();
        let mut trackers: Vec<Box<dyn Tracker<Report = StepReport>>> = Vec::new();
        for spec in &self.trackers {
            match spec {
                TrackerSpec::Filter { name, config } => {
                    let mut config = config.clone();
                    config.candidate.depth_source = depth_source;
                    let candidate = (config.candidate.rotations == RotationSource::Codebook
                        && self.mode == Mode::Rgbd)
                        .then(|| {
                            let same = |c: &TrackerConfig| {
                                c.candidate == config.candidate && c.rbpf == config.rbpf
                            };
                            if let Some((_, cb)) = codebooks.iter().find(|(c, _)| same(c)) {
                                return cb.clone();
                            }
                            let cb = CodebookCandidate::new(
                                &object,
                                &mesh,
                                config.candidate.clone(),
                                &config.rbpf,
                            );
                            codebooks.push((config.clone(), cb.clone()));
                            cb
                        });
                    let mut filter =
                        ParticleFilter::new(name, config, &object, evidence.clone(), self.seed)
                            .map_err(|e| SpecError::Tracker {
                                tracker: name.clone(),
                                message: e.to_string(),
                            })?;
                    if let Some(candidate) = candidate {
                        filter = filter.with_box_candidate(Box::new(candidate));
                    }
                    trackers.push(Box::new(filter));
                }
                TrackerSpec::Rbpf {
                    name,
                    particles,
                    reinvigorate,
                    params,
                } => {
                    let params = RbpfParams {
                        particles: *particles,
                        reinvigorate: *reinvigorate,
                        ..params.clone()
                    };
                    let mut tracker = RbpfTracker::new(name, &object, &mesh, params, self.seed);
                    if let Some(embedding) = &rbpf_embedding {
                        // PoseRBPF's own likelihood: the embedding's codebook.
                        let failed = |message: String| SpecError::Tracker {
                            tracker: name.clone(),
                            message,
                        };
                        let table = view_codebooks
                            .get(&mesh, embedding, tracker.grid_rotations())
                            .map_err(|e| {
                                failed(format!("the PoseRBPF baseline's embedding: {e}"))
                            })?;
                        tracker = tracker
                            .with_view_codebook(table)
                            .map_err(|e| failed(e.to_string()))?;
                    } else if self.mode == Mode::Rgb
                        && let Some(colours) = &colours
                    {
                        tracker = tracker.with_colours(colours.clone());
                    }
                    trackers.push(Box::new(tracker));
                }
                TrackerSpec::Bp { name, .. } => {
                    return Err(invalid(format!("`{name}` is an articulated tracker")));
                }
            }
        }
        let subject = ObjectSubject {
            object,
            model_points: ModelPoints::new(opened.model_points.clone()),
            mesh,
            depth_evidence,
            learned_evidence: learned,
            evidence: evidence.clone(),
        };
        // Missing boxes do not matter when the simulated detector makes them.
        let mut notes = if self.detector != DetectorSource::Dataset {
            Vec::new()
        } else {
            opened.warnings.clone()
        };
        if self.mode == Mode::Rgb {
            for spec in &self.trackers {
                if let TrackerSpec::Filter { name, config } = spec
                    && config.candidate.rotations == RotationSource::Codebook
                {
                    notes.push(format!(
                        "{name}: the codebook matches depth templates, so in RGB mode its candidate rotations are uniform"
                    ));
                }
            }
        }
        Ok(Run::new(
            self.clone(),
            opened.sequence,
            prepare,
            subject,
            trackers,
            notes,
        ))
    }

    fn open_analytic(&self, name: &str) -> Result<Run<StepReport>, SpecError> {
        let mut params = AnalyticScenarioParams::named(name).ok_or_else(|| {
            invalid(format!(
                "unknown analytic sequence `{name}`; known: {}",
                AnalyticScenarioParams::NAMES.join(", ")
            ))
        })?;
        if self.mode != Mode::Rgbd
            || self.evidence.is_some()
            || self.crop_px.is_some()
            || !self.evidence_config.is_default()
        {
            return Err(invalid(format!(
                "{} has no images: its evidence is the analytic model, so --mode, --evidence, --crop-px and --evidence-config do not apply",
                self.sequence
            )));
        }
        if self.detector != DetectorSource::Dataset {
            return Err(invalid(format!(
                "{} has no images for the simulated detector; --detector sim and ideal run on image sequences",
                self.sequence
            )));
        }
        if self.object.is_some() || self.models.is_some() {
            return Err(invalid(format!(
                "{} tracks its own object; --object and --models do not apply",
                self.sequence
            )));
        }
        if let Some(frames) = self.frames {
            params.frames = frames;
        }
        let scenario = AnalyticScenario::generate(params, self.seed);
        let object = scenario.params.object.clone();
        let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
        let mut trackers: Vec<Box<dyn Tracker<Report = StepReport>>> = Vec::new();
        for spec in &self.trackers {
            let TrackerSpec::Filter { name, config } = spec else {
                return Err(invalid(format!(
                    "`{}` compares depth templates and needs image sequences (builtin:NAME, YCB-Video or BOP), not {}",
                    spec.name(),
                    self.sequence
                )));
            };
            let mut filter =
                ParticleFilter::new(name, config.clone(), &object, model.clone(), self.seed)
                    .map_err(|e| SpecError::Tracker {
                        tracker: name.clone(),
                        message: e.to_string(),
                    })?;
            if let Some(guess) = scenario.initial_guess {
                filter = filter.with_initial(Box::new(GaussianCandidate {
                    mean: guess,
                    params: GaussianParams {
                        translation_sigma_m: 0.01,
                        rotation_sigma_rad: 0.1,
                    },
                }));
            }
            trackers.push(Box::new(filter));
        }
        let mesh = crate::mesh::builtin::by_name(&object)
            .map_err(|e| invalid(format!("the analytic object `{object}`: {e}")))?;
        let points = mesh.sample_surface(
            2000,
            &mut rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0),
        );
        let sequence = Frames {
            name: self.sequence.clone(),
            objects: vec![ObjectInfo {
                name: object.clone(),
                label: None,
            }],
            frames: scenario.frames,
        };
        let subject = ObjectSubject {
            object,
            mesh,
            model_points: ModelPoints::new(points),
            depth_evidence: None,
            learned_evidence: None,
            evidence: model.clone(),
        };
        Ok(Run::new(
            self.clone(),
            Box::new(sequence),
            Prepare {
                detector: None,
                hide_depth: false,
            },
            subject,
            trackers,
            Vec::new(),
        ))
    }

    /// The articulated trackers' potentials for `robot`: read from
    /// [`RunSpec::potentials_path`], or learnt from `builtin:lumber-train` for the run's
    /// [`RunSpec::point`] and cached there when absent or of another point — then with a
    /// note saying so.
    pub fn potentials_model(
        &self,
        robot: &Robot,
    ) -> Result<(PairwiseModel, Option<String>), SpecError> {
        let path = self.potentials_path();
        let (model, learnt) = PairwiseModel::cached(&path, robot, self.point)
            .map_err(|e| SpecError::Potentials(e.to_string()))?;
        let note = learnt.then(|| {
            format!(
                "learnt the pairwise potentials of the links' {}s from builtin:lumber-train{} ({} frames; the links' shape cues from every {}th, rendered) and cached them in {}",
                self.point.noun(),
                match &self.robot {
                    Some(_) => format!(" generated with {} ({} links)", robot.name, robot.links.len()),
                    None => String::new(),
                },
                model.frames,
                PairwiseModel::SHAPE_STRIDE,
                path.display()
            )
        });
        Ok((model, note))
    }

    /// Resolves a run of an articulated robot's links, with `model` as the learned
    /// potentials (it must be of the run's [`RunSpec::point`]; else read from
    /// [`RunSpec::potentials_path`], learnt and cached there when absent or of another
    /// point).
    pub fn open_articulated(
        &self,
        model: Option<PairwiseModel>,
    ) -> Result<Run<BpReport>, SpecError> {
        self.check_trackers()?;
        if let Some(t) = self.trackers.iter().find(|t| !t.is_articulated()) {
            return Err(invalid(format!(
                "`{}` tracks one object's 6D pose; on the articulated sequence {} the trackers are dnbp and wager",
                t.name(),
                self.sequence
            )));
        }
        if self.mode != Mode::Rgbd
            || self.evidence.is_some()
            || self.crop_px.is_some()
            || !self.evidence_config.is_default()
        {
            return Err(invalid(
                "the articulated trackers read depth: --mode rgb, --evidence, --crop-px and --evidence-config do not apply",
            ));
        }
        if self.detector != DetectorSource::Dataset || self.object.is_some() {
            return Err(invalid(
                "the articulated trackers track every link: --detector and --object do not apply",
            ));
        }
        let robot = self.load_robot()?;
        let unary = self.unary.load(&robot, self.point, self.network_device)?;
        let mut notes = Vec::new();
        if unary.is_some() {
            notes.push(format!(
                "the unary: the learned three-head network of §5.3 (--unary {}), not the shape cue",
                self.unary.name()
            ));
        }
        let model = match model {
            Some(m) if m.point != self.point => {
                return Err(SpecError::Potentials(format!(
                    "the potentials given are of the links' {}s, the run tracks their {}s",
                    m.point.noun(),
                    self.point.noun()
                )));
            }
            Some(m) => m,
            None => {
                let (model, note) = self.potentials_model(&robot)?;
                notes.extend(note);
                model
            }
        };
        let sequence = open_lumber(&self.sequence, &robot)?;
        let mut trackers: Vec<Box<dyn Tracker<Report = BpReport>>> = Vec::new();
        for spec in &self.trackers {
            if let TrackerSpec::Bp { name, rule, params } = spec {
                let tracker = BpTracker::new(
                    name,
                    &robot,
                    model.clone(),
                    *rule,
                    params.clone(),
                    self.seed,
                )
                .and_then(|t| match &unary {
                    Some(u) => t.with_learned_unary(&robot, u.clone()),
                    None => Ok(t),
                })
                .map_err(|e| SpecError::Tracker {
                    tracker: name.clone(),
                    message: e.to_string(),
                })?;
                trackers.push(Box::new(tracker));
            }
        }
        Ok(Run::new(
            self.clone(),
            sequence,
            Prepare {
                detector: None,
                hide_depth: false,
            },
            robot,
            trackers,
            notes,
        ))
    }
}

/// Opens an articulated sequence: a built-in one, or a folder in the LUMBER layout (Azure
/// Kinect intrinsics scaled to its images, 15 Hz, the links of `robot`).
fn open_lumber(spec: &str, robot: &Robot) -> Result<Box<dyn Sequence>, SpecError> {
    if let Some(name) = spec.strip_prefix("builtin:") {
        let scenario = LumberScenario::named(name).ok_or_else(|| {
            invalid(format!(
                "unknown articulated sequence `{spec}`; expected builtin:lumber/<setup>/<motion>"
            ))
        })?;
        return Ok(Box::new(LumberSynthSequence::new(scenario, robot.clone())));
    }
    let dir = Path::new(spec);
    // The Azure Kinect's intrinsics, scaled to the images' size (the built-in sequences
    // are written at half resolution).
    let first = std::fs::read_dir(dir.join("rgb"))
        .map_err(|e| {
            invalid(format!(
                "{} is not a LUMBER sequence (no rgb/: {e})",
                dir.display()
            ))
        })?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .min()
        .ok_or_else(|| invalid(format!("{}/rgb has no PNG", dir.display())))?;
    let rgb = crate::dataset::load_rgb_png(&first, None).map_err(DatasetError::from)?;
    let camera = AZURE_KINECT.crop(&AZURE_KINECT.full_box(), rgb.width, rgb.height);
    Ok(Box::new(LumberSequence::open(dir, robot, camera, 15.0)?))
}

/// The embedding's codebooks of one run (one mesh, one embedding), one per rotation grid,
/// each built once: the views' renderings and codes are the same for every reader.
#[derive(Default)]
struct ViewCodebooks(Vec<Arc<crate::learn::codebook::ViewCodebook>>);

impl ViewCodebooks {
    /// The codebook over `rotations`, built on first use.
    fn get(
        &mut self,
        mesh: &TriangleMesh,
        embedding: &Arc<crate::learn::Embedding>,
        rotations: &[glam::Quat],
    ) -> Result<Arc<crate::learn::codebook::ViewCodebook>, String> {
        if let Some(table) = self.0.iter().find(|t| t.rotations() == rotations) {
            return Ok(table.clone());
        }
        let table = Arc::new(crate::learn::codebook::ViewCodebook::build(
            mesh,
            rotations.to_vec(),
            embedding.clone(),
        )?);
        self.0.push(table.clone());
        Ok(table)
    }
}

/// The learned evidence on `base` (the colour model when `colour_base`, else the depth
/// model, both with their σ in `config`), with the classifier in `file` or the shipped one
/// of `mode`, its inference on `device`.
fn learned_evidence(
    base: Arc<dyn EvidenceModel>,
    colour_base: bool,
    config: &EvidenceConfig,
    mesh: &TriangleMesh,
    file: Option<&Path>,
    mode: Mode,
    device: NetworkDevice,
) -> Result<crate::evidence::LearnedEvidence, SpecError> {
    let classifier = match file {
        Some(path) => crate::learn::DoubtClassifier::load(path, mode),
        None => crate::learn::shipped_doubt_classifier(mode),
    }
    .map_err(|e| invalid(e.to_string()))?
    .on(device)
    .map_err(|e| invalid(format!("--network-device {device}: {e}")))?;
    let sigma = if colour_base {
        config.rgb.support_sigma
    } else {
        config.depth.support_sigma
    };
    let peak = crate::evidence::unexplained_likelihood(0.0, sigma);
    Ok(crate::evidence::LearnedEvidence::new(
        base,
        peak,
        mesh,
        Arc::new(classifier),
        mode,
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    #[test]
    fn a_runs_embedding_codebooks_are_built_once_per_grid() {
        let mesh = crate::mesh::builtin::cuboid(glam::Vec3::new(0.1, 0.06, 0.04));
        let embedding = Arc::new(crate::learn::shipped_embedding(Mode::Rgbd).unwrap());
        let (coarse, other) = (
            crate::geometry::rotation_grid(4, 2),
            crate::geometry::rotation_grid(2, 3),
        );
        let mut books = ViewCodebooks::default();
        let a = books.get(&mesh, &embedding, &coarse).unwrap();
        let b = books.get(&mesh, &embedding, &coarse).unwrap();
        let c = books.get(&mesh, &embedding, &other).unwrap();
        assert!(Arc::ptr_eq(&a, &b), "the same grid is built twice");
        assert!(!Arc::ptr_eq(&a, &c));
        assert_eq!(c.rotations(), other.as_slice());
        assert_eq!(books.0.len(), 2);
        // A shared codebook of another grid is refused by a baseline.
        let params = RbpfParams {
            viewpoints: 4,
            in_plane: 2,
            ..RbpfParams::default()
        };
        let tracker = RbpfTracker::new("rbpf", "box", &mesh, params.clone(), 0);
        assert_eq!(tracker.grid_rotations(), coarse.as_slice());
        let err = RbpfTracker::new("rbpf", "box", &mesh, params, 0)
            .with_view_codebook(c)
            .unwrap_err();
        assert!(err.to_string().contains("not the tracker's grid"), "{err}");
        assert!(tracker.with_view_codebook(a).is_ok());
    }
}
