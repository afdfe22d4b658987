//! Which stored episodes a result reads (the evaluation protocols, Sec.
//! IV-D), and reading them as typed records.

use crate::error::Result;
use crate::results::Inputs;
use crate::store::Store;
use crate::store::StudyEpisode;
use locomotion::command;
use locomotion::metrics::EpisodeRecord;
use std::collections::BTreeMap;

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

/// The omnidirectional random-command protocol, as the worker names it (App. F).
pub const OMNI_RANDOM: &str = "omni_random";
/// The push-recovery protocol, as the worker names it.
pub const PUSH_RECOVERY: &str = "push_recovery";

/// Per (condition, seed): the records of one selection.
pub(crate) fn by_seed(
    episodes: &[StudyEpisode],
    selection: Selection,
) -> BTreeMap<(String, u64), Vec<&EpisodeRecord>> {
    let mut out: BTreeMap<(String, u64), Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in selection.of(episodes) {
        out.entry((e.condition.clone(), e.seed))
            .or_default()
            .push(&e.row.record);
    }
    out
}

/// What a study's tables and figures are built from: its episodes, or its
/// step curves for those that read them, and each condition's θ_init.
pub struct StudyRecords {
    pub(crate) episodes: Vec<StudyEpisode>,
    pub(crate) curves: Vec<(String, u64, u64, analysis::emergence::Curve)>,
    pub(crate) tilts: std::collections::BTreeMap<String, f64>,
    pub(crate) factors: std::collections::BTreeMap<String, (bool, bool)>,
    pub(crate) full: Option<String>,
    pub(crate) tilt_pairs: Vec<(String, String)>,
    pub(crate) amp_rewards: std::collections::BTreeMap<String, locomotion::spec::AmpReward>,
    pub(crate) traversals: Vec<protocol::TraversalRow<locomotion::hardware::Recovery>>,
}

impl StudyRecords {
    /// Reads study `id`'s records: its step curves where `curves` (the
    /// emergence tables and figure), else its episodes.
    pub async fn load(store: &Store, id: i64, curves: bool) -> Result<StudyRecords> {
        let (episodes, curves) = if curves {
            (Vec::new(), store.study_step_curves(id).await?)
        } else {
            (store.study_episodes(id).await?, Vec::new())
        };
        let definition = store.study_definition(id).await?;
        let (tilts, factors) = (definition.tilts(), definition.factors());
        let full = definition.full_method().map(str::to_string);
        let (tilt_pairs, amp_rewards) =
            (definition.tilt_isolating_pairs(), definition.amp_rewards());
        Ok(StudyRecords {
            episodes,
            curves,
            tilts,
            factors,
            full,
            tilt_pairs,
            amp_rewards,
            traversals: store.traversals(id).await?,
        })
    }

    /// The inputs a table or figure is built from.
    pub fn inputs(&self) -> Inputs<'_> {
        Inputs {
            episodes: &self.episodes,
            curves: &self.curves,
            tilts: &self.tilts,
            factors: &self.factors,
            full: self.full.as_deref(),
            tilt_pairs: &self.tilt_pairs,
            amp_rewards: &self.amp_rewards,
            traversals: &self.traversals,
        }
    }
}
