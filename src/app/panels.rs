//! The app's panels: timeline, image view, 3D view, plots, rule panels and the particle
//! inspector. Each draws from [`App`]'s state and turns the user's input into its
//! methods (go to a frame, select a particle, set a rule).

use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use egui_plot::{Line, Plot, PlotPoints, VLine};

use super::view3d::{PointsCallback, ScenePoint};
use super::{App, Channel, ImageKind, Outline, Selection};
use crate::dataset::Frame;
use crate::filter::{Origin, RuleConfig};
use crate::geometry::BoxPx;
use crate::record::{tracker_rgb, weight_rgb};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

fn tracker_colour(t: usize) -> Color32 {
    let [r, g, b] = tracker_rgb(t);
    Color32::from_rgb(r, g, b)
}

fn ramp(v: f64) -> Color32 {
    let [r, g, b] = weight_rgb(v);
    Color32::from_rgb(r, g, b)
}

/// One number of an evidence triple.
type EvidenceField = fn(&crate::Evidence) -> f64;

const TRUTH: Color32 = Color32::from_rgb(60, 220, 90);

/// The whole window: timeline on top, rules left, inspector right, plots at the bottom,
/// image and 3D view in the middle.
pub(super) fn main(app: &mut App, ui: &mut egui::Ui) {
    egui::Panel::top("timeline").show(ui, |ui| timeline(app, ui));
    egui::Panel::bottom("status").show(ui, |ui| status(app, ui));
    egui::Panel::left("rules")
        .default_size(270.0)
        .show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| rules(app, ui));
        });
    egui::Panel::right("inspector")
        .default_size(230.0)
        .show(ui, |ui| inspector(app, ui));
    egui::Panel::bottom("plots")
        .default_size(230.0)
        .show(ui, |ui| plots(app, ui));
    egui::CentralPanel::default().show(ui, |ui| {
        let half = ui.available_width() * 0.5;
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                ui.set_width(half - 4.0);
                image_view(app, ui);
            });
            ui.vertical(|ui| {
                view_3d(app, ui);
            });
        });
    });
}

fn status(app: &App, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        if app.worker.busy() {
            ui.spinner();
            ui.label("tracking…");
        }
        if let Some(m) = app.messages.last() {
            ui.label(m);
        } else {
            ui.label(format!(
                "{} · object {} · {}",
                app.sequence,
                app.object,
                app.names.join(", ")
            ));
        }
    });
}

/// Play / pause, step, jump, the scrub slider, frame and time.
pub(super) fn timeline(app: &mut App, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        if ui
            .button("|<")
            .on_hover_text("first frame (Home)")
            .clicked()
        {
            app.go_to(0);
        }
        if ui.button("<").on_hover_text("step back (←)").clicked() {
            app.step_back();
        }
        let play = if app.playing { "pause" } else { "play" };
        if ui
            .button(play)
            .on_hover_text("play / pause (space)")
            .clicked()
        {
            app.toggle_play();
        }
        if ui.button(">").on_hover_text("step forward (→)").clicked() {
            app.step_forward();
        }
        if ui.button(">|").on_hover_text("last frame (End)").clicked() {
            app.go_to(app.len.saturating_sub(1));
        }
        let mut k = app.current;
        let last = app.len.saturating_sub(1);
        let slider = ui.add(
            egui::Slider::new(&mut k, 0..=last)
                .show_value(false)
                .text("frame")
                .clamping(egui::SliderClamping::Always),
        );
        if slider.changed() {
            app.go_to(k);
        }
        let time = app
            .history
            .iter()
            .find_map(|h| h.get(app.current))
            .map(|r| r.report.time_s)
            .or_else(|| app.frames.get(&app.current).map(|f| f.time_s));
        ui.label(format!(
            "{} / {}   t = {}",
            app.current,
            last,
            time.map_or("…".into(), |t| format!("{t:.3} s"))
        ));
        ui.add(
            egui::DragValue::new(&mut app.settings.playback_fps)
                .range(0.5..=60.0)
                .suffix(" fps"),
        )
        .on_hover_text("playback speed");
        if app.show_timings {
            let ms: f64 = app
                .history
                .iter()
                .filter_map(|h| h.get(app.current))
                .map(|r| r.report.timings.total_us / 1e3)
                .sum();
            if ms > 0.0 {
                ui.label(format!("step {ms:.1} ms (all trackers)"));
            }
        }
    });
}

