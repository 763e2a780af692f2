//! The interactive debugger: an egui app that steps and scrubs through a sequence, runs
//! the trackers live on a worker thread ([`engine`]), shows each particle's support, doubt
//! and ambiguity on the image, in 3D ([`view3d`]) and over time, and lets the user edit a
//! rule's parameters, which re-runs that tracker from the current frame.
//!
//! [`App`] draws into any `egui::Ui`: eframe's window ([`run_native`], `beliefscope view`)
//! or egui_kittest's offscreen harness ([`snapshot`], `beliefscope snapshot`, the tests).

pub mod articulated;
pub mod engine;
pub mod labelling;
mod panels;
pub mod view3d;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use glam::Vec3;
use serde::{Deserialize, Serialize};

pub use engine::{Engine, EngineError, EngineReport, EngineWorker};
pub use view3d::{OrbitCamera, PointPipeline, PointsCallback, ScenePoint};

use crate::TrackerConfig;
use crate::dataset::Frame;
use crate::evidence::{DepthEvidence, DoubtExplanation, Explanation, LearnedEvidence};
use crate::filter::RuleConfig;
use crate::mesh::{TriangleMesh, simplify_to_budget};
use crate::run::{RunSpec, TrackerSpec};
use engine::{Command, Update};

/// One 6D tracker's outcome at one frame, as the debugger keeps it.
pub type StepRecord = crate::run::StepRecord<crate::StepReport>;

/// Which per-particle value colours the particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Channel {
    /// Weight relative to the largest.
    #[default]
    Weight,
    /// Support `L`.
    Likelihood,
    /// Doubt `C`.
    Doubt,
    /// Ambiguity `A`.
    Ambiguity,
}

impl Channel {
    /// All channels, in menu order.
    pub const ALL: [Channel; 4] = [
        Channel::Weight,
        Channel::Likelihood,
        Channel::Doubt,
        Channel::Ambiguity,
    ];

    /// The name shown.
    pub fn label(self) -> &'static str {
        match self {
            Channel::Weight => "weight",
            Channel::Likelihood => "likelihood (L)",
            Channel::Doubt => "doubt (C)",
            Channel::Ambiguity => "ambiguity (A)",
        }
    }

    /// Each particle's value in `[0, 1]` for this channel.
    pub fn values(self, report: &crate::StepReport) -> Vec<f64> {
        match self {
            Channel::Weight => {
                let max = report.weights.iter().copied().fold(0.0, f64::max);
                report
                    .weights
                    .iter()
                    .map(|w| if max > 0.0 { w / max } else { 0.0 })
                    .collect()
            }
            Channel::Likelihood => report.evidence.iter().map(|e| e.likelihood).collect(),
            Channel::Doubt => report.evidence.iter().map(|e| e.doubt).collect(),
            Channel::Ambiguity => report.evidence.iter().map(|e| e.ambiguity).collect(),
        }
    }
}

/// Which image the image view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ImageKind {
    /// The colour image.
    #[default]
    Rgb,
    /// The depth image (near bright, far dark, missing black).
    Depth,
}

/// What persists between launches (eframe storage); the run itself does not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    /// The channel colouring the particles.
    pub channel: Channel,
    /// RGB or depth in the image view.
    pub image: ImageKind,
    /// Particle marker size, points.
    pub point_size: f32,
    /// Draw the ground truth's outline and object.
    pub show_truth: bool,
    /// Draw the estimates' outlines and objects.
    pub show_estimates: bool,
    /// Playback speed, frames per second.
    pub playback_fps: f32,
    /// The 3D view's camera.
    pub orbit: OrbitCamera,
    /// The config file of the rule panels' Load / Save.
    pub config_path: String,
    /// Where "Save .rrd" writes.
    pub recording_path: String,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            channel: Channel::Weight,
            image: ImageKind::Rgb,
            point_size: 3.0,
            show_truth: true,
            show_estimates: true,
            playback_fps: 15.0,
            orbit: OrbitCamera::default(),
            config_path: "tracker.toml".into(),
            recording_path: "recordings/view.rrd".into(),
        }
    }
}

/// The storage key of [`Settings`].
pub const SETTINGS_KEY: &str = "beliefscope.settings";

