//! The serde form of the OCP parameter types (what the Python keywords are read through): every
//! type round-trips, the field names are the Rust ones, and unknown fields and bad enum names
//! are errors naming them.

use memmo_mpc::ocp::{
    BodyWeights, ContactCostParams, ControlRegularization, CopCost, Foot, Gait, PushWeights, ReachWeights, Staircase, StairsWeights, StateWeights, WalkWeights,
};
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Debug;

fn round_trip<T: Serialize + DeserializeOwned + PartialEq + Debug>(v: T) {
    let text = serde_json::to_string(&v).unwrap();
    let back: T = serde_json::from_str(&text).unwrap();
    assert_eq!(back, v, "{text}");
}

#[test]
fn every_parameter_type_round_trips() {
    round_trip(BodyWeights::uniform(3.5));
    round_trip(StateWeights::table_4_2());
    round_trip(StateWeights::table_5_2());
    round_trip(ReachWeights::table_7_1());
    round_trip(WalkWeights::default());
    round_trip(PushWeights::default());
    round_trip(StairsWeights::default());
    round_trip(Staircase::default());
    round_trip(Gait::stairstep());
    round_trip(ContactCostParams { cop: CopCost::Barrier, ..ContactCostParams::default() });
    round_trip(ControlRegularization::QuasiStatic);
    round_trip(Foot::Left);
}

#[test]
fn names_are_the_rust_ones_and_unknown_ones_are_refused_by_name() {
    let v = serde_json::to_value(Staircase::default()).unwrap();
    assert_eq!(v["first_swing"], "right");
    assert_eq!(v["n_stairs"], 6);
    assert_eq!(serde_json::to_value(ControlRegularization::QuasiStatic).unwrap(), "quasi_static");
    assert_eq!(serde_json::to_value(CopCost::Ratio).unwrap(), "ratio");
    // a foot reads what Foot::parse reads
    let f: Foot = serde_json::from_str("\"L\"").unwrap();
    assert_eq!(f, Foot::Left);
    let e = serde_json::from_str::<Foot>("\"middle\"").unwrap_err().to_string();
    assert!(e.contains("middle"), "{e}");
    let e = serde_json::from_str::<WalkWeights>(
        r#"{"xreg": 1, "xreg_terminal": 1, "ureg": 1, "foot": 1, "foot_terminal": 1, "limits": 1, "wrench": 1, "cop": 1, "fot": 1}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("unknown field `fot`"), "{e}");
    let e = serde_json::from_str::<CopCost>("\"square\"").unwrap_err().to_string();
    assert!(e.contains("square") && e.contains("barrier"), "{e}");
    // a missing field is an error too (the Python keywords lay a dict over a full value)
    let e = serde_json::from_str::<Gait>(r#"{"step_length": 0.1}"#).unwrap_err().to_string();
    assert!(e.contains("missing field"), "{e}");
}
