//! Sequences of a robot in the LUMBER layout (dissertation ch. 4; METHODS.md):
//! `rgb/NNN.png`, `depth/NNN.png` (uint16 millimetres), `joints/NNN.json`
//! (`{"q_all": [6 + joints numbers]}`: base x y z, yaw pitch roll, then the movable joints;
//! 30 for the humanoid, 12 joints per side), `pose/NNN.json` (`{"links": {name: 4×4
//! row-major}}`) and `seg/NNN.npy` (link instance ids 1–N, uint8; 1–29 for the humanoid). [`LumberSequence`] reads one; [`write_lumber_sequence`] writes one.
//!
//! [`LumberScenario`] generates LUMBER-like sequences of the built-in humanoid: five
//! motion types behind the ten setups of Table 4.1, with Azure Kinect intrinsics and the
//! depth noise model, labelled for all 29 links (`builtin:lumber/<setup>/<motion>`). The
//! same scenarios generate sequences of any URDF robot, its joints moving within their
//! limits.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Quat, Vec3};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::synth::{
    DepthNoise, Occluder, OccluderShape, SensedScene, SynthObject, Trajectory, occluder_mesh,
    render_scene, sensed_frame,
};
use super::{
    DatasetError, Frame, LabelImage, ObjectInfo, ObjectPose, Sequence, SourceImages,
    load_depth_png_with_source, load_rgb_png_with_source, write_rgb_png, write_u16_png,
};
use crate::geometry::{PinholeCamera, Pose};
use crate::mesh::TriangleMesh;
use crate::robot::Robot;

/// The Azure Kinect's colour camera as LUMBER records it (1280×720).
pub const AZURE_KINECT: PinholeCamera = PinholeCamera {
    fx: 611.129,
    fy: 614.442,
    cx: 636.865,
    cy: 365.964,
    width: 1280,
    height: 720,
};

/// The ten setups of Table 4.1.
pub const SETUPS: [&str; 10] = [
    "bags",
    "cloth",
    "ladder-moving",
    "ladder-still",
    "pole",
    "shelf",
    "table",
    "unoccluded",
    "whiteboard-narrow",
    "whiteboard-wide",
];

/// The five motion types.
pub const MOTIONS: [&str; 5] = [
    "lateral-walk",
    "forward-backward",
    "turning",
    "torso-arms",
    "lying-down",
];

/// The test split (the thesis trains on the other eight).
pub const TEST_SETUPS: [&str; 2] = ["whiteboard-narrow", "whiteboard-wide"];

/// An I/O error on `path`.
pub(super) fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A file whose content is wrong.
pub(super) fn meta(path: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Meta {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// `joints/NNN.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct JointsFile {
    q_all: Vec<f64>,
}

/// `pose/NNN.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct PoseFile {
    links: BTreeMap<String, [[f64; 4]; 4]>,
}

fn pose_to_rows(p: &Pose) -> [[f64; 4]; 4] {
    let m = p.to_row_major();
    let mut rows = [[0.0; 4]; 4];
    for (k, v) in m.iter().enumerate() {
        rows[k / 4][k % 4] = f64::from(*v);
    }
    rows
}

fn rows_to_pose(name: &str, rows: &[[f64; 4]; 4], path: &Path) -> Result<Pose, DatasetError> {
    let at = |r: usize, c: usize| rows[r][c] as f32;
    let rotation = Mat3::from_cols(
        Vec3::new(at(0, 0), at(1, 0), at(2, 0)),
        Vec3::new(at(0, 1), at(1, 1), at(2, 1)),
        Vec3::new(at(0, 2), at(1, 2), at(2, 2)),
    );
    let translation = Vec3::new(at(0, 3), at(1, 3), at(2, 3));
    Pose::from_rigid_parts(rotation, translation, 1e-3)
        .map_err(|e| meta(path, format!("link `{name}`: pose is {e}")))
}

