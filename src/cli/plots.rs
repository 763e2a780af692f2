//! `eval`'s plots, drawn with plotters into PNG files: AUC bars, accuracy against the
//! ADD-S threshold, and the reinvigoration rate over time. They carry no text (no font is
//! needed to draw them): `table.md` gives the axes and each tracker's colour.

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow};
use beliefscope::record::tracker_rgb;
use plotters::prelude::*;

/// What the plots show of one tracker.
#[derive(Debug, Clone)]
pub(crate) struct TrackerSeries {
    pub(crate) tracker: String,
    pub(crate) auc_add_s_occluded: Option<f64>,
    pub(crate) auc_add_s_unoccluded: Option<f64>,
    /// Every frame's ADD-S, metres (`∞` without ground truth).
    pub(crate) add_s_m: Vec<f64>,
    /// The mean rate at each frame index.
    pub(crate) mean_rate: Vec<f64>,
}

const SIZE: (u32, u32) = (640, 400);
const MARGIN: i32 = 30;

fn colour(i: usize, lighten: f64) -> RGBColor {
    let [r, g, b] = tracker_rgb(i);
    let mix = |c: u8| (f64::from(c) + (255.0 - f64::from(c)) * lighten).round() as u8;
    RGBColor(mix(r), mix(g), mix(b))
}

