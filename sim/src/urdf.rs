//! URDF import: a kinematic tree with primitive collision shapes becomes a
//! [`RobotDescription`].
//!
//! Fixed joints are folded away: the child's mass, inertia and colliders are
//! merged into its parent, and the child's own joints re-attached, so the
//! simulator never pays for bodies that cannot move. Mesh collisions (and
//! shapes the format has no primitive for) are skipped and reported by link.

use std::collections::{BTreeMap, HashMap};

use crate::error::SimError;
use crate::math::{Inertial, Transform, V3};
use crate::robot::{
    ColliderSpec, ContactSpec, JointSpec, LinkSpec, PoseSpec, RobotDescription, Shape, pack_inertia,
};

/// What an import did besides converting.
#[derive(Clone, Debug, Default)]
pub struct ImportReport {
    /// `(link, what)` for every collision element that was not converted.
    pub skipped_collisions: Vec<(String, String)>,
    /// `(child, parent)` for every link merged into its parent over a fixed joint.
    pub merged_links: Vec<(String, String)>,
}

struct UrdfLink {
    inertial: Inertial,
    shapes: Vec<Shape>,
}

struct UrdfJoint {
    name: String,
    kind: String,
    parent: String,
    child: String,
    origin: Transform,
    axis: V3,
    limit: (f64, f64, f64, f64),
}

fn attr_f64(node: roxmltree::Node, name: &str, what: &str) -> Result<f64, SimError> {
    let v = node
        .attribute(name)
        .ok_or_else(|| SimError::Urdf(format!("{what}: missing attribute `{name}`")))?;
    v.trim()
        .parse()
        .map_err(|_| SimError::Urdf(format!("{what}: attribute `{name}` is not a number: `{v}`")))
}

fn attr_v3(
    node: Option<roxmltree::Node>,
    name: &str,
    what: &str,
    default: V3,
) -> Result<V3, SimError> {
    let Some(v) = node.and_then(|n| n.attribute(name)) else {
        return Ok(default);
    };
    let parts: Result<Vec<f64>, _> = v.split_whitespace().map(str::parse).collect();
    match parts {
        Ok(p) if p.len() == 3 => Ok([p[0], p[1], p[2]]),
        _ => Err(SimError::Urdf(format!(
            "{what}: `{name}` must be three numbers, got `{v}`"
        ))),
    }
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|c| c.has_tag_name(tag))
}

fn origin_of(node: roxmltree::Node, what: &str) -> Result<Transform, SimError> {
    let o = child(node, "origin");
    Ok(Transform::from_xyz_rpy(
        attr_v3(o, "xyz", what, [0.0; 3])?,
        attr_v3(o, "rpy", what, [0.0; 3])?,
    ))
}

