//! Independent certificate check and the reported result [`LmiResult`] (SPEC §7).
//!
//! The check does not trust the solver's slack variables: it rebuilds every LMI matrix
//! `M(x)` of the **original** (unscaled) problem from the returned decision variables in plain
//! nalgebra ([`super::model::BlockLmi::eval`]), and computes
//!
//! * λmax(M(x)) for every constraint `M(x) ≺ 0`,
//! * −λmin(P) for every positive-definite matrix variable `P ≻ 0`,
//! * −x for every positive scalar `x > 0`,
//!
//! each beside its **rounding level**: 8·ε·N·Σ‖term‖_F for an N×N matrix assembled from terms
//! of the given sizes (ε the machine epsilon), i.e. how far rounding alone can move a computed
//! eigenvalue. A constraint holds when its value is below minus its rounding level.
//! `certificate_max_eig` is the largest value, `certificate_rounding` the largest level. The
//! verdict is
//!
//! ```text
//!   feasible   = Solved && t* > margin_tol && every check below −(its rounding level)
//!             or (any other status) the point passes every check and, on the equilibrated
//!                problem, by more than margin_tol   — the check is the proof
//!   infeasible = Solved && t* ≤ margin_tol (and the point does not contradict it)
//!   undecided  = everything else (`feasible: null`)
//! ```
//!
//! with t* the margin of the equilibrated problem ([`super::scaling`]: a relative margin, the
//! same in every unit system) and `margin_tol` = [`LmiSettings::margin_tol`] × that problem's
//! typical data size (≈ 1, [`LmiProblem::typical_scale`]). When the solver claims feasibility (Solved, t* > tol) and the check fails — or
//! the solver does not claim it but the returned point passes the check — the check
//! disagrees: `certificate_agrees` is false, a note says so, and the result is undecided.
//! A solve stopped by a limit (`max_iterations`, `max_time`, `insufficient_progress`, …) or of
//! reduced accuracy is undecided too — `feasible` is JSON `null`, never `false` — unless its
//! point is an independent certificate on its own.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::model::{LmiProblem, MatKind, ScalarKind, Values};
use super::solve::{LmiSettings, LmiStatus, Solution, solve};
use crate::linalg::{max_sym_eig, min_sym_eig};

/// Value of one decision variable: a number, or a matrix as nested row-major arrays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum VarValue {
    /// A scalar variable.
    Scalar(f64),
    /// A matrix variable (`[[row 1], [row 2], …]`).
    Matrix(#[serde(with = "crate::linalg::serde_rows")] DMatrix<f64>),
}

impl VarValue {
    /// The scalar, if this is one.
    pub fn as_scalar(&self) -> Option<f64> {
        match self {
            VarValue::Scalar(v) => Some(*v),
            VarValue::Matrix(_) => None,
        }
    }
    /// The matrix, if this is one.
    pub fn as_matrix(&self) -> Option<&DMatrix<f64>> {
        match self {
            VarValue::Matrix(m) => Some(m),
            VarValue::Scalar(_) => None,
        }
    }
}

/// One line of the independent check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintCheck {
    /// LMI or variable name.
    pub name: String,
    /// `"lmi_negative_definite"`, `"matrix_positive_definite"` or `"scalar_positive"`.
    pub kind: String,
    /// λmax(M) for an LMI, −λmin(P) for P ≻ 0, −x for x > 0 (must be < −`rounding`).
    #[serde(with = "lossy_f64")]
    pub max_eig: f64,
    /// How far rounding alone can move `max_eig`: 8·ε·N·Σ‖term‖_F.
    #[serde(with = "lossy_f64", default = "nan")]
    pub rounding: f64,
}

