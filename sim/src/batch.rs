//! N environments stepped in parallel.

use std::sync::Arc;

use rayon::prelude::*;

use crate::env::{Env, Randomization, SimConfig};
use crate::error::SimError;
use crate::math::V3;
use crate::model::Model;
use crate::robot::Robot;
use crate::sensor::SensorFrame;

/// A batch of environments of one robot, stepped in parallel with rayon.
///
/// Environment `i` draws its randomisation from stream `i` of the batch
/// seed, and each environment is its own rapier world stepped on one
/// thread, so results depend on the seed only — not on the thread count or
/// on which thread ran which environment.
pub struct Batch {
    envs: Vec<Env>,
    pool: rayon::ThreadPool,
    model: Arc<Model>,
}

impl Batch {
    /// Builds `n` environments of `robot` on `threads` worker threads.
    pub fn new(
        robot: &Robot,
        config: SimConfig,
        randomization: Randomization,
        n: usize,
        seed: u64,
        threads: usize,
    ) -> Result<Batch, SimError> {
        if n == 0 {
            return Err(SimError::invalid("envs", "must be at least 1"));
        }
        if threads == 0 {
            return Err(SimError::invalid("threads", "must be at least 1"));
        }
        let model = Arc::new(Model::resolve(robot)?);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SimError::invalid("threads", e.to_string()))?;
        let envs = pool.install(|| {
            (0..n)
                .into_par_iter()
                .map(|i| {
                    Env::new(
                        model.clone(),
                        config.clone(),
                        randomization.clone(),
                        seed,
                        i as u64,
                    )
                })
                .collect::<Result<Vec<_>, _>>()
        })?;
        Ok(Batch { envs, pool, model })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether the batch is empty (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Actuated joints per environment.
    pub fn num_actuators(&self) -> usize {
        self.model.actuators.len()
    }

    /// The resolved model shared by all environments.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The resolved model, shared (for callers that keep it).
    pub fn shared_model(&self) -> Arc<Model> {
        self.model.clone()
    }

    /// Environment `i`.
    pub fn env(&self, i: usize) -> &Env {
        &self.envs[i]
    }

    /// One environment, mutably (to reset it, set its gravity, push it).
    pub fn env_mut(&mut self, i: usize) -> &mut Env {
        &mut self.envs[i]
    }

    /// Sensor frames of all environments.
    pub fn frames(&self) -> impl Iterator<Item = &SensorFrame> {
        self.envs.iter().map(Env::frame)
    }

    /// Sets environment `i`'s gravity field g̃.
    pub fn set_gravity(&mut self, i: usize, g: V3) {
        self.envs[i].set_gravity(g);
    }

    /// Steps every environment one control step. `targets` holds
    /// `len() × num_actuators()` joint-position targets, environment-major.
    pub fn step(&mut self, targets: &[f32]) -> Result<(), SimError> {
        let n = self.num_actuators();
        if targets.len() != n * self.envs.len() {
            return Err(SimError::invalid(
                "targets",
                format!(
                    "expected {} values ({} envs × {n} joints), got {}",
                    n * self.envs.len(),
                    self.envs.len(),
                    targets.len()
                ),
            ));
        }
        let step = |(i, (env, t)): (usize, (&mut Env, &[f32]))| {
            env.step(t).map(|_| ()).map_err(|e| match e {
                SimError::Diverged { what, .. } => SimError::Diverged { env: i, what },
                other => other,
            })
        };
        // With one worker thread or one environment there is nothing to run
        // in parallel, and handing the step to the pool and back costs more
        // than a planar G1's whole control step (`pdwlab bench sim`, one
        // thread: 154 µs per control step through the pool, 30 µs without,
        // on the 2-core machine). Each environment is stepped on its own
        // either way, so the results are the same.
        if self.pool.current_num_threads() == 1 || self.envs.len() == 1 {
            return self
                .envs
                .iter_mut()
                .zip(targets.chunks(n))
                .enumerate()
                .try_for_each(step);
        }
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(targets.par_chunks(n))
                .enumerate()
                .try_for_each(step)
        })
    }

    /// Runs `f` on the batch's thread pool (so callers can parallelise their
    /// own per-environment work with the same thread count).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(f)
    }
}
