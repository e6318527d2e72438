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
//! block with the matrices as the paper writes them (no zero blocks are multiplied), one
//! helper per equation. The whole loop is monomorphised for common shapes ([`Dims`],
//! [`super::shape`]). The control is evaluated at every RK4 stage, or, with a
//! sample period Ts, computed at the sample instants from the state there and held (the
//! observer and η stay continuous). Controller `none` sets u = 0; the observer and η still
//! run when a design exists, so e and η are reported for comparison.
//!
//! Each step point t_k = k·h is observed by [`super::metrics`] (reaching, ‖e‖/η,
//! Razumikhin ratios, ‖z‖, chattering) and possibly stored for the JSON traces and the Rerun
//! recording ([`super::trace`]). No allocation happens inside the stepping loop: every buffer,
//! trace vector and random realisation is sized before the first step.
//!
//! What does not change between runs is the [`Model`] ([`super::model`]); the products and
//! norms are the slice kernels of [`super::kernels`].

use std::marker::PhantomData;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;

use super::history::{FixedLag, History, InitialFunction};
use super::integrator::{Rhs, Rk4, Stage};
use super::kernels::{norm, norm_sq};
use super::metrics::{AssumptionViolation, MetricsAcc, may_raise};
use super::model::{Model, RunPlan};
use super::request::SimulationSpec;
use super::scenario::{
    DelayProfile, DisturbanceKind, DisturbanceReal, UncertaintyKind, UncertaintyReal, ratio as zeta_ratio,
};
use super::shape::{Dims, Dyn, Fix, Sz};
use super::trace::{FinalState, RecordedRun, RunResult, RunScenario, StepPoint, Traces};

/// The random realisations of a run, drawn before the first step.
struct Draws {
    /// Offset added to φ (Monte Carlo spread).
    offset: Vec<f64>,
    /// Σ(t).
    unc: UncertaintyReal,
    /// Σd(t).
    unc_d: UncertaintyReal,
    /// ζ(t).
    dist: DisturbanceReal,
}

impl Draws {
    /// All random draws of a run, from its own generator, in a fixed order: the x0 offset,
    /// Σ, Σd, ζ.
    fn of(mo: &Model, spec: &SimulationSpec, plan: &RunPlan, sz: Sz) -> Self {
        let (n, m) = (sz.n, sz.m);
        let scen = &spec.scenarios[plan.scenario_index];
        let horizon = spec.end_time();
        let mut rng = run_rng(plan.seed, plan.stream);
        let spread = spec.monte_carlo.map_or(0.0, |mc| mc.x0_spread);
        let offset: Vec<f64> =
            (0..n).map(|_| if spread > 0.0 { rng.random_range(-spread..=spread) } else { 0.0 }).collect();
        let (qa, qb) = (mo.qa, mo.qb);
        let (qda, qdb) = (mo.qda, mo.qdb);
        let unc =
            UncertaintyReal::new(scen.uncertainty, qa, qb, scen.omega, 0.0, scen.switch_period, horizon, &mut rng);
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
        Self { offset, unc, unc_d, dist }
    }
}

/// Per-run state, buffers and realisations of the loop.
struct Loop<'a> {
    mo: &'a Model,
    spec: &'a SimulationSpec,
    phi: &'a InitialFunction,
    hist: History,
    unc: UncertaintyReal,
    unc_d: UncertaintyReal,
    dist: DisturbanceReal,
    offset: Vec<f64>,
    u: Vec<f64>,
    u_held: Vec<f64>,
    zdir: Vec<f64>,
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

/// The stage work buffers of a loop with run-time dimensions ([`Dyn`]; a monomorphised loop
/// keeps them on the stack, [`Dims::Work`]).
struct DynWork {
    /// v = [x; ẑ; x_d; ẑ_d; u + ζ; ΣEx; ΣdEdx_d].
    v: Vec<f64>,
    /// gv = [σ; E x; σ_d; Ed x_d].
    gv: Vec<f64>,
    zeta: Vec<f64>,
    adv: Vec<f64>,
    advd: Vec<f64>,
}

/// v, gv, ζ, a, a_d of one stage evaluation.
type StageBufs<'b> = (&'b mut [f64], &'b mut [f64], &'b mut [f64], &'b mut [f64], &'b mut [f64]);

