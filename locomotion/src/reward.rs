//! The reward: r^base, the 14 terms of table `tab:impl_basereward`, and the
//! PDW-inspired terms of Sec. III-C, each × σ(k). The reward manager forms
//! r_t = Δt Σ_i w_i f_i(s_t, a_t) (note under tab:impl_ppo), so the weights
//! here are the table's raw coefficients.

use serde::Serialize;

/// Tracking-kernel width σ of terms 1–2 (tab:impl_basereward: 0.5).
pub const TRACKING_SIGMA: f64 = 0.5;
/// Contact-force threshold of term 14 [N].
pub const CONTACT_FORCE: f64 = 1.0;
/// Translational dead zone [m/s] (Sec. IV-C); also the stand-still test of κ(c).
pub const DEAD_ZONE_V: f64 = 0.1;
/// Yaw-rate dead zone [rad/s].
pub const DEAD_ZONE_W: f64 = 0.05;

/// Which group a term belongs to (the paper's grouping of r^base, Sec. III-A).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Linear- and angular-velocity tracking (1–2).
    Tracking,
    /// Alive bonus, base angular velocity, orientation (3–5): body stability.
    Stability,
    /// Joint velocity, acceleration, limits (6, 7, 9): joint motion.
    JointMotion,
    /// Action rate (8): smoothness.
    Smoothness,
    /// Arm, waist and hip posture (11–13).
    Posture,
    /// Undesired contacts (14).
    Contacts,
    /// Energy (10): actuator effort.
    Effort,
    /// The PDW-inspired terms, × σ(k).
    Pdw,
}

/// One reward term of r^base (mjlab style): its name as logged, group,
/// weight w_i and f_i. Adding a term is one row here and one function below.
#[derive(Clone, Copy, Debug)]
pub struct Term {
    /// Name in the training log.
    pub name: &'static str,
    /// Group.
    pub group: Group,
    /// Raw weight w_i (before Δt).
    pub weight: f64,
    /// f_i(s_t, a_t), unweighted.
    pub f: fn(&StepState) -> f64,
}

/// The 14 baseline terms of tab:impl_basereward, in the table's order.
pub const BASE_TERMS: [Term; 14] = [
    Term {
        name: "lin_vel_tracking",
        group: Group::Tracking,
        weight: 1.0,
        f: lin_vel_tracking,
    },
    Term {
        name: "ang_vel_tracking",
        group: Group::Tracking,
        weight: 1.0,
        f: ang_vel_tracking,
    },
    Term {
        name: "alive",
        group: Group::Stability,
        weight: 0.15,
        f: alive,
    },
    Term {
        name: "base_ang_vel_xy",
        group: Group::Stability,
        weight: -0.05,
        f: base_ang_vel_xy,
    },
    Term {
        name: "base_orientation",
        group: Group::Stability,
        weight: -1.0,
        f: base_orientation,
    },
    Term {
        name: "joint_vel",
        group: Group::JointMotion,
        weight: -1e-3,
        f: joint_vel,
    },
    Term {
        name: "joint_acc",
        group: Group::JointMotion,
        weight: -2.5e-7,
        f: joint_acc,
    },
    Term {
        name: "action_rate",
        group: Group::Smoothness,
        weight: -0.05,
        f: action_rate,
    },
    Term {
        name: "joint_limits",
        group: Group::JointMotion,
        weight: -5.0,
        f: joint_limits,
    },
    Term {
        name: "energy",
        group: Group::Effort,
        weight: -2e-5,
        f: energy,
    },
    Term {
        name: "arm_posture",
        group: Group::Posture,
        weight: -0.1,
        f: arm_posture,
    },
    Term {
        name: "waist_posture",
        group: Group::Posture,
        weight: -1.0,
        f: waist_posture,
    },
    Term {
        name: "hip_posture",
        group: Group::Posture,
        weight: -1.0,
        f: hip_posture,
    },
    Term {
        name: "undesired_contacts",
        group: Group::Contacts,
        weight: -1.0,
        f: undesired_contacts,
    },
];

/// Position of term 1 (linear-velocity tracking) in [`BASE_TERMS`]: its
/// kernel's episode mean is the walking criterion's tracking measure.
pub const LIN_VEL_TRACKING: usize = 0;

