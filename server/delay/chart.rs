//! The delay chart of x' = A x + Ad x(t − d(t)): the exact stability map beside every
//! criterion's certified intervals, in one document (`POST /api/delay`, `ftsmc-studio delay`,
//! and the design report's `sliding.delay_chart` / `observer.delay_chart`).
//!
//! * `exact` — for a constant delay (τD = 0) the true stability set from the imaginary-axis
//!   crossings ([`super::exact`]); a time-varying delay has no such exact reference
//!   (`applies: false`).
//! * `certified` — one entry per criterion ([`crate::lmi::certified_intervals`]): for τD = 0
//!   `jensen_constant_delay`, `wirtinger_constant_delay`, and the two time-varying criteria
//!   at rate 0; for τD > 0 or an unknown rate the two time-varying ones,
//!   `jensen_rcc_time_varying_delay` (Park, Ko & Jeong 2011) and
//!   `wirtinger_rcc_time_varying_delay` (Seuret & Gouaisbaut 2013). With uncertainty data
//!   (the designed sliding motion, SPEC §6) the robust S-procedure versions are added.
//! * `comparison` — per criterion, how much of the exactly stable part of [0, d_cap] it
//!   certifies, and a loud flag if it ever certified a delay the exact map calls unstable
//!   (which would be a bug: a certificate is a proof).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::exact::{ExactMap, exact_map};
use super::request::TauD;
use crate::lmi::intervals::certified_intervals_deciding;
use crate::lmi::{self, CertifiedIntervals, Claim, DelayRate, LmiSettings, SlidingData};

/// Settings of a delay chart.
#[derive(Debug, Clone, PartialEq)]
pub struct ChartSpec {
    /// Bound on d'(t).
    pub rate: DelayRate,
    /// Upper end of the delays examined (seconds, the model's time unit).
    pub d_cap: f64,
    /// Refinement tolerance of interval ends (seconds).
    pub tol_secs: f64,
    /// Grid points of each criterion's scan.
    pub grid: usize,
    /// LMI settings.
    pub lmi: LmiSettings,
}

/// How one criterion compares with the exact map (constant delay only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    /// The criterion.
    pub criterion: String,
    /// Total length of its certified intervals (s).
    pub certified_secs: f64,
    /// Total length of the exactly stable part of [0, d_cap] (s).
    pub stable_secs: f64,
    /// certified_secs / stable_secs (1 = the criterion certifies everything stable).
    pub fraction: f64,
    /// Whether any certified interval reaches into an exactly unstable delay (a bug if true).
    pub certifies_unstable: bool,
}

/// The document of the module doc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayChart {
    /// τD, or `"unknown"`.
    pub tau_d: TauD,
    /// Upper end of the delays examined.
    pub d_cap: f64,
    /// Refinement tolerance.
    pub tol_secs: f64,
    /// The exact stability map (constant delay), or why it does not apply.
    pub exact: ExactEntry,
    /// One entry per criterion.
    pub certified: Vec<CertifiedIntervals>,
    /// Certified against exact, per criterion (constant delay only).
    pub comparison: Vec<Coverage>,
    /// Wall-clock time of the whole chart (ms).
    pub chart_ms: f64,
    /// Notes.
    pub notes: Vec<String>,
}

/// `exact` of the document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ExactEntry {
    /// The map (its `applies` says whether it could be computed).
    Map(ExactMap),
    /// Not applicable (time-varying delay) or not computable, and why.
    NotApplicable {
        /// Always false.
        applies: bool,
        /// Why.
        reason: String,
    },
}

fn total(intervals: &[[f64; 2]]) -> f64 {
    intervals.iter().map(|iv| (iv[1] - iv[0]).max(0.0)).sum()
}

/// Length of the overlap of [lo, hi] with the exactly stable intervals.
fn stable_overlap(map: &ExactMap, lo: f64, hi: f64) -> f64 {
    map.stable_intervals
        .iter()
        .map(|(a, b)| {
            let b = b.unwrap_or(map.d_cap);
            (hi.min(b) - lo.max(*a)).max(0.0)
        })
        .sum()
}

