//! The planar engine: it picks itself only where it is exact, and on the
//! planar G1 it agrees with rapier standing, falling and swinging, conserves
//! energy and holds joint limits. (Its determinism is tested with rapier's,
//! in `physics.rs`.)

use std::sync::Arc;

use sim::{Engine, Env, Model, Randomization, Robot, SimConfig};

fn sagittal_model() -> Model {
    Model::resolve(&Robot::by_name("g1_sagittal").unwrap()).unwrap()
}

fn env_of(model: Model, engine: Engine, config: SimConfig, seed: u64) -> Env {
    let config = SimConfig { engine, ..config };
    let e = Env::new(Arc::new(model), config, Randomization::none(), seed, 0).unwrap();
    assert_eq!(e.engine(), engine);
    e
}

fn home(e: &Env) -> Vec<f32> {
    e.model().default_targets()
}

/// The planar G1 with its root `height` m above the floor.
fn lifted(height: f64) -> Model {
    let mut m = sagittal_model();
    m.base_height = height;
    m
}

/// The default settings with one physics step per control step, so that a
/// test sees every physics step's state.
fn physics_rate() -> SimConfig {
    SimConfig {
        decimation: 1,
        ..SimConfig::default()
    }
}

fn stiff() -> SimConfig {
    SimConfig {
        gain_scale: 5.0,
        ..SimConfig::default()
    }
}

#[test]
fn auto_picks_the_planar_engine_only_where_it_is_exact() {
    let model = |name: &str| Arc::new(Model::resolve(&Robot::by_name(name).unwrap()).unwrap());
    let auto = |name: &str| {
        Env::new(
            model(name),
            SimConfig::default(),
            Randomization::none(),
            0,
            0,
        )
        .unwrap()
        .engine()
    };
    assert_eq!(auto("g1_sagittal"), Engine::Planar);
    assert_eq!(auto("g1_12dof"), Engine::Rapier);
    assert_eq!(auto("g1_29dof"), Engine::Rapier);
    let planar = SimConfig {
        engine: Engine::Planar,
        ..SimConfig::default()
    };
    let err = Env::new(model("g1_12dof"), planar, Randomization::none(), 0, 0)
        .err()
        .expect("a free-root robot is not planar")
        .to_string();
    assert!(
        err.starts_with("engine:") && err.contains("sagittal plane"),
        "{err}"
    );
    assert_eq!("planar".parse::<Engine>().unwrap(), Engine::Planar);
    let err = "mujoco".parse::<Engine>().unwrap_err().to_string();
    assert!(err.contains("engine") && err.contains("mujoco"), "{err}");
}

