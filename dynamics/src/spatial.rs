//! Spatial algebra in Pinocchio's conventions.
//!
//! Motions and forces are 6-vectors stored as `[linear; angular]`. An [`SE3`] `M = (R, p)` maps
//! coordinates of a child frame into its parent (`x_parent = R x_child + p`); `act` moves a
//! quantity from the child to the parent, `act_inv` the other way. The exponential and
//! logarithm maps (and their right Jacobians) follow Pinocchio's formulas, including the Taylor
//! branches near zero, so that results agree to rounding.

use nalgebra::{Matrix3, Matrix4, Matrix6, Quaternion, Vector3, Vector6};

/// 3-vector of `f64`.
pub type Vec3 = Vector3<f64>;
/// 3x3 matrix of `f64`.
pub type Mat3 = Matrix3<f64>;
/// 6-vector of `f64`.
pub type Vec6 = Vector6<f64>;
/// 6x6 matrix of `f64`.
pub type Mat6 = Matrix6<f64>;

/// Skew-symmetric matrix `[v]x` such that `[v]x w = v x w`.
#[inline]
pub fn skew(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Inverse of [`skew`] on the antisymmetric part: `0.5 (M - M^T)` as a vector.
#[inline]
pub fn unskew(m: &Mat3) -> Vec3 {
    Vec3::new(0.5 * (m[(2, 1)] - m[(1, 2)]), 0.5 * (m[(0, 2)] - m[(2, 0)]), 0.5 * (m[(1, 0)] - m[(0, 1)]))
}

/// `m += [alpha v]x`.
#[inline]
fn add_skew(v: &Vec3, m: &mut Mat3) {
    m[(0, 1)] -= v.z;
    m[(0, 2)] += v.y;
    m[(1, 0)] += v.z;
    m[(1, 2)] -= v.x;
    m[(2, 0)] -= v.y;
    m[(2, 1)] += v.x;
}

// ---- Small fixed-size kernels, written out so that they inline and vectorise predictably
// (nalgebra's generic fixed-size products are ~25 % slower here). Column-major 3x3.

/// `R v`.
#[inline(always)]
pub fn m3v(r: &Mat3, v: &Vec3) -> Vec3 {
    let m = r.as_slice();
    Vec3::new(m[0] * v.x + m[3] * v.y + m[6] * v.z, m[1] * v.x + m[4] * v.y + m[7] * v.z, m[2] * v.x + m[5] * v.y + m[8] * v.z)
}

/// `R^T v`.
#[inline(always)]
pub fn m3tv(r: &Mat3, v: &Vec3) -> Vec3 {
    let m = r.as_slice();
    Vec3::new(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z, m[6] * v.x + m[7] * v.y + m[8] * v.z)
}

/// Column `j` of `R`.
#[inline(always)]
pub fn m3col(r: &Mat3, j: usize) -> Vec3 {
    let m = r.as_slice();
    Vec3::new(m[3 * j], m[3 * j + 1], m[3 * j + 2])
}

/// Builds a matrix from its columns.
#[inline(always)]
pub fn m3_from_cols(c0: &Vec3, c1: &Vec3, c2: &Vec3) -> Mat3 {
    Mat3::new(c0.x, c1.x, c2.x, c0.y, c1.y, c2.y, c0.z, c1.z, c2.z)
}

/// `A B`.
#[inline(always)]
pub fn m3m3(a: &Mat3, b: &Mat3) -> Mat3 {
    m3_from_cols(&m3v(a, &m3col(b, 0)), &m3v(a, &m3col(b, 1)), &m3v(a, &m3col(b, 2)))
}

/// `A^T B`.
#[inline(always)]
pub fn m3tm3(a: &Mat3, b: &Mat3) -> Mat3 {
    m3_from_cols(&m3tv(a, &m3col(b, 0)), &m3tv(a, &m3col(b, 1)), &m3tv(a, &m3col(b, 2)))
}

/// `A B^T`.
#[inline(always)]
pub fn m3m3t(a: &Mat3, b: &Mat3) -> Mat3 {
    let (b0, b1, b2) = (m3col(b, 0), m3col(b, 1), m3col(b, 2));
    let (a0, a1, a2) = (m3col(a, 0), m3col(a, 1), m3col(a, 2));
    // (A B^T) e_j = sum_k A_k B_jk
    let col = |j: usize| a0 * b0[j] + a1 * b1[j] + a2 * b2[j];
    m3_from_cols(&col(0), &col(1), &col(2))
}

/// `a x b`.
#[inline(always)]
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    Vec3::new(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)
}

/// `R S R^T` for a symmetric `S` (the result is exactly symmetric).
#[inline(always)]
pub fn m3_congruence_sym(r: &Mat3, s: &Mat3) -> Mat3 {
    let a = m3m3(r, s);
    let x = a.as_slice();
    let y = r.as_slice();
    // out_ij = sum_k A_ik R_jk  (column-major: A_ik = x[3k + i], R_jk = y[3k + j])
    let x00 = x[0] * y[0] + x[3] * y[3] + x[6] * y[6];
    let x10 = x[1] * y[0] + x[4] * y[3] + x[7] * y[6];
    let x20 = x[2] * y[0] + x[5] * y[3] + x[8] * y[6];
    let x11 = x[1] * y[1] + x[4] * y[4] + x[7] * y[7];
    let x21 = x[2] * y[1] + x[5] * y[4] + x[8] * y[7];
    let x22 = x[2] * y[2] + x[5] * y[5] + x[8] * y[8];
    Mat3::new(x00, x10, x20, x10, x11, x21, x20, x21, x22)
}

