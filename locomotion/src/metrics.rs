//! Evaluation quantities of an episode (Sec. IV-D): the distance
//! travelled, CoT and its split, the 0.5 m rule, gait symmetry, the stuck
//! and tracking rules, the joint groups' work, and the record of an episode
//! that the worker uploads and the server's tables read.

use serde::{Deserialize, Serialize};

use crate::command::{self, MOVING_SPEED};
use crate::task::{COT_MASS, EpisodeSummary, G};

/// The commanded-direction classes of App. F (forward, backward, lateral,
/// walk_turn; spin and stand excluded), defined with the command sampler
/// whose sectors they mirror and used here for each record's `direction`.
pub use crate::command::{DIRECTION_BINS, direction_bin};

/// Episodes that travel less than this [m] have no CoT (Sec. IV-D: "the
/// ratio diverges as d approaches zero"); with a moving command they are
/// stuck instead ([`EpisodeSummary::stuck`]).
pub const MIN_COT_DISTANCE: f64 = 0.5;

/// A moving command is stuck when its progress along the commanded
/// direction falls short of this fraction of the commanded distance. The
/// paper says "fails to make progress" without a number; half the command
/// separates a policy that walks slowly from one that shuffles or stands.
pub const STUCK_FRACTION: f64 = 0.5;

/// The distance travelled d of Sec. IV-D ("the distance travelled in an
/// episode"): the path length of the base in the horizontal plane, summed
/// over control steps. Under a yaw-rate command a robot walks an arc, whose
/// chord (the displacement, kept beside it) can be a small fraction of the
/// path; CoT, the 0.5 m exclusion and the realised speed d / (T Δt) use the
/// path, as the paper does.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathLength {
    start: [f64; 2],
    last: [f64; 2],
    path: f64,
}

impl PathLength {
    /// A path starting at `xy`.
    pub fn start(xy: [f64; 2]) -> Self {
        PathLength {
            start: xy,
            last: xy,
            path: 0.0,
        }
    }

    /// The base reached `xy` at the end of a control step.
    pub fn push(&mut self, xy: [f64; 2]) {
        self.path += (xy[0] - self.last[0]).hypot(xy[1] - self.last[1]);
        self.last = xy;
    }

    /// Path length so far [m].
    pub fn travelled(&self) -> f64 {
        self.path
    }

    /// Straight-line displacement from the start [m].
    pub fn displacement(&self) -> f64 {
        (self.last[0] - self.start[0]).hypot(self.last[1] - self.start[1])
    }
}

impl EpisodeSummary {
    /// Whether the episode travelled far enough for a CoT (the 0.5 m rule).
    pub fn has_cot(&self) -> bool {
        self.distance >= MIN_COT_DISTANCE
    }

    /// CoT = (W⁺ + W⁻) / (m g d) (Sec. IV-D), None under 0.5 m.
    pub fn cot(&self) -> Option<f64> {
        self.has_cot()
            .then(|| (self.work_pos + self.work_neg) / (COT_MASS * G * self.distance))
    }

    /// CoT⁺ and CoT⁻.
    pub fn cot_split(&self) -> Option<(f64, f64)> {
        self.has_cot().then(|| {
            let d = COT_MASS * G * self.distance;
            (self.work_pos / d, self.work_neg / d)
        })
    }

    /// Positive work ratio W⁺ / (W⁺ + W⁻) (Sec. IV-D); None without work.
    pub fn positive_work_ratio(&self) -> Option<f64> {
        let total = self.work_pos + self.work_neg;
        (total > 0.0).then(|| self.work_pos / total)
    }

    /// Gait symmetry min(T̄_L, T̄_R) / max(T̄_L, T̄_R) (Sec. IV-D); None
    /// when neither foot ever touched down, and when a foot never lifted
    /// and came down again (one stance the whole episode): a robot that
    /// stands has no gait, though its two stances are equally long.
    /// (Summaries stored before the stance counts were kept have none, and
    /// keep the ratio.)
    pub fn gait_symmetry(&self) -> Option<f64> {
        let [l, r] = self.stance_mean;
        let counted = self.stance_count != [0, 0];
        let stepped = self.stance_count.iter().all(|&n| n >= 2);
        (l.max(r) > 0.0 && (stepped || !counted)).then(|| l.min(r) / l.max(r))
    }