/// Pixel position of (x, y) in [0, 1]² inside the margins.
fn at(x: f64, y: f64) -> (i32, i32) {
    let (w, h) = (SIZE.0 as i32 - 2 * MARGIN, SIZE.1 as i32 - 2 * MARGIN);
    (
        MARGIN + (x.clamp(0.0, 1.0) * f64::from(w)).round() as i32,
        MARGIN + ((1.0 - y.clamp(0.0, 1.0)) * f64::from(h)).round() as i32,
    )
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn frame(area: &Area<'_>, vertical_lines: usize) -> Result<()> {
    let err = |e| anyhow!("drawing: {e}");
    area.fill(&WHITE).map_err(err)?;
    let grey = RGBColor(220, 220, 220);
    for k in 0..=5 {
        let y = k as f64 / 5.0;
        area.draw(&PathElement::new(vec![at(0.0, y), at(1.0, y)], grey))
            .map_err(err)?;
    }
    for k in 0..=vertical_lines {
        let x = k as f64 / vertical_lines.max(1) as f64;
        area.draw(&PathElement::new(vec![at(x, 0.0), at(x, 1.0)], grey))
            .map_err(err)?;
    }
    area.draw(&PathElement::new(
        vec![at(0.0, 1.0), at(0.0, 0.0), at(1.0, 0.0)],
        BLACK,
    ))
    .map_err(err)?;
    Ok(())
}

/// Writes `auc_add_s.png`, `accuracy_add_s.png` and `rate.png` into `dir`.
pub(crate) fn write_plots(dir: &Path, series: &[TrackerSeries]) -> Result<Vec<PathBuf>> {
    let err = |e| anyhow!("drawing: {e}");
    let mut written = Vec::new();
    if series.is_empty() {
        return Ok(written);
    }

    // AUC of ADD-S per tracker: unoccluded (light) and occluded (full colour) bars.
    let path = dir.join("auc_add_s.png");
    {
        let area = BitMapBackend::new(&path, SIZE).into_drawing_area();
        frame(&area, 0)?;
        let slot = 1.0 / series.len() as f64;
        for (i, s) in series.iter().enumerate() {
            for (k, (value, lighten)) in
                [(s.auc_add_s_unoccluded, 0.55), (s.auc_add_s_occluded, 0.0)]
                    .into_iter()
                    .enumerate()
            {
                let Some(v) = value else { continue };
                let x0 = slot * (i as f64 + 0.15 + 0.35 * k as f64);
                let x1 = x0 + slot * 0.33;
                area.draw(&Rectangle::new(
                    [at(x0, v), at(x1, 0.0)],
                    colour(i, lighten).filled(),
                ))
                .map_err(err)?;
            }
        }
        area.present().map_err(err)?;
    }
    written.push(path);

    // Share of frames with ADD-S below a threshold, 0 to 10 cm.
    let path = dir.join("accuracy_add_s.png");
    {
        let area = BitMapBackend::new(&path, SIZE).into_drawing_area();
        frame(&area, 10)?;
        for (i, s) in series.iter().enumerate() {
            let n = s.add_s_m.len().max(1) as f64;
            let points: Vec<(i32, i32)> = (0..=100)
                .map(|mm| {
                    let t = f64::from(mm) / 1000.0;
                    let share = s.add_s_m.iter().filter(|&&d| d < t).count() as f64 / n;
                    at(f64::from(mm) / 100.0, share)
                })
                .collect();
            area.draw(&PathElement::new(points, colour(i, 0.0).stroke_width(2)))
                .map_err(err)?;
        }
        area.present().map_err(err)?;
    }
    written.push(path);

    // Mean reinvigoration rate at each frame.
    let path = dir.join("rate.png");
    {
        let area = BitMapBackend::new(&path, SIZE).into_drawing_area();
        let frames = series.iter().map(|s| s.mean_rate.len()).max().unwrap_or(0);
        frame(&area, frames.div_ceil(10).max(1))?;
        for (i, s) in series.iter().enumerate() {
            let last = s.mean_rate.len().saturating_sub(1).max(1) as f64;
            let points: Vec<(i32, i32)> = s
                .mean_rate
                .iter()
                .enumerate()
                .map(|(k, &r)| at(k as f64 / last, r))
                .collect();
            area.draw(&PathElement::new(points, colour(i, 0.0).stroke_width(2)))
                .map_err(err)?;
        }
        area.present().map_err(err)?;
    }
    written.push(path);
    Ok(written)
}

/// Writes `joint_curve.png`: per tracker, the share of link estimates below each
/// threshold from 0 to 0.90 m (fig. 5.4), one line each in the trackers' colours.
pub(crate) fn write_joint_curve(path: &Path, curves: &[Vec<(f64, f64)>]) -> Result<()> {
    let err = |e| anyhow!("drawing: {e}");
    let area = BitMapBackend::new(path, SIZE).into_drawing_area();
    frame(&area, 18)?;
    for (i, c) in curves.iter().enumerate() {
        let points: Vec<(i32, i32)> = c.iter().map(|&(t, f)| at(t / 0.9, f)).collect();
        area.draw(&PathElement::new(points, colour(i, 0.0).stroke_width(2)))
            .map_err(err)?;
    }
    area.present().map_err(err)?;
    Ok(())
}

/// The key to the plots, for `table.md`.
pub(crate) fn legend(series: &[String]) -> String {
    let mut text = String::from(
        "\n## Plots\n\nNo text is drawn on them; the axes:\n\n\
         - `auc_add_s.png`: AUC of ADD-S (0 to 1, grid every 0.2) per tracker, light bar \
         unoccluded, full bar occluded sequences;\n\
         - `accuracy_add_s.png`: share of frames (0 to 1) with ADD-S below a threshold \
         (0 to 10 cm, grid every 1 cm);\n\
         - `rate.png`: mean reinvigoration rate (0 to 1) at each frame, grid every tenth \
         of the sequence.\n\n| tracker | colour |\n|---|---|\n",
    );
    for (i, t) in series.iter().enumerate() {
        let [r, g, b] = tracker_rgb(i);
        text.push_str(&format!("| {t} | #{r:02x}{g:02x}{b:02x} |\n"));
    }
    text
}

/// A tracker's plot colour as `#rrggbb`.
pub(crate) fn colour_name(i: usize) -> String {
    let [r, g, b] = tracker_rgb(i);
    format!("#{r:02x}{g:02x}{b:02x}")
}
