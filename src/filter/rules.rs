//! Reinvigoration rules: how many particles of the next set come from the candidate
//! distribution, decided from the scores of the previous set (fig. 3.2).
//!
//! | rule | rate α |
//! |---|---|
//! | `none` | 0 |
//! | `fixed` | `rate` (PoseRBPF++ uses 0.5) |
//! | `srl` | `1 − mean(L)/β`, clamped to `[0, 1]` (eq. 3.6) |
//! | `augmcl` | `max(0, 1 − w_fast/w_slow)`, running averages of `mean(L)` |
//! | `anneal` | 0; the weights are tempered `L^(1/T)` with a cyclic `T` |
//! | `e2e` | `rate`, drawn around the per-frame pose estimate |
//! | `chpf` | `1 − ΣL/(ΣC + ΣL)` (eq. 3.8) |
//!
//! Every rule's [`Plan`] carries the rate it used and the quantities it came from.
//! Scores that are negative, `NaN` or infinite are an error ([`RuleError`]), never a
//! silent fallback; the documented fallbacks are for well-defined degenerate sets
//! (all likelihoods zero, all evidence zero).

use serde::{Deserialize, Serialize};

use super::candidate::GaussianParams;
use crate::evidence::Evidence;

/// Which candidate distribution reinvigorated particles come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CandidateSource {
    /// Uniform orientation × translation through the detection box.
    DetectionBox,
    /// A Gaussian around the per-frame pose estimate.
    PoseEstimate,
}

/// A rule's decision for one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// Share of the set drawn from the candidate distribution, in `[0, 1]`.
    pub rate: f64,
    /// Which candidate distribution.
    pub source: CandidateSource,
    /// Temperature `T ≥ 1` of this frame's weights `L^(1/T)`.
    pub temperature: f64,
    /// The quantities the rate came from, by name, in a fixed order.
    pub diagnostics: Vec<(&'static str, f64)>,
}

impl Plan {
    /// The plan of the first frame: every particle from the candidate distribution.
    pub fn initial() -> Self {
        Self {
            rate: 1.0,
            source: CandidateSource::DetectionBox,
            temperature: 1.0,
            diagnostics: Vec::new(),
        }
    }

    fn with_rate(rate: f64) -> Self {
        Self {
            rate,
            ..Self::initial()
        }
    }

    fn diagnostic(mut self, name: &'static str, value: f64) -> Self {
        self.diagnostics.push((name, value));
        self
    }

    /// `(from candidates, from the belief)`: integers summing to `n`, the first the
    /// nearest integer to `rate · n`.
    pub fn counts(&self, n: usize) -> (usize, usize) {
        let rate = if self.rate.is_finite() {
            self.rate.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let candidates = ((rate * n as f64).round() as usize).min(n);
        (candidates, n - candidates)
    }
}

/// Scores a rule cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RuleError {
    /// A score is negative, `NaN` or infinite.
    #[error("particle {particle}: {field} is {value}, not a finite number ≥ 0")]
    InvalidEvidence {
        /// Index of the particle in the scored set.
        particle: usize,
        /// Which score.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The previous set is empty.
    #[error("the previous particle set is empty")]
    EmptySet,
    /// A rule that reads the weights got a different number of them than the set has.
    #[error("{got} weights for a set of {expected} particles")]
    WeightCount {
        /// The set's size.
        expected: usize,
        /// How many weights came.
        got: usize,
    },
    /// A weight handed to a rule that reads them is negative, `NaN` or infinite.
    #[error("particle {particle}: its weight is {value}, not a finite number ≥ 0")]
    InvalidWeight {
        /// Index of the particle in the set.
        particle: usize,
        /// Its weight.
        value: f64,
    },
}

/// A reinvigoration rule. `start` begins a run (and resets any state); `plan_weighted`
/// (by default `plan`) is called once per later frame with the evidence of the previous
/// frame's set and its weights.
pub trait Reinvigoration: Send {
    /// The rule's name, as in configs.
    fn name(&self) -> &'static str;

    /// Resets the rule's state and returns the first frame's plan (all candidates).
    fn start(&mut self) -> Plan {
        Plan::initial()
    }

