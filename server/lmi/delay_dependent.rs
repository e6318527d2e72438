//! Delay-dependent stability criteria for x' = A x + Ad x(t − d(t)) and the largest
//! certified delay by bisection (SPEC §6 "beyond the paper", §7).
//!
//! Notation: ξ is the augmented state, eᵢ the block row selecting its i-th n-block,
//! A₀ = A e1 + Ad e2 (so x' = A₀ξ), He(N) = N + Nᵀ. All variables P, S, Q, R are symmetric
//! positive definite unless stated.
//!
//! ## Jensen, constant delay — [`jensen_constant`]
//!
//! V = xᵀPx + ∫_{t−h}^{t} xᵀSx ds + h ∫_{−h}^{0}∫_{t+θ}^{t} ẋᵀRẋ ds dθ, ξ = [x; x(t−h)],
//! Jensen's inequality h∫_{t−h}^{t}ẋᵀRẋ ≥ (x − x_h)ᵀR(x − x_h):
//!
//! ```text
//!   Ψ(h) = He(e1ᵀ P A₀) + e1ᵀSe1 − e2ᵀSe2 + h² A₀ᵀRA₀ − (e1 − e2)ᵀR(e1 − e2)  ≺ 0
//! ```
//!
//! (the classical Jensen-inequality condition: Gu 2000; Gu, Kharitonov & Chen 2003,
//! *Stability of Time-Delay Systems*; it is the Wirtinger theorem below with the Wirtinger
//! term dropped, and matches Fridman & Shaked's descriptor criterion on the benchmark.) Ψ(h) is nondecreasing in h for fixed variables (h²A₀ᵀRA₀ ⪰ 0), so feasibility
//! at h certifies **every constant delay in [0, h]** and the feasible set is an interval.
//!
//! ## Jensen + reciprocally convex combination, time-varying delay — [`jensen_rcc_time_varying_delay`]
//!
//! Park, Ko & Jeong 2011 ("Reciprocally convex approach to stability of systems with
//! time-varying delays", Automatica 47(1), 235–238): for 0 ≤ d(t) ≤ h,
//! V = xᵀPx + ∫_{t−d(t)}^{t} xᵀQ1x + ∫_{t−h}^{t} xᵀQ2x + h∫_{−h}^{0}∫_{t+θ}^{t} ẋᵀRẋ,
//! ξ = [x; x(t−d(t)); x(t−h)], Γ = [e1 − e2; e2 − e3], S an n×n free matrix. Jensen's
//! inequality on [t−d, t] and [t−h, t−d] and the reciprocally convex lemma with α = d/h
//! ((1/α)aᵀRa + (1/(1−α))bᵀRb ≥ [a; b]ᵀ[R S; Sᵀ R][a; b]) give V̇ ≤ ξᵀΞξ with
//!
//! ```text
//!   rate bounded, d'(t) ≤ τD < 1  (DelayRate::Bounded(τD)):
//!   Ξ(h) = He(e1ᵀ P A₀) + e1ᵀ(Q1 + Q2)e1 − (1 − τD) e2ᵀQ1e2 − e3ᵀQ2e3 + h² A₀ᵀRA₀
//!          − Γᵀ [R S; Sᵀ R] Γ  ≺ 0,          [R S; Sᵀ R] ≻ 0;
//!
//!   rate unknown  (DelayRate::Unknown): Q1 dropped (V then has no d(t)-dependent term, so
//!   V̇ has no d'(t) in it), as the literature does for an unknown delay derivative:
//!   Ξᵤ(h) = He(e1ᵀ P A₀) + e1ᵀQ2e1 − e3ᵀQ2e3 + h² A₀ᵀRA₀ − Γᵀ [R S; Sᵀ R] Γ  ≺ 0,
//!          [R S; Sᵀ R] ≻ 0.
//! ```
//!
//! Ξ(h) covers every delay function with 0 ≤ d(t) ≤ h and d' ≤ τD (hence |d'| ≤ τD); Ξᵤ(h)
//! every (measurable) d(t) ∈ [0, h] whatever its derivative (fast-varying delays, jumps
//! included). Both are nondecreasing in h for fixed variables, so the feasible set is an
//! interval. **Ordering.** Ξ is nondecreasing in τD, so h*(τD) is nonincreasing in τD; a
//! feasible point of Ξᵤ extends to Ξ(τD) with Q1 = εI for a small ε > 0 (the added
//! ε(e1ᵀe1 − (1 − τD)e2ᵀe2) keeps it negative definite), so **the unknown-rate h\* is at most
//! h\*(τD) for every τD < 1**. With τD = 0 and ξ restricted to x(t−h) = x(t−d), Ξ is
//! Ψ(h) of [`jensen_constant`] with S = Q1 + Q2, so h*(0) ≤ the constant-delay Jensen h*.
//! [`jensen_rcc`] is the bounded-rate form kept for its callers.
//!
//! ## Wirtinger + reciprocally convex combination, time-varying delay — [`wirtinger_rcc_time_varying_delay`]
//!
//! Seuret & Gouaisbaut 2013 ("Wirtinger-based integral inequality: application to
//! time-delay systems", Automatica 49(9), 2860–2866), the time-varying-delay criterion:
//! Wirtinger's inequality on [t−d(t), t] and on [t−h, t−d(t)], combined by the reciprocally
//! convex lemma (Park et al. 2011) with R̃ = diag(R, 3R). For 0 ≤ d(t) ≤ h, |d'(t)| ≤ τD < 1:
//! V = x̃ᵀPx̃ + ∫_{t−d(t)}^{t} xᵀQx + ∫_{t−h}^{t} xᵀSx + h∫_{−h}^{0}∫_{t+θ}^{t} ẋᵀRẋ with
//! x̃ = [x; (1/h)∫_{t−d(t)}^{t}x; (1/h)∫_{t−h}^{t−d(t)}x] (P ∈ S³ⁿ: the augmented state
//! [x; ∫_{t−d}^{t}x; ∫_{t−h}^{t−d}x] divided by the constant h, so that every block of x̃ carries
//! the unit of x, as [`super::scaling`] needs — the same LMI up to a constant congruence of P;
//! this functional reproduces the paper's time-varying rows on the benchmark to 0.02 %, see
//! below),
//! ξ = [x; x(t−d); x(t−h); ν1; ν2], ν1 = (1/d)∫_{t−d}^{t}x, ν2 = (1/(h−d))∫_{t−h}^{t−d}x,
//! α = d/h, so x̃ = G₁(α)ξ and x̃' = G₀(d')ξ:
//!
//! ```text
//!   Φ(α, d') = He(G₁(α)ᵀ P G₀(d')) + e1ᵀ(Q + S)e1 − (1 − d') e2ᵀQe2 − e3ᵀSe3 + h² A₀ᵀRA₀
//!              − Γᵀ [R̃ X; Xᵀ R̃] Γ,
//!   G₁(α) = [e1; α e4; (1 − α) e5],   G₀(d') = [A₀; (e1 − (1 − d')e2)/h; ((1 − d')e2 − e3)/h],
//!   Γ = [e1 − e2; e1 + e2 − 2e4; e2 − e3; e2 + e3 − 2e5],   R̃ = diag(R, 3R),  X ∈ R²ⁿˣ²ⁿ free,
//!
//!   Φ(α, d') ≺ 0 for α ∈ {0, 1}, d' ∈ {−τD, τD},   [R̃ X; Xᵀ R̃] ≻ 0,   P, Q, S, R ≻ 0.
//! ```
//!
//! Φ is affine in α and in d' separately, so its four vertices cover every (d, d') in
//! [0, h] × [−τD, τD] (this criterion uses both bounds of |d'| ≤ τD; Jensen + RCC only
//! d' ≤ τD). Wirtinger's inequality is h∫_a^b ẋᵀRẋ ≥ (h/(b−a))[(x(b) − x(a))ᵀR(·) + 3ΩᵀRΩ],
//! Ω = x(b) + x(a) − (2/(b−a))∫_a^b x.
//!
//! **Unknown rate** (DelayRate::Unknown): the d(t)-dependent parts of V are dropped — Q, and
//! the split of the integral in x̃, whose derivative involves d' — leaving
//! x̃ = [x; (1/h)∫_{t−h}^{t}x] (P ∈ S²ⁿ, the averaged state of [`wirtinger_constant`]):
//!
//! ```text
//!   Φᵤ(α) = He(G₁ᵤ(α)ᵀ P G₀ᵤ) + e1ᵀSe1 − e3ᵀSe3 + h² A₀ᵀRA₀ − Γᵀ [R̃ X; Xᵀ R̃] Γ ≺ 0, α ∈ {0, 1},
//!   G₁ᵤ(α) = [e1; α e4 + (1 − α) e5],   G₀ᵤ = [A₀; (e1 − e3)/h],   [R̃ X; Xᵀ R̃] ≻ 0.
//! ```
//!
//! **Ordering.** The vertex set grows with τD, so h*(τD) is nonincreasing in τD. With
//! T = [I 0 0; 0 I I], Tx̃ is the unknown-rate x̃ and TG₀(d') = G₀ᵤ for every d', so a feasible
//! unknown-rate point (P, S, R, X) gives the bounded-rate point (TᵀPT + εI, Q = εI, S, R, X):
//! **the unknown-rate h\* is at most h\*(τD) for every τD**. Restricting Φ(1, 0) at τD = 0 to
//! x(t−h) = x(t−d), ν2 = x(t−h) (the second Wirtinger term vanishes, G₀'s third row too) gives
//! Φ of [`wirtinger_constant`] with the leading 2n×2n block of P and S + Q in place of S, so
//! **at τD = 0 this criterion certifies no more than the constant-delay Wirtinger criterion**
//! (it must cover every constant delay in [0, h], the constant-delay one only h; the inequality
//! cannot go the other way), hence never beyond the exact constant-delay limit either. With
//! P = diag(P_J, εI), X = diag(S_J, 0), a feasible Jensen + RCC point (P_J, Q1, Q2, R, S_J) is
//! a feasible point here (the extra −3(…)ᵀR(…) terms are negative definite in the ν
//! directions), so it certifies **at least** what [`jensen_rcc_time_varying_delay`] does for
//! the same rate. Φ depends on h also through G₀, so the feasible set is assumed (not proven)
//! to be an interval by the bisection.
//!
//! ## Robust versions (S-procedure)
//!
//! [`super::robust_delay`] states both criteria for the uncertain sliding motion
//! z' = (Ā + D̄ΣĒ)z + (Ād + D̄dΣdĒd)z(t − d(t)) with the blocks of this module.
//!
//! ## Wirtinger, constant delay — [`wirtinger_constant`]
//!
//! Seuret & Gouaisbaut 2013 ("Wirtinger-based integral inequality: application to time-delay
//! systems", Automatica 49(9), 2860–2866, §4): V = x̃ᵀPx̃ + ∫xᵀSx +
//! h∫∫ẋᵀRẋ with x̃ = [x; ∫_{t−h}^{t}x ds], P ∈ S²ⁿ ≻ 0, ξ = [x; x(t−h); (1/h)∫_{t−h}^{t}x ds],
//! Wirtinger's inequality h∫ẋᵀRẋ ≥ (e1−e2)ᵀR(e1−e2) + 3(e1+e2−2e3)ᵀR(e1+e2−2e3) (in ξ):
//!
//! ```text
//!   Φ(h) = He(G₁ᵀ P G₀) + e1ᵀSe1 − e2ᵀSe2 + h² A₀ᵀRA₀
//!          − (e1 − e2)ᵀR(e1 − e2) − 3 (e1 + e2 − 2e3)ᵀR(e1 + e2 − 2e3)  ≺ 0,
//!   G₁ = [e1; h e3],  G₀ = [A₀; e1 − e2].
//! ```
//!
//! The studio solves it for P' = diag(I, hI) P diag(I, hI), the matrix of V in the averaged
//! state [x; (1/h)∫x] whose two halves carry the same unit: He(G₁ᵀPG₀) = He(G₁'ᵀP'G₀') with
//! G₁' = [e1; e3], G₀' = [A₀; (e1 − e2)/h] — the same LMI (a congruence of the variable), but
//! one whose every term changes by one power of s under a change of time unit, as the
//! equilibration of [`super::scaling`] needs. The reported `P` is P'.
//!
//! Certifies the constant delay h. Φ depends on h also through G₁, so monotonicity in h is
//! not structural: the bisection assumes the feasible set is an interval (as the literature's
//! tables do) and reports the bracket it found.
//!
//! ## Benchmark (tests)
//!
//! x' = [−2 0; 0 −0.9]x + [−1 0; −1 −1]x(t−h): the characteristic function factors as
//! (s + 2 + e^{−sh})(s + 0.9 + e^{−sh}), so the exact constant-delay limit is
//! h = (π − arccos 0.9)/√0.19 ≈ 6.1725. Seuret & Gouaisbaut 2013, Table 1, list 4.47 for the
//! Jensen/Fridman-type criteria (4.36 for Park 1999) and 6.059 for the Wirtinger-based one.
//! Time-varying delay, the same paper: 4.703, 3.834, 2.420, 2.137 for τD = 0.1, 0.2, 0.5, 0.8
//! (the studio, default settings: 4.7022, 3.8332, 2.4205, 2.1372; with margin_tol = solver_tol
//! = 1e-10: 4.7038, 3.8345, 2.4209, 2.1378, which truncate to the printed rows). Jensen + RCC
//! (Park et al. 2011's criterion) gives 3.6571, 3.1625, 2.3365, 1.9336, 1.8720 for τD = 0.1,
//! 0.2, 0.5, 0.8, 0.9 and 1.8657 for an unknown rate (default settings). The default
//! margin_tol = 1e-8 costs 0.02–0.12 % of h* against 1e-10 here.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::certificate::{LmiResult, solve_and_certify};
use super::criteria::{square_pair, tau};
use super::intervals::{Claim, DEFAULT_GRID, certified_intervals_pruned};
use super::model::{Affine, BlockLmi, LmiProblem, MatVar, ScalarVar};
use super::solve::LmiSettings;

