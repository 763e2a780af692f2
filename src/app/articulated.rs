//! The debugger for articulated tracking: DNBP and WAGER-DNBP run over a LUMBER-layout
//! sequence on a worker thread while the window shows the frame with every link's
//! estimate and, for the link selected, each tracker's particles (sized by weight), the
//! truth, and the node's α/β/γ, mean support/doubt/ambiguity and error, with α/β/γ
//! plotted over the frames tracked so far. The trackers' parameters (the same names as
//! [`BpParams`] and [`BpRule`]) can be edited; "restart" tracks again from the first frame
//! with them.

use std::sync::Arc;

use egui::{Color32, Pos2, Stroke};
use glam::Vec3;

use super::engine::{Command, Engine, EngineError, EngineWorker, Update};
use crate::bp::{BpParams, BpReport, BpRule, NodeReport, PairwiseModel};
use crate::dataset::Frame;
use crate::robot::Robot;
use crate::run::{RunSpec, StepRecord, TrackerSpec};

/// The articulated debugger's state.
pub struct BpApp {
    worker: EngineWorker<BpReport>,
    /// The run as started (its trackers are replaced on a restart).
    spec: RunSpec,
    model: PairwiseModel,
    robot: Robot,
    sequence_name: String,
    /// The trackers: name and rule (as edited).
    trackers: Vec<(String, BpRule)>,
    /// Their parameters (as edited; one set for all).
    params: BpParams,
    seed: u64,
    /// The trackers of the run shown (a restart renames nothing but may change rules).
    names: Vec<String>,
    /// Per tracker, its records by frame.
    history: Vec<Vec<Arc<StepRecord<BpReport>>>>,
    /// Updates before this command's `Done` belong to a replaced run and are dropped.
    replaced_at: Option<u64>,
    /// Frames the run covers.
    count: usize,
    frame: usize,
    link: usize,
    /// The frame last read for showing.
    shown: Option<Shown>,
    frame_requested: Option<usize>,
    message: Option<String>,
}

/// A frame read for showing: its links' true points (those the trackers track) and its image.
struct Shown {
    index: usize,
    frame: Arc<Frame>,
    /// Per link, camera frame, metres (empty without ground truth).
    truth_m: Vec<Vec3>,
    texture: Option<egui::TextureHandle>,
}

/// What the articulated debugger runs.
pub struct BpAppSetup {
    /// The run: an articulated sequence and BP trackers (`dnbp`, `wager`).
    pub spec: RunSpec,
    /// The learned pairwise potentials (`None`: the spec's, read or learnt and cached).
    pub model: Option<PairwiseModel>,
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
    /// Starts tracking: see [`BpAppSetup`]; `repaint` is called after each step.
    pub fn new(setup: BpAppSetup, repaint: impl Fn() + Send + 'static) -> Result<Self, String> {
        let BpAppSetup { spec, model } = setup;
        let open = |e: crate::run::SpecError| EngineError::Open(e.to_string()).to_string();
        let model = match model {
            Some(m) => m,
            None => {
                let robot = spec.load_robot().map_err(open)?;
                spec.potentials_model(&robot).map_err(open)?.0
            }
        };
        let run = spec.open_articulated(Some(model.clone())).map_err(open)?;
        let robot = run.subject().clone();
        let sequence_name = run.info().sequence_name.clone();
        let names = run.info().trackers.clone();
        let count = run.len();
        let mut trackers = Vec::new();
        let mut params = None;
        for t in &spec.trackers {
            if let TrackerSpec::Bp {
                name,
                rule,
                params: p,
            } = t
            {
                trackers.push((name.clone(), *rule));
                params.get_or_insert_with(|| p.clone());
            }
        }
        let mut worker = EngineWorker::spawn(Engine::new(run), repaint);
        worker.send(Command::RunTo(count.saturating_sub(1)));
        let link = robot.link_index("left_elbow").unwrap_or(0);
        let n = names.len();
        Ok(Self {
            worker,
            seed: spec.seed,
            spec,
            model,
            robot,
            sequence_name,
            trackers,
            params: params.unwrap_or_default(),
            names,
            history: vec![Vec::new(); n],
            replaced_at: None,
            count,
            frame: 0,
            link,
            shown: None,
            frame_requested: None,
            message: None,
        })
    }

    /// Takes whatever the worker has sent since the last call.
    pub fn poll(&mut self) {
        let updates = self.worker.poll();
        self.apply(updates);
    }

    fn apply(&mut self, updates: Vec<Update<BpReport>>) {
        for u in updates {
            if let Some(at) = self.replaced_at {
                // Everything before the replacement is done belongs to the old run.
                if let Update::Done(seq) = u
                    && seq >= at
                {
                    self.replaced_at = None;
                }
                if !matches!(u, Update::Frame(_)) {
                    continue;
                }
            }
            match u {
                Update::Step { tracker, record } => {
                    if let Some(h) = self.history.get_mut(tracker) {
                        h.truncate(record.report.frame);
                        h.push(record);
                    }
                }
                Update::Truncate { tracker, from } => {
                    if let Some(h) = self.history.get_mut(tracker) {
                        h.truncate(from);
                    }
                }
                Update::Frame(frame) => self.show(frame),
                Update::Error(e) => self.message = Some(e),
                Update::Message(m) => self.message = Some(m),
                Update::Done(_) => {}
            }
        }
    }

