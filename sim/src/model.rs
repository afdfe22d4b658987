//! A robot resolved for simulation: links welded into rigid bodies, the
//! actuated joints between them, colliders and contact filtering.
//!
//! Resolution happens once per robot; every environment of a batch shares
//! the resulting [`Model`].

use std::collections::{HashMap, VecDeque};

use crate::error::SimError;
use crate::math::{Inertial, Transform, V3, axis_angle};
use crate::robot::{Robot, RootMode, Shape};

/// One rigid body: a link and every link welded to it.
#[derive(Clone, Debug)]
pub struct BodyModel {
    /// Name of the body's own link (its frame is the body frame).
    pub name: String,
    /// Links welded into the body, with their frames in the body frame.
    pub links: Vec<(String, Transform)>,
    /// Mass properties in the body frame.
    pub inertial: Inertial,
    /// Colliders: description name and shape in the body frame.
    pub colliders: Vec<(String, Shape)>,
    /// Parent body (None for the root body).
    pub parent: Option<usize>,
}

/// One actuated revolute joint.
#[derive(Clone, Debug)]
pub struct ActuatorModel {
    /// Joint name.
    pub name: String,
    /// Body on the parent side.
    pub parent_body: usize,
    /// Body on the child side (its frame is the joint frame at q = 0).
    pub child_body: usize,
    /// Joint frame at q = 0 in the parent body frame.
    pub frame_in_parent: Transform,
    /// Axis in the child body frame.
    pub axis: V3,
    /// Position limits [rad].
    pub limits: (f64, f64),
    /// Torque limit [N m].
    pub effort: f64,
    /// Velocity limit [rad/s].
    pub velocity: f64,
    /// Armature [kg m²].
    pub armature: f64,
    /// PD gains.
    pub kp: f64,
    /// PD gains.
    pub kd: f64,
    /// Angle in the default pose [rad].
    pub default_q: f64,
}

/// A robot resolved into bodies and actuators.
#[derive(Clone, Debug)]
pub struct Model {
    /// Robot name (variant name where one was chosen).
    pub name: String,
    /// Rigid bodies, parents before children; body 0 is the root.
    pub bodies: Vec<BodyModel>,
    /// Actuated joints, in actuator order.
    pub actuators: Vec<ActuatorModel>,
    /// Root constraint.
    pub root: RootMode,
    /// Height of the root body origin in the default pose [m].
    pub base_height: f64,
    /// Bodies holding the feet, left first.
    pub feet: Vec<usize>,
    /// Body holding the torso link and the torso link's own inertial in
    /// that body's frame, if there is one (for added-mass randomisation).
    pub torso: Option<(usize, Inertial)>,
    /// Colliders (by description name) that touch the floor.
    pub floor_colliders: Vec<String>,
    /// Collider pairs that touch each other.
    pub self_pairs: Vec<[String; 2]>,
}

