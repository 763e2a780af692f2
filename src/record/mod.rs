//! Rerun recordings of tracker runs: the only module that knows Rerun.
//!
//! A [`Recorder`] writes one recording per run — to an `.rrd` file, a spawned viewer, a
//! viewer at a gRPC address, or a gRPC server of its own — with the entities and
//! timelines of DESIGN.md ("Recording conventions"):
//!
//! | entity | what | when |
//! |---|---|---|
//! | `/` | view coordinates (camera frame: x right, y down, z forward) | static |
//! | `world/camera` | pinhole (intrinsics, resolution); the camera is the world origin | static |
//! | `world/camera/rgb`, `world/camera/depth` | the frame's images: the dataset's own PNG files as they are where the reader kept them ([`crate::dataset::SourceImages`]; `EncodedImage`, `EncodedDepthImage` with the file's units per metre), else the pixels (depth as 16-bit millimetres, `meter` = 1000) | per frame |
//! | `world/gt/<object>` | the object's mesh (static) at its ground-truth pose | per frame |
//! | `trackers/<t>/particles` | particle positions coloured by weight, with `likelihood`, `doubt`, `ambiguity`, `weight` and `origin` per point | per frame |
//! | `trackers/<t>/estimate` | the object's mesh (static) at the tracker's estimate | per frame |
//! | `trackers/<t>/rate`, `…/ess`, `…/temperature` | reinvigoration rate, ESS, temperature | per frame |
//! | `trackers/<t>/mean/{likelihood,doubt,ambiguity}` | the set's mean evidence | per frame |
//! | `trackers/<t>/diagnostics/<name>` | what the rule computed its rate from | per frame |
//! | `trackers/<t>/best/{depth,evidence}` | the best particle's rendered depth and its support/doubt/ambiguity image (green/red/grey) | per frame |
//! | `world/camera/projections/<t>` | the particles projected on the image, coloured by weight | per frame |
//! | `metrics/<t>/{add,add_s}` | the estimate's error, metres | per frame with ground truth |
//!
//! Timelines: `frame` (the sequence index) and `sensor_time` (seconds from the dataset).
//! Rerun puts pixel centres at half-integers, this crate at integers (OpenCV): the
//! principal point and the projections are shifted by half a pixel on the way out.

use std::path::PathBuf;

use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs,
    TimePanel, TimeSeriesView, Vertical,
};
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::dataset::Frame;
use crate::evidence::Explanation;
use crate::filter::{Origin, StepReport};
use crate::geometry::{PinholeCamera, Pose};
use crate::mesh::{TriangleMesh, simplify_to_budget};
pub use crate::palette::{tracker_rgb, weight_rgb};

/// A problem opening or writing a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The sink could not be opened (file not writable, viewer not found, address bad).
    #[error("could not open the recording ({target}): {source}")]
    Open {
        /// Where it was going.
        target: String,
        /// What Rerun said.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Logging failed.
    #[error("could not write to the recording ({target}): {source}")]
    Log {
        /// Where it was going.
        target: String,
        /// What Rerun said.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Flushing failed (the file could not be written, the viewer went away).
    #[error("could not flush the recording ({target}): {message}")]
    Flush {
        /// Where it was going.
        target: String,
        /// What Rerun said.
        message: String,
    },
}

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordTarget {
    /// An `.rrd` file.
    Save(PathBuf),
    /// A Rerun viewer started for it (the `rerun` executable on `PATH`).
    Spawn,
    /// A running viewer at a gRPC address (`None`: the default local one).
    Connect(Option<String>),
    /// A gRPC server of its own that viewers connect to (`rerun --connect
    /// rerun+http://ADDR:PORT/proxy`). It has no authentication and the recording holds
    /// the camera's images: [`RecordTarget::serve_local`] listens on this machine only.
    Serve {
        /// The address it listens on.
        bind: std::net::IpAddr,
        /// Its port.
        port: u16,
    },
}

impl RecordTarget {
    /// Rerun's default server port.
    pub const DEFAULT_PORT: u16 = rerun::DEFAULT_SERVER_PORT;

    /// A gRPC server on the loopback address at Rerun's default port: reachable from this
    /// machine only.
    pub fn serve_local() -> Self {
        RecordTarget::Serve {
            bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            port: Self::DEFAULT_PORT,
        }
    }

    /// For a server listening beyond this machine, a warning naming the address.
    pub fn exposure_warning(&self) -> Option<String> {
        match self {
            RecordTarget::Serve { bind, port } if !bind.is_loopback() => Some(format!(
                "the recording is served on {} without authentication: anyone who can reach \
                 this machine can watch it, camera images included (use --bind 127.0.0.1 for \
                 this machine only)",
                std::net::SocketAddr::new(*bind, *port)
            )),
            _ => None,
        }
    }
}

impl std::fmt::Display for RecordTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RecordTarget::Save(p) => write!(f, "file {}", p.display()),
            RecordTarget::Spawn => write!(f, "a spawned viewer"),
            RecordTarget::Connect(Some(url)) => write!(f, "viewer at {url}"),
            RecordTarget::Connect(None) => write!(f, "the local viewer"),
            RecordTarget::Serve { bind, port } => write!(
                f,
                "gRPC server on {}",
                std::net::SocketAddr::new(*bind, *port)
            ),
        }
    }
}

