//! Certified delay intervals of one delay-dependent LMI criterion on [0, d_cap] (SPEC §7;
//! issue "Delay analysis a time-delay specialist trusts").
//!
//! A criterion is an LMI family Φ(h) ≺ 0. What one feasible h proves depends on the
//! criterion ([`Claim`]):
//!
//! * [`Claim::UpTo`] — *every* delay in [0, h] (Jensen for a constant delay; the time-varying
//!   criteria, which cover every d(t) ∈ [0, h]). The certified set is then [0, h*] with h* the
//!   largest feasible h found, whether or not the LMI's own feasible set is an interval.
//! * [`Claim::Exactly`] — the constant delay h itself (Wirtinger for a constant delay, whose
//!   Φ depends on h through 1/h as well as h²; its feasible set need not contain small
//!   delays: the plant of Gu, Kharitonov & Chen 2003, p. 193, is unstable at h = 0 and
//!   stable on an interval).
//!
//! **Search.** Φ is solved on a uniform grid of `grid` points h_k = k·d_cap/grid (k = 1 …
//! grid, in parallel: the solves are independent and deterministic, so the result does not
//! depend on the thread count), plus the smallest delay `tol_secs`; for [`Claim::UpTo`] the cap
//! is solved first and, when certified, ends the search. A [`Claim::UpTo`] scan only needs
//! its largest certified point, so it goes down from the top four delays at a time and
//! stops below the first four that hold a certified one (the classic plant's Jensen chart:
//! 8 scan solves instead of 24, the same h*); a [`Claim::Exactly`] scan decides every
//! point, in the same chunks from the top (see below).
//! For [`Claim::UpTo`] the upper end above the largest feasible grid point is refined by
//! bisection; for
//! [`Claim::Exactly`] consecutive feasible grid points form an interval and *both* ends are
//! refined by bisection between the last infeasible and the first feasible point. A refined
//! end is always a tested, certified delay (the certified side of the bracket), found to
//! `min(tol_secs, 2.5·10⁻⁴·h)`.
//!
//! **Decide, then report.** [`certified_intervals_deciding`] takes two solves of the
//! criterion: the scan and bisection points only need a verdict, so they may stop at the
//! first iterate that proves feasibility ([`super::LmiSettings::stop_when_certified`]: status
//! `feasible_point`, independently checked like every point); the cap of a [`Claim::UpTo`]
//! search and every reported `result` are solved to optimality. A decide-mode solve stops
//! early only on a proof of feasibility, so the verdicts — and the intervals — are those of
//! solving every point to optimality (the delay chart: 2–3× fewer iterations on a certified
//! scan point, e.g. 4 instead of 12).
//!
//! **What an interval means.** For [`Claim::UpTo`], exactly what it says. For
//! [`Claim::Exactly`], every delay tested inside the interval (the grid points and the
//! refinement points, at most d_cap/grid apart) is certified; delays between tested points
//! are not solved individually — the report states the spacing. `h_max` is the largest h
//! with [0, h] certified: 0 when small delays are not certified (it never reads an interval
//! away from 0 as [0, h]). An undecided solve (stopped by a limit) counts as not certified
//! and is counted in `undecided_solves`.
//!
//! **A neighbour's certificate first.** A certified delay's variables often certify other
//! delays too. For [`Claim::Exactly`] the cap is solved first, to optimality (the reported
//! result whenever the last interval reaches it, so no solve is added); the scan below it
//! goes down four delays at a time, and every point of a chunk is first tried with the
//! variables of the nearest certified delay above the chunk (the cap's for the first; a
//! decide-mode solve's point certifies its neighbours below as often as the cap's
//! optimum); a bisection step tries the variables of the certified end of its bracket. A
//! tried point that satisfies the delay's own LMIs — rebuilt at that delay and checked independently like every point
//! ([`super::LmiSettings::candidate`]) — certifies it without a solve (counted in `reused`,
//! not in `solves`); one that does not is solved as before. So a delay is certified only by
//! a proof at its own data, and the intervals are those of solving every point (route A's
//! sliding motion: 12 of 17 scan points of Wirtinger's constant-delay criterion certified by
//! a neighbour's variables, 10 of them by the cap's; 10 with the cap's variables alone).
//! The choice of variables depends on the grid and the fixed chunk, never on the thread
//! count.
//!
//! **Known-uncertifiable delays are not solved.** [`certified_intervals_pruned`] takes a
//! predicate for delays that no sound criterion can certify — the delay chart passes the
//! exact stability map's unstable set (for [`Claim::UpTo`]: every h above the first unstable
//! delay). Such scan and bisection points count as not certified without a solve and are
//! counted in `skipped`; the certified intervals are the same as without the predicate
//! whenever the criterion is sound (a criterion never certifies an unstable delay).

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Candidate, LmiResult};

/// What a feasible LMI at delay h certifies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Claim {
    /// Every delay in [0, h].
    UpTo,
    /// The delay h itself.
    Exactly,
}

