//! Physics tests of the simulator: each can fail if the simulation is wrong.

use sim::robot::{G1_29DOF_TOML, RootMode};
use sim::{Batch, Env, Model, Randomization, Robot, RobotDescription, SimConfig};
use std::sync::Arc;

const PAPER_JOINT_ORDER: [&str; 29] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];

fn env(robot: &Robot, config: SimConfig, seed: u64) -> Env {
    let model = Arc::new(Model::resolve(robot).unwrap());
    Env::new(model, config, Randomization::none(), seed, 0).unwrap()
}

fn default_targets(e: &Env) -> Vec<f32> {
    e.model().default_targets()
}

#[test]
// The URDF's ankle limit 0.5236 is a literal, not an approximation of π/6 here.
#[allow(clippy::approx_constant)]
fn g1_29dof_mass_order_and_limits() {
    let d = RobotDescription::g1();
    assert!(
        (d.total_mass() - 33.341).abs() < 1e-3,
        "mass {}",
        d.total_mass()
    );
    let names: Vec<&str> = d.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, PAPER_JOINT_ORDER);
    let model = Model::resolve(&Robot::by_name("g1_29dof").unwrap()).unwrap();
    assert_eq!(model.actuators.len(), 29);
    assert!((model.total_mass() - 33.341).abs() < 1e-3);
    // Limits and efforts equal the URDF's (spot checks of each class).
    let j = |n: &str| d.joints.iter().find(|j| j.name == n).unwrap();
    assert_eq!(
        (
            j("left_hip_pitch_joint").lower,
            j("left_hip_pitch_joint").upper
        ),
        (-2.5307, 2.8798)
    );
    assert_eq!(j("left_hip_pitch_joint").effort, 88.0);
    assert_eq!(
        (j("left_knee_joint").lower, j("left_knee_joint").effort),
        (-0.087267, 139.0)
    );
    assert_eq!(
        (
            j("left_ankle_pitch_joint").lower,
            j("left_ankle_pitch_joint").upper
        ),
        (-0.87267, 0.5236)
    );
    assert_eq!(j("left_ankle_roll_joint").effort, 50.0);
    // Gains of tab:impl_sim, armature 0.01.
    assert_eq!(
        (j("right_knee_joint").kp, j("right_knee_joint").kd),
        (150.0, 4.0)
    );
    assert_eq!(
        (j("waist_yaw_joint").kp, j("waist_yaw_joint").kd),
        (200.0, 5.0)
    );
    assert_eq!(
        (j("waist_pitch_joint").kp, j("waist_pitch_joint").kd),
        (40.0, 5.0)
    );
    assert_eq!(
        (j("left_elbow_joint").kp, j("left_elbow_joint").kd),
        (40.0, 1.0)
    );
    assert!(d.joints.iter().all(|j| j.armature == 0.01));
}

#[test]
fn variants_lock_the_right_joints() {
    let m12 = Model::resolve(&Robot::by_name("g1_12dof").unwrap()).unwrap();
    assert_eq!(m12.actuators.len(), 12);
    assert_eq!(m12.bodies.len(), 13);
    let ms = Model::resolve(&Robot::by_name("g1_sagittal").unwrap()).unwrap();
    let names: Vec<&str> = ms.actuators.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "left_hip_pitch_joint",
            "left_knee_joint",
            "left_ankle_pitch_joint",
            "right_hip_pitch_joint",
            "right_knee_joint",
            "right_ankle_pitch_joint"
        ]
    );
    assert_eq!(ms.root, RootMode::Sagittal);
    assert!(ms.self_pairs.is_empty());
    for m in [&m12, &ms] {
        assert!((m.total_mass() - 33.341).abs() < 1e-3);
    }
}

