//! Strict LMIs as a conic program, solved with clarabel (SPEC §7).
//!
//! **Margin maximisation.** A strict problem `Mₖ(x) ≺ 0` for every LMI, `P ≻ 0` for every
//! positive-definite matrix variable and `x > 0` for every positive scalar is solved as
//!
//! ```text
//!   maximise t   subject to   Mₖ(x) ⪯ −t I          for every LMI k,
//!                             P ⪰ t I,  P ⪯ I        for every positive-definite P,
//!                             x ≥ t,    x ≤ x̄        for every positive scalar,
//!                             |Xᵢⱼ| ≤ x̄_free, |x| ≤ x̄_free   for free entries and scalars,
//!                             t ≤ 1.
//! ```
//!
//! The upper bounds remove the scale invariance of a homogeneous LMI (otherwise t* = +∞
//! whenever t* > 0); `t ≤ 1` keeps the program bounded in every case. The strict problem is
//! feasible iff t* > 0; the studio calls it feasible when t* exceeds
//! [`LmiSettings::margin_tol`] × the typical data size ([`LmiProblem::typical_scale`]) of the
//! problem solved *and* the independent check of [`super::certificate`] passes.
//!
//! **Scaled before solving, every time.** The program above is not posed on the user's data
//! but on its equilibration ([`super::scaling`]): every variable is a positive multiple of a
//! scaled one and every LMI is replaced by a block-diagonal congruence of itself, chosen so
//! that the terms clarabel sees are O(1). Strict feasibility is unchanged, and a change of
//! the model's units leaves the scaled problem — hence t* and the verdict — unchanged up to
//! rounding. The bounds `P ⪯ I`, `x ≤ x̄`, `|Xᵢⱼ| ≤ x̄_free` and the margin t therefore live in
//! the scaled units: t* is a *relative* margin, and `margin_tol` is compared with it times the
//! scaled problem's typical data size ([`LmiProblem::typical_scale`], ≈ 1). The solution is mapped back to the original variables
//! before it is reported and checked.
//!
//! **Cone mapping.** clarabel solves `min ½xᵀPx + qᵀx s.t. Ax + s = b, s ∈ K`. Decision vector
//! `[unknowns of every matrix variable (see MatVarInfo::basis), scalars, t]`, `q = −e_t`,
//! `P = 0`. An LMI of dimension N becomes a `PSDTriangleConeT(N)` block of rows with
//! `s = svec(−M(x) − tI)`: `b = svec(−M₀)`, column of unknown k = `svec(Mₖ)` (its linear
//! coefficient matrix, assembled through [`super::model::BlockLmi::assemble`]), column of t =
//! `svec(I)`. `P ⪰ tI` and `I − P ⪰ 0` are two more PSD blocks; the scalar bounds and
//! `t ≤ 1` are one `NonnegativeConeT`. The vectorisation is [`super::svec`].
//!
//! **Outcomes are data.** Every solver outcome — including invalid input, a setup error or a
//! panic inside the solver — is a [`Solution`] with an [`LmiStatus`], never an `Err` or a
//! panic. `AlmostSolved` (reduced accuracy) is kept distinct from `Solved`.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, PSDTriangleConeT, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::certificate::VarValue;
use super::model::{LmiProblem, MatKind, ScalarKind, Term, Values};
use super::scaling::Scaling;
use super::svec::svec;

/// Outcome of a solve, in clarabel's vocabulary plus the studio's own failure modes.
/// Serialised as a snake_case string (`"solved"`, `"almost_solved"`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LmiStatus {
    /// Solved to full accuracy.
    Solved,
    /// Solved to reduced accuracy — **not** `Solved`.
    AlmostSolved,
    /// Primal infeasible (cannot happen for the margin program unless numerics fail).
    PrimalInfeasible,
    /// Dual infeasible.
    DualInfeasible,
    /// Primal infeasible, reduced accuracy.
    AlmostPrimalInfeasible,
    /// Dual infeasible, reduced accuracy.
    AlmostDualInfeasible,
    /// Iteration limit reached.
    MaxIterations,
    /// Time limit reached.
    MaxTime,
    /// Numerical error in the solver.
    NumericalError,
    /// The solver stopped for lack of progress.
    InsufficientProgress,
    /// Terminated by a callback.
    CallbackTerminated,
    /// Stopped on request ([`LmiSettings::stop_when_certified`]) once the iterate was a
    /// strictly feasible point with a margin well above the tolerance: feasible when the
    /// independent check confirms it, its margin a lower bound on t*, not the optimum.
    FeasiblePoint,
    /// The solver did not run.
    Unsolved,
    /// The input (data, model or settings) was rejected before solving; see the notes.
    InvalidInput,
    /// clarabel rejected the problem data at setup; see the notes.
    SetupError,
}

