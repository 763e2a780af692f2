//! Sweeps: many runs as numbered jobs, run anywhere, merged into one result.
//!
//! A [`SweepSpec`] (TOML, or `beliefscope eval`'s flags) expands into a [`Plan`] of
//! numbered [`Job`]s — one [`RunSpec`] each, for every sequence × object × mode × seed ×
//! tracker (articulated sequences: sequence × seed × tracker). [`run_job`] runs one and
//! writes its [`JobResult`] to `DIR/jobs/NNNNNN.json` (atomically: a killed job leaves
//! nothing, so it counts as missing). [`run_jobs`] runs the pending ones on local threads,
//! skipping those already done, so a sweep cut short resumes where it was. [`merge`]
//! reads whatever results a directory holds and writes `results.csv`, `table.md`,
//! `worst.csv` and the plots, saying which jobs are missing or failed. The jobs of a plan
//! can as well be run one by one (`beliefscope sweep run DIR --job K`) or as a Slurm job
//! array ([`slurm`]); every way gives the same `results.csv`, byte for byte.
//!
//! ```
//! use beliefscope::sweep::{self, JobOptions, SweepSpec};
//!
//! let spec = SweepSpec {
//!     sequences: vec!["builtin:bench-00".into()],
//!     trackers: vec!["chpf".into()],
//!     seeds: 2,
//!     particles: Some(10),
//!     frames: Some(2),
//!     ..SweepSpec::default()
//! };
//! let dir = std::env::temp_dir().join(format!("sweep-doc-{}", std::process::id()));
//! sweep::write_plan(&dir, &spec.plan()?)?;
//! let ran = sweep::run_jobs(&dir, None, &JobOptions::default())?;
//! assert_eq!(ran.ran, vec![0, 1]);
//! let merged = sweep::merge(&dir)?;
//! assert!(merged.missing.is_empty() && merged.failed.is_empty());
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod merge;
pub mod plots;
pub mod slurm;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use merge::{MergeSummary, merge};

use crate::config::{EvidenceConfig, TrackerConfig};
use crate::dataset::lumber::LumberScenario;
use crate::dataset::synth::SynthScenario;
use crate::filter::ResamplingScheme;
use crate::learn::NetworkDevice;
use crate::robot::LinkPoint;
use crate::run::{
    AnyRun, BpMetrics, DetectorSource, EvidenceChoice, LinkMetrics, ObjectMetrics, Observer,
    RunSpec, SpecError, TrackerMetrics, TrackerOptions, TrackerSpec, UnaryChoice,
    articulated_sequence,
};
use crate::session::Mode;

