//! When sustained stepping emerges during training (Sec. V-A, App. D):
//! per-update step statistics are smoothed with a trailing moving average
//! (500 updates in the paper), and a criterion is met at the first update
//! whose smoothed value exceeds its threshold. Conditions are compared by
//! paired crossing-update ratios over seeds.

use serde::Serialize;

use crate::describe::{MeanSd, mean_sd};
use crate::error::{AnalysisError, Result};
use crate::ttest::{self, Alternative, TTest};

/// The paper's emergence criteria: (statistic, threshold, name).
pub const CRITERIA: [(Statistic, f64, &str); 3] = [
    (Statistic::FractionFiveSteps, 0.99, "fraction_ge5_gt_0.99"),
    (Statistic::StepEvents, 25.0, "step_events_gt_25"),
    (Statistic::StepEvents, 50.0, "step_events_gt_50"),
];

/// The logged statistic a criterion reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Statistic {
    /// Mean step events per finished episode.
    StepEvents,
    /// Fraction of finished episodes with at least five step events.
    FractionFiveSteps,
}

/// The paper's smoothing window scaled to a run of `updates` updates: 500
/// of 15,000 updates, the same fraction of training (at least 1).
pub fn scaled_window(updates: u64) -> usize {
    ((500.0 * updates as f64 / 15_000.0).round() as usize).max(1)
}

/// Trailing moving average over the last `window` updates; updates with no
/// value (no episode finished) are skipped, and the average is None until
/// the window holds a value.
pub fn moving_average(values: &[Option<f64>], window: usize) -> Result<Vec<Option<f64>>> {
    if window == 0 {
        return Err(AnalysisError::invalid(
            "window",
            "must be at least 1 update",
        ));
    }
    let mut out = Vec::with_capacity(values.len());
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..values.len() {
        if let Some(v) = values[i] {
            sum += v;
            n += 1;
        }
        if i >= window
            && let Some(old) = values[i - window]
        {
            sum -= old;
            n -= 1;
        }
        out.push((n > 0).then(|| sum / n as f64));
    }
    Ok(out)
}

/// The first update whose smoothed value exceeds `threshold`.
pub fn first_crossing(updates: &[u64], smoothed: &[Option<f64>], threshold: f64) -> Option<u64> {
    updates
        .iter()
        .zip(smoothed)
        .find(|(_, v)| v.is_some_and(|v| v > threshold))
        .map(|(u, _)| *u)
}

/// One run's logged step statistics, in update order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Curve {
    /// Update indices.
    pub updates: Vec<u64>,
    /// Mean step events per finished episode, per update.
    pub step_events: Vec<Option<f64>>,
    /// Fraction of finished episodes with ≥ 5 step events, per update.
    pub fraction_five_steps: Vec<Option<f64>>,
}

impl Curve {
    /// The crossing update of each of [`CRITERIA`], smoothing over `window`.
    pub fn crossings(&self, window: usize) -> Result<[Option<u64>; 3]> {
        let steps = moving_average(&self.step_events, window)?;
        let frac = moving_average(&self.fraction_five_steps, window)?;
        let mut out = [None; 3];
        for (slot, (stat, threshold, _)) in out.iter_mut().zip(CRITERIA) {
            let s = match stat {
                Statistic::StepEvents => &steps,
                Statistic::FractionFiveSteps => &frac,
            };
            *slot = first_crossing(&self.updates, s, threshold);
        }
        Ok(out)
    }
}

/// A paired comparison of crossing updates over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CrossingRatio {
    /// Seeds where both conditions crossed.
    pub pairs: usize,
    /// baseline / condition per seed, mean ± s.d.: > 1 means the condition
    /// crosses earlier ("2.7 times earlier").
    pub ratio: MeanSd,
    /// Paired t-test of condition − baseline crossing updates (two-sided).
    pub test: Option<TTest>,
}