/// Rigid transform `(R, p)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SE3 {
    /// Rotation matrix.
    pub rotation: Mat3,
    /// Translation.
    pub translation: Vec3,
}

impl Default for SE3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl SE3 {
    /// The identity transform.
    #[inline]
    pub fn identity() -> Self {
        Self { rotation: Mat3::identity(), translation: Vec3::zeros() }
    }

    /// Builds a transform from its rotation and translation.
    #[inline]
    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Self { rotation, translation }
    }

    /// From a 4x4 homogeneous matrix.
    pub fn from_homogeneous(m: &Matrix4<f64>) -> Self {
        Self { rotation: m.fixed_view::<3, 3>(0, 0).into_owned(), translation: m.fixed_view::<3, 1>(0, 3).into_owned() }
    }

    /// The 4x4 homogeneous matrix.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// Inverse transform.
    #[inline]
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self { rotation: rt, translation: -m3v(&rt, &self.translation) }
    }

    /// Composition `self * other`.
    #[inline]
    pub fn mul(&self, other: &SE3) -> SE3 {
        SE3 { rotation: m3m3(&self.rotation, &other.rotation), translation: m3v(&self.rotation, &other.translation) + self.translation }
    }

    /// `self^-1 * other`, without forming the inverse.
    #[inline]
    pub fn inv_mul(&self, other: &SE3) -> SE3 {
        SE3 { rotation: m3tm3(&self.rotation, &other.rotation), translation: m3tv(&self.rotation, &(other.translation - self.translation)) }
    }

    /// Image of a point.
    #[inline]
    pub fn act_point(&self, p: &Vec3) -> Vec3 {
        m3v(&self.rotation, p) + self.translation
    }

    /// Pre-image of a point.
    #[inline]
    pub fn act_inv_point(&self, p: &Vec3) -> Vec3 {
        m3tv(&self.rotation, &(p - self.translation))
    }

    /// Moves a motion from the child frame to the parent frame.
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let w = m3v(&self.rotation, &m.angular);
        Motion { linear: m3v(&self.rotation, &m.linear) + cross(&self.translation, &w), angular: w }
    }

    /// Moves a motion from the parent frame to the child frame.
    #[inline]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        Motion { linear: m3tv(&self.rotation, &(m.linear - cross(&self.translation, &m.angular))), angular: m3tv(&self.rotation, &m.angular) }
    }

    /// Moves a force from the child frame to the parent frame.
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = m3v(&self.rotation, &f.linear);
        Force { linear: lin, angular: m3v(&self.rotation, &f.angular) + cross(&self.translation, &lin) }
    }

    /// Moves a force from the parent frame to the child frame.
    #[inline]
    pub fn act_inv_force(&self, f: &Force) -> Force {
        Force { linear: m3tv(&self.rotation, &f.linear), angular: m3tv(&self.rotation, &(f.angular - cross(&self.translation, &f.linear))) }
    }

    /// Expresses a rigid inertia given in the child frame in the parent frame.
    #[inline(always)]
    pub fn act_inertia(&self, y: &Inertia) -> Inertia {
        Inertia { mass: y.mass, lever: self.act_point(&y.lever), inertia: m3_congruence_sym(&self.rotation, &y.inertia) }
    }

    /// The 6x6 action matrix on motions, `[[R, [p]x R], [0, R]]`.
    pub fn action_matrix(&self) -> Mat6 {
        let mut m = Mat6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&self.translation) * self.rotation));
        m
    }

    /// The 6x6 action matrix on forces, `[[R, 0], [[p]x R, R]]`.
    pub fn dual_action_matrix(&self) -> Mat6 {
        let mut m = Mat6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(skew(&self.translation) * self.rotation));
        m
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.iter().chain(self.translation.iter()).all(|x| x.is_finite())
    }
}

/// Spatial velocity or acceleration `[linear; angular]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Motion {
    /// Linear part.
    pub linear: Vec3,
    /// Angular part.
    pub angular: Vec3,
}

impl Motion {
    /// The zero motion.
    #[inline]
    pub fn zero() -> Self {
        Self { linear: Vec3::zeros(), angular: Vec3::zeros() }
    }

    /// Builds a motion from its parts.
    #[inline]
    pub fn new(linear: Vec3, angular: Vec3) -> Self {
        Self { linear, angular }
    }

    /// From a `[linear; angular]` slice of length 6.
    #[inline]
    pub fn from_slice(s: &[f64]) -> Self {
        Self { linear: Vec3::new(s[0], s[1], s[2]), angular: Vec3::new(s[3], s[4], s[5]) }
    }

    /// Writes `[linear; angular]` into a slice of length 6.
    #[inline]
    pub fn write(&self, s: &mut [f64]) {
        s[0] = self.linear.x;
        s[1] = self.linear.y;
        s[2] = self.linear.z;
        s[3] = self.angular.x;
        s[4] = self.angular.y;
        s[5] = self.angular.z;
    }

