//! Articulated tracking: LUMBER-layout round trips of generated sequences, WAGER's shares
//! and counts on hand-made inputs, learned pairwise models, and DNBP against WAGER-DNBP
//! on generated humanoid sequences.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::bp::{
    BpParams, BpRule, BpTracker, PairwiseModel, SphereEvidence, link_radii, shape_cells,
    split_counts, wager_shares,
};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{
    LumberScenario, LumberSequence, LumberSynthSequence, read_npy_u8, write_lumber_sequence,
    write_npy_u8,
};
use beliefscope::robot::{LinkPoint, humanoid};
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

/// The model learnt from `builtin:lumber-train`, once for all tests of this file.
fn model() -> PairwiseModel {
    static MODEL: std::sync::OnceLock<PairwiseModel> = std::sync::OnceLock::new();
    MODEL
        .get_or_init(|| {
            PairwiseModel::learn_lumber_train(&humanoid().unwrap(), LinkPoint::Centre).unwrap()
        })
        .clone()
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
        // The reader keeps the image files as they are, for the recordings: depth in
        // millimetres.
        let file = |sub: &str| {
            let mut names: Vec<_> = std::fs::read_dir(out.join(sub))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            names.sort();
            std::fs::read(&names[k]).unwrap()
        };
        let source = &b.source;
        assert_eq!(&source.rgb.as_ref().unwrap().bytes[..], file("rgb"));
        let depth = source.depth.as_ref().unwrap();
        assert_eq!(&depth.png.bytes[..], file("depth"));
        assert_eq!(depth.units_per_m, 1000.0);
        assert!(a.source.rgb.is_none() && a.source.depth.is_none());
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
    let at_truth = evidence.score(&f.camera, depth, torso, 0.1, None);
    let off = evidence.score(
        &f.camera,
        depth,
        torso + Vec3::new(0.0, 0.0, -0.6),
        0.1,
        None,
    );
    assert!(
        at_truth.likelihood > off.likelihood,
        "{at_truth:?} vs {off:?}"
    );
    assert!(
        off.doubt > 0.5,
        "a sphere in free space is doubted: {off:?}"
    );
    // On the torso's surface, the torso's learned shape cue keeps the support and a
    // shin's turns most of it into doubt.
    let model = model();
    let shin = seq.robot().link_index("left_shin").unwrap();
    let as_torso = evidence.score(&f.camera, depth, torso, 0.1, Some(&model.shapes[0]));
    let as_shin = evidence.score(&f.camera, depth, torso, 0.1, Some(&model.shapes[shin]));
    assert!(
        as_torso.likelihood > 2.0 * as_shin.likelihood && as_shin.doubt > as_torso.doubt + 0.3,
        "torso's cue {as_torso:?}, shin's {as_shin:?}"
    );
}

