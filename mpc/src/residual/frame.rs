//! Frame residuals: translation, placement (SE3 log), rotation, velocity.

use super::{check_frame, Dependencies, Knot, Reference, ResidualCache, ResidualData, ResidualModel};
use crate::error::{check_vec, MpcError, Result};
use memmo_dynamics::spatial::{jlog3, jlog6, log3, log6, Mat3, Vec3};
use memmo_dynamics::{frame_jacobian, frame_velocity, FrameAccelerationDerivatives, FrameIndex, Model, Motion, ReferenceFrame, SE3};

/// The placement error a frame placement / rotation residual's `calc` kept (identity before
/// the first `calc`).
fn placement(d: &ResidualData) -> SE3 {
    match d.cache {
        ResidualCache::Placement(m) => m,
        _ => SE3::identity(),
    }
}

/// World placement of a frame from the joint placements.
#[inline]
pub(crate) fn frame_placement(model: &Model, pin: &memmo_dynamics::Data, frame: FrameIndex) -> SE3 {
    let f = &model.frames[frame];
    if f.parent_joint > 0 {
        pin.o_mi[f.parent_joint].mul(&f.placement)
    } else {
        f.placement
    }
}

/// LOCAL Jacobian of a frame into `d.jac` (needs the world joint Jacobians of calcDiff).
#[inline]
pub(crate) fn local_jacobian(k: &Knot<'_>, frame: FrameIndex, d: &mut ResidualData) {
    // The frame index was validated at construction and the data fit the model.
    let _ = frame_jacobian(k.model, k.pin, frame, ReferenceFrame::Local, &mut d.jac);
}

/// `r = p_frame(q) - p_ref` (Crocoddyl `ResidualModelFrameTranslation`).
#[derive(Debug)]
pub struct ResidualFrameTranslation {
    frame: FrameIndex,
    pref: Reference,
}

impl ResidualFrameTranslation {
    /// Translation of `frame` towards `pref` (world).
    pub fn new(model: &Model, frame: FrameIndex, pref: [f64; 3]) -> Result<Self> {
        check_frame(model, frame)?;
        check_vec("translation reference", &pref, 3)?;
        Ok(Self { frame, pref: Reference::new(pref.to_vec()) })
    }
    /// The frame.
    pub fn frame(&self) -> FrameIndex {
        self.frame
    }
}

impl ResidualModel for ResidualFrameTranslation {
    fn nr(&self) -> usize {
        3
    }
    fn kind(&self) -> &'static str {
        "frame_translation"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let m = frame_placement(k.model, k.pin, self.frame);
        self.pref.with(|p| {
            for (i, pi) in p.iter().enumerate().take(3) {
                d.r[i] = m.translation[i] - pi;
            }
        });
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        local_jacobian(k, self.frame, d);
        let r = frame_placement(k.model, k.pin, self.frame).rotation;
        let nv = k.model.nv;
        for c in 0..nv {
            let v = Vec3::new(d.jac[(0, c)], d.jac[(1, c)], d.jac[(2, c)]);
            let w = r * v;
            for i in 0..3 {
                d.rx[(i, c)] = w[i];
            }
        }
    }
    fn translation_target(&self) -> Option<(FrameIndex, [f64; 3])> {
        let p = self.pref.get();
        Some((self.frame, [p[0], p[1], p[2]]))
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.pref.set(reference, "translation reference")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.pref.get())
    }
}

fn se3_from_ref(v: &[f64]) -> SE3 {
    // [R column-major (9), t (3)]
    SE3::new(Mat3::from_column_slice(&v[..9]), Vec3::new(v[9], v[10], v[11]))
}

fn se3_to_ref(m: &SE3) -> Vec<f64> {
    let mut v = m.rotation.as_slice().to_vec();
    v.extend_from_slice(m.translation.as_slice());
    v
}

/// `r = log6(M_ref^-1 M_frame)` (Crocoddyl `ResidualModelFramePlacement`).
#[derive(Debug)]
pub struct ResidualFramePlacement {
    frame: FrameIndex,
    pref: Reference,
}

impl ResidualFramePlacement {
    /// Placement of `frame` towards `pref` (world).
    pub fn new(model: &Model, frame: FrameIndex, pref: SE3) -> Result<Self> {
        check_frame(model, frame)?;
        if !pref.is_finite() {
            return Err(MpcError::NonFinite { what: "placement reference".into(), index: 0 });
        }
        Ok(Self { frame, pref: Reference::new(se3_to_ref(&pref)) })
    }
    /// The reference placement.
    pub fn placement(&self) -> SE3 {
        self.pref.with(se3_from_ref)
    }
}