#[test]
fn stands_five_seconds_under_pd() {
    // Nominal gains cannot hold the torso open-loop (MuJoCo's G1 falls with
    // them too); ×5 stands.
    let robot = Robot::by_name("g1_29dof").unwrap();
    let config = SimConfig {
        gain_scale: 5.0,
        ..SimConfig::default()
    };
    let mut e = env(&robot, config, 1);
    let t = default_targets(&e);
    let mut heights = Vec::new();
    let mut fz = Vec::new();
    for _ in 0..250 {
        let f = e.step(&t).unwrap();
        heights.push(f.base_pos[2]);
        fz.push(f.foot_fz.iter().sum::<f32>());
    }
    let settled = heights[50];
    let drift = heights[50..]
        .iter()
        .map(|h| (h - settled).abs())
        .fold(0.0f32, f32::max);
    assert!(
        drift < 0.02,
        "base height drifted {drift} m (settled at {settled})"
    );
    assert!(heights[249] > 0.7, "fell: base at {} m", heights[249]);
    let mg = 33.341 * 9.81;
    let mean_fz: f32 = fz[150..].iter().sum::<f32>() / 100.0;
    assert!(
        ((mean_fz as f64) - mg).abs() < 0.02 * mg,
        "Σ foot Fz {mean_fz} vs m g {mg}"
    );
}

/// The G1 bolted 1.5 m above the floor without self contacts: nothing
/// touches anything, so only the actuators and gravity act.
fn fixed_base_in_the_air(config: SimConfig, seed: u64) -> Env {
    let mut robot = Robot::by_name("g1_29dof")
        .unwrap()
        .with_root(RootMode::Fixed);
    robot.variant.self_collisions = false;
    robot.description.poses.get_mut("home").unwrap().base_height = 1.5;
    env(&robot, config, seed)
}

#[test]
fn work_equals_energy_change_without_contacts() {
    // With the Coriolis forces explicit (pdwlab's setting) and linearised
    // into the mass matrix (rapier's default).
    for implicit_coriolis in [false, true] {
        work_equals_energy_change(SimConfig {
            joint_limits: false,
            implicit_coriolis,
            ..SimConfig::default()
        });
    }
}

fn work_equals_energy_change(config: SimConfig) {
    // Fixed base in the air, no self contacts: every joule the actuators do
    // must show up as kinetic plus potential energy.
    let implicit_coriolis = config.implicit_coriolis;
    let mut e = fixed_base_in_the_air(config, 3);
    let home = default_targets(&e);
    e.step(&home).unwrap(); // rapier fills in world mass properties on its first step
    let (ke0, pe0) = e.energy();
    let mut work = 0.0f64;
    let mut abs_work = 0.0f64;
    let names: Vec<String> = e.model().actuators.iter().map(|a| a.name.clone()).collect();
    for s in 0..150 {
        // Targets that move for 2 s: both legs swing forward and up (hip
        // pitch to −1.2 rad, knees bent), the arms rise; then hold.
        let ramp = (s as f32 / 100.0).min(1.0);
        let ramp = ramp * ramp * (3.0 - 2.0 * ramp);
        let targets: Vec<f32> = home
            .iter()
            .zip(&names)
            .map(|(q, n)| {
                let goal = if n.ends_with("hip_pitch_joint") {
                    -1.2
                } else if n.ends_with("knee_joint") {
                    1.0
                } else if n.ends_with("shoulder_pitch_joint") {
                    -1.5
                } else {
                    *q
                };
                q + ramp * (goal - q)
            })
            .collect();
        let f = e.step(&targets).unwrap();
        work += (f.total_work_pos() - f.total_work_neg()) as f64;
        abs_work += (f.total_work_pos() + f.total_work_neg()) as f64;
    }
    let (ke, pe) = e.energy();
    let de = ke + pe - ke0 - pe0;
    eprintln!(
        "work-energy (implicit Coriolis: {}): Σ τ q̇ Δt = {work:.4} J, ΔE = {de:.4} J, Σ|W| = {abs_work:.4} J",
        implicit_coriolis
    );
    assert!(
        de > 10.0,
        "the test must lift the limbs (ΔE = {de} J, Σ|W| = {abs_work} J)"
    );
    assert!(
        (work - de).abs() < 0.01 * de.abs().max(work.abs()),
        "Σ τ q̇ Δt = {work:.4} J but ΔE = {de:.4} J"
    );
}

