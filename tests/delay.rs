//! Delay analysis (`POST /api/delay`, `ftsmc-studio delay`): the exact map beside the
//! certified intervals, against values derived independently.
//!
//! - The classic plant A = [−2 0; 0 −0.9], Ad = [−1 0; −1 −1]: its characteristic function
//!   factorises as (s + 2 + e^{−sh})(s + 0.9 + e^{−sh}), so it is stable exactly on
//!   [0, (π − arccos 0.9)/√0.19) = [0, 6.1726); the published criterion boundaries are 4.472
//!   (Jensen) and 6.059 (Wirtinger, Seuret & Gouaisbaut 2013).
//! - Gu, Kharitonov & Chen (2003, p. 193): x' = [0 1; −2 0.1] x + [0 0; 1 0] x(t − h) is
//!   unstable at h = 0 (two roots of s² − 0.1s + 1 in Re s > 0) and stable on
//!   (0.10017, 1.71785).

use ftsmc_studio::delay::{ChartSpec, DelayChart, ExactEntry, delay_chart};
use ftsmc_studio::lmi::{DelayRate, LmiSettings};
use nalgebra::{DMatrix, dmatrix};
use proptest::prelude::*;

fn spec(rate: DelayRate, d_cap: f64, grid: usize) -> ChartSpec {
    ChartSpec { rate, d_cap, tol_secs: 1e-3, grid, lmi: LmiSettings::default() }
}

fn entry<'a>(chart: &'a DelayChart, name: &str) -> &'a ftsmc_studio::lmi::CertifiedIntervals {
    chart.certified.iter().find(|c| c.criterion == name).unwrap_or_else(|| panic!("{name} missing"))
}

fn exact(chart: &DelayChart) -> &ftsmc_studio::delay::ExactMap {
    match &chart.exact {
        ExactEntry::Map(m) => m,
        other => panic!("no exact map: {other:?}"),
    }
}

#[test]
fn the_classic_plant_meets_the_published_numbers() {
    let chart = delay_chart(
        &dmatrix![-2.0, 0.0; 0.0, -0.9],
        &dmatrix![-1.0, 0.0; -1.0, -1.0],
        None,
        &spec(DelayRate::Bounded(0.0), 10.0, 40),
    );
    let m = exact(&chart);
    let h_star = (std::f64::consts::PI - 0.9f64.acos()) / 0.19f64.sqrt();
    assert!(m.applies, "{m:?}");
    assert_eq!(m.unstable_roots_at_zero, 0);
    assert_eq!(m.stable_intervals.len(), 1, "{:?}", m.stable_intervals);
    let (lo, hi) = m.stable_intervals[0];
    assert_eq!(lo, 0.0);
    assert!((hi.expect("finite") - h_star).abs() < 1e-6 * h_star, "{hi:?} vs {h_star}");
    // Within 0.1 % of the published boundaries, never beyond them (published to 3 decimals).
    let j = entry(&chart, "jensen_constant_delay");
    assert!(j.h_max >= 4.468 && j.h_max <= 4.4725, "Jensen h* = {}", j.h_max);
    let w = entry(&chart, "wirtinger_constant_delay");
    assert!(w.h_max >= 6.053 && w.h_max <= 6.0595, "Wirtinger h* = {} ({:?})", w.h_max, w.notes);
    for c in &chart.certified {
        assert_eq!(c.undecided_solves, 0, "{}: {:?}", c.criterion, c.notes);
    }
    // The time-varying criteria at rate 0 certify no more than the exact constant-delay set.
    for c in &chart.comparison {
        assert!(!c.certifies_unstable, "{c:?}");
        assert!(c.fraction <= 1.0 + 1e-9, "{c:?}");
    }
}

