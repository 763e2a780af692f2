//! `beliefscope bench`: the renderer's reference case and the filter's bookkeeping,
//! measured on this machine.

use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::YcbVideoScene;
use beliefscope::dataset::{Frame, Sequence};
use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams};
use beliefscope::filter::{GaussianCandidate, GaussianParams, RuleConfig};
use beliefscope::mesh::{TriangleMesh, load_obj};
use beliefscope::record::{RecordTarget, Recorder};
use beliefscope::render::{
    CpuRenderer, CropCameras, DepthCrops, Renderer, WgpuRenderer, reference_case,
};
use beliefscope::{EvidenceModel, ParticleFilter, TrackerConfig};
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
    bookkeeping_us: f64,
}

#[derive(Serialize)]
struct TrackFigure {
    tracker: String,
    particles: usize,
    mode: String,
    crop: u32,
    /// Where the frame came from.
    frame: String,
    fps: f64,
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
    /// The share of a recorded frame's time spent recording.
    record_share: f64,
}

#[derive(Serialize)]
struct BpFigure {
    tracker: String,
    /// Particles per node.
    particles: usize,
    /// Nodes (links) of the graph.
    nodes: usize,
    fps: f64,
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
    record: Vec<RecordFigure>,
    app: AppFigure,
    articulated: Vec<BpFigure>,
}

/// A frame and its object's mesh: a real YCB-Video frame when `../shared/data` is there
/// (scene 0001, the sugar box), else a built-in one (banana-flip).
fn tracking_frame() -> Result<(String, Frame, String, TriangleMesh)> {
    let scene = std::path::Path::new("../shared/data/ycbv/scenes/0001");
    if scene.is_dir() {
        let scene = YcbVideoScene::open(scene, None)?;
        let object = "004_sugar_box".to_string();
        let mesh = load_obj(&scene.model_dir(&object).join("textured_simple.obj"))?;
        return Ok((
            "YCB-Video 0001/000001".into(),
            scene.frame(0)?,
            object,
            mesh,
        ));
    }
    let sequence = SynthSequence::new(
        SynthScenario::named("banana-flip").context("the built-in banana-flip scenario")?,
    )?;
    let mesh = sequence
        .mesh("banana")
        .cloned()
        .context("the banana mesh")?;
    Ok((
        "builtin:banana-flip frame 0".into(),
        sequence.frame(0)?,
        "banana".into(),
        mesh,
    ))
}

/// Frames per second of whole CH-PF steps (scoring included) with depth evidence on
/// 128 × 128 crops, at N = 50 and N = 200, once the filter has run ten frames.
fn track_figures(seconds: f64) -> Result<Vec<TrackFigure>> {
    let (source, frame, object, mesh) = tracking_frame()?;
    let crop = 128;
    let model: Arc<dyn EvidenceModel> = Arc::new(DepthEvidence::new(
        &mesh,
        DepthEvidenceParams {
            crop_px: crop,
            ..DepthEvidenceParams::default()
        },
    ));
    let mut out = Vec::new();
    for n in [50usize, 200] {
        let config = TrackerConfig {
            particles: n,
            ..TrackerConfig::with_rule(RuleConfig::default_for("chpf").context("chpf")?)
        };
        let mut filter = ParticleFilter::new("chpf", config, &object, model.clone(), 0)?;
        let mut f = warm_up(&mut filter, &frame)?;
        let t = median_time(seconds, || {
            filter.step(&f)?;
            next(&mut f);
            Ok(())
        })?;
        out.push(TrackFigure {
            tracker: "chpf".into(),
            particles: n,
            mode: "rgbd".into(),
            crop,
            frame: source.clone(),
            fps: 1.0 / t,
        });
    }
    Ok(out)
}

