//! PPO as rsl_rl runs it (the trainer Isaac Lab uses), top to bottom:
//! collect a rollout → GAE → epochs × minibatches of clipped-surrogate
//! updates with the KL-adaptive learning rate → log.
//!
//! Hyper-parameters default to the paper's table `tab:impl_ppo`.

use std::collections::VecDeque;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::env::{Mirror, SignedPermutation, VecEnv};
use crate::error::{Result, RlError};
use crate::nets::{Arch, LstmState, Net, Param};
use crate::normalizer::Normalizer;

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// PPO settings; [`PpoConfig::paper`] is table `tab:impl_ppo`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Actor and critic network.
    pub arch: Arch,
    /// Rollout length per environment per update (24).
    pub steps_per_env: usize,
    /// Passes over each rollout (5).
    pub epochs: usize,
    /// Minibatches per pass (4).
    pub minibatches: usize,
    /// Discount γ (0.99).
    pub gamma: f64,
    /// GAE λ (0.95).
    pub lambda: f64,
    /// Surrogate and value clip ε (0.2).
    pub clip: f64,
    /// Value-loss coefficient (1.0).
    pub value_coef: f64,
    /// Entropy coefficient (0.01).
    pub entropy_coef: f64,
    /// Initial learning rate (1e-3).
    pub learning_rate: f64,
    /// KL target of the adaptive learning rate (0.01); `None` keeps it fixed.
    pub desired_kl: Option<f64>,
    /// Gradient-norm clip (1.0).
    pub max_grad_norm: f64,
    /// Initial action standard deviation (1.0).
    pub init_std: f64,
    /// Running normalisation of actor and critic observations.
    pub normalize_obs: bool,
    /// Left–right symmetry of the policy (rsl_rl's `symmetry_cfg`); None
    /// trains without it, as the paper does.
    #[serde(default)]
    pub symmetry: Option<SymmetryConfig>,
    /// Shards each minibatch's loss and gradient is computed in, in
    /// parallel on the thread pool, and summed in shard order (1: the whole
    /// minibatch at once). The result depends on the shard count, not on
    /// the threads that run the shards, so a run is reproducible on any
    /// machine; more shards than threads only queue. Not in the paper: it
    /// is how the update uses more than one core at its sizes.
    #[serde(default = "one_shard")]
    pub update_shards: usize,
}

fn one_shard() -> usize {
    1
}

/// Symmetry-augmented PPO as rsl_rl ships it (Mittal et al., "Symmetry
/// considerations for learning task symmetric robot policies", ICRA 2024):
/// the environment says how a state and an action mirror ([`VecEnv::mirror`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SymmetryConfig {
    /// Data augmentation: every minibatch also holds the mirrored samples
    /// (mirrored observations and actions, the same advantages, returns and
    /// old log-probabilities), for the surrogate and the value loss alike.
    pub augment: bool,
    /// Weight of the mirror loss, the mean squared difference between the
    /// policy's mean action in the mirrored state and the mirrored mean
    /// action (the latter held fixed); 0 leaves it out.
    pub mirror_loss_coef: f64,
}

impl PpoConfig {
    /// The paper's settings (tab:impl_ppo) with the given network.
    pub fn paper(arch: Arch) -> Self {
        PpoConfig {
            arch,
            steps_per_env: 24,
            epochs: 5,
            minibatches: 4,
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            value_coef: 1.0,
            entropy_coef: 0.01,
            learning_rate: 1e-3,
            desired_kl: Some(0.01),
            max_grad_norm: 1.0,
            init_std: 1.0,
            normalize_obs: false,
            symmetry: None,
            update_shards: 1,
        }
    }

    fn validate(&self, num_envs: usize) -> Result<()> {
        let pos = |f: &str, v: usize| {
            if v == 0 {
                Err(RlError::invalid(f, "must be at least 1"))
            } else {
                Ok(())
            }
        };
        pos("steps_per_env", self.steps_per_env)?;
        pos("epochs", self.epochs)?;
        pos("minibatches", self.minibatches)?;
        pos("update_shards", self.update_shards)?;
        if let Some(sym) = &self.symmetry {
            if self.arch.is_recurrent() {
                return Err(RlError::invalid(
                    "symmetry",
                    "needs a feed-forward policy: a recurrent state has no mirror image",
                ));
            }
            if !(sym.mirror_loss_coef.is_finite() && sym.mirror_loss_coef >= 0.0) {
                return Err(RlError::invalid(
                    "mirror_loss_coef",
                    format!("must be a finite number ≥ 0, got {}", sym.mirror_loss_coef),
                ));
            }
        }
        let batch = if self.arch.is_recurrent() {
            num_envs
        } else {
            num_envs * self.steps_per_env
        };
        if self.minibatches > batch {
            return Err(RlError::invalid(
                "minibatches",
                format!(
                    "{} minibatches need at least that many {}",
                    self.minibatches,
                    if self.arch.is_recurrent() {
                        "environments"
                    } else {
                        "samples"
                    }
                ),
            ));
        }
        if self.update_shards > batch / self.minibatches {
            return Err(RlError::invalid(
                "update_shards",
                format!(
                    "{} shards need at least that many {} per minibatch, got {}",
                    self.update_shards,
                    if self.arch.is_recurrent() {
                        "environments"
                    } else {
                        "samples"
                    },
                    batch / self.minibatches
                ),
            ));
        }
        for (f, v, lo, hi) in [
            ("gamma", self.gamma, 0.0, 1.0),
            ("lambda", self.lambda, 0.0, 1.0),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(RlError::invalid(
                    f,
                    format!("must be in [{lo}, {hi}], got {v}"),
                ));
            }
        }
        for (f, v) in [
            ("clip", self.clip),
            ("learning_rate", self.learning_rate),
            ("max_grad_norm", self.max_grad_norm),
            ("init_std", self.init_std),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(RlError::invalid(f, format!("must be positive, got {v}")));
            }
        }
        Ok(())
    }
}

