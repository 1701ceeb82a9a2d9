# The default scenario on a KUKA LBR iiwa 14 R820 (pybullet_data's kuka_iiwa/model.urdf, 7 joints) instead of
# the Panda: `gazeteach teach --scenario iiwa`.
extends: default
name: iiwa
world:
  robot_urdf: kuka_iiwa/model.urdf
  arm_dof: 7
  ee_link: lbr_iiwa_link_7            # the flange: the wrist camera 1 cm in front of it
  # swung back and folded: hides 0 % of the table from the body camera (searched over a grid, measured)
  park_q: [-2.5, 0.5, 0.0, -2.0, 0.0, 1.5, 0.0]
  # the URDF says 10 rad/s for every joint; the datasheet's (KUKA LBR iiwa 14 R820: 85, 85, 100, 75, 130,
  # 135, 135 deg/s); acceleration and jerk from kinematics.fallback_limits
  joint_vmax: [1.484, 1.484, 1.745, 1.309, 2.269, 2.356, 2.356]
