"""The IROS'23 dialogue (tree.dialogue iros23, segment.method gaze): "select", an observation
window with its countdown, the box of the gaze points, the class prompt opening by itself, then
arc, record, label; no Await Confirm."""

import os

import numpy as np
import pytest

from app.session import build_session, finish_session
from gazeteach.config import ConfigError, SessionConfig
from gazeteach.storage import read_json
from trees.runner import visits

from conftest import scenario_from

IROS23 = ["segment.method=gaze", "tree.dialogue=iros23", "label.method=ga-gbvs", "tree.train=false"]


def test_iros23_needs_the_gaze_box():
    from trees.teach import create_teach_tree

    with pytest.raises(ConfigError, match="set segment.method gaze"):
        create_teach_tree(SessionConfig().set_from_strings(["tree.dialogue=iros23"]))
    names = [n.name for n in create_teach_tree(SessionConfig().set_from_strings(IROS23)).iterate()]
    assert "Await Select" in names and "Gaze Box" in names
    assert not any(n.startswith("Await Confirm") for n in names)  # the seed's IROS'23 has no confirm step


@pytest.mark.slow
def test_iros23_tree_teaches_a_mug_by_gaze_alone(tmp_path):
    out = str(tmp_path / "s")
    cfg = SessionConfig().set_from_strings(IROS23 + ["tree.lockstep=true"])
    h = build_session("sim", scenario_from("quick", teach=[{"object": "mug", "name": "mug"}]), out, cfg)
    status = h.loop.run(max_sim_s=300)
    rep = finish_session(h, status, 0.0)
    (o,) = rep["objects"]
    assert o["outcome"] == "SUCCESS" and o["frames"] >= 10
    # GA-GBVS from the gaze box's points: 0.64 measured (median 0.87); a box from nowhere scores ~0
    assert o["label_iou_mean"] > 0.5
    meta = read_json(os.path.join(out, o["object_dir"], "object.json"))
    assert meta["source"] == "gaze" and len(meta["gaze_points"]) > 100  # every hit of the window, not fixations
    assert meta["wrist_registration"]["applied"] is False  # a gaze box has no surface to register

    path = visits(os.path.join(out, "status.jsonl"))
    order = [n for _, n, c in path if c == "S"]
    s = [order.index(k) for k in ("Await Select", "Track Gaze", "Gaze Box", "Ask Class Name", "Plan Arc")]
    assert s == sorted(s)
    # the class prompt opens by itself: in the tick the box is made or the next, nothing waits between
    boxed = next(t for t, n, c in path if n == "Gaze Box" and c == "S")
    asked = next(t for t, n, c in path if n == "Ask Class Name" and c == "S")
    assert 0 <= asked - boxed <= 1
    countdown = set()
    with open(os.path.join(out, "status.jsonl")) as fh:
        for line in fh:
            fb = read_line(line).get("fb", {}).get("Track Gaze", "")
            if fb.startswith("keep looking all over the object"):
                countdown.add(fb)
    assert len(countdown) >= 8  # 10 s counted down, second by second, as the person sees it
    # the person was asked for "select" and saw the observation's progress
    person = h.backend.capability("ground_truth").person
    assert any('say "select"' in m for _, level, m in person.messages if level == "prompt")
    assert any(phase == "Observe" and f >= 0.9 for _, phase, f in person.progress)
    # the gaze box was shown in AR once, around the mug, and never awaited (no confirm step ran)
    assert len(person.shown) == 1 and person.shown[0]["iou3d"] > 0.2
    lo, hi = (np.array(v) for v in person.shown[0]["aabb"])
    t_lo, t_hi = (np.array(v) for v in person.shown[0]["truth_aabb"])
    assert np.all(lo <= (t_lo + t_hi) / 2) and np.all((t_lo + t_hi) / 2 <= hi)
    assert not any(n.startswith("Await Confirm") for _, n, _ in path)


def read_line(line):
    import json

    try:
        return json.loads(line)
    except ValueError:
        return {}


@pytest.mark.slow
def test_a_person_who_never_says_select_is_asked_twice_and_the_object_given_up(tmp_path):
    out = str(tmp_path / "s")
    cfg = SessionConfig().set_from_strings(IROS23 + ["tree.lockstep=true", "tree.select_timeout_s=5"])
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug", "silent": True}])
    h = build_session("sim", sc, out, cfg)
    rep = finish_session(h, h.loop.run(max_sim_s=120), 0.0)
    (o,) = rep["objects"]
    assert o["outcome"] == "FAILURE" and o["failure"]["reason"] == "select_timeout"
    assert 'no "select" within 5 s, asked twice' in o["failure"]["message"]
    ran = {n for _, n, c in visits(os.path.join(out, "status.jsonl")) if c == "S"}
    assert "Ask To Select (again)" in ran and "Track Gaze" not in ran  # no observation without "select"


@pytest.mark.slow
def test_auto_segments_where_the_depth_returns_and_boxes_by_gaze_where_it_does_not(tmp_path):
    """segment.method auto picks per object: the mug, on which the D435 model returns depth, is
    segmented; the black gamepad, on which it returns none, gets the gaze box. The branch taken is
    a node of the tree (Depth Returns?), and the share it saw is in the object's record."""
    out = str(tmp_path / "s")
    objects = [
        {"name": "mug", "class": "mug", "instance": 0, "xy": [0.42, 0.16], "yaw": 0.4},
        {"name": "pad", "class": "gamepad", "instance": 0, "xy": [0.48, -0.12]},
    ]
    sc = scenario_from(
        "quick",
        objects=objects,
        world={"depth_model": "d435"},
        teach=[{"object": "mug", "name": "mug"}, {"object": "pad", "name": "gamepad"}],
    )
    auto = [s.replace("segment.method=gaze", "segment.method=auto") for s in IROS23]
    cfg = SessionConfig().set_from_strings(auto + ["tree.lockstep=true", "record.views=8"])
    h = build_session("sim", sc, out, cfg)
    status = h.loop.run(max_sim_s=600)
    rep = finish_session(h, status, 0.0)
    mug, pad = rep["objects"]
    assert mug["outcome"] == pad["outcome"] == "SUCCESS"
    sources = [read_json(os.path.join(out, o["object_dir"], "object.json"))["source"] for o in (mug, pad)]
    assert sources == ["cloud", "gaze"]
    assert [o["source"] for o in (mug, pad)] == sources  # the report says what boxed each
    assert mug["depth_returns"] >= 0.5 > pad["depth_returns"]
    watched = ("Depth Returns?", "Segment", "Gaze Box")
    ends = [(n, c) for _, n, c in visits(os.path.join(out, "status.jsonl")) if n in watched and c in ("S", "F")]
    assert ends == [("Depth Returns?", "S"), ("Segment", "S"), ("Depth Returns?", "F"), ("Gaze Box", "S")]
