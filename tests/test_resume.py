"""Killed mid-recording, resumed: every frame that was complete on disk is still there, byte for
byte and matching the checksum written with it; the session goes on from its last finished object."""

import glob
import hashlib
import json
import os
import subprocess
import sys
import time

import pytest

from gazeteach.storage import complete_frames, frame_digests, verify_frames

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_resume_refuses_what_it_cannot_resume(tmp_path, capsys):
    from app.cli import main

    assert main(["teach", "--resume", str(tmp_path)]) == 2
    assert "no manifest.json" in capsys.readouterr().err
    (tmp_path / "manifest.json").write_text(json.dumps({"state": "finished"}))
    assert main(["teach", "--resume", str(tmp_path)]) == 2
    assert "finished; nothing to resume" in capsys.readouterr().err
    assert main(["teach", "--scenario", "quick"]) == 2
    assert "--out DIR is required" in capsys.readouterr().err


def _written(path: str) -> tuple:
    """Which write of a file this is: a checkpoint is replaced whole (atomic_write_bytes), so a new
    inode and time; its bytes alone cannot tell, since a training made again is the same to the bit."""
    st = os.stat(path)
    with open(path, "rb") as fh:
        return st.st_ino, st.st_mtime_ns, hashlib.sha256(fh.read()).hexdigest()


def _one_mug(tmp_path, **session):
    """The quick scenario with its mug alone and a 4-epoch, 96 px training (a scenario file)."""
    import yaml

    with open(os.path.join(REPO, "sim", "scenarios", "quick.yaml")) as fh:
        data = yaml.safe_load(fh)
    data["teach"] = [{"object": "mug", "name": "mug"}]
    data["session"]["train"] = {"epochs": 4, "image_size": 96, "weights": ""}
    # 24 frames (54 by the sweep's rate): what these sessions assert is where training resumes, not what it learns
    data["session"]["record"] = {**data["session"].get("record", {}), "views": 24}
    data["session"].update(session)
    sc = tmp_path / "one.yaml"
    sc.write_text(yaml.safe_dump(data))
    return sc


@pytest.mark.slow
def test_kill_during_background_training_then_resume_goes_on_from_its_last_epoch(tmp_path):
    """learn.mode background: the session is killed while the learner process trains (once epoch 2's
    checkpoint is on disk); the orphaned learner stops at its next step, and the resumed session's
    learner goes on from epoch 2: epoch 1 is not trained again, the model is the one of 4 epochs."""
    out = str(tmp_path / "s")
    sc = _one_mug(tmp_path)
    model = os.path.join(out, "model", "after_object_01")
    _killed(_KILL_WHEN_FILE, os.path.join(model, "epoch_002.pt"), "--scenario", str(sc), "--out", out, NO_3D)
    assert os.path.exists(os.path.join(model, "epoch_002.pt"))
    assert not os.path.exists(os.path.join(model, "result.json"))
    first = _written(os.path.join(model, "epoch_001.pt"))

    from app.cli import main

    assert main(["teach", "--resume", out, "--quiet", NO_3D]) == 0
    assert _written(os.path.join(model, "epoch_001.pt")) == first  # epoch 1 was not trained again
    with open(os.path.join(model, "metrics.json")) as fh:
        assert [h["epoch"] for h in json.load(fh)["history"]] == [1, 2, 3, 4]
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    assert [(o["class"], o["outcome"]) for o in rep["objects"]] == [("mug", "SUCCESS")]
    assert rep["detector"]["model_path"] == "model/after_object_01/best.pt"
    assert [(t["model_dir"], t["outcome"]) for t in rep["learner"]["trainings"]] == [
        ("model/after_object_01", "landed")
    ]


# Run `gazeteach teach ARGS` and SIGKILL the process itself (the supervisor, not its learner) at the
# first tick or lockstep wait at which the file PATH exists
_KILL_WHEN_FILE = """
import os, signal, sys
from trees.runner import TickLoop

path, args = sys.argv[1], sys.argv[2:]
init = TickLoop.__init__

def __init__(self, *a, **k):
    init(self, *a, **k)
    hooks = (self.on_tick, self.on_wait)

    def check(loop, inner):
        if inner is not None:
            inner(loop)
        if os.path.exists(path):
            os.kill(os.getpid(), signal.SIGKILL)

    self.on_tick = lambda loop: check(loop, hooks[0])
    self.on_wait = lambda loop: check(loop, hooks[1])

TickLoop.__init__ = __init__
from app.cli import main
sys.exit(main(["teach", *args]))
"""


# Run `gazeteach teach ARGS` and SIGKILL the process itself right after it wrote a file named NAME
# (the detector's checkpoints are written through gazeteach.storage.atomic_write_bytes)
_KILL_AFTER_WRITE = """
import os, signal, sys
import gazeteach.detector.train as detector  # where the training loop writes its checkpoints

name, args = sys.argv[1], sys.argv[2:]
write = detector.atomic_write_bytes

def atomic_write_bytes(path, data):
    write(path, data)
    if os.path.basename(path) == name:
        os.kill(os.getpid(), signal.SIGKILL)

detector.atomic_write_bytes = atomic_write_bytes
from app.cli import main
sys.exit(main(["teach", *args]))
"""


