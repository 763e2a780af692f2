//! Subcommands of the `beliefscope` binary.

mod articulated;
mod bench;
mod eval;
mod plots;
mod real;
mod view;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::eval::{PoseError, first_sustained};
use beliefscope::filter::{GaussianCandidate, GaussianParams, ResamplingScheme, RuleConfig};
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};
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
    /// Run trackers on a sequence and print a summary per tracker.
    Run(Box<RunArgs>),
    /// Run trackers over sequences × modes × seeds in parallel and write `results.csv`
    /// and `table.md` (AUCs per tracker, by occlusion and mode, mean ± std over seeds).
    Eval(Box<eval::EvalArgs>),
    /// Open the interactive debugger: step and scrub through a sequence, watch the
    /// trackers run, inspect particles, edit a rule and re-run from the current frame
    /// (with no arguments: CH-PF, SRL and AugMCL on `builtin:occluded-mug`).
    View(Box<view::ViewArgs>),
    /// Render the debugger's views for one frame offscreen to a PNG (wgpu; works without
    /// a display, e.g. on Mesa's lavapipe).
    Snapshot(Box<view::SnapshotArgs>),
    /// List every reinvigoration rule with its parameters and defaults.
    Rules,
    /// Measure the renderer and the filter bookkeeping on this machine and print the
    /// figures (hypotheses per second, microseconds per step).
    Bench {
        /// Print JSON: `{"render": [{"backend", "crop", "particles", "triangles",
        /// "hypotheses_per_s"}, …], "filter": [{"rule", "particles", "bookkeeping_us"}, …],
        /// "track": [{"tracker", "particles", "mode", "fps"}, …]}`.
        #[arg(long)]
        json: bool,
        /// Seconds spent measuring each configuration.
        #[arg(long, default_value_t = 0.5)]
        seconds: f64,
    },
    /// The built-in synthetic sequences (`builtin:NAME` wherever a sequence is taken).
    Synth {
        /// List them with their objects, occluders and lengths.
        #[arg(long)]
        list: bool,
        /// The sequence to write (a name from --list; or `lumber/<setup>/<motion>`,
        /// `lumber-train`, `lumber-test` for humanoid sequences in the LUMBER layout).
        name: Option<String>,
        /// Write it here: `OUT/models/` and `OUT/test/000000/` (BOP) or `OUT/data/0000/`
        /// (YCB-Video).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The layout to write: `bop` or `ycb`.
        #[arg(long, default_value = "bop")]
        format: String,
        /// Replace the first object's built-in mesh with this file (OBJ, PLY in mm, glTF).
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Write only the first N frames.
        #[arg(long)]
        frames: Option<usize>,
    },
    /// Print the default tracker config as TOML (a starting point for --config).
    Config {
        /// Rule whose defaults to fill in.
        #[arg(long, default_value = "chpf")]
        tracker: String,
    },
}

