//! Studies as data: a study file names its seeds, its scales and its
//! conditions; a condition is every switch of the method (tilt, θ_init,
//! θ_back, permanent tilt, K_w/K_t/K_final, the PDW terms and their
//! weights, the command curriculum, AMP, the policy architecture); a scale
//! is the sizes (robot, environments, updates, network sizes, learning rate).
//!
//! Defaults are the paper's values; a file says only what differs. Every
//! field can be overridden by key (`--set KEY=VALUE`); an unknown key, a
//! value of the wrong type or out of range is an error that names the file,
//! the table and the key.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::LocoError;

/// Declares a settings struct whose fields have defaults and can be set by
/// key from a TOML value, so that files and `--set` share one code path.
macro_rules! settings {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[doc = $doc:literal])* $field:ident : $ty:ty = $default:expr, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        // A field added later reads as its default from older run files.
        #[serde(default)]
        pub struct $name {
            $( $(#[doc = $doc])* pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                $name { $( $field: $default, )* }
            }
        }

        impl $name {
            /// Every key, in declaration order.
            pub const KEYS: &'static [&'static str] = &[$(stringify!($field)),*];

            /// Sets the field `key` from a TOML value. `Ok(false)`: no such key.
            pub fn set(&mut self, key: &str, value: toml::Value) -> Result<bool, String> {
                match key {
                    $( stringify!($field) => {
                        self.$field = <$ty>::deserialize(value).map_err(|e| e.to_string())?;
                        Ok(true)
                    } )*
                    _ => Ok(false),
                }
            }
        }
    };
}

/// The architecture a scale trains every condition with (`policy_override`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyOverride {
    /// Each condition's own (`""` in a study file).
    #[default]
    #[serde(rename = "")]
    Keep,
    /// The MLP.
    Mlp,
    /// The LSTM.
    Lstm,
}

/// Which command distribution a condition trains on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CommandSet {
    /// The forward mechanism study: v_x* only (Sec. IV-A, tab:impl_pdw).
    Forward,
    /// The deployment task: (v_x*, v_y*, ω_z*) over the ranges of Sec. IV-C.
    Omni,
}

/// How the velocity band's upper bound is set (Sec. III-C, tab:impl_pdw).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VbCap {
    /// A fixed speed [m/s] (the forward study: 1.0).
    Absolute,
    /// η_VB s*, relative to the commanded speed (omnidirectional: η_VB = 1.2).
    Relative,
}

/// How r^AMP enters the reward (Sec. III-E, r = 0.9 r^task + 0.1 r^AMP).
/// The paper's task terms are rates times Δt (r_t = Δt Σ w_i f_i,
/// tab:impl_basereward) while r^AMP ∈ [0, 1] is per transition, so the
/// printed equation has two readings, and each contradicts one sentence of
/// the paper: taken literally, style outweighs tracking; scaled by Δt,
/// style is 50× smaller and may not shape the gait.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AmpReward {
    /// r = w_task r^task + w_style r^AMP Δt: r^AMP taken as a rate, like
    /// the task terms.
    Dt,
    /// r = w_task r^task + w_style r^AMP, the equation as printed.
    Literal,
}

impl AmpReward {
    /// The stored name ("dt", "literal").
    pub fn name(self) -> &'static str {
        match self {
            AmpReward::Dt => "dt",
            AmpReward::Literal => "literal",
        }
    }
}

/// Policy (and critic) architecture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyKind {
    /// Single-layer LSTM then an MLP head (Sec. IV-B).
    Lstm,
    /// Feed-forward MLP (App. app:arch).
    Mlp,
}

settings! {
    /// One training condition. Defaults: the paper's values (tab:impl_pdw,
    /// tab:impl_amp), every guidance component off.
    pub struct Condition {
        /// Name in tables and plots.
        label: String = String::new(),
        /// Command distribution: "forward" or "omni".
        commands: CommandSet = CommandSet::Omni,
        /// Command-conditioned tilted gravity (Sec. III-B).
        tilt: bool = false,
        /// θ_init [deg] (tab:impl_pdw: 5).
        theta_init_deg: f64 = 5.0,
        /// θ_back [deg] (tab:impl_pdw: 3).
        theta_back_deg: f64 = 3.0,
        /// Keep θ = θ_init for the whole run (Sec. V-C, permanent-tilt control).
        permanent_tilt: bool = false,
        /// K_w, end of full assistance [episodes] (150 omni, 100 forward).
        k_w: f64 = 150.0,
        /// K_t, end of the transition [episodes] (200).
        k_t: f64 = 200.0,
        /// K_final, end of training [episodes] (360).
        k_final: f64 = 360.0,
        /// Velocity-band reward r^VB (Sec. III-C).
        velocity_band: bool = false,
        /// w_VB (0.3).
        vb_weight: f64 = 0.3,
        /// v_min [m/s] (0.05).
        vb_v_min: f64 = 0.05,
        /// "absolute" (forward study) or "relative" (omnidirectional).
        vb_cap_kind: VbCap = VbCap::Relative,
        /// The cap: m/s when absolute (1.0), η_VB when relative (1.2).
        vb_cap: f64 = 1.2,
        /// Positive-work penalty r^PW (Sec. III-C).
        positive_work: bool = false,
        /// w_PW (5e-4).
        pw_weight: f64 = 5e-4,
        /// Bilateral-flight penalty r^air (Sec. III-C).
        bilateral_flight: bool = false,
        /// w_air (1.0).
        air_weight: f64 = 1.0,
        /// v_thr [m/s] (1.0).
        air_v_thr: f64 = 1.0,
        /// Command curriculum: sagittal sectors and yaw range by β(k) (omni,
        /// Sec. III-D); the growing speed range (forward, tab:impl_pdw).
        command_curriculum: bool = false,
        /// Forward study: v_x* range at the start [m/s] ((0, 0.5)).
        speed_range_init: [f64; 2] = [0.0, 0.5],
        /// Forward study: v_x* range it grows to [m/s] ((0, 2.0)).
        speed_range_final: [f64; 2] = [0.0, 2.0],
        /// Growth of each end per qualifying curriculum episode [m/s] (0.1).
        speed_step: f64 = 0.1,
        /// A curriculum episode qualifies when the mean linear-velocity tracking kernel over it exceeds this (0.6).
        speed_tracking_threshold: f64 = 0.6,
        /// Adversarial motion prior (Sec. III-E).
        amp: bool = false,
        /// Weight of r^task in the AMP mix (0.9).
        amp_task_weight: f64 = 0.9,
        /// Weight of r^AMP (0.1).
        amp_style_weight: f64 = 0.1,
        /// How r^AMP is scaled in the mix: "dt" (r^AMP Δt) or "literal"
        /// (the printed equation); see `AmpReward`.
        amp_reward: AmpReward = AmpReward::Dt,
        /// "lstm" (Sec. IV-B) or "mlp" (App. app:arch).
        policy: PolicyKind = PolicyKind::Lstm,
    }
}

