//! Batches: scenarios × Monte Carlo runs, in parallel with rayon (SPEC §8).
//!
//! Run i of the batch is scenario ⌊i/R⌋, Monte Carlo index i mod R (R = `monte_carlo.runs`, 1
//! without Monte Carlo). Its generator is ChaCha20 seeded with `scenario.seed` (XOR a SplitMix64
//! mix of `monte_carlo.seed` under Monte Carlo) on stream = the Monte Carlo index: a function of
//! the request and the run index only, so results are bit-identical for any number of threads.
//! The batch runs on the current rayon pool (callers may install their own); results are
//! collected in batch order and the summary is computed sequentially from them. A diverging
//! run is stopped and marked; the others go on.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use super::closed_loop::run_one;
use super::model::{Model, RunPlan};
use super::request::SimulationSpec;
use super::summary::Summary;
use super::trace::{RecordedRun, RunResult};

/// Progress of a batch: runs finished so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BatchProgress {
    /// Runs finished.
    pub done_runs: usize,
    /// Runs in the batch.
    pub total_runs: usize,
}

/// The runs of a batch and their summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BatchResult {
    /// Every run, in batch order.
    pub runs: Vec<RunResult>,
    /// min/median/max across runs.
    pub summary: Summary,
}

/// SplitMix64 finaliser (decorrelates nearby seeds).
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The runs of a batch, in order.
pub fn plans(spec: &SimulationSpec) -> Vec<RunPlan> {
    let mut out = Vec::with_capacity(spec.total_runs());
    for (si, sc) in spec.scenarios.iter().enumerate() {
        match spec.monte_carlo {
            None => out.push(RunPlan {
                index: out.len(),
                scenario_index: si,
                monte_carlo_index: None,
                seed: sc.seed,
                stream: 0,
            }),
            Some(mc) => {
                let seed = sc.seed ^ mix64(mc.seed);
                for r in 0..mc.runs {
                    out.push(RunPlan {
                        index: out.len(),
                        scenario_index: si,
                        monte_carlo_index: Some(r),
                        seed,
                        stream: r as u64,
                    });
                }
            }
        }
    }
    out
}

/// Run every plan on the current rayon pool; the first `spec.record_runs` runs keep full
/// traces for the recording.
pub fn run_batch(
    model: &Model,
    spec: &SimulationSpec,
    plans: &[RunPlan],
    batch_reasons: &[String],
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> (BatchResult, Vec<RecordedRun>) {
    let total = plans.len();
    let done = AtomicUsize::new(0);
    let results: Vec<(RunResult, Option<RecordedRun>)> = plans
        .par_iter()
        .with_max_len(1)
        .map(|plan| {
            let r = run_one(model, spec, plan, plan.index < spec.record_runs, batch_reasons);
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(BatchProgress { done_runs: d, total_runs: total });
            r
        })
        .collect();
    let mut runs = Vec::with_capacity(total);
    let mut recorded = Vec::new();
    for (r, rec) in results {
        runs.push(r);
        if let Some(rec) = rec {
            recorded.push(rec);
        }
    }
    let summary = Summary::of(&runs);
    (BatchResult { runs, summary }, recorded)
}
