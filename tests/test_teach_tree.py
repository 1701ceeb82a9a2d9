"""Whole-tree tick tests against the simulation."""

import json
import os

import numpy as np
import pytest
from py_trees.common import Status

from app.backends import BackendUnavailable, make_backend
from app.session import build_session, finish_session, run_session
from behaviours import PHASES
from gazeteach.config import SessionConfig
from gazeteach.storage import complete_frames, load_depth_m, load_rgb, read_json

from conftest import scenario_from
from fakes import run_until

ONE_MUG = [{"object": "mug", "name": "mug"}]
# the quick scenario's unseen-instance mAP50 in lockstep (a run that depends on its seeds only): 0.188 with the
# learner beside the dialogue, 0.428 with Train in it (learn.mode sequential, one thread as the learner's), both
# repeating to the last digit. The two sessions record the second object from different views (its dialogue
# starts a tick or two earlier without Train in the way), and two epochs on ~100 frames are that sensitive to the
# frames (measured; bench teaching compares the modes over seeds). A detector that learned nothing scores about 0
QUICK_MAP50_FLOOR = 0.1


def result(h, k=0):
    return h.results()[k]


def test_tree_has_the_nine_phases():
    """Sequential: nine phases in the dialogue. Background (the default): the dialogue's eight, and
    the ninth is the learner's beside it."""
    from trees.teach import create_teach_tree

    cfg = SessionConfig()
    cfg.learn.mode = "sequential"
    names = [n.name for n in create_teach_tree(cfg).iterate()]
    assert all(names.count(p) == 1 for p in PHASES)
    names = [n.name for n in create_teach_tree(SessionConfig()).iterate()]
    assert all(names.count(p) == 1 for p in PHASES if p != "Train") and "Train" not in names
    assert names.count("Learn In Background") == 1 and names.count("Hand To Learner") == 1


