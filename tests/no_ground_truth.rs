//! Nothing in a tracker reads the ground truth: on frames with it removed, every tracker
//! produces exactly the same reports.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::sync::Arc;

use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::{Frame, Sequence};
use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams};
use beliefscope::filter::RuleConfig;
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};

fn run(rule: &str, frames: &[Frame], model: Arc<dyn EvidenceModel>) -> Vec<StepReport> {
    let config = TrackerConfig {
        particles: 60,
        ..TrackerConfig::with_rule(RuleConfig::default_for(rule).unwrap())
    };
    let mut filter = ParticleFilter::new(rule, config, "banana", model, 11).unwrap();
    frames
        .iter()
        .map(|f| filter.step(f).unwrap().without_timings())
        .collect()
}

#[test]
fn trackers_do_not_read_the_ground_truth() {
    let sequence = SynthSequence::new(SynthScenario::named("banana-flip").unwrap()).unwrap();
    let frames: Vec<Frame> = (0..6).map(|i| sequence.frame(i).unwrap()).collect();
    let blind: Vec<Frame> = frames
        .iter()
        .cloned()
        .map(|mut f| {
            f.ground_truth.clear();
            f
        })
        .collect();
    let model: Arc<dyn EvidenceModel> = Arc::new(DepthEvidence::new(
        sequence.mesh("banana").unwrap(),
        DepthEvidenceParams::default(),
    ));
    for rule in RuleConfig::all_defaults() {
        let name = rule.name();
        assert_eq!(
            run(name, &frames, model.clone()),
            run(name, &blind, model.clone()),
            "{name}"
        );
    }
}
