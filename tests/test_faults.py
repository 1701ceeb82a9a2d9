"""One test per injected fault (sim/faults.py): the supervisor keeps running, says what happened,
and keeps every complete frame. Killing the process is test_resume.py."""

import os

import pytest

from app.session import build_session, finish_session
from gazeteach.config import SessionConfig
from gazeteach.dataset import object_dirs
from gazeteach.storage import complete_frames, read_json, verify_frames
from sim.scenario import ScenarioError

from conftest import scenario_from
from fakes import run_until

ONE_MUG = [{"object": "mug", "name": "mug"}]


def run(tmp_path, faults=None, teach=ONE_MUG, cfg=None, max_sim_s=200, **changes):
    cfg = cfg or SessionConfig()
    cfg.tree.train = False
    sc = scenario_from("quick", teach=teach, **({"faults": faults} if faults else {}), **changes)
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    run_until(h, max_sim_s=max_sim_s)
    r = h.results()[0]
    told = [m for _, _, m in h.truth.person.messages]
    backend = h.backend
    rep = finish_session(h, h.tree.root.status, 0)
    # the tree ended within max_sim_s (a hang leaves it RUNNING) and the dialogue reached its end
    assert rep["final_status"] == "SUCCESS" and r.get("outcome") in ("SUCCESS", "FAILURE")
    for d in object_dirs(os.path.join(str(tmp_path / "s"), "dataset")):
        assert verify_frames(d)["corrupt"] == []
    return r, told, rep, backend


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """The one-mug session with no fault, once for the tests that compare against it."""
    tmp = tmp_path_factory.mktemp("clean")
    r, told, rep, backend = run(tmp)
    return tmp, r, told, rep


def frames(tmp_path):
    return sum(len(complete_frames(d)) for d in object_dirs(os.path.join(str(tmp_path / "s"), "dataset")))


@pytest.mark.slow
def test_nan_gaze_flagged_valid_is_not_trusted(tmp_path):
    r, told, rep, backend = run(tmp_path, {"gaze_nan_rate": 0.3})
    gaze = backend.gaze  # the faulty port: NaN directions flagged valid, as a bad driver sends them
    assert gaze.samples > 100 and 0.2 < gaze.nan_samples / gaze.samples < 0.4
    # the NaN samples are dropped, not averaged into fixations: the first gaze finds the object, and
    # its box is as good as a clean run's (quick scenario, mug: label IoU 0.8-0.9)
    assert r["outcome"] == "SUCCESS" and r["attempts"]["Track Gaze"] == 1 and r["attempts"]["Segment"] == 1
    assert rep["objects"][0]["label_iou_mean"] > 0.7


@pytest.mark.slow
def test_gaze_dropout_is_reported_and_re_gazed(tmp_path):
    cfg = SessionConfig()
    cfg.gaze.timeout_s, cfg.tree.gaze_attempts = 4.0, 2
    r, told, rep, _ = run(tmp_path, {"gaze_dropouts": [[0, 1000]]}, cfg=cfg)
    assert r["phases"]["Track Gaze"] == "FAILURE" and r["attempts"]["Track Gaze"] == 2
    assert sum("Please look at the object again" in m for m in told) == 1  # one re-gaze, then given up
    assert any(m.startswith("Track Gaze: no gaze samples arrived") for m in told)


@pytest.mark.slow
def test_stuck_calibration_is_noticed_while_gazing(tmp_path):
    cfg = SessionConfig()
    cfg.tree.gaze_attempts = 2
    cfg.tree.recalibration_timeout_s = 5.0
    r, told, rep, _ = run(tmp_path, {"calibration_stuck_after_s": 3.0}, cfg=cfg)
    # the guard notices it while gazing; the recalibration it asks for never comes
    assert any("stopped updating" in m and "please calibrate the headset again" in m for m in told)
    assert r["failure"]["reason"] == "calibration_timeout" and "did not come back within 5 s" in r["failure"]["message"]


@pytest.mark.slow
def test_lagging_calibration_within_its_age_works_and_beyond_it_times_out(tmp_path):
    r, _, _, _ = run(tmp_path / "a", {"calibration_lag_s": 0.5})
    assert r["outcome"] == "SUCCESS"
    cfg = SessionConfig()
    cfg.tree.calibration_timeout_s = 3.0
    r, told, _, _ = run(tmp_path / "b", {"calibration_lag_s": 5.0}, cfg=cfg)
    assert r["failure"]["reason"] == "calibration_timeout" and "no fresh headset calibration" in r["failure"]["message"]


