//! Locomotion residuals of the thesis' trajectory-free walking (Chap. 6) and walking (Chap. 5):
//! foot height (6.1), high-fly on flat ground (6.2), high-fly over a sigmoid height map
//! (6.8)-(6.12) and the local CoP regularisation (5.5).

use super::collision::add_point_jacobian_row;
use super::frame::frame_placement;
use super::{check_frame, Dependencies, Knot, Reference, ResidualCache, ResidualData, ResidualModel};
use crate::error::{check_vec, MpcError, Result};
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::{frame_acceleration_derivatives, frame_velocity, FrameAccelerationDerivatives, FrameIndex, Model, Motion, ReferenceFrame};

/// `r = z_frame(q) - z_ref`, the height of a frame above the ground (thesis (6.1), used with the
/// log activation `a_L`). Reference: `[z_ref]`.
#[derive(Debug)]
pub struct ResidualFootHeight {
    frame: FrameIndex,
    zref: Reference,
}

impl ResidualFootHeight {
    /// Height of `frame` above `z_ref` (world).
    pub fn new(model: &Model, frame: FrameIndex, z_ref: f64) -> Result<Self> {
        check_frame(model, frame)?;
        check_vec("ground height", &[z_ref], 1)?;
        Ok(Self { frame, zref: Reference::new(vec![z_ref]) })
    }
}

impl ResidualModel for ResidualFootHeight {
    fn nr(&self) -> usize {
        1
    }
    fn kind(&self) -> &'static str {
        "foot_height"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let m = frame_placement(k.model, k.pin, self.frame);
        d.r[0] = m.translation.z - self.zref.with(|z| z[0]);
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        d.rx.as_mut_slice().fill(0.0);
        let m = frame_placement(k.model, k.pin, self.frame);
        let joint = k.model.frames[self.frame].parent_joint;
        add_point_jacobian_row(k.model, k.pin, joint, &m.translation, &Vec3::z(), 1.0, &mut d.rx, 0);
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.zref.set(reference, "ground height")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.zref.get())
    }
}

/// The height map under a high-fly residual.
#[derive(Clone, Copy, Debug, PartialEq)]
enum HeightMap {
    /// Flat ground: `dz = z - z0` (signed).
    Flat,
    /// Sigmoid step along a horizontal direction: `dz = |z - z0 - s(xi)|`, or with `one_sided`
    /// `dz = max(z - z0 - s(xi), 0)`.
    Sigmoid {
        /// Unit horizontal direction of the step (world x, y).
        dir: [f64; 2],
        /// Base height of the sigmoid.
        z0: f64,
        /// Below the sigmoid counts as on it (full penalty on horizontal speed).
        one_sided: bool,
    },
}

/// Numerically safe logistic function.
#[inline]
fn logistic(a: f64) -> f64 {
    if a >= 0.0 {
        1.0 / (1.0 + (-a).exp())
    } else {
        let e = a.exp();
        e / (1.0 + e)
    }
}

/// The sigmoid height map of thesis (6.8): `s(x) = h / (1 + exp(-(x - x_h) / w))` and its
/// derivative `s'(x) = s (h - s) / (w h)` (written `h sigma (1 - sigma) / w`, defined for h = 0).
pub fn sigmoid_height(x: f64, h: f64, x_h: f64, w: f64) -> (f64, f64) {
    let sig = logistic((x - x_h) / w);
    (h * sig, h * sig * (1.0 - sig) / w)
}