/// Knee and elbow driven 1 rad past their limits (upper and lower) for 1 s:
/// the largest amount by which each passes its limit over the last 0.5 s.
/// The patched rapier skips the constraint solve of limits that are not
/// violated (vendor/rapier3d/PDWLAB_PATCH.md); this checks that the ones
/// that are violated still engage.
fn joints_driven_past_their_limits(joint_limits: bool) -> Vec<(String, f64, f64)> {
    let config = SimConfig {
        joint_limits,
        ..SimConfig::default()
    };
    let mut e = fixed_base_in_the_air(config, 4);
    // (joint, +1 to drive past the upper limit, −1 past the lower one)
    let driven = [
        ("left_knee_joint", 1.0),
        ("right_knee_joint", -1.0),
        ("left_elbow_joint", -1.0),
        ("right_elbow_joint", 1.0),
    ];
    let actuators = e.model().actuators.clone();
    let sign_of = |name: &str| driven.iter().find(|(n, _)| *n == name).map(|(_, s)| *s);
    let limit_of =
        |a: &sim::model::ActuatorModel, sign: f64| if sign > 0.0 { a.limits.1 } else { a.limits.0 };
    let targets: Vec<f32> = actuators
        .iter()
        .map(|a| match sign_of(&a.name) {
            Some(sign) => (limit_of(a, sign) + sign) as f32,
            None => a.default_q as f32,
        })
        .collect();
    let mut worst = vec![f64::NEG_INFINITY; actuators.len()];
    for step in 0..50 {
        let q = e.step(&targets).unwrap().q.clone();
        if step < 25 {
            continue;
        }
        for ((a, q), w) in actuators.iter().zip(q).zip(worst.iter_mut()) {
            if let Some(sign) = sign_of(&a.name) {
                *w = w.max(sign * (q as f64 - limit_of(a, sign)));
            }
        }
    }
    actuators
        .iter()
        .zip(worst)
        .filter_map(|(a, w)| sign_of(&a.name).map(|sign| (a.name.clone(), limit_of(a, sign), w)))
        .collect()
}

#[test]
fn violated_joint_limits_stop_the_joint() {
    // A limit engages once the joint has passed it (rapier's limits are not
    // predictive), so a joint pushed into its limit at full effort chatters
    // up to ~0.08 rad past it within a control step before it is pushed back.
    for (name, limit, past) in joints_driven_past_their_limits(true) {
        assert!(
            past < 0.15,
            "{name}: passed its limit {limit} by up to {past} rad"
        );
    }
    for (name, limit, past) in joints_driven_past_their_limits(false) {
        assert!(
            past > 0.3,
            "{name} without limits: passed its limit {limit} by only {past} rad; the drive must pass it"
        );
    }
}

/// A 10 kg box (0.4 × 0.4 × 0.2 m) with a passive 10 g flywheel inside, so
/// that it goes through the same multibody path as the robot.
fn box_robot(height: f64) -> Robot {
    let text = format!(
        r#"
name = "box"
root = "box"
feet = ["box"]
[[link]]
name = "box"
mass = 10.0
com = [0.0, 0.0, 0.0]
inertia = [0.1667, 0.1667, 0.2667, 0.0, 0.0, 0.0]
[[link]]
name = "wheel"
mass = 0.01
com = [0.0, 0.0, 0.0]
inertia = [1e-5, 1e-5, 1e-5, 0.0, 0.0, 0.0]
[[joint]]
name = "spin"
parent = "box"
child = "wheel"
xyz = [0.0, 0.0, 0.0]
rpy = [0.0, 0.0, 0.0]
axis = [0.0, 0.0, 1.0]
lower = -1e6
upper = 1e6
effort = 0.0
velocity = 100.0
[[collider]]
name = "box"
link = "box"
shape = "box"
pos = [0.0, 0.0, 0.0]
half_extents = [0.2, 0.2, 0.1]
[contacts]
floor = ["box"]
[pose.home]
base_height = {height}
[pose.home.joints]
"#
    );
    Robot::full(RobotDescription::from_toml_str(&text).unwrap())
}

