"""The live ROS 2 backend: ``gazeteach.ros.ports`` wired to a ROS graph with rclpy.

Imported only when ``--backend ros`` is chosen; it needs a sourced ROS 2 Jazzy (rclpy, tf2_ros,
control_msgs, vision_msgs, and moveit_msgs if MoveIt's IK service is to be used). This module is
glue only: every conversion and every decision lives in ``convert`` and ``ports``, which are tested
without ROS. It runs on a ROS machine (README, "ROS 2"); nothing here runs in this repository's CI.
"""

from __future__ import annotations

import threading

from gazeteach.kinematics import UrdfKinematics
from gazeteach.ports import BackendBase

from . import convert as C
from .msgs import RclpyFlavour
from .params import ParamsError, QoS, RosParams
from .ports import Problems, RosArm, RosCalibration, RosCamera, RosGazeSource, RosTeacher, guarded


def qos_profile(q: QoS):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=q.depth,
        reliability=ReliabilityPolicy.RELIABLE if q.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE if q.durability == "volatile" else DurabilityPolicy.TRANSIENT_LOCAL,
    )


class RosClock:
    def __init__(self, node):
        self.node = node

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9


class Tf2Lookup:
    """``ports.TfLookup`` on tf2_ros. Stamp 0 from tf2 means "static": returned as None."""

    def __init__(self, buffer, timeout_s: float):
        self.buffer, self.timeout = buffer, timeout_s

    def lookup(self, target, source, stamp):
        import tf2_ros
        from rclpy.duration import Duration
        from rclpy.time import Time

        t = Time() if stamp is None else Time(nanoseconds=int(stamp * 1e9))
        try:
            ts = self.buffer.lookup_transform(target, source, t, timeout=Duration(seconds=self.timeout))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException):
            return None
        T, _, _, st = C.transform_stamped_to_matrix(ts)
        return T, (None if st == 0.0 else st)


class _GoalHandle:
    def __init__(self):
        self.gh, self.cancelled = None, False

    def cancel(self):
        self.cancelled = True
        if self.gh is not None:
            self.gh.cancel_goal_async()


class FollowJointTrajectoryClient:
    """``ports.TrajectoryAction`` on rclpy's ActionClient (control_msgs/action/FollowJointTrajectory)."""

    def __init__(self, node, name: str, group):
        from control_msgs.action import FollowJointTrajectory
        from rclpy.action import ActionClient

        self.Action = FollowJointTrajectory
        self.name = name
        self.client = ActionClient(node, FollowJointTrajectory, name, callback_group=group)

    def send(self, trajectory_msg, on_accepted, on_result):
        if not self.client.server_is_ready():
            raise RuntimeError(f"the action server {self.name} is not available")
        goal = self.Action.Goal()
        goal.trajectory = trajectory_msg
        handle = _GoalHandle()

        def got_result(fut):
            r = fut.result()
            on_result(int(r.status), int(r.result.error_code), str(r.result.error_string))

        def answered(fut):
            gh = fut.result()
            if not gh.accepted:
                on_accepted(False)
                return
            handle.gh = gh
            on_accepted(True)
            if handle.cancelled:
                gh.cancel_goal_async()
            gh.get_result_async().add_done_callback(got_result)

        self.client.send_goal_async(goal).add_done_callback(answered)
        return handle