fn compare(map: &ExactMap, c: &CertifiedIntervals) -> Coverage {
    let stable_secs = stable_overlap(map, 0.0, map.d_cap);
    let certified_secs = total(&c.intervals);
    let inside: f64 = c.intervals.iter().map(|iv| stable_overlap(map, iv[0], iv[1])).sum();
    // An interval end found by the crossing computation and one found by bisection agree to
    // rounding; only a real excursion (beyond 1e-9 relative) counts.
    let slack = 1e-9 * map.d_cap.max(1.0);
    Coverage {
        criterion: c.criterion.clone(),
        certified_secs,
        stable_secs,
        fraction: if stable_secs > 0.0 { certified_secs / stable_secs } else { 0.0 },
        certifies_unstable: certified_secs - inside > slack * (1 + c.intervals.len()) as f64,
    }
}

/// Delays no sound criterion can certify, read off the exact map of the constant delay: the
/// searches skip them ([`lmi::certified_intervals_pruned`]). A boundary of the stable set counts
/// with a slack of `tol_secs + 10⁻⁶·h`, so a delay the crossing computation places just
/// outside the stable set by rounding is still solved. Without a decided map nothing is
/// skipped. For a time-varying delay (τD > 0 or an unknown rate) the same map rules out
/// [`Claim::UpTo`] at every h past the first unstable constant delay: a constant delay
/// d(t) ≡ h₀ ≤ h has d' = 0 and is one of the delays such a criterion covers.
struct Uncertifiable {
    /// The exactly stable intervals (hi = d_cap where the map says "up to the cap").
    stable: Vec<(f64, f64)>,
    tol_secs: f64,
}

impl Uncertifiable {
    fn from_map(m: &ExactMap, tol_secs: f64) -> Option<Self> {
        m.applies.then(|| Self {
            stable: m.stable_intervals.iter().map(|&(lo, hi)| (lo, hi.unwrap_or(f64::INFINITY))).collect(),
            tol_secs,
        })
    }

    /// From the chart's `exact` entry (constant delay), or else from the constant-delay map
    /// computed here (time-varying delay: only [`Claim::UpTo`] searches exist then).
    fn for_chart(exact: &ExactEntry, a: &DMatrix<f64>, ad: &DMatrix<f64>, d_cap: f64, tol_secs: f64) -> Option<Self> {
        match exact {
            ExactEntry::Map(m) => Self::from_map(m, tol_secs),
            ExactEntry::NotApplicable { .. } => exact_map(a, ad, d_cap).ok().and_then(|m| Self::from_map(&m, tol_secs)),
        }
    }

    fn slack(&self, h: f64) -> f64 {
        self.tol_secs + 1e-6 * h
    }

    /// [`Claim::Exactly`]: h lies outside every stable interval.
    fn exactly(&self, h: f64) -> bool {
        let s = self.slack(h);
        !self.stable.iter().any(|&(lo, hi)| h > lo - s && h < hi + s)
    }

    /// [`Claim::UpTo`]: [0, h] reaches past the first unstable delay. When the system is not
    /// stable at delay 0 (no stable interval starts there: decided from the roots of
    /// det(sI − A − Ad), not from a crossing), [0, h] holds an unstable delay for every h, and
    /// no slack applies.
    fn up_to(&self, h: f64) -> bool {
        match self.stable.first() {
            Some(&(lo, hi)) if lo <= self.slack(0.0) => h >= hi + self.slack(h),
            _ => true,
        }
    }
}