/// Writes a minimal NPY file (version 1.0) of `u8` values with shape `(h, w)`.
pub fn write_npy_u8(
    path: &Path,
    width: u32,
    height: u32,
    values: &[u8],
) -> Result<(), DatasetError> {
    let header =
        format!("{{'descr': '|u1', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    // Magic (6) + version (2) + length (2) + header + newline, padded to 64 bytes.
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut bytes = Vec::with_capacity(unpadded + pad + values.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    let len = (header.len() + pad + 1) as u16;
    bytes.extend_from_slice(&len.to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend(std::iter::repeat_n(b' ', pad));
    bytes.push(b'\n');
    bytes.extend_from_slice(values);
    std::fs::write(path, bytes).map_err(|e| io(path, e))
}

/// Reads an NPY file of `u8` (or `u1`) values of shape `(h, w)`.
pub fn read_npy_u8(path: &Path) -> Result<(u32, u32, Vec<u8>), DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(meta(path, "not an NPY file"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(meta(path, format!("NPY version {v} is not supported"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| meta(path, "truncated NPY header"))?;
    if !(header.contains("'|u1'") || header.contains("'u1'")) || header.contains("True") {
        return Err(meta(path, format!("expected C-order uint8, got {header}")));
    }
    let shape = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .map(|s| s.trim().trim_start_matches('('))
        .ok_or_else(|| meta(path, "no shape in the NPY header"))?;
    let dims: Vec<u32> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| meta(path, format!("bad shape `{shape}`")))?;
    let [h, w] = dims[..] else {
        return Err(meta(
            path,
            format!("expected a 2-D array, got shape ({shape})"),
        ));
    };
    let data = &bytes[start + header_len..];
    // In 64 bits: `w × h` of two `u32`s cannot overflow there.
    if data.len() as u64 != u64::from(w) * u64::from(h) {
        return Err(meta(
            path,
            format!("{} bytes of data for shape ({h}, {w})", data.len()),
        ));
    }
    Ok((w, h, data.to_vec()))
}

/// A robot's links as a sequence's objects, labelled 1, 2, … in link order (the ids of
/// `seg/`).
fn link_objects(robot: &Robot) -> Vec<ObjectInfo> {
    robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| ObjectInfo {
            name: l.name.clone(),
            label: Some(i as u16 + 1),
        })
        .collect()
}

/// A sequence folder in the LUMBER layout.
pub struct LumberSequence {
    dir: PathBuf,
    name: String,
    camera: PinholeCamera,
    fps: f64,
    stems: Vec<String>,
    links: Vec<ObjectInfo>,
}

impl LumberSequence {
    /// Opens `dir` (with `rgb/`, `depth/`, `joints/`, `pose/`, `seg/`) for the links of
    /// `robot`, seen by `camera` at `fps`.
    pub fn open(
        dir: &Path,
        robot: &Robot,
        camera: PinholeCamera,
        fps: f64,
    ) -> Result<Self, DatasetError> {
        for sub in ["rgb", "depth", "joints", "pose", "seg"] {
            if !dir.join(sub).is_dir() {
                return Err(DatasetError::Layout {
                    path: dir.to_path_buf(),
                    message: format!("no `{sub}/` folder: not a LUMBER sequence"),
                });
            }
        }
        let mut stems: Vec<String> = std::fs::read_dir(dir.join("pose"))
            .map_err(|e| io(&dir.join("pose"), e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_suffix(".json").map(str::to_string)
            })
            .collect();
        stems.sort();
        // A sequence of another robot labels none of this one's links: say so now, not
        // as a missing truth at every frame (a file that cannot be read or parsed is left
        // to that frame's error).
        if let Some(first) = stems.first() {
            let path = dir.join("pose").join(format!("{first}.json"));
            let parsed = std::fs::read_to_string(&path)
                .ok()
                .and_then(|text| serde_json::from_str::<PoseFile>(&text).ok());
            if let Some(p) = parsed
                && !p.links.is_empty()
                && robot.links.iter().all(|l| !p.links.contains_key(&l.name))
            {
                let theirs: Vec<&str> = p.links.keys().map(String::as_str).take(4).collect();
                return Err(meta(
                    &path,
                    format!(
                        "labels the links {}… and none of robot `{}`'s ({} links): a sequence of another robot (give its URDF with --robot)",
                        theirs.join(", "),
                        robot.name,
                        robot.links.len()
                    ),
                ));
            }
        }
        let links = link_objects(robot);
        Ok(Self {
            name: dir
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "lumber".into()),
            dir: dir.to_path_buf(),
            camera,
            fps,
            stems,
            links,
        })
    }

    /// The joint vector of frame `index` (`q_all`: 6 base numbers, then the joints).
    pub fn joints(&self, index: usize) -> Result<Vec<f64>, DatasetError> {
        let stem = self.stem(index)?;
        let path = self.dir.join("joints").join(format!("{stem}.json"));
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let j: JointsFile = serde_json::from_str(&text).map_err(|e| meta(&path, e.to_string()))?;
        Ok(j.q_all)
    }

    /// The link poses of frame `index` (camera frame), by link name.
    pub fn link_poses(&self, index: usize) -> Result<Vec<ObjectPose>, DatasetError> {
        let stem = self.stem(index)?;
        let path = self.dir.join("pose").join(format!("{stem}.json"));
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let p: PoseFile = serde_json::from_str(&text).map_err(|e| meta(&path, e.to_string()))?;
        p.links
            .iter()
            .map(|(name, rows)| {
                Ok(ObjectPose {
                    object: name.clone(),
                    camera_from_object: rows_to_pose(name, rows, &path)?,
                })
            })
            .collect()
    }

    fn stem(&self, index: usize) -> Result<&str, DatasetError> {
        self.stems
            .get(index)
            .map(String::as_str)
            .ok_or_else(|| DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: self.stems.len(),
            })
    }
}

impl Sequence for LumberSequence {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.stems.len()
    }
    fn objects(&self) -> &[ObjectInfo] {
        &self.links
    }
    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        let stem = self.stem(index)?.to_string();
        let size = Some((self.camera.width, self.camera.height));
        let (rgb, rgb_png) =
            load_rgb_png_with_source(&self.dir.join("rgb").join(format!("{stem}.png")), size)?;
        let (depth, depth_png) = load_depth_png_with_source(
            &self.dir.join("depth").join(format!("{stem}.png")),
            1000.0,
            size,
        )?;
        let seg_path = self.dir.join("seg").join(format!("{stem}.npy"));
        let (w, h, seg) = read_npy_u8(&seg_path)?;
        if (w, h) != (self.camera.width, self.camera.height) {
            return Err(meta(
                &seg_path,
                format!(
                    "{w}×{h}, but the camera is {}×{}",
                    self.camera.width, self.camera.height
                ),
            ));
        }
        Ok(Frame {
            index,
            time_s: index as f64 / self.fps,
            camera: self.camera,
            depth: Some(depth),
            rgb: Some(rgb),
            labels: Some(LabelImage {
                width: w,
                height: h,
                labels: seg.into_iter().map(u16::from).collect(),
            }),
            source: SourceImages {
                rgb: rgb_png,
                depth: Some(depth_png),
            },
            detections: Vec::new(),
            pose_estimates: Vec::new(),
            ground_truth: self.link_poses(index)?,
        })
    }
}