    /// As a 6-vector.
    #[inline]
    pub fn to_vector(&self) -> Vec6 {
        Vec6::new(self.linear.x, self.linear.y, self.linear.z, self.angular.x, self.angular.y, self.angular.z)
    }

    /// From `[linear; angular]`.
    #[inline(always)]
    pub fn from_array(s: &[f64; 6]) -> Self {
        Self { linear: Vec3::new(s[0], s[1], s[2]), angular: Vec3::new(s[3], s[4], s[5]) }
    }

    /// As `[linear; angular]`.
    #[inline(always)]
    pub fn to_array(&self) -> [f64; 6] {
        [self.linear.x, self.linear.y, self.linear.z, self.angular.x, self.angular.y, self.angular.z]
    }

    /// From a 6-vector.
    #[inline]
    pub fn from_vector(v: &Vec6) -> Self {
        Self::from_slice(v.as_slice())
    }

    /// Motion cross product `self x m` (spatial acceleration of a moving frame).
    #[inline]
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion { linear: cross(&self.angular, &m.linear) + cross(&self.linear, &m.angular), angular: cross(&self.angular, &m.angular) }
    }

    /// Dual cross product `self x* f`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force { linear: cross(&self.angular, &f.linear), angular: cross(&self.angular, &f.angular) + cross(&self.linear, &f.linear) }
    }

    /// Scaled copy.
    #[inline]
    pub fn scale(&self, s: f64) -> Motion {
        Motion { linear: self.linear * s, angular: self.angular * s }
    }

    /// The 6x6 matrix of `m -> self x m`.
    pub fn action_matrix(&self) -> Mat6 {
        let mut out = Mat6::zeros();
        let wx = skew(&self.angular);
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&wx);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&wx);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&self.linear));
        out
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline]
    fn add(self, o: Motion) -> Motion {
        Motion { linear: self.linear + o.linear, angular: self.angular + o.angular }
    }
}
impl std::ops::AddAssign for Motion {
    #[inline]
    fn add_assign(&mut self, o: Motion) {
        self.linear += o.linear;
        self.angular += o.angular;
    }
}
impl std::ops::Sub for Motion {
    type Output = Motion;
    #[inline]
    fn sub(self, o: Motion) -> Motion {
        Motion { linear: self.linear - o.linear, angular: self.angular - o.angular }
    }
}
impl std::ops::SubAssign for Motion {
    #[inline]
    fn sub_assign(&mut self, o: Motion) {
        self.linear -= o.linear;
        self.angular -= o.angular;
    }
}
impl std::ops::Neg for Motion {
    type Output = Motion;
    #[inline]
    fn neg(self) -> Motion {
        Motion { linear: -self.linear, angular: -self.angular }
    }
}

/// Spatial force (wrench) `[linear; angular]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Force {
    /// Force.
    pub linear: Vec3,
    /// Torque.
    pub angular: Vec3,
}

impl Force {
    /// The zero force.
    #[inline]
    pub fn zero() -> Self {
        Self { linear: Vec3::zeros(), angular: Vec3::zeros() }
    }

    /// Builds a force from its parts.
    #[inline]
    pub fn new(linear: Vec3, angular: Vec3) -> Self {
        Self { linear, angular }
    }

    /// From a `[linear; angular]` slice of length 6.
    #[inline]
    pub fn from_slice(s: &[f64]) -> Self {
        Self { linear: Vec3::new(s[0], s[1], s[2]), angular: Vec3::new(s[3], s[4], s[5]) }
    }

    /// Writes `[linear; angular]` into a slice of length 6.
    #[inline]
    pub fn write(&self, s: &mut [f64]) {
        s[0] = self.linear.x;
        s[1] = self.linear.y;
        s[2] = self.linear.z;
        s[3] = self.angular.x;
        s[4] = self.angular.y;
        s[5] = self.angular.z;
    }

    /// As a 6-vector.
    #[inline]
    pub fn to_vector(&self) -> Vec6 {
        Vec6::new(self.linear.x, self.linear.y, self.linear.z, self.angular.x, self.angular.y, self.angular.z)
    }

    /// From `[linear; angular]`.
    #[inline(always)]
    pub fn from_array(s: &[f64; 6]) -> Self {
        Self { linear: Vec3::new(s[0], s[1], s[2]), angular: Vec3::new(s[3], s[4], s[5]) }
    }

    /// As `[linear; angular]`.
    #[inline(always)]
    pub fn to_array(&self) -> [f64; 6] {
        [self.linear.x, self.linear.y, self.linear.z, self.angular.x, self.angular.y, self.angular.z]
    }

    /// Power `f . m`.
    #[inline]
    pub fn dot(&self, m: &Motion) -> f64 {
        self.linear.dot(&m.linear) + self.angular.dot(&m.angular)
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline]
    fn add(self, o: Force) -> Force {
        Force { linear: self.linear + o.linear, angular: self.angular + o.angular }
    }
}
impl std::ops::AddAssign for Force {
    #[inline]
    fn add_assign(&mut self, o: Force) {
        self.linear += o.linear;
        self.angular += o.angular;
    }
}
impl std::ops::Sub for Force {
    type Output = Force;
    #[inline]
    fn sub(self, o: Force) -> Force {
        Force { linear: self.linear - o.linear, angular: self.angular - o.angular }
    }
}
impl std::ops::SubAssign for Force {
    #[inline]
    fn sub_assign(&mut self, o: Force) {
        self.linear -= o.linear;
        self.angular -= o.angular;
    }
}
impl std::ops::Neg for Force {
    type Output = Force;
    #[inline]
    fn neg(self) -> Force {
        Force { linear: -self.linear, angular: -self.angular }
    }
}

