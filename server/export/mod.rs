//! # Exports a reviewer can re-run: every LMI of a design as a stand-alone script
//!
//! A referee or a colleague who wants to re-solve the certificates of a design in their own
//! tool gets one file: [`cvxpy`] writes a Python script (numpy, CVXPY, Clarabel), [`yalmip`]
//! a MATLAB/Octave script (YALMIP and any SDP solver it drives). Each rebuilds **every LMI
//! the design result reports** — the observer's (17) corrected (SPEC §3), Theorem 3's (37)
//! corrected at the φ2d the search chose, the delay-independent LK condition (38) (SPEC §6),
//! and every delay-dependent criterion at the delay h its result was solved at (SPEC §7) —
//! from the very [`LmiProblem`] the studio solved ([`crate::lmi::certificate::SourceProblem`]),
//! not from a second derivation of it.
//!
//! **Same data, normalisation and margin.** The script receives each problem's terms
//! (`L X R`, `x·C`, constants, block by block, the lower triangle as in
//! [`crate::lmi::model`]) and the factors of its equilibration ([`Scaling`]: `X_v = c_v X̂_v`,
//! the congruence `D_k = blockdiag(d_{k,i} I)`), and poses the margin program of
//! [`crate::lmi::solve`] on the scaled problem itself:
//!
//! ```text
//!   maximise t  s.t.  D_k M_k(c X̂) D_k ⪯ −t I,   X̂ ⪰ t I and X̂ ⪯ I (X ≻ 0),
//!                     x̂ ≥ t and x̂ ≤ scalar_bound (x > 0),   |free entries| ≤ free_bound,   t ≤ 1.
//! ```
//!
//! Its verdict follows [`crate::lmi::certificate`]: feasible when the solver reports optimal,
//! t* > margin_tol × the typical size of the scaled terms, and the independent check — the
//! eigenvalues of the **original** blocks at `X = c X̂`, each below minus its rounding level
//! 8·ε·N·Σ‖term‖_F — passes; infeasible when optimal with t* ≤ tol; otherwise undecided
//! (`null`).
//!
//! **Names.** The script's last line maps each LMI's name to `{feasible, margin}`. The three
//! LMIs of the method keep their `criterion` name (`observer_lmi_17_corrected`,
//! `sliding_paper_37_corrected`, `sliding_lk_delay_independent`). A delay-dependent criterion
//! is run on several motions, so its name is qualified by the section of the result that holds
//! it: `observer.delay_chart.jensen_constant_delay`, `sliding.delay_chart.…`,
//! `sliding.delay_dependent.…`. Every entry also names the JSON path of its result
//! ([`ExportedLmi::path`]).

pub mod cvxpy;
pub mod yalmip;

use crate::delay::DelayChart;
use crate::design::DesignReport;
use crate::lmi::model::{LmiProblem, MatKind, ScalarKind, Term};
use crate::lmi::scaling::Scaling;
use crate::lmi::{LmiResult, LmiSettings};

/// The two script formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// Python: numpy + CVXPY with the Clarabel solver.
    Cvxpy,
    /// MATLAB or Octave: YALMIP with the SDP solver of the user's choice.
    Yalmip,
}

impl Format {
    /// Media type of the script (`text/x-python`, `text/x-matlab`).
    pub fn media_type(&self) -> &'static str {
        match self {
            Format::Cvxpy => "text/x-python; charset=utf-8",
            Format::Yalmip => "text/x-matlab; charset=utf-8",
        }
    }

    /// File extension, without the dot.
    pub fn extension(&self) -> &'static str {
        match self {
            Format::Cvxpy => "py",
            Format::Yalmip => "m",
        }
    }

    /// A file name for the script of a design called `name`: ASCII letters, digits, `_` and
    /// (for Python) `-` kept, every other run of characters one `_`, at most 40 characters
    /// before `_lmis.py` / `_lmis.m` (a MATLAB script name must be an identifier: it starts
    /// with a letter and has no `-`).
    pub fn file_name(&self, name: Option<&str>) -> String {
        let mut base = String::new();
        for c in name.unwrap_or("design").chars() {
            let keep = c.is_ascii_alphanumeric() || (c == '-' && *self == Format::Cvxpy);
            if keep {
                base.push(c);
            } else if !base.is_empty() && !base.ends_with('_') {
                base.push('_');
            }
        }
        base.truncate(40);
        let base = base.trim_end_matches('_');
        let base = if base.starts_with(|c: char| c.is_ascii_alphabetic()) {
            base.to_owned()
        } else {
            format!("design_{base}").trim_end_matches('_').to_owned()
        };
        format!("{base}_lmis.{}", self.extension())
    }
}