/// Triangle budget of the meshes put in a recording (kept small so files stay small).
const MESH_TRIANGLES: usize = 4000;

/// The colour of the ground-truth mesh (green, translucent).
const GT_RGBA: [u8; 4] = [60, 200, 90, 110];

/// Writes the steps of one run to a Rerun recording.
pub struct Recorder {
    stream: RecordingStream,
    target: String,
    images: bool,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("target", &self.target)
            .finish()
    }
}

impl Recorder {
    /// Opens a recording called `name` (shown in the viewer) going to `target`.
    pub fn open(target: &RecordTarget, name: &str) -> Result<Self, RecordError> {
        // The viewer derives an entry name from it: letters, digits, `-` and `_` only.
        let name: String = name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let builder = RecordingStreamBuilder::new("beliefscope").recording_name(name);
        let description = target.to_string();
        let stream = match target {
            RecordTarget::Save(path) => builder.save(path),
            RecordTarget::Spawn => builder.spawn(),
            RecordTarget::Connect(Some(url)) => builder.connect_grpc_opts(url.clone()),
            RecordTarget::Connect(None) => builder.connect_grpc(),
            RecordTarget::Serve { bind, port } => builder.serve_grpc_opts(
                // Rerun joins address and port with a colon: an IPv6 address needs brackets.
                match bind {
                    std::net::IpAddr::V4(a) => a.to_string(),
                    std::net::IpAddr::V6(a) => format!("[{a}]"),
                },
                *port,
                rerun::ServerOptions {
                    memory_limit: rerun::MemoryLimit::from_fraction_of_total(0.25),
                    ..Default::default()
                },
            ),
        }
        .map_err(|source| RecordError::Open {
            target: description.clone(),
            source,
        })?;
        Ok(Self {
            stream,
            target: description,
            images: true,
        })
    }

    /// Whether frames' RGB and depth images go into the recording (default: yes). Without
    /// them a recording is a fraction of the size and of the cost per frame.
    pub fn with_images(mut self, images: bool) -> Self {
        self.images = images;
        self
    }

    /// Where the recording goes, in words.
    pub fn target(&self) -> &str {
        &self.target
    }

    fn log(&self, path: &str, data: &impl rerun::AsComponents) -> Result<(), RecordError> {
        self.stream
            .log(path, data)
            .map_err(|source| self.write_error(source))
    }

    fn log_static(&self, path: &str, data: &impl rerun::AsComponents) -> Result<(), RecordError> {
        self.stream
            .log_static(path, data)
            .map_err(|source| self.write_error(source))
    }

    fn write_error(&self, source: rerun::RecordingStreamError) -> RecordError {
        RecordError::Log {
            target: self.target.clone(),
            source,
        }
    }

