//! `pdwlab hardware recover` and `pdwlab eval --log-hardware-format`:
//! traversal logs, and the distance recovered from them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use locomotion::hardware::{self, RecoveryOptions};

fn model_of(robot: &str) -> Result<sim::model::Model> {
    Ok(sim::model::Model::resolve(&crate::robot_cmd::load_robot(
        robot,
    )?)?)
}

/// `pdwlab hardware recover`.
pub fn recover(
    files: &[PathBuf],
    robot: &str,
    opts: RecoveryOptions,
    ignore_contact: bool,
    json: bool,
) -> Result<()> {
    let model = model_of(robot)?;
    let mut fractions = Vec::new();
    for file in files {
        let mut tr = hardware::read_csv(file, &model)?;
        if ignore_contact {
            tr.contact = None;
        }
        let r = hardware::recover(&tr, &model, &opts)
            .with_context(|| format!("recovering {}", file.display()))?;
        if let Some(f) = r.recovered_fraction {
            fractions.push(f);
        }
        if json {
            let mut v = serde_json::to_value(&r)?;
            v["file"] = file.display().to_string().into();
            println!("{v}");
            continue;
        }
        let fmt = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v:.3}"));
        println!(
            "{}: {} steps, {:.1} s, distance {:.2} m{} ({:.2} m/s), CoT {}, CoT⁺ {}, contact {}",
            file.display(),
            r.steps,
            r.seconds,
            r.distance,
            match (r.true_distance, r.recovered_fraction) {
                (Some(t), Some(f)) => format!(" of {t:.2} m true ({:.1} %)", 100.0 * f),
                _ => String::new(),
            },
            r.speed,
            fmt(r.cot),
            fmt(r.cot_pos),
            if r.logged_contact {
                "logged"
            } else {
                "from foot height"
            }
        );
    }
    if !json && fractions.len() > 1 {
        let mut f = fractions.clone();
        f.sort_by(f64::total_cmp);
        println!(
            "recovered fraction over {} traversals: median {:.1} %, range {:.1}–{:.1} %",
            f.len(),
            100.0 * f[f.len() / 2],
            100.0 * f[0],
            100.0 * f[f.len() - 1]
        );
    }
    Ok(())
}

/// `pdwlab eval --log-hardware-format DIR`: the fixed-speed episodes as logs.
pub fn simulate(run: &Path, out: &Path, speed: f64, episodes: usize, threads: usize) -> Result<()> {
    let spec = locomotion::run::RunDir::new(run)
        .read_spec()
        .with_context(|| format!("reading the run in {}", run.display()))?;
    let model = sim::model::Model::resolve(&sim::Robot::by_name(&spec.scale.robot)?)?;
    let traversals = hardware::simulate(run, speed, episodes, threads)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for (i, tr) in traversals.iter().enumerate() {
        let path = out.join(format!("episode-{i:03}.csv"));
        let mut w = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        hardware::write_csv(&mut w, tr, &model)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    eprintln!(
        "{} traversals at {speed} m/s in the hardware log format under {} (robot {})",
        traversals.len(),
        out.display(),
        spec.scale.robot
    );
    Ok(())
}

/// `pdwlab hardware import`: every file read and recovered first; then one
/// request stores them all, or, on any refusal, none.
#[allow(clippy::too_many_arguments)]
pub fn import(
    files: &[PathBuf],
    robot: &str,
    opts: RecoveryOptions,
    study: i64,
    condition: &str,
    direction: &str,
    server: &str,
    token: &str,
) -> Result<()> {
    let model = model_of(robot)?;
    let mut rows = Vec::new();
    for file in files {
        let tr = hardware::read_csv(file, &model)?;
        let recovery = hardware::recover(&tr, &model, &opts)
            .with_context(|| format!("recovering {}", file.display()))?;
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| file.display().to_string());
        rows.push(protocol::TraversalRow {
            condition: condition.to_string(),
            direction: direction.to_string(),
            name,
            recovery,
        });
    }
    let metres: f64 = rows.iter().map(|r| r.recovery.distance).sum();
    let answer = crate::service_cmd::post_json(
        server,
        &protocol::paths::study_traversals(study),
        token,
        &protocol::TraversalBatch { rows },
        &format!("study {study}"),
    )?;
    let v: serde_json::Value = serde_json::from_str(&answer)?;
    println!(
        "study {study}, {condition}, {direction}: {} traversals stored, {} already there \
         ({metres:.1} m recovered); table: pdwlab export --study {study} --table hardware --format csv",
        v["stored"], v["already_stored"]
    );
    Ok(())
}
