//! The reductions tables and figures share. Seeds are the unit of
//! replication (Sec. IV-D): each seed's episodes are averaged first, then
//! conditions are reported as mean ± s.d. across seeds, and contrasts are
//! paired over seeds.

use crate::results::Inputs;
use crate::results::records::{Selection, by_seed, finite};
use crate::store::StudyEpisode;
use analysis::describe::MeanSd;
use analysis::ttest::{self, Alternative};
use analysis::{bootstrap, speed};
use locomotion::metrics::EpisodeRecord;
use locomotion::stride::{self, PhaseBins};
use std::collections::{BTreeMap, BTreeSet};

/// Bin width of speed-matched comparisons [m/s].
pub const SPEED_BIN: f64 = 0.1;

/// Per-seed means of one condition at one speed.
#[derive(Default)]
pub(crate) struct SeedMeans {
    pub(crate) survival: Vec<f64>,
    pub(crate) tracking: Vec<f64>,
    pub(crate) speed: Vec<f64>,
    pub(crate) cot: BTreeMap<u64, f64>,
    pub(crate) cot_pos: Vec<f64>,
    pub(crate) cot_neg: Vec<f64>,
    pub(crate) symmetry: Vec<f64>,
    pub(crate) positive_ratio: Vec<f64>,
}

impl SeedMeans {
    /// The across-seed mean CoT.
    pub(crate) fn cot_mean(&self) -> Option<f64> {
        mean(&self.cot.values().copied().collect::<Vec<_>>())
    }
}

