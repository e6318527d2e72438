//! Delayed closed-loop simulation: batched, measured, recorded (SPEC §8).
//!
//! The paper has no simulation; this is where its claims are tested on every design:
//! finite-time reaching within ‖σ(0)‖/α (Theorems 1/2), ‖e‖ ≤ η (Lemmas 4/5, (18)/(27)),
//! stability in sliding mode — against the worst uncertainty and disturbance the assumptions
//! allow (Assumptions 3/4), with a time-varying delay.
//!
//! | step | module | SPEC / paper |
//! |---|---|---|
//! | `simulation` request section and its validation | [`request`] | §8 |
//! | delay history: ring buffer + cubic Hermite, initial function φ | [`history`] | §8 |
//! | fixed-step RK4 | [`integrator`] | §8 |
//! | Σ, Σd, ζ realisations, delay profiles | [`scenario`] | §0, §8; A3, A4 |
//! | plant (1) + observer (12) + η (18)/(27) + controller (22)/(32) | [`closed_loop`] | §3–§5, §8 |
//! | per-run metrics, summary | [`metrics`] | §8 |
//! | batches, seeds, rayon | [`batch`] | §8 |
//! | `ftsmc-studio simulate` | [`cli`] | — |
//!
//! The Rerun recording of a batch is written by [`crate::record`].
//!
//! **Request.** The design request's own top-level fields plus `"simulation": {…}`
//! ([`SimulationDto`]; every field and default is documented there and in
//! `server/sim/README.md`).
//!
//! **Numerics.** State x (n), ẑ (n − m), η (1); fixed-step RK4 with the control evaluated at
//! each stage (or held under ZOH); delayed values from a history of step points with values and
//! derivatives, cubic Hermite interpolation (fourth order overall, checked in `tests/sim.rs`
//! against the method-of-steps solution of x' = −x(t − 1)); before t = 0 from φ and φ̂. A
//! delay shorter than the step is handled by extrapolating the last Hermite cubic (reported as
//! `extrapolated_delay_lookups` and a warning). The loop allocates nothing; a diverging run
//! (non-finite, or ‖x‖ > `divergence_bound`) is stopped and marked, and the batch goes on.

pub mod batch;
pub mod cli;
pub mod closed_loop;
pub mod history;
pub mod integrator;
pub mod metrics;
pub mod request;
pub mod scenario;

use serde::Serialize;

use crate::design::{DesignError, DesignReport, FailedCondition, design};
use crate::request::{DesignRequest, DesignRequestDto, RequestError};

pub use batch::BatchResult;
pub use closed_loop::{RecordedRun, RunResult};
pub use metrics::{RunMetrics, Summary};
pub use request::{ControllerKind, SimulationDto, SimulationSpec};
pub use scenario::{DelayProfile, DisturbanceKind, UncertaintyKind};

/// A simulate request as JSON: the design request's fields plus `simulation`, read by one
/// derived deserializer (so an error deep in the section keeps its whole path,
/// `simulation.scenarios[1].seed`). `simulation` is optional in the JSON shape only:
/// [`SimulateRequest::try_from`] refuses a request without it (field `simulation`).
pub type SimulateRequestDto = DesignRequestDto<SimulationDto>;

/// A checked simulate request.
#[derive(Debug, Clone)]
pub struct SimulateRequest {
    /// The design request.
    pub design: DesignRequest,
    /// The simulation settings.
    pub simulation: SimulationSpec,
}

/// A rejected simulate request, naming the JSON path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimRequestError {
    /// A design field.
    #[error(transparent)]
    Design(#[from] RequestError),
    /// A `simulation` field.
    #[error(transparent)]
    Simulation(#[from] request::SimFieldError),
}

impl SimRequestError {
    /// JSON path of the offending field, e.g. `simulation.step` or `plant.B`.
    pub fn field(&self) -> &str {
        match self {
            SimRequestError::Design(e) => e.field(),
            SimRequestError::Simulation(e) => &e.field,
        }
    }
}

impl TryFrom<SimulateRequestDto> for SimulateRequest {
    type Error = SimRequestError;

    fn try_from(dto: SimulateRequestDto) -> Result<Self, Self::Error> {
        SimulateRequest::from_dto(dto, crate::request::NO_SIZE_LIMIT)
    }
}

impl SimulateRequest {
    /// Check the request: `simulation` present, then the design part (refusing any plant
    /// matrix with more than `max_dim` rows or columns), then the section against the plant.
    pub fn from_dto(mut dto: SimulateRequestDto, max_dim: usize) -> Result<Self, SimRequestError> {
        let section = dto.simulation.take().ok_or_else(|| request::SimFieldError {
            field: "simulation".into(),
            message: "missing; a simulate request is a design request plus a `simulation` section".into(),
        })?;
        let design = DesignRequest::from_dto(dto, max_dim)?;
        let simulation = SimulationSpec::from_dto(&section, &design.plant)?;
        Ok(SimulateRequest { design, simulation })
    }
}

/// Why a batch could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The design could not be computed (controller `ftsmc`).
    #[error("design: {0}")]
    Design(#[from] DesignError),
    /// Controller `ftsmc` on a design that is not valid.
    #[error(
        "controller ftsmc needs a valid design; failed: {}. Set simulation.allow_invalid_design = true to run it anyway (runs are then marked outside_theory), or use controller \"none\"",
        .reasons.iter().map(|r| format!("{} ({})", r.id, r.detail)).collect::<Vec<_>>().join("; ")
    )]
    InvalidDesign {
        /// Every failed condition of the verdict.
        reasons: Vec<FailedCondition>,
    },
}

