//! Traversals logged on the robot, and the distance they covered recovered
//! from onboard sensing alone (Sec. IV-E: the G1 has no ground truth, so
//! the travelled distance is recovered by replaying the logged joint angles
//! and IMU through the robot's forward kinematics).
//!
//! **The log format** is one CSV file per traversal, with a header row and
//! one row per control step: plain text that every robot-side logger
//! (a Unitree SDK script, a ROS bag exported with pandas) writes without a
//! library, that a spreadsheet opens, and whose header names every column,
//! so a missing or misnamed signal is refused by name. Columns, in any
//! order (units SI, angles in radians):
//!
//! | column | meaning |
//! |---|---|
//! | `t` | time [s], strictly increasing |
//! | `cmd_vx`, `cmd_vy`, `cmd_wz` | commanded velocity (base frame, yaw rate) |
//! | `q.JOINT`, `dq.JOINT`, `tau.JOINT` | per actuated joint of the robot description: angle, velocity, torque [N m] (from motor current × torque constant if the drive reports no torque) |
//! | `quat_w`, `quat_x`, `quat_y`, `quat_z` | IMU (base) orientation, world ← base |
//! | `gyro_x`, `gyro_y`, `gyro_z` | base angular velocity, base frame [rad/s] |
//! | `acc_x`, `acc_y`, `acc_z` | accelerometer (specific force), base frame [m/s²] |
//! | `contact_left`, `contact_right` | optional: foot contact, 0 or 1 |
//! | `true_x`, `true_y` | optional: the base's true position [m] (simulated logs only, for validation) |
//!
//! **Distance recovery** is stance-foot kinematic odometry: each step, the
//! points of each sole (its colliders' lowest points) relative to the base
//! come from forward kinematics of the logged joint angles, rotated into a
//! world-aligned frame by the IMU orientation; the lowest point of a foot
//! in contact is its pivot (heel, toe, or the flat sole) and stays put on
//! the ground, so the base moves by minus that point's displacement (in
//! double support, that of the foot that touched down last: the other is
//! rolling off; the last step's motion is carried through a flight). The contact comes from the log's flags, or, without
//! them, from sole height: the lower foot, and the other too when within
//! `contact_height` of it.
//! The distance is the length of the recovered horizontal path over the
//! steady-state segment (the start's rise and an end margin dropped), the
//! same quantity as simulation's `distance` (the path travelled); CoT and
//! CoT⁺ then follow from the logged τ q̇ as in simulation (Sec. IV-D).

use std::io::Write;
use std::path::Path;

use sim::math::{V3, quat_to_matrix};
use sim::model::Model;

use crate::error::{LocoError, Result};
use crate::task::{COT_MASS, G};

/// Columns every traversal has besides the per-joint ones.
const FIXED: [&str; 14] = [
    "t", "cmd_vx", "cmd_vy", "cmd_wz", "quat_w", "quat_x", "quat_y", "quat_z", "gyro_x", "gyro_y",
    "gyro_z", "acc_x", "acc_y", "acc_z",
];

/// One logged traversal, one entry per control step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Traversal {
    /// Time [s].
    pub t: Vec<f64>,
    /// Commanded (v_x, v_y, ω_z).
    pub cmd: Vec<[f64; 3]>,
    /// Joint angles, velocities and torques, in the robot's actuator order.
    pub q: Vec<Vec<f64>>,
    /// Joint velocities.
    pub dq: Vec<Vec<f64>>,
    /// Joint torques.
    pub tau: Vec<Vec<f64>>,
    /// IMU orientation (x, y, z, w), world ← base.
    pub quat: Vec<[f64; 4]>,
    /// Base angular velocity, base frame.
    pub gyro: Vec<V3>,
    /// Specific force, base frame.
    pub acc: Vec<V3>,
    /// Foot contact (left, right), when logged.
    pub contact: Option<Vec<[bool; 2]>>,
    /// The base's true horizontal position, when known (simulation).
    pub truth: Option<Vec<[f64; 2]>>,
}

fn bad(file: &Path, row: Option<usize>, column: &str, problem: String) -> LocoError {
    LocoError::Spec {
        at: match row {
            // Row 1 is the header: data rows count from 2, as a spreadsheet shows them.
            Some(r) => format!("{}: row {}", file.display(), r + 2),
            None => file.display().to_string(),
        },
        key: column.into(),
        problem,
    }
}

