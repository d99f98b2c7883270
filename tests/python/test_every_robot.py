"""Every robot example-robot-data ships, loaded by memmo and by Pinocchio 4.0.0 from the same URDF
(fixed base): same tree, frames and inertias, and the same kinematics and dynamics on random
states. Visual, material and extension elements never stop memmo (iCub's `<texture/>` without a
file used to); the URDFs Pinocchio itself rejects are listed below with the reason, and memmo
rejects them too.
"""

import glob
import os

import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import assert_close, random_state, se3_to_h, sym_upper

ROBOTS = memmo.robot_data_dir()
FILES = sorted(os.path.relpath(f, ROBOTS) for f in glob.glob(os.path.join(ROBOTS, "**", "*.urdf"), recursive=True))
# URDFs that Pinocchio (urdfdom) refuses, with its reason: not cross-checked.
PINOCCHIO_REJECTS = {
    "falcon_description/urdf/falcon.urdf": "child link [Z_propeller] of joint [top_propeller_joint] not found",
    "ur_description/urdf/ur3.urdf": "No name given for the robot",
}
TOL = 1e-9


def test_the_robot_list_is_the_one_documented(capfd):
    assert len(FILES) >= 70, f"only {len(FILES)} URDFs under {ROBOTS}"
    rejected = {}
    for rel in FILES:
        capfd.readouterr()
        try:
            pin.buildModelFromUrdf(os.path.join(ROBOTS, rel))
        except Exception as e:  # noqa: BLE001 - the reason (urdfdom prints it) is what is compared
            rejected[rel] = str(e) + capfd.readouterr().err
    assert sorted(rejected) == sorted(PINOCCHIO_REJECTS)
    for rel, why in PINOCCHIO_REJECTS.items():
        assert why in rejected[rel]
    # memmo refuses the tree Pinocchio cannot build (a joint's child link is missing).
    with pytest.raises(ValueError, match="Z_propeller|link"):
        memmo.Model.from_urdf(os.path.join(ROBOTS, "falcon_description/urdf/falcon.urdf"))


@pytest.mark.parametrize("rel", [f for f in FILES if f not in PINOCCHIO_REJECTS])
def test_memmo_loads_and_matches_pinocchio(rel):
    path = os.path.join(ROBOTS, rel)
    pm = pin.buildModelFromUrdf(path)
    mm = memmo.Model.from_urdf(path)
    assert (mm.nq, mm.nv, mm.njoints, mm.nframes) == (pm.nq, pm.nv, pm.njoints, pm.nframes)
    assert list(mm.names) == list(pm.names) and list(mm.parents) == list(pm.parents)
    assert mm.frame_names == [f.name for f in pm.frames]
    for j in range(pm.njoints):
        assert_close(mm.joint_placement(j), se3_to_h(pm.jointPlacements[j]), TOL, f"{rel} joint placement {j}")
        mass, lever, inertia = mm.inertia(j)
        assert_close(mass, pm.inertias[j].mass, TOL, f"{rel} mass {j}")
        assert_close(lever, pm.inertias[j].lever, TOL, f"{rel} lever {j}")
        assert_close(inertia, pm.inertias[j].inertia, TOL, f"{rel} inertia {j}")
    for what, ours, ref in (("lower", mm.lower_position_limit, pm.lowerPositionLimit), ("upper", mm.upper_position_limit, pm.upperPositionLimit), ("effort", mm.effort_limit, pm.effortLimit), ("velocity", mm.velocity_limit, pm.velocityLimit)):
        ours, ref = np.asarray(ours), np.asarray(ref)
        inf = np.isinf(ref)
        assert np.array_equal(ours[inf], ref[inf]), f"{rel} {what} limits: unbounded entries differ"
        assert_close(ours[~inf], ref[~inf], TOL, f"{rel} {what} limits")
    if pm.nv == 0:
        return
    md, pd = mm.create_data(), pm.createData()
    rng = np.random.default_rng(7)
    for _ in range(10):
        q, v, a, tau = random_state(pm, rng)
        memmo.forward_kinematics(mm, md, q, v, a)
        pin.forwardKinematics(pm, pd, q, v, a)
        pin.updateFramePlacements(pm, pd)
        memmo.update_frame_placements(mm, md)
        for f in range(pm.nframes):
            assert_close(memmo.frame_placement(mm, md, f), se3_to_h(pd.oMf[f]), TOL, f"{rel} oMf[{f}]")
        assert_close(memmo.rnea(mm, md, q, v, a), pin.rnea(pm, pd, q, v, a), TOL, f"{rel} rnea")
        assert_close(memmo.crba(mm, md, q), sym_upper(pin.crba(pm, pd, q)), TOL, f"{rel} crba")
        assert_close(memmo.compute_generalized_gravity(mm, md, q), pin.computeGeneralizedGravity(pm, pd, q), TOL, f"{rel} gravity")
