"""The PyBullet world over exactly the ROS interfaces the ROS backend uses.

- ``SimBridge``: pure. Turns the simulated world into the messages a real robot and headset would
  publish (TF, gaze rays, both cameras' colour/depth/CameraInfo, joint states, the person's
  answers) and applies what the supervisor sends (the box, messages, the FollowJointTrajectory
  goal) to the simulated person and arm.
- ``LoopbackBackend`` (``--backend loopback``): the ROS backend's own ports (``gazeteach.ros.ports``)
  fed by ``SimBridge`` in process, every message serialised to CDR and back with rosbags' Jazzy
  types, TF through ``TfTree``. The same tree runs over it on a machine without ROS.
- ``python -m sim.ros_bridge --params FILE`` (on a ROS 2 machine): a node that publishes the world
  with rclpy at wall-clock rate and serves the arm's action, so ``gazeteach teach --backend ros``
  is integration-tested against the simulation (see README, "ROS 2").
"""

from __future__ import annotations

import json
import threading

import numpy as np

from gazeteach.ports import BackendBase
from gazeteach.ros import convert as C
from gazeteach.ros.params import RosParams, load_params
from gazeteach.ros.ports import guarded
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
    from .world import PANDA_AMAX, PANDA_JMAX, PANDA_VMAX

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


# ------------------------------------------------------------------------ in-process loopback


class _LoopbackAction:
    def __init__(self, backend):
        self.backend = backend

    def send(self, trajectory_msg, on_accepted, on_result):
        msg = self.backend.wire(trajectory_msg)
        goal = self.backend.bridge.follow(msg)
        on_accepted(goal is not None)
        if goal is not None:
            self.backend.watch.append((goal, on_result))
        return goal if goal is not None else _Goal(None, None)


class LoopbackBackend(BackendBase):
    """The ROS backend's ports over the simulation, without rclpy (module docstring). Capabilities:
    ground_truth (the simulation's), input_problems, frames; no headset camera, as on ROS."""

    name = "loopback"
    RATES = {"body_hz": 5.0, "wrist_hz": 10.0}  # Hz the simulated cameras stream at (tests lower them)

    def __init__(self, scenario, params: RosParams | None = None, **bridge_rates):
        from gazeteach.kinematics import UrdfKinematics
        from gazeteach.ros.msgs import RosbagsFlavour
        from gazeteach.ros.ports import Problems, RosArm, RosCalibration, RosCamera, RosGazeSource, RosTeacher, TfTree

        from .backend import SimBackend

        self.sim = SimBackend(scenario)
        self.scenario, self.world, self.clock = self.sim.scenario, self.sim.world, self.sim.clock
        self.person = self.sim.person  # ground truth and the person's log, for tests and reports
        self.p = sim_params(params)
        (x0, x1), (y0, y1) = self.world.cfg.table_x, self.world.cfg.table_y
        self.p.table_min, self.p.table_max = [x0, y0, -0.04], [x1, y1, 0.0]  # the sim's table
        self.f = RosbagsFlavour()
        self.bridge = SimBridge(self.sim, self.p, self.f, **{**self.RATES, **bridge_rates})
        self.tf = TfTree()
        self.problems = Problems()
        self.watch: list = []
        self.calibration = RosCalibration(self.tf, self.clock, self.p)
        self.gaze = RosGazeSource(self.tf, self.clock, self.p, self.problems)
        self.body_camera = RosCamera(
            "body_camera", self.tf, self.clock, self.p.body_camera, self.p.base_frame, self.problems
        )
        self.wrist_camera = _WithTruth(
            RosCamera("wrist_camera", self.tf, self.clock, self.p.wrist_camera, self.p.base_frame, self.problems),
            self.bridge,
        )
        self.teacher = RosTeacher(self._from_supervisor, self.clock, self.p, self.f)
        self._arm, self.messages = None, 0
        self._route = self._routes()
        self._deliver(self.bridge.outgoing(0.0, 0.0, _no_gaze()))
        kin = UrdfKinematics(
            self.p.urdf, self.p.joint_names, self.p.ee_link, table=(self.p.table_min, self.p.table_max)
        )
        r = self.tf.lookup(self.p.ee_link, self.p.wrist_camera_frame, None)
        if r is None:
            raise RuntimeError(f"no TF {self.p.ee_link} <- {self.p.wrist_camera_frame} from the bridge")
        self.arm = self._arm = RosArm(self.p, self.clock, kin, _LoopbackAction(self), self.f, r[0], self.problems)
        self._deliver(self.bridge.outgoing(0.0, 0.0, _no_gaze()))
        self.capabilities = {
            "ground_truth": self.sim.truth,
            "input_problems": self.problems,
            "frames": {"base": self.p.base_frame, "headset": self.p.headset_frame},
        }

    def wire(self, msg):
        """Through CDR and back: what a subscriber on another process would get."""
        return self.f.deserialize(self.f.serialize(msg), msg.__msgtype__)

    def _routes(self):
        """Message key -> the callback of the port object made here. Bound once: the session may
        wrap the backend's attributes (dashboard, bag tees) and the messages must still reach the
        ports themselves, as rclpy's subscriptions do."""
        g, b, w, t = self.gaze, self.body_camera, self.wrist_camera, self.teacher
        routes = {
            "tf": self.tf.on_tf,
            "tf_static": lambda m: self.tf.on_tf(m, static=True),
            "gaze_ray": g.on_ray,
            "gaze_hitpoint": g.on_hitpoint,
            "joint_states": lambda m: self._arm.on_joint_state(m) if self._arm is not None else None,
            "body_image": b.on_image,
            "body_depth": b.on_depth,
            "body_cloud": b.on_cloud,
            "body_info": b.on_info,
            "wrist_image": w.on_image,
            "wrist_depth": w.on_depth,
            "wrist_cloud": w.on_cloud,
            "wrist_info": w.on_info,
            "confirm": t.on_confirm,
            "class_name": t.on_class_name,
            "more_objects": t.on_more_objects,
        }
        return {k: guarded(fn, self.problems) for k, fn in routes.items()}  # as node.py subscribes them

    def _deliver(self, msgs):
        for key, msg in msgs:
            self._route[key](self.wire(msg))
            self.messages += 1

    def _from_supervisor(self, key, msg):
        msg = self.wire(msg)
        if key == "box":
            self.bridge.on_box(msg)
        elif key == "message":
            self._deliver(self.bridge.on_message(msg))
        elif key == "progress":
            self.bridge.on_progress(msg)

    def step(self, dt: float):
        t0 = self.sim.world.time
        self.sim.world.step(dt, self.sim.arm.q_at)
        t1 = self.sim.world.time
        gaze = self.sim.person.gaze(t0, t1)
        self._deliver(self.bridge.outgoing(t0, t1, gaze))
        for goal, on_result in list(self.watch):
            if goal.status != 2:
                self.watch.remove((goal, on_result))
                on_result(goal.status, goal.code, goal.text)

    def close(self):
        self._arm.kin.close()
        self.sim.close()