/// High-fly residuals `r = v_xy(x) exp(-gamma dz(x))`: the horizontal (world x, y) velocity of a
/// frame's origin weighted by its clearance `dz` above a height map.
///
/// * [`ResidualHighFly::flat`] (thesis (6.2)): `dz = z - z0`; reference `[z0]`.
/// * [`ResidualHighFly::sigmoid`] (thesis (6.12)): `dz = |z - z0 - s(xi)|` with the sigmoid
///   `s` of (6.8) along the horizontal direction `dir` (`xi = dir . p_xy`); reference
///   `[h, x_h, w]` (the thesis updates it at every double support from the next contact:
///   `h = r_z* + 0.03`, `x_h = r_x* - 0.16`, `w = 0.01`). With `h = 0` and a foot above the
///   ground it is the flat form.
///
/// Used with the quadratic activation this is `|v_xy exp(-gamma dz)|^2` (in Crocoddyl's 1/2
/// convention). Jacobians (exact, `E = exp(-gamma dz)`):
/// `dr/dq = E dv_xy/dq - gamma r (d dz/dq)^T`, `dr/dv = E J_xy` with `J` the
/// LOCAL_WORLD_ALIGNED frame Jacobian and `dv_xy/dq` the true derivative of the world-aligned
/// velocity of the frame origin (`dv_o + dw x p + w x J_p`); for the sigmoid
/// `d dz/dq = sign(z - z0 - s) (J_z - s'(xi) (dir_x J_x + dir_y J_y))` (sign(0) = +1).
#[derive(Debug)]
pub struct ResidualHighFly {
    frame: FrameIndex,
    gamma: f64,
    map: HeightMap,
    params: Reference,
}

impl ResidualHighFly {
    /// Flat ground at height `z0` (thesis (6.2), gamma = 300).
    pub fn flat(model: &Model, frame: FrameIndex, gamma: f64, z0: f64) -> Result<Self> {
        check_frame(model, frame)?;
        Self::check_gamma(gamma)?;
        check_vec("ground height", &[z0], 1)?;
        Ok(Self { frame, gamma, map: HeightMap::Flat, params: Reference::new(vec![z0]) })
    }

    /// A sigmoid step of height `h`, half-height abscissa `x_h` and width `w` (> 0) along the
    /// unit horizontal direction `dir` (default world x), on a base at height `z0` (thesis
    /// (6.8)-(6.12)).
    #[allow(clippy::too_many_arguments)]
    pub fn sigmoid(model: &Model, frame: FrameIndex, gamma: f64, h: f64, x_h: f64, w: f64, dir: [f64; 2], z0: f64) -> Result<Self> {
        check_frame(model, frame)?;
        Self::check_gamma(gamma)?;
        check_vec("sigmoid parameters [h, x_h, w]", &[h, x_h, w], 3)?;
        check_vec("sigmoid direction", &dir, 2)?;
        check_vec("sigmoid base height", &[z0], 1)?;
        Self::check_width(w)?;
        let n = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        if !(n > 1e-12) {
            return Err(MpcError::InvalidArgument("the sigmoid direction must be a non-zero horizontal vector".into()));
        }
        Ok(Self { frame, gamma, map: HeightMap::Sigmoid { dir: [dir[0] / n, dir[1] / n], z0, one_sided: false }, params: Reference::new(vec![h, x_h, w]) })
    }

    /// The sigmoid form with `dz = max(z - z0 - s(xi), 0)`: a foot below the sigmoid pays the
    /// full horizontal-speed penalty instead of escaping it. (The thesis' `|z - z0 - s|` lets
    /// an optimal swing pass under the sigmoid at speed, through the stair's edge.) No effect
    /// on the flat form.
    pub fn one_sided(mut self) -> Self {
        if let HeightMap::Sigmoid { one_sided, .. } = &mut self.map {
            *one_sided = true;
        }
        self
    }

    fn check_gamma(gamma: f64) -> Result<()> {
        if gamma >= 0.0 && gamma.is_finite() {
            Ok(())
        } else {
            Err(MpcError::InvalidArgument(format!("the high-fly gamma must be finite and >= 0, got {gamma}")))
        }
    }

    fn check_width(w: f64) -> Result<()> {
        if w > 0.0 && w.is_finite() {
            Ok(())
        } else {
            Err(MpcError::InvalidArgument(format!("the sigmoid width w must be positive, got {w}")))
        }
    }

