//! One run, end to end: a (study, condition, seed, scale) resolved into a
//! [`RunSpec`], trained into a run directory with checkpoints and a
//! per-update training log (resuming from the last checkpoint if the
//! directory has one), and evaluated under nominal dynamics.
//!
//! Run directory: `run.json` (the spec), `checkpoint.safetensors` (the
//! latest full trainer state, with the curriculum in its blob),
//! `train_log.jsonl` (one [`UpdateLog`] per line).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::DType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rl::amp::AmpConfig;
use rl::{Policy, PpoConfig, Trainer, VecEnv};
use serde::{Deserialize, Serialize};
use sim::{Randomization, Robot};

use crate::amp;
use crate::command::{self, CommandContext};
use crate::curriculum::Schedule;
use crate::error::{LocoError, Result};
use crate::gait::{GaitRecorder, GaitTrace};
use crate::rollout::{Rollout, RolloutMeta, RolloutRecorder};
use crate::spec::{CommandSet, Condition, Scale, Study, apply_overrides};
use crate::stride::{PhaseBins, PhaseMetrics};
use crate::task::{
    AmpLog, AmpOptions, CurriculumState, EpisodeSummary, LocomotionEnv, RolloutStats, TaskOptions,
};

/// The update a checkpoint's bytes were written after, once they read as
/// a checkpoint (`rl::checkpoint::update_of`).
pub use rl::checkpoint::update_of as checkpoint_update;

/// Everything that defines a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Study name.
    pub study: String,
    /// Condition id within the study.
    pub condition_id: String,
    /// The condition after overrides.
    pub condition: Condition,
    /// Scale name.
    pub scale_name: String,
    /// The scale after overrides.
    pub scale: Scale,
    /// Seed.
    pub seed: u64,
    /// The `KEY=VALUE` overrides applied, in order.
    pub overrides: Vec<String>,
}

impl RunSpec {
    /// Resolves a run of `study`, applying `sets` to its condition and scale.
    pub fn resolve(
        study: &Study,
        condition_id: &str,
        scale_name: &str,
        seed: u64,
        sets: &[String],
    ) -> Result<RunSpec> {
        let mut condition = study.condition(condition_id)?.clone();
        let mut scale = study.scale(scale_name)?.clone();
        apply_overrides(&mut condition, &mut scale, sets)?;
        if scale.symmetric() && scale.arch(condition.policy).is_recurrent() {
            return Err(LocoError::Spec {
                at: format!("scale.{scale_name}"),
                key: if scale.symmetry_augment {
                    "symmetry_augment"
                } else {
                    "mirror_loss_coef"
                }
                .into(),
                problem: format!(
                    "symmetry needs a feed-forward policy; condition {condition_id} trains an LSTM \
                     (set policy_override = \"mlp\")"
                ),
            });
        }
        Ok(RunSpec {
            study: study.name.clone(),
            condition_id: condition_id.into(),
            condition,
            scale_name: scale_name.into(),
            scale,
            seed,
            overrides: sets.to_vec(),
        })
    }

    /// The evaluation a finished run gets: each protocol with its episode
    /// count, in the order the worker runs them (fixed speeds, the
    /// forward-only protocol, the random commands of an omnidirectional
    /// condition, push recovery). The server checks a run's stored episodes
    /// against it before the run may succeed.
    pub fn evaluation_plan(&self) -> Vec<(Protocol, usize)> {
        let s = &self.scale;
        let mut plan: Vec<(Protocol, usize)> = s
            .eval_speeds
            .iter()
            .map(|v| (Protocol::FixedSpeed(*v), s.eval_episodes))
            .collect();
        if s.phase_episodes > 0 {
            plan.push((Protocol::ForwardPhase, s.phase_episodes));
        }
        if self.condition.commands == CommandSet::Omni && s.omni_episodes > 0 {
            plan.push((Protocol::OmniRandom, s.omni_episodes));
        }
        if s.push_episodes > 0 {
            plan.push((Protocol::PushRecovery(PUSH_SPEED), s.push_episodes));
        }
        plan
    }

