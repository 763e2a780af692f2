//! A sweep on a Slurm cluster: a job-array script whose tasks run the plan's jobs
//! (`beliefscope sweep run DIR --jobs A-B`, a chunk per task), a merge script submitted
//! with `--dependency=afterok:<array>` (`beliefscope sweep merge DIR`), and `submit.sh`
//! doing both; [`submit`] calls `sbatch` itself.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::{Plan, SweepError, file_error};

/// The resources and placement of the array tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmOptions {
    /// The `beliefscope` executable as the nodes see it.
    pub binary: PathBuf,
    /// The folder the tasks run in (relative sequence and model paths resolve there).
    pub workdir: PathBuf,
    /// Jobs per array task.
    pub jobs_per_task: usize,
    /// At most this many tasks at once (`--array=0-K%M`).
    pub max_running: Option<usize>,
    /// CPUs per task (also the task's thread count).
    pub cpus_per_task: usize,
    /// Memory per task (`--mem`, e.g. `4G`).
    pub mem: Option<String>,
    /// Time limit per task (`--time`, e.g. `01:00:00`).
    pub time: Option<String>,
    /// The partition.
    pub partition: Option<String>,
}

/// The scripts written for a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmScripts {
    /// The job-array script.
    pub array: PathBuf,
    /// The merge script.
    pub merge: PathBuf,
    /// A shell script submitting both, the merge after the array.
    pub submit: PathBuf,
    /// The number of array tasks.
    pub tasks: usize,
}

/// Quotes `s` for a POSIX shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn absolute(path: &Path) -> Result<PathBuf, SweepError> {
    std::path::absolute(path).map_err(|e| file_error(path, e))
}

/// Writes `DIR/slurm/sweep.sbatch`, `merge.sbatch` and `submit.sh` for `plan` (written to
/// `dir` before), with the tasks' logs in `DIR/slurm/logs/`.
pub fn write_scripts(
    dir: &Path,
    plan: &Plan,
    options: &SlurmOptions,
) -> Result<SlurmScripts, SweepError> {
    let dir = absolute(dir)?;
    let workdir = absolute(&options.workdir)?;
    let binary = absolute(&options.binary)?;
    let slurm = dir.join("slurm");
    let logs = slurm.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| file_error(&logs, e))?;
    let jobs = plan.jobs.len();
    if jobs == 0 {
        return Err(SweepError::Spec("the plan has no jobs".into()));
    }
    let chunk = options.jobs_per_task.max(1);
    let tasks = jobs.div_ceil(chunk);
    let cpus = options.cpus_per_task.max(1);
    let (d, w, b) = (
        quote(&dir.to_string_lossy()),
        quote(&workdir.to_string_lossy()),
        quote(&binary.to_string_lossy()),
    );
    let mut resources = format!("#SBATCH --cpus-per-task={cpus}\n");
    if let Some(mem) = &options.mem {
        resources.push_str(&format!("#SBATCH --mem={mem}\n"));
    }
    if let Some(time) = &options.time {
        resources.push_str(&format!("#SBATCH --time={time}\n"));
    }
    if let Some(p) = &options.partition {
        resources.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    let limit = options
        .max_running
        .map_or(String::new(), |m| format!("%{}", m.max(1)));
    let logs_text = logs.to_string_lossy();
    let array = format!(
        "#!/bin/bash\n\
         # The {jobs} jobs of the sweep in {dir}, {chunk} per array task\n\
         # (written by beliefscope; submit with submit.sh, or sbatch this file).\n\
         #SBATCH --job-name=beliefscope-sweep\n\
         #SBATCH --array=0-{last}{limit}\n\
         {resources}\
         #SBATCH --output={logs_text}/task-%A_%a.out\n\
         set -euo pipefail\n\
         cd {w}\n\
         first=$(( SLURM_ARRAY_TASK_ID * {chunk} ))\n\
         last=$(( first + {chunk} - 1 ))\n\
         if [ \"$last\" -ge {jobs} ]; then last={final_job}; fi\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"\n\
         exec {b} sweep run {d} --jobs \"$first-$last\"\n",
        dir = dir.display(),
        last = tasks - 1,
        final_job = jobs - 1,
    );
    let merge = format!(
        "#!/bin/bash\n\
         # Merges the sweep in {dir} once every array task has succeeded.\n\
         #SBATCH --job-name=beliefscope-merge\n\
         {resources}\
         #SBATCH --output={logs_text}/merge-%j.out\n\
         set -euo pipefail\n\
         cd {w}\n\
         exec {b} sweep merge {d}\n",
        dir = dir.display(),
    );
    let array_path = slurm.join("sweep.sbatch");
    let merge_path = slurm.join("merge.sbatch");
    let submit = format!(
        "#!/bin/bash\n\
         # Submits the sweep's job array, then its merge to run after every task succeeded.\n\
         set -euo pipefail\n\
         array=$(sbatch --parsable {a})\n\
         array=${{array%%;*}}\n\
         merge=$(sbatch --parsable --dependency=afterok:\"$array\" {m})\n\
         echo \"array job $array ({tasks} tasks), merge job ${{merge%%;*}}\"\n",
        a = quote(&array_path.to_string_lossy()),
        m = quote(&merge_path.to_string_lossy()),
    );
    let submit_path = slurm.join("submit.sh");
    for (path, text) in [
        (&array_path, &array),
        (&merge_path, &merge),
        (&submit_path, &submit),
    ] {
        std::fs::write(path, text).map_err(|e| file_error(path, e))?;
        make_executable(path)?;
    }
    Ok(SlurmScripts {
        array: array_path,
        merge: merge_path,
        submit: submit_path,
        tasks,
    })
}

#[cfg(unix)]
fn make_executable(path: &Path) -> Result<(), SweepError> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| file_error(path, e))
}

#[cfg(not(unix))]
fn make_executable(_path: &Path) -> Result<(), SweepError> {
    Ok(())
}

/// Runs `sbatch --parsable` on `script` with `extra` arguments and returns the job id.
fn sbatch(script: &Path, extra: &[String]) -> Result<String, SweepError> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(extra)
        .arg(script)
        .output()
        .map_err(|e| {
            file_error(
                script,
                format!("running sbatch: {e} (is Slurm installed and on PATH?)"),
            )
        })?;
    if !out.status.success() {
        return Err(file_error(
            script,
            format!(
                "sbatch failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `id` or `id;cluster`.
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() {
        return Err(file_error(script, "sbatch printed no job id"));
    }
    Ok(id)
}

/// Submits the array, then the merge with `--dependency=afterok:<array>`; returns their
/// job ids.
pub fn submit(scripts: &SlurmScripts) -> Result<(String, String), SweepError> {
    let array = sbatch(&scripts.array, &[])?;
    let merge = sbatch(&scripts.merge, &[format!("--dependency=afterok:{array}")])?;
    Ok((array, merge))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_quoted_for_the_shell() {
        assert_eq!(quote("/a b/c"), "'/a b/c'");
        assert_eq!(quote("it's"), "'it'\\''s'");
    }
}
