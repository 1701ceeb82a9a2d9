"""Arms other than the Panda (sim/scenarios/iiwa.yaml, xarm6.yaml): the world takes any URDF arm
of 6 or more joints, and planning keeps every IK solution and trajectory inside its limits."""

import numpy as np
import pytest

from gazeteach.arc import plan_arc, ready_joints
from gazeteach.config import SessionConfig
from gazeteach.trajectory import Limits, limit_violations
from gazeteach.types import ObjectEstimate
from sim.backend import SimBackend
from sim.scenario import WORLD_KEYS, ScenarioError, load_scenario, parse_scenario

BASE = {
    "seed": 5,
    "objects": [{"name": "m", "class": "mug", "xy": [0.45, 0.1]}],
    "teach": [{"object": "m"}],
}


def _estimate(world, name):
    lo, hi = (np.asarray(v, float) for v in world.object_aabb(name))
    return ObjectEstimate(np.zeros((0, 3)), lo, hi, (lo + hi) / 2, hi - lo, 0.0, None)


@pytest.mark.parametrize("scenario, dof", [("iiwa", 7), ("xarm6", 6)])
def test_another_arm_plans_its_arc_inside_its_limits(scenario, dof):
    sc = load_scenario(scenario)
    assert sc.world.robot_urdf != "franka_panda/panda.urdf" and sc.objects  # the default's objects (extends)
    world = {k: getattr(sc.world, k) for k in WORLD_KEYS}  # the scenario file's world block, as it reads it
    b = SimBackend(parse_scenario(BASE | {"world": world}, scenario))
    try:
        arm = b.arm
        assert len(arm.joint_names) == dof and len(arm.limits.max_velocity) == dof
        ready = ready_joints(arm)  # none given: found by IK, inside the limits
        assert np.all(ready >= arm.limits.lower) and np.all(ready <= arm.limits.upper)
        assert np.linalg.norm(arm.fk(ready)[:3, 3] - [0.385, 0.0, 0.509]) < 0.01
        cfg = SessionConfig()
        plan = plan_arc(arm, _estimate(b.world, "m"), cfg.arc, cfg.trajectory, arm.joint_positions())
        assert plan.fraction >= 0.6 and len(plan.joints) >= 20
        lim = Limits(arm.limits.max_velocity, arm.limits.max_acceleration, arm.limits.max_jerk)
        for tr in (plan.approach, plan.sweep, plan.retreat):
            lo, hi = tr.position_bounds()
            assert np.all(lo >= arm.limits.lower - 1e-6) and np.all(hi <= arm.limits.upper + 1e-6)
            v = limit_violations(tr, lim, dt=0.01)
            assert v["velocity"] == v["acceleration"] == v["jerk"] == 0
        # the camera poses it planned are the ones the arm reaches
        for q, T_cam in zip(plan.joints[::6], plan.camera_poses[::6]):
            assert np.allclose(arm.fk(q) @ arm.T_ee_camera, T_cam, atol=0.01)
    finally:
        b.close()


@pytest.mark.parametrize(
    "world, message",
    [
        ({"robot_urdf": "kuka_iiwa/model.urdf"}, r"world.park_q is not set for kuka_iiwa/model.urdf"),
        ({"robot_urdf": "kuka_iiwa/model.urdf", "park_q": [0.0] * 6}, r"world.park_q needs 7 finite numbers"),
        ({"robot_urdf": "xarm/xarm6_robot.urdf", "park_q": [0.0] * 7}, r"has 6 revolute joints; world.arm_dof is 7"),
        (
            {
                "robot_urdf": "kuka_iiwa/model.urdf",
                "park_q": [-2.5, 0.5, 0, -2.0, 0, 1.5, 0],
                "ready_q": [0, 0, 0, 2.5, 0, 0, 0],
            },
            r"world.ready_q leaves the joint limits of \['lbr_iiwa_joint_4'\]",
        ),
        ({"robot_urdf": "kuka_iiwa/model.urdf", "park_q": [0.0] * 7, "ee_link": "hand"}, r"world.ee_link 'hand'"),
        ({"robot_urdf": "no_such_arm.urdf"}, r"cannot load world.robot_urdf"),
    ],
)
def test_a_world_block_that_cannot_be_built_says_which_setting(world, message):
    with pytest.raises(ScenarioError, match=message):
        SimBackend(parse_scenario(BASE | {"world": world}, "arm"))


def test_a_scenario_extends_another(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("extends: default\nname: mine\nseed: 11\n")
    sc, base = load_scenario(str(f)), load_scenario("default")
    assert sc.seed == 11 and sc.name == "mine" and [o.name for o in sc.objects] == [o.name for o in base.objects]
    f.write_text("extends: " + str(f) + "\n")
    with pytest.raises(ScenarioError, match="extends itself"):
        load_scenario(str(f))
