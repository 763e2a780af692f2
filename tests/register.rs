//! Registration against generated LUMBER frames (§4.5.1): ICP brings the humanoid rendered
//! at a known wrong base pose back onto the frame's depth, the clicked-pairs alignment
//! gives a start ICP can refine, and the result does not depend on the thread count.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::Pose;
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
use beliefscope::register::{
    DepthCloud, IcpMetric, IcpParams, IcpTarget, align_pairs, icp, robot_surface_in_base,
};
use beliefscope::robot::humanoid;
use glam::{Quat, Vec3};

const FRAME: usize = 10;

fn sequence(setup: &str) -> LumberSynthSequence {
    let mut s = LumberScenario::named(&format!("lumber/{setup}/forward-backward")).unwrap();
    s.frames = FRAME + 1;
    LumberSynthSequence::new(s, humanoid().unwrap())
}

/// The frame's depth as the registration's target, and the true base pose and joints.
fn frame_target(seq: &LumberSynthSequence) -> (IcpTarget, Pose, Vec<f32>) {
    let frame = seq.frame(FRAME).unwrap();
    let depth = frame.depth.as_ref().unwrap();
    // The background wall (4.5 m) is left out, as a labeller crops to the robot's range.
    let cloud = DepthCloud::from_depth(&frame.camera, depth, 1, 4.0).unwrap();
    let t = (FRAME as f64 / seq.scenario().fps) as f32;
    let (camera_from_base, joints) = seq.scenario().state_at(seq.robot(), t);
    (IcpTarget::new(cloud).unwrap(), camera_from_base, joints)
}

fn pose_error(a: &Pose, b: &Pose) -> (f32, f32) {
    (
        (a.translation - b.translation).length(),
        a.rotation.angle_between(b.rotation).to_degrees(),
    )
}

/// 10° about a mostly vertical axis through the torso, and 4–5 cm aside.
fn offset() -> Pose {
    Pose::new(
        Quat::from_axis_angle(
            Vec3::new(0.3, 0.2, 1.0).normalize_or_zero(),
            10f32.to_radians(),
        ),
        Vec3::new(0.03, -0.02, 0.025),
    )
}

#[test]
fn icp_undoes_a_known_offset_of_the_rendered_robot() {
    for setup in ["unoccluded", "pole"] {
        let seq = sequence(setup);
        let (target, truth, joints) = frame_target(&seq);
        let camera = seq.scenario().camera;
        let guess = truth.compose(&offset());
        let (t0, r0) = pose_error(&guess, &truth);
        assert!(t0 > 0.03 && r0 > 9.0, "the start is {t0} m, {r0}° off");
        // The model side: what the renderer shows of the robot at the guess.
        let source = robot_surface_in_base(seq.robot(), &camera, &guess, &joints, 1).unwrap();
        assert!(source.len() > 1000, "{} model points", source.len());
        for metric in [IcpMetric::PointToPoint, IcpMetric::PointToPlane] {
            let params = IcpParams {
                metric,
                ..IcpParams::default()
            };
            let report = icp(&source.points_in_camera, &target, &guess, &params).unwrap();
            let (t, r) = pose_error(&report.target_from_source, &truth);
            eprintln!(
                "{setup} {metric:?}: {:.1} mm, {r:.2}° after {} iterations (converged {}), \
                 rmse {:.1} mm, fitness {:.2}",
                t * 1000.0,
                report.iterations,
                report.converged,
                report.rmse_m * 1000.0,
                report.fitness
            );
            // Measured on this frame: point-to-point ends 1.2 mm and 0.0° off in the open,
            // 10 mm and 1.4° behind the pole; point-to-plane 0.8 mm and 0.1°, and 2.7 mm and
            // 0.4° (with the cross-product normals of the two nearest neighbours it was
            // 7.5 mm and 1.0°, and 10 mm and 1.9°).
            let (max_m, max_deg) = match (setup, metric) {
                ("pole", IcpMetric::PointToPoint) => (0.015, 2.5),
                _ => (0.005, 0.5),
            };
            assert!(
                t < max_m && r < max_deg,
                "{setup} {metric:?}: {t} m, {r}° off"
            );
            if (setup, metric) == ("pole", IcpMetric::PointToPlane) {
                // Behind the pole the trimmed correspondence set switches back and forth
                // between a few states: the step never falls under the tolerance, and the
                // report says so, but the RMSE has settled.
                let history = &report.rmse_per_iteration_m;
                let tail = &history[history.len().saturating_sub(20)..];
                let (lo, hi) = tail
                    .iter()
                    .fold((f32::MAX, 0.0f32), |(lo, hi), &e| (lo.min(e), hi.max(e)));
                assert!(hi - lo < 1e-4, "{setup} {metric:?}: rmse {lo}..{hi} m");
            } else {
                assert!(report.converged, "{setup} {metric:?}: {report:?}");
            }
            let first = report.rmse_per_iteration_m[0];
            assert!(
                report.rmse_m < first,
                "{setup} {metric:?}: rmse did not fall"
            );
        }
    }
}

