//! `beliefscope bench`: the renderer's reference case and the filter's bookkeeping,
//! measured on this machine.

use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use beliefscope::dataset::Frame;
use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::filter::{GaussianCandidate, GaussianParams, RuleConfig};
use beliefscope::learn::NetworkDevice;
#[cfg(feature = "record")]
use beliefscope::record::{RecordTarget, Recorder};
#[cfg(feature = "gpu")]
use beliefscope::render::WgpuRenderer;
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer, reference_case};
use beliefscope::run::{
    EvidenceChoice, Observer, ObserverError, Run, RunReport, RunSpec, StepRecord, TrackerOptions,
    TrackerSpec,
};
use beliefscope::session::Mode;
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};
use serde::Serialize;

#[derive(Serialize)]
struct RenderFigure {
    backend: String,
    /// The vector instructions the CPU renderer uses (`baseline`, `avx2`, `avx512`);
    /// absent for the wgpu renderer.
    #[serde(skip_serializing_if = "Option::is_none")]
    instructions: Option<String>,
    crop: u32,
    particles: usize,
    triangles: usize,
    hypotheses_per_s: f64,
}

#[derive(Serialize)]
struct FilterFigure {
    rule: String,
    particles: usize,
    /// The whole of `predict` and `update` (everything but scoring).
    bookkeeping_us: f64,
    /// Its parts, from the steps' own timings (medians, so they need not add up): the
    /// rule, resampling and copying the resampled particles, the candidate draws, the
    /// motion model, and the validation, weights, ESS and estimate (the report's copies
    /// of the set are in the whole only).
    rule_us: f64,
    resample_us: f64,
    candidates_us: f64,
    motion_us: f64,
    weigh_us: f64,
}

#[derive(Serialize)]
struct TrackFigure {
    tracker: String,
    particles: usize,
    mode: String,
    /// `depth`, `rgb`, `learned` (the depth model's `L` and the shipped classifier's
    /// `C`), `embedding` or `embedding-codebook` (the autoencoder's `L`, from the
    /// hypothesis' own rendering or from the codebook, and the same `C`).
    evidence: String,
    /// Where the networks ran, `cpu` or `wgpu` (`cpu` for the models without one).
    network_device: String,
    crop: u32,
    /// Where the frame came from.
    frame: String,
    fps: f64,
    /// The median whole step, milliseconds.
    step_ms: f64,
    /// The median time of rendering the step's hypotheses alone (the same crops, nothing
    /// compared), milliseconds.
    render_ms: f64,
    /// The median time of the evidence model beyond its rendering (the comparison; the
    /// network for learned evidence), milliseconds.
    evidence_ms: f64,
    /// The median time of the candidate draws (the detection box, the codebook match or
    /// the pose estimate), milliseconds.
    candidates_ms: f64,
    /// The median time of the rest (rule, resampling, motion, weights, estimate),
    /// milliseconds.
    bookkeeping_ms: f64,
    /// `step_ms / render_ms`: how far the step is from its rendering bound.
    step_over_render: f64,
}

#[derive(Serialize)]
struct RecordFigure {
    tracker: String,
    particles: usize,
    /// Whether the frame's RGB and depth images were recorded too.
    images: bool,
    /// One step without recording, milliseconds (median).
    step_ms: f64,
    /// One step and its recording (frame images, particles, scalars, best-particle
    /// images) to an `.rrd` file, milliseconds (median).
    recorded_step_ms: f64,
    /// The share of a recorded frame's time spent recording (`recorded_step_ms` against
    /// `step_ms`, which includes the recorder's background threads competing for cores).
    record_share: f64,
    /// The time spent in the recorder's own calls per frame, on the tracking thread,
    /// milliseconds (median).
    recorder_ms: f64,
    /// `recorder_ms` over `recorded_step_ms`.
    recorder_share: f64,
    /// The recording file's size over the frames it holds, bytes.
    bytes_per_frame: f64,
}

#[derive(Serialize)]
struct BpFigure {
    tracker: String,
    /// `shape` (the sphere and shape cue) or `learned` (the three-head network, §5.3).
    unary: String,
    /// Particles per node.
    particles: usize,
    /// Nodes (links) of the graph.
    nodes: usize,
    fps: f64,
    /// The unary alone: milliseconds to score `nodes × particles` hypotheses on one frame
    /// (median).
    unary_ms: f64,
}

#[derive(Serialize)]
struct LabelFigure {
    /// `registration` (the clicks aligned and ICP, the frame read from disk) or a
    /// pipeline's name (labelling every frame from the registration).
    what: String,
    /// Frames it covers.
    frames: usize,
    /// Median wall time, milliseconds.
    ms: f64,
}

#[derive(Serialize)]
struct AppFigure {
    trackers: usize,
    particles: usize,
    /// UI frames drawn while the trackers ran on the worker.
    ui_frames: usize,
    /// One UI frame (layout and tessellation of the whole window, no GPU), milliseconds.
    ui_frame_ms_median: f64,
    /// The 99th percentile, milliseconds.
    ui_frame_ms_p99: f64,
    /// The slowest UI frame, milliseconds.
    ui_frame_ms_max: f64,
    /// Frames all trackers finished per second meanwhile.
    tracked_frames_per_s: f64,
}

#[derive(Serialize)]
struct Figures {
    threads: usize,
    /// The adapter the wgpu figures come from (`None`: no adapter, no wgpu figures).
    gpu_adapter: Option<String>,
    render: Vec<RenderFigure>,
    filter: Vec<FilterFigure>,
    track: Vec<TrackFigure>,
    /// Empty in a build without recordings (the `record` feature).
    record: Vec<RecordFigure>,
    /// `None` in a build without the debugger (the `app` feature).
    app: Option<AppFigure>,
    articulated: Vec<BpFigure>,
    /// Labelling a generated 60-frame recording (`lumber/pole/lateral-walk`, 640×360).
    label: Vec<LabelFigure>,
}

