//! Simulator benchmark (`cargo bench --bench sim`; harness = false, prints figures).
//!
//! 1. ns per RK4 step of the full closed loop (plant + observer + η + controller + delay
//!    history + metrics) for n ∈ {3, 6, 12}, one thread, design time excluded. n = 3 is the
//!    `matched` example; n = 6, 12 are generated plants (see [`generated`]).
//! 2. Trajectories per second for a 1000-run batch of each example (T = 10 s, h = 1e-4: 1e5
//!    steps a run) on the default rayon pool, with the peak resident memory (VmHWM).
//! 3. Scaling: the same batch shape with 1 and 2 threads on fewer runs.
//!
//! `FTSMC_BENCH_QUICK=1` shrinks everything (for a smoke run); the figures printed say what
//! ran. Two references are timed beside the n = 3 loop: the *fair reference* ([`Fair`]), a
//! hand-written fixed-size RK4 of exactly the same closed loop (its trajectory is checked
//! against the generic loop's, and both are timed in alternating pairs), and a *calibration*
//! loop, a simpler 3-state delayed sign-controlled RK4 of the shape of the C figure from
//! `NOTES.md` (≈ 42 ns/step on this machine, not measured here).

use std::time::Instant;

use ftsmc_studio::sim::{BatchProgress, SimulateRequest, SimulateRequestDto, prepare};
use serde_json::{Value, json};

const C_REFERENCE_NS_PER_STEP: f64 = 42.0;

/// Repetitions of each per-step timing (the best is reported: the machine is shared).
const REPS: usize = 11;

fn no_progress(_: BatchProgress) {}

fn example(name: &str) -> Value {
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A generated n-state plant: A = −I + 0.3·(shift) + a stable-ish last row, B = e_n,
/// C = [e1ᵀ; 0.5 e_{n−1}ᵀ + e_nᵀ], matched uncertainty D = B, small delayed coupling.
fn generated(n: usize) -> Value {
    let mut a = vec![vec![0.0; n]; n];
    let mut ad = vec![vec![0.0; n]; n];
    for i in 0..n {
        a[i][i] = -1.0;
        if i + 1 < n {
            a[i][i + 1] = 0.3;
        }
    }
    a[n - 1][0] = 0.5;
    ad[n - 1][0] = 0.1;
    ad[1][0] = 0.05;
    let b: Vec<Vec<f64>> = (0..n).map(|i| vec![if i == n - 1 { 1.0 } else { 0.0 }]).collect();
    let mut c = vec![vec![0.0; n]; 2];
    c[0][0] = 1.0;
    c[1][n - 2] = 0.5;
    c[1][n - 1] = 1.0;
    let mut e = vec![vec![0.0; n]; 1];
    e[0][0] = 0.1;
    let x0: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { -0.5 }).collect();
    json!({
        "name": format!("generated n = {n}"),
        "plant": {"A": a, "Ad": ad, "B": b, "C": c, "D": b, "E": e, "k_xi": 0.1, "k_m": 0.05, "delay": {"max": 0.5}},
        "options": {"delay_dependent": false},
        "simulation": {"horizon": 1.0, "step": 1e-4, "history": {"x0": x0}}
    })
}

fn request(v: &Value) -> SimulateRequest {
    let dto: SimulateRequestDto = serde_json::from_value(v.clone()).expect("request JSON");
    SimulateRequest::try_from(dto).expect("valid request")
}

fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// CPU time of the calling thread (ns), from /proc/thread-self/schedstat.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("rayon pool")
}

/// One generic run of `prepared` on `p1`: (wall ns/step, thread CPU ns/step, steps).
fn time_generic(prepared: &ftsmc_studio::sim::Prepared, p1: &rayon::ThreadPool) -> (f64, Option<f64>, u64) {
    let t0 = Instant::now();
    let (o, cpu) = p1.install(|| {
        let c0 = thread_cpu_ns();
        let o = prepared.run(&no_progress);
        (o, c0.zip(thread_cpu_ns()).map(|(a, b)| b.saturating_sub(a)))
    });
    let el = t0.elapsed().as_secs_f64();
    let done = (o.batch.runs[0].final_state.t / 1e-4).round() as u64;
    (el * 1e9 / done.max(1) as f64, cpu.map(|c| c as f64 / done.max(1) as f64), done)
}

