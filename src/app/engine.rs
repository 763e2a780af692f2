//! The debuggers' engine: a [`Run`] of the library's one frame loop with every tracker's
//! records kept, so that scrubbing back is a lookup and a rule edited at frame `k` re-runs
//! that tracker from `k` on (earlier frames untouched; the run keeps a checkpoint of
//! every tracker after every frame).
//!
//! [`Engine`] is plain, synchronous and deterministic; [`EngineWorker`] runs one on its own
//! thread behind a command channel, so the UI never waits on a tracker step. Both are
//! generic over the report: [`StepReport`] for the 6D debugger, [`BpReport`] for the
//! articulated one.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};

use crate::bp::BpReport;
use crate::config::TrackerConfig;
use crate::dataset::Frame;
use crate::filter::RuleConfig;
use crate::record::{RecordTarget, Recorder, RunRecorder};
use crate::run::{
    Observer, ObserverError, Run, RunError, RunReport, RunSpec, RunStatus, StepRecord,
};
use crate::{Pose, StepReport};

/// A failure of the engine, with the tracker and frame it happened at.
#[derive(Debug, Clone, thiserror::Error)]
pub enum EngineError {
    /// Opening the sequence or resolving the spec failed.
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

impl From<RunError> for EngineError {
    fn from(e: RunError) -> Self {
        match e {
            RunError::Frame { index, source, .. } => EngineError::Frame {
                frame: index,
                message: source.to_string(),
            },
            RunError::Tracker {
                tracker, source, ..
            } => EngineError::Tracker {
                tracker,
                message: source.to_string(),
            },
            RunError::Spec(e) => EngineError::Open(e.to_string()),
            other => EngineError::Config(other.to_string()),
        }
    }
}

/// The reports the debuggers show, with how a recording of them is made.
pub trait EngineReport: RunReport {
    /// The observer writing a run of these reports to `recorder`.
    fn recorder(recorder: Recorder, run: &Run<Self>) -> RunRecorder;
}

impl EngineReport for StepReport {
    fn recorder(recorder: Recorder, run: &Run<Self>) -> RunRecorder {
        RunRecorder::for_object(recorder, run, false)
    }
}

impl EngineReport for BpReport {
    fn recorder(recorder: Recorder, run: &Run<Self>) -> RunRecorder {
        RunRecorder::for_robot(recorder, run)
    }
}

/// Keeps each tracker's records by frame and passes each new one on.
struct History<'a, R: RunReport, F> {
    history: &'a mut [Vec<Arc<StepRecord<R>>>],
    on_step: F,
}

impl<R: RunReport, F: FnMut(usize, &Arc<StepRecord<R>>)> Observer<R> for History<'_, R, F> {
    fn step(
        &mut self,
        tracker: usize,
        _frame: &Frame,
        record: &Arc<StepRecord<R>>,
    ) -> Result<(), ObserverError> {
        if let Some(h) = self.history.get_mut(tracker) {
            h.truncate(record.report.frame());
            h.push(record.clone());
        }
        (self.on_step)(tracker, record);
        Ok(())
    }
}

/// The trackers of a session over one sequence, with their records.
pub struct Engine<R: RunReport = StepReport> {
    run: Run<R>,
    history: Vec<Vec<Arc<StepRecord<R>>>>,
}

impl<R: RunReport> std::fmt::Debug for Engine<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine").field("run", &self.run).finish()
    }
}

impl Engine<StepReport> {
    /// Resolves `spec` (exactly as `beliefscope run` does) into an engine.
    pub fn open(spec: &RunSpec) -> Result<Self, EngineError> {
        let run = spec
            .open_object()
            .map_err(|e| EngineError::Open(e.to_string()))?;
        Ok(Self::new(run))
    }

    /// The tracked object.
    pub fn object(&self) -> &str {
        &self.run.subject().object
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

impl<R: EngineReport> Engine<R>
where
    RunRecorder: Observer<R>,
{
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
        let info = self.run.info();
        let name = format!("{}-{}", info.sequence_name, info.trackers.join("-"));
        let recorder = Recorder::open(target, &name).map_err(fail)?;
        let mut observer = R::recorder(recorder, &self.run);
        let result = self.run.replay(&self.history, &mut [&mut observer]);
        // Flushed even when a frame failed: what was written stays readable.
        let flushed = observer.recorder().flush().map_err(fail);
        result?;
        flushed?;
        Ok(observer.recorder().target().to_string())
    }
}

impl<R: RunReport> Engine<R> {
    /// An engine over `run` (its checkpoints kept from now on).
    pub fn new(run: Run<R>) -> Self {
        let n = run.info().trackers.len();
        Self {
            run: run.keep_checkpoints(true),
            history: vec![Vec::new(); n],
        }
    }