/// The frame's image as an egui texture (RGB, or depth as grey: near bright).
fn image_texture(app: &mut App, ctx: &egui::Context, frame: &Frame) -> Option<egui::TextureHandle> {
    let kind = app.settings.image;
    if let Some((k, kd, t)) = &app.image_texture
        && *k == frame.index
        && *kd == kind
    {
        return Some(t.clone());
    }
    let image = match kind {
        ImageKind::Rgb => {
            let rgb = frame.rgb.as_ref()?;
            egui::ColorImage::from_rgb([rgb.width as usize, rgb.height as usize], &rgb.rgb)
        }
        ImageKind::Depth => {
            let depth = frame.depth.as_ref()?;
            let valid = depth
                .depth_m()
                .iter()
                .copied()
                .filter(|d| d.is_finite() && *d > 0.0);
            let (lo, hi) = valid.fold((f32::INFINITY, 0.0f32), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            });
            let span = (hi - lo).max(1e-3);
            let pixels: Vec<u8> = depth
                .depth_m()
                .iter()
                .map(|&d| {
                    if d.is_finite() && d > 0.0 {
                        (255.0 - 215.0 * (d - lo) / span) as u8
                    } else {
                        0
                    }
                })
                .collect();
            egui::ColorImage::from_gray([depth.width() as usize, depth.height() as usize], &pixels)
        }
    };
    let texture = ctx.load_texture(
        format!("frame-{}", frame.index),
        image,
        egui::TextureOptions::LINEAR,
    );
    app.image_texture = Some((frame.index, kind, texture.clone()));
    Some(texture)
}

/// Boundary pixels of `pose`'s silhouette, rendered at half resolution.
fn silhouette_outline(app: &App, frame: &Frame, pose: &crate::Pose) -> Vec<glam::Vec2> {
    let camera = frame.camera;
    let (w, h) = ((camera.width / 2).max(1), (camera.height / 2).max(1));
    let half = camera.crop(&camera.full_box(), w, h);
    let mut crops = DepthCrops::new();
    if CpuRenderer::new()
        .render(
            &app.outline_mesh,
            CropCameras::Shared(&half),
            std::slice::from_ref(pose),
            &mut crops,
        )
        .is_err()
        || crops.is_empty()
    {
        return Vec::new();
    }
    let depth = crops.crop(0);
    let inside = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < i64::from(w)
            && y < i64::from(h)
            && depth[(y * i64::from(w) + x) as usize] > 0.0
    };
    let sx = camera.width as f32 / w as f32;
    let sy = camera.height as f32 / h as f32;
    let mut out = Vec::new();
    for y in 0..i64::from(h) {
        for x in 0..i64::from(w) {
            if inside(x, y)
                && (!inside(x - 1, y)
                    || !inside(x + 1, y)
                    || !inside(x, y - 1)
                    || !inside(x, y + 1))
            {
                out.push(glam::Vec2::new(
                    (x as f32 + 0.5) * sx,
                    (y as f32 + 0.5) * sy,
                ));
            }
        }
    }
    out
}

fn outlines(app: &mut App, frame: &Frame) -> Vec<Outline> {
    if let Some((k, o)) = &app.outlines
        && *k == frame.index
    {
        return o.clone();
    }
    let mut out = Vec::new();
    if let Some(truth) = frame.ground_truth(&app.object) {
        out.push(Outline {
            tracker: None,
            points_px: silhouette_outline(app, frame, truth),
        });
    }
    for t in 0..app.names.len() {
        if let Some(r) = app.history[t].get(frame.index) {
            out.push(Outline {
                tracker: Some(t),
                points_px: silhouette_outline(app, frame, &r.report.estimate),
            });
        }
    }
    app.outlines = Some((frame.index, out.clone()));
    out
}

