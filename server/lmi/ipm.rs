//! The margin program of [`super::solve`] (SPEC §7) solved by a primal–dual interior-point
//! method on the **Schur complement of the LMI structure** — the studio's default LMI solver
//! ([`super::solve::LmiSolver::Ipm`]).
//!
//! **Why not the generic conic form.** A generic conic solver (clarabel) sees an LMI of
//! dimension N as a PSD cone of N(N+1)/2 rows of a sparse matrix. Its KKT system carries the
//! cone's scaling as a dense N(N+1)/2-square block, so one factorisation costs O(N⁶): for the
//! observer LMI (17) with r = 32 (N = 64) that is a 2080-square dense block, about 3·10⁹
//! flops per iteration. Here the linear system of each iteration is the m×m Schur complement
//! (m = number of unknowns, 1057 at r = 32, 4·10⁸ flops for its Cholesky factor), and it is
//! *formed from the terms of the LMI* — each `L X R` enters through products of small
//! matrices (the Kronecker structure an LMI toolbox exploits), never through the
//! N(N+1)/2-long columns.
//!
//! **Problem.** The margin program in the dual standard form of semidefinite programming,
//!
//! ```text
//!   maximise  t = bᵀy     subject to   S_k = C_k − F_k(y) ⪰ 0   (PSD blocks k),
//!                                      s_l = c_l − g_lᵀy ≥ 0    (linear rows l),
//! ```
//!
//! with y = [unknowns of the matrix variables (`MatVarInfo::basis` order), scalars, t] and
//! b = e_t; the blocks are the LMIs `−M_k(x) − tI ⪰ 0` and the bounds `P − tI ⪰ 0`,
//! `I − P ⪰ 0` of every positive-definite variable; the rows are the scalar and entry bounds
//! and `t ≤ 1` (exactly the program [`super::solve`] gives clarabel). Its dual (the
//! primal) is `minimise Σ⟨C_k, X_k⟩ + cᵀx subject to 𝒜(X, x) = b, X_k ⪰ 0, x ≥ 0` with
//! `𝒜(X, x)_i = Σ_k tr(F_{k,i} X_k) + Σ_l g_{l,i} x_l`. Both sides are strictly feasible
//! (every variable is bounded and t is free below), so the optimal values agree and the
//! central path exists; no infeasibility detection is needed.
//!
//! **Method.** Mehrotra's predictor–corrector on the HKM direction (Helmberg, Rendl,
//! Vanderbei & Wolkowicz 1996; Kojima, Shindoh & Hara 1997; Monteiro 1997), as in SDPT3
//! (Toh, Todd & Tütüncü 1999). Each iteration solves
//!
//! ```text
//!   M Δy = r_p − 𝒜(σμ S⁻¹ − X − corr),   M_ij = Σ_k tr(F_{k,i} X_k F_{k,j} S_k⁻¹) + Σ_l g_{l,i} (x_l/s_l) g_{l,j},
//!   ΔS = −F(Δy),   ΔX = sym(σμ S⁻¹ − X − X ΔS S⁻¹ − corr),
//! ```
//!
//! with one Cholesky factor of M (faer's dense LLᵀ) for the predictor (σ = 0, corr = 0) and
//! the corrector (σ = (μ_aff/μ)³, corr = ΔX_aff ΔS_aff S⁻¹).
//!
//! **Steps.** Step lengths come from Cholesky attempts, never an eigenvalue problem: the
//! corrector moves by γ·α with α the largest of (1/γ)·0.97ᵏ that keeps every block of
//! X + αΔX (and S + αΔS) positive definite and γ = 0.9 + 0.09·min(previous steps) (SDPT3's
//! rule); the predictor, whose only use is μ_aff in σ, by the largest of 0.8ᵏ. Each block
//! therefore stays strictly inside its cone by construction.
//!
//! **The Schur complement from the terms.** Every term of block (i, j) of an LMI, `L X R`
//! (or `L Xᵀ R`) with weight w (½ on the diagonal, whose blocks are symmetrised; 1 off it,
//! where the transpose is placed too), contributes two *halves* `w·U B V` to `F(E)`, with
//! `U = E_i L`, `V = R E_jᵀ` and its transpose `U = E_j Rᵀ`, `V = Lᵀ E_iᵀ`, `B = Eᵀ`. For the
//! basis matrices `B = e_α e_βᵀ` and `B' = e_γ e_δᵀ` of two unknowns,
//!
//! ```text
//!   tr(U B V · X · U' B' V' · Z) = P[β, γ] · Q[δ, α],    P = V X U',   Q = V' Z U,
//! ```
//!
//! so each pair of halves costs two small products and one pass over the unknown pairs,
//! instead of N² work per entry of M. Scalar variables (and t) have explicit coefficient
//! matrices C_s: their columns are `𝒜(X C_s Z)`.
//!
//! **Start and feasibility.** The start is *dual feasible and centred*: the matrix
//! variables at ½I (positive definite) or 0 (free), positive scalars at 1, free ones at 0, t
//! one below the smallest slack, and X = S⁻¹ (so XS = I, μ = 1). S is recomputed from y as
//! `C − F(y)` after every step, so the returned point satisfies every constraint with the
//! slacks S ≻ 0 — the reported t is a margin *that point attains* — and only the primal
//! residual r_p = b − 𝒜(X) is driven to zero.
//!
//! **Stopping.** Solved when ‖r_p‖∞ ≤ tol·max(1, ‖X‖_max) (the residual relative to the
//! primal iterate, as clarabel measures its dual residual) and the gap ⟨X, S⟩ ≤
//! tol·max(1, |t|) (tol = [`LmiSettings::solver_tol`], the same tolerance clarabel is given).
//! The iteration and time limits give `max_iterations` / `max_time` (undecided, never
//! infeasible). A residual that stops decreasing once the gap is met gives `almost_solved`
//! (residual ≤ 10⁻⁶) or `insufficient_progress`; a Schur complement that is not positive
//! definite gives `numerical_error`. On these three [`super::solve`] solves again with
//! clarabel and keeps clarabel's answer when it is `solved`.

use std::time::Instant;

use faer::Par;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use nalgebra::DMatrix;

use super::model::{LmiProblem, MatKind, ScalarKind, Term, Values};
use super::solve::{LmiSettings, LmiSolver, LmiStatus, Solution};

/// One unknown of a matrix variable: the entries (row, col) of its basis matrix that are 1
/// (two for an off-diagonal entry of a symmetric variable).
#[derive(Debug, Clone, Copy)]
struct Unknown {
    pos: [(usize, usize); 2],
    len: usize,
}

impl Unknown {
    fn positions(&self) -> &[(usize, usize)] {
        &self.pos[..self.len]
    }
}

/// A matrix variable's place in y and its unknowns.
#[derive(Debug, Clone)]
struct VarLayout {
    off: usize,
    rows: usize,
    cols: usize,
    symmetric: bool,
    positive: bool,
    unknowns: Vec<Unknown>,
}

/// `w · U B V` with `U` nonzero in rows `row_off..row_off + u.nrows()` (there equal to `u`,
/// p columns) and `V` nonzero in columns `col_off..col_off + v.ncols()` (there `v`, q rows);
/// `B` is the variable (p × q) or, when `transposed`, its transpose.
#[derive(Debug, Clone)]
struct Half {
    var: usize,
    row_off: usize,
    u: DMatrix<f64>,
    col_off: usize,
    v: DMatrix<f64>,
    transposed: bool,
    w: f64,
}

/// `y_col · c` in `F(y)`.
#[derive(Debug, Clone)]
struct ScalarCoeff {
    col: usize,
    c: DMatrix<f64>,
}

/// One PSD block `S = C − F(y) ⪰ 0`.
#[derive(Debug, Clone)]
struct Block {
    dim: usize,
    c: DMatrix<f64>,
    halves: Vec<Half>,
    scalars: Vec<ScalarCoeff>,
    /// `vec(F(e_j))` of every y-column j the block involves, as sparse columns, so that F(y)
    /// and its adjoint are one pass over the nonzeros (`None`: too many; the halves then).
    sparse: Option<SparseMap>,
}

/// Largest number of nonzeros for which a block keeps its [`SparseMap`] (16 MB; the
/// observer LMI (17) at r = 32 has about 1.4·10⁵).
const SPARSE_LIMIT: usize = 1_000_000;

/// Sparse columns `vec(F(e_j))` of one block (column-major vec of the N×N matrix).
#[derive(Debug, Clone)]
struct SparseMap {
    /// The y-column of each stored column.
    cols: Vec<usize>,
    /// Start of column k in `rows`/`vals` (length cols + 1).
    start: Vec<usize>,
    /// Index into vec(F) of each nonzero.
    rows: Vec<usize>,
    /// The (row, column) of each nonzero in F (`rows` split once, not per iteration).
    ab: Vec<(u32, u32)>,
    /// Value of each nonzero.
    vals: Vec<f64>,
}

/// One linear row `s = rhs − Σ coeff·y_col ≥ 0`.
#[derive(Debug, Clone)]
struct LpRow {
    rhs: f64,
    coeffs: Vec<(usize, f64)>,
}

/// The margin program of one (equilibrated) problem in the dual standard form above.
#[derive(Debug, Clone)]
pub(crate) struct MarginProgram {
    m: usize,
    t: usize,
    scalar_off: usize,
    vars: Vec<VarLayout>,
    scalar_kinds: Vec<ScalarKind>,
    blocks: Vec<Block>,
    lp: Vec<LpRow>,
    /// [`DIRECT_SCHUR_FLOPS`] (the tests set it to exercise every Schur path).
    direct_flops: usize,
    /// [`GRAM_SCHUR_DIM`] (likewise).
    gram_dim: usize,
}

fn offsets(sizes: &[usize]) -> Vec<usize> {
    let mut acc = 0;
    sizes
        .iter()
        .map(|s| {
            let o = acc;
            acc += s;
            o
        })
        .collect()
}

/// The [`SparseMap`] of a block, built from its halves (`w U e_α e_βᵀ V` is the outer product
/// of U's column α and V's row β) and scalars, one column at a time; `None` above `limit`
/// nonzeros.
fn sparse_map(b: &Block, vars: &[VarLayout], limit: usize) -> Option<SparseMap> {
    let n = b.dim;
    let mut cols: Vec<usize> = Vec::new();
    for h in &b.halves {
        let v = &vars[h.var];
        cols.extend(v.off..v.off + v.unknowns.len());
    }
    cols.extend(b.scalars.iter().map(|s| s.col));
    cols.sort_unstable();
    cols.dedup();
    let mut map = SparseMap {
        cols: Vec::with_capacity(cols.len()),
        start: vec![0],
        rows: Vec::new(),
        ab: Vec::new(),
        vals: Vec::new(),
    };
    let mut buf = vec![0.0; n * n];
    for &c in &cols {
        for h in &b.halves {
            let v = &vars[h.var];
            if c < v.off || c >= v.off + v.unknowns.len() {
                continue;
            }
            for &(a0, b0) in v.unknowns[c - v.off].positions() {
                let (alpha, beta) = if h.transposed { (b0, a0) } else { (a0, b0) };
                for cc in 0..h.v.ncols() {
                    let vb = h.w * h.v[(beta, cc)];
                    if vb == 0.0 {
                        continue;
                    }
                    let base = (h.col_off + cc) * n + h.row_off;
                    for rr in 0..h.u.nrows() {
                        buf[base + rr] += h.u[(rr, alpha)] * vb;
                    }
                }
            }
        }
        for sc in b.scalars.iter().filter(|sc| sc.col == c) {
            for (i, v) in sc.c.iter().enumerate() {
                buf[i] += v;
            }
        }
        for (i, v) in buf.iter_mut().enumerate() {
            if *v != 0.0 {
                map.rows.push(i);
                // Block dimensions are far below 2³²: the casts are exact.
                map.ab.push(((i % n) as u32, (i / n) as u32));
                map.vals.push(*v);
                *v = 0.0;
            }
        }
        if map.rows.len() > limit {
            return None;
        }
        map.cols.push(c);
        map.start.push(map.rows.len());
    }
    Some(map)
}

