//! The synthetic sequence generator: built-in objects moving on smooth trajectories
//! behind occluders, rendered into depth with a Kinect-like noise model, shaded RGB,
//! labels, detector boxes and per-frame pose estimates with the failures a real network
//! makes.
//!
//! Named scenarios (`builtin:NAME`, listed by [`SynthScenario::NAMES`]):
//! - `occluded-mug`: a mug turning about its axis while a board sweeps across in front of
//!   it, hiding then revealing the handle side (ambiguous while the handle is hidden);
//! - `banana-flip`: a banana first seen with its middle hidden behind a post (its flip is
//!   as plausible as the truth), the post sliding off to the side over the first second;
//! - `box-shelf`, `can-pole`, `bowl-open`: a box behind a shelf, a can with a pole
//!   passing in front, an unoccluded bowl;
//! - `long-pole`: `can-pole` for 2,000 frames (67 s; every motion in it is periodic, so
//!   the can stays in view): the debugger's long-sequence case;
//! - `cloth-bowl`: a bowl behind a waving cloth-like sheet; `thrown-bag`: a mug with a bag
//!   thrown across in front of it; `mug-and-can`: two tracked objects, the can passing in
//!   front of the mug;
//! - `bench-00` … `bench-19`: the benchmark set, every built-in object behind four
//!   occluder layouts.
//!
//! Every frame is a function of (scenario, frame index): noise is seeded per frame.

use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::detector::{DetectorObject, DetectorParams, SimulatedDetector};
use super::image::{LabelImage, RgbImage};
use super::{DatasetError, DepthImage, Frame, ObjectInfo, ObjectPose, Sequence};
use crate::geometry::{PinholeCamera, Pose, standard_normal};
use crate::mesh::{TriangleMesh, builtin};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

/// A rigid motion: `pose(t) = (t₀ + v t + ½ a t² + sway · sin(2π f t) x̂, exp(ω t) R₀)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The pose at `t = 0` (camera frame).
    pub start: Pose,
    /// Linear velocity, metres per second (camera frame).
    pub velocity_m_s: Vec3,
    /// Angular velocity, radians per second (camera frame).
    pub angular_velocity_rad_s: Vec3,
    /// Amplitude of a sideways oscillation, metres.
    pub sway_m: f32,
    /// Frequency of the oscillation, Hz.
    pub sway_hz: f32,
    /// Constant acceleration (gravity for a thrown object: +y is down), m/s².
    pub acceleration_m_s2: Vec3,
}

impl Trajectory {
    /// A pose that does not move.
    pub fn fixed(start: Pose) -> Self {
        Self {
            start,
            velocity_m_s: Vec3::ZERO,
            angular_velocity_rad_s: Vec3::ZERO,
            sway_m: 0.0,
            sway_hz: 0.0,
            acceleration_m_s2: Vec3::ZERO,
        }
    }

    /// The pose at time `t_s`.
    pub fn at(&self, t_s: f32) -> Pose {
        let sway = self.sway_m * (std::f32::consts::TAU * self.sway_hz * t_s).sin();
        let rotation =
            crate::geometry::so3_exp(self.angular_velocity_rad_s * t_s) * self.start.rotation;
        Pose::new(
            rotation.normalize(),
            self.start.translation
                + self.velocity_m_s * t_s
                + 0.5 * self.acceleration_m_s2 * t_s * t_s
                + Vec3::X * sway,
        )
    }
}

/// A tracked object of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthObject {
    /// The object's name: a built-in object (see [`builtin::NAMES`]), or any name when
    /// `mesh_file` gives the mesh.
    pub name: String,
    /// A mesh file (OBJ, PLY in millimetres, glTF/GLB) to load instead of the built-in.
    pub mesh_file: Option<std::path::PathBuf>,
    /// Its motion.
    pub trajectory: Trajectory,
    /// Its colour in the RGB image.
    pub color: [u8; 3],
}

/// The shape of an occluder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OccluderShape {
    /// A box: boards, shelves, posts, poles.
    Box,
    /// A cloth-like sheet in its local xy plane, waving along x: displacement
    /// `amplitude · sin(2π (x/wavelength − frequency · t))` along its normal.
    Sheet {
        /// Wave amplitude, metres.
        amplitude_m: f32,
        /// Wavelength, metres.
        wavelength_m: f32,
        /// Wave frequency, Hz.
        frequency_hz: f32,
    },
    /// A bag: an ellipsoid of the given extents.
    Bag,
}