    /// `(dz, d dz / dz_frame, d dz / d xi)` at the frame position `p`.
    fn clearance(&self, p: &Vec3) -> (f64, f64, f64, [f64; 2]) {
        match self.map {
            HeightMap::Flat => {
                let z0 = self.params.with(|v| v[0]);
                (p.z - z0, 1.0, 0.0, [0.0, 0.0])
            }
            HeightMap::Sigmoid { dir, z0, one_sided } => {
                let (h, xh, w) = self.params.with(|v| (v[0], v[1], v[2]));
                let xi = dir[0] * p.x + dir[1] * p.y;
                let (s, ds) = sigmoid_height(xi, h, xh, w);
                let delta = p.z - z0 - s;
                if one_sided && delta < 0.0 {
                    return (0.0, 0.0, 0.0, dir);
                }
                let sg = if delta >= 0.0 { 1.0 } else { -1.0 };
                (delta.abs(), sg, -sg * ds, dir)
            }
        }
    }
}

impl ResidualModel for ResidualHighFly {
    fn nr(&self) -> usize {
        2
    }
    fn kind(&self) -> &'static str {
        match self.map {
            HeightMap::Flat => "high_fly",
            HeightMap::Sigmoid { .. } => "high_fly_sigmoid",
        }
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: false }
    }
    fn create_data(&self, model: &Model, nu: usize) -> ResidualData {
        let mut d = ResidualData::new(2, model.nv, nu);
        d.fd = Some(FrameAccelerationDerivatives::new(model));
        d
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let m = frame_placement(k.model, k.pin, self.frame);
        let v = frame_velocity(k.model, k.pin, self.frame, ReferenceFrame::LocalWorldAligned).unwrap_or(Motion::zero());
        let (dz, _, _, _) = self.clearance(&m.translation);
        let e = (-self.gamma * dz).exp();
        d.cache = ResidualCache::HeightWeight(e);
        d.r[0] = e * v.linear.x;
        d.r[1] = e * v.linear.y;
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let nv = k.model.nv;
        let m = frame_placement(k.model, k.pin, self.frame);
        let (_, dz_dz, dz_dxi, dir) = self.clearance(&m.translation);
        let e = match d.cache {
            ResidualCache::HeightWeight(e) => e,
            _ => 0.0,
        };
        let (r0, r1) = (d.r[0], d.r[1]);
        let Some(fd) = d.fd.as_mut() else { return };
        // WORLD derivatives (spatial velocity at the world origin), moved to the frame origin p:
        // the LWA linear velocity is v_o + w x p, so d/dq = dv_o + dw x p + w x J_p. (The LWA
        // blocks of `frame_acceleration_derivatives` follow Pinocchio, which omits w x J_p.)
        let _ = frame_acceleration_derivatives(k.model, k.pin, self.frame, ReferenceFrame::World, fd);
        let p = m.translation;
        let w = frame_velocity(k.model, k.pin, self.frame, ReferenceFrame::World).unwrap_or(Motion::zero()).angular;
        for c in 0..nv {
            let col = |mm: &nalgebra::DMatrix<f64>, r0: usize| Vec3::new(mm[(r0, c)], mm[(r0 + 1, c)], mm[(r0 + 2, c)]);
            let jp = col(&fd.a_da, 0) + col(&fd.a_da, 3).cross(&p);
            let dv = col(&fd.v_dq, 0) + col(&fd.v_dq, 3).cross(&p) + w.cross(&jp);
            let g = dz_dz * jp.z + dz_dxi * (dir[0] * jp.x + dir[1] * jp.y);
            d.rx[(0, c)] = e * dv.x - self.gamma * r0 * g;
            d.rx[(1, c)] = e * dv.y - self.gamma * r1 * g;
            d.rx[(0, nv + c)] = e * jp.x;
            d.rx[(1, nv + c)] = e * jp.y;
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        match self.map {
            HeightMap::Flat => self.params.set(reference, "ground height [z0]"),
            HeightMap::Sigmoid { .. } => {
                if reference.len() == 3 {
                    Self::check_width(reference[2])?;
                }
                self.params.set(reference, "sigmoid parameters [h, x_h, w]")
            }
        }
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.params.get())
    }
}

