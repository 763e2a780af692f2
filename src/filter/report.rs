//! `StepReport`: everything one filter step produced, the one thing downstream reads.

use std::sync::Arc;

use serde::Serialize;

use super::{Origin, Particle, Plan};
use crate::evidence::Evidence;
use crate::geometry::Pose;

/// Wall-clock durations of the parts of one step, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StepTimings {
    /// The reinvigoration rule.
    pub rule_us: f64,
    /// Resampling and candidate draws.
    pub draw_us: f64,
    /// Of `draw_us`, the candidate draws (from the detection box, the codebook match or
    /// the pose estimate).
    pub candidates_us: f64,
    /// The motion model.
    pub motion_us: f64,
    /// The evidence model.
    pub score_us: f64,
    /// Weights, ESS and the estimate.
    pub weigh_us: f64,
    /// The whole step.
    pub total_us: f64,
}

impl StepTimings {
    /// The step's bookkeeping: everything but the evidence model and the candidate
    /// draws (the rule, resampling, the motion model, weights and the estimate).
    pub fn bookkeeping_us(&self) -> f64 {
        (self.total_us - self.score_us - self.candidates_us).max(0.0)
    }
}

/// The outcome of one step of a particle filter.
///
/// Everything but `timings` is a deterministic function of the sequence, the config and
/// the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    /// The tracker's name.
    pub tracker: String,
    /// Frame index.
    pub frame: usize,
    /// Sensor time of the frame, seconds.
    pub time_s: f64,
    /// The particle set after the step (shared with the filter, not copied: the filter
    /// writes the next set into other buffers).
    pub particles: Arc<Vec<Particle>>,
    /// PoseRBPF baselines: per particle, the share of its rotation posterior in the bin
    /// its reported rotation comes from (the best one). Empty for particle filters, whose
    /// particles are whole poses.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rotation_mass: Vec<f64>,
    /// Where each particle came from.
    pub origins: Arc<Vec<Origin>>,
    /// Each particle's evidence triple.
    pub evidence: Arc<Vec<Evidence>>,
    /// Normalised weights (summing to one).
    pub weights: Arc<Vec<f64>>,
    /// The rule's plan for this frame: rate, source, temperature and diagnostics.
    pub plan: Plan,
    /// Particles drawn from the candidate distribution.
    pub from_candidates: usize,
    /// Particles resampled from the previous belief.
    pub from_belief: usize,
    /// Effective sample size of the weights.
    pub ess: f64,
    /// `ln mean(L^(1/T))`, `None` when every likelihood was zero (uniform fallback).
    pub log_mean_weight: Option<f64>,
    /// The weighted mean pose of the set (on SE(3)).
    pub estimate: Pose,
    /// Index of the particle with the largest weight.
    pub best_index: usize,
    /// Durations of the parts of the step.
    pub timings: StepTimings,
}

impl StepReport {
    /// The particle with the largest weight.
    pub fn best(&self) -> Option<&Particle> {
        self.particles.get(self.best_index)
    }

    /// The log of each normalised weight (`−∞` for a zero weight).
    pub fn log_weights(&self) -> Vec<f64> {
        self.weights.iter().map(|w| w.ln()).collect()
    }

    /// The mean evidence over the set (unweighted).
    pub fn mean_evidence(&self) -> Evidence {
        let n = self.evidence.len().max(1) as f64;
        let mut m = Evidence::default();
        for e in self.evidence.iter() {
            m.likelihood += e.likelihood;
            m.doubt += e.doubt;
            m.ambiguity += e.ambiguity;
        }
        Evidence::new(m.likelihood / n, m.doubt / n, m.ambiguity / n)
    }

    /// The report with its timings zeroed: what must be identical between two runs.
    pub fn without_timings(&self) -> StepReport {
        StepReport {
            timings: StepTimings::default(),
            ..self.clone()
        }
    }
}