/// An occluder: a shape of the given size (metres) on a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Occluder {
    /// Full extents, metres (a sheet's thickness is ignored).
    pub size: Vec3,
    /// Its shape.
    pub shape: OccluderShape,
    /// Its motion.
    pub trajectory: Trajectory,
}

/// The depth sensor's noise (after Nguyen et al., 2012, for the Kinect).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthNoise {
    /// Axial σ at 0.4 m, metres.
    pub sigma_base_m: f32,
    /// Growth of σ with `(z − 0.4)²`, per metre.
    pub sigma_quadratic: f32,
    /// Quantisation step, metres.
    pub quantum_m: f32,
    /// Probability of losing a pixel on a depth discontinuity.
    pub edge_dropout: f64,
    /// Mean number of holes per frame.
    pub holes_per_frame: f64,
    /// Depths beyond this are not measured, metres.
    pub max_range_m: f32,
}

impl Default for DepthNoise {
    fn default() -> Self {
        Self {
            sigma_base_m: 0.0012,
            sigma_quadratic: 0.0019,
            quantum_m: 0.001,
            edge_dropout: 0.5,
            holes_per_frame: 2.0,
            max_range_m: 4.0,
        }
    }
}

/// A synthetic scenario: what is where, and how it is seen.
#[derive(Debug, Clone)]
pub struct SynthScenario {
    /// Its name (`builtin:NAME` without the prefix).
    pub name: String,
    /// The camera.
    pub camera: PinholeCamera,
    /// Number of frames.
    pub frames: usize,
    /// Frame rate, Hz.
    pub fps: f64,
    /// The tracked objects.
    pub objects: Vec<SynthObject>,
    /// The occluders.
    pub occluders: Vec<Occluder>,
    /// Distance of the background wall, metres.
    pub background_m: f32,
    /// Depth noise.
    pub noise: DepthNoise,
    /// Seed of every random choice (noise, detector errors).
    pub seed: u64,
}

/// The length of `builtin:long-pole`, frames.
pub const LONG_FRAMES: usize = 2000;

/// The camera of the synthetic scenarios: YCB-Video's intrinsics at 640×480.
pub const SYNTH_CAMERA: PinholeCamera = PinholeCamera::YCB_VIDEO;

fn upright(tilt_rad: f32) -> Quat {
    // Built-in objects have their axis along z; turn it to point up (−y), its top tilted
    // towards the camera by `tilt_rad`.
    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2 + tilt_rad)
}

fn object(name: &str, trajectory: Trajectory, color: [u8; 3]) -> SynthObject {
    SynthObject {
        name: name.into(),
        mesh_file: None,
        trajectory,
        color,
    }
}

impl SynthScenario {
    /// The named scenarios.
    pub const NAMES: [&'static str; 9] = [
        "occluded-mug",
        "banana-flip",
        "box-shelf",
        "can-pole",
        "long-pole",
        "bowl-open",
        "cloth-bowl",
        "thrown-bag",
        "mug-and-can",
    ];

    /// Every scenario name `builtin:` accepts, the benchmark set included.
    pub fn all_names() -> Vec<String> {
        let mut names: Vec<String> = Self::NAMES.iter().map(|s| s.to_string()).collect();
        names.extend((0..20).map(|i| format!("bench-{i:02}")));
        names
    }

