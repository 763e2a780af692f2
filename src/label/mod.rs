//! Labelling recorded robot sequences as chapter 4.5 of the dissertation does: a coarse
//! registration of one frame from clicked point pairs refined by ICP ([`register_frame`]),
//! then one of the three ways of §4.5.2 to carry it to every frame ([`label_sequence`]):
//!
//! - [`Pipeline::Icp`]: ICP on every frame, each started from the last frame's result;
//!   follows the depth, so it jitters and is pulled onto occluders when the robot's
//!   visibility changes (§4.5.2.1).
//! - [`Pipeline::Ekf`]: the onboard EKF's base pose mapped into the camera by the
//!   registration (`camera_from_ekf`); smooth, but drifts (§4.5.2.2).
//! - [`Pipeline::IcpEkf`]: the EKF's pose refined by ICP on keyframes every
//!   `keyframe_interval` frames; keyframes that fail the automatic checks (ICP fitness and
//!   RMSE, and the overlay: how much of the robot rendered at the refined pose agrees with
//!   the frame's depth where nothing is in front of it) or that the labeller rejects are
//!   dropped; each kept keyframe measures the EKF's drift, a rigid correction in the EKF's
//!   frame, which is interpolated between kept keyframes (slerp on its rotation, linear on
//!   its translation) and applied to every frame's EKF pose (§4.5.2.3).
//!
//! [`write_labels`] then makes the labels (§4.5.3): every link's pose by forward kinematics,
//! the segmentation by rendering the robot (where nothing in the frame is in front of it)
//! and each link's box from it, in the LUMBER layout. [`label_errors`] measures labels
//! against a generated sequence's truth at the links' joint locations (the link frames'
//! origins): the comparison the dissertation could not make for want of ground truth.
//! [`LabelSession`] holds everything a labelling depends on, so that a saved session
//! replays to the same labels.

mod pipeline;
mod write;

pub use pipeline::{Keyframe, LabelRun, label_sequence};
pub use write::{LabelErrors, label_errors, write_labels};

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::dataset::DatasetError;
use crate::dataset::recorded::{ClickFile, RecordedSequence};
use crate::geometry::{PinholeCamera, Pose};
use crate::register::{
    DepthCloud, IcpParams, IcpReport, IcpTarget, RegisterError, align_pairs, icp,
    render_robot_depth, robot_surface_in_base,
};
use crate::robot::Robot;

/// Why a labelling failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabelError {
    /// A file of the sequence is missing or wrong.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The registration of a frame failed.
    #[error("frame {frame}: {source}")]
    Register {
        /// The frame.
        frame: usize,
        /// Why.
        source: RegisterError,
    },
    /// A parameter or input out of range.
    #[error("{0}")]
    Params(String),
}

/// The three ways of §4.5.2 to carry a registration to every frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Pipeline {
    /// ICP on every frame, started from the frame before.
    #[serde(rename = "icp")]
    Icp,
    /// The EKF's base pose through the registration.
    #[serde(rename = "ekf")]
    Ekf,
    /// The EKF's pose corrected by ICP keyframes, the drift interpolated between them.
    #[default]
    #[serde(rename = "icp+ekf")]
    IcpEkf,
}

impl Pipeline {
    /// All three, in the order of §4.5.2.
    pub const ALL: [Pipeline; 3] = [Pipeline::Icp, Pipeline::Ekf, Pipeline::IcpEkf];

    /// Its name on the command line and in files (`icp`, `ekf`, `icp+ekf`).
    pub fn name(self) -> &'static str {
        match self {
            Pipeline::Icp => "icp",
            Pipeline::Ekf => "ekf",
            Pipeline::IcpEkf => "icp+ekf",
        }
    }

    /// The pipeline called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// A labelling's parameters (serde, with defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelParams {
    /// Which of the three pipelines.
    pub pipeline: Pipeline,
    /// Frames between keyframes (`icp+ekf`; the dissertation's 25).
    pub keyframe_interval: usize,
    /// The registration's ICP.
    pub icp: IcpParams,
    /// Every how many pixels the rendered robot is sampled for ICP's model cloud.
    pub model_stride: u32,
    /// Every how many pixels the frame's depth is sampled for ICP's target cloud.
    pub frame_stride: u32,
    /// Depths beyond this are left out of the frame's cloud (the background), metres.
    pub max_range_m: f32,
    /// A keyframe is dropped when ICP matched less than this share of the model's points …
    pub min_fitness: f32,
    /// … or its RMSE is above this (metres) …
    pub max_rmse_m: f32,
    /// … or less than this share of the robot's unoccluded rendered pixels agree with the
    /// frame's depth (within `overlay_tolerance_m`).
    pub min_overlay_agreement: f32,
    /// Leave out of ICP's model cloud the robot's pixels that the frame shows something in
    /// front of (at the start pose), so that hidden parts are not matched to whatever is
    /// near them.
    pub visible_only: bool,
    /// The depth agreement of the overlay check and of `visible_only`, metres.
    pub overlay_tolerance_m: f32,
    /// Keyframes the labeller rejected by looking at the overlay (frame indices).
    pub rejected_keyframes: Vec<usize>,
    /// Keyframes the labeller kept although an automatic check failed.
    pub accepted_keyframes: Vec<usize>,
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            pipeline: Pipeline::IcpEkf,
            keyframe_interval: 25,
            icp: IcpParams::default(),
            model_stride: 2,
            frame_stride: 2,
            max_range_m: 4.0,
            min_fitness: 0.6,
            max_rmse_m: 0.02,
            min_overlay_agreement: 0.8,
            visible_only: true,
            overlay_tolerance_m: 0.03,
            rejected_keyframes: Vec::new(),
            accepted_keyframes: Vec::new(),
        }
    }
}

