"""Shared leaf machinery: blackboard access, failures, the dialogue's record, and one worker template.

Blackboard keys (absolute):
  /config/backend   "sim" | "ros"            /config/session  SessionConfig
  /backend          the backend (gazeteach.ports.Backend: ports clock, calibration, gaze,
                    body_camera, wrist_camera, arm, teacher; optional capabilities by name)
  /session/store    gazeteach.storage.Session
  /session/results  the finished dialogues (one writer: Finish Object)
  /session/resume   what a resumed session starts from (app.session.resume_state)
  /teach/record     the running dialogue's record: index, phases, attempts, class, frames, ...
  /teach/failure    why the last thing failed: phase, reason (gazeteach.failures.Reason), message, retryable
  /teach/*          the current dialogue: calibration, gaze_frame, fixations, estimate, answer,
                    rejected, raw_name, class_name, plan, object_dir, frames, labels
  /detector/*       result (metrics), model_path, progress

Every leaf reads /backend, /config/session and /session/store and may write /teach/failure
(``COMMON_READS`` / ``COMMON_WRITES``); its docstring lists the other keys it uses on lines
``Reads: ...`` and ``Writes: ...`` (a test checks them against what it registers).
"""

from __future__ import annotations

import time

import py_trees
from py_trees.common import Access, Status

from gazeteach.failures import Reason, TeachingError
from gazeteach.keys import BACKEND, CONFIG_SESSION, SESSION_RESULTS, SESSION_STORE, TEACH_FAILURE, TEACH_RECORD
from gazeteach.ports import check_backend
from gazeteach.worker import Cancelled, Job

PHASES = [
    "Await Calibration",
    "Track Gaze",
    "Segment",
    "Await Confirm",
    "Get Class",
    "Plan Arc",
    "Record",
    "Label",
    "Train",
]
COMMON_READS = (BACKEND, CONFIG_SESSION, SESSION_STORE)
COMMON_WRITES = (TEACH_FAILURE,)
MERGED = ("phases", "attempts", "wall_s")  # the record's per-phase tables (Leaf.update_record)
PHASE_KEYS = (TEACH_RECORD, SESSION_RESULTS)  # what a leaf with a PHASE also uses (write, read)


class Leaf(py_trees.behaviour.Behaviour):
    """Base leaf. Subclasses list their blackboard keys in READS / WRITES (absolute keys). A leaf
    with a ``PHASE`` (one of PHASES) counts its ends into the dialogue's record (phases, attempts)."""

    READS: tuple = ()
    WRITES: tuple = ()
    PHASE: str | None = None

    def __init__(self, name: str):
        super().__init__(name=name)
        self.bb = self.attach_blackboard_client(name=name)
        reads = set(COMMON_READS) | set(self.READS) | ({SESSION_RESULTS} if self.PHASE else set())
        writes = set(COMMON_WRITES) | set(self.WRITES) | ({TEACH_RECORD} if self.PHASE else set())
        for k in sorted(reads - writes):
            self.bb.register_key(k, access=Access.READ)
        for k in sorted(writes):
            self.bb.register_key(k, access=Access.WRITE)
        self.t0 = 0.0
        self._wall0 = time.monotonic()

    def setup(self, **kwargs):
        """At tree setup: the backend has every required port, and what this leaf needs of it
        (``check_backend``, then ``needs``), so a missing port fails here and not at a tick."""
        if self.bb.exists(BACKEND):
            check_backend(self.backend)
            self.needs(self.backend)

    def needs(self, backend) -> None:
        """Raise gazeteach.ports.BackendError when the settings need a capability the backend lacks."""

    # ports and config
    @property
    def backend(self):
        return self.bb.get(BACKEND)

    @property
    def cfg(self):
        return self.bb.get(CONFIG_SESSION)

    def now(self) -> float:
        return self.backend.clock.now()

    def elapsed(self) -> float:
        return self.now() - self.t0

    def get(self, key, default=None):
        return self.bb.get(key) if self.bb.exists(key) else default

    def fail(self, reason: Reason, message: str) -> Status:
        """Record why and return FAILURE (never raise out of a tick). The person is told by the
        branch that handles the failure (look again, recalibrate, give up), not here. Whether
        looking again can help is the reason's (gazeteach.failures.RETRYABLE)."""
        reason = Reason(reason)
        self.bb.set(
            TEACH_FAILURE,
            {"phase": self.name, "reason": reason, "message": message, "retryable": reason.retryable, "t": self.now()},
        )
        self.feedback_message = f"{reason}: {message}"
        self.logger.info(self.feedback_message)
        return Status.FAILURE

    def record(self) -> dict | None:
        """The running dialogue's record, to read (a leaf changes it with ``update_record``)."""
        return self.get(TEACH_RECORD)

    def update_record(self, **fields) -> dict | None:
        """Write a new /teach/record with ``fields`` changed; the per-phase tables (``MERGED``)
        are merged into copies of the old ones, every other field replaced. Never changed in place:
        the new value goes through the blackboard, so py_trees' activity stream and the dashboard
        see which leaf changed it."""
        old = self.record()
        if old is None:
            return None
        rec = dict(old)
        for k, v in fields.items():
            rec[k] = {**(old.get(k) or {}), **v} if k in MERGED else v
        self.bb.set(TEACH_RECORD, rec)
        return rec

    def _record_phase(self, status: Status):
        rec = self.record()
        if rec is None:
            return
        wall = rec.get("wall_s") or {}  # wall-clock seconds the phase ran (report.json's phase shares)
        rec = self.update_record(
            phases={self.PHASE: "HALTED" if status == Status.INVALID else status.name},
            attempts={self.PHASE: rec["attempts"].get(self.PHASE, 0) + (status != Status.INVALID)},
            wall_s={self.PHASE: round(wall.get(self.PHASE, 0.0) + time.monotonic() - self._wall0, 3)},
        )
        save_progress(self.get(SESSION_STORE), self.get(SESSION_RESULTS) or [], rec)

    def terminate(self, new_status: Status):
        if self.PHASE and (
            new_status in (Status.SUCCESS, Status.FAILURE)
            or (new_status == Status.INVALID and self.status == Status.RUNNING)
        ):
            self._record_phase(new_status)
        self.on_terminate(new_status)

    def on_terminate(self, new_status: Status):
        pass

    def initialise(self):
        self.t0 = self.now()
        self._wall0 = time.monotonic()
        self.feedback_message = ""
        self.on_initialise()

    def on_initialise(self):
        pass


