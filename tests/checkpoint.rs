//! Filter checkpoints: restoring one and stepping on gives the run's own reports bit for
//! bit, for every rule (AugMCL's averages and the annealing cycle are rule state); a rule
//! replaced by one of the same kind keeps that state, another kind starts fresh.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::sync::Arc;

use beliefscope::StepReport;
use beliefscope::filter::{AugMclParams, RuleConfig};

fn strip(r: Vec<StepReport>) -> Vec<StepReport> {
    r.iter().map(StepReport::without_timings).collect()
}

#[test]
fn restoring_a_checkpoint_reproduces_the_run_for_every_rule() {
    let scenario = common::scenario("flip", 14, 3);
    for rule in RuleConfig::all_defaults() {
        let name = rule.name();
        let mut filter = common::filter_for(&scenario, name, 120, 9);
        let mut reports = Vec::new();
        let mut checkpoint = None;
        for (k, frame) in scenario.frames.iter().enumerate() {
            reports.push(filter.step(frame).expect("step"));
            if k == 6 {
                checkpoint = Some(filter.checkpoint());
            }
        }
        let checkpoint = checkpoint.expect("taken");
        assert_eq!(checkpoint.len(), 120);
        // A fresh filter restored to frame 6 continues exactly as the original did.
        let mut restored = common::filter_for(&scenario, name, 120, 12345);
        restored
            .restore(&checkpoint)
            .expect("a checkpoint with its set");
        let again: Vec<StepReport> = scenario.frames[7..]
            .iter()
            .map(|f| restored.step(f).expect("step"))
            .collect();
        assert_eq!(
            strip(again),
            strip(reports[7..].to_vec()),
            "rule {name}: the restored filter diverged"
        );
    }
}

#[test]
fn rule_state_round_trips_and_survives_a_parameter_change() {
    let mut rule = RuleConfig::Augmcl(AugMclParams {
        reset_on_injection: false,
        ..AugMclParams::default()
    })
    .build();
    assert!(rule.state().is_empty(), "no averages before the first plan");
    let previous = vec![beliefscope::Evidence::new(0.5, 0.1, 0.0); 10];
    rule.plan(&previous).expect("plan");
    let state = rule.state();
    assert_eq!(state, vec![0.5, 0.5]);
    let mut other = RuleConfig::default_for("augmcl").expect("rule").build();
    other.set_state(&state);
    assert_eq!(other.state(), state);
    other.set_state(&[1.0]);
    assert!(
        other.state().is_empty(),
        "a state of the wrong length resets"
    );

    // In a filter: a new alpha_fast keeps the averages, a new kind drops them.
    let scenario = common::scenario("track", 6, 1);
    let mut filter = common::filter_for(&scenario, "augmcl", 60, 2);
    for f in &scenario.frames[..4] {
        filter.step(f).expect("step");
    }
    let before = filter.checkpoint();
    filter
        .set_rule(RuleConfig::Augmcl(AugMclParams {
            alpha_fast: 0.5,
            ..AugMclParams::default()
        }))
        .expect("valid");
    let kept = filter.checkpoint();
    assert_eq!(kept, before, "same kind: state kept");
    assert!(
        matches!(filter.config().rule, RuleConfig::Augmcl(p) if p.alpha_fast == 0.5),
        "the new parameters are in force"
    );
    filter
        .set_rule(RuleConfig::default_for("anneal").expect("rule"))
        .expect("valid");
    assert_ne!(filter.checkpoint(), before, "another kind starts fresh");
    let bad = filter.set_rule(RuleConfig::Augmcl(AugMclParams {
        alpha_slow: 2.0,
        ..AugMclParams::default()
    }));
    assert!(
        bad.expect_err("out of range")
            .to_string()
            .contains("alpha_slow")
    );
}

#[test]
fn a_checkpoint_beside_its_report_leaves_the_set_out_and_restores_with_it() {
    let scenario = common::scenario("flip", 14, 3);
    let mut filter = common::filter_for(&scenario, "chpf", 120, 9);
    let mut reports = Vec::new();
    let mut checkpoint = None;
    for (k, frame) in scenario.frames.iter().enumerate() {
        reports.push(filter.step(frame).expect("step"));
        if k == 6 {
            checkpoint = Some(filter.checkpoint_beside(&reports[6]));
        }
    }
    let checkpoint = checkpoint.expect("taken");
    assert!(!checkpoint.holds_the_set(), "the report holds the set");
    assert_eq!(checkpoint.len(), 120);
    let mut restored = common::filter_for(&scenario, "chpf", 120, 12345);
    // Without its report, or with another frame's, it cannot be restored.
    let err = restored.restore(&checkpoint).expect_err("needs the report");
    assert!(err.to_string().contains("frame 6"), "{err}");
    let err = restored
        .restore_beside(&checkpoint, &reports[5])
        .expect_err("another frame's report");
    assert!(err.to_string().contains("of frame 5"), "{err}");
    // Nor with a report of the same frame holding another set: one weight one ulp off,
    // or another tracker's.
    let mut nudged = reports[6].clone();
    Arc::make_mut(&mut nudged.weights)[3] = f64::from_bits(nudged.weights[3].to_bits() + 1);
    let err = restored
        .restore_beside(&checkpoint, &nudged)
        .expect_err("another set");
    assert!(err.to_string().contains("holds another set"), "{err}");
    let mut other = common::filter_for(&scenario, "srl", 120, 9);
    let other_report = scenario.frames[..7]
        .iter()
        .map(|f| other.step(f).expect("step"))
        .last()
        .expect("seven steps");
    assert!(restored.restore_beside(&checkpoint, &other_report).is_err());
    // With it, the filter goes on exactly as the original did.
    restored
        .restore_beside(&checkpoint, &reports[6])
        .expect("restores");
    let again: Vec<StepReport> = scenario.frames[7..]
        .iter()
        .map(|f| restored.step(f).expect("step"))
        .collect();
    assert_eq!(strip(again), strip(reports[7..].to_vec()));
    // Beside a report that does not hold the filter's set, the set is kept in it: another
    // frame's, or the last frame's with one bit changed in an evidence value or a weight.
    let full = filter.checkpoint_beside(&reports[0]);
    assert!(full.holds_the_set());
    assert_eq!(full, filter.checkpoint());
    let last = reports.last().expect("reports").clone();
    assert!(!filter.checkpoint_beside(&last).holds_the_set());
    let mut nudged = last.clone();
    Arc::make_mut(&mut nudged.evidence)[0].doubt =
        f64::from_bits(nudged.evidence[0].doubt.to_bits() ^ 1);
    assert!(filter.checkpoint_beside(&nudged).holds_the_set());
    let mut nudged = last;
    let w = nudged.weights.len() - 1;
    Arc::make_mut(&mut nudged.weights)[w] = f64::from_bits(nudged.weights[w].to_bits() ^ 1);
    assert!(filter.checkpoint_beside(&nudged).holds_the_set());
}
