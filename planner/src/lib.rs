//! Constrained sampling planner (in progress).
