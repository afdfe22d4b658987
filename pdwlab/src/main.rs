//! `pdwlab`: the command-line front of the project.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod bench;
mod bench_rl;
mod clips_cmd;
mod hardware_cmd;
#[cfg(feature = "rerun")]
mod recording;
mod robot_cmd;

/// The worker's rerun recorder: this build's, if it has the `rerun` feature.
#[cfg(feature = "rerun")]
const RECORDER: Option<worker::Recorder> = Some(recording::encode_for_worker);
#[cfg(not(feature = "rerun"))]
const RECORDER: Option<worker::Recorder> = None;
mod run_cmd;
mod service_cmd;
mod stats_cmd;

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
    /// Train one run of a study (resumes if OUT holds its checkpoint).
    Train {
        /// Study file (experiments/*.toml).
        #[arg(long)]
        study: PathBuf,
        /// Condition id within the study.
        #[arg(long)]
        condition: String,
        /// Seed.
        #[arg(long)]
        seed: u64,
        /// Scale: paper, laptop or smoke.
        #[arg(long, default_value = "laptop")]
        scale: String,
        /// Run directory.
        #[arg(long)]
        out: PathBuf,
        /// Override a condition or scale field, e.g. `--set updates=40` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Worker threads (simulator and trainer).
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Export a run's policy for the robot: its actor as ONNX (observation
    /// normaliser folded in, an LSTM's state as inputs and outputs, the
    /// joints, gains, default pose, action scale, control period and
    /// observation layout as metadata), and beside it a recording of the
    /// actor's inputs and outputs in simulation (`NAME.parity.json`) for
    /// `tools/deploy/check_onnx.py`.
    ExportPolicy {
        /// Run directory written by `pdwlab train` (or a worker).
        #[arg(long)]
        run: PathBuf,
        /// The ONNX file to write.
        #[arg(short, long)]
        out: PathBuf,
        /// Environments of the recording.
        #[arg(long, default_value_t = 20)]
        record_envs: usize,
        /// Control steps of the recording (20 × 50 = 1,000 observations).
        #[arg(long, default_value_t = 50)]
        record_steps: usize,
        /// Commanded forward speed of the recording [m/s].
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Evaluate a trained run at a commanded forward speed, guidance off.
    Eval {
        /// Run directory written by `pdwlab train`.
        #[arg(long)]
        run: PathBuf,
        /// Evaluation protocol: the fixed commanded speed `--speed`, or the
        /// forward-only phase protocol (v_x* ~ U(0.4, 1.6) m/s).
        #[arg(long, value_enum, default_value_t = EvalProtocol::FixedSpeed)]
        protocol: EvalProtocol,
        /// Commanded forward speed [m/s] (fixed-speed protocol).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Episodes (one per environment).
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Seed of the evaluation episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Write environment 0's first episode, one CSV row per control step.
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Write environment 0's first episode pose by pose as JSON (every
        /// body's position, foot contacts, joint power: what the dashboard's
        /// stride viewer plays).
        #[arg(long, value_name = "OUT.json")]
        gait: Option<PathBuf>,
        /// Write environment 0's first episode as a rerun recording (the
        /// bodies' collision primitives posed on a `sim_time` timeline,
        /// contacts and contact forces, velocities, reward terms, joint
        /// power, running CoT; open it with `rerun OUT.rrd`). Needs a pdwlab
        /// built with `--features rerun`.
        #[arg(long, value_name = "OUT.rrd")]
        record: Option<PathBuf>,
        /// Also write each episode of the fixed-speed protocol as a hardware
        /// traversal log (`DIR/episode-NNN.csv`, with the true position),
        /// for `pdwlab hardware recover`.
        #[arg(long, value_name = "DIR")]
        log_hardware_format: Option<PathBuf>,
    },
    /// Time to walk: each checkpoint a run kept (`--set
    /// keep_checkpoints=true` at training) evaluated against the walking
    /// criteria — the omnidirectional check (`eval --protocol omni-check`)
    /// for a run with omnidirectional commands, the forward study's at 0.5,
    /// 1.0 and 1.5 m/s otherwise — in update order, with the env steps and
    /// training time of each, then the first update at which every command
    /// walks, each checkpoint's CoT at 1.0 m/s straight ahead, and the first
    /// update from which that CoT stays within 3 % of the last checkpoint's
    /// (time to converged CoT).
    WalkCurve {
        /// Run directory written by `pdwlab train` (its `checkpoints/`).
        #[arg(long)]
        run: PathBuf,
        /// Episodes per command and checkpoint.
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Seed of the evaluation episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Statistics over CSV files (header row), one JSON object printed.
    Stats {
        #[command(subcommand)]
        command: StatsCommand,
    },
    /// Traversals logged on the robot: the distance they covered, recovered
    /// from joint angles and IMU alone, and their CoT (Sec. IV-E).
    Hardware {
        #[command(subcommand)]
        command: HardwareCommand,
    },
    /// Robot descriptions: import a URDF, show a robot.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
    /// AMP reference clips: check a clip set, write the built-in synthetic walk.
    Clips {
        #[command(subcommand)]
        command: ClipsCommand,
    },
    /// The server, N local workers and (optionally) a study: the main job.
    Up {
        /// Data directory (SQLite store, tokens, checkpoints, worker dirs).
        #[arg(long)]
        data: PathBuf,
        /// Local worker processes.
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Address to listen on.
        #[arg(long, default_value = service_cmd::DEFAULT_BIND)]
        bind: SocketAddr,
        /// Lease length [s]: a run whose worker is silent this long is requeued.
        #[arg(long, default_value_t = 60)]
        lease_seconds: u64,
        /// Threads per worker (default: the cores shared among the workers).
        #[arg(long)]
        threads: Option<usize>,
        /// Study file to submit once the server is up.
        #[arg(long)]
        submit: Option<PathBuf>,
        /// Scale of the submitted study.
        #[arg(long, default_value = "smoke")]
        scale: String,
        /// Seeds (the file's when left out), e.g. `--seeds 42,123`.
        #[arg(long, value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Conditions (all when left out), e.g. `--conditions flat,slope-vb-pw`.
        #[arg(long, value_delimiter = ',')]
        conditions: Vec<String>,
        /// Override a condition or scale field in every run (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Stop the workers and the server once the submitted study has ended.
        #[arg(long)]
        exit_when_done: bool,
    },
    /// The experiment server (REST API, dashboard, SQLite store).
    Serve {
        /// Data directory.
        #[arg(long)]
        data: PathBuf,
        /// Address to listen on.
        #[arg(long, default_value = service_cmd::DEFAULT_BIND)]
        bind: SocketAddr,
        /// Lease length [s].
        #[arg(long, default_value_t = 60)]
        lease_seconds: u64,
        /// The largest checkpoint upload accepted [MiB].
        #[arg(long, default_value_t = server::DEFAULT_MAX_CHECKPOINT_BYTES / (1024 * 1024))]
        max_checkpoint_mb: usize,
        /// The longest one request may take, its body included [s].
        #[arg(long, default_value_t = server::DEFAULT_REQUEST_TIMEOUT_SECONDS)]
        request_timeout_seconds: u64,
    },
    /// A pull worker: claims queued runs, trains, evaluates, reports.
    Worker {
        /// Server URL.
        #[arg(long, default_value = "http://127.0.0.1:8700")]
        server: String,
        /// Worker token (else PDWLAB_TOKEN, else DATA/tokens/worker via --data).
        #[arg(long)]
        token: Option<String>,
        /// The server's data directory, to read the worker token from.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Where runs are trained.
        #[arg(long, default_value = "pdwlab-work")]
        work: PathBuf,
        /// Threads for simulation and training.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Name reported to the server (default: host and pid).
        #[arg(long)]
        name: Option<String>,
        /// Exit when nothing is queued.
        #[arg(long)]
        exit_when_idle: bool,
        /// Limit each run's training process to this much address space
        /// [MiB]: a run too large for the machine then fails with "memory
        /// allocation of N bytes failed" instead of meeting the OOM killer.
        /// Either way only that run fails; the worker goes on.
        #[arg(long)]
        memory_limit_mb: Option<u64>,
        /// Train in the worker's own process instead of one per run (a
        /// crash or an allocation failure then ends the worker).
        #[arg(long)]
        in_process: bool,
    },
    /// One run's attempt, started by `pdwlab worker` (not for direct use).
    #[command(hide = true)]
    WorkerAttempt {
        /// The attempt file the worker wrote.
        file: PathBuf,
    },
    /// Submit a study sweep to a server.
    Submit {
        /// Study file (experiments/*.toml).
        file: PathBuf,
        /// Scale.
        #[arg(long)]
        scale: String,
        /// Seeds (the file's when left out), e.g. `--seeds 42,123`.
        #[arg(long, value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Conditions (all when left out).
        #[arg(long, value_delimiter = ',')]
        conditions: Vec<String>,
        /// Override a condition or scale field in every run (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Server URL.
        #[arg(long, default_value = "http://127.0.0.1:8700")]
        server: String,
        /// Submit token (else PDWLAB_TOKEN, else DATA/tokens/submit via --data).
        #[arg(long)]
        token: Option<String>,
        /// The server's data directory, to read the submit token from.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Wait until every run has ended (non-zero exit if any failed).
        #[arg(long)]
        wait: bool,
        /// Print JSON: the last line is {"study", "runs", "succeeded", "failed"}.
        #[arg(long)]
        json: bool,
    },
    /// Print a study's table from the server.
    Export {
        /// Study id.
        #[arg(long)]
        study: i64,
        /// Table: one of `GET /api/studies/ID/tables` (`server::results::tables::TABLES`),
        /// or one of the paper's names for it.
        #[arg(long, value_parser = table_names())]
        table: String,
        /// csv or latex.
        #[arg(long, default_value = "csv")]
        format: String,
        /// Server URL.
        #[arg(long, default_value = "http://127.0.0.1:8700")]
        server: String,
    },
    /// Print an sbatch job-array script whose tasks run workers for a study.
    Slurm {
        /// Study id.
        #[arg(long)]
        study: i64,
        /// Array tasks (workers).
        #[arg(long)]
        array: usize,
        /// Server URL, as the cluster's nodes reach it.
        #[arg(long, default_value = "http://127.0.0.1:8700")]
        server: String,
        /// CPUs per task (the worker's threads).
        #[arg(long, default_value_t = 4)]
        threads: usize,
        /// Wall-clock limit per task.
        #[arg(long, default_value = "24:00:00")]
        time: String,
        /// File on the cluster holding the worker token.
        #[arg(long, default_value = "$HOME/.pdwlab/worker-token")]
        token_file: String,
        /// The pdwlab binary as the compute nodes see it (default: this
        /// one's absolute path, for a shared file system).
        #[arg(long)]
        pdwlab: Option<String>,
        /// Seconds before the time limit at which a task's worker gets
        /// SIGTERM (it then checkpoints and releases its run).
        #[arg(long, default_value_t = 120)]
        signal_seconds: u32,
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
        /// Physics engine: auto (planar for robots held in the sagittal
        /// plane, rapier otherwise), rapier or planar.
        #[arg(long, default_value = "auto")]
        engine: String,
        /// Also step the same robot in MuJoCo, interleaved with pdwlab's
        /// engine (three rounds of `--seconds` each), and print the ratio:
        /// the Python interpreter to run `tools/mujoco/bench_standing.py`
        /// with (one that has `pip install mujoco`). One environment, one
        /// thread, as MuJoCo's side runs.
        #[arg(long, value_name = "PYTHON")]
        mujoco: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// The cross-engine gait check: one checkpoint of a sagittal robot
    /// evaluated in the planar engine and in rapier on the same episodes,
    /// and how far apart they walk (CoT within 1 %, step events within 3 %
    /// is agreement).
    Engines {
        /// Run directory written by `pdwlab train` (a planar-capable robot).
        #[arg(long)]
        run: PathBuf,
        /// Commanded forward speed [m/s].
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Episodes per engine.
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Seed of the evaluation episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Learning check: PPO on Pendulum-v1 or its no-velocity variant.
    Learn {
        /// pendulum or pendulum-novel.
        task: String,
        /// mlp or lstm.
        #[arg(long, default_value = "mlp")]
        policy: String,
        /// Environment steps to train for.
        #[arg(long, default_value_t = 500_000)]
        steps: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Only the JSON result line.
        #[arg(long)]
        json: bool,
    },
    /// The whole training loop of one run (task, simulator, PPO) for a few
    /// updates: env steps per second and where each update's time goes.
    Train {
        /// Study file (experiments/*.toml).
        #[arg(long)]
        study: PathBuf,
        /// Condition id within the study.
        #[arg(long)]
        condition: String,
        /// Scale: paper, laptop or smoke.
        #[arg(long, default_value = "laptop")]
        scale: String,
        /// Updates to run (overrides the scale's).
        #[arg(long, default_value_t = 30)]
        updates: u64,
        /// Seed.
        #[arg(long, default_value_t = 42)]
        seed: u64,
        /// Override a condition or scale field (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// PPO update time (5 epochs × 4 minibatches) on synthetic data at the paper's shapes.
    Ppo {
        /// mlp ([512, 256, 128]) or lstm (LSTM 256 + [256, 128]).
        #[arg(long, default_value = "mlp")]
        policy: String,
        /// Environments.
        #[arg(long, default_value_t = 1024)]
        envs: usize,
        /// Steps per environment per update.
        #[arg(long, default_value_t = 24)]
        steps: usize,
        /// Actor observation size.
        #[arg(long, default_value_t = 480)]
        obs: usize,
        /// Critic observation size.
        #[arg(long, default_value_t = 495)]
        critic_obs: usize,
        /// Action size.
        #[arg(long, default_value_t = 29)]
        actions: usize,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Updates to time (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Shards of each minibatch's gradient (`update_shards`).
        #[arg(long, default_value_t = 1)]
        shards: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// `pdwlab eval --protocol`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum EvalProtocol {
    /// The fixed commanded speed `--speed` (Sec. V-A).
    FixedSpeed,
    /// v_x* ~ U(0.4, 1.6) m/s, for the phase-resolved joint power (Sec. IV-D).
    ForwardPhase,
    /// One command per episode from the omnidirectional deployment distribution (App. F).
    OmniRandom,
    /// `--speed` with the training pushes, for push-recovery survival.
    PushRecovery,
    /// The omnidirectional walking check: forward 1.0, backward 0.5, lateral
    /// 0.5 m/s and turning 0.5 rad/s at 0.5 m/s, each against the walking
    /// criteria (survival, tracking, symmetry).
    OmniCheck,
}

#[derive(Subcommand)]
enum StatsCommand {
    /// Paired t-test of mean(a − b) over rows (one seed per row).
    PairedT {
        /// CSV file.
        #[arg(long)]
        csv: PathBuf,
        /// Column a.
        #[arg(long)]
        a: String,
        /// Column b.
        #[arg(long)]
        b: String,
        /// two-sided, less (mean(a − b) < 0) or greater.
        #[arg(long, default_value = "two-sided")]
        alternative: String,
    },
    /// Bootstrap confidence interval of a column's mean.
    Bootstrap {
        /// CSV file.
        #[arg(long)]
        csv: PathBuf,
        /// Column.
        #[arg(long)]
        col: String,
        /// percentile, basic or bca.
        #[arg(long, default_value = "bca")]
        method: String,
        /// Resamples.
        #[arg(long, default_value_t = 10_000)]
        resamples: usize,
        /// Confidence level.
        #[arg(long, default_value_t = 0.95)]
        confidence: f64,
        /// Seed of the resampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// 2 × 2 factorial decomposition (columns seed, a, b, y; 0/0 the baseline cell).
    Factorial {
        /// CSV file.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Speed-matched means (columns condition, seed, speed, value).
    SpeedMatched {
        /// CSV file.
        #[arg(long)]
        csv: PathBuf,
        /// Bin width [m/s].
        #[arg(long, default_value_t = 0.1)]
        bin_width: f64,
    },
}

#[derive(Subcommand)]
enum ClipsCommand {
    /// Read clips as an AMP run would and print their frames, durations and
    /// feature size as JSON (an error names the file, row and column).
    Check {
        /// A CSV clip, a directory of them, or `synthetic`.
        clips: String,
        /// The robot whose joints the clips animate.
        #[arg(long, default_value = "g1_29dof")]
        robot: String,
    },
    /// Print the built-in kinematic walking cycle as a clip CSV (30 fps).
    Synth {
        /// Robot.
        #[arg(long, default_value = "g1_29dof")]
        robot: String,
        /// Walking speed [m/s].
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Duration [s].
        #[arg(long, default_value_t = 4.0)]
        seconds: f64,
    },
}

/// The distance recovery's settings, shared by `hardware recover` and
/// `hardware import` (defaults: `RecoveryOptions::default()`).
#[derive(clap::Args)]
struct RecoveryArgs {
    /// Seconds dropped at the start (the rise to steady walking).
    #[arg(long, default_value_t = locomotion::hardware::RecoveryOptions::default().rise_s)]
    rise_s: f64,
    /// Seconds dropped at the end.
    #[arg(long, default_value_t = locomotion::hardware::RecoveryOptions::default().end_margin_s)]
    end_margin_s: f64,
    /// Without contact flags: a foot within this of the lower one is in contact [m].
    #[arg(long, default_value_t = locomotion::hardware::RecoveryOptions::default().contact_height)]
    contact_height: f64,
}

impl RecoveryArgs {
    fn options(&self) -> locomotion::hardware::RecoveryOptions {
        locomotion::hardware::RecoveryOptions {
            rise_s: self.rise_s,
            end_margin_s: self.end_margin_s,
            contact_height: self.contact_height,
        }
    }
}

#[derive(Subcommand)]
enum HardwareCommand {
    /// Recover each traversal's distance by stance-foot kinematic odometry
    /// over its steady-state segment, and its CoT; with the truth columns of
    /// a simulated log, the fraction of the true distance recovered.
    Recover {
        /// Traversal CSV files (the format of `locomotion::hardware`).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The robot they were logged on (g1_29dof, g1_12dof, g1_sagittal or a TOML file).
        #[arg(long)]
        robot: String,
        #[command(flatten)]
        recovery: RecoveryArgs,
        /// Ignore logged contact flags and detect contact from foot height.
        #[arg(long)]
        ignore_contact: bool,
        /// One JSON object per file, one per line.
        #[arg(long)]
        json: bool,
    },
    /// Recover each traversal and store them with a study, all or none
    /// (a malformed file is refused naming its row and column, and nothing
    /// is stored); Table hardware reads them.
    Import {
        /// Traversal CSV files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Study id.
        #[arg(long)]
        study: i64,
        /// The study's condition whose policy walked them.
        #[arg(long)]
        condition: String,
        /// Commanded direction.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(protocol::TRAVERSAL_DIRECTIONS))]
        direction: String,
        /// The robot they were logged on.
        #[arg(long, default_value = "g1_29dof")]
        robot: String,
        #[command(flatten)]
        recovery: RecoveryArgs,
        /// Server URL.
        #[arg(long, default_value = "http://127.0.0.1:8700")]
        server: String,
        /// Submit token (else PDWLAB_TOKEN, else DATA/tokens/submit via --data).
        #[arg(long)]
        token: Option<String>,
        /// The server's data directory, to read the submit token from.
        #[arg(long)]
        data: Option<PathBuf>,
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
    /// Write the robot as the simulator resolves it (welded bodies, actuated
    /// hinges, primitive colliders, the description's contact pairs, the PD
    /// law as position actuators, the default pose as keyframe `home`) as a
    /// MuJoCo model, for measuring rapier against MuJoCo on the same robot.
    Mjcf {
        /// A built-in robot name (g1_29dof, g1_12dof, g1_sagittal) or a TOML file.
        robot: String,
        /// Multiplies every Kp and Kd (`bench sim` stands the G1 at 5).
        #[arg(long, default_value_t = 1.0)]
        gain_scale: f32,
        /// Write here instead of standard output.
        #[arg(long, short)]
        output: Option<PathBuf>,
    },
}

/// Runs `f` on a rayon pool of `threads` threads (candle's matrix products
/// and the simulator batch both use rayon), so the thread count is explicit.
/// The names `--table` accepts, from the server's table registry.
fn table_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(
        server::results::tables::TABLES
            .iter()
            .flat_map(|t| std::iter::once(t.name).chain(t.paper_names.iter().copied())),
    )
}

fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> Result<R> + Send) -> Result<R> {
    if threads == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    // candle sizes its own thread pools once, on first use, from these two
    // variables, else from the core count (without them `--threads 1` still
    // ran candle's element-wise work on every core): RAYON_NUM_THREADS is the
    // split it hands gemm, which runs on the current rayon pool;
    // CANDLE_NUM_THREADS sizes the pool its element-wise kernels run on,
    // which we keep at one thread. That pool takes one caller at a time and
    // its worker spins beside ours: with the update in shards on two threads
    // (`update_shards`) it cost a fifth of the update, and the unsharded
    // update gained nothing from it (`pdwlab bench ppo`, December 2026).
    // Element-wise results do not depend on it.
    let n = threads.to_string();
    // SAFETY: called before any worker thread exists (the tokio runtimes and
    // rayon pools are all started inside `f`), so nothing reads the
    // environment concurrently.
    unsafe {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
        std::env::set_var("RAYON_NUM_THREADS", &n);
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?
        .install(f)
}

/// Keeps freed memory in the process instead of handing it back to the
/// kernel after every tensor. candle allocates each intermediate of a PPO
/// minibatch afresh (a few MB each at laptop scale); with glibc's defaults
/// those pages were unmapped or trimmed on free and faulted in and zeroed
/// again on the next allocation: about a million page faults in 30 laptop
/// updates, and a third of the learner's time (`pdwlab bench train`,
/// December 2026: learn 0.33 → 0.20 s per update, with about 9,000 faults).
/// Numerics do not change: only where the buffers live.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // Blocks up to 32 MB (glibc's largest mmap threshold) come from the
        // heap, and the heap's free top is only given back above 1 GB. One
        // arena: the trainer runs on rayon's threads, whose own arenas are
        // heaps of at most 64 MB, where the paper scale's tensors (25 MB
        // each for the LSTM) do not fit and were mapped and unmapped again
        // (`pdwlab bench ppo --policy lstm`: 3.3 M page faults against
        // 0.17 M, the update 12 % faster). Tensors are few and large, so
        // threads seldom wait on the one arena's lock.
        // SAFETY: mallopt(3) only sets allocator parameters; it is called
        // before any other thread exists.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
            libc::mallopt(libc::M_ARENA_MAX, 1);
        }
    }
}

fn main() -> Result<()> {
    keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        // Colours only on a terminal: a worker's log file (a Slurm task's
        // output, `2> worker.log`) stays plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench { command } => match command {
            BenchCommand::Sim {
                robot,
                envs,
                threads,
                seconds,
                control_steps,
                engine,
                mujoco,
                json,
            } => match mujoco {
                Some(python) => bench::sim_against_mujoco(&robot, seconds, &engine, &python, json),
                None => bench::sim(&robot, envs, threads, seconds, control_steps, &engine, json),
            },
            BenchCommand::Engines {
                run,
                speed,
                episodes,
                threads,
                seed,
                json,
            } => with_threads(threads, || {
                bench::engines(&run, speed, episodes, threads, seed, json)
            }),
            BenchCommand::Learn {
                task,
                policy,
                steps,
                seed,
                threads,
                json,
            } => with_threads(threads, || {
                bench_rl::learn(&task, &policy, steps, seed, json)
            }),
            BenchCommand::Train {
                study,
                condition,
                scale,
                updates,
                seed,
                sets,
                threads,
                json,
            } => with_threads(threads, || {
                bench_rl::train(
                    &study, &condition, &scale, updates, seed, &sets, threads, json,
                )
            }),
            BenchCommand::Ppo {
                policy,
                envs,
                steps,
                obs,
                critic_obs,
                actions,
                threads,
                repeats,
                shards,
                json,
            } => with_threads(threads, || {
                bench_rl::ppo(
                    &policy, envs, steps, obs, critic_obs, actions, repeats, shards, json,
                )
            }),
        },
        Command::Train {
            study,
            condition,
            seed,
            scale,
            out,
            sets,
            threads,
            quiet,
        } => with_threads(threads, || {
            run_cmd::train(
                &study, &condition, seed, &scale, &out, &sets, threads, quiet,
            )
        }),
        Command::ExportPolicy {
            run,
            out,
            record_envs,
            record_steps,
            speed,
            threads,
        } => with_threads(threads, || {
            run_cmd::export_policy(&run, &out, record_envs, record_steps, speed, threads)
        }),
        Command::WalkCurve {
            run,
            episodes,
            seed,
            threads,
            json,
        } => with_threads(threads, || {
            run_cmd::walk_curve(&run, episodes, threads, seed, json)
        }),
        Command::Eval {
            run,
            protocol,
            speed,
            episodes,
            seed,
            threads,
            json,
            trace,
            gait,
            record,
            log_hardware_format,
        } => with_threads(threads, || {
            if let Some(out) = &log_hardware_format {
                if !matches!(protocol, EvalProtocol::FixedSpeed) {
                    anyhow::bail!("--log-hardware-format logs the fixed-speed protocol only");
                }
                hardware_cmd::simulate(&run, out, speed, episodes, threads)?;
            }
            if let EvalProtocol::OmniCheck = protocol {
                return run_cmd::omni_check(&run, episodes, threads, seed, json);
            }
            let protocol = match protocol {
                EvalProtocol::OmniCheck => unreachable!("handled above"),
                EvalProtocol::FixedSpeed => locomotion::run::Protocol::FixedSpeed(speed),
                EvalProtocol::ForwardPhase => locomotion::run::Protocol::ForwardPhase,
                EvalProtocol::OmniRandom => locomotion::run::Protocol::OmniRandom,
                EvalProtocol::PushRecovery => locomotion::run::Protocol::PushRecovery(speed),
            };
            run_cmd::eval(
                &run,
                protocol,
                episodes,
                threads,
                seed,
                json,
                run_cmd::EvalFiles {
                    trace: trace.as_deref(),
                    gait: gait.as_deref(),
                    record: record.as_deref(),
                },
            )
        }),
        Command::Stats { command } => match command {
            StatsCommand::PairedT {
                csv,
                a,
                b,
                alternative,
            } => stats_cmd::paired_t(&csv, &a, &b, &alternative),
            StatsCommand::Bootstrap {
                csv,
                col,
                method,
                resamples,
                confidence,
                seed,
            } => stats_cmd::bootstrap(&csv, &col, &method, resamples, confidence, seed),
            StatsCommand::Factorial { csv } => stats_cmd::factorial(&csv),
            StatsCommand::SpeedMatched { csv, bin_width } => {
                stats_cmd::speed_matched(&csv, bin_width)
            }
        },
        Command::Clips { command } => match command {
            ClipsCommand::Check { clips, robot } => clips_cmd::check(&clips, &robot),
            ClipsCommand::Synth {
                robot,
                speed,
                seconds,
            } => clips_cmd::synth(&robot, speed, seconds),
        },
        Command::Hardware { command } => match command {
            HardwareCommand::Recover {
                files,
                robot,
                recovery,
                ignore_contact,
                json,
            } => hardware_cmd::recover(&files, &robot, recovery.options(), ignore_contact, json),
            HardwareCommand::Import {
                files,
                study,
                condition,
                direction,
                robot,
                recovery,
                server,
                token,
                data,
            } => service_cmd::resolve_token(token, data.as_deref(), service_cmd::TokenKind::Submit)
                .and_then(|token| {
                    hardware_cmd::import(
                        &files,
                        &robot,
                        recovery.options(),
                        study,
                        &condition,
                        &direction,
                        &server,
                        &token,
                    )
                }),
        },
        Command::Robot { command } => match command {
            RobotCommand::Import { file, name, output } => robot_cmd::import(&file, name, output),
            RobotCommand::Show { robot } => robot_cmd::show(&robot),
            RobotCommand::Mjcf {
                robot,
                gain_scale,
                output,
            } => robot_cmd::mjcf(&robot, gain_scale, output),
        },
        Command::Up {
            data,
            workers,
            bind,
            lease_seconds,
            threads,
            submit,
            scale,
            seeds,
            conditions,
            sets,
            exit_when_done,
        } => service_cmd::up(service_cmd::Up {
            data,
            workers,
            bind,
            lease_seconds,
            threads,
            sweep: submit.map(|file| service_cmd::Sweep {
                file,
                scale,
                seeds,
                conditions,
                sets,
            }),
            exit_when_done,
        }),
        Command::Serve {
            data,
            bind,
            lease_seconds,
            max_checkpoint_mb,
            request_timeout_seconds,
        } => service_cmd::serve(
            &data,
            bind,
            lease_seconds,
            max_checkpoint_mb,
            request_timeout_seconds,
        ),
        Command::Worker {
            server,
            token,
            data,
            work,
            threads,
            name,
            exit_when_idle,
            memory_limit_mb,
            in_process,
        } => service_cmd::resolve_token(token, data.as_deref(), service_cmd::TokenKind::Worker)
            .and_then(|token| {
                let attempts = if in_process {
                    None
                } else {
                    Some(worker::attempt::AttemptCommand {
                        program: std::env::current_exe()
                            .context("finding this program, to start each run's process")?,
                        args: vec!["worker-attempt".into()],
                        memory_limit_mb,
                    })
                };
                with_threads(threads, || {
                    service_cmd::worker(worker::WorkerConfig {
                        server,
                        token,
                        work_dir: work,
                        threads,
                        name: name.unwrap_or_else(worker::default_name),
                        poll: std::time::Duration::from_millis(500),
                        exit_when_idle,
                        attempts,
                        recorder: RECORDER,
                    })
                })
            }),
        Command::WorkerAttempt { file } => service_cmd::worker_attempt(&file),
        Command::Submit {
            file,
            scale,
            seeds,
            conditions,
            sets,
            server,
            token,
            data,
            wait,
            json,
        } => service_cmd::resolve_token(token, data.as_deref(), service_cmd::TokenKind::Submit)
            .and_then(|token| {
                service_cmd::submit(
                    &server,
                    &token,
                    &service_cmd::Sweep {
                        file,
                        scale,
                        seeds,
                        conditions,
                        sets,
                    },
                    wait,
                    json,
                )
            }),
        Command::Export {
            study,
            table,
            format,
            server,
        } => service_cmd::export(&server, study, &table, &format),
        Command::Slurm {
            study,
            array,
            server,
            threads,
            time,
            token_file,
            pdwlab,
            signal_seconds,
        } => service_cmd::slurm(&service_cmd::Slurm {
            server,
            study,
            array,
            threads,
            time,
            token_file,
            pdwlab,
            signal_seconds,
        }),
    };
    // `pdwlab clips synth | head`: the reader has what it wanted and closed
    // the pipe. That ends the output, as it ends a C tool's, and is no error.
    if let Err(e) = &result
        && is_broken_pipe(e)
    {
        return Ok(());
    }
    result.context("pdwlab failed")
}

/// Whether writing to stdout failed because its reader went away.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        let io = cause.downcast_ref::<std::io::Error>().or_else(|| {
            // csv wraps the io::Error in its own.
            cause
                .downcast_ref::<csv::Error>()
                .and_then(|c| match c.kind() {
                    csv::ErrorKind::Io(io) => Some(io),
                    _ => None,
                })
        });
        io.is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