/// How long the UI frame of a jump waits for the worker to bring the frame: a generated
/// 640 × 480 frame takes about 10 ms, and a 60 Hz UI frame lasts 16.7 ms.
pub const FRAME_WAIT: std::time::Duration = std::time::Duration::from_millis(12);

/// A particle the user clicked: its tracker, frame and index, with its explanation.
#[derive(Clone)]
struct Selection {
    tracker: usize,
    frame: usize,
    particle: usize,
    explanation: Option<Explanation>,
    texture: Option<egui::TextureHandle>,
    /// The learned doubt and the gradient image of it, with learned evidence.
    doubt: Option<DoubtExplanation>,
    doubt_texture: Option<egui::TextureHandle>,
    /// The particle's silhouette on the image (for a PoseRBPF particle: its best bin's
    /// template at its translation).
    outline_px: Vec<glam::Vec2>,
}

/// The app's state: what the worker has produced so far and what the user looks at.
pub struct App {
    worker: EngineWorker,
    names: Vec<String>,
    /// Each tracker as it runs now (a rule edit changes its config).
    trackers: Vec<TrackerSpec>,
    /// Per tracker, its records by frame.
    history: Vec<Vec<Arc<StepRecord>>>,
    len: usize,
    sequence: String,
    object: String,
    /// The object's mesh simplified for outlines.
    outline_mesh: TriangleMesh,
    /// Surface samples of the object (object frame) for the 3D view.
    surface: Vec<Vec3>,
    depth_evidence: Option<Arc<DepthEvidence>>,
    learned_evidence: Option<Arc<LearnedEvidence>>,
    /// The name of the run's evidence model, shown with the trackers.
    evidence_name: String,
    current: usize,
    playing: bool,
    last_advance_s: Option<f64>,
    requested_to: Option<usize>,
    frames: HashMap<usize, Arc<Frame>>,
    frame_requested: Option<usize>,
    /// The frame a UI frame last waited for ([`App::await_current`]).
    frame_awaited: Option<usize>,
    /// How long it waits ([`FRAME_WAIT`] unless [`App::set_frame_wait`] says otherwise).
    frame_wait: std::time::Duration,
    image_texture: Option<(usize, ImageKind, egui::TextureHandle)>,
    outlines: Option<(usize, Vec<Outline>)>,
    selection: Option<Selection>,
    /// The tracker whose L / C / A the plots show.
    focus: usize,
    messages: Vec<String>,
    show_timings: bool,
    orbit_centred: bool,
    /// The user's settings.
    pub settings: Settings,
}

/// A silhouette outline: boundary points in image pixels, and whose it is.
#[derive(Debug, Clone)]
struct Outline {
    /// `None` for the ground truth, else the tracker.
    tracker: Option<usize>,
    points_px: Vec<glam::Vec2>,
}

impl App {
    /// Opens the app on `spec` (resolved exactly as `beliefscope run` resolves it); `wake`
    /// is called when the worker has news (eframe passes `request_repaint`).
    pub fn new(spec: &RunSpec, wake: impl Fn() + Send + 'static) -> Result<Self, EngineError> {
        let engine = Engine::open(spec)?;
        let names = engine.tracker_names();
        let len = engine.len();
        let subject = engine.run().subject();
        let object = subject.object.clone();
        let outline_mesh = simplify_to_budget(&subject.mesh, 1500);
        let mut rng = <rand_xoshiro::Xoshiro256PlusPlus as rand::SeedableRng>::seed_from_u64(0);
        let surface = subject.mesh.sample_surface(300, &mut rng);
        let depth_evidence = subject.depth_evidence.clone();
        let learned_evidence = subject.learned_evidence.clone();
        let evidence_name = if spec.sequence.starts_with("analytic:") {
            "analytic".to_string()
        } else {
            spec.evidence_choice().name()
        };
        let n = names.len();
        let mut app = Self {
            worker: EngineWorker::spawn(engine, wake),
            names,
            trackers: spec.trackers.clone(),
            history: vec![Vec::new(); n],
            len,
            sequence: spec.sequence.clone(),
            object,
            outline_mesh,
            surface,
            depth_evidence,
            learned_evidence,
            evidence_name,
            current: 0,
            playing: false,
            last_advance_s: None,
            requested_to: None,
            frames: HashMap::new(),
            frame_requested: None,
            frame_awaited: None,
            frame_wait: FRAME_WAIT,
            image_texture: None,
            outlines: None,
            selection: None,
            focus: 0,
            messages: Vec::new(),
            show_timings: true,
            orbit_centred: false,
            settings: Settings::default(),
        };
        app.request_current();
        Ok(app)
    }

