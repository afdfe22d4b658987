//! The study's tables, built from its stored episodes with `analysis`.
//!
//! Seeds are the unit of replication (Sec. IV-D): each seed's episodes are
//! averaged first, then conditions are reported as mean ± s.d. across
//! seeds, and contrasts are paired over seeds.

use std::collections::BTreeMap;

use crate::figures;
use crate::store::StudyEpisode;
use analysis::bootstrap;
use analysis::describe::{mean_sd, percent_change};
use analysis::emergence::{self, CRITERIA, Curve};
use analysis::report::{Cell, Column, RowStyle, SdLayout, Table};
use analysis::speed;
use analysis::ttest::{self, Alternative};
use locomotion::command;
use locomotion::metrics::{EpisodeRecord, STUCK_FRACTION};
use locomotion::spec::AmpReward;
use locomotion::stride::PhaseMetrics;

/// The fixed-speed evaluation protocol's name in episode rows.
pub const FIXED_SPEED: &str = "fixed_speed";
/// The forward-only phase protocol (Sec. IV-D), as the worker names it.
pub const FORWARD_PHASE: &str = "forward_phase";

/// Which stored episodes a table reads (Sec. IV-D); every table's caption
/// names its selection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    /// The fixed commanded forward speeds.
    FixedSpeed,
    /// The forward-only protocol, v_x* ~ U(0.4, 1.6) m/s, v_y* = ω* = 0:
    /// the phase-resolved analysis (Table appjoint2, Fig. joint_power_phase).
    ForwardPhase,
    /// Every episode of the omnidirectional random-command protocol.
    OmniRandom,
    /// The forward-class episodes of the omnidirectional random-command
    /// protocol (App. F bins): Table omni, Table factorial, the work shares
    /// and `sim2real`'s forward column ("the work-share analysis draws its
    /// forward commands from the full omnidirectional distribution").
    OmniForward,
}

impl Selection {
    /// Whether episode `e` belongs to the selection.
    pub fn admits(self, e: &StudyEpisode) -> bool {
        match self {
            Selection::FixedSpeed => e.row.protocol == FIXED_SPEED,
            Selection::ForwardPhase => e.row.protocol == FORWARD_PHASE,
            Selection::OmniRandom => e.row.protocol == OMNI_RANDOM,
            Selection::OmniForward => e.row.protocol == OMNI_RANDOM && e.row.record.forward_class(),
        }
    }

    /// The selected episodes.
    pub fn of(self, episodes: &[StudyEpisode]) -> impl Iterator<Item = &StudyEpisode> {
        episodes.iter().filter(move |e| self.admits(e))
    }

    /// The forward commands of the omnidirectional tables: the
    /// omnidirectional protocol's forward class, or, in a study without
    /// omnidirectional episodes (the forward study), the forward-only
    /// protocol, whose commands are all forward.
    pub fn forward_commands(episodes: &[StudyEpisode]) -> Selection {
        if episodes.iter().any(|e| e.row.protocol == OMNI_RANDOM) {
            Selection::OmniForward
        } else {
            Selection::ForwardPhase
        }
    }

    /// What a caption says about the selection.
    pub fn describe(self) -> String {
        match self {
            Selection::FixedSpeed => "episodes at fixed commanded forward speeds".into(),
            Selection::ForwardPhase => {
                "forward-only protocol episodes (v_x* ~ U(0.4, 1.6) m/s, v_y* = ω* = 0)".into()
            }
            Selection::OmniRandom => "omnidirectional random-command episodes".into(),
            Selection::OmniForward => format!(
                "forward-class episodes of the omnidirectional random-command protocol \
                 (|v*| ≥ {} m/s within {}° of +x, |ω*| < {} rad/s)",
                command::MOVING_SPEED,
                command::SAGITTAL_SECTOR_DEG,
                command::TURN_RATE
            ),
        }
    }
}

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
fn amp_note(amp_rewards: &BTreeMap<String, AmpReward>) -> String {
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

/// Bin width of speed-matched comparisons [m/s].
pub const SPEED_BIN: f64 = 0.1;

/// What tables are built from: a study's episodes and its runs' step curves
/// (condition, seed, updates of the run, curve).
pub struct Inputs<'a> {
    /// Episodes of succeeded runs.
    pub episodes: &'a [StudyEpisode],
    /// Step statistics of succeeded runs.
    pub curves: &'a [(String, u64, u64, Curve)],
    /// θ_init per condition [deg], 0 without the tilted-gravity field.
    pub tilts: &'a BTreeMap<String, f64>,
    /// Per condition its 2 × 2 factors: (PDW-inspired curriculum, AMP).
    pub factors: &'a BTreeMap<String, (bool, bool)>,
    /// The full method's condition (tilt, band and positive-work penalty
    /// together), which Tables appd1 and appd2 set in bold and appd1
    /// compares with the baseline; None when the study has none.
    pub full: Option<&'a str>,
    /// The tilt-isolating pairs (flat condition, tilted condition): two
    /// conditions that differ in the tilted-gravity field alone (Sec. V-C:
    /// Slope + VB against Flat + VB, Slope + VB + PW against Flat + VB + PW).
    pub tilt_pairs: &'a [(String, String)],
    /// How each AMP condition scales r^AMP (`amp_reward`); empty without AMP.
    pub amp_rewards: &'a BTreeMap<String, AmpReward>,
    /// Hardware traversals imported with the study (Table hardware).
    pub traversals: &'a [protocol::TraversalRow<locomotion::hardware::Recovery>],
}

/// The table a requested name stands for: ours, or one of the paper's
/// names for it (`appf1` → `omni_direction`); None for an unknown name.
pub fn resolve(name: &str) -> Option<&'static TableDef> {
    TABLES
        .iter()
        .find(|t| t.name == name)
        .or_else(|| TABLES.iter().find(|t| t.paper_names.contains(&name)))
}

/// What a table is built from (beyond the study's condition labels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reads {
    /// The evaluation episodes of the study's succeeded runs.
    Episodes,
    /// The training curves of its runs (the emergence tables).
    Curves,
    /// The hardware traversals imported with it.
    Traversals,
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
    build: fn(&Context) -> Option<Table>,
}

/// What a table's builder is given: the study, its labels, the inputs, and
/// the per-(condition, speed) seed means, computed once on first use.
pub struct Context<'a> {
    name: &'static str,
    study: &'a str,
    labels: &'a [(String, String)],
    inputs: &'a Inputs<'a>,
    grouped: std::cell::OnceCell<Grouped>,
}

/// Per (condition, commanded speed [mm/s]) the seed means, and the speeds.
type Grouped = (BTreeMap<(String, i64), SeedMeans>, Vec<i64>);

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

/// Per-seed means of one condition at one speed.
#[derive(Default)]
struct SeedMeans {
    survival: Vec<f64>,
    tracking: Vec<f64>,
    speed: Vec<f64>,
    cot: BTreeMap<u64, f64>,
    cot_pos: Vec<f64>,
    cot_neg: Vec<f64>,
    symmetry: Vec<f64>,
    positive_ratio: Vec<f64>,
}

impl SeedMeans {
    /// The across-seed mean CoT.
    fn cot_mean(&self) -> Option<f64> {
        mean(&self.cot.values().copied().collect::<Vec<_>>())
    }
}

fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// A record from a JSON object of the fields a test cares about, the
/// others at their defaults (tests of tables and figures).
#[cfg(test)]
pub(crate) fn typed(fields: serde_json::Value) -> EpisodeRecord {
    let mut v = serde_json::to_value(EpisodeRecord::default()).expect("a record serialises");
    if let (Some(base), serde_json::Value::Object(over)) = (v.as_object_mut(), fields) {
        base.extend(over);
    }
    serde_json::from_value(v).expect("a test record reads as EpisodeRecord")
}

/// A finite value of an optional metric.
pub(crate) fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite())
}

