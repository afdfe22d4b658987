//! `pdwlab bench learn` (learning checks on Pendulum-v1), `bench ppo`
//! (PPO update time at the paper's shapes on synthetic data) and `bench
//! train` (a run's whole training loop, phase by phase).

use std::time::Instant;

use anyhow::{Result, bail};
use candle_core::DType;
use rl::pendulum::Pendulum;
use rl::{Arch, PpoConfig, StepOutput, Trainer, VecEnv};
use serde::Serialize;

use rl::pendulum::{PENDULUM_ENVS, ppo_config as pendulum_config};

use crate::bench::median;

#[derive(Serialize)]
struct LearnResult {
    task: String,
    policy: String,
    env_steps: usize,
    mean_return_last_100: Option<f64>,
    wall_seconds: f64,
    config: PpoConfig,
    envs: usize,
    seed: u64,
}

/// Trains PPO on Pendulum-v1 (`pendulum`) or its no-velocity variant
/// (`pendulum-novel`) for at least `steps` environment steps.
pub fn learn(task: &str, policy: &str, steps: usize, seed: u64, json: bool) -> Result<()> {
    let velocity = match task {
        "pendulum" => true,
        "pendulum-novel" => false,
        other => bail!("task must be pendulum or pendulum-novel, got `{other}`"),
    };
    let recurrent = match policy {
        "mlp" => false,
        "lstm" => true,
        other => bail!("--policy must be mlp or lstm, got `{other}`"),
    };
    let config = pendulum_config(recurrent);
    let mut env = Pendulum::new(PENDULUM_ENVS, seed, velocity);
    let mut trainer = Trainer::new(config.clone(), &env, seed, DType::F32)?;
    let per_update = PENDULUM_ENVS * config.steps_per_env;
    let updates = steps.div_ceil(per_update).max(1);
    let start = Instant::now();
    for _ in 0..updates {
        let s = trainer.update(&mut env)?;
        if !json && s.update % 10 == 0 {
            eprintln!(
                "update {:>4}  steps {:>8}  return {:>9.1}  lr {:.1e}  std {:.3}",
                s.update,
                s.update as usize * per_update,
                s.mean_episode_return.unwrap_or(f64::NAN),
                s.learning_rate,
                s.action_std
            );
        }
    }
    let out = LearnResult {
        task: task.into(),
        policy: policy.into(),
        env_steps: updates * per_update,
        mean_return_last_100: trainer.mean_episode_return(),
        wall_seconds: start.elapsed().as_secs_f64(),
        config,
        envs: PENDULUM_ENVS,
        seed,
    };
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

/// A stand-in environment of fixed sizes with synthetic observations, so
/// that `bench ppo` times the update at the paper's shapes.
struct Synthetic {
    n: usize,
    obs: usize,
    critic: usize,
    actions: usize,
    t: u64,
}

impl Synthetic {
    fn values(&self, dim: usize) -> Vec<f32> {
        (0..self.n * dim)
            .map(|i| (((i as u64 * 2_654_435_761 + self.t * 97) % 1000) as f32 / 500.0) - 1.0)
            .collect()
    }
}

impl VecEnv for Synthetic {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn obs_dim(&self) -> usize {
        self.obs
    }
    fn critic_obs_dim(&self) -> usize {
        self.critic
    }
    fn action_dim(&self) -> usize {
        self.actions
    }
    fn observe(&self) -> (Vec<f32>, Vec<f32>) {
        (self.values(self.obs), self.values(self.critic))
    }
    fn step(&mut self, actions: &[f32]) -> rl::Result<StepOutput> {
        self.t += 1;
        let (obs, critic_obs) = self.observe();
        let rewards = (0..self.n)
            .map(|i| -actions[i * self.actions].abs())
            .collect();
        let done = |i: usize| (i as u64 + self.t).is_multiple_of(50);
        Ok(StepOutput {
            obs,
            critic_obs,
            rewards,
            terminated: (0..self.n).map(done).collect(),
            truncated: vec![false; self.n],
            episode_returns: vec![None; self.n],
        })
    }
}

#[derive(Serialize)]
struct PpoBench {
    policy: String,
    transitions: usize,
    update_seconds: f64,
    collect_seconds: f64,
    threads: usize,
    shards: usize,
    repeats: usize,
}

/// Times PPO updates (epochs × minibatches) at the given shapes; reports
/// the median over `repeats` updates.
#[allow(clippy::too_many_arguments)]
pub fn ppo(
    policy: &str,
    envs: usize,
    steps: usize,
    obs: usize,
    critic_obs: usize,
    actions: usize,
    repeats: usize,
    shards: usize,
    json: bool,
) -> Result<()> {
    let arch = match policy {
        "mlp" => Arch::paper_mlp(),
        "lstm" => Arch::paper_lstm(),
        other => bail!("--policy must be mlp or lstm, got `{other}`"),
    };
    let config = PpoConfig {
        steps_per_env: steps,
        update_shards: shards,
        ..PpoConfig::paper(arch)
    };
    let mut env = Synthetic {
        n: envs,
        obs,
        critic: critic_obs,
        actions,
        t: 0,
    };
    let mut trainer = Trainer::new(config, &env, 0, DType::F32)?;
    let mut learn = Vec::new();
    let mut collect = Vec::new();
    for _ in 0..repeats.max(1) {
        let s = trainer.update(&mut env)?;
        learn.push(s.learn_seconds);
        collect.push(s.collect_seconds);
    }
    let out = PpoBench {
        policy: policy.into(),
        transitions: envs * steps,
        update_seconds: median(&mut learn),
        collect_seconds: median(&mut collect),
        threads: rayon::current_num_threads(),
        shards,
        repeats: repeats.max(1),
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{}: {} transitions, update {:.3} s (median of {}), {} threads, {} shards",
            out.policy, out.transitions, out.update_seconds, out.repeats, out.threads, out.shards
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct TrainBench {
    study: String,
    condition: String,
    scale: String,
    robot: String,
    threads: usize,
    updates: u64,
    transitions_per_update: usize,
    /// Environment steps per second of the whole loop (median update).
    env_steps_per_s: f64,
    /// Medians over the updates after the first, seconds per update.
    update_s: f64,
    collect_s: f64,
    /// Of `collect_s`: the task's step (simulation, rewards, observations).
    env_s: f64,
    /// Of `collect_s`: policy inference, sampling, normalisation, GAE.
    inference_s: f64,
    learn_s: f64,
    /// What is left of an update: the log line, checkpoints, curriculum.
    other_s: f64,
    wall_s: f64,
}

/// Trains `updates` updates of one run into a temporary directory and
/// reports the medians of its per-update timings (the first update, which
/// warms allocations up, is left out).
#[allow(clippy::too_many_arguments)]
pub fn train(
    study: &std::path::Path,
    condition: &str,
    scale: &str,
    updates: u64,
    seed: u64,
    sets: &[String],
    threads: usize,
    json: bool,
) -> Result<()> {
    use locomotion::run::{self, RunSpec};
    if updates < 2 {
        bail!("--updates must be at least 2 (the first is not timed)");
    }
    let parsed = locomotion::Study::load(study)?;
    let mut all_sets = sets.to_vec();
    all_sets.push(format!("updates={updates}"));
    all_sets.push(format!("checkpoint_every={}", updates * 2));
    let spec = RunSpec::resolve(&parsed, condition, scale, seed, &all_sets)?;
    let dir = std::env::temp_dir().join(format!("pdwlab-bench-train-{}", std::process::id()));
    let mut logs = Vec::new();
    let t0 = Instant::now();
    let trained = run::train(&spec, &dir, threads, |l, _| logs.push(l.clone()), &|| false);
    let wall_s = t0.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&dir)?;
    trained?;
    // Wall time per update from the elapsed clock, so that everything the
    // loop does between updates counts.
    let mut update: Vec<f64> = logs
        .windows(2)
        .map(|w| w[1].elapsed_s - w[0].elapsed_s)
        .collect();
    let rest = &logs[1..];
    let pick = |f: &dyn Fn(&run::UpdateLog) -> f64| {
        let mut v: Vec<f64> = rest.iter().map(f).collect();
        median(&mut v)
    };
    let collect_s = pick(&|l| l.collect_s);
    let env_s = pick(&|l| l.env_s);
    let inference_s = pick(&|l| l.collect_s - l.env_s);
    let learn_s = pick(&|l| l.learn_s);
    let update_s = median(&mut update);
    let transitions = spec.scale.envs * spec.scale.steps_per_env;
    let out = TrainBench {
        study: spec.study.clone(),
        condition: condition.into(),
        scale: scale.into(),
        robot: spec.scale.robot.clone(),
        threads,
        updates,
        transitions_per_update: transitions,
        env_steps_per_s: transitions as f64 / update_s,
        update_s,
        collect_s,
        env_s,
        inference_s,
        learn_s,
        other_s: (update_s - collect_s - learn_s).max(0.0),
        wall_s,
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{}/{} at {} ({}), {} threads: {:.0} env steps/s; per update {:.3} s = task step {:.3} + inference {:.3} + learn {:.3} + other {:.3}",
            out.study,
            out.condition,
            out.scale,
            out.robot,
            out.threads,
            out.env_steps_per_s,
            out.update_s,
            out.env_s,
            out.inference_s,
            out.learn_s,
            out.other_s
        );
    }
    Ok(())
}
