//! How long the robot waits for a computation (an MPC cycle, a memory answer).
//!
//! The simulation is lock-step: a cycle measures the plant at tick `k`, computes, and the plant
//! then runs the *previous* policy for `D` ticks before the new one applies at tick `k + D`, as
//! the low level of a robot keeps running while the MPC solves and takes the new policy at its
//! first tick after it is published:
//! * `measured`: `D = ceil(L / dt)` for the measured wall time `L` of the computation (at least
//!   one tick);
//! * `fixed:MS`: `D = ceil(MS / dt)` whatever the computation took (deterministic runs);
//! * `none`: `D = 0`, the policy applies at the tick it was measured at (an infinitely fast MPC).

use crate::error::{ControlError, Result};

/// A latency model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Latency {
    /// The computation's measured wall time.
    Measured,
    /// A fixed time in seconds.
    Fixed(f64),
    /// None.
    None,
}

impl std::str::FromStr for Latency {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "measured" => Ok(Latency::Measured),
            "none" => Ok(Latency::None),
            _ => {
                let ms = s
                    .strip_prefix("fixed:")
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite() && *v >= 0.0)
                    .ok_or_else(|| ControlError::InvalidArgument(format!("latency '{s}': expected measured, none or fixed:MS (milliseconds >= 0)")))?;
                Ok(Latency::Fixed(ms * 1e-3))
            }
        }
    }
}

impl std::fmt::Display for Latency {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Latency::Measured => write!(f, "measured"),
            Latency::Fixed(s) => write!(f, "fixed:{}", s * 1e3),
            Latency::None => write!(f, "none"),
        }
    }
}

impl Latency {
    /// The latency in seconds of a computation that took `measured_s` of wall time.
    pub fn seconds(&self, measured_s: f64) -> f64 {
        match *self {
            Latency::Measured => measured_s,
            Latency::Fixed(s) => s,
            Latency::None => 0.0,
        }
    }

    /// Plant ticks of `dt` before the result applies (see the module doc).
    pub fn ticks(&self, measured_s: f64, dt: f64) -> usize {
        let l = self.seconds(measured_s);
        match self {
            Latency::None => 0,
            // a hair below an exact multiple of dt (rounding of ms -> s) counts as that multiple
            _ => ((l / dt - 1e-9).ceil().max(0.0) as usize).max(usize::from(matches!(self, Latency::Measured))),
        }
    }
}
