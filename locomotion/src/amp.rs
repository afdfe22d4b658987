//! The adversarial motion prior on the locomotion task (Sec. III-E, Table
//! impl_amp): reference clips, the motion feature Φ(s), and the prior that
//! scores each control step's transition (Φ(s_t), Φ(s_{t+1})) and mixes
//! the style reward into the task reward. The discriminator itself is
//! [`rl::amp`]'s.
//!
//! Φ(s) (Table impl_amp): projected gravity (3) and root height (1); the
//! root's linear and angular velocity in the yaw frame (3 + 3); joint
//! positions and velocities (n + n, the robot's actuated joints: 29 + 29 on
//! `g1_29dof`, 80 values in all); the positions of the four key bodies
//! (ankles and wrists) in the pelvis frame (12). Policy and reference
//! features go through the same code: the key bodies by the robot model's
//! forward kinematics, the gravity and yaw frame from the root quaternion.
//!
//! Clips are user data (the paper's are 127 retargeted AMASS walking
//! clips; their licences vary, so the project ships none): CSV at a stated
//! frame rate with one row per frame and 7 + J columns, root position (3),
//! root quaternion x, y, z, w (4), then the description's J joint angles in
//! its joint order (the common public G1 format, 36 columns). A header row
//! is allowed. `synthetic_walk` makes a kinematic walking cycle for tests
//! and small scales; it is no substitute for motion capture.

use std::path::Path;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rl::amp::{AmpConfig, AmpStats, Discriminator};
use sim::math::{Transform, quat_to_matrix};
use sim::{Model, Robot, SensorFrame};

use crate::error::{LocoError, Result};
use crate::spec::AmpReward;

/// Key bodies of Φ: both ankles and both wrists (Table impl_amp: 12 values).
pub const KEY_LINKS: [&str; 4] = [
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
];

/// Frame rate of clips [Hz] (the public G1 clip format's).
pub const CLIP_FPS: f64 = 30.0;

/// `amp_clips` value that selects [`synthetic_walk`] instead of files.
pub const SYNTHETIC: &str = "synthetic";

/// The root's pose and velocities (world frame; quaternion x, y, z, w).
struct Root {
    pos: [f64; 3],
    quat: [f64; 4],
    lin_vel: [f64; 3],
    ang_vel: [f64; 3],
}

/// How Φ is computed for one robot model.
#[derive(Clone, Debug)]
pub struct Features {
    model: std::sync::Arc<Model>,
    /// Per key link: its body and its frame in that body.
    keys: Vec<(usize, Transform)>,
}

