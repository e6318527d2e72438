//! Speed of the Pareto set of output surfaces (`cargo bench --bench surfaces`): for every
//! built-in example with an output surface, the wall time of `surfaces::surfaces` (the front
//! search plus the full design of each candidate) with the delay charts on (the default: each
//! candidate's `certified_delay` comes from its sliding-motion chart) and off
//! (`options.delay_chart = false`: `certified_delay` is then null), beside one default design
//! with and without its charts. Best and median of the repetitions; asserts nothing about time.

use std::time::Instant;

use ftsmc_studio::design::design;
use ftsmc_studio::request::{DesignRequest, DesignRequestDto};
use ftsmc_studio::surfaces::surfaces;

fn time_ms(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let reps: usize = std::env::args().skip(1).find_map(|a| a.strip_prefix("reps=")?.parse().ok()).unwrap_or(3);
    println!("POST /api/surfaces' computation per example ({reps} repetitions; best / median)");
    println!(
        "{:<22} {:>6} {:>6} {:>18} {:>18} {:>16} {:>16}",
        "example", "cands", "evals", "surfaces (charts)", "surfaces (none)", "design (charts)", "design (none)"
    );
    for e in ftsmc_studio::examples::EXAMPLES {
        let Ok(dto) = serde_json::from_str::<DesignRequestDto>(e.json) else { continue };
        let Ok(req) = DesignRequest::try_from(dto) else { continue };
        let mut plain = req.clone();
        plain.delay_chart = false;
        let Ok(set) = surfaces(&req) else {
            println!(
                "{:<22} (no output-surface family: {})",
                e.id,
                surfaces(&req).err().map(|x| x.to_string()).unwrap_or_default()
            );
            continue;
        };
        let with = time_ms(reps, || {
            let _ = surfaces(&req);
        });
        let without = time_ms(reps, || {
            let _ = surfaces(&plain);
        });
        let d_with = time_ms(reps, || {
            let _ = design(&req);
        });
        let d_without = time_ms(reps, || {
            let _ = design(&plain);
        });
        let cell = |(b, m): (f64, f64)| format!("{b:>7.1} / {m:>7.1} ms");
        println!(
            "{:<22} {:>6} {:>6} {:>18} {:>18} {:>16} {:>16}",
            e.id,
            set.candidates.len(),
            set.evaluations,
            cell(with),
            cell(without),
            cell(d_with),
            cell(d_without)
        );
    }
}