#[test]
fn an_interval_away_from_zero_is_never_reported_as_starting_at_zero() {
    let a = dmatrix![0.0, 1.0; -2.0, 0.1];
    let ad = dmatrix![0.0, 0.0; 1.0, 0.0];
    let chart = delay_chart(&a, &ad, None, &spec(DelayRate::Bounded(0.0), 3.0, 40));
    let m = exact(&chart);
    assert_eq!(m.unstable_roots_at_zero, 2, "{m:?}");
    assert_eq!(m.stable_intervals.len(), 1, "{:?}", m.stable_intervals);
    let (lo, hi) = m.stable_intervals[0];
    assert!((lo - 0.10017).abs() < 1e-4 && (hi.expect("finite") - 1.71785).abs() < 1e-4, "{lo} {hi:?}");
    for c in &chart.certified {
        assert_eq!(c.h_max, 0.0, "{}: small delays are unstable, nothing in [0, h] can be certified", c.criterion);
        for iv in &c.intervals {
            assert!(iv[0] >= lo && iv[1] <= hi.unwrap_or(f64::INFINITY), "{}: {iv:?}", c.criterion);
        }
    }
    assert!(!entry(&chart, "wirtinger_constant_delay").intervals.is_empty(), "Wirtinger certifies part of it");
}

#[test]
fn an_unknown_rate_certifies_no_more_than_any_bounded_one() {
    let (a, ad) = (dmatrix![-2.0, 0.0; 0.0, -0.9], dmatrix![-1.0, 0.0; -1.0, -1.0]);
    let unknown = delay_chart(&a, &ad, None, &spec(DelayRate::Unknown, 10.0, 20));
    assert!(matches!(unknown.exact, ExactEntry::NotApplicable { .. }));
    let names: Vec<&str> = unknown.certified.iter().map(|c| c.criterion.as_str()).collect();
    assert_eq!(names, ["jensen_rcc_time_varying_delay", "wirtinger_rcc_time_varying_delay"]);
    for tau in [0.1, 0.5, 0.9] {
        let bounded = delay_chart(&a, &ad, None, &spec(DelayRate::Bounded(tau), 10.0, 20));
        for (u, b) in unknown.certified.iter().zip(&bounded.certified) {
            // Both ends are refined to 2.5e-4 relative: allow that much.
            assert!(u.h_max <= b.h_max * (1.0 + 5e-4), "{} τD = {tau}: {} > {}", u.criterion, u.h_max, b.h_max);
        }
    }
}

fn stable_at(m: &ftsmc_studio::delay::ExactMap, h: f64) -> bool {
    m.stable_intervals.iter().any(|(lo, hi)| h >= *lo && h <= hi.unwrap_or(f64::INFINITY))
}

/// The four nominal criteria of a constant-delay chart searched without skipping anything
/// (the chart itself skips the delays its exact map calls unstable).
fn unpruned(a: &DMatrix<f64>, ad: &DMatrix<f64>, spec: &ChartSpec) -> Vec<ftsmc_studio::lmi::CertifiedIntervals> {
    use ftsmc_studio::lmi::{self, Claim, certified_intervals};
    let (d, tol, grid, s, rate) = (spec.d_cap, spec.tol_secs, spec.grid, &spec.lmi, spec.rate);
    vec![
        certified_intervals("jensen_constant_delay", Claim::UpTo, d, tol, grid, &|h| lmi::jensen_constant(a, ad, h, s)),
        certified_intervals("wirtinger_constant_delay", Claim::Exactly, d, tol, grid, &|h| {
            lmi::wirtinger_constant(a, ad, h, s)
        }),
        certified_intervals("jensen_rcc_time_varying_delay", Claim::UpTo, d, tol, grid, &|h| {
            lmi::jensen_rcc_time_varying_delay(a, ad, h, rate, s)
        }),
        certified_intervals("wirtinger_rcc_time_varying_delay", Claim::UpTo, d, tol, grid, &|h| {
            lmi::wirtinger_rcc_time_varying_delay(a, ad, h, rate, s)
        }),
    ]
}

