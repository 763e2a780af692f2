//! `beliefscope run` on image sequences (YCB-Video scene folders and the built-in
//! synthetic scenarios): the depth evidence model, ADD / ADD-S per frame, the VOCap AUCs,
//! and the metrics JSON.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use beliefscope::dataset::Frame;
use beliefscope::dataset::Sequence;
use beliefscope::dataset::bop::write_bop_scene;
use beliefscope::dataset::detector::{
    DetectorObject, DetectorParams, SimulatedDetector, longest_axis,
};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::write_ycb_scene;
use beliefscope::eval::{ModelPoints, vocap_auc};
use beliefscope::filter::{
    CodebookCandidate, DepthSource, RbpfParams, RbpfTracker, RotationSource,
};
use beliefscope::mesh::TriangleMesh;
use beliefscope::record::Recorder;
use beliefscope::session::{Mode, OpenedSequence, evidence_model, learn_colours, open_sequence};
use beliefscope::{ParticleFilter, StepReport};
use serde::Serialize;

use super::{RunArgs, tracker_configs};

/// One frame of a metrics file.
#[derive(Debug, Serialize)]
pub(crate) struct FrameMetrics {
    pub(crate) frame: usize,
    /// ADD, metres (`null` when the frame has no ground truth for the object).
    pub(crate) add: Option<f64>,
    /// ADD-S, metres.
    pub(crate) add_s: Option<f64>,
    pub(crate) rate: f64,
    ess: f64,
    step_ms: f64,
    /// The estimate, a row-major 4×4 matrix in metres.
    camera_from_object: [f32; 16],
    mean_likelihood: f64,
    mean_doubt: f64,
    mean_ambiguity: f64,
}

/// A metrics file: one tracker on one sequence.
#[derive(Debug, Serialize)]
pub(crate) struct Metrics {
    pub(crate) sequence: String,
    pub(crate) object: String,
    pub(crate) tracker: String,
    pub(crate) mode: String,
    pub(crate) seed: u64,
    pub(crate) particles: usize,
    pub(crate) auc_add: f64,
    pub(crate) auc_add_s: f64,
    pub(crate) frames: Vec<FrameMetrics>,
}

impl Metrics {
    fn finish(&mut self) {
        let distances = |f: fn(&FrameMetrics) -> Option<f64>| -> Vec<f64> {
            self.frames
                .iter()
                .map(|m| f(m).unwrap_or(f64::INFINITY))
                .collect()
        };
        self.auc_add = vocap_auc(&distances(|m| m.add), 0.1);
        self.auc_add_s = vocap_auc(&distances(|m| m.add_s), 0.1);
    }
}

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

