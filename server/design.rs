//! The design pipeline end to end and its verdict (SPEC §1–§7, §9).
//!
//! [`design`] runs, in the paper's order: assumptions (§1) → surface and regular form (§2)
//! → observer and its LMI (17) (§3) → Lemma 4/5 bounds (§4) → gains (23)/(33) (§5) →
//! sliding-mode certificates (37) and the Lyapunov–Krasovskii condition (§6). Every step that
//! can be computed is computed and returned; the verdict (§9) lists *every* failed condition
//! with its margin. Only input that makes the method meaningless (rank-deficient B or CB,
//! a singular T) is an error.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::assumptions::{self, AssumptionCheck};
use crate::bounds::EtaDynamics;
use crate::gains::{self, Case, GainNorms, Gains};
use crate::linalg::norm2;
use crate::lmi::{self, DelayBoundResult, LmiResult, SlidingData};
use crate::observer::{self, ObserverReport};
use crate::params::{CaseChoice, Constants};
use crate::plant::Plant;
use crate::request::DesignRequest;
use crate::surface::{self, RegularForm, Surface, SurfaceError};

/// Grid of each criterion's scan in the design's delay charts (the stand-alone
/// `/api/delay` uses a finer one).
pub const DESIGN_CHART_GRID: usize = 16;

/// Tolerance on Route A's ‖W^g A W − J_target‖/‖J_target‖.
pub const ROUTE_A_J_TOL: f64 = 1e-6;

/// Why no design could be computed at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// The surface could not be built (rank-deficient B, CB or FCB; singular T).
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    /// Case 1 was forced on a plant whose uncertainty is not matched.
    #[error(
        "case: Case 1 (matched) was requested but the uncertainty is not matched (relative residual {residual:.3e}); use \"auto\" or \"mismatched\""
    )]
    NotMatched {
        /// max of the matching residuals.
        residual: f64,
    },
}

impl DesignError {
    /// JSON path of the field the user should change.
    pub fn field(&self) -> &str {
        match self {
            DesignError::Surface(SurfaceError::RankDeficient { field, .. }) => field,
            DesignError::Surface(SurfaceError::TSingular { .. }) => "surface",
            DesignError::NotMatched { .. } => "case",
        }
    }
}

/// Which case applies and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// The case used.
    pub case: Case,
    /// `auto` or the user's forced choice.
    pub chosen_by: CaseChoice,
    /// ‖(I − BB⁺)D‖/‖D‖.
    pub matching_residual_d: f64,
    /// ‖(I − BB⁺)Dd‖/‖Dd‖.
    pub matching_residual_dd: f64,
}

/// The sliding-mode certificates (SPEC §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlidingReport {
    /// The paper's (37), corrected, with the φ2d search.
    pub paper: LmiResult,
    /// The delay-independent Lyapunov–Krasovskii condition.
    pub lk_delay_independent: LmiResult,
    /// Largest delay certified by the delay-dependent criterion for the nominal sliding
    /// motion z' = J z + Jd z_d (no uncertainty), if requested.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_dependent: Option<DelayBoundResult>,
    /// The delay chart of the sliding motion: the exact map and the certified intervals of
    /// (J, Jd), plus — when the uncertainty is not matched, so that it enters the sliding
    /// motion — the robust criteria for the uncertain motion (D̄, Ē, D̄d, Ēd), at the
    /// design's τD, if requested (`options.delay_chart`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_chart: Option<crate::delay::DelayChart>,
    /// Whether the uncertainty reaches the sliding motion: D̄ = W^gD or D̄d = W^gDd nonzero
    /// beyond rounding (false for matched uncertainty, SPEC §1). Without it the nominal
    /// criteria certify the uncertain motion too ([`SlidingReport::uncertain_motion_entries`]).
    #[serde(default = "entering")]
    pub uncertainty_enters: bool,
}

/// The default of [`SlidingReport::uncertainty_enters`] for reports written before it.
fn entering() -> bool {
    true
}

/// The reaching-time bound t_r ≤ ‖σ(0)‖/α (SPEC §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachingTimeBound {
    /// α.
    pub alpha: f64,
    /// 1/α: seconds per unit of ‖σ(0)‖.
    pub secs_per_unit_sigma: f64,
    /// The formula.
    pub formula: String,
}