/// The certified intervals of one criterion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CertifiedIntervals {
    /// The criterion's name (as in its [`LmiResult`]).
    pub criterion: String,
    /// What one feasible h certifies.
    pub claim: Claim,
    /// Every certified interval found in [0, d_cap], `[lo, hi]`, increasing.
    pub intervals: Vec<[f64; 2]>,
    /// Largest h with every delay in [0, h] certified (0 when small delays are not).
    pub h_max: f64,
    /// Whether the criterion still holds at `d_cap` (it may certify more).
    pub hit_cap: bool,
    /// The uncertified end of the bracket above the last interval (None when it reaches
    /// the cap or nothing is certified).
    pub first_uncertified: Option<f64>,
    /// The search cap.
    pub d_cap: f64,
    /// Refinement tolerance (an end is found to `min(tol_secs, 2.5e-4·h)`).
    pub tol_secs: f64,
    /// Grid points of the scan.
    pub grid: usize,
    /// Largest distance between two tested delays inside an interval (d_cap / grid) of a
    /// [`Claim::Exactly`] search (a [`Claim::UpTo`] interval is certified whole by its end).
    pub spacing_secs: f64,
    /// LMI solves made.
    pub solves: u32,
    /// Of them, undecided (counted as not certified).
    pub undecided_solves: u32,
    /// Delays of the scan and refinement not solved because they were known not to be
    /// certifiable (see the module doc).
    #[serde(default)]
    pub skipped: u32,
    /// Delays of the scan and refinement certified by the variables of another tested delay
    /// ([`super::LmiSettings::candidate`]: checked independently at their own data, no solve;
    /// see the module doc). Not counted in `solves`.
    #[serde(default)]
    pub reused: u32,
    /// Total solver time (ms).
    pub solve_ms: f64,
    /// Wall-clock time of the whole search (ms).
    pub search_ms: f64,
    /// The LMI result at `h_max` (or at the upper end of the last interval, or at the
    /// smallest delay tested when nothing is certified).
    pub result: LmiResult,
    /// Notes.
    pub notes: Vec<String>,
}

/// Default grid of the scan.
pub const DEFAULT_GRID: usize = 40;

/// Delays a scan solves at a time, from the top down (module doc). Fixed, not the thread
/// count, so that which delays are solved, and with which candidate, does not depend on the
/// machine.
const SCAN_CHUNK: usize = 4;

/// The solve of a delay the search only needs decided, given the variables of a certified
/// neighbouring delay to try first ([`super::LmiSettings::candidate`]), if any.
pub type DecideFn<'a> = dyn Fn(f64, Option<&Arc<Candidate>>) -> LmiResult + Sync + 'a;

/// The variables of a certified result, as a candidate for other delays.
fn candidate_of(r: &LmiResult) -> Option<Arc<Candidate>> {
    (r.is_feasible() && !r.variables.is_empty()).then(|| Arc::new(r.variables.clone()))
}

/// The criterion's solves and the predicate of delays it cannot certify.
struct Criterion<'a> {
    /// The solve of a delay the search only needs decided (scan and bisection points).
    solve: &'a DecideFn<'a>,
    /// The solve of a reported result, to optimality.
    optimal: &'a (dyn Fn(f64) -> LmiResult + Sync),
    known_uncertifiable: &'a (dyn Fn(f64) -> bool + Sync),
}

impl Criterion<'_> {
    /// `r` (the result at h) as reported: solved again to optimality when the decide-mode
    /// solve stopped at its first certifying point ([`super::LmiStatus::FeasiblePoint`]). The
    /// optimum is at least that point's margin, so it is feasible too; should the optimal
    /// solve not confirm it (numerical trouble), the certified point is kept, with a note.
    fn reported(&self, tally: &mut Tally, h: f64, r: LmiResult) -> LmiResult {
        if r.status != super::LmiStatus::FeasiblePoint {
            return r;
        }
        let full = (self.optimal)(h);
        tally.add(h, &full);
        if full.is_feasible() {
            full
        } else {
            let mut r = r;
            r.notes.push(format!(
                "the solve to optimality at h = {h} did not confirm this point ({}): the certified point is reported",
                full.status
            ));
            r
        }
    }
}

struct Tally {
    skipped: u32,
    reused: u32,
    solves: u32,
    undecided: u32,
    solve_ms: f64,
    /// (h, status) of every undecided solve.
    undecided_at: Vec<(f64, String)>,
}

impl Tally {
    fn add(&mut self, h: f64, r: &LmiResult) {
        if r.status == super::LmiStatus::FeasiblePoint && r.iterations == 0 && r.is_feasible() {
            // Certified by a candidate point without a solve (LmiSettings::candidate).
            self.reused += 1;
            self.solve_ms += r.solve_ms;
            return;
        }
        self.solves += 1;
        if !r.decided && r.status != super::LmiStatus::InvalidInput {
            self.undecided += 1;
            self.undecided_at
                .push((h, if r.certificate_agrees { r.status.to_string() } else { "check disagrees".into() }));
        }
        self.solve_ms += r.solve_ms;
    }
}

/// Bisect between a certified `good` and an uncertified `bad` delay until they are
/// `min(tol, 2.5e-4·good)` apart (or as close as `floor` allows); returns the certified end
/// and its result.
fn refine(
    f: &Criterion<'_>,
    tally: &mut Tally,
    mut good: (f64, LmiResult),
    mut bad: f64,
    tol: f64,
) -> ((f64, LmiResult), f64) {
    for _ in 0..200 {
        let gap = (good.0 - bad).abs();
        if gap <= tol.min(2.5e-4 * good.0.max(bad)) || gap <= 4.0 * f64::EPSILON * good.0.max(bad) {
            break;
        }
        let mid = 0.5 * (good.0 + bad);
        if (f.known_uncertifiable)(mid) {
            tally.skipped += 1;
            bad = mid;
            continue;
        }
        let r = (f.solve)(mid, candidate_of(&good.1).as_ref());
        tally.add(mid, &r);
        if r.is_feasible() {
            good = (mid, r);
        } else {
            bad = mid;
        }
    }
    (good, bad)
}

