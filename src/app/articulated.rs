//! The debugger for articulated tracking: DNBP and WAGER-DNBP run over a LUMBER-layout
//! sequence on a worker thread while the window shows the frame with every link's
//! estimate and, for the link selected, each tracker's particles (sized by weight), the
//! truth, and the node's α/β/γ, mean support/doubt/ambiguity and error, with α/β/γ
//! plotted over the frames tracked so far. The trackers' parameters (the same names as
//! [`BpParams`] and [`BpRule`]) can be edited; "restart" tracks again from the first frame
//! with them.

use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};

use egui::{Color32, Pos2, Stroke};
use glam::Vec3;

use crate::bp::{BpParams, BpReport, BpRule, BpTracker, NodeReport, PairwiseModel};
use crate::dataset::{Frame, Sequence};
use crate::robot::Robot;

/// One frame from the worker: the generation of trackers it comes from, and per tracker
/// its report.
type Tracked = (u64, Result<Vec<BpReport>, String>);

/// The articulated debugger's state.
pub struct BpApp {
    sequence: Box<dyn Sequence>,
    robot: Robot,
    model: PairwiseModel,
    /// The trackers: name and rule (as edited).
    trackers: Vec<(String, BpRule)>,
    /// Their parameters (as edited).
    params: BpParams,
    seed: u64,
    /// Per frame tracked so far: each tracker's report.
    reports: Vec<Vec<BpReport>>,
    updates: Receiver<Tracked>,
    /// New trackers for the worker to start again with.
    restarts: Sender<Vec<BpTracker>>,
    /// The generation of trackers shown (reports of older ones are dropped).
    generation: u64,
    /// Frames the worker tracks.
    count: usize,
    frame: usize,
    link: usize,
    /// The frame last read for showing.
    shown: Option<Shown>,
    message: Option<String>,
}

/// A frame read for showing: its links' true centres and its image.
struct Shown {
    index: usize,
    frame: Frame,
    /// Per link, camera frame, metres (empty without ground truth).
    truth_m: Vec<Vec3>,
    texture: Option<egui::TextureHandle>,
}

/// What the articulated debugger runs.
pub struct BpAppSetup {
    /// The sequence shown.
    pub sequence: Box<dyn Sequence>,
    /// The same sequence, for the worker to read.
    pub worker_sequence: Box<dyn Sequence>,
    /// The robot whose links are tracked.
    pub robot: Robot,
    /// The learned pairwise potentials.
    pub model: PairwiseModel,
    /// The trackers: name and rule.
    pub trackers: Vec<(String, BpRule)>,
    /// Their parameters.
    pub params: BpParams,
    /// The run's seed.
    pub seed: u64,
    /// How many frames to track (default: all).
    pub frames: Option<usize>,
}

/// The colour of tracker `t`.
fn colour(t: usize) -> Color32 {
    [
        Color32::from_rgb(80, 160, 255),
        Color32::from_rgb(255, 140, 40),
        Color32::from_rgb(120, 220, 120),
    ][t % 3]
}

impl BpApp {
    /// Starts tracking: see [`BpAppSetup`]; `repaint` is called after each frame
    /// tracked.
    pub fn new(setup: BpAppSetup, repaint: impl Fn() + Send + 'static) -> Result<Self, String> {
        let BpAppSetup {
            sequence,
            worker_sequence,
            robot,
            model,
            trackers,
            params,
            seed,
            frames,
        } = setup;
        let running = build_trackers(&robot, &model, &trackers, &params, seed)?;
        let count = frames.unwrap_or(usize::MAX).min(worker_sequence.len());
        let (send, updates) = channel();
        let (restarts, commands) = channel();
        std::thread::spawn(move || track(worker_sequence, count, running, commands, send, repaint));
        let link = robot.link_index("left_elbow").unwrap_or(0);
        Ok(Self {
            sequence,
            robot,
            model,
            trackers,
            params,
            seed,
            reports: Vec::new(),
            updates,
            restarts,
            generation: 0,
            count,
            frame: 0,
            link,
            shown: None,
            message: None,
        })
    }

