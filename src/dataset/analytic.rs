//! Built-in sequences for the analytic evidence model: a small object moving smoothly in
//! front of a camera, with detector boxes, a depth image of its bounding sphere, noisy
//! per-frame pose estimates (with the symmetry flips a real network makes) and an optional
//! occlusion interval.
//!
//! Named scenarios (`analytic:NAME`):
//! - `flip`: trackers start around the pose turned by 180° about the symmetry axis (the
//!   symmetric-banana failure of ch. 1) and must recover;
//! - `track`: trackers start from the detector box (the normal start) and must follow;
//! - `occlusion`: as `track`, with 70 % of the object hidden for frames 20–39.

use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{DepthImage, Detection, Frame, ObjectPose};
use crate::evidence::{AnalyticEvidence, AnalyticEvidenceParams};
use crate::geometry::{BoxPx, PinholeCamera, Pose};

/// Parameters of an analytic scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnalyticScenarioParams {
    /// Name of the tracked object.
    pub object: String,
    /// Number of frames.
    pub frames: usize,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Radius of the object's bounding sphere, metres.
    pub radius_m: f64,
    /// Distance of the trajectory's centre from the camera, metres.
    pub distance_m: f64,
    /// Amplitude of the sideways motion, metres.
    pub sway_m: f64,
    /// Angular speed of the object's spin, radians per second.
    pub spin_rad_s: f64,
    /// First and one-past-last frame of the occlusion interval.
    pub occluded_frames: [usize; 2],
    /// Visible fraction inside the occlusion interval.
    pub occluded_visible: f64,
    /// Start the trackers around the 180°-flipped pose instead of from the box.
    pub start_flipped: bool,
    /// Pose-estimator noise: translation σ (metres).
    pub estimate_sigma_translation_m: f64,
    /// Pose-estimator noise: rotation σ (radians).
    pub estimate_sigma_rotation_rad: f64,
    /// Probability that the pose estimator returns the flipped pose.
    pub estimate_flip_probability: f64,
    /// Evidence-model parameters.
    pub evidence: AnalyticEvidenceParams,
}

impl Default for AnalyticScenarioParams {
    fn default() -> Self {
        Self {
            object: "banana".into(),
            frames: 60,
            fps: 30.0,
            radius_m: 0.04,
            distance_m: 0.8,
            sway_m: 0.05,
            spin_rad_s: 0.3,
            occluded_frames: [0, 0],
            occluded_visible: 0.3,
            start_flipped: false,
            estimate_sigma_translation_m: 0.01,
            estimate_sigma_rotation_rad: 0.1,
            estimate_flip_probability: 0.2,
            evidence: AnalyticEvidenceParams::default(),
        }
    }
}

impl AnalyticScenarioParams {
    /// The parameters of a named scenario (`flip`, `track`, `occlusion`).
    pub fn named(name: &str) -> Option<Self> {
        let base = Self::default();
        match name {
            "flip" => Some(Self {
                start_flipped: true,
                ..base
            }),
            "track" => Some(base),
            "occlusion" => Some(Self {
                occluded_frames: [20, 40],
                ..base
            }),
            _ => None,
        }
    }

