//! `cargo bench --bench merge`: the time and peak memory of `ftsmc-studio merge` on 10⁴
//! metrics-only runs (README, "Beyond one machine").
//!
//! The batch: examples/matched.json, one adversarial scenario × 10 000 Monte Carlo runs of 10
//! steps (h = 1 ms), `max_trace_points` = 2 (every run's traces are its first and last
//! point), no recorded runs. It is run once on one machine (the reference) and as N = 10 and
//! N = 50 shards; `merge` of the shards is then timed (best of 5) and its peak resident set
//! (`ru_maxrss` of the merge process, from `wait4`) read, beside the shard files' total and
//! largest sizes, and the one-machine `simulate`'s own peak (this process stays small, see
//! [`digest_from_runs`]). The merge's stdout must equal the
//! one-machine stdout byte for byte from `"runs"` on. `FTSMC_BENCH_QUICK=1`: 10³ runs, one repetition.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_ftsmc-studio");

/// Run `args` with stdout into `out`; (wall seconds, peak RSS in KiB).
fn run(args: &[&std::ffi::OsStr], out: &Path) -> (f64, i64) {
    let file = std::fs::File::create(out).expect("create the output file");
    let t0 = Instant::now();
    let child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the binary starts");
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value of the plain C struct wait4 fills in.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: the pid is our own child, not yet waited for; status and usage are valid
    // pointers for the call.
    let pid = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(pid, child.id() as libc::pid_t, "wait4");
    assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0, "{args:?} failed");
    (secs, usage.ru_maxrss)
}

/// SHA-256 of the result file from `"runs": [` on (the design before it carries wall-clock
/// timings that differ between any two runs), read in pieces: this process must stay small,
/// because a child's `ru_maxrss` starts at its parent's peak (Linux keeps the peak of the
/// address space a process replaces at exec).
fn digest_from_runs(path: &Path) -> Vec<u8> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mark = b"\n  \"runs\": [";
    let mut f = std::fs::File::open(path).expect("open the result");
    let mut head = vec![0u8; 1 << 20];
    let mut len = 0;
    while len < head.len() {
        let k = f.read(&mut head[len..]).expect("read");
        if k == 0 {
            break;
        }
        len += k;
    }
    let at = head[..len].windows(mark.len()).position(|w| w == mark).expect("runs within the first MiB");
    let mut h = Sha256::new();
    h.update(&head[at..len]);
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let k = f.read(&mut buf).expect("read");
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
    }
    h.finalize().to_vec()
}

fn main() {
    let quick = std::env::var_os("FTSMC_BENCH_QUICK").is_some();
    let runs: usize = if quick { 1_000 } else { 10_000 };
    let reps = if quick { 1 } else { 5 };
    let dir = tempfile::tempdir().expect("tempdir");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/matched.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(example).expect("example")).expect("example JSON");
    let sim = &mut v["simulation"];
    sim["horizon"] = serde_json::json!(0.01);
    sim["step"] = serde_json::json!(0.001);
    sim["max_trace_points"] = serde_json::json!(2);
    sim["record_runs"] = serde_json::json!(0);
    sim["scenarios"] = serde_json::json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    sim["monte_carlo"] = serde_json::json!({"runs": runs, "seed": 5, "x0_spread": 0.1});
    let req = dir.path().join("request.json");
    std::fs::write(&req, serde_json::to_vec_pretty(&v).expect("ser")).expect("write");

    // The floor: the binary doing nothing (its code, its allocator, this process's share).
    let (_, idle_kib) = run(&["--version".as_ref()], &dir.path().join("version.txt"));
    let single = dir.path().join("single.json");
    let (single_secs, single_kib) = run(&["simulate".as_ref(), req.as_os_str()], &single);
    let single_digest = digest_from_runs(&single);
    println!(
        "merge bench: {runs} metrics-only runs; `ftsmc-studio --version` peak RSS {:.1} MiB; one machine: simulate {single_secs:.2} s, peak RSS {:.1} MiB, result {:.1} MiB",
        idle_kib as f64 / 1024.0,
        single_kib as f64 / 1024.0,
        std::fs::metadata(&single).expect("stat").len() as f64 / 1048576.0
    );
    println!("| shards | shard files (total / largest) | merge (best of {reps}) | merge peak RSS | = one machine |");
    println!("|---|---|---|---|---|");
    for n in [10usize, 50] {
        let mut shards: Vec<PathBuf> = Vec::new();
        for i in 0..n {
            let p = dir.path().join(format!("shard-{i}-of-{n}.json"));
            let spec = format!("{i}/{n}");
            run(&["simulate".as_ref(), req.as_os_str(), "--shard".as_ref(), spec.as_ref()], &p);
            shards.push(p);
        }
        let sizes: Vec<u64> = shards.iter().map(|p| std::fs::metadata(p).expect("stat").len()).collect();
        let merged = dir.path().join(format!("merged-{n}.json"));
        let mut args: Vec<&std::ffi::OsStr> = vec!["merge".as_ref()];
        args.extend(shards.iter().map(|p| p.as_os_str()));
        let (mut best, mut peak) = (f64::INFINITY, 0);
        for _ in 0..reps {
            let (secs, kib) = run(&args, &merged);
            best = best.min(secs);
            peak = peak.max(kib);
        }
        let same = digest_from_runs(&merged) == single_digest;
        assert!(same, "the merge of {n} shards differs from the one-machine result");
        println!(
            "| {n} | {:.1} MiB / {:.2} MiB | {:.3} s | {:.1} MiB | {} |",
            sizes.iter().sum::<u64>() as f64 / 1048576.0,
            sizes.iter().copied().max().unwrap_or(0) as f64 / 1048576.0,
            best,
            peak as f64 / 1024.0,
            if same { "byte for byte from runs on" } else { "DIFFERS" }
        );
    }
}