impl SimError {
    /// JSON path of the field to change, if one is to blame.
    pub fn field(&self) -> Option<&str> {
        match self {
            SimError::Design(e) => Some(e.field()),
            SimError::InvalidDesign { .. } => Some("simulation.controller"),
        }
    }
}

/// Progress of a batch: runs finished so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BatchProgress {
    /// Runs finished.
    pub done_runs: usize,
    /// Runs in the batch.
    pub total_runs: usize,
}

/// The resolved numerical settings, echoed in the result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimSettings {
    /// Controller.
    pub controller: ControllerKind,
    /// h.
    pub step: f64,
    /// Steps per run.
    pub steps: u64,
    /// steps·h.
    pub end_time: f64,
    /// d(t).
    pub delay: DelayProfile,
    /// sup |d'(t)|.
    pub delay_rate_bound: f64,
    /// δ.
    pub delta: f64,
    /// Ts.
    pub sample_period: Option<f64>,
    /// User band, if any (else per run, see `metrics.band`).
    pub band: Option<f64>,
    /// ‖x‖ bound.
    pub divergence_bound: f64,
    /// Points per JSON signal.
    pub max_trace_points: usize,
    /// Steps between recorded samples.
    pub record_every: u64,
    /// Runs recorded at full rate.
    pub record_runs: usize,
    /// The design was not valid and ran anyway.
    pub allow_invalid_design: bool,
}

/// The result of a batch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulationOutcome {
    /// The design (absent if it could not be computed for controller `none`).
    pub design: Option<DesignReport>,
    /// Resolved settings.
    pub settings: SimSettings,
    /// Runs and summary.
    #[serde(flatten)]
    pub batch: BatchResult,
    /// Where the recording is (path or URL), filled in by the caller.
    pub recording: Option<String>,
    /// Things worth knowing about the whole batch.
    pub warnings: Vec<String>,
    /// One sentence for the verdict area when any run is outside the theory, and why
    /// ([`theory_note`]); `null` when every run is covered.
    pub theory_note: Option<String>,
    /// Full-rate traces for the recording (not in the JSON).
    #[serde(skip)]
    pub recorded: Vec<RecordedRun>,
}

/// A batch ready to run: the design is computed and the loop is built.
#[derive(Debug, Clone)]
pub struct Prepared {
    design: Option<DesignReport>,
    model: closed_loop::Model,
    spec: SimulationSpec,
    plans: Vec<closed_loop::RunPlan>,
    batch_reasons: Vec<String>,
    warnings: Vec<String>,
}

/// Compute the design and build the loop (no run yet).
pub fn prepare(req: &SimulateRequest) -> Result<Prepared, SimError> {
    let spec = req.simulation.clone();
    let mut warnings = Vec::new();
    let mut batch_reasons = Vec::new();
    let report = match (design(&req.design), spec.controller) {
        (Ok(r), _) => Some(r),
        (Err(e), ControllerKind::Ftsmc) => return Err(SimError::Design(e)),
        (Err(e), ControllerKind::Open) => {
            warnings.push(format!("no design could be computed ({e}): σ, ẑ, e and η are not simulated"));
            None
        }
    };
    if let (Some(r), ControllerKind::Ftsmc) = (&report, spec.controller) {
        if !r.valid {
            if !spec.allow_invalid_design {
                return Err(SimError::InvalidDesign { reasons: r.reasons.clone() });
            }
            batch_reasons.push(format!(
                "the design is not valid ({}); run because simulation.allow_invalid_design = true",
                r.reasons.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
            ));
        }
        if r.controller.eta.is_none() {
            batch_reasons.push(
                "no finite transient constant k: η ≡ 0, the controller runs without the observer-error bound".into(),
            );
        }
    }
    let model =
        closed_loop::Model::new(&req.design.plant, report.as_ref().map(|r| &r.controller), req.design.constants, &spec);
    if spec.delay.min() < spec.step {
        warnings.push(format!(
            "the delay dips to {} s, below the step h = {} s: delayed values inside the current step are extrapolated from the last step's Hermite cubic (see metrics.extrapolated_delay_lookups)",
            spec.delay.min(),
            spec.step
        ));
    }
    let plans = batch::plans(&spec);
    Ok(Prepared { design: report, model, spec, plans, batch_reasons, warnings })
}

