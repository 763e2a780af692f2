//! `ParticleFilter`: the step of fig. 3.2, split into `predict` and `update` around scoring.

use std::sync::Arc;
use std::time::Instant;

use rand::SeedableRng;

use super::{
    BoxCandidate, CandidateDistribution, CandidateSource, EstimateCandidate, FilterRng,
    MotionModel, Origin, Particle, Plan, Reinvigoration, RuleError, StepReport, StepTimings,
    normalize_likelihoods,
};
use crate::config::TrackerConfig;
use crate::dataset::Frame;
use crate::evidence::{Evidence, EvidenceError, EvidenceModel};
use crate::geometry::Pose;

/// A failure of a filter step. The filter's particle set is left as it was before the
/// failing step.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FilterError {
    /// The config is invalid.
    #[error("tracker config: key `{key}` {reason}")]
    Config {
        /// The dotted key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The reinvigoration rule rejected the previous set's evidence.
    #[error("frame {frame}: reinvigoration rule `{rule}`: {source}")]
    Rule {
        /// Frame index.
        frame: usize,
        /// The rule's name.
        rule: &'static str,
        /// What it rejected.
        source: RuleError,
    },
    /// The evidence model failed.
    #[error("frame {frame}: evidence model `{model}`: {source}")]
    Evidence {
        /// Frame index.
        frame: usize,
        /// The model's name.
        model: String,
        /// Its error.
        source: EvidenceError,
    },
    /// The evidence model returned a score that is negative, `NaN` or infinite.
    #[error(
        "frame {frame}: evidence model `{model}` gave particle {particle} {field} = {value}, not a finite number ≥ 0"
    )]
    InvalidEvidence {
        /// Frame index.
        frame: usize,
        /// The model's name.
        model: String,
        /// Particle index.
        particle: usize,
        /// Which score.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// `update` was given evidence for a different number of particles.
    #[error("frame {frame}: {got} evidence values for {expected} particles")]
    EvidenceLength {
        /// Frame index.
        frame: usize,
        /// Number of particles.
        expected: usize,
        /// Number of values given.
        got: usize,
    },
    /// The frame's time is not finite or goes backwards.
    #[error(
        "frame {frame}: time {time_s} s is not finite or is before the previous frame's ({previous_s} s)"
    )]
    Time {
        /// Frame index.
        frame: usize,
        /// Its time.
        time_s: f64,
        /// The previous frame's time.
        previous_s: f64,
    },
    /// `update` was called without a `predict` for that frame.
    #[error("frame {frame}: update without a prediction for this frame")]
    NotPredicted {
        /// Frame index.
        frame: usize,
    },
    /// A checkpoint taken beside its step's report ([`ParticleFilter::checkpoint_beside`])
    /// was restored without that report, or with another one.
    #[error(
        "the checkpoint of frame {frame} keeps its particle set in that step's report, which was not given{}",
        .given.as_ref().map(|(t, g)| format!(
            " (the report given, `{t}`'s of frame {g}, holds another set)"
        )).unwrap_or_default()
    )]
    CheckpointReport {
        /// The frame the checkpoint was taken after.
        frame: usize,
        /// The tracker and frame of the report given, if any.
        given: Option<(String, usize)>,
    },
}

struct Pending {
    frame: usize,
    time_s: f64,
    plan: Plan,
    from_candidates: usize,
    timings: StepTimings,
}