/// `m / s` with `s` = ± max |mᵢⱼ|, signed so that the first nonzero entry of the result is
/// positive; `None` for a zero matrix.
fn normalise(m: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    let max = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let first = m.iter().copied().find(|v| *v != 0.0)?;
    let s = if first < 0.0 { -max } else { max };
    Some((m / s, s))
}

/// Whether two matrices agree to 10⁻¹³ in every entry (both normalised to max |·| = 1).
fn close(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    a.shape() == b.shape() && a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() <= 1e-13)
}

/// Merge halves that differ only in their weight: each is normalised (`U`, `V` to max |·| = 1,
/// the factors moved into w), so `(c·I) X A` and `I X (c·A)` are one half (a symmetric
/// variable's `B` and `Bᵀ` are the same unknowns, so its halves are kept untransposed).
/// Halves are merged when their normalised factors agree to 10⁻¹³, a change of the problem
/// far below the solver's tolerance.
fn merge_halves(halves: Vec<Half>) -> Vec<Half> {
    let mut out: Vec<Half> = Vec::with_capacity(halves.len());
    for mut h in halves {
        let (Some((u, su)), Some((v, sv))) = (normalise(&h.u), normalise(&h.v)) else { continue };
        h.u = u;
        h.v = v;
        h.w *= su * sv;
        if let Some(g) = out.iter_mut().find(|g| {
            g.var == h.var
                && g.row_off == h.row_off
                && g.col_off == h.col_off
                && g.transposed == h.transposed
                && close(&g.u, &h.u)
                && close(&g.v, &h.v)
        }) {
            g.w += h.w;
        } else {
            out.push(h);
        }
    }
    out.retain(|h| h.w != 0.0);
    out
}

impl MarginProgram {
    /// The margin program of `p` (validated by the caller) with the bounds of `settings`.
    pub(crate) fn new(p: &LmiProblem, settings: &LmiSettings) -> Self {
        Self::with_sparse_limit(p, settings, SPARSE_LIMIT)
    }

    /// [`MarginProgram::new`] with a block's [`SparseMap`] kept up to `sparse_limit` nonzeros
    /// (tests run both representations).
    fn with_sparse_limit(p: &LmiProblem, settings: &LmiSettings, sparse_limit: usize) -> Self {
        let mut vars = Vec::with_capacity(p.mat_vars.len());
        let mut off = 0;
        for info in &p.mat_vars {
            let symmetric = info.kind != MatKind::Full;
            let unknowns = (0..info.n_unknowns())
                .map(|k| {
                    let (i, j) = info.unknown_position(k);
                    if symmetric && i != j {
                        Unknown { pos: [(i, j), (j, i)], len: 2 }
                    } else {
                        Unknown { pos: [(i, j), (i, j)], len: 1 }
                    }
                })
                .collect();
            vars.push(VarLayout {
                off,
                rows: info.rows,
                cols: info.cols,
                symmetric,
                positive: info.kind == MatKind::SymmetricPositive,
                unknowns,
            });
            off += info.n_unknowns();
        }
        let scalar_off = off;
        let t = scalar_off + p.scalar_vars.len();
        let m = t + 1;

        let mut blocks = Vec::new();
        for lmi in &p.lmis {
            let dim = lmi.dim();
            if dim == 0 {
                continue;
            }
            let offs = offsets(&lmi.sizes);
            let m0 = lmi.constant_part();
            let mut halves = Vec::new();
            for (&(i, j), a) in &lmi.blocks {
                if lmi.sizes[i] == 0 || lmi.sizes[j] == 0 {
                    continue;
                }
                let w = if i == j { 0.5 } else { 1.0 };
                for term in &a.terms {
                    if let Term::Var { var, left, right, transposed } = term {
                        let sym = vars[var.id].symmetric;
                        halves.push(Half {
                            var: var.id,
                            row_off: offs[i],
                            u: left.clone(),
                            col_off: offs[j],
                            v: right.clone(),
                            transposed: *transposed && !sym,
                            w,
                        });
                        halves.push(Half {
                            var: var.id,
                            row_off: offs[j],
                            u: right.transpose(),
                            col_off: offs[i],
                            v: left.transpose(),
                            transposed: !*transposed && !sym,
                            w,
                        });
                    }
                }
            }
            let mut scalars = Vec::new();
            for sid in 0..p.scalar_vars.len() {
                if !lmi.uses_scalar(sid) {
                    continue;
                }
                scalars.push(ScalarCoeff { col: scalar_off + sid, c: lmi.scalar_coeff(sid) });
            }
            scalars.push(ScalarCoeff { col: t, c: DMatrix::identity(dim, dim) });
            blocks.push(Block { dim, c: -m0, halves: merge_halves(halves), scalars, sparse: None });
        }

        let mut lp = Vec::new();
        for (vid, info) in p.mat_vars.iter().enumerate() {
            let k = info.rows;
            match info.kind {
                MatKind::SymmetricPositive if k > 0 => {
                    let half = |w| Half {
                        var: vid,
                        row_off: 0,
                        u: DMatrix::identity(k, k),
                        col_off: 0,
                        v: DMatrix::identity(k, k),
                        transposed: false,
                        w,
                    };
                    // P − tI ⪰ 0: C = 0, F(y) = −P + tI.
                    blocks.push(Block {
                        dim: k,
                        c: DMatrix::zeros(k, k),
                        halves: vec![half(-1.0)],
                        scalars: vec![ScalarCoeff { col: t, c: DMatrix::identity(k, k) }],
                        sparse: None,
                    });
                    // I − P ⪰ 0.
                    blocks.push(Block {
                        dim: k,
                        c: DMatrix::identity(k, k),
                        halves: vec![half(1.0)],
                        scalars: vec![],
                        sparse: None,
                    });
                }
                MatKind::SymmetricPositive => {}
                MatKind::Symmetric | MatKind::Full => {
                    for u in 0..info.n_unknowns() {
                        let col = vars[vid].off + u;
                        lp.push(LpRow { rhs: settings.free_bound, coeffs: vec![(col, 1.0)] });
                        lp.push(LpRow { rhs: settings.free_bound, coeffs: vec![(col, -1.0)] });
                    }
                }
            }
        }
        for (sid, info) in p.scalar_vars.iter().enumerate() {
            let col = scalar_off + sid;
            match info.kind {
                ScalarKind::Positive => {
                    // x − t ≥ 0 and x ≤ x̄.
                    lp.push(LpRow { rhs: 0.0, coeffs: vec![(col, -1.0), (t, 1.0)] });
                    lp.push(LpRow { rhs: settings.scalar_bound, coeffs: vec![(col, 1.0)] });
                }
                ScalarKind::Free => {
                    lp.push(LpRow { rhs: settings.free_bound, coeffs: vec![(col, 1.0)] });
                    lp.push(LpRow { rhs: settings.free_bound, coeffs: vec![(col, -1.0)] });
                }
            }
        }
        lp.push(LpRow { rhs: 1.0, coeffs: vec![(t, 1.0)] });
        for b in &mut blocks {
            b.sparse = sparse_map(b, &vars, sparse_limit);
        }
        let scalar_kinds = p.scalar_vars.iter().map(|s| s.kind).collect();
        Self {
            m,
            t,
            scalar_off,
            vars,
            scalar_kinds,
            blocks,
            lp,
            direct_flops: DIRECT_SCHUR_FLOPS,
            gram_dim: GRAM_SCHUR_DIM,
        }
    }

    /// Number of unknowns (the size of the Schur complement).
    #[cfg(test)]
    pub(crate) fn unknowns(&self) -> usize {
        self.m
    }

    /// The matrix variables at y.
    fn var_values(&self, y: &[f64]) -> Vec<DMatrix<f64>> {
        let mut xs: Vec<DMatrix<f64>> = self.vars.iter().map(|v| DMatrix::zeros(v.rows, v.cols)).collect();
        self.var_values_into(y, &mut xs);
        xs
    }

    /// The matrix variables at y, into `xs` (shaped by [`Self::var_values`]).
    fn var_values_into(&self, y: &[f64], xs: &mut [DMatrix<f64>]) {
        for (v, x) in self.vars.iter().zip(xs) {
            for (k, un) in v.unknowns.iter().enumerate() {
                for &(a, b) in un.positions() {
                    x[(a, b)] = y[v.off + k];
                }
            }
        }
    }

    /// `F_k(y)` of block k into `out` (b.dim square), given the matrix variables at y.
    fn apply_block_into(&self, b: &Block, xs: &[DMatrix<f64>], y: &[f64], out: &mut DMatrix<f64>) {
        out.fill(0.0);
        if let Some(sp) = &b.sparse {
            let o = out.as_mut_slice();
            for (k, &c) in sp.cols.iter().enumerate() {
                let yc = y[c];
                if yc == 0.0 {
                    continue;
                }
                for i in sp.start[k]..sp.start[k + 1] {
                    o[sp.rows[i]] += sp.vals[i] * yc;
                }
            }
            return;
        }
        for h in &b.halves {
            let x = &xs[h.var];
            let prod = if h.transposed { &h.u * x.transpose() * &h.v } else { &h.u * x * &h.v };
            let mut view = out.view_mut((h.row_off, h.col_off), prod.shape());
            view += prod * h.w;
        }
        for s in &b.scalars {
            *out += &s.c * y[s.col];
        }
    }

    /// `g_lᵀ y` of row l.
    fn apply_row(row: &LpRow, y: &[f64]) -> f64 {
        row.coeffs.iter().map(|&(c, g)| g * y[c]).sum()
    }

    /// The slacks at y: `S_k = C_k − F_k(y)` and `s_l = c_l − g_lᵀy`.
    fn slacks(&self, y: &[f64]) -> (Vec<DMatrix<f64>>, Vec<f64>) {
        let mut xs = self.var_values(y);
        let mut s: Vec<DMatrix<f64>> = self.blocks.iter().map(|b| DMatrix::zeros(b.dim, b.dim)).collect();
        let mut sl = vec![0.0; self.lp.len()];
        self.slacks_into(y, &mut xs, &mut s, &mut sl);
        (s, sl)
    }

    /// [`Self::slacks`] into `s`, `sl` (`xs`: scratch shaped by [`Self::var_values`]).
    fn slacks_into(&self, y: &[f64], xs: &mut [DMatrix<f64>], s: &mut [DMatrix<f64>], sl: &mut [f64]) {
        self.var_values_into(y, xs);
        for (b, sk) in self.blocks.iter().zip(s.iter_mut()) {
            self.apply_block_into(b, xs, y, sk);
            sk.zip_apply(&b.c, |f, c| *f = c - *f);
        }
        for (r, v) in self.lp.iter().zip(sl.iter_mut()) {
            *v = r.rhs - Self::apply_row(r, y);
        }
    }

    /// `F(Δy)` of every block and `g_lᵀΔy` of every row (the linear part only; the solve
    /// applies it through [`Self::apply_block_into`]).
    #[cfg(test)]
    fn apply_linear(&self, dy: &[f64]) -> (Vec<DMatrix<f64>>, Vec<f64>) {
        let xs = self.var_values(dy);
        let f = self
            .blocks
            .iter()
            .map(|b| {
                let mut out = DMatrix::zeros(b.dim, b.dim);
                self.apply_block_into(b, &xs, dy, &mut out);
                out
            })
            .collect();
        let fl = self.lp.iter().map(|r| Self::apply_row(r, dy)).collect();
        (f, fl)
    }