/// The RGB or depth image with the particles' projections (coloured by the channel),
/// the estimates' and the ground truth's outlines; hover a particle for its numbers,
/// click it to inspect it.
pub(super) fn image_view(app: &mut App, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        ui.selectable_value(&mut app.settings.image, ImageKind::Rgb, "RGB");
        ui.selectable_value(&mut app.settings.image, ImageKind::Depth, "depth");
        egui::ComboBox::from_label("colour")
            .selected_text(app.settings.channel.label())
            .show_ui(ui, |ui| {
                for c in Channel::ALL {
                    ui.selectable_value(&mut app.settings.channel, c, c.label());
                }
            });
        ui.checkbox(&mut app.settings.show_truth, "truth");
        ui.checkbox(&mut app.settings.show_estimates, "estimates");
    });
    app.await_current();
    let Some(frame) = app.frames.get(&app.current).cloned() else {
        ui.label("loading the frame…");
        return;
    };
    let texture = image_texture(app, ui.ctx(), &frame);
    let (w, h) = (frame.camera.width as f32, frame.camera.height as f32);
    let avail = ui.available_size();
    let scale = (avail.x / w).min((avail.y - 4.0).max(50.0) / h).max(0.05);
    let (response, painter) = ui.allocate_painter(Vec2::new(w * scale, h * scale), Sense::click());
    let origin = response.rect.min;
    let to_screen = |p: glam::Vec2| Pos2::new(origin.x + p.x * scale, origin.y + p.y * scale);
    match texture {
        Some(t) => {
            painter.image(
                t.id(),
                response.rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        None => {
            painter.rect_filled(response.rect, 0.0, Color32::from_gray(20));
        }
    }
    // Outlines.
    let outlines = outlines(app, &frame);
    for o in &outlines {
        let (show, colour) = match o.tracker {
            None => (app.settings.show_truth, TRUTH),
            Some(t) => (app.settings.show_estimates, tracker_colour(t)),
        };
        if !show {
            continue;
        }
        for p in &o.points_px {
            painter.rect_filled(
                Rect::from_center_size(to_screen(*p), Vec2::splat(1.5)),
                0.0,
                colour,
            );
        }
    }
    // Particles.
    let camera = frame.camera;
    let radius = app.settings.point_size * 0.5 + 0.5;
    let hover = response.hover_pos();
    let mut nearest: Option<(f32, usize, usize)> = None;
    for (t, history) in app.history.iter().enumerate() {
        let Some(record) = history.get(app.current) else {
            continue;
        };
        let values = app.settings.channel.values(&record.report);
        for (i, p) in record.report.particles.iter().enumerate() {
            let Some(px) = camera.project(p.camera_from_object.translation) else {
                continue;
            };
            let s = to_screen(px);
            if !response.rect.expand(4.0).contains(s) {
                continue;
            }
            painter.circle(
                s,
                radius,
                ramp(values.get(i).copied().unwrap_or(0.0)),
                Stroke::new(0.6, tracker_colour(t)),
            );
            if let Some(h) = hover {
                let d = h.distance(s);
                if d < 6.0 && nearest.is_none_or(|(bd, _, _)| d < bd) {
                    nearest = Some((d, t, i));
                }
            }
        }
    }
    if let Some(sel) = &app.selection
        && sel.frame == app.current
    {
        for p in &sel.outline_px {
            painter.rect_filled(
                Rect::from_center_size(to_screen(*p), Vec2::splat(1.5)),
                0.0,
                Color32::WHITE,
            );
        }
    }
    if let Some(sel) = &app.selection
        && sel.frame == app.current
        && let Some(r) = app.history.get(sel.tracker).and_then(|h| h.get(sel.frame))
        && let Some(p) = r.report.particles.get(sel.particle)
        && let Some(px) = camera.project(p.camera_from_object.translation)
    {
        painter.circle_stroke(
            to_screen(px),
            radius + 3.0,
            Stroke::new(2.0, Color32::WHITE),
        );
    }
    if let Some((_, t, i)) = nearest {
        let record = app.history[t][app.current].clone();
        response.clone().on_hover_ui_at_pointer(|ui| {
            particle_numbers(ui, &app.names[t], &record, i);
        });
        if response.clicked() {
            select(app, t, i);
        }
    }
}

fn particle_numbers(ui: &mut egui::Ui, tracker: &str, record: &super::StepRecord, i: usize) {
    let report = &record.report;
    let e = report.evidence.get(i).copied().unwrap_or_default();
    let w = report.weights.get(i).copied().unwrap_or(0.0);
    let origin = match report.origins.get(i) {
        Some(Origin::Candidate) => "candidate".to_string(),
        Some(Origin::Estimate) => "pose estimate".to_string(),
        Some(Origin::Belief { ancestor }) => format!("belief (ancestor {ancestor})"),
        None => "?".to_string(),
    };
    egui::Grid::new(("particle", tracker, i)).show(ui, |ui| {
        ui.label("tracker");
        ui.label(format!("{tracker}, particle {i}"));
        ui.end_row();
        ui.label("support L");
        ui.label(format!("{:.4}", e.likelihood));
        ui.end_row();
        ui.label("doubt C");
        ui.label(format!("{:.4}", e.doubt));
        ui.end_row();
        ui.label("ambiguity A");
        ui.label(format!("{:.4}", e.ambiguity));
        ui.end_row();
        ui.label("weight");
        ui.label(format!("{w:.5}"));
        ui.end_row();
        ui.label("from");
        ui.label(origin);
        ui.end_row();
        // A PoseRBPF particle is a translation with a rotation posterior: its pose is the
        // best bin's rotation, which holds this share of the posterior.
        if let Some(mass) = report.rotation_mass.get(i) {
            ui.label("best rotation bin");
            ui.label(format!("{:.1} % of the posterior", 100.0 * mass));
            ui.end_row();
        }
    });
}

/// Selects a particle at the current frame and explains it (its rendering's
/// support/doubt/ambiguity pixels).
pub(super) fn select(app: &mut App, tracker: usize, particle: usize) {
    let frame_index = app.current;
    let pose = app
        .history
        .get(tracker)
        .and_then(|h| h.get(frame_index))
        .and_then(|r| r.report.particles.get(particle))
        .map(|p| p.camera_from_object);
    let outline_px = match (pose, app.frames.get(&frame_index)) {
        (Some(pose), Some(frame)) => silhouette_outline(app, frame, &pose),
        _ => Vec::new(),
    };
    let explanation = match (pose, &app.depth_evidence, app.frames.get(&frame_index)) {
        (Some(pose), Some(model), Some(frame)) => match model.explain(frame, &pose) {
            Ok(e) => e,
            Err(e) => {
                app.messages
                    .push(format!("explaining particle {particle}: {e}"));
                None
            }
        },
        _ => None,
    };
    let doubt = match (pose, &app.learned_evidence, app.frames.get(&frame_index)) {
        (Some(pose), Some(model), Some(frame)) => match model.explain(frame, &pose) {
            Ok(e) => e,
            Err(e) => {
                app.messages
                    .push(format!("explaining particle {particle}'s doubt: {e}"));
                None
            }
        },
        _ => None,
    };
    app.selection = Some(Selection {
        tracker,
        frame: frame_index,
        particle,
        explanation,
        texture: None,
        doubt,
        doubt_texture: None,
        outline_px,
    });
}

/// The selected particle: its numbers and its support (green) / doubt (red) /
/// ambiguity (grey) image.
pub(super) fn inspector(app: &mut App, ui: &mut egui::Ui) {
    ui.heading("particle");
    let Some(sel) = app.selection.as_mut() else {
        ui.label("click a particle on the image to inspect it");
        return;
    };
    let Some(record) = app
        .history
        .get(sel.tracker)
        .and_then(|h| h.get(sel.frame))
        .cloned()
    else {
        ui.label("its frame is being re-run");
        return;
    };
    ui.label(format!("frame {}", sel.frame));
    particle_numbers(ui, &app.names[sel.tracker], &record, sel.particle);
    if let Some(doubt) = &sel.doubt {
        ui.label(format!(
            "learned C {:.3}: why it was doubted (|dC/dpixel|, bright = drives the doubt)",
            doubt.doubt
        ));
        if sel.doubt_texture.is_none() {
            let side = doubt.side_px as usize;
            let image = egui::ColorImage::from_gray([side, side], &doubt.gradient_grey());
            sel.doubt_texture = Some(ui.ctx().load_texture(
                format!("doubt-{}-{}-{}", sel.tracker, sel.frame, sel.particle),
                image,
                egui::TextureOptions::NEAREST,
            ));
        }
        if let Some(t) = &sel.doubt_texture {
            let side = ui.available_width().clamp(64.0, 220.0);
            ui.image((t.id(), Vec2::splat(side)));
        }
    }
    let Some(explanation) = &sel.explanation else {
        ui.label("no explanation (RGB mode, or the particle projects off the image)");
        return;
    };
    if sel.texture.is_none() {
        let side = explanation.side_px as usize;
        let image = egui::ColorImage::from_rgb([side, side], &explanation.class_rgb());
        sel.texture = Some(ui.ctx().load_texture(
            format!("explain-{}-{}-{}", sel.tracker, sel.frame, sel.particle),
            image,
            egui::TextureOptions::NEAREST,
        ));
    }
    if let Some(t) = &sel.texture {
        let side = ui.available_width().clamp(64.0, 220.0);
        ui.image((t.id(), Vec2::splat(side)));
    }
    ui.horizontal(|ui| {
        ui.colored_label(Color32::from_rgb(40, 200, 70), "support");
        ui.colored_label(Color32::from_rgb(220, 40, 40), "doubt");
        ui.colored_label(Color32::from_gray(150), "ambiguity");
    });
    let e = explanation.evidence;
    ui.label(format!(
        "from these pixels: L {:.3}, C {:.3}, A {:.3}",
        e.likelihood, e.doubt, e.ambiguity
    ));
    let crop: &BoxPx = &explanation.crop;
    ui.label(format!(
        "crop ({:.0}, {:.0})–({:.0}, {:.0}) px",
        crop.x1, crop.y1, crop.x2, crop.y2
    ));
}

/// The scene in 3D: the depth image's points, the object at the truth and at each
/// estimate, the particles; drag to orbit, scroll to zoom.
pub(super) fn view_3d(app: &mut App, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        ui.label("3D");
        ui.add(
            egui::DragValue::new(&mut app.settings.point_size)
                .range(1.0..=12.0)
                .speed(0.1)
                .prefix("size "),
        );
        if ui.button("reset view").clicked() {
            app.settings.orbit = super::OrbitCamera::default();
            if let Some(t) = app
                .frames
                .get(&app.current)
                .and_then(|f| f.ground_truth(&app.object).copied())
            {
                app.settings.orbit.target_m = t.translation.to_array();
            }
        }
    });
    let size = ui.available_size().max(Vec2::new(80.0, 80.0));
    let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
    if response.dragged() {
        let d = response.drag_delta();
        app.settings.orbit.drag(d.x, d.y, 0.0);
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            app.settings.orbit.drag(0.0, 0.0, scroll);
        }
    }
    let points = scene_points(app);
    ui.painter()
        .rect_filled(rect, 0.0, Color32::from_rgb(18, 18, 24));
    let callback = PointsCallback::new(points, app.settings.orbit, [rect.width(), rect.height()]);
    ui.painter()
        .add(eframe::egui_wgpu::Callback::new_paint_callback(
            rect, callback,
        ));
}

