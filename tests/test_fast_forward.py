"""The lockstep tick loop's fast-forward (trees/runner.py): when every running leaf only waits for
background work that lands at a known simulated time, the world goes there in one step, on the
tick grid, so the landing tick comes at the simulated time it comes at tick by tick."""

import math
import types

import py_trees
from py_trees.common import Status

from trees.runner import TickLoop


class Clock:
    def __init__(self):
        self.t, self.steps = 0.0, []

    def now(self):
        return self.t


def backend():
    clock = Clock()

    def step(dt):
        clock.steps.append(round(dt, 6))
        clock.t += dt

    return types.SimpleNamespace(clock=clock, step=step)


class Lander(py_trees.behaviour.Behaviour):
    """RUNNING until the simulated time ``due``; says so through idle_until."""

    def __init__(self, clock, due):
        super().__init__("Lander")
        self.clock, self.due, self.landed_at = clock, due, None

    def update(self):
        if self.clock.now() >= self.due:
            self.landed_at = self.clock.now()
            return Status.SUCCESS
        return Status.RUNNING

    def idle_until(self):
        return self.due


class Waiter(py_trees.behaviour.Behaviour):
    """Waits on the Lander (inf: no time of its own), or acts every tick (no idle_until)."""

    def __init__(self, quiet=True):
        super().__init__("Waiter")
        if quiet:
            self.idle_until = lambda: math.inf

    def update(self):
        return Status.RUNNING


def run(quiet: bool, lockstep: bool = True):
    b = backend()
    lander = Lander(b.clock, due=12.34)
    root = py_trees.composites.Parallel(
        "Root", policy=py_trees.common.ParallelPolicy.SuccessOnOne(), children=[lander, Waiter(quiet)]
    )
    loop = TickLoop(py_trees.trees.BehaviourTree(root), b, tick_hz=10, lockstep=lockstep)
    assert loop.run(max_sim_s=60) == Status.SUCCESS
    return loop, lander, b.clock


def test_a_quiet_tree_goes_to_the_landing_in_one_step_on_the_tick_grid():
    slow, slow_lander, _ = run(quiet=False)  # a leaf acts every tick: tick by tick
    fast, lander, clock = run(quiet=True)
    assert slow.skipped == [] and slow.ticks == 125
    assert round(lander.landed_at, 6) == round(slow_lander.landed_at, 6) == 12.4  # the same landing tick
    assert fast.ticks == 2 and len(fast.skipped) == 1  # the first tick, the jump, the landing tick
    ((after, t0, t1),) = fast.skipped
    assert (after, t0, t1) == (1, 0.1, 12.4)
    assert clock.steps == [0.1, 12.3, 0.1]


def test_no_fast_forward_off_lockstep():
    loop, _, _ = run(quiet=True, lockstep=False)
    assert loop.skipped == [] and loop.ticks == 125


def test_a_repeat_between_two_runs_of_its_child_is_not_quiet():
    """For Each Object is RUNNING with no running leaf on the tick its object's dialogue succeeds;
    it starts the next one at the next tick, so the world may not jump to a landing then (it did:
    make demo's person waited 2.4 s for each prototype bank, and the next objects' frames changed)."""
    b = backend()
    lander = Lander(b.clock, due=12.34)
    each = py_trees.decorators.Repeat("For Each Object", py_trees.behaviours.Success("Object"), num_success=-1)
    root = py_trees.composites.Parallel(
        "Root", policy=py_trees.common.ParallelPolicy.SuccessOnOne(), children=[lander, each]
    )
    loop = TickLoop(py_trees.trees.BehaviourTree(root), b, tick_hz=10, lockstep=True)
    assert loop.run(max_sim_s=60) == Status.SUCCESS
    assert loop.skipped == [] and loop.ticks == 125
