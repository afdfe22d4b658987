//! The rapier engine: the robot as a rapier3d multibody on a half-space
//! floor, one `PhysicsWorld` per environment. Every robot runs here; the
//! sagittal robots can run in [`crate::planar`] instead.

use rapier3d::prelude::*;

use crate::env::{BIASED_SWEEPS, BodySetup, G, RELAX_SWEEPS, SimConfig};
use crate::error::SimError;
use crate::math::V3;
use crate::model::Model;
use crate::robot::{RootMode, Shape};
use crate::sensor::SensorFrame;

struct Actuator {
    link_id: usize,
    child: RigidBodyHandle,
    parent: RigidBodyHandle,
    axis_child: Vector,
    kp: f32,
    kd: f32,
    effort: f32,
    default_q: f32,
}

/// One environment's rapier world.
pub(crate) struct RapierWorld {
    world: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    body_mass: Vec<f32>,
    /// Offset from body origin to centre of mass, body frame (for origin velocity).
    root_com_local: Vector,
    mb: MultibodyIndex,
    root_link: usize,
    root: RootMode,
    base_height: f32,
    feet: Vec<usize>,
    actuators: Vec<Actuator>,
    /// Scratch buffers of the physics step (no allocation per step).
    scratch: Scratch,
}

/// Per-joint buffers reused by every physics step.
struct Scratch {
    q: Vec<f32>,
    q_after: Vec<f32>,
    tau_p: Vec<f32>,
    damped: Vec<bool>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Scratch {
            q: vec![0.0; n],
            q_after: vec![0.0; n],
            tau_p: vec![0.0; n],
            damped: vec![false; n],
        }
    }
}

fn v3(a: V3) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

fn rotation(m: &crate::math::M3) -> Rotation {
    // Columns of the rotation matrix.
    let c = |j: usize| Vec3::new(m[0][j] as f32, m[1][j] as f32, m[2][j] as f32);
    Rotation::from_mat3(&Mat3::from_cols(c(0), c(1), c(2))).normalize()
}

fn pose(t: &crate::math::Transform) -> Pose {
    Pose::from_parts(v3(t.pos), rotation(&t.rot))
}

/// Collision-group bit of the floor.
const GROUND: u32 = 1;
/// Collision-group bit of robot colliders that may touch the floor.
const TOUCHES_GROUND: u32 = 2;
/// Self pairs beyond the two floor bits.
const MAX_SELF_PAIRS: usize = 30;

impl RapierWorld {
    /// Builds the world in the default pose with each body's (randomised)
    /// inertial and friction from `setup`.
    pub(crate) fn new(
        model: &Model,
        config: &SimConfig,
        setup: &[BodySetup],
    ) -> Result<RapierWorld, SimError> {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -G);
        let p = &mut world.integration_parameters;
        p.dt = config.physics_dt;
        p.num_solver_iterations = config.solver_iterations;
        // No CCD: the robot moves a few mm per 5 ms step against a half-space.
        p.max_ccd_substeps = 0;
        // The contact solver's schedule of the planar engine (`BIASED_SWEEPS`):
        // without it the engines' walking gaits disagree.
        p.num_internal_pgs_iterations = BIASED_SWEEPS;
        p.num_internal_stabilization_iterations = RELAX_SWEEPS;
        p.friction_in_bias_pass = true;

        // Floor: a half-space, friction 1 combined multiplicatively with each
        // body's sampled coefficient (as Isaac Lab's terrain material does).
        let ground = world.bodies.insert(RigidBodyBuilder::fixed());
        world.colliders.insert_with_parent(
            ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
                .friction(1.0)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(InteractionGroups::new(
                    Group::from_bits_truncate(GROUND),
                    Group::from_bits_truncate(TOUCHES_GROUND),
                    InteractionTestMode::And,
                ))
                .user_data(0),
            ground,
            &mut world.bodies,
        );