    /// The run (its spec, its subject).
    pub fn run(&self) -> &Run<R> {
        &self.run
    }

    /// The number of frames of the run.
    pub fn len(&self) -> usize {
        self.run.len()
    }

    /// True for an empty run.
    pub fn is_empty(&self) -> bool {
        self.run.is_empty()
    }

    /// The trackers' names.
    pub fn tracker_names(&self) -> Vec<String> {
        self.run.info().trackers.clone()
    }

    /// Tracker `t`'s current particle-filter config (`None` for other trackers).
    pub fn config(&self, t: usize) -> Option<&TrackerConfig> {
        self.run.config(t)
    }

    /// Tracker `t`'s records so far, one per frame from 0.
    pub fn steps(&self, t: usize) -> &[Arc<StepRecord<R>>] {
        self.history.get(t).map_or(&[], |h| h.as_slice())
    }

    /// Frame `index` as the trackers' loop prepared it (with depth, ground truth and
    /// detections).
    pub fn frame(&mut self, index: usize) -> Result<Arc<Frame>, EngineError> {
        Ok(self.run.frame(index)?)
    }

    /// Runs every tracker up to and including frame `last` (clamped to the run), calling
    /// `on_step(tracker, record)` after each step. A tracker stops at its first failing
    /// frame (the error is returned, the others go on). On a worker, it stops early
    /// ([`RunStatus::Stopped`]) when a command that goes first is waiting.
    pub fn run_to(
        &mut self,
        last: usize,
        on_step: impl FnMut(usize, &Arc<StepRecord<R>>),
    ) -> Result<RunStatus, EngineError> {
        let mut history = History {
            history: &mut self.history,
            on_step,
        };
        Ok(self.run.run_to(last, &mut [&mut history])?)
    }

    /// Replaces tracker `t`'s rule from frame `from` on: its records from `from` are
    /// dropped and it is put back to its state after frame `from − 1`, so the next
    /// [`Engine::run_to`] re-runs it from `from` with the new rule. Frames before `from`
    /// are unchanged.
    pub fn set_rule(&mut self, t: usize, from: usize, rule: RuleConfig) -> Result<(), EngineError> {
        let name = self
            .run
            .info()
            .trackers
            .get(t)
            .cloned()
            .ok_or_else(|| EngineError::Config(format!("there is no tracker {t}")))?;
        let Some(config) = self.run.config(t) else {
            return Err(EngineError::Config(format!(
                "tracker `{name}` has no reinvigoration rule to edit"
            )));
        };
        let candidate = TrackerConfig {
            rule: rule.clone(),
            ..config.clone()
        };
        candidate.validate().map_err(|(key, reason)| {
            EngineError::Config(format!("tracker `{name}`: key `{key}` {reason}"))
        })?;
        let from = from.min(self.steps(t).len());
        self.run.rewind(t, from)?;
        if let Some(h) = self.history.get_mut(t) {
            h.truncate(from);
        }
        self.run.set_rule(t, rule)?;
        Ok(())
    }