/// Generic loop (`matched`, adversarial) and fair reference timed in alternation, `REPS`
/// pairs, so that both see the same machine: (best generic, best fair, median of the pair
/// ratios), thread CPU time per step.
fn paired(steps: u64) -> (f64, f64, f64) {
    let mut v = example("matched");
    let sim = &mut v["simulation"];
    sim["horizon"] = json!(steps as f64 * 1e-4);
    sim["step"] = json!(1e-4);
    sim["controller"] = json!("ftsmc");
    sim["allow_invalid_design"] = json!(true);
    sim["record_runs"] = json!(0);
    sim["monte_carlo"] = Value::Null;
    sim["delay"] = json!({"kind": "constant", "d": 0.5});
    sim["scenarios"] = json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    let prepared = prepare(&request(&v)).expect("design");
    let fair = Fair::new(&v);
    let p1 = pool(1);
    let (mut bg, mut bf, mut ratios) = (f64::INFINITY, f64::INFINITY, Vec::new());
    for _ in 0..REPS {
        let (wall, cpu, _) = time_generic(&prepared, &p1);
        let g = cpu.unwrap_or(wall);
        let (f, _) = p1.install(|| fair.run(steps as usize, 1e-4, 0.5, 1000));
        bg = bg.min(g);
        bf = bf.min(f);
        ratios.push(g / f);
    }
    ratios.sort_by(f64::total_cmp);
    (bg, bf, ratios[ratios.len() / 2])
}

/// ns per step of one adversarial run, one thread, best of `reps`.
fn ns_per_step(mut v: Value, steps: u64, reps: usize) -> (f64, f64, bool, u64) {
    let sim = &mut v["simulation"];
    sim["horizon"] = json!(steps as f64 * 1e-4);
    sim["step"] = json!(1e-4);
    sim["controller"] = json!("ftsmc");
    sim["allow_invalid_design"] = json!(true);
    sim["record_runs"] = json!(0);
    sim["monte_carlo"] = Value::Null;
    sim["scenarios"] = json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    if let Ok(extra) = std::env::var("FTSMC_BENCH_SIM_OVERRIDE") {
        // Developer knob: merge a JSON object into `simulation` (e.g. to time variants).
        if let Ok(Value::Object(o)) = serde_json::from_str::<Value>(&extra) {
            for (k, val) in o {
                sim[k.as_str()] = val;
            }
        }
    }
    let prepared = prepare(&request(&v)).expect("design");
    let valid = prepared.design().is_some_and(|d| d.valid);
    let p1 = pool(1);
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    let mut done_steps = 0;
    for _ in 0..reps {
        let (wall, cpu, done) = time_generic(&prepared, &p1);
        done_steps = done;
        best = best.min(wall);
        if let Some(c) = cpu {
            best_cpu = best_cpu.min(c);
        }
    }
    (best, best_cpu, valid, done_steps)
}