    /// Takes whatever the worker has tracked since the last call.
    pub fn poll(&mut self) {
        while let Ok(update) = self.updates.try_recv() {
            self.take(update);
        }
    }

    fn take(&mut self, (generation, update): Tracked) {
        if generation != self.generation {
            return;
        }
        match update {
            Ok(reports) => self.reports.push(reports),
            Err(e) => self.message = Some(e),
        }
    }

    /// Waits until the worker has tracked every frame (or failed).
    pub fn wait_done(&mut self) {
        self.poll();
        while self.tracked() < self.count && self.message.is_none() {
            match self.updates.recv() {
                Ok(update) => self.take(update),
                Err(_) => break,
            }
        }
    }

    /// The parameters the next restart uses.
    pub fn params_mut(&mut self) -> &mut BpParams {
        &mut self.params
    }

    /// The trackers (name and rule) the next restart uses.
    pub fn trackers_mut(&mut self) -> &mut Vec<(String, BpRule)> {
        &mut self.trackers
    }

    /// Tracks again from the first frame with the parameters, rules and seed as edited;
    /// what was tracked before is dropped. An invalid setting leaves the old run and
    /// says why.
    pub fn restart(&mut self) {
        match build_trackers(
            &self.robot,
            &self.model,
            &self.trackers,
            &self.params,
            self.seed,
        ) {
            Ok(running) => {
                if self.restarts.send(running).is_err() {
                    self.message = Some("the tracking thread has stopped".into());
                    return;
                }
                self.generation += 1;
                self.reports.clear();
                self.frame = 0;
                self.message = None;
            }
            Err(e) => self.message = Some(e),
        }
    }

    /// Frames tracked so far.
    pub fn tracked(&self) -> usize {
        self.reports.len()
    }

    /// Shows frame `index` (clamped to the frames tracked).
    pub fn go_to(&mut self, index: usize) {
        self.frame = index.min(self.tracked().saturating_sub(1));
    }

    /// Selects a link by name; false when the robot has none of that name.
    pub fn select_link(&mut self, name: &str) -> bool {
        match self.robot.link_index(name) {
            Some(i) => {
                self.link = i;
                true
            }
            None => false,
        }
    }

    /// The selected link's name.
    pub fn selected_link(&self) -> &str {
        &self.robot.links[self.link].name
    }

    /// Tracker `t`'s report of the selected link's node at the frame shown.
    pub fn selected_node(&self, t: usize) -> Option<&NodeReport> {
        self.reports.get(self.frame)?.get(t)?.nodes.get(self.link)
    }

    /// Reads the frame to show when it changed.
    fn load_shown(&mut self, ctx: &egui::Context) {
        if self.shown_now().is_some() {
            return;
        }
        match self.sequence.frame(self.frame) {
            Ok(frame) => {
                let poses: Option<Vec<crate::Pose>> = self
                    .robot
                    .links
                    .iter()
                    .map(|l| frame.ground_truth(&l.name).copied())
                    .collect();
                let truth_m = poses
                    .map(|p| self.robot.link_centres(&p))
                    .unwrap_or_default();
                let texture = frame.rgb.as_ref().map(|rgb| {
                    let image = egui::ColorImage::from_rgb(
                        [rgb.width as usize, rgb.height as usize],
                        &rgb.rgb,
                    );
                    ctx.load_texture("articulated-frame", image, egui::TextureOptions::LINEAR)
                });
                self.shown = Some(Shown {
                    index: self.frame,
                    frame,
                    truth_m,
                    texture,
                });
            }
            Err(e) => self.message = Some(format!("frame {}: {e}", self.frame)),
        }
    }

    /// The frame read for showing, if it is the current one.
    fn shown_now(&self) -> Option<&Shown> {
        self.shown.as_ref().filter(|s| s.index == self.frame)
    }