/// Joint groups of the posture terms (tab:impl_basereward note).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointGroup {
    /// Shoulder, elbow, wrist.
    Arm,
    /// Waist joints.
    Waist,
    /// Hip roll and hip yaw.
    HipRollYaw,
    /// Everything else (hip pitch, knee, ankle).
    Other,
}

impl JointGroup {
    /// The group of a G1 joint, by name.
    pub fn of(joint: &str) -> JointGroup {
        if joint.contains("shoulder") || joint.contains("elbow") || joint.contains("wrist") {
            JointGroup::Arm
        } else if joint.contains("waist") {
            JointGroup::Waist
        } else if joint.contains("hip_roll") || joint.contains("hip_yaw") {
            JointGroup::HipRollYaw
        } else {
            JointGroup::Other
        }
    }
}

/// κ(c): 2 under a near-zero command (‖c_v‖ < 0.1 m/s and |ω*| < 0.05 rad/s), else 1.
pub fn stand_still_boost(cmd: [f64; 3]) -> f64 {
    if cmd[0].hypot(cmd[1]) < DEAD_ZONE_V && cmd[2].abs() < DEAD_ZONE_W {
        2.0
    } else {
        1.0
    }
}

/// Everything one step's reward is computed from.
#[derive(Clone, Debug, Default)]
pub struct StepState<'a> {
    /// Command (v_x*, v_y*, ω_z*) in the yaw-aligned frame.
    pub cmd: [f64; 3],
    /// Base linear velocity in the yaw-aligned frame.
    pub lin_vel_yaw: [f64; 3],
    /// Base angular velocity, body frame.
    pub ang_vel_body: [f64; 3],
    /// Base yaw rate (world z).
    pub yaw_rate: f64,
    /// Nominal gravity direction in the body frame.
    pub gravity_body: [f64; 3],
    /// Joint positions, velocities, previous-step velocities, torques.
    pub q: &'a [f32],
    /// Joint velocities.
    pub qd: &'a [f32],
    /// Joint velocities of the previous control step.
    pub qd_prev: &'a [f32],
    /// Applied joint torques.
    pub tau: &'a [f32],
    /// This action and the previous one.
    pub action: &'a [f32],
    /// The previous action.
    pub action_prev: &'a [f32],
    /// Default joint positions q̄.
    pub q_default: &'a [f32],
    /// Joint limits (lower, upper).
    pub limits: &'a [(f32, f32)],
    /// Joint groups.
    pub groups: &'a [JointGroup],
    /// Net contact force magnitude per body [N].
    pub body_force: &'a [f64],
    /// Bodies that term 14 ignores (the ankles).
    pub contact_exempt: &'a [bool],
    /// Foot contact indicators χ (left, right).
    pub feet_contact: [bool; 2],
    /// Per foot, how long it has been in its current mode (in contact, or
    /// in the air) [s], for [`feet_air_time`].
    pub feet_mode_time: [f64; 2],
    /// The left leg's gait-clock phase φ ∈ [0, 1) after this step, for
    /// [`gait_contact`] (None without a clock).
    pub clock_phase: Option<f64>,
    /// The step ended the episode in a terminal state.
    pub terminated: bool,
    /// Control period Δt [s].
    pub dt: f64,
}

/// The PDW terms' settings for this step (σ and whether each is on).
#[derive(Clone, Copy, Debug, Default)]
pub struct PdwSettings {
    /// σ(k).
    pub sigma: f64,
    /// w_PW, or 0 when the term is off.
    pub pw_weight: f64,
    /// w_VB, or 0 when off.
    pub vb_weight: f64,
    /// v_min.
    pub vb_v_min: f64,
    /// The band's upper bound, absolute (m/s) or relative (η_VB).
    pub vb_cap: f64,
    /// Whether the cap is η_VB s* (true) or absolute (false).
    pub vb_cap_relative: bool,
    /// w_air, or 0 when off.
    pub air_weight: f64,
    /// v_thr.
    pub air_v_thr: f64,
}

fn sq(x: f64) -> f64 {
    x * x
}

/// f_i of the 14 baseline terms (unweighted, before Δt), in table order.
pub fn base_terms(s: &StepState) -> [f64; 14] {
    BASE_TERMS.map(|t| (t.f)(s))
}

