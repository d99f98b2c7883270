//! Residual models `r(x, u)` and their Jacobians `Rx` (in the state tangent space) and `Ru`.
//!
//! A residual reads what the differential action model computed at its knot (kinematics,
//! Jacobians, CoM, contact forces and their derivatives) through a [`Knot`], and writes into its
//! preallocated [`ResidualData`].

mod basic;
mod collision;
mod contact;
mod frame;
mod locomotion;

pub use basic::{com_from_placements, jcom_from_jacobians, ResidualCoMPosition, ResidualCoMVelocity, ResidualControl, ResidualControlGrav, ResidualState};
pub use collision::{
    capsule_closest_points, capsule_distance, closest_segment_params, BodyPoint, Capsule, CapsuleAnchor, ResidualCapsulePair, ResidualPointDistances,
};
pub use contact::{cop_support, ResidualContactCoP, ResidualContactForce, ResidualContactWrenchCone, WrenchCone};
pub use frame::{ResidualFramePlacement, ResidualFrameRotation, ResidualFrameTranslation, ResidualFrameVelocity};
pub use locomotion::{sigmoid_height, ResidualContactCoPRatio, ResidualFootHeight, ResidualHighFly};

use crate::actuation::Actuation;
use crate::contact::ContactsView;
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::{Data, DynamicsError, FrameAccelerationDerivatives, FrameIndex, Model};
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Mutex;

/// Which parts of the state and control a residual depends on (zero Jacobian blocks are
/// skipped when costs are differentiated).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dependencies {
    /// Depends on q.
    pub q: bool,
    /// Depends on v.
    pub v: bool,
    /// Depends on u.
    pub u: bool,
}

/// Quantities a residual needs the action model to compute beforehand.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Requirements {
    /// Centre of mass (and its Jacobian in calcDiff).
    pub com: bool,
    /// CoM velocity.
    pub vcom: bool,
    /// Generalised gravity (and its derivative in calcDiff).
    pub gravity: bool,
}

impl Requirements {
    /// Union of two requirement sets.
    pub fn union(self, o: Requirements) -> Requirements {
        Requirements { com: self.com || o.com, vcom: self.vcom || o.vcom, gravity: self.gravity || o.gravity }
    }
}

/// Generalised gravity and its derivative at the knot.
#[derive(Clone, Debug)]
pub struct GravityTerms {
    /// `g(q)`.
    pub g: DVector<f64>,
    /// `dg/dq` (nv x nv).
    pub dg_dq: DMatrix<f64>,
}

/// What a residual can read at a knot.
pub struct Knot<'a> {
    /// The multibody model.
    pub model: &'a Model,
    /// Kinematics and dynamics computed by the action model.
    pub pin: &'a Data,
    /// State.
    pub x: &'a [f64],
    /// Control (zeros at the terminal knot).
    pub u: &'a [f64],
    /// Generalised torques `S^T u`.
    pub tau: &'a [f64],
    /// Actuation map.
    pub actuation: Actuation,
    /// Active contacts, their forces and derivatives (contact dynamics only).
    pub contacts: Option<ContactsView<'a>>,
    /// Gravity terms when a residual requested them.
    pub gravity: Option<&'a GravityTerms>,
    /// True at the terminal knot (no control).
    pub terminal: bool,
}

/// Preallocated buffers of a residual.
#[derive(Clone, Debug)]
pub struct ResidualData {
    /// Residual value.
    pub r: DVector<f64>,
    /// Jacobian w.r.t. the state tangent (nr x ndx).
    pub rx: DMatrix<f64>,
    /// Jacobian w.r.t. the control (nr x nu).
    pub ru: DMatrix<f64>,
    /// 6 x nv scratch (frame Jacobians).
    pub jac: DMatrix<f64>,
    /// Frame derivative scratch.
    pub fd: Option<FrameAccelerationDerivatives>,
    /// What the residual's `calc` keeps for its `calc_diff`.
    pub cache: ResidualCache,
}

/// What a residual's `calc` keeps for its `calc_diff`, typed per residual (as Crocoddyl's
/// per-residual data classes, e.g. `ResidualDataFramePlacement::rMf`).
#[derive(Clone, Copy, Debug, Default)]
pub enum ResidualCache {
    /// Nothing (most residuals recompute what they need).
    #[default]
    None,
    /// The placement error `M_ref^-1 M_f` (frame placement; its rotation for frame rotation).
    Placement(memmo_dynamics::SE3),
    /// The closest points of a capsule pair's axes (world).
    ClosestPoints(Vec3, Vec3),
    /// The high-fly residual's height weight `exp(-gamma dz)`.
    HeightWeight(f64),
}

impl ResidualData {
    /// Buffers for a residual of size `nr` on a model with `nv` velocities and `nu` controls.
    pub fn new(nr: usize, nv: usize, nu: usize) -> Self {
        Self {
            r: DVector::zeros(nr),
            rx: DMatrix::zeros(nr, 2 * nv),
            ru: DMatrix::zeros(nr, nu),
            jac: DMatrix::zeros(6, nv),
            fd: None,
            cache: ResidualCache::None,
        }
    }
}

