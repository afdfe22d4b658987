//! One evaluation episode in full, for a rerun recording (pdwlab's `rerun`
//! feature writes it as an `.rrd`): every body's pose in the world and its
//! collision primitives, the feet's contacts and contact forces, the
//! commanded and realised velocity, every reward term of the step, the
//! per-joint power τ·q̇ and the running cost of transport. It is the
//! [`crate::gait::GaitTrace`]'s fuller sibling: that one is the dashboard's
//! compact stick figure, this one is everything a viewer can show, and is
//! not stored by the server as such (only the recording made from it).

use crate::error::{LocoError, Result};
use crate::gait::{gravity_tilt_deg, world_frames};
use crate::reward::{NUM_TERMS, term_names};
use crate::task::{COT_MASS, G, LocomotionEnv};
use sim::math::{Transform, V3};
use sim::robot::Shape;

/// Shortest path [m] over which the running CoT is reported: the
/// evaluation's own minimum distance for an episode's CoT (Sec. IV-D).
pub const MIN_COT_DISTANCE: f64 = 0.5;

/// Who the episode belongs to: the recording's properties.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RolloutMeta {
    /// Study name.
    pub study: String,
    /// Condition id.
    pub condition: String,
    /// Run seed.
    pub seed: u64,
    /// The checkpoint's update (None where its metadata does not say).
    pub update: Option<u64>,
    /// Robot name.
    pub robot: String,
    /// Evaluation protocol (`fixed_speed`, …).
    pub protocol: String,
    /// Its commanded speed [m/s] (0 where it draws commands).
    pub speed: f64,
    /// Angle of the gravity field from the vertical [deg].
    pub tilt_deg: f64,
    /// Gravity [m/s²], world.
    pub gravity: V3,
    /// Control step [s].
    pub dt: f64,
}

/// A body of the robot: its name, parent and collision primitives (in the
/// body's frame).
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutBody {
    /// Name (the body's own link).
    pub name: String,
    /// Parent body.
    pub parent: Option<usize>,
    /// Collision primitives, each named by its link.
    pub shapes: Vec<(String, Shape)>,
}

/// One recorded episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    /// Whose episode.
    pub meta: RolloutMeta,
    /// The bodies.
    pub bodies: Vec<RolloutBody>,
    /// The foot bodies, left first.
    pub feet: Vec<usize>,
    /// Actuated joint names, in the order of [`RolloutFrame::power`].
    pub joints: Vec<String>,
    /// Reward term names, in the order of [`RolloutFrame::terms`].
    pub terms: Vec<&'static str>,
    /// One frame per control step, until the episode ended.
    pub frames: Vec<RolloutFrame>,
    /// The episode ended by a fall (else by its time limit).
    pub fell: bool,
}

/// The robot after one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutFrame {
    /// Time since the episode began [s].
    pub t: f64,
    /// Each body's pose in the world.
    pub bodies: Vec<Transform>,
    /// Per foot: in contact with the floor (the evaluation's contact test).
    pub contact: Vec<bool>,
    /// Per foot: net contact force on the foot body in the last physics
    /// step, world [N].
    pub contact_force: Vec<[f64; 3]>,
    /// Command (v_x*, v_y* [m/s], ω_z* [rad/s]).
    pub command: [f64; 3],
    /// Base velocity in the heading frame (v_x, v_y [m/s]) and yaw rate [rad/s].
    pub velocity: [f64; 3],
    /// Each reward term's contribution to the step's reward (weighted, × Δt).
    pub terms: [f64; NUM_TERMS],
    /// The step's reward, as the policy was trained on it.
    pub reward: f64,
    /// Per joint: mechanical power τ·q̇ [W].
    pub power: Vec<f64>,
    /// (W⁺ + W⁻) / (m g d) since the episode began (Sec. IV-D), once the
    /// base has travelled [`MIN_COT_DISTANCE`].
    pub cot: Option<f64>,
}

/// Records a [`Rollout`] step by step.
pub struct RolloutRecorder {
    /// The episode so far.
    pub rollout: Rollout,
    work: f64,
    path: crate::metrics::PathLength,
}

impl RolloutRecorder {
    /// An empty recording of environment `env` of `task`, before its first step.
    pub fn start(task: &LocomotionEnv, env: usize, mut meta: RolloutMeta) -> RolloutRecorder {
        let e = task.sim().env(env);
        let model = e.model();
        let g = e.gravity();
        meta.gravity = g;
        meta.tilt_deg = gravity_tilt_deg(g);
        meta.dt = e.config().control_dt() as f64;
        let p = e.frame().base_pos;
        RolloutRecorder {
            rollout: Rollout {
                meta,
                bodies: model
                    .bodies
                    .iter()
                    .map(|b| RolloutBody {
                        name: b.name.clone(),
                        parent: b.parent,
                        shapes: b.colliders.clone(),
                    })
                    .collect(),
                feet: model.feet.clone(),
                joints: model.actuators.iter().map(|a| a.name.clone()).collect(),
                terms: term_names().to_vec(),
                frames: Vec::new(),
                fell: false,
            },
            work: 0.0,
            path: crate::metrics::PathLength::start([p[0] as f64, p[1] as f64]),
        }
    }

    /// Appends environment `env`'s state after a control step.
    pub fn record(&mut self, task: &LocomotionEnv, env: usize) -> Result<()> {
        let e = task.sim().env(env);
        let f = e.frame();
        let bodies = world_frames(e)
            .map_err(|err| LocoError::Unsupported(format!("rollout recording: {err}")))?;
        self.work += (f.total_work_pos() + f.total_work_neg()) as f64;
        self.path.push([f.base_pos[0] as f64, f.base_pos[1] as f64]);
        let d = self.path.travelled();
        let (terms, reward) = task.last_reward(env);
        let r = &mut self.rollout;
        r.frames.push(RolloutFrame {
            t: (r.frames.len() + 1) as f64 * r.meta.dt,
            bodies,
            contact: f.foot_contact.clone(),
            contact_force: r
                .feet
                .iter()
                .map(|&b| f.body_contact_force[b].map(|x| x as f64))
                .collect(),
            command: task.command(env),
            velocity: [
                f.lin_vel_yaw[0] as f64,
                f.lin_vel_yaw[1] as f64,
                f.ang_vel_yaw[2] as f64,
            ],
            terms: *terms,
            reward,
            power: f
                .tau
                .iter()
                .zip(&f.qd)
                .map(|(t, v)| (t * v) as f64)
                .collect(),
            cot: (d >= MIN_COT_DISTANCE).then(|| self.work / (COT_MASS * G * d)),
        });
        Ok(())
    }
}
