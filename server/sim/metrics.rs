//! Per-run metrics (SPEC §8), accumulated at the step points of a run (the batch summary over
//! them is in `summary.rs`).
//!
//! Observed at every step point t_k = k·h (the RK4 grid), so every time below is resolved to h:
//!
//! | metric | definition | compared with |
//! |---|---|---|
//! | `reaching_time` | first t after which ‖σ‖ ≤ band at every remaining step point (`null` if outside at the end) | `reaching_time_bound` = ‖σ(0)‖/α (Theorems 1/2) |
//! | `reached_within_bound` | reaching_time ≤ ‖σ(0)‖/α + `reaching_allowance`, allowance = 2·max(h, Ts) | — |
//! | `band` | the user's, or 4·max(h, Ts)·K0 (≥ 2δ), K0 = k2(‖ẑ(0)‖ + η̄) + k3 + k4‖σ_d(0)‖ the switching gain at t = 0, η̄ = max(η(0), η's equilibrium −c0/λ): the chattering amplitude of a discontinuous control under a fixed step is about h·K | — |
//! | `max_e_over_eta` | max ‖e(t)‖/η(t), e = ẑ − W^g x | ≤ 1 if Lemma 4/5 holds |
//! | `e0_norm` | ‖e(0)‖ | constants.e0 |
//! | `razumikhin.max_ed_over_e` | max ‖e(t − d)‖/‖e(t)‖ over points with ‖e(t)‖ > 1e-9·max_s ‖e(s)‖ | β |
//! | `razumikhin.max_zd_over_z` | max ‖z(t − d)‖/‖z(t)‖, z = W^g x, same threshold | ε |
//! | `max_z_norm` | max ‖z(t)‖ | γ |
//! | `final_x_norm` | ‖x(T)‖ (at the stop time if diverged) | — |
//! | `peak_ratio` | max ‖x(t)‖ / ‖x(0)‖ (`null` when x(0) = 0) | 1 for a monotone transient |
//! | `settling_time` | first t after which ‖x‖ ≤ 2 % of ‖x(0)‖ at every remaining step point (`null` if not settled at the end, or x(0) = 0) | — |
//! | `peak_u` | max ‖u(t)‖ over the step points | actuator limits |
//! | `control_energy` | ∫₀ᵀ ‖u‖² dt, RK4 stage quadrature | — |
//! | `chattering_index` | Σ_k ‖u(t_{k+1}) − u(t_k)‖ / T: total variation of u per second | — |
//! | `max_uncertainty_norm` | max ‖Σ(t)‖ over every RK4 stage | ≤ 1 (Assumption 3) |
//! | `max_delayed_uncertainty_norm` | max ‖Σd(t)‖ over every stage | ≤ 1 |
//! | `max_disturbance_ratio` | max ‖ζ‖/(kξ + km(‖x‖ + ‖x_d‖)) over every stage | ≤ 1 (Assumption 4) |
//! | `delay_rate_bound` | sup \|d'(t)\| of the profile | τD |
//! | `extrapolated_delay_lookups` | delayed values taken beyond the last complete step (d < h) | 0 normally |
//!
//! ## The proofs' assumptions, checked per run
//!
//! Lemmas 4/5 and Theorems 1/2 assume, along the whole trajectory (SPEC §4, §5):
//!
//! | assumption | where the proof uses it | checked when |
//! |---|---|---|
//! | `e0`: ‖e(0)‖ ≤ e0 | η(0) = k·e0 bounds the initial observer error (18)/(27) | the loop has η |
//! | `beta`: ‖e(t − d)‖ ≤ β‖e(t)‖ | the observer rate λ = λmax + kβ‖Jd‖ (Lemmas 4/5) | the loop has η |
//! | `epsilon`: ‖z(t − d)‖ ≤ ε‖z(t)‖ | k2 of (23)/(33) (ε1, ε2) | the controller is on |
//! | `gamma`: ‖z(t)‖ ≤ γ | η2's forcing kγ(…) of (27) | Case 2 with η |
//!
//! A run breaking one of them gets an [`AssumptionViolation`] (assumed value, observed value —
//! the maximum of the ratio as defined in the table above — and the first step point at which
//! the assumed value was exceeded) and is marked `outside_theory`: the bound ‖e‖ ≤ η may still
//! hold (`max_e_over_eta` says whether it did), but the proof no longer covers the run.

