"""The robot's camera errors (sim/world.py, world.preset imperfect): the cameras render from the
true poses, and the frames and the arm carry only the estimates."""

import numpy as np
import pytest

from gazeteach.geometry import invert
from sim.backend import SimBackend
from sim.scenario import ScenarioError, parse_scenario

BASE = {
    "seed": 5,
    "objects": [{"name": "m", "class": "mug", "xy": [0.5, 0.1]}],
    "teach": [{"object": "m"}],
}


def error_of(T_est, T_true):
    E = invert(T_true) @ T_est
    angle = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(E[:3, 3])), float(angle)


@pytest.fixture(scope="module")
def backends():
    ideal = SimBackend(parse_scenario(BASE, "ideal"))
    bad = SimBackend(parse_scenario(BASE | {"world": {"preset": "imperfect"}}, "imperfect"))
    yield ideal, bad
    ideal.close()
    bad.close()


def test_ideal_robot_knows_its_cameras(backends):
    ideal, _ = backends
    f = ideal.body_camera.capture()
    assert np.allclose(f.T_base_cam, ideal.world.T_base_body)
    assert np.allclose(ideal.arm.T_ee_camera, ideal.world.T_ee_cam)
    assert ideal.truth.robot_errors["hand_eye_error_m"] == 0.0


def test_imperfect_robot_sees_the_truth_but_carries_estimates(backends):
    ideal, bad = backends
    fi, fb = ideal.body_camera.capture(), bad.body_camera.capture()
    assert np.array_equal(fi.rgb, fb.rgb)  # the same image: the camera did not move
    m, deg = error_of(fb.T_base_cam, bad.world.T_base_body)
    assert m == pytest.approx(0.003) and deg == pytest.approx(1.7)
    m, deg = error_of(bad.arm.T_ee_camera, bad.world.T_ee_cam)
    assert m == pytest.approx(0.002) and deg == pytest.approx(0.3)
    w = bad.wrist_camera.capture()
    assert np.allclose(w.T_base_cam, bad.world.link_pose(bad.world.ee_link) @ bad.arm.T_ee_camera)
    assert not np.allclose(w.T_base_cam, bad.world.wrist_camera_pose())
    assert bad.truth.robot_errors == {
        "body_extrinsic_error_m": 0.003,
        "body_extrinsic_error_deg": 1.7,
        "hand_eye_error_m": 0.002,
        "hand_eye_error_deg": 0.3,
    }


def test_world_preset_is_checked():
    with pytest.raises(ScenarioError, match="world.preset"):
        parse_scenario(BASE | {"world": {"preset": "shaky"}}, "t")
    sc = parse_scenario(BASE | {"world": {"preset": "imperfect", "hand_eye_error_m": 0.01}}, "t")
    assert sc.world["hand_eye_error_m"] == 0.01 and sc.world["body_extrinsic_error_deg"] == 1.7


def test_a_park_pose_that_blocks_the_body_camera_is_refused_at_start_up():
    from sim.backend import ParkPoseError

    blocking = [0, 0.3, 0, -1.0, 0, 1.3, 0.8]  # the Panda reaching over the table (hides 34 % of it, measured)
    with pytest.raises(ParkPoseError, match=r"park pose .* stands between the body camera and the table"):
        SimBackend(parse_scenario(BASE | {"world": {"park_q": blocking}}, "blocking"))
    b = SimBackend(parse_scenario(BASE, "default park"))  # the Panda's own park pose hides 3.5 % of the table
    try:
        table, per_object = b.world.arm_occlusion()
        assert table < SimBackend.PARK_MAX_TABLE_HIDDEN and max(per_object.values()) < 0.05
    finally:
        b.close()
