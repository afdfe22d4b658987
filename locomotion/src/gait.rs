//! One evaluation episode's poses, for looking at the gait (the
//! dashboard's stride viewer): the points of the robot in the world at each
//! control step — every body's origin and every link welded into a body
//! (the torso, locked arms), from the simulator's base pose and joint
//! angles by the robot model's forward kinematics — with the foot contacts,
//! the per-joint power τ·q̇, the command and the realised velocity. A body's
//! origin is its joint with the parent, so parent-to-child segments draw the
//! skeleton; a welded link hangs from the nearest point of its body listed
//! before it (a drawing choice: the model keeps welds per body, not as a
//! chain).

use crate::error::{LocoError, Result};
use crate::run::Protocol;
use serde::{Deserialize, Serialize};
use sim::math::{Transform, quat_to_matrix};

/// Largest trace the worker uploads and the server stores [bytes]: a 20 s
/// episode of the 29-DoF G1 is about 1.2 MB.
pub const MAX_TRACE_BYTES: usize = 8 * 1024 * 1024;

/// One recorded episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitTrace {
    /// Robot name.
    pub robot: String,
    /// Evaluation protocol (`fixed_speed`, `forward_phase`, …).
    pub protocol: String,
    /// Its commanded speed [m/s] (0 where it draws commands).
    pub speed: f64,
    /// Control step [s].
    pub dt: f64,
    /// Angle of the gravity field from the vertical [deg] (0 under the
    /// nominal dynamics of every evaluation; the viewer tilts the ground by it).
    pub tilt_deg: f64,
    /// Point names: each body's own link, then the links welded into it.
    pub points: Vec<String>,
    /// Each point's parent point (None for the root).
    pub parents: Vec<Option<usize>>,
    /// The points of the foot bodies' origins (the ankles), left first.
    pub feet: Vec<usize>,
    /// Actuated joint names, in the order of [`GaitFrame::power`].
    pub joints: Vec<String>,
    /// One frame per control step, until the episode ended.
    pub frames: Vec<GaitFrame>,
    /// The episode ended by a fall (else by its time limit).
    pub fell: bool,
}

/// The robot after one control step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitFrame {
    /// Time since the episode began [s].
    pub t: f32,
    /// World position of each point [m], rounded to the millimetre.
    pub pos: Vec<[f32; 3]>,
    /// Per foot: in contact with the floor.
    pub contact: Vec<bool>,
    /// Per joint: mechanical power τ·q̇ [W].
    pub power: Vec<f32>,
    /// Command (v_x*, v_y* [m/s], ω_z* [rad/s]).
    pub command: [f32; 3],
    /// Base velocity in the heading frame (v_x, v_y [m/s]) and yaw rate [rad/s].
    pub velocity: [f32; 3],
}

/// A point of the skeleton: its name, its body and its frame in the body.
type Point = (String, usize, Transform);

/// The points of `model`, every body's own link first and then its welded
/// links farther than 1 cm from it; each point's parent; and each body's
/// first point.
fn skeleton(model: &sim::Model) -> (Vec<Point>, Vec<Option<usize>>, Vec<usize>) {
    let mut points: Vec<Point> = Vec::new();
    let mut parents = Vec::new();
    let mut first = vec![0; model.bodies.len()];
    for (b, body) in model.bodies.iter().enumerate() {
        first[b] = points.len();
        points.push((body.name.clone(), b, Transform::IDENTITY));
        parents.push(body.parent.map(|p| first[p]));
        for (name, frame) in body.links.iter().skip(1) {
            let d = |p: [f64; 3]| {
                let v = [
                    frame.pos[0] - p[0],
                    frame.pos[1] - p[1],
                    frame.pos[2] - p[2],
                ];
                v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            };
            if d([0.0; 3]) < 1e-4 {
                continue;
            }
            // The nearest point of this body so far.
            let nearest = (first[b]..points.len())
                .min_by(|&i, &j| d(points[i].2.pos).total_cmp(&d(points[j].2.pos)))
                .unwrap_or(first[b]);
            points.push((name.clone(), b, *frame));
            parents.push(Some(nearest));
        }
    }
    (points, parents, first)
}

/// Every body's frame in the world after the last step: the simulator's
/// base pose and joint angles through the model's forward kinematics.
pub(crate) fn world_frames(e: &sim::Env) -> std::result::Result<Vec<Transform>, sim::SimError> {
    let f = e.frame();
    let q: Vec<f64> = f.q.iter().map(|&x| x as f64).collect();
    let base = Transform {
        rot: quat_to_matrix(f.base_quat.map(|x| x as f64)),
        pos: f.base_pos.map(|x| x as f64),
    };
    Ok(e.model()
        .body_frames(&q)?
        .iter()
        .map(|b| base.then(b))
        .collect())
}