    /// How many episodes the evaluation plan stores per protocol name.
    pub fn expected_episodes(&self) -> std::collections::BTreeMap<&'static str, usize> {
        let mut out = std::collections::BTreeMap::new();
        for (p, n) in self.evaluation_plan() {
            *out.entry(p.name()).or_insert(0) += n;
        }
        out
    }

    /// The PPO settings of this run (tab:impl_ppo with the scale's sizes).
    pub fn ppo_config(&self) -> PpoConfig {
        let mut c = PpoConfig::paper(self.scale.arch(self.condition.policy));
        c.steps_per_env = self.scale.steps_per_env;
        c.epochs = self.scale.epochs;
        c.minibatches = self.scale.minibatches;
        c.update_shards = self.scale.update_shards;
        c.learning_rate = self.scale.learning_rate;
        c.desired_kl = Some(self.scale.desired_kl);
        c.normalize_obs = self.scale.normalize_obs;
        c.entropy_coef = self.scale.entropy_coef;
        c.init_std = self.scale.init_noise_std;
        c.symmetry = self.scale.symmetric().then_some(rl::ppo::SymmetryConfig {
            augment: self.scale.symmetry_augment,
            mirror_loss_coef: self.scale.mirror_loss_coef,
        });
        c
    }

    pub(crate) fn robot(&self) -> Result<Robot> {
        Ok(Robot::by_name(&self.scale.robot)?)
    }

    /// The scale's engine (checked by `Scale::validate`).
    pub(crate) fn engine(&self) -> Result<sim::Engine> {
        Ok(self.scale.engine)
    }

    /// The scale's gait terms and clock (off unless the scale sets them).
    pub fn gait_shaping(&self) -> crate::reward::GaitShaping {
        crate::reward::GaitShaping {
            weight: self.scale.air_time_reward,
            threshold: self.scale.air_time_threshold,
            clock_period: self.scale.gait_clock_period,
            contact_weight: self.scale.gait_contact_reward,
        }
    }

    /// The reference clips and discriminator settings of an AMP condition
    /// (Table impl_amp, sizes from the scale); None for the others.
    pub fn amp_options(&self, robot: &Robot) -> Result<Option<AmpOptions>> {
        if !self.condition.amp {
            return Ok(None);
        }
        let s = &self.scale;
        Ok(Some(AmpOptions {
            clips: amp::load_clips(&s.amp_clips, robot)?,
            config: AmpConfig {
                hidden: s.amp_hidden.clone(),
                batch: s.amp_batch,
                replay_size: s.amp_replay,
                steps: s.amp_steps,
                ..AmpConfig::default()
            },
        }))
    }
}

/// One line of the training log, and one row of a run's curve as the
/// worker uploads it and the server stores it. A field missing from a row
/// (one logged before the field existed, or a client that sends only some)
/// reads as its default; one of the wrong type is refused with its name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UpdateLog {
    /// Updates done (1 after the first).
    pub update: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Curriculum counter k [episodes] during this update.
    pub k: f64,
    /// σ(k).
    pub sigma: f64,
    /// θ(k) [deg].
    pub theta_deg: f64,
    /// The forward study's v_x* range after this update.
    pub speed_range: [f64; 2],
    /// Mean reward per step.
    pub mean_reward: f64,
    /// The rollout's statistics: reward terms, episode length, step events.
    #[serde(flatten)]
    pub rollout: RolloutStats,
    /// Mean return of the last ≤ 100 episodes.
    pub mean_episode_return: Option<f64>,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean action std.
    pub action_std: f64,
    /// Mean KL of the update.
    pub kl: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Wall-clock seconds since this process started training.
    pub elapsed_s: f64,
    /// Seconds collecting in this update.
    pub collect_s: f64,
    /// Of those, seconds stepping the task (simulation, rewards,
    /// observations); the rest is the policy's inference and GAE.
    #[serde(default)]
    pub env_s: f64,
    /// Seconds in the PPO epochs.
    pub learn_s: f64,
    /// Mean mirror loss of the update (symmetric scales; 0 otherwise).
    #[serde(default)]
    pub mirror_loss: f64,
    /// The motion prior's statistics (AMP conditions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amp: Option<AmpLog>,
}

/// Files of a run directory.
pub struct RunDir {
    /// The directory.
    pub root: PathBuf,
}

impl RunDir {
    /// The run directory at `root`.
    pub fn new(root: &Path) -> RunDir {
        RunDir {
            root: root.to_path_buf(),
        }
    }
    /// `run.json`.
    pub fn spec(&self) -> PathBuf {
        self.root.join("run.json")
    }
    /// The latest checkpoint.
    pub fn checkpoint(&self) -> PathBuf {
        self.root.join("checkpoint.safetensors")
    }
    /// The training log.
    pub fn log(&self) -> PathBuf {
        self.root.join("train_log.jsonl")
    }
    /// A run directory of its own holding the checkpoint of
    /// [`Scale::convergence_update`](crate::spec::Scale::convergence_update)
    /// and a copy of `run.json`, so that it evaluates like any run
    /// (`pdwlab eval --run DIR/convergence`).
    pub fn convergence(&self) -> PathBuf {
        self.root.join("convergence")
    }

