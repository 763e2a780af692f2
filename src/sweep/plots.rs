//! The sweeps' plots, drawn with plotters into PNG files, each with a title, labelled axes
//! with units, tick labels and a legend (text in Ubuntu Light, the font egui ships):
//! AUC bars, the fig. 3.3 view of AUCs per condition with their spread over seeds,
//! accuracy against the ADD-S threshold, the reinvigoration rate over the frames, and
//! the articulated trackers' joint curves (fig. 5.4).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::SweepError;
use super::merge::Cell;
use crate::palette::tracker_rgb;

/// What the plots show of one tracker.
#[derive(Debug, Clone)]
pub struct TrackerSeries {
    /// The tracker.
    pub tracker: String,
    /// Mean ADD-S AUC over the occluded sequences' runs.
    pub auc_add_s_occluded: Option<f64>,
    /// The same over the unoccluded ones.
    pub auc_add_s_unoccluded: Option<f64>,
    /// Every frame's ADD-S with ground truth, metres.
    pub add_s_m: Vec<f64>,
    /// The mean rate at each frame index.
    pub mean_rate: Vec<f64>,
}

/// One condition (mode × occlusion group) of the fig. 3.3 view: each tracker's cell.
#[derive(Debug, Clone)]
pub(crate) struct ConditionBars {
    pub(crate) label: String,
    pub(crate) cells: Vec<(String, Cell)>,
}

const SIZE: (u32, u32) = (900, 520);
/// The name the font is registered under.
const FONT: &str = "sans-serif";

/// Registers the font once (plotters draws text only with a registered font).
fn font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(
                FONT,
                FontStyle::Normal,
                epaint_default_fonts::UBUNTU_LIGHT,
            )
            .map_err(|_| "the plot font could not be loaded".to_string())
        })
        .clone()
}

fn colour(i: usize) -> RGBColor {
    let [r, g, b] = tracker_rgb(i);
    RGBColor(r, g, b)
}

fn lighter(c: RGBColor, by: f64) -> RGBColor {
    let mix = |v: u8| (f64::from(v) + (255.0 - f64::from(v)) * by).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

type Root<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

fn draw(path: &Path, f: impl FnOnce(&Root<'_>) -> Result<(), String>) -> Result<(), SweepError> {
    let fail = |message: String| SweepError::Plot {
        path: path.to_path_buf(),
        message,
    };
    font().map_err(fail)?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    f(&root).map_err(fail)?;
    root.present().map_err(|e| fail(e.to_string()))
}

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Tick labels under a categorical axis: `labels[i]` (its lines one under the other)
/// centred at x = i; `at` gives the backend's pixel of an axis position.
fn category_labels<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    at: impl Fn(f64) -> (i32, i32),
    labels: &[String],
) -> Result<(), String> {
    let style = TextStyle::from((FONT, 15).into_font()).color(&BLACK).pos(
        plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Top,
        ),
    );
    // `at` is in the backend's pixels, the area draws in its own.
    let (bx, by) = area.get_base_pixel();
    for (i, label) in labels.iter().enumerate() {
        let (x, y) = at(i as f64);
        for (k, line) in label.lines().enumerate() {
            let position = (x - bx, y - by + 6 + 17 * k as i32);
            area.draw(&Text::new(line.to_string(), position, style.clone()))
                .map_err(text)?;
        }
    }
    Ok(())
}

/// The title, then the trackers' legend row under it; returns the area below both.
fn titled_with_legend<'a>(
    root: &DrawingArea<BitMapBackend<'a>, Shift>,
    title: &str,
    names: &[String],
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, String> {
    let area = root.titled(title, (FONT, 24)).map_err(text)?;
    legend_row(&area, names)
}

/// A row of legend entries (a filled square and a name per tracker) across the top of
/// `area`, wrapped to its width; returns the area below it.
fn legend_row<'a>(
    area: &DrawingArea<BitMapBackend<'a>, Shift>,
    names: &[String],
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, String> {
    let (width, _) = area.dim_in_pixel();
    let style = TextStyle::from((FONT, 15).into_font()).color(&BLACK);
    let (mut x, mut y) = (16i32, 6i32);
    for (i, name) in names.iter().enumerate() {
        let (w, _) = area.estimate_text_size(name, &style).map_err(text)?;
        let entry = 18 + w as i32 + 18;
        if x + entry > width as i32 - 8 {
            x = 16;
            y += 20;
        }
        area.draw(&Rectangle::new(
            [(x, y + 2), (x + 12, y + 14)],
            colour(i).filled(),
        ))
        .map_err(text)?;
        area.draw(&Text::new(name.clone(), (x + 18, y), style.clone()))
            .map_err(text)?;
        x += entry;
    }
    Ok(area.split_vertically(y + 24).1)
}

