//! Sweeps: the same `results.csv`, byte for byte, from `eval` on local threads, from the
//! jobs run one by one and merged, and from a sweep killed midway and run again (which
//! runs only the missing jobs); a job that fails is reported and the others' rows are all
//! there; `view --job`'s run is the job's; pooled AUCs agree with an independent
//! computation on real frames, and frames without ground truth are left out; the plots
//! carry text.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::beliefscope;

fn scratch(tag: &str) -> PathBuf {
    common::scratch(&format!("sweep-{tag}"))
}

fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Eight small jobs: two built-in sequences (one occluded), two trackers, two seeds.
const SPEC: &str = r#"
sequences = ["builtin:bench-00", "builtin:bench-05"]
trackers = ["chpf", "none"]
modes = ["rgbd"]
seeds = 2
particles = 15
frames = 3
"#;

fn job_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("jobs"))
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|x| x == "json"));
    files.sort();
    files
}

#[test]
fn local_job_by_job_and_resumed_sweeps_give_the_same_results() {
    let dir = scratch("same");
    let spec = dir.join("sweep.toml");
    std::fs::write(&spec, SPEC).unwrap();

    // 1. eval: plan, run on local threads, merge.
    let local = dir.join("local");
    let (ok, out, err) = beliefscope(&["eval", "--spec", arg(&spec), "--out", arg(&local)]);
    assert!(ok, "{err}");
    assert!(out.contains("| chpf |"), "{out}");
    let reference = std::fs::read(local.join("results.csv")).unwrap();
    let text = String::from_utf8_lossy(&reference).into_owned();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("sequence,object,tracker,mode,seed,occluded,auc_add,auc_add_s,mean_rate,frames,job")
    );
    assert_eq!(lines.count(), 8, "{text}");

    // 2. The jobs one by one, then merged.
    let by_job = dir.join("by-job");
    let (ok, _, err) = beliefscope(&["sweep", "plan", "--spec", arg(&spec), "--out", arg(&by_job)]);
    assert!(ok, "{err}");
    for k in 0..8 {
        let (ok, _, err) = beliefscope(&["sweep", "run", arg(&by_job), "--job", &k.to_string()]);
        assert!(ok, "job {k}: {err}");
    }
    let (ok, _, err) = beliefscope(&["sweep", "merge", arg(&by_job)]);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read(by_job.join("results.csv")).unwrap(),
        reference
    );

    // 3. Killed midway: the jobs done before are kept as they are and not run again.
    let resumed = dir.join("resumed");
    let (ok, _, err) = beliefscope(&[
        "sweep",
        "plan",
        "--spec",
        arg(&spec),
        "--out",
        arg(&resumed),
    ]);
    assert!(ok, "{err}");
    let mut child = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args(["sweep", "run", arg(&resumed)])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while job_files(&resumed).is_empty() && started.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let kept: Vec<(PathBuf, Vec<u8>, std::time::SystemTime)> = job_files(&resumed)
        .into_iter()
        .map(|p| {
            let modified = std::fs::metadata(&p).unwrap().modified().unwrap();
            (p.clone(), std::fs::read(&p).unwrap(), modified)
        })
        .collect();
    assert!(
        !kept.is_empty() && kept.len() < 8,
        "{} of 8 jobs were done when the sweep was killed",
        kept.len()
    );
    let (ok, out, err) = beliefscope(&["sweep", "run", arg(&resumed)]);
    assert!(ok, "{err}");
    assert!(
        out.contains(&format!(
            "ran {} jobs, skipped {} done before",
            8 - kept.len(),
            kept.len()
        )),
        "{out}"
    );
    for (path, bytes, modified) in &kept {
        assert_eq!(&std::fs::read(path).unwrap(), bytes);
        assert_eq!(
            &std::fs::metadata(path).unwrap().modified().unwrap(),
            modified
        );
    }
    let (ok, _, err) = beliefscope(&["sweep", "merge", arg(&resumed)]);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read(resumed.join("results.csv")).unwrap(),
        reference
    );

    // Every plot has its title drawn: dark pixels in the caption's band, where the
    // margin would otherwise be white.
    for plot in [
        "auc_add_s.png",
        "auc_by_condition.png",
        "accuracy_add_s.png",
        "rate.png",
    ] {
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(local.join(plot)).unwrap(),
        ));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.line_size / info.width as usize;
        let dark = (0..36usize)
            .flat_map(|y| (0..info.width as usize).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let p = &buf[y * info.line_size + x * channels..][..3];
                p.iter().all(|&c| c < 128)
            })
            .count();
        assert!(dark > 150, "{plot}: {dark} dark pixels where its title is");
    }
    let table = std::fs::read_to_string(local.join("table.md")).unwrap();
    assert!(table.contains("## Worst runs"), "{table}");
    let worst = std::fs::read_to_string(local.join("worst.csv")).unwrap();
    assert_eq!(
        worst.lines().next(),
        Some("tracker,job,sequence,object,mode,seed,auc_add_s,frame,add_s_m")
    );
    assert_eq!(worst.lines().count(), 1 + 2 * 4, "{worst}");
    let _ = std::fs::remove_dir_all(dir);
}