impl LmiStatus {
    /// The snake_case name, as serialised.
    pub fn as_str(&self) -> &'static str {
        match self {
            LmiStatus::Solved => "solved",
            LmiStatus::AlmostSolved => "almost_solved",
            LmiStatus::PrimalInfeasible => "primal_infeasible",
            LmiStatus::DualInfeasible => "dual_infeasible",
            LmiStatus::AlmostPrimalInfeasible => "almost_primal_infeasible",
            LmiStatus::AlmostDualInfeasible => "almost_dual_infeasible",
            LmiStatus::MaxIterations => "max_iterations",
            LmiStatus::MaxTime => "max_time",
            LmiStatus::NumericalError => "numerical_error",
            LmiStatus::InsufficientProgress => "insufficient_progress",
            LmiStatus::CallbackTerminated => "callback_terminated",
            LmiStatus::FeasiblePoint => "feasible_point",
            LmiStatus::Unsolved => "unsolved",
            LmiStatus::InvalidInput => "invalid_input",
            LmiStatus::SetupError => "setup_error",
        }
    }

    fn from_clarabel(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Unsolved => LmiStatus::Unsolved,
            SolverStatus::Solved => LmiStatus::Solved,
            SolverStatus::PrimalInfeasible => LmiStatus::PrimalInfeasible,
            SolverStatus::DualInfeasible => LmiStatus::DualInfeasible,
            SolverStatus::AlmostSolved => LmiStatus::AlmostSolved,
            SolverStatus::AlmostPrimalInfeasible => LmiStatus::AlmostPrimalInfeasible,
            SolverStatus::AlmostDualInfeasible => LmiStatus::AlmostDualInfeasible,
            SolverStatus::MaxIterations => LmiStatus::MaxIterations,
            SolverStatus::MaxTime => LmiStatus::MaxTime,
            SolverStatus::NumericalError => LmiStatus::NumericalError,
            SolverStatus::InsufficientProgress => LmiStatus::InsufficientProgress,
            SolverStatus::CallbackTerminated => LmiStatus::CallbackTerminated,
        }
    }
}

impl std::fmt::Display for LmiStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<&str> for LmiStatus {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// The sparse LDLᵀ factorisation clarabel uses for its KKT systems (its
/// `direct_solve_method`). Serialised as `"faer"` / `"qdldl"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KktSolver {
    /// faer's supernodal LDLᵀ (clarabel's `faer-sparse` feature; pure Rust).
    #[default]
    Faer,
    /// QDLDL, clarabel's default: a simplicial LDLᵀ.
    Qdldl,
}

impl KktSolver {
    /// clarabel's name of the method.
    pub fn as_str(&self) -> &'static str {
        match self {
            KktSolver::Faer => "faer",
            KktSolver::Qdldl => "qdldl",
        }
    }
}

/// Which solver runs the margin program. Serialised as `"ipm"` / `"clarabel"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LmiSolver {
    /// The studio's primal–dual interior-point method on the Schur complement of the LMI
    /// structure ([`super::ipm`]); falls back to clarabel when it stops on a numerical
    /// failure or for lack of progress (the result's notes say so).
    #[default]
    Ipm,
    /// clarabel on the conic form of the module doc (with [`LmiSettings::kkt_solver`]).
    Clarabel,
}

impl LmiSolver {
    /// The serialised name.
    pub fn as_str(&self) -> &'static str {
        match self {
            LmiSolver::Ipm => "ipm",
            LmiSolver::Clarabel => "clarabel",
        }
    }
}