    /// Hides wall-clock figures (for snapshots, which must not change between runs).
    pub fn with_timings(mut self, show: bool) -> Self {
        self.show_timings = show;
        self
    }

    /// The number of frames of the sequence.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for an empty sequence.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The frame the user is on.
    pub fn current_frame(&self) -> usize {
        self.current
    }

    /// The trackers' names.
    pub fn tracker_names(&self) -> &[String] {
        &self.names
    }

    /// Tracker `t`'s current particle-filter config (as its rule panel shows it; `None`
    /// for the PoseRBPF baselines).
    pub fn config(&self, t: usize) -> Option<&TrackerConfig> {
        match self.trackers.get(t)? {
            TrackerSpec::Filter { config, .. } => Some(config),
            _ => None,
        }
    }

    /// Tracker `t` as it runs now.
    pub fn tracker(&self, t: usize) -> Option<&TrackerSpec> {
        self.trackers.get(t)
    }

    /// Tracker `t`'s records received so far.
    pub fn records(&self, t: usize) -> &[Arc<StepRecord>] {
        self.history.get(t).map_or(&[], |h| h.as_slice())
    }

    /// Messages shown in the status line (errors, files written).
    pub fn messages(&self) -> &[String] {
        &self.messages
    }

    /// True while the worker has queued work.
    pub fn busy(&self) -> bool {
        self.worker.busy()
    }

    /// Goes to frame `index` (clamped), asking the worker for it if it is not run yet.
    pub fn go_to(&mut self, index: usize) {
        self.current = index.min(self.len.saturating_sub(1));
        self.request_current();
    }

    /// True when the current frame's image is in hand: the next UI frame draws it (until
    /// then the image panel says it is loading).
    pub fn frame_loaded(&self) -> bool {
        self.frames.contains_key(&self.current)
    }

    /// How long the UI frame of a jump waits for the worker to bring the frame
    /// ([`FRAME_WAIT`] by default; zero never waits).
    pub fn set_frame_wait(&mut self, wait: std::time::Duration) {
        self.frame_wait = wait;
    }

    /// In the first UI frame after the current frame was asked for, waits up to
    /// [`App::set_frame_wait`]'s time for the worker to bring it, so that a jump to a frame the worker
    /// reads or generates in time is drawn in the jump's own UI frame. Later UI frames do
    /// not wait: while the trackers run, a load waits behind the frame's steps, and the
    /// image panel says it is loading until it comes.
    fn await_current(&mut self) {
        if self.frame_loaded()
            || self.frame_requested != Some(self.current)
            || self.frame_awaited == Some(self.current)
        {
            return;
        }
        self.frame_awaited = Some(self.current);
        if self.frame_wait.is_zero() {
            return;
        }
        let updates = self.worker.wait_for_frame(self.current, self.frame_wait);
        self.apply(updates);
    }

    /// One frame forward.
    pub fn step_forward(&mut self) {
        self.go_to(self.current + 1);
    }

    /// One frame back.
    pub fn step_back(&mut self) {
        self.go_to(self.current.saturating_sub(1));
    }

    /// Starts or stops playback.
    pub fn toggle_play(&mut self) {
        self.playing = !self.playing;
        self.last_advance_s = None;
    }

    /// True while playing.
    pub fn playing(&self) -> bool {
        self.playing
    }

    /// Replaces tracker `t`'s rule from the current frame on: its frames before stay, the
    /// rest are re-run on the worker.
    pub fn set_rule(&mut self, t: usize, rule: RuleConfig) {
        let Some(TrackerSpec::Filter { config, .. }) = self.trackers.get_mut(t) else {
            return;
        };
        let candidate = TrackerConfig {
            rule: rule.clone(),
            ..config.clone()
        };
        if let Err((key, reason)) = candidate.validate() {
            self.messages
                .push(format!("{}: `{key}` {reason}", self.names[t]));
            return;
        }
        *config = candidate;
        let rerun_to = self.requested_to.unwrap_or(self.current).max(self.current);
        self.worker.send(Command::SetRule {
            tracker: t,
            from: self.current,
            rule,
            rerun_to,
        });
        self.requested_to = Some(rerun_to);
    }

