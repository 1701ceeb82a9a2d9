"""gazeteach: teach a robot unknown objects by human gaze.

The library: the algorithms (plain functions on numpy arrays), the data types, the ports the
behaviour tree talks through, storage, configuration and the ROS conversions. It imports none of
trees, behaviours, sim, app or bench (ARCHITECTURE.md, checked by lint-imports), and pybullet and
rclpy only inside the adapters that need them.
"""

__version__ = "0.1.0"