/// A failure of a sweep as a whole (a job's own failure is recorded in its result).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// The sweep spec does not make jobs.
    #[error("{0}")]
    Spec(String),
    /// A tracker of the spec is unknown or its config is bad.
    #[error(transparent)]
    Tracker(#[from] SpecError),
    /// A file of the sweep could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The directory already holds the plan of another sweep.
    #[error(
        "{0} holds the plan of another sweep (plan.json differs); use a new directory or remove it"
    )]
    OtherPlan(PathBuf),
    /// There is no job with that number.
    #[error("the plan has {jobs} jobs (0 to {last}); there is no job {id}", last = jobs.saturating_sub(1))]
    NoJob {
        /// The job asked for.
        id: usize,
        /// The plan's number of jobs.
        jobs: usize,
    },
    /// Drawing a plot failed.
    #[error("drawing {path}: {message}")]
    Plot {
        /// The PNG.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

pub(crate) fn file_error(path: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// What a sweep runs. The same names as `beliefscope eval`'s flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepSpec {
    /// Sequence specs, as for `run`; `builtin:bench-occlusion` is the 20-sequence
    /// benchmark, `builtin:lumber-train` / `builtin:lumber-test` the articulated splits.
    pub sequences: Vec<String>,
    /// Objects to track in each object sequence (empty: each sequence's first).
    pub objects: Vec<String>,
    /// Tracker names (rules, `rbpf`, `rbpf++`; `dnbp`, `wager` on articulated sequences).
    pub trackers: Vec<String>,
    /// Modes of the object sequences.
    pub modes: Vec<Mode>,
    /// Seeds 0, 1, …, `seeds − 1`.
    pub seeds: u64,
    /// Particles per tracker (per node for articulated trackers).
    pub particles: Option<usize>,
    /// Only the first N frames of each sequence.
    pub frames: Option<usize>,
    /// Where boxes come from.
    pub detector: DetectorSource,
    /// The evidence model (default: the mode's).
    pub evidence: Option<EvidenceChoice>,
    /// The side of the image evidence's crops, pixels (default 64).
    pub crop_px: Option<u32>,
    /// The evidence models' parameters (as an `--evidence-config` file holds them; left
    /// out of a written plan when every value is the default). Object jobs only.
    #[serde(skip_serializing_if = "EvidenceConfig::is_default")]
    pub evidence_config: EvidenceConfig,
    /// A base tracker config (as a `--config` file holds it).
    pub config: Option<TrackerConfig>,
    /// The particle filters' resampling scheme.
    pub resampling: Option<ResamplingScheme>,
    /// Folder of the object models.
    pub models: Option<PathBuf>,
    /// The articulated trackers' potentials (as for `run --potentials`).
    pub potentials: Option<PathBuf>,
    /// The point of each link the articulated trackers track (as for `run --point`).
    pub point: LinkPoint,
    /// The articulated robot's URDF (as for `run --robot`; default the built-in
    /// humanoid); its articulated jobs only.
    pub robot: Option<PathBuf>,
    /// The articulated trackers' unary (as for `run --unary`); its articulated jobs only.
    pub unary: UnaryChoice,
    /// Where the learned models' networks run (as for `run --network-device`).
    pub network_device: NetworkDevice,
}

impl Default for SweepSpec {
    fn default() -> Self {
        Self {
            sequences: Vec::new(),
            objects: Vec::new(),
            trackers: "chpf,none,fixed,srl,augmcl,anneal,e2e,rbpf,rbpf++"
                .split(',')
                .map(String::from)
                .collect(),
            modes: vec![Mode::Rgbd],
            seeds: 5,
            particles: Some(50),
            frames: None,
            detector: DetectorSource::Dataset,
            evidence: None,
            crop_px: None,
            evidence_config: EvidenceConfig::default(),
            config: None,
            resampling: None,
            models: None,
            potentials: None,
            point: LinkPoint::default(),
            robot: None,
            unary: UnaryChoice::Shape,
            network_device: NetworkDevice::Cpu,
        }
    }
}

/// One job: one tracker on one sequence (object, mode) with one seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Its number in the plan.
    pub id: usize,
    /// The run.
    pub run: RunSpec,
    /// Whether the sequence has occluders (known for the built-in ones).
    pub occluded: Option<bool>,
}

/// A sweep's jobs, as written to `DIR/plan.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// What it was made from.
    pub spec: SweepSpec,
    /// The jobs, numbered from 0.
    pub jobs: Vec<Job>,
}

/// Expands benchmark and split names into their sequences.
pub fn expand_sequences(specs: &[String]) -> Vec<String> {
    specs
        .iter()
        .flat_map(|s| {
            if s == "builtin:bench-occlusion" {
                (0..20).map(|i| format!("builtin:bench-{i:02}")).collect()
            } else if let Some(split) = s.strip_prefix("builtin:").and_then(LumberScenario::split) {
                split.into_iter().map(|n| format!("builtin:{n}")).collect()
            } else {
                vec![s.clone()]
            }
        })
        .collect()
}

/// Whether a sequence has occluders: known for the built-in ones, not for recorded ones.
pub fn occluded(spec: &str) -> Option<bool> {
    let name = spec.strip_prefix("builtin:")?;
    SynthScenario::named(name).map(|s| !s.occluders.is_empty())
}

/// The setup a sequence belongs to: `<setup>` of `builtin:lumber/<setup>/<motion>`, or
/// the folder holding a LUMBER-layout sequence (setups are folders of sequences).
pub fn setup_of(spec: &str) -> String {
    if let Some(rest) = spec.strip_prefix("builtin:lumber/") {
        return rest.split('/').next().unwrap_or(rest).to_string();
    }
    let path = Path::new(spec.trim_end_matches('/'));
    path.parent()
        .and_then(|p| p.file_name())
        .map_or_else(|| spec.to_string(), |n| n.to_string_lossy().into_owned())
        .replace([',', ' '], "_")
}