/// One collected rollout, time-major (index t · B + b), on the host.
#[derive(Clone, Debug)]
pub struct Rollout {
    steps: usize,
    mean_reward: f64,
    /// Seconds inside `VecEnv::step` (simulation, rewards, observations).
    env_seconds: f64,
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    mu: Vec<f32>,
    sigma: Vec<f32>,
    values: Vec<f32>,
    returns: Vec<f32>,
    advantages: Vec<f32>,
    /// 0 where an episode ended before step t (hidden state reset).
    keep: Vec<f32>,
    actor_state: Option<LstmState>,
    critic_state: Option<LstmState>,
    /// The mirror images of `obs`, `critic_obs` and `actions`, with
    /// symmetry on: formed once per update rather than once per minibatch
    /// and epoch (each row's image is the same in every epoch).
    mirrored: Option<MirroredRollout>,
}

#[derive(Clone, Debug)]
struct MirroredRollout {
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    actions: Vec<f32>,
}

/// The samples of one minibatch as tensors. With symmetry the tensors
/// the mirrored samples enter hold the `samples` collected rows followed by
/// their `samples` mirror images: `obs` whenever the actor sees the mirror
/// (`actor_mirrored`), the critic's inputs and targets with augmentation
/// (`augmented`). `old_mu` is always the collected rows only.
#[derive(Clone, Debug)]
pub struct Minibatch {
    samples: usize,
    actor_mirrored: bool,
    augmented: bool,
    obs: Tensor,
    critic_obs: Tensor,
    actions: Tensor,
    old_log_probs: Tensor,
    old_mu: Tensor,
    old_sigma: Tensor,
    old_values: Tensor,
    returns: Tensor,
    advantages: Tensor,
    keep: Option<Tensor>,
    actor_state: Option<LstmState>,
    critic_state: Option<LstmState>,
}

/// `f(0)`, …, `f(n − 1)`, run as many at a time as the current rayon pool
/// has threads, each thread in a one-thread pool of its own: a shard's
/// matrix products then run whole on its thread instead of splitting
/// across threads that are busy with the other shards (measured: that
/// split costs more than it gains). Results in index order.
fn on_threads<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync) -> Result<Vec<R>> {
    let threads = rayon::current_num_threads().clamp(1, n.max(1));
    let f = &f;
    let mut done: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                scope.spawn(move || -> Result<Vec<(usize, R)>> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .map_err(|e| RlError::Thread(e.to_string()))?;
                    Ok(pool.install(|| (t..n).step_by(threads).map(|i| (i, f(i))).collect()))
                })
            })
            .collect();
        let mut all = Vec::with_capacity(n);
        for w in workers {
            match w.join() {
                Ok(part) => all.extend(part?),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        Ok::<_, RlError>(all)
    })?;
    done.sort_by_key(|(i, _)| *i);
    Ok(done.into_iter().map(|(_, r)| r).collect())
}

/// A minibatch's loss terms as numbers (its shards' weighted means).
#[derive(Clone, Copy, Debug)]
struct LossParts {
    surrogate: f64,
    value: f64,
    entropy: f64,
    kl: f64,
    clip_fraction: f64,
    mirror: f64,
}

impl LossParts {
    fn of(l: &Loss) -> Self {
        LossParts {
            surrogate: l.surrogate,
            value: l.value,
            entropy: l.entropy,
            kl: l.kl,
            clip_fraction: l.clip_fraction,
            mirror: l.mirror,
        }
    }
}

/// The loss of one minibatch and its parts.
#[derive(Debug)]
pub struct Loss {
    /// surrogate + c_v · value − c_e · entropy (differentiable).
    pub total: Tensor,
    /// Clipped surrogate loss.
    pub surrogate: f64,
    /// Clipped value loss.
    pub value: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// KL(old ‖ new), mean over samples.
    pub kl: f64,
    /// Fraction of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// Mirror loss (0 without symmetry).
    pub mirror: f64,
}