/// Result of a largest-delay search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayBoundResult {
    /// Which criterion was bisected.
    pub criterion: String,
    /// Largest certified delay h* (0 when none was certified).
    pub h_max: f64,
    /// Whether some h > 0 was certified.
    pub certified: bool,
    /// Whether the criterion still holds at `d_cap` (then h* = d_cap is only a lower bound
    /// of what the criterion could certify).
    pub hit_cap: bool,
    /// Smallest delay tested and *not* certified above `h_max` (the upper end of the final
    /// bracket); `None` when the cap was hit.
    pub first_uncertified: Option<f64>,
    /// Every certified interval found in [0, d_cap] (`h_max` is the upper end of the first
    /// one only when it starts at 0).
    #[serde(default)]
    pub certified_intervals: Vec<[f64; 2]>,
    /// Bisection tolerance (seconds): first_uncertified − h_max ≤ tol_secs.
    pub tol_secs: f64,
    /// The cap of the search.
    pub d_cap: f64,
    /// τD used (0 = constant delay); JSON `null` (NaN) when the rate is unknown.
    #[serde(with = "super::certificate::lossy_f64")]
    pub tau_d: f64,
    /// Whether the criterion assumed nothing of d'(t) ([`DelayRate::Unknown`]).
    #[serde(default)]
    pub rate_unknown: bool,
    /// Number of LMI solves.
    pub solves: u32,
    /// How many of them were undecided (stopped by a limit, or the check disagreed): the
    /// search treats them as "not certified", so `h_max` stays a certified value.
    #[serde(default)]
    pub undecided_solves: u32,
    /// The LMI result at h* (when certified), else at the smallest delay tried.
    pub result: LmiResult,
    /// Notes.
    pub notes: Vec<String>,
}

fn check_pair(a: &DMatrix<f64>, ad: &DMatrix<f64>) -> Result<usize, String> {
    Ok(square_pair(("A", "Ad"), a, ad)?)
}

fn check_h(h: f64) -> Result<(), String> {
    if h.is_finite() && h > 0.0 { Ok(()) } else { Err(format!("delay bound h must be finite and > 0, got {h}")) }
}

/// Block row eᵢ (n × k·n) selecting block i of k.
fn sel(n: usize, k: usize, i: usize) -> DMatrix<f64> {
    let mut e = DMatrix::zeros(n, k * n);
    e.view_mut((0, i * n), (n, n)).fill_with_identity();
    e
}

fn finish(mut r: LmiResult, h: f64, tau_d: f64, note: &str) -> LmiResult {
    r.params.insert("h".into(), h);
    r.params.insert("tau_d".into(), tau_d);
    r.notes.push(note.into());
    r
}

