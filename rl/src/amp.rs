//! The adversarial motion prior's discriminator (Sec. III-E, Table
//! impl_amp; Peng et al. 2021): an MLP D(Φ(s), Φ(s′)) trained as a
//! least-squares GAN to output +1 on reference transitions and −1 on the
//! policy's, with a gradient penalty on the reference samples and a
//! penalty on the output layer's weights, and the style reward
//! r^AMP = max(0, 1 − ¼ (D − 1)²) (Eq. amp reward).
//!
//! The discriminator knows nothing of robots: it sees rows of `input_dim`
//! numbers (a transition's two feature vectors side by side), normalised by
//! running statistics of every reference and policy row it has trained on
//! (as AMP implementations do: a feature constant in the reference set
//! would otherwise make the two sets trivially separable). Policy
//! transitions go into a replay buffer (uniform sampling, oldest
//! overwritten); reference transitions come from a sampler the caller owns.
//!
//! The gradient penalty needs ∂D/∂x as a function of the weights. With ReLU
//! hidden layers that gradient is linear in the weights once the
//! activation pattern is fixed, so it is built from candle ops with the
//! masks held constant, and candle differentiates the penalty through it.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{D, DType, Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::error::{Result, RlError};
use crate::nets::{Param, uniform};
use crate::normalizer::Normalizer;

/// Discriminator settings; the defaults are Table impl_amp's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AmpConfig {
    /// Hidden layer sizes (ReLU).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Weight λ of the gradient penalty λ · E_ref ‖∇D‖².
    pub grad_penalty: f64,
    /// Weight of the output layer's squared weights (logit regularisation).
    pub logit_reg: f64,
    /// Policy transitions kept for training.
    pub replay_size: usize,
    /// Reference and policy samples per discriminator step (each).
    pub batch: usize,
    /// Discriminator steps per PPO update.
    pub steps: usize,
}

impl Default for AmpConfig {
    fn default() -> Self {
        AmpConfig {
            hidden: vec![1024, 512],
            learning_rate: 1e-4,
            grad_penalty: 10.0,
            logit_reg: 0.05,
            replay_size: 100_000,
            batch: 4096,
            // One step per PPO minibatch of its epochs (5 × 4, Table impl_ppo).
            steps: 20,
        }
    }
}

/// Means over one call of [`Discriminator::update`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AmpStats {
    /// Least-squares GAN loss.
    pub loss: f64,
    /// Gradient penalty (already weighted by λ).
    pub grad_penalty: f64,
    /// Mean D on reference samples (→ +1).
    pub d_reference: f64,
    /// Mean D on policy samples (→ −1).
    pub d_policy: f64,
}

/// The discriminator, its optimiser, its replay buffer and its RNG.
#[derive(Debug)]
pub struct Discriminator {
    config: AmpConfig,
    input_dim: usize,
    dtype: DType,
    device: Device,
    /// W₀, b₀, W₁, b₁, …, the output layer last; W stored [in, out].
    params: Vec<Param>,
    adam: Adam,
    norm: Normalizer,
    replay: Vec<f32>,
    replay_rows: usize,
    replay_next: usize,
    rng: ChaCha8Rng,
    seed: u64,
}

/// The style reward of Eq. (amp reward) for a discriminator output.
pub fn style_reward(d: f64) -> f64 {
    (1.0 - 0.25 * (d - 1.0) * (d - 1.0)).max(0.0)
}

impl Discriminator {
    /// A fresh discriminator over rows of `input_dim` values, initialised
    /// from `seed`.
    pub fn new(config: AmpConfig, input_dim: usize, seed: u64, dtype: DType) -> Result<Self> {
        if input_dim == 0 {
            return Err(RlError::invalid("amp.input_dim", "must be at least 1"));
        }
        if config.batch == 0 || config.replay_size == 0 || config.hidden.contains(&0) {
            return Err(RlError::invalid(
                "amp",
                "batch, replay_size and hidden sizes must be positive",
            ));
        }
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = Vec::new();
        let mut fan_in = input_dim;
        let sizes: Vec<usize> = config.hidden.iter().copied().chain([1]).collect();
        for (i, &out) in sizes.iter().enumerate() {
            let bound = 1.0 / (fan_in as f64).sqrt();
            params.push(Param {
                name: format!("amp.w{i}"),
                var: uniform(&mut rng, &[fan_in, out], bound, dtype, &device)?,
            });
            params.push(Param {
                name: format!("amp.b{i}"),
                var: uniform(&mut rng, &[out], bound, dtype, &device)?,
            });
            fan_in = out;
        }
        let adam = Adam::new(&params, config.learning_rate)?;
        Ok(Discriminator {
            norm: Normalizer::new(input_dim),
            replay: vec![0.0; config.replay_size * input_dim],
            replay_rows: 0,
            replay_next: 0,
            config,
            input_dim,
            dtype,
            device,
            params,
            adam,
            rng,
            seed,
        })
    }

