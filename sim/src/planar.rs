//! The sagittal-plane engine: a robot whose root is held in the world x–z
//! plane and whose every actuated joint turns about the world y axis,
//! simulated in its own nine (3 + joints) generalised coordinates.
//!
//! Why a second engine: such a robot's dynamics are planar, exactly. rapier
//! simulates it as a 3-D multibody with three root axes locked and pays for
//! that generality in every step (arenas, hash lookups, 6-D Jacobians,
//! lateral friction rows whose Jacobians are zero): ~28,000 physics steps/s
//! on one thread here (177 k instructions a step), against the 40,000
//! issue 2 asks. The same model in the plane costs 50 k instructions a step
//! and runs ~136,000 times a second.
//!
//! The step mirrors rapier's, so that the two engines agree where it
//! matters (`sim/tests/planar.rs` compares them):
//! - semi-implicit Euler: PD damping and armature implicit in the mass
//!   matrix, Coriolis and centrifugal forces explicit (rapier with
//!   `SimConfig::implicit_coriolis = false`, MuJoCo's `implicitfast`);
//! - velocity-level joint-limit and contact rows, in that order as in
//!   rapier, solved by projected Gauss–Seidel with rapier's soft-contact
//!   parameters (60 Hz, damping ratio 10 against a fixed body, speculative
//!   contacts within 2 cm, at most 3 m/s of penetration recovery);
//! - a biased pass whose velocities move the positions, then an unbiased
//!   (relax) pass whose velocities are kept, as rapier's TGS-soft does, with
//!   the same number of sweeps in both engines and friction in both passes
//!   (`env::BIASED_SWEEPS`; rapier is set to them);
//! - joint limits enabled within the prediction distance, speculatively
//!   (rapier's multibody limits are patched to do the same, PDWLAB_PATCH.md);
//! - contact points where rapier's capsule, sphere and box against a
//!   half-space put them: the end spheres of a capsule, the centre of a
//!   sphere, the corners of a box.
//!
//! Lateral (y) forces, roll and yaw moments do not exist in the plane: the
//! constraint that holds the root in its plane absorbs them, in rapier too.

use rapier3d::prelude::{Rotation, Vector};

use crate::env::{BIASED_SWEEPS, BodySetup, G, RELAX_SWEEPS, SimConfig};
use crate::error::SimError;
use crate::math::Transform;
use crate::model::Model;
use crate::robot::{RootMode, Shape};
use crate::sensor::SensorFrame;

/// Root coordinates: x, z and pitch (rotation about +y).
const ROOT_DOFS: usize = 3;
/// rapier's `normalized_prediction_distance`: contacts closer than this are
/// solved speculatively (they may close the gap, not cross it) [m].
const PREDICTION: f64 = 0.02;
/// rapier's `static_contact_softness` (the floor is a fixed body).
const CONTACT_FREQUENCY_HZ: f64 = 60.0;
const CONTACT_DAMPING_RATIO: f64 = 10.0;
/// rapier's `joint_defaults` softness: joint limits are effectively rigid.
const LIMIT_FREQUENCY_HZ: f64 = 1.0e6;
const LIMIT_DAMPING_RATIO: f64 = 1.0;
/// rapier's `normalized_max_corrective_velocity` [m/s].
const MAX_CORRECTIVE_VELOCITY: f64 = 3.0;
/// Largest deviation from a rotation about y (matrix entries, axis
/// components) that still counts as planar.
const PLANAR_TOLERANCE: f64 = 1e-9;

/// `R(φ) (x, z)`: a rotation by φ about +y, acting on x–z coordinates,
/// given (sin φ, cos φ).
fn rotate((s, c): (f64, f64), p: [f64; 2]) -> [f64; 2] {
    [c * p[0] + s * p[1], -s * p[0] + c * p[1]]
}

/// Linear velocity of `p` from a unit rotation rate about +y through `pivot`:
/// ŷ × (p − pivot) = (p_z − pivot_z, −(p_x − pivot_x)).
fn swing(p: [f64; 2], pivot: [f64; 2]) -> [f64; 2] {
    [p[1] - pivot[1], -(p[0] - pivot[0])]
}

/// (erp / dt, cfm factor) of a soft constraint, as rapier's
/// `SpringCoefficients::{erp_inv_dt, cfm_factor}` compute them.
fn softness(frequency_hz: f64, damping_ratio: f64, dt: f64) -> (f64, f64) {
    let omega = frequency_hz * std::f64::consts::TAU;
    let erp_inv_dt = omega / (dt * omega + 2.0 * damping_ratio);
    let erp = dt * erp_inv_dt;
    let inv_erp_minus_one = 1.0 / erp - 1.0;
    let cfm_coeff = inv_erp_minus_one * inv_erp_minus_one
        / ((1.0 + inv_erp_minus_one) * 4.0 * damping_ratio * damping_ratio);
    (erp_inv_dt, 1.0 / (1.0 + cfm_coeff))
}

