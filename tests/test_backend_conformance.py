"""One set of checks on every backend: the sim, the loopback (the ROS ports over the sim), the ROS
backend's classes without rclpy, and the tests' fake. Each has the seven ports in the shapes of
gazeteach.ports, answers every capability name (an object or None), refuses an unknown one, and
wraps through BackendView alone."""

import dataclasses
import os

import numpy as np
import pytest

from gazeteach.ports import (
    CAPABILITIES,
    REQUIRED_PORTS,
    Backend,
    BackendBase,
    BackendError,
    BackendView,
    Camera,
    check_backend,
    require,
)
from gazeteach.storage import read_json

from conftest import scenario_from
from fakes import FakeArm, FakeBackend, FakeClock, FakeTeacher, leaf_blackboard, run_until

SHAPES = {
    "headset_camera": lambda c: isinstance(c, Camera),
    "markers": lambda c: isinstance(c, dict),
    "ground_truth": lambda c: callable(c.intended_object) and hasattr(c, "scenario"),
    "input_problems": lambda c: hasattr(c, "counts"),
    "frames": lambda c: {"base", "headset"} <= set(c),
    "tick_hook": callable,
}


def conforms(b) -> set:
    """The shared checks; returns the capabilities offered."""
    check_backend(b)
    assert isinstance(b, Backend) and b.name and isinstance(b.realtime, bool)
    for port, proto in REQUIRED_PORTS.items():
        assert isinstance(getattr(b, port), proto), port
    assert isinstance(b.clock.now(), float)
    offered = {}
    for name in CAPABILITIES:
        cap = b.capability(name)
        offered[name] = cap is not None
        assert cap is None or SHAPES[name](cap), name
    with pytest.raises(KeyError, match="unknown capability"):
        b.capability("teleport")
    # the one wrapping mechanism: a replaced port is the view's, all else is the inner backend's
    teacher = FakeTeacher()
    v = BackendView(b, teacher=teacher, capabilities={"markers": {}})
    check_backend(v)
    assert v.teacher is teacher and v.arm is b.arm and v.name == b.name and v.realtime == b.realtime
    assert v.capability("markers") == {} and all(
        v.capability(n) is b.capability(n) for n in CAPABILITIES if n != "markers"
    )
    assert b.teacher is not teacher  # the backend itself is untouched
    with pytest.raises(TypeError, match="replaces ports"):
        BackendView(b, world=None)
    return {n for n, yes in offered.items() if yes}


def test_the_fake_backend():
    b = FakeBackend()
    assert conforms(b) == set()
    BackendView(b).close()
    assert b.closed  # a view closes what it wraps


@pytest.mark.slow
def test_the_sim_backend():
    from sim.backend import SimBackend

    b = SimBackend(scenario_from("quick"), markers=True)
    try:
        assert conforms(b) == {"headset_camera", "markers", "ground_truth"}
        assert b.capability("ground_truth").intended_object(0) == scenario_from("quick").teach[0].object
    finally:
        b.close()


@pytest.mark.slow
def test_the_loopback_backend():
    from gazeteach.ros.params import load_params
    from sim.ros_bridge import LoopbackBackend

    b = LoopbackBackend(scenario_from("quick"), load_params(None))
    try:
        assert conforms(b) == {"ground_truth", "input_problems", "frames"}
    finally:
        b.close()


def test_the_ros_backend_classes_without_rclpy():
    """RosBackend's ports are these classes; built here on fakes of TF, the trajectory action and
    the kinematics (rclpy is what __init__ alone needs), with RosBackend's own capability table."""
    from gazeteach.ros.msgs import RosbagsFlavour
    from gazeteach.ros.node import RosBackend
    from gazeteach.ros.params import RosParams
    from gazeteach.ros.ports import Problems, RosArm, RosCalibration, RosCamera, RosGazeSource, RosTeacher, TfTree

    class Kin:
        lower, upper, max_velocity = -np.ones(7), np.ones(7), np.ones(7)

    p, clock, tf, problems, f = RosParams(), FakeClock(1.0), TfTree(), Problems(), RosbagsFlavour()
    b = object.__new__(RosBackend)  # no node: the classes and the table only
    b.p, b.problems, b.clock = p, problems, clock
    b.calibration = RosCalibration(tf, clock, p)
    b.gaze = RosGazeSource(tf, clock, p, problems)
    b.body_camera = RosCamera("body_camera", tf, clock, p.body_camera, p.base_frame, problems)
    b.wrist_camera = RosCamera("wrist_camera", tf, clock, p.wrist_camera, p.base_frame, problems)
    b.arm = RosArm(p, clock, Kin(), None, f, np.eye(4), problems)
    b.teacher = RosTeacher(lambda key, msg: None, clock, p, f)
    b._set_capabilities()
    assert issubclass(RosBackend, BackendBase) and RosBackend.realtime
    assert conforms(b) == {"input_problems", "frames", "tick_hook"}


