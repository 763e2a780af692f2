//! Articulated tracking: LUMBER-layout round trips of generated sequences, WAGER's shares
//! and counts on hand-made inputs, learned pairwise models, and DNBP against WAGER-DNBP
//! on generated humanoid sequences.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::bp::{
    BpParams, BpRule, BpTracker, PairwiseModel, SphereEvidence, split_counts, wager_shares,
};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{
    LumberScenario, LumberSequence, LumberSynthSequence, read_npy_u8, write_lumber_sequence,
    write_npy_u8,
};
use beliefscope::robot::humanoid;
use glam::Vec3;

fn sequence(name: &str, frames: usize) -> LumberSynthSequence {
    let mut s = LumberScenario::named(name).expect("known");
    s.frames = frames;
    LumberSynthSequence::new(s, humanoid().unwrap())
}

/// The true centre of `link` at frame `f` of a generated sequence.
fn centre(f: &beliefscope::dataset::Frame, robot: &beliefscope::robot::Robot, link: &str) -> Vec3 {
    let poses: Vec<beliefscope::Pose> = robot
        .links
        .iter()
        .map(|l| *f.ground_truth(&l.name).unwrap())
        .collect();
    robot.link_centres(&poses)[robot.link_index(link).unwrap()]
}

fn model() -> PairwiseModel {
    PairwiseModel::learn_lumber_train(&humanoid().unwrap()).unwrap()
}

/// The learned densities know the geometry the graph does not: each edge's true
/// displacement on a test-split frame is likely and one 30 cm longer is not; a model
/// survives being written and read.
#[test]
fn pairwise_potentials_learn_the_geometry_and_round_trip() {
    let model = model();
    let robot = humanoid().unwrap();
    assert_eq!(model.edges.len(), 28);
    assert_eq!(model.frames, 8 * 5 * 60);
    let seq = sequence("lumber/whiteboard-wide/turning", 10);
    let (poses, _) = seq.labels(7).unwrap();
    let c = robot.link_centres(&poses);
    for (p, ch, kde) in &model.edges {
        let d = c[*ch] - c[*p];
        let name = format!("{} -> {}", robot.links[*p].name, robot.links[*ch].name);
        assert!(kde.density(d) > 0.01, "{name}: {}", kde.density(d));
        let longer = d + d.normalize_or_zero() * 0.3 + Vec3::new(0.0, 0.0, 0.3);
        assert!(kde.density(d) > 100.0 * kde.density(longer), "{name}");
    }
    let path = std::env::temp_dir().join(format!(
        "beliefscope-potentials-{}.json",
        std::process::id()
    ));
    model.save(&path).unwrap();
    assert_eq!(PairwiseModel::load(&path).unwrap(), model);
    std::fs::write(&path, "{").unwrap();
    let err = PairwiseModel::load(&path).unwrap_err();
    assert!(err.to_string().contains("not a pairwise model"), "{err}");
    let _ = std::fs::remove_file(&path);
}

#[test]
fn wager_shares_follow_eqs_5_4_to_5_6() {
    // α = ΣL / (ΣC + ΣL); β = (1 − α) · mean neighbour α; γ = 1 − α − β.
    let (a, b, g) = wager_shares(3.0, 1.0, &[0.5, 1.0]);
    assert!((a - 0.75).abs() < 1e-12);
    assert!((b - 0.25 * 0.75).abs() < 1e-12);
    assert!((g - (1.0 - 0.75 - 0.1875)).abs() < 1e-12);
    assert_eq!(wager_shares(0.0, 0.0, &[]), (0.0, 0.0, 1.0));
    assert_eq!(wager_shares(0.0, 2.0, &[1.0]), (0.0, 1.0, 0.0));
    for n in [1usize, 7, 100, 201] {
        for shares in [
            [0.75, 0.1875, 0.0625],
            [1.0 / 3.0; 3],
            [0.0, 0.0, 1.0],
            [0.5, 0.5, 0.0],
        ] {
            let c = split_counts(shares, n);
            assert_eq!(c.iter().sum::<usize>(), n, "{shares:?} {n}");
            for k in 0..3 {
                assert!((c[k] as f64 - shares[k] * n as f64).abs() <= 1.0);
            }
        }
    }
    assert_eq!(split_counts([0.75, 0.1875, 0.0625], 16), [12, 3, 1]);
}