    /// The plan for the next frame, from the evidence of the previous frame's set (one
    /// triple per particle, in the set's order).
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError>;

    /// The plan for the next frame from the previous set's evidence and its normalised
    /// importance weights (those its resampling draws from, in the same order). The
    /// filter calls this one. Every rule but `chpf` with `belief_weighted` reads the
    /// evidence alone, and the default ignores the weights.
    fn plan_weighted(&mut self, previous: &[Evidence], weights: &[f64]) -> Result<Plan, RuleError> {
        let _ = weights;
        self.plan(previous)
    }

    /// The rule's running state as numbers (empty for a rule without state), so that a
    /// filter can be checkpointed and a rule rebuilt with new parameters can go on from
    /// where the old one was.
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// Restores a state returned by [`Reinvigoration::state`] of the same rule; a state of
    /// the wrong length is ignored (the rule keeps its own).
    fn set_state(&mut self, state: &[f64]) {
        let _ = state;
    }
}

/// Sums of the evidence of a set, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvidenceTotals {
    /// Number of particles.
    pub n: usize,
    /// `Σ L`.
    pub likelihood: f64,
    /// `Σ C`.
    pub doubt: f64,
    /// `Σ A`.
    pub ambiguity: f64,
}

impl EvidenceTotals {
    /// Sums the evidence, failing on the first invalid score.
    pub fn of(evidence: &[Evidence]) -> Result<Self, RuleError> {
        if evidence.is_empty() {
            return Err(RuleError::EmptySet);
        }
        let mut t = EvidenceTotals {
            n: evidence.len(),
            likelihood: 0.0,
            doubt: 0.0,
            ambiguity: 0.0,
        };
        for e in evidence {
            t.likelihood += e.likelihood;
            t.doubt += e.doubt;
            t.ambiguity += e.ambiguity;
        }
        if !Evidence::all_valid(evidence)
            && let Some((particle, (field, value))) = evidence
                .iter()
                .enumerate()
                .find_map(|(i, e)| e.invalid_field().map(|f| (i, f)))
        {
            return Err(RuleError::InvalidEvidence {
                particle,
                field,
                value,
            });
        }
        Ok(t)
    }

    /// `mean(L)`.
    pub fn mean_likelihood(&self) -> f64 {
        self.likelihood / self.n as f64
    }
}

/// No reinvigoration: every particle after the first frame comes from the belief.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoReinvigoration;

impl Reinvigoration for NoReinvigoration {
    fn name(&self) -> &'static str {
        "none"
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        EvidenceTotals::of(previous)?;
        Ok(Plan::with_rate(0.0))
    }
}

/// A fixed share `rate` from the detection box every frame.
#[derive(Debug, Clone, Copy)]
pub struct FixedRate {
    /// The share, in `[0, 1]`.
    pub rate: f64,
}

impl Reinvigoration for FixedRate {
    fn name(&self) -> &'static str {
        "fixed"
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        EvidenceTotals::of(previous)?;
        Ok(Plan::with_rate(self.rate.clamp(0.0, 1.0)))
    }
}

/// Sensor Resetting Localisation (eq. 3.6): `α = 1 − mean(L)/β`, clamped to `[0, 1]`.
#[derive(Debug, Clone, Copy)]
pub struct SensorResetting {
    /// The "good likelihood" threshold `β > 0`.
    pub beta: f64,
}

impl Reinvigoration for SensorResetting {
    fn name(&self) -> &'static str {
        "srl"
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        let t = EvidenceTotals::of(previous)?;
        let mean = t.mean_likelihood();
        let rate = (1.0 - mean / self.beta).clamp(0.0, 1.0);
        Ok(Plan::with_rate(rate).diagnostic("mean_likelihood", mean))
    }
}

/// Augmented MCL (Probabilistic Robotics, table 8.3; nav2 AMCL): running averages of the
/// mean likelihood, `w_slow += α_slow (w_avg − w_slow)`, `w_fast += α_fast (w_avg − w_fast)`,
/// both starting at the first `w_avg`; `α = max(0, 1 − w_fast/w_slow)`.
///
/// With `reset_on_injection` (nav2's behaviour) both averages restart after any frame that
/// injects particles. While `w_slow` is zero (no likelihood seen yet) there is no reference
/// and the rate is 0.
#[derive(Debug, Clone, Copy)]
pub struct AugmentedMcl {
    /// Decay of the long-term average.
    pub alpha_slow: f64,
    /// Decay of the short-term average.
    pub alpha_fast: f64,
    /// Restart both averages after an injection.
    pub reset_on_injection: bool,
    averages: Option<(f64, f64)>,
}

