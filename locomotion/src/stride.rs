//! Joint-level work and phase-resolved sagittal joint power (Sec. IV-D
//! "Joint-Level Work and Phase-Resolved Joint Power", Appendix C).
//!
//! A foot's strides run from one touchdown to its next; each accepted stride
//! is resampled to [`PHASE_POINTS`] phase points and binned by its mean
//! forward speed in [`BIN_WIDTH`] steps over [`SPEED_RANGE`]. An episode
//! keeps per-bin sums ([`PhaseBins`]) so that runs, seeds and conditions can
//! be aggregated later without storing every stride: within bins, then
//! across bins with equal weight, then across seeds.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Phase points per stride: phase resolved to 1 % (App. C).
pub const PHASE_POINTS: usize = 101;
/// Realised-speed range of the phase analysis [m/s] (App. C: 0.5–1.4).
pub const SPEED_RANGE: [f64; 2] = [0.5, 1.4];
/// Speed-bin width [m/s] (App. C).
pub const BIN_WIDTH: f64 = 0.1;
/// Number of speed bins over [`SPEED_RANGE`].
pub const BINS: usize = 9;
/// Accepted stride durations [s] (App. C: 0.20–1.5).
pub const DURATION_RANGE: [f64; 2] = [0.20, 1.5];
/// Accepted single-leg stance fractions (App. C: 0.30–0.95).
pub const STANCE_RANGE: [f64; 2] = [0.30, 0.95];
/// The sagittal joint groups, in the order of every `[_; 3]` here.
pub const GROUPS: [&str; 3] = ["ankle_pitch", "knee", "hip_pitch"];

/// Index of a joint's sagittal group in [`GROUPS`], by its name.
pub fn group_of(joint: &str) -> Option<usize> {
    GROUPS
        .iter()
        .position(|g| joint.ends_with(&format!("{g}_joint")) || joint.ends_with(g))
}

/// One control step of one leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegSample {
    /// Vertical ankle contact.
    pub contact: bool,
    /// Net power of the leg's ankle-pitch, knee and hip-pitch joints over
    /// the step, normalised by the nominal mass [W/kg].
    pub power: [f64; 3],
    /// Forward base speed (yaw frame) [m/s].
    pub speed: f64,
}

/// One accepted stride, touchdown to the same foot's next touchdown.
#[derive(Clone, Debug, PartialEq)]
pub struct Stride {
    /// Duration [s].
    pub duration: f64,
    /// Toe-off as a fraction of the stride: the first non-contact sample.
    pub toe_off: f64,
    /// Mean forward speed over the stride [m/s].
    pub mean_speed: f64,
    /// Phase-normalised power per group [W/kg], [`PHASE_POINTS`] each.
    pub power: [Vec<f64>; 3],
}

/// Per-stride work quantities [J/kg] (App. C: each stride's
/// phase-normalised power integrated over the window and scaled by its own
/// duration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StrideWork {
    /// Positive ankle work in the final 30 % of stance (W⁺_ank,PO).
    pub ankle_push_off: f64,
    /// Positive ankle work over the whole stride.
    pub ankle_positive: f64,
    /// Knee work in the first 15 % of stance (W_knee,WA).
    pub knee_weight_acceptance: f64,
    /// Net knee work over the stride.
    pub knee_net: f64,
    /// Net hip work over the stride.
    pub hip_net: f64,
}

impl StrideWork {
    fn add(&mut self, o: &StrideWork, s: f64) {
        self.ankle_push_off += s * o.ankle_push_off;
        self.ankle_positive += s * o.ankle_positive;
        self.knee_weight_acceptance += s * o.knee_weight_acceptance;
        self.knee_net += s * o.knee_net;
        self.hip_net += s * o.hip_net;
    }
}

/// Value of the piecewise-linear curve (phase grid 0, 0.01, …, 1) at `x`.
fn at(curve: &[f64], x: f64) -> f64 {
    let n = curve.len() - 1;
    let p = (x * n as f64).clamp(0.0, n as f64);
    let i = (p.floor() as usize).min(n - 1);
    let f = p - i as f64;
    curve[i] * (1.0 - f) + curve[i + 1] * f
}

