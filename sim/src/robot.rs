//! The project's robot description format (TOML) and its built-in robots.
//!
//! A description lists links (mass, centre of mass, inertia), revolute
//! joints (origin, axis, limits, effort and velocity limits, armature, PD
//! gains), primitive colliders, which collider pairs may touch, named poses,
//! the foot links, and *variants*: the same robot with some joints locked at
//! a pose and the root constrained, so that `g1_12dof` and `g1_sagittal` are
//! configuration of `g1_29dof`, not copies of it.

use std::collections::{BTreeMap, HashMap, HashSet};

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::math::{Inertial, M3, Transform, V3};

/// The built-in description of the Unitree G1, 29 DoF (rev 1.0).
pub const G1_29DOF_TOML: &str = include_str!("../robots/g1_29dof.toml");

/// Names accepted by [`RobotDescription::builtin`] and [`Robot::by_name`].
pub const BUILTIN_ROBOTS: [&str; 3] = ["g1_29dof", "g1_12dof", "g1_sagittal"];

/// A whole robot description, as written in its TOML file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Name of the robot.
    pub name: String,
    /// The floating base link.
    pub root: String,
    /// Foot links, left first: their vertical contact force drives the
    /// contact flags and the stance detection.
    pub feet: Vec<String>,
    /// The pose that resets and locked joints use unless a variant names another.
    #[serde(default = "default_pose_name")]
    pub default_pose: String,
    /// Rigid links.
    #[serde(rename = "link")]
    pub links: Vec<LinkSpec>,
    /// Revolute joints, in actuator order.
    #[serde(rename = "joint")]
    pub joints: Vec<JointSpec>,
    /// Primitive collision shapes.
    #[serde(rename = "collider", default)]
    pub colliders: Vec<ColliderSpec>,
    /// Which colliders may touch the floor and each other.
    #[serde(default)]
    pub contacts: ContactSpec,
    /// Named poses.
    #[serde(rename = "pose", default)]
    pub poses: BTreeMap<String, PoseSpec>,
    /// Named variants.
    #[serde(rename = "variant", default)]
    pub variants: BTreeMap<String, VariantSpec>,
}

fn default_pose_name() -> String {
    "home".to_owned()
}

/// One rigid link.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkSpec {
    /// Link name.
    pub name: String,
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in the link frame [m].
    pub com: V3,
    /// Inertia about the centre of mass in link axes: [ixx, iyy, izz, ixy, ixz, iyz].
    pub inertia: [f64; 6],
}

impl LinkSpec {
    /// The link's inertial in its own frame.
    pub fn inertial(&self) -> Inertial {
        let [xx, yy, zz, xy, xz, yz] = self.inertia;
        Inertial {
            mass: self.mass,
            com: self.com,
            inertia: [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]],
        }
    }
}

/// Packs a symmetric inertia matrix as [ixx, iyy, izz, ixy, ixz, iyz].
pub fn pack_inertia(m: &M3) -> [f64; 6] {
    [m[0][0], m[1][1], m[2][2], m[0][1], m[0][2], m[1][2]]
}

/// One revolute joint with its actuator.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointSpec {
    /// Joint name.
    pub name: String,
    /// Parent link.
    pub parent: String,
    /// Child link; its frame is the joint frame at q = 0.
    pub child: String,
    /// Joint origin in the parent frame [m].
    pub xyz: V3,
    /// Joint origin rotation (roll, pitch, yaw) [rad].
    pub rpy: V3,
    /// Rotation axis in the child frame (unit length).
    pub axis: V3,
    /// Lower position limit [rad].
    pub lower: f64,
    /// Upper position limit [rad].
    pub upper: f64,
    /// Torque limit of the actuator [N m].
    pub effort: f64,
    /// Velocity limit [rad/s].
    pub velocity: f64,
    /// Reflected rotor inertia [kg m²].
    #[serde(default)]
    pub armature: f64,
    /// Proportional gain [N m / rad].
    #[serde(default)]
    pub kp: f64,
    /// Derivative gain [N m s / rad].
    #[serde(default)]
    pub kd: f64,
}