/// One failed validity condition (SPEC §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedCondition {
    /// Identifier, e.g. `observer.rate`.
    pub id: String,
    /// What failed, with numbers.
    pub detail: String,
    /// The margin (signed: how far from holding), if numeric.
    pub margin: Option<f64>,
    /// The condition was not decided (an LMI solve stopped by a limit or whose check
    /// disagrees): neither holds nor fails.
    #[serde(default)]
    pub undecided: bool,
}

/// The verdict of a design (SPEC §9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every condition holds.
    Valid,
    /// Some condition fails (decided).
    Invalid,
    /// No condition is decided to fail, but some could not be decided: not valid, not
    /// invalid — change the LMI settings (time or iteration limit) and run again.
    Undecided,
}

impl Verdict {
    /// `valid` without failed conditions, `undecided` when every one is undecided, else
    /// `invalid`.
    fn of(reasons: &[FailedCondition]) -> Self {
        if reasons.is_empty() {
            Verdict::Valid
        } else if reasons.iter().all(|r| r.undecided) {
            Verdict::Undecided
        } else {
            Verdict::Invalid
        }
    }
}

/// What the simulator runs beyond the surface and the observer: the case, the gains of the
/// controller (22)/(32) and the bound dynamics η of (18)/(27). The simulator (`sim::model`)
/// takes S, F, W^g, J and Jd from the report's `surface` and W^g A B, W^g Ad B from its
/// `observer`: each matrix is in the report once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerDesign {
    /// Case.
    pub case: Case,
    /// k1.
    pub k1: f64,
    /// k2.
    pub k2: f64,
    /// k3.
    pub k3: f64,
    /// k4.
    pub k4: f64,
    /// α.
    pub alpha: f64,
    /// η dynamics (None when k is not finite: the controller then runs with η ≡ 0 and the
    /// run is marked as outside the theory).
    pub eta: Option<EtaDynamics>,
}

/// The complete design result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignReport {
    /// The request's label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Dimensions {n, m, p}.
    pub dims: Dims,
    /// A1–A5 and matching, each with its margin.
    pub assumptions: Vec<AssumptionCheck>,
    /// Case 1 or 2.
    pub case: CaseReport,
    /// Surface and regular form.
    pub surface: Surface,
    /// Observer (12), LMI (17), Lemma 4/5 quantities.
    pub observer: ObserverReport,
    /// Gains with derived and printed bounds.
    pub gains: Gains,
    /// The norms the gain formulas use.
    pub gain_norms: GainNorms,
    /// Sliding-mode certificates.
    pub sliding: SlidingReport,
    /// t_r ≤ ‖σ(0)‖/α.
    pub reaching_time_bound: ReachingTimeBound,
    /// What the simulator runs.
    pub controller: ControllerDesign,
    /// The constants used.
    pub constants: Constants,
    /// The verdict (SPEC §9): `valid` iff `verdict == "valid"`.
    pub valid: bool,
    /// `valid`, `invalid`, or `undecided` (only undecided conditions among the reasons).
    pub verdict: Verdict,
    /// Every failed condition (empty iff valid).
    pub reasons: Vec<FailedCondition>,
    /// Things worth knowing that do not invalidate the design.
    pub warnings: Vec<String>,
}

impl SlidingReport {
    /// The entries of the delay chart that certify the *uncertain* sliding motion for every
    /// delay up to their `h_max`: the robust time-varying-delay criteria, or — when the
    /// uncertainty does not enter the motion (`uncertainty_enters` false) — the nominal
    /// time-varying-delay ones (the chart then has no robust entry). Empty without a chart.
    pub fn uncertain_motion_entries(&self) -> impl Iterator<Item = &lmi::CertifiedIntervals> {
        let enters = self.uncertainty_enters;
        self.delay_chart.iter().flat_map(|c| &c.certified).filter(move |c| {
            if enters {
                c.criterion.starts_with("robust_")
            } else {
                !c.criterion.starts_with("robust_") && c.criterion.ends_with("_time_varying_delay")
            }
        })
    }
}

