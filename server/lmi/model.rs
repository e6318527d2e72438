//! Modelling layer for strict LMIs (SPEC §7): decision variables, affine matrix
//! expressions, block-matrix inequalities — and nothing about any solver.
//!
//! * **Decision variables.** Symmetric matrix variables, either positive definite
//!   (`X ≻ 0`, [`LmiProblem::sym_pd`]) or free ([`LmiProblem::sym_free`]); general
//!   rectangular matrix variables ([`LmiProblem::full`], e.g. the slack `S` of the reciprocally
//!   convex lemma); scalar variables, positive (`x > 0`, [`LmiProblem::scalar_pos`]) or free.
//! * **Affine terms** ([`Term`], summed in an [`Affine`]): `L X R` (or `L Xᵀ R` for a
//!   rectangular `X`) with constant `L`, `R` — with `X`, `Aᵀ X` and `X A` as conveniences —,
//!   `x · C` for a scalar variable times a constant matrix, and constants `C`.
//! * **Block LMIs** ([`BlockLmi`]): `M(x) ≺ 0` (negative definite) where `M` is a grid of
//!   affine blocks with the given block sizes. **The user gives the lower triangle**
//!   (blocks `(i, j)` with `i ≥ j`); block `(j, i)` is implied as the transpose of `(i, j)`.
//!   Setting an upper block `(i, j)`, `i < j`, stores its transpose at `(j, i)`. A block
//!   that is never set is zero. **Diagonal blocks are symmetrised**: block `(i, i)` of `M`
//!   is `½(B + Bᵀ)` for the expression `B` given there, so a diagonal block must be written as
//!   a symmetric expression — use [`Affine::he`] for `He(N) = N + Nᵀ` (writing `H A` alone on
//!   the diagonal would mean `½(HA + AᵀH)`).
//!
//! Every constraint is strict. How strictness is made computable (margin maximisation with a
//! normalisation) is the business of [`super::solve`]; how a returned point is checked
//! independently is [`super::certificate`]. Both rebuild the matrices through
//! [`BlockLmi::assemble`], so the modelling conventions above live only here.

use std::collections::BTreeMap;
use std::ops::Add;

use nalgebra::DMatrix;

/// Kind of a matrix decision variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatKind {
    /// Symmetric and required positive definite (`X ≻ 0`).
    SymmetricPositive,
    /// Symmetric, sign-indefinite.
    Symmetric,
    /// Rectangular (rows × cols), no structure.
    Full,
}

/// Kind of a scalar decision variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarKind {
    /// Required positive (`x > 0`).
    Positive,
    /// Free.
    Free,
}

/// Handle to a matrix decision variable of an [`LmiProblem`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatVar {
    pub(crate) id: usize,
    rows: usize,
    cols: usize,
}

impl MatVar {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// Index of the variable in [`LmiProblem::mat_vars`].
    pub fn index(&self) -> usize {
        self.id
    }
}

/// Handle to a scalar decision variable of an [`LmiProblem`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScalarVar {
    pub(crate) id: usize,
}

impl ScalarVar {
    /// Index of the variable in [`LmiProblem::scalar_vars`].
    pub fn index(&self) -> usize {
        self.id
    }
}

/// Declaration of a matrix variable.
#[derive(Debug, Clone, PartialEq)]
pub struct MatVarInfo {
    /// Name, used as the key of the reported values.
    pub name: String,
    /// Rows.
    pub rows: usize,
    /// Columns (= rows for symmetric kinds).
    pub cols: usize,
    /// Kind.
    pub kind: MatKind,
}

impl MatVarInfo {
    /// Number of scalar unknowns: n(n+1)/2 for symmetric, rows·cols for full.
    pub fn n_unknowns(&self) -> usize {
        match self.kind {
            MatKind::Full => self.rows * self.cols,
            _ => self.rows * (self.rows + 1) / 2,
        }
    }

