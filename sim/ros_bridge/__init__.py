"""The PyBullet world over exactly the ROS interfaces the ROS backend uses.

- ``SimBridge``: pure. Turns the simulated world into the messages a real robot and headset would
  publish (TF, gaze rays, both cameras' colour/depth/CameraInfo, joint states, the person's
  answers) and applies what the supervisor sends (the box, messages, the FollowJointTrajectory
  goal) to the simulated person and arm.
- ``LoopbackBackend`` (``--backend loopback``): the ROS backend's own ports (``gazeteach.ros.ports``)
  fed by ``SimBridge`` in process, every message serialised to CDR and back with rosbags' Jazzy
  types, TF through ``TfTree``. The same tree runs over it on a machine without ROS.
- ``python -m sim.ros_bridge --params FILE`` (node.py) (on a ROS 2 machine): a node that publishes the world
  with rclpy at wall-clock rate and serves the arm's action, so ``gazeteach teach --backend ros``
  is integration-tested against the simulation (see README, "ROS 2").
"""

from .bridge import SIM_EE_LINK, SIM_JOINTS, SIM_URDF, SimBridge, sim_params
from .loopback import LoopbackBackend

__all__ = ["SIM_EE_LINK", "SIM_JOINTS", "SIM_URDF", "LoopbackBackend", "SimBridge", "sim_params"]
