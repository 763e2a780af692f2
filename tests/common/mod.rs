//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::eval::PoseError;
use beliefscope::filter::{GaussianCandidate, GaussianParams, RuleConfig};
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};

/// A filter with `rule`'s defaults and `particles` particles on `scenario`, started around
/// the scenario's initial guess when it has one.
pub fn filter_for(
    scenario: &AnalyticScenario,
    rule: &str,
    particles: usize,
    seed: u64,
) -> ParticleFilter {
    let config = TrackerConfig {
        particles,
        ..TrackerConfig::with_rule(RuleConfig::default_for(rule).expect("known rule"))
    };
    let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
    let filter = ParticleFilter::new(rule, config, &scenario.params.object, model, seed)
        .expect("valid config");
    match scenario.initial_guess {
        Some(mean) => filter.with_initial(Box::new(GaussianCandidate {
            mean,
            params: GaussianParams {
                translation_sigma_m: 0.01,
                rotation_sigma_rad: 0.1,
            },
        })),
        None => filter,
    }
}

/// Runs the filter over every frame.
pub fn run(filter: &mut ParticleFilter, scenario: &AnalyticScenario) -> Vec<StepReport> {
    scenario
        .frames
        .iter()
        .map(|f| filter.step(f).expect("step succeeds"))
        .collect()
}

/// The estimate's error at each frame.
pub fn errors(reports: &[StepReport], scenario: &AnalyticScenario) -> Vec<PoseError> {
    reports
        .iter()
        .zip(&scenario.frames)
        .map(|(r, f)| {
            let truth = f
                .ground_truth(&scenario.params.object)
                .expect("analytic truth");
            PoseError::between(&r.estimate, truth)
        })
        .collect()
}

/// A named analytic scenario with `frames` frames.
pub fn scenario(name: &str, frames: usize, seed: u64) -> AnalyticScenario {
    let mut params = AnalyticScenarioParams::named(name).expect("known scenario");
    params.frames = frames;
    AnalyticScenario::generate(params, seed)
}
