"""The ROS 2 (Jazzy) side of gazeteach.

- ``params``: topics, frames, QoS and timeouts from one YAML file.
- ``msgs`` / ``convert``: message types and pure conversions between ROS messages and gazeteach's
  numpy types. They work on rosbags' Jazzy types (tested here) and on rclpy's (on a ROS machine).
- ``ports``: the backend's ports (Calibration, GazeSource, Camera, Arm, Teacher) as plain classes
  fed by message callbacks, with TF and the action client injected, so they are tested without ROS.
- ``node``: the rclpy wiring (subscriptions, publishers, tf2, the action client, an executor thread).

Nothing here imports rclpy at module level; only ``node`` does, when a backend is built.
"""