/// [`lmi::max_delay_jensen`] of x' = A x + Ad x(t − d(t)) without solving the delays the
/// constant-delay exact map rules out (see [`Uncertifiable`]; the same result whenever the
/// criterion is sound): the design's `sliding.delay_dependent`.
pub fn max_delay_jensen(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    tau_d: f64,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
) -> lmi::DelayBoundResult {
    let skip = exact_map(a, ad, d_cap).ok().and_then(|m| Uncertifiable::from_map(&m, tol_secs));
    lmi::max_delay_jensen_pruned(a, ad, tau_d, settings, tol_secs, d_cap, &|h| {
        skip.as_ref().is_some_and(|u| u.up_to(h))
    })
}

/// [`max_delay_jensen`] (constant delay for τD = 0, time-varying with d' ≤ τD otherwise) read
/// from a chart of the same plant, τD, cap and tolerance, made with the LMI settings the
/// bisection would use — when the chart's entry of that criterion certified the cap. Both
/// searches then made the same single solve: [`Claim::UpTo`] begins with the criterion at
/// the cap, solved to optimality, under the same exact-map predicate
/// ([`Uncertifiable::for_chart`] is [`Uncertifiable::from_map`] of the same map), and
/// stops when it certifies. So this is the bisection's result, without solving it again.
/// `None` (search instead) in every other case: the two searches' grids differ below the
/// cap, and the bisection refuses some ranges the chart searches
/// ([`lmi::delay_dependent::bisection_range_error`]: d_cap / tol_secs > 10⁹).
pub fn max_delay_jensen_at_cap(
    chart: &DelayChart,
    tau_d: f64,
    tol_secs: f64,
    d_cap: f64,
) -> Option<lmi::DelayBoundResult> {
    if lmi::delay_dependent::bisection_range_error(tol_secs, d_cap).is_some() {
        return None;
    }
    let rate = DelayRate::Bounded(tau_d);
    let name = lmi::delay_dependent::jensen_criterion(tau_d);
    let same_search = chart.tau_d == TauD::from(rate) && chart.d_cap == d_cap && chart.tol_secs == tol_secs;
    let entry = chart.certified.iter().find(|c| c.criterion == name && c.claim == Claim::UpTo)?;
    (same_search && entry.hit_cap && entry.solves == 1 && entry.result.is_feasible())
        .then(|| lmi::DelayBoundResult::from_search(entry.clone(), rate))
}

/// Whether a chart of x' = A x + Ad x(t − d) to `d_cap` can certify a claim on [0, d_cap]: false
/// when the constant-delay exact map has an unstable delay in it (no sound criterion
/// certifies the cap then, [`Uncertifiable::up_to`]), true otherwise — also when the map
/// cannot be computed. The design asks it to know, before its chart, whether the chart could
/// stand in for the delay-dependent bisection ([`max_delay_jensen_at_cap`]).
pub fn cap_may_be_certified(a: &DMatrix<f64>, ad: &DMatrix<f64>, d_cap: f64, tol_secs: f64) -> bool {
    exact_map(a, ad, d_cap).ok().and_then(|m| Uncertifiable::from_map(&m, tol_secs)).is_none_or(|u| !u.up_to(d_cap))
}

/// The search of one criterion `f(h, settings)`, skipping what `skip` rules out: the scan
/// and bisection points in decide mode ([`LmiSettings::stop_when_certified`]), the reported
/// results with the chart's settings ([`lmi::intervals::certified_intervals_deciding`]).
fn search(
    name: &str,
    claim: Claim,
    spec: &ChartSpec,
    skip: Option<&Uncertifiable>,
    f: &SolveFn<'_>,
) -> CertifiedIntervals {
    let (d_cap, tol, grid) = (spec.d_cap, spec.tol_secs, spec.grid);
    let deciding = LmiSettings { stop_when_certified: true, ..spec.lmi.clone() };
    let decide = |h: f64, candidate: Option<&std::sync::Arc<lmi::Candidate>>| {
        f(h, &LmiSettings { candidate: candidate.cloned(), ..deciding.clone() })
    };
    let optimal = |h: f64| f(h, &spec.lmi);
    let uncertifiable = |h: f64| match (skip, claim) {
        (None, _) => false,
        (Some(u), Claim::UpTo) => u.up_to(h),
        (Some(u), Claim::Exactly) => u.exactly(h),
    };
    certified_intervals_deciding(name, claim, d_cap, tol, grid, &decide, &optimal, &uncertifiable)
}