/// Groups the fixed-speed episodes: (condition, speed in mm/s) → per-seed means.
fn group(episodes: &[StudyEpisode]) -> BTreeMap<(String, i64), SeedMeans> {
    let mut by_seed: BTreeMap<(String, i64, u64), Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in Selection::FixedSpeed.of(episodes) {
        let speed_mm = (e.row.speed * 1000.0).round() as i64;
        by_seed
            .entry((e.condition.clone(), speed_mm, e.seed))
            .or_default()
            .push(&e.row.record);
    }
    let mut out: BTreeMap<(String, i64), SeedMeans> = BTreeMap::new();
    for ((cond, speed, seed), recs) in by_seed {
        let g = out.entry((cond, speed)).or_default();
        let all = |k: fn(&EpisodeRecord) -> Option<f64>| -> Vec<f64> {
            recs.iter().filter_map(|r| finite(k(r))).collect()
        };
        let alive: Vec<f64> = recs.iter().map(|r| r.survived()).collect();
        g.survival.extend(mean(&alive));
        g.tracking
            .extend(mean(&all(|r| Some(r.metrics.tracking_error))));
        g.speed.extend(mean(&all(|r| Some(r.summary.mean_speed))));
        if let Some(c) = mean(&all(|r| r.metrics.cot)) {
            g.cot.insert(seed, c);
        }
        g.cot_pos.extend(mean(&all(|r| r.metrics.cot_pos)));
        g.cot_neg.extend(mean(&all(|r| r.metrics.cot_neg)));
        g.symmetry.extend(mean(&all(|r| r.metrics.gait_symmetry)));
        g.positive_ratio
            .extend(mean(&all(|r| r.metrics.positive_work_ratio)));
    }
    out
}

/// Resamples of the episode bootstraps in the tables (scipy's default).
pub const EPISODE_RESAMPLES: usize = 9999;

/// Each fixed-speed episode's CoT: (condition, speed in mm/s) → (seed,
/// episode) → CoT; episodes under 0.5 m have none.
fn episode_cot(episodes: &[StudyEpisode]) -> BTreeMap<(String, i64), BTreeMap<(u64, i64), f64>> {
    let mut out: BTreeMap<(String, i64), BTreeMap<(u64, i64), f64>> = BTreeMap::new();
    for e in Selection::FixedSpeed.of(episodes) {
        if let Some(cot) = finite(e.row.record.metrics.cot) {
            let speed_mm = (e.row.speed * 1000.0).round() as i64;
            out.entry((e.condition.clone(), speed_mm))
                .or_default()
                .insert((e.seed, e.row.episode), cot);
        }
    }
    out
}

/// The 95% BCa interval of mean(a − b) over the episodes both have. An
/// evaluation episode's reset and command draws come from the run's seed
/// and the episode's index alone, so equal (seed, episode) keys of two
/// conditions are the same trial: the paired bootstrap of the differences.
fn paired_episode_interval(
    a: Option<&BTreeMap<(u64, i64), f64>>,
    b: Option<&BTreeMap<(u64, i64), f64>>,
) -> Option<bootstrap::Interval> {
    let (a, b) = (a?, b?);
    let (x, y): (Vec<f64>, Vec<f64>) = a
        .iter()
        .filter_map(|(k, v)| b.get(k).map(|w| (*v, *w)))
        .unzip();
    let settings = bootstrap::Settings {
        method: bootstrap::Method::Bca,
        resamples: EPISODE_RESAMPLES,
        confidence: 0.95,
        seed: 0,
    };
    bootstrap::paired_difference(&x, &y, &settings).ok()
}

/// A number cell, or missing for no (or a non-finite) value.
fn number(v: Option<f64>) -> Cell {
    v.filter(|x| x.is_finite())
        .map(Cell::Number)
        .unwrap_or(Cell::Missing)
}

