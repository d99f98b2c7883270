"""The scenario crate from Python: the avoid parameters a library stores (`avoid_scenario`) build
the same OCP as the defaults, a changed weight changes the cost, and a bad key is named."""
import numpy as np
import pytest

import memmo


def _cost(ocp):
    return ocp.problem.calc(list(ocp.xs), list(ocp.us))


@pytest.mark.parametrize("robot", ["talos-arm6", "talos-wb22"])
def test_avoid_scenario_is_the_default_ocp(robot):
    s = memmo.ocp.avoid_scenario(robot)
    assert s["T"] == 100 and s["hand"] == [5.0, 50.0] and s["capsule"]["to"] == s["hand_frame"]
    assert ("com" in s) == (robot == "talos-wb22")
    a = memmo.ocp.avoid(robot=robot)
    b = memmo.ocp.avoid(robot=robot, scenario=s)
    assert _cost(a) == _cost(b)
    heavier = dict(s, collision=[2e4, 2e4], hand=[10.0, 100.0])
    c = memmo.ocp.avoid(robot=robot, scenario=heavier)
    assert np.isfinite(_cost(c)) and _cost(c) > _cost(a)


def test_avoid_scenario_names_a_bad_key():
    with pytest.raises(ValueError, match="unknown field `w_collision`"):
        memmo.ocp.avoid(scenario={"w_collision": 1e4})
    with pytest.raises(ValueError, match="capsule.to must be the hand frame"):
        memmo.ocp.avoid(scenario={"hand_frame": "arm_left_7_joint"})
    with pytest.raises(ValueError, match="T >= 1"):
        memmo.ocp.avoid(scenario={"T": 0})
