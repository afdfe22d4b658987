//! The study's tables, built from its stored episodes with `analysis`: the
//! registry [`TABLES`] and the cells every table writes; the tables
//! themselves by paper section.

pub(crate) mod architecture;
pub(crate) mod emergence;
pub(crate) mod forward;
pub(crate) mod hardware;
pub(crate) mod joints;
pub(crate) mod omni;
pub(crate) mod runs;
#[cfg(test)]
mod tests;
pub(crate) mod tilt;

use crate::results::reduce::{SeedMeans, group};
use crate::results::tables::architecture::apparch;
use crate::results::tables::emergence::emergence_table;
use crate::results::tables::forward::{appd1, appd2, cot_vs_baseline, speed_matched, summary};
use crate::results::tables::hardware::hardware;
use crate::results::tables::joints::{joint_phase, work_share};
use crate::results::tables::omni::{
    factorial, omni_direction, omni_forward, push_recovery, sim2real,
};
pub use crate::results::tables::runs::FORWARD_ONLY_LABEL;
use crate::results::tables::runs::{convergence, runs};
use crate::results::tables::tilt::{permanent_tilt, tilt_sweep};
use crate::results::{Inputs, Reads};
use analysis::describe::mean_sd;
use analysis::report::{Cell, Table};
use locomotion::command;
use locomotion::metrics::STUCK_FRACTION;
use locomotion::spec::AmpReward;
use std::collections::BTreeMap;

/// The stuck rule as captions state it ([`EpisodeSummary::stuck`]).
///
/// [`EpisodeSummary::stuck`]: locomotion::EpisodeSummary::stuck
pub fn stuck_rule() -> String {
    format!(
        "stuck = a moving command (|v*| ≥ {} m/s) under which the base travelled under {} m \
         or progressed along the commanded direction by under {} of the commanded distance",
        command::MOVING_SPEED,
        locomotion::metrics::MIN_COT_DISTANCE,
        STUCK_FRACTION
    )
}

/// What a caption says about the AMP conditions' reward mix (Sec. III-E),
/// empty for a study without AMP.
pub(crate) fn amp_note(amp_rewards: &BTreeMap<String, AmpReward>) -> String {
    let mut kinds: Vec<AmpReward> = amp_rewards.values().copied().collect();
    kinds.sort_by_key(|k| k.name());
    kinds.dedup();
    let mix = |k: AmpReward| match k {
        AmpReward::Dt => "r = 0.9 r^task + 0.1 r^AMP Δt (amp_reward = dt)",
        AmpReward::Literal => "r = 0.9 r^task + 0.1 r^AMP (amp_reward = literal)",
    };
    match kinds.as_slice() {
        [] => String::new(),
        [k] => format!(" AMP conditions train on {}.", mix(*k)),
        _ => format!(
            " AMP conditions differ in their reward mix: {}.",
            amp_rewards
                .iter()
                .map(|(c, k)| format!("{c}: {}", mix(*k)))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    }
}

/// The table a requested name stands for: ours, or one of the paper's
/// names for it (`appf1` → `omni_direction`); None for an unknown name.
pub fn resolve(name: &str) -> Option<&'static TableDef> {
    TABLES
        .iter()
        .find(|t| t.name == name)
        .or_else(|| TABLES.iter().find(|t| t.paper_names.contains(&name)))
}

/// One table: the one place that says its name, the paper's names for
/// it, what it holds, what it reads and how it is built. The list
/// endpoint, name resolution, the OpenAPI enum of table names and a README
/// check are all derived from [`TABLES`].
pub struct TableDef {
    /// Its name (`appd1`).
    pub name: &'static str,
    /// The paper's names for it, where they differ (`appf1`).
    pub paper_names: &'static [&'static str],
    /// What it holds.
    pub description: &'static str,
    /// What it reads.
    pub reads: Reads,
    /// Builds it (None where the study has nothing it needs).
    pub(crate) build: fn(&Context) -> Option<Table>,
}

/// What a table's builder is given: the study, its labels, the inputs, and
/// the per-(condition, speed) seed means, computed once on first use.
pub struct Context<'a> {
    pub(crate) name: &'static str,
    pub(crate) study: &'a str,
    pub(crate) labels: &'a [(String, String)],
    pub(crate) inputs: &'a Inputs<'a>,
    pub(crate) grouped: std::cell::OnceCell<Grouped>,
}

/// Per (condition, commanded speed [mm/s]) the seed means, and the speeds.
pub(crate) type Grouped = (BTreeMap<(String, i64), SeedMeans>, Vec<i64>);

impl Context<'_> {
    fn grouped(&self) -> &Grouped {
        self.grouped.get_or_init(|| {
            let groups = group(self.inputs.episodes);
            let mut speeds: Vec<i64> = groups.keys().map(|(_, v)| *v).collect();
            speeds.sort_unstable();
            speeds.dedup();
            (groups, speeds)
        })
    }

    /// Per (condition, commanded speed [mm/s]) the seed means.
    fn groups(&self) -> &BTreeMap<(String, i64), SeedMeans> {
        &self.grouped().0
    }

    /// The commanded speeds [mm/s] of the fixed-speed episodes, ascending.
    fn speeds(&self) -> &[i64] {
        &self.grouped().1
    }
}