/// The upper end of a run of certified scan points ending at `good`: refined towards the
/// uncertified delay `next` above it, or the cap itself when there is none (`hit_cap`).
/// Records the bracket's uncertified end in `out.first_uncertified`.
fn upper_end(
    f: &Criterion<'_>,
    tally: &mut Tally,
    out: &mut CertifiedIntervals,
    good: (f64, LmiResult),
    next: Option<f64>,
    tol: f64,
) -> (f64, LmiResult) {
    match next {
        Some(bad) => {
            let (good, bad) = refine(f, tally, good, bad, tol);
            out.first_uncertified = Some(bad);
            good
        }
        None => {
            out.hit_cap = true;
            out.first_uncertified = None;
            out.notes.push(format!("certified at the cap d_cap = {}: the criterion may certify more", out.d_cap));
            good
        }
    }
}

/// The search of the module doc. `f(h)` solves the criterion at delay h > 0.
pub fn certified_intervals(
    criterion: &str,
    claim: Claim,
    d_cap: f64,
    tol_secs: f64,
    grid: usize,
    f: &(dyn Fn(f64) -> LmiResult + Sync),
) -> CertifiedIntervals {
    certified_intervals_pruned(criterion, claim, d_cap, tol_secs, grid, f, &|_| false)
}

/// [`certified_intervals`] without solving the delays `known_uncertifiable` rules out (see
/// the module doc): they count as not certified and in `skipped`.
pub fn certified_intervals_pruned(
    criterion: &str,
    claim: Claim,
    d_cap: f64,
    tol_secs: f64,
    grid: usize,
    f: &(dyn Fn(f64) -> LmiResult + Sync),
    known_uncertifiable: &(dyn Fn(f64) -> bool + Sync),
) -> CertifiedIntervals {
    certified_intervals_deciding(criterion, claim, d_cap, tol_secs, grid, &|h, _| f(h), f, known_uncertifiable)
}