/// Whether the uncertainty reaches the sliding motion z' = J z + Jd z_d (SPEC §6):
/// D̄ = W^gD or D̄d = W^gDd is nonzero beyond the rounding of its product, 8·n·ε·‖W^g‖‖D‖
/// (n the plant order). Matched uncertainty (SPEC §1: range D, range Dd ⊆ range B, so
/// W^gD = W^gDd = 0 since W^gB = 0 (6)) gives products at that level; any mismatch above it
/// counts as entering, however small, so the robust criteria are searched for it.
fn uncertainty_enters(plant: &Plant, form: &RegularForm) -> bool {
    let level = |m: &DMatrix<f64>| 8.0 * plant.n() as f64 * f64::EPSILON * norm2(&form.wg) * norm2(m);
    [&plant.d, &plant.dd].into_iter().any(|m| m.ncols() > 0 && norm2(&(&form.wg * m)) > level(m))
}

/// Dimensions of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    /// States.
    pub n: usize,
    /// Inputs.
    pub m: usize,
    /// Outputs.
    pub p: usize,
}

/// Run the whole design (SPEC §1–§7) and the verdict (§9), in the paper's order.
pub fn design(req: &DesignRequest) -> Result<DesignReport, DesignError> {
    let plant = &req.plant;
    let c = req.constants;
    // §1: the assumptions, and Case 1 or 2 from the matching condition.
    let mut checks = assumptions::check(plant);
    let case = decide_case(plant, req.case)?;
    // §2: the surface σ = F y and the regular form (6)–(10); Assumption 5 needs its T.
    let surface = surface::build(plant, &req.surface, c.beta, req.fc_tolerance)?;
    checks.push(t_invertible(&surface.form));
    let form = &surface.form;
    // §3, §4: the observer (12), its LMI (17), Lemma 4/5's k and rate; beside it (on the
    // other cores: the two steps share nothing but read-only data, so the report does not
    // depend on the thread count) §6: the sliding motion's certificates (37), (38) and its
    // delay chart (the observer error obeys the same nominal dynamics (J, Jd)).
    let data = sliding_data(plant, form);
    // Matched uncertainty does not enter the sliding motion (D̄ = D̄d = 0 to rounding): its
    // delay chart is then the nominal one.
    let enters = uncertainty_enters(plant, form);
    let (mut obs, (observer_chart, sliding)) = rayon::join(
        || observer::analyse(plant, &surface, c.beta, &req.lmi),
        || sliding_certificates(req, form, &data, enters),
    );
    obs.delay_chart = observer_chart;
    // §5: the gains (23)/(33).
    let nrm = GainNorms::new(plant, &surface.s, &form.w);
    let g = gains::gains(plant, &nrm, case.case, req.gain_rule, c.alpha, c.epsilon, c.margin);
    // §4: the η dynamics (18)/(27) the controller (22)/(32) integrates.
    let eta = eta_dynamics(plant, case.case, &c, &obs, &data);
    // §9: every failed condition, then what is worth knowing besides.
    let reasons = verdict(plant, &c, &checks, case.case, &surface, &obs, &sliding, &data);
    let warnings = warnings(plant, &g, &surface, &sliding);
    let controller = ControllerDesign { case: case.case, k1: g.k1, k2: g.k2, k3: g.k3, k4: g.k4, alpha: c.alpha, eta };
    let verdict = Verdict::of(&reasons);
    Ok(DesignReport {
        name: req.name.clone(),
        dims: Dims { n: plant.n(), m: plant.m(), p: plant.p() },
        assumptions: checks,
        case,
        valid: reasons.is_empty(),
        verdict,
        reasons,
        warnings,
        reaching_time_bound: ReachingTimeBound {
            alpha: c.alpha,
            secs_per_unit_sigma: 1.0 / c.alpha,
            formula: "t_r ≤ ‖σ(0)‖/α".into(),
        },
        controller,
        observer: obs,
        gains: g,
        gain_norms: nrm,
        sliding,
        surface,
        constants: c,
    })
}

