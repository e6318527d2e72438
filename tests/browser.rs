//! End-to-end test of the web page in headless Chromium, driven by playwright-core
//! (`tests/browser/e2e.mjs`): the studio is served in-process on 127.0.0.1:0, the script loads
//! the page, checks a field error lands next to its field, runs a job through the form and
//! checks what the page shows — progress through intermediate states, the verdict, gains, LMI
//! table and batch metrics against the job's JSON (`GET /api/jobs/{id}`) to the digits
//! displayed, every plot's pixels inside its axes with one colour per run, the `.rrd`
//! download — and compares the page with the grayscale thumbnails in `tests/browser/reference/`
//! (`FTSMC_UPDATE_BROWSER_REFERENCE=1` rewrites them). It saves `artifacts/browser.png`.
//!
//! Needs Debian's `chromium` (or `CHROMIUM=/path`), `node`, and `npm ci` in `tests/browser`
//! (`.ci/run` installs all three). Without them the test prints a loud SKIP and passes —
//! unless `FTSMC_REQUIRE_BROWSER=1`, as in CI, where it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ftsmc_studio::api::{self, AppState, Limits};

/// The tokens of the protected studio the page is tested against.
const FULL_TOKEN: &str = "browser-test-full-token-0123456789abcdef";
const READ_TOKEN: &str = "browser-test-read-token-0123456789abcdef";

fn missing_prerequisites(root: &Path) -> Vec<String> {
    let mut missing = Vec::new();
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    if !Path::new(&chromium).exists() {
        missing.push(format!("Chromium at {chromium} (apt-get install chromium chromium-driver)"));
    }
    if Command::new("node")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map_or(true, |s| !s.success())
    {
        missing.push("node".into());
    }
    if !root.join("tests/browser/node_modules/playwright-core/package.json").is_file() {
        missing.push("tests/browser/node_modules/playwright-core (cd tests/browser && npm ci)".into());
    }
    missing
}

#[test]
fn the_page_designs_simulates_plots_and_downloads_in_chromium() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let missing = missing_prerequisites(&root);
    if !missing.is_empty() {
        let required = std::env::var("FTSMC_REQUIRE_BROWSER").is_ok_and(|v| v == "1");
        let msg = format!("browser end-to-end test: missing {}", missing.join(", "));
        if required {
            panic!("{msg} — and FTSMC_REQUIRE_BROWSER=1 requires it");
        }
        eprintln!(
            "\n{}\n!!! SKIP: {msg}\n!!! (set FTSMC_REQUIRE_BROWSER=1 to make this a failure)\n{}\n",
            "!".repeat(78),
            "!".repeat(78)
        );
        return;
    }

    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let data = tempfile::tempdir().unwrap();
    // Token-protected (README "Sharing the studio"): the page is opened with ?token=, which it
    // must take into sessionStorage and send with every API call; its recording link and
    // event stream are signed links.
    let access = api::auth::Access::with_tokens(FULL_TOKEN, READ_TOKEN).unwrap();
    let state = AppState::with_access(data.path(), root.join("web"), Limits::default(), access).unwrap();
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = runtime.spawn(api::serve_on(listener, state, async {
        let _ = stopped.await;
    }));

    let shot = root.join("artifacts/browser.png");
    let url = format!("http://{addr}/?token={FULL_TOKEN}");
    let mut child = Command::new("node")
        .arg(root.join("tests/browser/e2e.mjs"))
        .arg(&url)
        .arg(&shot)
        .current_dir(&root)
        .spawn()
        .expect("node starts");
    let deadline = Instant::now() + Duration::from_secs(600);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the browser test did not finish within 10 minutes");
        }
        std::thread::sleep(Duration::from_millis(100));
    };

    let _ = stop.send(());
    runtime.block_on(async { tokio::time::timeout(Duration::from_secs(10), server).await }).unwrap().unwrap().unwrap();
    assert!(
        status.success(),
        "tests/browser/e2e.mjs failed ({status}); see its output above and artifacts/browser-failure.png"
    );
    // The page itself was compared with the reference by e2e.mjs; the artifact must be a
    // full-page PNG of the 1440 px wide viewport.
    let png = std::fs::read(&shot).unwrap_or_default();
    let dims = png_size(&png);
    assert!(
        dims.is_some_and(|(w, h)| w == 1440 && h >= 1000),
        "the screenshot {} is not a full-page 1440 px wide PNG ({dims:?})",
        shot.display()
    );
    println!("screenshot: {} ({dims:?}, {} bytes)", shot.display(), png.len());
}

/// Width and height of a PNG, from its signature and IHDR chunk.
fn png_size(png: &[u8]) -> Option<(u32, u32)> {
    let be = |i: usize| png.get(i..i + 4).map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
    (png.starts_with(b"\x89PNG\r\n\x1a\n") && png.get(12..16) == Some(b"IHDR")).then_some(())?;
    Some((be(16)?, be(20)?))
}