settings! {
    /// Sizes of a run. Defaults: the paper's (tab:impl_sim, tab:impl_ppo).
    pub struct Scale {
        /// Built-in robot: g1_29dof, g1_12dof, g1_sagittal.
        robot: String = "g1_29dof".into(),
        /// Which engine steps the robot: "auto" (the planar engine for the
        /// sagittal robot, rapier for the others), "rapier" or "planar".
        engine: sim::Engine = sim::Engine::Auto,
        /// Parallel environments (1024).
        envs: usize = 1024,
        /// PPO updates (15,000).
        updates: u64 = 15_000,
        /// Steps per environment per update (24).
        steps_per_env: usize = 24,
        /// PPO epochs per update (5).
        epochs: usize = 5,
        /// Minibatches per epoch (4).
        minibatches: usize = 4,
        /// Shards each minibatch's gradient is computed in, in parallel on
        /// the run's threads and summed in order (1; not in the paper). The
        /// result depends on this number, not on the threads.
        update_shards: usize = 1,
        /// Initial learning rate (1e-3, KL-adaptive).
        learning_rate: f64 = 1e-3,
        /// The adaptive learning rate's KL target (tab:impl_ppo: 0.01):
        /// rsl_rl's rule divides the rate by 1.5 above twice this and
        /// multiplies it by 1.5 below half of it, every minibatch.
        desired_kl: f64 = 0.01,
        /// Running observation normalisation (off in the paper's G1 setup).
        normalize_obs: bool = false,
        /// PPO entropy coefficient (tab:impl_ppo: 0.01).
        entropy_coef: f64 = 0.01,
        /// Initial action standard deviation of the policy (1.0, rsl_rl's
        /// `init_noise_std`; the paper does not print it).
        init_noise_std: f64 = 1.0,
        /// Not in the paper (0, off): over this last fraction of the
        /// updates the adaptive learning rate's KL target (`desired_kl`) shrinks
        /// linearly to zero, so that the policy settles before it is
        /// evaluated. At 15,000 updates the KL rule settles it by itself;
        /// a short run stops while the policy still moves.
        settle_fraction: f64 = 0.0,
        /// Left–right symmetry in the PPO update, not in the paper
        /// (`locomotion::symmetry`): every minibatch also holds the mirrored
        /// samples (rsl_rl's data augmentation). Feed-forward policies only.
        symmetry_augment: bool = false,
        /// Weight of rsl_rl's mirror loss (mean squared difference between
        /// the action in the mirrored state and the mirrored action); 0 off.
        mirror_loss_coef: f64 = 0.0,
        /// Not in the paper (0, off): the weight of a gait term added to
        /// r^base in every condition, Isaac Lab's
        /// `feet_air_time_positive_biped` (`reward::feet_air_time`: in
        /// single stance, the shorter of the two feet's times in their
        /// mode, capped at `air_time_threshold`, under a translational
        /// command; Isaac Lab's G1 velocity task weights it 0.75).
        air_time_reward: f64 = 0.0,
        /// The cap of that term [s] (Isaac Lab's G1: 0.4).
        air_time_threshold: f64 = 0.4,
        /// Not in the paper (0, off): the period [s] of a gait clock, the
        /// mechanism of Unitree's own G1 training (`unitree_rl_gym`, 0.8
        /// s): each episode's time t gives the left leg the phase
        /// φ = frac(t / period) and the right leg φ + 1/2, and the actor
        /// and critic observe sin 2πφ and cos 2πφ after the previous action
        /// (two more inputs a frame), in training and at evaluation.
        gait_clock_period: f64 = 0.0,
        /// The weight of the clock's contact term (`reward::gait_contact`,
        /// unitree_rl_gym's `contact`, 0.18 there): per leg, 1 when its
        /// contact matches its phase (stance while φ < 0.55), added to
        /// r^base in every condition. Needs `gait_clock_period`.
        gait_contact_reward: f64 = 0.0,
        /// Train every condition with this architecture instead of its own
        /// ("" keeps the condition's).
        policy_override: PolicyOverride = PolicyOverride::Keep,
        /// MLP hidden sizes ([512, 256, 128]).
        mlp_hidden: Vec<usize> = vec![512, 256, 128],
        /// LSTM size (256).
        lstm_hidden: usize = 256,
        /// MLP head after the LSTM ([256, 128]).
        lstm_head: Vec<usize> = vec![256, 128],
        /// Control steps stacked in the observation (5).
        history: usize = 5,
        /// Training episode length [s] (20).
        episode_seconds: f64 = 20.0,
        /// Evaluation episode length [s] (20, as in training at the paper's scale).
        eval_episode_seconds: f64 = 20.0,
        /// Write a checkpoint every this many updates.
        checkpoint_every: u64 = 100,
        /// Also keep each of those checkpoints, as a run directory of its
        /// own under `checkpoints/uNNNNNN` (off: only the latest and the
        /// convergence check's are kept). Not in the paper: what
        /// `pdwlab walk-curve` evaluates, to find the first update at which
        /// a run walks (issue 20's time-to-walk curve).
        keep_checkpoints: bool = false,
        /// Domain randomisation of tab:impl_sim during training.
        randomize: bool = true,
        /// Commanded forward speeds of the fixed-speed evaluation [m/s]
        /// (Sec. V-A: 0.5, 1.0, 1.5, 2.0).
        eval_speeds: Vec<f64> = vec![0.5, 1.0, 1.5, 2.0],
        /// Evaluation episodes per commanded speed.
        eval_episodes: usize = 50,
        /// Episodes of the forward-only phase protocol, v_x* ~ U(0.4, 1.6)
        /// m/s (Sec. IV-D; the paper gives no count); 0 skips it.
        phase_episodes: usize = 100,
        /// Episodes of the omnidirectional random-command protocol (App. F:
        /// 2000), for conditions with omnidirectional commands; 0 skips it.
        omni_episodes: usize = 2000,
        /// Push-recovery episodes at 1.0 m/s (the paper gives no count); 0 skips it.
        push_episodes: usize = 50,
        /// The worker records the first episode of each evaluation protocol
        /// pose by pose (`locomotion::gait`) and uploads it for the
        /// dashboard's stride viewer (on; off at `smoke`). Not in the paper.
        gait_trace: bool = true,
        /// The worker also records that episode in full as a rerun
        /// recording (`.rrd`: bodies, contacts and forces, velocities,
        /// reward terms, joint power, running CoT) and uploads it as a run
        /// artifact. Needs a pdwlab built with `--features rerun` (a worker
        /// without it fails the run before training); off by default for
        /// that reason, and off at `smoke`. Not in the paper.
        rerun_recording: bool = false,
        /// AMP reference clips on the worker: a CSV file or a directory of
        /// them (30 fps; root position, quaternion x y z w, the
        /// description's joint angles), or "synthetic" for the built-in
        /// kinematic walk (tests and small scales; not motion capture).
        /// Only AMP conditions read it.
        amp_clips: String = String::new(),
        /// Discriminator hidden sizes (tab:impl_amp: [1024, 512]).
        amp_hidden: Vec<usize> = vec![1024, 512],
        /// Reference and policy transitions per discriminator step, each (4096).
        amp_batch: usize = 4096,
        /// Policy transitions in the replay buffer (10⁵).
        amp_replay: usize = 100_000,
        /// Discriminator steps per PPO update (20: one per PPO minibatch).
        amp_steps: usize = 20,
    }
}

