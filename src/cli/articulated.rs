//! `run` and `eval` for articulated tracking: DNBP and WAGER-DNBP on LUMBER-layout
//! sequences (`builtin:lumber/<setup>/<motion>` or a folder), per-link errors, per-node
//! α/β/γ, and the "percentage of estimates below threshold" curve of fig. 5.4.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use beliefscope::app::articulated::{BpApp, BpAppSetup, articulated_snapshot, run_articulated};
use beliefscope::bp::{BpParams, BpRule, BpTracker, PairwiseModel};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::lumber::{
    AZURE_KINECT, LumberScenario, LumberSequence, LumberSynthSequence,
};
use beliefscope::robot::{Robot, humanoid};
use serde::Serialize;

/// The articulated trackers.
pub(crate) const BP_NAMES: [&str; 2] = ["dnbp", "wager"];

/// Where the learned pairwise model is cached by default.
pub(crate) const DEFAULT_POTENTIALS: &str = "potentials/lumber-train.json";

/// True when `run` should take the articulated path.
pub(crate) fn wanted(sequence: &str, trackers: &str) -> bool {
    sequence.starts_with("builtin:lumber")
        || Path::new(sequence).join("joints").is_dir()
        || trackers
            .split(',')
            .map(str::trim)
            .any(|t| BP_NAMES.contains(&t))
}

/// One frame of a metrics file.
#[derive(Debug, Serialize)]
pub(crate) struct BpFrameMetrics {
    frame: usize,
    /// Per link: the error of its estimate, metres.
    link_errors_m: Vec<(String, f64)>,
    /// Per node: (α, β, γ).
    shares: Vec<(String, [f64; 3])>,
    step_ms: f64,
}

/// A metrics file: one tracker on one sequence.
#[derive(Debug, Serialize)]
pub(crate) struct BpMetrics {
    pub(crate) sequence: String,
    pub(crate) tracker: String,
    pub(crate) seed: u64,
    pub(crate) particles: usize,
    /// Every per-link error of every frame, metres (for the threshold curve).
    #[serde(skip)]
    pub(crate) errors_m: Vec<f64>,
    mean_error_m: f64,
    frames: Vec<BpFrameMetrics>,
}

/// The articulated debugger's setup for `spec`: the trackers named in `trackers` that
/// are articulated ones (both when none is).
fn debugger_setup(
    spec: &str,
    trackers: &str,
    particles: usize,
    seed: u64,
    potentials: Option<&Path>,
    frames: Option<usize>,
) -> Result<BpAppSetup> {
    let robot = humanoid()?;
    let model = model(potentials, &robot, &mut std::io::stdout())?;
    let mut chosen: Vec<(String, BpRule)> = trackers
        .split(',')
        .map(str::trim)
        .filter_map(|t| BpRule::named(t).map(|r| (t.to_string(), r)))
        .collect();
    if chosen.is_empty() {
        chosen = BP_NAMES
            .iter()
            .filter_map(|t| BpRule::named(t).map(|r| (t.to_string(), r)))
            .collect();
    }
    Ok(BpAppSetup {
        sequence: open(spec, &robot)?,
        worker_sequence: open(spec, &robot)?,
        robot,
        model,
        trackers: chosen,
        params: BpParams {
            particles,
            ..BpParams::default()
        },
        seed,
        frames,
    })
}

/// `beliefscope view` on an articulated sequence.
pub(crate) fn view(
    spec: &str,
    trackers: &str,
    particles: usize,
    seed: u64,
    potentials: Option<&Path>,
) -> Result<()> {
    let setup = debugger_setup(spec, trackers, particles, seed, potentials, None)?;
    run_articulated(move |repaint| BpApp::new(setup, repaint))
        .map_err(anyhow::Error::msg)
        .context("beliefscope view")
}

/// `beliefscope snapshot` on an articulated sequence: the debugger at `frame` (the
/// trackers run up to it), `link` selected, as RGBA.
#[allow(clippy::too_many_arguments)]
pub(crate) fn snapshot(
    spec: &str,
    trackers: &str,
    particles: usize,
    seed: u64,
    potentials: Option<&Path>,
    frame: usize,
    link: Option<&str>,
    size: [f32; 2],
) -> Result<(u32, u32, Vec<u8>)> {
    let setup = debugger_setup(spec, trackers, particles, seed, potentials, Some(frame + 1))?;
    let app = BpApp::new(setup, || {}).map_err(anyhow::Error::msg)?;
    articulated_snapshot(app, frame, link, size)
        .map_err(anyhow::Error::msg)
        .context("beliefscope snapshot")
}