impl LabelParams {
    /// Checks the ranges, naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), LabelError> {
        let bad = |m: &str| Err(LabelError::Params(m.into()));
        self.icp
            .validate()
            .map_err(|e| LabelError::Params(e.to_string()))?;
        if self.keyframe_interval == 0 {
            return bad("keyframe_interval must be at least 1");
        }
        if self.model_stride == 0 || self.frame_stride == 0 {
            return bad("model_stride and frame_stride must be at least 1");
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0) {
            return bad("max_range_m must be a positive number of metres");
        }
        if !((0.0..=1.0).contains(&self.min_fitness)
            && (0.0..=1.0).contains(&self.min_overlay_agreement))
        {
            return bad("min_fitness and min_overlay_agreement must be in [0, 1]");
        }
        if !(self.max_rmse_m > 0.0 && self.overlay_tolerance_m > 0.0) {
            return bad("max_rmse_m and overlay_tolerance_m must be positive");
        }
        Ok(())
    }
}

/// Everything a labelling depends on besides the recorded files: the clicks and the
/// parameters, manual keyframe decisions included. Saved as JSON, it replays to the same
/// labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelSession {
    /// The clicks of the coarse registration.
    pub clicks: ClickFile,
    /// The parameters.
    #[serde(default)]
    pub params: LabelParams,
}

/// A frame's registration: the clicks' closed-form alignment and ICP's refinement of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// The frame registered.
    pub frame: usize,
    /// `camera_from_base` from the clicked pairs alone.
    pub coarse: Pose,
    /// ICP from there; its `target_from_source` is the registration's `camera_from_base`.
    pub icp: IcpReport,
}

impl Registration {
    /// The registered `camera_from_base`.
    pub fn camera_from_base(&self) -> Pose {
        self.icp.target_from_source
    }
}

/// The frame's point clouds and joints, ready for ICP.
pub(crate) struct FrameInput {
    pub joints: Vec<f32>,
    pub depth: crate::dataset::DepthImage,
    pub target: IcpTarget,
}

pub(crate) fn frame_input(
    seq: &RecordedSequence,
    robot: &Robot,
    index: usize,
    params: &LabelParams,
) -> Result<FrameInput, LabelError> {
    let joints = seq.joints(index, robot)?;
    let (_, depth) = seq.images(index)?;
    let register = |source| LabelError::Register {
        frame: index,
        source,
    };
    let cloud = DepthCloud::from_depth(
        &seq.camera(),
        &depth,
        params.frame_stride,
        params.max_range_m,
    )
    .map_err(register)?;
    let target = IcpTarget::new(cloud).map_err(register)?;
    Ok(FrameInput {
        joints,
        depth,
        target,
    })
}

/// ICP of the robot, rendered at `start` and the frame's joints, against the frame.
pub(crate) fn icp_at(
    robot: &Robot,
    camera: &PinholeCamera,
    input: &FrameInput,
    start: &Pose,
    params: &LabelParams,
    frame: usize,
) -> Result<IcpReport, LabelError> {
    let register = |source| LabelError::Register { frame, source };
    let model = if params.visible_only {
        visible_surface_in_base(robot, camera, &input.depth, start, &input.joints, params)
    } else {
        robot_surface_in_base(robot, camera, start, &input.joints, params.model_stride)
    }
    .map_err(register)?;
    if model.is_empty() {
        return Err(register(RegisterError::Degenerate(
            "the robot is not in view at the start pose".into(),
        )));
    }
    icp(&model.points_in_camera, &input.target, start, &params.icp).map_err(register)
}

/// How a pixel of the robot's rendering compares with the frame's measured depth there:
/// what the overlay shows, what the overlay check counts, what `visible_only` and the
/// segmentation leave out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverlayPixel {
    /// No link is rendered there.
    Off,
    /// The frame has no depth there.
    NoDepth,
    /// Something in the frame is nearer than the rendering by more than the tolerance:
    /// the robot is hidden there.
    Hidden,
    /// The measured depth is within the tolerance of the rendering.
    Agrees,
    /// The frame sees farther than the rendering: the robot is not where it is drawn.
    SeenThrough,
}