    /// Writes a Rerun recording of everything run so far to `path`, on the worker.
    pub fn save_recording(&mut self, path: PathBuf) {
        self.worker
            .send(Command::Record(crate::record::RecordTarget::Save(path)));
    }

    /// Streams everything run so far to a Rerun viewer started for it.
    pub fn open_in_rerun(&mut self) {
        self.worker
            .send(Command::Record(crate::record::RecordTarget::Spawn));
    }

    /// Applies what the worker has sent, without waiting.
    pub fn poll(&mut self) {
        let updates = self.worker.poll();
        self.apply(updates);
    }

    /// Waits for the worker to finish everything asked so far and applies it (tests,
    /// snapshots).
    pub fn wait_idle(&mut self) {
        loop {
            let updates = self.worker.wait_idle();
            self.apply(updates);
            // Applying may ask for more (the current frame's image).
            if !self.worker.busy() {
                break;
            }
        }
    }

    fn apply(&mut self, updates: Vec<Update>) {
        for u in updates {
            match u {
                Update::Step { tracker, record } => {
                    if let Some(h) = self.history.get_mut(tracker) {
                        let frame = record.report.frame;
                        h.truncate(frame);
                        if h.len() == frame {
                            h.push(record);
                        }
                    }
                    if self
                        .outlines
                        .as_ref()
                        .is_some_and(|(f, _)| *f == self.current)
                    {
                        self.outlines = None;
                    }
                }
                Update::Truncate { tracker, from } => {
                    if let Some(h) = self.history.get_mut(tracker) {
                        h.truncate(from);
                    }
                    self.outlines = None;
                    if self
                        .selection
                        .as_ref()
                        .is_some_and(|s| s.tracker == tracker && s.frame >= from)
                    {
                        self.selection = None;
                    }
                }
                Update::Frame(frame) => {
                    // The 3D view looks at the object from the first frame it sees.
                    if !self.orbit_centred
                        && let Some(t) = frame.ground_truth(&self.object)
                    {
                        self.settings.orbit.target_m = t.translation.to_array();
                        self.orbit_centred = true;
                    }
                    // The request is answered: a later jump back to this frame, once
                    // it has left the cache, asks again.
                    if self.frame_requested == Some(frame.index) {
                        self.frame_requested = None;
                        self.frame_awaited = None;
                    }
                    self.frames.insert(frame.index, frame);
                    // Keep a few frames around the current one.
                    let current = self.current;
                    self.frames
                        .retain(|&k, _| k + 3 >= current && k <= current + 3);
                }
                Update::Error(message) | Update::Message(message) => {
                    self.messages.push(message);
                    if self.messages.len() > 20 {
                        self.messages.remove(0);
                    }
                }
                Update::Done(_) => {}
            }
        }
    }

    fn request_current(&mut self) {
        if !self.frames.contains_key(&self.current) && self.frame_requested != Some(self.current) {
            self.worker.send(Command::LoadFrame(self.current));
            self.frame_requested = Some(self.current);
        }
        let wanted = if self.playing {
            self.current + 1
        } else {
            self.current
        }
        .min(self.len.saturating_sub(1));
        if self.requested_to.is_none_or(|r| r < wanted) {
            self.worker.send(Command::RunTo(wanted));
            self.requested_to = Some(wanted);
        }
    }

    /// True when every tracker has a record for `frame`.
    fn frame_done(&self, frame: usize) -> bool {
        self.history.iter().all(|h| h.len() > frame)
    }

    /// Advances playback when its time has come and the next frame is done.
    fn advance_playback(&mut self, now_s: f64) {
        if !self.playing {
            return;
        }
        if self.current + 1 >= self.len {
            self.playing = false;
            return;
        }
        let due = self
            .last_advance_s
            .is_none_or(|t| now_s - t >= 1.0 / f64::from(self.settings.playback_fps.max(0.1)));
        if due && self.frame_done(self.current + 1) {
            self.current += 1;
            self.last_advance_s = Some(now_s);
        }
        self.request_current();
    }

