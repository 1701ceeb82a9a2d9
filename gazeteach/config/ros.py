"""The ROS 2 backend's parameters as sections of the config model: topic names, frames, QoS and
timeouts (loaded from YAML by ``gazeteach.ros.params``; their table in docs/config.md is ``ros``).

Defaults follow the original system's topics and frames
(``shared/reference/original-system-and-bt-anchors.md`` §1.2, §1.7); where ours differ, the
description says why. A key given for a camera or a QoS profile changes that key only.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .base import ConfigError, section, setting, setting_factory

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]
Positive = Annotated[float, Field(gt=0)]


class ParamsError(ConfigError):
    """A ROS parameter that cannot be used; the message names the file, the key and why."""


@section
class QoS:
    depth: int = setting(5, "history depth (original: queue 1 for cloud/gaze, 5 for images)", ge=1)
    reliability: Reliability = setting(
        "reliable",
        "sensor drivers often publish best_effort: a reliable subscriber then receives nothing, so match the driver",
    )
    durability: Durability = setting("volatile", "transient_local: a late subscriber gets the last message")


@section
class CameraTopics:
    image: str = setting("", "sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8/mono8")
    depth: str = setting("", "sensor_msgs/Image, 16UC1 (mm) or 32FC1 (m), registered to the colour image")
    info: str = setting("", "sensor_msgs/CameraInfo of the colour image (rectified: see require_rectified)")
    cloud: str = setting(
        "",
        "sensor_msgs/PointCloud2, organised, in the optical frame: used instead of `depth` when depth is '' "
        "(an RGB-D driver that only publishes clouds)",
    )
    frame: str = setting("", "optical frame; '' = the frame_id of the images")
    sync_slop_s: float = setting(
        0.02,
        "s; colour, depth and info within this are one frame (exact sync in the original, "
        "message_filters::TimeSynchronizer; drivers stamp them equally)",
        ge=0,
    )
    stale_s: float = setting(1.0, "s; a newest frame older than this means the camera stopped publishing", gt=0)
    require_rectified: bool = setting(
        True,
        "refuse CameraInfo with distortion (the original subscribes image_rect_color, because "
        "PinholeCameraModel::project3dToPixel outputs rectified pixels)",
    )
    qos: QoS = setting_factory(lambda: QoS(depth=5, reliability="best_effort"), "the subscriptions' QoS")


def _camera(image: str, depth: str, info: str, **kw) -> CameraTopics:
    return CameraTopics(image=image, depth=depth, info=info, **kw)


@section
class RosParams:
    # frames (ROS style names)
    base_frame: str = setting("base_link", "the robot's base frame; every pose the tree uses is in it")
    headset_frame: str = setting(
        "unity_world",
        "the headset's world-anchored frame the gaze is in (original: unity_world); calibration = TF "
        "base_frame <- headset_frame (the original published unity_world -> odom from its QR calibration, §1.7)",
    )
    eye_frame: str = setting(
        "",
        "TF frame of the eyes (the head pose), for hit points without a ray topic: the ray runs from it "
        "through the hit point. '' = the latest ray's origin",
    )
    calibration_static: bool = setting(False, "true: a /tf_static calibration is always fresh (stamp ignored)")
    tf_timeout_s: float = setting(0.05, "s a TF lookup may wait (the tree ticks at 10 Hz)", gt=0)
    # gaze (geometry_msgs): hit points and/or rays; "" switches one off
    gaze_hitpoint_topic: str = setting(
        "",
        "PointStamped (original: /hololens2/gaze/hitpoint, frame unity_world); '' = off. segment.method gaze "
        "needs it (the headset's own hits). A hit stamped like a ray joins that ray's sample (the original "
        "publishes both for each sample); the ray carries the eye position",
    )
    gaze_ray_topic: str = setting(
        "/hololens2/gaze", "PoseStamped: position = eye, direction = the pose's gaze_ray_axis; '' = off"
    )
    gaze_ray_axis: Literal["x", "z"] = setting(
        "x", "REP-103 forward is x; a Unity pose converted without re-axing points z"
    )
    gaze_max_age_s: float = setting(2.0, "s; older samples are dropped as mis-stamped", gt=0)
    gaze_max_future_s: float = setting(
        0.2, "s; samples stamped further ahead of our clock are dropped as mis-stamped", ge=0
    )
    gaze_qos: QoS = setting_factory(lambda: QoS(depth=50), "the gaze subscriptions' QoS")
    # cameras
    body_camera: CameraTopics = setting_factory(
        lambda: _camera(
            "/azure_kinect/rgb/image_rect_color",
            "/azure_kinect/depth_to_rgb/image_raw",
            "/azure_kinect/rgb/camera_info",
        ),
        "the body camera (original: Azure Kinect)",
    )
    wrist_camera: CameraTopics = setting_factory(
        lambda: _camera(
            "/realsense2/color/image_raw",
            "/realsense2/aligned_depth_to_color/image_raw",
            "/realsense2/color/camera_info",
            stale_s=0.5,
        ),
        "the wrist camera (original: RealSense)",
    )
    # arm
    joint_names: list[str] = setting_factory(
        lambda: [f"j2n6s300_joint_{i}" for i in range(1, 7)], "the arm's joints, base to tip (original: Jaco2)"
    )
    joint_states_topic: str = setting(
        "/joint_states", "sensor_msgs/JointState (original: /j2n6s300_driver/out/joint_state)"
    )
    trajectory_action: str = setting(
        "/joint_trajectory_controller/follow_joint_trajectory",
        "control_msgs FollowJointTrajectory (ros2_control's default name; the original drove MoveIt instead)",
    )
    trajectory_dt_s: float = setting(
        0.05,
        "s between sampled JointTrajectory points (ruckig's trajectory is exact between them; 20 Hz keeps a "
        "30 s sweep at 600 points)",
        gt=0,
    )
    action_timeout_s: float = setting(
        5.0, "s to wait for the action server, and for it to accept a goal (original: 5 s)", gt=0
    )
    joint_state_max_age_s: float = setting(0.5, "s; older joint states mean the driver stopped", gt=0)
    urdf: str = setting("", "robot URDF for FK, local IK and collision checks (pybullet); required")
    ee_link: str = setting("realsense2_end_effector", "link the wrist camera is mounted on (original EE link)")
    wrist_camera_frame: str = setting(
        "realsense2_color_optical_frame", "T_ee_camera is looked up as ee_link <- this frame"
    )
    ik_service: str = setting(
        "/compute_ik", "moveit_msgs/srv/GetPositionIK; used when present, else local IK ('' = always local)"
    )
    ik_group: str = setting("arm", "MoveIt planning group (original: arm)")
    ik_timeout_s: float = setting(0.1, "s per IK request", gt=0)
    max_velocity: list[Positive] = setting_factory(list, "rad/s per joint; [] = the URDF's limits")
    max_acceleration: list[Positive] = setting_factory(
        list, "rad/s^2 per joint; [] = 2 x max_velocity (kinematics.fallback_limits)"
    )
    max_jerk: list[Positive] = setting_factory(list, "rad/s^3 per joint; [] = 20 x max_velocity")
    table_min: list[float] = setting_factory(
        lambda: [0.0, -1.2, -0.165], "m, base_frame: the table's lower corner, as a collision box"
    )
    table_max: list[float] = setting_factory(
        lambda: [1.2, 1.2, -0.135], "m: its upper corner (original: 2.4 x 2.4 x 0.03 m at z=-0.135 in root)"
    )
    # the person (headset) and feedback to them
    confirm_topic: str = setting("/hololens2/confirm", "std_msgs/Bool: true = confirm the shown box, false = reject")
    class_name_topic: str = setting("/hololens2/class_name", "std_msgs/String: the typed or spoken name")
    more_objects_topic: str = setting(
        "/hololens2/more_objects", "std_msgs/Bool: latched answer to 'teach another object?'"
    )
    more_objects_default: bool = setting(False, "the answer before any arrives")
    box_topic: str = setting("/segmented/bounding_box_3d", "vision_msgs/Detection3D (original topic)")
    markers_topic: str = setting("/gazeteach/markers", "visualization_msgs/MarkerArray: box + label, for RViz/Foxglove")
    message_topic: str = setting("/gazeteach/message", "std_msgs/String, JSON {level, text}: prompts and messages")
    progress_topic: str = setting("/gazeteach/progress", "diagnostic_msgs/KeyValue: key = phase, value = fraction 0..1")
    status_topic: str = setting("/gazeteach/tree_status", "std_msgs/String, JSON: the tick snapshot of status.jsonl")
    feedback_qos: QoS = setting_factory(
        lambda: QoS(depth=10, durability="transient_local"), "the feedback publishers' QoS (latched)"
    )

    def check(self, where: str = "params") -> "RosParams":
        """The checks across keys (each key's own type and range is checked as it is set)."""
        if not self.gaze_hitpoint_topic and not self.gaze_ray_topic:
            raise ParamsError(f"{where}: gaze_hitpoint_topic and gaze_ray_topic are both empty: set at least one")
        for cam in ("body_camera", "wrist_camera"):
            c = getattr(self, cam)
            if not c.image or not c.info or not (c.depth or c.cloud):
                raise ParamsError(f"{where}: {cam}: image, info and one of depth or cloud are required topics")
        if not self.joint_names or not all(self.joint_names):
            raise ParamsError(f"{where}: joint_names: a non-empty list of joint names is required")
        n = len(self.joint_names)
        for k in ("max_velocity", "max_acceleration", "max_jerk"):
            v = getattr(self, k)
            if v and len(v) != n:
                raise ParamsError(f"{where}: {k}: {n} positive numbers (one per joint) or [], got {v!r}")
        lo, hi = self.table_min, self.table_max
        if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
            raise ParamsError(
                f"{where}: table_min {lo} and table_max {hi}: three numbers each (x, y, z in {self.base_frame}), "
                "the minimum below the maximum"
            )
        return self