    /// The basis matrix of unknown number `k`: for a symmetric variable the unknowns are the
    /// upper-triangle entries X(i,j), i ≤ j, column by column (the same order as
    /// [`super::svec`], but *unscaled*), with basis `eᵢeⱼᵀ + eⱼeᵢᵀ` (i ≠ j) or `eᵢeᵢᵀ`; for a
    /// full variable the entries in column-major order with basis `eᵢeⱼᵀ`.
    pub fn basis(&self, k: usize) -> DMatrix<f64> {
        let mut e = DMatrix::zeros(self.rows, self.cols);
        let (i, j) = self.unknown_position(k);
        if i < self.rows && j < self.cols {
            e[(i, j)] = 1.0;
            if self.kind != MatKind::Full {
                e[(j, i)] = 1.0;
            }
        }
        e
    }

    /// Matrix position (i, j) of unknown number `k` (see [`MatVarInfo::basis`]).
    pub fn unknown_position(&self, k: usize) -> (usize, usize) {
        match self.kind {
            MatKind::Full => {
                let r = self.rows.max(1);
                (k % r, k / r)
            }
            _ => {
                let mut j = 0;
                while (j + 1) * (j + 2) / 2 <= k {
                    j += 1;
                }
                (k - j * (j + 1) / 2, j)
            }
        }
    }

    /// The matrix whose unknowns are `x` (length [`MatVarInfo::n_unknowns`]).
    pub fn matrix_from_unknowns(&self, x: &[f64]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.rows, self.cols);
        for (k, &v) in x.iter().enumerate().take(self.n_unknowns()) {
            let (i, j) = self.unknown_position(k);
            m[(i, j)] = v;
            if self.kind != MatKind::Full {
                m[(j, i)] = v;
            }
        }
        m
    }
}

/// Declaration of a scalar variable.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarVarInfo {
    /// Name, used as the key of the reported values.
    pub name: String,
    /// Kind.
    pub kind: ScalarKind,
}

/// One affine term.
#[derive(Debug, Clone, PartialEq)]
pub enum Term {
    /// `L X R`, or `L Xᵀ R` when `transposed` (only meaningful for a full `X`).
    Var {
        /// The variable.
        var: MatVar,
        /// Left factor L.
        left: DMatrix<f64>,
        /// Right factor R.
        right: DMatrix<f64>,
        /// Whether X enters transposed.
        transposed: bool,
    },
    /// `x · C`.
    Scalar {
        /// The scalar variable.
        var: ScalarVar,
        /// The constant matrix C.
        coeff: DMatrix<f64>,
    },
    /// A constant matrix.
    Const(DMatrix<f64>),
}

impl Term {
    /// The shape of the term's value, or a description of the inner-dimension mismatch.
    pub fn shape(&self) -> Result<(usize, usize), String> {
        match self {
            Term::Var { var, left, right, transposed } => {
                let (vr, vc) = if *transposed { (var.cols, var.rows) } else { (var.rows, var.cols) };
                if left.ncols() != vr || right.nrows() != vc {
                    return Err(format!(
                        "L ({}×{}) · X ({}×{}) · R ({}×{}) does not chain",
                        left.nrows(),
                        left.ncols(),
                        vr,
                        vc,
                        right.nrows(),
                        right.ncols()
                    ));
                }
                Ok((left.nrows(), right.ncols()))
            }
            Term::Scalar { coeff, .. } => Ok(coeff.shape()),
            Term::Const(c) => Ok(c.shape()),
        }
    }

    /// The transposed term.
    pub fn transpose(&self) -> Term {
        match self {
            Term::Var { var, left, right, transposed } => {
                Term::Var { var: *var, left: right.transpose(), right: left.transpose(), transposed: !*transposed }
            }
            Term::Scalar { var, coeff } => Term::Scalar { var: *var, coeff: coeff.transpose() },
            Term::Const(c) => Term::Const(c.transpose()),
        }
    }

    /// The term multiplied by a constant.
    pub fn scale(&self, c: f64) -> Term {
        match self {
            Term::Var { var, left, right, transposed } => {
                Term::Var { var: *var, left: left * c, right: right.clone(), transposed: *transposed }
            }
            Term::Scalar { var, coeff } => Term::Scalar { var: *var, coeff: coeff * c },
            Term::Const(m) => Term::Const(m * c),
        }
    }

