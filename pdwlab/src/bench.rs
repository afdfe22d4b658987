//! `pdwlab bench …`: speed measured by commands, never by timed tests.

use std::time::Instant;

use anyhow::{Context, Result, bail};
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
    let mut standing = Standing::new(robot, seconds, engine, envs, threads)?;
    let engine = standing.batch.env(0).engine().name();
    let windows = if control_steps.is_some() { 1 } else { 5usize };
    let mut rates = standing.rates(seconds, windows, control_steps)?;
    let median = median(&mut rates);
    let fell = standing
        .batch
        .frames()
        .filter(|f| f.base_pos[2] < 0.5)
        .count();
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
        solver_iterations: standing.config.solver_iterations,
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

/// The standing benchmarks' robot: `envs` environments holding the home
/// pose under PD with the standing test's gains (× 5), settled onto their
/// feet.
struct Standing {
    config: SimConfig,
    batch: Batch,
    targets: Vec<f32>,
}

impl Standing {
    fn new(robot: &str, seconds: f64, engine: &str, envs: usize, threads: usize) -> Result<Self> {
        if seconds.is_nan() || seconds <= 0.0 {
            bail!("--seconds must be positive, got {seconds}");
        }
        let robot = crate::robot_cmd::load_robot(robot)?;
        let config = SimConfig {
            gain_scale: STANDING_GAIN_SCALE,
            engine: engine.parse()?,
            ..SimConfig::default()
        };
        let mut batch = Batch::new(
            &robot,
            config.clone(),
            Randomization::none(),
            envs,
            0,
            threads,
        )?;
        let home = batch.model().default_targets();
        let targets: Vec<f32> = (0..envs).flat_map(|_| home.iter().copied()).collect();
        // Warm-up: let the robot settle onto its feet.
        for _ in 0..10 {
            batch.step(&targets)?;
        }
        Ok(Standing {
            config,
            batch,
            targets,
        })
    }

    /// Physics steps per second, one rate per window of `seconds /
    /// windows` (or one window of exactly `control_steps`).
    fn rates(
        &mut self,
        seconds: f64,
        windows: usize,
        control_steps: Option<usize>,
    ) -> Result<Vec<f64>> {
        let physics_per_control = self.config.decimation * self.batch.len();
        let window = seconds / windows as f64;
        let mut rates = Vec::with_capacity(windows);
        for _ in 0..windows {
            let start = Instant::now();
            let mut done = 0usize;
            while match control_steps {
                Some(n) => done < n,
                None => start.elapsed().as_secs_f64() < window,
            } {
                self.batch.step(&self.targets)?;
                done += 1;
            }
            rates.push((done * physics_per_control) as f64 / start.elapsed().as_secs_f64());
        }
        Ok(rates)
    }
}

/// MuJoCo's side of the comparison, written beside the exported model when
/// the benchmark runs (so the binary does not depend on a checkout).
const MUJOCO_SCRIPT: &str = include_str!("../../tools/mujoco/bench_standing.py");

/// Rounds of the interleaved comparison: pdwlab's engine, then MuJoCo,
/// `seconds` each, so that a machine's drift falls on both sides.
const MUJOCO_ROUNDS: usize = 3;

#[derive(Serialize)]
struct MujocoBench {
    robot: String,
    engine: &'static str,
    /// pdwlab's physics steps/s per round (each the median of 5 windows).
    pdwlab_steps_per_s: Vec<f64>,
    /// MuJoCo's, likewise.
    mujoco_steps_per_s: Vec<f64>,
    /// The median over rounds of pdwlab ÷ MuJoCo within a round.
    ratio: f64,
    mujoco_version: String,
    /// MuJoCo's root height at the end of its last round [m].
    mujoco_base_height: Option<f64>,
}

/// A directory removed when dropped, whichever way the benchmark ends.
struct ScratchDir(std::path::PathBuf);

