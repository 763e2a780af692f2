//! Training pairs for the counter-hypothetical classifier (§3.4.2): an observation of a
//! random synthetic scene and a hypothesis of the object in it, labelled positive when
//! the hypothesis is close to the truth and negative when it is clearly not.
//!
//! Pair `i` of a [`PairSpec`] is a function of `(spec, i)` alone, so a stream of pairs
//! is made one at a time (in parallel, in any order) and never held in memory.
//!
//! **The scene.** One object, its shape drawn from the [`ShapeSet`] (a built-in object
//! scaled by 0.7–1.3 along each axis, or a random primitive), at a uniformly random
//! orientation, 0.45–1.0 m away; with probability 0.6 one or two boards or posts between
//! it and the camera, placed to hide part of it; with probability 0.3 a second random
//! object beside it; a wall 1.2–2.5 m away. The light direction, ambient level, object,
//! wall and clutter colours are random; depth has the generator's Kinect-like noise.
//!
//! **The hypothesis and its label.** Half the pairs (by default) are positives: the truth
//! perturbed within the [`PositiveBand`], at most 1 cm (a random direction) and 5° (a
//! random axis) unless a wider band is asked for, so as not to doubt a tracking set's
//! spread. Negatives are of four kinds ([`NegativeKind`]): translated 5–15 cm; rotated
//! 30–180°; both; or, as hard negatives, turned 180° about one of the object's axes (the
//! flips of symmetric-looking objects). A negative whose ADD-S from the truth is under a
//! tenth of the object's diameter looks like the truth (a symmetry of the shape) and is
//! drawn again.
//!
//! **The observation** is a window of the YCB-Video camera around the hypothesis' crop,
//! rendered at `frame_px` pixels a side: the same crop the evidence models take from a
//! full frame, at the resolution they resample it to.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::LearnError;
use super::input::CROP_MARGIN;
use crate::dataset::synth::{
    DepthNoise, Lighting, Occluder, OccluderShape, SYNTH_CAMERA, Trajectory, noisy_depth,
    occluder_mesh, render_scene, shade_lit,
};
use crate::dataset::{DepthImage, Frame, LabelImage, ObjectPose};
use crate::geometry::{BoxPx, PinholeCamera, Pose, so3_exp, uniform_rotation};
use crate::mesh::{TriangleMesh, builtin};
use crate::session::Mode;

/// Which shapes a stream draws its objects from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeSet {
    /// The built-in objects (scaled), cuboids, cylinders and bowls: what the shipped
    /// models learn from.
    Training,
    /// Tori, ellipsoids and capsule-like revolved profiles, none of which training sees:
    /// the held-out test of an object-agnostic model.
    HeldOut,
    /// Only the mesh files given, at their own size: per-object fine-tuning.
    Files,
}

/// What a stream of pairs is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PairSpec {
    /// Seed of every random choice.
    pub seed: u64,
    /// RGB-D, or RGB (the observation then has no depth).
    pub mode: Mode,
    /// The shapes drawn.
    pub shapes: ShapeSet,
    /// Mesh files added to the shapes (drawn as often as each built-in).
    pub mesh_files: Vec<std::path::PathBuf>,
    /// Side of the observed window, pixels.
    pub frame_px: u32,
    /// Probability that boards or posts hide part of the object.
    pub occlusion: f64,
    /// Share of the pairs that are negatives (the autoencoder's stream has none: it
    /// learns from the truth).
    pub negatives: f64,
    /// How far from the truth a positive may be.
    pub positive: PositiveBand,
}

/// How far from the truth a positive hypothesis may be: moved by up to `translation_m`
/// (a random direction) and turned by up to `rotation_deg` (a random axis), each amount
/// uniform. It must stay short of the nearest negatives (5 cm, 30°).
///
/// The band is absolute, while a negative is only kept when its ADD-S from the truth is
/// at least a tenth of the object's diameter. So on an object a few centimetres across,
/// a wide band's positive can be farther from the truth, by ADD-S, than a kept negative:
/// the wider the band, the more such pairs contradict each other.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PositiveBand {
    /// The largest translation of a positive, metres.
    pub translation_m: f32,
    /// The largest rotation of a positive, degrees.
    pub rotation_deg: f32,
}