    /// Add `tr(F_{k,i} G)` for every unknown i to `out` (G any square matrix of the block's
    /// size; `tr(U B V G) = (V G U)[β, α]` for `B = e_α e_βᵀ`).
    fn adjoint_block(&self, b: &Block, g: &DMatrix<f64>, out: &mut [f64]) {
        if let Some(sp) = &b.sparse {
            // tr(F_j G) = vec(F_j)·vec(G) for a symmetric F_j.
            let gs = g.as_slice();
            for (k, &c) in sp.cols.iter().enumerate() {
                let mut acc = 0.0;
                for i in sp.start[k]..sp.start[k + 1] {
                    acc += sp.vals[i] * gs[sp.rows[i]];
                }
                out[c] += acc;
            }
            return;
        }
        for h in &b.halves {
            let gblk = g.view((h.col_off, h.row_off), (h.v.ncols(), h.u.nrows()));
            let w = &h.v * gblk * &h.u;
            let var = &self.vars[h.var];
            for (k, un) in var.unknowns.iter().enumerate() {
                let mut acc = 0.0;
                for &(a, bb) in un.positions() {
                    acc += if h.transposed { w[(a, bb)] } else { w[(bb, a)] };
                }
                out[var.off + k] += h.w * acc;
            }
        }
        for s in &b.scalars {
            out[s.col] += s.c.iter().zip(g.transpose().iter()).map(|(c, g)| c * g).sum::<f64>();
        }
    }

    /// `𝒜(G, gl)`: the adjoint over every block and row.
    fn adjoint(&self, g: &[DMatrix<f64>], gl: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.m];
        self.adjoint_into(g, gl, &mut out);
        out
    }

    /// [`Self::adjoint`] into `out` (resized to m).
    fn adjoint_into(&self, g: &[DMatrix<f64>], gl: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.m, 0.0);
        for (b, gk) in self.blocks.iter().zip(g) {
            self.adjoint_block(b, gk, out);
        }
        for (row, &x) in self.lp.iter().zip(gl) {
            for &(c, gv) in &row.coeffs {
                out[c] += gv * x;
            }
        }
    }

    /// The Schur complement `M_ij = Σ_k tr(F_{k,i} X_k F_{k,j} Z_k) + Σ_l g_{l,i} d_l g_{l,j}`
    /// (column-major, m × m).
    fn schur(&self, x: &[DMatrix<f64>], z: &[DMatrix<f64>], d: &[f64], scratch: &mut SchurScratch) -> DMatrix<f64> {
        let m = self.m;
        let mut mm = DMatrix::<f64>::zeros(m, m);
        // Pairs of halves, stacked per (variable, variable, transposition) over every block;
        // each stack's length is counted first, so that it is allocated once.
        let mut stacks: Vec<PairStack> = Vec::new();
        let mut counts: Vec<((usize, bool, usize, bool), usize)> = Vec::new();
        // Small blocks take the direct path from their sparse columns (below); the rest
        // their halves.
        let paths: Vec<SchurPath> =
            self.blocks.iter().map(|b| b.schur_path(self.direct_flops, self.gram_dim)).collect();
        let direct: Vec<bool> = paths.iter().map(|p| *p != SchurPath::Halves).collect();
        let SchurScratch { direct: g, gram } = scratch;
        for (((b, xk), zk), path) in self.blocks.iter().zip(x).zip(z).zip(&paths) {
            let Some(sp) = b.sparse.as_ref().filter(|_| *path != SchurPath::Halves) else { continue };
            if !(*path == SchurPath::Gram && gram.add(sp, b.dim, xk, zk, &mut mm)) {
                schur_direct(sp, b.dim, xk, zk, &mut mm, g);
            }
        }
        for (b, _) in self.blocks.iter().zip(&direct).filter(|(_, d)| !**d) {
            for h in &b.halves {
                for g in b.halves.iter().filter(|g| h.var <= g.var) {
                    let key = (h.var, h.transposed, g.var, g.transposed);
                    match counts.iter_mut().find(|c| c.0 == key) {
                        Some(c) => c.1 += 1,
                        None => counts.push((key, 1)),
                    }
                }
            }
        }
        for (((b, xk), zk), _) in self.blocks.iter().zip(x).zip(z).zip(&direct).filter(|(_, d)| !**d) {
            let xu: Vec<DMatrix<f64>> = b.halves.iter().map(|h| xk.columns(h.row_off, h.u.nrows()) * &h.u).collect();
            let zu: Vec<DMatrix<f64>> = b.halves.iter().map(|h| zk.columns(h.row_off, h.u.nrows()) * &h.u).collect();
            for (hi, h) in b.halves.iter().enumerate() {
                for (gi, g) in b.halves.iter().enumerate() {
                    // The blocks of M above the diagonal (variable h ≤ g); mirrored below.
                    if h.var > g.var {
                        continue;
                    }
                    // P = V_h X U_g (q_h × p_g), Q = V_g Z U_h (q_g × p_h).
                    let pm = &h.v * xu[gi].rows(h.col_off, h.v.ncols()) * (h.w * g.w);
                    let qm = &g.v * zu[hi].rows(g.col_off, g.v.ncols());
                    let key = (h.var, h.transposed, g.var, g.transposed);
                    let st = match stacks.iter().position(|s| s.key == key) {
                        Some(i) => &mut stacks[i],
                        None => {
                            let pairs = counts.iter().find(|c| c.0 == key).map_or(1, |c| c.1);
                            stacks.push(PairStack {
                                key,
                                q_h: pm.nrows(),
                                q_g: qm.nrows(),
                                p_rows: pm.len(),
                                q_rows: qm.len(),
                                p: Vec::with_capacity(pairs * pm.len()),
                                q: Vec::with_capacity(pairs * qm.len()),
                            });
                            let last = stacks.len() - 1;
                            &mut stacks[last]
                        }
                    };
                    st.p.extend_from_slice(pm.as_slice());
                    st.q.extend_from_slice(qm.as_slice());
                }
            }
        }
        // T = Σ_pairs vec(P) vec(Q)ᵀ in one product per stack, then read into M.
        for st in stacks {
            let k = st.p.len() / st.p_rows.max(1);
            let pm = DMatrix::from_vec(st.p_rows, k, st.p);
            let qm = DMatrix::from_vec(st.q_rows, k, st.q);
            let t = pm * qm.transpose();
            let (vh, th, vg, tg) = st.key;
            gather_pair(&mut mm, m, &self.vars[vh], th, &self.vars[vg], tg, &t, st.q_h, st.q_g);
        }
        for (((b, xk), zk), _) in self.blocks.iter().zip(x).zip(z).zip(&direct).filter(|(_, d)| !**d) {
            // Scalar columns: M[:, s] = 𝒜_k(X C_s Z).
            for s in &b.scalars {
                let y = xk * &s.c * zk;
                let mut col = vec![0.0; m];
                self.adjoint_block(b, &y, &mut col);
                for (i, v) in col.iter().enumerate() {
                    if *v == 0.0 {
                        continue;
                    }
                    mm[(i, s.col)] += v;
                    if i < self.scalar_off {
                        mm[(s.col, i)] += v;
                    }
                }
            }
        }
        // Mirror the matrix-variable blocks computed above the diagonal (v < v').
        for (a, va) in self.vars.iter().enumerate() {
            for vb in &self.vars[a + 1..] {
                for i in 0..va.unknowns.len() {
                    for j in 0..vb.unknowns.len() {
                        let v = mm[(va.off + i, vb.off + j)];
                        mm[(vb.off + j, va.off + i)] = v;
                    }
                }
            }
        }
        for (row, &dl) in self.lp.iter().zip(d) {
            for &(ci, gi) in &row.coeffs {
                for &(cj, gj) in &row.coeffs {
                    mm[(ci, cj)] += dl * gi * gj;
                }
            }
        }
        mm
    }
}

/// Work (N²·nnz) up to which a block's Schur contributions are formed directly from its
/// sparse columns ([`schur_direct`]) rather than from pairs of its halves: the tiny blocks of
/// small plants' criteria (Jensen at n = 2, N = 4: 30 % less time per solve; Wirtinger,
/// N = 6: 8 %; at N = 10 the two are even; the observer LMI (17) at r = 8, N = 16, and the
/// one-half bound blocks are faster by halves).
const DIRECT_SCHUR_FLOPS: usize = 20_000;

/// Largest block dimension whose Schur contributions are the Gram matrix of [`GramScratch`]
/// when the direct path's work is above [`DIRECT_SCHUR_FLOPS`]: the Wirtinger criteria at
/// n = 2 (N = 10, 47 unknowns) take 6 % less time per solve than by halves; the observer
/// LMI (17) at r = 8 (N = 16) took 4.3 ms by halves and 6.9 ms by Gram matrices, so 16 is
/// above the threshold.
const GRAM_SCHUR_DIM: usize = 12;

/// Largest single-half block (a variable's bound) on the direct Schur path: route A's design
/// (bounds of 6 × 6 and 2 × 2) 3 % faster on one thread than by halves; the observer LMI (17)
/// at r = 8 (bounds of 8 × 8) took 2.30 ms direct against 1.87 ms by halves.
const DIRECT_BOUND_DIM: usize = 6;

/// How one block's Schur contributions are formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SchurPath {
    /// [`schur_direct`].
    Direct,
    /// [`GramScratch::add`].
    Gram,
    /// Pairs of halves ([`MarginProgram::schur`]).
    Halves,
}

impl Block {
    /// Whether this block's Schur contributions take [`schur_direct`]: work at most `limit`,
    /// and more than one half or at most [`DIRECT_BOUND_DIM`] rows (a variable's bounds
    /// `P − tI`, `I − P`, one half each: the halves' path costs such a block one small product
    /// pair, which wins from 8 × 8 up, while at n = 2 its set-up outweighs the product).
    fn direct_schur(&self, limit: usize) -> bool {
        (self.halves.len() != 1 || self.dim <= DIRECT_BOUND_DIM)
            && self.sparse.as_ref().is_some_and(|sp| sp.rows.len().saturating_mul(self.dim * self.dim) <= limit)
    }

    /// The path of this block: direct within `direct_flops`, else the Gram matrix up to
    /// dimension `gram_dim` (more than one half and its sparse columns kept), else halves.
    fn schur_path(&self, direct_flops: usize, gram_dim: usize) -> SchurPath {
        if self.direct_schur(direct_flops) {
            SchurPath::Direct
        } else if self.halves.len() != 1 && self.dim <= gram_dim && self.sparse.is_some() {
            SchurPath::Gram
        } else {
            SchurPath::Halves
        }
    }
}

/// Scratch of the Gram path: with X = L_x L_xᵀ and Z = L_z L_zᵀ (Cholesky factors),
/// `tr(F_i X F_j Z) = ⟨L_zᵀ F_i L_x, L_zᵀ F_j L_x⟩` (F symmetric), so one block's entries of M
/// are the Gram matrix BᵀB of the columns `vec(L_zᵀ F_j L_x)` of B (N² × m_k). B is one
/// product `L_zᵀ [T_1 … T_m]` with `T_j = F_j L_x` read from F_j's nonzeros (≤ N each): work
/// N·nnz + N³m_k + N²m_k² (a triangular factor times T, and the lower triangle of BᵀB), all
/// but the first in faer's dense products.
/// Scratch of [`MarginProgram::schur`], kept across iterations: the direct path's
/// `X F_j Z` and the Gram path's buffers.
#[derive(Default)]
struct SchurScratch {
    direct: Vec<f64>,
    gram: GramScratch,
}

#[derive(Default)]
struct GramScratch {
    t: Vec<f64>,
    b: Vec<f64>,
    g: Vec<f64>,
    /// The lower Cholesky factors of X and Z (strict upper triangle zero).
    lx: DMatrix<f64>,
    lz: DMatrix<f64>,
}

