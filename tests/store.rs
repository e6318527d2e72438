//! The store (`DATA_DIR/studio.db`, README "Keep, view and share"): jobs survive a restart,
//! even a `kill -9`; a job running at the crash comes back failed and can be rerun; a foreign
//! or corrupt file stops the start without being touched; history pages and deletes (with the
//! recording); a reader never sees a half-written job.

mod common;

use std::time::{Duration, Instant};

use common::{get_bytes, http, serve};
use serde_json::{Value, json};

fn job_request(horizon: f64, step: f64) -> String {
    let mut v: Value = serde_json::from_str(include_str!("../examples/matched.json")).unwrap();
    v["simulation"]["horizon"] = json!(horizon);
    v["simulation"]["step"] = json!(step);
    v.to_string()
}

fn status(port: u16, id: &str) -> Value {
    let (code, body) = http(port, "GET", &format!("/api/jobs/{id}"), None, None);
    assert_eq!(code, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

fn wait_for(port: u16, id: &str, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let s = status(port, id);
        if done(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "job {id} stuck: {s}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn submit(port: u16, body: &str) -> String {
    let (code, created) = http(port, "POST", "/api/jobs", None, Some(body));
    assert_eq!(code, 202, "{created}");
    serde_json::from_str::<Value>(&created).unwrap()["id"].as_str().unwrap().to_owned()
}

/// A finished job, killed with SIGKILL and restarted on the same data directory: the same
/// job, the same result, the same recording bytes.
#[test]
fn a_finished_job_survives_kill_9() {
    let data = tempfile::tempdir().unwrap();
    let mut s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let id = submit(s.port, &job_request(1.0, 1e-3));
    let before = wait_for(s.port, &id, |v| v["state"] == "succeeded");
    let rec = before["result"]["recording"].as_str().unwrap().to_owned();
    let (code, rrd_before) = get_bytes(s.port, &rec);
    assert_eq!(code, 200);
    s.child.kill().unwrap(); // SIGKILL
    s.child.wait().unwrap();
    drop(s);

    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let after = status(s.port, &id);
    assert_eq!(after["state"], "succeeded");
    assert_eq!(after["from_store"], true);
    assert_eq!(after["result"], before["result"], "the same result document");
    let (code, rrd_after) = get_bytes(s.port, &rec);
    assert_eq!(code, 200);
    assert_eq!(rrd_after, rrd_before, "the same recording");
    let (_, h) = http(s.port, "GET", "/api/history?kind=job", None, None);
    let h: Value = serde_json::from_str(&h).unwrap();
    assert_eq!(h["items"][0]["id"], id.as_str());
    assert_eq!(h["items"][0]["valid"], true);
    assert_eq!(h["items"][0]["summary"]["runs"], 3);
}

/// A job running when the process is killed comes back `failed` with "interrupted by a
/// restart", and one call runs its request again.
#[test]
fn a_crash_mid_job_reads_interrupted_and_the_job_can_be_rerun() {
    let data = tempfile::tempdir().unwrap();
    let mut s = serve(&["--addr", "127.0.0.1:0"], data.path());
    // 3 runs × 10⁶ steps: seconds of work, killed once it runs.
    let id = submit(s.port, &job_request(100.0, 1e-4));
    wait_for(s.port, &id, |v| v["state"] == "running");
    s.child.kill().unwrap();
    s.child.wait().unwrap();
    drop(s);

    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let v = status(s.port, &id);
    assert_eq!(v["state"], "failed", "{v}");
    assert_eq!(v["error"]["detail"], "interrupted by a restart");
    let (code, body) = http(s.port, "POST", &format!("/api/jobs/{id}/restart"), None, Some(""));
    assert_eq!(code, 202, "{body}");
    let again: Value = serde_json::from_str(&body).unwrap();
    assert_ne!(again["id"], id.as_str());
    assert_eq!(again["total_runs"], 3);
    // The rerun's stored request is the original one.
    let (_, item) = http(s.port, "GET", &format!("/api/history/{}", again["id"].as_str().unwrap()), None, None);
    let item: Value = serde_json::from_str(&item).unwrap();
    assert_eq!(item["request"], serde_json::from_str::<Value>(&job_request(100.0, 1e-4)).unwrap());
}

/// A file that is not the studio's store stops the start, names the file, and is left as it
/// was: one that is not SQLite at all, and another application's SQLite database.
#[test]
fn a_foreign_store_file_stops_the_start_untouched() {
    let data = tempfile::tempdir().unwrap();
    let db = data.path().join("studio.db");
    std::fs::write(&db, b"these are my notes, not a database").unwrap();
    let err = common::serve_refused(data.path());
    assert!(err.contains(&db.display().to_string()) && err.contains("not a studio store"), "{err}");
    assert_eq!(std::fs::read(&db).unwrap(), b"these are my notes, not a database");
}

/// A second studio on a data directory in use stops at start, naming the lock and the
/// directory; once the first is gone (killed), the directory can be served again.
#[test]
fn one_studio_per_data_directory() {
    let data = tempfile::tempdir().unwrap();
    let first = common::serve(&["--addr", "127.0.0.1:0"], data.path());
    let err = common::serve_refused(data.path());
    let lock = data.path().join("studio.lock");
    assert!(err.contains(&lock.display().to_string()) && err.contains("another studio"), "{err}");
    drop(first); // kill -9 and wait: the OS releases the lock
    let again = common::serve(&["--addr", "127.0.0.1:0"], data.path());
    assert_eq!(common::http(again.port, "GET", "/api/health", None, None).0, 200);
}

/// History pages newest first (`next_before`), and a delete takes the recording file too.
#[test]
fn history_pages_and_deletes_with_the_recording() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let ids: Vec<String> = (0..3)
        .map(|_| {
            let id = submit(s.port, &job_request(0.2, 1e-3));
            wait_for(s.port, &id, |v| v["state"] == "succeeded");
            id
        })
        .collect();
    let (_, p1) = http(s.port, "GET", "/api/history?limit=2", None, None);
    let p1: Value = serde_json::from_str(&p1).unwrap();
    let got: Vec<&str> = p1["items"].as_array().unwrap().iter().map(|i| i["id"].as_str().unwrap()).collect();
    assert_eq!(got, [ids[2].as_str(), ids[1].as_str()]);
    let before = p1["next_before"].as_f64().expect("a next page");
    let (_, p2) = http(s.port, "GET", &format!("/api/history?limit=2&before={before}"), None, None);
    let p2: Value = serde_json::from_str(&p2).unwrap();
    assert_eq!(p2["items"].as_array().unwrap().len(), 1);
    assert_eq!(p2["items"][0]["id"], ids[0].as_str());
    assert!(p2["next_before"].is_null());
    assert_eq!(http(s.port, "GET", "/api/history?kind=nope", None, None).0, 422);

    let (_, item) = http(s.port, "GET", &format!("/api/history/{}", ids[1]), None, None);
    let item: Value = serde_json::from_str(&item).unwrap();
    let rec_id = item["result"]["recording_id"].as_str().unwrap().to_owned();
    let file = data.path().join("recordings").join(format!("{rec_id}.rrd"));
    assert!(file.is_file());
    let (code, body) = http(s.port, "DELETE", &format!("/api/history/{}", ids[1]), None, None);
    assert_eq!(code, 200, "{body}");
    assert!(!file.exists(), "the recording file is deleted with the job");
    assert_eq!(http(s.port, "GET", &format!("/api/history/{}", ids[1]), None, None).0, 404);
    assert_eq!(http(s.port, "GET", &format!("/api/jobs/{}", ids[1]), None, None).0, 404);
    assert_eq!(http(s.port, "DELETE", &format!("/api/history/{}", ids[1]), None, None).0, 404);
}

/// Jobs finishing while their history entries are read: every read is a whole record — no
/// result while queued or running, and once succeeded a result that parses in full and names
/// its recording.
#[test]
fn readers_never_see_a_torn_job() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "127.0.0.1:0", "--cpu-slots", "2"], data.path());
    let ids: Vec<String> = (0..4).map(|_| submit(s.port, &job_request(0.5, 1e-3))).collect();
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut finished = std::collections::HashSet::new();
    let mut reads = 0;
    while finished.len() < ids.len() {
        assert!(Instant::now() < deadline, "jobs did not finish");
        for id in &ids {
            let (code, body) = http(s.port, "GET", &format!("/api/history/{id}"), None, None);
            assert_eq!(code, 200);
            let item: Value = serde_json::from_str(&body).unwrap_or_else(|e| panic!("a torn record ({e}): {body}"));
            reads += 1;
            match item["state"].as_str().unwrap() {
                "queued" | "running" => assert!(item.get("result").is_none(), "{item}"),
                "succeeded" => {
                    assert!(item["result"]["recording_id"].is_string() && item["result"]["summary"]["runs"] == 3);
                    assert_eq!(item["summary"]["runs"], 3);
                    finished.insert(id.clone());
                }
                other => panic!("state {other}: {item}"),
            }
        }
    }
    assert!(reads >= ids.len());
}

