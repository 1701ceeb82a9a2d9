"""Shared leaf machinery: blackboard access, failure reporting, workers, the re-gaze and
per-object decorators.

Blackboard keys (absolute):
  /config/backend   "sim" | "ros"            /config/session  SessionConfig
  /backend          the backend object (ports: clock, calibration, gaze, body_camera,
                    wrist_camera, arm, teacher)
  /session/store    gazeteach.storage.Session      /session/index   current object (0-based)
  /session/results  list of per-object result dicts (phases, class, frames, failure, ...)
  /session/taught   list of taught objects (class, dir) for training
  /teach/*          the current dialogue: calibration, gaze_frame, fixations, estimate,
                    class_name, plan, object_dir, frames, labels, failure
  /detector/*       result (metrics), model_path
"""
from __future__ import annotations

import py_trees
from py_trees.common import Access, Status

from gazeteach.worker import Job

PHASES = ["Await Calibration", "Track Gaze", "Segment", "Await Confirm", "Get Class", "Plan Arc", "Record",
          "Label", "Train"]


class Leaf(py_trees.behaviour.Behaviour):
    """Base leaf. Subclasses list their blackboard keys in READS / WRITES (absolute keys)."""

    READS: tuple = ()
    WRITES: tuple = ()

    def __init__(self, name: str):
        super().__init__(name=name)
        self.bb = self.attach_blackboard_client(name=name)
        for k in ("/backend", "/config/session", "/session/results", "/session/index", *self.READS):
            self.bb.register_key(k, access=Access.READ)
        if "/session/store" not in self.READS:
            self.bb.register_key("/session/store", access=Access.READ)
        for k in ("/teach/failure", *self.WRITES):
            self.bb.register_key(k, access=Access.WRITE)
        self.t0 = 0.0

    # ports and config
    @property
    def backend(self):
        return self.bb.get("/backend")

    @property
    def cfg(self):
        return self.bb.get("/config/session")

    def now(self) -> float:
        return self.backend.clock.now()

    def elapsed(self) -> float:
        return self.now() - self.t0

    def get(self, key, default=None):
        return self.bb.get(key) if self.bb.exists(key) else default

    def fail(self, reason: str, message: str, retryable: bool = False) -> Status:
        """Tell the person, record why, return FAILURE (never raise out of a tick)."""
        self.bb.set("/teach/failure", {"phase": self.name, "reason": reason, "message": message,
                                       "retryable": retryable, "t": self.now()})
        self.feedback_message = f"{reason}: {message}"
        self.logger.info(self.feedback_message)
        try:
            self.backend.teacher.tell(f"{self.name}: {message}", level="warning" if retryable else "error")
        except Exception:
            pass
        return Status.FAILURE

    def _record_phase(self, status: Status):
        res = self.get("/session/results")
        idx = self.get("/session/index")
        if res is None or idx is None or idx >= len(res):
            return
        phases = res[idx]["phases"]
        phases[self.name] = "HALTED" if status == Status.INVALID else status.name
        res[idx]["attempts"][self.name] = res[idx]["attempts"].get(self.name, 0) + (status != Status.INVALID)
        save_progress(self.get("/session/store"), idx, res)

    def terminate(self, new_status: Status):
        if new_status in (Status.SUCCESS, Status.FAILURE) or (new_status == Status.INVALID and self.status == Status.RUNNING):
            self._record_phase(new_status)
        self.on_terminate(new_status)

    def on_terminate(self, new_status: Status):
        pass

    def initialise(self):
        self.t0 = self.now()
        self.feedback_message = ""
        self.on_initialise()

    def on_initialise(self):
        pass


class WorkerLeaf(Leaf):
    """A leaf whose work runs in a Job: RUNNING until it finishes, cancelled when halted."""

    def __init__(self, name: str):
        super().__init__(name)
        self.job: Job | None = None

    def start_job(self, fn, *args, **kwargs) -> Job:
        self.job = Job(self.name, fn, *args, **kwargs).start()
        return self.job

    def on_terminate(self, new_status: Status):
        if self.job is not None and not self.job.done:
            self.job.cancel(wait=10.0)
            self.feedback_message = "cancelled"
        self.job = None


