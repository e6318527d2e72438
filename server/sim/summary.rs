//! The summary of a batch (SPEC §8, "Result"): min / median / max / count of each numeric
//! metric of [`super::metrics`] over the runs that have it, the fraction of runs that reached
//! the band at all and within the bound ‖σ(0)‖/α of Theorems 1/2, the numbers of diverged and
//! outside-theory runs, the e0 that would cover every run's ‖e(0)‖ (Lemmas 4/5), and how many
//! runs broke each of the proofs' assumptions.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::metrics::{Assumption, AssumptionViolation, RunMetrics};
use super::trace::RunResult;

/// What the summary (and the theory note) reads of a run: its metrics, whether it diverged,
/// whether it is outside the theory and why. Implemented by a full [`RunResult`] and by the
/// [`RunDigest`] that `ftsmc-studio merge` reads back from a shard's JSON, so that both go
/// through the same arithmetic in the same order (the merged summary is the same bits).
pub trait RunFacts {
    /// The run's metrics.
    fn metrics(&self) -> &RunMetrics;
    /// Stopped as diverged.
    fn diverged(&self) -> bool;
    /// Not covered by the theory.
    fn outside_theory(&self) -> bool;
    /// Why (batch-wide reasons first).
    fn outside_theory_reasons(&self) -> &[String];
    /// The proofs' assumptions the run broke.
    fn assumption_violations(&self) -> &[AssumptionViolation];
}

/// [`RunFacts`] of a type with the five members of the same names.
macro_rules! run_facts {
    ($t:ty) => {
        impl RunFacts for $t {
            fn metrics(&self) -> &RunMetrics {
                &self.metrics
            }
            fn diverged(&self) -> bool {
                self.diverged
            }
            fn outside_theory(&self) -> bool {
                self.outside_theory
            }
            fn outside_theory_reasons(&self) -> &[String] {
                &self.outside_theory_reasons
            }
            fn assumption_violations(&self) -> &[AssumptionViolation] {
                &self.assumption_violations
            }
        }
    };
}

run_facts!(RunResult);

/// The part of a run's JSON (a member of `runs`) that the summary needs, read back without its
/// traces, scenario or final state. JSON has no NaN or ±∞: the result writes every non-finite
/// number as `null`; a non-optional metric read back as `null` becomes NaN (see
/// [`has_non_finite_summary_input`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RunDigest {
    /// Index in the batch.
    pub index: usize,
    /// The metrics.
    pub metrics: RunMetrics,
    /// Stopped as diverged.
    pub diverged: bool,
    /// Outside the theory.
    pub outside_theory: bool,
    /// Why.
    pub outside_theory_reasons: Vec<String>,
    /// The assumptions broken.
    pub assumption_violations: Vec<AssumptionViolation>,
}

run_facts!(RunDigest);

/// Reads one metric of a run (`None` when the run has no value).
pub type MetricGet = fn(&RunMetrics) -> Option<f64>;

/// The metrics the summary gives min / median / max of, by name, in this order.
pub const SUMMARY_METRICS: [(&str, MetricGet); 17] = [
    ("reaching_time", |m| m.reaching_time),
    ("reaching_time_bound", |m| m.reaching_time_bound),
    ("band", |m| Some(m.band)),
    ("max_e_over_eta", |m| m.max_e_over_eta),
    ("razumikhin.max_ed_over_e", |m| m.razumikhin.max_ed_over_e),
    ("razumikhin.max_zd_over_z", |m| m.razumikhin.max_zd_over_z),
    ("max_z_norm", |m| m.max_z_norm),
    ("final_x_norm", |m| Some(m.final_x_norm)),
    ("peak_ratio", |m| m.peak_ratio),
    ("settling_time", |m| m.settling_time),
    ("peak_u", |m| Some(m.peak_u)),
    ("control_energy", |m| Some(m.control_energy)),
    ("chattering_index", |m| Some(m.chattering_index)),
    ("max_uncertainty_norm", |m| Some(m.max_uncertainty_norm)),
    ("max_delayed_uncertainty_norm", |m| Some(m.max_delayed_uncertainty_norm)),
    ("max_disturbance_ratio", |m| Some(m.max_disturbance_ratio)),
    ("e0_norm", |m| m.e0_norm),
];

/// Whether a number the summary or the theory note reads of this run is NaN or ±∞. JSON has
/// neither (serde_json writes `null`), so such a run read back from JSON is not the same
/// numbers: `ftsmc-studio merge` warns about it.
pub fn has_non_finite_summary_input<R: RunFacts>(run: &R) -> bool {
    SUMMARY_METRICS.iter().any(|(_, get)| get(run.metrics()).is_some_and(|v| !v.is_finite()))
        || run
            .assumption_violations()
            .iter()
            .any(|v| !(v.observed.is_finite() && v.assumed.is_finite() && v.first_t.is_finite()))
}

