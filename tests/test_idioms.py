"""Tiny-tree tests of the dialogue's own control nodes and condition leaves, in py_trees' style:
scripted child statuses, assertions after each tick."""

import py_trees
import pytest
from py_trees.behaviours import StatusQueue
from py_trees.common import Status

from behaviours import ClockTimeout, FailureIs, Recovery

from fakes import leaf_blackboard

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING


@pytest.fixture
def bb():
    return leaf_blackboard()


def queue(name, statuses, eventually=None):
    return StatusQueue(name=name, queue=list(statuses), eventually=eventually)


def tick(root):
    root.tick_once()
    return root.status


def test_recovery_main_succeeds_at_once():
    main, rec = queue("main", [R, S]), queue("rec", [S])
    r = Recovery("r", main, rec, retries=2)
    assert tick(r) == R and main.status == R
    assert tick(r) == S and rec.status == Status.INVALID


def test_recovery_runs_the_recovery_then_main_again():
    main, rec = queue("main", [F, R, S]), queue("rec", [R, S])
    r = Recovery("r", main, rec, retries=2)
    assert tick(r) == R and main.status == F and rec.status == R  # same tick: the recovery starts
    assert r.feedback_message == "try 1/3"
    assert tick(r) == R and rec.status == S and main.status == F  # both ends stay on show
    assert r.recoveries == 1 and r.feedback_message == "try 2/3"
    assert tick(r) == R and main.status == R
    assert tick(r) == S


def test_recovery_fails_when_the_recovery_does_not_apply():
    main, rec = queue("main", [F]), queue("rec", [F])
    r = Recovery("r", main, rec, retries=5)
    assert tick(r) == F and r.recoveries == 0


def test_recovery_gives_up_after_its_retries():
    main, rec = queue("main", [F, F, F], eventually=F), queue("rec", [S, S, S], eventually=S)
    r = Recovery("r", main, rec, retries=2)
    assert tick(r) == R  # main fails, recovery 1 succeeds
    assert tick(r) == R  # main fails, recovery 2 succeeds
    assert tick(r) == F and r.recoveries == 2 and "gave up after 3 tries" in r.feedback_message


def test_recovery_with_no_retries_is_its_main():
    r = Recovery("r", queue("main", [F]), queue("rec", [S]), retries=0)
    assert tick(r) == F and r.recovery.status == Status.INVALID


def test_halting_a_recovery_halts_the_running_child_and_starts_over():
    main, rec = queue("main", [F], eventually=R), queue("rec", [R], eventually=R)
    r = Recovery("r", main, rec, retries=3)
    assert tick(r) == R and rec.status == R
    r.stop(Status.INVALID)
    assert rec.status == Status.INVALID and main.status == Status.INVALID
    assert tick(r) == R and main.status == R and r.recoveries == 0  # a fresh start: main first


def test_recovery_rejects_negative_retries():
    with pytest.raises(ValueError, match="retries"):
        Recovery("r", queue("a", [S]), queue("b", [S]), retries=-1)


class ReturnsNothing(py_trees.behaviour.Behaviour):
    """A leaf with a bug: its update() returns None, so its status is INVALID."""

    def update(self):
        return None


@pytest.mark.parametrize("broken", ["main", "recovery"])
def test_a_child_that_returns_invalid_is_a_bug_not_a_recovery(broken):
    # before the fix a recovery that returned INVALID counted as a successful recovery and main ran again
    main = ReturnsNothing("bad") if broken == "main" else queue("main", [F, S])
    rec = ReturnsNothing("bad") if broken == "recovery" else queue("rec", [S])
    r = Recovery("r", main, rec, retries=3)
    with pytest.raises(RuntimeError, match=rf"its {broken} child 'bad' returned INVALID"):
        tick(r)
    assert r.recoveries == 0


def test_the_two_children_are_fixed_after_construction():
    main, rec = queue("main", [F, S]), queue("rec", [S])
    r = Recovery("r", main, rec, retries=1)
    extra = queue("extra", [S])
    for change in (
        lambda: r.add_child(extra),
        lambda: r.add_children([extra]),
        lambda: r.insert_child(extra, 0),
        lambda: r.prepend_child(extra),
        lambda: r.remove_child(rec),
        lambda: r.remove_child_by_id(rec.id),
        lambda: r.replace_child(main, extra),
        lambda: r.remove_all_children(),
    ):
        with pytest.raises(TypeError, match="are fixed"):
            change()
    assert r.children == [main, rec] and r.main is main and r.recovery is rec and extra.parent is None


def test_clock_timeout_uses_the_backend_clock_and_says_why(bb):
    child = queue("wait", [], eventually=R)
    t = ClockTimeout("t", child, duration=5.0, reason="confirm_timeout", message="no answer within {s:.0f} s")
    clock = bb.get("/backend").clock
    assert tick(t) == R
    clock.t = 4.9
    assert tick(t) == R and bb.get("/teach/failure") is None  # wall time does not count, the clock does
    clock.t = 5.1
    assert tick(t) == F and child.status == Status.INVALID
    f = bb.get("/teach/failure")
    assert f["reason"] == "confirm_timeout" and f["message"] == "no answer within 5 s" and not f["retryable"]


def test_clock_timeout_passes_the_childs_end_through(bb):
    t = ClockTimeout("t", queue("wait", [R, S]), duration=5.0, reason="move_timeout", message="y")
    assert tick(t) == R and tick(t) == S


def test_clock_timeout_restarts_its_time_when_run_again(bb):
    clock = bb.get("/backend").clock
    t = ClockTimeout("t", queue("wait", [], eventually=R), duration=2.0, reason="move_timeout", message="y")
    tick(t)
    clock.t = 3.0
    assert tick(t) == F
    assert tick(t) == R  # entered again at t = 3: 2 s from now
    clock.t = 4.5
    assert tick(t) == R


@pytest.mark.parametrize(
    "failure, kwargs, expect",
    [
        ({"reason": "rejected", "retryable": True}, {"retryable": True, "unless": {"calibration_lost"}}, S),
        ({"reason": "calibration_lost", "retryable": False}, {"retryable": True, "unless": {"calibration_lost"}}, F),
        ({"reason": "confirm_timeout", "retryable": False}, {"retryable": True}, F),
        ({"reason": "unreachable", "retryable": False}, {"reasons": {"unreachable"}}, S),
        ({"reason": "collision", "retryable": False}, {"reasons": {"unreachable"}}, F),
        (None, {"reasons": {"unreachable"}}, F),
    ],
)
def test_failure_is(bb, failure, kwargs, expect):
    bb.set("/teach/failure", failure)
    c = FailureIs("c?", **kwargs)
    assert tick(c) == expect