/// Jensen-based criterion for a **constant** delay h (module doc). Variables P, S, R.
pub fn jensen_constant(a: &DMatrix<f64>, ad: &DMatrix<f64>, h: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "jensen_constant_delay";
    let n = match check_pair(a, ad).and_then(|n| check_h(h).map(|_| n)) {
        Ok(n) => n,
        Err(e) => return LmiResult::invalid(NAME, e),
    };
    let mut p = LmiProblem::new();
    let pv = p.sym_pd("P", n);
    let sv = p.sym_pd("S", n);
    let rv = p.sym_pd("R", n);
    let e1 = sel(n, 2, 0);
    let e2 = sel(n, 2, 1);
    let a0 = a * &e1 + ad * &e2;
    let g = &e1 - &e2;
    let mut l = BlockLmi::new("Ψ(h) Jensen", vec![2 * n]);
    l.add(
        0,
        0,
        Affine::lxr(&e1.transpose(), pv, &a0).he()
            + Affine::lxr(&e1.transpose(), sv, &e1)
            + Affine::lxr(&e2.transpose(), sv, &e2).scale(-1.0)
            + Affine::lxr(&a0.transpose(), rv, &a0).scale(h * h)
            + Affine::lxr(&g.transpose(), rv, &g).scale(-1.0),
    );
    p.add_lmi(l);
    finish(
        solve_and_certify(NAME, &p, settings),
        h,
        0.0,
        "Jensen-based LK (constant delay): certifies every constant delay in [0, h]",
    )
}

/// Bound on the delay derivative assumed by a time-varying-delay criterion.
///
/// Serialised as `{"bounded": τD}` or `"unknown"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelayRate {
    /// |d'(t)| ≤ τD with τD ∈ [0, 1) (SPEC §0). Jensen + RCC uses only d' ≤ τD, Wirtinger +
    /// RCC both bounds.
    Bounded(f64),
    /// Nothing is known of d'(t): the d(t)-dependent LK term is dropped (module doc).
    Unknown,
}

impl DelayRate {
    /// τD when the rate is bounded.
    pub fn tau_d(&self) -> Option<f64> {
        match self {
            DelayRate::Bounded(t) => Some(*t),
            DelayRate::Unknown => None,
        }
    }

    /// τD ∈ [0, 1) for a bounded rate.
    pub(crate) fn validate(&self) -> Result<(), String> {
        match self {
            DelayRate::Bounded(t) => Ok(tau(*t)?),
            DelayRate::Unknown => Ok(()),
        }
    }

    /// A short description for notes: `d'(t) ≤ τD`, or `|d'(t)| ≤ τD` when the criterion uses
    /// both bounds.
    pub(crate) fn describe(&self, two_sided: bool) -> String {
        match self {
            DelayRate::Bounded(t) if two_sided => format!("|d'(t)| ≤ τD = {t}"),
            DelayRate::Bounded(t) => format!("d'(t) ≤ τD = {t}"),
            DelayRate::Unknown => "d'(t) unknown (no rate bound)".into(),
        }
    }
}

/// One norm-bounded uncertainty pair D Σ E, ‖Σ‖ ≤ 1 (D is n×q, E is q'×n, both nonzero).
#[derive(Debug, Clone, Copy)]
pub(crate) struct UncertaintyPair<'a> {
    pub d: &'a DMatrix<f64>,
    pub e: &'a DMatrix<f64>,
}

/// x' = (A + D Σ E) x + (Ad + Dd Σd Ed) x(t − d(t)), a pair `None` when it is absent. The
/// shapes are assumed validated by the caller.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DelayPlant<'a> {
    pub a: &'a DMatrix<f64>,
    pub ad: &'a DMatrix<f64>,
    pub unc: Option<UncertaintyPair<'a>>,
    pub unc_d: Option<UncertaintyPair<'a>>,
}

impl<'a> DelayPlant<'a> {
    fn nominal(a: &'a DMatrix<f64>, ad: &'a DMatrix<f64>) -> Self {
        Self { a, ad, unc: None, unc_d: None }
    }
}

/// The augmented vector ξ = [state part (k n-blocks); w (q, if ΔA is present); w_d (qd, if
/// ΔAd is present)], one block of the [`BlockLmi`] per part, so that the equilibration of
/// [`super::scaling`] can scale the uncertainty channels on their own. Row maps of ξ are
/// written as full matrices (rows × dim ξ) and split into blocks here; all-zero pieces are
/// left out (they contribute nothing).
struct Xi {
    n: usize,
    sizes: Vec<usize>,
    offs: Vec<usize>,
    w: Option<usize>,
    wd: Option<usize>,
}

impl Xi {
    fn new(n: usize, k: usize, q: Option<usize>, qd: Option<usize>) -> Self {
        let mut sizes = vec![k * n];
        let w = q.map(|q| {
            sizes.push(q);
            sizes.len() - 1
        });
        let wd = qd.map(|q| {
            sizes.push(q);
            sizes.len() - 1
        });
        let mut offs = Vec::with_capacity(sizes.len());
        let mut acc = 0;
        for s in &sizes {
            offs.push(acc);
            acc += s;
        }
        Self { n, sizes, offs, w, wd }
    }

    fn dim(&self) -> usize {
        self.sizes.iter().sum()
    }

    /// e_i (n × dim ξ): the i-th n-block of the state part.
    fn e(&self, i: usize) -> DMatrix<f64> {
        let mut e = DMatrix::zeros(self.n, self.dim());
        e.view_mut((0, i * self.n), (self.n, self.n)).fill_with_identity();
        e
    }

    /// The selector of block b (sizes[b] × dim ξ).
    fn block_selector(&self, b: usize) -> DMatrix<f64> {
        let mut e = DMatrix::zeros(self.sizes[b], self.dim());
        e.view_mut((0, self.offs[b]), (self.sizes[b], self.sizes[b])).fill_with_identity();
        e
    }

    /// A₀ with x' = A₀ ξ: A e1 + Ad e2 (+ D e_w + Dd e_wd).
    fn a0(&self, p: &DelayPlant) -> DMatrix<f64> {
        let mut a0 = p.a * self.e(0) + p.ad * self.e(1);
        if let (Some(u), Some(b)) = (p.unc, self.w) {
            a0 += u.d * self.block_selector(b);
        }
        if let (Some(u), Some(b)) = (p.unc_d, self.wd) {
            a0 += u.d * self.block_selector(b);
        }
        a0
    }

    /// Columns of block b of `m`, or `None` when they are all zero (or the block is empty).
    fn piece(&self, m: &DMatrix<f64>, b: usize) -> Option<DMatrix<f64>> {
        if self.sizes[b] == 0 {
            return None;
        }
        let p = m.columns(self.offs[b], self.sizes[b]).into_owned();
        if p.iter().all(|v| *v == 0.0) { None } else { Some(p) }
    }

    /// c · He(Lᵀ X R) (X symmetric or full).
    fn he(&self, lmi: &mut BlockLmi, left: &DMatrix<f64>, x: MatVar, right: &DMatrix<f64>, c: f64) {
        let nb = self.sizes.len();
        for i in 0..nb {
            for j in 0..=i {
                let mut a = Affine::zero();
                if let (Some(li), Some(rj)) = (self.piece(left, i), self.piece(right, j)) {
                    a = a + Affine::lxr(&li.transpose(), x, &rj);
                }
                if let (Some(ri), Some(lj)) = (self.piece(right, i), self.piece(left, j)) {
                    a = a + Affine::lxtr(&ri.transpose(), x, &lj);
                }
                if !a.terms.is_empty() {
                    lmi.add(i, j, a.scale(c));
                }
            }
        }
    }

    /// c · Lᵀ X L (X symmetric).
    fn quad(&self, lmi: &mut BlockLmi, rows: &DMatrix<f64>, x: MatVar, c: f64) {
        let nb = self.sizes.len();
        for i in 0..nb {
            for j in 0..=i {
                if let (Some(li), Some(lj)) = (self.piece(rows, i), self.piece(rows, j)) {
                    lmi.add(i, j, Affine::lxr(&li.transpose(), x, &lj).scale(c));
                }
            }
        }
    }

    /// c · s · Lᵀ M L (s a scalar variable, M symmetric).
    fn scalar_quad(&self, lmi: &mut BlockLmi, rows: &DMatrix<f64>, s: ScalarVar, m: &DMatrix<f64>, c: f64) {
        let nb = self.sizes.len();
        for i in 0..nb {
            for j in 0..=i {
                if let (Some(li), Some(lj)) = (self.piece(rows, i), self.piece(rows, j)) {
                    lmi.add(i, j, Affine::scalar(s, &(li.transpose() * m * &lj)).scale(c));
                }
            }
        }
    }

