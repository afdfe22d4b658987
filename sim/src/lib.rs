//! # sim — the G1 in rapier3d
//!
//! Owns the robot description ([`robot`], [`urdf`]) and its simulation. The
//! rest of pdwlab never names a rapier type: it sees a [`Robot`], builds a
//! [`Batch`] of environments from it, steps the batch with joint-position
//! targets and reads one [`SensorFrame`] per environment per control step.
//!
//! Invariants: `sim` knows nothing of rewards, learning, SQL or HTTP; the
//! torque it reports is the torque it applied.
#![deny(missing_docs)]

pub mod error;
pub mod math;
pub mod robot;
pub mod urdf;

pub use error::SimError;
pub use robot::{Robot, RobotDescription, RootMode};
pub mod batch;
pub mod env;
pub mod mjcf;
pub mod model;
mod planar;
mod rapier_world;
pub mod sensor;

pub use batch::Batch;
pub use env::{Engine, Env, Randomization, SimConfig, tilted_gravity};
pub use model::Model;
pub use sensor::SensorFrame;
