//! The omnidirectional 2 × 2 study (Sec. V-D, V-E, App. F): CoT by
//! direction, the forward commands, the factorial decomposition, sim2real
//! and push recovery.

use crate::results::Inputs;
use crate::results::records::{PUSH_RECOVERY, Selection, finite};
use crate::results::reduce::{SPEED_BIN, mean, per_seed_mean, seed_values};
use crate::results::tables::{ms, number, stuck_rule};
use crate::store::StudyEpisode;
use analysis::contrast::paired_contrast;
use analysis::describe::percent_change;
use analysis::report::{Cell, Column, RowStyle, Table};
use analysis::speed;
use analysis::ttest::Alternative;
use locomotion::command;
use std::collections::BTreeMap;

/// Table sim2real (Sec. V-E): the four conditions of the 2 × 2 design
/// under deployment conditions in simulation: CoT over the random-command
/// episodes and over the forward-command ones, and the tracking error of
/// the random commands (mean ± s.d. across seeds); per AMP level the row
/// Δ = 100 (Baseline − Ours) / Baseline of the across-seed means, positive
/// where the curriculum lowers the value, as the paper prints it.
pub(crate) fn sim2real(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
    let forward = Selection::forward_commands(inputs.episodes);
    let metrics = [
        per_seed_mean(inputs.episodes, Selection::OmniRandom, |r| r.metrics.cot),
        per_seed_mean(inputs.episodes, forward, |r| r.metrics.cot),
        per_seed_mean(inputs.episodes, Selection::OmniRandom, |r| {
            Some(r.metrics.tracking_error)
        }),
    ];
    let cell_of = |f: (bool, bool)| {
        labels
            .iter()
            .find(|(id, _)| inputs.factors.get(id) == Some(&f))
    };
    let mut rows = Vec::new();
    let mut styles = BTreeMap::new();
    let mut rules = Vec::new();
    for amp in [false, true] {
        let (Some(base), Some(ours)) = (cell_of((false, amp)), cell_of((true, amp))) else {
            continue;
        };
        if !rows.is_empty() {
            rules.push(rows.len());
        }
        for (id, label) in [base, ours] {
            let mut row = vec![Cell::Text(label.clone())];
            row.extend(metrics.iter().map(|m| ms(&seed_values(m, id))));
            rows.push(row);
        }
        let mut delta = vec![Cell::Text("Δ".into())];
        delta.extend(metrics.iter().map(|m| {
            mean(&seed_values(m, &base.0))
                .zip(mean(&seed_values(m, &ours.0)))
                .and_then(|(b, o)| percent_change(b, o).ok())
                .map_or(Cell::Missing, |p| Cell::Percent(-p))
        }));
        styles.insert(rows.len(), RowStyle::Summary);
        rows.push(delta);
    }
    Table {
        name: format!("{study}_sim2real"),
        caption: format!(
            "{study}: deployment-condition CoT in simulation (mean ± s.d. across seeds; random \
             commands: the {}; forward commands: the {}; tracking error of the random \
             commands; Δ: reduction of Ours against Baseline in %)",
            Selection::OmniRandom.describe(),
            forward.describe()
        ),
        columns: vec![
            Column::new("condition", "Method", 0),
            Column::mean_sd("cot_random", "CoT, random cmd.\\ $\\downarrow$", 3).lower_is_better(),
            Column::mean_sd("cot_forward", "CoT, forward cmd.\\ $\\downarrow$", 3)
                .lower_is_better(),
            Column::mean_sd("tracking_error", "Vel.\\ err.\\ $\\downarrow$", 3).lower_is_better(),
        ],
        rows,
        styles,
        rules,
        ..Default::default()
    }
}