    /// Draws the whole debugger into `ui`.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        self.poll();
        ui.horizontal(|ui| {
            let last = self.tracked().saturating_sub(1);
            ui.label(format!(
                "{}: frame {} of {} ({} tracked)",
                self.sequence.name(),
                self.frame,
                self.sequence.len(),
                self.tracked()
            ));
            let mut frame = self.frame;
            ui.add_enabled(
                self.tracked() > 1,
                egui::Slider::new(&mut frame, 0..=last.max(1)).text("frame"),
            );
            if frame != self.frame {
                self.go_to(frame);
            }
            let mut link = self.link;
            egui::ComboBox::from_label("link")
                .selected_text(self.selected_link().to_string())
                .show_ui(ui, |ui| {
                    for (i, l) in self.robot.links.iter().enumerate() {
                        ui.selectable_value(&mut link, i, &l.name);
                    }
                });
            self.link = link;
        });
        self.parameters(ui);
        if let Some(m) = &self.message {
            ui.colored_label(Color32::LIGHT_RED, m);
        }
        // The frame first, so that the table's errors are against its truth.
        let ctx = ui.ctx().clone();
        self.load_shown(&ctx);
        self.node_table(ui);
        self.shares_plot(ui);
        self.image(ui);
    }

    /// The trackers' parameters, editable, and "restart" to track again with them.
    fn parameters(&mut self, ui: &mut egui::Ui) {
        // A value with its name beside it, the name also its accessible label.
        fn named(ui: &mut egui::Ui, name: &str, value: egui::DragValue<'_>) {
            let label = ui.label(name);
            ui.add(value).labelled_by(label.id);
        }
        egui::CollapsingHeader::new("parameters")
            .default_open(false)
            .show(ui, |ui| {
                ui.horizontal(|ui| {
                    let p = &mut self.params;
                    named(
                        ui,
                        "particles",
                        egui::DragValue::new(&mut p.particles).range(1..=2000),
                    );
                    named(
                        ui,
                        "passes",
                        egui::DragValue::new(&mut p.passes).range(1..=8),
                    );
                    named(
                        ui,
                        "shape_temperature",
                        egui::DragValue::new(&mut p.evidence.shape_temperature)
                            .range(0.1..=100.0)
                            .speed(0.05),
                    );
                    named(ui, "seed", egui::DragValue::new(&mut self.seed));
                });
                ui.horizontal(|ui| {
                    for (name, rule) in &mut self.trackers {
                        if let BpRule::Dnbp { lambda } = rule {
                            named(
                                ui,
                                &format!("{name} lambda"),
                                egui::DragValue::new(lambda).range(0.0..=1.0).speed(0.005),
                            );
                        }
                    }
                    if ui.button("restart").clicked() {
                        self.restart();
                    }
                });
            });
    }

    /// Per tracker: the selected node's shares, mean evidence and error.
    fn node_table(&self, ui: &mut egui::Ui) {
        let truth = self
            .shown_now()
            .and_then(|s| s.truth_m.get(self.link).copied());
        egui::Grid::new("node").striped(true).show(ui, |ui| {
            for h in [
                "tracker", "α", "β", "γ", "mean L", "mean C", "mean A", "error",
            ] {
                ui.strong(h);
            }
            ui.end_row();
            for (t, (name, _)) in self.trackers.iter().enumerate() {
                let Some(n) = self.selected_node(t) else {
                    continue;
                };
                ui.colored_label(colour(t), name);
                for v in [n.alpha, n.beta, n.gamma] {
                    ui.label(format!("{v:.3}"));
                }
                let count = n.evidence.len().max(1) as f64;
                let mean =
                    |f: fn(&crate::Evidence) -> f64| n.evidence.iter().map(f).sum::<f64>() / count;
                ui.label(format!("{:.3}", mean(|e| e.likelihood)));
                ui.label(format!("{:.3}", mean(|e| e.doubt)));
                ui.label(format!("{:.3}", mean(|e| e.ambiguity)));
                match truth {
                    Some(c) => ui.label(format!("{:.3} m", (Vec3::from(n.estimate) - c).length())),
                    None => ui.label("–"),
                };
                ui.end_row();
            }
        });
    }

    /// α, β and γ of the selected node over the frames tracked, per tracker.
    fn shares_plot(&mut self, ui: &mut egui::Ui) {
        let mut clicked = None;
        egui_plot::Plot::new("shares")
            .height(140.0)
            .legend(egui_plot::Legend::default())
            .include_y(0.0)
            .include_y(1.0)
            .show(ui, |plot| {
                for (t, (name, _)) in self.trackers.iter().enumerate() {
                    for (k, (share, label)) in
                        [(0, "α"), (1, "β"), (2, "γ")].into_iter().enumerate()
                    {
                        let points: Vec<[f64; 2]> = self
                            .reports
                            .iter()
                            .enumerate()
                            .filter_map(|(f, r)| {
                                let n = r.get(t)?.nodes.get(self.link)?;
                                Some([f as f64, [n.alpha, n.beta, n.gamma][share]])
                            })
                            .collect();
                        let c = colour(t).gamma_multiply(1.0 - 0.3 * k as f32);
                        plot.line(egui_plot::Line::new(format!("{name} {label}"), points).color(c));
                    }
                }
                plot.vline(egui_plot::VLine::new("frame", self.frame as f64));
                if plot.response().clicked() {
                    clicked = plot
                        .pointer_coordinate()
                        .map(|p| p.x.round().max(0.0) as usize);
                }
            });
        if let Some(f) = clicked {
            self.go_to(f);
        }
    }

    /// The frame with every link's estimate (small dots), and for the selected link each
    /// tracker's particles sized by weight and the truth (a white ring).
    fn image(&self, ui: &mut egui::Ui) {
        let link = self.link;
        let Some(shown) = self.shown_now() else {
            return;
        };
        let camera = shown.frame.camera;
        let (w, h) = (camera.width as f32, camera.height as f32);
        let available = ui.available_size();
        let scale = (available.x / w).min(available.y / h).clamp(0.1, 4.0);
        let (rect, _) =
            ui.allocate_exact_size(egui::vec2(w * scale, h * scale), egui::Sense::hover());
        let painter = ui.painter_at(rect);
        match &shown.texture {
            Some(t) => {
                let uv = egui::Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
                painter.image(t.id(), rect, uv, Color32::WHITE);
            }
            None => {
                painter.rect_filled(rect, 0.0, Color32::DARK_GRAY);
            }
        }
        let to_screen = |p: Vec3| {
            camera
                .project(p)
                .map(|q| rect.min + egui::vec2(q.x * scale, q.y * scale))
        };
        let truth_here = shown.truth_m.get(link).copied();
        let reports = self.reports.get(self.frame).map_or(&[][..], Vec::as_slice);
        for (t, r) in reports.iter().enumerate() {
            for n in &r.nodes {
                if let Some(p) = to_screen(Vec3::from(n.estimate)) {
                    painter.circle_filled(p, 2.5, colour(t));
                }
            }
            if let Some(n) = r.nodes.get(link) {
                let top = n.weights.iter().cloned().fold(0.0, f64::max).max(1e-12);
                for (p, &wt) in n.particles.iter().zip(&n.weights) {
                    if let Some(q) = to_screen(Vec3::from(*p)) {
                        let radius = 1.0 + 3.0 * (wt / top) as f32;
                        painter.circle_filled(q, radius, colour(t).gamma_multiply(0.7));
                    }
                }
                if let Some(p) = to_screen(Vec3::from(n.estimate)) {
                    painter.circle_stroke(p, 6.0, Stroke::new(2.0, colour(t)));
                }
            }
        }
        if let Some(p) = truth_here.and_then(to_screen) {
            painter.circle_stroke(p, 8.0, Stroke::new(2.0, Color32::WHITE));
        }
    }
}

