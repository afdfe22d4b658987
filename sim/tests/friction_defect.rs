use sim::{Env, Model, Randomization, Robot, RobotDescription, SimConfig};
use std::sync::Arc;

use rapier3d::prelude::*;
fn leg(side: &str, y: f64) -> String {
    // The G1's three foot capsules.
    let cols = format!(
        r#"
[[collider]]
name = "{side}_c1"
link = "{side}_foot"
shape = "capsule"
from = [0.1, -0.026, -0.21]
to = [0.05, -0.027, -0.21]
radius = 0.01
[[collider]]
name = "{side}_c2"
link = "{side}_foot"
shape = "capsule"
from = [-0.045, 0.0, -0.2]
to = [0.12, 0.0, -0.2]
radius = 0.02
[[collider]]
name = "{side}_c3"
link = "{side}_foot"
shape = "capsule"
from = [0.1, 0.026, -0.21]
to = [0.05, 0.026, -0.21]
radius = 0.01
"#
    );
    format!(
        r#"
[[link]]
name = "{side}_shank"
mass = 2.0
com = [0.0, 0.0, -0.15]
inertia = [0.01, 0.01, 0.001, 0.0, 0.0, 0.0]
[[joint]]
name = "{side}_hip"
parent = "body"
child = "{side}_shank"
xyz = [0.0, {y}, -0.05]
rpy = [0.0, 0.0, 0.0]
axis = [0.0, 1.0, 0.0]
lower = -1.0
upper = 1.0
effort = 1000.0
velocity = 100.0
armature = 0.01
kp = 500.0
kd = 10.0
[[link]]
name = "{side}_foot"
mass = 1.0
com = [0.0, 0.0, -0.1]
inertia = [0.001, 0.001, 0.001, 0.0, 0.0, 0.0]
[[joint]]
name = "{side}_ankle"
parent = "{side}_shank"
child = "{side}_foot"
xyz = [0.0, 0.0, -0.3]
rpy = [0.0, 0.0, 0.0]
axis = [0.0, 1.0, 0.0]
lower = -1.0
upper = 1.0
effort = 1000.0
velocity = 100.0
armature = 0.01
kp = 500.0
kd = 10.0
{cols}"#
    )
}
fn robot(ang: f64) -> Robot {
    let mut text = String::from(
        r#"
name = "legs"
root = "body"
feet = ["l_foot", "r_foot"]
[[link]]
name = "body"
mass = 30.0
com = [0.0, 0.0, 0.0]
inertia = [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
"#,
    );
    text += &leg("l", 0.1);
    text += &leg("r", -0.1);
    text += "[contacts]\nfloor = [\"l_c1\", \"l_c2\", \"l_c3\", \"r_c1\", \"r_c2\", \"r_c3\"]\n";
    text += "[pose.home]\nbase_height = BH\n[pose.home.joints]\nl_hip = ANG\nr_hip = ANG\nl_ankle = NEG\nr_ankle = NEG\n";
    let bh = 0.27 + 0.3 * ang.cos() + 0.0005;
    let text = text
        .replace("BH", &format!("{bh}"))
        .replace("NEG", &format!("{}", -ang))
        .replace("ANG", &format!("{ang}"));
    Robot::full(RobotDescription::from_toml_str(&text).unwrap())
}
/// A known defect, kept runnable (`cargo test -p sim --test friction_defect -- --ignored`):
/// a two-legged probe (body, shank, foot with the G1's three foot capsules per
/// leg, PD at every joint) holds on a 5° tilt with straight legs, but with
/// hips and ankles bent by 0.3 rad it slides (~0.75 m in 1 s) and collapses,
/// although the same pose holds at 0°. The G1 shows the same sliding.
#[test]
#[ignore = "known defect: bent multibody legs slide under a small tangential load"]
fn bent_legs_hold_on_a_small_tilt() {
    for ang in [0.0, 0.3] {
        let model = Arc::new(Model::resolve(&robot(ang)).unwrap());
        let tq: Vec<f32> = model.actuators.iter().map(|a| a.default_q as f32).collect();
        let mut e = Env::new(model, SimConfig::default(), Randomization::none(), 0, 0).unwrap();
        for _ in 0..10 {
            e.step(&tq).unwrap();
        }
        e.set_gravity(sim::tilted_gravity(5f32.to_radians(), [1.0, 0.0]));
        let x0 = e.frame().base_pos[0];
        for _ in 0..50 {
            e.step(&tq).unwrap();
        }
        let dx = e.frame().base_pos[0] - x0;
        assert!(
            dx.abs() < 0.02,
            "legs bent {ang} rad: the body slid {dx:.3} m in 1 s on a 5° tilt"
        );
    }
}

/// The bent two-leg probe built with rapier alone: its own position motors as
/// the PD, world gravity tilted, no pdwlab code. Returns how far the left
/// foot moved in x over 1 s [m].
fn rapier_alone(bend: f32, tilt_deg: f32) -> f32 {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters.dt = 0.005;
    let ground = w.bodies.insert(RigidBodyBuilder::fixed());
    w.colliders.insert_with_parent(
        ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z)).friction(1.0),
        ground,
        &mut w.bodies,
    );
    let h0 = 0.27 + 0.3 * bend.cos() + 0.0005;
    let body = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, h0))
            .additional_mass_properties(MassProperties::new(
                Vector::ZERO,
                30.0,
                Vector::new(0.5, 0.5, 0.5),
            ))
            .can_sleep(false),
    );
    let mut feet = vec![];
    let mut mbh = None;
    for y in [0.1f32, -0.1] {
        let shank = w.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, y, h0 - 0.05))
                .additional_mass_properties(MassProperties::new(
                    Vector::new(0.0, 0.0, -0.15),
                    2.0,
                    Vector::new(0.01, 0.01, 0.001),
                ))
                .can_sleep(false),
        );
        let foot = w.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, y, h0 - 0.35))
                .additional_mass_properties(MassProperties::new(
                    Vector::new(0.0, 0.0, -0.1),
                    1.0,
                    Vector::new(0.001, 0.001, 0.001),
                ))
                .can_sleep(false),
        );
        feet.push(foot);
        w.colliders.insert_with_parent(
            ColliderBuilder::capsule_from_endpoints(
                Vector::new(-0.045, 0.0, -0.2),
                Vector::new(0.12, 0.0, -0.2),
                0.02,
            )
            .density(0.0)
            .friction(1.0),
            foot,
            &mut w.bodies,
        );
        for (parent, child, anchor, target) in [
            (body, shank, Vector::new(0.0, y, -0.05), bend),
            (shank, foot, Vector::new(0.0, 0.0, -0.3), -bend),
        ] {
            let j = RevoluteJointBuilder::new(Vector::Y)
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .motor_position(target, 500.0, 10.0)
                .motor_model(MotorModel::ForceBased)
                .contacts_enabled(false);
            mbh = w.multibody_joints.insert(parent, child, j, true);
        }
    }
    let (mb, _) = w.multibody_joints.get_mut(mbh.unwrap()).unwrap();
    let mut disp = vec![0.0f32; mb.ndofs()];
    // Links after the root alternate hip (bend), ankle (−bend), one DoF each.
    let dofs: Vec<(usize, usize)> = mb
        .links()
        .map(|l| (l.assembly_id(), l.joint().ndofs()))
        .collect();
    for (k, (a, n)) in dofs.iter().enumerate().skip(1) {
        assert_eq!(*n, 1);
        disp[*a] = if k % 2 == 1 { bend } else { -bend };
    }
    mb.apply_displacements(&disp);
    mb.forward_kinematics(&w.bodies, true);
    mb.update_rigid_bodies(&mut w.bodies, true);
    let s = tilt_deg.to_radians();
    w.gravity = Vector::new(9.81 * s.sin(), 0.0, -9.81 * s.cos());
    let f0 = w.bodies[feet[0]].translation().x;
    for _ in 0..200 {
        w.step();
    }
    w.bodies[feet[0]].translation().x - f0
}

/// The same defect with rapier 0.36.1 alone (`cargo test -p sim --test
/// friction_defect -- --ignored`): with hips and ankles bent by 0.3 rad, feet
/// level and the centre of mass over them, a foot slides ~5 cm in 1 s on flat
/// ground and ~0.5 m on a 5° tilt, where straight legs hold. So the cause is
/// in rapier's multibody contact handling, not in pdwlab's PD or tilt force.
#[test]
#[ignore = "known defect of rapier 0.36.1: feet of bent multibody legs slide"]
fn rapier_alone_bent_legs_keep_their_feet() {
    let straight = rapier_alone(0.0, 5.0);
    assert!(
        straight.abs() < 0.02,
        "straight legs: foot slid {straight:.3} m"
    );
    for tilt in [0.0f32, 5.0] {
        let foot = rapier_alone(0.3, tilt);
        assert!(
            foot.abs() < 0.02,
            "bent legs, {tilt}° tilt: the foot slid {foot:.3} m in 1 s"
        );
    }
}
