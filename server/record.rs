//! Rerun recordings of a simulation batch (SPEC §8): one `.rrd` per batch, written with the
//! `rerun` crate (0.36, feature `sdk` only). Open it with a 0.36 viewer
//! (`pip install rerun-sdk==0.36.3`, then `rerun runs.rrd`).
//!
//! Timeline `time` (a duration, seconds). Every run that kept full traces
//! (`simulation.record_runs`, sampled every `simulation.record_every` steps) is under
//! `/runs/{i}`, i its index in the result's `runs`:
//!
//! | entity path | archetype | content |
//! |---|---|---|
//! | `/design` | TextDocument (markdown, static) | the design summary: case, validity and failed conditions, gains, λ, k, the reaching-time bound |
//! | `/summary` | TextDocument (markdown, static) | the batch summary (min/median/max of each metric) |
//! | `/runs/{i}/info` | TextDocument (markdown, static) | scenario, seed, metrics of run i |
//! | `/runs/{i}/x` | Scalars, n per time (series `x1…xn`) | plant state x |
//! | `/runs/{i}/y` | Scalars, p | output y = C x |
//! | `/runs/{i}/sigma` | Scalars, m | sliding variable σ = F y |
//! | `/runs/{i}/u` | Scalars, m | control u |
//! | `/runs/{i}/z_hat` | Scalars, n − m | observer state ẑ |
//! | `/runs/{i}/e` | Scalars, n − m | observer error e = ẑ − W^g x |
//! | `/runs/{i}/error/norm_e` | Scalars, 1 | ‖e‖ — shares the plot `/runs/{i}/error` with η |
//! | `/runs/{i}/error/eta` | Scalars, 1 | η, the bound of Lemma 4/5 |
//! | `/runs/{i}/delay` | Scalars, 1 | d(t) |
//!
//! Signals that do not exist for a run (no design: σ, ẑ, e, η) are omitted. The series names
//! are logged once as static `SeriesLines`. All data is sent column-wise with
//! `send_columns` and `TimeColumn::new_duration_secs`, so no thread-local time is involved.
//!
//! [`write_rrd`] writes to a temporary file in the target's directory and renames it, so a
//! reader never sees a half-written recording.
//!
//! A shard's recording (`simulate --shard I/N --out`, [`write_rrd_as`]) is the same recording
//! of the shard's recorded runs, with the recording id `{request_sha256}.shard-{I}-of-{N}`
//! ([`recording_id_of`] reads it back). [`merge_rrd`] turns the N shard recordings into the
//! batch's recording by forwarding their chunks as they are decoded, with the merged batch's
//! `/summary` ([`summary_markdown_of`]) instead of the shards' own.

use std::io::Write;
use std::path::Path;

use rerun::{RecordingStream, RecordingStreamBuilder, Scalars, SeriesLines, TextDocument, TimeColumn};

use crate::sim::trace::FlatRows;
use crate::sim::{RecordedRun, RunResult, SimulationOutcome, Summary};

/// The application id of every recording.
pub const APP_ID: &str = "ftsmc-studio";
/// The timeline name.
pub const TIMELINE: &str = "time";

/// A recording could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The rerun SDK failed.
    #[error("rerun: {0}")]
    Rerun(String),
    /// The file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path involved.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

fn rr<E: std::fmt::Display>(e: E) -> RecordError {
    RecordError::Rerun(e.to_string())
}

/// The whole recording of a batch as `.rrd` bytes (built in memory).
pub fn rrd_bytes(outcome: &SimulationOutcome) -> Result<Vec<u8>, RecordError> {
    rrd_bytes_as(outcome, None)
}

/// [`rrd_bytes`] with the given recording id (a shard's, [`crate::shard::ShardHeader::recording_id`];
/// random when `None`).
pub fn rrd_bytes_as(outcome: &SimulationOutcome, recording_id: Option<&str>) -> Result<Vec<u8>, RecordError> {
    let mut builder = RecordingStreamBuilder::new(APP_ID).enabled(true);
    if let Some(id) = recording_id {
        builder = builder.recording_id(id);
    }
    let (rec, storage) = builder.memory().map_err(rr)?;
    log_outcome(&rec, outcome)?;
    rec.flush_blocking().map_err(rr)?;
    let bytes = storage.drain_as_bytes().map_err(rr)?;
    drop(rec);
    Ok(bytes)
}