    /// Shares of positive work within the three sagittal groups [%]
    /// (ankle pitch, knee, hip pitch; Sec. IV-D), None without any.
    pub fn group_work_shares(&self) -> Option<[f64; 3]> {
        let total: f64 = self.group_work_pos.iter().sum();
        (total > 0.0).then(|| self.group_work_pos.map(|w| 100.0 * w / total))
    }

    /// Work per metre travelled [J/m], over the same ≥ 0.5 m as CoT
    /// (Table tilt_sweep: W⁺/d and (W⁺ + W⁻)/d).
    pub fn per_metre(&self, work: f64) -> Option<f64> {
        self.has_cot().then(|| work / self.distance)
    }

    /// Whether the episode's command moves the base: ‖c_v‖ ≥ 0.3 m/s (App.
    /// F). Spin and stand commands are neither stuck nor tracking.
    pub fn moving_command(&self) -> bool {
        self.command[0].hypot(self.command[1]) >= MOVING_SPEED
    }

    /// Stuck (Sec. IV-D, "fails to make progress"): under a moving
    /// command, the base travelled under 0.5 m (the episodes CoT excludes
    /// are "instead counted in the stuck rate") or progressed along the
    /// commanded direction by less than half the distance the command asked
    /// for ([`STUCK_FRACTION`]). Progress is measured along the command in
    /// the yaw frame, so an arc walked under a turning command counts in
    /// full and a robot walking the wrong way does not. None for spin and
    /// stand commands.
    pub fn stuck(&self) -> Option<bool> {
        self.moving_command()
            .then(|| !self.has_cot() || self.progress < STUCK_FRACTION * self.commanded_distance)
    }

    /// Tracking (Sec. IV-D, "the complementary fraction in which it follows
    /// the commanded direction"): a moving command that is not stuck. None
    /// for spin and stand commands.
    pub fn tracking(&self) -> Option<bool> {
        self.stuck().map(|s| !s)
    }
}

/// One evaluation episode as the worker uploads it and the server stores
/// and reads it: the summary and its derived metrics (Sec. IV-D), computed
/// once, here, and stored as one flat JSON object. Fields added later read
/// as their defaults from older stored records; a record missing a summary
/// field, or holding one of the wrong type, is refused by
/// [`EpisodeRecord::from_json`] with the field's name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// What the episode measured.
    #[serde(flatten)]
    pub summary: EpisodeSummary,
    /// What follows from it.
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
    /// The update of the checkpoint evaluated, where it is not the run's
    /// last (the convergence check's episodes, [`crate::run::CONVERGENCE_PROTOCOL`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_update: Option<u64>,
}

/// The derived metrics of an [`EpisodeRecord`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EpisodeMetrics {
    /// CoT, None under 0.5 m.
    pub cot: Option<f64>,
    /// CoT⁺.
    pub cot_pos: Option<f64>,
    /// CoT⁻.
    pub cot_neg: Option<f64>,
    /// Gait symmetry, None when no foot touched down.
    pub gait_symmetry: Option<f64>,
    /// W⁺ / (W⁺ + W⁻).
    pub positive_work_ratio: Option<f64>,
    /// [`EpisodeSummary::stuck`].
    pub stuck: Option<bool>,
    /// [`EpisodeSummary::tracking`].
    pub tracking: Option<bool>,
    /// The commanded direction's class ([`command::direction_bin`]:
    /// forward, backward, lateral, walk_turn), None for spin and stand.
    pub direction: Option<String>,
    /// Shares of W⁺ of the sagittal groups (ankle pitch, knee, hip pitch) [%].
    pub group_work_shares: Option<[f64; 3]>,
    /// W⁺/d [J/m].
    pub work_pos_per_m: Option<f64>,
    /// (W⁺ + W⁻)/d [J/m].
    pub work_per_m: Option<f64>,
    /// The study's tracking error (Sec. IV-D): the sagittal form for the
    /// forward study, the planar form for the omnidirectional one.
    pub tracking_error: f64,
}

