//! When sustained stepping emerges (Sec. V-C): crossings of the step
//! criteria and their paired ratios.

use crate::results::tables::{Context, ms, number};
use analysis::emergence::{self, CRITERIA, Curve};
use analysis::report::{Cell, Column, Table};
use std::collections::BTreeMap;

/// The emergence tables (their builder tells them apart by name).
pub(crate) fn emergence_table(c: &Context) -> Option<Table> {
    build_emergence(
        c.name,
        c.study,
        c.labels,
        c.inputs.curves,
        c.inputs.tilt_pairs,
    )
}

/// One condition's crossing updates: (id, label, per seed the crossing of
/// each criterion, smoothing window).
pub(crate) type ConditionCrossings = (String, String, BTreeMap<u64, [Option<u64>; 3]>, usize);

/// Per condition, the crossing update of each criterion per seed.
pub(crate) fn crossings_by_condition(
    labels: &[(String, String)],
    curves: &[(String, u64, u64, Curve)],
) -> Vec<ConditionCrossings> {
    labels
        .iter()
        .map(|(id, label)| {
            let mut per_seed = BTreeMap::new();
            let mut window = 1;
            for (_, seed, updates, curve) in curves.iter().filter(|c| &c.0 == id) {
                window = emergence::scaled_window(*updates);
                if let Ok(x) = curve.crossings(window) {
                    per_seed.insert(*seed, x);
                }
            }
            (id.clone(), label.clone(), per_seed, window)
        })
        .collect()
}

/// Rows of paired crossing-update ratios, reference / condition, per
/// criterion, over the seeds both have (the first column names the condition,
/// or the pair).
pub(crate) fn ratio_rows(
    name: &str,
    reference: &BTreeMap<u64, [Option<u64>; 3]>,
    per_seed: &BTreeMap<u64, [Option<u64>; 3]>,
) -> Vec<Vec<Cell>> {
    let seeds: Vec<u64> = per_seed
        .keys()
        .filter(|s| reference.contains_key(s))
        .copied()
        .collect();
    let mut rows = Vec::new();
    for (k, (_, _, key)) in CRITERIA.iter().enumerate() {
        let b: Vec<Option<u64>> = seeds.iter().map(|s| reference[s][k]).collect();
        let c: Vec<Option<u64>> = seeds.iter().map(|s| per_seed[s][k]).collect();
        let Ok(r) = emergence::crossing_ratio(&b, &c) else {
            continue;
        };
        rows.push(vec![
            Cell::Text(name.to_string()),
            Cell::Text((*key).to_string()),
            Cell::Count(r.pairs as i64),
            Cell::MeanSd(r.ratio),
            number(r.test.as_ref().map(|t| t.t)),
            number(r.test.as_ref().map(|t| t.p)),
        ]);
    }
    rows
}

pub(crate) fn build_emergence(
    name: &str,
    study: &str,
    labels: &[(String, String)],
    curves: &[(String, u64, u64, Curve)],
    tilt_pairs: &[(String, String)],
) -> Option<Table> {
    let by_cond = crossings_by_condition(labels, curves);
    let criterion_heads = ["Frac.\\ $\\geq$5 $>$ 0.99", "Steps $>$ 25", "Steps $>$ 50"];
    match name {
        "emergence" => {
            let mut columns = vec![
                Column::new("condition", "Condition", 0),
                Column::new("runs", "Runs", 0),
                Column::new("window", "Window", 0),
            ];
            for ((_, _, key), head) in CRITERIA.iter().zip(criterion_heads) {
                columns.push(Column::mean_sd(&format!("{key}_update"), head, 0));
                columns.push(Column::new(&format!("{key}_reached"), "Reached", 0));
            }
            let rows = by_cond
                .iter()
                .filter(|(_, _, per_seed, _)| !per_seed.is_empty())
                .map(|(_, label, per_seed, window)| {
                    let mut row = vec![
                        Cell::Text(label.clone()),
                        Cell::Count(per_seed.len() as i64),
                        Cell::Count(*window as i64),
                    ];
                    for k in 0..CRITERIA.len() {
                        let reached: Vec<f64> = per_seed
                            .values()
                            .filter_map(|x| x[k].map(|u| u as f64))
                            .collect();
                        row.push(ms(&reached));
                        row.push(Cell::Count(reached.len() as i64));
                    }
                    row
                })
                .collect();
            Some(Table {
                name: format!("{study}_emergence"),
                caption: format!(
                    "{study}: PPO update at which sustained stepping emerges (trailing moving \
                     average over the window, 500 updates of 15,000 scaled to the run's \
                     length; mean ± s.d. over the seeds that reached each criterion)"
                ),
                columns,
                rows,
                ..Default::default()
            })
        }
        "emergence_vs_baseline" => {
            let columns = vec![
                Column::new("condition", "Condition", 0),
                Column::new("criterion", "Criterion", 0),
                Column::new("pairs", "Seeds", 0),
                Column::mean_sd("ratio", "Baseline / condition", 2),
                Column::new("t", "$t$", 2),
                Column::new("p", "$p$", 4),
            ];
            let (base_label, base) = match by_cond.first() {
                Some((_, l, b, _)) => (l.clone(), b.clone()),
                None => (String::new(), BTreeMap::new()),
            };
            let rows = by_cond
                .iter()
                .skip(1)
                .flat_map(|(_, label, per_seed, _)| ratio_rows(label, &base, per_seed))
                .collect();
            Some(Table {
                name: format!("{study}_emergence_vs_baseline"),
                caption: format!(
                    "{study}: crossing-update ratios relative to {base_label} (paired over seeds \
                     that reached the criterion in both; two-sided paired t-test of the \
                     crossing updates)"
                ),
                columns,
                rows,
                ..Default::default()
            })
        }
        "emergence_tilt" => {
            let columns = vec![
                Column::new("pair", "Tilted vs.\\ flat", 0),
                Column::new("criterion", "Criterion", 0),
                Column::new("pairs", "Seeds", 0),
                Column::mean_sd("ratio", "Flat / tilted", 2),
                Column::new("t", "$t$", 2),
                Column::new("p", "$p$", 4),
            ];
            let find = |id: &str| by_cond.iter().find(|c| c.0 == id);
            let rows = tilt_pairs
                .iter()
                .filter_map(|(flat, tilted)| Some((find(flat)?, find(tilted)?)))
                .flat_map(|(f, t)| ratio_rows(&format!("{} vs. {}", t.1, f.1), &f.2, &t.2))
                .collect();
            Some(Table {
                name: format!("{study}_emergence_tilt"),
                caption: format!(
                    "{study}: tilt-isolating emergence comparisons, each pair's conditions \
                     differing in the tilted-gravity field alone (crossing-update ratio flat / \
                     tilted, paired over seeds that reached the criterion in both; two-sided \
                     paired t-test of the crossing updates)"
                ),
                columns,
                rows,
                ..Default::default()
            })
        }
        _ => None,
    }
}