#[test]
fn planar_and_rapier_agree_standing() {
    // 5 s of PD stance (gains × 5) on flat ground: the robot settles, leans
    // and sways a few cm; both engines must follow the same path.
    let mut r = env_of(sagittal_model(), Engine::Rapier, stiff(), 0);
    let mut p = env_of(sagittal_model(), Engine::Planar, stiff(), 0);
    let targets = home(&r);
    let mg = r.model().total_mass() * 9.81;
    let mut worst = [0.0f32; 4];
    for s in 0..250 {
        let fr = r.step(&targets).unwrap().clone();
        let fp = p.step(&targets).unwrap();
        let dq =
            fr.q.iter()
                .zip(&fp.q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
        let d = [
            (fr.base_pos[2] - fp.base_pos[2]).abs(),
            (fr.base_pos[0] - fp.base_pos[0]).abs(),
            (fr.base_quat[1] - fp.base_quat[1]).abs(),
            dq,
        ];
        for (w, d) in worst.iter_mut().zip(d) {
            *w = w.max(d);
        }
        if s >= 25 {
            let fz: f32 = fp.foot_fz.iter().sum();
            assert!(
                ((fz as f64 - mg) / mg).abs() < 0.02,
                "step {s}: Σ Fz {fz} N against m g {mg} N"
            );
        }
    }
    eprintln!(
        "standing, rapier vs planar: |Δz| {} |Δx| {} |Δq_y| {} |Δq| {}",
        worst[0], worst[1], worst[2], worst[3]
    );
    assert!(worst[0] < 5e-4, "base height differs by {} m", worst[0]);
    assert!(worst[1] < 3e-3, "base x differs by {} m", worst[1]);
    assert!(
        worst[2] < 2e-3,
        "base pitch quaternion differs by {}",
        worst[2]
    );
    assert!(worst[3] < 5e-3, "a joint angle differs by {} rad", worst[3]);
}

/// Targets that swing both legs: hips ±0.6 rad, knees 0.3…1.1, ankles ±0.3.
fn swing(home: &[f32], s: usize) -> Vec<f32> {
    let t = s as f32 * 0.02;
    home.iter()
        .enumerate()
        .map(|(i, q)| {
            let phase = if i < 3 { 0.0 } else { std::f32::consts::PI };
            let a = [0.6, 0.4, 0.3][i % 3];
            let knee = if i % 3 == 1 { 0.4 } else { 0.0 };
            q + knee + a * (6.0 * t + phase).sin()
        })
        .collect()
}

#[test]
fn planar_and_rapier_agree_in_flight_under_tilted_gravity() {
    // 1 s of free fall from 10 m under g̃ tilted 5° forward, legs swinging:
    // the mass matrix, the Coriolis forces, the gravity field and the
    // implicit damping, without contacts.
    let mut r = env_of(lifted(10.0), Engine::Rapier, SimConfig::default(), 0);
    let mut p = env_of(lifted(10.0), Engine::Planar, SimConfig::default(), 0);
    let g = sim::tilted_gravity(5f32.to_radians(), [1.0, 0.0]);
    r.set_gravity(g);
    p.set_gravity(g);
    let h = home(&r);
    let (mut dq, mut dx, mut dpitch, mut dfoot) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    for s in 0..50 {
        let targets = swing(&h, s);
        let fr = r.step(&targets).unwrap().clone();
        let fp = p.step(&targets).unwrap();
        assert!(
            fp.body_on_floor.iter().all(|c| !c),
            "it must stay in the air"
        );
        for (a, b) in fr.q.iter().zip(&fp.q) {
            dq = dq.max((a - b).abs());
        }
        dx = dx.max((fr.base_pos[0] - fp.base_pos[0]).abs());
        dx = dx.max((fr.base_pos[2] - fp.base_pos[2]).abs());
        dpitch = dpitch.max((fr.base_quat[1] - fp.base_quat[1]).abs());
        for (a, b) in r.foot_positions().iter().zip(p.foot_positions()) {
            for k in 0..3 {
                dfoot = dfoot.max((a[k] - b[k]).abs());
            }
        }
    }
    let vx = p.frame().lin_vel_world[0];
    eprintln!(
        "flight, rapier vs planar: |Δq| {dq} |Δx|,|Δz| {dx} |Δq_y| {dpitch} |Δfoot| {dfoot}; planar v_x {vx}"
    );
    assert!(dq < 2e-3, "a joint angle differs by {dq} rad");
    assert!(dx < 2e-3, "the base position differs by {dx} m");
    assert!(dfoot < 2e-3, "a foot body's origin differs by {dfoot} m");
    assert!(
        dpitch < 2e-3,
        "the base pitch quaternion differs by {dpitch}"
    );
    assert_eq!(
        p.tilt_force_total().map(|f| (f * 1e3).round()),
        r.tilt_force_total().map(|f| (f * 1e3).round()),
        "both apply Σ m_i (g̃ − g0)"
    );
}

/// Targets that step in place: each leg in turn flexes hip, knee and ankle
/// (−0.4, +0.8, −0.4 rad at the peak) for half of a 1.05 s cycle and puts its
/// foot down again, so that every half cycle has a touchdown.
fn stepping(home: &[f32], s: usize) -> Vec<f32> {
    let t = s as f32 * 0.02;
    home.iter()
        .enumerate()
        .map(|(i, q)| {
            let phase = if i < 3 { 0.0 } else { std::f32::consts::PI };
            let lift = 0.8 * (6.0 * t + phase).sin().max(0.0);
            q + [-0.5, 1.0, -0.5][i % 3] * lift
        })
        .collect()
}

#[test]
fn planar_and_rapier_agree_through_touchdowns() {
    // 1.2 s of stepping in place at the policy's gains: two touchdowns,
    // double support and lift-off, where walking gaits live. The engines
    // disagreed here while rapier solved contacts with its own defaults (one
    // sweep of each pass, friction in the relax pass only): a touchdown
    // force of 283 N against 139 N, the base 4.6 mm apart after 1 s.
    let mut r = env_of(sagittal_model(), Engine::Rapier, SimConfig::default(), 0);
    let mut p = env_of(sagittal_model(), Engine::Planar, SimConfig::default(), 0);
    let h = home(&r);
    let (mut dx, mut dpitch, mut dq, mut dfz) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let mut touchdowns = 0;
    let mut was_in_air = [false; 2];
    for s in 0..60 {
        let targets = stepping(&h, s);
        let fr = r.step(&targets).unwrap().clone();
        let fp = p.step(&targets).unwrap();
        dx = dx.max((fr.base_pos[0] - fp.base_pos[0]).abs());
        dx = dx.max((fr.base_pos[2] - fp.base_pos[2]).abs());
        dpitch = dpitch.max((fr.base_quat[1] - fp.base_quat[1]).abs());
        for (a, b) in fr.q.iter().zip(&fp.q) {
            dq = dq.max((a - b).abs());
        }
        for (foot, (a, b)) in fr.foot_fz.iter().zip(&fp.foot_fz).enumerate() {
            // Force differences relative to the larger force, with 10 N of slack.
            dfz = dfz.max((a - b).abs() / (10.0 + a.abs().max(b.abs())));
            if *b > 0.0 && was_in_air[foot] {
                touchdowns += 1;
            }
            was_in_air[foot] = *b == 0.0;
        }
    }
    eprintln!(
        "stepping, rapier vs planar: |Δx|,|Δz| {dx} |Δq_y| {dpitch} |Δq| {dq} foot Fz {:.1} %, {touchdowns} touchdowns",
        100.0 * dfz
    );
    assert!(touchdowns >= 2, "the feet must come down ({touchdowns})");
    assert!(dx < 1.5e-3, "the base position differs by {dx} m");
    assert!(
        dpitch < 1e-3,
        "the base pitch quaternion differs by {dpitch}"
    );
    assert!(dq < 3e-3, "a joint angle differs by {dq} rad");
    assert!(dfz < 0.08, "a foot force differs by {:.1} %", 100.0 * dfz);
}

#[test]
fn both_engines_report_the_base_velocity_the_step_ends_with() {
    // In free fall, semi-implicit Euler moves the base by Δt v⁺: the velocity
    // reported after a physics step must be the one its positions moved
    // with. rapier's rigid-body copy of a multibody link's velocity is one
    // step old (off by g Δt = 0.049 m/s here), and the policy observed it.
    let config = physics_rate();
    for engine in [Engine::Rapier, Engine::Planar] {
        let mut e = env_of(lifted(10.0), engine, config.clone(), 0);
        let dt = config.physics_dt;
        let h = home(&e);
        let pitch = |q: [f32; 4]| 2.0 * q[1].atan2(q[3]);
        let (mut z, mut phi) = (e.frame().base_pos[2], pitch(e.frame().base_quat));
        let (mut dv, mut dw) = (0.0f32, 0.0f32);
        for s in 0..100 {
            let f = e.step(&swing(&h, s / 4)).unwrap();
            dv = dv.max((f.lin_vel_world[2] - (f.base_pos[2] - z) / dt).abs());
            dw = dw.max((f.ang_vel_world[1] - (pitch(f.base_quat) - phi) / dt).abs());
            (z, phi) = (f.base_pos[2], pitch(f.base_quat));
        }
        eprintln!("{engine:?}: |v_z − Δz/Δt| {dv} m/s, |ω_y − Δφ/Δt| {dw} rad/s");
        assert!(dv < 1e-3, "{engine:?}: v_z differs from Δz/Δt by {dv} m/s");
        assert!(
            dw < 1e-3,
            "{engine:?}: ω_y differs from Δφ/Δt by {dw} rad/s"
        );
    }
}

/// Floating with g̃ = 0 (the field cancels g0 on every body), the legs
/// swinging for 1 s at physics step `dt`: (Σ τ Δq, ΔKE, Σ |τ Δq|) [J].
fn floating_work_and_energy(dt: f32) -> (f64, f64, f64) {
    let config = SimConfig {
        physics_dt: dt,
        decimation: (0.02 / dt).round() as usize,
        ..SimConfig::default()
    };
    let mut p = env_of(lifted(10.0), Engine::Planar, config, 0);
    p.set_gravity([0.0, 0.0, 0.0]);
    let h = home(&p);
    let (ke0, _) = p.energy();
    let (mut work, mut abs_work) = (0.0f64, 0.0f64);
    for s in 0..50 {
        let f = p.step(&swing(&h, s)).unwrap();
        work += (f.total_work_pos() - f.total_work_neg()) as f64;
        abs_work += (f.total_work_pos() + f.total_work_neg()) as f64;
    }
    (work, p.energy().0 - ke0, abs_work)
}

#[test]
fn planar_work_converges_to_the_kinetic_energy_change() {
    // All the work the actuators do is kinetic energy, up to the semi-
    // implicit Euler step's own dissipation, ½ Δq̇ᵀ M Δq̇ per step, which is
    // first order in dt (rapier's, with the same integrator, is the same:
    // see planar_and_rapier_agree_in_flight_under_tilted_gravity). So the
    // gap must shrink tenfold with the step and be under 1 % at 0.5 ms.
    let (w_coarse, ke_coarse, abs_coarse) = floating_work_and_energy(0.005);
    let (w_fine, ke_fine, abs_fine) = floating_work_and_energy(0.0005);
    let gap_coarse = (w_coarse - ke_coarse) / abs_coarse;
    let gap_fine = (w_fine - ke_fine) / abs_fine;
    eprintln!(
        "planar work-energy: dt 5 ms: Σ τ Δq = {w_coarse:.3} J, ΔKE = {ke_coarse:.3} J, Σ|W| = {abs_coarse:.1} J; \
         dt 0.5 ms: {w_fine:.3} J, {ke_fine:.3} J, {abs_fine:.1} J"
    );
    assert!(ke_fine > 5.0, "the legs must move (ΔKE {ke_fine} J)");
    assert!(
        gap_fine.abs() < 0.01,
        "at 0.5 ms Σ τ Δq = {w_fine} J but ΔKE = {ke_fine} J"
    );
    assert!(
        gap_fine.abs() < 0.2 * gap_coarse.abs(),
        "the gap must be first order in dt: {gap_coarse} at 5 ms, {gap_fine} at 0.5 ms"
    );
}

#[test]
fn both_engines_stop_a_joint_at_its_limit_without_passing_it() {
    // In the air, the left knee's target ramped through its lower limit at
    // 0.5 rad/s: a joint that reaches a limit slowly stops on it. Both
    // engines' limits are speculative (within 0.02 rad); rapier's used to act
    // only once passed (vendor/rapier3d/PDWLAB_PATCH.md), so the knee crossed
    // it on every step it pressed there and was kicked back.
    let config = physics_rate();
    for engine in [Engine::Rapier, Engine::Planar] {
        let mut e = env_of(lifted(10.0), engine, config.clone(), 0);
        e.set_gravity([0.0, 0.0, 0.0]);
        let lower = e.model().actuators[1].limits.0;
        let mut targets = home(&e);
        let start = targets[1];
        let mut past = 0.0f64;
        for s in 0..400 {
            targets[1] = start - 0.0025 * s as f32;
            let f = e.step(&targets).unwrap();
            past = past.max(lower - f.q[1] as f64);
        }
        eprintln!("{engine:?}: the knee passed its limit by at most {past} rad");
        assert!(
            targets[1] < (lower - 0.3) as f32,
            "the target must pass the limit"
        );
        assert!(
            past < 1e-4,
            "{engine:?}: the knee passed its limit by {past} rad"
        );
    }
}

#[test]
fn planar_joint_limits_stop_the_joint() {
    // In the air, the left knee driven 1 rad below its lower limit and the
    // right ankle 1 rad above its upper one, for 1 s.
    for joint_limits in [true, false] {
        let config = SimConfig {
            joint_limits,
            ..SimConfig::default()
        };
        let mut p = env_of(lifted(10.0), Engine::Planar, config, 0);
        p.set_gravity([0.0, 0.0, 0.0]);
        let model = p.model().clone();
        let knee = &model.actuators[1];
        let ankle = &model.actuators[5];
        let mut targets = home(&p);
        targets[1] = (knee.limits.0 - 1.0) as f32;
        targets[5] = (ankle.limits.1 + 1.0) as f32;
        let mut past = 0.0f64;
        for s in 0..50 {
            let f = p.step(&targets).unwrap();
            if s >= 10 {
                past = past
                    .max(knee.limits.0 - f.q[1] as f64)
                    .max(f.q[5] as f64 - ankle.limits.1);
            }
        }
        if joint_limits {
            assert!(past < 0.01, "a joint passed its limit by {past} rad");
        } else {
            assert!(
                past > 0.3,
                "without limits the drive must pass them (by {past} rad)"
            );
        }
    }
}