fn box_env(height: f64, friction: f32) -> Env {
    let model = Arc::new(Model::resolve(&box_robot(height)).unwrap());
    let r = Randomization {
        friction: (friction, friction),
        ..Randomization::none()
    };
    Env::new(
        model,
        SimConfig {
            joint_limits: false,
            ..SimConfig::default()
        },
        r,
        0,
        0,
    )
    .unwrap()
}

#[test]
fn free_body_accelerates_at_tilted_gravity() {
    let mut e = box_env(3.0, 1.0);
    let theta = 10f32.to_radians();
    let g = sim::tilted_gravity(theta, [0.6, 0.8]);
    e.set_gravity(g);
    for _ in 0..25 {
        e.step(&[0.0]).unwrap();
    }
    let v = e.frame().lin_vel_world;
    let t = 0.5;
    for k in 0..3 {
        let expected = g[k] as f32 * t;
        assert!(
            (v[k] - expected).abs() < 0.01 * 9.81 * t,
            "axis {k}: v = {} vs g̃ t = {expected}",
            v[k]
        );
    }
    // The policy sees gravity along g̃ (unit length).
    let pg = e.frame().projected_gravity;
    let n = (pg[0] * pg[0] + pg[1] * pg[1] + pg[2] * pg[2]).sqrt();
    assert!((n - 1.0).abs() < 1e-5);
}

#[test]
fn box_slides_down_tilt_like_a_slope() {
    let mu = 0.3f32;
    let theta = 25f32.to_radians();
    assert!(theta.tan() > mu);
    let mut e = box_env(0.1, mu);
    for _ in 0..10 {
        e.step(&[0.0]).unwrap(); // settle on the floor
    }
    let v0 = e.frame().lin_vel_world[0];
    e.set_gravity(sim::tilted_gravity(theta, [1.0, 0.0]));
    let steps = 50;
    for _ in 0..steps {
        e.step(&[0.0]).unwrap();
    }
    let t = steps as f32 * 0.02;
    let a = (e.frame().lin_vel_world[0] - v0) / t;
    let expected = 9.81 * (theta.sin() - mu * theta.cos());
    assert!(
        (a - expected).abs() < 0.02 * expected,
        "a = {a} vs g (sin θ − μ cos θ) = {expected}"
    );
    // And with θ < atan μ it stays put.
    let mut e = box_env(0.1, mu);
    e.set_gravity(sim::tilted_gravity(10f32.to_radians(), [1.0, 0.0]));
    for _ in 0..50 {
        e.step(&[0.0]).unwrap();
    }
    assert!(
        e.frame().lin_vel_world[0].abs() < 0.01,
        "box crept at {} m/s",
        e.frame().lin_vel_world[0]
    );
}

/// Three environments of `robot` with the paper's randomisation, driven
/// `steps` control steps toward swinging targets by `engine` (which `auto`
/// must pick).
fn rollout(
    robot: &str,
    engine: sim::Engine,
    steps: usize,
    seed: u64,
    threads: usize,
) -> Vec<sim::SensorFrame> {
    let robot = Robot::by_name(robot).unwrap();
    let mut b = Batch::new(
        &robot,
        SimConfig::default(),
        Randomization::paper(),
        3,
        seed,
        threads,
    )
    .unwrap();
    assert_eq!(b.env(0).engine(), engine);
    let home = b.model().default_targets();
    let mut out = Vec::new();
    for s in 0..steps {
        let targets: Vec<f32> = (0..b.len())
            .flat_map(|_| {
                home.iter()
                    .enumerate()
                    .map(move |(i, q)| q + 0.2 * (0.3 * s as f32 + i as f32).sin())
            })
            .collect();
        b.step(&targets).unwrap();
        out.extend(b.frames().cloned());
    }
    out
}

#[test]
fn same_seed_same_trajectory_different_seed_differs() {
    // g1_12dof runs in rapier; g1_sagittal in the planar engine, for 6 s to
    // pass the first push at 5 s. One thread steps the batch on the calling
    // thread, two through the pool.
    use sim::Engine::{Planar, Rapier};
    for (robot, engine, steps) in [("g1_12dof", Rapier, 40), ("g1_sagittal", Planar, 300)] {
        let rollout = |seed, threads| rollout(robot, engine, steps, seed, threads);
        let a = rollout(11, 2);
        assert_eq!(
            a,
            rollout(11, 2),
            "{robot}: same seed and threads must be bit-identical"
        );
        assert_eq!(
            a,
            rollout(11, 1),
            "{robot}: each env is stepped on one thread, so the thread count must not matter"
        );
        assert_ne!(a, rollout(12, 2), "{robot}: different seeds must differ");
    }
}

