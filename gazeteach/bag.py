"""Session bags: a teaching session (sim, loopback or ROS) as a rosbag2 in MCAP, written with
rosbags, so ``ros2 bag info`` / ``ros2 bag play`` and Foxglove open it.

``attach_bag`` returns the backend seen through thin tees on its ports (a ``BackendView``; the
tree does not change) and a hook on the tick loop. What lands in the bag:

| topic | type | when |
|---|---|---|
| /gazeteach/gaze | geometry_msgs/PoseStamped (x axis = the ray), headset frame | every gaze sample read |
| /tf | tf2_msgs/TFMessage | calibration base <- headset, and each captured camera pose |
| /gazeteach/fixations | visualization_msgs/MarkerArray | when Track Gaze's fixations change |
| /gazeteach/box, /gazeteach/markers | vision_msgs/Detection3D, MarkerArray | each box shown to the person |
| /gazeteach/{body,wrist}/image_raw, .../camera_info | sensor_msgs/Image (rgb8), CameraInfo | each frame, downsampled |
| /gazeteach/trajectory | trajectory_msgs/JointTrajectory | each commanded arm motion |
| /joint_states | sensor_msgs/JointState | at most 10 Hz |
| /gazeteach/message, /gazeteach/progress | std_msgs/String (JSON), diagnostic_msgs/KeyValue | what the person is told |
| /gazeteach/tree_status | std_msgs/String (JSON, the status.jsonl line) | every tick |

Messages are serialised and written by one background thread (the tick only queues). A write
error (a full disk) stops the bag, keeps what was written, and is told to the person once; the
session itself goes on. Stamps: the backend clock plus ``time_offset`` (a simulated session starts
at the wall time it began, so players show real dates).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import Counter

import numpy as np

from .geometry import Intrinsics
from .keys import TEACH_FIXATIONS
from .ports import BackendView
from .ros import convert as C
from .ros.msgs import RosbagsFlavour

TYPES = {
    "/gazeteach/gaze": "geometry_msgs/msg/PoseStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/gazeteach/fixations": "visualization_msgs/msg/MarkerArray",
    "/gazeteach/box": "vision_msgs/msg/Detection3D",
    "/gazeteach/markers": "visualization_msgs/msg/MarkerArray",
    "/gazeteach/body/image_raw": "sensor_msgs/msg/Image",
    "/gazeteach/body/camera_info": "sensor_msgs/msg/CameraInfo",
    "/gazeteach/wrist/image_raw": "sensor_msgs/msg/Image",
    "/gazeteach/wrist/camera_info": "sensor_msgs/msg/CameraInfo",
    "/gazeteach/trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/gazeteach/message": "std_msgs/msg/String",
    "/gazeteach/progress": "diagnostic_msgs/msg/KeyValue",
    "/gazeteach/tree_status": "std_msgs/msg/String",
}


class BagError(RuntimeError):
    pass


class SessionBag:
    QUEUE = 2000  # messages waiting for the writer; beyond this the newest are dropped (counted)

    def __init__(self, path: str, time_offset: float = 0.0, image_scale: float = 0.5):
        from rosbags.rosbag2 import StoragePlugin, Writer

        if os.path.exists(path):
            raise BagError(f"the bag {path} exists already; remove it or choose another path")
        self.path, self.offset, self.scale = path, float(time_offset), float(image_scale)
        self.f = RosbagsFlavour()
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns = {}
        self.counts: Counter = Counter()
        self.dropped = 0
        self.error: str | None = None
        self._q: queue.Queue = queue.Queue(maxsize=self.QUEUE)
        self._thread = threading.Thread(target=self._run, name="session-bag", daemon=True)
        self._thread.start()

    def stamp(self, t: float) -> float:
        return self.offset + float(t)

    def put(self, topic: str, t: float, build):
        """Queue ``build(flavour, stamp) -> message`` for ``topic`` at backend time t."""
        if self.error is not None:
            return
        try:
            self._q.put_nowait((topic, self.stamp(t), build))
        except queue.Full:
            self.dropped += 1

    def _run(self):
        while True:
            item = self._q.get()
            if item is None:
                return
            if self.error is not None:
                continue
            topic, stamp, build = item
            try:
                msg = build(self.f, stamp)
                if topic not in self._conns:
                    self._conns[topic] = self._writer.add_connection(topic, TYPES[topic], typestore=self.f.ts)
                self._writer.write(self._conns[topic], int(round(stamp * 1e9)), self.f.serialize(msg))
                self.counts[topic] += 1
            except OSError as e:
                self.error = f"cannot write the session bag {self.path}: {e}"
            except Exception as e:  # a message that cannot be built: skip it, keep the bag
                self.counts["skipped: " + type(e).__name__] += 1

    def close(self) -> dict:
        self._q.put(None)
        self._thread.join(timeout=60)
        try:
            self._writer.close()
        except Exception as e:
            self.error = self.error or f"cannot finish the session bag {self.path}: {e}"
        return {"path": self.path, "messages": dict(self.counts), "dropped": self.dropped, "error": self.error}


def _downsample(rgb, K: Intrinsics, scale: float):
    if scale >= 1.0:
        return rgb, K
    import cv2

    w, h = max(1, int(round(K.width * scale))), max(1, int(round(K.height * scale)))
    small = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    sx, sy = w / K.width, h / K.height
    return small, Intrinsics(w, h, K.fx * sx, K.fy * sy, K.cx * sx, K.cy * sy)


class _Tee:
    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name):
        return getattr(self._inner, name)


class GazeTee(_Tee):
    def __init__(self, inner, bag, frame):
        super().__init__(inner)
        self._bag, self._frame = bag, frame

    def read(self):
        b = self._inner.read()
        for k in range(len(b)):
            o, d, ok = b.origin[k].copy(), b.direction[k].copy(), bool(b.valid[k])
            if ok and np.all(np.isfinite(d)) and np.linalg.norm(d) > 0:
                self._bag.put(
                    "/gazeteach/gaze", float(b.t[k]), lambda f, s, o=o, d=d: C.gaze_ray_pose(f, o, d, self._frame, s)
                )
        return b


class CalibrationTee(_Tee):
    def __init__(self, inner, bag, base, headset):
        super().__init__(inner)
        self._bag, self._base, self._headset, self._last = bag, base, headset, None

    def headset_to_base(self):
        est = self._inner.headset_to_base()
        if est is not None and est.stamp != self._last:
            self._last = est.stamp
            T = est.T_base_headset.copy()
            self._bag.put(
                "/tf",
                est.stamp,
                lambda f, s: C.tf_message(f, [C.matrix_to_transform_stamped(f, T, self._base, self._headset, s)]),
            )
        return est


class CameraTee(_Tee):
    def __init__(self, inner, bag, which, base):
        super().__init__(inner)
        self._bag, self._which, self._base = bag, which, base

    def capture(self):
        fr = self._inner.capture()
        if fr is not None:
            rgb, K = _downsample(fr.rgb, fr.intrinsics, self._bag.scale)
            T, fid = fr.T_base_cam.copy(), fr.frame_id
            self._bag.put(
                "/tf", fr.stamp, lambda f, s: C.tf_message(f, [C.matrix_to_transform_stamped(f, T, self._base, fid, s)])
            )
            self._bag.put(f"/gazeteach/{self._which}/image_raw", fr.stamp, lambda f, s: C.rgb_to_image(f, rgb, s, fid))
            self._bag.put(
                f"/gazeteach/{self._which}/camera_info",
                fr.stamp,
                lambda f, s: C.intrinsics_to_camera_info(f, K, s, fid),
            )
        return fr


class ArmTee(_Tee):
    def __init__(self, inner, bag, clock):
        super().__init__(inner)
        self._bag, self._clock = bag, clock

    def execute(self, trajectory):
        names = list(self._inner.joint_names)
        self._bag.put(
            "/gazeteach/trajectory",
            self._clock.now(),
            lambda f, s: C.trajectory_to_msg(f, trajectory, names, 0.05, t=s),
        )
        return self._inner.execute(trajectory)


class TeacherBagTee(_Tee):
    def __init__(self, inner, bag, clock, base):
        super().__init__(inner)
        self._bag, self._clock, self._base = bag, clock, base

    def show_box(self, estimate):
        t = self._clock.now()
        self._bag.put("/gazeteach/box", t, lambda f, s: C.estimate_to_detection3d(f, estimate, s, self._base))
        self._bag.put("/gazeteach/markers", t, lambda f, s: C.estimate_to_markers(f, estimate, s, self._base))
        return self._inner.show_box(estimate)

    def tell(self, message, level="info", **kw):
        self._bag.put("/gazeteach/message", self._clock.now(), lambda f, s: C.message_msg(f, message, level))
        return self._inner.tell(message, level, **kw)

    def request_class_name(self, prompt):
        self._bag.put("/gazeteach/message", self._clock.now(), lambda f, s: C.message_msg(f, prompt, "prompt"))
        return self._inner.request_class_name(prompt)

    def request_select(self, prompt):
        self._bag.put("/gazeteach/message", self._clock.now(), lambda f, s: C.message_msg(f, prompt, "prompt"))
        return self._inner.request_select(prompt)

    def request_move(self, prompt):
        self._bag.put("/gazeteach/message", self._clock.now(), lambda f, s: C.message_msg(f, prompt, "prompt"))
        return self._inner.request_move(prompt)

    PROGRESS_EVERY_S = 0.2  # s of backend time per phase (and always at 1.0): leaves report every tick

    def progress(self, phase, fraction):
        t = self._clock.now()
        last = getattr(self, "_t_progress", {})
        self._t_progress = last
        if fraction < 1.0 and t - last.get(phase, -1e9) < self.PROGRESS_EVERY_S:
            return self._inner.progress(phase, fraction)
        last[phase] = t
        self._bag.put("/gazeteach/progress", self._clock.now(), lambda f, s: C.progress_msg(f, phase, fraction))
        return self._inner.progress(phase, fraction)


class BagHook:
    """The tick loop's part: tree status every tick, joint states at 10 Hz, fixations when they
    change, and one message to the person if the bag fails."""

    JOINTS_EVERY_S = 0.1

    def __init__(self, bag: SessionBag, backend, base: str):
        import py_trees

        self.bag, self.backend, self.base = bag, backend, base
        self._bb = py_trees.blackboard.Client(name="session-bag")
        self._bb.register_key(TEACH_FIXATIONS, access=py_trees.common.Access.READ)
        self._fix_id = None
        self._t_joints = -1e9
        self._told = False

    def __call__(self, loop):
        t = self.backend.clock.now()
        snap = loop.last_snapshot
        if snap is not None:
            self.bag.put("/gazeteach/tree_status", t, lambda f, s, snap=snap: C.status_msg(f, snap))
        if t - self._t_joints >= self.JOINTS_EVERY_S:
            self._t_joints = t
            try:
                q = self.backend.arm.joint_positions()
                names = list(self.backend.arm.joint_names)
                self.bag.put("/joint_states", t, lambda f, s: C.joint_state(f, names, q, s))
            except RuntimeError:
                pass  # no joint state yet (ROS): nothing to log
        fixes = self._bb.get(TEACH_FIXATIONS) if self._bb.exists(TEACH_FIXATIONS) else None
        if fixes is not None and id(fixes) != self._fix_id:
            self._fix_id = id(fixes)
            pts = [f.point.copy() for f in fixes if f.point is not None]
            if pts:
                self.bag.put("/gazeteach/fixations", t, lambda f, s: C.fixations_to_markers(f, pts, s, self.base))
        if self.bag.error and not self._told:
            self._told = True
            self.backend.teacher.tell(f"{self.bag.error}; the session goes on without its bag", "warning")


def attach_bag(backend, path: str, image_scale: float = 0.5) -> tuple[BackendView, SessionBag, BagHook]:
    """A view of ``backend`` whose ports also write a new bag at ``path``; returns the view, the
    bag and the tick hook. Frame names from the backend's ``frames`` capability (ROS), else the
    simulation's (base_link, headset)."""
    offset = time.time() - backend.clock.now() if backend.name != "ros" else 0.0
    frames = backend.capability("frames") or {}
    base_frame, headset_frame = frames.get("base", "base_link"), frames.get("headset", "headset")
    bag = SessionBag(path, offset, image_scale)
    view = BackendView(
        backend,
        gaze=GazeTee(backend.gaze, bag, headset_frame),
        calibration=CalibrationTee(backend.calibration, bag, base_frame, headset_frame),
        body_camera=CameraTee(backend.body_camera, bag, "body", base_frame),
        wrist_camera=CameraTee(backend.wrist_camera, bag, "wrist", base_frame),
        arm=ArmTee(backend.arm, bag, backend.clock),
        teacher=TeacherBagTee(backend.teacher, bag, backend.clock, base_frame),
    )
    return view, bag, BagHook(bag, view, base_frame)
