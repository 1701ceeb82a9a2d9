"""Learning beside the dialogue (behaviours/learn.py): requests coalesced and never two trainings
at once, lockstep landings on the simulated clock, and a learner killed mid-training that never
stops the dialogue."""

import os
import signal
import threading
import time

import pytest
from py_trees.common import Status
from test_learner import TINY, tiny_dataset

from app.session import build_session, finish_session
from behaviours.learn import LearnInBackground, model_dir
from gazeteach.config import SessionConfig, TrainConfig
from gazeteach.learner import RESULT, write_request
from gazeteach.storage import Session, atomic_write_json, read_json

from conftest import scenario_from
from fakes import FakeBackend, leaf_blackboard, tick


class FakeLearner:
    """Stands in for the learner process: a training ends when the test says; training a second
    directory while one runs is an error, as is training one directory twice at once."""

    instances: list = []

    def __init__(self, threads=1, pretraining=None):
        self.running, self.trained, self.stopped = None, [], []
        self._answer, self._lock = None, threading.Lock()
        self.pid = 4242
        FakeLearner.instances.append(self)

    def train(self, d):
        with self._lock:
            assert self.running is None, f"{d} started while {self.running} trains"
            self.running, self._answer = d, None
            self.trained.append(os.path.basename(d))

    def finish(self):
        with self._lock:
            d = self.running
            atomic_write_json(
                os.path.join(d, RESULT),
                {"model_path": os.path.join(d, "best.pt"), "val": {"AP50": 0.5}, "best_epoch": 1, "categories": []},
            )
            self._answer = ("done", "")

    def stop(self):
        with self._lock:
            if self.running is not None and self._answer is None:
                self.stopped.append(os.path.basename(self.running))
                self._answer = ("cancelled", "")

    def poll(self, timeout=0.0):
        t_end = time.monotonic() + timeout
        while True:
            with self._lock:
                if self._answer is not None:
                    a, self._answer, self.running = self._answer, None, None
                    return a
            if time.monotonic() >= t_end:
                return None
            time.sleep(0.01)

    def progress(self):
        return {"status": "training"}

    def close(self):
        pass


@pytest.fixture
def learn(tmp_path, monkeypatch):
    """A Learn In Background leaf on a fake backend, with the FakeLearner, and a session whose
    dataset has labels; ``request(k)`` hands object k over as Hand To Learner does."""
    import behaviours.learn as L

    FakeLearner.instances = []
    monkeypatch.setattr(L, "Learner", FakeLearner)
    store = Session(str(tmp_path / "s"))
    tiny_dataset(store.dataset)

    def make(coalesce="finish", lockstep=False):
        cfg = SessionConfig()
        cfg.train = TrainConfig(**{**TINY.__dict__})
        cfg.learn.coalesce, cfg.tree.lockstep = coalesce, lockstep
        bb = leaf_blackboard(FakeBackend(), cfg, session__store=store, learner__requests=[])
        leaf = LearnInBackground("Learn In Background")

        def request(k):
            write_request(model_dir(store, k), store.dataset, cfg.train, None, None)
            bb.set("/learner/requests", list(bb.get("/learner/requests")) + [k])

        return leaf, request, bb

    return make


def stored(key):
    import py_trees

    return py_trees.blackboard.Blackboard.storage.get(key)


def _until(leaf, pred, n=200):
    for _ in range(n):
        tick(leaf)
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_two_requests_in_quick_succession_never_run_two_trainings_and_the_last_one_has_all_the_data(learn):
    leaf, request, bb = learn("finish")
    request(0)
    request(1)  # in the same tick: the first is coalesced into the second (it has all of the first's data)
    tick(leaf)
    fake = FakeLearner.instances[0]
    assert _until(leaf, lambda: fake.running is not None)
    assert fake.trained == ["after_object_02"]
    request(2)  # while after_object_02 trains: waits for it (finish), then trains once more
    for _ in range(5):
        tick(leaf)
    assert fake.trained == ["after_object_02"] and leaf.pending["index"] == 2
    fake.finish()
    assert _until(leaf, lambda: fake.trained == ["after_object_02", "after_object_03"])
    assert stored("/detector/model_path").endswith("after_object_02/best.pt")
    # the one after warm-starts from the model that landed
    req = read_json(
        os.path.join(os.path.dirname(stored("/detector/model_path")), "..", "after_object_03", "request.json")
    )
    assert req["init_from"].endswith("after_object_02/best.pt")
    fake.finish()
    assert _until(leaf, lambda: not stored("/learner/state")["busy"])
    log = [(x["model_dir"], x["outcome"]) for x in stored("/learner/state")["trainings"]]
    assert log == [
        ("model/after_object_01", "coalesced"),
        ("model/after_object_02", "landed"),
        ("model/after_object_03", "landed"),
    ]


