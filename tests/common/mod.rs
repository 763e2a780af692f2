//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use beliefscope::dataset::analytic::{AnalyticScenario, AnalyticScenarioParams};
use beliefscope::eval::PoseError;
use beliefscope::filter::{GaussianCandidate, GaussianParams, RuleConfig};
use beliefscope::{EvidenceModel, ParticleFilter, StepReport, TrackerConfig};

/// A filter with `rule`'s defaults and `particles` particles on `scenario`, started around
/// the scenario's initial guess when it has one.
pub fn filter_for(
    scenario: &AnalyticScenario,
    rule: &str,
    particles: usize,
    seed: u64,
) -> ParticleFilter {
    let rule = RuleConfig::default_for(rule).expect("known rule");
    filter_with(scenario, rule, particles, seed)
}

/// The same with the rule's parameters given.
pub fn filter_with(
    scenario: &AnalyticScenario,
    rule: RuleConfig,
    particles: usize,
    seed: u64,
) -> ParticleFilter {
    let name = rule.name();
    let config = TrackerConfig {
        particles,
        ..TrackerConfig::with_rule(rule)
    };
    let model: Arc<dyn EvidenceModel> = Arc::new(scenario.evidence.clone());
    let filter = ParticleFilter::new(name, config, &scenario.params.object, model, seed)
        .expect("valid config");
    match scenario.initial_guess {
        Some(mean) => filter.with_initial(Box::new(GaussianCandidate {
            mean,
            params: GaussianParams {
                translation_sigma_m: 0.01,
                rotation_sigma_rad: 0.1,
            },
        })),
        None => filter,
    }
}

/// Runs the filter over every frame.
pub fn run(filter: &mut ParticleFilter, scenario: &AnalyticScenario) -> Vec<StepReport> {
    scenario
        .frames
        .iter()
        .map(|f| filter.step(f).expect("step succeeds"))
        .collect()
}

/// The estimate's error at each frame.
pub fn errors(reports: &[StepReport], scenario: &AnalyticScenario) -> Vec<PoseError> {
    reports
        .iter()
        .zip(&scenario.frames)
        .map(|(r, f)| {
            let truth = f
                .ground_truth(&scenario.params.object)
                .expect("analytic truth");
            PoseError::between(&r.estimate, truth)
        })
        .collect()
}

/// A named analytic scenario with `frames` frames.
pub fn scenario(name: &str, frames: usize, seed: u64) -> AnalyticScenario {
    let mut params = AnalyticScenarioParams::named(name).expect("known scenario");
    params.frames = frames;
    AnalyticScenario::generate(params, seed)
}

