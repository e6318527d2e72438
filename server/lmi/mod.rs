//! # LMI certificates (SPEC §3, §6, §7)
//!
//! Strict linear matrix inequalities that certify the stability claims of the method, solved
//! with clarabel and checked independently. In the style of Clarabel.rs the layers are kept
//! apart:
//!
//! | layer | module | what |
//! |---|---|---|
//! | modelling | [`model`] | decision variables, affine terms, block LMIs — no solver |
//! | scaling | [`scaling`] | equilibration of variables and blocks before every solve, so verdicts do not depend on units |
//! | cone mapping | [`svec`], [`solve`] | margin program, `PSDTriangleConeT` vectorisation |
//! | solver | [`solve`] | clarabel call; every outcome is data ([`LmiStatus`]) |
//! | search | [`intervals`] | certified delay intervals of a criterion on [0, d_cap]: grid scan in parallel, both ends refined |
//! | check | [`certificate`] | rebuild every LMI from the returned values, eigenvalues in nalgebra; [`LmiResult`] |
//! | criteria | [`observer`], [`sliding`], [`delay_dependent`] | the paper's (17), (37) corrected, LK conditions, delay bounds |
//!
//! Criteria (all return an [`LmiResult`], never panic, never `Err`):
//!
//! * [`observer_lmi`] — observer error (13), LMI (17) corrected (SPEC §3);
//! * [`sliding_paper`] — Theorem 3, LMI (37) corrected, with the φ2d search (SPEC §6);
//! * [`sliding_lk_delay_independent`] — rigorous delay-independent LK (38) (SPEC §6);
//! * [`lk_delay_independent`] — its nominal version for x' = Ax + Ad x(t−d);
//! * [`delay_dependent`], [`jensen_constant`], [`jensen_rcc`], [`wirtinger_constant`] and the
//!   bisections [`max_delay_jensen`], [`max_delay_wirtinger`] (SPEC §7).
//!
//! A strict LMI is feasible when the margin t* of the equilibrated, normalised program (a
//! relative margin, the same in every unit system) exceeds the tolerance, the solver reports
//! `solved` (not `almost_solved`), and the independent check's largest eigenvalue is below
//! minus its rounding level (SPEC §7). A solve stopped by a limit, or whose check disagrees
//! with the solver, is **undecided** (`feasible: null`, `decided: false`), never infeasible.

pub mod certificate;
pub mod criteria;
pub mod delay_dependent;
pub mod intervals;
pub mod ipm;
pub mod model;
pub mod observer;
pub mod robust_delay;
pub mod scaling;
pub mod sliding;
pub mod solve;
pub mod svec;

pub use certificate::{ConstraintCheck, LmiResult, VarValue, certify, check, solve_and_certify};
pub use delay_dependent::{
    DelayBoundResult, DelayRate, delay_dependent, jensen_constant, jensen_rcc, jensen_rcc_time_varying_delay,
    max_delay_jensen, max_delay_jensen_pruned, max_delay_jensen_rcc, max_delay_wirtinger, max_delay_wirtinger_rcc,
    wirtinger_constant, wirtinger_rcc_time_varying_delay,
};
pub use intervals::{CertifiedIntervals, Claim, certified_intervals, certified_intervals_pruned};
pub use model::{Affine, BlockLmi, LmiProblem, MatKind, MatVar, ModelError, ScalarKind, ScalarVar, Term, Values};
pub use observer::{PAPER_17, lk_delay_independent, observer_lmi};
pub use robust_delay::{
    max_delay_robust_jensen_rcc, max_delay_robust_wirtinger_rcc, robust_jensen_rcc_time_varying_delay,
    robust_wirtinger_rcc_time_varying_delay,
};
pub use sliding::{PAPER_37, SlidingData, sliding_lk_delay_independent, sliding_paper};
pub use solve::{
    Candidate, KktSolver, LmiSettings, LmiSettingsBuilder, LmiSolver, LmiStatus, SettingsError, Solution, solve,
};
pub use svec::{smat, svec};
