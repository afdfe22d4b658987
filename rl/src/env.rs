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

impl StepOutput {
    /// Per env: the episode ended, terminated or truncated (the new one's
    /// observation is already in `obs`).
    pub fn ended(&self) -> Vec<bool> {
        self.terminated
            .iter()
            .zip(&self.truncated)
            .map(|(a, b)| *a || *b)
            .collect()
    }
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
    /// The environment's left–right mirror symmetry, for symmetry-augmented
    /// PPO (rsl_rl's `symmetry_cfg`); None where it has none.
    fn mirror(&self) -> Option<Mirror> {
        None
    }
}

/// A signed permutation of a vector: `out[i] = sign[i] · x[source[i]]`.
/// A reflection is its own inverse, so applying it twice gives `x` back.
#[derive(Clone, Debug, PartialEq)]
pub struct SignedPermutation {
    /// Where each entry comes from.
    pub source: Vec<usize>,
    /// +1 or −1 per entry.
    pub sign: Vec<f32>,
}

impl SignedPermutation {
    /// The identity on `n` entries.
    pub fn identity(n: usize) -> Self {
        SignedPermutation {
            source: (0..n).collect(),
            sign: vec![1.0; n],
        }
    }

    /// Entries per row.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True for a permutation of nothing.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// `reps` copies of this permutation side by side (a stacked history of
    /// `reps` frames, each mirrored alike).
    pub fn repeated(&self, reps: usize) -> Self {
        let n = self.len();
        SignedPermutation {
            source: (0..reps)
                .flat_map(|r| self.source.iter().map(move |s| r * n + s))
                .collect(),
            sign: (0..reps).flat_map(|_| self.sign.iter().copied()).collect(),
        }
    }

    /// Appends `other` after this one (its indices shifted past ours).
    pub fn then(&self, other: &SignedPermutation) -> Self {
        let n = self.len();
        let mut out = self.clone();
        out.source.extend(other.source.iter().map(|s| s + n));
        out.sign.extend_from_slice(&other.sign);
        out
    }

    /// Checks that this is a signed permutation that undoes itself.
    pub fn is_involution(&self) -> bool {
        let n = self.len();
        self.sign.len() == n
            && self.source.iter().all(|&s| s < n)
            && (0..n).all(|i| {
                let j = self.source[i];
                self.source[j] == i && self.sign[i] == self.sign[j] && self.sign[i].abs() == 1.0
            })
    }

    /// Mirrors every row of `rows` (row-major, `len()` columns).
    pub fn apply_rows(&self, rows: &[f32]) -> Vec<f32> {
        let n = self.len();
        let mut out = Vec::with_capacity(rows.len());
        for row in rows.chunks_exact(n) {
            out.extend(
                self.source
                    .iter()
                    .zip(&self.sign)
                    .map(|(&s, &g)| g * row[s]),
            );
        }
        out
    }
}

/// How an environment's observations and actions map under its left–right
/// reflection: the mirrored state of a state, the mirrored action of an action.
#[derive(Clone, Debug, PartialEq)]
pub struct Mirror {
    /// Actor observation.
    pub obs: SignedPermutation,
    /// Critic observation.
    pub critic_obs: SignedPermutation,
    /// Action.
    pub actions: SignedPermutation,
}