/// What one update did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Update counter after this update.
    pub update: u64,
    /// Mean surrogate loss.
    pub surrogate_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean KL.
    pub kl: f64,
    /// Mean clip fraction.
    pub clip_fraction: f64,
    /// Mean mirror loss (0 without symmetry).
    #[serde(default)]
    pub mirror_loss: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean action std.
    pub action_std: f64,
    /// Mean reward per step of the rollout.
    pub mean_reward: f64,
    /// Mean return of the last (≤ 100) finished episodes.
    pub mean_episode_return: Option<f64>,
    /// Seconds collecting.
    pub collect_seconds: f64,
    /// Of those, seconds inside the environment's step (the rest is the
    /// policy's inference, sampling and GAE).
    #[serde(default)]
    pub env_seconds: f64,
    /// Seconds learning.
    pub learn_seconds: f64,
}

/// A PPO trainer: actor, critic, optimiser, normalisers and the current
/// observations of the environments it drives.
pub struct Trainer {
    pub(crate) config: PpoConfig,
    pub(crate) dtype: DType,
    pub(crate) device: Device,
    pub(crate) dims: [usize; 4],
    pub(crate) actor: Net,
    pub(crate) critic: Net,
    pub(crate) log_std: Var,
    pub(crate) params: Vec<Param>,
    pub(crate) adam: Adam,
    pub(crate) seed: u64,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) obs_norm: Option<Normalizer>,
    pub(crate) critic_norm: Option<Normalizer>,
    pub(crate) obs: Vec<f32>,
    pub(crate) critic_obs: Vec<f32>,
    pub(crate) actor_state: Option<LstmState>,
    pub(crate) critic_state: Option<LstmState>,
    pub(crate) update: u64,
    pub(crate) episode_returns: VecDeque<f32>,
    /// The environment's mirror, when the config asks for symmetry.
    pub(crate) mirror: Option<Mirror>,
    /// Multiplier of `desired_kl` for the next update, set by the caller's
    /// schedule (1 unless it anneals); not saved: the schedule recomputes it.
    pub(crate) kl_scale: f64,
}

fn tensor(data: &[f32], shape: &[usize], dtype: DType, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(data, shape, dev)?.to_dtype(dtype)?)
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

fn host(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)
}