/// A criterion's LMI at delay h with the given settings.
type SolveFn<'a> = dyn Fn(f64, &LmiSettings) -> lmi::LmiResult + Sync + 'a;

/// One criterion's search of a chart: its name, claim, solve `f(h, settings)`, and its
/// relative cost (a rank used to schedule the searches, never to change a result).
struct Entry<'a> {
    name: &'static str,
    claim: Claim,
    cost: u8,
    f: Box<SolveFn<'a>>,
}

/// Every entry's search, returned in the entries' order. The searches are independent and
/// run on rayon's pool in decreasing `cost` as workers free up (`scope_fifo`: the oldest
/// task first, on the spawning worker and on thieves alike), so the costliest criteria —
/// the Wirtinger + reciprocally convex ones, whose single solve at the cap can take longer
/// than all the others together — start first instead of last. Each result is the same on
/// any schedule and thread count; only the wall time changes.
fn search_all(entries: &[Entry<'_>], spec: &ChartSpec, skip: Option<&Uncertifiable>) -> Vec<CertifiedIntervals> {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(entries[i].cost));
    let slots: Vec<std::sync::OnceLock<CertifiedIntervals>> =
        entries.iter().map(|_| std::sync::OnceLock::new()).collect();
    rayon::scope_fifo(|scope| {
        for &i in &order {
            let (e, slot) = (&entries[i], &slots[i]);
            scope.spawn_fifo(move |_| {
                let _ = slot.set(search(e.name, e.claim, spec, skip, e.f.as_ref()));
            });
        }
    });
    slots
        .into_iter()
        .zip(entries)
        // Every slot is set once the scope ends (a panic in a task propagates); a missing one
        // would be searched here, to the same result.
        .map(|(slot, e)| slot.into_inner().unwrap_or_else(|| search(e.name, e.claim, spec, skip, e.f.as_ref())))
        .collect()
}

/// The robust (S-procedure) criteria for the uncertain sliding motion `data` (its nominal
/// part is the chart's A, Ad, so the exact map's unstable delays are uncertifiable too).
fn robust_entries<'a>(data: &'a SlidingData, spec: &ChartSpec) -> [Entry<'a>; 2] {
    let rate = spec.rate;
    [
        Entry {
            name: "robust_jensen_rcc_time_varying_delay",
            claim: Claim::UpTo,
            cost: 2,
            f: Box::new(move |h, s| lmi::robust_jensen_rcc_time_varying_delay(data, h, rate, s)),
        },
        Entry {
            name: "robust_wirtinger_rcc_time_varying_delay",
            claim: Claim::UpTo,
            cost: 5,
            f: Box::new(move |h, s| lmi::robust_wirtinger_rcc_time_varying_delay(data, h, rate, s)),
        },
    ]
}

/// The comparison with the exact map and the chart's notes.
fn compare_all(exact: &ExactEntry, certified: &[CertifiedIntervals], d_cap: f64) -> (Vec<Coverage>, Vec<String>) {
    let mut notes = Vec::new();
    let comparison: Vec<Coverage> = match exact {
        ExactEntry::Map(m) if m.applies => certified.iter().map(|c| compare(m, c)).collect(),
        _ => Vec::new(),
    };
    for c in comparison.iter().filter(|c| c.certifies_unstable) {
        notes.push(format!(
            "BUG: {} certifies a delay the exact map calls unstable — do not trust this chart; please report it",
            c.criterion
        ));
    }
    if let ExactEntry::Map(m) = exact {
        if m.applies && !m.stable_intervals.is_empty() {
            if let Some(best) = comparison.iter().map(|c| c.fraction).reduce(f64::max) {
                if best < 1.0 - 1e-3 {
                    notes.push(format!(
                        "stable but not certified: the best criterion certifies {:.1} % of the exactly stable delays in [0, {d_cap}]",
                        100.0 * best
                    ));
                }
            }
        }
    }
    (comparison, notes)
}

