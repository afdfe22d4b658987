//! Speed-matched comparison (Sec. IV-D): episodes are binned by realised
//! mean speed over the range common to every compared condition; each
//! condition's metric is averaged within bins, then across bins with equal
//! weight, per seed; conditions are reported as mean ± s.d. across seeds.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::describe::{MeanSd, mean_sd};
use crate::error::{AnalysisError, Result};

/// One episode: its condition, seed, realised speed and metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Condition name.
    pub condition: String,
    /// Seed of the policy.
    pub seed: u64,
    /// Realised mean speed d / (T Δt) [m/s].
    pub speed: f64,
    /// The metric (e.g. CoT).
    pub value: f64,
}

/// The comparison's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SpeedMatched {
    /// The common realised-speed range [lo, hi].
    pub range: [f64; 2],
    /// Bin width.
    pub bin_width: f64,
    /// Bins used (non-empty for every condition and seed).
    pub bins: usize,
    /// Per condition: mean ± s.d. across seeds of the per-seed speed-matched means.
    pub conditions: BTreeMap<String, MeanSd>,
    /// Per condition and seed: the speed-matched mean.
    pub per_seed: BTreeMap<String, BTreeMap<u64, f64>>,
}

/// Speed-matches `episodes` with bins of `bin_width` m/s starting at the
/// common range's lower end. Optionally the range is given (the paper's
/// 0.50–1.40 m/s); it is then intersected with the common range.
pub fn compare(
    episodes: &[Episode],
    bin_width: f64,
    range: Option<[f64; 2]>,
) -> Result<SpeedMatched> {
    if !(bin_width > 0.0 && bin_width.is_finite()) {
        return Err(AnalysisError::invalid(
            "bin width",
            format!("must be positive, got {bin_width}"),
        ));
    }
    if let Some(e) = episodes
        .iter()
        .find(|e| !(e.speed.is_finite() && e.value.is_finite()))
    {
        return Err(AnalysisError::invalid(
            "episodes",
            format!(
                "condition {} seed {}: speed and value must be finite",
                e.condition, e.seed
            ),
        ));
    }
    // The realised-speed range of each condition, then their intersection.
    let mut span: BTreeMap<&str, (f64, f64)> = BTreeMap::new();
    for e in episodes {
        let s = span
            .entry(&e.condition)
            .or_insert((f64::INFINITY, f64::NEG_INFINITY));
        s.0 = s.0.min(e.speed);
        s.1 = s.1.max(e.speed);
    }
    if span.is_empty() {
        return Err(AnalysisError::invalid("episodes", "none given"));
    }
    let mut lo = span.values().map(|s| s.0).fold(f64::NEG_INFINITY, f64::max);
    let mut hi = span.values().map(|s| s.1).fold(f64::INFINITY, f64::min);
    if let Some([a, b]) = range {
        lo = lo.max(a);
        hi = hi.min(b);
    }
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return Err(AnalysisError::invalid(
            "speed range",
            format!("the conditions share no realised-speed range (common [{lo:.3}, {hi:.3}])"),
        ));
    }
    // A range that is a whole number of bins wide up to rounding gets exactly that many.
    let nbins = ((hi - lo) / bin_width - 1e-9).ceil().max(1.0) as usize;
    let bin_of = |v: f64| -> Option<usize> {
        if v < lo || v > hi {
            return None;
        }
        Some((((v - lo) / bin_width) as usize).min(nbins - 1))
    };
    // (condition, seed) → per-bin (sum, count).
    let mut cells: BTreeMap<(String, u64), Vec<(f64, usize)>> = BTreeMap::new();
    for e in episodes {
        let c = cells
            .entry((e.condition.clone(), e.seed))
            .or_insert_with(|| vec![(0.0, 0); nbins]);
        if let Some(b) = bin_of(e.speed) {
            c[b].0 += e.value;
            c[b].1 += 1;
        }
    }
    // Only bins that every (condition, seed) populates are compared, so each
    // condition is averaged over the same speeds.
    let used: Vec<usize> = (0..nbins)
        .filter(|b| cells.values().all(|c| c[*b].1 > 0))
        .collect();
    if used.is_empty() {
        // A run with no episode anywhere in the range (a policy that stands or
        // falls) empties every bin by itself: wider bins cannot help, and the
        // message names it rather than suggesting they would.
        let outside: Vec<String> = cells
            .iter()
            .filter(|(_, c)| c.iter().all(|b| b.1 == 0))
            .map(|((cond, seed), _)| format!("{cond} seed {seed}"))
            .collect();
        let problem = if outside.is_empty() {
            // Every run has episodes in the range, in different bins: name the
            // runs that populate the fewest, the likeliest to be the odd ones.
            let mut sparse: Vec<(usize, String)> = cells
                .iter()
                .map(|((cond, seed), c)| {
                    let n = c.iter().filter(|b| b.1 > 0).count();
                    (n, format!("{cond} seed {seed} ({n} of {nbins})"))
                })
                .collect();
            sparse.sort();
            let fewest: Vec<String> = sparse.into_iter().take(3).map(|(_, s)| s).collect();
            format!(
                "no {bin_width} m/s bin in [{lo:.3}, {hi:.3}] has episodes of every condition \
                 and seed (fewest bins populated: {}); widen the bins, or leave out runs that \
                 rarely walk in this range",
                fewest.join(", ")
            )
        } else {
            format!(
                "{} {} no episode in the common realised-speed range [{lo:.3}, {hi:.3}] m/s, \
                 so no bin has episodes of every condition and seed; leave {} out",
                outside.join(", "),
                if outside.len() == 1 { "has" } else { "have" },
                if outside.len() == 1 { "it" } else { "them" },
            )
        };
        return Err(AnalysisError::invalid("bins", problem));
    }
    let mut per_seed: BTreeMap<String, BTreeMap<u64, f64>> = BTreeMap::new();
    for ((cond, seed), c) in &cells {
        let m = used.iter().map(|b| c[*b].0 / c[*b].1 as f64).sum::<f64>() / used.len() as f64;
        per_seed.entry(cond.clone()).or_default().insert(*seed, m);
    }
    let mut conditions = BTreeMap::new();
    for (cond, seeds) in &per_seed {
        let v: Vec<f64> = seeds.values().copied().collect();
        conditions.insert(cond.clone(), mean_sd(&v)?);
    }
    Ok(SpeedMatched {
        range: [lo, hi],
        bin_width,
        bins: used.len(),
        conditions,
        per_seed,
    })
}
