//! The README's command outputs are what this build prints. Every output block there
//! that a command reproduces is marked, on the line before it, with
//! `<!-- readme-test: ARGS [| mask COLUMN,COLUMN] [| part] [| comments] -->`: the test runs
//! `beliefscope ARGS` from the repository root and compares its standard output with the
//! block, token by token, but for the columns named after `mask` (wall-clock times), whose
//! values may differ; with `part`, the block is a run of consecutive lines of the output
//! (a section of a longer table, or an output that starts with a note that depends on a
//! cache); with `comments`, what follows a `#` in the block is an annotation (a TOML
//! comment) and not compared. Runs on `../shared/data` are part of it; where that is absent they are skipped
//! with a message (as the other real-data tests are). The long runs (a whole benchmark
//! sweep) are their own tests, so that they run beside the others. They run in the
//! default build only: these commands print the same without the front ends, and the
//! sweeps are the longest part of the check.
//!
//! A sweep whose `--out` folder names a digest in `tests/readme-sweeps/` (the
//! `results.csv` and `pooled.csv` that the whole sweep wrote) is checked on a sample, as
//! the whole benchmark would take most of CI's time: its tables are recomputed here from
//! the digest, the digest is checked to be of the plan this build makes, and a sample of
//! its jobs, run by this build, must give the digest's rows digit for digit.
//! `BELIEFSCOPE_README_SWEEPS=full` runs such sweeps whole instead and compares the
//! digest with what they write, byte for byte (after a change that moves the figures:
//! run that, copy the two files over, mend the README).
#![cfg(feature = "app")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// A marked block: the arguments, the masked columns, whether it is part of the output,
/// the expected lines, its line.
struct Block {
    args: Vec<String>,
    masked: Vec<String>,
    part: bool,
    expected: Vec<String>,
    line: usize,
}

fn blocks(readme: &str) -> Vec<Block> {
    let lines: Vec<&str> = readme.lines().collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < lines.len() {
        let Some(marker) = lines[k]
            .trim()
            .strip_prefix("<!-- readme-test:")
            .and_then(|m| m.strip_suffix("-->"))
        else {
            k += 1;
            continue;
        };
        let mut fields = marker.split('|').map(str::trim);
        let args = fields.next().unwrap_or("");
        let (mut masked, mut part, mut comments) = (Vec::new(), false, false);
        for f in fields {
            if let Some(m) = f.strip_prefix("mask") {
                masked = m
                    .split(',')
                    .map(|c| c.trim().to_string())
                    .filter(|c| !c.is_empty())
                    .collect();
            } else if f == "part" {
                part = true;
            } else if f == "comments" {
                comments = true;
            } else {
                panic!("README line {}: unknown readme-test option `{f}`", k + 1);
            }
        }
        assert!(
            lines.get(k + 1).is_some_and(|l| l.starts_with("```")),
            "README line {}: a readme-test marker must stand right before a code block",
            k + 1
        );
        let mut expected = Vec::new();
        let mut j = k + 2;
        while j < lines.len() && !lines[j].starts_with("```") {
            let line = match lines[j].split_once('#').filter(|_| comments) {
                Some((code, _)) => code.trim_end(),
                None => lines[j],
            };
            expected.push(line.to_string());
            j += 1;
        }
        out.push(Block {
            args: args.split_whitespace().map(String::from).collect(),
            masked,
            part,
            expected,
            line: k + 1,
        });
        k = j + 1;
    }
    out
}

