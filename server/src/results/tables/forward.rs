//! The forward study's tables (Sec. V-A, App. D): the summary, CoT against
//! the baseline, speed-matched CoT, Tables appd1 and appd2.

use crate::results::Inputs;
use crate::results::records::{Selection, finite};
use crate::results::reduce::{
    EPISODE_RESAMPLES, SPEED_BIN, SeedMeans, episode_cot, paired_episode_interval,
};
use crate::results::tables::{ms, number};
use analysis::contrast::paired_contrast;
use analysis::describe::percent_change;
use analysis::report::{Cell, Column, RowStyle, SdLayout, Table};
use analysis::speed;
use analysis::ttest::{self, Alternative};
use std::collections::BTreeMap;

/// The summary table: per condition and commanded speed, the across-seed
/// mean ± s.d. of survival, tracking error, realised speed, CoT and its
/// split, gait symmetry and the positive-work ratio.
pub(crate) fn summary(
    study: &str,
    labels: &[(String, String)],
    groups: &BTreeMap<(String, i64), SeedMeans>,
    speeds: &[i64],
) -> Option<Table> {
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::new("speed", "$v^*$ [m/s]", 1).grouping(),
        Column::new("seeds", "Seeds", 0),
        Column::mean_sd("survival", "Survival", 2).higher_is_better(),
        Column::mean_sd("tracking_error", "$|v-v^*|$ [m/s]", 3).lower_is_better(),
        Column::mean_sd("mean_speed", "$\\bar v$ [m/s]", 3),
        Column::mean_sd("cot", "CoT", 3).lower_is_better(),
        Column::mean_sd("cot_pos", "CoT$^+$", 3).lower_is_better(),
        Column::mean_sd("cot_neg", "CoT$^-$", 3).lower_is_better(),
        Column::mean_sd("gait_symmetry", "Symmetry", 2).higher_is_better(),
        Column::mean_sd("positive_work_ratio", "$W^+/(W^+{+}W^-)$", 3),
    ];
    let mut rows = Vec::new();
    for (id, label) in labels {
        for &s in speeds {
            let Some(g) = groups.get(&(id.clone(), s)) else {
                continue;
            };
            let cot: Vec<f64> = g.cot.values().copied().collect();
            rows.push(vec![
                Cell::Text(label.clone()),
                Cell::Number(s as f64 / 1000.0),
                Cell::Count(g.survival.len() as i64),
                ms(&g.survival),
                ms(&g.tracking),
                ms(&g.speed),
                ms(&cot),
                ms(&g.cot_pos),
                ms(&g.cot_neg),
                ms(&g.symmetry),
                ms(&g.positive_ratio),
            ]);
        }
    }
    Some(Table {
        name: format!("{study}_summary"),
        caption: format!(
            "{study}: evaluation under nominal dynamics at fixed commanded speeds \
             (mean ± s.d. across seeds; CoT over episodes of at least 0.5 m)"
        ),
        columns,
        rows,
        ..Default::default()
    })
}

/// CoT speed-matched over the realised-speed range common to all conditions
/// (Sec. IV-D).
pub(crate) fn speed_matched(
    study: &str,
    labels: &[(String, String)],
    inputs: &Inputs,
) -> Option<Table> {
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::new("seeds", "Seeds", 0),
        Column::new("speed_low", "From [m/s]", 2),
        Column::new("speed_high", "To [m/s]", 2),
        Column::new("bins", "Bins", 0),
        Column::mean_sd("cot", "CoT (speed-matched)", 3).lower_is_better(),
    ];
    // Realised speeds of the fixed-speed episodes cluster per seed
    // near each command, so few bins hold every seed of every
    // condition; the forward-only protocol spreads its commands over
    // 0.4–1.6 m/s and is binned instead wherever the study has it.
    let selection = if Selection::ForwardPhase.of(inputs.episodes).next().is_some() {
        Selection::ForwardPhase
    } else {
        Selection::FixedSpeed
    };
    let eps: Vec<speed::Episode> = selection
        .of(inputs.episodes)
        .filter_map(|e| {
            Some(speed::Episode {
                condition: e.condition.clone(),
                seed: e.seed,
                speed: finite(Some(e.row.record.summary.mean_speed))?,
                value: finite(e.row.record.metrics.cot)?,
            })
        })
        .collect();
    let (rows, note) = match speed::compare(&eps, SPEED_BIN, None) {
        Ok(m) => (
            labels
                .iter()
                .filter_map(|(id, label)| {
                    let c = m.conditions.get(id)?;
                    Some(vec![
                        Cell::Text(label.clone()),
                        Cell::Count(m.per_seed.get(id).map_or(0, |s| s.len()) as i64),
                        Cell::Number(m.range[0]),
                        Cell::Number(m.range[1]),
                        Cell::Count(m.bins as i64),
                        Cell::MeanSd(*c),
                    ])
                })
                .collect(),
            String::new(),
        ),
        Err(e) => (Vec::new(), format!(" No comparison: {e}.")),
    };
    Some(Table {
        name: format!("{study}_speed_matched"),
        caption: format!(
            "{study}: speed-matched CoT of the {} ({SPEED_BIN} m/s bins by realised \
             speed d/(TΔt) over the range common to all conditions; bins populated by \
             every condition and seed){note}",
            selection.describe()
        ),
        columns,
        rows,
        ..Default::default()
    })
}

