//! Joint models: placement as a function of the configuration, motion subspace, and the Lie
//! group operations of each joint's configuration space (Pinocchio's joint collection, reduced
//! to what URDF files use).

use crate::spatial::{cross, exp6, jexp6, jlog6, log6, m3_from_cols, m3col, m3m3, m3v, matrix_to_quat, quat_to_matrix, skew, Mat3, Motion, Vec3, SE3};
use nalgebra::{DMatrixViewMut, Matrix6};

/// A joint axis; the three cartesian axes get specialised code, as in Pinocchio.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Axis {
    /// Unit x.
    X,
    /// Unit y.
    Y,
    /// Unit z.
    Z,
    /// Any unit vector.
    Unaligned(Vec3),
}

impl Axis {
    /// Classifies a URDF axis (normalised) the way Pinocchio's URDF parser does.
    pub fn from_vector(v: &Vec3) -> Axis {
        let approx = |a: &Vec3, b: &Vec3| (a - b).norm() <= 1e-12 * a.norm().min(b.norm());
        if approx(v, &Vec3::x()) {
            Axis::X
        } else if approx(v, &Vec3::y()) {
            Axis::Y
        } else if approx(v, &Vec3::z()) {
            Axis::Z
        } else {
            Axis::Unaligned(v.normalize())
        }
    }

    /// The axis as a unit vector.
    #[inline]
    pub fn vector(&self) -> Vec3 {
        match self {
            Axis::X => Vec3::x(),
            Axis::Y => Vec3::y(),
            Axis::Z => Vec3::z(),
            Axis::Unaligned(v) => *v,
        }
    }

    /// `a . v` (one component for the cartesian axes).
    #[inline(always)]
    pub fn dot(&self, v: &Vec3) -> f64 {
        match self {
            Axis::X => v.x,
            Axis::Y => v.y,
            Axis::Z => v.z,
            Axis::Unaligned(a) => a.dot(v),
        }
    }

    /// `a * x`.
    #[inline(always)]
    pub fn scaled(&self, x: f64) -> Vec3 {
        match self {
            Axis::X => Vec3::new(x, 0.0, 0.0),
            Axis::Y => Vec3::new(0.0, x, 0.0),
            Axis::Z => Vec3::new(0.0, 0.0, x),
            Axis::Unaligned(a) => a * x,
        }
    }

    /// Rotation of angle `(c, s) = (cos, sin)` about this axis.
    #[inline]
    pub fn rotation(&self, c: f64, s: f64) -> Mat3 {
        match self {
            Axis::X => Mat3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
            Axis::Y => Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
            Axis::Z => Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
            Axis::Unaligned(a) => {
                let mut r = a * a.transpose() * (1.0 - c);
                r += skew(a) * s;
                for k in 0..3 {
                    r[(k, k)] += c;
                }
                r
            }
        }
    }
}

/// `placement * R_axis(c, s)` with the sparse rotations of the cartesian axes (two columns
/// mixed instead of a 3x3 product).
#[inline(always)]
pub(crate) fn revolute_transform(placement: &SE3, axis: Axis, c: f64, s: f64) -> SE3 {
    let r = &placement.rotation;
    let rotation = match axis {
        Axis::X => {
            let (r1, r2) = (m3col(r, 1), m3col(r, 2));
            m3_from_cols(&m3col(r, 0), &(r1 * c + r2 * s), &(r2 * c - r1 * s))
        }
        Axis::Y => {
            let (r0, r2) = (m3col(r, 0), m3col(r, 2));
            m3_from_cols(&(r0 * c - r2 * s), &m3col(r, 1), &(r0 * s + r2 * c))
        }
        Axis::Z => {
            let (r0, r1) = (m3col(r, 0), m3col(r, 1));
            m3_from_cols(&(r0 * c + r1 * s), &(r1 * c - r0 * s), &m3col(r, 2))
        }
        Axis::Unaligned(_) => m3m3(r, &axis.rotation(c, s)),
    };
    SE3 { rotation, translation: placement.translation }
}

/// `R a` for a joint axis (a column of `R` for the cartesian axes).
#[inline(always)]
pub(crate) fn rotate_axis(r: &Mat3, axis: &Axis) -> Vec3 {
    match axis {
        Axis::X => m3col(r, 0),
        Axis::Y => m3col(r, 1),
        Axis::Z => m3col(r, 2),
        Axis::Unaligned(a) => m3v(r, a),
    }
}

/// The kinds of joints memmo supports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointType {
    /// 6-DoF floating base: `q = [x y z qx qy qz qw]`, `v = [linear; angular]` in the joint frame.
    FreeFlyer,
    /// Revolute joint with position limits (URDF `revolute`).
    Revolute(Axis),
    /// Revolute joint without limits (URDF `continuous`), `q = [cos, sin]`.
    RevoluteUnbounded(Axis),
    /// Prismatic joint.
    Prismatic(Axis),
}

impl JointType {
    /// Configuration dimension.
    #[inline]
    pub fn nq(&self) -> usize {
        match self {
            JointType::FreeFlyer => 7,
            JointType::RevoluteUnbounded(_) => 2,
            _ => 1,
        }
    }

