//! Every reinvigoration rule's rate equals its formula on hand-made evidence, including
//! the degenerate sets.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::Evidence;
use beliefscope::filter::{
    Annealing, AugmentedMcl, CandidateSource, CounterHypothetical, EstimateProposal, FixedRate,
    NoReinvigoration, Plan, Reinvigoration, RuleConfig, RuleError, SensorResetting,
};

fn set(triples: &[(f64, f64, f64)]) -> Vec<Evidence> {
    triples
        .iter()
        .map(|&(l, c, a)| Evidence::new(l, c, a))
        .collect()
}

fn sample() -> Vec<Evidence> {
    set(&[
        (0.9, 0.1, 0.0),
        (0.2, 0.7, 0.1),
        (0.0, 0.5, 0.5),
        (0.4, 0.4, 0.2),
    ])
}

fn every_rule() -> Vec<Box<dyn Reinvigoration>> {
    RuleConfig::all_defaults()
        .iter()
        .map(RuleConfig::build)
        .collect()
}

#[test]
fn chpf_rate_is_equation_3_8() {
    let e = sample();
    let sum_l = 0.9 + 0.2 + 0.0 + 0.4;
    let sum_c = 0.1 + 0.7 + 0.5 + 0.4;
    let plan = CounterHypothetical {
        no_evidence_rate: 0.0,
        belief_weighted: false,
    }
    .plan(&e)
    .expect("valid");
    let expected = 1.0 - sum_l / (sum_c + sum_l);
    assert!(
        (plan.rate - expected).abs() < 1e-12,
        "{} vs {expected}",
        plan.rate
    );
    assert_eq!(plan.source, CandidateSource::DetectionBox);
    assert_eq!(
        plan.diagnostics,
        vec![("sum_likelihood", sum_l), ("sum_doubt", sum_c)]
    );
}

#[test]
fn chpf_edge_cases() {
    let mut rule = CounterHypothetical {
        no_evidence_rate: 0.0,
        belief_weighted: false,
    };
    // All likelihoods zero: nothing supports the set, reinvigorate everything.
    assert_eq!(
        rule.plan(&set(&[(0.0, 0.3, 0.0), (0.0, 0.9, 0.1)]))
            .expect("valid")
            .rate,
        1.0
    );
    // All doubt zero: nothing refutes the set.
    assert_eq!(
        rule.plan(&set(&[(0.3, 0.0, 0.0), (0.7, 0.0, 0.5)]))
            .expect("valid")
            .rate,
        0.0
    );
    // Neither: the documented fallback.
    let none = set(&[(0.0, 0.0, 1.0), (0.0, 0.0, 1.0)]);
    assert_eq!(rule.plan(&none).expect("valid").rate, 0.0);
    let mut eager = CounterHypothetical {
        no_evidence_rate: 0.25,
        belief_weighted: false,
    };
    assert_eq!(eager.plan(&none).expect("valid").rate, 0.25);
    // N = 1.
    let one = rule.plan(&set(&[(0.25, 0.75, 0.0)])).expect("valid");
    assert!((one.rate - 0.75).abs() < 1e-12);
    assert_eq!(one.counts(1), (1, 0));
}

#[test]
fn srl_rate_is_equation_3_6() {
    let e = sample();
    let mean_l = (0.9 + 0.2 + 0.0 + 0.4) / 4.0;
    let plan = SensorResetting { beta: 0.8 }.plan(&e).expect("valid");
    assert!((plan.rate - (1.0 - mean_l / 0.8)).abs() < 1e-12);
    // Clamped at 0 when the set is better than the threshold, 1 with no likelihood.
    assert_eq!(
        SensorResetting { beta: 0.1 }.plan(&e).expect("valid").rate,
        0.0
    );
    let zero = set(&[(0.0, 0.2, 0.0); 3]);
    assert_eq!(
        SensorResetting { beta: 0.5 }
            .plan(&zero)
            .expect("valid")
            .rate,
        1.0
    );
    let one = SensorResetting { beta: 0.5 }
        .plan(&set(&[(0.2, 0.0, 0.0)]))
        .expect("valid");
    assert!((one.rate - 0.6).abs() < 1e-12);
}

#[test]
fn augmented_mcl_follows_its_running_averages() {
    let (slow, fast) = (0.05, 0.5);
    let mut rule = AugmentedMcl::new(slow, fast, false);
    rule.start();
    let means = [0.8, 0.8, 0.2, 0.1, 0.9];
    let (mut w_slow, mut w_fast) = (f64::NAN, f64::NAN);
    for (t, &m) in means.iter().enumerate() {
        let plan = rule
            .plan(&set(&[(m, 0.0, 0.0), (m, 0.5, 0.0)]))
            .expect("valid");
        if t == 0 {
            (w_slow, w_fast) = (m, m);
        } else {
            w_slow += slow * (m - w_slow);
            w_fast += fast * (m - w_fast);
        }
        let expected = (1.0 - w_fast / w_slow).max(0.0);
        assert!(
            (plan.rate - expected).abs() < 1e-12,
            "frame {t}: {} vs {expected}",
            plan.rate
        );
        assert_eq!(plan.diagnostics[1], ("w_slow", w_slow));
        assert_eq!(plan.diagnostics[2], ("w_fast", w_fast));
    }
    // Falling likelihood gives a positive rate.
    assert!(rule.plan(&set(&[(0.0, 1.0, 0.0)])).expect("valid").rate > 0.0);
}

