//! Speed of the delay analysis (`cargo bench --bench delay`): a full `/api/delay` chart of the
//! classic plant A = [−2 0; 0 −0.9], Ad = [−1 0; −1 −1] (exact map + four criteria, default
//! grid 40, tol 1e-3 s, d_cap 10 s), each criterion's interval search on its own, the exact
//! map alone, and the design of each shipped example with and without its delay charts.
//! Prints figures (best and median of the repetitions); asserts nothing about time.

/// The allocator the studio's binary runs with (server/main.rs), so the figures are its own.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use ftsmc_studio::delay::{ChartSpec, delay_chart, exact_map};
use ftsmc_studio::design::design;
use ftsmc_studio::lmi::{DelayRate, LmiSettings};
use ftsmc_studio::request::{DesignRequest, DesignRequestDto};
use nalgebra::dmatrix;

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64) {
    let mut ms: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    (ms[0], ms[ms.len() / 2])
}

fn main() {
    let (a, ad) = (dmatrix![-2.0, 0.0; 0.0, -0.9], dmatrix![-1.0, 0.0; -1.0, -1.0]);
    let spec =
        ChartSpec { rate: DelayRate::Bounded(0.0), d_cap: 10.0, tol_secs: 1e-3, grid: 40, lmi: LmiSettings::default() };
    println!("threads: {}", rayon::current_num_threads());
    let (best, med) = time(5, || delay_chart(&a, &ad, None, &spec));
    println!("full /api/delay chart, classic plant, 4 criteria: best {best:.1} ms, median {med:.1} ms");
    let chart = delay_chart(&a, &ad, None, &spec);
    for c in &chart.certified {
        println!(
            "  {:<36} h_max {:.4} s  {:>3} solves  search {:.1} ms (solver {:.1} ms)",
            c.criterion, c.h_max, c.solves, c.search_ms, c.solve_ms
        );
    }
    let (best, med) = time(20, || exact_map(&a, &ad, 10.0));
    println!("exact map alone: best {best:.3} ms, median {med:.3} ms");
    for e in ftsmc_studio::examples::EXAMPLES {
        let mut v: serde_json::Value = serde_json::from_str(e.json).expect("example");
        let run = |v: &serde_json::Value| {
            let dto: DesignRequestDto = serde_json::from_value(v.clone()).expect("dto");
            design(&DesignRequest::try_from(dto).expect("request")).expect("design")
        };
        let (with_best, with_med) = time(3, || run(&v));
        v["options"] = serde_json::json!({"delay_chart": false});
        let (without_best, without_med) = time(3, || run(&v));
        println!(
            "design {:<22} with delay charts: best {with_best:.0} ms (median {with_med:.0}); without: best {without_best:.0} ms (median {without_med:.0})",
            e.id
        );
    }
}
