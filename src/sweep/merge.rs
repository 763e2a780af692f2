//! [`merge`]: a sweep directory's job results into its tables, lists and plots.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::plots::{self, ConditionBars, TrackerSeries};
use super::{JobResult, SweepError, file_error, job_path, read_plan, setup_of};
use crate::run::{BpMetrics, TrackerMetrics, fraction_below, pooled_auc};

/// What [`merge`] found and wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MergeSummary {
    /// Jobs in the plan.
    pub jobs: usize,
    /// Jobs whose results were merged.
    pub merged: usize,
    /// Jobs without a result file.
    pub missing: Vec<usize>,
    /// Jobs that failed, with their errors (left out of the tables).
    pub failed: Vec<(usize, String)>,
    /// The files written.
    pub written: Vec<PathBuf>,
    /// The text of `table.md`.
    pub table: String,
    /// The distinct warnings of the merged jobs' sequences (also in `table.md`).
    pub warnings: Vec<String>,
}

/// Reads the plan and every job result in `dir` and writes, for the 6D trackers,
/// `results.csv` (one row per job), `pooled.csv` (per mode, occlusion group, object,
/// tracker and seed, the AUCs pooled over all that object's frames), `worst.csv` (per
/// tracker the runs with the lowest ADD-S AUC and each one's worst frame), `table.md`
/// and the plots; for the articulated trackers the joint curves (`joint_curve.csv`,
/// `joint_curve_by_setup.csv` and their plots), the curves' spread over seeds
/// (`joint_curve_seeds.csv`), their results and worst runs. Missing and
/// failed jobs are listed (in the summary and `table.md`), not counted.
pub fn merge(dir: &Path) -> Result<MergeSummary, SweepError> {
    let plan = read_plan(dir)?;
    let mut summary = MergeSummary {
        jobs: plan.jobs.len(),
        ..MergeSummary::default()
    };
    let mut object: Vec<(usize, Option<bool>, TrackerMetrics)> = Vec::new();
    let mut robot: Vec<(usize, BpMetrics)> = Vec::new();
    for job in &plan.jobs {
        let path = job_path(dir, job.id);
        if !path.exists() {
            summary.missing.push(job.id);
            continue;
        }
        let result = match JobResult::load(&path) {
            Ok(r) => r,
            Err(e) => {
                summary.failed.push((job.id, e.to_string()));
                continue;
            }
        };
        if let Some(e) = result.error {
            summary.failed.push((job.id, e));
            continue;
        }
        summary.merged += 1;
        for w in result.warnings {
            if !summary.warnings.contains(&w) {
                summary.warnings.push(w);
            }
        }
        if let Some(m) = result.object {
            object.push((job.id, result.occluded, m));
        }
        if let Some(m) = result.robot {
            robot.push((job.id, m));
        }
    }
    let mut table = String::from("# beliefscope eval\n");
    if !object.is_empty() {
        table.push_str(&object_outputs(dir, &object, &mut summary.written)?);
    }
    if !robot.is_empty() {
        let csv_name = if object.is_empty() {
            "results.csv"
        } else {
            "results_articulated.csv"
        };
        table.push_str(&robot_outputs(dir, &robot, csv_name, &mut summary.written)?);
    }
    if !summary.warnings.is_empty() {
        table.push_str("\n## Warnings\n\n");
        for w in &summary.warnings {
            table.push_str(&format!("- {w}\n"));
        }
    }
    if !summary.missing.is_empty() || !summary.failed.is_empty() {
        table.push_str(&format!(
            "\n## Jobs not merged\n\n{} of {} jobs are missing (no result yet): {}\n\n",
            summary.missing.len(),
            summary.jobs,
            if summary.missing.is_empty() {
                "none".to_string()
            } else {
                ranges(&summary.missing)
            }
        ));
        for (id, e) in &summary.failed {
            table.push_str(&format!("- job {id} failed: {e}\n"));
        }
    }
    let path = dir.join("table.md");
    std::fs::write(&path, &table).map_err(|e| file_error(&path, e))?;
    summary.written.insert(0, path);
    summary.table = table;
    Ok(summary)
}