fn batch(name: &str, runs_per_scenario: usize, horizon: f64, h: f64, threads: Option<usize>) -> (usize, f64, u64) {
    let mut v = example(name);
    let sim = &mut v["simulation"];
    let x0 = sim["history"]["x0"].clone();
    sim["horizon"] = json!(horizon);
    sim["step"] = json!(h);
    sim["record_runs"] = json!(0);
    sim["observer_guess"] = x0;
    sim["scenarios"] = json!([
        {"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1},
        {"uncertainty": "random_piecewise", "disturbance": "random", "seed": 2, "switch_period": 0.1},
        {"uncertainty": "sinusoidal", "disturbance": "sinusoidal", "seed": 3, "omega": 5.0},
        {"uncertainty": "none", "disturbance": "none", "seed": 4}
    ]);
    sim["monte_carlo"] = json!({"runs": runs_per_scenario, "seed": 7, "x0_spread": 0.2});
    let prepared = prepare(&request(&v)).expect("design");
    let t0 = Instant::now();
    let o = match threads {
        Some(k) => pool(k).install(|| prepared.run(&no_progress)),
        None => prepared.run(&no_progress),
    };
    let el = t0.elapsed().as_secs_f64();
    let steps: u64 = o.batch.runs.iter().map(|r| (r.final_state.t / h).round() as u64).sum();
    (o.batch.runs.len(), el, steps)
}

/// A hand-written fixed-size 3-state delayed sign-controlled RK4 loop (the shape of the C
/// reference: x' = A x + Ad x(t − d) + B u, u = −k1 σ − K sign σ, σ = S x, Hermite history),
/// timed on this machine now as a calibration of the C figure.
fn hand_written_baseline(steps: usize) -> f64 {
    let a = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 2.0]];
    let ad = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.1, 0.0]];
    let s = [2.85, 3.0, 1.0];
    let (k1, kk, h, d) = (6.0, 3.0, 1e-4, 0.5);
    let lag = (d / h) as usize;
    let cap = (lag + 4).next_power_of_two();
    let mut xs = vec![[0.0f64; 3]; cap];
    let mut dxs = vec![[0.0f64; 3]; cap];
    let phi = [1.0, -0.5, 0.5];
    let f = |x: &[f64; 3], xd: &[f64; 3]| {
        let sig = s[0] * x[0] + s[1] * x[1] + s[2] * x[2];
        let u = -k1 * sig
            - kk * if sig > 0.0 {
                1.0
            } else if sig < 0.0 {
                -1.0
            } else {
                0.0
            };
        let mut dx = [0.0; 3];
        for i in 0..3 {
            dx[i] = a[i][0] * x[0]
                + a[i][1] * x[1]
                + a[i][2] * x[2]
                + ad[i][0] * xd[0]
                + ad[i][1] * xd[1]
                + ad[i][2] * xd[2];
        }
        dx[2] += u;
        dx
    };
    let delayed = |xs: &Vec<[f64; 3]>, dxs: &Vec<[f64; 3]>, k: usize, c: f64| -> [f64; 3] {
        if k < lag {
            return phi;
        }
        // τ = t_{k − lag} + c h: Hermite on [t_{k−lag}, t_{k−lag+1}].
        let (j0, j1) = ((k - lag) & (cap - 1), (k - lag + 1) & (cap - 1));
        let (s2, s3) = (c * c, c * c * c);
        let (h00, h10, h01, h11) = (2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + c, -2.0 * s3 + 3.0 * s2, s3 - s2);
        let mut o = [0.0; 3];
        for i in 0..3 {
            o[i] = h00 * xs[j0][i] + h10 * h * dxs[j0][i] + h01 * xs[j1][i] + h11 * h * dxs[j1][i];
        }
        o
    };
    let mut x = phi;
    let t0 = Instant::now();
    for k in 0..steps {
        let xd0 = delayed(&xs, &dxs, k, 0.0);
        let k1v = f(&x, &xd0);
        xs[k & (cap - 1)] = x;
        dxs[k & (cap - 1)] = k1v;
        let xdm = delayed(&xs, &dxs, k, 0.5);
        let xd1 = delayed(&xs, &dxs, k, 1.0);
        let add = |x: &[f64; 3], k: &[f64; 3], c: f64| [x[0] + c * k[0], x[1] + c * k[1], x[2] + c * k[2]];
        let k2v = f(&add(&x, &k1v, 0.5 * h), &xdm);
        let k3v = f(&add(&x, &k2v, 0.5 * h), &xdm);
        let k4v = f(&add(&x, &k3v, h), &xd1);
        for i in 0..3 {
            x[i] += h / 6.0 * (k1v[i] + 2.0 * (k2v[i] + k3v[i]) + k4v[i]);
        }
    }
    let el = t0.elapsed().as_secs_f64();
    std::hint::black_box(x);
    el * 1e9 / steps as f64
}

/// The `matched` example's closed loop, copied into fixed-size arrays (n = 3, m = 1, q = 2,
/// one-column D, Dd and one-row E, Ed): the fair reference of section 1.
struct Fair {
    a: [[f64; 3]; 3],
    ad: [[f64; 3]; 3],
    b: [f64; 3],
    d: [f64; 3],
    dd: [f64; 3],
    e: [f64; 3],
    ed: [f64; 3],
    /// σ = F C x (one row).
    fc: [f64; 3],
    /// Adversarial directions a = DᵀSᵀσ, a_d = DdᵀSᵀσ (scalars for m = qa = qda = 1).
    adv: f64,
    advd: f64,
    j: [[f64; 2]; 2],
    jd: [[f64; 2]; 2],
    /// W^g A B and W^g Ad B (q × m = 2 × 1).
    wgab: [f64; 2],
    wgadb: [f64; 2],
    k: [f64; 4],
    /// η (18): λ, c0, cσ, cσd and η(0).
    eta: [f64; 5],
    k_xi: f64,
    k_m: f64,
    delta: f64,
    phi: [f64; 3],
}

