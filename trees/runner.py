"""The tick loop: tick the tree at a fixed rate on the backend's clock, step the world, log one
JSON line per tick, and never let an exception escape a tick unrecorded.

In simulation the loop runs as fast as the CPU allows; while a worker (segmentation, planning,
labelling, training) is busy it waits up to one tick period of real time for it, so the
simulated world does not race ahead burning the CPU the worker needs. How many ticks a worker
spans then depends on the machine's speed. With ``lockstep`` the world waits until the workers
are done, so a simulated run depends only on its seeds (tree.lockstep). While it waits, what a
person watches stays live: every ``LIVE_S`` the running workers' feedback is refreshed into the
snapshot and ``on_wait`` (the progress line, the dashboard) is called; nothing is ticked, stepped or
logged, so the run stays the same however long the wait.
"""

from __future__ import annotations

import json
import math
import time

import py_trees
from py_trees.common import Status

from gazeteach.worker import wait_all, wait_any


def tree_layout(root) -> list:
    nodes = list(root.iterate())
    index = {n.id: k for k, n in enumerate(nodes)}
    return [
        {
            "i": index[n.id],
            "name": n.name,
            "type": type(n).__name__,
            "parent": index[n.parent.id] if n.parent is not None and n.parent.id in index else None,
        }
        for n in nodes
    ]


_LETTER = {Status.SUCCESS: "S", Status.FAILURE: "F", Status.RUNNING: "R", Status.INVALID: "-"}


def visits(status_path: str) -> list[tuple[int, str, str]]:
    """The path through the tree from a session's status.jsonl: (tick, node, letter) each time a
    node's status changes to running (R), success (S) or failure (F), in order (within a tick, in
    tree order). A line cut short (the process killed mid-write) is skipped."""
    out, names, prev = [], None, None
    with open(status_path) as fh:
        for line in fh:
            try:
                d = json.loads(line)
            except ValueError:
                continue
            if "layout" in d:
                names, prev = [n["name"] for n in d["layout"]], None
                continue
            s = d["s"]
            if names is None or len(s) != len(names):
                continue
            for k, c in enumerate(s):
                if c != "-" and (prev is None or prev[k] != c):
                    out.append((d["tick"], names[k], c))
            prev = s
    return out


