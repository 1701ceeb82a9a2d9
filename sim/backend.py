"""The simulation backend: every port of gazeteach.ports, implemented on SimWorld + SimPerson."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace

import numpy as np

from gazeteach.arc import READY_Q
from gazeteach.geometry import axis_angle, make_pose, mask_box
from gazeteach.kinematics import KinematicArm, UrdfKinematics
from gazeteach.ports import BackendBase
from gazeteach.types import CalibrationEstimate, GazeBatch, HeadsetView, JointLimits, MotionState, RGBDFrame

from .person import SimPerson
from .scenario import Scenario, ScenarioError
from .world import CameraSpec, SimWorld, WorldConfig, WorldError


class ParkPoseError(ScenarioError):
    """The scenario's park pose blocks the body camera's view of the table."""


def pose_error(rng, metres: float, degrees: float) -> np.ndarray:
    """A rigid error of exactly this translation and rotation, in directions drawn from ``rng``."""
    axis, t = rng.normal(size=3), rng.normal(size=3)
    return make_pose(axis_angle(axis, np.radians(degrees)), metres * t / np.linalg.norm(t))


class SimClock:
    def __init__(self, world: SimWorld):
        self.world = world

    def now(self) -> float:
        return self.world.time


class SimCalibration:
    def __init__(self, person: SimPerson, clock: SimClock):
        self.person, self.clock = person, clock

    def headset_to_base(self):
        c = self.person.calibration(self.clock.now())
        return None if c is None else CalibrationEstimate(c[0], c[1])


class SimGazeSource:
    MAX_BUFFER_S = 60.0  # a reader that stops reading loses samples older than this, not memory

    def __init__(self):
        self._buf: list[GazeBatch] = []
        self._lock = threading.Lock()

    def push(self, batch: GazeBatch):
        if len(batch):
            with self._lock:
                self._buf.append(batch)
                t_new = batch.t[-1]
                while self._buf and self._buf[0].t[-1] < t_new - self.MAX_BUFFER_S:
                    self._buf.pop(0)

    def read(self) -> GazeBatch:
        with self._lock:
            out, self._buf = GazeBatch.concat(self._buf), []
        return out


class SimCamera:
    """Renders from the true pose ``pose_fn()``; the frame carries what the robot believes,
    ``estimate_fn()`` (default: the truth)."""

    def __init__(self, world: SimWorld, frame_id: str, spec: CameraSpec, pose_fn, estimate_fn=None, noise_seed=None):
        self.world, self.frame_id, self.spec, self._pose = world, frame_id, spec, pose_fn
        self._estimate = estimate_fn or pose_fn
        # world.depth_model d435: each frame's noise from this camera's own stream (a seeded session repeats)
        self._noise = np.random.default_rng(noise_seed) if world.cfg.depth_model == "d435" else None
        self._last = None  # (scene key, render) of the last capture

    def capture(self) -> RGBDFrame:
        T_true = np.asarray(self._pose(), float)
        key = np.round(T_true, 6).tobytes() + self.world.scene_key()
        if self._last is None or self._last[0] != key:  # a still scene renders alike: Track Gaze's fused frames
            self._last = (key, self.world.render(T_true, self.spec))
        rgb, depth, seg = (a.copy() for a in self._last[1])  # each frame its own arrays
        if self._noise is not None:
            from .depth import d435

            depth = d435(depth, rgb, self.spec.intrinsics.fx, self._noise, self.world.specular_mask(seg))
        T = self._estimate()
        boxes, pixels = {}, {}
        for uid, name in self.world.uid_to_name().items():
            m = seg == uid
            n = int(m.sum())
            if n:
                boxes[name], pixels[name] = list(mask_box(m)), n
        return RGBDFrame(
            rgb,
            depth,
            self.spec.intrinsics,
            T,
            self.world.time,
            self.frame_id,
            extras={"gt_boxes": boxes, "gt_pixels": pixels, "gt_mask": seg, "gt_ids": self.world.uid_to_name()},
        )


class SimHeadsetCamera:
    """The person's head-mounted scene camera (rendered from the true head pose)."""

    frame_id = "headset_camera_optical"

    def __init__(self, person: SimPerson, clock: SimClock):
        self.person, self.clock = person, clock

    def capture(self) -> HeadsetView:
        rgb, _, _, K, T_headset_cam, _ = self.person.scene_view()
        return HeadsetView(rgb, K, T_headset_cam, self.clock.now())


