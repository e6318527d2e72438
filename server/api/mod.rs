//! The studio's HTTP API and web server (axum + tokio + tower-http).
//!
//! | method | path | what |
//! |---|---|---|
//! | GET  | `/api/health` | liveness, version, CPU slots in use, jobs |
//! | GET  | `/api/examples` | the built-in example requests |
//! | POST | `/api/check` | plant validation and assumptions A1–A5 |
//! | POST | `/api/design` | the full design report |
//! | POST | `/api/surfaces` | the Pareto set of output surfaces, each designed in full |
//! | POST | `/api/lmi` | one named LMI criterion on given matrices |
//! | POST | `/api/simulate` | design + a small batch, synchronously |
//! | POST | `/api/jobs` | design + a large batch as a background job (202) |
//! | GET  | `/api/jobs/{id}` | job state, progress fraction, result |
//! | GET  | `/api/jobs/{id}/events` | server-sent progress events, then a final event |
//! | GET  | `/api/recordings/{id}` | a Rerun `.rrd` recording (attachment) |
//! | POST | `/api/jobs/{id}/restart` | run a stored job's request again (a new job, 202) |
//! | GET  | `/api/history` | kept designs and jobs, newest first (`?kind=&limit=&before=`) |
//! | GET / DELETE | `/api/history/{id}` | one item's request and result / delete it and its recording |
//! | GET  | `/api/openapi.json` | OpenAPI 3.1 description of all of the above |
//!
//! Everything else is served from the `web/` directory ([`tower_http::services::ServeDir`]).
//!
//! Who may call what is [`auth`]'s rule: open on loopback, a token anywhere else; it is
//! checked for every `/api/…` request before its body is read. Every response carries the
//! security headers of [`security_headers`].
//!
//! CPU-heavy work (design, LMI, simulation) runs on tokio's blocking pool behind a
//! semaphore of [`Limits::cpu_slots`] permits, so `/api/health` and static files stay fast
//! while batches run. Errors are RFC 9457 problem documents ([`error::ApiError`]).

pub mod auth;
pub mod cache;
pub mod error;
mod handlers;
pub mod jobs;
pub mod openapi;
pub mod recordings;
mod viewer;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use tokio::sync::Semaphore;
use tower_http::services::ServeDir;
use tower_http::timeout::RequestBodyTimeoutLayer;
use tower_http::trace::TraceLayer;

use auth::{Access, AccessSetup, Refusal, TokenSource};
use cache::{CacheLimits, ResponseCache};
pub use error::{ApiError, Problem};
use jobs::JobRegistry;
use recordings::{RecordingStore, RetentionLimits};

/// Every route of the API as `(method, path)`, in the order of the route table below; the
/// OpenAPI document and the tests are checked against this list.
pub const ROUTES: &[(&str, &str)] = &[
    ("get", "/api/health"),
    ("get", "/api/examples"),
    ("get", "/api/openapi.json"),
    ("post", "/api/check"),
    ("post", "/api/design"),
    ("post", "/api/surfaces"),
    ("post", "/api/lmi"),
    ("post", "/api/delay"),
    ("post", "/api/export/cvxpy"),
    ("post", "/api/export/yalmip"),
    ("post", "/api/simulate"),
    ("post", "/api/jobs"),
    ("get", "/api/jobs/{id}"),
    ("get", "/api/jobs/{id}/events"),
    ("get", "/api/recordings/{id}"),
    ("post", "/api/jobs/{id}/restart"),
    ("get", "/api/history"),
    ("get", "/api/history/{id}"),
    ("delete", "/api/history/{id}"),
];