    /// The constant matrices of the term (for finiteness checks and the data scale).
    fn data(&self) -> Vec<&DMatrix<f64>> {
        match self {
            Term::Var { left, right, .. } => vec![left, right],
            Term::Scalar { coeff, .. } => vec![coeff],
            Term::Const(c) => vec![c],
        }
    }

    /// Magnitude of the term's data: ‖L‖_F ‖R‖_F, or ‖C‖_F.
    pub(crate) fn magnitude(&self) -> f64 {
        match self {
            Term::Var { left, right, .. } => left.norm() * right.norm(),
            Term::Scalar { coeff, .. } => coeff.norm(),
            Term::Const(c) => c.norm(),
        }
    }

    /// Value at the given variable values (see [`Values`]).
    pub fn eval(&self, v: &Values) -> DMatrix<f64> {
        match self {
            Term::Var { var, left, right, transposed } => {
                let x = &v.mats[var.id];
                if *transposed { left * x.transpose() * right } else { left * x * right }
            }
            Term::Scalar { var, coeff } => coeff * v.scalars[var.id],
            Term::Const(c) => c.clone(),
        }
    }
}

/// A sum of affine terms (all of the same shape; checked by [`LmiProblem::validate`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Affine {
    /// The terms.
    pub terms: Vec<Term>,
}

impl Affine {
    /// The zero expression (no terms).
    pub fn zero() -> Self {
        Self::default()
    }

    /// `X`.
    pub fn var(x: MatVar) -> Self {
        Self::lxr(&DMatrix::identity(x.rows, x.rows), x, &DMatrix::identity(x.cols, x.cols))
    }

    /// `L X R`.
    pub fn lxr(l: &DMatrix<f64>, x: MatVar, r: &DMatrix<f64>) -> Self {
        Self { terms: vec![Term::Var { var: x, left: l.clone(), right: r.clone(), transposed: false }] }
    }

    /// `L Xᵀ R` (for a full X).
    pub fn lxtr(l: &DMatrix<f64>, x: MatVar, r: &DMatrix<f64>) -> Self {
        Self { terms: vec![Term::Var { var: x, left: l.clone(), right: r.clone(), transposed: true }] }
    }

    /// `Aᵀ X`.
    pub fn at_x(a: &DMatrix<f64>, x: MatVar) -> Self {
        Self::lxr(&a.transpose(), x, &DMatrix::identity(x.cols, x.cols))
    }

    /// `X A`.
    pub fn x_a(x: MatVar, a: &DMatrix<f64>) -> Self {
        Self::lxr(&DMatrix::identity(x.rows, x.rows), x, a)
    }

    /// `x · C`.
    pub fn scalar(x: ScalarVar, c: &DMatrix<f64>) -> Self {
        Self { terms: vec![Term::Scalar { var: x, coeff: c.clone() }] }
    }

    /// `x · I_n`.
    pub fn scalar_eye(x: ScalarVar, n: usize) -> Self {
        Self::scalar(x, &DMatrix::identity(n, n))
    }

    /// The constant `C`.
    pub fn constant(c: &DMatrix<f64>) -> Self {
        Self { terms: vec![Term::Const(c.clone())] }
    }

    /// The transposed expression.
    pub fn transpose(&self) -> Self {
        Self { terms: self.terms.iter().map(Term::transpose).collect() }
    }

    /// `He(N) = N + Nᵀ`.
    pub fn he(self) -> Self {
        let t = self.transpose();
        self + t
    }

    /// The expression times a constant.
    pub fn scale(self, c: f64) -> Self {
        Self { terms: self.terms.iter().map(|t| t.scale(c)).collect() }
    }

    /// Value at the given variable values.
    pub fn eval(&self, v: &Values, rows: usize, cols: usize) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(rows, cols);
        for t in &self.terms {
            m += t.eval(v);
        }
        m
    }
}

impl Add for Affine {
    type Output = Affine;
    fn add(mut self, rhs: Affine) -> Affine {
        self.terms.extend(rhs.terms);
        self
    }
}