class MoveItIK:
    """moveit_msgs/srv/GetPositionIK, called from the planner's worker thread; None when the
    service is absent, slow or finds no solution (RosArm then solves locally)."""

    def __init__(self, node, params: RosParams, flavour, group):
        from moveit_msgs.srv import GetPositionIK

        self.Srv, self.p, self.f = GetPositionIK, params, flavour
        self.client = node.create_client(GetPositionIK, params.ik_service, callback_group=group)

    def __call__(self, T, seed):
        if not self.client.service_is_ready():
            return None
        req = self.Srv.Request()
        r = req.ik_request
        r.group_name = self.p.ik_group
        r.robot_state.joint_state = C.joint_state(self.f, self.p.joint_names, seed, 0.0)
        r.pose_stamped = self.f.new(
            "geometry_msgs/msg/PoseStamped",
            header=C.header(self.f, 0.0, self.p.base_frame),
            pose=C.matrix_to_pose(self.f, T),
        )
        r.ik_link_name = self.p.ee_link
        r.avoid_collisions = False
        r.timeout = C.s_to_duration(self.f, self.p.ik_timeout_s)
        done = threading.Event()
        fut = self.client.call_async(req)
        fut.add_done_callback(lambda _: done.set())
        if not done.wait(self.p.ik_timeout_s + 0.5):
            fut.cancel()
            return None
        res = fut.result()
        if res is None or res.error_code.val != 1:  # moveit_msgs/MoveItErrorCodes.SUCCESS
            return None
        try:
            return C.joint_state_to_q(res.solution.joint_state, self.p.joint_names)
        except C.MessageError:
            return None