/// Writes frames in the LUMBER layout into `dir`: each frame's RGB, depth (mm), labels
/// as `seg/` (values 0–255), its link poses (`ground_truth`) as `pose/`, and `joints[k]`
/// as `joints/`. Returns the number of frames written.
pub fn write_lumber_sequence(
    dir: &Path,
    frames: impl IntoIterator<Item = Result<(Frame, Vec<f64>), DatasetError>>,
) -> Result<usize, DatasetError> {
    for sub in ["rgb", "depth", "joints", "pose", "seg"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let mut written = 0;
    for item in frames {
        let (frame, q) = item?;
        let stem = format!("{:03}", frame.index);
        let (w, h) = (frame.camera.width, frame.camera.height);
        if let Some(rgb) = &frame.rgb {
            write_rgb_png(&dir.join("rgb").join(format!("{stem}.png")), rgb)?;
        }
        if let Some(depth) = &frame.depth {
            let mm = super::image::depth_to_units(depth.depth_m(), 1000.0);
            write_u16_png(&dir.join("depth").join(format!("{stem}.png")), w, h, &mm)?;
        }
        let seg_path = dir.join("seg").join(format!("{stem}.npy"));
        let seg: Vec<u8> = match &frame.labels {
            Some(l) => l
                .labels
                .iter()
                .map(|&v| u8::try_from(v))
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    meta(
                        &seg_path,
                        "a link id above 255: the layout's uint8 segmentation holds at most 255 links",
                    )
                })?,
            None => vec![0; (w * h) as usize],
        };
        write_npy_u8(&seg_path, w, h, &seg)?;
        let joints = JointsFile { q_all: q };
        let path = dir.join("joints").join(format!("{stem}.json"));
        std::fs::write(
            &path,
            serde_json::to_string(&joints).map_err(|e| io(&path, e))?,
        )
        .map_err(|e| io(&path, e))?;
        let poses = PoseFile {
            links: frame
                .ground_truth
                .iter()
                .map(|p| (p.object.clone(), pose_to_rows(&p.camera_from_object)))
                .collect(),
        };
        let path = dir.join("pose").join(format!("{stem}.json"));
        std::fs::write(
            &path,
            serde_json::to_string(&poses).map_err(|e| io(&path, e))?,
        )
        .map_err(|e| io(&path, e))?;
        written += 1;
    }
    Ok(written)
}