    /// The checkpoints kept at `keep_checkpoints`: `checkpoints/`.
    pub fn kept(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// The run directory keeping update `update`'s checkpoint
    /// (`checkpoints/u000250`: zero-padded, so that names sort by update).
    pub fn kept_at(&self, update: u64) -> PathBuf {
        self.kept().join(format!("u{update:06}"))
    }

    /// The checkpoints kept so far, (update, run directory), by update.
    pub fn kept_checkpoints(&self) -> Result<Vec<(u64, PathBuf)>> {
        let dir = self.kept();
        if !dir.exists() {
            return Ok(Vec::new());
        }
        let mut out = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| io(&dir, e))? {
            let path = entry.map_err(|e| io(&dir, e))?.path();
            let update = path
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix('u'))
                .and_then(|n| n.parse::<u64>().ok());
            if let Some(u) = update
                && RunDir::new(&path).checkpoint().is_file()
            {
                out.push((u, path));
            }
        }
        out.sort();
        Ok(out)
    }

    /// Reads `run.json`.
    pub fn read_spec(&self) -> Result<RunSpec> {
        let p = self.spec();
        let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
        serde_json::from_str(&text).map_err(|e| LocoError::Spec {
            at: p.display().to_string(),
            key: String::new(),
            problem: e.to_string(),
        })
    }
}

/// Copies the run's spec and its latest checkpoint into the run directory
/// `to` ([`RunDir::convergence`], [`RunDir::kept_at`]), replacing what a
/// previous attempt left there.
fn keep_checkpoint(rd: &RunDir, to: &Path) -> Result<()> {
    let to = RunDir::new(to);
    std::fs::create_dir_all(&to.root).map_err(|e| io(&to.root, e))?;
    for (from, into) in [(rd.spec(), to.spec()), (rd.checkpoint(), to.checkpoint())] {
        std::fs::copy(&from, &into).map_err(|e| io(&into, e))?;
    }
    Ok(())
}

fn io(p: &Path, e: std::io::Error) -> LocoError {
    LocoError::Io {
        path: p.display().to_string(),
        source: e,
    }
}

/// Domain randomisation of a training run.
fn training_randomization(scale: &Scale) -> Randomization {
    if scale.randomize {
        Randomization::paper()
    } else {
        Randomization::none()
    }
}

/// Evaluation is under nominal dynamics (Sec. IV-D): nominal friction and
/// mass and no pushes; only the reset pose and joint velocities vary, so
/// the episodes differ.
pub fn evaluation_randomization() -> Randomization {
    Randomization {
        reset_xy: 0.5,
        reset_yaw: true,
        reset_joint_velocity: 1.0,
        ..Randomization::none()
    }
}

/// Seed of the environments: a stream apart from the trainer's, and a
/// fresh one at each resume (the episodes restart there).
fn env_seed(seed: u64, update: u64) -> u64 {
    seed ^ 0x5EED_0FE4_F100_0000 ^ update.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// What a finished (or stopped) training reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Updates done.
    pub updates: u64,
    /// Environment steps done in this process.
    pub env_steps: u64,
    /// Wall-clock seconds of this process.
    pub seconds: f64,
    /// Whether it resumed from a checkpoint.
    pub resumed_from: Option<u64>,
}

/// What `train` tells its caller after each update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Checkpointed {
    /// No checkpoint was written with this update.
    No,
    /// `checkpoint.safetensors` now holds the state after this update (and
    /// the log is flushed up to it).
    Yes,
}