/// Case 1 or Case 2 (SPEC §1): matched iff range(D), range(Dd) ⊆ range(B), or the user's forced
/// choice (Case 1 on an unmatched plant is an error).
fn decide_case(plant: &Plant, choice: CaseChoice) -> Result<CaseReport, DesignError> {
    let (rd, rdd) = assumptions::matching_residuals(plant);
    let matched = rd <= assumptions::MATCHING_TOL && rdd <= assumptions::MATCHING_TOL;
    let case = match choice {
        CaseChoice::Auto if matched => Case::Matched,
        CaseChoice::Auto | CaseChoice::Mismatched => Case::Mismatched,
        CaseChoice::Matched if matched => Case::Matched,
        CaseChoice::Matched => return Err(DesignError::NotMatched { residual: rd.max(rdd) }),
    };
    Ok(CaseReport { case, chosen_by: choice, matching_residual_d: rd, matching_residual_dd: rdd })
}

/// Assumption 5 (SPEC §1): T = [W B] invertible, with margin 1/cond T.
fn t_invertible(form: &RegularForm) -> AssumptionCheck {
    AssumptionCheck {
        id: "A5.T_invertible".into(),
        ok: form.t_cond.is_finite(),
        detail: format!(
            "T = [W B] has condition number {:.4e}; ‖T T⁻¹ − I‖ = {:.2e}",
            form.t_cond, form.t_inverse_residual
        ),
        margin: Some(1.0 / form.t_cond),
    }
}

/// The sliding motion's data of SPEC §6: Ā = J, Ād = Jd, D̄ = W^gD, D̄d = W^gDd, Ē = EW,
/// Ēd = EdW.
fn sliding_data(plant: &Plant, form: &RegularForm) -> SlidingData {
    SlidingData {
        a: form.j.clone(),
        ad: form.jd.clone(),
        d: &form.wg * &plant.d,
        dd: &form.wg * &plant.dd,
        e: &plant.e * &form.w,
        ed: &plant.ed * &form.w,
    }
}

/// The sliding-mode certificates of SPEC §6 — the paper's (37) corrected, the
/// delay-independent LK condition (38), and on request the delay-dependent bisection and the
/// delay charts — plus the nominal chart of (J, Jd), which is also the observer error's (13).
///
/// `uncertainty_enters`: whether the uncertainty reaches the sliding motion (D̄ or D̄d ≠ 0,
/// i.e. it is not matched, SPEC §1). Only then are the robust criteria searched beside the
/// nominal ones; matched uncertainty leaves the sliding motion the nominal (J, Jd) — the
/// invariance of sliding modes — and a robust criterion with D̄ = D̄d = 0 would certify what
/// the nominal one does, at twice the cost (a note says so).
fn sliding_certificates(
    req: &DesignRequest,
    form: &RegularForm,
    data: &SlidingData,
    uncertainty_enters: bool,
) -> (Option<crate::delay::DelayChart>, SlidingReport) {
    let plant = &req.plant;
    let c = req.constants;
    // Delay searches run in the sliding motion's own time scale T = 1/max(‖J‖, ‖Jd‖), so that a
    // change of the model's time unit moves the cap and the tolerance with it.
    let j_rate = norm2(&form.j).max(norm2(&form.jd));
    let t_scale = if j_rate > 0.0 && j_rate.is_finite() { 1.0 / j_rate } else { 1.0 };
    let cap = (10.0 * plant.delay.max_secs).max(10.0 * t_scale);
    let tol = 1e-3 * cap.min(10.0 * t_scale);
    let charts = || {
        if !req.delay_chart {
            return (None, None);
        }
        let spec = crate::delay::ChartSpec {
            rate: lmi::DelayRate::Bounded(plant.delay.rate_bound),
            d_cap: cap,
            tol_secs: tol,
            grid: DESIGN_CHART_GRID,
            lmi: req.lmi.clone(),
        };
        let robust = uncertainty_enters
            && ((data.d.ncols() > 0 && data.e.nrows() > 0) || (data.dd.ncols() > 0 && data.ed.nrows() > 0));
        // One chart with the robust criteria searched beside the nominal ones; the nominal
        // chart is that chart without them.
        let mut sliding = crate::delay::delay_chart(&form.j, &form.jd, robust.then_some(data), &spec);
        let nominal = if robust { crate::delay::without_robust(&sliding) } else { sliding.clone() };
        if !uncertainty_enters {
            sliding.notes.push(
                "the uncertainty is matched (‖W^gD‖, ‖W^gDd‖ at rounding level, SPEC §1): it does not enter the sliding motion, so this nominal chart is also the uncertain motion's (no robust criteria needed)".into(),
            );
        }
        (Some(nominal), Some(sliding))
    };
    let bisection =
        || crate::delay::chart::max_delay_jensen(&form.j, &form.jd, plant.delay.rate_bound, &req.lmi, tol, cap);
    // Independent searches, on rayon's pool (each result is the same on any thread count).
    // The chart's Jensen entry is the delay-dependent bisection's result when it certified
    // the cap (the same solve: `max_delay_jensen_at_cap`; every shipped example), so the
    // bisection waits for the chart when that can happen, and runs beside the other searches
    // when it cannot: without a chart, or when the exact map is unstable below the cap. Should
    // the chart still not certify the cap, the bisection runs after it (the same work).
    let ((observer_chart, sliding_chart), (paper, (lk_delay_independent, early))) = rayon::join(charts, || {
        rayon::join(
            || lmi::sliding_paper(data, c.mu1, c.mu2, &req.lmi),
            || {
                // The exact map is asked only when the bisection and the chart are both wanted.
                let beside = req.delay_dependent
                    && !(req.delay_chart && crate::delay::chart::cap_may_be_certified(&form.j, &form.jd, cap, tol));
                (lmi::sliding_lk_delay_independent(data, plant.delay.rate_bound, &req.lmi), beside.then(bisection))
            },
        )
    });
    let delay_dependent = early.or_else(|| {
        req.delay_dependent.then(|| {
            observer_chart
                .as_ref()
                .and_then(|chart| crate::delay::chart::max_delay_jensen_at_cap(chart, plant.delay.rate_bound, tol, cap))
                .unwrap_or_else(bisection)
        })
    });
    let sliding =
        SlidingReport { paper, lk_delay_independent, delay_dependent, delay_chart: sliding_chart, uncertainty_enters };
    (observer_chart, sliding)
}

