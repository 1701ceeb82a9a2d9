"""The teaching in 3D (app/scene3d.py): a session's Rerun recording read back entity by entity at
the times things happened, the live view and a replay in a real browser, a killed session's
recording, and a session without the viewer (issue: see the teaching in 3D)."""

import glob
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from py_trees.common import Status

from app.scene3d import SPOOL, read_entities
from app.session import build_session, finish_session, start_scene3d
from gazeteach.config import SessionConfig
from trees.runner import visits

from conftest import scenario_from

CHROMIUM = os.environ.get("GAZETEACH_CHROMIUM", "/usr/bin/chromium")
ARTIFACTS = os.environ.get("GAZETEACH_ARTIFACTS", os.path.join(os.path.dirname(__file__), "..", "test-artifacts"))
# WebGL in headless Chromium without a GPU: the software rasteriser (Rerun says so in its header)
GL_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--ignore-gpu-blocklist"]


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": 960, "height": 600})
    page.goto(url)
    page.wait_for_selector("canvas", timeout=60000)
    return page


@pytest.mark.slow
def test_a_session_recording_has_each_entity_at_the_time_it_happened_live_and_replayed(tmp_path):
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"no Chromium at {CHROMIUM}: run 'make setup' as root or point GAZETEACH_CHROMIUM at one")
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    cfg.record.views = 24  # (54 by the sweep's rate) a shorter Record and Label: the test's time
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    scene = start_scene3d(h, live=True, grpc_port=0, web_port=0)
    assert scene is not None and scene.url.startswith("http://127.0.0.1:")
    assert scene.wait_ready(120)  # the recorder starts beside the session, which does not wait for it
    rec = lambda: getattr(h.leaf("Record"), "rec", None)
    os.makedirs(ARTIFACTS, exist_ok=True)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=GL_ARGS)
        try:
            # the page watches from the start, taking the data in while the session runs (with
            # the software rasteriser here it draws about a simulated second per second)
            page = _open(browser, scene.url)
            # to the middle of Record: the robot, the ring and the wrist's frames in the 3D view
            h.loop.run(max_sim_s=900, should_stop=lambda loop: rec() is not None and rec().index >= 12)
            assert h.leaf("Record").status == Status.RUNNING
            while scene.logged < h.loop.ticks:  # the logging thread has every tick so far
                time.sleep(0.05)
            page.wait_for_timeout(12000)
            page.screenshot(path=os.path.join(ARTIFACTS, "scene3d-record.png"))
            page.close()
            final = h.loop.run(max_sim_s=900)
        finally:
            report = finish_session(h, Status.SUCCESS, 0)
        assert final == Status.SUCCESS
        # the replay: the same file in the web viewer
        from app.scene3d import replay

        served = replay(os.path.join(h.store.root, "scene.rrd"), grpc_port=0, web_port=0)
        page = _open(browser, served["url"])
        page.wait_for_timeout(10000)
        page.screenshot(path=os.path.join(ARTIFACTS, "scene3d-replay.png"))
        browser.close()
    for name in ("scene3d-record.png", "scene3d-replay.png"):
        assert os.path.getsize(os.path.join(ARTIFACTS, name)) > 20000
    assert report["scene3d"]["path"] == "scene.rrd" and report["scene3d"]["errors"] == []
    root = h.store.root
    ents = read_entities(os.path.join(root, "scene.rrd"))
    ticks_of = {}
    for tick, node, status in visits(os.path.join(root, "status.jsonl")):
        if status == "S":
            ticks_of.setdefault(node, tick)

    def first_tick(entity):
        return min(k for _, k in ents[entity] if k is not None)

    # the estimate, the class and the ring: on the tick their leaf succeeded
    assert first_tick("/world/object/box") == ticks_of["Segment"]
    assert first_tick("/world/object/cloud") == ticks_of["Segment"]
    assert first_tick("/world/arc/kept") == ticks_of["Plan Arc"]
    assert first_tick("/world/gaze/fixations") <= ticks_of["Track Gaze"]
    assert first_tick("/world/headset/calibrated") <= ticks_of["Await Calibration"]
    for e in ("/world/headset/true", "/world/body_camera/rgb", "/world/body_camera/depth", "/world/gaze/rays"):
        assert e in ents, e
    # the robot: its URDF static, its joints every tick the arm moved, through Record
    assert any(e.startswith("/panda/collision_geometries/") for e in ents)
    j1 = _tf_ticks(os.path.join(root, "scene.rrd"), "panda_link1")
    assert len(j1) > 100 and max(j1) > ticks_of["Record"] - 10
    # every wrist frame at its own stamp, with Label's box on it at the same stamp
    obj = glob.glob(os.path.join(root, "dataset", "*", "*", "pose"))[0]
    stamps = sorted(round(json.load(open(p))["stamp"], 6) for p in glob.glob(os.path.join(obj, "*.json")))
    rgb = sorted({s for s, _ in ents["/world/wrist_camera/rgb"]})
    assert len(stamps) > 20 and all(s in rgb for s in stamps), (stamps[:5], rgb[:5])
    labelled = sorted({s for s, _ in ents["/world/wrist_camera/label"]})
    assert labelled == stamps
    assert first_tick("/world/wrist_camera/label") >= ticks_of["Label"]  # logged when Label made them


