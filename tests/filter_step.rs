//! The filter step: rule → draw → move → score → weigh → estimate, and its report.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::sync::Arc;

use beliefscope::dataset::Frame;
use beliefscope::evidence::{EvidenceError, EvidenceModel};
use beliefscope::filter::{
    BoxCandidate, BoxCandidateParams, CandidateDistribution, ConstantVelocity, DepthSource,
    FilterError, FilterRng, MotionModel, Origin, Particle, RuleConfig,
};
use beliefscope::geometry::Pose;
use beliefscope::{Evidence, ParticleFilter, StepReport, TrackerConfig};
use glam::{Quat, Vec3};
use rand::SeedableRng;

/// An evidence model that gives every hypothesis the same triple.
struct Constant(Evidence);

impl EvidenceModel for Constant {
    fn name(&self) -> &str {
        "constant"
    }
    fn score(&self, _: &Frame, h: &[Pose], out: &mut [Evidence]) -> Result<(), EvidenceError> {
        assert_eq!(h.len(), out.len());
        out.fill(self.0);
        Ok(())
    }
}

fn filter_with_model(rule: &str, model: Arc<dyn EvidenceModel>, n: usize) -> ParticleFilter {
    let config = TrackerConfig {
        particles: n,
        ..TrackerConfig::with_rule(RuleConfig::default_for(rule).expect("known rule"))
    };
    ParticleFilter::new(rule, config, "banana", model, 1).expect("valid config")
}

#[test]
fn first_frame_draws_every_particle_from_the_candidate_distribution() {
    let scenario = common::scenario("track", 3, 0);
    let mut filter = common::filter_for(&scenario, "none", 64, 0);
    let report = filter.step(&scenario.frames[0]).expect("step");
    assert_eq!(report.plan.rate, 1.0);
    assert_eq!((report.from_candidates, report.from_belief), (64, 0));
    assert!(report.origins.iter().all(|o| *o == Origin::Candidate));
    let next = filter.step(&scenario.frames[1]).expect("step");
    assert_eq!((next.from_candidates, next.from_belief), (0, 64));
    assert!(
        next.origins
            .iter()
            .all(|o| matches!(o, Origin::Belief { ancestor } if (*ancestor as usize) < 64))
    );
}

#[test]
fn the_rate_at_t_comes_from_the_scores_at_t_minus_1() {
    let scenario = common::scenario("flip", 12, 2);
    let mut filter = common::filter_for(&scenario, "chpf", 150, 2);
    let reports = common::run(&mut filter, &scenario);
    for pair in reports.windows(2) {
        let (prev, cur) = (&pair[0], &pair[1]);
        let sum_l: f64 = prev.evidence.iter().map(|e| e.likelihood).sum();
        let sum_c: f64 = prev.evidence.iter().map(|e| e.doubt).sum();
        let expected = 1.0 - sum_l / (sum_c + sum_l);
        assert!(
            (cur.plan.rate - expected).abs() < 1e-12,
            "frame {}",
            cur.frame
        );
        assert_eq!(cur.from_candidates, (expected * 150.0).round() as usize);
        assert_eq!(cur.from_candidates + cur.from_belief, 150);
        assert_eq!(cur.particles.len(), 150);
        let candidates = cur
            .origins
            .iter()
            .filter(|o| **o == Origin::Candidate)
            .count();
        assert_eq!(candidates, cur.from_candidates);
    }
}

#[test]
fn weights_are_normalised_likelihoods_and_the_estimate_their_mean() {
    let scenario = common::scenario("track", 5, 4);
    let mut filter = common::filter_for(&scenario, "fixed", 100, 4);
    let reports = common::run(&mut filter, &scenario);
    for r in &reports {
        let total: f64 = r.weights.iter().sum();
        assert!((total - 1.0).abs() < 1e-9);
        let sum_l: f64 = r.evidence.iter().map(|e| e.likelihood).sum();
        for (w, e) in r.weights.iter().zip(r.evidence.iter()) {
            assert!((w - e.likelihood / sum_l).abs() < 1e-9);
        }
        let ess = 1.0 / r.weights.iter().map(|w| w * w).sum::<f64>();
        assert!((r.ess - ess).abs() < 1e-9 && r.ess >= 1.0 && r.ess <= 100.0 + 1e-9);
        let max = r.weights.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(r.weights[r.best_index], max);
        let mean_t: Vec3 = r
            .particles
            .iter()
            .zip(r.weights.iter())
            .map(|(p, &w)| p.camera_from_object.translation * w as f32)
            .sum();
        assert!((r.estimate.translation - mean_t).length() < 1e-5);
    }
}

#[test]
fn annealing_tempers_the_weights() {
    let scenario = common::scenario("track", 2, 5);
    let mut filter = common::filter_for(&scenario, "anneal", 80, 5);
    let r = filter.step(&scenario.frames[0]).expect("step");
    assert_eq!(r.plan.temperature, 4.0);
    let tempered: Vec<f64> = r.evidence.iter().map(|e| e.likelihood.powf(0.25)).collect();
    let total: f64 = tempered.iter().sum();
    for (w, t) in r.weights.iter().zip(&tempered) {
        assert!((w - t / total).abs() < 1e-9);
    }
}