    fn scalar(&self, path: &str, value: f64) -> Result<(), RecordError> {
        if value.is_finite() {
            self.log(path, &rerun::Scalars::single(value))
        } else {
            Ok(())
        }
    }

    /// The static part: view coordinates, the camera, the objects' meshes (at
    /// `world/gt/<object>`), each tracker's estimate mesh, and a blueprint arranging the
    /// views. `trackers` pairs each tracker's name with the object it tracks.
    pub fn log_scene(
        &self,
        camera: &PinholeCamera,
        objects: &[(&str, &TriangleMesh)],
        trackers: &[(&str, &str)],
    ) -> Result<(), RecordError> {
        self.log_static("/", &rerun::ViewCoordinates::RDF())?;
        self.log_static("world/camera", &pinhole(camera))?;
        let meshes: Vec<(&str, rerun::Mesh3D)> = objects
            .iter()
            .map(|(name, mesh)| (*name, mesh3d(mesh)))
            .collect();
        for (name, mesh) in &meshes {
            self.log_static(
                &format!("world/gt/{name}"),
                &mesh.clone().with_albedo_factor(rgba(GT_RGBA)),
            )?;
        }
        for (i, (tracker, object)) in trackers.iter().enumerate() {
            if let Some((_, mesh)) = meshes.iter().find(|(n, _)| n == object) {
                let [r, g, b] = tracker_rgb(i);
                self.log_static(
                    &format!("trackers/{tracker}/estimate"),
                    &mesh.clone().with_albedo_factor(rgba([r, g, b, 150])),
                )?;
            }
        }
        let names: Vec<&str> = trackers.iter().map(|(t, _)| *t).collect();
        blueprint(&names)
            .send(&self.stream, BlueprintActivation::default())
            .map_err(|source| self.write_error(source))
    }

    /// Starts frame `frame`: sets both timelines and logs its images and ground truth.
    pub fn log_frame(&self, frame: &Frame) -> Result<(), RecordError> {
        self.stream.set_time_sequence("frame", frame.index as i64);
        self.stream.set_duration_secs("sensor_time", frame.time_s);
        if self.images {
            self.log_frame_images(frame)?;
        }
        for truth in &frame.ground_truth {
            if truth.camera_from_object.is_finite() {
                self.log(
                    &format!("world/gt/{}", truth.object),
                    &transform(&truth.camera_from_object),
                )?;
            }
        }
        Ok(())
    }

    /// The frame's RGB and depth images. A file the reader kept is logged as it is (no
    /// decoding, no compression: what the recording costs is then the copy), provided its
    /// size is the decoded image's; otherwise the pixels are.
    fn log_frame_images(&self, frame: &Frame) -> Result<(), RecordError> {
        let same_size = |png: &crate::dataset::EncodedPng, width: u32, height: u32| {
            (png.width, png.height) == (width, height)
        };
        if let Some(rgb) = &frame.rgb {
            match &frame.source.rgb {
                Some(png) if same_size(png, rgb.width, rgb.height) => self.log(
                    "world/camera/rgb",
                    &rerun::EncodedImage::new(&png.bytes[..])
                        .with_media_type(rerun::MediaType::PNG),
                )?,
                _ => self.log(
                    "world/camera/rgb",
                    &rerun::Image::from_rgb24(rgb.rgb.clone(), [rgb.width, rgb.height]),
                )?,
            }
        }
        if let Some(depth) = &frame.depth {
            match &frame.source.depth {
                Some(file) if same_size(&file.png, depth.width(), depth.height()) => self.log(
                    "world/camera/depth",
                    &rerun::EncodedDepthImage::new(&file.png.bytes[..])
                        .with_media_type(rerun::MediaType::PNG)
                        // Units per metre: the `DepthMeter` component's definition, as
                        // for `DepthImage` (1000 for millimetres), whatever this
                        // builder's own doc comment says (0.001).
                        .with_meter(file.units_per_m),
                )?,
                _ => {
                    // Millimetres in 16 bits (the sensors' own resolution, half the size
                    // of floats); the viewer shows metres through `meter`.
                    let bytes: Vec<u8> = depth
                        .depth_m()
                        .iter()
                        .flat_map(|&d| {
                            let mm = if d.is_finite() && d > 0.0 {
                                (f64::from(d) * 1000.0).round().min(f64::from(u16::MAX)) as u16
                            } else {
                                0
                            };
                            mm.to_le_bytes()
                        })
                        .collect();
                    self.log(
                        "world/camera/depth",
                        &rerun::DepthImage::from_gray16(bytes, [depth.width(), depth.height()])
                            .with_meter(1000.0),
                    )?;
                }
            }
        }
        Ok(())
    }

