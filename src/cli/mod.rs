//! Subcommands of the `beliefscope` binary: argument parsing and printing. What a command
//! runs is the library's: [`beliefscope::run`] (one run loop, its observers) and
//! [`beliefscope::sweep`] (plans, jobs, merges, Slurm).

mod bench;
mod eval;
mod label;
mod run;
mod sweep;
mod synth;
mod train;
mod view;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use beliefscope::filter::{ResamplingScheme, RuleConfig};
use beliefscope::learn::NetworkDevice;
use beliefscope::robot::LinkPoint;
use beliefscope::run::{
    DetectorSource, EvidenceChoice, RunSpec, TrackerOptions, TrackerSpec, UnaryChoice,
    default_trackers,
};
use beliefscope::session::Mode;
use beliefscope::{EvidenceConfig, TrackerConfig};
use clap::{Parser, Subcommand};

/// Run sampling-based pose trackers and inspect every particle's support, doubt and
/// ambiguity.
#[derive(Debug, Parser)]
#[command(name = "beliefscope", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Open the interactive debugger: step and scrub through a sequence, watch the
    /// trackers run, inspect particles, edit a rule and re-run from the current frame
    /// (with no arguments: CH-PF, SRL and AugMCL on `builtin:occluded-mug`).
    View(Box<view::ViewArgs>),
    /// Run trackers on a sequence and print a summary per tracker.
    Run(Box<run::RunArgs>),
    /// Run trackers over sequences × modes × seeds (one job per tracker) and write
    /// `results.csv`, `table.md`, `worst.csv` and the plots; `--slurm` writes the jobs as
    /// a Slurm job array instead.
    Eval(Box<eval::EvalArgs>),
    /// A sweep's steps one at a time: `plan` its jobs, `run` some or all of them, `merge`
    /// their results, or write its `slurm` scripts.
    Sweep(Box<sweep::SweepArgs>),
    /// Render the debugger's views for one frame offscreen to a PNG (wgpu; works without
    /// a display, e.g. on Mesa's lavapipe).
    Snapshot(Box<view::SnapshotArgs>),
    /// List every reinvigoration rule with its parameters and defaults.
    Rules,
    /// Measure the renderer, the filter bookkeeping, whole tracking steps, recording and
    /// the debugger on this machine and print the figures.
    Bench {
        /// Print JSON: `{"render": [{"backend", "crop", "particles", "triangles",
        /// "hypotheses_per_s"}, …], "filter": [{"rule", "particles", "bookkeeping_us",
        /// "rule_us", "resample_us", "candidates_us", "motion_us", "weigh_us"}, …],
        /// "track": [{"tracker", "particles", "mode", "evidence", "network_device", "fps"},
        /// …], …}`.
        #[arg(long)]
        json: bool,
        /// Seconds spent measuring each configuration.
        #[arg(long, default_value_t = 0.5)]
        seconds: f64,
        /// Measure only the debugger on a long sequence, in this process alone: three
        /// trackers at N = 200 over `builtin:long-pole` (2,000 frames; minutes), then the
        /// resident memory, its peak, and how long a scrub to a tracked frame takes to
        /// show its image.
        #[arg(long, conflicts_with = "seconds")]
        long_sequence: bool,
        /// With `--long-sequence`: track only the first N frames.
        #[arg(long, requires = "long_sequence")]
        frames: Option<usize>,
    },
    /// The built-in synthetic sequences (`builtin:NAME` wherever a sequence is taken).
    Synth(Box<synth::SynthArgs>),
    /// Train a learned evidence model (the counter-hypothetical classifier) on pairs
    /// rendered from random synthetic scenes, and write its weights and card.
    Train(Box<train::TrainArgs>),
    /// Label a recorded robot sequence (ch. 4.5): register the clicked frame, carry the
    /// registration to every frame by ICP, the EKF or both, and write the labels in the
    /// LUMBER layout.
    Label(Box<label::LabelArgs>),
    /// Print the default tracker config as TOML (a starting point for --config), or with
    /// --evidence the default evidence config (for --evidence-config).
    Config {
        /// Rule whose defaults to fill in.
        #[arg(long, default_value = "chpf")]
        tracker: String,
        /// Print the evidence models' parameters instead of a tracker's.
        #[arg(long, conflicts_with = "tracker")]
        evidence: bool,
    },
}