impl Default for PositiveBand {
    fn default() -> Self {
        Self {
            translation_m: 0.01,
            rotation_deg: 5.0,
        }
    }
}

impl PositiveBand {
    /// An error unless the band is a finite, non-negative one short of the negatives.
    pub fn validate(&self) -> Result<(), LearnError> {
        let (t, r) = (self.translation_m, self.rotation_deg);
        if !(t.is_finite() && (0.0..NEAREST_NEGATIVE_M).contains(&t)) {
            return Err(LearnError::Spec(format!(
                "the positives' translation {t} m is outside [0, {NEAREST_NEGATIVE_M}) (the negatives start at {NEAREST_NEGATIVE_M} m)"
            )));
        }
        if !(r.is_finite() && (0.0..NEAREST_NEGATIVE_DEG).contains(&r)) {
            return Err(LearnError::Spec(format!(
                "the positives' rotation {r}° is outside [0, {NEAREST_NEGATIVE_DEG}) (the negatives start at {NEAREST_NEGATIVE_DEG}°)"
            )));
        }
        Ok(())
    }
}

/// The smallest translation of a translated negative, metres.
const NEAREST_NEGATIVE_M: f32 = 0.05;
/// The smallest rotation of a rotated negative, degrees.
const NEAREST_NEGATIVE_DEG: f32 = 30.0;

impl Default for PairSpec {
    fn default() -> Self {
        Self {
            seed: 0,
            mode: Mode::Rgbd,
            shapes: ShapeSet::Training,
            mesh_files: Vec::new(),
            frame_px: 64,
            occlusion: 0.6,
            negatives: 0.5,
            positive: PositiveBand::default(),
        }
    }
}

/// How a negative hypothesis differs from the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NegativeKind {
    /// Translated 5–15 cm.
    Translation,
    /// Rotated 30–180°.
    Rotation,
    /// Both.
    Both,
    /// Turned 180° about one of the object's axes.
    Flip,
}

/// One training pair.
#[derive(Debug, Clone)]
pub struct Pair {
    /// The observation: a window around the hypothesis' crop.
    pub frame: Frame,
    /// The object's mesh (object frame, metres).
    pub mesh: Arc<TriangleMesh>,
    /// A name for the shape (`mug`, `cuboid`, …).
    pub shape: &'static str,
    /// The true pose, camera frame.
    pub truth: Pose,
    /// The hypothesis.
    pub hypothesis: Pose,
    /// `None` for a positive, else how it is negative.
    pub negative: Option<NegativeKind>,
    /// Share of the object's pixels hidden by occluders.
    pub occluded: f64,
}

impl Pair {
    /// The label the classifier learns: 1 for a negative (to be doubted), 0 for a positive.
    pub fn doubt_label(&self) -> f32 {
        if self.negative.is_some() { 1.0 } else { 0.0 }
    }
}

/// Makes the pairs of a [`PairSpec`].
#[derive(Debug)]
pub struct PairGenerator {
    spec: PairSpec,
    files: Vec<Arc<TriangleMesh>>,
}

/// Model points used to compare poses (ADD-S).
const COMPARE_POINTS: usize = 200;

