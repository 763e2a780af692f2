//! The per-frame figures of a run, as the metrics files (`run --metrics`) and the sweeps'
//! job results hold them: [`ObjectMetrics`] collects each 6D tracker's ADD, ADD-S, rate,
//! ESS, estimate and mean evidence per frame and its VOCap AUCs ([`TrackerMetrics`]);
//! [`LinkMetrics`] each articulated tracker's per-link errors and α/β/γ
//! ([`BpMetrics`]).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{Observer, ObserverError, RunInfo, StepRecord};
use crate::bp::BpReport;
use crate::dataset::Frame;
use crate::eval::vocap_auc;
use crate::filter::StepReport;

/// One frame of a 6D tracker's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMetrics {
    /// The frame index.
    pub frame: usize,
    /// ADD, metres (`null` when the frame has no ground truth for the object).
    pub add: Option<f64>,
    /// ADD-S, metres.
    pub add_s: Option<f64>,
    /// The estimate's translation error, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_error_m: Option<f64>,
    /// Its geodesic rotation error, radians.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_error_rad: Option<f64>,
    /// The reinvigoration rate.
    pub rate: f64,
    /// The effective sample size.
    pub ess: f64,
    /// The wall time of the step, milliseconds.
    pub step_ms: f64,
    /// The estimate, a row-major 4×4 matrix in metres.
    pub camera_from_object: [f32; 16],
    /// The set's mean support.
    pub mean_likelihood: f64,
    /// Its mean doubt.
    pub mean_doubt: f64,
    /// Its mean ambiguity.
    pub mean_ambiguity: f64,
}

/// A 6D tracker's metrics on one sequence: a metrics file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerMetrics {
    /// The sequence spec.
    pub sequence: String,
    /// The tracked object.
    pub object: String,
    /// The tracker.
    pub tracker: String,
    /// `rgbd` or `rgb`.
    pub mode: String,
    /// The run's seed.
    pub seed: u64,
    /// Its particle count.
    pub particles: usize,
    /// The VOCap AUC of ADD up to 10 cm over the frames with ground truth.
    pub auc_add: f64,
    /// The same of ADD-S.
    pub auc_add_s: f64,
    /// Per frame.
    pub frames: Vec<FrameMetrics>,
}

impl TrackerMetrics {
    /// Computes the AUCs from the frames: frames without ground truth are left out (the
    /// YCB-Video toolbox scores annotated frames only), not counted as misses.
    pub fn finish(&mut self) {
        let annotated = |f: fn(&FrameMetrics) -> Option<f64>| -> Vec<f64> {
            self.frames.iter().filter_map(f).collect()
        };
        self.auc_add = vocap_auc(&annotated(|m| m.add), 0.1);
        self.auc_add_s = vocap_auc(&annotated(|m| m.add_s), 0.1);
    }

    /// The mean rate over the frames.
    pub fn mean_rate(&self) -> f64 {
        mean(self.frames.iter().map(|f| f.rate))
    }

    /// The mean ESS over the frames.
    pub fn mean_ess(&self) -> f64 {
        mean(self.frames.iter().map(|f| f.ess))
    }

    /// The mean step time, milliseconds.
    pub fn mean_step_ms(&self) -> f64 {
        mean(self.frames.iter().map(|f| f.step_ms))
    }

    /// The frame with the largest ADD-S and that ADD-S, metres (the earliest of equal
    /// ones; `None` without ground truth).
    pub fn worst_frame(&self) -> Option<(usize, f64)> {
        largest(
            self.frames
                .iter()
                .filter_map(|f| f.add_s.map(|d| (f.frame, d))),
        )
    }
}

/// The entry with the largest finite value (the earliest of equal ones).
fn largest(entries: impl Iterator<Item = (usize, f64)>) -> Option<(usize, f64)> {
    entries
        .filter(|(_, v)| v.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// The VOCap AUC up to 10 cm of the distances of many frames pooled together, as the
/// YCB-Video toolbox computes an object's AUC over all its test frames (`None` entries,
/// frames without ground truth, are left out).
pub fn pooled_auc<'a>(distances_m: impl IntoIterator<Item = &'a Option<f64>>) -> f64 {
    let kept: Vec<f64> = distances_m.into_iter().filter_map(|d| *d).collect();
    vocap_auc(&kept, 0.1)
}

/// Collects [`TrackerMetrics`] for every 6D tracker of a run.
#[derive(Debug, Clone)]
pub struct ObjectMetrics {
    metrics: Vec<TrackerMetrics>,
}

impl ObjectMetrics {
    /// Empty metrics for the trackers of a run of `object`.
    pub fn new(info: &RunInfo, object: &str) -> Self {
        let metrics = info
            .spec
            .trackers
            .iter()
            .map(|t| TrackerMetrics {
                sequence: info.spec.sequence.clone(),
                object: object.to_string(),
                tracker: t.name().to_string(),
                mode: info.spec.mode.name().to_string(),
                seed: info.spec.seed,
                particles: t.particles(),
                auc_add: 0.0,
                auc_add_s: 0.0,
                frames: Vec::new(),
            })
            .collect();
        Self { metrics }
    }

    /// The metrics so far, AUCs computed.
    pub fn finish(&self) -> Vec<TrackerMetrics> {
        let mut all = self.metrics.clone();
        all.iter_mut().for_each(TrackerMetrics::finish);
        all
    }
}

impl Observer<StepReport> for ObjectMetrics {
    fn step(
        &mut self,
        tracker: usize,
        _frame: &Frame,
        record: &Arc<StepRecord<StepReport>>,
    ) -> Result<(), ObserverError> {
        let Some(m) = self.metrics.get_mut(tracker) else {
            return Ok(());
        };
        let report = &record.report;
        let mean = report.mean_evidence();
        let a = &record.accuracy;
        m.frames.truncate(report.frame);
        m.frames.push(FrameMetrics {
            frame: report.frame,
            add: a.add_m,
            add_s: a.add_s_m,
            translation_error_m: a.error.map(|e| f64::from(e.translation_m)),
            rotation_error_rad: a.error.map(|e| f64::from(e.rotation_rad)),
            rate: report.plan.rate,
            ess: report.ess,
            step_ms: record.step_ms,
            camera_from_object: report.estimate.to_row_major(),
            mean_likelihood: mean.likelihood,
            mean_doubt: mean.doubt,
            mean_ambiguity: mean.ambiguity,
        });
        Ok(())
    }
}

/// One frame of an articulated tracker's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BpFrameMetrics {
    /// The frame index.
    pub frame: usize,
    /// Per link: the error of its estimate, metres (empty without ground truth).
    pub link_errors_m: Vec<(String, f64)>,
    /// Per node: (α, β, γ).
    pub shares: Vec<(String, [f64; 3])>,
    /// The wall time of the step, milliseconds.
    pub step_ms: f64,
}