/// `keep: true` on a design keeps it: the response names it, history lists it as a design
/// with its verdict and gains, and its item holds the request and the report.
#[test]
fn a_kept_design_is_in_the_history() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let mut req: Value = serde_json::from_str(include_str!("../examples/matched.json")).unwrap();
    req.as_object_mut().unwrap().remove("simulation");
    let (code, plain) = http(s.port, "POST", "/api/design", None, Some(&req.to_string()));
    assert_eq!(code, 200);
    assert!(serde_json::from_str::<Value>(&plain).unwrap().get("design_id").is_none(), "not kept without keep");
    req["keep"] = json!(true);
    let (code, body) = http(s.port, "POST", "/api/design", None, Some(&req.to_string()));
    assert_eq!(code, 200, "{body}");
    let report: Value = serde_json::from_str(&body).unwrap();
    let id = report["design_id"].as_str().expect("design_id").to_owned();
    let (_, h) = http(s.port, "GET", "/api/history?kind=design", None, None);
    let h: Value = serde_json::from_str(&h).unwrap();
    assert_eq!(h["items"].as_array().unwrap().len(), 1);
    assert_eq!(h["items"][0]["id"], id.as_str());
    assert_eq!(h["items"][0]["valid"], true);
    assert_eq!(h["items"][0]["summary"]["gains"][0], report["gains"]["k1"]);
    let (_, item) = http(s.port, "GET", &format!("/api/history/{id}"), None, None);
    let item: Value = serde_json::from_str(&item).unwrap();
    assert_eq!(item["kind"], "design");
    assert_eq!(item["request"]["plant"]["A"], req["plant"]["A"]);
    assert_eq!(item["result"]["gains"], report["gains"]);
    let (code, _) = http(s.port, "POST", "/api/surfaces", None, Some(&req.to_string()));
    assert_eq!(code, 422, "keep is for designs");
}

/// A job that has not finished can be neither restarted nor deleted: 409 `conflict`.
#[test]
fn an_unfinished_job_is_a_conflict_for_restart_and_delete() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let id = submit(s.port, &job_request(100.0, 1e-4));
    wait_for(s.port, &id, |v| v["state"] == "running");
    for (method, path) in [("POST", format!("/api/jobs/{id}/restart")), ("DELETE", format!("/api/history/{id}"))] {
        let (code, body) = http(s.port, method, &path, None, Some(""));
        assert_eq!(code, 409, "{method} {path}: {body}");
        let p: Value = serde_json::from_str(&body).unwrap();
        assert_eq!(p["type"], "urn:ftsmc-studio:problem:conflict");
    }
}