@pytest.mark.slow
def test_quick_scenario_teaches_both_objects(tmp_path, world):
    """The default: the learner beside the dialogue. Its trainings land later than their modelled
    time here (learn.overhead_s 60 s), so the first one still runs while the second object is
    recorded; the models are the same as with any landing time (each training waits for the one
    before: learn.coalesce finish)."""
    out = str(tmp_path / "s")
    cfg = SessionConfig()
    cfg.tree.lockstep = True
    cfg.update({"learn": {"overhead_s": 60.0}})
    rep = run_session("sim", "quick", out, cfg, quiet=True)
    assert rep["final_status"] == "SUCCESS"
    assert [o["class"] for o in rep["objects"]] == ["mug", "ball"]
    dialogue = [p for p in PHASES if p != "Train"]
    for o in rep["objects"]:
        assert o["phases"] == {p: "SUCCESS" for p in dialogue} | {"Train": "BACKGROUND"}
        assert o["frames"] >= 10 and o["label_iou_mean"] > 0.6
    coco = read_json(os.path.join(out, "dataset", "coco.json"))
    assert {c["name"] for c in coco["categories"]} == {"mug", "ball"}
    assert len(coco["images"]) == sum(o["frames"] for o in rep["objects"])
    assert os.path.exists(os.path.join(out, rep["detector"]["model_path"]))
    det = rep["detector"]
    scene = {("mug", 0), ("ball", 1), ("box", 2)}  # every procedural object of the quick scenario
    assert {u["class"] for u in det["unseen_instances"]} == {"mug", "ball"}
    assert not scene & {(u["class"], u["instance"]) for u in det["unseen_instances"]}  # never a taught instance
    assert det["heldout_images"] == 2 * 2 * 4  # 2 classes x 2 unseen instances x 4 views
    assert det["mAP50"] > QUICK_MAP50_FLOOR
    # the person's errors are in the report: the quick scenario's ideal person, its one offset direction
    assert rep["person"]["offset_deg"] == 1.5 and rep["person"]["fixation_targets"] == "uniform"
    from sim.person import SimPerson
    from sim.scenario import load_scenario

    sc = load_scenario("quick")  # the direction is the person's own draw from the scenario's seed
    assert rep["person"] == SimPerson(world, sc.person, sc.teach, seed=sc.seed).draws
    # the second training warm-started from the first: it knows which objects that one had learned
    m2 = read_json(os.path.join(out, "model", "after_object_02", "metrics.json"))
    assert m2["objects"] == ["ball/ball00", "mug/mug00"] and m2["rehearsed"]["objects"] == ["mug/mug00"]
    assert m2["rehearsed"]["train_images"] == m2["train_images"]  # rehearsal_stride 1: every frame
    assert det["taught_objects_other_views"]["images"] == 8
    from gazeteach.storage import load_rgb

    sheet = load_rgb(os.path.join(out, rep["summary_png"]))  # the picture: 2 object rows, unseen views
    assert rep["summary_png"] == "summary.png" and sheet.shape[0] > 4 * 180 and sheet.shape[1] == 4 * 240
    t = rep["timing"]
    assert set(t) == {"setup_s", "tree_s", "phases_s", "share_of_tree", "report_s"}
    assert set(t["phases_s"]) == set(dialogue) | {"Await Training"} == set(t["share_of_tree"])
    assert all(t["share_of_tree"][k] == round(v / t["tree_s"], 3) for k, v in t["phases_s"].items())
    # the phases account for the tree's time: only Begin and Finish Object, One More Object? and the
    # ticks between run outside them (0.999 measured); nine shares rounded to 0.001 each
    assert 0.9 < sum(t["share_of_tree"].values()) <= 1.0 + 0.005
    lines = open(os.path.join(out, "status.jsonl")).read().splitlines()
    assert len(lines) == rep["ticks"] + 1  # layout line + one per tick
    # object 2 was recorded while object 1 trained: the learner RUNNING on after_object_01 during its Record
    ticks = [json.loads(x) for x in lines[1:]]
    beside = [
        d["tick"]
        for d in ticks
        if "Record" in d["fb"]
        and "1 success" in d["fb"].get("For Each Object", "")
        and d["fb"].get("Learn In Background", "").startswith("after_object_01")
    ]
    assert len(beside) > 10, "the first object's training did not run beside the second one's Record"
    log = rep["learner"]["trainings"]
    assert [(x["model_dir"], x["outcome"]) for x in log] == [
        ("model/after_object_01", "landed"),
        ("model/after_object_02", "landed"),
    ]
    assert log[1]["started_t"] >= log[0]["landed_t"]  # one training at a time
    assert rep["detector"]["model_path"] == "model/after_object_02/best.pt"
    # the prototype recogniser after each object, long before its training (the same objects)
    protos = rep["learner"]["prototypes"]
    assert [(p["after_object"], p["objects"]) for p in protos] == [
        (1, ["mug/mug00"]),
        (2, ["mug/mug00", "ball/ball00"]),
    ]
    assert protos[0]["landed_t"] < log[0]["landed_t"] and os.path.exists(os.path.join(out, protos[1]["path"]))
    for d in ("mug/mug00", "ball/ball00"):
        obj = os.path.join(out, "dataset", d)
        frames = complete_frames(obj)
        assert len(frames) == read_json(os.path.join(obj, "object.json"))["frames"]
        assert load_rgb(os.path.join(obj, "rgb", "0000.png")).shape == (240, 320, 3)
        assert load_depth_m(os.path.join(obj, "depth", "0000.png")).max() > 0.1


