"""What the tests share: a fake backend with every port (scriptable, recording what it is told), a
blackboard for one leaf, and ``run_until`` for whole sessions. The sim, loopback and ROS backends
are checked against the same protocol in test_backend_conformance.py."""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.common import Access, Status

from gazeteach.ports import BackendBase
from gazeteach.types import GazeBatch, JointLimits, MotionState


class FakeClock:
    """Time stands still until a test moves it (``t``)."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def now(self) -> float:
        return self.t


class FakeCalibration:
    def __init__(self, estimate=None):
        self.estimate = estimate

    def headset_to_base(self):
        return self.estimate


class FakeGaze:
    """Hands out the batches a test queues, one per read; an empty batch when there are none."""

    def __init__(self, batches=()):
        self.batches = list(batches)

    def read(self) -> GazeBatch:
        if self.batches:
            return self.batches.pop(0)
        return GazeBatch(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool))


class FakeCamera:
    def __init__(self, frame=None, frame_id: str = "body_camera_optical"):
        self.frame, self.frame_id = frame, frame_id

    def capture(self):
        return self.frame


class FakeArm:
    """A 7-joint arm that reaches nothing (ik None) and never moves; enough for leaves that do not plan."""

    joint_names = [f"joint{k}" for k in range(1, 8)]

    def __init__(self):
        z = np.zeros(7)
        self.limits = JointLimits(z - np.pi, z + np.pi, z + 1.0, z + 5.0, z + 50.0)
        self.T_ee_camera = np.eye(4)
        self.cancelled = 0

    def joint_positions(self):
        return np.zeros(7)

    def fk(self, q):
        return np.eye(4)

    def ik(self, T_base_ee, seed, restarts: int = 10):
        return None

    def in_collision(self, q) -> bool:
        return False

    def set_obstacle(self, name, lo, hi):
        pass

    def clear_obstacles(self):
        pass

    def execute(self, trajectory):
        pass

    def motion(self) -> MotionState:
        return MotionState(False, 1.0)

    def cancel(self):
        self.cancelled += 1


class FakeTeacher:
    """Records what it is told and shown; answers from the lists a test gives (None: no answer yet)."""

    def __init__(self, confirmations=(), names=(), more=False):
        self.told, self.shown, self.prompts = [], [], []
        self.confirmations, self.names, self.more = list(confirmations), list(names), more

    def begin_object(self, index):
        pass

    def more_objects(self):
        return self.more

    def show_box(self, estimate):
        self.shown.append(estimate)

    def confirmation(self):
        return self.confirmations.pop(0) if self.confirmations else None

    def request_class_name(self, prompt):
        self.prompts.append(prompt)

    def class_name(self):
        return self.names.pop(0) if self.names else None

    def request_move(self, prompt):
        self.prompts.append(prompt)

    def moved(self):
        return None

    def request_select(self, prompt):
        self.prompts.append(prompt)

    def selected(self):
        return None

    def tell(self, message, level="info"):
        self.told.append((level, message))

    def progress(self, phase, fraction):
        pass


class FakeBackend(BackendBase):
    """Every required port as a fake; ``capabilities`` as given (none by default, as on ROS)."""

    name = "fake"

    def __init__(self, capabilities: dict | None = None, **ports):
        self.clock = ports.pop("clock", None) or FakeClock()
        self.calibration = ports.pop("calibration", None) or FakeCalibration()
        self.gaze = ports.pop("gaze", None) or FakeGaze()
        self.body_camera = ports.pop("body_camera", None) or FakeCamera()
        self.wrist_camera = ports.pop("wrist_camera", None) or FakeCamera(frame_id="wrist_camera_optical")
        self.arm = ports.pop("arm", None) or FakeArm()
        self.teacher = ports.pop("teacher", None) or FakeTeacher()
        if ports:
            raise TypeError(f"FakeBackend has no port {', '.join(ports)}")
        self.capabilities = dict(capabilities or {})
        self.closed = False

    def close(self):
        self.closed = True


def leaf_blackboard(backend=None, cfg=None, **keys):
    """A cleared blackboard with what every leaf reads (/backend, /config/session, /session/store,
    /teach/failure) and ``keys`` (name with '/' as '__': teach__estimate -> /teach/estimate)."""
    py_trees.blackboard.Blackboard.clear()
    bb = py_trees.blackboard.Client(name="test")
    values = {
        "/backend": backend if backend is not None else FakeBackend(),
        "/config/session": cfg,
        "/session/store": None,
        "/teach/failure": None,
    }
    values.update({"/" + k.replace("__", "/"): v for k, v in keys.items()})
    for k, v in values.items():
        bb.register_key(k, access=Access.WRITE)
        bb.set(k, v)
    return bb


def tick(leaf, dt: float = 0.1):
    """Tick one leaf, then move the fake backend's clock on by a tick, as the tick loop does (a
    worker leaf reads its job's result no earlier than the tick after it started it)."""
    leaf.tick_once()
    clock = py_trees.blackboard.Blackboard.get("/backend").clock
    clock.t += dt


def run_until(h, pred=None, max_sim_s: float = 300.0) -> bool:
    """Tick a built session (app.session.SessionHandle) until ``pred(h)`` holds, the tree ends or
    ``max_sim_s`` of its clock pass; returns whether ``pred`` holds at the end (no ``pred``: whether
    the tree ended)."""
    t_end = h.backend.clock.now() + max_sim_s
    done = lambda: h.tree.root.status in (Status.SUCCESS, Status.FAILURE)  # noqa: E731
    check = pred or (lambda h: done())
    while h.backend.clock.now() < t_end:
        h.loop.tick_once()
        if check(h) or done():
            return check(h)
    return check(h)