    fn rows(&self, x: &[f32]) -> Result<Tensor> {
        if x.is_empty() || !x.len().is_multiple_of(self.input_dim) {
            return Err(RlError::invalid(
                "amp.rows",
                format!("{} values are not rows of {}", x.len(), self.input_dim),
            ));
        }
        let mut x = x.to_vec();
        self.norm.apply(&mut x);
        let rows = x.len() / self.input_dim;
        Ok(Tensor::from_vec(x, (rows, self.input_dim), &self.device)?.to_dtype(self.dtype)?)
    }

    /// D of normalised rows, and each hidden layer's activation mask.
    fn forward(&self, x: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
        let layers = self.params.len() / 2;
        let mut h = x.clone();
        let mut masks = Vec::new();
        for l in 0..layers {
            let w = self.params[2 * l].var.as_tensor();
            let b = self.params[2 * l + 1].var.as_tensor();
            let pre = h.matmul(w)?.broadcast_add(b)?;
            if l + 1 == layers {
                return Ok((pre.squeeze(D::Minus1)?, masks));
            }
            let mask = pre.gt(0.0)?.to_dtype(self.dtype)?.detach();
            h = (pre * &mask)?;
            masks.push(mask);
        }
        unreachable!("a discriminator has an output layer")
    }

    /// ∂D/∂x for each row, [rows, input_dim], as a differentiable function
    /// of the weights (the ReLU masks held constant).
    fn input_gradient(&self, rows: usize, masks: &[Tensor]) -> Result<Tensor> {
        let layers = self.params.len() / 2;
        let out = self.params[2 * (layers - 1)].var.as_tensor();
        // ∂D/∂h_last = w_outᵀ for every row.
        let mut g = out.t()?.broadcast_as((rows, out.dim(0)?))?.contiguous()?;
        for l in (0..layers - 1).rev() {
            g = (g * &masks[l])?;
            g = g.matmul(&self.params[2 * l].var.as_tensor().t()?)?;
        }
        Ok(g)
    }

    /// The style reward r^AMP of each row.
    pub fn reward(&self, x: &[f32]) -> Result<Vec<f32>> {
        Ok(self
            .score(x)?
            .into_iter()
            .map(|d| style_reward(d) as f32)
            .collect())
    }

    /// D of each row.
    pub fn score(&self, x: &[f32]) -> Result<Vec<f64>> {
        let (d, _) = self.forward(&self.rows(x)?)?;
        Ok(d.to_dtype(DType::F64)?.to_vec1()?)
    }

    /// Adds policy transitions (rows) to the replay buffer.
    pub fn push_policy(&mut self, x: &[f32]) -> Result<()> {
        if !x.len().is_multiple_of(self.input_dim) {
            return Err(RlError::invalid(
                "amp.push_policy",
                format!("{} values are not rows of {}", x.len(), self.input_dim),
            ));
        }
        let n = self.input_dim;
        for row in x.chunks_exact(n) {
            let at = self.replay_next * n;
            self.replay[at..at + n].copy_from_slice(row);
            self.replay_next = (self.replay_next + 1) % self.config.replay_size;
            self.replay_rows = (self.replay_rows + 1).min(self.config.replay_size);
        }
        Ok(())
    }

