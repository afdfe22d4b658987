//! `pdwlab train` and `pdwlab eval`: one run of a study, in a directory.

use std::path::Path;

use anyhow::{Context, Result};
use locomotion::Study;
use locomotion::run::{self, RunSpec, UpdateLog};

/// Trains (or resumes) one run and prints its progress.
#[allow(clippy::too_many_arguments)]
pub fn train(
    study: &Path,
    condition: &str,
    seed: u64,
    scale: &str,
    out: &Path,
    sets: &[String],
    threads: usize,
    quiet: bool,
) -> Result<()> {
    let study = Study::load(study)?;
    let spec = RunSpec::resolve(&study, condition, scale, seed, sets)?;
    let total = spec.scale.updates;
    let every = (total / 50).clamp(1, 25);
    println!(
        "training {}/{} seed {} at scale {} ({}, {} envs × {} updates) into {}",
        spec.study,
        spec.condition_id,
        spec.seed,
        spec.scale_name,
        spec.scale.robot,
        spec.scale.envs,
        total,
        out.display()
    );
    let print = |l: &UpdateLog, _: run::Checkpointed| {
        if quiet || !(l.update.is_multiple_of(every) || l.update == total || l.update == 1) {
            return;
        }
        let eta = l.elapsed_s / l.update.max(1) as f64 * (total - l.update.min(total)) as f64;
        println!(
            "update {:>6}/{total}  k {:6.1}  σ {:.2}  θ {:4.1}°  reward/step {:+.4}  ep.len {:>6}  steps/ep {:>5}  ≥5 {:>5}  v* ≤ {:.1}  lr {:.1e}  {:.0} s (ETA {:.0} s)",
            l.update,
            l.k,
            l.sigma,
            l.theta_deg,
            l.mean_reward,
            fmt_opt(l.rollout.episode_length, 0),
            fmt_opt(l.rollout.step_events, 1),
            fmt_opt(l.rollout.fraction_five_steps, 2),
            l.speed_range[1],
            l.learning_rate,
            l.elapsed_s,
            eta
        );
    };
    let summary = run::train(&spec, out, threads, print, &|| false)
        .with_context(|| format!("training {}", out.display()))?;
    println!(
        "done: {} updates, {} env steps in {:.1} s{}",
        summary.updates,
        summary.env_steps,
        summary.seconds,
        summary
            .resumed_from
            .map(|u| format!(" (resumed from update {u})"))
            .unwrap_or_default()
    );
    Ok(())
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}

/// One command of a walking check, evaluated.
struct CommandCheck {
    name: String,
    command: [f64; 3],
    survival: f64,
    /// Planar for the omnidirectional check, sagittal for the forward one [m/s].
    tracking_error: f64,
    yaw_rate_error: f64,
    gait_symmetry: Option<f64>,
    mean_speed: f64,
    stuck_rate: Option<f64>,
    /// Mean CoT over the episodes of at least 0.5 m.
    cot: Option<f64>,
    walks: bool,
}

impl CommandCheck {
    fn json(&self) -> serde_json::Value {
        let c = self.command;
        serde_json::json!({
            "command": self.name, "v_x": c[0], "v_y": c[1], "yaw_rate": c[2],
            "survival": self.survival, "tracking_error": self.tracking_error,
            "yaw_rate_error": self.yaw_rate_error, "gait_symmetry": self.gait_symmetry,
            "mean_speed": self.mean_speed, "stuck_rate": self.stuck_rate, "cot": self.cot,
            "walks": self.walks,
        })
    }
}