/// What a run is made of: the flags shared by `run`, `view` and `snapshot`, which all
/// build the same [`RunSpec`] from them.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SpecArgs {
    /// The sequence: a YCB-Video, BOP or LUMBER scene folder, `builtin:NAME` (see `synth
    /// --list`), or `analytic:flip`, `analytic:track`, `analytic:occlusion` [default:
    /// `run` analytic:flip, `view` builtin:occluded-mug].
    #[arg(long)]
    sequence: Option<String>,
    /// The object to track (YCB-Video: the model folder name, e.g. `004_sugar_box`;
    /// default: the scene's first object).
    #[arg(long)]
    object: Option<String>,
    /// Folder of the object models (default: the layout's own place).
    #[arg(long)]
    models: Option<PathBuf>,
    /// `rgbd` (depth evidence, candidates at the measured depth) or `rgb`.
    #[arg(long, default_value = "rgbd")]
    mode: String,
    /// Where boxes and per-frame pose estimates come from: `dataset` (its box files, no
    /// pose estimates; the built-in sequences carry the PoseCNN-calibrated simulator's),
    /// `sim` (the simulated detector calibrated to PoseCNN's published accuracy, seeded by
    /// --seed; replaces the dataset's boxes) or `ideal` (the same with the near-perfect
    /// estimates of earlier versions).
    #[arg(long, default_value = "dataset")]
    detector: String,
    /// The evidence model: `depth`, `rgb`, `learned` (the shipped doubt classifier of the
    /// mode, on the mode's model's likelihood), `learned:FILE`, `embedding` (the same
    /// doubt with the shipped autoencoder's embedding likelihood), `embedding:FILE`,
    /// `embedding-codebook[:FILE]` (that likelihood read from a codebook of the views of
    /// an 80 × 12 rotation grid, as PoseRBPF reads it; the PoseRBPF baselines read the
    /// codebook under either) (default: the mode's).
    #[arg(long)]
    evidence: Option<String>,
    /// The side of the crops the image evidence renders and compares, pixels (default
    /// 64).
    #[arg(long)]
    crop_px: Option<u32>,
    /// The evidence models' parameters, a TOML file (`[depth]`, `[rgb]`: σ of the
    /// likelihood, tolerances, weights; `beliefscope config --evidence` prints them all).
    /// The learned doubt reads its likelihood from the mode's section (the embedding's
    /// likelihood has its own σ: `support_sigma` is refused with it).
    #[arg(long, value_name = "FILE.toml")]
    evidence_config: Option<PathBuf>,
    /// Comma-separated trackers to run side by side: the rules of `beliefscope rules`
    /// (candidate rotations uniform, as ch. 3.5; `RULE+codebook`, e.g. `chpf+codebook`,
    /// draws them from the template codebook on RGB-D image sequences), on image
    /// sequences `rbpf` / `rbpf++` (the PoseRBPF-style baselines), and on
    /// articulated sequences (`builtin:lumber/<setup>/<motion>`, LUMBER folders) `dnbp`
    /// and `wager` [default: `run` every rule, `view` chpf,srl,augmcl; on articulated
    /// sequences dnbp,wager].
    #[arg(long)]
    tracker: Option<String>,
    /// Tracker config file (TOML); its rule section applies when its rule is in --tracker.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of particles (overrides the config; per node for articulated trackers).
    #[arg(long)]
    particles: Option<usize>,
    /// Resampling scheme (overrides the config).
    #[arg(long)]
    resampling: Option<String>,
    /// The run's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of frames (analytic sequences: generated; the others: the first N).
    #[arg(long)]
    frames: Option<usize>,
    /// The learned pairwise potentials of the articulated trackers (`dnbp`, `wager`):
    /// read from this JSON file, or learnt from `builtin:lumber-train` and written there
    /// when it is absent or of another --point or robot (default
    /// `potentials/lumber-train.json`, for joints `potentials/lumber-train-joint.json`;
    /// with --robot R.urdf `potentials/R-lumber-train.json` and
    /// `potentials/R-lumber-train-joint.json`).
    #[arg(long)]
    potentials: Option<PathBuf>,
    /// The point of each link the articulated trackers track and are measured at:
    /// `centre` (the middle of its geometry) or `joint` (its joint location, the link
    /// frame's origin, where chapter 5 measures).
    #[arg(long, default_value = "centre")]
    point: LinkPoint,
    /// The articulated robot, a URDF file (meshes found beside it; default the built-in
    /// humanoid): the built-in `builtin:lumber/…` sequences are generated with it, its
    /// potentials learnt from `builtin:lumber-train` generated with it (cached by default
    /// in `potentials/R-lumber-train.json` for `R.urdf`), and its links tracked.
    #[arg(long, value_name = "FILE.urdf")]
    robot: Option<PathBuf>,
    /// The articulated trackers' unary: `shape` (a sphere of the link's size with its
    /// learned shape cue), `learned` (the shipped three-head network of §5.3 for the
    /// built-in humanoid, at --point's point) or `learned:FILE` (weights made by `train
    /// --kind dnbp-unary`).
    #[arg(long, default_value = "shape")]
    unary: String,
    /// Where the learned models' networks run: `cpu` (burn's CPU backend) or `wgpu`
    /// (burn's wgpu backend on the adapter wgpu picks; a build with the `learn-wgpu`
    /// feature).
    #[arg(long, default_value = "cpu")]
    network_device: NetworkDevice,
    /// Read the whole run from a TOML spec (as `run --write-spec` writes it, and a sweep's
    /// jobs hold it) instead of the flags above.
    #[arg(long, value_name = "FILE.toml", conflicts_with_all = [
        "sequence", "object", "models", "mode", "detector", "evidence", "crop_px",
        "evidence_config", "tracker", "config", "particles", "resampling", "seed", "frames",
        "potentials", "point", "robot", "unary", "network_device",
    ])]
    spec: Option<PathBuf>,
}

