"""The worker template (behaviours.common.WorkerLeaf): done, error and cancel each reach their
hook, and a halt does not wait for the work behind it."""

import threading
import time

import pytest
from py_trees.common import Status

from behaviours.common import WorkerLeaf
from gazeteach.failures import Reason

from fakes import leaf_blackboard, tick


class Work(WorkerLeaf):
    def __init__(self, name, fn):
        super().__init__(name)
        self.fn, self.calls = fn, []

    def start(self):
        self.start_job(self.fn)

    def on_success(self, result):
        self.calls.append(("success", result))
        return Status.SUCCESS

    def on_cancelled(self):
        self.calls.append(("cancelled",))


@pytest.fixture(autouse=True)
def bb():
    return leaf_blackboard()


def _until_done(leaf):
    tick(leaf)
    if leaf.job is not None:  # read from the next tick on
        leaf.job.done_event.wait(10)
        tick(leaf)
    return leaf.status


def test_done_reaches_on_success():
    leaf = Work("w", lambda job: 42)
    assert _until_done(leaf) == Status.SUCCESS and leaf.calls == [("success", 42)]


def test_an_error_fails_with_the_reason_and_the_text(bb):
    def boom(job):
        raise RuntimeError("the disk is on fire")

    leaf = Work("w", boom)
    leaf.ERROR_REASON = Reason.LABEL_ERROR
    assert _until_done(leaf) == Status.FAILURE
    f = bb.get("/teach/failure")
    assert f["reason"] == "label_error" and "the disk is on fire" in f["message"] and not f["retryable"]


def test_a_library_failure_passes_on_with_its_reason_and_retryability(bb):
    from gazeteach.segmentation import SegmentationError

    def no_plane(job):
        raise SegmentationError(Reason.NO_PLANE, "no table surface")

    leaf = Work("w", no_plane)
    assert _until_done(leaf) == Status.FAILURE
    f = bb.get("/teach/failure")
    assert f["reason"] is Reason.NO_PLANE and f["message"] == "no table surface" and f["retryable"]


def test_a_halt_cancels_without_waiting_for_the_work():
    release, stopped = threading.Event(), threading.Event()

    def slow(job):
        while not release.wait(0.01):
            pass
        try:
            job.check()  # the next step's check: cancelled
        finally:
            stopped.set()

    leaf = Work("w", slow)
    leaf.tick_once()
    job = leaf.job
    assert leaf.status == Status.RUNNING
    leaf.stop(Status.INVALID)  # returns while the work is still in its step
    assert job.cancelled and not job.done and leaf.calls == [("cancelled",)] and leaf.job is None
    release.set()
    assert stopped.wait(10) and job.done_event.wait(10)
    assert type(job.error).__name__ == "Cancelled"


def test_a_missing_input_ends_the_leaf_at_once(bb):
    class Needs(WorkerLeaf):
        def start(self):
            return self.fail(Reason.NO_ESTIMATE, "nothing to work on")

    leaf = Needs("n")
    leaf.tick_once()
    assert leaf.status == Status.FAILURE and bb.get("/teach/failure")["reason"] == "no_estimate" and leaf.job is None


def test_a_lockstep_wait_keeps_the_feedback_live_without_ticking_or_stepping(bb, monkeypatch):
    import py_trees

    from trees.runner import TickLoop

    backend = bb.get("/backend")
    steps = []
    backend.step = lambda dt: (steps.append(dt), setattr(backend.clock, "t", backend.clock.t + dt))

    def work(job):
        for k in range(1, 5):
            job.progress = k / 4
            time.sleep(0.25)
        return "done"

    leaf = Work("w", work)
    loop = TickLoop(py_trees.trees.BehaviourTree(leaf), backend, tick_hz=10, lockstep=True)
    monkeypatch.setattr(TickLoop, "LIVE_S", 0.05)
    seen = []
    loop.on_wait = lambda lp: seen.append((lp.ticks, lp.last_snapshot["fb"].get("w")))
    loop.tick_once()  # starts the job and waits for it, watched
    assert leaf.job is not None and leaf.job.done
    assert len(seen) >= 5 and {t for t, _ in seen} == {1}  # no tick while it waited
    assert len(steps) == 1  # nor a step of the world
    shown = [fb for _, fb in seen if fb]
    assert shown[0] != shown[-1] and shown[-1] in ("75 %", "100 %")  # the progress as it went
    loop.tick_once()
    assert leaf.status == Status.SUCCESS and leaf.calls == [("success", "done")]


def test_a_restarted_leaf_waits_for_its_cancelled_job():
    """Halted and started again at once (a Train restarted by its branch), a worker leaf never
    runs two jobs: the new one starts only when the cancelled one has stopped (before the fix a
    restarted Train ran beside the old one in the same model directory)."""
    running, gate = [], threading.Event()

    def work(job):
        k = len(leaf.starts)
        running.append(k)
        try:
            while not job.cancelled:
                time.sleep(0.01)
            gate.wait(30)  # a cancelled training that takes its time to reach a check
        finally:
            running.remove(k)

    class Restartable(Work):
        starts: list = []

        def start(self):
            self.starts.append(1)
            self.start_job(self.fn)

    leaf = Restartable("Train", work)
    tick(leaf)
    assert leaf.status == Status.RUNNING and running == [1]
    leaf.stop(Status.INVALID)  # halted: its job is cancelled, not waited for
    tick(leaf)  # started again at once
    assert leaf.status == Status.RUNNING and "waiting for the cancelled" in leaf.feedback_message
    assert running == [1] and len(leaf.starts) == 1 and leaf.lockstep_jobs(0.0)
    gate.set()
    t_end = time.monotonic() + 10
    while len(leaf.starts) == 1 and time.monotonic() < t_end:
        time.sleep(0.02)
        tick(leaf)
    assert len(leaf.starts) == 2
    time.sleep(0.05)
    assert running == [2]
    leaf.stop(Status.INVALID)