    /// The loss of one step: least squares on both sets, the gradient
    /// penalty on the reference rows, the output layer's weights.
    fn loss(&self, reference: &Tensor, policy: &Tensor) -> Result<(Tensor, AmpStats)> {
        let (d_ref, masks) = self.forward(reference)?;
        let (d_pol, _) = self.forward(policy)?;
        // 0.5 [E_ref (D − 1)² + E_pol (D + 1)²]
        let lsq = ((d_ref.affine(1.0, -1.0)?.sqr()?.mean_all()?
            + d_pol.affine(1.0, 1.0)?.sqr()?.mean_all()?)?
            * 0.5)?;
        let grad = self.input_gradient(reference.dim(0)?, &masks)?;
        let gp = (grad.sqr()?.sum(1)?.mean_all()? * self.config.grad_penalty)?;
        let out = self.params[self.params.len() - 2].var.as_tensor();
        let reg = (out.sqr()?.sum_all()? * self.config.logit_reg)?;
        let total = ((&lsq + &gp)? + reg)?;
        let scalar = |t: &Tensor| -> Result<f64> { Ok(t.to_dtype(DType::F64)?.to_scalar()?) };
        let stats = AmpStats {
            loss: scalar(&lsq)?,
            grad_penalty: scalar(&gp)?,
            d_reference: scalar(&d_ref.mean_all()?)?,
            d_policy: scalar(&d_pol.mean_all()?)?,
        };
        Ok((total, stats))
    }

    /// `config.steps` Adam steps, each on `batch` reference rows from
    /// `reference` (called with this discriminator's RNG and a row count)
    /// and `batch` policy rows drawn uniformly from the replay buffer.
    /// Nothing happens before the buffer holds a transition.
    pub fn update(
        &mut self,
        reference: &mut dyn FnMut(&mut ChaCha8Rng, usize) -> Vec<f32>,
    ) -> Result<AmpStats> {
        let mut sum = AmpStats::default();
        if self.replay_rows == 0 || self.config.steps == 0 {
            return Ok(sum);
        }
        let (b, n) = (self.config.batch, self.input_dim);
        for _ in 0..self.config.steps {
            let r = reference(&mut self.rng, b);
            let mut p = Vec::with_capacity(b * n);
            for _ in 0..b {
                let i = self.rng.random_range(0..self.replay_rows);
                p.extend_from_slice(&self.replay[i * n..(i + 1) * n]);
            }
            self.norm.update(&r);
            self.norm.update(&p);
            let (loss, stats) = self.loss(&self.rows(&r)?, &self.rows(&p)?)?;
            if !stats.loss.is_finite() || !stats.grad_penalty.is_finite() {
                return Err(RlError::NonFinite {
                    update: self.adam.step,
                    what: "discriminator loss",
                });
            }
            let grads: GradStore = loss.backward()?;
            self.adam.step(&self.params, &grads, 1.0)?;
            sum.loss += stats.loss;
            sum.grad_penalty += stats.grad_penalty;
            sum.d_reference += stats.d_reference;
            sum.d_policy += stats.d_policy;
        }
        let k = self.config.steps as f64;
        Ok(AmpStats {
            loss: sum.loss / k,
            grad_penalty: sum.grad_penalty / k,
            d_reference: sum.d_reference / k,
            d_policy: sum.d_policy / k,
        })
    }

