//! Running trackers over a sequence, once for every front end.
//!
//! A [`RunSpec`] (serde: TOML, JSON, the command line's flags) names a sequence, the object,
//! the mode, the detector, the evidence, the trackers with their configs, the seed and the
//! frames. [`RunSpec::open`] resolves all of it once — the sequence and the object's
//! model, the colours learnt for RGB mode, the evidence model, one template codebook per
//! distinct grid, the detector, the learned potentials of articulated trackers — into a
//! [`Run`]: the trackers (each a [`Tracker`]) and the one frame loop, [`Run::run_to`].
//! The loop reads each frame once, applies the detector, hides depth in RGB mode, steps
//! every tracker that is behind, scores its estimate against the ground truth and hands
//! each [`StepRecord`] to the [`Observer`]s: the metrics collectors ([`ObjectMetrics`],
//! [`LinkMetrics`]), the reports collector, the progress bar, the Rerun recorder, the
//! debugger's history. `beliefscope run`, `eval` (through [`crate::sweep`]), `bench`,
//! `snapshot` and both debuggers all run through it, so they show the same run.
//!
//! A run is a function of (sequence, spec, seed): the same spec gives the same reports,
//! bit for bit, in any front end and at any thread count.
//!
//! From one's own code:
//!
//! ```
//! use beliefscope::run::{ObjectMetrics, RunSpec, TrackerOptions, TrackerSpec};
//!
//! let spec = RunSpec {
//!     sequence: "analytic:flip".into(),
//!     frames: Some(10),
//!     trackers: TrackerSpec::from_names("chpf,srl", &TrackerOptions::particles(50))?,
//!     ..RunSpec::default()
//! };
//! let mut run = spec.open_object()?;
//! let mut metrics = ObjectMetrics::new(run.info(), &run.subject().object);
//! run.run_all(&mut [&mut metrics])?;
//! for m in metrics.finish() {
//!     assert_eq!(m.frames.len(), 10);
//!     println!("{}: mean rate {:.3}", m.tracker, m.mean_rate());
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod metrics;
mod observe;
mod spec;
mod tracker;

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

pub use metrics::{
    BpFrameMetrics, BpMetrics, FrameMetrics, LinkMetrics, ObjectMetrics, TrackerMetrics,
    fraction_below, pooled_auc,
};
pub use observe::{FrameProgress, Observer, ObserverError, Reports};
pub use spec::{
    AnyRun, CODEBOOK_SUFFIX, DetectorSource, EvidenceChoice, ObjectSubject, RunSpec, SpecError,
    TrackerOptions, TrackerSpec, UnaryChoice, articulated_sequence, default_trackers,
};
pub use tracker::{Checkpoint, TrackError, Tracker};

use crate::bp::BpReport;
use crate::dataset::{DatasetError, Frame, Sequence};
use crate::eval::PoseError;
use crate::filter::{RuleConfig, StepReport};
use crate::robot::Robot;

/// A failure of a run, naming the tracker, frame or file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The spec could not be resolved (unknown tracker or sequence, bad config, missing
    /// model).
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A frame could not be read; every tracker stops there.
    #[error("{sequence}: frame {index}: {source}")]
    Frame {
        /// The sequence.
        sequence: String,
        /// The frame.
        index: usize,
        /// The reader's error (it names the file).
        source: DatasetError,
    },
    /// A tracker's step failed; it stops there, the others go on.
    #[error("tracker `{tracker}` at frame {frame}: {source}")]
    Tracker {
        /// The tracker.
        tracker: String,
        /// The frame.
        frame: usize,
        /// Its error.
        source: TrackError,
    },
    /// An observer failed (a recording could not be written).
    #[error("{0}")]
    Observer(ObserverError),
    /// There is no tracker with that index.
    #[error("there is no tracker {0}")]
    NoTracker(usize),
    /// A rewind to a frame whose state was not kept ([`Run::keep_checkpoints`]).
    #[error("tracker `{tracker}`: no checkpoint of frame {frame} was kept")]
    NoCheckpoint {
        /// The tracker.
        tracker: String,
        /// The frame.
        frame: usize,
    },
}

