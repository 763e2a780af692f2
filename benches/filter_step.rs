//! The bookkeeping of one filter step (rule, resampling, motion, weights, estimate: all
//! but scoring) for N = 1000, the resampling schemes alone, and the analytic scoring for
//! reference. `cargo bench --bench filter_step`; figures are in the README.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::filter::{
    FilterRng, GaussianCandidate, GaussianParams, ResamplingScheme, RuleConfig,
};
use beliefscope::{Evidence, EvidenceModel, ParticleFilter, TrackerConfig};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::SeedableRng;

const N: usize = 1000;

fn scenario() -> AnalyticScenario {
    AnalyticScenario::generate(
        AnalyticScenarioParams {
            frames: 21,
            ..AnalyticScenarioParams::default()
        },
        0,
    )
}

/// A filter that has tracked `scenario` for every frame but the last, started around the
/// truth, and the evidence of a real scoring of its set: the steady state of a tracker
/// that has converged.
fn warmed_filter(rule: &str, scenario: &AnalyticScenario) -> (ParticleFilter, Vec<Evidence>) {
    let config = TrackerConfig {
        particles: N,
        ..TrackerConfig::with_rule(RuleConfig::default_for(rule).expect("known rule"))
    };
    let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
    let truth = *scenario.frames[0].ground_truth("banana").expect("truth");
    let mut filter = ParticleFilter::new(rule, config, "banana", model, 0)
        .expect("valid config")
        .with_initial(Box::new(GaussianCandidate {
            mean: truth,
            params: GaussianParams {
                translation_sigma_m: 0.01,
                rotation_sigma_rad: 0.1,
            },
        }));
    let mut last = None;
    for frame in &scenario.frames[..scenario.frames.len() - 1] {
        last = Some(filter.step(frame).expect("step"));
    }
    let evidence = last.expect("a step").evidence.to_vec();
    (filter, evidence)
}

fn bookkeeping(c: &mut Criterion) {
    let scenario = scenario();
    let mut group = c.benchmark_group("bookkeeping_n1000");
    for rule in ["chpf", "none", "fixed", "augmcl", "e2e"] {
        let (mut filter, evidence) = warmed_filter(rule, &scenario);
        let mut frame = scenario.frames[20].clone();
        group.bench_function(BenchmarkId::from_parameter(rule), |b| {
            b.iter(|| {
                frame.index += 1;
                frame.time_s += 1.0 / 30.0;
                filter.predict(&frame).expect("predict");
                black_box(filter.update(&frame, &evidence).expect("update"))
            })
        });
    }
    group.finish();
}

fn resampling(c: &mut Criterion) {
    let mut rng = FilterRng::seed_from_u64(1);
    let raw: Vec<f64> = (0..N).map(|i| ((i * 7919) % 1000) as f64 + 1.0).collect();
    let total: f64 = raw.iter().sum();
    let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
    let mut out = Vec::with_capacity(N);
    let mut group = c.benchmark_group("resample_n1000");
    for scheme in ResamplingScheme::ALL {
        group.bench_function(BenchmarkId::from_parameter(scheme.name()), |b| {
            b.iter(|| {
                scheme.resample(black_box(&weights), N, &mut rng, &mut out);
                black_box(out.len())
            })
        });
    }
    group.finish();
}

fn analytic_scoring(c: &mut Criterion) {
    let scenario = scenario();
    let (filter, _) = warmed_filter("chpf", &scenario);
    let poses: Vec<_> = filter
        .particles()
        .iter()
        .map(|p| p.camera_from_object)
        .collect();
    let mut out = vec![Evidence::default(); poses.len()];
    c.bench_function("analytic_score_n1000", |b| {
        b.iter(|| {
            scenario
                .evidence
                .score(&scenario.frames[20], black_box(&poses), &mut out)
                .expect("score");
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = bookkeeping, resampling, analytic_scoring
}
criterion_main!(benches);