/// Compares crossing updates paired by seed: `baseline[i]` and
/// `condition[i]` belong to the same seed; seeds where either never
/// crossed are left out.
pub fn crossing_ratio(
    baseline: &[Option<u64>],
    condition: &[Option<u64>],
) -> Result<CrossingRatio> {
    if baseline.len() != condition.len() {
        return Err(AnalysisError::invalid(
            "pairs",
            format!(
                "{} baseline seeds and {} condition seeds",
                baseline.len(),
                condition.len()
            ),
        ));
    }
    let pairs: Vec<(f64, f64)> = baseline
        .iter()
        .zip(condition)
        .filter_map(|(b, c)| Some((((*b)?) as f64, ((*c)?) as f64)))
        .filter(|(_, c)| *c > 0.0)
        .collect();
    if pairs.is_empty() {
        return Err(AnalysisError::invalid(
            "pairs",
            "no seed where both conditions crossed",
        ));
    }
    let ratios: Vec<f64> = pairs.iter().map(|(b, c)| b / c).collect();
    let (b, c): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    let test = (pairs.len() >= 2)
        .then(|| ttest::paired(&c, &b, Alternative::TwoSided, 0.95).ok())
        .flatten();
    Ok(CrossingRatio {
        pairs: pairs.len(),
        ratio: mean_sd(&ratios)?,
        test,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trailing_average_skips_gaps_and_forgets_old_values() {
        let v = [Some(1.0), None, Some(3.0), Some(5.0)];
        let m = moving_average(&v, 2).unwrap();
        // windows: [1], [1, _], [_, 3], [3, 5]
        assert_eq!(m, vec![Some(1.0), Some(1.0), Some(3.0), Some(4.0)]);
        assert_eq!(moving_average(&[None, None], 3).unwrap(), vec![None, None]);
        assert!(moving_average(&v, 0).is_err());
    }

    #[test]
    fn a_criterion_is_met_when_the_smoothed_value_first_exceeds_it() {
        let updates = [1, 2, 3, 4, 5];
        let s = [Some(0.5), Some(0.99), Some(0.995), Some(0.9), Some(1.0)];
        // "exceeds": 0.99 itself does not count.
        assert_eq!(first_crossing(&updates, &s, 0.99), Some(3));
        assert_eq!(first_crossing(&updates, &s, 1.0), None);
    }

    #[test]
    fn the_window_is_the_papers_fraction_of_training() {
        assert_eq!(scaled_window(15_000), 500);
        assert_eq!(scaled_window(1_500), 50);
        assert_eq!(scaled_window(3), 1);
    }

    #[test]
    fn crossings_read_each_criterion_from_its_statistic() {
        let c = Curve {
            updates: vec![1, 2, 3, 4],
            step_events: vec![Some(10.0), Some(30.0), Some(60.0), Some(60.0)],
            fraction_five_steps: vec![Some(0.5), Some(1.0), Some(1.0), Some(1.0)],
        };
        assert_eq!(c.crossings(1).unwrap(), [Some(2), Some(2), Some(3)]);
        // Smoothing over two updates delays each crossing.
        assert_eq!(c.crossings(2).unwrap(), [Some(3), Some(3), Some(4)]);
    }

    #[test]
    fn ratios_pair_seeds_and_skip_the_ones_that_never_crossed() {
        let base = [Some(6800), Some(7100), None, Some(7000)];
        let cond = [Some(1700), Some(2600), Some(2000), Some(2000)];
        let r = crossing_ratio(&base, &cond).unwrap();
        assert_eq!(r.pairs, 3);
        let want = (6800.0 / 1700.0 + 7100.0 / 2600.0 + 7000.0 / 2000.0) / 3.0;
        assert!((r.ratio.mean - want).abs() < 1e-12);
        let t = r.test.unwrap();
        assert!(t.mean_diff < 0.0 && t.p < 0.01, "{t:?}");
        assert!(crossing_ratio(&[None], &[Some(1)]).is_err());
    }
}
