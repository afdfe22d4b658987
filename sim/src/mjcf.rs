//! The resolved robot as a MuJoCo model (MJCF), for measuring rapier
//! against MuJoCo on the same robot (`pdwlab robot mjcf`, `pdwlab bench sim
//! --mujoco`, `tools/mujoco/bench_standing.py`).
//!
//! The file holds what the simulator itself simulates, so that a speed
//! ratio compares engines and not models: the bodies after welding (each
//! with its combined inertial), the actuated hinges with their limits and
//! armature, the same primitive colliders, exactly the contact pairs of the
//! description (every other pair is disabled, as in rapier's collision
//! groups), friction 1, the PD law as MuJoCo's position actuators (Kp
//! explicit, Kd implicit under `implicitfast`, torque clamped at the
//! effort limit), the physics step and gravity of the configuration, and
//! the default pose as the keyframe `home`.

use std::fmt::Write;

use crate::env::{G, SimConfig};
use crate::math::{M3, Transform};
use crate::model::{ActuatorModel, Model};
use crate::robot::{RootMode, Shape};

/// The MJCF document of `model` under `config` (its step and gain scale).
pub fn to_mjcf(model: &Model, config: &SimConfig) -> String {
    let tree = Tree::of(model);
    let mut doc = String::new();
    let w = &mut doc;
    // `write!` into a String cannot fail; the results are ignored below.
    let _ = writeln!(w, "<mujoco model=\"{}\">", esc(&model.name));
    let _ = writeln!(w, "  <compiler angle=\"radian\" autolimits=\"true\"/>");
    let _ = writeln!(
        w,
        "  <option timestep=\"{}\" integrator=\"implicitfast\" gravity=\"0 0 {}\"/>",
        config.physics_dt, -G
    );
    let _ = writeln!(w, "  <worldbody>");
    let _ = writeln!(
        w,
        "    <geom name=\"floor\" type=\"plane\" size=\"0 0 1\" contype=\"0\" conaffinity=\"0\"/>"
    );
    tree.write_body(w, 0, 2);
    let _ = writeln!(w, "  </worldbody>");

    // Exactly the description's pairs: the floor with each floor collider
    // that exists, and the self pairs.
    let collider_names: Vec<&str> = model
        .bodies
        .iter()
        .flat_map(|b| b.colliders.iter().map(|(n, _)| n.as_str()))
        .collect();
    let has = |n: &str| collider_names.contains(&n);
    let _ = writeln!(w, "  <contact>");
    for n in model.floor_colliders.iter().filter(|n| has(n)) {
        let _ = writeln!(
            w,
            "    <pair geom1=\"floor\" geom2=\"{}\" condim=\"3\" friction=\"1 1 0.005 0.0001 0.0001\"/>",
            esc(n)
        );
    }
    for [a, b] in model.self_pairs.iter().filter(|[a, b]| has(a) && has(b)) {
        let _ = writeln!(
            w,
            "    <pair geom1=\"{}\" geom2=\"{}\" condim=\"3\" friction=\"1 1 0.005 0.0001 0.0001\"/>",
            esc(a),
            esc(b)
        );
    }
    let _ = writeln!(w, "  </contact>");

    let gain = config.gain_scale as f64;
    let _ = writeln!(w, "  <actuator>");
    for a in &model.actuators {
        let _ = writeln!(
            w,
            "    <position name=\"{n}\" joint=\"{n}\" kp=\"{}\" kv=\"{}\" forcerange=\"{} {}\"/>",
            a.kp * gain,
            a.kd * gain,
            -a.effort,
            a.effort,
            n = esc(&a.name),
        );
    }
    let _ = writeln!(w, "  </actuator>");

    let mut qpos: Vec<f64> = match model.root {
        RootMode::Free => vec![0.0, 0.0, model.base_height, 1.0, 0.0, 0.0, 0.0],
        RootMode::Sagittal => vec![0.0, 0.0, 0.0],
        RootMode::Fixed => Vec::new(),
    };
    qpos.extend(model.actuators.iter().map(|a| a.default_q));
    let ctrl: Vec<f64> = model.actuators.iter().map(|a| a.default_q).collect();
    let _ = writeln!(w, "  <keyframe>");
    let _ = writeln!(
        w,
        "    <key name=\"home\" qpos=\"{}\" ctrl=\"{}\"/>",
        join(&qpos),
        join(&ctrl)
    );
    let _ = writeln!(w, "  </keyframe>");
    let _ = writeln!(w, "</mujoco>");
    doc
}