impl AugmentedMcl {
    /// A rule with no history.
    pub fn new(alpha_slow: f64, alpha_fast: f64, reset_on_injection: bool) -> Self {
        Self {
            alpha_slow,
            alpha_fast,
            reset_on_injection,
            averages: None,
        }
    }
}

impl Reinvigoration for AugmentedMcl {
    fn name(&self) -> &'static str {
        "augmcl"
    }
    fn start(&mut self) -> Plan {
        self.averages = None;
        Plan::initial()
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        let w_avg = EvidenceTotals::of(previous)?.mean_likelihood();
        let (w_slow, w_fast) = match self.averages {
            None => (w_avg, w_avg),
            Some((s, f)) => (
                s + self.alpha_slow * (w_avg - s),
                f + self.alpha_fast * (w_avg - f),
            ),
        };
        let rate = if w_slow > 0.0 {
            (1.0 - w_fast / w_slow).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let plan = Plan::with_rate(rate)
            .diagnostic("w_avg", w_avg)
            .diagnostic("w_slow", w_slow)
            .diagnostic("w_fast", w_fast);
        let injects = plan.counts(previous.len()).0 > 0;
        self.averages = if self.reset_on_injection && injects {
            None
        } else {
            Some((w_slow, w_fast))
        };
        Ok(plan)
    }
    fn state(&self) -> Vec<f64> {
        self.averages.map(|(s, f)| vec![s, f]).unwrap_or_default()
    }
    fn set_state(&mut self, state: &[f64]) {
        self.averages = match state {
            [s, f] => Some((*s, *f)),
            _ => None,
        };
    }
}

/// Annealing: no injection; the weights are tempered `L^(1/T)` with `T` falling
/// geometrically from `max_temperature` to 1 over each cycle of `period_frames` frames.
#[derive(Debug, Clone, Copy)]
pub struct Annealing {
    /// Temperature at the start of each cycle, `≥ 1`.
    pub max_temperature: f64,
    /// Frames per cycle, `≥ 1`.
    pub period_frames: usize,
    frame: usize,
}

impl Annealing {
    /// A schedule starting at the beginning of a cycle.
    pub fn new(max_temperature: f64, period_frames: usize) -> Self {
        Self {
            max_temperature,
            period_frames,
            frame: 0,
        }
    }

    /// The temperature at frame `t` of a run.
    pub fn temperature_at(&self, t: usize) -> f64 {
        let period = self.period_frames.max(1);
        if period == 1 {
            return self.max_temperature.max(1.0);
        }
        let k = (t % period) as f64;
        let remaining = 1.0 - k / (period - 1) as f64;
        self.max_temperature.max(1.0).powf(remaining)
    }
}

impl Reinvigoration for Annealing {
    fn name(&self) -> &'static str {
        "anneal"
    }
    fn start(&mut self) -> Plan {
        self.frame = 0;
        Plan {
            temperature: self.temperature_at(0),
            ..Plan::initial()
        }
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        EvidenceTotals::of(previous)?;
        self.frame += 1;
        Ok(Plan {
            temperature: self.temperature_at(self.frame),
            ..Plan::with_rate(0.0)
        })
    }
    fn state(&self) -> Vec<f64> {
        vec![self.frame as f64]
    }
    fn set_state(&mut self, state: &[f64]) {
        if let [frame] = state {
            self.frame = *frame as usize;
        }
    }
}

/// MCL+E2E: a fixed share `rate` drawn around the per-frame pose estimate.
#[derive(Debug, Clone, Copy)]
pub struct EstimateProposal {
    /// The share, in `[0, 1]`.
    pub rate: f64,
}

impl Reinvigoration for EstimateProposal {
    fn name(&self) -> &'static str {
        "e2e"
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        EvidenceTotals::of(previous)?;
        Ok(Plan {
            source: CandidateSource::PoseEstimate,
            ..Plan::with_rate(self.rate.clamp(0.0, 1.0))
        })
    }
}