/// What one report is scored against and with what: the tracked object (its model points)
/// for 6D pose reports, the robot (its links' tracked points) for articulated ones.
pub trait RunReport: Clone + Send + Sync + 'static {
    /// What the ground truth is compared through.
    type Subject: Send + Sync;
    /// The report's error against the ground truth of its frame.
    type Accuracy: Clone + std::fmt::Debug + PartialEq + Send + Sync;
    /// The frame the report is of.
    fn frame(&self) -> usize;
    /// The tracker that made it.
    fn tracker(&self) -> &str;
    /// Its error against `frame`'s ground truth.
    fn accuracy(&self, subject: &Self::Subject, frame: &Frame) -> Self::Accuracy;
}

/// The error of a 6D pose estimate at one frame (all `None` without ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct PoseAccuracy {
    /// ADD, metres.
    pub add_m: Option<f64>,
    /// ADD-S, metres.
    pub add_s_m: Option<f64>,
    /// Translation and geodesic rotation error.
    pub error: Option<PoseError>,
}

impl RunReport for StepReport {
    type Subject = ObjectSubject;
    type Accuracy = PoseAccuracy;

    fn frame(&self) -> usize {
        self.frame
    }

    fn tracker(&self) -> &str {
        &self.tracker
    }

    fn accuracy(&self, subject: &ObjectSubject, frame: &Frame) -> PoseAccuracy {
        let Some(truth) = frame.ground_truth(&subject.object) else {
            return PoseAccuracy::default();
        };
        PoseAccuracy {
            add_m: Some(subject.model_points.add(&self.estimate, truth)),
            add_s_m: Some(subject.model_points.add_s(&self.estimate, truth)),
            error: Some(PoseError::between(&self.estimate, truth)),
        }
    }
}

/// The error of an articulated estimate at one frame.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LinkAccuracy {
    /// Per link (the robot's order), the distance of the estimate from the link's true
    /// point (the report's [`BpReport::point`]), metres; `None` without ground truth for
    /// every link.
    pub errors_m: Option<Vec<f64>>,
}

impl RunReport for BpReport {
    type Subject = Robot;
    type Accuracy = LinkAccuracy;

    fn frame(&self) -> usize {
        self.frame
    }

    fn tracker(&self) -> &str {
        &self.tracker
    }

    fn accuracy(&self, robot: &Robot, frame: &Frame) -> LinkAccuracy {
        let poses: Option<Vec<crate::Pose>> = robot
            .links
            .iter()
            .map(|l| frame.ground_truth(&l.name).copied())
            .collect();
        let errors_m = poses.map(|poses| {
            let truth = robot.link_points(&poses, self.point);
            self.nodes
                .iter()
                .zip(&truth)
                .map(|(node, t)| f64::from((glam::Vec3::from(node.estimate) - *t).length()))
                .collect()
        });
        LinkAccuracy { errors_m }
    }
}

/// One tracker's outcome at one frame, as every observer sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord<R: RunReport> {
    /// The tracker's report.
    pub report: R,
    /// Its error against the frame's ground truth.
    pub accuracy: R::Accuracy,
    /// The wall time of the step, milliseconds (not a function of the seed).
    pub step_ms: f64,
}

/// Where a call of [`Run::run_to`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunStatus {
    /// Every tracker reached the frame asked for (or failed before it).
    Reached,
    /// The stop condition ([`Run::set_stop`]) held before this frame.
    Stopped {
        /// The first frame not run.
        at: usize,
    },
}

/// What a run is: its spec, its sequence's name and length, its trackers.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The spec it was opened from.
    pub spec: RunSpec,
    /// The sequence's own name.
    pub sequence_name: String,
    /// The frames the run covers (the spec's `frames` within the sequence's length).
    pub frames: usize,
    /// The trackers' names, in order.
    pub trackers: Vec<String>,
}