/// Rigid-body spatial inertia: mass, centre of mass (`lever`) and rotational inertia about the
/// centre of mass, all in the frame it is expressed in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass.
    pub mass: f64,
    /// Centre of mass.
    pub lever: Vec3,
    /// Rotational inertia about the centre of mass (symmetric).
    pub inertia: Mat3,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// The zero inertia.
    #[inline]
    pub fn zero() -> Self {
        Self { mass: 0.0, lever: Vec3::zeros(), inertia: Mat3::zeros() }
    }

    /// Builds an inertia from mass, centre of mass and inertia about the centre of mass.
    pub fn new(mass: f64, lever: Vec3, inertia: Mat3) -> Self {
        Self { mass, lever, inertia }
    }

    /// True when mass, lever and inertia are all exactly zero.
    pub fn is_zero(&self) -> bool {
        self.mass == 0.0 && self.lever.iter().all(|x| *x == 0.0) && self.inertia.iter().all(|x| *x == 0.0)
    }

    /// `f = Y v`.
    #[inline(always)]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        let lin = (v.linear - cross(&self.lever, &v.angular)) * self.mass;
        Force { linear: lin, angular: m3v(&self.inertia, &v.angular) + cross(&self.lever, &lin) }
    }

    /// `self += other` (parallel-axis theorem), as Pinocchio's `Inertia::operator+=`.
    #[inline(always)]
    pub fn add_assign(&mut self, other: &Inertia) {
        let mab = self.mass + other.mass;
        let mab_inv = 1.0 / mab.max(f64::EPSILON);
        let ab = self.lever - other.lever;
        let k = self.mass * other.mass * mab_inv;
        self.lever = (self.lever * self.mass + other.lever * other.mass) * mab_inv;
        // I += I_o - k [ab]x^2 = I_o + k (|ab|^2 I - ab ab^T)
        let d = k * ab.dot(&ab);
        let kab = ab * k;
        let s = self.inertia.as_mut_slice();
        let o = other.inertia.as_slice();
        s[0] += o[0] + d - kab.x * ab.x;
        s[4] += o[4] + d - kab.y * ab.y;
        s[8] += o[8] + d - kab.z * ab.z;
        let (xy, xz, yz) = (kab.x * ab.y, kab.x * ab.z, kab.y * ab.z);
        s[1] += o[1] - xy;
        s[3] += o[3] - xy;
        s[2] += o[2] - xz;
        s[6] += o[6] - xz;
        s[5] += o[5] - yz;
        s[7] += o[7] - yz;
        self.mass = mab;
    }

    /// Sum of two inertias expressed in the same frame (parallel-axis theorem).
    pub fn add(&self, other: &Inertia) -> Inertia {
        let eps = f64::EPSILON;
        let mab = self.mass + other.mass;
        let mab_inv = 1.0 / mab.max(eps);
        let ab = self.lever - other.lever;
        let lever = (self.lever * self.mass + other.lever * other.mass) * mab_inv;
        let k = self.mass * other.mass * mab_inv;
        let s = skew(&ab);
        Inertia { mass: mab, lever, inertia: self.inertia + other.inertia - s * s * k }
    }

    /// The 6x6 matrix `[[m I, -m [c]x], [m [c]x, I_c - m [c]x^2]]`.
    pub fn matrix(&self) -> Mat6 {
        let mut out = Mat6::zeros();
        let mc = skew(&self.lever) * self.mass;
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Mat3::identity() * self.mass));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-mc));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&mc);
        let cx = skew(&self.lever);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&(self.inertia - cx * cx * self.mass));
        out
    }

    /// Time derivative `d/dt (Y)` of a world inertia moving with velocity `v`, combined with the
    /// cross operator, as Pinocchio's `Inertia::variation`: `v x* Y - Y v x`.
    pub fn variation(&self, v: &Motion) -> Mat6 {
        let y = self.matrix();
        let vx = v.action_matrix();
        // v x* = -(v x)^T
        -(vx.transpose() * y) - y * vx
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.mass.is_finite() && self.lever.iter().all(|x| x.is_finite()) && self.inertia.iter().all(|x| x.is_finite())
    }
}

/// Pinocchio's `doYcrb` for a world-frame inertia `Y` moving with velocity `v` and momentum
/// `h = Y v`: `v x* Y - Y v x` plus the force cross matrix of `h`. In block form it is
/// `[[0, -2 [h_lin]x], [0, aa]]` (its linear-linear and angular-linear blocks vanish), so only
/// `h_lin` and the angular-angular block are stored; sums over a subtree stay in this form.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct InertiaVariation {
    /// Linear momentum `h_lin`.
    pub hl: Vec3,
    /// Angular-angular block.
    pub aa: Mat3,
}

