//! The task on the simulator, the study files, and whole smoke-scale runs.

use std::path::PathBuf;

use locomotion::run::{self, RunSpec};
use locomotion::spec::{Condition, Scale, Study, apply_overrides};
use locomotion::{LocomotionEnv, TaskOptions};
use rl::VecEnv;
use sim::{Engine, Randomization, Robot};

fn experiments() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../experiments")
}

fn opts(envs: usize, fixed: Option<[f64; 3]>) -> TaskOptions {
    TaskOptions {
        envs,
        seed: 3,
        threads: 1,
        history: 5,
        episode_seconds: 20.0,
        guidance: true,
        fixed_commands: fixed.map(|c| vec![c; envs]),
        record_strides: false,
        randomization: Randomization::none(),
        engine: Engine::Auto,
        amp: None,
        gait: locomotion::reward::GaitShaping::default(),
    }
}

#[test]
fn observation_and_action_sizes_match_the_paper() {
    let robot = Robot::by_name("g1_29dof").unwrap();
    let env = LocomotionEnv::new(&robot, &Condition::default(), opts(1, None)).unwrap();
    // tab:impl_ppo: actor 96 × 5 = 480, critic 99 × 5 = 495, 29 actions.
    assert_eq!(env.obs_dim(), 480);
    assert_eq!(env.critic_obs_dim(), 495);
    assert_eq!(env.action_dim(), 29);
    assert_eq!(env.episode_steps(), 1000);
    let planar = LocomotionEnv::new(
        &Robot::by_name("g1_sagittal").unwrap(),
        &Condition::default(),
        opts(1, None),
    )
    .unwrap();
    assert_eq!(planar.obs_dim(), (9 + 3 * 6) * 5);
}

fn slope() -> Condition {
    Condition {
        tilt: true,
        ..Condition::default()
    }
}

fn gravity_after_one_step(cond: &Condition, k: f64, cmd: [f64; 3]) -> ([f64; 3], [f64; 3], f64) {
    let robot = Robot::by_name("g1_sagittal").unwrap();
    let mut env = LocomotionEnv::new(&robot, cond, opts(1, Some(cmd))).unwrap();
    env.set_progress(k);
    let zeros = vec![0.0; env.action_dim()];
    env.step(&zeros).unwrap();
    let e = env.sim().env(0);
    (
        e.gravity(),
        e.tilt_force_total(),
        env.sim().model().total_mass(),
    )
}

#[test]
fn the_tilt_field_follows_the_command_and_the_schedule() {
    let g = 9.81f64;
    let deg = |x: f64| x.to_radians();
    // Full assistance, forward command: θ_eff = 5° along +x.
    let (gv, force, mass) = gravity_after_one_step(&slope(), 0.0, [1.0, 0.0, 0.0]);
    let want = [g * deg(5.0).sin(), 0.0, -g * deg(5.0).cos()];
    for k in 0..3 {
        assert!((gv[k] - want[k]).abs() < 1e-4, "g̃ = {gv:?}");
    }
    assert!(((gv[0].powi(2) + gv[1].powi(2) + gv[2].powi(2)).sqrt() - g).abs() < 1e-4);
    // The per-link forces sum to M (g̃ − g0).
    let dg = [want[0], 0.0, want[2] + g];
    for k in 0..3 {
        assert!(
            (force[k] - mass * dg[k]).abs() < 1e-3 * mass,
            "Σ F = {force:?}, M (g̃ − g0) = {:?}",
            dg.map(|x| x * mass)
        );
    }
    // Backward command: θ_back = 3° the other way.
    let (gv, _, _) = gravity_after_one_step(&slope(), 0.0, [-0.6, 0.0, 0.0]);
    assert!((gv[0] + g * deg(3.0).sin()).abs() < 1e-4, "{gv:?}");
    // Halfway through the transition: θ = 2.5°.
    let (gv, _, _) = gravity_after_one_step(&slope(), 175.0, [1.0, 0.0, 0.0]);
    assert!((gv[0] - g * deg(2.5).sin()).abs() < 1e-4, "{gv:?}");
    // After K_t: nominal gravity, no force.
    let (gv, force, _) = gravity_after_one_step(&slope(), 200.0, [1.0, 0.0, 0.0]);
    assert_eq!(gv, [0.0, 0.0, -9.81f32 as f64]);
    assert!(force.iter().all(|f| f.abs() < 1e-6));
    // The permanent tilt keeps θ_init after K_t.
    let perm = Condition {
        permanent_tilt: true,
        ..slope()
    };
    let (gv, _, _) = gravity_after_one_step(&perm, 300.0, [1.0, 0.0, 0.0]);
    assert!((gv[0] - g * deg(5.0).sin()).abs() < 1e-4, "{gv:?}");
    // No tilt without the switch; and none for a stationary command.
    let (gv, _, _) = gravity_after_one_step(&Condition::default(), 0.0, [1.0, 0.0, 0.0]);
    assert_eq!(gv[0], 0.0);
    let (gv, _, _) = gravity_after_one_step(&slope(), 0.0, [0.0, 0.0, 0.0]);
    assert_eq!(gv[0], 0.0);
}