/// The omnidirectional walking check ([`run::OMNI_CHECK`]) of the run in
/// `dir`: each command over `episodes` episodes against issue 20's criteria.
fn omni_checks(
    dir: &Path,
    episodes: usize,
    threads: usize,
    seed: u64,
) -> Result<Vec<CommandCheck>> {
    let mut rows = Vec::new();
    for (name, c) in run::OMNI_CHECK {
        let r = run::evaluate(
            dir,
            run::Protocol::Command(c),
            episodes,
            threads,
            seed,
            None,
            run::Capture::default(),
        )
        .with_context(|| format!("evaluating {} under `{name}`", dir.display()))?;
        let n = r.records.len().max(1) as f64;
        let planar = r.records.iter().map(|e| e.tracking_error_xy).sum::<f64>() / n;
        let walks = r.survival >= run::WALK_SURVIVAL
            && planar < run::WALK_TRACKING
            && (c[2] == 0.0 || r.tracking_error_yaw < run::WALK_TRACKING)
            && r.gait_symmetry.unwrap_or(0.0) >= run::WALK_SYMMETRY;
        rows.push(CommandCheck {
            name: name.to_string(),
            command: c,
            survival: r.survival,
            tracking_error: planar,
            yaw_rate_error: r.tracking_error_yaw,
            gait_symmetry: r.gait_symmetry,
            mean_speed: r.mean_speed,
            stuck_rate: r.stuck_rate,
            cot: r.cot,
            walks,
        });
    }
    Ok(rows)
}

/// The forward study's walking check of the run in `dir`: the fixed-speed
/// protocol at each of [`run::FORWARD_WALK_SPEEDS`] against the criteria of
/// the `runs` table (survival, sagittal tracking error, gait symmetry).
fn forward_checks(
    dir: &Path,
    episodes: usize,
    threads: usize,
    seed: u64,
) -> Result<Vec<CommandCheck>> {
    let mut rows = Vec::new();
    for v in run::FORWARD_WALK_SPEEDS {
        let r = run::evaluate(
            dir,
            run::Protocol::FixedSpeed(v),
            episodes,
            threads,
            seed,
            None,
            run::Capture::default(),
        )
        .with_context(|| format!("evaluating {} at {v} m/s", dir.display()))?;
        let walks = r.survival >= run::FORWARD_WALK_SURVIVAL
            && r.tracking_error < run::FORWARD_WALK_TRACKING
            && r.gait_symmetry.unwrap_or(0.0) >= run::FORWARD_WALK_SYMMETRY;
        rows.push(CommandCheck {
            name: format!("{v} m/s"),
            command: [v, 0.0, 0.0],
            survival: r.survival,
            tracking_error: r.tracking_error,
            yaw_rate_error: r.tracking_error_yaw,
            gait_symmetry: r.gait_symmetry,
            mean_speed: r.mean_speed,
            stuck_rate: r.stuck_rate,
            cot: r.cot,
            walks,
        });
    }
    Ok(rows)
}

/// The omnidirectional walking check ([`run::OMNI_CHECK`]): each command
/// evaluated over `episodes` episodes, one line (or one JSON object) per
/// command with whether it meets the walking criteria, then whether all do.
pub fn omni_check(
    dir: &Path,
    episodes: usize,
    threads: usize,
    seed: u64,
    json: bool,
) -> Result<()> {
    let rows = omni_checks(dir, episodes, threads, seed)?;
    let all = rows.iter().all(|r| r.walks);
    if json {
        let rows: Vec<_> = rows.iter().map(CommandCheck::json).collect();
        println!("{}", serde_json::json!({ "commands": rows, "walks": all }));
        return Ok(());
    }
    for r in &rows {
        let c = r.command;
        println!(
            "{:>8} ({:+.1}, {:+.1}, {:+.1}): survival {:.2}, tracking error {:.3} m/s, yaw-rate error {:.3} rad/s, symmetry {}, speed {:.2} m/s — {}",
            r.name,
            c[0],
            c[1],
            c[2],
            r.survival,
            r.tracking_error,
            r.yaw_rate_error,
            fmt_opt(r.gait_symmetry, 2),
            r.mean_speed,
            if r.walks { "walks" } else { "does not walk" }
        );
    }
    println!(
        "criteria: survival ≥ {}, tracking error < {} m/s (yaw rate < {} rad/s), symmetry ≥ {}: {}",
        run::WALK_SURVIVAL,
        run::WALK_TRACKING,
        run::WALK_TRACKING,
        run::WALK_SYMMETRY,
        if all {
            "met by every command"
        } else {
            "not met"
        }
    );
    Ok(())
}

/// One kept checkpoint's place in its run: its update, the env steps and
/// the training time by then (from the training log).
struct CurvePoint {
    update: u64,
    env_steps: Option<u64>,
    elapsed_s: Option<f64>,
    checks: Vec<CommandCheck>,
}

