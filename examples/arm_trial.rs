//! The displaced-arm trial of the README: on unoccluded LUMBER-like sequences, the left
//! arm's particles (four links) are all moved 60 cm up at frame 10, and the frames until
//! the arm's mean error is below 15 cm are counted for DNBP and WAGER-DNBP (the whole
//! window of 20 frames when it never is).
//!
//! `cargo run --release --example arm_trial -- [MOTIONS] [SEEDS]`, e.g.
//! `-- torso-arms,lateral-walk,forward-backward,turning 6`. Prints, per motion, tracker and
//! seed, `arm error before / frames to come back / whole-body mean error`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // an experiment: a failure is the answer

use beliefscope::bp::{BpParams, BpRule, BpTracker, PairwiseModel};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
use beliefscope::robot::humanoid;
use glam::Vec3;

const DISPLACE_AT: usize = 10;
const FRAMES: usize = 30;
const BACK_BELOW_M: f32 = 0.15;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let motions: Vec<String> = args.get(1).map_or(vec!["torso-arms".into()], |s| {
        s.split(',').map(String::from).collect()
    });
    let seeds: u64 = args
        .get(2)
        .map_or(4, |s| s.parse().expect("SEEDS is a number"));
    let robot = humanoid().unwrap();
    let (model, _) = PairwiseModel::cached(
        std::path::Path::new("potentials/lumber-train.json"),
        &robot,
        beliefscope::robot::LinkPoint::Centre,
    )
    .unwrap();
    let arm: Vec<usize> = beliefscope::robot::LEFT_ARM_LINKS
        .iter()
        .map(|l| robot.link_index(l).unwrap())
        .collect();
    for motion in &motions {
        let scenario = LumberScenario::named(&format!("lumber/unoccluded/{motion}"))
            .expect("a motion of the generator");
        let seq = LumberSynthSequence::new(scenario, robot.clone());
        let frames: Vec<_> = (0..FRAMES).map(|k| seq.frame(k).unwrap()).collect();
        let truth: Vec<Vec<Vec3>> = (0..FRAMES)
            .map(|k| robot.link_centres(&seq.labels(k).unwrap().0))
            .collect();
        let mean_error = |r: &beliefscope::bp::BpReport, k: usize, nodes: &[usize]| {
            nodes
                .iter()
                .map(|&s| (Vec3::from(r.nodes[s].estimate) - truth[k][s]).length())
                .sum::<f32>()
                / nodes.len() as f32
        };
        let all: Vec<usize> = (0..robot.links.len()).collect();
        for rule in [BpRule::Dnbp { lambda: 0.9 }, BpRule::Wager] {
            let mut line = format!("{motion:>16} {:>5}:", rule.name());
            let mut frames_back = 0;
            for seed in 0..seeds {
                let mut t = BpTracker::new(
                    rule.name(),
                    &robot,
                    model.clone(),
                    rule,
                    BpParams::default(),
                    seed,
                )
                .unwrap();
                let (mut arm_errors, mut whole) = (Vec::new(), 0.0);
                for (k, f) in frames.iter().enumerate() {
                    if k == DISPLACE_AT {
                        t.displace(&arm, Vec3::new(0.0, -0.6, 0.0));
                    }
                    let r = t.step(f).unwrap();
                    arm_errors.push(mean_error(&r, k, &arm));
                    whole += mean_error(&r, k, &all) / FRAMES as f32;
                }
                let before = arm_errors[DISPLACE_AT - 5..DISPLACE_AT].iter().sum::<f32>() / 5.0;
                let back = (DISPLACE_AT..FRAMES)
                    .find(|&k| arm_errors[k] < BACK_BELOW_M)
                    .map(|k| k - DISPLACE_AT);
                frames_back += back.unwrap_or(FRAMES - DISPLACE_AT);
                let back = back.map_or("-".into(), |b| b.to_string());
                line += &format!(" {before:.2}/{back}/{whole:.2}");
            }
            println!("{line}  frames to come back in all: {frames_back}");
        }
    }
}