impl InertiaVariation {
    /// The variation of `y` moving with `v`, with momentum `h = y v`.
    #[inline(always)]
    pub fn new(y: &Inertia, v: &Motion, h: &Force) -> Self {
        let (vl, w) = (&v.linear, &v.angular);
        // first moment and rotational inertia about the origin
        let hh = &(y.lever * y.mass);
        let i = &{
            let c = &y.lever;
            let d = hh.dot(c);
            let mut i = y.inertia;
            let s = i.as_mut_slice();
            s[0] += d - hh.x * c.x;
            s[4] += d - hh.y * c.y;
            s[8] += d - hh.z * c.z;
            let (xy, xz, yz) = (hh.x * c.y, hh.x * c.z, hh.y * c.z);
            s[1] -= xy;
            s[3] -= xy;
            s[2] -= xz;
            s[6] -= xz;
            s[5] -= yz;
            s[7] -= yz;
            i
        };
        // X = [w]x I_o;  [w]x I_o - I_o [w]x = X + X^T (I_o symmetric)
        let x0 = cross(w, &m3col(i, 0));
        let x1 = cross(w, &m3col(i, 1));
        let x2 = cross(w, &m3col(i, 2));
        let d = 2.0 * vl.dot(hh);
        let ha = &h.angular;
        // aa = X + X^T - (h vl^T + vl h^T) + 2 (vl . h) I - [ha]x
        let e = |xr: f64, xc: f64, a: usize, b: usize| xr + xc - (hh[a] * vl[b] + vl[a] * hh[b]);
        let a00 = e(x0.x, x0.x, 0, 0) + d;
        let a11 = e(x1.y, x1.y, 1, 1) + d;
        let a22 = e(x2.z, x2.z, 2, 2) + d;
        let s01 = e(x1.x, x0.y, 0, 1);
        let s02 = e(x2.x, x0.z, 0, 2);
        let s12 = e(x2.y, x1.z, 1, 2);
        // -[ha]x = [[0, ha.z, -ha.y], [-ha.z, 0, ha.x], [ha.y, -ha.x, 0]]
        let aa = Mat3::new(a00, s01 + ha.z, s02 - ha.y, s01 - ha.z, a11, s12 + ha.x, s02 + ha.y, s12 - ha.x, a22);
        Self { hl: h.linear, aa }
    }

    /// `dY x` for a motion-like `x`.
    #[inline(always)]
    pub fn mul_motion(&self, x: &Motion) -> Force {
        Force { linear: cross(&self.hl, &x.angular) * -2.0, angular: m3v(&self.aa, &x.angular) }
    }

    /// Angular part of `x^T dY` (its linear part is zero).
    #[inline(always)]
    pub fn tr_mul_angular(&self, x: &Motion) -> Vec3 {
        cross(&self.hl, &x.linear) * 2.0 + m3tv(&self.aa, &x.angular)
    }

    /// `self += o`.
    #[inline(always)]
    pub fn add_assign(&mut self, o: &InertiaVariation) {
        self.hl += o.hl;
        self.aa += o.aa;
    }

    /// As a full 6x6 matrix.
    pub fn matrix(&self) -> Mat6 {
        let mut out = Mat6::zeros();
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&self.hl) * -2.0));
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.aa);
        out
    }
}

/// Symmetric 6x6 articulated-body inertia stored by blocks: `[[a, b], [b^T, d]]` with `a` acting
/// on linear velocity and `d` on angular velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArticulatedInertia {
    /// Linear-linear block (symmetric).
    pub a: Mat3,
    /// Linear-angular block.
    pub b: Mat3,
    /// Angular-angular block (symmetric).
    pub d: Mat3,
}

impl Default for ArticulatedInertia {
    fn default() -> Self {
        Self { a: Mat3::zeros(), b: Mat3::zeros(), d: Mat3::zeros() }
    }
}

impl ArticulatedInertia {
    /// From a rigid inertia.
    #[inline]
    pub fn from_inertia(y: &Inertia) -> Self {
        let cx = skew(&y.lever);
        let mcx = cx * y.mass;
        Self { a: Mat3::identity() * y.mass, b: -mcx, d: y.inertia - cx * mcx }
    }

    /// `f = I v`.
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        Force { linear: self.a * v.linear + self.b * v.angular, angular: self.b.tr_mul(&v.linear) + self.d * v.angular }
    }

    /// Expresses an inertia given in the child frame of `m` in its parent frame:
    /// `X^-T I X^-1` with `X` the motion action of `m`.
    #[inline(always)]
    pub fn transformed(&self, m: &SE3) -> Self {
        let r = &m.rotation;
        let a = r * self.a * r.transpose();
        let b = r * self.b * r.transpose();
        let d = r * self.d * r.transpose();
        let p = skew(&m.translation);
        let ap = a * p;
        let b_new = b - ap;
        // d' = d - b^T P + P b - P a P
        let bt_p = b.tr_mul(&p);
        let d_new = d - bt_p + p * b - p * ap;
        Self { a, b: b_new, d: d_new }
    }

    /// `self += other`.
    #[inline]
    pub fn add_assign(&mut self, o: &ArticulatedInertia) {
        self.a += o.a;
        self.b += o.b;
        self.d += o.d;
    }

    /// As a full 6x6 matrix.
    pub fn matrix(&self) -> Mat6 {
        let mut out = Mat6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.a);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&self.b);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&self.b.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.d);
        out
    }

    /// From a full symmetric 6x6 matrix.
    pub fn from_matrix(m: &Mat6) -> Self {
        Self { a: m.fixed_view::<3, 3>(0, 0).into_owned(), b: m.fixed_view::<3, 3>(0, 3).into_owned(), d: m.fixed_view::<3, 3>(3, 3).into_owned() }
    }
}