fn scene_points(app: &App) -> Vec<ScenePoint> {
    let mut points = Vec::new();
    let Some(frame) = app.frames.get(&app.current) else {
        return points;
    };
    if let Some(depth) = &frame.depth {
        let step = ((frame.camera.width / 96).max(1)) as usize;
        let w = depth.width() as usize;
        for y in (0..depth.height() as usize).step_by(step) {
            for x in (0..w).step_by(step) {
                let d = depth.depth_m()[y * w + x];
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let p = frame
                    .camera
                    .back_project(glam::Vec2::new(x as f32, y as f32), d);
                let rgba = match &frame.rgb {
                    Some(rgb) if rgb.width as usize == w => {
                        let k = (y * w + x) * 3;
                        [rgb.rgb[k], rgb.rgb[k + 1], rgb.rgb[k + 2], 255]
                    }
                    _ => [160, 160, 160, 255],
                };
                points.push(ScenePoint {
                    position_m: p,
                    rgba,
                    size_px: 2.0,
                });
            }
        }
    }
    let mut object_at = |pose: &crate::Pose, rgba: [u8; 4]| {
        for s in &app.surface {
            points.push(ScenePoint {
                position_m: pose.transform_point(*s),
                rgba,
                size_px: 2.5,
            });
        }
    };
    if app.settings.show_truth
        && let Some(t) = frame.ground_truth(&app.object)
    {
        object_at(t, [60, 220, 90, 255]);
    }
    if app.settings.show_estimates {
        for (t, h) in app.history.iter().enumerate() {
            if let Some(r) = h.get(app.current) {
                let [cr, cg, cb] = tracker_rgb(t);
                object_at(&r.report.estimate, [cr, cg, cb, 255]);
            }
        }
    }
    for h in &app.history {
        if let Some(r) = h.get(app.current) {
            let values = app.settings.channel.values(&r.report);
            for (i, p) in r.report.particles.iter().enumerate() {
                let [cr, cg, cb] = weight_rgb(values.get(i).copied().unwrap_or(0.0));
                points.push(ScenePoint {
                    position_m: p.camera_from_object.translation,
                    rgba: [cr, cg, cb, 255],
                    size_px: app.settings.point_size + 1.0,
                });
            }
        }
    }
    points
}