#[test]
fn zero_likelihood_everywhere_gives_uniform_weights_and_full_reinvigoration() {
    let scenario = common::scenario("track", 3, 0);
    let model: Arc<dyn EvidenceModel> = Arc::new(Constant(Evidence::new(0.0, 1.0, 0.0)));
    let mut filter = filter_with_model("chpf", model, 20);
    for frame in &scenario.frames {
        let r = filter.step(frame).expect("zero likelihoods are valid");
        assert_eq!(r.log_mean_weight, None);
        assert!(r.weights.iter().all(|&w| w == 0.05));
        assert_eq!(r.plan.rate, 1.0);
        assert!(r.estimate.is_finite());
    }
}

#[test]
fn nan_evidence_is_an_error_naming_the_particle_and_keeps_the_previous_set() {
    struct NanAt(usize);
    impl EvidenceModel for NanAt {
        fn name(&self) -> &str {
            "nan-at"
        }
        fn score(&self, f: &Frame, _: &[Pose], out: &mut [Evidence]) -> Result<(), EvidenceError> {
            out.fill(Evidence::new(0.5, 0.1, 0.0));
            if f.index == 1 {
                out[self.0].doubt = f64::NAN;
            }
            Ok(())
        }
    }
    let scenario = common::scenario("track", 3, 0);
    let mut filter = filter_with_model("chpf", Arc::new(NanAt(7)), 10);
    let first = filter.step(&scenario.frames[0]).expect("frame 0 is clean");
    match filter.step(&scenario.frames[1]) {
        Err(
            e @ FilterError::InvalidEvidence {
                frame: 1,
                particle: 7,
                field: "doubt",
                ..
            },
        ) => {
            let msg = e.to_string();
            assert!(
                msg.contains("particle 7") && msg.contains("doubt") && msg.contains("nan-at"),
                "{msg}"
            );
        }
        other => panic!("expected an invalid-evidence error, got {other:?}"),
    }
    assert_eq!(filter.particles(), first.particles.as_slice());
    // Its evidence and weights too: a checkpoint beside the first report leaves the set out
    // only when the filter's set (particles, evidence and weights) is that report's, bit
    // for bit.
    assert!(!filter.checkpoint_beside(&first).holds_the_set());
    // The run goes on from the set it had.
    assert!(filter.step(&scenario.frames[2]).is_ok());
}

#[test]
fn time_going_backwards_is_an_error() {
    let scenario = common::scenario("track", 3, 0);
    let mut filter = common::filter_for(&scenario, "chpf", 10, 0);
    filter.step(&scenario.frames[1]).expect("step");
    let mut earlier = scenario.frames[0].clone();
    earlier.index = 2;
    assert!(matches!(
        filter.step(&earlier),
        Err(FilterError::Time { frame: 2, .. })
    ));
    let mut nan = scenario.frames[2].clone();
    nan.time_s = f64::NAN;
    assert!(matches!(filter.step(&nan), Err(FilterError::Time { .. })));
}

#[test]
fn e2e_draws_its_share_around_the_pose_estimate() {
    let scenario = common::scenario("track", 3, 6);
    let mut filter = common::filter_for(&scenario, "e2e", 100, 6);
    filter.step(&scenario.frames[0]).expect("step");
    let r = filter.step(&scenario.frames[1]).expect("step");
    assert_eq!(r.from_candidates, 30);
    let estimate = scenario.frames[1]
        .pose_estimate("banana")
        .expect("estimate");
    for (p, o) in r.particles.iter().zip(r.origins.iter()) {
        if *o == Origin::Estimate {
            assert!(p.camera_from_object.translation_distance_to(estimate) < 0.12);
            assert!(p.camera_from_object.rotation_angle_to(estimate) < 1.2);
        }
    }
    assert_eq!(
        r.origins.iter().filter(|o| **o == Origin::Estimate).count(),
        30
    );
}

#[test]
fn box_candidates_project_into_the_box_at_the_measured_or_uniform_depth() {
    let scenario = common::scenario("track", 1, 0);
    let frame = &scenario.frames[0];
    let bbox = frame.detection("banana").expect("box").bbox;
    let median = frame
        .depth
        .as_ref()
        .and_then(|d| d.median_in_box(&bbox))
        .expect("depth");
    let mut rng = FilterRng::seed_from_u64(0);
    for source in [DepthSource::Measured, DepthSource::Uniform] {
        let candidate = BoxCandidate {
            object: "banana".into(),
            params: BoxCandidateParams {
                depth_source: source,
                box_scale: 1.0,
                ..BoxCandidateParams::default()
            },
        };
        let mut out = Vec::new();
        candidate.sample(frame, 2000, &mut rng, &mut out);
        assert_eq!(out.len(), 2000);
        let mut depth_sum = 0.0;
        for p in &out {
            let t = p.camera_from_object.translation;
            let px = frame.camera.project(t).expect("in front");
            assert!(px.x >= bbox.x1 - 1e-3 && px.x <= bbox.x2 + 1e-3);
            assert!(px.y >= bbox.y1 - 1e-3 && px.y <= bbox.y2 + 1e-3);
            depth_sum += f64::from(t.z);
            if source == DepthSource::Uniform {
                assert!((0.5..=1.5).contains(&t.z));
            }
        }
        let mean = depth_sum / 2000.0;
        // Expected mean and five standard errors of the mean of 2000 draws.
        let (expected, bound) = match source {
            DepthSource::Measured => (f64::from(median) + 0.02, 5.0 * 0.03 / 2000f64.sqrt()),
            DepthSource::Uniform => (1.0, 5.0 / 12f64.sqrt() / 2000f64.sqrt()),
        };
        assert!(
            (mean - expected).abs() < bound,
            "{source:?}: mean depth {mean} vs {expected} ± {bound}"
        );
    }
}