class WorkerLeaf(Leaf):
    """The one worker template (Nav2's BtActionNode: on_success / on_aborted / on_cancelled).

    ``start()`` starts the work with ``start_job(fn, *args)`` (``fn(job, *args)`` runs off the tick
    thread and calls ``job.check()`` between steps) or returns a Status to end at once (a missing
    input). Then the leaf is RUNNING (``running(job)`` may set feedback) until the job ends:
    ``on_success(result)`` or ``on_error(job)`` decides the status. Halting the leaf cancels the
    job without waiting for it (the tick is never held up; the job stops at its next check) and
    calls ``on_cancelled()``; the leaf's next start waits (RUNNING) until that job has stopped, so
    two jobs of one leaf never run at once (two Trainings in one model directory)."""

    ERROR_REASON = Reason.WORKER_ERROR

    def __init__(self, name: str):
        super().__init__(name)
        self.job: Job | None = None
        self._early: Status | None = None
        self._job_t = None
        self._stopping: Job | None = None  # a cancelled job that has not stopped yet
        self._deferred = False  # start() waits for it: two jobs of one leaf never run at once

    def start_job(self, fn, *args, **kwargs) -> Job:
        self.job = Job(self.name, fn, *args, **kwargs).start()
        self._job_t = self.now()
        return self.job

    def on_initialise(self):
        self.job = None
        self._early = None
        self._deferred = self._stopping is not None and not self._stopping.done
        if not self._deferred:
            self._stopping = None
            self._early = self.start()

    def live(self):
        """While the world waits for the job: its feedback and progress, as a tick shows them."""
        if self.job is not None and not self.job.done:
            self.running(self.job)

    def lockstep_jobs(self, now: float) -> list:
        """The jobs the world waits for after a lockstep tick (TickLoop): this leaf's running one,
        and a cancelled one still stopping."""
        return [j for j in (self.job, self._stopping) if j is not None and not j.done]

    def start(self) -> Status | None:
        raise NotImplementedError

    def before_job(self) -> Status:
        """Ticks before the job is started (a leaf that first collects, like Track Gaze, starts
        its job from here)."""
        return self.fail(Reason.NOT_STARTED, f"{self.name} started no work")

    def running(self, job: Job) -> Status:
        if job.progress:
            self.feedback_message = f"{100 * job.progress:.0f} %"
        return Status.RUNNING

    def on_success(self, result) -> Status:
        return Status.SUCCESS

    def on_error(self, job: Job) -> Status:
        if isinstance(job.error, TeachingError):  # the library says why; the reason, whether looking again helps
            return self.fail(job.error.reason, str(job.error))
        return self.fail(self.ERROR_REASON, f"{self.name} failed: {job.error_text}")

    def on_cancelled(self):
        pass

    def update(self):
        if self._deferred:
            if not self._stopping.done:
                self.feedback_message = "waiting for the cancelled work to stop"
                return Status.RUNNING
            self._deferred, self._stopping = False, None
            self._early = self.start()
        if self._early is not None:
            return self._early
        if self.job is None:
            return self.before_job()
        # a job is read no earlier than the tick after the one that started it, however fast it is,
        # so how many ticks a phase takes does not depend on the machine (see TickLoop's lockstep)
        if not self.job.done or self.now() == self._job_t:
            return self.running(self.job)
        job, self.job = self.job, None
        if isinstance(job.error, Cancelled):
            return self.fail(Reason.CANCELLED, f"{self.name} was cancelled")
        if job.error is not None:
            return self.on_error(job)
        return self.on_success(job.result)

    def on_terminate(self, new_status: Status):
        if self.job is not None and not self.job.done:
            self.job.cancel(wait=None)  # never blocks the tick: the job stops at its next check
            self._stopping = self.job  # and the next start waits for it (Train's model directory)
            self.feedback_message = "cancelled"
            self.on_cancelled()
        self.job = None
        self._deferred = False


def save_progress(store, results, record=None):
    """progress.json: the dialogues so far and the running one (its phases so far), written
    whenever a phase or a dialogue ends, for ``teach --resume``."""
    if store is None:
        return
    from gazeteach.storage import StorageError, atomic_write_json

    rows = list(results) + ([record] if record is not None else [])
    try:
        atomic_write_json(store.path("progress.json"), {"index": len(rows) - 1, "results": rows})
    except StorageError:
        pass  # a full disk: the session goes on; a resume starts from the last progress saved
    # (a record that is not JSON is a bug in the leaf that wrote it: its TypeError is not hidden)
