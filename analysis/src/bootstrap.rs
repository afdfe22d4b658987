//! Bootstrap confidence intervals of a mean over episodes: percentile,
//! basic and BCa, as `scipy.stats.bootstrap` defines them; seeded, with a
//! configurable number of resamples; paired resampling for differences.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, Normal};

use crate::describe::{check, mean};
use crate::error::{AnalysisError, Result};

/// Interval construction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Quantiles of the bootstrap distribution.
    Percentile,
    /// The percentile interval reflected about the estimate.
    Basic,
    /// Bias-corrected and accelerated (Efron), acceleration from the jackknife.
    Bca,
}

impl std::str::FromStr for Method {
    type Err = AnalysisError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "percentile" => Ok(Method::Percentile),
            "basic" => Ok(Method::Basic),
            "bca" => Ok(Method::Bca),
            other => Err(AnalysisError::invalid(
                "method",
                format!("`{other}` is not percentile, basic or bca"),
            )),
        }
    }
}

/// Settings of a bootstrap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Interval construction.
    pub method: Method,
    /// Number of resamples B.
    pub resamples: usize,
    /// Confidence level (e.g. 0.95).
    pub confidence: f64,
    /// Seed of the resampling.
    pub seed: u64,
}

/// A bootstrap interval for the mean.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// The sample mean.
    pub estimate: f64,
    /// Lower end.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

/// numpy's default (linear) percentile of sorted values, q in [0, 1].
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Bootstrap interval of the mean of `x`.
pub fn mean_interval(x: &[f64], s: &Settings) -> Result<Interval> {
    check(x, 2)?;
    if s.resamples < 2 {
        return Err(AnalysisError::invalid("resamples", "must be at least 2"));
    }
    if !(s.confidence > 0.0 && s.confidence < 1.0) {
        return Err(AnalysisError::invalid(
            "confidence",
            format!("must be in (0, 1), got {}", s.confidence),
        ));
    }
    let n = x.len();
    let estimate = mean(x)?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut stats: Vec<f64> = (0..s.resamples)
        .map(|_| (0..n).map(|_| x[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    stats.sort_by(f64::total_cmp);
    let alpha = (1.0 - s.confidence) / 2.0;
    let (low, high) = match s.method {
        Method::Percentile => (quantile(&stats, alpha), quantile(&stats, 1.0 - alpha)),
        Method::Basic => (
            2.0 * estimate - quantile(&stats, 1.0 - alpha),
            2.0 * estimate - quantile(&stats, alpha),
        ),
        Method::Bca => {
            let normal = Normal::standard();
            // Bias correction: the share of resamples below the estimate
            // (ties counted half, as scipy).
            let below = stats.iter().filter(|v| **v < estimate).count() as f64;
            let at_or_below = stats.iter().filter(|v| **v <= estimate).count() as f64;
            let share = (below + at_or_below) / (2.0 * s.resamples as f64);
            let z0 = normal.inverse_cdf(share);
            // Acceleration from the jackknife means.
            let total: f64 = x.iter().sum();
            let jack: Vec<f64> = x.iter().map(|v| (total - v) / (n - 1) as f64).collect();
            let jm = jack.iter().sum::<f64>() / n as f64;
            let num: f64 = jack.iter().map(|j| (jm - j).powi(3)).sum();
            let den = 6.0 * jack.iter().map(|j| (jm - j).powi(2)).sum::<f64>().powf(1.5);
            let a = if den > 0.0 { num / den } else { 0.0 };
            let adjust = |z: f64| {
                let t = z0 + z;
                normal.cdf(z0 + t / (1.0 - a * t))
            };
            let za = normal.inverse_cdf(alpha);
            if !z0.is_finite() {
                return Err(AnalysisError::invalid(
                    "values",
                    "every resample lies on one side of the estimate: BCa is undefined",
                ));
            }
            (quantile(&stats, adjust(za)), quantile(&stats, adjust(-za)))
        }
    };
    Ok(Interval {
        estimate,
        low,
        high,
    })
}

/// Paired bootstrap of mean(a − b): episodes resampled jointly (index i
/// takes a[i] and b[i] together), which is the bootstrap of the differences.
pub fn paired_difference(a: &[f64], b: &[f64], s: &Settings) -> Result<Interval> {
    if a.len() != b.len() {
        return Err(AnalysisError::invalid(
            "pairs",
            format!("a has {} values and b {}", a.len(), b.len()),
        ));
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    mean_interval(&d, s)
}