impl Fair {
    fn new(v: &Value) -> Self {
        let req = request(v);
        let prepared = prepare(&req).expect("design");
        let design = prepared.design().expect("a design");
        let (sf, obs, cd) = (&design.surface, &design.observer, &design.controller);
        let pl = &req.design.plant;
        assert!(
            pl.n() == 3 && pl.m() == 1 && sf.form.wg.nrows() == 2,
            "the fair reference is written for n = 3, m = 1, q = 2"
        );
        assert!(pl.d.ncols() == 1 && pl.e.nrows() == 1 && pl.dd.ncols() == 1 && pl.ed.nrows() == 1, "one-column D, Dd");
        let fcm = &sf.f * &pl.c;
        let advm = pl.d.transpose() * sf.s.transpose();
        let advdm = pl.dd.transpose() * sf.s.transpose();
        let eta = cd.eta.expect("η dynamics");
        use nalgebra::DMatrix;
        fn m3<const R: usize, const C: usize>(m: &DMatrix<f64>) -> [[f64; C]; R] {
            std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
        }
        fn col<const R: usize>(m: &DMatrix<f64>) -> [f64; R] {
            std::array::from_fn(|i| m[(i, 0)])
        }
        fn row<const C: usize>(m: &DMatrix<f64>) -> [f64; C] {
            std::array::from_fn(|j| m[(0, j)])
        }
        let x0 = &v["simulation"]["history"]["x0"];
        Self {
            a: m3(&pl.a),
            ad: m3(&pl.ad),
            b: col(&pl.b),
            d: col(&pl.d),
            dd: col(&pl.dd),
            e: row(&pl.e),
            ed: row(&pl.ed),
            fc: row(&fcm),
            adv: advm[(0, 0)],
            advd: advdm[(0, 0)],
            j: m3(&sf.form.j),
            jd: m3(&sf.form.jd),
            wgab: col(&obs.wg_a_b),
            wgadb: col(&obs.wg_ad_b),
            k: [cd.k1, cd.k2, cd.k3, cd.k4],
            eta: [eta.lambda, eta.forcing_const, eta.forcing_sigma, eta.forcing_sigma_d, eta.eta0],
            k_xi: pl.k_xi,
            k_m: pl.k_m,
            delta: v["simulation"]["delta"].as_f64().unwrap_or(0.0),
            phi: std::array::from_fn(|i| x0[i].as_f64().expect("x0")),
        }
    }

