"""Whole-tree tick tests in the simulation, one per branch of the teaching dialogue. Each asserts
the path through the tree (the nodes entered, in order, from status.jsonl) and the outcome."""

import os

import numpy as np
import pytest
from py_trees.common import Status

from app.session import build_session, finish_session
from gazeteach.config import SessionConfig
from gazeteach.geometry import aabb_iou
from gazeteach.storage import complete_frames, read_json
from trees.runner import visits

from conftest import scenario_from

ONE_MUG = [{"object": "mug", "name": "mug"}]


def run(tmp_path, teach=ONE_MUG, cfg=None, max_sim_s=400.0, patch=None, **changes):
    """A whole session of the quick scenario without training; returns (handle, report, path)."""
    session = {"tree": {"train": False}, **changes.pop("session", {})}
    sc = scenario_from("quick", teach=teach, session=session, **changes)
    h = build_session("sim", sc, str(tmp_path / "s"), cfg or SessionConfig())
    if patch:
        patch(h)
    final = h.loop.run(max_sim_s=max_sim_s)
    rep = finish_session(h, final, 0)
    return h, rep, visits(h.store.path("status.jsonl"))


def entered(path, name, letter=None):
    """How often ``name`` was entered (with ``letter``: ended that way)."""
    return sum(1 for _, n, c in path if n == name and (letter is None or c == letter))


def order(path, names):
    """The path restricted to ``names``: (node, letter) in order."""
    return [(n, c) for _, n, c in path if n in names]


def said(h):
    return " | ".join(m for _, _, m in h.truth.person.messages)


@pytest.mark.slow
def test_reject_twice_then_confirm_shows_three_different_boxes(tmp_path):
    # the person's eyes wander: most fixations land on the ball and the box, so without excluding
    # rejected boxes the ball's box comes back every time (measured: 5 times, then given up)
    h, rep, path = run(tmp_path, teach=[{"object": "mug", "name": "mug", "glances": {"ball": 0.6, "box": 0.25}}])
    shown = h.truth.person.shown
    assert [s["answer"] for s in shown] == [False, False, True]
    boxes = [(np.array(s["aabb"][0]), np.array(s["aabb"][1])) for s in shown]
    for i in range(3):
        for j in range(i + 1, 3):
            assert aabb_iou(*boxes[i], *boxes[j]) < 0.5  # never the same box twice
    assert order(path, {"Box Confirmed?", "Look Again"}) == [
        ("Box Confirmed?", "F"),
        ("Look Again", "S"),
        ("Box Confirmed?", "F"),
        ("Look Again", "S"),
        ("Box Confirmed?", "S"),
    ]
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["class"] == "mug" and o["attempts"]["Segment"] == 3
    assert said(h).count("Please look at the object again") == 2


def _drop_calibration(h, lost_s, after_s=1.0):
    """The calibration disappears ``after_s`` into the first gaze, for ``lost_s`` seconds."""
    cal, tg = h.backend.calibration, h.leaf("Track Gaze")
    real, lost = cal.headset_to_base, {"from": None}

    def flaky():
        now = h.backend.clock.now()
        if lost["from"] is None and tg.status == Status.RUNNING and tg.elapsed() > after_s:
            lost["from"] = now
        if lost["from"] is not None and now < lost["from"] + lost_s:
            return None
        return real()

    cal.headset_to_base = flaky


@pytest.mark.slow
def test_calibration_lost_mid_gaze_then_restored_uses_no_attempt(tmp_path):
    h, rep, path = run(tmp_path, patch=lambda h: _drop_calibration(h, lost_s=4.0))
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["class"] == "mug"
    assert order(path, {"Calibration Fresh?", "Recalibrate", "Look Again", "Track Gaze"})[:5] == [
        ("Calibration Fresh?", "S"),
        ("Track Gaze", "R"),
        ("Calibration Fresh?", "F"),
        ("Recalibrate", "R"),
        ("Recalibrate", "S"),
    ]
    assert entered(path, "Look Again") == 0  # not counted as a rejection
    assert h.leaf("Until Confirmed").recoveries == 0 and h.leaf("Keep Calibrated").recoveries == 1
    assert "calibration was lost: please calibrate the headset again" in said(h)


@pytest.mark.slow
def test_calibration_never_restored_gives_the_object_up_with_a_message(tmp_path):
    cfg = SessionConfig()
    cfg.tree.recalibration_timeout_s = 5.0
    h, rep, path = run(tmp_path, cfg=cfg, patch=lambda h: _drop_calibration(h, lost_s=1e9))
    o = rep["objects"][0]
    assert rep["final_status"] == "SUCCESS" and o["outcome"] == "FAILURE"
    assert o["failure"]["reason"] == "calibration_timeout" and "within 5 s" in o["failure"]["message"]
    assert order(path, {"Recalibration Timeout", "Give Up Object"}) == [
        ("Recalibration Timeout", "R"),
        ("Recalibration Timeout", "F"),
        ("Give Up Object", "S"),
    ]
    assert o["phases"]["Get Class"] == "NOT_RUN"
    assert "did not come back within 5 s" in said(h)