/// The server's limits. Every field has a documented default ([`Limits::default`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Largest request body in bytes. Default 1 MiB (1 048 576). Larger → 413.
    pub max_body_bytes: usize,
    /// Largest plant order n (states). Default 64. Larger → 422 on `plant.A`.
    pub max_n: usize,
    /// Most simulation runs in one `POST /api/simulate`. Default 32. More → 422 (use a job).
    pub max_sync_runs: usize,
    /// Most integration steps (runs × horizon/step) in one `POST /api/simulate`.
    /// Default 20 000 000. More → 422 (use a job).
    pub max_sync_steps: u64,
    /// Most simulation runs in one job. Default 10 000. More → 422.
    pub max_job_runs: usize,
    /// Most integration steps (runs × horizon/step) in one job. Default 1 000 000 000.
    /// More → 422.
    pub max_job_steps: u64,
    /// Runs whose decimated traces are included in a simulation result (later runs keep
    /// their metrics only). Default 32.
    pub max_traced_runs: usize,
    /// Time limit of one request (not of a job, nor of an event stream once started).
    /// Default 120 s. Exceeded → 503.
    pub request_timeout: Duration,
    /// Time limit for receiving a request body. Default 30 s.
    pub body_timeout: Duration,
    /// How long a synchronous request waits for a free CPU slot. Default 30 s. Exceeded → 503.
    pub queue_wait: Duration,
    /// CPU-heavy computations running at once (design, LMI, simulation, jobs).
    /// Default: the number of cores.
    pub cpu_slots: usize,
    /// Jobs queued or running at once. Default 16. More → 429.
    pub max_active_jobs: usize,
    /// Finished jobs kept in memory for `GET /api/jobs/{id}` (oldest forgotten first).
    /// Default 100.
    pub max_finished_jobs: usize,
    /// Recording retention (count and bytes, oldest deleted first). Default 200 files, 2 GiB.
    pub recordings: RetentionLimits,
    /// The response cache of `/api/design`, `/api/surfaces`, `/api/lmi` and `/api/delay` ([`cache`]).
    /// Default 256 entries, 64 MiB; `entries: 0` turns it off.
    pub cache: CacheLimits,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 1 << 20,
            max_n: 64,
            max_sync_runs: 32,
            max_sync_steps: 20_000_000,
            max_job_runs: 10_000,
            max_job_steps: 1_000_000_000,
            max_traced_runs: 32,
            request_timeout: Duration::from_secs(120),
            body_timeout: Duration::from_secs(30),
            queue_wait: Duration::from_secs(30),
            cpu_slots: std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get),
            max_active_jobs: 16,
            max_finished_jobs: 100,
            recordings: RetentionLimits::default(),
            cache: CacheLimits::default(),
        }
    }
}

/// How to run the server.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to listen on. Default 127.0.0.1:8080.
    pub addr: SocketAddr,
    /// Data directory (recordings live in `DATA_DIR/recordings`). Default `./data`.
    pub data_dir: PathBuf,
    /// Directory of the web page. Default: `web/` of the source tree this binary was built
    /// from ([`default_web_dir`]).
    pub web_dir: PathBuf,
    /// Limits.
    pub limits: Limits,
    /// Token files and `--allow-anonymous` ([`auth`]). Default: none.
    pub access: AccessSetup,
    /// Where jobs run (`serve --executor`). Default: on this machine.
    pub executor: Executor,
}

/// Where `POST /api/jobs` runs a batch (`serve --executor local|slurm`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Executor {
    /// On this machine, in the batch pool.
    #[default]
    Local,
    /// As a Slurm job array submitted with `sbatch` from `DATA_DIR/slurm/{job id}`, merged on
    /// the cluster ([`crate::slurm::run_on_slurm`]).
    Slurm(crate::slurm::SlurmExecutor),
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("data"),
            web_dir: default_web_dir(),
            limits: Limits::default(),
            access: AccessSetup::default(),
            executor: Executor::Local,
        }
    }
}

/// `./web` if it holds an `index.html`, else the `web/` directory of the source tree.
pub fn default_web_dir() -> PathBuf {
    let local = PathBuf::from("web");
    if local.join("index.html").is_file() { local } else { PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("web") }
}

/// One built-in example as served by `GET /api/examples`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExampleEntry {
    /// Identifier.
    pub id: String,
    /// What it shows.
    pub title: String,
    /// The request (a design request with a `simulation` section).
    pub request: serde_json::Value,
}

/// Shared state of the server: limits, recordings, jobs, the CPU semaphore.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