    /// s' = f(s, s_d) with s = [x; ẑ; η], s_d = [x(t − d); ẑ(t − d)]: plant (1) with the
    /// adversarial Σ, Σd and ζ, observer (12), η (18), controller (22).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // rows of the equations, as written
    fn f(&self, s: &[f64; 6], sd: &[f64; 5]) -> [f64; 6] {
        let x = [s[0], s[1], s[2]];
        let zh = [s[3], s[4]];
        let eta = s[5];
        let xd = [sd[0], sd[1], sd[2]];
        let zd = [sd[3], sd[4]];
        let dot3 = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let sig = dot3(&self.fc, &x);
        let sigd = dot3(&self.fc, &xd);
        let (sn, sdn) = (sig.abs(), sigd.abs());
        // (22): u = −k1 σ − (k2(‖ẑ‖ + η) + k3 + k4‖σ_d‖) σ/(‖σ‖ + δ).
        let [k1, k2, k3, k4] = self.k;
        let sw = k2 * ((zh[0] * zh[0] + zh[1] * zh[1]).sqrt() + eta) + k3 + k4 * sdn;
        let den = sn + self.delta;
        let u = -(k1 + if den > 0.0 { sw / den } else { 0.0 }) * sig;
        // ζ = β_ζ σ/‖σ‖, β_ζ = kξ + km(‖x‖ + ‖x_d‖) (Assumption 4, adversarial).
        let beta = self.k_xi + self.k_m * (dot3(&x, &x).sqrt() + dot3(&xd, &xd).sqrt());
        let zeta = if sn > 0.0 { beta / sn * sig } else { 0.0 };
        // Σ E x = a ‖Ex‖/‖a‖, Σd Ed x_d = a_d ‖Ed x_d‖/‖a_d‖ (Assumption 3, adversarial).
        let (a, ad) = (self.adv * sig, self.advd * sig);
        let (bx, bxd) = (dot3(&self.e, &x), dot3(&self.ed, &xd));
        let sx = if a != 0.0 && bx != 0.0 { bx.abs() / a.abs() * a } else { 0.0 };
        let sxd = if ad != 0.0 && bxd != 0.0 { bxd.abs() / ad.abs() * ad } else { 0.0 };
        let w = u + zeta;
        let mut ds = [0.0; 6];
        for i in 0..3 {
            ds[i] = dot3(&self.a[i], &x) + dot3(&self.ad[i], &xd) + self.b[i] * w + self.d[i] * sx + self.dd[i] * sxd;
        }
        // (12): ẑ' = J ẑ + Jd ẑ_d + W^gAB σ + W^gAdB σ_d.
        for i in 0..2 {
            ds[3 + i] = self.j[i][0] * zh[0]
                + self.j[i][1] * zh[1]
                + self.jd[i][0] * zd[0]
                + self.jd[i][1] * zd[1]
                + self.wgab[i] * sig
                + self.wgadb[i] * sigd;
        }
        // (18): η' = λη + c0 + cσ‖σ‖ + cσd‖σ_d‖.
        ds[5] = self.eta[0] * eta + self.eta[1] + self.eta[2] * sn + self.eta[3] * sdn;
        ds
    }

    /// RK4 over `steps` steps of h with constant delay `d`; returns the thread CPU time per step (ns)
    /// and [x; ẑ; η] every `every` steps (k = 0, every, 2·every, …).
    fn run(&self, steps: usize, h: f64, d: f64, every: usize) -> (f64, Vec<[f64; 6]>) {
        const ND: usize = 5;
        let cap = ((d / h).ceil() as usize + 4).next_power_of_two();
        let mut ys = vec![[0.0f64; ND]; cap];
        let mut dys = vec![[0.0f64; ND]; cap];
        let before = [self.phi[0], self.phi[1], self.phi[2], 0.0, 0.0];
        let inv_h = 1.0 / h;
        // [x; ẑ](τ): φ and φ̂ = 0 for τ ≤ 0, else the cubic Hermite interpolant on [t_j, t_{j+1}].
        let delayed = |ys: &[[f64; ND]], dys: &[[f64; ND]], tau: f64| -> [f64; ND] {
            if tau <= 0.0 {
                return before;
            }
            let pos = tau * inv_h;
            let j = pos as usize;
            let c = pos - j as f64;
            let (s2, s3) = (c * c, c * c * c);
            let (h00, h10, h01, h11) =
                (2.0 * s3 - 3.0 * s2 + 1.0, (s3 - 2.0 * s2 + c) * h, -2.0 * s3 + 3.0 * s2, (s3 - s2) * h);
            let (j0, j1) = (j & (cap - 1), (j + 1) & (cap - 1));
            std::array::from_fn(|i| h00 * ys[j0][i] + h10 * dys[j0][i] + h01 * ys[j1][i] + h11 * dys[j1][i])
        };
        let mut s = [self.phi[0], self.phi[1], self.phi[2], 0.0, 0.0, self.eta[4]];
        let mut out = Vec::with_capacity(steps / every + 1);
        let add = |y: &[f64; 6], k: &[f64; 6], c: f64| -> [f64; 6] { std::array::from_fn(|i| y[i] + c * k[i]) };
        let c0 = thread_cpu_ns();
        let t0 = Instant::now();
        for k in 0..steps {
            if k.is_multiple_of(every) {
                out.push(s);
            }
            let t = k as f64 * h;
            let slot = k & (cap - 1);
            ys[slot] = [s[0], s[1], s[2], s[3], s[4]];
            let k1 = self.f(&s, &delayed(&ys, &dys, t - d));
            dys[slot] = [k1[0], k1[1], k1[2], k1[3], k1[4]];
            let mid = delayed(&ys, &dys, t + 0.5 * h - d);
            let k2 = self.f(&add(&s, &k1, 0.5 * h), &mid);
            let k3 = self.f(&add(&s, &k2, 0.5 * h), &mid);
            let k4 = self.f(&add(&s, &k3, h), &delayed(&ys, &dys, t + h - d));
            for i in 0..6 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            }
        }
        let el = t0.elapsed().as_secs_f64() * 1e9;
        // Thread CPU time like the generic loop's figure (wall time if unavailable).
        let ns = c0.zip(thread_cpu_ns()).map_or(el, |(a, b)| b.saturating_sub(a) as f64);
        if steps.is_multiple_of(every) {
            out.push(s);
        }
        std::hint::black_box(&s);
        (ns / steps as f64, out)
    }
}

