//! The three pipelines of §4.5.2: from a registration to every frame's base pose.

use serde::{Deserialize, Serialize};

use super::{
    LabelError, LabelParams, Pipeline, Registration, frame_input, icp_at, overlay_agreement,
};
use crate::dataset::recorded::RecordedSequence;
use crate::geometry::Pose;
use crate::robot::Robot;

/// A keyframe of the `icp+ekf` pipeline: the EKF's prediction, ICP's refinement of it
/// and whether it was kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// The frame.
    pub frame: usize,
    /// `camera_from_ekf · ekf_from_base`: where the EKF puts the robot.
    pub predicted: Pose,
    /// ICP's `camera_from_base` from the prediction (the registration's on its frame);
    /// `None` when ICP failed.
    pub refined: Option<Pose>,
    /// ICP's RMSE, metres (NaN when it failed).
    pub rmse_m: f32,
    /// ICP's fitness.
    pub fitness: f32,
    /// The overlay check's agreement at the refined pose.
    pub overlay_agreement: f32,
    /// Whether its drift measurement is used.
    pub kept: bool,
    /// Why it was kept or dropped.
    pub why: String,
}

/// A labelling's result: a base pose per frame and how it was reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelRun {
    /// The pipeline that made it.
    pub pipeline: Pipeline,
    /// The registration it started from.
    pub registration: Registration,
    /// The EKF's frame in the camera's: the registration's pose composed with the
    /// inverse of the EKF's pose on the registered frame.
    pub camera_from_ekf: Pose,
    /// Every frame's `camera_from_base`.
    pub camera_from_base: Vec<Pose>,
    /// Per frame, ICP's RMSE where ICP ran on it (metres; NaN elsewhere or where it
    /// failed).
    pub icp_rmse_m: Vec<f32>,
    /// The keyframes (`icp+ekf` only).
    pub keyframes: Vec<Keyframe>,
    /// Frames where ICP failed (`icp`: the frame keeps the last frame's pose).
    pub icp_failures: Vec<usize>,
}

/// Labels every frame of `seq` with `params.pipeline`, from `registration`.
pub fn label_sequence(
    seq: &RecordedSequence,
    robot: &Robot,
    registration: &Registration,
    params: &LabelParams,
) -> Result<LabelRun, LabelError> {
    params.validate()?;
    let n = seq.len();
    let start = registration.frame;
    if start >= n {
        return Err(LabelError::Params(format!(
            "the registration is of frame {start}, but the sequence has {n} frames"
        )));
    }
    let registered = registration.camera_from_base();
    let camera_from_ekf = registered.compose(&seq.ekf_from_base(start)?.inverse());
    let mut run = LabelRun {
        pipeline: params.pipeline,
        registration: registration.clone(),
        camera_from_ekf,
        camera_from_base: vec![registered; n],
        icp_rmse_m: vec![f32::NAN; n],
        keyframes: Vec::new(),
        icp_failures: Vec::new(),
    };
    run.icp_rmse_m[start] = registration.icp.rmse_m;
    match params.pipeline {
        Pipeline::Ekf => {
            for k in 0..n {
                run.camera_from_base[k] = camera_from_ekf.compose(&seq.ekf_from_base(k)?);
            }
        }
        Pipeline::Icp => {
            // Forward from the registered frame, then backward from it.
            let order = (start + 1..n)
                .map(|k| (k, k - 1))
                .chain((0..start).rev().map(|k| (k, k + 1)));
            for (k, from) in order {
                let previous = run.camera_from_base[from];
                let input = frame_input(seq, robot, k, params)?;
                match icp_at(robot, &seq.camera(), &input, &previous, params, k) {
                    Ok(report) => {
                        run.camera_from_base[k] = report.target_from_source;
                        run.icp_rmse_m[k] = report.rmse_m;
                    }
                    Err(LabelError::Register { .. }) => {
                        run.camera_from_base[k] = previous;
                        run.icp_failures.push(k);
                    }
                    Err(e) => return Err(e),
                }
            }
            run.icp_failures.sort_unstable();
        }
        Pipeline::IcpEkf => icp_ekf(seq, robot, registration, params, &mut run)?,
    }
    Ok(run)
}

/// The keyframes' frames: every `interval`-th from 0, the registered frame and the last.
fn keyframe_frames(n: usize, interval: usize, registered: usize) -> Vec<usize> {
    let mut frames: Vec<usize> = (0..n).step_by(interval).collect();
    frames.push(registered);
    frames.push(n - 1);
    frames.sort_unstable();
    frames.dedup();
    frames
}

