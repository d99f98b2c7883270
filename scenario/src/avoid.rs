//! The `avoid` OCP's parameters as a library stores them (`ocp_params`, thesis Sec. 7.3,
//! Table 7.1), and the OCP grid.
//!
//! The library builder writes [`AvoidScenario::for_free_flyer`] into every library; the memory's
//! refiner, the cost column, the grid and the closed loop read it back with
//! [`AvoidScenario::from_json`] and build the OCP from it (`memmo_mpc::AvoidParams::apply`), so
//! a weight changes in one place. Absent keys take the defaults below; unknown keys are errors.

use crate::error::{Result, ScenarioError};
use serde::{Deserialize, Serialize};

/// The time grid of an OCP: `horizon` intervals of `dt` seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcpGrid {
    /// Number of intervals T (the trajectory has T + 1 states).
    #[serde(rename = "T")]
    pub horizon: usize,
    /// Time step (s).
    pub dt: f64,
}

impl Default for OcpGrid {
    /// The thesis' grid: 100 knots of 10 ms.
    fn default() -> Self {
        OcpGrid { horizon: 100, dt: 0.01 }
    }
}

impl OcpGrid {
    /// T >= 1, dt finite and > 0.
    pub fn check(&self) -> Result<()> {
        if self.horizon == 0 || !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(ScenarioError::Invalid(format!("the OCP grid needs T >= 1 and dt > 0, got T = {}, dt = {}", self.horizon, self.dt)));
        }
        Ok(())
    }
}

/// A cost weight: one number for the running and terminal costs, or `[running, terminal]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a weight: a number or [running, terminal]")]
pub enum Weight {
    /// The same weight on the running and terminal costs.
    Same(f64),
    /// `[running, terminal]`.
    Pair([f64; 2]),
}

impl Weight {
    /// `(running, terminal)`.
    pub fn pair(&self) -> (f64, f64) {
        match *self {
            Weight::Same(w) => (w, w),
            Weight::Pair([r, t]) => (r, t),
        }
    }
}

/// The forearm capsule whose clearance to the pole the collision cost keeps above `d_min`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForearmCapsule {
    /// Frame at the elbow end (`arm_left_4_joint`).
    pub from: String,
    /// Frame at the hand end: the hand frame (`gripper_left_joint`).
    pub to: String,
    /// Radius (0.05 m).
    pub radius: f64,
}

/// The activation of the hand-translation cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandActivation {
    /// `log(1 + |r|^2 / alpha)` (the thesis' flat-far log activation, `alpha` = 0.2^2).
    QuadFlatLog,
    /// `|r|^2 / 2`.
    Quadratic,
}

/// Where the collision cost starts: how `d_min` is measured.
///
/// The cost is a NormBarrier on the distance `|r|` between the forearm capsule's axis and the
/// pole's axis, with threshold `alpha` ([`Self::alpha`], the one place it is derived).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionThreshold {
    /// `alpha = d_min`: the cost starts when the forearm axis is within `d_min` of the pole's
    /// axis, "less than 15 cm away from the center of the pole" (thesis Sec. 7.4.2). The
    /// default since 2026-12-21.
    #[default]
    Axis,
    /// `alpha = d_min + r_capsule + r_pole`: `d_min` of clearance between the surfaces (the
    /// anchor `croc_reach6_collision.cpp`, and what a library whose metadata has no
    /// `collision_threshold` was built with).
    Surface,
}

impl CollisionThreshold {
    /// The NormBarrier threshold on the axis distance.
    pub fn alpha(self, d_min: f64, capsule_radius: f64, pole_radius: f64) -> f64 {
        match self {
            CollisionThreshold::Axis => d_min,
            CollisionThreshold::Surface => d_min + capsule_radius + pole_radius,
        }
    }

    /// `"axis"` or `"surface"`: the metadata and command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            CollisionThreshold::Axis => "axis",
            CollisionThreshold::Surface => "surface",
        }
    }

    /// The surface clearance capsule - pole at which the cost starts (`alpha` less the radii).
    pub fn activation_clearance(self, d_min: f64, capsule_radius: f64, pole_radius: f64) -> f64 {
        self.alpha(d_min, capsule_radius, pole_radius) - capsule_radius - pole_radius
    }

    /// What metadata without the key means (libraries and run folders that predate it were
    /// built with the surface threshold).
    pub fn unrecorded() -> Self {
        CollisionThreshold::Surface
    }
}

impl std::str::FromStr for CollisionThreshold {
    type Err = ScenarioError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "axis" => Ok(CollisionThreshold::Axis),
            "surface" => Ok(CollisionThreshold::Surface),
            other => Err(ScenarioError::Invalid(format!("the collision threshold is 'axis' or 'surface', got '{other}'"))),
        }
    }
}

