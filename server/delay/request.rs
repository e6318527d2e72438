//! The delay-analysis request (`POST /api/delay`, `ftsmc-studio delay FILE.json`): the DTO
//! and its one conversion into a checked [`DelayRequest`].
//!
//! ```json
//! {"A": "[0 1; -2 0.1]", "Ad": "[0 0; 1 0]", "tau_d": 0, "d_cap": 10, "tol_secs": 0.001}
//! ```
//!
//! `tau_d` is a number in [0, 1) or `"unknown"` (default 0, a constant delay); `d_cap`
//! (default 10) and `tol_secs` (default 1e-3) are in the model's time unit.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::chart::ChartSpec;
use crate::lmi::{DelayRate, LmiSettings};
use crate::request::{MatrixInput, RequestError};

/// The literal `"unknown"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unknown {
    /// Nothing is known of d'(t).
    Unknown,
}

/// `tau_d` as written: a number or `"unknown"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TauD {
    /// |d'(t)| ≤ τD.
    Value(f64),
    /// `"unknown"`.
    Named(Unknown),
}

impl Default for TauD {
    fn default() -> Self {
        TauD::Value(0.0)
    }
}

impl From<DelayRate> for TauD {
    fn from(r: DelayRate) -> Self {
        match r {
            DelayRate::Bounded(t) => TauD::Value(t),
            DelayRate::Unknown => TauD::Named(Unknown::Unknown),
        }
    }
}

fn default_d_cap() -> f64 {
    10.0
}
fn default_tol_secs() -> f64 {
    1e-3
}

/// The JSON body.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayRequestDto {
    /// A (n×n).
    #[serde(rename = "A")]
    pub a: MatrixInput,
    /// Ad (n×n).
    #[serde(rename = "Ad")]
    pub ad: MatrixInput,
    /// τD ∈ [0, 1) or `"unknown"`.
    #[serde(default)]
    pub tau_d: TauD,
    /// Upper end of the delays examined.
    #[serde(default = "default_d_cap")]
    pub d_cap: f64,
    /// Refinement tolerance of interval ends.
    #[serde(default = "default_tol_secs")]
    pub tol_secs: f64,
    /// Grid points of each criterion's scan (default 40, at most 400).
    #[serde(default, deserialize_with = "crate::json_int::optional")]
    pub grid: Option<usize>,
    /// LMI settings.
    #[serde(default)]
    pub settings: Option<LmiSettings>,
}

/// A checked delay-analysis request.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayRequest {
    /// A.
    pub a: DMatrix<f64>,
    /// Ad.
    pub ad: DMatrix<f64>,
    /// How to chart it.
    pub spec: ChartSpec,
}

pub use crate::lmi::intervals::DEFAULT_GRID;
/// Largest grid accepted.
pub const MAX_GRID: usize = 400;

fn field(field: &str, message: impl Into<String>) -> RequestError {
    RequestError::Field { field: field.into(), message: message.into() }
}

impl TryFrom<DelayRequestDto> for DelayRequest {
    type Error = RequestError;

    fn try_from(dto: DelayRequestDto) -> Result<Self, RequestError> {
        let a = dto.a.to_matrix("A")?;
        let ad = dto.ad.to_matrix("Ad")?;
        if a.nrows() == 0 || a.nrows() != a.ncols() {
            return Err(field("A", format!("expected a non-empty square matrix, got {}×{}", a.nrows(), a.ncols())));
        }
        if ad.shape() != a.shape() {
            return Err(field(
                "Ad",
                format!("expected a {n}×{n} matrix (the shape of A), got {}×{}", ad.nrows(), ad.ncols(), n = a.nrows()),
            ));
        }
        for (name, m) in [("A", &a), ("Ad", &ad)] {
            if let Some(v) = m.iter().find(|v| !(v.is_finite() && v.abs() <= 1e12)) {
                return Err(field(name, format!("entries must be finite and at most 1e12 in magnitude, got {v}")));
            }
        }
        let rate = match dto.tau_d {
            TauD::Value(t) if t.is_finite() && (0.0..1.0).contains(&t) => DelayRate::Bounded(t),
            TauD::Value(t) => return Err(field("tau_d", format!("must be in [0, 1) or \"unknown\", got {t}"))),
            TauD::Named(Unknown::Unknown) => DelayRate::Unknown,
        };
        if !(dto.d_cap.is_finite() && dto.d_cap > 0.0) {
            return Err(field("d_cap", format!("must be finite and > 0 (seconds), got {}", dto.d_cap)));
        }
        if !(dto.tol_secs.is_finite() && dto.tol_secs > 0.0 && dto.tol_secs < dto.d_cap) {
            return Err(field("tol_secs", format!("must be in (0, d_cap), got {}", dto.tol_secs)));
        }
        if dto.d_cap / dto.tol_secs > 1e9 {
            return Err(field(
                "tol_secs",
                format!("d_cap / tol_secs = {:.1e} is too fine (at most 1e9)", dto.d_cap / dto.tol_secs),
            ));
        }
        let grid = dto.grid.unwrap_or(DEFAULT_GRID);
        if !(2..=MAX_GRID).contains(&grid) {
            return Err(field("grid", format!("must be in 2..={MAX_GRID}, got {grid}")));
        }
        let mut lmi = dto.settings.unwrap_or_default();
        lmi.verbose = false;
        lmi.validate().map_err(|e| RequestError::Field { field: e.field.clone(), message: e.message })?;
        Ok(DelayRequest { a, ad, spec: ChartSpec { rate, d_cap: dto.d_cap, tol_secs: dto.tol_secs, grid, lmi } })
    }
}
