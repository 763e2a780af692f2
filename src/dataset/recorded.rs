//! Recorded robot sequences before labelling (dissertation §4.4): what a tripod-mounted
//! RGB-D camera and the robot itself recorded, without any pose label yet.
//!
//! The layout of a sequence folder:
//!
//! - `camera.json`: `{"fx", "fy", "cx", "cy", "width", "height", "fps"}`; frame `k` was
//!   taken at `k / fps` seconds.
//! - `rgb/NNN.png` and `depth/NNN.png` (uint16 millimetres), as in the LUMBER layout.
//! - `joints/NNN.json`: `{"joints": {"<URDF joint name>": value, …}}`, the encoder values
//!   synced to frame `NNN` (radians or metres). Every movable joint of the robot must be in
//!   it; others are ignored.
//! - `ekf.csv`: `time_s,x,y,z,qx,qy,qz,qw`, the onboard EKF's base pose at its own rate, in
//!   the EKF's frame (its origin where the robot started, not the camera's). Each frame
//!   takes the sample nearest in time (§4.4), which must be within half a frame interval.
//! - `truth.csv` (generated sequences only): `frame,x,y,z,qx,qy,qz,qw`, the true
//!   `camera_from_base` of each frame, for measuring labels; labelling never reads it.
//!
//! [`RecordedSequence`] reads one; [`write_recorded_sequence`] writes a generated LUMBER-like
//! sequence ([`LumberSynthSequence`]) in it, with a simulated EKF ([`EkfDrift`]: smooth,
//! with drift that grows over the sequence) and simulated clicks for the registration.

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::lumber::{LumberSynthSequence, io, meta};
use super::{
    DatasetError, DepthImage, RgbImage, Sequence, load_depth_png, load_rgb_png, write_rgb_png,
    write_u16_png,
};
use crate::geometry::{PinholeCamera, Pose, standard_normal};
use crate::robot::Robot;

/// `camera.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    fps: f64,
}

impl CameraFile {
    fn new(c: &PinholeCamera, fps: f64) -> Self {
        Self {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            width: c.width,
            height: c.height,
            fps,
        }
    }

    fn camera(&self) -> PinholeCamera {
        PinholeCamera {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
        }
    }
}

/// `joints/NNN.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct JointsFile {
    joints: std::collections::BTreeMap<String, f64>,
}

/// One EKF sample: the base pose in the EKF's frame at `time_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfSample {
    /// Seconds from the start of the sequence.
    pub time_s: f64,
    /// The base pose in the EKF's frame.
    pub ekf_from_base: Pose,
}

/// A recorded sequence folder (see the module docs for its layout).
pub struct RecordedSequence {
    dir: PathBuf,
    name: String,
    camera: PinholeCamera,
    fps: f64,
    stems: Vec<String>,
    ekf: Vec<EkfSample>,
}

impl std::fmt::Debug for RecordedSequence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordedSequence")
            .field("dir", &self.dir)
            .field("frames", &self.stems.len())
            .field("ekf_samples", &self.ekf.len())
            .finish()
    }
}

/// Reads `ekf.csv` (`time_s,x,y,z,qx,qy,qz,qw`), sorted by time.
fn read_ekf(path: &Path) -> Result<Vec<EkfSample>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
    let mut samples = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (k == 0 && line.starts_with("time_s")) {
            continue;
        }
        let values: Vec<f64> = line
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| meta(path, format!("line {}: {e}", k + 1)))?;
        if values.len() != 8 {
            return Err(meta(
                path,
                format!(
                    "line {}: {} values, expected 8 (time_s,x,y,z,qx,qy,qz,qw)",
                    k + 1,
                    values.len()
                ),
            ));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(meta(path, format!("line {}: a value is not finite", k + 1)));
        }
        let q = Quat::from_xyzw(
            values[4] as f32,
            values[5] as f32,
            values[6] as f32,
            values[7] as f32,
        );
        if (q.length() - 1.0).abs() > 1e-3 {
            return Err(meta(
                path,
                format!(
                    "line {}: the quaternion has length {}, not 1",
                    k + 1,
                    q.length()
                ),
            ));
        }
        samples.push(EkfSample {
            time_s: values[0],
            ekf_from_base: Pose::new(
                q.normalize(),
                Vec3::new(values[1] as f32, values[2] as f32, values[3] as f32),
            ),
        });
    }
    if samples.is_empty() {
        return Err(meta(path, "no EKF samples"));
    }
    samples.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Ok(samples)
}

fn pose_row(prefix: String, p: &Pose) -> String {
    let (t, q) = (p.translation, p.rotation);
    format!(
        "{prefix},{},{},{},{},{},{},{}",
        t.x, t.y, t.z, q.x, q.y, q.z, q.w
    )
}