fn ms(xs: &[f64]) -> Cell {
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

/// The emergence tables (their builder tells them apart by name).
fn emergence_table(c: &Context) -> Option<Table> {
    build_emergence(
        c.name,
        c.study,
        c.labels,
        c.inputs.curves,
        c.inputs.tilt_pairs,
    )
}

/// The summary table: per condition and commanded speed, the across-seed
/// mean ± s.d. of survival, tracking error, realised speed, CoT and its
/// split, gait symmetry and the positive-work ratio.
fn summary(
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
fn speed_matched(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Option<Table> {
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
fn cot_vs_baseline(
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
            // Paired over the seeds both conditions have.
            let pairs: Vec<(f64, f64)> = c
                .cot
                .iter()
                .filter_map(|(seed, v)| b.cot.get(seed).map(|bv| (*v, *bv)))
                .collect();
            let (cv, bv): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
            let (bm, cm) = (mean(&bv), mean(&cv));
            let reduction = match (bm, cm) {
                (Some(bm), Some(cm)) => percent_change(bm, cm).ok().map(|p| -p),
                _ => None,
            };
            // One-sided: does the condition lower CoT (Sec. V-A)?
            let test = ttest::paired(&cv, &bv, Alternative::Less, 0.95).ok();
            let interval = paired_episode_interval(
                per_episode.get(&(id.clone(), s)),
                per_episode.get(&(base_id.clone(), s)),
            );
            rows.push(vec![
                Cell::Text(label.clone()),
                Cell::Number(s as f64 / 1000.0),
                Cell::Count(pairs.len() as i64),
                ms(&bv),
                ms(&cv),
                number(reduction),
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
fn speed_heading(mm: i64) -> String {
    format!("{:.1}", mm as f64 / 1000.0)
}

/// The row styles of Tables appd1/appd2: the full method's label in bold.
fn highlight_full(labels: &[(String, String)], full: Option<&str>) -> BTreeMap<usize, RowStyle> {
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
fn appd1(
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
                .and_then(|b| {
                    let (c, b): (Vec<f64>, Vec<f64>) = g
                        .cot
                        .iter()
                        .filter_map(|(seed, v)| b.cot.get(seed).map(|bv| (*v, *bv)))
                        .unzip();
                    ttest::paired(&c, &b, Alternative::TwoSided, 0.95).ok()
                })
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
fn appd2(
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

/// Table permanent_tilt: per commanded speed and condition after the
/// first, the across-seed mean CoT of the first condition and of this one,
/// and the relative changes of CoT, tracking error and gait symmetry
/// (Sec. V-C: 100 (x_cond − x_ref) / x_ref).
fn permanent_tilt(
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

/// One (AMP level, direction) cell of Table hardware and Fig. real (b): the
/// Baseline and Ours conditions' traversals there, pooled.
#[derive(Clone, Debug, PartialEq)]
pub struct HardwareCell {
    /// With the motion prior.
    pub amp: bool,
    /// `forward`, `backward` or `lateral`.
    pub direction: &'static str,
    /// Baseline (no curriculum at this AMP level).
    pub baseline: Pooled,
    /// Ours (the curriculum at this AMP level).
    pub ours: Pooled,
    /// Welch's two-sided p for Baseline's and Ours's per-traversal CoT
    /// differing; None under two traversals a side or without spread.
    pub p_cot: Option<f64>,
    /// The same for CoT⁺.
    pub p_cot_pos: Option<f64>,
}

/// The significance level at which Table hardware sets a Δ in bold.
pub const HARDWARE_BOLD_P: f64 = 0.05;

/// A condition's traversals in one direction, summed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pooled {
    /// Traversals.
    pub count: i64,
    /// Σ (W⁺ + W⁻) [J].
    pub work: f64,
    /// Σ W⁺ [J].
    pub work_pos: f64,
    /// Σ d [m].
    pub distance: f64,
}

impl Pooled {
    /// ΣW / (m g Σd): the paper aggregates its traversals so ("38
    /// traversals and 258 m of measured steady-state walking").
    pub fn cot(&self) -> Option<f64> {
        use locomotion::task::{COT_MASS, G};
        (self.distance > 0.0).then(|| self.work / (COT_MASS * G * self.distance))
    }

    /// ΣW⁺ / (m g Σd).
    pub fn cot_pos(&self) -> Option<f64> {
        use locomotion::task::{COT_MASS, G};
        (self.distance > 0.0).then(|| self.work_pos / (COT_MASS * G * self.distance))
    }
}

/// (Baseline − Ours) / Baseline in %: positive where Ours is more
/// efficient, as Table hardware and Fig. real (b) sign it.
pub fn efficiency_gain(baseline: Option<f64>, ours: Option<f64>) -> Option<f64> {
    match (baseline, ours) {
        (Some(b), Some(o)) if b > 0.0 => Some(100.0 * (b - o) / b),
        _ => None,
    }
}

/// The cells of Table hardware that have traversals, AMP level then
/// direction: Baseline and Ours are the 2 × 2 design's conditions without
/// and with the curriculum at that AMP level.
pub fn hardware_cells(inputs: &Inputs) -> Vec<HardwareCell> {
    let condition_of = |factors: (bool, bool)| {
        inputs
            .factors
            .iter()
            .find(|(_, f)| **f == factors)
            .map(|(id, _)| id.as_str())
    };
    let pooled = |condition: Option<&str>, direction: &str| {
        let mut p = Pooled::default();
        for t in inputs.traversals {
            if Some(t.condition.as_str()) == condition && t.direction == direction {
                p.count += 1;
                p.work += t.recovery.work_pos + t.recovery.work_neg;
                p.work_pos += t.recovery.work_pos;
                p.distance += t.recovery.distance;
            }
        }
        p
    };
    // Each traversal's own CoT (or CoT⁺), for the test across traversals.
    let each = |condition: Option<&str>, direction: &str, pos: bool| -> Vec<f64> {
        inputs
            .traversals
            .iter()
            .filter(|t| Some(t.condition.as_str()) == condition && t.direction == direction)
            .filter_map(|t| {
                finite(if pos {
                    t.recovery.cot_pos
                } else {
                    t.recovery.cot
                })
            })
            .collect()
    };
    let welch = |a: Vec<f64>, b: Vec<f64>| {
        ttest::welch(&a, &b, Alternative::TwoSided, 0.95)
            .ok()
            .map(|t| t.p)
    };
    let mut cells = Vec::new();
    for amp in [false, true] {
        let (base, ours) = (condition_of((false, amp)), condition_of((true, amp)));
        for direction in protocol::TRAVERSAL_DIRECTIONS {
            let cell = HardwareCell {
                amp,
                direction,
                baseline: pooled(base, direction),
                ours: pooled(ours, direction),
                p_cot: welch(each(base, direction, false), each(ours, direction, false)),
                p_cot_pos: welch(each(base, direction, true), each(ours, direction, true)),
            };
            if cell.baseline.count + cell.ours.count > 0 {
                cells.push(cell);
            }
        }
    }
    cells
}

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
fn hardware(study: &str, inputs: &Inputs) -> Table {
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

/// Each (condition, seed)'s mean of `value` over its episodes of
/// `selection` that have one.
fn per_seed_mean(
    episodes: &[StudyEpisode],
    selection: Selection,
    value: fn(&EpisodeRecord) -> Option<f64>,
) -> BTreeMap<(String, u64), f64> {
    let mut per: BTreeMap<(String, u64), Vec<f64>> = BTreeMap::new();
    for e in selection.of(episodes) {
        if let Some(v) = finite(value(&e.row.record)) {
            per.entry((e.condition.clone(), e.seed))
                .or_default()
                .push(v);
        }
    }
    per.into_iter()
        .filter_map(|(k, v)| mean(&v).map(|m| (k, m)))
        .collect()
}

/// Condition `id`'s per-seed values of a [`per_seed_mean`] map.
fn seed_values(m: &BTreeMap<(String, u64), f64>, id: &str) -> Vec<f64> {
    m.iter()
        .filter(|((c, _), _)| c == id)
        .map(|(_, v)| *v)
        .collect()
}

/// Table sim2real (Sec. V-E): the four conditions of the 2 × 2 design
/// under deployment conditions in simulation: CoT over the random-command
/// episodes and over the forward-command ones, and the tracking error of
/// the random commands (mean ± s.d. across seeds); per AMP level the row
/// Δ = 100 (Baseline − Ours) / Baseline of the across-seed means, positive
/// where the curriculum lowers the value, as the paper prints it.
fn sim2real(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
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

/// Table apparch: raw overall-command values of the omnidirectional
/// random-command episodes per condition: each seed's mean CoT (episodes of
/// at least 0.5 m), tracking error and stuck fraction (moving commands),
/// then mean ± s.d. across seeds.
fn apparch(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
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

/// The omnidirectional random-command protocol, as the worker names it (App. F).
pub const OMNI_RANDOM: &str = "omni_random";
/// The push-recovery protocol, as the worker names it.
pub const PUSH_RECOVERY: &str = "push_recovery";

/// Tables appf1 and appf2: per direction bin and condition, each seed's
/// mean CoT over its binned episodes, then mean ± s.d. across seeds; the
/// reduction against the first condition, paired over seeds.
fn omni_direction(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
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
                let pairs: Vec<(f64, f64)> = means
                    .iter()
                    .filter_map(|(seed, v)| base.get(seed).map(|b| (*v, *b)))
                    .collect();
                let (c, b): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
                let red = match (mean(&b), mean(&c)) {
                    (Some(b), Some(c)) => percent_change(b, c).ok().map(|x| -x),
                    _ => None,
                };
                (
                    red,
                    ttest::paired(&c, &b, Alternative::Less, 0.95)
                        .ok()
                        .map(|t| t.p),
                )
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
fn forward_cot(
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
fn omni_forward(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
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
fn factorial(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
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
fn push_recovery(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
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

/// Table tilt_sweep.
fn tilt_sweep(study: &str, labels: &[(String, String)], inputs: &Inputs) -> Table {
    let points = figures::tilt_sweep_data(labels, inputs.tilts, inputs.episodes);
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
            figures::FAILED_SURVIVAL
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// Table appjoint2, one row per condition.
fn joint_phase(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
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
    let (bins, by_condition) = figures::phase_metrics_by_seed(labels, episodes);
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
fn work_share(study: &str, labels: &[(String, String)], episodes: &[StudyEpisode]) -> Table {
    let columns = vec![
        Column::new("condition", "Condition", 0),
        Column::mean_sd("ankle_pitch_pct", "Ankle pitch [\\%]", 1),
        Column::mean_sd("knee_pct", "Knee [\\%]", 1),
        Column::mean_sd("hip_pitch_pct", "Hip pitch [\\%]", 1),
    ];
    let selection = Selection::forward_commands(episodes);
    let rows = figures::work_share_data(labels, episodes)
        .into_iter()
        .map(|r| {
            let mut row = vec![Cell::Text(r.label)];
            row.extend(r.shares.iter().map(|m| Cell::MeanSd(*m)));
            row
        })
        .collect();
    Table {
        name: format!("{study}_work_share"),
        caption: format!(
            "{study}: shares of positive work within the sagittal ankle-pitch, knee and hip-pitch \
             groups (left + right) of the {}, speed-matched in 0.1 m/s bins over 0.5–1.4 m/s \
             per seed (mean ± s.d. across seeds); the human row gives the normalised midpoints \
             of the walking ranges of Farris and Sawicki (2012)",
            selection.describe()
        ),
        columns,
        rows,
        ..Default::default()
    }
}

/// One condition's crossing updates: (id, label, per seed the crossing of
/// each criterion, smoothing window).
type ConditionCrossings = (String, String, BTreeMap<u64, [Option<u64>; 3]>, usize);

/// Per condition, the crossing update of each criterion per seed.
fn crossings_by_condition(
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
fn ratio_rows(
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

fn build_emergence(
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

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::EpisodeRow;
    use serde_json::json;

    fn ep(condition: &str, seed: u64, speed: f64, i: i64, cot: f64, fell: bool) -> StudyEpisode {
        StudyEpisode {
            condition: condition.into(),
            seed,
            row: EpisodeRow {
                protocol: FIXED_SPEED.into(),
                speed,
                episode: i,
                record: typed(json!({
                    "terminated": fell, "tracking_error": 0.1, "mean_speed": speed,
                    "cot": cot, "cot_pos": cot * 0.6, "cot_neg": cot * 0.4,
                    "gait_symmetry": 0.9, "positive_work_ratio": 0.6,
                })),
            },
        }
    }

    fn labels() -> Vec<(String, String)> {
        vec![
            ("flat".into(), "Flat".into()),
            ("pdw".into(), "Slope + VB + PW".into()),
        ]
    }

    #[test]
    fn summary_averages_seeds_first_then_reports_mean_and_sd() {
        // Seed 1 has two episodes (CoT 0.4 and 0.6 → 0.5), seed 2 one (0.7):
        // across seeds mean 0.6, s.d. √0.02.
        let eps = vec![
            ep("flat", 1, 1.0, 0, 0.4, false),
            ep("flat", 1, 1.0, 1, 0.6, true),
            ep("flat", 2, 1.0, 0, 0.7, false),
        ];
        let t = build(
            "summary",
            "forward",
            &labels(),
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &BTreeMap::new(),
                factors: &BTreeMap::new(),
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            },
        )
        .unwrap();
        assert_eq!(t.rows.len(), 1);
        let row = &t.rows[0];
        assert_eq!(row[0], Cell::Text("Flat".into()));
        assert_eq!(row[2], Cell::Count(2));
        let Cell::MeanSd(cot) = &row[6] else {
            panic!("{row:?}")
        };
        assert!((cot.mean - 0.6).abs() < 1e-12 && (cot.sd - 0.02f64.sqrt()).abs() < 1e-12);
        // Survival per seed: 0.5 and 1.0.
        let Cell::MeanSd(surv) = &row[3] else {
            panic!()
        };
        assert!((surv.mean - 0.75).abs() < 1e-12);
        assert_eq!(
            row[10],
            Cell::MeanSd(analysis::describe::MeanSd { mean: 0.6, sd: 0.0 })
        );
    }

    #[test]
    fn cot_vs_baseline_pairs_seeds_and_reports_the_reduction() {
        let mut eps = Vec::new();
        for (seed, base, new) in [(1, 0.60, 0.54), (2, 0.62, 0.55), (3, 0.58, 0.53)] {
            eps.push(ep("flat", seed, 1.0, 0, base, false));
            eps.push(ep("pdw", seed, 1.0, 0, new, false));
        }
        let t = build(
            "cot_vs_baseline",
            "forward",
            &labels(),
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &BTreeMap::new(),
                factors: &BTreeMap::new(),
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            },
        )
        .unwrap();
        assert_eq!(t.rows.len(), 1);
        let r = &t.rows[0];
        assert_eq!(r[2], Cell::Count(3));
        let Cell::Number(red) = r[5] else { panic!() };
        assert!(
            (red - 100.0 * (0.60 - 1.62 / 3.0) / 0.60).abs() < 1e-9,
            "{red}"
        );
        let Cell::Number(p) = r[7] else { panic!() };
        assert!(p < 0.05, "{p}");
        assert!(
            build(
                "nope",
                "forward",
                &labels(),
                &Inputs {
                    episodes: &eps,
                    curves: &[],
                    tilts: &BTreeMap::new(),
                    factors: &BTreeMap::new(),
                    full: None,
                    tilt_pairs: &[],
                    amp_rewards: &BTreeMap::new(),
                    traversals: &[],
                }
            )
            .is_none()
        );
    }

    fn inputs<'a>(eps: &'a [StudyEpisode], full: Option<&'a str>) -> Inputs<'a> {
        static NONE: std::sync::LazyLock<BTreeMap<String, f64>> =
            std::sync::LazyLock::new(BTreeMap::new);
        static NO_FACTORS: std::sync::LazyLock<BTreeMap<String, (bool, bool)>> =
            std::sync::LazyLock::new(BTreeMap::new);
        static NO_AMP: BTreeMap<String, AmpReward> = BTreeMap::new();
        Inputs {
            episodes: eps,
            curves: &[],
            tilts: &NONE,
            factors: &NO_FACTORS,
            full,
            tilt_pairs: &[],
            amp_rewards: &NO_AMP,
            traversals: &[],
        }
    }

    #[test]
    fn cot_vs_baseline_bootstraps_the_episode_differences_paired_by_seed_and_episode() {
        let mut eps = Vec::new();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for seed in [1, 2] {
            for i in 0..6 {
                let base = 0.60 + 0.01 * i as f64 + 0.003 * seed as f64;
                let new = base - 0.04 + 0.005 * ((i * 7 + seed as i64) % 3) as f64;
                eps.push(ep("flat", seed, 1.0, i, base, false));
                eps.push(ep("pdw", seed, 1.0, i, new, false));
                a.push(new);
                b.push(base);
            }
        }
        // An episode only one condition has is not paired.
        eps.push(ep("pdw", 3, 1.0, 0, 0.1, false));
        let t = build("cot_vs_baseline", "forward", &labels(), &inputs(&eps, None)).unwrap();
        let settings = bootstrap::Settings {
            method: bootstrap::Method::Bca,
            resamples: EPISODE_RESAMPLES,
            confidence: 0.95,
            seed: 0,
        };
        let want = bootstrap::paired_difference(&a, &b, &settings).unwrap();
        let r = &t.rows[0];
        assert_eq!(r[9], Cell::Number(want.low), "{r:?}");
        assert_eq!(r[10], Cell::Number(want.high));
        assert!(want.low < want.estimate && want.estimate < want.high && want.high < 0.0);
        assert!(t.data_csv().starts_with(
            "condition,speed,pairs,baseline_cot_mean,baseline_cot_sd,cot_mean,cot_sd,\
             reduction_pct,t,p,significance,diff_ci_low,diff_ci_high\n"
        ));
    }

    #[test]
    fn appd1_stars_the_paired_test_and_appends_the_full_methods_reduction() {
        let three = [
            ("flat", "Flat (baseline)"),
            ("vb", "Flat + VB"),
            ("pdw", "Slope + VB + PW"),
        ];
        let labels: Vec<(String, String)> = three
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        let mut eps = Vec::new();
        // Per seed (1, 2, 3): the full method is clearly lower at 1.0 m/s,
        // VB is not different; at 2.0 m/s only the baseline and VB exist.
        for (seed, base, vb, full) in [
            (1, 0.60, 0.61, 0.50),
            (2, 0.62, 0.60, 0.53),
            (3, 0.58, 0.59, 0.49),
        ] {
            eps.push(ep("flat", seed, 1.0, 0, base, false));
            eps.push(ep("vb", seed, 1.0, 0, vb, false));
            eps.push(ep("pdw", seed, 1.0, 0, full, false));
            eps.push(ep("flat", seed, 2.0, 0, base + 0.1, false));
            eps.push(ep("vb", seed, 2.0, 0, vb + 0.1, false));
        }
        let t = build("appd1", "forward", &labels, &inputs(&eps, Some("pdw"))).unwrap();
        let p_full = ttest::paired(
            &[0.50, 0.53, 0.49],
            &[0.60, 0.62, 0.58],
            Alternative::TwoSided,
            0.95,
        )
        .unwrap()
        .p;
        assert!(p_full < 0.01 && p_full > 0.001, "{p_full}");
        // Columns: condition, cot_1.0, p_1.0, change_1.0, cot_2.0, p_2.0, change_2.0.
        let Cell::Marked { mark, .. } = &t.rows[2][1] else {
            panic!("{:?}", t.rows[2])
        };
        assert_eq!(mark, "**");
        assert_eq!(t.rows[2][2], Cell::Number(p_full));
        // The baseline is not tested against itself; VB is not significant.
        assert_eq!(t.rows[0][2], Cell::Missing);
        let Cell::Marked { mark, .. } = &t.rows[1][1] else {
            panic!()
        };
        assert_eq!(mark, "");
        assert_eq!(t.rows[2][4], Cell::Missing);
        // The summary row: 100 (0.5067 − 0.6) / 0.6 at 1.0 m/s, none at 2.0;
        // in its own column, and printed under the CoT column by LaTeX only.
        let Cell::Percent(change) = t.rows[3][3] else {
            panic!("{:?}", t.rows[3])
        };
        assert!(
            (change - 100.0 * (1.52 / 3.0 - 0.6) / 0.6).abs() < 1e-9,
            "{change}"
        );
        assert_eq!(
            t.rows[3][1],
            Cell::LatexOnly(Box::new(Cell::Percent(change)))
        );
        assert_eq!(t.rows[3][4], Cell::Missing);
        assert_eq!(t.rows[3][6], Cell::Missing);
        let csv = t.data_csv();
        assert!(
            csv.lines()
                .nth(4)
                .unwrap()
                .starts_with("Full vs. baseline,,,,-15.556,"),
            "{csv}"
        );
        let tex = t.to_latex();
        assert!(
            tex.contains("\\textbf{Slope + VB + PW} & $\\mathbf{0.5067}^{**}$ & --"),
            "{tex}"
        );
        assert!(
            tex.contains("\\textit{Full vs.\\ baseline} & \\textit{$-15.6\\%$}"),
            "{tex}"
        );
        assert!(tex.contains("Condition & 1.0~m/s & 2.0~m/s \\\\"), "{tex}");
        assert!(tex.contains("\\multicolumn{3}{l}"), "{tex}");
        // Without a full method there is no summary row and no bold label.
        let t = build("appd1", "forward", &labels, &inputs(&eps, None)).unwrap();
        assert_eq!(t.rows.len(), 3);
        assert!(!t.to_latex().contains("textbf{Slope"));

        let t = build("appd2", "forward", &labels, &inputs(&eps, Some("pdw"))).unwrap();
        let tex = t.to_latex();
        // ep() splits CoT 60/40 into CoT⁺/CoT⁻; the s.d. is on the next line;
        // at 2.0 m/s the two conditions tie, so neither is bold.
        assert!(tex.contains("Flat (baseline) & $0.3600$ & $0.2400$ & $0.4200$ & $0.2800$ \\\\\n & ${\\pm}0.0120$"), "{tex}");
        assert!(
            tex.contains("\\textbf{Slope + VB + PW} & $\\mathbf{0.3040}$ & $0.2027$ & -- & --"),
            "{tex}"
        );
        assert!(
            t.data_csv()
                .starts_with("condition,cot_pos_1.0_mean,cot_pos_1.0_sd,cot_neg_1.0_mean")
        );
    }

    #[test]
    fn permanent_tilt_reports_relative_changes_against_the_first_condition() {
        let labels = vec![
            ("no-tilt".to_string(), "No tilt".to_string()),
            ("perm".to_string(), "Permanent 5° tilt".to_string()),
        ];
        let mut eps = Vec::new();
        for seed in [1, 2] {
            eps.push(ep("no-tilt", seed, 1.0, 0, 0.44, false));
            let mut e = ep("perm", seed, 1.0, 0, 0.44 * 1.031, false);
            e.row.record.metrics.tracking_error = 0.18;
            e.row.record.metrics.gait_symmetry = Some(0.81);
            eps.push(e);
        }
        let t = build("permanent_tilt", "pt", &labels, &inputs(&eps, None)).unwrap();
        assert_eq!(t.rows.len(), 1);
        let r = &t.rows[0];
        assert_eq!(r[1], Cell::Text("Permanent 5° tilt".into()));
        let pct = |c: &Cell| match c {
            Cell::Percent(x) => *x,
            other => panic!("{other:?}"),
        };
        assert!((pct(&r[4]) - 3.1).abs() < 1e-9, "{r:?}");
        assert!((pct(&r[5]) - 80.0).abs() < 1e-9);
        assert!((pct(&r[6]) + 10.0).abs() < 1e-9);
        let tex = t.to_latex();
        assert!(
            tex.contains(
                "1.0 & Permanent 5$^{\\circ}$ tilt & 0.4400 & 0.4536 & $+3.1\\%$ & $+80.0\\%$ & $-10.0\\%$"
            ),
            "{tex}"
        );
    }

    #[test]
    fn apparch_averages_the_random_command_episodes_per_seed() {
        let labels = vec![
            ("baseline-mlp".to_string(), "Baseline, MLP".to_string()),
            ("ours-mlp".to_string(), "Ours, MLP".to_string()),
        ];
        let mut eps = Vec::new();
        // Seed 1: CoT 0.6 and 0.7 (0.65), one of two stuck; seed 2: 0.55, none stuck.
        for (cond, seed, i, cot, stuck) in [
            ("baseline-mlp", 1, 0, 0.6, true),
            ("baseline-mlp", 1, 1, 0.7, false),
            ("baseline-mlp", 2, 0, 0.55, false),
            ("ours-mlp", 1, 0, 0.5, false),
        ] {
            let mut e = ep(cond, seed, 0.0, i, cot, false);
            e.row.protocol = OMNI_RANDOM.into();
            e.row.record.metrics.stuck = Some(stuck);
            eps.push(e);
        }
        // Fixed-speed episodes are not part of it.
        eps.push(ep("ours-mlp", 1, 1.0, 0, 9.0, false));
        let t = build("apparch", "arch", &labels, &inputs(&eps, None)).unwrap();
        let Cell::MeanSd(cot) = t.rows[0][2] else {
            panic!("{:?}", t.rows[0])
        };
        assert!(
            (cot.mean - 0.6).abs() < 1e-12 && (cot.sd - 0.005f64.sqrt()).abs() < 1e-12,
            "{cot:?}"
        );
        let Cell::MeanSd(stuck) = t.rows[0][4] else {
            panic!()
        };
        assert!((stuck.mean - 0.25).abs() < 1e-12);
        assert_eq!(t.rows[1][1], Cell::Count(1));
        let Cell::MeanSd(cot) = t.rows[1][2] else {
            panic!()
        };
        assert_eq!(cot.mean, 0.5);
        assert!(
            t.to_latex()
                .contains("\\multicolumn{5}{l}{\\footnotesize CoT is the raw")
        );
    }

    #[test]
    fn sim2real_places_the_four_conditions_and_reports_the_curriculums_reduction() {
        let labels: Vec<(String, String)> = [
            ("baseline", "Baseline"),
            ("ours", "Ours"),
            ("baseline-amp", "Baseline + AMP"),
            ("ours-amp", "Ours + AMP"),
        ]
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
        let factors: BTreeMap<String, (bool, bool)> = [
            ("baseline", (false, false)),
            ("ours", (true, false)),
            ("baseline-amp", (false, true)),
            ("ours-amp", (true, true)),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), *v))
        .collect();
        let mut eps = Vec::new();
        for (cond, random, forward) in [
            ("baseline", 0.60, 0.59),
            ("ours", 0.58, 0.56),
            ("baseline-amp", 0.56, 0.54),
            ("ours-amp", 0.48, 0.49),
        ] {
            for seed in [1, 2] {
                let jitter = 0.01 * seed as f64;
                let mut e = ep(cond, seed, 0.0, 0, random + jitter, false);
                e.row.protocol = OMNI_RANDOM.into();
                eps.push(e);
                let mut e = ep(cond, seed, 1.0, 0, forward + jitter, false);
                e.row.protocol = FORWARD_PHASE.into();
                eps.push(e);
            }
        }
        let none = BTreeMap::new();
        let t = build(
            "sim2real",
            "omni",
            &labels,
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &none,
                factors: &factors,
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            },
        )
        .unwrap();
        assert_eq!(t.rows.len(), 6);
        assert_eq!(t.rows[3][0], Cell::Text("Baseline + AMP".into()));
        let Cell::MeanSd(c) = t.rows[4][1] else {
            panic!("{:?}", t.rows[4])
        };
        assert!((c.mean - 0.495).abs() < 1e-12);
        // Δ = 100 (Baseline − Ours) / Baseline of the means: (0.615 − 0.595) / 0.615.
        let Cell::Percent(d) = t.rows[2][1] else {
            panic!("{:?}", t.rows[2])
        };
        assert!((d - 100.0 * 0.02 / 0.615).abs() < 1e-9, "{d}");
        let tex = t.to_latex();
        assert!(tex.contains("\\textit{$+3.3\\%$}"), "{tex}");
        assert!(tex.contains("\\hline\nBaseline + AMP"), "{tex}");
        assert!(
            tex.contains("Ours + AMP & $\\mathbf{0.495{\\pm}0.007}$"),
            "{tex}"
        );
    }

    #[test]
    fn the_papers_table_names_resolve_to_ours() {
        let ours = |n: &str| resolve(n).map(|t| t.name);
        assert_eq!(ours("appf1"), Some("omni_direction"));
        assert_eq!(ours("appf2"), Some("omni_direction"));
        assert_eq!(ours("omni"), Some("omni_forward"));
        assert_eq!(ours("appjoint2"), Some("joint_phase"));
        assert_eq!(ours("appd1"), Some("appd1"));
        assert_eq!(ours("nope"), None);
        // Names are unique, ours and the paper's together, and each builds.
        let mut names = std::collections::BTreeSet::new();
        for t in TABLES {
            for name in std::iter::once(&t.name).chain(t.paper_names) {
                assert!(names.insert(*name), "{name} twice");
                assert_eq!(resolve(name).map(|d| d.name), Some(t.name));
                assert!(
                    build(name, "s", &labels(), &inputs(&[], None)).is_some(),
                    "{name}"
                );
            }
        }
    }

    #[test]
    fn emergence_tables_report_crossings_and_paired_ratios() {
        // 30 updates (window 1); the baseline reaches ≥ 5 steps in all episodes
        // at update 20 (seed 1) and 24 (seed 2), the band condition at 5 and 6.
        let curve = |at: u64| Curve {
            updates: (1..=30).collect(),
            step_events: (1..=30)
                .map(|u| Some(if u >= at { 60.0 } else { 1.0 }))
                .collect(),
            fraction_five_steps: (1..=30)
                .map(|u| Some(if u >= at { 1.0 } else { 0.0 }))
                .collect(),
        };
        let curves = vec![
            ("flat".to_string(), 1, 30, curve(20)),
            ("flat".to_string(), 2, 30, curve(24)),
            ("pdw".to_string(), 1, 30, curve(5)),
            ("pdw".to_string(), 2, 30, curve(6)),
        ];
        let inputs = Inputs {
            episodes: &[],
            curves: &curves,
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        };
        let t = build("emergence", "forward", &labels(), &inputs).unwrap();
        assert_eq!(t.rows.len(), 2);
        let Cell::MeanSd(first) = &t.rows[0][3] else {
            panic!("{:?}", t.rows[0])
        };
        assert_eq!(first.mean, 22.0);
        assert_eq!(t.rows[0][4], Cell::Count(2));
        let r = build("emergence_vs_baseline", "forward", &labels(), &inputs).unwrap();
        assert_eq!(r.rows.len(), 3, "one row per criterion");
        let Cell::MeanSd(ratio) = &r.rows[0][3] else {
            panic!()
        };
        assert!((ratio.mean - (20.0 / 5.0 + 24.0 / 6.0) / 2.0).abs() < 1e-12);
        // The tilt pair (flat, pdw) is the same comparison by name; a pair
        // naming an absent condition gives no rows.
        let pairs = [
            ("flat".to_string(), "pdw".to_string()),
            ("flat".to_string(), "missing".to_string()),
        ];
        let tilt = build(
            "emergence_tilt",
            "forward",
            &labels(),
            &Inputs {
                tilt_pairs: &pairs,
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
                ..inputs
            },
        )
        .unwrap();
        assert_eq!(tilt.rows.len(), 3);
        assert_eq!(tilt.rows[0][3], r.rows[0][3]);
        assert!(matches!(&tilt.rows[0][0], Cell::Text(t) if t.contains(" vs. ")));
    }

    #[test]
    fn speed_matched_cot_uses_the_common_speed_bins() {
        // Realised speeds: flat 0.52, 0.58, 1.02; pdw 0.50, 0.56, 1.45. The
        // common range is [0.52, 1.02]; only its first 0.1 m/s bin holds
        // episodes of both, so each condition is compared there alone:
        // flat (0.60 + 0.62) / 2, pdw 0.50.
        let mut eps = Vec::new();
        for seed in [1, 2] {
            for (i, (cond, v, cot)) in [
                ("flat", 0.52, 0.60),
                ("flat", 0.58, 0.62),
                ("flat", 1.02, 0.80),
                ("pdw", 0.50, 0.40),
                ("pdw", 0.56, 0.50),
                ("pdw", 1.45, 0.90),
            ]
            .into_iter()
            .enumerate()
            {
                let mut e = ep(cond, seed, 1.0, i as i64, cot, false);
                e.row.record.summary.mean_speed = v;
                eps.push(e);
            }
        }
        let inputs = Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        };
        let t = build("speed_matched", "forward", &labels(), &inputs).unwrap();
        assert_eq!(t.rows.len(), 2, "{t:?}");
        let cot = |r: &Vec<Cell>| match &r[5] {
            Cell::MeanSd(m) => m.mean,
            other => panic!("{other:?}"),
        };
        assert!((cot(&t.rows[0]) - 0.61).abs() < 1e-12, "{:?}", t.rows[0]);
        assert!((cot(&t.rows[1]) - 0.50).abs() < 1e-12, "{:?}", t.rows[1]);
        assert_eq!(t.rows[0][4], Cell::Count(1));
    }

    fn record(
        condition: &str,
        seed: u64,
        protocol: &str,
        record: serde_json::Value,
    ) -> StudyEpisode {
        StudyEpisode {
            condition: condition.into(),
            seed,
            row: EpisodeRow {
                protocol: protocol.into(),
                speed: 1.0,
                episode: 0,
                record: typed(record),
            },
        }
    }

    #[test]
    fn tilt_sweep_compares_work_per_metre_with_the_5_degree_condition() {
        let w = |wp: f64, w: f64, fell: bool| json!({"work_pos_per_m": wp, "work_per_m": w, "terminated": fell});
        let eps = vec![
            record("flat", 1, FIXED_SPEED, w(110.0, 150.0, false)),
            record("flat", 2, FIXED_SPEED, w(110.0, 160.0, false)),
            record("pdw", 1, FIXED_SPEED, w(100.0, 140.0, false)),
            // Seed 2 of the 5° condition falls in every episode: failed.
            record("pdw", 2, FIXED_SPEED, w(100.0, 140.0, true)),
        ];
        let tilts = BTreeMap::from([("flat".to_string(), 0.0), ("pdw".to_string(), 5.0)]);
        let t = build(
            "tilt_sweep",
            "sweep",
            &labels(),
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &tilts,
                factors: &BTreeMap::new(),
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            },
        )
        .unwrap();
        assert_eq!(t.rows.len(), 2);
        // (155 − 140) / 140 = +10.71 %.
        let Cell::Number(vs) = t.rows[0][5] else {
            panic!("{:?}", t.rows[0])
        };
        assert!((vs - 100.0 * 15.0 / 140.0).abs() < 1e-9, "{vs}");
        assert_eq!(t.rows[1][5], Cell::Missing);
        assert_eq!(t.rows[1][7], Cell::Text("1/2".into()));
        assert!(
            t.data_csv()
                .starts_with("condition,theta_init,seeds,work_pos_per_m_mean")
        );
    }

    #[test]
    fn joint_phase_and_work_share_tables_have_a_row_per_condition() {
        use locomotion::stride::{BIN_WIDTH, PHASE_POINTS, PhaseBins, SPEED_RANGE, Stride};
        let rec = |ankle_peak: f64| {
            let mut ankle = vec![0.0; PHASE_POINTS];
            ankle[60] = ankle_peak;
            let mut bins = PhaseBins::default();
            bins.add(&Stride {
                duration: 0.4,
                toe_off: 0.65,
                mean_speed: SPEED_RANGE[0] + 3.5 * BIN_WIDTH,
                power: [ankle, vec![-0.5; PHASE_POINTS], vec![1.0; PHASE_POINTS]],
            });
            json!({"phase": bins, "mean_speed": 0.85, "group_work_shares": [10.0, 30.0, 60.0]})
        };
        // Each run walks at 0.8 and 1.2 m/s, so the shares have a common
        // speed range; its strides all fall in the 0.8–0.9 m/s bin.
        let mut eps = Vec::new();
        for (c, seed, peak) in [
            ("flat", 1, 0.2),
            ("flat", 2, 0.4),
            ("pdw", 1, 0.6),
            ("pdw", 2, 0.6),
        ] {
            for v in [0.8, 1.2] {
                let mut r = rec(peak);
                r["mean_speed"] = json!(v);
                eps.push(record(c, seed, FORWARD_PHASE, r));
            }
        }
        let inputs = Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        };
        let t = build("joint_phase", "omni", &labels(), &inputs).unwrap();
        assert_eq!(t.rows.len(), 2);
        let Cell::MeanSd(peak) = t.rows[0][2] else {
            panic!("{:?}", t.rows[0])
        };
        assert!((peak.mean - 0.3).abs() < 1e-12 && (peak.sd - 0.02f64.sqrt()).abs() < 1e-12);
        let Cell::MeanSd(phase) = t.rows[1][3] else {
            panic!()
        };
        assert_eq!((phase.mean, phase.sd), (60.0, 0.0));
        // Net hip work: 1 W/kg over a 0.4 s stride.
        let Cell::MeanSd(hip) = t.rows[0][8] else {
            panic!()
        };
        assert!((hip.mean - 0.4).abs() < 1e-12);
        assert!(t.caption.contains("0.8–0.9 m/s"), "{}", t.caption);
        let w = build("work_share", "omni", &labels(), &inputs).unwrap();
        assert_eq!(w.rows.len(), 3, "two conditions and the human reference");
        let Cell::MeanSd(knee) = w.rows[1][2] else {
            panic!()
        };
        assert!((knee.mean - 30.0).abs() < 1e-12);
    }

    #[test]
    fn omni_direction_bins_cot_by_commanded_direction_and_pools_all_moving() {
        let rec = |dir: Option<&str>, cot: f64| json!({"direction": dir, "cot": cot});
        let mut eps = Vec::new();
        for (c, seed, scale) in [
            ("flat", 1, 1.0),
            ("flat", 2, 1.1),
            ("pdw", 1, 0.9),
            ("pdw", 2, 0.99),
        ] {
            eps.push(record(
                c,
                seed,
                OMNI_RANDOM,
                rec(Some("forward"), 0.5 * scale),
            ));
            eps.push(record(
                c,
                seed,
                OMNI_RANDOM,
                rec(Some("forward"), 0.7 * scale),
            ));
            eps.push(record(
                c,
                seed,
                OMNI_RANDOM,
                rec(Some("lateral"), 0.8 * scale),
            ));
            // Spin/stand (no bin) and other protocols stay out.
            eps.push(record(c, seed, OMNI_RANDOM, rec(None, 9.0)));
            eps.push(record(c, seed, FIXED_SPEED, rec(Some("forward"), 9.0)));
        }
        let t = build(
            "omni_direction",
            "omni",
            &labels(),
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &BTreeMap::new(),
                factors: &BTreeMap::new(),
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            },
        )
        .unwrap();
        let bins: Vec<String> = t
            .rows
            .iter()
            .map(|r| match &r[0] {
                Cell::Text(b) => b.clone(),
                _ => String::new(),
            })
            .collect();
        assert_eq!(
            bins,
            [
                "forward",
                "forward",
                "lateral",
                "lateral",
                "all_moving",
                "all_moving"
            ]
        );
        // Forward, flat: seeds 0.6 and 0.66; pdw is 10 % lower in both seeds.
        assert_eq!(
            (&t.rows[0][2], &t.rows[0][3]),
            (&Cell::Count(2), &Cell::Count(2))
        );
        let Cell::MeanSd(c) = t.rows[0][4] else {
            panic!()
        };
        assert!((c.mean - 0.63).abs() < 1e-12);
        let Cell::Number(red) = t.rows[1][5] else {
            panic!("{:?}", t.rows[1])
        };
        assert!((red - 10.0).abs() < 1e-9, "{red}");
        // All moving pools the three binned episodes of each seed.
        assert_eq!(t.rows[4][3], Cell::Count(3));
    }

    /// Condition labels and 2 × 2 factors, as `build` takes them.
    type Design = (Vec<(String, String)>, BTreeMap<String, (bool, bool)>);

    /// The 2 × 2 design's labels and factors (curriculum, AMP).
    fn two_by_two() -> Design {
        let cells = [
            ("base", "Baseline", (false, false)),
            ("ours", "Ours", (true, false)),
            ("base-amp", "Baseline + AMP", (false, true)),
            ("ours-amp", "Ours + AMP", (true, true)),
        ];
        (
            cells
                .iter()
                .map(|(id, l, _)| (id.to_string(), l.to_string()))
                .collect(),
            cells
                .iter()
                .map(|(id, _, f)| (id.to_string(), *f))
                .collect(),
        )
    }

    /// Lines trimmed and their runs of spaces collapsed: the paper aligns
    /// its columns by hand.
    fn normalised(tex: &str) -> Vec<String> {
        tex.lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
            .filter(|l| !l.is_empty())
            .collect()
    }

    #[test]
    fn table_hardware_reproduces_the_papers_tabular_from_its_numbers() {
        use locomotion::hardware::Recovery;
        use locomotion::task::{COT_MASS, G};
        let (_, factors) = two_by_two();
        // The paper's cells: Baseline's CoT, ΔCoT and ΔCoT⁺ as it prints
        // them (Ours follows), the traversals per side (n = 2–6), and the
        // spread of the traversals about the cell's value: wide where the
        // paper's text calls the difference within the trial-to-trial
        // spread, narrow in the four cells it sets in bold.
        let cells = [
            ("base", "ours", "forward", 0.581, 4.5, 4.1, (2, 3), 0.1),
            ("base", "ours", "backward", 0.614, -1.3, -2.1, (3, 3), 0.1),
            ("base", "ours", "lateral", 0.587, 0.4, -1.9, (4, 3), 0.1),
            (
                "base-amp",
                "ours-amp",
                "forward",
                0.521,
                16.3,
                22.3,
                (3, 3),
                0.005,
            ),
            (
                "base-amp",
                "ours-amp",
                "backward",
                0.499,
                0.1,
                3.0,
                (3, 4),
                0.1,
            ),
            (
                "base-amp",
                "ours-amp",
                "lateral",
                0.489,
                17.0,
                13.1,
                (5, 6),
                0.005,
            ),
        ];
        let mut traversals = Vec::new();
        for (base, ours, direction, b, d, d_pos, (nb, no), spread) in cells {
            let o = b * (1.0 - d / 100.0);
            let (bp, op) = (0.6 * b, 0.6 * b * (1.0 - d_pos / 100.0));
            for (condition, cot, cot_pos, n) in [(base, b, bp, nb), (ours, o, op, no)] {
                for k in 0..n {
                    // Symmetric about the value, so that the pooled CoT is it.
                    let f = 1.0 + spread * (k as f64 - (n - 1) as f64 / 2.0);
                    let mgd = COT_MASS * G * 10.0;
                    traversals.push(protocol::TraversalRow {
                        condition: condition.into(),
                        direction: direction.into(),
                        name: format!("{condition}-{direction}-{k}"),
                        recovery: Recovery {
                            distance: 10.0,
                            work_pos: cot_pos * f * mgd,
                            work_neg: (cot - cot_pos) * f * mgd,
                            cot: Some(cot * f),
                            cot_pos: Some(cot_pos * f),
                            ..Recovery::default()
                        },
                    });
                }
            }
        }
        let inputs = Inputs {
            factors: &factors,
            traversals: &traversals,
            ..inputs(&[], None)
        };
        let t = hardware("hw", &inputs);
        let tex = t.to_latex();
        let a = tex.find("\\begin{tabular}").unwrap();
        let z = tex.find("\\end{tabular}").unwrap() + "\\end{tabular}".len();
        let golden = include_str!("../tests/golden/hardware_tabular.tex");
        assert_eq!(normalised(&tex[a..z]), normalised(golden), "{tex}");
        // The CSV keeps counts, metres and the p-values behind the bold.
        let csv = t.data_csv();
        let header = csv.lines().next().unwrap();
        assert!(header.ends_with(",p_cot,p_cot_pos"), "{header}");
        let row: Vec<&str> = csv.lines().nth(6).unwrap().split(',').collect();
        assert_eq!(&row[..2], ["Yes", "Lateral"], "{csv}");
        assert_eq!(&row[6..8], ["5", "6"], "{csv}");
        assert!(row[10].parse::<f64>().unwrap() < HARDWARE_BOLD_P, "{csv}");
        let no_forward: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
        assert!(no_forward[10].parse::<f64>().unwrap() > 0.5, "{csv}");
    }

    #[test]
    fn factorial_places_conditions_by_their_factors_and_decomposes_per_seed() {
        let (labels, factors) = two_by_two();
        // Per seed the baseline CoT, then −4 % (curriculum), −10 % (AMP) and
        // −17 % (both): additive −14 %, interaction −3 %, in every seed.
        let mut eps = Vec::new();
        for (seed, base) in [(1, 0.60), (2, 0.55), (3, 0.65)] {
            for (c, f) in [
                ("base", 1.0),
                ("ours", 0.96),
                ("base-amp", 0.90),
                ("ours-amp", 0.83),
            ] {
                for v in [0.8, 1.2] {
                    let r = json!({"cot": base * f, "mean_speed": v, "tracking_error": 0.1, "stuck": false});
                    eps.push(record(c, seed, FORWARD_PHASE, r));
                }
            }
        }
        let inputs = Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &factors,
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        };
        let t = build("factorial", "omni", &labels, &inputs).unwrap();
        let expect = [-4.0, -10.0, -17.0, -14.0, -3.0];
        for (row, want) in t.rows.iter().zip(expect) {
            for col in [1, 2] {
                let Cell::MeanSd(m) = row[col] else {
                    panic!("{row:?}")
                };
                assert!((m.mean - want).abs() < 1e-9 && m.sd < 1e-9, "{row:?}");
            }
        }
        assert!(t.caption.contains("over 3 seeds"), "{}", t.caption);
        let o = build("omni_forward", "omni", &labels, &inputs).unwrap();
        assert_eq!(o.rows.len(), 4);
        let Cell::MeanSd(stuck) = o.rows[0][3] else {
            panic!()
        };
        assert_eq!((stuck.mean, stuck.sd), (0.0, 0.0));
    }

    /// Table omni, Table factorial, the work shares and sim2real's forward
    /// column read the forward-class episodes of the omnidirectional
    /// protocol (Sec. IV-D); the forward-only protocol's episodes and the
    /// other classes, here each with the opposite effect, would give other
    /// numbers.
    #[test]
    fn omni_tables_read_the_forward_class_of_the_random_commands() {
        let (labels, factors) = two_by_two();
        let mut eps = Vec::new();
        for (seed, base) in [(1, 0.60), (2, 0.55), (3, 0.65)] {
            for (c, f, shares) in [
                ("base", 1.0, [10.0, 30.0, 60.0]),
                ("ours", 0.96, [10.0, 30.0, 60.0]),
                ("base-amp", 0.90, [20.0, 20.0, 60.0]),
                ("ours-amp", 0.83, [20.0, 20.0, 60.0]),
            ] {
                for v in [0.8, 1.2] {
                    let forward = json!({"cot": base * f, "mean_speed": v, "direction": "forward",
                        "stuck": c == "base-amp", "group_work_shares": shares});
                    eps.push(record(c, seed, OMNI_RANDOM, forward));
                    let lateral = json!({"cot": base / f, "mean_speed": v, "direction": "lateral",
                        "stuck": false, "group_work_shares": [50.0, 25.0, 25.0]});
                    eps.push(record(c, seed, OMNI_RANDOM, lateral));
                    let phase = json!({"cot": base * (2.0 - f), "mean_speed": v, "stuck": false,
                        "group_work_shares": [40.0, 40.0, 20.0]});
                    eps.push(record(c, seed, FORWARD_PHASE, phase));
                }
            }
        }
        let amp = BTreeMap::from([
            ("base-amp".to_string(), AmpReward::Dt),
            ("ours-amp".to_string(), AmpReward::Dt),
        ]);
        let inputs = Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &factors,
            full: None,
            tilt_pairs: &[],
            amp_rewards: &amp,
            traversals: &[],
        };
        let t = build("factorial", "omni", &labels, &inputs).unwrap();
        for (row, want) in t.rows.iter().zip([-4.0, -10.0, -17.0, -14.0, -3.0]) {
            for col in [1, 2] {
                let Cell::MeanSd(m) = row[col] else {
                    panic!("{row:?}")
                };
                assert!((m.mean - want).abs() < 1e-9, "{row:?}");
            }
        }
        assert!(
            t.caption.contains("forward-class episodes"),
            "{}",
            t.caption
        );
        assert!(t.caption.contains("amp_reward = dt"), "{}", t.caption);
        let o = build("omni_forward", "omni", &labels, &inputs).unwrap();
        let cot = |r: usize| match o.rows[r][1] {
            Cell::MeanSd(m) => m.mean,
            ref other => panic!("{other:?}"),
        };
        assert!((cot(1) / cot(0) - 0.96).abs() < 1e-9, "{:?}", o.rows);
        let Cell::MeanSd(stuck) = o.rows[2][3] else {
            panic!()
        };
        assert_eq!(
            stuck.mean, 100.0,
            "only Baseline + AMP's forward episodes are stuck"
        );
        assert!(
            o.caption.contains("forward-class episodes"),
            "{}",
            o.caption
        );
        assert!(
            o.caption
                .contains("progressed along the commanded direction")
        );
        let w = build("work_share", "omni", &labels, &inputs).unwrap();
        let Cell::MeanSd(knee) = w.rows[2][2] else {
            panic!("{:?}", w.rows)
        };
        assert!((knee.mean - 20.0).abs() < 1e-9, "{:?}", w.rows);
        let f = Selection::forward_commands(&eps);
        assert_eq!(f, Selection::OmniForward);
        let sim = per_seed_mean(&eps, f, |r| r.metrics.cot);
        assert!((sim[&("ours".to_string(), 1)] - 0.60 * 0.96).abs() < 1e-12);
        // Without omnidirectional episodes (a forward study) the forward-only
        // protocol stands in, and the caption says so.
        let forward_only: Vec<StudyEpisode> = eps
            .iter()
            .filter(|e| e.row.protocol == FORWARD_PHASE)
            .cloned()
            .collect();
        let inputs = Inputs {
            episodes: &forward_only,
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
            ..inputs
        };
        let t = build("factorial", "forward", &labels, &inputs).unwrap();
        let Cell::MeanSd(m) = t.rows[0][1] else {
            panic!("{:?}", t.rows)
        };
        assert!((m.mean - 4.0).abs() < 1e-9, "{m:?}");
        assert!(t.caption.contains("forward-only protocol"), "{}", t.caption);
        assert!(!t.caption.contains("AMP conditions"), "{}", t.caption);
    }
}
