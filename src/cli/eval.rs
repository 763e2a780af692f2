//! `beliefscope eval`: a sweep planned from the flags (or a sweep spec), its jobs run on
//! local threads (those done before skipped), then merged: `results.csv`, `table.md`,
//! `pooled.csv`, `worst.csv` and the plots. With `--slurm`, the plan and a Slurm job array
//! instead (`--submit` submits it).

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use beliefscope::TrackerConfig;
use beliefscope::run::{DetectorSource, EvidenceChoice};
use beliefscope::session::Mode;
use beliefscope::sweep::{self, JobOptions, SweepSpec};

/// What a sweep runs, as flags (or a TOML spec).
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SweepFlags {
    /// Sequence specs (as for `run`), several allowed; `builtin:bench-occlusion` is the
    /// 20-sequence synthetic benchmark (`builtin:bench-00` … `bench-19`),
    /// `builtin:lumber-train` and `builtin:lumber-test` the articulated splits.
    #[arg(long, num_args = 1.., required_unless_present = "spec")]
    sequences: Vec<String>,
    /// Comma-separated trackers (`RULE+codebook` for a rule with the codebook's candidate
    /// rotations; `dnbp` and `wager` run on the articulated sequences).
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
    /// Particles per tracker (the thesis's comparison uses 50; per node for articulated
    /// trackers).
    #[arg(long, default_value_t = 50)]
    particles: usize,
    /// Only the first N frames of each sequence.
    #[arg(long)]
    frames: Option<usize>,
    /// Comma-separated objects to track in each sequence (default: each one's first).
    #[arg(long)]
    object: Option<String>,
    /// Folder of the object models.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Tracker config file (TOML), as for `run`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `dataset`, `sim` or `ideal` (see `run --detector`).
    #[arg(long, default_value = "dataset")]
    detector: String,
    /// `depth`, `rgb`, `learned`, `learned:FILE`, `embedding`, `embedding:FILE`,
    /// `embedding-codebook` or `embedding-codebook:FILE` (see `run --evidence`; default:
    /// each mode's).
    #[arg(long)]
    evidence: Option<String>,
    /// The side of the image evidence's crops, pixels (default 64).
    #[arg(long)]
    crop_px: Option<u32>,
    /// The evidence models' parameters, a TOML file (as for `run --evidence-config`).
    #[arg(long, value_name = "FILE.toml")]
    evidence_config: Option<PathBuf>,
    /// The articulated trackers' pairwise potentials (as for `run --potentials`).
    #[arg(long)]
    potentials: Option<PathBuf>,
    /// The point of each link the articulated trackers track and are measured at,
    /// `centre` or `joint` (as for `run --point`).
    #[arg(long, default_value = "centre")]
    point: beliefscope::robot::LinkPoint,
    /// The articulated robot, a URDF file (as for `run --robot`; default the built-in
    /// humanoid).
    #[arg(long, value_name = "FILE.urdf")]
    robot: Option<PathBuf>,
    /// The articulated trackers' unary: `shape`, `learned` or `learned:FILE` (as for
    /// `run --unary`).
    #[arg(long, default_value = "shape")]
    unary: String,
    /// Where the learned models' networks run, `cpu` or `wgpu` (as for `run
    /// --network-device`).
    #[arg(long, default_value = "cpu")]
    network_device: beliefscope::learn::NetworkDevice,
    /// Read the sweep from a TOML spec (the same names as these flags, `modes` a list)
    /// instead of the flags.
    #[arg(long, value_name = "FILE.toml", conflicts_with_all = [
        "sequences", "trackers", "seeds", "mode", "particles", "frames", "object", "models",
        "config", "detector", "evidence", "crop_px", "evidence_config", "potentials", "point",
        "robot", "unary", "network_device",
    ])]
    spec: Option<PathBuf>,
}