    /// Tangent dimension.
    #[inline]
    pub fn nv(&self) -> usize {
        match self {
            JointType::FreeFlyer => 6,
            _ => 1,
        }
    }

    /// Pinocchio's short name (`JointModelRX`, `JointModelFreeFlyer`, ...).
    pub fn short_name(&self) -> &'static str {
        match self {
            JointType::FreeFlyer => "JointModelFreeFlyer",
            JointType::Revolute(Axis::X) => "JointModelRX",
            JointType::Revolute(Axis::Y) => "JointModelRY",
            JointType::Revolute(Axis::Z) => "JointModelRZ",
            JointType::Revolute(Axis::Unaligned(_)) => "JointModelRevoluteUnaligned",
            JointType::RevoluteUnbounded(Axis::X) => "JointModelRUBX",
            JointType::RevoluteUnbounded(Axis::Y) => "JointModelRUBY",
            JointType::RevoluteUnbounded(Axis::Z) => "JointModelRUBZ",
            JointType::RevoluteUnbounded(Axis::Unaligned(_)) => "JointModelRevoluteUnboundedUnaligned",
            JointType::Prismatic(Axis::X) => "JointModelPX",
            JointType::Prismatic(Axis::Y) => "JointModelPY",
            JointType::Prismatic(Axis::Z) => "JointModelPZ",
            JointType::Prismatic(Axis::Unaligned(_)) => "JointModelPrismaticUnaligned",
        }
    }

    /// Motion subspace of a 1-DoF joint (the free flyer's is the identity).
    #[inline]
    pub fn axis_motion(&self) -> Motion {
        match self {
            JointType::FreeFlyer => Motion::zero(),
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => Motion::new(Vec3::zeros(), a.vector()),
            JointType::Prismatic(a) => Motion::new(a.vector(), Vec3::zeros()),
        }
    }

    /// Joint placement `M_J(q)` from the joint's own configuration slice.
    #[inline]
    pub fn placement(&self, q: &[f64]) -> SE3 {
        match self {
            JointType::FreeFlyer => SE3 { rotation: quat_to_matrix(q[3], q[4], q[5], q[6]), translation: Vec3::new(q[0], q[1], q[2]) },
            JointType::Revolute(a) => {
                let (s, c) = q[0].sin_cos();
                SE3 { rotation: a.rotation(c, s), translation: Vec3::zeros() }
            }
            JointType::RevoluteUnbounded(a) => SE3 { rotation: a.rotation(q[0], q[1]), translation: Vec3::zeros() },
            JointType::Prismatic(a) => SE3 { rotation: Mat3::identity(), translation: a.vector() * q[0] },
        }
    }

    /// `placement * M_J(q)` from the joint's configuration slice (which may extend past the
    /// joint): the placement of the joint relative to its parent joint.
    #[inline(always)]
    pub fn transform(&self, placement: &SE3, q: &[f64]) -> SE3 {
        match *self {
            JointType::Revolute(a) => {
                let (s, c) = q[0].sin_cos();
                revolute_transform(placement, a, c, s)
            }
            JointType::RevoluteUnbounded(a) => revolute_transform(placement, a, q[0], q[1]),
            JointType::Prismatic(a) => SE3 { rotation: placement.rotation, translation: placement.translation + rotate_axis(&placement.rotation, &a) * q[0] },
            JointType::FreeFlyer => placement.mul(&self.placement(q)),
        }
    }

    /// World-frame motion subspace `o.act(S)` of a 1-DoF joint placed at `o` (zero for the
    /// free flyer, whose six columns are the action matrix of `o`).
    #[inline(always)]
    pub fn world_axis(&self, o: &SE3) -> Motion {
        match self {
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => {
                let w = rotate_axis(&o.rotation, a);
                Motion { linear: cross(&o.translation, &w), angular: w }
            }
            JointType::Prismatic(a) => Motion { linear: rotate_axis(&o.rotation, a), angular: Vec3::zeros() },
            JointType::FreeFlyer => Motion::zero(),
        }
    }

    /// Joint velocity `S v` from the joint's own velocity slice.
    #[inline]
    pub fn velocity(&self, v: &[f64]) -> Motion {
        match self {
            JointType::FreeFlyer => Motion::from_slice(&v[..6]),
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => Motion::new(Vec3::zeros(), a.scaled(v[0])),
            JointType::Prismatic(a) => Motion::new(a.scaled(v[0]), Vec3::zeros()),
        }
    }

    /// `out = S^T f`: the joint-space projection of a spatial force.
    #[inline]
    pub fn st_force(&self, f: &crate::spatial::Force, out: &mut [f64]) {
        match self {
            JointType::FreeFlyer => f.write(out),
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => out[0] = a.dot(&f.angular),
            JointType::Prismatic(a) => out[0] = a.dot(&f.linear),
        }
    }

    /// `S^T m` for a motion-like 6-vector (used on Jacobian columns).
    #[inline]
    pub fn st_dot_force(&self, f: &crate::spatial::Force) -> f64 {
        match self {
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => f.angular.dot(&a.vector()),
            JointType::Prismatic(a) => f.linear.dot(&a.vector()),
            JointType::FreeFlyer => 0.0,
        }
    }

    /// Neutral configuration.
    pub fn neutral(&self, out: &mut [f64]) {
        match self {
            JointType::FreeFlyer => {
                out[..6].fill(0.0);
                out[6] = 1.0;
            }
            JointType::RevoluteUnbounded(_) => {
                out[0] = 1.0;
                out[1] = 0.0;
            }
            _ => out[0] = 0.0,
        }
    }

    /// `out = q (+) v`.
    pub fn integrate(&self, q: &[f64], v: &[f64], out: &mut [f64]) {
        match self {
            JointType::FreeFlyer => {
                let m0 = self.placement(q);
                let dm = exp6(&Motion::from_slice(v));
                let m1 = m0.mul(&dm);
                out[0] = m1.translation.x;
                out[1] = m1.translation.y;
                out[2] = m1.translation.z;
                // Quaternion product q * exp(v) kept in q's hemisphere, then first-order
                // renormalised, as Pinocchio does.
                let mut quat = matrix_to_quat(&m1.rotation);
                let dot = quat.i * q[3] + quat.j * q[4] + quat.k * q[5] + quat.w * q[6];
                if dot < 0.0 {
                    quat = -quat;
                }
                let n2 = quat.norm_squared();
                let alpha = (3.0 - n2) / 2.0;
                out[3] = quat.i * alpha;
                out[4] = quat.j * alpha;
                out[5] = quat.k * alpha;
                out[6] = quat.w * alpha;
            }
            JointType::RevoluteUnbounded(_) => {
                let (ca, sa) = (q[0], q[1]);
                let (so, co) = v[0].sin_cos();
                let c = co * ca - so * sa;
                let s = so * ca + co * sa;
                let n2 = c * c + s * s;
                let k = (3.0 - n2) / 2.0;
                out[0] = c * k;
                out[1] = s * k;
            }
            _ => out[0] = q[0] + v[0],
        }
    }

    /// `out = q1 (-) q0`, the tangent vector taking `q0` to `q1`.
    pub fn difference(&self, q0: &[f64], q1: &[f64], out: &mut [f64]) {
        match self {
            JointType::FreeFlyer => {
                let m0 = self.placement(q0);
                let m1 = self.placement(q1);
                log6(&m0.inv_mul(&m1)).write(out);
            }
            JointType::RevoluteUnbounded(_) => {
                if q0[0] == q1[0] && q0[1] == q1[1] {
                    out[0] = 0.0;
                } else {
                    let c = q0[0] * q1[0] + q0[1] * q1[1];
                    let s = q0[0] * q1[1] - q0[1] * q1[0];
                    out[0] = s.atan2(c);
                }
            }
            _ => out[0] = q1[0] - q0[0],
        }
    }

    /// Jacobian of `integrate(q, v)` with respect to `q` (`arg = 0`) or `v` (`arg = 1`),
    /// written into an `nv x nv` block.
    pub fn d_integrate(&self, _q: &[f64], v: &[f64], arg: usize, mut out: DMatrixViewMut<'_, f64>) {
        match self {
            JointType::FreeFlyer => {
                let nu = Motion::from_slice(v);
                let m: Matrix6<f64> = if arg == 0 { exp6(&nu).dual_action_matrix().transpose() } else { jexp6(&nu) };
                out.copy_from(&m);
            }
            _ => out[(0, 0)] = 1.0,
        }
    }

    /// Jacobian of `difference(q0, q1)` with respect to `q0` (`arg = 0`) or `q1` (`arg = 1`).
    pub fn d_difference(&self, q0: &[f64], q1: &[f64], arg: usize, mut out: DMatrixViewMut<'_, f64>) {
        match self {
            JointType::FreeFlyer => {
                let m0 = self.placement(q0);
                let m1 = self.placement(q1);
                let m = m0.inv_mul(&m1);
                let jl = jlog6(&m);
                if arg == 1 {
                    out.copy_from(&jl);
                } else {
                    let dv_pre = m1.translation - m0.translation;
                    let p1_p0 = m1.rotation.tr_mul(&dv_pre);
                    let rt = m.rotation.transpose();
                    let mut j0 = Matrix6::<f64>::zeros();
                    j0.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-rt));
                    j0.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-rt));
                    j0.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&p1_p0) * rt));
                    out.copy_from(&(jl * j0));
                }
            }
            _ => out[(0, 0)] = if arg == 0 { -1.0 } else { 1.0 },
        }
    }

    /// Normalises the configuration in place (quaternion, unit complex).
    pub fn normalize(&self, q: &mut [f64]) {
        match self {
            JointType::FreeFlyer => {
                let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
                for x in &mut q[3..7] {
                    *x /= n;
                }
            }
            JointType::RevoluteUnbounded(_) => {
                let n = (q[0] * q[0] + q[1] * q[1]).sqrt();
                q[0] /= n;
                q[1] /= n;
            }
            _ => {}
        }
    }
}