#[test]
fn augmented_mcl_edge_cases() {
    // All likelihoods zero from the start: no reference, no injection, no panic.
    let mut rule = AugmentedMcl::new(0.001, 0.1, true);
    rule.start();
    for _ in 0..3 {
        assert_eq!(
            rule.plan(&set(&[(0.0, 1.0, 0.0); 4])).expect("valid").rate,
            0.0
        );
    }
    // With nav2's reset, the averages restart after an injection: the next rate is 0.
    let mut rule = AugmentedMcl::new(0.001, 0.9, true);
    rule.start();
    rule.plan(&set(&[(1.0, 0.0, 0.0); 4])).expect("valid");
    let dropped = rule.plan(&set(&[(0.1, 0.0, 0.0); 4])).expect("valid");
    assert!(dropped.counts(4).0 > 0, "rate {}", dropped.rate);
    assert_eq!(
        rule.plan(&set(&[(0.1, 0.0, 0.0); 4])).expect("valid").rate,
        0.0
    );
    // start() forgets the history.
    let mut rule = AugmentedMcl::new(0.001, 0.9, false);
    rule.plan(&set(&[(1.0, 0.0, 0.0)])).expect("valid");
    rule.start();
    assert_eq!(
        rule.plan(&set(&[(0.1, 0.0, 0.0)])).expect("valid").rate,
        0.0
    );
}

#[test]
fn fixed_none_and_e2e_rates() {
    let e = sample();
    assert_eq!(NoReinvigoration.plan(&e).expect("valid").rate, 0.0);
    assert_eq!(FixedRate { rate: 0.5 }.plan(&e).expect("valid").rate, 0.5);
    let e2e = EstimateProposal { rate: 0.3 }.plan(&e).expect("valid");
    assert_eq!(e2e.rate, 0.3);
    assert_eq!(e2e.source, CandidateSource::PoseEstimate);
    assert_eq!(
        FixedRate { rate: 0.5 }
            .plan(&e[..1])
            .expect("valid")
            .counts(1)
            .0,
        1
    );
}

#[test]
fn annealing_cycles_its_temperature_and_never_injects() {
    let mut rule = Annealing::new(8.0, 4);
    let first = rule.start();
    assert_eq!(first.temperature, 8.0);
    let e = sample();
    let temps: Vec<f64> = (0..8)
        .map(|_| rule.plan(&e).expect("valid").temperature)
        .collect();
    let expected = [4.0, 2.0, 1.0, 8.0, 4.0, 2.0, 1.0, 8.0];
    for (t, e) in temps.iter().zip(expected) {
        assert!((t - e).abs() < 1e-9, "{temps:?}");
    }
    assert_eq!(rule.plan(&e).expect("valid").rate, 0.0);
}

#[test]
fn non_finite_or_negative_scores_are_errors_for_every_rule() {
    let bad_sets = [
        (
            set(&[(0.5, 0.1, 0.0), (f64::NAN, 0.1, 0.0)]),
            1,
            "likelihood",
        ),
        (set(&[(0.5, f64::INFINITY, 0.0)]), 0, "doubt"),
        (set(&[(0.5, 0.1, -0.1)]), 0, "ambiguity"),
        (set(&[(f64::NEG_INFINITY, 0.0, 0.0)]), 0, "likelihood"),
    ];
    for mut rule in every_rule() {
        rule.start();
        for (bad, particle, field) in &bad_sets {
            match rule.plan(bad) {
                Err(RuleError::InvalidEvidence {
                    particle: p,
                    field: f,
                    ..
                }) => {
                    assert_eq!((p, f), (*particle, *field), "rule {}", rule.name());
                }
                other => panic!("rule {} accepted {bad:?}: {other:?}", rule.name()),
            }
        }
        assert_eq!(
            rule.plan(&[]),
            Err(RuleError::EmptySet),
            "rule {}",
            rule.name()
        );
    }
}

#[test]
fn every_rule_handles_all_zero_likelihoods_and_a_single_particle() {
    for mut rule in every_rule() {
        rule.start();
        for e in [
            set(&[(0.0, 0.0, 0.0); 5]),
            set(&[(0.0, 1.0, 0.0)]),
            set(&[(1.0, 0.0, 0.0)]),
        ] {
            let plan = rule.plan(&e).expect("valid scores");
            assert!(
                (0.0..=1.0).contains(&plan.rate),
                "rule {}: {}",
                rule.name(),
                plan.rate
            );
            let (c, b) = plan.counts(e.len());
            assert_eq!(c + b, e.len());
        }
    }
}

