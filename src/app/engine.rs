//! The app's tracking engine: the trackers of a session stepped over a sequence, every
//! frame's report and filter checkpoint kept, so that scrubbing back is a lookup and a
//! rule edited at frame `k` re-runs that tracker from `k` on (earlier frames untouched).
//!
//! [`Engine`] is plain, synchronous and deterministic; [`EngineWorker`] runs one on its own
//! thread behind a command channel, so the UI never waits on a tracker step.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::config::TrackerConfig;
use crate::dataset::Frame;
use crate::eval::ModelPoints;
use crate::evidence::{DepthEvidence, EvidenceModel};
use crate::filter::{FilterCheckpoint, ParticleFilter, RuleConfig};
use crate::mesh::TriangleMesh;
use crate::record::{RecordTarget, Recorder};
use crate::session::{Mode, OpenedSequence, SessionError, evidence_model, learn_colours};
use crate::{Pose, StepReport};

/// A failure of the engine, with the tracker and frame it happened at.
#[derive(Debug, Clone, thiserror::Error)]
pub enum EngineError {
    /// Opening the sequence failed.
    #[error("{0}")]
    Open(String),
    /// Reading a frame failed.
    #[error("frame {frame}: {message}")]
    Frame {
        /// The frame index.
        frame: usize,
        /// What went wrong.
        message: String,
    },
    /// A tracker's step failed; the frames before it are kept.
    #[error("tracker `{tracker}`: {message}")]
    Tracker {
        /// The tracker's name.
        tracker: String,
        /// What went wrong.
        message: String,
    },
    /// A config was rejected.
    #[error("{0}")]
    Config(String),
}

/// One tracker's outcome at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// The filter's report.
    pub report: StepReport,
    /// ADD against the ground truth, metres (`None` without ground truth).
    pub add_m: Option<f64>,
    /// ADD-S against the ground truth, metres.
    pub add_s_m: Option<f64>,
    /// The rule in force at this frame (it changes where the user edited it).
    pub rule: RuleConfig,
}

/// One tracker of a session with its history.
struct TrackerRun {
    filter: ParticleFilter,
    steps: Vec<Arc<StepRecord>>,
    /// `checkpoints[k]`: the filter's state after frame `k`.
    checkpoints: Vec<FilterCheckpoint>,
    /// The first frame that failed, when one did (the run stops there).
    failed_at: Option<usize>,
}

/// What the engine is built from.
#[derive(Debug, Clone)]
pub struct EngineSpec {
    /// Each tracker's name and config.
    pub trackers: Vec<(String, TrackerConfig)>,
    /// The run's seed.
    pub seed: u64,
    /// RGB-D or RGB evidence.
    pub mode: Mode,
}

/// Frames kept in memory (the sequence is read again for older ones).
const FRAME_CACHE: usize = 12;

/// The trackers of a session over one sequence.
pub struct Engine {
    opened: OpenedSequence,
    model_points: ModelPoints,
    depth_evidence: Option<Arc<DepthEvidence>>,
    trackers: Vec<TrackerRun>,
    mode: Mode,
    frames: VecDeque<Arc<Frame>>,
    /// Set while the user waits on an edit: a long run stops at the next frame.
    interrupt: Option<Arc<AtomicUsize>>,
}

impl Engine {
    /// An engine for `spec` on an opened sequence.
    pub fn new(opened: OpenedSequence, spec: &EngineSpec) -> Result<Self, EngineError> {
        let colours = match (spec.mode, &opened.colours) {
            (Mode::Rgbd, _) => None,
            (Mode::Rgb, Some(c)) => Some(c.clone()),
            (Mode::Rgb, None) => {
                let first = opened.sequence.frame(0).map_err(|e| EngineError::Frame {
                    frame: 0,
                    message: e.to_string(),
                })?;
                Some(
                    learn_colours(&first, &opened.object)
                        .map_err(|e: SessionError| EngineError::Open(e.to_string()))?,
                )
            }
        };
        let (evidence, depth_evidence): (Arc<dyn EvidenceModel>, _) =
            evidence_model(&opened.mesh, colours.as_ref());
        let mut trackers = Vec::new();
        for (name, config) in &spec.trackers {
            let mut config = config.clone();
            if spec.mode == Mode::Rgb {
                config.candidate.depth_source = crate::filter::DepthSource::Uniform;
            }
            let filter = ParticleFilter::new(
                name.clone(),
                config,
                &opened.object,
                evidence.clone(),
                spec.seed,
            )
            .map_err(|e| EngineError::Config(format!("tracker `{name}`: {e}")))?;
            trackers.push(TrackerRun {
                filter,
                steps: Vec::new(),
                checkpoints: Vec::new(),
                failed_at: None,
            });
        }
        Ok(Self {
            model_points: ModelPoints::new(opened.model_points.clone()),
            opened,
            depth_evidence,
            trackers,
            mode: spec.mode,
            frames: VecDeque::new(),
            interrupt: None,
        })
    }

