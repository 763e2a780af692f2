//! A simulated detector: the 2D boxes and per-frame 6D estimates a trained network (the
//! thesis uses PoseCNN) would give, made from a frame's ground truth, with its typical
//! errors, and seeded.
//!
//! For each object with a ground-truth pose the model is rendered at that pose; its
//! *visible* pixels are the label pixels when the frame has labels, else the rendered
//! pixels where the measured depth agrees within 2 cm. Then:
//! - **box**: the visible pixels' bounds, widened by `box_margin_px` and jittered by
//!   `N(0, box_sigma_px²)` per edge; **missed** when fewer than `min_visible_px` pixels are
//!   visible, or at random with `miss_probability`;
//! - **pose**: the truth perturbed by `N(0, σ_t²)`, `N(0, σ_r²)` in the tangent space,
//!   and by `N(0, σ_ray²)` along the viewing ray; turned by 180° about the object's flip
//!   axis with `flip_probability` (the symmetry flips a network makes); and replaced by a
//!   random orientation with `failure_probability`, or, when less than `occluded_below`
//!   of the object is visible, with `occlusion_failure_probability`; a failed estimate's
//!   translation is further off by `N(0, σ_fail²)` per axis.
//!
//! Two presets: [`DetectorParams::posecnn`] (the default), calibrated to PoseCNN's
//! published accuracy, and [`DetectorParams::ideal`], the near-perfect detector of
//! earlier versions.
//!
//! The random draws of frame `i` and object `k` come from a generator seeded by
//! `(seed, i, k)`, so a frame's detections do not depend on which frames were read before.

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{Detection, Frame, ObjectPose};
use crate::geometry::{BoxPx, Pose, standard_normal, standard_normal6, uniform_rotation};
use crate::mesh::TriangleMesh;
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

/// Parameters of the simulated detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorParams {
    /// Jitter of each box edge, pixels.
    pub box_sigma_px: f32,
    /// Margin added around the visible pixels, pixels.
    pub box_margin_px: f32,
    /// Fewer visible pixels than this: the object is missed.
    pub min_visible_px: usize,
    /// Probability of missing a visible object.
    pub miss_probability: f64,
    /// Translation noise of the 6D estimate, metres, per axis.
    pub translation_sigma_m: f32,
    /// Further translation noise along the viewing ray, metres: the depth an RGB network
    /// regresses is its largest translation error. Drawn only when positive.
    pub ray_sigma_m: f32,
    /// Rotation noise of the 6D estimate, radians.
    pub rotation_sigma_rad: f32,
    /// Probability of a 180° flip about the object's flip axis.
    pub flip_probability: f64,
    /// Visible share below which occlusion failures happen.
    pub occluded_below: f64,
    /// Probability of a random orientation when occluded.
    pub occlusion_failure_probability: f64,
    /// Probability of a random orientation at any visibility (the failures on small and
    /// thin objects that do not depend on occlusion).
    pub failure_probability: f64,
    /// Translation noise of a failed estimate (either kind), metres, per axis: a failed
    /// estimate is off in place too. Drawn only when positive.
    pub failure_translation_sigma_m: f32,
}

impl Default for DetectorParams {
    /// [`DetectorParams::posecnn`].
    fn default() -> Self {
        Self::posecnn()
    }
}

impl DetectorParams {
    /// A detector as good as PoseCNN from RGB on YCB-Video: its 6D estimates reach about
    /// PoseCNN's published AUCs (ADD ≈ 0.54, ADD-S ≈ 0.76 up to 10 cm) over the
    /// benchmark's frames (`tests/detector_calibration.rs` measures them), with the
    /// failures concentrated on occluded objects. Boxes are as [`ideal`](Self::ideal)'s:
    /// PoseCNN publishes no box statistics to calibrate them to.
    pub fn posecnn() -> Self {
        Self {
            translation_sigma_m: 0.008,
            ray_sigma_m: 0.02,
            rotation_sigma_rad: 0.15,
            flip_probability: 0.2,
            occluded_below: 0.7,
            occlusion_failure_probability: 0.5,
            failure_probability: 0.1,
            failure_translation_sigma_m: 0.055,
            ..Self::ideal()
        }
    }

    /// The simulated detector of earlier versions (`--detector ideal`): right to 1 cm and
    /// 0.1 rad but for 20 % flips and half of the estimates of objects less than half
    /// visible; far better than any published detector.
    pub fn ideal() -> Self {
        Self {
            box_sigma_px: 2.0,
            box_margin_px: 2.0,
            min_visible_px: 50,
            miss_probability: 0.0,
            translation_sigma_m: 0.01,
            ray_sigma_m: 0.0,
            rotation_sigma_rad: 0.1,
            flip_probability: 0.2,
            occluded_below: 0.5,
            occlusion_failure_probability: 0.5,
            failure_probability: 0.0,
            failure_translation_sigma_m: 0.0,
        }
    }
}

/// An object the detector knows.
#[derive(Debug, Clone, Copy)]
pub struct DetectorObject<'a> {
    /// Its name in the frames.
    pub name: &'a str,
    /// Its mesh (object frame, metres).
    pub mesh: &'a TriangleMesh,
    /// Its value in the frames' label images, if any.
    pub label: Option<u16>,
    /// The axis (object frame) of its 180° flips, `None` for no flips.
    pub flip_axis: Option<Vec3>,
}