impl EpisodeRecord {
    /// The record of `summary`; `sagittal` picks the forward study's form of
    /// the tracking error.
    pub fn new(summary: EpisodeSummary, sagittal: bool) -> EpisodeRecord {
        let finite = |x: Option<f64>| x.filter(|v| v.is_finite());
        let split = summary.cot_split();
        let metrics = EpisodeMetrics {
            cot: finite(summary.cot()),
            cot_pos: finite(split.map(|s| s.0)),
            cot_neg: finite(split.map(|s| s.1)),
            gait_symmetry: finite(summary.gait_symmetry()),
            positive_work_ratio: finite(summary.positive_work_ratio()),
            stuck: summary.stuck(),
            tracking: summary.tracking(),
            direction: command::direction_bin(summary.command).map(str::to_string),
            group_work_shares: summary.group_work_shares(),
            work_pos_per_m: finite(summary.per_metre(summary.work_pos)),
            work_per_m: finite(summary.per_metre(summary.work_pos + summary.work_neg)),
            tracking_error: if sagittal {
                summary.tracking_error_x
            } else {
                summary.tracking_error_xy
            },
        };
        EpisodeRecord {
            summary,
            metrics,
            checkpoint_update: None,
        }
    }

    /// Reads a stored or uploaded record, each part on its own so that an
    /// error names the field (`distance: invalid type: string "x", expected
    /// f64`); serde's flattening alone would lose the name of a mistyped
    /// field.
    pub fn from_json(v: &serde_json::Value) -> Result<EpisodeRecord, String> {
        if !v.is_object() {
            return Err("must be a JSON object".into());
        }
        let part = |e: serde_path_to_error::Error<serde_json::Error>| match e.path().to_string() {
            p if p == "." => e.inner().to_string(),
            p => format!("{p}: {}", e.inner()),
        };
        let checkpoint_update =
            match v.get("checkpoint_update") {
                None | Some(serde_json::Value::Null) => None,
                Some(u) => Some(u.as_u64().ok_or_else(|| {
                    format!("checkpoint_update: must be an update number, got {u}")
                })?),
            };
        Ok(EpisodeRecord {
            summary: serde_path_to_error::deserialize(v).map_err(part)?,
            metrics: serde_path_to_error::deserialize(v).map_err(part)?,
            checkpoint_update,
        })
    }

    /// 1 for an episode that lasted its whole length, 0 for one that fell.
    pub fn survived(&self) -> f64 {
        if self.summary.terminated { 0.0 } else { 1.0 }
    }