/// Tables appf1 and appf2: per direction bin and condition, each seed's
/// mean CoT over its binned episodes, then mean ± s.d. across seeds; the
/// reduction against the first condition, paired over seeds.
pub(crate) fn omni_direction(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    let all = "all_moving";
    // (bin, condition) → seed → CoT values.
    let mut cells: BTreeMap<(String, String), BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
    for e in Selection::OmniRandom.of(episodes) {
        let r = &e.row.record;
        let (Some(bin), Some(cot)) = (r.metrics.direction.as_deref(), finite(r.metrics.cot)) else {
            continue;
        };
        for b in [bin, all] {
            cells
                .entry((b.to_string(), e.condition.clone()))
                .or_default()
                .entry(e.seed)
                .or_default()
                .push(cot);
        }
    }
    let columns = vec![
        Column::new("bin", "Bin", 0).grouping(),
        Column::new("condition", "Condition", 0),
        Column::new("seeds", "Seeds", 0),
        Column::new("episodes_per_seed", "$n$", 0),
        Column::mean_sd("cot", "CoT", 3).lower_is_better(),
        Column::new("reduction_pct", "Reduction [\\%]", 1),
        Column::new("p", "$p$", 4),
    ];
    let mut rows = Vec::new();
    let seed_means = |bin: &str, cond: &str| -> BTreeMap<u64, f64> {
        cells
            .get(&(bin.to_string(), cond.to_string()))
            .map(|s| {
                s.iter()
                    .filter_map(|(k, v)| mean(v).map(|m| (*k, m)))
                    .collect()
            })
            .unwrap_or_default()
    };
    for bin in command::DIRECTION_BINS.iter().copied().chain([all]) {
        let base = labels
            .first()
            .map(|(id, _)| seed_means(bin, id))
            .unwrap_or_default();
        for (i, (id, label)) in labels.iter().enumerate() {
            let Some(per_seed) = cells.get(&(bin.to_string(), id.clone())) else {
                continue;
            };
            let n = per_seed.values().map(Vec::len).sum::<usize>() / per_seed.len().max(1);
            let means = seed_means(bin, id);
            let values: Vec<f64> = means.values().copied().collect();
            let (reduction, p) = if i == 0 {
                (None, None)
            } else {
                let contrast = paired_contrast(&base, &means, Alternative::Less);
                (contrast.reduction_pct, contrast.test.map(|t| t.p))
            };
            rows.push(vec![
                Cell::Text(bin.to_string()),
                Cell::Text(label.clone()),
                Cell::Count(per_seed.len() as i64),
                Cell::Count(n as i64),
                ms(&values),
                number(reduction),
                number(p),
            ]);
        }
    }
    Table {
        name: format!("{study}_omni_direction"),
        caption: format!(
            "{study}: CoT by commanded direction of the omnidirectional random-command episodes \
             (distance d = the path travelled; mean ± s.d. \
             across the seeds with episodes in the bin; n = mean episodes per seed in the bin; \
             spin and stand commands, |v*| < {} m/s, excluded; walk_turn: |ω*| ≥ {} rad/s; \
             forward and backward within {}° of the x axis); reduction against the first \
             condition, one-sided paired t-test over seeds",
            command::MOVING_SPEED,
            command::TURN_RATE,
            command::SAGITTAL_SECTOR_DEG
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// Per (condition, seed) the CoT of the episodes of `selection`: the raw
/// mean and, where the conditions share a realised-speed range within
/// 0.5–1.4 m/s, the speed-matched mean (Sec. IV-D).
pub(crate) fn forward_cot(
    episodes: &[StudyEpisode],
    selection: Selection,
) -> (BTreeMap<(String, u64), f64>, Option<speed::SpeedMatched>) {
    let mut raw: BTreeMap<(String, u64), Vec<f64>> = BTreeMap::new();
    let mut eps = Vec::new();
    for e in selection.of(episodes) {
        let (Some(cot), Some(v)) = (
            finite(e.row.record.metrics.cot),
            finite(Some(e.row.record.summary.mean_speed)),
        ) else {
            continue;
        };
        raw.entry((e.condition.clone(), e.seed))
            .or_default()
            .push(cot);
        eps.push(speed::Episode {
            condition: e.condition.clone(),
            seed: e.seed,
            speed: v,
            value: cot,
        });
    }
    let raw = raw
        .into_iter()
        .filter_map(|(k, v)| mean(&v).map(|m| (k, m)))
        .collect();
    let matched = speed::compare(&eps, SPEED_BIN, Some(locomotion::stride::SPEED_RANGE)).ok();
    (raw, matched)
}

/// Table omni: forward commands under the omnidirectional task.
pub(crate) fn omni_forward(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    let selection = Selection::forward_commands(episodes);
    let (_, matched) = forward_cot(episodes, selection);
    let mut per: BTreeMap<(String, u64), (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for e in selection.of(episodes) {
        let p = per.entry((e.condition.clone(), e.seed)).or_default();
        p.0.extend(finite(Some(e.row.record.metrics.tracking_error)));
        if let Some(stuck) = e.row.record.metrics.stuck {
            p.1.push(if stuck { 100.0 } else { 0.0 });
        }
    }
    let rows = labels
        .iter()
        .map(|(id, label)| {
            let of = |k: usize| -> Vec<f64> {
                per.iter()
                    .filter(|((c, _), _)| c == id)
                    .filter_map(|(_, v)| mean(if k == 0 { &v.0 } else { &v.1 }))
                    .collect()
            };
            let cot = matched.as_ref().and_then(|m| m.conditions.get(id)).copied();
            vec![
                Cell::Text(label.clone()),
                cot.map(Cell::MeanSd).unwrap_or(Cell::Missing),
                ms(&of(0)),
                ms(&of(1)),
            ]
        })
        .collect();
    let range = matched
        .as_ref()
        .map(|m| format!("{:.2}–{:.2} m/s", m.range[0], m.range[1]))
        .unwrap_or_else(|| "no common realised-speed range".into());
    Table {
        name: format!("{study}_omni_forward"),
        caption: format!(
            "{study}: forward-command evaluation (the {}; mean ± s.d. across seeds): CoT \
             speed-matched over {range}; {}; the tracking rate is its complement",
            selection.describe(),
            stuck_rule()
        ),
        columns: vec![
            Column::new("condition", "Condition", 0),
            Column::mean_sd("cot_speed_matched", "CoT (speed-matched)", 4).lower_is_better(),
            Column::mean_sd("tracking_error", "Tracking error [m/s]", 3),
            Column::mean_sd("stuck_pct", "Stuck rate [\\%]", 2).lower_is_better(),
        ],
        rows,
        ..Default::default()
    }
}

/// Table factorial: the conditions are placed in the 2 × 2 design by their
/// factors (curriculum, AMP); each seed with all four cells contributes.
pub(crate) fn factorial(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
    use analysis::factorial::{Cells, decompose};
    let columns = vec![
        Column::new("effect", "Effect", 0),
        Column::mean_sd("raw_pct", "Raw [\\%]", 2),
        Column::mean_sd("speed_matched_pct", "Speed-matched [\\%]", 2),
    ];
    let mut cell_of: BTreeMap<(bool, bool), &str> = BTreeMap::new();
    let mut note = String::new();
    for (id, _) in labels {
        if let Some(f) = inputs.factors.get(id)
            && cell_of.insert(*f, id).is_some()
        {
            note = format!(" Two conditions share the cell {f:?}; the design is not 2 × 2.");
        }
    }
    let selection = Selection::forward_commands(inputs.episodes);
    let (raw, matched) = forward_cot(inputs.episodes, selection);
    let decomp = |values: &dyn Fn(&str, u64) -> Option<f64>| {
        let ids: Option<Vec<&str>> = [(false, false), (true, false), (false, true), (true, true)]
            .iter()
            .map(|k| cell_of.get(k).copied())
            .collect();
        let ids = ids?;
        let seeds: std::collections::BTreeSet<u64> = raw.keys().map(|(_, s)| *s).collect();
        let cells: Vec<Cells> = seeds
            .into_iter()
            .filter_map(|seed| {
                let y: Vec<f64> = ids
                    .iter()
                    .map(|id| values(id, seed))
                    .collect::<Option<_>>()?;
                // y[a][b]: a = curriculum, b = AMP.
                Some(Cells {
                    seed,
                    y: [[y[0], y[2]], [y[1], y[3]]],
                })
            })
            .collect();
        decompose(&cells).ok()
    };
    let raw_f = decomp(&|id, seed| raw.get(&(id.to_string(), seed)).copied());
    let matched_f = decomp(&|id, seed| {
        matched
            .as_ref()
            .and_then(|m| m.per_seed.get(id))
            .and_then(|s| s.get(&seed))
            .copied()
    });
    let pick = |f: &Option<analysis::factorial::Factorial>, k: usize| -> Cell {
        f.as_ref()
            .map(|f| {
                Cell::MeanSd(match k {
                    0 => f.effect_a,
                    1 => f.effect_b,
                    2 => f.both,
                    3 => f.additive,
                    _ => f.interaction,
                })
            })
            .unwrap_or(Cell::Missing)
    };
    let names = [
        "Curriculum alone (no AMP)",
        "Motion prior alone",
        "Both",
        "Additive prediction",
        "Interaction",
    ];
    let rows = names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            vec![
                Cell::Text(n.to_string()),
                pick(&raw_f, k),
                pick(&matched_f, k),
            ]
        })
        .collect();
    let test = |f: &Option<analysis::factorial::Factorial>, what: &str| {
        f.as_ref()
            .map(|f| {
                format!(
                    " {what} interaction: t = {:.2}, one-sided p = {:.3} over {} seeds.",
                    f.interaction_t, f.interaction_p_less, f.seeds
                )
            })
            .unwrap_or_default()
    };
    Table {
        name: format!("{study}_factorial"),
        caption: format!(
            "{study}: 2 × 2 decomposition of the CoT effect of the {} against the baseline \
             cell (no curriculum, no AMP), per seed in % (mean ± s.d.); speed-matched over \
             0.5–1.4 m/s.{}{}{note}",
            selection.describe(),
            test(&raw_f, "Raw"),
            test(&matched_f, "Speed-matched")
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// Push-recovery survival per condition.
pub(crate) fn push_recovery(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    let mut per: BTreeMap<(String, u64), Vec<f64>> = BTreeMap::new();
    for e in episodes.iter().filter(|e| e.row.protocol == PUSH_RECOVERY) {
        per.entry((e.condition.clone(), e.seed))
            .or_default()
            .push(e.row.record.survived());
    }
    let rows = labels
        .iter()
        .filter_map(|(id, label)| {
            let v: Vec<f64> = per
                .iter()
                .filter(|((c, _), _)| c == id)
                .filter_map(|(_, xs)| mean(xs))
                .collect();
            (!v.is_empty()).then(|| {
                vec![
                    Cell::Text(label.clone()),
                    Cell::Count(v.len() as i64),
                    ms(&v),
                ]
            })
        })
        .collect();
    Table {
        name: format!("{study}_push_recovery"),
        caption: format!(
            "{study}: survival under base-velocity pushes (Δv ~ U(±0.5) m/s every 5 s) at a \
             commanded 1.0 m/s, nominal dynamics otherwise (mean ± s.d. across seeds)"
        ),
        columns: vec![
            Column::new("condition", "Condition", 0),
            Column::new("seeds", "Seeds", 0),
            Column::mean_sd("survival", "Survival", 3).higher_is_better(),
        ],
        rows,
        ..Default::default()
    }
}
