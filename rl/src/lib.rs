//! # rl — PPO with MLP and LSTM policies in candle
//!
//! The trainer sees environments only through [`VecEnv`] (observations,
//! privileged critic observations, rewards, terminations, time-outs for N
//! environments at once) and knows nothing of robots or HTTP.
//!
//! - [`nets`]: MLP (ELU) and LSTM + MLP head; actor and critic each have their own.
//!   The LSTM runs as one hand-written op per sequence (`lstm_op`), forward and
//!   back-propagation through time, on gemm with its AVX-512 kernels.
//! - [`ppo`]: rollout → GAE → clipped-surrogate epochs with the KL-adaptive
//!   learning rate, as rsl_rl; defaults are the paper's table `tab:impl_ppo`.
//! - [`checkpoint`]: the whole trainer state, so a resumed run continues bit for bit.
//! - [`pendulum`]: gymnasium's Pendulum-v1 (and its no-velocity variant) for learning checks.
//! - [`history`]: observation stacking (the paper stacks the last 5 control steps).
//! - [`onnx`]: a trained actor as an ONNX model for the robot side.
//!
//! Same seed, same inputs, same thread count → bit-identical training.
#![deny(missing_docs)]

pub mod adam;
pub mod amp;
pub mod checkpoint;
mod cpu;
pub mod env;
pub mod error;
mod float;
pub mod fused;
pub mod history;
mod lstm_op;
pub mod nets;
pub mod normalizer;
pub mod onnx;
pub mod pendulum;
pub mod policy;
pub mod ppo;

pub use env::{Mirror, SignedPermutation, StepOutput, VecEnv};
pub use error::{Result, RlError};
pub use nets::Arch;
pub use policy::Policy;
pub use ppo::{PpoConfig, Trainer, UpdateStats};