#[test]
fn sagittal_robot_stays_in_its_plane() {
    // rapier holds the root in its plane with a constraint, so it can drift
    // by rounding; the planar engine has no out-of-plane coordinates at all.
    use rand::{Rng, SeedableRng};
    let robot = Robot::by_name("g1_sagittal").unwrap();
    for engine in [sim::Engine::Rapier, sim::Engine::Planar] {
        let config = SimConfig {
            engine,
            ..SimConfig::default()
        };
        let mut e = env(&robot, config, 5);
        let home = default_targets(&e);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut targets = home.clone();
        for s in 0..500 {
            if s % 10 == 0 {
                targets = home
                    .iter()
                    .map(|q| q + rng.random_range(-0.5..0.5))
                    .collect();
            }
            let f = e.step(&targets).unwrap();
            // A rotation about world y alone has no x or z quaternion part: the
            // roll and yaw it carries are 2 asin|q_x| and 2 asin|q_z|.
            let [qx, _, qz, _] = f.base_quat;
            let (roll, yaw) = (2.0 * qx.abs().asin(), 2.0 * qz.abs().asin());
            assert!(
                f.base_pos[1].abs() < 1e-6 && roll < 1e-6 && yaw < 1e-6,
                "{engine:?}: left the plane at step {s}: y {} roll {roll} yaw {yaw}",
                f.base_pos[1]
            );
        }
    }
}

#[test]
fn bad_targets_are_rejected_with_the_field_named() {
    let robot = Robot::by_name("g1_sagittal").unwrap();
    let mut e = env(&robot, SimConfig::default(), 5);
    let err = e.step(&[0.0; 3]).unwrap_err().to_string();
    assert!(
        err.contains("targets") && err.contains("expected 6"),
        "{err}"
    );
    let err =
        RobotDescription::from_toml_str(&G1_29DOF_TOML.replace("mass = 3.814", "mass = -1.0"))
            .unwrap_err()
            .to_string();
    assert!(err.contains("link.pelvis.mass"), "{err}");
}

#[test]
fn forward_kinematics_places_the_feet_where_the_simulator_has_them() {
    // Free G1 under random targets for 1.5 s (it tumbles: the base turns
    // far from upright); the base pose composed with Model::body_frames at
    // the sensed joint angles must put each foot where rapier's bodies are.
    let robot = Robot::by_name("g1_29dof").unwrap();
    let mut e = env(&robot, SimConfig::default(), 5);
    let home = default_targets(&e);
    let mut rng = 12345u64;
    let mut worst = 0.0f64;
    for s in 0..75 {
        let targets: Vec<f32> = home
            .iter()
            .map(|q| {
                rng = rng
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                q + ((rng >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 1.5
            })
            .collect();
        let f = e.step(&targets).unwrap().clone();
        if s % 5 != 4 {
            continue;
        }
        let q: Vec<f64> = f.q.iter().map(|&v| v as f64).collect();
        let frames = e.model().body_frames(&q).unwrap();
        let rot = sim::math::quat_to_matrix(f.base_quat.map(|v| v as f64));
        for (foot, &b) in e.foot_positions().iter().zip(&e.model().feet) {
            let p = frames[b].pos;
            for k in 0..3 {
                let world = (0..3).map(|j| rot[k][j] * p[j]).sum::<f64>() + f.base_pos[k] as f64;
                worst = worst.max((world - foot[k] as f64).abs());
            }
        }
    }
    assert!(worst < 1e-4, "FK and the simulator disagree by {worst} m");
    let (body, _) = e.model().link("left_wrist_yaw_link").unwrap();
    assert!(body > 0);
    assert!(e.model().link("no_such_link").is_none());
    assert!(e.model().body_frames(&[0.0; 3]).is_err());
}