/// A fresh scratch folder `beliefscope-<tag>-<pid>` in the system's temporary folder.
pub fn scratch(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("beliefscope-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}

/// Runs the `beliefscope` binary with `args`: (success, stdout, stderr).
pub fn beliefscope(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args(args)
        .output()
        .expect("the binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Whether `BELIEFSCOPE_REQUIRE_DATA` is set (`.ci/run` sets it): then a test that needs
/// `../shared` (the real frames, the Digit URDF, the metrics tool and a Python to run it)
/// fails instead of skipping.
pub fn data_required() -> bool {
    std::env::var_os("BELIEFSCOPE_REQUIRE_DATA").is_some_and(|v| !v.is_empty() && v != "0")
}

/// Skips a test with `why`, or fails it when [`data_required`].
pub fn skip_or_fail(why: &str) {
    assert!(
        !data_required(),
        "BELIEFSCOPE_REQUIRE_DATA is set but {why}"
    );
    eprintln!("skipped: {why}");
}

/// `../shared/<relative>` beside the checkout, or `None` with a skip message when absent
/// (a failure under `BELIEFSCOPE_REQUIRE_DATA`).
pub fn shared_path(relative: &str) -> Option<std::path::PathBuf> {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared")
        .join(relative);
    if path.exists() {
        Some(path)
    } else {
        skip_or_fail(&format!("{} is absent", path.display()));
        None
    }
}

/// A Python with numpy and scipy (`BELIEFSCOPE_PYTHON`, set by `.ci/run`, else
/// `python3`), or `None` with a skip message (a failure under `BELIEFSCOPE_REQUIRE_DATA`).
pub fn python_with_numpy() -> Option<String> {
    let python = std::env::var("BELIEFSCOPE_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&python)
        .args(["-c", "import numpy, scipy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        Some(python)
    } else {
        skip_or_fail(&format!("{python} has no numpy and scipy"));
        None
    }
}

/// Runs the independent `../shared/tools/recompute_metrics.py` on a metrics file and
/// returns its JSON; `None` (with a skip message) without the tool or a Python with numpy
/// and scipy (`BELIEFSCOPE_PYTHON`, set by `.ci/run`, else `python3`). Under
/// `BELIEFSCOPE_REQUIRE_DATA` either absence fails the test.
pub fn recompute_metrics(
    metrics: &std::path::Path,
    scene: &std::path::Path,
    object: &str,
) -> Option<serde_json::Value> {
    use std::process::Command;
    let tool = shared_path("tools/recompute_metrics.py")?;
    let python = std::env::var("BELIEFSCOPE_PYTHON").unwrap_or_else(|_| "python3".into());
    let has_numpy = Command::new(&python)
        .args(["-c", "import numpy, scipy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_numpy {
        skip_or_fail(&format!(
            "{python} has no numpy and scipy for recompute_metrics.py"
        ));
        return None;
    }
    let out = Command::new(&python)
        .arg(&tool)
        .arg(metrics)
        .arg(scene)
        .arg(object)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("the tool prints JSON"))
}

/// The bounds of the pixels labelled `label`, computed from the label image: the first
/// and last column and row holding one, as the box `[x0 − ½, x1 + ½] × [y0 − ½, y1 + ½]` of
/// their pixel squares (pixel centres at integers); `None` when no pixel has the label.
pub fn tight_box(
    labels: &beliefscope::dataset::LabelImage,
    label: u16,
) -> Option<beliefscope::geometry::BoxPx> {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for y in 0..labels.height {
        for x in 0..labels.width {
            if labels.at(x, y) == Some(label) {
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            }
        }
    }
    (x0 <= x1).then(|| {
        beliefscope::geometry::BoxPx::new(
            x0 as f32 - 0.5,
            y0 as f32 - 0.5,
            x1 as f32 + 0.5,
            y1 as f32 + 0.5,
        )
    })
}

/// How far each edge of `b` lies outside `tight` widened by `margin_px` (left, top, right,
/// bottom; negative: inside).
pub fn edge_offsets(
    b: &beliefscope::geometry::BoxPx,
    tight: &beliefscope::geometry::BoxPx,
    margin_px: f32,
) -> [f32; 4] {
    [
        (tight.x1 - margin_px) - b.x1,
        (tight.y1 - margin_px) - b.y1,
        b.x2 - (tight.x2 + margin_px),
        b.y2 - (tight.y2 + margin_px),
    ]
}

/// Runs `f` on a pool of one thread (training is deterministic per thread count).
pub fn one_thread<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
        .install(f)
}

/// AUROC of `scores` for negatives (label 1) in every decile of `likelihood` that holds
/// at least `min_each` of both kinds, with the decile's likelihood range.
pub fn auroc_by_decile(
    likelihood: &[f64],
    scores: &[f64],
    negative: &[bool],
    min_each: usize,
) -> Vec<(f64, f64, f64)> {
    let mut order: Vec<usize> = (0..likelihood.len()).collect();
    order.sort_by(|&a, &b| likelihood[a].total_cmp(&likelihood[b]));
    let mut out = Vec::new();
    for d in 0..10 {
        let part = &order[d * order.len() / 10..(d + 1) * order.len() / 10];
        let neg = part.iter().filter(|&&i| negative[i]).count();
        if neg < min_each || part.len() - neg < min_each {
            continue;
        }
        let s: Vec<f64> = part.iter().map(|&i| scores[i]).collect();
        let n: Vec<bool> = part.iter().map(|&i| negative[i]).collect();
        out.push((
            likelihood[part[0]],
            likelihood[part[part.len() - 1]],
            beliefscope::learn::auroc(&s, &n),
        ));
    }
    out
}
