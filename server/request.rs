//! The JSON design request: serde DTOs and their one conversion into checked domain types.
//!
//! Parse, don't validate: [`DesignRequestDto`] mirrors the JSON exactly (matrices as nested
//! row-major arrays or MATLAB-style strings, optional fields with documented defaults);
//! `DesignRequest::try_from(dto)` is the only place that checks it, and its error names the
//! JSON path of the offending field (`plant.B`, `surface.eigenvalues`, `constants.alpha`, …).
//!
//! [`parse_json`] is the one way a request document is read (by `ftsmc-studio design`,
//! `ftsmc-studio simulate` and every HTTP endpoint): a single pass of serde_json through
//! `serde_path_to_error`, so a JSON of the wrong shape is reported at the deepest member serde
//! reached (`simulation.scenarios[1].seed`, `plant.k_xi`), in the same words everywhere.

use nalgebra::DMatrix;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::lmi::LmiSettings;
use crate::matrix_text::{MatrixTextError, parse_matrix};
pub use crate::params::{CaseChoice, Constants, GainRule, ParamError};
use crate::plant::{Plant, PlantError, PlantParts};
use crate::surface::{RouteBObjective, SurfaceSpec};

/// A request document that could not be read into its DTO.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JsonError {
    /// Not a JSON document at all (a syntax error, a truncated document, trailing characters).
    #[error("not valid JSON: {message}")]
    Syntax {
        /// serde_json's message, with the line and column in the document.
        message: String,
    },
    /// JSON of the wrong shape: a wrong type, an unknown member, a missing member.
    #[error("{}{message}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
    Shape {
        /// JSON path of the deepest member serde reached (`simulation.scenarios[1].seed`; a
        /// missing or unknown member is named itself); empty for the document as a whole
        /// (e.g. a number where the request object should be).
        field: String,
        /// serde_json's message, with the line and column in the document.
        message: String,
    },
}

impl JsonError {
    /// JSON path of the offending member (empty when it is the document itself).
    pub fn field(&self) -> &str {
        match self {
            JsonError::Syntax { .. } => "",
            JsonError::Shape { field, .. } => field,
        }
    }
}

/// Read a request document into `T` in one pass, tracking the path of every member
/// (`serde_path_to_error`), so a shape error names the deepest member it concerns.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, JsonError> {
    let syntax = |e: &serde_json::Error| JsonError::Syntax { message: e.to_string() };
    let mut de = serde_json::Deserializer::from_slice(bytes);
    match serde_path_to_error::deserialize(&mut de) {
        Ok(value) => {
            // Nothing but white space may follow the document.
            de.end().map_err(|e| syntax(&e))?;
            Ok(value)
        }
        Err(e) => {
            // Whether the document is JSON at all decides, not the category of the typed
            // parse's error: serde may meet a wrong type before the end of a truncated
            // document, and serde_json calls a number where an enum is expected a syntax error.
            if let Err(not_json) = serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
                return Err(syntax(&not_json));
            }
            let message = e.inner().to_string();
            let mut field = match e.path().to_string() {
                root if root == "." => String::new(),
                path => path,
            };
            // serde reports a missing member at the object that lacks it; name the member
            // itself, as for every other error (`plant.delay.max`, not `plant.delay`). The
            // member's name is only in serde's fixed wording of `de::Error::missing_field`.
            if let Some(name) = message.strip_prefix("missing field `").and_then(|rest| rest.split('`').next()) {
                field = if field.is_empty() { name.to_owned() } else { format!("{field}.{name}") };
            }
            Err(JsonError::Shape { field, message })
        }
    }
}

/// Read a request file with [`parse_json`]. The error is a message for the command line:
/// `FILE: not valid JSON: …` or `FILE: FIELD: …` (the JSON path, as the HTTP API's `field`).
pub fn read_json_file<T: DeserializeOwned>(file: &std::path::Path) -> Result<T, String> {
    let bytes = std::fs::read(file).map_err(|e| format!("cannot read {}: {e}", file.display()))?;
    parse_json(&bytes).map_err(|e| format!("{}: {e}", file.display()))
}