/// The sequence the tracking figures run on, with `trackers` on 128 × 128 crops: the real
/// YCB-Video frames of scene 0001 (the sugar box) when `../shared/data` is there, else
/// `builtin:banana-flip`.
fn tracking_spec(trackers: Vec<TrackerSpec>) -> RunSpec {
    let scene = "../shared/data/ycbv/scenes/0001";
    let (sequence, object) = if std::path::Path::new(scene).is_dir() {
        (scene.to_string(), Some("004_sugar_box".to_string()))
    } else {
        ("builtin:banana-flip".to_string(), None)
    };
    RunSpec {
        sequence,
        object,
        crop_px: Some(128),
        trackers,
        ..RunSpec::default()
    }
}

/// The wall time of each frame of the loop (reading it, the steps and every other
/// observer's work), milliseconds, and each step's own time.
#[derive(Default)]
struct Clock {
    started: Option<Instant>,
    frame_ms: Vec<f64>,
    step_ms: Vec<(usize, f64)>,
}

impl Clock {
    fn tick(&mut self) {
        let now = Instant::now();
        if let Some(t) = self.started {
            self.frame_ms.push((now - t).as_secs_f64() * 1e3);
        }
        self.started = Some(now);
    }
}

impl<R: RunReport> Observer<R> for Clock {
    fn frame(&mut self, _frame: &Frame) -> Result<(), ObserverError> {
        self.tick();
        Ok(())
    }

    fn step(
        &mut self,
        _tracker: usize,
        frame: &Frame,
        record: &std::sync::Arc<StepRecord<R>>,
    ) -> Result<(), ObserverError> {
        self.step_ms.push((frame.index, record.step_ms));
        Ok(())
    }
}

/// The median of `values` (0 for none).
/// The value `percent` % of the way through `sorted` (ascending): index
/// ⌊len · percent / 100⌋, clamped to the last (50: the median as `median` takes it; 100:
/// the largest); `None` when empty.
#[cfg(feature = "app")]
fn at_percent(sorted: &[f64], percent: usize) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    sorted
        .get((sorted.len() * percent / 100).min(last))
        .copied()
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied().unwrap_or(0.0)
}

/// Each step's parts, milliseconds, and the time of rendering its hypotheses alone
/// (the evidence model's own crops, nothing compared), measured right after the step.
struct Breakdown {
    evidence: Arc<dyn EvidenceModel>,
    /// Per frame after the warm-up: (step, render alone, evidence beyond rendering,
    /// candidates, bookkeeping).
    parts: Vec<[f64; 5]>,
}

impl Observer<StepReport> for Breakdown {
    fn step(
        &mut self,
        _tracker: usize,
        frame: &Frame,
        record: &Arc<StepRecord<StepReport>>,
    ) -> Result<(), ObserverError> {
        if frame.index < WARM_UP {
            return Ok(());
        }
        let timings = &record.report.timings;
        let poses: Vec<_> = record
            .report
            .particles
            .iter()
            .map(|p| p.camera_from_object)
            .collect();
        let start = Instant::now();
        let rendered = self
            .evidence
            .render_only(frame, &poses)
            .map_err(|e| -> ObserverError { format!("rendering alone: {e}").into() })?;
        let render_ms = start.elapsed().as_secs_f64() * 1e3;
        if !rendered {
            return Err(format!(
                "the `{}` evidence model renders nothing: no render-only time to set against the step",
                self.evidence.name()
            )
            .into());
        }
        self.parts.push([
            timings.total_us / 1e3,
            render_ms,
            (timings.score_us / 1e3 - render_ms).max(0.0),
            timings.candidates_us / 1e3,
            timings.bookkeeping_us() / 1e3,
        ]);
        Ok(())
    }
}

/// Runs `spec` through the run loop with `extra` observers and returns its clock.
fn clocked(
    run: &mut Run<StepReport>,
    extra: Option<&mut dyn Observer<StepReport>>,
) -> Result<Clock> {
    let mut clock = Clock::default();
    match extra {
        Some(o) => run.run_all(&mut [&mut clock, o])?,
        None => run.run_all(&mut [&mut clock])?,
    };
    clock.tick();
    Ok(clock)
}