impl Trainer {
    /// A trainer for `env`, parameters drawn from `seed`. `dtype` is F32 for
    /// training; F64 serves the gradient checks.
    pub fn new(config: PpoConfig, env: &dyn VecEnv, seed: u64, dtype: DType) -> Result<Self> {
        let n = env.num_envs();
        config.validate(n)?;
        let device = Device::Cpu;
        let dims = [n, env.obs_dim(), env.critic_obs_dim(), env.action_dim()];
        let mirror = match &config.symmetry {
            None => None,
            Some(_) => {
                let m = env.mirror().ok_or_else(|| {
                    RlError::invalid("symmetry", "the environment has no mirror symmetry")
                })?;
                for (what, p, want) in [
                    ("observation", &m.obs, dims[1]),
                    ("critic observation", &m.critic_obs, dims[2]),
                    ("action", &m.actions, dims[3]),
                ] {
                    if p.len() != want || !p.is_involution() {
                        return Err(RlError::Env(format!(
                            "the {what} mirror must be a signed permutation of {want} entries \
                             that undoes itself ({} entries given)",
                            p.len()
                        )));
                    }
                }
                Some(m)
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Net::new(&mut rng, &config.arch, dims[1], dims[3], dtype, &device)?;
        let critic = Net::new(&mut rng, &config.arch, dims[2], 1, dtype, &device)?;
        let log_std = Var::from_tensor(
            &Tensor::full(config.init_std.ln(), dims[3], &device)?.to_dtype(dtype)?,
        )?;
        let mut params = actor.params("actor");
        params.extend(critic.params("critic"));
        params.push(Param {
            name: "log_std".into(),
            var: log_std.clone(),
        });
        let adam = Adam::new(&params, config.learning_rate)?;
        let (obs, critic_obs) = env.observe();
        let state = |net: &Net| {
            net.recurrent_size()
                .map(|h| LstmState::zeros(n, h, dtype, &device))
                .transpose()
        };
        Ok(Trainer {
            obs_norm: config.normalize_obs.then(|| Normalizer::new(dims[1])),
            critic_norm: config.normalize_obs.then(|| Normalizer::new(dims[2])),
            actor_state: state(&actor)?,
            critic_state: state(&critic)?,
            config,
            dtype,
            device,
            dims,
            actor,
            critic,
            log_std,
            params,
            adam,
            seed,
            rng,
            obs,
            critic_obs,
            update: 0,
            episode_returns: VecDeque::new(),
            mirror,
            kl_scale: 1.0,
        })
    }

    /// Trainable parameters in checkpoint order.
    pub fn params(&self) -> &[Param] {
        &self.params
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.update
    }

    /// Scales the adaptive learning rate's KL target for the updates that
    /// follow (`factor` in [0, 1]; 1 is the configured target). A target
    /// that shrinks to zero lets the policy settle: the rule then lowers the
    /// learning rate by 1.5× per minibatch, to its floor of 1e-5.
    pub fn set_kl_scale(&mut self, factor: f64) {
        self.kl_scale = factor.clamp(0.0, 1.0);
    }

    /// The current learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.adam.lr
    }

    /// Mean return of the last ≤ 100 finished episodes.
    pub fn mean_episode_return(&self) -> Option<f64> {
        (!self.episode_returns.is_empty()).then(|| {
            self.episode_returns.iter().map(|x| *x as f64).sum::<f64>()
                / self.episode_returns.len() as f64
        })
    }

    fn normalized(&mut self, train: bool) -> (Vec<f32>, Vec<f32>) {
        let (mut o, mut c) = (self.obs.clone(), self.critic_obs.clone());
        // With a mirror the statistics also see every mirrored observation, so
        // that they are themselves symmetric and normalisation commutes with
        // the mirror: the mirrored samples of the update can then be built
        // from the normalised ones.
        let with_mirror = |x: &[f32], p: Option<&SignedPermutation>| match p {
            Some(p) => [x, &p.apply_rows(x)].concat(),
            None => x.to_vec(),
        };
        if let Some(n) = &mut self.obs_norm {
            if train {
                n.update(&with_mirror(&o, self.mirror.as_ref().map(|m| &m.obs)));
            }
            n.apply(&mut o);
        }
        if let Some(n) = &mut self.critic_norm {
            if train {
                n.update(&with_mirror(
                    &c,
                    self.mirror.as_ref().map(|m| &m.critic_obs),
                ));
            }
            n.apply(&mut c);
        }
        (o, c)
    }

    /// Takes the environments' current observations afresh and zeroes the
    /// hidden states: for a caller whose environments restarted their
    /// episodes (after a resume, when their state was not checkpointed).
    pub fn restart_episodes(&mut self, env: &dyn VecEnv) -> Result<()> {
        let (obs, critic_obs) = env.observe();
        let [n, od, cd, _] = self.dims;
        if obs.len() != n * od || critic_obs.len() != n * cd {
            return Err(RlError::Env(format!(
                "observe returned {} and {} values, expected {} and {}",
                obs.len(),
                critic_obs.len(),
                n * od,
                n * cd
            )));
        }
        self.obs = obs;
        self.critic_obs = critic_obs;
        let zero = |s: &Option<LstmState>| {
            s.as_ref()
                .map(|s| LstmState::zeros(n, s.h.dim(1)?, self.dtype, &self.device))
                .transpose()
        };
        self.actor_state = zero(&self.actor_state)?;
        self.critic_state = zero(&self.critic_state)?;
        Ok(())
    }

    /// The policy's mean action for the current observations (no sampling,
    /// hidden state advanced), for evaluation.
    pub fn act_deterministic(&mut self) -> Result<Vec<f32>> {
        let [n, od, _, _] = self.dims;
        let (o, _) = self.normalized(false);
        let x = tensor(&o, &[n, od], self.dtype, &self.device)?;
        let (mu, s) = self.actor.forward(&x, self.actor_state.as_ref())?;
        self.actor_state = s.map(|s| s.detach());
        host(&mu)
    }

    /// Collects `steps_per_env` steps from every environment and computes
    /// returns and advantages.
    pub fn collect(&mut self, env: &mut dyn VecEnv) -> Result<Rollout> {
        let [n, od, cd, ad] = self.dims;
        let t_len = self.config.steps_per_env;
        let gamma = self.config.gamma as f32;
        let sigma = host(&self.log_std.as_tensor().exp()?)?;
        let mut r = Rollout {
            steps: t_len,
            mean_reward: 0.0,
            env_seconds: 0.0,
            obs: Vec::with_capacity(t_len * n * od),
            critic_obs: Vec::with_capacity(t_len * n * cd),
            actions: Vec::with_capacity(t_len * n * ad),
            log_probs: Vec::with_capacity(t_len * n),
            mu: Vec::with_capacity(t_len * n * ad),
            sigma: sigma.clone(),
            values: Vec::with_capacity(t_len * n),
            returns: vec![0.0; t_len * n],
            advantages: vec![0.0; t_len * n],
            keep: vec![1.0; t_len * n],
            actor_state: self.actor_state.clone(),
            critic_state: self.critic_state.clone(),
            mirrored: None,
        };
        let mut rewards = Vec::with_capacity(t_len * n);
        let mut dones = Vec::with_capacity(t_len * n);
        let log_sigma_sum: f32 = sigma.iter().map(|s| s.ln()).sum();
        let mut raw_reward_sum = 0.0f64;
        for t in 0..t_len {
            let (o, c) = self.normalized(true);
            let xo = tensor(&o, &[n, od], self.dtype, &self.device)?;
            let xc = tensor(&c, &[n, cd], self.dtype, &self.device)?;
            let (mu, sa) = self.actor.forward(&xo, self.actor_state.as_ref())?;
            let (v, sc) = self.critic.forward(&xc, self.critic_state.as_ref())?;
            let mu = host(&mu)?;
            let v = host(&v)?;
            let mut actions = Vec::with_capacity(n * ad);
            for i in 0..n {
                let mut lp = -log_sigma_sum - 0.5 * ad as f32 * LN_2PI as f32;
                for k in 0..ad {
                    let eps: f32 = StandardNormal.sample(&mut self.rng);
                    actions.push(mu[i * ad + k] + sigma[k] * eps);
                    lp -= 0.5 * eps * eps;
                }
                r.log_probs.push(lp);
            }
            let t_env = std::time::Instant::now();
            let out = env.step(&actions)?;
            r.env_seconds += t_env.elapsed().as_secs_f64();
            for (what, got, want) in [
                ("rewards", out.rewards.len(), n),
                ("obs", out.obs.len(), n * od),
                ("critic_obs", out.critic_obs.len(), n * cd),
                ("terminated", out.terminated.len(), n),
                ("truncated", out.truncated.len(), n),
                ("episode_returns", out.episode_returns.len(), n),
            ] {
                if got != want {
                    return Err(RlError::Env(format!(
                        "step returned {got} {what} values, expected {want}"
                    )));
                }
            }
            if out.rewards.iter().chain(&out.obs).any(|x| !x.is_finite()) {
                return Err(RlError::NonFinite {
                    update: self.update,
                    what: "environment output",
                });
            }
            let mut keep = Vec::with_capacity(n);
            for (i, vi) in v.iter().enumerate() {
                // Time-outs are not failures: bootstrap with γ V(s) (rsl_rl).
                let bootstrap = if out.truncated[i] { gamma * vi } else { 0.0 };
                rewards.push(out.rewards[i] + bootstrap);
                raw_reward_sum += out.rewards[i] as f64;
                let done = out.terminated[i] || out.truncated[i];
                dones.push(if done { 1.0f32 } else { 0.0 });
                keep.push(if done { 0.0f32 } else { 1.0 });
                if let Some(ret) = out.episode_returns[i] {
                    self.episode_returns.push_back(ret);
                    if self.episode_returns.len() > 100 {
                        self.episode_returns.pop_front();
                    }
                }
            }
            if t + 1 < t_len {
                r.keep[(t + 1) * n..(t + 2) * n].copy_from_slice(&keep);
            }
            let keep_t = tensor(&keep, &[n], self.dtype, &self.device)?;
            self.actor_state = sa
                .map(|s| s.masked(&keep_t).map(|s| s.detach()))
                .transpose()?;
            self.critic_state = sc
                .map(|s| s.masked(&keep_t).map(|s| s.detach()))
                .transpose()?;
            r.obs.extend_from_slice(&o);
            r.critic_obs.extend_from_slice(&c);
            r.actions.extend_from_slice(&actions);
            r.mu.extend_from_slice(&mu);
            r.values.extend_from_slice(&v);
            self.obs = out.obs;
            self.critic_obs = out.critic_obs;
        }
        r.mean_reward = raw_reward_sum / (t_len * n) as f64;
        // Value of the state after the last step, then GAE backwards.
        let (_, c) = self.normalized(false);
        let xc = tensor(&c, &[n, cd], self.dtype, &self.device)?;
        let last = host(&self.critic.forward(&xc, self.critic_state.as_ref())?.0)?;
        let (g, l) = (self.config.gamma as f32, self.config.lambda as f32);
        let mut adv = vec![0.0f32; n];
        for t in (0..t_len).rev() {
            for i in 0..n {
                let k = t * n + i;
                let next_v = if t + 1 == t_len {
                    last[i]
                } else {
                    r.values[k + n]
                };
                let not_done = 1.0 - dones[k];
                let delta = rewards[k] + g * not_done * next_v - r.values[k];
                adv[i] = delta + g * l * not_done * adv[i];
                r.advantages[k] = adv[i];
                r.returns[k] = adv[i] + r.values[k];
            }
        }
        // Advantage normalisation over the whole rollout.
        let m = r.advantages.len() as f64;
        let mean = r.advantages.iter().map(|x| *x as f64).sum::<f64>() / m;
        let std = (r
            .advantages
            .iter()
            .map(|x| (*x as f64 - mean).powi(2))
            .sum::<f64>()
            / (m - 1.0).max(1.0))
        .sqrt();
        for a in &mut r.advantages {
            *a = ((*a as f64 - mean) / (std + 1e-8)) as f32;
        }
        r.mirrored = self.mirror.as_ref().map(|m| MirroredRollout {
            obs: m.obs.apply_rows(&r.obs),
            critic_obs: m.critic_obs.apply_rows(&r.critic_obs),
            actions: m.actions.apply_rows(&r.actions),
        });
        Ok(r)
    }

    /// Splits a rollout into this epoch's minibatches (a fresh permutation
    /// of samples for an MLP; whole environment trajectories for an LSTM).
    pub fn minibatches(&mut self, r: &Rollout) -> Result<Vec<Minibatch>> {
        let groups = self.minibatch_groups(r);
        groups.iter().map(|g| self.minibatch(r, g)).collect()
    }

    /// This epoch's minibatches, each as its [`PpoConfig::update_shards`]
    /// shards (contiguous parts of its samples, or of its environments for
    /// an LSTM) with the share of the minibatch each holds. One shard is
    /// the minibatch itself.
    fn sharded_minibatches(&mut self, r: &Rollout) -> Vec<Vec<(Vec<usize>, f64)>> {
        let shards = self.config.update_shards;
        self.minibatch_groups(r)
            .into_iter()
            .map(|g| {
                (0..shards)
                    .map(|s| {
                        let part = g[s * g.len() / shards..(s + 1) * g.len() / shards].to_vec();
                        let share = part.len() as f64 / g.len() as f64;
                        (part, share)
                    })
                    .collect()
            })
            .collect()
    }

    /// The samples of each of this epoch's minibatches (environments, for
    /// an LSTM): a fresh draw of the trainer's rng for an MLP.
    fn minibatch_groups(&mut self, r: &Rollout) -> Vec<Vec<usize>> {
        let n = self.dims[0];
        let m = self.config.minibatches;
        if self.config.arch.is_recurrent() {
            let per = n / m;
            (0..m)
                .map(|j| (j * per..if j + 1 == m { n } else { (j + 1) * per }).collect())
                .collect()
        } else {
            let mut idx: Vec<usize> = (0..r.steps * n).collect();
            idx.shuffle(&mut self.rng);
            let per = idx.len() / m;
            (0..m)
                .map(|j| idx[j * per..if j + 1 == m { idx.len() } else { (j + 1) * per }].to_vec())
                .collect()
        }
    }

    /// The minibatch of the samples `g` of `r` (its environments, for an LSTM).
    fn minibatch(&self, r: &Rollout, g: &[usize]) -> Result<Minibatch> {
        let [n, od, cd, ad] = self.dims;
        let recurrent = self.config.arch.is_recurrent();
        // For an LSTM: rows t · B + b for every t, envs b of the group (time-major).
        let rows: Vec<usize> = if recurrent {
            (0..r.steps)
                .flat_map(|t| g.iter().map(move |&b| t * n + b))
                .collect()
        } else {
            g.to_vec()
        };
        let k = rows.len();
        // Symmetry is feed-forward only (validated), so rows are samples.
        let sym = self.config.symmetry.as_ref().zip(r.mirrored.as_ref());
        let augmented = sym.is_some_and(|(s, _)| s.augment);
        let actor_mirrored = sym.is_some_and(|(s, _)| s.augment || s.mirror_loss_coef > 0.0);
        let mirrored = sym.map(|(_, m)| m);
        // The rows of `src` (`dim` columns), then those of `then` when given:
        // the mirror images, or the same rows again for the targets the
        // mirrored samples share with the collected ones.
        let gather = |src: &[f32], then: Option<&[f32]>, dim: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(k * dim * (1 + then.is_some() as usize));
            for part in std::iter::once(src).chain(then) {
                for &row in &rows {
                    out.extend_from_slice(&part[row * dim..(row + 1) * dim]);
                }
            }
            out
        };
        let mirror_of =
            |want: bool, pick: fn(&MirroredRollout) -> &[f32]| mirrored.filter(|_| want).map(pick);
        let twice = |src: &[f32]| gather(src, augmented.then_some(src), 1);
        let ka = k * (1 + augmented as usize);
        let (dt, dev) = (self.dtype, &self.device);
        let seq = |v: Vec<f32>, rows: usize, d: usize| -> Result<Tensor> {
            if recurrent {
                tensor(&v, &[r.steps, g.len(), d], dt, dev)
            } else {
                tensor(&v, &[rows, d], dt, dev)
            }
        };
        let idx = Tensor::from_vec(
            g.iter().map(|&b| b as u32).collect::<Vec<_>>(),
            g.len(),
            dev,
        )?;
        Ok(Minibatch {
            samples: k,
            actor_mirrored,
            augmented,
            obs: seq(
                gather(&r.obs, mirror_of(actor_mirrored, |m| &m.obs), od),
                k * (1 + actor_mirrored as usize),
                od,
            )?,
            critic_obs: seq(
                gather(&r.critic_obs, mirror_of(augmented, |m| &m.critic_obs), cd),
                ka,
                cd,
            )?,
            actions: tensor(
                &gather(&r.actions, mirror_of(augmented, |m| &m.actions), ad),
                &[ka, ad],
                dt,
                dev,
            )?,
            old_log_probs: tensor(&twice(&r.log_probs), &[ka], dt, dev)?,
            old_mu: tensor(&gather(&r.mu, None, ad), &[k, ad], dt, dev)?,
            old_sigma: tensor(&r.sigma, &[ad], dt, dev)?,
            old_values: tensor(&twice(&r.values), &[ka], dt, dev)?,
            returns: tensor(&twice(&r.returns), &[ka], dt, dev)?,
            advantages: tensor(&twice(&r.advantages), &[ka], dt, dev)?,
            keep: if recurrent {
                Some(tensor(
                    &gather(&r.keep, None, 1),
                    &[r.steps, g.len()],
                    dt,
                    dev,
                )?)
            } else {
                None
            },
            actor_state: r.actor_state.as_ref().map(|s| s.select(&idx)).transpose()?,
            critic_state: r
                .critic_state
                .as_ref()
                .map(|s| s.select(&idx))
                .transpose()?,
        })
    }