#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// The sequence: a YCB-Video or BOP scene folder, `builtin:NAME` (see `synth --list`),
    /// or `analytic:flip`, `analytic:track`, `analytic:occlusion`.
    #[arg(long, default_value = "analytic:flip")]
    sequence: String,
    /// The object to track (YCB-Video: the model folder name, e.g. `004_sugar_box`;
    /// default: the scene's first object).
    #[arg(long)]
    object: Option<String>,
    /// Folder of the object models (default: `<scene>/../../models`).
    #[arg(long)]
    models: Option<PathBuf>,
    /// `rgbd` (depth evidence, candidates at the measured depth) or `rgb`.
    #[arg(long, default_value = "rgbd")]
    mode: String,
    /// Where boxes and per-frame pose estimates come from on recorded sequences: `dataset`
    /// (its box files; no pose estimates) or `sim` (the simulated detector, seeded by
    /// --seed; replaces the dataset's boxes).
    #[arg(long, default_value = "dataset")]
    detector: String,
    /// Write per-frame ADD, ADD-S, rates, ESS, timings and the AUCs as JSON (real
    /// sequences; with several trackers, one file each, named FILE-TRACKER.json).
    #[arg(long)]
    metrics: Option<PathBuf>,
    /// Comma-separated trackers to run side by side: the rules of `beliefscope rules`, on
    /// image sequences `rbpf` / `rbpf++` (the PoseRBPF-style baselines), and on
    /// articulated sequences (`builtin:lumber/<setup>/<motion>`, LUMBER folders) `dnbp` and
    /// `wager` (the default there).
    #[arg(long, default_value = "chpf,none,fixed,srl,augmcl,anneal,e2e")]
    tracker: String,
    /// Tracker config file (TOML); its rule section applies when its rule is in --tracker.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of particles (overrides the config).
    #[arg(long)]
    particles: Option<usize>,
    /// Resampling scheme (overrides the config).
    #[arg(long)]
    resampling: Option<String>,
    /// The run's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of frames (analytic sequences: generated; real ones: the first N).
    #[arg(long)]
    frames: Option<usize>,
    /// Write every tracker's per-frame reports as JSON to this file.
    #[arg(long)]
    reports: Option<PathBuf>,
    /// Save a Rerun recording (`.rrd`) of every step; without a value it goes to
    /// `recordings/SEQUENCE-OBJECT-TRACKERS-sSEED.rrd`.
    #[arg(long, num_args = 0..=1, default_missing_value = "", value_name = "FILE.rrd")]
    save: Option<String>,
    /// Stream the recording live to a Rerun viewer started for it (`rerun` on PATH).
    #[arg(long, conflicts_with_all = ["save", "connect", "serve"])]
    spawn: bool,
    /// Stream the recording live to a running Rerun viewer (default: the local one).
    #[arg(long, num_args = 0..=1, default_missing_value = "", value_name = "URL", conflicts_with_all = ["save", "serve"])]
    connect: Option<String>,
    /// Serve the recording over gRPC for viewers to connect to (`rerun --connect`).
    #[arg(long, conflicts_with = "save")]
    serve: bool,
    /// Put the frames' RGB and depth images in the recording (`--record-images false`
    /// for small files: particles, estimates and plots only).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    record_images: bool,
    /// No progress bar (set by `eval`, which runs many of these at once).
    #[arg(skip)]
    quiet: bool,
    /// The learned pairwise potentials of the articulated trackers (`dnbp`, `wager`):
    /// read from this JSON file, or learnt from `builtin:lumber-train` and written there
    /// when it is absent (default `potentials/lumber-train.json`).
    #[arg(long)]
    potentials: Option<PathBuf>,
    /// Also record each tracker's best particle's rendered depth and its
    /// support/doubt/ambiguity image (on by default; `--explain false` to skip).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    explain: bool,
}

impl RunArgs {
    /// Where the recording goes, if one was asked for.
    pub(crate) fn record_target(&self, object: &str) -> Option<beliefscope::record::RecordTarget> {
        use beliefscope::record::RecordTarget;
        if self.spawn {
            return Some(RecordTarget::Spawn);
        }
        if self.serve {
            return Some(RecordTarget::Serve);
        }
        if let Some(url) = &self.connect {
            return Some(RecordTarget::Connect(
                (!url.is_empty()).then(|| url.clone()),
            ));
        }
        let path = self.save.as_ref()?;
        if !path.is_empty() {
            return Some(RecordTarget::Save(PathBuf::from(path)));
        }
        Some(RecordTarget::Save(
            PathBuf::from("recordings").join(format!("{}.rrd", self.recording_name(object))),
        ))
    }