/// A matrix as it may appear in JSON: nested row-major arrays, a MATLAB-style literal, or a
/// bare number (a 1×1 matrix).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MatrixInput {
    /// `[[0, 1], [-2, -3]]`.
    Rows(Vec<Vec<f64>>),
    /// `"[0 1; -2 -3]"`.
    Text(String),
    /// `2.5` (1×1).
    Scalar(f64),
}

impl MatrixInput {
    /// Convert to a matrix, naming `field` in the error.
    pub fn to_matrix(&self, field: &str) -> Result<DMatrix<f64>, RequestError> {
        match self {
            MatrixInput::Rows(rows) => crate::linalg::from_rows(rows)
                .map_err(|message| RequestError::Field { field: field.to_owned(), message }),
            MatrixInput::Text(text) => {
                parse_matrix(text).map_err(|error| RequestError::MatrixText { field: field.to_owned(), error })
            }
            MatrixInput::Scalar(v) => Ok(DMatrix::from_element(1, 1, *v)),
        }
    }
}

impl From<&DMatrix<f64>> for MatrixInput {
    fn from(m: &DMatrix<f64>) -> Self {
        MatrixInput::Rows(crate::linalg::rows(m))
    }
}

/// Delay section of the plant: `{ "max": d̄, "rate_bound": τD }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayDto {
    /// d̄ in seconds.
    pub max: f64,
    /// τD (|d'(t)| ≤ τD < 1); default 0 = constant delay.
    #[serde(default)]
    pub rate_bound: f64,
}

/// Plant section (SPEC §0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct PlantDto {
    /// A (n×n).
    pub A: MatrixInput,
    /// Ad (n×n).
    pub Ad: MatrixInput,
    /// B (n×m).
    pub B: MatrixInput,
    /// C (p×n).
    pub C: MatrixInput,
    /// D (n×qa), optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub D: Option<MatrixInput>,
    /// E (qb×n), optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub E: Option<MatrixInput>,
    /// Dd (n×q), optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Dd: Option<MatrixInput>,
    /// Ed (q×n), optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Ed: Option<MatrixInput>,
    /// kξ ≥ 0 (Assumption 4); default 0.
    #[serde(default)]
    pub k_xi: f64,
    /// km ≥ 0 (Assumption 4); default 0.
    #[serde(default)]
    pub k_m: f64,
    /// The delay bound.
    pub delay: DelayDto,
}

/// Which sliding-surface route to use (SPEC §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "route", rename_all = "snake_case", deny_unknown_fields)]
pub enum SurfaceDto {
    /// Route B, output-constrained: F = (CB)⁺ + K Nᵀ, K searched.
    Output {
        /// Search objective; default `observer_rate`.
        #[serde(default)]
        objective: RouteBObjective,
        /// Number of random restarts besides K = 0; default 4.
        #[serde(default = "default_restarts", deserialize_with = "crate::json_int::integer")]
        restarts: usize,
        /// Seed of the restarts; default 1.
        #[serde(default = "default_seed", deserialize_with = "crate::json_int::integer")]
        seed: u64,
    },
    /// Route A, the paper's eigenstructure assignment with the given n − m eigenvalues
    /// (complex ones as `[re, im]`; a conjugate pair must be listed as both members).
    Eigenstructure {
        /// The spectrum of J: numbers or `[re, im]` pairs.
        eigenvalues: Vec<EigenvalueDto>,
    },
    /// A user-given F (m×p); normalised to SB = I.
    Given {
        /// F.
        #[serde(rename = "F")]
        f: MatrixInput,
    },
}

fn default_restarts() -> usize {
    4
}
fn default_seed() -> u64 {
    1
}

impl Default for SurfaceDto {
    fn default() -> Self {
        SurfaceDto::Output { objective: RouteBObjective::default(), restarts: default_restarts(), seed: default_seed() }
    }
}

/// An eigenvalue: a real number or `[re, im]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EigenvalueDto {
    /// Real eigenvalue.
    Real(f64),
    /// Complex eigenvalue `[re, im]`.
    Complex([f64; 2]),
}