// The f_i of tab:impl_basereward, one per row. Sums run over the joints in
// the model's order (the order fixes the floating-point result).

/// Σ over the joints of `per_joint(j)`.
fn joint_sum(s: &StepState, per_joint: impl Fn(usize) -> f64) -> f64 {
    let mut acc = 0.0;
    for j in 0..s.q.len() {
        acc += per_joint(j);
    }
    acc
}

/// Σ |q_j − q̄_j| over the joints of one posture group (terms 11–13).
fn posture(s: &StepState, group: JointGroup) -> f64 {
    let mut acc = 0.0;
    for j in 0..s.q.len() {
        if s.groups[j] == group {
            acc += (s.q[j] as f64 - s.q_default[j] as f64).abs();
        }
    }
    acc
}

/// 1: exp(−‖c_v − v_xy‖² / σ²).
fn lin_vel_tracking(s: &StepState) -> f64 {
    let lin_err = sq(s.cmd[0] - s.lin_vel_yaw[0]) + sq(s.cmd[1] - s.lin_vel_yaw[1]);
    (-lin_err / sq(TRACKING_SIGMA)).exp()
}

/// 2: exp(−(ω* − ω_z)² / σ²).
fn ang_vel_tracking(s: &StepState) -> f64 {
    (-sq(s.cmd[2] - s.yaw_rate) / sq(TRACKING_SIGMA)).exp()
}

/// 3: 1 unless the step is terminal.
fn alive(s: &StepState) -> f64 {
    if s.terminated { 0.0 } else { 1.0 }
}

/// 4: ω_x² + ω_y².
fn base_ang_vel_xy(s: &StepState) -> f64 {
    sq(s.ang_vel_body[0]) + sq(s.ang_vel_body[1])
}

/// 5: g_x² + g_y² of the projected gravity.
fn base_orientation(s: &StepState) -> f64 {
    sq(s.gravity_body[0]) + sq(s.gravity_body[1])
}

/// 6: Σ q̇_j².
fn joint_vel(s: &StepState) -> f64 {
    joint_sum(s, |j| sq(s.qd[j] as f64))
}

/// 7: Σ q̈_j², q̈ by finite difference over Δt.
fn joint_acc(s: &StepState) -> f64 {
    joint_sum(s, |j| sq((s.qd[j] as f64 - s.qd_prev[j] as f64) / s.dt))
}

/// 8: κ(c) Σ (a_j − a_j,prev)².
fn action_rate(s: &StepState) -> f64 {
    let rate = joint_sum(s, |j| sq(s.action[j] as f64 - s.action_prev[j] as f64));
    rate * stand_still_boost(s.cmd)
}

/// 9: Σ how far each joint is past its limits.
fn joint_limits(s: &StepState) -> f64 {
    joint_sum(s, |j| {
        let (q, (lo, hi)) = (s.q[j] as f64, s.limits[j]);
        (lo as f64 - q).max(0.0) + (q - hi as f64).max(0.0)
    })
}

/// 10: Σ |τ_j| |q̇_j|.
fn energy(s: &StepState) -> f64 {
    joint_sum(s, |j| (s.tau[j] as f64).abs() * (s.qd[j] as f64).abs())
}

/// 11: κ(c) Σ_arm |q − q̄|.
fn arm_posture(s: &StepState) -> f64 {
    stand_still_boost(s.cmd) * posture(s, JointGroup::Arm)
}

/// 12: κ(c) Σ_waist |q − q̄|.
fn waist_posture(s: &StepState) -> f64 {
    stand_still_boost(s.cmd) * posture(s, JointGroup::Waist)
}

/// 13: κ(c) Σ_hip roll, yaw |q − q̄|.
fn hip_posture(s: &StepState) -> f64 {
    stand_still_boost(s.cmd) * posture(s, JointGroup::HipRollYaw)
}

/// 14: bodies other than the exempt ones pressed by more than 1 N.
fn undesired_contacts(s: &StepState) -> f64 {
    s.body_force
        .iter()
        .zip(s.contact_exempt)
        .filter(|(force, exempt)| !**exempt && **force > CONTACT_FORCE)
        .count() as f64
}