/// What a command uses when a flag is not given.
pub(crate) struct SpecDefaults {
    /// The sequence.
    pub(crate) sequence: &'static str,
    /// The trackers on object sequences (`None`: every rule).
    pub(crate) trackers: Option<&'static str>,
}

impl SpecArgs {
    /// The run these flags describe (warnings about flags that have no effect are printed
    /// to `warn`).
    pub(crate) fn to_spec(
        &self,
        defaults: &SpecDefaults,
        warn: &mut impl Write,
    ) -> Result<RunSpec> {
        if let Some(path) = &self.spec {
            return Ok(RunSpec::load(path)?);
        }
        let sequence = self
            .sequence
            .clone()
            .unwrap_or_else(|| defaults.sequence.to_string());
        let tracker_names = match (&self.tracker, defaults.trackers) {
            (Some(t), _) => t.clone(),
            (None, Some(t)) if !beliefscope::run::articulated_sequence(&sequence) => t.to_string(),
            (None, _) => default_trackers(&sequence).to_string(),
        };
        let config = match &self.config {
            Some(path) => Some(TrackerConfig::load(path)?),
            None => None,
        };
        if let (Some(c), Some(path)) = (&config, &self.config) {
            let rule = c.rule.name();
            let names: Vec<&str> = tracker_names.split(',').map(str::trim).collect();
            if !names.contains(&rule) {
                writeln!(
                    warn,
                    "warning: {} sets rule `{rule}`, which --tracker ({tracker_names}) does not run; only its other settings apply",
                    path.display()
                )?;
            }
        }
        let resampling = match &self.resampling {
            Some(name) => Some(
                ResamplingScheme::ALL
                    .into_iter()
                    .find(|s| s.name() == name)
                    .with_context(|| {
                        format!(
                            "unknown resampling scheme `{name}`; known: {}",
                            ResamplingScheme::ALL.map(|s| s.name()).join(", ")
                        )
                    })?,
            ),
            None => None,
        };
        let options = TrackerOptions {
            config,
            particles: self.particles,
            resampling,
        };
        let spec = RunSpec {
            sequence,
            object: self.object.clone(),
            models: self.models.clone(),
            mode: Mode::parse(&self.mode)?,
            detector: DetectorSource::parse(&self.detector)?,
            evidence: self
                .evidence
                .as_deref()
                .map(EvidenceChoice::parse)
                .transpose()?,
            crop_px: self.crop_px,
            evidence_config: match &self.evidence_config {
                Some(path) => EvidenceConfig::load(path)?,
                None => EvidenceConfig::default(),
            },
            trackers: TrackerSpec::from_names(&tracker_names, &options)?,
            seed: self.seed,
            frames: self.frames,
            potentials: self.potentials.clone(),
            point: self.point,
            robot: self.robot.clone(),
            unary: UnaryChoice::parse(&self.unary)?,
            network_device: self.network_device,
        };
        if spec.network_device != NetworkDevice::default() && !spec.uses_networks() {
            writeln!(
                warn,
                "warning: --network-device {} has no effect: this run has no learned model (--evidence learned|embedding|embedding-codebook, --unary learned)",
                spec.network_device
            )?;
        }
        Ok(spec)
    }
}