        // Collision groups, so that exactly the listed pairs can touch: the
        // floor is a member of GROUND and meets TOUCHES_GROUND; a floor-listed
        // collider is a member of TOUCHES_GROUND and meets GROUND (so two of
        // them never meet through it); each self pair owns one further bit,
        // set in both memberships and filters of its two colliders only.
        if model.self_pairs.len() > MAX_SELF_PAIRS {
            return Err(SimError::invalid(
                "contacts.self_pairs",
                format!(
                    "at most {MAX_SELF_PAIRS} pairs are supported, got {}",
                    model.self_pairs.len()
                ),
            ));
        }
        let groups_of = |name: &str| -> (u32, u32) {
            let (mut member, mut filter) = (0u32, 0u32);
            if model.floor_colliders.iter().any(|n| n == name) {
                member |= TOUCHES_GROUND;
                filter |= GROUND;
            }
            for (i, pair) in model.self_pairs.iter().enumerate() {
                if pair[0] == name || pair[1] == name {
                    member |= 1 << (i + 2);
                    filter |= 1 << (i + 2);
                }
            }
            (member, filter)
        };

        let start = Self::start_pose(model);
        let mut bodies = Vec::with_capacity(model.bodies.len());
        let mut body_mass = Vec::with_capacity(model.bodies.len());
        for (bi, b) in model.bodies.iter().enumerate() {
            let inertial = setup[bi].inertial;
            let mprops = MassProperties::with_inertia_matrix(
                v3(inertial.com),
                inertial.mass as f32,
                Mat3::from_cols_array_2d(&inertial.inertia.map(|r| r.map(|x| x as f32)))
                    .transpose(),
            );
            let kind = if bi == 0 && model.root == RootMode::Fixed {
                RigidBodyType::Fixed
            } else {
                RigidBodyType::Dynamic
            };
            let h = world.bodies.insert(
                RigidBodyBuilder::new(kind)
                    .pose(start[bi])
                    .additional_mass_properties(mprops)
                    .can_sleep(false),
            );
            let friction = setup[bi].friction;
            for (name, shape) in &b.colliders {
                let (member, filter) = groups_of(name);
                if member == 0 {
                    continue; // touches nothing: not worth a collider
                }
                let builder = match shape {
                    Shape::Capsule { from, to, radius } => {
                        ColliderBuilder::capsule_from_endpoints(v3(*from), v3(*to), *radius as f32)
                    }
                    Shape::Sphere { pos, radius } => {
                        ColliderBuilder::ball(*radius as f32).translation(v3(*pos))
                    }
                    Shape::Box {
                        pos,
                        rpy,
                        half_extents,
                    } => {
                        let t = crate::math::Transform::from_xyz_rpy(*pos, *rpy);
                        ColliderBuilder::cuboid(
                            half_extents[0] as f32,
                            half_extents[1] as f32,
                            half_extents[2] as f32,
                        )
                        .position(pose(&t))
                    }
                };
                world.colliders.insert_with_parent(
                    builder
                        .density(0.0)
                        .friction(friction)
                        .friction_combine_rule(CoefficientCombineRule::Multiply)
                        .collision_groups(InteractionGroups::new(
                            Group::from_bits_truncate(member),
                            Group::from_bits_truncate(filter),
                            InteractionTestMode::And,
                        ))
                        .user_data(bi as u128 + 1),
                    h,
                    &mut world.bodies,
                );
            }
            body_mass.push(inertial.mass as f32);
            bodies.push(h);
        }

