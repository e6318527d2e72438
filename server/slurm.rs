//! The batch of a simulate request as a Slurm job array (README, "Beyond one machine").
//!
//! [`script`] writes one sbatch script. Submitted with `sbatch SCRIPT`, it is an array of N
//! tasks (`#SBATCH --array=0-(N-1)`); task I runs
//! `ftsmc-studio simulate REQUEST --shard I/N --out shard-I.rrd > shard-I.json` in the work
//! directory (the JSON is written to `shard-I.json.part` and renamed when the shard is
//! complete), with `RAYON_NUM_THREADS` = the task's CPUs. Task 0 also submits the merge as
//! a second job, `--dependency=afterok:<array job id>` (it starts only when every task
//! succeeded; `--kill-on-invalid-dep=yes` removes it when one failed), and writes its job id
//! to `merge.jobid`. The merge job runs
//! `ftsmc-studio merge shard-0.json … --rrd shard-0.rrd … --out merged.rrd > merged.json`
//! (again through a `.part` file). Every path in the script is absolute; the binary and the
//! work directory must be visible to every node (a shared file system).
//!
//! [`run_on_slurm`] is how `serve --executor slurm` runs a job's batch: it writes the request
//! and this script into the job's directory, submits it with `sbatch`, reports progress from
//! the shards that have finished (their `shard-I.json` files), watches the array's and the
//! merge's states with `scontrol show job` (Debian's single-node Slurm has no accounting, so
//! no `sacct`), and returns the merged result and recording once `merged.json` is there.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::shard::shard_range;

/// The options of `ftsmc-studio slurm`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlurmOptions {
    /// N, the array's size.
    pub shards: usize,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` per task (and for the merge), `[D-]HH:MM:SS` or `MM:SS`.
    pub time: Option<String>,
    /// `--cpus-per-task` (also the rayon threads of each shard).
    pub cpus_per_task: Option<u32>,
    /// Where the shards, the logs and the merged result go (default: the current directory).
    pub workdir: Option<PathBuf>,
    /// The `ftsmc-studio` binary the tasks run (default: this one).
    pub binary: Option<PathBuf>,
}

/// Options the script cannot be written with.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// N is 0 or above the batch's run count.
    #[error("--shards {shards}: a batch of {total_runs} runs takes 1 to {total_runs} shards")]
    Shards {
        /// N.
        shards: usize,
        /// T.
        total_runs: usize,
    },
    /// A value that would not be one `#SBATCH` word.
    #[error("--{option} {value:?}: {why}")]
    Option {
        /// Which option.
        option: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        why: &'static str,
    },
    /// A path could not be made absolute.
    #[error("{path}: {source}")]
    Path {
        /// The path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// `s` as one shell word in single quotes.
pub fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn absolute(p: &Path) -> Result<PathBuf, SlurmError> {
    std::path::absolute(p).map_err(|source| SlurmError::Path { path: p.display().to_string(), source })
}

fn check_time(t: &str) -> Result<(), SlurmError> {
    let (days, clock) = t.split_once('-').unwrap_or(("0", t));
    let parts: Vec<&str> = clock.split(':').collect();
    let digits = |s: &str| !s.is_empty() && s.len() <= 4 && s.bytes().all(|b| b.is_ascii_digit());
    if digits(days) && (1..=3).contains(&parts.len()) && parts.iter().all(|p| digits(p)) {
        Ok(())
    } else {
        Err(SlurmError::Option { option: "time", value: t.to_owned(), why: "write HH:MM:SS (or D-HH:MM:SS)" })
    }
}

fn check_partition(p: &str) -> Result<(), SlurmError> {
    let ok = !p.is_empty() && p.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-.,".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(SlurmError::Option {
            option: "partition",
            value: p.to_owned(),
            why: "a partition name is letters, digits and _ - . , (comma-separated for several)",
        })
    }
}

