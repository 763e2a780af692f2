//! The debugger replays `run`: for the spec `beliefscope run --write-spec` wrote, the
//! debugger's engine (on its worker thread, as the window runs it) and `snapshot
//! --reports` give the reports of `run --reports`, bit for bit but for the wall-clock
//! timings — on a synthetic sequence with every kind of 6D tracker, and on the real 0049
//! frames where the two once differed (the debugger did not install the codebook
//! candidates `run` did).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure
#![cfg(feature = "app")]

mod common;

use std::path::{Path, PathBuf};

use beliefscope::app::App;
use beliefscope::run::RunSpec;
use serde_json::Value;

fn scratch(tag: &str) -> PathBuf {
    common::scratch(&format!("replay-{tag}"))
}

fn beliefscope(args: &[&str]) -> (bool, String) {
    let (ok, _, stderr) = common::beliefscope(args);
    (ok, stderr)
}

/// Reports as JSON with the timings (the only wall-clock part) removed.
fn without_timings(mut reports: Value) -> Value {
    for tracker in reports.as_array_mut().unwrap() {
        for report in tracker.as_array_mut().unwrap() {
            report.as_object_mut().unwrap().remove("timings");
        }
    }
    reports
}

fn read(path: &Path) -> Value {
    without_timings(serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap())
}

/// The debugger's reports for `spec` up to frame `last`, from its worker.
fn app_reports(spec: &RunSpec, last: usize) -> Value {
    let mut app = App::new(spec, || {}).unwrap().with_timings(false);
    app.go_to(last);
    app.wait_idle();
    let reports: Vec<Vec<&beliefscope::StepReport>> = (0..app.tracker_names().len())
        .map(|t| app.records(t).iter().map(|r| &r.report).collect())
        .collect();
    // Through the text, as `run --reports` writes it (f32 values as their shortest
    // decimal, read back as the same f32).
    let text = serde_json::to_string(&reports).unwrap();
    without_timings(serde_json::from_str(&text).unwrap())
}

/// `run` with `args` writing its reports and spec; then the debugger on that spec, in
/// process and through `snapshot --reports`.
fn replay(tag: &str, args: &[&str], frames: usize) {
    let dir = scratch(tag);
    let (reports, spec) = (dir.join("run.json"), dir.join("spec.toml"));
    let mut run = vec!["run", "--reports", reports.to_str().unwrap()];
    run.extend(["--write-spec", spec.to_str().unwrap()]);
    run.extend(args);
    let (ok, err) = beliefscope(&run);
    assert!(ok, "{err}");
    let from_run = read(&reports);
    assert_eq!(
        from_run.as_array().unwrap()[0].as_array().unwrap().len(),
        frames
    );

    let spec_value = RunSpec::load(&spec).unwrap();
    assert_eq!(
        app_reports(&spec_value, frames - 1),
        from_run,
        "the debugger's engine"
    );

    // The same through the command line: `snapshot` writes its reports before rendering,
    // so they are there even where no adapter can render the picture.
    let (snapshot, png) = (dir.join("snapshot.json"), dir.join("snapshot.png"));
    let last = (frames - 1).to_string();
    let _ = beliefscope(&[
        "snapshot",
        "--spec",
        spec.to_str().unwrap(),
        "--frame",
        &last,
        "--reports",
        snapshot.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert_eq!(read(&snapshot), from_run, "snapshot --reports");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_debugger_replays_run_on_a_synthetic_sequence() {
    replay(
        "synthetic",
        &[
            "--sequence",
            "builtin:occluded-mug",
            "--tracker",
            "chpf,srl+codebook,e2e,rbpf++",
            "--particles",
            "25",
            "--frames",
            "5",
            "--seed",
            "2",
            "--detector",
            "sim",
        ],
        5,
    );
}

#[test]
fn the_debugger_replays_run_on_the_real_0049_frames() {
    let Some(scene) = common::shared_path("data/ycbv/scenes/0049") else {
        return;
    };
    replay(
        "0049",
        &[
            "--sequence",
            scene.to_str().unwrap(),
            "--object",
            "004_sugar_box",
            "--tracker",
            "chpf+codebook,srl",
            "--particles",
            "40",
            "--frames",
            "13",
        ],
        13,
    );
}