/// Angle of the gravity field `g` from the vertical [deg] (0 for none).
pub(crate) fn gravity_tilt_deg(g: [f64; 3]) -> f64 {
    let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    if norm > 0.0 {
        (-g[2] / norm).clamp(-1.0, 1.0).acos().to_degrees()
    } else {
        0.0
    }
}

fn round(x: f64, per_unit: f64) -> f32 {
    ((x * per_unit).round() / per_unit) as f32
}

/// Records a [`GaitTrace`] step by step; the skeleton's points are
/// resolved from the model once, when it starts.
pub struct GaitRecorder {
    /// The trace so far.
    pub trace: GaitTrace,
    /// Each point's body and its frame in that body.
    points: Vec<(usize, Transform)>,
}

impl GaitRecorder {
    /// An empty trace of environment `env` of `task` under `protocol`.
    pub fn start(
        task: &crate::task::LocomotionEnv,
        env: usize,
        robot: &str,
        protocol: &str,
        speed: f64,
    ) -> GaitRecorder {
        let e = task.sim().env(env);
        let model = e.model();
        let tilt_deg = gravity_tilt_deg(e.gravity());
        let (points, parents, first) = skeleton(model);
        let (names, points) = points
            .into_iter()
            .map(|(name, body, frame)| (name, (body, frame)))
            .unzip();
        GaitRecorder {
            trace: GaitTrace {
                robot: robot.into(),
                protocol: protocol.into(),
                speed,
                dt: e.config().control_dt() as f64,
                tilt_deg,
                points: names,
                parents,
                feet: model.feet.iter().map(|&b| first[b]).collect(),
                joints: model.actuators.iter().map(|a| a.name.clone()).collect(),
                frames: Vec::new(),
                fell: false,
            },
            points,
        }
    }

    /// Appends environment `env`'s state after a control step.
    pub fn record(&mut self, task: &crate::task::LocomotionEnv, env: usize) -> Result<()> {
        let e = task.sim().env(env);
        let f = e.frame();
        let bodies =
            world_frames(e).map_err(|err| LocoError::Unsupported(format!("gait trace: {err}")))?;
        let pos = self
            .points
            .iter()
            .map(|(b, link)| bodies[*b].then(link).pos.map(|x| round(x, 1000.0)))
            .collect();
        let cmd = task.command(env);
        let trace = &mut self.trace;
        trace.frames.push(GaitFrame {
            t: round(trace.frames.len() as f64 * trace.dt + trace.dt, 1e4),
            pos,
            contact: f.foot_contact.clone(),
            power: f
                .tau
                .iter()
                .zip(&f.qd)
                .map(|(t, v)| round((t * v) as f64, 100.0))
                .collect(),
            command: cmd.map(|x| round(x, 1000.0)),
            velocity: [
                round(f.lin_vel_yaw[0] as f64, 1000.0),
                round(f.lin_vel_yaw[1] as f64, 1000.0),
                round(f.ang_vel_yaw[2] as f64, 1000.0),
            ],
        });
        Ok(())
    }
}

impl GaitTrace {
    /// Checks a trace read from elsewhere (an upload): every frame holds a
    /// position per body, a contact per foot and a power per joint, every
    /// parent and foot names a point, the protocol is one of
    /// [`Protocol::NAMES`], and every number is finite.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let n = self.points.len();
        if self.parents.len() != n {
            return Err(format!("parents: {} for {n} points", self.parents.len()));
        }
        if let Some(p) = self.parents.iter().flatten().find(|&&p| p >= n) {
            return Err(format!("parents: point {p} does not exist"));
        }
        if let Some(f) = self.feet.iter().find(|&&f| f >= n) {
            return Err(format!("feet: point {f} does not exist"));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err("dt: must be a positive number".into());
        }
        if !Protocol::NAMES.contains(&self.protocol.as_str()) {
            return Err(format!(
                "protocol: `{}` is not an evaluation protocol",
                self.protocol
            ));
        }
        if !self.tilt_deg.is_finite() || !self.speed.is_finite() {
            return Err("tilt_deg, speed: must be numbers".into());
        }
        for (i, fr) in self.frames.iter().enumerate() {
            let bad = |what: &str| Err(format!("frames[{i}].{what}"));
            if fr.pos.len() != n {
                return bad(&format!("pos: {} positions for {n} points", fr.pos.len()));
            }
            if fr.contact.len() != self.feet.len() {
                return bad("contact: one per foot");
            }
            if fr.power.len() != self.joints.len() {
                return bad("power: one per joint");
            }
            let finite = fr.pos.iter().flatten().all(|x| x.is_finite())
                && fr.power.iter().all(|x| x.is_finite())
                && fr.command.iter().chain(&fr.velocity).all(|x| x.is_finite())
                && fr.t.is_finite();
            if !finite {
                return bad("a number is not finite");
            }
        }
        Ok(())
    }
}