/// [`certified_intervals_pruned`] with two solves of the criterion: `decide` for the scan and
/// bisection points, whose results only decide whether a delay is certified (typically with
/// [`super::LmiSettings::stop_when_certified`]; given the variables of a certified delay to
/// try first, [`super::LmiSettings::candidate`]), and `optimal` for the cap (of either claim)
/// and for every reported result (`result`). The intervals are those
/// of [`certified_intervals_pruned`] with `optimal` for both whenever the two decide every
/// delay alike — a decide-mode solve stops early only on a point that proves feasibility,
/// which the optimal solve can only improve.
#[allow(clippy::too_many_arguments)]
pub fn certified_intervals_deciding(
    criterion: &str,
    claim: Claim,
    d_cap: f64,
    tol_secs: f64,
    grid: usize,
    decide: &DecideFn<'_>,
    optimal: &(dyn Fn(f64) -> LmiResult + Sync),
    known_uncertifiable: &(dyn Fn(f64) -> bool + Sync),
) -> CertifiedIntervals {
    let crit = Criterion { solve: decide, optimal, known_uncertifiable };
    let f = &crit;
    let started = std::time::Instant::now();
    let grid = grid.clamp(2, 10_000);
    let mut out = CertifiedIntervals {
        criterion: criterion.to_string(),
        claim,
        intervals: Vec::new(),
        h_max: 0.0,
        hit_cap: false,
        first_uncertified: None,
        d_cap,
        tol_secs,
        grid,
        spacing_secs: d_cap / grid as f64,
        solves: 0,
        undecided_solves: 0,
        skipped: 0,
        reused: 0,
        solve_ms: 0.0,
        search_ms: 0.0,
        result: LmiResult::invalid(criterion, "not solved"),
        notes: Vec::new(),
    };
    if !(d_cap.is_finite() && d_cap > 0.0 && tol_secs.is_finite() && tol_secs > 0.0 && tol_secs < d_cap) {
        out.result = LmiResult::invalid(
            criterion,
            format!("need 0 < tol_secs < d_cap, both finite; got tol_secs = {tol_secs}, d_cap = {d_cap}"),
        );
        out.notes.push(out.result.notes[0].clone());
        return out;
    }
    let mut tally = Tally { skipped: 0, reused: 0, solves: 0, undecided: 0, solve_ms: 0.0, undecided_at: Vec::new() };
    // One feasible h certifies [0, h]: when the cap itself is certified, nothing else is needed.
    if claim == Claim::UpTo && (f.known_uncertifiable)(d_cap) {
        tally.skipped += 1;
    } else if claim == Claim::UpTo {
        let at_cap = (f.optimal)(d_cap);
        tally.add(d_cap, &at_cap);
        if at_cap.is_feasible() {
            out.intervals.push([0.0, d_cap]);
            out.h_max = d_cap;
            out.hit_cap = true;
            out.result = at_cap;
            out.notes.push(format!("certified at the cap d_cap = {d_cap}: the criterion may certify more"));
            return finish(out, tally, started);
        }
    }
    // Delays tested by the scan: the smallest one, then the grid — without the cap for
    // Claim::UpTo, which was solved above and is not certified.
    let step = d_cap / grid as f64;
    let mut hs: Vec<f64> = vec![tol_secs.min(0.5 * step)];
    let top = if claim == Claim::UpTo { grid - 1 } else { grid };
    hs.extend((1..=top).map(|k| if k == grid { d_cap } else { k as f64 * step }));
    // The uncertified delay above scan point k, if any (None: k is the cap).
    let next = |k: usize| hs.get(k + 1).copied().or((claim == Claim::UpTo).then_some(d_cap));
    // Claim::Exactly: the cap first, to optimality (it is the reported result whenever the
    // last interval reaches it); its variables, when they certify it, are every other scan
    // point's candidate. Claim::UpTo reached here with the cap not certified: no candidate.
    let (cap, candidate) = match claim {
        Claim::Exactly if !(f.known_uncertifiable)(d_cap) => {
            let mut r = (f.optimal)(d_cap);
            // An optimal solve that ends undecided (numerical trouble) gets the decide-mode
            // solve the scan would have made, whose certified point `reported` then keeps.
            // (The result kept is tallied with the scan below, the other one here.)
            if !r.decided && r.status != super::LmiStatus::InvalidInput {
                let d = (f.solve)(d_cap, None);
                if d.is_feasible() {
                    tally.add(d_cap, &r);
                    r = d;
                } else {
                    tally.add(d_cap, &d);
                }
            }
            let c = candidate_of(&r);
            (Some(Some(r)), c)
        }
        Claim::Exactly => (Some(None), None),
        Claim::UpTo => (None, None),
    };
    let below = hs.len() - usize::from(cap.is_some());
    let decide_at = |h: f64, c: Option<&Arc<Candidate>>| (!(f.known_uncertifiable)(h)).then(|| (f.solve)(h, c));
    // Both claims scan from the top down in chunks of SCAN_CHUNK delays (in parallel within a
    // chunk). Claim::UpTo needs only the largest certified scan point, so it stops below the
    // first chunk that certifies one; `from` is the lowest point examined. Claim::Exactly
    // needs every point: a chunk's candidate is the variables of the nearest certified delay
    // above it (the cap's for the first chunk).
    let (mut solved, from): (Vec<Option<LmiResult>>, usize) = {
        let mut solved = vec![None; below];
        // Claim::UpTo reaches here without a candidate and never takes one.
        let mut near = candidate.clone();
        let mut hi = below;
        while hi > 0 {
            let lo = hi.saturating_sub(SCAN_CHUNK);
            let c = near.clone();
            let chunk: Vec<Option<LmiResult>> = hs[lo..hi].par_iter().map(|&h| decide_at(h, c.as_ref())).collect();
            // The lowest certified delay of the chunk, the nearest one above the next.
            let lowest = chunk.iter().flatten().find(|r| r.is_feasible());
            let found = lowest.is_some();
            if claim == Claim::Exactly {
                if let Some(c) = lowest.and_then(candidate_of) {
                    near = Some(c);
                }
            }
            for (slot, r) in solved[lo..hi].iter_mut().zip(chunk) {
                *slot = r;
            }
            hi = lo;
            if found && claim == Claim::UpTo {
                break;
            }
        }
        (solved, hi)
    };
    solved.extend(cap);
    for (h, r) in hs.iter().zip(&solved).skip(from) {
        match r {
            Some(r) => tally.add(*h, r),
            None => tally.skipped += 1,
        }
    }
    let Some(first_solved) = solved.iter().flatten().next().cloned() else {
        out.result = LmiResult::not_solved(criterion, "no delay of the scan can be certified: none was solved");
        out.notes.push(format!(
            "nothing solved: every delay of the scan is known not to be certifiable (exactly unstable), {} skipped",
            tally.skipped
        ));
        return finish(out, tally, started);
    };
    if solved.iter().flatten().all(|r| r.status == super::LmiStatus::InvalidInput) {
        out.notes.extend(first_solved.notes.iter().cloned());
        out.result = first_solved;
        return finish(out, tally, started);
    }
    let ok: Vec<bool> = solved.iter().map(|r| r.as_ref().is_some_and(LmiResult::is_feasible)).collect();
    let scan: Vec<LmiResult> = solved.into_iter().map(|r| r.unwrap_or_else(|| first_solved.clone())).collect();
    match claim {
        Claim::UpTo => {
            let Some(k) = ok.iter().rposition(|&v| v) else {
                out.result = first_solved;
                out.notes.push(format!("no delay certified (smallest tried: {:.4e} s)", hs[0]));
                return finish(out, tally, started);
            };
            let (hi, r) = upper_end(f, &mut tally, &mut out, (hs[k], scan[k].clone()), next(k), tol_secs);
            out.intervals.push([0.0, hi]);
            out.h_max = hi;
            out.result = f.reported(&mut tally, hi, r);
        }
        Claim::Exactly => {
            let mut k = 0;
            let mut last: Option<(f64, LmiResult)> = None;
            while k < hs.len() {
                if !ok[k] {
                    k += 1;
                    continue;
                }
                let start = k;
                while k + 1 < hs.len() && ok[k + 1] {
                    k += 1;
                }
                let lo = if start == 0 {
                    hs[0]
                } else {
                    refine(f, &mut tally, (hs[start], scan[start].clone()), hs[start - 1], tol_secs).0.0
                };
                let (hi, r) = upper_end(f, &mut tally, &mut out, (hs[k], scan[k].clone()), next(k), tol_secs);
                out.intervals.push([lo, hi]);
                last = Some((hi, r));
                k += 1;
            }
            match last {
                Some((hi, r)) => out.result = f.reported(&mut tally, hi, r),
                None => {
                    out.result = first_solved;
                    out.notes.push(format!("no delay certified (smallest tried: {:.4e} s)", hs[0]));
                }
            }
            if let Some(first) = out.intervals.first() {
                if ok[0] {
                    // Certified from the smallest delay tested: [0, hi] as far as h > 0 goes.
                    out.h_max = first[1];
                    out.notes.push(format!(
                        "certified from the smallest delay tested ({:.3e} s) up to {:.6} s; each tested delay is certified individually, at most {:.3e} s apart",
                        hs[0], first[1], step
                    ));
                } else {
                    out.notes.push(format!(
                        "small delays are not certified: the first certified interval starts at {:.6} s (h_max = 0)",
                        first[0]
                    ));
                }
            }
        }
    }
    finish(out, tally, started)
}