impl SweepSpec {
    /// Reads a sweep spec from TOML.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e))?;
        toml::from_str(&text).map_err(|e| file_error(path, e.to_string().trim_end()))
    }

    /// The numbered jobs: for each sequence, object, mode, seed and tracker in turn (on an
    /// articulated sequence: each seed and articulated tracker; the other trackers are for
    /// object sequences).
    pub fn plan(&self) -> Result<Plan, SweepError> {
        let sequences = expand_sequences(&self.sequences);
        if sequences.is_empty() {
            return Err(SweepError::Spec("the sweep names no sequence".into()));
        }
        if let Err((key, reason)) = self.evidence_config.validate() {
            return Err(SweepError::Spec(format!(
                "the evidence config's key `{key}` {reason}"
            )));
        }
        if self.seeds == 0 {
            return Err(SweepError::Spec("--seeds must be at least 1".into()));
        }
        if self.modes.is_empty() {
            return Err(SweepError::Spec("the sweep names no mode".into()));
        }
        if self.frames == Some(0) {
            return Err(SweepError::Spec(
                "--frames 0: a run needs at least one frame".into(),
            ));
        }
        let options = TrackerOptions {
            config: self.config.clone(),
            particles: self.particles,
            resampling: self.resampling,
        };
        let trackers: Vec<TrackerSpec> = self
            .trackers
            .iter()
            .map(|n| TrackerSpec::named(n.trim(), &options))
            .collect::<Result<_, _>>()?;
        if trackers.is_empty() {
            return Err(SweepError::Spec("the sweep names no tracker".into()));
        }
        let (robot, object): (Vec<&TrackerSpec>, Vec<&TrackerSpec>) =
            trackers.iter().partition(|t| t.is_articulated());
        let mut jobs = Vec::new();
        let mut push = |run: RunSpec, occluded: Option<bool>| {
            jobs.push(Job {
                id: jobs.len(),
                run,
                occluded,
            });
        };
        for sequence in &sequences {
            let base = RunSpec {
                sequence: sequence.clone(),
                object: None,
                models: self.models.clone(),
                detector: self.detector,
                evidence: self.evidence.clone(),
                crop_px: self.crop_px,
                evidence_config: self.evidence_config.clone(),
                frames: self.frames,
                potentials: self.potentials.clone(),
                point: self.point,
                robot: self
                    .robot
                    .clone()
                    .filter(|_| articulated_sequence(sequence)),
                unary: if articulated_sequence(sequence) {
                    self.unary.clone()
                } else {
                    UnaryChoice::Shape
                },
                network_device: self.network_device,
                ..RunSpec::default()
            };
            if articulated_sequence(sequence) {
                if robot.is_empty() {
                    return Err(SweepError::Spec(format!(
                        "{sequence} is articulated and the sweep names no articulated tracker (dnbp, wager)"
                    )));
                }
                for seed in 0..self.seeds {
                    for t in &robot {
                        push(
                            RunSpec {
                                trackers: vec![(*t).clone()],
                                seed,
                                models: None,
                                detector: DetectorSource::Dataset,
                                evidence: None,
                                crop_px: None,
                                evidence_config: EvidenceConfig::default(),
                                ..base.clone()
                            },
                            None,
                        );
                    }
                }
                continue;
            }
            if object.is_empty() {
                return Err(SweepError::Spec(format!(
                    "{sequence} tracks one object and the sweep names only articulated trackers"
                )));
            }
            let objects: Vec<Option<String>> = if self.objects.is_empty() {
                vec![None]
            } else {
                self.objects.iter().cloned().map(Some).collect()
            };
            for o in &objects {
                for &mode in &self.modes {
                    for seed in 0..self.seeds {
                        for t in &object {
                            push(
                                RunSpec {
                                    object: o.clone(),
                                    mode,
                                    trackers: vec![(*t).clone()],
                                    seed,
                                    potentials: None,
                                    ..base.clone()
                                },
                                occluded(sequence),
                            );
                        }
                    }
                }
            }
        }
        Ok(Plan {
            spec: self.clone(),
            jobs,
        })
    }
}