/// The result of one LMI criterion: solver outcome, margin, independent check, variables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LmiResult {
    /// Which criterion (e.g. `"observer_lmi_17_corrected"`).
    pub criterion: String,
    /// Solver outcome (snake_case string in JSON).
    pub status: LmiStatus,
    /// `Some(true)`: certified feasible; `Some(false)`: the solver decided that no margin
    /// above the tolerance exists; `None` (JSON `null`): **undecided** — the solve stopped
    /// by a limit, lost accuracy, or its check disagrees (see the module doc).
    pub feasible: Option<bool>,
    /// Whether the result is a decision (`feasible` is not `null`).
    pub decided: bool,
    /// t*, the optimal margin of the equilibrated program: relative, the same in every unit
    /// system (JSON `null` if the solver did not run).
    #[serde(with = "lossy_f64")]
    pub margin: f64,
    /// The tolerance t* had to beat (settings.margin_tol × the equilibrated problem's typical
    /// data size, ≈ 1).
    #[serde(with = "lossy_f64")]
    pub margin_tol: f64,
    /// Largest eigenvalue over all rebuilt constraints of the original problem, in its units
    /// (must be below −`certificate_rounding`); JSON `null` if there is nothing to check.
    #[serde(with = "lossy_f64")]
    pub certificate_max_eig: f64,
    /// Rounding level of the independent check: the largest 8·ε·N·Σ‖term‖_F over the rebuilt
    /// constraints (JSON `null` if there is nothing to check).
    #[serde(with = "lossy_f64", default = "nan")]
    pub certificate_rounding: f64,
    /// Whether the independent check agrees with the solver's claim (see the module doc).
    pub certificate_agrees: bool,
    /// Per-constraint detail of the check.
    #[serde(default)]
    pub checks: Vec<ConstraintCheck>,
    /// Decision variables by name.
    pub variables: BTreeMap<String, VarValue>,
    /// Interior-point iterations (summed over every solve the criterion made).
    pub iterations: u32,
    /// Solver time in milliseconds (summed over every solve the criterion made).
    #[serde(with = "lossy_f64")]
    pub solve_ms: f64,
    /// Notes: corrections to the paper, input problems, disagreements.
    pub notes: Vec<String>,
    /// Criterion-specific numbers (phi2d, mu1, mu2, tau_d, h, solves, …).
    pub params: BTreeMap<String, f64>,
    /// The solver whose point is reported and checked (`"ipm"` or `"clarabel"`; null when
    /// none ran). The interior-point method hands a solve it cannot finish to clarabel, and
    /// then the notes say why.
    #[serde(default)]
    pub solver: Option<super::solve::LmiSolver>,
    /// The problem this result was solved and checked on (not serialised): what the exports
    /// of [`crate::export`] rebuild in CVXPY and YALMIP.
    #[serde(skip)]
    pub source: SourceProblem,
}

/// The [`LmiProblem`] an [`LmiResult`] was solved from, kept beside it so that an export
/// rebuilds exactly the LMI that was certified (the φ2d of the search, the h of a bisection)
/// rather than a re-derivation of it. Provenance, not a value: two results compare equal
/// whatever their sources (a result read back from JSON has none).
#[derive(Clone, Default)]
pub struct SourceProblem(pub Option<Arc<LmiProblem>>);

impl SourceProblem {
    /// The problem, if the result was solved in this process.
    pub fn get(&self) -> Option<&LmiProblem> {
        self.0.as_deref()
    }
}

impl PartialEq for SourceProblem {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for SourceProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Some(p) => write!(f, "SourceProblem({} LMIs)", p.lmis.len()),
            None => f.write_str("SourceProblem(none)"),
        }
    }
}

impl LmiResult {
    /// A result for input rejected before any model was built.
    pub fn invalid(criterion: &str, note: impl Into<String>) -> Self {
        Self {
            criterion: criterion.to_string(),
            status: LmiStatus::InvalidInput,
            feasible: None,
            decided: false,
            margin: f64::NAN,
            margin_tol: f64::NAN,
            certificate_max_eig: f64::NAN,
            certificate_rounding: f64::NAN,
            certificate_agrees: true,
            checks: Vec::new(),
            variables: BTreeMap::new(),
            iterations: 0,
            solve_ms: 0.0,
            notes: vec![note.into()],
            params: BTreeMap::new(),
            solver: None,
            source: SourceProblem::default(),
        }
    }
}

impl LmiResult {
    /// A result for an LMI that was not solved because it could not certify anything (e.g. a
    /// delay the exact stability map calls unstable): status `unsolved`, undecided.
    pub fn not_solved(criterion: &str, note: impl Into<String>) -> Self {
        Self { status: LmiStatus::Unsolved, ..Self::invalid(criterion, note) }
    }

