//! One environment's running episode: the totals each control step adds
//! to (return, tracking errors, work, path, stances, step events, strides)
//! and the [`EpisodeSummary`] they end in, from which the evaluation
//! metrics of Sec. IV-D are computed.

use serde::{Deserialize, Serialize};

use crate::metrics::PathLength;
use crate::stride::{self, LegSample, PhaseBins};

/// One finished episode, as the evaluation reports it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Environment index.
    pub env: usize,
    /// Control steps T.
    pub steps: u32,
    /// Ended in a terminal state (fell) rather than at the time limit.
    pub terminated: bool,
    /// Command at the episode's start (v_x*, v_y*, ω_z*).
    pub command: [f64; 3],
    /// Distance travelled d [m]: the base's path length in the horizontal
    /// plane (Sec. IV-D; `metrics::PathLength`).
    pub distance: f64,
    /// Straight-line displacement of the base, start to end [m].
    #[serde(default)]
    pub displacement: f64,
    /// Realised mean speed d / (T Δt) [m/s], on the distance travelled.
    pub mean_speed: f64,
    /// (1/T) Σ |v_x − v_x*| (sagittal form) [m/s].
    pub tracking_error_x: f64,
    /// (1/T) Σ ‖v_xy − c_v‖ (planar form) [m/s].
    pub tracking_error_xy: f64,
    /// (1/T) Σ |ω_z − ω_z*| [rad/s] (yaw rate in the yaw frame).
    #[serde(default)]
    pub tracking_error_yaw: f64,
    /// Progress along the commanded direction [m]: Σ_t (v_xy · ĉ_v) Δt in
    /// the yaw frame (ĉ_v the command in force; 0 while it is zero).
    #[serde(default)]
    pub progress: f64,
    /// The distance the command asked for [m]: Σ_t ‖c_v‖ Δt.
    #[serde(default)]
    pub commanded_distance: f64,
    /// W⁺ [J]: Σ_t Σ_j [τ q̇]₊ Δt, per joint before summing.
    pub work_pos: f64,
    /// W⁻ [J]: Σ_t Σ_j |min(τ q̇, 0)| Δt.
    pub work_neg: f64,
    /// Air-to-contact transitions of either foot.
    pub step_events: u32,
    /// Mean stance duration per foot (left, right) [s]: stances are maximal
    /// runs of vertical ankle contact, those cut by the episode's ends included;
    /// 0 for a foot that never touched down.
    pub stance_mean: [f64; 2],
    /// Stances per foot (left, right), those cut by the episode's ends
    /// included: 1 for a foot that never lifted.
    #[serde(default)]
    pub stance_count: [u32; 2],
    /// Undiscounted return.
    pub episode_return: f64,
    /// Mean linear-velocity tracking kernel over the full episode length.
    pub tracking_kernel: f64,
    /// Positive work W⁺_j of the sagittal groups (ankle pitch, knee, hip
    /// pitch; left + right) [J] (Sec. IV-D joint-level work).
    #[serde(default)]
    pub group_work_pos: [f64; 3],
    /// Both legs' accepted strides, binned by speed (App. C); empty unless
    /// the task records strides.
    #[serde(default, skip_serializing_if = "PhaseBins::is_empty")]
    pub phase: PhaseBins,
}

/// What one control step adds to its episode, measured by the task.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StepRecord {
    /// r_t (the task's, mixed with the style reward under AMP).
    pub reward: f64,
    /// f_1, the linear-velocity tracking kernel.
    pub tracking_kernel: f64,
    /// |v_x − v_x*|.
    pub err_x: f64,
    /// ‖v_xy − c_v‖.
    pub err_xy: f64,
    /// |ω_z − ω_z*|.
    pub err_yaw: f64,
    /// v_xy · ĉ_v (0 under a zero command) [m/s].
    pub along: f64,
    /// ‖c_v‖ [m/s].
    pub commanded_speed: f64,
    /// Σ_j W⁺_j over the step [J].
    pub work_pos: f64,
    /// Σ_j W⁻_j over the step [J].
    pub work_neg: f64,
    /// W⁺ of the sagittal groups over the step [J].
    pub group_work: [f64; 3],
    /// The base's horizontal position after the step.
    pub base_xy: [f64; 2],
    /// Foot contact (left, right) after the step.
    pub feet: [bool; 2],
    /// Per leg, its sagittal groups' net power per nominal kilogram.
    pub leg_power: [[f64; 3]; 2],
    /// Forward speed v_x (yaw frame) [m/s].
    pub speed_x: f64,
}