/// A generated LUMBER-like sequence: the humanoid doing `motion` behind `setup`.
#[derive(Debug, Clone)]
pub struct LumberScenario {
    /// One of [`SETUPS`].
    pub setup: String,
    /// One of [`MOTIONS`].
    pub motion: String,
    /// Number of frames.
    pub frames: usize,
    /// Frame rate, Hz.
    pub fps: f64,
    /// The camera (Azure Kinect intrinsics, optionally scaled down).
    pub camera: PinholeCamera,
    /// Depth noise.
    pub noise: DepthNoise,
    /// Seed of the noise.
    pub seed: u64,
}

impl LumberScenario {
    /// `builtin:lumber/<setup>/<motion>` (without the `builtin:` prefix), 60 frames at
    /// 15 Hz, at half the Azure Kinect's resolution (640×360, intrinsics halved).
    pub fn named(name: &str) -> Option<Self> {
        let rest = name.strip_prefix("lumber/")?;
        let (setup, motion) = rest.split_once('/')?;
        if !SETUPS.contains(&setup) || !MOTIONS.contains(&motion) {
            return None;
        }
        Some(Self {
            setup: setup.into(),
            motion: motion.into(),
            frames: 60,
            fps: 15.0,
            camera: AZURE_KINECT.crop(&AZURE_KINECT.full_box(), 640, 360),
            noise: DepthNoise {
                max_range_m: 6.0,
                ..DepthNoise::default()
            },
            seed: 7,
        })
    }

    /// The sequences of a split: `lumber-train` (the eight training setups) or
    /// `lumber-test` (the two whiteboards), every motion each.
    pub fn split(name: &str) -> Option<Vec<String>> {
        let test = match name {
            "lumber-train" => false,
            "lumber-test" => true,
            _ => return None,
        };
        Some(
            SETUPS
                .iter()
                .filter(|s| TEST_SETUPS.contains(s) == test)
                .flat_map(|s| MOTIONS.iter().map(move |m| format!("lumber/{s}/{m}")))
                .collect(),
        )
    }

