"""``SimBridge``: pure. The simulated world as the messages a real robot and headset publish, and
what the supervisor sends applied to the simulated person and arm."""

from __future__ import annotations

import json
import threading

import numpy as np

from gazeteach.ros import convert as C
from gazeteach.ros.params import RosParams
from gazeteach.types import ObjectEstimate

SIM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


SIM_EE_LINK = "panda_grasptarget"


SIM_URDF = "franka_panda/panda.urdf"


def sim_params(base: RosParams | None = None) -> RosParams:
    """Parameters matching the simulated robot (a Panda; frames of the sim backend)."""
    p = base or RosParams()
    p.joint_names = list(SIM_JOINTS)
    p.urdf, p.ee_link = SIM_URDF, SIM_EE_LINK
    p.wrist_camera_frame = "wrist_camera_optical"
    p.body_camera.frame, p.wrist_camera.frame = "body_camera_optical", "wrist_camera_optical"
    p.ik_service = ""
    from ..world import PANDA_AMAX, PANDA_JMAX, PANDA_VMAX

    p.max_velocity, p.max_acceleration, p.max_jerk = PANDA_VMAX.tolist(), PANDA_AMAX.tolist(), PANDA_JMAX.tolist()
    return p


class _Goal:
    """One FollowJointTrajectory goal running on the simulated arm."""

    def __init__(self, bridge, traj):
        self.bridge, self.traj = bridge, traj
        self.status, self.code, self.text = 2, 0, ""  # EXECUTING
        self.cancel_requested = False

    def cancel(self):
        self.cancel_requested = True


