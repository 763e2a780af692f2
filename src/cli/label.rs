//! `beliefscope label`: labels a recorded robot sequence (ch. 4.5) with the library's
//! [`beliefscope::label`]: registers the clicked frame, carries it to every frame with one
//! pipeline (or compares all three), writes the labels in the LUMBER layout and saves the
//! session that replays them.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use beliefscope::dataset::recorded::{ClickFile, RecordedSequence};
use beliefscope::label::{
    LabelParams, LabelRun, LabelSession, Pipeline, label_errors, label_sequence, register_frame,
    write_labels,
};
use beliefscope::robot::Robot;

#[derive(Debug, clap::Args)]
pub(crate) struct LabelArgs {
    /// The recorded sequence folder (`camera.json`, `rgb/`, `depth/`, `joints/`,
    /// `ekf.csv`; `beliefscope synth lumber/<setup>/<motion> --format recorded` writes one).
    sequence: PathBuf,
    /// The clicks of the coarse registration (`{"frame": k, "pairs": [{"model_m": [x, y,
    /// z], "frame_m": [x, y, z]} or {"model_m", "frame_px": [x, y]}, …]}`; default
    /// `SEQUENCE/pairs.json`).
    #[arg(long)]
    pairs: Option<PathBuf>,
    /// A saved session (clicks and parameters) to replay instead of --pairs and the flags
    /// below.
    #[arg(long, conflicts_with_all = ["pairs", "params"])]
    session: Option<PathBuf>,
    /// Parameters as a TOML file (the fields of `LabelParams`: `pipeline`,
    /// `keyframe_interval`, `min_fitness`, `max_rmse_m`, `min_overlay_agreement`, `[icp]`, …).
    #[arg(long)]
    params: Option<PathBuf>,
    /// `icp`, `ekf`, `icp+ekf` (the default), or `all` to compare the three (labels of
    /// each in OUT/<pipeline>/).
    #[arg(long)]
    pipeline: Option<String>,
    /// Frames between keyframes (`icp+ekf`).
    #[arg(long)]
    keyframe_interval: Option<usize>,
    /// Keyframes to reject (comma-separated frame indices), as a labeller does who sees
    /// the overlay go wrong.
    #[arg(long, value_delimiter = ',')]
    reject: Vec<usize>,
    /// Keyframes to keep although an automatic check failed.
    #[arg(long, value_delimiter = ',')]
    accept: Vec<usize>,
    /// The robot's URDF (default: the built-in humanoid), as for `run --robot`.
    #[arg(long = "robot", visible_alias = "urdf", value_name = "FILE.urdf")]
    urdf: Option<PathBuf>,
    /// Plot each pipeline's per-frame label error against `truth.csv` into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Open the labelling view instead: click pairs on the frame, register, run the
    /// pipeline, reject or keep keyframes on the overlay, write the labels into --out.
    #[arg(long)]
    view: bool,
    /// Write the labels here (LUMBER layout plus `boxes/`), with `session.json` (the
    /// session, for --session) and `report.json` (registration, keyframes, ICP residuals).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn read_session(args: &LabelArgs) -> Result<LabelSession> {
    if let Some(path) = &args.session {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        return serde_json::from_str(&text)
            .with_context(|| format!("{}: not a labelling session", path.display()));
    }
    let pairs = args
        .pairs
        .clone()
        .unwrap_or_else(|| args.sequence.join("pairs.json"));
    let text = std::fs::read_to_string(&pairs)
        .with_context(|| format!("cannot read {}", pairs.display()))?;
    let clicks: ClickFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a clicks file", pairs.display()))?;
    let mut params = match &args.params {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", path.display()))?
        }
        None => LabelParams::default(),
    };
    if let Some(k) = args.keyframe_interval {
        params.keyframe_interval = k;
    }
    params.rejected_keyframes.extend(&args.reject);
    params.accepted_keyframes.extend(&args.accept);
    Ok(LabelSession { clicks, params })
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// `beliefscope label`.
pub(crate) fn label(args: &LabelArgs, out: &mut impl Write) -> Result<()> {
    let robot = Robot::from_urdf_or_humanoid(args.urdf.as_deref())?;
    let seq = RecordedSequence::open(&args.sequence)?;
    let mut session = read_session(args)?;
    let pipelines = match args.pipeline.as_deref() {
        None => vec![session.params.pipeline],
        Some("all") => Pipeline::ALL.to_vec(),
        Some(name) => vec![Pipeline::from_name(name).with_context(|| {
            format!("unknown pipeline `{name}`: expected icp, ekf, icp+ekf or all")
        })?],
    };
    if pipelines.len() > 1 && args.session.is_some() {
        bail!("--pipeline all compares the three pipelines; a session replays one");
    }
    if args.view {
        return view(seq, robot, session, args.out.clone());
    }
    let registration = register_frame(&seq, &robot, &session.clicks, &session.params)?;
    writeln!(
        out,
        "registered frame {} of {} ({} frames): {} clicks, ICP {} iterations (converged {}), rmse {:.1} mm, fitness {:.2}",
        registration.frame,
        seq.dir().display(),
        seq.len(),
        session.clicks.pairs.len(),
        registration.icp.iterations,
        registration.icp.converged,
        registration.icp.rmse_m * 1e3,
        registration.icp.fitness
    )?;
    let truth = seq.truth()?;
    let joints: Vec<Vec<f32>> = match &truth {
        Some(_) => (0..seq.len())
            .map(|k| seq.joints(k, &robot))
            .collect::<Result<_, _>>()?,
        None => Vec::new(),
    };
    if truth.is_some() {
        writeln!(
            out,
            "{:<9} {:>9} {:>9} {:>9} {:>10}  (link joint locations against truth.csv)",
            "pipeline", "mean_cm", "p95_cm", "max_cm", "jitter_mm"
        )?;
    }
    let mut curves: Vec<(String, Vec<f64>)> = Vec::new();
    for &pipeline in &pipelines {
        session.params.pipeline = pipeline;
        let run = label_sequence(&seq, &robot, &registration, &session.params)?;
        report_keyframes(&run, out)?;
        if let Some(truth) = &truth {
            let e = label_errors(&robot, &joints, &run.camera_from_base, truth)?;
            writeln!(
                out,
                "{:<9} {:>9.2} {:>9.2} {:>9.2} {:>10.2}",
                pipeline.name(),
                e.mean_m * 100.0,
                e.p95_m * 100.0,
                e.max_m * 100.0,
                e.jitter_m * 1000.0
            )?;
            curves.push((
                pipeline.name().to_string(),
                e.per_frame_m
                    .iter()
                    .map(|&m| f64::from(m) * 100.0)
                    .collect(),
            ));
        }
        if let Some(dir) = &args.out {
            let dir = if pipelines.len() > 1 {
                dir.join(pipeline.name())
            } else {
                dir.clone()
            };
            let written = write_labels(&dir, &seq, &robot, &run)?;
            write_json(&dir.join("session.json"), &session)?;
            write_json(&dir.join("report.json"), &run)?;
            writeln!(
                out,
                "wrote the {} labels of {written} frames to {} (session.json replays them)",
                pipeline.name(),
                dir.display()
            )?;
        }
    }
    if let Some(path) = &args.plot {
        if truth.is_none() {
            bail!(
                "--plot needs the truth: {} has no truth.csv",
                seq.dir().display()
            );
        }
        let (names, values): (Vec<String>, Vec<Vec<f64>>) = curves.into_iter().unzip();
        beliefscope::sweep::plots::write_frame_lines(
            path,
            &format!("Label error per frame: {}", seq.name()),
            &names,
            &values,
            "mean error at the joint locations (cm)",
        )?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}

fn report_keyframes(run: &LabelRun, out: &mut impl Write) -> Result<()> {
    if !run.icp_failures.is_empty() {
        writeln!(
            out,
            "{}: ICP failed on {} frames (each kept the frame before's pose): {:?}",
            run.pipeline.name(),
            run.icp_failures.len(),
            run.icp_failures
        )?;
    }
    for k in &run.keyframes {
        writeln!(
            out,
            "{} keyframe {:>4}: {} (rmse {:.1} mm, fitness {:.2}, overlay {:.2}): {}",
            run.pipeline.name(),
            k.frame,
            if k.kept { "kept   " } else { "dropped" },
            k.rmse_m * 1e3,
            k.fitness,
            k.overlay_agreement,
            k.why
        )?;
    }
    Ok(())
}

#[cfg(feature = "app")]
fn view(
    seq: RecordedSequence,
    robot: Robot,
    session: LabelSession,
    out: Option<PathBuf>,
) -> Result<()> {
    if !super::view::has_display() {
        bail!("no display to open the labelling view on (DISPLAY is not set)");
    }
    let app = beliefscope::app::labelling::LabelApp::new(seq, robot, session, out);
    beliefscope::app::labelling::run_labelling(app, Some(super::view::close_on_signal()))
        .map_err(anyhow::Error::msg)
        .context("beliefscope label --view")
}

#[cfg(not(feature = "app"))]
fn view(_: RecordedSequence, _: Robot, _: LabelSession, _: Option<PathBuf>) -> Result<()> {
    bail!("this build has no labelling view (built without the `app` feature)")
}