/// ∫ₐᵇ g(curve(φ)) dφ by the trapezoid rule over the grid points inside
/// [a, b] and the interpolated end points.
fn integrate(curve: &[f64], a: f64, b: f64, g: impl Fn(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let n = (curve.len() - 1) as f64;
    let mut xs = vec![a];
    let first = (a * n).floor() as usize + 1;
    let last = (b * n).ceil() as usize;
    xs.extend(
        (first..last)
            .map(|i| i as f64 / n)
            .filter(|x| *x > a && *x < b),
    );
    xs.push(b);
    xs.windows(2)
        .map(|w| 0.5 * (g(at(curve, w[0])) + g(at(curve, w[1]))) * (w[1] - w[0]))
        .sum()
}

impl Stride {
    /// The stride's work quantities (App. C).
    pub fn work(&self) -> StrideWork {
        let t = self.duration;
        let [ankle, knee, hip] = &self.power;
        let pos = |p: f64| p.max(0.0);
        let id = |p: f64| p;
        StrideWork {
            ankle_push_off: t * integrate(ankle, 0.7 * self.toe_off, self.toe_off, pos),
            ankle_positive: t * integrate(ankle, 0.0, 1.0, pos),
            knee_weight_acceptance: t * integrate(knee, 0.0, 0.15 * self.toe_off, id),
            knee_net: t * integrate(knee, 0.0, 1.0, id),
            hip_net: t * integrate(hip, 0.0, 1.0, id),
        }
    }
}

/// The accepted strides of one leg's episode, `dt` apart (App. C): from
/// each touchdown (contact after no contact) to the next; a stride is
/// discarded when its duration is outside [`DURATION_RANGE`] or its stance
/// fraction outside [`STANCE_RANGE`]. Strides never span an episode's
/// ends, since `samples` is one episode.
pub fn strides(samples: &[LegSample], dt: f64) -> Vec<Stride> {
    let touchdowns: Vec<usize> = (1..samples.len())
        .filter(|&i| samples[i].contact && !samples[i - 1].contact)
        .collect();
    let mut out = Vec::new();
    for w in touchdowns.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = b - a;
        let duration = n as f64 * dt;
        let Some(lift) = samples[a..b].iter().position(|s| !s.contact) else {
            continue;
        };
        let toe_off = lift as f64 / n as f64;
        if !(DURATION_RANGE[0]..=DURATION_RANGE[1]).contains(&duration)
            || !(STANCE_RANGE[0]..=STANCE_RANGE[1]).contains(&toe_off)
        {
            continue;
        }
        // Samples a..=b: the next touchdown closes the stride at phase 1.
        let power = std::array::from_fn(|g| {
            (0..PHASE_POINTS)
                .map(|p| {
                    let x = p as f64 / (PHASE_POINTS - 1) as f64 * n as f64;
                    let i = (x.floor() as usize).min(n - 1);
                    let f = x - i as f64;
                    samples[a + i].power[g] * (1.0 - f) + samples[a + i + 1].power[g] * f
                })
                .collect()
        });
        let mean_speed = samples[a..b].iter().map(|s| s.speed).sum::<f64>() / n as f64;
        out.push(Stride {
            duration,
            toe_off,
            mean_speed,
            power,
        });
    }
    out
}

/// The speed bin of a stride's mean speed, if inside [`SPEED_RANGE`].
pub fn speed_bin(speed: f64) -> Option<usize> {
    let x = (speed - SPEED_RANGE[0]) / BIN_WIDTH;
    // The upper end is closed: 1.40 m/s is in the last bin.
    (x >= 0.0 && speed <= SPEED_RANGE[1] + 1e-12).then(|| (x.floor() as usize).min(BINS - 1))
}

/// Sums over the strides of one speed bin.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseBin {
    /// Strides.
    pub strides: u32,
    /// Σ phase-normalised power per group [W/kg].
    pub power: [Vec<f64>; 3],
    /// Σ toe-off fraction.
    pub toe_off: f64,
    /// Σ duration [s].
    pub duration: f64,
    /// Σ per-stride work [J/kg].
    pub work: StrideWork,
}

