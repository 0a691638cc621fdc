//! One error type for the core. Every fallible entry point returns it; the bindings map each
//! kind onto the matching `givnav.GivnavError` subclass, so nothing panics across pyo3.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// Input arrays with the wrong shape, non-finite values or times that go backwards.
    #[error("{0}")]
    Data(String),
    /// Configuration values that cannot be right (negative noise, fading factor out of range).
    #[error("{0}")]
    Config(String),
    /// A numerical failure the caller should see (singular system, divergence).
    #[error("{0}")]
    Numerical(String),
}

pub type CoreResult<T> = Result<T, CoreError>;

impl CoreError {
    /// The same error with `prefix` before its message (e.g. which run of many failed).
    pub fn prefixed(self, prefix: &str) -> CoreError {
        match self {
            CoreError::Data(m) => CoreError::Data(format!("{prefix}{m}")),
            CoreError::Config(m) => CoreError::Config(format!("{prefix}{m}")),
            CoreError::Numerical(m) => CoreError::Numerical(format!("{prefix}{m}")),
        }
    }
}

pub fn data_err<T>(msg: impl Into<String>) -> CoreResult<T> {
    Err(CoreError::Data(msg.into()))
}

pub fn config_err<T>(msg: impl Into<String>) -> CoreResult<T> {
    Err(CoreError::Config(msg.into()))
}

/// Checks that every value of a slice is finite, naming the array and the first bad row.
pub fn ensure_finite(name: &str, values: &[f64], row_len: usize) -> CoreResult<()> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        let row = i.checked_div(row_len).unwrap_or(i);
        return data_err(format!("{name}: non-finite value {} at row {row}", values[i]));
    }
    Ok(())
}

/// Checks that times increase strictly, naming the first offending row.
pub fn ensure_increasing(name: &str, t: &[f64]) -> CoreResult<()> {
    for i in 1..t.len() {
        if !(t[i] > t[i - 1]) {
            return data_err(format!(
                "{name}: times must increase strictly; row {i} has t={} after t={}",
                t[i],
                t[i - 1]
            ));
        }
    }
    Ok(())
}