/// An articulated tracker's metrics on one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BpMetrics {
    /// The sequence spec.
    pub sequence: String,
    /// The tracker.
    pub tracker: String,
    /// The run's seed.
    pub seed: u64,
    /// Particles per node.
    pub particles: usize,
    /// The point of each link tracked and measured (a file without it is of the centres).
    #[serde(default)]
    pub point: crate::robot::LinkPoint,
    /// The mean of every per-link error of every frame, metres.
    pub mean_error_m: f64,
    /// Per frame.
    pub frames: Vec<BpFrameMetrics>,
}

impl BpMetrics {
    /// Every per-link error of every frame, metres.
    pub fn errors_m(&self) -> Vec<f64> {
        self.frames
            .iter()
            .flat_map(|f| f.link_errors_m.iter().map(|(_, e)| *e))
            .collect()
    }

    /// The mean step time, milliseconds.
    pub fn mean_step_ms(&self) -> f64 {
        mean(self.frames.iter().map(|f| f.step_ms))
    }

    /// The frame with the largest mean link error and that mean, metres (the earliest of
    /// equal ones; `None` without ground truth).
    pub fn worst_frame(&self) -> Option<(usize, f64)> {
        largest(
            self.frames
                .iter()
                .filter(|f| !f.link_errors_m.is_empty())
                .map(|f| {
                    let sum: f64 = f.link_errors_m.iter().map(|(_, e)| e).sum();
                    (f.frame, sum / f.link_errors_m.len() as f64)
                }),
        )
    }
}

/// The share of `errors_m` strictly below each threshold of `thresholds_m`.
pub fn fraction_below(errors_m: &[f64], thresholds_m: &[f64]) -> Vec<f64> {
    thresholds_m
        .iter()
        .map(|t| {
            let below = errors_m.iter().filter(|&&e| e < *t).count();
            below as f64 / errors_m.len().max(1) as f64
        })
        .collect()
}

/// Collects [`BpMetrics`] for every articulated tracker of a run.
#[derive(Debug, Clone)]
pub struct LinkMetrics {
    links: Vec<String>,
    metrics: Vec<BpMetrics>,
}

impl LinkMetrics {
    /// Empty metrics for the trackers of a run of a robot with `links`.
    pub fn new(info: &RunInfo, links: Vec<String>) -> Self {
        let metrics = info
            .spec
            .trackers
            .iter()
            .map(|t| BpMetrics {
                sequence: info.spec.sequence.clone(),
                tracker: t.name().to_string(),
                seed: info.spec.seed,
                particles: t.particles(),
                point: info.spec.point,
                mean_error_m: 0.0,
                frames: Vec::new(),
            })
            .collect();
        Self { links, metrics }
    }

    /// The metrics so far, the mean error computed.
    pub fn finish(&self) -> Vec<BpMetrics> {
        let mut all = self.metrics.clone();
        for m in &mut all {
            let e = m.errors_m();
            m.mean_error_m = e.iter().sum::<f64>() / e.len().max(1) as f64;
        }
        all
    }
}

impl Observer<BpReport> for LinkMetrics {
    fn step(
        &mut self,
        tracker: usize,
        _frame: &Frame,
        record: &Arc<StepRecord<BpReport>>,
    ) -> Result<(), ObserverError> {
        let Some(m) = self.metrics.get_mut(tracker) else {
            return Ok(());
        };
        let report = &record.report;
        m.frames.truncate(report.frame);
        m.frames.push(BpFrameMetrics {
            frame: report.frame,
            link_errors_m: record
                .accuracy
                .errors_m
                .iter()
                .flatten()
                .zip(&self.links)
                .map(|(e, l)| (l.clone(), *e))
                .collect(),
            shares: report
                .nodes
                .iter()
                .map(|n| (n.link.clone(), [n.alpha, n.beta, n.gamma]))
                .collect(),
            step_ms: record.step_ms,
        });
        Ok(())
    }
}