struct Inner {
    limits: Limits,
    recordings: RecordingStore,
    jobs: JobRegistry,
    cpu: Arc<Semaphore>,
    batch_pool: Option<rayon::ThreadPool>,
    cache: ResponseCache,
    examples: Vec<ExampleEntry>,
    web_dir: PathBuf,
    access: Access,
    store: crate::store::Store,
    data_dir: PathBuf,
    executor: Executor,
    started: Instant,
    /// `DATA_DIR/studio.lock`, locked for as long as this studio runs (see
    /// [`AppState::with_access`]); the lock goes with the file handle.
    _data_lock: std::fs::File,
}

impl AppState {
    /// State with recordings under `data_dir/recordings` and the given web directory, open to
    /// everyone ([`Access::Open`]).
    pub fn new(data_dir: impl Into<PathBuf>, web_dir: impl Into<PathBuf>, limits: Limits) -> std::io::Result<Self> {
        Self::with_access(data_dir, web_dir, limits, Access::Open)
    }

    /// As [`AppState::new`], under the access rule `access`.
    pub fn with_access(
        data_dir: impl Into<PathBuf>,
        web_dir: impl Into<PathBuf>,
        limits: Limits,
        access: Access,
    ) -> std::io::Result<Self> {
        let data_dir = data_dir.into();
        std::fs::create_dir_all(&data_dir)?;
        // One studio per data directory: two would sweep each other's recordings and mark each
        // other's running jobs "interrupted by a restart". An advisory lock on a file of its own
        // (released by the OS when the process ends, also on kill -9).
        let lock_path = data_dir.join("studio.lock");
        let data_lock = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock_path)?;
        match data_lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(std::io::Error::other(format!(
                    "{} is locked: another studio is serving from {}; stop it, or start this one with another --data-dir",
                    lock_path.display(),
                    data_dir.display()
                )));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(e),
        }
        let recordings = RecordingStore::open_unswept(data_dir.join("recordings"), limits.recordings)?;
        // The store refuses a file that is not its own, naming it (never overwrites it).
        let (store, interrupted) =
            crate::store::Store::open(&data_dir.join("studio.db")).map_err(|e| std::io::Error::other(e.to_string()))?;
        // The stored jobs' recordings go with their jobs, not with the directory's retention.
        for id in store.recording_ids().map_err(|e| std::io::Error::other(e.to_string()))? {
            recordings.own(&id);
        }
        recordings.enforce_retention()?;
        if !interrupted.is_empty() {
            tracing::warn!(
                jobs = interrupted.len(),
                "jobs left unfinished by the previous run are marked failed: {}",
                crate::store::INTERRUPTED
            );
        }
        let examples = crate::examples::EXAMPLES
            .iter()
            .filter_map(|e| match serde_json::from_str(e.json) {
                Ok(request) => Some(ExampleEntry { id: e.id.to_owned(), title: e.title.to_owned(), request }),
                Err(err) => {
                    tracing::warn!(example = e.id, error = %err, "skipping an example that is not valid JSON");
                    None
                }
            })
            .collect();
        let slots = limits.cpu_slots.max(1);
        Ok(AppState(Arc::new(Inner {
            jobs: JobRegistry::new(limits.max_active_jobs, limits.max_finished_jobs),
            cpu: Arc::new(Semaphore::new(slots)),
            batch_pool: batch_pool(),
            cache: ResponseCache::new(limits.cache),
            limits,
            recordings,
            examples,
            web_dir: web_dir.into(),
            access,
            store,
            data_dir,
            executor: Executor::Local,
            started: Instant::now(),
            _data_lock: data_lock,
        })))
    }

    /// From a [`ServeConfig`], under the access rule `access` (see [`Access::decide`]).
    pub fn from_config(config: &ServeConfig, access: Access) -> std::io::Result<Self> {
        Ok(Self::with_access(&config.data_dir, &config.web_dir, config.limits.clone(), access)?
            .with_executor(config.executor.clone()))
    }

    /// This state with jobs run by `executor`; to be called on a new state (before it is
    /// shared: a shared state keeps its executor).
    pub fn with_executor(mut self, executor: Executor) -> Self {
        match Arc::get_mut(&mut self.0) {
            Some(inner) => inner.executor = executor,
            None => tracing::error!("with_executor on a shared state: the executor is unchanged"),
        }
        self
    }

    /// Where jobs run.
    pub fn executor(&self) -> &Executor {
        &self.0.executor
    }

    /// The data directory.
    pub fn data_dir(&self) -> &std::path::Path {
        &self.0.data_dir
    }

    /// The store (`DATA_DIR/studio.db`).
    pub fn store(&self) -> &crate::store::Store {
        &self.0.store
    }

    /// The access rule in force.
    pub fn access(&self) -> &Access {
        &self.0.access
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.0.limits
    }

    /// The recording store.
    pub fn recordings(&self) -> &RecordingStore {
        &self.0.recordings
    }

    /// The job registry.
    pub fn jobs(&self) -> &JobRegistry {
        &self.0.jobs
    }

    /// Run a background job's batch on its own pool of low-priority threads (nice 10, one
    /// per core), so that interactive requests — whose interval searches use rayon's global
    /// pool — are neither queued behind the batch's tasks nor slowed by more than the OS's
    /// share for niced threads. Falls back to the global pool if the pool could not start.
    pub fn in_batch_pool<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.0.batch_pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }

    /// The response cache.
    pub fn cache(&self) -> &ResponseCache {
        &self.0.cache
    }

    /// The built-in examples.
    pub fn examples(&self) -> &[ExampleEntry] {
        &self.0.examples
    }

    /// CPU slots in use right now.
    pub fn cpu_in_use(&self) -> usize {
        self.0.limits.cpu_slots.max(1).saturating_sub(self.0.cpu.available_permits())
    }

    /// Reserve one CPU slot until the permit is dropped (for maintenance, and for tests that
    /// need a busy server).
    pub async fn reserve_cpu_slot(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        self.0.cpu.clone().acquire_owned().await.ok()
    }

    fn cpu(&self) -> Arc<Semaphore> {
        self.0.cpu.clone()
    }

    fn uptime(&self) -> Duration {
        self.0.started.elapsed()
    }
}