    /// Draws the whole app into `ui`.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        self.poll();
        let now_s = ui.input(|i| i.time);
        self.advance_playback(now_s);
        self.handle_keys(ui.ctx());
        self.request_current();
        panels::main(self, ui);
        if self.playing || self.worker.busy() {
            ui.ctx().request_repaint();
        }
    }

    fn handle_keys(&mut self, ctx: &egui::Context) {
        if ctx.text_edit_focused() {
            return;
        }
        let (space, left, right, home, end) = ctx.input(|i| {
            (
                i.key_pressed(egui::Key::Space),
                i.key_pressed(egui::Key::ArrowLeft),
                i.key_pressed(egui::Key::ArrowRight),
                i.key_pressed(egui::Key::Home),
                i.key_pressed(egui::Key::End),
            )
        });
        if space {
            self.toggle_play();
        }
        if left {
            self.step_back();
        }
        if right {
            self.step_forward();
        }
        if home {
            self.go_to(0);
        }
        if end {
            self.go_to(self.len.saturating_sub(1));
        }
    }
}

/// A condition the window checks every UI frame, and at least every 100 ms: when it
/// holds, the window closes as if its close button had been pressed (settings saved).
/// `beliefscope view` passes "Ctrl-C or SIGTERM arrived".
pub type CloseWhen = std::sync::Arc<dyn Fn() -> bool + Send + Sync>;

/// Closes the window once `close` holds (and says so); keeps asking again while it does
/// not.
pub(crate) fn close_when(ui: &egui::Ui, close: Option<&CloseWhen>) -> bool {
    let Some(close) = close else {
        return false;
    };
    if close() {
        ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
        true
    } else {
        ui.ctx()
            .request_repaint_after(std::time::Duration::from_millis(100));
        false
    }
}

/// The app in eframe: settings from storage, the 3D pipeline on eframe's wgpu device.
struct EframeApp {
    app: App,
    close: Option<CloseWhen>,
    /// The settings last written to storage, and when.
    saved: Settings,
    saved_at_s: f64,
}

impl eframe::App for EframeApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.app.ui(ui);
        let closing = close_when(ui, self.close.as_ref());
        // Settings are written when they change (at most once a second) and when the
        // window is closed by a signal, not only at a clean exit, so a killed window keeps
        // them too.
        let now_s = ui.input(|i| i.time);
        if closing || (self.app.settings != self.saved && now_s - self.saved_at_s >= 1.0) {
            if let Some(storage) = frame.storage_mut() {
                eframe::set_value(storage, SETTINGS_KEY, &self.app.settings);
                storage.flush();
            }
            self.saved = self.app.settings.clone();
            self.saved_at_s = now_s;
        } else if self.app.settings != self.saved {
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_secs(1));
        }
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, SETTINGS_KEY, &self.app.settings);
    }
}

/// A window of `size` points titled `title`, drawn with wgpu.
pub(crate) fn native_options(title: &str, size: [f32; 2]) -> eframe::NativeOptions {
    eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size(size)
            .with_title(title),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    }
}

/// Opens the app on `spec` in a window (`beliefscope view`), at frame `start`; it closes
/// when the user closes it or `close` holds.
pub fn run_native(
    spec: RunSpec,
    start: usize,
    close: Option<CloseWhen>,
) -> Result<(), EngineError> {
    let native = native_options("beliefscope", [1400.0, 900.0]);
    let mut failure: Option<EngineError> = None;
    let failure_slot = &mut failure;
    let result = eframe::run_native(
        "beliefscope",
        native,
        Box::new(move |cc| {
            if let Some(render_state) = &cc.wgpu_render_state {
                PointPipeline::install(render_state);
            }
            let ctx = cc.egui_ctx.clone();
            let mut app = match App::new(&spec, move || ctx.request_repaint()) {
                Ok(app) => app,
                Err(e) => {
                    *failure_slot = Some(e.clone());
                    return Err(Box::new(e));
                }
            };
            app.go_to(start);
            if let Some(storage) = cc.storage
                && let Some(settings) = eframe::get_value::<Settings>(storage, SETTINGS_KEY)
            {
                app.settings = settings;
            }
            let saved = app.settings.clone();
            Ok(Box::new(EframeApp {
                app,
                close,
                saved,
                saved_at_s: 0.0,
            }))
        }),
    );
    if let Some(e) = failure {
        return Err(e);
    }
    result.map_err(|e| EngineError::Open(format!("the window could not be opened: {e}")))
}