/// The η dynamics of SPEC §4, the bound ‖e‖ ≤ η the controller (22)/(32) integrates online,
/// with λ = λmax + kβ‖Jd‖ and η(0) = k e0: Case 1 (18) η1' = λη1; Case 2 (27)
/// η2' = λη2 + kγ(‖W^gD‖‖EW‖ + β2‖W^gDd‖‖EdW‖) + k(‖W^gD‖‖EB‖‖σ‖ + ‖W^gDd‖‖EdB‖‖σ_d‖) with
/// β2 = max(β, ε). None without a finite k and rate.
fn eta_dynamics(
    plant: &Plant,
    case: Case,
    c: &Constants,
    obs: &ObserverReport,
    data: &SlidingData,
) -> Option<EtaDynamics> {
    let (Some(k), Some(lambda)) = (obs.k, obs.rate) else { return None };
    let (fc, fs, fsd) = match case {
        Case::Matched => (0.0, 0.0, 0.0),
        Case::Mismatched => {
            let wgd = norm2(&data.d);
            let wgdd = norm2(&data.dd);
            // (27) bounds ‖z_d‖ by β2‖z‖ while (33)/(35) bound the same ratio by ε2;
            // one ratio needs one constant: the larger of the two is used here.
            let zd_ratio = c.beta.max(c.epsilon);
            (
                k * c.gamma * (wgd * norm2(&data.e) + zd_ratio * wgdd * norm2(&data.ed)),
                k * wgd * norm2(&(&plant.e * &plant.b)),
                k * wgdd * norm2(&(&plant.ed * &plant.b)),
            )
        }
    };
    Some(EtaDynamics { lambda, k, eta0: k * c.e0, forcing_const: fc, forcing_sigma: fs, forcing_sigma_d: fsd })
}

