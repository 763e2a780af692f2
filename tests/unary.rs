//! The learned three-head unary of §5.3 (`beliefscope::learn::unary`): training lowers
//! its loss deterministically, the shipped weights' heads do what chapter 5 asks on
//! held-out frames (and reproduce their card), and bad weights are refused.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::sync::Arc;

use beliefscope::bp::{BpParams, BpRule, BpTracker, PairwiseModel};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
use beliefscope::learn::train::Progress;
use beliefscope::learn::unary::{self, UnaryCard, UnaryValidation};
use beliefscope::learn::{Architecture, LearnedUnary, ModelKind, UnarySpec, Weights};
use beliefscope::robot::{LinkPoint, humanoid};
use beliefscope::session::Mode;
use common::scratch;
use glam::Vec3;

/// A unary small enough to train in a test.
fn tiny() -> UnarySpec {
    UnarySpec {
        steps: 80,
        frames_per_step: 1,
        groups_per_frame: 8,
        hypotheses: 8,
        learning_rate: 3e-3,
        architecture: Architecture {
            side_px: 8,
            encoder_channels: vec![8, 16],
            hidden: [32, 16],
            ..Architecture::unary(0)
        },
        validation_frames: 2,
        validate_every: 10,
        checkpoint_every: 1000,
        ..UnarySpec::default()
    }
}