/// The cost of recording: CH-PF at N = 200 on the tracking frame, stepped with and
/// without writing each step to a Rerun file (in the system's temporary folder).
fn record_figures(seconds: f64) -> Result<Vec<RecordFigure>> {
    let (_, frame, object, mesh) = tracking_frame()?;
    let depth = Arc::new(DepthEvidence::new(
        &mesh,
        DepthEvidenceParams {
            crop_px: 128,
            ..DepthEvidenceParams::default()
        },
    ));
    let model: Arc<dyn EvidenceModel> = depth.clone();
    let n = 200;
    let config = TrackerConfig {
        particles: n,
        ..TrackerConfig::with_rule(RuleConfig::default_for("chpf").context("chpf")?)
    };
    let mut filter = ParticleFilter::new("chpf", config, &object, model, 0)?;
    let mut f = warm_up(&mut filter, &frame)?;
    let step = median_time(seconds, || {
        filter.step(&f)?;
        next(&mut f);
        Ok(())
    })?;
    let mut out = Vec::new();
    for images in [true, false] {
        let path = std::env::temp_dir().join(format!(
            "beliefscope-bench-{}-{images}.rrd",
            std::process::id()
        ));
        let recorder =
            Recorder::open(&RecordTarget::Save(path.clone()), "bench")?.with_images(images);
        recorder.log_scene(
            &f.camera,
            &[(object.as_str(), &mesh)],
            &[("chpf", object.as_str())],
        )?;
        let recorded = median_time(seconds, || {
            let report = filter.step(&f)?;
            recorder.log_frame(&f)?;
            recorder.log_step(&report, &f.camera, 0)?;
            if let Some(best) = report.best()
                && let Some(e) = depth.explain(&f, &best.camera_from_object)?
            {
                recorder.log_explanation("chpf", &e)?;
            }
            recorder.log_error("chpf", 0.0, 0.0)?;
            next(&mut f);
            Ok(())
        });
        recorder.flush()?;
        drop(recorder);
        let _ = std::fs::remove_file(&path);
        let recorded = recorded?;
        out.push(RecordFigure {
            tracker: "chpf".into(),
            particles: n,
            images,
            step_ms: step * 1e3,
            recorded_step_ms: recorded * 1e3,
            record_share: ((recorded - step) / recorded).max(0.0),
        });
    }
    Ok(out)
}

/// The next frame in time: the same images one step of 30 Hz later.
fn next(f: &mut Frame) {
    f.index += 1;
    f.time_s += 1.0 / 30.0;
}

/// Runs `filter` ten frames on `frame` (repeated), so that it is measured converged;
/// returns the frame to go on with.
fn warm_up(filter: &mut ParticleFilter, frame: &Frame) -> Result<Frame> {
    let mut f = frame.clone();
    for _ in 0..10 {
        filter.step(&f)?;
        next(&mut f);
    }
    Ok(f)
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
            evidence = filter.step(frame)?.evidence;
        }
        // Everything but scoring: predict and update against a fixed scoring.
        let mut frame = scenario.frames[20].clone();
        let t = median_time(seconds, || {
            frame.index += 1;
            frame.time_s += 1.0 / 30.0;
            filter.predict(&frame)?;
            filter.update(&frame, &evidence)?;
            Ok(())
        })?;
        out.push(FilterFigure {
            rule: rule.to_string(),
            particles: n,
            bookkeeping_us: t * 1e6,
        });
    }
    Ok(out)
}