impl Condition {
    /// Checks ranges; `at` names the table (e.g. `experiments/forward.toml: condition.flat`).
    pub fn validate(&self, at: &str) -> Result<(), LocoError> {
        let bad = |key: &str, problem: String| spec_err(at, key, problem);
        check_text(&self.label).map_err(|p| bad("label", p))?;
        let finite_nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be a finite number ≥ 0, got {v}")))
            }
        };
        for (k, v) in [
            ("theta_init_deg", self.theta_init_deg),
            ("theta_back_deg", self.theta_back_deg),
            ("k_w", self.k_w),
            ("k_t", self.k_t),
            ("k_final", self.k_final),
            ("vb_weight", self.vb_weight),
            ("vb_v_min", self.vb_v_min),
            ("vb_cap", self.vb_cap),
            ("pw_weight", self.pw_weight),
            ("air_weight", self.air_weight),
            ("air_v_thr", self.air_v_thr),
            ("speed_step", self.speed_step),
            ("speed_tracking_threshold", self.speed_tracking_threshold),
            ("amp_task_weight", self.amp_task_weight),
            ("amp_style_weight", self.amp_style_weight),
        ] {
            finite_nonneg(k, v)?;
        }
        if self.theta_init_deg >= 90.0 || self.theta_back_deg >= 90.0 {
            return Err(bad("theta_init_deg", "tilts must be below 90°".into()));
        }
        if self.k_t < self.k_w {
            return Err(bad(
                "k_t",
                format!("must be ≥ k_w ({}), got {}", self.k_w, self.k_t),
            ));
        }
        if self.k_final < self.k_t {
            return Err(bad(
                "k_final",
                format!("must be ≥ k_t ({}), got {}", self.k_t, self.k_final),
            ));
        }
        for (k, r) in [
            ("speed_range_init", self.speed_range_init),
            ("speed_range_final", self.speed_range_final),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return Err(bad(
                    k,
                    format!("must be [low, high] with low ≤ high, got {r:?}"),
                ));
            }
        }
        let (i, f) = (self.speed_range_init, self.speed_range_final);
        if f[0] > i[0] || f[1] < i[1] {
            return Err(bad(
                "speed_range_final",
                format!("must contain speed_range_init {i:?}, got {f:?}"),
            ));
        }
        if self.speed_tracking_threshold > 1.0 {
            return Err(bad(
                "speed_tracking_threshold",
                "is a mean tracking kernel, in [0, 1]".into(),
            ));
        }
        Ok(())
    }
}

