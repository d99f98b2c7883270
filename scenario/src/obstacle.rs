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
    /// When present, each task of the library drew its own pole axis in this range, and the
    /// task key is `(target x, y, z, pole x, pole y)`; `x` and `y` above are then the range's
    /// centre (the pole of a query that gives none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<PoleRange>,
}

/// Closest a pole's axis may come to the task frame's vertical axis through the origin (m):
/// Talos' pelvis and torso lie within 0.2 m of it (collision capsules of `base_link` and
/// `torso_2_link`), so a pole nearer than this would stand inside the robot.
pub const BASE_CLEARANCE: f64 = 0.3;

/// The range a library's pole axis is drawn from, task by task (task frame, m): `x` and `y`
/// are `[min, max]`; a range of zero width along an axis fixes that coordinate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoleRange {
    /// `[min, max]` of the axis' x.
    pub x: [f64; 2],
    /// `[min, max]` of the axis' y.
    pub y: [f64; 2],
}

impl PoleRange {
    /// Parses `XMIN:XMAX,YMIN:YMAX` (the CLI's `--pole-range`), then [`PoleRange::check`]s it.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || ScenarioError::Invalid(format!("pole range '{s}': expected XMIN:XMAX,YMIN:YMAX (metres)"));
        let (x, y) = s.split_once(',').ok_or_else(bad)?;
        let interval = |t: &str| -> Result<[f64; 2]> {
            let (a, b) = t.split_once(':').ok_or_else(bad)?;
            Ok([a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?])
        };
        let r = PoleRange { x: interval(x)?, y: interval(y)? };
        r.check()?;
        Ok(r)
    }

    /// Finite bounds, `min <= max` on both axes (an empty range is an error), and every axis
    /// position of the range at least [`BASE_CLEARANCE`] from the robot's base axis.
    pub fn check(&self) -> Result<()> {
        if !self.x.iter().chain(&self.y).all(|v| v.is_finite()) {
            return Err(ScenarioError::Invalid(format!("the pole range must be finite, got x {:?}, y {:?}", self.x, self.y)));
        }
        for (name, [lo, hi]) in [("x", self.x), ("y", self.y)] {
            if lo > hi {
                return Err(ScenarioError::Invalid(format!("the pole range is empty: {name} from {lo} to {hi} (min > max)")));
            }
        }
        let d = self.distance_to_base_axis();
        if d < BASE_CLEARANCE {
            return Err(ScenarioError::Invalid(format!(
                "the pole range x {:?}, y {:?} overlaps the robot base: its nearest axis position is {d:.3} m from the base axis (at least {BASE_CLEARANCE} m)",
                self.x, self.y
            )));
        }
        Ok(())
    }

    /// Distance from the base axis `(0, 0)` to the nearest axis position of the range.
    pub fn distance_to_base_axis(&self) -> f64 {
        let near = |[lo, hi]: [f64; 2]| 0.0f64.clamp(lo, hi);
        near(self.x).hypot(near(self.y))
    }

    /// The centre of the range.
    pub fn centre(&self) -> [f64; 2] {
        [0.5 * (self.x[0] + self.x[1]), 0.5 * (self.y[0] + self.y[1])]
    }

    /// Whether `(x, y)` lies in the range (bounds included).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        (self.x[0]..=self.x[1]).contains(&p[0]) && (self.y[0]..=self.y[1]).contains(&p[1])
    }

    /// `n` axis positions drawn uniformly in the range from `seed` (a smaller `n` gives a
    /// prefix of a larger one).
    pub fn sample(&self, n: usize, seed: u64) -> Vec<[f64; 2]> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut draw = |[lo, hi]: [f64; 2]| if hi > lo { rng.random_range(lo..hi) } else { lo };
        (0..n).map(|_| [draw(self.x), draw(self.y)]).collect()
    }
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
        Obstacle::Pole(PoleObstacle { x: p.x, y: p.y, z: p.z, radius: p.radius, length: p.length, axis: Axis::Z, frame, range: None })
    }

    /// A pole whose axis each task draws in `range` (`p` gives the height, radius and length;
    /// its axis is set to the range's centre).
    pub fn pole_in_range(p: Pole, range: PoleRange, frame: TaskFrame) -> Self {
        let [x, y] = range.centre();
        Obstacle::Pole(PoleObstacle { x, y, z: p.z, radius: p.radius, length: p.length, axis: Axis::Z, frame, range: Some(range) })
    }

    /// The range of the pole's axis when the task keys carry it.
    pub fn pole_range(&self) -> Option<PoleRange> {
        match self {
            Obstacle::Pole(o) => o.range,
        }
    }

    /// Number of task-key entries after the 3-D target that give the obstacle's position (2
    /// for a pole drawn in a range, else 0).
    pub fn key_dim(&self) -> usize {
        if self.pole_range().is_some() {
            2
        } else {
            0
        }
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
        if let Some(r) = o.pole_range() {
            r.check()?;
        }
        Ok(o)
    }

    /// The metadata value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("an obstacle is plain data")
    }
}