/// Trains `spec` into `dir` on `threads` threads, calling `on_update` after
/// every update (once its checkpoint, if due, is written); `stop` is polled
/// between updates, and a stop writes a checkpoint before returning.
/// A directory holding a checkpoint of the same spec resumes from it.
pub fn train(
    spec: &RunSpec,
    dir: &Path,
    threads: usize,
    mut on_update: impl FnMut(&UpdateLog, Checkpointed),
    stop: &dyn Fn() -> bool,
) -> Result<TrainSummary> {
    let rd = RunDir::new(dir);
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    if rd.spec().exists() {
        let existing = rd.read_spec()?;
        if &existing != spec {
            return Err(LocoError::Spec {
                at: rd.spec().display().to_string(),
                key: "run".into(),
                problem: "the directory holds a different run; choose another --out".into(),
            });
        }
    } else {
        let text = serde_json::to_string_pretty(spec)
            .map_err(|e| LocoError::Unsupported(e.to_string()))?;
        std::fs::write(rd.spec(), text).map_err(|e| io(&rd.spec(), e))?;
    }
    let robot = spec.robot()?;
    let total = spec.scale.updates;
    let resume = rd.checkpoint().exists();
    let amp = spec.amp_options(&robot)?;
    let make_env = |update: u64| {
        LocomotionEnv::new(
            &robot,
            &spec.condition,
            TaskOptions {
                envs: spec.scale.envs,
                seed: env_seed(spec.seed, update),
                threads,
                history: spec.scale.history,
                episode_seconds: spec.scale.episode_seconds,
                guidance: true,
                fixed_commands: None,
                record_strides: false,
                randomization: training_randomization(&spec.scale),
                engine: spec.engine()?,
                amp: amp.clone(),
                gait: spec.gait_shaping(),
            },
        )
    };
    let (mut env, mut trainer, resumed_from) = if resume {
        // Peek the update counter through a throwaway environment of the same sizes.
        let probe = make_env(0)?;
        let (mut trainer, blob, mut extra) = Trainer::load_with(&rd.checkpoint(), &probe)?;
        drop(probe);
        let at = trainer.updates();
        let mut env = make_env(at)?;
        env.restore_prior(&mut extra)?;
        let state: CurriculumState = serde_json::from_slice(&blob)
            .map_err(|e| LocoError::Unsupported(format!("checkpoint blob: {e}")))?;
        env.restore_curriculum(&state);
        trainer.restart_episodes(&env)?;
        truncate_log(&rd.log(), at)?;
        (env, trainer, Some(at))
    } else {
        let env = make_env(0)?;
        let trainer = Trainer::new(spec.ppo_config(), &env, spec.seed, DType::F32)?;
        if rd.log().exists() {
            std::fs::remove_file(rd.log()).map_err(|e| io(&rd.log(), e))?;
        }
        (env, trainer, None)
    };
    let schedule = Schedule {
        k_w: spec.condition.k_w,
        k_t: spec.condition.k_t,
        k_final: spec.condition.k_final,
    };
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(rd.log())
        .map_err(|e| io(&rd.log(), e))?;
    let t0 = Instant::now();
    let mut steps = 0u64;
    let batch = (spec.scale.envs * spec.scale.steps_per_env) as u64;
    let save = |trainer: &Trainer, env: &LocomotionEnv| -> Result<()> {
        let blob = serde_json::to_vec(&env.curriculum_state())
            .map_err(|e| LocoError::Unsupported(e.to_string()))?;
        trainer.save_with(&rd.checkpoint(), &blob, env.prior_state()?)?;
        Ok(())
    };
    while trainer.updates() < total {
        if stop() {
            break;
        }
        let done = trainer.updates();
        env.set_progress(schedule.k_at(done, total));
        trainer.set_kl_scale(spec.scale.kl_scale_at(done, total));
        let (k, _, sigma, theta) = env.progress();
        let stats = trainer.update(&mut env)?;
        let amp = env.update_prior()?;
        steps += batch;
        let finished = env.take_finished();
        let rollout = env.take_stats(&finished);
        let line = UpdateLog {
            update: stats.update,
            env_steps: stats.update * batch,
            k,
            sigma,
            theta_deg: theta.to_degrees(),
            speed_range: env.curriculum_state().speed_range,
            mean_reward: stats.mean_reward,
            rollout,
            mean_episode_return: stats.mean_episode_return,
            learning_rate: stats.learning_rate,
            action_std: stats.action_std,
            kl: stats.kl,
            value_loss: stats.value_loss,
            elapsed_s: t0.elapsed().as_secs_f64(),
            collect_s: stats.collect_seconds,
            env_s: stats.env_seconds,
            learn_s: stats.learn_seconds,
            mirror_loss: stats.mirror_loss,
            amp,
        };
        let text =
            serde_json::to_string(&line).map_err(|e| LocoError::Unsupported(e.to_string()))?;
        writeln!(log, "{text}").map_err(|e| io(&rd.log(), e))?;
        let due = stats.update % spec.scale.checkpoint_every == 0 || stats.update == total;
        if due {
            log.flush().map_err(|e| io(&rd.log(), e))?;
            save(&trainer, &env)?;
            if Some(stats.update) == spec.scale.convergence_update() {
                keep_checkpoint(&rd, &rd.convergence())?;
            }
            if spec.scale.keep_checkpoints {
                keep_checkpoint(&rd, &rd.kept_at(stats.update))?;
            }
        }
        on_update(
            &line,
            if due {
                Checkpointed::Yes
            } else {
                Checkpointed::No
            },
        );
    }
    log.flush().map_err(|e| io(&rd.log(), e))?;
    if trainer.updates() % spec.scale.checkpoint_every != 0 && trainer.updates() != total {
        save(&trainer, &env)?;
    }
    Ok(TrainSummary {
        updates: trainer.updates(),
        env_steps: steps,
        seconds: t0.elapsed().as_secs_f64(),
        resumed_from,
    })
}

