//! Labelling recorded sequences (ch. 4.5) on generated recordings whose truth is known:
//! the simulated EKF drifts, the three pipelines have the shape §4.5.2 describes, labels
//! written are read back by the LUMBER reader, a saved session replays to the same labels,
//! and bad recordings give errors that name the file or the frame.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::{Path, PathBuf};

use beliefscope::dataset::lumber::{LumberScenario, LumberSequence, LumberSynthSequence};
use beliefscope::dataset::recorded::{
    ClickFile, EkfDrift, RecordedSequence, write_recorded_sequence,
};
use beliefscope::label::{
    LabelError, LabelErrors, LabelParams, LabelSession, Pipeline, label_errors, label_sequence,
    register_frame, write_labels,
};
use beliefscope::robot::{Robot, humanoid};

/// Writes `lumber/<setup>/<motion>` as a recording of `frames` frames, its EKF drifting
/// with seed `seed`.
fn recording(setup: &str, motion: &str, frames: usize, seed: u64, tag: &str) -> PathBuf {
    let dir = common::scratch(&format!("label-{tag}"));
    let mut scenario = LumberScenario::named(&format!("lumber/{setup}/{motion}")).unwrap();
    scenario.frames = frames;
    scenario.seed = seed;
    let seq = LumberSynthSequence::new(scenario, humanoid().unwrap());
    let drift = EkfDrift {
        seed,
        ..EkfDrift::default()
    };
    assert_eq!(
        write_recorded_sequence(&dir, &seq, frames, &drift).unwrap(),
        frames
    );
    dir
}

fn clicks(dir: &Path) -> ClickFile {
    serde_json::from_str(&std::fs::read_to_string(dir.join("pairs.json")).unwrap()).unwrap()
}

fn joints(seq: &RecordedSequence, robot: &Robot) -> Vec<Vec<f32>> {
    (0..seq.len())
        .map(|k| seq.joints(k, robot).unwrap())
        .collect()
}

/// Each pipeline's errors against the truth.
fn compare(dir: &Path, params: &LabelParams) -> Vec<(Pipeline, LabelErrors, usize)> {
    let robot = humanoid().unwrap();
    let seq = RecordedSequence::open(dir).unwrap();
    let truth = seq.truth().unwrap().unwrap();
    let registration = register_frame(&seq, &robot, &clicks(dir), params).unwrap();
    let q = joints(&seq, &robot);
    Pipeline::ALL
        .iter()
        .map(|&pipeline| {
            let params = LabelParams {
                pipeline,
                ..params.clone()
            };
            let run = label_sequence(&seq, &robot, &registration, &params).unwrap();
            let dropped = run.keyframes.iter().filter(|k| !k.kept).count();
            (
                pipeline,
                label_errors(&robot, &q, &run.camera_from_base, &truth).unwrap(),
                dropped,
            )
        })
        .collect()
}

#[test]
fn the_simulated_ekf_is_synced_to_the_nearest_sample_and_drifts() {
    let dir = recording("unoccluded", "lateral-walk", 30, 3, "ekf");
    let seq = RecordedSequence::open(&dir).unwrap();
    let truth = seq.truth().unwrap().unwrap();
    assert_eq!(seq.len(), 30);
    // The EKF's pose mapped into the camera by the true frame-0 pose: its error against
    // the truth grows over the sequence (drift), from nothing at the start.
    let camera_from_ekf = truth[0].compose(&seq.ekf_from_base(0).unwrap().inverse());
    let error = |k: usize| {
        camera_from_ekf
            .compose(&seq.ekf_from_base(k).unwrap())
            .translation_distance_to(&truth[k])
    };
    let (start, middle, end) = (error(0), error(15), error(29));
    eprintln!("EKF drift: {start:.4} m, {middle:.4} m, {end:.4} m");
    assert!(start < 0.002, "{start}");
    assert!(middle > 0.01 && end > middle, "{middle} then {end}");
    // Samples come every 10 ms from 3 ms: frame 1 (t = 66.7 ms) takes the 63 ms sample,
    // which is the true pose there carried by the drift, not frame 1's own.
    // The rows read here, independently of the reader: (time, x).
    let text = std::fs::read_to_string(dir.join("ekf.csv")).unwrap();
    let rows: Vec<(f64, f32)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[0].parse().unwrap(), v[1].parse().unwrap())
        })
        .collect();
    let t1 = 1.0 / seq.fps();
    let nearest = rows
        .iter()
        .min_by(|a, b| (a.0 - t1).abs().total_cmp(&(b.0 - t1).abs()))
        .unwrap();
    assert!((nearest.0 - 0.063).abs() < 1e-9, "{nearest:?}");
    // The reader gives frame 1 that row's pose, not its neighbours' (the robot walks
    // sideways, so x differs from row to row).
    let x1 = seq.ekf_from_base(1).unwrap().translation.x;
    assert_eq!(x1, nearest.1);
    for neighbour in rows
        .iter()
        .filter(|r| (r.0 - nearest.0).abs() > 1e-9 && (r.0 - t1).abs() < 0.02)
    {
        assert_ne!(x1, neighbour.1, "frame 1 took the row at {} s", neighbour.0);
    }
}

