//! What a run of the closed loop of SPEC §8 needs that does not change between runs, built
//! once per batch: the plant (1), observer (12) and surface matrices as row-major [`Mat`]s,
//! the gains k1–k4 and α of (23)/(33), the η dynamics of (18)/(27), the controller's δ and
//! sample-and-hold period of (22)/(32), the bounds kξ, km of Assumption 4, ẑ(0) = W^g φ̂ of
//! (12) ([`Model`]); and where each run comes from ([`RunPlan`]).
//!
//! The surface maps are stacked so that one product gives what a stage needs:
//! [σ; E x] = [F C; E] x and [σ_d; Ed x_d] = [F C; Ed] x_d (σ = F y = F C x, SPEC §2), and the
//! inputs of (1) are one block [B D Dd] acting on [u + ζ; Σ E x; Σd Ed x_d]. The adversarial
//! directions a = DᵀSᵀσ, a_d = DdᵀSᵀσ of the uncertainty (Assumption 3, see
//! [`super::scenario`]) are precomputed as DᵀSᵀ and DdᵀSᵀ.

use nalgebra::DMatrix;
use serde::Serialize;

use super::kernels::{Mat, matvec};
use super::request::{ControllerKind, SimulationSpec};
use crate::bounds::EtaDynamics;
use crate::design::DesignReport;
use crate::gains::Case;
use crate::plant::Plant;
use crate::request::Constants;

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
    /// n + q: [x; ẑ].
    pub(super) nd: usize,
    /// dim σ (m with a design, else 0).
    pub(super) ms: usize,
    /// Columns of D, rows of E, columns of Dd, rows of Ed (Σ is qa×qb, Σd qda×qdb).
    pub(super) qa: usize,
    pub(super) qb: usize,
    pub(super) qda: usize,
    pub(super) qdb: usize,
    /// [σ; E x] = [F C; E] x.
    pub(super) gx: Mat,
    /// [σ_d; Ed x_d] = [F C; Ed] x_d.
    pub(super) gxd: Mat,
    /// A and Ad of (1).
    pub(super) a: Mat,
    pub(super) ad: Mat,
    /// [B D Dd] of (1), acting on [u + ζ; Σ E x; Σd Ed x_d].
    pub(super) inputs: Mat,
    /// J, Jd, W^g A B, W^g Ad B of (12).
    pub(super) j: Mat,
    pub(super) jd: Mat,
    pub(super) wgab: Mat,
    pub(super) wgadb: Mat,
    /// Bᵀ (the adversarial disturbance direction Bᵀx without a design).
    pub(super) bt: Mat,
    /// C (y = C x, for the recording).
    pub(super) c: Mat,
    /// W^g (z = W^g x, e = ẑ − W^g x).
    pub(super) wg: Mat,
    /// DᵀSᵀ and DdᵀSᵀ (Dᵀ and Ddᵀ without a design): the adversarial Σ and Σd directions.
    pub(super) adv_a: Mat,
    pub(super) adv_ad: Mat,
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
    /// δ of (22)/(32).
    pub(super) delta: f64,
    /// Steps per sample period Ts (zero-order hold), if any.
    pub(super) hold_steps: Option<u64>,
    /// kξ and km of Assumption 4.
    pub(super) k_xi: f64,
    pub(super) k_m: f64,
    /// The paper's constants (β, ε, γ, e0 are reported beside the observed values).
    pub constants: Constants,
    /// ẑ(0) = W^g φ̂ (also ẑ before t = 0).
    pub(super) zhat0: Vec<f64>,
}

impl Model {
    /// Build the loop from the plant and (optionally) the design: F, S, W^g, J and Jd from its
    /// `surface`, W^g A B and W^g Ad B from its `observer`, the case, gains and η from its
    /// `controller`.
    pub fn new(plant: &Plant, design: Option<&DesignReport>, constants: Constants, spec: &SimulationSpec) -> Self {
        let n = plant.n();
        let m = plant.m();
        let p = plant.p();
        let (q, fc, wg, j, jd, wgab, wgadb, adv_a, adv_ad, gains, eta) = match design {
            Some(d) => {
                let (sf, obs, cd) = (&d.surface, &d.observer, &d.controller);
                let q = sf.form.w.ncols();
                let fc = &sf.f * &plant.c;
                // Adversarial Σ direction a = DᵀSᵀσ (σ = F C x).
                let adv_a = plant.d.transpose() * sf.s.transpose();
                let adv_ad = plant.dd.transpose() * sf.s.transpose();
                let gains = LoopGains { k1: cd.k1, k2: cd.k2, k3: cd.k3, k4: cd.k4, alpha: cd.alpha };
                (
                    q,
                    fc,
                    sf.form.wg.clone(),
                    sf.form.j.clone(),
                    sf.form.jd.clone(),
                    obs.wg_a_b.clone(),
                    obs.wg_ad_b.clone(),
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
            case: design.map(|d| d.controller.case),
            delta: spec.delta,
            hold_steps: spec.hold_steps,
            k_xi: plant.k_xi,
            k_m: plant.k_m,
            constants,
            zhat0,
        }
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