impl JointSpec {
    /// The joint origin as a transform from the child (at q = 0) to the parent.
    pub fn origin(&self) -> Transform {
        Transform::from_xyz_rpy(self.xyz, self.rpy)
    }
}

/// One primitive collider attached to a link. (Unknown keys are rejected by
/// [`Shape`], which sees every key but `name` and `link`.)
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ColliderSpec {
    /// Collider name (used by the contact lists).
    pub name: String,
    /// Link it is attached to.
    pub link: String,
    /// Its shape, in the link frame.
    #[serde(flatten)]
    pub shape: Shape,
}

/// A primitive shape.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
pub enum Shape {
    /// A capsule between two segment end points.
    Capsule {
        /// First end point [m].
        from: V3,
        /// Second end point [m].
        to: V3,
        /// Radius [m].
        radius: f64,
    },
    /// A sphere.
    Sphere {
        /// Centre [m].
        pos: V3,
        /// Radius [m].
        radius: f64,
    },
    /// A box.
    Box {
        /// Centre [m].
        pos: V3,
        /// Orientation (roll, pitch, yaw) [rad].
        #[serde(default)]
        rpy: V3,
        /// Half extents along the box axes [m].
        half_extents: V3,
    },
}

impl Shape {
    /// The same shape expressed in the parent frame of `t`.
    pub fn transformed(&self, t: &Transform) -> Shape {
        match self {
            Shape::Capsule { from, to, radius } => Shape::Capsule {
                from: t.point(*from),
                to: t.point(*to),
                radius: *radius,
            },
            Shape::Sphere { pos, radius } => Shape::Sphere {
                pos: t.point(*pos),
                radius: *radius,
            },
            Shape::Box {
                pos,
                rpy,
                half_extents,
            } => {
                let r = t.then(&Transform::from_xyz_rpy(*pos, *rpy));
                Shape::Box {
                    pos: r.pos,
                    rpy: crate::math::matrix_to_rpy(&r.rot),
                    half_extents: *half_extents,
                }
            }
        }
    }
}

/// Which colliders may touch.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    /// Colliders that collide with the floor.
    #[serde(default)]
    pub floor: Vec<String>,
    /// Pairs of the robot's own colliders that collide with each other;
    /// every other pair is disabled.
    #[serde(default)]
    pub self_pairs: Vec<[String; 2]>,
}

/// A named pose: base height and joint angles (joints not named are 0).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Height of the root link origin above the floor [m].
    pub base_height: f64,
    /// Joint angles by joint name [rad].
    pub joints: BTreeMap<String, f64>,
}

/// How the root link moves.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RootMode {
    /// Six degrees of freedom.
    #[default]
    Free,
    /// Constrained to the world x–z plane: x, z and pitch only.
    Sagittal,
    /// Welded to the world.
    Fixed,
}

/// A variant: which joints stay actuated, the rest locked at a pose.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    /// One line on what the variant is for.
    #[serde(default)]
    pub description: String,
    /// Joints that stay actuated, in the base robot's order. Every other
    /// joint is locked at `lock_pose` and its child welded to its parent.
    pub active_joints: Vec<String>,
    /// Pose at which locked joints are held (default: the robot's default pose).
    #[serde(default)]
    pub lock_pose: Option<String>,
    /// Root constraint.
    #[serde(default)]
    pub root: RootMode,
    /// Whether the robot's self-collision pairs stay enabled.
    #[serde(default = "yes")]
    pub self_collisions: bool,
}

fn yes() -> bool {
    true
}