/// One PDW-inspired term of Sec. III-C: its name as logged and its value,
/// already weighted by the condition's w and × σ(k) (zero when it is off).
#[derive(Clone, Copy, Debug)]
pub struct PdwTerm {
    /// Name in the training log.
    pub name: &'static str,
    /// The term's reward before Δt.
    pub f: fn(&StepState, &PdwSettings) -> f64,
}

/// The PDW terms in the order they are logged, after the baseline terms.
pub const PDW_TERMS: [PdwTerm; 3] = [
    PdwTerm {
        name: "positive_work",
        f: positive_work,
    },
    PdwTerm {
        name: "velocity_band",
        f: velocity_band,
    },
    PdwTerm {
        name: "bilateral_flight",
        f: bilateral_flight,
    },
];

/// Number of logged terms: 14 baseline + 3 PDW + the two gait terms.
pub const NUM_TERMS: usize = BASE_TERMS.len() + PDW_TERMS.len() + GAIT_TERMS.len();

/// The gait terms' names in the training log: [`feet_air_time`] and
/// [`gait_contact`], in that order.
pub const GAIT_TERMS: [&str; 2] = ["feet_air_time", "gait_contact"];

/// A gait term that is not in the paper, for scales too short for a 3-D
/// robot to find a gait from r^base alone (the `air_time_reward` scale
/// key; weight 0, off, at the paper's scale): Isaac Lab's
/// `feet_air_time_positive_biped`, which its G1 velocity tasks use with
/// weight 0.75 and threshold 0.4 s.
///
/// Also the gait clock of Unitree's G1 training (`unitree_rl_gym`; the
/// `gait_clock_period` and `gait_contact_reward` scale keys, off at the
/// paper's scale, on at the sagittal laptop scale): a phase the policy
/// observes and a term for feet that keep to it ([`gait_contact`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GaitShaping {
    /// Its weight w (0: off).
    pub weight: f64,
    /// The mode time it saturates at [s].
    pub threshold: f64,
    /// The gait clock's period [s] (0: no clock).
    pub clock_period: f64,
    /// The weight of [`gait_contact`] (0: off).
    pub contact_weight: f64,
}

impl GaitShaping {
    /// Whether there is a gait clock (the policy observes it).
    pub fn has_clock(&self) -> bool {
        self.clock_period > 0.0
    }

    /// The left leg's phase φ ∈ [0, 1) at episode time `t` [s] (the right
    /// leg's is φ + 1/2), or None without a clock.
    pub fn clock_phase(&self, t: f64) -> Option<f64> {
        self.has_clock()
            .then(|| (t / self.clock_period).rem_euclid(1.0))
    }
}

/// The fraction of a leg's clock period spent in stance (unitree_rl_gym).
pub const CLOCK_STANCE: f64 = 0.55;

/// w Σ_legs 1[contact = (φ_leg < 0.55)], φ_L = φ, φ_R = φ + 1/2
/// (unitree_rl_gym's G1 `contact` term): each foot is rewarded for being on
/// the floor in its stance phase and off it in its swing phase. Weighted,
/// before Δt; 0 without a clock phase.
pub fn gait_contact(s: &StepState, g: &GaitShaping) -> f64 {
    let Some(phase) = s.clock_phase else {
        return 0.0;
    };
    if g.contact_weight == 0.0 {
        return 0.0;
    }
    let legs = [phase, (phase + 0.5).rem_euclid(1.0)];
    let kept = legs
        .iter()
        .zip(s.feet_contact)
        .filter(|(p, c)| (**p < CLOCK_STANCE) == *c)
        .count();
    g.contact_weight * kept as f64
}

/// w · min(T, min over feet of 1[single stance] t_mode) · 1[‖c_xy‖ > 0.1]:
/// in single stance, the shorter of the stance foot's contact time and the
/// swing foot's air time, capped at T; nothing in double stance or flight,
/// nor under a translational command in the dead zone (Isaac Lab's
/// `feet_air_time_positive_biped`). Weighted, before Δt.
pub fn feet_air_time(s: &StepState, g: &GaitShaping) -> f64 {
    let single_stance = s.feet_contact[0] != s.feet_contact[1];
    if g.weight == 0.0 || !single_stance || s.cmd[0].hypot(s.cmd[1]) <= DEAD_ZONE_V {
        return 0.0;
    }
    g.weight
        * s.feet_mode_time[0]
            .min(s.feet_mode_time[1])
            .min(g.threshold)
}