    /// The robot's base pose (camera from its root link: the humanoid's torso) and joint
    /// vector at time `t_s`. The humanoid (any robot with its [`CHOREOGRAPHED_JOINTS`])
    /// walks, turns, moves its arms or lies down as the motion says; another robot's
    /// base moves the same way (still for `torso-arms`), with its middle where the
    /// humanoid's torso is, and every joint swings within its limits (widest for
    /// `torso-arms`).
    pub fn state_at(&self, robot: &Robot, t_s: f32) -> (Pose, Vec<f32>) {
        let duration = (self.frames as f32 / self.fps as f32).max(1e-3);
        let u = (t_s / duration).clamp(0.0, 1.0);
        let tau = std::f32::consts::TAU;
        // Robot frame (x forward, y left, z up) facing the camera: x → −z, y → +x, z → −y.
        let facing = Quat::from_mat3(&glam::Mat3::from_cols(
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, -1.0, 0.0),
        ));
        let mut position = Vec3::new(0.0, 0.05, 2.8);
        let mut yaw = 0.0f32;
        let mut pitch = 0.0f32;
        let gait = (tau * 1.2 * t_s).sin();
        let mut q = vec![0.0f32; robot.dof()];
        let names = robot.joint_names();
        let mut set = |name: &str, v: f32| {
            if let Some(k) = names.iter().position(|n| *n == name) {
                q[k] = v;
            }
        };
        // The built-in humanoid (and Digit, whose joints it names) follows the
        // choreography below; any other robot moves every joint within its limits.
        let choreographed = CHOREOGRAPHED_JOINTS.iter().all(|j| names.contains(j));
        let mut walk = |amp: f32| {
            set("left-hip-pitch", -amp * gait);
            set("right-hip-pitch", amp * gait);
            set("left-knee", amp * (0.5 + 0.5 * gait).max(0.0));
            set("right-knee", amp * (0.5 - 0.5 * gait).max(0.0));
            set("left-shoulder-pitch", 0.5 * amp * gait);
            set("right-shoulder-pitch", -0.5 * amp * gait);
        };
        match self.motion.as_str() {
            "lateral-walk" => {
                position.x = -0.9 + 1.8 * u;
                walk(0.3);
            }
            "forward-backward" => {
                position.z = 2.8 + 0.7 * (tau * u).sin();
                walk(0.35);
            }
            "turning" => {
                yaw = tau * 0.75 * u;
                walk(0.15);
            }
            "torso-arms" => {
                set("left-shoulder-roll", 0.6 + 0.5 * (tau * u * 2.0).sin());
                set("right-shoulder-roll", -0.6 - 0.5 * (tau * u * 2.0).cos());
                set("left-shoulder-pitch", -0.8 * (tau * u).sin());
                set("right-shoulder-pitch", 0.8 * (tau * u).sin());
                set("left-elbow", 0.6 + 0.4 * (tau * u * 3.0).sin());
                set("right-elbow", 0.6 + 0.4 * (tau * u * 3.0).cos());
                set("left-hip-yaw", 0.2 * (tau * u).sin());
                set("right-hip-yaw", 0.2 * (tau * u).sin());
            }
            _ => {
                // Lying down then standing: the body tips back to horizontal over the
                // middle of the sequence and comes up again; the torso sinks to the floor.
                let down = (std::f32::consts::PI * u).sin().powi(2);
                pitch = -std::f32::consts::FRAC_PI_2 * down;
                position.y += 0.8 * down;
                set("left-hip-pitch", -0.6 * down);
                set("right-hip-pitch", -0.6 * down);
                set("left-knee", 0.9 * down);
                set("right-knee", 0.9 * down);
            }
        }
        let turn = Quat::from_rotation_z(yaw) * Quat::from_rotation_y(pitch);
        let rotation = (facing * turn).normalize();
        if choreographed {
            return (Pose::new(rotation, position), q);
        }
        let amplitude = match self.motion.as_str() {
            "torso-arms" => 1.0,
            "lying-down" => 0.3,
            _ => 0.5,
        };
        let q = within_limits(robot, u, amplitude);
        // The robot's middle (of its links' centres mid-range) where the humanoid's
        // torso is, so that a robot of another shape stands in the same place among the
        // occluders.
        let middle = mid_range_middle(robot);
        (Pose::new(rotation, position - rotation * middle), q)
    }

    /// The occluders of the setup, in the camera frame.
    pub fn occluders(&self) -> Vec<Occluder> {
        let fixed = |size: [f32; 3], at: [f32; 3], shape| Occluder {
            size: Vec3::from(size),
            shape,
            trajectory: Trajectory::fixed(Pose::from_translation(Vec3::from(at))),
        };
        let duration = self.frames as f32 / self.fps as f32;
        match self.setup.as_str() {
            "bags" => vec![
                fixed([0.5, 0.4, 0.4], [-0.3, 0.8, 2.2], OccluderShape::Bag),
                fixed([0.4, 0.5, 0.4], [0.4, 0.75, 2.1], OccluderShape::Bag),
            ],
            "cloth" => vec![fixed(
                [0.9, 1.2, 0.0],
                [0.1, 0.2, 2.0],
                OccluderShape::Sheet {
                    amplitude_m: 0.05,
                    wavelength_m: 0.6,
                    frequency_hz: 0.5,
                },
            )],
            "ladder-moving" | "ladder-still" => {
                let speed = if self.setup == "ladder-moving" {
                    1.2 / duration.max(1e-3)
                } else {
                    0.0
                };
                let start = if speed > 0.0 { -0.6 } else { 0.0 };
                let rail = |dx: f32| Occluder {
                    size: Vec3::new(0.06, 2.0, 0.06),
                    shape: OccluderShape::Box,
                    trajectory: Trajectory {
                        velocity_m_s: Vec3::new(speed, 0.0, 0.0),
                        ..Trajectory::fixed(Pose::from_translation(Vec3::new(start + dx, 0.0, 2.2)))
                    },
                };
                let mut v = vec![rail(-0.22), rail(0.22)];
                for k in 0..5 {
                    v.push(Occluder {
                        size: Vec3::new(0.5, 0.04, 0.04),
                        ..rail(0.0)
                    });
                    let last = v.len() - 1;
                    v[last].trajectory.start.translation.y = -0.8 + 0.4 * k as f32;
                }
                v
            }
            "pole" => vec![fixed(
                [0.12, 2.5, 0.12],
                [0.05, 0.0, 2.1],
                OccluderShape::Box,
            )],
            "shelf" => vec![
                fixed([1.2, 0.04, 0.4], [0.0, -0.2, 2.1], OccluderShape::Box),
                fixed([1.2, 0.04, 0.4], [0.0, 0.35, 2.1], OccluderShape::Box),
                fixed([0.04, 1.6, 0.4], [-0.6, 0.1, 2.1], OccluderShape::Box),
            ],
            "table" => vec![
                fixed([1.4, 0.06, 0.7], [0.0, 0.3, 2.0], OccluderShape::Box),
                fixed([1.4, 0.6, 0.04], [0.0, 0.62, 1.66], OccluderShape::Box),
            ],
            "whiteboard-narrow" => {
                vec![fixed(
                    [0.12, 1.3, 0.9],
                    [0.1, -0.1, 2.0],
                    OccluderShape::Box,
                )]
            }
            "whiteboard-wide" => vec![fixed(
                [1.2, 0.9, 0.04],
                [0.2, -0.2, 2.0],
                OccluderShape::Box,
            )],
            _ => Vec::new(),
        }
    }
}