/// min / median / max of one metric over the runs that have it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Smallest value.
    pub min: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// Largest value.
    pub max: f64,
    /// Number of runs with a value.
    pub count: usize,
}

impl Stats {
    /// Stats of finite values (`None` if there are none).
    pub fn of(mut v: Vec<f64>) -> Option<Stats> {
        v.retain(|x| !x.is_nan());
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let c = v.len();
        let median = if c % 2 == 1 { v[c / 2] } else { 0.5 * (v[c / 2 - 1] + v[c / 2]) };
        Some(Stats { min: v[0], median, max: v[c - 1], count: c })
    }
}

/// How many runs broke each assumption (a run may count under several).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ViolationCounts {
    /// ‖e(0)‖ > e0.
    pub e0: usize,
    /// ‖e_d‖/‖e‖ > β somewhere.
    pub beta: usize,
    /// ‖z_d‖/‖z‖ > ε somewhere.
    pub epsilon: usize,
    /// ‖z‖ > γ somewhere.
    pub gamma: usize,
}

impl ViolationCounts {
    /// Count over `runs`.
    pub fn of<R: RunFacts>(runs: &[R]) -> Self {
        let mut c = Self::default();
        for v in runs.iter().flat_map(|r| r.assumption_violations()) {
            *c.get_mut(v.assumption) += 1;
        }
        c
    }

    fn get_mut(&mut self, a: Assumption) -> &mut usize {
        match a {
            Assumption::E0 => &mut self.e0,
            Assumption::Beta => &mut self.beta,
            Assumption::Epsilon => &mut self.epsilon,
            Assumption::Gamma => &mut self.gamma,
        }
    }
}

/// The summary across the runs of a batch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Runs in the batch.
    pub runs: usize,
    /// Runs stopped as diverged.
    pub diverged: usize,
    /// Runs outside the theory's assumptions.
    pub outside_theory: usize,
    /// Fraction of runs whose σ entered (and stayed in) the band.
    pub reached_fraction: f64,
    /// Fraction of runs that did so within ‖σ(0)‖/α + allowance (`null` without a controller).
    pub reached_within_bound_fraction: Option<f64>,
    /// min/median/max of each metric.
    pub metrics: BTreeMap<&'static str, Stats>,
    /// The smallest constants.e0 that covers every run's ‖e(0)‖ = ‖W^g(φ̂(0) − φ(0))‖ (the
    /// largest of them; `null` without an observer). Lemmas 4/5 need ‖e(0)‖ ≤ e0.
    pub e0_required: Option<f64>,
    /// Runs breaking each of the proofs' assumptions (module doc).
    pub assumption_violations: ViolationCounts,
}

impl Summary {
    /// Summarise `runs` (in batch order; the result is independent of thread count).
    pub fn of<R: RunFacts>(runs: &[R]) -> Summary {
        let n = runs.len();
        let frac = |c: usize| if n > 0 { c as f64 / n as f64 } else { 0.0 };
        let reached = runs.iter().filter(|r| r.metrics().reaching_time.is_some()).count();
        let with_bound: Vec<bool> = runs.iter().filter_map(|r| r.metrics().reached_within_bound).collect();
        let within = (!with_bound.is_empty())
            .then(|| with_bound.iter().filter(|b| **b).count() as f64 / with_bound.len() as f64);
        let mut metrics = BTreeMap::new();
        for (name, get) in SUMMARY_METRICS {
            if let Some(s) = Stats::of(runs.iter().filter_map(|r| get(r.metrics())).collect()) {
                metrics.insert(name, s);
            }
        }
        Summary {
            runs: n,
            diverged: runs.iter().filter(|r| r.diverged()).count(),
            outside_theory: runs.iter().filter(|r| r.outside_theory()).count(),
            reached_fraction: frac(reached),
            reached_within_bound_fraction: within,
            metrics,
            e0_required: runs.iter().filter_map(|r| r.metrics().e0_norm).reduce(f64::max),
            assumption_violations: ViolationCounts::of(runs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_median() {
        let s = Stats::of(vec![3.0, 1.0, 2.0, f64::NAN]).unwrap();
        assert_eq!((s.min, s.median, s.max, s.count), (1.0, 2.0, 3.0, 3));
        let s = Stats::of(vec![4.0, 1.0]).unwrap();
        assert_eq!(s.median, 2.5);
        assert!(Stats::of(vec![]).is_none());
    }
}