/// The verdict (SPEC §9): every failed condition, with its signed margin — the assumptions,
/// FC = S, Route A's spectrum, J Hurwitz, the rate λ < 0, LMI (17), a sliding certificate,
/// β's self-consistency and the identities (6).
#[allow(clippy::too_many_arguments)]
fn verdict(
    plant: &Plant,
    c: &Constants,
    checks: &[AssumptionCheck],
    case: Case,
    surface: &Surface,
    obs: &ObserverReport,
    sliding: &SlidingReport,
    data: &SlidingData,
) -> Vec<FailedCondition> {
    let form = &surface.form;
    let mut reasons = Vec::new();
    for a in checks.iter().filter(|a| !a.ok && a.id != "matching") {
        reasons.push(FailedCondition {
            id: format!("assumption.{}", a.id),
            detail: a.detail.clone(),
            margin: a.margin,
            undecided: false,
        });
    }
    if !surface.realizable {
        reasons.push(FailedCondition {
            id: "surface.realizable".into(),
            detail: format!(
                "the surface is not realizable from the output: ‖FC − S‖/‖S‖ = {:.3e} > {:.1e} (FC = S needs ker C ⊆ range W); try the output route",
                surface.fc_residual, surface.fc_tolerance
            ),
            margin: Some(surface.fc_tolerance - surface.fc_residual),
            undecided: false,
        });
    }
    if let Some(ra) = &surface.route_a {
        // Route A must give J the requested spectrum (SPEC §2).
        if !(ra.j_residual <= ROUTE_A_J_TOL) {
            reasons.push(FailedCondition {
                id: "surface.route_a_spectrum".into(),
                detail: format!(
                    "J = W^g A W differs from the requested J: relative residual {:.3e} > {ROUTE_A_J_TOL:.0e} (an uncontrollable or repeated eigenvalue?)",
                    ra.j_residual
                ),
                margin: Some(ROUTE_A_J_TOL - ra.j_residual),
                undecided: false,
            });
        }
    }
    if !(obs.lambda_max < 0.0) {
        reasons.push(FailedCondition {
            id: "surface.hurwitz".into(),
            detail: format!("J is not Hurwitz: λmax = {:.4e} ≥ 0", obs.lambda_max),
            margin: Some(-obs.lambda_max),
            undecided: false,
        });
    }
    match obs.rate {
        Some(r) if r < 0.0 => {}
        Some(r) => reasons.push(FailedCondition {
            id: "observer.rate".into(),
            detail: format!(
                "λ = λmax + kβ‖Jd‖ = {:.4e} + {:.4}·{:.3}·{:.4e} = {r:.4e} ≥ 0: Lemma 4/5 give no bound",
                obs.lambda_max,
                obs.k.unwrap_or(f64::NAN),
                c.beta,
                obs.jd_norm
            ),
            margin: Some(-r),
            undecided: false,
        }),
        None => reasons.push(FailedCondition {
            id: "observer.rate".into(),
            detail: format!("no finite k: {}", obs.k_error.clone().unwrap_or_default()),
            margin: None,
            undecided: false,
        }),
    }
    if !obs.lmi.is_feasible() {
        reasons.push(lmi_failure("observer.lmi17", &obs.lmi));
    }
    if !sliding.paper.is_feasible() && !sliding.lk_delay_independent.is_feasible() {
        reasons.push(lmi_failure("sliding.lmi37", &sliding.paper));
        reasons.push(lmi_failure("sliding.lk_delay_independent", &sliding.lk_delay_independent));
    }

    // Self-consistency of β (SPEC §4): needed wherever β multiplies something, i.e. when
    // k‖Jd‖ > 0 (the rate) or, in Case 2, when ‖W^gDd‖‖EdW‖ > 0 (the forcing of (27)).
    let beta_matters = obs.jd_norm > 0.0 || (case == Case::Mismatched && norm2(&data.dd) * norm2(&data.ed) > 0.0);
    if beta_matters && obs.rate.is_some_and(|r| r < 0.0) {
        match obs.beta_self_consistent {
            Some(b) if c.beta >= b => {}
            Some(b) => reasons.push(FailedCondition {
                id: "observer.beta_self_consistency".into(),
                detail: format!(
                    "β = {} is below the self-consistent β* = {b:.4}: an error decaying at rate λ has ‖e(t − d̄)‖/‖e(t)‖ = e^(−λd̄) over d̄ = {} s; raise constants.beta to at least β*",
                    c.beta, plant.delay.max_secs
                ),
                margin: Some(c.beta - b),
                undecided: false,
            }),
            None => reasons.push(FailedCondition {
                id: "observer.beta_self_consistency".into(),
                detail: "no β satisfies β = exp(−(λmax + kβ‖Jd‖)d̄) with a negative rate: k‖Jd‖ ≥ |λmax|".into(),
                margin: None,
                undecided: false,
            }),
        }
    }
    // The regular form's identities (6) must hold numerically.
    const IDENTITY_TOL: f64 = 1e-8;
    if !(surface.sb_residual <= IDENTITY_TOL) {
        reasons.push(FailedCondition {
            id: "surface.sb_identity".into(),
            detail: format!(
                "‖SB − I‖ = {:.3e} > {IDENTITY_TOL:.0e}: the surface is too ill-conditioned",
                surface.sb_residual
            ),
            margin: Some(IDENTITY_TOL - surface.sb_residual),
            undecided: false,
        });
    }
    if !(form.t_inverse_residual <= IDENTITY_TOL * form.t_cond.max(1.0)) {
        reasons.push(FailedCondition {
            id: "surface.t_inverse".into(),
            detail: format!(
                "‖T T⁻¹ − I‖ = {:.3e} with cond T = {:.3e}: T = [W B] is numerically singular",
                form.t_inverse_residual, form.t_cond
            ),
            margin: Some(IDENTITY_TOL * form.t_cond.max(1.0) - form.t_inverse_residual),
            undecided: false,
        });
    }
    reasons
}

