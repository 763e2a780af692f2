//! Rerun recordings, read back with Rerun's own tools (`rerun rrd verify` and the Python
//! SDK's `RrdReader`, through `tests/tools/read_recording.py`): the entity paths, the
//! frames on the `frame` timeline, per-particle values equal to the `StepReport`s they
//! came from, and nothing lost when a run is interrupted or fails midway.
#![allow(clippy::unwrap_used, clippy::expect_used)]
#![cfg(feature = "record")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::{YcbVideoScene, write_ycb_scene};
use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams};
use beliefscope::filter::RuleConfig;
use beliefscope::record::{RecordTarget, Recorder};
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};
use serde_json::Value;

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("beliefscope-record-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The Python with the Rerun SDK (`BELIEFSCOPE_PYTHON`, set by `.ci/run`, else
/// `python3`), or `None` with a skip message. `BELIEFSCOPE_REQUIRE_RERUN=1` turns the skip
/// into a failure, so CI cannot pass without reading the recordings.
fn python_with_rerun() -> Option<String> {
    let python = std::env::var("BELIEFSCOPE_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import rerun.experimental"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    assert!(
        std::env::var("BELIEFSCOPE_REQUIRE_RERUN").is_err(),
        "BELIEFSCOPE_REQUIRE_RERUN is set but {python} has no rerun-sdk"
    );
    eprintln!("skipped: {python} has no rerun-sdk (pip install rerun-sdk==0.36.3)");
    None
}

/// `rerun rrd verify FILE` through the SDK's command line.
fn verify(python: &str, file: &Path) {
    let out = Command::new(python)
        .args(["-m", "rerun", "rrd", "verify"])
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rerun rrd verify {}: {}{}",
        file.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What `read_recording.py` finds in the file, with the values of `entities`.
fn read(python: &str, file: &Path, entities: &[&str]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/read_recording.py");
    let out = Command::new(python)
        .arg(script)
        .arg(file)
        .args(entities)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn frames_of(summary: &Value, entity: &str) -> Vec<u64> {
    summary["frames"][entity]
        .as_array()
        .unwrap_or_else(|| panic!("no frames for {entity}"))
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect()
}

/// The per-row values of one column of an entity at one frame, flattened to numbers
/// (the reader gives every float as the bits of its double).
fn column(summary: &Value, entity: &str, name: &str, frame: usize) -> Vec<f64> {
    fn flatten(v: &Value, out: &mut Vec<f64>) {
        match v {
            Value::Array(a) => a.iter().for_each(|x| flatten(x, out)),
            Value::Number(n) => out.push(f64::from_bits(n.as_u64().unwrap())),
            other => panic!("not a number: {other}"),
        }
    }
    let v = &summary["values"][entity][name][frame.to_string()];
    assert!(!v.is_null(), "{entity} has no {name} at frame {frame}");
    let mut out = Vec::new();
    flatten(v, &mut out);
    out
}

#[test]
fn a_recording_reads_back_with_the_reports_it_came_from() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let sequence = SynthSequence::new(SynthScenario::named("occluded-mug").unwrap()).unwrap();
    let object = sequence.objects()[0].name.clone();
    let mesh = sequence.mesh(&object).unwrap().clone();
    let depth = Arc::new(DepthEvidence::new(&mesh, DepthEvidenceParams::default()));
    let evidence: Arc<dyn EvidenceModel> = depth.clone();
    let trackers = ["chpf", "srl"];
    let mut filters: Vec<ParticleFilter> = trackers
        .iter()
        .map(|rule| {
            let config = TrackerConfig {
                particles: 40,
                ..TrackerConfig::with_rule(RuleConfig::default_for(rule).unwrap())
            };
            ParticleFilter::new(*rule, config, &object, evidence.clone(), 7).unwrap()
        })
        .collect();
    let dir = scratch("library");
    let file = dir.join("run.rrd");
    let frames = 6;
    let mut reports: Vec<Vec<StepReport>> = vec![Vec::new(); trackers.len()];
    {
        let recorder = Recorder::open(&RecordTarget::Save(file.clone()), "test run").unwrap();
        for index in 0..frames {
            let frame = sequence.frame(index).unwrap();
            if index == 0 {
                let names: Vec<(&str, &str)> =
                    trackers.iter().map(|t| (*t, object.as_str())).collect();
                recorder
                    .log_scene(&frame.camera, &[(object.as_str(), &mesh)], &names)
                    .unwrap();
            }
            recorder.log_frame(&frame).unwrap();
            for (k, filter) in filters.iter_mut().enumerate() {
                let report = filter.step(&frame).unwrap();
                recorder.log_step(&report, &frame.camera, k).unwrap();
                let best = report.best().unwrap().camera_from_object;
                if let Some(explanation) = depth.explain(&frame, &best).unwrap() {
                    recorder
                        .log_explanation(&report.tracker, &explanation)
                        .unwrap();
                }
                recorder.log_error(&report.tracker, 0.01, 0.005).unwrap();
                reports[k].push(report);
            }
        }
        recorder.flush().unwrap();
    }
    verify(&python, &file);
    let particles: Vec<String> = trackers
        .iter()
        .map(|t| format!("/trackers/{t}/particles"))
        .collect();
    let mut wanted: Vec<&str> = particles.iter().map(String::as_str).collect();
    wanted.push("/trackers/chpf/rate");
    wanted.push("/trackers/chpf/ess");
    let summary = read(&python, &file, &wanted);
    assert_eq!(summary["recordings"], 1);

    let entities: Vec<&str> = summary["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let mut expected = vec![
        "/".to_string(),
        "/world/camera".into(),
        "/world/camera/rgb".into(),
        "/world/camera/depth".into(),
        format!("/world/gt/{object}"),
    ];
    for t in trackers {
        for leaf in [
            "particles",
            "estimate",
            "rate",
            "ess",
            "mean/likelihood",
            "mean/doubt",
            "mean/ambiguity",
            "best/depth",
            "best/evidence",
        ] {
            expected.push(format!("/trackers/{t}/{leaf}"));
        }
        expected.push(format!("/world/camera/projections/{t}"));
        expected.push(format!("/metrics/{t}/add"));
        expected.push(format!("/metrics/{t}/add_s"));
    }
    for e in &expected {
        assert!(
            entities.contains(&e.as_str()),
            "{e} missing from {entities:?}"
        );
    }
    for e in ["/", "/world/camera"] {
        assert!(
            summary["static"].as_array().unwrap().iter().any(|s| s == e),
            "{e} is not static"
        );
    }

    let all_frames: Vec<u64> = (0..frames as u64).collect();
    // Every per-frame entity has every frame (the meshes' entities too: a static mesh
    // plus a transform per frame).
    for e in expected.iter().skip(2) {
        assert_eq!(frames_of(&summary, e), all_frames, "{e}");
    }

    for (t, tracker_reports) in trackers.iter().zip(&reports) {
        let entity = format!("/trackers/{t}/particles");
        for report in tracker_reports {
            let f = report.frame;
            let got = |name: &str| column(&summary, &entity, name, f);
            let want = |g: fn(&beliefscope::Evidence) -> f64| -> Vec<f64> {
                report.evidence.iter().map(g).collect()
            };
            assert_eq!(got("likelihood"), want(|e| e.likelihood), "{t} frame {f}");
            assert_eq!(got("doubt"), want(|e| e.doubt), "{t} frame {f}");
            assert_eq!(got("ambiguity"), want(|e| e.ambiguity), "{t} frame {f}");
            assert_eq!(got("weight"), *report.weights, "{t} frame {f}");
            let positions: Vec<f64> = report
                .particles
                .iter()
                .flat_map(|p| p.camera_from_object.translation.to_array())
                .map(f64::from)
                .collect();
            assert_eq!(got("Points3D:positions"), positions, "{t} frame {f}");
        }
    }
    for report in &reports[0] {
        let f = report.frame;
        assert_eq!(
            column(&summary, "/trackers/chpf/rate", "Scalars:scalars", f),
            vec![report.plan.rate]
        );
        assert_eq!(
            column(&summary, "/trackers/chpf/ess", "Scalars:scalars", f),
            vec![report.ess]
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// The bytes of a blob column at one frame.
fn blob(summary: &Value, entity: &str, name: &str, frame: usize) -> Vec<u8> {
    let v = &summary["values"][entity][name][frame.to_string()];
    let flat: Vec<&Value> = match v {
        Value::Array(rows) if rows.len() == 1 && rows[0].is_array() => {
            rows[0].as_array().unwrap().iter().collect()
        }
        Value::Array(bytes) => bytes.iter().collect(),
        other => panic!("{entity} {name} at frame {frame}: not a blob: {other}"),
    };
    flat.iter()
        .map(|b| u8::try_from(b.as_u64().unwrap()).unwrap())
        .collect()
}

#[test]
fn a_datasets_own_image_files_are_recorded_as_they_are() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let dir = scratch("encoded");
    let generated = SynthSequence::new(SynthScenario::named("occluded-mug").unwrap()).unwrap();
    let objects: Vec<_> = generated
        .objects()
        .iter()
        .map(|o| (o.name.clone(), generated.mesh(&o.name).unwrap().clone()))
        .collect();
    let scene_dir = dir.join("data/0000");
    let frames = 3;
    write_ycb_scene(
        &scene_dir,
        &dir.join("models"),
        &objects,
        (0..frames).map(|i| generated.frame(i)),
    )
    .unwrap();
    let scene = YcbVideoScene::open(&scene_dir, None).unwrap();
    let file = dir.join("frames.rrd");
    {
        let recorder = Recorder::open(&RecordTarget::Save(file.clone()), "frames").unwrap();
        for i in 0..frames {
            recorder.log_frame(&scene.frame(i).unwrap()).unwrap();
        }
        // A generated frame has no file: its pixels are logged.
        let mut own = generated.frame(frames).unwrap();
        own.index = frames;
        recorder.log_frame(&own).unwrap();
        recorder.flush().unwrap();
    }
    verify(&python, &file);
    let (rgb, depth) = ("/world/camera/rgb", "/world/camera/depth");
    let summary = read(&python, &file, &[rgb, depth]);
    for i in 0..frames {
        let stem = scene_dir.join(format!("{:06}", i + 1));
        let read_file =
            |suffix: &str| std::fs::read(format!("{}-{suffix}", stem.display())).unwrap();
        assert_eq!(
            blob(&summary, rgb, "EncodedImage:blob", i),
            read_file("color.png")
        );
        assert_eq!(
            blob(&summary, depth, "EncodedDepthImage:blob", i),
            read_file("depth.png")
        );
        // The writer stores depth in units of 0.1 mm (YCB-Video's factor_depth).
        assert_eq!(
            column(&summary, depth, "EncodedDepthImage:meter", i),
            [10000.0]
        );
        for (entity, name) in [
            (rgb, "EncodedImage:media_type"),
            (depth, "EncodedDepthImage:media_type"),
        ] {
            assert_eq!(
                summary["values"][entity][name][i.to_string()],
                serde_json::json!(["image/png"]),
                "{entity} frame {i}"
            );
        }
    }
    let pixels = &summary["values"][rgb];
    assert!(pixels["Image:buffer"][frames.to_string()].is_array());
    assert!(pixels["EncodedImage:blob"][frames.to_string()].is_null());
    assert!(summary["values"][depth]["DepthImage:buffer"][frames.to_string()].is_array());
    let _ = std::fs::remove_dir_all(dir);
}

fn beliefscope(args: &[&str], dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_beliefscope"));
    cmd.args(args).current_dir(dir);
    cmd
}

#[test]
fn run_save_writes_the_default_name_and_every_frame() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let dir = scratch("cli");
    let out = beliefscope(
        &[
            "run",
            "--sequence",
            "builtin:banana-flip",
            "--tracker",
            "chpf,augmcl",
            "--particles",
            "30",
            "--frames",
            "4",
            "--seed",
            "3",
            "--save",
        ],
        &dir,
    )
    .output()
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = dir.join("recordings/banana-flip-banana-chpf-augmcl-s3.rrd");
    assert!(
        file.exists(),
        "no {}; stdout: {}",
        file.display(),
        String::from_utf8_lossy(&out.stdout)
    );
    verify(&python, &file);
    let summary = read(&python, &file, &[]);
    for t in ["chpf", "augmcl"] {
        assert_eq!(
            frames_of(&summary, &format!("/trackers/{t}/particles")),
            vec![0, 1, 2, 3]
        );
        assert_eq!(
            frames_of(&summary, &format!("/metrics/{t}/add_s")),
            vec![0, 1, 2, 3]
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_interrupted_run_keeps_the_frames_it_did() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let dir = scratch("interrupt");
    let file = dir.join("long.rrd");
    let metrics = dir.join("m.json");
    let mut child = beliefscope(
        &[
            "run",
            "--sequence",
            "builtin:occluded-mug",
            "--tracker",
            "chpf",
            "--particles",
            "100",
            "--save",
            file.to_str().unwrap(),
            "--metrics",
            metrics.to_str().unwrap(),
        ],
        &dir,
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // Wait until frames have been recorded (the file grows past its header and scene),
    // then interrupt the run as Ctrl-C would.
    let start = std::time::Instant::now();
    let mut grown = false;
    while start.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(200));
        if std::fs::metadata(&file).is_ok_and(|m| m.len() > 400_000) {
            grown = true;
            break;
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
    }
    assert!(grown, "the recording never grew");
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "an interrupted run reports it");
    assert!(stdout.contains("interrupted"), "{stdout}");
    verify(&python, &file);
    let summary = read(&python, &file, &[]);
    let recorded = frames_of(&summary, "/trackers/chpf/particles");
    let total = SynthScenario::named("occluded-mug").unwrap().frames as u64;
    assert!(!recorded.is_empty() && (recorded.len() as u64) < total);
    assert_eq!(recorded, (0..recorded.len() as u64).collect::<Vec<_>>());
    // The metrics hold the same frames.
    let m: Value = serde_json::from_slice(&std::fs::read(&metrics).unwrap()).unwrap();
    assert_eq!(m["frames"].as_array().unwrap().len(), recorded.len());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_run_that_fails_midway_keeps_its_recording() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let dir = scratch("fail");
    // A YCB-Video copy of a built-in sequence with frame 3's depth image truncated.
    let out = beliefscope(
        &[
            "synth",
            "banana-flip",
            "--out",
            dir.to_str().unwrap(),
            "--format",
            "ycb",
            "--frames",
            "6",
        ],
        &dir,
    )
    .output()
    .unwrap();
    assert!(out.status.success());
    let scene = dir.join("data/0000");
    let broken = scene.join("000004-depth.png");
    let bytes = std::fs::read(&broken).unwrap();
    std::fs::write(&broken, &bytes[..bytes.len() / 3]).unwrap();
    let file = dir.join("fail.rrd");
    let out = beliefscope(
        &[
            "run",
            "--sequence",
            scene.to_str().unwrap(),
            "--tracker",
            "chpf",
            "--particles",
            "30",
            "--save",
            file.to_str().unwrap(),
        ],
        &dir,
    )
    .output()
    .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("000004-depth.png"), "{stderr}");
    verify(&python, &file);
    let summary = read(&python, &file, &[]);
    // Frame index 3 is file 000004: frames 0, 1 and 2 were done.
    assert_eq!(
        frames_of(&summary, "/trackers/chpf/particles"),
        vec![0, 1, 2]
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn spawn_without_a_viewer_says_how_to_install_one() {
    let dir = scratch("spawn");
    let out = beliefscope(
        &[
            "run",
            "--sequence",
            "builtin:banana-flip",
            "--frames",
            "2",
            "--particles",
            "10",
            "--tracker",
            "chpf",
            "--spawn",
        ],
        &dir,
    )
    .env("PATH", &dir)
    .output()
    .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("spawned viewer"), "{stderr}");
    assert!(stderr.contains("rerun-sdk==0.36.3"), "{stderr}");
    assert_eq!(
        stderr.matches("rerun-sdk==0.36.3").count(),
        1,
        "the install hint once: {stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// The debugger's "Save .rrd": what the engine has run, frames and steps, read back.
#[cfg(feature = "app")]
#[test]
fn the_debuggers_engine_saves_what_it_ran() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let spec = beliefscope::run::RunSpec {
        trackers: beliefscope::run::TrackerSpec::from_names(
            "chpf,fixed",
            &beliefscope::run::TrackerOptions::particles(30),
        )
        .unwrap(),
        ..beliefscope::run::RunSpec::debugger_default()
    };
    let mut engine = beliefscope::app::Engine::open(&spec).unwrap();
    engine.run_to(3, |_, _| {}).unwrap();
    let dir = scratch("app");
    let file = dir.join("nested").join("view.rrd");
    let target = engine.record(&RecordTarget::Save(file.clone())).unwrap();
    assert!(target.contains("view.rrd"), "{target}");
    verify(&python, &file);
    let summary = read(
        &python,
        &file,
        &["/trackers/fixed/particles", "/trackers/fixed/rate"],
    );
    assert_eq!(
        frames_of(&summary, "/trackers/fixed/particles"),
        vec![0, 1, 2, 3]
    );
    for record in engine.steps(1) {
        let report = &record.report;
        let f = report.frame;
        assert_eq!(
            column(&summary, "/trackers/fixed/rate", "Scalars:scalars", f),
            vec![report.plan.rate]
        );
        let likelihood: Vec<f64> = report.evidence.iter().map(|e| e.likelihood).collect();
        assert_eq!(
            column(&summary, "/trackers/fixed/particles", "likelihood", f),
            likelihood
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// An articulated run's recording holds, value for value, the `BpReport`s the run wrote
/// with `--reports`: for both trackers, every link's particles (positions, colours from
/// their weights, L, C, A and weight per point), its node's α, β, γ, and all estimates
/// labelled by link, on every frame. α itself is checked against eq. 5.4 from the previous
/// frame's recorded L and C (WAGER) and against `1 − λ^t` (DNBP).
#[test]
fn an_articulated_run_records_every_links_particles_and_shares() {
    let Some(python) = python_with_rerun() else {
        return;
    };
    let dir = scratch("bp");
    let file = dir.join("bp.rrd");
    let reports_file = dir.join("reports.json");
    let potentials = dir.join("potentials.json");
    let frames = 3;
    let particles = 12;
    let Some(beliefscope::bp::BpRule::Dnbp { lambda }) = beliefscope::bp::BpRule::named("dnbp")
    else {
        panic!("dnbp is DNBP");
    };
    let status = beliefscope(
        &[
            "run",
            "--sequence",
            "builtin:lumber/pole/lateral-walk",
            "--frames",
            &frames.to_string(),
            "--particles",
            &particles.to_string(),
            "--tracker",
            "dnbp,wager",
            "--potentials",
            &potentials.to_string_lossy(),
            "--reports",
            &reports_file.to_string_lossy(),
            "--save",
            &file.to_string_lossy(),
        ],
        &dir,
    )
    .output()
    .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    verify(&python, &file);
    let reports: Value = serde_json::from_slice(&std::fs::read(&reports_file).unwrap()).unwrap();
    let trackers = ["dnbp", "wager"];
    let reports = reports.as_array().unwrap();
    assert_eq!(reports.len(), trackers.len());
    let links: Vec<String> = reports[0][0]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["link"].as_str().unwrap().to_string())
        .collect();
    assert!(links.len() > 10, "{links:?}");
    assert!(links.iter().any(|l| l == "left_elbow"), "{links:?}");
    let mut wanted: Vec<String> = Vec::new();
    for t in trackers {
        wanted.push(format!("/trackers/{t}/estimates"));
        for link in &links {
            for leaf in ["particles", "alpha", "beta", "gamma"] {
                wanted.push(format!("/trackers/{t}/links/{link}/{leaf}"));
            }
        }
    }
    let wanted_refs: Vec<&str> = wanted.iter().map(String::as_str).collect();
    let summary = read(&python, &file, &wanted_refs);
    let all_frames: Vec<u64> = (0..frames as u64).collect();
    for e in &wanted {
        assert_eq!(frames_of(&summary, e), all_frames, "{e}");
    }

    // The raw JSON values of one column at one frame (strings and colours stay as they are).
    let raw = |entity: &str, name: &str, f: usize| -> Vec<Value> {
        let v = &summary["values"][entity][name][f.to_string()];
        assert!(!v.is_null(), "{entity} has no {name} at frame {f}");
        v.as_array().unwrap().clone()
    };
    // f32 values (positions) as the report's JSON gives them, to within f32 rounding.
    let f32s = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .flat_map(|p| p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect()
    };
    let same_f32 = |got: &[f64], want: &[f64], what: &str| {
        assert_eq!(got.len(), want.len(), "{what}");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 2.0 * f64::from(f32::EPSILON) * w.abs().max(1e-3),
                "{what}[{i}]: recorded {g}, reported {w}"
            );
        }
    };
    let numbers = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for (k, t) in trackers.iter().enumerate() {
        let tracker_reports = reports[k].as_array().unwrap();
        assert_eq!(tracker_reports.len(), frames, "{t}");
        for (f, report) in tracker_reports.iter().enumerate() {
            assert_eq!(report["tracker"], *t);
            assert_eq!(report["frame"].as_u64(), Some(f as u64));
            let nodes = report["nodes"].as_array().unwrap();
            assert_eq!(nodes.len(), links.len(), "{t} frame {f}");
            for (node, link) in nodes.iter().zip(&links) {
                assert_eq!(node["link"].as_str(), Some(link.as_str()));
                let what = format!("{t} {link} frame {f}");
                let entity = format!("/trackers/{t}/links/{link}/particles");
                let got = |name: &str| column(&summary, &entity, name, f);
                let evidence = node["evidence"].as_array().unwrap();
                assert_eq!(evidence.len(), particles, "{what}");
                let want = |key: &str| -> Vec<f64> {
                    evidence.iter().map(|e| e[key].as_f64().unwrap()).collect()
                };
                assert_eq!(got("likelihood"), want("likelihood"), "{what}: L");
                assert_eq!(got("doubt"), want("doubt"), "{what}: C");
                assert_eq!(got("ambiguity"), want("ambiguity"), "{what}: A");
                let weights = numbers(&node["weights"]);
                assert_eq!(got("weight"), weights, "{what}: weights");
                assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{what}");
                same_f32(
                    &got("Points3D:positions"),
                    &f32s(&node["particles"]),
                    &format!("{what}: positions"),
                );
                // Each point's colour is its weight relative to the heaviest on the ramp.
                let max = weights.iter().copied().fold(0.0f64, f64::max);
                let colours: Vec<u64> = raw(&entity, "Points3D:colors", f)
                    .iter()
                    .map(|c| c.as_u64().unwrap())
                    .collect();
                let want_colours: Vec<u64> = weights
                    .iter()
                    .map(|w| {
                        let [r, g, b] = beliefscope::record::weight_rgb(w / max);
                        u64::from(u32::from_be_bytes([r, g, b, 255]))
                    })
                    .collect();
                assert_eq!(colours, want_colours, "{what}: colours");
                let share = |leaf: &str| {
                    column(
                        &summary,
                        &format!("/trackers/{t}/links/{link}/{leaf}"),
                        "Scalars:scalars",
                        f,
                    )
                };
                let (alpha, beta, gamma) = (
                    node["alpha"].as_f64().unwrap(),
                    node["beta"].as_f64().unwrap(),
                    node["gamma"].as_f64().unwrap(),
                );
                assert_eq!(share("alpha"), vec![alpha], "{what}: α");
                assert_eq!(share("beta"), vec![beta], "{what}: β");
                assert_eq!(share("gamma"), vec![gamma], "{what}: γ");
                assert!((alpha + beta + gamma - 1.0).abs() < 1e-12, "{what}");
                // α from what the recording held the frame before.
                let expected_alpha = match (*t, f) {
                    (_, 0) => 0.0,
                    ("dnbp", f) => 1.0 - lambda.powi(f as i32),
                    (_, f) => {
                        let sum =
                            |name: &str| column(&summary, &entity, name, f - 1).iter().sum::<f64>();
                        let (l, c) = (sum("likelihood"), sum("doubt"));
                        (l / (l + c)).clamp(0.0, 1.0)
                    }
                };
                assert!(
                    (alpha - expected_alpha).abs() < 1e-12,
                    "{what}: α {alpha}, expected {expected_alpha}"
                );
            }
            let estimates = format!("/trackers/{t}/estimates");
            let want_estimates: Vec<f64> =
                nodes.iter().flat_map(|n| numbers(&n["estimate"])).collect();
            same_f32(
                &column(&summary, &estimates, "Points3D:positions", f),
                &want_estimates,
                &format!("{t} frame {f}: estimates"),
            );
            let labels: Vec<String> = raw(&estimates, "Points3D:labels", f)
                .iter()
                .map(|l| l.as_str().unwrap().to_string())
                .collect();
            assert_eq!(labels, links, "{t} frame {f}: estimate labels");
        }
    }
    // The two trackers differ (their recordings are not one logged twice).
    let first = |t: &str| {
        column(
            &summary,
            &format!("/trackers/{t}/links/left_elbow/particles"),
            "weight",
            2,
        )
    };
    assert_ne!(first("dnbp"), first("wager"));
    let _ = std::fs::remove_dir_all(dir);
}

/// A port no socket of this machine uses now.
fn free_port() -> u16 {
    std::net::TcpListener::bind(("127.0.0.1", 0))
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The local addresses (hex, as the kernel writes them) of the sockets listening on
/// `port`, from `/proc/net/tcp` and `/proc/net/tcp6`.
fn listening_on(port: u16) -> Vec<String> {
    let suffix = format!(":{port:04X}");
    ["/proc/net/tcp", "/proc/net/tcp6"]
        .iter()
        .filter_map(|f| std::fs::read_to_string(f).ok())
        .flat_map(|table| {
            table
                .lines()
                .skip(1)
                .filter_map(|line| {
                    let fields: Vec<&str> = line.split_whitespace().collect();
                    // Field 1 is `ADDR:PORT`, field 3 the state (0A: listening).
                    let local = fields.get(1)?;
                    (fields.get(3) == Some(&"0A") && local.ends_with(&suffix))
                        .then(|| local.trim_end_matches(&suffix).to_string())
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Waits up to 20 s for a listener on `port` while `alive()` holds.
fn wait_for_listener(port: u16, mut alive: impl FnMut() -> bool) -> Vec<String> {
    let start = std::time::Instant::now();
    while start.elapsed() < std::time::Duration::from_secs(20) && alive() {
        let found = listening_on(port);
        if !found.is_empty() {
            return found;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    Vec::new()
}

/// IPv4 loopback as `/proc/net/tcp` writes it (127.0.0.1, little-endian), or IPv6's.
fn is_loopback_hex(addr: &str) -> bool {
    addr == "0100007F" || addr == "00000000000000000000000001000000"
}

#[test]
fn run_serve_listens_on_loopback_only_unless_told() {
    if !std::path::Path::new("/proc/net/tcp").exists() {
        common::skip_or_fail("no /proc/net/tcp: cannot see which address the server binds");
        return;
    }
    let dir = scratch("serve");
    // The command's default: a long run, watched while it serves.
    let port = free_port();
    let port_arg = port.to_string();
    let mut child = beliefscope(
        &[
            "run",
            "--serve",
            "--port",
            &port_arg,
            "--frames",
            "3000",
            "--tracker",
            "chpf",
        ],
        &dir,
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let found = wait_for_listener(port, || matches!(child.try_wait(), Ok(None)));
    child.kill().ok();
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !found.is_empty(),
        "nothing listened on port {port}: {stderr}"
    );
    assert!(
        found.iter().all(|a| is_loopback_hex(a)),
        "run --serve listens on {found:?}, not only on loopback"
    );
    assert!(!stderr.contains("without authentication"), "{stderr}");
    assert!(
        String::from_utf8_lossy(&output.stdout).contains(&format!("127.0.0.1:{port}")),
        "the address is not said"
    );

    // Asked for every interface: it listens there, and the warning names the address.
    let port = free_port();
    let any = RecordTarget::Serve {
        bind: std::net::Ipv4Addr::UNSPECIFIED.into(),
        port,
    };
    let warning = any.exposure_warning().unwrap();
    assert!(warning.contains(&format!("0.0.0.0:{port}")), "{warning}");
    assert!(RecordTarget::serve_local().exposure_warning().is_none());
    let recorder = Recorder::open(&any, "exposed").unwrap();
    let found = wait_for_listener(port, || true);
    drop(recorder);
    assert_eq!(found, vec!["00000000".to_string()], "--bind 0.0.0.0");
    // An IPv6 address (Rerun joins address and port with a colon: it needs brackets).
    if std::net::TcpListener::bind(("::1", 0)).is_ok() {
        let port = free_port();
        let v6 = RecordTarget::Serve {
            bind: std::net::Ipv6Addr::LOCALHOST.into(),
            port,
        };
        let recorder = Recorder::open(&v6, "v6").unwrap();
        let found = wait_for_listener(port, || true);
        drop(recorder);
        assert!(
            !found.is_empty() && found.iter().all(|a| is_loopback_hex(a)),
            "--bind ::1: {found:?}"
        );
    }
    let (ok, _, stderr) = common::beliefscope(&[
        "run",
        "--bind",
        "0.0.0.0",
        "--frames",
        "2",
        "--tracker",
        "chpf",
    ]);
    assert!(
        !ok && stderr.contains("--serve"),
        "--bind without --serve: {stderr}"
    );
}
