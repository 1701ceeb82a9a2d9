# The default scenario on a UFACTORY xArm6 (pybullet_data's xarm/xarm6_robot.urdf, 6 joints) instead of the
# Panda: `gazeteach teach --scenario xarm6`. Velocity limits from the URDF (180 deg/s, the datasheet's);
# acceleration and jerk from kinematics.fallback_limits.
extends: default
name: xarm6
world:
  robot_urdf: xarm/xarm6_robot.urdf
  arm_dof: 6
  ee_link: link6                      # the flange: the wrist camera 1 cm in front of it
  park_q: [-1.9, 0.5, -1.5, 0.0, 0.5, 0.0]   # swung back: hides 0 % of the table (searched over a grid, measured)
