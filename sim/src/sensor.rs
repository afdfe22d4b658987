//! What one environment reports after each control step.

use rapier3d::prelude::{Rotation, Vector};

/// The sensor frame of one environment after a control step.
///
/// Frames: *world*; *yaw* (the yaw-aligned frame: world axes rotated by the
/// base's heading, z up); *body* (the base link's own axes).
#[derive(Clone, Debug, PartialEq)]
pub struct SensorFrame {
    /// Joint angles of the actuated joints [rad].
    pub q: Vec<f32>,
    /// Joint velocities [rad/s].
    pub qd: Vec<f32>,
    /// Torque applied during the last physics step [N m] — exactly what the
    /// simulator applied.
    pub tau: Vec<f32>,
    /// Positive mechanical work per joint over the control step, Σ [τ Δq]₊ at
    /// the physics rate [J].
    pub work_pos: Vec<f32>,
    /// Negative mechanical work per joint over the control step, Σ |min(τ Δq, 0)| [J].
    pub work_neg: Vec<f32>,
    /// Base (root link origin) position, world [m].
    pub base_pos: [f32; 3],
    /// Base orientation quaternion (x, y, z, w), world.
    pub base_quat: [f32; 4],
    /// Base heading (yaw) [rad].
    pub base_yaw: f32,
    /// Base linear velocity, world [m/s].
    pub lin_vel_world: [f32; 3],
    /// Base angular velocity, world [rad/s].
    pub ang_vel_world: [f32; 3],
    /// Base linear velocity in the yaw-aligned frame [m/s].
    pub lin_vel_yaw: [f32; 3],
    /// Base angular velocity in the yaw-aligned frame [rad/s].
    pub ang_vel_yaw: [f32; 3],
    /// Base linear velocity in the body frame [m/s].
    pub lin_vel_body: [f32; 3],
    /// Base angular velocity in the body frame [rad/s].
    pub ang_vel_body: [f32; 3],
    /// Unit direction of the environment's gravity field g̃ in the body frame.
    pub projected_gravity: [f32; 3],
    /// Per foot (left first): vertical contact force exceeds the threshold.
    pub foot_contact: Vec<bool>,
    /// Per foot: vertical floor contact force in the last physics step [N].
    pub foot_fz: Vec<f32>,
    /// Per body: net contact force (floor and self) in the last physics step [N].
    pub body_contact_force: Vec<[f32; 3]>,
    /// Per body: touching the floor in the last physics step.
    pub body_on_floor: Vec<bool>,
    /// Per body: vertical floor force in the last physics step [N].
    pub body_floor_fz: Vec<f32>,
}

impl SensorFrame {
    pub(crate) fn new(joints: usize, bodies: usize, feet: usize) -> Self {
        SensorFrame {
            q: vec![0.0; joints],
            qd: vec![0.0; joints],
            tau: vec![0.0; joints],
            work_pos: vec![0.0; joints],
            work_neg: vec![0.0; joints],
            base_pos: [0.0; 3],
            base_quat: [0.0, 0.0, 0.0, 1.0],
            base_yaw: 0.0,
            lin_vel_world: [0.0; 3],
            ang_vel_world: [0.0; 3],
            lin_vel_yaw: [0.0; 3],
            ang_vel_yaw: [0.0; 3],
            lin_vel_body: [0.0; 3],
            ang_vel_body: [0.0; 3],
            projected_gravity: [0.0, 0.0, -1.0],
            foot_contact: vec![false; feet],
            foot_fz: vec![0.0; feet],
            body_contact_force: vec![[0.0; 3]; bodies],
            body_on_floor: vec![false; bodies],
            body_floor_fz: vec![0.0; bodies],
        }
    }

    pub(crate) fn clear_contacts(&mut self) {
        self.body_contact_force.fill([0.0; 3]);
        self.body_on_floor.fill(false);
        self.body_floor_fz.fill(0.0);
    }

    pub(crate) fn set_base(
        &mut self,
        pos: Vector,
        rot: Rotation,
        v: Vector,
        w: Vector,
        gravity: Vector,
    ) {
        self.base_pos = pos.to_array();
        self.base_quat = [rot.x, rot.y, rot.z, rot.w];
        // Heading: the yaw of the body x axis projected on the floor.
        let fwd = rot * Vector::X;
        let yaw = fwd.y.atan2(fwd.x);
        self.base_yaw = yaw;
        let yaw_rot = Rotation::from_rotation_z(yaw);
        let inv_yaw = yaw_rot.inverse();
        let inv = rot.inverse();
        self.lin_vel_world = v.to_array();
        self.ang_vel_world = w.to_array();
        self.lin_vel_yaw = (inv_yaw * v).to_array();
        self.ang_vel_yaw = (inv_yaw * w).to_array();
        self.lin_vel_body = (inv * v).to_array();
        self.ang_vel_body = (inv * w).to_array();
        self.projected_gravity = (inv * gravity.normalize_or_zero()).to_array();
    }

    /// Sum of positive work over joints this control step [J].
    pub fn total_work_pos(&self) -> f32 {
        self.work_pos.iter().sum()
    }

    /// Sum of negative work (as a magnitude) over joints this control step [J].
    pub fn total_work_neg(&self) -> f32 {
        self.work_neg.iter().sum()
    }

    pub(crate) fn is_finite(&self) -> bool {
        self.q
            .iter()
            .chain(&self.qd)
            .chain(&self.tau)
            .all(|x| x.is_finite())
            && self.base_pos.iter().all(|x| x.is_finite())
            && self.lin_vel_world.iter().all(|x| x.is_finite())
    }
}