impl PhaseBin {
    fn add_sums(&mut self, o: &PhaseBin) {
        if self.power[0].is_empty() {
            self.power = std::array::from_fn(|_| vec![0.0; PHASE_POINTS]);
        }
        for (s, p) in self.power.iter_mut().zip(&o.power) {
            for (a, b) in s.iter_mut().zip(p) {
                *a += b;
            }
        }
        self.strides += o.strides;
        self.toe_off += o.toe_off;
        self.duration += o.duration;
        self.work.add(&o.work, 1.0);
    }
}

/// Per-speed-bin stride sums of one episode or of a pool of them. In JSON
/// an object keyed by the bin index as a string.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
#[serde(transparent)]
pub struct PhaseBins(pub BTreeMap<usize, PhaseBin>);

impl<'de> Deserialize<'de> for PhaseBins {
    /// Reads the keys as strings and parses them: inside a flattened record
    /// (`metrics::EpisodeRecord`) serde buffers the object, and its buffer
    /// does not turn a string key into an integer as serde_json does.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = BTreeMap::<String, PhaseBin>::deserialize(d)?;
        raw.into_iter()
            .map(|(k, v)| {
                k.parse::<usize>().map(|k| (k, v)).map_err(|_| {
                    serde::de::Error::custom(format!("phase bin `{k}` is not an index"))
                })
            })
            .collect::<Result<_, _>>()
            .map(PhaseBins)
    }
}

impl PhaseBins {
    /// Whether no stride fell in any bin.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Adds a stride to its speed bin (strides outside the range are ignored).
    pub fn add(&mut self, s: &Stride) {
        let Some(b) = speed_bin(s.mean_speed) else {
            return;
        };
        self.0.entry(b).or_default().add_sums(&PhaseBin {
            strides: 1,
            power: s.power.clone(),
            toe_off: s.toe_off,
            duration: s.duration,
            work: s.work(),
        });
    }

    /// Pools another set of sums into these.
    pub fn merge(&mut self, o: &PhaseBins) {
        for (b, bin) in &o.0 {
            self.0.entry(*b).or_default().add_sums(bin);
        }
    }

    /// The populated bins.
    pub fn populated(&self) -> Vec<usize> {
        self.0
            .iter()
            .filter(|(_, b)| b.strides > 0)
            .map(|(k, _)| *k)
            .collect()
    }

    /// The speed-matched profile over `bins` (each must be populated):
    /// means within each bin, then across bins with equal weight (App. C).
    pub fn profile(&self, bins: &[usize]) -> Option<PhaseProfile> {
        if bins.is_empty() {
            return None;
        }
        let mut power: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; PHASE_POINTS]);
        let (mut toe_off, mut duration, mut work) = (0.0, 0.0, StrideWork::default());
        let w = 1.0 / bins.len() as f64;
        for b in bins {
            let bin = self.0.get(b).filter(|b| b.strides > 0)?;
            let s = w / bin.strides as f64;
            for (acc, p) in power.iter_mut().zip(&bin.power) {
                for (a, x) in acc.iter_mut().zip(p) {
                    *a += s * x;
                }
            }
            toe_off += s * bin.toe_off;
            duration += s * bin.duration;
            work.add(&bin.work, s);
        }
        Some(PhaseProfile {
            power,
            toe_off,
            duration,
            work,
        })
    }
}

/// One policy's speed-matched stride profile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseProfile {
    /// Mean phase-normalised power per group [W/kg].
    pub power: [Vec<f64>; 3],
    /// Mean toe-off fraction.
    pub toe_off: f64,
    /// Mean stride period [s].
    pub duration: f64,
    /// Mean per-stride work [J/kg].
    pub work: StrideWork,
}

/// The metrics of Table appjoint2 for one policy.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseMetrics {
    /// Peak of the mean ankle power [W/kg].
    pub ankle_peak: f64,
    /// Its phase [% of stride].
    pub ankle_peak_phase: f64,
    /// Mean toe-off [% of stride].
    pub toe_off: f64,
    /// Share of positive ankle work in the final 30 % of stance [%].
    pub push_off_fraction: f64,
    /// W⁺_ank,PO [J/kg per stride].
    pub ankle_push_off: f64,
    /// Net knee work [J/kg per stride].
    pub knee_net: f64,
    /// Net hip work [J/kg per stride].
    pub hip_net: f64,
    /// W_knee,WA [J/kg per stride].
    pub knee_weight_acceptance: f64,
    /// The touchdown burst: the knee's absorption peak (minimum power) in
    /// the ±20 % interval spanning touchdown [W/kg].
    pub td_burst_peak: f64,
    /// Its phase [%].
    pub td_burst_phase: f64,
    /// Stride period [s].
    pub stride_period: f64,
}

