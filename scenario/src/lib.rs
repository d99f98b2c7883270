//! # memmo-scenario
//!
//! The one definition of memmo's task and its obstacles, read by every other crate:
//!
//! * [`geometry`]: capsules and the one segment-segment distance routine (the planner's
//!   validity checks and the OCP's collision residual both call it);
//! * [`obstacle`]: the pole of the `avoid` scenario ([`Pole`]: axis through `(x, y)`, centre
//!   height, radius, length) and its form in a library's metadata ([`Obstacle`]);
//! * [`avoid`]: the `avoid` OCP's parameters as a library stores them ([`AvoidScenario`]: the
//!   grid, the weights, the forearm capsule, the hand cost) and the OCP grid ([`OcpGrid`]).
//!
//! Every metadata type is serde with `deny_unknown_fields`: the library builder writes them
//! with serde and the refiner, the memory, the grid and the closed loop read them back the same
//! way, so a misspelt or stale key is an error naming the key, not a silently ignored value.
//!
//! ```
//! use memmo_scenario::{AvoidScenario, Obstacle, Pole, TaskFrame};
//! let params = AvoidScenario::arm6();
//! let text = serde_json::to_string(&params).unwrap();
//! assert_eq!(AvoidScenario::from_json(&serde_json::from_str(&text).unwrap()).unwrap(), params);
//! let obstacle = Obstacle::pole(Pole::default(), TaskFrame::Base);
//! assert_eq!(obstacle.as_pole().unwrap().x, 0.6);
//! let e = AvoidScenario::from_json(&serde_json::json!({"w_hand": 5.0})).unwrap_err();
//! assert!(e.to_string().contains("unknown field `w_hand`"), "{e}");
//! ```

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

pub mod avoid;
pub mod error;
pub mod geometry;
pub mod obstacle;

pub use avoid::{AvoidScenario, CollisionThreshold, ForearmCapsule, HandActivation, OcpGrid, Weight};
pub use error::{Result, ScenarioError};
pub use obstacle::{Axis, Obstacle, Pole, PoleObstacle, PoleRange, TaskFrame, BASE_CLEARANCE};