/// Rate, ESS, mean L / C / A and ADD-S over frames, the current frame marked; click to
/// jump there.
pub(super) fn plots(app: &mut App, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        for (t, name) in app.names.iter().enumerate() {
            ui.colored_label(tracker_colour(t), name.as_str());
        }
        ui.separator();
        ui.label("L / C / A of");
        for (t, name) in app.names.iter().enumerate() {
            ui.selectable_value(&mut app.focus, t, name.as_str());
        }
    });
    let current = app.current as f64;
    let mut jump = None;
    let width = (ui.available_width() / 4.0 - 6.0).max(60.0);
    let height = (ui.available_height() - 4.0).max(60.0);
    ui.horizontal(|ui| {
        type Series = fn(&super::StepRecord) -> Option<f64>;
        let per_tracker: [(&str, Series); 3] = [
            ("rate", |r| Some(r.report.plan.rate)),
            ("ESS", |r| Some(r.report.ess)),
            ("ADD-S (m)", |r| r.accuracy.add_s_m),
        ];
        for (title, f) in per_tracker {
            let response = Plot::new(title)
                .width(width)
                .height(height)
                .y_axis_label(title)
                .allow_scroll(false)
                .allow_drag(false)
                .show(ui, |p| {
                    for (t, h) in app.history.iter().enumerate() {
                        let pts: Vec<[f64; 2]> = h
                            .iter()
                            .enumerate()
                            .filter_map(|(k, r)| f(r).map(|v| [k as f64, v]))
                            .collect();
                        p.line(
                            Line::new(format!("{title} {}", app.names[t]), PlotPoints::from(pts))
                                .color(tracker_colour(t)),
                        );
                    }
                    p.vline(VLine::new("current", current).color(Color32::WHITE));
                });
            if response.response.clicked()
                && let Some(pos) = response.response.interact_pointer_pos()
            {
                jump = Some(response.transform.value_from_position(pos).x);
            }
        }
        let focus = app.focus.min(app.history.len().saturating_sub(1));
        let response = Plot::new("evidence")
            .width(width)
            .height(height)
            .y_axis_label("mean L (green) C (red) A (grey)")
            .allow_scroll(false)
            .allow_drag(false)
            .show(ui, |p| {
                if let Some(h) = app.history.get(focus) {
                    let series: [(&str, Color32, EvidenceField); 3] = [
                        ("mean L", Color32::from_rgb(40, 200, 70), |e| e.likelihood),
                        ("mean C", Color32::from_rgb(220, 40, 40), |e| e.doubt),
                        ("mean A", Color32::from_gray(150), |e| e.ambiguity),
                    ];
                    for (name, colour, f) in series {
                        let pts: Vec<[f64; 2]> = h
                            .iter()
                            .enumerate()
                            .map(|(k, r)| [k as f64, f(&r.report.mean_evidence())])
                            .collect();
                        p.line(Line::new(name, PlotPoints::from(pts)).color(colour));
                    }
                }
                p.vline(VLine::new("current", current).color(Color32::WHITE));
            });
        if response.response.clicked()
            && let Some(pos) = response.response.interact_pointer_pos()
        {
            jump = Some(response.transform.value_from_position(pos).x);
        }
    });
    if let Some(x) = jump {
        app.go_to(x.round().max(0.0) as usize);
    }
}