/// The axis of a mesh's largest bounding-box extent: the one a flip of an elongated
/// object turns it about without changing its outline much.
pub fn longest_axis(mesh: &TriangleMesh) -> Vec3 {
    let e = mesh.bounds().map(|b| b.extent()).unwrap_or(Vec3::Z);
    if e.x >= e.y && e.x >= e.z {
        Vec3::X
    } else if e.y >= e.z {
        Vec3::Y
    } else {
        Vec3::Z
    }
}

/// The simulated detector.
#[derive(Debug, Clone, Default)]
pub struct SimulatedDetector {
    /// Its parameters.
    pub params: DetectorParams,
    /// The seed of its errors.
    pub seed: u64,
}

impl SimulatedDetector {
    /// The boxes and 6D estimates for `frame`'s objects that have a ground truth.
    pub fn detect(
        &self,
        frame: &Frame,
        objects: &[DetectorObject<'_>],
    ) -> (Vec<Detection>, Vec<ObjectPose>) {
        let p = &self.params;
        let camera = frame.camera;
        let w = camera.width as usize;
        let mut detections = Vec::new();
        let mut estimates = Vec::new();
        let mut crops = DepthCrops::new();
        let mut renderer = CpuRenderer::new();
        for (k, object) in objects.iter().enumerate() {
            let Some(truth) = frame.ground_truth(object.name).copied() else {
                continue;
            };
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(
                self.seed
                    ^ (frame.index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ (k as u64).wrapping_mul(0xD1B5_4A32_D192_ED03),
            );
            if renderer
                .render(
                    object.mesh,
                    CropCameras::Shared(&camera),
                    &[truth],
                    &mut crops,
                )
                .is_err()
            {
                continue;
            }
            let rendered = crops.crop(0);
            let full = rendered.iter().filter(|&&r| r > 0.0).count();
            let visible_at = |i: usize| -> bool {
                match (&frame.labels, object.label) {
                    (Some(labels), Some(label)) => labels.labels.get(i) == Some(&label),
                    _ => {
                        let r = rendered[i];
                        r > 0.0
                            && frame
                                .depth
                                .as_ref()
                                .and_then(|d| d.depth_m().get(i).copied())
                                .is_some_and(|d| d > 0.0 && (d - r).abs() < 0.02)
                    }
                }
            };
            let mut visible = 0usize;
            let mut bounds: Option<(usize, usize, usize, usize)> = None;
            for i in 0..rendered.len() {
                if visible_at(i) {
                    visible += 1;
                    let (x, y) = (i % w, i / w);
                    bounds = Some(match bounds {
                        None => (x, y, x, y),
                        Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
                    });
                }
            }
            let missed =
                visible < p.min_visible_px || rng.random_bool(p.miss_probability.clamp(0.0, 1.0));
            if let (Some((x0, y0, x1, y1)), false) = (bounds, missed) {
                let mut jitter = || p.box_sigma_px * standard_normal(&mut rng);
                let m = p.box_margin_px;
                detections.push(Detection {
                    object: object.name.to_string(),
                    bbox: BoxPx::new(
                        x0 as f32 - 0.5 - m + jitter(),
                        y0 as f32 - 0.5 - m + jitter(),
                        x1 as f32 + 0.5 + m + jitter(),
                        y1 as f32 + 0.5 + m + jitter(),
                    ),
                    score: 1.0,
                });
            }
            let visible_share = if full > 0 {
                visible as f64 / full as f64
            } else {
                0.0
            };
            let mut noisy = truth.perturb(p.translation_sigma_m, p.rotation_sigma_rad, &mut rng);
            if p.ray_sigma_m > 0.0 {
                let ray = truth.translation.normalize_or(Vec3::Z);
                noisy.translation += ray * (p.ray_sigma_m * standard_normal(&mut rng));
            }
            let failed = (visible_share < p.occluded_below
                && rng.random_bool(p.occlusion_failure_probability.clamp(0.0, 1.0)))
                || (p.failure_probability > 0.0
                    && rng.random_bool(p.failure_probability.clamp(0.0, 1.0)));
            let estimate = if failed {
                let rotation = uniform_rotation(&mut rng);
                if p.failure_translation_sigma_m > 0.0 {
                    let (v, _) = standard_normal6(&mut rng);
                    noisy.translation += Vec3::from(v) * p.failure_translation_sigma_m;
                }
                Pose::new(rotation, noisy.translation)
            } else {
                match object.flip_axis {
                    Some(axis) if rng.random_bool(p.flip_probability.clamp(0.0, 1.0)) => Pose::new(
                        (noisy.rotation * Quat::from_axis_angle(axis, std::f32::consts::PI))
                            .normalize(),
                        noisy.translation,
                    ),
                    _ => noisy,
                }
            };
            estimates.push(ObjectPose {
                object: object.name.to_string(),
                camera_from_object: estimate,
            });
        }
        (detections, estimates)
    }
}
