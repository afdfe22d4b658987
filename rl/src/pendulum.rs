//! gymnasium's Pendulum-v1, exactly, batched; and its no-velocity variant.

use std::f32::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::{StepOutput, VecEnv};
use crate::error::{Result, RlError};

const G: f32 = 10.0;
const M: f32 = 1.0;
const L: f32 = 1.0;
const DT: f32 = 0.05;
const MAX_SPEED: f32 = 8.0;
const MAX_TORQUE: f32 = 2.0;
/// gymnasium's TimeLimit for Pendulum-v1.
pub const EPISODE_STEPS: u32 = 200;

/// N pendulums. `velocity_observed = false` is the no-velocity variant
/// (observation cos θ, sin θ only); the critic always sees θ̇ too.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Pendulum {
    theta: Vec<f32>,
    theta_dot: Vec<f32>,
    steps: Vec<u32>,
    returns: Vec<f32>,
    velocity_observed: bool,
    rng_seed: u64,
    rng_word: u128,
}

fn angle_normalize(x: f32) -> f32 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// `n` pendulums seeded from `seed`.
    pub fn new(n: usize, seed: u64, velocity_observed: bool) -> Self {
        let mut p = Pendulum {
            theta: vec![0.0; n],
            theta_dot: vec![0.0; n],
            steps: vec![0; n],
            returns: vec![0.0; n],
            velocity_observed,
            rng_seed: seed,
            rng_word: 0,
        };
        let mut rng = p.rng();
        for i in 0..n {
            p.reset_one(i, &mut rng);
        }
        p.rng_word = rng.get_word_pos();
        p
    }

    fn rng(&self) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::seed_from_u64(self.rng_seed);
        r.set_word_pos(self.rng_word);
        r
    }

    fn reset_one(&mut self, i: usize, rng: &mut ChaCha8Rng) {
        // gymnasium: high = [π, 1]; state ~ U(−high, high).
        self.theta[i] = rng.random_range(-PI..PI);
        self.theta_dot[i] = rng.random_range(-1.0..1.0);
        self.steps[i] = 0;
        self.returns[i] = 0.0;
    }

    fn write_obs(&self, i: usize, full: bool, out: &mut Vec<f32>) {
        out.push(self.theta[i].cos());
        out.push(self.theta[i].sin());
        if full {
            out.push(self.theta_dot[i]);
        }
    }

    /// Serialised state, for a caller's checkpoint blob.
    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Restores a state written by [`Pendulum::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        serde_json::from_slice(bytes)
            .map_err(|e| RlError::Checkpoint(format!("pendulum state: {e}")))
    }
}

impl VecEnv for Pendulum {
    fn num_envs(&self) -> usize {
        self.theta.len()
    }
    fn obs_dim(&self) -> usize {
        if self.velocity_observed { 3 } else { 2 }
    }
    fn critic_obs_dim(&self) -> usize {
        3
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn observe(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.num_envs();
        let (mut obs, mut critic) = (Vec::with_capacity(n * 3), Vec::with_capacity(n * 3));
        for i in 0..n {
            self.write_obs(i, self.velocity_observed, &mut obs);
            self.write_obs(i, true, &mut critic);
        }
        (obs, critic)
    }

    fn step(&mut self, actions: &[f32]) -> Result<StepOutput> {
        let n = self.num_envs();
        if actions.len() != n {
            return Err(RlError::invalid(
                "actions",
                format!("expected {n} values, got {}", actions.len()),
            ));
        }
        let mut out = StepOutput {
            rewards: Vec::with_capacity(n),
            terminated: vec![false; n],
            truncated: vec![false; n],
            episode_returns: vec![None; n],
            ..StepOutput::default()
        };
        let mut rng = self.rng();
        for (i, a) in actions.iter().enumerate() {
            let u = a.clamp(-MAX_TORQUE, MAX_TORQUE);
            let (th, thdot) = (self.theta[i], self.theta_dot[i]);
            let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
            let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
                .clamp(-MAX_SPEED, MAX_SPEED);
            self.theta[i] = th + new_thdot * DT;
            self.theta_dot[i] = new_thdot;
            self.steps[i] += 1;
            self.returns[i] -= cost;
            out.rewards.push(-cost);
            if self.steps[i] >= EPISODE_STEPS {
                out.truncated[i] = true;
                out.episode_returns[i] = Some(self.returns[i]);
                self.reset_one(i, &mut rng);
            }
        }
        self.rng_word = rng.get_word_pos();
        let (obs, critic) = self.observe();
        out.obs = obs;
        out.critic_obs = critic;
        Ok(out)
    }
}

/// Environments of the Pendulum learning checks.
pub const PENDULUM_ENVS: usize = 16;

/// The PPO settings of the Pendulum learning checks, rl-baselines3-zoo's
/// for Pendulum-v1 where they apply (γ 0.9, λ 0.95, 10 epochs, lr 1e-3,
/// clip 0.2, no entropy bonus, gradient norm 0.5), 16 envs × 128 steps per
/// update, rsl_rl's KL-adaptive learning rate (target 0.01). MLP [64, 64]
/// in 8 minibatches; LSTM(64) + [64] in 4 minibatches of whole trajectories.
pub fn ppo_config(recurrent: bool) -> crate::PpoConfig {
    let (arch, minibatches) = if recurrent {
        (
            crate::Arch::Lstm {
                hidden: 64,
                head: vec![64],
            },
            4,
        )
    } else {
        (
            crate::Arch::Mlp {
                hidden: vec![64, 64],
            },
            8,
        )
    };
    crate::PpoConfig {
        steps_per_env: 128,
        epochs: 10,
        minibatches,
        gamma: 0.9,
        lambda: 0.95,
        entropy_coef: 0.0,
        max_grad_norm: 0.5,
        ..crate::PpoConfig::paper(arch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dynamics_match_gymnasium() {
        let mut p = Pendulum::new(1, 0, true);
        p.theta[0] = 0.5;
        p.theta_dot[0] = -0.3;
        let out = p.step(&[3.0]).unwrap(); // clipped to 2
        let cost = 0.25 + 0.1 * 0.09 + 0.001 * 4.0;
        assert!((out.rewards[0] + cost).abs() < 1e-6);
        let thdot = -0.3 + (15.0 * 0.5f32.sin() + 3.0 * 2.0) * 0.05;
        assert!((p.theta_dot[0] - thdot).abs() < 1e-6);
        assert!((p.theta[0] - (0.5 + thdot * 0.05)).abs() < 1e-6);
        assert_eq!(out.obs.len(), 3);
    }

    #[test]
    fn episodes_last_200_steps_and_restore() {
        let mut p = Pendulum::new(2, 1, false);
        for _ in 0..199 {
            assert!(p.step(&[0.0, 0.0]).unwrap().truncated.iter().all(|t| !t));
        }
        let snapshot = Pendulum::from_bytes(&p.to_bytes()).unwrap();
        let out = p.step(&[0.0, 0.0]).unwrap();
        assert!(
            out.truncated.iter().all(|t| *t) && out.episode_returns.iter().all(Option::is_some)
        );
        let mut q = snapshot;
        assert_eq!(q.step(&[0.0, 0.0]).unwrap(), out);
    }
}
