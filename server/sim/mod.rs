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
//! | slice kernels: y = M x, dot, ‖v‖, ‖v‖² | [`kernels`] | §8 |
//! | what a run needs that does not change: matrices, gains, η, plans | [`model`] | (1), (12), (18)/(27), (22)/(32) |
//! | shape specialisation of the loop | [`shape`] | §8 |
//! | plant (1) + observer (12) + η (18)/(27) + controller (22)/(32) | [`closed_loop`] | §3–§5, §8 |
//! | traces, recorded runs, the result of a run | [`trace`] | §8 |
//! | per-run metrics, the proofs' assumptions | [`metrics`] | §8 |
//! | the summary of a batch | [`summary`] | §8 |
//! | batches, seeds, rayon | [`batch`] | §8 |
//!
//! Imports run one way: each file uses only files before it in the order `history`,
//! `integrator`, `kernels`, `scenario`, `request`, `model`, `shape`, `metrics`, `trace`,
//! `summary`, `closed_loop`, `batch` (and this one). The Rerun recording of a batch is
//! written by `server/record.rs` and `ftsmc-studio simulate` is `server/cli.rs`, both
//! outside this module: they use it, nothing here uses them.
//!
//! **Request.** The design request's own top-level fields plus `"simulation": {…}`
//! ([`SimulationDto`]; every field and default is documented there and in the README's
//! "Simulation" section).
//!
//! **Numerics.** State x (n), ẑ (n − m), η (1); fixed-step RK4 with the control evaluated at
//! each stage (or held under ZOH); delayed values from a history of step points with values and
//! derivatives, cubic Hermite interpolation (fourth order overall, checked in `tests/sim.rs`
//! against the method-of-steps solution of x' = −x(t − 1)); before t = 0 from φ and φ̂. A
//! delay shorter than the step is handled by extrapolating the last Hermite cubic (reported as
//! `extrapolated_delay_lookups` and a warning). The loop allocates nothing; a diverging run
//! (non-finite, or ‖x‖ > `divergence_bound`) is stopped and marked, and the batch goes on.

pub mod batch;
pub mod closed_loop;
pub mod history;
pub mod integrator;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod request;
pub mod scenario;
pub mod shape;
pub mod summary;
pub mod trace;

use serde::Serialize;

use crate::design::{DesignError, DesignReport, FailedCondition, design};
use crate::request::{DesignRequest, DesignRequestDto, RequestError};