class TickLoop:
    FLUSH_S = 0.5
    LOCKSTEP_MAX_S = 3600.0  # s of wall time a lockstep tick waits for its workers before the world goes on
    LIVE_S = 0.5  # s of wall time between the live refreshes while a lockstep tick waits

    def __init__(
        self,
        tree: py_trees.trees.BehaviourTree,
        backend,
        tick_hz: float,
        status_path: str | None = None,
        on_tick=None,
        realtime: bool = False,
        lockstep: bool = False,
        on_wait=None,
    ):
        self.tree, self.backend = tree, backend
        self.lockstep = lockstep  # the world waits for every running worker: a run is a function of its seeds
        self.dt = 1.0 / tick_hz
        self.on_tick = on_tick
        self.on_wait = on_wait  # an observer called during a lockstep wait (see the module's doc)
        self.realtime = realtime
        # block-buffered, flushed at most every FLUSH_S of wall time: a line-buffered log cost a
        # write syscall per tick (2.6 ms here, measured), more than the tick itself
        self._log = open(status_path, "a") if status_path else None
        self._flushed = time.monotonic()
        self._nodes = list(tree.root.iterate())
        self._waiters = [n for n in self._nodes if hasattr(n, "lockstep_jobs")]
        self.skipped = []  # lockstep fast-forwards: (after tick, from sim t, to sim t)
        if self._log:
            self._log.write(json.dumps({"layout": tree_layout(tree.root), "tick_hz": tick_hz}) + "\n")
        self.ticks = 0
        self.last_snapshot = None

    def snapshot(self) -> dict:
        tip = self.tree.tip()
        return {
            "tick": self.ticks,
            "t": round(self.backend.clock.now(), 3),
            "tip": tip.name if tip else None,
            "s": "".join(_LETTER[n.status] for n in self._nodes),
            "fb": {
                n.name: n.feedback_message for n in self._nodes if n.status == Status.RUNNING and n.feedback_message
            },
        }

    def tick_once(self):
        t_wall = time.monotonic()
        self.tree.tick()
        self.ticks += 1
        self.last_snapshot = self.snapshot()
        if self._log:
            self._log.write(json.dumps(self.last_snapshot) + "\n")
            if t_wall - self._flushed >= self.FLUSH_S:
                self._log.flush()
                self._flushed = t_wall
        if self.on_tick:
            self.on_tick(self)
        self.backend.step(self.dt)
        if self.realtime:
            left = self.dt - (time.monotonic() - t_wall)
            if left > 0:
                time.sleep(left)
        else:
            if self.lockstep:
                self._fast_forward()
            jobs = self.jobs()
            if jobs and self.lockstep:
                self._wait_lockstep(jobs)
            elif jobs:
                wait_any(jobs, self.dt)

    def quiet_until(self) -> float | None:
        """The simulated time before which no tick can change anything: every running leaf only
        waits for background work that lands at a known time (``idle_until``: Await Training, Learn
        In Background, Learn Prototypes); None when some running leaf acts on its own, or when a
        running composite or decorator has no running child: it acts at the next tick (a Repeat
        whose child just succeeded starts the next object's dialogue then)."""
        until = math.inf
        for n in self._nodes:
            if n.status != Status.RUNNING:
                continue
            if n.children:
                if not any(c.status == Status.RUNNING for c in n.children):
                    return None
                continue
            f = getattr(n, "idle_until", None)
            t = f() if f is not None else None
            if t is None:
                return None
            until = min(until, t)
        return until if until < math.inf else None

    def _fast_forward(self):
        """Lockstep: when the tree is quiet until a model's landing time, the world goes there in one
        step instead of tick by tick (a tick cost 0.14 s of wall beside the learner, so the world
        reached a landing later than the training that it waited for). It stays on the tick grid, so
        the tick that lands the model comes at the simulated time it would have come at. Decided on
        the simulated clock and the tree's state alone: a function of the seeds, like the rest."""
        until, now = self.quiet_until(), self.backend.clock.now()
        if until is None or until - now <= self.dt:
            return
        n = math.ceil((until - now) / self.dt - 1e-9)
        self.backend.step(n * self.dt)
        self.skipped.append((self.ticks, round(now, 3), round(self.backend.clock.now(), 3)))

    def jobs(self) -> list:
        """The work this tree's leaves wait for now: each running worker's job, and a background
        training that is due on the simulated clock (behaviours.learn.LearnInBackground)."""
        now = self.backend.clock.now()
        return [j for n in self._waiters for j in n.lockstep_jobs(now)]

    def _wait_lockstep(self, jobs):
        t_end = time.monotonic() + self.LOCKSTEP_MAX_S
        while not wait_all(jobs, self.LIVE_S):
            if time.monotonic() >= t_end:
                return
            for n in self._waiters:
                if n.status == Status.RUNNING:
                    n.live()  # its feedback and progress, as a tick would show them
            self.last_snapshot = self.snapshot()
            if self._log:
                self._log.flush()  # the tick that started the work is on disk while it runs
            if self.on_wait:
                self.on_wait(self)

    def run(self, max_sim_s: float | None = None, should_stop=None) -> Status:
        t_end = None if max_sim_s is None else self.backend.clock.now() + max_sim_s
        while True:
            self.tick_once()
            s = self.tree.root.status
            if s in (Status.SUCCESS, Status.FAILURE):
                return s
            if t_end is not None and self.backend.clock.now() >= t_end:
                return s
            if should_stop is not None and should_stop(self):
                return s

    def halt(self):
        """Stop every running leaf (each cancels its own work)."""
        self.tree.root.stop(Status.INVALID)

    def close(self):
        if self._log:
            self._log.close()
            self._log = None