class Regaze(py_trees.decorators.Decorator):
    """Re-runs the gaze-segment-confirm child after a *retryable* failure (a rejected box, no
    fixations, gaze on the table), up to ``attempts`` times; any other failure passes through."""

    def __init__(self, name: str, child, attempts: int):
        super().__init__(name=name, child=child)
        self.attempts = attempts
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key("/teach/failure", access=Access.READ)
        self.count = 0

    def initialise(self):
        self.count = 0

    def update(self):
        s = self.decorated.status
        if s != Status.FAILURE:
            return s
        f = self.bb.get("/teach/failure") if self.bb.exists("/teach/failure") else None
        self.count += 1
        if f and f.get("retryable") and self.count < self.attempts:
            self.feedback_message = f"attempt {self.count + 1}/{self.attempts} after: {f['reason']}"
            self.decorated.stop(Status.INVALID)
            return Status.RUNNING
        self.feedback_message = f"gave up after {self.count} attempt(s)"
        return Status.FAILURE


def save_progress(store, index, results):
    """progress.json: the dialogues so far and each one's phases (the last may be running), written
    whenever a phase ends, for ``teach --resume``."""
    if store is None:
        return
    from gazeteach.storage import StorageError, atomic_write_json
    try:
        atomic_write_json(store.path("progress.json"), {"index": index, "results": results})
    except (StorageError, TypeError):
        pass          # a full disk: the session goes on; a resume starts from the last progress saved


class ForEachObject(py_trees.decorators.Decorator):
    """One teaching dialogue per object the person wants to teach. A failed dialogue is recorded
    and the session moves on; SUCCESS when the person has no more objects."""

    def __init__(self, name: str, child):
        super().__init__(name=name, child=child)
        self.bb = self.attach_blackboard_client(name=name)
        for k in ("/session/index", "/session/results", "/teach/failure"):
            self.bb.register_key(k, access=Access.WRITE)
        for k in ("/backend", "/session/store", "/session/resume"):
            self.bb.register_key(k, access=Access.READ)

    def _save(self):
        save_progress(self.bb.get("/session/store") if self.bb.exists("/session/store") else None,
                      self.bb.get("/session/index"), self.bb.get("/session/results"))

    def _begin(self, index: int):
        self.bb.set("/session/index", index)
        res = self.bb.get("/session/results") if self.bb.exists("/session/results") else []
        res.append({"index": index, "phases": {p: "NOT_RUN" for p in PHASES}, "attempts": {}, "class": None,
                    "frames": 0, "failure": None})
        self.bb.set("/session/results", res)
        self.bb.set("/teach/failure", None)
        self._save()
        self.bb.get("/backend").teacher.begin_object(index)

    def tick(self):
        """A resumed session whose objects were all done (the person wants no more) succeeds at once."""
        if self.status != Status.RUNNING:
            resume = self.bb.get("/session/resume") if self.bb.exists("/session/resume") else None
            if resume and resume.get("finished"):
                self.bb.set("/session/results", list(resume["results"]))
                self.status, self.feedback_message = Status.SUCCESS, f"{len(resume['results'])} object(s) done"
                yield self
                return
        yield from super().tick()

    def initialise(self):
        """A fresh session starts at object 0; a resumed one after its last finished dialogue."""
        resume = self.bb.get("/session/resume") if self.bb.exists("/session/resume") else None
        done = list(resume["results"]) if resume else []
        self.bb.set("/session/results", done)
        self._begin(len(done))

    def update(self):
        s = self.decorated.status
        if s not in (Status.SUCCESS, Status.FAILURE):
            return Status.RUNNING
        idx = self.bb.get("/session/index")
        res = self.bb.get("/session/results")
        res[idx]["outcome"] = s.name
        if s == Status.FAILURE:
            res[idx]["failure"] = self.bb.get("/teach/failure")
        self._save()
        teacher = self.bb.get("/backend").teacher
        if teacher.more_objects():
            self._begin(idx + 1)
            self.decorated.stop(Status.INVALID)
            self.feedback_message = f"object {idx + 2}"
            return Status.RUNNING
        self.feedback_message = f"{len(res)} object(s) done"
        return Status.SUCCESS