/// One panel per tracker: its rule and every parameter (the TOML names), editable; an
/// edit re-runs the tracker from the current frame. Load / save a config as TOML.
pub(super) fn rules(app: &mut App, ui: &mut egui::Ui) {
    ui.heading("rules");
    let mut edits: Vec<(usize, RuleConfig)> = Vec::new();
    for t in 0..app.names.len() {
        let Some(config) = app.config(t) else {
            if let Some(crate::run::TrackerSpec::Rbpf {
                name,
                particles,
                reinvigorate,
                params,
            }) = app.tracker(t)
            {
                rbpf_panel(ui, t, name, *particles, *reinvigorate, params);
            }
            continue;
        };
        let rule = config.rule.clone();
        let rate = app
            .history
            .get(t)
            .and_then(|h| h.get(app.current))
            .map(|r| r.report.plan.rate);
        let title = egui::RichText::new(format!("{} · rule {}", app.names[t], rule.name()))
            .color(tracker_colour(t));
        egui::CollapsingHeader::new(title)
            .id_salt(("rule", t))
            .default_open(true)
            .show(ui, |ui| {
                ui.label(egui::RichText::new(rule.summary()).small());
                ui.label(egui::RichText::new(format!("evidence: {}", app.evidence_name)).small());
                let mut kind = rule.name();
                egui::ComboBox::new(("kind", t), "rule")
                    .selected_text(kind)
                    .show_ui(ui, |ui| {
                        for r in RuleConfig::all_defaults() {
                            ui.selectable_value(&mut kind, r.name(), r.name());
                        }
                    });
                if kind != rule.name()
                    && let Some(r) = RuleConfig::default_for(kind)
                {
                    edits.push((t, r));
                }
                if let Some(edited) = rule_parameters(ui, t, &rule) {
                    edits.push((t, edited));
                }
                ui.label(format!(
                    "particles {}, resampling {}",
                    config.particles,
                    config.resampling.name()
                ));
                if let Some(rate) = rate {
                    ui.label(format!("rate at this frame: {rate:.3}"));
                }
            });
    }
    for (t, rule) in edits {
        app.set_rule(t, rule);
    }
    ui.separator();
    let label = ui.label("config file (TOML)");
    ui.text_edit_singleline(&mut app.settings.config_path)
        .labelled_by(label.id);
    ui.horizontal(|ui| {
        if ui.button("Load").clicked() {
            load_config(app);
        }
        if ui.button("Save").clicked() {
            save_config(app);
        }
    });
    ui.separator();
    let label = ui.label("recording (.rrd)");
    ui.text_edit_singleline(&mut app.settings.recording_path)
        .labelled_by(label.id);
    ui.horizontal(|ui| {
        if ui.button("Save .rrd").clicked() {
            let path = std::path::PathBuf::from(&app.settings.recording_path);
            app.save_recording(path);
        }
        if ui.button("Open in Rerun").clicked() {
            app.open_in_rerun();
        }
    });
}

