# gazeteach ROS 2 backend parameters: the original system's topics and frames (HRI'23:
# Kinova Jaco2 j2n6s300, Azure Kinect body camera, RealSense wrist camera, HoloLens 2 via rosbridge).
# Every key, its unit and where its default comes from: gazeteach/ros/params.py. Copy this file and edit it
# for your robot; `gazeteach teach --backend ros --params FILE` refuses unknown keys and bad values.
# It is also a ROS 2 parameters file (node gazeteach, ros__parameters).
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
      frame: ''
      sync_slop_s: 0.02
      stale_s: 1.0
      require_rectified: true
      qos: {depth: 5, reliability: best_effort, durability: volatile}
    wrist_camera:
      image: /realsense2/color/image_raw
      depth: /realsense2/aligned_depth_to_color/image_raw
      info: /realsense2/color/camera_info
      cloud: ''
      frame: ''
      sync_slop_s: 0.02
      stale_s: 0.5
      require_rectified: true
      qos: {depth: 5, reliability: best_effort, durability: volatile}
    joint_names: [j2n6s300_joint_1, j2n6s300_joint_2, j2n6s300_joint_3, j2n6s300_joint_4, j2n6s300_joint_5, j2n6s300_joint_6]
    joint_states_topic: /joint_states
    trajectory_action: /joint_trajectory_controller/follow_joint_trajectory
    trajectory_dt_s: 0.05
    action_timeout_s: 5.0
    joint_state_max_age_s: 0.5
    urdf: ''
    ee_link: realsense2_end_effector
    wrist_camera_frame: realsense2_color_optical_frame
    ik_service: /compute_ik
    ik_group: arm
    ik_timeout_s: 0.1
    max_velocity: []
    max_acceleration: []
    max_jerk: []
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
