//! `POST /api/lmi` (one LMI criterion or delay bound on given matrices) and `POST /api/delay`
//! (the delay chart of x' = A x + Ad x(t − d(t))).

use super::*;

// ---------------------------------------------------------------------------------------
// POST /api/lmi

pub(super) fn default_tol_secs() -> f64 {
    1e-3
}
pub(super) fn default_d_cap() -> f64 {
    10.0
}
pub(super) fn default_mu() -> f64 {
    1.1
}

/// One uncertainty pair (D n×q, E q'×n) of the sliding data; absent when both are missing.
pub(super) fn uncertainty_pair(
    names: (&str, &str),
    d: &Option<MatrixInput>,
    e: &Option<MatrixInput>,
    n: usize,
    max_n: usize,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ApiError> {
    let (dn, en) = names;
    let to = |name: &str, m: &MatrixInput| -> Result<DMatrix<f64>, ApiError> {
        let m = m.to_matrix(name).map_err(|err| ApiError::invalid(name, err.to_string()))?;
        check_dims(name, &m, max_n)?;
        if let Some(v) = m.iter().find(|v| !v.is_finite()) {
            return Err(ApiError::invalid(name, format!("{name}: entries must be finite, got {v}")));
        }
        Ok(m)
    };
    match (d, e) {
        (None, None) => Ok((DMatrix::zeros(n, 0), DMatrix::zeros(0, n))),
        (Some(d), Some(e)) => {
            let (d, e) = (to(dn, d)?, to(en, e)?);
            if d.nrows() != n {
                return Err(ApiError::invalid(
                    dn,
                    format!("{dn}: expected {n} rows (the order of A), got {}", d.nrows()),
                ));
            }
            if e.ncols() != n {
                return Err(ApiError::invalid(
                    en,
                    format!("{en}: expected {n} columns (the order of A), got {}", e.ncols()),
                ));
            }
            Ok((d, e))
        }
        (Some(_), None) => Err(ApiError::invalid(en, format!("{en}: required with {dn} (give both or neither)"))),
        (None, Some(_)) => Err(ApiError::invalid(dn, format!("{dn}: required with {en} (give both or neither)"))),
    }
}

#[allow(clippy::too_many_arguments, non_snake_case)]
pub(super) fn sliding_data(
    A: &MatrixInput,
    Ad: &MatrixInput,
    D: &Option<MatrixInput>,
    E: &Option<MatrixInput>,
    Dd: &Option<MatrixInput>,
    Ed: &Option<MatrixInput>,
    max_n: usize,
) -> Result<lmi::SlidingData, ApiError> {
    let (a, ad) = square_pair(("A", "Ad"), A, Ad, max_n)?;
    let n = a.nrows();
    let (d, e) = uncertainty_pair(("D", "E"), D, E, n, max_n)?;
    let (dd, ed) = uncertainty_pair(("Dd", "Ed"), Dd, Ed, n, max_n)?;
    Ok(lmi::SlidingData { a, ad, d, dd, e, ed })
}

/// `POST /api/lmi` body: one named criterion with its data.
#[derive(Debug, Deserialize)]
#[serde(tag = "criterion", rename_all = "snake_case", deny_unknown_fields)]
#[allow(non_snake_case)]
pub(in crate::api) enum LmiRequestDto {
    /// Delay-independent LK stability of x' = A x + Ad x(t − d(t)), |d'| ≤ τD.
    DelayIndependent {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The observer-error LMI (17), corrected, on J, Jd.
    #[serde(rename = "observer_17")]
    Observer17 {
        J: MatrixInput,
        Jd: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Delay-dependent (Jensen) criterion for the delay bound h.
    DelayDependent {
        A: MatrixInput,
        Ad: MatrixInput,
        h: f64,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Largest delay certified by the Jensen criterion (bisection).
    MaxDelayJensen {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default = "default_tol_secs")]
        tol_secs: f64,
        #[serde(default = "default_d_cap")]
        d_cap: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The design's delay-independent LK condition (38) for the uncertain sliding motion
    /// z' = (A + DΣE) z + (Ad + DdΣdEd) z(t − d(t)), on raw data (D, E and Dd, Ed optional,
    /// each pair both or neither).
    SlidingLk {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        D: Option<MatrixInput>,
        #[serde(default)]
        E: Option<MatrixInput>,
        #[serde(default)]
        Dd: Option<MatrixInput>,
        #[serde(default)]
        Ed: Option<MatrixInput>,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The paper's LMI (37), corrected, with the φ2d search, on raw data.
    #[serde(rename = "sliding_37")]
    Sliding37 {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        D: Option<MatrixInput>,
        #[serde(default)]
        E: Option<MatrixInput>,
        #[serde(default)]
        Dd: Option<MatrixInput>,
        #[serde(default)]
        Ed: Option<MatrixInput>,
        #[serde(default = "default_mu")]
        mu1: f64,
        #[serde(default = "default_mu")]
        mu2: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Largest constant delay certified by the Wirtinger criterion (bisection).
    MaxDelayWirtinger {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default = "default_tol_secs")]
        tol_secs: f64,
        #[serde(default = "default_d_cap")]
        d_cap: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
}

/// Largest accepted per-solve time limit, iteration limit and bisection cap.
pub(super) const MAX_SOLVE_SECS: f64 = 60.0;
pub(super) const MAX_SOLVER_ITERS: u32 = 1000;
pub(super) const MAX_D_CAP: f64 = 1e4;

pub(super) fn lmi_settings(s: Option<LmiSettings>) -> Result<LmiSettings, ApiError> {
    let mut s = s.unwrap_or_default();
    s.verbose = false;
    s.validate()?;
    if !(s.time_limit_secs <= MAX_SOLVE_SECS) {
        return Err(ApiError::invalid(
            "settings.time_limit_secs",
            format!("settings.time_limit_secs must be ≤ {MAX_SOLVE_SECS}"),
        ));
    }
    if s.max_iter > MAX_SOLVER_ITERS {
        return Err(ApiError::invalid("settings.max_iter", format!("settings.max_iter must be ≤ {MAX_SOLVER_ITERS}")));
    }
    if s.phi2d_grid_points > 200 || s.phi2d_refine_iters > 100 {
        return Err(ApiError::invalid(
            "settings",
            "settings: at most 200 φ2d grid points and 100 refinement iterations",
        ));
    }
    Ok(s)
}

/// Parse a square pair (X n×n, Xd n×n), finite, n ≤ max_n: the matrices are read here, the
/// rules are the criteria's own ([`crate::lmi::criteria`]).
pub(super) fn square_pair(
    names: (&str, &str),
    x: &MatrixInput,
    xd: &MatrixInput,
    max_n: usize,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ApiError> {
    let (xn, xdn) = names;
    let to = |name: &str, m: &MatrixInput| -> Result<DMatrix<f64>, ApiError> {
        m.to_matrix(name).map_err(|e| ApiError::invalid(name, e.to_string()))
    };
    let a = to(xn, x)?;
    let ad = to(xdn, xd)?;
    check_dims(xn, &a, max_n)?;
    check_dims(xdn, &ad, max_n)?;
    crate::lmi::criteria::square_pair(names, &a, &ad)?;
    Ok((a, ad))
}

pub(super) fn check_bisection(tol_secs: f64, d_cap: f64) -> Result<(), ApiError> {
    if !(d_cap.is_finite() && d_cap > 0.0 && d_cap <= MAX_D_CAP) {
        return Err(ApiError::invalid("d_cap", format!("d_cap: must be in (0, {MAX_D_CAP}] seconds, got {d_cap}")));
    }
    if !(tol_secs.is_finite() && tol_secs > 0.0 && tol_secs <= d_cap && d_cap / tol_secs <= 1e12) {
        return Err(ApiError::invalid(
            "tol_secs",
            format!("tol_secs: must be in (0, d_cap] and ≥ d_cap·1e-12, got {tol_secs}"),
        ));
    }
    Ok(())
}

pub(in crate::api) async fn lmi(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<LmiRequestDto>,
) -> Result<Response, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(json_text(hit));
    }
    let max_n = state.limits().max_n;
    let response = match dto {
        LmiRequestDto::DelayIndependent { A, Ad, tau_d, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            crate::lmi::criteria::tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_string(&on_pool(&state, move || lmi::lk_delay_independent(&a, &ad, tau_d, &s)).await?)
        }
        LmiRequestDto::Observer17 { J, Jd, tau_d, settings } => {
            let (j, jd) = square_pair(("J", "Jd"), &J, &Jd, max_n)?;
            crate::lmi::criteria::tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_string(&on_pool(&state, move || lmi::observer_lmi(&j, &jd, tau_d, &s)).await?)
        }
        LmiRequestDto::DelayDependent { A, Ad, h, tau_d, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            crate::lmi::criteria::tau(tau_d)?;
            if !(h.is_finite() && h > 0.0 && h <= MAX_D_CAP) {
                return Err(ApiError::invalid(
                    "h",
                    format!("h: the delay bound must be in (0, {MAX_D_CAP}] seconds, got {h}"),
                ));
            }
            let s = lmi_settings(settings)?;
            serde_json::to_string(&on_pool(&state, move || lmi::delay_dependent(&a, &ad, h, tau_d, &s)).await?)
        }
        LmiRequestDto::MaxDelayJensen { A, Ad, tau_d, tol_secs, d_cap, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            crate::lmi::criteria::tau(tau_d)?;
            check_bisection(tol_secs, d_cap)?;
            let s = lmi_settings(settings)?;
            serde_json::to_string(
                &on_pool(&state, move || lmi::max_delay_jensen(&a, &ad, tau_d, &s, tol_secs, d_cap)).await?,
            )
        }
        LmiRequestDto::SlidingLk { A, Ad, D, E, Dd, Ed, tau_d, settings } => {
            let data = sliding_data(&A, &Ad, &D, &E, &Dd, &Ed, max_n)?;
            crate::lmi::criteria::tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_string(&on_pool(&state, move || lmi::sliding_lk_delay_independent(&data, tau_d, &s)).await?)
        }
        LmiRequestDto::Sliding37 { A, Ad, D, E, Dd, Ed, mu1, mu2, settings } => {
            let data = sliding_data(&A, &Ad, &D, &E, &Dd, &Ed, max_n)?;
            for (name, mu) in [("mu1", mu1), ("mu2", mu2)] {
                if !(mu.is_finite() && mu > 1.0) {
                    return Err(ApiError::invalid(name, format!("{name}: must be > 1 (Theorem 3), got {mu}")));
                }
            }
            let s = lmi_settings(settings)?;
            serde_json::to_string(&on_pool(&state, move || lmi::sliding_paper(&data, mu1, mu2, &s)).await?)
        }
        LmiRequestDto::MaxDelayWirtinger { A, Ad, tol_secs, d_cap, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            check_bisection(tol_secs, d_cap)?;
            let s = lmi_settings(settings)?;
            serde_json::to_string(
                &on_pool(&state, move || lmi::max_delay_wirtinger(&a, &ad, &s, tol_secs, d_cap)).await?,
            )
        }
    };
    let text = response.map_err(|e| ApiError::Internal(format!("serialising a response: {e}")))?;
    Ok(json_text(state.cache().insert(key, text)))
}

// ---------------------------------------------------------------------------------------
// POST /api/delay

pub(in crate::api) async fn delay(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<crate::delay::DelayRequestDto>,
) -> Result<Response, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(json_text(hit));
    }
    let req = crate::delay::DelayRequest::try_from(dto)?;
    check_dims("A", &req.a, state.limits().max_n)?;
    // The same settings rules and per-request limits as POST /api/lmi.
    lmi_settings(Some(req.spec.lmi.clone()))?;
    let chart = on_pool(&state, move || crate::delay::delay_chart(&req.a, &req.ad, None, &req.spec)).await?;
    cache_and_respond(&state, key, &chart)
}