/// Opens an articulated sequence: a built-in one, or a folder in the LUMBER layout (Azure
/// Kinect intrinsics scaled to its images, 15 Hz, the built-in humanoid's links).
fn open(spec: &str, robot: &Robot) -> Result<Box<dyn Sequence>> {
    if let Some(name) = spec.strip_prefix("builtin:") {
        let scenario = LumberScenario::named(name).with_context(|| {
            format!(
                "unknown articulated sequence `{spec}`; expected builtin:lumber/<setup>/<motion>"
            )
        })?;
        return Ok(Box::new(LumberSynthSequence::new(scenario, robot.clone())));
    }
    let dir = Path::new(spec);
    // The Azure Kinect's intrinsics, scaled to the images' size (the built-in sequences
    // are written at half resolution).
    let first = std::fs::read_dir(dir.join("rgb"))
        .with_context(|| format!("{} is not a LUMBER sequence (no rgb/)", dir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .min()
        .with_context(|| format!("{}/rgb has no PNG", dir.display()))?;
    let rgb = beliefscope::dataset::load_rgb_png(&first, None)?;
    let camera = AZURE_KINECT.crop(&AZURE_KINECT.full_box(), rgb.width, rgb.height);
    Ok(Box::new(
        LumberSequence::open(dir, robot, camera, 15.0)
            .with_context(|| format!("opening {} as a LUMBER sequence", dir.display()))?,
    ))
}

/// The model from `potentials` (default [`DEFAULT_POTENTIALS`]), learnt and cached there
/// when absent.
pub(crate) fn model(
    potentials: Option<&Path>,
    robot: &Robot,
    out: &mut impl Write,
) -> Result<PairwiseModel> {
    let path = potentials
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_POTENTIALS));
    let (model, learnt) = PairwiseModel::cached(&path, robot)?;
    if learnt {
        writeln!(
            out,
            "learnt the pairwise potentials from builtin:lumber-train ({} frames; the links' shape cues from every {}th, rendered) and cached them in {}",
            model.frames,
            PairwiseModel::SHAPE_STRIDE,
            path.display()
        )?;
    }
    Ok(model)
}

/// The setup a sequence belongs to: `<setup>` of `builtin:lumber/<setup>/<motion>`, or
/// the folder holding a LUMBER-layout sequence (setups are folders of sequences).
fn setup_of(spec: &str) -> String {
    if let Some(rest) = spec.strip_prefix("builtin:lumber/") {
        return rest.split('/').next().unwrap_or(rest).to_string();
    }
    let path = Path::new(spec.trim_end_matches('/'));
    path.parent()
        .and_then(|p| p.file_name())
        .map_or_else(|| spec.to_string(), |n| n.to_string_lossy().into_owned())
        .replace([',', ' '], "_")
}

/// Appends one CSV row `{prefix}tracker,threshold_m,fraction_below` per point of each
/// tracker's curve.
fn push_curve_rows(csv: &mut String, prefix: &str, names: &[&str], curves: &[Vec<(f64, f64)>]) {
    for (name, c) in names.iter().zip(curves) {
        for (t, f) in c {
            csv.push_str(&format!("{prefix}{name},{t:.2},{f:.6}\n"));
        }
    }
}

/// The points of [`curve`] the table shows: 10, 20, 30, 50 and 90 cm.
const TABLE_POINTS: [usize; 5] = [2, 4, 6, 10, 18];

/// A Markdown table of the share of link estimates below 10, 20, 30, 50 and 90 cm (the
/// curve's values there), per setup and tracker, then over all the sequences.
fn table(
    names: &[&str],
    errors: &[Vec<f64>],
    by_setup: &std::collections::BTreeMap<String, Vec<Vec<f64>>>,
) -> String {
    let mut md = String::from("| setup | tracker | link estimates |");
    let thresholds = curve(&[]);
    for k in TABLE_POINTS {
        md.push_str(&format!(" < {:.0} cm |", thresholds[k].0 * 100.0));
    }
    md.push_str("\n|---|---|---|");
    md.push_str(&"---|".repeat(TABLE_POINTS.len()));
    md.push('\n');
    let rows = by_setup
        .iter()
        .map(|(s, e)| (s.as_str(), e.as_slice()))
        .chain(std::iter::once(("all", errors)));
    for (setup, per_tracker) in rows {
        for (name, e) in names.iter().zip(per_tracker) {
            md.push_str(&format!("| {setup} | {name} | {} |", e.len()));
            let c = curve(e);
            for k in TABLE_POINTS {
                md.push_str(&format!(" {:.3} |", c[k].1));
            }
            md.push('\n');
        }
    }
    md
}

