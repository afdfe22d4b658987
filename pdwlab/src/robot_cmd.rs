//! `pdwlab robot import|show|mjcf`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use sim::{Robot, RobotDescription};

/// Loads a built-in robot by name, or a description file (its full form).
pub fn load_robot(name_or_file: &str) -> Result<Robot> {
    let path = Path::new(name_or_file);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let desc = RobotDescription::from_toml_str(&text)
            .with_context(|| format!("in {}", path.display()))?;
        return Ok(Robot::full(desc));
    }
    Ok(Robot::by_name(name_or_file)?)
}

pub fn import(file: &Path, name: Option<String>, output: Option<PathBuf>) -> Result<()> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let name = name.unwrap_or_else(|| {
        file.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "robot".into())
    });
    let (desc, report) = sim::urdf::import_urdf(&text, &name)?;
    for (child, parent) in &report.merged_links {
        eprintln!("merged fixed link {child} into {parent}");
    }
    for (link, what) in &report.skipped_collisions {
        eprintln!("skipped collision on {link}: {what}");
    }
    let toml = desc.to_toml_string()?;
    match output {
        Some(out) => {
            std::fs::write(&out, toml).with_context(|| format!("writing {}", out.display()))?
        }
        None => print!("{toml}"),
    }
    eprintln!(
        "{}: {} links, {} joints, {} colliders, total mass {:.4} kg",
        desc.name,
        desc.links.len(),
        desc.joints.len(),
        desc.colliders.len(),
        desc.total_mass()
    );
    Ok(())
}

pub fn show(robot: &str) -> Result<()> {
    let robot = load_robot(robot)?;
    let d = &robot.description;
    println!(
        "robot {} (from {}), root {:?}",
        robot.name, d.name, robot.variant.root
    );
    println!("total mass {:.4} kg", d.total_mass());
    println!("links ({}):", d.links.len());
    for l in &d.links {
        println!(
            "  {:<28} {:>8.4} kg  com [{:+.4}, {:+.4}, {:+.4}]",
            l.name, l.mass, l.com[0], l.com[1], l.com[2]
        );
    }
    let lock = robot.lock_pose().to_owned();
    let pose = d.pose_angles(&lock)?;
    println!(
        "joints ({} actuated of {}):",
        robot.actuated_joints().len(),
        d.joints.len()
    );
    println!(
        "  {:<3} {:<28} {:>9} {:>9} {:>8} {:>7} {:>6} {:>5} {:>8}",
        "#", "name", "lower", "upper", "effort", "vel", "kp", "kd", "armature"
    );
    for (i, j) in d.joints.iter().enumerate() {
        let active = robot.variant.active_joints.contains(&j.name);
        let state = if active {
            String::new()
        } else {
            format!("  locked at {:+.3} ({lock})", pose[i])
        };
        println!(
            "  {:<3} {:<28} {:>9.4} {:>9.4} {:>8.1} {:>7.1} {:>6.1} {:>5.1} {:>8.4}{state}",
            i, j.name, j.lower, j.upper, j.effort, j.velocity, j.kp, j.kd, j.armature
        );
    }
    println!(
        "colliders: {}, floor pairs: {}, self pairs: {}{}",
        d.colliders.len(),
        d.contacts.floor.len(),
        d.contacts.self_pairs.len(),
        if robot.variant.self_collisions {
            ""
        } else {
            " (disabled in this variant)"
        }
    );
    println!("feet: {}", d.feet.join(", "));
    Ok(())
}

pub fn mjcf(robot: &str, gain_scale: f32, output: Option<PathBuf>) -> Result<()> {
    if !(gain_scale.is_finite() && gain_scale > 0.0) {
        anyhow::bail!("--gain-scale must be positive, got {gain_scale}");
    }
    let robot = load_robot(robot)?;
    let model = sim::Model::resolve(&robot)?;
    let config = sim::SimConfig {
        gain_scale,
        ..sim::SimConfig::default()
    };
    let doc = sim::mjcf::to_mjcf(&model, &config);
    match output {
        Some(out) => {
            std::fs::write(&out, doc).with_context(|| format!("writing {}", out.display()))?
        }
        None => print!("{doc}"),
    }
    Ok(())
}
