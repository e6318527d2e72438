//! The `simulation` section of a request: serde DTOs and their one checked conversion
//! (SPEC §8). Errors name the JSON path (`simulation.step`, `simulation.delay.amplitude`, …).
//!
//! Defaults (stated once, here, and in the README's "Simulation" section):
//! `controller` = `ftsmc`; `observer_guess` = 0; `delay` = constant d̄; `scenarios` = one
//! scenario with no uncertainty and no disturbance; `delta` = 0 (pure unit vector σ/‖σ‖);
//! `sample_period` = none (control evaluated at every RK4 stage); `band` = per run
//! 4·max(h, Ts)·K0 (and at least 2δ), K0 the switching gain k2(‖ẑ(0)‖ + η̄) + k3 + k4‖σ(0)‖ at
//! t = 0 with η̄ the larger of η(0) and η's equilibrium; `divergence_bound` = 1e6;
//! `max_trace_points` = 500; `record_every` = ⌈steps/5000⌉; `record_runs` = 100; scenario
//! `omega` = 1 rad/s, `switch_period` = 1 s, `seed` = 0; Monte Carlo `seed` = 0,
//! `x0_spread` = 0.

use serde::{Deserialize, Serialize};

use super::history::InitialFunction;
use super::scenario::{DelayProfile, DisturbanceKind, Scenario, UncertaintyKind};
use crate::plant::Plant;

/// Largest number of steps one run may take (a guard against typos such as `"step": 1e-12`).
pub const MAX_STEPS_PER_RUN: u64 = 1_000_000_000;
/// Largest number of pieces a piecewise-constant random realisation may have.
pub const MAX_PIECES: f64 = 1.0e6;
/// Largest number of step points the delay history may hold (d̄/h).
pub const MAX_HISTORY_POINTS: f64 = 5.0e7;
/// Largest number of samples a recorded run may keep (steps/record_every).
pub const MAX_RECORDED_POINTS: u64 = 10_000_000;
/// Largest number of runs in one batch.
pub const MAX_RUNS: usize = 1_000_000;

/// `"ftsmc"` (the paper's controller (22)/(32)) or `"none"` (open loop, u = 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ControllerKind {
    /// u from (22) (Case 1) or (32) (Case 2) with the design's gains.
    #[default]
    #[serde(rename = "ftsmc")]
    Ftsmc,
    /// u = 0.
    #[serde(rename = "none")]
    Open,
}

/// `history`: the initial function φ on [−d̄, 0].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistoryDto {
    /// Constant φ = x0 (n numbers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x0: Option<Vec<f64>>,
    /// Samples `[[t, x1, …, xn], …]`, t strictly increasing in [−d̄, 0]; φ is piecewise
    /// linear through them and constant outside.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<Vec<Vec<f64>>>,
}

/// `delay`: the delay profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DelayProfileDto {
    /// d(t) = d.
    Constant {
        /// Seconds, 0 ≤ d ≤ d̄.
        d: f64,
    },
    /// d(t) = d0 + amplitude·sin(omega·t).
    Sinusoidal {
        /// Mean (s).
        d0: f64,
        /// Amplitude (s).
        amplitude: f64,
        /// rad/s.
        omega: f64,
    },
}

/// One scenario.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioDto {
    /// Optional label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Σ(t): none | sinusoidal | random_constant | random_piecewise | adversarial.
    #[serde(default)]
    pub uncertainty: UncertaintyKind,
    /// Σd(t); default: the same kind as `uncertainty`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delayed_uncertainty: Option<UncertaintyKind>,
    /// ζ: none | sinusoidal | random | adversarial.
    #[serde(default)]
    pub disturbance: DisturbanceKind,
    /// Seed of the run's generator; default 0.
    #[serde(default, deserialize_with = "crate::json_int::integer")]
    pub seed: u64,
    /// ω of the sinusoidal realisations, rad/s; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega: Option<f64>,
    /// Period of the piecewise-constant random realisations, s; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switch_period: Option<f64>,
}

/// `monte_carlo`: repeat every scenario over seeds and perturbed initial functions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloDto {
    /// Runs per scenario (≥ 1).
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub runs: usize,
    /// Batch seed; default 0.
    #[serde(default, deserialize_with = "crate::json_int::integer")]
    pub seed: u64,
    /// Each run adds to φ a constant offset with i.i.d. U[−x0_spread, x0_spread] entries.
    #[serde(default)]
    pub x0_spread: f64,
}