/// The joints a log of `model`'s robot must have columns for.
fn joint_names(model: &Model) -> Vec<&str> {
    model.actuators.iter().map(|a| a.name.as_str()).collect()
}

/// Reads one traversal of the robot of `model` from the CSV file `path`,
/// refusing a missing column, a column for a joint the robot does not
/// have, a cell that is not a finite number, a contact flag other than 0
/// or 1, and time that does not increase, each with the file, the row and
/// the column.
pub fn read_csv(path: &Path, model: &Model) -> Result<Traversal> {
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| bad(path, None, "file", e.to_string()))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| bad(path, None, "header", e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| col(name).ok_or_else(|| bad(path, None, name, "missing column".into()));
    let joints = joint_names(model);
    for h in &header {
        if let Some((kind, joint)) = h.split_once('.')
            && matches!(kind, "q" | "dq" | "tau")
            && !joints.contains(&joint)
        {
            return Err(bad(
                path,
                None,
                h,
                format!(
                    "{} has no actuated joint `{joint}` (it has {}: {})",
                    model.name,
                    joints.len(),
                    joints.join(", ")
                ),
            ));
        }
    }
    let fixed: Vec<usize> = FIXED.iter().map(|c| need(c)).collect::<Result<_>>()?;
    let per_joint = |kind: &str| -> Result<Vec<usize>> {
        joints
            .iter()
            .map(|j| need(&format!("{kind}.{j}")))
            .collect()
    };
    let (qc, dqc, tauc) = (per_joint("q")?, per_joint("dq")?, per_joint("tau")?);
    let contact_cols = match (col("contact_left"), col("contact_right")) {
        (Some(l), Some(r)) => Some([l, r]),
        (None, None) => None,
        (Some(_), None) => {
            return Err(bad(
                path,
                None,
                "contact_right",
                "missing column (contact_left is there)".into(),
            ));
        }
        (None, Some(_)) => {
            return Err(bad(
                path,
                None,
                "contact_left",
                "missing column (contact_right is there)".into(),
            ));
        }
    };
    let truth_cols = match (col("true_x"), col("true_y")) {
        (Some(x), Some(y)) => Some([x, y]),
        _ => None,
    };
    let mut tr = Traversal {
        contact: contact_cols.map(|_| Vec::new()),
        truth: truth_cols.map(|_| Vec::new()),
        ..Traversal::default()
    };
    for (row, record) in reader.records().enumerate() {
        let record = record.map_err(|e| bad(path, Some(row), "row", e.to_string()))?;
        let num = |c: usize| -> Result<f64> {
            let cell = record.get(c).unwrap_or("");
            cell.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        path,
                        Some(row),
                        &header[c],
                        format!("`{cell}` is not a finite number"),
                    )
                })
        };
        let f: Vec<f64> = fixed.iter().map(|c| num(*c)).collect::<Result<_>>()?;
        if let Some(&last) = tr.t.last()
            && f[0] <= last
        {
            return Err(bad(
                path,
                Some(row),
                "t",
                format!("time goes from {last} to {}: it must increase", f[0]),
            ));
        }
        tr.t.push(f[0]);
        tr.cmd.push([f[1], f[2], f[3]]);
        // The log's (w, x, y, z) as the simulator's (x, y, z, w).
        tr.quat.push([f[5], f[6], f[7], f[4]]);
        tr.gyro.push([f[8], f[9], f[10]]);
        tr.acc.push([f[11], f[12], f[13]]);
        tr.q.push(qc.iter().map(|c| num(*c)).collect::<Result<_>>()?);
        tr.dq
            .push(dqc.iter().map(|c| num(*c)).collect::<Result<_>>()?);
        tr.tau
            .push(tauc.iter().map(|c| num(*c)).collect::<Result<_>>()?);
        if let (Some(cols), Some(out)) = (contact_cols, tr.contact.as_mut()) {
            let mut flags = [false; 2];
            for (k, c) in cols.iter().enumerate() {
                flags[k] = match num(*c)? {
                    0.0 => false,
                    1.0 => true,
                    v => {
                        return Err(bad(
                            path,
                            Some(row),
                            &header[*c],
                            format!("{v}: a contact flag is 0 or 1"),
                        ));
                    }
                };
            }
            out.push(flags);
        }
        if let (Some([x, y]), Some(out)) = (truth_cols, tr.truth.as_mut()) {
            out.push([num(x)?, num(y)?]);
        }
    }
    if tr.t.len() < 2 {
        return Err(bad(
            path,
            None,
            "rows",
            format!("{} rows: a traversal needs at least two", tr.t.len()),
        ));
    }
    Ok(tr)
}