    /// One tracker's step (call after [`Recorder::log_frame`] for the same frame):
    /// particles with their evidence and weights, their projections on the image, the
    /// estimate, the rate, ESS, temperature, mean evidence and the rule's diagnostics.
    pub fn log_step(
        &self,
        report: &StepReport,
        camera: &PinholeCamera,
        tracker_index: usize,
    ) -> Result<(), RecordError> {
        let t = &report.tracker;
        let colors = weight_colors(&report.weights);
        let positions: Vec<[f32; 3]> = report
            .particles
            .iter()
            .map(|p| p.camera_from_object.translation.to_array())
            .collect();
        let origins: Vec<f64> = report
            .origins
            .iter()
            .map(|o| match o {
                Origin::Belief { .. } => 0.0,
                Origin::Candidate => 1.0,
                Origin::Estimate => 2.0,
            })
            .collect();
        let per_point = evidence_values(&report.evidence, &report.weights)
            .with_component::<rerun::components::Scalar>("origin", origins);
        let points = rerun::Points3D::new(positions)
            .with_colors(colors.clone())
            .with_radii([0.002f32]);
        let path = format!("trackers/{t}/particles");
        self.log(&path, &points)?;
        self.log(&path, &per_point)?;

        let projected: Vec<([f32; 2], rerun::Color)> = report
            .particles
            .iter()
            .zip(&colors)
            .filter_map(|(p, c)| {
                camera
                    .project(p.camera_from_object.translation)
                    .map(|uv| ([uv.x + 0.5, uv.y + 0.5], *c))
            })
            .collect();
        let [r, g, b] = tracker_rgb(tracker_index);
        self.log(
            &format!("world/camera/projections/{t}"),
            &rerun::Points2D::new(projected.iter().map(|(uv, _)| *uv))
                .with_colors(projected.iter().map(|(_, c)| *c))
                .with_radii([rerun::Radius::new_ui_points(2.5)])
                .with_draw_order(10.0),
        )?;
        if let Some(uv) = camera.project(report.estimate.translation) {
            self.log(
                &format!("world/camera/estimates/{t}"),
                &rerun::Points2D::new([[uv.x + 0.5, uv.y + 0.5]])
                    .with_colors([rerun::Color::from_rgb(r, g, b)])
                    .with_radii([rerun::Radius::new_ui_points(6.0)])
                    .with_labels([t.as_str()])
                    .with_draw_order(20.0),
            )?;
        }
        if report.estimate.is_finite() {
            self.log(
                &format!("trackers/{t}/estimate"),
                &transform(&report.estimate),
            )?;
        }
        self.scalar(&format!("trackers/{t}/rate"), report.plan.rate)?;
        self.scalar(&format!("trackers/{t}/ess"), report.ess)?;
        self.scalar(
            &format!("trackers/{t}/temperature"),
            report.plan.temperature,
        )?;
        let mean = report.mean_evidence();
        self.scalar(&format!("trackers/{t}/mean/likelihood"), mean.likelihood)?;
        self.scalar(&format!("trackers/{t}/mean/doubt"), mean.doubt)?;
        self.scalar(&format!("trackers/{t}/mean/ambiguity"), mean.ambiguity)?;
        for (name, value) in &report.plan.diagnostics {
            self.scalar(&format!("trackers/{t}/diagnostics/{name}"), *value)?;
        }
        Ok(())
    }

