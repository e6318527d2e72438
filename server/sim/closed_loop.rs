//! The delayed closed loop of SPEC §8: plant (1), reduced-order observer (12), the bound
//! dynamics η of (18)/(27) and the controller (22)/(32), integrated together by RK4.
//!
//! State s = [x (n); ẑ (q = n − m); η (1)]. With σ = F y = F C x and σ_d = F C x(t − d(t)):
//!
//! ```text
//! x' = (A + DΣE) x + (Ad + DdΣdEd) x_d + B (u + ζ)                         (1)
//! ẑ' = J ẑ + Jd ẑ_d + W^g A B σ + W^g Ad B σ_d                            (12)
//! η' = λ η + c0 + cσ ‖σ‖ + cσd ‖σ_d‖        (c's = 0 in Case 1)       (18)/(27)
//! u  = −k1 σ − (k2 (‖ẑ‖ + η) + k3 + k4 ‖σ_d‖) σ/(‖σ‖ + δ)               (22)/(32)
//! ```
//!
//! (σ/‖σ‖ := 0 at σ = 0 when δ = 0.) Each stage computes [σ; E x] = [FC; E] x and
//! [σ_d; Ed x_d] = [FC; Ed] x_d, the control, ζ and the Σ terms, then (12) and (1) block by
//! block with the matrices as the paper writes them (no zero blocks are multiplied). The
//! whole loop is monomorphised for common shapes ([`Dims`]). The control is evaluated at every RK4 stage, or, with a
//! sample period Ts, computed at the sample instants from the state there and held (the
//! observer and η stay continuous). Controller `none` sets u = 0; the observer and η still
//! run when a design exists, so e and η are reported for comparison.
//!
//! Each step point t_k = k·h is observed by [`super::metrics`] (reaching, ‖e‖/η,
//! Razumikhin ratios, ‖z‖, chattering) and possibly stored for the JSON traces and the Rerun
//! recording. No allocation happens inside the stepping loop: every buffer, trace vector and
//! random realisation is sized before the first step.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use serde::Serialize;

use super::history::{FixedLag, History, InitialFunction};
use super::integrator::{Rhs, Rk4, Stage};
use super::metrics::{AssumptionViolation, MetricsAcc, RunMetrics};
use super::request::{ControllerKind, SimulationSpec};
use super::scenario::{DelayProfile, DisturbanceKind, DisturbanceReal, Scenario, UncertaintyKind, UncertaintyReal};
use crate::bounds::EtaDynamics;
use crate::design::ControllerDesign;
use crate::gains::Case;
use crate::plant::Plant;
use crate::request::Constants;

/// y = M x for a (column-major) nalgebra matrix, without allocation.
#[inline]
pub fn matvec(m: &DMatrix<f64>, x: &[f64], y: &mut [f64]) {
    let (r, c) = m.shape();
    let data = m.as_slice();
    for (i, yi) in y[..r].iter_mut().enumerate() {
        let mut acc = 0.0;
        for (j, &xj) in x[..c].iter().enumerate() {
            acc += data[j * r + i] * xj;
        }
        *yi = acc;
    }
}

/// A small dense matrix stored row by row, for the stepping loop: y = M x is one short dot
/// product per row (independent accumulators, no store-to-load chains through y). For up to
/// 32 columns the product runs through a kernel monomorphised for that column count (fully
/// unrolled, no bounds checks in the inner loop), chosen once at construction.
#[derive(Debug, Clone)]
pub struct Mat {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
    kern: Kern,
}

/// y[..rows] = M x for a row-major M with a fixed column count.
type Kern = fn(&[f64], usize, &[f64], &mut [f64]);

#[inline]
fn kern_fixed<const C: usize>(data: &[f64], rows: usize, x: &[f64], y: &mut [f64]) {
    let Some(x) = x.first_chunk::<C>() else { return };
    let (chunks, _) = data.as_chunks::<C>();
    for (yi, r) in y[..rows].iter_mut().zip(chunks) {
        *yi = dot_pairs(r, x);
    }
}

/// One row of a product, summed as [`Mat::mul`] sums it.
#[inline(always)]
fn row_dot(r: &[f64], x: &[f64]) -> f64 {
    if r.len() <= MAX_FIXED_COLS { dot_pairs(r, x) } else { dot(r, x) }
}

/// Σ rⱼ xⱼ with two accumulators (even and odd j), the summation order of the short-row
/// kernels (kept identical everywhere so that every path gives the same bits).
#[inline(always)]
fn dot_pairs(r: &[f64], x: &[f64]) -> f64 {
    let c = r.len();
    let x = &x[..c];
    let (mut a0, mut a1) = (0.0, 0.0);
    let mut j = 0;
    while j + 1 < c {
        a0 += r[j] * x[j];
        a1 += r[j + 1] * x[j + 1];
        j += 2;
    }
    if c % 2 == 1 {
        a0 += r[c - 1] * x[c - 1];
    }
    a0 + a1
}