/// The `avoid` OCP's parameters (the `ocp_params` of an `avoid` library).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AvoidScenario {
    /// Number of intervals T.
    #[serde(rename = "T")]
    pub horizon: usize,
    /// Time step (s).
    pub dt: f64,
    /// State regularisation `l^x`.
    pub xreg: Weight,
    /// Control regularisation `l^u`.
    pub ureg: f64,
    /// Hand translation `l^r`.
    pub hand: Weight,
    /// Joint limits `l^b` (running).
    pub limits: f64,
    /// Collision `l^c`.
    pub collision: Weight,
    /// The distance below which the collision cost acts (m), measured as
    /// `collision_threshold` says.
    pub d_min: f64,
    /// How `d_min` is measured (absent from a library's metadata: [`CollisionThreshold::Surface`],
    /// what such a library was built with).
    #[serde(default = "CollisionThreshold::unrecorded")]
    pub collision_threshold: CollisionThreshold,
    /// The forearm capsule.
    pub capsule: ForearmCapsule,
    /// The hand frame.
    pub hand_frame: String,
    /// The hand cost's activation.
    pub hand_activation: HandActivation,
    /// `alpha` of [`HandActivation::QuadFlatLog`].
    pub alpha: f64,
    /// CoM tracking `l^com` (free flyer only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub com: Option<Weight>,
    /// The sole frames in contact (free flyer only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contacts: Option<[String; 2]>,
}

impl Default for AvoidScenario {
    fn default() -> Self {
        Self::arm6()
    }
}

impl AvoidScenario {
    /// The fixed-base arm's (Table 7.1, SPEC section 7).
    pub fn arm6() -> Self {
        let grid = OcpGrid::default();
        AvoidScenario {
            horizon: grid.horizon,
            dt: grid.dt,
            xreg: Weight::Same(0.02),
            ureg: 0.01,
            hand: Weight::Pair([5.0, 50.0]),
            limits: 1000.0,
            collision: Weight::Pair([10000.0, 10000.0]),
            d_min: 0.15,
            collision_threshold: CollisionThreshold::Axis,
            capsule: ForearmCapsule { from: "arm_left_4_joint".into(), to: "gripper_left_joint".into(), radius: 0.05 },
            hand_frame: "gripper_left_joint".into(),
            hand_activation: HandActivation::QuadFlatLog,
            alpha: 0.04,
            com: None,
            contacts: None,
        }
    }

    /// The whole body's: the arm's, with the CoM cost and both soles in contact.
    pub fn wb22() -> Self {
        AvoidScenario { com: Some(Weight::Same(500.0)), contacts: Some(["left_sole_link".into(), "right_sole_link".into()]), ..Self::arm6() }
    }

    /// [`Self::wb22`] for a free-flyer model, else [`Self::arm6`].
    pub fn for_free_flyer(free_flyer: bool) -> Self {
        if free_flyer {
            Self::wb22()
        } else {
            Self::arm6()
        }
    }

    /// The grid.
    pub fn grid(&self) -> OcpGrid {
        OcpGrid { horizon: self.horizon, dt: self.dt }
    }

    /// The collision cost's NormBarrier threshold on the forearm-pole axis distance.
    pub fn collision_alpha(&self, pole_radius: f64) -> f64 {
        self.collision_threshold.alpha(self.d_min, self.capsule.radius, pole_radius)
    }

    /// The surface clearance forearm capsule - pole at which the collision cost starts.
    pub fn activation_clearance(&self, pole_radius: f64) -> f64 {
        self.collision_threshold.activation_clearance(self.d_min, self.capsule.radius, pole_radius)
    }

    /// Parses a library's `ocp_params`; the error names the unknown or mistyped field.
    pub fn from_json(v: &serde_json::Value) -> Result<Self> {
        let s: AvoidScenario = serde_json::from_value(v.clone()).map_err(|source| ScenarioError::Json { what: "ocp_params", source })?;
        s.check()?;
        Ok(s)
    }

    /// The metadata value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("the avoid parameters are plain data")
    }

    /// Finite, non-negative weights and distances, a valid grid, the capsule ending at the hand.
    pub fn check(&self) -> Result<()> {
        self.grid().check()?;
        let mut weights = vec![("xreg", self.xreg.pair()), ("hand", self.hand.pair()), ("collision", self.collision.pair())];
        weights.push(("ureg", (self.ureg, self.ureg)));
        weights.push(("limits", (self.limits, self.limits)));
        if let Some(c) = self.com {
            weights.push(("com", c.pair()));
        }
        for (name, (r, t)) in weights {
            if !(r.is_finite() && r >= 0.0 && t.is_finite() && t >= 0.0) {
                return Err(ScenarioError::Invalid(format!("ocp_params.{name} must be finite and >= 0, got ({r}, {t})")));
            }
        }
        for (name, v) in [("d_min", self.d_min), ("capsule.radius", self.capsule.radius), ("alpha", self.alpha)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ScenarioError::Invalid(format!("ocp_params.{name} must be finite and >= 0, got {v}")));
            }
        }
        if self.capsule.to != self.hand_frame {
            return Err(ScenarioError::Invalid(format!(
                "ocp_params.capsule.to must be the hand frame '{}' (the forearm capsule ends at the hand), got '{}'",
                self.hand_frame, self.capsule.to
            )));
        }
        Ok(())
    }
}