#[inline]
fn taylor_precision(degree: i32) -> f64 {
    f64::EPSILON.powf(1.0 / (degree as f64 + 1.0))
}

/// Rotation matrix of the rotation vector `v` (Rodrigues).
pub fn exp3(v: &Vec3) -> Mat3 {
    let eps = f64::EPSILON;
    let t2 = v.norm_squared() + eps * eps;
    let t = t2.sqrt();
    let (st, ct) = t.sin_cos();
    let prec = taylor_precision(3);
    let (alpha_vxvx, alpha_vx, diag) = if t > prec { ((1.0 - ct) / t2, st / t, ct) } else { (0.5 - t2 / 24.0, 1.0 - t2 / 6.0, 1.0 - t2 / 2.0) };
    let mut res = v * v.transpose() * alpha_vxvx;
    res[(0, 1)] -= alpha_vx * v[2];
    res[(1, 0)] += alpha_vx * v[2];
    res[(0, 2)] += alpha_vx * v[1];
    res[(2, 0)] -= alpha_vx * v[1];
    res[(1, 2)] -= alpha_vx * v[0];
    res[(2, 1)] += alpha_vx * v[0];
    for k in 0..3 {
        res[(k, k)] += diag;
    }
    res
}

fn renormalize_rotation(r: &Mat3) -> Mat3 {
    let c0 = r.column(0) / r.column(0).norm();
    let c1 = r.column(1) / r.column(1).norm();
    let c2 = c0.cross(&c1);
    let c0 = c1.cross(&c2);
    Mat3::from_columns(&[c0, c1, c2])
}

fn compute_theta_axis(i0: usize, val: f64, r: &Mat3) -> (f64, Vec3) {
    let eps = f64::EPSILON;
    let i1 = (i0 + 1) % 3;
    let i2 = (i0 + 2) % 3;
    let sign = if r[(i2, i1)] >= r[(i1, i2)] { 1.0 } else { -1.0 };
    let s = (val + eps + eps * eps).sqrt() * sign;
    let mut axis = Vec3::zeros();
    axis[i0] = s / 2.0;
    axis[i1] = 1.0 / (2.0 * s) * (r[(i1, i0)] + r[(i0, i1)]);
    axis[i2] = 1.0 / (2.0 * s) * (r[(i2, i0)] + r[(i0, i2)]);
    let w = 1.0 / (2.0 * s) * (r[(i2, i1)] - r[(i1, i2)]);
    let n = axis.norm();
    let angle = 2.0 * n.atan2(w);
    (angle, axis / n)
}

/// Rotation vector of a rotation matrix and its angle in `[0, pi]`.
pub fn log3_theta(r: &Mat3) -> (Vec3, f64) {
    let eps = f64::EPSILON;
    let rn = renormalize_rotation(r);
    let tr = rn.trace();
    let cos_value = (tr - 1.0) / 2.0;
    let prec = taylor_precision(2);
    let theta_nominal = if tr <= 3.0 - prec {
        if tr >= -1.0 + prec {
            cos_value.acos()
        } else {
            std::f64::consts::PI - (2.0 * (1.0 - cos_value) + eps * eps).sqrt()
        }
    } else {
        (2.0 * (1.0 - cos_value) + eps * eps).sqrt()
    };
    if cos_value >= -1.0 + prec {
        let anti = unskew(&rn);
        let n2 = anti.norm_squared();
        let t = if theta_nominal >= prec { theta_nominal / theta_nominal.sin() } else { 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0 };
        (anti * t, theta_nominal)
    } else {
        let d = rn.diagonal();
        let val = Vec3::new(2.0 * d[0] - tr + 1.0, 2.0 * d[1] - tr + 1.0, 2.0 * d[2] - tr + 1.0);
        let k = if val[0] >= val[1] {
            if val[0] >= val[2] {
                0
            } else {
                2
            }
        } else if val[1] >= val[2] {
            1
        } else {
            2
        };
        let (theta, axis) = compute_theta_axis(k, val[k], &rn);
        (axis * theta, theta)
    }
}

/// Rotation vector of a rotation matrix.
pub fn log3(r: &Mat3) -> Vec3 {
    log3_theta(r).0
}

/// Right Jacobian of [`exp3`].
pub fn jexp3(r: &Vec3) -> Mat3 {
    let n2 = r.norm_squared();
    let n = n2.sqrt();
    let prec = taylor_precision(3);
    let (a, b, c) = if n < prec {
        (1.0 - n2 / 6.0, -0.5 - n2 / 24.0, 1.0 / 6.0 - n2 / 120.0)
    } else {
        let (sn, cn) = n.sin_cos();
        let a = sn / n;
        (a, -(1.0 - cn) / n2, (1.0 - a) / n2)
    };
    let mut j = r * r.transpose() * c;
    for k in 0..3 {
        j[(k, k)] += a;
    }
    j[(0, 1)] += -b * r[2];
    j[(1, 0)] += b * r[2];
    j[(0, 2)] += b * r[1];
    j[(2, 0)] += -b * r[1];
    j[(1, 2)] += -b * r[0];
    j[(2, 1)] += b * r[0];
    j
}