/// Optional numerical settings of the design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptionsDto {
    /// Relative tolerance for FC = S (Route A realizability). Default 1e-8.
    pub fc_tolerance: f64,
    /// Feasibility threshold on the LMI margin t*, relative to the data scale. Default 1e-8.
    pub lmi_margin_tol: f64,
    /// Interior-point iteration limit of every LMI solve (1 ..= 1000). Default 200. A solve
    /// stopped by it is undecided, and so is a design that depends on it.
    #[serde(deserialize_with = "crate::json_int::integer")]
    pub lmi_max_iter: u32,
    /// Also compute the largest delay certified by the delay-dependent criterion. Default true.
    pub delay_dependent: bool,
    /// Also compute the delay charts of the sliding motion and the observer error (exact
    /// map, every criterion's certified intervals, the robust criteria). Default true.
    pub delay_chart: bool,
    /// The solver of every LMI: `"ipm"` (the studio's interior-point method, default) or
    /// `"clarabel"`.
    pub lmi_solver: crate::lmi::LmiSolver,
}

impl Default for OptionsDto {
    fn default() -> Self {
        Self {
            fc_tolerance: 1e-8,
            lmi_margin_tol: 1e-8,
            lmi_max_iter: 200,
            delay_dependent: true,
            delay_chart: true,
            lmi_solver: crate::lmi::LmiSolver::Ipm,
        }
    }
}

/// The whole design request as JSON.
///
/// `S` is what the `simulation` member is read as: any JSON value for a design request (the
/// design ignores it, so one file serves both commands), the typed
/// [`crate::sim::SimulationDto`] for a simulate request
/// ([`crate::sim::SimulateRequestDto`]), so that one derived deserializer reads the whole
/// document and every error keeps its full path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignRequestDto<S = serde_json::Value> {
    /// Optional label shown in results and recordings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The plant.
    pub plant: PlantDto,
    /// The surface route; default Route B (`{"route": "output"}`).
    #[serde(default)]
    pub surface: SurfaceDto,
    /// Free constants.
    #[serde(default)]
    pub constants: Constants,
    /// Case selection; default `auto`.
    #[serde(default)]
    pub case: CaseChoice,
    /// Gain rule; default `derived`.
    #[serde(default)]
    pub gain_rule: GainRule,
    /// Numerical options.
    #[serde(default)]
    pub options: OptionsDto,
    /// A `simulation` section (read by `simulate` and `/api/simulate`; the design itself
    /// ignores it, so one file serves both commands). A missing member is `None` (serde's
    /// rule for `Option` fields; no `default` attribute, which would ask `S: Default`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simulation: Option<S>,
    /// `POST /api/design` keeps the request and its report in the store's history when true
    /// (the page sets it); jobs are always kept. Default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep: bool,
}

/// A checked design request.
#[derive(Debug, Clone)]
pub struct DesignRequest {
    /// Label.
    pub name: Option<String>,
    /// Validated plant.
    pub plant: Plant,
    /// Surface route with its parameters.
    pub surface: SurfaceSpec,
    /// Constants (validated ranges).
    pub constants: Constants,
    /// Case choice.
    pub case: CaseChoice,
    /// Gain rule.
    pub gain_rule: GainRule,
    /// FC = S tolerance.
    pub fc_tolerance: f64,
    /// LMI solver settings.
    pub lmi: LmiSettings,
    /// Compute the delay-dependent bound.
    pub delay_dependent: bool,
    /// Compute the delay charts.
    pub delay_chart: bool,
}

/// A rejected request, naming the JSON path of the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// The plant failed validation.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// A matrix literal could not be parsed.
    #[error("{field}: {error}")]
    MatrixText {
        /// JSON path.
        field: String,
        /// Where and why.
        error: MatrixTextError,
    },
    /// A design parameter is out of its range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A field has an invalid value.
    #[error("{field}: {message}")]
    Field {
        /// JSON path.
        field: String,
        /// What is wrong and what to do.
        message: String,
    },
}

impl RequestError {
    /// JSON path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            RequestError::Plant(e) => e.field(),
            RequestError::Param(e) => e.field,
            RequestError::MatrixText { field, .. } | RequestError::Field { field, .. } => field,
        }
    }
}

