//! The particle filter and its parts.
//!
//! One step ([`ParticleFilter::step`]) reads like the algorithm (fig. 3.2):
//!
//! 1. **rule**: the [`Reinvigoration`] rule turns the previous set's evidence into a
//!    [`Plan`] (rate α, candidate source, temperature); the first frame draws everything
//!    from the candidate distribution;
//! 2. **draw**: `round(αN)` particles from the candidate distribution, the rest resampled
//!    from the previous weights by the [`ResamplingScheme`];
//! 3. **move**: the [`MotionModel`] moves the resampled ones;
//! 4. **score**: the [`EvidenceModel`](crate::evidence::EvidenceModel) returns `(L, C, A)`
//!    per particle;
//! 5. **weigh**: weights `L^(1/T)`, normalised without overflow; ESS;
//! 6. **estimate**: the weighted mean on SE(3) and the best particle, into a [`StepReport`].
//!
//! The filter owns its RNG, seeded from the run's seed, and draws from it on one thread
//! only, so a run is a pure function of (sequence, config, seed) at any thread count.

mod candidate;
mod motion;
mod particle;
mod rbpf;
mod report;
mod resample;
mod rules;
mod tracker;
mod weights;

pub use candidate::{
    BoxCandidate, BoxCandidateParams, CandidateDistribution, DepthSource, EstimateCandidate,
    GaussianCandidate, GaussianParams, RotationSource,
};
pub use motion::{ConstantVelocity, MotionConfig, MotionModel, RandomWalk};
pub use particle::{Origin, Particle};
pub use rbpf::{CodebookCandidate, RbpfCheckpoint, RbpfError, RbpfParams, RbpfTracker};
pub use report::{StepReport, StepTimings};
pub use resample::{ResamplingScheme, multinomial, residual, stratified, systematic};
pub use rules::{
    AnnealParams, Annealing, AugMclParams, AugmentedMcl, CandidateSource, ChpfParams,
    CounterHypothetical, E2eParams, EstimateProposal, EvidenceTotals, FixedParams, FixedRate,
    NoReinvigoration, Plan, Reinvigoration, RuleConfig, RuleError, SensorResetting, SrlParams,
};
pub use tracker::{FilterCheckpoint, FilterError, ParticleFilter};
pub use weights::{effective_sample_size, normalize_likelihoods, normalize_log_weights};

/// The filter's random number generator: small, fast, and the same stream on every
/// platform for a given seed.
pub type FilterRng = rand_xoshiro::Xoshiro256PlusPlus;