/// The counter-hypothetical rule (eq. 3.8): `α = 1 − ΣL / (ΣC + ΣL)`.
///
/// When the set has neither support nor doubt (`ΣL = ΣC = 0`, e.g. the object fully
/// hidden, every particle ambiguous) the rate is `no_evidence_rate`: nothing refutes the
/// belief, so the default keeps it (0).
///
/// With `belief_weighted` (not the dissertation's: an option) the sums are taken over the
/// belief instead of the set, each particle counted by its normalised weight:
/// `α = 1 − Σ wL / (Σ wC + Σ wL)`. Eq. 3.8 counts every particle alike, so a set that is
/// mostly fresh candidates is mostly doubted however well its best particles fit; the
/// weighted form asks how much the particles that carry the belief are doubted.
#[derive(Debug, Clone, Copy)]
pub struct CounterHypothetical {
    /// The rate used when `ΣL + ΣC = 0`.
    pub no_evidence_rate: f64,
    /// Sum over the belief (weights) instead of the set.
    pub belief_weighted: bool,
}

impl CounterHypothetical {
    /// The rate from support and doubt totals.
    fn rate(&self, likelihood: f64, doubt: f64) -> f64 {
        let denominator = doubt + likelihood;
        if denominator > 0.0 {
            (1.0 - likelihood / denominator).clamp(0.0, 1.0)
        } else {
            self.no_evidence_rate.clamp(0.0, 1.0)
        }
    }
}

impl Reinvigoration for CounterHypothetical {
    fn name(&self) -> &'static str {
        "chpf"
    }
    fn plan(&mut self, previous: &[Evidence]) -> Result<Plan, RuleError> {
        let t = EvidenceTotals::of(previous)?;
        Ok(Plan::with_rate(self.rate(t.likelihood, t.doubt))
            .diagnostic("sum_likelihood", t.likelihood)
            .diagnostic("sum_doubt", t.doubt))
    }

    fn plan_weighted(&mut self, previous: &[Evidence], weights: &[f64]) -> Result<Plan, RuleError> {
        if !self.belief_weighted {
            return self.plan(previous);
        }
        let t = EvidenceTotals::of(previous)?;
        if weights.len() != previous.len() {
            return Err(RuleError::WeightCount {
                expected: previous.len(),
                got: weights.len(),
            });
        }
        if let Some((particle, &value)) = weights
            .iter()
            .enumerate()
            .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
        {
            return Err(RuleError::InvalidWeight { particle, value });
        }
        let (likelihood, doubt) = previous
            .iter()
            .zip(weights)
            .fold((0.0, 0.0), |(l, c), (e, w)| {
                (l + w * e.likelihood, c + w * e.doubt)
            });
        Ok(Plan::with_rate(self.rate(likelihood, doubt))
            .diagnostic("sum_likelihood", t.likelihood)
            .diagnostic("sum_doubt", t.doubt)
            .diagnostic("belief_likelihood", likelihood)
            .diagnostic("belief_doubt", doubt))
    }
}

/// A rule and its parameters, as written in a tracker config (`name = "…"` picks it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "lowercase")]
pub enum RuleConfig {
    /// [`NoReinvigoration`].
    None,
    /// [`FixedRate`].
    Fixed(FixedParams),
    /// [`SensorResetting`].
    Srl(SrlParams),
    /// [`AugmentedMcl`].
    Augmcl(AugMclParams),
    /// [`Annealing`].
    Anneal(AnnealParams),
    /// [`EstimateProposal`].
    E2e(E2eParams),
    /// [`CounterHypothetical`].
    Chpf(ChpfParams),
}

impl Default for RuleConfig {
    fn default() -> Self {
        RuleConfig::Chpf(ChpfParams::default())
    }
}

/// Parameters of `fixed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixedParams {
    /// Share drawn from the detection box each frame.
    pub rate: f64,
}

impl Default for FixedParams {
    fn default() -> Self {
        Self { rate: 0.5 }
    }
}

/// Parameters of `srl`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SrlParams {
    /// Threshold of a "good" mean likelihood.
    pub beta: f64,
}