/// The trackers of a run.
fn build_trackers(
    robot: &Robot,
    model: &PairwiseModel,
    trackers: &[(String, BpRule)],
    params: &BpParams,
    seed: u64,
) -> Result<Vec<BpTracker>, String> {
    trackers
        .iter()
        .map(|(name, rule)| {
            BpTracker::new(name, robot, model.clone(), *rule, params.clone(), seed)
                .map_err(|e| format!("{name}: {e}"))
        })
        .collect()
}

/// The worker: tracks `count` frames of `sequence` with `running`, sending each frame's
/// reports; between frames (and once done) takes new trackers from `restarts` and starts
/// again from the first frame. Ends when the app is gone.
fn track(
    sequence: Box<dyn Sequence>,
    count: usize,
    mut running: Vec<BpTracker>,
    restarts: Receiver<Vec<BpTracker>>,
    send: Sender<Tracked>,
    repaint: impl Fn(),
) {
    let (mut generation, mut k) = (0u64, 0usize);
    loop {
        let next = if k >= count {
            restarts.recv().map_err(|_| TryRecvError::Disconnected)
        } else {
            restarts.try_recv()
        };
        match next {
            Ok(trackers) => {
                running = trackers;
                generation += 1;
                k = 0;
                continue;
            }
            Err(TryRecvError::Disconnected) => return,
            Err(TryRecvError::Empty) => {}
        }
        let update = sequence
            .frame(k)
            .map_err(|e| format!("frame {k}: {e}"))
            .and_then(|frame| {
                running
                    .iter_mut()
                    .map(|t| {
                        t.step(&frame)
                            .map_err(|e| format!("{} at frame {k}: {e}", t.name()))
                    })
                    .collect::<Result<Vec<_>, _>>()
            });
        // After a failure, wait for a restart.
        k = if update.is_ok() { k + 1 } else { count };
        if send.send((generation, update)).is_err() {
            return;
        }
        repaint();
    }
}

