//! Every trained policy on its own: the per-run table a study's means are
//! made of, so that a reader sees which seeds walk like the paper's
//! walkers (gait symmetry beside CoT, Sec. IV-D) before reading a mean.

use crate::results::records::{FIXED_SPEED, FORWARD_PHASE, finite};
use crate::results::reduce::mean;
use crate::results::tables::{ms, number};
use crate::store::StudyEpisode;
use analysis::report::{Cell, Column, Table};
use locomotion::metrics::EpisodeRecord;
use locomotion::run::{CONVERGED_CHANGE, CONVERGENCE_PROTOCOL, CONVERGENCE_SPEED};
use locomotion::run::{FORWARD_WALK_SURVIVAL, FORWARD_WALK_SYMMETRY, FORWARD_WALK_TRACKING};
use std::collections::BTreeMap;

/// The `protocol` cell of the forward-only protocol's rows (`pdwlab up`
/// reads it back to count the runs that walk under issue 18's check).
pub const FORWARD_ONLY_LABEL: &str = "forward-only";

/// One run's episodes of one protocol at one commanded speed.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Block {
    /// The fixed-speed protocol at this speed [mm/s].
    Fixed(i64),
    /// The forward-only protocol (v_x* ~ U(0.4, 1.6) m/s).
    Phase,
}

/// Per run (condition, seed) and protocol: episode means of survival,
/// tracking error, realised speed, CoT, CoT⁺, gait symmetry and step
/// events, and whether the run walks like the paper's policies there.
pub(crate) fn runs(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
    let mut blocks: BTreeMap<(&str, u64, Block), Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in episodes {
        let block = match e.row.protocol.as_str() {
            FIXED_SPEED => Block::Fixed((e.row.speed * 1000.0).round() as i64),
            FORWARD_PHASE => Block::Phase,
            _ => continue,
        };
        blocks
            .entry((e.condition.as_str(), e.seed, block))
            .or_default()
            .push(&e.row.record);
    }
    let mut rows = Vec::new();
    for (id, label) in labels {
        for ((_, seed, block), recs) in blocks.iter().filter(|((c, _, _), _)| c == id) {
            let all = |k: fn(&EpisodeRecord) -> Option<f64>| -> Option<f64> {
                mean(&recs.iter().filter_map(|r| finite(k(r))).collect::<Vec<_>>())
            };
            let survival = mean(&recs.iter().map(|r| r.survived()).collect::<Vec<_>>());
            let tracking = all(|r| Some(r.metrics.tracking_error));
            let symmetry = all(|r| r.metrics.gait_symmetry);
            let walks = match (survival, tracking, symmetry) {
                (Some(s), Some(t), Some(g)) => {
                    s >= FORWARD_WALK_SURVIVAL
                        && t < FORWARD_WALK_TRACKING
                        && g >= FORWARD_WALK_SYMMETRY
                }
                _ => false,
            };
            let (protocol, speed) = match block {
                Block::Fixed(mm) => ("fixed speed", Cell::Number(*mm as f64 / 1000.0)),
                Block::Phase => (FORWARD_ONLY_LABEL, Cell::Missing),
            };
            rows.push(vec![
                Cell::Text(label.clone()),
                Cell::Count(*seed as i64),
                Cell::Text(protocol.into()),
                speed,
                Cell::Count(recs.len() as i64),
                number(survival),
                number(tracking),
                number(all(|r| Some(r.summary.mean_speed))),
                number(all(|r| r.metrics.cot)),
                number(all(|r| r.metrics.cot_pos)),
                number(symmetry),
                number(all(|r| Some(r.summary.step_events as f64))),
                Cell::Text(if walks { "yes" } else { "no" }.into()),
            ]);
        }
    }
    Table {
        name: format!("{study}_runs"),
        caption: format!(
            "{study}: every run under nominal dynamics, per evaluation protocol and commanded \
             speed (episode means; CoT over episodes of at least 0.5 m). A run walks like the \
             paper's policies where survival ≥ {FORWARD_WALK_SURVIVAL}, tracking error < \
             {FORWARD_WALK_TRACKING} m/s and gait symmetry ≥ {FORWARD_WALK_SYMMETRY} (the \
             paper's walkers: 0.085 m/s at 1.0 m/s, symmetry 0.93–0.98)"
        ),
        columns: vec![
            Column::new("condition", "Condition", 0),
            Column::new("seed", "Seed", 0),
            Column::new("protocol", "Protocol", 0),
            Column::new("speed", "$v^*$ [m/s]", 1),
            Column::new("episodes", "Episodes", 0),
            Column::new("survival", "Survival", 2),
            Column::new("tracking_error", "$|v-v^*|$ [m/s]", 3),
            Column::new("mean_speed", "$\\bar v$ [m/s]", 3),
            Column::new("cot", "CoT", 3),
            Column::new("cot_pos", "CoT$^+$", 3),
            Column::new("gait_symmetry", "Symmetry", 2),
            Column::new("step_events", "Steps", 1),
            Column::new("walks", "Walks", 0),
        ],
        rows,
        ..Default::default()
    }
}

