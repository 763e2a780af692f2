//! `beliefscope view` (the interactive debugger in a window) and `beliefscope snapshot`
//! (its views for one frame, rendered offscreen to a PNG). Both open the same
//! [`RunSpec`] as `run` does for the same flags, or a sweep job's (`--job`).

use std::io::Write;
use std::path::PathBuf;

#[cfg(feature = "app")]
use anyhow::Context;
use anyhow::{Result, bail};
use beliefscope::run::RunSpec;

use super::{SpecArgs, SpecDefaults};

/// The debugger's defaults: CH-PF, SRL and AugMCL on the occluded mug.
const DEFAULTS: SpecDefaults = SpecDefaults {
    sequence: "builtin:occluded-mug",
    trackers: Some("chpf,srl,augmcl"),
};

/// What the debugger opens.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct ViewArgs {
    #[command(flatten)]
    spec: SpecArgs,
    /// Open a sweep job's run (`DIR/jobs/NNNNNN.json`) at its worst frame, instead of the
    /// run the flags describe.
    #[arg(long, value_name = "JOB.json", conflicts_with_all = [
        "sequence", "object", "models", "mode", "detector", "evidence", "crop_px",
        "evidence_config", "tracker", "config", "particles", "resampling", "seed", "frames",
        "potentials", "point", "robot", "unary", "network_device", "spec",
    ])]
    job: Option<PathBuf>,
}

impl ViewArgs {
    /// The run to open and the frame to open it at (a job's worst frame, else 0).
    fn resolve(&self) -> Result<(RunSpec, Option<usize>)> {
        if let Some(path) = &self.job {
            let job = beliefscope::sweep::JobResult::load(path)?;
            let worst = job.worst_frame().map(|(frame, _)| frame);
            return Ok((job.run, worst));
        }
        Ok((self.spec.to_spec(&DEFAULTS, &mut std::io::stderr())?, None))
    }
}

/// `beliefscope snapshot`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SnapshotArgs {
    #[command(flatten)]
    view: ViewArgs,
    /// The frame to show (the trackers are run up to it) [default: 0, or a job's worst
    /// frame].
    #[arg(long)]
    frame: Option<usize>,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// What to render: main, timeline, image, 3d, plots, rules or inspector (on an
    /// articulated sequence, the whole articulated view).
    #[arg(long, default_value = "main")]
    panel: String,
    /// On an articulated sequence: the link selected (default `left_elbow`, or the first
    /// link of a robot without one).
    #[arg(long)]
    link: Option<String>,
    /// Width, points.
    #[arg(long, default_value_t = 1400.0)]
    width: f32,
    /// Height, points.
    #[arg(long, default_value_t = 900.0)]
    height: f32,
    /// Also write the debugger's reports up to the frame as JSON (the same form as `run
    /// --reports`).
    #[arg(long)]
    reports: Option<PathBuf>,
}

#[cfg(not(feature = "app"))]
pub(crate) fn view(args: &ViewArgs) -> Result<()> {
    args.resolve()?;
    bail!(
        "this build has no debugger (it was built without the `app` feature); `beliefscope run --save` records a run for the Rerun viewer"
    )
}

#[cfg(not(feature = "app"))]
pub(crate) fn snapshot_png(args: &SnapshotArgs, _out: &mut impl Write) -> Result<()> {
    args.view.resolve()?;
    bail!("this build has no debugger to render (it was built without the `app` feature)")
}

/// True where a window can open: a display to draw on.
#[cfg(feature = "app")]
pub(crate) fn has_display() -> bool {
    if cfg!(target_os = "linux") {
        ["DISPLAY", "WAYLAND_DISPLAY"]
            .iter()
            .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
    } else {
        true
    }
}

/// The window's close condition: Ctrl-C or SIGTERM arrived. The first time it is asked
/// the window is up, which it says on standard error.
#[cfg(feature = "app")]
pub(crate) fn close_on_signal() -> beliefscope::app::CloseWhen {
    let announced = std::sync::atomic::AtomicBool::new(false);
    std::sync::Arc::new(move || {
        if !announced.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!("beliefscope view: the window is open (close it, or Ctrl-C)");
        }
        super::interrupted()
    })
}

#[cfg(feature = "app")]
pub(crate) fn view(args: &ViewArgs) -> Result<()> {
    use beliefscope::app::articulated::{BpApp, BpAppSetup, run_articulated};
    let (spec, start) = args.resolve()?;
    if !has_display() {
        bail!(
            "no display to open the debugger on (DISPLAY is not set): `beliefscope snapshot --out FILE.png` renders its views offscreen, `beliefscope run --save` records the run for the Rerun viewer"
        );
    }
    if spec.is_articulated() {
        return run_articulated(
            move |repaint| {
                let mut app = BpApp::new(BpAppSetup { spec, model: None }, repaint)?;
                app.go_to(start.unwrap_or(0));
                Ok(app)
            },
            Some(close_on_signal()),
        )
        .map_err(anyhow::Error::msg)
        .context("beliefscope view");
    }
    beliefscope::app::run_native(spec, start.unwrap_or(0), Some(close_on_signal()))
        .context("beliefscope view")
}

#[cfg(feature = "app")]
pub(crate) fn snapshot_png(args: &SnapshotArgs, out: &mut impl Write) -> Result<()> {
    use beliefscope::app::articulated::{BpApp, BpAppSetup, articulated_snapshot};
    use beliefscope::app::{Panel, app_at, snapshot};
    let (spec, worst) = args.view.resolve()?;
    let frame = args.frame.or(worst).unwrap_or(0);
    let size = [args.width, args.height];
    let (w, h, rgba) = if spec.is_articulated() {
        let app =
            BpApp::new(BpAppSetup { spec, model: None }, || {}).map_err(anyhow::Error::msg)?;
        if args.reports.is_some() {
            bail!("--reports is for 6D runs; `run --reports` writes an articulated run's");
        }
        articulated_snapshot(app, frame, args.link.as_deref(), size)
            .map_err(anyhow::Error::msg)
            .context("beliefscope snapshot")?
    } else {
        let panel = Panel::parse(&args.panel).with_context(|| {
            format!(
                "--panel `{}`: expected main, timeline, image, 3d, plots, rules or inspector",
                args.panel
            )
        })?;
        let app = app_at(&spec, frame)?;
        if let Some(path) = &args.reports {
            let reports: Vec<Vec<&beliefscope::StepReport>> = (0..app.tracker_names().len())
                .map(|t| app.records(t).iter().map(|r| &r.report).collect())
                .collect();
            let json = serde_json::to_string(&reports).context("serialising the reports")?;
            std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
            writeln!(out, "wrote {}", path.display())?;
        }
        snapshot(app, panel, size)?
    };
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    encoder.set_color(png::ColorType::Rgba);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .with_context(|| format!("writing {}", args.out.display()))?;
    writer
        .write_image_data(&rgba)
        .with_context(|| format!("writing {}", args.out.display()))?;
    writer
        .finish()
        .with_context(|| format!("writing {}", args.out.display()))?;
    writeln!(out, "wrote {} ({w}×{h}, frame {frame})", args.out.display())?;
    Ok(())
}
