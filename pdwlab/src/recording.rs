//! Evaluation episodes as rerun recordings (`.rrd`, the `rerun` feature):
//! what `pdwlab eval --record` writes and what the worker uploads as a
//! run's artifact under the scale key `rerun_recording`.
//!
//! One recording per episode ([`locomotion::rollout::Rollout`]), on the
//! `sim_time` timeline (seconds since the episode began):
//! - `world/robot/BODY`: the body's pose in the world each control step;
//!   its collision primitives (capsules, spheres, boxes) as static children
//!   `world/robot/BODY/LINK_k`, posed in the body's frame;
//! - `world/contact_force/FOOT`: the net contact force on each foot, an
//!   arrow from the ankle, [`FORCE_SCALE`] metres per newton, orange in
//!   contact and grey in the air; `world/floor` and `world/gravity` (the
//!   field's direction, tilted where the episode was);
//! - scalars: `velocity/command/{v_x,v_y,yaw_rate}`,
//!   `velocity/realised/{…}`, `reward/total`, `reward/terms/TERM` (each
//!   term's weighted contribution), `power/JOINT` (τ·q̇ [W]),
//!   `contact/FOOT` (0/1) and `cot/running` once the base has travelled
//!   0.5 m;
//! - recording properties under `run`: study, condition, seed, checkpoint
//!   update, robot, protocol, commanded speed, gravity tilt, whether the
//!   episode ended in a fall.
//!
//! Every per-step stream is sent as columns (one chunk per entity), not row
//! by row: a 20 s episode is some thousand rows per entity.

use std::sync::Arc;

use anyhow::Result;

use locomotion::rollout::Rollout;
use rerun::external::arrow::array::{
    ArrayRef, BooleanArray, Float64Array, StringArray, UInt64Array,
};
use rerun::{
    AnyValues, Arrows3D, Boxes3D, Capsules3D, Color, Ellipsoids3D, RecordingStream,
    RecordingStreamBuilder, Scalars, TimeColumn, Transform3D, ViewCoordinates,
};
use sim::math::{M3, Transform, V3};
use sim::robot::Shape;

/// Length of a contact-force arrow per newton of force [m/N]: the G1's
/// weight (about 33 kg) draws as a third of a metre.
pub const FORCE_SCALE: f32 = 0.001;

/// The timeline every per-step stream is on.
pub const TIMELINE: &str = "sim_time";

fn rr<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("rerun: {e}")
}

/// The episode as an in-memory `.rrd` file.
pub fn encode(rollout: &Rollout) -> Result<Vec<u8>> {
    let m = &rollout.meta;
    let (rec, storage) = RecordingStreamBuilder::new("pdwlab")
        .recording_name(format!(
            "{} {} seed {} — {} {} m/s",
            m.study, m.condition, m.seed, m.protocol, m.speed
        ))
        .memory()
        .map_err(rr)?;
    log(&rec, rollout)?;
    rec.flush_blocking().map_err(rr)?;
    storage.drain_as_bytes().map_err(rr)
}

/// The worker's recorder (`worker::WorkerConfig::recorder`).
pub fn encode_for_worker(rollout: &Rollout) -> std::result::Result<Vec<u8>, String> {
    encode(rollout).map_err(|e| format!("{e:#}"))
}

/// One-element arrow arrays, for the recording's properties.
fn text(s: &str) -> ArrayRef {
    Arc::new(StringArray::from(vec![s]))
}
fn uint(u: u64) -> ArrayRef {
    Arc::new(UInt64Array::from(vec![u]))
}
fn float(x: f64) -> ArrayRef {
    Arc::new(Float64Array::from(vec![x]))
}
fn flag(b: bool) -> ArrayRef {
    Arc::new(BooleanArray::from(vec![b]))
}

/// A rotation whose z axis is the unit vector `z` (for shapes drawn along
/// z, such as rerun's capsules): rows of the matrix that maps the shape's
/// frame into its parent's.
fn frame_with_z(z: V3) -> M3 {
    // Any axis not parallel to z, made orthogonal to it.
    let helper = if z[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let cross = |a: V3, b: V3| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let unit = |v: V3| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / n)
    };
    let x = unit(cross(helper, z));
    let y = cross(z, x);
    // Columns x, y, z.
    [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]
}