/// Make `a` n × n (contents unspecified), reallocating only when its shape differs
/// (nalgebra's `resize_mut` reallocates on every call).
fn square(a: &mut DMatrix<f64>, n: usize) {
    if a.shape() != (n, n) {
        *a = DMatrix::zeros(n, n);
    }
}

/// `l` ← the lower Cholesky factor of the symmetric `a` (lower triangle read), its strict
/// upper triangle zero; false when `a` is not numerically positive definite.
fn lower_factor_into(l: &mut DMatrix<f64>, a: &DMatrix<f64>) -> bool {
    let n = a.nrows();
    square(l, n);
    l.copy_from(a);
    if !cholesky_lower_in_place(l.as_mut_slice(), n) {
        return false;
    }
    let ls = l.as_mut_slice();
    for j in 1..n {
        ls[j * n..j * n + j].fill(0.0);
    }
    true
}

impl GramScratch {
    /// Add the block's `M_ij` for every pair of its y-columns to `mm`; false (nothing added)
    /// when X or Z has no Cholesky factor (the caller then takes the direct path).
    fn add(&mut self, sp: &SparseMap, n: usize, x: &DMatrix<f64>, z: &DMatrix<f64>, mm: &mut DMatrix<f64>) -> bool {
        if !(lower_factor_into(&mut self.lx, x) && lower_factor_into(&mut self.lz, z)) {
            return false;
        }
        let (lx, lz) = (&self.lx, &self.lz);
        let mk = sp.cols.len();
        // T (N × N·m_k): block j is T_j = F_j L_x, T_j[a, r] = Σ_b F_j[a, b] L_x[b, r].
        self.t.clear();
        self.t.resize(n * n * mk, 0.0);
        let ls = lx.as_slice();
        for kj in 0..mk {
            let tj = &mut self.t[kj * n * n..(kj + 1) * n * n];
            for idx in sp.start[kj]..sp.start[kj + 1] {
                let ((a, b), v) = (sp.ab[idx], sp.vals[idx]);
                let (a, b) = (a as usize, b as usize);
                // L_x[b, r] is nonzero for r ≤ b only.
                for r in 0..=b {
                    tj[r * n + a] += v * ls[r * n + b];
                }
            }
        }
        // B = L_zᵀ T: block j is L_zᵀ F_j L_x, whose vec is column j of B read as N² × m_k.
        // Overwritten whole by the product (Accum::Replace): sized, not cleared.
        self.b.resize(n * n * mk, 0.0);
        let lzf = faer::MatRef::from_column_major_slice(lz.as_slice(), n, n);
        let tf = faer::MatRef::from_column_major_slice(&self.t, n, n * mk);
        let bf = faer::MatMut::from_column_major_slice_mut(&mut self.b, n, n * mk);
        let (rect, upper, lower) =
            (BlockStructure::Rectangular, BlockStructure::TriangularUpper, BlockStructure::TriangularLower);
        triangular::matmul(bf, rect, faer::Accum::Replace, lzf.transpose(), upper, tf, rect, 1.0, Par::Seq);
        // BᵀB is symmetric: its lower triangle only, mirrored into M.
        // Its lower triangle is overwritten (Accum::Replace) and only that is read.
        self.g.resize(mk * mk, 0.0);
        let bm = faer::MatRef::from_column_major_slice(&self.b, n * n, mk);
        let gf = faer::MatMut::from_column_major_slice_mut(&mut self.g, mk, mk);
        triangular::matmul(gf, lower, faer::Accum::Replace, bm.transpose(), rect, bm, rect, 1.0, Par::Seq);
        for (kj, &cj) in sp.cols.iter().enumerate() {
            mm[(cj, cj)] += self.g[kj * mk + kj];
            for (ki, &ci) in sp.cols.iter().enumerate().skip(kj + 1) {
                let v = self.g[kj * mk + ki];
                mm[(ci, cj)] += v;
                mm[(cj, ci)] += v;
            }
        }
        true
    }
}

/// Add one block's `M_ij = tr(F_i X F_j Z) = ⟨vec F_i, vec(X F_j Z)⟩` (F symmetric) for
/// every pair of its y-columns to `mm`, from its sparse columns: `X F_j Z = Σ v·X[:, a] Z[b, :]`
/// over the nonzeros `F_j[a, b] = v`, then one pass over the nonzeros of each F_i. Work
/// N²·nnz + m_k·nnz for N = dim, nnz the block's nonzeros, m_k its columns; `g` is scratch.
fn schur_direct(sp: &SparseMap, n: usize, x: &DMatrix<f64>, z: &DMatrix<f64>, mm: &mut DMatrix<f64>, g: &mut Vec<f64>) {
    let (xs, zs) = (x.as_slice(), z.as_slice());
    for (kj, &cj) in sp.cols.iter().enumerate() {
        g.clear();
        g.resize(n * n, 0.0);
        for idx in sp.start[kj]..sp.start[kj + 1] {
            let ((a, b), v) = (sp.ab[idx], sp.vals[idx]);
            let (a, b) = (a as usize, b as usize);
            let xa = &xs[a * n..(a + 1) * n];
            for col in 0..n {
                let zb = v * zs[col * n + b];
                if zb == 0.0 {
                    continue;
                }
                for (gv, xv) in g[col * n..(col + 1) * n].iter_mut().zip(xa) {
                    *gv += xv * zb;
                }
            }
        }
        for (ki, &ci) in sp.cols.iter().enumerate() {
            let acc: f64 = (sp.start[ki]..sp.start[ki + 1]).map(|idx| sp.vals[idx] * g[sp.rows[idx]]).sum();
            mm[(ci, cj)] += acc;
        }
    }
}

/// The pairs of halves of one (variable h, transposed, variable g, transposed) combination:
/// `vec(w_h w_g P)` and `vec(Q)` of every pair, column after column.
struct PairStack {
    key: (usize, bool, usize, bool),
    q_h: usize,
    q_g: usize,
    p_rows: usize,
    q_rows: usize,
    p: Vec<f64>,
    q: Vec<f64>,
}

/// Add `Σ T[β + γ q_h, δ + α q_g]` over the basis entries (α,β) of every unknown i of `vh` and
/// (γ,δ) of every unknown j of `vg` to `M[vh.off + i, vg.off + j]` (column-major, leading
/// dimension `ld`), where `T = Σ_pairs vec(P) vec(Q)ᵀ`, i.e. `T[(β,γ),(δ,α)] = Σ P[β,γ] Q[δ,α]`.
/// A transposed half reads its unknowns' entries swapped.
#[allow(clippy::too_many_arguments)]
fn gather_pair(
    mm: &mut DMatrix<f64>,
    ld: usize,
    vh: &VarLayout,
    th: bool,
    vg: &VarLayout,
    tg: bool,
    t: &DMatrix<f64>,
    q_h: usize,
    q_g: usize,
) {
    let tr = t.nrows();
    let ts = t.as_slice();
    let out = mm.as_mut_slice();
    for (j, ug) in vg.unknowns.iter().enumerate() {
        let col = (vg.off + j) * ld + vh.off;
        for (i, uh) in vh.unknowns.iter().enumerate() {
            let mut acc = 0.0;
            for &(a0, b0) in uh.positions() {
                let (alpha, beta) = if th { (b0, a0) } else { (a0, b0) };
                for &(c0, d0) in ug.positions() {
                    let (gamma, delta) = if tg { (d0, c0) } else { (c0, d0) };
                    acc += ts[(delta + alpha * q_g) * tr + beta + gamma * q_h];
                }
            }
            out[col + i] += acc;
        }
    }
}

/// Largest Schur complement factored by [`cholesky_lower_in_place`]; above it faer's blocked
/// LLᵀ is faster. Measured per solve (2-core EPYC, interleaved runs): the observer LMI (17)
/// at r = 4 (m = 21) 0.50 → 0.45 ms, r = 8 (m = 73) 2.15 → 2.05 ms, the Wirtinger + RCC
/// criterion at n = 2 (m = 47) 1.95 → 1.83 ms; at r = 16 (m = 273) faer's 20.7 ms beat 27.9 ms.
const SMALL_CHOLESKY_DIM: usize = 128;

/// A dense Cholesky factor of a symmetric positive definite matrix: plain left-looking
/// loops up to [`SMALL_CHOLESKY_DIM`], faer's LLᵀ (sequential) above.
struct DenseCholesky {
    l: DMatrix<f64>,
}

impl DenseCholesky {
    /// Factor `a` (its lower triangle); `None` if it is not numerically positive definite.
    fn new(mut a: DMatrix<f64>) -> Option<Self> {
        let n = a.nrows();
        if n <= SMALL_CHOLESKY_DIM {
            return cholesky_lower_in_place(a.as_mut_slice(), n).then_some(Self { l: a });
        }
        let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
        let mut buf = MemBuffer::new(req);
        let stack = MemStack::new(&mut buf);
        let view = faer::MatMut::from_column_major_slice_mut(a.as_mut_slice(), n, n);
        llt::factor::cholesky_in_place(view, Default::default(), Par::Seq, stack, Default::default()).ok()?;
        Some(Self { l: a })
    }

    /// Solve `A x = rhs` in place.
    fn solve(&self, rhs: &mut [f64]) {
        let n = self.l.nrows();
        if n <= SMALL_CHOLESKY_DIM {
            let l = self.l.as_slice();
            // L z = rhs (forward, by columns), then Lᵀ x = z (backward, by dot products).
            for j in 0..n {
                let zj = rhs[j] / l[j * n + j];
                rhs[j] = zj;
                for (r, lv) in rhs[j + 1..n].iter_mut().zip(&l[j * n + j + 1..(j + 1) * n]) {
                    *r -= lv * zj;
                }
            }
            for j in (0..n).rev() {
                let dot: f64 = l[j * n + j + 1..(j + 1) * n].iter().zip(&rhs[j + 1..n]).map(|(a, b)| a * b).sum();
                rhs[j] = (rhs[j] - dot) / l[j * n + j];
            }
            return;
        }
        let l = faer::MatRef::from_column_major_slice(self.l.as_slice(), n, n);
        let r = faer::MatMut::from_column_major_slice_mut(rhs, n, 1);
        let mut buf = MemBuffer::new(llt::solve::solve_in_place_scratch::<f64>(n, 1, Par::Seq));
        llt::solve::solve_in_place(l, r, Par::Seq, MemStack::new(&mut buf));
    }
}

/// The lower Cholesky factor of the symmetric `a` (n × n, column-major, lower triangle read)
/// in place, left-looking by columns (column j less the multiples of the columns before it:
/// contiguous axpys the compiler vectorises); false when a pivot is not positive (or NaN).
/// The strict upper triangle is left as it was.
fn cholesky_lower_in_place(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let (done, rest) = a.split_at_mut(j * n);
        let cj = &mut rest[j..n];
        for k in 0..j {
            let ajk = done[k * n + j];
            if ajk == 0.0 {
                continue;
            }
            for (c, v) in cj.iter_mut().zip(&done[k * n + j..(k + 1) * n]) {
                *c -= v * ajk;
            }
        }
        let d = cj[0];
        if !(d > 0.0) {
            return false;
        }
        let l = d.sqrt();
        let inv = 1.0 / l;
        cj[0] = l;
        for c in cj[1..].iter_mut() {
            *c *= inv;
        }
    }
    true
}

/// Whether `m + a·d` (symmetric, lower triangle read) is numerically positive definite: an
/// unpivoted Cholesky factorisation of it in `buf` (same shape) succeeds, every pivot > 0 —
/// the test `nalgebra::Cholesky::new` makes, without allocating ([`cholesky_lower_in_place`]).
fn positive_definite(buf: &mut DMatrix<f64>, m: &DMatrix<f64>, d: &DMatrix<f64>, a: f64) -> bool {
    let n = m.nrows();
    let (ms, ds) = (m.as_slice(), d.as_slice());
    let b = buf.as_mut_slice();
    for j in 0..n {
        for i in j..n {
            b[j * n + i] = ms[j * n + i] + a * ds[j * n + i];
        }
    }
    cholesky_lower_in_place(b, n)
}

