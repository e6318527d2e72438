//! The design's domain parameters (SPEC §1, §4, §5): the paper's free constants, the choice
//! of case and the gain rule. They are what [`crate::gains`], [`crate::design`] and
//! [`crate::sim`] compute with; [`crate::request`] only reads them from JSON (they
//! deserialise directly: every member has a documented default) and checks them once,
//! through [`Constants::validate`].

use serde::{Deserialize, Serialize};

/// A constant outside the range the method needs: which one (its JSON path) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ParamError {
    /// JSON path, e.g. `constants.beta`.
    pub field: &'static str,
    /// The value, the range, and the reason for it.
    pub message: String,
}

/// The paper's free constants (SPEC §4, §5), with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Constants {
    /// α > 0, reaching rate of (11): σᵀσ' ≤ −α‖σ‖. Default 0.5.
    pub alpha: f64,
    /// β (β1 of Lemma 4 / β2 of Lemma 5) > 1: ‖e_d‖ ≤ β‖e‖ (also ‖z_d‖ ≤ β2‖z‖ in (27)). Default 1.2.
    pub beta: f64,
    /// ε (ε1 of (23) / ε2 of (33)) > 1: ‖z_d‖ ≤ ε‖z‖. Default 1.5.
    pub epsilon: f64,
    /// μ1 > 1 of (43). Default 1.1.
    pub mu1: f64,
    /// μ2 > 1 of (44). Default 1.1.
    pub mu2: f64,
    /// γ > 0: the bound ‖z(t)‖ ≤ γ used in (27). Default 10.
    pub gamma: f64,
    /// e0 ≥ 0: the bound on ‖e(0)‖, giving η(0) = k·e0. Default 1.
    pub e0: f64,
    /// Gain margin > 0: gain = bound × (1 + margin). Default 0.2.
    pub margin: f64,
}

impl Default for Constants {
    fn default() -> Self {
        Self { alpha: 0.5, beta: 1.2, epsilon: 1.5, mu1: 1.1, mu2: 1.1, gamma: 10.0, e0: 1.0, margin: 0.2 }
    }
}

/// Case 1 (matched), Case 2 (mismatched), or decided from the matching condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseChoice {
    /// Decide by range(D) ⊆ range(B) and range(Dd) ⊆ range(B) (SPEC §1).
    #[default]
    Auto,
    /// Force Case 1 (refused if the uncertainty is not matched).
    Matched,
    /// Force Case 2 (always allowed: it is the more conservative design).
    Mismatched,
}

/// Which gain bound to use in Case 2 (SPEC §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainRule {
    /// The larger of the bound the proof (36) needs and the printed (33).
    #[default]
    Derived,
    /// The printed (33) literally.
    Paper,
}

impl Constants {
    /// Check the ranges SPEC §4/§5 require.
    pub fn validate(&self) -> Result<(), ParamError> {
        let checks: [(&str, f64, f64, bool, &str); 8] = [
            ("constants.alpha", self.alpha, 1e-12, true, "α must be ≥ 1e-12"),
            ("constants.beta", self.beta, 1.0, true, "β must be ≥ 1 (the paper takes β > 1)"),
            ("constants.epsilon", self.epsilon, 1.0, true, "ε must be ≥ 1"),
            ("constants.mu1", self.mu1, 1.0, false, "μ1 must be > 1 (paper, (43))"),
            ("constants.mu2", self.mu2, 1.0, false, "μ2 must be > 1 (paper, (44))"),
            ("constants.gamma", self.gamma, 0.0, false, "γ must be > 0"),
            ("constants.e0", self.e0, 0.0, true, "e0 must be ≥ 0"),
            ("constants.margin", self.margin, 0.0, false, "the gain margin must be > 0"),
        ];
        for (field, v, lo, inclusive, hint) in checks {
            let ok = v <= crate::plant::ENTRY_LIMIT && if inclusive { v >= lo } else { v > lo };
            if !ok {
                return Err(ParamError { field, message: format!("{v} is out of range: {hint} (and at most 1e12)") });
            }
        }
        Ok(())
    }
}
