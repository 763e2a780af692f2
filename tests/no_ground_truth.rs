//! Nothing in a tracker reads the ground truth: on frames with it removed, and on frames
//! where it is wrong, every tracker produces exactly the same reports as on the frames
//! as they came. The truth here is the objects' (or links') poses and the label images;
//! the trackers are every particle-filter rule, the PoseRBPF baselines, and the
//! articulated DNBP and WAGER-DNBP.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::sync::Arc;

use beliefscope::bp::{BpParams, BpReport, BpRule, BpTracker, PairwiseModel};
use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::{Frame, Sequence};
use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams};
use beliefscope::filter::{RbpfParams, RbpfTracker, RuleConfig};
use beliefscope::robot::{LinkPoint, humanoid};
use beliefscope::{EvidenceModel, ParticleFilter, Pose, StepReport, TrackerConfig};
use glam::{Quat, Vec3};

/// The frames without their truth: no poses, no labels.
fn blind(frames: &[Frame]) -> Vec<Frame> {
    frames
        .iter()
        .cloned()
        .map(|mut f| {
            f.ground_truth.clear();
            f.labels = None;
            f
        })
        .collect()
}

/// The frames with a wrong truth: every pose turned and moved, every label changed (a
/// tracker that used either, rather than only noticing it, would change its reports).
fn misled(frames: &[Frame]) -> Vec<Frame> {
    let wrong = Pose::new(
        Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize_or_zero(), 1.3),
        Vec3::new(0.2, -0.15, 0.3),
    );
    frames
        .iter()
        .cloned()
        .map(|mut f| {
            for truth in &mut f.ground_truth {
                truth.camera_from_object = wrong.compose(&truth.camera_from_object);
            }
            if let Some(labels) = f.labels.as_mut() {
                let n = labels.labels.len();
                // Shifted by a third of the image and relabelled.
                labels.labels.rotate_left(n / 3);
                labels.labels.iter_mut().for_each(|l| *l = (*l + 1) % 4);
            }
            f
        })
        .collect()
}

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

fn banana_frames(n: usize) -> (SynthSequence, Vec<Frame>) {
    let sequence = SynthSequence::new(SynthScenario::named("banana-flip").unwrap()).unwrap();
    let frames: Vec<Frame> = (0..n).map(|i| sequence.frame(i).unwrap()).collect();
    (sequence, frames)
}

#[test]
fn trackers_do_not_read_the_ground_truth() {
    let (sequence, frames) = banana_frames(6);
    let model: Arc<dyn EvidenceModel> = Arc::new(DepthEvidence::new(
        sequence.mesh("banana").unwrap(),
        DepthEvidenceParams::default(),
    ));
    let (blind, misled) = (blind(&frames), misled(&frames));
    for rule in RuleConfig::all_defaults() {
        let name = rule.name();
        let reports = run(name, &frames, model.clone());
        assert_eq!(reports, run(name, &blind, model.clone()), "{name}: removed");
        assert_eq!(reports, run(name, &misled, model.clone()), "{name}: wrong");
    }
}

#[test]
fn the_pose_rbpf_baselines_do_not_read_the_ground_truth() {
    let (sequence, frames) = banana_frames(5);
    let mesh = sequence.mesh("banana").unwrap();
    let (blind, misled) = (blind(&frames), misled(&frames));
    for (name, reinvigorate) in [("rbpf", 0.0), ("rbpf++", 0.5)] {
        let mut tracker = RbpfTracker::new(
            name,
            "banana",
            mesh,
            RbpfParams {
                particles: 20,
                reinvigorate,
                ..RbpfParams::default()
            },
            3,
        );
        let mut run = |frames: &[Frame]| -> Vec<StepReport> {
            tracker.reset();
            frames
                .iter()
                .map(|f| tracker.step(f).unwrap().without_timings())
                .collect()
        };
        let reports = run(&frames);
        assert_eq!(reports.len(), frames.len());
        assert_eq!(reports, run(&blind), "{name}: removed");
        assert_eq!(reports, run(&misled), "{name}: wrong");
    }
}

/// A pairwise model with shape cues, learnt (from the truth, as training does) on a
/// training-split sequence, not the one tracked.
fn small_model(robot: &beliefscope::robot::Robot) -> PairwiseModel {
    let train = LumberScenario::split("lumber-train").unwrap();
    let mut scenario = LumberScenario::named(&train[0]).unwrap();
    scenario.frames = 24;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    let centres: Vec<Vec<Vec3>> = (0..seq.len())
        .map(|k| robot.link_centres(&seq.labels(k).unwrap().0))
        .collect();
    let mut model = PairwiseModel::learn(robot, &[centres], LinkPoint::Centre);
    model.shapes = PairwiseModel::learn_shapes(
        robot,
        LinkPoint::Centre,
        (0..seq.len())
            .step_by(PairwiseModel::SHAPE_STRIDE)
            .map(|k| seq.frame(k).unwrap()),
    );
    assert!(model.shapes_fit(), "the shape cues are used");
    model
}

#[test]
fn the_articulated_trackers_do_not_read_the_ground_truth() {
    let robot = humanoid().unwrap();
    let model = small_model(&robot);
    let mut scenario = LumberScenario::named("lumber/pole/lateral-walk").unwrap();
    scenario.frames = 4;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    let frames: Vec<Frame> = (0..seq.len()).map(|k| seq.frame(k).unwrap()).collect();
    assert!(
        frames
            .iter()
            .all(|f| f.ground_truth.len() == robot.links.len() && f.labels.is_some()),
        "the frames come with every link's truth"
    );
    let (blind, misled) = (blind(&frames), misled(&frames));
    for rule in [BpRule::named("dnbp").unwrap(), BpRule::Wager] {
        let name = rule.name();
        let params = BpParams {
            particles: 16,
            ..BpParams::default()
        };
        let mut tracker = BpTracker::new(name, &robot, model.clone(), rule, params, 5).unwrap();
        let mut run = |frames: &[Frame]| -> Vec<BpReport> {
            tracker.reset();
            frames.iter().map(|f| tracker.step(f).unwrap()).collect()
        };
        let reports = run(&frames);
        assert_eq!(reports.len(), frames.len());
        assert_eq!(reports, run(&blind), "{name}: removed");
        assert_eq!(reports, run(&misled), "{name}: wrong");
    }
}