def _kinematics(world: SimWorld) -> UrdfKinematics:
    """A second pybullet client holding only the robot, the table and obstacle boxes, so IK and
    collision checks can run in a worker thread while the world client steps."""
    x0, x1 = world.cfg.table_x
    y0, y1 = world.cfg.table_y
    return UrdfKinematics(
        world.cfg.robot_urdf, list(world.arm_joints), world.ee_link, table=([x0, y0, -0.04], [x1, y1, 0.0])
    )


class SimArm(KinematicArm):
    def __init__(self, world: SimWorld, clock: SimClock):
        self.world, self.clock = world, clock
        self.joint_names = list(world.joint_names)
        self.kin = _kinematics(world)
        self.limits = JointLimits(
            self.kin.lower, self.kin.upper, world.vmax.copy(), world.amax.copy(), world.jmax.copy()
        )
        # the approach's and retreat's way point (world.ready_q); another arm than the Panda without one gets it by IK
        self.ready_q = world.ready_q.copy() if world.ready_q is not None else READY_Q.copy() if world.is_panda else None
        self.T_ee_camera = world.T_ee_cam.copy()
        self._traj = None
        self._t0 = 0.0
        self._state = MotionState(False, 0.0)
        self._hold = None
        self.executed: list[dict] = []  # every commanded trajectory: start time, trajectory, cancel time
        # IK verification tolerances (overridden by the planner's config)
        self.ik_pos_tol, self.ik_orn_tol = 0.005, np.radians(3.0)

    def joint_positions(self) -> np.ndarray:
        return self.world.arm_q()

    def ik(self, T_base_ee, seed, restarts: int = 10):
        return self.local_ik(T_base_ee, seed, restarts)

    def execute(self, trajectory):
        self._traj, self._t0 = trajectory, self.clock.now()
        self.executed.append({"t0": self._t0, "trajectory": trajectory, "t_cancel": None})
        self._hold = None
        self._state = MotionState(True, 0.0)

    def motion(self) -> MotionState:
        return self._state

    def cancel(self):
        if self._state.running:
            self._hold = self.world.arm_q()
            if self.executed:
                self.executed[-1]["t_cancel"] = self.clock.now()
            self._state = MotionState(False, self._state.progress, None, cancelled=True)
        self._traj = None

    def q_at(self, t: float):
        """Commanded joints at sim time t (called by the world's physics steps)."""
        if self._traj is None:
            return self._hold
        tau = t - self._t0
        dur = self._traj.duration
        if tau >= dur:
            q = self._traj.sample(dur)
            self._traj, self._hold = None, q
            self._state = MotionState(False, 1.0)
            return q
        self._state = MotionState(True, tau / dur if dur > 0 else 1.0)
        return self._traj.sample(max(tau, 0.0))


class SimTeacher:
    def __init__(self, person: SimPerson, clock: SimClock):
        self.person, self.clock = person, clock

    def begin_object(self, index: int):
        self.person.begin_object(index)

    def more_objects(self) -> bool:
        return self.person.more_objects()

    def show_box(self, estimate):
        self.person.show_box(estimate, self.clock.now())

    def confirmation(self):
        return self.person.confirmation(self.clock.now())

    def request_class_name(self, prompt: str):
        self.person.messages.append((self.clock.now(), "prompt", prompt))
        self.person.request_class_name(self.clock.now())

    def class_name(self):
        return self.person.class_name(self.clock.now())

    def request_select(self, prompt: str):
        self.person.messages.append((self.clock.now(), "prompt", prompt))
        self.person.request_select(self.clock.now())

    def selected(self):
        return self.person.selected(self.clock.now())

    def request_move(self, prompt: str):
        self.person.messages.append((self.clock.now(), "prompt", prompt))
        self.person.request_move(self.clock.now())

    def moved(self):
        return self.person.moved(self.clock.now())

    def tell(self, message: str, level: str = "info"):
        self.person.messages.append((self.clock.now(), level, message))

    def progress(self, phase: str, fraction: float):
        self.person.progress.append((self.clock.now(), phase, float(fraction)))


@dataclass
class SimTruth:
    """The ``ground_truth`` capability: what the ports do not say (reports, benchmarks, resume)."""

    scenario: Scenario
    world: SimWorld
    person: SimPerson
    robot_errors: dict = field(default_factory=dict)  # the camera errors this session (sizes; sim/world.py)

    def intended_object(self, index: int) -> str | None:
        """The object the person means to teach as teach item ``index``."""
        teach = self.scenario.teach
        return teach[index].object if 0 <= index < len(teach) else None

    def true_class(self, name: str) -> str:
        return self.world.objects[name].class_name