/// `A ← ½(A + Aᵀ)` (square A), in place.
fn sym_in_place(a: &mut DMatrix<f64>) {
    let n = a.nrows();
    for j in 0..n {
        for i in j + 1..n {
            let v = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = v;
            a[(j, i)] = v;
        }
    }
}

/// Largest α with `x + α Δx ≥ 0`.
fn max_step_lp(x: &[f64], dx: &[f64]) -> f64 {
    x.iter().zip(dx).filter(|(_, d)| **d < 0.0).map(|(x, d)| -x / d).fold(f64::INFINITY, f64::min)
}

/// `Σ tr(X_k S_k) + Σ x_l s_l`.
fn inner(x: &[DMatrix<f64>], s: &[DMatrix<f64>], xl: &[f64], sl: &[f64]) -> f64 {
    x.iter().zip(s).map(|(a, b)| a.dot(b)).sum::<f64>() + xl.iter().zip(sl).map(|(a, b)| a * b).sum::<f64>()
}

/// Largest block dimension whose products and factors in an iteration are plain loops
/// ([`gemm_small`], [`inverse_into`]); above it nalgebra's (packed gemm, its Cholesky).
const SMALL_BLOCK_DIM: usize = 32;

/// `C ← α·A·B + β·C` (column-major; C already m × n): plain loops, vectorised over the rows,
/// with no packing and no allocation when every dimension is at most [`SMALL_BLOCK_DIM`]
/// (an iteration's blocks: a packed gemm's set-up and buffer cost more than such a
/// product); nalgebra's gemm above.
fn gemm_small(c: &mut DMatrix<f64>, alpha: f64, a: &DMatrix<f64>, b: &DMatrix<f64>, beta: f64) {
    let (m, k, n) = (a.nrows(), a.ncols(), b.ncols());
    if m.max(k).max(n) > SMALL_BLOCK_DIM {
        c.gemm(alpha, a, b, beta);
        return;
    }
    let (av, bv) = (a.as_slice(), b.as_slice());
    let cv = c.as_mut_slice();
    for j in 0..n {
        let cj = &mut cv[j * m..(j + 1) * m];
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            cj.iter_mut().for_each(|v| *v *= beta);
        }
        for p in 0..k {
            let w = alpha * bv[j * k + p];
            if w == 0.0 {
                continue;
            }
            for (cv, av) in cj.iter_mut().zip(&av[p * m..(p + 1) * m]) {
                *cv += w * av;
            }
        }
    }
}

/// `z` ← S⁻¹, symmetric, for a symmetric positive definite `s` (lower triangle read), with
/// `l` as scratch; false when S is not numerically positive definite (no pivot > 0). Up to
/// [`SMALL_BLOCK_DIM`]: S = LLᵀ, L⁻¹ by forward substitution, S⁻¹ = L⁻ᵀL⁻¹ (its lower
/// triangle, mirrored), all in place; above it nalgebra's Cholesky inverse, symmetrised.
fn inverse_into(z: &mut DMatrix<f64>, l: &mut DMatrix<f64>, s: &DMatrix<f64>) -> bool {
    let n = s.nrows();
    if n > SMALL_BLOCK_DIM {
        let Some(c) = nalgebra::Cholesky::new(s.clone()) else { return false };
        *z = c.inverse();
        sym_in_place(z);
        // nalgebra takes the square root of a NaN pivot: refuse what is not finite.
        return z.iter().all(|v| v.is_finite());
    }
    if !lower_factor_into(l, s) {
        return false;
    }
    // L⁻¹ in place (lower triangular), column by column: L⁻¹[j, j] = 1/L[j, j] and, for
    // i > j, L⁻¹[i, j] = −(Σ_{j≤k<i} L[i, k] L⁻¹[k, j]) / L[i, i].
    let lv = l.as_mut_slice();
    for j in 0..n {
        lv[j * n + j] = 1.0 / lv[j * n + j];
        for i in j + 1..n {
            let mut acc = 0.0;
            for k in j..i {
                acc += lv[k * n + i] * lv[j * n + k];
            }
            lv[j * n + i] = -acc / lv[i * n + i];
        }
    }
    // Z[i, j] = Σ_{k ≥ max(i, j)} L⁻¹[k, i] L⁻¹[k, j] (i ≥ j): dot products of columns.
    square(z, n);
    let zv = z.as_mut_slice();
    for j in 0..n {
        for i in j..n {
            let acc: f64 = lv[j * n + i..(j + 1) * n].iter().zip(&lv[i * n + i..(i + 1) * n]).map(|(a, b)| a * b).sum();
            zv[j * n + i] = acc;
            zv[i * n + j] = acc;
        }
    }
    true
}

/// `z_k ← S_k⁻¹` for every block ([`inverse_into`]); false when a slack is not positive
/// definite (`z` then partly overwritten).
fn factor_slacks_into(z: &mut [DMatrix<f64>], l: &mut DMatrix<f64>, s: &[DMatrix<f64>]) -> bool {
    z.iter_mut().zip(s).all(|(zk, sk)| inverse_into(zk, l, sk))
}

/// Primal residual (‖·‖∞) below which a direction is refined against the operator.
const REFINE_BELOW: f64 = 1e-6;

/// One search direction: ΔX, Δx, Δy, ΔS, Δs.
#[derive(Clone)]
struct Direction {
    dx: Vec<DMatrix<f64>>,
    dxl: Vec<f64>,
    dy: Vec<f64>,
    ds: Vec<DMatrix<f64>>,
    dsl: Vec<f64>,
}

impl Direction {
    /// Zeros shaped like the program's blocks, rows and unknowns.
    fn zeros(prog: &MarginProgram) -> Self {
        Self {
            dx: prog.zero_blocks(),
            dxl: vec![0.0; prog.lp.len()],
            dy: vec![0.0; prog.m],
            ds: prog.zero_blocks(),
            dsl: vec![0.0; prog.lp.len()],
        }
    }
}

/// The buffers of one interior-point solve, allocated once: every iteration's directions,
/// residuals and trial slacks are written into them, so the iteration itself allocates only
/// in the Schur complement's scratch.
struct Work {
    /// R = σμZ − X − corr per block, and its rows.
    r: Vec<DMatrix<f64>>,
    rl: Vec<f64>,
    /// Products of one block (X ΔS, ΔX ΔS).
    prod: Vec<DMatrix<f64>>,
    /// The matrix variables of a y (or Δy).
    xs: Vec<DMatrix<f64>>,
    /// 𝒜 of something, and the refinement's correction.
    adj: Vec<f64>,
    delta: Vec<f64>,
    /// A refined direction under test.
    trial: Direction,
    /// Cholesky scratch of [`inverse_into`].
    l: DMatrix<f64>,
    /// The Schur complement's scratch.
    schur: SchurScratch,
}

impl Work {
    fn new(prog: &MarginProgram) -> Self {
        Self {
            r: prog.zero_blocks(),
            rl: vec![0.0; prog.lp.len()],
            prod: prog.zero_blocks(),
            xs: prog.vars.iter().map(|v| DMatrix::zeros(v.rows, v.cols)).collect(),
            adj: vec![0.0; prog.m],
            delta: vec![0.0; prog.m],
            trial: Direction::zeros(prog),
            l: DMatrix::zeros(0, 0),
            schur: SchurScratch::default(),
        }
    }
}

impl MarginProgram {
    /// One zero matrix per PSD block, shaped like it (the buffers of [`Direction`], [`Work`]).
    fn zero_blocks(&self) -> Vec<DMatrix<f64>> {
        self.blocks.iter().map(|b| DMatrix::zeros(b.dim, b.dim)).collect()
    }

    /// ΔS = −F(Δy), Δs = −gᵀΔy, ΔX = R − X ΔS Z and Δx = r_l − x Δs / s of `out.dy`, into
    /// `out` (R in `w.r`).
    fn finish_into(
        &self,
        w: &mut Work,
        out: &mut Direction,
        x: &[DMatrix<f64>],
        xl: &[f64],
        sl: &[f64],
        z: &[DMatrix<f64>],
    ) {
        self.var_values_into(&out.dy, &mut w.xs);
        for (k, b) in self.blocks.iter().enumerate() {
            self.apply_block_into(b, &w.xs, &out.dy, &mut out.ds[k]);
            out.ds[k].neg_mut();
            // R − X ΔS Z by two in-place products.
            gemm_small(&mut w.prod[k], 1.0, &x[k], &out.ds[k], 0.0);
            out.dx[k].copy_from(&w.r[k]);
            gemm_small(&mut out.dx[k], -1.0, &w.prod[k], &z[k], 1.0);
        }
        for (l, row) in self.lp.iter().enumerate() {
            out.dsl[l] = -Self::apply_row(row, &out.dy);
            out.dxl[l] = w.rl[l] - xl[l] * out.dsl[l] / sl[l];
        }
    }

    /// The HKM direction for target σμ and second-order correction `corr` (of the
    /// predictor), into `out`.
    #[allow(clippy::too_many_arguments)]
    fn direction(
        &self,
        w: &mut Work,
        out: &mut Direction,
        chol: &DenseCholesky,
        rp: &[f64],
        x: &[DMatrix<f64>],
        xl: &[f64],
        sl: &[f64],
        z: &[DMatrix<f64>],
        sigma_mu: f64,
        corr: Option<&Direction>,
        defect_floor: f64,
    ) {
        // R = σμ Z − X − corr, corr = ΔX_a ΔS_a Z (blocks), Δx_a Δs_a / s (rows).
        for k in 0..self.blocks.len() {
            let rk = &mut w.r[k];
            rk.zip_zip_apply(&z[k], &x[k], |r, z, x| *r = sigma_mu * z - x);
            if let Some(c) = corr {
                gemm_small(&mut w.prod[k], 1.0, &c.dx[k], &c.ds[k], 0.0);
                gemm_small(rk, -1.0, &w.prod[k], &z[k], 1.0);
            }
        }
        for l in 0..self.lp.len() {
            let mut v = sigma_mu / sl[l] - xl[l];
            if let Some(c) = corr {
                v -= c.dxl[l] * c.dsl[l] / sl[l];
            }
            w.rl[l] = v;
        }
        let mut ar = std::mem::take(&mut w.adj);
        self.adjoint_into(&w.r, &w.rl, &mut ar);
        for ((d, a), b) in out.dy.iter_mut().zip(rp).zip(&ar) {
            *d = a - b;
        }
        w.adj = ar;
        chol.solve(&mut out.dy);
        // ΔS, ΔX of a Δy; then iterative refinement against the operator itself (not M):
        // the defect r_p − 𝒜(ΔX) is what the step leaves of the primal residual, and near the
        // optimum M is ill-conditioned enough for one solve to leave it above the tolerance.
        self.finish_into(w, out, x, xl, sl, z);
        let norm = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        // Refined only where it matters: once the residual is small, rounding in the solve
        // is of its order (early on the defect is 10⁻¹² of a residual of order 1).
        // An infinite `defect_floor` asks for no refinement (the predictor's).
        if norm(rp) > REFINE_BELOW || defect_floor == f64::INFINITY {
            out.dx.iter_mut().for_each(sym_in_place);
            return;
        }
        // The defect of `out` in w.delta.
        let defect = |prog: &Self, d: &Direction, adj: &mut Vec<f64>, into: &mut Vec<f64>| {
            prog.adjoint_into(&d.dx, &d.dxl, adj);
            for ((o, r), a) in into.iter_mut().zip(rp).zip(adj.iter()) {
                *o = r - a;
            }
        };
        let (mut adj, mut cur_defect) = (std::mem::take(&mut w.adj), std::mem::take(&mut w.delta));
        defect(self, out, &mut adj, &mut cur_defect);
        let mut next_defect = vec![0.0; self.m];
        for _ in 0..3 {
            let before = norm(&cur_defect);
            // Refining is pointless below `defect_floor`: a defect that small leaves the next
            // iterate's primal residual far inside the stopping tolerance.
            if before <= 1e-3 * norm(rp).max(1e-300) || before <= defect_floor {
                break;
            }
            let mut trial = std::mem::replace(
                &mut w.trial,
                Direction { dx: Vec::new(), dxl: Vec::new(), dy: Vec::new(), ds: Vec::new(), dsl: Vec::new() },
            );
            trial.dy.copy_from_slice(&cur_defect);
            chol.solve(&mut trial.dy);
            for (t, d) in trial.dy.iter_mut().zip(&out.dy) {
                *t += d;
            }
            self.finish_into(w, &mut trial, x, xl, sl, z);
            defect(self, &trial, &mut adj, &mut next_defect);
            let better = norm(&next_defect) < before;
            if better {
                std::mem::swap(out, &mut trial);
                std::mem::swap(&mut cur_defect, &mut next_defect);
            }
            w.trial = trial;
            if !better {
                break;
            }
        }
        w.adj = adj;
        w.delta = cur_defect;
        out.dx.iter_mut().for_each(sym_in_place);
    }