/// The running totals of one environment's episode.
#[derive(Clone, Debug, Default)]
pub(crate) struct Episode {
    command: [f64; 3],
    steps: u32,
    ret: f64,
    f1_sum: f64,
    step_events: u32,
    contact_prev: [bool; 2],
    stance_len: [u32; 2],
    stance_sum: [f64; 2],
    stance_count: [u32; 2],
    path: PathLength,
    err_x: f64,
    err_xy: f64,
    err_yaw: f64,
    progress: f64,
    commanded: f64,
    work_pos: f64,
    work_neg: f64,
    group_work: [f64; 3],
    legs: [Vec<LegSample>; 2],
}

impl Episode {
    /// Starts a new episode under `command` with the base at `xy`, both feet
    /// down; keeps the stride buffers' memory.
    pub fn restart(&mut self, command: [f64; 3], xy: [f64; 2]) {
        let mut legs = std::mem::take(&mut self.legs);
        legs.iter_mut().for_each(Vec::clear);
        *self = Episode {
            command,
            contact_prev: [true; 2],
            path: PathLength::start(xy),
            legs,
            ..Episode::default()
        };
    }

    /// Control steps so far.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Adds one control step of length `dt`; its leg samples are kept for
    /// the stride analysis when `strides` is set (evaluation).
    pub fn record(&mut self, r: &StepRecord, dt: f64, strides: bool) {
        self.path.push(r.base_xy);
        self.steps += 1;
        self.ret += r.reward;
        self.f1_sum += r.tracking_kernel;
        self.err_x += r.err_x;
        self.err_xy += r.err_xy;
        self.err_yaw += r.err_yaw;
        self.progress += r.along * dt;
        self.commanded += r.commanded_speed * dt;
        self.work_pos += r.work_pos;
        self.work_neg += r.work_neg;
        for (a, w) in self.group_work.iter_mut().zip(r.group_work) {
            *a += w;
        }
        if strides {
            for (k, leg) in self.legs.iter_mut().enumerate() {
                leg.push(LegSample {
                    contact: r.feet[k],
                    power: r.leg_power[k],
                    speed: r.speed_x,
                });
            }
        }
        for (k, &down) in r.feet.iter().enumerate() {
            if down {
                if !self.contact_prev[k] {
                    // A step event: air → contact (Sec. V-C).
                    self.step_events += 1;
                }
                self.stance_len[k] += 1;
            } else {
                // Lift-off ends a stance (a maximal run of contact).
                self.end_stance(k, dt);
            }
            self.contact_prev[k] = down;
        }
    }

    /// Records foot `k`'s running stance, if any, and starts none.
    fn end_stance(&mut self, k: usize, dt: f64) {
        if self.stance_len[k] > 0 {
            self.stance_sum[k] += self.stance_len[k] as f64 * dt;
            self.stance_count[k] += 1;
            self.stance_len[k] = 0;
        }
    }

