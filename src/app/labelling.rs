//! The labelling view (`beliefscope label --view`, ch. 4.5): a recorded sequence's frame
//! with the robot rendered at the current labels as an overlay (green where the measured
//! depth agrees with the rendering, red where the frame sees through it, amber where
//! something is in front), pairs clicked on the image (each a pixel paired with the chosen
//! link's joint location) to register a frame, the pipeline run from it, its keyframes
//! listed with their checks and a button to reject or keep each, the ICP residual and the
//! drift correction plotted over the frames, beside the image a 3D view of the frame's
//! point cloud (grey) with the robot's surface at the current labels (orange: the model
//! cloud ICP registers, the side the frame can show) in it, and the labels written.
//!
//! Every action changes the [`LabelSession`] (the clicks and the parameters, the
//! labeller's keyframe decisions included) and nothing else, so the session saved beside
//! the labels replays to the same labels (`beliefscope label --session`). The actions run
//! on the UI thread: a registration takes a fraction of a second, a pipeline a few seconds
//! on a 60-frame sequence (`beliefscope bench`).

use std::path::PathBuf;

use egui::{Color32, Pos2, Stroke};
use glam::Vec3;

use super::view3d::{OrbitCamera, PointsCallback, ScenePoint};
use crate::dataset::recorded::{ClickFile, ClickPair, RecordedSequence};
use crate::geometry::Pose;
use crate::label::{
    LabelRun, LabelSession, OverlayPixel, Pipeline, Registration, label_sequence, register_frame,
    write_labels,
};
use crate::register::{DepthCloud, render_robot_depth};
use crate::robot::Robot;

/// The labelling view's state.
pub struct LabelApp {
    seq: RecordedSequence,
    robot: Robot,
    session: LabelSession,
    out: Option<PathBuf>,
    frame: usize,
    link: usize,
    registration: Option<Registration>,
    run: Option<LabelRun>,
    /// Bumped whenever the labels change, so the overlay is made again.
    generation: u64,
    shown: Option<Shown>,
    image_rect: Option<egui::Rect>,
    /// The 3D view's camera (aimed at the robot at the shown labels).
    orbit: OrbitCamera,
    /// The 3D view's points for (frame, generation).
    cloud: Option<(usize, u64, Vec<ScenePoint>)>,
    log: Vec<String>,
    message: Option<String>,
}

/// The frame shown, with its overlay.
struct Shown {
    frame: usize,
    generation: u64,
    texture: egui::TextureHandle,
}

impl LabelApp {
    /// Opens the view on `seq` with `session` (its clicks may be empty); "write labels"
    /// writes into `out`.
    pub fn new(
        seq: RecordedSequence,
        robot: Robot,
        session: LabelSession,
        out: Option<PathBuf>,
    ) -> Self {
        let frame = session.clicks.frame.min(seq.len().saturating_sub(1));
        // From above and to the side, 2.5 m ahead of the camera until labels say where the
        // robot is.
        let orbit = OrbitCamera {
            target_m: [0.0, 0.0, 2.5],
            distance_m: 2.6,
            yaw_rad: 0.9,
            pitch_rad: 0.3,
        };
        Self {
            seq,
            robot,
            session,
            out,
            frame,
            link: 0,
            registration: None,
            run: None,
            generation: 0,
            shown: None,
            image_rect: None,
            orbit,
            cloud: None,
            log: Vec::new(),
            message: None,
        }
    }

    /// The session as it stands.
    pub fn session(&self) -> &LabelSession {
        &self.session
    }

    /// The registration, once made.
    pub fn registration(&self) -> Option<&Registration> {
        self.registration.as_ref()
    }

    /// The labels, once the pipeline has run.
    pub fn run(&self) -> Option<&LabelRun> {
        self.run.as_ref()
    }