/// `chart` (of the nominal motion) with the robust criteria for the uncertain one added —
/// the same document as [`delay_chart`] with `robust`, without solving the nominal
/// criteria again.
pub fn with_robust(mut chart: DelayChart, data: &SlidingData, spec: &ChartSpec) -> DelayChart {
    let started = std::time::Instant::now();
    let skip = Uncertifiable::for_chart(&chart.exact, &data.a, &data.ad, spec.d_cap, spec.tol_secs);
    chart.certified.extend(search_all(&robust_entries(data, spec), spec, skip.as_ref()));
    let (comparison, notes) = compare_all(&chart.exact, &chart.certified, chart.d_cap);
    chart.comparison = comparison;
    chart.notes = notes;
    chart.chart_ms += started.elapsed().as_secs_f64() * 1e3;
    chart
}

/// The nominal chart inside a chart computed with `robust` entries ([`delay_chart`] with
/// `Some`): the same chart without the `robust_*` criteria, its comparison and notes
/// recomputed — equal to `delay_chart(a, ad, None, spec)` but for the timing, since every
/// criterion's search is the same either way. The design computes both in one call, the
/// robust criteria beside the nominal ones.
pub fn without_robust(chart: &DelayChart) -> DelayChart {
    let certified: Vec<CertifiedIntervals> =
        chart.certified.iter().filter(|c| !c.criterion.starts_with("robust_")).cloned().collect();
    let (comparison, notes) = compare_all(&chart.exact, &certified, chart.d_cap);
    DelayChart { certified, comparison, notes, exact: chart.exact.clone(), ..*chart }
}