    /// The names accepted by [`AnalyticScenarioParams::named`].
    pub const NAMES: [&'static str; 3] = ["flip", "track", "occlusion"];
}

/// A generated sequence with the model that scores it.
#[derive(Debug, Clone)]
pub struct AnalyticScenario {
    /// The frames.
    pub frames: Vec<Frame>,
    /// The evidence model that knows the hidden truth.
    pub evidence: AnalyticEvidence,
    /// Where trackers should start, when the scenario prescribes it (the flipped pose).
    pub initial_guess: Option<Pose>,
    /// The parameters it was made from.
    pub params: AnalyticScenarioParams,
}

/// The small camera used by analytic scenarios (160×120).
pub const ANALYTIC_CAMERA: PinholeCamera = PinholeCamera {
    fx: 200.0,
    fy: 200.0,
    cx: 80.0,
    cy: 60.0,
    width: 160,
    height: 120,
};

impl AnalyticScenario {
    /// Generates the scenario; `seed` drives the pose-estimator noise only.
    pub fn generate(params: AnalyticScenarioParams, seed: u64) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xA11A_17C5);
        let camera = ANALYTIC_CAMERA;
        let radius_m = params.radius_m as f32;
        let tilt = Quat::from_euler(glam::EulerRot::XYZ, 0.4, -0.3, 0.2);
        let mut frames = Vec::with_capacity(params.frames);
        let mut truth = Vec::with_capacity(params.frames);
        let mut visible = Vec::with_capacity(params.frames);
        for index in 0..params.frames {
            let time_s = index as f64 / params.fps;
            let t = time_s;
            let camera_from_object = Pose::new(
                (Quat::from_rotation_y((params.spin_rad_s * t) as f32) * tilt).normalize(),
                Vec3::new(
                    (params.sway_m * (0.8 * t).sin()) as f32,
                    (0.5 * params.sway_m * (0.5 * t).sin()) as f32,
                    (params.distance_m + 0.3 * params.sway_m * (0.3 * t).sin()) as f32,
                ),
            );
            let occluded = (params.occluded_frames[0]..params.occluded_frames[1]).contains(&index);
            let v = if occluded {
                params.occluded_visible as f32
            } else {
                1.0
            };
            truth.push(camera_from_object);
            visible.push(v);
            frames.push(Frame {
                index,
                time_s,
                camera,
                depth: Some(sphere_depth(
                    &camera,
                    camera_from_object.translation,
                    radius_m,
                )),
                rgb: None,
                labels: None,
                source: Default::default(),
                detections: sphere_box(&camera, camera_from_object.translation, radius_m)
                    .map(|bbox| Detection {
                        object: params.object.clone(),
                        bbox,
                        score: 1.0,
                    })
                    .into_iter()
                    .collect(),
                pose_estimates: Vec::new(),
                ground_truth: vec![ObjectPose {
                    object: params.object.clone(),
                    camera_from_object,
                }],
            });
        }
        let evidence = AnalyticEvidence::new(params.evidence.clone(), truth.clone(), visible);
        for (frame, camera_from_object) in frames.iter_mut().zip(&truth) {
            let noisy = camera_from_object.perturb(
                params.estimate_sigma_translation_m as f32,
                params.estimate_sigma_rotation_rad as f32,
                &mut rng,
            );
            let estimate = if rng.random_bool(params.estimate_flip_probability.clamp(0.0, 1.0)) {
                evidence.flipped(&noisy)
            } else {
                noisy
            };
            frame.pose_estimates.push(ObjectPose {
                object: params.object.clone(),
                camera_from_object: estimate,
            });
        }
        let initial_guess =
            (params.start_flipped && !truth.is_empty()).then(|| evidence.flipped(&truth[0]));
        Self {
            frames,
            evidence,
            initial_guess,
            params,
        }
    }
}

/// The detector box of a sphere: the projection of its centre ± its apparent radius.
fn sphere_box(camera: &PinholeCamera, center: Vec3, radius_m: f32) -> Option<BoxPx> {
    let c = camera.project(center)?;
    let r = Vec2::new(camera.fx, camera.fy) * (radius_m / center.z);
    BoxPx::new(c.x - r.x, c.y - r.y, c.x + r.x, c.y + r.y).clipped(camera.width, camera.height)
}

/// A depth image of a sphere in front of an empty background (missing depth elsewhere).
fn sphere_depth(camera: &PinholeCamera, center: Vec3, radius_m: f32) -> DepthImage {
    let mut image = DepthImage::missing(camera.width, camera.height);
    let depth_m = image.depth_m_mut();
    for y in 0..camera.height {
        for x in 0..camera.width {
            let ray = camera
                .back_project(Vec2::new(x as f32, y as f32), 1.0)
                .normalize_or_zero();
            // Ray–sphere intersection: |s·ray − c|² = r².
            let b = ray.dot(center);
            let disc = b * b - (center.length_squared() - radius_m * radius_m);
            if disc >= 0.0 {
                let s = b - disc.sqrt();
                if s > 0.0 {
                    depth_m[(y * camera.width + x) as usize] = s * ray.z;
                }
            }
        }
    }
    image
}