/// Compares the lines token by token; a header line naming a masked column sets which
/// token positions are masked in the lines after it.
fn same(expected: &[String], actual: &[String], masked: &[String]) -> Result<(), String> {
    if expected.len() != actual.len() {
        return Err(format!(
            "{} lines expected, {} printed",
            expected.len(),
            actual.len()
        ));
    }
    let mut positions: Vec<usize> = Vec::new();
    for (n, (e, a)) in expected.iter().zip(actual).enumerate() {
        let (et, at): (Vec<&str>, Vec<&str>) = (
            e.split_whitespace().collect(),
            a.split_whitespace().collect(),
        );
        if et.iter().any(|t| masked.iter().any(|m| m == t)) {
            positions = et
                .iter()
                .enumerate()
                .filter(|(_, t)| masked.iter().any(|m| m == *t))
                .map(|(i, _)| i)
                .collect();
        }
        let differs = et.len() != at.len()
            || et
                .iter()
                .zip(&at)
                .enumerate()
                .any(|(i, (x, y))| x != y && !positions.contains(&i));
        if differs {
            return Err(format!("line {}:\n  README: {e}\n  prints: {a}", n + 1));
        }
    }
    Ok(())
}

/// `expected` as consecutive lines of `actual` (the first window that matches).
fn part_of(expected: &[String], actual: &[String], masked: &[String]) -> Result<(), String> {
    let first = expected.first().ok_or("an empty block")?;
    let mut closest = None;
    for start in 0..actual.len().saturating_sub(expected.len() - 1) {
        let window = &actual[start..start + expected.len()];
        match same(expected, window, masked) {
            Ok(()) => return Ok(()),
            Err(e) if window[0].split_whitespace().eq(first.split_whitespace()) => {
                closest.get_or_insert(e);
            }
            Err(_) => {}
        }
    }
    Err(closest.unwrap_or_else(|| format!("no line of the output reads `{first}`")))
}

/// Whether a block is one of the long ones, run by its own test.
fn long(b: &Block) -> bool {
    b.args.first().is_some_and(|a| a == "eval")
}

