//! Velocity commands (Sec. III-A, III-D, IV-C): sampled per environment,
//! dead-zoned, resampled every 10 s and followed through an exponential
//! filter; the forward study's speed range and the omnidirectional sectors
//! and yaw range grow with the curriculum.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::curriculum::{sector_half_width, yaw_range};
use crate::reward::{DEAD_ZONE_V, DEAD_ZONE_W};
use crate::spec::CommandSet;

/// Deployment ranges (Sec. IV-C): v_x* ∈ [−0.8, 2.0] m/s.
pub const VX_RANGE: (f64, f64) = (-0.8, 2.0);
/// v_y* ∈ [−0.8, 0.8] m/s.
pub const VY_RANGE: (f64, f64) = (-0.8, 0.8);
/// ω_z* ∈ [−0.8, 0.8] rad/s (ω_max^final = 0.8).
pub const YAW_MAX: f64 = 0.8;
/// Seconds between resamples (Sec. IV-C).
pub const RESAMPLE_SECONDS: f64 = 10.0;
/// Per-control-step gain α of the exponential filter c ← c + α (c_target − c).
/// The paper names the filter, not its constant; α = 0.1 at 50 Hz is a
/// 0.2 s time constant, so a resampled command is followed within a stride.
pub const SMOOTHING: f64 = 0.1;

/// What the sampler needs to know about the curriculum at this moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandContext {
    /// Command distribution.
    pub set: CommandSet,
    /// Whether the command curriculum is on.
    pub curriculum: bool,
    /// β(k).
    pub beta: f64,
    /// The forward study's current v_x* range.
    pub speed_range: [f64; 2],
}

/// Applies the dead zones: ‖c_v‖ < 0.1 m/s → 0; |ω*| < 0.05 rad/s → 0.
pub fn dead_zone(c: [f64; 3]) -> [f64; 3] {
    let mut c = c;
    if c[0].hypot(c[1]) < DEAD_ZONE_V {
        c[0] = 0.0;
        c[1] = 0.0;
    }
    if c[2].abs() < DEAD_ZONE_W {
        c[2] = 0.0;
    }
    c
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Whether heading ψ lies in one of the two sagittal sectors of half-width w
/// centred on forward (0) and backward (π).
pub fn in_sectors(psi: f64, w: f64) -> bool {
    let back = std::f64::consts::PI - psi.abs();
    psi.abs() <= w || back <= w
}

/// Draws a command target (before the dead zone).
pub fn sample(rng: &mut ChaCha8Rng, ctx: &CommandContext) -> [f64; 3] {
    let c = match ctx.set {
        CommandSet::Forward => [
            uniform(rng, ctx.speed_range[0], ctx.speed_range[1]),
            0.0,
            0.0,
        ],
        CommandSet::Omni => {
            let (w, yaw) = if ctx.curriculum {
                (sector_half_width(ctx.beta), yaw_range(ctx.beta, YAW_MAX))
            } else {
                (std::f64::consts::FRAC_PI_2, YAW_MAX)
            };
            // Uniform over the deployment box, restricted to the sectors by
            // rejection (at least half the box is admissible, so this ends fast).
            let mut v = [0.0, 0.0];
            for _ in 0..64 {
                v = [
                    uniform(rng, VX_RANGE.0, VX_RANGE.1),
                    uniform(rng, VY_RANGE.0, VY_RANGE.1),
                ];
                if in_sectors(v[1].atan2(v[0]), w) {
                    break;
                }
            }
            if !in_sectors(v[1].atan2(v[0]), w) {
                v[1] = 0.0;
            }
            [v[0], v[1], uniform(rng, -yaw, yaw)]
        }
    };
    dead_zone(c)
}

/// Commands slower than this [m/s] are spin or stand, excluded from the
/// directional bins (App. F: |v_cmd| < 0.3 m/s).
pub const MOVING_SPEED: f64 = 0.3;
/// Yaw rate [rad/s] from which a moving command is `walk_turn`. The paper
/// gives the bins' sizes, not this edge: 0.3 of the ±0.8 rad/s range gives
/// its proportion (1183 of 1878 moving episodes).
pub const TURN_RATE: f64 = 0.3;
/// Half-width [deg] of the forward and backward sectors about the x axis;
/// the rest of the moving, non-turning commands are lateral. The paper
/// gives only the bins' sizes (368 / 55 / 272 of 695 per 2000 episodes):
/// over the deployment box, 33° gives 362 / 61 / 278, the closest whole
/// degree (30° gives 342 / 54 / 305, 35° 373 / 66 / 261).
pub const SAGITTAL_SECTOR_DEG: f64 = 33.0;

/// The directional bin of a commanded (v_x*, v_y*, ω_z*) (App. F), None
/// for spin and stand commands, which are excluded.
pub fn direction_bin(c: [f64; 3]) -> Option<&'static str> {
    if c[0].hypot(c[1]) < MOVING_SPEED {
        return None;
    }
    if c[2].abs() >= TURN_RATE {
        return Some("walk_turn");
    }
    let psi = c[1].atan2(c[0]).abs().to_degrees();
    Some(if psi <= SAGITTAL_SECTOR_DEG {
        "forward"
    } else if psi >= 180.0 - SAGITTAL_SECTOR_DEG {
        "backward"
    } else {
        "lateral"
    })
}

/// The directional bins in the paper's order (App. F, Table appf1).
pub const DIRECTION_BINS: [&str; 4] = ["forward", "backward", "lateral", "walk_turn"];

/// One environment's command: the target, what the filter has reached, and
/// when it is next resampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// The sampled command the filter moves toward.
    pub target: [f64; 3],
    /// The command in force (observed and rewarded).
    pub current: [f64; 3],
    /// Episode time of the next resample [s].
    pub next_resample: f64,
}

impl Command {
    /// A fresh episode's command: the filter starts at its target.
    pub fn start(target: [f64; 3]) -> Command {
        Command {
            target,
            current: target,
            next_resample: RESAMPLE_SECONDS,
        }
    }

    /// Whether a resample is due at episode time `t`.
    pub fn resample_due(&self, t: f64) -> bool {
        t + 1e-9 >= self.next_resample
    }

    /// Advances to episode time `t`: when a resample is due, the target
    /// becomes `new_target` (drawn by the caller); then the filter steps.
    pub fn advance(&mut self, t: f64, new_target: Option<[f64; 3]>) {
        if self.resample_due(t) {
            if let Some(c) = new_target {
                self.target = c;
            }
            self.next_resample += RESAMPLE_SECONDS;
        }
        for k in 0..3 {
            self.current[k] += SMOOTHING * (self.target[k] - self.current[k]);
        }
    }
}