/// The pool of [`AppState::in_batch_pool`].
fn batch_pool() -> Option<rayon::ThreadPool> {
    let threads = std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("ftsmc-batch-{i}"))
        .start_handler(|_| lower_thread_priority())
        .build()
        .map_err(|e| tracing::warn!(error = %e, "no separate pool for batch jobs; they share the global pool"))
        .ok()
}

/// Nice the calling thread by 10 (Linux, where the nice value is per thread: setpriority
/// on the thread's own id). Elsewhere a no-op.
fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid and setpriority take and return plain integers and touch no memory.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
}

/// Apply the request time limit; the response comes back as a 503 problem when it passes.
async fn time_limit(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let limit = state.limits().request_timeout;
    match tokio::time::timeout(limit, next.run(request)).await {
        Ok(response) => response,
        Err(_) => ApiError::Timeout { secs: limit.as_secs() }.into_response(),
    }
}

/// The access rule ([`auth`]) on every `/api/…` request (and the viewer's page), before
/// anything reads its body:
/// 401 / 403 problems, logged without the credentials.
async fn authorize(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let access = state.access();
    if !access.requires_token() {
        // An open loopback studio answers only requests addressed to a loopback name: a web
        // page elsewhere that rebinds its own host name to 127.0.0.1 (DNS rebinding) sends its
        // own Host, and is refused.
        if matches!(access, Access::Open) && !loopback_host(request.headers()) {
            tracing::warn!(path = %request.uri().path(), "refused: a Host that is not a loopback name on an open studio");
            return ApiError::Forbidden {
                detail: "this studio serves loopback names only (localhost, 127.0.0.1, [::1]); bind another address with a token to share it".into(),
            }
            .into_response();
        }
        return next.run(request).await;
    }
    let method = request.method().as_str().to_owned();
    let uri = request.uri().clone();
    let authorization = request.headers().get(axum::http::header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    // The path as the client sent it (this runs inside `/api`, where the router strips it).
    let path = request
        .extensions()
        .get::<axum::extract::OriginalUri>()
        .map_or_else(|| uri.path().to_owned(), |o| o.0.path().to_owned());
    match access.check(&method, &path, uri.query(), authorization) {
        Ok(role) => {
            let mut request = request;
            request.extensions_mut().insert(role);
            next.run(request).await
        }
        Err(Refusal::Unauthorized(detail)) => {
            tracing::warn!(%method, %path, reason = %detail, "refused: no valid credentials");
            ApiError::Unauthorized { detail }.into_response()
        }
        Err(Refusal::Forbidden(detail)) => {
            tracing::warn!(%method, %path, reason = %detail, "refused: the read-only token");
            ApiError::Forbidden { detail }.into_response()
        }
    }
}

/// Whether the request's `Host` is a loopback name (or absent, as from non-browser clients
/// over HTTP/1.0 or in-process tests).
fn loopback_host(headers: &axum::http::HeaderMap) -> bool {
    let Some(host) = headers.get(axum::http::header::HOST).and_then(|v| v.to_str().ok()) else { return true };
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(h, _)| h),
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// The page's Content-Security-Policy: scripts, styles and fetches from the studio's own
/// origin only, inline style attributes (the page sets colours on its legend swatches and SVG
/// points), images from the origin and from `data:` / `blob:` URLs (canvas exports), no
/// plugins, no framing by other sites, no `<base>` rewriting, forms posting only to the origin.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self'; style-src-attr 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'";

/// The policy for `/viewer/…`, the Rerun 0.36 web viewer (issue "Keep, view and share"), read
/// off `re_web_viewer_server` 0.36.3's `web_viewer/index.html` and `re_viewer.js`: its two
/// static inline scripts and its inline `<style>` (and the file dialog's injected style) by
/// SHA-256 hash, `'wasm-unsafe-eval'` for `WebAssembly.instantiate` (the page deletes
/// `instantiateStreaming`), no `'unsafe-eval'` (no eval or `new Function` in it), no workers;
/// `connect-src 'self'` lets it fetch its wasm and the recording and blocks its telemetry and
/// example-manifest calls; the studio may frame it.
pub const VIEWER_CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval' 'sha256-bEJrLm/n01l/J4R4qTa+dfkl3VBdPWtXQR63BC21GPE=' 'sha256-jYmZg+EwlthuYEPGuxFdqBXNS6eItXmmvqh4Zt5z1IY='; style-src 'self' 'sha256-HFBBtjX4cjH/nst2wX8PMKs9uNKI009h1iR55SwEqJs=' 'sha256-9tSqG2Th9gNn6sbn1ZYMSqakJLznxnsamRDeigez2Mo='; img-src 'self' data: blob:; connect-src 'self'; worker-src 'none'; object-src 'none'; base-uri 'none'; frame-ancestors 'self'";

/// Security headers on every response: [`CONTENT_SECURITY_POLICY`] (under `/viewer/`,
/// [`VIEWER_CONTENT_SECURITY_POLICY`]), `X-Content-Type-Options: nosniff`,
/// `Referrer-Policy: no-referrer` (a signed link in a URL never travels to another site in a
/// Referer).
async fn security_headers(request: Request, next: Next) -> Response {
    use axum::http::{HeaderValue, header};
    let viewer = request.uri().path().starts_with("/viewer/");
    let mut response = next.run(request).await;
    let h = response.headers_mut();
    let csp = if viewer { VIEWER_CONTENT_SECURITY_POLICY } else { CONTENT_SECURITY_POLICY };
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(csp));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    response
}