/// The chart of x' = A x + Ad x(t − d(t)); with `robust` (the designed sliding motion's
/// uncertainty, same A, Ad) the robust criteria are added.
pub fn delay_chart(a: &DMatrix<f64>, ad: &DMatrix<f64>, robust: Option<&SlidingData>, spec: &ChartSpec) -> DelayChart {
    let started = std::time::Instant::now();
    let (rate, d_cap, tol) = (spec.rate, spec.d_cap, spec.tol_secs);
    let constant = rate == DelayRate::Bounded(0.0);
    let exact = if constant {
        match exact_map(a, ad, d_cap) {
            Ok(m) => ExactEntry::Map(m),
            Err(e) => ExactEntry::NotApplicable { applies: false, reason: e.to_string() },
        }
    } else {
        ExactEntry::NotApplicable {
            applies: false,
            reason: "the exact map is computed for a constant delay (tau_d = 0) only".into(),
        }
    };
    let skip = Uncertifiable::for_chart(&exact, a, ad, d_cap, tol);
    let skip = skip.as_ref();
    // The criteria, in the order of the document (cost: the scheduling rank of search_all).
    let mut entries: Vec<Entry<'_>> = Vec::new();
    if constant {
        entries.push(Entry {
            name: "jensen_constant_delay",
            claim: Claim::UpTo,
            cost: 1,
            f: Box::new(|h, s| lmi::jensen_constant(a, ad, h, s)),
        });
        entries.push(Entry {
            name: "wirtinger_constant_delay",
            claim: Claim::Exactly,
            cost: 3,
            f: Box::new(|h, s| lmi::wirtinger_constant(a, ad, h, s)),
        });
    }
    entries.push(Entry {
        name: "jensen_rcc_time_varying_delay",
        claim: Claim::UpTo,
        cost: 2,
        f: Box::new(|h, s| lmi::jensen_rcc_time_varying_delay(a, ad, h, rate, s)),
    });
    entries.push(Entry {
        name: "wirtinger_rcc_time_varying_delay",
        claim: Claim::UpTo,
        cost: 4,
        f: Box::new(|h, s| lmi::wirtinger_rcc_time_varying_delay(a, ad, h, rate, s)),
    });
    if let Some(data) = robust {
        entries.extend(robust_entries(data, spec));
    }
    let certified = search_all(&entries, spec, skip);
    let (comparison, notes) = compare_all(&exact, &certified, d_cap);
    DelayChart {
        tau_d: rate.into(),
        d_cap,
        tol_secs: tol,
        exact,
        certified,
        comparison,
        chart_ms: started.elapsed().as_secs_f64() * 1e3,
        notes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    fn chart(tol_secs: f64, d_cap: f64) -> DelayChart {
        let spec = ChartSpec { rate: DelayRate::Bounded(0.0), d_cap, tol_secs, grid: 16, lmi: LmiSettings::default() };
        // |ad| < |a|: stable for every constant delay, so Jensen certifies the cap.
        delay_chart(&dmatrix![-1.0], &dmatrix![0.3], None, &spec)
    }

    /// The bound read from a chart that certified the cap is the bisection's; a range the
    /// bisection refuses (d_cap / tol_secs > 10⁹) is not read from the chart, even though the
    /// chart searched it.
    #[test]
    fn the_bound_at_the_cap_is_the_bisections_or_none() {
        let (a, ad, s) = (dmatrix![-1.0], dmatrix![0.3], LmiSettings::default());
        let c = chart(1e-3, 10.0);
        let got = max_delay_jensen_at_cap(&c, 0.0, 1e-3, 10.0).expect("the chart certified the cap");
        let alone = max_delay_jensen(&a, &ad, 0.0, &s, 1e-3, 10.0);
        assert_eq!((got.h_max, got.hit_cap, got.solves), (alone.h_max, alone.hit_cap, alone.solves));
        assert_eq!((got.h_max, got.result.margin), (10.0, alone.result.margin));
        // Another cap or tolerance than the chart's: not read from it.
        assert!(max_delay_jensen_at_cap(&c, 0.0, 1e-3, 5.0).is_none());
        assert!(max_delay_jensen_at_cap(&c, 0.0, 2e-3, 10.0).is_none());
        assert!(max_delay_jensen_at_cap(&c, 0.1, 1e-3, 10.0).is_none(), "another τD");
        // Too fine for the bisection: it refuses, so the chart's certificate is not its answer.
        let fine = chart(1e-9, 10.0);
        assert!(fine.certified.iter().any(|e| e.criterion == "jensen_constant_delay" && e.hit_cap));
        assert!(max_delay_jensen_at_cap(&fine, 0.0, 1e-9, 10.0).is_none());
        assert!(!max_delay_jensen(&a, &ad, 0.0, &s, 1e-9, 10.0).certified);
    }

    /// The cap can be certified exactly when the exact map is stable up to it. x' = −x +
    /// 0.3 x(t − d) is stable for every delay (|0.3| < 1). x' = −x − 2x(t − d) is stable at
    /// d = 0 (s = −3) and crosses at s = iω with 1 + 2cos ωd = 0, ω = 2 sin ωd, so ω = √3 and
    /// ωd = 2π/3: d = 2π/(3√3) ≈ 1.209. x' = x is unstable at d = 0.
    #[test]
    fn the_cap_is_certifiable_only_below_the_first_unstable_delay() {
        assert!(cap_may_be_certified(&dmatrix![-1.0], &dmatrix![0.3], 10.0, 1e-3));
        let (a, ad) = (dmatrix![-1.0], dmatrix![-2.0]);
        assert!(cap_may_be_certified(&a, &ad, 1.0, 1e-3));
        assert!(!cap_may_be_certified(&a, &ad, 1.5, 1e-3));
        assert!(!cap_may_be_certified(&dmatrix![1.0], &dmatrix![0.0], 1.0, 1e-3));
    }
}