fn kern_generic(data: &[f64], rows: usize, x: &[f64], y: &mut [f64]) {
    let c = if rows > 0 { data.len() / rows } else { 0 };
    if c == 0 {
        y[..rows].iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let x = &x[..c];
    for (i, yi) in y[..rows].iter_mut().enumerate() {
        *yi = dot(&data[i * c..i * c + c], x);
    }
}

macro_rules! pick_kernel {
    ($c:expr; $($k:literal)*) => {
        match $c {
            $($k => kern_fixed::<$k> as Kern,)*
            _ => kern_generic as Kern,
        }
    };
}

/// Widest row with a monomorphised kernel (wider rows use [`dot`]).
const MAX_FIXED_COLS: usize = 32;

fn kernel_for(cols: usize) -> Kern {
    pick_kernel!(cols; 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32)
}

impl Mat {
    /// Row-major copy of `m`.
    pub fn from(m: &DMatrix<f64>) -> Self {
        let (rows, cols) = m.shape();
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(m[(i, j)]);
            }
        }
        Self { rows, cols, data, kern: kernel_for(cols) }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// y = M x.
    #[inline]
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        if self.cols == 0 {
            y[..self.rows].iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        (self.kern)(&self.data, self.rows, x, y);
    }

    /// y = M x where the caller knows the shape: with `fixed` (rows, cols compile-time
    /// constants of a monomorphised loop, see [`Dims`]) the product is inlined and fully
    /// unrolled; otherwise this is [`Self::mul`]. Same summation order either way.
    #[inline(always)]
    pub fn mul_sized(&self, fixed: bool, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
        if !fixed {
            self.mul(x, y);
            return;
        }
        debug_assert!(rows == self.rows && cols == self.cols);
        let y = &mut y[..rows];
        if cols == 0 {
            y.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let (data, x) = (&self.data[..rows * cols], &x[..cols]);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = row_dot(&data[i * cols..i * cols + cols], x);
        }
    }

    /// y += M x, shapes as in [`Self::mul_sized`] (the same sums as `mul` for either flag).
    #[inline(always)]
    pub fn mul_acc_sized(&self, fixed: bool, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
        let (rows, cols) = if fixed { (rows, cols) } else { (self.rows, self.cols) };
        debug_assert!(rows == self.rows && cols == self.cols);
        if cols == 0 {
            return;
        }
        let (data, x, y) = (&self.data[..rows * cols], &x[..cols], &mut y[..rows]);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi += row_dot(&data[i * cols..i * cols + cols], x);
        }
    }

    /// y += M x.
    #[inline]
    pub fn mul_acc(&self, x: &[f64], y: &mut [f64]) {
        if self.cols == 0 {
            return;
        }
        let c = self.cols;
        let x = &x[..c];
        for (i, yi) in y[..self.rows].iter_mut().enumerate() {
            *yi += dot(&self.data[i * c..i * c + c], x);
        }
    }

    /// y = M1 x1 + M2 x2 (same number of rows).
    #[inline]
    pub fn mul2(&self, x1: &[f64], other: &Mat, x2: &[f64], y: &mut [f64]) {
        let (c1, c2) = (self.cols, other.cols);
        if c1 == 0 || c2 == 0 {
            self.mul(x1, y);
            other.mul_acc(x2, y);
            return;
        }
        let (x1, x2) = (&x1[..c1], &x2[..c2]);
        for (i, yi) in y[..self.rows].iter_mut().enumerate() {
            *yi = dot(&self.data[i * c1..i * c1 + c1], x1) + dot(&other.data[i * c2..i * c2 + c2], x2);
        }
    }
}

/// Σ aᵢ bᵢ.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 8 {
        let mut acc = 0.0;
        for (x, y) in a.iter().zip(b) {
            acc += x * y;
        }
        return acc;
    }
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    for (k, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[k] += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Euclidean norm of a slice.
#[inline(always)]
pub fn norm(v: &[f64]) -> f64 {
    match v {
        [] => 0.0,
        [a] => a.abs(),
        _ => norm2(v).sqrt(),
    }
}

/// Squared Euclidean norm of a slice.
#[inline(always)]
pub fn norm2(v: &[f64]) -> f64 {
    let mut acc = 0.0;
    for x in v {
        acc += x * x;
    }
    acc
}

/// The gains of (23)/(33) and α.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopGains {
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
}

/// Everything a run needs that does not change between runs (built once per batch).
#[derive(Debug, Clone)]
pub struct Model {
    /// States.
    pub n: usize,
    /// Inputs.
    pub m: usize,
    /// Outputs.
    pub p: usize,
    /// Observer states (n − m with a design, else 0).
    pub q: usize,
    nd: usize,
    ms: usize,
    qa: usize,
    qb: usize,
    qda: usize,
    qdb: usize,
    /// [σ; E x] = [F C; E] x.
    gx: Mat,
    /// [σ_d; Ed x_d] = [F C; Ed] x_d.
    gxd: Mat,
    /// A and Ad of (1).
    a: Mat,
    ad: Mat,
    /// [B D Dd] of (1), acting on [u + ζ; Σ E x; Σd Ed x_d].
    inputs: Mat,
    /// J, Jd, W^g A B, W^g Ad B of (12).
    j: Mat,
    jd: Mat,
    wgab: Mat,
    wgadb: Mat,
    bt: Mat,
    c: Mat,
    wg: Mat,
    adv_a: Mat,
    adv_ad: Mat,
    /// A design (S, F, W, observer) is present.
    pub has_design: bool,
    /// Controller `ftsmc` (else u = 0).
    pub active: bool,
    /// The gains (with a design).
    pub gains: Option<LoopGains>,
    /// η dynamics (with a design whose k is finite).
    pub eta: Option<EtaDynamics>,
    /// The design's case (γ is an assumption of Case 2 only).
    pub case: Option<Case>,
    delta: f64,
    hold_steps: Option<u64>,
    k_xi: f64,
    k_m: f64,
    /// The paper's constants (β, ε, γ, e0 are reported beside the observed values).
    pub constants: Constants,
    zhat0: Vec<f64>,
}