/// World vector `v` in the yaw frame of rotation `r`.
fn yaw_frame(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    let yaw = r[1][0].atan2(r[0][0]);
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

impl Features {
    /// Φ for `model`; every key link must exist.
    pub fn new(model: std::sync::Arc<Model>) -> Result<Self> {
        let keys = KEY_LINKS
            .iter()
            .map(|name| {
                model.link(name).ok_or_else(|| {
                    LocoError::Unsupported(format!(
                        "condition.amp: the robot has no link `{name}`, a key body of the \
                         motion feature (Table impl_amp)"
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(Features { model, keys })
    }

    /// Size of Φ: 10 + 2n + 12 (80 on g1_29dof).
    pub fn dim(&self) -> usize {
        10 + 2 * self.model.actuators.len() + 3 * KEY_LINKS.len()
    }

    /// Φ from the root's state and the joints'.
    fn phi(&self, root: &Root, q: &[f64], qd: &[f64], out: &mut Vec<f32>) -> Result<()> {
        let r = quat_to_matrix(root.quat);
        // Rᵀ (0, 0, −1): nominal gravity in the root frame.
        out.extend([-r[2][0], -r[2][1], -r[2][2]].map(|v| v as f32));
        out.push(root.pos[2] as f32);
        out.extend(yaw_frame(&r, root.lin_vel).map(|v| v as f32));
        out.extend(yaw_frame(&r, root.ang_vel).map(|v| v as f32));
        out.extend(q.iter().map(|&v| v as f32));
        out.extend(qd.iter().map(|&v| v as f32));
        let frames = self.model.body_frames(q)?;
        for (body, frame) in &self.keys {
            out.extend(frames[*body].then(frame).pos.map(|v| v as f32));
        }
        Ok(())
    }

    /// Φ of a simulated state.
    pub fn of_frame(&self, f: &SensorFrame, out: &mut Vec<f32>) -> Result<()> {
        let d = |v: [f32; 3]| v.map(|x| x as f64);
        let q: Vec<f64> = f.q.iter().map(|&v| v as f64).collect();
        let qd: Vec<f64> = f.qd.iter().map(|&v| v as f64).collect();
        let root = Root {
            pos: d(f.base_pos),
            quat: f.base_quat.map(|x| x as f64),
            lin_vel: d(f.lin_vel_world),
            ang_vel: d(f.ang_vel_world),
        };
        self.phi(&root, &q, &qd, out)
    }
}

/// One reference clip: per frame, root position, quaternion (x, y, z, w)
/// and the description's joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// Where it came from (a file name, or "synthetic").
    pub name: String,
    /// Frames per second.
    pub fps: f64,
    /// Rows of 7 + J values.
    pub frames: Vec<Vec<f64>>,
}

impl Clip {
    /// Reads a clip from CSV (see the module's note on the format).
    pub fn read(path: &Path, joints: usize, fps: f64) -> Result<Clip> {
        let text = std::fs::read_to_string(path).map_err(|e| LocoError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Clip::parse(&path.display().to_string(), &text, joints, fps)
    }

    /// Parses CSV text; errors name the clip, the row and the column.
    pub fn parse(name: &str, text: &str, joints: usize, fps: f64) -> Result<Clip> {
        let width = 7 + joints;
        let bad = |problem: String| LocoError::Spec {
            at: name.to_string(),
            key: "amp_clips".into(),
            problem,
        };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(text.as_bytes());
        let mut frames = Vec::new();
        for (i, record) in reader.records().enumerate() {
            let record = record.map_err(|e| bad(format!("row {}: {e}", i + 1)))?;
            let parsed: std::result::Result<Vec<f64>, (usize, String)> = record
                .iter()
                .enumerate()
                .map(|(c, cell)| {
                    cell.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or((c + 1, cell.to_string()))
                })
                .collect();
            match parsed {
                // A header row of names.
                Err(_) if i == 0 => continue,
                Err((c, cell)) => {
                    return Err(bad(format!(
                        "row {}, column {c}: `{cell}` is not a finite number",
                        i + 1
                    )));
                }
                Ok(row) if row.len() != width => {
                    return Err(bad(format!(
                        "row {}: {} columns, expected {width} (root position 3, quaternion \
                         x y z w 4, {joints} joint angles)",
                        i + 1,
                        row.len()
                    )));
                }
                Ok(row) => frames.push(row),
            }
        }
        if frames.len() < 4 {
            return Err(bad(format!(
                "{} frames; a clip needs at least 4 to give velocities",
                frames.len()
            )));
        }
        Ok(Clip {
            name: name.to_string(),
            fps,
            frames,
        })
    }

    /// Duration [s].
    pub fn seconds(&self) -> f64 {
        (self.frames.len() - 1) as f64 / self.fps
    }
}

/// Reference clips from `source`: a CSV file, a directory of them (sorted
/// by name), or [`SYNTHETIC`].
pub fn load_clips(source: &str, robot: &Robot) -> Result<Vec<Clip>> {
    let joints = robot.description.joints.len();
    if source == SYNTHETIC {
        return Ok(vec![synthetic_walk(robot, 1.0, 4.0)?]);
    }
    if source.is_empty() {
        return Err(LocoError::Spec {
            at: "scale".into(),
            key: "amp_clips".into(),
            problem: format!(
                "an AMP condition needs reference clips: a CSV file or a directory of them \
                 ({CLIP_FPS} fps, 7 + {joints} columns), or `{SYNTHETIC}` for the built-in \
                 kinematic walk (tests and small scales only)"
            ),
        });
    }
    let path = Path::new(source);
    let files: Vec<std::path::PathBuf> = if path.is_dir() {
        let mut v: Vec<_> = std::fs::read_dir(path)
            .map_err(|e| LocoError::Io {
                path: source.into(),
                source: e,
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        v.sort();
        v
    } else {
        vec![path.to_path_buf()]
    };
    if files.is_empty() {
        return Err(LocoError::Spec {
            at: source.into(),
            key: "amp_clips".into(),
            problem: "the directory holds no .csv clip".into(),
        });
    }
    files
        .iter()
        .map(|f| Clip::read(f, joints, CLIP_FPS))
        .collect()
}

/// A kinematic walking cycle at `speed` m/s for `seconds`: the legs swing
/// in antiphase about the default pose (hip pitch ±0.35 rad, knee flexion up
/// to 0.6 rad in swing, ankle pitch following), the arms counter-swing, the
/// root advances at `speed` and bobs 1 cm at twice the stride frequency.
/// A test fixture and a stand-in at small scales, not motion capture.
pub fn synthetic_walk(robot: &Robot, speed: f64, seconds: f64) -> Result<Clip> {
    let d = &robot.description;
    let home = d.pose_angles(&d.default_pose)?;
    let height = d.poses[&d.default_pose].base_height;
    let stride_hz = 0.9 + 0.5 * speed.clamp(0.0, 2.0);
    let frames = (seconds * CLIP_FPS).round() as usize + 1;
    let mut out = Vec::with_capacity(frames);
    for k in 0..frames {
        let t = k as f64 / CLIP_FPS;
        let phase = 2.0 * std::f64::consts::PI * stride_hz * t;
        let mut row = vec![
            speed * t,
            0.0,
            height - 0.01 * (2.0 * phase).cos().abs(),
            0.0,
            0.0,
            0.0,
            1.0,
        ];
        for (j, joint) in d.joints.iter().enumerate() {
            let side = if joint.name.starts_with("left") {
                0.0
            } else {
                std::f64::consts::PI
            };
            let p = phase + side;
            let delta = if joint.name.ends_with("hip_pitch_joint") {
                -0.35 * p.sin()
            } else if joint.name.ends_with("knee_joint") {
                0.6 * (-p.cos()).max(0.0)
            } else if joint.name.ends_with("ankle_pitch_joint") {
                0.2 * p.sin() - 0.15 * (-p.cos()).max(0.0)
            } else if joint.name.ends_with("shoulder_pitch_joint") {
                0.3 * p.sin()
            } else {
                0.0
            };
            row.push(home[j] + delta);
        }
        out.push(row);
    }
    Ok(Clip {
        name: format!("{SYNTHETIC} walk {speed} m/s"),
        fps: CLIP_FPS,
        frames: out,
    })
}

/// The reference set as per-frame features, for sampling transitions.
#[derive(Clone, Debug)]
pub struct Reference {
    /// Per clip: frame rate and per-frame Φ (rows of `dim`).
    clips: Vec<(f64, Vec<f32>)>,
    /// Clip durations, for sampling clips in proportion to their length.
    seconds: Vec<f64>,
    dim: usize,
    dt: f64,
}

impl Reference {
    /// Features of every frame of `clips` for `robot`'s actuated joints;
    /// velocities by central differences (one-sided at the ends).
    /// `dt` is the policy's control step, the spacing of a transition.
    pub fn new(clips: &[Clip], features: &Features, robot: &Robot, dt: f64) -> Result<Self> {
        let names: Vec<&str> = features
            .model
            .actuators
            .iter()
            .map(|a| a.name.as_str())
            .collect();
        let columns: Vec<usize> = names
            .iter()
            .map(|n| {
                robot
                    .description
                    .joint_index(n)
                    .map(|j| 7 + j)
                    .ok_or_else(|| {
                        LocoError::Unsupported(format!("no joint `{n}` in the description"))
                    })
            })
            .collect::<Result<_>>()?;
        let mut out = Vec::new();
        let mut seconds = Vec::new();
        for clip in clips {
            if clip.seconds() <= dt {
                return Err(LocoError::Spec {
                    at: clip.name.clone(),
                    key: "amp_clips".into(),
                    problem: format!("{} s is not longer than one control step", clip.seconds()),
                });
            }
            let n = clip.frames.len();
            let mut rows = Vec::with_capacity(n * features.dim());
            for k in 0..n {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                let h = (b - a) as f64 / clip.fps;
                let (fa, fb, f) = (&clip.frames[a], &clip.frames[b], &clip.frames[k]);
                let root = Root {
                    pos: [f[0], f[1], f[2]],
                    quat: unit([f[3], f[4], f[5], f[6]]),
                    lin_vel: [0, 1, 2].map(|i| (fb[i] - fa[i]) / h),
                    ang_vel: angular_velocity(
                        unit([fa[3], fa[4], fa[5], fa[6]]),
                        unit([fb[3], fb[4], fb[5], fb[6]]),
                        h,
                    ),
                };
                let q: Vec<f64> = columns.iter().map(|&c| f[c]).collect();
                let qd: Vec<f64> = columns.iter().map(|&c| (fb[c] - fa[c]) / h).collect();
                features.phi(&root, &q, &qd, &mut rows)?;
            }
            out.push((clip.fps, rows));
            seconds.push(clip.seconds());
        }
        Ok(Reference {
            clips: out,
            seconds,
            dim: features.dim(),
            dt,
        })
    }

    /// Φ at time `t` of clip `c`, linearly interpolated between frames.
    fn at(&self, c: usize, t: f64, out: &mut Vec<f32>) {
        let (fps, rows) = &self.clips[c];
        let n = rows.len() / self.dim;
        let x = (t * fps).clamp(0.0, (n - 1) as f64);
        let k = (x.floor() as usize).min(n - 2);
        let w = (x - k as f64) as f32;
        let (a, b) = (
            &rows[k * self.dim..(k + 1) * self.dim],
            &rows[(k + 1) * self.dim..(k + 2) * self.dim],
        );
        out.extend(a.iter().zip(b).map(|(a, b)| a + w * (b - a)));
    }

    /// `n` reference transitions (Φ(t), Φ(t + dt)) side by side: a clip in
    /// proportion to its length, a time uniform within it.
    pub fn sample(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
        let total: f64 = self.seconds.iter().map(|s| s - self.dt).sum();
        let mut out = Vec::with_capacity(n * 2 * self.dim);
        for _ in 0..n {
            let mut u = rng.random::<f64>() * total;
            let mut c = 0;
            while c + 1 < self.seconds.len() && u >= self.seconds[c] - self.dt {
                u -= self.seconds[c] - self.dt;
                c += 1;
            }
            let t = u.min(self.seconds[c] - self.dt);
            self.at(c, t, &mut out);
            self.at(c, t + self.dt, &mut out);
        }
        out
    }

    /// Mean and standard deviation of each input of a transition row over
    /// every frame of the reference set.
    pub fn statistics(&self) -> (Vec<f32>, Vec<f32>) {
        let mut sum = vec![0.0f64; self.dim];
        let mut sq = vec![0.0f64; self.dim];
        let mut count = 0usize;
        for (_, rows) in &self.clips {
            for row in rows.chunks_exact(self.dim) {
                for (i, &v) in row.iter().enumerate() {
                    sum[i] += v as f64;
                    sq[i] += (v as f64) * (v as f64);
                }
                count += 1;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / count as f64).collect();
        let std: Vec<f32> = sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| ((s / count as f64 - m * m).max(0.0)).sqrt() as f32)
            .collect();
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        // Both halves of a transition row share the statistics.
        (
            mean.iter().chain(&mean).copied().collect(),
            std.iter().chain(&std).copied().collect(),
        )
    }
}

fn unit(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 {
        q.map(|v| v / n)
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

/// World angular velocity taking orientation `a` to `b` in `h` seconds:
/// the rotation vector of b a⁻¹ over h.
fn angular_velocity(a: [f64; 4], b: [f64; 4], h: f64) -> [f64; 3] {
    let [ax, ay, az, aw] = a;
    let (ix, iy, iz, iw) = (-ax, -ay, -az, aw);
    let [bx, by, bz, bw] = b;
    // b ⊗ a⁻¹ (Hamilton product, x y z w).
    let w = bw * iw - bx * ix - by * iy - bz * iz;
    let x = bw * ix + bx * iw + by * iz - bz * iy;
    let y = bw * iy - bx * iz + by * iw + bz * ix;
    let z = bw * iz + bx * iy - by * ix + bz * iw;
    let (x, y, z, w) = if w < 0.0 {
        (-x, -y, -z, -w)
    } else {
        (x, y, z, w)
    };
    let s = (x * x + y * y + z * z).sqrt();
    if s < 1e-12 {
        return [2.0 * x / h, 2.0 * y / h, 2.0 * z / h];
    }
    let angle = 2.0 * s.atan2(w);
    [x, y, z].map(|v| v / s * angle / h)
}

/// r = w_task r^task + w_style r^AMP s, with s = Δt under
/// [`AmpReward::Dt`] and s = 1 under [`AmpReward::Literal`] (Sec. III-E).
pub fn mix(
    scaling: AmpReward,
    task_weight: f64,
    style_weight: f64,
    task: f64,
    style: f32,
    dt: f64,
) -> f64 {
    let scale = match scaling {
        AmpReward::Dt => dt,
        AmpReward::Literal => 1.0,
    };
    task_weight * task + style_weight * style as f64 * scale
}

/// The motion prior of one batch of environments: Φ of each environment's
/// current state, the discriminator, the reference set, the reward mix,
/// and the transitions of the rollout in progress.
pub struct MotionPrior {
    features: Features,
    reference: Reference,
    discriminator: Discriminator,
    task_weight: f64,
    style_weight: f64,
    scaling: AmpReward,
    /// Φ(s_t) per environment.
    current: Vec<f32>,
    /// Transitions seen since the last discriminator update.
    pending: Vec<f32>,
    /// Σ r^AMP and count since the last [`MotionPrior::take_mean_style`].
    style_sum: f64,
    style_count: u64,
}

impl MotionPrior {
    /// A prior for `envs` environments of `model`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        robot: &Robot,
        model: std::sync::Arc<Model>,
        clips: &[Clip],
        config: AmpConfig,
        task_weight: f64,
        style_weight: f64,
        scaling: AmpReward,
        dt: f64,
        seed: u64,
    ) -> Result<Self> {
        let features = Features::new(model)?;
        let reference = Reference::new(clips, &features, robot, dt)?;
        let discriminator = Discriminator::new(
            config,
            2 * features.dim(),
            seed ^ 0xA3B_0000,
            candle_core::DType::F32,
        )?;
        Ok(MotionPrior {
            features,
            reference,
            discriminator,
            task_weight,
            style_weight,
            scaling,
            current: Vec::new(),
            pending: Vec::new(),
            style_sum: 0.0,
            style_count: 0,
        })
    }

    /// Sets Φ(s) of every environment from its frame (after a reset).
    pub fn observe<'a>(&mut self, frames: impl Iterator<Item = &'a SensorFrame>) -> Result<()> {
        self.current.clear();
        for f in frames {
            self.features.of_frame(f, &mut self.current)?;
        }
        Ok(())
    }

    /// Φ of environment `i` again (after its episode was reset).
    pub fn observe_one(&mut self, i: usize, f: &SensorFrame) -> Result<()> {
        let d = self.features.dim();
        let mut phi = Vec::with_capacity(d);
        self.features.of_frame(f, &mut phi)?;
        self.current[i * d..(i + 1) * d].copy_from_slice(&phi);
        Ok(())
    }

    /// The style rewards of the step just taken, given each environment's
    /// new frame (before any reset): scores (Φ(s_t), Φ(s_{t+1})), keeps the
    /// transitions for the discriminator, and makes Φ(s_{t+1}) current.
    pub fn step<'a>(&mut self, frames: impl Iterator<Item = &'a SensorFrame>) -> Result<Vec<f32>> {
        let d = self.features.dim();
        let mut next = Vec::with_capacity(self.current.len());
        for f in frames {
            self.features.of_frame(f, &mut next)?;
        }
        let n = next.len() / d;
        let mut rows = Vec::with_capacity(2 * next.len());
        for i in 0..n {
            rows.extend_from_slice(&self.current[i * d..(i + 1) * d]);
            rows.extend_from_slice(&next[i * d..(i + 1) * d]);
        }
        let style = self.discriminator.reward(&rows)?;
        self.style_sum += style.iter().map(|&r| r as f64).sum::<f64>();
        self.style_count += style.len() as u64;
        self.pending.extend_from_slice(&rows);
        self.current = next;
        Ok(style)
    }

    /// r = w_task r^task + w_style r^AMP (Sec. III-E: 0.9 and 0.1), with
    /// r^AMP times Δt under [`AmpReward::Dt`] (the task terms are rates
    /// times Δt, tab:impl_basereward) and as printed under
    /// [`AmpReward::Literal`].
    pub fn mix(&self, task: f64, style: f32, dt: f64) -> f64 {
        mix(
            self.scaling,
            self.task_weight,
            self.style_weight,
            task,
            style,
            dt,
        )
    }

    /// After a PPO update: the rollout's transitions into the replay
    /// buffer, then the discriminator's steps.
    pub fn update(&mut self) -> Result<AmpStats> {
        let pending = std::mem::take(&mut self.pending);
        self.discriminator.push_policy(&pending)?;
        let reference = &self.reference;
        Ok(self
            .discriminator
            .update(&mut |rng, n| reference.sample(rng, n))?)
    }

    /// Mean r^AMP since the last call.
    pub fn take_mean_style(&mut self) -> Option<f64> {
        let m = (self.style_count > 0).then(|| self.style_sum / self.style_count as f64);
        self.style_sum = 0.0;
        self.style_count = 0;
        m
    }

    /// The discriminator's state for a checkpoint.
    pub fn state_tensors(&self) -> Result<std::collections::HashMap<String, candle_core::Tensor>> {
        Ok(self.discriminator.state_tensors()?)
    }

    /// Restores the discriminator from a checkpoint's tensors.
    pub fn restore(
        &mut self,
        t: &mut std::collections::HashMap<String, candle_core::Tensor>,
    ) -> Result<()> {
        Ok(self.discriminator.restore(t)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::{Env, Randomization, SimConfig};

    #[test]
    fn features_of_a_clip_frame_match_those_of_the_same_simulated_pose() {
        // Put the simulated G1 in the clip's first pose (root at rest) and
        // compare the static parts of Φ: gravity, height, joint angles, key bodies.
        let robot = Robot::by_name("g1_29dof").unwrap();
        let model = std::sync::Arc::new(Model::resolve(&robot).unwrap());
        let features = Features::new(model.clone()).unwrap();
        assert_eq!(features.dim(), 80, "Table impl_amp: 80 values");
        let mut env = Env::new(
            model.clone(),
            SimConfig::default(),
            Randomization::none(),
            1,
            0,
        )
        .unwrap();
        let targets = model.default_targets();
        let f = env.step(&targets).unwrap().clone();
        let mut sim_phi = Vec::new();
        features.of_frame(&f, &mut sim_phi).unwrap();
        // The same state written as a one-frame clip row, repeated.
        let mut row = vec![
            f.base_pos[0] as f64,
            f.base_pos[1] as f64,
            f.base_pos[2] as f64,
            f.base_quat[0] as f64,
            f.base_quat[1] as f64,
            f.base_quat[2] as f64,
            f.base_quat[3] as f64,
        ];
        let lock = robot.description.pose_angles(robot.lock_pose()).unwrap();
        row.extend(lock);
        for (k, a) in model.actuators.iter().enumerate() {
            row[7 + robot.description.joint_index(&a.name).unwrap()] = f.q[k] as f64;
        }
        let clip = Clip {
            name: "still".into(),
            fps: CLIP_FPS,
            frames: vec![row; 5],
        };
        let reference = Reference::new(&[clip], &features, &robot, 0.02).unwrap();
        let mut ref_phi = Vec::new();
        reference.at(0, 0.05, &mut ref_phi);
        let n = model.actuators.len();
        for i in (0..4).chain(10..10 + n).chain(10 + 2 * n..features.dim()) {
            assert!(
                (sim_phi[i] - ref_phi[i]).abs() < 1e-5,
                "Φ[{i}]: {} vs {}",
                sim_phi[i],
                ref_phi[i]
            );
        }
        // A still clip has zero velocities.
        assert!(
            ref_phi[4..10]
                .iter()
                .chain(&ref_phi[10 + n..10 + 2 * n])
                .all(|v| v.abs() < 1e-9)
        );
    }

    #[test]
    fn clip_velocities_come_from_central_differences() {
        let robot = Robot::by_name("g1_12dof").unwrap();
        let model = std::sync::Arc::new(Model::resolve(&robot).unwrap());
        let features = Features::new(model.clone()).unwrap();
        let clip = synthetic_walk(&robot, 1.0, 2.0).unwrap();
        let reference =
            Reference::new(std::slice::from_ref(&clip), &features, &robot, 0.02).unwrap();
        let mut phi = Vec::new();
        reference.at(0, 10.0 / CLIP_FPS, &mut phi);
        // Upright, walking forward at 1 m/s, no rotation.
        assert!((phi[2] + 1.0).abs() < 1e-6 && phi[0].abs() < 1e-6);
        assert!((phi[4] - 1.0).abs() < 1e-5, "v_x {}", phi[4]);
        assert!(phi[7..10].iter().all(|w| w.abs() < 1e-9));
        // The left hip pitch's velocity is its central difference.
        let hip = robot
            .description
            .joint_index("left_hip_pitch_joint")
            .unwrap();
        let k = model
            .actuators
            .iter()
            .position(|a| a.name == "left_hip_pitch_joint")
            .unwrap();
        let fd = (clip.frames[11][7 + hip] - clip.frames[9][7 + hip]) * CLIP_FPS / 2.0;
        assert!((phi[10 + 12 + k] as f64 - fd).abs() < 1e-5);
        // Samples are transitions of two feature vectors a control step apart.
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        let s = reference.sample(&mut rng, 3);
        assert_eq!(s.len(), 3 * 2 * features.dim());
        let (mean, std) = reference.statistics();
        assert_eq!(mean.len(), 2 * features.dim());
        assert!(
            std[4] < 1e-3 && std[10 + k] > 0.1,
            "{} {}",
            std[4],
            std[10 + k]
        );
        let yaw = angular_velocity(
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, (0.05f64).sin(), (0.05f64).cos()],
            0.1,
        );
        assert!((yaw[2] - 1.0).abs() < 1e-9, "{yaw:?}");
    }

    #[test]
    fn malformed_clips_are_rejected_naming_row_and_column() {
        let ok = "1,2,3,0,0,0,1,0.5\n".repeat(4);
        assert_eq!(Clip::parse("c.csv", &ok, 1, 30.0).unwrap().frames.len(), 4);
        let header = format!("x,y,z,qx,qy,qz,qw,j\n{ok}");
        assert_eq!(
            Clip::parse("c.csv", &header, 1, 30.0).unwrap().frames.len(),
            4
        );
        let bad = format!("{ok}1,2,3,0,0,0,1,oops\n");
        let e = Clip::parse("c.csv", &bad, 1, 30.0).unwrap_err().to_string();
        assert!(
            e.contains("c.csv") && e.contains("row 5, column 8") && e.contains("oops"),
            "{e}"
        );
        let short = format!("{ok}1,2,3\n");
        let e = Clip::parse("c.csv", &short, 1, 30.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("row 5: 3 columns, expected 8"), "{e}");
        let robot = Robot::by_name("g1_12dof").unwrap();
        let e = load_clips("", &robot).unwrap_err().to_string();
        assert!(e.contains("amp_clips"), "{e}");
    }
}

#[cfg(test)]
mod mix_tests {
    use super::*;

    /// On one fixed transition (r^task = 0.02 per step, r^AMP = 0.6,
    /// Δt = 0.02 s): "dt" adds 0.1 · 0.6 · 0.02, "literal" 0.1 · 0.6, so
    /// the style part differs by 1/Δt = 50 and the task part not at all.
    #[test]
    fn amp_reward_scales_the_style_part_by_dt_or_not() {
        let (task, style, dt) = (0.02, 0.6f32, 0.02);
        let d = mix(AmpReward::Dt, 0.9, 0.1, task, style, dt);
        let l = mix(AmpReward::Literal, 0.9, 0.1, task, style, dt);
        let style = style as f64;
        assert!((d - (0.9 * task + 0.1 * style * dt)).abs() < 1e-12, "{d}");
        assert!((l - (0.9 * task + 0.1 * style)).abs() < 1e-12, "{l}");
        let ratio = (l - 0.9 * task) / (d - 0.9 * task);
        assert!((ratio - 1.0 / dt).abs() < 1e-6, "{ratio}");
    }
}