/// A point of a collider that can touch the floor, in its body's frame.
#[derive(Clone, Copy, Debug)]
struct ContactPoint {
    local: [f64; 2],
    radius: f64,
    /// How many of the 3-D model's points project onto this one (the two
    /// side capsules of a G1 foot, a box's corners at ±y): their rows are
    /// identical in the plane and are solved as one.
    multiplicity: f64,
}

/// One rigid body of the planar model.
#[derive(Clone, Debug)]
struct PlanarBody {
    /// Parent body; `None` for the root.
    parent: Option<usize>,
    /// Generalised coordinate of the joint that moves it (none for the root).
    dof: usize,
    /// +1 or −1: the joint axis is ±y.
    sign: f64,
    /// Joint origin in the parent's frame (x, z) and the joint frame's pitch.
    offset: [f64; 2],
    angle0: f64,
    /// World y of the body origin: constant, rotations about y keep it.
    y: f64,
    mass: f64,
    /// Centre of mass in the body frame (x, z).
    com: [f64; 2],
    /// Inertia about the centre of mass about the y axis.
    inertia: f64,
    /// Joints between the root and this body: (coordinate, body whose origin
    /// is the joint's pivot), root side first.
    chain: Vec<(usize, usize)>,
    points: Vec<ContactPoint>,
    friction: f64,
}

#[derive(Clone, Debug)]
struct PlanarJoint {
    kp: f64,
    kd: f64,
    effort: f64,
    armature: f64,
    limits: (f64, f64),
    default_q: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum RowKind {
    /// Floor normal of a contact point on `body`.
    Normal { body: usize },
    /// Friction along x, bounded by μ times the normal row `normal`.
    Tangent { body: usize, normal: usize, mu: f64 },
    /// A joint limit (one-sided).
    Limit,
}

/// One constraint row: J (n), w = Ã⁻¹ Jᵀ (n) in the flat buffers.
#[derive(Clone, Copy, Debug)]
struct Row {
    kind: RowKind,
    /// Warm-start slot.
    slot: usize,
    /// 1 / (J Ã⁻¹ Jᵀ).
    r: f64,
    rhs: f64,
    rhs_wo_bias: f64,
    cfm: f64,
    lambda: f64,
}

/// The planar world of one environment.
#[derive(Clone)]
pub(crate) struct PlanarWorld {
    bodies: Vec<PlanarBody>,
    joints: Vec<PlanarJoint>,
    feet: Vec<usize>,
    base_height: f64,
    /// Generalised coordinates: x, z, pitch, then the joints in actuator order.
    q: Vec<f64>,
    qd: Vec<f64>,
    joint_limits: bool,
    /// Warm-start slots of the contact points (two each, normal and
    /// friction); the joint limits' slots follow them.
    contact_slots: usize,
    // Kinematics of the current `q`.
    pos: Vec<[f64; 2]>,
    ang: Vec<f64>,
    /// (sin, cos) of `ang`.
    sin_cos: Vec<(f64, f64)>,
    com: Vec<[f64; 2]>,
    // Per-step buffers (no allocation once warm).
    mass: Vec<f64>,
    inv_mass: Vec<f64>,
    chol: Vec<f64>,
    force: Vec<f64>,
    rows: Vec<Row>,
    row_j: Vec<f64>,
    row_w: Vec<f64>,
    tau_p: Vec<f64>,
    damped: Vec<bool>,
    q_before: Vec<f64>,
    omega: Vec<f64>,
    acc: Vec<[f64; 2]>,
    vel: Vec<f64>,
    jn: Vec<f64>,
    jt: Vec<f64>,
    cols: Vec<(usize, [f64; 2], f64)>,
    /// Coordinates with a non-zero Jacobian entry, of the row being built.
    nonzero: Vec<usize>,
    /// Lᵀ of the factor (row-major) and 1 / diag(L), for contiguous solves.
    chol_t: Vec<f64>,
    inv_diag: Vec<f64>,
    inv_l: Vec<f64>,
    /// Warm-start impulses by slot: two per contact point, two per joint.
    warm: Vec<f64>,
    warm_next: Vec<f64>,
    /// The tilted-gravity force m_i (g̃ − g0) applied to each body in the
    /// last step [N, world] (y included: the plane constraint absorbs it).
    applied: Vec<[f64; 3]>,
}

impl PlanarWorld {
    /// Why `model` cannot run in the plane, if it cannot.
    pub(crate) fn unsupported(model: &Model) -> Option<String> {
        if model.root != RootMode::Sagittal {
            return Some("the root is not constrained to the sagittal plane".into());
        }
        if !model.self_pairs.is_empty() {
            return Some(
                "it has self-collision pairs, which the planar engine does not model".into(),
            );
        }
        for a in &model.actuators {
            let r = &a.frame_in_parent.rot;
            let off_plane = [r[0][1], r[1][0], r[1][2], r[2][1], 1.0 - r[1][1]];
            let axis_norm = crate::math::norm(a.axis);
            let not_y = axis_norm == 0.0
                || a.axis[0].abs() / axis_norm > PLANAR_TOLERANCE
                || a.axis[2].abs() / axis_norm > PLANAR_TOLERANCE;
            if off_plane.iter().any(|v| v.abs() > PLANAR_TOLERANCE) || not_y {
                return Some(format!("joint `{}` does not turn about the y axis", a.name));
            }
        }
        None
    }