/// A block-matrix strict LMI `M(x) ≺ 0` (see the module doc for the triangle convention).
#[derive(Debug, Clone, PartialEq)]
pub struct BlockLmi {
    /// Name shown in reports.
    pub name: String,
    /// Block sizes (zero-size blocks are allowed and simply vanish).
    pub sizes: Vec<usize>,
    /// Lower-triangle blocks (i ≥ j); missing blocks are zero.
    pub blocks: BTreeMap<(usize, usize), Affine>,
}

impl BlockLmi {
    /// An LMI with the given block sizes and all blocks zero.
    pub fn new(name: impl Into<String>, sizes: Vec<usize>) -> Self {
        Self { name: name.into(), sizes, blocks: BTreeMap::new() }
    }

    /// Add `a` to block `(i, j)`. For `i < j` the transpose is added to `(j, i)`.
    pub fn add(&mut self, i: usize, j: usize, a: Affine) -> &mut Self {
        let (key, a) = if i >= j { ((i, j), a) } else { ((j, i), a.transpose()) };
        let entry = self.blocks.entry(key).or_default();
        entry.terms.extend(a.terms);
        self
    }

    /// Total dimension Σ sizes.
    pub fn dim(&self) -> usize {
        self.sizes.iter().sum()
    }

    fn offsets(&self) -> Vec<usize> {
        let mut off = Vec::with_capacity(self.sizes.len());
        let mut acc = 0;
        for s in &self.sizes {
            off.push(acc);
            acc += s;
        }
        off
    }

    /// Assemble the full symmetric matrix from a per-term evaluator (`None` = the term
    /// contributes zero). Lower blocks are placed and mirrored; diagonal blocks symmetrised.
    /// The blocks are assumed validated ([`LmiProblem::validate`]).
    pub fn assemble(&self, f: &mut dyn FnMut(&Term) -> Option<DMatrix<f64>>) -> DMatrix<f64> {
        let n = self.dim();
        let off = self.offsets();
        let mut m = DMatrix::zeros(n, n);
        for (&(i, j), a) in &self.blocks {
            let (ri, cj) = (self.sizes[i], self.sizes[j]);
            if ri == 0 || cj == 0 {
                continue;
            }
            let mut blk = DMatrix::zeros(ri, cj);
            let mut any = false;
            for t in &a.terms {
                if let Some(v) = f(t) {
                    blk += v;
                    any = true;
                }
            }
            if !any {
                continue;
            }
            if i == j {
                let s = (&blk + blk.transpose()) * 0.5;
                let mut view = m.view_mut((off[i], off[i]), (ri, ri));
                view += &s;
            } else {
                let mut view = m.view_mut((off[i], off[j]), (ri, cj));
                view += &blk;
                let mut view_t = m.view_mut((off[j], off[i]), (cj, ri));
                view_t += blk.transpose();
            }
        }
        m
    }

    /// The constant part M₀ of `M(x)` (the sum of its constant terms, placed and mirrored).
    pub fn constant_part(&self) -> DMatrix<f64> {
        self.assemble(&mut |t| match t {
            Term::Const(c) => Some(c.clone()),
            _ => None,
        })
    }

    /// The coefficient matrix of scalar variable `id` in `M(x)`.
    pub fn scalar_coeff(&self, id: usize) -> DMatrix<f64> {
        self.assemble(&mut |t| match t {
            Term::Scalar { var, coeff } if var.id == id => Some(coeff.clone()),
            _ => None,
        })
    }

    /// `M(x)` at the given values.
    pub fn eval(&self, v: &Values) -> DMatrix<f64> {
        self.assemble(&mut |t| Some(t.eval(v)))
    }

    /// Whether any term of the LMI involves matrix variable `id`.
    pub fn uses_mat(&self, id: usize) -> bool {
        self.blocks.values().flat_map(|a| &a.terms).any(|t| matches!(t, Term::Var { var, .. } if var.id == id))
    }

    /// Whether any term of the LMI involves scalar variable `id`.
    pub fn uses_scalar(&self, id: usize) -> bool {
        self.blocks.values().flat_map(|a| &a.terms).any(|t| matches!(t, Term::Scalar { var, .. } if var.id == id))
    }
}

