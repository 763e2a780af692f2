//! `beliefscope run`: one run through the library's loop, with the observers the flags ask
//! for (metrics, reports, a recording, a progress bar), and a summary per tracker.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use beliefscope::StepReport;
use beliefscope::bp::BpReport;
use beliefscope::eval::first_sustained;
use beliefscope::run::{
    AnyRun, BpMetrics, FrameProgress, LinkMetrics, ObjectMetrics, Observer, Reports, Run, RunError,
    RunStatus, TrackerMetrics, fraction_below,
};
use serde::Serialize;

use super::{SpecArgs, SpecDefaults};

/// `run`'s defaults: every rule on the analytic flip.
const DEFAULTS: SpecDefaults = SpecDefaults {
    sequence: "analytic:flip",
    trackers: None,
};

#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    spec: SpecArgs,
    /// Write per-frame ADD, ADD-S, rates, ESS, timings and the AUCs as JSON (with several
    /// trackers, one file each, named FILE-TRACKER.json; articulated runs: per-link
    /// errors and α/β/γ).
    #[arg(long)]
    metrics: Option<PathBuf>,
    /// Write every tracker's per-frame reports as JSON to this file.
    #[arg(long)]
    reports: Option<PathBuf>,
    /// Write the run's spec as TOML (`--spec FILE` runs it again, `view --spec FILE`
    /// opens it in the debugger).
    #[arg(long, value_name = "FILE.toml")]
    write_spec: Option<PathBuf>,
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
    /// Serve the recording over gRPC for viewers to connect to (`rerun --connect
    /// rerun+http://127.0.0.1:9876/proxy`), on this machine only unless --bind says
    /// otherwise.
    #[arg(long, conflicts_with = "save")]
    serve: bool,
    /// The address --serve listens on. The server has no authentication and the recording
    /// holds the camera's images: another address than loopback is warned about.
    #[arg(
        long,
        requires = "serve",
        default_value = "127.0.0.1",
        value_name = "ADDR"
    )]
    bind: std::net::IpAddr,
    /// The port --serve listens on.
    #[arg(long, requires = "serve", default_value_t = 9876)]
    port: u16,
    /// Put the frames' RGB and depth images in the recording (`--record-images false`
    /// for small files: particles, estimates and plots only).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    record_images: bool,
    /// Also record each tracker's best particle's rendered depth and its
    /// support/doubt/ambiguity image (on by default; `--explain false` to skip).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    explain: bool,
}

/// Where a recording goes, if the flags ask for one.
#[cfg(feature = "record")]
fn record_target(args: &RunArgs, name: &str) -> Option<beliefscope::record::RecordTarget> {
    use beliefscope::record::RecordTarget;
    if args.spawn {
        return Some(RecordTarget::Spawn);
    }
    if args.serve {
        return Some(RecordTarget::Serve {
            bind: args.bind,
            port: args.port,
        });
    }
    if let Some(url) = &args.connect {
        return Some(RecordTarget::Connect(
            (!url.is_empty()).then(|| url.clone()),
        ));
    }
    let path = args.save.as_ref()?;
    if !path.is_empty() {
        return Some(RecordTarget::Save(PathBuf::from(path)));
    }
    Some(RecordTarget::Save(
        PathBuf::from("recordings").join(format!("{name}.rrd")),
    ))
}