impl Default for SrlParams {
    fn default() -> Self {
        Self { beta: 0.6 }
    }
}

/// Parameters of `augmcl`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugMclParams {
    /// Decay of the long-term average (nav2 suggests 0.001).
    pub alpha_slow: f64,
    /// Decay of the short-term average (nav2 suggests 0.1).
    pub alpha_fast: f64,
    /// Restart the averages after an injection (as nav2 does).
    pub reset_on_injection: bool,
}

impl Default for AugMclParams {
    fn default() -> Self {
        Self {
            alpha_slow: 0.001,
            alpha_fast: 0.1,
            reset_on_injection: true,
        }
    }
}

/// Parameters of `anneal`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnnealParams {
    /// Temperature at the start of each cycle.
    pub max_temperature: f64,
    /// Frames per cycle.
    pub period_frames: usize,
}

impl Default for AnnealParams {
    fn default() -> Self {
        Self {
            max_temperature: 4.0,
            period_frames: 10,
        }
    }
}

/// Parameters of `e2e`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct E2eParams {
    /// Share drawn around the pose estimate each frame.
    pub rate: f64,
    /// Translation σ around the estimate, metres.
    pub translation_sigma_m: f64,
    /// Rotation σ around the estimate, radians.
    pub rotation_sigma_rad: f64,
}

impl Default for E2eParams {
    fn default() -> Self {
        Self {
            rate: 0.3,
            translation_sigma_m: 0.02,
            rotation_sigma_rad: 0.2,
        }
    }
}

/// Parameters of `chpf`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ChpfParams {
    /// Rate when the previous set has neither support nor doubt.
    pub no_evidence_rate: f64,
    /// Take eq. 3.8's sums over the belief, each particle counted by its normalised
    /// weight, instead of over the set (an option beyond the dissertation; see
    /// [`CounterHypothetical`]).
    pub belief_weighted: bool,
}

impl RuleConfig {
    /// Every rule with its default parameters, in a fixed order.
    pub fn all_defaults() -> Vec<RuleConfig> {
        vec![
            RuleConfig::None,
            RuleConfig::Fixed(FixedParams::default()),
            RuleConfig::Srl(SrlParams::default()),
            RuleConfig::Augmcl(AugMclParams::default()),
            RuleConfig::Anneal(AnnealParams::default()),
            RuleConfig::E2e(E2eParams::default()),
            RuleConfig::Chpf(ChpfParams::default()),
        ]
    }

    /// The default config of the rule called `name`.
    pub fn default_for(name: &str) -> Option<RuleConfig> {
        Self::all_defaults().into_iter().find(|r| r.name() == name)
    }

