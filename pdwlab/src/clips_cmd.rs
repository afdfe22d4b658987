//! `pdwlab clips check|synth`: the AMP reference clips a study will read.

use std::sync::Arc;

use anyhow::{Context, Result};
use locomotion::amp::{self, Features, Reference};
use serde_json::json;
use sim::Model;

use crate::robot_cmd::load_robot;

/// Reads clips as an AMP run would (`amp_clips`), computes their motion
/// features for `robot`, and prints what was found as JSON.
pub fn check(clips: &str, robot: &str) -> Result<()> {
    let robot = load_robot(robot)?;
    let loaded = amp::load_clips(clips, &robot)?;
    let model = Arc::new(Model::resolve(&robot)?);
    let features = Features::new(model)?;
    // The features of every frame, as training samples them (a 0.02 s control step).
    let reference = Reference::new(&loaded, &features, &robot, 0.02)
        .with_context(|| format!("motion features of {clips}"))?;
    let (mean, _) = reference.statistics();
    let list: Vec<_> = loaded
        .iter()
        .map(|c| json!({"name": c.name, "frames": c.frames.len(), "seconds": c.seconds()}))
        .collect();
    let total: f64 = loaded.iter().map(|c| c.seconds()).sum();
    // Φ[4] is the root's forward velocity in the yaw frame.
    let out = json!({
        "robot": robot.name,
        "clips": list,
        "seconds": total,
        "feature_dim": features.dim(),
        "mean_forward_speed": mean[4],
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// Prints the built-in kinematic walk as a clip CSV (the format `check`
/// and AMP runs read).
pub fn synth(robot: &str, speed: f64, seconds: f64) -> Result<()> {
    if !(speed.is_finite() && seconds.is_finite() && seconds > 0.0) {
        anyhow::bail!("--speed must be a number and --seconds positive");
    }
    let robot = load_robot(robot)?;
    let clip = amp::synthetic_walk(&robot, speed, seconds)?;
    let mut header = vec!["x", "y", "z", "qx", "qy", "qz", "qw"];
    header.extend(robot.description.joints.iter().map(|j| j.name.as_str()));
    let mut out = csv::Writer::from_writer(std::io::stdout().lock());
    out.write_record(&header)?;
    for row in &clip.frames {
        out.write_record(row.iter().map(|v| format!("{v:.6}")))?;
    }
    out.flush()?;
    Ok(())
}