    /// The PPO loss of a minibatch under the current parameters.
    pub fn loss(&self, mb: &Minibatch) -> Result<Loss> {
        let eps = self.config.clip;
        let run = |net: &Net, x: &Tensor, s: &Option<LstmState>| -> Result<Tensor> {
            match (&mb.keep, s) {
                (Some(keep), Some(s)) => net.forward_sequence(x, s, keep),
                _ => Ok(net.forward(x, None)?.0),
            }
        };
        let mirror_coef = match &self.config.symmetry {
            Some(s) if mb.actor_mirrored => s.mirror_loss_coef,
            _ => 0.0,
        };
        // With symmetry the actor's pass is over both halves of `obs`; with
        // augmentation the critic's is too, and the policy's loss covers both
        // halves (the mirrored samples carry the originals' advantages,
        // returns and old values, laid out so by `minibatch`).
        let k = mb.samples;
        let mu_all = run(&self.actor, &mb.obs, &mb.actor_state)?;
        let mu = if mb.actor_mirrored {
            mu_all.narrow(0, 0, k)?
        } else {
            mu_all.clone()
        };
        let values = run(&self.critic, &mb.critic_obs, &mb.critic_state)?.squeeze(1)?;
        let policy_mu = if mb.augmented { &mu_all } else { &mu };
        let mirror_loss = if mirror_coef > 0.0 {
            let p = &self
                .mirror
                .as_ref()
                .ok_or(RlError::Env("no mirror".into()))?
                .actions;
            let (dt, dev) = (self.dtype, &self.device);
            let src = Tensor::from_vec(
                p.source.iter().map(|&i| i as u32).collect::<Vec<_>>(),
                p.len(),
                dev,
            )?;
            let sign = tensor(&p.sign, &[p.len()], dt, dev)?;
            let target = mu.detach().index_select(&src, 1)?.broadcast_mul(&sign)?;
            Some(mu_all.narrow(0, k, k)?.sub(&target)?.sqr()?.mean_all()?)
        } else {
            None
        };
        let log_std = self.log_std.as_tensor();
        let ad = self.dims[3] as f64;
        // log N(a; μ, σ) summed over action dimensions.
        let z = mb.actions.sub(policy_mu)?.broadcast_div(&log_std.exp()?)?;
        let log_prob = z
            .sqr()?
            .affine(-0.5, 0.0)?
            .sum(1)?
            .broadcast_sub(&log_std.sum_all()?)?
            .affine(1.0, -0.5 * ad * LN_2PI);
        let log_prob = log_prob?;
        let entropy = log_std.sum_all()?.affine(1.0, ad * 0.5 * (1.0 + LN_2PI))?;

        let ratio = log_prob.sub(&mb.old_log_probs)?.exp()?;
        let surr = mb.advantages.mul(&ratio)?.neg()?;
        let surr_clipped = mb
            .advantages
            .mul(&ratio.clamp(1.0 - eps, 1.0 + eps)?)?
            .neg()?;
        let surrogate = surr.maximum(&surr_clipped)?.mean_all()?;

        let v_clipped = mb
            .old_values
            .add(&values.sub(&mb.old_values)?.clamp(-eps, eps)?)?;
        let value_loss = values
            .sub(&mb.returns)?
            .sqr()?
            .maximum(&v_clipped.sub(&mb.returns)?.sqr()?)?
            .mean_all()?;

        let mut total = surrogate
            .add(&value_loss.affine(self.config.value_coef, 0.0)?)?
            .sub(&entropy.affine(self.config.entropy_coef, 0.0)?)?;
        if let Some(m) = &mirror_loss {
            total = total.add(&m.affine(mirror_coef, 0.0)?)?;
        }

        // KL(old ‖ new) of the diagonal Gaussians, summed over dims, mean over
        // samples. The mirrored half of an augmented batch has no old policy
        // of its own, so it is over the collected half (`mu`).
        let sigma = log_std.exp()?.detach();
        let kl = sigma
            .broadcast_div(&mb.old_sigma)?
            .log()?
            .broadcast_add(
                &mb.old_sigma
                    .sqr()?
                    .broadcast_add(&mb.old_mu.sub(&mu.detach())?.sqr()?)?
                    .broadcast_div(&sigma.sqr()?.affine(2.0, 0.0)?)?,
            )?
            .affine(1.0, -0.5)?
            .sum(1)?
            .mean_all()?;
        let clipped = ratio
            .affine(1.0, -1.0)?
            .abs()?
            .gt(eps)?
            .to_dtype(DType::F64)?
            .mean_all()?;
        Ok(Loss {
            surrogate: scalar(&surrogate)?,
            value: scalar(&value_loss)?,
            entropy: scalar(&entropy)?,
            kl: scalar(&kl)?,
            clip_fraction: scalar(&clipped)?,
            mirror: mirror_loss.as_ref().map(scalar).transpose()?.unwrap_or(0.0),
            total,
        })
    }