    /// Whether the episode's command is in the forward class of App. F.
    pub fn forward_class(&self) -> bool {
        self.metrics.direction.as_deref() == Some(command::DIRECTION_BINS[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::stride::{PhaseBin, PhaseBins};

    /// A 20 s episode at 1 m/s along a circle of radius 2 m, commanded
    /// (1 m/s, 0, 0.5 rad/s), tracked perfectly: the summary's accumulators
    /// as the task fills them.
    fn circle_episode() -> EpisodeSummary {
        let (r, v, dt, steps) = (2.0f64, 1.0f64, 0.02f64, 1000usize);
        let at = |k: usize| {
            let phi = v * dt * k as f64 / r;
            [r * phi.sin(), r - r * phi.cos()]
        };
        let mut path = PathLength::start(at(0));
        for k in 1..=steps {
            path.push(at(k));
        }
        EpisodeSummary {
            steps: steps as u32,
            command: [1.0, 0.0, 0.5],
            distance: path.travelled(),
            displacement: path.displacement(),
            mean_speed: path.travelled() / (steps as f64 * dt),
            // In the yaw frame the velocity is (1, 0) all along the arc.
            progress: v * dt * steps as f64,
            commanded_distance: v * dt * steps as f64,
            work_pos: 120.0,
            work_neg: 60.0,
            stance_mean: [0.4, 0.38],
            stance_count: [25, 26],
            ..Default::default()
        }
    }

    #[test]
    fn a_circle_episodes_cot_uses_the_path_not_the_chord() {
        let e = circle_episode();
        // 20 m of path; the chord of 10 rad of a 2 m circle is 4 |sin 5| ≈ 3.84 m.
        assert!((e.distance - 20.0).abs() < 0.01 * 20.0, "{}", e.distance);
        let chord = 4.0 * 5f64.sin().abs();
        assert!((e.displacement - chord).abs() < 0.01, "{}", e.displacement);
        let cot = e.cot().unwrap();
        let want = 180.0 / (COT_MASS * G * 20.0);
        assert!((cot - want).abs() < 0.01 * want, "{cot} vs {want}");
        let (pos, neg) = e.cot_split().unwrap();
        assert!((pos + neg - cot).abs() < 1e-12);
        assert!((e.mean_speed - 1.0).abs() < 0.01);
    }

    /// A robot that stands (each foot one stance of the whole episode) has
    /// no gait symmetry; one that steps has the stance ratio.
    #[test]
    fn a_standing_robot_has_no_gait_symmetry() {
        let walk = circle_episode();
        assert!((walk.gait_symmetry().unwrap() - 0.95).abs() < 1e-12);
        let stand = EpisodeSummary {
            stance_mean: [20.0, 20.0],
            stance_count: [1, 1],
            ..walk.clone()
        };
        assert_eq!(stand.gait_symmetry(), None);
        let hop = EpisodeSummary {
            stance_count: [1, 30],
            ..walk.clone()
        };
        assert_eq!(hop.gait_symmetry(), None, "one foot never stepped");
        // Stored before stance counts existed: the ratio, as then.
        let old = EpisodeSummary {
            stance_count: [0, 0],
            ..walk
        };
        assert!(old.gait_symmetry().is_some());
    }

    #[test]
    fn stuck_and_tracking_follow_progress_along_the_command() {
        // The arc, tracked: progressing all along it.
        let arc = circle_episode();
        assert_eq!((arc.stuck(), arc.tracking()), (Some(false), Some(true)));
        // Standing under a moving command: under 0.5 m, no CoT, stuck.
        let stand = EpisodeSummary {
            distance: 0.3,
            progress: 0.1,
            ..arc.clone()
        };
        assert_eq!(stand.cot(), None);
        assert_eq!((stand.stuck(), stand.tracking()), (Some(true), Some(false)));
        // Walking 20 m the wrong way: far, but no progress.
        let reverse = EpisodeSummary {
            progress: -20.0,
            ..arc.clone()
        };
        assert!(reverse.cot().is_some());
        assert_eq!(reverse.stuck(), Some(true));
        // Slow: 40 % of the commanded distance is stuck, 60 % is not.
        let slow = |f: f64| EpisodeSummary {
            progress: f * arc.commanded_distance,
            ..arc.clone()
        };
        assert_eq!(slow(0.4).stuck(), Some(true));
        assert_eq!(slow(0.6).stuck(), Some(false));
        // A spin command is neither.
        let spin = EpisodeSummary {
            command: [0.1, 0.1, 0.8],
            ..arc
        };
        assert_eq!((spin.stuck(), spin.tracking()), (None, None));
    }

    fn full_record() -> EpisodeRecord {
        let mut e = circle_episode();
        e.group_work_pos = [10.0, 30.0, 60.0];
        e.tracking_error_x = 0.05;
        e.tracking_error_xy = 0.07;
        e.phase = PhaseBins(
            [(
                3,
                PhaseBin {
                    strides: 2,
                    duration: 1.4,
                    ..Default::default()
                },
            )]
            .into(),
        );
        EpisodeRecord::new(e, false)
    }

    /// The worker's record read back as the server reads it: every field.
    #[test]
    fn a_record_round_trips_every_field() {
        let r = full_record();
        assert_eq!(r.metrics.tracking_error, 0.07);
        assert_eq!(r.metrics.direction.as_deref(), Some("walk_turn"));
        assert_eq!(r.metrics.group_work_shares, Some([10.0, 30.0, 60.0]));
        assert_eq!(r.metrics.stuck, Some(false));
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(EpisodeRecord::from_json(&json).unwrap(), r);
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<EpisodeRecord>(&text).unwrap(), r);
        // The convergence check's episodes say which checkpoint they evaluated.
        let earlier = EpisodeRecord {
            checkpoint_update: Some(352),
            ..r
        };
        let json = serde_json::to_value(&earlier).unwrap();
        assert_eq!(json["checkpoint_update"], 352);
        assert_eq!(EpisodeRecord::from_json(&json).unwrap(), earlier);
        let mut bad = json;
        bad["checkpoint_update"] = serde_json::json!("late");
        let e = EpisodeRecord::from_json(&bad).unwrap_err();
        assert!(e.contains("checkpoint_update"), "{e}");
    }

    /// The stored names are an interface (stored rows, the API's JSON, the
    /// dashboard): renaming a field breaks this test, not a table silently.
    #[test]
    fn a_records_stored_names_are_fixed() {
        let json = serde_json::to_value(full_record()).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let want = [
            "command",
            "commanded_distance",
            "cot",
            "cot_neg",
            "cot_pos",
            "direction",
            "displacement",
            "distance",
            "env",
            "episode_return",
            "gait_symmetry",
            "group_work_pos",
            "group_work_shares",
            "mean_speed",
            "phase",
            "positive_work_ratio",
            "progress",
            "stance_count",
            "stance_mean",
            "step_events",
            "steps",
            "stuck",
            "terminated",
            "tracking",
            "tracking_error",
            "tracking_error_x",
            "tracking_error_xy",
            "tracking_error_yaw",
            "tracking_kernel",
            "work_neg",
            "work_per_m",
            "work_pos",
            "work_pos_per_m",
        ];
        assert_eq!(keys, want);
    }

    #[test]
    fn an_older_record_loads_and_a_broken_one_names_its_field() {
        let mut json = serde_json::to_value(full_record()).unwrap();
        let obj = json.as_object_mut().unwrap();
        // Written before these fields existed.
        for k in [
            "progress",
            "commanded_distance",
            "displacement",
            "tracking",
            "phase",
        ] {
            obj.remove(k);
        }
        let old = EpisodeRecord::from_json(&json).unwrap();
        assert_eq!(old.summary.progress, 0.0);
        assert_eq!(old.metrics.tracking, None);
        assert_eq!(old.metrics.cot, full_record().metrics.cot);
        let mut missing = json.clone();
        missing.as_object_mut().unwrap().remove("distance");
        let e = EpisodeRecord::from_json(&missing).unwrap_err();
        assert!(e.contains("`distance`"), "{e}");
        let mut mistyped = json.clone();
        mistyped["work_pos"] = "a lot".into();
        let e = EpisodeRecord::from_json(&mistyped).unwrap_err();
        assert!(e.starts_with("work_pos:"), "{e}");
        let mut mistyped = json;
        mistyped["cot"] = "low".into();
        let e = EpisodeRecord::from_json(&mistyped).unwrap_err();
        assert!(e.starts_with("cot:"), "{e}");
        assert!(EpisodeRecord::from_json(&serde_json::json!([1])).is_err());
    }

    /// Driven once around a circle of radius 2 m at 1 m/s, sampled at 50 Hz:
    /// the path is the circumference (the polygon's error is ~1e-5 here), the
    /// displacement is the chord back to the start, 0.
    #[test]
    fn a_circle_travels_its_circumference_and_returns_home() {
        let (r, v, dt) = (2.0f64, 1.0f64, 0.02f64);
        let period = 2.0 * std::f64::consts::PI * r / v;
        let steps = (period / dt).round() as usize;
        let at = |k: usize| {
            let phi = v * dt * k as f64 / r;
            [3.0 + r * phi.cos(), -1.0 + r * phi.sin()]
        };
        let mut p = PathLength::start(at(0));
        for k in 1..=steps / 4 {
            p.push(at(k));
        }
        // A quarter circle: path πr/2, chord r√2.
        let quarter = std::f64::consts::PI * r / 2.0;
        assert!((p.travelled() - quarter).abs() < 0.01 * quarter);
        assert!((p.displacement() - r * 2f64.sqrt()).abs() < 1e-2);
        for k in steps / 4 + 1..=steps {
            p.push(at(k));
        }
        let circumference = 2.0 * std::f64::consts::PI * r;
        assert!((p.travelled() - circumference).abs() < 0.01 * circumference);
        assert!(p.displacement() < 0.05, "{}", p.displacement());
    }
}