/// A PoseRBPF baseline's panel: what it is and its parameters (not editable: it has no
/// reinvigoration rule; its share redrawn from the box is fixed by its kind).
fn rbpf_panel(
    ui: &mut egui::Ui,
    t: usize,
    name: &str,
    particles: usize,
    reinvigorate: f64,
    params: &crate::filter::RbpfParams,
) {
    let title = egui::RichText::new(format!("{name} · PoseRBPF")).color(tracker_colour(t));
    egui::CollapsingHeader::new(title)
        .id_salt(("rule", t))
        .default_open(true)
        .show(ui, |ui| {
            ui.label(
                egui::RichText::new(
                    "translation particles, each with a posterior over rotation bins \
                     matched to depth templates; a particle is drawn at its best bin",
                )
                .small(),
            );
            egui::Grid::new(("rbpf", t)).show(ui, |ui| {
                for (key, value) in [
                    ("particles", particles.to_string()),
                    (
                        "redrawn from the box",
                        format!("{:.0} %", 100.0 * reinvigorate),
                    ),
                    (
                        "rotation bins",
                        (params.viewpoints * params.in_plane).to_string(),
                    ),
                    ("blur", format!("{}", params.blur)),
                    ("sigma", format!("{}", params.sigma)),
                ] {
                    ui.label(key);
                    ui.label(value);
                    ui.end_row();
                }
            });
        });
}

