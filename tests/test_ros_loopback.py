"""The same teach tree over the ROS backend's ports, fed by the simulation bridge in process
(every message through CDR with rosbags' Jazzy types), and session bags read back with rosbags.

The live rclpy wiring (gazeteach/ros/node.py, sim/ros_bridge/node.py's BridgeNode) is tested by
test_ros_live.py, which runs only where rclpy imports."""

import json
import os
import sys

import pytest
from py_trees.common import Status

from app.session import build_session, finish_session, run_session
from gazeteach.config import SessionConfig
from sim.ros_bridge import LoopbackBackend, SimBridge

from conftest import scenario_from
from fakes import run_until

ONE_MUG = [{"object": "mug", "name": "mug"}]


@pytest.fixture(autouse=True)
def slow_cameras(monkeypatch):
    """Stream the simulated cameras slower than a robot would (each frame is rendered), at the
    record rate: the test takes half the time and Record still gets a new frame per capture."""
    monkeypatch.setattr(LoopbackBackend, "RATES", {"body_hz": 1.0, "wrist_hz": 2.0})


def one_mug(tmp_path, cfg=None, max_sim_s=200):
    """A loopback session teaching the mug, ticked until it ends; (handle, the object's result)."""
    h = build_session("loopback", scenario_from("quick", teach=ONE_MUG), str(tmp_path / "s"), cfg or SessionConfig())
    run_until(h, max_sim_s=max_sim_s)
    return h, h.results()[0]


@pytest.mark.slow
def test_the_teach_tree_passes_over_the_ros_ports(tmp_path):
    sc = scenario_from("quick", teach=ONE_MUG)
    # no training: what runs over the ROS ports ends with Label (Train reads the disk, not a port);
    # 24 frames (54 by the sweep's rate), each through CDR
    cfg = SessionConfig().set_from_strings(["tree.train=false", "record.views=24"])
    rep = run_session("loopback", sc, str(tmp_path / "s"), cfg, quiet=True, max_sim_s=300)
    assert rep["final_status"] == "SUCCESS" and rep["backend"] == "loopback" and rep["detector"] is None
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["class"] == "mug" and o["frames"] >= 20
    assert o["label_iou_mean"] > 0.7  # the wrist poses came through TF at each image stamp
    assert rep["input_problems"] == {}  # nothing the bridge sent was dropped


@pytest.mark.slow
def test_answers_reach_the_ports_through_the_dashboard_and_bag_tees(tmp_path):
    from app.dashboard import TeacherTee

    h = build_session("loopback", scenario_from("quick", teach=ONE_MUG), str(tmp_path / "s"), SessionConfig(), bag=True)
    h.wrap(teacher=TeacherTee(h.backend.teacher))  # what --dashboard does
    t_end = h.backend.clock.now() + 40

    def phase(name):
        res = h.results()
        return res[0]["phases"][name] if res else None

    while h.backend.clock.now() < t_end and phase("Get Class") != "SUCCESS":
        h.loop.tick_once()
    r = h.results()[0]
    assert r["phases"]["Await Confirm"] == "SUCCESS" and r["phases"]["Get Class"] == "SUCCESS"
    finish_session(h, Status.INVALID, 0)


@pytest.mark.slow
def test_calibration_that_never_arrives_fails_cleanly(tmp_path):
    sc = scenario_from("quick", teach=ONE_MUG, person={"calibration_delay_s": 1e6})
    cfg = SessionConfig()
    cfg.tree.calibration_timeout_s = 2.0
    h = build_session("loopback", sc, str(tmp_path / "s"), cfg)
    run_until(h, max_sim_s=20)
    r = h.results()[0]
    assert r["phases"]["Await Calibration"] == "HALTED" and r["failure"]["reason"] == "calibration_timeout"
    assert h.tree.root.status == Status.SUCCESS  # the supervisor finished the session, no hang
    finish_session(h, Status.SUCCESS, 0)


@pytest.mark.slow
def test_a_silent_body_camera_fails_track_gaze_with_a_reason(tmp_path, monkeypatch):
    orig = SimBridge._camera
    monkeypatch.setattr(SimBridge, "_camera", lambda self, which, t: [] if which == "body" else orig(self, which, t))
    cfg = SessionConfig()
    cfg.gaze.timeout_s, cfg.tree.gaze_attempts = 3.0, 1
    h, r = one_mug(tmp_path, cfg, 30)
    assert r["phases"]["Track Gaze"] == "FAILURE" and r["failure"]["reason"] == "no_camera"
    assert any("camera" in text for _, _, text in h.backend.teacher.sent)
    finish_session(h, Status.SUCCESS, 0)