/// Whole CH-PF steps (scoring included) at N = 50 and N = 200 with the depth evidence
/// (128 × 128 crops), the colour evidence in RGB mode, the learned doubt on the depth
/// model's `L`, and the learned doubt with the embedding likelihood (from each
/// hypothesis' rendering, and from the codebook), the networks on the CPU and, in a
/// build with `learn-wgpu` where an adapter exists, on wgpu: frames per second
/// (the median step of a bare run loop over the tracking sequence's frames after the
/// first ten) and, from a second run of the same spec, the medians of the step's parts.
fn track_figures() -> Result<Vec<TrackFigure>> {
    let mut out = Vec::new();
    let cpu = NetworkDevice::Cpu;
    let mut rows = vec![
        (Mode::Rgbd, EvidenceChoice::Depth, cpu),
        (Mode::Rgb, EvidenceChoice::Rgb, cpu),
    ];
    // The networks on the CPU, and on wgpu where the build has it and an adapter exists.
    let mut devices = vec![cpu];
    if cfg!(feature = "learn-wgpu") {
        match NetworkDevice::Wgpu.device() {
            Ok(_) => devices.push(NetworkDevice::Wgpu),
            Err(e) => eprintln!("bench: no wgpu rows for the networks: {e}"),
        }
    }
    for device in devices {
        rows.extend([
            (Mode::Rgbd, EvidenceChoice::Learned(None), device),
            (Mode::Rgbd, EvidenceChoice::Embedding(None), device),
            (Mode::Rgbd, EvidenceChoice::EmbeddingCodebook(None), device),
        ]);
    }
    for (mode, evidence, device) in rows {
        for n in [50usize, 200] {
            let mut spec = tracking_spec(TrackerSpec::from_names(
                "chpf",
                &TrackerOptions::particles(n),
            )?);
            spec.mode = mode;
            spec.evidence = Some(evidence.clone());
            spec.network_device = device;
            // The frame rate from a run with nothing else in the loop; the breakdown from a
            // second run of the same spec (the same particles), which renders each step's
            // hypotheses again after it.
            let mut run = spec.open_object()?;
            let frame = run.info().spec.sequence.clone();
            let clock = clocked(&mut run, None)?;
            let mut run = spec.open_object()?;
            let mut breakdown = Breakdown {
                evidence: run.subject().evidence.clone(),
                parts: Vec::new(),
            };
            clocked(&mut run, Some(&mut breakdown))?;
            let part = |k: usize| median(breakdown.parts.iter().map(|p| p[k]).collect());
            let (step_ms, render_ms) = (part(0), part(1));
            let steps: Vec<f64> = clock
                .step_ms
                .iter()
                .filter(|(f, _)| *f >= WARM_UP)
                .map(|(_, ms)| *ms)
                .collect();
            out.push(TrackFigure {
                tracker: "chpf".into(),
                particles: n,
                mode: mode.name().into(),
                evidence: evidence.name(),
                network_device: device.name().into(),
                crop: 128,
                frame,
                fps: 1e3 / median(steps).max(1e-9),
                step_ms,
                render_ms,
                evidence_ms: part(2),
                candidates_ms: part(3),
                bookkeeping_ms: part(4),
                step_over_render: step_ms / render_ms.max(1e-9),
            });
        }
    }
    Ok(out)
}

/// Frames skipped before measuring (the filter converges on them).
const WARM_UP: usize = 10;

#[cfg(not(feature = "record"))]
fn record_figures() -> Result<Vec<RecordFigure>> {
    Ok(Vec::new())
}

/// The cost of recording: CH-PF at N = 200 on the tracking sequence, each frame (read,
/// stepped) without and with writing it to a Rerun file (in the system's temporary
/// folder) with and without the images, the three interleaved and repeated
/// [`RECORD_REPEATS`] times; medians over every repetition's frames after the first ten,
/// and of the time spent in the recorder's own calls.
#[cfg(feature = "record")]
fn record_figures() -> Result<Vec<RecordFigure>> {
    let n = 200;
    let spec = tracking_spec(TrackerSpec::from_names(
        "chpf",
        &TrackerOptions::particles(n),
    )?);
    let after_warm_up =
        |clock: &Clock| -> Vec<f64> { clock.frame_ms.iter().skip(WARM_UP).copied().collect() };
    // Unrecorded frame times, and per recorded configuration (with and without the
    // images) its frame times, its recorder's times and its file's bytes per frame.
    let mut unrecorded = Vec::new();
    let mut recorded: [(bool, Vec<f64>, Vec<f64>, f64); 2] = [
        (true, Vec::new(), Vec::new(), 0.0),
        (false, Vec::new(), Vec::new(), 0.0),
    ];
    for _ in 0..RECORD_REPEATS {
        unrecorded.extend(after_warm_up(&clocked(&mut spec.open_object()?, None)?));
        for (images, frame_ms, recorder_ms, bytes_per_frame) in &mut recorded {
            let path = std::env::temp_dir().join(format!(
                "beliefscope-bench-{}-{images}.rrd",
                std::process::id()
            ));
            let mut run = spec.open_object()?;
            let recorder =
                Recorder::open(&RecordTarget::Save(path.clone()), "bench")?.with_images(*images);
            let mut recording = Timed {
                inner: beliefscope::record::RunRecorder::for_object(recorder, &run, true),
                ms: Vec::new(),
            };
            let clock = clocked(&mut run, Some(&mut recording));
            recording.inner.recorder().flush()?;
            let Timed { inner, ms } = recording;
            drop(inner);
            let file_bytes = std::fs::metadata(&path).map(|m| m.len());
            let _ = std::fs::remove_file(&path);
            let clock = clock?;
            *bytes_per_frame = file_bytes? as f64 / clock.step_ms.len().max(1) as f64;
            frame_ms.extend(after_warm_up(&clock));
            recorder_ms.extend(ms.into_iter().skip(WARM_UP));
        }
    }
    let step = median(unrecorded);
    let mut out = Vec::new();
    for (images, frame_ms, recorder_ms, bytes_per_frame) in recorded {
        let frame_ms = median(frame_ms);
        let recorder_ms = median(recorder_ms);
        out.push(RecordFigure {
            tracker: "chpf".into(),
            particles: n,
            images,
            step_ms: step,
            recorded_step_ms: frame_ms,
            record_share: ((frame_ms - step) / frame_ms).max(0.0),
            recorder_ms,
            recorder_share: recorder_ms / frame_ms.max(1e-9),
            bytes_per_frame,
        });
    }
    Ok(out)
}

/// Runs of each recording configuration in [`record_figures`].
#[cfg(feature = "record")]
const RECORD_REPEATS: usize = 3;

/// An observer and the time spent in its calls, per frame (milliseconds).
#[cfg(feature = "record")]
struct Timed<O> {
    inner: O,
    ms: Vec<f64>,
}