/// Per run: CoT at [`CONVERGENCE_SPEED`] of the checkpoint at the start of
/// the last fifth of training and of the final one (the same episodes), the
/// change, and whether it is under [`CONVERGED_CHANGE`] (issue 18: a CoT
/// comparison needs converged runs; a short run may still be learning).
/// Runs without the check (evaluated before it existed, or resumed from a
/// later checkpoint) are listed with it missing.
pub(crate) fn convergence(
    study: &str,
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Table {
    // (condition, seed) → (earlier update, earlier CoTs, final CoTs).
    type Cots = (Option<u64>, Vec<f64>, Vec<f64>);
    let mut per_run: BTreeMap<(&str, u64), Cots> = BTreeMap::new();
    for e in episodes {
        let r = &e.row.record;
        let earlier = match e.row.protocol.as_str() {
            CONVERGENCE_PROTOCOL => true,
            FIXED_SPEED if (e.row.speed - CONVERGENCE_SPEED).abs() < 1e-9 => false,
            _ => continue,
        };
        let slot = per_run.entry((e.condition.as_str(), e.seed)).or_default();
        if earlier {
            slot.0 = slot.0.or(r.checkpoint_update);
        }
        if let Some(c) = finite(r.metrics.cot) {
            if earlier { &mut slot.1 } else { &mut slot.2 }.push(c);
        }
    }
    let mut rows = Vec::new();
    let (mut checked, mut converged) = (0, 0);
    for (id, label) in labels {
        let (mut changes, mut thens, mut finals) = (Vec::new(), Vec::new(), Vec::new());
        for ((_, seed), (update, early, late)) in per_run.iter().filter(|((c, _), _)| c == id) {
            let (a, b) = (mean(early), mean(late));
            let change = match (a, b) {
                (Some(a), Some(b)) if a > 0.0 => Some(b / a - 1.0),
                _ => None,
            };
            let verdict = change.map(|c| c.abs() < CONVERGED_CHANGE);
            thens.extend(a);
            finals.extend(b);
            if let (Some(c), Some(v)) = (change, verdict) {
                changes.push(100.0 * c);
                checked += 1;
                converged += usize::from(v);
            }
            rows.push(vec![
                Cell::Text(label.clone()),
                Cell::Count(*seed as i64),
                update.map_or(Cell::Missing, |u| Cell::Count(u as i64)),
                number(a),
                number(b),
                number(change.map(|c| 100.0 * c)),
                match verdict {
                    Some(true) => Cell::Text("yes".into()),
                    Some(false) => Cell::Text("no".into()),
                    None => Cell::Missing,
                },
            ]);
        }
        // The condition's means and spreads across its runs, beside them
        // (issue 18 also asks for an across-seed s.d. of CoT within 3 % of
        // the mean).
        let spread = |v: &[f64]| if v.len() > 1 { ms(v) } else { Cell::Missing };
        if finals.len() > 1 {
            rows.push(vec![
                Cell::Text(format!("{label} (mean ± s.d.)")),
                Cell::Missing,
                Cell::Missing,
                spread(&thens),
                spread(&finals),
                spread(&changes),
                Cell::Missing,
            ]);
        }
    }
    Table {
        name: format!("{study}_convergence"),
        caption: format!(
            "{study}: whether each run's CoT has converged: CoT at {CONVERGENCE_SPEED} m/s (the \
             fixed-speed episodes, nominal dynamics) of the last checkpoint at or before 4/5 of \
             training and of the final one, the change, and converged where it is under {}% \
             (converged: {converged} of the {checked} runs with both). A CoT comparison of runs \
             that have not converged compares policies still learning",
            100.0 * CONVERGED_CHANGE
        ),
        columns: vec![
            Column::new("condition", "Condition", 0),
            Column::new("seed", "Seed", 0),
            Column::new("update", "Update", 0),
            Column::new("cot_earlier", "CoT then", 3),
            Column::new("cot_final", "CoT final", 3),
            Column::new("change_pct", "Change [\\%]", 1),
            Column::new("converged", "Converged", 0),
        ],
        rows,
        ..Default::default()
    }
}