impl RecordedSequence {
    /// Opens `dir`: reads `camera.json` and `ekf.csv` and lists the frames of `depth/`.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        for sub in ["rgb", "depth", "joints"] {
            if !dir.join(sub).is_dir() {
                return Err(DatasetError::Layout {
                    path: dir.to_path_buf(),
                    message: format!("no `{sub}/` folder: not a recorded sequence"),
                });
            }
        }
        let camera_path = dir.join("camera.json");
        let text = std::fs::read_to_string(&camera_path).map_err(|e| io(&camera_path, e))?;
        let c: CameraFile =
            serde_json::from_str(&text).map_err(|e| meta(&camera_path, e.to_string()))?;
        let camera = c.camera();
        if !camera.is_valid() {
            return Err(meta(&camera_path, "the intrinsics are not valid"));
        }
        if !(c.fps.is_finite() && c.fps > 0.0) {
            return Err(meta(&camera_path, "fps must be a positive number"));
        }
        let ekf = read_ekf(&dir.join("ekf.csv"))?;
        let mut stems: Vec<String> = std::fs::read_dir(dir.join("depth"))
            .map_err(|e| io(&dir.join("depth"), e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_suffix(".png").map(str::to_string)
            })
            .collect();
        stems.sort();
        if stems.is_empty() {
            return Err(DatasetError::Layout {
                path: dir.join("depth"),
                message: "no depth frames".into(),
            });
        }
        Ok(Self {
            name: dir
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "recorded".into()),
            dir: dir.to_path_buf(),
            camera,
            fps: c.fps,
            stems,
            ekf,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The folder's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The camera.
    pub fn camera(&self) -> PinholeCamera {
        self.camera
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.stems.len()
    }

    /// Whether there are no frames (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.stems.is_empty()
    }

    /// Frame `index`'s time, seconds.
    pub fn time_s(&self, index: usize) -> f64 {
        index as f64 / self.fps
    }

    /// The file stem of frame `index` (`000`, `001`, …).
    pub fn stem(&self, index: usize) -> Result<&str, DatasetError> {
        self.stems
            .get(index)
            .map(String::as_str)
            .ok_or_else(|| DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: self.stems.len(),
            })
    }

    /// Frame `index`'s joint vector in `robot`'s order ([`Robot::joint_names`]), from
    /// `joints/NNN.json`; an error names the file and the first joint it lacks.
    pub fn joints(&self, index: usize, robot: &Robot) -> Result<Vec<f32>, DatasetError> {
        let stem = self.stem(index)?;
        let path = self.dir.join("joints").join(format!("{stem}.json"));
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let file: JointsFile =
            serde_json::from_str(&text).map_err(|e| meta(&path, e.to_string()))?;
        robot
            .joint_names()
            .iter()
            .map(|name| match file.joints.get(*name) {
                Some(v) if v.is_finite() => Ok(*v as f32),
                Some(v) => Err(meta(&path, format!("joint `{name}` is {v}"))),
                None => Err(meta(
                    &path,
                    format!(
                        "no value for the robot's joint `{name}` (the file has {} joints)",
                        file.joints.len()
                    ),
                )),
            })
            .collect()
    }

    /// The EKF's base pose for frame `index`: the sample nearest its time (§4.4). An
    /// error when the nearest is more than half a frame interval away.
    pub fn ekf_from_base(&self, index: usize) -> Result<Pose, DatasetError> {
        self.stem(index)?;
        let t = self.time_s(index);
        let after = self.ekf.partition_point(|s| s.time_s < t);
        let nearest = [after.checked_sub(1), Some(after)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.ekf.get(k))
            .min_by(|a, b| (a.time_s - t).abs().total_cmp(&(b.time_s - t).abs()));
        match nearest {
            Some(s) if (s.time_s - t).abs() <= 0.5 / self.fps + 1e-9 => Ok(s.ekf_from_base),
            Some(s) => Err(meta(
                &self.dir.join("ekf.csv"),
                format!(
                    "no EKF sample for frame {index} (t = {t:.3} s): the nearest is at {:.3} s, \
                     more than half a frame away",
                    s.time_s
                ),
            )),
            None => Err(meta(&self.dir.join("ekf.csv"), "no EKF samples")),
        }
    }

    /// Frame `index`'s colour and depth images.
    pub fn images(&self, index: usize) -> Result<(RgbImage, DepthImage), DatasetError> {
        let stem = self.stem(index)?;
        let size = Some((self.camera.width, self.camera.height));
        let rgb = load_rgb_png(&self.dir.join("rgb").join(format!("{stem}.png")), size)?;
        let depth = load_depth_png(
            &self.dir.join("depth").join(format!("{stem}.png")),
            1000.0,
            size,
        )?;
        Ok((rgb, depth))
    }

    /// The true `camera_from_base` of every frame from `truth.csv`, if the folder has one
    /// (generated sequences).
    pub fn truth(&self) -> Result<Option<Vec<Pose>>, DatasetError> {
        let path = self.dir.join("truth.csv");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let mut poses = vec![None; self.len()];
        for (k, line) in text.lines().enumerate().skip(1) {
            let v: Vec<f64> = line
                .split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| meta(&path, format!("line {}: {e}", k + 1)))?;
            if v.len() != 8 || v.iter().any(|x| !x.is_finite()) {
                return Err(meta(&path, format!("line {}: expected 8 numbers", k + 1)));
            }
            let frame = v[0] as usize;
            if let Some(slot) = poses.get_mut(frame) {
                let q = Quat::from_xyzw(v[4] as f32, v[5] as f32, v[6] as f32, v[7] as f32);
                *slot = Some(Pose::new(
                    q.normalize(),
                    Vec3::new(v[1] as f32, v[2] as f32, v[3] as f32),
                ));
            }
        }
        poses
            .into_iter()
            .enumerate()
            .map(|(k, p)| p.ok_or_else(|| meta(&path, format!("no pose for frame {k}"))))
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}