    /// The largest of `reach`, `reach·q`, `reach·q²`, … (below the linear rows' limit) that
    /// keeps every block of X + αΔX (and of S + αΔS) positive definite.
    #[allow(clippy::too_many_arguments)]
    fn shrunk_steps(
        &self,
        x: &[DMatrix<f64>],
        s: &[DMatrix<f64>],
        xl: &[f64],
        sl: &[f64],
        d: &Direction,
        reach: f64,
        q: f64,
    ) -> (f64, f64) {
        let shrink = |start: f64, m: &[DMatrix<f64>], dm: &[DMatrix<f64>]| {
            let mut a = start.min(reach);
            // One buffer per block for every attempt (the attempts allocate nothing).
            let mut buf = DMatrix::zeros(0, 0);
            for (mk, dk) in m.iter().zip(dm) {
                square(&mut buf, mk.nrows());
                let mut tries = 0;
                while tries < 400 && !positive_definite(&mut buf, mk, dk, a) {
                    a *= q;
                    tries += 1;
                }
                if tries == 400 {
                    return 0.0;
                }
            }
            a
        };
        (shrink(max_step_lp(xl, &d.dxl), x, &d.dx), shrink(max_step_lp(sl, &d.dsl), s, &d.ds))
    }

    /// The start of the module doc without t: positive-definite variables at ½I (strictly
    /// between tI and I), free ones at 0, positive scalars at 1, free ones at 0.
    fn start(&self) -> Vec<f64> {
        let mut y = vec![0.0; self.m];
        for v in &self.vars {
            if v.positive {
                for (k, un) in v.unknowns.iter().enumerate() {
                    if un.len == 1 && un.pos[0].0 == un.pos[0].1 {
                        y[v.off + k] = 0.5;
                    }
                }
            }
        }
        for (sid, kind) in self.scalar_kinds.iter().enumerate() {
            if *kind == ScalarKind::Positive {
                y[self.scalar_off + sid] = 1.0;
            }
        }
        y
    }
}

