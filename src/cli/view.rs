//! `beliefscope view` (the interactive debugger in a window) and `beliefscope snapshot`
//! (its views for one frame, rendered offscreen to a PNG).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use beliefscope::app::{AppOptions, Panel, run_native, snapshot};
use beliefscope::session::Mode;

/// What the app opens (the same names as `run`).
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct ViewArgs {
    /// The sequence: a YCB-Video or BOP scene folder or `builtin:NAME` (see `synth --list`).
    #[arg(long, default_value = "builtin:occluded-mug")]
    sequence: String,
    /// The object to track (default: the sequence's first).
    #[arg(long)]
    object: Option<String>,
    /// Folder of the object models (default: the layout's own).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Comma-separated trackers (the rules of `beliefscope rules`).
    #[arg(long, default_value = "chpf,srl,augmcl")]
    tracker: String,
    /// Tracker config file (TOML); its rule applies to the tracker of that rule.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Particles per tracker (default 200; on an articulated sequence, per node, default
    /// 100).
    #[arg(long)]
    particles: Option<usize>,
    /// The run's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// `rgbd` or `rgb`.
    #[arg(long, default_value = "rgbd")]
    mode: String,
    /// On an articulated sequence: the learned pairwise potentials (learnt from
    /// `builtin:lumber-train` and cached there when absent; default
    /// `potentials/lumber-train.json`).
    #[arg(long)]
    potentials: Option<PathBuf>,
}

impl ViewArgs {
    fn options(&self) -> Result<AppOptions> {
        let trackers: Vec<String> = self
            .tracker
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect();
        if let Some(rbpf) = trackers.iter().find(|t| t.starts_with("rbpf")) {
            bail!(
                "the app runs the particle-filter rules of `beliefscope rules`; `{rbpf}` runs with `beliefscope run`"
            );
        }
        Ok(AppOptions {
            sequence: self.sequence.clone(),
            object: self.object.clone(),
            models: self.models.clone(),
            trackers,
            config: self.config.clone(),
            particles: Some(self.particles.unwrap_or(200)),
            seed: self.seed,
            mode: Mode::parse(&self.mode)?,
        })
    }
}

/// `beliefscope snapshot`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SnapshotArgs {
    #[command(flatten)]
    view: ViewArgs,
    /// The frame to show (the trackers are run up to it).
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// What to render: main, timeline, image, 3d, plots, rules or inspector (on an
    /// articulated sequence, the whole articulated view).
    #[arg(long, default_value = "main")]
    panel: String,
    /// On an articulated sequence: the link selected (default `left_elbow`).
    #[arg(long)]
    link: Option<String>,
    /// Width, points.
    #[arg(long, default_value_t = 1400.0)]
    width: f32,
    /// Height, points.
    #[arg(long, default_value_t = 900.0)]
    height: f32,
}

pub(crate) fn view(args: &ViewArgs) -> Result<()> {
    if super::articulated::wanted(&args.sequence, &args.tracker) {
        // The BP default per node unless asked: the articulated trackers' cost grows as N².
        let particles = args
            .particles
            .unwrap_or(beliefscope::bp::BpParams::default().particles);
        return super::articulated::view(
            &args.sequence,
            &args.tracker,
            particles,
            args.seed,
            args.potentials.as_deref(),
        );
    }
    run_native(args.options()?).context("beliefscope view")
}

pub(crate) fn snapshot_png(args: &SnapshotArgs, out: &mut impl Write) -> Result<()> {
    let view = &args.view;
    let size = [args.width, args.height];
    let (w, h, rgba) = if super::articulated::wanted(&view.sequence, &view.tracker) {
        super::articulated::snapshot(
            &view.sequence,
            &view.tracker,
            view.particles
                .unwrap_or(beliefscope::bp::BpParams::default().particles),
            view.seed,
            view.potentials.as_deref(),
            args.frame,
            args.link.as_deref(),
            size,
        )?
    } else {
        let panel = Panel::parse(&args.panel).with_context(|| {
            format!(
                "--panel `{}`: expected main, timeline, image, 3d, plots, rules or inspector",
                args.panel
            )
        })?;
        snapshot(&view.options()?, args.frame, panel, size)?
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
    writeln!(
        out,
        "wrote {} ({w}×{h}, frame {})",
        args.out.display(),
        args.frame
    )?;
    Ok(())
}