#[test]
fn counts_are_integers_summing_to_n() {
    for n in [1usize, 2, 3, 7, 50, 1000] {
        for i in 0..=20 {
            let rate = i as f64 / 20.0;
            let plan = Plan {
                rate,
                ..Plan::initial()
            };
            let (c, b) = plan.counts(n);
            assert_eq!(c + b, n);
            assert!(
                (c as f64 - rate * n as f64).abs() <= 0.5 + 1e-9,
                "n {n} rate {rate}: {c}"
            );
        }
    }
    let nan = Plan {
        rate: f64::NAN,
        ..Plan::initial()
    };
    assert_eq!(nan.counts(4), (4, 0));
}

#[test]
fn rule_names_round_trip_through_configs() {
    for rule in RuleConfig::all_defaults() {
        assert_eq!(rule.build().name(), rule.name());
        assert_eq!(RuleConfig::default_for(rule.name()), Some(rule.clone()));
        assert!(rule.validate().is_ok(), "{} defaults invalid", rule.name());
    }
}

#[test]
fn belief_weighted_chpf_sums_over_the_weights() {
    let e = sample();
    let w = [0.6, 0.1, 0.05, 0.25];
    let wl = 0.6 * 0.9 + 0.1 * 0.2 + 0.05 * 0.0 + 0.25 * 0.4;
    let wc = 0.6 * 0.1 + 0.1 * 0.7 + 0.05 * 0.5 + 0.25 * 0.4;
    let mut weighted = CounterHypothetical {
        no_evidence_rate: 0.0,
        belief_weighted: true,
    };
    let plan = weighted.plan_weighted(&e, &w).expect("valid");
    let expected = 1.0 - wl / (wc + wl);
    assert!(
        (plan.rate - expected).abs() < 1e-12,
        "{} vs {expected}",
        plan.rate
    );
    let (sum_l, sum_c) = (0.9 + 0.2 + 0.0 + 0.4, 0.1 + 0.7 + 0.5 + 0.4);
    assert_eq!(
        plan.diagnostics,
        vec![
            ("sum_likelihood", sum_l),
            ("sum_doubt", sum_c),
            ("belief_likelihood", wl),
            ("belief_doubt", wc),
        ]
    );
    // The same set counted alike (eq. 3.8) is more doubted: its heaviest particle fits
    // best and is least doubted.
    let set_rate = 1.0 - sum_l / (sum_c + sum_l);
    assert!(set_rate > expected + 0.2, "{set_rate} vs {expected}");
    // Uniform weights give eq. 3.8 itself.
    let uniform = weighted.plan_weighted(&e, &[0.25; 4]).expect("valid");
    assert!((uniform.rate - set_rate).abs() < 1e-12);
    // Neither support nor doubt where the weight is: the documented fallback.
    let hidden = set(&[(0.0, 0.0, 1.0), (0.5, 0.5, 0.0)]);
    let mut eager = CounterHypothetical {
        no_evidence_rate: 0.25,
        belief_weighted: true,
    };
    assert_eq!(
        eager
            .plan_weighted(&hidden, &[1.0, 0.0])
            .expect("valid")
            .rate,
        0.25
    );
    // Weights that do not fit the set are an error, and bad evidence stays one.
    assert!(matches!(
        weighted.plan_weighted(&e, &[0.5, 0.5]),
        Err(RuleError::WeightCount {
            expected: 4,
            got: 2
        })
    ));
    for (bad, at) in [
        ([0.25, 0.25, f64::NAN, 0.5], 2),
        ([0.5, 0.5, 0.5, -0.5], 3),
        ([0.5, f64::INFINITY, 0.0, 0.0], 1),
    ] {
        let err = weighted.plan_weighted(&e, &bad).expect_err("bad weights");
        assert!(
            matches!(err, RuleError::InvalidWeight { particle, .. } if particle == at),
            "{err}"
        );
    }
    let mut nan = sample();
    nan[1].doubt = f64::NAN;
    assert!(matches!(
        weighted.plan_weighted(&nan, &w),
        Err(RuleError::InvalidEvidence { particle: 1, .. })
    ));
}

#[test]
fn every_other_rule_ignores_the_weights() {
    let e = sample();
    let w = [0.7, 0.1, 0.1, 0.1];
    for (mut a, mut b) in every_rule().into_iter().zip(every_rule()) {
        let name = a.name();
        let (with, without) = (a.plan_weighted(&e, &w).unwrap(), b.plan(&e).unwrap());
        assert_eq!(with, without, "{name}");
    }
}