fn finish(mut out: CertifiedIntervals, tally: Tally, started: std::time::Instant) -> CertifiedIntervals {
    out.solves = tally.solves;
    out.skipped = tally.skipped;
    out.reused = tally.reused;
    if tally.reused > 0 {
        out.notes.push(format!(
            "{} delay(s) certified by the variables of another tested delay, checked independently at their own data (no solve)",
            tally.reused
        ));
    }
    if tally.skipped > 0 && out.solves > 0 {
        out.notes
            .push(format!("{} delay(s) not solved: known not to be certifiable (exactly unstable)", tally.skipped));
    }
    out.undecided_solves = tally.undecided;
    out.solve_ms = tally.solve_ms;
    out.search_ms = started.elapsed().as_secs_f64() * 1e3;
    if tally.undecided > 0 {
        let at: Vec<String> = tally.undecided_at.iter().map(|(h, s)| format!("h = {h:.6} ({s})")).collect();
        out.notes.push(format!("{} solve(s) undecided, counted as not certified: {}", tally.undecided, at.join(", ")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lmi::{LmiSettings, jensen_constant, wirtinger_constant};
    use nalgebra::{DMatrix, dmatrix};

    /// x' = −x(t − h): stable iff h < π/2; Jensen certifies [0, h] iff h < √2 (hand
    /// reduction in lmi::delay_dependent's tests).
    #[test]
    fn up_to_claim_on_the_scalar_pure_delay() {
        let s = LmiSettings::default();
        let (a, ad) = (dmatrix![0.0], dmatrix![-1.0]);
        let r = certified_intervals("jensen", Claim::UpTo, 4.0, 1e-4, 20, &|h| jensen_constant(&a, &ad, h, &s));
        let sqrt2 = std::f64::consts::SQRT_2;
        assert_eq!(r.intervals.len(), 1);
        assert_eq!(r.intervals[0][0], 0.0);
        assert!(r.h_max <= sqrt2 && r.h_max >= sqrt2 * (1.0 - 1e-3), "h* = {}", r.h_max);
        assert!(!r.hit_cap && r.result.is_feasible());
    }

    /// x' = [0 1; −2 0.1] x + [0 0; 1 0] x(t − h) (Gu, Kharitonov & Chen 2003, p. 193): unstable
    /// at h = 0, so a constant-delay criterion may certify an interval away from 0 only, and
    /// `h_max` must be 0.
    #[test]
    fn exactly_claim_reports_an_interval_away_from_zero() {
        let s = LmiSettings::default();
        let a = dmatrix![0.0, 1.0; -2.0, 0.1];
        let ad = dmatrix![0.0, 0.0; 1.0, 0.0];
        let r =
            certified_intervals("wirtinger", Claim::Exactly, 3.0, 1e-3, 30, &|h| wirtinger_constant(&a, &ad, h, &s));
        assert_eq!(r.h_max, 0.0, "{r:?}");
        assert!(!r.intervals.is_empty(), "Wirtinger certifies part of the stable interval: {:?}", r.notes);
        for iv in &r.intervals {
            // Inside the exact stable interval (0.1002, 1.7178) of the reference.
            assert!(iv[0] > 0.1002 && iv[1] < 1.7178, "{iv:?}");
        }
        // Jensen certifies [0, h]: it must certify nothing here.
        let j = certified_intervals("jensen", Claim::UpTo, 3.0, 1e-3, 30, &|h| jensen_constant(&a, &ad, h, &s));
        assert!(j.intervals.is_empty() && j.h_max == 0.0, "{j:?}");
    }

    #[test]
    fn bad_search_arguments_are_reported() {
        let s = LmiSettings::default();
        let r = certified_intervals("j", Claim::UpTo, 1.0, 2.0, 10, &|h| {
            jensen_constant(&dmatrix![-1.0], &dmatrix![0.5], h, &s)
        });
        assert!(r.intervals.is_empty() && r.solves == 0 && r.notes[0].contains("tol_secs"), "{r:?}");
    }

    /// Deciding the scan and bisection points in decide mode gives the intervals, ends and
    /// reported certificate of solving every point to optimality — on the scalar pure delay
    /// (Jensen, [0, h] up to √2) and on the plant of Gu et al. (Wirtinger, an interval inside
    /// (0.1002, 1.7178)) — in fewer interior-point iterations; the reported result is solved
    /// to optimality (`solved`, not `feasible_point`).
    #[test]
    fn deciding_scan_points_keeps_every_interval() {
        use std::sync::atomic::{AtomicU32, Ordering};
        let s = LmiSettings::default();
        let d = LmiSettings { stop_when_certified: true, ..s.clone() };
        let pure = (dmatrix![0.0], dmatrix![-1.0], Claim::UpTo, 4.0);
        let gu = (dmatrix![0.0, 1.0; -2.0, 0.1], dmatrix![0.0, 0.0; 1.0, 0.0], Claim::Exactly, 3.0);
        for (a, ad, claim, d_cap) in [pure, gu] {
            let solve = |h: f64, st: &LmiSettings, n: &AtomicU32| {
                let r = if claim == Claim::UpTo {
                    jensen_constant(&a, &ad, h, st)
                } else {
                    wirtinger_constant(&a, &ad, h, st)
                };
                n.fetch_add(r.iterations, Ordering::Relaxed);
                r
            };
            let (n_full, n_deciding) = (AtomicU32::new(0), AtomicU32::new(0));
            let full = certified_intervals("c", claim, d_cap, 1e-3, 24, &|h| solve(h, &s, &n_full));
            let deciding = certified_intervals_deciding(
                "c",
                claim,
                d_cap,
                1e-3,
                24,
                &|h, c| solve(h, &LmiSettings { candidate: c.cloned(), ..d.clone() }, &n_deciding),
                &|h| solve(h, &s, &n_deciding),
                &|_| false,
            );
            assert!(!full.intervals.is_empty());
            assert_eq!(deciding.intervals, full.intervals, "{claim:?}");
            assert_eq!(deciding.h_max.to_bits(), full.h_max.to_bits());
            assert_eq!(deciding.first_uncertified.map(f64::to_bits), full.first_uncertified.map(f64::to_bits));
            assert_eq!(deciding.result.status, crate::lmi::LmiStatus::Solved);
            assert_eq!(deciding.result.margin.to_bits(), full.result.margin.to_bits());
            let (nf, nd) = (n_full.load(Ordering::Relaxed), n_deciding.load(Ordering::Relaxed));
            assert!(nd < nf, "{claim:?}: {nd} iterations deciding vs {nf}");
        }
    }

    /// The grid scan runs on rayon's pool: on 1 thread and on 4 the search gives the same
    /// intervals, ends, solve counts and final certificate, bit for bit.
    #[test]
    fn serial_and_parallel_searches_are_identical() {
        let s = LmiSettings::default();
        let a = dmatrix![0.0, 1.0; -2.0, 0.1];
        let ad = dmatrix![0.0, 0.0; 1.0, 0.0];
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| {
                certified_intervals("wirtinger", Claim::Exactly, 3.0, 1e-3, 24, &|h| wirtinger_constant(&a, &ad, h, &s))
            })
        };
        let (one, four) = (run(1), run(4));
        assert_eq!(one.intervals, four.intervals);
        assert_eq!(one.h_max.to_bits(), four.h_max.to_bits());
        assert_eq!(one.first_uncertified.map(f64::to_bits), four.first_uncertified.map(f64::to_bits));
        assert_eq!((one.solves, one.undecided_solves), (four.solves, four.undecided_solves));
        assert_eq!(one.result.margin.to_bits(), four.result.margin.to_bits());
        assert_eq!(one.result.variables, four.result.variables);
        assert!(!one.intervals.is_empty());
        // With decide-mode solves and the neighbours' candidates (route A's sliding motion,
        // as the delay chart searches it): the same again, reused points included.
        let (a, ad) = (dmatrix![-2.0, 0.0; 0.0, -3.0], dmatrix![0.1, 0.048; -0.208, -0.1]);
        let d = LmiSettings { stop_when_certified: true, ..s.clone() };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| {
                certified_intervals_deciding(
                    "wirtinger",
                    Claim::Exactly,
                    5.0,
                    1e-3,
                    16,
                    &|h, c| wirtinger_constant(&a, &ad, h, &LmiSettings { candidate: c.cloned(), ..d.clone() }),
                    &|h| wirtinger_constant(&a, &ad, h, &s),
                    &|_| false,
                )
            })
        };
        let (one, four) = (run(1), run(4));
        assert!(one.reused > 0 && !one.intervals.is_empty(), "{one:?}");
        assert_eq!(one.intervals, four.intervals);
        assert_eq!((one.solves, one.reused, one.undecided_solves), (four.solves, four.reused, four.undecided_solves));
        assert_eq!(one.result.margin.to_bits(), four.result.margin.to_bits());
        assert_eq!(one.result.variables, four.result.variables);
    }

    /// Φ(h) of the constant-delay Wirtinger criterion (Seuret & Gouaisbaut 2013) for n = 2,
    /// assembled here by hand from its definition — He(G₁ᵀ P G₀) + e₁ᵀSe₁ − e₂ᵀSe₂
    /// + h² A₀ᵀRA₀ − w₁ᵀRw₁ − 3 w₂ᵀRw₂ with G₁ = [e₁; e₃], G₀ = [A₀; (e₁ − e₂)/h],
    /// A₀ = A e₁ + Ad e₂, w₁ = e₁ − e₂, w₂ = e₁ + e₂ − 2e₃ — not through the LMI model.
    fn wirtinger_phi(a: &DMatrix<f64>, ad: &DMatrix<f64>, h: f64, vars: &Candidate) -> DMatrix<f64> {
        let m = |name: &str| vars[name].as_matrix().expect("matrix").clone();
        let (p, s, r) = (m("P"), m("S"), m("R"));
        let e = |i: usize| {
            let mut e = DMatrix::zeros(2, 6);
            e.view_mut((0, 2 * i), (2, 2)).fill_with_identity();
            e
        };
        let (e1, e2, e3) = (e(0), e(1), e(2));
        let a0 = a * &e1 + ad * &e2;
        let g1 = DMatrix::from_fn(4, 6, |i, j| if i < 2 { e1[(i, j)] } else { e3[(i - 2, j)] });
        let d = (&e1 - &e2) / h;
        let g0 = DMatrix::from_fn(4, 6, |i, j| if i < 2 { a0[(i, j)] } else { d[(i - 2, j)] });
        let he = g1.transpose() * &p * &g0;
        let (w1, w2) = (&e1 - &e2, &e1 + &e2 - &e3 * 2.0);
        &he + he.transpose() + e1.transpose() * &s * &e1 - e2.transpose() * &s * &e2
            + a0.transpose() * &r * &a0 * (h * h)
            - w1.transpose() * &r * &w1
            - w2.transpose() * &r * &w2 * 3.0
    }

    /// A candidate point (LmiSettings::candidate) is returned without an iteration exactly
    /// when it satisfies the problem at its own delay: the optimum of Φ(5) tried at h = 3
    /// and at h = 0.01, against the eigenvalues of Φ(h) assembled by hand at those variables.
    #[test]
    fn a_candidate_is_checked_at_its_own_delay() {
        let (a, ad) = (dmatrix![-2.0, 0.0; 0.0, -3.0], dmatrix![0.1, 0.048; -0.208, -0.1]);
        let s = LmiSettings::default();
        let at_cap = wirtinger_constant(&a, &ad, 5.0, &s);
        assert!(at_cap.is_feasible(), "{:?}", at_cap.notes);
        let c = Arc::new(at_cap.variables.clone());
        let decide = LmiSettings { stop_when_certified: true, candidate: Some(c.clone()), ..s.clone() };
        let mut seen = (false, false);
        for h in [3.0, 0.01] {
            let by_hand = crate::linalg::max_sym_eig(&wirtinger_phi(&a, &ad, h, &c));
            let r = wirtinger_constant(&a, &ad, h, &decide);
            assert!(r.is_feasible(), "h = {h}: {:?}", r.notes);
            if by_hand < -1e-6 {
                seen.0 = true;
                assert_eq!((r.status, r.iterations), (crate::lmi::LmiStatus::FeasiblePoint, 0), "h = {h}");
                assert_eq!(r.variables, *c, "h = {h}: the candidate itself");
                assert!((r.checks[0].max_eig - by_hand).abs() <= 1e-9 * by_hand.abs(), "h = {h}");
            } else if by_hand > 0.0 {
                seen.1 = true;
                assert!(r.iterations > 0, "h = {h}: λmax(Φ) = {by_hand} at the candidate, yet no solve");
            }
        }
        assert_eq!(seen, (true, true), "one delay where the candidate holds, one where it fails");
        // A candidate without the problem's variables is ignored.
        let mut wrong = (*c).clone();
        wrong.remove("R");
        let r = wirtinger_constant(&a, &ad, 3.0, &LmiSettings { candidate: Some(Arc::new(wrong)), ..decide.clone() });
        assert!(r.iterations > 0 && r.is_feasible());
        // Outside decide mode the candidate is never used: the result is the optimum.
        let full = wirtinger_constant(&a, &ad, 3.0, &LmiSettings { stop_when_certified: false, ..decide });
        assert_eq!(full.status, crate::lmi::LmiStatus::Solved);
        assert_eq!(full.margin.to_bits(), wirtinger_constant(&a, &ad, 3.0, &s).margin.to_bits());
    }

    /// Certifying scan and bisection points by a neighbour's variables changes no interval,
    /// end or reported certificate — on the route-A sliding motion (certified from the
    /// smallest delay to the cap) and on the plant of Gu et al. (an interval away from 0) —
    /// and replaces solves one for one.
    #[test]
    fn reusing_certified_points_keeps_every_interval() {
        let s = LmiSettings::default();
        let d = LmiSettings { stop_when_certified: true, ..s.clone() };
        let route_a = (dmatrix![-2.0, 0.0; 0.0, -3.0], dmatrix![0.1, 0.048; -0.208, -0.1], 5.0);
        let gu = (dmatrix![0.0, 1.0; -2.0, 0.1], dmatrix![0.0, 0.0; 1.0, 0.0], 3.0);
        let mut reused = 0;
        for (a, ad, d_cap) in [route_a, gu] {
            let optimal = |h: f64| wirtinger_constant(&a, &ad, h, &s);
            let search = |with: bool| {
                certified_intervals_deciding(
                    "w",
                    Claim::Exactly,
                    d_cap,
                    1e-3,
                    16,
                    &|h, c| {
                        let c = if with { c.cloned() } else { None };
                        wirtinger_constant(&a, &ad, h, &LmiSettings { candidate: c, ..d.clone() })
                    },
                    &optimal,
                    &|_| false,
                )
            };
            let (plain, with) = (search(false), search(true));
            assert!(!plain.intervals.is_empty());
            assert_eq!(with.intervals, plain.intervals);
            assert_eq!(with.h_max.to_bits(), plain.h_max.to_bits());
            assert_eq!(with.first_uncertified.map(f64::to_bits), plain.first_uncertified.map(f64::to_bits));
            assert_eq!(with.result.margin.to_bits(), plain.result.margin.to_bits());
            assert_eq!(plain.reused, 0);
            assert_eq!(with.solves + with.reused, plain.solves);
            reused += with.reused;
        }
        assert!(reused > 0, "no point was certified by a neighbour");
    }

    /// A [`Claim::UpTo`] scan goes down from the top four delays at a time: on a criterion
    /// that holds on [0, 1] ∪ [2.5, 2.9] (cap 4, grid 20, so scan points 0.2 apart), the
    /// first four from the top (3.2 … 3.8) certify nothing, the next (2.4 … 3.0) certify 2.6
    /// and 2.8, and nothing below 2.4 is solved: h* is refined between 2.8 and 3.0 to 2.9,
    /// and [0, 1] below it changes nothing (one feasible h certifies [0, h]).
    #[test]
    fn up_to_scans_from_the_top_and_stops_at_the_first_certified_chunk() {
        use std::sync::Mutex;
        let solved = Mutex::new(Vec::new());
        let f = |h: f64| {
            solved.lock().expect("lock").push(h);
            let mut r = LmiResult::not_solved("fake", "a criterion of known feasible set");
            let holds = h <= 1.0 || (2.5..=2.9).contains(&h);
            (r.feasible, r.decided) = (Some(holds), true);
            r
        };
        let r = certified_intervals("fake", Claim::UpTo, 4.0, 1e-3, 20, &f);
        assert_eq!(r.intervals.len(), 1);
        assert_eq!(r.intervals[0][0], 0.0);
        assert!(r.h_max <= 2.9 && r.h_max > 2.9 - 1e-3, "h* = {}", r.h_max);
        let solved = solved.into_inner().expect("lock");
        // The cap, eight scan points, then the bisection of [2.8, 3.0] to 2.5e-4·h ≈ 7.3e-4:
        // ⌈log₂(0.2 / 7.25e-4)⌉ = 9 steps.
        assert_eq!(solved.len(), 1 + 8 + 9, "{solved:?}");
        assert_eq!(r.solves as usize, solved.len());
        assert!(solved.iter().all(|&h| h > 2.4 - 1e-9), "solved below the certified chunk: {solved:?}");
    }

    /// A [`Claim::Exactly`] scan goes down from the cap four delays at a time, each chunk
    /// trying the variables of the nearest certified delay above it: on a criterion that
    /// holds everywhere, whose "solve" at h yields the variables {h} and whose candidate
    /// {c} certifies h without a solve only when |c − h| ≤ 0.5 (cap 4, grid 8: scan points
    /// 1e-3, 0.5, …, 3.5), the first chunk (2, 2.5, 3, 3.5) gets the cap's {4} and reuses it
    /// at 3.5 only; the next (1e-3, 0.5, 1, 1.5) gets {2}, the lowest certified delay of the
    /// chunk above, and reuses it at 1.5 only. The cap's optimal solve, six decide solves,
    /// two reused points — by hand from the rule — on one thread and on four alike.
    #[test]
    fn an_exactly_scan_tries_the_nearest_certified_delay_above() {
        use std::sync::Mutex;
        let fake = |h: f64, iterations: u32| {
            let mut r = LmiResult::not_solved("fake", "a criterion of known feasible set");
            (r.feasible, r.decided, r.iterations) = (Some(true), true, iterations);
            r.status =
                if iterations == 0 { crate::lmi::LmiStatus::FeasiblePoint } else { crate::lmi::LmiStatus::Solved };
            r.variables.insert("h".into(), crate::lmi::VarValue::Scalar(h));
            r
        };
        let run = |threads: usize| {
            let tried = Mutex::new(Vec::new());
            let decide = |h: f64, c: Option<&Arc<Candidate>>| {
                let c = c.and_then(|c| c["h"].as_scalar());
                tried.lock().expect("lock").push((h, c));
                match c {
                    Some(c) if (c - h).abs() <= 0.5 => fake(c, 0),
                    _ => fake(h, 3),
                }
            };
            let optimal = |h: f64| fake(h, 3);
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            let r = pool.install(|| {
                certified_intervals_deciding("fake", Claim::Exactly, 4.0, 1e-3, 8, &decide, &optimal, &|_| false)
            });
            let mut tried = tried.into_inner().expect("lock");
            tried.sort_by(|a, b| a.0.total_cmp(&b.0));
            (r, tried)
        };
        for threads in [1, 4] {
            let (r, tried) = run(threads);
            let expect: Vec<(f64, Option<f64>)> = [(1e-3, 2.0), (0.5, 2.0), (1.0, 2.0), (1.5, 2.0)]
                .into_iter()
                .chain([(2.0, 4.0), (2.5, 4.0), (3.0, 4.0), (3.5, 4.0)])
                .map(|(h, c)| (h, Some(c)))
                .collect();
            assert_eq!(tried, expect, "{threads} thread(s)");
            assert_eq!((r.solves, r.reused), (1 + 6, 2), "{threads} thread(s): {r:?}");
            assert_eq!(r.intervals, vec![[1e-3, 4.0]]);
        }
    }

    /// A [`Claim::Exactly`] cap whose optimal solve ends undecided gets the decide-mode solve
    /// (as the scan solved the cap before the cap was solved first): a criterion that holds
    /// everywhere on (0, 4] but whose optimal solve fails at the cap is still certified up to
    /// the cap, with the certified point kept and a note.
    #[test]
    fn an_undecided_optimal_cap_falls_back_to_the_decide_solve() {
        let fake = |feasible: Option<bool>, status: crate::lmi::LmiStatus| {
            let mut r = LmiResult::not_solved("fake", "a criterion of known feasible set");
            (r.feasible, r.decided, r.status, r.iterations) = (feasible, feasible.is_some(), status, 3);
            r
        };
        let decide = |_h: f64, _c: Option<&Arc<Candidate>>| fake(Some(true), crate::lmi::LmiStatus::FeasiblePoint);
        let optimal = |h: f64| {
            if h == 4.0 {
                fake(None, crate::lmi::LmiStatus::MaxIterations)
            } else {
                fake(Some(true), crate::lmi::LmiStatus::Solved)
            }
        };
        let r = certified_intervals_deciding("fake", Claim::Exactly, 4.0, 1e-3, 8, &decide, &optimal, &|_| false);
        assert_eq!(r.intervals, vec![[1e-3, 4.0]], "{r:?}");
        assert!(r.hit_cap && r.result.is_feasible(), "{r:?}");
        assert!(r.result.notes.iter().any(|n| n.contains("did not confirm")), "{:?}", r.result.notes);
        // The optimal cap, its decide solve, 8 scan points below the cap, the reported cap.
        assert_eq!(r.solves, 1 + 1 + 8 + 1);
    }
}
