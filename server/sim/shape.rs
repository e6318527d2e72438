//! Shape specialisation of the stepping loop (SPEC §8, "Numerics"): the loop of plant (1),
//! observer (12), η (18)/(27) and controller (22)/(32) is generic over its dimensions
//! ([`Dims`]), either read from the [`Model`] at run time ([`Dyn`]) or fixed at compile time
//! for common shapes ([`Fix`]), where the stage's work buffers live on the stack and every
//! product is unrolled. [`Sz`] is the dimensions as values, the one form the loop reads.

use super::model::Model;

/// Dimensions of the stepping loop, fixed at compile time for common shapes.
///
/// The closed loop's `run_one` dispatches once per run on (n, m, q, qa, qb, qda, qdb): for
/// the shapes listed there the loop is monomorphised with these as constants (every product
/// and norm of a stage is then a fully unrolled, bounds-check-free expression); any other
/// shape runs the same code with the dimensions read from the [`Model`] ([`Dyn`]). Results
/// are bit-identical either way: only the loop bounds change, never the order of operations.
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
    /// Length of the stage's stack work buffer [v; gv; ζ; a; a_d] (v and gv as laid out by
    /// `Sz`).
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
#[derive(Debug, Clone, Copy)]
pub(super) struct Sz {
    /// The values are compile-time constants ([`Dims::FIXED`]).
    pub fixed: bool,
    /// n.
    pub n: usize,
    /// m.
    pub m: usize,
    /// q.
    pub q: usize,
    /// n + q.
    pub nd: usize,
    /// dim σ.
    pub ms: usize,
    /// Columns of D.
    pub qa: usize,
    /// Rows of E.
    pub qb: usize,
    /// Columns of Dd.
    pub qda: usize,
    /// Rows of Ed.
    pub qdb: usize,
}

impl Sz {
    /// Length of a stage's v = [x; ẑ; x_d; ẑ_d; u + ζ; ΣEx; ΣdEdx_d].
    #[inline(always)]
    pub fn v_len(self) -> usize {
        2 * self.nd + self.m + self.qa + self.qda
    }

    /// Length of a stage's gv = [σ; E x; σ_d; Ed x_d].
    #[inline(always)]
    pub fn gv_len(self) -> usize {
        2 * self.ms + self.qb + self.qdb
    }

    /// Offset of σ_d in gv.
    #[inline(always)]
    pub fn sigma_d_at(self) -> usize {
        self.ms + self.qb
    }
}

impl Model {
    /// The dimensions of shape `D`: its constants if fixed, else the model's.
    #[inline(always)]
    pub(super) fn sz<D: Dims>(&self) -> Sz {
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
    pub(super) fn is<D: Dims>(&self) -> bool {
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