pub use batch::{BatchProgress, BatchResult};
pub use metrics::{Assumption, AssumptionViolation, RunMetrics};
pub use request::{ControllerKind, SimulationDto, SimulationSpec};
pub use scenario::{DelayProfile, DisturbanceKind, UncertaintyKind};
pub use summary::{RunDigest, RunFacts, Summary, ViolationCounts};
pub use trace::{RecordedRun, RunResult};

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
    model: model::Model,
    spec: SimulationSpec,
    plans: Vec<model::RunPlan>,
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
    let model = model::Model::new(&req.design.plant, report.as_ref(), req.design.constants, &spec);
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
        self.run_runs(0..self.plans.len(), progress)
    }

    /// Run only the runs whose batch index is in `runs` (a shard, `crate::shard`), with their
    /// batch indices, seeds and streams: each is the same bits as in the whole batch. The
    /// summary and theory note are of these runs only. An empty or out-of-range `runs` runs
    /// nothing.
    pub fn run_runs(
        &self,
        runs: std::ops::Range<usize>,
        progress: &(dyn Fn(BatchProgress) + Sync),
    ) -> SimulationOutcome {
        let plans = self.plans.get(runs).unwrap_or(&[]);
        let (batch, recorded) = batch::run_batch(&self.model, &self.spec, plans, &self.batch_reasons, progress);
        let s = &self.spec;
        let mut warnings = self.warnings.clone();
        warnings.extend(self.batch_reasons.iter().cloned());
        let theory_note = theory_note(&batch);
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

/// The verdict area's sentence about runs the proofs do not cover (SPEC §8; issue "Designs an
/// engineer would deploy"). First the runs that start with ‖e(0)‖ > e0 — Lemma 4/5's
/// η(0) = k·e0 then does not bound the observer error — with the e0 that would cover them;
/// then, per other assumption (β, ε, γ), how many runs break it, the worst observed value and
/// when it was first passed; then the honest reading (whether ‖e‖ ≤ η held in those runs
/// anyway, and that the proof no longer covers them) and what to change; last, runs outside for
/// a batch-wide reason (an invalid design run anyway, η ≡ 0).
pub fn theory_note(batch: &BatchResult) -> Option<String> {
    theory_note_of(&batch.runs)
}

/// [`theory_note`] of any runs the summary can read (a batch's, or a merge's digests).
pub fn theory_note_of<R: RunFacts>(runs: &[R]) -> Option<String> {
    let n = runs.len();
    let mut parts = Vec::new();
    let mut remedies = Vec::new();
    for a in [Assumption::E0, Assumption::Beta, Assumption::Epsilon, Assumption::Gamma] {
        let hits: Vec<&AssumptionViolation> =
            runs.iter().flat_map(|r| r.assumption_violations()).filter(|v| v.assumption == a).collect();
        let Some(worst) = hits.iter().map(|v| v.observed).reduce(f64::max) else { continue };
        let assumed = hits[0].assumed;
        let first_t = hits.iter().map(|v| v.first_t).fold(f64::INFINITY, f64::min);
        parts.push(match a {
            Assumption::E0 => {
                format!("{} of {n} runs start with ‖e(0)‖ up to {worst:.4} > e0 = {assumed}", hits.len())
            }
            Assumption::Gamma => format!(
                "{} of {n} runs leave ‖z‖ ≤ γ: max ‖z‖ = {worst:.4} > γ = {assumed} (first at t = {first_t} s)",
                hits.len()
            ),
            _ => format!(
                "{} of {n} runs break {}: the ratio reaches {worst:.4} > {} = {assumed} (first at t = {first_t} s)",
                hits.len(),
                a.inequality(),
                a.symbol()
            ),
        });
        remedies.push(format!("raise {} to at least {worst:.4} ({})", a.constant(), a.remedy()));
    }
    let mut out = Vec::new();
    if !parts.is_empty() {
        let broken: Vec<&R> = runs.iter().filter(|r| !r.assumption_violations().is_empty()).collect();
        let held = match broken.iter().filter_map(|r| r.metrics().max_e_over_eta).reduce(f64::max) {
            Some(q) if q <= 1.0 => format!("‖e‖ ≤ η held in them anyway, max ‖e‖/η = {q:.3}"),
            Some(q) => format!("and ‖e‖ ≤ η failed in them, max ‖e‖/η = {q:.3}"),
            None => "‖e‖/η was not measured".into(),
        };
        out.push(format!(
            "{}, so the proof does not cover them ({held}): {}",
            parts.join("; "),
            remedies.join(", or ")
        ));
    }
    let others: Vec<&R> = runs
        .iter()
        .filter(|r| r.outside_theory() && r.outside_theory_reasons().len() > r.assumption_violations().len())
        .collect();
    if let Some(first) = others.first() {
        // The batch-wide reasons come first in every run's list.
        let reason = first.outside_theory_reasons().first().cloned().unwrap_or_default();
        out.push(format!("{} of {n} runs are outside the theory: {reason}", others.len()));
    }
    (!out.is_empty()).then(|| out.join("; ") + ".")
}

/// Design, then run the batch (SPEC §8). `progress` is called after every finished run.
pub fn simulate(
    req: &SimulateRequest,
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> Result<SimulationOutcome, SimError> {
    Ok(prepare(req)?.run(progress))
}