/// The recording's name: sequence, object, trackers and seed, safe as a file name.
#[cfg(feature = "record")]
fn recording_name(spec: &beliefscope::run::RunSpec, object: &str) -> String {
    let sequence = spec
        .sequence
        .strip_prefix("builtin:")
        .unwrap_or(&spec.sequence)
        .trim_end_matches(['/', '\\'])
        .rsplit(['/', '\\'])
        .next()
        .unwrap_or("sequence")
        .to_string();
    let trackers: Vec<&str> = spec.trackers.iter().map(|t| t.name()).collect();
    let name = format!("{sequence}-{object}-{}-s{}", trackers.join("-"), spec.seed);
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

/// Opens the recorder the flags ask for (creating the folder of a file) and says where it
/// goes.
#[cfg(feature = "record")]
fn open_recorder(
    args: &RunArgs,
    name: &str,
    out: &mut impl Write,
) -> Result<Option<beliefscope::record::Recorder>> {
    let Some(target) = record_target(args, name) else {
        return Ok(None);
    };
    if let beliefscope::record::RecordTarget::Save(path) = &target
        && let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if let Some(warning) = target.exposure_warning() {
        eprintln!("warning: {warning}");
    }
    let recorder =
        beliefscope::record::Recorder::open(&target, name)?.with_images(args.record_images);
    writeln!(out, "recording to {}", recorder.target())?;
    Ok(Some(recorder))
}

#[cfg(not(feature = "record"))]
fn refuse_recording(args: &RunArgs) -> Result<()> {
    if args.save.is_some() || args.spawn || args.connect.is_some() || args.serve {
        bail!(
            "this build has no Rerun recordings (it was built without the `record` feature): drop --save/--spawn/--connect/--serve, or build with the default features"
        );
    }
    Ok(())
}

/// `beliefscope run`.
pub(crate) fn run(args: &RunArgs, out: &mut impl Write) -> Result<()> {
    let spec = args.spec.to_spec(&DEFAULTS, &mut std::io::stderr())?;
    #[cfg(not(feature = "record"))]
    refuse_recording(args)?;
    if let Some(path) = &args.write_spec {
        spec.save(path)?;
        writeln!(out, "wrote {}", path.display())?;
    }
    match spec.open()? {
        AnyRun::Object(run) => run_object(args, run, out),
        AnyRun::Robot(run) => run_robot(args, run, out),
    }
}

/// Writes `value` as JSON to `path`.
fn write_json(
    path: &Path,
    value: &impl Serialize,
    pretty: bool,
    out: &mut impl Write,
) -> Result<()> {
    let json = if pretty {
        serde_json::to_string_pretty(value)
    } else {
        serde_json::to_string(value)
    }
    .context("serialising")?;
    std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    writeln!(out, "wrote {}", path.display())?;
    Ok(())
}

/// `FILE` for one tracker, `FILE-TRACKER.json` for each of several.
fn metrics_path(base: &Path, tracker: &str, several: bool) -> PathBuf {
    if !several {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "metrics".into());
    base.with_file_name(format!("{stem}-{tracker}.json"))
}

/// What is written whatever happened: the metrics and reports so far, the recording
/// flushed; then the run's error or interruption, if any.
fn finish(status: Result<RunStatus, RunError>, frames: usize, out: &mut impl Write) -> Result<()> {
    match status {
        Ok(RunStatus::Reached) => Ok(()),
        Ok(RunStatus::Stopped { at }) => {
            writeln!(
                out,
                "interrupted: frames 0..{at} are kept in the recording and the metrics"
            )?;
            bail!("interrupted after {at} of {frames} frames")
        }
        Err(e) => Err(e).context("the run stopped (the frames done so far are written)"),
    }
}

fn run_object(args: &RunArgs, mut run: Run<StepReport>, out: &mut impl Write) -> Result<()> {
    for note in run.notes() {
        eprintln!("warning: {note}");
    }
    let spec = run.info().spec.clone();
    let object = run.subject().object.clone();
    let analytic = spec.sequence.starts_with("analytic:");
    if analytic {
        writeln!(
            out,
            "sequence {} ({} frames, object {object}), seed {}",
            spec.sequence,
            run.len(),
            spec.seed
        )?;
    } else {
        writeln!(
            out,
            "sequence {} ({} frames), object {object}, mode {}, seed {}",
            spec.sequence,
            run.len(),
            spec.mode.name(),
            spec.seed
        )?;
    }
    let mut metrics = ObjectMetrics::new(run.info(), &object);
    let mut reports = Reports::new(run.info().trackers.len());
    let mut bar = FrameProgress::new(run.len(), true);
    let mut observers: Vec<&mut dyn Observer<StepReport>> = vec![&mut metrics, &mut bar];
    if args.reports.is_some() {
        observers.push(&mut reports);
    }
    #[cfg(feature = "record")]
    let mut recorder = open_recorder(args, &recording_name(&spec, &object), out)?
        .map(|r| beliefscope::record::RunRecorder::for_object(r, &run, args.explain));
    #[cfg(feature = "record")]
    if let Some(r) = recorder.as_mut() {
        observers.push(r);
    }
    run.set_stop(super::interrupted);
    let status = run.run_all(&mut observers);
    drop(observers);
    bar.finish();
    let all = metrics.finish();
    if analytic {
        print_analytic(&all, out)?;
    } else {
        print_object(&all, out)?;
    }
    write_outputs(args, &all, reports.reports(), out)?;
    #[cfg(feature = "record")]
    if let Some(r) = &recorder {
        r.recorder().flush()?;
        writeln!(out, "wrote the recording to {}", r.recorder().target())?;
    }
    finish(status, run.len(), out)
}

fn write_outputs<R: Serialize>(
    args: &RunArgs,
    metrics: &[impl Serialize + HasTracker],
    reports: &[Vec<R>],
    out: &mut impl Write,
) -> Result<()> {
    if let Some(base) = &args.metrics {
        for m in metrics {
            write_json(
                &metrics_path(base, m.tracker(), metrics.len() > 1),
                m,
                true,
                out,
            )?;
        }
    }
    if let Some(path) = &args.reports {
        write_json(path, &reports, false, out)?;
    }
    Ok(())
}

/// A metrics file's tracker, for its file name.
trait HasTracker {
    fn tracker(&self) -> &str;
}

impl HasTracker for TrackerMetrics {
    fn tracker(&self) -> &str {
        &self.tracker
    }
}

impl HasTracker for BpMetrics {
    fn tracker(&self) -> &str {
        &self.tracker
    }
}

fn print_analytic(all: &[TrackerMetrics], out: &mut impl Write) -> Result<()> {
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
    for m in all {
        // Each error as the run measured it (f32), compared as `PoseError::within` does.
        let errors: Vec<(f32, f32)> = m
            .frames
            .iter()
            .filter_map(|f| Some((f.translation_error_m? as f32, f.rotation_error_rad? as f32)))
            .collect();
        let ok: Vec<bool> = errors.iter().map(|&(t, r)| t <= 0.02 && r <= 0.3).collect();
        let recovered =
            first_sustained(&ok, 5).map_or_else(|| "never".to_string(), |f| f.to_string());
        let last = errors.last();
        let n = m.frames.len().max(1) as f64;
        writeln!(
            out,
            "{:<8} {:>9} {:>10.1} {:>10.2} {:>9.1} {:>9.3} {:>8.1} {:>10.0}",
            m.tracker,
            recovered,
            last.map_or(f32::NAN, |e| e.1.to_degrees()),
            last.map_or(f32::NAN, |e| e.0 * 100.0),
            errors
                .iter()
                .map(|e| f64::from(e.1.to_degrees()))
                .sum::<f64>()
                / n,
            m.mean_rate(),
            m.mean_ess(),
            m.mean_step_ms() * 1e3,
        )?;
    }
    writeln!(
        out,
        "recovered: first frame from which the estimate stays within 2 cm and 0.3 rad of the truth for 5 frames"
    )?;
    Ok(())
}

fn print_object(all: &[TrackerMetrics], out: &mut impl Write) -> Result<()> {
    // The name column fits the longest name (`chpf+codebook`).
    let w = all
        .iter()
        .map(|m| m.tracker.len())
        .max()
        .unwrap_or(0)
        .max(8);
    writeln!(
        out,
        "{:<w$} {:>8} {:>10} {:>9} {:>8} {:>8}",
        "tracker", "auc_add", "auc_add_s", "mean_rate", "mean_ess", "step_ms"
    )?;
    for m in all {
        writeln!(
            out,
            "{:<w$} {:>8.3} {:>10.3} {:>9.3} {:>8.1} {:>8.1}",
            m.tracker,
            m.auc_add,
            m.auc_add_s,
            m.mean_rate(),
            m.mean_ess(),
            m.mean_step_ms(),
        )?;
    }
    Ok(())
}

fn run_robot(args: &RunArgs, mut run: Run<BpReport>, out: &mut impl Write) -> Result<()> {
    for note in run.notes() {
        writeln!(out, "{note}")?;
    }
    let spec = run.info().spec.clone();
    let links: Vec<String> = run
        .subject()
        .link_names()
        .into_iter()
        .map(String::from)
        .collect();
    let n_links = links.len();
    let mut metrics = LinkMetrics::new(run.info(), links);
    let mut reports = Reports::new(run.info().trackers.len());
    let mut bar = FrameProgress::new(run.len(), true);
    let mut observers: Vec<&mut dyn Observer<BpReport>> = vec![&mut metrics, &mut bar];
    if args.reports.is_some() {
        observers.push(&mut reports);
    }
    #[cfg(feature = "record")]
    let robot_name = match spec.robot {
        Some(_) => run.subject().name.clone(),
        None => "humanoid".to_string(),
    };
    #[cfg(feature = "record")]
    let mut recorder = open_recorder(args, &recording_name(&spec, &robot_name), out)?
        .map(|r| beliefscope::record::RunRecorder::for_robot(r, &run));
    #[cfg(feature = "record")]
    if let Some(r) = recorder.as_mut() {
        observers.push(r);
    }
    run.set_stop(super::interrupted);
    let status = run.run_all(&mut observers);
    drop(observers);
    bar.finish();
    #[cfg(feature = "record")]
    if let Some(r) = &recorder {
        // The recording is flushed whatever happened: the frames done so far stay
        // readable.
        r.recorder().flush()?;
        writeln!(out, "wrote the recording to {}", r.recorder().target())?;
    }
    let all = metrics.finish();
    let mut particles: Vec<String> = spec
        .trackers
        .iter()
        .map(|t| t.particles().to_string())
        .collect();
    particles.dedup();
    writeln!(
        out,
        "sequence {} ({n_links} links), seed {}, {} particles per node",
        spec.sequence,
        spec.seed,
        particles.join("/")
    )?;
    writeln!(
        out,
        "{:<8} {:>12} {:>10} {:>10} {:>9}",
        "tracker", "mean_err_m", "below_10cm", "below_20cm", "step_ms"
    )?;
    for m in &all {
        let below = fraction_below(&m.errors_m(), &[0.1, 0.2]);
        writeln!(
            out,
            "{:<8} {:>12.3} {:>10.3} {:>10.3} {:>9.1}",
            m.tracker,
            m.mean_error_m,
            below[0],
            below[1],
            m.mean_step_ms()
        )?;
    }
    write_outputs(args, &all, reports.reports(), out)?;
    finish(status, run.len(), out)
}