    pub(crate) fn new(
        model: &Model,
        config: &SimConfig,
        setup: &[BodySetup],
    ) -> Result<PlanarWorld, SimError> {
        crate::Engine::Planar.check(model)?;
        let nb = model.bodies.len();
        let mut joint_of_body = vec![None; nb];
        for (ai, a) in model.actuators.iter().enumerate() {
            joint_of_body[a.child_body] = Some(ai);
        }
        let mut bodies: Vec<PlanarBody> = Vec::with_capacity(nb);
        for (bi, b) in model.bodies.iter().enumerate() {
            let inertial = setup[bi].inertial;
            let points = merge_coincident(
                b.colliders
                    .iter()
                    .filter(|(name, _)| model.floor_colliders.iter().any(|n| n == name))
                    .flat_map(|(_, shape)| contact_points(shape)),
            );
            let mut body = PlanarBody {
                parent: None,
                dof: 0,
                sign: 1.0,
                offset: [0.0; 2],
                angle0: 0.0,
                y: 0.0,
                mass: inertial.mass,
                com: [inertial.com[0], inertial.com[2]],
                inertia: inertial.inertia[1][1],
                chain: Vec::new(),
                points,
                friction: setup[bi].friction as f64,
            };
            if bi != 0 {
                let (Some(parent), Some(ai)) = (b.parent, joint_of_body[bi]) else {
                    return Err(SimError::invalid(
                        "robot",
                        format!("body `{}` has no actuated joint to its parent", b.name),
                    ));
                };
                if parent >= bi {
                    return Err(SimError::invalid("robot", "bodies must list parents first"));
                }
                let a = &model.actuators[ai];
                let t = &a.frame_in_parent;
                body.parent = Some(parent);
                body.dof = ROOT_DOFS + ai;
                body.sign = a.axis[1].signum();
                body.offset = [t.pos[0], t.pos[2]];
                body.angle0 = t.rot[0][2].atan2(t.rot[0][0]);
                body.y = bodies[parent].y + t.pos[1];
                body.chain = bodies[parent].chain.clone();
                body.chain.push((body.dof, bi));
            }
            bodies.push(body);
        }
        let joints = model
            .actuators
            .iter()
            .map(|a| PlanarJoint {
                kp: a.kp * config.gain_scale as f64,
                kd: a.kd * config.gain_scale as f64,
                effort: a.effort,
                armature: a.armature,
                limits: a.limits,
                default_q: a.default_q,
            })
            .collect::<Vec<_>>();
        let n = ROOT_DOFS + joints.len();
        let points: usize = bodies.iter().map(|b| b.points.len()).sum();
        let slots = 2 * points + 2 * joints.len();
        let mut world = PlanarWorld {
            feet: model.feet.clone(),
            base_height: model.base_height,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            joint_limits: config.joint_limits,
            contact_slots: 2 * points,
            pos: vec![[0.0; 2]; nb],
            ang: vec![0.0; nb],
            sin_cos: vec![(0.0, 1.0); nb],
            com: vec![[0.0; 2]; nb],
            mass: vec![0.0; n * n],
            inv_mass: vec![0.0; n * n],
            chol: vec![0.0; n * n],
            force: vec![0.0; n],
            rows: Vec::with_capacity(2 * points + 2 * joints.len()),
            row_j: Vec::new(),
            row_w: Vec::new(),
            tau_p: vec![0.0; joints.len()],
            damped: vec![false; joints.len()],
            q_before: vec![0.0; n],
            omega: vec![0.0; nb],
            acc: vec![[0.0; 2]; nb],
            vel: vec![0.0; n],
            jn: vec![0.0; n],
            jt: vec![0.0; n],
            cols: Vec::with_capacity(n),
            nonzero: Vec::with_capacity(n),
            chol_t: vec![0.0; n * n],
            inv_diag: vec![0.0; n],
            inv_l: vec![0.0; n * n],
            warm: vec![0.0; slots],
            warm_next: vec![0.0; slots],
            applied: vec![[0.0; 3]; nb],
            bodies,
            joints,
        };
        world.reset(0.0, &vec![0.0; world.joints.len()]);
        Ok(world)
    }

