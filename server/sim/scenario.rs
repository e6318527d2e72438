//! Realisations of the uncertainty Σ(t), Σd(t), the disturbance ζ and the delay d(t)
//! (SPEC §0, §8; paper Assumptions 3 and 4).
//!
//! Every realisation satisfies the assumptions *exactly* along the trajectory:
//!
//! | kind | Σ(t) (likewise Σd, with cos for sin) | ‖Σ‖ |
//! |---|---|---|
//! | `none` | 0 | 0 |
//! | `sinusoidal` | sin(ωt)·I_{qa×qb} (the partial identity) | \|sin ωt\| ≤ 1 |
//! | `random_constant` | M/‖M‖, M with i.i.d. U[−1, 1] entries, drawn once | 1 |
//! | `random_piecewise` | a new M/‖M‖ every `switch_period` seconds | 1 |
//! | `adversarial` | a bᵀ/(‖a‖‖b‖), a = DᵀSᵀσ, b = E x (b = Ed x_d for Σd) | 1 (0 if a or b = 0) |
//!
//! The adversarial Σ is the rank-one, norm-one matrix that maximises σᵀ S D Σ E x, i.e. pushes
//! σ away from the surface as hard as the assumption allows. Without a design (controller
//! `none` on a plant with no design) a = Dᵀx instead (it pushes ‖x‖ up).
//!
//! The disturbance, with bound β_ζ(t) = kξ + km(‖x‖ + ‖x_d‖) of Assumption 4:
//!
//! | kind | ζ | ‖ζ‖/β_ζ |
//! |---|---|---|
//! | `none` | 0 | 0 |
//! | `sinusoidal` | β_ζ sin(ωt + π/4)·1/√m | \|sin\| ≤ 1 |
//! | `random` | β_ζ·w, w a random unit vector, redrawn every `switch_period` | 1 |
//! | `adversarial` | β_ζ σ/‖σ‖ (Bᵀx/‖Bᵀx‖ without a design) | 1 (0 at σ = 0) |
//!
//! Since SB = I, σ' contains ζ directly, so ζ along σ is the worst case.
//!
//! Random draws come from the run's own ChaCha20 generator (see [`super::batch`]); all of them
//! are made before the run starts, in a fixed order, so a run is reproducible bit for bit.
//!
//! Delay profiles: `constant` d, or d(t) = d0 + a sin(ωt) with 0 ≤ d0 − |a|, d0 + |a| ≤ d̄ and
//! |d'(t)| ≤ |a|ω ≤ τD (the bound is reported).

use nalgebra::DMatrix;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::kernels::{matvec, norm};

/// How Σ(t) (or Σd(t)) is realised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UncertaintyKind {
    /// Σ = 0.
    #[default]
    None,
    /// Σ = sin(ωt)·I (Σd: cos).
    Sinusoidal,
    /// One random Σ with ‖Σ‖ = 1.
    RandomConstant,
    /// A new random Σ with ‖Σ‖ = 1 every `switch_period`.
    RandomPiecewise,
    /// The worst rank-one Σ = a bᵀ/(‖a‖‖b‖).
    Adversarial,
}

/// How ζ is realised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceKind {
    /// ζ = 0.
    #[default]
    None,
    /// ζ = β_ζ sin(ωt + π/4)/√m · 1.
    Sinusoidal,
    /// ζ = β_ζ w, w a random unit vector, piecewise constant.
    Random,
    /// ζ = β_ζ σ/‖σ‖.
    Adversarial,
}

/// One scenario: how Σ, Σd and ζ are realised, and the seed of its random draws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Optional label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Σ(t).
    pub uncertainty: UncertaintyKind,
    /// Σd(t).
    pub delayed_uncertainty: UncertaintyKind,
    /// ζ.
    pub disturbance: DisturbanceKind,
    /// Seed of the run's generator.
    pub seed: u64,
    /// ω of the sinusoidal realisations (rad/s).
    pub omega: f64,
    /// Period of the piecewise-constant random realisations (s).
    pub switch_period: f64,
}

/// The delay profile d(t).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DelayProfile {
    /// d(t) = d.
    Constant {
        /// Seconds.
        d: f64,
    },
    /// d(t) = d0 + a sin(ωt).
    Sinusoidal {
        /// Mean delay (s).
        d0: f64,
        /// Amplitude a (s).
        amplitude: f64,
        /// ω (rad/s).
        omega: f64,
    },
}

impl DelayProfile {
    /// d(t).
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            DelayProfile::Constant { d } => d,
            DelayProfile::Sinusoidal { d0, amplitude, omega } => d0 + amplitude * (omega * t).sin(),
        }
    }

    /// max_t d(t).
    pub fn max(&self) -> f64 {
        match *self {
            DelayProfile::Constant { d } => d,
            DelayProfile::Sinusoidal { d0, amplitude, .. } => d0 + amplitude.abs(),
        }
    }

    /// min_t d(t).
    pub fn min(&self) -> f64 {
        match *self {
            DelayProfile::Constant { d } => d,
            DelayProfile::Sinusoidal { d0, amplitude, .. } => d0 - amplitude.abs(),
        }
    }

    /// sup |d'(t)| = |a|ω (0 for a constant delay).
    pub fn rate_bound(&self) -> f64 {
        match *self {
            DelayProfile::Constant { .. } => 0.0,
            DelayProfile::Sinusoidal { amplitude, omega, .. } => amplitude.abs() * omega.abs(),
        }
    }
}

