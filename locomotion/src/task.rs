//! The velocity-tracking task on a batch of simulated G1s, as the trainer
//! sees it (an [`rl::VecEnv`]): observations (Sec. IV-B), joint-position
//! actions about the default pose, the reward of [`crate::reward`], the
//! tilted-gravity field and command curriculum of Sec. III-B/D, and the
//! terminations. It also keeps what the training log and the evaluation
//! report: per-term reward sums, step events, and one summary per episode.

use std::collections::HashMap;

use candle_core::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl::amp::{AmpConfig, AmpStats};
use rl::history::HistoryStack;
use rl::{Mirror, StepOutput, VecEnv};
use serde::{Deserialize, Serialize};
use sim::math::quat_to_matrix;
use sim::{Batch, Engine, Randomization, Robot, SimConfig, tilted_gravity};

use crate::amp::{Clip, MotionPrior};
use crate::command::{Command, CommandContext, sample};
use crate::curriculum::{Schedule, sagittal_alignment, theta, theta_eff, tilt_coefficient};
use crate::episode::{Episode, StepRecord};
use crate::error::{LocoError, Result};
use crate::reward::{self, JointGroup, NUM_TERMS, PdwSettings, StepState};
use crate::spec::{CommandSet, Condition, VbCap};
use crate::stride;

pub use crate::episode::EpisodeSummary;

/// Action scale about the default pose (tab:impl_sim: 0.25).
pub const ACTION_SCALE: f32 = 0.25;

/// The actor's observation of one control step (Sec. III-A), in order:
/// (name, size for `joints` actuated joints), then, with a gait clock (not
/// in the paper; `reward::GaitShaping`), sin 2πφ and cos 2πφ of the left
/// leg's phase. The critic's adds the base linear velocity (3); `history`
/// such frames are stacked, oldest first.
pub fn observation_terms(joints: usize, clock: bool) -> Vec<(&'static str, usize)> {
    let mut terms = vec![
        ("base_ang_vel", 3),
        ("projected_gravity", 3),
        ("velocity_command", 3),
        ("joint_pos_rel", joints),
        ("joint_vel", joints),
        ("last_action", joints),
    ];
    if clock {
        terms.push(("gait_clock", 2));
    }
    terms
}
/// Robot mass used in every cost of transport (Sec. IV-A: 33.34 kg).
pub const COT_MASS: f64 = 33.34;
/// Base tilt from upright beyond which an episode terminates [rad].
pub const MAX_TILT: f64 = 1.0;
/// g [m/s²] of the evaluation metrics (Sec. IV-D).
pub const G: f64 = 9.81;

/// How an environment batch is set up.
#[derive(Clone, Debug)]
pub struct TaskOptions {
    /// Environments.
    pub envs: usize,
    /// Seed of the batch (randomisation, commands).
    pub seed: u64,
    /// Worker threads stepping the simulator.
    pub threads: usize,
    /// Control steps stacked in the observation.
    pub history: usize,
    /// Episode length [s].
    pub episode_seconds: f64,
    /// Training-time guidance (tilt, PDW terms, command curriculum). Off for
    /// evaluation, which is under nominal dynamics (Sec. IV-D).
    pub guidance: bool,
    /// Environment i holds `fixed_commands[i]` for whole episodes
    /// (evaluation); otherwise commands are sampled.
    pub fixed_commands: Option<Vec<[f64; 3]>>,
    /// Segment each leg's strides and keep their phase-resolved sagittal
    /// power ([`EpisodeSummary::phase`]; evaluation only: it costs memory).
    pub record_strides: bool,
    /// Domain randomisation.
    pub randomization: Randomization,
    /// Which engine steps the robot.
    pub engine: Engine,
    /// The motion prior's reference clips and discriminator settings, for
    /// training an AMP condition (None in evaluation, which has no style
    /// reward).
    pub amp: Option<AmpOptions>,
    /// The gait term that is not in the paper (the `air_time_reward` and
    /// `air_time_threshold` scale keys; weight 0 at the paper's scale).
    pub gait: reward::GaitShaping,
}