/// Rerun's matrices are column-major; ours are rows.
fn columns(m: &M3) -> [[f32; 3]; 3] {
    std::array::from_fn(|c| std::array::from_fn(|r| m[r][c] as f32))
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// A shape's own frame in its body (rerun draws capsules along +z from
/// the origin, boxes and spheres about it) and the archetype to log there.
enum Primitive {
    Capsule { length: f32, radius: f32 },
    Sphere { radius: f32 },
    Box { half: [f32; 3] },
}

fn primitive(shape: &Shape) -> (Transform, Primitive) {
    match shape {
        Shape::Capsule { from, to, radius } => {
            let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
            let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let rot = if length > 1e-9 {
                frame_with_z(d.map(|x| x / length))
            } else {
                Transform::IDENTITY.rot
            };
            (
                Transform { rot, pos: *from },
                Primitive::Capsule {
                    length: length as f32,
                    radius: *radius as f32,
                },
            )
        }
        Shape::Sphere { pos, radius } => (
            Transform {
                rot: Transform::IDENTITY.rot,
                pos: *pos,
            },
            Primitive::Sphere {
                radius: *radius as f32,
            },
        ),
        Shape::Box {
            pos,
            rpy,
            half_extents,
        } => (
            Transform::from_xyz_rpy(*pos, *rpy),
            Primitive::Box {
                half: f32x3(*half_extents),
            },
        ),
    }
}

fn log(rec: &RecordingStream, r: &Rollout) -> Result<()> {
    let m = &r.meta;
    let mut run = AnyValues::default()
        .with_component_from_data("study", text(&m.study))
        .with_component_from_data("condition", text(&m.condition))
        .with_component_from_data("seed", uint(m.seed))
        .with_component_from_data("robot", text(&m.robot))
        .with_component_from_data("protocol", text(&m.protocol))
        .with_component_from_data("commanded_speed_m_s", float(m.speed))
        .with_component_from_data("gravity_tilt_deg", float(m.tilt_deg))
        .with_component_from_data("control_dt_s", float(m.dt))
        .with_component_from_data("fell", flag(r.fell))
        .with_component_from_data("contact_force_scale_m_per_n", float(FORCE_SCALE as f64));
    if let Some(u) = m.update {
        run = run.with_component_from_data("checkpoint_update", uint(u));
    }
    rec.send_property("run", &run).map_err(rr)?;

    // The static scene: axes, floor, gravity, the bodies' primitives.
    rec.log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())
        .map_err(rr)?;
    rec.log_static(
        "world/floor",
        &Boxes3D::from_centers_and_half_sizes([(10.0, 0.0, -0.005)], [(15.0, 3.0, 0.005)])
            .with_colors([Color::from_rgb(200, 200, 200)]),
    )
    .map_err(rr)?;
    let g = m.gravity;
    let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-9);
    rec.log_static(
        "world/gravity",
        &Arrows3D::from_vectors([f32x3(g.map(|x| x / gn))])
            .with_origins([(0.0, -1.0, 1.5)])
            .with_colors([Color::from_rgb(120, 120, 255)])
            .with_labels(["g"]),
    )
    .map_err(rr)?;
    let body_paths: Vec<String> = r
        .bodies
        .iter()
        .map(|b| format!("world/robot/{}", b.name))
        .collect();
    for (b, path) in r.bodies.iter().zip(&body_paths) {
        for (k, (link, shape)) in b.shapes.iter().enumerate() {
            let p = format!("{path}/{link}_{k}");
            let (frame, prim) = primitive(shape);
            rec.log_static(
                p.as_str(),
                &Transform3D::from_translation_mat3x3(f32x3(frame.pos), columns(&frame.rot)),
            )
            .map_err(rr)?;
            let color = Color::from_rgb(170, 180, 200);
            match prim {
                Primitive::Capsule { length, radius } => rec.log_static(
                    p.as_str(),
                    &Capsules3D::from_lengths_and_radii([length], [radius]).with_colors([color]),
                ),
                Primitive::Sphere { radius } => rec.log_static(
                    p.as_str(),
                    &Ellipsoids3D::from_centers_and_radii([(0.0, 0.0, 0.0)], [radius])
                        .with_colors([color]),
                ),
                Primitive::Box { half } => rec.log_static(
                    p.as_str(),
                    &Boxes3D::from_centers_and_half_sizes([(0.0, 0.0, 0.0)], [half])
                        .with_colors([color]),
                ),
            }
            .map_err(rr)?;
        }
    }

    if r.frames.is_empty() {
        return Ok(());
    }
    let times = || TimeColumn::new_duration_secs(TIMELINE, r.frames.iter().map(|f| f.t));
    // Bodies: one column of world poses each.
    for (b, path) in body_paths.iter().enumerate() {
        let poses = Transform3D::update_fields()
            .with_many_translation(r.frames.iter().map(|f| f32x3(f.bodies[b].pos)))
            .with_many_mat3x3(r.frames.iter().map(|f| columns(&f.bodies[b].rot)));
        rec.send_columns(
            path.as_str(),
            [times()],
            poses.columns_of_unit_batches().map_err(rr)?,
        )
        .map_err(rr)?;
    }
    // Contact forces from the ankles, and contact as 0/1.
    for (k, &foot) in r.feet.iter().enumerate() {
        let name = &r.bodies[foot].name;
        let arrows = Arrows3D::update_fields()
            .with_origins(r.frames.iter().map(|f| f32x3(f.bodies[foot].pos)))
            .with_vectors(
                r.frames
                    .iter()
                    .map(|f| f32x3(f.contact_force[k]).map(|x| x * FORCE_SCALE)),
            )
            .with_colors(r.frames.iter().map(|f| {
                if f.contact[k] {
                    Color::from_rgb(255, 140, 0)
                } else {
                    Color::from_rgb(150, 150, 150)
                }
            }));
        rec.send_columns(
            format!("world/contact_force/{name}"),
            [times()],
            arrows.columns_of_unit_batches().map_err(rr)?,
        )
        .map_err(rr)?;
        scalars(
            rec,
            &format!("contact/{name}"),
            r.frames
                .iter()
                .map(|f| Some(if f.contact[k] { 1.0 } else { 0.0 })),
            r,
        )?;
    }
    for (i, axis) in ["v_x", "v_y", "yaw_rate"].iter().enumerate() {
        scalars(
            rec,
            &format!("velocity/command/{axis}"),
            r.frames.iter().map(|f| Some(f.command[i])),
            r,
        )?;
        scalars(
            rec,
            &format!("velocity/realised/{axis}"),
            r.frames.iter().map(|f| Some(f.velocity[i])),
            r,
        )?;
    }
    scalars(
        rec,
        "reward/total",
        r.frames.iter().map(|f| Some(f.reward)),
        r,
    )?;
    for (i, term) in r.terms.iter().enumerate() {
        scalars(
            rec,
            &format!("reward/terms/{term}"),
            r.frames.iter().map(|f| Some(f.terms[i])),
            r,
        )?;
    }
    for (j, joint) in r.joints.iter().enumerate() {
        scalars(
            rec,
            &format!("power/{joint}"),
            r.frames.iter().map(|f| Some(f.power[j])),
            r,
        )?;
    }
    scalars(rec, "cot/running", r.frames.iter().map(|f| f.cot), r)
}