/// The sbatch script of the batch in `request` (T = `total_runs` runs) as N shards (module
/// doc).
pub fn script(request: &Path, total_runs: usize, o: &SlurmOptions) -> Result<String, SlurmError> {
    let n = o.shards;
    if n == 0 || n > total_runs {
        return Err(SlurmError::Shards { shards: n, total_runs });
    }
    if let Some(t) = &o.time {
        check_time(t)?;
    }
    if let Some(p) = &o.partition {
        check_partition(p)?;
    }
    if o.cpus_per_task == Some(0) {
        return Err(SlurmError::Option { option: "cpus-per-task", value: "0".into(), why: "at least 1" });
    }
    let request = absolute(request)?;
    let workdir = absolute(o.workdir.as_deref().unwrap_or_else(|| Path::new(".")))?;
    let wd = workdir.display().to_string();
    if wd.chars().any(|c| c.is_whitespace() || c.is_control() || "%'\"\\$`".contains(c)) {
        return Err(SlurmError::Option {
            option: "workdir",
            value: wd,
            why: "it is written into #SBATCH lines: choose a directory without spaces, quotes, $, ` or %",
        });
    }
    let binary = match &o.binary {
        Some(b) => absolute(b)?,
        None => std::env::current_exe()
            .map_err(|source| SlurmError::Path { path: "the ftsmc-studio binary".into(), source })?,
    };
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let (exe, req, dir) = (q(&binary), q(&request), q(&workdir));
    let name = request.file_stem().map_or_else(|| "batch".into(), |s| s.to_string_lossy().into_owned());
    let name: String =
        name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    let shortest = shard_range(total_runs, n - 1, n).len();
    let longest = shard_range(total_runs, 0, n).len();

    let mut sbatch = Vec::new();
    if let Some(p) = &o.partition {
        sbatch.push(format!("--partition={p}"));
    }
    if let Some(t) = &o.time {
        sbatch.push(format!("--time={t}"));
    }
    let jsons: Vec<String> = (0..n).map(|i| format!("shard-{i}.json")).collect();
    let rrds: Vec<String> = (0..n).map(|i| format!("shard-{i}.rrd")).collect();
    let merge_cmd = format!(
        "{exe} merge {} --rrd {} --out merged.rrd > merged.json.part && mv merged.json.part merged.json",
        jsons.join(" "),
        rrds.join(" ")
    );
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# ftsmc-studio {}: the {total_runs} runs of {} as {n} shards of {longest}{} runs (a Slurm job array), then their merge.\n",
        crate::shard::STUDIO_VERSION,
        request.display(),
        if shortest == longest { String::new() } else { format!(" or {shortest}") },
    ));
    s.push_str("#   submit:  sbatch THIS_SCRIPT\n");
    s.push_str(&format!("#   task I:  ftsmc-studio simulate REQUEST --shard I/{n} --out shard-I.rrd > shard-I.json\n"));
    s.push_str("#   task 0 also submits the merge, after every task succeeded (job id in merge.jobid):\n");
    s.push_str("#            ftsmc-studio merge shard-*.json --rrd shard-*.rrd --out merged.rrd > merged.json\n");
    s.push_str(&format!(
        "#   results in {}: merged.json, merged.rrd; logs slurm-<job>_<task>.out\n",
        workdir.display()
    ));
    s.push_str(&format!("#SBATCH --job-name=ftsmc-{name}\n"));
    s.push_str(&format!("#SBATCH --array=0-{}\n", n - 1));
    s.push_str(&format!("#SBATCH --chdir={}\n", workdir.display()));
    s.push_str(&format!("#SBATCH --output={}/slurm-%A_%a.out\n", workdir.display()));
    s.push_str("#SBATCH --ntasks=1\n");
    if let Some(c) = o.cpus_per_task {
        s.push_str(&format!("#SBATCH --cpus-per-task={c}\n"));
    }
    for a in &sbatch {
        s.push_str(&format!("#SBATCH {a}\n"));
    }
    s.push_str("set -euo pipefail\n");
    s.push_str(&format!("cd {dir}\n"));
    s.push_str("I=\"${SLURM_ARRAY_TASK_ID:?submit this script with sbatch: it is a job array}\"\n");
    s.push_str("if [ \"$I\" -eq 0 ]; then\n");
    s.push_str(&format!(
        "  sbatch --parsable --job-name=ftsmc-{name}-merge --dependency=\"afterok:${{SLURM_ARRAY_JOB_ID}}\" --kill-on-invalid-dep=yes --chdir={dir} --output={}{} --wrap={} > merge.jobid\n",
        shell_quote(&format!("{}/slurm-%j-merge.out", workdir.display())),
        sbatch.iter().map(|a| format!(" {a}")).collect::<String>(),
        shell_quote(&merge_cmd),
    ));
    s.push_str("fi\n");
    s.push_str("export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n");
    s.push_str(&format!("{exe} simulate {req} --shard \"$I/{n}\" --out \"shard-$I.rrd\" > \"shard-$I.json.part\"\n"));
    s.push_str("mv \"shard-$I.json.part\" \"shard-$I.json\"\n");
    Ok(s)
}