    fn n(&self) -> usize {
        self.q.len()
    }

    /// Default pose at x = `dx`, root at rest, joints at `joint_vel`.
    pub(crate) fn reset(&mut self, dx: f32, joint_vel: &[f32]) {
        self.q.fill(0.0);
        self.qd.fill(0.0);
        self.q[0] = dx as f64;
        self.q[1] = self.base_height;
        for (i, j) in self.joints.iter().enumerate() {
            self.q[ROOT_DOFS + i] = j.default_q;
        }
        for (v, jv) in self.qd[ROOT_DOFS..].iter_mut().zip(joint_vel) {
            *v = *jv as f64;
        }
        // The previous episode's contact impulses must not warm-start this one.
        self.warm.fill(0.0);
        self.kinematics();
    }

    /// Body poses and centres of mass at the current `q`.
    fn kinematics(&mut self) {
        for i in 0..self.bodies.len() {
            let b = &self.bodies[i];
            let (p, a) = match b.parent {
                None => ([self.q[0], self.q[1]], self.q[2]),
                Some(pi) => {
                    let d = rotate(self.sin_cos[pi], b.offset);
                    let pp = self.pos[pi];
                    (
                        [pp[0] + d[0], pp[1] + d[1]],
                        self.ang[pi] + b.angle0 + b.sign * self.q[b.dof],
                    )
                }
            };
            let sc = a.sin_cos();
            let c = rotate(sc, b.com);
            self.pos[i] = p;
            self.ang[i] = a;
            self.sin_cos[i] = sc;
            self.com[i] = [p[0] + c[0], p[1] + c[1]];
        }
    }

    /// Calls `f(dof, [∂p_x, ∂p_z], ∂φ)` for every coordinate that moves the
    /// point `p` of body `bi`.
    fn point_jacobian(&self, bi: usize, p: [f64; 2], mut f: impl FnMut(usize, [f64; 2], f64)) {
        f(0, [1.0, 0.0], 0.0);
        f(1, [0.0, 1.0], 0.0);
        f(2, swing(p, self.pos[0]), 1.0);
        for &(dof, pivot) in &self.bodies[bi].chain {
            let s = self.bodies[pivot].sign;
            let v = swing(p, self.pos[pivot]);
            f(dof, [s * v[0], s * v[1]], s);
        }
    }

    /// M(q) with armature, into `self.mass` (row-major, full).
    fn mass_matrix(&mut self) {
        let n = self.n();
        self.mass.fill(0.0);
        let mut cols = std::mem::take(&mut self.cols);
        for bi in 0..self.bodies.len() {
            cols.clear();
            self.point_jacobian(bi, self.com[bi], |d, v, w| cols.push((d, v, w)));
            let (m, inertia) = (self.bodies[bi].mass, self.bodies[bi].inertia);
            for &(da, va, wa) in &cols {
                for &(db, vb, wb) in &cols {
                    self.mass[da * n + db] +=
                        m * (va[0] * vb[0] + va[1] * vb[1]) + inertia * wa * wb;
                }
            }
        }
        self.cols = cols;
        for (i, j) in self.joints.iter().enumerate() {
            let d = ROOT_DOFS + i;
            self.mass[d * n + d] += j.armature;
        }
    }

    /// Generalised forces of gravity `g` (x, z) minus the velocity-product
    /// (Coriolis and centrifugal) forces, into `self.force`.
    fn gravity_minus_bias(&mut self, g: [f64; 2]) {
        self.force.fill(0.0);
        let nb = self.bodies.len();
        // Angular velocity and the acceleration of each body origin at
        // q̈ = 0; in the plane all angular accelerations are sums of q̈, so
        // only centripetal terms remain: a = a_parent − ω_parent² r.
        let (omega, acc) = (&mut self.omega, &mut self.acc);
        for bi in 0..nb {
            let b = &self.bodies[bi];
            match b.parent {
                None => omega[bi] = self.qd[2],
                Some(pi) => {
                    omega[bi] = omega[pi] + b.sign * self.qd[b.dof];
                    let w2 = omega[pi] * omega[pi];
                    let r = [
                        self.pos[bi][0] - self.pos[pi][0],
                        self.pos[bi][1] - self.pos[pi][1],
                    ];
                    acc[bi] = [acc[pi][0] - w2 * r[0], acc[pi][1] - w2 * r[1]];
                }
            }
        }
        for bi in 0..nb {
            let w2 = omega[bi] * omega[bi];
            let r = [
                self.com[bi][0] - self.pos[bi][0],
                self.com[bi][1] - self.pos[bi][1],
            ];
            let a = [acc[bi][0] - w2 * r[0], acc[bi][1] - w2 * r[1]];
            let m = self.bodies[bi].mass;
            // Q = Jᵀ m (g − a_bias)
            let f = [m * (g[0] - a[0]), m * (g[1] - a[1])];
            let com = self.com[bi];
            let force = &mut self.force;
            let bodies = &self.bodies;
            let pos = &self.pos;
            // (inlined point_jacobian: the borrow of self.force)
            force[0] += f[0];
            force[1] += f[1];
            let v = swing(com, pos[0]);
            force[2] += f[0] * v[0] + f[1] * v[1];
            for &(dof, pivot) in &bodies[bi].chain {
                let s = bodies[pivot].sign;
                let v = swing(com, pos[pivot]);
                force[dof] += s * (f[0] * v[0] + f[1] * v[1]);
            }
        }
    }