/// The largest value each size of a scale may take: far above the paper's
/// (1,024 environments, 15,000 updates, layers of 1,024), low enough that a
/// worker can allocate what a run asks for. A run with `envs = 10⁹` or
/// `mlp_hidden = [10⁹]` was once stored, and killed every worker that
/// claimed it.
pub fn scale_limit(key: &str) -> u64 {
    match key {
        "envs" => 16_384,
        "updates" | "checkpoint_every" => 10_000_000,
        "steps_per_env" => 4_096,
        "epochs" => 100,
        "minibatches" => 65_536,
        "update_shards" => 256,
        "history" => 64,
        "lstm_hidden" => MAX_LAYER_WIDTH as u64,
        "eval_episodes" | "phase_episodes" | "omni_episodes" | "push_episodes" => 100_000,
        "amp_batch" => 1 << 20,
        "amp_replay" => 1 << 24,
        "amp_steps" => 1_000,
        _ => u64::MAX,
    }
}

/// Transitions per PPO update (envs × steps_per_env) a scale may ask for
/// (the paper's: 24,576).
pub const MAX_TRANSITIONS: u64 = 1 << 21;
/// Hidden layers per network.
pub const MAX_LAYERS: usize = 8;
/// Units per hidden layer (the paper's widest: 1,024).
pub const MAX_LAYER_WIDTH: usize = 4_096;
/// Longest training or evaluation episode [s] (the paper's: 20).
pub const MAX_EPISODE_SECONDS: f64 = 3_600.0;

impl Scale {
    /// The factor of the KL target for the update after `done` of `total`
    /// (`settle_fraction`): 1 until the last fraction begins, then falling
    /// linearly, (total − done) / (fraction · total), to 1 / (fraction · total)
    /// for the last update.
    pub fn kl_scale_at(&self, done: u64, total: u64) -> f64 {
        let window = self.settle_fraction * total as f64;
        let left = total.saturating_sub(done) as f64;
        if window <= 0.0 || left >= window {
            1.0
        } else {
            left / window
        }
    }

    /// The update of the checkpoint whose CoT the final one is compared
    /// with to judge convergence (issue 18: less than 3 % change over the
    /// last fifth of training): the last checkpoint at or before 4/5 of the
    /// updates; None when that is no earlier checkpoint (fewer than two).
    /// Laptop: 352 of 440; paper: 12,000 of 15,000.
    pub fn convergence_update(&self) -> Option<u64> {
        let every = self.checkpoint_every.max(1);
        let u = self.updates * 4 / 5 / every * every;
        (u > 0 && u < self.updates).then_some(u)
    }