/// The whole application: the API routes (all in this one table), the web page, limits.
pub fn router(state: AppState) -> Router {
    let limits = state.limits().clone();
    let api = Router::new()
        .route("/health", get(handlers::health))
        .route("/examples", get(handlers::examples))
        .route("/openapi.json", get(handlers::openapi))
        .route("/check", post(handlers::check))
        .route("/design", post(handlers::design))
        .route("/surfaces", post(handlers::surfaces))
        .route("/lmi", post(handlers::lmi))
        .route("/delay", post(handlers::delay))
        .route("/export/cvxpy", post(handlers::export_cvxpy))
        .route("/export/yalmip", post(handlers::export_yalmip))
        .route("/simulate", post(handlers::simulate))
        .route("/jobs", post(handlers::create_job))
        .route("/jobs/{id}", get(handlers::job_status))
        .route("/jobs/{id}/events", get(handlers::job_events))
        .route("/jobs/{id}/restart", post(handlers::restart_job))
        .route("/history", get(handlers::history))
        .route("/history/{id}", get(handlers::history_item).delete(handlers::delete_history_item))
        .route("/recordings/{id}", get(handlers::recording))
        .fallback(handlers::api_not_found)
        .method_not_allowed_fallback(handlers::method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), time_limit))
        .layer(DefaultBodyLimit::max(limits.max_body_bytes))
        .layer(RequestBodyTimeoutLayer::new(limits.body_timeout))
        .layer(middleware::from_fn_with_state(state.clone(), authorize));
    // The Rerun web viewer ([`viewer`]): its page behind the access rule, its code public.
    let viewer_page = Router::new()
        .route("/viewer/", get(viewer::index))
        .layer(middleware::from_fn_with_state(state.clone(), authorize));
    let viewer = Router::new()
        .route("/viewer", get(viewer::bare))
        .route("/viewer/{file}", get(viewer::asset))
        .merge(viewer_page);
    let web = ServeDir::new(&state.0.web_dir).append_index_html_on_directories(true);
    Router::new()
        .nest("/api", api)
        .merge(viewer)
        .fallback_service(web)
        .layer(middleware::from_fn(security_headers))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// Serve on an already bound listener until the future `shutdown` completes.