    /// The loss of one minibatch and its gradient, from its shards: each
    /// shard's loss, weighted by its share, is differentiated on the thread
    /// pool, and the gradients are summed in shard order (so the sum does
    /// not depend on which thread ran which shard). The loss is refused if
    /// it is not finite.
    fn loss_and_gradient(
        &self,
        r: &Rollout,
        shards: &[(Vec<usize>, f64)],
    ) -> Result<(LossParts, GradStore)> {
        // The loss of the samples `samples` of `r`, refused if not finite.
        let finite_loss = |samples: &[usize]| -> Result<Loss> {
            let loss = self.loss(&self.minibatch(r, samples)?)?;
            if !scalar(&loss.total)?.is_finite() {
                return Err(RlError::NonFinite {
                    update: self.update,
                    what: "loss",
                });
            }
            Ok(loss)
        };
        if let [(samples, _)] = shards {
            // One shard: the minibatch's own loss and gradient, unweighted.
            let loss = finite_loss(samples)?;
            let grads = loss.total.backward()?;
            return Ok((LossParts::of(&loss), grads));
        }
        let parts: Vec<(Loss, GradStore)> = on_threads(shards.len(), |i| {
            // Each shard gathers its own samples, on its thread.
            let (samples, w) = &shards[i];
            let loss = finite_loss(samples)?;
            let grads = loss.total.affine(*w, 0.0)?.backward()?;
            Ok((loss, grads))
        })?
        .into_iter()
        .collect::<Result<_>>()?;
        let mut grads = GradStore::default();
        for p in &self.params {
            let var = p.var.as_tensor();
            let mut sum: Option<Tensor> = None;
            for (_, g) in &parts {
                if let Some(g) = g.get(var) {
                    sum = Some(match sum {
                        Some(s) => s.add(g)?,
                        None => g.clone(),
                    });
                }
            }
            if let Some(sum) = sum {
                grads.insert(var, sum);
            }
        }
        let weighted = |f: fn(&Loss) -> f64| -> f64 {
            parts
                .iter()
                .zip(shards)
                .map(|((l, _), (_, w))| w * f(l))
                .sum()
        };
        let loss = LossParts {
            surrogate: weighted(|l| l.surrogate),
            value: weighted(|l| l.value),
            entropy: weighted(|l| l.entropy),
            kl: weighted(|l| l.kl),
            clip_fraction: weighted(|l| l.clip_fraction),
            mirror: weighted(|l| l.mirror),
        };
        Ok((loss, grads))
    }

