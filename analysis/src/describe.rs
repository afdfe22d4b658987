//! Mean and sample standard deviation: the paper's "mean ± s.d. across seeds".

use serde::Serialize;

use crate::error::{AnalysisError, Result};

/// Mean and sample standard deviation (n − 1) of a set of values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanSd {
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (ddof = 1); 0 for a single value.
    pub sd: f64,
}

/// The arithmetic mean; an error for no values or a non-finite one.
pub fn mean(xs: &[f64]) -> Result<f64> {
    check(xs, 1)?;
    Ok(xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Sample standard deviation (ddof = 1), as numpy's `std(ddof=1)`.
pub fn sd(xs: &[f64]) -> Result<f64> {
    let m = mean(xs)?;
    if xs.len() < 2 {
        return Ok(0.0);
    }
    let ss: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    Ok((ss / (xs.len() - 1) as f64).sqrt())
}

/// Mean ± s.d.
pub fn mean_sd(xs: &[f64]) -> Result<MeanSd> {
    Ok(MeanSd {
        mean: mean(xs)?,
        sd: sd(xs)?,
    })
}

/// Percentage change of `new` relative to `base`: 100 (new − base) / base.
pub fn percent_change(base: f64, new: f64) -> Result<f64> {
    if base == 0.0 || !base.is_finite() || !new.is_finite() {
        return Err(AnalysisError::invalid(
            "percent change",
            format!("needs a finite non-zero base, got {base}"),
        ));
    }
    Ok(100.0 * (new - base) / base)
}

pub(crate) fn check(xs: &[f64], min: usize) -> Result<()> {
    if xs.len() < min {
        return Err(AnalysisError::invalid(
            "values",
            format!("need at least {min}, got {}", xs.len()),
        ));
    }
    if let Some(x) = xs.iter().find(|x| !x.is_finite()) {
        return Err(AnalysisError::invalid(
            "values",
            format!("{x} is not a finite number"),
        ));
    }
    Ok(())
}