/// Drops log lines past update `at` (written after the checkpoint a resume starts from).
fn truncate_log(path: &Path, at: u64) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
    let mut kept = String::new();
    for line in text.lines() {
        let update = serde_json::from_str::<serde_json::Value>(line)
            .ok()
            .and_then(|v| v.get("update").and_then(|u| u.as_u64()));
        if matches!(update, Some(u) if u <= at) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    std::fs::write(path, kept).map_err(|e| io(path, e))
}

/// The training log of a run directory.
pub fn read_log(dir: &Path) -> Result<Vec<UpdateLog>> {
    let p = RunDir::new(dir).log();
    let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l).map_err(|e| LocoError::Spec {
                at: p.display().to_string(),
                key: String::new(),
                problem: e.to_string(),
            })
        })
        .collect()
}

/// An evaluation protocol, under nominal dynamics with guidance off
/// (Sec. IV-D). Each environment runs one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Protocol {
    /// The forward study's fixed commanded speed v_x* [m/s] (Sec. V-A).
    FixedSpeed(f64),
    /// The forward-only phase protocol: v_x* ~ U(0.4, 1.6) m/s, v_y* and
    /// yaw rate zero (Sec. IV-D "Phase-Resolved Joint Power").
    ForwardPhase,
    /// The omnidirectional random-command protocol (App. F): one command
    /// per episode from the full deployment distribution (no curriculum),
    /// binned afterwards by [`command::direction_bin`].
    OmniRandom,
    /// One fixed command (v_x*, v_y*, ω_z*) for every episode (the
    /// walking check of the omnidirectional robot, [`OMNI_CHECK`]).
    Command([f64; 3]),
    /// Push recovery at a fixed forward speed: the training pushes
    /// (tab:impl_sim: Δv ~ U(±0.5) m/s every 5 s) under otherwise nominal
    /// dynamics; reported as survival (Sec. V-A).
    PushRecovery(f64),
}

/// Commanded forward speed of the push-recovery protocol [m/s] (the paper
/// does not give one; the forward study's middle speed).
pub const PUSH_SPEED: f64 = 1.0;

/// The commands a walking omnidirectional policy must follow (issue 20's
/// criterion): forward 1.0 m/s, backward 0.5 m/s, lateral 0.5 m/s, and
/// turning at 0.5 rad/s while walking 0.5 m/s.
pub const OMNI_CHECK: [(&str, [f64; 3]); 4] = [
    ("forward", [1.0, 0.0, 0.0]),
    ("backward", [-0.5, 0.0, 0.0]),
    ("lateral", [0.0, 0.5, 0.0]),
    ("turning", [0.5, 0.0, 0.5]),
];

/// A command of [`OMNI_CHECK`] is walked when its episodes survive at
/// least this often …
pub const WALK_SURVIVAL: f64 = 0.95;
/// … with planar tracking error [m/s] and yaw-rate error [rad/s] below
/// this …
pub const WALK_TRACKING: f64 = 0.2;
/// … and gait symmetry at least this.
pub const WALK_SYMMETRY: f64 = 0.85;

/// A forward-study policy walks like the paper's at a commanded speed when
/// its episodes there survive at least this often …
pub const FORWARD_WALK_SURVIVAL: f64 = 0.95;
/// … with a sagittal tracking error [m/s] below this (the paper: 0.085 ±
/// 0.005 for the baseline at 1.0 m/s) …
pub const FORWARD_WALK_TRACKING: f64 = 0.10;
/// … and gait symmetry at least this (the paper: 0.93–0.98 for every
/// principal condition). Not the paper's rule: the bar a laptop study's
/// policies must clear before their CoT is compared with the paper's.
pub const FORWARD_WALK_SYMMETRY: f64 = 0.90;
/// The commanded speeds [m/s] at which a forward-study walker must meet
/// those criteria, besides the forward-only protocol (issue 18's check;
/// 2.0 m/s, the top of the command range, is evaluated but not required).
pub const FORWARD_WALK_SPEEDS: [f64; 3] = [0.5, 1.0, 1.5];

/// The stored protocol name of the convergence check's episodes: the
/// fixed-speed protocol at [`CONVERGENCE_SPEED`] on the checkpoint of
/// [`crate::spec::Scale::convergence_update`] (its update in each record's
/// `checkpoint_update`), to be compared with the final checkpoint's
/// episodes at that speed. The paper's runs converged at 15,000 updates; a
/// short run may still be learning when it stops, and its CoT then says
/// little (issue 18).
pub const CONVERGENCE_PROTOCOL: &str = "convergence";
/// The commanded speed of the convergence check [m/s] (issue 18 judges the
/// across-seed spread at 1.0 m/s).
pub const CONVERGENCE_SPEED: f64 = 1.0;
/// A run's CoT has converged when it changed by less than this fraction
/// from the convergence checkpoint to the last (issue 18: 3 % over the last
/// fifth of training).
pub const CONVERGED_CHANGE: f64 = 0.03;

