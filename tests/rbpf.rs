//! The PoseRBPF-style baseline: it finds and follows the object's pose from the detection
//! box on a built-in sequence and on the real YCB-Video frames, deterministically, and
//! says clearly when a frame has no depth or no detection.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::YcbVideoScene;
use beliefscope::eval::ModelPoints;
use beliefscope::filter::{RbpfParams, RbpfTracker};
use beliefscope::mesh::{load_obj, load_xyz};

fn params(particles: usize) -> RbpfParams {
    RbpfParams {
        particles,
        ..RbpfParams::default()
    }
}

#[test]
fn it_tracks_a_built_in_object_from_the_detection_box() {
    let sequence = SynthSequence::new(SynthScenario::named("banana-flip").unwrap()).unwrap();
    let mesh = sequence.mesh("banana").unwrap().clone();
    let points = ModelPoints::new(mesh.positions.clone());
    let mut tracker = RbpfTracker::new("rbpf", "banana", &mesh, params(30), 1);
    assert_eq!(tracker.bins(), 80 * 12);
    let mut errors = Vec::new();
    // The banana is half hidden for the first frames; it is found once the board passes.
    for i in 0..24 {
        let frame = sequence.frame(i).unwrap();
        let report = tracker.step(&frame).unwrap();
        assert_eq!(report.particles.len(), 30);
        assert!((report.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let truth = frame.ground_truth("banana").unwrap();
        errors.push(points.add_s(&report.estimate, truth));
    }
    let late: f64 = errors[20..].iter().sum::<f64>() / 4.0;
    assert!(
        late < 0.015,
        "ADD-S over the last frames {late} m: {errors:?}"
    );
    assert!(errors[0] > late, "{errors:?}");
}

#[test]
fn the_same_seed_gives_the_same_reports_and_missing_inputs_are_errors() {
    let sequence = SynthSequence::new(SynthScenario::named("occluded-mug").unwrap()).unwrap();
    let mesh = sequence.mesh("mug").unwrap().clone();
    let run = |seed| {
        let mut t = RbpfTracker::new(
            "rbpf++",
            "mug",
            &mesh,
            RbpfParams {
                reinvigorate: 0.5,
                ..params(20)
            },
            seed,
        );
        (0..3)
            .map(|i| {
                t.step(&sequence.frame(i).unwrap())
                    .unwrap()
                    .without_timings()
            })
            .collect::<Vec<_>>()
    };
    let a = run(4);
    assert_eq!(a, run(4));
    assert_ne!(a, run(5));
    // Half the set redrawn from the box after the first frame.
    assert_eq!(a[1].from_candidates, 10);

    let mut frame = sequence.frame(0).unwrap();
    frame.depth = None;
    let mut t = RbpfTracker::new("rbpf", "mug", &mesh, params(10), 0);
    let e = t.step(&frame).unwrap_err().to_string();
    assert!(e.contains("needs a depth image"), "{e}");
    let mut frame = sequence.frame(0).unwrap();
    frame.detections.clear();
    let e = t.step(&frame).unwrap_err().to_string();
    assert!(e.contains("no detection box"), "{e}");
}

#[test]
fn on_the_real_sugar_box_it_is_under_two_centimetres_within_twenty_frames() {
    let Some(dir) = common::shared_path("data/ycbv/scenes/0049") else {
        return;
    };
    let scene = YcbVideoScene::open(&dir, None).unwrap();
    let object = "004_sugar_box";
    let model = scene.model_dir(object);
    let mesh = load_obj(&model.join("textured_simple.obj")).unwrap();
    let points = ModelPoints::new(load_xyz(&model.join("points.xyz")).unwrap());
    let mut tracker = RbpfTracker::new("rbpf", object, &mesh, params(50), 0);
    let errors: Vec<f64> = (0..scene.len().min(20))
        .map(|i| {
            let frame = scene.frame(i).unwrap();
            let report = tracker.step(&frame).unwrap();
            points.add_s(&report.estimate, frame.ground_truth(object).unwrap())
        })
        .collect();
    let last = *errors.last().unwrap();
    assert!(last < 0.02, "final ADD-S {last} m: {errors:?}");
}

#[test]
fn it_never_reads_the_ground_truth() {
    let sequence = SynthSequence::new(SynthScenario::named("can-pole").unwrap()).unwrap();
    let object = sequence.objects()[0].name.clone();
    let mesh = sequence.mesh(&object).unwrap().clone();
    let mut with = RbpfTracker::new("rbpf", &object, &mesh, params(15), 2);
    let mut without = RbpfTracker::new("rbpf", &object, &mesh, params(15), 2);
    for i in 0..3 {
        let frame = sequence.frame(i).unwrap();
        let mut blind = frame.clone();
        blind.ground_truth.clear();
        assert_eq!(
            with.step(&frame).unwrap().without_timings(),
            without.step(&blind).unwrap().without_timings()
        );
    }
}

#[test]
fn codebook_candidates_concentrate_near_the_true_rotation() {
    // The mug and the banana (a box seen face-on, or a can or a bowl, match many
    // rotations equally well: the codebook has nothing to prefer there).
    for name in ["bench-02", "bench-04"] {
        codebook_near_truth(name);
    }
}

fn codebook_near_truth(name: &str) {
    use beliefscope::filter::{
        BoxCandidate, BoxCandidateParams, CandidateDistribution, CodebookCandidate, FilterRng,
    };
    use rand::SeedableRng;
    let sequence = SynthSequence::new(SynthScenario::named(name).unwrap()).unwrap();
    let object = sequence.objects()[0].name.clone();
    let mesh = sequence.mesh(&object).unwrap().clone();
    let frame = sequence.frame(0).unwrap();
    let truth = *frame.ground_truth(&object).unwrap();
    let codebook = CodebookCandidate::new(
        &object,
        &mesh,
        BoxCandidateParams::default(),
        &RbpfParams::default(),
    );
    let uniform = BoxCandidate {
        object: object.clone(),
        params: BoxCandidateParams::default(),
    };
    // Count a draw as near when it or a half-turn about an axis is within 30° (the
    // banana looks alike flipped).
    let near = |c: &dyn CandidateDistribution| {
        let mut out = Vec::new();
        c.sample(&frame, 400, &mut FilterRng::seed_from_u64(3), &mut out);
        assert_eq!(out.len(), 400);
        let flips = [
            glam::Quat::IDENTITY,
            glam::Quat::from_rotation_x(std::f32::consts::PI),
            glam::Quat::from_rotation_y(std::f32::consts::PI),
            glam::Quat::from_rotation_z(std::f32::consts::PI),
        ];
        out.iter()
            .filter(|p| {
                flips.iter().any(|f| {
                    p.camera_from_object
                        .rotation
                        .angle_between(truth.rotation * *f)
                        < 0.52
                })
            })
            .count()
    };
    let (from_codebook, from_uniform) = (near(&codebook), near(&uniform));
    assert!(
        from_codebook > 4 * from_uniform.max(5),
        "{name}: codebook {from_codebook}/400 near the truth, uniform {from_uniform}/400"
    );
}

#[test]
fn without_depth_it_scores_by_colour() {
    use beliefscope::evidence::ColourModel;
    let scenario = SynthScenario::named("banana-flip").unwrap();
    let colour = scenario.objects[0].color;
    let sequence = SynthSequence::new(scenario).unwrap();
    let mesh = sequence.mesh("banana").unwrap().clone();
    let points = ModelPoints::new(mesh.positions.clone());
    let mut tracker = RbpfTracker::new("rbpf", "banana", &mesh, params(30), 1)
        .with_colours(ColourModel::from_material(&[colour]).unwrap());
    let mut errors = Vec::new();
    for i in 0..8 {
        let mut frame = sequence.frame(i).unwrap();
        frame.depth = None;
        let report = tracker.step(&frame).unwrap();
        errors.push(points.add_s(&report.estimate, frame.ground_truth("banana").unwrap()));
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(mean < 0.03, "ADD-S {errors:?}");
}

/// A sequence of the box held still at `camera_from_object`, nothing in the way,
/// seen by a wide camera (f = 400 px at 640×480), so that an object near the corner is
/// seen some 30° off the optical axis.
fn still_box(camera_from_object: beliefscope::geometry::Pose) -> SynthSequence {
    use beliefscope::dataset::synth::Trajectory;
    let mut scenario = SynthScenario::named("box-shelf").unwrap();
    scenario.camera = beliefscope::geometry::PinholeCamera {
        fx: 400.0,
        fy: 400.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    };
    scenario.occluders.clear();
    scenario.frames = 8;
    scenario.objects[0].trajectory = Trajectory::fixed(camera_from_object);
    SynthSequence::new(scenario).unwrap()
}

/// The rotation error of the estimate and of the highest-weight particle after 8 frames,
/// radians, up to the box's half-turns.
fn rotation_errors_after_eight_frames(
    camera_from_object: beliefscope::geometry::Pose,
    seed: u64,
) -> (f32, f32) {
    let sequence = still_box(camera_from_object);
    let mesh = sequence.mesh("box").unwrap().clone();
    // A grid of ≈ 12° (240 × 30 bins), fine next to the 32° of the ray.
    let grid = RbpfParams {
        viewpoints: 240,
        in_plane: 30,
        ..params(30)
    };
    let mut tracker = RbpfTracker::new("rbpf", "box", &mesh, grid, seed);
    let mut last = None;
    for i in 0..8 {
        last = Some(tracker.step(&sequence.frame(i).unwrap()).unwrap());
    }
    let report = last.unwrap();
    // The box looks alike turned half about an axis: count the nearest of the turns.
    let error = |q: glam::Quat| {
        [glam::Vec3::X, glam::Vec3::Y, glam::Vec3::Z]
            .iter()
            .map(|&axis| {
                let flip = glam::Quat::from_axis_angle(axis, std::f32::consts::PI);
                q.angle_between(camera_from_object.rotation * flip)
            })
            .fold(q.angle_between(camera_from_object.rotation), f32::min)
    };
    let best = report.particles[report.best_index]
        .camera_from_object
        .rotation;
    (error(report.estimate.rotation), error(best))
}

#[test]
fn off_axis_objects_get_the_rotation_of_their_viewing_ray() {
    use beliefscope::geometry::Pose;
    use glam::{Quat, Vec3};
    // On the optical axis, then near the image's corner with the same appearance: the
    // whole scene turned about the camera centre so that the axis points along the ray
    // through pixel (520, 390), 32° off the axis. The codebook sees the same crop in both,
    // so the rotation error must be the same; a bin's rotation used without the turn is
    // off by the ray's angle.
    let on_axis = Pose::new(
        Quat::from_rotation_x(-0.5) * Quat::from_rotation_z(0.2),
        Vec3::new(0.0, 0.0, 0.6),
    );
    let ray = Vec3::new(200.5 / 400.0, 150.5 / 400.0, 1.0).normalize_or_zero();
    let turn = Quat::from_rotation_arc(Vec3::Z, ray);
    let off_axis = Pose::new(turn * on_axis.rotation, ray * 0.6);
    assert!(turn.angle_between(Quat::IDENTITY) > 0.55);
    let (mut centre, mut corner) = ([0f32; 2], [0f32; 2]);
    let seeds = 4;
    for seed in 0..seeds {
        let (a, b) = rotation_errors_after_eight_frames(on_axis, seed);
        let (c, d) = rotation_errors_after_eight_frames(off_axis, seed);
        centre = [centre[0] + a.to_degrees(), centre[1] + b.to_degrees()];
        corner = [corner[0] + c.to_degrees(), corner[1] + d.to_degrees()];
    }
    let [centre, corner] = [centre, corner].map(|e| e.map(|x| x / seeds as f32));
    for (what, i) in [("estimate", 0), ("highest-weight particle", 1)] {
        assert!(
            centre[i] < 15.0 && corner[i] < 15.0 && corner[i] < centre[i] + 5.0,
            "mean rotation error of the {what} over {seeds} seeds: {:.1}° on the axis, {:.1}° near the corner",
            centre[i],
            corner[i]
        );
    }
}

#[test]
fn box_drawn_lineages_survive_the_next_redraw_at_the_expected_rate() {
    use beliefscope::filter::Origin;
    // PoseRBPF++ redraws k of n particles each frame. A particle resampled from frame t's
    // box draws must survive frame t+1's redraw with probability 1 − k/n, whatever its
    // slot; the number resampled from particle i is ⌊n·wᵢ⌋ or ⌈n·wᵢ⌉ (systematic).
    let sequence = SynthSequence::new(SynthScenario::named("occluded-mug").unwrap()).unwrap();
    let mesh = sequence.mesh("mug").unwrap().clone();
    let n = 40;
    let mut tracker = RbpfTracker::new(
        "rbpf++",
        "mug",
        &mesh,
        RbpfParams {
            reinvigorate: 0.5,
            ..params(n)
        },
        7,
    );
    let reports: Vec<_> = (0..24)
        .map(|i| tracker.step(&sequence.frame(i).unwrap()).unwrap())
        .collect();
    let (mut expected, mut survived) = (0.0, 0usize);
    for pair in reports[1..].windows(2) {
        let (before, after) = (&pair[0], &pair[1]);
        let drawn: Vec<usize> = (0..n)
            .filter(|&i| before.origins[i] == Origin::Candidate)
            .collect();
        assert_eq!(drawn.len(), n / 2);
        let redrawn = after.from_candidates as f64 / n as f64;
        expected += drawn
            .iter()
            .map(|&i| n as f64 * before.weights[i])
            .sum::<f64>()
            * (1.0 - redrawn);
        survived += after
            .origins
            .iter()
            .filter(|o| matches!(o, Origin::Belief { ancestor } if drawn.contains(&(*ancestor as usize))))
            .count();
    }
    // The box draws carry weight here (the mug is found from the box), so the count is
    // large enough to compare.
    assert!(expected > 30.0, "expected survivors {expected:.1}");
    let ratio = survived as f64 / expected;
    assert!(
        (0.8..1.25).contains(&ratio),
        "{survived} descendants of box draws survived against {expected:.3} expected"
    );
}