impl CurvePoint {
    fn walks(&self) -> bool {
        self.checks.iter().all(|c| c.walks)
    }

    /// CoT under the check's straight-ahead command at
    /// [`run::CONVERGENCE_SPEED`] (the forward check's 1.0 m/s, the
    /// omnidirectional check's forward command).
    fn cot(&self) -> Option<f64> {
        self.checks
            .iter()
            .find(|c| c.command == [run::CONVERGENCE_SPEED, 0.0, 0.0])
            .and_then(|c| c.cot)
    }
}

/// The first update from which every later checkpoint's CoT stays within
/// [`run::CONVERGED_CHANGE`] of the last checkpoint's (the convergence
/// table's 3 %, issue 18): when CoT stopped moving, judged in hindsight.
/// None when the last checkpoint has no CoT. `points` are in update order.
fn cot_settled_update(points: &[(u64, Option<f64>)]) -> Option<u64> {
    let last = points.last()?.1?;
    let within =
        |c: Option<f64>| c.is_some_and(|c| ((c - last) / last).abs() < run::CONVERGED_CHANGE);
    let unsettled = points.iter().rposition(|p| !within(p.1));
    let from = unsettled.map_or(0, |i| i + 1);
    points.get(from).map(|p| p.0)
}

/// The training log's (env steps, elapsed seconds) at each update.
fn log_times(rd: &run::RunDir) -> Result<std::collections::HashMap<u64, (u64, f64)>> {
    let path = rd.log();
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Default::default()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut out = std::collections::HashMap::new();
    for line in text.lines() {
        if let Ok(l) = serde_json::from_str::<UpdateLog>(line) {
            out.insert(l.update, (l.env_steps, l.elapsed_s));
        }
    }
    Ok(out)
}

/// `pdwlab walk-curve`: every checkpoint kept under `DIR/checkpoints/`
/// (scale key `keep_checkpoints`) through the run's walking check — the
/// omnidirectional one for a run with omnidirectional commands, the forward
/// study's at 0.5, 1.0 and 1.5 m/s otherwise — in update order, then the
/// first update at which every command walks (issue 20's time-to-walk).
pub fn walk_curve(
    dir: &Path,
    episodes: usize,
    threads: usize,
    seed: u64,
    json: bool,
) -> Result<()> {
    let rd = run::RunDir::new(dir);
    let spec = rd
        .read_spec()
        .with_context(|| format!("reading the run in {}", dir.display()))?;
    let kept = rd.kept_checkpoints()?;
    if kept.is_empty() {
        anyhow::bail!(
            "{}: no kept checkpoints (train with `--set keep_checkpoints=true` to keep one every `checkpoint_every` updates)",
            rd.kept().display()
        );
    }
    let omni = spec.condition.commands == locomotion::spec::CommandSet::Omni;
    let times = log_times(&rd)?;
    let mut points = Vec::new();
    for (update, path) in kept {
        let checks = if omni {
            omni_checks(&path, episodes, threads, seed)?
        } else {
            forward_checks(&path, episodes, threads, seed)?
        };
        let t = times.get(&update);
        let p = CurvePoint {
            update,
            env_steps: t.map(|t| t.0),
            elapsed_s: t.map(|t| t.1),
            checks,
        };
        if !json {
            let verdicts: Vec<String> = p
                .checks
                .iter()
                .map(|c| format!("{} {}", c.name, if c.walks { "yes" } else { "no" }))
                .collect();
            println!(
                "update {:>7}  env steps {:>11}  training {:>7} s  {}  — {}",
                p.update,
                p.env_steps
                    .map(|s| s.to_string())
                    .unwrap_or_else(|| "-".into()),
                fmt_opt(p.elapsed_s, 0),
                verdicts.join(", "),
                if p.walks() { "walks" } else { "does not walk" }
            );
        }
        points.push(p);
    }
    let first = points.iter().find(|p| p.walks());
    let cots: Vec<(u64, Option<f64>)> = points.iter().map(|p| (p.update, p.cot())).collect();
    let settled = cot_settled_update(&cots);
    if json {
        let rows: Vec<_> = points
            .iter()
            .map(|p| {
                serde_json::json!({
                    "update": p.update, "env_steps": p.env_steps, "elapsed_s": p.elapsed_s,
                    "commands": p.checks.iter().map(CommandCheck::json).collect::<Vec<_>>(),
                    "walks": p.walks(),
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "check": if omni { "omni" } else { "forward" },
                "episodes": episodes,
                "checkpoints": rows,
                "first_walking_update": first.map(|p| p.update),
                "cot_settled_update": settled,
            })
        );
        return Ok(());
    }
    match first {
        Some(p) => println!(
            "first update at which every command walks: {} ({} env steps, {} s of training)",
            p.update,
            p.env_steps
                .map(|s| s.to_string())
                .unwrap_or_else(|| "-".into()),
            fmt_opt(p.elapsed_s, 0)
        ),
        None => println!(
            "no kept checkpoint walks under every command (the last: update {})",
            points.last().map(|p| p.update).unwrap_or(0)
        ),
    }
    let cot_line = cots
        .iter()
        .map(|(u, c)| format!("{u}: {}", fmt_opt(*c, 3)))
        .collect::<Vec<_>>()
        .join(", ");
    println!(
        "CoT at {} m/s by update: {cot_line}",
        run::CONVERGENCE_SPEED
    );
    match settled {
        Some(u) => println!(
            "CoT within {:.0} % of the last checkpoint's from update {u} on",
            run::CONVERGED_CHANGE * 100.0
        ),
        None => println!("no CoT at the last checkpoint (it covers under 0.5 m an episode)"),
    }
    Ok(())
}

/// Files an evaluation writes besides its summary.
pub struct EvalFiles<'a> {
    /// Environment 0's first episode as CSV rows (`--trace`).
    pub trace: Option<&'a Path>,
    /// The same episode's poses as JSON (`--gait`).
    pub gait: Option<&'a Path>,
    /// The same episode in full as a rerun recording (`--record`, the
    /// `rerun` feature).
    pub record: Option<&'a Path>,
}