/// Runs the articulated trackers named in `trackers` on `spec`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_one(
    spec: &str,
    trackers: &str,
    particles: usize,
    seed: u64,
    frames: Option<usize>,
    model: &PairwiseModel,
    robot: &Robot,
    recorder: Option<&beliefscope::record::Recorder>,
) -> Result<Vec<BpMetrics>> {
    let sequence = open(spec, robot)?;
    let mut runs = Vec::new();
    for name in trackers.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let rule = BpRule::named(name)
            .with_context(|| format!("`{name}` is not an articulated tracker (dnbp, wager)"))?;
        let params = BpParams {
            particles,
            ..BpParams::default()
        };
        runs.push((
            BpTracker::new(name, robot, model.clone(), rule, params, seed)?,
            BpMetrics {
                sequence: spec.to_string(),
                tracker: name.to_string(),
                seed,
                particles,
                errors_m: Vec::new(),
                mean_error_m: 0.0,
                frames: Vec::new(),
            },
        ));
    }
    if runs.is_empty() {
        bail!("--tracker names no tracker");
    }
    let n = frames.unwrap_or(sequence.len()).min(sequence.len());
    for index in 0..n {
        let frame = sequence
            .frame(index)
            .with_context(|| format!("reading frame {index} of {spec}"))?;
        let poses: Option<Vec<beliefscope::Pose>> = robot
            .links
            .iter()
            .map(|l| frame.ground_truth(&l.name).copied())
            .collect();
        let truth = poses.map(|p| robot.link_centres(&p));
        if let Some(r) = recorder {
            if index == 0 {
                r.log_scene(&frame.camera, &[], &[])?;
            }
            r.log_frame(&frame)?;
        }
        for (k, (tracker, metrics)) in runs.iter_mut().enumerate() {
            let start = Instant::now();
            let report = tracker.step(&frame)?;
            let step_ms = start.elapsed().as_secs_f64() * 1e3;
            if let Some(r) = recorder {
                r.log_bp_step(&report, k)?;
            }
            let mut link_errors_m = Vec::new();
            if let Some(truth) = &truth {
                for (node, t) in report.nodes.iter().zip(truth) {
                    let e = f64::from((glam::Vec3::from(node.estimate) - *t).length());
                    metrics.errors_m.push(e);
                    link_errors_m.push((node.link.clone(), e));
                }
            }
            metrics.frames.push(BpFrameMetrics {
                frame: index,
                link_errors_m,
                shares: report
                    .nodes
                    .iter()
                    .map(|n| (n.link.clone(), [n.alpha, n.beta, n.gamma]))
                    .collect(),
                step_ms,
            });
        }
    }
    for (_, m) in &mut runs {
        m.mean_error_m = m.errors_m.iter().sum::<f64>() / m.errors_m.len().max(1) as f64;
    }
    Ok(runs.into_iter().map(|(_, m)| m).collect())
}

/// The fraction of errors below each threshold 0, 0.05, …, 0.90 m.
pub(crate) fn curve(errors_m: &[f64]) -> Vec<(f64, f64)> {
    (0..=18)
        .map(|k| {
            let t = 0.05 * k as f64;
            let below = errors_m.iter().filter(|&&e| e < t).count();
            (t, below as f64 / errors_m.len().max(1) as f64)
        })
        .collect()
}