/// Settings of the LMI layer. Construct with [`LmiSettings::default`] or
/// [`LmiSettings::builder`]; every field has a documented default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LmiSettings {
    /// Feasibility tolerance on the relative margin t* of the equilibrated problem: feasible
    /// needs t* > `margin_tol` · [`LmiProblem::typical_scale`] of that problem (≈ 1). Default
    /// `1e-8`, the order of clarabel's own gap/feasibility accuracy
    /// ([`LmiSettings::solver_tol`]): a smaller margin is not distinguishable from zero by
    /// the solver. (On the delay benchmark of [`super::delay_dependent`] the margin 3·10⁻⁷
    /// at h = 6.055, 0.06 % below the Wirtinger boundary, is the same to 4 digits at solver
    /// tolerances 1e-8 and 1e-10; the independent check guards the rest.)
    pub margin_tol: f64,
    /// Upper bound x̄ on every positive scalar variable (normalisation). Default `1e3`.
    pub scalar_bound: f64,
    /// Bound on |entry| of free matrix variables and |x| of free scalars. Default `1e3`.
    pub free_bound: f64,
    /// clarabel iteration limit. Default `200`.
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub max_iter: u32,
    /// clarabel time limit per solve, seconds (`f64::INFINITY` = none). Default `30`.
    #[serde(alias = "time_limit_s")]
    pub time_limit_secs: f64,
    /// clarabel's gap and feasibility tolerances (tol_gap_abs, tol_gap_rel, tol_feas).
    /// Default `1e-8` (clarabel's own default).
    pub solver_tol: f64,
    /// clarabel's console output. Default **`false`** (clarabel itself defaults to true and
    /// would print to stdout).
    pub verbose: bool,
    /// Lower end of the log grid for the φ2d search of (37), relative to the data's time
    /// scale (see [`super::sliding`]). Default `1e-3`.
    pub phi2d_min: f64,
    /// Upper end of the log grid for the φ2d search of (37), relative to the data's time
    /// scale. Default `1e3`.
    pub phi2d_max: f64,
    /// Points of the log grid for φ2d. Default `25`.
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub phi2d_grid_points: usize,
    /// clarabel's sparse LDLᵀ factorisation of the KKT system. Default
    /// [`KktSolver::Faer`] (supernodal, pure Rust; 2–7× faster than qdldl on the observer LMI
    /// with r ≥ 16, `cargo bench --bench lmi`); [`KktSolver::Qdldl`] is clarabel's own default.
    pub kkt_solver: KktSolver,
    /// Threads faer may use inside one factorisation (clarabel's `max_threads`; 0 = as many
    /// as rayon has). Default `1`: the studio's searches already solve independent LMIs on
    /// every core, and below r ≈ 16 a parallel factorisation of these KKT systems spends more
    /// on synchronisation than it saves (`cargo bench --bench lmi`).
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub kkt_threads: u32,
    /// Golden-section iterations refining log φ2d around the best grid point. Default `12`.
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub phi2d_refine_iters: usize,
    /// The solver of the margin program. Default [`LmiSolver::Ipm`] (5–10× faster than
    /// clarabel on the studio's LMIs, `cargo bench --bench lmi`); [`LmiSolver::Clarabel`]
    /// solves the same program with clarabel.
    pub solver: LmiSolver,
    /// Stop the interior-point method as soon as its iterate attains a margin t above ten
    /// times the feasibility tolerance: the point then already proves feasibility (checked
    /// independently, as every point), with status [`LmiStatus::FeasiblePoint`] and a margin
    /// that is a lower bound on t*. An iterate that never gets there runs to the end as
    /// usual, so infeasible and undecided verdicts are unchanged. The interval searches
    /// ([`super::intervals`]) set it for the delays they only need decided and solve every
    /// reported result to optimality. Default `false`; clarabel ignores it (but not
    /// [`LmiSettings::candidate`], which is tried before either solver).
    pub stop_when_certified: bool,
    /// A point to try before iterating, used only with [`LmiSettings::stop_when_certified`]:
    /// the decision variables, by name, of a solve of a *neighbouring* problem (another delay
    /// of an interval search, [`super::intervals`]). When those values satisfy every
    /// constraint of this problem by more than the early-stop threshold on the equilibrated
    /// problem and below every rounding level on the original one — the independent check
    /// of any point ([`super::certificate::check`]) — [`solve`] returns them, whichever
    /// [`LmiSettings::solver`] is set, without an iteration:
    /// status [`LmiStatus::FeasiblePoint`], `iterations = 0`, and as margin the point's own
    /// (−λmax on the equilibrated problem, not a bound on t*: the point is not optimised).
    /// Otherwise (missing or misshapen variables, a failed check) the solve runs as without
    /// it, so it changes no verdict but "feasible", and that only by a proof. Never part of a
    /// request (not serialised). Default `None`.
    #[serde(skip)]
    pub candidate: Option<Arc<Candidate>>,
}

/// The decision variables of a result, by name ([`LmiSettings::candidate`]).
pub type Candidate = BTreeMap<String, VarValue>;

impl Default for LmiSettings {
    fn default() -> Self {
        Self {
            margin_tol: 1e-8,
            scalar_bound: 1e3,
            free_bound: 1e3,
            max_iter: 200,
            time_limit_secs: 30.0,
            solver_tol: 1e-8,
            verbose: false,
            phi2d_min: 1e-3,
            phi2d_max: 1e3,
            phi2d_grid_points: 25,
            phi2d_refine_iters: 12,
            kkt_solver: KktSolver::Faer,
            kkt_threads: 1,
            solver: LmiSolver::Ipm,
            stop_when_certified: false,
            candidate: None,
        }
    }
}

impl LmiSettings {
    /// A builder starting from the defaults.
    pub fn builder() -> LmiSettingsBuilder {
        LmiSettingsBuilder { s: Self::default() }
    }

    /// Check the settings; the error names the offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let err = |name: &str, message: String| SettingsError { field: format!("settings.{name}"), message };
        for (name, v) in [
            ("margin_tol", self.margin_tol),
            ("scalar_bound", self.scalar_bound),
            ("free_bound", self.free_bound),
            ("solver_tol", self.solver_tol),
            ("phi2d_min", self.phi2d_min),
            ("phi2d_max", self.phi2d_max),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(name, format!("must be finite and > 0, got {v}")));
            }
        }
        if self.time_limit_secs.is_nan() || self.time_limit_secs <= 0.0 {
            return Err(err("time_limit_secs", format!("must be > 0, got {}", self.time_limit_secs)));
        }
        if self.max_iter == 0 {
            return Err(err("max_iter", "must be ≥ 1".into()));
        }
        if self.phi2d_min > self.phi2d_max {
            return Err(err("phi2d_min", "must be ≤ phi2d_max".into()));
        }
        if !(1..=1000).contains(&self.phi2d_grid_points) {
            return Err(err("phi2d_grid_points", format!("must be in 1..=1000, got {}", self.phi2d_grid_points)));
        }
        if self.kkt_threads > 256 {
            return Err(err("kkt_threads", format!("must be ≤ 256, got {}", self.kkt_threads)));
        }
        if self.phi2d_refine_iters > 200 {
            return Err(err("phi2d_refine_iters", format!("must be ≤ 200, got {}", self.phi2d_refine_iters)));
        }
        Ok(())
    }
}