impl RobotDescription {
    /// Parses and validates a description from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let desc: RobotDescription =
            toml::from_str(text).map_err(|e| SimError::Parse(e.to_string()))?;
        desc.validate()?;
        Ok(desc)
    }

    /// Serialises the description as TOML.
    pub fn to_toml_string(&self) -> Result<String, SimError> {
        toml::to_string(self).map_err(|e| SimError::Parse(e.to_string()))
    }

    /// The built-in G1 description (every variant is a [`Robot`] of it).
    pub fn g1() -> Self {
        // The embedded file is checked by the test suite; failing here is a
        // build defect, not user input.
        Self::from_toml_str(G1_29DOF_TOML).expect("embedded g1_29dof.toml is valid")
    }

    /// Total mass of all links [kg].
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Joint angles of a named pose, in joint order.
    pub fn pose_angles(&self, pose: &str) -> Result<Vec<f64>, SimError> {
        let p = self
            .poses
            .get(pose)
            .ok_or_else(|| SimError::invalid("pose", format!("no pose named `{pose}`")))?;
        Ok(self
            .joints
            .iter()
            .map(|j| p.joints.get(&j.name).copied().unwrap_or(0.0))
            .collect())
    }

    /// Checks names, tree structure, physical values and cross references.
    pub fn validate(&self) -> Result<(), SimError> {
        let mut links = HashSet::new();
        for l in &self.links {
            if !links.insert(l.name.as_str()) {
                return Err(SimError::invalid(
                    "link",
                    format!("duplicate link `{}`", l.name),
                ));
            }
            if !(l.mass.is_finite() && l.mass >= 0.0) {
                return Err(SimError::invalid(
                    format!("link.{}.mass", l.name),
                    format!("must be a finite non-negative number, got {}", l.mass),
                ));
            }
            let i = l.inertial().inertia;
            if l.mass > 0.0 && !(i[0][0] > 0.0 && i[1][1] > 0.0 && i[2][2] > 0.0) {
                return Err(SimError::invalid(
                    format!("link.{}.inertia", l.name),
                    "diagonal must be positive for a link with mass",
                ));
            }
        }
        if !links.contains(self.root.as_str()) {
            return Err(SimError::invalid(
                "root",
                format!("unknown link `{}`", self.root),
            ));
        }
        let mut children: HashMap<&str, &str> = HashMap::new();
        let mut joint_names = HashSet::new();
        for j in &self.joints {
            let field = |f: &str| format!("joint.{}.{f}", j.name);
            if !joint_names.insert(j.name.as_str()) {
                return Err(SimError::invalid(
                    "joint",
                    format!("duplicate joint `{}`", j.name),
                ));
            }
            for (f, l) in [("parent", &j.parent), ("child", &j.child)] {
                if !links.contains(l.as_str()) {
                    return Err(SimError::invalid(field(f), format!("unknown link `{l}`")));
                }
            }
            if children.insert(&j.child, &j.name).is_some() || j.child == self.root {
                return Err(SimError::invalid(
                    field("child"),
                    format!("link `{}` already has a parent", j.child),
                ));
            }
            let n = crate::math::norm(j.axis);
            if (n - 1.0).abs() > 1e-6 {
                return Err(SimError::invalid(
                    field("axis"),
                    format!("must be unit length, got |axis| = {n}"),
                ));
            }
            if j.lower.partial_cmp(&j.upper) != Some(std::cmp::Ordering::Less) {
                return Err(SimError::invalid(field("lower"), "must be below `upper`"));
            }
            for (f, v) in [
                ("effort", j.effort),
                ("velocity", j.velocity),
                ("armature", j.armature),
                ("kp", j.kp),
                ("kd", j.kd),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(SimError::invalid(
                        field(f),
                        format!("must be finite and >= 0, got {v}"),
                    ));
                }
            }
        }
        // Every link must hang from the root.
        for l in &self.links {
            let mut cur = l.name.as_str();
            let mut steps = 0;
            while cur != self.root {
                let Some(j) = children.get(cur) else {
                    return Err(SimError::invalid(
                        format!("link.{}", l.name),
                        "is not connected to the root",
                    ));
                };
                cur = self.joints[self.joint_index(j).unwrap_or(0)]
                    .parent
                    .as_str();
                steps += 1;
                if steps > self.links.len() {
                    return Err(SimError::invalid("joint", "the joints form a cycle"));
                }
            }
        }
        let mut colliders = HashSet::new();
        for c in &self.colliders {
            if !colliders.insert(c.name.as_str()) {
                return Err(SimError::invalid(
                    "collider",
                    format!("duplicate collider `{}`", c.name),
                ));
            }
            if !links.contains(c.link.as_str()) {
                return Err(SimError::invalid(
                    format!("collider.{}.link", c.name),
                    format!("unknown link `{}`", c.link),
                ));
            }
        }
        for name in self
            .contacts
            .floor
            .iter()
            .chain(self.contacts.self_pairs.iter().flatten())
        {
            if !colliders.contains(name.as_str()) {
                return Err(SimError::invalid(
                    "contacts",
                    format!("unknown collider `{name}`"),
                ));
            }
        }
        for f in &self.feet {
            if !links.contains(f.as_str()) {
                return Err(SimError::invalid("feet", format!("unknown link `{f}`")));
            }
        }
        for (name, p) in &self.poses {
            for j in p.joints.keys() {
                if !joint_names.contains(j.as_str()) {
                    return Err(SimError::invalid(
                        format!("pose.{name}.joints"),
                        format!("unknown joint `{j}`"),
                    ));
                }
            }
        }
        if !self.poses.contains_key(&self.default_pose) {
            return Err(SimError::invalid(
                "default_pose",
                format!("no pose named `{}`", self.default_pose),
            ));
        }
        for (name, v) in &self.variants {
            for j in &v.active_joints {
                if !joint_names.contains(j.as_str()) {
                    return Err(SimError::invalid(
                        format!("variant.{name}.active_joints"),
                        format!("unknown joint `{j}`"),
                    ));
                }
            }
            if let Some(p) = &v.lock_pose
                && !self.poses.contains_key(p)
            {
                return Err(SimError::invalid(
                    format!("variant.{name}.lock_pose"),
                    format!("no pose named `{p}`"),
                ));
            }
        }
        Ok(())
    }
}