/// The `simulation` section as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationDto {
    /// T, seconds.
    pub horizon: f64,
    /// h, seconds (fixed RK4 step).
    pub step: f64,
    /// `ftsmc` or `none`; default `ftsmc`.
    #[serde(default)]
    pub controller: ControllerKind,
    /// φ.
    pub history: HistoryDto,
    /// φ̂ (n numbers, constant): the observer starts at ẑ = W^g φ̂ on [−d̄, 0]; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observer_guess: Option<Vec<f64>>,
    /// d(t); default constant d̄.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<DelayProfileDto>,
    /// Scenarios; default one nominal scenario.
    #[serde(default)]
    pub scenarios: Vec<ScenarioDto>,
    /// Monte Carlo repetition of every scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo: Option<MonteCarloDto>,
    /// Boundary layer δ ≥ 0: σ/(‖σ‖ + δ) replaces σ/‖σ‖; default 0.
    #[serde(default)]
    pub delta: f64,
    /// Zero-order-hold control period Ts (a multiple of `step`); default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_period: Option<f64>,
    /// Reaching band on ‖σ‖; default per run, see the module doc.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band: Option<f64>,
    /// A run whose ‖x‖ exceeds this (or turns non-finite) is stopped as diverged; default 1e6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub divergence_bound: Option<f64>,
    /// Points per signal in the JSON traces (every k-th step); default 500.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_int::optional")]
    pub max_trace_points: Option<usize>,
    /// Steps between samples written to the recording; default ⌈steps/5000⌉.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_int::optional")]
    pub record_every: Option<u64>,
    /// How many runs (the first ones) keep full traces for the recording; default 100.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_int::optional")]
    pub record_runs: Option<usize>,
    /// Run controller `ftsmc` even if the design is not valid (runs are marked
    /// `outside_theory`); default false.
    #[serde(default)]
    pub allow_invalid_design: bool,
}

/// Monte Carlo settings, checked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MonteCarlo {
    /// Runs per scenario.
    pub runs: usize,
    /// Batch seed.
    pub seed: u64,
    /// Offset half-width.
    pub x0_spread: f64,
}

/// The checked `simulation` section.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSpec {
    /// Requested T.
    pub horizon: f64,
    /// h.
    pub step: f64,
    /// Steps per run: ⌈T/h⌉ (the run ends at steps·h).
    pub steps: u64,
    /// Controller.
    pub controller: ControllerKind,
    /// φ.
    pub history: InitialFunction,
    /// φ̂ (length n).
    pub observer_guess: Vec<f64>,
    /// d(t).
    pub delay: DelayProfile,
    /// Scenarios (at least one).
    pub scenarios: Vec<Scenario>,
    /// Monte Carlo.
    pub monte_carlo: Option<MonteCarlo>,
    /// δ.
    pub delta: f64,
    /// Ts.
    pub sample_period: Option<f64>,
    /// Steps per control sample, Ts/h (`None` without ZOH).
    pub hold_steps: Option<u64>,
    /// User band.
    pub band: Option<f64>,
    /// Divergence bound on ‖x‖.
    pub divergence_bound: f64,
    /// Points per JSON signal.
    pub max_trace_points: usize,
    /// Steps between recorded samples.
    pub record_every: u64,
    /// Runs recorded at full rate.
    pub record_runs: usize,
    /// Run an invalid design anyway.
    pub allow_invalid_design: bool,
}

impl SimulationSpec {
    /// Runs in the batch: scenarios × Monte Carlo runs.
    pub fn total_runs(&self) -> usize {
        self.scenarios.len().saturating_mul(self.monte_carlo.map_or(1, |m| m.runs))
    }

    /// RK4 steps over the whole batch.
    pub fn total_steps(&self) -> u64 {
        self.steps.saturating_mul(self.total_runs() as u64)
    }

    /// The time the runs end at (steps·h).
    pub fn end_time(&self) -> f64 {
        self.steps as f64 * self.step
    }
}

/// A rejected `simulation` field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SimFieldError {
    /// JSON path.
    pub field: String,
    /// What is wrong and what to do.
    pub message: String,
}

fn err(field: &str, message: impl Into<String>) -> SimFieldError {
    SimFieldError { field: field.to_owned(), message: message.into() }
}

fn positive(field: &str, v: f64) -> Result<f64, SimFieldError> {
    if v.is_finite() && v > 0.0 { Ok(v) } else { Err(err(field, format!("{v} must be a finite number > 0"))) }
}