/// Converts URDF text into a description. `name` names the robot.
pub fn import_urdf(text: &str, name: &str) -> Result<(RobotDescription, ImportReport), SimError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| SimError::Urdf(e.to_string()))?;
    let robot = doc.root_element();
    if !robot.has_tag_name("robot") {
        return Err(SimError::Urdf("the root element is not <robot>".into()));
    }
    let mut report = ImportReport::default();
    let mut order = Vec::new();
    let mut links: HashMap<String, UrdfLink> = HashMap::new();
    for l in robot.children().filter(|c| c.has_tag_name("link")) {
        let lname = l
            .attribute("name")
            .ok_or_else(|| SimError::Urdf("a <link> has no name".into()))?
            .to_owned();
        let what = format!("link `{lname}`");
        let inertial = match child(l, "inertial") {
            None => Inertial::ZERO,
            Some(i) => {
                let frame = origin_of(i, &what)?;
                let mass = child(i, "mass")
                    .map(|m| attr_f64(m, "value", &what))
                    .transpose()?
                    .unwrap_or(0.0);
                let t = child(i, "inertia");
                let get = |k: &str| {
                    t.map(|t| attr_f64(t, k, &what))
                        .transpose()
                        .map(|v| v.unwrap_or(0.0))
                };
                let (xx, yy, zz, xy, xz, yz) = (
                    get("ixx")?,
                    get("iyy")?,
                    get("izz")?,
                    get("ixy")?,
                    get("ixz")?,
                    get("iyz")?,
                );
                Inertial {
                    mass,
                    com: [0.0; 3],
                    inertia: [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]],
                }
                .transformed(&frame)
            }
        };
        let mut shapes = Vec::new();
        for c in l.children().filter(|c| c.has_tag_name("collision")) {
            let frame = origin_of(c, &what)?;
            let geom = child(c, "geometry").and_then(|g| g.children().find(|n| n.is_element()));
            let Some(geom) = geom else {
                report
                    .skipped_collisions
                    .push((lname.clone(), "collision without geometry".into()));
                continue;
            };
            let shape = match geom.tag_name().name() {
                "sphere" => Shape::Sphere {
                    pos: [0.0; 3],
                    radius: attr_f64(geom, "radius", &what)?,
                },
                "box" => {
                    let size = attr_v3(Some(geom), "size", &what, [0.0; 3])?;
                    Shape::Box {
                        pos: [0.0; 3],
                        rpy: [0.0; 3],
                        half_extents: [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
                    }
                }
                "capsule" => {
                    // Not standard URDF, but common: a capsule along local z.
                    let (r, len) = (
                        attr_f64(geom, "radius", &what)?,
                        attr_f64(geom, "length", &what)?,
                    );
                    Shape::Capsule {
                        from: [0.0, 0.0, -len / 2.0],
                        to: [0.0, 0.0, len / 2.0],
                        radius: r,
                    }
                }
                "mesh" => {
                    let file = geom.attribute("filename").unwrap_or("?");
                    report
                        .skipped_collisions
                        .push((lname.clone(), format!("mesh {file}")));
                    continue;
                }
                other => {
                    report
                        .skipped_collisions
                        .push((lname.clone(), format!("{other} (no primitive for it)")));
                    continue;
                }
            };
            shapes.push(shape.transformed(&frame));
        }
        order.push(lname.clone());
        links.insert(lname, UrdfLink { inertial, shapes });
    }

    let mut joints = Vec::new();
    for j in robot.children().filter(|c| c.has_tag_name("joint")) {
        let jname = j
            .attribute("name")
            .ok_or_else(|| SimError::Urdf("a <joint> has no name".into()))?
            .to_owned();
        let what = format!("joint `{jname}`");
        let link_attr = |tag: &str| -> Result<String, SimError> {
            child(j, tag)
                .and_then(|n| n.attribute("link"))
                .map(str::to_owned)
                .ok_or_else(|| SimError::Urdf(format!("{what}: missing <{tag} link=..>")))
        };
        let kind = j.attribute("type").unwrap_or("").to_owned();
        let limit = child(j, "limit");
        let lim = |k: &str, d: f64| -> Result<f64, SimError> {
            match limit.and_then(|l| l.attribute(k)) {
                None => Ok(d),
                Some(_) => attr_f64(limit.unwrap_or(j), k, &what),
            }
        };
        let axis = attr_v3(child(j, "axis"), "xyz", &what, [1.0, 0.0, 0.0])?;
        let n = crate::math::norm(axis);
        if n == 0.0 {
            return Err(SimError::Urdf(format!("{what}: zero axis")));
        }
        joints.push(UrdfJoint {
            origin: origin_of(j, &what)?,
            axis: crate::math::scale(axis, 1.0 / n),
            limit: (
                lim("lower", f64::NEG_INFINITY)?,
                lim("upper", f64::INFINITY)?,
                lim("effort", 0.0)?,
                lim("velocity", 0.0)?,
            ),
            parent: link_attr("parent")?,
            child: link_attr("child")?,
            name: jname,
            kind,
        });
    }
    for j in &joints {
        for l in [&j.parent, &j.child] {
            if !links.contains_key(l) {
                return Err(SimError::Urdf(format!(
                    "joint `{}`: unknown link `{l}`",
                    j.name
                )));
            }
        }
        if !matches!(j.kind.as_str(), "revolute" | "continuous" | "fixed") {
            return Err(SimError::Urdf(format!(
                "joint `{}`: type `{}` is not supported (revolute, continuous and fixed are)",
                j.name, j.kind
            )));
        }
    }

    // Fold fixed joints: each link maps to (the link it merges into, the
    // transform from it into that link's frame).
    let parent_joint: HashMap<&str, &UrdfJoint> =
        joints.iter().map(|j| (j.child.as_str(), j)).collect();
    let resolve = |link: &str| -> (String, Transform) {
        let mut cur = link.to_owned();
        let mut t = Transform::IDENTITY;
        while let Some(j) = parent_joint.get(cur.as_str()).filter(|j| j.kind == "fixed") {
            t = j.origin.then(&t);
            cur = j.parent.clone();
        }
        (cur, t)
    };
    let roots: Vec<&String> = order
        .iter()
        .filter(|l| !parent_joint.contains_key(l.as_str()))
        .collect();
    let [root] = roots.as_slice() else {
        return Err(SimError::Urdf(format!(
            "expected one root link, found {roots:?}"
        )));
    };

    let mut merged: BTreeMap<String, (Inertial, Vec<Shape>)> = BTreeMap::new();
    for lname in &order {
        let (target, t) = resolve(lname);
        let l = &links[lname];
        if &target != lname && (l.inertial.mass > 0.0 || !l.shapes.is_empty()) {
            report.merged_links.push((lname.clone(), target.clone()));
        }
        let entry = merged.entry(target).or_insert((Inertial::ZERO, Vec::new()));
        entry.0 = entry.0.combined(&l.inertial.transformed(&t));
        entry.1.extend(l.shapes.iter().map(|s| s.transformed(&t)));
    }

    let kept: Vec<&String> = order.iter().filter(|l| merged.contains_key(*l)).collect();
    let mut desc_links = Vec::new();
    let mut colliders = Vec::new();
    for lname in &kept {
        let (inertial, shapes) = &merged[lname.as_str()];
        desc_links.push(LinkSpec {
            name: (*lname).clone(),
            mass: inertial.mass,
            com: inertial.com,
            inertia: pack_inertia(&inertial.inertia),
        });
        for (i, s) in shapes.iter().enumerate() {
            colliders.push(ColliderSpec {
                name: format!("{lname}_collision_{i}"),
                link: (*lname).clone(),
                shape: s.clone(),
            });
        }
    }
    let desc_joints: Vec<JointSpec> = joints
        .iter()
        .filter(|j| j.kind != "fixed")
        .map(|j| {
            let (parent, t) = resolve(&j.parent);
            let origin = t.then(&j.origin);
            JointSpec {
                name: j.name.clone(),
                parent,
                child: j.child.clone(),
                xyz: origin.pos,
                rpy: crate::math::matrix_to_rpy(&origin.rot),
                axis: j.axis,
                lower: j.limit.0,
                upper: j.limit.1,
                effort: j.limit.2,
                velocity: j.limit.3,
                armature: 0.0,
                kp: 0.0,
                kd: 0.0,
            }
        })
        .collect();
    let floor = colliders.iter().map(|c| c.name.clone()).collect();
    let mut poses = BTreeMap::new();
    poses.insert(
        "home".to_owned(),
        PoseSpec {
            base_height: 1.0,
            joints: BTreeMap::new(),
        },
    );
    let desc = RobotDescription {
        name: name.to_owned(),
        root: (*root).clone(),
        feet: Vec::new(),
        default_pose: "home".to_owned(),
        links: desc_links,
        joints: desc_joints,
        colliders,
        contacts: ContactSpec {
            floor,
            self_pairs: Vec::new(),
        },
        poses,
        variants: BTreeMap::new(),
    };
    desc.validate()?;
    Ok((desc, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_LINKS: &str = r#"<robot name="t">
      <link name="base"><inertial><origin xyz="0 0 0.1"/><mass value="2"/>
        <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
        <collision><geometry><mesh filename="base.stl"/></geometry></collision></link>
      <link name="cap"><inertial><origin xyz="0 0 0"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="arm"><inertial><mass value="0.5"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
        <collision><origin xyz="0 0 -0.1"/><geometry><sphere radius="0.05"/></geometry></collision></link>
      <joint name="weld" type="fixed"><origin xyz="0 0 1"/><parent link="base"/><child link="cap"/></joint>
      <joint name="elbow" type="revolute"><origin xyz="0.5 0 0"/><parent link="cap"/><child link="arm"/>
        <axis xyz="0 2 0"/><limit lower="-1" upper="1" effort="10" velocity="3"/></joint>
    </robot>"#;

    #[test]
    fn fixed_links_merge_and_meshes_are_reported() {
        let (d, report) = import_urdf(TWO_LINKS, "t").unwrap();
        assert_eq!(d.links.len(), 2);
        assert!((d.total_mass() - 3.5).abs() < 1e-12);
        let base = &d.links[0];
        // com of 2 kg at z=0.1 and 1 kg at z=1.0
        assert!((base.com[2] - (0.2 + 1.0) / 3.0).abs() < 1e-12);
        assert_eq!(
            report.skipped_collisions,
            vec![("base".into(), "mesh base.stl".into())]
        );
        assert_eq!(report.merged_links, vec![("cap".into(), "base".into())]);
        let elbow = &d.joints[0];
        assert_eq!(elbow.parent, "base");
        assert_eq!(elbow.xyz, [0.5, 0.0, 1.0]);
        assert_eq!(elbow.axis, [0.0, 1.0, 0.0]);
        assert_eq!(
            (elbow.lower, elbow.upper, elbow.effort, elbow.velocity),
            (-1.0, 1.0, 10.0, 3.0)
        );
        assert_eq!(d.colliders.len(), 1);
    }

    #[test]
    fn unsupported_joint_types_are_named() {
        let text = TWO_LINKS.replace("type=\"revolute\"", "type=\"prismatic\"");
        let err = import_urdf(&text, "t").unwrap_err().to_string();
        assert!(err.contains("elbow") && err.contains("prismatic"), "{err}");
    }
}