    /// The number of frames of the sequence.
    pub fn len(&self) -> usize {
        self.opened.sequence.len()
    }

    /// True for an empty sequence.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The tracked object.
    pub fn object(&self) -> &str {
        &self.opened.object
    }

    /// The tracked object's mesh.
    pub fn mesh(&self) -> &TriangleMesh {
        &self.opened.mesh
    }

    /// The depth evidence model (RGB-D mode), for explanations.
    pub fn depth_evidence(&self) -> Option<Arc<DepthEvidence>> {
        self.depth_evidence.clone()
    }

    /// The trackers' names.
    pub fn tracker_names(&self) -> Vec<String> {
        self.trackers
            .iter()
            .map(|t| t.filter.name().to_string())
            .collect()
    }

    /// Tracker `t`'s current config.
    pub fn config(&self, t: usize) -> Option<&TrackerConfig> {
        self.trackers.get(t).map(|r| r.filter.config())
    }

    /// Tracker `t`'s records so far, one per frame from 0.
    pub fn steps(&self, t: usize) -> &[Arc<StepRecord>] {
        self.trackers.get(t).map_or(&[], |r| &r.steps)
    }

    /// Frame `index` as the user sees it (with depth, ground truth and detections).
    pub fn frame(&mut self, index: usize) -> Result<Arc<Frame>, EngineError> {
        if let Some(f) = self.frames.iter().find(|f| f.index == index) {
            return Ok(f.clone());
        }
        let frame = self
            .opened
            .sequence
            .frame(index)
            .map_err(|e| EngineError::Frame {
                frame: index,
                message: e.to_string(),
            })?;
        let frame = Arc::new(frame);
        if self.frames.len() >= FRAME_CACHE {
            self.frames.pop_front();
        }
        self.frames.push_back(frame.clone());
        Ok(frame)
    }

