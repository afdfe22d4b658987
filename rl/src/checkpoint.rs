//! Checkpoints holding the whole trainer state: weights, Adam moments and
//! step, action std, normalisers, learning rate, RNG position, update
//! counter, the environments' current observations and hidden states, and
//! an opaque blob the caller adds (a curriculum counter, environment state).
//!
//! The file is safetensors: every tensor by name, plus the scalar state as
//! JSON in a `u8` tensor named `__meta__` and the caller's blob as `__blob__`.
//! A trainer restored from it continues bit for bit as the original would.

use std::collections::{HashMap, VecDeque};
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::VecEnv;
use crate::error::{Result, RlError};
use crate::nets::LstmState;
use crate::normalizer::Normalizer;
use crate::ppo::{PpoConfig, Trainer};

const FORMAT: u32 = 1;

#[derive(Serialize, Deserialize)]
pub(crate) struct Meta {
    pub(crate) format: u32,
    pub(crate) config: PpoConfig,
    pub(crate) dtype: String,
    pub(crate) dims: [usize; 4],
    pub(crate) seed: u64,
    pub(crate) rng_stream: u64,
    pub(crate) rng_word_pos: u128,
    pub(crate) adam_step: u64,
    pub(crate) learning_rate: f64,
    pub(crate) update: u64,
    pub(crate) obs_norm: Option<Normalizer>,
    pub(crate) critic_norm: Option<Normalizer>,
    pub(crate) episode_returns: Vec<f32>,
}

/// The scalar state and every tensor of the checkpoint at `path`.
pub(crate) fn read_meta_and_tensors(path: &Path) -> Result<(Meta, HashMap<String, Tensor>)> {
    let mut t = candle_core::safetensors::load(path, &Device::Cpu)
        .map_err(|e| RlError::Checkpoint(format!("{}: {e}", path.display())))?;
    let meta_bytes = t
        .remove("__meta__")
        .ok_or_else(|| {
            RlError::Checkpoint(format!("{}: missing tensor `__meta__`", path.display()))
        })?
        .to_vec1::<u8>()?;
    let meta: Meta = serde_json::from_slice(&meta_bytes)
        .map_err(|e| RlError::Checkpoint(format!("{}: {e}", path.display())))?;
    if meta.format != FORMAT {
        return Err(RlError::Checkpoint(format!(
            "{}: format {} is not {FORMAT}",
            path.display(),
            meta.format
        )));
    }
    Ok((meta, t))
}

/// The update after which a checkpoint's bytes were written, once they read
/// as a checkpoint of this format: its safetensors header, its metadata and
/// its blob (a server checks an upload with it before it becomes a run's
/// resume point).
pub fn update_of(bytes: &[u8]) -> Result<u64> {
    // The header is checked against the whole buffer; of the tensors only
    // the metadata is read (a paper-scale checkpoint is tens of MB).
    let t = candle_core::safetensors::SliceSafetensors::new(bytes)
        .map_err(|e| RlError::Checkpoint(format!("not a safetensors file: {e}")))?;
    if t.get("__meta__").is_err() {
        return Err(RlError::Checkpoint("missing tensor `__meta__`".into()));
    }
    let meta_bytes = t.load("__meta__", &Device::Cpu)?.to_vec1::<u8>()?;
    let meta: Meta = serde_json::from_slice(&meta_bytes)
        .map_err(|e| RlError::Checkpoint(format!("`__meta__`: {e}")))?;
    if meta.format != FORMAT {
        return Err(RlError::Checkpoint(format!(
            "format {} is not {FORMAT}",
            meta.format
        )));
    }
    if t.get("__blob__").is_err() {
        return Err(RlError::Checkpoint("missing tensor `__blob__`".into()));
    }
    Ok(meta.update)
}

impl Meta {
    /// The trainer's floating-point type.
    pub(crate) fn dtype(&self) -> DType {
        if self.dtype == "f64" {
            DType::F64
        } else {
            DType::F32
        }
    }
}

fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::F64 => "f64",
        _ => "f32",
    }
}

impl Trainer {
    /// Writes the full trainer state and `blob` to `path` (atomically: a
    /// temporary file renamed into place, so a crash never leaves half a file).
    pub fn save(&self, path: &Path, blob: &[u8]) -> Result<()> {
        self.save_with(path, blob, HashMap::new())
    }