    /// The S-procedure multipliers: φ(‖Ē x‖² − ‖w‖²) ≥ 0 and φd(‖Ēd x(t−d)‖² − ‖w_d‖²) ≥ 0
    /// with w = ΣĒx, w_d = ΣdĒd x(t−d) (one multiplier per independent Σ), added to every
    /// LMI of `lmis` (the same scalar in each).
    fn s_procedure(&self, p: &mut LmiProblem, lmis: &mut [&mut BlockLmi], plant: &DelayPlant) {
        if let (Some(u), Some(b)) = (plant.unc, self.w) {
            let phi = p.scalar_pos("phi");
            let ete = u.e.transpose() * u.e;
            let eye = DMatrix::identity(self.sizes[b], self.sizes[b]);
            for l in lmis.iter_mut() {
                self.scalar_quad(l, &self.e(0), phi, &ete, 1.0);
                self.scalar_quad(l, &self.block_selector(b), phi, &eye, -1.0);
            }
        }
        if let (Some(u), Some(b)) = (plant.unc_d, self.wd) {
            let phi_d = p.scalar_pos("phi_d");
            let ete = u.e.transpose() * u.e;
            let eye = DMatrix::identity(self.sizes[b], self.sizes[b]);
            for l in lmis.iter_mut() {
                self.scalar_quad(l, &self.e(1), phi_d, &ete, 1.0);
                self.scalar_quad(l, &self.block_selector(b), phi_d, &eye, -1.0);
            }
        }
    }
}

fn xi_for(plant: &DelayPlant, k: usize) -> Xi {
    Xi::new(plant.a.nrows(), k, plant.unc.map(|u| u.d.ncols()), plant.unc_d.map(|u| u.d.ncols()))
}

/// The Jensen + reciprocally convex problem of the module doc (with the S-procedure blocks of
/// [`super::robust_delay`] when the plant carries uncertainty). Variables P, Q1 (bounded rate
/// only), Q2, R, S, then phi / phi_d.
pub(crate) fn jensen_rcc_problem(plant: &DelayPlant, h: f64, rate: DelayRate) -> LmiProblem {
    let n = plant.a.nrows();
    let xi = xi_for(plant, 3);
    let mut p = LmiProblem::new();
    let pv = p.sym_pd("P", n);
    let q1 = rate.tau_d().map(|t| (p.sym_pd("Q1", n), t));
    let q2 = p.sym_pd("Q2", n);
    let rv = p.sym_pd("R", n);
    let sv = p.full("S", n, n);
    let (e1, e2, e3) = (xi.e(0), xi.e(1), xi.e(2));
    let a0 = xi.a0(plant);
    let g1 = &e1 - &e2;
    let g2 = &e2 - &e3;
    let name = match rate {
        DelayRate::Bounded(_) => "Ξ(h) Jensen + reciprocally convex",
        DelayRate::Unknown => "Ξᵤ(h) Jensen + reciprocally convex, unknown rate",
    };
    let mut l = BlockLmi::new(name, xi.sizes.clone());
    xi.he(&mut l, &e1, pv, &a0, 1.0);
    if let Some((q1, t)) = q1 {
        xi.quad(&mut l, &e1, q1, 1.0);
        xi.quad(&mut l, &e2, q1, -(1.0 - t));
    }
    xi.quad(&mut l, &e1, q2, 1.0);
    xi.quad(&mut l, &e3, q2, -1.0);
    xi.quad(&mut l, &a0, rv, h * h);
    xi.quad(&mut l, &g1, rv, -1.0);
    xi.quad(&mut l, &g2, rv, -1.0);
    xi.he(&mut l, &g1, sv, &g2, -1.0);
    xi.s_procedure(&mut p, &mut [&mut l], plant);
    p.add_lmi(l);
    let eye = DMatrix::identity(n, n);
    let mut rc = BlockLmi::new("[R S; Sᵀ R] > 0", vec![n, n]);
    rc.add(0, 0, Affine::var(rv).scale(-1.0));
    rc.add(1, 0, Affine::lxtr(&eye, sv, &eye).scale(-1.0));
    rc.add(1, 1, Affine::var(rv).scale(-1.0));
    p.add_lmi(rc);
    p
}

/// The Wirtinger + reciprocally convex problem of the module doc (with the S-procedure blocks
/// of [`super::robust_delay`] when the plant carries uncertainty). Variables P (3n×3n for a
/// bounded rate, 2n×2n for an unknown one), Q (bounded rate only), S, R, X (2n×2n), then
/// phi / phi_d.
pub(crate) fn wirtinger_rcc_problem(plant: &DelayPlant, h: f64, rate: DelayRate) -> LmiProblem {
    let n = plant.a.nrows();
    let xi = xi_for(plant, 5);
    let dim = xi.dim();
    let (e1, e2, e3, e4, e5) = (xi.e(0), xi.e(1), xi.e(2), xi.e(3), xi.e(4));
    let a0 = xi.a0(plant);
    let stack = |rows: &[&DMatrix<f64>]| {
        let mut m = DMatrix::zeros(rows.len() * n, dim);
        for (k, r) in rows.iter().enumerate() {
            m.view_mut((k * n, 0), (n, dim)).copy_from(r);
        }
        m
    };
    /// One vertex of Φ: its name, G₁, G₀ and the coefficient of e2ᵀQe2 (bounded rate only).
    struct Vertex {
        name: String,
        g1: DMatrix<f64>,
        g0: DMatrix<f64>,
        q: Option<f64>,
    }
    let mut vertices: Vec<Vertex> = Vec::new();
    let pdim = match rate {
        DelayRate::Bounded(t) => {
            // x̃ = [x; (1/h)∫_{t−d}^{t}x; (1/h)∫_{t−h}^{t−d}x] = G₁(α)ξ, α = d/h; x̃' = G₀(d')ξ.
            let rates: Vec<f64> = if t == 0.0 { vec![0.0] } else { vec![-t, t] };
            for (alpha, vname) in [(0.0, "d = 0"), (1.0, "d = h")] {
                for &dd in &rates {
                    let g1 = stack(&[&e1, &(&e4 * alpha), &(&e5 * (1.0 - alpha))]);
                    let g0 = stack(&[&a0, &((&e1 - &e2 * (1.0 - dd)) / h), &((&e2 * (1.0 - dd) - &e3) / h)]);
                    vertices.push(Vertex { name: format!("{vname}, d' = {dd}"), g1, g0, q: Some(-(1.0 - dd)) });
                }
            }
            3 * n
        }
        DelayRate::Unknown => {
            // x̃ = [x; (1/h)∫_{t−h}^{t}x] = [e1; α e4 + (1 − α) e5]ξ, x̃' = [A₀; (e1 − e3)/h]ξ.
            let g0 = stack(&[&a0, &((&e1 - &e3) / h)]);
            for (alpha, vname) in [(0.0, "d = 0"), (1.0, "d = h")] {
                let g1 = stack(&[&e1, &(&e4 * alpha + &e5 * (1.0 - alpha))]);
                vertices.push(Vertex { name: vname.to_string(), g1, g0: g0.clone(), q: None });
            }
            2 * n
        }
    };
    let mut p = LmiProblem::new();
    let pv = p.sym_pd("P", pdim);
    let qv = rate.tau_d().map(|_| p.sym_pd("Q", n));
    let sv = p.sym_pd("S", n);
    let rv = p.sym_pd("R", n);
    let xv = p.full("X", 2 * n, 2 * n);
    let w11 = &e1 - &e2;
    let w12 = &e1 + &e2 - &e4 * 2.0;
    let w21 = &e2 - &e3;
    let w22 = &e2 + &e3 - &e5 * 2.0;
    let gam1 = stack(&[&w11, &w12]);
    let gam2 = stack(&[&w21, &w22]);
    let label = match rate {
        DelayRate::Bounded(_) => "Φ Wirtinger + reciprocally convex",
        DelayRate::Unknown => "Φᵤ Wirtinger + reciprocally convex, unknown rate",
    };
    let mut lmis: Vec<BlockLmi> = Vec::with_capacity(vertices.len());
    for v in &vertices {
        let mut l = BlockLmi::new(format!("{label} at {}", v.name), xi.sizes.clone());
        xi.he(&mut l, &v.g1, pv, &v.g0, 1.0);
        if let (Some(q), Some(c)) = (qv, v.q) {
            xi.quad(&mut l, &e1, q, 1.0);
            xi.quad(&mut l, &e2, q, c);
        }
        xi.quad(&mut l, &e1, sv, 1.0);
        xi.quad(&mut l, &e3, sv, -1.0);
        xi.quad(&mut l, &a0, rv, h * h);
        xi.quad(&mut l, &w11, rv, -1.0);
        xi.quad(&mut l, &w12, rv, -3.0);
        xi.quad(&mut l, &w21, rv, -1.0);
        xi.quad(&mut l, &w22, rv, -3.0);
        xi.he(&mut l, &gam1, xv, &gam2, -1.0);
        lmis.push(l);
    }
    {
        let mut refs: Vec<&mut BlockLmi> = lmis.iter_mut().collect();
        xi.s_procedure(&mut p, &mut refs, plant);
    }
    for l in lmis {
        p.add_lmi(l);
    }
    // [R̃ X; Xᵀ R̃] ≻ 0, R̃ = diag(R, 3R).
    let eye = DMatrix::identity(n, n);
    let mut top = DMatrix::zeros(n, 2 * n);
    top.view_mut((0, 0), (n, n)).copy_from(&eye);
    let mut bot = DMatrix::zeros(n, 2 * n);
    bot.view_mut((0, n), (n, n)).copy_from(&eye);
    let rtilde =
        || Affine::lxr(&top.transpose(), rv, &top).scale(-1.0) + Affine::lxr(&bot.transpose(), rv, &bot).scale(-3.0);
    let eye2 = DMatrix::identity(2 * n, 2 * n);
    let mut rc = BlockLmi::new("[R̃ X; Xᵀ R̃] > 0", vec![2 * n, 2 * n]);
    rc.add(0, 0, rtilde());
    rc.add(1, 0, Affine::lxtr(&eye2, xv, &eye2).scale(-1.0));
    rc.add(1, 1, rtilde());
    p.add_lmi(rc);
    p
}