    /// Checks ranges; `at` names the table.
    pub fn validate(&self, at: &str) -> Result<(), LocoError> {
        let bad = |key: &str, problem: String| spec_err(at, key, problem);
        let robot = sim::Robot::by_name(&self.robot).map_err(|_| {
            bad(
                "robot",
                format!(
                    "unknown robot `{}` (built in: g1_29dof, g1_12dof, g1_sagittal)",
                    self.robot
                ),
            )
        })?;
        // sim names the field itself; keep only its reason.
        let engine_err = |e: sim::SimError| match e {
            sim::SimError::Invalid { problem, .. } => bad("engine", problem),
            other => bad("engine", other.to_string()),
        };
        sim::Model::resolve(&robot)
            .and_then(|model| self.engine.check(&model))
            .map_err(engine_err)?;
        // Every size: (key, value, whether 0 is allowed: 0 switches an
        // evaluation protocol off). Each is at least 1 where 0 is not
        // allowed, and at most its limit; every lower bound is checked
        // before any upper one.
        let sizes = [
            ("envs", self.envs as u64, false),
            ("updates", self.updates, false),
            ("steps_per_env", self.steps_per_env as u64, false),
            ("epochs", self.epochs as u64, false),
            ("minibatches", self.minibatches as u64, false),
            ("update_shards", self.update_shards as u64, false),
            ("history", self.history as u64, false),
            ("checkpoint_every", self.checkpoint_every, false),
            ("lstm_hidden", self.lstm_hidden as u64, false),
            ("eval_episodes", self.eval_episodes as u64, false),
            ("phase_episodes", self.phase_episodes as u64, true),
            ("omni_episodes", self.omni_episodes as u64, true),
            ("push_episodes", self.push_episodes as u64, true),
            ("amp_batch", self.amp_batch as u64, false),
            ("amp_replay", self.amp_replay as u64, false),
            ("amp_steps", self.amp_steps as u64, true),
        ];
        if let Some((k, ..)) = sizes.iter().find(|(_, v, zero_ok)| *v == 0 && !zero_ok) {
            return Err(bad(k, "must be at least 1".into()));
        }
        for (k, v, _) in sizes {
            let max = scale_limit(k);
            if v > max {
                return Err(bad(k, format!("must be at most {max}, got {v}")));
            }
        }
        let transitions = self.envs as u64 * self.steps_per_env as u64;
        if transitions > MAX_TRANSITIONS {
            return Err(bad(
                "envs",
                format!(
                    "envs × steps_per_env = {transitions} transitions per update; at most \
                     {MAX_TRANSITIONS}"
                ),
            ));
        }
        if self.minibatches as u64 > transitions {
            return Err(bad(
                "minibatches",
                format!("must be at most envs × steps_per_env = {transitions}"),
            ));
        }
        // Each shard needs a sample (an LSTM's: an environment, checked by
        // the trainer).
        if (self.minibatches as u64).saturating_mul(self.update_shards as u64) > transitions {
            return Err(bad(
                "update_shards",
                format!(
                    "minibatches × update_shards must be at most envs × steps_per_env = {transitions}"
                ),
            ));
        }
        for (k, layers) in [
            ("mlp_hidden", &self.mlp_hidden),
            ("lstm_head", &self.lstm_head),
            ("amp_hidden", &self.amp_hidden),
        ] {
            if layers.len() > MAX_LAYERS || layers.iter().any(|&n| n > MAX_LAYER_WIDTH) {
                return Err(bad(
                    k,
                    format!(
                        "at most {MAX_LAYERS} layers of at most {MAX_LAYER_WIDTH} units, got {layers:?}"
                    ),
                ));
            }
        }
        for (k, v) in [
            ("episode_seconds", self.episode_seconds),
            ("eval_episode_seconds", self.eval_episode_seconds),
        ] {
            if v > MAX_EPISODE_SECONDS {
                return Err(bad(
                    k,
                    format!("must be at most {MAX_EPISODE_SECONDS} s, got {v}"),
                ));
            }
        }
        if self.eval_speeds.len() > 64 {
            return Err(bad("eval_speeds", "must list at most 64 speeds".into()));
        }
        if self.amp_hidden.is_empty() || self.amp_hidden.contains(&0) {
            return Err(bad(
                "amp_hidden",
                format!("must be non-empty sizes ≥ 1, got {:?}", self.amp_hidden),
            ));
        }
        for (k, v) in [
            ("entropy_coef", self.entropy_coef),
            ("mirror_loss_coef", self.mirror_loss_coef),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(k, format!("must be a finite number ≥ 0, got {v}")));
            }
        }
        if !(0.0..1.0).contains(&self.settle_fraction) {
            return Err(bad(
                "settle_fraction",
                format!("must lie in [0, 1), got {}", self.settle_fraction),
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(bad(
                "learning_rate",
                format!("must be positive, got {}", self.learning_rate),
            ));
        }
        if !(self.desired_kl > 0.0 && self.desired_kl.is_finite()) {
            return Err(bad(
                "desired_kl",
                format!("must be positive, got {}", self.desired_kl),
            ));
        }
        if !(self.air_time_reward >= 0.0 && self.air_time_reward.is_finite()) {
            return Err(bad(
                "air_time_reward",
                format!("must be zero or positive, got {}", self.air_time_reward),
            ));
        }
        if !(self.air_time_threshold > 0.0 && self.air_time_threshold.is_finite()) {
            return Err(bad(
                "air_time_threshold",
                format!("must be positive, got {}", self.air_time_threshold),
            ));
        }
        if !(self.gait_clock_period >= 0.0 && self.gait_clock_period.is_finite()) {
            return Err(bad(
                "gait_clock_period",
                format!(
                    "must be zero (no clock) or a period in seconds, got {}",
                    self.gait_clock_period
                ),
            ));
        }
        if !(self.gait_contact_reward >= 0.0 && self.gait_contact_reward.is_finite()) {
            return Err(bad(
                "gait_contact_reward",
                format!("must be zero or positive, got {}", self.gait_contact_reward),
            ));
        }
        if self.gait_contact_reward > 0.0 && self.gait_clock_period == 0.0 {
            return Err(bad(
                "gait_contact_reward",
                "needs a gait clock: set gait_clock_period too".into(),
            ));
        }
        if !(self.init_noise_std > 0.0 && self.init_noise_std.is_finite()) {
            return Err(bad(
                "init_noise_std",
                format!("must be positive, got {}", self.init_noise_std),
            ));
        }
        if self.eval_speeds.is_empty() || self.eval_speeds.iter().any(|v| !v.is_finite()) {
            return Err(bad(
                "eval_speeds",
                format!(
                    "must be a non-empty list of speeds, got {:?}",
                    self.eval_speeds
                ),
            ));
        }
        if !(self.episode_seconds > 0.0 && self.episode_seconds.is_finite()) {
            return Err(bad("episode_seconds", "must be positive".into()));
        }
        if !(self.eval_episode_seconds > 0.0 && self.eval_episode_seconds.is_finite()) {
            return Err(bad("eval_episode_seconds", "must be positive".into()));
        }
        if self.mlp_hidden.contains(&0) || self.lstm_head.contains(&0) {
            return Err(bad("mlp_hidden", "layer sizes must be positive".into()));
        }
        Ok(())
    }

    /// Whether runs at this scale train with left–right symmetry (either
    /// the augmentation or the mirror loss).
    pub fn symmetric(&self) -> bool {
        self.symmetry_augment || self.mirror_loss_coef > 0.0
    }

    /// The network a condition trains at this scale.
    pub fn arch(&self, policy: PolicyKind) -> rl::Arch {
        let kind = match self.policy_override {
            PolicyOverride::Mlp => PolicyKind::Mlp,
            PolicyOverride::Lstm => PolicyKind::Lstm,
            PolicyOverride::Keep => policy,
        };
        match kind {
            PolicyKind::Mlp => rl::Arch::Mlp {
                hidden: self.mlp_hidden.clone(),
            },
            PolicyKind::Lstm => rl::Arch::Lstm {
                hidden: self.lstm_hidden,
                head: self.lstm_head.clone(),
            },
        }
    }
}