fn write_metrics(args: &RunArgs, all: &mut [Metrics], out: &mut impl Write) -> Result<()> {
    let Some(base) = &args.metrics else {
        return Ok(());
    };
    let several = all.len() > 1;
    for m in all.iter_mut() {
        m.finish();
        let path = metrics_path(base, &m.tracker, several);
        let json = serde_json::to_string_pretty(m).context("serialising the metrics")?;
        std::fs::write(&path, json).with_context(|| format!("writing {}", path.display()))?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}

fn open(args: &RunArgs) -> Result<OpenedSequence> {
    let mode = Mode::parse(&args.mode)?;
    Ok(open_sequence(
        &args.sequence,
        args.object.as_deref(),
        args.models.as_deref(),
        mode,
    )?)
}

/// Prints the built-in synthetic sequences.
pub(crate) fn list_synth(out: &mut impl Write) -> Result<()> {
    for name in SynthScenario::all_names() {
        let Some(s) = SynthScenario::named(&name) else {
            continue;
        };
        let objects: Vec<&str> = s.objects.iter().map(|o| o.name.as_str()).collect();
        writeln!(
            out,
            "builtin:{name:<14} {} frames at {} Hz, {}×{}, objects: {}, occluders: {}",
            s.frames,
            s.fps,
            s.camera.width,
            s.camera.height,
            objects.join(", "),
            s.occluders.len()
        )?;
    }
    writeln!(
        out,
        "builtin:lumber/<setup>/<motion>  the built-in humanoid (29 links), 60 frames at 15 Hz, 640×360 (Azure Kinect intrinsics halved); setups: {}; motions: {}; splits builtin:lumber-train, builtin:lumber-test",
        beliefscope::dataset::lumber::SETUPS.join(", "),
        beliefscope::dataset::lumber::MOTIONS.join(", ")
    )?;
    Ok(())
}

/// Writes a built-in sequence in the BOP or the YCB-Video layout.
pub(crate) fn write_synth(
    name: &str,
    dir: &Path,
    frames: Option<usize>,
    format: &str,
    mesh: Option<&Path>,
    out: &mut impl Write,
) -> Result<()> {
    if name.starts_with("lumber") {
        return write_lumber(name, dir, frames, out);
    }
    let mut scenario = SynthScenario::named(name).with_context(|| {
        format!("unknown built-in sequence `{name}`; `beliefscope synth --list` lists them")
    })?;
    if let (Some(path), Some(first)) = (mesh, scenario.objects.first_mut()) {
        first.mesh_file = Some(path.to_path_buf());
        // Name it by its file, or by its folder for YCB-Video's `textured_simple.obj`.
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        let folder = path
            .parent()
            .and_then(|p| p.file_name())
            .map(|s| s.to_string_lossy().into_owned());
        first.name = match (stem, folder) {
            (Some(s), Some(f)) if s == "textured_simple" => f,
            (Some(s), _) => s,
            _ => "object".into(),
        };
    }
    let sequence = SynthSequence::new(scenario)?;
    let objects: Vec<(String, TriangleMesh)> = sequence
        .objects()
        .iter()
        .filter_map(|o| sequence.mesh(&o.name).map(|m| (o.name.clone(), m.clone())))
        .collect();
    let n = frames.unwrap_or(sequence.len()).min(sequence.len());
    let frames = (0..n).map(|i| sequence.frame(i));
    let (scene_dir, written, names): (PathBuf, usize, Vec<String>) = match format {
        "bop" => {
            let scene_dir = dir.join("test").join("000000");
            let written = write_bop_scene(&scene_dir, &dir.join("models"), &objects, frames)?;
            let names = (1..=objects.len()).map(|i| format!("obj_{i:06}")).collect();
            (scene_dir, written, names)
        }
        "ycb" => {
            let scene_dir = dir.join("data").join("0000");
            let written = write_ycb_scene(&scene_dir, &dir.join("models"), &objects, frames)?;
            let names = objects
                .iter()
                .enumerate()
                .map(|(i, (n, _))| format!("{:03}_{n}", i + 1))
                .collect();
            (scene_dir, written, names)
        }
        other => bail!("--format `{other}`: expected bop or ycb"),
    };
    writeln!(
        out,
        "wrote {written} frames of builtin:{name} to {} (objects: {})",
        scene_dir.display(),
        names
            .iter()
            .zip(&objects)
            .map(|(written, (n, _))| format!("{written} = {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    Ok(())
}

/// Writes built-in humanoid sequences in the LUMBER layout: one (`lumber/<setup>/<motion>`)
/// or a split (`lumber-train`, `lumber-test`), as `DIR/<setup>/<motion>/`.
fn write_lumber(name: &str, dir: &Path, frames: Option<usize>, out: &mut impl Write) -> Result<()> {
    use beliefscope::dataset::lumber::{
        LumberScenario, LumberSynthSequence, write_lumber_sequence,
    };
    let names = LumberScenario::split(name).unwrap_or_else(|| vec![name.to_string()]);
    let robot = beliefscope::robot::humanoid()?;
    for n in &names {
        let scenario = LumberScenario::named(n).with_context(|| {
            format!("unknown LUMBER sequence `{n}`: expected lumber/<setup>/<motion>, lumber-train or lumber-test")
        })?;
        let target = dir.join(&scenario.setup).join(&scenario.motion);
        let seq = LumberSynthSequence::new(scenario, robot.clone());
        let count = frames.unwrap_or(seq.len()).min(seq.len());
        let written = write_lumber_sequence(
            &target,
            (0..count).map(|k| Ok((seq.frame(k)?, seq.labels(k)?.1))),
        )?;
        writeln!(
            out,
            "wrote {written} frames of builtin:{n} to {}",
            target.display()
        )?;
    }
    Ok(())
}

/// Runs the trackers on a recorded or built-in sequence.
pub(crate) fn run(args: &RunArgs, out: &mut impl Write) -> Result<()> {
    run_collect(args, out).map(|_| ())
}

/// Runs the trackers and returns their finished metrics (AUCs computed).
pub(crate) fn run_collect(args: &RunArgs, out: &mut impl Write) -> Result<Vec<Metrics>> {
    let (depth_source, rgb_mode) = match args.mode.as_str() {
        "rgbd" => (DepthSource::Measured, false),
        "rgb" => (DepthSource::Uniform, true),
        other => bail!("--mode `{other}`: expected rgbd or rgb"),
    };
    let OpenedSequence {
        sequence: scene,
        object,
        mesh,
        model_points: points,
        colours: model_colours,
    } = open(args)?;
    let model_points = ModelPoints::new(points);
    let detector = match args.detector.as_str() {
        "dataset" => None,
        "sim" => Some(SimulatedDetector {
            params: DetectorParams::default(),
            seed: args.seed,
        }),
        other => bail!("--detector `{other}`: expected dataset or sim"),
    };
    let detector_object = DetectorObject {
        name: &object,
        mesh: &mesh,
        label: scene
            .objects()
            .iter()
            .find(|o| o.name == object)
            .and_then(|o| o.label),
        flip_axis: Some(longest_axis(&mesh)),
    };
    let detect = |frame: &mut Frame| {
        if let Some(detector) = &detector {
            let (detections, estimates) = detector.detect(frame, &[detector_object]);
            frame.detections = detections;
            frame.pose_estimates = estimates;
        }
        if rgb_mode {
            // RGB mode: nothing downstream may use depth.
            frame.depth = None;
        }
    };
    let colours = if rgb_mode {
        Some(match model_colours {
            Some(c) => c,
            None => {
                let mut first = scene
                    .frame(0)
                    .context("reading frame 0 to learn the object's colours")?;
                detect(&mut first);
                learn_colours(&first, &object)?
            }
        })
    } else {
        None
    };
    let (evidence, depth_evidence) = evidence_model(&mesh, colours.as_ref());
    let mut filters = Vec::new();
    let mut all = Vec::new();
    let empty_metrics = |tracker: &str, particles: usize| Metrics {
        sequence: args.sequence.clone(),
        object: object.clone(),
        tracker: tracker.to_string(),
        mode: args.mode.clone(),
        seed: args.seed,
        particles,
        auc_add: 0.0,
        auc_add_s: 0.0,
        frames: Vec::new(),
    };
    let mut codebook: Option<CodebookCandidate> = None;
    for mut config in tracker_configs(args)? {
        config.candidate.depth_source = depth_source;
        let name = config.rule.name();
        all.push(empty_metrics(name, config.particles));
        let use_codebook = config.candidate.rotations == RotationSource::Codebook && !rgb_mode;
        // Every tracker's candidate and grid parameters come from the same base config:
        // one codebook serves them all.
        let candidate = use_codebook.then(|| {
            codebook
                .get_or_insert_with(|| {
                    CodebookCandidate::new(&object, &mesh, config.candidate.clone(), &config.rbpf)
                })
                .clone()
        });
        let mut filter = ParticleFilter::new(name, config, &object, evidence.clone(), args.seed)?;
        if let Some(candidate) = candidate {
            filter = filter.with_box_candidate(Box::new(candidate));
        }
        filters.push(AnyTracker::Filter(Box::new(filter)));
    }
    for (name, reinvigorate) in super::rbpf_trackers(args) {
        let params = RbpfParams {
            reinvigorate,
            ..super::rbpf_params(args)?
        };
        all.push(empty_metrics(name, params.particles));
        let mut tracker = RbpfTracker::new(name, &object, &mesh, params, args.seed);
        if let Some(colours) = &colours {
            tracker = tracker.with_colours(colours.clone());
        }
        filters.push(AnyTracker::Rbpf(Box::new(tracker)));
    }
    let n = args.frames.unwrap_or(scene.len()).min(scene.len());
    writeln!(
        out,
        "sequence {} ({n} frames), object {object}, mode {}, seed {}",
        args.sequence, args.mode, args.seed
    )?;
    let recorder = super::open_recorder(args, &object, out)?;
    let tracker_names: Vec<String> = filters.iter().map(|f| f.name().to_string()).collect();
    let mut reports: Vec<Vec<StepReport>> = vec![Vec::new(); filters.len()];
    let mut progress = Progress::new(n, !args.quiet);
    let mut stopped_at = None;
    for index in 0..n {
        if super::interrupted() {
            stopped_at = Some(index);
            break;
        }
        progress.update(index);
        let mut frame = match scene.frame(index) {
            Ok(f) => f,
            Err(e) => {
                progress.finish();
                write_outputs(args, &mut all, &reports, recorder.as_ref(), out)?;
                return Err(e).context("reading the sequence (the frames done so far are written)");
            }
        };
        if let Some(recorder) = &recorder {
            if index == 0 {
                let names: Vec<(&str, &str)> = tracker_names
                    .iter()
                    .map(|t| (t.as_str(), object.as_str()))
                    .collect();
                recorder.log_scene(&frame.camera, &[(object.as_str(), &mesh)], &names)?;
            }
            recorder.log_frame(&frame)?;
        }
        detect(&mut frame);
        let truth = frame.ground_truth(&object).copied();
        for (k, (filter, metrics)) in filters.iter_mut().zip(all.iter_mut()).enumerate() {
            let start = Instant::now();
            let report = match filter.step(&frame) {
                Ok(r) => r,
                Err(e) => {
                    progress.finish();
                    let tracker = filter.name().to_string();
                    write_outputs(args, &mut all, &reports, recorder.as_ref(), out)?;
                    return Err(e).with_context(|| {
                        format!("tracker `{tracker}` (the frames done so far are written)")
                    });
                }
            };
            let step_ms = start.elapsed().as_secs_f64() * 1e3;
            let mean = report.mean_evidence();
            let add = truth.map(|t| model_points.add(&report.estimate, &t));
            let add_s = truth.map(|t| model_points.add_s(&report.estimate, &t));
            if let Some(recorder) = &recorder {
                recorder.log_step(&report, &frame.camera, k)?;
                if let (Some(add), Some(add_s)) = (add, add_s) {
                    recorder.log_error(&report.tracker, add, add_s)?;
                }
                if args.explain
                    && let Some(depth_evidence) = &depth_evidence
                    && let Some(best) = report.best()
                    && let Some(explanation) =
                        depth_evidence.explain(&frame, &best.camera_from_object)?
                {
                    recorder.log_explanation(&report.tracker, &explanation)?;
                }
            }
            metrics.frames.push(FrameMetrics {
                frame: index,
                add,
                add_s,
                rate: report.plan.rate,
                ess: report.ess,
                step_ms,
                camera_from_object: report.estimate.to_row_major(),
                mean_likelihood: mean.likelihood,
                mean_doubt: mean.doubt,
                mean_ambiguity: mean.ambiguity,
            });
            if args.reports.is_some() {
                reports[k].push(report);
            }
        }
    }
    progress.finish();
    writeln!(
        out,
        "{:<8} {:>8} {:>10} {:>9} {:>8} {:>8}",
        "tracker", "auc_add", "auc_add_s", "mean_rate", "mean_ess", "step_ms"
    )?;
    for m in all.iter_mut() {
        m.finish();
        let k = m.frames.len().max(1) as f64;
        writeln!(
            out,
            "{:<8} {:>8.3} {:>10.3} {:>9.3} {:>8.1} {:>8.1}",
            m.tracker,
            m.auc_add,
            m.auc_add_s,
            m.frames.iter().map(|f| f.rate).sum::<f64>() / k,
            m.frames.iter().map(|f| f.ess).sum::<f64>() / k,
            m.frames.iter().map(|f| f.step_ms).sum::<f64>() / k,
        )?;
    }
    write_outputs(args, &mut all, &reports, recorder.as_ref(), out)?;
    if let Some(index) = stopped_at {
        writeln!(
            out,
            "interrupted: frames 0..{index} are kept in the recording and the metrics"
        )?;
        bail!("interrupted after {index} of {n} frames");
    }
    Ok(all)
}

/// A tracker `run` steps: a particle filter with a reinvigoration rule, or the
/// PoseRBPF-style baseline.
enum AnyTracker {
    Filter(Box<ParticleFilter>),
    Rbpf(Box<RbpfTracker>),
}

impl AnyTracker {
    fn name(&self) -> &str {
        match self {
            AnyTracker::Filter(f) => f.name(),
            AnyTracker::Rbpf(r) => r.name(),
        }
    }

    fn step(&mut self, frame: &Frame) -> Result<StepReport> {
        match self {
            AnyTracker::Filter(f) => Ok(f.step(frame)?),
            AnyTracker::Rbpf(r) => r.step(frame).map_err(|e| anyhow::anyhow!(e)),
        }
    }
}

/// Writes what a run has so far — metrics, reports — and flushes its recording: at the
/// end, on an interruption, and before reporting an error midway.
fn write_outputs(
    args: &RunArgs,
    all: &mut [Metrics],
    reports: &[Vec<StepReport>],
    recorder: Option<&Recorder>,
    out: &mut impl Write,
) -> Result<()> {
    let flushed = recorder.map(Recorder::flush).transpose();
    write_metrics(args, all, out)?;
    super::write_reports(args, reports, out)?;
    flushed?;
    if let Some(r) = recorder {
        writeln!(out, "wrote the recording to {}", r.target())?;
    }
    Ok(())
}

/// A one-line progress bar on stderr (only when stderr is a terminal).
struct Progress {
    total: usize,
    started: Instant,
    shown: bool,
}

impl Progress {
    /// A bar for `total` frames, drawn when `wanted` and stderr is a terminal.
    fn new(total: usize, wanted: bool) -> Self {
        Self {
            total,
            started: Instant::now(),
            shown: wanted && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        }
    }

    fn update(&mut self, index: usize) {
        if !self.shown || self.total == 0 {
            return;
        }
        const WIDTH: usize = 30;
        let done = index * WIDTH / self.total;
        let elapsed = self.started.elapsed().as_secs_f64();
        let fps = if elapsed > 0.0 {
            index as f64 / elapsed
        } else {
            0.0
        };
        eprint!(
            "\r[{}{}] frame {}/{} {fps:.1} frames/s ",
            "#".repeat(done),
            " ".repeat(WIDTH - done),
            index + 1,
            self.total
        );
    }

    fn finish(&mut self) {
        if self.shown {
            eprintln!();
            self.shown = false;
        }
    }
}