/// Each condition against the first at each commanded speed: reduction,
/// paired t-test over seeds, and a BCa bootstrap interval over paired
/// episodes.
pub(crate) fn cot_vs_baseline(
    study: &str,
    labels: &[(String, String)],
    groups: &BTreeMap<(String, i64), SeedMeans>,
    speeds: &[i64],
    inputs: &Inputs,
) -> Option<Table> {
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::new("speed", "$v^*$ [m/s]", 1).grouping(),
        Column::new("pairs", "Seeds", 0),
        Column::mean_sd("baseline_cot", "CoT (baseline)", 3),
        Column::mean_sd("cot", "CoT", 3).lower_is_better(),
        Column::new("reduction_pct", "Reduction [\\%]", 1).higher_is_better(),
        Column::new("t", "$t$", 2),
        Column::new("p", "$p$", 4),
        Column::new("significance", "", 0),
        Column::new("diff_ci_low", "$\\Delta$ CI low", 4),
        Column::new("diff_ci_high", "$\\Delta$ CI high", 4),
    ];
    let per_episode = episode_cot(inputs.episodes);
    let mut rows = Vec::new();
    let Some((base_id, base_label)) = labels.first() else {
        return Some(Table {
            name: format!("{study}_cot_vs_baseline"),
            caption: String::new(),
            columns,
            rows,
            ..Default::default()
        });
    };
    for (id, label) in labels.iter().skip(1) {
        for &s in speeds {
            let (Some(b), Some(c)) = (
                groups.get(&(base_id.clone(), s)),
                groups.get(&(id.clone(), s)),
            ) else {
                continue;
            };
            // Paired over the seeds both conditions have; one-sided: does
            // the condition lower CoT (Sec. V-A)?
            let contrast = paired_contrast(&b.cot, &c.cot, Alternative::Less);
            let (cv, bv, test) = (&contrast.condition, &contrast.baseline, &contrast.test);
            let interval = paired_episode_interval(
                per_episode.get(&(id.clone(), s)),
                per_episode.get(&(base_id.clone(), s)),
            );
            rows.push(vec![
                Cell::Text(label.clone()),
                Cell::Number(s as f64 / 1000.0),
                Cell::Count(cv.len() as i64),
                ms(bv),
                ms(cv),
                number(contrast.reduction_pct),
                number(test.as_ref().map(|t| t.t)),
                number(test.as_ref().map(|t| t.p)),
                Cell::Text(
                    test.as_ref()
                        .map(|t| ttest::stars(t.p).to_string())
                        .unwrap_or_default(),
                ),
                number(interval.map(|i| i.low)),
                number(interval.map(|i| i.high)),
            ]);
        }
    }
    Some(Table {
        name: format!("{study}_cot_vs_baseline"),
        caption: format!(
            "{study}: CoT reduction relative to {base_label} at fixed commanded \
             speeds (paired over seeds; \
             one-sided paired t-test, H1: lower CoT; * p < 0.05, ** p < 0.01, \
             *** p < 0.001); Δ CI: 95% BCa bootstrap interval of the mean CoT \
             difference (condition − baseline) over episodes paired by seed and \
             episode, which share their reset draws ({EPISODE_RESAMPLES} resamples, \
             seed 0)"
        ),
        columns,
        rows,
        ..Default::default()
    })
}

/// A commanded speed in mm/s as the paper heads its columns (`1.0`).
pub(crate) fn speed_heading(mm: i64) -> String {
    format!("{:.1}", mm as f64 / 1000.0)
}

/// The row styles of Tables appd1/appd2: the full method's label in bold.
pub(crate) fn highlight_full(
    labels: &[(String, String)],
    full: Option<&str>,
) -> BTreeMap<usize, RowStyle> {
    labels
        .iter()
        .position(|(id, _)| Some(id.as_str()) == full)
        .map(|r| BTreeMap::from([(r, RowStyle::Highlight)]))
        .unwrap_or_default()
}