fn finite_vec(field: &str, v: &[f64], n: usize) -> Result<Vec<f64>, SimFieldError> {
    if v.len() != n {
        return Err(err(field, format!("expected {n} numbers (one per state), got {}", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(err(field, format!("entry {} is not finite", i + 1)));
    }
    Ok(v.to_vec())
}

impl SimulationSpec {
    /// Check `dto` against the plant (n, d̄, τD). The only place the section is validated.
    pub fn from_dto(dto: &SimulationDto, plant: &Plant) -> Result<Self, SimFieldError> {
        let n = plant.n();
        let dbar = plant.delay.max_secs;
        let tau_d = plant.delay.rate_bound;
        let horizon = positive("simulation.horizon", dto.horizon)?;
        let step = positive("simulation.step", dto.step)?;
        if step > horizon {
            return Err(err("simulation.step", format!("the step {step} s is longer than the horizon {horizon} s")));
        }
        let ratio = horizon / step;
        let steps_f = (ratio - 1e-9 * ratio.max(1.0)).ceil().max(1.0);
        if !(steps_f <= MAX_STEPS_PER_RUN as f64) {
            return Err(err(
                "simulation.step",
                format!(
                    "horizon/step = {ratio:.3e} steps per run exceeds the limit {MAX_STEPS_PER_RUN:.0e}; use a larger step"
                ),
            ));
        }
        let steps = steps_f as u64;

        // Initial function.
        let history = match (&dto.history.x0, &dto.history.samples) {
            (Some(_), Some(_)) => return Err(err("simulation.history", "give either x0 or samples, not both")),
            (None, None) => {
                return Err(err("simulation.history", "give x0 (n numbers) or samples [[t, x1, …, xn], …]"));
            }
            (Some(x0), None) => InitialFunction::Constant(finite_vec("simulation.history.x0", x0, n)?),
            (None, Some(rows)) => {
                if rows.is_empty() {
                    return Err(err("simulation.history.samples", "at least one sample is needed"));
                }
                let mut times = Vec::with_capacity(rows.len());
                let mut values = Vec::with_capacity(rows.len() * n);
                for (i, r) in rows.iter().enumerate() {
                    let f = format!("simulation.history.samples[{i}]");
                    if r.len() != n + 1 {
                        return Err(err(&f, format!("expected [t, x1, …, x{n}] ({} numbers), got {}", n + 1, r.len())));
                    }
                    if r.iter().any(|v| !v.is_finite()) {
                        return Err(err(&f, "entries must be finite"));
                    }
                    let t = r[0];
                    if t > 0.0 || t < -dbar - 1e-12 * dbar.max(1.0) {
                        return Err(err(&f, format!("t = {t} must lie in [−d̄, 0] = [{}, 0]", -dbar)));
                    }
                    if let Some(&prev) = times.last() {
                        if t <= prev {
                            return Err(err(&f, "sample times must be strictly increasing"));
                        }
                    }
                    times.push(t);
                    values.extend_from_slice(&r[1..]);
                }
                InitialFunction::Samples { times, values, n }
            }
        };
        let observer_guess = match &dto.observer_guess {
            Some(v) => finite_vec("simulation.observer_guess", v, n)?,
            None => vec![0.0; n],
        };

        // Delay profile, against the plant's d̄ and τD.
        let tol = 1e-12 * dbar.max(1.0);
        let delay = match dto.delay.clone().unwrap_or(DelayProfileDto::Constant { d: dbar }) {
            DelayProfileDto::Constant { d } => {
                if !(d.is_finite() && d >= 0.0 && d <= dbar + tol) {
                    return Err(err(
                        "simulation.delay.d",
                        format!("d = {d} must lie in [0, d̄] = [0, {dbar}] (plant.delay.max)"),
                    ));
                }
                DelayProfile::Constant { d: d.min(dbar) }
            }
            DelayProfileDto::Sinusoidal { d0, amplitude, omega } => {
                if !d0.is_finite() {
                    return Err(err("simulation.delay.d0", "must be finite"));
                }
                if !(amplitude.is_finite() && amplitude >= 0.0) {
                    return Err(err("simulation.delay.amplitude", "must be finite and ≥ 0"));
                }
                if !(omega.is_finite() && omega >= 0.0) {
                    return Err(err("simulation.delay.omega", "must be finite and ≥ 0"));
                }
                if d0 - amplitude < -tol || d0 + amplitude > dbar + tol {
                    return Err(err(
                        "simulation.delay.amplitude",
                        format!(
                            "d0 ± a = [{}, {}] must lie within [0, d̄] = [0, {dbar}] (plant.delay.max)",
                            d0 - amplitude,
                            d0 + amplitude
                        ),
                    ));
                }
                let rate = amplitude * omega;
                if rate > tau_d + 1e-12 {
                    return Err(err(
                        "simulation.delay.omega",
                        format!(
                            "|d'(t)| ≤ a·ω = {rate} exceeds the plant's rate bound τD = {tau_d} (plant.delay.rate_bound){}",
                            if tau_d == 0.0 { "; the plant declares a constant delay" } else { "" }
                        ),
                    ));
                }
                DelayProfile::Sinusoidal { d0, amplitude, omega }
            }
        };

        if delay.max() / step > MAX_HISTORY_POINTS {
            return Err(err(
                "simulation.step",
                format!(
                    "the delay history max d(t)/h = {:.3e} points exceeds {MAX_HISTORY_POINTS:.0e}; use a larger step",
                    delay.max() / step
                ),
            ));
        }

        // Scenarios.
        let mut scenarios = Vec::with_capacity(dto.scenarios.len().max(1));
        let default_scenario = [ScenarioDto::default()];
        let list: &[ScenarioDto] = if dto.scenarios.is_empty() { &default_scenario } else { &dto.scenarios };
        for (i, s) in list.iter().enumerate() {
            let omega = s.omega.unwrap_or(1.0);
            if !(omega.is_finite() && omega >= 0.0) {
                return Err(err(&format!("simulation.scenarios[{i}].omega"), "must be finite and ≥ 0"));
            }
            let switch_period =
                positive(&format!("simulation.scenarios[{i}].switch_period"), s.switch_period.unwrap_or(1.0))?;
            if horizon / switch_period > MAX_PIECES {
                return Err(err(
                    &format!("simulation.scenarios[{i}].switch_period"),
                    format!("horizon/switch_period exceeds {MAX_PIECES:.0e} pieces"),
                ));
            }
            scenarios.push(Scenario {
                name: s.name.clone(),
                uncertainty: s.uncertainty,
                delayed_uncertainty: s.delayed_uncertainty.unwrap_or(s.uncertainty),
                disturbance: s.disturbance,
                seed: s.seed,
                omega,
                switch_period,
            });
        }

        let monte_carlo = match &dto.monte_carlo {
            None => None,
            Some(mc) => {
                if mc.runs == 0 {
                    return Err(err("simulation.monte_carlo.runs", "must be ≥ 1"));
                }
                if !(mc.x0_spread.is_finite() && mc.x0_spread >= 0.0) {
                    return Err(err("simulation.monte_carlo.x0_spread", "must be finite and ≥ 0"));
                }
                Some(MonteCarlo { runs: mc.runs, seed: mc.seed, x0_spread: mc.x0_spread })
            }
        };

        if !(dto.delta.is_finite() && dto.delta >= 0.0) {
            return Err(err("simulation.delta", "the boundary layer δ must be finite and ≥ 0 (0 = none)"));
        }
        let (sample_period, hold_steps) = match dto.sample_period {
            None => (None, None),
            Some(ts) => {
                let ts = positive("simulation.sample_period", ts)?;
                let k = (ts / step).round();
                if k < 1.0 || (k * step - ts).abs() > 1e-9 * ts {
                    return Err(err(
                        "simulation.sample_period",
                        format!("Ts = {ts} must be a whole multiple of the step h = {step}"),
                    ));
                }
                (Some(ts), Some(k as u64))
            }
        };
        let band = dto.band.map(|b| positive("simulation.band", b)).transpose()?;
        let divergence_bound = positive("simulation.divergence_bound", dto.divergence_bound.unwrap_or(1e6))?;
        let max_trace_points = dto.max_trace_points.unwrap_or(500);
        if !(2..=1_000_000).contains(&max_trace_points) {
            return Err(err("simulation.max_trace_points", "must be between 2 and 1000000"));
        }
        let record_every = match dto.record_every {
            Some(0) => return Err(err("simulation.record_every", "must be ≥ 1")),
            Some(k) => k,
            None => steps.div_ceil(5000).max(1),
        };
        if steps / record_every > MAX_RECORDED_POINTS {
            return Err(err(
                "simulation.record_every",
                format!(
                    "{} recorded samples per run exceed {MAX_RECORDED_POINTS}; record every more steps",
                    steps / record_every
                ),
            ));
        }
        let record_runs = dto.record_runs.unwrap_or(100);
        let runs = scenarios.len().saturating_mul(monte_carlo.map_or(1, |m| m.runs));
        if runs > MAX_RUNS {
            return Err(err("simulation.monte_carlo.runs", format!("the batch has {runs} runs, more than {MAX_RUNS}")));
        }

        Ok(SimulationSpec {
            horizon,
            step,
            steps,
            controller: dto.controller,
            history,
            observer_guess,
            delay,
            scenarios,
            monte_carlo,
            delta: dto.delta,
            sample_period,
            hold_steps,
            band,
            divergence_bound,
            max_trace_points,
            record_every,
            record_runs,
            allow_invalid_design: dto.allow_invalid_design,
        })
    }
}