/// Skipping the exactly unstable delays changes the work, not the answer: on the plant of Gu
/// et al. (unstable at 0, stable on (0.10017, 1.71785) inside [0, 3]) and on the classic
/// plant the chart's intervals equal those of the full searches, with fewer solves where
/// the exact map rules delays out.
#[test]
fn skipping_exactly_unstable_delays_keeps_every_interval() {
    let gu = (dmatrix![0.0, 1.0; -2.0, 0.1], dmatrix![0.0, 0.0; 1.0, 0.0], 3.0);
    let classic = (dmatrix![-2.0, 0.0; 0.0, -0.9], dmatrix![-1.0, 0.0; -1.0, -1.0], 8.0);
    for (name, (a, ad, d_cap)) in [("gu", gu), ("classic", classic)] {
        let sp = spec(DelayRate::Bounded(0.0), d_cap, 24);
        let chart = delay_chart(&a, &ad, None, &sp);
        let full = unpruned(&a, &ad, &sp);
        let (mut pruned_solves, mut full_solves) = (0, 0);
        for f in &full {
            let c = entry(&chart, &f.criterion);
            assert_eq!(c.intervals, f.intervals, "{name}/{}: {:?}", f.criterion, c.notes);
            assert_eq!(c.h_max.to_bits(), f.h_max.to_bits(), "{name}/{}", f.criterion);
            assert_eq!(f.skipped, 0);
            pruned_solves += c.solves;
            full_solves += f.solves;
        }
        if name == "gu" {
            // Every scan point beyond 1.71785 (and below 0.10017 for Wirtinger) is skipped.
            assert!(chart.certified.iter().all(|c| c.skipped > 0), "gu: nothing skipped");
            assert!(pruned_solves < full_solves, "gu: {pruned_solves} solves vs {full_solves}");
        }
    }
}

/// A time-varying delay covers the constant ones, so the constant-delay map prunes the
/// time-varying criteria too: x' = −x(t − d(t)) is stable for constant delays exactly below
/// π/2, so no criterion covering every d(t) ∈ [0, h] can certify an h ≥ π/2 (with
/// τD = 0.3, d_cap = 4). The chart's intervals equal the full searches', with every scan
/// point past π/2 skipped (grid 16: 4k/16 ≥ π/2 for k ≥ 7, so 9 points, the cap among them);
/// and the design's delay-dependent search (`delay::chart::max_delay_jensen`) equals
/// `lmi::max_delay_jensen` with fewer solves.
#[test]
fn the_constant_delay_map_prunes_the_time_varying_criteria() {
    let (a, ad) = (dmatrix![0.0], dmatrix![-1.0]);
    let sp = spec(DelayRate::Bounded(0.3), 4.0, 16);
    let chart = delay_chart(&a, &ad, None, &sp);
    assert!(matches!(chart.exact, ExactEntry::NotApplicable { .. }), "no exact map is reported for τD > 0");
    let full = unpruned(&a, &ad, &sp);
    for f in &full[2..] {
        let c = entry(&chart, &f.criterion);
        assert_eq!(c.intervals, f.intervals, "{}", f.criterion);
        assert_eq!(c.h_max.to_bits(), f.h_max.to_bits(), "{}", f.criterion);
        assert!(c.h_max > 0.0 && c.h_max < std::f64::consts::FRAC_PI_2, "{}: {}", f.criterion, c.h_max);
        assert!(c.skipped >= 9, "{}: {} skipped", f.criterion, c.skipped);
        assert!(c.solves + 9 <= f.solves, "{}: {} solves vs {}", f.criterion, c.solves, f.solves);
    }
    let s = LmiSettings::default();
    let pruned = ftsmc_studio::delay::chart::max_delay_jensen(&a, &ad, 0.3, &s, 1e-3, 4.0);
    let plain = ftsmc_studio::lmi::max_delay_jensen(&a, &ad, 0.3, &s, 1e-3, 4.0);
    assert_eq!(pruned.h_max.to_bits(), plain.h_max.to_bits());
    assert_eq!(pruned.certified_intervals, plain.certified_intervals);
    assert!(pruned.solves < plain.solves, "{} solves vs {}", pruned.solves, plain.solves);
}