/// The simulated onboard EKF: the true base pose in the frame where the robot started,
/// carried off by a drift that grows over the sequence: a constant horizontal velocity
/// bias, a random walk on it, and a constant yaw rate bias, all smooth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfDrift {
    /// Samples per second.
    pub rate_hz: f64,
    /// The first sample's time (seconds), so that samples fall between frames.
    pub time_offset_s: f64,
    /// The horizontal velocity bias, m/s (its direction drawn from the seed).
    pub drift_m_per_s: f32,
    /// The random walk on the velocity, m/s per √s.
    pub walk_m_per_s_sqrt_s: f32,
    /// The yaw rate bias, rad/s (its sign drawn from the seed).
    pub yaw_drift_rad_per_s: f32,
    /// Seed of the drift's directions and walk.
    pub seed: u64,
}

impl Default for EkfDrift {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            time_offset_s: 0.003,
            drift_m_per_s: 0.02,
            walk_m_per_s_sqrt_s: 0.01,
            yaw_drift_rad_per_s: 0.02,
            seed: 11,
        }
    }
}

/// One simulated click pair for the registration: a point on the robot's model (its base
/// frame) and where the labeller put it in the frame (camera frame, from the 3D view).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClickPair {
    /// The model point, base frame, metres.
    pub model_m: [f32; 3],
    /// The clicked frame point, camera frame, metres (`frame_px` clicks are in pixels
    /// and take the depth there instead).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub frame_m: Option<[f32; 3]>,
    /// The clicked pixel (x, y) of the frame, whose depth gives the point.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub frame_px: Option<[f32; 2]>,
}

/// `pairs.json`: the clicks of the coarse registration of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClickFile {
    /// The frame the clicks are on.
    pub frame: usize,
    /// The pairs (at least three).
    pub pairs: Vec<ClickPair>,
}