impl Model {
    /// Build the loop from the plant and (optionally) the controller design.
    pub fn new(plant: &Plant, design: Option<&ControllerDesign>, constants: Constants, spec: &SimulationSpec) -> Self {
        let n = plant.n();
        let m = plant.m();
        let p = plant.p();
        let (q, fc, wg, j, jd, wgab, wgadb, adv_a, adv_ad, gains, eta) = match design {
            Some(cd) => {
                let q = cd.w.ncols();
                let fc = &cd.f * &plant.c;
                // Adversarial Σ direction a = DᵀSᵀσ (σ = F C x).
                let adv_a = plant.d.transpose() * cd.s.transpose();
                let adv_ad = plant.dd.transpose() * cd.s.transpose();
                let gains = LoopGains { k1: cd.k1, k2: cd.k2, k3: cd.k3, k4: cd.k4, alpha: cd.alpha };
                (
                    q,
                    fc,
                    cd.wg.clone(),
                    cd.j.clone(),
                    cd.jd.clone(),
                    cd.wg_a_b.clone(),
                    cd.wg_ad_b.clone(),
                    adv_a,
                    adv_ad,
                    Some(gains),
                    cd.eta,
                )
            }
            None => (
                0,
                DMatrix::zeros(0, n),
                DMatrix::zeros(0, n),
                DMatrix::zeros(0, 0),
                DMatrix::zeros(0, 0),
                DMatrix::zeros(0, 0),
                DMatrix::zeros(0, 0),
                plant.d.transpose(),
                plant.dd.transpose(),
                None,
                None,
            ),
        };
        let mut zhat0 = vec![0.0; q];
        matvec(&wg, &spec.observer_guess, &mut zhat0);
        let nd = n + q;
        let ms = fc.nrows();
        let (qa, qb, qda, qdb) = (plant.d.ncols(), plant.e.nrows(), plant.dd.ncols(), plant.ed.nrows());
        let stack = |top: &DMatrix<f64>, bottom: &DMatrix<f64>| {
            let mut g = DMatrix::zeros(top.nrows() + bottom.nrows(), n);
            g.view_mut((0, 0), (top.nrows(), n)).copy_from(top);
            g.view_mut((top.nrows(), 0), (bottom.nrows(), n)).copy_from(bottom);
            g
        };
        let mut inputs = DMatrix::zeros(n, m + qa + qda);
        inputs.view_mut((0, 0), (n, m)).copy_from(&plant.b);
        inputs.view_mut((0, m), (n, qa)).copy_from(&plant.d);
        inputs.view_mut((0, m + qa), (n, qda)).copy_from(&plant.dd);
        Self {
            n,
            m,
            p,
            q,
            nd,
            ms,
            qa,
            qb,
            qda,
            qdb,
            gx: Mat::from(&stack(&fc, &plant.e)),
            gxd: Mat::from(&stack(&fc, &plant.ed)),
            a: Mat::from(&plant.a),
            ad: Mat::from(&plant.ad),
            inputs: Mat::from(&inputs),
            j: Mat::from(&j),
            jd: Mat::from(&jd),
            wgab: Mat::from(&wgab),
            wgadb: Mat::from(&wgadb),
            bt: Mat::from(&plant.b.transpose()),
            c: Mat::from(&plant.c),
            wg: Mat::from(&wg),
            adv_a: Mat::from(&adv_a),
            adv_ad: Mat::from(&adv_ad),
            has_design: design.is_some(),
            active: spec.controller == ControllerKind::Ftsmc && design.is_some(),
            gains,
            eta,
            case: design.map(|cd| cd.case),
            delta: spec.delta,
            hold_steps: spec.hold_steps,
            k_xi: plant.k_xi,
            k_m: plant.k_m,
            constants,
            zhat0,
        }
    }

    /// Dimension of the integrated state (n + q + 1).
    pub fn state_dim(&self) -> usize {
        self.nd + 1
    }

    /// Dimension of σ (m with a design, else 0).
    pub fn sigma_dim(&self) -> usize {
        self.ms
    }
}

/// Where a run comes from: its scenario, Monte Carlo index and generator.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunPlan {
    /// Index in the batch.
    pub index: usize,
    /// Index into `simulation.scenarios`.
    pub scenario_index: usize,
    /// Monte Carlo index within the scenario.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub monte_carlo_index: Option<usize>,
    /// Seed of the run's ChaCha20 generator.
    pub seed: u64,
    /// Stream of the run's ChaCha20 generator.
    pub stream: u64,
}

/// Rows of a flat row-major buffer, serialised as nested arrays.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlatRows {
    /// Numbers per row.
    pub width: usize,
    /// Row-major data.
    pub data: Vec<f64>,
}

impl FlatRows {
    fn with_capacity(width: usize, rows: usize) -> Self {
        Self { width, data: Vec::with_capacity(width * rows) }
    }

    #[inline]
    fn push(&mut self, row: &[f64]) {
        self.data.extend_from_slice(&row[..self.width]);
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.data.len().checked_div(self.width).unwrap_or(0)
    }

    /// Row i.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.width..(i + 1) * self.width]
    }
}

impl Serialize for FlatRows {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let rows = self.rows();
        let mut seq = s.serialize_seq(Some(rows))?;
        for i in 0..rows {
            seq.serialize_element(self.row(i))?;
        }
        seq.end()
    }
}

/// Decimated traces for the JSON result (every `stride`-th step point, plus the last).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Traces {
    /// Steps between points.
    pub stride: u64,
    /// t.
    pub t: Vec<f64>,
    /// x (n per point).
    pub x: FlatRows,
    /// σ (m per point; empty without a design).
    pub sigma: FlatRows,
    /// u (m per point).
    pub u: FlatRows,
    /// ‖e‖ = ‖ẑ − W^g x‖ (empty without a design).
    pub e_norm: Vec<f64>,
    /// η (empty without η dynamics).
    pub eta: Vec<f64>,
}

/// Full-rate traces of one run for the Rerun recording (every `record_every` steps).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedRun {
    /// Run index.
    pub index: usize,
    /// Steps between samples.
    pub every: u64,
    /// t.
    pub t: Vec<f64>,
    /// x (n).
    pub x: FlatRows,
    /// y = C x (p).
    pub y: FlatRows,
    /// σ (m; width 0 without a design).
    pub sigma: FlatRows,
    /// u (m).
    pub u: FlatRows,
    /// ẑ (q).
    pub z_hat: FlatRows,
    /// e = ẑ − W^g x (q).
    pub e: FlatRows,
    /// ‖e‖.
    pub e_norm: Vec<f64>,
    /// η.
    pub eta: Vec<f64>,
    /// d(t).
    pub delay: Vec<f64>,
}

/// The state at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FinalState {
    /// t.
    pub t: f64,
    /// x.
    pub x: Vec<f64>,
    /// ẑ.
    pub z_hat: Vec<f64>,
    /// η.
    pub eta: f64,
}