impl PairGenerator {
    /// The generator of `spec`, its mesh files loaded.
    pub fn new(spec: PairSpec) -> Result<Self, LearnError> {
        if !(16..=512).contains(&spec.frame_px) {
            return Err(LearnError::Spec(format!(
                "frame_px {} is outside 16..=512",
                spec.frame_px
            )));
        }
        for (name, p) in [("occlusion", spec.occlusion), ("negatives", spec.negatives)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(LearnError::Spec(format!(
                    "the pairs' {name} probability {p} is outside [0, 1]"
                )));
            }
        }
        spec.positive.validate()?;
        let files = spec
            .mesh_files
            .iter()
            .map(|p| {
                crate::dataset::synth::load_mesh_file(p)
                    .map(Arc::new)
                    .map_err(|e| LearnError::Io {
                        path: p.clone(),
                        message: e.to_string(),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if spec.shapes == ShapeSet::Files && files.is_empty() {
            return Err(LearnError::Spec(
                "the shapes `files` need at least one mesh file".into(),
            ));
        }
        Ok(Self { spec, files })
    }

    /// Its specification.
    pub fn spec(&self) -> &PairSpec {
        &self.spec
    }

    /// Pair `index` of the stream.
    pub fn pair(&self, index: u64) -> Result<Pair, LearnError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            self.spec.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x7061_6972,
        );
        let (shape, mesh) = self.draw_shape(&mut rng);
        let points = {
            let mut r = Xoshiro256PlusPlus::seed_from_u64(rng.random());
            mesh.sample_surface(COMPARE_POINTS, &mut r)
        };
        let diameter = mesh.diameter().max(1e-3);
        let truth = Pose::new(uniform_rotation(&mut rng), {
            let z = rng.random_range(0.45f32..1.0);
            Vec3::new(
                rng.random_range(-0.12f32..0.12) * z,
                rng.random_range(-0.1f32..0.1) * z,
                z,
            )
        });
        let negative =
            rng.random_bool(self.spec.negatives)
                .then(|| match rng.random_range(0..10) {
                    0..=2 => NegativeKind::Translation,
                    3..=5 => NegativeKind::Rotation,
                    6..=7 => NegativeKind::Both,
                    _ => NegativeKind::Flip,
                });
        let hypothesis = match negative {
            None => perturb(
                &truth,
                self.spec.positive.translation_m,
                self.spec.positive.rotation_deg.to_radians(),
                &mut rng,
            ),
            Some(kind) => {
                let mut kind = kind;
                let mut h = truth;
                for attempt in 0..16 {
                    if attempt == 8 {
                        // A shape alike under every rotation tried: move it instead.
                        kind = NegativeKind::Translation;
                    }
                    h = negative_of(&truth, kind, &mut rng);
                    let d = crate::eval::add_s(&points, &h, &truth);
                    if d >= 0.1 * f64::from(diameter) {
                        break;
                    }
                }
                h
            }
        };
        let (frame, occluded) = self.observe(index, &mesh, &truth, &hypothesis, &mut rng)?;
        Ok(Pair {
            frame,
            mesh,
            shape,
            truth,
            hypothesis,
            negative,
            occluded,
        })
    }

    fn draw_shape(&self, rng: &mut Xoshiro256PlusPlus) -> (&'static str, Arc<TriangleMesh>) {
        let files = self.files.len();
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        match self.spec.shapes {
            ShapeSet::Training => {
                let choices = 8 + files;
                let pick = (u(0.0, 1.0) * choices as f32) as usize;
                let scale = Vec3::new(u(0.7, 1.3), u(0.7, 1.3), u(0.7, 1.3));
                match pick.min(choices - 1) {
                    k @ 0..=4 => {
                        let name = builtin::NAMES[k];
                        // The built-ins exist by construction.
                        let mesh = builtin::by_name(name).unwrap_or_default();
                        (name, Arc::new(mesh.scaled(scale)))
                    }
                    5 => (
                        "cuboid",
                        Arc::new(builtin::cuboid(Vec3::new(
                            u(0.03, 0.2),
                            u(0.03, 0.2),
                            u(0.03, 0.2),
                        ))),
                    ),
                    6 => (
                        "cylinder",
                        Arc::new(builtin::can(u(0.02, 0.06), u(0.04, 0.2))),
                    ),
                    7 => ("bowl", Arc::new(builtin::bowl(u(0.04, 0.1), 0.005))),
                    k => ("file", self.files[k - 8].clone()),
                }
            }
            ShapeSet::HeldOut => match (u(0.0, 3.0) as usize).min(2) {
                0 => (
                    "torus",
                    Arc::new(builtin::torus(u(0.03, 0.07), u(0.01, 0.025), 32, 16)),
                ),
                1 => (
                    "ellipsoid",
                    Arc::new(builtin::icosphere(
                        2,
                        Vec3::new(u(0.04, 0.16), u(0.04, 0.16), u(0.04, 0.16)),
                    )),
                ),
                _ => {
                    let (r, h) = (u(0.02, 0.05), u(0.05, 0.14));
                    let profile: Vec<(f32, f32)> = (0..=12)
                        .map(|k| {
                            let t = k as f32 / 12.0;
                            let a = std::f32::consts::PI * t;
                            (r * (0.35 + 0.65 * a.sin()), h * (t - 0.5))
                        })
                        .collect();
                    ("capsule", Arc::new(builtin::revolve(&profile, 32)))
                }
            },
            ShapeSet::Files => {
                let pick = (u(0.0, 1.0) * files as f32) as usize;
                ("file", self.files[pick.min(files - 1)].clone())
            }
        }
    }

    /// The observed window around the hypothesis' crop, and the share of the object
    /// hidden.
    fn observe(
        &self,
        index: u64,
        mesh: &TriangleMesh,
        truth: &Pose,
        hypothesis: &Pose,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<(Frame, f64), LearnError> {
        let full = SYNTH_CAMERA;
        let side = self.spec.frame_px;
        let window = window_box(&full, mesh, hypothesis).ok_or_else(|| {
            LearnError::Data(format!("pair {index}: the hypothesis is behind the camera"))
        })?;
        let camera = full.crop(&window, side, side);
        let (center, radius) = mesh.bounding_sphere();
        let radius = radius.max(0.01);
        let c = truth.transform_point(center);
        let mut occluders = Vec::new();
        if rng.random_bool(self.spec.occlusion) {
            for _ in 0..rng.random_range(1..=2) {
                let f = rng.random_range(0.35f32..0.8);
                let post = rng.random_bool(0.5);
                let (long, short) = (
                    rng.random_range(2.0f32..5.0) * radius * f,
                    rng.random_range(0.3f32..1.2) * radius * f,
                );
                let size = if post {
                    Vec3::new(short, long, 0.02)
                } else {
                    Vec3::new(long, short, 0.02)
                };
                let lateral = Vec3::new(
                    rng.random_range(-1.2f32..1.2) * radius * f,
                    rng.random_range(-1.2f32..1.2) * radius * f,
                    0.0,
                );
                let tilt = Quat::from_rotation_z(rng.random_range(-0.5f32..0.5));
                occluders.push(Occluder {
                    size,
                    shape: OccluderShape::Box,
                    trajectory: Trajectory::fixed(Pose::new(tilt, c * f + lateral)),
                });
            }
        }
        let occluder_meshes: Vec<TriangleMesh> =
            occluders.iter().map(|o| occluder_mesh(o, 0.0)).collect();
        let distractor = rng.random_bool(0.3).then(|| {
            let m = builtin::cuboid(Vec3::new(
                rng.random_range(0.03f32..0.15),
                rng.random_range(0.03f32..0.15),
                rng.random_range(0.03f32..0.15),
            ));
            let dir = rng.random_range(0.0f32..std::f32::consts::TAU);
            let offset = Vec3::new(dir.cos(), dir.sin(), rng.random_range(-0.5f32..1.0))
                * radius
                * rng.random_range(1.6f32..2.6);
            (m, Pose::new(uniform_rotation(rng), c + offset))
        });
        let wall_m = rng.random_range(1.2f32..2.5);
        let mut objects: Vec<(&TriangleMesh, Pose, u16)> = vec![(mesh, *truth, 1)];
        if let Some((m, p)) = &distractor {
            objects.push((m, *p, 2));
        }
        let (depth, labels) =
            render_scene(&camera, wall_m, objects, &occluders, &occluder_meshes, 0.0);
        // The object's pixels without the occluders, for the hidden share.
        let (_, alone) = render_scene(&camera, wall_m, [(mesh, *truth, 1)], &[], &[], 0.0);
        let visible = labels.iter().filter(|&&l| l == 1).count();
        let whole = alone.iter().filter(|&&l| l == 1).count();
        let occluded = if whole == 0 {
            0.0
        } else {
            1.0 - visible as f64 / whole as f64
        };
        let colour = |rng: &mut Xoshiro256PlusPlus| -> [u8; 3] {
            [
                rng.random_range(20..=235),
                rng.random_range(20..=235),
                rng.random_range(20..=235),
            ]
        };
        let colours = [colour(rng), colour(rng)];
        let lighting = Lighting {
            light: Vec3::new(
                rng.random_range(-0.8f32..0.8),
                rng.random_range(-0.8f32..0.8),
                1.0,
            ),
            ambient: rng.random_range(0.2f32..0.5),
            diffuse: rng.random_range(0.4f32..0.8),
            wall: colour(rng),
            wall_m,
            clutter: colour(rng),
            noise: rng.random_range(1.0f32..5.0),
        };
        let rgb = shade_lit(&camera, &depth, &labels, &colours, &lighting, rng);
        let noise = DepthNoise {
            // Holes scaled to the window's share of a full frame.
            holes_per_frame: 0.3,
            ..DepthNoise::default()
        };
        let measured = noisy_depth(&camera, &depth, &noise, rng);
        let depth = match self.spec.mode {
            Mode::Rgbd => Some(
                DepthImage::new(side, side, measured)
                    .map_err(|e| LearnError::Data(format!("pair {index}: {e}")))?,
            ),
            Mode::Rgb => None,
        };
        let frame = Frame {
            index: 0,
            time_s: 0.0,
            camera,
            depth,
            rgb: Some(rgb),
            labels: Some(LabelImage {
                width: side,
                height: side,
                labels,
            }),
            source: Default::default(),
            detections: Vec::new(),
            pose_estimates: Vec::new(),
            ground_truth: vec![ObjectPose {
                object: "object".into(),
                camera_from_object: *truth,
            }],
        };
        Ok((frame, occluded))
    }
}

/// The crop box (in `camera`'s image) of `hypothesis` the evidence models take, without
/// clipping to the image.
fn window_box(camera: &PinholeCamera, mesh: &TriangleMesh, hypothesis: &Pose) -> Option<BoxPx> {
    let (center, radius) = mesh.bounding_sphere();
    let c = hypothesis.transform_point(center);
    if c.z <= radius + 0.01 {
        return None;
    }
    let u = camera.fx * c.x / c.z + camera.cx;
    let v = camera.fy * c.y / c.z + camera.cy;
    let half = CROP_MARGIN as f32 * camera.fx.max(camera.fy) * radius / c.z;
    Some(BoxPx::new(u - half, v - half, u + half, v + half))
}

/// A random unit vector.
fn direction(rng: &mut Xoshiro256PlusPlus) -> Vec3 {
    loop {
        let v = Vec3::new(
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

/// `pose` moved by at most `max_m` and turned by at most `max_rad`.
fn perturb(pose: &Pose, max_m: f32, max_rad: f32, rng: &mut Xoshiro256PlusPlus) -> Pose {
    let t = direction(rng) * rng.random_range(0.0..=max_m);
    let r = so3_exp(direction(rng) * rng.random_range(0.0..=max_rad));
    Pose::new((r * pose.rotation).normalize(), pose.translation + t)
}

/// A negative of `kind` for `truth`.
fn negative_of(truth: &Pose, kind: NegativeKind, rng: &mut Xoshiro256PlusPlus) -> Pose {
    let far_t =
        |rng: &mut Xoshiro256PlusPlus| direction(rng) * rng.random_range(NEAREST_NEGATIVE_M..0.15);
    let far_r = |rng: &mut Xoshiro256PlusPlus| {
        so3_exp(
            direction(rng)
                * rng.random_range(NEAREST_NEGATIVE_DEG.to_radians()..std::f32::consts::PI),
        )
    };
    let near = perturb(truth, 0.01, 0.0, rng);
    match kind {
        NegativeKind::Translation => Pose::new(truth.rotation, truth.translation + far_t(rng)),
        NegativeKind::Rotation => {
            Pose::new((far_r(rng) * truth.rotation).normalize(), near.translation)
        }
        NegativeKind::Both => Pose::new(
            (far_r(rng) * truth.rotation).normalize(),
            truth.translation + far_t(rng),
        ),
        NegativeKind::Flip => {
            let axis = [Vec3::X, Vec3::Y, Vec3::Z][rng.random_range(0..3)];
            // About the object's own axis: R · Rot(axis, π).
            let flip = Quat::from_axis_angle(axis, std::f32::consts::PI);
            Pose::new((truth.rotation * flip).normalize(), near.translation)
        }
    }
}