/// The phase protocol's commanded-speed range [m/s] (Sec. IV-D).
pub const PHASE_SPEEDS: [f64; 2] = [0.4, 1.6];

impl Protocol {
    /// Every protocol's [`Protocol::name`].
    pub const NAMES: [&'static str; 5] = [
        "fixed_speed",
        "forward_phase",
        "omni_random",
        "command",
        "push_recovery",
    ];

    /// The name stored with each episode (one of [`Protocol::NAMES`]).
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::FixedSpeed(_) => "fixed_speed",
            Protocol::ForwardPhase => "forward_phase",
            Protocol::OmniRandom => "omni_random",
            Protocol::Command(_) => "command",
            Protocol::PushRecovery(_) => "push_recovery",
        }
    }

    /// The commanded speed, 0 where the protocol draws commands.
    pub fn speed(&self) -> f64 {
        match self {
            Protocol::FixedSpeed(v) | Protocol::PushRecovery(v) => *v,
            Protocol::ForwardPhase | Protocol::OmniRandom => 0.0,
            Protocol::Command(c) => c[0].hypot(c[1]),
        }
    }

    /// The dynamics of the protocol's episodes: nominal, with pushes for
    /// push recovery.
    pub(crate) fn randomization(&self) -> Randomization {
        let nominal = evaluation_randomization();
        match self {
            Protocol::PushRecovery(_) => {
                let paper = Randomization::paper();
                Randomization {
                    push_interval: paper.push_interval,
                    push_velocity: paper.push_velocity,
                    ..nominal
                }
            }
            _ => nominal,
        }
    }

    /// Each episode's command, drawn from `seed` where the protocol draws.
    pub(crate) fn commands(&self, episodes: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9A5E_0000);
        match self {
            Protocol::FixedSpeed(v) | Protocol::PushRecovery(v) => vec![[*v, 0.0, 0.0]; episodes],
            Protocol::Command(c) => vec![*c; episodes],
            Protocol::ForwardPhase => (0..episodes)
                .map(|_| [rng.random_range(PHASE_SPEEDS[0]..PHASE_SPEEDS[1]), 0.0, 0.0])
                .collect(),
            Protocol::OmniRandom => {
                // The deployment distribution: no curriculum, all sectors, full yaw range.
                let ctx = CommandContext {
                    set: CommandSet::Omni,
                    curriculum: false,
                    beta: 1.0,
                    speed_range: [0.0, 0.0],
                };
                (0..episodes)
                    .map(|_| command::sample(&mut rng, &ctx))
                    .collect()
            }
        }
    }
}

/// The evaluation's summary over its episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Commanded speed [m/s] (0 where the protocol draws commands).
    pub speed: f64,
    /// Episodes.
    pub episodes: usize,
    /// Fraction that lasted the whole episode.
    pub survival: f64,
    /// Mean velocity-tracking error (sagittal form for the forward study,
    /// planar otherwise) [m/s].
    pub tracking_error: f64,
    /// Mean yaw-rate tracking error [rad/s].
    pub tracking_error_yaw: f64,
    /// Mean realised speed d / (T Δt) [m/s].
    pub mean_speed: f64,
    /// Mean distance travelled (path length) [m].
    pub distance: f64,
    /// Mean straight-line displacement [m].
    pub displacement: f64,
    /// Mean CoT over episodes of at least 0.5 m.
    pub cot: Option<f64>,
    /// Mean CoT⁺.
    pub cot_pos: Option<f64>,
    /// Mean CoT⁻.
    pub cot_neg: Option<f64>,
    /// Mean gait symmetry (stance-duration ratio) over episodes with stances on both feet.
    pub gait_symmetry: Option<f64>,
    /// Mean step events per episode.
    pub step_events: f64,
    /// Mean progress along the commanded direction [m]
    /// (`EpisodeSummary::progress`).
    pub progress: f64,
    /// Fraction of the moving-command episodes that are stuck
    /// (`EpisodeSummary::stuck`); None without moving commands.
    pub stuck_rate: Option<f64>,
    /// Its complement, the tracking rate (`EpisodeSummary::tracking`).
    pub tracking_rate: Option<f64>,
    /// Mean positive-work shares of the sagittal groups (ankle pitch, knee,
    /// hip pitch) [%].
    pub group_work_shares: Option<[f64; 3]>,
    /// Table appjoint2's metrics over every populated speed bin of the
    /// pooled strides (App. C), None without accepted strides in 0.5–1.4 m/s.
    pub phase: Option<PhaseMetrics>,
    /// Every episode.
    pub records: Vec<EpisodeSummary>,
    /// Environment 0's first episode, pose by pose, when asked for (not
    /// part of the report's JSON: it is written and uploaded on its own).
    #[serde(skip)]
    pub gait: Option<GaitTrace>,
    /// The same episode in full, for a rerun recording, when asked for.
    #[serde(skip)]
    pub rollout: Option<Rollout>,
}