/// Runs every marked block `pick` chooses and checks it.
fn check(pick: impl Fn(&Block) -> bool) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let blocks = blocks(&readme);
    assert!(blocks.len() >= 8, "only {} marked blocks", blocks.len());
    let mut failures = Vec::new();
    for b in blocks.iter().filter(|b| pick(b)) {
        if b.args.iter().any(|a| a.contains("../shared/data"))
            && common::shared_path("data").is_none()
        {
            continue;
        }
        // A sweep with a digest is checked on a sample of its jobs, unless asked whole.
        let sweep = b
            .args
            .iter()
            .position(|a| a == "--out")
            .map(|k| b.args[k + 1].trim_end_matches('/').to_string())
            .filter(|name| root.join(DIGESTS).join(name).is_dir());
        let full = std::env::var(FULL_SWEEPS).is_ok_and(|v| v == "full");
        if let Some(name) = sweep.as_deref().filter(|_| !full) {
            if let Err(e) = sampled_sweep(root, b, name) {
                failures.push(format!(
                    "README line {}: `beliefscope {}` (sampled): {e}",
                    b.line,
                    b.args.join(" ")
                ));
            }
            continue;
        }
        // A sweep writes into a fresh folder, so that no earlier build's jobs are merged.
        let mut args = b.args.clone();
        let mut out_dir = None;
        if let Some(k) = args.iter().position(|a| a == "--out") {
            let dir = common::scratch(&format!("readme-{}", b.line));
            args[k + 1] = dir.to_string_lossy().into_owned();
            out_dir = Some(dir);
        }
        let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
            .args(&args)
            .current_dir(root)
            .output()
            .unwrap();
        let printed: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(String::from)
            .collect();
        if !out.status.success() {
            failures.push(format!(
                "README line {}: `beliefscope {}` failed: {}",
                b.line,
                b.args.join(" "),
                String::from_utf8_lossy(&out.stderr)
            ));
            continue;
        }
        let compared = if b.part {
            part_of(&b.expected, &printed, &b.masked)
        } else {
            same(&b.expected, &printed, &b.masked)
        };
        if let Err(e) = compared {
            failures.push(format!(
                "README line {}: `beliefscope {}` prints otherwise, {e}\n--- it prints:\n{}",
                b.line,
                b.args.join(" "),
                printed.join("\n")
            ));
        }
        // A whole sweep also checks its digest, byte for byte.
        if let (Some(name), Some(dir)) = (&sweep, &out_dir) {
            for file in ["results.csv", "pooled.csv"] {
                let digest = root.join(DIGESTS).join(name).join(file);
                if std::fs::read(dir.join(file)).ok() != std::fs::read(&digest).ok() {
                    failures.push(format!(
                        "README line {}: {} differs from {}; if the change is meant, copy it there",
                        b.line,
                        dir.join(file).display(),
                        digest.display()
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// Where the README's benchmark sweeps keep what the whole sweep wrote: for each sweep
/// (named by its `--out` folder) its `results.csv` (one row per job) and `pooled.csv`
/// (each object's AUC pooled over its frames), from which every number of its tables
/// follows.
const DIGESTS: &str = "tests/readme-sweeps";

/// Set to `full` to run the README's sweeps whole (the tables printed, and the digests
/// compared with what the sweep writes, byte for byte) instead of a sample of their jobs.
const FULL_SWEEPS: &str = "BELIEFSCOPE_README_SWEEPS";

/// A CSV file of the sweeps' (no quoted fields: names and numbers only).
struct Csv {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn read(path: &std::path::Path) -> Result<Csv, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut lines = text
            .lines()
            .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
        let header = lines.next().ok_or(format!("{}: empty", path.display()))?;
        Ok(Csv {
            rows: lines.collect(),
            header,
        })
    }

    fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column `{name}` in {:?}", self.header))
    }

    fn num(&self, row: &[String], name: &str) -> f64 {
        row[self.col(name)].parse().unwrap()
    }
}

/// The group of a `results.csv` row, as `table.md` names it.
fn group_of(occluded: &str) -> &'static str {
    match occluded {
        "true" => "occluded",
        "false" => "unoccluded",
        _ => "recorded",
    }
}

/// Mean and sample standard deviation, as the tables give them.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// Whether `value` is shown as `shown` to three decimals. The digests keep six, so a
/// value within 2·10⁻⁶ of a rounding boundary may be shown either way.
fn shows_as(value: f64, shown: &str) -> bool {
    if format!("{value:.3}") == shown {
        return true;
    }
    let near_boundary = ((value * 1000.0).fract().abs() - 0.5).abs() < 2e-3;
    near_boundary && shown.parse::<f64>().is_ok_and(|s| (s - value).abs() < 6e-4)
}

/// The README block's tables against the numbers recomputed here from the digest: per
/// section (mode, group), per tracker, the mean ± std over seeds of each seed's mean
/// over the sequences (`results.csv`) and of each seed's mean over the objects of the
/// pooled AUC (`pooled.csv`), and the section's count of sequences.
fn tables_follow_from(b: &Block, results: &Csv, pooled: &Csv) -> Result<(), String> {
    const HEADER: &str = "| tracker | AUC ADD | AUC ADD-S | pooled ADD | pooled ADD-S |";
    const RULE: &str = "|---|---|---|---|---|";
    // The trackers in the order `table.md` lists them (first seen in job order); a
    // section has a row for each one with runs in it, in that order.
    let mut order: Vec<&str> = Vec::new();
    for r in &results.rows {
        if !order.contains(&r[results.col("tracker")].as_str()) {
            order.push(&r[results.col("tracker")]);
        }
    }
    let in_section = |mode: &str, group: &str, r: &[String]| {
        r[results.col("mode")] == mode
            && (group == "all" || group_of(&r[results.col("occluded")]) == group)
    };
    let section_trackers = |mode: &str, group: &str| -> Vec<String> {
        order
            .iter()
            .filter(|t| {
                results
                    .rows
                    .iter()
                    .any(|r| in_section(mode, group, r) && r[results.col("tracker")] == **t)
            })
            .map(|t| t.to_string())
            .collect()
    };
    let mut section: Option<(String, String)> = None;
    let mut rows_seen: Vec<String> = Vec::new();
    let finish = |section: &Option<(String, String)>, seen: &[String]| -> Result<(), String> {
        match section {
            Some((mode, group)) if seen != section_trackers(mode, group).as_slice() => {
                Err(format!(
                    "the {mode} {group} section lists {seen:?}, the digest has {:?}",
                    section_trackers(mode, group)
                ))
            }
            _ => Ok(()),
        }
    };
    let mut rows_checked = 0;
    for line in &b.expected {
        if line.trim().is_empty() || line == HEADER || line == RULE {
            continue;
        }
        if let Some(title) = line.strip_prefix("## ") {
            finish(&section, &rows_seen)?;
            rows_seen.clear();
            let (mode, rest) = title.split_once(", ").ok_or(format!("heading `{line}`"))?;
            let mode = match mode {
                "RGB-D" => "rgbd",
                "RGB" => "rgb",
                m => return Err(format!("heading `{line}`: mode `{m}`")),
            };
            let (group, count) = rest.split_once(" (").ok_or(format!("heading `{line}`"))?;
            let sequences: BTreeSet<&str> = results
                .rows
                .iter()
                .filter(|r| in_section(mode, group, r))
                .map(|r| r[results.col("sequence")].as_str())
                .collect();
            if count != format!("{} sequences)", sequences.len()) {
                return Err(format!(
                    "`{line}`: the digest has {} sequences",
                    sequences.len()
                ));
            }
            section = Some((mode.to_string(), group.to_string()));
            continue;
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        if !line.starts_with('|') || cells.len() != 5 {
            return Err(format!(
                "`{line}` is neither a heading nor a row of a table"
            ));
        }
        rows_seen.push(cells[0].to_string());
        let (mode, group) = section
            .as_ref()
            .ok_or(format!("`{line}` before a heading"))?;
        let tracker = cells[0];
        let in_cell = |csv: &Csv, r: &[String], pooled_rows: bool| {
            r[csv.col("mode")] == *mode
                && r[csv.col("tracker")] == tracker
                && if pooled_rows {
                    r[csv.col("group")] == *group
                } else {
                    group == "all" || group_of(&r[csv.col("occluded")]) == group
                }
        };
        let seeds: BTreeSet<u64> = results
            .rows
            .iter()
            .filter(|r| in_cell(results, r, false))
            .map(|r| r[results.col("seed")].parse().unwrap())
            .collect();
        if seeds.is_empty() {
            return Err(format!("`{line}`: no such runs in the digest"));
        }
        let per_seed = |csv: &Csv, pooled_rows: bool, column: &str| -> Vec<f64> {
            seeds
                .iter()
                .map(|s| {
                    let v: Vec<f64> = csv
                        .rows
                        .iter()
                        .filter(|r| {
                            in_cell(csv, r, pooled_rows) && r[csv.col("seed")] == s.to_string()
                        })
                        .map(|r| csv.num(r, column))
                        .collect();
                    mean_std(&v).0
                })
                .collect()
        };
        let expected = [
            mean_std(&per_seed(results, false, "auc_add")),
            mean_std(&per_seed(results, false, "auc_add_s")),
            mean_std(&per_seed(pooled, true, "auc_add")),
            mean_std(&per_seed(pooled, true, "auc_add_s")),
        ];
        for (cell, (mean, std)) in cells[1..].iter().zip(expected) {
            let (m, s) = cell
                .split_once(" ± ")
                .ok_or(format!("`{line}`: cell `{cell}`"))?;
            if !shows_as(mean, m) || !shows_as(std, s) {
                return Err(format!(
                    "`{line}`: the digest gives {mean:.6} ± {std:.6} where the README says {cell}"
                ));
            }
        }
        rows_checked += 1;
    }
    finish(&section, &rows_seen)?;
    if rows_checked == 0 {
        return Err("no table rows in the block".into());
    }
    Ok(())
}

/// One sweep of the README checked on a sample: its tables follow from its digest, the
/// digest is of the plan this build makes from the block's arguments (every job's
/// sequence, tracker, mode, seed and group), and a sample of whole pools (for each mode
/// and tracker, two objects' runs under a seed in each occlusion group) run by this
/// build give the digest's rows for their jobs and pools, digit for digit. A change to a
/// tracker, the evidence, the data or the metrics changes every run it touches, so the
/// sample catches it; `BELIEFSCOPE_README_SWEEPS=full` runs the sweep whole.
fn sampled_sweep(root: &std::path::Path, b: &Block, name: &str) -> Result<(), String> {
    let digest = root.join(DIGESTS).join(name);
    let results = Csv::read(&digest.join("results.csv"))?;
    let pooled = Csv::read(&digest.join("pooled.csv"))?;
    tables_follow_from(b, &results, &pooled)?;

    let dir = common::scratch(&format!("readme-sample-{}", b.line));
    let mut plan_args = vec!["sweep".to_string(), "plan".to_string()];
    plan_args.extend(b.args[1..].iter().cloned());
    let k = plan_args.iter().position(|a| a == "--out").unwrap();
    plan_args[k + 1] = dir.to_string_lossy().into_owned();
    // Integration tests run in the repository root, as the README's commands do.
    let beliefscope = |args: &[String]| {
        let (ok, _, err) =
            common::beliefscope(&args.iter().map(String::as_str).collect::<Vec<_>>());
        (ok, err)
    };
    let (ok, err) = beliefscope(&plan_args);
    if !ok {
        return Err(format!(
            "`beliefscope {}` failed: {err}",
            plan_args.join(" ")
        ));
    }
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    let jobs = plan["jobs"].as_array().unwrap();
    if jobs.len() != results.rows.len() {
        return Err(format!(
            "the plan has {} jobs, the digest {} rows",
            jobs.len(),
            results.rows.len()
        ));
    }
    let by_job: BTreeMap<String, &Vec<String>> = results
        .rows
        .iter()
        .map(|r| (r[results.col("job")].clone(), r))
        .collect();
    for job in jobs {
        let id = job["id"].to_string();
        let row = by_job
            .get(&id)
            .ok_or(format!("job {id} is not in the digest"))?;
        let run = &job["run"];
        let planned = [
            ("sequence", run["sequence"].as_str().unwrap().to_string()),
            (
                "tracker",
                run["trackers"][0]["name"].as_str().unwrap().to_string(),
            ),
            ("mode", run["mode"].as_str().unwrap().to_string()),
            ("seed", run["seed"].to_string()),
            (
                "occluded",
                job["occluded"]
                    .as_bool()
                    .map_or(String::new(), |o| o.to_string()),
            ),
        ];
        for (column, value) in planned {
            if row[results.col(column)] != value {
                return Err(format!(
                    "job {id}: the plan's {column} is `{value}`, the digest's `{}`",
                    row[results.col(column)]
                ));
            }
        }
    }

    // The sample: whole pools, so that their pooled rows are recomputed too.
    type Pool = (String, String, String, String, String); // mode, group, object, tracker, seed
    let pool_of = |r: &Vec<String>| -> Pool {
        (
            r[results.col("mode")].clone(),
            group_of(&r[results.col("occluded")]).to_string(),
            r[results.col("object")].clone(),
            r[results.col("tracker")].clone(),
            r[results.col("seed")].clone(),
        )
    };
    let trackers: BTreeSet<(String, String)> = results
        .rows
        .iter()
        .map(|r| {
            (
                r[results.col("mode")].clone(),
                r[results.col("tracker")].clone(),
            )
        })
        .collect();
    let mut sample: BTreeSet<Pool> = BTreeSet::new();
    for (k, (mode, tracker)) in trackers.iter().enumerate() {
        for group in ["occluded", "unoccluded"] {
            let pools: Vec<Pool> = results
                .rows
                .iter()
                .map(pool_of)
                .filter(|p| p.0 == *mode && p.1 == group && p.3 == *tracker)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            if pools.is_empty() {
                continue;
            }
            sample.insert(pools[(3 * k) % pools.len()].clone());
            sample.insert(pools[(3 * k + pools.len() / 2) % pools.len()].clone());
        }
    }
    let ids: Vec<String> = results
        .rows
        .iter()
        .filter(|r| sample.contains(&pool_of(r)))
        .map(|r| r[results.col("job")].clone())
        .collect();
    let (ok, err) = beliefscope(&[
        "sweep".into(),
        "run".into(),
        dir.to_string_lossy().into_owned(),
        "--jobs".into(),
        ids.join(","),
    ]);
    if !ok {
        return Err(format!("running jobs {} failed: {err}", ids.join(",")));
    }
    // The merge says that the other jobs are missing; it writes what it has.
    beliefscope(&[
        "sweep".into(),
        "merge".into(),
        dir.to_string_lossy().into_owned(),
    ]);
    let ran = Csv::read(&dir.join("results.csv"))?;
    if ran.rows.len() != ids.len() || ran.header != results.header {
        return Err(format!(
            "{} of the {} sampled jobs merged (columns {:?})",
            ran.rows.len(),
            ids.len(),
            ran.header
        ));
    }
    for row in &ran.rows {
        let id = &row[ran.col("job")];
        let kept = by_job
            .get(id)
            .ok_or(format!("job {id} is not in the digest"))?;
        if *kept != row {
            return Err(format!(
                "job {id} gives\n  {}\nwhere the digest has\n  {}",
                row.join(","),
                kept.join(",")
            ));
        }
    }
    let ran_pooled = Csv::read(&dir.join("pooled.csv"))?;
    let key = |csv: &Csv, r: &Vec<String>| -> Pool {
        let c = |n: &str| r[csv.col(n)].clone();
        (c("mode"), c("group"), c("object"), c("tracker"), c("seed"))
    };
    // The group "all" pools an object's runs of both groups: where the sample holds
    // them all (the same object and seed drawn in both), its row is compared as well.
    let mut whole: Vec<Pool> = sample.iter().cloned().collect();
    for r in ran_pooled
        .rows
        .iter()
        .filter(|r| r[ran_pooled.col("group")] == "all")
    {
        let (mode, _, object, tracker, seed) = key(&ran_pooled, r);
        let all_ran = results
            .rows
            .iter()
            .filter(|j| {
                let p = pool_of(j);
                (p.0.as_str(), p.2.as_str(), p.3.as_str(), p.4.as_str())
                    == (
                        mode.as_str(),
                        object.as_str(),
                        tracker.as_str(),
                        seed.as_str(),
                    )
            })
            .all(|j| ids.contains(&j[results.col("job")]));
        if all_ran {
            whole.push((mode, "all".into(), object, tracker, seed));
        }
    }
    if whole.len() == sample.len() {
        return Err("the sample holds no object's runs of both groups".into());
    }
    for pool in &whole {
        let find = |csv: &Csv| csv.rows.iter().find(|r| key(csv, r) == *pool).cloned();
        match (find(&ran_pooled), find(&pooled)) {
            (Some(a), Some(e)) if a == e => {}
            (a, e) => {
                return Err(format!(
                    "pool {pool:?} gives {a:?} where the digest has {e:?}"
                ));
            }
        }
    }
    println!(
        "README line {}: {} of {} jobs run ({} pools) against {DIGESTS}/{name}",
        b.line,
        ids.len(),
        jobs.len(),
        whole.len(),
    );
    Ok(())
}

#[test]
fn every_marked_readme_output_is_what_the_build_prints() {
    check(|b| !long(b));
}

/// The benchmark sweeps (minutes each), beside the rest.
#[test]
fn the_readme_sweeps_are_what_the_build_prints() {
    check(long);
}

#[test]
fn the_comparison_catches_a_changed_digit_and_ignores_masked_columns() {
    let e: Vec<String> = ["tracker auc step_ms", "chpf 0.239 6.3"]
        .map(String::from)
        .to_vec();
    let timing: Vec<String> = ["tracker auc step_ms", "chpf 0.239 9.9"]
        .map(String::from)
        .to_vec();
    let digit: Vec<String> = ["tracker auc step_ms", "chpf 0.238 6.3"]
        .map(String::from)
        .to_vec();
    let masked = vec!["step_ms".to_string()];
    assert!(same(&e, &timing, &masked).is_ok());
    assert!(same(&e, &digit, &masked).is_err());
    assert!(same(&e, &timing, &[]).is_err());
    assert!(same(&e, &e[..1], &masked).is_err());
    let longer: Vec<String> = ["a note", "tracker auc step_ms", "chpf 0.239 7.0", "end"]
        .map(String::from)
        .to_vec();
    assert!(part_of(&e, &longer, &masked).is_ok());
    assert!(part_of(&digit, &longer, &masked).is_err());
}

#[test]
fn the_tables_recomputed_from_a_digest_catch_a_changed_digit() {
    let csv = |text: &str| {
        let mut lines = text
            .lines()
            .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
        let header = lines.next().unwrap();
        Csv {
            header,
            rows: lines.collect(),
        }
    };
    let results = csv(
        "sequence,object,tracker,mode,seed,occluded,auc_add,auc_add_s,mean_rate,frames,job
s0,box,chpf,rgbd,0,true,0.100000,0.600000,0.5,10,0
s1,can,chpf,rgbd,0,true,0.300000,0.800000,0.5,10,1
s0,box,chpf,rgbd,1,true,0.200000,0.700000,0.5,10,2
s1,can,chpf,rgbd,1,true,0.400000,0.900000,0.5,10,3",
    );
    let pooled = csv("mode,group,object,tracker,seed,frames,auc_add,auc_add_s
rgbd,occluded,box,chpf,0,10,0.110000,0.610000
rgbd,occluded,can,chpf,0,10,0.310000,0.810000
rgbd,occluded,box,chpf,1,10,0.210000,0.710000
rgbd,occluded,can,chpf,1,10,0.410000,0.910000");
    // Seeds' means 0.2 and 0.3: 0.250 ± 0.071 (sample std); pooled 0.260 ± 0.071.
    let block = |row: &str, count: usize| Block {
        args: Vec::new(),
        masked: Vec::new(),
        part: true,
        expected: [
            format!("## RGB-D, occluded ({count} sequences)"),
            String::new(),
            "| tracker | AUC ADD | AUC ADD-S | pooled ADD | pooled ADD-S |".into(),
            "|---|---|---|---|---|".into(),
            row.into(),
        ]
        .to_vec(),
        line: 1,
    };
    let right = "| chpf | 0.250 ± 0.071 | 0.750 ± 0.071 | 0.260 ± 0.071 | 0.760 ± 0.071 |";
    assert_eq!(
        tables_follow_from(&block(right, 2), &results, &pooled),
        Ok(())
    );
    let digit = "| chpf | 0.250 ± 0.071 | 0.750 ± 0.071 | 0.261 ± 0.071 | 0.760 ± 0.071 |";
    assert!(tables_follow_from(&block(digit, 2), &results, &pooled).is_err());
    let spread = "| chpf | 0.250 ± 0.070 | 0.750 ± 0.071 | 0.260 ± 0.071 | 0.760 ± 0.071 |";
    assert!(tables_follow_from(&block(spread, 2), &results, &pooled).is_err());
    assert!(tables_follow_from(&block(right, 3), &results, &pooled).is_err());
    let other = "| srl | 0.250 ± 0.071 | 0.750 ± 0.071 | 0.260 ± 0.071 | 0.760 ± 0.071 |";
    assert!(tables_follow_from(&block(other, 2), &results, &pooled).is_err());
    // Every line is a heading, the header, the rule or a row; no tracker row is missing.
    let mut prose = block(right, 2);
    prose.expected.push("a line that is no table's".into());
    assert!(tables_follow_from(&prose, &results, &pooled).is_err());
    let mut swapped = block(right, 2);
    swapped.expected[2] = "| tracker | AUC ADD-S | AUC ADD | pooled ADD | pooled ADD-S |".into();
    assert!(tables_follow_from(&swapped, &results, &pooled).is_err());
    let mut missing = block(right, 2);
    missing.expected.push("## RGB-D, all (2 sequences)".into());
    assert!(tables_follow_from(&missing, &results, &pooled).is_err());
    // Six decimals kept: a value on a rounding boundary may be shown either way.
    assert!(shows_as(0.2345, "0.234") && shows_as(0.2345, "0.235"));
    assert!(!shows_as(0.2341, "0.235"));
}