/// A residual model.
pub trait ResidualModel: Send + Sync + std::fmt::Debug {
    /// Residual dimension.
    fn nr(&self) -> usize;
    /// Short kind name (e.g. `"frame_translation"`).
    fn kind(&self) -> &'static str;
    /// State / control dependencies.
    fn dependencies(&self) -> Dependencies;
    /// Quantities the action model must compute.
    fn requirements(&self) -> Requirements {
        Requirements::default()
    }
    /// Buffers for this residual.
    fn create_data(&self, model: &Model, nu: usize) -> ResidualData {
        ResidualData::new(self.nr(), model.nv, nu)
    }
    /// Residual value into `d.r`.
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>);
    /// Jacobians into `d.rx`, `d.ru` (after `calc` at the same point).
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>);
    /// The frame and target of a frame-translation residual (for target sensitivities).
    fn translation_target(&self) -> Option<(FrameIndex, [f64; 3])> {
        None
    }
    /// Sets the reference (target) of the residual, when it has one.
    fn set_reference(&self, _reference: &[f64]) -> crate::Result<()> {
        Err(crate::MpcError::InvalidArgument(format!("the {} residual has no settable reference", self.kind())))
    }
    /// The current reference, when the residual has one.
    fn reference(&self) -> Option<Vec<f64>> {
        None
    }
}

/// A reference that can be changed at run time through a shared model.
///
/// A sequence lock over atomic words: readers write nothing, so the knots that share one residual
/// can read its reference from several cores without bouncing a lock's cache line between them
/// (an `RwLock` read is an atomic read-modify-write). Writers are serialised by a mutex; a read
/// that overlaps a write is retried, so every read sees one whole reference.
#[derive(Debug)]
pub struct Reference {
    version: AtomicU64,
    words: Box<[AtomicU64]>,
    writer: Mutex<()>,
}

impl Reference {
    /// A new reference.
    pub fn new(v: Vec<f64>) -> Self {
        Reference { version: AtomicU64::new(0), words: v.iter().map(|x| AtomicU64::new(x.to_bits())).collect(), writer: Mutex::new(()) }
    }

    /// Copies the reference into `out` (of the reference's length).
    fn read_into(&self, out: &mut [f64]) {
        loop {
            let v1 = self.version.load(Ordering::Acquire);
            if v1 & 1 == 0 {
                for (o, w) in out.iter_mut().zip(self.words.iter()) {
                    *o = f64::from_bits(w.load(Ordering::Relaxed));
                }
                fence(Ordering::Acquire);
                if self.version.load(Ordering::Relaxed) == v1 {
                    return;
                }
            }
            std::hint::spin_loop();
        }
    }

    /// Copy of the reference.
    pub fn get(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.words.len()];
        self.read_into(&mut v);
        v
    }

    /// Runs `f` on (a stack copy of) the reference; references longer than 256 values are
    /// copied to the heap.
    pub fn with<R>(&self, f: impl FnOnce(&[f64]) -> R) -> R {
        let n = self.words.len();
        if n <= 16 {
            let mut b = [0.0; 16];
            self.read_into(&mut b[..n]);
            f(&b[..n])
        } else if n <= 64 {
            let mut b = [0.0; 64];
            self.read_into(&mut b[..n]);
            f(&b[..n])
        } else if n <= 256 {
            let mut b = [0.0; 256];
            self.read_into(&mut b[..n]);
            f(&b[..n])
        } else {
            f(&self.get())
        }
    }

    /// Replaces the reference (same length).
    pub fn set(&self, v: &[f64], what: &str) -> crate::Result<()> {
        if v.len() != self.words.len() {
            return Err(crate::MpcError::Dimension { what: what.into(), expected: self.words.len(), got: v.len() });
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(crate::MpcError::NonFinite { what: what.into(), index: i });
        }
        // a poisoned writer mutex only means another writer panicked between two stores; the
        // version is made even again below, so the lock can be taken over
        let _g = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let v0 = self.version.load(Ordering::Relaxed) & !1;
        self.version.store(v0 + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, x) in self.words.iter().zip(v) {
            w.store(x.to_bits(), Ordering::Relaxed);
        }
        self.version.store(v0 + 2, Ordering::Release);
        Ok(())
    }
}

/// Checks a frame index against a model.
pub(crate) fn check_frame(model: &Model, frame: FrameIndex) -> crate::Result<()> {
    if frame < model.nframes() {
        Ok(())
    } else {
        Err(DynamicsError::FrameIndex { index: frame, nframes: model.nframes() }.into())
    }
}

#[cfg(test)]
mod reference_tests {
    use super::Reference;
    use std::sync::atomic::{AtomicBool, Ordering};

    #[test]
    fn reads_never_see_half_a_write() {
        for n in [3usize, 40, 300] {
            let r = Reference::new(vec![0.0; n]);
            let stop = AtomicBool::new(false);
            std::thread::scope(|s| {
                s.spawn(|| {
                    for k in 0..20_000u32 {
                        r.set(&vec![f64::from(k); n], "r").unwrap();
                    }
                    stop.store(true, Ordering::Relaxed);
                });
                let mut reads = 0u64;
                let mut last = 0.0;
                while !stop.load(Ordering::Relaxed) || reads == 0 {
                    r.with(|v| {
                        assert!(v.iter().all(|x| *x == v[0]), "torn read of length {n}");
                        assert!(v[0] >= last, "reads go back in time");
                        last = v[0];
                    });
                    reads += 1;
                }
            });
            assert_eq!(r.get(), vec![19_999.0; n]);
            assert!(r.set(&[1.0], "r").is_err() && r.set(&vec![f64::NAN; n], "r").is_err());
        }
    }
}