@pytest.mark.slow
def test_a_controller_abort_fails_record_and_keeps_the_frames(tmp_path, monkeypatch):
    orig = SimBridge._follow
    goals = []

    def abort_the_sweep(self, t):
        if self.goal is not None and self.goal not in goals:
            goals.append(self.goal)
        # the second goal is the sweep (the first is the approach): abort it 3 s into the motion
        if len(goals) == 2 and self.goal is goals[1] and self.goal.status == 2 and t - goals_t0.setdefault(2, t) > 3.0:
            self.sim.arm.cancel()
            self.goal.status, self.goal.code, self.goal.text = 6, -4, "joint 3 left its path tolerance"
            return
        orig(self, t)

    goals_t0 = {}
    monkeypatch.setattr(SimBridge, "_follow", abort_the_sweep)
    cfg = SessionConfig()
    cfg.record.motion_retries = 0  # (with a retry the sweep goes on from there: test_faults.py)
    h, r = one_mug(tmp_path, cfg)
    assert r["phases"]["Record"] == "FAILURE" and r["failure"]["reason"] == "arm_stop"
    assert "ABORTED (PATH_TOLERANCE_VIOLATED): joint 3 left its path tolerance" in r["failure"]["message"]
    assert h.tree.root.status == Status.SUCCESS
    rep = finish_session(h, Status.SUCCESS, 0)
    from gazeteach.dataset import load_object, object_dirs
    from gazeteach.storage import complete_frames

    dirs = object_dirs(os.path.join(str(tmp_path / "s"), "dataset"))
    assert len(dirs) == 1 and len(complete_frames(dirs[0])) >= 3  # what was recorded before the abort stays
    assert load_object(dirs[0])["status"] == "paused"  # stopped where it could go on; not trained on
    assert rep["final_status"] == "SUCCESS"


@pytest.mark.slow
def test_malformed_wrist_images_fail_record_with_the_reason(tmp_path, monkeypatch):
    orig = SimBridge._camera

    def yuv(self, which, t):
        out = orig(self, which, t)
        for key, msg in out:
            if key == "wrist_image":
                msg.encoding = "yuv422"  # a driver set to an encoding we do not read
        return out

    monkeypatch.setattr(SimBridge, "_camera", yuv)
    h, r = one_mug(tmp_path)
    assert r["phases"]["Record"] == "FAILURE" and r["failure"]["reason"] == "no_frames"
    assert "encoding 'yuv422' is not supported" in r["failure"]["message"]
    assert h.tree.root.status == Status.SUCCESS
    rep = finish_session(h, Status.SUCCESS, 0)
    assert any("yuv422" in k for k in rep["input_problems"])


def _read_bag(path):
    from rosbags.rosbag2 import Reader

    from gazeteach.ros.msgs import jazzy_typestore

    ts = jazzy_typestore()
    counts, types, first = {}, {}, {}
    with Reader(path) as r:
        for conn, _t, raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            types[conn.topic] = conn.msgtype
            if conn.topic not in first:
                first[conn.topic] = ts.deserialize_cdr(raw, conn.msgtype)
    return counts, types, first


@pytest.mark.slow
def test_a_sim_session_bag_reads_back(tmp_path):
    out = str(tmp_path / "s")
    cfg = SessionConfig().set_from_strings(["tree.train=false"])  # the bag records the dialogue, not training
    rep = run_session("sim", scenario_from("quick", teach=ONE_MUG), out, cfg, quiet=True, bag=True)
    assert rep["final_status"] == "SUCCESS" and rep["bag"]["error"] is None
    path = os.path.join(out, "bag")
    assert sorted(os.listdir(path)) == ["bag.mcap", "metadata.yaml"]
    counts, types, first = _read_bag(path)
    from gazeteach.bag import TYPES

    assert counts == rep["bag"]["messages"]  # everything queued was written, and read back
    assert set(counts) == set(TYPES)  # every stream of a session is there
    assert all(types[t] == TYPES[t] for t in counts)
    assert counts["/gazeteach/tree_status"] == rep["ticks"]
    assert counts["/gazeteach/wrist/image_raw"] == rep["objects"][0]["frames"]
    img = first["/gazeteach/wrist/image_raw"]
    assert (img.width, img.height, img.encoding) == (160, 120, "rgb8")  # downsampled by 2
    assert json.loads(first["/gazeteach/tree_status"].data)["tick"] == 1
    det = first["/gazeteach/box"]
    assert det.header.frame_id == "base_link" and det.bbox.size.z > 0
    assert first["/gazeteach/trajectory"].joint_names[0] == "panda_joint1"
    # stamps: the wall time the session began plus simulated time
    assert first["/gazeteach/gaze"].header.stamp.sec > 1.7e9