/// Draws one rule's parameters as editors; returns the rule with the edit applied.
fn rule_parameters(ui: &mut egui::Ui, t: usize, rule: &RuleConfig) -> Option<RuleConfig> {
    let toml::Value::Table(mut table) = toml::Value::try_from(rule).ok()? else {
        return None;
    };
    let mut changed = false;
    egui::Grid::new(("params", t)).show(ui, |ui| {
        for (key, _) in rule.parameters() {
            let Some(value) = table.get_mut(&key) else {
                continue;
            };
            let label = ui.label(&key);
            match value {
                toml::Value::Float(v) => {
                    let mut x = *v;
                    let r = ui
                        .add(egui::DragValue::new(&mut x).speed(0.01).max_decimals(4))
                        .labelled_by(label.id);
                    if (r.changed() && !r.dragged()) || r.drag_stopped() {
                        changed |= x != *v;
                        *v = x;
                    }
                }
                toml::Value::Integer(v) => {
                    let mut x = *v;
                    let r = ui
                        .add(egui::DragValue::new(&mut x).speed(0.2))
                        .labelled_by(label.id);
                    if (r.changed() && !r.dragged()) || r.drag_stopped() {
                        changed |= x != *v;
                        *v = x;
                    }
                }
                toml::Value::Boolean(v) => {
                    let mut x = *v;
                    if ui.checkbox(&mut x, "").labelled_by(label.id).changed() {
                        changed = true;
                        *v = x;
                    }
                }
                other => {
                    ui.label(other.to_string());
                }
            }
            ui.end_row();
        }
    });
    if !changed {
        return None;
    }
    toml::Value::Table(table).try_into().ok()
}

fn save_config(app: &mut App) {
    let path = std::path::PathBuf::from(&app.settings.config_path);
    let t = app.focus.min(app.names.len().saturating_sub(1));
    let Some(config) = app.config(t) else {
        app.messages
            .push(format!("{} has no tracker config to save", app.names[t]));
        return;
    };
    let message = match std::fs::write(&path, config.to_toml()) {
        Ok(()) => format!("saved {}'s config to {}", app.names[t], path.display()),
        Err(e) => format!("cannot write {}: {e}", path.display()),
    };
    app.messages.push(message);
}

fn load_config(app: &mut App) {
    let path = std::path::PathBuf::from(&app.settings.config_path);
    match crate::TrackerConfig::load(&path) {
        Ok(config) => {
            // The file's rule goes to the tracker of that rule, else to the focused one.
            let t = (0..app.names.len())
                .find(|&t| {
                    app.config(t)
                        .is_some_and(|c| c.rule.name() == config.rule.name())
                })
                .unwrap_or(app.focus);
            let name = app.names.get(t).cloned().unwrap_or_default();
            app.set_rule(t, config.rule);
            app.messages.push(format!(
                "loaded {}: rule applied to {name} from frame {}",
                path.display(),
                app.current
            ));
        }
        Err(e) => app.messages.push(e.to_string()),
    }
}