/// Writes `tr` in the log format (the header first; contact and truth
/// columns when `tr` has them).
pub fn write_csv(w: &mut dyn Write, tr: &Traversal, model: &Model) -> std::io::Result<()> {
    let joints = joint_names(model);
    let mut header: Vec<String> = FIXED.iter().map(|s| s.to_string()).collect();
    for kind in ["q", "dq", "tau"] {
        header.extend(joints.iter().map(|j| format!("{kind}.{j}")));
    }
    if tr.contact.is_some() {
        header.extend(["contact_left".into(), "contact_right".into()]);
    }
    if tr.truth.is_some() {
        header.extend(["true_x".into(), "true_y".into()]);
    }
    writeln!(w, "{}", header.join(","))?;
    for i in 0..tr.t.len() {
        let [x, y, z, qw] = tr.quat[i];
        let mut cells: Vec<String> = [
            tr.t[i],
            tr.cmd[i][0],
            tr.cmd[i][1],
            tr.cmd[i][2],
            qw,
            x,
            y,
            z,
        ]
        .iter()
        .chain(&tr.gyro[i])
        .chain(&tr.acc[i])
        .chain(&tr.q[i])
        .chain(&tr.dq[i])
        .chain(&tr.tau[i])
        .map(|v| format!("{v}"))
        .collect();
        if let Some(c) = &tr.contact {
            cells.extend(
                c[i].iter()
                    .map(|f| if *f { "1".into() } else { "0".into() }),
            );
        }
        if let Some(p) = &tr.truth {
            cells.extend(p[i].iter().map(|v| format!("{v}")));
        }
        writeln!(w, "{}", cells.join(","))?;
    }
    Ok(())
}

/// Settings of the recovery.
#[derive(Clone, Copy, Debug)]
pub struct RecoveryOptions {
    /// Dropped at the start: the rise to steady walking [s].
    pub rise_s: f64,
    /// Dropped at the end [s].
    pub end_margin_s: f64,
    /// Without contact flags, a foot within this of the lower one is in
    /// contact too [m].
    pub contact_height: f64,
}

impl Default for RecoveryOptions {
    fn default() -> Self {
        RecoveryOptions {
            rise_s: 2.0,
            end_margin_s: 1.0,
            contact_height: 0.02,
        }
    }
}

/// What the recovery found over the steady-state segment (stored with a
/// study when a traversal is imported; every field is required on reading).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Recovery {
    /// Control steps in the segment.
    pub steps: usize,
    /// Its duration [s].
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub seconds: f64,
    /// Recovered distance: the length of the base's horizontal path [m].
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub distance: f64,
    /// The true path length over the same segment, when the log has it [m].
    pub true_distance: Option<f64>,
    /// distance / true_distance.
    pub recovered_fraction: Option<f64>,
    /// Whether contact came from the log's flags (else from foot height).
    pub logged_contact: bool,
    /// Positive and negative joint work, Σ [τ q̇]₊ Δt and Σ [τ q̇]₋ Δt [J].
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub work_pos: f64,
    /// Negative work [J].
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub work_neg: f64,
    /// (W⁺ + W⁻) / (m g d), None under the 0.5 m rule (Sec. IV-D).
    pub cot: Option<f64>,
    /// W⁺ / (m g d).
    pub cot_pos: Option<f64>,
    /// Mean realised speed, distance / seconds [m/s].
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub speed: f64,
}

fn sub2(a: V3, b: V3) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// The points of each foot that can touch the ground, in the foot body's
/// frame, with the radius to subtract once the foot is oriented: its
/// colliders' centres (a sphere), ends (a capsule) or corners (a box), or
/// the body origin when it has none.
fn sole_points(model: &Model, foot: usize) -> Vec<(V3, f64)> {
    use sim::robot::Shape;
    let mut out = Vec::new();
    for (_, shape) in &model.bodies[foot].colliders {
        match shape {
            Shape::Sphere { pos, radius } => out.push((*pos, *radius)),
            Shape::Capsule { from, to, radius } => {
                out.push((*from, *radius));
                out.push((*to, *radius));
            }
            Shape::Box {
                pos,
                rpy,
                half_extents: h,
            } => {
                let r = sim::math::rpy_to_matrix(*rpy);
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        for sz in [-1.0, 1.0] {
                            let c = [sx * h[0], sy * h[1], sz * h[2]];
                            let p = [0, 1, 2]
                                .map(|i| pos[i] + r[i][0] * c[0] + r[i][1] * c[1] + r[i][2] * c[2]);
                            out.push((p, 0.0));
                        }
                    }
                }
            }
        }
    }
    if out.is_empty() {
        out.push(([0.0; 3], 0.0));
    }
    out
}

