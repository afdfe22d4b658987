//! A condition against a baseline, paired over the replicates both have:
//! the step every comparison table takes (Sec. IV-D: seeds are the unit of
//! replication, contrasts are paired over seeds).

use std::collections::BTreeMap;

use crate::describe::{mean, percent_change};
use crate::ttest::{self, Alternative, TTest};

/// A condition's values against a baseline's, paired by key.
#[derive(Clone, Debug, PartialEq)]
pub struct PairedContrast {
    /// The condition's values of the keys both have, in key order.
    pub condition: Vec<f64>,
    /// The baseline's values of the same keys.
    pub baseline: Vec<f64>,
    /// 100 (mean(baseline) − mean(condition)) / mean(baseline): positive
    /// when the condition is lower (a CoT reduction); None without pairs.
    pub reduction_pct: Option<f64>,
    /// The paired t-test of condition against baseline under
    /// `alternative` (95 % interval); None with fewer than two pairs or no
    /// spread.
    pub test: Option<TTest>,
}

/// Pairs `condition` with `baseline` over the keys both have (seeds), and
/// gives the reduction of the means and the paired t-test.
pub fn paired_contrast<K: Ord>(
    baseline: &BTreeMap<K, f64>,
    condition: &BTreeMap<K, f64>,
    alternative: Alternative,
) -> PairedContrast {
    let (condition, baseline): (Vec<f64>, Vec<f64>) = condition
        .iter()
        .filter_map(|(k, c)| baseline.get(k).map(|b| (*c, *b)))
        .unzip();
    let reduction_pct = match (mean(&baseline), mean(&condition)) {
        (Ok(b), Ok(c)) => percent_change(b, c).ok().map(|p| -p),
        _ => None,
    };
    let test = ttest::paired(&condition, &baseline, alternative, 0.95).ok();
    PairedContrast {
        condition,
        baseline,
        reduction_pct,
        test,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_only_the_shared_keys_in_key_order() {
        let base = BTreeMap::from([(1u64, 1.0), (2, 2.0), (3, 4.0)]);
        let cond = BTreeMap::from([(3u64, 3.0), (2, 1.5), (9, 100.0)]);
        let c = paired_contrast(&base, &cond, Alternative::Less);
        assert_eq!(c.condition, vec![1.5, 3.0]);
        assert_eq!(c.baseline, vec![2.0, 4.0]);
        // Means 3.0 against 2.25: a 25 % reduction.
        assert!((c.reduction_pct.unwrap() - 25.0).abs() < 1e-12);
        let t = c.test.unwrap();
        let direct = ttest::paired(&[1.5, 3.0], &[2.0, 4.0], Alternative::Less, 0.95).unwrap();
        assert_eq!(t.p, direct.p);
    }

    #[test]
    fn no_shared_keys_give_no_reduction_and_no_test() {
        let base = BTreeMap::from([(1u64, 1.0)]);
        let cond = BTreeMap::from([(2u64, 1.0)]);
        let c = paired_contrast(&base, &cond, Alternative::TwoSided);
        assert!(c.condition.is_empty() && c.reduction_pct.is_none() && c.test.is_none());
    }
}