/// The PDW terms' values r^PW, r^VB, r^air (weighted and × σ, before Δt).
pub fn pdw_terms(s: &StepState, p: &PdwSettings) -> [f64; 3] {
    PDW_TERMS.map(|t| (t.f)(s, p))
}

/// r^PW = −w_PW σ Σ_j [τ_j q̇_j]₊ (Sec. III-C).
fn positive_work(s: &StepState, p: &PdwSettings) -> f64 {
    if p.pw_weight > 0.0 {
        let pos: f64 = s
            .tau
            .iter()
            .zip(s.qd)
            .map(|(t, v)| (*t as f64 * *v as f64).max(0.0))
            .sum();
        -p.pw_weight * p.sigma * pos
    } else {
        0.0
    }
}

/// r^VB = w_VB σ 1[v_min ≤ v · ĉ ≤ cap], stationary commands excluded.
fn velocity_band(s: &StepState, p: &PdwSettings) -> f64 {
    let speed = s.cmd[0].hypot(s.cmd[1]);
    if p.vb_weight > 0.0 && speed >= DEAD_ZONE_V {
        let along = (s.lin_vel_yaw[0] * s.cmd[0] + s.lin_vel_yaw[1] * s.cmd[1]) / speed;
        let cap = if p.vb_cap_relative {
            p.vb_cap * speed
        } else {
            p.vb_cap
        };
        if along >= p.vb_v_min && along <= cap {
            p.vb_weight * p.sigma
        } else {
            0.0
        }
    } else {
        0.0
    }
}

/// r^air = −w_air σ 1[χ_L = 0 ∧ χ_R = 0] 1[s* < v_thr].
fn bilateral_flight(s: &StepState, p: &PdwSettings) -> f64 {
    let speed = s.cmd[0].hypot(s.cmd[1]);
    if p.air_weight > 0.0 && !s.feet_contact[0] && !s.feet_contact[1] && speed < p.air_v_thr {
        -p.air_weight * p.sigma
    } else {
        0.0
    }
}

/// One step's reward r_t = Δt Σ w_i f_i, and each term's contribution to it
/// (weighted, × Δt), baseline terms first, then the three PDW terms, then
/// the gait term.
pub fn reward(s: &StepState, p: &PdwSettings, g: &GaitShaping) -> (f64, [f64; NUM_TERMS]) {
    combine(s.dt, &base_terms(s), &pdw_terms(s, p), gait_terms(s, g))
}

/// The gait terms [`feet_air_time`] and [`gait_contact`] (weighted, before Δt).
pub fn gait_terms(s: &StepState, g: &GaitShaping) -> [f64; 2] {
    [feet_air_time(s, g), gait_contact(s, g)]
}

/// [`reward`] from terms already evaluated: `base` from [`base_terms`] (raw
/// f_i), `pdw` from [`pdw_terms`] and `gait` from [`feet_air_time`] and
/// [`gait_contact`] (already weighted).
pub fn combine(
    dt: f64,
    base: &[f64; 14],
    pdw: &[f64; 3],
    gait: [f64; 2],
) -> (f64, [f64; NUM_TERMS]) {
    let mut parts = [0.0; NUM_TERMS];
    let (base_parts, rest) = parts.split_at_mut(BASE_TERMS.len());
    let (pdw_parts, gait_parts) = rest.split_at_mut(PDW_TERMS.len());
    for ((part, t), f) in base_parts.iter_mut().zip(&BASE_TERMS).zip(base) {
        *part = dt * t.weight * f;
    }
    for (part, v) in pdw_parts.iter_mut().zip(pdw) {
        *part = dt * v;
    }
    for (part, v) in gait_parts.iter_mut().zip(gait) {
        *part = dt * v;
    }
    (parts.iter().sum(), parts)
}

/// Names of all logged terms in [`reward`]'s order.
pub fn term_names() -> [&'static str; NUM_TERMS] {
    let mut out = [""; NUM_TERMS];
    let names = BASE_TERMS.iter().map(|t| t.name);
    for (slot, name) in out.iter_mut().zip(
        names
            .chain(PDW_TERMS.iter().map(|t| t.name))
            .chain(GAIT_TERMS),
    ) {
        *slot = name;
    }
    out
}