def stamps(tmp_path):
    d = object_dirs(os.path.join(str(tmp_path / "s"), "dataset"))[0]
    return [read_json(os.path.join(d, "pose", f"{i:04d}.json"))["stamp"] for i in complete_frames(d)]


@pytest.mark.slow
def test_dropped_and_repeated_camera_frames(tmp_path, clean):
    clean_dir, r0, _, _ = clean
    r, _, _, backend = run(tmp_path / "faulty", {"camera_drop_rate": 0.3, "camera_delay_rate": 0.2})
    cam = backend.wrist_camera
    assert cam.drops > 5 and cam.repeats > 5  # both faults fired during the sweep
    assert r["outcome"] == "SUCCESS" and 0 < r["frames"] < r0["frames"]
    s = stamps(tmp_path / "faulty")
    assert len(s) == r["frames"] and len(set(s)) == len(s)  # a repeated frame is stored once, not twice
    assert s == sorted(s) and len(set(stamps(clean_dir))) == r0["frames"]


@pytest.mark.slow
def test_an_object_pushed_during_record_is_noticed_and_its_stale_labels_not_trained_on(tmp_path):
    import json

    r, told, rep, backend = run(tmp_path, {"push_during_record_m": 0.05, "seed": 3})
    assert backend.arm.pushed and r["phases"]["Label"] == "SUCCESS"  # the frames before the push are labelled
    assert any("seems to have moved during the recording" in m for m in told)
    root = os.path.join(str(tmp_path / "s"), "dataset")
    d = object_dirs(root)[0]
    moved = [
        i
        for i in complete_frames(d)
        if any(l.get("own") and l.get("moved") for l in read_json(os.path.join(d, "roi", f"{i:04d}.json"))["labels"])
    ]
    assert len(moved) > len(complete_frames(d)) // 2  # 2 s into the sweep: most frames after the push
    with open(os.path.join(root, "coco.json")) as fh:
        frames_in_coco = {im["frame"] for im in json.load(fh)["images"]}
    assert frames_in_coco and not frames_in_coco & set(moved)


@pytest.mark.slow
def test_a_still_object_is_never_called_moved(clean):
    tmp, r, told, rep = clean
    d = object_dirs(os.path.join(str(tmp / "s"), "dataset"))[0]
    assert not any("moved" in m for m in told)
    assert all(
        not l.get("moved")
        for i in complete_frames(d)
        for l in read_json(os.path.join(d, "roi", f"{i:04d}.json"))["labels"]
    )


@pytest.mark.slow
def test_ik_that_never_solves_fails_plan_arc_with_a_reason(tmp_path):
    cfg = SessionConfig()
    cfg.tree.move_timeout_s = 10.0
    r, told, _, _ = run(tmp_path, {"ik_fail_rate": 1.0}, cfg=cfg)
    assert r["phases"]["Plan Arc"] == "FAILURE" and r["reachable_fraction"] == 0.0
    # unreachable: the person is asked to move it closer (this one does not), then it is given up
    assert any("Please move it closer" in m and "%" in m for m in told)
    assert r["failure"]["reason"] == "move_timeout"


@pytest.mark.slow
def test_a_second_stop_or_no_retries_fails_record_and_keeps_the_frames(tmp_path):
    # motion 3 is the way back onto the sweep, 4 the rest of the sweep: it stops too
    r, told, _, _ = run(tmp_path / "twice", {"arm_stop_motions": [2, 4], "arm_stop_at": 0.5})
    assert r["phases"]["Record"] == "FAILURE" and r["failure"]["reason"] == "arm_stop"
    assert "protective stop" in r["failure"]["message"] and frames(tmp_path / "twice") >= 5
    cfg = SessionConfig()
    cfg.record.motion_retries = 0
    r, _, _, _ = run(tmp_path / "none", {"arm_stop_motions": [2], "arm_stop_at": 0.5}, cfg=cfg)
    assert r["phases"]["Record"] == "FAILURE" and "protective stop" in r["failure"]["message"]


