//! # locomotion — the PDW-guided velocity task
//!
//! The task of the paper on top of [`sim`] and [`rl`]: velocity commands,
//! observations and actions ([`task`]); the baseline reward and the
//! PDW-inspired terms ([`reward`]); the curriculum schedule and the
//! tilted-gravity field ([`curriculum`]); command sampling ([`command`]);
//! studies, conditions and scales as data ([`spec`]); and the run loop that
//! trains and evaluates one (condition, seed, scale) ([`run`]); the
//! left–right mirror of observations and actions ([`symmetry`]); what the
//! robot side needs with an exported policy ([`deploy`]); hardware traversal
//! logs and the distance they covered, recovered from onboard sensing ([`hardware`]);
//! one evaluation episode's poses for looking at the gait ([`gait`]), and
//! in full for a rerun recording ([`rollout`]).
//!
//! Every formula cites the paper's equation or table it implements.
#![deny(missing_docs)]

pub mod amp;
pub mod command;
pub mod curriculum;
pub mod deploy;
pub mod episode;
pub mod error;
pub mod gait;
pub mod hardware;
pub mod metrics;
pub mod reward;
pub mod rollout;
pub mod run;
pub mod spec;
pub mod stride;
pub mod symmetry;
pub mod task;

pub use episode::EpisodeSummary;
pub use error::{LocoError, Result};
pub use spec::{Condition, Scale, Study};
pub use task::{LocomotionEnv, TaskOptions};