fn finish_rate(mut r: LmiResult, h: f64, rate: DelayRate, note: String) -> LmiResult {
    r.params.insert("h".into(), h);
    match rate {
        DelayRate::Bounded(t) => {
            r.params.insert("tau_d".into(), t);
        }
        DelayRate::Unknown => {
            r.params.insert("rate_unknown".into(), 1.0);
        }
    }
    r.notes.push(note);
    r
}

/// Jensen + reciprocally convex criterion (Park, Ko & Jeong 2011) for a **time-varying**
/// delay 0 ≤ d(t) ≤ h, with d'(t) ≤ τD < 1 ([`DelayRate::Bounded`]; only this upper bound of
/// |d'| ≤ τD is used) or no rate bound
/// ([`DelayRate::Unknown`], Q1 dropped); the LMIs are written out in the module doc.
/// Variables P, Q1 (bounded rate only), Q2, R, S. Params `h`, and `tau_d` or `rate_unknown`.
pub fn jensen_rcc_time_varying_delay(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    h: f64,
    rate: DelayRate,
    settings: &LmiSettings,
) -> LmiResult {
    const NAME: &str = "jensen_rcc_time_varying_delay";
    if let Err(e) = check_pair(a, ad).and_then(|_| check_h(h)).and_then(|_| rate.validate()) {
        return LmiResult::invalid(NAME, e);
    }
    let p = jensen_rcc_problem(&DelayPlant::nominal(a, ad), h, rate);
    finish_rate(
        solve_and_certify(NAME, &p, settings),
        h,
        rate,
        format!(
            "Jensen + reciprocally convex LK (Park et al. 2011): certifies every delay with 0 ≤ d(t) ≤ h, {}",
            rate.describe(false)
        ),
    )
}

/// Jensen + reciprocally convex criterion (Park et al. 2011) for a **time-varying** delay
/// 0 ≤ d(t) ≤ h, d'(t) ≤ τD < 1: [`jensen_rcc_time_varying_delay`] with
/// [`DelayRate::Bounded`]`(tau_d)`. Variables P, Q1, Q2, R, S.
pub fn jensen_rcc(a: &DMatrix<f64>, ad: &DMatrix<f64>, h: f64, tau_d: f64, settings: &LmiSettings) -> LmiResult {
    jensen_rcc_time_varying_delay(a, ad, h, DelayRate::Bounded(tau_d), settings)
}

/// Wirtinger + reciprocally convex criterion (Seuret & Gouaisbaut 2013, time-varying delay)
/// for 0 ≤ d(t) ≤ h with |d'(t)| ≤ τD < 1 or an unknown rate (Q and the split of x̃
/// dropped); the LMIs are written out in the module doc. Variables P (3n×3n for a bounded
/// rate, 2n×2n for an unknown one; in averaged states), Q (bounded rate only), S, R, X
/// (2n×2n). Params `h`, and `tau_d` or `rate_unknown`.
pub fn wirtinger_rcc_time_varying_delay(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    h: f64,
    rate: DelayRate,
    settings: &LmiSettings,
) -> LmiResult {
    const NAME: &str = "wirtinger_rcc_time_varying_delay";
    if let Err(e) = check_pair(a, ad).and_then(|_| check_h(h)).and_then(|_| rate.validate()) {
        return LmiResult::invalid(NAME, e);
    }
    let p = wirtinger_rcc_problem(&DelayPlant::nominal(a, ad), h, rate);
    finish_rate(
        solve_and_certify(NAME, &p, settings),
        h,
        rate,
        format!(
            "Wirtinger + reciprocally convex LK (Seuret & Gouaisbaut 2013): certifies every delay with 0 ≤ d(t) ≤ h, {}",
            rate.describe(true)
        ),
    )
}

/// Wirtinger-based criterion (Seuret & Gouaisbaut 2013) for a **constant** delay h (module
/// doc). Variables P (2n×2n), S, R.
pub fn wirtinger_constant(a: &DMatrix<f64>, ad: &DMatrix<f64>, h: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "wirtinger_constant_delay";
    let n = match check_pair(a, ad).and_then(|n| check_h(h).map(|_| n)) {
        Ok(n) => n,
        Err(e) => return LmiResult::invalid(NAME, e),
    };
    let mut p = LmiProblem::new();
    let pv = p.sym_pd("P", 2 * n);
    let sv = p.sym_pd("S", n);
    let rv = p.sym_pd("R", n);
    let e1 = sel(n, 3, 0);
    let e2 = sel(n, 3, 1);
    let e3 = sel(n, 3, 2);
    let a0 = a * &e1 + ad * &e2;
    // G₁' = [e1; e3], G₀' = [A₀; (e1 − e2)/h]: the averaged-state form of the module doc.
    let mut g1 = DMatrix::zeros(2 * n, 3 * n);
    g1.view_mut((0, 0), (n, 3 * n)).copy_from(&e1);
    g1.view_mut((n, 0), (n, 3 * n)).copy_from(&e3);
    let mut g0 = DMatrix::zeros(2 * n, 3 * n);
    g0.view_mut((0, 0), (n, 3 * n)).copy_from(&a0);
    g0.view_mut((n, 0), (n, 3 * n)).copy_from(&((&e1 - &e2) / h));
    let w1 = &e1 - &e2;
    let w2 = &e1 + &e2 - &e3 * 2.0;
    let mut l = BlockLmi::new("Φ(h) Wirtinger", vec![3 * n]);
    l.add(
        0,
        0,
        Affine::lxr(&g1.transpose(), pv, &g0).he()
            + Affine::lxr(&e1.transpose(), sv, &e1)
            + Affine::lxr(&e2.transpose(), sv, &e2).scale(-1.0)
            + Affine::lxr(&a0.transpose(), rv, &a0).scale(h * h)
            + Affine::lxr(&w1.transpose(), rv, &w1).scale(-1.0)
            + Affine::lxr(&w2.transpose(), rv, &w2).scale(-3.0),
    );
    p.add_lmi(l);
    finish(
        solve_and_certify(NAME, &p, settings),
        h,
        0.0,
        "Wirtinger-based LK (Seuret & Gouaisbaut 2013): certifies the constant delay h",
    )
}

/// Delay-dependent criterion for a given delay bound h: τD = 0 means a constant delay
/// ([`jensen_constant`], certifies every constant delay in [0, h]); τD ∈ (0, 1) a
/// time-varying delay 0 ≤ d(t) ≤ h, d' ≤ τD ([`jensen_rcc`]).
pub fn delay_dependent(a: &DMatrix<f64>, ad: &DMatrix<f64>, h: f64, tau_d: f64, settings: &LmiSettings) -> LmiResult {
    if tau_d == 0.0 { jensen_constant(a, ad, h, settings) } else { jensen_rcc(a, ad, h, tau_d, settings) }
}