/// The joints the humanoid's choreography moves ([`LumberScenario::state_at`]): a robot
/// with all of them is moved as the humanoid is.
pub const CHOREOGRAPHED_JOINTS: [&str; 12] = [
    "left-hip-pitch",
    "right-hip-pitch",
    "left-knee",
    "right-knee",
    "left-shoulder-pitch",
    "right-shoulder-pitch",
    "left-shoulder-roll",
    "right-shoulder-roll",
    "left-elbow",
    "right-elbow",
    "left-hip-yaw",
    "right-hip-yaw",
];

/// The largest swing of a joint about the middle of its range in a generated motion:
/// radians for a revolute joint, metres for a prismatic one (so that a link moves about as
/// far per frame as the humanoid's arms do).
const MAX_SWING: (f32, f32) = (0.6, 0.1);

/// The joint vector of a robot without the humanoid's joints at `u` (0 to 1, over the
/// sequence): each movable joint swings about the middle of its range by `amplitude` of
/// its half-range, at most [`MAX_SWING`], so always within its limits. The swings differ
/// per joint (one or two cycles per sequence, phases spread by the golden angle) so that
/// the links do not move in lockstep. A joint without limits (continuous) swings about
/// zero; a locked one (lower = upper) stays at its value.
fn within_limits(robot: &Robot, u: f32, amplitude: f32) -> Vec<f32> {
    let tau = std::f32::consts::TAU;
    robot
        .movable_joints()
        .iter()
        .enumerate()
        .map(|(k, j)| {
            let cap = match j.kind {
                crate::robot::JointKind::Prismatic { .. } => MAX_SWING.1,
                _ => MAX_SWING.0,
            };
            let (middle, half) = joint_range(j);
            let swing = (amplitude * half).min(cap);
            let cycles = 1.0 + (k % 2) as f32;
            let phase = 2.399_963 * k as f32;
            middle + swing * (tau * cycles * u + phase).sin()
        })
        .collect()
}

/// The middle of a joint's range and half its width: a joint without limits
/// (continuous) about zero with no bound, a locked one (lower = upper) still at its value.
fn joint_range(j: &crate::robot::Joint) -> (f32, f32) {
    if j.lower.is_finite() && j.upper.is_finite() {
        let half = 0.5 * (j.upper - j.lower).max(0.0);
        (j.lower + half, half)
    } else {
        (0.0, f32::INFINITY)
    }
}

