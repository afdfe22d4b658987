//! Feet must hold where friction can hold them.
//!
//! rapier3d 0.36.1 let a multibody with a locked axis (the sagittal root's y)
//! slide as if frictionless: the locked direction's inverse effective mass is
//! zero only up to rounding (~1e-17), its impulse gain was ~1e16, and rounding
//! noise filled the whole friction disk, leaving nothing for the free
//! direction. `vendor/rapier3d` carries the fix (see its PDWLAB_PATCH.md);
//! these tests fail without it.

use rapier3d::prelude::*;
use sim::{Env, Model, Randomization, Robot, SimConfig};
use std::sync::Arc;

/// rapier alone: a fixed anchor, a body free in x and z only, a leg hinged
/// below it (joint heavily damped, so the chain is rigid over the test) and
/// a box foot on the floor (μ = 1). Returns how far the foot moved in x in
/// 1 s under gravity tilted forward by `tilt_deg`.
fn planar_leg_foot_travel(tilt_deg: f32) -> f32 {
    let mut w = PhysicsWorld::new();
    w.integration_parameters.dt = 0.005;
    let s = tilt_deg.to_radians();
    w.gravity = Vector::new(9.81 * s.sin(), 0.0, -9.81 * s.cos());
    let ground = w.bodies.insert(RigidBodyBuilder::fixed());
    w.colliders.insert_with_parent(
        ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z)).friction(1.0),
        ground,
        &mut w.bodies,
    );
    let (leg, h) = (0.4, 0.4 + 0.05 + 0.0005);
    let mass = |m: f32, com_z: f32, i: f32| {
        MassProperties::new(Vector::new(0.0, 0.0, com_z), m, Vector::splat(i))
    };
    let body = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, h))
            .additional_mass_properties(mass(30.0, 0.0, 0.5)),
    );
    let foot = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, h))
            .additional_mass_properties(mass(2.0, -leg / 2.0, 0.02)),
    );
    w.colliders.insert_with_parent(
        ColliderBuilder::cuboid(0.1, 0.05, 0.05)
            .translation(Vector::new(0.0, 0.0, -leg))
            .density(0.0)
            .friction(1.0),
        foot,
        &mut w.bodies,
    );
    let anchor = w.bodies.insert(RigidBodyBuilder::fixed());
    let planar = GenericJointBuilder::new(
        JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Y | JointAxesMask::ANG_Z,
    )
    .contacts_enabled(false)
    .build();
    w.multibody_joints.insert(anchor, body, planar, true);
    let hinge = RevoluteJointBuilder::new(Vector::Y).contacts_enabled(false);
    let handle = w.multibody_joints.insert(body, foot, hinge, true);
    let (mb, _) = w
        .multibody_joints
        .get_mut(handle.expect("the hinge joins the multibody"))
        .expect("multibody exists");
    let n = mb.ndofs();
    mb.damping_mut().fill(0.0);
    mb.damping_mut()[n - 1] = 1e4;
    let x0 = w.bodies[foot].translation().x;
    for _ in 0..200 {
        w.step();
    }
    w.bodies[foot].translation().x - x0
}

#[test]
fn a_planar_multibody_foot_holds_on_a_five_degree_tilt() {
    // Settling moves the foot the same amount with or without the tilt; the
    // tilt (tangential load 9 % of the normal) must add nothing. Without the
    // fix the foot slid 0.43 m: free fall along the tilt, ½ g sin 5° t².
    let flat = planar_leg_foot_travel(0.0);
    let tilted = planar_leg_foot_travel(5.0);
    assert!(
        (tilted - flat).abs() < 0.005,
        "the foot slid {:.4} m more on a 5° tilt than on flat ground",
        tilted - flat
    );
}

/// The planar G1, standing stiffly (gains × 5) under gravity tilted by 2°
/// (tangential load 3.5 % of the normal): its feet stay where they are while
/// both are loaded (1 s). It does lean and, after ~1.2 s, tip over its toes:
/// a PD stance has no balance, which is the policy's job, not friction's.
#[test]
fn the_planar_g1_keeps_its_feet_on_a_small_tilt() {
    // In rapier (where the fix above matters) and in the planar engine.
    for engine in [sim::Engine::Rapier, sim::Engine::Planar] {
        planar_g1_keeps_its_feet(engine);
    }
}

fn planar_g1_keeps_its_feet(engine: sim::Engine) {
    let robot = Robot::by_name("g1_sagittal").expect("built-in robot");
    let config = SimConfig {
        gain_scale: 5.0,
        engine,
        ..SimConfig::default()
    };
    let model = Arc::new(Model::resolve(&robot).expect("robot resolves"));
    let mut e = Env::new(model, config, Randomization::none(), 0, 0).expect("env builds");
    let home = e.model().default_targets();
    e.set_gravity(sim::tilted_gravity(2f32.to_radians(), [1.0, 0.0]));
    let start = e.foot_positions();
    for step in 0..50 {
        let f = e.step(&home).expect("steps");
        assert!(
            f.foot_contact.iter().all(|&c| c),
            "{engine:?}: a foot lost contact at step {step}"
        );
    }
    for (foot, (a, b)) in start.iter().zip(e.foot_positions()).enumerate() {
        let dx = b[0] - a[0];
        // The ankle (the foot body's origin) moves ~8 mm as the heel starts
        // to lift; without the fix the feet slid 0.11 m.
        assert!(
            dx.abs() < 0.02,
            "{engine:?}: foot {foot} slid {dx:.4} m in 1 s on a 2° tilt"
        );
    }
}