#[test]
fn every_study_file_parses_with_its_fixed_condition_ids() {
    let expected: &[(&str, &[&str])] = &[
        (
            "forward.toml",
            &[
                "flat",
                "flat-vb",
                "flat-vb-pw",
                "slope-vb",
                "slope-vb-pw",
                "slope-pw",
            ],
        ),
        (
            "tilt-sweep.toml",
            &["tilt-0", "tilt-3", "tilt-4", "tilt-5", "tilt-6", "tilt-8"],
        ),
        ("permanent-tilt.toml", &["no-tilt", "permanent-tilt"]),
        (
            "omni.toml",
            &["baseline", "ours", "baseline-amp", "ours-amp"],
        ),
        (
            "architecture.toml",
            &["baseline-mlp", "ours-mlp", "baseline-lstm", "ours-lstm"],
        ),
    ];
    let mut files: Vec<String> = std::fs::read_dir(experiments())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    files.sort();
    assert_eq!(files.len(), expected.len(), "{files:?}");
    for (file, ids) in expected {
        let s = Study::load(&experiments().join(file)).unwrap_or_else(|e| panic!("{e}"));
        let got: Vec<&str> = s.conditions.iter().map(|(c, _)| c.as_str()).collect();
        assert_eq!(&got, ids, "{file}");
        for scale in ["paper", "laptop", "smoke"] {
            assert!(s.scales.contains_key(scale), "{file} lacks scale {scale}");
        }
        assert_eq!(s.scale("paper").unwrap().robot, "g1_29dof");
        assert_eq!(s.scale("paper").unwrap().updates, 15_000);
    }
    // Spot checks against the paper.
    let fwd = Study::load(&experiments().join("forward.toml")).unwrap();
    assert_eq!(fwd.seeds, vec![42, 123, 7, 0, 256]);
    let full = fwd.condition("slope-vb-pw").unwrap();
    assert!(full.tilt && full.velocity_band && full.positive_work && !full.bilateral_flight);
    assert_eq!((full.k_w, full.k_t, full.vb_cap), (100.0, 200.0, 1.0));
    let flat = fwd.condition("flat").unwrap();
    assert!(!flat.tilt && !flat.velocity_band && !flat.positive_work);
    assert_eq!(fwd.scale("laptop").unwrap().robot, "g1_sagittal");
    let omni = Study::load(&experiments().join("omni.toml")).unwrap();
    assert_eq!(omni.seeds, vec![43, 42, 123]);
    let ours = omni.condition("ours-amp").unwrap();
    assert!(ours.amp && ours.tilt && ours.bilateral_flight && ours.command_curriculum);
    assert_eq!(
        (ours.k_w, ours.vb_cap, ours.amp_task_weight),
        (150.0, 1.2, 0.9)
    );
    assert_eq!(omni.scale("laptop").unwrap().robot, "g1_12dof");
    let sweep = Study::load(&experiments().join("tilt-sweep.toml")).unwrap();
    assert_eq!(sweep.condition("tilt-8").unwrap().theta_init_deg, 8.0);
    assert_eq!(sweep.seeds, vec![42, 123, 7]);
    let perm = Study::load(&experiments().join("permanent-tilt.toml")).unwrap();
    let p = perm.condition("permanent-tilt").unwrap();
    assert!(p.permanent_tilt && p.tilt && p.velocity_band && !p.positive_work);
}

fn parse_err(src: &str) -> String {
    Study::parse(src, "bad.toml").unwrap_err().to_string()
}

const MINIMAL: &str = r#"
name = "s"
title = "t"
seeds = [1]
[condition.a]
[scale.smoke]
robot = "g1_sagittal"
"#;