impl DynWork {
    fn new(sz: Sz) -> Self {
        Self {
            v: vec![0.0; sz.v_len()],
            gv: vec![0.0; sz.gv_len()],
            zeta: vec![0.0; sz.m],
            adv: vec![0.0; sz.qa],
            advd: vec![0.0; sz.qda],
        }
    }

    #[inline(always)]
    fn bufs(&mut self) -> StageBufs<'_> {
        (&mut self.v, &mut self.gv, &mut self.zeta, &mut self.adv, &mut self.advd)
    }
}

/// Split a monomorphised loop's stack buffer into v, gv, ζ, a, a_d.
#[inline(always)]
fn split_work(work: &mut [f64], z: Sz) -> StageBufs<'_> {
    let (v, rest) = work.split_at_mut(z.v_len());
    let (gv, rest) = rest.split_at_mut(z.gv_len());
    let (zeta, rest) = rest.split_at_mut(z.m);
    let (adv, advd) = rest.split_at_mut(z.qa);
    (v, gv, zeta, adv, advd)
}

impl<'a> Loop<'a> {
    fn new(mo: &'a Model, spec: &'a SimulationSpec, sz: Sz, draws: Draws) -> Self {
        let (m, nd, ms) = (sz.m, sz.nd, sz.ms);
        let h = spec.step;
        Loop {
            mo,
            spec,
            phi: &spec.history,
            hist: History::new(nd, h, spec.delay.max()),
            unc: draws.unc,
            unc_d: draws.unc_d,
            dist: draws.dist,
            offset: draws.offset,
            u: vec![0.0; m],
            u_held: vec![0.0; m],
            zdir: vec![0.0; m],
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
        }
    }

    /// σ of the last evaluation.
    fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// ds = f(t, s) of plant (1), observer (12), η (18)/(27) and controller (22)/(32);
    /// returns ‖u‖² at this stage.
    #[inline(always)]
    fn eval<D: Dims>(&mut self, dw: &mut DynWork, stage: Stage, k: u64, t: f64, s: &[f64], ds: &mut [f64]) -> f64 {
        let z = self.mo.sz::<D>();
        let (n, nd) = (z.n, z.nd);
        let s = &s[..nd + 1];
        // Work buffers: v = [x; ẑ; x_d; ẑ_d; u + ζ; ΣEx; ΣdEdx_d], gv = [σ; E x; σ_d; Ed x_d].
        // A monomorphised loop keeps them on the stack (in registers once unrolled); the
        // values read after the stage (x_d, ẑ_d, σ) are copied to `delayed` and `sigma`.
        let mut work = D::work();
        let (v, gv, zeta, adv, advd) = if D::FIXED { split_work(work.as_mut(), z) } else { dw.bufs() };
        v[..nd].copy_from_slice(&s[..nd]);
        self.lookup_delayed(stage, k, t, z, &mut v[nd..2 * nd]);
        let (sn, sdn) = self.sliding_variables(stage, z, v, gv);
        let eta = s[nd];
        self.control(stage, k, z, &s[n..nd], eta, gv, (sn, sdn));
        self.disturbance(t, z, v, gv, zeta);
        self.uncertainty(t, z, v, gv, adv, advd);
        observer_rate(self.mo, z, v, gv, &mut ds[n..nd]);
        plant_rate(self.mo, z, v, &mut ds[..n]);
        ds[nd] = self.eta_rate(eta, sn, sdn);
        norm_sq(&self.u[..z.m])
    }

    /// sd = [x_d; ẑ_d] = [x; ẑ](t − d(t)): from φ and ẑ(0) before t = 0, else from the
    /// history (SPEC §8). K3 runs at the same time t + h/2 as K2, so it reuses K2's lookup
    /// (same values, same bits).
    #[inline(always)]
    fn lookup_delayed(&mut self, stage: Stage, k: u64, t: f64, z: Sz, sd: &mut [f64]) {
        let (n, nd) = (z.n, z.nd);
        if stage == Stage::K3 {
            sd.copy_from_slice(&self.delayed[..nd]);
            self.extrapolated += u64::from(self.last_lookup_extrapolated);
            return;
        }
        let dt = self.spec.delay.at(t);
        self.last_delay = dt;
        let tau = t - dt;
        let extrapolated = if tau <= 0.0 {
            self.phi.eval(tau, &self.offset, &mut sd[..n]);
            sd[n..nd].copy_from_slice(&self.mo.zhat0);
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
            self.delayed[..nd].copy_from_slice(sd);
        }
    }