    /// Certified feasible (`feasible == Some(true)`).
    pub fn is_feasible(&self) -> bool {
        self.feasible == Some(true)
    }

    /// Decided infeasible (`feasible == Some(false)`): not the same as "not feasible".
    pub fn is_infeasible(&self) -> bool {
        self.feasible == Some(false)
    }
}

fn nan() -> f64 {
    f64::NAN
}

/// serde helper: non-finite f64 ↔ JSON `null` (serde_json writes `null` for NaN/∞; this
/// reads `null` back as NaN instead of failing).
pub mod lossy_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Finite values as numbers, others as `null`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() { s.serialize_f64(*v) } else { s.serialize_none() }
    }

    /// Numbers as themselves, `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// Rounding level of an N×N matrix assembled from terms whose values have the given norms.
fn rounding_level(n: usize, sum_norms: f64) -> f64 {
    8.0 * f64::EPSILON * n.max(1) as f64 * sum_norms
}

/// What [`check`] returns: the largest value over all constraints, the largest rounding
/// level, and the per-constraint lines.
pub type Check = (f64, f64, Vec<ConstraintCheck>);

/// The independent check of the module doc at the given values: the largest value over all
/// constraints, the largest rounding level, and the per-constraint lines.
pub fn check(p: &LmiProblem, v: &Values) -> Check {
    let mut checks = Vec::new();
    let ok_shapes = v.mats.len() == p.mat_vars.len()
        && v.scalars.len() == p.scalar_vars.len()
        && v.mats.iter().zip(&p.mat_vars).all(|(m, i)| m.shape() == (i.rows, i.cols));
    if !ok_shapes || p.validate().is_err() {
        return (f64::NAN, f64::NAN, checks);
    }
    for lmi in &p.lmis {
        if lmi.dim() == 0 {
            continue;
        }
        // Every term evaluated once: into M(x) and into the sum of the terms' norms (the
        // rounding level below), in the blocks' order.
        let mut sum_norms = 0.0;
        let m = lmi.assemble(&mut |t| {
            let e = t.eval(v);
            sum_norms += e.norm();
            Some(e)
        });
        checks.push(ConstraintCheck {
            name: lmi.name.clone(),
            kind: "lmi_negative_definite".into(),
            max_eig: if m.iter().all(|x| x.is_finite()) { max_sym_eig(&m) } else { f64::NAN },
            rounding: rounding_level(lmi.dim(), sum_norms),
        });
    }
    for (info, m) in p.mat_vars.iter().zip(&v.mats) {
        if info.kind == MatKind::SymmetricPositive && info.rows > 0 {
            checks.push(ConstraintCheck {
                name: info.name.clone(),
                kind: "matrix_positive_definite".into(),
                max_eig: if m.iter().all(|x| x.is_finite()) { -min_sym_eig(m) } else { f64::NAN },
                rounding: rounding_level(info.rows, m.norm()),
            });
        }
    }
    for (info, &x) in p.scalar_vars.iter().zip(&v.scalars) {
        if info.kind == ScalarKind::Positive {
            checks.push(ConstraintCheck {
                name: info.name.clone(),
                kind: "scalar_positive".into(),
                max_eig: -x,
                rounding: rounding_level(1, x.abs()),
            });
        }
    }
    // NaN anywhere poisons the maximum (f64::max would silently drop it).
    if checks.is_empty() || checks.iter().any(|c| c.max_eig.is_nan() || c.rounding.is_nan()) {
        return (f64::NAN, f64::NAN, checks);
    }
    let max = checks.iter().map(|c| c.max_eig).fold(f64::NEG_INFINITY, f64::max);
    let rounding = checks.iter().map(|c| c.rounding).fold(0.0, f64::max);
    (max, rounding, checks)
}