#[test]
fn the_pipelines_have_the_shape_of_section_4_5_2() {
    // Over three drifts and two setups: the EKF alone is smooth but drifts, ICP alone
    // follows the depth but jitters, and their combination has lower error than the EKF
    // and lower jitter than ICP.
    let params = LabelParams::default();
    for (setup, motion) in [("unoccluded", "lateral-walk"), ("pole", "lateral-walk")] {
        for seed in [1, 2, 3] {
            let dir = recording(setup, motion, 60, seed, &format!("shape-{setup}-{seed}"));
            let results = compare(&dir, &params);
            for (p, e, dropped) in &results {
                eprintln!(
                    "{setup}/{motion} seed {seed} {:<8} mean {:.1} cm, p95 {:.1} cm, jitter {:.2} mm, {dropped} keyframes dropped",
                    p.name(),
                    e.mean_m * 100.0,
                    e.p95_m * 100.0,
                    e.jitter_m * 1000.0
                );
            }
            let [(_, icp, _), (_, ekf, _), (_, both, _)] = &results[..] else {
                unreachable!()
            };
            assert!(
                both.mean_m < ekf.mean_m,
                "{setup} {seed}: icp+ekf {both:?} vs ekf {ekf:?}"
            );
            assert!(
                both.jitter_m < icp.jitter_m,
                "{setup} {seed}: icp+ekf {both:?} vs icp {icp:?}"
            );
            std::fs::remove_dir_all(&dir).ok();
        }
    }
}