#[cfg(feature = "record")]
impl<O: Observer<StepReport>> Observer<StepReport> for Timed<O> {
    fn frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
        let t = Instant::now();
        let r = self.inner.frame(frame);
        self.ms.push(t.elapsed().as_secs_f64() * 1e3);
        r
    }

    fn step(
        &mut self,
        tracker: usize,
        frame: &Frame,
        record: &Arc<StepRecord<StepReport>>,
    ) -> Result<(), ObserverError> {
        let t = Instant::now();
        let r = self.inner.step(tracker, frame, record);
        if let Some(last) = self.ms.last_mut() {
            *last += t.elapsed().as_secs_f64() * 1e3;
        }
        r
    }

    fn failed(&mut self, tracker: usize, frame: usize, error: &str) {
        self.inner.failed(tracker, frame, error);
    }
}

/// Repeats `f` for about `seconds` (at least three times) and returns the median duration
/// of one call, seconds.
fn median_time(seconds: f64, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 3 || start.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64());
        if times.len() >= 100_000 {
            break;
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

fn render_figures(
    seconds: f64,
    out: &mut Vec<RenderFigure>,
    renderer: &mut dyn Renderer,
    instructions: Option<&str>,
    configurations: &[(u32, usize)],
) -> Result<()> {
    let mut crops = DepthCrops::new();
    for &(crop, n) in configurations {
        let (mesh, camera, poses) = reference_case(crop, n, 7);
        let t = median_time(seconds, || {
            renderer
                .render(&mesh, CropCameras::Shared(&camera), &poses, &mut crops)
                .map_err(Into::into)
        })?;
        out.push(RenderFigure {
            backend: renderer.name().to_string(),
            instructions: instructions.map(str::to_string),
            crop,
            particles: n,
            triangles: mesh.triangle_count(),
            hypotheses_per_s: n as f64 / t,
        });
    }
    Ok(())
}

fn filter_figures(seconds: f64) -> Result<Vec<FilterFigure>> {
    let scenario = AnalyticScenario::generate(
        AnalyticScenarioParams {
            frames: 21,
            ..AnalyticScenarioParams::default()
        },
        0,
    );
    let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
    let truth = scenario.frames[0]
        .ground_truth("banana")
        .copied()
        .unwrap_or_default();
    let mut out = Vec::new();
    for rule in ["chpf", "none", "fixed", "augmcl", "e2e"] {
        let Some(rule_config) = RuleConfig::default_for(rule) else {
            continue;
        };
        let n = 1000;
        let config = TrackerConfig {
            particles: n,
            ..TrackerConfig::with_rule(rule_config)
        };
        let mut filter = ParticleFilter::new(rule, config, "banana", model.clone(), 0)?
            .with_initial(Box::new(GaussianCandidate {
                mean: truth,
                params: GaussianParams {
                    translation_sigma_m: 0.01,
                    rotation_sigma_rad: 0.1,
                },
            }));
        let mut evidence = Vec::new();
        for frame in &scenario.frames[..20] {
            evidence = filter.step(frame)?.evidence.to_vec();
        }
        // Everything but scoring: predict and update against a fixed scoring.
        let mut frame = scenario.frames[20].clone();
        // Sized for `median_time`'s most calls, so that no push reallocates while timed.
        let mut parts: [Vec<f64>; 5] = std::array::from_fn(|_| Vec::with_capacity(100_001));
        let t = median_time(seconds, || {
            frame.index += 1;
            frame.time_s += 1.0 / 30.0;
            filter.predict(&frame)?;
            let t = filter.update(&frame, &evidence)?.timings;
            let values = [
                t.rule_us,
                t.draw_us - t.candidates_us,
                t.candidates_us,
                t.motion_us,
                t.weigh_us,
            ];
            for (part, value) in parts.iter_mut().zip(values) {
                part.push(value);
            }
            Ok(())
        })?;
        // The first call is `median_time`'s untimed warm-up.
        let [rule_us, resample_us, candidates_us, motion_us, weigh_us] =
            parts.map(|mut p| median(p.split_off(1.min(p.len()))));
        out.push(FilterFigure {
            rule: rule.to_string(),
            particles: n,
            bookkeeping_us: t * 1e6,
            rule_us,
            resample_us,
            candidates_us,
            motion_us,
            weigh_us,
        });
    }
    Ok(out)
}

/// WAGER-DNBP on the humanoid's 29-link graph (`builtin:lumber/pole/lateral-walk`, the
/// potentials learnt from the training split): the median step of the run loop over
/// frames 3 to 7, with each unary.
fn bp_figures() -> Result<Vec<BpFigure>> {
    use beliefscope::run::UnaryChoice;
    let mut out = Vec::new();
    for (unary, particles) in [
        (UnaryChoice::Shape, 100),
        (UnaryChoice::Shape, 200),
        (UnaryChoice::Learned(None), 100),
        (UnaryChoice::Learned(None), 200),
    ] {
        let spec = RunSpec {
            sequence: "builtin:lumber/pole/lateral-walk".into(),
            trackers: TrackerSpec::from_names("wager", &TrackerOptions::particles(particles))?,
            frames: Some(8),
            unary: unary.clone(),
            ..RunSpec::default()
        };
        let mut run = spec.open_articulated(None)?;
        let nodes = run.subject().links.len();
        let mut clock = Clock::default();
        run.run_all(&mut [&mut clock])?;
        let steps: Vec<f64> = clock
            .step_ms
            .iter()
            .filter(|(f, _)| *f >= 3)
            .map(|(_, ms)| *ms)
            .collect();
        out.push(BpFigure {
            tracker: "wager".into(),
            unary: unary.name(),
            unary_ms: 1e3 * unary_seconds(&spec, particles)?,
            particles,
            nodes,
            fps: 1e3 / median(steps).max(1e-9),
        });
    }
    Ok(out)
}

/// The spec's unary alone: the median time to score `particles` hypotheses per link (each
/// link's centre moved by up to 30 cm along each axis) on frame 7 of the spec's sequence.
fn unary_seconds(spec: &RunSpec, particles: usize) -> Result<f64> {
    use beliefscope::bp::{SphereEvidence, link_radii};
    use beliefscope::dataset::Sequence;
    use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
    use rand::{Rng, SeedableRng};
    let robot = spec.load_robot()?;
    let name = spec.sequence.trim_start_matches("builtin:");
    let scenario = LumberScenario::named(name)
        .ok_or_else(|| anyhow::anyhow!("no built-in sequence {name}"))?;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    let frame = seq.frame(7)?;
    let depth = frame
        .depth
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("{name} frame 7 has no depth"))?;
    let centres = robot.link_centres(&seq.labels(7)?.0);
    let mut rng = beliefscope::filter::FilterRng::seed_from_u64(7);
    let hypotheses: Vec<Vec<glam::Vec3>> = centres
        .iter()
        .map(|&c| {
            (0..particles)
                .map(|_| {
                    let mut r = || rng.random_range(-0.3f32..0.3);
                    c + glam::Vec3::new(r(), r(), r())
                })
                .collect()
        })
        .collect();
    let camera = frame.camera;
    match spec.unary.load(&robot, spec.point, spec.network_device)? {
        Some(unary) => median_time(0.3, || {
            for (s, xs) in hypotheses.iter().enumerate() {
                std::hint::black_box(unary.score(&camera, depth.depth_m(), s, xs)?);
            }
            Ok(())
        }),
        None => {
            let model = spec.potentials_model(&robot)?.0;
            let radii = link_radii(&robot);
            let evidence = SphereEvidence::default();
            median_time(0.3, || {
                for (s, xs) in hypotheses.iter().enumerate() {
                    for &x in xs {
                        std::hint::black_box(evidence.score(
                            &camera,
                            depth.depth_m(),
                            x,
                            radii[s],
                            model.shapes.get(s),
                        ));
                    }
                }
                Ok(())
            })
        }
    }
}

