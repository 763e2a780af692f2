//! A run is a function of (sequence, config, seed): same inputs give bit-identical reports
//! at any thread count — the analytic model, the depth and colour evidence on a synthetic
//! scene (parallel rendering and scoring), the PoseRBPF baselines (parallel codebook
//! scoring), the BP trackers (sequential today, so that a parallel version is held to the
//! same) and a whole sweep (parallel jobs, each job's tracking parallel too).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::StepReport;
use beliefscope::bp::BpReport;
use beliefscope::run::{AnyRun, Reports, RunSpec, TrackerOptions, TrackerSpec};
use beliefscope::session::Mode;

/// `f` on a pool of `threads` threads.
fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(f)
}

/// The run's reports as JSON, timings zeroed: equal strings are equal bits (the JSON
/// writes each float's shortest round-trip form, and −0 as `-0.0`).
fn reports_json(spec: &RunSpec) -> String {
    match spec.open().expect("the spec opens") {
        AnyRun::Object(mut run) => {
            let mut reports = Reports::<StepReport>::new(spec.trackers.len());
            run.run_all(&mut [&mut reports]).expect("the run succeeds");
            let reports: Vec<Vec<StepReport>> = reports
                .into_reports()
                .iter()
                .map(|r| r.iter().map(StepReport::without_timings).collect())
                .collect();
            assert!(reports.iter().all(|r| r.len() == spec.frames.unwrap_or(0)));
            serde_json::to_string(&reports).expect("JSON")
        }
        AnyRun::Robot(mut run) => {
            let mut reports = Reports::<BpReport>::new(spec.trackers.len());
            run.run_all(&mut [&mut reports]).expect("the run succeeds");
            let mut reports = reports.into_reports();
            for r in reports.iter_mut().flatten() {
                r.time_s = 0.0;
            }
            assert!(reports.iter().all(|r| r.len() == spec.frames.unwrap_or(0)));
            serde_json::to_string(&reports).expect("JSON")
        }
    }
}

/// The same spec on 1, 2 and 3 threads gives the same reports, bit for bit.
fn same_on_one_two_and_three_threads(spec: &RunSpec) {
    let one = on_threads(1, || reports_json(spec));
    for threads in [2, 3] {
        let other = on_threads(threads, || reports_json(spec));
        assert!(
            one == other,
            "{} on {threads} threads differs from one thread",
            spec.sequence
        );
    }
}

fn spec(sequence: &str, mode: Mode, trackers: &str, particles: usize, frames: usize) -> RunSpec {
    RunSpec {
        sequence: sequence.into(),
        mode,
        trackers: TrackerSpec::from_names(trackers, &TrackerOptions::particles(particles))
            .expect("known trackers"),
        seed: 5,
        frames: Some(frames),
        ..RunSpec::default()
    }
}

/// The image evidence on a synthetic occluded scene, both modes, with the rule-based
/// filters and the PoseRBPF baselines: rendering, scoring and the codebook match run in
/// parallel.
#[test]
fn image_evidence_and_pose_rbpf_are_bit_identical_at_any_thread_count() {
    for mode in [Mode::Rgbd, Mode::Rgb] {
        let spec = spec("builtin:bench-05", mode, "chpf,srl+codebook,rbpf++", 40, 4);
        same_on_one_two_and_three_threads(&spec);
    }
}

/// The BP trackers on a generated humanoid sequence (the unary's depth images and the
/// messages; a thread pool must not change them).
#[test]
fn bp_trackers_are_bit_identical_at_any_thread_count() {
    let dir = common::scratch("determinism-bp");
    let mut spec = spec(
        "builtin:lumber/pole/lateral-walk",
        Mode::Rgbd,
        "dnbp,wager",
        20,
        3,
    );
    spec.potentials = Some(dir.join("potentials.json"));
    // Learn the potentials once, outside the comparison.
    spec.open().expect("the potentials are learnt");
    same_on_one_two_and_three_threads(&spec);
    // The learned unary's network runs in batches on the tensor backend's threads.
    spec.unary = beliefscope::run::UnaryChoice::Learned(None);
    same_on_one_two_and_three_threads(&spec);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sweep's jobs run in parallel (and each job's tracking too): `eval` on 1, 2 and 3