fn train_at_one_thread(spec: &UnarySpec, out: &std::path::Path) -> UnaryCard {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| unary::train(spec, out, "test", &mut |_: Progress<'_>| true).unwrap())
}

/// Eighty steps lower the held-out loss, and the same spec at one thread gives the same
/// weights bit for bit; an interrupted run resumes to the same weights.
#[test]
fn a_short_training_run_lowers_the_loss_deterministically() {
    let dir = scratch("unary-train");
    let spec = tiny();
    let a = dir.join("a.bsw");
    let card = train_at_one_thread(&spec, &a);
    let first = card.log.first().unwrap().validation_loss;
    let last = card.log.last().unwrap().validation_loss;
    eprintln!(
        "validation loss {first:.4} → {last:.4}; {:?}",
        card.validation
    );
    assert!(last < 0.9 * first, "loss {first} → {last}");
    assert_eq!(card.spec.architecture.links, 29, "links set from the robot");
    assert_eq!(card.training_frames, 8 * 5 * 60);
    let b = dir.join("b.bsw");
    // Stopped at the second validation, then resumed by the same call.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut logged = 0;
    let stopped = pool.install(|| {
        unary::train(&spec, &b, "test", &mut |p| {
            if let Progress::Logged(_) = p {
                logged += 1;
            }
            logged < 2
        })
    });
    assert!(stopped.is_err(), "the run was asked to stop");
    train_at_one_thread(&spec, &b);
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "the same spec at one thread, resumed or not, gives the same weights"
    );
    let w = Weights::load(&a, ModelKind::DnbpUnary, Mode::Rgbd).unwrap();
    assert_eq!(
        w.robot.as_deref(),
        Some(humanoid().unwrap().fingerprint().as_str())
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// The shipped unary of the link centres on held-out frames (`builtin:lumber-test`, the
/// whiteboard setups training never saw): its card's validation figures come back within
/// 0.01 on the card's own validation set; and, computed here from its scores on every
/// 15th frame, `C` is high 20–50 cm off (0.90 on average), low within 1.5 cm of a centre
/// the camera sees (0.12; 0.57 where the centre is hidden, 0.32 over both), and `L` at a
/// link's centre beats `L` at another link's centre in 88 % of 30,472 pairs.
#[test]
fn the_shipped_unary_doubts_the_far_and_ranks_the_label_first() {
    let robot = humanoid().unwrap();
    let unary = LearnedUnary::shipped(LinkPoint::Centre).unwrap();
    unary.check_robot(&robot).unwrap();
    let card: UnaryCard =
        serde_json::from_str(&std::fs::read_to_string("assets/dnbp-unary-centre.json").unwrap())
            .unwrap();
    let spec = &card.spec;
    let same = UnaryValidation::new(
        &robot,
        spec,
        spec.validation_frames,
        spec.seed.wrapping_add(1_000_003),
    )
    .unwrap()
    .figures(&unary, spec)
    .unwrap();
    for (name, got, want) in [
        ("C far", same.doubt_far, card.validation.doubt_far),
        ("C near", same.doubt_near, card.validation.doubt_near),
        ("AUROC", same.doubt_auroc, card.validation.doubt_auroc),
        ("rank", same.label_rank, card.validation.label_rank),
    ] {
        assert!(
            (got - want).abs() <= 0.01,
            "{name}: {got} here, {want} in the card"
        );
    }
    // Computed here from the unary's scores alone, on every 15th frame of the ten
    // held-out sequences: for each link in view, eight hypotheses within 1.5 cm of its
    // centre and eight 20–50 cm off in fixed directions, and its `L` at every other
    // in-view link's centre more than 10 cm away.
    let directions: Vec<Vec3> = (0..8)
        .map(|i| {
            let a = i as f32 * std::f32::consts::TAU / 8.0;
            Vec3::new(a.cos(), a.sin(), if i % 2 == 0 { 0.5 } else { -0.5 }).normalize_or_zero()
        })
        .collect();
    let (mut near_seen, mut near_hidden, mut far) = (Vec::new(), Vec::new(), Vec::new());
    let (mut wins, mut pairs) = (0usize, 0usize);
    for name in LumberScenario::split("lumber-test").unwrap() {
        let seq = LumberSynthSequence::new(LumberScenario::named(&name).unwrap(), robot.clone());
        for k in (7..seq.len()).step_by(15) {
            let frame = seq.frame(k).unwrap();
            let depth = frame.depth.as_ref().unwrap().depth_m().to_vec();
            let camera = frame.camera;
            let truth = robot.link_centres(&seq.labels(k).unwrap().0);
            let pixel = |x: Vec3| {
                camera
                    .project(x)
                    .filter(|c| {
                        x.z > 0.2
                            && c.x >= 0.0
                            && c.y >= 0.0
                            && c.x < camera.width as f32
                            && c.y < camera.height as f32
                    })
                    .map(|c| c.y as usize * camera.width as usize + c.x as usize)
            };
            let in_view: Vec<usize> = (0..truth.len())
                .filter(|&s| pixel(truth[s]).is_some())
                .collect();
            for &s in &in_view {
                let x = truth[s];
                let d = depth[pixel(x).unwrap()];
                // Nothing more than 15 cm in front of the centre at its pixel.
                let seen = !(d.is_finite() && d > 0.0 && d < x.z - 0.15);
                let near: Vec<Vec3> = directions.iter().map(|&u| x + u * 0.015).collect();
                let away: Vec<Vec3> = directions
                    .iter()
                    .enumerate()
                    .map(|(i, &u)| x + u * (0.2 + 0.3 * i as f32 / 7.0))
                    .filter(|&y| pixel(y).is_some())
                    .collect();
                let others: Vec<Vec3> = in_view
                    .iter()
                    .filter(|&&r| r != s && truth[r].distance(x) > 0.1)
                    .map(|&r| truth[r])
                    .collect();
                let label = unary.score(&camera, &depth, s, &[x]).unwrap()[0];
                for e in unary.score(&camera, &depth, s, &near).unwrap() {
                    if seen {
                        &mut near_seen
                    } else {
                        &mut near_hidden
                    }
                    .push(e.doubt);
                }
                far.extend(
                    unary
                        .score(&camera, &depth, s, &away)
                        .unwrap()
                        .iter()
                        .map(|e| e.doubt),
                );
                for e in unary.score(&camera, &depth, s, &others).unwrap() {
                    pairs += 1;
                    wins += usize::from(label.likelihood > e.likelihood);
                }
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let near_all: Vec<f64> = near_seen.iter().chain(&near_hidden).copied().collect();
    let rank = wins as f64 / pairs as f64;
    eprintln!(
        "held out: mean C {:.3} 20–50 cm off ({}), {:.3} within 1.5 cm ({}): {:.3} seen ({}), {:.3} hidden; L at the label first in {rank:.3} of {pairs} pairs",
        mean(&far),
        far.len(),
        mean(&near_all),
        near_all.len(),
        mean(&near_seen),
        near_seen.len(),
        mean(&near_hidden)
    );
    assert!(
        far.len() > 500 && near_seen.len() > 500,
        "too few hypotheses"
    );
    assert!(mean(&far) >= 0.8, "mean C 20–50 cm off: {}", mean(&far));
    assert!(
        mean(&near_seen) <= 0.3,
        "mean C within 1.5 cm of a centre the camera sees: {}",
        mean(&near_seen)
    );
    assert!(
        mean(&near_all) < mean(&far) - 0.4,
        "mean C within 1.5 cm, seen or hidden: {}",
        mean(&near_all)
    );
    assert!(
        rank >= 0.8 && pairs > 5000,
        "L at the label first in {rank} of {pairs} pairs"
    );
}

/// A run opened with `unary = "learned"` scores every node's particles with the learned
/// unary: each reported triple is, bit for bit, what the shipped unary gives those
/// particles on that frame, computed here.
#[test]
fn a_run_with_the_learned_unary_reports_its_scores() {
    use beliefscope::run::{Reports, RunSpec, TrackerOptions, TrackerSpec, UnaryChoice};
    let robot = humanoid().unwrap();
    let name = "lumber/unoccluded/torso-arms";
    let seq = LumberSynthSequence::new(LumberScenario::named(name).unwrap(), robot.clone());
    let labels: Vec<Vec<Vec3>> = (0..seq.len())
        .map(|k| robot.link_centres(&seq.labels(k).unwrap().0))
        .collect();
    let model = PairwiseModel::learn(&robot, &[labels], LinkPoint::Centre);
    let spec = RunSpec {
        sequence: format!("builtin:{name}"),
        trackers: TrackerSpec::from_names("dnbp,wager", &TrackerOptions::particles(15)).unwrap(),
        frames: Some(3),
        unary: UnaryChoice::Learned(None),
        ..RunSpec::default()
    };
    let mut run = spec.open_articulated(Some(model.clone())).unwrap();
    let mut reports = Reports::new(2);
    run.run_all(&mut [&mut reports]).unwrap();
    let unary = LearnedUnary::shipped(LinkPoint::Centre).unwrap();
    let mut compared = 0;
    for tracker in reports.reports() {
        assert_eq!(tracker.len(), 3);
        for report in tracker {
            let frame = seq.frame(report.frame).unwrap();
            let depth = frame.depth.as_ref().unwrap().depth_m();
            for (s, node) in report.nodes.iter().enumerate() {
                let xs: Vec<Vec3> = node.particles.iter().map(|p| Vec3::from(*p)).collect();
                let want = unary.score(&frame.camera, depth, s, &xs).unwrap();
                for (got, want) in node.evidence.iter().zip(&want) {
                    assert_eq!(
                        [got.likelihood, got.doubt, got.ambiguity].map(f64::to_bits),
                        [want.likelihood, want.doubt, want.ambiguity].map(f64::to_bits),
                        "frame {}, {}",
                        report.frame,
                        node.link
                    );
                    compared += 1;
                }
            }
        }
    }
    assert_eq!(compared, 2 * 3 * 29 * 15);
    // The centres' unary is refused for joint locations, naming the file.
    let joint = RunSpec {
        point: LinkPoint::Joint,
        unary: UnaryChoice::Learned(Some("assets/dnbp-unary-centre.bsw".into())),
        ..spec
    };
    let e = joint.open_articulated(None).unwrap_err().to_string();
    assert!(
        e.contains("dnbp-unary-centre.bsw") && e.contains("centres") && e.contains("joint"),
        "{e}"
    );
}

/// The shipped files read and written back are the same bytes (the header this build
/// writes is the one they hold).
#[test]
fn the_shipped_unaries_round_trip_byte_for_byte() {
    let dir = scratch("unary-round-trip");
    for point in ["centre", "joint"] {
        let path = format!("assets/dnbp-unary-{point}.bsw");
        let bytes = std::fs::read(&path).unwrap();
        let w = Weights::from_bytes(&bytes, std::path::Path::new(&path)).unwrap();
        assert_eq!(w.point.map(LinkPoint::name), Some(point));
        let again = dir.join("again.bsw");
        w.save(&again).unwrap();
        assert!(
            std::fs::read(&again).unwrap() == bytes,
            "{path} differs once rewritten"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Weights of another kind, or of another robot, are refused naming the file or the
/// robot; a network whose output is not a number stops the step with the tracker's error.
#[test]
fn bad_unary_weights_are_clear_errors() {
    let dir = scratch("unary-bad");
    let doubt = std::path::Path::new("assets/chpf-doubt-rgbd.bsw");
    let e = LearnedUnary::load(doubt).unwrap_err().to_string();
    assert!(
        e.contains("chpf-doubt-rgbd.bsw") && e.contains("dnbp-unary"),
        "{e}"
    );
    // The humanoid's unary on the arm.
    let arm =
        beliefscope::robot::Robot::from_urdf_file(std::path::Path::new("tests/robots/arm7.urdf"))
            .unwrap();
    let shipped = LearnedUnary::shipped(LinkPoint::Centre).unwrap();
    let e = shipped.check_robot(&arm).unwrap_err();
    assert!(e.contains("29 links") && e.contains("arm7"), "{e}");
    // A file cut short.
    let bytes = std::fs::read("assets/dnbp-unary-centre.bsw").unwrap();
    let cut = dir.join("cut.bsw");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let e = LearnedUnary::load(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.bsw") && e.contains("truncated"), "{e}");
    // NaN weights: the tracker's step fails with a frame error, not a panic.
    let mut weights = shipped.weights().clone();
    for t in &mut weights.tensors {
        if t.name.ends_with(".bias") {
            t.values.iter_mut().for_each(|v| *v = f32::NAN);
        }
    }
    let nan = Arc::new(LearnedUnary::new(weights).unwrap());
    let robot = humanoid().unwrap();
    let seq = LumberSynthSequence::new(
        LumberScenario::named("lumber/unoccluded/torso-arms").unwrap(),
        robot.clone(),
    );
    // Potentials from the labels of the sequence itself (no shape cues: the learned unary
    // does not read them).
    let labels: Vec<Vec<glam::Vec3>> = (0..seq.len())
        .map(|k| robot.link_centres(&seq.labels(k).unwrap().0))
        .collect();
    let model = PairwiseModel::learn(&robot, &[labels], LinkPoint::Centre);
    let mut t = BpTracker::new(
        "wager",
        &robot,
        model,
        BpRule::Wager,
        BpParams {
            particles: 10,
            ..BpParams::default()
        },
        0,
    )
    .unwrap()
    .with_learned_unary(&robot, nan)
    .unwrap();
    let e = t.step(&seq.frame(0).unwrap()).unwrap_err().to_string();
    assert!(e.contains("frame 0") && e.contains("not a number"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}