/// Invalid [`LmiSettings`]: which member (`settings.…`) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {message}")]
pub struct SettingsError {
    /// JSON path of the member, e.g. `settings.margin_tol`.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

/// Builder for [`LmiSettings`] (starts from the defaults).
#[derive(Debug, Clone)]
pub struct LmiSettingsBuilder {
    s: LmiSettings,
}

macro_rules! setter {
    ($name:ident, $t:ty) => {
        #[doc = concat!("Set `", stringify!($name), "` (see [`LmiSettings`]).")]
        pub fn $name(mut self, v: $t) -> Self {
            self.s.$name = v;
            self
        }
    };
}

impl LmiSettingsBuilder {
    setter!(margin_tol, f64);
    setter!(scalar_bound, f64);
    setter!(free_bound, f64);
    setter!(max_iter, u32);
    setter!(time_limit_secs, f64);
    setter!(solver_tol, f64);
    setter!(verbose, bool);
    setter!(phi2d_min, f64);
    setter!(phi2d_max, f64);
    setter!(phi2d_grid_points, usize);
    setter!(phi2d_refine_iters, usize);
    setter!(kkt_solver, KktSolver);
    setter!(kkt_threads, u32);
    setter!(solver, LmiSolver);
    setter!(stop_when_certified, bool);

    /// The settings (validated when used: invalid settings give `invalid_input`).
    pub fn build(self) -> LmiSettings {
        self.s
    }
}

/// What the solver returned, before the independent check.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Outcome.
    pub status: LmiStatus,
    /// t* (NaN if the solver did not run).
    pub margin: f64,
    /// Decision variables (zeros if the solver did not run).
    pub values: Values,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Solve time, milliseconds (clarabel's own timer).
    pub solve_ms: f64,
    /// Typical data size ([`LmiProblem::typical_scale`]) of the problem clarabel solved (the
    /// equilibrated one, so ≈ 1): the margin tolerance is relative to it.
    pub data_scale: f64,
    /// Largest eigenvalue of the independent check evaluated on the equilibrated problem at
    /// the solver's point (same units as `margin`; NaN if the solver did not run).
    pub scaled_max_eig: f64,
    /// Notes (why the input was rejected, solver errors).
    pub notes: Vec<String>,
    /// The solver that produced this solution.
    pub solver: LmiSolver,
    /// The independent check of the *original* problem at `values`
    /// ([`super::certificate::check`]), when it was already made here (a candidate point is
    /// accepted only after it): [`super::certify`] then reads it instead of making it again.
    pub(crate) checked: Option<super::certificate::Check>,
}

impl Solution {
    pub(crate) fn failed(p: &LmiProblem, status: LmiStatus, note: String) -> Self {
        Self {
            status,
            margin: f64::NAN,
            values: Values::zeros(p),
            iterations: 0,
            solve_ms: 0.0,
            data_scale: 1.0,
            scaled_max_eig: f64::NAN,
            notes: vec![note],
            solver: LmiSolver::Ipm,
            checked: None,
        }
    }
}

/// Column offsets of the decision vector.
struct Layout {
    mat_off: Vec<usize>,
    scalar_off: usize,
    t: usize,
    n: usize,
}

impl Layout {
    fn new(p: &LmiProblem) -> Self {
        let mut mat_off = Vec::with_capacity(p.mat_vars.len());
        let mut acc = 0;
        for v in &p.mat_vars {
            mat_off.push(acc);
            acc += v.n_unknowns();
        }
        let scalar_off = acc;
        let t = scalar_off + p.scalar_vars.len();
        Self { mat_off, scalar_off, t, n: t + 1 }
    }
}

/// Triplet accumulator for A with its right-hand side b.
#[derive(Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    fn push(&mut self, row: usize, col: usize, v: f64) {
        if v != 0.0 {
            self.i.push(row);
            self.j.push(col);
            self.v.push(v);
        }
    }
}

/// Append a PSD block s = svec(C − Σ xₖ Gₖ) given b-part svec(C) and columns (col, svec(Gₖ)).
fn push_psd(
    rows: &mut Rows,
    cones: &mut Vec<SupportedConeT<f64>>,
    dim: usize,
    c: &DMatrix<f64>,
    cols: &[(usize, nalgebra::DVector<f64>)],
) {
    let base = rows.b.len();
    rows.b.extend(svec(c).iter());
    for (col, g) in cols {
        for (r, &val) in g.iter().enumerate() {
            rows.push(base + r, *col, val);
        }
    }
    cones.push(PSDTriangleConeT(dim));
}