    /// [`Trainer::save`] with the caller's own tensors in the same file
    /// (a motion prior's discriminator), so that both are saved or neither.
    pub fn save_with(
        &self,
        path: &Path,
        blob: &[u8],
        extra: HashMap<String, Tensor>,
    ) -> Result<()> {
        let meta = Meta {
            format: FORMAT,
            config: self.config.clone(),
            dtype: dtype_name(self.dtype).into(),
            dims: self.dims,
            seed: self.seed,
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos(),
            adam_step: self.adam.step,
            learning_rate: self.adam.lr,
            update: self.update,
            obs_norm: self.obs_norm.clone(),
            critic_norm: self.critic_norm.clone(),
            episode_returns: self.episode_returns.iter().copied().collect(),
        };
        let json = serde_json::to_vec(&meta).map_err(|e| RlError::Checkpoint(e.to_string()))?;
        let dev = &self.device;
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        // Under a prefix of their own: they cannot shadow the trainer's.
        for (name, t) in extra {
            tensors.insert(format!("extra.{name}"), t);
        }
        for (i, p) in self.params.iter().enumerate() {
            tensors.insert(format!("param.{}", p.name), p.var.as_tensor().clone());
            tensors.insert(format!("adam.m.{}", p.name), self.adam.m[i].clone());
            tensors.insert(format!("adam.v.{}", p.name), self.adam.v[i].clone());
        }
        let [n, od, cd, _] = self.dims;
        tensors.insert(
            "env.obs".into(),
            Tensor::from_slice(&self.obs, (n, od), dev)?,
        );
        tensors.insert(
            "env.critic_obs".into(),
            Tensor::from_slice(&self.critic_obs, (n, cd), dev)?,
        );
        for (name, s) in [("actor", &self.actor_state), ("critic", &self.critic_state)] {
            if let Some(s) = s {
                tensors.insert(format!("state.{name}.h"), s.h.clone());
                tensors.insert(format!("state.{name}.c"), s.c.clone());
            }
        }
        tensors.insert(
            "__meta__".into(),
            Tensor::from_vec(json.clone(), json.len(), dev)?,
        );
        tensors.insert(
            "__blob__".into(),
            Tensor::from_vec(blob.to_vec(), blob.len(), dev)?,
        );
        let tmp = path.with_extension("tmp");
        candle_core::safetensors::save(&tensors, &tmp)?;
        std::fs::rename(&tmp, path)
            .map_err(|e| RlError::Checkpoint(format!("{}: {e}", path.display())))?;
        Ok(())
    }

    /// Restores a trainer saved by [`Trainer::save`]; `env` must have the
    /// same sizes. Returns the trainer and the caller's blob.
    pub fn load(path: &Path, env: &dyn VecEnv) -> Result<(Trainer, Vec<u8>)> {
        let (trainer, blob, _) = Trainer::load_with(path, env)?;
        Ok((trainer, blob))
    }

    /// [`Trainer::load`], also returning the tensors [`Trainer::save_with`]
    /// added, by their names.
    pub fn load_with(
        path: &Path,
        env: &dyn VecEnv,
    ) -> Result<(Trainer, Vec<u8>, HashMap<String, Tensor>)> {
        let (meta, mut t) = read_meta_and_tensors(path)?;
        let extra_names: Vec<String> = t
            .keys()
            .filter(|k| k.starts_with("extra."))
            .cloned()
            .collect();
        let extra: HashMap<String, Tensor> = extra_names
            .into_iter()
            .filter_map(|k| {
                let v = t.remove(&k)?;
                Some((k["extra.".len()..].to_string(), v))
            })
            .collect();
        let mut take = |name: &str| {
            t.remove(name).ok_or_else(|| {
                RlError::Checkpoint(format!("{}: missing tensor `{name}`", path.display()))
            })
        };
        let blob = take("__blob__")?.to_vec1::<u8>()?;
        let dtype = meta.dtype();
        let mut trainer = Trainer::new(meta.config.clone(), env, meta.seed, dtype)?;
        if trainer.dims != meta.dims {
            return Err(RlError::Checkpoint(format!(
                "environment sizes {:?} differ from the checkpoint's {:?}",
                trainer.dims, meta.dims
            )));
        }
        for i in 0..trainer.params.len() {
            let name = trainer.params[i].name.clone();
            trainer.params[i]
                .var
                .set(&take(&format!("param.{name}"))?)?;
            trainer.adam.m[i] = take(&format!("adam.m.{name}"))?;
            trainer.adam.v[i] = take(&format!("adam.v.{name}"))?;
        }
        trainer.adam.step = meta.adam_step;
        trainer.adam.lr = meta.learning_rate;
        trainer.update = meta.update;
        trainer.obs_norm = meta.obs_norm;
        trainer.critic_norm = meta.critic_norm;
        trainer.episode_returns = VecDeque::from(meta.episode_returns);
        let mut rng = ChaCha8Rng::seed_from_u64(meta.seed);
        rng.set_stream(meta.rng_stream);
        rng.set_word_pos(meta.rng_word_pos);
        trainer.rng = rng;
        trainer.obs = take("env.obs")?.flatten_all()?.to_vec1::<f32>()?;
        trainer.critic_obs = take("env.critic_obs")?.flatten_all()?.to_vec1::<f32>()?;
        if trainer.actor_state.is_some() {
            trainer.actor_state = Some(LstmState {
                h: take("state.actor.h")?,
                c: take("state.actor.c")?,
            });
            trainer.critic_state = Some(LstmState {
                h: take("state.critic.h")?,
                c: take("state.critic.c")?,
            });
        }
        Ok((trainer, blob, extra))
    }
}
