//! The studio's command-line subcommands that live in the library (SPEC §8).
//!
//! `ftsmc-studio simulate FILE.json [--out runs.rrd]` ([`simulate`]): design + batched
//! closed-loop simulation ([`crate::sim`]), the Rerun recording with `--out`
//! ([`crate::record`]); the result JSON (pretty) on stdout, nothing else there. A progress
//! bar goes to stderr when stderr is a terminal. Exit codes: 0 done (even if some runs
//! diverged — the JSON says so), 1 bad input or I/O error, 2 controller `ftsmc` on a design
//! that is not valid (the failed conditions are listed on stderr). The other subcommands are
//! in `server/main.rs`.

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

use crate::sim::{SimError, SimulateRequest, SimulateRequestDto, prepare};

/// Run `simulate`; `Err` is a message for stderr (exit 1).
pub fn simulate(file: &Path, out: Option<&Path>) -> Result<ExitCode, String> {
    let dto: SimulateRequestDto = crate::request::read_json_file(file)?;
    let req = SimulateRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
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
    let total = prepared.total_runs();
    let bar = (std::io::stderr().is_terminal() && total > 1).then(|| {
        let b = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed_precise} (eta {eta})") {
            b.set_style(style);
        }
        b
    });
    let mut outcome = prepared.run(&|_| {
        if let Some(b) = &bar {
            b.inc(1);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if let Some(path) = out {
        crate::record::write_rrd(path, &outcome).map_err(|e| format!("cannot write the recording: {e}"))?;
        outcome.recording = Some(path.display().to_string());
    }
    let s = serde_json::to_string_pretty(&outcome).map_err(|e| format!("cannot serialise the result: {e}"))?;
    println!("{s}");
    for w in &outcome.warnings {
        eprintln!("warning: {w}");
    }
    Ok(ExitCode::SUCCESS)
}