    /// The rule's name, as in configs.
    pub fn name(&self) -> &'static str {
        match self {
            RuleConfig::None => "none",
            RuleConfig::Fixed(_) => "fixed",
            RuleConfig::Srl(_) => "srl",
            RuleConfig::Augmcl(_) => "augmcl",
            RuleConfig::Anneal(_) => "anneal",
            RuleConfig::E2e(_) => "e2e",
            RuleConfig::Chpf(_) => "chpf",
        }
    }

    /// One line on what the rule does.
    pub fn summary(&self) -> &'static str {
        match self {
            RuleConfig::None => {
                "no reinvigoration: after the first frame every particle comes from the belief"
            }
            RuleConfig::Fixed(_) => {
                "a fixed share from the detection box every frame (PoseRBPF++ uses 0.5)"
            }
            RuleConfig::Srl(_) => {
                "Sensor Resetting Localisation, eq. 3.6: rate = 1 - mean(L) / beta, clamped to [0, 1]"
            }
            RuleConfig::Augmcl(_) => {
                "Augmented MCL: rate = max(0, 1 - w_fast / w_slow), running averages of mean(L)"
            }
            RuleConfig::Anneal(_) => {
                "annealing: no injection; weights L^(1/T), T falling from max_temperature to 1 each cycle"
            }
            RuleConfig::E2e(_) => "MCL+E2E: a fixed share drawn around the per-frame pose estimate",
            RuleConfig::Chpf(p) if p.belief_weighted => {
                "counter-hypothetical PF, eq. 3.8 over the belief (belief_weighted): rate = 1 - sum(wL) / (sum(wC) + sum(wL)), w the weights"
            }
            RuleConfig::Chpf(_) => {
                "counter-hypothetical PF, eq. 3.8: rate = 1 - sum(L) / (sum(C) + sum(L))"
            }
        }
    }

    /// The parameters as `(key, value)` pairs in TOML syntax, in declaration order.
    pub fn parameters(&self) -> Vec<(String, String)> {
        let value = toml::Value::try_from(self).unwrap_or(toml::Value::Table(Default::default()));
        let table = match value {
            toml::Value::Table(t) => t,
            _ => return Vec::new(),
        };
        let order: &[&str] = match self {
            RuleConfig::None => &[],
            RuleConfig::Fixed(_) => &["rate"],
            RuleConfig::Srl(_) => &["beta"],
            RuleConfig::Augmcl(_) => &["alpha_slow", "alpha_fast", "reset_on_injection"],
            RuleConfig::Anneal(_) => &["max_temperature", "period_frames"],
            RuleConfig::E2e(_) => &["rate", "translation_sigma_m", "rotation_sigma_rad"],
            RuleConfig::Chpf(_) => &["no_evidence_rate", "belief_weighted"],
        };
        order
            .iter()
            .filter_map(|k| table.get(*k).map(|v| ((*k).to_string(), v.to_string())))
            .collect()
    }

    /// Checks the parameters; on failure returns the key (`rule.…`) and what is wrong.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn unit(key: &str, v: f64) -> Result<(), (String, String)> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err((format!("rule.{key}"), format!("must be in [0, 1], got {v}")))
            }
        }
        fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    format!("rule.{key}"),
                    format!("must be a finite number > 0, got {v}"),
                ))
            }
        }
        match self {
            RuleConfig::None => Ok(()),
            RuleConfig::Fixed(p) => unit("rate", p.rate),
            RuleConfig::Srl(p) => positive("beta", p.beta),
            RuleConfig::Augmcl(p) => {
                unit("alpha_slow", p.alpha_slow)?;
                unit("alpha_fast", p.alpha_fast)
            }
            RuleConfig::Anneal(p) => {
                if !(p.max_temperature.is_finite() && p.max_temperature >= 1.0) {
                    return Err((
                        "rule.max_temperature".into(),
                        format!("must be a finite number ≥ 1, got {}", p.max_temperature),
                    ));
                }
                if p.period_frames == 0 {
                    return Err(("rule.period_frames".into(), "must be ≥ 1, got 0".into()));
                }
                Ok(())
            }
            RuleConfig::E2e(p) => {
                unit("rate", p.rate)?;
                positive("translation_sigma_m", p.translation_sigma_m)?;
                positive("rotation_sigma_rad", p.rotation_sigma_rad)
            }
            RuleConfig::Chpf(p) => unit("no_evidence_rate", p.no_evidence_rate),
        }
    }

    /// The rule this config describes.
    pub fn build(&self) -> Box<dyn Reinvigoration> {
        match *self {
            RuleConfig::None => Box::new(NoReinvigoration),
            RuleConfig::Fixed(p) => Box::new(FixedRate { rate: p.rate }),
            RuleConfig::Srl(p) => Box::new(SensorResetting { beta: p.beta }),
            RuleConfig::Augmcl(p) => Box::new(AugmentedMcl::new(
                p.alpha_slow,
                p.alpha_fast,
                p.reset_on_injection,
            )),
            RuleConfig::Anneal(p) => Box::new(Annealing::new(p.max_temperature, p.period_frames)),
            RuleConfig::E2e(p) => Box::new(EstimateProposal { rate: p.rate }),
            RuleConfig::Chpf(p) => Box::new(CounterHypothetical {
                no_evidence_rate: p.no_evidence_rate,
                belief_weighted: p.belief_weighted,
            }),
        }
    }

    /// The spread around the pose estimate, for rules that draw around it.
    pub fn estimate_spread(&self) -> Option<GaussianParams> {
        match self {
            RuleConfig::E2e(p) => Some(GaussianParams {
                translation_sigma_m: p.translation_sigma_m,
                rotation_sigma_rad: p.rotation_sigma_rad,
            }),
            _ => None,
        }
    }
}
