//! `pdwlab bench learn` (learning checks on Pendulum-v1) and `bench ppo`
//! (PPO update time at the paper's shapes on synthetic data).

use std::time::Instant;

use anyhow::{Result, bail};
use candle_core::DType;
use rl::pendulum::Pendulum;
use rl::{Arch, PpoConfig, StepOutput, Trainer, VecEnv};
use serde::Serialize;

use rl::pendulum::{PENDULUM_ENVS, ppo_config as pendulum_config};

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
    json: bool,
) -> Result<()> {
    let arch = match policy {
        "mlp" => Arch::paper_mlp(),
        "lstm" => Arch::paper_lstm(),
        other => bail!("--policy must be mlp or lstm, got `{other}`"),
    };
    let config = PpoConfig {
        steps_per_env: steps,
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
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let out = PpoBench {
        policy: policy.into(),
        transitions: envs * steps,
        update_seconds: median(&mut learn),
        collect_seconds: median(&mut collect),
        threads: rayon::current_num_threads(),
        repeats: repeats.max(1),
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{}: {} transitions, update {:.3} s (median of {}), {} threads",
            out.policy, out.transitions, out.update_seconds, out.repeats, out.threads
        );
    }
    Ok(())
}
