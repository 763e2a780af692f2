//! beliefscope: run sampling-based pose trackers on RGB-D sequences and inspect every
//! particle's support (likelihood), doubt (counter-hypothetical likelihood) and ambiguity.
//!
//! The modules follow the data flow of one frame:
//! [`dataset`] → [`filter`] (with [`evidence`] scoring the hypotheses, on [`geometry`]) →
//! [`filter::StepReport`], which everything downstream reads. [`run`] is the one loop that
//! runs trackers over a sequence for every front end (from a serde [`run::RunSpec`]), and
//! [`sweep`] splits many runs into jobs and merges their results. See `ARCHITECTURE.md`.

#[cfg(feature = "app")]
pub mod app;
pub mod bp;
pub mod config;
pub mod dataset;
pub mod eval;
pub mod evidence;
pub mod filter;
pub mod geometry;
pub mod label;
pub mod learn;
pub mod mesh;
pub mod palette;
#[cfg(feature = "record")]
pub mod record;
pub mod register;
pub mod render;
pub mod robot;
pub mod run;
pub mod session;
mod simd;
pub mod sweep;

pub use config::{ConfigError, EstimateKind, EstimateParams, EvidenceConfig, TrackerConfig};
pub use evidence::{Evidence, EvidenceModel};
pub use filter::{ParticleFilter, StepReport};
pub use geometry::{PinholeCamera, Pose};
