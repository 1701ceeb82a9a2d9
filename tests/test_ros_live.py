"""Integration over a live ROS 2 graph: the simulation bridge node (sim/ros_bridge/) and the
ROS backend (gazeteach/ros/node.py) in one process, talking through DDS with rclpy.

Runs only where rclpy (ROS 2 Jazzy) imports, with control_msgs and vision_msgs installed; skipped
here otherwise. On a ROS machine (README, "ROS 2"):

    source /opt/ros/jazzy/setup.bash
    .venv-ros/bin/python -m pytest -q tests/test_ros_live.py
"""

import os
import threading

import pytest

rclpy = pytest.importorskip("rclpy", reason="rclpy (ROS 2 Jazzy) is not importable: source /opt/ros/jazzy/setup.bash")
pytest.importorskip("control_msgs", reason="control_msgs is not installed (apt install ros-jazzy-control-msgs)")
pytest.importorskip("vision_msgs", reason="vision_msgs is not installed (apt install ros-jazzy-vision-msgs)")


@pytest.mark.slow
def test_teach_one_object_over_ros(tmp_path):
    from app.session import run_session
    from gazeteach.config import SessionConfig
    from gazeteach.ros.params import DEFAULT_FILE, load_params
    from sim.ros_bridge import BridgeNode, sim_params
    from tests.conftest import scenario_from

    params_file = os.path.join(os.path.dirname(DEFAULT_FILE), "sim.yaml")
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    rclpy.init()
    bridge = BridgeNode(sc, sim_params(load_params(params_file)))
    t = threading.Thread(target=bridge.spin, daemon=True)
    t.start()
    rep = run_session(
        "ros", sc, str(tmp_path / "s"), SessionConfig(), quiet=True, max_sim_s=400, params=params_file, bag=True
    )
    assert rep["final_status"] == "SUCCESS"
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["frames"] >= 10
    assert rep["bag"]["error"] is None and rep["bag"]["messages"]["/gazeteach/wrist/image_raw"] == o["frames"]