    /// The frame shown.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// What went wrong last, if anything.
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }

    /// Shows frame `index` (clamped).
    pub fn go_to(&mut self, index: usize) {
        self.frame = index.min(self.seq.len().saturating_sub(1));
    }

    /// Chooses the link whose joint location the next click marks; false if there is none
    /// of that name.
    pub fn select_link(&mut self, name: &str) -> bool {
        match self.robot.link_index(name) {
            Some(k) => {
                self.link = k;
                true
            }
            None => false,
        }
    }

    /// Where pixel `px` of the frame is on the screen (after the view was drawn once).
    pub fn screen_of(&self, px: [f32; 2]) -> Option<Pos2> {
        let rect = self.image_rect?;
        let scale = rect.width() / self.seq.camera().width as f32;
        Some(rect.min + egui::vec2(px[0] * scale, px[1] * scale))
    }

    /// Pairs pixel `px` of the shown frame with the selected link's joint location (in the
    /// base frame, by forward kinematics at the frame's joints).
    pub fn add_click(&mut self, px: [f32; 2]) {
        self.message = None;
        if !self.session.clicks.pairs.is_empty() && self.session.clicks.frame != self.frame {
            self.message = Some(format!(
                "the clicks are on frame {}: clear them to click on frame {}",
                self.session.clicks.frame, self.frame
            ));
            return;
        }
        let model = self
            .seq
            .joints(self.frame, &self.robot)
            .map_err(|e| e.to_string())
            .and_then(|q| {
                self.robot
                    .forward_kinematics(&Pose::IDENTITY, &q)
                    .map_err(|e| e.to_string())
            });
        match model {
            Ok(poses) => {
                self.session.clicks.frame = self.frame;
                self.session.clicks.pairs.push(ClickPair {
                    model_m: poses[self.link].translation.to_array(),
                    frame_m: None,
                    frame_px: Some(px),
                });
                self.log.push(format!(
                    "click {}: {} at ({:.0}, {:.0})",
                    self.session.clicks.pairs.len(),
                    self.robot.links[self.link].name,
                    px[0],
                    px[1]
                ));
            }
            Err(e) => self.message = Some(e),
        }
    }

    /// Forgets the clicks (and the registration and labels made from them).
    pub fn clear_clicks(&mut self) {
        self.session.clicks = ClickFile {
            frame: self.frame,
            pairs: Vec::new(),
        };
        self.registration = None;
        self.run = None;
        self.generation += 1;
    }

    /// Registers the clicked frame (the clicks aligned, then ICP).
    pub fn register(&mut self) {
        self.message = None;
        match register_frame(
            &self.seq,
            &self.robot,
            &self.session.clicks,
            &self.session.params,
        ) {
            Ok(r) => {
                self.log.push(format!(
                    "registered frame {}: ICP {} iterations, rmse {:.1} mm, fitness {:.2}",
                    r.frame,
                    r.icp.iterations,
                    r.icp.rmse_m * 1e3,
                    r.icp.fitness
                ));
                self.registration = Some(r);
                self.run = None;
                self.generation += 1;
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Runs the session's pipeline from the registration.
    pub fn label(&mut self) {
        self.message = None;
        let Some(registration) = &self.registration else {
            self.message = Some("register a frame first (three or more clicks)".into());
            return;
        };
        match label_sequence(&self.seq, &self.robot, registration, &self.session.params) {
            Ok(run) => {
                let kept = run.keyframes.iter().filter(|k| k.kept).count();
                self.log.push(format!(
                    "{}: {} frames labelled, {kept} of {} keyframes kept, ICP failed on {}",
                    run.pipeline.name(),
                    run.camera_from_base.len(),
                    run.keyframes.len(),
                    run.icp_failures.len()
                ));
                self.run = Some(run);
                self.generation += 1;
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Rejects keyframe `frame` if it is kept, keeps it if it was dropped, and labels
    /// again.
    pub fn toggle_keyframe(&mut self, frame: usize) {
        let kept = self
            .run
            .as_ref()
            .and_then(|r| r.keyframes.iter().find(|k| k.frame == frame))
            .map(|k| k.kept);
        let Some(kept) = kept else {
            return;
        };
        let p = &mut self.session.params;
        p.rejected_keyframes.retain(|&f| f != frame);
        p.accepted_keyframes.retain(|&f| f != frame);
        if kept {
            p.rejected_keyframes.push(frame);
        } else {
            p.accepted_keyframes.push(frame);
        }
        self.log.push(format!(
            "keyframe {frame} {} by the labeller",
            if kept { "rejected" } else { "kept" }
        ));
        self.label();
    }

    /// Writes the labels, `session.json` and `report.json` into the output folder.
    pub fn write(&mut self) {
        self.message = None;
        let (Some(run), Some(out)) = (&self.run, &self.out) else {
            self.message = Some("nothing to write: label first, with --out FOLDER".into());
            return;
        };
        let result = write_labels(out, &self.seq, &self.robot, run)
            .map_err(|e| e.to_string())
            .and_then(|n| {
                for (name, text) in [
                    ("session.json", serde_json::to_string_pretty(&self.session)),
                    ("report.json", serde_json::to_string_pretty(run)),
                ] {
                    let path = out.join(name);
                    let text = text.map_err(|e| e.to_string())?;
                    std::fs::write(&path, text)
                        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                }
                Ok(n)
            });
        match result {
            Ok(n) => self.log.push(format!(
                "wrote the labels of {n} frames to {}",
                out.display()
            )),
            Err(e) => self.message = Some(e),
        }
    }

    /// The base pose the view shows for frame `k`: the labels', else the registration's
    /// on its frame.
    fn pose_at(&self, k: usize) -> Option<Pose> {
        match (&self.run, &self.registration) {
            (Some(run), _) => run.camera_from_base.get(k).copied(),
            (None, Some(r)) if r.frame == k => Some(r.camera_from_base()),
            _ => None,
        }
    }

    /// The frame's image with the robot's overlay, made once per frame and labelling.
    fn texture(&mut self, ctx: &egui::Context) {
        if self
            .shown
            .as_ref()
            .is_some_and(|s| s.frame == self.frame && s.generation == self.generation)
        {
            return;
        }
        let (rgb, depth) = match self.seq.images(self.frame) {
            Ok(images) => images,
            Err(e) => {
                self.message = Some(e.to_string());
                return;
            }
        };
        let mut pixels = rgb.rgb.clone();
        if let Some(pose) = self.pose_at(self.frame)
            && let Ok(q) = self.seq.joints(self.frame, &self.robot)
            && let Ok(rendered) = render_robot_depth(&self.robot, &self.seq.camera(), &pose, &q)
        {
            let tolerance = self.session.params.overlay_tolerance_m;
            for ((px, &r), &d) in pixels
                .chunks_exact_mut(3)
                .zip(rendered.depth_m())
                .zip(depth.depth_m())
            {
                let tint: [u8; 3] = match OverlayPixel::of(r, d, tolerance) {
                    OverlayPixel::Off => continue,
                    OverlayPixel::NoDepth => [160, 160, 160],
                    OverlayPixel::Hidden => [255, 190, 40],
                    OverlayPixel::Agrees => [60, 220, 90],
                    OverlayPixel::SeenThrough => [240, 60, 60],
                };
                for (c, t) in px.iter_mut().zip(tint) {
                    *c = ((u16::from(*c) + u16::from(t)) / 2) as u8;
                }
            }
        }
        let image = egui::ColorImage::from_rgb([rgb.width as usize, rgb.height as usize], &pixels);
        self.shown = Some(Shown {
            frame: self.frame,
            generation: self.generation,
            texture: ctx.load_texture("labelling-frame", image, egui::TextureOptions::LINEAR),
        });
    }

    /// Draws the whole view into `ui`.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let last = self.seq.len().saturating_sub(1);
        ui.horizontal(|ui| {
            ui.label(format!(
                "{}: frame {} of {}",
                self.seq.name(),
                self.frame,
                self.seq.len()
            ));
            let mut frame = self.frame;
            ui.add(egui::Slider::new(&mut frame, 0..=last.max(1)).text("frame"));
            if frame != self.frame {
                self.go_to(frame);
            }
            let mut link = self.link;
            egui::ComboBox::from_label("click marks")
                .selected_text(self.robot.links[self.link].name.clone())
                .show_ui(ui, |ui| {
                    for (i, l) in self.robot.links.iter().enumerate() {
                        ui.selectable_value(&mut link, i, &l.name);
                    }
                });
            self.link = link;
        });
        ui.horizontal(|ui| {
            let mut pipeline = self.session.params.pipeline;
            egui::ComboBox::from_label("pipeline")
                .selected_text(pipeline.name())
                .show_ui(ui, |ui| {
                    for p in Pipeline::ALL {
                        ui.selectable_value(&mut pipeline, p, p.name());
                    }
                });
            self.session.params.pipeline = pipeline;
            let label = ui.label("keyframe_interval");
            ui.add(
                egui::DragValue::new(&mut self.session.params.keyframe_interval).range(1..=1000),
            )
            .labelled_by(label.id);
            let clicks = self.session.clicks.pairs.len();
            if ui
                .add_enabled(clicks >= 3, egui::Button::new("register"))
                .clicked()
            {
                self.register();
            }
            if ui
                .add_enabled(self.registration.is_some(), egui::Button::new("label"))
                .clicked()
            {
                self.label();
            }
            if ui
                .add_enabled(
                    self.run.is_some() && self.out.is_some(),
                    egui::Button::new("write labels"),
                )
                .clicked()
            {
                self.write();
            }
            if ui
                .add_enabled(clicks > 0, egui::Button::new("clear clicks"))
                .clicked()
            {
                self.clear_clicks();
            }
            ui.label(format!(
                "{clicks} clicks on frame {}",
                self.session.clicks.frame
            ));
        });
        if let Some(m) = &self.message {
            ui.colored_label(Color32::LIGHT_RED, m);
        }
        if let Some(line) = self.log.last() {
            ui.label(line);
        }
        self.keyframes(ui);
        self.residuals_plot(ui);
        self.texture(ui.ctx());
        let width = ui.available_width();
        ui.horizontal_top(|ui| {
            ui.allocate_ui(egui::vec2(0.58 * width, ui.available_height()), |ui| {
                self.image(ui);
            });
            self.view3d(ui);
        });
    }

    /// The frame's cloud (grey, every 4th pixel) and the robot's visible surface at the
    /// shown labels (orange), seen through the orbit camera (drag to turn, scroll to
    /// zoom).
    fn view3d(&mut self, ui: &mut egui::Ui) {
        let key = (self.frame, self.generation);
        if self.cloud.as_ref().map(|c| (c.0, c.1)) != Some(key) {
            // The view follows the robot from frame to frame.
            if let Some(pose) = self.pose_at(self.frame) {
                self.orbit.target_m = pose.translation.to_array();
            }
            let mut points = Vec::new();
            let camera = self.seq.camera();
            let range = self.session.params.max_range_m;
            if let Ok((_, depth)) = self.seq.images(self.frame)
                && let Ok(cloud) = DepthCloud::from_depth(&camera, &depth, 4, range)
            {
                points.extend(cloud.points_in_camera.iter().map(|&p| ScenePoint {
                    position_m: p,
                    rgba: [170, 170, 180, 255],
                    size_px: 3.0,
                }));
                if let Some(pose) = self.pose_at(self.frame)
                    && let Ok(q) = self.seq.joints(self.frame, &self.robot)
                    && let Ok(model) = render_robot_depth(&self.robot, &camera, &pose, &q)
                    && let Ok(model) = DepthCloud::from_depth(&camera, &model, 3, f32::MAX)
                {
                    points.extend(model.points_in_camera.iter().map(|&p| ScenePoint {
                        position_m: p,
                        rgba: [255, 140, 40, 255],
                        size_px: 2.0,
                    }));
                }
            }
            self.cloud = Some((key.0, key.1, points));
        }
        let size = ui.available_size().max(egui::vec2(80.0, 80.0));
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        if response.dragged() {
            let d = response.drag_delta();
            self.orbit.drag(d.x, d.y, 0.0);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.orbit.drag(0.0, 0.0, scroll);
            }
        }
        ui.painter()
            .rect_filled(rect, 0.0, Color32::from_rgb(18, 18, 24));
        let points = self.cloud.as_ref().map(|c| c.2.clone()).unwrap_or_default();
        let callback = PointsCallback::new(points, self.orbit, [rect.width(), rect.height()]);
        ui.painter()
            .add(eframe::egui_wgpu::Callback::new_paint_callback(
                rect, callback,
            ));
    }

    /// The keyframes with their checks, each with a button to reject or keep it.
    fn keyframes(&mut self, ui: &mut egui::Ui) {
        let Some(run) = &self.run else {
            return;
        };
        let mut toggle = None;
        egui::Grid::new("keyframes").striped(true).show(ui, |ui| {
            for h in [
                "keyframe", "moved mm", "rmse mm", "fitness", "overlay", "kept", "why", "",
            ] {
                ui.strong(h);
            }
            ui.end_row();
            for k in &run.keyframes {
                ui.label(k.frame.to_string());
                match k.refined {
                    Some(r) => ui.label(format!(
                        "{:.1}",
                        r.translation_distance_to(&k.predicted) * 1e3
                    )),
                    None => ui.label("–"),
                };
                ui.label(format!("{:.1}", k.rmse_m * 1e3));
                ui.label(format!("{:.2}", k.fitness));
                ui.label(format!("{:.2}", k.overlay_agreement));
                ui.label(if k.kept { "yes" } else { "no" });
                ui.label(&k.why);
                let action = if k.kept { "reject" } else { "keep" };
                if ui
                    .add_enabled(
                        k.frame != run.registration.frame,
                        egui::Button::new(format!("{action} keyframe {}", k.frame)),
                    )
                    .clicked()
                {
                    toggle = Some(k.frame);
                }
                ui.end_row();
            }
        });
        if let Some(f) = toggle {
            self.toggle_keyframe(f);
        }
    }

    /// ICP's RMSE where it ran (mm) and the drift correction's size (cm: how far the label
    /// is from the EKF's pose through the registration) over the frames.
    fn residuals_plot(&mut self, ui: &mut egui::Ui) {
        let Some(run) = &self.run else {
            return;
        };
        let rmse: Vec<[f64; 2]> = run
            .icp_rmse_m
            .iter()
            .enumerate()
            .filter(|(_, r)| r.is_finite())
            .map(|(k, r)| [k as f64, f64::from(*r) * 1e3])
            .collect();
        let drift: Vec<[f64; 2]> = (0..run.camera_from_base.len())
            .filter_map(|k| {
                let ekf = self.seq.ekf_from_base(k).ok()?;
                let predicted = run.camera_from_ekf.compose(&ekf);
                Some([
                    k as f64,
                    f64::from(run.camera_from_base[k].translation_distance_to(&predicted)) * 1e2,
                ])
            })
            .collect();
        let mut clicked = None;
        egui_plot::Plot::new("label residuals")
            .height(120.0)
            .legend(egui_plot::Legend::default())
            .include_y(0.0)
            .show(ui, |plot| {
                plot.points(
                    egui_plot::Points::new("ICP rmse (mm)", rmse)
                        .radius(2.5)
                        .color(Color32::from_rgb(80, 160, 255)),
                );
                plot.line(
                    egui_plot::Line::new("drift correction (cm)", drift)
                        .color(Color32::from_rgb(255, 140, 40)),
                );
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

    /// The frame with its overlay; a click adds a pair; the clicks drawn as numbered
    /// crosses.
    fn image(&mut self, ui: &mut egui::Ui) {
        let camera = self.seq.camera();
        let (w, h) = (camera.width as f32, camera.height as f32);
        let available = ui.available_size();
        let scale = (available.x / w).min(available.y / h).clamp(0.1, 4.0);
        let (rect, response) =
            ui.allocate_exact_size(egui::vec2(w * scale, h * scale), egui::Sense::click());
        self.image_rect = Some(rect);
        let painter = ui.painter_at(rect);
        match &self.shown {
            Some(s) => {
                let uv = egui::Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
                painter.image(s.texture.id(), rect, uv, Color32::WHITE);
            }
            None => {
                painter.rect_filled(rect, 0.0, Color32::DARK_GRAY);
            }
        }
        if self.session.clicks.frame == self.frame {
            for (i, pair) in self.session.clicks.pairs.iter().enumerate() {
                let at = match (pair.frame_px, pair.frame_m) {
                    (Some(px), _) => Some(egui::vec2(px[0], px[1])),
                    (None, Some(m)) => camera.project(Vec3::from(m)).map(|p| egui::vec2(p.x, p.y)),
                    (None, None) => None,
                };
                if let Some(p) = at {
                    let p = rect.min + p * scale;
                    let stroke = Stroke::new(2.0, Color32::WHITE);
                    painter
                        .line_segment([p - egui::vec2(5.0, 0.0), p + egui::vec2(5.0, 0.0)], stroke);
                    painter
                        .line_segment([p - egui::vec2(0.0, 5.0), p + egui::vec2(0.0, 5.0)], stroke);
                    painter.text(
                        p + egui::vec2(6.0, -6.0),
                        egui::Align2::LEFT_BOTTOM,
                        (i + 1).to_string(),
                        egui::FontId::proportional(12.0),
                        Color32::WHITE,
                    );
                }
            }
        }
        if response.clicked()
            && let Some(pos) = response.interact_pointer_pos()
        {
            let px = (pos - rect.min) / scale;
            self.add_click([px.x, px.y]);
        }
    }
}

/// Opens the labelling view in a window. It closes when the user closes it or `close`
/// holds.
pub fn run_labelling(app: LabelApp, close: Option<super::CloseWhen>) -> Result<(), String> {
    struct Window(LabelApp, Option<super::CloseWhen>);
    impl eframe::App for Window {
        fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
            self.0.ui(ui);
            let _ = super::close_when(ui, self.1.as_ref());
        }
    }
    let native = super::native_options("beliefscope: labelling", [1100.0, 900.0]);
    eframe::run_native(
        "beliefscope-labelling",
        native,
        Box::new(move |cc| {
            if let Some(render_state) = &cc.wgpu_render_state {
                super::view3d::PointPipeline::install(render_state);
            }
            Ok(Box::new(Window(app, close)))
        }),
    )
    .map_err(|e| format!("the window could not be opened: {e}"))
}
