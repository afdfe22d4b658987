//! The trained actor alone, for evaluation: loaded from a checkpoint, run
//! on any number of environments, mean action (no sampling).

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::read_meta_and_tensors;
use crate::error::{Result, RlError};
use crate::nets::{LstmState, Net};
use crate::normalizer::Normalizer;

/// An actor network with its observation normaliser and, for an LSTM, one
/// hidden state per environment.
pub struct Policy {
    actor: Net,
    obs_norm: Option<Normalizer>,
    dtype: DType,
    obs_dim: usize,
    action_dim: usize,
    state: Option<LstmState>,
}

impl Policy {
    /// The actor of the checkpoint at `path`.
    pub fn load(path: &Path) -> Result<Policy> {
        let (meta, mut tensors) = read_meta_and_tensors(path)?;
        let dtype = meta.dtype();
        let [_, obs_dim, _, action_dim] = meta.dims;
        // The weights are overwritten below; the RNG only sizes the layers.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let actor = Net::new(
            &mut rng,
            &meta.config.arch,
            obs_dim,
            action_dim,
            dtype,
            &Device::Cpu,
        )?;
        for p in actor.params("actor") {
            let t = tensors
                .remove(&format!("param.{}", p.name))
                .ok_or_else(|| {
                    RlError::Checkpoint(format!("{}: missing tensor `{}`", path.display(), p.name))
                })?;
            p.var.set(&t)?;
        }
        Ok(Policy {
            actor,
            obs_norm: meta.obs_norm,
            dtype,
            obs_dim,
            action_dim,
            state: None,
        })
    }

    /// Actor observation size.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action size.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// The actor network.
    pub(crate) fn actor(&self) -> &Net {
        &self.actor
    }

    /// The observation normaliser, if the run trained with one.
    pub(crate) fn obs_norm(&self) -> Option<&Normalizer> {
        self.obs_norm.as_ref()
    }

    /// Zeroes every hidden state (start of a batch of episodes).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Zeroes the hidden state of the environments where `done` is true.
    pub fn reset_done(&mut self, done: &[bool]) -> Result<()> {
        if let Some(s) = &self.state {
            let keep: Vec<f32> = done.iter().map(|d| if *d { 0.0 } else { 1.0 }).collect();
            let keep = Tensor::from_slice(&keep, keep.len(), &Device::Cpu)?.to_dtype(self.dtype)?;
            self.state = Some(s.masked(&keep)?);
        }
        Ok(())
    }

    /// Mean actions for `obs` (environment-major, `n × obs_dim`).
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        if self.obs_dim == 0 || !obs.len().is_multiple_of(self.obs_dim) {
            return Err(RlError::invalid(
                "obs",
                format!("{} values is not a multiple of {}", obs.len(), self.obs_dim),
            ));
        }
        let n = obs.len() / self.obs_dim;
        let mut o = obs.to_vec();
        if let Some(norm) = &self.obs_norm {
            norm.apply(&mut o);
        }
        let x = Tensor::from_slice(&o, (n, self.obs_dim), &Device::Cpu)?.to_dtype(self.dtype)?;
        let state = match (&self.state, self.actor.recurrent_size()) {
            (Some(s), _) => Some(s.clone()),
            (None, Some(h)) => Some(LstmState::zeros(n, h, self.dtype, &Device::Cpu)?),
            (None, None) => None,
        };
        let (mu, s) = self.actor.forward(&x, state.as_ref())?;
        self.state = s.map(|s| s.detach());
        Ok(mu.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)
    }
}
