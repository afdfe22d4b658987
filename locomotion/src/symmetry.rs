//! The task's left–right mirror (reflection through the sagittal plane,
//! y → −y), for symmetry-augmented PPO (`rl::ppo::SymmetryConfig`).
//!
//! Not in the paper: its policies walk symmetrically (gait symmetry
//! 0.93–0.98, Sec. V-A) without it. A planar G1 trained with plain PPO
//! learns a lopsided skip instead (`experiments/scales/sagittal.toml` gives the
//! measurements), and rsl_rl ships exactly this mechanism for it: the mirror
//! of every state and action enters the update.
//!
//! Under the reflection a vector v maps to (v_x, −v_y, v_z) and a
//! pseudovector (an angular velocity) to (−ω_x, ω_y, −ω_z); a command
//! (v_x*, v_y*, ω_z*) to (v_x*, −v_y*, −ω_z*). A left joint maps to its
//! right twin (and back), a joint without a twin (the waist) to itself; its
//! angle keeps or flips its sign as the reflected axis runs along or
//! against the twin's axis (pitch joints keep it, roll and yaw flip it).

use rl::SignedPermutation;
use sim::model::ActuatorModel;

/// The actuators' mirror: twin by `left_`/`right_` name, sign by axis.
/// None when a joint has no twin or the twin's axis is not the reflected one.
pub fn joint_mirror(actuators: &[ActuatorModel]) -> Option<SignedPermutation> {
    let twin_name = |n: &str| {
        n.strip_prefix("left_")
            .map(|r| format!("right_{r}"))
            .or_else(|| n.strip_prefix("right_").map(|r| format!("left_{r}")))
    };
    let mut source = Vec::with_capacity(actuators.len());
    let mut sign = Vec::with_capacity(actuators.len());
    for a in actuators {
        let j = match twin_name(&a.name) {
            Some(t) => actuators.iter().position(|b| b.name == t)?,
            None => actuators.iter().position(|b| b.name == a.name)?,
        };
        let b = &actuators[j];
        // Reflected axis of a, as a pseudovector: −M a with M = diag(1, −1, 1).
        let reflected = [-a.axis[0], a.axis[1], -a.axis[2]];
        let dot: f64 = (0..3).map(|k| reflected[k] * b.axis[k]).sum();
        if (dot.abs() - 1.0).abs() > 1e-6 {
            return None;
        }
        source.push(j);
        sign.push(dot.signum() as f32);
    }
    Some(SignedPermutation { source, sign })
}

/// One observation frame's mirror, laid out as the task's frame: base
/// angular velocity (3), projected gravity (3), command (3), joint
/// positions, joint velocities, previous action (each by `joints`), with
/// `clock` the gait clock's (sin 2πφ, cos 2πφ), then, with `lin_vel`, the
/// critic's base linear velocity (3). Mirrored, the legs swap phases: the
/// left leg's phase becomes φ + 1/2, so both clock inputs change sign.
pub fn frame_mirror(joints: &SignedPermutation, clock: bool, lin_vel: bool) -> SignedPermutation {
    let fixed = |sign: [f32; 3]| SignedPermutation {
        source: vec![0, 1, 2],
        sign: sign.to_vec(),
    };
    let pseudovector = fixed([-1.0, 1.0, -1.0]);
    let vector = fixed([1.0, -1.0, 1.0]);
    let command = fixed([1.0, -1.0, -1.0]);
    let frame = pseudovector
        .then(&vector)
        .then(&command)
        .then(joints)
        .then(joints)
        .then(joints);
    let frame = if clock {
        frame.then(&SignedPermutation {
            source: vec![0, 1],
            sign: vec![-1.0, -1.0],
        })
    } else {
        frame
    };
    if lin_vel { frame.then(&vector) } else { frame }
}