/// `beliefscope eval` on articulated sequences: every tracker × seed × sequence, then
/// `joint_curve.csv` (`tracker, threshold_m, fraction_below`) and `joint_curve.png` over
/// all of them, `joint_curve_by_setup.csv` (`setup, tracker, threshold_m,
/// fraction_below`) and `joint_curve_<setup>.png` per setup, and `table.md` (the shares
/// below 10, 20, 30, 50 and 90 cm per setup and over all).
#[allow(clippy::too_many_arguments)]
pub(crate) fn eval(
    sequences: &[String],
    trackers: &str,
    seeds: u64,
    particles: usize,
    frames: Option<usize>,
    potentials: Option<&Path>,
    dir: &Path,
    out: &mut impl Write,
) -> Result<()> {
    let robot = humanoid()?;
    let model = model(potentials, &robot, out)?;
    let names: Vec<&str> = trackers
        .split(',')
        .map(str::trim)
        .filter(|t| BP_NAMES.contains(t))
        .collect();
    if names.is_empty() {
        bail!("--trackers names no articulated tracker (dnbp, wager)");
    }
    let jobs: Vec<(&String, u64)> = sequences
        .iter()
        .flat_map(|s| (0..seeds).map(move |k| (s, k)))
        .collect();
    let results: Vec<Result<Vec<BpMetrics>>> = {
        use rayon::prelude::*;
        jobs.par_iter()
            .map(|(s, seed)| {
                run_one(
                    s,
                    &names.join(","),
                    particles,
                    *seed,
                    frames,
                    &model,
                    &robot,
                    None,
                )
                .with_context(|| format!("{s}, seed {seed}"))
            })
            .collect()
    };
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    // Per setup (sorted by name), per tracker.
    let mut by_setup: std::collections::BTreeMap<String, Vec<Vec<f64>>> = Default::default();
    for (r, (spec, _)) in results.into_iter().zip(&jobs) {
        for m in r? {
            if let Some(k) = names.iter().position(|n| *n == m.tracker) {
                by_setup
                    .entry(setup_of(spec))
                    .or_insert_with(|| vec![Vec::new(); names.len()])[k]
                    .extend_from_slice(&m.errors_m);
                errors[k].extend(m.errors_m);
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut csv = String::from("setup,tracker,threshold_m,fraction_below\n");
    for (setup, per_tracker) in &by_setup {
        let curves: Vec<Vec<(f64, f64)>> = per_tracker.iter().map(|e| curve(e)).collect();
        push_curve_rows(&mut csv, &format!("{setup},"), &names, &curves);
        let png = dir.join(format!("joint_curve_{setup}.png"));
        super::plots::write_joint_curve(&png, &curves)?;
    }
    let path = dir.join("joint_curve_by_setup.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    writeln!(
        out,
        "wrote {} and joint_curve_<setup>.png for {} setups",
        path.display(),
        by_setup.len()
    )?;
    let path = dir.join("table.md");
    std::fs::write(&path, table(&names, &errors, &by_setup))
        .with_context(|| format!("writing {}", path.display()))?;
    writeln!(out, "wrote {}", path.display())?;
    let curves: Vec<Vec<(f64, f64)>> = errors.iter().map(|e| curve(e)).collect();
    let mut csv = String::from("tracker,threshold_m,fraction_below\n");
    push_curve_rows(&mut csv, "", &names, &curves);
    let path = dir.join("joint_curve.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    writeln!(out, "wrote {}", path.display())?;
    let png = dir.join("joint_curve.png");
    super::plots::write_joint_curve(&png, &curves)?;
    writeln!(
        out,
        "wrote {} ({})",
        png.display(),
        names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{n}: {}", super::plots::colour_name(i)))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    for (name, c) in names.iter().zip(&curves) {
        writeln!(
            out,
            "{name:<6} below 10 cm {:.3}, 20 cm {:.3}, 50 cm {:.3} ({} link estimates over {} sequences × {seeds} seeds)",
            c[2].1,
            c[4].1,
            c[10].1,
            errors[names.iter().position(|n| n == name).unwrap_or(0)].len(),
            sequences.len()
        )?;
    }
    Ok(())
}

/// `beliefscope run` on an articulated sequence.
pub(crate) fn run(args: &super::RunArgs, out: &mut impl Write) -> Result<()> {
    let robot = humanoid()?;
    let model = model(args.potentials.as_deref(), &robot, out)?;
    let particles = args.particles.unwrap_or(BpParams::default().particles);
    // `run`'s default tracker list is the rigid one; an articulated sequence runs both
    // articulated trackers unless some are named.
    let trackers = if args
        .tracker
        .split(',')
        .any(|t| BP_NAMES.contains(&t.trim()))
    {
        args.tracker.clone()
    } else {
        BP_NAMES.join(",")
    };
    let recorder = super::open_recorder(args, "humanoid", out)?;
    let result = run_one(
        &args.sequence,
        &trackers,
        particles,
        args.seed,
        args.frames,
        &model,
        &robot,
        recorder.as_ref(),
    );
    // The recording is flushed whatever happened: the frames done so far stay readable.
    if let Some(r) = &recorder {
        r.flush()?;
        writeln!(out, "wrote the recording to {}", r.target())?;
    }
    let all = result?;
    writeln!(
        out,
        "sequence {} ({} links), seed {}, {particles} particles per node",
        args.sequence,
        robot.links.len(),
        args.seed
    )?;
    writeln!(
        out,
        "{:<8} {:>12} {:>10} {:>10} {:>9}",
        "tracker", "mean_err_m", "below_10cm", "below_20cm", "step_ms"
    )?;
    for m in &all {
        let c = curve(&m.errors_m);
        writeln!(
            out,
            "{:<8} {:>12.3} {:>10.3} {:>10.3} {:>9.1}",
            m.tracker,
            m.mean_error_m,
            c[2].1,
            c[4].1,
            m.frames.iter().map(|f| f.step_ms).sum::<f64>() / m.frames.len().max(1) as f64
        )?;
    }
    if let Some(base) = &args.metrics {
        for m in &all {
            let path = if all.len() > 1 {
                let stem = base
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "metrics".into());
                base.with_file_name(format!("{stem}-{}.json", m.tracker))
            } else {
                base.clone()
            };
            let json = serde_json::to_string_pretty(m).context("serialising the metrics")?;
            std::fs::write(&path, json).with_context(|| format!("writing {}", path.display()))?;
            writeln!(out, "wrote {}", path.display())?;
        }
    }
    Ok(())
}