impl ScratchDir {
    fn create(path: std::path::PathBuf) -> Result<Self> {
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(ScratchDir(path))
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[derive(serde::Deserialize)]
struct MujocoReport {
    physics_steps_per_s: f64,
    base_height: Option<f64>,
    mujoco: String,
}

/// `bench sim --mujoco PYTHON`: `robot` standing under PD (gains × 5) in
/// pdwlab's engine and in MuJoCo on the model `pdwlab robot mjcf` writes,
/// one environment on one thread each, interleaved; prints both rates and
/// their ratio (issue 20: rapier ≥ 1.0× MuJoCo on g1_29dof).
pub fn sim_against_mujoco(
    robot: &str,
    seconds: f64,
    engine: &str,
    python: &std::path::Path,
    json: bool,
) -> Result<()> {
    let mut standing = Standing::new(robot, seconds, engine, 1, 1)?;
    let engine = standing.batch.env(0).engine().name();
    let dir = ScratchDir::create(
        std::env::temp_dir().join(format!("pdwlab-mujoco-{}", std::process::id())),
    )?;
    let (xml, script) = (dir.0.join("model.xml"), dir.0.join("bench_standing.py"));
    let mjcf = sim::mjcf::to_mjcf(standing.batch.model(), &standing.config);
    std::fs::write(&xml, mjcf)?;
    std::fs::write(&script, MUJOCO_SCRIPT)?;

    let (mut ours, mut theirs, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..MUJOCO_ROUNDS {
        let ours_round = median(&mut standing.rates(seconds, 5, None)?);
        let out = std::process::Command::new(python)
            .arg(&script)
            .arg(&xml)
            .args(["--seconds", &seconds.to_string()])
            .output()
            .with_context(|| format!("running {} {}", python.display(), script.display()))?;
        if !out.status.success() {
            bail!(
                "MuJoCo's side failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let report: MujocoReport = serde_json::from_slice(&out.stdout).with_context(|| {
            format!(
                "reading MuJoCo's report {:?}",
                String::from_utf8_lossy(&out.stdout)
            )
        })?;
        ours.push(ours_round);
        theirs.push(report.physics_steps_per_s);
        ratios.push(ours_round / report.physics_steps_per_s);
        last = Some(report);
    }
    let last = last.context("no round ran")?;
    if standing.batch.frames().any(|f| f.base_pos[2] < 0.5)
        || last.base_height.is_some_and(|h| h < 0.5)
    {
        tracing::warn!("a robot fell during the benchmark: the rates are not of standing");
    }
    let out = MujocoBench {
        robot: robot.to_owned(),
        engine,
        pdwlab_steps_per_s: ours,
        mujoco_steps_per_s: theirs,
        ratio: median(&mut ratios),
        mujoco_version: last.mujoco,
        mujoco_base_height: last.base_height,
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        let fmt = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "{} standing, one environment on one thread, {} rounds of {seconds} s interleaved: {} engine {} physics steps/s, MuJoCo {} {}; {} / MuJoCo = {:.2}× (median of the rounds' ratios)",
            out.robot,
            MUJOCO_ROUNDS,
            engine,
            fmt(&out.pdwlab_steps_per_s),
            out.mujoco_version,
            fmt(&out.mujoco_steps_per_s),
            engine,
            out.ratio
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

/// One engine's evaluation in the cross-engine check.
#[derive(Serialize)]
struct EngineEval {
    engine: &'static str,
    survival: f64,
    tracking_error: f64,
    mean_speed: f64,
    cot: Option<f64>,
    cot_pos: Option<f64>,
    cot_neg: Option<f64>,
    gait_symmetry: Option<f64>,
    step_events: f64,
}

/// CoT may differ by this fraction between the engines on one walking
/// policy (issue 20: half the paper's smallest effect is ~3 %).
pub const ENGINES_COT_TOLERANCE: f64 = 0.01;
/// Step events per episode may differ by this fraction.
pub const ENGINES_STEP_TOLERANCE: f64 = 0.03;

/// The cross-engine gait check: one checkpoint of a sagittal robot
/// evaluated in the planar engine and in rapier, the same episodes
/// (commands and initial states from `seed`), and how far apart they walk.
pub fn engines(
    run: &std::path::Path,
    speed: f64,
    episodes: usize,
    threads: usize,
    seed: u64,
    json: bool,
) -> Result<()> {
    use locomotion::run::{self, Capture, Protocol, RunDir};
    let spec = RunDir::new(run).read_spec()?;
    let mut out = Vec::new();
    for engine in [Engine::Planar, Engine::Rapier] {
        let mut s = spec.clone();
        s.scale.engine = engine;
        let r = run::evaluate_as(
            &s,
            run,
            Protocol::FixedSpeed(speed),
            episodes,
            threads,
            seed,
            None,
            Capture::default(),
        )?;
        out.push(EngineEval {
            engine: engine.name(),
            survival: r.survival,
            tracking_error: r.tracking_error,
            mean_speed: r.mean_speed,
            cot: r.cot,
            cot_pos: r.cot_pos,
            cot_neg: r.cot_neg,
            gait_symmetry: r.gait_symmetry,
            step_events: r.step_events,
        });
    }
    let rel = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if a != 0.0 => Some((b - a) / a),
        _ => None,
    };
    let (p, r) = (&out[0], &out[1]);
    let d_cot = rel(p.cot, r.cot);
    let d_steps = rel(Some(p.step_events), Some(r.step_events));
    let agree = d_cot.is_some_and(|d| d.abs() <= ENGINES_COT_TOLERANCE)
        && d_steps.is_some_and(|d| d.abs() <= ENGINES_STEP_TOLERANCE);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "run": run.display().to_string(), "speed": speed, "episodes": episodes,
                "engines": out, "cot_change": d_cot, "step_events_change": d_steps,
                "symmetry_change": rel(p.gait_symmetry, r.gait_symmetry),
                "speed_change": rel(Some(p.mean_speed), Some(r.mean_speed)),
                "agree": agree,
            })
        );
        return Ok(());
    }
    let o = |v: Option<f64>, d: usize| v.map_or("-".into(), |x| format!("{x:.d$}"));
    println!(
        "{} at {speed} m/s, {episodes} episodes (seed {seed}):",
        run.display()
    );
    for e in &out {
        println!(
            "{:>7}: survival {:.2}, tracking error {:.3} m/s, speed {:.3} m/s, CoT {} (+{} / −{}), symmetry {}, step events {:.1}",
            e.engine,
            e.survival,
            e.tracking_error,
            e.mean_speed,
            o(e.cot, 3),
            o(e.cot_pos, 3),
            o(e.cot_neg, 3),
            o(e.gait_symmetry, 2),
            e.step_events
        );
    }
    let pct = |d: Option<f64>| d.map_or("-".into(), |x| format!("{:+.1} %", 100.0 * x));
    println!(
        "rapier against planar: CoT {}, step events {}, symmetry {}, speed {} — {} (CoT within {} %, step events within {} %)",
        pct(d_cot),
        pct(d_steps),
        pct(rel(p.gait_symmetry, r.gait_symmetry)),
        pct(rel(Some(p.mean_speed), Some(r.mean_speed))),
        if agree {
            "the engines agree"
        } else {
            "the engines disagree"
        },
        100.0 * ENGINES_COT_TOLERANCE,
        100.0 * ENGINES_STEP_TOLERANCE
    );
    Ok(())
}
