//! The obstacle of the `avoid` scenario (SPEC section 7): a vertical pole, 2 cm radius, 2 m
//! long, through (0.6, 0.3).
//!
//! [`Pole`] is the geometry every crate uses (planner, OCP, plant); [`Obstacle`] is how a
//! library's metadata stores it, with the frame its coordinates are given in.

use crate::error::{Result, ScenarioError};
use crate::geometry::Capsule;
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::SE3;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

fn default_radius() -> f64 {
    0.02
}

fn default_length() -> f64 {
    2.0
}

/// A vertical pole: the axis through `(x, y)`, centred at height `z`, `length` long, of radius
/// `radius` (a capsule whose core segment has the full length, as Coal's `Capsule`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pole {
    /// Axis position x (0.6).
    pub x: f64,
    /// Axis position y (0.3).
    pub y: f64,
    /// Centre height (0: for the arm, whose base frame is the world, the pole spans -1 to 1 m;
    /// a free-flyer OCP in the world uses 1, from the floor to 2 m).
    #[serde(default)]
    pub z: f64,
    /// Radius (0.02 m).
    #[serde(default = "default_radius")]
    pub radius: f64,
    /// Length (2 m).
    #[serde(default = "default_length")]
    pub length: f64,
}

impl Default for Pole {
    fn default() -> Self {
        Pole { x: 0.6, y: 0.3, z: 0.0, radius: default_radius(), length: default_length() }
    }
}

impl Pole {
    /// The default pole standing on the floor (z from 0 to 2 m): a free-flyer OCP's, in the world.
    pub fn on_floor() -> Self {
        Pole { z: 1.0, ..Pole::default() }
    }

    /// The pole whose axis runs from `z_min` to `z_max`.
    pub fn from_z_range(x: f64, y: f64, z_min: f64, z_max: f64, radius: f64) -> Self {
        Pole { x, y, z: 0.5 * (z_min + z_max), radius, length: z_max - z_min }
    }

    /// Bottom of the axis.
    pub fn z_min(&self) -> f64 {
        self.z - 0.5 * self.length
    }

    /// Top of the axis.
    pub fn z_max(&self) -> f64 {
        self.z + 0.5 * self.length
    }

    /// Finite values, radius >= 0, length > 0.
    pub fn check(&self) -> Result<()> {
        if ![self.x, self.y, self.z, self.radius, self.length].iter().all(|v| v.is_finite()) {
            return Err(ScenarioError::Invalid(format!("the pole must have finite coordinates, got {self:?}")));
        }
        if !(self.radius >= 0.0) {
            return Err(ScenarioError::Invalid(format!("the pole radius must be >= 0, got {}", self.radius)));
        }
        if !(self.length > 0.0) {
            return Err(ScenarioError::Invalid(format!("the pole must be longer than 0 (z_max > z_min), got length {}", self.length)));
        }
        Ok(())
    }

    /// The ends of the axis in the pole's own frame.
    pub fn axis(&self) -> (Vec3, Vec3) {
        (Vec3::new(self.x, self.y, self.z_min()), Vec3::new(self.x, self.y, self.z_max()))
    }

    /// The pole as a capsule in the frame `base` (the pole's coordinates are in `base`).
    pub fn capsule(&self, base: &SE3) -> Capsule {
        let (a, b) = self.axis();
        Capsule::new(base.act_point(&a), base.act_point(&b), self.radius)
    }

    /// The pole of a frame placed at `(rotation, origin)` expressed in the outer frame (task frame
    /// to world): the axis point `(x, y, 0)` and the centre height are mapped, so the pole stays
    /// vertical in the outer frame.
    pub fn mapped(&self, rotation: &Matrix3<f64>, origin: &Vector3<f64>) -> Pole {
        let axis = rotation * Vector3::new(self.x, self.y, 0.0) + origin;
        let centre = (rotation * Vector3::new(self.x, self.y, self.z) + origin).z;
        Pole { x: axis.x, y: axis.y, z: centre, ..*self }
    }
}

/// The direction of a pole's axis (only vertical poles exist).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Vertical.
    #[default]
    Z,
}

/// The frame an obstacle's coordinates (and a library's task keys) are given in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum TaskFrame {
    /// The base of a fixed-base robot (the world).
    #[default]
    #[serde(rename = "base")]
    Base,
    /// The free flyer's base at the library's initial state (half_sitting).
    #[serde(rename = "base at half_sitting")]
    BaseAtStart,
}

/// A pole as a library's metadata stores it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoleObstacle {
    /// Axis position x.
    pub x: f64,
    /// Axis position y.
    pub y: f64,
    /// Centre height (0 when absent).
    #[serde(default)]
    pub z: f64,
    /// Radius (0.02 m when absent).
    #[serde(default = "default_radius")]
    pub radius: f64,
    /// Length (2 m when absent).
    #[serde(default = "default_length")]
    pub length: f64,
    /// Axis direction (`"z"`).
    #[serde(default)]
    pub axis: Axis,
    /// Frame of the coordinates.
    #[serde(default)]
    pub frame: TaskFrame,
}

/// An obstacle in a library's metadata (`{"type": "pole", ...}`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Obstacle {
    /// A vertical pole.
    Pole(PoleObstacle),
}

impl Obstacle {
    /// A pole given in `frame`.
    pub fn pole(p: Pole, frame: TaskFrame) -> Self {
        Obstacle::Pole(PoleObstacle { x: p.x, y: p.y, z: p.z, radius: p.radius, length: p.length, axis: Axis::Z, frame })
    }

    /// The pole's geometry (in the obstacle's frame).
    pub fn as_pole(&self) -> Option<Pole> {
        match self {
            Obstacle::Pole(o) => Some(Pole { x: o.x, y: o.y, z: o.z, radius: o.radius, length: o.length }),
        }
    }

    /// The frame of the coordinates.
    pub fn frame(&self) -> TaskFrame {
        match self {
            Obstacle::Pole(o) => o.frame,
        }
    }

    /// Parses a metadata value; the error names the unknown, missing or mistyped field.
    pub fn from_json(v: &serde_json::Value) -> Result<Self> {
        let o: Obstacle = serde_json::from_value(v.clone()).map_err(|source| ScenarioError::Json { what: "obstacle", source })?;
        if let Some(p) = o.as_pole() {
            p.check()?;
        }
        Ok(o)
    }

    /// The metadata value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("an obstacle is plain data")
    }
}