/// Measures and prints the figures.
/// WAGER-DNBP on the humanoid's 29-link graph (`builtin:lumber/pole/lateral-walk`, the
/// potentials learnt from the training split), whole frames after three warm-up frames.
fn bp_figures(seconds: f64) -> Result<Vec<BpFigure>> {
    use beliefscope::bp::{BpParams, BpRule, BpTracker, PairwiseModel};
    use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
    let robot = beliefscope::robot::humanoid()?;
    let model = PairwiseModel::learn_lumber_train(&robot)?;
    let scenario = LumberScenario::named("lumber/pole/lateral-walk")
        .context("the built-in LUMBER sequence")?;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    let frames: Vec<Frame> = (0..8).map(|k| seq.frame(k)).collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    for particles in [100, 200] {
        let params = BpParams {
            particles,
            ..BpParams::default()
        };
        let mut t = BpTracker::new("wager", &robot, model.clone(), BpRule::Wager, params, 0)?;
        for f in &frames[..3] {
            t.step(f)?;
        }
        let mut k = 3;
        let started = Instant::now();
        let mut steps = 0usize;
        while steps == 0 || started.elapsed().as_secs_f64() < seconds {
            t.step(&frames[k])?;
            k = if k + 1 < frames.len() { k + 1 } else { 3 };
            steps += 1;
        }
        out.push(BpFigure {
            tracker: "wager".into(),
            particles,
            nodes: robot.links.len(),
            fps: steps as f64 / started.elapsed().as_secs_f64(),
        });
    }
    Ok(out)
}

/// The debugger playing the built-in default (three trackers, N = 200) as fast as they
/// track, in egui_kittest's harness: how long each UI frame takes while the worker steps.
fn app_figure(seconds: f64) -> Result<AppFigure> {
    use beliefscope::app::{App, AppOptions, Panel};
    let options = AppOptions::default();
    let mut app = App::new(&options, || {})?;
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
    Ok(AppFigure {
        trackers,
        particles: options.particles.unwrap_or_default(),
        ui_frames: frame_ms.len(),
        ui_frame_ms_median: frame_ms.get(frame_ms.len() / 2).copied().unwrap_or(0.0),
        ui_frame_ms_p99: frame_ms
            .get(frame_ms.len() * 99 / 100)
            .copied()
            .unwrap_or(0.0),
        ui_frame_ms_max: frame_ms.last().copied().unwrap_or(0.0),
        tracked_frames_per_s: tracked as f64 / elapsed,
    })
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
    let figures = Figures {
        threads: rayon::current_num_threads(),
        gpu_adapter,
        render,
        filter: filter_figures(seconds)?,
        track: track_figures(seconds)?,
        record: record_figures(seconds)?,
        app: app_figure(seconds)?,
        articulated: bp_figures(seconds)?,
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
        "{:<8} {:>9} {:>14}",
        "rule", "particles", "microseconds"
    )?;
    for f in &figures.filter {
        writeln!(
            out,
            "{:<8} {:>9} {:>14.1}",
            f.rule, f.particles, f.bookkeeping_us
        )?;
    }
    if let Some(first) = figures.track.first() {
        writeln!(
            out,
            "tracking (whole steps, depth evidence on {0}×{0} crops) on {1}",
            first.crop, first.frame
        )?;
    }
    writeln!(
        out,
        "{:<8} {:>9} {:>6} {:>10}",
        "tracker", "particles", "mode", "frames/s"
    )?;
    for t in &figures.track {
        writeln!(
            out,
            "{:<8} {:>9} {:>6} {:>10.1}",
            t.tracker, t.particles, t.mode, t.fps
        )?;
    }
    writeln!(out, "recording to an .rrd file (same frame, 128×128 crops)")?;
    writeln!(
        out,
        "{:<8} {:>9} {:>7} {:>10} {:>14} {:>14}",
        "tracker", "particles", "images", "step_ms", "recorded_ms", "record_share"
    )?;
    for r in &figures.record {
        writeln!(
            out,
            "{:<8} {:>9} {:>7} {:>10.2} {:>14.2} {:>13.1}%",
            r.tracker,
            r.particles,
            if r.images { "yes" } else { "no" },
            r.step_ms,
            r.recorded_step_ms,
            100.0 * r.record_share
        )?;
    }
    for b in &figures.articulated {
        writeln!(
            out,
            "articulated: {} on the {}-link graph, {} particles per node: {:.2} frames/s",
            b.tracker, b.nodes, b.particles, b.fps
        )?;
    }
    let a = &figures.app;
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