/// The sole points of both feet relative to the base, world-aligned, at
/// step `i` (each point's height already less its radius).
fn feet_at(
    tr: &Traversal,
    model: &Model,
    soles: &[Vec<(V3, f64)>; 2],
    i: usize,
) -> Result<[Vec<V3>; 2]> {
    let frames = model.body_frames(&tr.q[i])?;
    let r = quat_to_matrix(tr.quat[i]);
    let rotate =
        |p: V3| -> V3 { [0, 1, 2].map(|k| r[k][0] * p[0] + r[k][1] * p[1] + r[k][2] * p[2]) };
    let foot = |f: usize| -> Vec<V3> {
        soles[f]
            .iter()
            .map(|(p, radius)| {
                let w = rotate(frames[model.feet[f]].point(*p));
                [w[0], w[1], w[2] - radius]
            })
            .collect()
    };
    Ok([foot(0), foot(1)])
}

/// The index of the lowest of `points`.
fn lowest(points: &[V3]) -> usize {
    (0..points.len())
        .min_by(|a, b| points[*a][2].total_cmp(&points[*b][2]))
        .unwrap_or(0)
}

/// Recovers the distance of `tr` (see the module's documentation) and its
/// CoT over the steady-state segment.
pub fn recover(tr: &Traversal, model: &Model, opts: &RecoveryOptions) -> Result<Recovery> {
    if model.feet.len() != 2 {
        return Err(LocoError::Unsupported(format!(
            "robot {}: the recovery needs two feet, it has {}",
            model.name,
            model.feet.len()
        )));
    }
    let n = tr.t.len();
    let lengths = [
        tr.cmd.len(),
        tr.q.len(),
        tr.dq.len(),
        tr.tau.len(),
        tr.quat.len(),
    ];
    if n < 2 || lengths.iter().any(|l| *l != n) {
        return Err(LocoError::Unsupported(format!(
            "a traversal needs at least two steps and every signal at each: {n} times, \
             {lengths:?} commands, angles, velocities, torques, orientations"
        )));
    }
    let (t0, t1) = (tr.t[0] + opts.rise_s, tr.t[n - 1] - opts.end_margin_s);
    let segment: Vec<usize> = (0..tr.t.len())
        .filter(|&i| tr.t[i] >= t0 && tr.t[i] <= t1)
        .collect();
    if segment.len() < 2 {
        return Err(LocoError::Spec {
            at: "recovery".into(),
            key: "rise_s".into(),
            problem: format!(
                "the traversal lasts {:.2} s: nothing is left after the rise ({} s) and the end margin ({} s)",
                tr.t[tr.t.len() - 1] - tr.t[0],
                opts.rise_s,
                opts.end_margin_s
            ),
        });
    }
    let soles = [
        sole_points(model, model.feet[0]),
        sole_points(model, model.feet[1]),
    ];
    let feet: Vec<[Vec<V3>; 2]> = segment
        .iter()
        .map(|&i| feet_at(tr, model, &soles, i))
        .collect::<Result<_>>()?;
    let height = |k: usize, f: usize| feet[k][f][lowest(&feet[k][f])][2];
    let contact_at = |k: usize| -> [bool; 2] {
        if let Some(c) = &tr.contact {
            return c[segment[k]];
        }
        let (l, r) = (height(k, 0), height(k, 1));
        let low = l.min(r);
        [
            l <= low + opts.contact_height,
            r <= low + opts.contact_height,
        ]
    };
    // The commanded planar direction in the world-aligned frame, where the
    // command asks for motion (not for turning on the spot).
    let heading = |i: usize| -> Option<[f64; 2]> {
        let [vx, vy, _] = tr.cmd[i];
        let norm = vx.hypot(vy);
        (norm > 1e-3).then(|| {
            let r = quat_to_matrix(tr.quat[i]);
            let yaw = r[1][0].atan2(r[0][0]);
            let (s, c) = yaw.sin_cos();
            [(c * vx - s * vy) / norm, (s * vx + c * vy) / norm]
        })
    };
    let mut distance = 0.0;
    let mut last = [0.0; 2];
    // When each foot's current contact began (its touchdown).
    let mut touchdown = [0usize; 2];
    for k in 1..segment.len() {
        let (before, after) = (contact_at(k - 1), contact_at(k));
        for f in 0..2 {
            if after[f] && !before[f] {
                touchdown[f] = k;
            }
        }
        // The base moved by minus the motion of the stance foot's pivot (its
        // lowest point: heel, toe, or the flat sole), which stays put. In
        // double support the foot that touched down last carries the body
        // (the other is rolling onto its toe to lift off); through a flight
        // the base keeps its motion.
        let candidates = (0..2).filter(|&f| before[f] && after[f]);
        let stance = match (&tr.contact, heading(segment[k - 1])) {
            // Contact from sole height alone cannot tell a planted foot from
            // one skimming the ground beside it: of the low feet, the one
            // sweeping back fastest against the commanded direction is the
            // one the body moves over.
            (None, Some(dir)) => candidates.min_by(|&a, &b| {
                let back = |f: usize| {
                    let p = lowest(&feet[k - 1][f]);
                    let d = sub2(feet[k][f][p], feet[k - 1][f][p]);
                    d[0] * dir[0] + d[1] * dir[1]
                };
                back(a).total_cmp(&back(b))
            }),
            _ => candidates.max_by_key(|&f| touchdown[f]),
        };
        let step = match stance {
            Some(f) => {
                let p = lowest(&feet[k - 1][f]);
                let d = sub2(feet[k][f][p], feet[k - 1][f][p]);
                [-d[0], -d[1]]
            }
            None => last,
        };
        distance += step[0].hypot(step[1]);
        last = step;
    }
    let true_distance = tr.truth.as_ref().map(|p| {
        segment
            .windows(2)
            .map(|w| (p[w[1]][0] - p[w[0]][0]).hypot(p[w[1]][1] - p[w[0]][1]))
            .sum::<f64>()
    });
    // Joint work from the logged torque and velocity, step by step.
    let (mut work_pos, mut work_neg) = (0.0, 0.0);
    for w in segment.windows(2) {
        let dt = tr.t[w[1]] - tr.t[w[0]];
        for (tau, dq) in tr.tau[w[1]].iter().zip(&tr.dq[w[1]]) {
            let p = tau * dq;
            if p > 0.0 {
                work_pos += p * dt;
            } else {
                work_neg -= p * dt;
            }
        }
    }
    let seconds = tr.t[segment[segment.len() - 1]] - tr.t[segment[0]];
    // Sec. IV-D's CoT and its 0.5 m rule, as for simulated episodes.
    let has_cot = distance >= crate::metrics::MIN_COT_DISTANCE;
    let mgd = COT_MASS * G * distance;
    Ok(Recovery {
        steps: segment.len(),
        seconds,
        distance,
        true_distance,
        recovered_fraction: true_distance.filter(|d| *d > 0.0).map(|d| distance / d),
        logged_contact: tr.contact.is_some(),
        work_pos,
        work_neg,
        cot: has_cot.then(|| (work_pos + work_neg) / mgd),
        cot_pos: has_cot.then(|| work_pos / mgd),
        speed: if seconds > 0.0 {
            distance / seconds
        } else {
            0.0
        },
    })
}