    /// The episode's summary: env `env`, ended by a fall (`terminated`) or
    /// the time limit; the tracking kernel is averaged over the full
    /// episode length `episode_steps`, so a fall forfeits the rest.
    pub fn finish(
        &mut self,
        env: usize,
        terminated: bool,
        dt: f64,
        episode_steps: u32,
    ) -> EpisodeSummary {
        // A stance still running at the end counts with its length so far:
        // a foot that never lifts has one stance of the whole episode.
        for k in 0..2 {
            self.end_stance(k, dt);
        }
        let d = self.path.travelled();
        let t = self.steps as f64;
        let mean = |s: f64, c: u32| if c > 0 { s / c as f64 } else { 0.0 };
        EpisodeSummary {
            env,
            steps: self.steps,
            terminated,
            command: self.command,
            distance: d,
            displacement: self.path.displacement(),
            mean_speed: d / (t * dt),
            tracking_error_x: self.err_x / t,
            tracking_error_xy: self.err_xy / t,
            tracking_error_yaw: self.err_yaw / t,
            progress: self.progress,
            commanded_distance: self.commanded,
            work_pos: self.work_pos,
            work_neg: self.work_neg,
            step_events: self.step_events,
            stance_mean: [
                mean(self.stance_sum[0], self.stance_count[0]),
                mean(self.stance_sum[1], self.stance_count[1]),
            ],
            stance_count: self.stance_count,
            episode_return: self.ret,
            tracking_kernel: self.f1_sum / episode_steps as f64,
            group_work_pos: self.group_work,
            phase: {
                let mut bins = PhaseBins::default();
                for leg in &self.legs {
                    for s in stride::strides(leg, dt) {
                        bins.add(&s);
                    }
                }
                bins
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(feet: [bool; 2], x: f64) -> StepRecord {
        StepRecord {
            reward: 0.5,
            tracking_kernel: 0.25,
            err_x: 0.1,
            err_xy: 0.2,
            err_yaw: 0.3,
            along: 1.0,
            commanded_speed: 1.0,
            work_pos: 2.0,
            work_neg: 1.0,
            group_work: [1.0, 0.5, 0.25],
            base_xy: [x, 0.0],
            feet,
            leg_power: [[0.0; 3]; 2],
            speed_x: 1.0,
        }
    }

    #[test]
    fn an_episode_sums_its_steps_and_counts_stances_and_step_events() {
        let mut e = Episode::default();
        e.restart([1.0, 0.0, 0.0], [0.0, 0.0]);
        // Left: down, up, down, down; right: down throughout.
        for (k, left) in [true, false, true, true].into_iter().enumerate() {
            e.record(&step([left, true], 0.1 * (k + 1) as f64), 0.02, false);
        }
        let s = e.finish(3, false, 0.02, 10);
        assert_eq!((s.env, s.steps, s.terminated), (3, 4, false));
        assert_eq!(s.step_events, 1, "one air → contact transition");
        assert_eq!(s.stance_count, [2, 1]);
        assert!(
            (s.stance_mean[0] - 0.03).abs() < 1e-12,
            "{:?}",
            s.stance_mean
        );
        assert!((s.stance_mean[1] - 0.08).abs() < 1e-12);
        assert!((s.distance - 0.4).abs() < 1e-12);
        assert!((s.mean_speed - 0.4 / 0.08).abs() < 1e-9);
        assert!((s.tracking_error_xy - 0.2).abs() < 1e-12);
        assert!((s.progress - 0.08).abs() < 1e-12);
        assert_eq!((s.work_pos, s.work_neg), (8.0, 4.0));
        assert_eq!(s.group_work_pos, [4.0, 2.0, 1.0]);
        assert_eq!(s.episode_return, 2.0);
        // Over the full length (10 steps), not the 4 it lasted.
        assert!((s.tracking_kernel - 0.1).abs() < 1e-12);
        // A restart forgets everything but the command and start.
        e.restart([0.5, 0.0, 0.0], [1.0, 1.0]);
        e.record(&step([true, true], 1.0), 0.02, false);
        let s = e.finish(0, true, 0.02, 10);
        assert_eq!((s.steps, s.step_events, s.command), (1, 0, [0.5, 0.0, 0.0]));
        assert!((s.displacement - 1.0).abs() < 1e-12);
    }
}