@pytest.mark.slow
def test_unreachable_then_moved_is_taught_with_the_same_class_name(tmp_path):
    h, rep, path = run(
        tmp_path,
        teach=[{"object": "mug", "name": "cup", "move_to": [0.45, 0.1]}],
        objects=[{"name": "mug", "class": "mug", "instance": 0, "xy": [0.92, 0.0]}],
        distractors=[],
    )
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["class"] == "cup" and o["frames"] > 0
    # Plan Arc's worker may end within the tick it starts in (the loop waits up to a tick for it),
    # so only how it ended is compared
    steps = [
        v for v in order(path, {"Plan Arc", "Move It Closer", "Name Known?", "Get Class"}) if v != ("Plan Arc", "R")
    ]
    assert steps == [
        ("Name Known?", "F"),
        ("Get Class", "R"),
        ("Get Class", "S"),
        ("Plan Arc", "F"),
        ("Move It Closer", "R"),
        ("Move It Closer", "S"),
        ("Name Known?", "S"),
        ("Plan Arc", "S"),
    ]
    assert o["attempts"]["Get Class"] == 1  # asked once: the name is kept
    assert "Please move it closer to me" in said(h)
    assert read_json(os.path.join(h.store.root, o["object_dir"], "object.json"))["class"] == "cup"


@pytest.mark.slow
def test_unreachable_and_never_moved_times_out(tmp_path):
    cfg = SessionConfig()
    cfg.tree.move_timeout_s = 5.0
    h, rep, path = run(
        tmp_path, cfg=cfg, objects=[{"name": "mug", "class": "mug", "instance": 0, "xy": [0.92, 0.0]}], distractors=[]
    )
    o = rep["objects"][0]
    assert o["outcome"] == "FAILURE" and o["failure"]["reason"] == "move_timeout"
    assert entered(path, "Move Timeout", "F") == 1 and entered(path, "Give Up Object", "S") == 1


@pytest.mark.slow
def test_two_invalid_names_then_a_valid_one(tmp_path):
    h, rep, path = run(tmp_path, teach=[{"object": "mug", "name": ["", "a/b", "mug"]}])
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["class"] == "mug"
    assert order(path, {"Validate Name", "Explain Name"}) == [
        ("Validate Name", "F"),
        ("Explain Name", "S"),
        ("Validate Name", "F"),
        ("Explain Name", "S"),
        ("Validate Name", "S"),
    ]
    assert "empty" in said(h) and "path separator" in said(h)
    assert not os.path.exists(os.path.join(h.store.dataset, "a"))


@pytest.mark.slow
def test_silence_at_the_box_asks_again_then_gives_up(tmp_path):
    cfg = SessionConfig()
    cfg.tree.confirm_timeout_s = 5.0
    h, rep, path = run(tmp_path, teach=[{"object": "mug", "silent": True}], cfg=cfg)
    o = rep["objects"][0]
    assert rep["final_status"] == "SUCCESS" and o["outcome"] == "FAILURE"
    assert o["failure"]["reason"] == "confirm_timeout" and o["phases"]["Get Class"] == "NOT_RUN"
    assert order(
        path, {"Await Confirm Timeout", "Show Box Again", "Await Confirm (again) Timeout", "Give Up Object"}
    ) == [
        ("Await Confirm Timeout", "R"),
        ("Await Confirm Timeout", "F"),
        ("Show Box Again", "S"),
        ("Await Confirm (again) Timeout", "R"),
        ("Await Confirm (again) Timeout", "F"),
        ("Give Up Object", "S"),
    ]
    assert len(h.truth.person.shown) == 2  # the box, then the same box asked again
    assert "I did not get an answer" in said(h) and "asked twice" in said(h)


@pytest.mark.slow
def test_silence_at_the_name_asks_again_then_gives_up(tmp_path):
    cfg = SessionConfig()
    cfg.tree.class_name_timeout_s = 5.0
    h, rep, path = run(tmp_path, teach=[{"object": "mug", "name": []}], cfg=cfg)
    o = rep["objects"][0]
    assert o["outcome"] == "FAILURE" and o["failure"]["reason"] == "class_name_timeout"
    assert entered(path, "Ask Class Name (again)", "S") == 1 and entered(path, "Get Class (again) Timeout", "F") == 1