/// One run of the batch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    /// Index in the batch (the recording's `/runs/{index}`).
    pub index: usize,
    /// Scenario, seed and Monte Carlo index.
    pub scenario: RunScenario,
    /// The metrics of SPEC §8.
    pub metrics: RunMetrics,
    /// x, ẑ, η at the end.
    pub final_state: FinalState,
    /// Stopped because ‖x‖ exceeded the bound or turned non-finite.
    pub diverged: bool,
    /// When (s).
    pub diverged_at: Option<f64>,
    /// The run is not covered by the theory (reasons listed).
    pub outside_theory: bool,
    /// Why: the batch's reasons (an invalid design run anyway, η ≡ 0), then one sentence per
    /// entry of `assumption_violations`.
    pub outside_theory_reasons: Vec<String>,
    /// The proofs' assumptions this run broke, with the observed values ([`super::metrics`]).
    pub assumption_violations: Vec<AssumptionViolation>,
    /// Decimated traces.
    pub traces: Traces,
}

/// The scenario of a run, as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunScenario {
    /// Index into `simulation.scenarios`.
    pub index: usize,
    /// The scenario.
    #[serde(flatten)]
    pub scenario: Scenario,
    /// Monte Carlo index.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub monte_carlo_index: Option<usize>,
    /// Generator stream.
    pub stream: u64,
    /// Offset added to φ.
    pub x0_offset: Vec<f64>,
}

/// Dimensions of the stepping loop, fixed at compile time for common shapes.
///
/// [`run_one`] dispatches once per run on (n, m, q, qa, qb, qda, qdb): for the shapes listed
/// in [`run_one`] the loop is monomorphised with these as constants (every product and norm
/// below is then a fully unrolled, bounds-check-free expression); any other shape runs the
/// same code with the dimensions read from the [`Model`] ([`Dyn`]). Results are bit-identical
/// either way: only the loop bounds change, never the order of operations.
pub trait Dims {
    /// The constants below are the dimensions (false: read them from the model).
    const FIXED: bool;
    /// n.
    const N: usize;
    /// m (= dim σ: fixed shapes always have a design).
    const M: usize;
    /// q = n − m.
    const Q: usize;
    /// Columns of D (rows of Σ).
    const QA: usize;
    /// Rows of E.
    const QB: usize;
    /// Columns of Dd.
    const QDA: usize;
    /// Rows of Ed.
    const QDB: usize;
    /// Length of the stage's stack work buffer [v; gv; ζ; a; a_d] (see [`Loop::eval`]).
    const W: usize;
    /// The stack work buffer of a stage (unused with run-time dimensions).
    type Work: AsMut<[f64]>;
    /// A zeroed work buffer.
    fn work() -> Self::Work;
}

/// Dimensions read at run time.
pub struct Dyn;

impl Dims for Dyn {
    const FIXED: bool = false;
    const N: usize = 0;
    const M: usize = 0;
    const Q: usize = 0;
    const QA: usize = 0;
    const QB: usize = 0;
    const QDA: usize = 0;
    const QDB: usize = 0;
    const W: usize = 0;
    type Work = [f64; 0];
    fn work() -> [f64; 0] {
        []
    }
}

/// Dimensions fixed at compile time; `W` = 2(n + q) + m + qa + qda (v) + 2m + qb + qdb (gv)
/// + m + qa + qda (ζ, a, a_d), checked at compile time.
pub struct Fix<
    const N: usize,
    const M: usize,
    const Q: usize,
    const QA: usize,
    const QB: usize,
    const QDA: usize,
    const QDB: usize,
    const W: usize,
>;

impl<
    const N: usize,
    const M: usize,
    const Q: usize,
    const QA: usize,
    const QB: usize,
    const QDA: usize,
    const QDB: usize,
    const W: usize,
> Dims for Fix<N, M, Q, QA, QB, QDA, QDB, W>
{
    const FIXED: bool = true;
    const N: usize = N;
    const M: usize = M;
    const Q: usize = Q;
    const QA: usize = QA;
    const QB: usize = QB;
    const QDA: usize = QDA;
    const QDB: usize = QDB;
    const W: usize = {
        assert!(W == 2 * (N + Q) + M + QA + QDA + 2 * M + QB + QDB + M + QA + QDA, "Fix: W does not match the shape");
        W
    };
    type Work = [f64; W];
    #[inline(always)]
    fn work() -> [f64; W] {
        [0.0; W]
    }
}

/// The loop's dimensions as values (constants after monomorphisation).
#[derive(Clone, Copy)]
struct Sz {
    fixed: bool,
    n: usize,
    m: usize,
    q: usize,
    nd: usize,
    ms: usize,
    qa: usize,
    qb: usize,
    qda: usize,
    qdb: usize,
}

impl Model {
    #[inline(always)]
    fn sz<D: Dims>(&self) -> Sz {
        if D::FIXED {
            Sz {
                fixed: true,
                n: D::N,
                m: D::M,
                q: D::Q,
                nd: D::N + D::Q,
                ms: D::M,
                qa: D::QA,
                qb: D::QB,
                qda: D::QDA,
                qdb: D::QDB,
            }
        } else {
            Sz {
                fixed: false,
                n: self.n,
                m: self.m,
                q: self.q,
                nd: self.nd,
                ms: self.ms,
                qa: self.qa,
                qb: self.qb,
                qda: self.qda,
                qdb: self.qdb,
            }
        }
    }

    /// The model has the shape `D` (and a design, so that dim σ = m).
    fn is<D: Dims>(&self) -> bool {
        D::FIXED
            && self.has_design
            && D::W
                == 2 * self.nd
                    + self.m
                    + self.qa
                    + self.qda
                    + 2 * self.ms
                    + self.qb
                    + self.qdb
                    + self.m
                    + self.qa
                    + self.qda
            && (self.n, self.m, self.q, self.ms, self.qa, self.qb, self.qda, self.qdb)
                == (D::N, D::M, D::Q, D::M, D::QA, D::QB, D::QDA, D::QDB)
    }
}