/// The generic loop's trajectory of the fair reference's run: (t, x) every `every` steps, and
/// the reaching time.
/// (t, x) samples of a trajectory.
type Samples = Vec<(f64, [f64; 3])>;

fn generic_trajectory(v: &Value, steps: u64, every: u64) -> (Samples, Option<f64>, f64) {
    let mut v = v.clone();
    let sim = &mut v["simulation"];
    sim["max_trace_points"] = json!(steps / every + 2);
    let prepared = prepare(&request(&v)).expect("design");
    let o = pool(1).install(|| prepared.run(&no_progress));
    let r = &o.batch.runs[0];
    let tr = &r.traces;
    assert_eq!(tr.stride, every, "trace stride");
    let pts = (0..tr.t.len()).map(|i| (tr.t[i], [tr.x.row(i)[0], tr.x.row(i)[1], tr.x.row(i)[2]])).collect();
    (pts, r.metrics.reaching_time, r.metrics.band)
}

/// ns/step of the fair reference (best of `REPS`) and the largest deviation of x from the generic
/// loop before and after σ reaches the band.
fn fair_reference(steps: u64, delta: f64) -> (f64, f64, f64, Option<f64>) {
    let mut v = example("matched");
    let sim = &mut v["simulation"];
    sim["horizon"] = json!(steps as f64 * 1e-4);
    sim["step"] = json!(1e-4);
    sim["controller"] = json!("ftsmc");
    sim["record_runs"] = json!(0);
    sim["monte_carlo"] = Value::Null;
    sim["delta"] = json!(delta);
    sim["delay"] = json!({"kind": "constant", "d": 0.5});
    sim["scenarios"] = json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    let fair = Fair::new(&v);
    let every = 1000;
    let (mut best, mut traj) = (f64::INFINITY, Vec::new());
    for _ in 0..REPS {
        let (ns, tr) = pool(1).install(|| fair.run(steps as usize, 1e-4, 0.5, every as usize));
        best = best.min(ns);
        traj = tr;
    }
    let (generic, reach, _band) = generic_trajectory(&v, steps, every);
    let (mut before, mut after) = (0.0f64, 0.0f64);
    for (i, s) in traj.iter().enumerate() {
        let Some(&(t, x)) = generic.get(i) else { break };
        let dev = (0..3).map(|j| (x[j] - s[j]).abs()).fold(0.0, f64::max);
        if reach.is_some_and(|r| t >= r) {
            after = after.max(dev);
        } else {
            before = before.max(dev);
        }
    }
    (best, before, after, reach)
}