pub async fn serve_on(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state)).with_graceful_shutdown(shutdown).await
}

/// Why `serve` stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The access rule could not be set up (a token file).
    #[error(transparent)]
    Access(#[from] auth::AuthError),
    /// Binding, the data directory, or serving failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Decide the access rule for `config.addr` ([`Access::decide`]), bind, print the URL (with
/// the generated tokens, once), and serve until Ctrl-C.
pub async fn serve(config: ServeConfig) -> Result<(), ServeError> {
    let decided = Access::decide(config.addr.ip(), &config.access)?;
    let state = AppState::from_config(&config, decided.access.clone())?;
    let listener = tokio::net::TcpListener::bind(config.addr).await?;
    let addr = listener.local_addr()?;
    println!(
        "ftsmc-studio: serving on http://{addr}/  (data in {}, web page from {})",
        config.data_dir.display(),
        config.web_dir.display()
    );
    match &decided.access {
        Access::Open => println!("ftsmc-studio: loopback only, no token needed"),
        Access::Anonymous => {
            eprintln!("{}", "!".repeat(78));
            eprintln!("ftsmc-studio: WARNING: {}", ANONYMOUS_WARNING);
            eprintln!("{}", "!".repeat(78));
        }
        Access::Tokens(_) => {
            let host = if addr.ip().is_unspecified() {
                hostname().unwrap_or_else(|| addr.ip().to_string())
            } else {
                addr.ip().to_string()
            };
            let host = if host.contains(':') { format!("[{host}]") } else { host };
            println!(
                "ftsmc-studio: every /api request needs a token (Authorization: Bearer …; the page takes ?token= once)"
            );
            for (label, source) in [("full access", &decided.full), ("read only  ", &decided.read)] {
                match source {
                    Some(TokenSource::Generated(t)) => println!("  {label}: http://{host}:{}/?token={t}", addr.port()),
                    Some(TokenSource::File(p)) => println!("  {label}: the token in {}", p.display()),
                    None => {}
                }
            }
        }
    }
    println!("ftsmc-studio: {} built-in examples preloaded; press Ctrl-C to stop", state.examples().len());
    let server = serve_on(listener, state, async {
        let _ = tokio::signal::ctrl_c().await;
        eprintln!("ftsmc-studio: shutting down (waiting up to 10 s for open requests; Ctrl-C again to stop now)");
    });
    // Graceful shutdown waits for open connections (an event stream lasts as long as its job):
    // give up after 10 s, or at a second Ctrl-C.
    let force = async {
        let _ = tokio::signal::ctrl_c().await;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = tokio::time::sleep(Duration::from_secs(10)) => {}
        }
    };
    tokio::select! {
        result = server => Ok(result?),
        () = force => Ok(()),
    }
}

/// The start-up and `/api/health` warning of [`Access::Anonymous`].
pub const ANONYMOUS_WARNING: &str = "serving a non-loopback address without a token (--allow-anonymous): anyone who can reach the port may design, queue jobs and read every recording";

/// This machine's host name (for the printed URL of a wildcard bind).
fn hostname() -> Option<String> {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    let name = name.trim();
    (!name.is_empty()).then(|| name.to_owned())
}