impl OverlayPixel {
    /// Classifies a pixel rendered at `rendered_m` (0: no link) and measured at
    /// `measured_m` (0 or non-finite: no depth).
    pub fn of(rendered_m: f32, measured_m: f32, tolerance_m: f32) -> Self {
        if rendered_m <= 0.0 {
            Self::Off
        } else if !(measured_m.is_finite() && measured_m > 0.0) {
            Self::NoDepth
        } else if measured_m < rendered_m - tolerance_m {
            Self::Hidden
        } else if (measured_m - rendered_m).abs() <= tolerance_m {
            Self::Agrees
        } else {
            Self::SeenThrough
        }
    }
}

/// The robot's surface rendered at `camera_from_base` as ICP's model cloud (base frame),
/// without the pixels where the frame's depth is nearer than the rendering by more than
/// `overlay_tolerance_m`: what an occluder hides of the robot is not in the frame's cloud
/// either, so only the side the frame can show is registered (§4.5.1).
fn visible_surface_in_base(
    robot: &Robot,
    camera: &PinholeCamera,
    frame_depth: &crate::dataset::DepthImage,
    camera_from_base: &Pose,
    joints: &[f32],
    params: &LabelParams,
) -> Result<DepthCloud, RegisterError> {
    let mut rendered = render_robot_depth(robot, camera, camera_from_base, joints)?;
    for (r, &d) in rendered.depth_m_mut().iter_mut().zip(frame_depth.depth_m()) {
        if OverlayPixel::of(*r, d, params.overlay_tolerance_m) == OverlayPixel::Hidden {
            *r = 0.0;
        }
    }
    let cloud = DepthCloud::from_depth(camera, &rendered, params.model_stride, f32::MAX)?;
    Ok(cloud.transformed(&camera_from_base.inverse()))
}

/// The share of the robot's pixels, rendered at `camera_from_base`, whose measured depth
/// agrees with the rendering within `tolerance_m`, among those where the frame shows no
/// surface in front of the robot (occluded pixels say nothing): what a labeller sees in
/// the overlay. 0 when the robot is out of view.
pub fn overlay_agreement(
    robot: &Robot,
    camera: &PinholeCamera,
    depth: &crate::dataset::DepthImage,
    camera_from_base: &Pose,
    joints: &[f32],
    tolerance_m: f32,
) -> Result<f32, RegisterError> {
    let rendered = render_robot_depth(robot, camera, camera_from_base, joints)?;
    let (mut agree, mut disagree) = (0usize, 0usize);
    for (&r, &d) in rendered.depth_m().iter().zip(depth.depth_m()) {
        match OverlayPixel::of(r, d, tolerance_m) {
            OverlayPixel::Agrees => agree += 1,
            OverlayPixel::SeenThrough => disagree += 1,
            OverlayPixel::Off | OverlayPixel::NoDepth | OverlayPixel::Hidden => {}
        }
    }
    Ok(if agree + disagree == 0 {
        0.0
    } else {
        agree as f32 / (agree + disagree) as f32
    })
}

/// Registers the frame of `clicks`: aligns the clicked pairs in closed form (model points
/// in the base frame against frame points, given in metres or as pixels whose depth
/// gives the point), then refines that by ICP (§4.5.1). Errors on fewer than three pairs,
/// a pixel without depth, or an ICP that fails, naming the frame.
pub fn register_frame(
    seq: &RecordedSequence,
    robot: &Robot,
    clicks: &ClickFile,
    params: &LabelParams,
) -> Result<Registration, LabelError> {
    params.validate()?;
    let frame = clicks.frame;
    let input = frame_input(seq, robot, frame, params)?;
    let camera = seq.camera();
    let mut model = Vec::new();
    let mut seen = Vec::new();
    for (k, pair) in clicks.pairs.iter().enumerate() {
        let point = match (pair.frame_m, pair.frame_px) {
            (Some(m), _) => Vec3::from(m),
            (None, Some([x, y])) => {
                let depth = (x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0)
                    .then(|| input.depth.at(x.round() as u32, y.round() as u32))
                    .flatten()
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .ok_or_else(|| {
                        LabelError::Params(format!(
                            "click {k} on frame {frame}: no depth at pixel ({x}, {y})"
                        ))
                    })?;
                camera.back_project(glam::Vec2::new(x, y), depth)
            }
            (None, None) => {
                return Err(LabelError::Params(format!(
                    "click {k} on frame {frame} has neither `frame_m` nor `frame_px`"
                )));
            }
        };
        model.push(Vec3::from(pair.model_m));
        seen.push(point);
    }
    let coarse =
        align_pairs(&model, &seen).map_err(|source| LabelError::Register { frame, source })?;
    let icp = icp_at(robot, &camera, &input, &coarse, params, frame)?;
    Ok(Registration { frame, coarse, icp })
}
