//! Small f64 rigid-body helpers for building robot descriptions.
//!
//! Descriptions are assembled once (merging links, moving inertias between
//! frames) in double precision, so that the 33.341 kg total and the merged
//! inertias do not pick up f32 rounding before they reach the engine.

/// A 3-vector.
pub type V3 = [f64; 3];
/// A row-major 3×3 matrix.
pub type M3 = [[f64; 3]; 3];

pub(crate) const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

pub(crate) fn mat_vec(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

pub(crate) fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

pub(crate) fn transpose(a: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[j][i] = *v;
        }
    }
    out
}

fn mat_add(a: &M3, b: &M3) -> M3 {
    let mut out = *a;
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] += b[i][j];
        }
    }
    out
}

/// Rotation of URDF roll-pitch-yaw angles: R = Rz(yaw) · Ry(pitch) · Rx(roll).
pub fn rpy_to_matrix(rpy: V3) -> M3 {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Roll-pitch-yaw angles of a rotation matrix (inverse of [`rpy_to_matrix`]).
pub fn matrix_to_rpy(m: &M3) -> V3 {
    let pitch = (-m[2][0]).clamp(-1.0, 1.0).asin();
    if m[2][0].abs() < 1.0 - 1e-12 {
        [m[2][1].atan2(m[2][2]), pitch, m[1][0].atan2(m[0][0])]
    } else {
        // Gimbal lock: put everything into yaw.
        [0.0, pitch, (-m[0][1]).atan2(m[1][1])]
    }
}

/// Rotation matrix of a unit quaternion (x, y, z, w), the order of
/// [`crate::SensorFrame::base_quat`].
pub fn quat_to_matrix([x, y, z, w]: [f64; 4]) -> M3 {
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
pub fn axis_angle(axis: V3, angle: f64) -> M3 {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = axis;
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

/// A rigid transform: `p_parent = rot · p_child + pos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Rotation from the child frame into the parent frame.
    pub rot: M3,
    /// Origin of the child frame in the parent frame.
    pub pos: V3,
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Transform = Transform {
        rot: IDENTITY,
        pos: [0.0; 3],
    };

    /// A transform from URDF-style origin `xyz` and `rpy`.
    pub fn from_xyz_rpy(xyz: V3, rpy: V3) -> Self {
        Transform {
            rot: rpy_to_matrix(rpy),
            pos: xyz,
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn then(&self, other: &Transform) -> Transform {
        Transform {
            rot: mat_mul(&self.rot, &other.rot),
            pos: add(mat_vec(&self.rot, other.pos), self.pos),
        }
    }

    /// Maps a point from the child frame into the parent frame.
    pub fn point(&self, p: V3) -> V3 {
        add(mat_vec(&self.rot, p), self.pos)
    }

    /// Maps a direction from the child frame into the parent frame.
    pub fn vector(&self, v: V3) -> V3 {
        mat_vec(&self.rot, v)
    }
}

/// Mass, centre of mass and inertia about the centre of mass, in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass [m].
    pub com: V3,
    /// Inertia tensor about `com`, in the frame's axes [kg m²].
    pub inertia: M3,
}

impl Inertial {
    /// No mass at all.
    pub const ZERO: Inertial = Inertial {
        mass: 0.0,
        com: [0.0; 3],
        inertia: [[0.0; 3]; 3],
    };

    /// The same body expressed in the parent frame of `t`.
    pub fn transformed(&self, t: &Transform) -> Inertial {
        Inertial {
            mass: self.mass,
            com: t.point(self.com),
            inertia: mat_mul(&mat_mul(&t.rot, &self.inertia), &transpose(&t.rot)),
        }
    }

    /// Two bodies welded together, both expressed in the same frame
    /// (parallel-axis theorem about the combined centre of mass).
    pub fn combined(&self, other: &Inertial) -> Inertial {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Inertial::ZERO;
        }
        let com = scale(
            add(scale(self.com, self.mass), scale(other.com, other.mass)),
            1.0 / mass,
        );
        let shifted = |b: &Inertial| mat_add(&b.inertia, &parallel_axis(b.mass, sub(b.com, com)));
        Inertial {
            mass,
            com,
            inertia: mat_add(&shifted(self), &shifted(other)),
        }
    }
}

/// m (|d|² E − d dᵀ): inertia of a point mass `m` at offset `d`.
fn parallel_axis(m: f64, d: V3) -> M3 {
    let dd = dot(d, d);
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let e = if i == j { dd } else { 0.0 };
            out[i][j] = m * (e - d[i] * d[j]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_round_trips() {
        let rpy = [0.3, -0.2, 1.1];
        let back = matrix_to_rpy(&rpy_to_matrix(rpy));
        for i in 0..3 {
            assert!((rpy[i] - back[i]).abs() < 1e-12, "{rpy:?} vs {back:?}");
        }
    }

    #[test]
    fn combining_two_point_masses_gives_dumbbell_inertia() {
        let a = Inertial {
            mass: 1.0,
            com: [1.0, 0.0, 0.0],
            inertia: [[0.0; 3]; 3],
        };
        let b = Inertial {
            com: [-1.0, 0.0, 0.0],
            ..a
        };
        let c = a.combined(&b);
        assert_eq!(c.mass, 2.0);
        assert_eq!(c.com, [0.0; 3]);
        assert!((c.inertia[1][1] - 2.0).abs() < 1e-12);
        assert!((c.inertia[2][2] - 2.0).abs() < 1e-12);
        assert!(c.inertia[0][0].abs() < 1e-12);
    }
}