/// A parsed study file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Study {
    /// Short name (`forward`, `omni`, …).
    pub name: String,
    /// One line on what it tests.
    pub title: String,
    /// Seeds every condition is trained with.
    pub seeds: Vec<u64>,
    /// Conditions in file order: (id, condition).
    pub conditions: Vec<(String, Condition)>,
    /// Scales by name (`paper`, `laptop`, `smoke`).
    pub scales: BTreeMap<String, Scale>,
    /// The tilt-isolating comparisons (Sec. V-C): pairs (flat condition,
    /// tilted condition) that differ in the tilted-gravity field alone.
    /// Empty: every such pair the conditions hold.
    #[serde(default)]
    pub tilt_pairs: Vec<(String, String)>,
}

/// Scale sets shared by study files (`experiments/scales/`), by the name a
/// study gives in `scales = "…"`. Embedded, so that a study's text resolves
/// the same everywhere it is parsed (the CLI, the server, a worker) without
/// reading files a client names.
pub const SHARED_SCALES: &[(&str, &str)] = &[
    (
        "sagittal",
        include_str!("../../experiments/scales/sagittal.toml"),
    ),
    (
        "g1_12dof",
        include_str!("../../experiments/scales/g1_12dof.toml"),
    ),
];

/// The `[scale.*]` tables of the shared set `name`.
fn shared_scale_tables(name: &str, origin: &str) -> Result<toml::Table, LocoError> {
    let Some((_, text)) = SHARED_SCALES.iter().find(|(n, _)| *n == name) else {
        let known: Vec<&str> = SHARED_SCALES.iter().map(|(n, _)| *n).collect();
        return Err(spec_err(
            origin,
            "scales",
            format!("no shared scale set `{name}` (known: {})", known.join(", ")),
        ));
    };
    let at = format!("experiments/scales/{name}.toml");
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| spec_err(&at, "", format!("not valid TOML: {e}")))?;
    if let Some(k) = doc.keys().find(|k| *k != "scale") {
        return Err(spec_err(
            &at,
            k,
            "unknown key (a scale set holds only [scale.*])",
        ));
    }
    match doc.remove("scale") {
        Some(toml::Value::Table(t)) => Ok(t),
        _ => Err(spec_err(&at, "scale", "is missing or not a table")),
    }
}

/// The top-level keys of a study file.
const STUDY_KEYS: &[&str] = &[
    "name",
    "title",
    "seeds",
    "scales",
    "defaults",
    "condition",
    "scale",
    "tilt_pairs",
];

fn spec_err(at: &str, key: &str, problem: impl Into<String>) -> LocoError {
    LocoError::Spec {
        at: at.to_string(),
        key: key.to_string(),
        problem: problem.into(),
    }
}

/// Applies every key of `table` to `target` through `set`, naming `at.key` on error.
fn apply_table(
    table: &toml::Table,
    at: &str,
    keys: &[&str],
    mut set: impl FnMut(&str, toml::Value) -> Result<bool, String>,
) -> Result<(), LocoError> {
    for (k, v) in table {
        match set(k, v.clone()) {
            Ok(true) => {}
            Ok(false) => {
                return Err(spec_err(
                    at,
                    k,
                    format!("unknown key (known: {})", keys.join(", ")),
                ));
            }
            Err(e) => return Err(spec_err(at, k, e)),
        }
    }
    Ok(())
}

fn sub_table<'a>(v: &'a toml::Value, at: &str, key: &str) -> Result<&'a toml::Table, LocoError> {
    v.as_table()
        .ok_or_else(|| spec_err(at, key, "must be a table"))
}

/// The longest name, title or label a study may give [characters].
pub const MAX_TEXT_CHARS: usize = 200;

/// Checks a name, title or label that tables, figures and the dashboard
/// print: no control characters (a NUL or a carriage return in a label
/// once broke the LaTeX and CSV exports) and at most [`MAX_TEXT_CHARS`].
pub fn check_text(s: &str) -> Result<(), String> {
    if let Some(c) = s.chars().find(|c| c.is_control()) {
        return Err(format!(
            "must not contain control characters (found U+{:04X})",
            c as u32
        ));
    }
    let n = s.chars().count();
    if n > MAX_TEXT_CHARS {
        return Err(format!(
            "must be at most {MAX_TEXT_CHARS} characters, got {n}"
        ));
    }
    Ok(())
}

/// What a study's results are read through: per condition its tilt, its
/// place in the 2 × 2 design and its AMP reward, the full method, and the
/// tilt-isolating pairs. Study-domain facts, derived from the conditions.
impl Study {
    /// θ_init per condition [deg], 0 without the tilted-gravity field.
    pub fn tilts(&self) -> BTreeMap<String, f64> {
        self.conditions
            .iter()
            .map(|(id, c)| (id.clone(), if c.tilt { c.theta_init_deg } else { 0.0 }))
            .collect()
    }