def test_a_backend_missing_a_port_is_named():
    b = FakeBackend()
    b.arm = None
    with pytest.raises(BackendError, match=r"lacks the required port\(s\) arm"):
        check_backend(b)
    b.arm, b.teacher = FakeArm(), object()  # there, but not a Teacher
    with pytest.raises(BackendError, match="teacher"):
        check_backend(b)


def test_a_missing_capability_names_what_needs_it_and_the_setting():
    with pytest.raises(
        BackendError,
        match="Segment needs the backend's 'headset_camera' capability.*which the fake backend "
        "lacks; set segment.method: cloud",
    ):
        require(FakeBackend(), "headset_camera", "Segment", "set segment.method: cloud")


def test_the_teach_tree_refuses_a_backend_without_an_arm_at_setup():
    import py_trees

    from gazeteach.config import SessionConfig
    from trees.teach import create_teach_tree

    b = FakeBackend()
    b.arm = None
    leaf_blackboard(b, SessionConfig(), session__results=[], teach__record=None)
    tree = py_trees.trees.BehaviourTree(create_teach_tree(SessionConfig()))
    with pytest.raises(BackendError, match=r"fake backend lacks the required port\(s\) arm"):
        tree.setup(timeout=5)


class _NoTruth:
    """A camera port whose frames carry no ground-truth extras."""

    def __init__(self, cam):
        self.cam, self.frame_id = cam, cam.frame_id

    def capture(self):
        f = self.cam.capture()
        if f is not None:
            f = dataclasses.replace(f, extras={})
        return f


def _lockstep_session(tmp_path, name, strip):
    from app.session import build_session, finish_session
    from gazeteach.config import SessionConfig
    from trees.runner import visits

    cfg = SessionConfig()
    cfg.tree.train, cfg.tree.lockstep = False, True
    cfg.record.views = 24  # (54 by the sweep's rate) the same path and labels either way; half the frames to compare
    out = str(tmp_path / name)
    h = build_session("sim", scenario_from("quick", teach=[{"object": "mug", "name": "mug"}]), out, cfg)
    if strip:  # no truth in the frames, and no ground_truth capability for any leaf to ask for
        truth = h.truth
        h.wrap(
            capabilities={"ground_truth": None},
            body_camera=_NoTruth(h.backend.body_camera),
            wrist_camera=_NoTruth(h.backend.wrist_camera),
        )
        assert h.backend.capability("ground_truth") is None and truth is not None
    run_until(h, max_sim_s=300)
    rep = finish_session(h, h.tree.root.status, 0)
    obj = os.path.join(out, "dataset", "mug", "mug00")
    rois = {f: read_json(os.path.join(obj, "roi", f)) for f in sorted(os.listdir(os.path.join(obj, "roi")))}
    gt = os.path.join(obj, "gt")
    return rep, visits(os.path.join(out, "status.jsonl")), rois, len(os.listdir(gt)) if os.path.isdir(gt) else 0


@pytest.mark.slow
def test_the_tree_does_not_use_the_simulations_ground_truth(tmp_path):
    """The same lockstep session with and without the sim cameras' ground-truth extras: the same
    path through the tree, tick for tick, and the same labels; only the report's scores against
    the truth are missing."""
    rep, path, rois, gt = _lockstep_session(tmp_path, "with", strip=False)
    rep_s, path_s, rois_s, gt_s = _lockstep_session(tmp_path, "without", strip=True)
    assert gt and not gt_s  # the truth really was gone
    assert rep["objects"][0]["outcome"] == "SUCCESS" and rep["objects"][0]["label_iou_mean"] > 0.6
    assert rep_s["objects"][0]["label_iou_mean"] is None
    assert path_s == path and rep_s["ticks"] == rep["ticks"]
    assert len(rois) == rep["objects"][0]["frames"] and sorted(rois_s) == sorted(rois)
    for f, r in rois.items():  # the same labels to the last bit (open3d's RANSAC is seeded, on one thread)
        assert r == rois_s[f], f