    /// The scenario called `name`.
    pub fn named(name: &str) -> Option<Self> {
        let base = |name: &str, objects, occluders| SynthScenario {
            name: name.into(),
            camera: SYNTH_CAMERA,
            frames: 60,
            fps: 30.0,
            objects,
            occluders,
            background_m: 1.4,
            noise: DepthNoise::default(),
            seed: 0x5EED,
        };
        let turning = |name: &str, z: f32, spin: f32, color| {
            object(
                name,
                Trajectory {
                    start: Pose::new(upright(0.35), Vec3::new(0.0, 0.02, z)),
                    velocity_m_s: Vec3::ZERO,
                    angular_velocity_rad_s: Vec3::new(0.0, spin, 0.0),
                    sway_m: 0.02,
                    sway_hz: 0.25,
                    acceleration_m_s2: Vec3::ZERO,
                },
                color,
            )
        };
        match name {
            "occluded-mug" => Some(base(
                name,
                vec![turning("mug", 0.7, 0.8, [200, 60, 50])],
                vec![Occluder {
                    size: Vec3::new(0.04, 0.4, 0.02),
                    shape: OccluderShape::Box,
                    trajectory: Trajectory {
                        start: Pose::from_translation(Vec3::new(0.12, 0.0, 0.5)),
                        velocity_m_s: Vec3::new(-0.1, 0.0, 0.0),
                        angular_velocity_rad_s: Vec3::ZERO,
                        sway_m: 0.0,
                        sway_hz: 0.0,
                        acceleration_m_s2: Vec3::ZERO,
                    },
                }],
            )),
            "banana-flip" => Some(base(
                name,
                vec![object(
                    "banana",
                    Trajectory {
                        start: Pose::new(
                            Quat::from_rotation_x(-0.5) * Quat::from_rotation_z(0.2),
                            Vec3::new(0.0, 0.0, 0.75),
                        ),
                        velocity_m_s: Vec3::new(0.01, 0.0, 0.0),
                        angular_velocity_rad_s: Vec3::new(0.0, 0.0, 0.1),
                        sway_m: 0.0,
                        sway_hz: 0.0,
                        acceleration_m_s2: Vec3::ZERO,
                    },
                    [230, 200, 40],
                )],
                vec![Occluder {
                    size: Vec3::new(0.06, 0.5, 0.02),
                    shape: OccluderShape::Box,
                    trajectory: Trajectory {
                        // In front of the banana's middle, sliding off to the side.
                        start: Pose::from_translation(Vec3::new(0.0, 0.0, 0.55)),
                        velocity_m_s: Vec3::new(0.12, 0.0, 0.0),
                        angular_velocity_rad_s: Vec3::ZERO,
                        sway_m: 0.0,
                        sway_hz: 0.0,
                        acceleration_m_s2: Vec3::ZERO,
                    },
                }],
            )),
            "box-shelf" => Some(base(
                name,
                vec![turning("box", 0.8, 0.4, [60, 120, 200])],
                vec![Occluder {
                    size: Vec3::new(0.5, 0.03, 0.3),
                    shape: OccluderShape::Box,
                    trajectory: Trajectory::fixed(Pose::from_translation(Vec3::new(
                        0.0, 0.06, 0.6,
                    ))),
                }],
            )),
            "can-pole" => Some(base(
                name,
                vec![turning("can", 0.75, 0.3, [180, 180, 190])],
                vec![Occluder {
                    size: Vec3::new(0.03, 0.6, 0.03),
                    shape: OccluderShape::Box,
                    trajectory: Trajectory {
                        start: Pose::from_translation(Vec3::new(0.0, 0.0, 0.5)),
                        velocity_m_s: Vec3::ZERO,
                        angular_velocity_rad_s: Vec3::ZERO,
                        sway_m: 0.12,
                        sway_hz: 0.4,
                        acceleration_m_s2: Vec3::ZERO,
                    },
                }],
            )),
            "long-pole" => Self::named("can-pole").map(|s| SynthScenario {
                name: name.into(),
                frames: LONG_FRAMES,
                ..s
            }),
            "cloth-bowl" => Some(base(
                name,
                vec![turning("bowl", 0.8, 0.2, [90, 170, 90])],
                vec![Occluder {
                    size: Vec3::new(0.3, 0.12, 0.0),
                    shape: OccluderShape::Sheet {
                        amplitude_m: 0.02,
                        wavelength_m: 0.15,
                        frequency_hz: 0.8,
                    },
                    trajectory: Trajectory::fixed(Pose::from_translation(Vec3::new(
                        0.0, 0.05, 0.6,
                    ))),
                }],
            )),
            "thrown-bag" => Some(base(
                name,
                vec![turning("mug", 0.75, 0.5, [200, 60, 50])],
                vec![Occluder {
                    size: Vec3::new(0.14, 0.1, 0.1),
                    shape: OccluderShape::Bag,
                    trajectory: Trajectory {
                        // Thrown from the left, flying across in front of the mug.
                        start: Pose::from_translation(Vec3::new(-0.2, 0.05, 0.55)),
                        velocity_m_s: Vec3::new(0.6, -1.2, 0.0),
                        angular_velocity_rad_s: Vec3::new(1.0, 2.0, 0.5),
                        sway_m: 0.0,
                        sway_hz: 0.0,
                        acceleration_m_s2: Vec3::new(0.0, 9.81, 0.0),
                    },
                }],
            )),
            "mug-and-can" => Some(base(
                name,
                vec![
                    turning("mug", 0.8, 0.6, [200, 60, 50]),
                    object(
                        "can",
                        Trajectory {
                            start: Pose::new(upright(0.3), Vec3::new(-0.12, 0.03, 0.68)),
                            velocity_m_s: Vec3::new(0.08, 0.0, 0.0),
                            angular_velocity_rad_s: Vec3::new(0.0, 0.3, 0.0),
                            sway_m: 0.0,
                            sway_hz: 0.0,
                            acceleration_m_s2: Vec3::ZERO,
                        },
                        [180, 180, 190],
                    ),
                ],
                vec![],
            )),
            "bowl-open" => Some(base(
                name,
                vec![turning("bowl", 0.75, 0.2, [90, 170, 90])],
                vec![],
            )),
            _ => {
                let i: usize = name.strip_prefix("bench-")?.parse().ok()?;
                if i >= 20 {
                    return None;
                }
                let object_name = builtin::NAMES[i % 5];
                let layout = i / 5;
                let occluders = match layout {
                    0 => vec![],
                    1 => vec![Occluder {
                        size: Vec3::new(0.5, 0.03, 0.3),
                        shape: OccluderShape::Box,
                        trajectory: Trajectory::fixed(Pose::from_translation(Vec3::new(
                            0.0, 0.05, 0.6,
                        ))),
                    }],
                    2 => vec![Occluder {
                        size: Vec3::new(0.03, 0.6, 0.03),
                        shape: OccluderShape::Box,
                        trajectory: Trajectory {
                            start: Pose::from_translation(Vec3::new(0.0, 0.0, 0.5)),
                            velocity_m_s: Vec3::ZERO,
                            angular_velocity_rad_s: Vec3::ZERO,
                            sway_m: 0.12,
                            sway_hz: 0.3,
                            acceleration_m_s2: Vec3::ZERO,
                        },
                    }],
                    _ => vec![Occluder {
                        size: Vec3::new(0.12, 0.4, 0.02),
                        shape: OccluderShape::Box,
                        trajectory: Trajectory::fixed(Pose::from_translation(Vec3::new(
                            0.05, 0.0, 0.55,
                        ))),
                    }],
                };
                let mut s = base(
                    name,
                    vec![turning(
                        object_name,
                        0.7 + 0.02 * (i % 4) as f32,
                        0.3 + 0.1 * layout as f32,
                        [200, 120, 60],
                    )],
                    occluders,
                );
                s.seed ^= i as u64 * 0x9E37_79B9;
                Some(s)
            }
        }
    }
}