class RosBackend(BackendBase):
    """Every port of gazeteach.ports on a live ROS 2 graph (topics and frames from ``params``).
    Capabilities: input_problems, frames, tick_hook (the tree's status on a topic)."""

    name = "ros"
    realtime = True  # the tick loop runs at wall-clock rate: the world does not wait for us

    def __init__(self, params: RosParams):
        import rclpy
        import tf2_ros
        from diagnostic_msgs.msg import KeyValue
        from geometry_msgs.msg import PointStamped, PoseStamped
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
        from std_msgs.msg import Bool, String
        from vision_msgs.msg import Detection3D
        from visualization_msgs.msg import MarkerArray

        if not params.urdf:
            raise ParamsError("urdf: the ROS backend needs the robot's URDF file for FK, IK and collision checks")
        if not rclpy.ok():
            rclpy.init()
        self.p, self.f = params, RclpyFlavour()
        self.node = node = Node("gazeteach_supervisor")
        log = node.get_logger()
        self.problems = Problems(lambda text: log.warning(text))
        group = ReentrantCallbackGroup()
        self.clock = RosClock(node)
        self.tf_buffer = tf2_ros.Buffer()
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer, node, spin_thread=False)
        tf = Tf2Lookup(self.tf_buffer, params.tf_timeout_s)
        self.calibration = RosCalibration(tf, self.clock, params)
        self.gaze = RosGazeSource(tf, self.clock, params, self.problems)
        gq = qos_profile(params.gaze_qos)
        subs = []
        if params.gaze_ray_topic:
            subs.append(
                node.create_subscription(
                    PoseStamped, params.gaze_ray_topic, self._guard(self.gaze.on_ray), gq, callback_group=group
                )
            )
        if params.gaze_hitpoint_topic:
            subs.append(
                node.create_subscription(
                    PointStamped,
                    params.gaze_hitpoint_topic,
                    self._guard(self.gaze.on_hitpoint),
                    gq,
                    callback_group=group,
                )
            )
        self.body_camera = RosCamera(
            "body_camera", tf, self.clock, params.body_camera, params.base_frame, self.problems
        )
        self.wrist_camera = RosCamera(
            "wrist_camera", tf, self.clock, params.wrist_camera, params.base_frame, self.problems
        )
        for cam, t in ((self.body_camera, params.body_camera), (self.wrist_camera, params.wrist_camera)):
            q = qos_profile(t.qos)
            subs.append(node.create_subscription(Image, t.image, self._guard(cam.on_image), q, callback_group=group))
            subs.append(node.create_subscription(CameraInfo, t.info, self._guard(cam.on_info), q, callback_group=group))
            if t.depth:
                subs.append(
                    node.create_subscription(Image, t.depth, self._guard(cam.on_depth), q, callback_group=group)
                )
            else:
                subs.append(
                    node.create_subscription(PointCloud2, t.cloud, self._guard(cam.on_cloud), q, callback_group=group)
                )
        fq = qos_profile(params.feedback_qos)
        self._pubs = {
            "box": node.create_publisher(Detection3D, params.box_topic, fq),
            "markers": node.create_publisher(MarkerArray, params.markers_topic, fq),
            "message": node.create_publisher(String, params.message_topic, fq),
            "progress": node.create_publisher(KeyValue, params.progress_topic, fq),
            "status": node.create_publisher(String, params.status_topic, 10),
        }
        self.teacher = RosTeacher(lambda key, msg: self._pubs[key].publish(msg), self.clock, params, self.f)
        # answers are subscribed volatile: that matches volatile and transient_local publishers alike,
        # and a "yes" kept from an earlier session is never replayed into this one
        aq = qos_profile(QoS(depth=params.feedback_qos.depth, reliability=params.feedback_qos.reliability))
        subs.append(
            node.create_subscription(
                Bool, params.confirm_topic, self._guard(self.teacher.on_confirm), aq, callback_group=group
            )
        )
        subs.append(
            node.create_subscription(
                String, params.class_name_topic, self._guard(self.teacher.on_class_name), aq, callback_group=group
            )
        )
        subs.append(
            node.create_subscription(
                Bool, params.more_objects_topic, self._guard(self.teacher.on_more_objects), aq, callback_group=group
            )
        )
        self._subs = subs
        self.executor = MultiThreadedExecutor()
        self.executor.add_node(node)
        self._spin = threading.Thread(target=self.executor.spin, name="ros-executor", daemon=True)
        self._spin.start()
        kin = None
        try:
            kin = UrdfKinematics(
                params.urdf, params.joint_names, params.ee_link, table=(params.table_min, params.table_max)
            )
            T_ee_cam = self._wait_tf(params.ee_link, params.wrist_camera_frame, 10.0)
        except Exception:  # no half-started node left spinning behind the error
            if kin is not None:
                kin.close()
            self._shutdown()
            raise
        action = FollowJointTrajectoryClient(node, params.trajectory_action, group)
        if not action.client.wait_for_server(timeout_sec=params.action_timeout_s):
            log.warning(f"the action server {params.trajectory_action} is not up yet; the arm cannot move until it is")
        ik = None
        if params.ik_service:
            try:
                ik = MoveItIK(node, params, self.f, group)
            except ImportError:
                log.warning("moveit_msgs is not installed: IK is solved locally (pybullet on the URDF)")
        self.arm = RosArm(params, self.clock, kin, action, self.f, T_ee_cam, self.problems, ik_service=ik)
        self.arm_sub = node.create_subscription(
            JointState,
            params.joint_states_topic,
            self._guard(self.arm.on_joint_state),
            qos_profile(QoS(depth=10, reliability="best_effort")),
            callback_group=group,
        )
        self._set_capabilities()

    def _set_capabilities(self):
        """No headset camera and no ground truth on a robot; the report's input counts, the bag's
        frame names and the tree's status topic."""
        self.capabilities = {
            "input_problems": self.problems,
            "tick_hook": self.on_tick,
            "frames": {"base": self.p.base_frame, "headset": self.p.headset_frame},
        }

    def _guard(self, callback):
        return guarded(callback, self.problems)

    def _wait_tf(self, target, source, timeout_s):
        import time

        tf = Tf2Lookup(self.tf_buffer, 0.1)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            r = tf.lookup(target, source, None)
            if r is not None:
                return r[0]
        raise RuntimeError(
            f"no TF {target} <- {source} within {timeout_s:.0f} s: is robot_state_publisher running "
            "and are ee_link and wrist_camera_frame set right in the parameters?"
        )

    def on_tick(self, loop):
        """The tree's status for ROS tools (``ros2 topic echo /gazeteach/tree_status``)."""
        if loop.last_snapshot is not None:
            self._pubs["status"].publish(C.status_msg(self.f, loop.last_snapshot))

    def step(self, dt: float):
        """Nothing to step: the real world runs on its own (the tick loop keeps wall-clock rate)."""

    def _shutdown(self):
        import rclpy

        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.shutdown()

    def close(self):
        try:
            self.arm.cancel()
            self.arm.kin.close()
        finally:
            self._shutdown()
