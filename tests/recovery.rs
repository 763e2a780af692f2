//! The symmetric-banana case of ch. 1: a filter started around the pose flipped by 180°
//! recovers with CH-PF and stays flipped without reinvigoration; with the truth well
//! represented, CH-PF's rate stays low.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::eval::first_sustained;
use beliefscope::filter::Origin;

const FRAMES: usize = 90;
const SEEDS: [u64; 5] = [0, 1, 2, 3, 4];

fn frames_to_recover(rule: &str, seed: u64) -> usize {
    let scenario = common::scenario("flip", FRAMES, seed);
    let mut filter = common::filter_for(&scenario, rule, 200, seed);
    let reports = common::run(&mut filter, &scenario);
    let ok: Vec<bool> = common::errors(&reports, &scenario)
        .iter()
        .map(|e| e.within(0.02, 0.3))
        .collect();
    // A filter that never recovers counts as one frame past the end.
    first_sustained(&ok, 5).unwrap_or(FRAMES + 1)
}

#[test]
fn chpf_recovers_from_the_flip_in_fewer_frames_than_no_reinvigoration() {
    let mut chpf_total = 0;
    let mut none_total = 0;
    for seed in SEEDS {
        let chpf = frames_to_recover("chpf", seed);
        let none = frames_to_recover("none", seed);
        assert!(
            chpf <= FRAMES,
            "seed {seed}: CH-PF did not recover in {FRAMES} frames"
        );
        assert!(
            chpf < none,
            "seed {seed}: CH-PF took {chpf} frames, none {none}"
        );
        chpf_total += chpf;
        none_total += none;
    }
    assert!(chpf_total < none_total);
}

#[test]
fn the_flip_starts_with_a_high_chpf_rate_that_falls_after_recovery() {
    let scenario = common::scenario("flip", FRAMES, 1);
    let mut filter = common::filter_for(&scenario, "chpf", 200, 1);
    let reports = common::run(&mut filter, &scenario);
    let early: f64 = reports[2..12].iter().map(|r| r.plan.rate).sum::<f64>() / 10.0;
    let late: f64 = reports[FRAMES - 10..]
        .iter()
        .map(|r| r.plan.rate)
        .sum::<f64>()
        / 10.0;
    assert!(early > 0.4, "rate while flipped {early}");
    assert!(late < 0.2, "rate after recovery {late}");
}

#[test]
fn chpf_rate_stays_low_when_the_truth_is_well_represented() {
    for seed in SEEDS {
        let mut scenario = common::scenario("track", 40, seed);
        // Start around the truth itself.
        scenario.initial_guess = scenario.frames[0].ground_truth("banana").copied();
        let mut filter = common::filter_for(&scenario, "chpf", 200, seed);
        let reports = common::run(&mut filter, &scenario);
        let errors = common::errors(&reports, &scenario);
        assert!(
            errors.iter().all(|e| e.within(0.02, 0.3)),
            "seed {seed}: lost track"
        );
        for r in &reports[1..] {
            assert!(
                r.plan.rate < 0.25,
                "seed {seed} frame {}: rate {}",
                r.frame,
                r.plan.rate
            );
        }
        let mean: f64 = reports[1..].iter().map(|r| r.plan.rate).sum::<f64>() / 39.0;
        assert!(mean < 0.15, "seed {seed}: mean rate {mean}");
        // And most of the set is kept from the belief.
        let kept = reports[20]
            .origins
            .iter()
            .filter(|o| matches!(o, Origin::Belief { .. }))
            .count();
        assert!(kept > 150, "seed {seed}: only {kept} particles kept");
    }
}

#[test]
fn belief_weighted_chpf_reads_the_previous_sets_weights() {
    use beliefscope::filter::{ChpfParams, RuleConfig};
    let scenario = common::scenario("flip", 30, 2);
    let params = ChpfParams {
        belief_weighted: true,
        ..ChpfParams::default()
    };
    let mut filter = common::filter_with(&scenario, RuleConfig::Chpf(params), 200, 2);
    let reports = common::run(&mut filter, &scenario);
    let mut apart = 0;
    for pair in reports.windows(2) {
        let (before, now) = (&pair[0], &pair[1]);
        let (mut wl, mut wc, mut l, mut c) = (0.0, 0.0, 0.0, 0.0);
        for (e, w) in before.evidence.iter().zip(before.weights.iter()) {
            wl += w * e.likelihood;
            wc += w * e.doubt;
            l += e.likelihood;
            c += e.doubt;
        }
        // Eq. 3.8 over the weights, or the rule's rate for a set with neither support
        // nor doubt.
        let expected = if wl + wc > 0.0 {
            (1.0 - wl / (wl + wc)).clamp(0.0, 1.0)
        } else {
            params.no_evidence_rate
        };
        assert!(
            (now.plan.rate - expected).abs() < 1e-9,
            "frame {}: rate {} vs {expected}",
            now.frame,
            now.plan.rate
        );
        if (expected - c / (l + c)).abs() > 0.05 {
            apart += 1;
        }
    }
    // The weights matter: on most frames the rate is not the set's (eq. 3.8).
    assert!(apart > reports.len() / 2, "{apart} of {}", reports.len());
}