/// The largest-delay search of a criterion: [`super::intervals::certified_intervals`] on
/// (0, d_cap] (a grid scan in parallel, both ends of every certified interval refined), read
/// back as a [`DelayBoundResult`]. `h_max` means every delay in [0, h_max] (0 when small
/// delays are not certified, as on a plant unstable at h = 0); every interval found is in
/// `certified_intervals`, so a criterion that certifies a window away from 0 is never read
/// as [0, h].
pub(crate) fn bisect(
    criterion: &str,
    claim: Claim,
    rate: DelayRate,
    tol_secs: f64,
    d_cap: f64,
    f: impl Fn(f64) -> LmiResult + Sync,
) -> DelayBoundResult {
    bisect_pruned(criterion, claim, rate, tol_secs, d_cap, f, &|_| false)
}

/// [`bisect`] without solving the delays `known_uncertifiable` rules out
/// ([`certified_intervals_pruned`]).
pub(crate) fn bisect_pruned(
    criterion: &str,
    claim: Claim,
    rate: DelayRate,
    tol_secs: f64,
    d_cap: f64,
    f: impl Fn(f64) -> LmiResult + Sync,
    known_uncertifiable: &(dyn Fn(f64) -> bool + Sync),
) -> DelayBoundResult {
    let tau_d = rate.tau_d().unwrap_or(f64::NAN);
    let rate_unknown = rate == DelayRate::Unknown;
    let invalid = |e: String| DelayBoundResult {
        criterion: criterion.to_string(),
        h_max: 0.0,
        certified: false,
        hit_cap: false,
        first_uncertified: None,
        certified_intervals: Vec::new(),
        tol_secs,
        d_cap,
        tau_d,
        rate_unknown,
        solves: 0,
        undecided_solves: 0,
        result: LmiResult::invalid(criterion, e.clone()),
        notes: vec![e],
    };
    if let Some(e) = bisection_range_error(tol_secs, d_cap) {
        return invalid(e);
    }
    let c = certified_intervals_pruned(criterion, claim, d_cap, tol_secs, DEFAULT_GRID, &f, known_uncertifiable);
    DelayBoundResult::from_search(c, rate)
}

/// Why a largest-delay search on (0, d_cap] to `tol_secs` is refused ([`bisect_pruned`]), or
/// `None` when it runs.
pub fn bisection_range_error(tol_secs: f64, d_cap: f64) -> Option<String> {
    if !(tol_secs.is_finite() && tol_secs > 0.0) {
        return Some(format!("tol_secs must be finite and > 0, got {tol_secs}"));
    }
    if !(d_cap.is_finite() && d_cap > 0.0) {
        return Some(format!("d_cap must be finite and > 0, got {d_cap}"));
    }
    if !(tol_secs < d_cap) {
        return Some(format!("tol_secs must be below d_cap = {d_cap}, got {tol_secs}"));
    }
    if d_cap / tol_secs > 1e9 {
        return Some(format!("d_cap / tol_secs = {:.1e} is too fine a search (max 1e9)", d_cap / tol_secs));
    }
    None
}

impl DelayBoundResult {
    /// The bound read from a criterion's interval search `c` at delay rate `rate`
    /// ([`certified_intervals_pruned`]: `h_max` means every delay in [0, h_max]).
    pub fn from_search(c: super::CertifiedIntervals, rate: DelayRate) -> Self {
        DelayBoundResult {
            criterion: c.criterion,
            h_max: c.h_max,
            certified: c.h_max > 0.0,
            hit_cap: c.hit_cap,
            first_uncertified: c.first_uncertified,
            certified_intervals: c.intervals,
            tol_secs: c.tol_secs,
            d_cap: c.d_cap,
            tau_d: rate.tau_d().unwrap_or(f64::NAN),
            rate_unknown: rate == DelayRate::Unknown,
            solves: c.solves,
            undecided_solves: c.undecided_solves,
            result: c.result,
            notes: c.notes,
        }
    }
}

/// The name of [`delay_dependent`]'s criterion at τD: `jensen_constant_delay` (τD = 0) or
/// `jensen_rcc_time_varying_delay`.
pub fn jensen_criterion(tau_d: f64) -> &'static str {
    if tau_d == 0.0 { "jensen_constant_delay" } else { "jensen_rcc_time_varying_delay" }
}

/// Largest delay certified by the Jensen criterion of [`delay_dependent`] (constant delay
/// for τD = 0, time-varying with d' ≤ τD otherwise), by bisection to `tol_secs` on
/// (0, d_cap].
pub fn max_delay_jensen(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    tau_d: f64,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
) -> DelayBoundResult {
    max_delay_jensen_pruned(a, ad, tau_d, settings, tol_secs, d_cap, &|_| false)
}

/// [`max_delay_jensen`] without solving the delays `known_uncertifiable` rules out (counted
/// as not certified; the result is the same whenever the criterion is sound, see
/// [`certified_intervals_pruned`]) — the design passes the exact map's unstable delays.
pub fn max_delay_jensen_pruned(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    tau_d: f64,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
    known_uncertifiable: &(dyn Fn(f64) -> bool + Sync),
) -> DelayBoundResult {
    let name = jensen_criterion(tau_d);
    if let Err(e) = check_pair(a, ad).and_then(|_| Ok(tau(tau_d)?)) {
        return bisect(name, Claim::UpTo, DelayRate::Bounded(tau_d), tol_secs, d_cap, |_| {
            LmiResult::invalid(name, e.clone())
        });
    }
    bisect_pruned(
        name,
        Claim::UpTo,
        DelayRate::Bounded(tau_d),
        tol_secs,
        d_cap,
        |h| delay_dependent(a, ad, h, tau_d, settings),
        known_uncertifiable,
    )
}

/// Largest constant delay certified by the Wirtinger criterion ([`wirtinger_constant`]), by
/// bisection to `tol_secs` on (0, d_cap].
pub fn max_delay_wirtinger(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
) -> DelayBoundResult {
    bisect("wirtinger_constant_delay", Claim::Exactly, DelayRate::Bounded(0.0), tol_secs, d_cap, |h| {
        wirtinger_constant(a, ad, h, settings)
    })
}

/// Largest delay bound h certified by [`jensen_rcc_time_varying_delay`] for the given rate
/// (every d(t) ∈ [0, h] with that rate), by bisection to `tol_secs` on (0, d_cap].
pub fn max_delay_jensen_rcc(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    rate: DelayRate,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
) -> DelayBoundResult {
    bisect("jensen_rcc_time_varying_delay", Claim::UpTo, rate, tol_secs, d_cap, |h| {
        jensen_rcc_time_varying_delay(a, ad, h, rate, settings)
    })
}