impl SweepFlags {
    /// The sweep the flags describe.
    pub(crate) fn to_spec(&self) -> Result<SweepSpec> {
        if let Some(path) = &self.spec {
            return Ok(SweepSpec::load(path)?);
        }
        let modes = self
            .mode
            .split(',')
            .map(str::trim)
            .map(|m| {
                Mode::parse(m).map_err(|_| {
                    anyhow::anyhow!("--mode `{m}`: expected rgbd, rgb or both (rgbd,rgb)")
                })
            })
            .collect::<Result<Vec<_>>>()?;
        if let Some(s) = self.sequences.iter().find(|s| s.starts_with("analytic:")) {
            bail!(
                "eval runs image and articulated sequences (builtin:NAME, YCB-Video, BOP or LUMBER folders); `{s}` is analytic: use `beliefscope run --sequence {s}`"
            );
        }
        Ok(SweepSpec {
            sequences: self.sequences.clone(),
            objects: self
                .object
                .iter()
                .flat_map(|o| o.split(','))
                .map(|o| o.trim().to_string())
                .filter(|o| !o.is_empty())
                .collect(),
            trackers: self
                .trackers
                .split(',')
                .map(|t| t.trim().to_string())
                .filter(|t| !t.is_empty())
                .collect(),
            modes,
            seeds: self.seeds,
            particles: Some(self.particles),
            frames: self.frames,
            detector: DetectorSource::parse(&self.detector)?,
            evidence: self
                .evidence
                .as_deref()
                .map(EvidenceChoice::parse)
                .transpose()?,
            crop_px: self.crop_px,
            evidence_config: self
                .evidence_config
                .as_deref()
                .map(beliefscope::EvidenceConfig::load)
                .transpose()?
                .unwrap_or_default(),
            config: self
                .config
                .as_deref()
                .map(TrackerConfig::load)
                .transpose()?,
            resampling: None,
            models: self.models.clone(),
            potentials: self.potentials.clone(),
            point: self.point,
            robot: self.robot.clone(),
            unary: beliefscope::run::UnaryChoice::parse(&self.unary)?,
            network_device: self.network_device,
        })
    }
}

/// The Slurm job array's resources.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SlurmFlags {
    /// Jobs per array task.
    #[arg(long, default_value_t = 1)]
    jobs_per_task: usize,
    /// At most this many array tasks at once (`--array=0-K%M`).
    #[arg(long)]
    max_running: Option<usize>,
    /// CPUs per array task.
    #[arg(long, default_value_t = 2)]
    cpus_per_task: usize,
    /// Memory per task (`--mem`, e.g. `4G`).
    #[arg(long)]
    mem: Option<String>,
    /// Time limit per task (`--time`, e.g. `01:00:00`).
    #[arg(long)]
    time: Option<String>,
    /// The partition.
    #[arg(long)]
    partition: Option<String>,
    /// The `beliefscope` executable on the nodes (default: this one).
    #[arg(long)]
    binary: Option<PathBuf>,
    /// The folder the tasks run in, where relative paths resolve (default: this one).
    #[arg(long)]
    workdir: Option<PathBuf>,
    /// Submit the array and the merge with `sbatch` and print their job ids.
    #[arg(long)]
    submit: bool,
}

