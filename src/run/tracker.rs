//! The one interface a run steps: [`Tracker`], implemented by the particle filter (every
//! reinvigoration rule), the PoseRBPF-style baselines and the BP trackers of articulated
//! robots, so that one frame loop ([`super::Run`]) serves them all.

use crate::bp::{BpCheckpoint, BpError, BpReport, BpTracker};
use crate::config::TrackerConfig;
use crate::dataset::Frame;
use crate::filter::{
    FilterCheckpoint, FilterError, ParticleFilter, RbpfCheckpoint, RbpfTracker, RuleConfig,
    StepReport,
};

/// Why a tracker could not do what was asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// The particle filter's step failed.
    #[error(transparent)]
    Filter(#[from] FilterError),
    /// The PoseRBPF baseline's step failed.
    #[error("{0}")]
    Rbpf(Box<dyn std::error::Error + Send + Sync>),
    /// The BP tracker's step failed.
    #[error(transparent)]
    Bp(#[from] BpError),
    /// The tracker does not support this (e.g. a reinvigoration rule on PoseRBPF).
    #[error("tracker `{tracker}` has no {what}")]
    Unsupported {
        /// The tracker.
        tracker: String,
        /// What it lacks.
        what: &'static str,
    },
}

/// A tracker's whole state after a frame: restoring it and stepping on gives, bit for
/// bit, what the tracker gave after the frame it was taken at.
#[derive(Debug, Clone)]
pub enum Checkpoint {
    /// A particle filter's.
    Filter(FilterCheckpoint),
    /// A PoseRBPF baseline's.
    Rbpf(RbpfCheckpoint),
    /// A BP tracker's.
    Bp(BpCheckpoint),
}

/// A tracker stepped frame by frame. `Report` is what one step produces: a
/// [`StepReport`] for trackers of one object's 6D pose, a [`BpReport`] for articulated
/// trackers.
pub trait Tracker: Send {
    /// What one step reports.
    type Report;
    /// The tracker's name (unique within a run).
    fn name(&self) -> &str;
    /// One frame.
    fn step(&mut self, frame: &Frame) -> Result<Self::Report, TrackError>;
    /// Forgets every frame: the next step is a first frame, with the seed's RNG.
    fn reset(&mut self);
    /// The state after the last step, whose report is `report`. What the report already
    /// holds may be left out (a particle filter's set): the checkpoint is then restored
    /// with that report.
    fn checkpoint(&self, report: &Self::Report) -> Checkpoint;
    /// Puts the tracker back in the state of `checkpoint` (taken from a tracker of the
    /// same kind), `report` being the report it was taken beside.
    fn restore(&mut self, checkpoint: &Checkpoint, report: &Self::Report)
    -> Result<(), TrackError>;
    /// The particle filter's config, for trackers that are one.
    fn config(&self) -> Option<&TrackerConfig> {
        None
    }
    /// Replaces the reinvigoration rule from the next step on (particle filters only).
    fn set_rule(&mut self, rule: RuleConfig) -> Result<(), TrackError> {
        let _ = rule;
        Err(TrackError::Unsupported {
            tracker: self.name().to_string(),
            what: "reinvigoration rule to edit",
        })
    }
}

fn mismatch(tracker: &str) -> TrackError {
    TrackError::Unsupported {
        tracker: tracker.to_string(),
        what: "checkpoint of that kind",
    }
}

impl Tracker for ParticleFilter {
    type Report = StepReport;

    fn name(&self) -> &str {
        ParticleFilter::name(self)
    }

    fn step(&mut self, frame: &Frame) -> Result<StepReport, TrackError> {
        Ok(ParticleFilter::step(self, frame)?)
    }

    fn reset(&mut self) {
        ParticleFilter::reset(self);
    }

    fn checkpoint(&self, report: &StepReport) -> Checkpoint {
        Checkpoint::Filter(ParticleFilter::checkpoint_beside(self, report))
    }

    fn restore(&mut self, checkpoint: &Checkpoint, report: &StepReport) -> Result<(), TrackError> {
        match checkpoint {
            Checkpoint::Filter(c) => Ok(ParticleFilter::restore_beside(self, c, report)?),
            _ => Err(mismatch(ParticleFilter::name(self))),
        }
    }

    fn config(&self) -> Option<&TrackerConfig> {
        Some(ParticleFilter::config(self))
    }

    fn set_rule(&mut self, rule: RuleConfig) -> Result<(), TrackError> {
        Ok(ParticleFilter::set_rule(self, rule)?)
    }
}

impl Tracker for RbpfTracker {
    type Report = StepReport;

    fn name(&self) -> &str {
        RbpfTracker::name(self)
    }

    fn step(&mut self, frame: &Frame) -> Result<StepReport, TrackError> {
        RbpfTracker::step(self, frame).map_err(TrackError::Rbpf)
    }

    fn reset(&mut self) {
        RbpfTracker::reset(self);
    }

    fn checkpoint(&self, _report: &StepReport) -> Checkpoint {
        Checkpoint::Rbpf(RbpfTracker::checkpoint(self))
    }

    fn restore(&mut self, checkpoint: &Checkpoint, _report: &StepReport) -> Result<(), TrackError> {
        match checkpoint {
            Checkpoint::Rbpf(c) => {
                RbpfTracker::restore(self, c);
                Ok(())
            }
            _ => Err(mismatch(RbpfTracker::name(self))),
        }
    }
}

impl Tracker for BpTracker {
    type Report = BpReport;

    fn name(&self) -> &str {
        BpTracker::name(self)
    }

    fn step(&mut self, frame: &Frame) -> Result<BpReport, TrackError> {
        Ok(BpTracker::step(self, frame)?)
    }

    fn reset(&mut self) {
        BpTracker::reset(self);
    }

    fn checkpoint(&self, _report: &BpReport) -> Checkpoint {
        Checkpoint::Bp(BpTracker::checkpoint(self))
    }

    fn restore(&mut self, checkpoint: &Checkpoint, _report: &BpReport) -> Result<(), TrackError> {
        match checkpoint {
            Checkpoint::Bp(c) => {
                BpTracker::restore(self, c);
                Ok(())
            }
            _ => Err(mismatch(BpTracker::name(self))),
        }
    }
}