fn field_err(field: &str, message: impl Into<String>) -> RequestError {
    RequestError::Field { field: field.to_owned(), message: message.into() }
}

/// Refuse a matrix with more than `max_dim` rows or columns (the HTTP studio's plant-order
/// limit; [`NO_SIZE_LIMIT`] for none).
pub fn check_size(field: &str, m: &DMatrix<f64>, max_dim: usize) -> Result<(), RequestError> {
    if m.nrows() > max_dim || m.ncols() > max_dim {
        return Err(field_err(
            field,
            format!(
                "{}×{} exceeds the studio's limit of {max_dim} rows and columns (n ≤ {max_dim})",
                m.nrows(),
                m.ncols()
            ),
        ));
    }
    Ok(())
}

/// No limit on the matrix sizes (the command line).
pub const NO_SIZE_LIMIT: usize = usize::MAX;

impl PlantDto {
    /// Convert every matrix once, refusing any with more than `max_dim` rows or columns as
    /// soon as it is parsed (before the plant validation, whose cost grows with the size), then
    /// validate the plant.
    pub fn to_plant(&self, max_dim: usize) -> Result<Plant, RequestError> {
        let matrix = |m: &MatrixInput, field: &str| -> Result<DMatrix<f64>, RequestError> {
            let m = m.to_matrix(field)?;
            check_size(field, &m, max_dim)?;
            Ok(m)
        };
        let optional = |m: &Option<MatrixInput>, field: &str| m.as_ref().map(|m| matrix(m, field)).transpose();
        let parts = PlantParts {
            a: matrix(&self.A, "plant.A")?,
            ad: matrix(&self.Ad, "plant.Ad")?,
            b: matrix(&self.B, "plant.B")?,
            c: matrix(&self.C, "plant.C")?,
            d: optional(&self.D, "plant.D")?,
            e: optional(&self.E, "plant.E")?,
            dd: optional(&self.Dd, "plant.Dd")?,
            ed: optional(&self.Ed, "plant.Ed")?,
            k_xi: self.k_xi,
            k_m: self.k_m,
            delay_max_secs: self.delay.max,
            delay_rate_bound: self.delay.rate_bound,
        };
        Ok(Plant::new(parts)?)
    }
}

impl TryFrom<&PlantDto> for Plant {
    type Error = RequestError;

    fn try_from(p: &PlantDto) -> Result<Self, Self::Error> {
        p.to_plant(NO_SIZE_LIMIT)
    }
}

impl<S> TryFrom<DesignRequestDto<S>> for DesignRequest {
    type Error = RequestError;

    /// Check the request (the `simulation` member is not looked at).
    fn try_from(dto: DesignRequestDto<S>) -> Result<Self, Self::Error> {
        DesignRequest::from_dto(dto, NO_SIZE_LIMIT)
    }
}

