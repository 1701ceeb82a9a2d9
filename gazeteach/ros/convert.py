"""Pure conversions between ROS 2 messages and gazeteach's types (numpy arrays, 4x4 poses, small
dataclasses). No rclpy: builders take a flavour (``msgs.RosbagsFlavour`` or ``msgs.RclpyFlavour``)
and readers only use attribute access, so both flavours' messages read the same.

Every reader checks what it reads and raises ``MessageError`` saying which field is wrong, so a
malformed message costs one dropped sample with a logged reason, never a crash of the supervisor.
"""

from __future__ import annotations

import json
import math

import numpy as np
from scipy.spatial.transform import Rotation

from gazeteach.geometry import Intrinsics

from .msgs import as_bytes


class MessageError(ValueError):
    """A message that cannot be used; the text says which field and why."""


# ---------------------------------------------------------------------------------------- time


def stamp_to_s(stamp) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def s_to_stamp(f, t: float):
    if not math.isfinite(t) or t < 0:
        raise MessageError(f"stamp {t!r} s: ROS time must be finite and not negative")
    ns = int(round(t * 1e9))
    return f.new("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def s_to_duration(f, t: float):
    ns = int(round(t * 1e9))
    return f.new("builtin_interfaces/msg/Duration", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def duration_to_s(d) -> float:
    return float(d.sec) + float(d.nanosec) * 1e-9


def header(f, t: float, frame_id: str):
    return f.new("std_msgs/msg/Header", stamp=s_to_stamp(f, t), frame_id=frame_id)


# ------------------------------------------------------------------------------------- poses


def _quat(R) -> np.ndarray:
    return Rotation.from_matrix(R).as_quat()  # x, y, z, w


def _rot(q) -> np.ndarray:
    v = np.array([q.x, q.y, q.z, q.w], float)
    n = np.linalg.norm(v)
    if not np.all(np.isfinite(v)) or n < 1e-9:
        raise MessageError(f"quaternion {v.tolist()} is not a rotation (NaN or zero length)")
    return Rotation.from_quat(v / n).as_matrix()


def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], float)


