//! Label generation (§4.5.3) and the measurement of labels against a generated truth.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::{LabelError, LabelRun, OverlayPixel};
use crate::dataset::lumber::write_lumber_sequence;
use crate::dataset::recorded::RecordedSequence;
use crate::dataset::{DatasetError, Frame, LabelImage, ObjectPose};
use crate::geometry::Pose;
use crate::robot::Robot;

/// A rendered label counts as visible where the frame's depth is no nearer than the
/// rendering by more than this (metres), or missing.
const VISIBLE_TOLERANCE_M: f32 = 0.03;

/// `boxes/NNN.json`: each visible link's tight box `[x1, y1, x2, y2]` in pixels (x2 and
/// y2 one past the last pixel).
#[derive(Serialize)]
struct BoxFile {
    links: BTreeMap<String, [u32; 4]>,
}

/// Writes the labels of `run` into `dir` in the LUMBER layout (`rgb/`, `depth/` copied
/// from the recording, `joints/` with `q_all` as base x y z, yaw pitch roll and the
/// joints, `pose/` every link's pose by forward kinematics, `seg/` the links rendered
/// where the frame's depth does not show something in front of them) plus `boxes/NNN.json`
/// (each visible link's box). Returns the frames written.
pub fn write_labels(
    dir: &Path,
    seq: &RecordedSequence,
    robot: &Robot,
    run: &LabelRun,
) -> Result<usize, LabelError> {
    if run.camera_from_base.len() != seq.len() {
        return Err(LabelError::Params(format!(
            "{} labelled frames for a sequence of {}",
            run.camera_from_base.len(),
            seq.len()
        )));
    }
    let boxes_dir = dir.join("boxes");
    std::fs::create_dir_all(&boxes_dir).map_err(|e| DatasetError::Io {
        path: boxes_dir.clone(),
        message: e.to_string(),
    })?;
    let camera = seq.camera();
    let frames = (0..seq.len()).map(|k| -> Result<(Frame, Vec<f64>), DatasetError> {
        let bad = |m: String| DatasetError::Meta {
            path: seq.dir().to_path_buf(),
            message: format!("frame {k}: {m}"),
        };
        let joints = seq.joints(k, robot)?;
        let (rgb, depth) = seq.images(k)?;
        let base = run.camera_from_base[k];
        let poses = robot
            .forward_kinematics(&base, &joints)
            .map_err(|e| bad(e.to_string()))?;
        let (rendered, mut labels) = crate::register::render_robot(robot, &camera, &base, &joints)
            .map_err(|e| bad(e.to_string()))?;
        for ((label, &r), &d) in labels
            .iter_mut()
            .zip(rendered.depth_m())
            .zip(depth.depth_m())
        {
            if OverlayPixel::of(r, d, VISIBLE_TOLERANCE_M) == OverlayPixel::Hidden {
                *label = 0;
            }
        }
        let mut boxes: BTreeMap<String, [u32; 4]> = BTreeMap::new();
        let width = camera.width as usize;
        for (i, &label) in labels.iter().enumerate() {
            if label == 0 {
                continue;
            }
            let (x, y) = ((i % width) as u32, (i / width) as u32);
            let name = &robot.links[usize::from(label) - 1].name;
            let b = boxes.entry(name.clone()).or_insert([x, y, x + 1, y + 1]);
            *b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
        }
        let path = boxes_dir.join(format!("{k:03}.json"));
        let text =
            serde_json::to_string(&BoxFile { links: boxes }).map_err(|e| bad(e.to_string()))?;
        std::fs::write(&path, text).map_err(|e| DatasetError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let q_all = crate::dataset::lumber::q_all(&base, &joints);
        let frame = Frame {
            index: k,
            time_s: seq.time_s(k),
            camera,
            depth: Some(depth),
            rgb: Some(rgb),
            labels: Some(LabelImage {
                width: camera.width,
                height: camera.height,
                labels,
            }),
            source: Default::default(),
            detections: Vec::new(),
            pose_estimates: Vec::new(),
            ground_truth: robot
                .links
                .iter()
                .zip(&poses)
                .map(|(l, p)| ObjectPose {
                    object: l.name.clone(),
                    camera_from_object: *p,
                })
                .collect(),
        };
        Ok((frame, q_all))
    });
    Ok(write_lumber_sequence(dir, frames)?)
}

/// How far labels are from the truth, at the links' joint locations (each link frame's
/// origin), over every link of every frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelErrors {
    /// Mean distance, metres.
    pub mean_m: f32,
    /// 95th percentile, metres.
    pub p95_m: f32,
    /// Largest, metres.
    pub max_m: f32,
    /// Jitter: the mean length of the second difference over frames of a link's error
    /// vector (label minus truth), `|e[k+1] − 2 e[k] + e[k−1]|`, metres. A constant offset
    /// and a steady drift have none; noise and jumps from frame to frame have much.
    pub jitter_m: f32,
    /// Per frame, the mean over the links, metres.
    pub per_frame_m: Vec<f32>,
}

/// The errors of the base poses `labelled` against `truth` (both `camera_from_base` per
/// frame) with `joints` per frame: each link placed by forward kinematics from both.
pub fn label_errors(
    robot: &Robot,
    joints: &[Vec<f32>],
    labelled: &[Pose],
    truth: &[Pose],
) -> Result<LabelErrors, LabelError> {
    if labelled.len() != truth.len() || joints.len() != truth.len() || truth.is_empty() {
        return Err(LabelError::Params(format!(
            "{} labelled poses, {} true poses and {} joint vectors: they must match and not be empty",
            labelled.len(),
            truth.len(),
            joints.len()
        )));
    }
    let mut distances = Vec::new();
    let mut per_frame_m = Vec::new();
    let mut jitter = Vec::new();
    let mut last: Option<Vec<glam::Vec3>> = None;
    let mut before_last: Option<Vec<glam::Vec3>> = None;
    for ((q, l), t) in joints.iter().zip(labelled).zip(truth) {
        let bad = |e: crate::robot::RobotError| LabelError::Params(e.to_string());
        let a = robot.forward_kinematics(l, q).map_err(bad)?;
        let b = robot.forward_kinematics(t, q).map_err(bad)?;
        let errors: Vec<glam::Vec3> = a
            .iter()
            .zip(&b)
            .map(|(a, b)| a.translation - b.translation)
            .collect();
        let lengths: Vec<f32> = errors.iter().map(|e| e.length()).collect();
        per_frame_m.push(lengths.iter().sum::<f32>() / lengths.len().max(1) as f32);
        distances.extend(lengths);
        if let (Some(previous), Some(earlier)) = (&last, &before_last) {
            jitter.extend(
                errors
                    .iter()
                    .zip(previous)
                    .zip(earlier)
                    .map(|((e, p), q)| (*e - 2.0 * *p + *q).length()),
            );
        }
        before_last = last.replace(errors);
    }
    let mean = |v: &[f32]| {
        if v.is_empty() {
            0.0
        } else {
            (v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64) as f32
        }
    };
    let mut sorted = distances.clone();
    sorted.sort_by(f32::total_cmp);
    let p95 = sorted[((sorted.len() - 1) as f64 * 0.95).round() as usize];
    Ok(LabelErrors {
        mean_m: mean(&distances),
        p95_m: p95,
        max_m: sorted[sorted.len() - 1],
        jitter_m: mean(&jitter),
        per_frame_m,
    })
}