/// One LMI criterion of a design, ready to be written out.
#[derive(Debug, Clone)]
pub struct ExportedLmi<'a> {
    /// The name in the script's last line (see the module doc).
    pub key: String,
    /// JSON path of the [`LmiResult`] in the design result, e.g. `observer.lmi`.
    pub path: String,
    /// The studio's result (its verdict and margin are written beside the script's own).
    pub result: &'a LmiResult,
    /// The problem the result was solved on (the original, unscaled one).
    pub problem: &'a LmiProblem,
    /// Its equilibration (the same [`Scaling::equilibrate`] the solve used).
    pub scaling: Scaling,
}

/// A criterion of the design result that has no problem to export, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// JSON path of the result.
    pub path: String,
    /// Its criterion name.
    pub criterion: String,
    /// Why (e.g. "not solved: the exact map calls every delay unstable").
    pub reason: String,
}

/// Every LMI of a design result, in the order of the result document.
#[derive(Debug, Clone)]
pub struct DesignLmis<'a> {
    /// The design's name.
    pub name: Option<&'a str>,
    /// The LMI settings the design was solved with (bounds, tolerances, iteration limit).
    pub settings: &'a LmiSettings,
    /// The exported criteria.
    pub lmis: Vec<ExportedLmi<'a>>,
    /// Criteria reported without a solved problem (written as comments).
    pub skipped: Vec<Skipped>,
}

/// Collect every LMI of `report` (see the module doc for the names).
pub fn collect<'a>(report: &'a DesignReport, settings: &'a LmiSettings) -> DesignLmis<'a> {
    let mut out = DesignLmis { name: report.name.as_deref(), settings, lmis: Vec::new(), skipped: Vec::new() };
    let mut add = |key: String, path: String, r: &'a LmiResult| match r.source.get() {
        Some(problem) => {
            out.lmis.push(ExportedLmi { key, path, result: r, problem, scaling: Scaling::equilibrate(problem) })
        }
        None => out.skipped.push(Skipped {
            path,
            criterion: r.criterion.clone(),
            reason: format!("not solved (status {}): {}", r.status, r.notes.join("; ")),
        }),
    };
    add(report.observer.lmi.criterion.clone(), "observer.lmi".into(), &report.observer.lmi);
    let chart = |add: &mut dyn FnMut(String, String, &'a LmiResult), section: &str, c: &'a Option<DelayChart>| {
        for (i, ci) in c.iter().flat_map(|c| c.certified.iter().enumerate()) {
            add(
                format!("{section}.delay_chart.{}", ci.result.criterion),
                format!("{section}.delay_chart.certified[{i}].result"),
                &ci.result,
            );
        }
    };
    chart(&mut add, "observer", &report.observer.delay_chart);
    add(report.sliding.paper.criterion.clone(), "sliding.paper".into(), &report.sliding.paper);
    add(
        report.sliding.lk_delay_independent.criterion.clone(),
        "sliding.lk_delay_independent".into(),
        &report.sliding.lk_delay_independent,
    );
    if let Some(d) = &report.sliding.delay_dependent {
        add(
            format!("sliding.delay_dependent.{}", d.result.criterion),
            "sliding.delay_dependent.result".into(),
            &d.result,
        );
    }
    chart(&mut add, "sliding", &report.sliding.delay_chart);
    out
}

/// Write the script of `lmis` in `format`. `request_json` (the design request, pretty JSON)
/// is quoted in the header so the script says what it was made from.
pub fn script(format: Format, lmis: &DesignLmis<'_>, request_json: &str) -> String {
    match format {
        Format::Cvxpy => cvxpy::script(lmis, request_json),
        Format::Yalmip => yalmip::script(lmis, request_json),
    }
}

// ---------------------------------------------------------------------------------------
// What both writers share: the data of one problem in a neutral form.

/// A number as both Python's `float()`/JSON and MATLAB read it back exactly: the shortest
/// round-trip digits in exponent form (`1.5e0`, `-3.2e-7`).
pub(crate) fn num(v: f64) -> String {
    format!("{v:e}")
}