    /// gv = [σ; E x; σ_d; Ed x_d]: σ = F y = F C x (SPEC §2), σ_d = F C x_d, and the inputs
    /// E x, Ed x_d of Σ, Σd; returns (‖σ‖, ‖σ_d‖) (0 without a design).
    #[inline(always)]
    fn sliding_variables(&mut self, stage: Stage, z: Sz, v: &[f64], gv: &mut [f64]) -> (f64, f64) {
        let mo = self.mo;
        let (n, nd, ms) = (z.n, z.nd, z.ms);
        let osd = z.sigma_d_at();
        mo.gx.mul_sized(z.fixed, osd, n, &v[..n], &mut gv[..osd]);
        mo.gxd.mul_sized(z.fixed, ms + z.qdb, n, &v[nd..nd + n], &mut gv[osd..z.gv_len()]);
        let (sn, sdn) = if mo.has_design { (norm(&gv[..ms]), norm(&gv[osd..osd + ms])) } else { (0.0, 0.0) };
        self.last_sigma_norm = sn;
        if stage == Stage::K1 {
            // σ at the step point, for the traces.
            self.sigma[..ms].copy_from_slice(&gv[..ms]);
        }
        (sn, sdn)
    }

    /// The control (22)/(32), u = −k1 σ − (k2 (‖ẑ‖ + η) + k3 + k4 ‖σ_d‖) σ/(‖σ‖ + δ), at
    /// every stage or sampled at K1 every `hold_steps` steps and held (ZOH); u = 0 with
    /// controller `none`. `norms` = (‖σ‖, ‖σ_d‖).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn control(&mut self, stage: Stage, k: u64, z: Sz, zhat: &[f64], eta: f64, gv: &[f64], norms: (f64, f64)) {
        let mo = self.mo;
        let (m, ms) = (z.m, z.ms);
        let (sn, sdn) = norms;
        if let (true, Some(g)) = (mo.active, mo.gains) {
            let sample_now = match mo.hold_steps {
                None => true,
                Some(hold) => stage == Stage::K1 && k % hold == 0,
            };
            if sample_now {
                let zn = norm(zhat);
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
    }

    /// ζ (Assumption 4) with bound β_ζ = kξ + km(‖x‖ + ‖x_d‖), the instrument max ‖ζ‖/β_ζ,
    /// and the input u + ζ of (1) into v.
    #[inline(always)]
    fn disturbance(&mut self, t: f64, z: Sz, v: &mut [f64], gv: &[f64], zeta: &mut [f64]) {
        let mo = self.mo;
        let (n, nd, m, ms) = (z.n, z.nd, z.m, z.ms);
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
        if may_raise(zeta_norm, bound, self.max_zeta_ratio) {
            let ratio = zeta_ratio(zeta_norm, bound);
            if ratio > self.max_zeta_ratio || ratio.is_nan() {
                self.max_zeta_ratio = ratio;
            }
        }
        let ow = 2 * nd;
        for ((wi, &ui), &zi) in v[ow..ow + m].iter_mut().zip(&self.u[..m]).zip(&zeta[..m]) {
            *wi = ui + zi;
        }
    }

    /// Σ(t) E x and Σd(t) Ed x_d (Assumption 3) into v, and the instruments max ‖Σ‖, ‖Σd‖;
    /// `adv`, `advd` hold the adversarial directions a = DᵀSᵀσ, a_d = DdᵀSᵀσ.
    #[inline(always)]
    fn uncertainty(&mut self, t: f64, z: Sz, v: &mut [f64], gv: &[f64], adv: &mut [f64], advd: &mut [f64]) {
        let mo = self.mo;
        let (n, nd, m, ms) = (z.n, z.nd, z.m, z.ms);
        let (qa, qb, qda, qdb) = (z.qa, z.qb, z.qda, z.qdb);
        let osd = z.sigma_d_at();
        let ow = 2 * nd;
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
    }

    /// η' of (18)/(27) (0 without η dynamics).
    #[inline(always)]
    fn eta_rate(&self, eta: f64, sn: f64, sdn: f64) -> f64 {
        match self.mo.eta {
            Some(eta_dyn) if self.mo.has_design => eta_dyn.derivative(eta, sn, sdn),
            _ => 0.0,
        }
    }
}

/// Observer (12): dz = ẑ' = J ẑ + Jd ẑ_d + W^g A B σ + W^g Ad B σ_d.
#[inline(always)]
fn observer_rate(mo: &Model, z: Sz, v: &[f64], gv: &[f64], dz: &mut [f64]) {
    let (n, nd, ms) = (z.n, z.nd, z.ms);
    let osd = z.sigma_d_at();
    let (zh, zhd) = (&v[n..nd], &v[nd + n..2 * nd]);
    mo.j.mul_sized(z.fixed, z.q, z.q, zh, dz);
    mo.jd.mul_acc_sized(z.fixed, z.q, z.q, zhd, dz);
    mo.wgab.mul_acc_sized(z.fixed, z.q, ms, &gv[..ms], dz);
    mo.wgadb.mul_acc_sized(z.fixed, z.q, ms, &gv[osd..osd + ms], dz);
}

/// Plant (1): dx = x' = A x + Ad x_d + B (u + ζ) + D Σ E x + Dd Σd Ed x_d (the terms that
/// wait for the control last).
#[inline(always)]
fn plant_rate(mo: &Model, z: Sz, v: &[f64], dx: &mut [f64]) {
    let (n, nd) = (z.n, z.nd);
    mo.a.mul_sized(z.fixed, n, n, &v[..n], dx);
    mo.ad.mul_acc_sized(z.fixed, n, n, &v[nd..nd + n], dx);
    let ow = 2 * nd;
    let ic = z.m + z.qa + z.qda;
    mo.inputs.mul_acc_sized(z.fixed, n, ic, &v[ow..ow + ic], dx);
}

/// Stages K2–K4 of step k, accumulating the stage-weighted ‖u‖² (control energy).
struct Stages<'l, 'a, D> {
    lp: &'l mut Loop<'a>,
    work: &'l mut DynWork,
    k: u64,
    u2: f64,
    shape: PhantomData<D>,
}

impl<D: Dims> Rhs for Stages<'_, '_, D> {
    #[inline(always)]
    fn eval(&mut self, stage: Stage, t: f64, y: &[f64], dy: &mut [f64]) {
        self.u2 += stage.weight() * self.lp.eval::<D>(self.work, stage, self.k, t, y, dy);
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

/// One run of shape `D`: set up (draws, loop, initial state, outputs), step, then the metrics
/// and the result.
fn run_one_sized<D: Dims>(
    model: &Model,
    spec: &SimulationSpec,
    plan: &RunPlan,
    record: bool,
    batch_reasons: &[String],
) -> (RunResult, Option<RecordedRun>) {
    let mo = model;
    let sz = mo.sz::<D>();
    let mut lp = Loop::new(mo, spec, sz, Draws::of(mo, spec, plan, sz));
    let mut work = DynWork::new(sz);
    let mut s = initial_state(mo, spec, sz, &lp.offset);
    let mut out = Outputs::new(mo, spec, plan, sz, record);
    let mut acc = MetricsAcc::new(sz.m, mo, spec);
    let end = step_all::<D>(&mut lp, &mut work, &mut out, &mut acc, &mut s);
    let result = lp.into_result(plan, &acc, &s, end, out.traces, batch_reasons);
    (result, out.rec)
}

/// Initial state s(0) = [x(0); ẑ(0); η(0)]: x(0) = φ(0) + offset, ẑ(0) = W^g φ̂, η(0) = k e0
/// (0 without η dynamics).
fn initial_state(mo: &Model, spec: &SimulationSpec, sz: Sz, offset: &[f64]) -> Vec<f64> {
    let (n, nd) = (sz.n, sz.nd);
    let mut s = vec![0.0; nd + 1];
    spec.history.eval(0.0, offset, &mut s[..n]);
    s[n..nd].copy_from_slice(&mo.zhat0);
    let eta_on = mo.has_design && mo.eta.is_some();
    s[nd] = if eta_on { mo.eta.map_or(0.0, |e| e.eta0) } else { 0.0 };
    s
}

/// How the stepping ended.
struct StepEnd {
    /// The last step point reached (the stop time if diverged).
    last_t: f64,
    /// When the run diverged, if it did.
    diverged_at: Option<f64>,
    /// ∫ ‖u‖² dt (RK4 stage quadrature).
    energy: f64,
}

/// Step from t = 0 to the horizon (or until divergence), observing every step point t_k = k·h.
#[inline(always)]
fn step_all<D: Dims>(
    lp: &mut Loop<'_>,
    work: &mut DynWork,
    out: &mut Outputs,
    acc: &mut MetricsAcc,
    s: &mut [f64],
) -> StepEnd {
    let (mo, spec) = (lp.mo, lp.spec);
    let sz = mo.sz::<D>();
    let (n, nd) = (sz.n, sz.nd);
    let h = spec.step;
    let steps = spec.steps;
    let mut rk = Rk4::new(nd + 1);
    let mut end = StepEnd { last_t: 0.0, diverged_at: None, energy: 0.0 };
    let bound2 = spec.divergence_bound * spec.divergence_bound;
    // ‖x‖² at the current step point: computed once per step, by the divergence test below,
    // and observed at the next step point.
    let mut x2 = norm_sq(&s[..n]);
    for k in 0..=steps {
        let t = k as f64 * h;
        end.last_t = t;
        lp.hist.push_value(k, &s[..nd]);
        let u2 = lp.eval::<D>(work, Stage::K1, k, t, s, rk.k1_mut());
        lp.hist.set_derivative(k, &rk.k1()[..nd]);

        let last = k == steps;
        out.observe(lp, acc, sz, k, t, s, x2, last);
        if last {
            break;
        }

        let mut stages =
            Stages::<D> { lp: &mut *lp, work: &mut *work, k, u2: u2 * Stage::K1.weight(), shape: PhantomData };
        rk.complete_step(t, h, &mut s[..nd + 1], &mut stages);
        end.energy += h * stages.u2;

        // ‖x‖ > divergence_bound: the square root only when ‖x‖² is not safely inside.
        x2 = norm_sq(&s[..n]);
        let inside = x2 <= bound2 * (1.0 - 1e-15) || norm(&s[..n]) <= spec.divergence_bound;
        if !s[..nd + 1].iter().all(|v| v.is_finite()) || !inside {
            end.diverged_at = Some((k + 1) as f64 * h);
            end.last_t = (k + 1) as f64 * h;
            break;
        }
    }
    end
}

/// A countdown to the next stored step point: every `every`-th point, and the last.
struct Every {
    every: u64,
    left: u64,
}

impl Every {
    fn new(every: u64) -> Self {
        Self { every, left: 0 }
    }

    /// Whether this step point is stored (`last`: the run's last point, always stored).
    #[inline(always)]
    fn tick(&mut self, last: bool) -> bool {
        let now = self.left == 0 || last;
        self.left = if self.left == 0 { self.every - 1 } else { self.left - 1 };
        now
    }
}

/// What a run keeps of its step points: the JSON traces, the recording (if any), and the
/// buffers of the step-point observation.
struct Outputs {
    traces: Traces,
    rec: Option<RecordedRun>,
    json_every: Every,
    rec_every: Every,
    /// ‖e‖ and η are traced.
    with_e_norm: bool,
    with_eta: bool,
    /// y = C x (p), z = W^g x, z_d = W^g x_d, e = ẑ − z, e_d = ẑ_d − z_d (q each).
    y: Vec<f64>,
    z: Vec<f64>,
    zd: Vec<f64>,
    e: Vec<f64>,
    ed: Vec<f64>,
}

impl Outputs {
    /// Traces and recording sized for the whole run, before the first step.
    fn new(mo: &Model, spec: &SimulationSpec, plan: &RunPlan, sz: Sz, record: bool) -> Self {
        let (p, q) = (mo.p, sz.q);
        let steps = spec.steps;
        let eta_on = mo.has_design && mo.eta.is_some();
        let traces = Traces::for_run(steps, spec.max_trace_points, sz, mo.has_design, eta_on);
        let every = spec.record_every.max(1);
        let rec = record.then(|| RecordedRun::for_run(plan.index, every, steps, sz, p));
        Self {
            json_every: Every::new(traces.stride),
            rec_every: Every::new(every),
            traces,
            rec,
            with_e_norm: mo.has_design,
            with_eta: eta_on,
            y: vec![0.0; p],
            z: vec![0.0; q],
            zd: vec![0.0; q],
            e: vec![0.0; q],
            ed: vec![0.0; q],
        }
    }

    /// Observe step point k (after its K1 evaluation): the observer errors, the metrics, the
    /// traces and the recording. `x2` = ‖x‖².
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn observe(&mut self, lp: &Loop<'_>, acc: &mut MetricsAcc, sz: Sz, k: u64, t: f64, s: &[f64], x2: f64, last: bool) {
        let mo = lp.mo;
        let (n, nd, m) = (sz.n, sz.nd, sz.m);
        let x = &s[..n];
        let zh = &s[n..nd];
        let eta = s[nd];
        let (e2, ed2, z2, zd2) =
            if mo.has_design { self.observer_errors(mo, sz, x, zh, &lp.delayed[..nd]) } else { (0.0, 0.0, 0.0, 0.0) };
        let en = e2.sqrt();
        if k == 0 {
            acc.start(lp.last_sigma_norm, lp.last_switch_gain, en, eta);
        }
        acc.observe(t, lp.last_sigma_norm, &lp.u[..m], x2, e2, ed2, z2, zd2, eta);

        let json_now = self.json_every.tick(last);
        let rec_now = self.rec_every.tick(last);
        let point = StepPoint {
            t,
            x,
            sigma: lp.sigma(),
            u: &lp.u,
            z_hat: zh,
            e: &self.e,
            e_norm: en,
            eta,
            delay: lp.last_delay,
        };
        if json_now {
            self.traces.push(&point, self.with_e_norm, self.with_eta);
        }
        if let Some(r) = self.rec.as_mut() {
            if rec_now {
                mo.c.mul(x, &mut self.y);
                r.push(&point, &self.y);
            }
        }
    }

    /// z = W^g x, z_d = W^g x_d, e = ẑ − z, e_d = ẑ_d − z_d at a step point (`delayed` =
    /// [x_d; ẑ_d]); returns ‖e‖², ‖e_d‖², ‖z‖², ‖z_d‖².
    #[inline(always)]
    fn observer_errors(&mut self, mo: &Model, sz: Sz, x: &[f64], zh: &[f64], delayed: &[f64]) -> (f64, f64, f64, f64) {
        let (n, q) = (sz.n, sz.q);
        let (z, zd, e, ed) = (&mut self.z[..q], &mut self.zd[..q], &mut self.e[..q], &mut self.ed[..q]);
        mo.wg.mul_sized(sz.fixed, q, n, x, z);
        mo.wg.mul_sized(sz.fixed, q, n, &delayed[..n], zd);
        for i in 0..q {
            e[i] = zh[i] - z[i];
            ed[i] = delayed[n + i] - zd[i];
        }
        (norm_sq(e), norm_sq(ed), norm_sq(z), norm_sq(zd))
    }
}

impl Loop<'_> {
    /// The run's metrics, its broken assumptions and reasons, and its result.
    fn into_result(
        self,
        plan: &RunPlan,
        acc: &MetricsAcc,
        s: &[f64],
        end: StepEnd,
        traces: Traces,
        batch_reasons: &[String],
    ) -> RunResult {
        let mo = self.mo;
        let (n, nd) = (mo.n, mo.nd);
        let metrics = acc.finish(
            end.last_t,
            norm(&s[..n]),
            end.energy,
            self.max_unc,
            self.max_unc_d,
            self.max_zeta_ratio,
            self.extrapolated,
            end.diverged_at.is_some(),
        );
        let assumption_violations = acc.violations(mo.constants.e0);
        let mut reasons: Vec<String> = batch_reasons.to_vec();
        reasons.extend(assumption_violations.iter().map(AssumptionViolation::reason));
        let outside = !reasons.is_empty();
        RunResult {
            index: plan.index,
            scenario: RunScenario {
                index: plan.scenario_index,
                scenario: self.spec.scenarios[plan.scenario_index].clone(),
                monte_carlo_index: plan.monte_carlo_index,
                stream: plan.stream,
                x0_offset: self.offset,
            },
            metrics,
            final_state: FinalState { t: end.last_t, x: s[..n].to_vec(), z_hat: s[n..nd].to_vec(), eta: s[nd] },
            diverged: end.diverged_at.is_some(),
            diverged_at: end.diverged_at,
            outside_theory: outside,
            outside_theory_reasons: reasons,
            assumption_violations,
            traces,
        }
    }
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
        let model = Model::new(&req.design.plant, Some(&report), req.design.constants, spec);
        assert!(model.is::<Fix<3, 1, 2, 1, 1, 1, 1, 20>>());
        for plan in super::super::batch::plans(spec) {
            let (a, _) = run_one_sized::<Fix<3, 1, 2, 1, 1, 1, 1, 20>>(&model, spec, &plan, false, &[]);
            let (b, _) = run_one_sized::<Dyn>(&model, spec, &plan, false, &[]);
            let bits = |r: &RunResult| serde_json::to_string(r).expect("json");
            assert_eq!(bits(&a), bits(&b));
        }
    }
}