/// One failed LMI condition of the verdict: its status, margin t* against the tolerance and
/// certificate check (SPEC §7).
fn lmi_failure(id: &str, r: &LmiResult) -> FailedCondition {
    let what = if r.decided { "is infeasible" } else { "is undecided (neither certified nor refuted)" };
    FailedCondition {
        id: id.into(),
        detail: format!(
            "{} {what}: status {}, relative margin t* = {:.3e} (needs > {:.1e}), certificate max eigenvalue {:.3e}{}",
            r.criterion,
            r.status,
            r.margin,
            r.margin_tol,
            r.certificate_max_eig,
            if r.certificate_agrees { "" } else { " — the independent check disagrees with the solver" }
        ),
        // Signed like every other margin of the verdict: t* − tol, negative = how far short.
        margin: (r.margin - r.margin_tol).is_finite().then_some(r.margin - r.margin_tol),
        undecided: !r.decided,
    }
}

/// What is worth knowing that does not invalidate the design: the gain notes, a Route B K on
/// its box, which sliding certificate holds, a transient constant k still growing at the
/// horizon, what the delay charts and the delay-dependent criterion certify against d̄.
fn warnings(plant: &Plant, g: &Gains, surface: &Surface, sliding: &SlidingReport) -> Vec<String> {
    let form = &surface.form;
    let mut warnings = g.notes.clone();
    if let Some(rb) = surface.route_b.as_ref().filter(|rb| rb.on_box) {
        warnings.push(format!(
            "Route B's K lies on its search box |K_ij| ≤ {:.4} (K = {:?}): the surface is where the box stopped an objective that was still improving, not an optimum — expect large F and gains; give surface.route \"given\" with a chosen F, or surface.objective \"spectral_abscissa\"",
            rb.k_box,
            rb.k.iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>()
        ));
    }
    if !sliding.paper.is_feasible() && sliding.lk_delay_independent.is_feasible() {
        warnings.push(format!(
            "the paper's LMI (37) is not certified (status {}); the sliding motion is certified by the delay-independent LK condition",
            sliding.paper.status
        ));
    }
    if let Some(t) = &form.transient {
        if t.growing_at_horizon {
            warnings.push(format!(
                "‖exp(Jt)‖e^(−λmax t) was still growing at t = {:.3e} s: k may be underestimated",
                t.horizon_secs
            ));
        }
    }
    {
        let di_fails = !sliding.paper.is_feasible() && !sliding.lk_delay_independent.is_feasible();
        for c in sliding.uncertain_motion_entries() {
            if di_fails && c.h_max >= plant.delay.max_secs {
                warnings.push(format!(
                    "{} certifies the uncertain sliding motion for every delay up to {:.4} s ≥ d̄ = {} s, although the paper's delay-independent conditions (37)/(38) fail",
                    c.criterion, c.h_max, plant.delay.max_secs
                ));
            }
        }
    }
    if let Some(dd) = &sliding.delay_dependent {
        if dd.h_max < plant.delay.max_secs {
            warnings.push(format!(
                "the delay-dependent criterion certifies the nominal sliding motion only up to d = {:.4} s < d̄ = {} s",
                dd.h_max, plant.delay.max_secs
            ));
        }
    }
    warnings
}