/// Draw a qa×qb matrix with U[−1, 1] entries scaled to spectral norm 1 (0 if degenerate).
fn unit_random_matrix<R: Rng>(rng: &mut R, rows: usize, cols: usize) -> (DMatrix<f64>, f64) {
    let m = DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..=1.0));
    let nrm = crate::linalg::norm2(&m);
    if nrm > 0.0 && nrm.is_finite() { (m / nrm, 1.0) } else { (DMatrix::zeros(rows, cols), 0.0) }
}

fn piece_count(horizon: f64, period: f64) -> usize {
    ((horizon / period).ceil().max(0.0) as usize).saturating_add(2)
}

/// A realised Σ(t) (or Σd(t)) for one run.
#[derive(Debug, Clone)]
pub struct UncertaintyReal {
    kind: UncertaintyKind,
    rows: usize,
    cols: usize,
    omega: f64,
    phase: f64,
    period: f64,
    pieces: Vec<DMatrix<f64>>,
    norms: Vec<f64>,
}

impl UncertaintyReal {
    /// Realise `kind` for a qa×qb Σ over [0, horizon]. `phase` shifts the sinusoid (π/2 gives
    /// the cos used for Σd).
    pub fn new<R: Rng>(
        kind: UncertaintyKind,
        rows: usize,
        cols: usize,
        omega: f64,
        phase: f64,
        period: f64,
        horizon: f64,
        rng: &mut R,
    ) -> Self {
        let mut pieces = Vec::new();
        let mut norms = Vec::new();
        if rows > 0 && cols > 0 {
            let count = match kind {
                UncertaintyKind::RandomConstant => 1,
                UncertaintyKind::RandomPiecewise => piece_count(horizon, period),
                _ => 0,
            };
            for _ in 0..count {
                let (m, n) = unit_random_matrix(rng, rows, cols);
                pieces.push(m);
                norms.push(n);
            }
        }
        Self { kind, rows, cols, omega, phase, period, pieces, norms }
    }

    /// The kind.
    pub fn kind(&self) -> UncertaintyKind {
        self.kind
    }