/// Per-run work buffers and realisations.
struct Loop<'a> {
    mo: &'a Model,
    spec: &'a SimulationSpec,
    phi: &'a InitialFunction,
    hist: History,
    unc: UncertaintyReal,
    unc_d: UncertaintyReal,
    dist: DisturbanceReal,
    offset: Vec<f64>,
    /// v = [x; ẑ; x_d; ẑ_d; u + ζ; ΣEx; ΣdEdx_d], the input of `Model::big`.
    v: Vec<f64>,
    /// [σ; σ_d; E x; Ed x_d].
    gv: Vec<f64>,
    u: Vec<f64>,
    u_held: Vec<f64>,
    zeta: Vec<f64>,
    zdir: Vec<f64>,
    adv: Vec<f64>,
    advd: Vec<f64>,
    // Instruments (over all stages).
    max_unc: f64,
    max_unc_d: f64,
    max_zeta_ratio: f64,
    extrapolated: u64,
    // Values of the last evaluation, read at K1 by the metrics.
    last_switch_gain: f64,
    last_delay: f64,
    last_sigma_norm: f64,
    /// Precomputed Hermite weights of a constant delay d ≥ 2h.
    lag: Option<FixedLag>,
    /// [x_d; ẑ_d] of the last lookup.
    delayed: Vec<f64>,
    /// σ of the last evaluation.
    sigma: Vec<f64>,
    /// The K2 lookup of [x_d; ẑ_d] was extrapolated (K3 reuses it: same time t + h/2).
    last_lookup_extrapolated: bool,
}