/// The middle of a robot's links' centres with every joint in the middle of its range
/// (the pose its motions swing about), in its root frame.
fn mid_range_middle(robot: &Robot) -> Vec3 {
    let mid_range: Vec<f32> = robot
        .movable_joints()
        .iter()
        .map(|j| joint_range(j).0)
        .collect();
    let Ok(poses) = robot.forward_kinematics(&Pose::IDENTITY, &mid_range) else {
        return Vec3::ZERO;
    };
    let centres = robot.link_centres(&poses);
    let (lo, hi) = centres
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &c| {
            (lo.min(c), hi.max(c))
        });
    if lo.is_finite() && hi.is_finite() {
        0.5 * (lo + hi)
    } else {
        Vec3::ZERO
    }
}

/// A generated LUMBER-like sequence of a robot (the built-in humanoid by default).
pub struct LumberSynthSequence {
    scenario: LumberScenario,
    robot: Robot,
    occluder_meshes: Vec<TriangleMesh>,
    links: Vec<ObjectInfo>,
    colours: Vec<SynthObject>,
    name: String,
}

impl LumberSynthSequence {
    /// The sequence of `scenario` with `robot`.
    pub fn new(scenario: LumberScenario, robot: Robot) -> Self {
        let occluder_meshes = scenario
            .occluders()
            .iter()
            .map(|o| occluder_mesh(o, 0.0))
            .collect();
        let links = link_objects(&robot);
        // Dark grey links with a lighter torso, as Digit looks.
        let colours = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| SynthObject {
                name: l.name.clone(),
                mesh_file: None,
                trajectory: Trajectory::fixed(Pose::IDENTITY),
                color: if i == robot.root {
                    [150, 150, 160]
                } else {
                    [70, 72, 80]
                },
            })
            .collect();
        let name = format!("lumber/{}/{}", scenario.setup, scenario.motion);
        Self {
            scenario,
            robot,
            occluder_meshes,
            links,
            colours,
            name,
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> &LumberScenario {
        &self.scenario
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Frame `index`'s labels without rendering: every link's pose and `q_all` (base x y
    /// z, yaw pitch roll, then the joints).
    pub fn labels(&self, index: usize) -> Result<(Vec<Pose>, Vec<f64>), DatasetError> {
        let t = (index as f64 / self.scenario.fps) as f32;
        let (base, q) = self.scenario.state_at(&self.robot, t);
        let poses = self
            .robot
            .forward_kinematics(&base, &q)
            .map_err(|e| meta(Path::new(&self.name), e.to_string()))?;
        Ok((poses, q_all(&base, &q)))
    }
}

/// The `q_all` of `joints/NNN.json`: the base pose's x y z and yaw pitch roll (ZYX), then
/// the joint values.
pub fn q_all(camera_from_base: &Pose, joints: &[f32]) -> Vec<f64> {
    let t = camera_from_base.translation;
    let (yaw, pitch, roll) = camera_from_base.rotation.to_euler(glam::EulerRot::ZYX);
    [t.x, t.y, t.z, yaw, pitch, roll]
        .iter()
        .chain(joints)
        .map(|&v| f64::from(v))
        .collect()
}

impl Sequence for LumberSynthSequence {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.scenario.frames
    }
    fn objects(&self) -> &[ObjectInfo] {
        &self.links
    }
    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        let s = &self.scenario;
        if index >= s.frames {
            return Err(DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: s.frames,
            });
        }
        let camera = s.camera;
        let t = (index as f64 / s.fps) as f32;
        let (poses, _) = self.labels(index)?;
        // The floor below the robot's feet is left out: LUMBER's depth sees the floor, but
        // a flat floor adds nothing to the links' evidence.
        let (depth, labels) = render_scene(
            &camera,
            4.5,
            self.robot
                .links
                .iter()
                .zip(&poses)
                .enumerate()
                .map(|(i, (link, pose))| (&link.mesh, *pose, i as u16 + 1)),
            &s.occluders(),
            &self.occluder_meshes,
            t,
        );
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            s.seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let ground_truth = self
            .robot
            .links
            .iter()
            .zip(&poses)
            .map(|(l, p)| ObjectPose {
                object: l.name.clone(),
                camera_from_object: *p,
            })
            .collect();
        sensed_frame(
            SensedScene {
                index,
                time_s: index as f64 / s.fps,
                camera,
                depth,
                labels,
                ground_truth,
            },
            &self.colours,
            &s.noise,
            &mut rng,
            &self.name,
        )
    }
}