    /// One frame of an articulated tracker (`dnbp`, `wager`): per link its particles
    /// (coloured by weight, with L, C, A and weight per point) at
    /// `trackers/<t>/links/<link>/particles`, its estimate, and its node's α, β, γ as
    /// scalars; all estimates together, labelled by link, at `trackers/<t>/estimates`.
    pub fn log_bp_step(
        &self,
        report: &crate::bp::BpReport,
        tracker_index: usize,
    ) -> Result<(), RecordError> {
        let t = &report.tracker;
        for node in &report.nodes {
            let path = format!("trackers/{t}/links/{}/particles", node.link);
            self.log(
                &path,
                &rerun::Points3D::new(node.particles.iter().copied())
                    .with_colors(weight_colors(&node.weights))
                    .with_radii([0.004f32]),
            )?;
            self.log(&path, &evidence_values(&node.evidence, &node.weights))?;
            let link = format!("trackers/{t}/links/{}", node.link);
            self.scalar(&format!("{link}/alpha"), node.alpha)?;
            self.scalar(&format!("{link}/beta"), node.beta)?;
            self.scalar(&format!("{link}/gamma"), node.gamma)?;
        }
        let [r, g, b] = tracker_rgb(tracker_index);
        self.log(
            &format!("trackers/{t}/estimates"),
            &rerun::Points3D::new(report.nodes.iter().map(|n| n.estimate))
                .with_colors([rerun::Color::from_rgb(r, g, b)])
                .with_radii([0.015f32])
                .with_labels(report.nodes.iter().map(|n| n.link.as_str())),
        )?;
        Ok(())
    }

    /// The best particle's rendering and its support/doubt/ambiguity image.
    pub fn log_explanation(
        &self,
        tracker: &str,
        explanation: &Explanation,
    ) -> Result<(), RecordError> {
        let side = explanation.side_px;
        let bytes: Vec<u8> = explanation
            .rendered_depth_m
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        self.log(
            &format!("trackers/{tracker}/best/depth"),
            &rerun::DepthImage::from_data_type_and_bytes(
                bytes,
                [side, side],
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        )?;
        self.log(
            &format!("trackers/{tracker}/best/evidence"),
            &rerun::Image::from_rgb24(explanation.class_rgb(), [side, side]),
        )
    }

    /// The estimate's ADD and ADD-S, metres.
    pub fn log_error(&self, tracker: &str, add_m: f64, add_s_m: f64) -> Result<(), RecordError> {
        self.scalar(&format!("metrics/{tracker}/add"), add_m)?;
        self.scalar(&format!("metrics/{tracker}/add_s"), add_s_m)
    }

    /// Writes everything logged so far to the sink and waits for it.
    pub fn flush(&self) -> Result<(), RecordError> {
        self.stream
            .flush_blocking()
            .map_err(|e| RecordError::Flush {
                target: self.target.clone(),
                message: e.to_string(),
            })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Nothing logged is lost when the recorder goes out of scope on an error path.
        let _ = self.stream.flush_blocking();
    }
}

fn rgba([r, g, b, a]: [u8; 4]) -> rerun::Rgba32 {
    rerun::Rgba32::from_unmultiplied_rgba(r, g, b, a)
}

/// Rerun's pinhole for `camera` (principal point moved to Rerun's pixel-corner origin).
fn pinhole(camera: &PinholeCamera) -> rerun::Pinhole {
    rerun::Pinhole::from_focal_length_and_resolution(
        [camera.fx, camera.fy],
        [camera.width as f32, camera.height as f32],
    )
    .with_principal_point([camera.cx + 0.5, camera.cy + 0.5])
    .with_image_plane_distance(0.1)
}

fn transform(pose: &Pose) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(
        pose.translation.to_array(),
        rerun::Quaternion::from_xyzw(pose.rotation.to_array()),
    )
}