def matrix_to_pose(f, T):
    q = _quat(np.asarray(T)[:3, :3])
    p = np.asarray(T, float)[:3, 3]
    return f.new(
        "geometry_msgs/msg/Pose",
        position=f.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=f.new("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def pose_to_matrix(pose) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot(pose.orientation)
    T[:3, 3] = _vec(pose.position)
    if not np.all(np.isfinite(T)):
        raise MessageError(f"pose position {T[:3, 3].tolist()} is not finite")
    return T


def matrix_to_transform_stamped(f, T, parent: str, child: str, t: float):
    """TF parent <- child: ``T`` maps child coordinates into the parent frame."""
    q = _quat(np.asarray(T)[:3, :3])
    p = np.asarray(T, float)[:3, 3]
    return f.new(
        "geometry_msgs/msg/TransformStamped",
        header=header(f, t, parent),
        child_frame_id=child,
        transform=f.new(
            "geometry_msgs/msg/Transform",
            translation=f.new("geometry_msgs/msg/Vector3", x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=f.new("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        ),
    )


def transform_stamped_to_matrix(msg):
    """(T parent <- child, parent, child, stamp s)."""
    T = np.eye(4)
    T[:3, :3] = _rot(msg.transform.rotation)
    T[:3, 3] = _vec(msg.transform.translation)
    if not np.all(np.isfinite(T)):
        raise MessageError(f"transform {msg.header.frame_id} <- {msg.child_frame_id}: translation is not finite")
    if not msg.header.frame_id or not msg.child_frame_id:
        raise MessageError("transform without a parent or child frame id")
    return T, msg.header.frame_id, msg.child_frame_id, stamp_to_s(msg.header.stamp)


def tf_message(f, transforms: list):
    return f.new("tf2_msgs/msg/TFMessage", transforms=list(transforms))


# -------------------------------------------------------------------------------------- gaze


def point_stamped(f, p, frame_id: str, t: float):
    p = np.asarray(p, float)
    return f.new(
        "geometry_msgs/msg/PointStamped",
        header=header(f, t, frame_id),
        point=f.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2])),
    )


def point_from_msg(msg):
    """(xyz, frame_id, stamp); a NaN point is returned as is (it means "no gaze")."""
    return _vec(msg.point), msg.header.frame_id, stamp_to_s(msg.header.stamp)


def gaze_from_hitpoint(T_headset_src, p_src):
    """A hit point (in any frame) as a gaze ray from the headset's origin: (origin, direction, valid)
    in the headset frame. The ray through the hit point is what the tree intersects with the scene."""
    p = np.asarray(p_src, float)
    if not np.all(np.isfinite(p)):
        return np.zeros(3), np.array([0.0, 0.0, 1.0]), False
    ph = np.asarray(T_headset_src)[:3, :3] @ p + np.asarray(T_headset_src)[:3, 3]
    n = np.linalg.norm(ph)
    if n < 1e-6:
        return np.zeros(3), np.array([0.0, 0.0, 1.0]), False
    return np.zeros(3), ph / n, True


def gaze_ray_pose(f, origin, direction, frame_id: str, t: float, axis: str = "x"):
    """A gaze ray as a PoseStamped whose ``axis`` points along the ray."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    a = np.array([1.0, 0, 0]) if axis == "x" else np.array([0, 0, 1.0])
    R = Rotation.align_vectors([d], [a])[0].as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, origin
    return f.new("geometry_msgs/msg/PoseStamped", header=header(f, t, frame_id), pose=matrix_to_pose(f, T))


def gaze_from_ray_pose(T_headset_src, pose, axis: str = "x"):
    """(origin, direction, valid) in the headset frame from a gaze pose in its own frame; a pose with
    NaN (the tracker's "no gaze") is an invalid sample."""
    try:
        T = pose_to_matrix(pose)
    except MessageError:
        return np.zeros(3), np.array([0.0, 0.0, 1.0]), False
    M = np.asarray(T_headset_src) @ T
    d = M[:3, 0] if axis == "x" else M[:3, 2]
    return M[:3, 3], d / np.linalg.norm(d), True


# ------------------------------------------------------------------------------------ images

_COLOR = {
    "rgb8": (3, [0, 1, 2]),
    "bgr8": (3, [2, 1, 0]),
    "rgba8": (4, [0, 1, 2]),
    "bgra8": (4, [2, 1, 0]),
    "mono8": (1, [0, 0, 0]),
}
_DEPTH = {"16UC1": np.uint16, "mono16": np.uint16, "32FC1": np.float32}


def _image_rows(msg, bytes_per_px: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise MessageError(f"image is {w}x{h}: empty")
    if step < w * bytes_per_px:
        raise MessageError(f"image step {step} < width {w} x {bytes_per_px} bytes per pixel ({msg.encoding})")
    data = np.frombuffer(as_bytes(msg.data), np.uint8)
    if data.size < step * h:
        raise MessageError(f"image data has {data.size} bytes; {h} rows of step {step} need {step * h}")
    return data[: step * h].reshape(h, step)[:, : w * bytes_per_px]


def image_to_rgb(msg) -> np.ndarray:
    """(H, W, 3) uint8 RGB from rgb8, bgr8, rgba8, bgra8 or mono8."""
    if msg.encoding not in _COLOR:
        raise MessageError(
            f"colour image encoding {msg.encoding!r} is not supported; publish one of "
            f"{', '.join(_COLOR)} (image_proc's debayer makes rgb8 from a Bayer camera)"
        )
    ch, order = _COLOR[msg.encoding]
    rows = _image_rows(msg, ch).reshape(int(msg.height), int(msg.width), ch)
    return np.ascontiguousarray(rows[:, :, order])


def image_to_depth(msg) -> np.ndarray:
    """(H, W) float32 metres, 0 = no return, from 16UC1/mono16 (millimetres) or 32FC1 (metres)."""
    if msg.encoding not in _DEPTH:
        raise MessageError(f"depth image encoding {msg.encoding!r} is not supported; publish 16UC1 (mm) or 32FC1 (m)")
    dt = np.dtype(_DEPTH[msg.encoding]).newbyteorder(">" if msg.is_bigendian else "<")
    rows = _image_rows(msg, dt.itemsize)
    d = np.ascontiguousarray(rows).view(dt).reshape(int(msg.height), int(msg.width)).astype(np.float32)
    if msg.encoding != "32FC1":
        d *= 0.001
    d[~np.isfinite(d)] = 0.0
    return d


def rgb_to_image(f, rgb, t: float, frame_id: str, encoding: str = "rgb8"):
    rgb = np.asarray(rgb, np.uint8)
    if encoding == "bgr8":
        rgb = rgb[:, :, ::-1]
    elif encoding != "rgb8":
        raise MessageError(f"rgb_to_image writes rgb8 or bgr8, not {encoding!r}")
    h, w = rgb.shape[:2]
    return f.new(
        "sensor_msgs/msg/Image",
        header=header(f, t, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=3 * w,
        data=f.u8(np.ascontiguousarray(rgb)),
    )


def depth_to_image(f, depth_m, t: float, frame_id: str, encoding: str = "16UC1"):
    d = np.asarray(depth_m, np.float32)
    h, w = d.shape
    if encoding == "16UC1":
        arr = np.clip(np.round(np.nan_to_num(d) * 1000.0), 0, 65535).astype("<u2")
    elif encoding == "32FC1":
        arr = d.astype("<f4")
    else:
        raise MessageError(f"depth_to_image writes 16UC1 or 32FC1, not {encoding!r}")
    return f.new(
        "sensor_msgs/msg/Image",
        header=header(f, t, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=w * arr.itemsize,
        data=f.u8(arr),
    )


def camera_info_to_intrinsics(msg, require_rectified: bool = True) -> Intrinsics:
    k = np.asarray(msg.k, float).reshape(-1)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise MessageError(f"CameraInfo k {k.tolist()} has no positive focal lengths: is the camera calibrated?")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise MessageError(f"CameraInfo is {msg.width}x{msg.height}: set width and height")
    d = np.asarray(msg.d, float).reshape(-1)
    if require_rectified and d.size and np.any(np.abs(d) > 1e-9):
        raise MessageError(
            f"CameraInfo has distortion {np.round(d, 4).tolist()} ({msg.distortion_model}): subscribe to the "
            "rectified image (image_proc's image_rect_color) or set require_rectified: false"
        )
    return Intrinsics(int(msg.width), int(msg.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))


def intrinsics_to_camera_info(f, K: Intrinsics, t: float, frame_id: str):
    k = [K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0]
    p = [K.fx, 0.0, K.cx, 0.0, 0.0, K.fy, K.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    roi = f.new("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return f.new(
        "sensor_msgs/msg/CameraInfo",
        header=header(f, t, frame_id),
        height=K.height,
        width=K.width,
        distortion_model="plumb_bob",
        d=f.f64seq([0.0] * 5),
        k=f.f64fixed(k),
        r=f.f64fixed(np.eye(3).reshape(-1)),
        p=f.f64fixed(p),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


# -------------------------------------------------------------------------------- PointCloud2

_PF = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}  # sensor_msgs/PointField datatypes


def _cloud_records(msg) -> np.ndarray:
    names = [fl.name for fl in msg.fields]
    for need in ("x", "y", "z"):
        if need not in names:
            raise MessageError(f"PointCloud2 has fields {names}: x, y and z are required")
    order = ">" if msg.is_bigendian else "<"
    spec = {"names": [], "formats": [], "offsets": [], "itemsize": int(msg.point_step)}
    for fl in msg.fields:
        if fl.name in ("x", "y", "z", "rgb", "rgba"):
            if fl.datatype not in _PF:
                raise MessageError(f"PointCloud2 field {fl.name}: unknown datatype {fl.datatype}")
            spec["names"].append(fl.name)
            spec["formats"].append(order + _PF[fl.datatype])
            spec["offsets"].append(int(fl.offset))
    try:
        dt = np.dtype(spec)
    except ValueError as e:
        raise MessageError(f"PointCloud2 fields do not fit point_step {msg.point_step}: {e}") from None
    h, w, row = int(msg.height), int(msg.width), int(msg.row_step)
    if h * w == 0:
        return np.zeros(0, dt)
    if row < w * int(msg.point_step):
        raise MessageError(f"PointCloud2 row_step {row} < width {w} x point_step {msg.point_step}")
    data = np.frombuffer(as_bytes(msg.data), np.uint8)
    if data.size < row * h:
        raise MessageError(f"PointCloud2 data has {data.size} bytes; {h} rows of {row} need {row * h}")
    rows = data[: row * h].reshape(h, row)[:, : w * int(msg.point_step)]
    return np.ascontiguousarray(rows).reshape(-1).view(dt).reshape(h, w)


def _unpack_rgb(rec) -> np.ndarray | None:
    key = "rgb" if "rgb" in rec.dtype.names else ("rgba" if "rgba" in rec.dtype.names else None)
    if key is None:
        return None
    col = np.ascontiguousarray(rec[key])
    if col.dtype.itemsize != 4:
        raise MessageError(f"PointCloud2 field {key} is {col.dtype.itemsize} bytes; PCL packs colour in 4")
    packed = col.view(col.dtype.byteorder.replace("=", "<").replace("|", "<") + "u4").astype(np.uint32)
    return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=-1).astype(np.uint8)


def cloud_to_points(msg, keep_nan: bool = False):
    """(N, 3) float64 points and (N, 3) uint8 colours (None without an rgb field). NaN points (an
    organised cloud's holes) are dropped unless ``keep_nan``."""
    rec = _cloud_records(msg).reshape(-1)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    rgb = _unpack_rgb(rec)
    if not keep_nan:
        ok = np.all(np.isfinite(pts), axis=1)
        pts = pts[ok]
        rgb = rgb[ok] if rgb is not None else None
    return pts, rgb


def organised_cloud_to_rgbd(msg):
    """An organised cloud in the camera's optical frame as (rgb (H, W, 3) or None, depth (H, W) m):
    for drivers that publish clouds instead of a registered depth image."""
    if int(msg.height) <= 1:
        raise MessageError(f"PointCloud2 is unorganised (height {msg.height}); a depth image needs an organised cloud")
    rec = _cloud_records(msg)
    z = rec["z"].astype(np.float32)
    z[~np.isfinite(z) | (z < 0)] = 0.0
    return _unpack_rgb(rec), z


def points_to_cloud(f, pts, t: float, frame_id: str, rgb=None, height: int = 1):
    """A PointCloud2 (float32 x, y, z and PCL's packed float32 rgb when colours are given)."""
    pts = np.asarray(pts, np.float32).reshape(-1, 3)
    n = len(pts)
    pf = [("x", 0), ("y", 4), ("z", 8)] + ([("rgb", 12)] if rgb is not None else [])
    step = 16 if rgb is not None else 12
    buf = np.zeros((n, step // 4), np.float32)
    buf[:, :3] = pts
    if rgb is not None:
        c = np.asarray(rgb, np.uint32).reshape(-1, 3)
        buf.view(np.uint32)[:, 3] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    width = n // height if height > 1 else n
    fields_ = [f.new("sensor_msgs/msg/PointField", name=nm, offset=o, datatype=7, count=1) for nm, o in pf]
    return f.new(
        "sensor_msgs/msg/PointCloud2",
        header=header(f, t, frame_id),
        height=height,
        width=width,
        fields=fields_,
        is_bigendian=False,
        point_step=step,
        row_step=step * width,
        data=f.u8(buf),
        is_dense=bool(np.all(np.isfinite(pts))),
    )


# --------------------------------------------------------------------------- boxes and markers


def _box_pose(f, center, yaw):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", float(yaw)).as_matrix()
    T[:3, 3] = center
    return matrix_to_pose(f, T)


def estimate_to_detection3d(f, est, t: float, frame_id: str, class_id: str = "", score: float = 1.0):
    """The segmented object's gravity-aligned oriented box as vision_msgs/Detection3D (what the
    original published on /segmented/bounding_box_3d for the headset's hologram)."""
    c, e = np.asarray(est.obb_center, float), np.asarray(est.obb_extent, float)
    pose = _box_pose(f, c, est.obb_yaw)
    cov = f.f64fixed(np.zeros(36))
    hyp = f.new(
        "vision_msgs/msg/ObjectHypothesisWithPose",
        hypothesis=f.new("vision_msgs/msg/ObjectHypothesis", class_id=class_id, score=float(score)),
        pose=f.new("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=cov),
    )
    bbox = f.new(
        "vision_msgs/msg/BoundingBox3D",
        center=_box_pose(f, c, est.obb_yaw),
        size=f.new("geometry_msgs/msg/Vector3", x=float(e[0]), y=float(e[1]), z=float(e[2])),
    )
    return f.new("vision_msgs/msg/Detection3D", header=header(f, t, frame_id), results=[hyp], bbox=bbox, id="")


def detection3d_to_box(msg):
    """(centre, size, yaw about z) of a Detection3D's box; the headset may have moved or scaled it."""
    T = pose_to_matrix(msg.bbox.center)
    size = _vec(msg.bbox.size)
    if not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise MessageError(f"Detection3D box size {size.tolist()} must be positive")
    return T[:3, 3], size, float(np.arctan2(T[1, 0], T[0, 0]))


def _color(f, r, g, b, a):
    return f.new("std_msgs/msg/ColorRGBA", r=float(r), g=float(g), b=float(b), a=float(a))


def _marker(f, ns, mid, mtype, pose, scale, color, t, frame_id, text="", points=()):
    return f.new(
        "visualization_msgs/msg/Marker",
        header=header(f, t, frame_id),
        ns=ns,
        id=mid,
        type=mtype,
        action=0,
        pose=pose,
        scale=f.new("geometry_msgs/msg/Vector3", x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=color,
        lifetime=s_to_duration(f, 0.0),
        frame_locked=False,
        points=list(points),
        colors=[],
        texture_resource="",
        texture=f.new(
            "sensor_msgs/msg/CompressedImage",
            header=header(f, t, frame_id),
            format="",
            data=f.u8(np.zeros(0, np.uint8)),
        ),
        uv_coordinates=[],
        text=text,
        mesh_resource="",
        mesh_file=f.new("visualization_msgs/msg/MeshFile", filename="", data=f.u8(np.zeros(0, np.uint8))),
        mesh_use_embedded_materials=False,
    )


def estimate_to_markers(f, est, t: float, frame_id: str, text: str = ""):
    """The box as a translucent green CUBE (the original's marker: green, alpha 0.7) and a text above it."""
    c, e = np.asarray(est.obb_center, float), np.asarray(est.obb_extent, float)
    cube = _marker(f, "gazeteach", 0, 1, _box_pose(f, c, est.obb_yaw), e, _color(f, 0, 1, 0, 0.7), t, frame_id)
    above = np.eye(4)
    above[:3, 3] = c + [0, 0, e[2] / 2 + 0.05]
    label = _marker(
        f,
        "gazeteach",
        1,
        9,
        matrix_to_pose(f, above),
        (0.0, 0.0, 0.04),
        _color(f, 1, 1, 1, 1),
        t,
        frame_id,
        text=text or "is this the object?",
    )
    return f.new("visualization_msgs/msg/MarkerArray", markers=[cube, label])


def fixations_to_markers(f, points, t: float, frame_id: str):
    """Fixation points as one SPHERE_LIST marker (orange, 1 cm)."""
    pts = [f.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points]
    m = _marker(
        f,
        "fixations",
        0,
        7,
        matrix_to_pose(f, np.eye(4)),
        (0.01, 0.01, 0.01),
        _color(f, 1, 0.5, 0, 1),
        t,
        frame_id,
        points=pts,
    )
    return f.new("visualization_msgs/msg/MarkerArray", markers=[m])


# ------------------------------------------------------------------------------------ the arm


def joint_state(f, names, q, t: float, frame_id: str = ""):
    q = np.asarray(q, float)
    return f.new(
        "sensor_msgs/msg/JointState",
        header=header(f, t, frame_id),
        name=list(names),
        position=f.f64seq(q),
        velocity=f.f64seq([]),
        effort=f.f64seq([]),
    )


def joint_state_to_q(msg, joint_names) -> np.ndarray:
    """The positions of ``joint_names``, in that order, from a JointState naming them in any order
    (a driver's state may carry more joints: fingers, a base)."""
    names = list(msg.name)
    pos = np.asarray(msg.position, float)
    if len(names) != len(pos):
        raise MessageError(f"JointState has {len(names)} names but {len(pos)} positions")
    index = {n: i for i, n in enumerate(names)}
    missing = [j for j in joint_names if j not in index]
    if missing:
        raise MessageError(f"JointState lacks joints {missing}; it has {names}. Set joint_names in the parameters")
    q = pos[[index[j] for j in joint_names]]
    if not np.all(np.isfinite(q)):
        raise MessageError(f"JointState positions are not finite: {q.tolist()}")
    return q


def trajectory_to_msg(f, traj, joint_names, dt: float, t: float = 0.0, frame_id: str = ""):
    """A gazeteach (ruckig) trajectory sampled every ``dt`` s, its end included, as
    trajectory_msgs/JointTrajectory with positions, velocities and accelerations. The header stamp is
    0 by default: "start when received", as ros2_control's trajectory controller reads it."""
    n = max(1, int(math.ceil(traj.duration / dt)))
    times = np.linspace(0.0, traj.duration, n + 1)
    points = []
    for tau in times:
        if hasattr(traj, "sample_state") and getattr(traj, "segments", True):
            p, v, a = traj.sample_state(tau)
        else:
            p, v, a = traj.sample(tau), np.zeros(len(joint_names)), np.zeros(len(joint_names))
        points.append(
            f.new(
                "trajectory_msgs/msg/JointTrajectoryPoint",
                positions=f.f64seq(p),
                velocities=f.f64seq(v),
                accelerations=f.f64seq(a),
                effort=f.f64seq([]),
                time_from_start=s_to_duration(f, float(tau)),
            )
        )
    return f.new(
        "trajectory_msgs/msg/JointTrajectory",
        header=f.new(
            "std_msgs/msg/Header",
            stamp=f.new("builtin_interfaces/msg/Time", sec=0, nanosec=0) if t == 0 else s_to_stamp(f, t),
            frame_id=frame_id,
        ),
        joint_names=list(joint_names),
        points=points,
    )


class SampledTrajectory:
    """A JointTrajectory message as a gazeteach trajectory (``duration``, ``sample(t)``): cubic
    Hermite between points where velocities are given, linear otherwise."""

    def __init__(self, msg, joint_names=None):
        names = list(msg.joint_names)
        if not msg.points:
            raise MessageError("JointTrajectory has no points")
        order = (
            list(range(len(names)))
            if joint_names is None
            else [names.index(j) if j in names else -1 for j in joint_names]
        )
        if -1 in order:
            raise MessageError(f"JointTrajectory joints {names} do not include {list(joint_names)}")
        self.t = np.array([duration_to_s(p.time_from_start) for p in msg.points])
        if np.any(np.diff(self.t) < 0):
            raise MessageError("JointTrajectory time_from_start is not increasing")
        self.q = np.array([np.asarray(p.positions, float) for p in msg.points])[:, order]
        v = [np.asarray(p.velocities, float) for p in msg.points]
        self.v = np.array(v)[:, order] if all(len(x) == len(names) for x in v) else None
        if not np.all(np.isfinite(self.q)):
            raise MessageError("JointTrajectory positions are not finite")
        self.duration = float(self.t[-1])

    def sample(self, t: float) -> np.ndarray:
        t = min(max(float(t), float(self.t[0])), self.duration)
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))
        if k >= len(self.t) - 1:
            return self.q[-1].copy()
        h = self.t[k + 1] - self.t[k]
        s = (t - self.t[k]) / h if h > 0 else 1.0
        if self.v is None:
            return (1 - s) * self.q[k] + s * self.q[k + 1]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * self.q[k] + h10 * h * self.v[k] + h01 * self.q[k + 1] + h11 * h * self.v[k + 1]


# control_msgs/action/FollowJointTrajectory result codes, and action_msgs/GoalStatus
FJT_ERRORS = {
    0: "SUCCESSFUL",
    -1: "INVALID_GOAL",
    -2: "INVALID_JOINTS",
    -3: "OLD_HEADER_TIMESTAMP",
    -4: "PATH_TOLERANCE_VIOLATED",
    -5: "GOAL_TOLERANCE_VIOLATED",
}
GOAL_STATUS = {0: "UNKNOWN", 1: "ACCEPTED", 2: "EXECUTING", 3: "CANCELING", 4: "SUCCEEDED", 5: "CANCELED", 6: "ABORTED"}


def follow_result_error(status: int, error_code: int, error_string: str = "") -> str | None:
    """None when the arm followed the trajectory; else what went wrong, for the person."""
    if status == 4 and error_code == 0:
        return None
    what = GOAL_STATUS.get(int(status), f"status {status}")
    code = FJT_ERRORS.get(int(error_code), f"error code {error_code}")
    text = f"the arm controller reports {what} ({code})"
    return text + (f": {error_string}" if error_string else "")


# --------------------------------------------------------------------------- the person, status


def string_msg(f, text: str):
    return f.new("std_msgs/msg/String", data=text)


def message_msg(f, text: str, level: str, **extra):
    return string_msg(f, json.dumps({"level": level, "text": text, **extra}))


def progress_msg(f, phase: str, fraction: float):
    return f.new("diagnostic_msgs/msg/KeyValue", key=phase, value=f"{float(fraction):.3f}")


def status_msg(f, snapshot: dict):
    return string_msg(f, json.dumps(snapshot, separators=(",", ":")))