/// Writes the first `frames` frames of `seq` into `dir` in the recorded layout, with an
/// EKF simulated by `drift`, the truth in `truth.csv` and simulated clicks on frame 0 in
/// `pairs.json` (five link origins, each off by up to 1.5 cm). Returns the frames written.
pub fn write_recorded_sequence(
    dir: &Path,
    seq: &LumberSynthSequence,
    frames: usize,
    drift: &EkfDrift,
) -> Result<usize, DatasetError> {
    for sub in ["rgb", "depth", "joints"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let scenario = seq.scenario();
    let robot = seq.robot();
    let frames = frames.min(seq.len());
    let c = scenario.camera;
    let camera = CameraFile::new(&c, scenario.fps);
    let path = dir.join("camera.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&camera).map_err(|e| io(&path, e))?,
    )
    .map_err(|e| io(&path, e))?;
    let names = robot.joint_names();
    let mut truth = String::from("frame,x,y,z,qx,qy,qz,qw\n");
    for k in 0..frames {
        let frame = seq.frame(k)?;
        let stem = format!("{k:03}");
        if let Some(rgb) = &frame.rgb {
            write_rgb_png(&dir.join("rgb").join(format!("{stem}.png")), rgb)?;
        }
        if let Some(depth) = &frame.depth {
            let mm = super::image::depth_to_units(depth.depth_m(), 1000.0);
            write_u16_png(
                &dir.join("depth").join(format!("{stem}.png")),
                c.width,
                c.height,
                &mm,
            )?;
        }
        let t = (k as f64 / scenario.fps) as f32;
        let (camera_from_base, q) = scenario.state_at(robot, t);
        let joints = JointsFile {
            joints: names
                .iter()
                .zip(&q)
                .map(|(n, v)| (n.to_string(), f64::from(*v)))
                .collect(),
        };
        let path = dir.join("joints").join(format!("{stem}.json"));
        std::fs::write(
            &path,
            serde_json::to_string(&joints).map_err(|e| io(&path, e))?,
        )
        .map_err(|e| io(&path, e))?;
        truth.push_str(&pose_row(k.to_string(), &camera_from_base));
        truth.push('\n');
    }
    let path = dir.join("truth.csv");
    std::fs::write(&path, truth).map_err(|e| io(&path, e))?;
    let duration_s = frames as f64 / scenario.fps;
    let mut ekf = String::from("time_s,x,y,z,qx,qy,qz,qw\n");
    for s in simulate_ekf(seq, duration_s, drift) {
        ekf.push_str(&pose_row(format!("{:.6}", s.time_s), &s.ekf_from_base));
        ekf.push('\n');
    }
    let path = dir.join("ekf.csv");
    std::fs::write(&path, ekf).map_err(|e| io(&path, e))?;
    let clicks = simulated_clicks(seq, drift.seed)?;
    let path = dir.join("pairs.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&clicks).map_err(|e| io(&path, e))?,
    )
    .map_err(|e| io(&path, e))?;
    Ok(frames)
}

/// The simulated EKF's samples over `[0, duration_s)` (plus one past the end, so the last
/// frame has a neighbour on both sides).
pub fn simulate_ekf(
    seq: &LumberSynthSequence,
    duration_s: f64,
    drift: &EkfDrift,
) -> Vec<EkfSample> {
    let scenario = seq.scenario();
    let robot = seq.robot();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(drift.seed ^ 0xE4F0_0D51_F7A1_3C29);
    let heading: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let yaw_sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let mut velocity = Vec3::new(heading.cos(), heading.sin(), 0.0) * drift.drift_m_per_s;
    let base0_inverse = scenario.state_at(robot, 0.0).0.inverse();
    let dt = 1.0 / drift.rate_hz.max(1.0);
    let mut position = Vec3::ZERO;
    let mut samples = Vec::new();
    let mut t = drift.time_offset_s;
    let mut last_t = 0.0f64;
    while t < duration_s + dt {
        let step = (t - last_t) as f32;
        let walk = drift.walk_m_per_s_sqrt_s * step.sqrt();
        velocity += Vec3::new(
            walk * standard_normal(&mut rng),
            walk * standard_normal(&mut rng),
            0.0,
        );
        position += velocity * step;
        last_t = t;
        // The EKF's frame is the base's at the start: z up, as the robot's frame.
        let ekf_from_drifted = Pose::new(
            Quat::from_rotation_z(yaw_sign * drift.yaw_drift_rad_per_s * t as f32),
            position,
        );
        let true_pose = base0_inverse.compose(&scenario.state_at(robot, t as f32).0);
        samples.push(EkfSample {
            time_s: t,
            ekf_from_base: ekf_from_drifted.compose(&true_pose),
        });
        t += dt;
    }
    samples
}

/// Five link origins of frame 0 (torso and four spread over the tree), the model side at
/// the identity base pose and the clicked side off by up to 1.5 cm, as a labeller clicks.
fn simulated_clicks(seq: &LumberSynthSequence, seed: u64) -> Result<ClickFile, DatasetError> {
    let robot = seq.robot();
    let (camera_from_base, q) = seq.scenario().state_at(robot, 0.0);
    let bad = |e: crate::robot::RobotError| meta(Path::new(seq.name()), e.to_string());
    let model = robot.forward_kinematics(&Pose::IDENTITY, &q).map_err(bad)?;
    let seen = robot
        .forward_kinematics(&camera_from_base, &q)
        .map_err(bad)?;
    let n = robot.links.len();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xC11C_5EED);
    let pairs = [0, n / 4, n / 2, 3 * n / 4, n - 1]
        .iter()
        .map(|&k| {
            let jitter = Vec3::new(
                rng.random_range(-0.015..0.015),
                rng.random_range(-0.015..0.015),
                rng.random_range(-0.015..0.015),
            );
            ClickPair {
                model_m: model[k].translation.to_array(),
                frame_m: Some((seen[k].translation + jitter).to_array()),
                frame_px: None,
            }
        })
        .collect();
    Ok(ClickFile { frame: 0, pairs })
}