#[test]
fn clicked_pairs_give_a_start_that_icp_refines() {
    let seq = sequence("unoccluded");
    let (target, truth, joints) = frame_target(&seq);
    let robot = seq.robot();
    // Four "clicks": link origins (torso, both feet' links, one hand's) as the user would
    // mark them, in the model (base frame, from forward kinematics at the identity) and in
    // the frame (camera frame), each click off by up to 1.5 cm.
    let model = robot.forward_kinematics(&Pose::IDENTITY, &joints).unwrap();
    let seen = robot.forward_kinematics(&truth, &joints).unwrap();
    let n = robot.links.len();
    let picks = [0, n / 4, n / 2, 3 * n / 4, n - 1];
    let jitter = [
        Vec3::new(0.01, -0.005, 0.0),
        Vec3::new(-0.008, 0.01, 0.012),
        Vec3::new(0.0, 0.015, -0.01),
        Vec3::new(0.012, 0.0, 0.006),
        Vec3::new(-0.01, -0.01, -0.005),
    ];
    let source: Vec<Vec3> = picks.iter().map(|&k| model[k].translation).collect();
    let clicked: Vec<Vec3> = picks
        .iter()
        .zip(jitter)
        .map(|(&k, j)| seen[k].translation + j)
        .collect();
    let coarse = align_pairs(&source, &clicked).unwrap();
    let (t0, r0) = pose_error(&coarse, &truth);
    eprintln!("clicked pairs: {:.1} mm, {r0:.2}°", t0 * 1000.0);
    assert!(
        t0 < 0.05 && r0 < 5.0,
        "the clicks' alignment is {t0} m, {r0}° off"
    );
    let camera = seq.scenario().camera;
    let surface = robot_surface_in_base(robot, &camera, &coarse, &joints, 1).unwrap();
    let report = icp(
        &surface.points_in_camera,
        &target,
        &coarse,
        &IcpParams::default(),
    )
    .unwrap();
    let (t, r) = pose_error(&report.target_from_source, &truth);
    eprintln!("then ICP: {:.1} mm, {r:.2}°", t * 1000.0);
    assert!(t < 0.005 && r < 0.5, "after ICP {t} m, {r}° off");
    assert!(t < t0, "ICP did not improve on the clicks");
}

#[test]
fn the_registration_is_the_same_at_any_thread_count() {
    let seq = sequence("pole");
    let (target, truth, joints) = frame_target(&seq);
    let camera = seq.scenario().camera;
    let guess = truth.compose(&offset());
    let source = robot_surface_in_base(seq.robot(), &camera, &guess, &joints, 1).unwrap();
    let params = IcpParams {
        metric: IcpMetric::PointToPlane,
        ..IcpParams::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| icp(&source.points_in_camera, &target, &guess, &params).unwrap())
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one, two);
    assert_eq!(
        one.target_from_source
            .translation
            .to_array()
            .map(f32::to_bits),
        two.target_from_source
            .translation
            .to_array()
            .map(f32::to_bits)
    );
}
