//! A second robot end to end: the seven-joint arm of `tests/robots/arm7.urdf` (a chain of
//! nine links, where the built-in humanoid is a tree of 29) is generated in the LUMBER
//! setups with its joints moving within their limits, its potentials are learnt, its
//! links tracked by DNBP and WAGER-DNBP, and an eval measures them.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::Path;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence, MOTIONS};
use beliefscope::geometry::Pose;
use beliefscope::robot::{JointKind, Robot};
use common::{beliefscope, scratch};
use glam::{Mat3, Quat, Vec3};

const ARM: &str = "tests/robots/arm7.urdf";

fn arm() -> Robot {
    Robot::from_urdf_file(Path::new(ARM)).expect("the arm's URDF loads")
}

#[test]
fn the_arm_is_a_chain_of_nine_links() {
    let robot = arm();
    assert_eq!(robot.links.len(), 9);
    assert_eq!(
        robot.dof(),
        7,
        "seven movable joints; the gripper's is fixed"
    );
    // A chain: each link but the base is the child of the one before it.
    let edges = robot.edges();
    assert_eq!(edges.len(), 8);
    for (k, &(parent, child)) in edges.iter().enumerate() {
        assert_eq!((parent, child), (k, k + 1), "{:?}", robot.link_names());
    }
    // The sizes come from the primitives: the upper arm is a 0.36 m box.
    let upper = &robot.links[robot.link_index("upper_arm").unwrap()].mesh;
    let size = upper.bounds().unwrap().extent();
    assert!(
        (size.z - 0.36).abs() < 1e-5 && (size.x - 0.09).abs() < 1e-5,
        "{size}"
    );
}