/// The outcome of one job, as `DIR/jobs/NNNNNN.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// The job's number.
    pub id: usize,
    /// Its run (what `beliefscope view --job` opens).
    pub run: RunSpec,
    /// Whether its sequence has occluders.
    pub occluded: Option<bool>,
    /// Why it failed, if it did (its metrics then hold the frames done before).
    pub error: Option<String>,
    /// A 6D tracker's metrics.
    pub object: Option<TrackerMetrics>,
    /// An articulated tracker's metrics.
    pub robot: Option<BpMetrics>,
    /// What its sequence lacks ([`Run::notes`](crate::run::Run::notes) of a 6D run).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl JobResult {
    /// Reads a job's result file.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e))?;
        serde_json::from_str(&text).map_err(|e| file_error(path, format!("not a job result: {e}")))
    }

    /// The frame with the largest error: ADD-S for 6D trackers, the mean link error for
    /// articulated ones (`None` without ground truth).
    pub fn worst_frame(&self) -> Option<(usize, f64)> {
        match (&self.object, &self.robot) {
            (Some(m), _) => m.worst_frame(),
            (None, Some(m)) => m.worst_frame(),
            (None, None) => None,
        }
    }
}

/// The path of job `id`'s result in `dir`.
pub fn job_path(dir: &Path, id: usize) -> PathBuf {
    dir.join("jobs").join(format!("{id:06}.json"))
}

/// Writes `plan` to `dir/plan.json` (creating `dir`). A directory that already holds the
/// same plan is kept as it is (its finished jobs count); another plan is an error.
pub fn write_plan(dir: &Path, plan: &Plan) -> Result<(), SweepError> {
    std::fs::create_dir_all(dir.join("jobs")).map_err(|e| file_error(dir, e))?;
    let path = dir.join("plan.json");
    let text = serde_json::to_string_pretty(plan).map_err(|e| file_error(&path, e))?;
    if path.exists() {
        let old = read_plan(dir)?;
        if old != *plan {
            return Err(SweepError::OtherPlan(dir.to_path_buf()));
        }
        return Ok(());
    }
    write_atomically(&path, text.as_bytes())
}

/// Reads `dir/plan.json`.
pub fn read_plan(dir: &Path) -> Result<Plan, SweepError> {
    let path = dir.join("plan.json");
    let text = std::fs::read_to_string(&path).map_err(|e| file_error(&path, e))?;
    serde_json::from_str(&text).map_err(|e| file_error(&path, format!("not a sweep plan: {e}")))
}

/// Writes `bytes` to a temporary file beside `path` and renames it into place, so that a
/// reader never sees half a file.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), SweepError> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| file_error(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| file_error(path, e))
}

/// True when job `id`'s result is in `dir` and it did not fail.
pub fn job_done(dir: &Path, id: usize) -> bool {
    JobResult::load(&job_path(dir, id)).is_ok_and(|r| r.error.is_none())
}

/// Options of running jobs.
#[derive(Clone, Default)]
pub struct JobOptions {
    /// Checked before each frame: when it holds, the job stops and writes nothing (it
    /// stays missing, to be run again).
    pub stop: Option<Arc<dyn Fn() -> bool + Send + Sync>>,
    /// Progress bars: one per running job, under an overall one.
    pub progress: Option<indicatif::MultiProgress>,
}

impl std::fmt::Debug for JobOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobOptions").finish_non_exhaustive()
    }
}

/// Runs `job` and returns its result (`None` when stopped by [`JobOptions::stop`]).
pub fn run_job(job: &Job, options: &JobOptions) -> Option<JobResult> {
    let mut result = JobResult {
        id: job.id,
        run: job.run.clone(),
        occluded: job.occluded,
        error: None,
        object: None,
        robot: None,
        warnings: Vec::new(),
    };
    let label = format!(
        "job {} {} {}",
        job.id,
        job.run.trackers.first().map_or("", |t| t.name()),
        job.run.sequence
    );
    let mut stopped = false;
    match job.run.open() {
        Err(e) => result.error = Some(e.to_string()),
        Ok(AnyRun::Object(mut run)) => {
            result.warnings = run.notes().to_vec();
            let mut metrics = ObjectMetrics::new(run.info(), &run.subject().object);
            (stopped, result.error) = run_to_end(&mut run, &mut metrics, options, &label);
            result.object = metrics.finish().into_iter().next();
        }
        Ok(AnyRun::Robot(mut run)) => {
            let links = run
                .subject()
                .link_names()
                .into_iter()
                .map(String::from)
                .collect();
            let mut metrics = LinkMetrics::new(run.info(), links);
            (stopped, result.error) = run_to_end(&mut run, &mut metrics, options, &label);
            result.robot = metrics.finish().into_iter().next();
        }
    }
    (!stopped).then_some(result)
}