impl DesignRequest {
    /// Check the request, refusing any plant matrix with more than `max_dim` rows or columns
    /// ([`PlantDto::to_plant`]); the `simulation` member is not looked at.
    pub fn from_dto<S>(dto: DesignRequestDto<S>, max_dim: usize) -> Result<Self, RequestError> {
        let plant = dto.plant.to_plant(max_dim)?;
        dto.constants.validate()?;
        let (n, m, p) = (plant.n(), plant.m(), plant.p());
        let surface = match &dto.surface {
            SurfaceDto::Output { objective, restarts, seed } => {
                if *restarts > 64 {
                    return Err(field_err("surface.restarts", "at most 64 restarts"));
                }
                SurfaceSpec::Output { objective: *objective, restarts: *restarts, seed: *seed }
            }
            SurfaceDto::Eigenstructure { eigenvalues } => {
                let ev = parse_spectrum(eigenvalues, n - m)?;
                SurfaceSpec::Eigenstructure { eigenvalues: ev }
            }
            SurfaceDto::Given { f } => {
                let f = f.to_matrix("surface.F")?;
                if f.shape() != (m, p) {
                    return Err(field_err(
                        "surface.F",
                        format!("expected a {m}×{p} (m×p) matrix, got {}×{}", f.nrows(), f.ncols()),
                    ));
                }
                if !crate::linalg::all_finite(&f) || f.iter().any(|v| v.abs() > crate::plant::ENTRY_LIMIT) {
                    return Err(field_err("surface.F", "entries must be finite and at most 1e12 in magnitude"));
                }
                SurfaceSpec::Given { f }
            }
        };
        let o = &dto.options;
        if !(o.fc_tolerance.is_finite() && o.fc_tolerance > 0.0) {
            return Err(field_err("options.fc_tolerance", "must be > 0"));
        }
        if !(1..=1000).contains(&o.lmi_max_iter) {
            return Err(field_err("options.lmi_max_iter", "must be in 1..=1000"));
        }
        if !(o.lmi_margin_tol.is_finite() && o.lmi_margin_tol > 0.0) {
            return Err(field_err("options.lmi_margin_tol", "must be > 0"));
        }
        Ok(DesignRequest {
            name: dto.name.clone(),
            plant,
            surface,
            constants: dto.constants,
            case: dto.case,
            gain_rule: dto.gain_rule,
            fc_tolerance: o.fc_tolerance,
            lmi: LmiSettings::builder()
                .margin_tol(o.lmi_margin_tol)
                .max_iter(o.lmi_max_iter)
                .solver(o.lmi_solver)
                .build(),
            delay_dependent: o.delay_dependent,
            delay_chart: o.delay_chart,
        })
    }
}