@pytest.mark.slow
def test_halting_during_record_stops_the_arm_and_leaves_no_half_frame(tmp_path):
    sc = scenario_from("quick", teach=ONE_MUG)
    h = build_session("sim", sc, str(tmp_path / "s"), SessionConfig())
    rec = h.leaf("Record")
    assert run_until(h, lambda h: rec.status == Status.RUNNING and rec.rec.index >= 4, 200)
    captured = rec.rec.index
    obj_dir = rec.rec.dir
    h.loop.halt()
    arm = h.backend.arm
    assert not arm.motion().running and arm.motion().cancelled
    q0 = arm.joint_positions()
    for _ in range(20):
        h.backend.step(0.1)
    assert np.allclose(arm.joint_positions(), q0, atol=1e-9)
    assert result(h)["phases"]["Record"] == "HALTED"
    frames = complete_frames(obj_dir)
    assert frames == list(range(captured))  # every captured frame, complete
    for i in frames:
        load_rgb(os.path.join(obj_dir, "rgb", f"{i:04d}.png"))
        load_depth_m(os.path.join(obj_dir, "depth", f"{i:04d}.png"))
    assert not [f for _, _, fs in os.walk(obj_dir) for f in fs if f.endswith(".tmp")]
    assert read_json(os.path.join(obj_dir, "object.json"))["status"] == "halted"
    finish_session(h, Status.INVALID, 0)


@pytest.mark.slow
def test_object_out_of_reach_fails_plan_arc_with_a_reason(tmp_path):
    # with no asking to move it (tree.move_retries 0; the move-closer branch: test_dialogue_tree)
    sc = scenario_from(
        "quick",
        objects=[{"name": "mug", "class": "mug", "instance": 0, "xy": [0.92, 0.0]}],
        distractors=[],
        teach=ONE_MUG,
    )
    cfg = SessionConfig()
    cfg.tree.move_retries = 0
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    run_until(h, lambda h: False, 120)
    r = result(h)
    assert r["phases"]["Plan Arc"] == "FAILURE" and r["phases"]["Record"] == "NOT_RUN"
    assert r["failure"]["reason"] in ("unreachable", "collision") and "%" in r["failure"]["message"]
    assert h.tree.root.status == Status.SUCCESS
    finish_session(h, Status.SUCCESS, 0)


@pytest.mark.slow
def test_calibration_that_never_comes_times_out(tmp_path):
    sc = scenario_from("quick", teach=ONE_MUG, person={"calibration_delay_s": 1e6})
    cfg = SessionConfig()
    cfg.tree.calibration_timeout_s = 2.0
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    run_until(h, lambda h: False, 30)
    r = result(h)
    assert r["phases"]["Await Calibration"] == "HALTED" and r["failure"]["reason"] == "calibration_timeout"
    assert "calibration" in r["failure"]["message"]
    finish_session(h, Status.SUCCESS, 0)


def _disk_with(monkeypatch, free_mb):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - free_mb * 10**6, free_mb * 10**6))


@pytest.mark.slow
def test_a_disk_too_full_is_refused_before_the_first_frame(tmp_path, monkeypatch):
    from gazeteach.storage import StorageError

    _disk_with(monkeypatch, 50)
    with pytest.raises(StorageError, match=r"50 MB free and teaching one object writes about 200 MB"):
        build_session("sim", "quick", str(tmp_path / "s"), SessionConfig())
    assert not os.path.exists(tmp_path / "s")  # nothing written


@pytest.mark.slow
def test_the_disk_check_does_not_read_the_scenarios_teaching_list(tmp_path, monkeypatch):
    """The free-space check knows what a robot knows: not how many objects the person will teach
    (the quick scenario's two objects are ground truth). Room for one object is enough to start;
    before the fix this session was refused for the scenario's 2 x 200 MB."""
    _disk_with(monkeypatch, 250)
    h = build_session("sim", "quick", str(tmp_path / "s"), SessionConfig())
    assert h.truth is not None and len(h.truth.scenario.teach) == 2
    finish_session(h, Status.INVALID, 0)