/// Runs every frame of `run` into `metrics` (with a progress bar and the stop condition
/// of `options`); returns whether it was stopped, and its error.
fn run_to_end<R: crate::run::RunReport>(
    run: &mut crate::run::Run<R>,
    metrics: &mut dyn Observer<R>,
    options: &JobOptions,
    label: &str,
) -> (bool, Option<String>)
where
    crate::run::FrameProgress: Observer<R>,
{
    if let Some(stop) = options.stop.clone() {
        run.set_stop(move || stop());
    }
    let mut bar = progress_bar(options, run.len(), label);
    let mut observers: Vec<&mut dyn Observer<R>> = vec![metrics];
    if let Some(bar) = bar.as_mut() {
        observers.push(bar);
    }
    match run.run_all(&mut observers) {
        Ok(crate::run::RunStatus::Stopped { .. }) => (true, None),
        Ok(crate::run::RunStatus::Reached) => (false, None),
        Err(e) => (false, Some(e.to_string())),
    }
}

fn progress_bar(
    options: &JobOptions,
    frames: usize,
    label: &str,
) -> Option<crate::run::FrameProgress> {
    options
        .progress
        .as_ref()
        .map(|m| crate::run::FrameProgress::in_multi(m, frames, label))
}

/// What [`run_jobs`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSummary {
    /// Jobs run now.
    pub ran: Vec<usize>,
    /// Jobs skipped: done before.
    pub skipped: Vec<usize>,
    /// Jobs that failed now, with their errors.
    pub failed: Vec<(usize, String)>,
    /// Jobs stopped before they finished (they stay missing).
    pub stopped: Vec<usize>,
}

/// Runs the jobs `ids` of the plan in `dir` on local threads (all of them when `None`),
/// skipping those whose result is there already; writes each result as it finishes. A
/// failed job is recorded and the others go on.
pub fn run_jobs(
    dir: &Path,
    ids: Option<&[usize]>,
    options: &JobOptions,
) -> Result<RunSummary, SweepError> {
    use rayon::prelude::*;
    let plan = read_plan(dir)?;
    let wanted: Vec<usize> = match ids {
        Some(ids) => {
            for &id in ids {
                if id >= plan.jobs.len() {
                    return Err(SweepError::NoJob {
                        id,
                        jobs: plan.jobs.len(),
                    });
                }
            }
            ids.to_vec()
        }
        None => (0..plan.jobs.len()).collect(),
    };
    let (skipped, pending): (Vec<usize>, Vec<usize>) =
        wanted.into_iter().partition(|&id| job_done(dir, id));
    prepare_shared(&plan, &pending)?;
    // The jobs of one built-in sequence read its frames from one store.
    let _sharing = crate::dataset::shared::share_frames();
    let overall = options.progress.as_ref().map(|m| {
        let bar = m.add(indicatif::ProgressBar::new(pending.len() as u64));
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "sweep [{bar:30}] {pos}/{len} jobs, {elapsed} elapsed, eta {eta}",
        ) {
            bar.set_style(style.progress_chars("#>-"));
        }
        bar
    });
    /// What became of one pending job.
    enum Outcome {
        /// It ran (and failed with this error, if any).
        Ran(usize, Option<String>),
        /// It was stopped before it finished.
        Stopped(usize),
    }
    let outcomes: Vec<Result<Outcome, SweepError>> = pending
        .par_iter()
        .map(|&id| {
            let job = &plan.jobs[id];
            let outcome = match run_job(job, options) {
                None => Outcome::Stopped(id),
                Some(result) => {
                    let path = job_path(dir, id);
                    let text = serde_json::to_string(&result).map_err(|e| file_error(&path, e))?;
                    write_atomically(&path, text.as_bytes())?;
                    Outcome::Ran(id, result.error)
                }
            };
            if let Some(bar) = &overall {
                bar.inc(1);
            }
            Ok(outcome)
        })
        .collect();
    if let Some(bar) = overall {
        bar.finish_and_clear();
    }
    let mut summary = RunSummary {
        skipped,
        ..RunSummary::default()
    };
    for outcome in outcomes {
        match outcome? {
            Outcome::Stopped(id) => summary.stopped.push(id),
            Outcome::Ran(id, error) => {
                summary.ran.push(id);
                if let Some(e) = error {
                    summary.failed.push((id, e));
                }
            }
        }
    }
    Ok(summary)
}