/// Check a requested spectrum: n − m values, finite, conjugate pairs complete.
fn parse_spectrum(ev: &[EigenvalueDto], expected: usize) -> Result<Vec<nalgebra::Complex<f64>>, RequestError> {
    const FIELD: &str = "surface.eigenvalues";
    if ev.len() != expected {
        return Err(field_err(FIELD, format!("expected n − m = {expected} eigenvalues, got {}", ev.len())));
    }
    let vals: Vec<nalgebra::Complex<f64>> = ev
        .iter()
        .map(|e| match e {
            EigenvalueDto::Real(r) => nalgebra::Complex::new(*r, 0.0),
            EigenvalueDto::Complex([re, im]) => nalgebra::Complex::new(*re, *im),
        })
        .collect();
    if vals.iter().any(|z| !(z.re.abs() <= crate::plant::ENTRY_LIMIT && z.im.abs() <= crate::plant::ENTRY_LIMIT)) {
        return Err(field_err(FIELD, "eigenvalues must be finite and at most 1e12 in magnitude"));
    }
    for z in vals.iter().filter(|z| z.im != 0.0) {
        let conj_count = vals.iter().filter(|w| w.re == z.re && w.im == -z.im).count();
        let self_count = vals.iter().filter(|w| *w == z).count();
        if conj_count != self_count {
            return Err(field_err(
                FIELD,
                format!("{} {:+}i has no matching conjugate: list complex eigenvalues in conjugate pairs", z.re, z.im),
            ));
        }
    }
    Ok(vals)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dto(json: serde_json::Value) -> DesignRequestDto {
        serde_json::from_value(json).unwrap()
    }

    fn base() -> serde_json::Value {
        serde_json::json!({
            "plant": {
                "A": "[0 1 0; 0 0 1; -1 -2 -3]", "Ad": [[0,0,0],[0,0,0],[0.1,0,0]],
                "B": "[0;0;1]", "C": "[1 0 0; 0 0 1]", "delay": {"max": 0.5}
            }
        })
    }

    #[test]
    fn accepts_text_and_rows() {
        let r = DesignRequest::try_from(dto(base())).unwrap();
        assert_eq!(r.plant.n(), 3);
        assert_eq!(r.plant.ad[(2, 0)], 0.1);
    }

    #[test]
    fn names_fields() {
        let mut j = base();
        j["plant"]["B"] = serde_json::json!("[0;1]");
        assert_eq!(DesignRequest::try_from(dto(j)).unwrap_err().field(), "plant.B");
        let mut j = base();
        j["plant"]["C"] = serde_json::json!("[1 0 x]");
        let e = DesignRequest::try_from(dto(j)).unwrap_err();
        assert_eq!(e.field(), "plant.C");
        assert!(e.to_string().contains("character 6"));
        let mut j = base();
        j["constants"] = serde_json::json!({"alpha": -1.0});
        assert_eq!(DesignRequest::try_from(dto(j)).unwrap_err().field(), "constants.alpha");
        let mut j = base();
        j["surface"] = serde_json::json!({"route": "eigenstructure", "eigenvalues": [-1.0]});
        assert_eq!(DesignRequest::try_from(dto(j)).unwrap_err().field(), "surface.eigenvalues");
        let mut j = base();
        j["surface"] = serde_json::json!({"route": "eigenstructure", "eigenvalues": [[-1.0, 1.0], [-1.0, 2.0]]});
        assert_eq!(DesignRequest::try_from(dto(j)).unwrap_err().field(), "surface.eigenvalues");
        let mut j = base();
        j["surface"] = serde_json::json!({"route": "given", "F": "[1 2 3]"});
        assert_eq!(DesignRequest::try_from(dto(j)).unwrap_err().field(), "surface.F");
    }

    #[test]
    fn parse_json_names_the_deepest_member() {
        let shape = |text: &str| match parse_json::<DesignRequestDto>(text.as_bytes()) {
            Err(JsonError::Shape { field, message }) => (field, message),
            other => panic!("expected a shape error, got {other:?}"),
        };
        let plant = r#""A": "[0 1; -2 -3]", "Ad": "0", "B": "[0; 1]", "C": "[1 0]""#;
        let (field, message) = shape(&format!(r#"{{"plant": {{{plant}, "k_xi": "x", "delay": {{"max": 1}}}}}}"#));
        assert_eq!(field, "plant.k_xi");
        assert!(message.starts_with("invalid type: string \"x\", expected f64 at line 1 column "), "{message}");
        // A missing member is named itself, not the object lacking it.
        assert_eq!(shape(&format!(r#"{{"plant": {{{plant}, "delay": {{}}}}}}"#)).0, "plant.delay.max");
        assert_eq!(shape(r#"{"name": "x"}"#).0, "plant");
        // An unknown member is named, at any depth.
        assert_eq!(
            shape(&format!(r#"{{"plant": {{{plant}, "delay": {{"max": 1, "min": 0}}}}}}"#)).0,
            "plant.delay.min"
        );
        assert_eq!(
            shape(&format!(r#"{{"plant": {{{plant}, "delay": {{"max": 1}}}}, "constans": {{}}}}"#)).0,
            "constans"
        );
        // serde_json calls a number where an enum is expected a syntax error; the document
        // is JSON, so it is a shape error at that member.
        assert_eq!(shape(&format!(r#"{{"plant": {{{plant}, "delay": {{"max": 1}}}}, "case": 7}}"#)).0, "case");
        let (field, message) = shape("5");
        assert_eq!(field, "");
        assert!(message.starts_with("invalid type: integer `5`, expected struct DesignRequestDto"), "{message}");
    }

    #[test]
    fn parse_json_tells_malformed_documents_apart() {
        for text in [r#"{"plant": "#, r#"{"plant": 5"#, r#"{"plant": {}} x"#, "", "{,}"] {
            match parse_json::<DesignRequestDto>(text.as_bytes()) {
                Err(JsonError::Syntax { message }) => assert!(!message.is_empty()),
                other => panic!("{text:?}: expected a syntax error, got {other:?}"),
            }
        }
    }

    #[test]
    fn the_size_limit_is_checked_as_each_matrix_is_read() {
        let mut j = base();
        j["plant"]["D"] = serde_json::json!("[1 2 3 4]");
        let plant = dto(j).plant;
        assert_eq!(plant.to_plant(3).unwrap_err().field(), "plant.D");
        assert!(plant.to_plant(3).unwrap_err().to_string().contains("limit of 3"));
        assert_eq!(plant.to_plant(2).unwrap_err().field(), "plant.A");
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let mut j = base();
        j["plant"]["Q"] = serde_json::json!(1);
        assert!(serde_json::from_value::<DesignRequestDto>(j).is_err());
    }
}
