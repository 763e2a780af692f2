//! `beliefscope eval`: every (sequence, mode, seed) run with every tracker, in parallel,
//! summarised as `results.csv` (one row per sequence × object × tracker × mode × seed)
//! and `table.md` (AUC of ADD and ADD-S per tracker, split by occluded / unoccluded and
//! by mode, mean ± std over seeds).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use beliefscope::dataset::synth::SynthScenario;
use rayon::prelude::*;

use super::RunArgs;
use super::real::{Metrics, run_collect};

/// What `beliefscope eval` was asked for.
#[derive(Debug, clap::Args)]
pub(crate) struct EvalArgs {
    /// Sequence specs (as for `run`), several allowed; `builtin:bench-occlusion` is the
    /// 20-sequence synthetic benchmark (`builtin:bench-00` … `bench-19`).
    #[arg(long, num_args = 1.., required = true)]
    sequences: Vec<String>,
    /// Comma-separated trackers.
    #[arg(
        long,
        default_value = "chpf,none,fixed,srl,augmcl,anneal,e2e,rbpf,rbpf++"
    )]
    trackers: String,
    /// Number of seeds (0, 1, …, K − 1).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Comma-separated modes: `rgbd`, `rgb`.
    #[arg(long, default_value = "rgbd")]
    mode: String,
    /// Particles per tracker (the thesis's comparison uses 50).
    #[arg(long, default_value_t = 50)]
    particles: usize,
    /// Only the first N frames of each sequence.
    #[arg(long)]
    frames: Option<usize>,
    /// The object to track (default: each sequence's first).
    #[arg(long)]
    object: Option<String>,
    /// Tracker config file (TOML), as for `run`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `dataset` or `sim` (see `run --detector`).
    #[arg(long, default_value = "dataset")]
    detector: String,
    /// Where `results.csv` and `table.md` go (`joint_curve.csv` and `.png` for the
    /// articulated sequences, `builtin:lumber-test` or `builtin:lumber/<setup>/<motion>`).
    #[arg(long)]
    out: PathBuf,
    /// The articulated trackers' pairwise potentials (as for `run --potentials`).
    #[arg(long)]
    potentials: Option<PathBuf>,
}

/// One row of `results.csv`.
#[derive(Debug, Clone)]
struct Row {
    sequence: String,
    object: String,
    tracker: String,
    mode: String,
    seed: u64,
    occluded: Option<bool>,
    auc_add: f64,
    auc_add_s: f64,
    /// Per frame: ADD-S in metres (`∞` without ground truth) and the rate.
    add_s_m: Vec<f64>,
    rates: Vec<f64>,
}

/// Expands benchmark names into their sequences.
fn expand(specs: &[String]) -> Vec<String> {
    specs
        .iter()
        .flat_map(|s| {
            if s == "builtin:bench-occlusion" {
                (0..20).map(|i| format!("builtin:bench-{i:02}")).collect()
            } else if let Some(split) = s
                .strip_prefix("builtin:")
                .and_then(beliefscope::dataset::lumber::LumberScenario::split)
            {
                split.into_iter().map(|n| format!("builtin:{n}")).collect()
            } else {
                vec![s.clone()]
            }
        })
        .collect()
}

/// Whether a sequence has occluders: known for the built-in ones, not for recorded ones.
fn occluded(spec: &str) -> Option<bool> {
    let name = spec.strip_prefix("builtin:")?;
    SynthScenario::named(name).map(|s| !s.occluders.is_empty())
}

fn run_args(eval: &EvalArgs, sequence: &str, mode: &str, seed: u64) -> RunArgs {
    RunArgs {
        sequence: sequence.to_string(),
        object: eval.object.clone(),
        models: None,
        mode: mode.to_string(),
        detector: eval.detector.clone(),
        metrics: None,
        tracker: eval.trackers.clone(),
        config: eval.config.clone(),
        particles: Some(eval.particles),
        resampling: None,
        seed,
        frames: eval.frames,
        reports: None,
        save: None,
        spawn: false,
        connect: None,
        serve: false,
        record_images: false,
        quiet: true,
        explain: false,
        potentials: eval.potentials.clone(),
    }
}