class _WithTruth:
    """A ROS camera port whose frames carry the renderer's ground truth (as the sim camera's do),
    so the report can score labels; the tree never reads it."""

    def __init__(self, cam, bridge):
        self._cam, self._bridge = cam, bridge

    def __getattr__(self, name):
        return getattr(self._cam, name)

    def capture(self):
        fr = self._cam.capture()
        if fr is not None:
            fr.extras = self._bridge.truth.get((fr.frame_id, round(fr.stamp, 6)), {})
        return fr


def _no_gaze():
    from gazeteach.types import GazeBatch

    return GazeBatch.empty()


# ------------------------------------------------------------------------- the rclpy node


class BridgeNode:
    """``SimBridge`` on a live ROS 2 graph: publishes the world at wall-clock rate on the topics of
    ``params`` and serves ``params.trajectory_action``. Needs rclpy, control_msgs and vision_msgs."""

    def __init__(self, scenario, params: RosParams, step_hz: float = 50.0, **rates):
        import rclpy
        from control_msgs.action import FollowJointTrajectory
        from diagnostic_msgs.msg import KeyValue
        from geometry_msgs.msg import PointStamped, PoseStamped
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
        from std_msgs.msg import Bool, String
        from tf2_msgs.msg import TFMessage
        from vision_msgs.msg import Detection3D

        from gazeteach.ros.msgs import RclpyFlavour
        from gazeteach.ros.node import qos_profile
        from gazeteach.ros.params import QoS

        from .backend import SimBackend

        if not rclpy.ok():
            rclpy.init()
        self.node = node = Node("gazeteach_sim_bridge")
        self.sim = SimBackend(scenario)
        self.p = params
        t0 = node.get_clock().now().nanoseconds * 1e-9
        self.bridge = SimBridge(self.sim, params, RclpyFlavour(), **rates)
        self.offset = t0  # sim time 0 = now, in ROS time
        self.lock = threading.Lock()
        group = ReentrantCallbackGroup()
        fq = qos_profile(params.feedback_qos)
        latched = qos_profile(QoS(depth=1, durability="transient_local"))
        topics = {
            "gaze_ray": (PoseStamped, params.gaze_ray_topic, params.gaze_qos),
            "gaze_hitpoint": (PointStamped, params.gaze_hitpoint_topic, params.gaze_qos),
            "joint_states": (JointState, params.joint_states_topic, QoS(depth=10, reliability="best_effort")),
            "confirm": (Bool, params.confirm_topic, params.feedback_qos),
            "class_name": (String, params.class_name_topic, params.feedback_qos),
            "more_objects": (Bool, params.more_objects_topic, params.feedback_qos),
        }
        for which, t in (("body", params.body_camera), ("wrist", params.wrist_camera)):
            topics[f"{which}_image"] = (Image, t.image, t.qos)
            topics[f"{which}_info"] = (CameraInfo, t.info, t.qos)
            topics[f"{which}_depth" if t.depth else f"{which}_cloud"] = (
                Image if t.depth else PointCloud2,
                t.depth or t.cloud,
                t.qos,
            )
        self.pubs = {
            k: node.create_publisher(typ, name, qos_profile(q)) for k, (typ, name, q) in topics.items() if name
        }
        self.pubs["tf"] = node.create_publisher(TFMessage, "/tf", 100)
        self.pubs["tf_static"] = node.create_publisher(TFMessage, "/tf_static", latched)
        node.create_subscription(
            Detection3D, params.box_topic, self._locked(self.bridge.on_box), fq, callback_group=group
        )
        node.create_subscription(String, params.message_topic, self._locked(self._on_message), fq, callback_group=group)
        node.create_subscription(
            KeyValue, params.progress_topic, self._locked(self.bridge.on_progress), fq, callback_group=group
        )
        self.FJT = FollowJointTrajectory
        self.GoalResponse, self.CancelResponse = GoalResponse, CancelResponse
        self.server = ActionServer(
            node,
            FollowJointTrajectory,
            params.trajectory_action,
            self._execute,
            goal_callback=self._goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=group,
        )
        self.dt = 1.0 / step_hz
        self.timer = node.create_timer(self.dt, self._step, callback_group=group)

    def _locked(self, fn):
        def run(msg):
            try:
                with self.lock:
                    return fn(msg)
            except Exception as e:  # a bad message must not end the bridge's spin
                self.node.get_logger().warning(f"dropped a {type(msg).__name__}: {type(e).__name__}: {e}")

        return run

    def _publish(self, msgs):
        for key, msg in msgs:
            self._restamp(msg)
            if key in self.pubs:
                self.pubs[key].publish(msg)

    def _restamp(self, msg):
        """Sim time -> ROS time (the sim starts at 0 when the node starts)."""
        from gazeteach.ros import convert as C

        for h in ([msg.header] if hasattr(msg, "header") else []) + [
            ts.header for ts in getattr(msg, "transforms", [])
        ]:
            t = C.stamp_to_s(h.stamp)
            h.stamp = C.s_to_stamp(self.bridge.f, t + self.offset)

    def _on_message(self, msg):
        self._publish(self.bridge.on_message(msg))

    MAX_STEP_S = 0.5  # s; the most simulated time one timer call catches up

    def _step(self):
        """Advance the world to the ROS clock (not by a fixed dt): when rendering makes a call slow,
        the world catches up instead of lagging, so its stamps stay on the supervisor's clock."""
        now = self.node.get_clock().now().nanoseconds * 1e-9 - self.offset
        with self.lock:
            t0 = self.sim.world.time
            dt = min(now - t0, self.MAX_STEP_S)
            if dt <= 0:
                return
            self.sim.world.step(dt, self.sim.arm.q_at)
            t1 = self.sim.world.time
            msgs = self.bridge.outgoing(t0, t1, self.sim.person.gaze(t0, t1))
        self._publish(msgs)

    def _goal(self, goal_request):
        from gazeteach.ros import convert as C

        try:
            C.SampledTrajectory(goal_request.trajectory, SIM_JOINTS)
        except C.MessageError as e:
            self.node.get_logger().warning(f"rejecting a trajectory goal: {e}")
            return self.GoalResponse.REJECT
        return self.GoalResponse.ACCEPT

    def _execute(self, goal_handle):
        import time

        with self.lock:
            g = self.bridge.follow(goal_handle.request.trajectory)
        result = self.FJT.Result()
        if g is None:
            goal_handle.abort()
            result.error_code, result.error_string = -1, "not the arm's joints"
            return result
        while g.status == 2:
            if goal_handle.is_cancel_requested:
                g.cancel()
            time.sleep(0.02)
        result.error_code, result.error_string = int(g.code), g.text
        if g.status == 4:
            goal_handle.succeed()
        elif g.status == 5:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def spin(self):
        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        ex = MultiThreadedExecutor()
        ex.add_node(self.node)
        try:
            ex.spin()
        except KeyboardInterrupt:
            pass
        finally:
            self.sim.close()
            self.node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()


def main(argv=None) -> int:
    import argparse
    import sys

    from .scenario import load_scenario

    ap = argparse.ArgumentParser(
        prog="python -m sim.ros_bridge",
        description="Publish the PyBullet world over ROS 2 for gazeteach's ROS backend.",
    )
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--params", help="the same parameters YAML the supervisor gets (topics, frames)")
    args = ap.parse_args(argv)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        print("error: the bridge needs rclpy (ROS 2 Jazzy): source /opt/ros/jazzy/setup.bash", file=sys.stderr)
        return 2
    params = sim_params(load_params(args.params))
    BridgeNode(load_scenario(args.scenario), params).spin()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