/// The body tree of a model: each body's children and the actuated joint
/// that carries it (None for the root).
struct Tree<'a> {
    model: &'a Model,
    children: Vec<Vec<usize>>,
    joint_of: Vec<Option<&'a ActuatorModel>>,
}

impl<'a> Tree<'a> {
    fn of(model: &'a Model) -> Self {
        let n = model.bodies.len();
        let mut children = vec![Vec::new(); n];
        for (i, b) in model.bodies.iter().enumerate() {
            if let Some(p) = b.parent {
                children[p].push(i);
            }
        }
        let mut joint_of = vec![None; n];
        for a in &model.actuators {
            joint_of[a.child_body] = Some(a);
        }
        Tree {
            model,
            children,
            joint_of,
        }
    }

    /// Body `bi` in its parent's frame (the root at the default base
    /// height), its joint, inertial and colliders, then its children.
    fn write_body(&self, w: &mut String, bi: usize, depth: usize) {
        let model = self.model;
        let frame = match self.joint_of[bi] {
            Some(a) => a.frame_in_parent,
            None => Transform {
                pos: [0.0, 0.0, model.base_height],
                ..Transform::IDENTITY
            },
        };
        open_body(w, model, self.joint_of[bi], bi, &frame, depth);
        for &c in &self.children[bi] {
            self.write_body(w, c, depth + 1);
        }
        let _ = writeln!(w, "{}</body>", "  ".repeat(depth));
    }
}

/// Body `bi`'s opening tag at `frame`, its joint `joint`, inertial and
/// colliders (its children and closing tag are [`Tree::write_body`]'s).
fn open_body(
    w: &mut String,
    model: &Model,
    joint: Option<&ActuatorModel>,
    bi: usize,
    frame: &Transform,
    depth: usize,
) {
    let pad = "  ".repeat(depth);
    let b = &model.bodies[bi];
    let _ = writeln!(
        w,
        "{pad}<body name=\"{}\" pos=\"{}\" quat=\"{}\">",
        esc(&b.name),
        join(&frame.pos),
        join(&matrix_to_wxyz(&frame.rot))
    );
    if bi == 0 {
        match model.root {
            RootMode::Free => {
                let _ = writeln!(w, "{pad}  <freejoint name=\"root\"/>");
            }
            // x, z and pitch, as the planar engine and rapier's sagittal
            // constraint allow.
            RootMode::Sagittal => {
                for (name, kind, axis) in [
                    ("root_x", "slide", "1 0 0"),
                    ("root_z", "slide", "0 0 1"),
                    ("root_pitch", "hinge", "0 1 0"),
                ] {
                    let _ = writeln!(
                        w,
                        "{pad}  <joint name=\"{name}\" type=\"{kind}\" axis=\"{axis}\"/>"
                    );
                }
            }
            RootMode::Fixed => {}
        }
    }
    if let Some(a) = joint {
        let _ = writeln!(
            w,
            "{pad}  <joint name=\"{}\" type=\"hinge\" axis=\"{}\" range=\"{} {}\" armature=\"{}\"/>",
            esc(&a.name),
            join(&a.axis),
            a.limits.0,
            a.limits.1,
            a.armature
        );
    }
    let i = &b.inertial;
    let m = &i.inertia;
    let _ = writeln!(
        w,
        "{pad}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{}\"/>",
        join(&i.com),
        i.mass,
        join(&[m[0][0], m[1][1], m[2][2], m[0][1], m[0][2], m[1][2]])
    );
    for (name, shape) in &b.colliders {
        let geom = match shape {
            Shape::Capsule { from, to, radius } => format!(
                "type=\"capsule\" fromto=\"{} {}\" size=\"{radius}\"",
                join(from),
                join(to)
            ),
            Shape::Sphere { pos, radius } => {
                format!("type=\"sphere\" pos=\"{}\" size=\"{radius}\"", join(pos))
            }
            Shape::Box {
                pos,
                rpy,
                half_extents,
            } => format!(
                "type=\"box\" pos=\"{}\" quat=\"{}\" size=\"{}\"",
                join(pos),
                join(&matrix_to_wxyz(&crate::math::rpy_to_matrix(*rpy))),
                join(half_extents)
            ),
        };
        // Massless (the inertial above is the body's) and colliding only
        // through the explicit pairs.
        let _ = writeln!(
            w,
            "{pad}  <geom name=\"{}\" {geom} mass=\"0\" contype=\"0\" conaffinity=\"0\"/>",
            esc(name)
        );
    }
}

