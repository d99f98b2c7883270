//! The scenario types round-trip through JSON (as the library metadata stores them) and reject
//! unknown, missing and mistyped fields with a message naming the field.

use memmo_scenario::{AvoidScenario, CollisionThreshold, HandActivation, Obstacle, Pole, ScenarioError, TaskFrame, Weight};
use serde_json::json;

#[test]
fn avoid_parameters_round_trip() {
    for s in [AvoidScenario::arm6(), AvoidScenario::wb22()] {
        let v = s.to_json();
        assert_eq!(AvoidScenario::from_json(&v).unwrap(), s);
        let text = serde_json::to_string(&v).unwrap();
        assert_eq!(AvoidScenario::from_json(&serde_json::from_str(&text).unwrap()).unwrap(), s);
    }
    // the form the builder has always written
    let v = json!({"T": 100, "dt": 0.01, "xreg": 0.02, "ureg": 0.01, "hand": [5.0, 50.0], "limits": 1000.0,
        "collision": [10000.0, 10000.0], "d_min": 0.15, "capsule": {"from": "arm_left_4_joint", "to": "gripper_left_joint", "radius": 0.05},
        "hand_frame": "gripper_left_joint", "hand_activation": "quad_flat_log", "alpha": 0.04, "com": 500.0,
        "contacts": ["left_sole_link", "right_sole_link"]});
    // ... before the collision threshold was recorded: built with the surface threshold
    let old = AvoidScenario { collision_threshold: CollisionThreshold::Surface, ..AvoidScenario::wb22() };
    assert_eq!(AvoidScenario::from_json(&v).unwrap(), old);
    let mut recorded = v.clone();
    recorded["collision_threshold"] = json!("surface");
    assert_eq!(old.to_json(), recorded);
    recorded["collision_threshold"] = json!("axis");
    assert_eq!(AvoidScenario::from_json(&recorded).unwrap(), AvoidScenario::wb22());
    // absent keys take the defaults
    let p = AvoidScenario::from_json(&json!({"hand": 3.0, "hand_activation": "quadratic"})).unwrap();
    assert_eq!((p.hand, p.hand_activation, p.ureg), (Weight::Same(3.0), HandActivation::Quadratic, 0.01));
}

#[test]
fn the_collision_threshold_is_the_thesis_axis_distance_by_default() {
    let s = AvoidScenario::arm6();
    assert_eq!(s.collision_threshold, CollisionThreshold::Axis);
    // thesis Sec. 7.4.2: the cost starts 15 cm from the pole's centre, 8 cm of clearance
    assert_eq!(s.collision_alpha(0.02), 0.15);
    assert!((s.activation_clearance(0.02) - 0.08).abs() < 1e-12);
    let surface = AvoidScenario { collision_threshold: CollisionThreshold::Surface, ..s };
    assert!((surface.collision_alpha(0.02) - 0.22).abs() < 1e-12);
    assert!((surface.activation_clearance(0.02) - 0.15).abs() < 1e-12);
    assert_eq!("surface".parse::<CollisionThreshold>().unwrap(), CollisionThreshold::Surface);
    assert_eq!(CollisionThreshold::Axis.name().parse::<CollisionThreshold>().unwrap(), CollisionThreshold::Axis);
    let e = message("centre".parse::<CollisionThreshold>().unwrap_err());
    assert!(e.contains("'axis' or 'surface', got 'centre'"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"collision_threshold": "centre"})).unwrap_err());
    assert!(e.contains("unknown variant `centre`"), "{e}");
}

fn message(e: ScenarioError) -> String {
    e.to_string()
}

#[test]
fn avoid_parameters_reject_unknown_and_mistyped_fields() {
    let e = message(AvoidScenario::from_json(&json!({"w_collision": 10000.0})).unwrap_err());
    assert!(e.starts_with("ocp_params: unknown field `w_collision`"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"capsule": {"from": "a", "to": "gripper_left_joint", "radius": 0.05, "colour": 1}})).unwrap_err());
    assert!(e.contains("unknown field `colour`"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"capsule": {"from": "a", "radius": 0.05}})).unwrap_err());
    assert!(e.contains("missing field `to`"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"hand": "heavy"})).unwrap_err());
    assert!(e.contains("a number or [running, terminal]"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"hand_activation": "cubic"})).unwrap_err());
    assert!(e.contains("unknown variant `cubic`"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"d_min": -1.0})).unwrap_err());
    assert!(e.contains("ocp_params.d_min"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"T": 0})).unwrap_err());
    assert!(e.contains("T >= 1"), "{e}");
    let e = message(AvoidScenario::from_json(&json!({"hand_frame": "wrist"})).unwrap_err());
    assert!(e.contains("capsule.to must be the hand frame"), "{e}");
}