/// `0-3, 7, 9-10` for a sorted list of ids.
fn ranges(ids: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut k = 0;
    while k < ids.len() {
        let mut j = k;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        parts.push(if j > k {
            format!("{}-{}", ids[k], ids[j])
        } else {
            ids[k].to_string()
        });
        k = j + 1;
    }
    parts.join(", ")
}

/// Mean and sample standard deviation.
pub(crate) fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n.max(1.0);
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

fn group_name(occluded: Option<bool>) -> &'static str {
    match occluded {
        Some(true) => "occluded",
        Some(false) => "unoccluded",
        None => "recorded",
    }
}

fn mode_title(mode: &str) -> &'static str {
    if mode == "rgb" { "RGB" } else { "RGB-D" }
}

fn csv_writer(path: &Path) -> Result<csv::Writer<std::fs::File>, SweepError> {
    csv::Writer::from_path(path).map_err(|e| file_error(path, e))
}

fn write_rows(path: &Path, header: &[&str], rows: &[Vec<String>]) -> Result<(), SweepError> {
    let mut w = csv_writer(path)?;
    w.write_record(header).map_err(|e| file_error(path, e))?;
    for r in rows {
        w.write_record(r).map_err(|e| file_error(path, e))?;
    }
    w.flush().map_err(|e| file_error(path, e))
}

/// A tracker's figures in one (mode, group): mean ± std over seeds.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Cell {
    /// Per-sequence AUC of ADD: each seed's mean over the sequences.
    pub(crate) add: (f64, f64),
    /// The same of ADD-S.
    pub(crate) add_s: (f64, f64),
    /// Pooled AUC of ADD: each seed's mean over the objects of the AUC over all their
    /// frames.
    pub(crate) pooled_add: (f64, f64),
    /// The same of ADD-S.
    pub(crate) pooled_add_s: (f64, f64),
}

type Rows<'a> = [(usize, Option<bool>, TrackerMetrics)];

fn first_seen<'a>(names: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut order: Vec<String> = Vec::new();
    for n in names {
        if !order.iter().any(|o| o == n) {
            order.push(n.to_string());
        }
    }
    order
}

/// The cell of `tracker` over `rows` (already one mode and group).
fn cell(rows: &[&(usize, Option<bool>, TrackerMetrics)], tracker: &str) -> Option<Cell> {
    let mine: Vec<&TrackerMetrics> = rows
        .iter()
        .map(|(_, _, m)| m)
        .filter(|m| m.tracker == tracker)
        .collect();
    if mine.is_empty() {
        return None;
    }
    let seeds: BTreeSet<u64> = mine.iter().map(|m| m.seed).collect();
    let mut per_seed = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for seed in seeds {
        let runs: Vec<&&TrackerMetrics> = mine.iter().filter(|m| m.seed == seed).collect();
        per_seed[0].push(mean_std(&runs.iter().map(|m| m.auc_add).collect::<Vec<_>>()).0);
        per_seed[1].push(mean_std(&runs.iter().map(|m| m.auc_add_s).collect::<Vec<_>>()).0);
        let objects: BTreeSet<&str> = runs.iter().map(|m| m.object.as_str()).collect();
        let pooled = |pick: fn(&crate::run::FrameMetrics) -> Option<f64>| -> f64 {
            let per_object: Vec<f64> = objects
                .iter()
                .map(|o| {
                    let d: Vec<Option<f64>> = runs
                        .iter()
                        .filter(|m| m.object == *o)
                        .flat_map(|m| m.frames.iter().map(pick))
                        .collect();
                    pooled_auc(&d)
                })
                .collect();
            mean_std(&per_object).0
        };
        per_seed[2].push(pooled(|f| f.add));
        per_seed[3].push(pooled(|f| f.add_s));
    }
    Some(Cell {
        add: mean_std(&per_seed[0]),
        add_s: mean_std(&per_seed[1]),
        pooled_add: mean_std(&per_seed[2]),
        pooled_add_s: mean_std(&per_seed[3]),
    })
}

