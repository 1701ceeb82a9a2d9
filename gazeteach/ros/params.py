"""Parameters of the ROS 2 backend: topic names, frames, QoS and timeouts.

One YAML file (``gazeteach teach --backend ros --params FILE``; the shipped defaults are
``gazeteach/ros/params/gazeteach.yaml``). Defaults follow the original system's topics and frames
(``shared/reference/original-system-and-bt-anchors.md`` §1.2, §1.7); where ours differ, the comment
says why. Unknown keys and bad values are errors that name the key, as in ``gazeteach.config``.

The file may be a plain mapping, or a ROS 2 parameters file (``gazeteach: {ros__parameters: {...}}``)
so that the same file also works with ``ros2 run ... --ros-args --params-file``.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields

import yaml

QOS_RELIABILITY = ("reliable", "best_effort")
QOS_DURABILITY = ("volatile", "transient_local")


class ParamsError(ValueError):
    pass


@dataclass
class QoS:
    depth: int = 5  # history depth (original: queue 1 for cloud/gaze, 5 for images)
    reliability: str = "reliable"  # reliable | best_effort (sensor drivers often publish best_effort:
    # a reliable subscriber then receives nothing, so match the driver)
    durability: str = "volatile"  # volatile | transient_local


@dataclass
class CameraTopics:
    image: str = ""  # sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8/mono8
    depth: str = ""  # sensor_msgs/Image, 16UC1 (mm) or 32FC1 (m), registered to the colour image
    info: str = ""  # sensor_msgs/CameraInfo of the colour image (rectified: see require_rectified)
    cloud: str = ""  # sensor_msgs/PointCloud2, organised, in the optical frame: used instead of
    # `depth` when depth is "" (an RGB-D driver that only publishes clouds)
    frame: str = ""  # optical frame; "" = the frame_id of the images
    sync_slop_s: float = 0.02  # s; colour, depth and info within this are one frame (exact sync in the
    # original, message_filters::TimeSynchronizer; drivers stamp them equally)
    stale_s: float = 1.0  # s; a newest frame older than this means the camera stopped publishing
    require_rectified: bool = True  # refuse CameraInfo with distortion (the original subscribes image_rect_color,
    # "because PinholeCameraModel::project3dToPixel outputs rectified pixels")
    qos: QoS = field(default_factory=lambda: QoS(depth=5, reliability="best_effort"))


@dataclass
class RosParams:
    # frames (ROS style names)
    base_frame: str = "base_link"
    headset_frame: str = "unity_world"  # the headset's world-anchored frame the gaze is in (original: unity_world);
    # calibration = TF base_frame <- headset_frame (the original published
    # unity_world -> odom from its QR calibration, §1.7)
    eye_frame: str = ""  # TF frame of the eyes (the head pose), for hit points without a ray topic:
    # the ray runs from it through the hit point. "" = the latest ray's origin
    calibration_static: bool = False  # True: a /tf_static calibration is always fresh (stamp ignored)
    tf_timeout_s: float = 0.05  # s a TF lookup may wait (the tree ticks at 10 Hz)
    # gaze (geometry_msgs): hit points and/or rays; "" switches one off
    gaze_hitpoint_topic: str = ""  # PointStamped (original: /hololens2/gaze/hitpoint, frame unity_world). Off by
    # default; segment.method gaze needs it (the headset's own hits). A hit stamped like a ray joins
    # that ray's sample (the original publishes both for each sample); the ray carries the eye position
    gaze_ray_topic: str = "/hololens2/gaze"  # PoseStamped: position = eye, direction = the pose's axis below
    gaze_ray_axis: str = "x"  # x | z: REP-103 forward is x; a Unity pose converted without re-axing points z
    gaze_max_age_s: float = 2.0  # s; older samples are dropped as mis-stamped
    gaze_max_future_s: float = 0.2  # s; samples stamped further ahead of our clock are dropped as mis-stamped
    gaze_qos: QoS = field(default_factory=lambda: QoS(depth=50))
    # cameras
    body_camera: CameraTopics = field(
        default_factory=lambda: CameraTopics(
            image="/azure_kinect/rgb/image_rect_color",
            depth="/azure_kinect/depth_to_rgb/image_raw",
            info="/azure_kinect/rgb/camera_info",
        )
    )
    wrist_camera: CameraTopics = field(
        default_factory=lambda: CameraTopics(
            image="/realsense2/color/image_raw",
            depth="/realsense2/aligned_depth_to_color/image_raw",
            info="/realsense2/color/camera_info",
            stale_s=0.5,
        )
    )
    # arm
    joint_names: list = field(default_factory=lambda: [f"j2n6s300_joint_{i}" for i in range(1, 7)])
    joint_states_topic: str = "/joint_states"  # sensor_msgs/JointState (original: /j2n6s300_driver/out/joint_state)
    trajectory_action: str = (
        "/joint_trajectory_controller/follow_joint_trajectory"  # control_msgs FollowJointTrajectory
    )
    # (ros2_control's default name; the original drove MoveIt instead)
    trajectory_dt_s: float = 0.05  # s between sampled JointTrajectory points (ruckig's trajectory is exact
    # between them; 20 Hz keeps a 30 s sweep at 600 points)
    action_timeout_s: float = 5.0  # s to wait for the action server, and for it to accept a goal (original: 5 s)
    joint_state_max_age_s: float = 0.5  # s; older joint states mean the driver stopped
    urdf: str = ""  # robot URDF for FK, local IK and collision checks (pybullet); required
    ee_link: str = "realsense2_end_effector"  # link the wrist camera is mounted on (original EE link)
    wrist_camera_frame: str = "realsense2_color_optical_frame"  # T_ee_camera is looked up as ee_link <- this frame
    ik_service: str = "/compute_ik"  # moveit_msgs/srv/GetPositionIK; used when present, else local IK
    ik_group: str = "arm"  # MoveIt planning group (original: "arm")
    ik_timeout_s: float = 0.1  # s per IK request
    max_velocity: list = field(default_factory=list)  # rad/s per joint; [] = the URDF's limits
    max_acceleration: list = field(
        default_factory=list
    )  # rad/s^2 per joint; [] = 2 x max_velocity (kinematics.fallback_limits)
    max_jerk: list = field(
        default_factory=list
    )  # rad/s^3 per joint; [] = 20 x max_velocity (kinematics.fallback_limits)
    table_min: list = field(default_factory=lambda: [0.0, -1.2, -0.165])  # m, base_frame: the table as a collision box
    table_max: list = field(
        default_factory=lambda: [1.2, 1.2, -0.135]
    )  # (original: 2.4 x 2.4 x 0.03 m at z=-0.135 in root)
    # the person (headset) and feedback to them
    confirm_topic: str = "/hololens2/confirm"  # std_msgs/Bool: true = confirm the shown box, false = reject
    class_name_topic: str = "/hololens2/class_name"  # std_msgs/String: the typed or spoken name
    more_objects_topic: str = "/hololens2/more_objects"  # std_msgs/Bool: latched answer "teach another object?"
    more_objects_default: bool = False  # before any answer arrives
    box_topic: str = "/segmented/bounding_box_3d"  # vision_msgs/Detection3D (original topic)
    markers_topic: str = "/gazeteach/markers"  # visualization_msgs/MarkerArray: box + label, for RViz/Foxglove
    message_topic: str = "/gazeteach/message"  # std_msgs/String, JSON {"level", "text"}: prompts and messages
    progress_topic: str = "/gazeteach/progress"  # diagnostic_msgs/KeyValue: key = phase, value = fraction 0..1
    status_topic: str = "/gazeteach/tree_status"  # std_msgs/String, JSON: the tick snapshot of status.jsonl
    feedback_qos: QoS = field(default_factory=lambda: QoS(depth=10, durability="transient_local"))


def _build(cls, data, where):
    if not isinstance(data, dict):
        raise ParamsError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ParamsError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    obj = cls()
    for k, v in data.items():
        default = getattr(obj, k)
        name = f"{where}.{k}"
        if isinstance(default, (QoS, CameraTopics)):
            v = _build(type(default), v, name)
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise ParamsError(f"{name}: expected true or false, got {v!r}")
        elif isinstance(default, (int, float)):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParamsError(f"{name}: expected a number, got {v!r}")
            v = type(default)(v)
        elif isinstance(default, str):
            if not isinstance(v, str):
                raise ParamsError(f"{name}: expected a string, got {v!r}")
        elif isinstance(default, list):
            if not isinstance(v, list):
                raise ParamsError(f"{name}: expected a list, got {v!r}")
        setattr(obj, k, v)
    return obj


def validate(p: RosParams) -> RosParams:
    for name, q in [
        ("gaze_qos", p.gaze_qos),
        ("feedback_qos", p.feedback_qos),
        ("body_camera.qos", p.body_camera.qos),
        ("wrist_camera.qos", p.wrist_camera.qos),
    ]:
        if q.reliability not in QOS_RELIABILITY:
            raise ParamsError(f"{name}.reliability: {q.reliability!r} is not one of {', '.join(QOS_RELIABILITY)}")
        if q.durability not in QOS_DURABILITY:
            raise ParamsError(f"{name}.durability: {q.durability!r} is not one of {', '.join(QOS_DURABILITY)}")
        if q.depth < 1:
            raise ParamsError(f"{name}.depth: must be at least 1, got {q.depth}")
    if p.gaze_ray_axis not in ("x", "z"):
        raise ParamsError(f"gaze_ray_axis: {p.gaze_ray_axis!r} is not x or z")
    if not p.gaze_hitpoint_topic and not p.gaze_ray_topic:
        raise ParamsError("gaze_hitpoint_topic and gaze_ray_topic are both empty: set at least one")
    for cam in ("body_camera", "wrist_camera"):
        c = getattr(p, cam)
        if not c.image or not c.info or not (c.depth or c.cloud):
            raise ParamsError(f"{cam}: image, info and one of depth or cloud are required topics")
    if not p.joint_names or not all(isinstance(j, str) and j for j in p.joint_names):
        raise ParamsError("joint_names: a non-empty list of joint names is required")
    for k in ("max_velocity", "max_acceleration", "max_jerk"):
        v = getattr(p, k)
        if v and (len(v) != len(p.joint_names) or not all(isinstance(x, (int, float)) and x > 0 for x in v)):
            raise ParamsError(f"{k}: {len(p.joint_names)} positive numbers (one per joint) or [], got {v!r}")
    for k in ("table_min", "table_max"):
        if len(getattr(p, k)) != 3:
            raise ParamsError(f"{k}: three numbers (x, y, z in {p.base_frame}), got {getattr(p, k)!r}")
    for k in ("tf_timeout_s", "trajectory_dt_s", "action_timeout_s", "ik_timeout_s", "gaze_max_age_s"):
        if getattr(p, k) <= 0:
            raise ParamsError(f"{k}: must be positive, got {getattr(p, k)}")
    return p


DEFAULT_FILE = os.path.join(os.path.dirname(__file__), "params", "gazeteach.yaml")


def load_params(path: str | None = None) -> RosParams:
    """The parameters in ``path`` over the defaults (no file: the defaults)."""
    if path is None:
        return validate(RosParams())
    if not os.path.isfile(path):
        raise ParamsError(f"parameters file {path} does not exist; start from {DEFAULT_FILE}")
    try:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
    except yaml.YAMLError as e:
        raise ParamsError(f"{path}: not valid YAML: {e}") from None
    if isinstance(data, dict) and len(data) == 1:  # ROS 2 params file: {node: {ros__parameters: {...}}}
        ((node, inner),) = data.items()
        if isinstance(inner, dict) and set(inner) == {"ros__parameters"}:
            data = inner["ros__parameters"]
    return validate(_build(RosParams, data, os.path.basename(path)))


def params_to_dict(p: RosParams) -> dict:
    return asdict(p)