/// A scenario as a [`Sequence`]: frames are rendered on demand.
pub struct SynthSequence {
    scenario: SynthScenario,
    meshes: Vec<TriangleMesh>,
    occluder_meshes: Vec<TriangleMesh>,
    objects: Vec<ObjectInfo>,
}

impl std::fmt::Debug for SynthSequence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SynthSequence")
            .field("name", &self.scenario.name)
            .finish()
    }
}

impl SynthSequence {
    /// The sequence of a scenario.
    pub fn new(scenario: SynthScenario) -> Result<Self, DatasetError> {
        let meshes = scenario
            .objects
            .iter()
            .map(|o| match &o.mesh_file {
                Some(path) => load_mesh_file(path).map_err(|e| DatasetError::Layout {
                    path: path.clone(),
                    message: e.to_string(),
                }),
                None => builtin::by_name(&o.name).map_err(|e| DatasetError::Layout {
                    path: format!("builtin:{}", scenario.name).into(),
                    message: e.to_string(),
                }),
            })
            .collect::<Result<Vec<_>, _>>()?;
        let occluder_meshes = scenario
            .occluders
            .iter()
            .map(|o| occluder_mesh(o, 0.0))
            .collect();
        let objects = scenario
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| ObjectInfo {
                name: o.name.clone(),
                label: Some(i as u16 + 1),
            })
            .collect();
        Ok(Self {
            scenario,
            meshes,
            occluder_meshes,
            objects,
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &SynthScenario {
        &self.scenario
    }

    /// The mesh of a tracked object.
    pub fn mesh(&self, object: &str) -> Option<&TriangleMesh> {
        self.objects
            .iter()
            .position(|o| o.name == object)
            .map(|i| &self.meshes[i])
    }
}

impl Sequence for SynthSequence {
    fn name(&self) -> &str {
        &self.scenario.name
    }

    fn len(&self) -> usize {
        self.scenario.frames
    }

    fn objects(&self) -> &[ObjectInfo] {
        &self.objects
    }

    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        let s = &self.scenario;
        if index >= s.frames {
            return Err(DatasetError::NoSuchFrame {
                sequence: s.name.clone(),
                index,
                len: s.frames,
            });
        }
        let camera = s.camera;
        let t = (index as f64 / s.fps) as f32;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            s.seed ^ (index as u64).wrapping_mul(0xA24B_AED4_963E_E407),
        );
        let truths: Vec<Pose> = s.objects.iter().map(|o| o.trajectory.at(t)).collect();
        let (depth, labels) = render_scene(
            &camera,
            s.background_m,
            self.meshes
                .iter()
                .zip(&truths)
                .enumerate()
                .map(|(i, (mesh, pose))| (mesh, *pose, i as u16 + 1)),
            &s.occluders,
            &self.occluder_meshes,
            t,
        );
        let ground_truth = s
            .objects
            .iter()
            .zip(&truths)
            .map(|(o, truth)| ObjectPose {
                object: o.name.clone(),
                camera_from_object: *truth,
            })
            .collect();
        let mut frame = sensed_frame(
            SensedScene {
                index,
                time_s: index as f64 / s.fps,
                camera,
                depth,
                labels,
                ground_truth,
            },
            &s.objects,
            &s.noise,
            &mut rng,
            &format!("builtin:{}", s.name),
        )?;
        // Boxes from the visible pixels and 6D estimates with a network's errors.
        let objects: Vec<DetectorObject<'_>> = s
            .objects
            .iter()
            .zip(&self.meshes)
            .enumerate()
            .map(|(i, (o, mesh))| DetectorObject {
                name: &o.name,
                mesh,
                label: Some(i as u16 + 1),
                flip_axis: builtin::flip_axis(&o.name),
            })
            .collect();
        let detector = SimulatedDetector {
            params: DetectorParams::default(),
            seed: s.seed,
        };
        let (detections, pose_estimates) = detector.detect(&frame, &objects);
        frame.detections = detections;
        frame.pose_estimates = pose_estimates;
        Ok(frame)
    }
}
/// A rendered scene before the sensor sees it.
pub(crate) struct SensedScene {
    pub(crate) index: usize,
    pub(crate) time_s: f64,
    pub(crate) camera: PinholeCamera,
    /// Clean depth, metres, and labels, as [`render_scene`] gives them.
    pub(crate) depth: Vec<f32>,
    pub(crate) labels: Vec<u16>,
    pub(crate) ground_truth: Vec<ObjectPose>,
}

