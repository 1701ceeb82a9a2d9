"""``LoopbackBackend`` (``--backend loopback``): the ROS backend's own ports fed by ``SimBridge`` in
process, every message through CDR with rosbags' Jazzy types; no rclpy."""

from __future__ import annotations

from gazeteach.ports import BackendBase
from gazeteach.ros.params import RosParams
from gazeteach.ros.ports import guarded

from .bridge import SimBridge, _Goal, sim_params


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

        from ..backend import SimBackend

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