/// Largest delay bound h certified by [`wirtinger_rcc_time_varying_delay`] for the given rate,
/// by bisection to `tol_secs` on (0, d_cap] (assuming, as the literature's tables do, that the
/// certified set is an interval; see the module doc).
pub fn max_delay_wirtinger_rcc(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    rate: DelayRate,
    settings: &LmiSettings,
    tol_secs: f64,
    d_cap: f64,
) -> DelayBoundResult {
    bisect("wirtinger_rcc_time_varying_delay", Claim::UpTo, rate, tol_secs, d_cap, |h| {
        wirtinger_rcc_time_varying_delay(a, ad, h, rate, settings)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;
    use std::f64::consts::{FRAC_PI_2, SQRT_2};

    fn bench() -> (DMatrix<f64>, DMatrix<f64>) {
        (dmatrix![-2.0, 0.0; 0.0, -0.9], dmatrix![-1.0, 0.0; -1.0, -1.0])
    }

    /// Exact delay margin of the benchmark: (π − arccos 0.9)/√0.19.
    fn bench_exact() -> f64 {
        (std::f64::consts::PI - 0.9f64.acos()) / 0.19f64.sqrt()
    }

    #[test]
    fn jensen_on_the_benchmark() {
        let (a, ad) = bench();
        let r = max_delay_jensen(&a, &ad, 0.0, &LmiSettings::default(), 1e-3, 10.0);
        eprintln!("jensen benchmark: h* = {} ({} solves)", r.h_max, r.solves);
        assert!(r.certified && !r.hit_cap);
        // Published boundary of this criterion: 4.472 (rounded to 3 decimals, so the true
        // boundary is below 4.4725): never certified above it, and within 1.6 % below.
        assert!(r.h_max <= 4.4725 && r.h_max >= 4.40, "h* = {}", r.h_max);
        assert!(r.h_max < bench_exact());
        assert!(r.result.is_feasible());
        assert!((r.result.params["h"] - r.h_max).abs() < 1e-12);
        assert_eq!(r.undecided_solves, 0);
    }

    #[test]
    fn wirtinger_on_the_benchmark() {
        let (a, ad) = bench();
        let r = max_delay_wirtinger(&a, &ad, &LmiSettings::default(), 1e-3, 10.0);
        eprintln!("wirtinger benchmark: h* = {} ({} solves)", r.h_max, r.solves);
        assert!(r.certified && !r.hit_cap);
        // Published: 6.059 (Seuret & Gouaisbaut 2013): never above 6.0595, within 1 % below.
        assert!(r.h_max <= 6.0595 && r.h_max >= 6.0, "h* = {}", r.h_max);
        assert!(r.h_max < bench_exact());
    }

    #[test]
    fn rcc_on_the_benchmark_is_below_the_constant_delay_limit() {
        let (a, ad) = bench();
        for tau_d in [0.1, 0.5] {
            let r = max_delay_jensen(&a, &ad, tau_d, &LmiSettings::default(), 1e-3, 10.0);
            eprintln!("rcc benchmark τD = {tau_d}: h* = {} ({} solves)", r.h_max, r.solves);
            assert!(r.certified, "{r:?}");
            assert!(r.h_max < bench_exact());
        }
    }

    /// x' = −x(t − h): stable iff h < π/2. The Jensen criterion reduces (scalars) to
    /// (R − S)(S + R − h²R) > (R − P)², S < R, best at P = R: feasible iff h < √2.
    #[test]
    fn scalar_pure_delay() {
        let a = dmatrix![0.0];
        let ad = dmatrix![-1.0];
        let s = LmiSettings::default();
        let j = max_delay_jensen(&a, &ad, 0.0, &s, 1e-4, 4.0);
        eprintln!("jensen x' = -x(t-h): h* = {}", j.h_max);
        assert!((j.h_max - SQRT_2).abs() < 2e-3, "h* = {}", j.h_max);
        let w = max_delay_wirtinger(&a, &ad, &s, 1e-4, 4.0);
        eprintln!("wirtinger x' = -x(t-h): h* = {}", w.h_max);
        assert!(w.certified && w.h_max < FRAC_PI_2 && w.h_max >= j.h_max - 1e-3, "{}", w.h_max);
        let rc = max_delay_jensen(&a, &ad, 0.3, &s, 1e-4, 4.0);
        eprintln!("rcc τD = 0.3 x' = -x(t-h): h* = {}", rc.h_max);
        assert!(rc.h_max < FRAC_PI_2);
        // Never certified above the exact limit.
        for h in [1.6, 2.0, 3.0] {
            assert!(jensen_constant(&a, &ad, h, &s).is_infeasible());
            assert!(wirtinger_constant(&a, &ad, h, &s).is_infeasible());
            assert!(jensen_rcc(&a, &ad, h, 0.0, &s).is_infeasible());
        }
    }

    #[test]
    fn hit_cap_and_invalid_input() {
        let s = LmiSettings::default();
        // Delay-independently stable: certified at the cap.
        let r = max_delay_jensen(&dmatrix![-2.0], &dmatrix![0.5], 0.0, &s, 1e-2, 5.0);
        assert!(r.hit_cap && r.h_max == 5.0 && r.solves == 1);
        // Unstable at zero delay: nothing certified.
        let r = max_delay_jensen(&dmatrix![1.0], &dmatrix![0.5], 0.0, &s, 1e-2, 5.0);
        assert!(!r.certified && r.h_max == 0.0);
        let r = max_delay_jensen(&dmatrix![f64::NAN], &dmatrix![0.5], 0.0, &s, 1e-2, 5.0);
        assert!(!r.certified);
        assert_eq!(r.result.status, crate::lmi::LmiStatus::InvalidInput);
        let r = max_delay_wirtinger(&dmatrix![-1.0], &dmatrix![0.5], &s, 0.0, 5.0);
        assert!(!r.certified && r.notes.iter().any(|n| n.contains("tol_secs")), "{:?}", r.notes);
        let inf = delay_dependent(&dmatrix![-1.0], &dmatrix![0.5], f64::INFINITY, 0.0, &s);
        assert_eq!((inf.status, inf.feasible), (crate::lmi::LmiStatus::InvalidInput, None), "{inf:?}");
    }

    /// Largest certified h (tol 1e-4, cap 10) of the two time-varying criteria.
    fn tv(a: &DMatrix<f64>, ad: &DMatrix<f64>, rate: DelayRate, wirtinger: bool) -> DelayBoundResult {
        let s = LmiSettings::default();
        let r = if wirtinger {
            max_delay_wirtinger_rcc(a, ad, rate, &s, 1e-4, 10.0)
        } else {
            max_delay_jensen_rcc(a, ad, rate, &s, 1e-4, 10.0)
        };
        eprintln!(
            "{} {rate:?}: h* = {:.5} (not certified at {:?}; {} solves, {} undecided)",
            r.criterion, r.h_max, r.first_uncertified, r.solves, r.undecided_solves
        );
        assert!(r.certified && !r.hit_cap, "{r:?}");
        assert!(r.result.is_feasible());
        r
    }

    const RATES: [DelayRate; 4] =
        [DelayRate::Bounded(0.0), DelayRate::Bounded(0.1), DelayRate::Bounded(0.5), DelayRate::Bounded(0.9)];

    /// Item 1: the unknown-rate variant never certifies more than any finite τD; h*(τD) is
    /// nonincreasing; at τD = 0 it is at most the constant-delay Jensen h* (module doc), whose
    /// published value is 4.472 (Seuret & Gouaisbaut 2013, Table 1): at or below it (4.472 is
    /// consistent with truncation and with rounding of the studio's tight-tolerance 4.47200),
    /// and within 0.1 % of it.
    #[test]
    fn jensen_rcc_unknown_rate_never_certifies_more_than_a_bounded_one() {
        let (a, ad) = bench();
        let unknown = tv(&a, &ad, DelayRate::Unknown, false);
        assert_eq!(unknown.criterion, "jensen_rcc_time_varying_delay");
        assert!(unknown.rate_unknown && unknown.tau_d.is_nan());
        assert!(!unknown.result.variables.contains_key("Q1") && unknown.result.variables.contains_key("Q2"));
        assert_eq!(unknown.result.params.get("rate_unknown"), Some(&1.0));
        let mut prev = f64::INFINITY;
        for rate in RATES {
            let r = tv(&a, &ad, rate, false);
            assert!(unknown.h_max <= r.h_max, "unknown {} > {rate:?} {}", unknown.h_max, r.h_max);
            assert!(r.h_max <= prev, "h* grew with τD: {rate:?} {} > {prev}", r.h_max);
            assert!(r.h_max < bench_exact());
            assert!(r.result.variables.contains_key("Q1") && !r.rate_unknown);
            prev = r.h_max;
        }
        let zero = tv(&a, &ad, DelayRate::Bounded(0.0), false);
        let constant = max_delay_jensen(&a, &ad, 0.0, &LmiSettings::default(), 1e-4, 10.0);
        // Up to the bisections' 1e-4 and the margin threshold: near h* the margins fall by
        // ≈ 2·10⁻⁵ per unit of h (4.4700 → 4.4708: 2.70e-8 → 1.02e-8), so the solvers' 10⁻⁹
        // accuracy of t* moves where each criterion crosses margin_tol by ≈ 5·10⁻⁵.
        assert!(zero.h_max <= constant.h_max + 2e-4, "{} vs {}", zero.h_max, constant.h_max);
        assert!(zero.h_max <= 4.472 + 5e-4 && zero.h_max >= 4.472 * (1.0 - 1e-3), "{}", zero.h_max);
        // The old entry point is the bounded-rate form.
        let old = jensen_rcc(&a, &ad, 2.0, 0.5, &LmiSettings::default());
        let new = jensen_rcc_time_varying_delay(&a, &ad, 2.0, DelayRate::Bounded(0.5), &LmiSettings::default());
        assert_eq!((old.feasible, old.margin, &old.criterion), (new.feasible, new.margin, &new.criterion));
    }

    /// Item 1, published rows. Park, Ko & Jeong 2011's own table could not be retrieved (the
    /// search corpus holds no copy of it or of a later paper's table). The rows used here are
    /// the ones later comparison tables cite for the Park et al. 2011 criterion on this plant
    /// (μ = 0.5: 2.337, μ = 0.8: 1.934; recalled, not retrieved — see the report), printed to
    /// three decimals and consistent with truncation of the studio's tight-tolerance values
    /// (2.33718, 1.93442 with margin_tol = solver_tol = 1e-10): at or below published + 0.001,
    /// within 0.1 % below.
    #[test]
    fn jensen_rcc_on_the_cited_rows() {
        let (a, ad) = bench();
        for (tau_d, published) in [(0.5, 2.337), (0.8, 1.934)] {
            let r = tv(&a, &ad, DelayRate::Bounded(tau_d), false);
            assert!(r.h_max < published + 1e-3, "τD = {tau_d}: {} above {published}", r.h_max);
            assert!(r.h_max >= published * (1.0 - 1e-3), "τD = {tau_d}: {} more than 0.1 % below {published}", r.h_max);
        }
    }

    /// Item 2, published rows: Seuret & Gouaisbaut 2013, time-varying delay, this plant,
    /// μ = 0.1, 0.2, 0.5, 0.8 → 4.703, 3.834, 2.420, 2.137 (recalled, not retrieved; the
    /// studio's tight-tolerance values 4.70377, 3.83454, 2.42087, 2.13775 truncate to exactly
    /// these four, rounding would have printed 4.704, 3.835, 2.421, 2.138). At or below
    /// published + 0.001 (truncation), within 0.1 % below.
    #[test]
    fn wirtinger_rcc_on_the_published_rows() {
        let (a, ad) = bench();
        for (tau_d, published) in [(0.1, 4.703), (0.2, 3.834), (0.5, 2.420), (0.8, 2.137)] {
            let r = tv(&a, &ad, DelayRate::Bounded(tau_d), true);
            assert_eq!(r.criterion, "wirtinger_rcc_time_varying_delay");
            assert!(r.h_max < published + 1e-3, "τD = {tau_d}: {} above {published}", r.h_max);
            assert!(r.h_max >= published * (1.0 - 1e-3), "τD = {tau_d}: {} more than 0.1 % below {published}", r.h_max);
        }
    }

    /// Item 2, orderings (module doc): Jensen + RCC ≤ Wirtinger + RCC at every rate; unknown ≤
    /// bounded; nonincreasing in τD; at τD = 0 no more than the constant-delay Wirtinger h*
    /// (published 6.059), and never beyond the exact constant-delay limit 6.1726 — the LMI is
    /// decided infeasible there.
    #[test]
    fn wirtinger_rcc_orderings_and_the_exact_limit() {
        let (a, ad) = bench();
        let s = LmiSettings::default();
        let wu = tv(&a, &ad, DelayRate::Unknown, true);
        let ju = tv(&a, &ad, DelayRate::Unknown, false);
        assert!(ju.h_max <= wu.h_max + 1e-4, "jensen {} > wirtinger {}", ju.h_max, wu.h_max);
        assert!(!wu.result.variables.contains_key("Q"));
        let mut prev = f64::INFINITY;
        for rate in RATES {
            let w = tv(&a, &ad, rate, true);
            let j = tv(&a, &ad, rate, false);
            assert!(j.h_max <= w.h_max + 1e-4, "{rate:?}: jensen {} > wirtinger {}", j.h_max, w.h_max);
            assert!(wu.h_max <= w.h_max, "{rate:?}: unknown {} > bounded {}", wu.h_max, w.h_max);
            assert!(w.h_max <= prev, "{rate:?}: {} > {prev}", w.h_max);
            assert!(w.h_max < bench_exact());
            prev = w.h_max;
        }
        let zero = tv(&a, &ad, DelayRate::Bounded(0.0), true);
        let constant = max_delay_wirtinger(&a, &ad, &s, 1e-4, 10.0);
        // Up to the bisections' 1e-4 and the margin threshold: near h* the margins fall by
        // ≈ 2·10⁻⁵ per unit of h (4.4700 → 4.4708: 2.70e-8 → 1.02e-8), so the solvers' 10⁻⁹
        // accuracy of t* moves where each criterion crosses margin_tol by ≈ 5·10⁻⁵.
        assert!(zero.h_max <= constant.h_max + 2e-4, "{} vs {}", zero.h_max, constant.h_max);
        assert!(zero.h_max < 6.059 + 1e-3 && zero.h_max >= 6.059 * (1.0 - 1e-3), "{}", zero.h_max);
        for h in [6.18, 6.5, 8.0] {
            for rate in [DelayRate::Bounded(0.0), DelayRate::Unknown] {
                let r = wirtinger_rcc_time_varying_delay(&a, &ad, h, rate, &s);
                assert!(r.is_infeasible(), "h = {h}, {rate:?}: {r:?}");
                assert!(jensen_rcc_time_varying_delay(&a, &ad, h, rate, &s).is_infeasible());
            }
        }
    }

    /// x' = −x(t − d(t)): stable for every constant delay below π/2, and for *every* delay
    /// function with 0 ≤ d(t) ≤ h < 3/2 — the 3/2 of Myshkis and Yorke is sharp for arbitrary
    /// time-varying delays, so no unknown-rate criterion may exceed it. With τD = 0 Jensen +
    /// RCC is the constant-delay Jensen criterion, whose boundary here is √2 (see
    /// `scalar_pure_delay`).
    #[test]
    fn time_varying_criteria_on_the_scalar_pure_delay() {
        let (a, ad) = (dmatrix![0.0], dmatrix![-1.0]);
        let s = LmiSettings::default();
        let j0 = max_delay_jensen_rcc(&a, &ad, DelayRate::Bounded(0.0), &s, 1e-4, 4.0);
        assert!((j0.h_max - SQRT_2).abs() < 2e-3, "{}", j0.h_max);
        for wirtinger in [false, true] {
            let f = |rate| {
                if wirtinger {
                    max_delay_wirtinger_rcc(&a, &ad, rate, &s, 1e-4, 4.0)
                } else {
                    max_delay_jensen_rcc(&a, &ad, rate, &s, 1e-4, 4.0)
                }
            };
            let u = f(DelayRate::Unknown);
            eprintln!("{} unknown rate x' = -x(t-d(t)): h* = {}", u.criterion, u.h_max);
            assert!(u.certified && u.h_max < 1.5, "{}", u.h_max);
            for t in [0.0, 0.3, 0.9] {
                let b = f(DelayRate::Bounded(t));
                assert!(b.certified && b.h_max < FRAC_PI_2 && b.h_max >= u.h_max, "τD = {t}: {}", b.h_max);
            }
        }
    }

    #[test]
    fn time_varying_criteria_reject_bad_input() {
        let s = LmiSettings::default();
        let (a, ad) = bench();
        for rate in [DelayRate::Bounded(1.0), DelayRate::Bounded(-0.1), DelayRate::Bounded(f64::NAN)] {
            let j = jensen_rcc_time_varying_delay(&a, &ad, 1.0, rate, &s);
            let w = wirtinger_rcc_time_varying_delay(&a, &ad, 1.0, rate, &s);
            for r in [&j, &w] {
                assert_eq!((r.status, r.feasible), (crate::lmi::LmiStatus::InvalidInput, None), "{r:?}");
                assert!(r.notes[0].contains("tau_d"), "{:?}", r.notes);
            }
        }
        let w = wirtinger_rcc_time_varying_delay(&a, &ad, 0.0, DelayRate::Unknown, &s);
        assert_eq!(w.status, crate::lmi::LmiStatus::InvalidInput);
        let w = wirtinger_rcc_time_varying_delay(&a, &dmatrix![1.0], 1.0, DelayRate::Unknown, &s);
        assert_eq!(w.status, crate::lmi::LmiStatus::InvalidInput);
        let r = max_delay_wirtinger_rcc(&a, &ad, DelayRate::Bounded(2.0), &s, 1e-3, 5.0);
        assert!(!r.certified && r.result.status == crate::lmi::LmiStatus::InvalidInput);
        // The unknown rate serialises as "unknown" and tau_d as null, and reads back.
        let u = max_delay_jensen_rcc(&dmatrix![-2.0], &dmatrix![0.5], DelayRate::Unknown, &s, 1e-2, 1.0);
        let json = serde_json::to_value(&u).unwrap_or_default();
        assert_eq!((json["tau_d"].is_null(), json["rate_unknown"].as_bool()), (true, Some(true)), "{json}");
        let back: DelayBoundResult = serde_json::from_value(json).expect("round trip");
        assert!(back.rate_unknown && back.tau_d.is_nan() && back.h_max == u.h_max);
        assert_eq!(serde_json::to_value(DelayRate::Unknown).unwrap_or_default(), serde_json::json!("unknown"));
        assert_eq!(
            serde_json::to_value(DelayRate::Bounded(0.5)).unwrap_or_default(),
            serde_json::json!({"bounded": 0.5})
        );
    }
}