fn mesh3d(mesh: &TriangleMesh) -> rerun::Mesh3D {
    let mesh = simplify_to_budget(mesh, MESH_TRIANGLES);
    rerun::Mesh3D::new(mesh.positions.iter().map(|p| p.to_array()))
        .with_triangle_indices(mesh.triangles.iter().copied())
}

/// Each particle's colour: its weight relative to the largest, on [`weight_rgb`]'s ramp.
fn weight_colors(weights: &[f64]) -> Vec<rerun::Color> {
    let max = weights.iter().copied().fold(0.0f64, f64::max);
    weights
        .iter()
        .map(|w| {
            let [r, g, b] = weight_rgb(if max > 0.0 { w / max } else { 0.0 });
            rerun::Color::from_rgb(r, g, b)
        })
        .collect()
}

/// The per-point values of a particle set: `likelihood`, `doubt`, `ambiguity`, `weight`.
fn evidence_values(evidence: &[crate::Evidence], weights: &[f64]) -> rerun::AnyValues {
    let column = |f: fn(&crate::Evidence) -> f64| -> Vec<f64> { evidence.iter().map(f).collect() };
    rerun::AnyValues::default()
        .with_component::<rerun::components::Scalar>("likelihood", column(|e| e.likelihood))
        .with_component::<rerun::components::Scalar>("doubt", column(|e| e.doubt))
        .with_component::<rerun::components::Scalar>("ambiguity", column(|e| e.ambiguity))
        .with_component::<rerun::components::Scalar>("weight", weights.to_vec())
}

/// The layout: the 3D scene and the image side by side on top, the rates, ESS, mean
/// evidence and errors as plots below, and each tracker's best-particle images in tabs.
fn blueprint(trackers: &[&str]) -> Blueprint {
    let mut scene_contents = vec!["+ /world/**".to_string()];
    for t in trackers {
        scene_contents.push(format!("+ /trackers/{t}/particles"));
        scene_contents.push(format!("+ /trackers/{t}/estimate"));
    }
    let scene = Spatial3DView::new("scene")
        .with_origin("/")
        .with_contents(scene_contents);
    let image = Spatial2DView::new("image")
        .with_origin("/world/camera")
        .with_contents(["+ $origin/**", "- /world/camera/depth"]);
    let depth = Spatial2DView::new("depth")
        .with_origin("/world/camera")
        .with_contents(["+ /world/camera/depth", "+ /world/camera/estimates/**"]);
    let plots = |name: &str, leaf: &str| {
        TimeSeriesView::new(name)
            .with_origin("/")
            .with_contents(trackers.iter().map(|t| format!("+ /trackers/{t}/{leaf}")))
    };
    let errors = TimeSeriesView::new("ADD-S (m)")
        .with_origin("/metrics")
        .with_contents(trackers.iter().map(|t| format!("+ /metrics/{t}/add_s")));
    let best: Vec<ContainerLike> = trackers
        .iter()
        .map(|t| {
            Spatial2DView::new(format!("{t}: best particle"))
                .with_origin(format!("/trackers/{t}/best"))
                .with_contents(["+ $origin/evidence"])
                .into()
        })
        .collect();
    let top = Horizontal::new([scene.into(), Tabs::new([image.into(), depth.into()]).into()]);
    let bottom = Horizontal::new([
        plots("reinvigoration rate", "rate").into(),
        plots("ESS", "ess").into(),
        plots("mean doubt", "mean/doubt").into(),
        errors.into(),
        Tabs::new(best).into(),
    ]);
    Blueprint::new(Vertical::new([top.into(), bottom.into()]).with_row_shares([2.0, 1.0]))
        .with_time_panel(TimePanel::new().with_timeline("frame"))
}

/// A [`Recorder`] as an observer of a run's frame loop ([`crate::run::Run::run_to`]): the
/// scene at the first frame, then each frame's images and each step, with the 6D
/// trackers' ADD / ADD-S and, when asked, their best particle's explanation.
pub struct RunRecorder {
    recorder: Recorder,
    /// The tracked object and its mesh (6D runs).
    object: Option<(String, TriangleMesh)>,
    trackers: Vec<String>,
    explain: Option<std::sync::Arc<crate::evidence::DepthEvidence>>,
    scene_logged: bool,
}