struct Slot<R: RunReport> {
    tracker: Box<dyn Tracker<Report = R>>,
    /// Frames `0..done` are stepped.
    done: usize,
    /// `checkpoints[k]`: the state after frame `k`, when kept, with the record of that
    /// step (shared with the observers that keep it), which the checkpoint may need.
    checkpoints: Vec<(Checkpoint, Arc<StepRecord<R>>)>,
    failed: bool,
}

/// What is done to each frame before the trackers see it.
pub(crate) struct Prepare {
    /// The simulated detector replacing the dataset's boxes and pose estimates.
    pub(crate) detector: Option<DetectorSetup>,
    /// RGB mode: the trackers see no depth.
    pub(crate) hide_depth: bool,
}

/// The simulated detector with the object it detects.
pub(crate) struct DetectorSetup {
    pub(crate) detector: crate::dataset::detector::SimulatedDetector,
    pub(crate) object: String,
    pub(crate) mesh: crate::mesh::TriangleMesh,
    pub(crate) label: Option<u16>,
    pub(crate) flip_axis: glam::Vec3,
}

impl Prepare {
    fn apply(&self, frame: &mut Frame) {
        if let Some(d) = &self.detector {
            let object = crate::dataset::detector::DetectorObject {
                name: &d.object,
                mesh: &d.mesh,
                label: d.label,
                flip_axis: Some(d.flip_axis),
            };
            let (detections, estimates) = d.detector.detect(frame, &[object]);
            frame.detections = detections;
            frame.pose_estimates = estimates;
        }
    }
}

/// Frames kept in memory (older ones are read again).
const FRAME_CACHE: usize = 12;

/// A stop condition checked before each frame.
type StopFn = Box<dyn Fn() -> bool + Send + Sync>;

/// Trackers over one sequence, and the one loop that steps them: see the module docs.
pub struct Run<R: RunReport> {
    info: RunInfo,
    sequence: Box<dyn Sequence>,
    prepare: Prepare,
    subject: R::Subject,
    slots: Vec<Slot<R>>,
    cache: VecDeque<Arc<Frame>>,
    keep_checkpoints: bool,
    stop: Option<StopFn>,
    /// A tracker's failure (its index, the error) in a call of [`Run::run_to`] that the
    /// stop condition then cut short: the next call that runs to its end returns it,
    /// unless that tracker is rewound first ([`Run::rewind`]).
    deferred_failure: Option<(usize, RunError)>,
    notes: Vec<String>,
}

impl<R: RunReport> std::fmt::Debug for Run<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run").field("info", &self.info).finish()
    }
}

impl<R: RunReport> Run<R> {
    pub(crate) fn new(
        spec: RunSpec,
        sequence: Box<dyn Sequence>,
        prepare: Prepare,
        subject: R::Subject,
        trackers: Vec<Box<dyn Tracker<Report = R>>>,
        notes: Vec<String>,
    ) -> Self {
        let frames = spec.frames.unwrap_or(sequence.len()).min(sequence.len());
        let info = RunInfo {
            sequence_name: sequence.name().to_string(),
            frames,
            trackers: trackers.iter().map(|t| t.name().to_string()).collect(),
            spec,
        };
        Self {
            info,
            sequence,
            prepare,
            subject,
            slots: trackers
                .into_iter()
                .map(|tracker| Slot {
                    tracker,
                    done: 0,
                    checkpoints: Vec::new(),
                    failed: false,
                })
                .collect(),
            cache: VecDeque::new(),
            keep_checkpoints: false,
            stop: None,
            deferred_failure: None,
            notes,
        }
    }

    /// The run's spec, sequence, length and trackers.
    pub fn info(&self) -> &RunInfo {
        &self.info
    }

    /// The number of frames the run covers.
    pub fn len(&self) -> usize {
        self.info.frames
    }

    /// True when it covers none.
    pub fn is_empty(&self) -> bool {
        self.info.frames == 0
    }

    /// What the ground truth is compared through (the object, or the robot).
    pub fn subject(&self) -> &R::Subject {
        &self.subject
    }

