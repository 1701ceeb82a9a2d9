"""Work slower than a tick, off the tick thread, cancellable (ARCHITECTURE.md "Time and threads")."""

from __future__ import annotations

import threading
import time
import traceback
from typing import Any, Callable


class Cancelled(Exception):
    """Raised inside a job when its cancel event is set (via ``Job.check``)."""


class Job:
    """Runs ``fn(job, *args)`` on a daemon thread. ``fn`` calls ``job.check()`` between steps so a
    halted leaf stops it, and may report ``job.progress`` (0..1) and ``job.status`` (text).

    There is no registry of jobs: whoever waits names the jobs it waits for (``wait_any``,
    ``wait_all``; the tick loop asks its own tree's leaves), so two sessions in one process, or a
    job left over from an earlier one, never hold each other up."""

    def __init__(self, name: str, fn: Callable[..., Any], *args, **kwargs):
        self.name = name
        self._fn, self._args, self._kwargs = fn, args, kwargs
        self.cancel_event = threading.Event()
        self.done_event = threading.Event()
        self._watchers: list[threading.Event] = []  # set when the job ends (wait_any)
        self._lock = threading.Lock()
        self.result: Any = None
        self.error: BaseException | None = None
        self.error_text: str | None = None
        self.progress = 0.0
        self.status = ""
        self._thread = threading.Thread(target=self._run, name=f"job:{name}", daemon=True)

    def start(self) -> "Job":
        self._thread.start()
        return self

    def _run(self):
        try:
            self.result = self._fn(self, *self._args, **self._kwargs)
        except Cancelled:
            self.error = Cancelled()
        except BaseException as e:  # reported to the leaf, never lost
            self.error = e
            self.error_text = "".join(traceback.format_exception_only(type(e), e)).strip()
        finally:
            with self._lock:
                self.done_event.set()
                for w in self._watchers:
                    w.set()

    def _watch(self, ev: threading.Event) -> bool:
        """Set ``ev`` when the job ends; False (and nothing kept) when it already has."""
        with self._lock:
            if self.done_event.is_set():
                return False
            self._watchers.append(ev)
            return True

    def _unwatch(self, ev: threading.Event):
        with self._lock:
            if ev in self._watchers:
                self._watchers.remove(ev)

    def check(self):
        if self.cancel_event.is_set():
            raise Cancelled()

    @property
    def done(self) -> bool:
        return self.done_event.is_set()

    @property
    def cancelled(self) -> bool:
        return self.cancel_event.is_set()

    def cancel(self, wait: float | None = 5.0) -> bool:
        """Ask the job to stop; wait up to ``wait`` seconds. True when it has stopped."""
        self.cancel_event.set()
        if wait:
            self.done_event.wait(wait)
        return self.done


def wait_any(jobs, timeout: float) -> bool:
    """Block up to ``timeout`` s or until one of ``jobs`` ends (at once when one has, or there are
    none); True when one has ended."""
    jobs = list(jobs)
    ev = threading.Event()
    try:
        if not all(j._watch(ev) for j in jobs) or not jobs:
            return bool(jobs)
        return ev.wait(timeout)
    finally:
        for j in jobs:
            j._unwatch(ev)


def wait_all(jobs, timeout: float) -> bool:
    """Block until every one of ``jobs`` has ended, at most ``timeout`` s in all; True if they have."""
    t_end = time.monotonic() + timeout
    for j in jobs:
        if not j.done_event.wait(max(0.0, t_end - time.monotonic())):
            return False
    return True