/// The frame a sensor gives of `scene`: RGB shaded in `colours`, depth with `noise`
/// (both drawn from `rng`, in that order), the labels and the ground truth; no detections
/// yet. `source` names the sequence in errors.
pub(crate) fn sensed_frame(
    scene: SensedScene,
    colours: &[SynthObject],
    noise: &DepthNoise,
    rng: &mut Xoshiro256PlusPlus,
    source: &str,
) -> Result<Frame, DatasetError> {
    let SensedScene {
        index,
        time_s,
        camera,
        depth,
        labels,
        ground_truth,
    } = scene;
    let rgb = shade(&camera, &depth, &labels, colours, rng);
    let measured = noisy_depth(&camera, &depth, noise, rng);
    Ok(Frame {
        index,
        time_s,
        camera,
        depth: Some(
            DepthImage::new(camera.width, camera.height, measured).map_err(|e| {
                DatasetError::Layout {
                    path: source.into(),
                    message: e.to_string(),
                }
            })?,
        ),
        rgb: Some(rgb),
        labels: Some(LabelImage {
            width: camera.width,
            height: camera.height,
            labels,
        }),
        source: Default::default(),
        detections: Vec::new(),
        pose_estimates: Vec::new(),
        ground_truth,
    })
}

/// The clean depth (metres) and labels of a scene at time `t_s`: the front-most surface
/// per pixel of `objects` (mesh, pose, label) and of the occluders (label 0, sheets
/// waving), over a background at `background_m`.
pub(crate) fn render_scene<'a>(
    camera: &PinholeCamera,
    background_m: f32,
    objects: impl IntoIterator<Item = (&'a TriangleMesh, Pose, u16)>,
    occluders: &[Occluder],
    occluder_meshes: &[TriangleMesh],
    t_s: f32,
) -> (Vec<f32>, Vec<u16>) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut depth = vec![background_m; w * h];
    let mut labels = vec![0u16; w * h];
    let mut crops = DepthCrops::new();
    let mut renderer = CpuRenderer::new();
    let mut draw = |mesh: &TriangleMesh, pose: Pose, label: u16| {
        if mesh.triangles.is_empty() {
            return;
        }
        // The only failure is a non-finite pose, which trajectories never make.
        if renderer
            .render(mesh, CropCameras::Shared(camera), &[pose], &mut crops)
            .is_ok()
        {
            for (k, &d) in crops.crop(0).iter().enumerate() {
                if d > 0.0 && d < depth[k] {
                    depth[k] = d;
                    labels[k] = label;
                }
            }
        }
    };
    for (mesh, pose, label) in objects {
        draw(mesh, pose, label);
    }
    // Occluders carry label 0 like the background.
    for (mesh, o) in occluder_meshes.iter().zip(occluders) {
        // Sheets deform every frame; rigid shapes keep their mesh.
        let waving;
        let mesh = if matches!(o.shape, OccluderShape::Sheet { .. }) {
            waving = occluder_mesh(o, t_s);
            &waving
        } else {
            mesh
        };
        draw(mesh, o.trajectory.at(t_s), u16::MAX);
    }
    for l in labels.iter_mut() {
        if *l == u16::MAX {
            *l = 0;
        }
    }
    (depth, labels)
}