/// What an evaluation keeps of environment 0's first episode besides its
/// summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Capture {
    /// Its poses for the stride viewer ([`EvalReport::gait`]).
    pub gait: bool,
    /// Everything for a rerun recording ([`EvalReport::rollout`]).
    pub rollout: bool,
}

/// The environments and the policy of an evaluation rollout of the run in
/// `rd` under `protocol` (nominal dynamics, guidance off; the protocol's
/// commands drawn from `command_seed`, the environments from `env_seed`):
/// `evaluate`, the deploy-side recording and the simulated hardware logs
/// all start here, so they see the same task. A checkpoint whose sizes
/// are not the task's is refused.
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluation_setup(
    spec: &RunSpec,
    rd: &RunDir,
    protocol: Protocol,
    envs: usize,
    env_seed: u64,
    command_seed: u64,
    threads: usize,
    record_strides: bool,
) -> Result<(LocomotionEnv, Policy)> {
    let robot = spec.robot()?;
    let env = LocomotionEnv::new(
        &robot,
        &spec.condition,
        TaskOptions {
            envs,
            seed: env_seed,
            threads,
            history: spec.scale.history,
            episode_seconds: spec.scale.eval_episode_seconds,
            guidance: false,
            fixed_commands: Some(protocol.commands(envs, command_seed)),
            record_strides,
            randomization: protocol.randomization(),
            engine: spec.engine()?,
            amp: None,
            gait: spec.gait_shaping(),
        },
    )?;
    let policy = Policy::load(&rd.checkpoint())?;
    if policy.obs_dim() != env.obs_dim() || policy.action_dim() != env.action_dim() {
        return Err(LocoError::Unsupported(format!(
            "checkpoint expects {} observations and {} actions, the task has {} and {}",
            policy.obs_dim(),
            policy.action_dim(),
            env.obs_dim(),
            env.action_dim()
        )));
    }
    Ok((env, policy))
}

/// Evaluates the latest checkpoint of run `dir` under `protocol` over
/// `episodes` episodes (one per environment), guidance off, recording each
/// episode's strides (App. C). `trace` gets environment 0's first episode as
/// CSV rows; `capture` says what else the report keeps of it (its poses,
/// [`EvalReport::gait`]; all of it, [`EvalReport::rollout`]).
pub fn evaluate(
    dir: &Path,
    protocol: Protocol,
    episodes: usize,
    threads: usize,
    seed: u64,
    trace: Option<&mut dyn Write>,
    capture: Capture,
) -> Result<EvalReport> {
    let spec = RunDir::new(dir).read_spec()?;
    evaluate_as(
        &spec, dir, protocol, episodes, threads, seed, trace, capture,
    )
}

