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
#![cfg(feature = "app")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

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
        // A sweep writes into a fresh folder, so that no earlier build's jobs are merged.
        let mut args = b.args.clone();
        if let Some(k) = args.iter().position(|a| a == "--out") {
            let dir = common::scratch(&format!("readme-{}", b.line));
            args[k + 1] = dir.to_string_lossy().into_owned();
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
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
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