/// Runs the evaluation and writes its files.
pub(crate) fn eval(args: &EvalArgs, out: &mut impl Write) -> Result<()> {
    let sequences = expand(&args.sequences);
    if sequences.iter().any(|s| s.starts_with("builtin:lumber")) {
        return super::articulated::eval(
            &sequences,
            &args.trackers,
            args.seeds,
            args.particles,
            args.frames,
            args.potentials.as_deref(),
            &args.out,
            out,
        );
    }
    let modes: Vec<&str> = args.mode.split(',').map(str::trim).collect();
    if let Some(m) = modes.iter().find(|m| !matches!(**m, "rgbd" | "rgb")) {
        bail!("--mode `{m}`: expected rgbd, rgb or both (rgbd,rgb)");
    }
    if let Some(s) = sequences.iter().find(|s| s.starts_with("analytic:")) {
        bail!(
            "eval runs image sequences (builtin:NAME, YCB-Video or BOP folders); `{s}` is analytic: use `beliefscope run --sequence {s}`"
        );
    }
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    // Fail early on a bad tracker list or config, before any job starts.
    super::tracker_configs(&run_args(args, &sequences[0], modes[0], 0))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let jobs: Vec<(String, String, u64)> = sequences
        .iter()
        .flat_map(|s| {
            modes.iter().flat_map(move |m| {
                (0..args.seeds).map(move |seed| (s.clone(), m.to_string(), seed))
            })
        })
        .collect();
    writeln!(
        out,
        "eval: {} sequences × {} modes × {} seeds = {} runs of trackers {} (N = {})",
        sequences.len(),
        modes.len(),
        args.seeds,
        jobs.len(),
        args.trackers,
        args.particles
    )?;
    let done = AtomicUsize::new(0);
    let total = jobs.len();
    let errors = Mutex::new(Vec::new());
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let results: Vec<Vec<Row>> = jobs
        .par_iter()
        .map(|(sequence, mode, seed)| {
            let run = run_args(args, sequence, mode, *seed);
            let rows = match run_collect(&run, &mut std::io::sink()) {
                Ok(metrics) => rows(&metrics, occluded(sequence)),
                Err(e) => {
                    errors
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push(format!("{sequence} {mode} seed {seed}: {e:#}"));
                    Vec::new()
                }
            };
            let k = done.fetch_add(1, Ordering::SeqCst) + 1;
            if show {
                eprint!(
                    "\r[{}{}] run {k}/{total} ",
                    "#".repeat(k * 30 / total),
                    " ".repeat(30 - k * 30 / total)
                );
            }
            rows
        })
        .collect();
    if show {
        eprintln!();
    }
    let rows: Vec<Row> = results.into_iter().flatten().collect();
    let csv = args.out.join("results.csv");
    write_csv(&csv, &rows)?;
    let table = args.out.join("table.md");
    let series = plot_data(&rows);
    let mut text = table_md(&rows, args);
    text.push_str(&super::plots::legend(
        &series.iter().map(|s| s.tracker.clone()).collect::<Vec<_>>(),
    ));
    std::fs::write(&table, &text).with_context(|| format!("writing {}", table.display()))?;
    write!(out, "{text}")?;
    writeln!(out, "wrote {} and {}", csv.display(), table.display())?;
    for written in super::plots::write_plots(&args.out, &series)? {
        writeln!(out, "wrote {}", written.display())?;
    }
    let errors = errors
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if !errors.is_empty() {
        bail!(
            "{} of {total} runs failed (the others are written):\n{}",
            errors.len(),
            errors.join("\n")
        );
    }
    Ok(())
}

fn rows(metrics: &[Metrics], occluded: Option<bool>) -> Vec<Row> {
    metrics
        .iter()
        .map(|m| Row {
            sequence: m.sequence.clone(),
            object: m.object.clone(),
            tracker: m.tracker.clone(),
            mode: m.mode.clone(),
            seed: m.seed,
            occluded,
            auc_add: m.auc_add,
            auc_add_s: m.auc_add_s,
            add_s_m: m
                .frames
                .iter()
                .map(|f| f.add_s.unwrap_or(f64::INFINITY))
                .collect(),
            rates: m.frames.iter().map(|f| f.rate).collect(),
        })
        .collect()
}

