//! The `beliefscope` binary: help, the rule listing, and runs on the built-in default.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::process::Command;

fn beliefscope(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args(args)
        .output()
        .expect("binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_lists_the_subcommands() {
    let (ok, out, _) = beliefscope(&["--help"]);
    assert!(ok);
    for sub in ["run", "view", "snapshot", "eval", "rules", "config"] {
        assert!(
            out.lines().any(|l| l.trim_start().starts_with(sub)),
            "{sub} missing in:\n{out}"
        );
    }
}

#[test]
fn rules_prints_every_rule_with_its_parameters_and_defaults() {
    let (ok, out, _) = beliefscope(&["rules"]);
    assert!(ok);
    for rule in ["none", "fixed", "srl", "augmcl", "anneal", "e2e", "chpf"] {
        assert!(out.lines().any(|l| l == rule), "{rule} missing in:\n{out}");
    }
    for line in [
        "rate = 0.5",
        "beta = 0.6",
        "alpha_slow = 0.001",
        "alpha_fast = 0.1",
        "max_temperature = 4.0",
        "period_frames = 10",
        "translation_sigma_m = 0.02",
        "no_evidence_rate = 0.0",
    ] {
        assert!(out.contains(line), "{line} missing in:\n{out}");
    }
}

#[test]
fn run_on_the_default_sequence_prints_a_row_per_tracker() {
    let (ok, out, err) = beliefscope(&["run", "--frames", "8", "--particles", "50"]);
    assert!(ok, "{err}");
    for rule in ["chpf", "none", "fixed", "srl", "augmcl", "anneal", "e2e"] {
        assert!(
            out.lines().any(|l| l.starts_with(rule)),
            "{rule} missing in:\n{out}"
        );
    }
}

#[test]
fn run_writes_reports_that_match_the_config() {
    let dir = std::env::temp_dir().join(format!("beliefscope-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let config = dir.join("srl.toml");
    std::fs::write(
        &config,
        "particles = 30\n[rule]\nname = \"srl\"\nbeta = 100.0\n",
    )
    .expect("write");
    let reports = dir.join("reports.json");
    let (ok, _, err) = beliefscope(&[
        "run",
        "--frames",
        "4",
        "--tracker",
        "srl",
        "--config",
        config.to_str().expect("utf-8"),
        "--reports",
        reports.to_str().expect("utf-8"),
    ]);
    assert!(ok, "{err}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&reports).expect("reports")).expect("json");
    let frames = json[0].as_array().expect("one tracker");
    assert_eq!(frames.len(), 4);
    for f in frames {
        assert_eq!(f["particles"].as_array().expect("particles").len(), 30);
    }
    // The config's β = 100 is the one used: rate = 1 − mean(L)/100 (eq. 3.6), with mean(L)
    // recomputed here from the particles' likelihoods the report of frame t − 1 holds.
    assert_eq!(frames[0]["plan"]["rate"].as_f64(), Some(1.0));
    for (t, f) in frames.iter().enumerate().skip(1) {
        let rate = f["plan"]["rate"].as_f64().expect("rate");
        let previous = frames[t - 1]["evidence"].as_array().expect("evidence");
        assert_eq!(previous.len(), 30);
        let mean = previous
            .iter()
            .map(|e| e["likelihood"].as_f64().expect("L"))
            .sum::<f64>()
            / previous.len() as f64;
        assert!(
            (rate - (1.0 - mean / 100.0)).abs() < 1e-12,
            "frame {t}: rate {rate}, but mean L of frame {} is {mean}",
            t - 1
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_gives_a_clear_error_not_a_panic() {
    let (ok, _, err) = beliefscope(&["run", "--config", "no/such/file.toml"]);
    assert!(!ok && err.contains("no/such/file.toml"), "{err}");
    assert!(!err.contains("panicked"));
    let (ok, _, err) = beliefscope(&["run", "--tracker", "chpf,magic"]);
    assert!(!ok && err.contains("magic"), "{err}");
    let (ok, _, err) = beliefscope(&["run", "--sequence", "analytic:nowhere"]);
    assert!(!ok && err.contains("nowhere"), "{err}");
    let (ok, _, err) = beliefscope(&["run", "--particles", "0"]);
    assert!(!ok && err.contains("particles"), "{err}");
    // A typo's count is refused before anything is allocated, for every kind of tracker.
    for tracker in ["chpf", "rbpf", "wager"] {
        let sequence = if tracker == "wager" {
            "builtin:lumber"
        } else {
            "builtin:banana-flip"
        };
        let (ok, _, err) = beliefscope(&[
            "run",
            "--sequence",
            sequence,
            "--tracker",
            tracker,
            "--particles",
            "4000000000",
        ]);
        assert!(
            !ok && err.contains("particles") && err.contains("1000000"),
            "{tracker}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    // A PoseRBPF particle holds a posterior over every rotation bin: a million of them
    // (960 bins each) would be 15 GB, refused with the product.
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:banana-flip",
        "--tracker",
        "rbpf",
        "--particles",
        "1000000",
    ]);
    assert!(
        !ok && err.contains("rotation bins") && err.contains("1000000 × 960"),
        "{err}"
    );
    // Inputs that used to be taken without a word.
    let (ok, out, err) = beliefscope(&["run", "--frames", "0"]);
    assert!(!ok && err.contains("--frames 0"), "{out}{err}");
    assert!(!out.contains("NaN"), "{out}");
    let (ok, _, err) = beliefscope(&[
        "eval",
        "--sequences",
        "builtin:bench-00",
        "--frames",
        "0",
        "--out",
        std::env::temp_dir()
            .join("beliefscope-frames-0")
            .to_str()
            .unwrap(),
    ]);
    assert!(!ok && err.contains("--frames 0"), "{err}");
    let (ok, _, err) = beliefscope(&["run", "--mode", "grey"]);
    assert!(!ok && err.contains("--mode `grey`"), "{err}");
    let (ok, _, err) = beliefscope(&["run", "--mode", "rgb"]);
    assert!(!ok && err.contains("analytic:flip has no images"), "{err}");
    let dir = std::env::temp_dir().join(format!("beliefscope-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let srl = dir.join("srl.toml");
    std::fs::write(&srl, "[rule]\nname = \"srl\"\nbeta = 2.0\n").unwrap();
    let (ok, _, err) = beliefscope(&[
        "run",
        "--tracker",
        "chpf",
        "--frames",
        "2",
        "--particles",
        "10",
        "--config",
        srl.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("sets rule `srl`"),
        "a config whose rule is not run is said: {err}"
    );
    // The metrics of an analytic run are written too, with each frame's errors.
    let metrics = dir.join("analytic.json");
    let (ok, out, err) = beliefscope(&[
        "run",
        "--tracker",
        "chpf",
        "--frames",
        "3",
        "--particles",
        "20",
        "--metrics",
        metrics.to_str().unwrap(),
    ]);
    assert!(ok && out.contains("wrote"), "{out}{err}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    assert!(frames.iter().all(|f| f["rotation_error_rad"].is_number()));
    let _ = std::fs::remove_dir_all(&dir);
    // A folder of scenes is named as such, its message said once.
    if let Ok(scenes) = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/ycbv/scenes")
        .canonicalize()
    {
        let (ok, _, err) = beliefscope(&["run", "--sequence", scenes.to_str().unwrap()]);
        assert!(
            !ok && err.contains("holds scenes (0001, 0002, 0049)"),
            "{err}"
        );
        assert_eq!(err.matches("holds scenes").count(), 1, "{err}");
    }
}

#[test]
fn synth_lists_the_built_in_sequences_and_run_takes_them() {
    let (ok, out, _) = beliefscope(&["synth", "--list"]);
    assert!(ok);
    for name in [
        "builtin:occluded-mug",
        "builtin:banana-flip",
        "builtin:bench-19",
    ] {
        assert!(out.contains(name), "{name} missing in:\n{out}");
    }
    assert!(out.lines().count() >= 25);
    let dir = std::env::temp_dir().join(format!("beliefscope-cli-synth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let metrics = dir.join("m.json");
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:banana-flip",
        "--tracker",
        "chpf",
        "--particles",
        "40",
        "--frames",
        "3",
        "--metrics",
        metrics.to_str().expect("utf-8"),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("object banana"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&metrics).expect("metrics")).expect("json");
    assert_eq!(json["frames"].as_array().expect("frames").len(), 3);
    let (ok, _, err) = beliefscope(&["run", "--sequence", "builtin:teapot"]);
    assert!(
        !ok && err.contains("teapot") && err.contains("synth --list"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_prints_computed_figures_as_json() {
    let (ok, out, err) = beliefscope(&["bench", "--json", "--seconds", "0.01"]);
    assert!(ok, "{err}");
    let json: serde_json::Value = serde_json::from_str(&out).expect("json");
    let render = json["render"].as_array().expect("render figures");
    // Nine CPU figures, and nine more when a wgpu adapter exists; plus one for the
    // baseline instructions where the CPU has wider ones.
    let cpu: Vec<_> = render.iter().filter(|r| r["backend"] == "cpu").collect();
    assert!(
        cpu.len() == 9 || cpu.len() == 10,
        "{} CPU figures",
        cpu.len()
    );
    assert!(
        render.len() == cpu.len() || render.len() == cpu.len() + 9,
        "{} figures",
        render.len()
    );
    assert!(
        cpu.iter()
            .all(|r| ["baseline", "avx2", "avx512"]
                .contains(&r["instructions"].as_str().unwrap_or(""))),
        "every CPU figure names its instructions"
    );
    for r in render {
        for key in [
            "backend",
            "crop",
            "particles",
            "triangles",
            "hypotheses_per_s",
        ] {
            assert!(!r[key].is_null(), "no `{key}` in {r}");
        }
        assert_eq!(r["triangles"].as_u64(), Some(5120));
        assert!(r["hypotheses_per_s"].as_f64().expect("number") > 0.0);
    }
    let filter = json["filter"].as_array().expect("filter figures");
    assert!(
        filter
            .iter()
            .all(|f| f["bookkeeping_us"].as_f64().expect("number") > 0.0)
    );
    // Its parts, from the steps' own timings.
    for f in filter {
        for key in [
            "rule_us",
            "resample_us",
            "candidates_us",
            "motion_us",
            "weigh_us",
        ] {
            let value = f[key]
                .as_f64()
                .unwrap_or_else(|| panic!("no `{key}` in {f}"));
            assert!(value.is_finite() && value >= 0.0, "{key} = {value} in {f}");
        }
    }
    let track = json["track"].as_array().expect("tracking figures");
    // CH-PF at N = 50 and 200, with the depth model, with the colour model in RGB mode,
    // with the learned doubt, and with the learned doubt and the embedding likelihood
    // (from each hypothesis' rendering and from the codebook), the networks on the CPU;
    // in a build with `learn-wgpu` where an adapter exists, the six learned rows again
    // on wgpu.
    let on_cpu: Vec<_> = track
        .iter()
        .filter(|t| t["network_device"] == "cpu")
        .cloned()
        .collect();
    assert_eq!(on_cpu.len(), 10);
    assert!(
        track.len() == 10 || track.len() == 16,
        "{} rows",
        track.len()
    );
    let track = &on_cpu;
    for (mode, evidence) in [
        ("rgbd", "depth"),
        ("rgb", "rgb"),
        ("rgbd", "learned"),
        ("rgbd", "embedding"),
        ("rgbd", "embedding-codebook"),
    ] {
        assert_eq!(
            track
                .iter()
                .filter(|t| t["evidence"] == evidence && t["mode"] == mode)
                .count(),
            2,
            "{evidence}"
        );
    }
    for t in track {
        for key in [
            "tracker",
            "particles",
            "mode",
            "evidence",
            "network_device",
            "fps",
        ] {
            assert!(!t[key].is_null(), "no `{key}` in {t}");
        }
        assert!(t["fps"].as_f64().expect("number") > 0.0);
        // The step's parts: rendering alone, the comparison beyond it, the candidate
        // draws and the bookkeeping, and the ratio of the step to its rendering.
        let ms = |key: &str| {
            t[key]
                .as_f64()
                .unwrap_or_else(|| panic!("no `{key}` in {t}"))
        };
        assert!(ms("render_ms") > 0.0, "{t}");
        for key in ["evidence_ms", "candidates_ms", "bookkeeping_ms"] {
            assert!(ms(key) >= 0.0 && ms(key).is_finite(), "{key} in {t}");
        }
        let ratio = ms("step_ms") / ms("render_ms");
        assert!(
            (ms("step_over_render") - ratio).abs() <= 1e-9 * ratio.max(1.0),
            "{t}"
        );
    }
    // The labelling figures: the registration and the three pipelines over 60 frames.
    // The articulated rows: WAGER with the shape cue and with the learned unary.
    let articulated = json["articulated"].as_array().expect("articulated figures");
    for unary in ["shape", "learned"] {
        let rows: Vec<_> = articulated.iter().filter(|b| b["unary"] == unary).collect();
        assert_eq!(rows.len(), 2, "{unary}: {articulated:?}");
        for b in rows {
            assert_eq!(b["nodes"].as_u64(), Some(29), "{b}");
            assert!(b["fps"].as_f64().expect("number") > 0.0, "{b}");
            assert!(b["unary_ms"].as_f64().expect("number") > 0.0, "{b}");
        }
    }
    let label = json["label"].as_array().expect("labelling figures");
    let what: Vec<&str> = label
        .iter()
        .map(|l| l["what"].as_str().unwrap_or(""))
        .collect();
    assert_eq!(what, ["registration", "icp", "ekf", "icp+ekf"]);
    for l in label {
        assert!(l["ms"].as_f64().expect("number") > 0.0, "{l}");
    }
    assert_eq!(label[1]["frames"].as_u64(), Some(60));
    // The recording figures: with and without the frame images, each share recomputed.
    let record = json["record"].as_array().expect("recording figures");
    if cfg!(feature = "record") {
        let images: Vec<bool> = record
            .iter()
            .map(|r| r["images"].as_bool().expect("bool"))
            .collect();
        assert_eq!(images, [true, false]);
        let f = |r: &serde_json::Value, k: &str| r[k].as_f64().expect("number");
        for r in record {
            let (step, recorded, recorder) = (
                f(r, "step_ms"),
                f(r, "recorded_step_ms"),
                f(r, "recorder_ms"),
            );
            assert!(step > 0.0 && recorder > 0.0 && recorder < recorded, "{r}");
            let share = ((recorded - step) / recorded).max(0.0);
            assert!((f(r, "record_share") - share).abs() < 1e-12, "{r}");
            assert!(
                (f(r, "recorder_share") - recorder / recorded).abs() < 1e-12,
                "{r}"
            );
        }
        // The frame images are most of the file.
        assert!(
            f(&record[0], "bytes_per_frame") > 5.0 * f(&record[1], "bytes_per_frame"),
            "{record:?}"
        );
    } else {
        assert!(record.is_empty(), "no recordings in this build");
    }
    let app = &json["app"];
    if cfg!(not(feature = "app")) {
        assert!(app.is_null(), "no debugger in this build: {app}");
        return;
    }
    assert_eq!(app["trackers"].as_u64(), Some(3), "{app}");
    assert!(app["ui_frames"].as_u64().expect("number") > 0, "{app}");
    assert!(
        app["ui_frame_ms_max"].as_f64().expect("number") > 0.0,
        "{app}"
    );
}

/// `bench --long-sequence` runs the debugger over the first frames of `long-pole` and
/// reports the memory and scrubs it measured (the README gives the 2,000-frame figures).
#[cfg(feature = "app")]
#[test]
fn bench_long_sequence_measures_the_debuggers_memory_and_scrubs() {
    // More frames than the run and the UI keep, so that jumps read frames again.
    let (ok, out, err) = beliefscope(&["bench", "--long-sequence", "--frames", "40", "--json"]);
    assert!(ok, "{err}");
    let f: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(f["sequence"], "builtin:long-pole");
    assert_eq!(f["frames"].as_u64(), Some(40), "{f}");
    assert_eq!(f["trackers"].as_array().map(Vec::len), Some(3), "{f}");
    assert_eq!(f["particles"].as_u64(), Some(200));
    let num = |key: &str| {
        f[key]
            .as_f64()
            .unwrap_or_else(|| panic!("no `{key}` in {f}"))
    };
    // Opening the debugger and tracking load models and keep records: memory grows.
    assert!(num("rss_before_mb") > 0.0, "{f}");
    assert!(num("rss_mb") > num("rss_before_mb") + 10.0, "{f}");
    assert!(num("peak_rss_mb") >= num("rss_mb"), "{f}");
    assert_eq!(f["scrubs"].as_u64(), Some(200));
    assert!(num("scrub_ms_median") > 0.0, "{f}");
    // Whether a jump to a frame not kept comes a UI frame late (its read outlasting the
    // UI frame) depends on the machine's speed, and on a fast one none does: counted,
    // not asserted (a timed assertion; it failed now and then, before this was changed).
    let reads = f["scrub_reads"].as_u64().expect("count");
    assert!(reads <= 200, "{f}");
    assert!(f["scrub_ui_frames_late_max"].as_u64().is_some(), "{f}");
    assert!(num("ui_frame_ms_median") > 0.0, "{f}");
    // Jumps back while the trackers ran on came before the run's end.
    assert!(
        f["scrubs_while_tracking"].as_u64().expect("count") >= 1,
        "{f}"
    );
    assert!(num("scrub_while_tracking_ms_median") > 0.0, "{f}");
    // `--frames` belongs to `--long-sequence`, and `--seconds` does not.
    let (ok, _, err) = beliefscope(&["bench", "--frames", "8"]);
    assert!(!ok && err.contains("--long-sequence"), "{err}");
    let (ok, _, err) = beliefscope(&["bench", "--long-sequence", "--seconds", "1"]);
    assert!(!ok && err.contains("--seconds"), "{err}");
}

/// A `snapshot` run either wrote `png` of `size`, or, without a wgpu adapter (and not
/// required to have one), said so clearly.
#[cfg(feature = "app")]
fn expect_snapshot_png(
    (ok, out, err): (bool, &str, &str),
    png: &std::path::Path,
    size: (u32, u32),
) {
    if ok {
        assert!(out.contains("wrote"), "{out}");
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(png).expect("the PNG is there"),
        ));
        let info = decoder.read_info().expect("a PNG").info().clone();
        assert_eq!((info.width, info.height), size);
    } else {
        assert!(
            !wgpu_required(),
            "BELIEFSCOPE_REQUIRE_GPU=1 but snapshot failed: {err}"
        );
        assert!(err.contains("adapter"), "a clear error, not a panic: {err}");
        eprintln!("skipped: snapshot needs a wgpu adapter ({err})");
    }
}

#[cfg(feature = "app")]
#[test]
fn snapshot_writes_a_png_of_the_app_and_refuses_bad_arguments() {
    let dir = std::env::temp_dir().join(format!("beliefscope-snapshot-{}", std::process::id()));
    let png = dir.join("image.png");
    let png_arg = png.to_string_lossy().into_owned();
    let (ok, out, err) = beliefscope(&[
        "snapshot",
        "--frame",
        "2",
        "--panel",
        "image",
        "--particles",
        "30",
        "--width",
        "320",
        "--height",
        "260",
        "--out",
        &png_arg,
    ]);
    expect_snapshot_png((ok, &out, &err), &png, (320, 260));
    let (ok, _, err) = beliefscope(&["snapshot", "--panel", "nope", "--out", &png_arg]);
    assert!(!ok);
    assert!(err.contains("--panel `nope`"), "{err}");
    let (ok, _, err) = beliefscope(&["view", "--tracker", "chpf,magic"]);
    assert!(!ok);
    assert!(err.contains("magic"), "{err}");
    // Without a display, `view` says so in one line and points to what works headless.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .arg("view")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("binary runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no display") && err.contains("snapshot") && err.contains("run --save"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let (ok, _, err) = beliefscope(&[
        "snapshot",
        "--sequence",
        "builtin:nothing-here",
        "--out",
        &png_arg,
    ]);
    assert!(!ok);
    assert!(err.contains("nothing-here"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// True when CI demands the wgpu tests (`BELIEFSCOPE_REQUIRE_GPU=1`).
#[cfg(feature = "app")]
fn wgpu_required() -> bool {
    std::env::var("BELIEFSCOPE_REQUIRE_GPU").as_deref() == Ok("1")
}

#[test]
fn rgb_mode_runs_without_depth_and_says_so_in_the_metrics() {
    let dir = std::env::temp_dir().join(format!("beliefscope-cli-rgb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let metrics = dir.join("m.json");
    let (ok, stdout, stderr) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:banana-flip",
        "--mode",
        "rgb",
        "--tracker",
        "chpf",
        "--particles",
        "40",
        "--frames",
        "4",
        "--metrics",
        metrics.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("mode rgb"), "{stdout}");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&metrics).unwrap()).unwrap();
    assert_eq!(m["mode"], "rgb");
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 4);
    // The colour model scored the particles: some doubt and some support.
    assert!(
        frames
            .iter()
            .all(|f| f["mean_likelihood"].as_f64().unwrap() > 0.0)
    );
    assert!(
        frames
            .iter()
            .any(|f| f["mean_doubt"].as_f64().unwrap() > 0.0)
    );
    let (ok, _, stderr) =
        beliefscope(&["run", "--sequence", "builtin:banana-flip", "--mode", "grey"]);
    assert!(!ok && stderr.contains("expected rgbd or rgb"), "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn eval_writes_one_row_per_run_and_agrees_with_run() {
    let dir = std::env::temp_dir().join(format!("beliefscope-cli-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("eval");
    let common = ["--particles", "20", "--frames", "3"];
    let mut args = vec![
        "eval",
        "--sequences",
        "builtin:bench-00",
        "builtin:bench-05",
        "--trackers",
        "chpf,none",
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(common);
    let (ok, stdout, stderr) = beliefscope(&args);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("| chpf |"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("sequence,object,tracker,mode,seed,occluded,auc_add,auc_add_s"));
    assert_eq!(lines.len(), 1 + 2 * 2 * 2);
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("occluded (1 sequences)") && table.contains("unoccluded (1 sequences)"));
    for plot in ["auc_add_s.png", "accuracy_add_s.png", "rate.png"] {
        let bytes = std::fs::read(out.join(plot)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 1000,
            "{plot}"
        );
    }
    assert!(
        table.contains("auc_by_condition.png"),
        "the table names the plots"
    );

    // The same run by hand gives the same AUC.
    let metrics = dir.join("m.json");
    let mut run = vec![
        "run",
        "--sequence",
        "builtin:bench-05",
        "--tracker",
        "chpf,none",
        "--seed",
        "1",
        "--metrics",
        metrics.to_str().unwrap(),
    ];
    run.extend(common);
    let (ok, _, stderr) = beliefscope(&run);
    assert!(ok, "{stderr}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("m-chpf.json")).unwrap()).unwrap();
    let row = lines
        .iter()
        .find(|l| l.starts_with("builtin:bench-05,") && l.contains(",chpf,rgbd,1,"))
        .expect("a row for bench-05, chpf, seed 1");
    let cells: Vec<&str> = row.split(',').collect();
    assert_eq!(cells[5], "true", "bench-05 has an occluder");
    let auc_add_s: f64 = cells[7].parse().unwrap();
    assert!((auc_add_s - m["auc_add_s"].as_f64().unwrap()).abs() < 1e-6);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn articulated_run_and_eval_write_per_link_errors_and_the_joint_curve() {
    let dir = std::env::temp_dir().join(format!("beliefscope-articulated-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let potentials = dir.join("potentials.json");
    let pot = potentials.to_string_lossy().into_owned();
    let metrics = dir.join("m.json");
    let m = metrics.to_string_lossy().into_owned();
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/pole/lateral-walk",
        "--frames",
        "3",
        "--particles",
        "20",
        "--potentials",
        &pot,
        "--metrics",
        &m,
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("learnt the pairwise potentials"), "{out}");
    assert!(potentials.exists(), "the potentials are cached");
    for tracker in ["dnbp", "wager"] {
        let path = dir.join(format!("m-{tracker}.json"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let frames = json["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0]["link_errors_m"].as_array().unwrap().len(), 29);
        let shares = frames[2]["shares"].as_array().unwrap();
        for s in shares {
            let abc: f64 = s[1]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .sum();
            assert!((abc - 1.0).abs() < 1e-9, "{s}");
        }
    }
    // A second run reads the cache instead of learning again, also one written before
    // caches said their point (they were all of the centres).
    let mut cache: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&potentials).unwrap()).unwrap();
    assert_eq!(cache["point"], "centre");
    cache.as_object_mut().unwrap().remove("point");
    std::fs::write(&potentials, cache.to_string()).unwrap();
    let one_frame = || {
        beliefscope(&[
            "run",
            "--sequence",
            "builtin:lumber/pole/lateral-walk",
            "--frames",
            "1",
            "--particles",
            "10",
            "--tracker",
            "wager",
            "--potentials",
            &pot,
        ])
    };
    let (ok, out, err) = one_frame();
    assert!(ok, "{err}");
    assert!(!out.contains("learnt"), "{out}");
    // A cache from before the shape cues (none stored) is learnt again, not used.
    let mut cache: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&potentials).unwrap()).unwrap();
    assert_eq!(cache["shapes"].as_array().map(Vec::len), Some(29));
    cache.as_object_mut().unwrap().remove("shapes");
    std::fs::write(&potentials, cache.to_string()).unwrap();
    let (ok, out, err) = one_frame();
    assert!(ok, "{err}");
    assert!(out.contains("learnt the pairwise potentials"), "{out}");

    let eval_dir = dir.join("eval");
    let (ok, out, err) = beliefscope(&[
        "eval",
        "--sequences",
        "builtin:lumber/whiteboard-wide/turning",
        "builtin:lumber/whiteboard-narrow/turning",
        "--trackers",
        "dnbp,wager",
        "--seeds",
        "2",
        "--frames",
        "2",
        "--particles",
        "15",
        "--potentials",
        &pot,
        "--out",
        &eval_dir.to_string_lossy(),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("joint_curve.png"), "{out}");
    let csv = std::fs::read_to_string(eval_dir.join("joint_curve.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("tracker,point,threshold_m,fraction_below")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 2 * 19);
    assert!(rows.iter().all(|r| r[1] == "centre"), "{csv}");
    for tracker in ["dnbp", "wager"] {
        let fractions: Vec<f64> = rows
            .iter()
            .filter(|r| r[0] == tracker)
            .map(|r| r[3].parse().unwrap())
            .collect();
        assert_eq!(fractions.len(), 19);
        assert_eq!(fractions[0], 0.0);
        assert!(fractions.windows(2).all(|w| w[0] <= w[1]), "{fractions:?}");
        assert!(fractions[18] <= 1.0);
    }
    // The curve recomputed here from the per-link errors each job wrote: for each tracker
    // the share of all its link errors (every link, frame, seed and sequence) strictly
    // below 5 cm · k.
    let mut errors: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    // The same split by (setup or "all", tracker, seed), for the spread over seeds.
    let mut per_seed: std::collections::BTreeMap<(String, String, u64), Vec<f64>> =
        Default::default();
    for entry in std::fs::read_dir(eval_dir.join("jobs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|x| x != "json") {
            continue;
        }
        let job: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let robot = &job["robot"];
        let tracker = robot["tracker"].as_str().unwrap().to_string();
        let seed = robot["seed"].as_u64().unwrap();
        let setup = robot["sequence"]
            .as_str()
            .unwrap()
            .split('/')
            .nth(1)
            .unwrap()
            .to_string();
        let e = errors.entry(tracker.clone()).or_default();
        let mut mine = Vec::new();
        for f in robot["frames"].as_array().unwrap() {
            let links = f["link_errors_m"].as_array().unwrap();
            assert_eq!(links.len(), 29);
            mine.extend(links.iter().map(|l| l[1].as_f64().unwrap()));
        }
        e.extend_from_slice(&mine);
        for key in [setup, "all".to_string()] {
            per_seed
                .entry((key, tracker.clone(), seed))
                .or_default()
                .extend_from_slice(&mine);
        }
    }
    for (tracker, e) in &errors {
        assert_eq!(e.len(), 29 * 2 * 2 * 2, "{tracker}");
        let ours: Vec<&Vec<String>> = rows.iter().filter(|r| &r[0] == tracker).collect();
        for (k, row) in ours.iter().enumerate() {
            let threshold_m = 0.05 * k as f64;
            assert_eq!(row[2], format!("{threshold_m:.2}"));
            let below = e.iter().filter(|&&x| x < threshold_m).count() as f64 / e.len() as f64;
            let written: f64 = row[3].parse().unwrap();
            assert!(
                (written - below).abs() < 1e-6,
                "{tracker} at {threshold_m} m: {written} written, {below} recomputed"
            );
        }
        let at_90 = e.iter().filter(|&&x| x < 0.9).count();
        assert!(
            0 < at_90 && at_90 < e.len(),
            "{tracker}: a curve that says nothing"
        );
    }
    assert_eq!(errors.len(), 2);
    assert!(eval_dir.join("joint_curve.png").exists());
    // Per setup: the same curve for each of the two setups, which hold as many link
    // estimates each, so that their mean is the overall curve.
    let by_setup = std::fs::read_to_string(eval_dir.join("joint_curve_by_setup.csv")).unwrap();
    let mut lines = by_setup.lines();
    assert_eq!(
        lines.next(),
        Some("setup,tracker,point,threshold_m,fraction_below")
    );
    let setup_rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(setup_rows.len(), 2 * 2 * 19);
    for (i, row) in rows.iter().enumerate() {
        let of = |setup: &str| -> f64 {
            setup_rows
                .iter()
                .find(|r| r[0] == setup && r[1] == row[0] && r[3] == row[2])
                .unwrap()[4]
                .parse()
                .unwrap()
        };
        let mean = 0.5 * (of("whiteboard-wide") + of("whiteboard-narrow"));
        let all: f64 = row[3].parse().unwrap();
        assert!((mean - all).abs() < 1e-5, "row {i}: {mean} vs {all}");
    }
    for setup in ["whiteboard-wide", "whiteboard-narrow"] {
        assert!(eval_dir.join(format!("joint_curve_{setup}.png")).exists());
    }
    // The spread over seeds, recomputed: each seed's share below each threshold, then
    // their mean and sample standard deviation over the two seeds (|a − b| / √2).
    let seeds_csv = std::fs::read_to_string(eval_dir.join("joint_curve_seeds.csv")).unwrap();
    let mut lines = seeds_csv.lines();
    assert_eq!(
        lines.next(),
        Some("setup,tracker,seeds,threshold_m,mean,std,min,max")
    );
    let seed_rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(
        seed_rows.len(),
        3 * 2 * 19,
        "two setups and all, two trackers"
    );
    let mut spread_seen = false;
    for row in &seed_rows {
        assert_eq!(row[2], "2", "{row:?}");
        let threshold_m: f64 = row[3].parse().unwrap();
        let shares: Vec<f64> = (0..2)
            .map(|seed| {
                let e = &per_seed[&(row[0].clone(), row[1].clone(), seed)];
                e.iter().filter(|&&x| x < threshold_m).count() as f64 / e.len() as f64
            })
            .collect();
        let mean = 0.5 * (shares[0] + shares[1]);
        let std = (shares[0] - shares[1]).abs() / 2f64.sqrt();
        let cells: Vec<f64> = row[4..8].iter().map(|c| c.parse().unwrap()).collect();
        let expected = [
            mean,
            std,
            shares[0].min(shares[1]),
            shares[0].max(shares[1]),
        ];
        for (written, want) in cells.iter().zip(expected) {
            assert!(
                (written - want).abs() < 1e-6,
                "{row:?}: expected {expected:?}"
            );
        }
        spread_seen |= std > 0.0;
    }
    assert!(spread_seen, "two seeds that agree everywhere: {seeds_csv}");
    let table = std::fs::read_to_string(eval_dir.join("table.md")).unwrap();
    for row in [
        "below a threshold (the error at each link's centre)",
        "| whiteboard-narrow | dnbp |",
        "| whiteboard-wide | wager |",
        "| all | wager |",
        "| all | wager | 2 |",
    ] {
        assert!(table.contains(row), "{table}");
    }
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/nowhere/lateral-walk",
        "--potentials",
        &pot,
    ]);
    assert!(!ok);
    assert!(err.contains("lumber/nowhere"), "{err}");
    // Joint locations: a cache of the centres is learnt again for them, and the metrics
    // say which point they measure.
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/pole/lateral-walk",
        "--frames",
        "1",
        "--particles",
        "10",
        "--tracker",
        "wager",
        "--point",
        "joint",
        "--potentials",
        &pot,
        "--metrics",
        &m,
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("learnt the pairwise potentials of the links' joint locations"),
        "{out}"
    );
    let cache: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&potentials).unwrap()).unwrap();
    assert_eq!(cache["point"], "joint");
    // One tracker: its metrics are the file asked for.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
    assert_eq!(json["point"], "joint");
    let joint_dir = dir.join("eval-joint");
    let (ok, out, err) = beliefscope(&[
        "eval",
        "--sequences",
        "builtin:lumber/whiteboard-wide/turning",
        "--trackers",
        "wager",
        "--seeds",
        "1",
        "--frames",
        "1",
        "--particles",
        "10",
        "--point",
        "joint",
        "--potentials",
        &pot,
        "--out",
        &joint_dir.to_string_lossy(),
    ]);
    assert!(ok, "{err}");
    assert!(!out.contains("learnt"), "{out}");
    let csv = std::fs::read_to_string(joint_dir.join("joint_curve.csv")).unwrap();
    assert!(
        csv.lines().skip(1).all(|l| l.starts_with("wager,joint,")),
        "{csv}"
    );
    let table = std::fs::read_to_string(joint_dir.join("table.md")).unwrap();
    assert!(
        table.contains("(the error at each link's joint location)"),
        "{table}"
    );
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/pole/lateral-walk",
        "--point",
        "knee",
    ]);
    assert!(!ok);
    assert!(err.contains("`knee` is not a link point"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `snapshot` on an articulated sequence renders the articulated debugger with the link
/// asked for; an unknown link is a clear error naming it.
/// A PNG's decoded bytes.
#[cfg(feature = "app")]
fn decoded_png(path: &std::path::Path) -> Vec<u8> {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("the PNG is there"),
    ));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut buf).expect("its pixels decode");
    buf.truncate(info.buffer_size());
    buf
}

#[cfg(feature = "app")]
#[test]
fn snapshot_of_an_articulated_sequence_shows_the_link_asked_for() {
    let dir = std::env::temp_dir().join(format!("beliefscope-bp-snapshot-{}", std::process::id()));
    let png = dir.join("bp.png");
    let png_arg = png.to_string_lossy().into_owned();
    let pot = dir.join("potentials.json").to_string_lossy().into_owned();
    let common = [
        "snapshot",
        "--sequence",
        "builtin:lumber/unoccluded/torso-arms",
        "--potentials",
        &pot,
        "--particles",
        "20",
        "--frame",
        "1",
        "--width",
        "700",
        "--height",
        "600",
        "--out",
        &png_arg,
    ];
    let (ok, out, err) = beliefscope(&[&common[..], &["--link", "right_elbow"]].concat());
    expect_snapshot_png((ok, &out, &err), &png, (700, 600));
    if ok {
        // Another link gives another picture (its particles, its inspector), decoded.
        let elbow = decoded_png(&png);
        let (ok, out, err) = beliefscope(&[&common[..], &["--link", "left_shin"]].concat());
        expect_snapshot_png((ok, &out, &err), &png, (700, 600));
        let shin = decoded_png(&png);
        assert_eq!(elbow.len(), shin.len());
        let differing = elbow
            .chunks_exact(4)
            .zip(shin.chunks_exact(4))
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            differing > 200,
            "the right elbow's and the left shin's snapshots differ in {differing} places"
        );
        // And the same link twice gives the same picture.
        let (ok, out, err) = beliefscope(&[&common[..], &["--link", "left_shin"]].concat());
        expect_snapshot_png((ok, &out, &err), &png, (700, 600));
        assert!(decoded_png(&png) == shin);
    }
    let (ok, _, err) = beliefscope(&[&common[..], &["--link", "tail"]].concat());
    assert!(!ok);
    assert!(
        err.contains("no link `tail`") || err.contains("adapter"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--unary`: the learned unary runs the articulated trackers and says so, and is refused
/// on an object sequence or when misspelt; a spec written with it reads back with it.
#[test]
fn the_learned_unary_is_chosen_on_the_command_line() {
    let dir = std::env::temp_dir().join(format!("beliefscope-unary-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("spec.toml");
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/unoccluded/torso-arms",
        "--unary",
        "learned",
        "--frames",
        "2",
        "--particles",
        "20",
        "--write-spec",
        spec.to_str().unwrap(),
    ]);
    assert!(ok, "{err}\n{out}");
    assert!(
        out.contains("the learned three-head network of §5.3 (--unary learned)"),
        "{out}"
    );
    assert!(out.contains("wager"), "{out}");
    let toml = std::fs::read_to_string(&spec).unwrap();
    assert!(toml.contains("unary = \"learned\""), "{toml}");
    let (ok, out, err) = beliefscope(&["run", "--spec", spec.to_str().unwrap()]);
    assert!(ok, "{err}\n{out}");
    assert!(out.contains("--unary learned"), "{out}");
    let (ok, _, err) = beliefscope(&["run", "--sequence", "analytic:flip", "--unary", "learned"]);
    assert!(!ok);
    assert!(err.contains("applies to articulated sequences"), "{err}");
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/unoccluded/torso-arms",
        "--unary",
        "network",
    ]);
    assert!(!ok);
    assert!(
        err.contains("expected shape, learned or learned:FILE"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// A run read from a spec takes every setting from it: a flag that would change the run
/// beside `--spec` is refused by name, not silently ignored. Flags with
/// defaults (`--mode`, `--seed`, `--detector`) are among them.
#[test]
fn flags_beside_a_spec_are_refused_not_ignored() {
    let cases = [
        ("run", "--mode", "rgb"),
        ("run", "--seed", "3"),
        ("run", "--detector", "sim"),
        ("run", "--particles", "10"),
        ("eval", "--seeds", "2"),
        ("eval", "--mode", "rgb"),
        ("eval", "--trackers", "chpf"),
        ("eval", "--particles", "10"),
        ("eval", "--detector", "sim"),
    ];
    for (command, flag, value) in cases {
        let mut args = vec![command, "--spec", "s.toml", flag, value];
        if command == "eval" {
            args.extend(["--out", "o"]);
        }
        let (ok, _, err) = beliefscope(&args);
        assert!(!ok, "{args:?} was accepted");
        assert!(
            err.contains("cannot be used with") && err.contains(flag),
            "{args:?}: {err}"
        );
    }
}
