//! `ftsmc-studio`: the command-line entry point.
//!
//! - no arguments: serve the studio on 127.0.0.1:8080 with the built-in examples;
//! - `design FILE.json`: print the design result as pretty JSON (exit 1 if the input is
//!   invalid, 2 if the design is computed but not valid);
//! - `simulate FILE.json [--shard I/N] [--out runs.rrd]`: design + batched closed-loop
//!   simulation (of shard I of N only, with `--shard`);
//! - `merge SHARD.json… [--rrd SHARD.rrd… --out merged.rrd]`: the whole batch's result from
//!   its shards;
//! - `slurm FILE.json --shards N [...]`: the sbatch script of the batch as a job array;
//! - `delay FILE.json`: the delay chart of x' = A x + Ad x(t − d(t)) (exact map beside every
//!   criterion's certified intervals) as pretty JSON;
//! - `serve --addr ADDR --data-dir DIR`: the HTTP studio.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use ftsmc_studio::design::design;
use ftsmc_studio::request::{DesignRequest, DesignRequestDto, read_json_file};

#[derive(Parser)]
#[command(
    name = "ftsmc-studio",
    version,
    about = "Finite-time sliding-mode controller design studio (Tsai & Nguyen, reduced-order observer, time delay)"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Compute a design from a JSON request and print the result as pretty JSON.
    Design {
        /// The design request (JSON).
        file: PathBuf,
    },
    /// The Pareto set of output surfaces for a design request (observer rate, damping of the
    /// sliding motion, ‖F‖), each candidate designed in full, as pretty JSON.
    Surfaces {
        /// The design request (JSON); its surface section is replaced by each candidate's F.
        file: PathBuf,
    },
    /// Every LMI of a design as a stand-alone script a reviewer can re-run: `cvxpy` (Python:
    /// numpy, CVXPY, Clarabel) or `yalmip` (MATLAB/Octave). The script is written to stdout
    /// (or `--out`); its last output line is JSON {criterion: {feasible, margin}}.
    Export {
        /// `cvxpy` or `yalmip`.
        #[arg(value_enum)]
        format: ExportFormat,
        /// The design request (JSON).
        file: PathBuf,
        /// Write the script here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Delay analysis of x' = A x + Ad x(t − d(t)): the exact stability map (constant delay)
    /// and every criterion's certified intervals, as pretty JSON.
    Delay {
        /// `{A, Ad, tau_d, d_cap, tol_secs}` (JSON).
        file: PathBuf,
    },
    // [sim] simulate subcommand
    /// Design, then run the batched delayed closed-loop simulation; result JSON on stdout.
    Simulate {
        /// The request: a design request plus a `simulation` section (JSON).
        file: PathBuf,
        /// Write the batch's Rerun recording here (.rrd; open with a rerun 0.36 viewer).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run only shard I of N (0 ≤ I < N): the batch's runs split into N contiguous,
        /// balanced parts, the first T mod N one run longer; the JSON gets a `shard` header
        /// for `merge`.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
    },
    /// Merge the results of `simulate --shard I/N` (every I once, any order) into the whole
    /// batch's result JSON on stdout, identical to a one-machine `simulate`.
    Merge {
        /// The shard results (JSON).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The shard recordings (one per shard, any order) to merge into `--out`.
        #[arg(long, num_args = 1.., value_name = "SHARD.rrd")]
        rrd: Vec<PathBuf>,
        /// Where to write the merged recording (with `--rrd`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the sbatch script that runs the batch as a Slurm job array of N shards and then
    /// submits their merge (`--dependency=afterok`). Submit it with `sbatch SCRIPT`.
    Slurm {
        /// The simulate request (JSON).
        file: PathBuf,
        /// Number of shards (array tasks), 1 ≤ N ≤ the batch's runs.
        #[arg(long)]
        shards: usize,
        /// Slurm partition.
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per task, HH:MM:SS.
        #[arg(long)]
        time: Option<String>,
        /// CPUs per task (also the threads of each shard).
        #[arg(long)]
        cpus_per_task: Option<u32>,
        /// Directory of the shards, logs and merged result (default: the current one).
        #[arg(long)]
        workdir: Option<PathBuf>,
        /// The ftsmc-studio binary the tasks run (default: this one).
        #[arg(long)]
        binary: Option<PathBuf>,
        /// Write the script here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    // [api] serve subcommand
    /// Serve the studio (web page + HTTP API).
    Serve {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: std::net::SocketAddr,
        /// Data directory (recordings are kept in DIR/recordings).
        #[arg(long, default_value = "data")]
        data_dir: PathBuf,
        /// Directory of the web page (default: web/ of the source tree).
        #[arg(long)]
        web_dir: Option<PathBuf>,
        /// Largest request body in bytes.
        #[arg(long)]
        max_body_bytes: Option<usize>,
        /// Largest plant order n.
        #[arg(long)]
        max_n: Option<usize>,
        /// Most runs in one job.
        #[arg(long)]
        max_job_runs: Option<usize>,
        /// Most integration steps (runs × horizon/step) in one job.
        #[arg(long)]
        max_job_steps: Option<u64>,
        /// Request time limit in seconds.
        #[arg(long)]
        request_timeout_secs: Option<u64>,
        /// CPU-heavy computations at once (default: the number of cores).
        #[arg(long)]
        cpu_slots: Option<usize>,
        /// Entries of the response cache of /api/design, /api/surfaces, /api/lmi, /api/delay (default 256;
        /// 0 turns it off, e.g. to measure uncached speed).
        #[arg(long)]
        cache_entries: Option<usize>,
        /// The full-access token, from FILE (no group or world permissions; ≥ 32 printable
        /// characters). Required on loopback only if given; generated when a non-loopback
        /// address is bound without one.
        #[arg(long, value_name = "FILE")]
        token_file: Option<PathBuf>,
        /// The read-only token (view results, recordings and history), from FILE; generated
        /// beside the full token otherwise.
        #[arg(long, value_name = "FILE")]
        read_token_file: Option<PathBuf>,
        /// Serve a non-loopback address without any token (loudly warned at start and in
        /// /api/health).
        #[arg(long)]
        allow_anonymous: bool,
        /// Where `POST /api/jobs` runs a batch: `local` (this machine) or `slurm` (a job array
        /// submitted with sbatch from DATA_DIR/slurm/JOB, merged on the cluster).
        #[arg(long, value_enum, default_value = "local")]
        executor: ExecutorKind,
        /// With `--executor slurm`: shards per job (fewer for smaller batches).
        #[arg(long, default_value_t = 4)]
        slurm_shards: usize,
        /// With `--executor slurm`: the partition.
        #[arg(long)]
        slurm_partition: Option<String>,
        /// With `--executor slurm`: the time limit per task, HH:MM:SS.
        #[arg(long)]
        slurm_time: Option<String>,
        /// With `--executor slurm`: CPUs per task.
        #[arg(long)]
        slurm_cpus_per_task: Option<u32>,
        /// With `--executor slurm`: fail a job that has not come back from the cluster after
        /// this many seconds (default one day).
        #[arg(long, default_value_t = 86_400)]
        slurm_timeout_secs: u64,
    },
}

fn print_json<T: serde::Serialize>(value: &T) -> Result<(), String> {
    let s = serde_json::to_string_pretty(value).map_err(|e| format!("cannot serialise the result: {e}"))?;
    println!("{s}");
    Ok(())
}

fn run_delay(file: &PathBuf) -> Result<ExitCode, String> {
    use ftsmc_studio::delay::{DelayRequest, DelayRequestDto, delay_chart};
    let dto: DelayRequestDto = read_json_file(file)?;
    let req = DelayRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    print_json(&delay_chart(&req.a, &req.ad, None, &req.spec))?;
    Ok(ExitCode::SUCCESS)
}

fn run_surfaces(file: &PathBuf) -> Result<ExitCode, String> {
    let dto: DesignRequestDto = read_json_file(file)?;
    let req = DesignRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    let set = ftsmc_studio::surfaces::surfaces(&req).map_err(|e| format!("{}: {e}", e.field()))?;
    print_json(&set)?;
    Ok(ExitCode::SUCCESS)
}

fn run_design(file: &PathBuf) -> Result<ExitCode, String> {
    let dto: DesignRequestDto = read_json_file(file)?;
    let req = DesignRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    let report = match design(&req) {
        Ok(report) => report,
        Err(e) => {
            // The input was readable: print what was computed (the assumption checks) before
            // failing, so the user sees every margin, not only the first blocker.
            let computed = serde_json::json!({
                "error": {"field": e.field(), "message": e.to_string()},
                "assumptions": ftsmc_studio::assumptions::check(&req.plant),
            });
            print_json(&computed)?;
            return Err(format!("design failed: {e}"));
        }
    };
    print_json(&report)?;
    if report.valid {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("the design is NOT valid:");
        for r in &report.reasons {
            eprintln!("  - {}: {}", r.id, r.detail);
        }
        Ok(ExitCode::from(2))
    }
}

/// `serve --executor`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExecutorKind {
    /// This machine.
    Local,
    /// A Slurm cluster reached with sbatch / scontrol on this host.
    Slurm,
}

/// The `export` formats.
#[derive(Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    /// Python: numpy + CVXPY + Clarabel.
    Cvxpy,
    /// MATLAB / Octave: YALMIP.
    Yalmip,
}