/// A structural error in a model (reported as `invalid_input`, never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A block index outside the block grid.
    #[error("LMI '{lmi}': block ({i},{j}) outside the {blocks}×{blocks} grid")]
    BlockIndex {
        /// LMI name.
        lmi: String,
        /// Row block.
        i: usize,
        /// Column block.
        j: usize,
        /// Number of block rows.
        blocks: usize,
    },
    /// A term whose factors do not chain, or whose shape is not the block's.
    #[error("LMI '{lmi}' block ({i},{j}), term {term}: {detail}")]
    Shape {
        /// LMI name.
        lmi: String,
        /// Row block.
        i: usize,
        /// Column block.
        j: usize,
        /// Term index within the block.
        term: usize,
        /// What is wrong.
        detail: String,
    },
    /// Non-finite data.
    #[error("LMI '{lmi}' block ({i},{j}): non-finite data")]
    NonFinite {
        /// LMI name.
        lmi: String,
        /// Row block.
        i: usize,
        /// Column block.
        j: usize,
    },
    /// A variable handle that does not belong to this problem.
    #[error("LMI '{lmi}': unknown variable handle")]
    UnknownVariable {
        /// LMI name.
        lmi: String,
    },
    /// Two variables with the same name.
    #[error("duplicate variable name '{0}'")]
    DuplicateName(String),
    /// A problem with nothing to decide.
    #[error("empty problem: {0}")]
    Empty(String),
}

/// A set of strict LMIs in declared decision variables.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LmiProblem {
    /// Matrix variables, in declaration order.
    pub mat_vars: Vec<MatVarInfo>,
    /// Scalar variables, in declaration order.
    pub scalar_vars: Vec<ScalarVarInfo>,
    /// The constraints `M(x) ≺ 0`.
    pub lmis: Vec<BlockLmi>,
}

impl LmiProblem {
    /// An empty problem.
    pub fn new() -> Self {
        Self::default()
    }

    fn add_mat(&mut self, name: impl Into<String>, rows: usize, cols: usize, kind: MatKind) -> MatVar {
        let id = self.mat_vars.len();
        self.mat_vars.push(MatVarInfo { name: name.into(), rows, cols, kind });
        MatVar { id, rows, cols }
    }

    /// A symmetric n×n variable with `X ≻ 0`.
    pub fn sym_pd(&mut self, name: impl Into<String>, n: usize) -> MatVar {
        self.add_mat(name, n, n, MatKind::SymmetricPositive)
    }

    /// A free symmetric n×n variable.
    pub fn sym_free(&mut self, name: impl Into<String>, n: usize) -> MatVar {
        self.add_mat(name, n, n, MatKind::Symmetric)
    }

    /// A free rows×cols variable.
    pub fn full(&mut self, name: impl Into<String>, rows: usize, cols: usize) -> MatVar {
        self.add_mat(name, rows, cols, MatKind::Full)
    }

    /// A scalar variable with `x > 0`.
    pub fn scalar_pos(&mut self, name: impl Into<String>) -> ScalarVar {
        let id = self.scalar_vars.len();
        self.scalar_vars.push(ScalarVarInfo { name: name.into(), kind: ScalarKind::Positive });
        ScalarVar { id }
    }

    /// A free scalar variable.
    pub fn scalar_free(&mut self, name: impl Into<String>) -> ScalarVar {
        let id = self.scalar_vars.len();
        self.scalar_vars.push(ScalarVarInfo { name: name.into(), kind: ScalarKind::Free });
        ScalarVar { id }
    }

    /// Add the constraint `M(x) ≺ 0`.
    pub fn add_lmi(&mut self, lmi: BlockLmi) {
        self.lmis.push(lmi);
    }