impl Model {
    /// Resolves a robot: welds every link whose joint is locked into its
    /// parent's body and keeps the actuated joints between bodies.
    pub fn resolve(robot: &Robot) -> Result<Model, SimError> {
        let d = &robot.description;
        let lock = d.pose_angles(robot.lock_pose())?;
        let default = d.pose_angles(&d.default_pose)?;
        let base_height = d.poses[&d.default_pose].base_height;
        let links: HashMap<&str, Inertial> = d
            .links
            .iter()
            .map(|l| (l.name.as_str(), l.inertial()))
            .collect();

        let mut bodies = vec![BodyModel {
            name: d.root.clone(),
            links: vec![(d.root.clone(), Transform::IDENTITY)],
            inertial: links[d.root.as_str()],
            colliders: Vec::new(),
            parent: None,
        }];
        // link -> (body, link frame in body frame)
        let mut placed: HashMap<String, (usize, Transform)> = HashMap::new();
        placed.insert(d.root.clone(), (0, Transform::IDENTITY));
        let mut actuators = Vec::new();
        let mut queue = VecDeque::from([d.root.clone()]);
        while let Some(parent) = queue.pop_front() {
            let (pbody, pframe) = placed[&parent];
            for (ji, j) in d
                .joints
                .iter()
                .enumerate()
                .filter(|(_, j)| j.parent == parent)
            {
                let origin = pframe.then(&j.origin());
                if robot.variant.active_joints.contains(&j.name) {
                    let b = bodies.len();
                    bodies.push(BodyModel {
                        name: j.child.clone(),
                        links: vec![(j.child.clone(), Transform::IDENTITY)],
                        inertial: links[j.child.as_str()],
                        colliders: Vec::new(),
                        parent: Some(pbody),
                    });
                    placed.insert(j.child.clone(), (b, Transform::IDENTITY));
                    actuators.push((
                        ji,
                        ActuatorModel {
                            name: j.name.clone(),
                            parent_body: pbody,
                            child_body: b,
                            frame_in_parent: origin,
                            axis: j.axis,
                            limits: (j.lower, j.upper),
                            effort: j.effort,
                            velocity: j.velocity,
                            armature: j.armature,
                            kp: j.kp,
                            kd: j.kd,
                            default_q: default[ji],
                        },
                    ));
                } else {
                    let frame = origin.then(&Transform {
                        rot: axis_angle(j.axis, lock[ji]),
                        pos: [0.0; 3],
                    });
                    let body = &mut bodies[pbody];
                    body.inertial = body
                        .inertial
                        .combined(&links[j.child.as_str()].transformed(&frame));
                    body.links.push((j.child.clone(), frame));
                    placed.insert(j.child.clone(), (pbody, frame));
                }
                queue.push_back(j.child.clone());
            }
        }
        // Keep the description's actuator order, not the traversal's.
        actuators.sort_by_key(|(ji, _)| *ji);
        let actuators: Vec<ActuatorModel> = actuators.into_iter().map(|(_, a)| a).collect();

        for c in &d.colliders {
            let (b, frame) = placed[&c.link];
            bodies[b]
                .colliders
                .push((c.name.clone(), c.shape.transformed(&frame)));
        }
        let feet = d.feet.iter().map(|f| placed[f].0).collect();
        let torso = placed
            .get("torso_link")
            .map(|(b, frame)| (*b, links["torso_link"].transformed(frame)));
        let self_pairs = if robot.variant.self_collisions {
            d.contacts.self_pairs.clone()
        } else {
            Vec::new()
        };
        Ok(Model {
            name: robot.name.clone(),
            bodies,
            actuators,
            root: robot.variant.root,
            base_height,
            feet,
            torso,
            floor_colliders: d.contacts.floor.clone(),
            self_pairs,
        })
    }

    /// Every actuator's default angle (the home pose), as the joint
    /// targets `Env::step` takes: the targets that hold the robot standing.
    pub fn default_targets(&self) -> Vec<f32> {
        self.actuators.iter().map(|a| a.default_q as f32).collect()
    }

    /// Total mass of the bodies [kg].
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.inertial.mass).sum()
    }

    /// Forward kinematics: every body's frame in the root body's frame at
    /// actuator angles `q` (actuator order; locked joints at their pose).
    /// Bodies are ordered parents first, so one pass suffices.
    pub fn body_frames(&self, q: &[f64]) -> Result<Vec<Transform>, SimError> {
        if q.len() != self.actuators.len() {
            return Err(SimError::invalid(
                "q",
                format!(
                    "{} joint angles for {} actuators",
                    q.len(),
                    self.actuators.len()
                ),
            ));
        }
        let mut frames = vec![Transform::IDENTITY; self.bodies.len()];
        let mut joint_of = vec![None; self.bodies.len()];
        for (i, a) in self.actuators.iter().enumerate() {
            joint_of[a.child_body] = Some(i);
        }
        for b in 1..self.bodies.len() {
            let (Some(parent), Some(i)) = (self.bodies[b].parent, joint_of[b]) else {
                continue;
            };
            let a = &self.actuators[i];
            let joint = a.frame_in_parent.then(&Transform {
                rot: axis_angle(a.axis, q[i]),
                pos: [0.0; 3],
            });
            frames[b] = frames[parent].then(&joint);
        }
        Ok(frames)
    }

    /// The body holding link `name` and the link's frame in that body.
    pub fn link(&self, name: &str) -> Option<(usize, Transform)> {
        self.bodies.iter().enumerate().find_map(|(b, body)| {
            body.links
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, frame)| (b, *frame))
        })
    }
}