    /// The whole state as named tensors (weights, Adam moments, replay
    /// buffer, counters and RNG position), for the trainer's checkpoint.
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let mut t = HashMap::new();
        for (i, p) in self.params.iter().enumerate() {
            t.insert(format!("{}.param", p.name), p.var.as_tensor().clone());
            t.insert(format!("{}.adam_m", p.name), self.adam.m[i].clone());
            t.insert(format!("{}.adam_v", p.name), self.adam.v[i].clone());
        }
        let rows = self.replay_rows.max(1);
        t.insert(
            "amp.replay".into(),
            Tensor::from_slice(
                &self.replay[..rows * self.input_dim],
                (rows, self.input_dim),
                &self.device,
            )?,
        );
        let counters: Vec<u64> = vec![
            self.replay_rows as u64,
            self.replay_next as u64,
            self.adam.step,
            self.rng.get_stream(),
            self.rng.get_word_pos() as u64,
            (self.rng.get_word_pos() >> 64) as u64,
            self.seed,
        ];
        let norm = serde_json::to_vec(&self.norm)
            .map_err(|e| RlError::Checkpoint(format!("amp.normalizer: {e}")))?;
        t.insert(
            "amp.normalizer".into(),
            Tensor::from_vec(norm.clone(), norm.len(), &self.device)?,
        );
        // u64 counters as their bytes: safetensors has no u64 in candle.
        let bytes: Vec<u8> = counters.iter().flat_map(|c| c.to_le_bytes()).collect();
        t.insert(
            "amp.counters".into(),
            Tensor::from_vec(bytes, counters.len() * 8, &self.device)?,
        );
        Ok(t)
    }

    /// Restores what [`Discriminator::state_tensors`] wrote, taking the
    /// tensors out of `t`.
    pub fn restore(&mut self, t: &mut HashMap<String, Tensor>) -> Result<()> {
        let mut take = |name: &str| {
            t.remove(name)
                .ok_or_else(|| RlError::Checkpoint(format!("missing tensor `{name}`")))
        };
        for i in 0..self.params.len() {
            let name = self.params[i].name.clone();
            let w = take(&format!("{name}.param"))?;
            if w.dims() != self.params[i].var.as_tensor().dims() {
                return Err(RlError::Checkpoint(format!(
                    "`{name}` has shape {:?}, the discriminator {:?}",
                    w.dims(),
                    self.params[i].var.as_tensor().dims()
                )));
            }
            self.params[i].var.set(&w)?;
            self.adam.m[i] = take(&format!("{name}.adam_m"))?;
            self.adam.v[i] = take(&format!("{name}.adam_v"))?;
        }
        let norm = take("amp.normalizer")?.to_vec1::<u8>()?;
        self.norm = serde_json::from_slice(&norm)
            .map_err(|e| RlError::Checkpoint(format!("amp.normalizer: {e}")))?;
        let bytes = take("amp.counters")?.to_vec1::<u8>()?;
        let c: Vec<u64> = bytes
            .chunks_exact(8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
            .collect();
        let [rows, next, step, stream, lo, hi, seed] = c[..] else {
            return Err(RlError::Checkpoint("amp.counters: wrong length".into()));
        };
        let replay = take("amp.replay")?.flatten_all()?.to_vec1::<f32>()?;
        let rows = rows as usize;
        if rows > self.config.replay_size || replay.len() < rows * self.input_dim {
            return Err(RlError::Checkpoint(
                "amp.replay does not fit the discriminator's buffer".into(),
            ));
        }
        self.replay[..rows * self.input_dim].copy_from_slice(&replay[..rows * self.input_dim]);
        self.replay_rows = rows;
        self.replay_next = next as usize % self.config.replay_size;
        self.adam.step = step;
        self.seed = seed;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        rng.set_word_pos(((hi as u128) << 64) | lo as u128);
        self.rng = rng;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(dtype: DType) -> Discriminator {
        let config = AmpConfig {
            hidden: vec![16, 8],
            learning_rate: 1e-3,
            replay_size: 256,
            batch: 64,
            steps: 10,
            ..AmpConfig::default()
        };
        Discriminator::new(config, 4, 7, dtype).unwrap()
    }

    fn gaussian(rng: &mut ChaCha8Rng, rows: usize, centre: f32) -> Vec<f32> {
        (0..rows * 4)
            .map(|_| centre + 0.3 * (rng.random::<f32>() - 0.5))
            .collect()
    }

    #[test]
    fn the_input_gradient_matches_finite_differences() {
        let d = small(DType::F64);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = gaussian(&mut rng, 5, 0.0);
        let t = d.rows(&x).unwrap();
        let (_, masks) = d.forward(&t).unwrap();
        let g: Vec<Vec<f64>> = d.input_gradient(5, &masks).unwrap().to_vec2().unwrap();
        let h = 1e-3f32;
        for r in 0..5 {
            for k in 0..4 {
                let (mut a, mut b) = (x[r * 4..r * 4 + 4].to_vec(), x[r * 4..r * 4 + 4].to_vec());
                a[k] += h;
                b[k] -= h;
                // The gradient is with respect to the normalised input,
                // x̂ = (x − 0) / (1 + 0.01) before any statistics.
                let fd =
                    (d.score(&a).unwrap()[0] - d.score(&b).unwrap()[0]) / (2.0 * h as f64) * 1.01;
                assert!(
                    (fd - g[r][k]).abs() < 1e-4,
                    "row {r} input {k}: {fd} vs {}",
                    g[r][k]
                );
            }
        }
    }

    #[test]
    fn the_penalised_loss_has_the_gradient_finite_differences_give() {
        // The penalty's dependence on the weights goes through the input
        // gradient; check d(total loss)/dW of the first layer.
        let d = small(DType::F64);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let r = d.rows(&gaussian(&mut rng, 8, 1.0)).unwrap();
        let p = d.rows(&gaussian(&mut rng, 8, -1.0)).unwrap();
        let (loss, _) = d.loss(&r, &p).unwrap();
        let grads = loss.backward().unwrap();
        let w = d.params[0].var.as_tensor();
        let g: Vec<Vec<f64>> = grads.get(w).unwrap().to_vec2().unwrap();
        let base: Vec<Vec<f64>> = w.to_vec2().unwrap();
        let h = 1e-5;
        for (i, j) in [(0, 0), (1, 3), (3, 7), (2, 15)] {
            let at = |delta: f64| {
                let mut m = base.clone();
                m[i][j] += delta;
                d.params[0]
                    .var
                    .set(&Tensor::new(m, &Device::Cpu).unwrap())
                    .unwrap();
                let (l, _) = d.loss(&r, &p).unwrap();
                l.to_scalar::<f64>().unwrap()
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            at(0.0);
            assert!(
                (fd - g[i][j]).abs() < 1e-6 * (1.0 + fd.abs()),
                "W0[{i}][{j}]: {fd} vs {}",
                g[i][j]
            );
        }
    }

    #[test]
    fn it_learns_to_tell_reference_from_policy_and_rewards_the_reference() {
        let mut d = small(DType::F32);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        d.push_policy(&gaussian(&mut rng, 256, -1.0)).unwrap();
        let mut first = None;
        let mut last = AmpStats::default();
        for _ in 0..30 {
            last = d.update(&mut |rng, n| gaussian(rng, n, 1.0)).unwrap();
            first.get_or_insert(last);
        }
        assert!(
            last.loss < 0.5 * first.unwrap().loss,
            "{first:?} → {last:?}"
        );
        assert!(last.d_reference > 0.5 && last.d_policy < -0.5, "{last:?}");
        let on_ref = d.reward(&gaussian(&mut rng, 32, 1.0)).unwrap();
        let on_pol = d.reward(&gaussian(&mut rng, 32, -1.0)).unwrap();
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!(
            mean(&on_ref) > 0.8 && mean(&on_pol) < 0.3,
            "{on_ref:?} {on_pol:?}"
        );
        assert!(
            on_pol
                .iter()
                .chain(&on_ref)
                .all(|r| (0.0..=1.0).contains(r))
        );
        assert_eq!(style_reward(1.0), 1.0);
        assert_eq!(style_reward(-1.0), 0.0);
        assert_eq!(style_reward(0.0), 0.75);
    }

    #[test]
    fn a_restored_discriminator_continues_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let policy = gaussian(&mut rng, 100, -1.0);
        let mut a = small(DType::F32);
        a.push_policy(&policy).unwrap();
        a.update(&mut |rng, n| gaussian(rng, n, 1.0)).unwrap();
        let mut saved = a.state_tensors().unwrap();
        let mut b = small(DType::F32);
        b.restore(&mut saved).unwrap();
        assert!(saved.is_empty(), "{:?}", saved.keys());
        let sa = a.update(&mut |rng, n| gaussian(rng, n, 1.0)).unwrap();
        let sb = b.update(&mut |rng, n| gaussian(rng, n, 1.0)).unwrap();
        assert_eq!(sa, sb);
        let probe = gaussian(&mut rng, 8, 0.0);
        assert_eq!(a.score(&probe).unwrap(), b.score(&probe).unwrap());
        // A different seed gives a different discriminator.
        let c = Discriminator::new(a.config.clone(), 4, 8, DType::F32).unwrap();
        assert_ne!(a.score(&probe).unwrap(), c.score(&probe).unwrap());
    }
}