    /// The recording's name: sequence, object, trackers and seed, safe as a file name.
    pub(crate) fn recording_name(&self, object: &str) -> String {
        let spec = self
            .sequence
            .strip_prefix("builtin:")
            .unwrap_or(&self.sequence);
        let sequence = spec
            .trim_end_matches(['/', '\\'])
            .rsplit(['/', '\\'])
            .next()
            .unwrap_or("sequence");
        let trackers = self.tracker.replace(',', "-");
        let name = format!("{sequence}-{object}-{trackers}-s{}", self.seed);
        name.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect()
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
        Command::Run(args) => run(&args, &mut out),
        Command::Eval(args) => eval::eval(&args, &mut out),
        Command::View(args) => view::view(&args),
        Command::Snapshot(args) => view::snapshot_png(&args, &mut out),

        Command::Rules => write!(out, "{}", rules_text()).map_err(Into::into),
        Command::Bench { json, seconds } => bench::run(json, seconds, &mut out),
        Command::Synth {
            list,
            name,
            out: dir,
            frames,
            format,
            mesh,
        } => match (list, name, dir) {
            (true, _, _) => real::list_synth(&mut out),
            (false, Some(name), Some(dir)) => {
                real::write_synth(&name, &dir, frames, &format, mesh.as_deref(), &mut out)
            }
            _ => Err(anyhow::anyhow!(
                "nothing to do: `beliefscope synth --list` lists the built-in sequences, `beliefscope synth NAME --out DIR` writes one in the BOP layout, and `beliefscope run --sequence builtin:NAME` runs one"
            )),
        },
        Command::Config { tracker } => RuleConfig::default_for(&tracker)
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
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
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

pub(crate) fn tracker_configs(args: &RunArgs) -> Result<Vec<TrackerConfig>> {
    let base = match &args.config {
        Some(path) => TrackerConfig::load(path)?,
        None => TrackerConfig::default(),
    };
    let mut configs = Vec::new();
    for name in args
        .tracker
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty() && !RBPF_NAMES.contains(s))
    {
        let mut config = base
            .for_rule(name, args.config.is_some())
            .with_context(|| format!("unknown tracker `{name}`; `beliefscope rules` lists them"))?;
        if let Some(n) = args.particles {
            config.particles = n;
        }
        if let Some(scheme) = &args.resampling {
            config.resampling = ResamplingScheme::ALL
                .into_iter()
                .find(|s| s.name() == scheme)
                .with_context(|| format!("unknown resampling scheme `{scheme}`"))?;
        }
        if let Err((key, reason)) = config.validate() {
            bail!("tracker `{name}`: key `{key}` {reason}");
        }
        configs.push(config);
    }
    if configs.is_empty() && rbpf_trackers(args).is_empty() {
        bail!("--tracker names no tracker");
    }
    Ok(configs)
}

/// The PoseRBPF-style baselines: `rbpf` (PoseRBPF) and `rbpf++` (half the particles
/// redrawn from the detection box every frame).
pub(crate) const RBPF_NAMES: [&str; 2] = ["rbpf", "rbpf++"];

/// The PoseRBPF baselines `--tracker` names, with their reinvigorated share.
pub(crate) fn rbpf_trackers(args: &RunArgs) -> Vec<(&'static str, f64)> {
    args.tracker
        .split(',')
        .map(str::trim)
        .filter_map(|s| match s {
            "rbpf" => Some(("rbpf", 0.0)),
            "rbpf++" => Some(("rbpf++", 0.5)),
            _ => None,
        })
        .collect()
}

/// The config's `[rbpf]` parameters with the run's particle count (`--particles`, else the
/// config's `particles`).
pub(crate) fn rbpf_params(args: &RunArgs) -> Result<beliefscope::filter::RbpfParams> {
    let base = match &args.config {
        Some(path) => TrackerConfig::load(path)?,
        None => TrackerConfig {
            particles: beliefscope::filter::RbpfParams::default().particles,
            ..TrackerConfig::default()
        },
    };
    Ok(beliefscope::filter::RbpfParams {
        particles: args.particles.unwrap_or(base.particles),
        ..base.rbpf
    })
}

fn run(args: &RunArgs, out: &mut impl Write) -> Result<()> {
    if articulated::wanted(&args.sequence, &args.tracker) {
        return articulated::run(args, out);
    }
    let Some(name) = args.sequence.strip_prefix("analytic:") else {
        return real::run(args, out);
    };
    let mut params = AnalyticScenarioParams::named(name).with_context(|| {
        format!(
            "unknown analytic sequence `{name}`; known: {}",
            AnalyticScenarioParams::NAMES.join(", ")
        )
    })?;
    if let Some(frames) = args.frames {
        params.frames = frames;
    }
    let scenario = AnalyticScenario::generate(params, args.seed);
    let object = scenario.params.object.clone();
    let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
    let configs = tracker_configs(args)?;
    if !rbpf_trackers(args).is_empty() {
        bail!(
            "the PoseRBPF baselines (rbpf, rbpf++) compare depth templates and need image sequences (builtin:NAME, YCB-Video or BOP), not {}",
            args.sequence
        );
    }

    writeln!(
        out,
        "sequence {} ({} frames, object {object}), seed {}",
        args.sequence,
        scenario.frames.len(),
        args.seed
    )?;
    writeln!(
        out,
        "{:<8} {:>9} {:>10} {:>10} {:>9} {:>9} {:>8} {:>10}",
        "tracker",
        "recovered",
        "final_deg",
        "final_cm",
        "mean_deg",
        "mean_rate",
        "mean_ess",
        "step_us"
    )?;
    let recorder = open_recorder(args, &object, out)?;
    if let (Some(recorder), Some(first)) = (&recorder, scenario.frames.first()) {
        let names: Vec<&str> = configs.iter().map(|c| c.rule.name()).collect();
        let pairs: Vec<(&str, &str)> = names.iter().map(|t| (*t, object.as_str())).collect();
        let mesh = beliefscope::mesh::builtin::by_name(&object).ok();
        let objects: Vec<(&str, &beliefscope::mesh::TriangleMesh)> =
            mesh.iter().map(|m| (object.as_str(), m)).collect();
        recorder.log_scene(&first.camera, &objects, &pairs)?;
    }
    let mut all_reports: Vec<Vec<StepReport>> = Vec::new();
    for (k, config) in configs.into_iter().enumerate() {
        let rule_name = config.rule.name();
        let mut filter = ParticleFilter::new(rule_name, config, &object, model.clone(), args.seed)?;
        if let Some(guess) = scenario.initial_guess {
            filter = filter.with_initial(Box::new(GaussianCandidate {
                mean: guess,
                params: GaussianParams {
                    translation_sigma_m: 0.01,
                    rotation_sigma_rad: 0.1,
                },
            }));
        }
        let mut reports = Vec::with_capacity(scenario.frames.len());
        let mut errors = Vec::with_capacity(scenario.frames.len());
        for frame in &scenario.frames {
            let report = match filter.step(frame) {
                Ok(report) => report,
                Err(e) => {
                    // Keep what was done: the frames so far are written before failing.
                    all_reports.push(reports);
                    write_reports(args, &all_reports, out)?;
                    if let Some(r) = &recorder {
                        r.flush()?;
                    }
                    return Err(e)
                        .with_context(|| format!("tracker `{rule_name}` on {}", args.sequence));
                }
            };
            if let Some(truth) = frame.ground_truth(&object) {
                errors.push(PoseError::between(&report.estimate, truth));
            }
            if let Some(r) = &recorder {
                // Trackers run one after another here: each sets the frame's time again.
                r.log_frame(frame)?;
                r.log_step(&report, &frame.camera, k)?;
            }
            reports.push(report);
        }
        let ok: Vec<bool> = errors.iter().map(|e| e.within(0.02, 0.3)).collect();
        let recovered = first_sustained(&ok, 5)
            .map(|f| f.to_string())
            .unwrap_or_else(|| "never".into());
        let n = reports.len().max(1) as f64;
        let last = errors.last();
        writeln!(
            out,
            "{:<8} {:>9} {:>10.1} {:>10.2} {:>9.1} {:>9.3} {:>8.1} {:>10.0}",
            rule_name,
            recovered,
            last.map_or(f32::NAN, |e| e.rotation_rad.to_degrees()),
            last.map_or(f32::NAN, |e| e.translation_m * 100.0),
            errors
                .iter()
                .map(|e| f64::from(e.rotation_rad.to_degrees()))
                .sum::<f64>()
                / n,
            reports.iter().map(|r| r.plan.rate).sum::<f64>() / n,
            reports.iter().map(|r| r.ess).sum::<f64>() / n,
            reports.iter().map(|r| r.timings.total_us).sum::<f64>() / n,
        )?;
        all_reports.push(reports);
    }
    writeln!(
        out,
        "recovered: first frame from which the estimate stays within 2 cm and 0.3 rad of the truth for 5 frames"
    )?;
    write_reports(args, &all_reports, out)?;
    if let Some(r) = &recorder {
        r.flush()?;
        writeln!(out, "wrote the recording to {}", r.target())?;
    }
    Ok(())
}

/// Opens the recording `args` ask for, if any (creating the folder of a file), named by
/// sequence, `object`, trackers and seed, and says where it goes.
pub(crate) fn open_recorder(
    args: &RunArgs,
    object: &str,
    out: &mut impl Write,
) -> Result<Option<beliefscope::record::Recorder>> {
    let Some(target) = args.record_target(object) else {
        return Ok(None);
    };
    if let beliefscope::record::RecordTarget::Save(path) = &target
        && let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let recorder = beliefscope::record::Recorder::open(&target, &args.recording_name(object))?
        .with_images(args.record_images);
    writeln!(out, "recording to {}", recorder.target())?;
    Ok(Some(recorder))
}

/// Writes the reports of every tracker (one array per tracker) when `--reports` asks.
pub(crate) fn write_reports(
    args: &RunArgs,
    reports: &[Vec<StepReport>],
    out: &mut impl Write,
) -> Result<()> {
    if let Some(path) = &args.reports {
        let json = serde_json::to_string(reports).context("serialising the reports")?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}