/// Right Jacobian of [`log3`], given `theta` and `log = log3(R)`.
pub fn jlog3_from(theta: f64, log: &Vec3) -> Mat3 {
    let (st, ct) = theta.sin_cos();
    let st_1mct = st / (1.0 - ct);
    let prec = taylor_precision(3);
    let (alpha, diag) = if theta < prec {
        (1.0 / 12.0 + theta * theta / 720.0, 0.5 * (2.0 - theta * theta / 6.0))
    } else {
        (1.0 / (theta * theta) - st_1mct / (2.0 * theta), 0.5 * (theta * st_1mct))
    };
    let mut j = log * log.transpose() * alpha;
    for k in 0..3 {
        j[(k, k)] += diag;
    }
    add_skew(&(log * 0.5), &mut j);
    j
}

/// Right Jacobian of [`log3`].
pub fn jlog3(r: &Mat3) -> Mat3 {
    let (w, t) = log3_theta(r);
    jlog3_from(t, &w)
}

/// Exponential map of se(3).
pub fn exp6(nu: &Motion) -> SE3 {
    let eps = f64::EPSILON;
    let w = &nu.angular;
    let v = &nu.linear;
    let t2 = w.norm_squared() + eps * eps;
    let t = t2.sqrt();
    let (st, ct) = t.sin_cos();
    let inv_t2 = 1.0 / t2;
    let prec = taylor_precision(3);
    let (alpha_wxv, alpha_v, alpha_w, diag) = if t < prec {
        (0.5 - t2 / 24.0, 1.0 - t2 / 6.0, 1.0 / 6.0 - t2 / 120.0, 1.0 - t2 / 2.0)
    } else {
        let av = st / t;
        ((1.0 - ct) * inv_t2, av, (1.0 - av) * inv_t2, ct)
    };
    let trans = v * alpha_v + w * (alpha_w * w.dot(v)) + w.cross(v) * alpha_wxv;
    let mut rot = w * w.transpose() * alpha_wxv;
    rot[(0, 1)] -= alpha_v * w[2];
    rot[(1, 0)] += alpha_v * w[2];
    rot[(0, 2)] += alpha_v * w[1];
    rot[(2, 0)] -= alpha_v * w[1];
    rot[(1, 2)] -= alpha_v * w[0];
    rot[(2, 1)] += alpha_v * w[0];
    for k in 0..3 {
        rot[(k, k)] += diag;
    }
    SE3 { rotation: rot, translation: trans }
}

/// Logarithm map of SE(3).
pub fn log6(m: &SE3) -> Motion {
    let r = &m.rotation;
    let p = &m.translation;
    let anti = unskew(r);
    let t2 = anti.norm_squared();
    let tr = r.trace();
    let (w, theta) = log3_theta(r);
    let (st, ct) = theta.sin_cos();
    let (alpha, beta) = if tr >= 3.0 - taylor_precision(2) {
        (1.0 - t2 / 12.0 - t2 * t2 / 720.0, 1.0 / 12.0 + t2 / 720.0)
    } else {
        (theta * st / (2.0 * (1.0 - ct)), 1.0 / (theta * theta) - st / (2.0 * theta * (1.0 - ct)))
    };
    Motion { linear: p * alpha - w.cross(p) * 0.5 + w * (beta * w.dot(p)), angular: w }
}

/// Right Jacobian of [`log6`].
pub fn jlog6(m: &SE3) -> Mat6 {
    let p = &m.translation;
    let (w, t) = log3_theta(&m.rotation);
    let a = jlog3_from(t, &w);
    let t2 = t * t;
    let prec = taylor_precision(3);
    let (beta, beta_dot_over_theta) = if t < prec {
        (1.0 / 12.0 + t2 / 720.0, 1.0 / 360.0)
    } else {
        let tinv = 1.0 / t;
        let t2inv = tinv * tinv;
        let (st, ct) = t.sin_cos();
        let inv_2_2ct = 1.0 / (2.0 * (1.0 - ct));
        (t2inv - st * tinv * inv_2_2ct, -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct)
    };
    let wtp = w.dot(p);
    let v3 = w * (beta_dot_over_theta * wtp) - p * (t2 * beta_dot_over_theta + 2.0 * beta);
    let mut c = v3 * w.transpose() + w * p.transpose() * beta;
    for k in 0..3 {
        c[(k, k)] += wtp * beta;
    }
    add_skew(&(p * 0.5), &mut c);
    let b = c * a;
    let mut out = Mat6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&a);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b);
    out
}

/// Right Jacobian of [`exp6`].
pub fn jexp6(nu: &Motion) -> Mat6 {
    let v = &nu.linear;
    let w = &nu.angular;
    let t2 = w.norm_squared();
    let t = t2.sqrt();
    let prec = taylor_precision(3);
    let (beta, beta_dot_over_theta) = if t < prec {
        (1.0 / 12.0 + t2 / 720.0, 1.0 / 360.0)
    } else {
        let tinv = 1.0 / t;
        let t2inv = tinv * tinv;
        let (st, ct) = t.sin_cos();
        let inv_2_2ct = 1.0 / (2.0 * (1.0 - ct));
        (t2inv - st * tinv * inv_2_2ct, -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct)
    };
    let je = jexp3(w);
    let p = je.tr_mul(v);
    let wtp = w.dot(&p);
    let mut j = skew(&(p * 0.5)) + w * w.transpose() * (beta_dot_over_theta * wtp) - p * w.transpose() * (t2 * beta_dot_over_theta + 2.0 * beta)
        + w * p.transpose() * beta;
    for k in 0..3 {
        j[(k, k)] += wtp * beta;
    }
    let mut out = Mat6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&je);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&je);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(je * j)));
    out
}