    /// out = Σ(t)·b (length qa) for b (length qb); `a` is the adversarial direction (length
    /// qa, only read for `adversarial`). Returns ‖Σ(t)‖.
    #[inline(always)]
    pub fn apply(&self, t: f64, b: &[f64], a: &[f64], out: &mut [f64]) -> f64 {
        out.iter_mut().for_each(|o| *o = 0.0);
        if self.rows == 0 || self.cols == 0 {
            return 0.0;
        }
        match self.kind {
            UncertaintyKind::None => 0.0,
            UncertaintyKind::Sinusoidal => {
                let s = (self.omega * t + self.phase).sin();
                let r = self.rows.min(self.cols);
                for i in 0..r {
                    out[i] = s * b[i];
                }
                s.abs()
            }
            UncertaintyKind::RandomConstant | UncertaintyKind::RandomPiecewise => {
                let idx = if self.kind == UncertaintyKind::RandomConstant {
                    0
                } else {
                    ((t / self.period).floor().max(0.0) as usize).min(self.pieces.len() - 1)
                };
                matvec(&self.pieces[idx], b, out);
                self.norms[idx]
            }
            UncertaintyKind::Adversarial => {
                let na = norm(a);
                let nb = norm(b);
                if na > 0.0 && nb > 0.0 {
                    // Σ b = a (bᵀb)/(‖a‖‖b‖) = a ‖b‖/‖a‖.
                    let f = nb / na;
                    for (o, &ai) in out.iter_mut().zip(a) {
                        *o = f * ai;
                    }
                    // ‖a bᵀ‖/(‖a‖‖b‖) = 1 for a rank-one matrix.
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// A realised ζ for one run.
#[derive(Debug, Clone)]
pub struct DisturbanceReal {
    kind: DisturbanceKind,
    m: usize,
    omega: f64,
    period: f64,
    dirs: Vec<f64>,
}

impl DisturbanceReal {
    /// Realise `kind` for an m-vector over [0, horizon].
    pub fn new<R: Rng>(kind: DisturbanceKind, m: usize, omega: f64, period: f64, horizon: f64, rng: &mut R) -> Self {
        let mut dirs = Vec::new();
        if kind == DisturbanceKind::Random {
            let count = piece_count(horizon, period);
            dirs.reserve(count * m);
            for _ in 0..count {
                let start = dirs.len();
                for _ in 0..m {
                    dirs.push(rng.random_range(-1.0..=1.0));
                }
                let nrm = norm(&dirs[start..]);
                for v in &mut dirs[start..] {
                    *v = if nrm > 0.0 { *v / nrm } else { 0.0 };
                }
            }
        }
        Self { kind, m, omega, period, dirs }
    }

    /// The kind.
    pub fn kind(&self) -> DisturbanceKind {
        self.kind
    }

    /// ζ into `out` given the bound β_ζ = kξ + km(‖x‖ + ‖x_d‖) and the adversarial direction
    /// `dir` (σ, or Bᵀx without a design). Returns ‖ζ‖/β_ζ (0 when β_ζ = 0 and ζ = 0).
    #[inline]
    pub fn apply(&self, t: f64, bound: f64, dir: &[f64], out: &mut [f64]) -> f64 {
        ratio(self.apply_norm(t, bound, dir, out), bound)
    }

    /// [`Self::apply`], returning ‖ζ‖ instead of the ratio (the stepping loop divides only
    /// when the ratio can raise its maximum).
    #[inline(always)]
    pub fn apply_norm(&self, t: f64, bound: f64, dir: &[f64], out: &mut [f64]) -> f64 {
        match self.kind {
            DisturbanceKind::None => {
                out.iter_mut().for_each(|o| *o = 0.0);
                0.0
            }
            DisturbanceKind::Sinusoidal => {
                let s = (self.omega * t + std::f64::consts::FRAC_PI_4).sin();
                let v = bound * s / (self.m as f64).sqrt();
                out.iter_mut().for_each(|o| *o = v);
                norm(out)
            }
            DisturbanceKind::Random => {
                let pieces = self.dirs.len() / self.m.max(1);
                let idx = ((t / self.period).floor().max(0.0) as usize).min(pieces.saturating_sub(1));
                let w = &self.dirs[idx * self.m..(idx + 1) * self.m];
                for (o, &wi) in out.iter_mut().zip(w) {
                    *o = bound * wi;
                }
                norm(out)
            }
            DisturbanceKind::Adversarial => {
                let nd = norm(dir);
                if nd > 0.0 {
                    let f = bound / nd;
                    for (o, &di) in out.iter_mut().zip(dir) {
                        *o = f * di;
                    }
                } else {
                    out.iter_mut().for_each(|o| *o = 0.0);
                }
                norm(out)
            }
        }
    }
}

/// ‖ζ‖/β_ζ (0 for 0/0, ∞ for ζ ≠ 0 with β_ζ = 0).
#[inline]
pub fn ratio(z: f64, bound: f64) -> f64 {
    if bound > 0.0 {
        z / bound
    } else if z == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha20Rng;

    #[test]
    fn realisations_respect_the_bounds() {
        let mut rng = ChaCha20Rng::seed_from_u64(3);
        for kind in [
            UncertaintyKind::None,
            UncertaintyKind::Sinusoidal,
            UncertaintyKind::RandomConstant,
            UncertaintyKind::RandomPiecewise,
            UncertaintyKind::Adversarial,
        ] {
            let r = UncertaintyReal::new(kind, 2, 3, 1.3, 0.0, 0.25, 2.0, &mut rng);
            let b = [0.3, -1.0, 2.0];
            let a = [0.5, -0.2];
            let mut out = [0.0; 2];
            for k in 0..100 {
                let t = k as f64 * 0.02;
                let nrm = r.apply(t, &b, &a, &mut out);
                assert!(nrm <= 1.0 + 1e-15, "{kind:?}: ‖Σ‖ = {nrm}");
                // ‖Σ b‖ ≤ ‖Σ‖‖b‖.
                assert!(norm(&out) <= nrm * norm(&b) * (1.0 + 1e-12) + 1e-15);
            }
        }
        // Random pieces really have norm one (independent check with nalgebra's SVD).
        let r = UncertaintyReal::new(UncertaintyKind::RandomPiecewise, 3, 2, 1.0, 0.0, 0.5, 2.0, &mut rng);
        for p in &r.pieces {
            assert!((crate::linalg::norm2(p) - 1.0).abs() < 1e-12);
        }
        for kind in
            [DisturbanceKind::None, DisturbanceKind::Sinusoidal, DisturbanceKind::Random, DisturbanceKind::Adversarial]
        {
            let d = DisturbanceReal::new(kind, 2, 2.0, 0.3, 2.0, &mut rng);
            let mut out = [0.0; 2];
            for k in 0..100 {
                let t = k as f64 * 0.02;
                let ratio = d.apply(t, 0.7, &[1.0, -3.0], &mut out);
                assert!(ratio <= 1.0 + 1e-12, "{kind:?}: {ratio}");
                assert!((norm(&out) - 0.7 * ratio).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn delay_profile_bounds() {
        let p = DelayProfile::Sinusoidal { d0: 0.3, amplitude: 0.1, omega: 2.0 };
        assert!((p.max() - 0.4).abs() < 1e-15 && (p.min() - 0.2).abs() < 1e-15);
        assert!((p.rate_bound() - 0.2).abs() < 1e-15);
        for k in 0..1000 {
            let t = k as f64 * 0.01;
            let d = p.at(t);
            assert!(d >= p.min() - 1e-15 && d <= p.max() + 1e-15);
        }
    }
}