@pytest.mark.slow
def test_a_stop_on_the_way_back_keeps_the_complete_recording(tmp_path, clean):
    r, told, _, backend = run(tmp_path, {"arm_stop_motions": [3], "arm_stop_at": 0.3})  # motion 3 = the retreat
    assert backend.arm.stops == 1 and any("on its way back" in m for m in told)
    assert r["outcome"] == "SUCCESS" and r["phases"]["Record"] == "SUCCESS" and r["attempts"]["Record"] == 1
    d = object_dirs(os.path.join(str(tmp_path / "s"), "dataset"))[0]
    meta = read_json(os.path.join(d, "object.json"))
    # every view of the sweep was taken before the stop: all of them kept, complete, and labelled,
    # as many as the clean run took (the same seeds: the same sweep)
    assert meta["status"] == "complete" and r["frames"] == clean[1]["frames"]
    assert complete_frames(d) == list(range(r["frames"])) == list(range(meta["frames"]))
    assert len(os.listdir(os.path.join(d, "roi"))) == r["frames"]


@pytest.mark.slow
def test_full_disk_stops_recording_keeps_frames_and_ends_the_session(tmp_path):
    r, told, rep, _ = run(tmp_path, {"disk_quota_mb": 1.0})
    assert r["phases"]["Record"] == "FAILURE" and r["failure"]["reason"] == "storage"
    assert "report_error" not in rep or "only printed" in rep["report_error"]
    assert "No space left on device" in r["failure"]["message"]
    assert frames(tmp_path) >= 1  # what was written before is complete


@pytest.mark.slow
def test_repeated_rejections_then_giving_up(tmp_path):
    cfg = SessionConfig()
    cfg.tree.gaze_attempts = 3
    r, told, _, _ = run(tmp_path, teach=[{"object": "mug", "name": "mug", "rejects": 10}], cfg=cfg)
    # the right box rejected is not shown again: the tries that follow show other boxes or none
    assert r["outcome"] == "FAILURE" and r["failure"]["reason"] in ("rejected", "all_rejected", "gaze_on_table")
    assert r["attempts"]["Segment"] == 3 and r["phases"]["Get Class"] == "NOT_RUN"


@pytest.mark.slow
def test_invalid_names_are_asked_again_then_given_up(tmp_path):
    r, told, _, _ = run(tmp_path / "a", teach=[{"object": "mug", "name": ["../../etc", "a" * 200, "mug"]}])
    assert (
        r["outcome"] == "SUCCESS"
        and read_json(os.path.join(str(tmp_path / "a" / "s"), "dataset", "mug", "mug00", "object.json"))["class"]
        == "mug"
    )
    from gazeteach.names import ClassNameError, validate_class_name

    whys = []
    for bad in ("../../etc", "a" * 200):
        with pytest.raises(ClassNameError) as e:
            validate_class_name(bad)
        whys.append(str(e.value))
    assert all(any(w in m for m in told) for w in whys)  # each bad name answered with why
    r, told, _, _ = run(tmp_path / "b", teach=[{"object": "mug", "name": ["", "../x", "a" * 200]}])
    assert r["outcome"] == "FAILURE" and r["failure"]["reason"] == "invalid_class_name"


def test_bad_fault_blocks_are_scenario_errors():
    with pytest.raises(ScenarioError, match="faults: unknown setting.*gremlins"):
        scenario_from("quick", faults={"gremlins": 1})
    with pytest.raises(ScenarioError, match=r"camera_drop_rate = 2: Input should be less than or equal to 1"):
        scenario_from("quick", faults={"camera_drop_rate": 2})
    with pytest.raises(ScenarioError, match="gaze_dropouts"):
        scenario_from("quick", faults={"gaze_dropouts": [[5, 1]]})


@pytest.mark.slow
def test_a_report_the_full_disk_cannot_take_is_printed_whole(tmp_path):
    """The command line prints the whole report on one line when it cannot write report.json, so
    nothing of it is lost (and bench faults reads it back)."""
    import json
    import subprocess
    import sys

    import yaml

    from app.cli import REPORT_LINE
    from bench.faults import _scenario_data

    path = tmp_path / "full.yaml"
    path.write_text(yaml.safe_dump(_scenario_data({"disk_quota_mb": 0.3, "seed": 1}, {"object": "mug"}, 3)))
    r = subprocess.run(
        [sys.executable, "-m", "app", "teach", "--scenario", str(path), "--out", str(tmp_path / "s"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "could not write" in r.stderr and not (tmp_path / "s" / "report.json").exists()
    line = next(x for x in r.stdout.splitlines() if x.startswith(REPORT_LINE))
    rep = json.loads(line[len(REPORT_LINE) :])
    assert "only printed" in rep["report_error"] and rep["objects"][0]["failure"]["reason"] == "storage"