/// threads writes the same results and the same per-job frames.
#[test]
fn a_sweep_is_bit_identical_at_any_thread_count() {
    let dir = common::scratch("determinism-sweep");
    let spec = dir.join("sweep.toml");
    std::fs::write(
        &spec,
        "sequences = [\"builtin:bench-00\", \"builtin:bench-05\"]\ntrackers = [\"chpf\", \"rbpf++\"]\nmodes = [\"rgbd\", \"rgb\"]\nseeds = 2\nparticles = 15\nframes = 3\n",
    )
    .unwrap();
    let sweep = |threads: usize| {
        let out = dir.join(format!("t{threads}"));
        let result = std::process::Command::new(env!("CARGO_BIN_EXE_beliefscope"))
            .args(["eval", "--spec"])
            .arg(&spec)
            .arg("--out")
            .arg(&out)
            .env("RAYON_NUM_THREADS", threads.to_string())
            .output()
            .expect("the binary runs");
        assert!(
            result.status.success(),
            "{}",
            String::from_utf8_lossy(&result.stderr)
        );
        let results = std::fs::read_to_string(out.join("results.csv")).unwrap();
        let mut jobs: Vec<(String, serde_json::Value)> = std::fs::read_dir(out.join("jobs"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .map(|p| {
                let mut json: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
                strip_timings(&mut json);
                (p.file_name().unwrap().to_string_lossy().into_owned(), json)
            })
            .collect();
        jobs.sort_by(|a, b| a.0.cmp(&b.0));
        (results, jobs)
    };
    let one = sweep(1);
    assert_eq!(one.1.len(), 16);
    for threads in [2, 3] {
        let other = sweep(threads);
        assert_eq!(one.0, other.0, "results.csv on {threads} threads");
        assert!(one.1 == other.1, "the jobs' frames on {threads} threads");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Drops every wall-clock field (`*_ms`, `*_s`, `timings`) from a job's JSON.
fn strip_timings(json: &mut serde_json::Value) {
    match json {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !(k.ends_with("_ms") || k.ends_with("_s") || k == "timings"));
            map.values_mut().for_each(strip_timings);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

fn run_on_threads(rule: &str, seed: u64, threads: usize) -> Vec<StepReport> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let scenario = common::scenario("flip", 25, seed);
        let mut filter = common::filter_for(&scenario, rule, 300, seed);
        common::run(&mut filter, &scenario)
            .iter()
            .map(StepReport::without_timings)
            .collect()
    })
}

#[test]
fn same_seed_gives_identical_reports_on_one_and_two_threads() {
    for rule in ["chpf", "augmcl", "e2e", "anneal"] {
        let a = run_on_threads(rule, 7, 1);
        let b = run_on_threads(rule, 7, 2);
        let c = run_on_threads(rule, 7, 2);
        assert_eq!(a, b, "{rule}: 1 vs 2 threads differ");
        assert_eq!(b, c, "{rule}: two runs on 2 threads differ");
        // Bit for bit, not merely equal as floats.
        for (ra, rb) in a.iter().zip(&b) {
            for (wa, wb) in ra.weights.iter().zip(rb.weights.iter()) {
                assert_eq!(wa.to_bits(), wb.to_bits());
            }
        }
    }
}

#[test]
fn a_different_seed_gives_a_different_run() {
    let a = run_on_threads("chpf", 7, 1);
    let b = run_on_threads("chpf", 8, 1);
    assert_ne!(a[0].particles, b[0].particles);
}

#[test]
fn reset_replays_the_same_run() {
    let scenario = common::scenario("track", 10, 3);
    let mut filter = common::filter_for(&scenario, "chpf", 100, 3);
    let first: Vec<StepReport> = common::run(&mut filter, &scenario)
        .iter()
        .map(StepReport::without_timings)
        .collect();
    filter.reset();
    let second: Vec<StepReport> = common::run(&mut filter, &scenario)
        .iter()
        .map(StepReport::without_timings)
        .collect();
    assert_eq!(first, second);
}
