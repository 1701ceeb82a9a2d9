# Parameters for the simulated robot behind sim/ros_bridge.py (a Panda; the sim's frames): give the same file
# to the bridge and to the supervisor: `python -m sim.ros_bridge --params F` and
# `gazeteach teach --backend ros --params F`. Generated from sim.ros_bridge.sim_params(); the test checks it.
gazeteach:
  ros__parameters:
    base_frame: base_link
    headset_frame: unity_world
    eye_frame: ''
    calibration_static: false
    tf_timeout_s: 0.05
    gaze_hitpoint_topic: ''
    gaze_ray_topic: /hololens2/gaze
    gaze_ray_axis: x
    gaze_max_age_s: 2.0
    gaze_max_future_s: 0.2
    gaze_qos: {depth: 50, reliability: reliable, durability: volatile}
    body_camera:
      image: /azure_kinect/rgb/image_rect_color
      depth: /azure_kinect/depth_to_rgb/image_raw
      info: /azure_kinect/rgb/camera_info
      cloud: ''
      frame: body_camera_optical
      sync_slop_s: 0.02
      stale_s: 1.0
      require_rectified: true
      qos: {depth: 5, reliability: best_effort, durability: volatile}
    wrist_camera:
      image: /realsense2/color/image_raw
      depth: /realsense2/aligned_depth_to_color/image_raw
      info: /realsense2/color/camera_info
      cloud: ''
      frame: wrist_camera_optical
      sync_slop_s: 0.02
      stale_s: 0.5
      require_rectified: true
      qos: {depth: 5, reliability: best_effort, durability: volatile}
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    joint_states_topic: /joint_states
    trajectory_action: /joint_trajectory_controller/follow_joint_trajectory
    trajectory_dt_s: 0.05
    action_timeout_s: 5.0
    joint_state_max_age_s: 0.5
    urdf: franka_panda/panda.urdf
    ee_link: panda_grasptarget
    wrist_camera_frame: wrist_camera_optical
    ik_service: ''
    ik_group: arm
    ik_timeout_s: 0.1
    max_velocity: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
    max_acceleration: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
    max_jerk: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
    table_min: [0.0, -1.2, -0.165]
    table_max: [1.2, 1.2, -0.135]
    confirm_topic: /hololens2/confirm
    class_name_topic: /hololens2/class_name
    more_objects_topic: /hololens2/more_objects
    more_objects_default: false
    box_topic: /segmented/bounding_box_3d
    markers_topic: /gazeteach/markers
    message_topic: /gazeteach/message
    progress_topic: /gazeteach/progress
    status_topic: /gazeteach/tree_status
    feedback_qos: {depth: 10, reliability: reliable, durability: transient_local}