#[test]
fn labels_written_are_read_back_and_a_session_replays_them() {
    let dir = recording("pole", "turning", 12, 5, "write");
    let robot = humanoid().unwrap();
    let seq = RecordedSequence::open(&dir).unwrap();
    let session = LabelSession {
        clicks: clicks(&dir),
        params: LabelParams {
            keyframe_interval: 5,
            rejected_keyframes: vec![5],
            ..LabelParams::default()
        },
    };
    let registration = register_frame(&seq, &robot, &session.clicks, &session.params).unwrap();
    let run = label_sequence(&seq, &robot, &registration, &session.params).unwrap();
    let frames: Vec<usize> = run.keyframes.iter().map(|k| k.frame).collect();
    assert_eq!(frames, vec![0, 5, 10, 11]);
    assert!(!run.keyframes[1].kept, "{:?}", run.keyframes[1]);
    assert_eq!(run.keyframes[1].why, "rejected by the labeller");
    let out = dir.join("labels");
    assert_eq!(write_labels(&out, &seq, &robot, &run).unwrap(), 12);
    let back = LumberSequence::open(&out, &robot, seq.camera(), seq.fps()).unwrap();
    for k in [0, 7, 11] {
        let q = seq.joints(k, &robot).unwrap();
        let expected = robot
            .forward_kinematics(&run.camera_from_base[k], &q)
            .unwrap();
        let read = back.link_poses(k).unwrap();
        assert_eq!(read.len(), robot.links.len());
        for (link, pose) in robot.links.iter().zip(&expected) {
            let got = read.iter().find(|p| p.object == link.name).unwrap();
            assert!(
                got.camera_from_object.translation_distance_to(pose) < 1e-5
                    && got.camera_from_object.rotation_angle_to(pose) < 1e-4,
                "frame {k} {}: {:?} vs {pose:?}",
                link.name,
                got.camera_from_object
            );
        }
        // The segmentation: the torso's pixels are where the labels put it.
        let frame = beliefscope::dataset::Sequence::frame(&back, k).unwrap();
        let labels = frame.labels.unwrap();
        let torso = labels.labels.iter().filter(|&&l| l == 1).count();
        assert!(torso > 200, "frame {k}: {torso} torso pixels");
    }
    // The session, saved and read again, replays to the same poses bit for bit.
    let text = serde_json::to_string(&session).unwrap();
    let again: LabelSession = serde_json::from_str(&text).unwrap();
    let registration2 = register_frame(&seq, &robot, &again.clicks, &again.params).unwrap();
    let run2 = label_sequence(&seq, &robot, &registration2, &again.params).unwrap();
    // (Debug, as the runs hold NaN residuals for frames without ICP.)
    assert_eq!(format!("{run:?}"), format!("{run2:?}"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_recordings_name_the_file_or_the_frame() {
    let dir = recording("unoccluded", "torso-arms", 4, 2, "bad");
    let robot = humanoid().unwrap();
    let params = LabelParams::default();
    // Fewer than three clicks.
    let seq = RecordedSequence::open(&dir).unwrap();
    let mut two = clicks(&dir);
    two.pairs.truncate(2);
    let e = register_frame(&seq, &robot, &two, &params).unwrap_err();
    assert!(e.to_string().contains("2 point pairs given"), "{e}");
    // A joint missing from a joint file.
    let path = dir.join("joints").join("002.json");
    let good = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, good.replace("\"left-knee\"", "\"left-knee-typo\"")).unwrap();
    let e = seq.joints(2, &robot).unwrap_err().to_string();
    assert!(e.contains("002.json") && e.contains("`left-knee`"), "{e}");
    // A missing joint file: the error names it, and labelling stops there.
    std::fs::remove_file(&path).unwrap();
    let registration = register_frame(&seq, &robot, &clicks(&dir), &params).unwrap();
    let run = label_sequence(
        &seq,
        &robot,
        &registration,
        &LabelParams {
            pipeline: Pipeline::Ekf,
            ..params.clone()
        },
    )
    .unwrap();
    let e = write_labels(&dir.join("out"), &seq, &robot, &run).unwrap_err();
    assert!(e.to_string().contains("002.json"), "{e}");
    std::fs::write(&path, good).unwrap();
    // An EKF that stops early: the frame without a sample is named.
    let ekf = dir.join("ekf.csv");
    let text = std::fs::read_to_string(&ekf).unwrap();
    let short: Vec<&str> = text.lines().take(15).collect();
    std::fs::write(&ekf, short.join("\n")).unwrap();
    let seq = RecordedSequence::open(&dir).unwrap();
    let e = seq.ekf_from_base(3).unwrap_err().to_string();
    assert!(e.contains("ekf.csv") && e.contains("frame 3"), "{e}");
    // A corrupt EKF line.
    std::fs::write(&ekf, "time_s,x,y,z,qx,qy,qz,qw\n0.0,1,2,3,0,0,0\n").unwrap();
    let e = RecordedSequence::open(&dir).unwrap_err().to_string();
    assert!(e.contains("ekf.csv") && e.contains("line 2"), "{e}");
    std::fs::write(&ekf, text).unwrap();
    // A registration with a click where there is no depth.
    let mut sky = clicks(&dir);
    sky.pairs[0].frame_m = None;
    sky.pairs[0].frame_px = Some([10_000.0, 5.0]);
    match register_frame(&seq, &robot, &sky, &params) {
        Err(LabelError::Params(m)) => assert!(m.contains("no depth at pixel"), "{m}"),
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_label_command_writes_labels_and_replays_its_session() {
    let dir = recording("pole", "forward-backward", 8, 4, "cli");
    let out = dir.join("out");
    let (ok, stdout, stderr) = common::beliefscope(&[
        "label",
        dir.to_str().unwrap(),
        "--keyframe-interval",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(stdout.contains("registered frame 0"), "{stdout}");
    assert!(stdout.contains("icp+ekf keyframe    4"), "{stdout}");
    assert!(stdout.contains("mean_cm"), "{stdout}");
    let replayed = dir.join("replayed");
    let (ok, stdout2, stderr) = common::beliefscope(&[
        "label",
        dir.to_str().unwrap(),
        "--session",
        out.join("session.json").to_str().unwrap(),
        "--out",
        replayed.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout2}\n{stderr}");
    for k in 0..8 {
        let name = format!("pose/{k:03}.json");
        assert_eq!(
            std::fs::read_to_string(out.join(&name)).unwrap(),
            std::fs::read_to_string(replayed.join(&name)).unwrap(),
            "{name}"
        );
    }
    // A missing clicks file is named.
    let (ok, _, stderr) = common::beliefscope(&[
        "label",
        dir.to_str().unwrap(),
        "--pairs",
        dir.join("nope.json").to_str().unwrap(),
    ]);
    assert!(!ok && stderr.contains("nope.json"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn registering_only_the_visible_side_keeps_the_pole_from_pulling() {
    // Behind the pole the rendered robot has parts the frame cannot show; matched to
    // whatever is near them they pull the registration off (3 cm here), left out they
    // do not (§4.5.1: the model cloud must be the side the camera sees).
    let dir = recording("pole", "forward-backward", 1, 5, "visible");
    let robot = humanoid().unwrap();
    let seq = RecordedSequence::open(&dir).unwrap();
    let truth = seq.truth().unwrap().unwrap()[0];
    let error = |visible_only: bool| {
        let params = LabelParams {
            visible_only,
            ..LabelParams::default()
        };
        register_frame(&seq, &robot, &clicks(&dir), &params)
            .unwrap()
            .camera_from_base()
            .translation_distance_to(&truth)
    };
    let (visible, all) = (error(true), error(false));
    eprintln!(
        "visible side {:.1} mm, whole robot {:.1} mm",
        visible * 1e3,
        all * 1e3
    );
    assert!(visible < 0.005, "{visible}");
    assert!(all > 3.0 * visible && all > 0.01, "{all} vs {visible}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn label_errors_are_measured_at_the_joint_locations() {
    // Independently of the pipelines: a constant camera-frame offset moves every link's
    // origin by that offset (mean = p95 = max = its length, no jitter); a jump on one
    // frame shows in the jitter and the maximum.
    let robot = humanoid().unwrap();
    let q = vec![vec![0.1f32; robot.dof()]; 6];
    let truth: Vec<beliefscope::Pose> = (0..6)
        .map(|k| {
            beliefscope::Pose::new(
                glam::Quat::from_rotation_y(0.1 * k as f32),
                glam::Vec3::new(0.1 * k as f32, 0.0, 2.5),
            )
        })
        .collect();
    let offset = beliefscope::Pose::from_translation(glam::Vec3::new(0.03, -0.04, 0.0));
    let shifted: Vec<_> = truth.iter().map(|t| offset.compose(t)).collect();
    let e = label_errors(&robot, &q, &shifted, &truth).unwrap();
    for v in [e.mean_m, e.p95_m, e.max_m] {
        assert!((v - 0.05).abs() < 1e-5, "{e:?}");
    }
    assert!(e.jitter_m < 1e-5, "{e:?}");
    let mut jumped = truth.clone();
    jumped[3] =
        beliefscope::Pose::from_translation(glam::Vec3::new(0.0, 0.02, 0.0)).compose(&truth[3]);
    let e = label_errors(&robot, &q, &jumped, &truth).unwrap();
    assert!((e.max_m - 0.02).abs() < 1e-5, "{e:?}");
    // The second differences around frame 3: 2, 4 and 2 cm over 4 frames' worth.
    assert!((e.jitter_m - 0.08 / 4.0).abs() < 1e-5, "{e:?}");
    assert!(label_errors(&robot, &q[..5], &jumped, &truth).is_err());
}