/// Everything a [`ParticleFilter`] carries from one frame to the next: its particle set
/// with their evidence and weights (or where to find them), the RNG, the previous
/// frame's time and the rule's state. Restoring one ([`ParticleFilter::restore`]) and
/// stepping on gives, bit for bit, what the filter gave after the step it was taken at.
///
/// One taken beside the step's report ([`ParticleFilter::checkpoint_beside`]) leaves the
/// set out, since the report holds the same set: it is a few hundred bytes instead of
/// the N particles with their evidence and weights, and is restored with that report
/// ([`ParticleFilter::restore_beside`]), which is checked to hold the same set (its
/// frame, and a hash of the set's bits). The debugger keeps one per tracker and frame,
/// beside the reports it keeps anyway.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterCheckpoint {
    rng: FilterRng,
    /// The set, or `None` when it is the report's of frame `frame`, whose set has the
    /// hash `fingerprint` ([`set_fingerprint`]).
    set: Option<ParticleSet>,
    len: usize,
    frame: Option<usize>,
    fingerprint: u64,
    previous_time_s: Option<f64>,
    rule: &'static str,
    rule_state: Vec<f64>,
}

/// A particle set with its evidence and (normalised) weights, shared with the filter and
/// its reports (none of them writes a buffer another holds).
#[derive(Debug, Clone, PartialEq)]
struct ParticleSet {
    particles: Arc<Vec<Particle>>,
    evidence: Arc<Vec<Evidence>>,
    weights: Arc<Vec<f64>>,
}

/// The buffer of `shared` to write, emptied: its own when nothing else holds it, else a
/// new one (so that a report or checkpoint that shares it keeps what it holds).
fn writable<T: Clone>(shared: &mut Arc<Vec<T>>) -> &mut Vec<T> {
    if Arc::get_mut(shared).is_none() {
        *shared = Arc::new(Vec::with_capacity(shared.len()));
    }
    let own = Arc::make_mut(shared);
    own.clear();
    own
}

/// Shares `fresh` as the new `shared`, and hands back the old buffer to fill next when
/// nothing else holds it (else a new one of the same capacity).
fn share<T>(shared: &mut Arc<Vec<T>>, fresh: &mut Vec<T>) {
    let capacity = fresh.capacity();
    let old = std::mem::replace(shared, Arc::new(std::mem::take(fresh)));
    *fresh = Arc::try_unwrap(old).unwrap_or_else(|_| Vec::with_capacity(capacity));
    fresh.clear();
}

impl FilterCheckpoint {
    /// The number of particles in the set.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when the set is in the checkpoint itself (restored without a report).
    pub fn holds_the_set(&self) -> bool {
        self.set.is_some()
    }
}

/// A particle's pose and velocities as bits.
fn particle_bits(p: &Particle) -> [u32; 13] {
    let (q, t) = (
        p.camera_from_object.rotation,
        p.camera_from_object.translation,
    );
    let (v, w) = (p.linear_velocity_m_s, p.angular_velocity_rad_s);
    [
        q.x, q.y, q.z, q.w, t.x, t.y, t.z, v.x, v.y, v.z, w.x, w.y, w.z,
    ]
    .map(f32::to_bits)
}

/// An evidence triple as bits.
fn evidence_bits(e: &Evidence) -> [u64; 3] {
    [e.likelihood, e.doubt, e.ambiguity].map(f64::to_bits)
}

