//! `pdwlab`: the command-line front of the project.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod bench;
mod robot_cmd;

#[derive(Parser)]
#[command(
    name = "pdwlab",
    version,
    about = "Experiment orchestration for PDW-guided humanoid locomotion"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Measure speed.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
    /// Robot descriptions: import a URDF, show a robot.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Physics steps per second of a robot standing under PD (the standing test's gains).
    Sim {
        /// Built-in robot name or description file.
        #[arg(long, default_value = "g1_29dof")]
        robot: String,
        /// Number of environments.
        #[arg(long, default_value_t = 1)]
        envs: usize,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Wall-clock seconds to measure for.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Run exactly this many control steps instead of timing windows
        /// (fixed work, for instruction-counting profilers such as callgrind).
        #[arg(long)]
        control_steps: Option<usize>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Convert a URDF with primitive collision shapes into pdwlab's TOML format.
    Import {
        /// The URDF file.
        file: PathBuf,
        /// Robot name (default: the file stem).
        #[arg(long)]
        name: Option<String>,
        /// Write here instead of standard output.
        #[arg(long, short)]
        output: Option<PathBuf>,
    },
    /// Print a robot's links, joints, limits and total mass.
    Show {
        /// A built-in robot name (g1_29dof, g1_12dof, g1_sagittal) or a TOML file.
        robot: String,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Bench { command } => match command {
            BenchCommand::Sim {
                robot,
                envs,
                threads,
                seconds,
                control_steps,
                json,
            } => bench::sim(&robot, envs, threads, seconds, control_steps, json),
        },
        Command::Robot { command } => match command {
            RobotCommand::Import { file, name, output } => robot_cmd::import(&file, name, output),
            RobotCommand::Show { robot } => robot_cmd::show(&robot),
        },
    }
    .context("pdwlab failed")
}