/// Joint locations (the link frames' origins, where ch. 5 measures the error): the model
/// learnt for them holds each fixed joint's offset exactly, in every displacement sample
/// of its edge (the centres' model does not: a cap's centre is not the torso's plus the
/// offset); and a WAGER-DNBP run with it reports joints, measures its error there (checked
/// against the distance to each label pose's origin computed here), and, once it has
/// settled (frames 20–59 of the unoccluded lateral walk), puts the estimates of the links
/// whose joint is more than 10 cm from their centre nearer the joint than the centre
/// (39 m from the joints against 105 m from the centres, summed over those links and
/// frames). A spec of joints refuses a model of centres, and finds its cache at the
/// joints' default path.
#[test]
fn trackers_of_joint_locations_track_and_are_measured_at_the_joints() {
    use beliefscope::run::RunReport;
    let robot = humanoid().unwrap();
    let model = PairwiseModel::learn_lumber_train(&robot, LinkPoint::Joint).unwrap();
    assert_eq!(model.point, LinkPoint::Joint);
    let mut fixed = 0;
    for j in robot
        .joints
        .iter()
        .filter(|j| matches!(j.kind, beliefscope::robot::JointKind::Fixed))
    {
        let (_, _, kde) = model
            .edges
            .iter()
            .find(|(p, c, _)| (*p, *c) == (j.parent, j.child))
            .unwrap();
        let length_m = j.parent_from_joint.translation.length();
        for c in &kde.centres {
            let d = Vec3::from(*c).length();
            assert!((d - length_m).abs() < 1e-4, "{}: {d} vs {length_m}", j.name);
        }
        fixed += 1;
    }
    assert_eq!(fixed, 4, "the four caps");

    let seq = sequence("lumber/unoccluded/lateral-walk", 60);
    let first = seq.frame(0).unwrap();
    let far: Vec<usize> = (0..robot.links.len())
        .filter(|&s| {
            let name = &robot.links[s].name;
            let joint = first.ground_truth(name).unwrap().translation;
            (joint - centre(&first, &robot, name)).length() > 0.1
        })
        .collect();
    assert!(far.len() >= 8, "{far:?}");
    let params = BpParams {
        particles: 100,
        ..BpParams::default()
    };
    let mut t = BpTracker::new("wager", &robot, model, BpRule::Wager, params, 0).unwrap();
    let (mut to_joint_m, mut to_centre_m) = (0.0f64, 0.0f64);
    for k in 0..seq.len() {
        let f = seq.frame(k).unwrap();
        let r = t.step(&f).unwrap();
        assert_eq!(r.point, LinkPoint::Joint);
        let errors_m = r.accuracy(&robot, &f).errors_m.unwrap();
        for (s, node) in r.nodes.iter().enumerate() {
            let estimate = Vec3::from(node.estimate);
            let joint = f.ground_truth(&node.link).unwrap().translation;
            let e = f64::from((estimate - joint).length());
            assert!(
                (errors_m[s] - e).abs() < 1e-6,
                "{}: {}",
                node.link,
                errors_m[s]
            );
            if k >= 20 && far.contains(&s) {
                to_joint_m += e;
                to_centre_m += f64::from((estimate - centre(&f, &robot, &node.link)).length());
            }
        }
    }
    eprintln!(
        "far links: {to_joint_m:.2} m summed from their joints, {to_centre_m:.2} m from their centres"
    );
    assert!(
        to_joint_m < 0.75 * to_centre_m,
        "{to_joint_m} m from the joints, {to_centre_m} m from the centres"
    );

    use beliefscope::run::{RunSpec, TrackerOptions, TrackerSpec};
    let spec = RunSpec {
        sequence: "builtin:lumber/unoccluded/lateral-walk".into(),
        trackers: TrackerSpec::from_names("wager", &TrackerOptions::particles(10)).unwrap(),
        point: LinkPoint::Joint,
        ..RunSpec::default()
    };
    assert_eq!(
        spec.potentials_path(),
        std::path::PathBuf::from(RunSpec::DEFAULT_JOINT_POTENTIALS)
    );
    let (poses, _) = seq.labels(0).unwrap();
    let centres = PairwiseModel::learn(
        &robot,
        &[vec![robot.link_centres(&poses)]],
        LinkPoint::Centre,
    );
    let err = spec
        .open_articulated(Some(centres))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("of the links' centres, the run tracks their joint locations"),
        "{err}"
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

/// The learned shape cues tell links apart on held-out frames (the test split, behind the
/// whiteboards): for each link seen at its centre, its cue rates the surface around its
/// own centre above the surface around another seen link's centre in most pairs, and well
/// above a coin (which is what the sphere alone is: every link's core sits on the robot).
#[test]
fn learned_shape_cues_tell_links_apart_on_held_out_frames() {
    let model = model();
    let robot = humanoid().unwrap();
    let radii = link_radii(&robot);
    assert_eq!(model.shapes.len(), 29);
    let (mut above, mut pairs) = (0usize, 0usize);
    let mut torso_over_shin = (0usize, 0usize);
    let shin = robot.link_index("left_shin").unwrap();
    for name in [
        "lumber/whiteboard-narrow/torso-arms",
        "lumber/whiteboard-wide/lateral-walk",
    ] {
        let seq = sequence(name, 60);
        for k in (2..60).step_by(9) {
            let f = seq.frame(k).unwrap();
            let depth = f.depth.as_ref().unwrap().depth_m();
            let labels = &f.labels.as_ref().unwrap().labels;
            let poses: Vec<beliefscope::Pose> = robot
                .links
                .iter()
                .map(|l| *f.ground_truth(&l.name).unwrap())
                .collect();
            let truth = robot.link_centres(&poses);
            let w = f.camera.width as usize;
            // Seen links, each as a surface point at its centre's pixel.
            let seen: Vec<(usize, glam::Vec2, f32)> = (0..29)
                .filter_map(|s| {
                    let px = f.camera.project(truth[s])?;
                    let (x, y) = (px.x.round() as usize, px.y.round() as usize);
                    let i = y.checked_mul(w)?.checked_add(x)?;
                    let d = *depth.get(i)?;
                    (x < w && labels[i] == s as u16 + 1 && d.is_finite() && d > 0.0)
                        .then(|| (s, glam::Vec2::new(x as f32, y as f32), d))
                })
                .collect();
            let p = |s: usize, px: glam::Vec2, d: f32| {
                let c = f.camera.back_project(px, d + radii[s]);
                let cells = shape_cells(&f.camera, depth, c, radii[s]).unwrap();
                model.shapes[s].probability(&cells, 2.0)
            };
            for &(s, px_s, d_s) in &seen {
                let own = p(s, px_s, d_s);
                for &(u, px_u, d_u) in &seen {
                    // Mirror-image links (left and right) look alike by design.
                    let mirror = robot.links[u].name.replace("left_", "right_")
                        == robot.links[s].name.replace("left_", "right_");
                    if u == s || mirror {
                        continue;
                    }
                    pairs += 1;
                    if own > p(s, px_u, d_u) {
                        above += 1;
                    }
                    if s == shin && u == 0 {
                        torso_over_shin.1 += 1;
                        if own > p(s, px_u, d_u) {
                            torso_over_shin.0 += 1;
                        }
                    }
                }
            }
        }
    }
    let share = above as f64 / pairs as f64;
    eprintln!(
        "own centre rated above another link's in {above} of {pairs} pairs ({share:.3}); shin over torso {torso_over_shin:?}"
    );
    assert!(pairs > 500, "{pairs} pairs");
    assert!(share > 0.85, "{share}");
    assert!(
        torso_over_shin.0 == torso_over_shin.1 && torso_over_shin.1 > 0,
        "the shin's cue prefers the shin to the torso: {torso_over_shin:?}"
    );
}

/// What a displaced-arm run measured: the left arm's mean error (over its links' estimates)
/// at every frame, and the frames after `displace_at` until it is below 15 cm (the whole
/// window when it never is).
struct Recovery {
    arm_error_m: Vec<f32>,
    /// The mean error of the displaced arm particles' weighted means (the set the step at
    /// `displace_at` starts from) against the truth at `displace_at`.
    displaced_error_m: f32,
    frames_back: usize,
}

/// Runs `rule` with the left arm's particles all moved 60 cm up (into free space above the
/// shoulder) just before frame `displace_at`. For WAGER it checks, at every frame after the
/// first, each node's shares against eqs. 5.4 and 5.5 computed here from the previous
/// frame's reported node evidence: α = ΣL / (ΣL + ΣC) and β = (1 − α) · the mean α of the
/// node's neighbours in the learned graph.
fn displaced_arm_run(
    rule: BpRule,
    seed: u64,
    frames: &[beliefscope::dataset::Frame],
    truth: &[Vec<Vec3>],
    displace_at: usize,
    unary: Option<&std::sync::Arc<beliefscope::learn::LearnedUnary>>,
) -> Recovery {
    let robot = humanoid().unwrap();
    let model = model();
    let arm: Vec<usize> = beliefscope::robot::LEFT_ARM_LINKS
        .iter()
        .map(|l| robot.link_index(l).unwrap())
        .collect();
    let mut neighbours = vec![Vec::new(); robot.links.len()];
    for (p, c, _) in &model.edges {
        neighbours[*p].push(*c);
        neighbours[*c].push(*p);
    }
    let mut t = BpTracker::new(
        rule.name(),
        &robot,
        model.clone(),
        rule,
        BpParams {
            particles: 200,
            ..BpParams::default()
        },
        seed,
    )
    .unwrap();
    if let Some(u) = unary {
        t = t.with_learned_unary(&robot, u.clone()).unwrap();
    }
    let offset_m = Vec3::new(0.0, -0.6, 0.0);
    let mut arm_error_m = Vec::new();
    let mut displaced_error_m = f32::NAN;
    let mut previous: Option<beliefscope::bp::BpReport> = None;
    for (k, f) in frames.iter().enumerate() {
        if k == displace_at {
            t.displace(&arm, offset_m);
            let prev = previous.as_ref().unwrap();
            displaced_error_m = arm
                .iter()
                .map(|&s| {
                    let node = &prev.nodes[s];
                    let mean = node
                        .particles
                        .iter()
                        .zip(&node.weights)
                        .fold(Vec3::ZERO, |m, (p, w)| m + Vec3::from(*p) * *w as f32);
                    (mean + offset_m - truth[k][s]).length()
                })
                .sum::<f32>()
                / arm.len() as f32;
        }
        let r = t.step(f).unwrap();
        if let (BpRule::Wager, Some(prev)) = (rule, &previous) {
            let alpha_of = |s: usize| {
                let (l, c) = prev.nodes[s]
                    .evidence
                    .iter()
                    .fold((0.0, 0.0), |(l, c), e| (l + e.likelihood, c + e.doubt));
                l / (l + c)
            };
            for (s, node) in r.nodes.iter().enumerate() {
                let alpha = alpha_of(s);
                let mean_n = neighbours[s].iter().map(|&u| alpha_of(u)).sum::<f64>()
                    / neighbours[s].len() as f64;
                let beta = (1.0 - alpha) * mean_n;
                assert!(
                    (node.alpha - alpha).abs() < 1e-9 && (node.beta - beta).abs() < 1e-9,
                    "frame {k}, {}: α {} β {} reported, eqs. 5.4–5.5 give {alpha} {beta}",
                    node.link,
                    node.alpha,
                    node.beta
                );
            }
        }
        arm_error_m.push(
            arm.iter()
                .map(|&s| (Vec3::from(r.nodes[s].estimate) - truth[k][s]).length())
                .sum::<f32>()
                / arm.len() as f32,
        );
        previous = Some(r);
    }
    let frames_back = arm_error_m[displace_at..]
        .iter()
        .position(|&e| e < 0.15)
        .unwrap_or(frames.len() - displace_at);
    Recovery {
        arm_error_m,
        displaced_error_m,
        frames_back,
    }
}

/// The chapter's recovery result (ch. 5): with the left arm visible (the unoccluded
/// torso-and-arms motion, 200 particles per node) and its particles moved 60 cm away at
/// frame 24, WAGER-DNBP brings them back in fewer frames than DNBP in at least three of
/// four seeds, and within the 12 frames in at least three. WAGER had the arm (within
/// 15 cm) just before the displacement on every seed, and both trackers' displaced
/// particles are over 40 cm off, so what is measured is recovery. (At frame 10 or with
/// 100 particles the trackers do not yet hold the arm on every seed; with the importance
/// weights DNBP has not got it on two seeds of four even at frame 23, which counts as
/// not coming back.) Seeds 0–3 give WAGER 1, 1, 1 and 1 frames, DNBP 3, 12, 12 and 12.
/// WAGER's α drops where the moved particles meet doubt (checked against eq. 5.4 at every
/// frame), and its β redraws them from the torso through the learned pairwise sampler;
/// DNBP's share of uniform samples is only λ^t by then.
#[test]
fn wager_brings_a_displaced_arm_back_sooner_than_dnbp() {
    displaced_arm_comparison(None);
}

/// The same with the learned three-head unary of §5.3 (the shipped weights) for both
/// trackers: its `C` doubts the moved particles in free space, and WAGER's `α` falls.
/// Seeds 0–3 give WAGER 0, 1, 0 and 2 frames (0: the displaced frame's own step brings
/// the arm within 15 cm), DNBP 2, 12, 12 and 12.
#[test]
fn wager_brings_a_displaced_arm_back_sooner_than_dnbp_with_the_learned_unary() {
    let unary = beliefscope::learn::LearnedUnary::shipped(LinkPoint::Centre).unwrap();
    displaced_arm_comparison(Some(&std::sync::Arc::new(unary)));
}

fn displaced_arm_comparison(unary: Option<&std::sync::Arc<beliefscope::learn::LearnedUnary>>) {
    let robot = humanoid().unwrap();
    let seq = sequence("lumber/unoccluded/torso-arms", 60);
    let (displace_at, len) = (24, 36);
    let frames: Vec<_> = (0..len).map(|k| seq.frame(k).unwrap()).collect();
    let truth: Vec<Vec<Vec3>> = (0..len)
        .map(|k| robot.link_centres(&seq.labels(k).unwrap().0))
        .collect();
    let (mut faster, mut wager_back) = (0, 0);
    for seed in 0..4 {
        let w = displaced_arm_run(BpRule::Wager, seed, &frames, &truth, displace_at, unary);
        let d = displaced_arm_run(
            BpRule::Dnbp { lambda: 0.9 },
            seed,
            &frames,
            &truth,
            displace_at,
            unary,
        );
        eprintln!(
            "seed {seed}: WAGER {} frames, DNBP {}; arm error before/displaced: WAGER {:.3}/{:.3} m, DNBP {:.3}/{:.3} m",
            w.frames_back,
            d.frames_back,
            w.arm_error_m[displace_at - 1],
            w.displaced_error_m,
            d.arm_error_m[displace_at - 1],
            d.displaced_error_m,
        );
        // WAGER must hold the arm before it is moved; DNBP, with the importance weights,
        // has lost it by then in two of the four seeds (0.26 and 0.24 m), which the
        // comparison counts against it as it would any run that does not come back.
        assert!(
            w.arm_error_m[displace_at - 1] < 0.15,
            "seed {seed}: WAGER had no arm before: {} m",
            w.arm_error_m[displace_at - 1]
        );
        for (name, run) in [("WAGER", &w), ("DNBP", &d)] {
            let after = run.displaced_error_m;
            assert!(
                after > 0.40,
                "seed {seed}: {name}'s displaced arm is near: {after} m"
            );
        }
        faster += usize::from(w.frames_back < d.frames_back);
        wager_back += usize::from(w.frames_back < len - displace_at);
    }
    assert!(
        faster >= 3,
        "WAGER was faster than DNBP in {faster} of 4 runs"
    );
    assert!(
        wager_back >= 3,
        "WAGER brought the arm back in {wager_back} of 4 runs"
    );
}

/// A normal density.
fn normal(x: f64, mean: f64, sigma: f64) -> f64 {
    (-0.5 * ((x - mean) / sigma).powi(2)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

/// The two-node chain where the exact belief is known: parent 0 and child 1 on a line,
/// the child about 0.3 m beyond the parent, the parent's unary bimodal and the child's
/// broad. Each node's particles come from a mixture proposal as the tracker's do: the
/// parent's half uniform and half around its minor mode, the child's half uniform and
/// half from the parent's particles moved by the pairwise sampler. The belief weights
/// from the message passing, divided by the proposal's density, give the posterior means
/// and the parent's share in its minor mode as a grid integral of the exact posterior
/// does, for DNBP's messages and WAGER's (which weigh the sender by `1 − A`): within
/// 1.5 cm and 0.035 of share, the Monte Carlo error of 6000 particles (three seeds were
/// off by at most 0.9 cm and 0.027). Without the division they are 24 cm and 0.65 off:
/// the particles drawn from the message count it twice.
#[test]
fn the_message_passing_matches_the_exact_posterior_on_a_two_node_chain() {
    use beliefscope::bp::{BeliefInputs, BpTree, Kde, belief_weights};
    use rand::{Rng, SeedableRng};
    let psi = Kde {
        centres: vec![[0.25, 0.0, 0.0], [0.35, 0.0, 0.0]],
        bandwidth_m: 0.04,
    };
    let phi = [
        |x: f64| 0.7 * normal(x, 0.0, 0.05) + 0.3 * normal(x, 0.4, 0.05),
        |x: f64| normal(x, 0.5, 0.15),
    ];
    // WAGER's ambiguity: the parent's minor mode is half ambiguous, the child never.
    let ambiguity = [
        |x: f64| 0.5 / (1.0 + (-(x - 0.2) / 0.03).exp()),
        |_: f64| 0.0,
    ];
    let psi_1d = |d: f64| psi.density(Vec3::new(d as f32, 0.0, 0.0));
    // The exact posterior on a grid: p_s(x) ∝ φ_s(x) ∫ ψ(±(x − y)) (1 − A_r(y)) φ_r(y) dy.
    let grid: Vec<f64> = (0..=3000).map(|i| -1.0 + i as f64 * 0.001).collect();
    let exact = |s: usize, wager: bool| {
        let r = 1 - s;
        let sign = if s == 1 { 1.0 } else { -1.0 };
        let p: Vec<f64> = grid
            .iter()
            .map(|&x| {
                let m: f64 = grid
                    .iter()
                    .step_by(2)
                    .map(|&y| {
                        let a = if wager { ambiguity[r](y) } else { 0.0 };
                        psi_1d(sign * (x - y)) * (1.0 - a) * phi[r](y)
                    })
                    .sum();
                phi[s](x) * m
            })
            .collect();
        let total: f64 = p.iter().sum();
        let mean = grid.iter().zip(&p).map(|(x, w)| x * w).sum::<f64>() / total;
        let minor = grid
            .iter()
            .zip(&p)
            .filter(|(x, _)| **x > 0.2)
            .map(|(_, w)| w)
            .sum::<f64>()
            / total;
        (mean, minor)
    };
    // Particles: 6000 per node, drawn as described, with the proposal's density.
    let n = 6000;
    let mut rng = beliefscope::filter::FilterRng::seed_from_u64(21);
    let normals = beliefscope::geometry::NormalSampler::new();
    let (lo, hi) = (-1.0f64, 2.0f64);
    let mut x0 = Vec::with_capacity(n);
    for i in 0..n {
        x0.push(if i % 2 == 0 {
            lo + (hi - lo) * rng.random::<f64>()
        } else {
            0.4 + 0.1 * f64::from(normals.one(&mut rng))
        });
    }
    let q0: Vec<f64> = x0
        .iter()
        .map(|&x| 0.5 / (hi - lo) + 0.5 * normal(x, 0.4, 0.1))
        .collect();
    // The pairwise sampler along the line: a centre's x plus the bandwidth's noise.
    let sample_1d = |rng: &mut beliefscope::filter::FilterRng| {
        let c = psi.centres[rng.random_range(0..psi.centres.len())][0];
        f64::from(c) + f64::from(psi.bandwidth_m) * f64::from(normals.one(rng))
    };
    let psi_sampler = |d: f64| {
        psi.centres
            .iter()
            .map(|c| normal(d, f64::from(c[0]), f64::from(psi.bandwidth_m)))
            .sum::<f64>()
            / psi.centres.len() as f64
    };
    let mut x1 = Vec::with_capacity(n);
    for i in 0..n {
        x1.push(if i % 2 == 0 {
            lo + (hi - lo) * rng.random::<f64>()
        } else {
            x0[rng.random_range(0..n)] + sample_1d(&mut rng)
        });
    }
    let q1: Vec<f64> = x1
        .iter()
        .map(|&x| {
            0.5 / (hi - lo) + 0.5 * x0.iter().map(|&y| psi_sampler(x - y)).sum::<f64>() / n as f64
        })
        .collect();
    let xs = [x0, x1];
    let particles: Vec<Vec<Vec3>> = xs
        .iter()
        .map(|v| v.iter().map(|&x| Vec3::new(x as f32, 0.0, 0.0)).collect())
        .collect();
    let log_unary: Vec<Vec<f64>> = (0..2)
        .map(|s| xs[s].iter().map(|&x| phi[s](x).max(1e-300).ln()).collect())
        .collect();
    let log_q: Vec<Vec<f64>> = [q0, q1]
        .iter()
        .map(|q| q.iter().map(|v| v.ln()).collect())
        .collect();
    let tree = BpTree::new(2, &[(0, 1)]).unwrap();
    for wager in [false, true] {
        let log_sender: Vec<Vec<f64>> = (0..2)
            .map(|s| {
                xs[s]
                    .iter()
                    .map(|&x| {
                        if wager {
                            (1.0 - ambiguity[s](x)).ln()
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let weigh = |log_proposal: Option<&[Vec<f64>]>| {
            belief_weights(
                &tree,
                &BeliefInputs {
                    pairwise: &[&psi],
                    particles: &particles,
                    log_unary: &log_unary,
                    log_sender: &log_sender,
                    log_proposal,
                    passes: 1,
                },
            )
        };
        let summary = |w: &[Vec<f64>], s: usize| {
            let mean: f64 = xs[s].iter().zip(&w[s]).map(|(x, w)| x * w).sum();
            let minor: f64 = xs[s]
                .iter()
                .zip(&w[s])
                .filter(|(x, _)| **x > 0.2)
                .map(|(_, w)| w)
                .sum();
            (mean, minor)
        };
        let corrected = weigh(Some(&log_q));
        let plain = weigh(None);
        let rule = if wager { "wager" } else { "dnbp" };
        let mut plain_off = 0.0f64;
        for s in 0..2 {
            let (mean, minor) = exact(s, wager);
            let (m, k) = summary(&corrected, s);
            assert!(
                (m - mean).abs() < 0.015 && (k - minor).abs() < 0.035,
                "{rule}, node {s}: mean {m:.4} against {mean:.4}, minor share {k:.4} against {minor:.4}"
            );
            let (m, k) = summary(&plain, s);
            plain_off = plain_off.max((m - mean).abs()).max((k - minor).abs());
        }
        assert!(
            plain_off > 0.05,
            "{rule}: the uncorrected weights are as close ({plain_off:.4})"
        );
    }
}

/// The messages and beliefs of [`belief_weights`] (whose kernel sums are vectorised, in
/// `f32` with their own exponential) agree with the exact sums of eqs. 5.1, 5.2 and 5.7,
/// computed here in `f64` with the standard library's exponential and recursively over
/// the tree: every belief weight of a six-node branching tree, with 96 kernel centres per
/// edge and 150 particles per node placed so that most pairs fall inside the kernels, is
/// within a relative 10⁻⁵ of its exact value (the largest difference seen is 9·10⁻⁸).
#[test]
fn the_messages_agree_with_exact_kernel_sums() {
    use beliefscope::bp::{BeliefInputs, BpTree, Kde, belief_weights};
    use rand::{Rng, SeedableRng};
    let edges = [(0, 1), (0, 2), (1, 3), (1, 4), (2, 5)];
    let offsets = [
        Vec3::new(0.0, 0.25, 0.0),
        Vec3::new(0.2, -0.1, 0.05),
        Vec3::new(0.0, 0.2, 0.1),
        Vec3::new(-0.15, 0.1, 0.0),
        Vec3::new(0.1, 0.0, -0.2),
    ];
    let mut rng = beliefscope::filter::FilterRng::seed_from_u64(41);
    let jitter = |scale: f32, rng: &mut beliefscope::filter::FilterRng| {
        Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * scale
    };
    let kdes: Vec<Kde> = offsets
        .iter()
        .enumerate()
        .map(|(e, &o)| Kde {
            centres: (0..96)
                .map(|_| (o + jitter(0.06, &mut rng)).to_array())
                .collect(),
            bandwidth_m: 0.03 + 0.005 * e as f32,
        })
        .collect();
    // The nodes' true positions down the tree, and particles about them.
    let mut truth = [Vec3::new(0.1, -0.2, 1.5); 6];
    for (&(p, c), &o) in edges.iter().zip(&offsets) {
        truth[c] = truth[p] + o;
    }
    let n = 150;
    let particles: Vec<Vec<Vec3>> = truth
        .iter()
        .map(|&t| (0..n).map(|_| t + jitter(0.12, &mut rng)).collect())
        .collect();
    let random_logs =
        |lo: f64, hi: f64, rng: &mut beliefscope::filter::FilterRng| -> Vec<Vec<f64>> {
            (0..6)
                .map(|_| (0..n).map(|_| rng.random_range(lo..hi)).collect())
                .collect()
        };
    // A few senders weigh nothing beside the others (below the 10⁻¹² of the total that
    // the messages skip); the exact sums count them.
    let mut log_unary = random_logs(-4.0, 0.0, &mut rng);
    for l in log_unary.iter_mut() {
        for v in l.iter_mut().step_by(7) {
            *v -= 40.0;
        }
    }
    let log_sender = random_logs(-0.7, 0.0, &mut rng);
    let log_proposal = random_logs(-1.0, 2.0, &mut rng);
    // ψ in f64: the mean of the kernels cut beyond √18 bandwidths, floored at 10⁻⁸.
    let mut inside = 0usize;
    let mut psi = |e: usize, d: Vec3| -> f64 {
        let kde = &kdes[e];
        let h2 = f64::from(kde.bandwidth_m).powi(2);
        let s: f64 = kde
            .centres
            .iter()
            .map(|c| {
                let r2: f64 = (0..3)
                    .map(|k| (f64::from(d[k]) - f64::from(c[k])).powi(2))
                    .sum();
                if r2 < 18.0 * h2 {
                    (-r2 / (2.0 * h2)).exp()
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / kde.centres.len() as f64;
        inside += usize::from(s > 1e-8);
        s.max(1e-8)
    };
    // Each directed edge's message on the receiver's particles, leaves first, by
    // m_rs(x_s) ∝ Σ_j ω_r^j ψ(±(x_s − x_r^j)).
    let neighbours = |s: usize| -> Vec<(usize, usize, f64)> {
        edges
            .iter()
            .enumerate()
            .filter_map(|(e, &(p, c))| {
                if p == s {
                    Some((c, e, -1.0))
                } else if c == s {
                    Some((p, e, 1.0))
                } else {
                    None
                }
            })
            .collect()
    };
    let mut memo: std::collections::HashMap<(usize, usize), Vec<f64>> = Default::default();
    // Messages in an order where each sender's other inputs are known: leaves up, then down.
    let order = [
        (3, 1),
        (4, 1),
        (5, 2),
        (1, 0),
        (2, 0),
        (0, 1),
        (0, 2),
        (1, 3),
        (1, 4),
        (2, 5),
    ];
    for &(r, s) in &order {
        let (_, e, sign) = neighbours(s).into_iter().find(|&(u, _, _)| u == r).unwrap();
        let weights: Vec<f64> = (0..n)
            .map(|j| {
                let mut v = log_unary[r][j] + log_sender[r][j] - log_proposal[r][j];
                for (u, _, _) in neighbours(r) {
                    if u != s {
                        v += memo[&(u, r)][j].ln();
                    }
                }
                v.exp()
            })
            .collect();
        let total: f64 = weights.iter().sum();
        let m: Vec<f64> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        let d = (particles[s][i] - particles[r][j]) * sign as f32;
                        weights[j] * psi(e, d)
                    })
                    .sum::<f64>()
                    / total
            })
            .collect();
        memo.insert((r, s), m);
    }
    let tree = BpTree::new(6, &edges).unwrap();
    let pairwise: Vec<&Kde> = kdes.iter().collect();
    let got = belief_weights(
        &tree,
        &BeliefInputs {
            pairwise: &pairwise,
            particles: &particles,
            log_unary: &log_unary,
            log_sender: &log_sender,
            log_proposal: Some(&log_proposal),
            passes: 1,
        },
    );
    let mut worst = 0.0f64;
    for s in 0..6 {
        let mut b: Vec<f64> = (0..n)
            .map(|i| {
                let mut v = (log_unary[s][i] - log_proposal[s][i]).exp();
                for (u, _, _) in neighbours(s) {
                    v *= memo[&(u, s)][i];
                }
                v
            })
            .collect();
        let total: f64 = b.iter().sum();
        b.iter_mut().for_each(|v| *v /= total);
        for (i, (&g, &want)) in got[s].iter().zip(&b).enumerate() {
            let rel = (g - want).abs() / want.max(1e-300);
            worst = worst.max(rel);
            assert!(rel < 1e-5, "node {s}, particle {i}: {g:e} against {want:e}");
        }
    }
    let pairs = order.len() * n * n;
    assert!(
        inside * 2 > pairs,
        "only {inside} of {pairs} pairs inside the kernels: the test would not test them"
    );
    eprintln!("largest relative difference {worst:e}");
}