    /// Per condition its 2 × 2 factors (Sec. IV-C): any part of the
    /// PDW-inspired curriculum (tilt, band, positive-work penalty or the
    /// command curriculum), and AMP.
    pub fn factors(&self) -> BTreeMap<String, (bool, bool)> {
        self.conditions
            .iter()
            .map(|(id, c)| {
                let curriculum =
                    c.tilt || c.velocity_band || c.positive_work || c.command_curriculum;
                (id.clone(), (curriculum, c.amp))
            })
            .collect()
    }

    /// The full method: tilt, band and positive-work penalty together, other
    /// than the baseline (the first condition).
    pub fn full_method(&self) -> Option<&str> {
        self.conditions
            .iter()
            .skip(1)
            .find(|(_, c)| c.tilt && c.velocity_band && c.positive_work)
            .map(|(id, _)| id.as_str())
    }

    /// The tilt-isolating pairs (flat, tilted) of Sec. V-C: those the study
    /// file names, or else each tilted condition with the one that is the
    /// same in everything but the tilted-gravity field.
    pub fn tilt_isolating_pairs(&self) -> Vec<(String, String)> {
        if !self.tilt_pairs.is_empty() {
            return self.tilt_pairs.clone();
        }
        let conditions = &self.conditions;
        conditions
            .iter()
            .filter(|(_, c)| c.tilt)
            .filter_map(|(tid, t)| {
                let flat = Condition {
                    tilt: false,
                    label: String::new(),
                    ..t.clone()
                };
                conditions
                    .iter()
                    .find(|(_, c)| {
                        !c.tilt
                            && Condition {
                                label: String::new(),
                                // θ values are inert without the tilt.
                                theta_init_deg: t.theta_init_deg,
                                theta_back_deg: t.theta_back_deg,
                                ..c.clone()
                            } == flat
                    })
                    .map(|(fid, _)| (fid.clone(), tid.clone()))
            })
            .collect()
    }

    /// How each AMP condition scales r^AMP.
    pub fn amp_rewards(&self) -> BTreeMap<String, AmpReward> {
        self.conditions
            .iter()
            .filter(|(_, c)| c.amp)
            .map(|(id, c)| (id.clone(), c.amp_reward))
            .collect()
    }
}

impl Study {
    /// Parses study source text; `origin` (usually the file name) prefixes every error.
    pub fn parse(source: &str, origin: &str) -> Result<Study, LocoError> {
        let doc: toml::Table = source
            .parse()
            .map_err(|e: toml::de::Error| LocoError::Spec {
                at: origin.to_string(),
                key: String::new(),
                problem: format!("not valid TOML: {e}"),
            })?;
        for k in doc.keys() {
            if !STUDY_KEYS.contains(&k.as_str()) {
                return Err(spec_err(
                    origin,
                    k,
                    format!("unknown key (known: {})", STUDY_KEYS.join(", ")),
                ));
            }
        }
        let string = |key: &str| -> Result<String, LocoError> {
            match doc.get(key) {
                Some(toml::Value::String(s)) if !s.is_empty() => Ok(s.clone()),
                Some(_) => Err(spec_err(origin, key, "must be a non-empty string")),
                None => Err(spec_err(origin, key, "is missing")),
            }
        };
        let name = string("name")?;
        let title = string("title")?;
        check_text(&name).map_err(|p| spec_err(origin, "name", p))?;
        check_text(&title).map_err(|p| spec_err(origin, "title", p))?;
        let seeds: Vec<u64> = match doc.get("seeds") {
            Some(v) => Vec::<u64>::deserialize(v.clone())
                .map_err(|e| spec_err(origin, "seeds", e.to_string()))?,
            None => return Err(spec_err(origin, "seeds", "is missing")),
        };
        if seeds.is_empty() {
            return Err(spec_err(origin, "seeds", "must list at least one seed"));
        }
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        if sorted.windows(2).any(|w| w[0] == w[1]) {
            return Err(spec_err(origin, "seeds", "lists a seed twice"));
        }
        let defaults = match doc.get("defaults") {
            Some(v) => sub_table(v, origin, "defaults")?.clone(),
            None => toml::Table::new(),
        };
        let mut base = Condition::default();
        let at_defaults = format!("{origin}: defaults");
        apply_table(&defaults, &at_defaults, Condition::KEYS, |k, v| {
            base.set(k, v)
        })?;
        let conds = match doc.get("condition") {
            Some(v) => sub_table(v, origin, "condition")?,
            None => {
                return Err(spec_err(
                    origin,
                    "condition",
                    "is missing: a study needs conditions",
                ));
            }
        };
        let mut conditions = Vec::new();
        for (id, v) in conds {
            check_id(id).map_err(|p| spec_err(origin, &format!("condition.{id}"), p))?;
            let at = format!("{origin}: condition.{id}");
            let t = sub_table(v, origin, &format!("condition.{id}"))?;
            let mut c = base.clone();
            apply_table(t, &at, Condition::KEYS, |k, v| c.set(k, v))?;
            if c.label.is_empty() {
                c.label = id.clone();
            }
            c.validate(&at)?;
            conditions.push((id.clone(), c));
        }
        if conditions.is_empty() {
            return Err(spec_err(
                origin,
                "condition",
                "must define at least one condition",
            ));
        }
        // A shared set's scales first, then the study's own tables on top,
        // key by key.
        let shared = match doc.get("scales") {
            Some(toml::Value::String(name)) => shared_scale_tables(name, origin)?,
            Some(_) => return Err(spec_err(origin, "scales", "must be a string")),
            None => toml::Table::new(),
        };
        let own = match doc.get("scale") {
            Some(v) => sub_table(v, origin, "scale")?.clone(),
            None if !shared.is_empty() => toml::Table::new(),
            None => {
                return Err(spec_err(
                    origin,
                    "scale",
                    "is missing: name at least one scale, or a shared set with `scales`",
                ));
            }
        };
        let mut scales = BTreeMap::new();
        for (id, v) in shared.iter().chain(&own) {
            check_id(id).map_err(|p| spec_err(origin, &format!("scale.{id}"), p))?;
            let at = format!("{origin}: scale.{id}");
            let t = sub_table(v, origin, &format!("scale.{id}"))?;
            let s: &mut Scale = scales.entry(id.clone()).or_default();
            apply_table(t, &at, Scale::KEYS, |k, v| s.set(k, v))?;
        }
        for (id, s) in &scales {
            s.validate(&format!("{origin}: scale.{id}"))?;
        }
        let tilt_pairs: Vec<(String, String)> = match doc.get("tilt_pairs") {
            Some(v) => Vec::<(String, String)>::deserialize(v.clone()).map_err(|e| {
                spec_err(
                    origin,
                    "tilt_pairs",
                    format!("must be [[flat, tilted], …]: {e}"),
                )
            })?,
            None => Vec::new(),
        };
        for (i, (flat, tilted)) in tilt_pairs.iter().enumerate() {
            let find = |id: &str| conditions.iter().find(|(c, _)| c == id).map(|(_, c)| c);
            let key = format!("tilt_pairs[{i}]");
            match (find(flat), find(tilted)) {
                (Some(f), Some(t)) if !f.tilt && t.tilt => {}
                (Some(_), Some(_)) => {
                    return Err(spec_err(
                        origin,
                        &key,
                        format!("`{flat}` must train without the tilt and `{tilted}` with it"),
                    ));
                }
                _ => {
                    return Err(spec_err(
                        origin,
                        &key,
                        format!("`{flat}` and `{tilted}` must both be conditions of the study"),
                    ));
                }
            }
        }
        Ok(Study {
            name,
            title,
            seeds,
            conditions,
            scales,
            tilt_pairs,
        })
    }