fn run_export(format: ExportFormat, file: &PathBuf, out: Option<&std::path::Path>) -> Result<ExitCode, String> {
    use ftsmc_studio::export;
    let format = match format {
        ExportFormat::Cvxpy => export::Format::Cvxpy,
        ExportFormat::Yalmip => export::Format::Yalmip,
    };
    let dto: DesignRequestDto = read_json_file(file)?;
    let request = serde_json::to_string_pretty(&dto).map_err(|e| format!("serialising the request: {e}"))?;
    let req = DesignRequest::try_from(dto).map_err(|e| format!("{}: {e}", file.display()))?;
    let report = design(&req).map_err(|e| format!("design failed ({}): {e}", e.field()))?;
    let text = export::script(format, &export::collect(&report, &req.lmi), &request);
    match out {
        Some(path) => std::fs::write(path, text).map_err(|e| format!("writing {}: {e}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// mimalloc instead of glibc's allocator (Cargo.toml says why).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Before anything uses rayon: one pinned worker per CPU (`ftsmc_studio::pool`).
    let _pool = ftsmc_studio::pool::init_global_pool();
    let result = match cli.command {
        Some(Command::Design { file }) => run_design(&file),
        Some(Command::Export { format, file, out }) => run_export(format, &file, out.as_deref()),
        Some(Command::Delay { file }) => run_delay(&file),
        Some(Command::Surfaces { file }) => run_surfaces(&file),
        // [sim] simulate dispatch
        Some(Command::Simulate { file, out, shard }) => {
            // Parsed here rather than by clap, so a bad I/N exits 1 (bad input) like every
            // other bad input of `simulate`, not 2 (which means an invalid design).
            match shard.as_deref().map(str::parse::<ftsmc_studio::shard::ShardSpec>).transpose() {
                Ok(shard) => ftsmc_studio::cli::simulate(&file, out.as_deref(), shard),
                Err(e) => Err(e.to_string()),
            }
        }
        Some(Command::Merge { files, rrd, out }) => ftsmc_studio::cli::merge(&files, &rrd, out.as_deref()),
        Some(Command::Slurm { file, shards, partition, time, cpus_per_task, workdir, binary, out }) => {
            let options = ftsmc_studio::slurm::SlurmOptions { shards, partition, time, cpus_per_task, workdir, binary };
            ftsmc_studio::cli::slurm(&file, &options, out.as_deref())
        }
        // [api] serve dispatch
        Some(Command::Serve {
            addr,
            data_dir,
            web_dir,
            max_body_bytes,
            max_n,
            max_job_runs,
            max_job_steps,
            request_timeout_secs,
            cpu_slots,
            cache_entries,
            token_file,
            read_token_file,
            allow_anonymous,
            executor,
            slurm_shards,
            slurm_partition,
            slurm_time,
            slurm_cpus_per_task,
            slurm_timeout_secs,
        }) => {
            let access = ftsmc_studio::api::auth::AccessSetup { token_file, read_token_file, allow_anonymous };
            let executor = match executor {
                ExecutorKind::Local => ftsmc_studio::api::Executor::Local,
                ExecutorKind::Slurm => {
                    let exec = ftsmc_studio::slurm::SlurmExecutor {
                        shards: slurm_shards,
                        partition: slurm_partition,
                        time: slurm_time,
                        cpus_per_task: slurm_cpus_per_task,
                        timeout: std::time::Duration::from_secs(slurm_timeout_secs),
                        ..Default::default()
                    };
                    if let Err(e) = exec.check() {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                    ftsmc_studio::api::Executor::Slurm(exec)
                }
            };
            let mut config = ftsmc_studio::api::ServeConfig { addr, data_dir, access, executor, ..Default::default() };
            if let Some(dir) = web_dir {
                config.web_dir = dir;
            }
            let l = &mut config.limits;
            if let Some(v) = max_body_bytes {
                l.max_body_bytes = v;
            }
            if let Some(v) = max_n {
                l.max_n = v;
            }
            if let Some(v) = max_job_runs {
                l.max_job_runs = v;
            }
            if let Some(v) = max_job_steps {
                l.max_job_steps = v;
            }
            if let Some(v) = request_timeout_secs {
                l.request_timeout = std::time::Duration::from_secs(v);
            }
            if let Some(v) = cpu_slots {
                l.cpu_slots = v.max(1);
            }
            if let Some(v) = cache_entries {
                l.cache.entries = v;
            }
            run_server(config)
        }
        None => run_default(),
    };
    match result {
        Ok(code) => code,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(1)
        }
    }
}

// [api] run_default: serve on 127.0.0.1:8080 with the examples preloaded
fn run_default() -> Result<ExitCode, String> {
    run_server(ftsmc_studio::api::ServeConfig::default())
}

/// Start a tokio runtime and serve until Ctrl-C.
fn run_server(config: ftsmc_studio::api::ServeConfig) -> Result<ExitCode, String> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,tower_http=warn")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    if let Some(pool) = ftsmc_studio::pool::setup() {
        match &pool.unpinned_because {
            None => {
                tracing::info!(threads = pool.threads, cpus = ?pool.pinned_to, "compute pool: one worker pinned per CPU")
            }
            Some(why) => tracing::info!(threads = pool.threads, why, "compute pool: workers not pinned"),
        }
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    let addr = config.addr;
    runtime.block_on(ftsmc_studio::api::serve(config)).map_err(|e| match e {
        ftsmc_studio::api::ServeError::Access(e) => e.to_string(),
        ftsmc_studio::api::ServeError::Io(e) => format!("the server on {addr} failed: {e}"),
    })?;
    Ok(ExitCode::SUCCESS)
}