/// What the jobs share and must not each make at once: the articulated trackers'
/// potentials, learnt and cached before any job reads them.
pub fn prepare_shared(plan: &Plan, ids: &[usize]) -> Result<Vec<String>, SweepError> {
    let mut notes = Vec::new();
    let mut seen: Vec<PathBuf> = Vec::new();
    for &id in ids {
        let Some(job) = plan.jobs.get(id) else {
            continue;
        };
        if !job.run.is_articulated() {
            continue;
        }
        let path = job.run.potentials_path();
        if seen.contains(&path) {
            continue;
        }
        let robot = job
            .run
            .load_robot()
            .map_err(|e| SweepError::Spec(e.to_string()))?;
        let (_, note) = job
            .run
            .potentials_model(&robot)
            .map_err(|e| SweepError::Spec(e.to_string()))?;
        notes.extend(note);
        seen.push(path);
    }
    Ok(notes)
}

/// Parses job ranges: `3`, `0-9`, `1,4,7-8`.
pub fn parse_job_ids(text: &str) -> Result<Vec<usize>, SweepError> {
    let mut ids = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || SweepError::Spec(format!("`{part}` is not a job number or range (K or A-B)"));
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                );
                if b < a {
                    return Err(bad());
                }
                ids.extend(a..=b);
            }
            None => ids.push(part.parse().map_err(|_| bad())?),
        }
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_benchmark_name_expands_to_twenty_sequences() {
        let e = expand_sequences(&[
            "builtin:bench-occlusion".into(),
            "builtin:banana-flip".into(),
        ]);
        assert_eq!(e.len(), 21);
        assert_eq!(e[0], "builtin:bench-00");
        assert_eq!(occluded("builtin:bench-00"), Some(false));
        assert_eq!(occluded("builtin:bench-07"), Some(true));
        assert_eq!(occluded("some/folder"), None);
    }

    #[test]
    fn a_plan_carries_the_articulated_point_to_every_job() {
        let spec = SweepSpec {
            sequences: vec!["builtin:lumber/pole/turning".into()],
            trackers: vec!["dnbp".into(), "wager".into()],
            seeds: 2,
            point: LinkPoint::Joint,
            ..SweepSpec::default()
        };
        let plan = spec.plan().expect("plans");
        assert_eq!(plan.jobs.len(), 4);
        for job in &plan.jobs {
            assert_eq!(job.run.point, LinkPoint::Joint);
            assert_eq!(
                job.run.potentials_path(),
                PathBuf::from(RunSpec::DEFAULT_JOINT_POTENTIALS)
            );
        }
    }

    #[test]
    fn a_plan_numbers_every_combination_once() {
        let spec = SweepSpec {
            sequences: vec!["builtin:bench-00".into(), "builtin:bench-05".into()],
            trackers: vec!["chpf".into(), "none".into()],
            modes: vec![Mode::Rgbd, Mode::Rgb],
            seeds: 3,
            ..SweepSpec::default()
        };
        let plan = spec.plan().expect("plans");
        assert_eq!(plan.jobs.len(), 2 * 2 * 3 * 2);
        assert!(plan.jobs.iter().enumerate().all(|(k, j)| j.id == k));
        let mut keys: Vec<(String, Mode, u64, String)> = plan
            .jobs
            .iter()
            .map(|j| {
                (
                    j.run.sequence.clone(),
                    j.run.mode,
                    j.run.seed,
                    j.run.trackers[0].name().to_string(),
                )
            })
            .collect();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), plan.jobs.len(), "no combination twice");
    }

    #[test]
    fn job_ranges_parse_and_bad_ones_are_named() {
        assert_eq!(parse_job_ids("1,4,7-9").expect("ok"), vec![1, 4, 7, 8, 9]);
        let err = parse_job_ids("3-x").expect_err("bad");
        assert!(err.to_string().contains("3-x"), "{err}");
    }
}