/// Table appd1: CoT per condition (rows) and commanded speed (columns),
/// the mean across seeds with stars of a two-sided paired t-test over the
/// seeds both share against the first condition (App. D); the s.d. and the
/// p-values are in the CSV. The last row is the full method's reduction,
/// 100 (CoT_full − CoT_base) / CoT_base of the across-seed means.
pub(crate) fn appd1(
    study: &str,
    labels: &[(String, String)],
    groups: &BTreeMap<(String, i64), SeedMeans>,
    speeds: &[i64],
    full: Option<&str>,
) -> Table {
    let mut columns = vec![Column::new("condition", "Condition", 0)];
    for &s in speeds {
        let v = speed_heading(s);
        columns.push(
            Column::mean_sd(&format!("cot_{v}"), &format!("{v}~m/s"), 4)
                .lower_is_better()
                .sd(SdLayout::Hidden),
        );
        columns.push(Column::new(&format!("p_{v}"), "", 4).csv_only());
        // The summary row's reduction: LaTeX prints it under the CoT column
        // as the paper does, the CSV in a column of its own.
        columns.push(Column::new(&format!("change_pct_{v}"), "", 1).csv_only());
    }
    let base = labels.first().map(|(id, _)| id.as_str());
    let mut rows = Vec::new();
    for (id, label) in labels {
        let mut row = vec![Cell::Text(label.clone())];
        for &s in speeds {
            let Some(g) = groups.get(&(id.clone(), s)) else {
                row.extend([Cell::Missing, Cell::Missing, Cell::Missing]);
                continue;
            };
            let cot: Vec<f64> = g.cot.values().copied().collect();
            let p = base
                .filter(|b| *b != id)
                .and_then(|b| groups.get(&(b.to_string(), s)))
                .and_then(|b| paired_contrast(&b.cot, &g.cot, Alternative::TwoSided).test)
                .map(|t| t.p)
                .filter(|p| p.is_finite());
            row.push(Cell::starred(ms(&cot), p));
            row.push(number(p));
            row.push(Cell::Missing);
        }
        rows.push(row);
    }
    let mut styles = highlight_full(labels, full);
    if let (Some(base), Some(full)) = (base, full.filter(|f| Some(*f) != base)) {
        let mut summary = vec![Cell::Text("Full vs. baseline".into())];
        for &s in speeds {
            let m = |id: &str| {
                groups
                    .get(&(id.to_string(), s))
                    .and_then(SeedMeans::cot_mean)
            };
            let change = m(base)
                .zip(m(full))
                .and_then(|(b, f)| percent_change(b, f).ok());
            let change = change.map_or(Cell::Missing, Cell::Percent);
            summary.push(match &change {
                Cell::Missing => Cell::Missing,
                c => Cell::LatexOnly(Box::new(c.clone())),
            });
            summary.push(Cell::Missing);
            summary.push(change);
        }
        styles.insert(rows.len(), RowStyle::Summary);
        rows.push(summary);
    }
    let base_label = labels.first().map_or("", |(_, l)| l.as_str());
    Table {
        name: format!("{study}_appd1"),
        caption: format!(
            "{study}: cost of transport by commanded speed (Table appd1; mean across seeds, \
             s.d. and p-values in the CSV; paired over seeds against {base_label})"
        ),
        columns,
        rows,
        styles,
        notes: vec![
            "$^{*}p<0.05$, $^{**}p<0.01$, $^{***}p<0.001$ (paired $t$-test vs.\\ baseline).".into(),
        ],
        ..Default::default()
    }
}

/// Table appd2: CoT⁺ and CoT⁻ per condition and commanded speed, mean ±
/// s.d. across seeds with the s.d. on a second line; the best CoT⁺ of each
/// speed in bold (App. D).
pub(crate) fn appd2(
    study: &str,
    labels: &[(String, String)],
    groups: &BTreeMap<(String, i64), SeedMeans>,
    speeds: &[i64],
    full: Option<&str>,
) -> Table {
    let mut columns = vec![Column::new("condition", "Condition", 0)];
    for &s in speeds {
        let v = speed_heading(s);
        columns.push(
            Column::mean_sd(
                &format!("cot_pos_{v}"),
                &format!("${v}\\,\\mathrm{{CoT}}^{{+}}$"),
                4,
            )
            .lower_is_better()
            .sd(SdLayout::Below),
        );
        columns.push(
            Column::mean_sd(
                &format!("cot_neg_{v}"),
                &format!("${v}\\,\\mathrm{{CoT}}^{{-}}$"),
                4,
            )
            .sd(SdLayout::Below),
        );
    }
    let rows = labels
        .iter()
        .map(|(id, label)| {
            let mut row = vec![Cell::Text(label.clone())];
            for &s in speeds {
                match groups.get(&(id.clone(), s)) {
                    Some(g) => row.extend([ms(&g.cot_pos), ms(&g.cot_neg)]),
                    None => row.extend([Cell::Missing, Cell::Missing]),
                }
            }
            row
        })
        .collect();
    Table {
        name: format!("{study}_appd2"),
        caption: format!(
            "{study}: mechanical-work decomposition CoT± by commanded speed (Table appd2; mean ± \
             s.d. across seeds)"
        ),
        columns,
        rows,
        styles: highlight_full(labels, full),
        notes: vec!["Commanded speeds in m/s.".into()],
        ..Default::default()
    }
}
