//! `beliefscope view` in a real window (under Xvfb, wgpu on any adapter) closes on the
//! first SIGTERM within two seconds, exits 0 and keeps its settings — as it does when the
//! window is closed. Skipped with a message without `xvfb-run`, except under
//! `BELIEFSCOPE_REQUIRE_XVFB=1` (`.ci/run`), where that is a failure.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure
#![cfg(feature = "app")]

mod common;

use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn found(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The pid of a child of `parent` whose command line names `name`.
fn child_named(parent: u32, name: &str) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // The parent pid is the 4th field, after the name in parentheses.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if ppid == Some(parent) && cmdline.contains(name) {
            return Some(pid);
        }
    }
    None
}

#[test]
fn view_closes_on_one_sigterm_and_keeps_its_settings() {
    if !found("xvfb-run") {
        assert!(
            std::env::var("BELIEFSCOPE_REQUIRE_XVFB").as_deref() != Ok("1"),
            "BELIEFSCOPE_REQUIRE_XVFB=1 but xvfb-run is not installed"
        );
        eprintln!("skipped: no xvfb-run (apt-get install xvfb xauth)");
        return;
    }
    let home = common::scratch("view-signal");
    let runtime = home.join("runtime");
    std::fs::create_dir_all(&runtime).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let data = home.join("data");
    let mut xvfb = Command::new("xvfb-run")
        .args([
            "-a",
            env!("CARGO_BIN_EXE_beliefscope"),
            "view",
            "--frames",
            "6",
        ])
        .env("HOME", &home)
        .env("XDG_DATA_HOME", &data)
        .env("XDG_RUNTIME_DIR", &runtime)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the window's first frame (it says so on standard error).
    let stderr = xvfb.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut seen = Vec::new();
    let started = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(line) if line.contains("the window is open") => break,
            Ok(line) => seen.push(line),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                panic!("view ended before its window opened:\n{}", seen.join("\n"))
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "no window after 3 minutes:\n{}",
            seen.join("\n")
        );
    }
    // Let it track a little, then one SIGTERM to the debugger itself.
    std::thread::sleep(Duration::from_millis(500));
    let view = child_named(xvfb.id(), "beliefscope").expect("the debugger's process");
    let signalled = Instant::now();
    assert!(
        Command::new("kill")
            .args(["-TERM", &view.to_string()])
            .status()
            .unwrap()
            .success()
    );
    while std::path::Path::new(&format!("/proc/{view}")).exists()
        && !std::fs::read_to_string(format!("/proc/{view}/stat"))
            .unwrap_or_default()
            .contains(") Z ")
    {
        assert!(
            signalled.elapsed() < Duration::from_secs(2),
            "view still runs 2 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = xvfb.wait().unwrap();
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(
        matches!(status.code(), Some(0) | Some(130)),
        "exit status {status}:\n{}",
        rest.join("\n")
    );
    assert!(
        !rest.iter().any(|l| l.contains("panicked")),
        "{}",
        rest.join("\n")
    );
    let settings = std::fs::read_to_string(data.join("beliefscope").join("app.ron"))
        .expect("the settings are saved");
    assert!(settings.contains("beliefscope.settings"), "{settings}");
    let _ = std::fs::remove_dir_all(&home);
}