/// Labelling (ch. 4.5) on `builtin:lumber/pole/lateral-walk` written as a recording
/// (640×360, 60 frames, the simulated EKF): the registration of frame 0 and each pipeline
/// over the whole sequence.
fn label_figures(seconds: f64) -> Result<Vec<LabelFigure>> {
    use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
    use beliefscope::dataset::recorded::{
        ClickFile, EkfDrift, RecordedSequence, write_recorded_sequence,
    };
    use beliefscope::label::{LabelParams, Pipeline, label_sequence, register_frame};
    let dir = std::env::temp_dir().join(format!("beliefscope-bench-label-{}", std::process::id()));
    let robot = beliefscope::robot::humanoid()?;
    let scenario = LumberScenario::named("lumber/pole/lateral-walk")
        .ok_or_else(|| anyhow::anyhow!("no built-in lumber/pole/lateral-walk"))?;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    let frames = write_recorded_sequence(&dir, &seq, 60, &EkfDrift::default())?;
    let measure = || -> Result<Vec<LabelFigure>> {
        let recorded = RecordedSequence::open(&dir)?;
        let clicks: ClickFile =
            serde_json::from_str(&std::fs::read_to_string(dir.join("pairs.json"))?)?;
        let params = LabelParams::default();
        let mut out = vec![LabelFigure {
            what: "registration".into(),
            frames: 1,
            ms: 1e3
                * median_time(seconds, || {
                    register_frame(&recorded, &robot, &clicks, &params)?;
                    Ok(())
                })?,
        }];
        let registration = register_frame(&recorded, &robot, &clicks, &params)?;
        for pipeline in Pipeline::ALL {
            let params = LabelParams {
                pipeline,
                ..LabelParams::default()
            };
            out.push(LabelFigure {
                what: pipeline.name().into(),
                frames,
                ms: 1e3
                    * median_time(seconds, || {
                        label_sequence(&recorded, &robot, &registration, &params)?;
                        Ok(())
                    })?,
            });
        }
        Ok(out)
    };
    let result = measure();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

#[cfg(not(feature = "app"))]
fn app_figure(_seconds: f64) -> Result<Option<AppFigure>> {
    Ok(None)
}

/// The debugger playing the built-in default (three trackers, N = 200) as fast as they
/// track, in egui_kittest's harness: how long each UI frame takes while the worker steps.
#[cfg(feature = "app")]
fn app_figure(seconds: f64) -> Result<Option<AppFigure>> {
    use beliefscope::app::{App, Panel};
    let spec = RunSpec::debugger_default();
    let mut app = App::new(&spec, || {})?;
    app.settings.playback_fps = 1000.0;
    app.toggle_play();
    let trackers = app.tracker_names().len();
    let mut harness = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_ui_state(|ui, app: &mut App| Panel::Main.show(app, ui), app);
    // The first frames build the font atlas and upload the first images: not counted.
    for _ in 0..5 {
        harness.step();
    }
    let started = Instant::now();
    let mut frame_ms = Vec::new();
    let duration = seconds.max(2.0);
    while started.elapsed().as_secs_f64() < duration && harness.state().playing() {
        let t = Instant::now();
        harness.step();
        frame_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let tracked = harness.state().current_frame();
    frame_ms.sort_by(f64::total_cmp);
    Ok(Some(AppFigure {
        trackers,
        particles: spec.trackers.first().map_or(0, |t| t.particles()),
        ui_frames: frame_ms.len(),
        ui_frame_ms_median: at_percent(&frame_ms, 50).unwrap_or(0.0),
        ui_frame_ms_p99: at_percent(&frame_ms, 99).unwrap_or(0.0),
        ui_frame_ms_max: at_percent(&frame_ms, 100).unwrap_or(0.0),
        tracked_frames_per_s: tracked as f64 / elapsed,
    }))
}

/// The debugger on a long sequence: memory once every frame is tracked, and scrubs.
#[derive(Serialize)]
struct LongFigure {
    sequence: String,
    frames: usize,
    trackers: Vec<String>,
    particles: usize,
    /// Wall time from opening the debugger until every tracker has every frame, seconds
    /// (the jumps made meanwhile included).
    tracking_s: f64,
    /// Resident memory of the process before the debugger opened, MB (`None` where
    /// `/proc/self/status` cannot be read: not Linux).
    rss_before_mb: Option<f64>,
    /// Resident memory once every frame is tracked, MB.
    rss_mb: Option<f64>,
    /// The process's peak resident memory (the kernel's high-water mark), MB.
    peak_rss_mb: Option<f64>,
    /// Scrubs measured: jumps to frames spread evenly over the tracked range.
    scrubs: usize,
    /// From the jump to the end of the first UI frame that lays out the frame's image
    /// (egui's pass in the harness: the texture is registered, nothing is painted on a
    /// GPU, so these are lower bounds for a window): median, 99th percentile and slowest,
    /// milliseconds.
    scrub_ms_median: f64,
    scrub_ms_p99: f64,
    scrub_ms_max: f64,
    /// The same jumps again with the UI drawn at 60 Hz, as a window draws: UI frames after
    /// the one the jump is made in until the image is drawn (0: in that frame; 1: the
    /// next), the most over the jumps.
    scrub_ui_frames_late_max: usize,
    /// Of those paced jumps, how many found the image not yet in hand in their own UI
    /// frame (it had to be read or generated again: the run keeps 12 frames, the UI the
    /// 3 on either side of the current one).
    scrub_reads: usize,
    /// One UI frame's time while scrubbing (median), milliseconds.
    ui_frame_ms_median: f64,
    /// Jumps to frames already tracked made while the trackers were still running to the
    /// end (a frame load stops the run at the next frame, then it goes on), unpaced.
    scrubs_while_tracking: usize,
    /// Their latency until the image is laid out: median and slowest, milliseconds
    /// (`None` when the sequence was too short to make any).
    scrub_while_tracking_ms_median: Option<f64>,
    scrub_while_tracking_ms_max: Option<f64>,
}

/// Jumps made while the trackers run.
#[cfg(feature = "app")]
const WHILE_TRACKING: usize = 50;

/// A line of `/proc/self/status` in kB (`VmRSS`, `VmHWM`) as MB; `None` off Linux.
#[cfg(feature = "app")]
fn proc_status_mb(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line
        .trim_start_matches(key)
        .trim_start_matches(':')
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1e3)
}

#[cfg(not(feature = "app"))]
fn long_figure(_frames: Option<usize>) -> Result<LongFigure> {
    anyhow::bail!("--long-sequence measures the debugger: this build has no `app` feature")
}

/// CH-PF, SRL and AugMCL at N = 200 (the debugger's default trackers) over
/// `builtin:long-pole`, in the debugger itself (egui_kittest's harness, no GPU): every
/// frame tracked on its worker, then 40 jumps to frames spread over the sequence, each
/// timed until a UI frame has drawn the frame's image.
#[cfg(feature = "app")]
fn long_figure(frames: Option<usize>) -> Result<LongFigure> {
    use beliefscope::app::{App, Panel};
    let rss_before_mb = proc_status_mb("VmRSS");
    let started = Instant::now();
    let spec = RunSpec {
        sequence: "builtin:long-pole".into(),
        frames,
        ..RunSpec::debugger_default()
    };
    let mut app = App::new(&spec, || {})?;
    let len = app.len();
    anyhow::ensure!(len > 0, "{} has no frames", spec.sequence);
    let trackers = app.tracker_names().to_vec();
    app.go_to(len - 1);
    let mut harness = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_ui_state(|ui, app: &mut App| Panel::Main.show(app, ui), app);
    // While the trackers run to the end: jumps back to frames already tracked, once a
    // quarter of the sequence is, each timed until its image is laid out.
    let tracked = |app: &App| {
        (0..app.tracker_names().len())
            .map(|t| app.records(t).len())
            .min()
            .unwrap_or(0)
    };
    while tracked(harness.state()) < (len / 4).max(1) && harness.state().busy() {
        harness.step();
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let mut while_tracking_ms = Vec::new();
    for i in 0..WHILE_TRACKING {
        let done = tracked(harness.state());
        if done < 2 || done >= len {
            break;
        }
        let target = (i * 17) % WHILE_TRACKING * (done - 1) / (WHILE_TRACKING - 1);
        let t = Instant::now();
        harness.state_mut().go_to(target);
        while !harness.state().frame_loaded() && t.elapsed().as_secs_f64() < 60.0 {
            harness.step();
            if let Some(e) = harness.state().messages().first() {
                anyhow::bail!("frame {target}: {e}");
            }
        }
        while_tracking_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    while_tracking_ms.sort_by(f64::total_cmp);
    harness.state_mut().wait_idle();
    let tracking_s = started.elapsed().as_secs_f64();
    if let Some(e) = harness.state().messages().first() {
        anyhow::bail!("tracking {}: {e}", spec.sequence);
    }
    for _ in 0..5 {
        harness.step();
    }
    let rss_mb = proc_status_mb("VmRSS");
    // Jumps to evenly spaced frames in a scrambled order (a stride coprime to their
    // number, so each is visited once and, on a long sequence, far from the one before):
    // first with UI frames drawn back to back (the latency), then paced at 60 Hz (how
    // many UI frames late the image is).
    let scrubs = 200usize;
    let target = |i: usize| ((i * 17) % scrubs) * (len - 1) / (scrubs - 1);
    let ui_frame = std::time::Duration::from_secs_f64(1.0 / 60.0);
    let mut scrub_ms = Vec::new();
    let mut ui_ms = Vec::new();
    let mut most_late = 0;
    let mut reads = 0;
    for paced in [false, true] {
        for i in 0..scrubs {
            let t = Instant::now();
            // The jump is made in UI frame 0 (as a click would be), which is drawn.
            harness.state_mut().go_to(target(i));
            let mut late = 0;
            loop {
                let f = Instant::now();
                harness.step();
                ui_ms.push(f.elapsed().as_secs_f64() * 1e3);
                if harness.state().frame_loaded() || t.elapsed().as_secs_f64() > 10.0 {
                    break;
                }
                late += 1;
                if paced {
                    std::thread::sleep(ui_frame.saturating_sub(f.elapsed()));
                }
            }
            anyhow::ensure!(
                harness.state().frame_loaded(),
                "frame {} was not shown within 10 s",
                target(i)
            );
            if paced {
                most_late = most_late.max(late);
                reads += usize::from(late > 0);
            } else {
                scrub_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    scrub_ms.sort_by(f64::total_cmp);
    Ok(LongFigure {
        sequence: spec.sequence.clone(),
        frames: len,
        trackers,
        particles: spec.trackers.first().map_or(0, |t| t.particles()),
        tracking_s,
        rss_before_mb,
        rss_mb,
        peak_rss_mb: proc_status_mb("VmHWM"),
        scrubs,
        scrub_ms_median: at_percent(&scrub_ms, 50).unwrap_or(0.0),
        scrub_ms_p99: at_percent(&scrub_ms, 99).unwrap_or(0.0),
        scrub_ms_max: at_percent(&scrub_ms, 100).unwrap_or(0.0),
        scrub_ui_frames_late_max: most_late,
        scrub_reads: reads,
        scrubs_while_tracking: while_tracking_ms.len(),
        scrub_while_tracking_ms_median: at_percent(&while_tracking_ms, 50),
        scrub_while_tracking_ms_max: at_percent(&while_tracking_ms, 100),
        ui_frame_ms_median: median(ui_ms),
    })
}

/// `beliefscope bench --long-sequence`: the debugger's memory and scrubs on a long
/// sequence, alone in its process so that the peak is its own.
pub(crate) fn long_sequence(json: bool, frames: Option<usize>, out: &mut impl Write) -> Result<()> {
    let f = long_figure(frames)?;
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&f)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "debugger on {}: {} frames, {} at N = {}, tracked (with the jumps meanwhile) in {:.1} s",
        f.sequence,
        f.frames,
        f.trackers.join(", "),
        f.particles,
        f.tracking_s
    )?;
    let mb = |v: Option<f64>| v.map_or("unavailable".to_string(), |v| format!("{v:.0} MB"));
    writeln!(
        out,
        "resident memory: {} before opening, {} with every frame tracked, peak {}",
        mb(f.rss_before_mb),
        mb(f.rss_mb),
        mb(f.peak_rss_mb)
    )?;
    writeln!(
        out,
        "{} jumps to tracked frames, until the image is laid out: median {:.1} ms, p99 {:.1} ms, slowest {:.1} ms",
        f.scrubs, f.scrub_ms_median, f.scrub_ms_p99, f.scrub_ms_max,
    )?;
    writeln!(
        out,
        "with the UI at 60 Hz: at most {} UI frame{} late; {} of the {} jumps read their frame again (one UI frame's layout: {:.1} ms, no GPU)",
        f.scrub_ui_frames_late_max,
        if f.scrub_ui_frames_late_max == 1 {
            ""
        } else {
            "s"
        },
        f.scrub_reads,
        f.scrubs,
        f.ui_frame_ms_median
    )?;
    if let (Some(median), Some(max)) = (
        f.scrub_while_tracking_ms_median,
        f.scrub_while_tracking_ms_max,
    ) {
        writeln!(
            out,
            "{} jumps back to tracked frames while the trackers ran on: median {median:.1} ms, slowest {max:.1} ms",
            f.scrubs_while_tracking
        )?;
    }
    Ok(())
}

pub(crate) fn run(json: bool, seconds: f64, out: &mut impl Write) -> Result<()> {
    let seconds = seconds.clamp(0.01, 60.0);
    let mut render = Vec::new();
    // Every crop size with every batch size.
    let all: Vec<(u32, usize)> = [64u32, 128, 256]
        .into_iter()
        .flat_map(|crop| [50usize, 200, 1000].map(|n| (crop, n)))
        .collect();
    let mut cpu = CpuRenderer::new();
    let instructions = cpu.instructions();
    render_figures(seconds, &mut render, &mut cpu, Some(instructions), &all)?;
    if instructions != "baseline" {
        // The same code without wider vector instructions, as on a CPU that lacks them.
        let mut baseline = CpuRenderer::baseline();
        render_figures(
            seconds,
            &mut render,
            &mut baseline,
            Some("baseline"),
            &[(128, 200)],
        )?;
    }
    #[cfg(feature = "gpu")]
    let gpu_adapter = match WgpuRenderer::new() {
        Ok(mut gpu) => {
            let name = gpu.adapter_name().to_string();
            render_figures(seconds, &mut render, &mut gpu, None, &all)?;
            Some(name)
        }
        Err(e) => {
            eprintln!("wgpu figures skipped: {e}");
            None
        }
    };
    #[cfg(not(feature = "gpu"))]
    let gpu_adapter: Option<String> = None;
    let figures = Figures {
        threads: rayon::current_num_threads(),
        gpu_adapter,
        render,
        filter: filter_figures(seconds)?,
        track: track_figures()?,
        record: record_figures()?,
        app: app_figure(seconds)?,
        articulated: bp_figures()?,
        label: label_figures(seconds)?,
    };
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&figures)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "renderer: reference case, {} threads{}",
        figures.threads,
        figures
            .gpu_adapter
            .as_ref()
            .map(|a| format!(", wgpu on {a}"))
            .unwrap_or_default()
    )?;
    writeln!(
        out,
        "{:<11} {:>5} {:>9} {:>9} {:>16}",
        "backend", "crop", "particles", "triangles", "hypotheses/s"
    )?;
    for r in &figures.render {
        writeln!(
            out,
            "{:<11} {:>5} {:>9} {:>9} {:>16.0}",
            match &r.instructions {
                Some(i) => format!("{}/{i}", r.backend),
                None => r.backend.clone(),
            },
            r.crop,
            r.particles,
            r.triangles,
            r.hypotheses_per_s
        )?;
    }
    writeln!(
        out,
        "filter bookkeeping (everything but scoring), converged analytic set"
    )?;
    writeln!(
        out,
        "{:<8} {:>9} {:>14} {:>6} {:>9} {:>11} {:>7} {:>6}",
        "rule", "particles", "microseconds", "rule", "resample", "candidates", "motion", "weigh"
    )?;
    for f in &figures.filter {
        writeln!(
            out,
            "{:<8} {:>9} {:>14.1} {:>6.1} {:>9.1} {:>11.1} {:>7.1} {:>6.1}",
            f.rule,
            f.particles,
            f.bookkeeping_us,
            f.rule_us,
            f.resample_us,
            f.candidates_us,
            f.motion_us,
            f.weigh_us
        )?;
    }
    if let Some(first) = figures.track.first() {
        writeln!(
            out,
            "tracking (whole steps; depth evidence on {0}×{0} crops, rgb: the colour evidence on the same crops in RGB mode, learned: its L and the classifier's C on {2}×{2}, embedding: the autoencoder's L and the same C, embedding-codebook: that L read from the codebook; nets: where the networks ran) on {1}",
            first.crop,
            first.frame,
            beliefscope::learn::Architecture::default().side_px
        )?;
    }
    writeln!(
        out,
        "{:<8} {:>9} {:>6} {:>18} {:>5} {:>10} {:>8} {:>9} {:>11} {:>13} {:>14} {:>13}",
        "tracker",
        "particles",
        "mode",
        "evidence",
        "nets",
        "frames/s",
        "step_ms",
        "render_ms",
        "evidence_ms",
        "candidates_ms",
        "bookkeeping_ms",
        "step/render"
    )?;
    for t in &figures.track {
        writeln!(
            out,
            "{:<8} {:>9} {:>6} {:>18} {:>5} {:>10.1} {:>8.2} {:>9.2} {:>11.2} {:>13.2} {:>14.3} {:>13.2}",
            t.tracker,
            t.particles,
            t.mode,
            t.evidence,
            t.network_device,
            t.fps,
            t.step_ms,
            t.render_ms,
            t.evidence_ms,
            t.candidates_ms,
            t.bookkeeping_ms,
            t.step_over_render
        )?;
    }
    writeln!(out, "recording to an .rrd file (same frame, 128×128 crops)")?;
    writeln!(
        out,
        "{:<8} {:>9} {:>7} {:>10} {:>12} {:>13} {:>12} {:>15} {:>12}",
        "tracker",
        "particles",
        "images",
        "step_ms",
        "recorded_ms",
        "record_share",
        "recorder_ms",
        "recorder_share",
        "kB_per_frame"
    )?;
    for r in &figures.record {
        writeln!(
            out,
            "{:<8} {:>9} {:>7} {:>10.2} {:>12.2} {:>12.1}% {:>12.2} {:>14.1}% {:>12.1}",
            r.tracker,
            r.particles,
            if r.images { "yes" } else { "no" },
            r.step_ms,
            r.recorded_step_ms,
            100.0 * r.record_share,
            r.recorder_ms,
            100.0 * r.recorder_share,
            r.bytes_per_frame / 1e3
        )?;
    }
    for b in &figures.articulated {
        writeln!(
            out,
            "articulated: {} ({} unary) on the {}-link graph, {} particles per node: {:.2} frames/s (the unary alone {:.1} ms a frame)",
            b.tracker, b.unary, b.nodes, b.particles, b.fps, b.unary_ms
        )?;
    }
    for l in &figures.label {
        writeln!(
            out,
            "labelling lumber/pole/lateral-walk (640×360): {} over {} frame{}: {:.1} ms",
            l.what,
            l.frames,
            if l.frames == 1 { "" } else { "s" },
            l.ms
        )?;
    }
    let Some(a) = &figures.app else {
        return Ok(());
    };
    writeln!(
        out,
        "debugger playing builtin:occluded-mug, {} trackers at N = {}: {} UI frames, median {:.2} ms, p99 {:.2} ms, slowest {:.2} ms, {:.1} frames tracked/s",
        a.trackers,
        a.particles,
        a.ui_frames,
        a.ui_frame_ms_median,
        a.ui_frame_ms_p99,
        a.ui_frame_ms_max,
        a.tracked_frames_per_s
    )?;
    Ok(())
}