    /// What resolving the spec did or found that a user should know once: potentials
    /// learnt and cached (articulated runs), or what the sequence lacks, e.g. a BOP scene
    /// without detection boxes (object runs, where each note is a warning).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Keeps every tracker's state after every frame, so that [`Run::rewind`] can go back
    /// to any frame (the debugger does; a batch run need not).
    pub fn keep_checkpoints(mut self, keep: bool) -> Self {
        self.keep_checkpoints = keep;
        self
    }

    /// A condition checked before each frame: when it holds, [`Run::run_to`] returns
    /// [`RunStatus::Stopped`] (Ctrl-C; the debugger's pending edits).
    pub fn set_stop(&mut self, stop: impl Fn() -> bool + Send + Sync + 'static) {
        self.stop = Some(Box::new(stop));
    }

    /// Frames tracker `t` has stepped (`0..done`).
    pub fn done(&self, t: usize) -> usize {
        self.slots.get(t).map_or(0, |s| s.done)
    }

    /// Tracker `t`'s particle-filter config, when it is a particle filter.
    pub fn config(&self, t: usize) -> Option<&crate::TrackerConfig> {
        self.slots.get(t)?.tracker.config()
    }

    /// Frame `index` as the trackers' frame loop prepares it (the detector applied; depth
    /// kept, for display), from a small cache.
    pub fn frame(&mut self, index: usize) -> Result<Arc<Frame>, RunError> {
        if let Some(f) = self.cache.iter().find(|f| f.index == index) {
            return Ok(f.clone());
        }
        let mut frame = self
            .sequence
            .frame(index)
            .map_err(|source| RunError::Frame {
                sequence: self.info.spec.sequence.clone(),
                index,
                source,
            })?;
        self.prepare.apply(&mut frame);
        let frame = Arc::new(frame);
        if self.cache.len() >= FRAME_CACHE {
            self.cache.pop_front();
        }
        self.cache.push_back(frame.clone());
        Ok(frame)
    }

    /// Steps every tracker that is behind up to and including frame `last` (clamped to the
    /// run), handing each record to `observers` (after each frame is read, `frame`; after
    /// each step, `step`). A tracker whose step fails stops there and the others go on:
    /// the first such failure is returned once the others are done (when the stop
    /// condition cuts the call short, by the next call that runs to its end). A frame that cannot
    /// be read stops every tracker at once.
    pub fn run_to(
        &mut self,
        last: usize,
        observers: &mut [&mut dyn Observer<R>],
    ) -> Result<RunStatus, RunError> {
        if self.is_empty() {
            return Ok(RunStatus::Reached);
        }
        let last = last.min(self.len() - 1);
        let start = self
            .slots
            .iter()
            .filter(|s| !s.failed)
            .map(|s| s.done)
            .min()
            .unwrap_or(last + 1);
        let mut first_failure = None;
        for index in start..=last {
            if self.stop.as_ref().is_some_and(|stop| stop()) {
                // A failure of this call is returned by the call that goes on from here.
                if self.deferred_failure.is_none() {
                    self.deferred_failure = first_failure;
                }
                return Ok(RunStatus::Stopped { at: index });
            }
            if self.slots.iter().all(|s| s.failed || s.done > index) {
                continue;
            }
            let frame = self.frame(index)?;
            for o in observers.iter_mut() {
                o.frame(&frame).map_err(RunError::Observer)?;
            }
            let hidden;
            let seen: &Frame = if self.prepare.hide_depth {
                hidden = frame.without_depth();
                &hidden
            } else {
                &frame
            };
            for (t, slot) in self.slots.iter_mut().enumerate() {
                if slot.failed || slot.done != index {
                    continue;
                }
                let started = Instant::now();
                match slot.tracker.step(seen) {
                    Ok(report) => {
                        let step_ms = started.elapsed().as_secs_f64() * 1e3;
                        let record = Arc::new(StepRecord {
                            accuracy: report.accuracy(&self.subject, &frame),
                            report,
                            step_ms,
                        });
                        slot.done += 1;
                        if self.keep_checkpoints {
                            let checkpoint = slot.tracker.checkpoint(&record.report);
                            slot.checkpoints.push((checkpoint, record.clone()));
                        }
                        for o in observers.iter_mut() {
                            o.step(t, &frame, &record).map_err(RunError::Observer)?;
                        }
                    }
                    Err(source) => {
                        slot.failed = true;
                        let error = RunError::Tracker {
                            tracker: slot.tracker.name().to_string(),
                            frame: index,
                            source,
                        };
                        for o in observers.iter_mut() {
                            o.failed(t, index, &error.to_string());
                        }
                        first_failure.get_or_insert((t, error));
                    }
                }
            }
        }
        self.deferred_failure
            .take()
            .or(first_failure)
            .map_or(Ok(RunStatus::Reached), |(_, e)| Err(e))
    }