    /// One PPO update: collect a rollout from `env`, then learn from it.
    pub fn update(&mut self, env: &mut dyn VecEnv) -> Result<UpdateStats> {
        let t0 = std::time::Instant::now();
        let rollout = self.collect(env)?;
        let collect_seconds = t0.elapsed().as_secs_f64();
        let t1 = std::time::Instant::now();
        let mut stats = UpdateStats {
            mean_reward: rollout.mean_reward,
            env_seconds: rollout.env_seconds,
            ..UpdateStats::default()
        };
        let mut count = 0.0;
        for _ in 0..self.config.epochs {
            for shards in self.sharded_minibatches(&rollout) {
                let (loss, grads) = self.loss_and_gradient(&rollout, &shards)?;
                // rsl_rl's adaptive rule, checked every minibatch before the step.
                if let Some(target) = self.config.desired_kl.map(|t| t * self.kl_scale) {
                    if loss.kl > 2.0 * target {
                        self.adam.lr = (self.adam.lr / 1.5).max(1e-5);
                    } else if loss.kl < target / 2.0 && loss.kl > 0.0 {
                        self.adam.lr = (self.adam.lr * 1.5).min(1e-2);
                    }
                }
                let norm = Adam::grad_norm(&self.params, &grads)?;
                let scale = (self.config.max_grad_norm / (norm + 1e-6)).min(1.0);
                self.adam.step(&self.params, &grads, scale)?;
                stats.surrogate_loss += loss.surrogate;
                stats.value_loss += loss.value;
                stats.entropy += loss.entropy;
                stats.kl += loss.kl;
                stats.clip_fraction += loss.clip_fraction;
                stats.mirror_loss += loss.mirror;
                count += 1.0;
            }
        }
        self.update += 1;
        for x in [
            &mut stats.surrogate_loss,
            &mut stats.value_loss,
            &mut stats.entropy,
            &mut stats.kl,
            &mut stats.clip_fraction,
            &mut stats.mirror_loss,
        ] {
            *x /= count;
        }
        stats.update = self.update;
        stats.learning_rate = self.adam.lr;
        let std = host(&self.log_std.as_tensor().exp()?)?;
        stats.action_std = std.iter().map(|x| *x as f64).sum::<f64>() / std.len() as f64;
        stats.mean_episode_return = self.mean_episode_return();
        stats.collect_seconds = collect_seconds;
        stats.learn_seconds = t1.elapsed().as_secs_f64();
        Ok(stats)
    }
}