fn icp_ekf(
    seq: &RecordedSequence,
    robot: &Robot,
    registration: &Registration,
    params: &LabelParams,
    run: &mut LabelRun,
) -> Result<(), LabelError> {
    let n = seq.len();
    let camera = seq.camera();
    let camera_from_ekf = run.camera_from_ekf;
    let ekf_from_camera = camera_from_ekf.inverse();
    let ekf: Vec<Pose> = (0..n)
        .map(|k| seq.ekf_from_base(k))
        .collect::<Result<_, _>>()?;
    // Each kept keyframe's drift correction in the EKF's frame: the pose that takes the
    // EKF's base pose to the refined one, `camera_from_ekf · correction · ekf_from_base`.
    let mut corrections: Vec<(usize, Pose)> = Vec::new();
    for k in keyframe_frames(n, params.keyframe_interval, registration.frame) {
        let predicted = camera_from_ekf.compose(&ekf[k]);
        let input = frame_input(seq, robot, k, params)?;
        let report = if k == registration.frame {
            Ok(registration.icp.clone())
        } else {
            icp_at(robot, &camera, &input, &predicted, params, k)
        };
        let mut keyframe = Keyframe {
            frame: k,
            predicted,
            refined: None,
            rmse_m: f32::NAN,
            fitness: 0.0,
            overlay_agreement: 0.0,
            kept: false,
            why: String::new(),
        };
        let automatic = match report {
            Ok(report) => {
                let refined = report.target_from_source;
                keyframe.refined = Some(refined);
                keyframe.rmse_m = report.rmse_m;
                keyframe.fitness = report.fitness;
                keyframe.overlay_agreement = overlay_agreement(
                    robot,
                    &camera,
                    &input.depth,
                    &refined,
                    &input.joints,
                    params.overlay_tolerance_m,
                )
                .map_err(|source| LabelError::Register { frame: k, source })?;
                run.icp_rmse_m[k] = report.rmse_m;
                if k == registration.frame {
                    Ok("the registered frame".to_string())
                } else if report.fitness < params.min_fitness {
                    Err(format!(
                        "fitness {:.2} < {:.2}",
                        report.fitness, params.min_fitness
                    ))
                } else if report.rmse_m > params.max_rmse_m {
                    Err(format!(
                        "rmse {:.1} mm > {:.1} mm",
                        report.rmse_m * 1e3,
                        params.max_rmse_m * 1e3
                    ))
                } else if keyframe.overlay_agreement < params.min_overlay_agreement {
                    Err(format!(
                        "overlay agreement {:.2} < {:.2}",
                        keyframe.overlay_agreement, params.min_overlay_agreement
                    ))
                } else {
                    Ok("passed the checks".to_string())
                }
            }
            Err(LabelError::Register { source, .. }) => Err(format!("ICP failed: {source}")),
            Err(e) => return Err(e),
        };
        let manual_reject = params.rejected_keyframes.contains(&k) && k != registration.frame;
        let manual_accept = params.accepted_keyframes.contains(&k) && keyframe.refined.is_some();
        (keyframe.kept, keyframe.why) = match (automatic, manual_reject, manual_accept) {
            (_, true, _) => (false, "rejected by the labeller".to_string()),
            (Ok(why), _, _) => (true, why),
            (Err(why), _, true) => (true, format!("kept by the labeller ({why})")),
            (Err(why), _, false) => (false, why),
        };
        if keyframe.kept
            && let Some(refined) = keyframe.refined
        {
            corrections.push((
                k,
                ekf_from_camera.compose(&refined).compose(&ekf[k].inverse()),
            ));
        }
        run.keyframes.push(keyframe);
    }
    // Between kept keyframes the correction is interpolated; before the first and after
    // the last it is held.
    for (k, ekf_from_base) in ekf.iter().enumerate() {
        let after = corrections.partition_point(|(f, _)| *f < k);
        let correction = match (
            after.checked_sub(1).map(|i| corrections[i]),
            corrections.get(after),
        ) {
            (_, Some(&(f, c))) if f == k => c,
            (Some((f0, c0)), Some(&(f1, c1))) => {
                c0.interpolate(&c1, (k - f0) as f32 / (f1 - f0) as f32)
            }
            (Some((_, c)), None) => c,
            (None, Some(&(_, c))) => c,
            (None, None) => Pose::IDENTITY,
        };
        run.camera_from_base[k] = camera_from_ekf.compose(&correction).compose(ekf_from_base);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::keyframe_frames;

    #[test]
    fn keyframes_fall_every_interval_with_the_registered_and_last_frames() {
        assert_eq!(keyframe_frames(60, 25, 0), vec![0, 25, 50, 59]);
        assert_eq!(keyframe_frames(51, 25, 7), vec![0, 7, 25, 50]);
        assert_eq!(keyframe_frames(1, 25, 0), vec![0]);
    }
}
