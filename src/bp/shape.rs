//! A learned, per-link unary cue from depth: the shape of the surface around a link
//! hypothesis.
//!
//! A sphere of a link's size tells "there is a surface here" but not "this is a shin and
//! not the torso": every link's core sits on some part of the robot. Around the
//! hypothesis, though, the surface differs by link: a shin's continues along its axis
//! only, a torso's on every side, a foot's hardly at all. At a few metric distances
//! ([`SHAPE_SCALES_M`]) the depth is read in eight directions, and each distance gives one
//! rotation-invariant cell: how many directions see the same surface, and how many
//! opposite pairs both do (a line rather than a corner). Per link, the frequencies of the
//! cells at the true points (centres or joint locations, the point tracked) of the training
//! split's visible links, against those on the other links' pixels and at random surface
//! points, give a log likelihood ratio per
//! distance and cell (naive Bayes, Laplace-smoothed) — a small discriminative unary
//! learned per link from labelled sequences, as DNBP's are, from depth alone.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::geometry::PinholeCamera;

/// The distances from a hypothesis' centre at which the surface is read, metres.
pub const SHAPE_SCALES_M: [f32; 5] = [0.04, 0.08, 0.14, 0.22, 0.34];

/// Directions read per distance.
const DIRECTIONS: usize = 8;

/// Cells per distance: `same` in 0..=8 times opposite `pairs` in 0..=4.
pub const SHAPE_CELLS: usize = (DIRECTIONS + 1) * (DIRECTIONS / 2 + 1);

/// The depth tolerance for "the same surface" at distance `d_m`: a surface curves or
/// tilts away from its front by more the farther one reads.
fn same_tolerance_m(d_m: f32) -> f32 {
    0.04 + 0.25 * d_m
}

/// The shape cells around a sphere of `radius_m` at `centre` (camera frame) on
/// `depth_m`, one per [`SHAPE_SCALES_M`]; `None` when the centre is not in the image or
/// too near.
pub fn shape_cells(
    camera: &PinholeCamera,
    depth_m: &[f32],
    centre: Vec3,
    radius_m: f32,
) -> Option<[u8; SHAPE_SCALES_M.len()]> {
    let front = centre.z - radius_m;
    if front <= 0.05 {
        return None;
    }
    let c_px = camera.project(centre)?;
    let (w, h) = (camera.width as i64, camera.height as i64);
    if c_px.x < 0.0 || c_px.y < 0.0 || c_px.x >= w as f32 || c_px.y >= h as f32 {
        return None;
    }
    let mut cells = [0u8; SHAPE_SCALES_M.len()];
    for (cell, &d_m) in cells.iter_mut().zip(&SHAPE_SCALES_M) {
        let off_px = camera.fx * d_m / front;
        let tol = same_tolerance_m(d_m);
        let mut same = [false; DIRECTIONS];
        for (k, s) in same.iter_mut().enumerate() {
            let angle = std::f32::consts::TAU * k as f32 / DIRECTIONS as f32;
            let px = c_px + Vec2::new(angle.cos(), angle.sin()) * off_px;
            let (x, y) = (px.x.round() as i64, px.y.round() as i64);
            if x < 0 || y < 0 || x >= w || y >= h {
                continue;
            }
            let d = depth_m.get((y * w + x) as usize).copied().unwrap_or(0.0);
            *s = d.is_finite() && d > 0.0 && (d - front).abs() <= tol;
        }
        let n_same = same.iter().filter(|&&s| s).count();
        let pairs = (0..DIRECTIONS / 2)
            .filter(|&k| same[k] && same[k + DIRECTIONS / 2])
            .count();
        *cell = (n_same * (DIRECTIONS / 2 + 1) + pairs) as u8;
    }
    Some(cells)
}

/// Counts of shape cells, per distance, for one link's positives or negatives.
#[derive(Debug, Clone)]
pub struct ShapeCounts {
    counts: Vec<[u32; SHAPE_CELLS]>,
    total: u32,
}

impl Default for ShapeCounts {
    fn default() -> Self {
        Self {
            counts: vec![[0; SHAPE_CELLS]; SHAPE_SCALES_M.len()],
            total: 0,
        }
    }
}

impl ShapeCounts {
    /// Counts one sample's cells.
    pub fn add(&mut self, cells: &[u8; SHAPE_SCALES_M.len()]) {
        for (row, &c) in self.counts.iter_mut().zip(cells) {
            if let Some(v) = row.get_mut(usize::from(c)) {
                *v += 1;
            }
        }
        self.total += 1;
    }

    /// Samples counted.
    pub fn total(&self) -> u32 {
        self.total
    }

    fn log_frequency(&self, scale: usize, cell: usize) -> f64 {
        let n = f64::from(self.counts[scale][cell]) + 1.0;
        (n / (f64::from(self.total) + SHAPE_CELLS as f64)).ln()
    }
}

/// One link's learned shape cue: per distance and cell, the log likelihood ratio of the
/// link against everything else.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkShape {
    /// `SHAPE_SCALES_M.len() × SHAPE_CELLS` log ratios, distance-major.
    pub log_ratio: Vec<f32>,
    /// Positive samples it was learned from.
    pub positives: u32,
}

impl LinkShape {
    /// The cue from the positive and negative counts.
    pub fn from_counts(positive: &ShapeCounts, negative: &ShapeCounts) -> Self {
        let mut log_ratio = Vec::with_capacity(SHAPE_SCALES_M.len() * SHAPE_CELLS);
        for m in 0..SHAPE_SCALES_M.len() {
            for c in 0..SHAPE_CELLS {
                log_ratio
                    .push((positive.log_frequency(m, c) - negative.log_frequency(m, c)) as f32);
            }
        }
        Self {
            log_ratio,
            positives: positive.total,
        }
    }

    /// The log likelihood ratio of `cells` (naive Bayes over the distances).
    pub fn log_ratio_of(&self, cells: &[u8; SHAPE_SCALES_M.len()]) -> f64 {
        cells
            .iter()
            .enumerate()
            .map(|(m, &c)| {
                f64::from(
                    self.log_ratio
                        .get(m * SHAPE_CELLS + usize::from(c))
                        .copied()
                        .unwrap_or(0.0),
                )
            })
            .sum()
    }

    /// The probability that `cells` were read around this link rather than elsewhere, with
    /// even odds before, the summed ratio divided by `temperature` (the distances are not
    /// independent, so their plain sum is overconfident).
    pub fn probability(&self, cells: &[u8; SHAPE_SCALES_M.len()], temperature: f64) -> f64 {
        let z = self.log_ratio_of(cells) / temperature.max(1e-6);
        1.0 / (1.0 + (-z).exp())
    }

    /// Whether the table has the expected size.
    pub fn is_well_formed(&self) -> bool {
        self.log_ratio.len() == SHAPE_SCALES_M.len() * SHAPE_CELLS
            && self.log_ratio.iter().all(|v| v.is_finite())
    }
}