/// `L E R` for the basis matrix E of unknown (i, j) (see `MatVarInfo::basis`) as outer
/// products: `L[:,i] R[j,:]` (+ `L[:,j] R[i,:]` for a symmetric variable, i ≠ j); `L Eᵀ R`
/// when `transposed`.
fn basis_product(
    left: &DMatrix<f64>,
    right: &DMatrix<f64>,
    i: usize,
    j: usize,
    sym: bool,
    transposed: bool,
) -> DMatrix<f64> {
    let (i, j) = if transposed { (j, i) } else { (i, j) };
    let mut m = left.column(i) * right.row(j);
    if sym && i != j {
        m += left.column(j) * right.row(i);
    }
    m
}

/// Solve the margin program of the module doc on the equilibrated problem and map the
/// solution back to `p`'s variables. Never panics; every outcome is data.
pub fn solve(p: &LmiProblem, settings: &LmiSettings) -> Solution {
    if let Err(e) = settings.validate() {
        return Solution::failed(p, LmiStatus::InvalidInput, e.to_string());
    }
    if let Err(e) = p.validate() {
        return Solution::failed(p, LmiStatus::InvalidInput, format!("model: {e}"));
    }
    let scaling = Scaling::equilibrate(p);
    let scaled = scaling.apply(p);
    if settings.stop_when_certified {
        if let Some(sol) =
            settings.candidate.as_deref().and_then(|c| candidate_point(p, &scaling, &scaled, c, settings))
        {
            return sol;
        }
    }
    let mut sol = match settings.solver {
        LmiSolver::Clarabel => solve_margin_program(&scaled, settings),
        LmiSolver::Ipm => {
            let mut ipm = super::ipm::solve_margin_program(&scaled, settings);
            if matches!(
                ipm.status,
                LmiStatus::NumericalError | LmiStatus::InsufficientProgress | LmiStatus::AlmostSolved
            ) {
                let why = format!("the interior-point method stopped ({}: {})", ipm.status, ipm.notes.join("; "));
                let mut c = solve_margin_program(&scaled, settings);
                if c.status == LmiStatus::Solved {
                    c.notes.insert(0, format!("{why}; solved with clarabel instead"));
                    c
                } else {
                    ipm.notes = vec![format!("{why}; clarabel did not solve it either ({})", c.status)];
                    ipm
                }
            } else {
                ipm
            }
        }
    };
    if sol.values.all_finite() {
        sol.scaled_max_eig = super::certificate::check(&scaled, &sol.values).0;
    }
    sol.values = scaling.unscale(&sol.values);
    sol
}

/// The candidate of [`LmiSettings::candidate`] as a solution of `p`, when it certifies the
/// equilibrated problem `scaled` by more than the early-stop threshold of the
/// interior-point method (10 × `margin_tol` × its typical data size); `None` when a variable
/// is missing or misshapen, a value is not finite, or the check fails.
fn candidate_point(
    p: &LmiProblem,
    scaling: &Scaling,
    scaled: &LmiProblem,
    c: &Candidate,
    settings: &LmiSettings,
) -> Option<Solution> {
    let started = std::time::Instant::now();
    let mats = p
        .mat_vars
        .iter()
        .map(|info| c.get(&info.name)?.as_matrix().filter(|m| m.shape() == (info.rows, info.cols)).cloned())
        .collect::<Option<Vec<_>>>()?;
    let scalars = p.scalar_vars.iter().map(|info| c.get(&info.name)?.as_scalar()).collect::<Option<Vec<_>>>()?;
    let values = Values { mats, scalars };
    if !values.all_finite() {
        return None;
    }
    // X̂_v = X_v / c_v: the candidate in the equilibrated problem's variables.
    let hat = Values {
        mats: values.mats.iter().zip(&scaling.mat).map(|(m, c)| m / *c).collect(),
        scalars: values.scalars.iter().zip(&scaling.scalar).map(|(x, c)| x / c).collect(),
    };
    let scaled_max_eig = super::certificate::check(scaled, &hat).0;
    let data_scale = scaled.typical_scale();
    if !(scaled_max_eig < -10.0 * settings.margin_tol * data_scale) {
        return None;
    }
    // The check of the original problem too (every constraint below minus its rounding
    // level, as `certify` requires): a candidate that fails it is solved instead.
    let checked = super::certificate::check(p, &values);
    if checked.2.is_empty() || !checked.2.iter().all(|c| c.max_eig < -c.rounding) {
        return None;
    }
    Some(Solution {
        status: LmiStatus::FeasiblePoint,
        margin: -scaled_max_eig,
        values,
        iterations: 0,
        solve_ms: started.elapsed().as_secs_f64() * 1e3,
        data_scale,
        scaled_max_eig,
        notes: vec![format!(
            "the candidate point (the variables of a neighbouring problem) satisfies this problem's constraints by {:.3e} on the equilibrated problem: no iterations",
            -scaled_max_eig
        )],
        solver: settings.solver,
        checked: Some(checked),
    })
}