impl Loop<'_> {
    /// σ of the last evaluation.
    fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// ds = f(t, s) of plant (1), observer (12), η (18)/(27) and controller (22)/(32);
    /// returns ‖u‖² at this stage.
    #[inline(always)]
    fn eval<D: Dims>(&mut self, stage: Stage, k: u64, t: f64, s: &[f64], ds: &mut [f64]) -> f64 {
        let mo = self.mo;
        let z = mo.sz::<D>();
        let (n, nd, ms, m) = (z.n, z.nd, z.ms, z.m);
        let s = &s[..nd + 1];
        // Work buffers: v = [x; ẑ; x_d; ẑ_d; u + ζ; ΣEx; ΣdEdx_d], gv = [σ; σ_d; E x; Ed x_d].
        // A monomorphised loop keeps them on the stack (in registers once unrolled); the
        // values read after the stage (x_d, ẑ_d, σ) are copied to `delayed` and `sigma`.
        let (vl, gl) = (2 * nd + m + z.qa + z.qda, 2 * ms + z.qb + z.qdb);
        let mut work = D::work();
        let (v, gv, zeta, adv, advd): StageBufs<'_> = if D::FIXED {
            let (v, rest) = work.as_mut().split_at_mut(vl);
            let (gv, rest) = rest.split_at_mut(gl);
            let (zeta, rest) = rest.split_at_mut(m);
            let (adv, advd) = rest.split_at_mut(z.qa);
            (v, gv, zeta, adv, advd)
        } else {
            (&mut self.v, &mut self.gv, &mut self.zeta, &mut self.adv, &mut self.advd)
        };
        v[..nd].copy_from_slice(&s[..nd]);
        // [x_d; ẑ_d] = [x; ẑ](t − d(t)). K3 runs at the same time t + h/2 as K2, so it
        // reuses K2's lookup (same values, same bits).
        if stage == Stage::K3 {
            v[nd..2 * nd].copy_from_slice(&self.delayed[..nd]);
            self.extrapolated += u64::from(self.last_lookup_extrapolated);
        } else {
            let dt = self.spec.delay.at(t);
            self.last_delay = dt;
            let tau = t - dt;
            let sd = &mut v[nd..2 * nd];
            let extrapolated = if tau <= 0.0 {
                self.phi.eval(tau, &self.offset, &mut sd[..n]);
                sd[n..nd].copy_from_slice(&mo.zhat0);
                false
            } else {
                // A constant delay uses its precomputed Hermite weights (history module).
                let c = match stage {
                    Stage::K1 => 0,
                    Stage::K2 | Stage::K3 => 1,
                    Stage::K4 => 2,
                };
                match &self.lag {
                    Some(lag) if self.hist.eval_lag(nd, lag, c, k, sd) => false,
                    _ => self.hist.eval_sized(nd, tau, sd),
                }
            };
            self.last_lookup_extrapolated = extrapolated;
            self.extrapolated += u64::from(extrapolated);
            // Read again by K3 (from K2) and by the step-point metrics (from K1).
            if stage != Stage::K4 {
                self.delayed[..nd].copy_from_slice(&v[nd..2 * nd]);
            }
        }
        // gv = [σ; E x; σ_d; Ed x_d]: σ = F y = F C x (SPEC §2), σ_d = F C x_d.
        let osd = ms + z.qb;
        mo.gx.mul_sized(z.fixed, osd, n, &v[..n], &mut gv[..osd]);
        mo.gxd.mul_sized(z.fixed, ms + z.qdb, n, &v[nd..nd + n], &mut gv[osd..gl]);
        let eta = s[nd];
        let (sn, sdn) = if mo.has_design { (norm(&gv[..ms]), norm(&gv[osd..osd + ms])) } else { (0.0, 0.0) };
        self.last_sigma_norm = sn;
        if stage == Stage::K1 {
            // σ at the step point, for the traces.
            self.sigma[..ms].copy_from_slice(&gv[..ms]);
        }

        // Control (22)/(32), per stage or held (ZOH).
        if let (true, Some(g)) = (mo.active, mo.gains) {
            let sample_now = match mo.hold_steps {
                None => true,
                Some(hold) => stage == Stage::K1 && k % hold == 0,
            };
            if sample_now {
                let zn = norm(&s[n..nd]);
                let sw = g.k2 * (zn + eta) + g.k3 + g.k4 * sdn;
                self.last_switch_gain = sw;
                let denom = sn + mo.delta;
                let f = g.k1 + if denom > 0.0 { sw / denom } else { 0.0 };
                for (ui, &si) in self.u_held[..m].iter_mut().zip(&gv[..ms]) {
                    *ui = -f * si;
                }
            }
            self.u[..m].copy_from_slice(&self.u_held[..m]);
        }

        // ζ (Assumption 4), bound β_ζ = kξ + km(‖x‖ + ‖x_d‖).
        let (x, xd) = (&v[..n], &v[nd..nd + n]);
        let bound = if mo.k_m != 0.0 && self.dist.kind() != DisturbanceKind::None {
            mo.k_xi + mo.k_m * (norm(x) + norm(xd))
        } else {
            mo.k_xi
        };
        let zeta_norm = if mo.has_design {
            self.dist.apply_norm(t, bound, &gv[..ms], &mut zeta[..m])
        } else {
            mo.bt.mul(x, &mut self.zdir);
            self.dist.apply_norm(t, bound, &self.zdir, zeta)
        };
        // The instrument max ‖ζ‖/β_ζ: the division only when the ratio can raise the maximum
        // (the margin 1e-15 keeps every candidate, so the maximum is the same to the bit).
        if super::metrics::may_raise(zeta_norm, bound, self.max_zeta_ratio) {
            let ratio = super::scenario::ratio(zeta_norm, bound);
            if ratio > self.max_zeta_ratio || ratio.is_nan() {
                self.max_zeta_ratio = ratio;
            }
        }
        let ow = 2 * nd;
        for ((wi, &ui), &zi) in v[ow..ow + m].iter_mut().zip(&self.u[..m]).zip(&zeta[..m]) {
            *wi = ui + zi;
        }

        // Σ(t) E x and Σd(t) Ed x_d (Assumption 3).
        let (qa, qb, qda, qdb) = (z.qa, z.qb, z.qda, z.qdb);
        let (osx, osxd) = (ow + m, ow + m + qa);
        let (oex, oexd) = (ms, osd + ms);
        if qa > 0 && qb > 0 {
            if self.unc.kind() == UncertaintyKind::Adversarial {
                if mo.has_design {
                    mo.adv_a.mul_sized(z.fixed, qa, ms, &gv[..ms], &mut adv[..qa]);
                } else {
                    mo.adv_a.mul(&v[..n], adv);
                }
            }
            let nrm = self.unc.apply(t, &gv[oex..oex + qb], &adv[..qa], &mut v[osx..osx + qa]);
            if nrm > self.max_unc || nrm.is_nan() {
                self.max_unc = nrm;
            }
        }
        if qda > 0 && qdb > 0 {
            if self.unc_d.kind() == UncertaintyKind::Adversarial {
                if mo.has_design {
                    mo.adv_ad.mul_sized(z.fixed, qda, ms, &gv[..ms], &mut advd[..qda]);
                } else {
                    mo.adv_ad.mul(&v[..n], advd);
                }
            }
            let nrm = self.unc_d.apply(t, &gv[oexd..oexd + qdb], &advd[..qda], &mut v[osxd..osxd + qda]);
            if nrm > self.max_unc_d || nrm.is_nan() {
                self.max_unc_d = nrm;
            }
        }

        // Observer (12): ẑ' = J ẑ + Jd ẑ_d + W^g A B σ + W^g Ad B σ_d.
        let (zh, zhd) = (&v[n..nd], &v[nd + n..2 * nd]);
        let dz = &mut ds[n..nd];
        mo.j.mul_sized(z.fixed, z.q, z.q, zh, dz);
        mo.jd.mul_acc_sized(z.fixed, z.q, z.q, zhd, dz);
        mo.wgab.mul_acc_sized(z.fixed, z.q, ms, &gv[..ms], dz);
        mo.wgadb.mul_acc_sized(z.fixed, z.q, ms, &gv[osd..osd + ms], dz);
        // Plant (1): x' = A x + Ad x_d + B (u + ζ) + D Σ E x + Dd Σd Ed x_d (the terms that
        // wait for the control last).
        let dx = &mut ds[..n];
        mo.a.mul_sized(z.fixed, n, n, &v[..n], dx);
        mo.ad.mul_acc_sized(z.fixed, n, n, &v[nd..nd + n], dx);
        let ic = m + qa + qda;
        mo.inputs.mul_acc_sized(z.fixed, n, ic, &v[ow..ow + ic], dx);

        // η (18)/(27).
        ds[nd] = match mo.eta {
            Some(eta_dyn) if mo.has_design => eta_dyn.derivative(eta, sn, sdn),
            _ => 0.0,
        };
        norm2(&self.u[..m])
    }
}

/// v, gv, ζ, a, a_d of one stage evaluation.
type StageBufs<'b> = (&'b mut [f64], &'b mut [f64], &'b mut [f64], &'b mut [f64], &'b mut [f64]);

/// Stages K2–K4 of step k, accumulating the stage-weighted ‖u‖² (control energy).
struct Stages<'l, 'a, D> {
    lp: &'l mut Loop<'a>,
    k: u64,
    u2: f64,
    shape: std::marker::PhantomData<D>,
}

impl<D: Dims> Rhs for Stages<'_, '_, D> {
    #[inline(always)]
    fn eval(&mut self, stage: Stage, t: f64, y: &[f64], dy: &mut [f64]) {
        self.u2 += stage.weight() * self.lp.eval::<D>(stage, self.k, t, y, dy);
    }
}