#[test]
fn generated_motions_keep_every_joint_within_its_limits_and_move_it() {
    let robot = arm();
    let joints: Vec<_> = robot.movable_joints().into_iter().cloned().collect();
    for motion in MOTIONS {
        let scenario = LumberScenario::named(&format!("lumber/unoccluded/{motion}")).unwrap();
        let mut lo = vec![f32::INFINITY; joints.len()];
        let mut hi = vec![f32::NEG_INFINITY; joints.len()];
        let mut bases = Vec::new();
        for k in 0..scenario.frames {
            let (base, q) = scenario.state_at(&robot, k as f32 / scenario.fps as f32);
            assert_eq!(q.len(), joints.len());
            for (i, (j, &v)) in joints.iter().zip(&q).enumerate() {
                if j.upper > j.lower {
                    assert!(
                        (j.lower..=j.upper).contains(&v),
                        "{motion} frame {k}: {} = {v} outside [{}, {}]",
                        j.name,
                        j.lower,
                        j.upper
                    );
                }
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
            bases.push(base);
        }
        // Every joint moves, the most in `torso-arms` (its base stays still).
        let least = if motion == "torso-arms" { 0.8 } else { 0.2 };
        for (i, j) in joints.iter().enumerate() {
            assert!(
                hi[i] - lo[i] >= least,
                "{motion}: {} swings {:.3} rad",
                j.name,
                hi[i] - lo[i]
            );
            if let JointKind::Revolute { .. } = j.kind {
                assert!(
                    hi[i] - lo[i] <= 1.2 + 1e-5,
                    "{motion}: {} at most ±0.6 rad",
                    j.name
                );
            }
        }
        if motion == "torso-arms" {
            assert!(bases.iter().all(|b| *b == bases[0]), "the base stays still");
        }
    }
}

#[test]
fn the_humanoid_keeps_its_choreography() {
    // The lateral walk of the built-in humanoid, computed here from the motion's
    // definition: the torso crosses from x = −0.9 to 0.9 m at 2.8 m, the hips swing ±0.3
    // rad at 1.2 Hz, every joint the walk does not name stays at zero.
    let robot = beliefscope::robot::humanoid().unwrap();
    let scenario = LumberScenario::named("lumber/unoccluded/lateral-walk").unwrap();
    let names = robot.joint_names();
    let at = |name: &str| names.iter().position(|n| *n == name).unwrap();
    for t in [0.0f32, 0.7, 1.9, 3.3] {
        let (base, q) = scenario.state_at(&robot, t);
        let gait = (std::f32::consts::TAU * 1.2 * t).sin();
        let u = t / 4.0;
        assert!((base.translation - Vec3::new(-0.9 + 1.8 * u, 0.05, 2.8)).length() < 1e-5);
        assert!((q[at("left-hip-pitch")] + 0.3 * gait).abs() < 1e-6);
        assert!((q[at("right-knee")] - 0.3 * (0.5 - 0.5 * gait).max(0.0)).abs() < 1e-6);
        assert_eq!(q[at("left-hip-roll")], 0.0);
        assert_eq!(q[at("left-elbow")], 0.0);
    }
}

#[test]
fn a_robot_has_its_own_potentials_cache_and_fingerprint() {
    use beliefscope::robot::LinkPoint;
    use beliefscope::run::RunSpec;
    let spec = RunSpec {
        robot: Some(ARM.into()),
        point: LinkPoint::Joint,
        ..RunSpec::default()
    };
    assert_eq!(
        spec.potentials_path(),
        Path::new("potentials/arm7-lumber-train-joint.json")
    );
    let centres = RunSpec {
        point: LinkPoint::Centre,
        ..spec.clone()
    };
    assert_eq!(
        centres.potentials_path(),
        Path::new("potentials/arm7-lumber-train.json")
    );
    assert_eq!(
        RunSpec::default().potentials_path(),
        Path::new(RunSpec::DEFAULT_POTENTIALS)
    );
    // The same file, the same fingerprint; an edited limit, another.
    assert_eq!(arm().fingerprint(), arm().fingerprint());
    let text = std::fs::read_to_string(ARM).unwrap();
    let edited = text.replace(r#"lower="0.2" upper="2.2""#, r#"lower="0.3" upper="2.2""#);
    assert_ne!(edited, text);
    let other =
        Robot::from_urdf_str(&edited, Path::new("tests/robots"), Path::new("e.urdf")).unwrap();
    assert_eq!(other.link_names(), arm().link_names());
    assert_ne!(other.fingerprint(), arm().fingerprint());
    // Continuous joints have no limits.
    let wrist = arm()
        .movable_joints()
        .into_iter()
        .find(|j| j.name == "wrist_roll")
        .cloned();
    let wrist = wrist.unwrap();
    assert!(wrist.lower == f32::NEG_INFINITY && wrist.upper == f32::INFINITY);
}

#[test]
fn the_generated_arm_stands_in_view_among_the_occluders() {
    let robot = arm();
    let n = robot.links.len() as u16;
    let scenario = LumberScenario::named("lumber/unoccluded/torso-arms").unwrap();
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    for k in [0, 30] {
        let frame = seq.frame(k).unwrap();
        let labels = frame.labels.as_ref().unwrap();
        let mut counts = vec![0usize; n as usize + 1];
        for &l in &labels.labels {
            assert!(l <= n, "label {l} of a 9-link robot");
            counts[l as usize] += 1;
        }
        // The links big enough to see at 2.8 m (all but the 5 cm flange, which the
        // wrist and gripper may hide) are each seen.
        let seen = counts[1..].iter().filter(|&&c| c >= 5).count();
        assert!(seen >= 8, "frame {k}: pixels per link {counts:?}");
        // Its middle is near the image's centre, as the humanoid's torso is.
        let (poses, _) = seq.labels(k).unwrap();
        let centres = robot.link_centres(&poses);
        let middle = centres.iter().copied().sum::<Vec3>() / centres.len() as f32;
        assert!(middle.x.abs() < 0.3 && middle.y.abs() < 0.4, "{middle}");
    }
}

/// The link poses of frame `stem` of a LUMBER folder, read as the layout says (row-major
/// 4×4 matrices by link name), independently of the library's reader.
fn label_poses(dir: &Path, stem: &str, robot: &Robot) -> Vec<Pose> {
    let text = std::fs::read_to_string(dir.join("pose").join(format!("{stem}.json"))).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    robot
        .links
        .iter()
        .map(|l| {
            let rows = &json["links"][&l.name];
            let at = |r: usize, c: usize| rows[r][c].as_f64().unwrap() as f32;
            let rotation = Mat3::from_cols(
                Vec3::new(at(0, 0), at(1, 0), at(2, 0)),
                Vec3::new(at(0, 1), at(1, 1), at(2, 1)),
                Vec3::new(at(0, 2), at(1, 2), at(2, 2)),
            );
            Pose::new(
                Quat::from_mat3(&rotation).normalize(),
                Vec3::new(at(0, 3), at(1, 3), at(2, 3)),
            )
        })
        .collect()
}

#[test]
fn the_arm_is_generated_learnt_tracked_and_evaluated() {
    let robot = arm();
    let dir = scratch("second-robot");
    let frames = 30;
    let (ok, out, err) = beliefscope(&[
        "synth",
        "lumber/unoccluded/torso-arms",
        "--robot",
        ARM,
        "--frames",
        &frames.to_string(),
        "--format",
        "lumber",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("wrote 30 frames"), "{out}");
    let seq_dir = dir.join("unoccluded").join("torso-arms");
    let first = label_poses(&seq_dir, "000", &robot);
    assert_eq!(first.len(), 9);

    // Tracked: the potentials are learnt for the arm (a run of the humanoid would not
    // find its links in this folder).
    let potentials = dir.join("arm-potentials.json");
    let pot = potentials.to_str().unwrap();
    let metrics = dir.join("m.json");
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        seq_dir.to_str().unwrap(),
        "--robot",
        ARM,
        "--particles",
        "100",
        "--potentials",
        pot,
        "--metrics",
        metrics.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("generated with arm7 (9 links)"),
        "the potentials are learnt for the arm: {out}"
    );
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&potentials).unwrap()).unwrap();
    assert_eq!(model["links"].as_array().unwrap().len(), 9);
    assert_eq!(model["edges"].as_array().unwrap().len(), 8);

    // The truth at each frame, from the label files. Once settled (from frame 10) WAGER's
    // estimates are within 20 cm on average and less than half as far off as the first
    // frame's truth held still; DNBP reports an error per link (it is less accurate here,
    // as on the humanoid: 0.16 m against 0.35 m at 100 particles over the whole 60 frames).
    let truth: Vec<Vec<Vec3>> = (0..frames)
        .map(|k| robot.link_centres(&label_poses(&seq_dir, &format!("{k:03}"), &robot)))
        .collect();
    let settled = 10..frames;
    let still: f64 = settled
        .clone()
        .flat_map(|k| {
            truth[k]
                .iter()
                .zip(&truth[0])
                .map(|(a, b)| f64::from(a.distance(*b)))
        })
        .sum::<f64>()
        / (settled.len() * 9) as f64;
    for tracker in ["dnbp", "wager"] {
        let path = dir.join(format!("m-{tracker}.json"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let reported = json["frames"].as_array().unwrap();
        assert_eq!(reported.len(), frames);
        let mut sum = 0.0;
        for k in settled.clone() {
            // `[link, metres]` per link, in the robot's order.
            let errors = reported[k]["link_errors_m"].as_array().unwrap();
            let names: Vec<&str> = errors.iter().map(|e| e[0].as_str().unwrap()).collect();
            assert_eq!(names, robot.link_names());
            sum += errors.iter().map(|e| e[1].as_f64().unwrap()).sum::<f64>();
        }
        let mean = sum / (settled.len() * 9) as f64;
        eprintln!("{tracker}: mean error {mean:.3} m once settled, {still:.3} m held still");
        assert!(mean.is_finite());
        if tracker == "wager" {
            assert!(
                mean < 0.2 && mean < 0.5 * still,
                "{tracker}: mean error {mean:.3} m once settled, against {still:.3} m for the first frame held still"
            );
        }
    }

    // A cache of the same link names for an edited robot is learnt again.
    let mut cache: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&potentials).unwrap()).unwrap();
    assert_eq!(cache["robot"], arm().fingerprint().as_str());
    cache["robot"] = "arm7:0000000000000000".into();
    std::fs::write(&potentials, cache.to_string()).unwrap();
    let one_frame = [
        "run",
        "--sequence",
        seq_dir.to_str().unwrap(),
        "--robot",
        ARM,
        "--frames",
        "1",
        "--particles",
        "10",
        "--potentials",
        pot,
    ];
    let (ok, out, err) = beliefscope(&one_frame);
    assert!(ok, "{err}");
    assert!(out.contains("learnt the pairwise potentials"), "{out}");
    let (ok, out, err) = beliefscope(&one_frame);
    assert!(ok, "{err}");
    assert!(!out.contains("learnt"), "{out}");

    // Without --robot the folder is another robot's, and says so.
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        seq_dir.to_str().unwrap(),
        "--frames",
        "1",
    ]);
    assert!(!ok);
    assert!(
        err.contains("another robot") && err.contains("--robot"),
        "{err}"
    );

    // A robot does not apply to one object's 6D tracking.
    let (ok, _, err) = beliefscope(&["run", "--sequence", "analytic:flip", "--robot", ARM]);
    assert!(!ok);
    assert!(err.contains("applies to articulated sequences"), "{err}");

    // Evaluated: the built-in test setups generated with the arm, with the same cache.
    let eval_dir = dir.join("eval");
    let (ok, out, err) = beliefscope(&[
        "eval",
        "--sequences",
        "builtin:lumber/whiteboard-wide/lateral-walk",
        "--robot",
        ARM,
        "--trackers",
        "dnbp,wager",
        "--seeds",
        "1",
        "--frames",
        "3",
        "--particles",
        "15",
        "--potentials",
        pot,
        "--out",
        eval_dir.to_str().unwrap(),
    ]);
    assert!(ok, "{err}\n{out}");
    assert!(
        !out.contains("learnt"),
        "the eval reads the run's cache: {out}"
    );
    let results = std::fs::read_to_string(eval_dir.join("results.csv")).unwrap();
    for tracker in ["dnbp", "wager"] {
        assert!(
            results.lines().any(|l| l.contains(&format!(",{tracker},"))),
            "{results}"
        );
    }
    let job: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(eval_dir.join("jobs").join("000000.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(job["run"]["robot"], ARM, "{job}");
    let errors = job["robot"]["frames"][0]["link_errors_m"]
        .as_array()
        .unwrap();
    let names: Vec<&str> = errors.iter().map(|e| e[0].as_str().unwrap()).collect();
    assert_eq!(names, robot.link_names(), "{job}");
    let _ = std::fs::remove_dir_all(dir);
}

/// The arm learns its own three-head unary (`train --kind dnbp-unary --robot`, a few
/// steps of a small network on `builtin:lumber-train` generated with the arm) and tracks
/// with it; the humanoid's shipped unary is refused for the arm with the command to train
/// one.
#[test]
fn the_arm_learns_its_own_unary_and_tracks_with_it() {
    let dir = scratch("second-robot-unary");
    let weights = dir.join("arm-unary.bsw");
    let (ok, out, err) = beliefscope(&[
        "train",
        "--kind",
        "dnbp-unary",
        "--robot",
        ARM,
        "--steps",
        "40",
        "--crop-px",
        "8",
        "--validate-every",
        "20",
        "--validation-frames",
        "2",
        "--out",
        weights.to_str().unwrap(),
    ]);
    assert!(ok, "{err}\n{out}");
    assert!(out.contains("step     40/40"), "{out}");
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("arm-unary.json")).unwrap())
            .unwrap();
    assert_eq!(card["robot"], "arm7", "{card}");
    assert_eq!(card["spec"]["architecture"]["links"], 9, "{card}");
    assert_eq!(card["robot_fingerprint"], arm().fingerprint().as_str());
    let potentials = dir.join("arm-potentials.json");
    let metrics = dir.join("m.json");
    let unary = format!("learned:{}", weights.display());
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/unoccluded/torso-arms",
        "--robot",
        ARM,
        "--unary",
        &unary,
        "--frames",
        "3",
        "--particles",
        "20",
        "--potentials",
        potentials.to_str().unwrap(),
        "--metrics",
        metrics.to_str().unwrap(),
    ]);
    assert!(ok, "{err}\n{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("m-wager.json")).unwrap()).unwrap();
    assert_eq!(json["frames"].as_array().unwrap().len(), 3);
    // The humanoid's unary on the arm.
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/unoccluded/torso-arms",
        "--robot",
        ARM,
        "--unary",
        "learned",
        "--frames",
        "1",
        "--potentials",
        potentials.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(err.contains("train --kind dnbp-unary --robot"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}