/// What an AMP condition trains with (Sec. III-E, Table impl_amp).
#[derive(Clone, Debug)]
pub struct AmpOptions {
    /// Reference clips.
    pub clips: Vec<Clip>,
    /// Discriminator settings.
    pub config: AmpConfig,
}

/// What one PPO update's rollout did, for the training log (fields missing
/// from a stored row read as their defaults, as in `run::UpdateLog`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RolloutStats {
    /// Environment steps.
    pub steps: u64,
    /// Mean per-step contribution of each reward term (weighted, × Δt).
    pub terms: std::collections::BTreeMap<String, f64>,
    /// Episodes that ended.
    pub episodes: u64,
    /// Their mean length [control steps].
    pub episode_length: Option<f64>,
    /// Their mean step events.
    pub step_events: Option<f64>,
    /// Fraction of them with at least five step events.
    pub fraction_five_steps: Option<f64>,
    /// Fraction of them that fell.
    pub fall_fraction: Option<f64>,
}

#[derive(Clone, Debug)]
struct EnvState {
    cmd: Command,
    action: Vec<f32>,
    action_prev: Vec<f32>,
    qd_prev: Vec<f32>,
    /// Per foot: in contact at the last step, and for how long it has
    /// been in that mode [s] (Isaac Lab's current contact and air times).
    feet_mode: [(bool, f64); 2],
    /// Control steps since the episode began (the gait clock's time).
    clock_steps: u32,
    episode: Episode,
    rng: ChaCha8Rng,
    /// The last step's reward terms and reward, for recordings.
    last_terms: [f64; NUM_TERMS],
    last_reward: f64,
}

/// Serialisable curriculum state, for checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurriculumState {
    /// The forward study's current v_x* range.
    pub speed_range: [f64; 2],
}

/// The motion prior's statistics over one update, for the training log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AmpLog {
    /// Mean r^AMP per step over the rollout.
    pub style_reward: Option<f64>,
    /// The discriminator's steps after it.
    #[serde(flatten)]
    pub discriminator: AmpStats,
}

/// The locomotion task over a batch of environments.
pub struct LocomotionEnv {
    batch: Batch,
    /// The adversarial motion prior of an AMP condition in training.
    prior: Option<MotionPrior>,
    condition: Condition,
    schedule: Schedule,
    opts: TaskOptions,
    beta: f64,
    sigma: f64,
    theta: f64,
    k: f64,
    speed_range: [f64; 2],
    nj: usize,
    dt: f64,
    episode_steps: u32,
    q_default: Vec<f32>,
    limits: Vec<(f32, f32)>,
    groups: Vec<JointGroup>,
    /// Per actuator: its sagittal group (stride::GROUPS) and leg (0 left).
    sagittal: Vec<Option<(usize, usize)>>,
    contact_exempt: Vec<bool>,
    terminal_bodies: Vec<usize>,
    envs: Vec<EnvState>,
    actor: HistoryStack,
    critic: HistoryStack,
    obs_step: usize,
    term_sums: [f64; NUM_TERMS],
    stats_steps: u64,
    window_f1: f64,
    window_steps: u64,
    finished: Vec<EpisodeSummary>,
    scratch_targets: Vec<f32>,
    /// Per body, its contact force magnitude this step (term 14).
    scratch_force: Vec<f64>,
}

fn f64x3(v: [f32; 3]) -> [f64; 3] {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}

/// Nominal gravity direction (0, 0, −1) in the body frame of quaternion (x, y, z, w).
fn nominal_gravity_body(q: [f32; 4]) -> [f64; 3] {
    // Third row of R(q) is R^T e_z; the body-frame image of −e_z is −(R^T e_z).
    quat_to_matrix(q.map(|v| v as f64))[2].map(|v| -v)
}