/// Loads a mesh by its file extension, as [`crate::mesh::load_mesh`] does (`.obj`, `.stl`,
/// `.gltf`, `.glb`), except that `.ply` is in millimetres, as BOP ships its models.
pub fn load_mesh_file(path: &std::path::Path) -> Result<TriangleMesh, crate::mesh::MeshError> {
    let ply = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
    if ply {
        crate::mesh::load_ply(path, 0.001).map(|p| p.mesh)
    } else {
        crate::mesh::load_mesh(path)
    }
}

/// The mesh of an occluder at time `t_s` (in its own frame).
pub(crate) fn occluder_mesh(o: &Occluder, t_s: f32) -> TriangleMesh {
    match o.shape {
        OccluderShape::Box => builtin::cuboid(o.size),
        OccluderShape::Bag => builtin::icosphere(2, o.size),
        OccluderShape::Sheet {
            amplitude_m,
            wavelength_m,
            frequency_hz,
        } => {
            let (nx, ny) = (24usize, 24usize);
            let mut mesh = TriangleMesh::default();
            for j in 0..=ny {
                for i in 0..=nx {
                    let x = o.size.x * (i as f32 / nx as f32 - 0.5);
                    let y = o.size.y * (j as f32 / ny as f32 - 0.5);
                    let phase =
                        std::f32::consts::TAU * (x / wavelength_m.max(1e-3) - frequency_hz * t_s);
                    mesh.positions
                        .push(Vec3::new(x, y, amplitude_m * phase.sin()));
                }
            }
            let at = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
            for j in 0..ny {
                for i in 0..nx {
                    let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                    // Both sides, so that back-face culling keeps the side facing the camera.
                    mesh.triangles
                        .extend([[a, b, c], [a, c, d], [a, c, b], [a, d, c]]);
                }
            }
            mesh
        }
    }
}