/// Solve the margin program of `p` (validated and equilibrated by the caller). Every outcome
/// is data: a [`Solution`] whose status says how the iteration ended.
pub(crate) fn solve_margin_program(p: &LmiProblem, settings: &LmiSettings) -> Solution {
    let started = Instant::now();
    let prog = MarginProgram::new(p, settings);
    let mut y = prog.start();
    let (s0, sl0) = prog.slacks(&y);
    // t one below the smallest slack of the constraints t enters (with coefficient 1).
    let mut smallest = 0.0f64;
    for (b, sk) in prog.blocks.iter().zip(&s0) {
        if b.scalars.iter().any(|s| s.col == prog.t) {
            // Bounded iterations: NaN when they do not converge (then there is no start).
            let e = crate::linalg::min_sym_eig(sk);
            if e.is_nan() {
                return Solution::failed(
                    p,
                    LmiStatus::NumericalError,
                    "interior-point start: the eigenvalues of a slack did not converge".into(),
                );
            }
            smallest = smallest.min(e);
        }
    }
    for (row, &s) in prog.lp.iter().zip(&sl0) {
        if row.coeffs.iter().any(|&(c, g)| c == prog.t && g > 0.0) {
            smallest = smallest.min(s);
        }
    }
    if !smallest.is_finite() {
        return Solution::failed(p, LmiStatus::NumericalError, "interior-point start: non-finite slack".into());
    }
    y[prog.t] = smallest - 1.0;
    let (mut s, mut sl) = prog.slacks(&y);
    let mut w = Work::new(&prog);
    // Z = S⁻¹ of the iterate, and the trial point of a dual step.
    let mut z: Vec<DMatrix<f64>> = s.clone();
    if !factor_slacks_into(&mut z, &mut w.l, &s) {
        return Solution::failed(
            p,
            LmiStatus::NumericalError,
            "interior-point start: a slack is not positive definite".into(),
        );
    }
    let (mut yn, mut sn, mut sln, mut zn) = (y.clone(), s.clone(), sl.clone(), z.clone());
    let (mut pred, mut dir) = (Direction::zeros(&prog), Direction::zeros(&prog));
    let (mut ax, mut rp, mut d) = (vec![0.0; prog.m], vec![0.0; prog.m], vec![0.0; prog.lp.len()]);
    let mut x: Vec<DMatrix<f64>> = z.clone();
    let mut xl: Vec<f64> = sl.iter().map(|v| 1.0 / v).collect();
    // Scaled so that the t-component of 𝒜(X) is already b_t = 1 (still centred: XS = I/τ).
    let tau = prog.adjoint(&x, &xl)[prog.t];
    if tau.is_finite() && tau > 0.0 {
        for xk in &mut x {
            *xk /= tau;
        }
        for v in &mut xl {
            *v /= tau;
        }
    }
    let nu = (prog.blocks.iter().map(|b| b.dim).sum::<usize>() + prog.lp.len()) as f64;
    let tol = settings.solver_tol;
    // Decide mode: a margin this far above the feasibility tolerance (as `certify` measures
    // it on this equilibrated problem) already proves feasibility.
    let certified_at =
        if settings.stop_when_certified { 10.0 * settings.margin_tol * p.typical_scale() } else { f64::INFINITY };
    let mut b = vec![0.0; prog.m];
    b[prog.t] = 1.0;

    let mut status = LmiStatus::MaxIterations;
    let mut iterations = 0u32;
    let mut stalls = 0;
    let (mut best_pinf, mut since_best) = (f64::INFINITY, 0);
    let mut gamma = 0.9;
    let mut note = None;
    for _ in 0..=settings.max_iter {
        prog.adjoint_into(&x, &xl, &mut ax);
        for ((r, b), a) in rp.iter_mut().zip(&b).zip(&ax) {
            *r = b - a;
        }
        let pinf = rp.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        let gap = inner(&x, &s, &xl, &sl);
        let t = y[prog.t];
        if !(pinf.is_finite() && gap.is_finite()) {
            status = LmiStatus::NumericalError;
            note = Some("interior-point iterate is not finite".to_string());
            break;
        }
        // The primal residual relative to the primal iterate's size (as clarabel measures
        // its dual residual against ‖z‖): rounding in 𝒜(X) is of that order.
        let xnorm = x.iter().flat_map(|m| m.iter()).chain(&xl).fold(1.0f64, |a, v| a.max(v.abs()));
        let pinf_rel = pinf / xnorm;
        let gap_ok = gap <= tol * t.abs().max(1.0);
        if pinf_rel <= tol && gap_ok {
            status = LmiStatus::Solved;
            break;
        }
        // Every iterate is strictly feasible (S ≻ 0 recomputed from y), so its t is a margin
        // the point attains.
        if t > certified_at {
            status = LmiStatus::FeasiblePoint;
            note = Some(format!(
                "stopped at iteration {iterations} once the point certified feasibility (decide mode): t = {t:.3e} > {certified_at:.1e} is a lower bound on t*, not the optimum"
            ));
            break;
        }
        // The end game stalls when the Schur complement is too ill-conditioned for the
        // residual to fall further: stop after five iterations without halving it.
        if pinf_rel < best_pinf * 0.5 {
            best_pinf = pinf_rel;
            since_best = 0;
        } else {
            since_best += 1;
        }
        if gap_ok && since_best >= 5 {
            status = if pinf_rel <= 1e-6 { LmiStatus::AlmostSolved } else { LmiStatus::InsufficientProgress };
            note = Some(format!(
                "interior-point iteration {iterations}: the primal residual {pinf_rel:.1e} stopped decreasing at gap {gap:.1e}"
            ));
            break;
        }
        if iterations >= settings.max_iter {
            status = LmiStatus::MaxIterations;
            break;
        }
        if started.elapsed().as_secs_f64() > settings.time_limit_secs {
            status = LmiStatus::MaxTime;
            break;
        }
        iterations += 1;
        let mu = gap / nu;
        for ((d, x), s) in d.iter_mut().zip(&xl).zip(&sl) {
            *d = x / s;
        }
        let mm = prog.schur(&x, &z, &d, &mut w.schur);
        let chol = match DenseCholesky::new(mm.clone()) {
            Some(c) => c,
            None => {
                // A tiny diagonal shift for a Schur complement that rounding left semidefinite.
                let shift = 1e-13 * mm.diagonal().iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
                let mut reg = mm;
                for i in 0..prog.m {
                    reg[(i, i)] += shift;
                }
                match DenseCholesky::new(reg) {
                    Some(c) => c,
                    None => {
                        status = LmiStatus::NumericalError;
                        note = Some(format!(
                            "interior-point iteration {iterations}: Schur complement not positive definite"
                        ));
                        break;
                    }
                }
            }
        };

        // What a step may leave of the primal residual without refinement: 1 % of the stopping
        // tolerance on ‖b − 𝒜(X)‖∞ / ‖X‖ (`pinf_rel` above).
        let defect_floor = 0.01 * tol * xnorm;
        // The predictor is never applied: it only gives μ_aff (σ) and the corrector's
        // second-order term, so it is not refined (the corrector, which is, is the step).
        prog.direction(&mut w, &mut pred, &chol, &rp, &x, &xl, &sl, &z, 0.0, None, f64::INFINITY);
        // The predictor's steps serve only μ_aff in σ: within a factor 0.8 is enough.
        let (ap, ad) = prog.shrunk_steps(&x, &s, &xl, &sl, &pred, 1.0, 0.8);
        // ⟨X + a_p ΔX, S + a_d ΔS⟩ expanded, without forming the trial point.
        let mu_aff = (gap
            + ad * inner(&x, &pred.ds, &xl, &pred.dsl)
            + ap * inner(&pred.dx, &s, &pred.dxl, &sl)
            + ap * ad * inner(&pred.dx, &pred.ds, &pred.dxl, &pred.dsl))
            / nu;
        let sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);
        prog.direction(&mut w, &mut dir, &chol, &rp, &x, &xl, &sl, &z, sigma * mu, Some(&pred), defect_floor);
        let (ap_max, ad_max) = prog.shrunk_steps(&x, &s, &xl, &sl, &dir, 1.0 / gamma, 0.97);
        let ap = (gamma * ap_max).min(1.0);
        let mut ad = (gamma * ad_max).min(1.0);
        if !(ap.is_finite() && ad.is_finite()) {
            status = LmiStatus::NumericalError;
            note = Some(format!("interior-point iteration {iterations}: step length not finite"));
            break;
        }
        for (xk, d) in x.iter_mut().zip(&dir.dx) {
            xk.zip_apply(d, |a, b| *a += ap * b);
        }
        for (v, d) in xl.iter_mut().zip(&dir.dxl) {
            *v += ap * d;
        }
        // Dual step: S recomputed from y (exactly feasible); shorten on a rounding failure.
        let mut accepted = false;
        for _ in 0..30 {
            for ((v, y), d) in yn.iter_mut().zip(&y).zip(&dir.dy) {
                *v = y + ad * d;
            }
            prog.slacks_into(&yn, &mut w.xs, &mut sn, &mut sln);
            if sln.iter().all(|v| *v > 0.0) && factor_slacks_into(&mut zn, &mut w.l, &sn) {
                accepted = true;
                break;
            }
            ad *= 0.5;
        }
        if !accepted {
            status = LmiStatus::NumericalError;
            note = Some(format!("interior-point iteration {iterations}: no dual step keeps the slacks positive"));
            break;
        }
        std::mem::swap(&mut y, &mut yn);
        std::mem::swap(&mut s, &mut sn);
        std::mem::swap(&mut sl, &mut sln);
        std::mem::swap(&mut z, &mut zn);
        if ap.max(ad) < 1e-8 {
            stalls += 1;
            if stalls >= 3 {
                status = LmiStatus::InsufficientProgress;
                note = Some(format!("interior-point iteration {iterations}: steps below 1e-8 three times"));
                break;
            }
        } else {
            stalls = 0;
        }
        tracing::trace!(iterations, pinf, gap, t, ap, ad, sigma, m = prog.m, "interior-point iteration");
        gamma = 0.9 + 0.09 * ap.min(ad);
    }

    let mut values = Values::zeros(p);
    let xs = prog.var_values(&y);
    for (vid, m) in xs.into_iter().enumerate() {
        values.mats[vid] = m;
    }
    for sid in 0..p.scalar_vars.len() {
        values.scalars[sid] = y[prog.scalar_off + sid];
    }
    Solution {
        status,
        margin: y[prog.t],
        values,
        iterations,
        solve_ms: started.elapsed().as_secs_f64() * 1e3,
        data_scale: p.typical_scale(),
        scaled_max_eig: f64::NAN,
        notes: note.into_iter().collect(),
        solver: LmiSolver::Ipm,
        checked: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lmi::model::{Affine, BlockLmi, lyapunov};
    use crate::lmi::solve::KktSolver;
    use nalgebra::{Cholesky, dmatrix};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    fn random_pd(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
        let g = random(rng, n, n);
        &g * g.transpose() + DMatrix::identity(n, n)
    }

    /// Every kind of term: a positive-definite, a free symmetric and a full (3×2) variable —
    /// the full one also transposed —, a positive and a free scalar, off-diagonal blocks,
    /// constants, and a second LMI.
    fn mixed_problem(rng: &mut ChaCha8Rng) -> LmiProblem {
        let mut p = LmiProblem::new();
        let a = random(rng, 3, 3);
        let pv = p.sym_pd("P", 3);
        let q = p.sym_free("Q", 2);
        let s = p.full("S", 3, 2);
        let x = p.scalar_pos("x");
        let f = p.scalar_free("f");
        let mut l = BlockLmi::new("main", vec![3, 2, 3]);
        l.add(0, 0, Affine::x_a(pv, &a).he() + Affine::scalar_eye(x, 3).scale(-1.0));
        l.add(1, 0, Affine::lxtr(&random(rng, 2, 2), s, &random(rng, 3, 3)));
        l.add(
            1,
            1,
            Affine::lxr(&random(rng, 2, 2), q, &random(rng, 2, 2)).he() + Affine::constant(&DMatrix::identity(2, 2)),
        );
        l.add(2, 0, Affine::lxr(&random(rng, 3, 3), s, &random(rng, 2, 3)) + Affine::constant(&random(rng, 3, 3)));
        l.add(
            2,
            2,
            Affine::var(pv).scale(-1.0)
                + Affine::scalar(f, &{
                    let c = random(rng, 3, 3);
                    &c + c.transpose()
                }),
        );
        p.add_lmi(l);
        let mut l2 = BlockLmi::new("second", vec![2]);
        l2.add(0, 0, Affine::var(q) + Affine::scalar_eye(x, 2).scale(-2.0));
        p.add_lmi(l2);
        p
    }

    /// The program with every block as halves only and with every block's sparse map.
    fn both(p: &LmiProblem) -> [MarginProgram; 2] {
        let s = LmiSettings::default();
        let (halves, sparse) =
            (MarginProgram::with_sparse_limit(p, &s, 0), MarginProgram::with_sparse_limit(p, &s, usize::MAX));
        assert!(halves.blocks.iter().all(|b| b.sparse.is_none()) && sparse.blocks.iter().all(|b| b.sparse.is_some()));
        [halves, sparse]
    }

    fn unit(m: usize, i: usize) -> Vec<f64> {
        let mut e = vec![0.0; m];
        e[i] = 1.0;
        e
    }

    /// In both representations of a block (halves, sparse map), F(e_i) of every LMI block
    /// equals the model's own assembly (`BlockLmi::eval`, the
    /// path of the independent check) at the basis value of unknown i, minus the constant.
    #[test]
    fn the_halves_assemble_the_model() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = mixed_problem(&mut rng);
        for prog in both(&p) {
            let zero = Values::zeros(&p);
            for i in 0..prog.unknowns() {
                let (f, _) = prog.apply_linear(&unit(prog.m, i));
                let mut v = Values::zeros(&p);
                let mut t_coeff = 0.0;
                if i == prog.t {
                    t_coeff = 1.0;
                } else if i >= prog.scalar_off {
                    v.scalars[i - prog.scalar_off] = 1.0;
                } else {
                    let vid = prog.vars.iter().rposition(|l| l.off <= i && i < l.off + l.unknowns.len()).unwrap();
                    v.mats[vid] = p.mat_vars[vid].basis(i - prog.vars[vid].off);
                }
                for (k, lmi) in p.lmis.iter().enumerate() {
                    let n = lmi.dim();
                    let expected = lmi.eval(&v) - lmi.eval(&zero) + DMatrix::identity(n, n) * t_coeff;
                    assert!((&f[k] - &expected).norm() < 1e-12, "unknown {i}, LMI {k}: {}", f[k]);
                }
            }
        }
    }

    /// 𝒜 is the adjoint of F: yᵀ𝒜(G, g) = Σ tr(F_k(y) G_k) + Σ g_l (g_lᵀy) for random y
    /// and non-symmetric G.
    #[test]
    fn the_adjoint_is_the_transpose_of_f() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p = mixed_problem(&mut rng);
        for prog in both(&p) {
            let y: Vec<f64> = (0..prog.m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let g: Vec<DMatrix<f64>> = prog.blocks.iter().map(|b| random(&mut rng, b.dim, b.dim)).collect();
            let gl: Vec<f64> = prog.lp.iter().map(|_| rng.random_range(-1.0..1.0)).collect();
            let (f, fl) = prog.apply_linear(&y);
            let lhs: f64 = prog.adjoint(&g, &gl).iter().zip(&y).map(|(a, b)| a * b).sum();
            let rhs: f64 = f.iter().zip(&g).map(|(fk, gk)| (fk * gk).trace()).sum::<f64>()
                + fl.iter().zip(&gl).map(|(a, b)| a * b).sum::<f64>();
            assert!((lhs - rhs).abs() < 1e-10 * rhs.abs().max(1.0), "{lhs} vs {rhs}");
        }
    }

    /// The plain-loop product equals nalgebra's `C ← αAB + βC` to rounding, for every shape up
    /// to the threshold and one above it (nalgebra's own path), β = 0 included (C's old
    /// contents then never read, even NaN).
    #[test]
    fn the_small_product_is_a_gemm() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (m, k, n) in [(1, 1, 1), (3, 5, 2), (10, 10, 10), (6, 1, 7), (32, 32, 32), (33, 4, 5)] {
            let (a, b) = (random(&mut rng, m, k), random(&mut rng, k, n));
            for (alpha, beta) in [(1.0, 0.0), (-1.0, 1.0), (0.5, -2.0)] {
                let c0 = random(&mut rng, m, n);
                let want = &a * &b * alpha + &c0 * beta;
                let mut got = if beta == 0.0 { DMatrix::from_element(m, n, f64::NAN) } else { c0.clone() };
                gemm_small(&mut got, alpha, &a, &b, beta);
                let err = (&got - &want).amax();
                assert!(err <= 1e-13 * (1.0 + want.amax()), "({m}, {k}, {n}) α = {alpha}, β = {beta}: {err:e}");
            }
        }
    }

    /// The in-place inverse of a positive definite S is nalgebra's Cholesky inverse to
    /// rounding (and exactly symmetric), on both sides of the size threshold; an indefinite
    /// or NaN S is refused.
    #[test]
    fn the_slack_inverse_is_the_cholesky_inverse() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (mut z, mut l) = (DMatrix::zeros(0, 0), DMatrix::zeros(0, 0));
        for n in [1, 2, 5, 10, 32, 40] {
            let s = random_pd(&mut rng, n);
            assert!(inverse_into(&mut z, &mut l, &s), "n = {n}");
            let want = Cholesky::new(s.clone()).expect("positive definite").inverse();
            let err = (&z - &want).amax();
            assert!(err <= 1e-10 * want.amax(), "n = {n}: {err:e}");
            assert_eq!(z, z.transpose(), "n = {n}: not symmetric");
            let mut bad = s.clone();
            bad[(n - 1, n - 1)] = -1.0 - s.amax() * n as f64;
            assert!(!inverse_into(&mut z, &mut l, &bad), "n = {n}: indefinite accepted");
            bad[(0, 0)] = f64::NAN;
            assert!(!inverse_into(&mut z, &mut l, &bad), "n = {n}: NaN accepted");
        }
    }

    /// The allocation-free positive-definiteness test of the step lengths decides as
    /// nalgebra's Cholesky factorisation on M + aD for random symmetric M, D and a spread of
    /// a (both sides of the boundary), sizes 1 … 9.
    #[test]
    fn the_step_length_test_agrees_with_a_cholesky_factorisation() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut agree, mut pd, mut not_pd) = (0, 0, 0);
        for n in 1..=9 {
            let m = random_pd(&mut rng, n);
            let raw = random(&mut rng, n, n);
            let d = (&raw + raw.transpose()) * 0.5;
            let mut buf = DMatrix::zeros(n, n);
            for k in 0..40 {
                let a = 0.05 * k as f64;
                let theirs = Cholesky::new(&m + &d * a).is_some();
                assert_eq!(positive_definite(&mut buf, &m, &d, a), theirs, "n = {n}, a = {a}");
                agree += 1;
                if theirs { pd += 1 } else { not_pd += 1 }
            }
        }
        assert!(agree == 360 && pd > 50 && not_pd > 50, "{pd} positive definite, {not_pd} not");
    }

    /// Both factorisations of the Schur complement (the plain loops up to
    /// SMALL_CHOLESKY_DIM, faer's above) give nalgebra's factor and solve A x = b, and both
    /// refuse a matrix that is not positive definite.
    #[test]
    fn the_schur_factorisations_solve_the_system() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [1, 2, 7, 47, SMALL_CHOLESKY_DIM, SMALL_CHOLESKY_DIM + 3] {
            let a = random_pd(&mut rng, n);
            let chol = DenseCholesky::new(a.clone()).expect("positive definite");
            let want = Cholesky::new(a.clone()).expect("positive definite").l();
            for j in 0..n {
                for i in j..n {
                    assert!((chol.l[(i, j)] - want[(i, j)]).abs() <= 1e-12 * (1.0 + want[(i, j)].abs()), "n = {n}");
                }
            }
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let mut x = b.clone();
            chol.solve(&mut x);
            let ax = &a * DMatrix::from_column_slice(n, 1, &x);
            let scale = a.norm() * x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..n {
                assert!((ax[i] - b[i]).abs() <= 1e-12 * scale, "n = {n}: residual {}", ax[i] - b[i]);
            }
            // The same with its smallest eigenvalue pushed below zero.
            let lmin = a.symmetric_eigenvalues().min();
            let shifted = &a - DMatrix::identity(n, n) * (lmin + 1e-3 * a.norm());
            assert!(DenseCholesky::new(shifted).is_none(), "n = {n}: indefinite matrix factored");
        }
    }

    /// The Schur complement formed from the terms equals its definition
    /// M_ij = Σ_k tr(F_{k,i} X_k F_{k,j} Z_k) + Σ_l g_li d_l g_lj with every F_{k,i} assembled
    /// densely, at random positive-definite X_k, Z_k and positive d.
    #[test]
    fn the_schur_complement_equals_its_definition() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let p = mixed_problem(&mut rng);
        // The sparse program forms M from its halves (no block direct or Gram), from its
        // sparse columns (every block direct), from Gram matrices (every block of more than
        // one half), and as by default (the small blocks direct).
        let sparse = both(&p)[1].clone();
        let all_direct = MarginProgram { direct_flops: usize::MAX, ..sparse.clone() };
        let no_direct = MarginProgram { direct_flops: 0, gram_dim: 0, ..sparse.clone() };
        let all_gram = MarginProgram { direct_flops: 0, gram_dim: usize::MAX, ..sparse.clone() };
        assert!(sparse.blocks.iter().any(|b| b.direct_schur(usize::MAX)) && !sparse.blocks[0].direct_schur(0));
        assert!(all_gram.blocks.iter().any(|b| b.schur_path(0, usize::MAX) == SchurPath::Gram));
        assert!(no_direct.blocks.iter().all(|b| b.schur_path(0, 0) == SchurPath::Halves));
        for prog in both(&p).into_iter().chain([all_direct, no_direct, all_gram]) {
            let x: Vec<DMatrix<f64>> = prog.blocks.iter().map(|b| random_pd(&mut rng, b.dim)).collect();
            let z: Vec<DMatrix<f64>> = prog.blocks.iter().map(|b| random_pd(&mut rng, b.dim)).collect();
            let d: Vec<f64> = prog.lp.iter().map(|_| rng.random_range(0.1..2.0)).collect();
            let fs: Vec<(Vec<DMatrix<f64>>, Vec<f64>)> =
                (0..prog.m).map(|i| prog.apply_linear(&unit(prog.m, i))).collect();
            let mm = prog.schur(&x, &z, &d, &mut SchurScratch::default());
            for i in 0..prog.m {
                for j in 0..prog.m {
                    let mut e: f64 =
                        (0..prog.blocks.len()).map(|k| (&fs[i].0[k] * &x[k] * &fs[j].0[k] * &z[k]).trace()).sum();
                    e += (0..prog.lp.len()).map(|l| fs[i].1[l] * d[l] * fs[j].1[l]).sum::<f64>();
                    assert!((mm[(i, j)] - e).abs() < 1e-10 * e.abs().max(1.0), "M[{i},{j}] = {} vs {e}", mm[(i, j)]);
                }
            }
        }
    }

    /// AᵀP + PA ≺ 0 with A = diag(−1, −2), P ⪯ I: t* = min(λmin(P), λmin(−AᵀP − PA), 1) is 1,
    /// at P = I (where −AᵀP − PA = diag(2, 4)); and an unstable A has t* = 0.
    #[test]
    fn lyapunov_margins_are_exact() {
        let s = solve_margin_program(&lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]), &LmiSettings::default());
        assert_eq!(s.status, LmiStatus::Solved, "{:?}", s.notes);
        assert!((s.margin - 1.0).abs() < 1e-7, "t* = {}", s.margin);
        assert!((s.values.mats[0].clone() - DMatrix::identity(2, 2)).norm() < 1e-4);
        let u = solve_margin_program(&lyapunov(dmatrix![0.5, 1.0; 0.0, -1.0]), &LmiSettings::default());
        assert_eq!(u.status, LmiStatus::Solved, "{:?}", u.notes);
        assert!(u.margin.abs() < 1e-7, "t* = {}", u.margin);
    }

    /// Decide mode: on A = diag(−1, −2) (t* = 1 at P = I, above) the solve stops early with
    /// `feasible_point`, a margin in (10·margin_tol, 1] and fewer iterations, and the full
    /// certification makes it feasible; on the unstable A of the test above (t* = 0) nothing
    /// certifies, the solve runs to the end and is the same infeasible verdict.
    #[test]
    fn decide_mode_stops_at_the_first_certifying_point_only() {
        let decide = LmiSettings::builder().stop_when_certified(true).build();
        let p = lyapunov(dmatrix![-1.0, 0.0; 0.0, -2.0]);
        let full = solve_margin_program(&p, &LmiSettings::default());
        let early = solve_margin_program(&p, &decide);
        assert_eq!(early.status, LmiStatus::FeasiblePoint, "{:?}", early.notes);
        assert!(early.margin > 10.0 * decide.margin_tol && early.margin <= 1.0 + 1e-9, "t = {}", early.margin);
        assert!(early.iterations < full.iterations, "{} vs {}", early.iterations, full.iterations);
        let r = crate::lmi::solve_and_certify("lyap", &p, &decide);
        assert!(r.is_feasible() && r.status == LmiStatus::FeasiblePoint, "{r:?}");
        let u = lyapunov(dmatrix![0.5, 1.0; 0.0, -1.0]);
        let (a, b) = (solve_margin_program(&u, &LmiSettings::default()), solve_margin_program(&u, &decide));
        assert_eq!((b.status, b.iterations, b.margin.to_bits()), (a.status, a.iterations, a.margin.to_bits()));
        assert!(crate::lmi::solve_and_certify("lyap", &u, &decide).is_infeasible());
    }

    /// The solve stops at its iteration limit as `max_iterations` (undecided), with a point
    /// that still satisfies every constraint (the start is dual feasible and stays so).
    #[test]
    fn an_iteration_limit_is_undecided_and_the_point_feasible() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let p = mixed_problem(&mut rng);
        let s = solve_margin_program(&p, &LmiSettings::builder().max_iter(2).build());
        assert_eq!(s.status, LmiStatus::MaxIterations);
        assert_eq!(s.iterations, 2);
        let prog = MarginProgram::new(&p, &LmiSettings::default());
        let mut y = vec![0.0; prog.m];
        for (v, m) in prog.vars.iter().zip(&s.values.mats) {
            for (k, un) in v.unknowns.iter().enumerate() {
                y[v.off + k] = m[un.pos[0]];
            }
        }
        y[prog.scalar_off..prog.t].copy_from_slice(&s.values.scalars);
        y[prog.t] = s.margin;
        let (sk, sl) = prog.slacks(&y);
        assert!(sl.iter().all(|v| *v > 0.0), "{sl:?}");
        for m in sk {
            assert!(m.symmetric_eigenvalues().min() > 0.0, "{m}");
        }
    }

    /// On a seeded set of random plants the studio's criteria — (17), the delay-independent
    /// LK, the constant-delay Jensen and Wirtinger LMIs, Jensen- and Wirtinger-RCC for bounded
    /// and unknown delay rates, the paper's (37) and the robust Wirtinger-RCC of the sliding
    /// motion — give the same verdicts with this method as with clarabel, and margins equal to
    /// 1e-6 relative — for margins below 0.1, to 1e-7 absolute: both are solved to gaps and
    /// residuals of 1e-8 relative to the iterates' sizes (up to ≈ 10 here), so a small
    /// optimum, or a zero one (an infeasible LMI), is known to that.
    #[test]
    fn agrees_with_clarabel_on_seeded_random_criteria() {
        use crate::lmi::{
            DelayRate, SlidingData, jensen_constant, jensen_rcc_time_varying_delay, lk_delay_independent, observer_lmi,
            robust_wirtinger_rcc_time_varying_delay, sliding_paper, wirtinger_constant,
            wirtinger_rcc_time_varying_delay,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let ipm = LmiSettings::default();
        let cl = LmiSettings::builder().solver(LmiSolver::Clarabel).kkt_solver(KktSolver::Faer).build();
        let (mut feasible, mut total, mut worst, mut clarabel_undecided) = (0, 0, 0.0f64, 0);
        for case in 0..12 {
            let r = 2 + case % 3;
            let shift = if case % 4 == 0 { 0.4 } else { -1.5 };
            let j = DMatrix::from_fn(r, r, |i, k| rng.random_range(-1.0..1.0) + if i == k { shift } else { 0.0 });
            let jd = random(&mut rng, r, r) * 0.4;
            let h = rng.random_range(0.05..1.5);
            let data = SlidingData {
                a: j.clone(),
                ad: jd.clone(),
                d: random(&mut rng, r, 1) * 0.3,
                dd: random(&mut rng, r, 1) * 0.2,
                e: random(&mut rng, 1, r) * 0.3,
                ed: random(&mut rng, 1, r) * 0.2,
            };
            let runs: Vec<(&str, Box<dyn Fn(&LmiSettings) -> crate::lmi::LmiResult>)> = vec![
                ("observer_lmi", Box::new(|s| observer_lmi(&j, &jd, 0.2, s))),
                ("lk_delay_independent", Box::new(|s| lk_delay_independent(&j, &jd, 0.0, s))),
                ("jensen_constant", Box::new(|s| jensen_constant(&j, &jd, h, s))),
                ("wirtinger_constant", Box::new(|s| wirtinger_constant(&j, &jd, h, s))),
                ("jensen_rcc", Box::new(|s| jensen_rcc_time_varying_delay(&j, &jd, h, DelayRate::Bounded(0.3), s))),
                ("wirtinger_rcc", Box::new(|s| wirtinger_rcc_time_varying_delay(&j, &jd, h, DelayRate::Unknown, s))),
                ("sliding_paper", Box::new(|s| sliding_paper(&data, 1.5, 1.2, s))),
                (
                    "robust_wirtinger_rcc",
                    Box::new(|s| robust_wirtinger_rcc_time_varying_delay(&data, h, DelayRate::Bounded(0.2), s)),
                ),
            ];
            for (name, run) in &runs {
                let a = run(&ipm);
                let b = run(&cl);
                total += 1;
                if !b.decided {
                    // clarabel stopped at reduced accuracy (t* ≈ 0 on the boundary of
                    // feasibility); the method is undecided too, or calls the boundary's verdict.
                    assert_ne!(a.feasible, Some(true), "case {case} {name}: {} vs {}", a.margin, b.margin);
                    assert!(
                        a.margin.abs() <= 1e-8 && b.margin.abs() <= 1e-6,
                        "case {case} {name}: {} vs {}",
                        a.margin,
                        b.margin
                    );
                    clarabel_undecided += 1;
                    continue;
                }
                // Where clarabel decides, so does the method (it falls back to clarabel when
                // its own end game fails).
                assert!(a.decided, "case {case} {name}: {:?}", a.notes);
                assert_eq!(
                    a.feasible, b.feasible,
                    "case {case} {name}: margins {} (ipm) vs {} (clarabel)",
                    a.margin, b.margin
                );
                let rel = (a.margin - b.margin).abs() / a.margin.abs().max(b.margin.abs()).max(0.1);
                assert!(rel <= 1e-6, "case {case} {name}: margins {} (ipm) vs {} (clarabel)", a.margin, b.margin);
                worst = worst.max(rel);
                feasible += usize::from(a.is_feasible());
            }
        }
        eprintln!(
            "{total} criteria, {feasible} feasible, {clarabel_undecided} undecided by clarabel, largest margin difference {worst:.2e} (relative)"
        );
        assert!(clarabel_undecided <= total / 10, "{clarabel_undecided} of {total} undecided by clarabel");
        // Both kinds of verdict occur.
        assert!(feasible >= total / 5 && feasible <= total * 4 / 5, "{feasible} of {total} feasible");
    }
}