    /// Puts a stop condition on the run (see [`Run::set_stop`]).
    fn set_stop(&mut self, stop: impl Fn() -> bool + Send + Sync + 'static) {
        self.run.set_stop(stop);
    }
}

/// What the UI asks the worker for.
#[derive(Debug)]
pub enum Command<R: RunReport = StepReport> {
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
    /// Start over with another engine (new trackers); what the old one ran is dropped.
    Replace(Box<Engine<R>>),
}

/// What the worker tells the UI.
#[derive(Debug, Clone)]
pub enum Update<R: RunReport = StepReport> {
    /// A tracker finished a frame.
    Step {
        /// The tracker.
        tracker: usize,
        /// What it produced.
        record: Arc<StepRecord<R>>,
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
    /// The command of this sequence number is done (commands may finish out of order: a
    /// run stopped for one that goes first finishes after it).
    Done(u64),
}

/// An [`Engine`] on its own thread.
///
/// Edits, replacements and frame loads go first: sent while the worker runs a long
/// `RunTo`, they stop it at the next frame, and a run stopped for a frame load or an edit
/// goes on once they are done. So a jump back to a tracked frame shows its image while
/// the trackers go on, instead of after them; the records are the same either way.
pub struct EngineWorker<R: EngineReport = StepReport> {
    commands: Option<Sender<(u64, Command<R>)>>,
    /// Commands that go first, sent and not yet started: while there is one, a running
    /// `RunTo` stops early so that it does not wait behind it.
    pending: Arc<AtomicUsize>,
    /// Set when the worker is dropped: every run stops at the next frame.
    closing: Arc<AtomicBool>,
    updates: Receiver<Update<R>>,
    sent: u64,
    /// Commands finished (`Update::Done` received; they may finish out of order).
    finished: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl<R: EngineReport> EngineWorker<R>
where
    RunRecorder: Observer<R>,
{
    /// Starts `engine` on a thread; `wake` is called after each update (to repaint the UI).
    pub fn spawn(engine: Engine<R>, wake: impl Fn() + Send + 'static) -> Self {
        let pending = Arc::new(AtomicUsize::new(0));
        let (command_tx, command_rx) = channel::<(u64, Command<R>)>();
        let (update_tx, update_rx) = channel::<Update<R>>();
        let closing = Arc::new(AtomicBool::new(false));
        let (flag, closed) = (pending.clone(), closing.clone());
        let thread = std::thread::Builder::new()
            .name("beliefscope-engine".into())
            .spawn(move || work(engine, flag, closed, command_rx, update_tx, wake))
            .ok();
        Self {
            commands: Some(command_tx),
            pending,
            closing,
            updates: update_rx,
            sent: 0,
            finished: 0,
            thread,
        }
    }

    /// Queues a command; returns its sequence number.
    pub fn send(&mut self, command: Command<R>) -> u64 {
        self.sent += 1;
        if matches!(
            command,
            Command::SetRule { .. } | Command::Replace(_) | Command::LoadFrame(_)
        ) {
            self.pending.fetch_add(1, Ordering::SeqCst);
        }
        if let Some(tx) = &self.commands {
            let _ = tx.send((self.sent, command));
        }
        self.sent
    }

    /// The updates that have arrived, without waiting.
    pub fn poll(&mut self) -> Vec<Update<R>> {
        let mut out = Vec::new();
        while let Ok(u) = self.updates.try_recv() {
            if matches!(u, Update::Done(_)) {
                self.finished += 1;
            }
            out.push(u);
        }
        out
    }

    /// True while commands are queued or running.
    pub fn busy(&self) -> bool {
        self.finished < self.sent && self.thread.is_some()
    }

    /// The updates that arrive until frame `index` (or an error) does, or until `budget`
    /// has passed: what a UI frame may wait for so that a jump shows its frame at once.
    pub fn wait_for_frame(&mut self, index: usize, budget: std::time::Duration) -> Vec<Update<R>> {
        // A budget past what an `Instant` can hold waits without a deadline.
        let deadline = std::time::Instant::now().checked_add(budget);
        let mut out = self.poll();
        let arrived = |u: &Update<R>| match u {
            Update::Frame(f) => f.index == index,
            Update::Error(_) => true,
            _ => false,
        };
        if out.iter().any(arrived) {
            return out;
        }
        loop {
            let received = match deadline {
                Some(deadline) => {
                    let left = deadline.saturating_duration_since(std::time::Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    self.updates.recv_timeout(left).ok()
                }
                None => self.updates.recv().ok(),
            };
            match received {
                Some(u) => {
                    if matches!(u, Update::Done(_)) {
                        self.finished += 1;
                    }
                    let done = arrived(&u);
                    out.push(u);
                    if done {
                        break;
                    }
                }
                None => break,
            }
        }
        out
    }

    /// Waits until every command sent so far is done and returns all updates (for tests,
    /// snapshots and scripted runs; the UI itself only polls).
    pub fn wait_idle(&mut self) -> Vec<Update<R>> {
        let mut out = self.poll();
        while self.busy() {
            match self.updates.recv() {
                Ok(u) => {
                    if matches!(u, Update::Done(_)) {
                        self.finished += 1;
                    }
                    out.push(u);
                }
                Err(_) => break,
            }
        }
        out
    }
}

/// The worker thread: runs each command on `engine` in order, except that a `RunTo`
/// stopped by a command that goes first is suspended and goes on once nothing is queued.
fn work<R: EngineReport>(
    mut engine: Engine<R>,
    pending: Arc<AtomicUsize>,
    closing: Arc<AtomicBool>,
    commands: Receiver<(u64, Command<R>)>,
    updates: Sender<Update<R>>,
    wake: impl Fn(),
) where
    RunRecorder: Observer<R>,
{
    let interrupt = |engine: &mut Engine<R>| {
        let (flag, closed) = (pending.clone(), closing.clone());
        engine.set_stop(move || flag.load(Ordering::SeqCst) > 0 || closed.load(Ordering::SeqCst));
    };
    interrupt(&mut engine);
    let send = |u: Update<R>| {
        let _ = updates.send(u);
        wake();
    };
    let forward = |t: usize, record: &Arc<StepRecord<R>>| {
        send(Update::Step {
            tracker: t,
            record: record.clone(),
        });
    };
    // A `RunTo` (its sequence number and last frame) stopped early, to go on.
    let mut suspended: Option<(u64, usize)> = None;
    // Runs to `last` for command `seq`; stopped early, it is suspended (folded into one
    // suspended before, which is then done), else done.
    let run = |engine: &mut Engine<R>, suspended: &mut Option<(u64, usize)>, seq, last| match engine
        .run_to(last, forward)
    {
        Ok(RunStatus::Stopped { .. }) => {
            let last = match suspended.take() {
                Some((earlier, to)) => {
                    send(Update::Done(earlier));
                    last.max(to)
                }
                None => last,
            };
            *suspended = Some((seq, last));
        }
        Ok(RunStatus::Reached) => send(Update::Done(seq)),
        Err(e) => {
            send(Update::Error(e.to_string()));
            send(Update::Done(seq));
        }
    };
    // Runs to `last` whatever is queued, stopping only when the worker closes.
    let run_through = |engine: &mut Engine<R>, last: usize| {
        let flag = closing.clone();
        engine.set_stop(move || flag.load(Ordering::SeqCst));
        if let Err(e) = engine.run_to(last, forward) {
            send(Update::Error(e.to_string()));
        }
        interrupt(engine);
    };
    loop {
        // With a run suspended, the queue is looked at without waiting, unless a command
        // that goes first is on its way (it is counted before it is sent).
        let next = if suspended.is_some() && pending.load(Ordering::SeqCst) == 0 {
            match commands.try_recv() {
                Ok(c) => Some(c),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => break,
            }
        } else {
            match commands.recv() {
                Ok(c) => Some(c),
                Err(_) => break,
            }
        };
        let Some((seq, command)) = next else {
            // Nothing is queued: the suspended run goes on.
            if let Some((seq, last)) = suspended.take() {
                run(&mut engine, &mut suspended, seq, last);
            }
            continue;
        };
        match command {
            Command::RunTo(last) => {
                // A suspended run is folded into this one, which goes as far as both.
                let last = match suspended.take() {
                    Some((earlier, to)) => {
                        send(Update::Done(earlier));
                        last.max(to)
                    }
                    None => last,
                };
                run(&mut engine, &mut suspended, seq, last);
                continue;
            }
            Command::Record(target) => {
                // A recording holds what was asked for before it: a suspended run is
                // finished first.
                if let Some((earlier, last)) = suspended.take() {
                    run_through(&mut engine, last);
                    send(Update::Done(earlier));
                }
                match engine.record(&target) {
                    Ok(where_to) => {
                        send(Update::Message(format!("recording written to {where_to}")))
                    }
                    Err(e) => send(Update::Error(e.to_string())),
                }
            }
            Command::LoadFrame(index) => {
                pending.fetch_sub(1, Ordering::SeqCst);
                match engine.frame(index) {
                    Ok(f) => send(Update::Frame(f)),
                    Err(e) => send(Update::Error(e.to_string())),
                }
            }
            Command::Replace(next) => {
                pending.fetch_sub(1, Ordering::SeqCst);
                // What the old engine was asked to run is dropped with it.
                if let Some((earlier, _)) = suspended.take() {
                    send(Update::Done(earlier));
                }
                engine = *next;
                interrupt(&mut engine);
            }
            Command::SetRule {
                tracker,
                from,
                rule,
                rerun_to,
            } => {
                pending.fetch_sub(1, Ordering::SeqCst);
                // The edit applies from `from`: the frames before it are run first (a run
                // cut short for this edit may not have reached them), so the result does
                // not depend on when it arrived; commands queued behind the edit do not
                // stop that part (only closing does).
                if let Some(last) = from.checked_sub(1) {
                    run_through(&mut engine, last);
                }
                match engine.set_rule(tracker, from, rule) {
                    Ok(()) => {
                        send(Update::Truncate { tracker, from });
                        run(&mut engine, &mut suspended, seq, rerun_to);
                        continue;
                    }
                    Err(e) => send(Update::Error(e.to_string())),
                }
            }
        }
        send(Update::Done(seq));
    }
}

impl<R: EngineReport> Drop for EngineWorker<R> {
    fn drop(&mut self) {
        // Closing the channel ends the thread after its current command, which stops at
        // the next frame. It is not waited for: a closing window should not wait on a
        // tracker step, and the thread touches nothing but its own engine.
        self.commands = None;
        self.closing.store(true, Ordering::SeqCst);
        self.thread = None;
    }
}