/// Which part of the app a snapshot shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Panel {
    /// The whole window.
    Main,
    /// The timeline bar.
    Timeline,
    /// The image with the particles' projections.
    Image,
    /// The 3D view.
    View3d,
    /// The plots over frames.
    Plots,
    /// The rule panels.
    Rules,
    /// The selected particle's inspector.
    Inspector,
}

impl Panel {
    /// Parses a panel name (`main`, `timeline`, `image`, `3d`, `plots`, `rules`,
    /// `inspector`).
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "main" => Panel::Main,
            "timeline" => Panel::Timeline,
            "image" => Panel::Image,
            "3d" => Panel::View3d,
            "plots" => Panel::Plots,
            "rules" => Panel::Rules,
            "inspector" => Panel::Inspector,
            _ => return None,
        })
    }

    /// Draws this part of `app` into `ui`.
    pub fn show(self, app: &mut App, ui: &mut egui::Ui) {
        if self == Panel::Main {
            // The whole window polls the worker, plays and reads the keys itself.
            app.ui(ui);
            return;
        }
        app.poll();
        app.request_current();
        match self {
            Panel::Main => {}
            Panel::Timeline => panels::timeline(app, ui),
            Panel::Image => panels::image_view(app, ui),
            Panel::View3d => panels::view_3d(app, ui),
            Panel::Plots => panels::plots(app, ui),
            Panel::Rules => panels::rules(app, ui),
            Panel::Inspector => panels::inspector(app, ui),
        }
    }
}

/// Selects particle `particle` of tracker `tracker` at the current frame (as a click on
/// it does) and computes its support/doubt/ambiguity image.
pub fn select_particle(app: &mut App, tracker: usize, particle: usize) {
    panels::select(app, tracker, particle);
}

/// A headless renderer for snapshots: egui_kittest's wgpu renderer on the first adapter
/// (Mesa's lavapipe on a machine without a GPU), with the 3D view's pipeline installed.
pub fn snapshot_renderer() -> Result<egui_kittest::wgpu::WgpuTestRenderer, EngineError> {
    // Ask for an adapter first: egui_kittest panics without one.
    crate::render::WgpuRenderer::new()
        .map_err(|e| EngineError::Open(format!("rendering offscreen needs a wgpu adapter: {e}")))?;
    let state = egui_kittest::wgpu::create_render_state(
        egui_kittest::wgpu::default_wgpu_setup(),
        eframe::egui_wgpu::RendererOptions::PREDICTABLE,
    );
    PointPipeline::install(&state);
    Ok(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(
        state,
    ))
}

/// A kittest harness showing `panel` of `app` at `size` points, rendered with
/// [`snapshot_renderer`].
pub fn harness(
    app: App,
    panel: Panel,
    size: [f32; 2],
) -> Result<egui_kittest::Harness<'static, App>, EngineError> {
    Ok(egui_kittest::Harness::builder()
        .with_size(egui::vec2(size[0], size[1]))
        .renderer(snapshot_renderer()?)
        .build_ui_state(move |ui, app: &mut App| panel.show(app, ui), app))
}

/// Runs the app on `spec` up to frame `frame` (headless) and returns it, idle: what
/// [`snapshot`] renders, and whose records `snapshot --reports` writes.
pub fn app_at(spec: &RunSpec, frame: usize) -> Result<App, EngineError> {
    let mut app = App::new(spec, || {})?.with_timings(false);
    app.go_to(frame);
    app.wait_idle();
    Ok(app)
}

/// Renders `panel` of `app` (see [`app_at`]) to RGBA pixels (width, height, bytes).
pub fn snapshot(
    app: App,
    panel: Panel,
    size: [f32; 2],
) -> Result<(u32, u32, Vec<u8>), EngineError> {
    let mut harness = harness(app, panel, size)?;
    harness.run_steps(2);
    harness.state_mut().wait_idle();
    harness.run_steps(2);
    let image = harness
        .render()
        .map_err(|e| EngineError::Open(format!("rendering the snapshot: {e}")))?;
    Ok((image.width(), image.height(), image.into_raw()))
}
