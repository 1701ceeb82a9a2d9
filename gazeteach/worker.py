"""Work slower than a tick, off the tick thread, cancellable (ARCHITECTURE.md "Time and threads")."""

from __future__ import annotations

import threading
import traceback
from typing import Any, Callable


class Cancelled(Exception):
    """Raised inside a job when its cancel event is set (via ``Job.check``)."""


class Job:
    """Runs ``fn(job, *args)`` on a daemon thread. ``fn`` calls ``job.check()`` between steps so a
    halted leaf stops it, and may report ``job.progress`` (0..1) and ``job.status`` (text)."""

    _active: set = set()
    _active_lock = threading.Lock()

    def __init__(self, name: str, fn: Callable[..., Any], *args, **kwargs):
        self.name = name
        self._fn, self._args, self._kwargs = fn, args, kwargs
        self.cancel_event = threading.Event()
        self.done_event = threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None
        self.error_text: str | None = None
        self.progress = 0.0
        self.status = ""
        self._thread = threading.Thread(target=self._run, name=f"job:{name}", daemon=True)

    @classmethod
    def active_count(cls) -> int:
        return len(cls._active)

    @classmethod
    def wait_any(cls, timeout: float) -> None:
        """Block up to ``timeout`` s or until one running job finishes (the tick loop's idle wait)."""
        with cls._active_lock:
            jobs = list(cls._active)
        if jobs:
            jobs[0].done_event.wait(timeout)

    @classmethod
    def wait_all(cls, timeout: float) -> bool:
        """Block until no job runs, at most ``timeout`` s (the tick loop's lockstep); True if none does."""
        with cls._active_lock:
            jobs = list(cls._active)
        for j in jobs:
            j.done_event.wait(timeout)
        return cls.active_count() == 0

    def start(self) -> "Job":
        with Job._active_lock:
            Job._active.add(self)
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
            with Job._active_lock:
                Job._active.discard(self)
            self.done_event.set()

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