/// `view --job` opens the job's run: the debugger's estimates and rates up to the job's
/// worst frame are the job's, bit for bit.
#[cfg(feature = "app")]
#[test]
fn view_job_opens_the_jobs_run_at_its_worst_frame() {
    let dir = scratch("view-job");
    let spec = dir.join("sweep.toml");
    std::fs::write(
        &spec,
        "sequences = [\"builtin:bench-07\"]\ntrackers = [\"chpf\", \"rbpf\"]\nseeds = 1\nparticles = 20\nframes = 6\n",
    )
    .unwrap();
    let out_dir = dir.join("out");
    let (ok, _, err) = beliefscope(&["eval", "--spec", arg(&spec), "--out", arg(&out_dir)]);
    assert!(ok, "{err}");
    for file in job_files(&out_dir) {
        let job = beliefscope::sweep::JobResult::load(&file).unwrap();
        let metrics = job.object.as_ref().unwrap();
        let (worst, add_s) = job.worst_frame().unwrap();
        assert!(metrics.frames.iter().all(|f| f.add_s.unwrap() <= add_s));
        let mut app = beliefscope::app::App::new(&job.run, || {}).unwrap();
        app.go_to(worst);
        app.wait_idle();
        assert_eq!(app.current_frame(), worst);
        let records = app.records(0);
        assert!(records.len() > worst);
        for (record, m) in records.iter().zip(&metrics.frames) {
            assert_eq!(record.report.estimate.to_row_major(), m.camera_from_object);
            assert_eq!(record.report.plan.rate, m.rate);
            assert_eq!(record.accuracy.add_s_m, m.add_s);
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_failing_job_is_reported_and_the_others_are_merged() {
    let dir = scratch("failing");
    let data = dir.join("data");
    let (ok, _, err) = beliefscope(&["synth", "banana-flip", "--out", arg(&data), "--frames", "4"]);
    assert!(ok, "{err}");
    let scene = data.join("test").join("000000");
    // Frame 2's depth is cut short.
    let depth = scene.join("depth").join("000002.png");
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, &bytes[..bytes.len() / 3]).unwrap();
    let spec = dir.join("sweep.toml");
    std::fs::write(
        &spec,
        format!(
            "sequences = [{:?}, \"builtin:bench-00\"]\ntrackers = [\"chpf\"]\nseeds = 1\nparticles = 15\nframes = 4\n",
            scene.to_str().unwrap()
        ),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let (ok, out, err) = beliefscope(&["eval", "--spec", arg(&spec), "--out", arg(&out_dir)]);
    assert!(!ok, "a failed job fails the eval");
    assert!(err.contains("job 0") && err.contains("000002.png"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.contains("job 0 failed"), "{out}");
    let csv = std::fs::read_to_string(out_dir.join("results.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 1, "{csv}");
    assert!(rows[0].starts_with("builtin:bench-00,"), "{csv}");
    // The failed job keeps the frames done before its error.
    let job =
        beliefscope::sweep::JobResult::load(&out_dir.join("jobs").join("000000.json")).unwrap();
    assert!(job.error.as_deref().unwrap().contains("000002.png"));
    assert_eq!(job.object.unwrap().frames.len(), 2);
    let (ok, out, _) = beliefscope(&["sweep", "status", arg(&out_dir)]);
    assert!(
        ok && out.contains("1 done, 1 failed [0], 0 missing"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// The toolbox's VOCap, written out here again: the right-end sum of the accuracy over
/// the sorted distances up to 10 cm.
fn vocap(distances: &[f64]) -> f64 {
    let n = distances.len() as f64;
    let mut d: Vec<f64> = distances.iter().copied().filter(|d| *d <= 0.1).collect();
    d.sort_by(f64::total_cmp);
    let mut area = 0.0;
    let mut previous = 0.0;
    for (k, x) in d.iter().enumerate() {
        // Up to the (k+1)-th smallest distance the accuracy counts it: (k+1)/n.
        area += (x - previous) * (k + 1) as f64 / n;
        previous = *x;
    }
    area += (0.1 - previous) * d.len() as f64 / n;
    area / 0.1
}

#[test]
fn frames_without_ground_truth_are_left_out_of_the_auc() {
    let dir = scratch("no-truth");
    let data = dir.join("data");
    let (ok, _, err) = beliefscope(&["synth", "banana-flip", "--out", arg(&data), "--frames", "6"]);
    assert!(ok, "{err}");
    let scene = data.join("test").join("000000");
    // The object is unannotated in frames 1 and 4.
    let gt_path = scene.join("scene_gt.json");
    let mut gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&gt_path).unwrap()).unwrap();
    let ids: Vec<String> = gt.as_object().unwrap().keys().cloned().collect();
    let mut sorted: Vec<(u64, String)> = ids
        .iter()
        .map(|k| (k.parse().unwrap(), k.clone()))
        .collect();
    sorted.sort();
    for k in [1, 4] {
        gt[&sorted[k].1] = serde_json::json!([]);
    }
    std::fs::write(&gt_path, gt.to_string()).unwrap();
    let metrics = dir.join("m.json");
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        arg(&scene),
        "--tracker",
        "chpf",
        "--particles",
        "30",
        "--metrics",
        arg(&metrics),
    ]);
    assert!(ok, "{err}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 6);
    assert!(frames[1]["add_s"].is_null() && frames[4]["add_s"].is_null());
    let annotated: Vec<f64> = frames.iter().filter_map(|f| f["add_s"].as_f64()).collect();
    assert_eq!(annotated.len(), 4);
    let auc = m["auc_add_s"].as_f64().unwrap();
    assert!(
        (auc - vocap(&annotated)).abs() < 1e-9,
        "{auc} vs {}",
        vocap(&annotated)
    );
    // Counting the unannotated frames as misses (as before) would scale it by 4/6.
    assert!(auc > 0.1, "{auc}");
    let mut with_misses = annotated.clone();
    with_misses.extend([f64::INFINITY, f64::INFINITY]);
    assert!((vocap(&with_misses) - auc * 4.0 / 6.0).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn pooled_aucs_agree_with_an_independent_computation_on_real_frames() {
    let Some(scenes) = common::shared_path("data/ycbv/scenes") else {
        return;
    };
    let Some(python) = common::python_with_numpy() else {
        return;
    };
    let dir = scratch("pooled");
    let spec = dir.join("sweep.toml");
    // The sugar box is in scenes 0001 and 0049: its pooled AUC is over both.
    std::fs::write(
        &spec,
        format!(
            "sequences = [{:?}, {:?}]\nobjects = [\"004_sugar_box\"]\ntrackers = [\"chpf\", \"srl\"]\nseeds = 2\nparticles = 30\nframes = 5\n",
            scenes.join("0001").to_str().unwrap(),
            scenes.join("0049").to_str().unwrap()
        ),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let (ok, _, err) = beliefscope(&["eval", "--spec", arg(&spec), "--out", arg(&out_dir)]);
    assert!(ok, "{err}");
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/pooled_auc.py");
    let out = Command::new(&python)
        .arg(&tool)
        .arg(&out_dir)
        .arg(scenes.join("../models"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let theirs = theirs.as_array().unwrap();
    assert_eq!(theirs.len(), 2 * 2, "one per tracker and seed");
    let pooled = std::fs::read_to_string(out_dir.join("pooled.csv")).unwrap();
    let mut reader = csv::Reader::from_reader(pooled.as_bytes());
    let ours: Vec<csv::StringRecord> = reader
        .records()
        .map(|r| r.unwrap())
        .filter(|r| &r[1] == "all")
        .collect();
    assert_eq!(ours.len(), theirs.len(), "{pooled}");
    for t in theirs {
        let row = ours
            .iter()
            .find(|r| {
                r[2] == *t["object"].as_str().unwrap()
                    && r[3] == *t["tracker"].as_str().unwrap()
                    && r[4].parse::<u64>().unwrap() == t["seed"].as_u64().unwrap()
            })
            .unwrap();
        assert_eq!(
            row[5].parse::<u64>().unwrap(),
            t["frames"].as_u64().unwrap()
        );
        assert_eq!(t["frames"].as_u64(), Some(10), "five frames of each scene");
        for (col, key) in [(6, "auc_add"), (7, "auc_add_s")] {
            let (a, b): (f64, f64) = (row[col].parse().unwrap(), t[key].as_f64().unwrap());
            assert!((a - b).abs() < 1e-5, "{key}: ours {a}, recomputed {b}");
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}
