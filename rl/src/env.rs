//! The batched environment contract the trainer sees.

use crate::error::Result;

/// What N environments return after one step. Every vector is
/// environment-major: `obs[i * obs_dim .. (i + 1) * obs_dim]` is env i's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOutput {
    /// Actor observations after the step (of the new episode where one ended).
    pub obs: Vec<f32>,
    /// Privileged critic observations, same convention.
    pub critic_obs: Vec<f32>,
    /// Reward of the step.
    pub rewards: Vec<f32>,
    /// The episode ended in a terminal state (no bootstrapping).
    pub terminated: Vec<bool>,
    /// The episode was cut by its time limit (bootstrapped with γ V(s)).
    pub truncated: Vec<bool>,
    /// Per env: return of the episode that just ended, if one did.
    pub episode_returns: Vec<Option<f32>>,
}

/// N environments stepped together; ended episodes reset themselves.
pub trait VecEnv {
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Actor observation size.
    fn obs_dim(&self) -> usize;
    /// Critic observation size.
    fn critic_obs_dim(&self) -> usize;
    /// Action size.
    fn action_dim(&self) -> usize;
    /// Current observations (actor, critic) without stepping.
    fn observe(&self) -> (Vec<f32>, Vec<f32>);
    /// Applies `actions` (environment-major) and advances one step.
    fn step(&mut self, actions: &[f32]) -> Result<StepOutput>;
}