# Run `gazeteach teach ARGS` and SIGKILL the process itself at the tick in which the second object's
# PHASE leaf starts. A poll from outside misses phases that last a few ticks: a lockstep tick of a
# world at rest takes under a millisecond (tests/test_world_rest.py), so Await Confirm passes in ~5 ms.
_KILL_IN_PHASE = """
import os, signal, sys
import py_trees
from py_trees.common import Status
from gazeteach.storage import complete_frames
from trees.runner import TickLoop

phase, frames, args = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
init = TickLoop.__init__

def __init__(self, *a, **k):
    init(self, *a, **k)
    leaf = next(n for n in self.tree.root.iterate() if n.name == phase)
    inner = self.on_tick

    def on_tick(loop):
        if inner is not None:
            inner(loop)
        results = py_trees.blackboard.Blackboard.storage.get("/session/results") or []
        if len(results) == 1 and leaf.status == Status.RUNNING:
            rec = getattr(leaf, "rec", None)  # Record: kill once its recording has `frames` complete frames
            if frames == 0 or (rec is not None and rec.dir and len(complete_frames(rec.dir)) >= frames):
                os.kill(os.getpid(), signal.SIGKILL)  # before the world steps: mid-phase, as a crash would

    self.on_tick = on_tick

TickLoop.__init__ = __init__
from app.cli import main
sys.exit(main(["teach", *args]))
"""