#[test]
fn constant_velocity_moves_particles_by_their_velocity() {
    let model = ConstantVelocity {
        translation_sigma_m: 0.0,
        rotation_sigma_rad: 0.0,
        linear_velocity_sigma_m_s: 0.0,
        angular_velocity_sigma_rad_s: 0.0,
        damping: 0.0,
    };
    let mut particles = vec![Particle {
        camera_from_object: Pose::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 1.0)),
        linear_velocity_m_s: Vec3::new(0.3, 0.0, 0.0),
        angular_velocity_rad_s: Vec3::new(0.0, 0.0, 1.0),
    }];
    let mut rng = FilterRng::seed_from_u64(0);
    model.propagate(&mut particles, 0.5, &mut rng);
    let p = particles[0].camera_from_object;
    assert!((p.translation - Vec3::new(0.15, 0.0, 1.0)).length() < 1e-6);
    assert!((p.rotation_angle_to(&Pose::IDENTITY) - 0.5).abs() < 1e-5);
}

#[test]
fn a_missed_detection_falls_back_to_the_whole_image() {
    let scenario = common::scenario("track", 1, 0);
    let mut frame = scenario.frames[0].clone();
    frame.detections.clear();
    frame.depth = None;
    let candidate = BoxCandidate {
        object: "banana".into(),
        params: BoxCandidateParams {
            box_scale: 1.0,
            ..BoxCandidateParams::default()
        },
    };
    let mut out = Vec::new();
    candidate.sample(&frame, 500, &mut FilterRng::seed_from_u64(1), &mut out);
    let xs: Vec<f32> = out
        .iter()
        .map(|p| {
            frame
                .camera
                .project(p.camera_from_object.translation)
                .expect("front")
                .x
        })
        .collect();
    let (min, max) = xs
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(min < 20.0 && max > 140.0, "x range {min}..{max}");
}

#[test]
fn the_timings_parts_add_up_to_the_step() {
    let scenario = common::scenario("track", 4, 0);
    let mut filter = common::filter_for(&scenario, "chpf", 64, 0);
    for frame in &scenario.frames {
        let t = filter.step(frame).expect("step").timings;
        let parts = t.rule_us + t.draw_us + t.motion_us + t.score_us + t.weigh_us;
        assert!(
            (t.total_us - parts).abs() <= 1e-9 * t.total_us.max(1.0),
            "{t:?}"
        );
        // The candidate draws are a part of the draws, and the bookkeeping is what the
        // evidence model and the candidates leave of the step.
        assert!(
            t.candidates_us >= 0.0 && t.candidates_us <= t.draw_us,
            "{t:?}"
        );
        let bookkeeping = t.rule_us + (t.draw_us - t.candidates_us) + t.motion_us + t.weigh_us;
        assert!((t.bookkeeping_us() - bookkeeping).abs() <= 1e-6, "{t:?}");
    }
}

#[test]
fn a_report_shares_the_filters_set_and_reused_buffers_give_the_same_run() {
    let scenario = common::scenario("track", 8, 0);
    let set = |r: &StepReport| {
        (
            r.particles.to_vec(),
            r.origins.to_vec(),
            r.evidence.to_vec(),
            r.weights.to_vec(),
        )
    };
    // One run keeps every report, so the filter writes new buffers each step; the other
    // drops each report at once, so the filter writes the last step's buffers again.
    let mut keeping = common::filter_for(&scenario, "chpf", 100, 1);
    let kept: Vec<StepReport> = scenario
        .frames
        .iter()
        .map(|f| keeping.step(f).expect("step"))
        .collect();
    let mut dropping = common::filter_for(&scenario, "chpf", 100, 1);
    for (frame, kept) in scenario.frames.iter().zip(&kept) {
        let report = dropping.step(frame).expect("step");
        // Shared, not copied.
        assert!(std::ptr::eq(
            report.particles.as_ptr(),
            dropping.particles().as_ptr()
        ));
        assert_eq!(set(&report), set(kept), "frame {}", frame.index);
        assert_eq!(report.without_timings(), kept.without_timings());
    }
}