/// How `serve --executor slurm` runs a job's batch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlurmExecutor {
    /// Shards per job (fewer when the batch has fewer runs).
    pub shards: usize,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` per task.
    pub time: Option<String>,
    /// `--cpus-per-task`.
    pub cpus_per_task: Option<u32>,
    /// Between two looks at the shards and the job states.
    pub poll: Duration,
    /// The longest a job may take on the cluster, queueing included, before it is failed.
    pub timeout: Duration,
}

impl Default for SlurmExecutor {
    fn default() -> Self {
        Self {
            shards: 4,
            partition: None,
            time: None,
            cpus_per_task: None,
            poll: Duration::from_millis(500),
            timeout: Duration::from_secs(24 * 3600),
        }
    }
}

impl SlurmExecutor {
    /// Refuse, at start, options every job's script would be refused for.
    pub fn check(&self) -> Result<(), SlurmError> {
        if let Some(t) = &self.time {
            check_time(t)?;
        }
        if let Some(p) = &self.partition {
            check_partition(p)?;
        }
        if self.shards == 0 {
            return Err(SlurmError::Option { option: "slurm-shards", value: "0".into(), why: "at least 1" });
        }
        Ok(())
    }
}

/// A batch that did not come back from Slurm.
#[derive(Debug, thiserror::Error)]
pub enum SlurmRunError {
    /// The script could not be written.
    #[error(transparent)]
    Script(#[from] SlurmError),
    /// A file of the job's directory could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `sbatch` (or `scontrol`) could not be run or refused the job.
    #[error("{command}: {detail}; is Slurm installed and up on this host (sinfo)?")]
    Command {
        /// What was run.
        command: String,
        /// What it said.
        detail: String,
    },
    /// A task or the merge ended without success.
    #[error("Slurm job {job} ended {state}; its log: {log}")]
    Failed {
        /// The job (array task or merge).
        job: String,
        /// Its state.
        state: String,
        /// The log file (and its last lines).
        log: String,
    },
    /// The batch took longer than the executor's timeout.
    #[error("the Slurm job {job} did not finish within {secs} s (queued or running); see squeue")]
    TimedOut {
        /// The array job.
        job: String,
        /// The timeout.
        secs: u64,
    },
}

/// What a batch run on Slurm gives back.
#[derive(Debug, Clone)]
pub struct SlurmOutput {
    /// The merged result JSON (as `simulate` prints it).
    pub result_json: String,
    /// The merged recording.
    pub recording: PathBuf,
    /// The array's job id.
    pub array_job: String,
}

fn run(cmd: &mut Command) -> Result<String, SlurmRunError> {
    let shown = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| SlurmRunError::Command { command: shown.clone(), detail: e.to_string() })?;
    if !out.status.success() {
        return Err(SlurmRunError::Command {
            command: shown,
            detail: String::from_utf8_lossy(&out.stderr).trim().to_owned(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The states of a job's tasks (`scontrol show job -o`), empty when Slurm no longer knows it.
fn job_states(job: &str) -> Vec<String> {
    let Ok(out) = Command::new("scontrol").args(["show", "job", "-o", job]).output() else { return Vec::new() };
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().find_map(|w| w.strip_prefix("JobState=")).map(str::to_owned))
        .collect()
}

fn failed(state: &str) -> bool {
    matches!(
        state,
        "FAILED" | "CANCELLED" | "TIMEOUT" | "NODE_FAIL" | "OUT_OF_MEMORY" | "BOOT_FAIL" | "DEADLINE" | "PREEMPTED"
    )
}

fn log_tail(dir: &Path, pattern_end: &str) -> String {
    let Ok(entries) = std::fs::read_dir(dir) else { return dir.display().to_string() };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("slurm-") && name.ends_with(pattern_end) {
            let text = std::fs::read_to_string(e.path()).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(5).collect();
            let tail: Vec<&str> = tail.into_iter().rev().collect();
            return format!("{} ({})", e.path().display(), tail.join(" / "));
        }
    }
    format!("{} (no slurm-*{pattern_end})", dir.display())
}

/// Run the batch of `request_json` (T = `total_runs` runs) on Slurm from the job directory
/// `dir` (module doc). `progress` gets the runs of the finished shards.
pub fn run_on_slurm(
    exec: &SlurmExecutor,
    request_json: &str,
    total_runs: usize,
    dir: &Path,
    progress: &dyn Fn(usize),
) -> Result<SlurmOutput, SlurmRunError> {
    let io = |p: &Path| {
        let path = p.display().to_string();
        move |source| SlurmRunError::Io { path: path.clone(), source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let request = dir.join("request.json");
    std::fs::write(&request, request_json).map_err(io(&request))?;
    let n = exec.shards.clamp(1, total_runs.max(1));
    let options = SlurmOptions {
        shards: n,
        partition: exec.partition.clone(),
        time: exec.time.clone(),
        cpus_per_task: exec.cpus_per_task,
        workdir: Some(dir.to_path_buf()),
        binary: None,
    };
    let job_sh = dir.join("job.sh");
    std::fs::write(&job_sh, script(&request, total_runs, &options)?).map_err(io(&job_sh))?;
    let array = run(Command::new("sbatch").arg("--parsable").arg(&job_sh))?;
    let array = array.trim().split(';').next().unwrap_or("").to_owned();
    let start = Instant::now();
    let merged = dir.join("merged.json");
    loop {
        let done: usize = (0..n)
            .filter(|i| dir.join(format!("shard-{i}.json")).is_file())
            .map(|i| shard_range(total_runs, i, n).len())
            .sum();
        progress(done);
        if merged.is_file() {
            let result_json = std::fs::read_to_string(&merged).map_err(io(&merged))?;
            return Ok(SlurmOutput { result_json, recording: dir.join("merged.rrd"), array_job: array });
        }
        if let Some(state) = job_states(&array).into_iter().find(|s| failed(s)) {
            return Err(SlurmRunError::Failed { job: array.clone(), state, log: log_tail(dir, ".out") });
        }
        let merge_job = std::fs::read_to_string(dir.join("merge.jobid")).unwrap_or_default().trim().to_owned();
        if !merge_job.is_empty()
            && let Some(state) = job_states(&merge_job).into_iter().find(|s| failed(s))
        {
            return Err(SlurmRunError::Failed { job: merge_job, state, log: log_tail(dir, "-merge.out") });
        }
        if start.elapsed() > exec.timeout {
            let _ = Command::new("scancel").arg(&array).status();
            if !merge_job.is_empty() {
                let _ = Command::new("scancel").arg(&merge_job).status();
            }
            return Err(SlurmRunError::TimedOut { job: array, secs: exec.timeout.as_secs() });
        }
        std::thread::sleep(exec.poll);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(shards: usize) -> SlurmOptions {
        SlurmOptions {
            shards,
            partition: Some("debug".into()),
            time: Some("00:10:00".into()),
            cpus_per_task: Some(2),
            workdir: Some("/scratch/run1".into()),
            binary: Some("/opt/ftsmc-studio".into()),
        }
    }

    #[test]
    fn the_script_is_an_array_of_n_shards_and_a_dependent_merge() {
        let s = script(Path::new("/data/mc.json"), 10, &opts(3)).expect("script");
        assert!(s.starts_with("#!/bin/bash\n"));
        for line in [
            "#SBATCH --array=0-2",
            "#SBATCH --partition=debug",
            "#SBATCH --time=00:10:00",
            "#SBATCH --cpus-per-task=2",
            "cd '/scratch/run1'",
            "'/opt/ftsmc-studio' simulate '/data/mc.json' --shard \"$I/3\" --out \"shard-$I.rrd\" > \"shard-$I.json.part\"",
        ] {
            assert!(s.lines().any(|l| l == line), "missing {line:?} in\n{s}");
        }
        let merge = s.lines().find(|l| l.contains("--dependency=")).expect("the merge submission");
        assert!(merge.contains("--dependency=\"afterok:${SLURM_ARRAY_JOB_ID}\""), "{merge}");
        assert!(
            merge.contains("merge shard-0.json shard-1.json shard-2.json --rrd shard-0.rrd shard-1.rrd shard-2.rrd"),
            "{merge}"
        );
        // 10 runs in 3 shards: 4, 3, 3.
        assert!(s.contains("as 3 shards of 4 or 3 runs"), "{s}");
    }

    #[test]
    fn bad_options_are_refused_with_what_to_write() {
        let e = script(Path::new("/r.json"), 2, &opts(3)).expect_err("3 shards of 2 runs").to_string();
        assert!(e.contains("1 to 2 shards"), "{e}");
        let mut o = opts(2);
        o.time = Some("ten minutes".into());
        assert!(script(Path::new("/r.json"), 4, &o).expect_err("time").to_string().contains("HH:MM:SS"));
        let mut o = opts(2);
        o.partition = Some("a b\n#SBATCH".into());
        assert!(script(Path::new("/r.json"), 4, &o).expect_err("partition").to_string().contains("partition"));
        let mut o = opts(2);
        o.workdir = Some("/scratch/run 1".into());
        assert!(script(Path::new("/r.json"), 4, &o).expect_err("workdir").to_string().contains("without spaces"));
    }

    #[test]
    fn shell_quote_survives_single_quotes() {
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }
}