/// Combine a [`Solution`] with the independent check into an [`LmiResult`].
pub fn certify(criterion: &str, p: &LmiProblem, sol: Solution, settings: &LmiSettings) -> LmiResult {
    let margin_tol = settings.margin_tol * sol.data_scale;
    let ran = !matches!(sol.status, LmiStatus::InvalidInput | LmiStatus::SetupError);
    // The check of `p` at the returned values (made by `solve` already for a candidate point:
    // the same function on the same problem and values).
    let (max_eig, rounding, checks) = match sol.checked {
        _ if !(ran && sol.values.all_finite()) => (f64::NAN, f64::NAN, Vec::new()),
        Some(c) => c,
        None => check(p, &sol.values),
    };
    let mut notes = sol.notes;
    let solved = sol.status == LmiStatus::Solved;
    let solver_claims = solved && sol.margin > margin_tol;
    // Every constraint below minus its own rounding level (false for NaN).
    let check_passes = !checks.is_empty() && checks.iter().all(|c| c.max_eig < -c.rounding);
    // The returned point certifies the LMIs by more than the tolerance on its own (measured
    // on the equilibrated problem, in the units of t*): a proof, whatever the solver's status.
    let check_certifies = ran && check_passes && sol.scaled_max_eig < -margin_tol;
    let (feasible, agrees) = if solver_claims {
        // Solved with t* > tol: feasible iff the independent check confirms it.
        (check_passes.then_some(true), check_passes)
    } else if solved {
        // Solved with t* ≤ tol: infeasible, unless the point contradicts the solver.
        (if check_certifies { None } else { Some(false) }, !check_certifies)
    } else if check_certifies {
        // Stopped early or at reduced accuracy, but the point is an independent certificate.
        (Some(true), true)
    } else {
        (None, true)
    };
    let decided = feasible.is_some();
    if solver_claims && !check_passes {
        notes.push(format!(
            "solver reports t* = {:.3e} > tol = {:.3e}, but the independent check gives max eigenvalue {:.3e} (rounding level {:.1e}): undecided, not feasible",
            sol.margin, margin_tol, max_eig, rounding
        ));
    } else if solved && !solver_claims && check_certifies {
        notes.push(format!(
            "the returned point passes the independent check (max eigenvalue {:.3e}) although the solver reports t* = {:.3e} ≤ tol: undecided",
            max_eig, sol.margin
        ));
    } else if sol.status == LmiStatus::FeasiblePoint && check_certifies {
        notes.push(format!(
            "the returned point is certified by the independent check (max eigenvalue {:.3e}, {:.3e} on the equilibrated problem): feasible",
            max_eig, sol.scaled_max_eig
        ));
    } else if ran && !solved && check_certifies {
        notes.push(format!(
            "solver status {}, but the returned point is certified by the independent check (max eigenvalue {:.3e}, {:.3e} on the equilibrated problem): feasible",
            sol.status, max_eig, sol.scaled_max_eig
        ));
    } else if ran && !solved {
        notes.push(format!("solver status {}: undecided (neither feasible nor infeasible)", sol.status));
    }
    let mut variables = BTreeMap::new();
    if ran {
        for (info, m) in p.mat_vars.iter().zip(&sol.values.mats) {
            variables.insert(info.name.clone(), VarValue::Matrix(m.clone()));
        }
        for (info, &x) in p.scalar_vars.iter().zip(&sol.values.scalars) {
            variables.insert(info.name.clone(), VarValue::Scalar(x));
        }
    }
    LmiResult {
        criterion: criterion.to_string(),
        status: sol.status,
        feasible,
        decided,
        margin: sol.margin,
        margin_tol,
        certificate_max_eig: max_eig,
        certificate_rounding: rounding,
        certificate_agrees: agrees,
        checks,
        variables,
        iterations: sol.iterations,
        solve_ms: sol.solve_ms,
        notes,
        params: BTreeMap::new(),
        solver: ran.then_some(sol.solver),
        source: SourceProblem(ran.then(|| Arc::new(p.clone()))),
    }
}

/// Solve and certify in one call.
pub fn solve_and_certify(criterion: &str, p: &LmiProblem, settings: &LmiSettings) -> LmiResult {
    let sol = solve(p, settings);
    certify(criterion, p, sol, settings)
}

