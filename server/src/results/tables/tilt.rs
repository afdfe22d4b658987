//! The tilt's controls (Sec. V-B): the tilt sweep and the permanent tilt.

use crate::results::Inputs;
use crate::results::reduce::{FAILED_SURVIVAL, SeedMeans, mean, tilt_sweep_data};
use crate::results::tables::number;
use analysis::describe::percent_change;
use analysis::report::{Cell, Column, Table};
use std::collections::BTreeMap;

/// Table permanent_tilt: per commanded speed and condition after the
/// first, the across-seed mean CoT of the first condition and of this one,
/// and the relative changes of CoT, tracking error and gait symmetry
/// (Sec. V-C: 100 (x_cond − x_ref) / x_ref).
pub(crate) fn permanent_tilt(
    study: &str,
    labels: &[(String, String)],
    groups: &BTreeMap<(String, i64), SeedMeans>,
    speeds: &[i64],
) -> Table {
    let columns = vec![
        Column::new("speed", "Speed", 1),
        Column::new("condition", "Condition", 0),
        Column::new("cot_reference", "CoT (reference)", 4),
        Column::new("cot", "CoT", 4),
        Column::new("cot_change_pct", "$\\Delta$ CoT", 1),
        Column::new("tracking_change_pct", "Vel.\\ err.\\ $\\Delta$", 1),
        Column::new("symmetry_change_pct", "Gait sym.\\ $\\Delta$", 1),
    ];
    let mut rows = Vec::new();
    let Some((ref_id, ref_label)) = labels.first() else {
        return Table {
            name: format!("{study}_permanent_tilt"),
            columns,
            ..Default::default()
        };
    };
    for &s in speeds {
        let Some(r) = groups.get(&(ref_id.clone(), s)) else {
            continue;
        };
        for (id, label) in labels.iter().skip(1) {
            let Some(c) = groups.get(&(id.clone(), s)) else {
                continue;
            };
            let change = |a: Option<f64>, b: Option<f64>| {
                a.zip(b)
                    .and_then(|(a, b)| percent_change(a, b).ok())
                    .map_or(Cell::Missing, Cell::Percent)
            };
            rows.push(vec![
                Cell::Number(s as f64 / 1000.0),
                Cell::Text(label.clone()),
                number(r.cot_mean()),
                number(c.cot_mean()),
                change(r.cot_mean(), c.cot_mean()),
                change(mean(&r.tracking), mean(&c.tracking)),
                change(mean(&r.symmetry), mean(&c.symmetry)),
            ]);
        }
    }
    Table {
        name: format!("{study}_permanent_tilt"),
        caption: format!(
            "{study}: each condition against {ref_label} at fixed commanded speeds \
             (across-seed means; changes in % of the reference)"
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// Table tilt_sweep.
pub(crate) fn tilt_sweep(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
    let points = tilt_sweep_data(labels, inputs.tilts, inputs.episodes);
    // The paper's reference row is θ_init = 5° (its default, tab:impl_pdw).
    let reference = points.iter().find(|p| (p.theta_deg - 5.0).abs() < 1e-9);
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::new("theta_init", "$\\theta_{\\mathrm{init}}$ [deg]", 1),
        Column::new("seeds", "Seeds", 0),
        Column::mean_sd("work_pos_per_m", "$W^{+}/d$ [J/m]", 1).lower_is_better(),
        Column::mean_sd("work_per_m", "$(W^{+}{+}W^{-})/d$ [J/m]", 1).lower_is_better(),
        Column::new("vs_5deg_pct", "vs.\\ $5^{\\circ}$ [\\%]", 1),
        Column::new("survival", "Surv.", 3).higher_is_better(),
        Column::new("failed_seeds", "Failed seeds", 0),
    ];
    let rows = points
        .iter()
        .map(|p| {
            let vs = reference
                .filter(|r| r.label != p.label)
                .and_then(|r| percent_change(r.work_per_m.mean, p.work_per_m.mean).ok());
            vec![
                Cell::Text(p.label.clone()),
                Cell::Number(p.theta_deg),
                Cell::Count(p.seeds as i64),
                Cell::MeanSd(p.work_pos_per_m),
                Cell::MeanSd(p.work_per_m),
                number(vs),
                Cell::Number(p.survival.mean),
                Cell::Text(format!("{}/{}", p.failed, p.seeds)),
            ]
        })
        .collect();
    Table {
        name: format!("{study}_tilt_sweep"),
        caption: format!(
            "{study}: work per metre by initial tilt over the fixed-speed episodes of at least \
             0.5 m (mean ± s.d. across seeds; change of (W⁺ + W⁻)/d against the 5° condition; a \
             seed has failed when under {} of its episodes survive)",
            FAILED_SURVIVAL
        ),
        columns,
        rows,
        ..Default::default()
    }
}
