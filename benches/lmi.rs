//! Speed of the LMI layer (`cargo bench --bench lmi`): the observer LMI (17) with
//! J = diag(−1, …, −r) and Jd = 0.3·R, R standard normal (ChaCha8 seed 0, Box–Muller), for
//! r = 2, 4, 8, 16, 32, solved by the studio's interior-point method (`ipm`, the default) and
//! by clarabel with each KKT factorisation it offers here (`faer`, `qdldl`). Prints, per case,
//! the wall time of the whole criterion (model → equilibration → margin program → solver →
//! independent check), the solver's own time and its iterations, best and median of the
//! repetitions. Asserts nothing about time. The same matrices in numpy are what
//! `benches/peers/cvxpy_peer.py` sends to a running studio.

/// The allocator the studio's binary runs with (server/main.rs), so the figures are its own.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use ftsmc_studio::lmi::{KktSolver, LmiSettings, LmiSolver, observer_lmi};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// R with standard normal entries (Box–Muller on ChaCha8, seed 0), column-major.
fn gaussian(r: usize) -> DMatrix<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    DMatrix::from_fn(r, r, |_, _| {
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    })
}

fn main() {
    // Arguments: sizes (`8 16`), `ipm`/`faer`/`qdldl` to time one solver only, `threads=N`.
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let sizes: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let solvers = [
        ("ipm", LmiSolver::Ipm, KktSolver::Faer),
        ("faer", LmiSolver::Clarabel, KktSolver::Faer),
        ("qdldl", LmiSolver::Clarabel, KktSolver::Qdldl),
    ];
    let only: Option<&str> = args.iter().map(String::as_str).find(|a| solvers.iter().any(|s| s.0 == *a));
    let threads: u32 = args.iter().find_map(|a| a.strip_prefix("threads=")?.parse().ok()).unwrap_or(1);
    let sizes = if sizes.is_empty() { vec![2, 4, 8, 16, 32] } else { sizes };
    println!("observer LMI (17), J = diag(-1..-r), Jd = 0.3 R; wall = whole criterion incl. check");
    println!(
        "{:>3} {:>6} {:>10} {:>10} {:>10} {:>5} {:>9} {:>12}",
        "r", "solver", "wall best", "wall med", "solve", "iter", "status", "margin"
    );
    for &r in &sizes {
        let j = DMatrix::from_diagonal(&nalgebra::DVector::from_fn(r, |i, _| -((i + 1) as f64)));
        let jd = gaussian(r) * 0.3;
        for (name, solver, kkt) in solvers {
            if only.is_some_and(|o| o != name) {
                continue;
            }
            if kkt == KktSolver::Qdldl && r > 16 {
                continue; // minutes per solve (the issue's 30 s limit stopped it after 4 iterations)
            }
            let settings = LmiSettings::builder()
                .solver(solver)
                .kkt_solver(kkt)
                .kkt_threads(threads)
                .time_limit_secs(600.0)
                .build();
            let reps = match r {
                0..=8 => 20,
                9..=16 => 5,
                _ => 2,
            };
            let mut walls = Vec::with_capacity(reps);
            let mut last = None;
            for _ in 0..reps {
                let t = Instant::now();
                let res = observer_lmi(&j, &jd, 0.0, &settings);
                walls.push(t.elapsed().as_secs_f64() * 1e3);
                last = Some(res);
            }
            walls.sort_by(f64::total_cmp);
            let Some(res) = last else { continue };
            println!(
                "{r:>3} {:>6} {:>8.2}ms {:>8.2}ms {:>8.2}ms {:>5} {:>9} {:>12.4e}",
                name,
                walls[0],
                walls[walls.len() / 2],
                res.solve_ms,
                res.iterations,
                res.status.as_str(),
                res.margin
            );
        }
    }
}