fn object_outputs(
    dir: &Path,
    rows: &Rows<'_>,
    written: &mut Vec<PathBuf>,
) -> Result<String, SweepError> {
    let trackers = first_seen(rows.iter().map(|(_, _, m)| m.tracker.as_str()));
    // results.csv: one row per job, in job order.
    let path = dir.join("results.csv");
    let csv_rows: Vec<Vec<String>> = rows
        .iter()
        .map(|(id, occluded, m)| {
            vec![
                m.sequence.clone(),
                m.object.clone(),
                m.tracker.clone(),
                m.mode.clone(),
                m.seed.to_string(),
                occluded.map_or(String::new(), |o| o.to_string()),
                format!("{:.6}", m.auc_add),
                format!("{:.6}", m.auc_add_s),
                format!("{:.6}", m.mean_rate()),
                m.frames.len().to_string(),
                id.to_string(),
            ]
        })
        .collect();
    write_rows(
        &path,
        &[
            "sequence",
            "object",
            "tracker",
            "mode",
            "seed",
            "occluded",
            "auc_add",
            "auc_add_s",
            "mean_rate",
            "frames",
            "job",
        ],
        &csv_rows,
    )?;
    written.push(path);

    // Groups: (mode, group) with "all" per mode.
    let modes: BTreeSet<&str> = rows.iter().map(|(_, _, m)| m.mode.as_str()).collect();
    let mut groups: Vec<(String, &'static str)> = Vec::new();
    for mode in &modes {
        for g in ["occluded", "unoccluded", "recorded", "all"] {
            if g == "all"
                || rows
                    .iter()
                    .any(|(_, o, m)| m.mode == *mode && group_name(*o) == g)
            {
                groups.push((mode.to_string(), g));
            }
        }
    }
    let in_group = |mode: &str, g: &str| -> Vec<&(usize, Option<bool>, TrackerMetrics)> {
        rows.iter()
            .filter(|(_, o, m)| m.mode == mode && (g == "all" || group_name(*o) == g))
            .collect()
    };
    let particles: BTreeSet<usize> = rows.iter().map(|(_, _, m)| m.particles).collect();
    let seeds: BTreeSet<u64> = rows.iter().map(|(_, _, m)| m.seed).collect();
    let mut text = format!(
        "\nTrackers {} with N = {} particles, {} seeds. VOCap AUC up to 10 cm (higher is \
         better), mean ± std over seeds. *Per sequence*: each seed's mean over the \
         sequences of each one's AUC. *Pooled*: each seed's mean over the objects of the \
         AUC over all of that object's frames in the group, as the YCB-Video toolbox \
         computes an object's AUC. Frames without ground truth are left out.\n",
        trackers.join(", "),
        particles
            .iter()
            .map(|p| p.to_string())
            .collect::<Vec<_>>()
            .join("/"),
        seeds.len()
    );
    let mut bars: Vec<ConditionBars> = Vec::new();
    for (mode, g) in &groups {
        let members = in_group(mode, g);
        let sequences: BTreeSet<&str> = members
            .iter()
            .map(|(_, _, m)| m.sequence.as_str())
            .collect();
        text.push_str(&format!(
            "\n## {}, {g} ({} sequences)\n\n| tracker | AUC ADD | AUC ADD-S | pooled ADD | pooled ADD-S |\n|---|---|---|---|---|\n",
            mode_title(mode),
            sequences.len()
        ));
        let mut condition = ConditionBars {
            label: format!("{}\n{g}", mode_title(mode)),
            cells: Vec::new(),
        };
        for t in &trackers {
            let Some(c) = cell(&members, t) else {
                continue;
            };
            text.push_str(&format!(
                "| {t} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.3} ± {:.3} |\n",
                c.add.0,
                c.add.1,
                c.add_s.0,
                c.add_s.1,
                c.pooled_add.0,
                c.pooled_add.1,
                c.pooled_add_s.0,
                c.pooled_add_s.1
            ));
            condition.cells.push((t.clone(), c));
        }
        if *g != "all" {
            bars.push(condition);
        }
    }

    // pooled.csv: the pooled AUCs themselves, per mode, group, object, tracker and seed.
    let path = dir.join("pooled.csv");
    let mut pooled_rows = Vec::new();
    for (mode, g) in &groups {
        let members = in_group(mode, g);
        let objects: BTreeSet<&str> = members.iter().map(|(_, _, m)| m.object.as_str()).collect();
        for o in &objects {
            for t in &trackers {
                for seed in &seeds {
                    let runs: Vec<&TrackerMetrics> = members
                        .iter()
                        .map(|(_, _, m)| m)
                        .filter(|m| m.object == *o && m.tracker == *t && m.seed == *seed)
                        .collect();
                    if runs.is_empty() {
                        continue;
                    }
                    let frames = |pick: fn(&crate::run::FrameMetrics) -> Option<f64>| {
                        runs.iter()
                            .flat_map(|m| m.frames.iter().map(pick))
                            .collect::<Vec<_>>()
                    };
                    let add = frames(|f| f.add);
                    let add_s = frames(|f| f.add_s);
                    pooled_rows.push(vec![
                        mode.clone(),
                        g.to_string(),
                        o.to_string(),
                        t.clone(),
                        seed.to_string(),
                        add.iter().flatten().count().to_string(),
                        format!("{:.6}", pooled_auc(&add)),
                        format!("{:.6}", pooled_auc(&add_s)),
                    ]);
                }
            }
        }
    }
    write_rows(
        &path,
        &[
            "mode",
            "group",
            "object",
            "tracker",
            "seed",
            "frames",
            "auc_add",
            "auc_add_s",
        ],
        &pooled_rows,
    )?;
    written.push(path);

    // worst.csv: per tracker, the five runs with the lowest ADD-S AUC, each with the frame
    // of its largest ADD-S.
    let path = dir.join("worst.csv");
    let mut worst_rows = Vec::new();
    text.push_str(
        "\n## Worst runs\n\nPer tracker, the runs with the lowest ADD-S AUC and the frame of \
         each one's largest ADD-S (`worst.csv`); `beliefscope view --job DIR/jobs/NNNNNN.json` \
         opens one in the debugger at that frame.\n\n| tracker | job | sequence | object | mode | seed | AUC ADD-S | worst frame | ADD-S (cm) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for t in &trackers {
        let mut mine: Vec<&(usize, Option<bool>, TrackerMetrics)> =
            rows.iter().filter(|(_, _, m)| m.tracker == *t).collect();
        mine.sort_by(|a, b| a.2.auc_add_s.total_cmp(&b.2.auc_add_s).then(a.0.cmp(&b.0)));
        for (id, _, m) in mine.into_iter().take(5) {
            let worst = m.worst_frame();
            let (frame, add_s) = worst.map_or((String::new(), String::new()), |(f, d)| {
                (f.to_string(), format!("{d:.6}"))
            });
            text.push_str(&format!(
                "| {t} | {id} | {} | {} | {} | {} | {:.3} | {frame} | {} |\n",
                m.sequence,
                m.object,
                m.mode,
                m.seed,
                m.auc_add_s,
                worst.map_or("–".to_string(), |(_, d)| format!("{:.1}", d * 100.0))
            ));
            worst_rows.push(vec![
                t.clone(),
                id.to_string(),
                m.sequence.clone(),
                m.object.clone(),
                m.mode.clone(),
                m.seed.to_string(),
                format!("{:.6}", m.auc_add_s),
                frame,
                add_s,
            ]);
        }
    }
    write_rows(
        &path,
        &[
            "tracker",
            "job",
            "sequence",
            "object",
            "mode",
            "seed",
            "auc_add_s",
            "frame",
            "add_s_m",
        ],
        &worst_rows,
    )?;
    written.push(path);

    // The plots.
    let series: Vec<TrackerSeries> = trackers
        .iter()
        .map(|t| {
            let mine: Vec<&TrackerMetrics> = rows
                .iter()
                .map(|(_, _, m)| m)
                .filter(|m| m.tracker == *t)
                .collect();
            let group_auc = |o: bool| {
                let v: Vec<f64> = rows
                    .iter()
                    .filter(|(_, occ, m)| m.tracker == *t && *occ == Some(o))
                    .map(|(_, _, m)| m.auc_add_s)
                    .collect();
                (!v.is_empty()).then(|| mean_std(&v).0)
            };
            let longest = mine.iter().map(|m| m.frames.len()).max().unwrap_or(0);
            TrackerSeries {
                tracker: t.clone(),
                auc_add_s_occluded: group_auc(true),
                auc_add_s_unoccluded: group_auc(false),
                add_s_m: mine
                    .iter()
                    .flat_map(|m| m.frames.iter().filter_map(|f| f.add_s))
                    .collect(),
                mean_rate: (0..longest)
                    .map(|k| {
                        let v: Vec<f64> = mine
                            .iter()
                            .filter_map(|m| m.frames.get(k).map(|f| f.rate))
                            .collect();
                        mean_std(&v).0
                    })
                    .collect(),
            }
        })
        .collect();
    written.extend(plots::write_object_plots(dir, &series, &bars)?);
    text.push_str(
        "\n## Plots\n\n- `auc_add_s.png`: AUC of ADD-S per tracker, unoccluded and occluded \
         sequences;\n- `auc_by_condition.png`: AUC of ADD and of ADD-S per tracker in each \
         mode and occlusion group, the bars' whiskers ± one standard deviation over seeds \
         (the form of the dissertation's fig. 3.3);\n- `accuracy_add_s.png`: the share of \
         frames with ADD-S below a threshold, 0 to 10 cm;\n- `rate.png`: the mean \
         reinvigoration rate at each frame.\n",
    );
    Ok(text)
}

/// The thresholds of the joint curves: 0 to 0.90 m in steps of 5 cm (fig. 5.4).
pub(crate) fn curve_thresholds_m() -> Vec<f64> {
    (0..=18).map(|k| 0.05 * k as f64).collect()
}

/// The points of the curve the table shows: 10, 20, 30, 50 and 90 cm.
const TABLE_POINTS: [usize; 5] = [2, 4, 6, 10, 18];

/// The name of the row over all setups in the articulated tables.
const ALL_SETUPS: &str = "all";

/// The spread of the joint curve over seeds: for each setup (then all of them) and
/// tracker, the curve of each seed's link estimates alone, and over the seeds its mean,
/// sample standard deviation, minimum and maximum at each threshold. Writes
/// `joint_curve_seeds.csv` and returns `table.md`'s section (mean ± standard deviation at
/// the table's points).
fn seed_spread(
    dir: &Path,
    names: &[String],
    thresholds: &[f64],
    mut setups: Vec<String>,
    by_seed: &BTreeMap<(String, usize, u64), Vec<f64>>,
    written: &mut Vec<PathBuf>,
) -> Result<String, SweepError> {
    let mut csv_rows = Vec::new();
    let mut md = String::from(
        "\n## Articulated tracking: spread over seeds\n\nEach seed's share of link estimates below a threshold (pooled over the sequences), then over the seeds their mean ± sample standard deviation.\n\n| setup | tracker | seeds |",
    );
    for k in TABLE_POINTS {
        md.push_str(&format!(" < {:.0} cm |", thresholds[k] * 100.0));
    }
    md.push_str("\n|---|---|---|");
    md.push_str(&"---|".repeat(TABLE_POINTS.len()));
    md.push('\n');
    setups.push(ALL_SETUPS.to_string());
    for setup in &setups {
        for (k, name) in names.iter().enumerate() {
            let curves: Vec<Vec<f64>> = by_seed
                .range((setup.clone(), k, 0)..=(setup.clone(), k, u64::MAX))
                .map(|(_, e)| fraction_below(e, thresholds))
                .collect();
            if curves.is_empty() {
                continue;
            }
            let at = |i: usize| -> Vec<f64> { curves.iter().map(|c| c[i]).collect() };
            for (i, t) in thresholds.iter().enumerate() {
                let values = at(i);
                let (mean, std) = mean_std(&values);
                let min = values.iter().copied().fold(f64::INFINITY, f64::min);
                let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                csv_rows.push(vec![
                    setup.clone(),
                    name.clone(),
                    curves.len().to_string(),
                    format!("{t:.2}"),
                    format!("{mean:.6}"),
                    format!("{std:.6}"),
                    format!("{min:.6}"),
                    format!("{max:.6}"),
                ]);
            }
            md.push_str(&format!("| {setup} | {name} | {} |", curves.len()));
            for i in TABLE_POINTS {
                let (mean, std) = mean_std(&at(i));
                md.push_str(&format!(" {mean:.3} ± {std:.3} |"));
            }
            md.push('\n');
        }
    }
    let path = dir.join("joint_curve_seeds.csv");
    write_rows(
        &path,
        &[
            "setup",
            "tracker",
            "seeds",
            "threshold_m",
            "mean",
            "std",
            "min",
            "max",
        ],
        &csv_rows,
    )?;
    written.push(path);
    Ok(md)
}

fn robot_outputs(
    dir: &Path,
    rows: &[(usize, BpMetrics)],
    csv_name: &str,
    written: &mut Vec<PathBuf>,
) -> Result<String, SweepError> {
    let names = first_seen(rows.iter().map(|(_, m)| m.tracker.as_str()));
    let thresholds = curve_thresholds_m();
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut by_setup: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
    // The same errors split by seed, for the spread over seeds: (setup, tracker, seed).
    let mut by_seed: BTreeMap<(String, usize, u64), Vec<f64>> = BTreeMap::new();
    for (_, m) in rows {
        if let Some(k) = names.iter().position(|n| *n == m.tracker) {
            let e = m.errors_m();
            let setup = setup_of(&m.sequence);
            for key in [setup.clone(), ALL_SETUPS.to_string()] {
                by_seed
                    .entry((key, k, m.seed))
                    .or_default()
                    .extend_from_slice(&e);
            }
            by_setup
                .entry(setup)
                .or_insert_with(|| vec![Vec::new(); names.len()])[k]
                .extend_from_slice(&e);
            errors[k].extend(e);
        }
    }
    // The point each tracker's errors are measured at (`centre+joint` if its jobs mix).
    let points: Vec<String> = names
        .iter()
        .map(|n| {
            let of = rows
                .iter()
                .filter(|(_, m)| m.tracker == *n)
                .map(|(_, m)| m.point.name());
            first_seen(of).join("+")
        })
        .collect();
    // The same in words, for the table's heading and the plots' axes.
    let point = first_seen(rows.iter().map(|(_, m)| m.point.noun())).join(" and ");
    let curve_rows = |prefix: Option<&str>, per_tracker: &[Vec<f64>]| -> Vec<Vec<String>> {
        let mut out = Vec::new();
        for ((name, point), e) in names.iter().zip(&points).zip(per_tracker) {
            for (t, f) in thresholds.iter().zip(fraction_below(e, &thresholds)) {
                let mut row: Vec<String> = prefix.iter().map(|p| p.to_string()).collect();
                row.extend([
                    name.clone(),
                    point.clone(),
                    format!("{t:.2}"),
                    format!("{f:.6}"),
                ]);
                out.push(row);
            }
        }
        out
    };
    let mut by_setup_rows = Vec::new();
    for (setup, per_tracker) in &by_setup {
        by_setup_rows.extend(curve_rows(Some(setup), per_tracker));
        let png = dir.join(format!("joint_curve_{setup}.png"));
        plots::write_joint_curve(
            &png,
            &format!("Link estimates below a threshold, setup {setup}"),
            &point,
            &names,
            &thresholds,
            per_tracker,
        )?;
        written.push(png);
    }
    let path = dir.join("joint_curve_by_setup.csv");
    write_rows(
        &path,
        &["setup", "tracker", "point", "threshold_m", "fraction_below"],
        &by_setup_rows,
    )?;
    written.push(path);
    let path = dir.join("joint_curve.csv");
    write_rows(
        &path,
        &["tracker", "point", "threshold_m", "fraction_below"],
        &curve_rows(None, &errors),
    )?;
    written.push(path);
    let png = dir.join("joint_curve.png");
    plots::write_joint_curve(
        &png,
        "Link estimates below a threshold, all sequences",
        &point,
        &names,
        &thresholds,
        &errors,
    )?;
    written.push(png);

    // One row per job.
    let path = dir.join(csv_name);
    let job_rows: Vec<Vec<String>> = rows
        .iter()
        .map(|(id, m)| {
            let e = m.errors_m();
            let below = fraction_below(&e, &[0.1, 0.2, 0.5]);
            vec![
                m.sequence.clone(),
                setup_of(&m.sequence),
                m.tracker.clone(),
                m.point.name().to_string(),
                m.seed.to_string(),
                e.len().to_string(),
                format!("{:.6}", m.mean_error_m),
                format!("{:.6}", below[0]),
                format!("{:.6}", below[1]),
                format!("{:.6}", below[2]),
                id.to_string(),
            ]
        })
        .collect();
    write_rows(
        &path,
        &[
            "sequence",
            "setup",
            "tracker",
            "point",
            "seed",
            "link_estimates",
            "mean_error_m",
            "below_10cm",
            "below_20cm",
            "below_50cm",
            "job",
        ],
        &job_rows,
    )?;
    written.push(path);

    let mut md = format!(
        "\n## Articulated tracking: share of link estimates below a threshold (the error at each link's {})\n\n| setup | tracker | link estimates |",
        point
    );
    for k in TABLE_POINTS {
        md.push_str(&format!(" < {:.0} cm |", thresholds[k] * 100.0));
    }
    md.push_str("\n|---|---|---|");
    md.push_str(&"---|".repeat(TABLE_POINTS.len()));
    md.push('\n');
    let all = (ALL_SETUPS.to_string(), errors.clone());
    for (setup, per_tracker) in by_setup.iter().chain(std::iter::once((&all.0, &all.1))) {
        for (name, e) in names.iter().zip(per_tracker) {
            md.push_str(&format!("| {setup} | {name} | {} |", e.len()));
            let c = fraction_below(e, &thresholds);
            for k in TABLE_POINTS {
                md.push_str(&format!(" {:.3} |", c[k]));
            }
            md.push('\n');
        }
    }

    md.push_str(&seed_spread(
        dir,
        &names,
        &thresholds,
        by_setup.keys().cloned().collect(),
        &by_seed,
        written,
    )?);

    // worst.csv: per tracker the five runs with the largest mean link error.
    let path = dir.join(if csv_name == "results.csv" {
        "worst.csv"
    } else {
        "worst_articulated.csv"
    });
    let mut worst_rows = Vec::new();
    md.push_str(
        "\n## Worst articulated runs\n\n| tracker | job | sequence | seed | mean error (m) | worst frame | its mean error (m) |\n|---|---|---|---|---|---|---|\n",
    );
    for t in &names {
        let mut mine: Vec<&(usize, BpMetrics)> =
            rows.iter().filter(|(_, m)| m.tracker == *t).collect();
        mine.sort_by(|a, b| {
            b.1.mean_error_m
                .total_cmp(&a.1.mean_error_m)
                .then(a.0.cmp(&b.0))
        });
        for (id, m) in mine.into_iter().take(5) {
            let worst = m.worst_frame();
            let (frame, error) = worst.map_or((String::new(), String::new()), |(f, e)| {
                (f.to_string(), format!("{e:.6}"))
            });
            md.push_str(&format!(
                "| {t} | {id} | {} | {} | {:.3} | {frame} | {} |\n",
                m.sequence,
                m.seed,
                m.mean_error_m,
                worst.map_or("–".to_string(), |(_, e)| format!("{e:.3}"))
            ));
            worst_rows.push(vec![
                t.clone(),
                id.to_string(),
                m.sequence.clone(),
                m.seed.to_string(),
                format!("{:.6}", m.mean_error_m),
                frame,
                error,
            ]);
        }
    }
    write_rows(
        &path,
        &[
            "tracker",
            "job",
            "sequence",
            "seed",
            "mean_error_m",
            "frame",
            "frame_mean_error_m",
        ],
        &worst_rows,
    )?;
    written.push(path);
    Ok(md)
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
    fn id_lists_read_as_ranges() {
        assert_eq!(ranges(&[0, 1, 2, 3, 7, 9, 10]), "0-3, 7, 9-10");
    }
}