use serde::{Deserialize, Deserializer, Serialize};

use super::model::Model;
use super::request::SimulationSpec;
use crate::gains::Case;

/// One of the proofs' assumptions on a trajectory (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Assumption {
    /// ‖e_d‖ ≤ β‖e‖.
    Beta,
    /// ‖z_d‖ ≤ ε‖z‖.
    Epsilon,
    /// ‖z‖ ≤ γ.
    Gamma,
    /// ‖e(0)‖ ≤ e0.
    E0,
}

impl Assumption {
    /// The inequality, as the page and the notes print it.
    pub fn inequality(self) -> &'static str {
        match self {
            Assumption::Beta => "‖e(t − d)‖ ≤ β‖e(t)‖",
            Assumption::Epsilon => "‖z(t − d)‖ ≤ ε‖z(t)‖",
            Assumption::Gamma => "‖z(t)‖ ≤ γ",
            Assumption::E0 => "‖e(0)‖ ≤ e0",
        }
    }

    /// The constant's field in the request.
    pub fn constant(self) -> &'static str {
        match self {
            Assumption::Beta => "constants.beta",
            Assumption::Epsilon => "constants.epsilon",
            Assumption::Gamma => "constants.gamma",
            Assumption::E0 => "constants.e0",
        }
    }

    /// The constant's symbol.
    pub fn symbol(self) -> &'static str {
        match self {
            Assumption::Beta => "β",
            Assumption::Epsilon => "ε",
            Assumption::Gamma => "γ",
            Assumption::E0 => "e0",
        }
    }

    /// What raising the constant costs, or what else helps.
    pub fn remedy(self) -> &'static str {
        match self {
            Assumption::Beta => "the observer rate λ = λmax + kβ‖Jd‖ must stay < 0",
            Assumption::Epsilon => "k2 grows with ε",
            Assumption::Gamma => "η2's forcing grows with γ; or start closer to the origin",
            Assumption::E0 => "or give simulation.observer_guess closer to the initial state",
        }
    }
}

/// A run that breaks one of the proofs' assumptions (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AssumptionViolation {
    /// Which.
    pub assumption: Assumption,
    /// The constant the design assumed (β, ε, γ or e0).
    #[serde(deserialize_with = "nan_if_null")]
    pub assumed: f64,
    /// The largest value observed in the run (max ratio, max ‖z‖, or ‖e(0)‖).
    #[serde(deserialize_with = "nan_if_null")]
    pub observed: f64,
    /// The first step point at which `observed` went past `assumed` (s).
    #[serde(deserialize_with = "nan_if_null")]
    pub first_t: f64,
}

impl AssumptionViolation {
    /// The sentence for `outside_theory_reasons`.
    pub fn reason(&self) -> String {
        let what = match self.assumption {
            Assumption::Beta => "max ‖e(t − d)‖/‖e(t)‖",
            Assumption::Epsilon => "max ‖z(t − d)‖/‖z(t)‖",
            Assumption::Gamma => "max ‖z(t)‖",
            Assumption::E0 => "‖e(0)‖",
        };
        format!(
            "{what} = {:.4} exceeds {} = {} (first at t = {} s): the proof assumes {}",
            self.observed,
            self.assumption.constant(),
            self.assumed,
            self.first_t,
            self.assumption.inequality()
        )
    }
}

/// A non-optional number read back from a result's JSON: `null` (how serde_json writes NaN
/// and ±∞) becomes NaN.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Relative slack before a value counts as past its assumed bound (rounding, not physics).
const VIOLATION_SLACK: f64 = 1e-12;

/// Razumikhin-type ratios observed along the run (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Razumikhin {
    /// max ‖e_d‖/‖e‖.
    pub max_ed_over_e: Option<f64>,
    /// β assumed by the design.
    #[serde(deserialize_with = "nan_if_null")]
    pub beta: f64,
    /// max ‖z_d‖/‖z‖.
    pub max_zd_over_z: Option<f64>,
    /// ε assumed by the design.
    #[serde(deserialize_with = "nan_if_null")]
    pub epsilon: f64,
}

