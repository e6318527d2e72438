//! What a run reports (SPEC §8, "Result"): the decimated JSON traces of x, σ, u, ‖e‖ and η
//! ([`Traces`]), the full-rate traces for the Rerun recording ([`RecordedRun`]), the final
//! state, and the run's result with its metrics, its scenario and the proofs' assumptions it
//! broke ([`RunResult`]). σ = F C x (SPEC §2), u of (22)/(32), e = ẑ − W^g x of the observer
//! (12), η of (18)/(27). Every trace is sized before the first step and filled without
//! allocation.

use serde::Serialize;

use super::metrics::{AssumptionViolation, RunMetrics};
use super::scenario::Scenario;
use super::shape::Sz;

/// Rows of a flat row-major buffer, serialised as nested arrays.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlatRows {
    /// Numbers per row.
    pub width: usize,
    /// Row-major data.
    pub data: Vec<f64>,
}

impl FlatRows {
    /// No rows yet, room for `rows`.
    fn with_capacity(width: usize, rows: usize) -> Self {
        Self { width, data: Vec::with_capacity(width * rows) }
    }

    /// Append the first `width` numbers of `row`.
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

impl Traces {
    /// Empty traces of a run of `steps` steps with at most `max_points` points per signal
    /// (stride ⌈steps/(max_points − 2)⌉: every stride-th step point plus the last), room
    /// reserved for all of them; ‖e‖ and η are traced when `with_e_norm`, `with_eta`.
    pub(super) fn for_run(steps: u64, max_points: usize, sz: Sz, with_e_norm: bool, with_eta: bool) -> Self {
        let stride = if max_points <= 2 { steps.max(1) } else { steps.div_ceil(max_points as u64 - 2).max(1) };
        let points = (steps / stride + 2) as usize;
        Traces {
            stride,
            t: Vec::with_capacity(points),
            x: FlatRows::with_capacity(sz.n, points),
            sigma: FlatRows::with_capacity(sz.ms, points),
            u: FlatRows::with_capacity(sz.m, points),
            e_norm: Vec::with_capacity(if with_e_norm { points } else { 0 }),
            eta: Vec::with_capacity(if with_eta { points } else { 0 }),
        }
    }

    /// Append step point `p` (its ‖e‖ and η when `with_e_norm`, `with_eta`).
    #[inline(always)]
    pub(super) fn push(&mut self, p: &StepPoint<'_>, with_e_norm: bool, with_eta: bool) {
        self.t.push(p.t);
        self.x.push(p.x);
        self.sigma.push(p.sigma);
        self.u.push(p.u);
        if with_e_norm {
            self.e_norm.push(p.e_norm);
        }
        if with_eta {
            self.eta.push(p.eta);
        }
    }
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

impl RecordedRun {
    /// An empty recording of run `index` with one sample every `every` of `steps` steps (plus
    /// the last), room reserved for all of them; `p` outputs.
    pub(super) fn for_run(index: usize, every: u64, steps: u64, sz: Sz, p: usize) -> Self {
        let points = (steps / every + 2) as usize;
        RecordedRun {
            index,
            every,
            t: Vec::with_capacity(points),
            x: FlatRows::with_capacity(sz.n, points),
            y: FlatRows::with_capacity(p, points),
            sigma: FlatRows::with_capacity(sz.ms, points),
            u: FlatRows::with_capacity(sz.m, points),
            z_hat: FlatRows::with_capacity(sz.q, points),
            e: FlatRows::with_capacity(sz.q, points),
            e_norm: Vec::with_capacity(points),
            eta: Vec::with_capacity(points),
            delay: Vec::with_capacity(points),
        }
    }

    /// Append step point `p` with its output y.
    #[inline(always)]
    pub(super) fn push(&mut self, p: &StepPoint<'_>, y: &[f64]) {
        self.t.push(p.t);
        self.x.push(p.x);
        self.y.push(y);
        self.sigma.push(p.sigma);
        self.u.push(p.u);
        self.z_hat.push(p.z_hat);
        self.e.push(p.e);
        self.e_norm.push(p.e_norm);
        self.eta.push(p.eta);
        self.delay.push(p.delay);
    }
}

/// One step point t_k = k·h as the traces see it (borrowed from the loop's buffers).
pub(super) struct StepPoint<'p> {
    /// t.
    pub t: f64,
    /// x (n).
    pub x: &'p [f64],
    /// σ (dim σ).
    pub sigma: &'p [f64],
    /// u (m).
    pub u: &'p [f64],
    /// ẑ (q).
    pub z_hat: &'p [f64],
    /// e = ẑ − W^g x (q).
    pub e: &'p [f64],
    /// ‖e‖.
    pub e_norm: f64,
    /// η.
    pub eta: f64,
    /// d(t).
    pub delay: f64,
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