/// Opens the articulated debugger in a window; `make` builds it, given the function
/// that asks the window to repaint.
pub fn run_articulated(
    make: impl FnOnce(Box<dyn Fn() + Send>) -> Result<BpApp, String>,
) -> Result<(), String> {
    struct Window(BpApp);
    impl eframe::App for Window {
        fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
            self.0.ui(ui);
        }
    }
    let native = super::native_options("beliefscope: articulated", [1200.0, 900.0]);
    let mut failure = None;
    let failure_slot = &mut failure;
    let result = eframe::run_native(
        "beliefscope-articulated",
        native,
        Box::new(move |cc| {
            let ctx = cc.egui_ctx.clone();
            match make(Box::new(move || ctx.request_repaint())) {
                Ok(app) => Ok(Box::new(Window(app))),
                Err(e) => {
                    *failure_slot = Some(e.clone());
                    Err(e.into())
                }
            }
        }),
    );
    if let Some(e) = failure {
        return Err(e);
    }
    result.map_err(|e| format!("the window could not be opened: {e}"))
}

/// The articulated debugger at `frame` (after tracking every frame), with `link`
/// selected, rendered offscreen to RGBA (`beliefscope snapshot` on an articulated
/// sequence); `(width, height, pixels)`.
pub fn articulated_snapshot(
    mut app: BpApp,
    frame: usize,
    link: Option<&str>,
    size: [f32; 2],
) -> Result<(u32, u32, Vec<u8>), String> {
    app.wait_done();
    if let Some(m) = &app.message {
        return Err(m.clone());
    }
    if let Some(name) = link
        && !app.select_link(name)
    {
        return Err(format!("the robot has no link `{name}`"));
    }
    app.go_to(frame);
    let renderer = super::snapshot_renderer().map_err(|e| e.to_string())?;
    let mut harness = egui_kittest::Harness::builder()
        .with_size(egui::vec2(size[0], size[1]))
        .renderer(renderer)
        .build_ui_state(|ui, app: &mut BpApp| app.ui(ui), app);
    harness.run_steps(3);
    let image = harness
        .render()
        .map_err(|e| format!("rendering the snapshot: {e}"))?;
    Ok((image.width(), image.height(), image.into_raw()))
}