impl PhaseProfile {
    /// Table appjoint2's metrics.
    pub fn metrics(&self) -> PhaseMetrics {
        let pct = |i: usize| 100.0 * i as f64 / (PHASE_POINTS - 1) as f64;
        let [ankle, knee, _] = &self.power;
        let (mut ai, mut amax) = (0, f64::NEG_INFINITY);
        for (i, p) in ankle.iter().enumerate() {
            if *p > amax {
                (ai, amax) = (i, *p);
            }
        }
        // Phases 80–100 % of the stride before touchdown and 0–20 % after.
        let (mut ki, mut kmin) = (0, f64::INFINITY);
        for i in (80..PHASE_POINTS).chain(0..=20) {
            if knee[i] < kmin {
                (ki, kmin) = (i, knee[i]);
            }
        }
        let w = &self.work;
        PhaseMetrics {
            ankle_peak: amax,
            ankle_peak_phase: pct(ai),
            toe_off: 100.0 * self.toe_off,
            push_off_fraction: if w.ankle_positive > 0.0 {
                100.0 * w.ankle_push_off / w.ankle_positive
            } else {
                0.0
            },
            ankle_push_off: w.ankle_push_off,
            knee_net: w.knee_net,
            hip_net: w.hip_net,
            knee_weight_acceptance: w.knee_weight_acceptance,
            td_burst_peak: kmin,
            td_burst_phase: pct(ki),
            stride_period: self.duration,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.02;

    /// A gait of `n`-sample strides, stance the first `stance` samples, the
    /// ankle producing `ankle(i)` at stride sample i, knee −1, hip +2.
    fn gait(
        strides: usize,
        n: usize,
        stance: usize,
        ankle: impl Fn(usize) -> f64,
    ) -> Vec<LegSample> {
        // One leading swing sample, so that sample 1 is the first touchdown.
        let mut v = vec![LegSample {
            contact: false,
            power: [0.0; 3],
            speed: 1.0,
        }];
        for _ in 0..strides {
            for i in 0..n {
                v.push(LegSample {
                    contact: i < stance,
                    power: [ankle(i), -1.0, 2.0],
                    speed: 1.0,
                });
            }
        }
        // The closing touchdown.
        v.push(LegSample {
            contact: true,
            power: [ankle(0), -1.0, 2.0],
            speed: 1.0,
        });
        v
    }

    #[test]
    fn strides_span_touchdown_to_touchdown_with_toe_off_at_the_first_swing_sample() {
        let s = strides(&gait(3, 25, 15, |_| 0.0), DT);
        assert_eq!(s.len(), 3);
        for st in &s {
            assert!((st.duration - 0.5).abs() < 1e-12);
            assert!((st.toe_off - 0.6).abs() < 1e-12);
            assert_eq!(st.power[0].len(), PHASE_POINTS);
            assert!((st.mean_speed - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn rejection_rules_drop_short_long_and_off_stance_strides() {
        // 0.18 s: too short.
        assert!(strides(&gait(2, 9, 5, |_| 0.0), DT).is_empty());
        // 1.6 s: too long.
        assert!(strides(&gait(2, 80, 40, |_| 0.0), DT).is_empty());
        // Stance 24/25 = 0.96 > 0.95.
        assert!(strides(&gait(2, 25, 24, |_| 0.0), DT).is_empty());
        // Stance 7/25 = 0.28 < 0.30.
        assert!(strides(&gait(2, 25, 7, |_| 0.0), DT).is_empty());
        // Stance 8/25 = 0.32 accepted.
        assert_eq!(strides(&gait(2, 25, 8, |_| 0.0), DT).len(), 2);
    }

    #[test]
    fn push_off_work_is_the_positive_ankle_work_in_the_last_30_percent_of_stance() {
        // 50 samples (1.0 s), stance 40 (toe-off at 0.8): the ankle delivers
        // 1 W/kg from sample 30 to 40 (phase 0.6–0.8) and absorbs −1 W/kg before.
        let s = strides(
            &gait(
                1,
                50,
                40,
                |i| if (30..40).contains(&i) { 1.0 } else { -1.0 },
            ),
            DT,
        );
        assert_eq!(s.len(), 1);
        let w = s[0].work();
        // Push-off window 0.56–0.80 of the stride. Samples sit at phase
        // 0.02 i: the power ramps from −1 (0.58) to +1 (0.60), crossing zero at
        // 0.59, holds +1 to 0.78 and falls back through zero at 0.79, so the
        // positive area is 0.005 + 0.18 + 0.005 W/kg × stride, times 1.0 s.
        let expect = 0.19;
        assert!((w.ankle_push_off - expect).abs() < 1e-9, "{w:?}");
        // Everything positive lies in stance here: push-off fraction ~1.
        assert!((w.ankle_push_off / w.ankle_positive - 1.0).abs() < 1e-9);
        // Knee −1 W/kg over the whole 1 s stride; first 15 % of stance = 0.12 s.
        assert!((w.knee_net + 1.0).abs() < 1e-9);
        assert!((w.knee_weight_acceptance + 0.12).abs() < 1e-9);
        assert!((w.hip_net - 2.0).abs() < 1e-9);
    }

    #[test]
    fn bins_average_within_then_across_bins_with_equal_weight() {
        let mk = |speed: f64, hip: f64| Stride {
            duration: 0.5,
            toe_off: 0.6,
            mean_speed: speed,
            power: [
                vec![0.0; PHASE_POINTS],
                vec![0.0; PHASE_POINTS],
                vec![hip; PHASE_POINTS],
            ],
        };
        let mut bins = PhaseBins::default();
        // Bin 0 (0.5–0.6) holds three strides at 1, bin 5 one stride at 4.
        for _ in 0..3 {
            bins.add(&mk(0.55, 1.0));
        }
        bins.add(&mk(1.05, 4.0));
        bins.add(&mk(1.45, 100.0)); // outside 0.5–1.4: ignored
        assert_eq!(bins.populated(), vec![0, 5]);
        let p = bins.profile(&[0, 5]).unwrap();
        // Equal bin weight: (1 + 4) / 2, not (3·1 + 4) / 4.
        assert!((p.power[2][50] - 2.5).abs() < 1e-12);
        assert!((p.work.hip_net - 0.5 * 2.5).abs() < 1e-12);
        assert!(bins.profile(&[0, 3]).is_none());
        let mut pooled = bins.clone();
        pooled.merge(&bins);
        assert_eq!(pooled.0[&0].strides, 6);
        assert_eq!(pooled.profile(&[0, 5]), bins.profile(&[0, 5]));
    }

    #[test]
    fn metrics_find_the_ankle_peak_and_the_touchdown_burst() {
        let mut ankle = vec![0.0; PHASE_POINTS];
        ankle[63] = 0.6;
        let mut knee = vec![0.0; PHASE_POINTS];
        knee[99] = -1.3;
        knee[50] = -5.0; // mid-stride: outside the ±20 % touchdown window
        let p = PhaseProfile {
            power: [ankle, knee, vec![0.0; PHASE_POINTS]],
            toe_off: 0.69,
            duration: 0.47,
            work: StrideWork {
                ankle_push_off: 0.03,
                ankle_positive: 0.04,
                ..Default::default()
            },
        };
        let m = p.metrics();
        assert_eq!((m.ankle_peak, m.ankle_peak_phase), (0.6, 63.0));
        assert_eq!((m.td_burst_peak, m.td_burst_phase), (-1.3, 99.0));
        assert!((m.push_off_fraction - 75.0).abs() < 1e-9);
        assert!((m.toe_off - 69.0).abs() < 1e-9);
    }

    #[test]
    fn group_names_map_to_the_three_sagittal_groups() {
        assert_eq!(group_of("left_ankle_pitch_joint"), Some(0));
        assert_eq!(group_of("right_knee_joint"), Some(1));
        assert_eq!(group_of("left_hip_pitch_joint"), Some(2));
        assert_eq!(group_of("left_hip_roll_joint"), None);
        assert_eq!(group_of("left_ankle_roll_joint"), None);
    }
}