    /// Runs every tracker up to and including frame `last` (clamped to the sequence),
    /// calling `on_step(tracker, record)` after each step. Stops a tracker at its first
    /// failing frame and returns that error (the others go on).
    pub fn run_to(
        &mut self,
        last: usize,
        mut on_step: impl FnMut(usize, &Arc<StepRecord>),
    ) -> Result<(), EngineError> {
        let last = last.min(self.len().saturating_sub(1));
        let mut first_error = None;
        let start = self
            .trackers
            .iter()
            .map(|t| t.steps.len())
            .min()
            .unwrap_or(0);
        for index in start..=last {
            if self
                .interrupt
                .as_ref()
                .is_some_and(|f| f.load(Ordering::SeqCst) > 0)
            {
                // An edit is waiting: it runs next, and re-runs up to where this run was
                // going (see `EngineWorker`).
                break;
            }
            if self.trackers.iter().all(|t| t.steps.len() > index) {
                continue;
            }
            let shown = self.frame(index)?;
            let mut tracked = (*shown).clone();
            if self.mode == Mode::Rgb {
                tracked.depth = None;
            }
            let truth = shown.ground_truth(&self.opened.object).copied();
            for (t, run) in self.trackers.iter_mut().enumerate() {
                if run.steps.len() != index || run.failed_at.is_some() {
                    continue;
                }
                match run.filter.step(&tracked) {
                    Ok(report) => {
                        let record = Arc::new(StepRecord {
                            add_m: truth.map(|g| self.model_points.add(&report.estimate, &g)),
                            add_s_m: truth.map(|g| self.model_points.add_s(&report.estimate, &g)),
                            rule: run.filter.config().rule.clone(),
                            report,
                        });
                        run.checkpoints.push(run.filter.checkpoint());
                        on_step(t, &record);
                        run.steps.push(record);
                    }
                    Err(e) => {
                        run.failed_at = Some(index);
                        first_error.get_or_insert(EngineError::Tracker {
                            tracker: run.filter.name().to_string(),
                            message: e.to_string(),
                        });
                    }
                }
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Replaces tracker `t`'s rule from frame `from` on: its records from `from` are
    /// dropped and its filter is put back to its state after frame `from − 1`, so the next
    /// [`Engine::run_to`] re-runs it from `from` with the new rule. Frames before `from`
    /// are unchanged.
    pub fn set_rule(&mut self, t: usize, from: usize, rule: RuleConfig) -> Result<(), EngineError> {
        let run = self
            .trackers
            .get_mut(t)
            .ok_or_else(|| EngineError::Config(format!("there is no tracker {t}")))?;
        let from = from.min(run.steps.len());
        run.steps.truncate(from);
        run.checkpoints.truncate(from);
        run.failed_at = None;
        match run.checkpoints.last() {
            Some(c) => run.filter.restore(c),
            None => run.filter.reset(),
        }
        run.filter
            .set_rule(rule)
            .map_err(|e| EngineError::Config(format!("tracker `{}`: {e}", run.filter.name())))
    }

    /// Writes every frame run so far (by any tracker) with each tracker's steps to a Rerun
    /// recording, flushed; returns where it went.
    pub fn record(&mut self, target: &RecordTarget) -> Result<String, EngineError> {
        let fail = |e: crate::record::RecordError| EngineError::Config(format!("recording: {e}"));
        if let RecordTarget::Save(path) = target
            && let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        {
            std::fs::create_dir_all(dir).map_err(|e| {
                EngineError::Config(format!("recording: creating {}: {e}", dir.display()))
            })?;
        }
        let name = format!("{}-{}", self.opened.sequence.name(), self.opened.object);
        let recorder = Recorder::open(target, &name).map_err(fail)?;
        let frames = self
            .trackers
            .iter()
            .map(|t| t.steps.len())
            .max()
            .unwrap_or(0);
        let names = self.tracker_names();
        let result = (|| {
            for index in 0..frames {
                let frame = self.frame(index)?;
                if index == 0 {
                    let pairs: Vec<(&str, &str)> = names
                        .iter()
                        .map(|n| (n.as_str(), self.opened.object.as_str()))
                        .collect();
                    recorder
                        .log_scene(
                            &frame.camera,
                            &[(self.opened.object.as_str(), &self.opened.mesh)],
                            &pairs,
                        )
                        .map_err(fail)?;
                }
                recorder.log_frame(&frame).map_err(fail)?;
                for (t, run) in self.trackers.iter().enumerate() {
                    let Some(record) = run.steps.get(index) else {
                        continue;
                    };
                    recorder
                        .log_step(&record.report, &frame.camera, t)
                        .map_err(fail)?;
                    if let (Some(add), Some(add_s)) = (record.add_m, record.add_s_m) {
                        recorder
                            .log_error(&record.report.tracker, add, add_s)
                            .map_err(fail)?;
                    }
                }
            }
            Ok(())
        })();
        // Flushed even when a frame failed: what was written stays readable.
        let flushed = recorder.flush().map_err(fail);
        result?;
        flushed?;
        Ok(recorder.target().to_string())
    }

    /// The pose of particle `particle` of tracker `t` at frame `frame`.
    pub fn particle_pose(&self, t: usize, frame: usize, particle: usize) -> Option<Pose> {
        let record = self.steps(t).get(frame)?;
        record
            .report
            .particles
            .get(particle)
            .map(|p| p.camera_from_object)
    }
}

/// What the UI asks the worker for.
#[derive(Debug, Clone)]
pub enum Command {
    /// Run every tracker up to this frame.
    RunTo(usize),
    /// Load this frame for display.
    LoadFrame(usize),
    /// Replace tracker `tracker`'s rule from `from` on, then re-run it up to `rerun_to`.
    SetRule {
        /// The tracker.
        tracker: usize,
        /// The first frame the new rule applies to.
        from: usize,
        /// The new rule.
        rule: RuleConfig,
        /// Run up to here afterwards.
        rerun_to: usize,
    },
    /// Write everything run so far to a Rerun recording.
    Record(RecordTarget),
}

/// What the worker tells the UI.
#[derive(Debug, Clone)]
pub enum Update {
    /// A tracker finished a frame.
    Step {
        /// The tracker.
        tracker: usize,
        /// What it produced.
        record: Arc<StepRecord>,
    },
    /// A tracker's records from `from` on are gone (its rule changed).
    Truncate {
        /// The tracker.
        tracker: usize,
        /// The first dropped frame.
        from: usize,
    },
    /// A frame was loaded.
    Frame(Arc<Frame>),
    /// Something failed.
    Error(String),
    /// Something the user should read (a file written).
    Message(String),
    /// Every command up to this sequence number is done.
    Done(u64),
}

/// An [`Engine`] on its own thread.
pub struct EngineWorker {
    commands: Option<Sender<(u64, Command)>>,
    /// Rule edits sent and not yet started: while there is one, a running `RunTo` stops
    /// early so that the edit does not wait behind it.
    edits: Arc<AtomicUsize>,
    updates: Receiver<Update>,
    sent: u64,
    done: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl EngineWorker {
    /// Starts `engine` on a thread; `wake` is called after each update (to repaint the UI).
    pub fn spawn(mut engine: Engine, wake: impl Fn() + Send + 'static) -> Self {
        let edits = Arc::new(AtomicUsize::new(0));
        engine.interrupt = Some(edits.clone());
        let pending = edits.clone();
        let (command_tx, command_rx) = channel::<(u64, Command)>();
        let (update_tx, update_rx) = channel::<Update>();
        let thread = std::thread::Builder::new()
            .name("beliefscope-engine".into())
            .spawn(move || {
                let send = |u: Update| {
                    let _ = update_tx.send(u);
                    wake();
                };
                while let Ok((seq, command)) = command_rx.recv() {
                    match command {
                        Command::RunTo(last) => {
                            let result = engine.run_to(last, |tracker, record| {
                                send(Update::Step {
                                    tracker,
                                    record: record.clone(),
                                });
                            });
                            if let Err(e) = result {
                                send(Update::Error(e.to_string()));
                            }
                        }
                        Command::Record(target) => match engine.record(&target) {
                            Ok(where_to) => {
                                send(Update::Message(format!("recording written to {where_to}")))
                            }
                            Err(e) => send(Update::Error(e.to_string())),
                        },
                        Command::LoadFrame(index) => match engine.frame(index) {
                            Ok(f) => send(Update::Frame(f)),
                            Err(e) => send(Update::Error(e.to_string())),
                        },
                        Command::SetRule {
                            tracker,
                            from,
                            rule,
                            rerun_to,
                        } => {
                            pending.fetch_sub(1, Ordering::SeqCst);
                            let forward = |t: usize, record: &Arc<StepRecord>| {
                                send(Update::Step {
                                    tracker: t,
                                    record: record.clone(),
                                });
                            };
                            // The edit applies from `from`: the frames before it are run
                            // first (a run cut short for this edit may not have reached
                            // them), so the result does not depend on when it arrived.
                            if let Some(last) = from.checked_sub(1)
                                && let Err(e) = engine.run_to(last, forward)
                            {
                                send(Update::Error(e.to_string()));
                            }
                            match engine.set_rule(tracker, from, rule) {
                                Ok(()) => {
                                    send(Update::Truncate { tracker, from });
                                    if let Err(e) = engine.run_to(rerun_to, forward) {
                                        send(Update::Error(e.to_string()));
                                    }
                                }
                                Err(e) => send(Update::Error(e.to_string())),
                            }
                        }
                    }
                    send(Update::Done(seq));
                }
            })
            .ok();
        Self {
            commands: Some(command_tx),
            edits,
            updates: update_rx,
            sent: 0,
            done: 0,
            thread,
        }
    }

    /// Queues a command.
    pub fn send(&mut self, command: Command) {
        self.sent += 1;
        if matches!(command, Command::SetRule { .. }) {
            self.edits.fetch_add(1, Ordering::SeqCst);
        }
        if let Some(tx) = &self.commands {
            let _ = tx.send((self.sent, command));
        }
    }

    /// The updates that have arrived, without waiting.
    pub fn poll(&mut self) -> Vec<Update> {
        let mut out = Vec::new();
        while let Ok(u) = self.updates.try_recv() {
            if let Update::Done(seq) = u {
                self.done = self.done.max(seq);
            }
            out.push(u);
        }
        out
    }

    /// True while commands are queued or running.
    pub fn busy(&self) -> bool {
        self.done < self.sent && self.thread.is_some()
    }

    /// Waits until every command sent so far is done and returns all updates (for tests,
    /// snapshots and scripted runs; the UI itself only polls).
    pub fn wait_idle(&mut self) -> Vec<Update> {
        let mut out = self.poll();
        while self.busy() {
            match self.updates.recv() {
                Ok(u) => {
                    if let Update::Done(seq) = u {
                        self.done = self.done.max(seq);
                    }
                    out.push(u);
                }
                Err(_) => break,
            }
        }
        out
    }
}

impl Drop for EngineWorker {
    fn drop(&mut self) {
        // Closing the channel ends the thread after its current command.
        self.commands = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