/// The metrics of one run (definitions in the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// ‖σ(0)‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub sigma0_norm: f64,
    /// The reaching band on ‖σ‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub band: f64,
    /// First entry into (and stay in) the band.
    pub reaching_time: Option<f64>,
    /// ‖σ(0)‖/α.
    pub reaching_time_bound: Option<f64>,
    /// 2·max(h, Ts).
    #[serde(deserialize_with = "nan_if_null")]
    pub reaching_allowance: f64,
    /// reaching_time ≤ bound + allowance.
    pub reached_within_bound: Option<bool>,
    /// max ‖e‖/η.
    pub max_e_over_eta: Option<f64>,
    /// ‖e(0)‖.
    pub e0_norm: Option<f64>,
    /// Observed Razumikhin ratios vs β, ε.
    pub razumikhin: Razumikhin,
    /// max ‖z‖.
    pub max_z_norm: Option<f64>,
    /// γ assumed by the design.
    #[serde(deserialize_with = "nan_if_null")]
    pub gamma: f64,
    /// ‖x(T)‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub final_x_norm: f64,
    /// max ‖x‖ / ‖x(0)‖.
    pub peak_ratio: Option<f64>,
    /// 2 % settling time of ‖x‖ (relative to ‖x(0)‖).
    pub settling_time: Option<f64>,
    /// max ‖u‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub peak_u: f64,
    /// ∫‖u‖² dt.
    #[serde(deserialize_with = "nan_if_null")]
    pub control_energy: f64,
    /// Total variation of u per second.
    #[serde(deserialize_with = "nan_if_null")]
    pub chattering_index: f64,
    /// max ‖Σ‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub max_uncertainty_norm: f64,
    /// max ‖Σd‖.
    #[serde(deserialize_with = "nan_if_null")]
    pub max_delayed_uncertainty_norm: f64,
    /// max ‖ζ‖/bound.
    #[serde(deserialize_with = "nan_if_null")]
    pub max_disturbance_ratio: f64,
    /// sup |d'|.
    #[serde(deserialize_with = "nan_if_null")]
    pub delay_rate_bound: f64,
    /// Delayed values extrapolated (d < h).
    pub extrapolated_delay_lookups: u64,
}

/// Whether the ratio a/b may exceed `max` (or is NaN): false only when a ≤ max·b·(1 − 1e-15),
/// i.e. when the division cannot raise the maximum despite rounding. The stepping loop divides
/// only when this is true, so the maxima are the same bits as dividing every time.
#[inline(always)]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN must count as "may raise"
pub fn may_raise(a: f64, b: f64, max: f64) -> bool {
    !(a <= max * b * (1.0 - 1e-15))
}

/// Running accumulator of the metrics (no allocation per step).
#[derive(Debug, Clone)]
pub struct MetricsAcc {
    has_design: bool,
    active: bool,
    alpha: Option<f64>,
    beta: f64,
    epsilon: f64,
    gamma: f64,
    h_eff: f64,
    user_band: Option<f64>,
    delta: f64,
    k2: f64,
    eta_inf: f64,
    eta_on: bool,
    delay_rate: f64,
    band: f64,
    sigma0: f64,
    e0: f64,
    inside_since: Option<f64>,
    max_e_over_eta: f64,
    max_ed_over_e: f64,
    max_zd_over_z: f64,
    max_e: f64,
    max_z: f64,
    /// Which assumptions the run is checked against (module doc).
    check_eta: bool,
    check_epsilon: bool,
    check_gamma: bool,
    /// First step points past β², ε², γ² (squared like the maxima).
    beta_first_t: Option<f64>,
    epsilon_first_t: Option<f64>,
    gamma_first_t: Option<f64>,
    prev_u: Vec<f64>,
    tv_u: f64,
    have_prev: bool,
    x0_2: f64,
    max_x2: f64,
    settled_since: Option<f64>,
    max_u2: f64,
}