    /// Hands steps recorded earlier (per tracker, by frame) to `observers` as the loop did:
    /// per frame up to the longest history, the frame, then each tracker's record of it
    /// (the debugger's "Save .rrd" of what it has run).
    pub fn replay(
        &mut self,
        history: &[Vec<Arc<StepRecord<R>>>],
        observers: &mut [&mut dyn Observer<R>],
    ) -> Result<(), RunError> {
        let frames = history.iter().map(Vec::len).max().unwrap_or(0);
        for index in 0..frames {
            let frame = self.frame(index)?;
            for o in observers.iter_mut() {
                o.frame(&frame).map_err(RunError::Observer)?;
                for (t, records) in history.iter().enumerate() {
                    if let Some(record) = records.get(index) {
                        o.step(t, &frame, record).map_err(RunError::Observer)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Runs every frame: [`Run::run_to`] the last.
    pub fn run_all(
        &mut self,
        observers: &mut [&mut dyn Observer<R>],
    ) -> Result<RunStatus, RunError> {
        self.run_to(self.len().saturating_sub(1), observers)
    }

    /// Puts tracker `t` back to its state after frame `from − 1` (its first frame when
    /// `from` is 0), so that the next [`Run::run_to`] steps it again from `from`. Needs the
    /// checkpoints ([`Run::keep_checkpoints`]) for `from > 0`.
    pub fn rewind(&mut self, t: usize, from: usize) -> Result<(), RunError> {
        let keep = self.keep_checkpoints;
        let slot = self.slots.get_mut(t).ok_or(RunError::NoTracker(t))?;
        let from = from.min(slot.done);
        slot.failed = false;
        // A failure held for a later call is the rewound tracker's past, not its future.
        if self
            .deferred_failure
            .as_ref()
            .is_some_and(|(failed, _)| *failed == t)
        {
            self.deferred_failure = None;
        }
        if from == 0 {
            slot.tracker.reset();
        } else {
            let (checkpoint, record) =
                slot.checkpoints
                    .get(from - 1)
                    .filter(|_| keep)
                    .ok_or_else(|| RunError::NoCheckpoint {
                        tracker: slot.tracker.name().to_string(),
                        frame: from - 1,
                    })?;
            slot.tracker
                .restore(checkpoint, &record.report)
                .map_err(|source| RunError::Tracker {
                    tracker: slot.tracker.name().to_string(),
                    frame: from,
                    source,
                })?;
        }
        slot.checkpoints.truncate(from);
        slot.done = from;
        Ok(())
    }

    /// Replaces tracker `t`'s reinvigoration rule from its next step on (particle filters).
    pub fn set_rule(&mut self, t: usize, rule: RuleConfig) -> Result<(), RunError> {
        let slot = self.slots.get_mut(t).ok_or(RunError::NoTracker(t))?;
        slot.tracker
            .set_rule(rule)
            .map_err(|source| RunError::Tracker {
                tracker: slot.tracker.name().to_string(),
                frame: slot.done,
                source,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_steps_each_tracker_once_per_frame_and_rewinds_exactly() {
        let spec = RunSpec {
            sequence: "analytic:flip".into(),
            frames: Some(8),
            trackers: TrackerSpec::from_names("chpf,fixed", &TrackerOptions::particles(30))
                .expect("known rules"),
            ..RunSpec::default()
        };
        let mut run = spec.open_object().expect("opens").keep_checkpoints(true);
        let mut reports = Reports::new(2);
        run.run_to(7, &mut [&mut reports]).expect("runs");
        let all = reports.into_reports();
        assert_eq!(all.len(), 2);
        assert!(all.iter().all(|r| r.len() == 8));
        assert!(all[0].iter().enumerate().all(|(k, r)| r.frame == k));
        // Rewind one tracker to frame 3 and step again: the same reports, bit for bit;
        // the other tracker is not stepped again.
        run.rewind(1, 3).expect("rewinds");
        let mut again = Reports::new(2);
        run.run_to(7, &mut [&mut again]).expect("runs");
        let again = again.into_reports();
        assert!(again[0].is_empty());
        let strip = |r: &[StepReport]| -> Vec<StepReport> {
            r.iter().map(StepReport::without_timings).collect()
        };
        assert_eq!(strip(&again[1]), strip(&all[1][3..]));
    }

    /// A tracker that fails its first step, then steps as `inner` does.
    struct FailsOnce {
        inner: Box<dyn Tracker<Report = StepReport>>,
        failed: bool,
    }

    impl Tracker for FailsOnce {
        type Report = StepReport;
        fn name(&self) -> &str {
            self.inner.name()
        }
        fn step(&mut self, frame: &Frame) -> Result<StepReport, TrackError> {
            if !self.failed {
                self.failed = true;
                return Err(TrackError::Unsupported {
                    tracker: self.name().to_string(),
                    what: "first step",
                });
            }
            self.inner.step(frame)
        }
        fn reset(&mut self) {
            self.inner.reset();
        }
        fn checkpoint(&self, report: &StepReport) -> Checkpoint {
            self.inner.checkpoint(report)
        }
        fn restore(&mut self, c: &Checkpoint, report: &StepReport) -> Result<(), TrackError> {
            self.inner.restore(c, report)
        }
    }

    /// `chpf` and a `fixed` tracker that fails at frame 0, stopped before frame 2.
    fn stopped_with_a_failure() -> Run<StepReport> {
        let spec = RunSpec {
            sequence: "analytic:flip".into(),
            frames: Some(6),
            trackers: TrackerSpec::from_names("chpf,fixed", &TrackerOptions::particles(20))
                .expect("known rules"),
            ..RunSpec::default()
        };
        let mut run = spec.open_object().expect("opens").keep_checkpoints(true);
        let slot = run.slots.remove(1);
        run.slots.push(Slot {
            tracker: Box::new(FailsOnce {
                inner: slot.tracker,
                failed: false,
            }),
            done: 0,
            checkpoints: Vec::new(),
            failed: false,
        });
        // Stops before the third frame it is asked for, once.
        let calls = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        run.set_stop(move || calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 2);
        let status = run.run_to(5, &mut []).expect("the failure is held");
        assert_eq!(status, RunStatus::Stopped { at: 2 });
        run
    }

    #[test]
    fn a_failure_in_a_run_cut_short_is_returned_by_the_call_that_goes_on() {
        let mut run = stopped_with_a_failure();
        let err = run.run_to(5, &mut []).expect_err("the held failure");
        assert!(
            matches!(&err, RunError::Tracker { tracker, frame: 0, .. } if tracker == "fixed"),
            "{err}"
        );
        assert_eq!((run.done(0), run.done(1)), (6, 0));
        // Returned once.
        assert!(run.run_to(5, &mut []).is_ok());
    }

    #[test]
    fn a_held_failure_of_a_rewound_tracker_is_dropped() {
        let mut run = stopped_with_a_failure();
        run.rewind(1, 0).expect("rewinds");
        // The tracker steps from frame 0 again, this time without failing.
        assert_eq!(
            run.run_to(5, &mut []).expect("no failure"),
            RunStatus::Reached
        );
        assert_eq!((run.done(0), run.done(1)), (6, 6));
    }
}
