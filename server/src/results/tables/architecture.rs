//! The policy-architecture check (App. arch): Table apparch.

use crate::results::records::Selection;
use crate::results::reduce::{per_seed_mean, seed_values};
use crate::results::tables::{ms, stuck_rule};
use crate::store::StudyEpisode;
use analysis::report::{Cell, Column, Table};

/// Table apparch: raw overall-command values of the omnidirectional
/// random-command episodes per condition: each seed's mean CoT (episodes of
/// at least 0.5 m), tracking error and stuck fraction (moving commands),
/// then mean ± s.d. across seeds.
pub(crate) fn apparch(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    let cot = per_seed_mean(episodes, Selection::OmniRandom, |r| r.metrics.cot);
    let tracking = per_seed_mean(episodes, Selection::OmniRandom, |r| {
        Some(r.metrics.tracking_error)
    });
    let stuck = per_seed_mean(episodes, Selection::OmniRandom, |r| {
        r.metrics.stuck.map(|s| if s { 1.0 } else { 0.0 })
    });
    let rows = labels
        .iter()
        .map(|(id, label)| {
            vec![
                Cell::Text(label.clone()),
                Cell::Count(seed_values(&cot, id).len() as i64),
                ms(&seed_values(&cot, id)),
                ms(&seed_values(&tracking, id)),
                ms(&seed_values(&stuck, id)),
            ]
        })
        .collect();
    Table {
        name: format!("{study}_apparch"),
        caption: format!(
            "{study}: policy architecture (the {}; mean ± s.d. across seeds; {})",
            Selection::OmniRandom.describe(),
            stuck_rule()
        ),
        columns: vec![
            Column::new("condition", "Condition", 0),
            Column::new("seeds", "Seeds", 0),
            Column::mean_sd("cot", "CoT", 3).lower_is_better(),
            Column::mean_sd("tracking_error", "Vel.\\ error [m/s]", 3).lower_is_better(),
            Column::mean_sd("stuck_rate", "Stuck rate", 3).lower_is_better(),
        ],
        rows,
        notes: vec![
            "CoT is the raw overall-command value at $m{=}33.34$~kg (Table~\\ref{tab:impl_sim})."
                .into(),
        ],
        ..Default::default()
    }
}