def test_restart_stops_the_running_training_and_trains_everything_at_once(learn):
    leaf, request, bb = learn("restart")
    request(0)
    tick(leaf)
    fake = FakeLearner.instances[0]
    assert _until(leaf, lambda: fake.running is not None)
    request(1)
    assert _until(leaf, lambda: fake.trained == ["after_object_01", "after_object_02"])
    assert fake.stopped == ["after_object_01"]
    fake.finish()
    assert _until(leaf, lambda: not stored("/learner/state")["busy"])
    log = [(x["model_dir"], x["outcome"]) for x in stored("/learner/state")["trainings"]]
    assert log == [("model/after_object_01", "stopped"), ("model/after_object_02", "landed")]


def test_in_lockstep_a_model_lands_at_its_modelled_time_and_the_world_waits_for_a_late_one(learn):
    leaf, request, bb = learn("finish", lockstep=True)
    request(0)
    tick(leaf)
    cur = leaf.current
    cfg = bb.get("/config/session")
    assert cur["due"] == pytest.approx(cur["t"] + cfg.learn.overhead_s + cfg.learn.s_per_image_epoch * cur["images"])
    fake = FakeLearner.instances[0]
    assert _until(leaf, lambda: fake.running is not None)
    fake.finish()  # trained long before its time: it does not land early
    assert leaf.job.done_event.wait(5)
    clock = bb.get("/backend").clock
    while clock.now() < cur["due"] - 0.15:
        tick(leaf)
        assert stored("/detector/model_path") is None
        assert leaf.lockstep_jobs(clock.now()) == []  # done: nothing to wait for
    while clock.now() < cur["due"] + 0.15:
        tick(leaf)
    assert stored("/detector/model_path").endswith("after_object_01/best.pt")
    # a training not done at its time is what the tick loop waits for
    request(1)
    tick(leaf)
    cur = leaf.current
    assert leaf.lockstep_jobs(cur["due"] - 0.01) == [] and leaf.lockstep_jobs(cur["due"]) == [leaf.job]
    FakeLearner.instances[0].finish()
    leaf.stop(Status.INVALID)


@pytest.mark.slow
def test_a_learner_killed_mid_training_never_stops_the_dialogue(tmp_path):
    """SIGKILL to the learner process while it trains the first object and the second is being
    recorded: the session ends SUCCESS with both objects taught, the person is told once, the
    report says which training failed and why, and the second object's request trains again (a
    new learner, from scratch: no model had landed)."""
    # 24 frames an object (54 by the sweep's rate): what it asserts is the dialogue's, not the model's
    train = {"epochs": 2, "image_size": 128, "transfer": "s"}
    sc = scenario_from("quick", session={"train": train, "record": {"views": 24}})
    cfg = SessionConfig()
    cfg.update({"learn": {"overhead_s": 60.0}})
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    learner = h.leaf("Learn In Background")
    record = h.leaf("Record")
    killed = []

    def kill(loop):
        results = h.get("/session/results") or []
        if not killed and len(results) == 1 and record.status == Status.RUNNING and learner.learner is not None:
            killed.append(learner.learner.pid)
            os.kill(learner.learner.pid, signal.SIGKILL)

    h.loop.on_tick = kill
    final = h.loop.run(max_sim_s=900)
    rep = finish_session(h, final, 0)
    assert killed and rep["final_status"] == "SUCCESS"
    assert [(o["class"], o["outcome"]) for o in rep["objects"]] == [("mug", "SUCCESS"), ("ball", "SUCCESS")]
    log = rep["learner"]["trainings"]
    assert [(x["model_dir"], x["outcome"]) for x in log] == [
        ("model/after_object_01", "failed"),
        ("model/after_object_02", "landed"),
    ]
    assert log[0]["reason"] == "learner_died" and "signal 9" in log[0]["why"]
    said = [m for _, _, m in h.truth.person.messages]
    assert sum("training failed" in m for m in said) == 1
    assert rep["detector"]["model_path"] == "model/after_object_02/best.pt"
    m2 = read_json(os.path.join(h.store.root, "model", "after_object_02", "metrics.json"))
    assert m2["warm_start_from"] is None and m2["objects"] == ["ball/ball00", "mug/mug00"]
    assert not os.path.exists(os.path.join(h.store.root, "model", "after_object_01", RESULT))


def test_a_leafs_slow_load_happens_before_the_trees_setup_timer(monkeypatch):
    """py_trees' setup timeout is a signal raised wherever the main thread is; under load the prototype
    network's import outlasted it and was cut in the middle (torch half-imported). Every leaf's preload
    runs before setup's timer, and Learn Prototypes' preload is the network."""
    import py_trees

    import gazeteach.prototypes
    from app.session import setup_tree
    from behaviours.learn import LearnPrototypes

    order = []
    monkeypatch.setattr(gazeteach.prototypes, "warm_up", lambda: order.append("network"))
    setup = py_trees.trees.BehaviourTree.setup

    def timed_setup(self, *a, **kw):
        order.append("setup timer")
        return setup(self, *a, **kw)

    monkeypatch.setattr(py_trees.trees.BehaviourTree, "setup", timed_setup)
    leaf = LearnPrototypes("Learn Prototypes")
    monkeypatch.setattr(leaf, "setup", lambda **kw: order.append("leaf setup"))
    setup_tree(py_trees.trees.BehaviourTree(py_trees.composites.Sequence("root", memory=True, children=[leaf])))
    assert order == ["network", "setup timer", "leaf setup"], order