impl ResidualModel for ResidualFramePlacement {
    fn nr(&self) -> usize {
        6
    }
    fn kind(&self) -> &'static str {
        "frame_placement"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let m = frame_placement(k.model, k.pin, self.frame);
        let rmf = self.pref.with(se3_from_ref).inv_mul(&m);
        d.cache = ResidualCache::Placement(rmf);
        log6(&rmf).write(d.r.as_mut_slice());
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        local_jacobian(k, self.frame, d);
        let jl = jlog6(&placement(d));
        let nv = k.model.nv;
        for c in 0..nv {
            let col = jl * d.jac.column(c);
            for i in 0..6 {
                d.rx[(i, c)] = col[i];
            }
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        if reference.len() != 12 {
            return Err(MpcError::Dimension { what: "placement reference (rotation column-major, translation)".into(), expected: 12, got: reference.len() });
        }
        self.pref.set(reference, "placement reference")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.pref.get())
    }
}

/// `r = log3(R_ref^T R_frame)` (Crocoddyl `ResidualModelFrameRotation`).
#[derive(Debug)]
pub struct ResidualFrameRotation {
    frame: FrameIndex,
    rref: Reference,
}

impl ResidualFrameRotation {
    /// Rotation of `frame` towards `rref` (world).
    pub fn new(model: &Model, frame: FrameIndex, rref: Mat3) -> Result<Self> {
        check_frame(model, frame)?;
        check_vec("rotation reference", rref.as_slice(), 9)?;
        Ok(Self { frame, rref: Reference::new(rref.as_slice().to_vec()) })
    }
}

impl ResidualModel for ResidualFrameRotation {
    fn nr(&self) -> usize {
        3
    }
    fn kind(&self) -> &'static str {
        "frame_rotation"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let m = frame_placement(k.model, k.pin, self.frame);
        let rr = self.rref.with(Mat3::from_column_slice);
        let rrf = rr.transpose() * m.rotation;
        d.cache = ResidualCache::Placement(SE3::new(rrf, Vec3::zeros()));
        let w = log3(&rrf);
        for i in 0..3 {
            d.r[i] = w[i];
        }
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        local_jacobian(k, self.frame, d);
        let jl = jlog3(&placement(d).rotation);
        let nv = k.model.nv;
        for c in 0..nv {
            let w = Vec3::new(d.jac[(3, c)], d.jac[(4, c)], d.jac[(5, c)]);
            let col = jl * w;
            for i in 0..3 {
                d.rx[(i, c)] = col[i];
            }
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.rref.set(reference, "rotation reference")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.rref.get())
    }
}

/// `r = v_frame(q, v) - v_ref` in a reference frame (Crocoddyl `ResidualModelFrameVelocity`).
#[derive(Debug)]
pub struct ResidualFrameVelocity {
    frame: FrameIndex,
    rf: ReferenceFrame,
    vref: Reference,
}

impl ResidualFrameVelocity {
    /// Velocity of `frame` in `rf` towards `vref` (`[linear; angular]`).
    pub fn new(model: &Model, frame: FrameIndex, vref: [f64; 6], rf: ReferenceFrame) -> Result<Self> {
        check_frame(model, frame)?;
        check_vec("velocity reference", &vref, 6)?;
        Ok(Self { frame, rf, vref: Reference::new(vref.to_vec()) })
    }
}

impl ResidualModel for ResidualFrameVelocity {
    fn nr(&self) -> usize {
        6
    }
    fn kind(&self) -> &'static str {
        "frame_velocity"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: false }
    }
    fn create_data(&self, model: &Model, nu: usize) -> ResidualData {
        let mut d = ResidualData::new(6, model.nv, nu);
        d.fd = Some(FrameAccelerationDerivatives::new(model));
        d
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let v = frame_velocity(k.model, k.pin, self.frame, self.rf).unwrap_or(Motion::zero()).to_vector();
        self.vref.with(|r| {
            for i in 0..6 {
                d.r[i] = v[i] - r[i];
            }
        });
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let nv = k.model.nv;
        if let Some(fd) = d.fd.as_mut() {
            let _ = memmo_dynamics::frame_acceleration_derivatives(k.model, k.pin, self.frame, self.rf, fd);
            for c in 0..nv {
                for i in 0..6 {
                    d.rx[(i, c)] = fd.v_dq[(i, c)];
                    d.rx[(i, nv + c)] = fd.a_da[(i, c)];
                }
            }
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.vref.set(reference, "velocity reference")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.vref.get())
    }
}