/// Every table a study offers, in the order the list endpoint gives them.
pub const TABLES: &[TableDef] = &[
    TableDef {
        name: "appd1",
        paper_names: &[],
        description: "Table appd1: CoT per condition and commanded speed (mean across seeds; the s.d. in \
         the CSV), significance stars of a two-sided paired t-test over seeds against the \
         first (baseline) condition, and the full method's reduction",
        reads: Reads::Episodes,
        build: |c| {
            Some(appd1(
                c.study,
                c.labels,
                c.groups(),
                c.speeds(),
                c.inputs.full,
            ))
        },
    },
    TableDef {
        name: "appd2",
        paper_names: &[],
        description: "Table appd2: CoT⁺ and CoT⁻ per condition and commanded speed (mean ± s.d. across \
         seeds, the s.d. on a second line)",
        reads: Reads::Episodes,
        build: |c| {
            Some(appd2(
                c.study,
                c.labels,
                c.groups(),
                c.speeds(),
                c.inputs.full,
            ))
        },
    },
    TableDef {
        name: "summary",
        paper_names: &[],
        description: "Per condition and commanded speed: survival, tracking error, realised speed, CoT and \
         its positive/negative split, gait symmetry, positive work ratio W⁺/(W⁺ + W⁻) (mean ± \
         s.d. across seeds)",
        reads: Reads::Episodes,
        build: |c| summary(c.study, c.labels, c.groups(), c.speeds()),
    },
    TableDef {
        name: "runs",
        paper_names: &[],
        description: "Every run on its own, per evaluation protocol and commanded speed (fixed speeds, \
         forward-only): survival, tracking error, realised speed, CoT, CoT⁺, gait symmetry and \
         step events, and whether the run walks like the paper's policies there (survival ≥ \
         0.95, tracking error < 0.10 m/s, symmetry ≥ 0.90)",
        reads: Reads::Episodes,
        build: |c| Some(runs(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "convergence",
        paper_names: &[],
        description: "Whether each run's CoT has converged: CoT at 1.0 m/s of the last checkpoint at or \
         before 4/5 of training and of the final one on the same episodes, the change, and \
         converged where it is under 3 % (issue 18's rule; the paper's runs are 15,000 updates \
         long)",
        reads: Reads::Episodes,
        build: |c| Some(convergence(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "cot_vs_baseline",
        paper_names: &[],
        description: "CoT of each condition against the first (baseline) condition at each commanded speed: \
         reduction, paired t-test over seeds, and a BCa bootstrap interval of the CoT \
         difference over episodes paired by seed and episode",
        reads: Reads::Episodes,
        build: |c| cot_vs_baseline(c.study, c.labels, c.groups(), c.speeds(), c.inputs),
    },
    TableDef {
        name: "speed_matched",
        paper_names: &[],
        description: "CoT speed-matched over the realised-speed range common to all conditions (Sec. IV-D: \
         0.1 m/s bins by realised speed, averaged within bins then across bins with equal \
         weight, per seed; mean ± s.d. across seeds)",
        reads: Reads::Episodes,
        build: |c| speed_matched(c.study, c.labels, c.inputs),
    },
    TableDef {
        name: "emergence",
        paper_names: &[],
        description: "When sustained stepping emerges: first update at which each smoothed criterion is \
         exceeded (fraction of episodes with ≥ 5 step events > 0.99; mean step events > 25, \
         > 50), mean ± s.d. over the seeds that reached it",
        reads: Reads::Curves,
        build: emergence_table,
    },
    TableDef {
        name: "tilt_sweep",
        paper_names: &[],
        description: "Work per metre by initial tilt (Table tilt_sweep): W⁺/d and (W⁺ + W⁻)/d over the \
         fixed-speed episodes, the change against the 5° condition, survival, and seeds whose \
         survival is below 0.5",
        reads: Reads::Episodes,
        build: |c| Some(tilt_sweep(c.study, c.labels, c.inputs)),
    },
    TableDef {
        name: "joint_phase",
        paper_names: &["appjoint2"],
        description: "Phase-resolved sagittal joint-power metrics (Table appjoint2) of the forward-phase \
         episodes: ankle peak and its phase, toe-off, push-off fraction and work, net knee and \
         hip work, knee weight-acceptance work, the touchdown burst, stride period",
        reads: Reads::Episodes,
        build: |c| Some(joint_phase(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "work_share",
        paper_names: &[],
        description: "Shares of positive work among the sagittal ankle-pitch, knee and hip-pitch groups \
         under forward commands (the forward class of the omnidirectional random commands; the \
         forward-only protocol in a forward study), speed-matched over 0.5–1.4 m/s (Fig. \
         joint_work_share)",
        reads: Reads::Episodes,
        build: |c| Some(work_share(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "omni_direction",
        paper_names: &["appf1", "appf2"],
        description: "CoT of the omnidirectional random-command episodes by commanded direction (Tables \
         appf1 and appf2: forward, backward, lateral, walk_turn, all moving; spin and stand \
         excluded), with each condition's reduction against the first and a paired t-test",
        reads: Reads::Episodes,
        build: |c| Some(omni_direction(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "omni_forward",
        paper_names: &["omni"],
        description: "Forward-command evaluation (Table omni) of the forward-class episodes of the \
         omnidirectional random commands (the forward-only protocol in a forward study): CoT \
         speed-matched over 0.5–1.4 m/s, tracking error, stuck rate (mean ± s.d. across seeds)",
        reads: Reads::Episodes,
        build: |c| Some(omni_forward(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "factorial",
        paper_names: &[],
        description: "2 × 2 decomposition of the CoT effect (Table factorial): curriculum alone, motion \
         prior alone, both, the additive prediction and the interaction with its one-sample \
         t-test, raw and speed-matched, in % of the baseline cell per seed, over the forward \
         commands of Table omni",
        reads: Reads::Episodes,
        build: |c| Some(factorial(c.study, c.labels, c.inputs)),
    },
    TableDef {
        name: "permanent_tilt",
        paper_names: &[],
        description: "Table permanent_tilt: per commanded speed, CoT of the first condition and of each \
         other (e.g. the permanent 5° tilt), the CoT change and the changes in tracking error \
         and gait symmetry (across-seed means; CoT over episodes of at least 0.5 m)",
        reads: Reads::Episodes,
        build: |c| Some(permanent_tilt(c.study, c.labels, c.groups(), c.speeds())),
    },
    TableDef {
        name: "sim2real",
        paper_names: &[],
        description: "Table sim2real: the 2 × 2 conditions under deployment conditions in simulation: CoT \
         of the random-command and of the forward-command episodes, tracking error, and per \
         AMP level the reduction of Ours against Baseline",
        reads: Reads::Episodes,
        build: |c| Some(sim2real(c.study, c.labels, c.inputs)),
    },
    TableDef {
        name: "apparch",
        paper_names: &[],
        description: "Table apparch: per condition (framework × policy architecture), CoT, tracking error \
         and stuck rate over the omnidirectional random-command episodes (raw overall-command \
         values, mean ± s.d. across seeds)",
        reads: Reads::Episodes,
        build: |c| Some(apparch(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "push_recovery",
        paper_names: &[],
        description: "Survival under the training pushes at 1.0 m/s (mean ± s.d. across seeds)",
        reads: Reads::Episodes,
        build: |c| Some(push_recovery(c.study, c.labels, c.inputs.episodes)),
    },
    TableDef {
        name: "emergence_vs_baseline",
        paper_names: &[],
        description: "Paired crossing-update ratios (baseline / condition: > 1 is earlier) per criterion, \
         with a paired t-test of the crossing updates over seeds",
        reads: Reads::Curves,
        build: emergence_table,
    },
    TableDef {
        name: "hardware",
        paper_names: &[],
        description: "Table hardware: the imported hardware traversals' CoT by AMP level and commanded \
         direction, Baseline against Ours (the curriculum), pooled over each cell's traversals \
         (total joint work over m g times the total recovered distance), with the change in \
         CoT and CoT⁺ (positive: Ours is more efficient) and the traversal counts and metres",
        reads: Reads::Traversals,
        build: |c| Some(hardware(c.study, c.inputs)),
    },
    TableDef {
        name: "emergence_tilt",
        paper_names: &[],
        description: "The tilt-isolating emergence comparisons (Sec. V-C): for each pair of conditions that \
         differ in the tilted-gravity field alone, paired crossing-update ratios (flat / tilted: \
         > 1 is earlier with the tilt) per criterion, with a paired t-test over seeds",
        reads: Reads::Curves,
        build: emergence_table,
    },
];

/// A number cell, or missing for no (or a non-finite) value.
pub(crate) fn number(v: Option<f64>) -> Cell {
    v.filter(|x| x.is_finite())
        .map(Cell::Number)
        .unwrap_or(Cell::Missing)
}

pub(crate) fn ms(xs: &[f64]) -> Cell {
    mean_sd(xs).map(Cell::MeanSd).unwrap_or(Cell::Missing)
}

/// Builds table `name` (ours or a paper name), or None for an unknown name.
pub fn build(
    name: &str,
    study: &str,
    labels: &[(String, String)],
    inputs: &Inputs,
) -> Option<Table> {
    let def = resolve(name)?;
    let context = Context {
        name: def.name,
        study,
        labels,
        inputs,
        grouped: std::cell::OnceCell::new(),
    };
    let mut table = (def.build)(&context)?;
    table.caption.push_str(&amp_note(inputs.amp_rewards));
    Some(table)
}