/// A robot ready to simulate: a description and the variant chosen from it.
#[derive(Clone, Debug)]
pub struct Robot {
    /// Name of the robot (the variant's name where one is chosen).
    pub name: String,
    /// The full description.
    pub description: RobotDescription,
    /// The variant in force.
    pub variant: VariantSpec,
}

impl Robot {
    /// A built-in robot: `g1_29dof`, `g1_12dof` or `g1_sagittal`.
    pub fn by_name(name: &str) -> Result<Robot, SimError> {
        let desc = RobotDescription::g1();
        if name == desc.name {
            return Ok(Robot::full(desc));
        }
        Robot::variant_of(desc, name).map_err(|_| {
            SimError::invalid(
                "robot",
                format!(
                    "unknown robot `{name}` (built in: {})",
                    BUILTIN_ROBOTS.join(", ")
                ),
            )
        })
    }

    /// The whole description with every joint actuated and a free root.
    pub fn full(description: RobotDescription) -> Robot {
        let variant = VariantSpec {
            description: String::new(),
            active_joints: description.joints.iter().map(|j| j.name.clone()).collect(),
            lock_pose: None,
            root: RootMode::Free,
            self_collisions: true,
        };
        Robot {
            name: description.name.clone(),
            description,
            variant,
        }
    }

    /// A named variant of a description.
    pub fn variant_of(description: RobotDescription, variant: &str) -> Result<Robot, SimError> {
        let v =
            description.variants.get(variant).cloned().ok_or_else(|| {
                SimError::invalid("variant", format!("no variant named `{variant}`"))
            })?;
        Ok(Robot {
            name: variant.to_owned(),
            description,
            variant: v,
        })
    }

    /// The same robot with another root constraint (a fixed base for tests
    /// and energy checks, say).
    pub fn with_root(mut self, root: RootMode) -> Robot {
        self.variant.root = root;
        self
    }

    /// Names of the actuated joints, in actuator order.
    pub fn actuated_joints(&self) -> Vec<&JointSpec> {
        self.description
            .joints
            .iter()
            .filter(|j| self.variant.active_joints.contains(&j.name))
            .collect()
    }

    /// The pose at which locked joints are held.
    pub fn lock_pose(&self) -> &str {
        self.variant
            .lock_pose
            .as_deref()
            .unwrap_or(&self.description.default_pose)
    }
}
