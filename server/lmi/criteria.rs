//! Shared input checks for the stability criteria of [`super::observer`],
//! [`super::sliding`] and [`super::delay_dependent`], and for `POST /api/lmi`, which calls
//! them before any criterion runs (one set of rules, one set of messages).
//!
//! Every criterion validates its data before building a model (SPEC §0: shapes and finite
//! entries, the message naming the field, the expected and the actual shape) and returns an
//! `invalid_input` [`super::LmiResult`] instead of panicking.

use nalgebra::DMatrix;

/// Input a criterion cannot use: which member (its name as the request spells it) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct InputError {
    /// The member, e.g. `Ad` or `tau_d`.
    pub field: String,
    /// What is wrong, naming the member, the expected and the actual shape or range.
    pub message: String,
}

impl InputError {
    fn new(field: &str, message: String) -> Self {
        Self { field: field.to_owned(), message }
    }
}

/// The criteria report an input error as the note of an `invalid_input` result.
impl From<InputError> for String {
    fn from(e: InputError) -> String {
        e.message
    }
}

/// `m` is square n×n with n ≥ 1 and finite.
pub fn square(name: &str, m: &DMatrix<f64>) -> Result<usize, InputError> {
    if m.nrows() != m.ncols() {
        return Err(InputError::new(name, format!("{name} must be square, got {}×{}", m.nrows(), m.ncols())));
    }
    if m.nrows() == 0 {
        return Err(InputError::new(name, format!("{name} is empty (0×0): nothing to certify")));
    }
    finite(name, m)?;
    Ok(m.nrows())
}

/// `m` has the given shape and finite entries.
pub fn shaped(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<(), InputError> {
    if m.shape() != (rows, cols) {
        return Err(InputError::new(name, format!("{name} must be {rows}×{cols}, got {}×{}", m.nrows(), m.ncols())));
    }
    finite(name, m)
}

/// Every entry of `m` is finite (the message names the first one that is not).
pub fn finite(name: &str, m: &DMatrix<f64>) -> Result<(), InputError> {
    match m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((k, v)) => {
            let (r, c) = (k % m.nrows() + 1, k / m.nrows() + 1);
            Err(InputError::new(name, format!("{name} has non-finite entries: ({r}, {c}) is {v}")))
        }
    }
}

/// A square pair (X, Xd), both n×n and finite, as x' = X x + Xd x(t − d) needs; n.
pub fn square_pair(names: (&str, &str), x: &DMatrix<f64>, xd: &DMatrix<f64>) -> Result<usize, InputError> {
    let n = square(names.0, x)?;
    shaped(names.1, xd, n, n)?;
    Ok(n)
}

/// τD ∈ [0, 1) (the delay-derivative bound |d'(t)| ≤ τD < 1 of SPEC §0).
pub fn tau(tau_d: f64) -> Result<(), InputError> {
    if tau_d.is_finite() && (0.0..1.0).contains(&tau_d) {
        Ok(())
    } else {
        Err(InputError::new("tau_d", format!("tau_d must be in [0, 1) (|d'(t)| ≤ τD < 1), got {tau_d}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn each_check_names_its_member() {
        let a = dmatrix![1.0, 0.0; 0.0, 1.0];
        assert_eq!(square_pair(("A", "Ad"), &a, &a), Ok(2));
        let e = square_pair(("A", "Ad"), &a, &dmatrix![1.0, 2.0]).unwrap_err();
        assert_eq!((e.field.as_str(), e.message.as_str()), ("Ad", "Ad must be 2×2, got 1×2"));
        let e = square_pair(("J", "Jd"), &dmatrix![1.0, f64::NAN; 0.0, 1.0], &a).unwrap_err();
        assert_eq!((e.field.as_str(), e.message.as_str()), ("J", "J has non-finite entries: (1, 2) is NaN"));
        assert_eq!(square("A", &DMatrix::zeros(0, 0)).unwrap_err().message, "A is empty (0×0): nothing to certify");
        assert_eq!(tau(1.0).unwrap_err().field, "tau_d");
        assert!(tau(0.0).is_ok() && tau(0.99).is_ok() && tau(f64::NAN).is_err());
    }
}
