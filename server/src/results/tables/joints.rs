//! Joint-level work (Sec. V-F, App. joint): phase-resolved joint power and
//! the work shares.

use crate::results::records::Selection;
use crate::results::reduce::{
    phase_metrics_by_seed, work_share_data, work_share_gap, work_share_runs_outside,
};
use crate::results::tables::ms;
use crate::store::StudyEpisode;
use analysis::report::{Cell, Column, Table};
use locomotion::stride::PhaseMetrics;

/// Table appjoint2, one row per condition.
pub(crate) fn joint_phase(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    type Get = fn(&PhaseMetrics) -> f64;
    let metrics: [(&str, &str, usize, Get); 11] = [
        ("ankle_peak", "Ankle peak [W/kg]", 2, |m| m.ankle_peak),
        ("ankle_peak_phase", "Peak phase [\\%]", 0, |m| {
            m.ankle_peak_phase
        }),
        ("toe_off", "Toe-off [\\%]", 1, |m| m.toe_off),
        ("push_off_fraction", "Push-off frac.\\ [\\%]", 0, |m| {
            m.push_off_fraction
        }),
        ("ankle_push_off", "$W^{+}_{\\mathrm{ank,PO}}$", 4, |m| {
            m.ankle_push_off
        }),
        ("knee_net", "$W_{\\mathrm{knee}}$", 3, |m| m.knee_net),
        ("hip_net", "$W_{\\mathrm{hip}}$", 3, |m| m.hip_net),
        (
            "knee_weight_acceptance",
            "$W_{\\mathrm{knee,WA}}$",
            4,
            |m| m.knee_weight_acceptance,
        ),
        ("td_burst_peak", "TD-burst peak [W/kg]", 2, |m| {
            m.td_burst_peak
        }),
        ("td_burst_phase", "TD-burst phase [\\%]", 1, |m| {
            m.td_burst_phase
        }),
        ("stride_period", "Stride period [s]", 3, |m| m.stride_period),
    ];
    let mut columns = vec![
        Column::new("condition", "Condition", 0),
        Column::new("seeds", "Seeds", 0),
    ];
    columns.extend(metrics.iter().map(|(k, h, d, _)| Column::mean_sd(k, h, *d)));
    let (bins, by_condition) = phase_metrics_by_seed(labels, episodes);
    let rows = by_condition
        .into_iter()
        .map(|(label, per_seed)| {
            let mut row = vec![Cell::Text(label), Cell::Count(per_seed.len() as i64)];
            row.extend(metrics.iter().map(|(_, _, _, get)| {
                let xs: Vec<f64> = per_seed.iter().map(get).collect();
                ms(&xs)
            }));
            row
        })
        .collect();
    let range = match (bins.first(), bins.last()) {
        (Some(a), Some(b)) => format!(
            "{:.1}–{:.1} m/s",
            locomotion::stride::SPEED_RANGE[0] + locomotion::stride::BIN_WIDTH * *a as f64,
            locomotion::stride::SPEED_RANGE[0] + locomotion::stride::BIN_WIDTH * (*b + 1) as f64
        ),
        _ => "no speed bin common to every run".into(),
    };
    Table {
        name: format!("{study}_joint_phase"),
        caption: format!(
            "{study}: phase-resolved sagittal joint-power metrics (mean ± s.d. across seeds) of \
             the forward-phase episodes, strides pooled over both legs and speed-matched over \
             {range}. Work terms are signed, in J/kg per stride: push-off = positive ankle work \
             in the final 30 % of stance, WA = knee work in the first 15 % of stance, knee and \
             hip = net work over the stride; the TD burst is the knee absorption peak within \
             ±20 % of touchdown"
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// Fig. joint_work_share as a table.
pub(crate) fn work_share(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::mean_sd("ankle_pitch_pct", "Ankle pitch [\\%]", 1),
        Column::mean_sd("knee_pct", "Knee [\\%]", 1),
        Column::mean_sd("hip_pitch_pct", "Hip pitch [\\%]", 1),
    ];
    let selection = Selection::forward_commands(episodes);
    let rows = work_share_data(labels, episodes)
        .into_iter()
        .map(|r| {
            let mut row = vec![Cell::Text(r.label)];
            row.extend(r.shares.iter().map(|m| Cell::MeanSd(*m)));
            row
        })
        .collect();
    let label = |id: &str| {
        labels
            .iter()
            .find(|(i, _)| i == id)
            .map_or(id, |(_, l)| l.as_str())
            .to_string()
    };
    let outside: Vec<String> = work_share_runs_outside(episodes)
        .into_iter()
        .map(|(c, seed)| format!("{} seed {seed}", label(&c)))
        .collect();
    let mut left_out = if outside.is_empty() {
        String::new()
    } else {
        format!(
            "; left out, with no such episode in 0.5–1.4 m/s: {}",
            outside.join(", ")
        )
    };
    if let Some(why) = work_share_gap(episodes) {
        left_out.push_str(&format!(". No comparison: {why}"));
    }
    Table {
        name: format!("{study}_work_share"),
        caption: format!(
            "{study}: shares of positive work within the sagittal ankle-pitch, knee and hip-pitch \
             groups (left + right) of the {}, speed-matched in 0.1 m/s bins over 0.5–1.4 m/s \
             per seed (mean ± s.d. across seeds); the human row gives the normalised midpoints \
             of the walking ranges of Farris and Sawicki (2012){left_out}",
            selection.describe()
        ),
        columns,
        rows,
        ..Default::default()
    }
}