/// Evaluates a run at one forward speed and prints the summary.
pub fn eval(
    dir: &Path,
    protocol: run::Protocol,
    episodes: usize,
    threads: usize,
    seed: u64,
    json: bool,
    files: EvalFiles,
) -> Result<()> {
    let EvalFiles {
        trace,
        gait,
        record,
    } = files;
    if record.is_some() && !cfg!(feature = "rerun") {
        anyhow::bail!(
            "--record: this pdwlab was built without rerun recordings; build it with `cargo build --release --features rerun`"
        );
    }
    let mut file = match trace {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let r = run::evaluate(
        dir,
        protocol,
        episodes,
        threads,
        seed,
        file.as_mut().map(|f| f as &mut dyn std::io::Write),
        run::Capture {
            gait: gait.is_some(),
            rollout: record.is_some(),
        },
    )
    .with_context(|| format!("evaluating {}", dir.display()))?;
    if let (Some(path), Some(trace)) = (gait, &r.gait) {
        let text = serde_json::to_vec(trace)?;
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(
            "{}: {} frames ({} bytes)",
            path.display(),
            trace.frames.len(),
            text.len()
        );
    }
    #[cfg(feature = "rerun")]
    if let (Some(path), Some(rollout)) = (record, &r.rollout) {
        let bytes = crate::recording::encode(rollout)?;
        // Read back with rerun's own decoder before it is written: what
        // the viewer will find in it.
        let c = crate::recording::contents(&bytes)?;
        std::fs::write(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(
            "{}: {} frames as {} entities over {} points of {} ({} bytes); open it with `rerun {}`",
            path.display(),
            rollout.frames.len(),
            c.entities.len(),
            c.time_points,
            crate::recording::TIMELINE,
            bytes.len(),
            path.display()
        );
    }
    if json {
        let v = serde_json::json!({
            "survival": r.survival,
            "tracking_error": r.tracking_error,
            "mean_speed": r.mean_speed,
            "distance": r.distance,
            "displacement": r.displacement,
            "progress": r.progress,
            "stuck_rate": r.stuck_rate,
            "tracking_rate": r.tracking_rate,
            "cot": r.cot,
            "cot_pos": r.cot_pos,
            "cot_neg": r.cot_neg,
            "gait_symmetry": r.gait_symmetry,
            "step_events": r.step_events,
            "episodes": r.episodes,
            "protocol": protocol.name(),
            "speed": r.speed,
            "group_work_shares": r.group_work_shares,
            "phase": r.phase,
        });
        println!("{v}");
    } else {
        let o = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
        println!(
            "{} {} episodes at {:.2} m/s: survival {:.3}, tracking error {:.3} m/s, mean speed {:.3} m/s, distance {:.2} m (displacement {:.2} m, progress {:.2} m), stuck {}, CoT {} (+{} / −{}), gait symmetry {}, step events {:.1}",
            r.episodes,
            protocol.name(),
            r.speed,
            r.survival,
            r.tracking_error,
            r.mean_speed,
            r.distance,
            r.displacement,
            r.progress,
            o(r.stuck_rate),
            o(r.cot),
            o(r.cot_pos),
            o(r.cot_neg),
            o(r.gait_symmetry),
            r.step_events
        );
    }
    Ok(())
}

/// `pdwlab export-policy`: the ONNX file and its parity recording.
pub fn export_policy(
    dir: &Path,
    out: &Path,
    envs: usize,
    steps: usize,
    speed: f64,
    threads: usize,
) -> Result<()> {
    let rd = locomotion::run::RunDir::new(dir);
    let spec = rd
        .read_spec()
        .with_context(|| format!("reading the run in {}", dir.display()))?;
    let checkpoint = rd.checkpoint();
    let bytes =
        std::fs::read(&checkpoint).with_context(|| format!("reading {}", checkpoint.display()))?;
    let update = rl::checkpoint::update_of(&bytes)
        .with_context(|| format!("reading {}", checkpoint.display()))?;
    let policy = rl::Policy::load(&checkpoint)?;
    let metadata = locomotion::deploy::policy_metadata(&spec, update, env!("PDWLAB_COMMIT"))?;
    let model = rl::onnx::export(&policy, &metadata)?;
    std::fs::write(out, &model).with_context(|| format!("writing {}", out.display()))?;
    let recording = locomotion::deploy::record_actor(dir, envs, steps, speed, threads)?;
    let parity = out.with_extension("parity.json");
    let text = serde_json::to_string(&recording)?;
    std::fs::write(&parity, text).with_context(|| format!("writing {}", parity.display()))?;
    println!(
        "{}: the actor of {} (update {update}, {} observations → {} actions{}), {} bytes",
        out.display(),
        dir.display(),
        policy.obs_dim(),
        policy.action_dim(),
        if spec.scale.arch(spec.condition.policy).is_recurrent() {
            ", LSTM state as h_in/c_in → h_out/c_out"
        } else {
            ""
        },
        model.len()
    );
    println!(
        "{}: {} observations and pdwlab's actions for them ({} envs × {} steps at {speed} m/s)",
        parity.display(),
        envs * steps,
        envs,
        steps
    );
    println!(
        "check it with ONNX Runtime: python3 tools/deploy/check_onnx.py {}",
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::cot_settled_update;

    #[test]
    fn cot_settles_where_it_stays_within_three_percent_of_the_last() {
        let c = |v: &[(u64, Option<f64>)]| cot_settled_update(v);
        // Falls to 0.50, leaves 3 % at 300 (0.52 is 4 % off), back within it.
        let pts = [
            (100, Some(1.0)),
            (200, Some(0.51)),
            (300, Some(0.52)),
            (400, Some(0.505)),
            (500, Some(0.50)),
        ];
        assert_eq!(c(&pts), Some(400));
        // A checkpoint without a CoT (it stood) is not settled.
        let pts = [(100, Some(0.5)), (200, None), (300, Some(0.5))];
        assert_eq!(c(&pts), Some(300));
        // Settled throughout; the last alone; no CoT at the end; nothing.
        assert_eq!(c(&[(1, Some(0.5)), (2, Some(0.49))]), Some(1));
        assert_eq!(c(&[(7, Some(0.5))]), Some(7));
        assert_eq!(c(&[(1, Some(0.5)), (2, None)]), None);
        assert_eq!(c(&[]), None);
    }
}