/// Set when the user asked the run to stop (Ctrl-C, SIGTERM).
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// True once the user asked the run to stop.
pub(crate) fn interrupted() -> bool {
    INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
}

/// Parses the command line and runs it; errors are printed with their causes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // Ctrl-C (and SIGTERM) ends a run after the current frame, with its recording flushed
    // and its metrics written; a second one ends the process at once.
    let _ = ctrlc::set_handler(|| {
        if INTERRUPTED.swap(true, std::sync::atomic::Ordering::SeqCst) {
            std::process::exit(130);
        }
    });
    let mut out = std::io::stdout().lock();
    let result = match cli.command {
        Command::Run(args) => run::run(&args, &mut out),
        Command::Eval(args) => eval::eval(&args, &mut out),
        Command::Sweep(args) => sweep::sweep(&args, &mut out),
        Command::View(args) => view::view(&args),
        Command::Snapshot(args) => view::snapshot_png(&args, &mut out),
        Command::Rules => write!(out, "{}", rules_text()).map_err(Into::into),
        Command::Bench {
            json,
            seconds,
            long_sequence: false,
            ..
        } => bench::run(json, seconds, &mut out),
        Command::Bench {
            json,
            long_sequence: true,
            frames,
            ..
        } => bench::long_sequence(json, frames, &mut out),
        Command::Synth(args) => synth::synth(&args, &mut out),
        Command::Train(args) => train::train(&args, &mut out),
        Command::Label(args) => label::label(&args, &mut out),
        Command::Config { evidence: true, .. } => {
            write!(out, "{}", EvidenceConfig::default().to_toml()).map_err(Into::into)
        }
        Command::Config { tracker, .. } => RuleConfig::default_for(&tracker)
            .with_context(|| format!("unknown rule `{tracker}`; `beliefscope rules` lists them"))
            .and_then(|rule| {
                write!(out, "{}", TrackerConfig::with_rule(rule).to_toml()).map_err(Into::into)
            }),
    };
    let result = result.and_then(|()| out.flush().map_err(Into::into));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`beliefscope run | head`) is the reader's choice, not an error.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error with its causes, each said once: the library's errors already name their
/// causes in their own text, so a cause whose text is in what was said is left out.
fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(part.trim()) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

fn rules_text() -> String {
    let mut out = String::new();
    for rule in RuleConfig::all_defaults() {
        out.push_str(&format!("{}\n    {}\n", rule.name(), rule.summary()));
        let params = rule.parameters();
        if params.is_empty() {
            out.push_str("    (no parameters)\n");
        }
        for (key, value) in params {
            out.push_str(&format!("    {key} = {value}\n"));
        }
    }
    out
}
