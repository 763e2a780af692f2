//! `beliefscope sweep`: a sweep's steps one at a time — `plan`, `run` (some or all jobs),
//! `merge`, `status`, `slurm` — for splitting one over machines or a cluster.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use beliefscope::sweep;

use super::eval::{SlurmFlags, SweepFlags, local_options, report_merge, slurm};

#[derive(Debug, clap::Args)]
pub(crate) struct SweepArgs {
    #[command(subcommand)]
    step: Step,
}

#[derive(Debug, clap::Subcommand)]
enum Step {
    /// Expand a sweep (eval's flags, or `--spec FILE.toml`) into numbered jobs in
    /// DIR/plan.json.
    Plan {
        #[command(flatten)]
        sweep: SweepFlags,
        /// The sweep's folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run jobs of the plan in DIR (all by default), skipping those done; each writes
    /// DIR/jobs/NNNNNN.json.
    Run {
        /// The sweep's folder.
        dir: PathBuf,
        /// Only this job.
        #[arg(long, conflicts_with = "jobs")]
        job: Option<usize>,
        /// Only these jobs: `3`, `0-9`, `1,4,7-8`.
        #[arg(long)]
        jobs: Option<String>,
    },
    /// Merge the results in DIR into results.csv, table.md, pooled.csv, worst.csv and the
    /// plots; says which jobs are missing or failed.
    Merge {
        /// The sweep's folder.
        dir: PathBuf,
    },
    /// How many of DIR's jobs are done, failed or missing.
    Status {
        /// The sweep's folder.
        dir: PathBuf,
    },
    /// Write a Slurm job array for the plan in DIR (DIR/slurm/sweep.sbatch), its merge
    /// (merge.sbatch, after the array) and submit.sh.
    Slurm {
        /// The sweep's folder.
        dir: PathBuf,
        #[command(flatten)]
        flags: SlurmFlags,
    },
}

pub(crate) fn sweep(args: &SweepArgs, out: &mut impl Write) -> Result<()> {
    match &args.step {
        Step::Plan {
            sweep: flags,
            out: dir,
        } => {
            let plan = flags.to_spec()?.plan()?;
            sweep::write_plan(dir, &plan)?;
            for note in sweep::prepare_shared(&plan, &(0..plan.jobs.len()).collect::<Vec<_>>())? {
                writeln!(out, "{note}")?;
            }
            writeln!(
                out,
                "wrote {} ({} jobs)",
                dir.join("plan.json").display(),
                plan.jobs.len()
            )?;
            Ok(())
        }
        Step::Run { dir, job, jobs } => {
            let ids = match (job, jobs) {
                (Some(k), _) => Some(vec![*k]),
                (None, Some(text)) => Some(sweep::parse_job_ids(text)?),
                (None, None) => None,
            };
            let summary = sweep::run_jobs(dir, ids.as_deref(), &local_options())?;
            writeln!(
                out,
                "ran {} jobs, skipped {} done before, {} failed, {} stopped",
                summary.ran.len(),
                summary.skipped.len(),
                summary.failed.len(),
                summary.stopped.len()
            )?;
            // A failed job's result (with its error) is written: the merge reports it. The
            // task itself succeeded, so that a Slurm merge after `afterok` still runs.
            for (id, e) in &summary.failed {
                writeln!(out, "job {id} failed: {e}")?;
            }
            if !summary.stopped.is_empty() {
                anyhow::bail!(
                    "interrupted: {} jobs stopped (run again to finish them)",
                    summary.stopped.len()
                );
            }
            Ok(())
        }
        Step::Merge { dir } => report_merge(&sweep::merge(dir)?, out),
        Step::Status { dir } => {
            let plan = sweep::read_plan(dir)?;
            let (mut done, mut failed, mut missing) = (0, Vec::new(), Vec::new());
            for job in &plan.jobs {
                match sweep::JobResult::load(&sweep::job_path(dir, job.id)) {
                    Ok(r) if r.error.is_none() => done += 1,
                    Ok(_) => failed.push(job.id),
                    Err(_) => missing.push(job.id),
                }
            }
            writeln!(
                out,
                "{} jobs: {done} done, {} failed {failed:?}, {} missing",
                plan.jobs.len(),
                failed.len(),
                missing.len()
            )?;
            Ok(())
        }
        Step::Slurm { dir, flags } => slurm(dir, flags, out),
    }
}
