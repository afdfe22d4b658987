//! Student's t-tests: paired over seeds (as `scipy.stats.ttest_rel`),
//! one-sample (as `scipy.stats.ttest_1samp`) and Welch's for two
//! independent samples of unequal variance (as `scipy.stats.ttest_ind(…,
//! equal_var=False)`: hardware traversals are not paired), with the
//! confidence interval of the mean (difference).

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::describe::{check, mean, sd};
use crate::error::{AnalysisError, Result};

/// The alternative hypothesis about the mean (difference) μ.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alternative {
    /// μ ≠ 0.
    TwoSided,
    /// μ < 0.
    Less,
    /// μ > 0.
    Greater,
}

impl std::str::FromStr for Alternative {
    type Err = AnalysisError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "two-sided" => Ok(Alternative::TwoSided),
            "less" => Ok(Alternative::Less),
            "greater" => Ok(Alternative::Greater),
            other => Err(AnalysisError::invalid(
                "alternative",
                format!("`{other}` is not two-sided, less or greater"),
            )),
        }
    }
}

/// A t-test's result. Interval ends are None where the one-sided interval is unbounded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TTest {
    /// Number of (paired) observations.
    pub n: usize,
    /// Mean (of the differences).
    pub mean_diff: f64,
    /// t statistic.
    pub t: f64,
    /// Degrees of freedom: n − 1, or Welch–Satterthwaite's.
    pub df: f64,
    /// p-value under the chosen alternative.
    pub p: f64,
    /// Lower end of the confidence interval of the mean.
    pub ci_low: Option<f64>,
    /// Upper end.
    pub ci_high: Option<f64>,
}

/// One-sample t-test of H0: mean(x) = 0, with a `confidence` interval of the mean.
pub fn one_sample(x: &[f64], alternative: Alternative, confidence: f64) -> Result<TTest> {
    check(x, 2)?;
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(AnalysisError::invalid(
            "confidence",
            format!("must be in (0, 1), got {confidence}"),
        ));
    }
    let n = x.len();
    let se = sd(x)? / (n as f64).sqrt();
    from_statistic(n, mean(x)?, se, (n - 1) as f64, alternative, confidence)
}

/// The test of a mean (difference) `m` with standard error `se` on `df`
/// degrees of freedom.
fn from_statistic(
    n: usize,
    m: f64,
    se: f64,
    df: f64,
    alternative: Alternative,
    confidence: f64,
) -> Result<TTest> {
    let dist = StudentsT::new(0.0, 1.0, df)
        .map_err(|e| AnalysisError::invalid("degrees of freedom", e.to_string()))?;
    if se == 0.0 {
        return Err(AnalysisError::invalid(
            "values",
            "all differences are equal: the t statistic is undefined",
        ));
    }
    let t = m / se;
    let p = match alternative {
        Alternative::TwoSided => 2.0 * dist.cdf(-t.abs()),
        Alternative::Less => dist.cdf(t),
        Alternative::Greater => dist.sf(t),
    };
    let (lo, hi) = match alternative {
        Alternative::TwoSided => {
            let q = dist.inverse_cdf(0.5 + confidence / 2.0);
            (Some(m - q * se), Some(m + q * se))
        }
        Alternative::Less => (None, Some(m + dist.inverse_cdf(confidence) * se)),
        Alternative::Greater => (Some(m - dist.inverse_cdf(confidence) * se), None),
    };
    Ok(TTest {
        n,
        mean_diff: m,
        t,
        df,
        p,
        ci_low: lo,
        ci_high: hi,
    })
}

/// Welch's t-test of mean(a) − mean(b) = 0 for independent samples of
/// unequal variance, on Welch–Satterthwaite degrees of freedom (`n` is
/// both samples' sizes together).
pub fn welch(a: &[f64], b: &[f64], alternative: Alternative, confidence: f64) -> Result<TTest> {
    check(a, 2)?;
    check(b, 2)?;
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(AnalysisError::invalid(
            "confidence",
            format!("must be in (0, 1), got {confidence}"),
        ));
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (sd(a)?.powi(2) / na, sd(b)?.powi(2) / nb);
    let df = (va + vb).powi(2) / (va.powi(2) / (na - 1.0) + vb.powi(2) / (nb - 1.0));
    from_statistic(
        a.len() + b.len(),
        mean(a)? - mean(b)?,
        (va + vb).sqrt(),
        df,
        alternative,
        confidence,
    )
}

/// Paired t-test of mean(a − b) = 0; `a[i]` pairs with `b[i]` (one seed each).
pub fn paired(a: &[f64], b: &[f64], alternative: Alternative, confidence: f64) -> Result<TTest> {
    if a.len() != b.len() {
        return Err(AnalysisError::invalid(
            "pairs",
            format!("a has {} values and b {}", a.len(), b.len()),
        ));
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    one_sample(&d, alternative, confidence)
}

/// The paper's significance stars: * p < 0.05, ** p < 0.01, *** p < 0.001.
pub fn stars(p: f64) -> &'static str {
    if p < 0.001 {
        "***"
    } else if p < 0.01 {
        "**"
    } else if p < 0.05 {
        "*"
    } else {
        ""
    }
}