class SimBridge:
    """The sim world as ROS messages (``outgoing``) and ROS inputs applied to it (``on_*``)."""

    def __init__(
        self, sim, params: RosParams, flavour, body_hz: float = 5.0, wrist_hz: float = 10.0, joint_hz: float = 50.0
    ):
        self.sim, self.p, self.f = sim, params, flavour
        self.periods = {"body": 1.0 / body_hz, "wrist": 1.0 / wrist_hz, "joints": 1.0 / joint_hz}
        self._next = {k: 0.0 for k in self.periods}
        self._static_sent = False
        self._cal_stamp = None
        self._lock = threading.Lock()
        self.goal: _Goal | None = None
        self.boxes_shown = 0
        self.truth: dict = {}  # (frame_id, stamp) -> the renderer's ground truth (reports only)

    # --- world -> ROS ------------------------------------------------------------------------
    def _static(self, t):
        sim = self.sim  # the robot's estimates of its cameras (the truth unless the scenario adds errors)
        return [
            C.matrix_to_transform_stamped(self.f, sim.T_base_body_est, self.p.base_frame, "body_camera_optical", t),
            C.matrix_to_transform_stamped(self.f, sim.T_ee_cam_est, SIM_EE_LINK, "wrist_camera_optical", t),
        ]

    def _ee_tf(self, t):
        """base_link <- the camera's link, what robot_state_publisher would give from the joints."""
        w = self.sim.world
        return (
            "tf",
            C.tf_message(
                self.f,
                [C.matrix_to_transform_stamped(self.f, w.link_pose(w.ee_link), self.p.base_frame, SIM_EE_LINK, t)],
            ),
        )

    def _camera(self, which: str, t: float):
        cam = self.sim.body_camera if which == "body" else self.sim.wrist_camera
        topics = self.p.body_camera if which == "body" else self.p.wrist_camera
        fr = cam.capture()
        self.truth[(fr.frame_id, round(t, 6))] = {k: fr.extras[k] for k in ("gt_boxes", "gt_pixels") if k in fr.extras}
        while len(self.truth) > 64:
            self.truth.pop(next(iter(self.truth)))
        out = [
            self._ee_tf(t) if which == "wrist" else None,
            (f"{which}_image", C.rgb_to_image(self.f, fr.rgb, t, fr.frame_id)),
            (f"{which}_info", C.intrinsics_to_camera_info(self.f, fr.intrinsics, t, fr.frame_id)),
        ]
        if topics.depth:
            out.append((f"{which}_depth", C.depth_to_image(self.f, fr.depth, t, fr.frame_id, "16UC1")))
        else:
            pts = _organised_points(fr)
            out.append(
                (
                    f"{which}_cloud",
                    C.points_to_cloud(
                        self.f, pts.reshape(-1, 3), t, fr.frame_id, rgb=fr.rgb.reshape(-1, 3), height=fr.depth.shape[0]
                    ),
                )
            )
        return [o for o in out if o is not None]

    def outgoing(self, t0: float, t1: float, gaze) -> list:
        """Messages for the simulated interval (t0, t1]: gaze samples of that interval, and every
        periodic stream that fell due."""
        out = []
        t = t1
        if not self._static_sent:
            out.append(("tf_static", C.tf_message(self.f, self._static(t))))
            self._static_sent = True
        cal = self.sim.person.calibration(t)
        if cal is not None and cal[1] != self._cal_stamp:
            self._cal_stamp = cal[1]
            out.append(
                (
                    "tf",
                    C.tf_message(
                        self.f,
                        [
                            C.matrix_to_transform_stamped(
                                self.f, cal[0], self.p.base_frame, self.p.headset_frame, cal[1]
                            )
                        ],
                    ),
                )
            )
        for k in range(len(gaze)):
            if gaze.valid[k]:
                msg = C.gaze_ray_pose(
                    self.f,
                    gaze.origin[k],
                    gaze.direction[k],
                    self.p.headset_frame,
                    float(gaze.t[k]),
                    self.p.gaze_ray_axis,
                )
            else:  # the tracker's "no gaze": a NaN pose
                msg = C.gaze_ray_pose(self.f, [0, 0, 0], [1, 0, 0], self.p.headset_frame, float(gaze.t[k]))
                msg.pose.position.x = float("nan")
            out.append(("gaze_ray", msg))
            if self.p.gaze_hitpoint_topic and gaze.hit is not None:  # the headset's own hit, as the original's
                h = gaze.hit[k]
                hit = C.point_stamped(
                    self.f, h if gaze.valid[k] else [np.nan] * 3, self.p.headset_frame, float(gaze.t[k])
                )
                out.append(("gaze_hitpoint", hit))
        if t >= self._next["joints"]:
            self._next["joints"] = t + self.periods["joints"]
            out.append(("joint_states", C.joint_state(self.f, SIM_JOINTS, self.sim.arm.joint_positions(), t)))
            out.append(self._ee_tf(t))
        for which in ("body", "wrist"):
            if t >= self._next[which]:
                self._next[which] = t + self.periods[which]
                out.extend(self._camera(which, t))
        out.extend(self._person(t))
        self._follow(t)
        return out

    def _person(self, t):
        out = []
        person = self.sim.person
        ans = person.confirmation(t)
        if ans is not None:
            out.append(("confirm", self.f.new("std_msgs/msg/Bool", data=bool(ans))))
        if person.selected(t):
            out.append(("confirm", self.f.new("std_msgs/msg/Bool", data=True)))
        name = person.class_name(t)
        if name is not None:
            out.append(("class_name", C.string_msg(self.f, name)))
        return out

    # --- ROS -> world ------------------------------------------------------------------------
    def on_box(self, msg):
        """The headset shows the box; the simulated person judges it (by the box's extent)."""
        centre, size, yaw = C.detection3d_to_box(msg)
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        half = 0.5 * np.array([c * size[0] + s * size[1], s * size[0] + c * size[1], size[2]])
        est = ObjectEstimate(np.zeros((0, 3)), centre - half, centre + half, centre, size, yaw, None)
        self.sim.person.show_box(est, self.sim.clock.now())
        self.boxes_shown += 1

    def on_message(self, msg):
        m = json.loads(msg.data)
        t = self.sim.clock.now()
        if m.get("ask") == "class_name":
            self.sim.person.messages.append((t, "prompt", m["text"]))
            self.sim.person.request_class_name(t)
        elif m.get("ask") == "select":  # IROS'23: the person says "select"; it comes back as a confirm
            self.sim.person.messages.append((t, "prompt", m["text"]))
            self.sim.person.request_select(t)
        elif m.get("ask") == "object":
            self.sim.person.begin_object(int(m["object"]))
            return [("more_objects", self.f.new("std_msgs/msg/Bool", data=bool(self.sim.person.more_objects())))]
        else:
            self.sim.person.messages.append((t, m.get("level", "info"), m.get("text", "")))
        return []

    def on_progress(self, msg):
        self.sim.person.progress.append((self.sim.clock.now(), msg.key, float(msg.value)))

    def follow(self, traj_msg) -> _Goal | None:
        """A FollowJointTrajectory goal: None = rejected (joints that are not the arm's)."""
        try:
            traj = C.SampledTrajectory(traj_msg, SIM_JOINTS)
        except C.MessageError:
            return None
        if self.goal is not None and self.goal.status == 2:
            self.goal.status = 6  # a new goal preempts the running one (ros2_control does the same)
            self.goal.text = "preempted by a new goal"
        self.goal = _Goal(self, traj)
        self.sim.arm.execute(traj)
        return self.goal

    def _follow(self, t):
        g = self.goal
        if g is None or g.status != 2:
            return
        if g.cancel_requested:
            self.sim.arm.cancel()
            g.status = 5
            return
        m = self.sim.arm.motion()
        if not m.running:
            g.status = 4 if not m.error else 6
            g.code, g.text = (0, "") if not m.error else (-4, m.error)


def _organised_points(fr) -> np.ndarray:
    K = fr.intrinsics
    h, w = fr.depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = fr.depth.astype(np.float64)
    pts = np.stack([(u + 0.5 - K.cx) * z / K.fx, (v + 0.5 - K.cy) * z / K.fy, z], axis=-1)
    pts[z <= 0] = np.nan
    return pts