impl MetricsAcc {
    /// A fresh accumulator for a run of `model` under `spec`.
    pub fn new(m: usize, model: &Model, spec: &SimulationSpec) -> Self {
        let eta_inf =
            model.eta.map_or(0.0, |e| if e.lambda < 0.0 { (-e.forcing_const / e.lambda).max(0.0) } else { 0.0 });
        Self {
            has_design: model.has_design,
            active: model.active,
            alpha: model.gains.map(|g| g.alpha),
            beta: model.constants.beta,
            epsilon: model.constants.epsilon,
            gamma: model.constants.gamma,
            h_eff: spec.step.max(spec.sample_period.unwrap_or(0.0)),
            user_band: spec.band,
            delta: spec.delta,
            k2: model.gains.map_or(0.0, |g| g.k2),
            eta_inf,
            eta_on: model.has_design && model.eta.is_some(),
            delay_rate: spec.delay.rate_bound(),
            band: 0.0,
            sigma0: 0.0,
            e0: 0.0,
            inside_since: None,
            max_e_over_eta: 0.0,
            max_ed_over_e: 0.0,
            max_zd_over_z: 0.0,
            max_e: 0.0,
            max_z: 0.0,
            check_eta: model.active && model.has_design && model.eta.is_some(),
            check_epsilon: model.active && model.has_design,
            check_gamma: model.active && model.eta.is_some() && model.case == Some(Case::Mismatched),
            beta_first_t: None,
            epsilon_first_t: None,
            gamma_first_t: None,
            prev_u: vec![0.0; m],
            tv_u: 0.0,
            have_prev: false,
            x0_2: 0.0,
            max_x2: 0.0,
            settled_since: None,
            max_u2: 0.0,
        }
    }

    /// Values at t = 0: ‖σ(0)‖, the switching gain K(0), ‖e(0)‖, η(0). Fixes the band.
    pub fn start(&mut self, sigma0: f64, switch_gain0: f64, e0: f64, eta0: f64) {
        self.sigma0 = sigma0;
        self.e0 = e0;
        let k0 = switch_gain0 + self.k2 * (self.eta_inf - eta0).max(0.0);
        self.band =
            self.user_band.unwrap_or_else(|| (4.0 * self.h_eff * k0).max(2.0 * self.delta).max(1e-6 * sigma0.max(1.0)));
    }

