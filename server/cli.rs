//! The studio's command-line subcommands that live in the library (SPEC §8).
//!
//! `ftsmc-studio simulate FILE.json [--shard I/N] [--out runs.rrd]` ([`simulate`]): design + batched
//! closed-loop simulation ([`crate::sim`]), the Rerun recording with `--out`
//! ([`crate::record`]); the result JSON (pretty) on stdout, nothing else there. A progress
//! bar goes to stderr when stderr is a terminal. Exit codes: 0 done (even if some runs
//! diverged — the JSON says so), 1 bad input or I/O error, 2 controller `ftsmc` on a design
//! that is not valid (the failed conditions are listed on stderr). With `--shard I/N` only
//! shard I's runs are run and the JSON carries the shard header ([`crate::shard`]).
//!
//! `ftsmc-studio merge SHARD.json… [--rrd SHARD.rrd… --out merged.rrd]` ([`merge`]): the
//! result of the whole batch from its shards, on stdout as `simulate` prints it; exit 1 with
//! one `error:` line when the shards are not one batch's complete set.
//!
//! `ftsmc-studio slurm FILE.json --shards N […]` ([`slurm`]): the sbatch script of the batch
//! as a job array plus its dependent merge ([`crate::slurm`]).
//!
//! The other subcommands are in `server/main.rs`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

use crate::shard::{ShardHeader, ShardOutcome, ShardSpec};
use crate::sim::{SimError, SimulateRequest, SimulateRequestDto, prepare};

/// Run `simulate` (shard `shard` only, if given); `Err` is a message for stderr (exit 1).
pub fn simulate(file: &Path, out: Option<&Path>, shard: Option<ShardSpec>) -> Result<ExitCode, String> {
    let dto: SimulateRequestDto = crate::request::read_json_file(file)?;
    let sha = match shard {
        Some(_) => Some(crate::shard::request_sha256(&dto).map_err(|e| format!("cannot hash the request: {e}"))?),
        None => None,
    };
    let req = SimulateRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    let range = match shard {
        Some(s) => Some(s.runs(req.simulation.total_runs()).map_err(|e| format!("{}: {e}", file.display()))?),
        None => None,
    };
    if let Some(path) = out {
        // Fail before the (possibly long) batch if the recording cannot be written there.
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or_else(|| Path::new("."));
        if !dir.is_dir() {
            return Err(format!("--out {}: the directory {} does not exist", path.display(), dir.display()));
        }
    }
    let prepared = match prepare(&req) {
        Ok(p) => p,
        Err(SimError::InvalidDesign { reasons }) => {
            eprintln!("error: controller ftsmc needs a valid design; the design is NOT valid:");
            for r in &reasons {
                eprintln!("  - {}: {}", r.id, r.detail);
            }
            eprintln!("set simulation.allow_invalid_design = true to run it anyway, or use controller \"none\"");
            return Ok(ExitCode::from(2));
        }
        Err(e) => return Err(e.to_string()),
    };
    let range = range.unwrap_or(0..prepared.total_runs());
    let total = range.len();
    let bar = (std::io::stderr().is_terminal() && total > 1).then(|| {
        let b = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed_precise} (eta {eta})") {
            b.set_style(style);
        }
        b
    });
    let mut outcome = prepared.run_runs(range, &|_| {
        if let Some(b) = &bar {
            b.inc(1);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let header = match (shard, sha) {
        (Some(s), Some(sha)) => Some(ShardHeader {
            index: s.index,
            count: s.count,
            request_sha256: sha,
            total_runs: prepared.total_runs(),
            studio_version: crate::shard::STUDIO_VERSION.to_owned(),
            non_finite_runs: outcome
                .batch
                .runs
                .iter()
                .filter(|r| crate::sim::summary::has_non_finite_summary_input(*r))
                .map(|r| r.index)
                .collect(),
        }),
        _ => None,
    };
    if let Some(path) = out {
        let id = header.as_ref().map(ShardHeader::recording_id);
        crate::record::write_rrd_as(path, &outcome, id.as_deref())
            .map_err(|e| format!("cannot write the recording: {e}"))?;
        outcome.recording = Some(path.display().to_string());
    }
    let s = match &header {
        Some(h) => serde_json::to_string_pretty(&ShardOutcome { shard: h, outcome: &outcome }),
        None => serde_json::to_string_pretty(&outcome),
    }
    .map_err(|e| format!("cannot serialise the result: {e}"))?;
    println!("{s}");
    for w in &outcome.warnings {
        eprintln!("warning: {w}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Run `merge`: the whole batch's result from its shard results on stdout; with `rrd`, the
/// merged recording at `out` first. `Err` is a message for stderr (exit 1).
pub fn merge(files: &[PathBuf], rrd: &[PathBuf], out: Option<&Path>) -> Result<ExitCode, String> {
    let recordings = match (rrd.is_empty(), out) {
        (true, None) => None,
        (false, Some(out)) => {
            let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or_else(|| Path::new("."));
            if !dir.is_dir() {
                return Err(format!("--out {}: the directory {} does not exist", out.display(), dir.display()));
            }
            Some((rrd, out))
        }
        (false, None) => return Err("--rrd needs --out MERGED.rrd: where to write the merged recording".into()),
        (true, Some(_)) => {
            return Err("--out needs --rrd SHARD.rrd…: the shard recordings to merge (one per shard)".into());
        }
    };
    let stdout = std::io::stdout();
    let mut w = std::io::BufWriter::with_capacity(1 << 20, stdout.lock());
    let report = crate::shard::merge(files, recordings, &mut w).map_err(|e| e.to_string())?;
    drop(w);
    if !report.non_finite_runs.is_empty() {
        eprintln!(
            "warning: runs {:?} have a NaN or infinite metric; JSON carries it as null, so the merged summary of that metric may differ from a one-machine run",
            report.non_finite_runs
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Run `slurm`: the sbatch script for the batch in `file` ([`crate::slurm`]), to stdout or
/// `out`. `Err` is a message for stderr (exit 1).
pub fn slurm(file: &Path, options: &crate::slurm::SlurmOptions, out: Option<&Path>) -> Result<ExitCode, String> {
    let dto: SimulateRequestDto = crate::request::read_json_file(file)?;
    let req = SimulateRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    let script = crate::slurm::script(file, req.simulation.total_runs(), options).map_err(|e| e.to_string())?;
    match out {
        Some(path) => std::fs::write(path, script).map_err(|e| format!("writing {}: {e}", path.display()))?,
        None => print!("{script}"),
    }
    Ok(ExitCode::SUCCESS)
}