pub(crate) fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// A record from a JSON object of the fields a test cares about, the
/// others at their defaults (tests of tables and figures).
/// Groups the fixed-speed episodes: (condition, speed in mm/s) → per-seed means.
pub(crate) fn group(episodes: &[StudyEpisode]) -> BTreeMap<(String, i64), SeedMeans> {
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
pub(crate) fn episode_cot(
    episodes: &[StudyEpisode],
) -> BTreeMap<(String, i64), BTreeMap<(u64, i64), f64>> {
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
pub(crate) fn paired_episode_interval(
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

/// Each (condition, seed)'s mean of `value` over its episodes of
/// `selection` that have one.
pub(crate) fn per_seed_mean(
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
pub(crate) fn seed_values(m: &BTreeMap<(String, u64), f64>, id: &str) -> Vec<f64> {
    m.iter()
        .filter(|((c, _), _)| c == id)
        .map(|(_, v)| *v)
        .collect()
}

/// Mean ± s.d. of `xs`; one value has s.d. 0, none gives None.
pub(crate) fn msd(xs: &[f64]) -> Option<MeanSd> {
    match xs.len() {
        0 => None,
        1 => Some(MeanSd {
            mean: xs[0],
            sd: 0.0,
        }),
        _ => analysis::describe::mean_sd(xs).ok(),
    }
}

/// One condition's point of the tilt sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct TiltPoint {
    /// Condition label.
    pub label: String,
    /// θ_init [deg] (0 without the tilted-gravity field).
    pub theta_deg: f64,
    /// W⁺/d [J/m] across seeds.
    pub work_pos_per_m: MeanSd,
    /// (W⁺ + W⁻)/d [J/m].
    pub work_per_m: MeanSd,
    /// Survival over the fixed-speed episodes, across seeds.
    pub survival: MeanSd,
    /// Seeds whose survival is below [`FAILED_SURVIVAL`].
    pub failed: usize,
    /// Seeds.
    pub seeds: usize,
}

/// A seed counts as failed to converge when fewer than half its fixed-speed
/// episodes survive (our reading of Table tilt_sweep's "Failed seeds"; the
/// paper gives no threshold).
pub const FAILED_SURVIVAL: f64 = 0.5;

/// The tilt sweep: per condition, each seed's mean work per metre over its
/// fixed-speed episodes of at least 0.5 m, then mean ± s.d. across seeds.
pub fn tilt_sweep_data(
    labels: &[(String, String)],
    tilts: &BTreeMap<String, f64>,
    episodes: &[StudyEpisode],
) -> Vec<TiltPoint> {
    let groups = by_seed(episodes, Selection::FixedSpeed);
    let mut out = Vec::new();
    for (id, label) in labels {
        let (mut wp, mut w, mut surv) = (Vec::new(), Vec::new(), Vec::new());
        for ((c, _), recs) in &groups {
            if c != id {
                continue;
            }
            let a: Vec<f64> = recs
                .iter()
                .filter_map(|r| finite(r.metrics.work_pos_per_m))
                .collect();
            let b: Vec<f64> = recs
                .iter()
                .filter_map(|r| finite(r.metrics.work_per_m))
                .collect();
            let alive: Vec<f64> = recs.iter().map(|r| r.survived()).collect();
            if let (Some(a), Some(b), Some(v)) = (mean(&a), mean(&b), mean(&alive)) {
                wp.push(a);
                w.push(b);
                surv.push(v);
            }
        }
        if let (Some(theta), Some(a), Some(b), Some(v)) =
            (tilts.get(id), msd(&wp), msd(&w), msd(&surv))
        {
            out.push(TiltPoint {
                label: label.clone(),
                theta_deg: *theta,
                work_pos_per_m: a,
                work_per_m: b,
                survival: v,
                failed: surv.iter().filter(|v| **v < FAILED_SURVIVAL).count(),
                seeds: wp.len(),
            });
        }
    }
    out
}

/// The phase analysis' input: per (condition, seed) the pooled stride bins
/// of the forward-phase episodes.
pub fn pooled_phase_bins(episodes: &[StudyEpisode]) -> BTreeMap<(String, u64), PhaseBins> {
    let mut out: BTreeMap<(String, u64), PhaseBins> = BTreeMap::new();
    for ((c, seed), recs) in by_seed(episodes, Selection::ForwardPhase) {
        let pool = out.entry((c, seed)).or_default();
        for r in recs {
            pool.merge(&r.summary.phase);
        }
    }
    out
}

/// The speed bins every (condition, seed) with strides has populated:
/// the speed-matched range of App. C.
pub fn common_bins(pools: &BTreeMap<(String, u64), PhaseBins>) -> Vec<usize> {
    let mut common: Option<BTreeSet<usize>> = None;
    for b in pools.values().filter(|b| !b.is_empty()) {
        let p: BTreeSet<usize> = b.populated().into_iter().collect();
        common = Some(match common {
            None => p,
            Some(c) => c.intersection(&p).copied().collect(),
        });
    }
    common.map(|c| c.into_iter().collect()).unwrap_or_default()
}

/// Table appjoint2's metrics per condition, one per seed with strides, over
/// the speed bins common to every run with strides (returned first).
pub fn phase_metrics_by_seed(
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> (Vec<usize>, Vec<(String, Vec<stride::PhaseMetrics>)>) {
    let pools = pooled_phase_bins(episodes);
    let bins = common_bins(&pools);
    let metrics = labels
        .iter()
        .map(|(id, label)| {
            let m = pools
                .iter()
                .filter(|((c, _), _)| c == id)
                .filter_map(|(_, b)| b.profile(&bins))
                .map(|p| p.metrics())
                .collect();
            (label.clone(), m)
        })
        .collect();
    (bins, metrics)
}

/// One row of Fig. joint_work_share.
#[derive(Clone, Debug, PartialEq)]
pub struct ShareRow {
    /// Condition label (or the human reference).
    pub label: String,
    /// Ankle-pitch, knee and hip-pitch shares [%].
    pub shares: [MeanSd; 3],
}

/// Human walking reference (Farris & Sawicki 2012, cited in Sec. V-F):
/// ankle 40–50 %, knee 14–17 %, hip 40–50 %, as normalised midpoints.
pub fn human_reference() -> ShareRow {
    let mid = [45.0, 15.5, 45.0];
    let total: f64 = mid.iter().sum();
    ShareRow {
        label: "Human walking (reference)".into(),
        shares: mid.map(|m| MeanSd {
            mean: 100.0 * m / total,
            sd: 0.0,
        }),
    }
}

/// The runs (condition, seed) whose forward-command episodes with work
/// shares all lie outside the work shares' speed range (a policy that
/// stands, or one that only runs fast). Such a run populates no bin, and
/// since a speed-matched bin must hold every run, it would leave every
/// condition without shares; the work shares leave it out and say so.
pub fn work_share_runs_outside(episodes: &[StudyEpisode]) -> BTreeSet<(String, u64)> {
    let [lo, hi] = stride::SPEED_RANGE;
    let mut inside: BTreeMap<(String, u64), bool> = BTreeMap::new();
    for e in Selection::forward_commands(episodes).of(episodes) {
        let r = &e.row.record;
        if r.metrics.group_work_shares.is_none() {
            continue;
        }
        let v = r.summary.mean_speed;
        *inside.entry((e.condition.clone(), e.seed)).or_default() |= (lo..=hi).contains(&v);
    }
    inside
        .into_iter()
        .filter(|(_, any)| !any)
        .map(|(run, _)| run)
        .collect()
}

/// Group `g`'s shares (ankle pitch, knee, hip pitch) of the forward-command
/// episodes, speed-matched, without the runs `outside`
/// ([`work_share_runs_outside`]).
fn share_matched(
    episodes: &[StudyEpisode],
    outside: &BTreeSet<(String, u64)>,
    g: usize,
) -> Result<speed::SpeedMatched, analysis::error::AnalysisError> {
    let eps: Vec<speed::Episode> = Selection::forward_commands(episodes)
        .of(episodes)
        .filter(|e| !outside.contains(&(e.condition.clone(), e.seed)))
        .filter_map(|e| {
            let shares = e.row.record.metrics.group_work_shares?;
            Some(speed::Episode {
                condition: e.condition.clone(),
                seed: e.seed,
                speed: finite(Some(e.row.record.summary.mean_speed))?,
                value: finite(Some(shares[g]))?,
            })
        })
        .collect();
    speed::compare(&eps, stride::BIN_WIDTH, Some(stride::SPEED_RANGE))
}

/// Why the work shares compare no condition, where the study has
/// forward-command episodes with shares but no speed bin that every run
/// populates (a seed that falls or runs only slowly): the caption says so
/// rather than leave a table of the human reference alone.
pub fn work_share_gap(episodes: &[StudyEpisode]) -> Option<String> {
    let any = Selection::forward_commands(episodes)
        .of(episodes)
        .any(|e| e.row.record.metrics.group_work_shares.is_some());
    if !any {
        return None;
    }
    share_matched(episodes, &work_share_runs_outside(episodes), 0)
        .err()
        .map(|e| e.to_string())
}

/// Fig. joint_work_share: per-episode shares of the forward commands
/// ([`Selection::forward_commands`]: "the work-share analysis draws its
/// forward commands from the full omnidirectional distribution", Sec.
/// IV-D), speed-matched in 0.1 m/s bins over 0.5–1.4 m/s, per seed, then
/// mean ± s.d. across seeds, leaving out the runs of
/// [`work_share_runs_outside`]. Conditions without a common speed range are
/// left out.
pub fn work_share_data(labels: &[(String, String)], episodes: &[StudyEpisode]) -> Vec<ShareRow> {
    let outside = work_share_runs_outside(episodes);
    let per_group: Vec<Option<speed::SpeedMatched>> = (0..3)
        .map(|g| share_matched(episodes, &outside, g).ok())
        .collect();
    let mut out = Vec::new();
    for (id, label) in labels {
        let shares: Option<Vec<MeanSd>> = per_group
            .iter()
            .map(|m| m.as_ref().and_then(|m| m.per_seed.get(id)))
            .map(|s| s.and_then(|s| msd(&s.values().copied().collect::<Vec<_>>())))
            .collect();
        if let Some(s) = shares {
            out.push(ShareRow {
                label: label.clone(),
                shares: [s[0], s[1], s[2]],
            });
        }
    }
    out.push(human_reference());
    out
}

// ---- drawing ------------------------------------------------------------