class _Clock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t


class _Backend:
    """What Scene3D asks of a backend, nothing more (no URDF, no ground truth)."""

    def __init__(self):
        self.clock = _Clock()
        self.arm = type("Arm", (), {"joint_positions": staticmethod(lambda: np.zeros(7))})()

    def capability(self, name):
        return None


KILLED = textwrap.dedent(
    """
    import os, signal, sys, time
    import numpy as np
    from py_trees.blackboard import Blackboard
    sys.path.insert(0, {tests!r})
    from test_scene3d import _Backend
    from app.scene3d import Scene3D
    from gazeteach.keys import TEACH_FIXATIONS
    from gazeteach.types import Fixation
    b = _Backend()
    loop = type("Loop", (), {{"ticks": 0}})()
    s = Scene3D(loop, b, {path!r}).start()
    for k in range(40):
        loop.ticks, b.clock.t = k, 0.1 * k
        if k % 2 == 0:  # new fixations every other tick: a value that stays is logged once
            p = np.array([0.5, 0.0, 0.02 * k])
            Blackboard.storage[TEACH_FIXATIONS] = (Fixation(0.0, 0.1, p, p, p, 3),)
        s.on_tick(loop)
    while s.logged < 40:  # all of it on the recorder's spool; nothing closed, nothing flushed
        time.sleep(0.01)
    print("handed", s._proc.pid, flush=True)
    if {both!r}:  # the recorder too, whatever it has read of the spool and written
        os.kill(s._proc.pid, signal.SIGKILL)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


INTERRUPTED = textwrap.dedent(
    """
    import json, signal, sys, time
    import numpy as np
    # as a terminal's foreground job has it: a suite run in the background (nohup, `make test &`)
    # hands its children SIGINT ignored, and Python then keeps it so (the session would sleep on)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from py_trees.blackboard import Blackboard
    sys.path.insert(0, {tests!r})
    from test_scene3d import _Backend
    from app.scene3d import Scene3D
    from gazeteach.keys import TEACH_FIXATIONS
    from gazeteach.types import Fixation
    b = _Backend()
    loop = type("Loop", (), {{"ticks": 0}})()
    s = Scene3D(loop, b, {path!r}).start()
    try:
        assert s.wait_ready(120)
        for k in range(40):
            loop.ticks, b.clock.t = k, 0.1 * k
            p = np.array([0.5, 0.0, 0.02 * k])
            Blackboard.storage[TEACH_FIXATIONS] = (Fixation(0.0, 0.1, p, p, p, 3),)
            s.on_tick(loop)
        while s.logged < 40:
            time.sleep(0.01)
        print("waiting", flush=True)
        time.sleep(120)
    except KeyboardInterrupt:  # as run_session takes it: the session is finished, the recording closed
        print(json.dumps(s.close()), flush=True)
    """
)


def test_ctrl_c_reaches_the_whole_process_group_and_the_recording_still_closes(tmp_path):
    """A terminal's Ctrl-C goes to the session and its recorder alike: the session closes the
    recording, so the recorder must not die of it first."""
    path = str(tmp_path / "scene.rrd")
    here = os.path.dirname(os.path.abspath(__file__))
    p = subprocess.Popen(
        [sys.executable, "-c", INTERRUPTED.format(tests=here, path=path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        assert p.stdout.readline().strip() == "waiting", p.stderr.read()[-2000:]
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    report = json.loads(out.strip().splitlines()[-1])
    assert report["errors"] == [] and report["recorder_cpu_s"] is not None and report["recorder_peak_rss_mb"] > 0, (
        report,
        err[-2000:],
    )
    assert [k for _, k in read_entities(path)["/world/gaze/fixations"]] == list(range(40))


def _killed(path: str, both: bool) -> subprocess.CompletedProcess:
    """KILLED run to its SIGKILL, recording to ``path`` (``both``: its recorder killed first)."""
    here = os.path.dirname(os.path.abspath(__file__))
    r = subprocess.run(
        [sys.executable, "-c", KILLED.format(tests=here, path=path, both=both)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == -signal.SIGKILL and "handed" in r.stdout, r.stderr[-2000:]
    return r


def test_a_killed_sessions_recording_opens_up_to_its_last_event(tmp_path):
    path = str(tmp_path / "scene.rrd")
    r = _killed(path, both=False)
    # the recorder outlives the session: it logs what was spooled, closes the file, removes the spool, ends
    pid, t_end = int(r.stdout.split("handed")[1].split()[0]), time.monotonic() + 120
    while time.monotonic() < t_end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the recorder {pid} of the killed session did not end")
    ents = read_entities(path)
    fix = ents["/world/gaze/fixations"]
    assert [k for _, k in fix] == list(range(0, 40, 2))  # each change, to the last one before the kill
    assert fix[-1][0] == pytest.approx(3.8)
    assert not os.path.exists(path + SPOOL)
    from app.scene3d import replay

    served = replay(path, grpc_port=0, web_port=0)  # and it is served
    import urllib.request

    with urllib.request.urlopen(served["url"].split("?")[0], timeout=10) as resp:
        assert resp.status == 200 and b"rerun" in resp.read().lower()
    # `gazeteach replay DIR --host 0.0.0.0`: the dashboard goes off the loopback, the 3D data does not
    import argparse

    from app.cli import _replay_3d

    dash = type("Dash", (), {"view3d": None})()
    args = argparse.Namespace(dir=str(tmp_path), host="0.0.0.0", port3d=0, web_port3d=0)
    served = _replay_3d(args, dash)
    assert dash.view3d == served["url"] and "127.0.0.1%3A" in served["url"]


def test_a_session_killed_with_its_recorder_has_its_recording_made_from_the_spool(tmp_path, capfd):
    """Killed together (the process group's SIGKILL, the OOM killer): the spool stays, and the next
    start in that directory (a --resume) or `gazeteach replay` makes the recording from it, every
    whole record to the last; one cut short (killed as it wrote) is said and left out."""
    import shutil

    from app.scene3d import _FRAME, Scene3D, orphans, replay

    run, path = tmp_path / "run", str(tmp_path / "run" / "scene.rrd")
    run.mkdir()
    _killed(path, both=True)
    spool = path + SPOOL
    assert orphans(str(run)) == [spool]
    with open(spool, "ab") as fh:  # its last record cut short, as a kill in the middle of a write leaves it
        fh.write(_FRAME.pack(1000) + b"\0" * 10)
    shutil.copytree(run, tmp_path / "copy")  # a session directory moved, then resumed

    served = replay(path, grpc_port=0, web_port=0)  # gazeteach replay: made, then served
    assert served["url"] and not os.path.exists(spool) and orphans(str(run)) == []
    assert [k for _, k in read_entities(path)["/world/gaze/fixations"]] == list(range(0, 40, 2))
    assert "ends in a record cut short (18 bytes" in capfd.readouterr().err

    b, loop = _Backend(), type("Loop", (), {"ticks": 0})()
    moved = str(tmp_path / "copy" / "scene.rrd")
    s = Scene3D(loop, b, str(tmp_path / "copy" / "scene.1.rrd")).start()  # as a resumed session starts
    report = s.close()
    assert report["finished"] == ["scene.rrd"] and report["errors"] == [], report
    assert [k for _, k in read_entities(moved)["/world/gaze/fixations"]] == list(range(0, 40, 2))
    assert sorted(os.listdir(tmp_path / "copy")) == ["scene.1.rrd", "scene.rrd"]


def test_a_wrist_frame_at_its_own_stamp_with_its_label_the_training_curve_and_detections(tmp_path):
    """A real robot's frame arrives after its stamp: the image, and Label's box logged later on,
    land at the stamp, not at the tick that saw them."""
    from py_trees.blackboard import Blackboard

    from app.scene3d import Scene3D
    from gazeteach.dataset import write_saliency
    from gazeteach.geometry import Intrinsics
    from gazeteach.keys import DETECT_DETECTIONS, DETECTOR_PROGRESS, TEACH_LABELS, TEACH_LAST_VIEW, TEACH_OBJECT_DIR
    from gazeteach.types import RGBDFrame

    obj = tmp_path / "obj"
    for sub in ("roi", "pose"):
        (obj / sub).mkdir(parents=True)
    K = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)
    frame = RGBDFrame(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64), np.float32), K, np.eye(4), 1.234, "wrist")
    json.dump({"stamp": 1.234, "T_base_cam": np.eye(4).tolist()}, open(obj / "pose" / "0000.json", "w"))
    json.dump({"method": "projection", "labels": [{"box": [4, 5, 30, 40]}]}, open(obj / "roi" / "0000.json", "w"))
    # a second frame labelled from a saliency map: the map goes over that frame, not over the first
    json.dump({"stamp": 1.5, "T_base_cam": np.eye(4).tolist()}, open(obj / "pose" / "0001.json", "w"))
    own = {"box": [8, 8, 40, 40], "own": True, "method": "ga-gbvs"}
    json.dump({"method": "ga-gbvs", "labels": [own]}, open(obj / "roi" / "0001.json", "w"))
    json.dump(K.to_dict(), open(obj / "camera_info.json", "w"))
    write_saliency(str(obj), 1, np.outer(np.hanning(12), np.hanning(16)))
    b = _Backend()
    loop = type("Loop", (), {"ticks": 0})()
    Blackboard.clear()  # nothing of another test's session on it
    s = Scene3D(loop, b, str(tmp_path / "scene.rrd")).start()
    st = Blackboard.storage
    try:
        st[TEACH_OBJECT_DIR] = str(obj)
        loop.ticks, b.clock.t = 5, 2.0
        st[TEACH_LAST_VIEW] = frame
        s.on_tick(loop)
        loop.ticks, b.clock.t = 9, 3.5
        st[TEACH_LABELS] = {"objects": {}}
        s.on_tick(loop)
        # the training's curve, an epoch at the tick it is seen; the recogniser's boxes on the body view
        hist = [{"epoch": 1, "loss": 2.0, "val_AP50": 0.1}, {"epoch": 2, "loss": 1.5, "val_AP50": None}]
        st[DETECTOR_PROGRESS] = {"status": "training", "history": hist}
        loop.ticks, b.clock.t = 12, 5.0
        s.on_tick(loop)
        hist.append({"epoch": 3, "loss": 1.0, "val_AP50": 0.4})  # the learner appends to the same list
        loop.ticks, b.clock.t = 15, 6.0
        st[DETECT_DETECTIONS] = [{"box": [1, 2, 20, 30], "label": "mug", "score": 0.9}]
        s.on_tick(loop)
    finally:
        report = s.close()
        Blackboard.clear()
    assert report["errors"] == []
    ents = read_entities(str(tmp_path / "scene.rrd"))
    assert ents["/world/wrist_camera/rgb"] == [(1.234, 5)]
    assert ents["/world/wrist_camera/label"] == [(1.234, 9), (1.5, 9)]  # made at tick 9, on the frames' stamps
    sal = _rows_with(str(tmp_path / "scene.rrd"), "/world/wrist_camera/saliency")
    assert [(t, "blob" in kinds) for t, kinds in sal] == [(1.234, False), (1.5, True)]  # cleared, then the map
    assert ents["/training/loss"] == [(5.0, 12), (5.0, 12), (6.0, 15)]
    assert ents["/training/val_AP50"] == [(5.0, 12), (6.0, 15)]  # an epoch without validation has no point
    assert ents["/world/body_camera/detections"] == [(6.0, 15)]


def _tf_ticks(path: str, child: str) -> list:
    """The ticks of /tf's rows that move the URDF link ``child``."""
    from rerun.chunk import RrdReader

    out = []
    for c in RrdReader(path).stream().to_chunks():
        if c.entity_path == "/tf":
            rb = c.to_record_batch()
            frames = rb.column("Transform3D:child_frame").to_pylist()
            out += [k for k, f in zip(rb.column("tick").to_pylist(), frames) if f == [child]]
    return sorted(out)


URDF = """<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
  <joint name="ab" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.4 0.5"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-1.0" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="bc" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.05 0" rpy="-0.7 0.2 1.1"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="1" velocity="1"/></joint>
  <joint name="cd" type="continuous"><parent link="c"/><child link="d"/>
    <origin xyz="0 0 0.1" rpy="0 1.2 0"/><axis xyz="1 0 0"/></joint>
</robot>
"""


def test_the_joints_transforms_are_rerun_s_own(tmp_path):
    """joint_transforms (vectorised) against Rerun's UrdfJoint.compute_transform_columns, on
    joints whose origins turn about all three axes, a prismatic one, and values past the limits."""
    import warnings

    from rerun.urdf import UrdfTree

    from app.scene3d import joint_transforms

    (tmp_path / "r.urdf").write_text(URDF)
    joints = UrdfTree.from_file_path(str(tmp_path / "r.urdf")).joints()
    q = np.random.default_rng(0).uniform(-2.0, 2.0, (25, 3))
    tr, quat = joint_transforms(joints, q)
    for k, j in enumerate(joints):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Rerun warns of each value it clamps
            cols = j.compute_transform_columns(q[:, k].tolist())
        rb = {c.component_descriptor().component: c.as_arrow_array() for c in cols}
        want_t = np.array(rb["Transform3D:translation"].flatten().to_pylist(), float).reshape(-1, 3)
        want_q = np.array(rb["Transform3D:quaternion"].flatten().to_pylist(), float).reshape(-1, 4)
        np.testing.assert_allclose(tr[k], want_t, atol=1e-6)
        sign = np.sign(np.sum(want_q * quat[k], 1))[:, None]  # q and -q are one rotation
        np.testing.assert_allclose(sign * quat[k], want_q, atol=1e-6)


def _rows_with(path: str, entity: str) -> list:
    """(sim s, the components' column names) of each row of an entity, in time order."""
    from rerun.chunk import RrdReader

    rows = []
    for c in RrdReader(path).stream().to_chunks():
        if c.entity_path != entity:
            continue
        rb = c.to_record_batch()
        kinds = " ".join(n for n in rb.schema.names if ":" in n)
        for k, sim in enumerate(rb.column("sim").cast("int64").to_pylist()):
            # a component cleared (null) or an empty row of a partitioned column (nothing drawn): absent
            present = " ".join(n for n in kinds.split() if rb.column(n)[k].is_valid and len(rb.column(n)[k].as_py()))
            rows.append((round(sim / 1e9, 6), present))
    return sorted(rows)


@pytest.mark.slow
def test_without_the_viewer_or_with_its_ports_taken_the_session_goes_on(tmp_path, monkeypatch, capsys):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    try:
        import importlib.util

        real = importlib.util.find_spec
        monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rerun" else real(name, *a))
        assert start_scene3d(h, live=True) is None
        assert "3D view: off (rerun-sdk is not installed" in capsys.readouterr().err
        monkeypatch.setattr(importlib.util, "find_spec", real)
        with socket.socket() as taken:
            taken.bind(("127.0.0.1", 0))
            taken.listen()
            port = taken.getsockname()[1]
            scene = start_scene3d(h, live=True, grpc_port=port, web_port=0)
            assert scene is not None and port in scene.taken and f":{port}/" not in scene.url
        for _ in range(30):
            h.loop.tick_once()
        assert h.loop.ticks == 30
    finally:
        report = finish_session(h, Status.INVALID, 0)
    assert report["scene3d"]["ticks_logged"] == 30 and report["scene3d"]["bytes"] > 0


def test_a_value_that_does_not_pickle_and_a_recorder_that_dies_cost_the_recording_not_the_session(tmp_path, capsys):
    """The recorder is a process of its own: a watched value it cannot be sent is left out (the
    tick's other values still drawn), and a recorder gone mid-session is said, once, while the
    session's ticks go on."""
    import threading

    from py_trees.blackboard import Blackboard

    from app.scene3d import Scene3D
    from gazeteach.keys import TEACH_CLASS_NAME, TEACH_FIXATIONS
    from gazeteach.types import Fixation

    b = _Backend()
    loop = type("Loop", (), {"ticks": 0})()
    Blackboard.clear()
    st = Blackboard.storage
    path = str(tmp_path / "scene.rrd")
    s = Scene3D(loop, b, path).start()
    assert s.wait_ready(60)
    try:
        for k in range(6):
            loop.ticks, b.clock.t = k, 0.1 * k
            p = np.array([0.5, 0.0, 0.02 * k])
            st[TEACH_FIXATIONS] = (Fixation(0.0, 0.1, p, p, p, 3),)
            if k == 3:  # at the same tick as a new fixation
                st[TEACH_CLASS_NAME] = threading.Lock()
            s.on_tick(loop)
    finally:
        report = s.close()
    assert [k for _, k in read_entities(path)["/world/gaze/fixations"]] == list(range(6))
    assert any("tick 3: /teach/class_name (lock) does not pickle" in e for e in report["errors"]), report["errors"]

    s = Scene3D(loop, b, str(tmp_path / "gone.rrd")).start()
    try:
        s._proc.kill()
        s._proc.join(10)
        for k in range(6, 20):
            loop.ticks, b.clock.t = k, 0.1 * k
            st[TEACH_FIXATIONS] = (Fixation(0.0, 0.1, p, p, p, 3),)
            s.on_tick(loop)
            time.sleep(0.05)
    finally:
        report = s.close(timeout=60)
        Blackboard.clear()
    assert report["ticks_logged"] == 14
    assert any("the recorder process is gone" in e for e in report["errors"]), report["errors"]
    said = capsys.readouterr().err
    assert said.count("3D view: live view stopped (the recorder process is gone") == 1, said
    # the spool went on: at close the file is made from it, every tick the session handed over
    assert report["finished"] == ["gone.rrd"]
    assert [k for _, k in read_entities(str(tmp_path / "gone.rrd"))["/world/gaze/fixations"]] == list(range(6, 20))


def _spool_of(path: str, records: list):
    """A spool as a session writes it: each record its length, then its pickle."""
    import pickle

    from app.scene3d import _FRAME

    with open(path, "wb") as fh:
        for r in records:
            body = r if isinstance(r, bytes) else pickle.dumps(r, pickle.HIGHEST_PROTOCOL)
            fh.write(_FRAME.pack(len(body)) + body)


def test_the_recorder_reads_a_spool_a_bounded_look_at_a_time_in_order(tmp_path, monkeypatch):
    """Behind the session, the recorder read the whole spool at once (a whole object's frames, 18 MB):
    now at most SPOOL_READ_BYTES a look, a longer record whole, every record once and in order."""
    import pickle

    import app.scene3d as s3

    monkeypatch.setattr(s3, "SPOOL_READ_BYTES", 200)
    records = [{"k": i, "pad": b"x" * (20 if i != 3 else 1000)} for i in range(8)]
    longest = max(len(pickle.dumps(r, pickle.HIGHEST_PROTOCOL)) for r in records) + s3._FRAME.size
    _spool_of(str(tmp_path / "a.spool"), records)
    with open(tmp_path / "a.spool", "rb") as fh:
        reader, got, looks = s3._SpoolReader(fh), [], 0
        while True:
            at = fh.tell()
            got += reader.records()
            looks += 1
            assert fh.tell() - at <= longest, "a look read past its bound"
            if not reader.more:
                break
        assert got == records and looks > 3 and not reader.buf


def test_a_spool_that_names_anything_but_data_is_not_run(tmp_path, capfd):
    """`gazeteach replay DIR` makes a spool left in DIR into its recording, and DIR may have come
    from anyone: a pickle naming a callable (here `open`, which would make a file) is refused, the
    records around it are still made into the recording, and the refusal is said."""
    import pickle

    from app.scene3d import finish_orphans
    from gazeteach.keys import TEACH_FIXATIONS
    from gazeteach.types import Fixation

    marker = tmp_path / "made-by-the-pickle"

    class Hostile:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    p = np.zeros(3)
    fix = lambda k: ("items", [(k, k / 10, None, None, {TEACH_FIXATIONS: (Fixation(0.0, 0.1, p, p, p + k, 3),)})])
    spec = {"recording_id": None, "saliency_methods": [], "urdf": None}
    run = tmp_path / "run"
    run.mkdir()
    _spool_of(str(run / "scene.rrd.spool"), [spec, fix(0), fix(2), pickle.dumps(Hostile()), fix(4)])
    assert finish_orphans(str(run)) == [str(run / "scene.rrd")]
    assert not marker.exists(), "the spool's pickle ran a callable"
    # the refused record alone is lost: its length is known, so the one after it is still drawn
    assert [k for _, k in read_entities(str(run / "scene.rrd"))["/world/gaze/fixations"]] == [0, 2, 4]
    err = capfd.readouterr().err
    assert "a record skipped" in err and "names io.open" in err and "not a gazeteach spool" in err, err


def test_the_spool_s_unpickler_takes_data_and_refuses_callables_and_modules_not_imported(tmp_path, monkeypatch):
    import io
    import pickle
    import types

    from app.scene3d import _SpoolUnpickler
    from gazeteach.types import Fixation

    def load(module, name):  # a pickle that names module.name (protocol 4's STACK_GLOBAL)
        body = pickle.PROTO + b"\x04" + pickle.SHORT_BINUNICODE + bytes([len(module)]) + module.encode()
        body += pickle.SHORT_BINUNICODE + bytes([len(name)]) + name.encode() + pickle.STACK_GLOBAL + pickle.STOP
        return _SpoolUnpickler(io.BytesIO(body)).load()

    p = np.arange(3.0)
    data = {"f": Fixation(0.0, 0.1, p, p, None, 3), "ns": types.SimpleNamespace(a={1, 2}), "s": Status.SUCCESS}
    back = _SpoolUnpickler(io.BytesIO(pickle.dumps(data, pickle.HIGHEST_PROTOCOL))).load()
    assert back["f"].n_samples == 3 and back["ns"].a == {1, 2} and back["s"] is Status.SUCCESS
    assert np.array_equal(back["f"].origin, p)
    for module, name in [
        ("os", "system"),
        ("builtins", "eval"),
        ("gazeteach.geometry", "circle_camera_poses"),  # a function of ours
        ("gazeteach.storage", "Session"),  # a class of ours that makes directories
    ]:
        with pytest.raises(pickle.UnpicklingError, match=f"names {module}.{name}"):
            load(module, name)
    (tmp_path / "imported_by_a_pickle.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(pickle.UnpicklingError, match="not a gazeteach spool"):
        load("imported_by_a_pickle", "Anything")
    assert not (tmp_path / "ran").exists() and "imported_by_a_pickle" not in sys.modules
