//! The planner's typed outcomes and their string forms (the library's failure reasons and the
//! CLI's `--simplify`).
use memmo_planner::collision::Hit;
use memmo_planner::{DenseCheck, DenseInvalid, PlannerError, Reject, Simplify};

#[test]
fn simplify_parses_its_four_names_and_refuses_a_misspelt_one() {
    for (s, v) in [("rope", Simplify::Rope), ("partial", Simplify::Partial), ("full", Simplify::Full), ("none", Simplify::None)] {
        assert_eq!(s.parse::<Simplify>().unwrap(), v);
        assert_eq!(v.to_string(), s);
    }
    match "ropes".parse::<Simplify>() {
        Err(PlannerError::InvalidArgument(m)) => assert!(m.contains("'ropes'") && m.contains("rope, partial, full or none"), "{m}"),
        other => panic!("a misspelt simplification must be refused, got {other:?}"),
    }
}

#[test]
fn a_refused_dense_state_keeps_the_library_reason_format() {
    let cases = [
        (DenseCheck::Projection, 3, "dense_invalid:projection@3"),
        (DenseCheck::Feet, 0, "dense_invalid:feet@0"),
        (DenseCheck::Rejected(Reject::Limits), 100, "dense_invalid:limits@100"),
        (DenseCheck::Rejected(Reject::Com), 7, "dense_invalid:com@7"),
        (DenseCheck::Rejected(Reject::Collision(Hit::Pole(2))), 37, "dense_invalid:collision@37"),
        (DenseCheck::Rejected(Reject::Collision(Hit::SelfPair(1, 4))), 12, "dense_invalid:self_collision@12"),
    ];
    for (check, knot, s) in cases {
        assert_eq!(DenseInvalid { check, knot }.to_string(), s);
    }
}

#[test]
fn a_task_status_is_typed_and_keeps_the_library_strings() {
    use memmo_planner::PlanStatus;
    let dense = DenseInvalid { check: DenseCheck::Feet, knot: 4 };
    let cases = [
        (PlanStatus::Ok, "ok"),
        (PlanStatus::NoGoal("ik_failed"), "ik_failed"),
        (PlanStatus::PlanTimeout, "plan_timeout"),
        (PlanStatus::DenseInvalid(dense), "dense_invalid:feet@4"),
        (PlanStatus::Ompl("RuntimeError: bad state".into()), "error:ompl:RuntimeError: bad state"),
    ];
    for (status, s) in cases {
        assert_eq!(status.is_ok(), s == "ok", "{s}");
        assert_eq!(status.to_string(), s);
    }
}