/// [`evaluate`] with `spec` in place of the run's own `run.json` (the same
/// checkpoint under another engine, for the cross-engine check: `pdwlab
/// bench engines`). The spec's task must be the checkpoint's.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_as(
    spec: &RunSpec,
    dir: &Path,
    protocol: Protocol,
    episodes: usize,
    threads: usize,
    seed: u64,
    trace: Option<&mut dyn Write>,
    capture: Capture,
) -> Result<EvalReport> {
    let mut trace = trace;
    let rd = RunDir::new(dir);
    if !rd.checkpoint().exists() {
        return Err(LocoError::Unsupported(format!(
            "{}: no checkpoint yet; train the run first",
            rd.checkpoint().display()
        )));
    }
    if episodes == 0 {
        return Err(LocoError::Spec {
            at: "eval".into(),
            key: "episodes".into(),
            problem: "must be at least 1".into(),
        });
    }
    let speed = protocol.speed();
    if !speed.is_finite() {
        return Err(LocoError::Spec {
            at: "eval".into(),
            key: "speed".into(),
            problem: "must be a number".into(),
        });
    }
    let (mut env, mut policy) = evaluation_setup(
        spec,
        &rd,
        protocol,
        episodes,
        seed ^ 0xE7A1_0000,
        seed,
        threads,
        true,
    )?;
    let mut records: Vec<Option<EpisodeSummary>> = vec![None; episodes];
    let mut obs = env.observe().0;
    let limit = env.episode_steps() as usize + 1;
    let mut poses = capture.gait.then(|| {
        GaitRecorder::start(
            &env,
            0,
            &spec.scale.robot,
            protocol.name(),
            protocol.speed(),
        )
    });
    let mut full = match capture.rollout {
        false => None,
        true => {
            let update = std::fs::read(rd.checkpoint())
                .ok()
                .and_then(|b| checkpoint_update(&b).ok());
            Some(RolloutRecorder::start(
                &env,
                0,
                RolloutMeta {
                    study: spec.study.clone(),
                    condition: spec.condition_id.clone(),
                    seed: spec.seed,
                    update,
                    robot: spec.scale.robot.clone(),
                    protocol: protocol.name().into(),
                    speed: protocol.speed(),
                    ..RolloutMeta::default()
                },
            ))
        }
    };
    if let Some(w) = trace.as_mut() {
        writeln!(
            w,
            "step,x,z,vx,vz,pitch_rate,left_contact,right_contact,power_pos,power_neg"
        )
        .map_err(|e| io(Path::new("trace"), e))?;
    }
    for step in 0..limit {
        let actions = policy.act(&obs)?;
        let out = env.step(&actions)?;
        if let Some(w) = trace.as_mut()
            && records[0].is_none()
        {
            // Environment 0's first episode, one row per control step.
            let f = env.sim().env(0).frame();
            let dt = 0.02f32;
            writeln!(
                w,
                "{step},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{:.3},{:.3}",
                f.base_pos[0],
                f.base_pos[2],
                f.lin_vel_yaw[0],
                f.lin_vel_yaw[2],
                f.ang_vel_body[1],
                f.foot_contact[0] as u8,
                f.foot_contact[1] as u8,
                f.total_work_pos() / dt,
                f.total_work_neg() / dt
            )
            .map_err(|e| io(Path::new("trace"), e))?;
        }
        // Environment 0's first episode; the step that ends it already
        // holds the reset pose.
        if records[0].is_none() && !out.ended()[0] {
            if let Some(p) = poses.as_mut() {
                p.record(&env, 0)?;
            }
            if let Some(p) = full.as_mut() {
                p.record(&env, 0)?;
            }
        }
        for e in env.take_finished() {
            let i = e.env;
            if records[i].is_none() {
                if i == 0 {
                    if let Some(p) = poses.as_mut() {
                        p.trace.fell = e.terminated;
                    }
                    if let Some(p) = full.as_mut() {
                        p.rollout.fell = e.terminated;
                    }
                }
                records[i] = Some(e);
            }
        }
        policy.reset_done(&out.ended())?;
        obs = out.obs;
        if records.iter().all(Option::is_some) {
            break;
        }
    }
    let records: Vec<EpisodeSummary> = records.into_iter().flatten().collect();
    let m = records.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EpisodeSummary) -> f64| records.iter().map(f).sum::<f64>() / m;
    let mean_opt = |f: &dyn Fn(&EpisodeSummary) -> Option<f64>| {
        let v: Vec<f64> = records.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let sagittal = spec.condition.commands == CommandSet::Forward;
    Ok(EvalReport {
        speed,
        episodes: records.len(),
        survival: mean(&|e| if e.terminated { 0.0 } else { 1.0 }),
        tracking_error: mean(&|e| {
            if sagittal {
                e.tracking_error_x
            } else {
                e.tracking_error_xy
            }
        }),
        tracking_error_yaw: mean(&|e| e.tracking_error_yaw),
        mean_speed: mean(&|e| e.mean_speed),
        distance: mean(&|e| e.distance),
        displacement: mean(&|e| e.displacement),
        cot: mean_opt(&|e| e.cot()),
        cot_pos: mean_opt(&|e| e.cot_split().map(|c| c.0)),
        cot_neg: mean_opt(&|e| e.cot_split().map(|c| c.1)),
        gait_symmetry: mean_opt(&|e| e.gait_symmetry()),
        step_events: mean(&|e| e.step_events as f64),
        progress: mean(&|e| e.progress),
        stuck_rate: mean_opt(&|e| e.stuck().map(|s| if s { 1.0 } else { 0.0 })),
        tracking_rate: mean_opt(&|e| e.tracking().map(|s| if s { 1.0 } else { 0.0 })),
        group_work_shares: {
            let shares: Vec<[f64; 3]> = records
                .iter()
                .filter_map(|e| e.group_work_shares())
                .collect();
            (!shares.is_empty()).then(|| {
                std::array::from_fn(|g| {
                    shares.iter().map(|s| s[g]).sum::<f64>() / shares.len() as f64
                })
            })
        },
        phase: {
            let mut pooled = PhaseBins::default();
            for e in &records {
                pooled.merge(&e.phase);
            }
            pooled.profile(&pooled.populated()).map(|p| p.metrics())
        },
        records,
        gait: poses.map(|p| p.trace),
        rollout: full.map(|p| p.rollout),
    })
}