/// Depth with axial noise growing with z², quantisation, dropout at discontinuities and
/// holes; 0 marks a missing measurement.
pub(crate) fn noisy_depth(
    camera: &PinholeCamera,
    clean: &[f32],
    noise: &DepthNoise,
    rng: &mut Xoshiro256PlusPlus,
) -> Vec<f32> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let z = clean[k];
            let edge = [(1i32, 0i32), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(dx, dy)| {
                    let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                    nx >= 0
                        && ny >= 0
                        && (nx as usize) < w
                        && (ny as usize) < h
                        && (clean[ny as usize * w + nx as usize] - z).abs() > 0.03
                });
            if z > noise.max_range_m || (edge && rng.random_bool(noise.edge_dropout)) {
                continue;
            }
            let sigma = noise.sigma_base_m + noise.sigma_quadratic * (z - 0.4) * (z - 0.4);
            let d = z + sigma * standard_normal(rng);
            out[k] = (d / noise.quantum_m).round() * noise.quantum_m;
        }
    }
    // Holes: discs of 2–6 px radius, a Poisson number per frame.
    let mut holes = 0;
    let limit = (-noise.holes_per_frame).exp();
    let mut p = rng.random::<f64>();
    while p > limit && holes < 32 {
        holes += 1;
        p *= rng.random::<f64>();
    }
    for _ in 0..holes {
        let c = Vec2::new(
            rng.random_range(0.0..w as f32),
            rng.random_range(0.0..h as f32),
        );
        let r: f32 = rng.random_range(2.0..6.0);
        let (x0, x1) = ((c.x - r).max(0.0) as usize, ((c.x + r) as usize).min(w - 1));
        let (y0, y1) = ((c.y - r).max(0.0) as usize, ((c.y + r) as usize).min(h - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                if Vec2::new(x as f32, y as f32).distance(c) <= r {
                    out[y * w + x] = 0.0;
                }
            }
        }
    }
    out
}

/// How a scene is lit and what its background looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lighting {
    /// Direction towards the light, camera frame.
    pub(crate) light: Vec3,
    /// Ambient brightness.
    pub(crate) ambient: f32,
    /// Lambertian brightness at normal incidence.
    pub(crate) diffuse: f32,
    /// Colour of the background wall.
    pub(crate) wall: [u8; 3],
    /// Depth of the wall, metres: unlabelled pixels within 5 cm of it are wall.
    pub(crate) wall_m: f32,
    /// Colour of the other unlabelled surfaces (occluders).
    pub(crate) clutter: [u8; 3],
    /// σ of the per-channel image noise, grey levels.
    pub(crate) noise: f32,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            light: Vec3::new(-0.3, -0.5, 1.0),
            ambient: 0.35,
            diffuse: 0.65,
            wall: [150, 150, 145],
            wall_m: 1.4,
            clutter: [110, 90, 70],
            noise: 3.0,
        }
    }
}

/// The RGB image of a rendered scene under the default lighting.
pub(crate) fn shade(
    camera: &PinholeCamera,
    depth: &[f32],
    labels: &[u16],
    objects: &[SynthObject],
    rng: &mut Xoshiro256PlusPlus,
) -> RgbImage {
    let colours: Vec<[u8; 3]> = objects.iter().map(|o| o.color).collect();
    shade_lit(camera, depth, labels, &colours, &Lighting::default(), rng)
}

/// The RGB image of a rendered scene: Lambertian shading from depth normals, object
/// `l` (label `l ≥ 1`) in `colours[l − 1]`, with per-channel noise drawn from `rng`.
pub(crate) fn shade_lit(
    camera: &PinholeCamera,
    depth: &[f32],
    labels: &[u16],
    colours: &[[u8; 3]],
    lighting: &Lighting,
    rng: &mut Xoshiro256PlusPlus,
) -> RgbImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut rgb = vec![0u8; w * h * 3];
    let light = lighting.light.normalize_or_zero();
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let z = depth[k];
            let (xr, yd) = ((x + 1).min(w - 1), (y + 1).min(h - 1));
            // Normal from depth differences, in pixel-scaled units.
            let dzdx = (depth[y * w + xr] - z) * camera.fx / z.max(0.1);
            let dzdy = (depth[yd * w + x] - z) * camera.fy / z.max(0.1);
            let n = Vec3::new(-dzdx, -dzdy, 1.0).normalize_or_zero();
            let lambert = lighting.ambient + lighting.diffuse * n.dot(light).max(0.0);
            let base = match labels[k] {
                0 if (z - lighting.wall_m).abs() < 0.05 => lighting.wall,
                0 => lighting.clutter,
                l => colours
                    .get(l as usize - 1)
                    .copied()
                    .unwrap_or([255, 0, 255]),
            };
            for c in 0..3 {
                let v = f32::from(base[c]) * lambert + lighting.noise * standard_normal(rng);
                rgb[3 * k + c] = v.clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage {
        width: camera.width,
        height: camera.height,
        rgb,
    }
}