#[test]
fn bad_study_files_name_the_file_the_key_and_the_problem() {
    assert!(Study::parse(MINIMAL, "ok.toml").is_ok());
    let e = parse_err(&MINIMAL.replace("[condition.a]", "[condition.a]\ntilt = \"yes\""));
    assert!(
        e.contains("bad.toml") && e.contains("condition.a") && e.contains("tilt"),
        "{e}"
    );
    let e = parse_err(&MINIMAL.replace("[condition.a]", "[condition.a]\ntlit = true"));
    assert!(
        e.contains("condition.a") && e.contains("tlit") && e.contains("unknown key"),
        "{e}"
    );
    let e = parse_err(&MINIMAL.replace("[condition.a]", "[condition.a]\nk_t = 50.0"));
    assert!(e.contains("k_t") && e.contains("k_w"), "{e}");
    let e = parse_err(&MINIMAL.replace("robot = \"g1_sagittal\"", "robot = \"g2\""));
    assert!(
        e.contains("scale.smoke") && e.contains("robot") && e.contains("g2"),
        "{e}"
    );
    let e = parse_err(&MINIMAL.replace("seeds = [1]", "seeds = []"));
    assert!(e.contains("seeds"), "{e}");
    let e = parse_err(&MINIMAL.replace("seeds = [1]", "seeds = [1, 1]"));
    assert!(e.contains("seeds") && e.contains("twice"), "{e}");
    let e = parse_err(&MINIMAL.replace("name = \"s\"", "nmae = \"s\""));
    assert!(e.contains("nmae"), "{e}");
    let e = parse_err("name = ");
    assert!(e.contains("bad.toml") && e.contains("TOML"), "{e}");
    let e = parse_err(&MINIMAL.replace("[condition.a]", "[condition.A]"));
    assert!(e.contains("condition.A"), "{e}");
    // Labels are printed by every export: no control characters.
    let e = parse_err(&MINIMAL.replace("[condition.a]", "[condition.a]\nlabel = \"a\\u0000b\""));
    assert!(
        e.contains("label") && e.contains("control characters"),
        "{e}"
    );
    // Tilt pairs name a flat and a tilted condition of the study.
    let pairs = |p: &str| {
        MINIMAL
            .replace("seeds = [1]", &format!("seeds = [1]\ntilt_pairs = {p}"))
            .replace("[condition.a]", "[condition.a]\n[condition.b]\ntilt = true")
    };
    assert!(Study::parse(&pairs(r#"[["a", "b"]]"#), "ok.toml").is_ok());
    let e = parse_err(&pairs(r#"[["b", "a"]]"#));
    assert!(
        e.contains("tilt_pairs[0]") && e.contains("without the tilt"),
        "{e}"
    );
    let e = parse_err(&pairs(r#"[["a", "c"]]"#));
    assert!(e.contains("tilt_pairs[0]") && e.contains("`c`"), "{e}");
}

#[test]
fn a_study_names_a_shared_scale_set_and_overrides_it_key_by_key() {
    let shared = MINIMAL.replace("seeds = [1]", "seeds = [1]\nscales = \"g1_12dof\"");
    // The set's scales, the study's own keys on top, its own scale added.
    let s = Study::parse(
        &shared.replace(
            "[scale.smoke]\nrobot = \"g1_sagittal\"",
            "[scale.smoke]\nomni_episodes = 24\n[scale.tiny]\nrobot = \"g1_sagittal\"",
        ),
        "ok.toml",
    )
    .unwrap();
    let smoke = s.scale("smoke").unwrap();
    assert_eq!(
        (smoke.robot.as_str(), smoke.omni_episodes, smoke.envs),
        ("g1_12dof", 24, 4)
    );
    assert_eq!(s.scale("laptop").unwrap().updates, 4000);
    assert_eq!(s.scale("paper").unwrap().robot, "g1_29dof");
    assert_eq!(s.scale("tiny").unwrap().robot, "g1_sagittal");
    // A set alone is enough: no [scale.*] of the study's own.
    let bare = shared.replace("[scale.smoke]\nrobot = \"g1_sagittal\"", "");
    assert_eq!(Study::parse(&bare, "ok.toml").unwrap().scales.len(), 3);
    // Unknown set, wrong type, a bad override: named.
    let e = parse_err(&shared.replace("g1_12dof", "g3"));
    assert!(
        e.contains("scales") && e.contains("`g3`") && e.contains("sagittal"),
        "{e}"
    );
    let e = parse_err(&shared.replace("\"g1_12dof\"", "3"));
    assert!(e.contains("scales") && e.contains("string"), "{e}");
    let e = parse_err(&shared.replace("robot = \"g1_sagittal\"", "envs = -1"));
    assert!(e.contains("scale.smoke") && e.contains("envs"), "{e}");
    // No set and no scales: the error says how to give them.
    let e = parse_err(&MINIMAL.replace("[scale.smoke]\nrobot = \"g1_sagittal\"", ""));
    assert!(e.contains("scale") && e.contains("scales"), "{e}");
    // Every shared set parses as scales alone.
    for (name, _) in locomotion::spec::SHARED_SCALES {
        let s = Study::parse(&bare.replace("g1_12dof", name), name).unwrap();
        assert!(s.scales.contains_key("smoke"), "{name}");
    }
}

/// The error `--set set` gives, as the user reads it.
fn override_err(c: &mut Condition, s: &mut Scale, set: &str) -> String {
    apply_overrides(c, s, &[set.to_string()])
        .unwrap_err()
        .to_string()
}

#[test]
fn overrides_set_condition_and_scale_fields_and_reject_unknown_keys() {
    let (mut c, mut s) = (Condition::default(), Scale::default());
    let sets: Vec<String> = [
        "updates=40",
        "tilt=true",
        "theta_init_deg=4",
        "mlp_hidden=[64, 32]",
        "policy=mlp",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    apply_overrides(&mut c, &mut s, &sets).unwrap();
    assert_eq!(s.updates, 40);
    assert!(c.tilt);
    assert_eq!(c.theta_init_deg, 4.0);
    assert_eq!(s.mlp_hidden, vec![64, 32]);
    assert_eq!(c.policy, locomotion::spec::PolicyKind::Mlp);
    let e = override_err(&mut c, &mut s, "updatez=3");
    assert!(e.contains("updatez") && e.contains("unknown key"), "{e}");
    let e = override_err(&mut c, &mut s, "updates=-3");
    assert!(e.contains("updates"), "{e}");
    let e = override_err(&mut c, &mut s, "updates");
    assert!(e.contains("KEY=VALUE"), "{e}");
}

#[test]
fn the_settle_fraction_shrinks_the_kl_target_over_the_last_updates() {
    let mut s = Scale::default();
    assert_eq!(s.kl_scale_at(0, 100), 1.0, "off by default");
    assert_eq!(s.kl_scale_at(99, 100), 1.0);
    s.settle_fraction = 0.25;
    // Updates 1–75 keep the target; 76–100 shrink it: 25/25 … 1/25.
    assert_eq!(s.kl_scale_at(74, 100), 1.0);
    assert_eq!(s.kl_scale_at(75, 100), 1.0);
    assert_eq!(s.kl_scale_at(80, 100), 0.8);
    assert_eq!(s.kl_scale_at(99, 100), 0.04);
    let mut c = Condition::default();
    let e = override_err(&mut c, &mut s, "settle_fraction=1");
    assert!(e.contains("settle_fraction") && e.contains("[0, 1)"), "{e}");
}

#[test]
fn the_kl_target_is_a_scale_key_that_reaches_the_ppo_settings() {
    assert_eq!(smoke_spec(1, &[]).ppo_config().desired_kl, Some(0.01));
    let spec = smoke_spec(1, &["desired_kl=0.02"]);
    assert_eq!(spec.ppo_config().desired_kl, Some(0.02));
    let (mut c, mut s) = (Condition::default(), Scale::default());
    for bad in ["desired_kl=0", "desired_kl=-0.01"] {
        let e = override_err(&mut c, &mut s, bad);
        assert!(e.contains("desired_kl") && e.contains("positive"), "{e}");
    }
}

/// The gait clock's keys reach the task's shaping, and a contact weight
/// without a clock, a negative period or weight are refused by name.
#[test]
fn the_gait_clock_keys_reach_the_task_and_bad_values_are_refused() {
    assert_eq!(smoke_spec(1, &[]).gait_shaping().clock_period, 0.0);
    let spec = smoke_spec(1, &["gait_clock_period=0.8", "gait_contact_reward=0.18"]);
    let g = spec.gait_shaping();
    assert_eq!((g.clock_period, g.contact_weight), (0.8, 0.18));
    let (mut c, mut s) = (Condition::default(), Scale::default());
    let e = override_err(&mut c, &mut s, "gait_contact_reward=0.18");
    assert!(
        e.contains("gait_contact_reward") && e.contains("gait_clock_period"),
        "{e}"
    );
    for (bad, key) in [
        ("gait_clock_period=-0.8", "gait_clock_period"),
        ("gait_contact_reward=-1", "gait_contact_reward"),
    ] {
        let (mut c, mut s) = (Condition::default(), Scale::default());
        let e = override_err(&mut c, &mut s, bad);
        assert!(e.contains(key), "{e}");
    }
}

#[test]
fn convergence_is_judged_from_the_last_checkpoint_at_four_fifths_of_training() {
    let scale = |updates, checkpoint_every| Scale {
        updates,
        checkpoint_every,
        ..Scale::default()
    };
    assert_eq!(scale(440, 44).convergence_update(), Some(352), "laptop");
    assert_eq!(
        scale(15_000, 100).convergence_update(),
        Some(12_000),
        "paper"
    );
    assert_eq!(scale(3, 2).convergence_update(), Some(2), "smoke");
    assert_eq!(scale(500, 60).convergence_update(), Some(360));
    // No checkpoint before the final one: nothing to compare with.
    assert_eq!(scale(3, 5).convergence_update(), None);
    assert_eq!(scale(1, 1).convergence_update(), None);
}

/// The engine and the architecture override are enums that read and
/// write the strings study files and stored run files hold.
#[test]
fn engine_and_policy_override_keep_their_study_file_spelling() {
    let s = Scale::default();
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(
        (&json["engine"], &json["policy_override"]),
        (&serde_json::json!("auto"), &serde_json::json!(""))
    );
    let back: Scale = serde_json::from_value(json).unwrap();
    assert_eq!(back, s);
    let (mut c, mut s) = (Condition::default(), Scale::default());
    apply_overrides(
        &mut c,
        &mut s,
        &["policy_override=\"lstm\"".into(), "engine=rapier".into()],
    )
    .unwrap();
    assert_eq!(s.policy_override, locomotion::spec::PolicyOverride::Lstm);
    assert_eq!(s.engine, Engine::Rapier);
    let e = override_err(&mut c, &mut s, "policy_override=gru");
    assert!(e.contains("policy_override") && e.contains("`gru`"), "{e}");
}

#[test]
fn the_scale_picks_the_engine_and_rejects_one_the_robot_cannot_use() {
    let (mut c, mut s) = (Condition::default(), Scale::default());
    assert_eq!(s.robot, "g1_29dof");
    let e = override_err(&mut c, &mut s, "engine=planar");
    assert!(e.contains("engine") && e.contains("planar engine"), "{e}");
    let e = override_err(&mut c, &mut s, "engine=mujoco");
    assert!(e.contains("engine") && e.contains("`mujoco`"), "{e}");
    let (mut c, mut s) = (Condition::default(), Scale::default());
    let sets = ["robot=\"g1_sagittal\"".into(), "engine=planar".into()];
    apply_overrides(&mut c, &mut s, &sets).unwrap();
    // auto: the planar engine for the sagittal robot; rapier when asked.
    let robot = Robot::by_name("g1_sagittal").unwrap();
    for (engine, runs_in) in [
        (Engine::Auto, Engine::Planar),
        (Engine::Rapier, Engine::Rapier),
    ] {
        let options = TaskOptions {
            engine,
            ..opts(1, None)
        };
        let env = LocomotionEnv::new(&robot, &Condition::default(), options).unwrap();
        assert_eq!(env.sim().env(0).engine(), runs_in);
    }
    // A run's scale reaches the simulator: the smoke run (g1_sagittal)
    // trained in rapier is not the one trained in the planar engine.
    let (auto, rapier) = (tmp("engine-auto"), tmp("engine-rapier"));
    run::train(&smoke_spec(42, &[]), &auto, 1, |_, _| {}, &|| false).unwrap();
    let in_rapier = smoke_spec(42, &["engine=rapier"]);
    run::train(&in_rapier, &rapier, 1, |_, _| {}, &|| false).unwrap();
    assert_ne!(log_values(&auto), log_values(&rapier));
    for d in [auto, rapier] {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn smoke_spec(seed: u64, sets: &[&str]) -> RunSpec {
    let study = Study::load(&experiments().join("forward.toml")).unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    RunSpec::resolve(&study, "slope-vb-pw", "smoke", seed, &sets).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("locomotion-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The log without wall-clock fields.
fn log_values(dir: &std::path::Path) -> Vec<serde_json::Value> {
    run::read_log(dir)
        .unwrap()
        .into_iter()
        .map(|l| {
            let mut v = serde_json::to_value(l).unwrap();
            for k in ["elapsed_s", "collect_s", "env_s", "learn_s"] {
                v.as_object_mut().unwrap().remove(k);
            }
            v
        })
        .collect()
}

#[test]
fn a_smoke_run_is_deterministic_logs_and_evaluates() {
    let spec = smoke_spec(42, &[]);
    let (a, b, c) = (tmp("a"), tmp("b"), tmp("c"));
    run::train(&spec, &a, 1, |_, _| {}, &|| false).unwrap();
    run::train(&spec, &b, 1, |_, _| {}, &|| false).unwrap();
    let (la, lb) = (log_values(&a), log_values(&b));
    assert_eq!(la.len(), 3);
    assert_eq!(la, lb, "same seed, same threads → same log");
    assert_eq!(
        std::fs::read(a.join("checkpoint.safetensors")).unwrap(),
        std::fs::read(b.join("checkpoint.safetensors")).unwrap()
    );
    // The log carries what the issue lists.
    let first = &la[0];
    for key in [
        "k",
        "sigma",
        "theta_deg",
        "terms",
        "episode_length",
        "step_events",
        "fraction_five_steps",
    ] {
        assert!(first.get(key).is_some(), "log lacks {key}");
    }
    // 14 of r^base, 3 PDW terms and the two gait terms.
    assert_eq!(first["terms"].as_object().unwrap().len(), 19);
    // Another seed, another run.
    run::train(&smoke_spec(43, &[]), &c, 1, |_, _| {}, &|| false).unwrap();
    assert_ne!(log_values(&c), la);
    // A different spec in the same directory is refused.
    let e = run::train(&smoke_spec(43, &[]), &a, 1, |_, _| {}, &|| false).unwrap_err();
    assert!(e.to_string().contains("different run"), "{e}");
    // Evaluation under nominal dynamics returns one record per episode.
    let r = run::evaluate(
        &a,
        run::Protocol::FixedSpeed(1.0),
        3,
        1,
        0,
        None,
        Default::default(),
    )
    .unwrap();
    assert_eq!(r.episodes, 3);
    assert!((0.0..=1.0).contains(&r.survival));
    assert!(r.tracking_error.is_finite() && r.records.iter().all(|e| e.steps > 0));
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_stopped_run_resumes_from_its_checkpoint() {
    let spec = smoke_spec(7, &["updates=4", "checkpoint_every=2"]);
    let d = tmp("resume");
    // A stop request after three updates checkpoints there (as SIGTERM will); the resume continues from it.
    let count = std::cell::Cell::new(0);
    run::train(&spec, &d, 1, |_, _| count.set(count.get() + 1), &|| {
        count.get() >= 3
    })
    .unwrap();
    assert_eq!(run::read_log(&d).unwrap().len(), 3);
    let s = run::train(&spec, &d, 1, |_, _| {}, &|| false).unwrap();
    assert_eq!(s.resumed_from, Some(3));
    let log = run::read_log(&d).unwrap();
    let updates: Vec<u64> = log.iter().map(|l| l.update).collect();
    assert_eq!(updates, vec![1, 2, 3, 4]);
    let _ = std::fs::remove_dir_all(d);
}

/// The omnidirectional study's Ours + AMP condition at smoke scale with the
/// synthetic reference walk and a small discriminator.
fn amp_spec(seed: u64, sets: &[&str]) -> RunSpec {
    let study = Study::load(&experiments().join("omni.toml")).unwrap();
    let mut all: Vec<String> = ["updates=4", "checkpoint_every=2"]
        .iter()
        .chain(sets)
        .map(|s| s.to_string())
        .collect();
    all.push("amp_clips=synthetic".into());
    RunSpec::resolve(&study, "ours-amp", "smoke", seed, &all).unwrap()
}

#[test]
fn an_amp_run_trains_its_discriminator_checkpoints_it_and_resumes() {
    let spec = amp_spec(5, &[]);
    assert!(spec.condition.amp);
    let (a, b) = (tmp("amp-a"), tmp("amp-b"));
    run::train(&spec, &a, 1, |_, _| {}, &|| false).unwrap();
    let log = run::read_log(&a).unwrap();
    assert_eq!(log.len(), 4);
    for l in &log {
        let amp = l.amp.expect("an AMP run logs its discriminator");
        let style = amp.style_reward.unwrap();
        assert!((0.0..=1.0).contains(&style), "{amp:?}");
        let d = amp.discriminator;
        assert!(d.loss.is_finite() && d.grad_penalty >= 0.0, "{amp:?}");
    }
    // The discriminator learns: its loss falls.
    let loss = |u: usize| log[u].amp.unwrap().discriminator.loss;
    assert!(loss(3) < loss(0), "{} → {}", loss(0), loss(3));
    // Its state is in the checkpoint, beside the policy's.
    let tensors = candle_core::safetensors::load(
        run::RunDir::new(&a).checkpoint(),
        &candle_core::Device::Cpu,
    )
    .unwrap();
    assert!(tensors.contains_key("extra.amp.w0.param") && tensors.contains_key("extra.amp.replay"));
    // Same seed, same run.
    run::train(&spec, &b, 1, |_, _| {}, &|| false).unwrap();
    assert_eq!(log_values(&a), log_values(&b));
    // Stopped after two updates and resumed, twice from the same checkpoint:
    // both resumes agree, so the discriminator comes back from the file
    // rather than from a fresh draw (its seed follows the update).
    let (c, d) = (tmp("amp-c"), tmp("amp-d"));
    let count = std::cell::Cell::new(0);
    run::train(&spec, &c, 1, |_, _| count.set(count.get() + 1), &|| {
        count.get() >= 2
    })
    .unwrap();
    std::fs::create_dir_all(&d).unwrap();
    let (from, to) = (run::RunDir::new(&c), run::RunDir::new(&d));
    for (f, t) in [
        (from.spec(), to.spec()),
        (from.checkpoint(), to.checkpoint()),
        (from.log(), to.log()),
    ] {
        std::fs::copy(f, t).unwrap();
    }
    let s = run::train(&spec, &c, 1, |_, _| {}, &|| false).unwrap();
    assert_eq!(s.resumed_from, Some(2));
    run::train(&spec, &d, 1, |_, _| {}, &|| false).unwrap();
    assert_eq!(log_values(&c), log_values(&d));
    assert_eq!(log_values(&c)[..2], log_values(&a)[..2]);
    // The resume reads the discriminator from the checkpoint: without its
    // tensors there, resuming is refused instead of starting a fresh one.
    let mut t =
        candle_core::safetensors::load(from.checkpoint(), &candle_core::Device::Cpu).unwrap();
    t.retain(|k, _| !k.starts_with("extra."));
    candle_core::safetensors::save(&t, to.checkpoint()).unwrap();
    let e = run::train(&spec, &d, 1, |_, _| {}, &|| false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing tensor `amp.w0.param`"), "{e}");
    // Evaluation needs no clips: it runs under the task alone.
    let r = run::evaluate(
        &a,
        run::Protocol::FixedSpeed(1.0),
        2,
        1,
        0,
        None,
        Default::default(),
    )
    .unwrap();
    assert_eq!(r.episodes, 2);
    // One fixed omnidirectional command (the walking check): every episode
    // holds it, and the yaw-rate error is measured against its yaw rate.
    let turn = [0.5, 0.0, 0.5];
    let r = run::evaluate(
        &a,
        run::Protocol::Command(turn),
        2,
        1,
        0,
        None,
        Default::default(),
    )
    .unwrap();
    assert!(r.records.iter().all(|e| e.command == turn));
    assert!(r.tracking_error_yaw > 0.0 && r.tracking_error_yaw.is_finite());
    // The checkpoint reads as one, of the update it was written after.
    let bytes = std::fs::read(run::RunDir::new(&a).checkpoint()).unwrap();
    assert_eq!(run::checkpoint_update(&bytes).unwrap(), 4);
    assert!(run::checkpoint_update(&bytes[..bytes.len() / 2]).is_err());
    assert!(run::checkpoint_update(b"ck").is_err());
    for dir in [a, b, c, d] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn an_amp_condition_without_clips_is_refused_naming_amp_clips() {
    let study = Study::load(&experiments().join("omni.toml")).unwrap();
    let spec =
        RunSpec::resolve(&study, "ours-amp", "smoke", 1, &["amp_clips=".to_string()]).unwrap();
    let d = tmp("amp-none");
    let e = run::train(&spec, &d, 1, |_, _| {}, &|| false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("amp_clips"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}

/// The mirror is a property of the physics, not just of names: two
/// environments started alike, one driven by actions a_t and the other by
/// their mirror images M a_t, observe mirror images of each other. A wrong
/// twin or sign (a roll joint kept, a pitch joint flipped, the command's
/// lateral part kept) breaks it within a few steps.
#[test]
fn mirrored_actions_give_mirrored_observations() {
    // Each entry must agree within 1e-3 + tol · |entry|. The twin is not
    // exact: the description's left and right links are not exact mirror
    // images (CAD inertias) and the solver meets the two feet's contacts in
    // a fixed order, so it differs from the first step by ~2 % of an entry,
    // and by ~8 % once a foot touches down a step earlier in one of the two.
    // A wrong sign or twin differs by twice the entry itself (200 %). In 3-D
    // (rapier, g1_12dof) the feet's contacts already make the ankle-roll
    // velocities of the two differ several-fold after one step, so the 3-D
    // robots are checked by their joint limits below instead.
    let (steps, tol) = (60, 0.25);
    let robot = Robot::by_name("g1_sagittal").unwrap();
    // A command with lateral and yaw parts, so that their signs matter.
    let cmd = [0.6, 0.2, 0.3];
    let mirrored_cmd = [0.6, -0.2, -0.3];
    let mut env = LocomotionEnv::new(&robot, &Condition::default(), opts(1, Some(cmd))).unwrap();
    let mut twin =
        LocomotionEnv::new(&robot, &Condition::default(), opts(1, Some(mirrored_cmd))).unwrap();
    let m = env.mirror().expect("the G1 is left–right symmetric");
    assert!(m.obs.is_involution() && m.critic_obs.is_involution() && m.actions.is_involution());
    let nj = env.action_dim();
    let mut worst = 0.0f32;
    let mut growth = Vec::new();
    for t in 0..steps {
        // Asymmetric actions: each joint its own phase.
        let a: Vec<f32> = (0..nj)
            .map(|j| 0.4 * ((t as f32) * 0.21 + j as f32 * 0.9).sin())
            .collect();
        let out = env.step(&a).unwrap();
        let out_twin = twin.step(&m.actions.apply_rows(&a)).unwrap();
        let want = m.critic_obs.apply_rows(&out.critic_obs);
        for (x, y) in want.iter().zip(&out_twin.critic_obs) {
            worst = worst.max(((x - y).abs() - 1e-3).max(0.0) / x.abs().max(1e-3));
        }
        growth.push(worst);
        let r = out.rewards[0];
        assert!((r - out_twin.rewards[0]).abs() < 1e-4 + tol * r.abs());
    }
    assert!(
        worst < tol,
        "{}: mirrored observations differ by {worst} of an entry (worst so far, per step: {growth:?})",
        robot.name
    );
    // And the mirror really moves something: the actions were asymmetric.
    let (o, _) = env.observe();
    assert!(
        m.obs
            .apply_rows(&o)
            .iter()
            .zip(&o)
            .any(|(x, y)| (x - y).abs() > 1e-2)
    );
}

/// The 3-D robots' joint mirror, checked against the description's own
/// asymmetric limits: mirroring a joint's twin's range gives the joint's
/// range (left hip roll [−0.52, 2.97] rad is the right one's [−2.97, 0.52]
/// negated), so a wrong sign or a wrong twin fails; pitch joints keep
/// their sign, roll and yaw joints flip it.
#[test]
fn the_joint_mirror_maps_each_joint_range_onto_its_twin() {
    for name in ["g1_12dof", "g1_29dof"] {
        let model = sim::Model::resolve(&Robot::by_name(name).unwrap()).unwrap();
        let m = locomotion::symmetry::joint_mirror(&model.actuators).expect("symmetric");
        assert!(m.is_involution());
        let mut flipped = 0;
        for (i, a) in model.actuators.iter().enumerate() {
            let (j, s) = (m.source[i], m.sign[i] as f64);
            let b = &model.actuators[j];
            let (lo, hi) = (s * b.limits.0, s * b.limits.1);
            let (lo, hi) = (lo.min(hi), lo.max(hi));
            assert!(
                (lo - a.limits.0).abs() < 1e-6 && (hi - a.limits.1).abs() < 1e-6,
                "{name}: {} ← {} × {s}: [{lo}, {hi}] against [{}, {}]",
                a.name,
                b.name,
                a.limits.0,
                a.limits.1
            );
            assert_eq!(
                s < 0.0,
                a.name.contains("roll") || a.name.contains("yaw"),
                "{}",
                a.name
            );
            flipped += usize::from(s < 0.0);
            if a.name.starts_with("left_") {
                assert_eq!(b.name, a.name.replacen("left_", "right_", 1));
            }
        }
        assert!(flipped > 0);
    }
}

/// What a study's results read from its conditions: the tilts, the 2 × 2
/// factors, the full method, the tilt-isolating pairs (named or derived)
/// and the AMP rewards.
#[test]
fn a_study_names_its_tilts_factors_full_method_and_tilt_pairs() {
    let fwd = Study::load(&experiments().join("forward.toml")).unwrap();
    let tilts = fwd.tilts();
    assert_eq!((tilts["flat"], tilts["slope-vb-pw"]), (0.0, 5.0));
    assert_eq!(fwd.full_method(), Some("slope-vb-pw"));
    let named = fwd.tilt_isolating_pairs();
    assert_eq!(named, fwd.tilt_pairs);
    // Without the file's list, the pairs are derived: each tilted
    // condition with the one that differs from it in the tilt alone
    // (Slope + PW has no flat twin).
    let derived = Study {
        tilt_pairs: vec![],
        ..fwd.clone()
    }
    .tilt_isolating_pairs();
    assert_eq!(derived, named);
    assert!(fwd.amp_rewards().is_empty());
    let omni = Study::load(&experiments().join("omni.toml")).unwrap();
    let f = omni.factors();
    assert_eq!(
        (f["baseline"], f["ours"], f["baseline-amp"], f["ours-amp"]),
        ((false, false), (true, false), (false, true), (true, true))
    );
    assert_eq!(
        omni.amp_rewards().keys().collect::<Vec<_>>(),
        ["baseline-amp", "ours-amp"]
    );
    // Ours is the full method there too (tilt, band and positive-work penalty).
    assert_eq!(omni.full_method(), Some("ours"));
}

#[test]
fn a_gait_trace_puts_each_foot_where_the_simulator_has_it() {
    use locomotion::gait::GaitRecorder;
    // The planar engine (g1_sagittal) and rapier (g1_12dof): the trace's
    // forward kinematics from the base pose and joint angles against the
    // simulator's own foot bodies.
    for robot in ["g1_sagittal", "g1_12dof"] {
        let r = Robot::by_name(robot).unwrap();
        let mut env =
            LocomotionEnv::new(&r, &Condition::default(), opts(1, Some([1.0, 0.0, 0.0]))).unwrap();
        let mut recorder = GaitRecorder::start(&env, 0, robot, "fixed_speed", 1.0);
        let n = env.action_dim();
        for step in 0..40 {
            let a: Vec<f32> = (0..n)
                .map(|j| (0.3 * ((step as f32) * 0.2 + j as f32).sin()).clamp(-1.0, 1.0))
                .collect();
            let out = env.step(&a).unwrap();
            if out.ended()[0] {
                break;
            }
            recorder.record(&env, 0).unwrap();
            let frame = recorder.trace.frames.last().unwrap();
            for (j, want) in env.sim().env(0).foot_positions().iter().enumerate() {
                let got = frame.pos[recorder.trace.feet[j]];
                for k in 0..3 {
                    assert!(
                        (got[k] - want[k]).abs() < 2e-3,
                        "{robot} step {step} foot {j}: {got:?} against {want:?}"
                    );
                }
            }
            assert_eq!(frame.contact, env.sim().env(0).frame().foot_contact);
        }
        let trace = recorder.trace;
        assert!(trace.frames.len() > 10, "{robot}: {}", trace.frames.len());
        assert_eq!(trace.points.len(), trace.parents.len());
        assert!(
            trace.points.iter().any(|p| p == "torso_link"),
            "{robot}: {:?}",
            trace.points
        );
        assert_eq!(trace.frames[0].power.len(), n);
        assert!((trace.dt - 0.02).abs() < 1e-9 && trace.tilt_deg.abs() < 1e-6);
        trace.validate().unwrap();
        // What an upload could get wrong is refused, naming the part.
        let mut bad = trace.clone();
        bad.frames[3].pos.pop();
        assert!(bad.validate().unwrap_err().starts_with("frames[3].pos"));
        let mut bad = trace.clone();
        bad.parents[1] = Some(999);
        assert!(bad.validate().unwrap_err().starts_with("parents"));
        let mut bad = trace.clone();
        bad.frames[0].power[0] = f32::NAN;
        assert!(bad.validate().unwrap_err().contains("not finite"));
        let mut bad = trace.clone();
        bad.protocol = "walkabout".into();
        assert!(bad.validate().unwrap_err().starts_with("protocol"));
    }
    // An evaluation asked for it records environment 0's first episode to
    // its end, and only then.
    let dir = tmp("gait");
    run::train(&smoke_spec(42, &[]), &dir, 1, |_, _| {}, &|| false).unwrap();
    let r = run::evaluate(
        &dir,
        run::Protocol::FixedSpeed(1.0),
        2,
        1,
        0,
        None,
        gait_only(),
    )
    .unwrap();
    let g = r.gait.expect("a trace");
    let steps = r.records[0].steps as usize;
    assert!(
        g.frames.len() + 1 == steps || g.frames.len() == steps,
        "{} frames for {steps} steps",
        g.frames.len()
    );
    assert_eq!(g.fell, r.records[0].terminated);
    assert_eq!((g.protocol.as_str(), g.speed), ("fixed_speed", 1.0));
    // Every protocol's name is one a trace may carry.
    for p in [
        run::Protocol::FixedSpeed(1.0),
        run::Protocol::ForwardPhase,
        run::Protocol::OmniRandom,
        run::Protocol::Command([0.5, 0.0, 0.5]),
        run::Protocol::PushRecovery(1.0),
    ] {
        assert!(run::Protocol::NAMES.contains(&p.name()), "{}", p.name());
    }
    let none = run::evaluate(
        &dir,
        run::Protocol::FixedSpeed(1.0),
        2,
        1,
        0,
        None,
        Default::default(),
    )
    .unwrap();
    assert!(none.gait.is_none() && none.rollout.is_none());
    let _ = std::fs::remove_dir_all(dir);
}

fn gait_only() -> run::Capture {
    run::Capture {
        gait: true,
        rollout: false,
    }
}

#[test]
fn a_rollout_recording_holds_what_the_simulator_and_the_reward_had() {
    use locomotion::gait::GaitRecorder;
    use locomotion::rollout::{RolloutMeta, RolloutRecorder};
    for robot in ["g1_sagittal", "g1_12dof"] {
        let r = Robot::by_name(robot).unwrap();
        let mut env =
            LocomotionEnv::new(&r, &Condition::default(), opts(1, Some([1.0, 0.0, 0.0]))).unwrap();
        let mut gait = GaitRecorder::start(&env, 0, robot, "fixed_speed", 1.0);
        let mut full = RolloutRecorder::start(&env, 0, RolloutMeta::default());
        let n = env.action_dim();
        let mut travelled = 0.0;
        let mut last = env.sim().env(0).frame().base_pos;
        let mut work = 0.0;
        for step in 0..40 {
            let a: Vec<f32> = (0..n)
                .map(|j| (0.3 * ((step as f32) * 0.2 + j as f32).sin()).clamp(-1.0, 1.0))
                .collect();
            let out = env.step(&a).unwrap();
            if out.ended()[0] {
                break;
            }
            gait.record(&env, 0).unwrap();
            full.record(&env, 0).unwrap();
            let f = env.sim().env(0).frame();
            let (fr, points) = (
                full.rollout.frames.last().unwrap(),
                gait.trace.frames.last().unwrap(),
            );
            // Each body's origin is the trace's point of it (to its rounding).
            for (b, body) in full.rollout.bodies.iter().enumerate() {
                let i = gait
                    .trace
                    .points
                    .iter()
                    .position(|p| p == &body.name)
                    .unwrap();
                for k in 0..3 {
                    assert!((fr.bodies[b].pos[k] - points.pos[i][k] as f64).abs() < 1e-3);
                }
            }
            for (k, &foot) in full.rollout.feet.iter().enumerate() {
                assert_eq!(
                    fr.contact_force[k],
                    f.body_contact_force[foot].map(|x| x as f64)
                );
            }
            assert_eq!(fr.contact, f.foot_contact);
            // The terms are the step's, and they add up to its reward.
            let (terms, reward) = env.last_reward(0);
            assert_eq!((&fr.terms, fr.reward), (terms, reward));
            assert!((fr.terms.iter().sum::<f64>() - fr.reward).abs() < 1e-9);
            assert_eq!(out.rewards[0], reward as f32);
            // The running CoT is (W⁺ + W⁻) / (m g d) over the path so far.
            work += (f.total_work_pos() + f.total_work_neg()) as f64;
            let p = f.base_pos;
            travelled += ((p[0] - last[0]) as f64).hypot((p[1] - last[1]) as f64);
            last = p;
            match fr.cot {
                Some(c) => {
                    assert!(travelled >= 0.5);
                    let want =
                        work / (locomotion::task::COT_MASS * locomotion::task::G * travelled);
                    assert!(
                        (c - want).abs() < 1e-9 * want.max(1.0),
                        "{c} against {want}"
                    );
                }
                None => assert!(travelled < 0.5),
            }
        }
        let r = &full.rollout;
        assert!(r.frames.len() > 10, "{robot}");
        assert_eq!(r.frames.len(), gait.trace.frames.len());
        assert_eq!(r.terms.len(), r.frames[0].terms.len());
        assert!(
            r.bodies.iter().any(|b| !b.shapes.is_empty()),
            "{robot}: collision primitives"
        );
        assert!((r.meta.dt - 0.02).abs() < 1e-9 && r.meta.tilt_deg.abs() < 1e-6);
    }
    // An evaluation keeps it only when asked, of environment 0's first
    // episode, with the run's name and its checkpoint's update.
    let dir = tmp("rollout");
    run::train(&smoke_spec(42, &[]), &dir, 1, |_, _| {}, &|| false).unwrap();
    let both = run::Capture {
        gait: true,
        rollout: true,
    };
    let r = run::evaluate(&dir, run::Protocol::FixedSpeed(1.0), 2, 1, 0, None, both).unwrap();
    let (g, full) = (r.gait.unwrap(), r.rollout.unwrap());
    assert_eq!(full.frames.len(), g.frames.len());
    assert_eq!(full.fell, g.fell);
    let spec = smoke_spec(42, &[]);
    assert_eq!(
        (
            full.meta.study.as_str(),
            full.meta.condition.as_str(),
            full.meta.seed
        ),
        (spec.study.as_str(), spec.condition_id.as_str(), 42)
    );
    assert_eq!(full.meta.update, Some(spec.scale.updates));
    assert_eq!(
        (full.meta.protocol.as_str(), full.meta.speed),
        ("fixed_speed", 1.0)
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Where the training log's reward terms put the term `name`.
fn term_index(name: &str) -> usize {
    locomotion::reward::term_names()
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("no reward term {name}"))
}

/// The gait term (`air_time_reward`) on the simulated 3-D G1: a leg lifted
/// puts the robot in single stance, and each step's term is Δt w ·
/// min(cap, the two feet's times in their mode) as counted from the
/// contacts the simulator reported since the episode began, 0 otherwise.
#[test]
fn the_gait_term_counts_each_feet_mode_from_the_simulators_contacts() {
    let robot = Robot::by_name("g1_12dof").unwrap();
    let gait = locomotion::reward::GaitShaping {
        weight: 0.75,
        threshold: 0.4,
        ..Default::default()
    };
    let options = TaskOptions {
        gait,
        ..opts(1, Some([1.0, 0.0, 0.0]))
    };
    let mut env = LocomotionEnv::new(&robot, &Condition::default(), options).unwrap();
    let gait_term = term_index(locomotion::reward::GAIT_TERMS[0]);
    // Left hip flexed by 0.5 rad and knee by 1 rad (action scale 0.25).
    let mut a = vec![0.0f32; env.action_dim()];
    a[0] = -2.0;
    a[3] = 4.0;
    let dt = 0.02;
    let mut mode = [(true, 0.0f64); 2];
    let mut single = 0;
    for step in 0..30 {
        let out = env.step(&a).unwrap();
        if out.ended()[0] {
            break;
        }
        let contact = env.sim().env(0).frame().foot_contact.clone();
        for (m, c) in mode.iter_mut().zip(&contact) {
            *m = if step > 0 && m.0 == *c {
                (*c, m.1 + dt)
            } else {
                (*c, dt)
            };
        }
        let want = if contact[0] != contact[1] {
            single += 1;
            dt * 0.75 * mode[0].1.min(mode[1].1).min(0.4)
        } else {
            0.0
        };
        let got = env.last_reward(0).0[gait_term];
        assert!(
            (got - want).abs() < 1e-9,
            "step {step}: {got} against {want}"
        );
    }
    assert!(
        single >= 5,
        "the lifted leg gave {single} steps of single stance"
    );
}

/// The gait clock (`gait_clock_period`, unitree_rl_gym's): two more inputs a
/// frame, sin 2πφ and cos 2πφ of the left leg's phase at the episode's
/// time, read by the actor after the previous action and by the critic
/// before the base velocity; the contact term counts the feet whose
/// simulator contact matches their phase; the mirror negates both inputs
/// (the legs swap phases).
#[test]
fn the_gait_clock_is_observed_and_its_contact_term_follows_the_feet() {
    let robot = Robot::by_name("g1_12dof").unwrap();
    let gait = locomotion::reward::GaitShaping {
        clock_period: 0.8,
        contact_weight: 0.18,
        ..Default::default()
    };
    let plain = LocomotionEnv::new(
        &robot,
        &Condition::default(),
        opts(1, Some([0.5, 0.0, 0.0])),
    )
    .unwrap();
    let options = TaskOptions {
        gait,
        ..opts(1, Some([0.5, 0.0, 0.0]))
    };
    let mut env = LocomotionEnv::new(&robot, &Condition::default(), options).unwrap();
    assert_eq!(env.obs_dim(), plain.obs_dim() + 2 * 5);
    assert_eq!(env.critic_obs_dim(), plain.critic_obs_dim() + 2 * 5);
    let contact_term = term_index(locomotion::reward::GAIT_TERMS[1]);
    let clock = |o: &[f32], back: usize| [o[o.len() - back - 2], o[o.len() - back - 1]];
    let (o, c) = env.observe();
    assert_eq!(clock(&o, 0), [0.0, 1.0]);
    assert_eq!(clock(&c, 3), [0.0, 1.0]);
    let m = env.mirror().expect("the G1 is left–right symmetric");
    assert!(m.obs.is_involution() && m.critic_obs.is_involution());
    let mirrored = m.obs.apply_rows(&o);
    assert_eq!(clock(&mirrored, 0), [-0.0, -1.0]);
    assert_eq!(clock(&m.critic_obs.apply_rows(&c), 3), [-0.0, -1.0]);
    let a = vec![0.0f32; env.action_dim()];
    // The simulator's f32 control period, as the task counts time (with
    // 0.02 exactly, step 2's right leg would sit on the stance edge 0.55).
    let dt = sim::env::SimConfig::default().control_dt() as f64;
    let mut kept_total = 0.0;
    for step in 1..=60 {
        let out = env.step(&a).unwrap();
        assert!(!out.ended()[0], "the robot fell at step {step}");
        let phase = (step as f64 * dt / 0.8).fract();
        let angle = std::f64::consts::TAU * phase;
        let got = clock(&out.obs, 0);
        assert!(
            (got[0] as f64 - angle.sin()).abs() < 1e-6
                && (got[1] as f64 - angle.cos()).abs() < 1e-6,
            "step {step}: clock {got:?} at phase {phase}"
        );
        let feet = env.sim().env(0).frame().foot_contact.clone();
        let stance = [phase < 0.55, (phase + 0.5).fract() < 0.55];
        let kept = stance.iter().zip(&feet).filter(|(s, c)| *s == *c).count() as f64;
        kept_total += kept;
        let want = dt * 0.18 * kept;
        let term = env.last_reward(0).0[contact_term];
        // Δt is the simulator's f32 control period.
        assert!(
            (term - want).abs() < 1e-9,
            "step {step}: {term} against {want}"
        );
    }
    // Standing on both feet keeps each leg's stance phases only.
    assert!(kept_total > 0.0 && kept_total < 120.0, "{kept_total}");
}
