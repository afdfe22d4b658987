//! The hardware traversals (Sec. V-G): Table hardware.

use crate::results::Inputs;
use crate::results::reduce::{HARDWARE_BOLD_P, efficiency_gain, hardware_cells};
use crate::results::tables::number;
use analysis::report::{Cell, Column, Table};

/// Table hardware (Sec. IV-E): per AMP level and commanded direction,
/// Baseline and Ours over their imported traversals, pooled
/// ([`Pooled::cot`]), with ΔCoT and ΔCoT⁺ ([`efficiency_gain`]), in the
/// paper's layout (the AMP level spanning its rows, a rule between the
/// levels, its three footnote lines).
///
/// The paper sets four Δs in bold without stating its rule; its text says
/// the differences without AMP "lie within the trial-to-trial spread".
/// pdwlab bolds a Δ whose difference is significant across traversals:
/// Welch's two-sided test of the per-traversal CoT (CoT⁺) of Baseline
/// against Ours at p < [`HARDWARE_BOLD_P`], in either direction; the
/// p-values are in the CSV.
pub(crate) fn hardware(study: &str, inputs: &Inputs) -> Table {
    let columns = vec![
        Column::new("amp", "AMP", 0).multirow(),
        Column::new("direction", "Direction", 0).left(),
        Column::new("cot_baseline", "Baseline", 3),
        Column::new("cot_ours", "Ours", 3),
        Column::new("cot_change_pct", "$\\Delta\\mathrm{CoT}$", 1).percent_outside(),
        Column::new("cot_pos_change_pct", "$\\Delta\\mathrm{CoT}^{+}$", 1).percent_outside(),
        Column::new("traversals_baseline", "$n$ Baseline", 0).csv_only(),
        Column::new("traversals_ours", "$n$ Ours", 0).csv_only(),
        Column::new("metres_baseline", "Baseline [m]", 1).csv_only(),
        Column::new("metres_ours", "Ours [m]", 1).csv_only(),
        Column::new("p_cot", "$p$ CoT", 4).csv_only(),
        Column::new("p_cot_pos", "$p$ CoT$^{+}$", 4).csv_only(),
    ];
    let percent = |x: Option<f64>| x.map_or(Cell::Missing, Cell::Percent);
    let cells = hardware_cells(inputs);
    let significant = |p: Option<f64>| p.is_some_and(|p| p < HARDWARE_BOLD_P);
    let mut emphasis = Vec::new();
    for (r, c) in cells.iter().enumerate() {
        if significant(c.p_cot) {
            emphasis.push((r, 4));
        }
        if significant(c.p_cot_pos) {
            emphasis.push((r, 5));
        }
    }
    let rules = (1..cells.len())
        .filter(|&r| cells[r].amp != cells[r - 1].amp)
        .collect();
    let counts = cells
        .iter()
        .flat_map(|c| [c.baseline.count, c.ours.count])
        .filter(|n| *n > 0);
    let n = match (counts.clone().min(), counts.max()) {
        (Some(lo), Some(hi)) if lo < hi => format!("$n={lo}$--${hi}$"),
        (Some(n), _) => format!("$n={n}$"),
        _ => "no".into(),
    };
    let rows = cells
        .iter()
        .map(|c| {
            let (b, o) = (&c.baseline, &c.ours);
            let mut label = c.direction.to_string();
            label[..1].make_ascii_uppercase();
            vec![
                Cell::Text(if c.amp { "Yes" } else { "No" }.into()),
                Cell::Text(label),
                number(b.cot()),
                number(o.cot()),
                percent(efficiency_gain(b.cot(), o.cot())),
                percent(efficiency_gain(b.cot_pos(), o.cot_pos())),
                Cell::Count(b.count),
                Cell::Count(o.count),
                Cell::Number(b.distance),
                Cell::Number(o.distance),
                number(c.p_cot),
                number(c.p_cot_pos),
            ]
        })
        .collect();
    let total: f64 = inputs.traversals.iter().map(|t| t.recovery.distance).sum();
    Table {
        name: format!("{study}_hardware"),
        caption: format!(
            "{study}: hardware cost of transport by direction ({} traversals, {total:.0} m of \
             recovered steady-state distance). CoT uses total joint work, CoT⁺ positive work \
             only, pooled over a cell's traversals; positive Δ indicates greater efficiency for \
             Ours (the curriculum) than Baseline at the same AMP level. Bold: a difference \
             significant across traversals (Welch's two-sided t-test of per-traversal values, \
             p < {HARDWARE_BOLD_P}; p-values in the CSV).",
            inputs.traversals.len()
        ),
        columns,
        rows,
        rules,
        emphasis,
        // The paper's footnote, its lines broken where the paper breaks them.
        notes: vec![
            "CoT uses total joint power; $\\mathrm{CoT}^{+}$ uses positive work only.".into(),
            "Positive $\\Delta$ indicates greater efficiency for Ours. Lateral pools".into(),
            format!("left and right; {n} steady-state traversals per cell."),
        ],
        ..Default::default()
    }
}