def _killed(script: str, *argv, timeout_s: float = 400) -> None:
    """Run one of the kill scripts above (python -c SCRIPT ARGV), quietly; it must die by SIGKILL."""
    proc = subprocess.run(
        [sys.executable, "-c", script, *argv, "--quiet"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=timeout_s,
    )
    assert proc.returncode == -9, f"the session was not killed where asked (exit status {proc.returncode}): {argv}"


def _kill_in_phase(args, phase, frames=0, timeout_s=300):
    _killed(_KILL_IN_PHASE, phase, str(frames), *args, timeout_s=timeout_s)


def _recordings_made(session_dir: str, timeout_s: float = 300.0) -> None:
    """Wait for the killed session's 3D recorder, which outlives it, to make its file and remove
    its spool (at nice 19 on two busy cores it had not started seconds after the session did)."""
    from app.scene3d import SPOOL

    t_end = time.monotonic() + timeout_s
    while glob.glob(os.path.join(session_dir, "*" + SPOOL)):
        assert time.monotonic() < t_end, f"the 3D recorder of the session killed in {session_dir} did not end"
        time.sleep(0.2)


# the detector at 128 px (the quick scenario's 160 px costs these sessions 1.6 times the training, the
# default 240 px four times) on 30 frames an object: what they assert of the model is where it started
# and that it learned
SMALL = ["--set", "train.image_size=128", "--set", "record.views=30"]  # 30 frames an object (54 by the sweep's rate)
# Killed before the cut object has a recording, a resumed session teaches that object again from
# Track Gaze whichever of these phases it was in: what they test is where the dialogue restarts, not
# training, so their sessions do not train (a trained session costs about three times as much). From
# Record on, the cut object has files on disk and a trained first object to warm-start from.
LOCATE = ["Track Gaze", "Segment", "Await Confirm", "Get Class", "Plan Arc"]
# The 3D recording (a process of its own, 1.4-1.7 s of CPU a session) is kept where a test reads it
# back: in first_taught and the Record case (each session killed or resumed writes its own file)
NO_3D = "--no-3d"


@pytest.fixture(scope="module")
def first_taught(tmp_path_factory):
    """The quick scenario killed as its second object's Track Gaze starts: the first object taught
    (trained or not), nothing of the second on disk yet. Made once per train setting; every case
    copies it (a session directory resumes wherever it is) and goes on from there."""
    made = {}

    def get(train: bool) -> str:
        if train not in made:
            out = str(tmp_path_factory.mktemp("trained" if train else "untrained") / "s")
            # Train in the dialogue (learn.mode sequential), so that a kill can land in it; a kill while the
            # learner trains beside the dialogue: test_kill_during_background_training_...
            flags = ["--set", "learn.mode=sequential"] if train else ["--set", "tree.train=false"]
            _kill_in_phase(["--scenario", "quick", "--out", out, *SMALL, *flags], "Track Gaze")
            _recordings_made(out)  # copied by each case: whole
            made[train] = out
        return made[train]

    return get


@pytest.mark.slow
@pytest.mark.xdist_group("resume")  # one worker builds first_taught once for every case
@pytest.mark.parametrize("phase", [*LOCATE, "Record", "Label", "Train"])
def test_killed_in_any_phase_the_resumed_session_ends_as_an_uninterrupted_one(tmp_path, first_taught, phase):
    """SIGKILL while the quick scenario's second object is in ``phase``, then --resume: the same
    objects taught under the same names as the scenario asks, every phase done, and (in the trained
    sessions) the last model warm-started from the first object's with the warm-start budget and a
    detector that learned (before the warm-start fix: a fresh training of train.epochs,
    warm_start_from null)."""
    import shutil

    import yaml

    from app.cli import main
    from gazeteach.config import TrainConfig

    train = phase not in LOCATE
    out = str(tmp_path / "s")
    model = os.path.join(out, "model", "after_object_02")
    shutil.copytree(first_taught(train), out)  # killed at the second object's Track Gaze already
    view = [] if phase == "Record" else [NO_3D]
    if phase == "Record":  # once the cut recording has 5 complete frames on disk
        _kill_in_phase(["--resume", out], phase, frames=5)
    elif phase == "Train":  # right after epoch 2's checkpoint is on disk: mid-training, at the same point every run
        _killed(_KILL_AFTER_WRITE, "epoch_002.pt", "--resume", out, *view)
        assert os.path.exists(os.path.join(model, "epoch_002.pt"))
        assert not os.path.exists(os.path.join(model, "epoch_003.pt"))
        first_epoch = _written(os.path.join(model, "epoch_001.pt"))
    elif phase != "Track Gaze":
        _kill_in_phase(["--resume", out, *view], phase)
    with open(os.path.join(out, "progress.json")) as fh:
        cut = json.load(fh)["results"]
    assert len(cut) == 2 and cut[1]["phases"][phase] == "NOT_RUN"  # killed in the second object's phase
    before = frame_digests(out)
    for d in glob.glob(os.path.join(out, "dataset", "*", "*")):
        assert verify_frames(d)["corrupt"] == []  # the kill left no half-written frame counted as complete
    assert main(["teach", "--resume", out, "--quiet", *view]) == 0
    after = frame_digests(out)
    assert all(after.get(k) == v for k, v in before.items())  # no frame on disk lost or changed
    for d in glob.glob(os.path.join(out, "dataset", "*", "*")):
        v = verify_frames(d)
        assert v["corrupt"] == [] and v["complete"] == complete_frames(d)
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    with open(os.path.join(REPO, "sim", "scenarios", "quick.yaml")) as fh:
        asked = [t["name"] for t in yaml.safe_load(fh)["teach"]]
    assert [(o["class"], o["outcome"]) for o in rep["objects"]] == [(n, "SUCCESS") for n in asked]
    done = {"SUCCESS"} if train else {"SUCCESS", "NOT_RUN"}
    for o in rep["objects"]:
        assert set(o["phases"].values()) == done and o["frames"] > 0, o
        assert (o["phases"]["Train"] == "SUCCESS") == train, o
    # cut in Record or Label, the ball's recording stays on disk and the ball is taught again beside it;
    # cut in Train, its training goes on from the recording it had
    again = phase in ("Record", "Label")
    assert rep["objects"][1]["object_dir"] == ("dataset/ball/ball01" if again else "dataset/ball/ball00")
    if again:  # the cut one is marked so and never trained on (cut in Label: part of its frames labelled)
        with open(os.path.join(out, "dataset", "coco.json")) as fh:
            assert not any("ball00" in im["file_name"] for im in json.load(fh)["images"])
        with open(os.path.join(out, "dataset", "ball", "ball00", "object.json")) as fh:
            cut = json.load(fh)
        assert cut["status"] == "interrupted" and cut["frames"] >= 5
    with open(os.path.join(out, "manifest.json")) as fh:
        m = json.load(fh)
    assert m["state"] == "finished" and m["resumed"][-1]["objects_done"] == (2 if phase == "Train" else 1)
    if phase == "Record":  # each session wrote its own recording, the two killed up to their last events
        from app.scene3d import read_entities

        _recordings_made(out)  # the cut session's recorder may still be at it
        assert rep["scene3d"]["path"] == "scene.2.rrd" and rep["scene3d"]["errors"] == []
        first, cut, last = (read_entities(os.path.join(out, n)) for n in ("scene.rrd", "scene.1.rrd", "scene.2.rrd"))
        assert "/world/wrist_camera/label" in first  # the mug's labels, before the kill at the ball's Track Gaze
        assert {"/world/object/box", "/world/arc/kept"} <= set(cut)  # the ball's box and ring, before Record's kill
        assert {"/world/object/box", "/world/wrist_camera/label"} <= set(last)  # the ball taught again
    if not train:
        assert rep["detector"] is None
        return
    if phase == "Train":
        assert _written(os.path.join(model, "epoch_001.pt")) == first_epoch  # epoch 1 was not trained again
    with open(os.path.join(model, "metrics.json")) as fh:
        m = json.load(fh)
    assert m["warm_start_from"] == os.path.join(out, "model", "after_object_01", "best.pt")
    assert len(m["history"]) == TrainConfig().warm_epochs
    # a resumed session re-teaches the cut object, so its frames differ from an uninterrupted run's;
    # between runs of the quick scenario mAP50 spread from 0.2 to 0.55 (measured), and one that
    # learned nothing scores about 0 (what a resume that trained afresh for 2 epochs ended at);
    # bench faults compares resumed and uninterrupted sessions' mAP50
    assert rep["detector"]["mAP50"] > 0.1, rep["detector"]["mAP50"]
