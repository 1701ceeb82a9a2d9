"""The two control nodes the teaching tree needs and py_trees does not have.

``Recovery`` — Nav2's RecoveryNode: tick ``main``; when it fails, tick ``recovery``; when the
recovery succeeds, run ``main`` again, at most ``retries`` times. py_trees' ``decorators.Retry``
retries *every* failure; the dialogue must retry some (a rejected box) and pass others up (a
person who never answers), so the recovery branch starts with a condition on why ``main`` failed
(``FailureIs``) and the dashboard shows which recovery runs.

``ClockTimeout`` — py_trees' ``decorators.Timeout`` on the backend's clock. py_trees' Timeout
reads ``time.monotonic``; the simulated clock runs many times faster than the wall, so a 30 s
wait for an answer must be 30 s of *backend* time. On timeout it writes why to ``/teach/failure``
(the person is told by the branch that gives up), otherwise it is py_trees' Timeout.
"""

from __future__ import annotations

import typing

import py_trees
from py_trees.common import Access, Status

from gazeteach.failures import Reason
from gazeteach.keys import BACKEND, TEACH_FAILURE


class Recovery(py_trees.composites.Composite):
    """Two children, ``main`` and ``recovery``. SUCCESS when ``main`` succeeds; FAILURE when
    ``recovery`` fails or after ``retries`` recoveries; a recovery that succeeds restarts ``main``.
    The feedback says which try runs ("try 2/4").

    A recovery that succeeds ends its tick there, and ``main`` starts again on the next tick (Nav2's
    RecoveryNode starts it in the same tick). This is deliberate: the failure and the recovery that
    answered it both stay on show for one tick, so the dashboard and the status log see them even
    when both took a single tick, and a recovery that only says something ("please look again")
    is heard before the robot acts again.

    A child that returns INVALID (an ``update()`` that returned nothing) is a bug in that child, not
    a result: it raises, as Nav2's RecoveryNode does for a child that returns IDLE. The two children
    are fixed at construction: adding, inserting or removing a child afterwards raises.
    """

    def __init__(
        self, name: str, main: py_trees.behaviour.Behaviour, recovery: py_trees.behaviour.Behaviour, retries: int
    ):
        if retries < 0:
            raise ValueError(f"{name}: retries must be >= 0, got {retries}")
        super().__init__(name=name, children=[main, recovery])
        self.retries = int(retries)
        self.recoveries = 0
        self._sealed = True  # from here on the two children are fixed

    def _refuse(self, what: str):
        raise TypeError(f"Recovery {self.name!r}: its two children (main, recovery) are fixed; cannot {what}")

    def add_child(self, child):
        if getattr(self, "_sealed", False):
            self._refuse(f"add {child.name!r}")
        return super().add_child(child)

    def insert_child(self, child, index):
        self._refuse(f"insert {child.name!r}")

    def remove_child(self, child):
        self._refuse(f"remove {child.name!r}")

    def remove_all_children(self):
        self._refuse("remove its children")

    def remove_child_by_id(self, child_id):
        self._refuse("remove a child")

    def replace_child(self, child, replacement):
        self._refuse(f"replace {child.name!r}")

    def prepend_child(self, child):
        self._refuse(f"prepend {child.name!r}")

    @property
    def main(self):
        return self.children[0]

    @property
    def recovery(self):
        return self.children[1]

    def initialise(self):
        self.recoveries = 0
        self.current_child = self.main

    def _feedback(self):
        self.feedback_message = f"try {self.recoveries + 1}/{self.retries + 1}"

    def tick(self) -> typing.Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:  # a fresh start: both children from the beginning
            for c in self.children:
                if c.status != Status.INVALID:
                    c.stop(Status.INVALID)
            self.initialise()
        self._feedback()
        while True:
            child = self.current_child
            if child is self.main and self.main.status != Status.RUNNING and self.recovery.status != Status.INVALID:
                self.recovery.stop(Status.INVALID)  # main starts again: the last recovery is over
            for node in child.tick():
                yield node
            s = child.status
            if s == Status.INVALID:
                role = "main" if child is self.main else "recovery"
                raise RuntimeError(
                    f"Recovery {self.name!r}: its {role} child {child.name!r} returned INVALID; a child must "
                    "return SUCCESS, FAILURE or RUNNING (does its update() return a Status?)"
                )
            if s == Status.RUNNING:
                self.status = Status.RUNNING
                break
            if child is self.main:
                if s == Status.SUCCESS:
                    self.stop(Status.SUCCESS)
                    break
                if self.recoveries >= self.retries:
                    self.feedback_message = f"gave up after {self.recoveries + 1} tries"
                    self.stop(Status.FAILURE)
                    break
                self.current_child = self.recovery  # same tick: start the recovery
                continue
            if s == Status.FAILURE:  # the recovery does not apply, or failed
                self.stop(Status.FAILURE)
                break
            # recovered: main again from its start, next tick. Both children keep their ends on show
            # until then (a failure and its recovery within one tick stay visible on the dashboard);
            # ticking a finished child starts it afresh
            self.recoveries += 1
            self.current_child = self.main
            self._feedback()
            self.status = Status.RUNNING
            break
        yield self


class ClockTimeout(py_trees.decorators.Timeout):
    """py_trees' Timeout measured on ``/backend``'s clock; on timeout ``/teach/failure`` says
    ``reason`` and ``message``.

    Reads: /backend. Writes: /teach/failure."""

    def __init__(self, name: str, child, duration: float, reason: Reason, message: str):
        super().__init__(name=name, child=child, duration=duration)
        self.reason, self.message = Reason(reason), message
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(BACKEND, access=Access.READ)
        self.bb.register_key(TEACH_FAILURE, access=Access.WRITE)

    def _now(self) -> float:
        return self.bb.get(BACKEND).clock.now()

    def initialise(self):
        self.finish_time = self._now() + self.duration
        self.feedback_message = ""

    def update(self):
        now = self._now()
        if self.decorated.status == Status.RUNNING and now > self.finish_time:
            self.decorated.stop(Status.INVALID)
            self.feedback_message = f"timed out after {self.duration:.0f} s"
            self.bb.set(
                TEACH_FAILURE,
                {
                    "phase": self.name,
                    "reason": self.reason,
                    "retryable": self.reason.retryable,
                    "t": now,
                    "message": self.message.format(s=self.duration),
                },
            )
            return Status.FAILURE
        if self.decorated.status == Status.RUNNING:
            self.feedback_message = f"{self.finish_time - now:.0f} s left"
        return self.decorated.status
