//! Tracker and evidence configuration files (TOML).
//!
//! ```toml
//! particles = 200
//! resampling = "systematic"      # multinomial | systematic | stratified | residual
//!
//! [rule]
//! name = "chpf"                  # none | fixed | srl | augmcl | anneal | e2e | chpf
//! no_evidence_rate = 0.0
//! belief_weighted = false
//!
//! [motion]
//! kind = "random_walk"           # random_walk | constant_velocity
//! translation_sigma_m = 0.005
//! rotation_sigma_rad = 0.05
//!
//! [candidate]
//! depth_source = "measured"      # measured (RGB-D) | uniform (RGB)
//! ```
//!
//! Every key is optional and defaults as `beliefscope rules` prints; an unknown key or a
//! value out of range is an error that names the file and the key.
//!
//! The evidence models' parameters ([`EvidenceConfig`], `--evidence-config FILE.toml`) are
//! a file of their own: one evidence model scores every tracker of a run, so they belong to
//! the run, not to a tracker (`beliefscope config --evidence` prints them):
//!
//! ```toml
//! [depth]
//! support_sigma = 0.15           # σ of L on the unexplained share
//! ambiguity_weight = 0.3
//!
//! [rgb]
//! support_sigma = 0.15
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::evidence::{DepthEvidenceParams, RgbEvidenceParams};
use crate::filter::{BoxCandidateParams, MotionConfig, RbpfParams, ResamplingScheme, RuleConfig};

/// A problem with a tracker or evidence config.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {what} {path}: {source}")]
    Read {
        /// What the file is (`tracker config`, `evidence config`).
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for its kind of config.
    #[error("{what} {path}: {message}")]
    Parse {
        /// What the file is.
        what: &'static str,
        /// The file (or `<inline>`).
        path: PathBuf,
        /// The parser's message, which names the key and the line.
        message: String,
    },
    /// A value is out of range.
    #[error("{what} {path}: key `{key}` {reason}")]
    Invalid {
        /// What the file is.
        what: &'static str,
        /// The file (or `<inline>`).
        path: PathBuf,
        /// The dotted key.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// Reads `path` and parses it as a `what` with `parse`.
fn read_config<T>(
    path: &Path,
    what: &'static str,
    parse: impl FnOnce(&str, &Path) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        what,
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parses `text` as TOML and validates it (`path` names it in messages).
fn parse_config<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
    what: &'static str,
    validate: impl FnOnce(&T) -> Result<(), (String, String)>,
) -> Result<T, ConfigError> {
    let config: T = toml::from_str(text).map_err(|e| ConfigError::Parse {
        what,
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    validate(&config).map_err(|(key, reason)| ConfigError::Invalid {
        what,
        path: path.to_path_buf(),
        key,
        reason,
    })?;
    Ok(config)
}

/// The evidence models' parameters: the depth model's (`[depth]`) and the colour model's
/// (`[rgb]`). The learned models take their likelihood `L` from the mode's model, so its
/// section applies to them too; the embedding's `L` has its own σ, in its weights, so a
/// run with it refuses another `support_sigma`. The crop side is `crop_px` here unless the
/// run's `--crop-px` is given.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvidenceConfig {
    /// The depth free-space model (RGB-D).
    pub depth: DepthEvidenceParams,
    /// The colour model (RGB).
    pub rgb: RgbEvidenceParams,
}

impl EvidenceConfig {
    /// What its files are called in messages.
    const WHAT: &'static str = "evidence config";

    /// Reads and validates an evidence config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        read_config(path, Self::WHAT, Self::parse)
    }

    /// Parses and validates evidence config text; `path` is used in messages only.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        parse_config(text, path, Self::WHAT, Self::validate)
    }

    /// Checks every value; on failure returns the dotted key and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn prefixed(section: &'static str) -> impl Fn((String, String)) -> (String, String) {
            move |(key, reason)| (format!("{section}.{key}"), reason)
        }
        self.depth.validate().map_err(prefixed("depth"))?;
        self.rgb.validate().map_err(prefixed("rgb"))
    }

    /// Whether every value is the default (a spec that holds it leaves it out).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The config as TOML, every key written.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// Everything that defines a tracker, apart from the object and the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Number of particles `N ≥ 1`.
    pub particles: usize,
    /// How the belief is resampled.
    pub resampling: ResamplingScheme,
    /// The reinvigoration rule and its parameters.
    pub rule: RuleConfig,
    /// The motion model and its parameters.
    pub motion: MotionConfig,
    /// The detection-box candidate distribution.
    pub candidate: BoxCandidateParams,
    /// The rotation grid and the likelihood of the template codebook (used by
    /// `candidate.rotations = "codebook"`) and the PoseRBPF baselines' parameters.
    pub rbpf: RbpfParams,
    /// How the particle filters form their pose estimate.
    pub estimate: EstimateParams,
}