    /// Check every term's shape against its block, finiteness of the data, variable handles
    /// and names.
    pub fn validate(&self) -> Result<(), ModelError> {
        let mut names = std::collections::BTreeSet::new();
        for n in self.mat_vars.iter().map(|v| &v.name).chain(self.scalar_vars.iter().map(|v| &v.name)) {
            if !names.insert(n.clone()) {
                return Err(ModelError::DuplicateName(n.clone()));
            }
        }
        if self.mat_vars.is_empty() && self.scalar_vars.is_empty() {
            return Err(ModelError::Empty("no decision variables".into()));
        }
        for lmi in &self.lmis {
            let nb = lmi.sizes.len();
            for (&(i, j), a) in &lmi.blocks {
                if i >= nb || j >= nb {
                    return Err(ModelError::BlockIndex { lmi: lmi.name.clone(), i, j, blocks: nb });
                }
                let expected = (lmi.sizes[i], lmi.sizes[j]);
                for (k, t) in a.terms.iter().enumerate() {
                    let known = match t {
                        Term::Var { var, .. } => {
                            self.mat_vars.get(var.id).is_some_and(|v| v.rows == var.rows && v.cols == var.cols)
                        }
                        Term::Scalar { var, .. } => var.id < self.scalar_vars.len(),
                        Term::Const(_) => true,
                    };
                    if !known {
                        return Err(ModelError::UnknownVariable { lmi: lmi.name.clone() });
                    }
                    let shape = t.shape().map_err(|detail| ModelError::Shape {
                        lmi: lmi.name.clone(),
                        i,
                        j,
                        term: k,
                        detail,
                    })?;
                    if shape != expected {
                        return Err(ModelError::Shape {
                            lmi: lmi.name.clone(),
                            i,
                            j,
                            term: k,
                            detail: format!("shape {shape:?}, block expects {expected:?}"),
                        });
                    }
                    if t.data().iter().any(|m| !m.iter().all(|v| v.is_finite())) {
                        return Err(ModelError::NonFinite { lmi: lmi.name.clone(), i, j });
                    }
                }
            }
        }
        Ok(())
    }

    /// Typical size of the data: the geometric mean of ‖L‖_F‖R‖_F or ‖C‖_F over the nonzero
    /// terms (1 for a problem without data). For an equilibrated problem
    /// ([`super::scaling`]) it is 1 up to the residual of the fit; the feasibility tolerance
    /// on the margin is relative to it (SPEC §7).
    pub fn typical_scale(&self) -> f64 {
        let logs: Vec<f64> = self
            .lmis
            .iter()
            .flat_map(|l| l.blocks.values())
            .flat_map(|a| &a.terms)
            .map(Term::magnitude)
            .filter(|m| *m > 0.0 && m.is_finite())
            .map(f64::ln)
            .collect();
        if logs.is_empty() { 1.0 } else { (logs.iter().sum::<f64>() / logs.len() as f64).exp() }
    }

    /// Scale of the data: the largest ‖L‖_F‖R‖_F or ‖C‖_F over all terms, at least 1.
    pub fn data_scale(&self) -> f64 {
        self.lmis
            .iter()
            .flat_map(|l| l.blocks.values())
            .flat_map(|a| &a.terms)
            .map(Term::magnitude)
            .filter(|m| m.is_finite())
            .fold(1.0, f64::max)
    }
}

/// Values of all decision variables of a problem (indexed like its declarations).
#[derive(Debug, Clone, PartialEq)]
pub struct Values {
    /// Matrix values.
    pub mats: Vec<DMatrix<f64>>,
    /// Scalar values.
    pub scalars: Vec<f64>,
}

impl Values {
    /// All variables zero.
    pub fn zeros(p: &LmiProblem) -> Self {
        Self {
            mats: p.mat_vars.iter().map(|v| DMatrix::zeros(v.rows, v.cols)).collect(),
            scalars: vec![0.0; p.scalar_vars.len()],
        }
    }

    /// Whether every value is finite.
    pub fn all_finite(&self) -> bool {
        self.mats.iter().all(|m| m.iter().all(|v| v.is_finite())) && self.scalars.iter().all(|v| v.is_finite())
    }
}