fn random_plant() -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>)> {
    (2usize..=3).prop_flat_map(|n| {
        (prop::collection::vec(-2.0f64..1.0, n * n), prop::collection::vec(-1.5f64..1.5, n * n)).prop_map(
            move |(a, ad)| {
                let mut a = DMatrix::from_row_slice(n, n, &a);
                for i in 0..n {
                    a[(i, i)] -= 1.0;
                }
                (a, DMatrix::from_row_slice(n, n, &ad))
            },
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10, .. ProptestConfig::default() })]

    /// No criterion ever certifies a delay that the exact map calls unstable, checked on a
    /// fine grid inside every certified interval of the full searches (which, unlike the
    /// chart, solve the exactly unstable delays too).
    #[test]
    fn no_criterion_certifies_an_unstable_delay((a, ad) in random_plant()) {
        let sp = spec(DelayRate::Bounded(0.0), 5.0, 12);
        let chart = delay_chart(&a, &ad, None, &sp);
        let ExactEntry::Map(m) = &chart.exact else { return Ok(()); };
        if !m.applies { return Ok(()); }
        for c in &unpruned(&a, &ad, &sp) {
            for iv in &c.intervals {
                for k in 0..=200 {
                    let h = iv[0] + (iv[1] - iv[0]) * k as f64 / 200.0;
                    prop_assert!(stable_at(m, h), "{} certifies h = {h} in {iv:?}, exact stable set {:?}", c.criterion, m.stable_intervals);
                }
            }
        }
    }
}

#[test]
fn robust_entries_added_later_equal_a_chart_computed_in_one_go() {
    let (a, ad) = (dmatrix![-2.0, 0.5; 0.0, -1.0], dmatrix![-0.5, 0.0; 0.2, -0.3]);
    let data = ftsmc_studio::lmi::SlidingData {
        a: a.clone(),
        ad: ad.clone(),
        d: dmatrix![0.3; 0.1],
        e: dmatrix![0.5, 0.2],
        dd: DMatrix::zeros(2, 0),
        ed: DMatrix::zeros(0, 2),
    };
    let s = spec(DelayRate::Bounded(0.2), 5.0, 10);
    let once = delay_chart(&a, &ad, Some(&data), &s);
    let later = ftsmc_studio::delay::with_robust(delay_chart(&a, &ad, None, &s), &data, &s);
    assert_eq!(once.certified.len(), 4);
    for (x, y) in once.certified.iter().zip(&later.certified) {
        assert_eq!((&x.criterion, x.h_max.to_bits(), &x.intervals), (&y.criterion, y.h_max.to_bits(), &y.intervals));
    }
    assert_eq!(once.notes, later.notes);
    // Without its robust entries, the chart is the nominal one.
    let nominal = delay_chart(&a, &ad, None, &s);
    let stripped = ftsmc_studio::delay::without_robust(&once);
    assert_eq!(stripped.certified.len(), nominal.certified.len());
    for (x, y) in stripped.certified.iter().zip(&nominal.certified) {
        assert_eq!((&x.criterion, x.h_max.to_bits(), &x.intervals), (&y.criterion, y.h_max.to_bits(), &y.intervals));
    }
    assert_eq!((stripped.notes, stripped.comparison.len()), (nominal.notes, nominal.comparison.len()));
    // The uncertainty can only shrink what is certified.
    let nominal = entry(&once, "jensen_rcc_time_varying_delay").h_max;
    assert!(entry(&once, "robust_jensen_rcc_time_varying_delay").h_max <= nominal, "{nominal}");
}