impl LocomotionEnv {
    /// A batch of `opts.envs` environments of `robot` training `condition`.
    pub fn new(robot: &Robot, condition: &Condition, opts: TaskOptions) -> Result<Self> {
        if condition.amp && opts.guidance && opts.amp.is_none() {
            return Err(LocoError::Spec {
                at: "task".into(),
                key: "amp".into(),
                problem: "an AMP condition trains with reference clips (scale.amp_clips)".into(),
            });
        }
        if opts.history == 0 {
            return Err(LocoError::Spec {
                at: "task".into(),
                key: "history".into(),
                problem: "must be at least 1".into(),
            });
        }
        let config = SimConfig {
            engine: opts.engine,
            ..SimConfig::default()
        };
        let dt = config.control_dt() as f64;
        let batch = Batch::new(
            robot,
            config,
            opts.randomization.clone(),
            opts.envs,
            opts.seed,
            opts.threads,
        )?;
        let model = batch.model();
        if model.feet.len() != 2 {
            return Err(LocoError::Unsupported(format!(
                "robot {}: the task needs exactly two feet, it has {}",
                model.name,
                model.feet.len()
            )));
        }
        let nj = model.actuators.len();
        let q_default = model.default_targets();
        let limits = model
            .actuators
            .iter()
            .map(|a| (a.limits.0 as f32, a.limits.1 as f32))
            .collect();
        let groups = model
            .actuators
            .iter()
            .map(|a| JointGroup::of(&a.name))
            .collect();
        let sagittal = model
            .actuators
            .iter()
            .map(|a| {
                let leg = if a.name.starts_with("left_") {
                    0
                } else if a.name.starts_with("right_") {
                    1
                } else {
                    return None;
                };
                stride::group_of(&a.name).map(|g| (g, leg))
            })
            .collect();
        // Term 14 sums over every body except the ankles.
        let contact_exempt = model
            .bodies
            .iter()
            .map(|b| b.name.contains("ankle"))
            .collect();
        // Falling: the pelvis or the torso touches the floor.
        let terminal_bodies = model
            .bodies
            .iter()
            .enumerate()
            .filter(|(i, b)| *i == 0 || b.name == "torso_link")
            .map(|(i, _)| i)
            .collect();
        let obs_step = observation_terms(nj, opts.gait.has_clock())
            .iter()
            .map(|t| t.1)
            .sum();
        let episode_steps = (opts.episode_seconds / dt).round().max(1.0) as u32;
        let schedule = Schedule {
            k_w: condition.k_w,
            k_t: condition.k_t,
            k_final: condition.k_final,
        };
        let speed_range = if condition.command_curriculum {
            condition.speed_range_init
        } else {
            condition.speed_range_final
        };
        let n = opts.envs;
        let envs = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
                // Commands draw from their own stream per environment.
                rng.set_stream(1_000_000 + i as u64);
                EnvState {
                    cmd: Command::start([0.0; 3]),
                    action: vec![0.0; nj],
                    action_prev: vec![0.0; nj],
                    qd_prev: vec![0.0; nj],
                    feet_mode: [(false, 0.0); 2],
                    clock_steps: 0,
                    episode: Episode::default(),
                    rng,
                    last_terms: [0.0; NUM_TERMS],
                    last_reward: 0.0,
                }
            })
            .collect();
        // The prior scores training transitions only: evaluation is under
        // the task alone.
        let prior = match (&opts.amp, condition.amp && opts.guidance) {
            (Some(a), true) => Some(MotionPrior::new(
                robot,
                batch.shared_model(),
                &a.clips,
                a.config.clone(),
                condition.amp_task_weight,
                condition.amp_style_weight,
                condition.amp_reward,
                dt,
                opts.seed,
            )?),
            _ => None,
        };
        let mut env = LocomotionEnv {
            prior,
            batch,
            condition: condition.clone(),
            schedule,
            beta: 0.0,
            sigma: 1.0,
            theta: 0.0,
            k: 0.0,
            speed_range,
            nj,
            dt,
            episode_steps,
            q_default,
            limits,
            groups,
            sagittal,
            contact_exempt,
            terminal_bodies,
            envs,
            actor: HistoryStack::new(n, obs_step, opts.history),
            critic: HistoryStack::new(n, obs_step + 3, opts.history),
            obs_step,
            term_sums: [0.0; NUM_TERMS],
            stats_steps: 0,
            window_f1: 0.0,
            window_steps: 0,
            finished: Vec::new(),
            scratch_targets: vec![0.0; n * nj],
            scratch_force: Vec::new(),
            opts,
        };
        env.set_progress(0.0);
        for i in 0..n {
            env.begin_episode(i);
        }
        if let Some(p) = env.prior.as_mut() {
            p.observe(env.batch.frames())?;
        }
        Ok(env)
    }

    /// After a PPO update: trains the motion prior's discriminator on the
    /// rollout's transitions (None without a prior).
    pub fn update_prior(&mut self) -> Result<Option<AmpLog>> {
        let Some(p) = self.prior.as_mut() else {
            return Ok(None);
        };
        let style_reward = p.take_mean_style();
        Ok(Some(AmpLog {
            style_reward,
            discriminator: p.update()?,
        }))
    }

    /// The motion prior's state for a checkpoint (empty without one).
    pub fn prior_state(&self) -> Result<HashMap<String, Tensor>> {
        match &self.prior {
            Some(p) => p.state_tensors(),
            None => Ok(HashMap::new()),
        }
    }

    /// Restores the motion prior from a checkpoint's tensors.
    pub fn restore_prior(&mut self, t: &mut HashMap<String, Tensor>) -> Result<()> {
        match self.prior.as_mut() {
            Some(p) => p.restore(t),
            None => Ok(()),
        }
    }

    /// Sets the curriculum counter k [episodes]: β, σ and θ follow (Sec. III-B).
    ///
    /// Each time k passes a whole curriculum episode, the forward study's
    /// speed range is checked: if the mean linear-velocity tracking kernel
    /// over every environment step since the last check exceeds the
    /// threshold (0.6), the episode qualifies and the range widens by
    /// ±0.1 m/s, up to its final value (tab:impl_pdw note; legged_gym's
    /// command curriculum, evaluated once per episode length).
    pub fn set_progress(&mut self, k: f64) {
        if k.floor() > self.k.floor() {
            self.check_speed_range();
        }
        self.k = k;
        self.beta = self.schedule.beta(k);
        self.sigma = self.schedule.sigma(k);
        self.theta = if self.condition.tilt {
            theta(
                self.condition.theta_init_deg.to_radians(),
                self.sigma,
                self.condition.permanent_tilt,
            )
        } else {
            0.0
        };
    }

    fn check_speed_range(&mut self) {
        let c = &self.condition;
        if c.commands == CommandSet::Forward
            && c.command_curriculum
            && self.opts.guidance
            && self.window_steps > 0
            && self.window_f1 / self.window_steps as f64 > c.speed_tracking_threshold
        {
            let fin = c.speed_range_final;
            self.speed_range[0] = (self.speed_range[0] - c.speed_step).max(fin[0]);
            self.speed_range[1] = (self.speed_range[1] + c.speed_step).min(fin[1]);
        }
        self.window_f1 = 0.0;
        self.window_steps = 0;
    }

    /// (k, β, σ, θ [rad]) in force.
    pub fn progress(&self) -> (f64, f64, f64, f64) {
        (self.k, self.beta, self.sigma, self.theta)
    }

    /// The forward study's current v_x* range.
    pub fn curriculum_state(&self) -> CurriculumState {
        CurriculumState {
            speed_range: self.speed_range,
        }
    }

    /// Restores the curriculum state of a checkpoint.
    pub fn restore_curriculum(&mut self, s: &CurriculumState) {
        self.speed_range = s.speed_range;
    }

    /// The simulated batch (read-only: gravity fields, frames).
    pub fn sim(&self) -> &Batch {
        &self.batch
    }

    /// Environment `i`'s current command (v_x*, v_y*, ω_z*).
    pub fn command(&self, i: usize) -> [f64; 3] {
        self.envs[i].cmd.current
    }

    /// Environment `i`'s last step: each reward term's contribution
    /// ([`reward::term_names`]'s order) and the reward the policy got (the
    /// task's, mixed with the style reward in AMP training).
    pub fn last_reward(&self, i: usize) -> (&[f64; NUM_TERMS], f64) {
        (&self.envs[i].last_terms, self.envs[i].last_reward)
    }

    /// Control steps per episode.
    pub fn episode_steps(&self) -> u32 {
        self.episode_steps
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are no environments (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Episodes finished since the last call, oldest first.
    pub fn take_finished(&mut self) -> Vec<EpisodeSummary> {
        std::mem::take(&mut self.finished)
    }

    /// The rollout statistics since the last call (and resets them).
    pub fn take_stats(&mut self, finished: &[EpisodeSummary]) -> RolloutStats {
        let names = reward::term_names();
        let steps = self.stats_steps.max(1) as f64;
        let terms = names
            .iter()
            .zip(&self.term_sums)
            .map(|(n, s)| (n.to_string(), s / steps))
            .collect();
        let m = finished.len();
        let mean = |f: &dyn Fn(&EpisodeSummary) -> f64| {
            (m > 0).then(|| finished.iter().map(f).sum::<f64>() / m as f64)
        };
        let out = RolloutStats {
            steps: self.stats_steps,
            terms,
            episodes: m as u64,
            episode_length: mean(&|e| e.steps as f64),
            step_events: mean(&|e| e.step_events as f64),
            fraction_five_steps: mean(&|e| if e.step_events >= 5 { 1.0 } else { 0.0 }),
            fall_fraction: mean(&|e| if e.terminated { 1.0 } else { 0.0 }),
        };
        self.term_sums = [0.0; NUM_TERMS];
        self.stats_steps = 0;
        out
    }

    fn command_context(&self) -> CommandContext {
        CommandContext {
            set: self.condition.commands,
            curriculum: self.condition.command_curriculum && self.opts.guidance,
            beta: if self.opts.guidance { self.beta } else { 1.0 },
            speed_range: self.speed_range,
        }
    }

    fn new_target(&mut self, i: usize) -> [f64; 3] {
        if let Some(c) = self.opts.fixed_commands.as_ref().and_then(|c| c.get(i)) {
            return *c;
        }
        let ctx = self.command_context();
        sample(&mut self.envs[i].rng, &ctx)
    }

    /// Starts environment `i`'s episode (after `Env::reset`): command,
    /// accumulators, and a history filled with the first observation.
    fn begin_episode(&mut self, i: usize) {
        let target = self.new_target(i);
        let frame = self.batch.env(i).frame();
        let xy = [frame.base_pos[0] as f64, frame.base_pos[1] as f64];
        let qd = frame.qd.clone();
        let e = &mut self.envs[i];
        e.cmd = Command::start(target);
        e.action.fill(0.0);
        e.action_prev.fill(0.0);
        e.qd_prev.copy_from_slice(&qd);
        e.feet_mode = [(false, 0.0); 2];
        e.clock_steps = 0;
        e.episode.restart(target, xy);
        let (o, c) = self.observation(i);
        self.actor.reset(i, &o);
        self.critic.reset(i, &c);
    }

    /// One control step's observation of env `i`: actor (96 for 29 DoF) and
    /// critic (+3), in the order of `observation_terms`.
    fn observation(&self, i: usize) -> (Vec<f32>, Vec<f32>) {
        let f = self.batch.env(i).frame();
        let e = &self.envs[i];
        let mut o = Vec::with_capacity(self.obs_step + 3);
        o.extend_from_slice(&f.ang_vel_body);
        // Projected gravity from g̃ (Sec. III-B): the sim reports it so.
        o.extend_from_slice(&f.projected_gravity);
        o.extend(e.cmd.current.iter().map(|x| *x as f32));
        o.extend(f.q.iter().zip(&self.q_default).map(|(q, d)| q - d));
        o.extend_from_slice(&f.qd);
        o.extend_from_slice(&e.action);
        if let Some(phase) = self.clock_phase(i) {
            let angle = std::f64::consts::TAU * phase;
            o.extend([angle.sin() as f32, angle.cos() as f32]);
        }
        let mut c = o.clone();
        c.extend_from_slice(&f.lin_vel_body);
        (o, c)
    }

    /// Env `i`'s gait-clock phase (left leg), None without a clock.
    fn clock_phase(&self, i: usize) -> Option<f64> {
        self.opts
            .gait
            .clock_phase(self.envs[i].clock_steps as f64 * self.dt)
    }

    fn gravity_for(&self, i: usize) -> [f64; 3] {
        if !(self.opts.guidance && self.condition.tilt) || self.theta == 0.0 {
            return [0.0, 0.0, -sim::env::G as f64];
        }
        let c = self.envs[i].cmd.current;
        let u = sagittal_alignment(c[0], c[1]);
        let a = tilt_coefficient(
            u,
            self.condition.theta_init_deg.to_radians(),
            self.condition.theta_back_deg.to_radians(),
        );
        let th = theta_eff(self.theta, a);
        let yaw = self.batch.env(i).frame().base_yaw;
        tilted_gravity(th as f32, [yaw.cos(), yaw.sin()])
    }

    fn pdw_settings(&self) -> PdwSettings {
        let c = &self.condition;
        let on = self.opts.guidance;
        PdwSettings {
            sigma: self.sigma,
            pw_weight: if on && c.positive_work {
                c.pw_weight
            } else {
                0.0
            },
            vb_weight: if on && c.velocity_band {
                c.vb_weight
            } else {
                0.0
            },
            vb_v_min: c.vb_v_min,
            vb_cap: c.vb_cap,
            vb_cap_relative: c.vb_cap_kind == VbCap::Relative,
            air_weight: if on && c.bilateral_flight {
                c.air_weight
            } else {
                0.0
            },
            air_v_thr: c.air_v_thr,
        }
    }
}

impl VecEnv for LocomotionEnv {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn obs_dim(&self) -> usize {
        self.actor.stacked_dim()
    }

    fn critic_obs_dim(&self) -> usize {
        self.critic.stacked_dim()
    }

    fn action_dim(&self) -> usize {
        self.nj
    }

    fn observe(&self) -> (Vec<f32>, Vec<f32>) {
        (
            self.actor.stacked().to_vec(),
            self.critic.stacked().to_vec(),
        )
    }

    fn step(&mut self, actions: &[f32]) -> rl::Result<StepOutput> {
        self.step_task(actions)
            .map_err(|e| rl::RlError::Env(e.to_string()))
    }

    fn mirror(&self) -> Option<Mirror> {
        let joints = crate::symmetry::joint_mirror(&self.batch.model().actuators)?;
        let depth = self.opts.history;
        let clock = self.opts.gait.has_clock();
        Some(Mirror {
            obs: crate::symmetry::frame_mirror(&joints, clock, false).repeated(depth),
            critic_obs: crate::symmetry::frame_mirror(&joints, clock, true).repeated(depth),
            actions: joints,
        })
    }
}

impl LocomotionEnv {
    /// One control step of every environment: actions to joint targets, the
    /// simulator's step, then per environment its reward, its episode's
    /// totals, and either the episode's end (summary, reset) or its next
    /// command and observation.
    fn step_task(&mut self, actions: &[f32]) -> Result<StepOutput> {
        let n = self.envs.len();
        self.apply_actions(actions)?;
        self.batch.step(&self.scratch_targets)?;
        // Style rewards of (Φ(s_t), Φ(s_{t+1})), before any episode resets.
        let style = match self.prior.as_mut() {
            Some(p) => Some(p.step(self.batch.frames())?),
            None => None,
        };
        let pdw = self.pdw_settings();
        let mut out = StepOutput {
            obs: Vec::new(),
            critic_obs: Vec::new(),
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            episode_returns: vec![None; n],
        };
        for i in 0..n {
            let (fell, task, kernel) = self.score(i, &pdw);
            let r = match (&self.prior, &style) {
                (Some(p), Some(style)) => p.mix(task, style[i], self.dt),
                _ => task,
            };
            self.envs[i].last_reward = r;
            let record = self.step_record(i, r, kernel);
            self.window_f1 += kernel;
            let e = &mut self.envs[i];
            e.qd_prev.copy_from_slice(&self.batch.env(i).frame().qd);
            e.episode.record(&record, self.dt, self.opts.record_strides);
            out.rewards[i] = r as f32;
            let truncated = !fell && e.episode.steps() >= self.episode_steps;
            out.terminated[i] = fell;
            out.truncated[i] = truncated;
            if fell || truncated {
                let summary = e.episode.finish(i, fell, self.dt, self.episode_steps);
                out.episode_returns[i] = Some(summary.episode_return as f32);
                self.finished.push(summary);
                self.batch.env_mut(i).reset();
                self.begin_episode(i);
                if let Some(p) = self.prior.as_mut() {
                    p.observe_one(i, self.batch.env(i).frame())?;
                }
            } else {
                self.continue_episode(i);
            }
        }
        self.stats_steps += n as u64;
        self.window_steps += n as u64;
        out.obs = self.actor.stacked().to_vec();
        out.critic_obs = self.critic.stacked().to_vec();
        Ok(out)
    }

    /// Joint targets q̄ + 0.25 a (tab:impl_sim) and each environment's
    /// gravity for the coming step.
    fn apply_actions(&mut self, actions: &[f32]) -> Result<()> {
        let (n, nj) = (self.envs.len(), self.nj);
        if actions.len() != n * nj {
            return Err(LocoError::Spec {
                at: "task".into(),
                key: "actions".into(),
                problem: format!(
                    "expected {} values ({n} envs × {nj}), got {}",
                    n * nj,
                    actions.len()
                ),
            });
        }
        for i in 0..n {
            let a = &actions[i * nj..(i + 1) * nj];
            let e = &mut self.envs[i];
            std::mem::swap(&mut e.action_prev, &mut e.action);
            e.action.copy_from_slice(a);
            let targets = &mut self.scratch_targets[i * nj..(i + 1) * nj];
            for ((t, q0), x) in targets.iter_mut().zip(&self.q_default).zip(a) {
                *t = q0 + ACTION_SCALE * x;
            }
            let g = self.gravity_for(i);
            self.batch.set_gravity(i, g);
        }
        Ok(())
    }

    /// Env `i` after the step: whether it fell (a terminal body on the
    /// floor, or tilted past [`MAX_TILT`]), its task reward r_t (adding each
    /// term's share to the log's sums) and its tracking kernel f_1.
    fn score(&mut self, i: usize, pdw: &PdwSettings) -> (bool, f64, f64) {
        let frame = self.batch.env(i).frame();
        let gravity_body = nominal_gravity_body(frame.base_quat);
        let tilt_cos = -gravity_body[2];
        let fell = self.terminal_bodies.iter().any(|b| frame.body_on_floor[*b])
            || tilt_cos < MAX_TILT.cos();
        self.scratch_force.clear();
        self.scratch_force.extend(
            frame
                .body_contact_force
                .iter()
                .map(|f| ((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) as f64).sqrt()),
        );
        // Each foot's time in its mode, the step included; a change of mode
        // starts the count again (so a fresh episode's feet count from 0).
        let feet = [frame.foot_contact[0], frame.foot_contact[1]];
        let e = &mut self.envs[i];
        e.clock_steps += 1;
        for (m, c) in e.feet_mode.iter_mut().zip(feet) {
            *m = if m.0 == c {
                (c, m.1 + self.dt)
            } else {
                (c, self.dt)
            };
        }
        let clock_phase = self.clock_phase(i);
        let e = &self.envs[i];
        let state = StepState {
            cmd: e.cmd.current,
            lin_vel_yaw: f64x3(frame.lin_vel_yaw),
            ang_vel_body: f64x3(frame.ang_vel_body),
            yaw_rate: frame.ang_vel_world[2] as f64,
            gravity_body,
            q: &frame.q,
            qd: &frame.qd,
            qd_prev: &e.qd_prev,
            tau: &frame.tau,
            action: &e.action,
            action_prev: &e.action_prev,
            q_default: &self.q_default,
            limits: &self.limits,
            groups: &self.groups,
            body_force: &self.scratch_force,
            contact_exempt: &self.contact_exempt,
            feet_contact: feet,
            feet_mode_time: [e.feet_mode[0].1, e.feet_mode[1].1],
            clock_phase,
            terminated: fell,
            dt: self.dt,
        };
        let base = reward::base_terms(&state);
        let gait = reward::gait_terms(&state, &self.opts.gait);
        let (task, parts) = reward::combine(self.dt, &base, &reward::pdw_terms(&state, pdw), gait);
        for (s, p) in self.term_sums.iter_mut().zip(&parts) {
            *s += p;
        }
        self.envs[i].last_terms = parts;
        (fell, task, base[reward::LIN_VEL_TRACKING])
    }

    /// What env `i`'s step adds to its episode (Sec. IV-D's quantities).
    fn step_record(&self, i: usize, reward: f64, tracking_kernel: f64) -> StepRecord {
        let frame = self.batch.env(i).frame();
        let v = frame.lin_vel_yaw;
        let c = self.envs[i].cmd.current;
        // Progress along the commanded direction, both in the yaw frame,
        // so an arc under a turning command progresses all along it.
        let c_speed = c[0].hypot(c[1]);
        let along = if c_speed > 0.0 {
            (v[0] as f64 * c[0] + v[1] as f64 * c[1]) / c_speed
        } else {
            0.0
        };
        let mut group_work = [0.0; 3];
        let mut leg_power = [[0.0; 3]; 2];
        for (j, s) in self.sagittal.iter().enumerate() {
            if let Some((g, leg)) = *s {
                group_work[g] += frame.work_pos[j] as f64;
                // Net power over the step, per nominal kilogram (App. C).
                leg_power[leg][g] =
                    (frame.work_pos[j] - frame.work_neg[j]) as f64 / (self.dt * COT_MASS);
            }
        }
        StepRecord {
            reward,
            tracking_kernel,
            err_x: (v[0] as f64 - c[0]).abs(),
            err_xy: (v[0] as f64 - c[0]).hypot(v[1] as f64 - c[1]),
            err_yaw: (frame.ang_vel_yaw[2] as f64 - c[2]).abs(),
            along,
            commanded_speed: c_speed,
            work_pos: frame.work_pos.iter().map(|x| *x as f64).sum(),
            work_neg: frame.work_neg.iter().map(|x| *x as f64).sum(),
            group_work,
            base_xy: [frame.base_pos[0] as f64, frame.base_pos[1] as f64],
            feet: [frame.foot_contact[0], frame.foot_contact[1]],
            leg_power,
            speed_x: v[0] as f64,
        }
    }

    /// Env `i` goes on: its command advances (resampled when due) and its
    /// observation joins the history.
    fn continue_episode(&mut self, i: usize) {
        let t = self.envs[i].episode.steps() as f64 * self.dt;
        let new_target = self.envs[i].cmd.resample_due(t).then(|| self.new_target(i));
        self.envs[i].cmd.advance(t, new_target);
        let (o, c) = self.observation(i);
        self.actor.push(i, &o);
        self.critic.push(i, &c);
    }
}