/// One scalar series: the frames where `values` has a value.
fn scalars(
    rec: &RecordingStream,
    path: &str,
    values: impl Iterator<Item = Option<f64>>,
    r: &Rollout,
) -> Result<()> {
    let (t, v): (Vec<f64>, Vec<f64>) = r
        .frames
        .iter()
        .zip(values)
        .filter_map(|(f, v)| v.map(|v| (f.t, v)))
        .unzip();
    if t.is_empty() {
        return Ok(());
    }
    rec.send_columns(
        path,
        [TimeColumn::new_duration_secs(TIMELINE, t)],
        Scalars::new(v).columns_of_unit_batches().map_err(rr)?,
    )
    .map_err(rr)
}

/// What an `.rrd` file holds, read back with rerun's own decoder.
#[derive(Debug, PartialEq)]
pub struct Contents {
    /// Every entity path logged, static or timed.
    pub entities: std::collections::BTreeSet<String>,
    /// Distinct points of the [`TIMELINE`] timeline.
    pub time_points: usize,
}

/// Reads `bytes` back as an `.rrd` stream (a check of what
/// [`encode`] wrote, and of a file a user hands in).
pub fn contents(bytes: &[u8]) -> Result<Contents> {
    use re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let mut entities = std::collections::BTreeSet::new();
    let mut times = std::collections::BTreeSet::new();
    for msg in DecoderApp::decode_lazy(bytes) {
        match msg.map_err(rr)? {
            LogMsg::SetStoreInfo(_) | LogMsg::BlueprintActivationCommand(_) => {}
            LogMsg::ArrowMsg(_, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).map_err(rr)?;
                entities.insert(chunk.entity_path().to_string());
                for (name, column) in chunk.timelines() {
                    if name.as_str() == TIMELINE {
                        times.extend(column.times_raw().iter().copied());
                    }
                }
            }
        }
    }
    Ok(Contents {
        entities,
        time_points: times.len(),
    })
}