/// The Lyapunov LMI `AᵀP + PA ≺ 0`, `P ≻ 0` (a test fixture with closed-form margins; see the
/// solvers' tests).
#[cfg(test)]
pub(crate) fn lyapunov(a: DMatrix<f64>) -> LmiProblem {
    let mut p = LmiProblem::new();
    let x = p.sym_pd("P", a.nrows());
    let mut l = BlockLmi::new("lyap", vec![a.nrows()]);
    l.add(0, 0, Affine::x_a(x, &a).he());
    p.add_lmi(l);
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn unknown_positions_follow_upper_triangle_columns() {
        let info = MatVarInfo { name: "X".into(), rows: 3, cols: 3, kind: MatKind::Symmetric };
        let pos: Vec<_> = (0..6).map(|k| info.unknown_position(k)).collect();
        assert_eq!(pos, vec![(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)]);
        let m = info.matrix_from_unknowns(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(m, dmatrix![1.0, 2.0, 4.0; 2.0, 3.0, 5.0; 4.0, 5.0, 6.0]);
        let full = MatVarInfo { name: "S".into(), rows: 2, cols: 3, kind: MatKind::Full };
        assert_eq!(full.unknown_position(3), (1, 1));
        assert_eq!(full.basis(5)[(1, 2)], 1.0);
    }

    #[test]
    fn block_assembly_mirrors_lower_triangle_and_symmetrises_diagonal() {
        let mut p = LmiProblem::new();
        let h = p.sym_pd("H", 2);
        let phi = p.scalar_pos("phi");
        let a = dmatrix![0.0, 1.0; -2.0, -3.0];
        let d = dmatrix![1.0; 0.0];
        let mut l = BlockLmi::new("t", vec![2, 1]);
        l.add(0, 0, Affine::x_a(h, &a).he());
        l.add(0, 1, Affine::lxr(&DMatrix::identity(2, 2), h, &d)); // upper: stored transposed
        l.add(1, 1, Affine::scalar_eye(phi, 1).scale(-1.0));
        p.add_lmi(l);
        assert_eq!(p.validate(), Ok(()));
        let mut v = Values::zeros(&p);
        v.mats[0] = dmatrix![2.0, 0.5; 0.5, 1.0];
        v.scalars[0] = 3.0;
        let m = p.lmis[0].eval(&v);
        let hm = &v.mats[0];
        let top = hm * &a + a.transpose() * hm;
        let hd = hm * &d;
        let expect = DMatrix::from_fn(3, 3, |i, j| match (i, j) {
            (i, j) if i < 2 && j < 2 => top[(i, j)],
            (i, 2) if i < 2 => hd[(i, 0)],
            (2, j) if j < 2 => hd[(j, 0)],
            _ => -3.0,
        });
        assert!((m - expect).norm() < 1e-14);
    }

    #[test]
    fn shape_errors_are_reported_not_panicked() {
        let mut p = LmiProblem::new();
        let h = p.sym_pd("H", 2);
        let mut l = BlockLmi::new("bad", vec![3]);
        l.add(0, 0, Affine::var(h));
        p.add_lmi(l);
        assert!(matches!(p.validate(), Err(ModelError::Shape { .. })));
        let mut q = LmiProblem::new();
        let x = q.sym_pd("X", 1);
        let mut l = BlockLmi::new("nan", vec![1]);
        l.add(0, 0, Affine::lxr(&dmatrix![f64::NAN], x, &dmatrix![1.0]));
        q.add_lmi(l);
        assert!(matches!(q.validate(), Err(ModelError::NonFinite { .. })));
    }

    #[test]
    fn transposed_full_variable_terms() {
        let mut p = LmiProblem::new();
        let s = p.full("S", 1, 2);
        let mut l = BlockLmi::new("t", vec![2, 1]);
        // block (1,0) = S (1×2); block (0,1) is Sᵀ.
        l.add(1, 0, Affine::var(s));
        p.add_lmi(l);
        assert_eq!(p.validate(), Ok(()));
        let mut v = Values::zeros(&p);
        v.mats[0] = dmatrix![1.0, 2.0];
        let m = p.lmis[0].eval(&v);
        assert_eq!(m, dmatrix![0.0, 0.0, 1.0; 0.0, 0.0, 2.0; 1.0, 2.0, 0.0]);
        let t = Affine::var(s).transpose();
        assert_eq!(t.terms[0].shape(), Ok((2, 1)));
    }
}