impl std::fmt::Debug for RunRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunRecorder")
            .field("target", &self.recorder.target)
            .finish()
    }
}

impl RunRecorder {
    /// Records a 6D run; `explain` adds each step's best-particle explanation (runs with
    /// depth evidence).
    pub fn for_object(
        recorder: Recorder,
        run: &crate::run::Run<StepReport>,
        explain: bool,
    ) -> Self {
        let subject = run.subject();
        Self {
            recorder,
            object: Some((subject.object.clone(), subject.mesh.clone())),
            trackers: run.info().trackers.clone(),
            explain: subject.depth_evidence.clone().filter(|_| explain),
            scene_logged: false,
        }
    }

    /// Records an articulated run.
    pub fn for_robot(recorder: Recorder, run: &crate::run::Run<crate::bp::BpReport>) -> Self {
        Self {
            recorder,
            object: None,
            trackers: run.info().trackers.clone(),
            explain: None,
            scene_logged: false,
        }
    }

    /// The recorder (to flush it, or say where it goes).
    pub fn recorder(&self) -> &Recorder {
        &self.recorder
    }

    fn start_frame(&mut self, frame: &Frame) -> Result<(), RecordError> {
        if !self.scene_logged {
            let objects: Vec<(&str, &TriangleMesh)> = self
                .object
                .iter()
                .map(|(name, mesh)| (name.as_str(), mesh))
                .collect();
            let pairs: Vec<(&str, &str)> = match &self.object {
                Some((name, _)) => self
                    .trackers
                    .iter()
                    .map(|t| (t.as_str(), name.as_str()))
                    .collect(),
                None => Vec::new(),
            };
            self.recorder.log_scene(&frame.camera, &objects, &pairs)?;
            self.scene_logged = true;
        }
        self.recorder.log_frame(frame)
    }
}

impl crate::run::Observer<StepReport> for RunRecorder {
    fn frame(&mut self, frame: &Frame) -> Result<(), crate::run::ObserverError> {
        Ok(self.start_frame(frame)?)
    }

    fn step(
        &mut self,
        tracker: usize,
        frame: &Frame,
        record: &std::sync::Arc<crate::run::StepRecord<StepReport>>,
    ) -> Result<(), crate::run::ObserverError> {
        let report = &record.report;
        self.recorder.log_step(report, &frame.camera, tracker)?;
        if let (Some(add), Some(add_s)) = (record.accuracy.add_m, record.accuracy.add_s_m) {
            self.recorder.log_error(&report.tracker, add, add_s)?;
        }
        if let Some(model) = &self.explain
            && let Some(best) = report.best()
            && let Some(explanation) = model.explain(frame, &best.camera_from_object)?
        {
            self.recorder
                .log_explanation(&report.tracker, &explanation)?;
        }
        Ok(())
    }
}

impl crate::run::Observer<crate::bp::BpReport> for RunRecorder {
    fn frame(&mut self, frame: &Frame) -> Result<(), crate::run::ObserverError> {
        Ok(self.start_frame(frame)?)
    }

    fn step(
        &mut self,
        tracker: usize,
        _frame: &Frame,
        record: &std::sync::Arc<crate::run::StepRecord<crate::bp::BpReport>>,
    ) -> Result<(), crate::run::ObserverError> {
        Ok(self.recorder.log_bp_step(&record.report, tracker)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_ramp_runs_dark_to_bright() {
        let lum = |c: [u8; 3]| f64::from(c[0]) + f64::from(c[1]) + f64::from(c[2]);
        let mut last = -1.0;
        for k in 0..=20 {
            let l = lum(weight_rgb(f64::from(k) / 20.0));
            assert!(l > last, "ramp not increasing at {k}");
            last = l;
        }
        assert_eq!(weight_rgb(f64::NAN), weight_rgb(0.0));
        assert_eq!(weight_rgb(7.0), weight_rgb(1.0));
    }
}