        // The root constraint, then one revolute multibody joint per actuator.
        let mut first_joint = None;
        if model.root == RootMode::Sagittal {
            let anchor = world.bodies.insert(RigidBodyBuilder::fixed());
            let joint = GenericJointBuilder::new(
                JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z,
            )
            .contacts_enabled(false)
            .build();
            first_joint = world
                .multibody_joints
                .insert(anchor, bodies[0], joint, true);
        }
        let mut actuators = Vec::with_capacity(model.actuators.len());
        for a in &model.actuators {
            let axis = v3(a.axis).normalize();
            let to_axis = Rotation::from_rotation_arc(Vector::X, axis);
            let frame1 = pose(&a.frame_in_parent) * Pose::from_rotation(to_axis);
            let frame2 = Pose::from_rotation(to_axis);
            let mut builder = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(frame1)
                .local_frame2(frame2)
                .contacts_enabled(false);
            if config.joint_limits {
                builder = builder.limits(JointAxis::AngX, [a.limits.0 as f32, a.limits.1 as f32]);
            }
            let handle = world
                .multibody_joints
                .insert(
                    bodies[a.parent_body],
                    bodies[a.child_body],
                    builder.build(),
                    true,
                )
                .ok_or_else(|| {
                    SimError::invalid("joint", format!("`{}` closes a kinematic loop", a.name))
                })?;
            first_joint.get_or_insert(handle);
            actuators.push(Actuator {
                link_id: 0,
                child: bodies[a.child_body],
                parent: bodies[a.parent_body],
                axis_child: axis,
                kp: (a.kp * config.gain_scale as f64) as f32,
                kd: (a.kd * config.gain_scale as f64) as f32,
                effort: a.effort as f32,
                default_q: a.default_q as f32,
            });
        }
        first_joint.ok_or_else(|| {
            SimError::invalid("robot", "has no actuated joint and no root constraint")
        })?;
        let link_of =
            |h: RigidBodyHandle, w: &PhysicsWorld| w.multibody_joints.rigid_body_link(h).copied();
        let root_id = link_of(bodies[0], &world)
            .ok_or_else(|| SimError::invalid("robot", "root body is not in the multibody"))?;
        for (act, a) in actuators.iter_mut().zip(&model.actuators) {
            act.link_id = link_of(bodies[a.child_body], &world)
                .map(|l| l.id)
                .ok_or_else(|| SimError::invalid("robot", "joint body is not in the multibody"))?;
        }
        {
            let m = world
                .multibody_joints
                .get_multibody_mut(root_id.multibody)
                .ok_or_else(|| SimError::invalid("robot", "multibody missing"))?;
            // No hidden dissipation: rapier's default damping (0.1 per angular
            // DoF) would absorb work the torque sensors never see.
            m.damping_mut().fill(0.0);
            m.set_implicit_coriolis(config.implicit_coriolis);
            for (act, a) in actuators.iter().zip(&model.actuators) {
                if let Some(link) = m.link(act.link_id) {
                    let i = link.assembly_id();
                    m.armature_mut()[i] = a.armature as f32;
                }
            }
        }
        let n = model.actuators.len();
        Ok(RapierWorld {
            world,
            bodies,
            body_mass,
            root_com_local: v3(model.bodies[0].inertial.com),
            mb: root_id.multibody,
            root_link: root_id.id,
            root: model.root,
            base_height: model.base_height as f32,
            feet: model.feet.clone(),
            actuators,
            scratch: Scratch::new(n),
        })
    }

    /// Body poses of the default pose with the root at its default height.
    fn start_pose(model: &Model) -> Vec<Pose> {
        let mut poses = vec![
            Pose::from_translation(Vector::new(0.0, 0.0, model.base_height as f32));
            model.bodies.len()
        ];
        for a in &model.actuators {
            let rot = crate::math::axis_angle(a.axis, a.default_q);
            let local = a
                .frame_in_parent
                .then(&crate::math::Transform { rot, pos: [0.0; 3] });
            poses[a.child_body] = poses[a.parent_body] * pose(&local);
        }
        poses
    }

    fn multibody(&self) -> &Multibody {
        &self.world.multibody_joints[self.mb]
    }

    /// The default pose moved by (`dx`, `dy`) and turned by `yaw` (the root
    /// mode allowing), the root at rest, the joints at `joint_vel`.
    pub(crate) fn reset(&mut self, dx: f32, dy: f32, yaw: f32, joint_vel: &[f32]) {
        let free = self.root == RootMode::Free;
        let h = self.base_height;
        let root_pose = Pose::from_parts(Vector::new(dx, dy, h), Rotation::from_rotation_z(yaw));
        if (free || self.root == RootMode::Fixed)
            && let Some(rb) = self.world.bodies.get_mut(self.bodies[0])
        {
            rb.set_position(root_pose, true);
        }
        let targets: Vec<f32> = self.actuators.iter().map(|a| a.default_q).collect();
        let root_link = self.root_link;
        let Some(mb) = self.world.multibody_joints.get_multibody_mut(self.mb) else {
            return;
        };
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (a, q) in self.actuators.iter().zip(&targets) {
            if let Some(link) = mb.link(a.link_id) {
                disp[link.assembly_id()] = q - link.joint().coords()[3];
            }
        }
        if self.root == RootMode::Sagittal
            && let Some(link) = mb.link(root_link)
        {
            let c = link.joint().coords();
            let i = link.assembly_id();
            // free coordinates of the planar root: x, z, pitch
            disp[i] = dx - c[0];
            disp[i + 1] = h - c[2];
            disp[i + 2] = -c[4];
        }
        mb.apply_displacements(&disp);
        // The episode's rounding must not depend on the one before: rapier
        // (patched) chooses per link how it solves contact rows from the
        // rows it had in the previous step.
        mb.clear_solve_history();
        mb.forward_kinematics(&self.world.bodies, free || self.root == RootMode::Fixed);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        // Root at rest, joints at their sampled velocities.
        let ids: Vec<usize> = self
            .actuators
            .iter()
            .filter_map(|a| mb.link(a.link_id).map(|l| l.assembly_id()))
            .collect();
        let mut vel = mb.generalized_velocity_mut();
        vel.fill(0.0);
        for (i, v) in ids.iter().zip(joint_vel) {
            vel[*i] = *v;
        }
        for h in &self.bodies {
            if let Some(rb) = self.world.bodies.get_mut(*h) {
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
        // Contacts of the previous episode are not carried over: the bodies
        // moved far beyond the recycling bound, so the next step recomputes
        // every pair.
    }

    /// The force the tilted-gravity field applied in the last physics step,
    /// summed over every body, read back from the bodies [N, world].
    pub(crate) fn tilt_force_total(&self) -> V3 {
        let mut f = Vector::ZERO;
        for h in &self.bodies {
            if let Some(rb) = self.world.bodies.get(*h) {
                f += rb.user_force();
            }
        }
        [f.x as f64, f.y as f64, f.z as f64]
    }

    /// Adds Δv to the base's velocity (world frame; only x for a sagittal root).
    pub(crate) fn push(&mut self, dv: [f32; 2]) {
        let root = self.root;
        let root_link = self.root_link;
        let Some(mb) = self.world.multibody_joints.get_multibody_mut(self.mb) else {
            return;
        };
        let Some(i) = mb.link(root_link).map(|l| l.assembly_id()) else {
            return;
        };
        let mut vel = mb.generalized_velocity_mut();
        match root {
            RootMode::Free => {
                vel[i] += dv[0];
                vel[i + 1] += dv[1];
            }
            RootMode::Sagittal => vel[i] += dv[0],
            RootMode::Fixed => {}
        }
    }

    /// Joint angles of the actuated joints.
    fn joint_positions(&self, out: &mut [f32]) {
        let mb = self.multibody();
        for (o, a) in out.iter_mut().zip(&self.actuators) {
            *o = mb
                .link(a.link_id)
                .map(|l| l.joint().coords()[3])
                .unwrap_or(0.0);
        }
    }

    /// One physics step of `dt` holding `targets` under the gravity field
    /// `gravity`; accumulates each joint's work into `frame` and leaves the
    /// applied torques and this step's contact forces in it.
    pub(crate) fn physics_step(
        &mut self,
        targets: &[f32],
        dt: f32,
        gravity: Vector,
        frame: &mut SensorFrame,
    ) {
        let mut sc = std::mem::replace(&mut self.scratch, Scratch::new(0));
        self.joint_positions(&mut sc.q);
        // PD with the damping term taken implicitly (backward Euler, as
        // PhysX's and MuJoCo's implicit drives do): τ = Kp (q* − q) − Kd q̇⁺,
        // with q̇⁺ the velocity at the end of the step, which is what keeps
        // the light ankle and wrist links stable at dt = 0.005. Where the
        // explicit estimate saturates, the joint gets exactly ±effort and no
        // damping. Either way the torque reported below is the torque the
        // solver applied, recovered from q̇⁺ after the step.
        let (q, tau_p, damped) = (&sc.q, &mut sc.tau_p, &mut sc.damped);
        let mb = self.world.multibody_joints.get_multibody_mut(self.mb);
        if let Some(mb) = mb {
            for (i, a) in self.actuators.iter().enumerate() {
                let Some(idx) = mb.link(a.link_id).map(|l| l.assembly_id()) else {
                    continue;
                };
                let qd = mb.generalized_velocity()[idx];
                let p = a.kp * (targets[i] - q[i]);
                let estimate = p - a.kd * qd;
                damped[i] = estimate.abs() <= a.effort;
                if damped[i] {
                    tau_p[i] = p;
                    mb.damping_mut()[idx] = a.kd;
                } else {
                    tau_p[i] = estimate.clamp(-a.effort, a.effort);
                    mb.damping_mut()[idx] = 0.0;
                }
            }
        }
        let tilt = gravity - Vector::new(0.0, 0.0, -G);
        for (h, m) in self.bodies.iter().zip(&self.body_mass) {
            if let Some(rb) = self.world.bodies.get_mut(*h) {
                rb.reset_forces(false);
                rb.reset_torques(false);
                // Sec. III-B: F_i = m_i (g̃ − g0), τ_i = 0.
                rb.add_force(tilt * *m, false);
            }
        }
        for (i, a) in self.actuators.iter().enumerate() {
            let axis_world = match self.world.bodies.get(a.child) {
                Some(rb) => rb.rotation() * a.axis_child,
                None => continue,
            };
            let t = axis_world * tau_p[i];
            if let Some(rb) = self.world.bodies.get_mut(a.child) {
                rb.add_torque(t, false);
            }
            if let Some(rb) = self.world.bodies.get_mut(a.parent) {
                rb.add_torque(-t, false);
            }
        }
        self.world.step();
        // The torque the step applied, and the work it did: τ Δq = τ q̇̄ Δt,
        // split per joint so W⁺ + W⁻ = Σ |τ q̇̄| Δt exactly.
        self.joint_positions(&mut sc.q_after);
        let (q, q_after, tau_p, damped) = (&sc.q, &sc.q_after, &sc.tau_p, &sc.damped);
        let mb = &self.world.multibody_joints[self.mb];
        for (i, a) in self.actuators.iter().enumerate() {
            let tau = if damped[i] {
                let qd = mb
                    .link(a.link_id)
                    .map(|l| mb.generalized_velocity()[l.assembly_id()])
                    .unwrap_or(0.0);
                tau_p[i] - a.kd * qd
            } else {
                tau_p[i]
            };
            frame.tau[i] = tau;
            let w = tau * (q_after[i] - q[i]);
            if w > 0.0 {
                frame.work_pos[i] += w;
            } else {
                frame.work_neg[i] -= w;
            }
        }
        self.scratch = sc;
        self.accumulate_contacts(dt, frame);
    }

    fn accumulate_contacts(&self, dt: f32, frame: &mut SensorFrame) {
        frame.clear_contacts();
        for pair in self.world.narrow_phase.contact_pairs() {
            let (Some(c1), Some(c2)) = (
                self.world.colliders.get(pair.collider1),
                self.world.colliders.get(pair.collider2),
            ) else {
                continue;
            };
            let impulse = pair.total_impulse();
            if impulse == Vector::ZERO {
                continue;
            }
            // total_impulse() pushes collider2 along the normal from 1 to 2.
            let f2 = impulse / dt;
            let (b1, b2) = (c1.user_data as usize, c2.user_data as usize);
            for (b, f, other) in [(b2, f2, b1), (b1, -f2, b2)] {
                if b == 0 {
                    continue;
                }
                let bi = b - 1;
                frame.body_contact_force[bi] = add3(frame.body_contact_force[bi], f);
                if other == 0 {
                    frame.body_on_floor[bi] = true;
                    frame.body_floor_fz[bi] += f.z;
                }
            }
        }
    }

    /// Joint angles, velocities and the base state into `frame`.
    pub(crate) fn read_state(&self, frame: &mut SensorFrame, gravity: Vector) {
        self.joint_positions(&mut frame.q);
        let mb = &self.world.multibody_joints[self.mb];
        for (o, a) in frame.qd.iter_mut().zip(&self.actuators) {
            *o = mb
                .link(a.link_id)
                .map(|l| mb.generalized_velocity()[l.assembly_id()])
                .unwrap_or(0.0);
        }
        let Some(rb) = self.world.bodies.get(self.bodies[0]) else {
            return;
        };
        let p = rb.position();
        let rot = p.rotation;
        // The root link's velocity from the multibody's own state, as in
        // `energy`: the rigid body's `linvel`/`angvel` copies are those of
        // the previous physics step (measured: exactly the planar engine's
        // value one 5 ms step earlier), so the policy would observe a base
        // velocity 5 ms old. The Jacobian gives the centre of mass's
        // velocity; the base velocity is that of the root link's origin.
        let (v_com, w) = link_velocity(mb, self.root_link).unwrap_or((Vector::ZERO, Vector::ZERO));
        let com_world = rot * self.root_com_local;
        let v = v_com - w.cross(com_world);
        frame.set_base(p.translation, rot, v, w, gravity);
    }

    /// World position of each foot body's origin (the ankle), left first [m].
    pub(crate) fn foot_positions(&self) -> Vec<[f32; 3]> {
        self.feet
            .iter()
            .map(|&b| {
                let p = self
                    .world
                    .bodies
                    .get(self.bodies[b])
                    .map(|rb| rb.translation())
                    .unwrap_or(Vector::ZERO);
                [p.x, p.y, p.z]
            })
            .collect()
    }

    /// Kinetic energy of all bodies, including joint armature, and potential
    /// energy in g0 [J]. Valid once the environment has stepped (rapier
    /// fills in world mass properties on its first step).
    ///
    /// Body velocities come from the multibody's own Jacobians and joint
    /// velocities: rapier leaves the rigid bodies' velocity copies one
    /// substep behind.
    pub(crate) fn energy(&self) -> (f64, f64) {
        let mb = self.multibody();
        let qd = mb.generalized_velocity();
        let mut ke = 0.0f64;
        let mut pe = 0.0f64;
        for link in mb.links() {
            let Some(rb) = self.world.bodies.get(link.rigid_body_handle()) else {
                continue;
            };
            let mp = &rb.mass_properties().local_mprops;
            let m = mp.mass() as f64;
            if m == 0.0 {
                continue;
            }
            let com = rb.position().transform_point(mp.local_com);
            pe += m * G as f64 * com.z as f64;
            let Some((v, w)) = link_velocity(mb, link.link_id()) else {
                continue;
            };
            // ω in the principal axes of the body's inertia.
            let axes = rb.rotation() * mp.principal_inertia_local_frame;
            let wl = axes.inverse() * w;
            let i = mp.principal_inertia();
            ke += 0.5 * m * v.length_squared() as f64
                + 0.5 * (i.x * wl.x * wl.x + i.y * wl.y * wl.y + i.z * wl.z * wl.z) as f64;
        }
        let arm = mb.armature();
        for i in 0..arm.len() {
            ke += 0.5 * arm[i] as f64 * (qd[i] as f64).powi(2);
        }
        (ke, pe)
    }
}

/// Linear velocity of link `link_id`'s centre of mass and its angular
/// velocity, world frame, from the multibody's Jacobian and generalised
/// velocities (`None` for a multibody without degrees of freedom). The link's
/// rigid body holds a copy of these from before the last physics step.
fn link_velocity(mb: &Multibody, link_id: usize) -> Option<(Vector, Vector)> {
    let qd = mb.generalized_velocity();
    if qd.is_empty() {
        return None;
    }
    let vel = mb.body_jacobian(link_id) * qd;
    Some((
        Vector::new(vel[0], vel[1], vel[2]),
        Vector::new(vel[3], vel[4], vel[5]),
    ))
}

fn add3(a: [f32; 3], b: Vector) -> [f32; 3] {
    [a[0] + b.x, a[1] + b.y, a[2] + b.z]
}
