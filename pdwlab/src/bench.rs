//! `pdwlab bench …`: speed measured by commands, never by timed tests.

use std::time::Instant;

use anyhow::{Result, bail};
use serde::Serialize;
use sim::{Batch, Engine, Randomization, SimConfig};

/// Gain multiplier of the standing test: the nominal gains cannot hold the
/// G1's torso open-loop, ×5 stands (as MuJoCo's G1 does).
const STANDING_GAIN_SCALE: f32 = 5.0;

#[derive(Serialize)]
struct SimBench {
    robot: String,
    envs: usize,
    threads: usize,
    physics_steps_per_s: f64,
    physics_steps_per_s_per_thread: f64,
    /// Median over repeats of one-second (or shorter) windows.
    repeats: usize,
    solver_iterations: usize,
    /// The engine that stepped the robot (`auto` resolved).
    engine: &'static str,
}

/// Runs `robot` standing under PD for `seconds` of wall time and reports the
/// median physics-step rate over windows of it.
///
/// With `control_steps`, runs exactly that many control steps in a single
/// window instead (fixed work, for instruction-counting profilers).
pub fn sim(
    robot: &str,
    envs: usize,
    threads: usize,
    seconds: f64,
    control_steps: Option<usize>,
    engine: &str,
    json: bool,
) -> Result<()> {
    if seconds.is_nan() || seconds <= 0.0 {
        bail!("--seconds must be positive, got {seconds}");
    }
    let engine: Engine = engine.parse()?;
    let robot_desc = crate::robot_cmd::load_robot(robot)?;
    let config = SimConfig {
        gain_scale: STANDING_GAIN_SCALE,
        engine,
        ..SimConfig::default()
    };
    let decimation = config.decimation;
    let solver_iterations = config.solver_iterations;
    let mut batch = Batch::new(&robot_desc, config, Randomization::none(), envs, 0, threads)?;
    let engine = batch.env(0).engine().name();
    let home = batch.model().default_targets();
    let targets: Vec<f32> = (0..envs).flat_map(|_| home.iter().copied()).collect();
    // Warm-up: let the robot settle onto its feet.
    for _ in 0..10 {
        batch.step(&targets)?;
    }
    let windows = if control_steps.is_some() { 1 } else { 5usize };
    let window = seconds / windows as f64;
    let mut rates = Vec::with_capacity(windows);
    for _ in 0..windows {
        let start = Instant::now();
        let mut done = 0usize;
        while match control_steps {
            Some(n) => done < n,
            None => start.elapsed().as_secs_f64() < window,
        } {
            batch.step(&targets)?;
            done += 1;
        }
        let physics = (done * decimation * envs) as f64;
        rates.push(physics / start.elapsed().as_secs_f64());
    }
    let median = median(&mut rates);
    let fell = batch.frames().filter(|f| f.base_pos[2] < 0.5).count();
    if fell > 0 {
        tracing::warn!("{fell} of {envs} environments fell during the benchmark");
    }
    let out = SimBench {
        robot: robot.to_owned(),
        envs,
        threads,
        physics_steps_per_s: median,
        physics_steps_per_s_per_thread: median / threads as f64,
        repeats: windows,
        solver_iterations,
        engine,
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} ({} engine): {} envs on {} threads: {:.0} physics steps/s ({:.0} per thread), median of {} windows",
            out.robot, engine, envs, threads, median, out.physics_steps_per_s_per_thread, windows
        );
    }
    Ok(())
}

/// The median of `v` (the upper one of an even count), sorting it in place:
/// what every benchmark here reports, since these machines are noisy.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
