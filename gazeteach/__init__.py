"""gazeteach: teach a robot unknown objects by human gaze.

The library holds the algorithms (plain functions on numpy arrays), the data types, the ports the
behaviour tree talks through, and the CLI. It never imports pybullet, rclpy or the tree leaves at
module level (see DESIGN.md: trees -> behaviours -> gazeteach <- sim).
"""

__version__ = "0.1.0"