#[cfg(test)]
mod tests {
    use super::super::model::lyapunov;
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn check_rebuilds_from_values() {
        let p = lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]);
        let mut v = Values::zeros(&p);
        v.mats[0] = dmatrix![1.0, 0.0; 0.0, 0.5];
        let (m, rounding, checks) = check(&p, &v);
        // AᵀP + PA = diag(−2, −2); −λmin(P) = −0.5 → max = −0.5.
        assert!((m + 0.5).abs() < 1e-12);
        assert_eq!(checks.len(), 2);
        assert!((checks[0].max_eig + 2.0).abs() < 1e-12);
        // Rounding of the LMI: 8ε·2·(‖PA‖_F + ‖AᵀP‖_F) = 16ε·2·√2 (PA = diag(−1, −1)).
        let expect = 8.0 * f64::EPSILON * 2.0 * 2.0 * 2f64.sqrt();
        assert!((checks[0].rounding - expect).abs() < 1e-12 * expect, "{}", checks[0].rounding);
        assert!(rounding >= checks[0].rounding);
    }

    #[test]
    fn disagreement_is_never_feasible() {
        let p = lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]);
        // A forged solution claiming a margin with values that fail the check.
        let mut v = Values::zeros(&p);
        v.mats[0] = dmatrix![1.0, 0.0; 0.0, -1.0];
        let sol = Solution {
            status: LmiStatus::Solved,
            margin: 0.5,
            values: v,
            iterations: 1,
            solve_ms: 0.0,
            data_scale: 1.0,
            scaled_max_eig: -0.5,
            notes: vec![],
            solver: crate::lmi::LmiSolver::Ipm,
            checked: None,
        };
        let r = certify("t", &p, sol, &LmiSettings::default());
        assert_eq!(r.feasible, None, "a disagreement is undecided");
        assert!(!r.decided);
        assert!(!r.certificate_agrees);
        assert!(r.certificate_max_eig > 0.0);
        assert!(r.notes.iter().any(|n| n.contains("independent check")));
    }

    #[test]
    fn result_round_trips_through_json_with_nan() {
        let r = LmiResult::invalid("x", "bad");
        let s = serde_json::to_string(&r).unwrap_or_default();
        assert!(s.contains("\"status\":\"invalid_input\""), "{s}");
        let back: LmiResult = serde_json::from_str(&s).expect("deserialises");
        assert!(back.margin.is_nan());
        assert!(s.contains("\"feasible\":null"), "invalid input is no decision: {s}");
        let p = lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]);
        let r = solve_and_certify("lyap", &p, &LmiSettings::default());
        assert!(r.is_feasible(), "{r:?}");
        let s = serde_json::to_string(&r).unwrap_or_default();
        assert!(s.contains("\"feasible\":true"), "{s}");
        assert!(s.contains("\"P\":[["), "{s}");
        let back: LmiResult = serde_json::from_str(&s).expect("deserialises");
        assert_eq!(back.variables.len(), 1);
        assert!(back.variables["P"].as_matrix().is_some());
    }

    /// A solve stopped by its iteration limit is undecided, never infeasible — on a problem
    /// that is feasible (A Hurwitz), and on one that is not (A unstable).
    #[test]
    fn a_solve_stopped_by_a_limit_is_undecided() {
        let one_iter = LmiSettings::builder().max_iter(1).build();
        // A unstable: no point can pass the check, and one iteration decides nothing.
        let r = solve_and_certify("lyap", &lyapunov(dmatrix![0.5, 1.0; 0.0, -1.0]), &one_iter);
        assert_eq!(r.status, LmiStatus::MaxIterations, "{r:?}");
        assert_eq!(r.feasible, None);
        assert!(!r.decided);
        let s = serde_json::to_string(&r).unwrap_or_default();
        assert!(s.contains("\"feasible\":null") && s.contains("\"decided\":false"), "{s}");
        // A Hurwitz: stopped early it is undecided, or feasible if the iterate already passes
        // the independent check — never infeasible.
        let r = solve_and_certify("lyap", &lyapunov(dmatrix![-1.0, 3.0; 0.0, -2.0]), &one_iter);
        assert_eq!(r.status, LmiStatus::MaxIterations, "{r:?}");
        assert_ne!(r.feasible, Some(false), "{r:?}");
        if r.feasible == Some(true) {
            assert!(r.checks.iter().all(|c| c.max_eig < -c.rounding), "{r:?}");
        }
    }
}