/// How a particle filter's pose estimate is formed from its weighted particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimateKind {
    /// The weighted mean over every particle (translation mean, Markley rotation mean),
    /// as PoseRBPF forms its translation.
    #[default]
    Mean,
    /// The weighted mean of the heaviest cluster of particles
    /// ([`heaviest_cluster_mean`](crate::geometry::heaviest_cluster_mean)): does not mix
    /// a flipped mode, or fresh candidates, with the belief.
    Mode,
}

/// The estimate of the particle filters (`[estimate]` in TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimateParams {
    /// `mean` or `mode`.
    pub kind: EstimateKind,
    /// `mode`: the largest translation from a cluster's seed, metres.
    pub cluster_m: f32,
    /// `mode`: the largest rotation from a cluster's seed, radians.
    pub cluster_rad: f32,
}

impl Default for EstimateParams {
    fn default() -> Self {
        Self {
            kind: EstimateKind::Mean,
            cluster_m: 0.03,
            cluster_rad: 0.35,
        }
    }
}

impl EstimateParams {
    /// The estimate of `poses` weighted by `weights` (`None` when no weight is positive).
    pub fn of(
        &self,
        poses: &[crate::geometry::Pose],
        weights: &[f64],
    ) -> Option<crate::geometry::Pose> {
        match self.kind {
            EstimateKind::Mean => crate::geometry::average_poses(poses, weights),
            EstimateKind::Mode => crate::geometry::heaviest_cluster_mean(
                poses,
                weights,
                self.cluster_m,
                self.cluster_rad,
            ),
        }
    }
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            particles: 200,
            resampling: ResamplingScheme::default(),
            rule: RuleConfig::default(),
            motion: MotionConfig::default(),
            candidate: BoxCandidateParams::default(),
            rbpf: RbpfParams::default(),
            estimate: EstimateParams::default(),
        }
    }
}

impl TrackerConfig {
    /// The default config with the given rule's defaults.
    pub fn with_rule(rule: RuleConfig) -> Self {
        Self {
            rule,
            ..Self::default()
        }
    }

    /// The config of the tracker of rule `name`, from a base config: the base's own rule
    /// when the base came from a file and names that rule (its parameters were set there),
    /// else that rule's defaults; everything else from the base. `None` for an unknown
    /// rule.
    pub fn for_rule(&self, name: &str, from_file: bool) -> Option<Self> {
        let rule = if from_file && self.rule.name() == name {
            self.rule.clone()
        } else {
            RuleConfig::default_for(name)?
        };
        Some(Self {
            rule,
            ..self.clone()
        })
    }

    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        read_config(path, "tracker config", Self::parse)
    }

    /// Parses and validates config text; `path` is used in messages only.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        parse_config(text, path, "tracker config", Self::validate)
    }

    /// Checks every value; on failure returns the dotted key and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if let Err(reason) = check_particles(self.particles) {
            return Err(("particles".into(), reason));
        }
        self.rule.validate()?;
        self.motion.validate()?;
        self.rbpf.validate()?;
        let c = &self.candidate;
        let finite_non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((
                    format!("candidate.{key}"),
                    format!("must be a finite number ≥ 0, got {v}"),
                ))
            }
        };
        finite_non_negative("depth_sigma_m", c.depth_sigma_m)?;
        finite_non_negative("surface_to_center_m", c.surface_to_center_m)?;
        if !(c.min_depth_m.is_finite() && c.min_depth_m > 0.0) {
            return Err((
                "candidate.min_depth_m".into(),
                format!("must be a finite number > 0, got {}", c.min_depth_m),
            ));
        }
        if !(c.max_depth_m.is_finite() && c.max_depth_m >= c.min_depth_m) {
            return Err((
                "candidate.max_depth_m".into(),
                format!(
                    "must be ≥ min_depth_m ({}), got {}",
                    c.min_depth_m, c.max_depth_m
                ),
            ));
        }
        if !(c.box_scale > 0.0 && c.box_scale <= 1.0) {
            return Err((
                "candidate.box_scale".into(),
                format!("must be in (0, 1], got {}", c.box_scale),
            ));
        }
        let e = &self.estimate;
        for (key, v) in [("cluster_m", e.cluster_m), ("cluster_rad", e.cluster_rad)] {
            if !(v.is_finite() && v > 0.0) {
                return Err((
                    format!("estimate.{key}"),
                    format!("must be a finite number > 0, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// The config as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// The most particles a tracker (or a node of an articulated one) may have: a step holds
/// several buffers of this length, and a typo such as `particles = 2000000000` should be
/// an error naming the key, not an allocation failure.
pub const MAX_PARTICLES: usize = 1_000_000;

/// `Ok` when `n` is in `[1, MAX_PARTICLES]`, else what is wrong.
pub fn check_particles(n: usize) -> Result<(), String> {
    if (1..=MAX_PARTICLES).contains(&n) {
        Ok(())
    } else {
        Err(format!("must be in [1, {MAX_PARTICLES}], got {n}"))
    }
}