/// Seed the run's generator: ChaCha20 from `seed`, stream `stream`.
pub fn run_rng(seed: u64, stream: u64) -> ChaCha20Rng {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Run one trajectory. `record` keeps full-rate traces for the recording.
///
/// Common shapes (n, m, q, qa, qb, qda, qdb) run a loop monomorphised for them (see [`Dims`]):
/// the examples (3, 1, 2, 1, 1, 1, 1) and the benchmark's generated plants with n = 6, 12
/// (one input, one-column D, no Dd). Every other shape runs the same code with run-time
/// dimensions; the results are the same bits either way.
pub fn run_one(
    model: &Model,
    spec: &SimulationSpec,
    plan: &RunPlan,
    record: bool,
    batch_reasons: &[String],
) -> (RunResult, Option<RecordedRun>) {
    macro_rules! dispatch {
        ($($d:ty),*) => {
            $(if model.is::<$d>() {
                return run_one_sized::<$d>(model, spec, plan, record, batch_reasons);
            })*
        };
    }
    dispatch!(Fix<3, 1, 2, 1, 1, 1, 1, 20>, Fix<3, 1, 2, 1, 1, 0, 0, 17>, Fix<6, 1, 5, 1, 1, 0, 0, 29>, Fix<12, 1, 11, 1, 1, 0, 0, 53>);
    run_one_sized::<Dyn>(model, spec, plan, record, batch_reasons)
}

fn run_one_sized<D: Dims>(
    model: &Model,
    spec: &SimulationSpec,
    plan: &RunPlan,
    record: bool,
    batch_reasons: &[String],
) -> (RunResult, Option<RecordedRun>) {
    let mo = model;
    let sz = mo.sz::<D>();
    let (n, m, p, q, nd) = (sz.n, sz.m, mo.p, sz.q, sz.nd);
    let ms = sz.ms;
    let h = spec.step;
    let steps = spec.steps;
    let scen = &spec.scenarios[plan.scenario_index];
    let horizon = spec.end_time();

    // All random draws happen here, in a fixed order.
    let mut rng = run_rng(plan.seed, plan.stream);
    let spread = spec.monte_carlo.map_or(0.0, |mc| mc.x0_spread);
    let offset: Vec<f64> =
        (0..n).map(|_| if spread > 0.0 { rng.random_range(-spread..=spread) } else { 0.0 }).collect();
    let (qa, qb) = (mo.qa, mo.qb);
    let (qda, qdb) = (mo.qda, mo.qdb);
    let unc = UncertaintyReal::new(scen.uncertainty, qa, qb, scen.omega, 0.0, scen.switch_period, horizon, &mut rng);
    let unc_d = UncertaintyReal::new(
        scen.delayed_uncertainty,
        qda,
        qdb,
        scen.omega,
        std::f64::consts::FRAC_PI_2,
        scen.switch_period,
        horizon,
        &mut rng,
    );
    let dist = DisturbanceReal::new(scen.disturbance, m, scen.omega, scen.switch_period, horizon, &mut rng);

    let mut lp = Loop {
        mo,
        spec,
        phi: &spec.history,
        hist: History::new(nd, h, spec.delay.max()),
        unc,
        unc_d,
        dist,
        offset: offset.clone(),
        v: vec![0.0; 2 * nd + m + qa + qda],
        gv: vec![0.0; 2 * ms + qb + qdb],
        u: vec![0.0; m],
        u_held: vec![0.0; m],
        zeta: vec![0.0; m],
        zdir: vec![0.0; m],
        adv: vec![0.0; qa],
        advd: vec![0.0; qda],
        max_unc: 0.0,
        max_unc_d: 0.0,
        max_zeta_ratio: 0.0,
        extrapolated: 0,
        last_switch_gain: 0.0,
        last_delay: 0.0,
        last_sigma_norm: 0.0,
        last_lookup_extrapolated: false,
        lag: match spec.delay {
            DelayProfile::Constant { d } => FixedLag::new(d, h),
            DelayProfile::Sinusoidal { .. } => None,
        },
        delayed: vec![0.0; nd],
        sigma: vec![0.0; ms],
    };

    // Initial state: x(0) = φ(0) + offset, ẑ(0) = W^g φ̂, η(0) = k e0.
    let mut s = vec![0.0; nd + 1];
    spec.history.eval(0.0, &offset, &mut s[..n]);
    s[n..nd].copy_from_slice(&mo.zhat0);
    let eta_on = mo.has_design && mo.eta.is_some();
    s[nd] = if eta_on { mo.eta.map_or(0.0, |e| e.eta0) } else { 0.0 };

    // Traces, sized before the loop.
    let stride =
        if spec.max_trace_points <= 2 { steps.max(1) } else { steps.div_ceil(spec.max_trace_points as u64 - 2).max(1) };
    let json_points = (steps / stride + 2) as usize;
    let mut traces = Traces {
        stride,
        t: Vec::with_capacity(json_points),
        x: FlatRows::with_capacity(n, json_points),
        sigma: FlatRows::with_capacity(ms, json_points),
        u: FlatRows::with_capacity(m, json_points),
        e_norm: Vec::with_capacity(if mo.has_design { json_points } else { 0 }),
        eta: Vec::with_capacity(if eta_on { json_points } else { 0 }),
    };
    let every = spec.record_every.max(1);
    let rec_points = if record { (steps / every + 2) as usize } else { 0 };
    let mut rec = record.then(|| RecordedRun {
        index: plan.index,
        every,
        t: Vec::with_capacity(rec_points),
        x: FlatRows::with_capacity(n, rec_points),
        y: FlatRows::with_capacity(p, rec_points),
        sigma: FlatRows::with_capacity(ms, rec_points),
        u: FlatRows::with_capacity(m, rec_points),
        z_hat: FlatRows::with_capacity(q, rec_points),
        e: FlatRows::with_capacity(q, rec_points),
        e_norm: Vec::with_capacity(rec_points),
        eta: Vec::with_capacity(rec_points),
        delay: Vec::with_capacity(rec_points),
    });
    let mut ybuf = vec![0.0; p];
    let mut z = vec![0.0; q];
    let mut zd = vec![0.0; q];
    let mut e = vec![0.0; q];
    let mut ed = vec![0.0; q];

    let mut acc = MetricsAcc::new(m, mo, spec);
    let mut rk = Rk4::new(nd + 1);
    let mut diverged_at = None;
    let mut energy = 0.0;
    let mut last_t = 0.0;

    let (mut next_json, mut next_rec) = (0u64, 0u64);
    let bound2 = spec.divergence_bound * spec.divergence_bound;
    // ‖x‖² at the current step point: computed once per step, by the divergence test below,
    // and observed at the next step point.
    let mut x2 = norm2(&s[..n]);
    for k in 0..=steps {
        let t = k as f64 * h;
        last_t = t;
        lp.hist.push_value(k, &s[..nd]);
        let u2 = lp.eval::<D>(Stage::K1, k, t, &s, rk.k1_mut());
        lp.hist.set_derivative(k, &rk.k1()[..nd]);

        // Observe the step point.
        let x = &s[..n];
        let zh = &s[n..nd];
        let eta = s[nd];
        let (mut e2, mut ed2, mut z2, mut zd2) = (0.0, 0.0, 0.0, 0.0);
        if mo.has_design {
            let (z, zd, e, ed) = (&mut z[..q], &mut zd[..q], &mut e[..q], &mut ed[..q]);
            let delayed = &lp.delayed[..nd];
            mo.wg.mul_sized(sz.fixed, q, n, x, z);
            mo.wg.mul_sized(sz.fixed, q, n, &delayed[..n], zd);
            for i in 0..q {
                e[i] = zh[i] - z[i];
                ed[i] = delayed[n + i] - zd[i];
            }
            e2 = norm2(e);
            ed2 = norm2(ed);
            z2 = norm2(z);
            zd2 = norm2(zd);
        }
        let en = e2.sqrt();
        if k == 0 {
            acc.start(lp.last_sigma_norm, lp.last_switch_gain, en, eta);
        }
        acc.observe(t, lp.last_sigma_norm, &lp.u[..m], x2, e2, ed2, z2, zd2, eta);

        let last = k == steps;
        let json_now = next_json == 0 || last;
        next_json = if next_json == 0 { stride - 1 } else { next_json - 1 };
        let rec_now = next_rec == 0 || last;
        next_rec = if next_rec == 0 { every - 1 } else { next_rec - 1 };
        if json_now {
            traces.t.push(t);
            traces.x.push(x);
            traces.sigma.push(lp.sigma());
            traces.u.push(&lp.u);
            if mo.has_design {
                traces.e_norm.push(en);
            }
            if eta_on {
                traces.eta.push(eta);
            }
        }
        if let Some(r) = rec.as_mut() {
            if rec_now {
                mo.c.mul(x, &mut ybuf);
                r.t.push(t);
                r.x.push(x);
                r.y.push(&ybuf);
                r.sigma.push(lp.sigma());
                r.u.push(&lp.u);
                r.z_hat.push(zh);
                r.e.push(&e);
                r.e_norm.push(en);
                r.eta.push(eta);
                r.delay.push(lp.last_delay);
            }
        }
        if last {
            break;
        }

        let mut stages = Stages::<D> { lp: &mut lp, k, u2: u2 * Stage::K1.weight(), shape: std::marker::PhantomData };
        rk.complete_step(t, h, &mut s[..nd + 1], &mut stages);
        energy += h * stages.u2;

        // ‖x‖ > divergence_bound: the square root only when ‖x‖² is not safely inside.
        x2 = norm2(&s[..n]);
        let inside = x2 <= bound2 * (1.0 - 1e-15) || norm(&s[..n]) <= spec.divergence_bound;
        if !s[..nd + 1].iter().all(|v| v.is_finite()) || !inside {
            diverged_at = Some((k + 1) as f64 * h);
            last_t = (k + 1) as f64 * h;
            break;
        }
    }

    let metrics = acc.finish(
        last_t,
        norm(&s[..n]),
        energy,
        lp.max_unc,
        lp.max_unc_d,
        lp.max_zeta_ratio,
        lp.extrapolated,
        diverged_at.is_some(),
    );
    let assumption_violations = acc.violations(mo.constants.e0);
    let mut reasons: Vec<String> = batch_reasons.to_vec();
    reasons.extend(assumption_violations.iter().map(AssumptionViolation::reason));
    let outside = !reasons.is_empty();
    let result = RunResult {
        index: plan.index,
        scenario: RunScenario {
            index: plan.scenario_index,
            scenario: scen.clone(),
            monte_carlo_index: plan.monte_carlo_index,
            stream: plan.stream,
            x0_offset: offset,
        },
        metrics,
        final_state: FinalState { t: last_t, x: s[..n].to_vec(), z_hat: s[n..nd].to_vec(), eta: s[nd] },
        diverged: diverged_at.is_some(),
        diverged_at,
        outside_theory: outside,
        outside_theory_reasons: reasons,
        assumption_violations,
        traces,
    };
    (result, rec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{SimulateRequest, SimulateRequestDto};

    /// The monomorphised loop and the run-time-dimension loop give the same bits.
    #[test]
    fn fixed_and_dynamic_shapes_agree_bitwise() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/mismatched.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
        let sim = &mut v["simulation"];
        sim["horizon"] = serde_json::json!(1.0);
        sim["allow_invalid_design"] = serde_json::json!(true);
        sim["scenarios"] = serde_json::json!([
            {"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1},
            {"uncertainty": "random_piecewise", "disturbance": "random", "seed": 2, "switch_period": 0.1}
        ]);
        let dto: SimulateRequestDto = serde_json::from_value(v).expect("dto");
        let req = SimulateRequest::try_from(dto).expect("request");
        let report = crate::design::design(&req.design).expect("design");
        let spec = &req.simulation;
        let model = Model::new(&req.design.plant, Some(&report.controller), req.design.constants, spec);
        assert!(model.is::<Fix<3, 1, 2, 1, 1, 1, 1, 20>>());
        for plan in super::super::batch::plans(spec) {
            let (a, _) = run_one_sized::<Fix<3, 1, 2, 1, 1, 1, 1, 20>>(&model, spec, &plan, false, &[]);
            let (b, _) = run_one_sized::<Dyn>(&model, spec, &plan, false, &[]);
            let bits = |r: &RunResult| serde_json::to_string(r).expect("json");
            assert_eq!(bits(&a), bits(&b));
        }
    }
}