/// Per tracker (in first-seen order), pooled over sequences, seeds and modes: the AUCs
/// by occlusion group, every frame's ADD-S, and the mean rate at each frame index.
fn plot_data(rows: &[Row]) -> Vec<super::plots::TrackerSeries> {
    let mut order: Vec<String> = Vec::new();
    for r in rows {
        if !order.contains(&r.tracker) {
            order.push(r.tracker.clone());
        }
    }
    order
        .into_iter()
        .map(|t| {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.tracker == t).collect();
            let auc = |o: Option<bool>| {
                let v: Vec<f64> = mine
                    .iter()
                    .filter(|r| r.occluded == o)
                    .map(|r| r.auc_add_s)
                    .collect();
                (!v.is_empty()).then(|| mean_std(&v).0)
            };
            let longest = mine.iter().map(|r| r.rates.len()).max().unwrap_or(0);
            let mean_rate = (0..longest)
                .map(|k| {
                    let v: Vec<f64> = mine
                        .iter()
                        .filter_map(|r| r.rates.get(k).copied())
                        .collect();
                    mean_std(&v).0
                })
                .collect();
            super::plots::TrackerSeries {
                tracker: t,
                auc_add_s_occluded: auc(Some(true)),
                auc_add_s_unoccluded: auc(Some(false)),
                add_s_m: mine
                    .iter()
                    .flat_map(|r| r.add_s_m.iter().copied())
                    .collect(),
                mean_rate,
            }
        })
        .collect()
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    let mut text = String::from(
        "sequence,object,tracker,mode,seed,occluded,auc_add,auc_add_s,mean_rate,frames\n",
    );
    let quote = |s: &str| {
        if s.contains([',', '"']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    for r in rows {
        text.push_str(&format!(
            "{},{},{},{},{},{},{:.6},{:.6},{:.6},{}\n",
            quote(&r.sequence),
            quote(&r.object),
            r.tracker,
            r.mode,
            r.seed,
            r.occluded.map_or("", |o| if o { "true" } else { "false" }),
            r.auc_add,
            r.auc_add_s,
            mean_std(&r.rates).0,
            r.rates.len()
        ));
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Mean and sample standard deviation.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n.max(1.0);
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// One seed's ADD and ADD-S AUCs over a group's sequences.
type AucLists = (Vec<f64>, Vec<f64>);

/// The table: per mode and occlusion group, each tracker's AUCs as mean ± std over seeds
/// (each seed's value being the mean over the group's sequences).
fn table_md(rows: &[Row], args: &EvalArgs) -> String {
    let group = |o: Option<bool>| match o {
        Some(true) => "occluded",
        Some(false) => "unoccluded",
        None => "recorded (occlusion not known)",
    };
    // (mode, group) → tracker → seed → (ADD AUCs, ADD-S AUCs)
    type Seeds = BTreeMap<u64, AucLists>;
    let mut cells: BTreeMap<(String, &str), BTreeMap<String, Seeds>> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for r in rows {
        if !order.contains(&r.tracker) {
            order.push(r.tracker.clone());
        }
        for g in [group(r.occluded), "all"] {
            let e = cells
                .entry((r.mode.clone(), g))
                .or_default()
                .entry(r.tracker.clone())
                .or_default()
                .entry(r.seed)
                .or_default();
            e.0.push(r.auc_add);
            e.1.push(r.auc_add_s);
        }
    }
    let mut text = format!(
        "# beliefscope eval\n\nTrackers {} with N = {} particles, {} seeds; VOCap AUC up to 10 cm \
         (higher is better), mean ± std over seeds of each seed's mean over the sequences.\n",
        args.trackers, args.particles, args.seeds
    );
    for ((mode, g), trackers) in &cells {
        let sequences = rows
            .iter()
            .filter(|r| &r.mode == mode && (*g == "all" || group(r.occluded) == *g))
            .map(|r| r.sequence.as_str())
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        text.push_str(&format!(
            "\n## {}, {g} ({sequences} sequences)\n\n| tracker | AUC ADD | AUC ADD-S |\n|---|---|---|\n",
            if mode == "rgbd" { "RGB-D" } else { "RGB" }
        ));
        for t in &order {
            let Some(seeds) = trackers.get(t) else {
                continue;
            };
            let per_seed = |pick: fn(&AucLists) -> &Vec<f64>| -> Vec<f64> {
                seeds.values().map(|v| mean_std(pick(v)).0).collect()
            };
            let (add, add_sd) = mean_std(&per_seed(|v| &v.0));
            let (adds, adds_sd) = mean_std(&per_seed(|v| &v.1));
            text.push_str(&format!(
                "| {t} | {add:.3} ± {add_sd:.3} | {adds:.3} ± {adds_sd:.3} |\n"
            ));
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
        assert_eq!(mean_std(&[4.0]), (4.0, 0.0));
    }

    #[test]
    fn the_benchmark_name_expands_to_twenty_sequences() {
        let e = expand(&[
            "builtin:bench-occlusion".into(),
            "builtin:banana-flip".into(),
        ]);
        assert_eq!(e.len(), 21);
        assert_eq!(e[0], "builtin:bench-00");
        assert_eq!(occluded("builtin:bench-00"), Some(false));
        assert_eq!(occluded("builtin:bench-07"), Some(true));
        assert_eq!(occluded("some/folder"), None);
    }
}
