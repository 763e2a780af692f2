//! A run is a function of (sequence, config, seed): same inputs give bit-identical reports,
//! on one thread or two.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::StepReport;

fn run_on_threads(rule: &str, seed: u64, threads: usize) -> Vec<StepReport> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let scenario = common::scenario("flip", 25, seed);
        let mut filter = common::filter_for(&scenario, rule, 300, seed);
        common::run(&mut filter, &scenario)
            .iter()
            .map(StepReport::without_timings)
            .collect()
    })
}

#[test]
fn same_seed_gives_identical_reports_on_one_and_two_threads() {
    for rule in ["chpf", "augmcl", "e2e", "anneal"] {
        let a = run_on_threads(rule, 7, 1);
        let b = run_on_threads(rule, 7, 2);
        let c = run_on_threads(rule, 7, 2);
        assert_eq!(a, b, "{rule}: 1 vs 2 threads differ");
        assert_eq!(b, c, "{rule}: two runs on 2 threads differ");
        // Bit for bit, not merely equal as floats.
        for (ra, rb) in a.iter().zip(&b) {
            for (wa, wb) in ra.weights.iter().zip(&rb.weights) {
                assert_eq!(wa.to_bits(), wb.to_bits());
            }
        }
    }
}

#[test]
fn a_different_seed_gives_a_different_run() {
    let a = run_on_threads("chpf", 7, 1);
    let b = run_on_threads("chpf", 8, 1);
    assert_ne!(a[0].particles, b[0].particles);
}

#[test]
fn reset_replays_the_same_run() {
    let scenario = common::scenario("track", 10, 3);
    let mut filter = common::filter_for(&scenario, "chpf", 100, 3);
    let first: Vec<StepReport> = common::run(&mut filter, &scenario)
        .iter()
        .map(StepReport::without_timings)
        .collect();
    filter.reset();
    let second: Vec<StepReport> = common::run(&mut filter, &scenario)
        .iter()
        .map(StepReport::without_timings)
        .collect();
    assert_eq!(first, second);
}
