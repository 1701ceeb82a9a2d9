"""The ROS backend's ports as plain classes: ROS messages go in through ``on_*`` callbacks (called
from rclpy's executor threads), the tree's leaves call the port methods on the tick thread. TF,
the clock, publishing and the trajectory action are injected, so all of this runs and is tested
without rclpy; ``node.py`` only wires it to a live ROS graph.

Nothing here blocks the tick: a message that cannot be used is dropped with its reason counted
(``problems``) and logged once per reason; a missing transform or a silent camera make the port
answer "nothing yet" (None), which the leaves already turn into timeouts with messages.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from typing import Callable, Protocol

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from gazeteach.kinematics import KinematicArm, fallback_limits
from gazeteach.types import CalibrationEstimate, GazeBatch, JointLimits, MotionState, RGBDFrame

from . import convert as C
from .params import CameraTopics, RosParams


class TfLookup(Protocol):
    def lookup(self, target: str, source: str, stamp: float | None) -> tuple[np.ndarray, float] | None:
        """(T target <- source, the transform's stamp) at ``stamp`` (None: the latest), or None."""


class Problems:
    """Counts of dropped inputs by reason; each new reason is logged once."""

    def __init__(self, log: Callable[[str], None] | None = None):
        self.counts: Counter = Counter()
        self.last: str | None = None
        self._log = log or (lambda text: None)
        self._lock = threading.Lock()

    def add(self, reason: str):
        with self._lock:
            new = reason not in self.counts
            self.counts[reason] += 1
            self.last = reason
        if new:
            self._log(reason)


def guarded(callback, problems: Problems):
    """A message callback that cannot raise: an exception would end rclpy's spin thread, and with
    it every input; it is counted and logged once instead, and the message dropped."""

    def run(msg):
        try:
            callback(msg)
        except Exception as e:
            problems.add(f"{getattr(msg, '__msgtype__', type(msg).__name__)} dropped: {type(e).__name__}: {e}")

    return run


# ------------------------------------------------------------------------------------- TF


class TfTree:
    """A small TF buffer (static and timed transforms, chained through the frame tree, linear /
    slerp interpolation). The live backend uses tf2_ros instead; this one serves the tests and the
    in-process loopback bridge, where no tf2 exists."""

    def __init__(self, cache_s: float = 10.0, extrapolate_s: float = 0.2):
        self.cache_s, self.extrapolate_s = cache_s, extrapolate_s
        self._parent: dict[str, str] = {}
        self._static: dict[str, np.ndarray] = {}
        self._timed: dict[str, deque] = {}
        self._lock = threading.Lock()

    def set_transform(self, T, parent: str, child: str, stamp: float, static: bool = False):
        with self._lock:
            self._parent[child] = parent
            if static:
                self._static[child] = np.asarray(T, float).copy()
                self._timed.pop(child, None)
                return
            q = self._timed.setdefault(child, deque())
            if q and stamp < q[-1][0]:
                return  # out of order: TF keeps time order, so do we
            q.append((float(stamp), np.asarray(T, float).copy()))
            while q and q[0][0] < stamp - self.cache_s:
                q.popleft()

    def on_tf(self, msg, static: bool = False):
        for ts in msg.transforms:
            T, parent, child, stamp = C.transform_stamped_to_matrix(ts)
            self.set_transform(T, parent, child, stamp, static)

    def _edge(self, child: str, stamp):
        """(T parent <- child, stamp or None for static) or None."""
        if child in self._static:
            return self._static[child], None
        q = self._timed.get(child)
        if not q:
            return None
        if stamp is None:
            return q[-1][1], q[-1][0]
        ts = [s for s, _ in q]
        k = int(np.searchsorted(ts, stamp))
        if k == 0:
            return (q[0][1], q[0][0]) if ts[0] - stamp <= self.extrapolate_s else None
        if k == len(ts):
            return (q[-1][1], q[-1][0]) if stamp - ts[-1] <= self.extrapolate_s else None
        (t0, A), (t1, B) = q[k - 1], q[k]
        s = (stamp - t0) / (t1 - t0) if t1 > t0 else 0.0
        T = np.eye(4)
        T[:3, 3] = (1 - s) * A[:3, 3] + s * B[:3, 3]
        T[:3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix([A[:3, :3], B[:3, :3]]))([s]).as_matrix()[0]
        return T, stamp

    def _chain(self, frame: str):
        out = [frame]
        while out[-1] in self._parent and len(out) < 64:
            out.append(self._parent[out[-1]])
        return out

    def lookup(self, target: str, source: str, stamp: float | None):
        with self._lock:
            up_s, up_t = self._chain(source), self._chain(target)
            common = next((f for f in up_s if f in up_t), None)
            if common is None:
                return None
            stamps = []

            def to_common(chain):
                T = np.eye(4)
                for f in chain[: chain.index(common)]:
                    e = self._edge(f, stamp)
                    if e is None:
                        return None
                    T = e[0] @ T
                    if e[1] is not None:
                        stamps.append(e[1])
                return T

            Ts, Tt = to_common(up_s), to_common(up_t)
            if Ts is None or Tt is None:
                return None
            return np.linalg.inv(Tt) @ Ts, (min(stamps) if stamps else None)


# ----------------------------------------------------------------------------- calibration


class RosCalibration:
    """headset -> base_link from TF. The transform's own stamp goes to the tree, whose Await
    Calibration leaf checks it is fresh; a static calibration is as fresh as the clock."""

    def __init__(self, tf: TfLookup, clock, params: RosParams):
        self.tf, self.clock, self.p = tf, clock, params

    def headset_to_base(self):
        r = self.tf.lookup(self.p.base_frame, self.p.headset_frame, None)
        if r is None:
            return None
        T, stamp = r
        if stamp is None or self.p.calibration_static:
            stamp = self.clock.now()
        return CalibrationEstimate(T, float(stamp))


# ------------------------------------------------------------------------------------ gaze


class RosGazeSource:
    """Gaze rays (PoseStamped) and hit points (PointStamped) into headset-frame samples."""

    MAX_SAMPLES = 20000  # ~3 min at 120 Hz: a reader that stops reading loses the oldest, not memory

    def __init__(self, tf: TfLookup, clock, params: RosParams, problems: Problems):
        self.tf, self.clock, self.p, self.problems = tf, clock, params, problems
        self._buf: deque = deque(maxlen=self.MAX_SAMPLES)
        self._lock = threading.Lock()
        self._last_origin = None  # headset frame: for hit points without an eye frame

    def _stamp_ok(self, t: float, what: str) -> bool:
        now = self.clock.now()
        if t > now + self.p.gaze_max_future_s:
            self.problems.add(
                f"{what} stamped {t - now:.2f} s in the future (clocks out of sync? max "
                f"{self.p.gaze_max_future_s} s): dropped"
            )
            return False
        if t < now - self.p.gaze_max_age_s:
            self.problems.add(f"{what} stamped {now - t:.2f} s in the past (max {self.p.gaze_max_age_s} s): dropped")
            return False
        return True

    def _to_headset(self, frame: str, t: float, what: str):
        if frame in ("", self.p.headset_frame):
            return np.eye(4)
        r = self.tf.lookup(self.p.headset_frame, frame, t)
        if r is None:
            self.problems.add(f"{what} in frame {frame!r}: no transform to {self.p.headset_frame!r}: dropped")
            return None
        return r[0]

    def _push(self, t, origin, direction, valid, hit=None):
        """One sample; a hit point and a ray with the same stamp (the original publishes both for
        each sample) make one sample: the ray's eye and direction with the hit."""
        with self._lock:
            last = self._buf[-1] if self._buf else None
            if last is not None and last[0] == t and (last[4] is None) != (hit is None):
                if hit is not None:
                    self._buf[-1] = (*last[:4], hit)
                else:
                    self._buf[-1] = (t, origin, direction, valid, last[4])
                return
            self._buf.append((t, origin, direction, valid, hit))

    def on_ray(self, msg):
        t = C.stamp_to_s(msg.header.stamp)
        if not self._stamp_ok(t, "gaze ray"):
            return
        T = self._to_headset(msg.header.frame_id, t, "gaze ray")
        if T is None:
            return
        o, d, ok = C.gaze_from_ray_pose(T, msg.pose, self.p.gaze_ray_axis)
        if ok:
            self._last_origin = o
        self._push(t, o, d, ok)

    def on_hitpoint(self, msg):
        p, frame, t = C.point_from_msg(msg)
        if not self._stamp_ok(t, "gaze hit point"):
            return
        T = self._to_headset(frame, t, "gaze hit point")
        if T is None:
            return
        if self.p.eye_frame:
            r = self.tf.lookup(self.p.headset_frame, self.p.eye_frame, t)
            eye = None if r is None else r[0][:3, 3]
        else:
            eye = self._last_origin
        if eye is None:
            self.problems.add("gaze hit point without an eye position: set gaze_ray_topic or eye_frame: dropped")
            return
        if not np.all(np.isfinite(p)):
            self._push(t, eye, np.array([0.0, 0.0, 1.0]), False, np.full(3, np.nan))
            return
        ph = T[:3, :3] @ p + T[:3, 3]
        d = ph - eye
        n = np.linalg.norm(d)
        if n < 1e-6:
            self.problems.add("gaze hit point at the eye: dropped")
            return
        self._push(t, eye, d / n, True, ph)  # the hit itself is kept too (segment.method gaze)

    def read(self) -> GazeBatch:
        with self._lock:
            items, self._buf = list(self._buf), deque(maxlen=self.MAX_SAMPLES)
        if not items:
            return GazeBatch.empty()
        items.sort(key=lambda s: s[0])
        hits = any(s[4] is not None for s in items)
        return GazeBatch(
            np.array([s[0] for s in items]),
            np.array([s[1] for s in items], float),
            np.array([s[2] for s in items], float),
            np.array([s[3] for s in items], bool),
            np.array([s[4] if s[4] is not None else np.full(3, np.nan) for s in items], float) if hits else None,
        )


# ---------------------------------------------------------------------------------- cameras


class RosCamera:
    """Colour + registered depth (or an organised cloud) + CameraInfo, matched by stamp; the pose
    from TF at the image's own stamp. ``capture`` converts the newest matched pair."""

    KEEP = 8  # messages per stream kept for matching

    def __init__(self, name: str, tf: TfLookup, clock, topics: CameraTopics, base_frame: str, problems: Problems):
        self.name, self.tf, self.clock, self.t, self.base = name, tf, clock, topics, base_frame
        self.problems = problems
        self.frame_id = topics.frame or f"{name}_optical"
        self._img: deque = deque(maxlen=self.KEEP)
        self._depth: deque = deque(maxlen=self.KEEP)
        self._info = None
        self._lock = threading.Lock()
        self.last_problem: str | None = None  # why the last capture gave nothing (the leaves may say it)

    def on_image(self, msg):
        with self._lock:
            self._img.append((C.stamp_to_s(msg.header.stamp), msg))

    def on_depth(self, msg):
        with self._lock:
            self._depth.append((C.stamp_to_s(msg.header.stamp), msg))

    def on_cloud(self, msg):
        self.on_depth(msg)

    def on_info(self, msg):
        with self._lock:
            self._info = msg  # intrinsics do not change between frames: the latest is used

    def _pair(self):
        with self._lock:
            if self._info is None or not self._img or not self._depth:
                return None
            for ti, im in reversed(self._img):
                td, dm = min(self._depth, key=lambda x: abs(x[0] - ti))
                if abs(td - ti) <= self.t.sync_slop_s:
                    return ti, im, dm, self._info
        return None

    def _none(self, why: str):
        self.last_problem = why
        self.problems.add(why)
        return None

    def capture(self) -> RGBDFrame | None:
        pair = self._pair()
        if pair is None:
            self.last_problem = f"{self.name}: no matched colour, depth and CameraInfo yet"
            return None
        t, im, dm, info = pair
        age = self.clock.now() - t
        if age > self.t.stale_s:
            return self._none(
                f"{self.name}: the newest frame is {age:.1f} s old (max {self.t.stale_s} s): "
                "is the camera still publishing?"
            )
        try:
            K = C.camera_info_to_intrinsics(info, self.t.require_rectified)
            rgb = C.image_to_rgb(im)
            if self.t.depth:
                depth = C.image_to_depth(dm)
            else:
                crgb, depth = C.organised_cloud_to_rgbd(dm)
            if rgb.shape[:2] != depth.shape or rgb.shape[:2] != (K.height, K.width):
                raise C.MessageError(
                    f"colour {rgb.shape[1]}x{rgb.shape[0]}, depth {depth.shape[1]}x{depth.shape[0]} "
                    f"and CameraInfo {K.width}x{K.height} differ: publish depth registered to colour"
                )
        except C.MessageError as e:
            return self._none(f"{self.name}: {e}")
        frame = im.header.frame_id or self.frame_id
        r = self.tf.lookup(self.base, frame, t)
        if r is None:
            return self._none(f"{self.name}: no transform {self.base} <- {frame} at the image stamp")
        self.frame_id, self.last_problem = frame, None
        return RGBDFrame(rgb, depth, K, r[0], t, frame)


# -------------------------------------------------------------------------------------- arm


class TrajectoryAction(Protocol):
    """The FollowJointTrajectory action client, reduced to what the arm needs."""

    def send(self, trajectory_msg, on_accepted: Callable[[bool], None], on_result: Callable[[int, int, str], None]):
        """Send a goal; returns a handle with ``cancel()``. Callbacks come from any thread."""


class RosArm(KinematicArm):
    def __init__(
        self,
        params: RosParams,
        clock,
        kin,
        action: TrajectoryAction,
        flavour,
        T_ee_camera,
        problems: Problems,
        ik_service=None,
        ik_pos_tol: float = 0.005,
        ik_orn_tol: float = np.radians(3.0),
    ):
        self.p, self.clock, self.kin, self.action, self.f = params, clock, kin, action, flavour
        self.problems, self.ik_service = problems, ik_service
        self.joint_names = list(params.joint_names)
        n = len(self.joint_names)
        vmax = np.asarray(params.max_velocity, float) if params.max_velocity else np.asarray(kin.max_velocity, float)
        if np.any(vmax <= 0):
            raise ValueError(f"the URDF gives no velocity limit for some of {self.joint_names}: set max_velocity")
        amax, jmax = fallback_limits(vmax)
        amax = np.asarray(params.max_acceleration, float) if params.max_acceleration else amax
        jmax = np.asarray(params.max_jerk, float) if params.max_jerk else jmax
        self.limits = JointLimits(kin.lower.copy(), kin.upper.copy(), vmax[:n], amax[:n], jmax[:n])
        self.T_ee_camera = np.asarray(T_ee_camera, float)
        self.ik_pos_tol, self.ik_orn_tol = ik_pos_tol, ik_orn_tol
        self._q = None
        self._q_stamp = None
        self._lock = threading.Lock()
        self._state = MotionState(False, 0.0)
        self._goal = 0  # id of the current goal; callbacks of older goals are ignored
        self._handle = None
        self._duration = 0.0
        self._t_accept = None
        self._t_sent = 0.0

    # joint state
    def on_joint_state(self, msg):
        try:
            q = C.joint_state_to_q(msg, self.joint_names)
        except C.MessageError as e:
            self.problems.add(f"joint states: {e}")
            return
        with self._lock:
            self._q, self._q_stamp = q, self.clock.now()

    def joint_positions(self) -> np.ndarray:
        with self._lock:
            q = self._q
        if q is None:
            raise RuntimeError(f"no joint states on {self.p.joint_states_topic} yet: is the arm driver running?")
        return q.copy()

    # kinematics (fk, in_collision, obstacles: KinematicArm)
    def ik(self, T_base_ee, seed, restarts: int = 10):
        seed = np.asarray(seed, float)
        if self.ik_service is not None:
            q = self.ik_service(T_base_ee, seed)
            if q is not None and self.kin.verify(q, T_base_ee, self.ik_pos_tol, self.ik_orn_tol):
                return q
            if q is not None:
                self.problems.add("MoveIt IK answered a pose our FK does not confirm: solved locally instead")
        return self.local_ik(T_base_ee, seed, restarts)

    # motion
    def execute(self, trajectory):
        msg = C.trajectory_to_msg(self.f, trajectory, self.joint_names, self.p.trajectory_dt_s)
        with self._lock:
            self._goal += 1
            goal = self._goal
            self._duration, self._t_accept = float(trajectory.duration), None
            self._state = MotionState(True, 0.0)  # running from now on: the leaf checks at once
            self._t_sent = self.clock.now()

        def accepted(ok: bool):
            with self._lock:
                if goal != self._goal:
                    return
                if ok:
                    self._t_accept = self.clock.now()
                else:
                    self._state = MotionState(
                        False,
                        0.0,
                        error="the arm controller rejected the trajectory "
                        f"({self.p.trajectory_action}); check joint names and limits",
                    )

        def result(status: int, code: int, text: str):
            with self._lock:
                if goal != self._goal or not self._state.running:
                    return
                err = C.follow_result_error(status, code, text)
                self._state = MotionState(False, 1.0 if err is None else self._progress(), error=err)

        try:
            self._handle = self.action.send(msg, accepted, result)
        except Exception as e:  # no server, or rclpy refused the goal
            with self._lock:
                self._state = MotionState(False, 0.0, error=f"cannot send the trajectory: {e}")

    def _progress(self) -> float:
        if self._t_accept is None or self._duration <= 0:
            return 0.0
        return float(min(0.999, (self.clock.now() - self._t_accept) / self._duration))

    def motion(self) -> MotionState:
        with self._lock:
            s = self._state
            if s.running:
                if self._t_accept is None and self.clock.now() - self._t_sent > self.p.action_timeout_s:
                    self._state = MotionState(
                        False,
                        0.0,
                        error=f"the arm controller did not accept the trajectory "
                        f"within {self.p.action_timeout_s} s: is {self.p.trajectory_action} up?",
                    )
                    return self._state
                stale = self._q_stamp is not None and self.clock.now() - self._q_stamp > self.p.joint_state_max_age_s
                if stale:
                    self.problems.add("joint states stopped during a motion")
                return MotionState(True, self._progress())
            return s

    def cancel(self):
        with self._lock:
            handle, self._handle = self._handle, None
            if self._state.running:
                self._state = MotionState(False, self._progress(), None, cancelled=True)
            self._goal += 1
        if handle is not None:
            try:
                handle.cancel()
            except Exception as e:
                self.problems.add(f"cancelling the arm's goal failed: {e}")


# ---------------------------------------------------------------------------------- teacher


class RosTeacher:
    """The headset: boxes, messages and progress out; confirm, class name and "more?" in.
    Answers count only when they arrive after the question (a stale "yes" confirms nothing)."""

    PROGRESS_EVERY_S = 0.2  # s; progress is published at most 5 times a second per phase (and at 1.0)

    def __init__(self, publish: Callable[[str, object], None], clock, params: RosParams, flavour):
        self.pub, self.clock, self.p, self.f = publish, clock, params, flavour
        self._lock = threading.Lock()
        self._confirm = None  # (receive time, bool)
        self._name = None  # (receive time, str)
        self._more = None
        self._t_show = self._t_ask = None
        self._progress_t: dict[str, float] = {}
        self.sent: list[tuple[float, str, str]] = []

    def on_confirm(self, msg):
        with self._lock:
            self._confirm = (self.clock.now(), bool(msg.data))

    def on_class_name(self, msg):
        with self._lock:
            self._name = (self.clock.now(), str(msg.data))

    def on_more_objects(self, msg):
        with self._lock:
            self._more = bool(msg.data)

    def begin_object(self, index: int):
        self.tell(f"object {index + 1}: look at the object you want to teach me", "prompt", ask="object", object=index)

    def more_objects(self) -> bool:
        with self._lock:
            return self.p.more_objects_default if self._more is None else self._more

    def show_box(self, estimate):
        t = self.clock.now()
        with self._lock:
            self._t_show = t
        self.pub("box", C.estimate_to_detection3d(self.f, estimate, t, self.p.base_frame))
        self.pub("markers", C.estimate_to_markers(self.f, estimate, t, self.p.base_frame))

    def confirmation(self):
        with self._lock:
            c, t0 = self._confirm, self._t_show
        if c is None or t0 is None or c[0] < t0:
            return None
        return c[1]

    def request_class_name(self, prompt: str):
        with self._lock:
            self._t_ask = self.clock.now()
        self.tell(prompt, "prompt", ask="class_name")

    def class_name(self):
        with self._lock:
            n, t0 = self._name, self._t_ask
        if n is None or t0 is None or n[0] < t0:
            return None
        return n[1]

    def request_select(self, prompt: str):
        """The headset shows the prompt; the person's "select" (voice or pinch, as HRI'23 confirms a
        box [seed L3229]) arrives on the confirm topic (True) after it."""
        with self._lock:
            self._t_select = self.clock.now()
        self.tell(prompt, "prompt", ask="select")

    def selected(self):
        with self._lock:
            c, t0 = self._confirm, getattr(self, "_t_select", None)
        if c is None or t0 is None or c[0] < t0:
            return None
        return True if c[1] else None

    def request_move(self, prompt: str):
        """The headset shows the prompt with a done button; its confirm (True) after the prompt is
        the answer."""
        with self._lock:
            self._t_move = self.clock.now()
        self.tell(prompt, "prompt", ask="move")

    def moved(self):
        with self._lock:
            c, t0 = self._confirm, getattr(self, "_t_move", None)
        if c is None or t0 is None or c[0] < t0:
            return None
        return True if c[1] else None

    def tell(self, message: str, level: str = "info", **extra):
        """``extra``: what the headset should do ({"ask": "class_name"} opens its keyboard,
        {"ask": "object", "object": i} starts object i), next to the text it shows."""
        self.sent.append((self.clock.now(), level, message))
        self.pub("message", C.message_msg(self.f, message, level, **extra))

    def progress(self, phase: str, fraction: float):
        now = time.monotonic()
        if fraction < 1.0 and now - self._progress_t.get(phase, -1e9) < self.PROGRESS_EVERY_S:
            return
        self._progress_t[phase] = now
        self.pub("progress", C.progress_msg(self.f, phase, fraction))