@pytest.mark.slow
def test_an_arm_stop_during_record_is_resumed_by_the_tree(tmp_path):
    h, rep, path = run(tmp_path, faults={"arm_stop_motions": [2], "arm_stop_at": 0.5})
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS"
    assert order(path, {"Record", "Resume Sweep"}) == [
        ("Record", "R"),
        ("Record", "F"),
        ("Resume Sweep", "S"),
        ("Record", "R"),
        ("Record", "S"),
    ]
    d = os.path.join(h.store.root, o["object_dir"])
    meta = read_json(os.path.join(d, "object.json"))
    assert meta["status"] == "complete" and meta["resumed"] == 1
    assert complete_frames(d) == list(range(meta["frames"])) and meta["frames"] == o["frames"]
    assert len(os.listdir(os.path.dirname(d))) == 1  # one object directory: the sweep went on
    assert h.backend.arm.stops == 1 and "I will go on from where the arm stopped" in said(h)
    assert "resuming the recording from frame" in said(h)


@pytest.mark.slow
def test_training_out_of_memory_keeps_the_object_and_the_next_one_trains(tmp_path, monkeypatch):
    import behaviours.train as T

    calls = []
    real = T.train_after_object

    def flaky(job, store, cfg, index, *a, **k):
        calls.append(index)
        if index == 0:
            raise MemoryError("CUDA out of memory (simulated)")
        return real(job, store, cfg, index, *a, **k)

    monkeypatch.setattr(T, "train_after_object", flaky)
    h, rep, path = run(
        tmp_path,
        teach=[{"object": "mug", "name": "mug"}, {"object": "ball", "name": "ball"}],
        session={
            "tree": {"train": True},
            "train": {"epochs": 1, "image_size": 128},
            "learn": {"mode": "sequential"},
            "record": {"views": 24},  # (54 by the sweep's rate) the training's failure is what is tested
        },
    )
    a, b = rep["objects"]
    assert a["outcome"] == "SUCCESS" and a["failure"] is None  # taught: recorded and labelled
    assert a["train_failure"]["reason"] == "train_out_of_memory" and a["phases"]["Train"] == "FAILURE"
    assert b["outcome"] == "SUCCESS" and b["phases"]["Train"] == "SUCCESS" and calls == [0, 1]
    assert {u["class"] for u in rep["detector"]["unseen_instances"]} == {"mug", "ball"}  # trained on both
    # a job is read from the tick after it started, so even the instant failure is seen running first
    assert order(path, {"Train", "Defer Training"}) == [
        ("Train", "R"),
        ("Train", "F"),
        ("Defer Training", "S"),
        ("Train", "R"),
        ("Train", "S"),
    ]
    assert "I will train again after the next object" in said(h)


def test_the_tree_has_the_dialogues_branches_as_nodes():
    from trees.teach import create_teach_tree

    names = [n.name for n in create_teach_tree(SessionConfig()).iterate()]
    for branch in (
        "Calibration Fresh?",
        "Recalibrate",
        "Look Again",
        "Answer or Ask Again",
        "Until Valid Name",
        "Explain Name",
        "Move It Closer",
        "Resume Sweep",
        "Hand Over or Defer",
        "Learn In Background",
        "Await Training",
        "Give Up Object",
        "One More Object?",
    ):
        assert names.count(branch) == 1, branch
    root = create_teach_tree(SessionConfig())
    assert type(root).__name__ == "Parallel" and [c.name for c in root.children] == [
        "Dialogue",
        "Learn In Background",
        "Learn Prototypes",
    ]
    cfg = SessionConfig()
    cfg.learn.mode = "sequential"  # the person waits for Train in the dialogue (HRI'23's order)
    names = [n.name for n in create_teach_tree(cfg).iterate()]
    assert names.count("Train or Defer") == 1 and "Learn In Background" not in names
    for mode in ("background", "sequential"):
        cfg = SessionConfig()
        cfg.tree.train, cfg.learn.mode = False, mode
        names = [n.name for n in create_teach_tree(cfg).iterate()]
        assert not {"Train", "Learn In Background", "Hand To Learner", "Await Training"} & set(names)


@pytest.mark.parametrize(
    "item, why",
    [
        ({"object": "mug", "glances": {"nope": 0.3}}, "not another object"),
        ({"object": "mug", "glances": {"ball": 0.8, "box": 0.5}}, "at most 1"),
        ({"object": "mug", "move_to": [0.4]}, r"move_to\.1 is missing \(m, base_link"),
        ({"object": "mug", "move_to": [3.0, 0.0]}, "not on the table"),
    ],
)
def test_bad_person_items_are_refused(item, why):
    from sim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=why):
        scenario_from("quick", teach=[item])
