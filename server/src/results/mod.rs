//! A study's results: what its tables and figures are built from, the
//! reductions they share, and the tables and figures by paper section.
//!
//! Data flows one way: `records` selects stored episodes and reads them as
//! typed records, `reduce` averages them per seed and pairs them across
//! conditions, and `tables` and `figures` lay the reductions out; neither of
//! the last two imports the other.

pub mod figures;
pub mod records;
pub mod reduce;
pub mod tables;

use crate::store::StudyEpisode;
use analysis::emergence::Curve;
use locomotion::spec::AmpReward;
use std::collections::BTreeMap;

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
