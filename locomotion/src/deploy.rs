//! What the robot side needs besides the network: the ONNX export's
//! metadata (joints, gains, default pose, action scale, control period,
//! observation layout, provenance) and a recording of the actor's inputs
//! and outputs in simulation, against which a deployed runtime is checked.

use std::path::Path;

use rl::VecEnv;
use serde::{Deserialize, Serialize};

use crate::error::{LocoError, Result};
use crate::run::{Protocol, RunDir, RunSpec};
use crate::task::{ACTION_SCALE, observation_terms};

fn list<T: ToString>(values: impl IntoIterator<Item = T>) -> String {
    values
        .into_iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// The `metadata_props` of a run's ONNX policy: comma-separated lists in
/// the policy's joint order (mjlab's convention), the control law, the
/// observation layout and where the policy came from.
pub fn policy_metadata(
    spec: &RunSpec,
    checkpoint_update: u64,
    commit: &str,
) -> Result<Vec<(String, String)>> {
    let robot = spec.robot()?;
    let model = sim::model::Model::resolve(&robot)?;
    let joints = &model.actuators;
    let config = sim::env::SimConfig::default();
    let gait = spec.gait_shaping();
    let terms = observation_terms(joints.len(), gait.has_clock());
    let mut out = vec![
        ("robot", spec.scale.robot.clone()),
        ("joint_names", list(joints.iter().map(|j| j.name.clone()))),
        (
            "default_joint_pos",
            list(joints.iter().map(|j| j.default_q)),
        ),
        // The PD law of the simulator: τ = Kp (q* − q) − Kd q̇.
        (
            "joint_stiffness",
            list(joints.iter().map(|j| j.kp * config.gain_scale as f64)),
        ),
        (
            "joint_damping",
            list(joints.iter().map(|j| j.kd * config.gain_scale as f64)),
        ),
        ("effort_limit", list(joints.iter().map(|j| j.effort))),
        ("action_scale", ACTION_SCALE.to_string()),
        (
            "action_to_target",
            "q* = default_joint_pos + action_scale * actions".into(),
        ),
        ("control_period_s", config.control_dt().to_string()),
        ("observation_names", list(terms.iter().map(|t| t.0))),
        ("observation_sizes", list(terms.iter().map(|t| t.1))),
        ("observation_history", spec.scale.history.to_string()),
        (
            "observation_layout",
            format!(
                "{} frames stacked oldest first, each frame the observation_names in order; \
                 joint_pos_rel = q − default_joint_pos; velocity_command = (v_x*, v_y*, ω_z*); \
                 the graph applies the normaliser itself",
                spec.scale.history
            ),
        ),
        ("study", spec.study.clone()),
        ("condition", spec.condition_id.clone()),
        ("seed", spec.seed.to_string()),
        ("scale", spec.scale_name.clone()),
        ("checkpoint_update", checkpoint_update.to_string()),
        ("commit", commit.to_string()),
    ];
    if gait.has_clock() {
        out.push((
            "gait_clock",
            format!(
                "gait_clock = (sin 2πφ, cos 2πφ), φ = frac(t / {}) with t the time since \
                 the controller started: 0 in its first observation, then control_period_s more \
                 each step",
                gait.clock_period
            ),
        ));
    }
    if spec.scale.arch(spec.condition.policy).is_recurrent() {
        out.push((
            "recurrent_state",
            "h_in, c_in [1, batch, H]: zeros at an episode's start, then the previous step's \
             h_out, c_out"
                .into(),
        ));
    }
    Ok(out.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

/// The actor's inputs and outputs over `steps` control steps of `envs`
/// environments at a fixed command, step-major: what a deployed runtime fed
/// the same observations must reproduce.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ActorRecording {
    /// Environments per step.
    pub envs: usize,
    /// Control steps.
    pub steps: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub action_dim: usize,
    /// Observations, `steps × envs × obs_dim`, as the environment gave them.
    pub observations: Vec<f32>,
    /// pdwlab's mean actions for them, `steps × envs × action_dim`.
    pub actions: Vec<f32>,
    /// `steps × envs`: whether env e's recurrent state was zeroed before
    /// step t (its episode began there); all false after step 0 for a
    /// feed-forward policy, which has no state.
    pub reset: Vec<bool>,
}

/// Records the actor of the run in `dir` for `steps` steps of `envs`
/// environments commanded `speed` m/s forward (nominal dynamics, the
/// evaluation's randomisation), the recurrent state carried as in
/// evaluation.
pub fn record_actor(
    dir: &Path,
    envs: usize,
    steps: usize,
    speed: f64,
    threads: usize,
) -> Result<ActorRecording> {
    let rd = RunDir::new(dir);
    let spec = rd.read_spec()?;
    if envs == 0 || steps == 0 {
        return Err(LocoError::Spec {
            at: "record".into(),
            key: if envs == 0 { "envs" } else { "steps" }.into(),
            problem: "must be at least 1".into(),
        });
    }
    let (mut env, mut policy) = crate::run::evaluation_setup(
        &spec,
        &rd,
        Protocol::FixedSpeed(speed),
        envs,
        0x0DD5,
        0,
        threads,
        false,
    )?;
    let mut rec = ActorRecording {
        envs,
        steps,
        obs_dim: policy.obs_dim(),
        action_dim: policy.action_dim(),
        observations: Vec::new(),
        actions: Vec::new(),
        reset: vec![true; envs],
    };
    let mut obs = env.observe().0;
    for step in 0..steps {
        let actions = policy.act(&obs)?;
        rec.observations.extend_from_slice(&obs);
        rec.actions.extend_from_slice(&actions);
        if step + 1 == steps {
            break;
        }
        let out = env.step(&actions)?;
        let done = out.ended();
        policy.reset_done(&done)?;
        rec.reset.extend(&done);
        obs = out.obs;
    }
    Ok(rec)
}