/// Writes `auc_add_s.png`, `auc_by_condition.png`, `accuracy_add_s.png` and `rate.png`
/// into `dir`.
pub(crate) fn write_object_plots(
    dir: &Path,
    series: &[TrackerSeries],
    bars: &[ConditionBars],
) -> Result<Vec<PathBuf>, SweepError> {
    let mut written = Vec::new();
    if series.is_empty() {
        return Ok(written);
    }
    let names: Vec<String> = series.iter().map(|s| s.tracker.clone()).collect();

    let path = dir.join("auc_add_s.png");
    draw(&path, |root| {
        let n = series.len() as f64;
        let mut chart = ChartBuilder::on(root)
            .caption("AUC of ADD-S per tracker", (FONT, 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5..n - 0.5, 0.0..1.0)
            .map_err(text)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("AUC of ADD-S up to 10 cm (0–1)")
            .x_desc("tracker")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(text)?;
        for (k, (label, lighten)) in [("unoccluded sequences", 0.55), ("occluded sequences", 0.0)]
            .into_iter()
            .enumerate()
        {
            let grey = lighter(RGBColor(90, 90, 90), lighten);
            chart
                .draw_series(series.iter().enumerate().filter_map(|(i, s)| {
                    let v = if k == 0 {
                        s.auc_add_s_unoccluded
                    } else {
                        s.auc_add_s_occluded
                    }?;
                    let x0 = i as f64 - 0.38 + 0.38 * k as f64;
                    Some(Rectangle::new(
                        [(x0, 0.0), (x0 + 0.36, v)],
                        lighter(colour(i), lighten).filled(),
                    ))
                }))
                .map_err(text)?
                .label(label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], grey.filled()));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(text)?;
        category_labels(root, |x| chart.backend_coord(&(x, 0.0)), &names)
    })?;
    written.push(path);

    if !bars.is_empty() {
        let path = dir.join("auc_by_condition.png");
        draw(&path, |root| {
            let area = root
                .titled(
                    "AUC per tracker and condition (mean ± std over seeds)",
                    (FONT, 24),
                )
                .map_err(text)?;
            let area = legend_row(&area, &names)?;
            for (panel, metric) in area.split_evenly((1, 2)).iter().zip(["ADD", "ADD-S"]) {
                condition_panel(panel, bars, &names, metric)?;
            }
            Ok(())
        })?;
        written.push(path);
    }

    let path = dir.join("accuracy_add_s.png");
    let accuracy: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            let n = s.add_s_m.len().max(1) as f64;
            (0..=100)
                .map(|mm| {
                    let t = f64::from(mm) / 1000.0;
                    let share = s.add_s_m.iter().filter(|&&d| d < t).count() as f64 / n;
                    (f64::from(mm) / 10.0, share)
                })
                .collect()
        })
        .collect();
    lines_plot(
        &path,
        "Frames with ADD-S below a threshold",
        &names,
        &accuracy,
        (0.0, 10.0, false),
        1.0,
        ("ADD-S threshold (cm)", "share of frames below (0–1)"),
    )?;
    written.push(path);

    let path = dir.join("rate.png");
    let frames = series
        .iter()
        .map(|s| s.mean_rate.len())
        .max()
        .unwrap_or(1)
        .max(2);
    let rates: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.mean_rate
                .iter()
                .enumerate()
                .map(|(k, &r)| (k as f64, r))
                .collect()
        })
        .collect();
    lines_plot(
        &path,
        "Mean reinvigoration rate over the frames",
        &names,
        &rates,
        (0.0, (frames - 1) as f64, true),
        1.0,
        ("frame", "reinvigoration rate (0–1)"),
    )?;
    written.push(path);
    Ok(written)
}

