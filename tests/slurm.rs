//! A sweep on a real Slurm cluster: a single-node cluster on localhost (Debian's
//! `slurm-wlm` and `munge`, started here as root without systemd, accounting off, and
//! stopped by pid), `eval --slurm --submit` submitting the job array and its merge, and the
//! merged `results.csv` byte for byte the same sweep's run locally. Skipped with a message
//! where Slurm is not installed or the test does not run as root, except under
//! `BELIEFSCOPE_REQUIRE_SLURM=1` (`.ci/run`), where that is a failure.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn required() -> bool {
    std::env::var("BELIEFSCOPE_REQUIRE_SLURM").as_deref() == Ok("1")
}

fn skip(why: &str) {
    assert!(!required(), "BELIEFSCOPE_REQUIRE_SLURM=1 but {why}");
    eprintln!("skipped: {why}");
}

fn found(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A free TCP port on localhost (bound once, then released for the daemon).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The daemons this test started; stopped by pid when it ends, whatever happened.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    pids: Vec<(&'static str, PathBuf)>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for (name, pid_file) in self.pids.iter().rev() {
            if let Ok(pid) = std::fs::read_to_string(pid_file) {
                let pid = pid.trim();
                let _ = Command::new("kill").arg(pid).status();
                eprintln!("stopped {name} (pid {pid})");
            }
        }
        std::thread::sleep(Duration::from_millis(300));
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let started = Instant::now();
    while !ok() {
        assert!(started.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// munged, slurmctld and slurmd on this host, configured in a temporary folder.
fn start_cluster(dir: &Path) -> Cluster {
    for sub in ["munge", "state", "spool", "log"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let munge = dir.join("munge");
    let key = munge.join("munge.key");
    let bytes: Vec<u8> = (0..1024u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    std::fs::write(&key, bytes).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::set_permissions(&munge, std::fs::Permissions::from_mode(0o711)).unwrap();
    }
    let socket = munge.join("munge.socket");
    let mut cluster = Cluster {
        dir: dir.to_path_buf(),
        conf: dir.join("slurm.conf"),
        pids: Vec::new(),
    };
    let munged_pid = munge.join("munged.pid");
    let status = Command::new("munged")
        .arg("--force")
        .arg(format!("--socket={}", socket.display()))
        .arg(format!("--key-file={}", key.display()))
        .arg(format!("--pid-file={}", munged_pid.display()))
        .arg(format!(
            "--log-file={}",
            dir.join("log/munged.log").display()
        ))
        .arg(format!("--seed-file={}", munge.join("seed").display()))
        .status()
        .unwrap();
    assert!(status.success(), "munged did not start");
    cluster.pids.push(("munged", munged_pid));
    let host = String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout)
        .unwrap()
        .trim()
        .to_string();
    let cpus = std::thread::available_parallelism().map_or(2, |n| n.get());
    let d = dir.display();
    let conf = format!(
        "ClusterName=beliefscope-test\n\
         SlurmctldHost={host}(127.0.0.1)\n\
         SlurmUser=root\n\
         SlurmdUser=root\n\
         AuthType=auth/munge\n\
         CredType=cred/munge\n\
         AuthInfo=socket={socket}\n\
         SlurmctldPort={ctld}\n\
         SlurmdPort={slurmd}\n\
         StateSaveLocation={d}/state\n\
         SlurmdSpoolDir={d}/spool\n\
         SlurmctldPidFile={d}/slurmctld.pid\n\
         SlurmdPidFile={d}/slurmd.pid\n\
         SlurmctldLogFile={d}/log/slurmctld.log\n\
         SlurmdLogFile={d}/log/slurmd.log\n\
         ProctrackType=proctrack/linuxproc\n\
         TaskPlugin=task/none\n\
         AccountingStorageType=accounting_storage/none\n\
         JobAcctGatherType=jobacct_gather/none\n\
         JobCompType=jobcomp/none\n\
         SelectType=select/cons_tres\n\
         SelectTypeParameters=CR_Core\n\
         ReturnToService=2\n\
         MpiDefault=none\n\
         NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN\n\
         PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
        socket = socket.display(),
        ctld = free_port(),
        slurmd = free_port(),
    );
    std::fs::write(&cluster.conf, conf).unwrap();
    for (daemon, pid) in [("slurmctld", "slurmctld.pid"), ("slurmd", "slurmd.pid")] {
        let status = Command::new(daemon)
            .arg("-f")
            .arg(&cluster.conf)
            .env("SLURM_CONF", &cluster.conf)
            .status()
            .unwrap();
        assert!(status.success(), "{daemon} did not start");
        cluster.pids.push((daemon, dir.join(pid)));
    }
    let conf = cluster.conf.clone();
    wait_for("the node to be idle", Duration::from_secs(60), || {
        Command::new("sinfo")
            .args(["-h", "-o", "%T"])
            .env("SLURM_CONF", &conf)
            .output()
            .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("idle"))
    });
    cluster
}

#[test]
fn a_sweep_on_a_localhost_slurm_cluster_merges_to_the_local_results() {
    for program in ["munged", "slurmctld", "slurmd", "sbatch", "sinfo"] {
        if !found(program) {
            return skip(&format!(
                "`{program}` is not installed (apt-get install slurm-wlm munge)"
            ));
        }
    }
    let uid = String::from_utf8(Command::new("id").arg("-u").output().unwrap().stdout).unwrap();
    if uid.trim() != "0" {
        return skip("the localhost Slurm cluster runs its daemons as root");
    }
    let dir = std::env::temp_dir().join(format!("beliefscope-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("sweep.toml");
    std::fs::write(
        &spec,
        "sequences = [\"builtin:bench-00\", \"builtin:bench-05\"]\ntrackers = [\"chpf\", \"srl\"]\nseeds = 2\nparticles = 15\nframes = 3\n",
    )
    .unwrap();
    let bin = env!("CARGO_BIN_EXE_beliefscope");
    let local = dir.join("local");
    let out = Command::new(bin)
        .args(["eval", "--spec"])
        .arg(&spec)
        .arg("--out")
        .arg(&local)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let cluster = start_cluster(&dir.join("cluster"));
    let swept = dir.join("slurm");
    let out = Command::new(bin)
        .args(["eval", "--spec"])
        .arg(&spec)
        .arg("--out")
        .arg(&swept)
        .args([
            "--slurm",
            "--submit",
            "--jobs-per-task",
            "3",
            "--max-running",
            "2",
            "--cpus-per-task",
            "1",
        ])
        .env("SLURM_CONF", &cluster.conf)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("3 array tasks for 8 jobs"), "{stdout}");
    assert!(stdout.contains("submitted array job"), "{stdout}");
    let script = std::fs::read_to_string(swept.join("slurm/sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-2%2"), "{script}");
    let results = swept.join("results.csv");
    let conf = cluster.conf.clone();
    wait_for("the merge job", Duration::from_secs(600), || {
        let queue = Command::new("squeue")
            .args(["-h", "-o", "%i"])
            .env("SLURM_CONF", &conf)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        results.exists() && queue.is_empty()
    });
    let logs: Vec<PathBuf> = std::fs::read_dir(swept.join("slurm/logs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert!(
        logs.iter()
            .filter(|p| p
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("task-"))
            .count()
            == 3,
        "one log per array task: {logs:?}"
    );
    assert_eq!(
        std::fs::read(&results).unwrap(),
        std::fs::read(local.join("results.csv")).unwrap(),
        "the cluster's merged results are the local ones"
    );
    drop(cluster);
    let _ = std::fs::remove_dir_all(dir);
}
