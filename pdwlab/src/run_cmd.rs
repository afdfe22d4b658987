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
    let mut rows = Vec::new();
    let mut all = true;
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
        let symmetry = r.gait_symmetry.unwrap_or(0.0);
        let walks = r.survival >= run::WALK_SURVIVAL
            && planar < run::WALK_TRACKING
            && (c[2] == 0.0 || r.tracking_error_yaw < run::WALK_TRACKING)
            && symmetry >= run::WALK_SYMMETRY;
        all &= walks;
        rows.push(serde_json::json!({
            "command": name, "v_x": c[0], "v_y": c[1], "yaw_rate": c[2],
            "survival": r.survival, "tracking_error": planar,
            "yaw_rate_error": r.tracking_error_yaw, "gait_symmetry": r.gait_symmetry,
            "mean_speed": r.mean_speed, "stuck_rate": r.stuck_rate, "walks": walks,
        }));
        if !json {
            println!(
                "{name:>8} ({:+.1}, {:+.1}, {:+.1}): survival {:.2}, tracking error {:.3} m/s, yaw-rate error {:.3} rad/s, symmetry {}, speed {:.2} m/s — {}",
                c[0],
                c[1],
                c[2],
                r.survival,
                planar,
                r.tracking_error_yaw,
                fmt_opt(r.gait_symmetry, 2),
                r.mean_speed,
                if walks { "walks" } else { "does not walk" }
            );
        }
    }
    if json {
        println!("{}", serde_json::json!({ "commands": rows, "walks": all }));
    } else {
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