/// The margin program of the module doc for `p` as given (validated by the caller), solved
/// by clarabel.
pub(crate) fn solve_margin_program(p: &LmiProblem, settings: &LmiSettings) -> Solution {
    let lay = Layout::new(p);
    let mut rows = Rows::default();
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();

    // LMIs: s = svec(−M₀ − Σ xₖ Mₖ − t I).
    for lmi in &p.lmis {
        let dim = lmi.dim();
        if dim == 0 {
            continue;
        }
        let m0 = lmi.constant_part();
        let mut cols = Vec::new();
        for (vid, info) in p.mat_vars.iter().enumerate() {
            if !lmi.uses_mat(vid) {
                continue;
            }
            let sym = info.kind != MatKind::Full;
            for k in 0..info.n_unknowns() {
                let (i, j) = info.unknown_position(k);
                let mk = lmi.assemble(&mut |t| match t {
                    Term::Var { var, left, right, transposed } if var.id == vid => {
                        Some(basis_product(left, right, i, j, sym, *transposed))
                    }
                    _ => None,
                });
                cols.push((lay.mat_off[vid] + k, svec(&mk)));
            }
        }
        for sid in 0..p.scalar_vars.len() {
            if !lmi.uses_scalar(sid) {
                continue;
            }
            cols.push((lay.scalar_off + sid, svec(&lmi.scalar_coeff(sid))));
        }
        cols.push((lay.t, svec(&DMatrix::identity(dim, dim))));
        push_psd(&mut rows, &mut cones, dim, &(-m0), &cols);
    }

    // Matrix variables: P − tI ⪰ 0 and I − P ⪰ 0 for positive-definite ones.
    let mut bounds: Vec<(usize, f64, f64)> = Vec::new(); // (col, coeff, rhs): coeff·x ≤ rhs
    for (vid, info) in p.mat_vars.iter().enumerate() {
        let off = lay.mat_off[vid];
        match info.kind {
            MatKind::SymmetricPositive if info.rows > 0 => {
                let k = info.rows;
                let ek: Vec<_> = (0..info.n_unknowns()).map(|u| (off + u, svec(&info.basis(u)))).collect();
                let neg: Vec<_> =
                    ek.iter().map(|(c, g)| (*c, -g)).chain([(lay.t, svec(&DMatrix::identity(k, k)))]).collect();
                push_psd(&mut rows, &mut cones, k, &DMatrix::zeros(k, k), &neg);
                push_psd(&mut rows, &mut cones, k, &DMatrix::identity(k, k), &ek);
            }
            MatKind::SymmetricPositive => {}
            MatKind::Symmetric | MatKind::Full => {
                for u in 0..info.n_unknowns() {
                    bounds.push((off + u, 1.0, settings.free_bound));
                    bounds.push((off + u, -1.0, settings.free_bound));
                }
            }
        }
    }
    // Scalars and t; nonnegative rows s = rhs − coeff·x (plus +t for x ≥ t).
    let nn_base = rows.b.len();
    let mut nn = 0;
    for (sid, info) in p.scalar_vars.iter().enumerate() {
        let col = lay.scalar_off + sid;
        match info.kind {
            ScalarKind::Positive => {
                // s = x − t ≥ 0: b = 0, A(x) = −1, A(t) = +1.
                rows.b.push(0.0);
                rows.push(nn_base + nn, col, -1.0);
                rows.push(nn_base + nn, lay.t, 1.0);
                nn += 1;
                bounds.push((col, 1.0, settings.scalar_bound));
            }
            ScalarKind::Free => {
                bounds.push((col, 1.0, settings.free_bound));
                bounds.push((col, -1.0, settings.free_bound));
            }
        }
    }
    bounds.push((lay.t, 1.0, 1.0));
    for (col, coeff, rhs) in bounds {
        rows.b.push(rhs);
        rows.push(nn_base + nn, col, coeff);
        nn += 1;
    }
    cones.push(NonnegativeConeT(nn));

    let m = rows.b.len();
    let a = CscMatrix::new_from_triplets(m, lay.n, rows.i, rows.j, rows.v);
    let pm = CscMatrix::<f64>::zeros((lay.n, lay.n));
    let mut q = vec![0.0; lay.n];
    q[lay.t] = -1.0;

    let built = DefaultSettingsBuilder::default()
        .verbose(settings.verbose)
        .max_iter(settings.max_iter)
        .time_limit(settings.time_limit_secs)
        .tol_gap_abs(settings.solver_tol)
        .tol_gap_rel(settings.solver_tol)
        .tol_feas(settings.solver_tol)
        .direct_solve_method(settings.kkt_solver.as_str().to_owned())
        .max_threads(settings.kkt_threads)
        .build();
    let csettings = match built {
        Ok(s) => s,
        Err(e) => return Solution::failed(p, LmiStatus::SetupError, format!("clarabel settings: {e}")),
    };

    let b = rows.b;
    let run = catch_unwind(AssertUnwindSafe(|| {
        let mut solver = DefaultSolver::new(&pm, &q, &a, &b, &cones, csettings).map_err(|e| format!("{e:?}"))?;
        solver.solve();
        let s = &solver.solution;
        Ok::<_, String>((s.status, s.x.clone(), s.iterations, s.solve_time))
    }));
    let (status, x, iterations, solve_time) = match run {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => return Solution::failed(p, LmiStatus::SetupError, format!("clarabel setup: {e}")),
        Err(_) => return Solution::failed(p, LmiStatus::NumericalError, "clarabel panicked during the solve".into()),
    };
    if x.len() != lay.n {
        return Solution::failed(
            p,
            LmiStatus::NumericalError,
            "clarabel returned a solution of the wrong length".into(),
        );
    }
    let mut values = Values::zeros(p);
    for (vid, info) in p.mat_vars.iter().enumerate() {
        let off = lay.mat_off[vid];
        values.mats[vid] = info.matrix_from_unknowns(&x[off..off + info.n_unknowns()]);
    }
    for sid in 0..p.scalar_vars.len() {
        values.scalars[sid] = x[lay.scalar_off + sid];
    }
    Solution {
        status: LmiStatus::from_clarabel(status),
        margin: x[lay.t],
        values,
        iterations,
        solve_ms: solve_time * 1e3,
        data_scale: p.typical_scale(),
        scaled_max_eig: f64::NAN,
        notes: Vec::new(),
        solver: LmiSolver::Clarabel,
        checked: None,
    }
}

