//! beliefscope: run sampling-based pose trackers on RGB-D sequences and inspect every
//! particle's support (likelihood), doubt (counter-hypothetical likelihood) and ambiguity.
//!
//! The modules follow the data flow of one frame:
//! [`dataset`] → [`filter`] (with [`evidence`] scoring the hypotheses, on [`geometry`]) →
//! [`filter::StepReport`], which everything downstream reads. See `ARCHITECTURE.md`.

pub mod app;
pub mod bp;
pub mod config;
pub mod dataset;
pub mod eval;
pub mod evidence;
pub mod filter;
pub mod geometry;
pub mod mesh;
pub mod palette;
pub mod record;
pub mod render;
pub mod robot;
pub mod session;

pub use config::{ConfigError, TrackerConfig};
pub use evidence::{Evidence, EvidenceModel};
pub use filter::{ParticleFilter, StepReport};
pub use geometry::{PinholeCamera, Pose};