    /// Waits until the worker has tracked every frame (or failed) and loaded the frame
    /// shown.
    pub fn wait_done(&mut self) {
        loop {
            let updates = self.worker.wait_idle();
            self.apply(updates);
            self.request_frame();
            if !self.worker.busy() {
                break;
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
        let spec = RunSpec {
            trackers: self
                .trackers
                .iter()
                .map(|(name, rule)| TrackerSpec::Bp {
                    name: name.clone(),
                    rule: *rule,
                    params: self.params.clone(),
                })
                .collect(),
            seed: self.seed,
            ..self.spec.clone()
        };
        match spec.open_articulated(Some(self.model.clone())) {
            Ok(run) => {
                self.names = run.info().trackers.clone();
                self.count = run.len();
                self.replaced_at = Some(
                    self.worker
                        .send(Command::Replace(Box::new(Engine::new(run)))),
                );
                self.worker
                    .send(Command::RunTo(self.count.saturating_sub(1)));
                self.history = vec![Vec::new(); self.names.len()];
                self.spec = spec;
                self.frame = 0;
                self.message = None;
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Frames tracked so far (by every tracker).
    pub fn tracked(&self) -> usize {
        self.history.iter().map(Vec::len).min().unwrap_or(0)
    }

    /// Shows frame `index` (clamped to the frames tracked).
    pub fn go_to(&mut self, index: usize) {
        self.frame = index.min(self.tracked().saturating_sub(1));
        self.request_frame();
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
        self.history
            .get(t)?
            .get(self.frame)?
            .report
            .nodes
            .get(self.link)
    }

    /// What went wrong last, if anything.
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }

    /// Asks the worker for the frame to show, unless it is there or asked for.
    fn request_frame(&mut self) {
        if self.shown_now().is_none() && self.frame_requested != Some(self.frame) {
            self.worker.send(Command::LoadFrame(self.frame));
            self.frame_requested = Some(self.frame);
        }
    }

    /// Keeps a loaded frame for showing, with its links' true points.
    fn show(&mut self, frame: Arc<Frame>) {
        let poses: Option<Vec<crate::Pose>> = self
            .robot
            .links
            .iter()
            .map(|l| frame.ground_truth(&l.name).copied())
            .collect();
        let truth_m = poses
            .map(|p| self.robot.link_points(&p, self.model.point))
            .unwrap_or_default();
        self.shown = Some(Shown {
            index: frame.index,
            frame,
            truth_m,
            texture: None,
        });
    }

    /// The frame read for showing, if it is the current one.
    fn shown_now(&self) -> Option<&Shown> {
        self.shown.as_ref().filter(|s| s.index == self.frame)
    }

    /// Uploads the shown frame's image once.
    fn texture(&mut self, ctx: &egui::Context) {
        if let Some(shown) = self.shown.as_mut()
            && shown.texture.is_none()
            && let Some(rgb) = shown.frame.rgb.as_ref()
        {
            let image =
                egui::ColorImage::from_rgb([rgb.width as usize, rgb.height as usize], &rgb.rgb);
            shown.texture =
                Some(ctx.load_texture("articulated-frame", image, egui::TextureOptions::LINEAR));
        }
    }

    /// Draws the whole debugger into `ui`.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        self.poll();
        ui.horizontal(|ui| {
            let last = self.tracked().saturating_sub(1);
            ui.label(format!(
                "{}: frame {} of {} ({} tracked), {} unary",
                self.sequence_name,
                self.frame,
                self.count,
                self.tracked(),
                self.spec.unary.name()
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
        self.request_frame();
        self.texture(ui.ctx());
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
                    ui.checkbox(&mut p.importance_correction, "importance_correction");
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
            for (t, name) in self.names.iter().enumerate() {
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
                for (t, name) in self.names.iter().enumerate() {
                    for (k, (share, label)) in
                        [(0, "α"), (1, "β"), (2, "γ")].into_iter().enumerate()
                    {
                        let points: Vec<[f64; 2]> = self.history[t]
                            .iter()
                            .enumerate()
                            .filter_map(|(f, r)| {
                                let n = r.report.nodes.get(self.link)?;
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
        let reports = self
            .history
            .iter()
            .filter_map(|h| h.get(self.frame).map(|r| &r.report));
        for (t, r) in reports.enumerate() {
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

/// Opens the articulated debugger in a window; `make` builds it, given the function
/// that asks the window to repaint. It closes when the user closes it or `close` holds.
pub fn run_articulated(
    make: impl FnOnce(Box<dyn Fn() + Send>) -> Result<BpApp, String>,
    close: Option<super::CloseWhen>,
) -> Result<(), String> {
    struct Window(BpApp, Option<super::CloseWhen>);
    impl eframe::App for Window {
        fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
            self.0.ui(ui);
            let _ = super::close_when(ui, self.1.as_ref());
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
                Ok(app) => Ok(Box::new(Window(app, close))),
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
    app.wait_done();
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