/// The local CoP regularisation of thesis (5.5): `r = (-tau_y, tau_x) / (W f_z)` for the 6D
/// contact on `frame` (LOCAL wrench `[f; tau]`), i.e. the local centre of pressure divided by the
/// foot half-width `W`. With the quadratic activation, `0.5 |r|^2 = 1/(2 W^2) (|tau_y/f_z|^2 +
/// |tau_x/f_z|^2)`. `f_z` is clamped below at `fz_min` (> 0) so the residual stays finite when a
/// contact unloads (the clamped part has no derivative). Zero when the contact is inactive.
#[derive(Debug)]
pub struct ResidualContactCoPRatio {
    frame: FrameIndex,
    w: f64,
    fz_min: f64,
}

impl ResidualContactCoPRatio {
    /// For the 6D contact on `frame`, half-width `w` (thesis W = 0.05 m), clamp `fz_min` (N).
    pub fn new(model: &Model, frame: FrameIndex, w: f64, fz_min: f64) -> Result<Self> {
        check_frame(model, frame)?;
        if !(w > 0.0 && w.is_finite()) {
            return Err(MpcError::InvalidArgument(format!("the CoP half-width W must be positive, got {w}")));
        }
        if !(fz_min > 0.0 && fz_min.is_finite()) {
            return Err(MpcError::InvalidArgument(format!("the CoP normal-force clamp must be positive, got {fz_min}")));
        }
        Ok(Self { frame, w, fz_min })
    }
}

impl ResidualModel for ResidualContactCoPRatio {
    fn nr(&self) -> usize {
        2
    }
    fn kind(&self) -> &'static str {
        "contact_cop_ratio"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: true }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        d.r.as_mut_slice().fill(0.0);
        let Some(view) = k.contacts else { return };
        let Some((off, dim, _)) = view.find(self.frame) else { return };
        if dim != 6 {
            return;
        }
        let l = &view.active.data.lambda;
        let fz = l[off + 2].max(self.fz_min);
        d.r[0] = -l[off + 4] / (self.w * fz);
        d.r[1] = l[off + 3] / (self.w * fz);
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        d.rx.as_mut_slice().fill(0.0);
        d.ru.as_mut_slice().fill(0.0);
        let Some(view) = k.contacts else { return };
        let Some((off, dim, _)) = view.find(self.frame) else { return };
        if dim != 6 {
            return;
        }
        let cd = &view.active.data;
        let l = &cd.lambda;
        let clamped = l[off + 2] < self.fz_min;
        let fz = l[off + 2].max(self.fz_min);
        let (tx, ty) = (l[off + 3], l[off + 4]);
        let inv = 1.0 / (self.w * fz);
        let kf = if clamped { 0.0 } else { 1.0 / fz };
        // r0 = -ty inv, r1 = tx inv; d inv = -inv dfz / fz.
        let nv = k.model.nv;
        let row = |dl: &nalgebra::DMatrix<f64>, c: usize| -> (f64, f64) {
            let dfz = dl[(off + 2, c)] * kf;
            let d0 = (-dl[(off + 4, c)] + ty * dfz) * inv;
            let d1 = (dl[(off + 3, c)] - tx * dfz) * inv;
            (d0, d1)
        };
        for c in 0..nv {
            let (a, b) = row(&cd.dlambda_dq, c);
            d.rx[(0, c)] = a;
            d.rx[(1, c)] = b;
            let (a, b) = row(&cd.dlambda_dv, c);
            d.rx[(0, nv + c)] = a;
            d.rx[(1, nv + c)] = b;
        }
        let o = view.actuation.offset();
        for c in 0..d.ru.ncols() {
            let (a, b) = row(&cd.dlambda_dtau, o + c);
            d.ru[(0, c)] = a;
            d.ru[(1, c)] = b;
        }
    }
}