/// Writes the Slurm scripts for the plan in `dir` (and submits them when asked).
pub(crate) fn slurm(dir: &std::path::Path, flags: &SlurmFlags, out: &mut impl Write) -> Result<()> {
    let plan = sweep::read_plan(dir)?;
    let options = sweep::slurm::SlurmOptions {
        binary: match &flags.binary {
            Some(b) => b.clone(),
            None => std::env::current_exe().context("finding this executable")?,
        },
        workdir: match &flags.workdir {
            Some(w) => w.clone(),
            None => std::env::current_dir().context("finding the current folder")?,
        },
        jobs_per_task: flags.jobs_per_task,
        max_running: flags.max_running,
        cpus_per_task: flags.cpus_per_task,
        mem: flags.mem.clone(),
        time: flags.time.clone(),
        partition: flags.partition.clone(),
    };
    let scripts = sweep::slurm::write_scripts(dir, &plan, &options)?;
    writeln!(
        out,
        "wrote {} ({} array tasks for {} jobs), {} and {}",
        scripts.array.display(),
        scripts.tasks,
        plan.jobs.len(),
        scripts.merge.display(),
        scripts.submit.display()
    )?;
    if flags.submit {
        let (array, merge) = sweep::slurm::submit(&scripts)?;
        writeln!(
            out,
            "submitted array job {array} and merge job {merge} (after {array})"
        )?;
    } else {
        writeln!(out, "submit with {}", scripts.submit.display())?;
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub(crate) struct EvalArgs {
    #[command(flatten)]
    sweep: SweepFlags,
    /// Where the plan, the jobs' results, `results.csv`, `table.md` and the plots go
    /// (`joint_curve*.csv` and `.png` for the articulated sequences). A folder that holds
    /// the same plan is resumed: only the jobs without a result run.
    #[arg(long)]
    out: PathBuf,
    /// Write the plan and a Slurm job array for it (in OUT/slurm/) instead of running it
    /// here.
    #[arg(long)]
    slurm: bool,
    #[command(flatten)]
    slurm_flags: SlurmFlags,
}

/// Options of local jobs: stop on Ctrl-C, progress bars on a terminal.
pub(crate) fn local_options() -> JobOptions {
    JobOptions {
        stop: Some(Arc::new(super::interrupted)),
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr())
            .then(indicatif::MultiProgress::new),
    }
}

/// Prints what a merge found and wrote; an error when jobs are missing or failed.
pub(crate) fn report_merge(summary: &sweep::MergeSummary, out: &mut impl Write) -> Result<()> {
    for warning in &summary.warnings {
        eprintln!("warning: {warning}");
    }
    write!(out, "{}", summary.table)?;
    for path in &summary.written {
        writeln!(out, "wrote {}", path.display())?;
    }
    if !summary.failed.is_empty() || !summary.missing.is_empty() {
        let failed: Vec<String> = summary
            .failed
            .iter()
            .map(|(id, e)| format!("job {id}: {e}"))
            .collect();
        bail!(
            "{} of {} jobs failed and {} are missing (the others are merged){}{}",
            summary.failed.len(),
            summary.jobs,
            summary.missing.len(),
            if failed.is_empty() { "" } else { ":\n" },
            failed.join("\n")
        );
    }
    Ok(())
}

/// Runs the evaluation and writes its files.
pub(crate) fn eval(args: &EvalArgs, out: &mut impl Write) -> Result<()> {
    let spec = args.sweep.to_spec()?;
    let plan = spec.plan()?;
    sweep::write_plan(&args.out, &plan)?;
    let done = (0..plan.jobs.len())
        .filter(|&id| sweep::job_done(&args.out, id))
        .count();
    writeln!(
        out,
        "eval: {} sequences, {} jobs (one tracker on one sequence, mode and seed each) of trackers {}{}",
        sweep::expand_sequences(&spec.sequences).len(),
        plan.jobs.len(),
        spec.trackers.join(","),
        if done > 0 {
            format!("; {done} done before")
        } else {
            String::new()
        }
    )?;
    for note in sweep::prepare_shared(&plan, &(0..plan.jobs.len()).collect::<Vec<_>>())? {
        writeln!(out, "{note}")?;
    }
    if args.slurm {
        return slurm(&args.out, &args.slurm_flags, out);
    }
    let summary = sweep::run_jobs(&args.out, None, &local_options())?;
    if !summary.stopped.is_empty() {
        bail!(
            "interrupted: {} jobs done now, {} stopped; run the same command again to run the rest",
            summary.ran.len(),
            summary.stopped.len()
        );
    }
    report_merge(&sweep::merge(&args.out)?, out)
}