/// A 64-bit FNV-1a hash of the bits of a particle set with its evidence and weights: a
/// report holds the set a compact checkpoint was taken with when the hashes agree.
fn set_fingerprint(particles: &[Particle], evidence: &[Evidence], weights: &[f64]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325_u64;
    let mut add = |bits: u64| {
        for byte in bits.to_le_bytes() {
            hash = (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    add(particles.len() as u64);
    particles
        .iter()
        .flat_map(particle_bits)
        .for_each(|x| add(u64::from(x)));
    add(evidence.len() as u64);
    evidence.iter().flat_map(evidence_bits).for_each(&mut add);
    add(weights.len() as u64);
    weights.iter().for_each(|w| add(w.to_bits()));
    hash
}

/// True when `report` holds exactly the set `particles`, `evidence`, `weights`, bit for
/// bit (so that restoring from it is restoring from a copy).
fn report_holds(
    report: &StepReport,
    particles: &[Particle],
    evidence: &[Evidence],
    weights: &[f64],
) -> bool {
    let same = |a: &[Particle], b: &[Particle]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| particle_bits(x) == particle_bits(y))
    };
    same(&report.particles, particles)
        && report.evidence.len() == evidence.len()
        && report
            .evidence
            .iter()
            .zip(evidence)
            .all(|(a, b)| evidence_bits(a) == evidence_bits(b))
        && report.weights.len() == weights.len()
        && report
            .weights
            .iter()
            .zip(weights)
            .all(|(a, b)| a.to_bits() == b.to_bits())
}

/// A particle filter for the 6D pose of one object.
pub struct ParticleFilter {
    name: String,
    config: TrackerConfig,
    seed: u64,
    rule: Box<dyn Reinvigoration>,
    motion: Box<dyn MotionModel>,
    box_candidate: Box<dyn CandidateDistribution>,
    estimate_candidate: EstimateCandidate,
    initial: Option<Box<dyn CandidateDistribution>>,
    evidence_model: Arc<dyn EvidenceModel>,
    rng: FilterRng,
    /// The set after the last step, shared with its report.
    particles: Arc<Vec<Particle>>,
    evidence: Arc<Vec<Evidence>>,
    weights: Arc<Vec<f64>>,
    /// The last report's origins.
    origins: Arc<Vec<Origin>>,
    previous_time_s: Option<f64>,
    /// The set being predicted, and where each of its particles came from.
    next: Vec<Particle>,
    next_origins: Vec<Origin>,
    ancestors: Vec<usize>,
    poses: Vec<Pose>,
    pending: Option<Pending>,
    /// The scoring buffer of `step`, reused.
    scored: Vec<Evidence>,
}

fn micros(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e6
}

impl ParticleFilter {
    /// A filter named `name` tracking `object`, scored by `evidence_model`, seeded by `seed`.
    pub fn new(
        name: impl Into<String>,
        config: TrackerConfig,
        object: impl Into<String>,
        evidence_model: Arc<dyn EvidenceModel>,
        seed: u64,
    ) -> Result<Self, FilterError> {
        config
            .validate()
            .map_err(|(key, reason)| FilterError::Config { key, reason })?;
        let object = object.into();
        let box_candidate = BoxCandidate {
            object: object.clone(),
            params: config.candidate.clone(),
        };
        let estimate_candidate = EstimateCandidate {
            object,
            params: config.rule.estimate_spread().unwrap_or_default(),
            fallback: box_candidate.clone(),
        };
        let n = config.particles;
        let mut filter = Self {
            name: name.into(),
            rule: config.rule.build(),
            motion: config.motion.build(),
            config,
            seed,
            box_candidate: Box::new(box_candidate),
            estimate_candidate,
            initial: None,
            evidence_model,
            rng: FilterRng::seed_from_u64(seed),
            particles: Arc::new(Vec::with_capacity(n)),
            evidence: Arc::new(Vec::with_capacity(n)),
            weights: Arc::new(Vec::with_capacity(n)),
            origins: Arc::new(Vec::with_capacity(n)),
            previous_time_s: None,
            next: Vec::with_capacity(n),
            next_origins: Vec::with_capacity(n),
            ancestors: Vec::with_capacity(n),
            poses: Vec::with_capacity(n),
            pending: None,
            scored: Vec::with_capacity(n),
        };
        filter.reset();
        Ok(filter)
    }

    /// Draws the first frame's particles from `initial` instead of the detection box (to
    /// start from a given guess, e.g. a wrong one in a recovery test).
    pub fn with_initial(mut self, initial: Box<dyn CandidateDistribution>) -> Self {
        self.initial = Some(initial);
        self
    }

    /// Draws detection-box candidates (at the first frame and when reinvigorating) from
    /// `candidate` instead of the default [`BoxCandidate`] (e.g. a
    /// [`CodebookCandidate`](super::CodebookCandidate), whose rotations match the
    /// observed depth).
    pub fn with_box_candidate(mut self, candidate: Box<dyn CandidateDistribution>) -> Self {
        self.box_candidate = candidate;
        self
    }

    /// The tracker's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The config.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Forgets every frame and restores the RNG to the seed: the next step is a first frame.
    pub fn reset(&mut self) {
        self.rng = FilterRng::seed_from_u64(self.seed);
        // Emptied (a report or checkpoint that shares them keeps its own).
        writable(&mut self.particles);
        writable(&mut self.evidence);
        writable(&mut self.weights);
        self.previous_time_s = None;
        self.pending = None;
        self.rule.start();
    }

    /// The current particle set (after the last update).
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// The state after the last step (see [`FilterCheckpoint`]).
    pub fn checkpoint(&self) -> FilterCheckpoint {
        FilterCheckpoint {
            rng: self.rng.clone(),
            set: Some(ParticleSet {
                particles: Arc::clone(&self.particles),
                evidence: Arc::clone(&self.evidence),
                weights: Arc::clone(&self.weights),
            }),
            len: self.particles.len(),
            frame: None,
            fingerprint: 0,
            previous_time_s: self.previous_time_s,
            rule: self.rule.name(),
            rule_state: self.rule.state(),
        }
    }

    /// The state after the last step, whose report is `report`, without the particle set
    /// when the report holds it bit for bit (it does, when it is that step's report): see
    /// [`FilterCheckpoint`]. Restored by [`ParticleFilter::restore_beside`] with the same
    /// report.
    pub fn checkpoint_beside(&self, report: &StepReport) -> FilterCheckpoint {
        if !report_holds(report, &self.particles, &self.evidence, &self.weights) {
            return self.checkpoint();
        }
        FilterCheckpoint {
            rng: self.rng.clone(),
            set: None,
            len: self.particles.len(),
            frame: Some(report.frame),
            fingerprint: set_fingerprint(&self.particles, &self.evidence, &self.weights),
            previous_time_s: self.previous_time_s,
            rule: self.rule.name(),
            rule_state: self.rule.state(),
        }
    }

    /// Puts the filter back in the state of `checkpoint`; a pending prediction is dropped.
    /// The rule's state is restored when the checkpoint was taken with the same rule.
    /// A checkpoint taken beside a report ([`ParticleFilter::checkpoint_beside`]) needs
    /// that report: [`ParticleFilter::restore_beside`]; given here, it is an error.
    pub fn restore(&mut self, checkpoint: &FilterCheckpoint) -> Result<(), FilterError> {
        self.restore_from(checkpoint, None)
    }

    /// [`ParticleFilter::restore`] for a checkpoint taken beside `report`, the report of
    /// the step it was taken after (any checkpoint of the filter is accepted: one that
    /// holds its set ignores the report).
    pub fn restore_beside(
        &mut self,
        checkpoint: &FilterCheckpoint,
        report: &StepReport,
    ) -> Result<(), FilterError> {
        self.restore_from(checkpoint, Some(report))
    }

    fn restore_from(
        &mut self,
        checkpoint: &FilterCheckpoint,
        report: Option<&StepReport>,
    ) -> Result<(), FilterError> {
        let (particles, evidence, weights) = match (&checkpoint.set, report) {
            // Shared, not copied: the filter writes new buffers while these are held.
            (Some(set), _) => (&set.particles, &set.evidence, &set.weights),
            (None, Some(r))
                if Some(r.frame) == checkpoint.frame
                    && set_fingerprint(&r.particles, &r.evidence, &r.weights)
                        == checkpoint.fingerprint =>
            {
                (&r.particles, &r.evidence, &r.weights)
            }
            (None, _) => {
                return Err(FilterError::CheckpointReport {
                    frame: checkpoint.frame.unwrap_or(0),
                    given: report.map(|r| (r.tracker.clone(), r.frame)),
                });
            }
        };
        self.rng = checkpoint.rng.clone();
        self.particles = Arc::clone(particles);
        self.evidence = Arc::clone(evidence);
        self.weights = Arc::clone(weights);
        self.previous_time_s = checkpoint.previous_time_s;
        self.pending = None;
        self.rule.start();
        if checkpoint.rule == self.rule.name() {
            self.rule.set_state(&checkpoint.rule_state);
        }
        Ok(())
    }

    /// Replaces the reinvigoration rule (e.g. new parameters) from the next step on. A rule
    /// of the same kind keeps the running state of the old one (AugMCL's averages, the
    /// annealing cycle); another kind starts fresh. The particle set is kept.
    pub fn set_rule(&mut self, rule: crate::filter::RuleConfig) -> Result<(), FilterError> {
        let config = TrackerConfig {
            rule,
            ..self.config.clone()
        };
        config
            .validate()
            .map_err(|(key, reason)| FilterError::Config { key, reason })?;
        let state = self.rule.state();
        let same_kind = config.rule.name() == self.rule.name();
        let mut built = config.rule.build();
        built.start();
        if same_kind {
            built.set_state(&state);
        }
        self.estimate_candidate.params = config.rule.estimate_spread().unwrap_or_default();
        self.rule = built;
        self.config = config;
        Ok(())
    }

    /// Steps 1–3 for `frame`: plan, draw and move. The hypotheses to score are then
    /// [`ParticleFilter::hypotheses`].
    pub fn predict(&mut self, frame: &Frame) -> Result<&Plan, FilterError> {
        let start = Instant::now();
        let previous_s = self.previous_time_s.unwrap_or(frame.time_s);
        if !frame.time_s.is_finite() || frame.time_s < previous_s {
            return Err(FilterError::Time {
                frame: frame.index,
                time_s: frame.time_s,
                previous_s,
            });
        }
        let dt_s = (frame.time_s - previous_s) as f32;
        let first = self.particles.is_empty();
        let plan = if first {
            self.rule.start()
        } else {
            self.rule
                .plan_weighted(&self.evidence, &self.weights)
                .map_err(|source| FilterError::Rule {
                    frame: frame.index,
                    rule: self.rule.name(),
                    source,
                })?
        };
        let n = self.config.particles;
        let (from_candidates, from_belief) = if first { (n, 0) } else { plan.counts(n) };
        let rule_us = micros(start);

        let draw_start = Instant::now();
        self.next.clear();
        self.next_origins.clear();
        match (first, &self.initial, plan.source) {
            (true, Some(initial), _) => initial.sample(frame, n, &mut self.rng, &mut self.next),
            (_, _, CandidateSource::PoseEstimate) => self.estimate_candidate.sample(
                frame,
                from_candidates,
                &mut self.rng,
                &mut self.next,
            ),
            _ => self
                .box_candidate
                .sample(frame, from_candidates, &mut self.rng, &mut self.next),
        }
        let candidates_us = micros(draw_start);
        let origin = match (first, plan.source) {
            (false, CandidateSource::PoseEstimate) => Origin::Estimate,
            _ => Origin::Candidate,
        };
        self.next_origins.resize(from_candidates, origin);
        if from_belief > 0 {
            self.config.resampling.resample(
                &self.weights,
                from_belief,
                &mut self.rng,
                &mut self.ancestors,
            );
            let previous = &self.particles;
            self.next
                .extend(self.ancestors.iter().map(|&a| previous[a]));
            self.next_origins.extend(
                self.ancestors
                    .iter()
                    .map(|&a| Origin::Belief { ancestor: a as u32 }),
            );
        }
        let draw_us = micros(draw_start);

        let motion_start = Instant::now();
        self.motion
            .propagate(&mut self.next[from_candidates..], dt_s, &mut self.rng);
        let motion_us = micros(motion_start);

        self.poses.clear();
        self.poses
            .extend(self.next.iter().map(|p| p.camera_from_object));
        let pending = self.pending.insert(Pending {
            frame: frame.index,
            time_s: frame.time_s,
            plan,
            from_candidates,
            timings: StepTimings {
                rule_us,
                draw_us,
                candidates_us,
                motion_us,
                ..StepTimings::default()
            },
        });
        Ok(&pending.plan)
    }

    /// The predicted hypotheses of the pending frame, to be scored.
    pub fn hypotheses(&self) -> &[Pose] {
        &self.poses
    }

    /// Steps 5–6 for the pending frame, given the evidence of each hypothesis.
    pub fn update(
        &mut self,
        frame: &Frame,
        evidence: &[Evidence],
    ) -> Result<StepReport, FilterError> {
        let start = Instant::now();
        let pending = match self.pending.take() {
            Some(p) if p.frame == frame.index => p,
            _ => return Err(FilterError::NotPredicted { frame: frame.index }),
        };
        if evidence.len() != self.next.len() {
            return Err(FilterError::EvidenceLength {
                frame: frame.index,
                expected: self.next.len(),
                got: evidence.len(),
            });
        }
        if !Evidence::all_valid(evidence) {
            let (particle, (field, value)) = evidence
                .iter()
                .enumerate()
                .find_map(|(i, e)| e.invalid_field().map(|f| (i, f)))
                .unwrap_or((0, ("likelihood", f64::NAN)));
            return Err(FilterError::InvalidEvidence {
                frame: frame.index,
                model: self.evidence_model.name().to_string(),
                particle,
                field,
                value,
            });
        }
        let inv_t = 1.0 / pending.plan.temperature.max(1.0);
        let (log_mean_weight, sum_sq) = normalize_likelihoods(
            evidence.iter().map(|e| e.likelihood),
            inv_t,
            writable(&mut self.weights),
        );
        let ess = if sum_sq > 0.0 { 1.0 / sum_sq } else { 0.0 };
        let best_index = self
            .weights
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |(bi, bw), (i, &w)| {
                if w > bw { (i, w) } else { (bi, bw) }
            })
            .0;
        let estimate = self
            .config
            .estimate
            .of(&self.poses, &self.weights)
            .unwrap_or(self.poses[best_index]);

        share(&mut self.particles, &mut self.next);
        share(&mut self.origins, &mut self.next_origins);
        writable(&mut self.evidence).extend_from_slice(evidence);
        self.previous_time_s = Some(pending.time_s);
        let n = self.particles.len();
        let mut timings = pending.timings;
        timings.weigh_us = micros(start);
        timings.total_us = timings.rule_us + timings.draw_us + timings.motion_us + timings.weigh_us;
        Ok(StepReport {
            tracker: self.name.clone(),
            frame: pending.frame,
            time_s: pending.time_s,
            particles: Arc::clone(&self.particles),
            rotation_mass: Vec::new(),
            origins: Arc::clone(&self.origins),
            evidence: Arc::clone(&self.evidence),
            weights: Arc::clone(&self.weights),
            plan: pending.plan,
            from_candidates: pending.from_candidates,
            from_belief: n - pending.from_candidates,
            ess,
            log_mean_weight,
            estimate,
            best_index,
            timings,
        })
    }

    /// One whole step: predict, score with the filter's evidence model, update.
    pub fn step(&mut self, frame: &Frame) -> Result<StepReport, FilterError> {
        self.predict(frame)?;
        let score_start = Instant::now();
        // The scoring buffer is kept between steps: no allocation per frame.
        let mut evidence = std::mem::take(&mut self.scored);
        evidence.clear();
        evidence.resize(self.poses.len(), Evidence::default());
        let scored = self
            .evidence_model
            .score(frame, &self.poses, &mut evidence)
            .map_err(|source| FilterError::Evidence {
                frame: frame.index,
                model: self.evidence_model.name().to_string(),
                source,
            });
        let score_us = micros(score_start);
        let report = scored.and_then(|()| self.update(frame, &evidence));
        self.scored = evidence;
        let mut report = report?;
        report.timings.score_us = score_us;
        report.timings.total_us += score_us;
        Ok(report)
    }
}