fn join(xs: &[f64]) -> String {
    xs.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// XML attribute escaping (names come from a user's description file).
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// The unit quaternion (w, x, y, z: MuJoCo's order) of a rotation matrix
/// (Shepperd's method: the largest of the four candidates is divided by).
fn matrix_to_wxyz(m: &M3) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Robot;

    fn wxyz_to_matrix([w, x, y, z]: [f64; 4]) -> M3 {
        crate::math::quat_to_matrix([x, y, z, w])
    }

    #[test]
    fn quaternions_round_trip_through_the_crates_own_conversion() {
        for rpy in [
            [0.0, 0.0, 0.0],
            [0.3, -0.2, 1.0],
            [3.1, 0.1, -3.0],
            [0.0, 1.5, 0.0],
            [-1.2, 0.4, 2.9],
        ] {
            let m = crate::math::rpy_to_matrix(rpy);
            let back = wxyz_to_matrix(matrix_to_wxyz(&m));
            for r in 0..3 {
                for c in 0..3 {
                    assert!((m[r][c] - back[r][c]).abs() < 1e-12, "{rpy:?}");
                }
            }
        }
    }

    /// Every body, hinge, collider, pair and actuator of the simulated G1
    /// is in the document, its masses sum to the robot's, and the keyframe
    /// holds the free root and the default pose.
    #[test]
    fn the_g1_as_mjcf_holds_what_rapier_simulates() {
        let robot = Robot::by_name("g1_29dof").unwrap();
        let model = Model::resolve(&robot).unwrap();
        let config = SimConfig {
            gain_scale: 5.0,
            ..SimConfig::default()
        };
        let doc = to_mjcf(&model, &config);
        let count = |s: &str| doc.matches(s).count();
        assert_eq!(count("<body "), model.bodies.len());
        assert_eq!(count("type=\"hinge\""), model.actuators.len());
        assert_eq!(count("<position "), model.actuators.len());
        assert_eq!(count("<freejoint"), 1);
        let colliders: usize = model.bodies.iter().map(|b| b.colliders.len()).sum();
        assert_eq!(count("<geom ") - 1, colliders);
        let floor_pairs = doc.matches("<pair geom1=\"floor\"").count();
        assert_eq!(floor_pairs, model.floor_colliders.len());
        assert_eq!(count("<pair ") - floor_pairs, model.self_pairs.len());
        let mass: f64 = doc
            .split("mass=\"")
            .skip(1)
            .map(|s| s.split('"').next().unwrap().parse::<f64>().unwrap())
            .sum();
        assert!((mass - robot.description.total_mass()).abs() < 1e-9);
        let knee = &model.actuators[model
            .actuators
            .iter()
            .position(|a| a.name == "left_knee_joint")
            .unwrap()];
        assert!(doc.contains(&format!("kp=\"{}\"", knee.kp * 5.0)));
        let key = doc
            .split("qpos=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap();
        assert_eq!(key.split(' ').count(), 7 + model.actuators.len());
        assert!(key.starts_with(&format!("0 0 {} 1 0 0 0", model.base_height)));
    }
}