impl Prepared {
    /// Runs in the batch.
    pub fn total_runs(&self) -> usize {
        self.plans.len()
    }

    /// The design report, if any.
    pub fn design(&self) -> Option<&DesignReport> {
        self.design.as_ref()
    }

    /// Run the batch on the current rayon pool.
    pub fn run(&self, progress: &(dyn Fn(BatchProgress) + Sync)) -> SimulationOutcome {
        let (batch, recorded) = batch::run_batch(&self.model, &self.spec, &self.plans, &self.batch_reasons, progress);
        let s = &self.spec;
        let mut warnings = self.warnings.clone();
        warnings.extend(self.batch_reasons.iter().cloned());
        let e0 = self.design.as_ref().map(|d| d.constants.e0);
        let theory_note = theory_note(&batch, e0);
        SimulationOutcome {
            design: self.design.clone(),
            settings: SimSettings {
                controller: s.controller,
                step: s.step,
                steps: s.steps,
                end_time: s.end_time(),
                delay: s.delay,
                delay_rate_bound: s.delay.rate_bound(),
                delta: s.delta,
                sample_period: s.sample_period,
                band: s.band,
                divergence_bound: s.divergence_bound,
                max_trace_points: s.max_trace_points,
                record_every: s.record_every,
                record_runs: s.record_runs,
                allow_invalid_design: s.allow_invalid_design,
            },
            batch,
            recording: None,
            warnings,
            theory_note,
            recorded,
        }
    }
}

/// How a run's outside-theory reason for ‖e(0)‖ > e0 begins.
pub(crate) const E0_REASON_PREFIX: &str = "‖e(0)‖";

/// The verdict area's sentence about runs the proofs do not cover (SPEC §8; issue "Designs an
/// engineer would deploy"): how many start with ‖e(0)‖ > e0 — Lemma 4/5's η(0) = k·e0 then
/// does not bound the observer error, whatever the plot shows — with the e0 that would cover
/// them and whether ‖e‖ ≤ η held anyway; then how many are outside for other reasons.
pub fn theory_note(batch: &BatchResult, e0: Option<f64>) -> Option<String> {
    let runs = &batch.runs;
    let is_e0 = |why: &String| why.starts_with(E0_REASON_PREFIX);
    let late: Vec<&RunResult> = runs.iter().filter(|r| r.outside_theory_reasons.iter().any(is_e0)).collect();
    let others: Vec<&RunResult> =
        runs.iter().filter(|r| r.outside_theory && r.outside_theory_reasons.iter().any(|w| !is_e0(w))).collect();
    let mut parts = Vec::new();
    if let (Some(e0), Some(worst)) = (e0, late.iter().filter_map(|r| r.metrics.e0_norm).reduce(f64::max)) {
        let held = match late.iter().filter_map(|r| r.metrics.max_e_over_eta).reduce(f64::max) {
            Some(q) if q <= 1.0 => format!("‖e‖ ≤ η held anyway, max ‖e‖/η = {q:.3}"),
            Some(q) => format!("and ‖e‖ ≤ η failed, max ‖e‖/η = {q:.3}"),
            None => "‖e‖/η was not measured".into(),
        };
        parts.push(format!(
            "{} of {} runs start with ‖e(0)‖ up to {worst:.4} > e0 = {e0}, so the proof does not cover them ({held}): raise constants.e0 to at least {worst:.4} or give simulation.observer_guess closer to the initial state",
            late.len(),
            runs.len()
        ));
    }
    if let Some(first) = others.first() {
        let reason = first.outside_theory_reasons.iter().find(|w| !is_e0(w)).cloned().unwrap_or_default();
        parts.push(format!("{} of {} runs are outside the theory: {reason}", others.len(), runs.len()));
    }
    (!parts.is_empty()).then(|| parts.join("; ") + ".")
}

/// Design, then run the batch (SPEC §8). `progress` is called after every finished run.
pub fn simulate(
    req: &SimulateRequest,
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> Result<SimulationOutcome, SimError> {
    Ok(prepare(req)?.run(progress))
}