class SimBackend(BackendBase):
    """Owns the world and the person; ``step(dt)`` advances both by one tick of simulated time.
    Capabilities: headset_camera, markers, ground_truth."""

    name = "sim"

    def __init__(self, scenario: Scenario, world_cfg: WorldConfig | None = None, markers: bool = False):
        self.scenario = scenario
        if world_cfg is None:
            world_cfg = replace(scenario.world, markers=scenario.world.markers or markers)
        try:
            self.world = SimWorld(world_cfg)
        except WorldError as e:
            raise ScenarioError(f"{scenario.source}: {e}") from None
        for o in scenario.objects:
            self.world.add_object(o.name, o.class_name, o.instance, o.xy, o.yaw)
        for d in scenario.distractors:
            self.world.add_distractor(d.name, d.kind, d.xy, d.yaw)
        self.world.settle(0.5)
        self.world.time = 0.0
        self._check_park_view()
        self.person = SimPerson(self.world, scenario.person, scenario.teach, seed=scenario.seed)
        self.clock = SimClock(self.world)
        self.calibration = SimCalibration(self.person, self.clock)
        self.gaze = SimGazeSource()
        # the robot's estimates of its cameras: the truth composed with errors drawn for this session
        wc, rng = self.world.cfg, np.random.default_rng([scenario.seed, 25])
        E_body = pose_error(rng, wc.body_extrinsic_error_m, wc.body_extrinsic_error_deg)
        E_hand_eye = pose_error(rng, wc.hand_eye_error_m, wc.hand_eye_error_deg)
        self.T_base_body_est = self.world.T_base_body @ E_body
        if wc.body_calibration == "shared_qr":  # the headset's error in seeing the base's QR code is in both
            self.T_base_body_est = self.person.W_calibration @ self.T_base_body_est
        self.T_ee_cam_est = self.world.T_ee_cam @ E_hand_eye
        self.body_camera = SimCamera(
            self.world,
            "body_camera_optical",
            wc.body_camera,
            lambda: self.world.T_base_body,
            lambda: self.T_base_body_est,
            noise_seed=[scenario.seed, 26, 0],
        )
        self.wrist_camera = SimCamera(
            self.world,
            "wrist_camera_optical",
            wc.wrist_camera,
            self.world.wrist_camera_pose,
            lambda: self.world.link_pose(self.world.ee_link) @ self.T_ee_cam_est,
            noise_seed=[scenario.seed, 26, 1],
        )
        self.arm = SimArm(self.world, self.clock)
        self.arm.T_ee_camera = self.T_ee_cam_est.copy()
        self.teacher = SimTeacher(self.person, self.clock)
        self.truth = SimTruth(
            scenario,
            self.world,
            self.person,
            {
                "body_calibration": wc.body_calibration,
                "body_extrinsic_error_m": wc.body_extrinsic_error_m,
                "body_extrinsic_error_deg": wc.body_extrinsic_error_deg,
                "hand_eye_error_m": wc.hand_eye_error_m,
                "hand_eye_error_deg": wc.hand_eye_error_deg,
            },
        )
        # markers: the table markers' corners (base_link), the robot's map of them (raised mapping plane)
        self.capabilities = {
            "headset_camera": SimHeadsetCamera(self.person, self.clock),
            "markers": dict(self.world.markers) or None,
            "ground_truth": self.truth,
        }

    # a park pose may hide this much of the table top's image from the body camera (the Panda's own: 3.5 %,
    # measured), and this much of any object's image box (our choice: Segment then still sees the object)
    PARK_MAX_TABLE_HIDDEN = 0.10
    PARK_MAX_OBJECT_HIDDEN = 0.25

    def _check_park_view(self):
        """Refuse a park pose that stands between the body camera and the table (world.park_q)."""
        table, per_object = self.world.arm_occlusion()
        hidden = {n: v for n, v in per_object.items() if v > self.PARK_MAX_OBJECT_HIDDEN}
        if table > self.PARK_MAX_TABLE_HIDDEN or hidden:
            self.world.close()
            what = ", ".join(f"{v:.0%} of {n}" for n, v in sorted(hidden.items(), key=lambda kv: -kv[1]))
            raise ParkPoseError(
                f"the arm's park pose (world.park_q {list(np.round(self.world.park_q, 3))}) stands between "
                f"the body camera and the table: it hides {table:.0%} of the table"
                + (f" and {what}" if what else "")
                + " from the camera. Give world.park_q a pose out of the camera's view (back and up, away "
                "from the table), e.g. the Panda's default"
            )

    def step(self, dt: float):
        t0 = self.world.time
        self.world.step(dt, self.arm.q_at)
        lag = self.person.cfg.latency_s  # a sample stamped t arrives at t + latency
        self.gaze.push(self.person.gaze(t0 - lag, self.world.time - lag))

    def close(self):
        self.arm.kin.close()
        self.world.close()