@pytest.mark.slow
def test_a_full_disk_stops_the_bag_not_the_session(tmp_path, monkeypatch):
    from rosbags.rosbag2 import Writer

    orig, n = Writer.write, [0]

    def write(self, conn, t, data):
        n[0] += 1
        if n[0] > 50:
            raise OSError(28, "No space left on device")
        return orig(self, conn, t, data)

    monkeypatch.setattr(Writer, "write", write)
    out = str(tmp_path / "s")
    h = build_session("sim", scenario_from("quick", teach=ONE_MUG), out, SessionConfig(), bag=True)
    run_until(h, max_sim_s=12)
    told = [m for _, level, m in h.truth.person.messages if "session bag" in m]
    rep = finish_session(h, h.tree.root.status, 0)
    assert "No space left on device" in rep["bag"]["error"]
    assert sum(rep["bag"]["messages"].values()) == 50
    assert len(told) == 1 and "goes on without its bag" in told[0]
    with open(os.path.join(out, "status.jsonl")) as f:
        assert sum(1 for _ in f) == rep["ticks"] + 1  # the tree kept ticking (layout line + one per tick)


@pytest.mark.slow
def test_a_bag_path_that_exists_is_refused(tmp_path):
    from gazeteach.bag import BagError

    (tmp_path / "b").mkdir()
    with pytest.raises(BagError, match="exists already"):
        build_session("sim", "quick", str(tmp_path / "s"), SessionConfig(), bag=str(tmp_path / "b"))


def test_the_launch_file_runs_commands_that_exist(monkeypatch):
    """teach.launch.py with stand-ins for the ROS launch API (no ROS here): every process it
    starts names a module that imports, and the supervisor's arguments parse as the CLI's."""
    import importlib.util
    import types

    declared, processes = {}, []

    class Config:
        def __init__(self, name):
            self.name = name

    def declare(name, default_value=None, description=""):
        declared[name] = default_value

    def execute(cmd, **kw):
        processes.append((cmd, kw.get("name")))

    stubs = {
        "launch": types.SimpleNamespace(LaunchDescription=list),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=declare, ExecuteProcess=execute),
        "launch.conditions": types.SimpleNamespace(IfCondition=Config, UnlessCondition=Config),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=Config),
    }
    for k, v in stubs.items():
        monkeypatch.setitem(sys.modules, k, v)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location(
        "teach_launch", os.path.join(here, "gazeteach", "ros", "launch", "teach.launch.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.generate_launch_description()
    assert {n for _, n in processes} == {"gazeteach_sim_bridge", "gazeteach_supervisor"}
    from app.cli import build_parser

    for cmd, name in processes:
        args = [declared[a.name] if isinstance(a, Config) else a for a in cmd]
        assert args[0] == sys.executable and args[1] == "-m"
        module = importlib.import_module(args[2])  # runnable with -m: a package's __main__, or a module's main()
        runnable = module.__spec__.submodule_search_locations and importlib.util.find_spec(f"{args[2]}.__main__")
        assert runnable or callable(getattr(module, "main", None)), args[2]
        if name == "gazeteach_supervisor":
            ns = build_parser().parse_args(args[3:])
            assert ns.backend == "ros" and ns.bag and os.path.exists(ns.params)


@pytest.mark.slow
def test_the_iros23_dialogue_over_the_ros_ports_boxes_by_the_hit_point_topic(tmp_path, monkeypatch):
    """IROS'23 over ROS: "select" comes back on the confirm topic, and the box is made of the
    headset's hit points (the hit-point topic, joined to the rays of the same stamps)."""
    import sim.ros_bridge.loopback as rb  # LoopbackBackend takes its parameters from there

    orig = rb.sim_params

    def with_hits(base=None):
        p = orig(base)
        p.gaze_hitpoint_topic = "/hololens2/gaze/hitpoint"
        return p

    monkeypatch.setattr(rb, "sim_params", with_hits)
    cfg = SessionConfig().set_from_strings(
        ["tree.dialogue=iros23", "segment.method=gaze", "label.method=ga-gbvs", "tree.train=false", "record.views=24"]
    )
    rep = run_session(
        "loopback", scenario_from("quick", teach=ONE_MUG), str(tmp_path / "s"), cfg, quiet=True, max_sim_s=300
    )
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["frames"] >= 20 and o["label_iou_mean"] > 0.5
    assert rep["input_problems"] == {}