/// A plot of one line per tracker (`lines[i]` in tracker `i`'s colour) over
/// `x = (from, to, whole numbers only)` and y in [0, y_to], titled, with the trackers'
/// legend under the title and the axes described by `(x, y)`.
fn lines_plot(
    path: &Path,
    title: &str,
    names: &[String],
    lines: &[Vec<(f64, f64)>],
    (from, to, whole): (f64, f64, bool),
    y_to: f64,
    (x_desc, y_desc): (&str, &str),
) -> Result<(), SweepError> {
    draw(path, |root| {
        let area = titled_with_legend(root, title, names)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(from..to, 0.0..y_to)
            .map_err(text)?;
        let whole_numbers = |x: &f64| format!("{x:.0}");
        let mut mesh = chart.configure_mesh();
        if whole {
            mesh.x_labels(((to - from) as usize + 1).min(12))
                .x_label_formatter(&whole_numbers);
        }
        mesh.x_desc(x_desc)
            .y_desc(y_desc)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(text)?;
        for (i, line) in lines.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    line.iter().copied(),
                    colour(i).stroke_width(2),
                ))
                .map_err(text)?;
        }
        Ok(())
    })
}

/// One panel of the fig. 3.3 view: per condition a group of bars, one per tracker, with
/// whiskers of ± one standard deviation over seeds.
fn condition_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    bars: &[ConditionBars],
    trackers: &[String],
    metric: &str,
) -> Result<(), String> {
    let n = bars.len() as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(format!("AUC of {metric}"), (FONT, 19))
        .margin(10)
        .x_label_area_size(64)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5..n - 0.5, 0.0..1.0)
        .map_err(text)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc(format!("AUC of {metric} up to 10 cm (0–1)"))
        .x_desc("mode, occlusion")
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(text)?;
    let width = 0.8 / trackers.len().max(1) as f64;
    for (i, t) in trackers.iter().enumerate() {
        let c = colour(i);
        let pick = |cell: &Cell| {
            if metric == "ADD" {
                cell.add
            } else {
                cell.add_s
            }
        };
        let values: Vec<(f64, (f64, f64))> = bars
            .iter()
            .enumerate()
            .filter_map(|(g, b)| {
                let cell = b.cells.iter().find(|(name, _)| name == t)?;
                let x = g as f64 - 0.4 + width * (i as f64 + 0.5);
                Some((x, pick(&cell.1)))
            })
            .collect();
        chart
            .draw_series(values.iter().map(|&(x, (m, _))| {
                Rectangle::new([(x - width * 0.45, 0.0), (x + width * 0.45, m)], c.filled())
            }))
            .map_err(text)?;
        chart
            .draw_series(values.iter().map(|&(x, (m, s))| {
                ErrorBar::new_vertical(x, (m - s).max(0.0), m, (m + s).min(1.0), BLACK.filled(), 6)
            }))
            .map_err(text)?;
    }
    let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
    category_labels(area, |x| chart.backend_coord(&(x, 0.0)), &labels)
}

/// Writes a joint curve: per tracker, the share of link estimates below each threshold
/// (fig. 5.4), one line each in the trackers' colours; `point` names where the error is
/// measured (`centre`, `joint location`).
pub(crate) fn write_joint_curve(
    path: &Path,
    title: &str,
    point: &str,
    names: &[String],
    thresholds_m: &[f64],
    errors_m: &[Vec<f64>],
) -> Result<(), SweepError> {
    let lines: Vec<Vec<(f64, f64)>> = errors_m
        .iter()
        .map(|e| {
            thresholds_m
                .iter()
                .copied()
                .zip(crate::run::fraction_below(e, thresholds_m))
                .collect()
        })
        .collect();
    lines_plot(
        path,
        title,
        names,
        &lines,
        (0.0, thresholds_m.last().copied().unwrap_or(0.9), false),
        1.0,
        (
            &format!("threshold on the distance to the link's true {point} (m)"),
            "share of link estimates below (0–1)",
        ),
    )
}

/// Writes a plot of per-frame values to `path`: series `i` (named `names[i]`) has
/// `values[i][k]` at frame `k`; y runs from 0 to the largest value (with 5 % headroom).
/// `beliefscope label --plot` draws each pipeline's per-frame label error with it.
pub fn write_frame_lines(
    path: &Path,
    title: &str,
    names: &[String],
    values: &[Vec<f64>],
    y_desc: &str,
) -> Result<(), SweepError> {
    let frames = values.iter().map(Vec::len).max().unwrap_or(1).max(2);
    let top = values
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let lines: Vec<Vec<(f64, f64)>> = values
        .iter()
        .map(|v| v.iter().enumerate().map(|(k, &y)| (k as f64, y)).collect())
        .collect();
    lines_plot(
        path,
        title,
        names,
        &lines,
        (0.0, (frames - 1) as f64, true),
        if top > 0.0 { 1.05 * top } else { 1.0 },
        ("frame", y_desc),
    )
}
