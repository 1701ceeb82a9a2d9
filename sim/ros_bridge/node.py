"""``python -m sim.ros_bridge``: ``SimBridge`` as an rclpy node on a live ROS 2 graph (the one module
of the bridge that imports rclpy)."""

from __future__ import annotations

import threading

from gazeteach.ros import convert as C
from gazeteach.ros.params import RosParams, load_params

from .bridge import SIM_JOINTS, SimBridge, sim_params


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

        from ..backend import SimBackend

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

    from ..scenario import load_scenario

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
