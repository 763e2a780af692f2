//! `beliefscope run` on a real YCB-Video scene (skipped with a message where
//! `../shared/data` is absent): the metrics JSON agrees with the independent
//! `recompute_metrics.py` (run where Python with numpy and scipy is available), runs are
//! reproducible, and a frame that fails midway keeps the frames done so far.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn shared() -> Option<PathBuf> {
    common::shared_path("data/ycbv/scenes/0002")?;
    common::shared_path("")
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("beliefscope-run-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn metrics(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn metrics_agree_with_the_independent_recomputation() {
    let Some(shared) = shared() else { return };
    let scene = shared.join("data/ycbv/scenes/0002");
    let dir = scratch("metrics");
    let file = dir.join("m.json");
    let (ok, err) = run(&[
        "run",
        "--sequence",
        scene.to_str().unwrap(),
        "--object",
        "011_banana",
        "--tracker",
        "chpf",
        "--particles",
        "100",
        "--metrics",
        file.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let m = metrics(&file);
    for key in [
        "sequence",
        "object",
        "tracker",
        "mode",
        "seed",
        "particles",
        "auc_add",
        "auc_add_s",
    ] {
        assert!(!m[key].is_null(), "no `{key}`");
    }
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 20);
    for f in frames {
        for key in ["frame", "add", "add_s", "rate", "ess", "step_ms"] {
            assert!(f[key].is_number(), "frame lacks `{key}`: {f}");
        }
        assert_eq!(f["camera_from_object"].as_array().unwrap().len(), 16);
        assert!(f["add_s"].as_f64().unwrap() <= f["add"].as_f64().unwrap() + 1e-9);
    }
    let Some(check) = common::recompute_metrics(&file, &scene, "011_banana") else {
        return;
    };
    assert!(
        check["max_frame_diff_m"].as_f64().unwrap() < 1e-5,
        "{check}"
    );
    for (ours, theirs) in [("auc_add", "auc_add"), ("auc_add_s", "auc_add_s")] {
        let (a, b) = (m[ours].as_f64().unwrap(), check[theirs].as_f64().unwrap());
        assert!((a - b).abs() < 1e-4, "{ours}: ours {a}, recomputed {b}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_on_real_frames_is_reproducible() {
    let Some(shared) = shared() else { return };
    let scene = shared.join("data/ycbv/scenes/0002");
    let dir = scratch("repro");
    let once = |name: &str| {
        let file = dir.join(name);
        let (ok, err) = run(&[
            "run",
            "--sequence",
            scene.to_str().unwrap(),
            "--object",
            "008_pudding_box",
            "--tracker",
            "chpf",
            "--particles",
            "60",
            "--frames",
            "6",
            "--seed",
            "3",
            "--metrics",
            file.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let m = metrics(&file);
        m["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["camera_from_object"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(once("a.json"), once("b.json"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_frame_that_fails_midway_keeps_the_frames_done() {
    let Some(shared) = shared() else { return };
    let src = shared.join("data/ycbv/scenes/0002");
    let dir = scratch("midway");
    let scene = dir.join("scenes/0002");
    std::fs::create_dir_all(&scene).unwrap();
    for id in 1..=5 {
        for suffix in ["color.png", "depth.png", "label.png", "box.txt", "meta.mat"] {
            let name = format!("{id:06}-{suffix}");
            std::fs::copy(src.join(&name), scene.join(&name)).unwrap();
        }
    }
    // Frame 4's depth is cut short.
    let depth = scene.join("000004-depth.png");
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, &bytes[..bytes.len() / 3]).unwrap();
    let file = dir.join("m.json");
    let models = shared.join("data/ycbv/models");
    let (ok, err) = run(&[
        "run",
        "--sequence",
        scene.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--object",
        "011_banana",
        "--tracker",
        "chpf",
        "--particles",
        "40",
        "--metrics",
        file.to_str().unwrap(),
    ]);
    assert!(!ok, "a truncated frame must fail the run");
    assert!(
        err.contains("000004-depth.png") && !err.contains("panicked"),
        "{err}"
    );
    let m = metrics(&file);
    assert_eq!(
        m["frames"].as_array().unwrap().len(),
        3,
        "the three frames before it are kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Chapter 3's pinned case: CH-PF with the codebook's candidate rotations on the real 0049
/// frames, started from the detection box (no ground truth), gets the sugar box under 2 cm
/// ADD-S within the 20 frames (with uniform rotations it stays near 3.5 cm), and its
/// rate falls as it converges.
#[test]
fn chpf_gets_the_sugar_box_under_two_centimetres_within_twenty_frames() {
    let Some(scene) = common::shared_path("data/ycbv/scenes/0049") else {
        return;
    };
    let dir = scratch("chpf-0049");
    let metrics = dir.join("m.json");
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args(["run", "--sequence"])
        .arg(&scene)
        .args([
            "--object",
            "004_sugar_box",
            "--tracker",
            "chpf+codebook",
            "--particles",
            "200",
            "--metrics",
        ])
        .arg(&metrics)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&metrics).unwrap()).unwrap();
    let frames = m["frames"].as_array().unwrap();
    let add_s: Vec<f64> = frames
        .iter()
        .map(|f| f["add_s"].as_f64().unwrap())
        .collect();
    let rate: Vec<f64> = frames.iter().map(|f| f["rate"].as_f64().unwrap()).collect();
    assert!(
        add_s.iter().any(|&d| d < 0.02) && *add_s.last().unwrap() < 0.02,
        "ADD-S per frame: {add_s:?}"
    );
    let (early, late) = (
        rate[1..5].iter().sum::<f64>() / 4.0,
        rate[15..].iter().sum::<f64>() / 5.0,
    );
    assert!(late < early, "rate early {early}, late {late}: {rate:?}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Every tracker runs on the real 0049 frames, on the sugar box and on the bowl the box
/// occludes, with depth and without.
#[test]
fn every_tracker_runs_on_the_sugar_box_and_the_bowl_in_both_modes() {
    let Some(scene) = common::shared_path("data/ycbv/scenes/0049") else {
        return;
    };
    for object in ["004_sugar_box", "024_bowl"] {
        for (mode, trackers) in [
            ("rgbd", "chpf,none,fixed,srl,augmcl,anneal,e2e,rbpf,rbpf++"),
            ("rgb", "chpf,none,fixed,srl,augmcl,anneal,e2e,rbpf,rbpf++"),
        ] {
            let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
                .args(["run", "--sequence"])
                .arg(&scene)
                .args([
                    "--object",
                    object,
                    "--mode",
                    mode,
                    "--tracker",
                    trackers,
                    "--particles",
                    "20",
                    "--frames",
                    "3",
                ])
                .output()
                .unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "{object} {mode}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            for t in trackers.split(',') {
                assert!(
                    stdout
                        .lines()
                        .any(|l| l.split_whitespace().next() == Some(t)),
                    "{object} {mode}: no row for {t}:\n{stdout}"
                );
            }
        }
    }
}