#[test]
fn npy_and_lumber_layout_round_trip_exactly() {
    let dir = std::env::temp_dir().join(format!("beliefscope-lumber-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let npy = dir.join("x.npy");
    let values: Vec<u8> = (0..35).map(|v| v as u8 * 7).collect();
    write_npy_u8(&npy, 7, 5, &values).unwrap();
    assert_eq!(read_npy_u8(&npy).unwrap(), (7, 5, values));

    let seq = sequence("lumber/pole/lateral-walk", 3);
    let out = dir.join("pole").join("lateral-walk-0");
    let frames = (0..seq.len()).map(|k| Ok((seq.frame(k)?, seq.labels(k)?.1)));
    assert_eq!(write_lumber_sequence(&out, frames).unwrap(), 3);
    let read =
        LumberSequence::open(&out, seq.robot(), seq.scenario().camera, seq.scenario().fps).unwrap();
    assert_eq!(read.len(), 3);
    for k in 0..3 {
        let a = seq.frame(k).unwrap();
        let b = read.frame(k).unwrap();
        assert_eq!(a.rgb, b.rgb);
        let mm = |d: &[f32]| {
            d.iter()
                .map(|v| (v * 1000.0).round() as u32)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            mm(a.depth.as_ref().unwrap().depth_m()),
            mm(b.depth.as_ref().unwrap().depth_m())
        );
        assert_eq!(a.labels, b.labels);
        assert_eq!(a.ground_truth.len(), 29);
        for g in &a.ground_truth {
            let h = b.ground_truth(&g.object).unwrap();
            // The 4×4 matrices are written and read exactly; the pose's quaternion is
            // rebuilt from them in f32.
            let (m1, m2) = (g.camera_from_object.to_row_major(), h.to_row_major());
            for (x, y) in m1.iter().zip(&m2) {
                assert!((x - y).abs() < 1e-6, "{m1:?} vs {m2:?}");
            }
        }
        assert_eq!(read.joints(k).unwrap(), seq.labels(k).unwrap().1);
        assert_eq!(read.joints(k).unwrap().len(), 30);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn generated_frames_show_every_visible_link_where_its_label_says() {
    let seq = sequence("lumber/unoccluded/torso-arms", 2);
    let f = seq.frame(1).unwrap();
    let labels = f.labels.as_ref().unwrap();
    let ids: std::collections::BTreeSet<u16> = labels.labels.iter().copied().collect();
    // The caps and small joints may hide behind bigger links; most links are seen.
    assert!(ids.len() > 20, "{ids:?}");
    let evidence = SphereEvidence::default();
    let depth = f.depth.as_ref().unwrap().depth_m();
    let torso = centre(&f, seq.robot(), "torso");
    let at_truth = evidence.score(&f.camera, depth, torso, 0.1, false);
    let off = evidence.score(
        &f.camera,
        depth,
        torso + Vec3::new(0.0, 0.0, -0.6),
        0.1,
        false,
    );
    assert!(
        at_truth.likelihood > off.likelihood,
        "{at_truth:?} vs {off:?}"
    );
    assert!(
        off.doubt > 0.5,
        "a sphere in free space is doubted: {off:?}"
    );
}

fn error_m(r: &beliefscope::bp::BpReport, f: &beliefscope::dataset::Frame, link: &str) -> f32 {
    let node = r.nodes.iter().find(|n| n.link == link).unwrap();
    let robot = humanoid().unwrap();
    (Vec3::from(node.estimate) - centre(f, &robot, link)).length()
}

/// Both trackers run on a generated sequence with well-formed reports: N particles per
/// node, weights summing to one, α + β + γ = 1, DNBP's β zero and its α the schedule's
/// `1 − λ^t`, and the root (the torso, the largest link) found within 30 cm (of 3 m of bounds).
#[test]
fn both_trackers_give_well_formed_reports_and_find_the_torso() {
    let model = model();
    let robot = humanoid().unwrap();
    let seq = sequence("lumber/unoccluded/lateral-walk", 20);
    for rule in [BpRule::Wager, BpRule::Dnbp { lambda: 0.9 }] {
        let params = BpParams {
            particles: 60,
            ..BpParams::default()
        };
        let mut t = BpTracker::new(rule.name(), &robot, model.clone(), rule, params, 1).unwrap();
        let mut torso = Vec::new();
        for k in 0..seq.len() {
            let f = seq.frame(k).unwrap();
            let r = t.step(&f).unwrap();
            for n in &r.nodes {
                assert_eq!(n.particles.len(), 60);
                assert!((n.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
                assert!((n.alpha + n.beta + n.gamma - 1.0).abs() < 1e-9);
                if let BpRule::Dnbp { lambda } = rule {
                    assert_eq!(n.beta, 0.0);
                    let keep = if k == 0 {
                        0.0
                    } else {
                        1.0 - lambda.powi(k as i32)
                    };
                    assert!((n.alpha - keep).abs() < 1e-12, "{} vs {keep}", n.alpha);
                }
            }
            torso.push(error_m(&r, &f, "torso"));
        }
        torso.sort_by(f32::total_cmp);
        let median = torso[torso.len() / 2];
        eprintln!("{}: median torso error {median:.3} m", rule.name());
        assert!(median < 0.3, "{}: median torso error {median}", rule.name());
    }
}