@pytest.mark.slow
def test_the_command_line_wins_over_the_scenarios_session_block(tmp_path):
    """docs/config.md: --set (and a config file) beat a scenario's session: block, which beats the
    defaults. The quick scenario sets train.epochs 2 and image_size 160; before the fix its block was
    applied after --set, so --set train.epochs=7 gave 2."""
    cfg = SessionConfig().set_from_strings(["train.epochs=7", "record.rate_hz=3"])
    h = build_session("sim", "quick", str(tmp_path / "s"), cfg)
    assert (h.cfg.train.epochs, h.cfg.record.rate_hz) == (7, 3.0)  # given on the command line
    assert (h.cfg.train.image_size, h.cfg.arc.waypoints) == (160, 18)  # the scenario's, under the defaults
    saved = read_json(os.path.join(str(tmp_path / "s"), "manifest.json"))["config"]
    assert saved["train"]["epochs"] == 7 and saved["train"]["image_size"] == 160
    finish_session(h, Status.INVALID, 0)


class _MoreTeacher:
    """The operator's console as a resumed session sees it: it has one more object to teach."""

    def __init__(self, inner):
        self.inner, self.asked = inner, 0

    def more_objects(self):
        self.asked += 1
        return True

    def __getattr__(self, name):
        return getattr(self.inner, name)


@pytest.mark.slow
def test_on_resume_the_teacher_of_the_session_decides_whether_to_go_on(tmp_path):
    """A resumed session asks whoever teaches now (here a console attached after build_session)
    whether there is one more object; the simulated person, whose teaching list is done, must not
    decide. Before the fix the answer was taken from the simulated person at build time, so the
    session ended at its first tick."""
    import json

    out = tmp_path / "s"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"state": "stopped (INVALID)", "config": {}}))
    done = [
        {"index": k, "phases": {p: "SUCCESS" for p in PHASES}, "outcome": "SUCCESS", "class": c}
        for k, c in enumerate(["mug", "ball"])  # both objects of the quick scenario's list
    ]
    (out / "progress.json").write_text(json.dumps({"index": 1, "results": done}))
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", "quick", str(out), cfg, resume=True)
    assert not h.truth.person.more_objects()  # the simulated person has nothing left
    console = _MoreTeacher(h.backend.teacher)
    h.wrap(teacher=console)
    for _ in range(30):  # asked once, at the start: the third object's dialogue goes on
        h.loop.tick_once()
    assert console.asked == 1 and h.tree.root.status == Status.RUNNING
    assert h.leaf("Begin Object").status == Status.SUCCESS and h.get("/teach/record")["index"] == 2
    finish_session(h, Status.INVALID, 0)


def test_ros_backend_without_rclpy_says_so():
    with pytest.raises(BackendUnavailable, match="rclpy"):
        make_backend("ros")
    with pytest.raises(BackendUnavailable, match="unknown backend"):
        make_backend("gazebo")


@pytest.mark.slow
def test_cli_bad_input_exits_cleanly(tmp_path, capsys):
    from app.cli import main

    assert main(["teach", "--scenario", "nope", "--out", str(tmp_path / "a")]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    assert main(["teach", "--set", "record.speed=3", "--out", str(tmp_path / "b")]) == 2
    assert "unknown setting record.speed" in capsys.readouterr().err
    assert main(["teach", "--backend", "ros", "--out", str(tmp_path / "c")]) == 2
    assert "rclpy" in capsys.readouterr().err
    assert main(["label", str(tmp_path)]) == 2


def test_the_blackboard_flag_picks_the_backend(tmp_path):
    import py_trees

    from app.backends import backend_from_blackboard

    py_trees.blackboard.Blackboard.clear()
    bb = py_trees.blackboard.Client(name="t")
    bb.register_key("/config/backend", access=py_trees.common.Access.WRITE)
    bb.register_key("/backend", access=py_trees.common.Access.READ)
    bb.set("/config/backend", "sim")
    b = backend_from_blackboard("quick")
    assert bb.get("/backend") is b and b.name == "sim"
    f = b.body_camera.capture()
    assert f.extras["gt_mask"].shape == (f.intrinsics.height, f.intrinsics.width)
    b.close()
    bb.set("/config/backend", "ros")
    with pytest.raises(BackendUnavailable, match="rclpy"):
        backend_from_blackboard()