    /// Cholesky factor of `self.mass` (L, and Lᵀ for the backward pass),
    /// then the inverse Ã⁻¹ into `self.inv_mass`.
    fn factor_and_invert(&mut self) -> Result<(), SimError> {
        let n = self.n();
        let (a, l) = (&self.mass, &mut self.chol);
        for i in 0..n {
            for j in 0..=i {
                let (li, lj) = (&l[i * n..i * n + j], &l[j * n..j * n + j]);
                let s = a[i * n + j] - li.iter().zip(lj).map(|(x, y)| x * y).sum::<f64>();
                if i == j {
                    if !(s > 0.0 && s.is_finite()) {
                        return Err(SimError::Diverged {
                            env: 0,
                            what: "mass matrix",
                        });
                    }
                    let d = s.sqrt();
                    l[i * n + i] = d;
                    self.inv_diag[i] = 1.0 / d;
                } else {
                    l[i * n + j] = s * self.inv_diag[j];
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                self.chol_t[j * n + i] = if j <= i { l[i * n + j] } else { 0.0 };
            }
        }
        // Ã⁻¹ = L⁻ᵀ L⁻¹, about n³/3 flops (n solves would cost n³).
        let inv_l = &mut self.inv_l;
        inv_l.fill(0.0);
        for j in 0..n {
            inv_l[j * n + j] = self.inv_diag[j];
            for i in j + 1..n {
                let mut s = 0.0;
                for k in j..i {
                    s += l[i * n + k] * inv_l[k * n + j];
                }
                inv_l[i * n + j] = -s * self.inv_diag[i];
            }
        }
        for i in 0..n {
            for j in 0..=i {
                // rows k ≥ i of columns i and j
                let mut s = 0.0;
                for k in i..n {
                    s += inv_l[k * n + i] * inv_l[k * n + j];
                }
                self.inv_mass[i * n + j] = s;
                self.inv_mass[j * n + i] = s;
            }
        }
        Ok(())
    }

    /// x ← Ã⁻¹ x with the current factor.
    fn solve(&self, x: &mut [f64]) {
        let n = self.n();
        for i in 0..n {
            let s: f64 = self.chol[i * n..i * n + i]
                .iter()
                .zip(&x[..i])
                .map(|(l, x)| l * x)
                .sum();
            x[i] = (x[i] - s) * self.inv_diag[i];
        }
        for i in (0..n).rev() {
            let s: f64 = self.chol_t[i * n + i + 1..(i + 1) * n]
                .iter()
                .zip(&x[i + 1..])
                .map(|(u, x)| u * x)
                .sum();
            x[i] = (x[i] - s) * self.inv_diag[i];
        }
    }

    /// Appends a row with Jacobian `j` (dense, n; non-zero only at
    /// `self.nonzero`) and computes w = Ã⁻¹ Jᵀ.
    fn push_row(&mut self, kind: RowKind, slot: usize, j: &[f64], rhs: (f64, f64), cfm: f64) {
        let n = self.n();
        let start = self.row_j.len();
        self.row_j.extend_from_slice(j);
        self.row_w.resize(start + n, 0.0);
        let w = &mut self.row_w[start..start + n];
        for &c in &self.nonzero {
            let jc = j[c];
            for (wr, inv) in w.iter_mut().zip(&self.inv_mass[c * n..(c + 1) * n]) {
                *wr += jc * inv;
            }
        }
        let w_jj: f64 = self.nonzero.iter().map(|&c| j[c] * w[c]).sum();
        self.rows.push(Row {
            kind,
            slot,
            r: if w_jj > 1e-12 { 1.0 / w_jj } else { 0.0 },
            rhs: rhs.0,
            rhs_wo_bias: rhs.1,
            cfm,
            lambda: 0.0,
        });
    }

    /// One physics step of `dt` holding `targets`; accumulates each joint's
    /// work into `frame` and leaves the applied torques and the contact
    /// forces of this step in it.
    pub(crate) fn step(
        &mut self,
        targets: &[f32],
        dt: f32,
        gravity: Vector,
        frame: &mut SensorFrame,
    ) -> Result<(), SimError> {
        let dt = dt as f64;
        let n = self.n();
        // `reset` and the end of the previous step left the kinematics of
        // the current q in place (a push changes only q̇).
        // PD, damping implicit (see the rapier engine's physics step): the
        // joint gets Kp (q* − q) explicitly and −Kd q̇⁺ through the mass
        // matrix; where the explicit estimate saturates, exactly ±effort.
        for (i, j) in self.joints.iter().enumerate() {
            let d = ROOT_DOFS + i;
            let p = j.kp * (targets[i] as f64 - self.q[d]);
            let estimate = p - j.kd * self.qd[d];
            self.damped[i] = estimate.abs() <= j.effort;
            self.tau_p[i] = if self.damped[i] {
                p
            } else {
                estimate.clamp(-j.effort, j.effort)
            };
        }
        // Gravity g̃: g0 from the world plus m_i (g̃ − g0) on each body
        // (Sec. III-B); both enter the dynamics as m_i g̃.
        let g = [gravity.x as f64, gravity.y as f64, gravity.z as f64];
        for (a, b) in self.applied.iter_mut().zip(&self.bodies) {
            *a = [b.mass * g[0], b.mass * g[1], b.mass * (g[2] + G as f64)];
        }
        self.mass_matrix();
        self.gravity_minus_bias([g[0], g[2]]);
        for (i, j) in self.joints.iter().enumerate() {
            let d = ROOT_DOFS + i;
            self.force[d] += self.tau_p[i];
            if self.damped[i] {
                self.force[d] -= j.kd * self.qd[d];
                self.mass[d * n + d] += dt * j.kd;
            }
        }
        self.factor_and_invert()?;
        // Free velocity: v = q̇ + dt Ã⁻¹ f.
        let mut v = std::mem::take(&mut self.vel);
        v.copy_from_slice(&self.force);
        self.solve(&mut v);
        for (vi, qd) in v.iter_mut().zip(&self.qd) {
            *vi = qd + dt * *vi;
        }

        self.build_rows(dt);
        // Warm start from last step's impulses, slot by slot.
        for (ri, row) in self.rows.iter_mut().enumerate() {
            row.lambda = self.warm[row.slot];
            if row.lambda != 0.0 {
                let w = &self.row_w[ri * n..(ri + 1) * n];
                for (vi, wi) in v.iter_mut().zip(w) {
                    *vi += row.lambda * wi;
                }
            }
        }
        for _ in 0..BIASED_SWEEPS {
            self.sweep(&mut v, true);
        }
        self.q_before.copy_from_slice(&self.q);
        for (q, vi) in self.q.iter_mut().zip(&v) {
            *q += dt * vi;
        }
        for _ in 0..RELAX_SWEEPS {
            self.sweep(&mut v, false);
        }
        self.qd.copy_from_slice(&v);
        self.vel = v;

        // Torques applied and work done: τ Δq, split by sign.
        for (i, j) in self.joints.iter().enumerate() {
            let d = ROOT_DOFS + i;
            let tau = if self.damped[i] {
                self.tau_p[i] - j.kd * self.qd[d]
            } else {
                self.tau_p[i]
            };
            frame.tau[i] = tau as f32;
            let w = (tau * (self.q[d] - self.q_before[d])) as f32;
            if w > 0.0 {
                frame.work_pos[i] += w;
            } else {
                frame.work_neg[i] -= w;
            }
        }
        // Contact forces of this step, and the warm start of the next.
        frame.clear_contacts();
        self.warm_next.fill(0.0);
        for row in &self.rows {
            self.warm_next[row.slot] = row.lambda;
            let f = (row.lambda / dt) as f32;
            match row.kind {
                RowKind::Normal { body } if row.lambda != 0.0 => {
                    frame.body_contact_force[body][2] += f;
                    frame.body_floor_fz[body] += f;
                    frame.body_on_floor[body] = true;
                }
                RowKind::Tangent { body, .. } if row.lambda != 0.0 => {
                    frame.body_contact_force[body][0] += f;
                    frame.body_on_floor[body] = true;
                }
                _ => {}
            }
        }
        std::mem::swap(&mut self.warm, &mut self.warm_next);
        self.kinematics();
        Ok(())
    }

    /// Joint-limit rows, then contact rows (normal and friction per point
    /// within the prediction distance of the floor), at the current pose.
    ///
    /// Limits come first because rapier solves every joint row of a pass
    /// before any contact (its `solve_pass`: the last constraint solved on
    /// a body wins its residual, and contacts must win). An unconverged
    /// Gauss–Seidel solve depends on its order, so the planar engine keeps
    /// rapier's: with limits after the contacts, a laptop Flat policy
    /// (seed 123) at 0.5 m/s walked 1.2 % cheaper in the planar engine than
    /// in rapier, with them first 0.1 % (`pdwlab bench engines`, README).
    fn build_rows(&mut self, dt: f64) {
        self.rows.clear();
        self.row_j.clear();
        self.row_w.clear();
        let (erp_inv_dt, cfm) = softness(CONTACT_FREQUENCY_HZ, CONTACT_DAMPING_RATIO, dt);
        let mut jn = std::mem::take(&mut self.jn);
        let mut jt = std::mem::take(&mut self.jt);
        if self.joint_limits {
            self.build_limit_rows(dt, self.contact_slots, &mut jn);
        }
        let mut slot = 0;
        for bi in 0..self.bodies.len() {
            for pi in 0..self.bodies[bi].points.len() {
                let point = self.bodies[bi].points[pi];
                let here = slot;
                slot += 2;
                let c = rotate(self.sin_cos[bi], point.local);
                let centre = [self.pos[bi][0] + c[0], self.pos[bi][1] + c[1]];
                let dist = centre[1] - point.radius;
                if dist >= PREDICTION {
                    continue;
                }
                let surface = [centre[0], dist];
                jn.fill(0.0);
                jt.fill(0.0);
                let mut nonzero = std::mem::take(&mut self.nonzero);
                nonzero.clear();
                self.point_jacobian(bi, surface, |d, v, _| {
                    jt[d] += v[0];
                    jn[d] += v[1];
                    nonzero.push(d);
                });
                self.nonzero = nonzero;
                // rapier's normal rhs: speculative part max(d, 0)/dt, bias
                // erp/dt · d for a penetration, at most the corrective speed.
                let rhs_wo_bias = dist.max(0.0) / dt;
                let bias = (erp_inv_dt * dist).clamp(-MAX_CORRECTIVE_VELOCITY, 0.0);
                let normal = self.rows.len();
                self.push_row(
                    RowKind::Normal { body: bi },
                    here,
                    &jn,
                    (rhs_wo_bias + bias, rhs_wo_bias),
                    merged_cfm(cfm, point.multiplicity),
                );
                let mu = self.bodies[bi].friction;
                self.push_row(
                    RowKind::Tangent {
                        body: bi,
                        normal,
                        mu,
                    },
                    here + 1,
                    &jt,
                    (0.0, 0.0),
                    1.0,
                );
            }
        }
        debug_assert_eq!(slot, self.contact_slots);
        self.jn = jn;
        self.jt = jt;
    }

    /// One-sided rows for the joints within the prediction distance of a
    /// limit; their warm-start slots follow the contact points' (`slot`,
    /// two per contact point).
    fn build_limit_rows(&mut self, dt: f64, slot: usize, jn: &mut [f64]) {
        let (limit_erp_inv_dt, limit_cfm) = softness(LIMIT_FREQUENCY_HZ, LIMIT_DAMPING_RATIO, dt);
        for i in 0..self.joints.len() {
            let d = ROOT_DOFS + i;
            let (lo, hi) = self.joints[i].limits;
            for (k, (gap, sign)) in [(self.q[d] - lo, 1.0), (hi - self.q[d], -1.0)]
                .into_iter()
                .enumerate()
            {
                if gap >= PREDICTION {
                    continue;
                }
                jn.fill(0.0);
                jn[d] = sign;
                self.nonzero.clear();
                self.nonzero.push(d);
                let rhs_wo_bias = gap.max(0.0) / dt;
                let bias = (limit_erp_inv_dt * gap).min(0.0);
                self.push_row(
                    RowKind::Limit,
                    slot + 2 * i + k,
                    jn,
                    (rhs_wo_bias + bias, rhs_wo_bias),
                    limit_cfm,
                );
            }
        }
    }

    /// One projected Gauss–Seidel sweep over the rows.
    fn sweep(&mut self, v: &mut [f64], biased: bool) {
        let n = v.len();
        for ri in 0..self.rows.len() {
            let row = &self.rows[ri];
            let jv: f64 = self.row_j[ri * n..(ri + 1) * n]
                .iter()
                .zip(v.iter())
                .map(|(a, b)| a * b)
                .sum();
            let (rhs, cfm) = if biased {
                (row.rhs, row.cfm)
            } else {
                (row.rhs_wo_bias, 1.0)
            };
            let trial = row.lambda - row.r * (jv + rhs);
            let new = match row.kind {
                RowKind::Normal { .. } | RowKind::Limit => cfm * trial.max(0.0),
                RowKind::Tangent { normal, mu, .. } => {
                    let bound = mu * self.rows[normal].lambda;
                    trial.clamp(-bound, bound)
                }
            };
            let dl = new - row.lambda;
            if dl != 0.0 {
                self.rows[ri].lambda = new;
                for (vi, wi) in v.iter_mut().zip(&self.row_w[ri * n..(ri + 1) * n]) {
                    *vi += dl * wi;
                }
            }
        }
    }

    /// Joint angles, velocities and the base state into `frame`.
    pub(crate) fn read_state(&self, frame: &mut SensorFrame, gravity: Vector) {
        for (i, (q, qd)) in frame.q.iter_mut().zip(frame.qd.iter_mut()).enumerate() {
            *q = self.q[ROOT_DOFS + i] as f32;
            *qd = self.qd[ROOT_DOFS + i] as f32;
        }
        let pos = Vector::new(self.q[0] as f32, self.bodies[0].y as f32, self.q[1] as f32);
        let rot = Rotation::from_rotation_y(self.q[2] as f32);
        let v = Vector::new(self.qd[0] as f32, 0.0, self.qd[1] as f32);
        let w = Vector::new(0.0, self.qd[2] as f32, 0.0);
        frame.set_base(pos, rot, v, w, gravity);
    }

    /// Adds Δv along world x to the base (the plane has no y).
    pub(crate) fn push(&mut self, dvx: f32) {
        self.qd[0] += dvx as f64;
    }

    /// Σ_i m_i (g̃ − g0) applied in the last step [N, world].
    pub(crate) fn tilt_force_total(&self) -> [f64; 3] {
        self.applied
            .iter()
            .fold([0.0; 3], |s, a| [s[0] + a[0], s[1] + a[1], s[2] + a[2]])
    }

    /// World position of each foot body's origin, left first [m].
    pub(crate) fn foot_positions(&self) -> Vec<[f32; 3]> {
        self.feet
            .iter()
            .map(|&b| {
                [
                    self.pos[b][0] as f32,
                    self.bodies[b].y as f32,
                    self.pos[b][1] as f32,
                ]
            })
            .collect()
    }

    /// Kinetic energy ½ q̇ᵀ M q̇ (armature included) and potential energy in
    /// g0 [J].
    pub(crate) fn energy(&self) -> (f64, f64) {
        let mut me = self.clone();
        me.kinematics();
        me.mass_matrix();
        let n = me.n();
        let mut ke = 0.0;
        for r in 0..n {
            for c in 0..n {
                ke += 0.5 * me.qd[r] * me.mass[r * n + c] * me.qd[c];
            }
        }
        let pe = me
            .bodies
            .iter()
            .zip(&me.com)
            .map(|(b, c)| b.mass * G as f64 * c[1])
            .sum();
        (ke, pe)
    }
}

/// The cfm factor of one row standing for `k` identical soft rows of cfm
/// factor `c`: at the fixed point of Gauss–Seidel, k rows give a total
/// impulse Λ with Λ (1 − c) / (c k) = −r Δv, one row Λ (1 − c′) / c′ = −r Δv.
fn merged_cfm(c: f64, k: f64) -> f64 {
    c * k / (c * k + 1.0 - c)
}

/// `points` with coincident ones (same x, z and radius) merged into one
/// of the summed multiplicity, in first-seen order.
fn merge_coincident(points: impl Iterator<Item = ContactPoint>) -> Vec<ContactPoint> {
    let mut out: Vec<ContactPoint> = Vec::new();
    for p in points {
        let same = |q: &&mut ContactPoint| {
            (q.local[0] - p.local[0]).abs() < PLANAR_TOLERANCE
                && (q.local[1] - p.local[1]).abs() < PLANAR_TOLERANCE
                && (q.radius - p.radius).abs() < PLANAR_TOLERANCE
        };
        match out.iter_mut().find(same) {
            Some(q) => q.multiplicity += p.multiplicity,
            None => out.push(p),
        }
    }
    out
}

/// Where a collider meets a plane below it: capsule end spheres, a sphere's
/// centre, a box's corners (x–z of each, and the radius).
fn contact_points(shape: &Shape) -> Vec<ContactPoint> {
    match shape {
        Shape::Capsule { from, to, radius } => [from, to]
            .iter()
            .map(|p| ContactPoint {
                local: [p[0], p[2]],
                radius: *radius,
                multiplicity: 1.0,
            })
            .collect(),
        Shape::Sphere { pos, radius } => vec![ContactPoint {
            local: [pos[0], pos[2]],
            radius: *radius,
            multiplicity: 1.0,
        }],
        Shape::Box {
            pos,
            rpy,
            half_extents: h,
        } => {
            let t = Transform::from_xyz_rpy(*pos, *rpy);
            let mut out = Vec::with_capacity(8);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        let p = t.point([sx * h[0], sy * h[1], sz * h[2]]);
                        out.push(ContactPoint {
                            local: [p[0], p[2]],
                            radius: 0.0,
                            multiplicity: 1.0,
                        });
                    }
                }
            }
            out
        }
    }
}