    /// Reads and parses a study file.
    pub fn load(path: &Path) -> Result<Study, LocoError> {
        let origin = path.display().to_string();
        let source = std::fs::read_to_string(path).map_err(|e| LocoError::Io {
            path: origin.clone(),
            source: e,
        })?;
        Study::parse(&source, &origin)
    }

    /// The condition with id `id`.
    pub fn condition(&self, id: &str) -> Result<&Condition, LocoError> {
        self.conditions
            .iter()
            .find(|(c, _)| c == id)
            .map(|(_, c)| c)
            .ok_or_else(|| {
                let known: Vec<&str> = self.conditions.iter().map(|(c, _)| c.as_str()).collect();
                spec_err(
                    &format!("study {}", self.name),
                    "condition",
                    format!("no condition `{id}` (known: {})", known.join(", ")),
                )
            })
    }

    /// The scale named `name`.
    pub fn scale(&self, name: &str) -> Result<&Scale, LocoError> {
        self.scales.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.scales.keys().map(String::as_str).collect();
            spec_err(
                &format!("study {}", self.name),
                "scale",
                format!("no scale `{name}` (known: {})", known.join(", ")),
            )
        })
    }
}

fn check_id(id: &str) -> Result<(), String> {
    if !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_')
    {
        Ok(())
    } else {
        Err("ids use lowercase letters, digits, '-' and '_'".into())
    }
}

/// Parses `KEY=VALUE`; VALUE is read as TOML (`true`, `40`, `[0, 1]`,
/// `"mlp"`), and as a bare string if it is not valid TOML.
pub fn parse_assignment(s: &str) -> Result<(String, toml::Value), LocoError> {
    let Some((k, v)) = s.split_once('=') else {
        return Err(spec_err(OVERRIDES_ORIGIN, s, "expected KEY=VALUE"));
    };
    let k = k.trim().to_string();
    let v = v.trim();
    let value = match format!("v = {v}").parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(v.into())),
        Err(_) => toml::Value::String(v.into()),
    };
    Ok((k, value))
}

/// Where an override's error says it is: the CLI's flag (the service
/// names the same overrides by its request field, `set`).
pub const OVERRIDES_ORIGIN: &str = "--set";

/// Applies `--set KEY=VALUE` overrides: a key of the condition or of the
/// scale (no key is both). Unknown keys and bad values are errors.
pub fn apply_overrides(
    condition: &mut Condition,
    scale: &mut Scale,
    sets: &[String],
) -> Result<(), LocoError> {
    for s in sets {
        let (k, v) = parse_assignment(s)?;
        let done = condition
            .set(&k, v.clone())
            .map_err(|e| spec_err(OVERRIDES_ORIGIN, &k, e))?
            || scale
                .set(&k, v)
                .map_err(|e| spec_err(OVERRIDES_ORIGIN, &k, e))?;
        if !done {
            return Err(spec_err(
                OVERRIDES_ORIGIN,
                &k,
                format!(
                    "unknown key (condition: {}; scale: {})",
                    Condition::KEYS.join(", "),
                    Scale::KEYS.join(", ")
                ),
            ));
        }
    }
    condition.validate(OVERRIDES_ORIGIN)?;
    scale.validate(OVERRIDES_ORIGIN)?;
    Ok(())
}