/// The kind of a matrix variable as the scripts name it.
pub(crate) fn mat_kind(k: MatKind) -> &'static str {
    match k {
        MatKind::SymmetricPositive => "sym_pd",
        MatKind::Symmetric => "sym",
        MatKind::Full => "full",
    }
}

/// The kind of a scalar variable as the scripts name it.
pub(crate) fn scalar_kind(k: ScalarKind) -> &'static str {
    match k {
        ScalarKind::Positive => "pos",
        ScalarKind::Free => "free",
    }
}

/// One term of a block, flattened: `(i, j, term)` with zero-size terms left out (their value
/// is the empty or zero matrix; the studio's assembly skips them too).
pub(crate) fn block_terms(lmi: &crate::lmi::BlockLmi) -> Vec<(usize, usize, &Term)> {
    let mut out = Vec::new();
    for (&(i, j), a) in &lmi.blocks {
        if lmi.sizes[i] == 0 || lmi.sizes[j] == 0 {
            continue;
        }
        for t in &a.terms {
            let empty = match t {
                Term::Var { left, right, .. } => left.is_empty() || right.is_empty(),
                Term::Scalar { coeff, .. } | Term::Const(coeff) => coeff.is_empty(),
            };
            if !empty {
                out.push((i, j, t));
            }
        }
    }
    out
}

/// The comment block every script carries after its header, each line behind `comment`:
/// what the studio reported for each criterion, what was not exported and why, and the
/// design request itself.
pub(crate) fn provenance(d: &DesignLmis<'_>, request_json: &str, comment: &str) -> String {
    let mut s = format!("{comment}\n{comment} The criteria (what the studio reported):\n");
    for l in &d.lmis {
        s.push_str(&format!("{comment}   {}\n", studio_line(l)));
    }
    for k in &d.skipped {
        s.push_str(&format!("{comment}   not exported: {} ({}): {}\n", k.criterion, k.path, k.reason));
    }
    s.push_str(&format!("{comment}\n{comment} The design request:\n"));
    for line in request_json.lines() {
        s.push_str(&format!("{comment}   {line}\n"));
    }
    s
}

/// A summary line of what the studio reported for one criterion (for the script's header
/// and comparison table): verdict, margin, the parameter the criterion was solved at.
pub(crate) fn studio_line(l: &ExportedLmi<'_>) -> String {
    let verdict = match l.result.feasible {
        Some(true) => "feasible",
        Some(false) => "infeasible",
        None => "undecided",
    };
    let mut params: Vec<String> = ["h", "phi2d", "tau_d", "mu1", "mu2"]
        .iter()
        .filter_map(|k| l.result.params.get(*k).map(|v| format!("{k} = {v:.6e}")))
        .collect();
    if params.is_empty() {
        params.push("no parameter".into());
    }
    format!(
        "{} ({}): studio {verdict}, margin {:.6e}; {}; {} LMIs, {} matrix and {} scalar variables",
        l.key,
        l.path,
        l.result.margin,
        params.join(", "),
        l.problem.lmis.len(),
        l.problem.mat_vars.len(),
        l.problem.scalar_vars.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_back_exactly() {
        for v in [0.1, -3.25e-7, 1e300, 5e-324, 123456.789, 1.0 / 3.0] {
            assert_eq!(num(v).parse::<f64>().unwrap(), v);
        }
    }

    #[test]
    fn file_names_are_identifiers_for_matlab() {
        assert_eq!(Format::Yalmip.file_name(Some("matched example-1")), "matched_example_1_lmis.m");
        assert_eq!(Format::Yalmip.file_name(Some("3rd")), "design_3rd_lmis.m");
        assert_eq!(Format::Yalmip.file_name(Some("")), "design_lmis.m");
        assert_eq!(Format::Yalmip.file_name(Some("Trade-off: 4 states, ‖F‖")), "Trade_off_4_states_F_lmis.m");
        assert_eq!(Format::Cvxpy.file_name(Some(&"x".repeat(99))), format!("{}_lmis.py", "x".repeat(40)));
        assert_eq!(Format::Cvxpy.file_name(Some("matched example-1")), "matched_example-1_lmis.py");
        assert_eq!(Format::Cvxpy.file_name(None), "design_lmis.py");
    }
}