fn main() {
    let quick = std::env::var("FTSMC_BENCH_QUICK").is_ok_and(|v| v != "0");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "ftsmc-studio simulator benchmark ({} mode, {cores} cores visible, rayon default pool {} threads)",
        if quick { "quick" } else { "full" },
        rayon::current_num_threads()
    );

    println!(
        "\n1. ns per RK4 step (full closed loop incl. delay history and metrics; 1 thread; adversarial Σ, Σd, ζ; best of {REPS})"
    );
    let steps = if quick { 20_000 } else { 200_000 };
    let only_n3 = std::env::var("FTSMC_BENCH_N3_ONLY").is_ok();
    let mut n3 = None;
    let cases = if only_n3 {
        vec![(3, example("matched"))]
    } else {
        vec![(3, example("matched")), (6, generated(6)), (12, generated(12))]
    };
    for (n, v) in cases {
        let (ns, cpu, valid, done) = ns_per_step(v, steps, REPS);
        if n == 3 {
            n3 = Some(cpu.min(ns));
        }
        println!(
            "   n = {n:2}: {cpu:7.1} ns/step thread CPU time ({ns:.1} wall) over {done} steps (design {})",
            if valid { "valid" } else { "NOT valid, run anyway" }
        );
    }
    let base =
        (0..3).map(|_| hand_written_baseline(if quick { 200_000 } else { 2_000_000 })).fold(f64::INFINITY, f64::min);
    println!(
        "   calibration: a hand-written fixed-size Rust RK4 of a 3-state delayed sign-controlled loop runs at {base:.1} ns/step here, now"
    );
    let (fair, dev_before, dev_after, reach) = fair_reference(steps, 0.0);
    println!(
        "   fair reference: a hand-written fixed-size RK4 of the same closed loop (matched, adversarial Σ, Σd, ζ; observer (12), η (18), controller (22); Hermite history of x, ẑ) runs at {fair:.1} ns/step thread CPU time"
    );
    println!(
        "   fair reference vs generic loop, max |Δx| every 1000 steps: {dev_before:.2e} before σ reaches the band (t < {}), {dev_after:.2e} after (δ = 0: there the discontinuous σ/‖σ‖ can amplify rounding differences up to the chattering amplitude)",
        reach.map_or("never".to_string(), |r| format!("{r:.4} s"))
    );
    let (_, bl_before, bl_after, _) = fair_reference(steps.min(50_000), 0.05);
    println!(
        "   same with a boundary layer δ = 0.05 (continuous control), first {} steps: max |Δx| {:.2e}",
        steps.min(50_000),
        bl_before.max(bl_after)
    );
    let (pg, pf, pr) = paired(steps);
    println!(
        "   paired (generic n = 3 and fair reference alternating, {REPS} pairs): best {pg:.1} vs {pf:.1} ns/step → {:.2}×; median of the pair ratios {pr:.2}× (the issue aims at 1.5×)",
        pg / pf
    );
    if let Some(ns) = n3 {
        println!("   n = 3 vs the fair reference (separate runs above): {:.2}×", ns / fair);
        println!("   n = 3 vs that calibration loop: {:.2}×", ns / base);
        println!(
            "   n = 3 (CPU time) vs the reference C fixed-step RK4 of a 3-state delayed sign-controlled loop (≈ {C_REFERENCE_NS_PER_STEP} ns/step, a figure from NOTES.md, not measured here): {:.2}×",
            ns / C_REFERENCE_NS_PER_STEP
        );
    }

    if only_n3 {
        return;
    }
    println!("\n2. batches of the examples (4 scenarios × Monte Carlo, default pool)");
    let (per, horizon, h) = if quick { (25, 1.0, 1e-4) } else { (250, 10.0, 1e-4) };
    for name in ["matched", "mismatched"] {
        let (runs, el, steps) = batch(name, per, horizon, h, None);
        println!(
            "   {name:10}: {runs} runs × T = {horizon} s at h = {h:e} ({steps} steps) in {el:.2} s → {:.1} trajectories/s, {:.1} ns/step/thread-equivalent {:.1} ns/step wall",
            runs as f64 / el,
            el * 1e9 * rayon::current_num_threads() as f64 / steps as f64,
            el * 1e9 / steps as f64
        );
    }
    match peak_rss_mib() {
        Some(m) => println!("   peak resident memory (VmHWM) so far: {m:.1} MiB"),
        None => println!("   peak resident memory: /proc/self/status not readable"),
    }

    println!("\n3. scaling over threads (matched, 4 scenarios × Monte Carlo, T = {} s)", if quick { 0.5 } else { 2.0 });
    let (per, horizon) = if quick { (5, 0.5) } else { (25, 2.0) };
    let mut base = None;
    for k in [1, 2] {
        if k > cores {
            break;
        }
        let (runs, el, _) = batch("matched", per, horizon, 1e-4, Some(k));
        let b = *base.get_or_insert(el);
        println!(
            "   {k} thread(s): {runs} runs in {el:.2} s → {:.1} trajectories/s, speed-up {:.2}×",
            runs as f64 / el,
            b / el
        );
    }
    if let Some(m) = peak_rss_mib() {
        println!("\npeak resident memory (VmHWM): {m:.1} MiB");
    }
}
