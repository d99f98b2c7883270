//! Actuation models: the map `tau = S^T u` from controls to generalised torques.

/// How the controls act on the joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Actuation {
    /// Every degree of freedom is actuated (`nu = nv`).
    Full,
    /// The first six degrees of freedom (a free-flyer base) are not actuated (`nu = nv - 6`).
    FloatingBase,
}

impl Actuation {
    /// Control dimension for a model of tangent dimension `nv`.
    pub fn nu(&self, nv: usize) -> usize {
        match self {
            Actuation::Full => nv,
            Actuation::FloatingBase => nv.saturating_sub(6),
        }
    }

    /// Index of the first actuated degree of freedom.
    pub fn offset(&self) -> usize {
        match self {
            Actuation::Full => 0,
            Actuation::FloatingBase => 6,
        }
    }

    /// `tau = S^T u` (tau has length nv).
    pub fn tau(&self, u: &[f64], tau: &mut [f64]) {
        let o = self.offset();
        tau[..o].fill(0.0);
        tau[o..].copy_from_slice(u);
    }
}