/// Write the recording to `path` (temporary file in the same directory, then rename).
pub fn write_rrd(path: &Path, outcome: &SimulationOutcome) -> Result<(), RecordError> {
    write_rrd_as(path, outcome, None)
}

/// [`write_rrd`] with the given recording id (random when `None`).
pub fn write_rrd_as(path: &Path, outcome: &SimulationOutcome, recording_id: Option<&str>) -> Result<(), RecordError> {
    let bytes = rrd_bytes_as(outcome, recording_id)?;
    let tmp = tmp_beside(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(&bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn io(p: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io { path: p.display().to_string(), source }
}

/// A temporary file name in `path`'s directory (renamed onto `path` when complete).
fn tmp_beside(path: &Path) -> std::path::PathBuf {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "runs.rrd".into());
    dir.join(format!(".{name}.{}.tmp", std::process::id()))
}

fn open_rrd(
    path: &Path,
) -> Result<impl Iterator<Item = Result<rerun::log::LogMsg, impl std::fmt::Display>>, RecordError> {
    let file = std::fs::File::open(path).map_err(io(path))?;
    Ok(rerun::external::re_log_encoding::DecoderApp::decode_lazy(std::io::BufReader::new(file)))
}

/// The recording id of the `.rrd` at `path` (its first recording's store info).
pub fn recording_id_of(path: &Path) -> Result<String, RecordError> {
    for msg in open_rrd(path)? {
        let msg = msg.map_err(|e| RecordError::Rerun(format!("{}: {e}", path.display())))?;
        if let rerun::log::LogMsg::SetStoreInfo(info) = &msg {
            if info.info.store_id.is_recording() {
                return Ok(info.info.store_id.recording_id().as_str().to_owned());
            }
        }
    }
    Err(RecordError::Rerun(format!("{}: no recording in the file", path.display())))
}

/// Merge shard recordings (`shards`, in shard order) into one recording at `out` with
/// recording id `recording_id`: every chunk of every shard's recording is forwarded as it is
/// decoded (one chunk in memory at a time, plus the SDK's batcher), except each shard's
/// `/summary` (replaced by `summary_markdown`, the merged batch's), the `/design` of every
/// shard but the first (the same document), and the shards' own recording properties.
/// Written to a temporary file beside `out`, then renamed.
pub fn merge_rrd(
    shards: &[std::path::PathBuf],
    summary_markdown: &str,
    recording_id: &str,
    out: &Path,
) -> Result<(), RecordError> {
    let tmp = tmp_beside(out);
    let result = (|| {
        let rec = RecordingStreamBuilder::new(APP_ID).recording_id(recording_id).save(&tmp).map_err(rr)?;
        rec.log_static("summary", &TextDocument::from_markdown(summary_markdown)).map_err(rr)?;
        for (k, path) in shards.iter().enumerate() {
            for msg in open_rrd(path)? {
                let msg = msg.map_err(|e| RecordError::Rerun(format!("{}: {e}", path.display())))?;
                let rerun::log::LogMsg::ArrowMsg(store, arrow) = &msg else { continue };
                if !store.is_recording() {
                    continue;
                }
                let chunk = rerun::log::Chunk::from_arrow_msg(arrow).map_err(rr)?;
                let entity = chunk.entity_path();
                if entity.is_reserved() || *entity == "summary".into() || (k > 0 && *entity == "design".into()) {
                    continue;
                }
                rec.send_chunk(chunk);
            }
        }
        rec.flush_blocking().map_err(rr)?;
        drop(rec);
        let f = std::fs::File::open(&tmp).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, out).map_err(io(out))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn log_outcome(rec: &RecordingStream, outcome: &SimulationOutcome) -> Result<(), RecordError> {
    rec.log_static("design", &TextDocument::from_markdown(design_markdown(outcome))).map_err(rr)?;
    rec.log_static("summary", &TextDocument::from_markdown(summary_markdown(outcome))).map_err(rr)?;
    for r in &outcome.recorded {
        let run = outcome.batch.runs.iter().find(|x| x.index == r.index);
        log_run(rec, r, run)?;
    }
    Ok(())
}

fn series(
    rec: &RecordingStream,
    path: &str,
    times: &[f64],
    rows: &FlatRows,
    names: &[String],
) -> Result<(), RecordError> {
    if rows.width == 0 || rows.rows() == 0 {
        return Ok(());
    }
    rec.log_static(path, &SeriesLines::new().with_names(names.iter().cloned())).map_err(rr)?;
    let t = TimeColumn::new_duration_secs(TIMELINE, times[..rows.rows()].iter().copied());
    let cols =
        Scalars::new(rows.data.iter().copied()).columns(std::iter::repeat_n(rows.width, rows.rows())).map_err(rr)?;
    rec.send_columns(path, [t], cols).map_err(rr)
}

fn scalar(rec: &RecordingStream, path: &str, times: &[f64], v: &[f64], name: &str) -> Result<(), RecordError> {
    let rows = FlatRows { width: 1, data: v.to_vec() };
    series(rec, path, times, &rows, &[name.to_owned()])
}

fn names(prefix: &str, k: usize) -> Vec<String> {
    (1..=k).map(|i| format!("{prefix}{i}")).collect()
}

fn log_run(rec: &RecordingStream, r: &RecordedRun, run: Option<&RunResult>) -> Result<(), RecordError> {
    let base = format!("runs/{}", r.index);
    if let Some(run) = run {
        rec.log_static(format!("{base}/info"), &TextDocument::from_markdown(run_markdown(run))).map_err(rr)?;
    }
    let t = &r.t;
    series(rec, &format!("{base}/x"), t, &r.x, &names("x", r.x.width))?;
    series(rec, &format!("{base}/y"), t, &r.y, &names("y", r.y.width))?;
    series(rec, &format!("{base}/sigma"), t, &r.sigma, &names("σ", r.sigma.width))?;
    series(rec, &format!("{base}/u"), t, &r.u, &names("u", r.u.width))?;
    series(rec, &format!("{base}/z_hat"), t, &r.z_hat, &names("ẑ", r.z_hat.width))?;
    series(rec, &format!("{base}/e"), t, &r.e, &names("e", r.e.width))?;
    if r.sigma.width > 0 {
        scalar(rec, &format!("{base}/error/norm_e"), t, &r.e_norm, "‖e‖")?;
        scalar(rec, &format!("{base}/error/eta"), t, &r.eta, "η")?;
    }
    scalar(rec, &format!("{base}/delay"), t, &r.delay, "d(t)")?;
    Ok(())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |x| format!("{x:.4}"))
}

fn design_markdown(o: &SimulationOutcome) -> String {
    let mut s = String::from("# Design\n\n");
    let Some(d) = &o.design else {
        s.push_str("No design could be computed (controller `none`).\n");
        return s;
    };
    if let Some(name) = &d.name {
        s.push_str(&format!("**{name}**\n\n"));
    }
    let c = &d.controller;
    s.push_str(&format!(
        "- dimensions: n = {}, m = {}, p = {}\n- case: {:?}\n- valid: **{}**\n- gains: k1 = {:.4}, k2 = {:.4}, k3 = {:.4}, k4 = {:.4}, α = {}\n- reaching-time bound: ‖σ(0)‖/α = {:.4}·‖σ(0)‖ s\n",
        d.dims.n, d.dims.m, d.dims.p, c.case, d.valid, c.k1, c.k2, c.k3, c.k4, c.alpha, 1.0 / c.alpha
    ));
    if let Some(e) = c.eta {
        s.push_str(&format!("- observer bound: λ = {:.4e}, k = {:.4}, η(0) = {:.4}\n", e.lambda, e.k, e.eta0));
    }
    if !d.reasons.is_empty() {
        s.push_str("\n## Failed conditions\n\n");
        for r in &d.reasons {
            s.push_str(&format!("- `{}`: {}\n", r.id, r.detail));
        }
    }
    if !d.warnings.is_empty() {
        s.push_str("\n## Warnings\n\n");
        for w in &d.warnings {
            s.push_str(&format!("- {w}\n"));
        }
    }
    s
}

fn summary_markdown(o: &SimulationOutcome) -> String {
    summary_markdown_of(&o.batch.summary, o.settings.step, o.settings.steps, o.settings.end_time, &o.warnings)
}

/// The `/summary` document of a batch: its summary, step h (s), steps, end time (s) and
/// warnings (the same text for one machine and for a merge of shards).
pub fn summary_markdown_of(
    sm: &Summary,
    step_secs: f64,
    steps: u64,
    end_time_secs: f64,
    warnings: &[String],
) -> String {
    let mut s = format!(
        "# Batch\n\n- runs: {}\n- diverged: {}\n- outside theory: {}\n- reached the band: {:.1} %\n- within ‖σ(0)‖/α: {}\n- step h = {} s, {} steps, T = {} s\n\n| metric | min | median | max | runs |\n|---|---|---|---|---|\n",
        sm.runs,
        sm.diverged,
        sm.outside_theory,
        100.0 * sm.reached_fraction,
        sm.reached_within_bound_fraction.map_or_else(|| "—".into(), |f| format!("{:.1} %", 100.0 * f)),
        step_secs,
        steps,
        end_time_secs
    );
    for (k, v) in &sm.metrics {
        s.push_str(&format!("| {k} | {:.4e} | {:.4e} | {:.4e} | {} |\n", v.min, v.median, v.max, v.count));
    }
    for w in warnings {
        s.push_str(&format!("\n> {w}\n"));
    }
    s
}

fn run_markdown(r: &RunResult) -> String {
    let m = &r.metrics;
    let sc = &r.scenario.scenario;
    format!(
        "# Run {}\n\n- scenario {}{}: Σ {:?}, Σd {:?}, ζ {:?}, seed {}, stream {}\n- diverged: {}{}\n- outside theory: {}\n\n| metric | value | compare |\n|---|---|---|\n| reaching time | {} | ‖σ(0)‖/α = {} (+{:.1e}) |\n| max ‖e‖/η | {} | 1 |\n| max ‖e_d‖/‖e‖ | {} | β = {} |\n| max ‖z_d‖/‖z‖ | {} | ε = {} |\n| max ‖z‖ | {} | γ = {} |\n| ‖x(T)‖ | {:.4e} | |\n| ∫‖u‖² | {:.4e} | |\n| chattering | {:.4e} | |\n| max ‖Σ‖, ‖Σd‖ | {:.4}, {:.4} | 1 |\n| max ‖ζ‖/bound | {:.4} | 1 |\n",
        r.index,
        r.scenario.index,
        sc.name.as_ref().map_or_else(String::new, |n| format!(" ({n})")),
        sc.uncertainty,
        sc.delayed_uncertainty,
        sc.disturbance,
        sc.seed,
        r.scenario.stream,
        r.diverged,
        r.diverged_at.map_or_else(String::new, |t| format!(" at t = {t}")),
        if r.outside_theory { r.outside_theory_reasons.join("; ") } else { "no".into() },
        fmt_opt(m.reaching_time),
        fmt_opt(m.reaching_time_bound),
        m.reaching_allowance,
        fmt_opt(m.max_e_over_eta),
        fmt_opt(m.razumikhin.max_ed_over_e),
        m.razumikhin.beta,
        fmt_opt(m.razumikhin.max_zd_over_z),
        m.razumikhin.epsilon,
        fmt_opt(m.max_z_norm),
        m.gamma,
        m.final_x_norm,
        m.control_energy,
        m.chattering_index,
        m.max_uncertainty_norm,
        m.max_delayed_uncertainty_norm,
        m.max_disturbance_ratio,
    )
}