/// Unit quaternion `(x, y, z, w)` to rotation matrix (no normalisation).
#[inline]
pub fn quat_to_matrix(x: f64, y: f64, z: f64, w: f64) -> Mat3 {
    let (tx, ty, tz) = (2.0 * x, 2.0 * y, 2.0 * z);
    let (twx, twy, twz) = (tx * w, ty * w, tz * w);
    let (txx, txy, txz) = (tx * x, ty * x, tz * x);
    let (tyy, tyz, tzz) = (ty * y, tz * y, tz * z);
    Mat3::new(1.0 - (tyy + tzz), txy - twz, txz + twy, txy + twz, 1.0 - (txx + tzz), tyz - twx, txz - twy, tyz + twx, 1.0 - (txx + tyy))
}

/// Rotation matrix to quaternion `(x, y, z, w)`, Eigen's algorithm (Shepperd).
pub fn matrix_to_quat(m: &Mat3) -> Quaternion<f64> {
    let trace = m.trace();
    if trace > 0.0 {
        let mut t = (trace + 1.0).sqrt();
        let w = 0.5 * t;
        t = 0.5 / t;
        Quaternion::new(w, (m[(2, 1)] - m[(1, 2)]) * t, (m[(0, 2)] - m[(2, 0)]) * t, (m[(1, 0)] - m[(0, 1)]) * t)
    } else {
        let mut i = 0;
        if m[(1, 1)] > m[(0, 0)] {
            i = 1;
        }
        if m[(2, 2)] > m[(i, i)] {
            i = 2;
        }
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        let mut t = (m[(i, i)] - m[(j, j)] - m[(k, k)] + 1.0).sqrt();
        let mut c = [0.0; 3];
        c[i] = 0.5 * t;
        t = 0.5 / t;
        let w = (m[(k, j)] - m[(j, k)]) * t;
        c[j] = (m[(j, i)] + m[(i, j)]) * t;
        c[k] = (m[(k, i)] + m[(i, k)]) * t;
        Quaternion::new(w, c[0], c[1], c[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rand_vec(seed: &mut u64) -> Vec3 {
        let mut next = || {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        Vec3::new(next(), next(), next())
    }

    #[test]
    fn exp_log_roundtrip() {
        let mut s = 7u64;
        for _ in 0..200 {
            let w = rand_vec(&mut s) * 2.0;
            let v = rand_vec(&mut s);
            let m = exp6(&Motion::new(v, w));
            let l = log6(&m);
            assert!((l.angular - w).norm() < 1e-10);
            assert!((l.linear - v).norm() < 1e-10);
            assert!((log3(&exp3(&w)) - w).norm() < 1e-10);
        }
    }

    #[test]
    fn jlog6_matches_finite_differences() {
        let mut s = 11u64;
        for _ in 0..50 {
            let m = exp6(&Motion::new(rand_vec(&mut s), rand_vec(&mut s) * 2.0));
            let j = jlog6(&m);
            let h = 1e-6;
            for k in 0..6 {
                let mut d = Vec6::zeros();
                d[k] = h;
                let mp = m.mul(&exp6(&Motion::from_vector(&d)));
                d[k] = -h;
                let mm = m.mul(&exp6(&Motion::from_vector(&d)));
                let col = (log6(&mp).to_vector() - log6(&mm).to_vector()) / (2.0 * h);
                assert!((col - j.column(k)).norm() < 1e-7, "col {k}");
            }
            // Jexp6 * Jlog6(exp6) = I
            let nu = log6(&m);
            let prod = jexp6(&nu) * jlog6(&m);
            assert!((prod - Mat6::identity()).norm() < 1e-9);
        }
    }

    #[test]
    fn articulated_transform_matches_matrix_form() {
        let mut s = 3u64;
        for _ in 0..20 {
            let m = exp6(&Motion::new(rand_vec(&mut s), rand_vec(&mut s)));
            let y = Inertia::new(2.0, rand_vec(&mut s), Mat3::new(1.0, 0.1, 0.0, 0.1, 2.0, 0.2, 0.0, 0.2, 3.0));
            let ia = ArticulatedInertia::from_inertia(&y);
            let t = ia.transformed(&m).matrix();
            let x_inv = m.inverse().action_matrix();
            let expected = x_inv.transpose() * y.matrix() * x_inv;
            assert!((t - expected).norm() < 1e-10);
            let yr = m.act_inertia(&y).matrix();
            assert!((yr - expected).norm() < 1e-10);
        }
    }

    #[test]
    fn quaternion_roundtrip() {
        let mut s = 5u64;
        for _ in 0..100 {
            let r = exp3(&(rand_vec(&mut s) * 3.0));
            let q = matrix_to_quat(&r);
            let back = quat_to_matrix(q.i, q.j, q.k, q.w);
            assert!((back - r).norm() < 1e-12);
        }
    }
}