    /// Observe step point t: ‖σ‖, u, and the squared norms ‖x‖², ‖e‖², ‖e_d‖², ‖z‖², ‖z_d‖²,
    /// η (ratios are tracked squared; square roots are taken once, in [`Self::finish`]). The
    /// first call is t = 0 (it fixes ‖x(0)‖).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn observe(
        &mut self,
        t: f64,
        sigma_norm: f64,
        u: &[f64],
        x2: f64,
        e2: f64,
        ed2: f64,
        z2: f64,
        zd2: f64,
        eta: f64,
    ) {
        if t == 0.0 {
            self.x0_2 = x2;
        }
        self.max_x2 = self.max_x2.max(x2);
        // ‖x‖ ≤ 0.02‖x(0)‖, squared: 4e-4.
        if x2 <= 4e-4 * self.x0_2 {
            if self.settled_since.is_none() {
                self.settled_since = Some(t);
            }
        } else {
            self.settled_since = None;
        }
        let u2: f64 = u.iter().map(|v| v * v).sum();
        self.max_u2 = self.max_u2.max(u2);
        if self.has_design {
            if sigma_norm <= self.band {
                if self.inside_since.is_none() {
                    self.inside_since = Some(t);
                }
            } else {
                self.inside_since = None;
            }
            // Each ratio a/b is divided out only when it can raise its maximum, i.e. unless
            // a ≤ max·b·(1 − 1e-15) (the margin keeps every candidate despite rounding, so
            // the maxima are the same bits as dividing at every point).
            if self.eta_on && eta > 0.0 {
                let eta2 = eta * eta;
                if may_raise(e2, eta2, self.max_e_over_eta) {
                    self.max_e_over_eta = self.max_e_over_eta.max(e2 / eta2);
                }
            }
            self.max_e = self.max_e.max(e2);
            if z2 > self.max_z {
                self.max_z = z2;
                first_past(&mut self.gamma_first_t, z2, self.gamma, t);
            }
            // Ratios only where the denominator is not negligible (1e-9 relative, squared).
            if e2 > 1e-18 * self.max_e && e2 > 0.0 && may_raise(ed2, e2, self.max_ed_over_e) {
                self.max_ed_over_e = self.max_ed_over_e.max(ed2 / e2);
                first_past(&mut self.beta_first_t, self.max_ed_over_e, self.beta, t);
            }
            if z2 > 1e-18 * self.max_z && z2 > 0.0 && may_raise(zd2, z2, self.max_zd_over_z) {
                self.max_zd_over_z = self.max_zd_over_z.max(zd2 / z2);
                first_past(&mut self.epsilon_first_t, self.max_zd_over_z, self.epsilon, t);
            }
        }
        if self.have_prev {
            if let ([p], [ui]) = (self.prev_u.as_mut_slice(), u) {
                // m = 1: ‖Δu‖ = |Δu| (no square root).
                self.tv_u += (ui - *p).abs();
                *p = *ui;
                return;
            }
            let mut d2 = 0.0;
            for (p, &ui) in self.prev_u.iter_mut().zip(u) {
                d2 += (ui - *p) * (ui - *p);
                *p = ui;
            }
            self.tv_u += d2.sqrt();
        } else {
            self.prev_u.copy_from_slice(u);
            self.have_prev = true;
        }
    }

    /// The metrics at the end of the run.
    #[allow(clippy::too_many_arguments)]
    pub fn finish(
        &self,
        t_end: f64,
        final_x_norm: f64,
        energy: f64,
        max_unc: f64,
        max_unc_d: f64,
        max_zeta_ratio: f64,
        extrapolated: u64,
        diverged: bool,
    ) -> RunMetrics {
        let d = self.has_design;
        let reaching_time = if d && !diverged { self.inside_since } else { None };
        let reaching_time_bound = match (self.active, self.alpha) {
            (true, Some(a)) => Some(self.sigma0 / a),
            _ => None,
        };
        let allowance = 2.0 * self.h_eff;
        let reached_within_bound = reaching_time_bound.map(|b| reaching_time.is_some_and(|t| t <= b + allowance));
        RunMetrics {
            sigma0_norm: self.sigma0,
            band: self.band,
            reaching_time,
            reaching_time_bound,
            reaching_allowance: allowance,
            reached_within_bound,
            max_e_over_eta: (d && self.eta_on).then_some(self.max_e_over_eta.sqrt()),
            e0_norm: d.then_some(self.e0),
            razumikhin: Razumikhin {
                max_ed_over_e: d.then_some(self.max_ed_over_e.sqrt()),
                beta: self.beta,
                max_zd_over_z: d.then_some(self.max_zd_over_z.sqrt()),
                epsilon: self.epsilon,
            },
            max_z_norm: d.then_some(self.max_z.sqrt()),
            gamma: self.gamma,
            final_x_norm,
            peak_ratio: (self.x0_2 > 0.0).then(|| (self.max_x2 / self.x0_2).sqrt()),
            settling_time: if self.x0_2 > 0.0 && !diverged { self.settled_since } else { None },
            peak_u: self.max_u2.sqrt(),
            control_energy: energy,
            chattering_index: if t_end > 0.0 { self.tv_u / t_end } else { 0.0 },
            max_uncertainty_norm: max_unc,
            max_delayed_uncertainty_norm: max_unc_d,
            max_disturbance_ratio: max_zeta_ratio,
            delay_rate_bound: self.delay_rate,
            extrapolated_delay_lookups: extrapolated,
        }
    }

    /// The assumptions the run broke (module doc), in the order e0, β, ε, γ; `e0` is the
    /// design's constants.e0.
    pub fn violations(&self, e0: f64) -> Vec<AssumptionViolation> {
        let mut out = Vec::new();
        let mut push = |assumption, assumed: f64, observed: f64, first_t: Option<f64>| {
            if let Some(first_t) = first_t {
                out.push(AssumptionViolation { assumption, assumed, observed, first_t });
            }
        };
        if self.check_eta {
            let past = self.e0 > e0 * (1.0 + VIOLATION_SLACK);
            push(Assumption::E0, e0, self.e0, past.then_some(0.0));
            push(Assumption::Beta, self.beta, self.max_ed_over_e.sqrt(), self.beta_first_t);
        }
        if self.check_epsilon {
            push(Assumption::Epsilon, self.epsilon, self.max_zd_over_z.sqrt(), self.epsilon_first_t);
        }
        if self.check_gamma {
            push(Assumption::Gamma, self.gamma, self.max_z.sqrt(), self.gamma_first_t);
        }
        out
    }
}

/// Record t as the first point past `bound` when the squared maximum `max2` first exceeds
/// bound² (with [`VIOLATION_SLACK`]).
#[inline]
fn first_past(first: &mut Option<f64>, max2: f64, bound: f64, t: f64) {
    if first.is_none() && max2 > bound * bound * (1.0 + VIOLATION_SLACK) {
        *first = Some(t);
    }
}