#[cfg(test)]
mod tests {
    use super::super::model::{Affine, BlockLmi, lyapunov};
    use super::*;
    use nalgebra::dmatrix;

    /// The time limit reads under its name and under its former one (`time_limit_s`, part
    /// of the documented JSON before the `_secs` names).
    #[test]
    fn the_time_limit_keeps_its_former_json_name() {
        for json in [r#"{"time_limit_secs": 5}"#, r#"{"time_limit_s": 5}"#] {
            let s: LmiSettings = serde_json::from_str(json).unwrap();
            assert_eq!(s.time_limit_secs, 5.0, "{json}");
            assert_eq!(s.max_iter, 200, "the other members keep their defaults");
        }
    }

    /// Lyapunov: AᵀP + PA ≺ 0, P ≻ 0 with A = diag(−1, −2): t* is known in closed form.
    /// For P ⪯ I the margin of the margin program itself is min(λmin(P), λmin(−AᵀP − PA), 1)
    /// ≤ λmin(P) ≤ 1, attained at P = I (where −AᵀP − PA = diag(2, 4)): t* = 1, P* = I.
    #[test]
    fn lyapunov_margin_is_exact() {
        let p = lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]);
        let s = solve_margin_program(&p, &LmiSettings::default());
        assert_eq!(s.status, LmiStatus::Solved);
        assert!((s.margin - 1.0).abs() < 1e-6, "t* = {}", s.margin);
        assert!((s.values.mats[0].clone() - DMatrix::identity(2, 2)).norm() < 1e-4);
    }

    /// The same through [`solve`], which equilibrates first: the terms PA and AᵀP both have
    /// size ‖I‖_F‖A‖_F = √10, so the least-squares fit of 2 log d + log c = −log √10 (minimum
    /// norm: log c = r/5, log d = 2r/5) gives d²c = 1/√10 and the scaled LMI
    /// (AᵀP̂ + P̂A)/√10 ⪯ −tI, tI ⪯ P̂ ⪯ I. With P̂ = diag(p1, p2) its margin is
    /// min(p1, p2, 2p1/√10, 4p2/√10), best with p1 = 1: t* = 2/√10, attained for every
    /// p2 ∈ [1/2, 1]; the reported P = c·P̂ with c = 10^(−1/10).
    #[test]
    fn equilibrated_lyapunov_margin_is_exact() {
        let s = solve(&lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]), &LmiSettings::default());
        assert_eq!(s.status, LmiStatus::Solved);
        let t = 2.0 / 10f64.sqrt();
        assert!((s.margin - t).abs() < 1e-6, "t* = {}, expected {t}", s.margin);
        let c = 10f64.powf(-0.1);
        let pm = &s.values.mats[0];
        assert!((pm[(0, 0)] - c).abs() < 1e-4 && pm[(0, 1)].abs() < 1e-4, "{pm}");
        assert!(pm[(1, 1)] >= 0.5 * c - 1e-4 && pm[(1, 1)] <= c + 1e-4, "{pm}");
        // In milliseconds (A × 1000) the relative margin is the same.
        let ms = solve(&lyapunov(dmatrix![-1000.0, 0.0; 0.0, -2000.0]), &LmiSettings::default());
        assert!((ms.margin - t).abs() < 1e-6, "t* = {}", ms.margin);
    }

    /// An unstable A: AᵀP + PA ≺ 0 has no solution, t* = 0 (P = 0).
    #[test]
    fn unstable_lyapunov_has_zero_margin() {
        let p = lyapunov(dmatrix![0.5, 1.0; 0.0, -1.0]);
        let s = solve(&p, &LmiSettings::default());
        assert!(s.margin < 1e-7, "t* = {} ({})", s.margin, s.status);
    }

    #[test]
    fn invalid_settings_and_models_are_data() {
        let mut p = LmiProblem::new();
        let x = p.sym_pd("P", 1);
        let mut l = BlockLmi::new("l", vec![2]);
        l.add(0, 0, Affine::var(x));
        p.add_lmi(l);
        assert_eq!(solve(&p, &LmiSettings::default()).status, LmiStatus::InvalidInput);
        let bad = LmiSettings::builder().margin_tol(f64::NAN).build();
        assert_eq!(solve(&LmiProblem::new(), &bad).status, LmiStatus::InvalidInput);
        assert_eq!(solve(&LmiProblem::new(), &LmiSettings::default()).status, LmiStatus::InvalidInput);
    }

    #[test]
    fn basis_products_match_dense_products() {
        let l = dmatrix![1.0, 2.0; 3.0, 4.0; 5.0, 6.0];
        let r = dmatrix![1.0, -1.0, 0.5; 2.0, 0.0, 1.0];
        for (i, j) in [(0, 0), (0, 1), (1, 1)] {
            let mut e = DMatrix::zeros(2, 2);
            e[(i, j)] = 1.0;
            e[(j, i)] = 1.0;
            assert!((basis_product(&l, &r, i, j, true, false) - &l * &e * &r).norm() < 1e-14);
        }
        let mut e = DMatrix::zeros(2, 2);
        e[(0, 1)] = 1.0;
        assert!((basis_product(&l, &r, 0, 1, false, false) - &l * &e * &r).norm() < 1e-14);
        assert!((basis_product(&l, &r, 0, 1, false, true) - &l * e.transpose() * &r).norm() < 1e-14);
    }

    #[test]
    fn settings_defaults_and_partial_json() {
        let s: LmiSettings = serde_json::from_str("{\"max_iter\": 50}").expect("json");
        assert_eq!(s.max_iter, 50);
        assert!(!s.verbose);
        assert_eq!(s.margin_tol, LmiSettings::default().margin_tol);
        let b = LmiSettings::builder().max_iter(7).verbose(false).build();
        assert_eq!(b.max_iter, 7);
        assert!(b.validate().is_ok());
        assert!(LmiSettings::builder().phi2d_grid_points(0).build().validate().is_err());
    }

    #[test]
    fn status_serialises_snake_case() {
        assert_eq!(serde_json::to_string(&LmiStatus::AlmostSolved).ok().as_deref(), Some("\"almost_solved\""));
        assert!(LmiStatus::Solved == "solved");
        assert_ne!(LmiStatus::AlmostSolved, LmiStatus::Solved);
    }

    /// faer's supernodal and QDLDL's simplicial LDLᵀ solve the same KKT systems: on a seeded
    /// set of random observer LMIs (17) (r = 2…5, stable and unstable J, weak and strong Jd)
    /// the verdicts agree and the margins agree to 1e-6 relative (both are solved to
    /// clarabel's 1e-8 gap; the margin is an optimum, insensitive to first order).
    #[test]
    fn faer_and_qdldl_agree_on_seeded_random_lmis() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (faer, qdldl) = (
            LmiSettings::builder().solver(LmiSolver::Clarabel).kkt_solver(KktSolver::Faer).build(),
            LmiSettings::builder().solver(LmiSolver::Clarabel).kkt_solver(KktSolver::Qdldl).build(),
        );
        let mut feasible = 0;
        for case in 0..24 {
            let r = 2 + case % 4;
            let shift = if case % 3 == 0 { 0.3 } else { -1.5 };
            let j = DMatrix::from_fn(r, r, |i, k| rng.random_range(-1.0..1.0) + if i == k { shift } else { 0.0 });
            let jd = DMatrix::from_fn(r, r, |_, _| rng.random_range(-0.4..0.4));
            let a = crate::lmi::observer_lmi(&j, &jd, 0.0, &faer);
            let b = crate::lmi::observer_lmi(&j, &jd, 0.0, &qdldl);
            assert_eq!(a.feasible, b.feasible, "case {case}: {} vs {}", a.margin, b.margin);
            let rel = (a.margin - b.margin).abs() / a.margin.abs().max(b.margin.abs()).max(1e-3);
            assert!(rel <= 1e-6, "case {case}: margins {} (faer) vs {} (qdldl)", a.margin, b.margin);
            feasible += usize::from(a.is_feasible());
        }
        // Both kinds of verdict occur in the set.
        assert!((4..=20).contains(&feasible), "{feasible} of 24 feasible");
    }
}