#[test]
fn obstacles_round_trip_and_name_bad_fields() {
    let o = Obstacle::pole(Pole { x: 0.5, y: -0.2, z: 0.1, radius: 0.03, length: 1.5 }, TaskFrame::BaseAtStart);
    let v = o.to_json();
    assert_eq!(v, json!({"type": "pole", "x": 0.5, "y": -0.2, "z": 0.1, "radius": 0.03, "length": 1.5, "axis": "z", "frame": "base at half_sitting"}));
    assert_eq!(Obstacle::from_json(&v).unwrap(), o);
    // the datasets' minimal form: defaults for z, axis and frame
    let o = Obstacle::from_json(&json!({"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0})).unwrap();
    assert_eq!((o.as_pole().unwrap(), o.frame()), (Pole::default(), TaskFrame::Base));
    let e = message(Obstacle::from_json(&json!({"type": "pole", "y": 0.3})).unwrap_err());
    assert!(e.starts_with("obstacle: missing field `x`"), "{e}");
    let e = message(Obstacle::from_json(&json!({"type": "pole", "x": 0.6, "y": 0.3, "height": 2.0})).unwrap_err());
    assert!(e.contains("unknown field `height`"), "{e}");
    let e = message(Obstacle::from_json(&json!({"type": "box"})).unwrap_err());
    assert!(e.contains("unknown variant `box`"), "{e}");
    let e = message(Obstacle::from_json(&json!({"type": "pole", "x": 0.6, "y": 0.3, "length": 0.0})).unwrap_err());
    assert!(e.contains("longer than 0"), "{e}");
}

#[test]
fn pole_geometry() {
    let p = Pole::from_z_range(0.6, 0.3, -1.0, 1.0, 0.02);
    assert_eq!(p, Pole::default());
    assert_eq!((Pole::on_floor().z_min(), Pole::on_floor().z_max()), (0.0, 2.0));
    let r = nalgebra::Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let m = p.mapped(&r, &nalgebra::Vector3::new(0.1, 0.0, 1.0));
    assert!((m.x - (0.1 - 0.3)).abs() < 1e-15 && (m.y - 0.6).abs() < 1e-15 && (m.z - 1.0).abs() < 1e-15, "{m:?}");
}

#[test]
fn a_pole_range_round_trips_and_bad_ranges_are_refused() {
    use memmo_scenario::{Obstacle, Pole, PoleRange, TaskFrame, BASE_CLEARANCE};
    let r = PoleRange::parse("0.55:0.65, 0.25:0.35").expect("range");
    assert_eq!(r, PoleRange { x: [0.55, 0.65], y: [0.25, 0.35] });
    let o = Obstacle::pole_in_range(Pole::default(), r, TaskFrame::Base);
    let back = Obstacle::from_json(&serde_json::from_str(&o.to_json().to_string()).unwrap()).expect("round trip");
    assert_eq!(back, o);
    assert_eq!((back.pole_range(), back.key_dim()), (Some(r), 2));
    let p = back.as_pole().unwrap();
    assert!((p.x - 0.6).abs() < 1e-12 && (p.y - 0.3).abs() < 1e-12, "the axis is the range's centre");
    // a one-pole obstacle writes no range (files of earlier versions read the same)
    let one = Obstacle::pole(Pole::default(), TaskFrame::Base);
    assert!(one.to_json().get("range").is_none() && one.key_dim() == 0);
    // samples: inside, a prefix of a longer draw, a fixed coordinate for a zero-width axis
    let s = r.sample(40, 9);
    assert!(s.iter().all(|p| r.contains(*p)) && r.sample(10, 9)[..] == s[..10]);
    let line = PoleRange { x: [0.6, 0.6], y: [0.2, 0.4] };
    assert!(line.sample(5, 1).iter().all(|p| p[0] == 0.6));
    for (text, why) in [
        ("0.65:0.55,0.25:0.35", "empty"),
        ("0.55:0.65,0.35:0.25", "empty"),
        ("0.1:0.2,0.1:0.2", "overlaps the robot base"),
        ("-0.5:0.5,0.2:0.25", "overlaps the robot base"),
        ("0.55:0.65", "expected XMIN:XMAX,YMIN:YMAX"),
        ("0.55:0.65,0.25", "expected XMIN:XMAX,YMIN:YMAX"),
        ("0.55:inf,0.25:0.35", "finite"),
    ] {
        let e = PoleRange::parse(text).unwrap_err().to_string();
        assert!(e.contains(why), "{text}: {e}");
    }
    assert!((PoleRange { x: [0.3, 0.5], y: [-0.1, 0.1] }.distance_to_base_axis() - 0.3).abs() < 1e-12);
    assert!(PoleRange { x: [BASE_CLEARANCE, 0.5], y: [-0.1, 0.1] }.check().is_ok());
    let v = serde_json::json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [0.5, 0.7], "y": [0.2, 0.4], "z": [0, 1]}});
    assert!(Obstacle::from_json(&v).unwrap_err().to_string().contains("unknown field `z`"));
}