/// Simulated traversals in the log format, for validating the recovery
/// where the distance is known: the first episode of each of `episodes`
/// environments of the run in `dir`, commanded `speed` m/s forward under
/// nominal dynamics (the evaluation's settings), with the simulator's foot
/// contact and the base's true position as the optional columns.
pub fn simulate(dir: &Path, speed: f64, episodes: usize, threads: usize) -> Result<Vec<Traversal>> {
    use crate::run::{Protocol, RunDir};
    use crate::task::LocomotionEnv;
    use rl::VecEnv;
    let rd = RunDir::new(dir);
    let spec = rd.read_spec()?;
    if episodes == 0 {
        return Err(LocoError::Spec {
            at: "simulate".into(),
            key: "episodes".into(),
            problem: "must be at least 1".into(),
        });
    }
    let (mut env, mut policy) = crate::run::evaluation_setup(
        &spec,
        &rd,
        Protocol::FixedSpeed(speed),
        episodes,
        0x4A4D,
        0,
        threads,
        false,
    )?;
    let dt = sim::env::SimConfig::default().control_dt() as f64;
    let mut out: Vec<Traversal> = (0..episodes)
        .map(|_| Traversal {
            contact: Some(Vec::new()),
            truth: Some(Vec::new()),
            ..Traversal::default()
        })
        .collect();
    let mut open = vec![true; episodes];
    let mut velocity: Vec<V3> = vec![[0.0; 3]; episodes];
    let record =
        |tr: &mut Traversal, env: &LocomotionEnv, i: usize, step: usize, v_prev: &mut V3| {
            let f = env.sim().env(i).frame();
            let f64s = |v: &[f32]| v.iter().map(|x| *x as f64).collect::<Vec<_>>();
            let quat = f.base_quat.map(|x| x as f64);
            let v = f.lin_vel_world.map(|x| x as f64);
            // Specific force: the base's acceleration less gravity, base frame.
            let a_world = [
                (v[0] - v_prev[0]) / dt,
                (v[1] - v_prev[1]) / dt,
                (v[2] - v_prev[2]) / dt + G,
            ];
            *v_prev = v;
            let r = quat_to_matrix(quat);
            let acc = [0, 1, 2]
                .map(|k| r[0][k] * a_world[0] + r[1][k] * a_world[1] + r[2][k] * a_world[2]);
            tr.t.push(step as f64 * dt);
            tr.cmd.push(env.command(i));
            tr.q.push(f64s(&f.q));
            tr.dq.push(f64s(&f.qd));
            tr.tau.push(f64s(&f.tau));
            tr.quat.push(quat);
            tr.gyro.push(f.ang_vel_body.map(|x| x as f64));
            tr.acc.push(acc);
            if let Some(c) = tr.contact.as_mut() {
                c.push([f.foot_contact[0], f.foot_contact[1]]);
            }
            if let Some(p) = tr.truth.as_mut() {
                p.push([f.base_pos[0] as f64, f.base_pos[1] as f64]);
            }
        };
    for i in 0..episodes {
        record(&mut out[i], &env, i, 0, &mut velocity[i]);
    }
    let mut obs = env.observe().0;
    let limit = env.episode_steps() as usize + 1;
    for step in 1..=limit {
        let actions = policy.act(&obs)?;
        let o = env.step(&actions)?;
        let ended = o.ended();
        for i in 0..episodes {
            if !open[i] {
                continue;
            }
            if ended[i] {
                // The frame is the next episode's start: the traversal ends here.
                open[i] = false;
            } else {
                record(&mut out[i], &env, i, step, &mut velocity[i]);
            }
        }
        policy.reset_done(&ended)?;
        obs = o.obs;
        if open.iter().all(|o| !o) {
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Model {
        Model::resolve(&sim::Robot::by_name("g1_sagittal").unwrap()).unwrap()
    }

    /// A traversal of `n` steps at 50 Hz standing in the default pose, both
    /// feet flagged in contact, the base at x = 0.
    fn standing(n: usize) -> Traversal {
        let m = model();
        let q: Vec<f64> = m.actuators.iter().map(|a| a.default_q).collect();
        let nj = q.len();
        Traversal {
            t: (0..n).map(|i| i as f64 * 0.02).collect(),
            cmd: vec![[1.0, 0.0, 0.0]; n],
            q: vec![q; n],
            dq: vec![vec![0.0; nj]; n],
            tau: vec![vec![1.0; nj]; n],
            quat: vec![[0.0, 0.0, 0.0, 1.0]; n],
            gyro: vec![[0.0; 3]; n],
            acc: vec![[0.0, 0.0, G]; n],
            contact: Some(vec![[true, true]; n]),
            truth: Some(vec![[0.0, 0.0]; n]),
        }
    }

    fn file(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("pdwlab-hw-{}-{name}.csv", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    fn csv_of(tr: &Traversal) -> String {
        let mut out = Vec::new();
        write_csv(&mut out, tr, &model()).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn a_log_round_trips_through_the_csv_format() {
        let mut tr = standing(5);
        tr.q[2][1] = 0.123456789012;
        tr.quat[3] = [0.1, 0.2, 0.3, (1.0f64 - 0.14).sqrt()];
        tr.contact.as_mut().unwrap()[4] = [false, true];
        let p = file("roundtrip", &csv_of(&tr));
        assert_eq!(read_csv(&p, &model()).unwrap(), tr);
        // Without the optional columns the log still reads.
        tr.contact = None;
        tr.truth = None;
        let p = file("minimal", &csv_of(&tr));
        assert_eq!(read_csv(&p, &model()).unwrap(), tr);
    }

    #[test]
    fn a_malformed_log_is_refused_naming_the_file_row_and_column() {
        let good = csv_of(&standing(4));
        let err = |name: &str, text: String| {
            read_csv(&file(name, &text), &model())
                .unwrap_err()
                .to_string()
        };
        // A missing column.
        let e = err("missing", good.replacen("acc_z", "acc_q", 1));
        assert!(e.contains("acc_z: missing column"), "{e}");
        // A column for a joint the robot does not have.
        let e = err(
            "joint",
            good.replacen("q.left_knee_joint", "q.left_elbow_joint", 1),
        );
        assert!(
            e.contains("q.left_elbow_joint") && e.contains("no actuated joint"),
            "{e}"
        );
        // A cell that is not a number: row 3 of the file, column t.
        let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
        let bad_cell = lines[2].replacen("0.02", "abc", 1);
        let mut l2 = lines.clone();
        l2[2] = bad_cell;
        let e = err("cell", l2.join("\n"));
        assert!(
            e.contains("row 3") && e.contains("t: `abc` is not a finite number"),
            "{e}"
        );
        // Time that goes backwards.
        lines[3] = lines[3].replacen("0.04", "0.01", 1);
        let e = err("time", lines.join("\n"));
        assert!(e.contains("row 4") && e.contains("it must increase"), "{e}");
        // A contact flag that is not 0 or 1.
        let mut tr = standing(3);
        tr.contact = Some(vec![[true, true]; 3]);
        let text = csv_of(&tr);
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let cells: Vec<&str> = lines[1].split(',').collect();
        let n = cells.len();
        let mut cells: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
        cells[n - 4] = "0.5".into();
        lines[1] = cells.join(",");
        let e = err("flag", lines.join("\n"));
        assert!(
            e.contains("contact_left: 0.5: a contact flag is 0 or 1"),
            "{e}"
        );
    }

    /// The G1's leg in the sagittal plane, written out from the robot
    /// description's joint origins rather than through its forward
    /// kinematics, so that the test below checks those too: with hip roll,
    /// hip yaw and ankle roll at zero every axis of the leg is the pitch
    /// axis, and a foot kept flat (hip + knee + ankle pitch = 0) sits at
    /// R(a) W(b) + (0, −0.017558) from the hip-pitch joint, for hip pitch
    /// a and knee b. (x, z) in the pelvis frame; R rotates about +y.
    fn flat_foot(a: f64, b: f64) -> [f64; 2] {
        let rot =
            |t: f64, [x, z]: [f64; 2]| [x * t.cos() + z * t.sin(), -x * t.sin() + z * t.cos()];
        let add = |u: [f64; 2], v: [f64; 2]| [u[0] + v[0], u[1] + v[1]];
        let thigh = add(
            [0.0, -0.030465],
            rot(-0.1749, add([0.025001, -0.12412], [-0.078273, -0.17734])),
        );
        let w = add(thigh, rot(b, [0.0, -0.30001]));
        add(rot(a, w), [0.0, -0.017558])
    }

    #[test]
    fn a_constructed_gait_of_known_stride_is_recovered_exactly() {
        let m = model();
        // Each step, the stance hip sweeps from φ − δ to φ + δ about the
        // angle φ at which its (flat) foot is under the hip, with the knee
        // at b: the foot stays planted while the base moves 2 |W| sin δ, and
        // at the switch both feet are at the same height. The swing leg
        // moves back the other way with its knee bent by up to 0.8 rad.
        let (b, delta, per_step, steps) = (0.3, 0.25f64, 25usize, 24usize);
        let w = {
            let f = flat_foot(0.0, b);
            [f[0], f[1] + 0.017558]
        };
        let phi = (-w[0] / w[1]).atan();
        let stride = 2.0 * w[0].hypot(w[1]) * delta.sin();
        let leg = |stance: bool, s: f64| -> [f64; 3] {
            let (a, knee) = if stance {
                (phi - delta + 2.0 * delta * s, b)
            } else {
                (
                    phi + delta - 2.0 * delta * s,
                    b + 0.8 * (std::f64::consts::PI * s).sin(),
                )
            };
            [a, knee, -a - knee]
        };
        let n = steps * per_step + 1;
        let mut tr = standing(n);
        let mut flags = Vec::new();
        for i in 0..n {
            let (j, s) = (i / per_step, (i % per_step) as f64 / per_step as f64);
            let left_stance = j % 2 == 0;
            let l = leg(left_stance, s);
            let r = leg(!left_stance, s);
            tr.q[i] = vec![l[0], l[1], l[2], r[0], r[1], r[2]];
            // At a switch both feet are down: the one ending its stance
            // and the one touching down.
            let switch = i % per_step == 0 && i > 0;
            flags.push([left_stance || switch, !left_stance || switch]);
        }
        // The true base path, from the closed form alone: while a foot is
        // planted the base moves by minus its motion relative to the hip.
        let mut x = vec![0.0; n];
        for i in 1..n {
            let f = ((i - 1) / per_step) % 2; // the stance leg over (i − 1, i)
            let at = |k: usize| flat_foot(tr.q[k][3 * f], tr.q[k][3 * f + 1])[0];
            x[i] = x[i - 1] - (at(i) - at(i - 1));
        }
        // A base yawed by 0.4 rad walks along its own x axis.
        let yaw = 0.4f64;
        tr.quat = vec![[0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]; n];
        tr.truth = Some(x.iter().map(|x| [x * yaw.cos(), x * yaw.sin()]).collect());
        tr.contact = Some(flags);
        // The swing foot clears the ground through the middle of its swing,
        // so that contact can also be told from height.
        for i in (0..n).filter(|i| i % per_step > 4 && i % per_step < per_step - 4) {
            let stance = (i / per_step) % 2;
            let z = |f: usize| flat_foot(tr.q[i][3 * f], tr.q[i][3 * f + 1])[1];
            assert!(z(1 - stance) - z(stance) > 0.03, "step {i}: no clearance");
        }
        let opts = RecoveryOptions::default(); // 2 s of rise, 1 s of end margin
        let with_flags = recover(&tr, &m, &opts).unwrap();
        // 12 s of steps of `stride` each, every 0.5 s, after the rise and
        // before the margin: 18 strides of 0.296 m.
        let expected = stride * (12.0 - 2.0 - 1.0) / 0.5;
        let truth = with_flags.true_distance.unwrap();
        assert!(
            (truth - expected).abs() < 1e-9 * expected,
            "{truth} {expected}"
        );
        let fraction = with_flags.recovered_fraction.unwrap();
        assert!((fraction - 1.0).abs() < 0.01, "{with_flags:?}");
        // The odometry is exact here: the foot's points all move together.
        assert!((fraction - 1.0).abs() < 1e-9, "{with_flags:?}");
        tr.contact = None;
        let by_height = recover(&tr, &m, &opts).unwrap();
        let fraction = by_height.recovered_fraction.unwrap();
        assert!((fraction - 1.0).abs() < 0.01, "{by_height:?}");
        assert!(!by_height.logged_contact && with_flags.logged_contact);
    }

    #[test]
    fn a_robot_standing_on_both_feet_covers_no_distance_and_a_yawed_imu_changes_nothing() {
        let m = model();
        let opts = RecoveryOptions {
            rise_s: 0.1,
            end_margin_s: 0.1,
            ..RecoveryOptions::default()
        };
        let tr = standing(100);
        let r = recover(&tr, &m, &opts).unwrap();
        assert!(r.distance < 1e-12, "{r:?}");
        assert_eq!(r.cot, None, "under 0.5 m: no CoT");
        assert_eq!(r.true_distance, Some(0.0));
        // Swinging the left hip while the right foot stands: the base moves
        // by minus the right sole's motion, and only its amount counts, so
        // the IMU's heading does not change it.
        let mut swing = standing(100);
        for (i, q) in swing.q.iter_mut().enumerate() {
            q[3] += 0.3 * (i as f64 * 0.1).sin(); // right hip pitch
        }
        swing.contact = Some(vec![[false, true]; 100]);
        let a = recover(&swing, &m, &opts).unwrap();
        assert!(a.distance > 0.05, "{a:?}");
        let yaw = 0.7f64;
        for quat in swing.quat.iter_mut() {
            *quat = [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()];
        }
        let b = recover(&swing, &m, &opts).unwrap();
        assert!((a.distance - b.distance).abs() < 1e-9, "{a:?} {b:?}");
        // Too short for the rise and the end margin: refused, naming them.
        let e = recover(&standing(10), &m, &RecoveryOptions::default()).unwrap_err();
        assert!(e.to_string().contains("rise_s"), "{e}");
    }
}
