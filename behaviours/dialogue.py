"""The dialogue's small leaves: conditions the recovery branches start with, telling the person,
giving an object up, and the per-object bookkeeping under the session's repeat."""

from __future__ import annotations

from py_trees.common import Status

from gazeteach.failures import Reason

from .common import PHASES, Leaf, save_progress


class FailureIs(Leaf):
    """Condition: SUCCESS when the last failure (/teach/failure) is one this branch handles: its
    reason is in ``reasons``, or (``retryable=True``) it is retryable and not in ``unless``.

    Reads: /teach/failure."""

    READS = ("/teach/failure",)

    def __init__(self, name: str, reasons=(), retryable: bool = False, unless=()):
        super().__init__(name)
        # Reason(...) refuses a string that is no reason: a typo fails when the tree is built
        self.reasons, self.unless = {Reason(r) for r in reasons}, {Reason(r) for r in unless}
        self.retryable = retryable

    def update(self):
        f = self.get("/teach/failure") or {}
        r = f.get("reason")
        ok = r in self.reasons or (self.retryable and f.get("retryable") and r not in self.unless)
        self.feedback_message = f"last failure: {r}"
        return Status.SUCCESS if ok else Status.FAILURE


class Tell(Leaf):
    """Say one thing to the person: ``message``, where ``{failure}`` is the last failure's message.

    Reads: /teach/failure."""

    READS = ("/teach/failure",)

    def __init__(self, name: str, message: str, level: str = "warning"):
        super().__init__(name)
        self.message, self.level = message, level

    def update(self):
        f = self.get("/teach/failure") or {}
        text = self.message.format(failure=f.get("message", "").rstrip("."))
        self.backend.teacher.tell(text, level=self.level)
        self.feedback_message = text[:80]
        return Status.SUCCESS


class GiveUpObject(Leaf):
    """The object cannot be taught: tell the person why (the last failure), keep it in the record.
    SUCCESS: the session goes on to the next object.

    Reads: /teach/failure. Writes: /teach/record."""

    READS = ("/teach/failure",)
    WRITES = ("/teach/record",)

    def update(self):
        f = dict(
            self.get("/teach/failure")
            or {"phase": "?", "reason": Reason.UNKNOWN, "message": "it failed", "retryable": False}
        )
        rec = self.record()
        if rec is not None:
            rec["failure"] = f
        self.backend.teacher.tell(f"{f.get('phase')}: {f.get('message')}. I stop teaching this object.", level="error")
        self.feedback_message = f"{f.get('phase')}: {f.get('reason')}"
        return Status.SUCCESS


def new_record(index: int) -> dict:
    return {
        "index": index,
        "phases": {p: "NOT_RUN" for p in PHASES},
        "attempts": {},
        "class": None,
        "frames": 0,
        "failure": None,
    }


class BeginObject(Leaf):
    """A new dialogue: a fresh record for object len(/session/results), the dialogue's keys
    cleared, the person asked to look.

    Reads: /session/results. Writes: /teach/record, /teach/class_name, /teach/estimate, /teach/rejected,
    /teach/answer, /teach/plan, /teach/object_dir, /teach/fixations, /teach/gaze_points."""

    READS = ("/session/results",)
    WRITES = (
        "/teach/record",
        "/teach/class_name",
        "/teach/estimate",
        "/teach/rejected",
        "/teach/answer",
        "/teach/plan",
        "/teach/object_dir",
        "/teach/fixations",
        "/teach/gaze_points",
    )

    def update(self):
        index = len(self.get("/session/results") or [])
        rec = new_record(index)
        self.bb.set("/teach/record", rec)
        for k in (
            "/teach/class_name",
            "/teach/estimate",
            "/teach/answer",
            "/teach/plan",
            "/teach/object_dir",
            "/teach/failure",
        ):
            self.bb.set(k, None)
        self.bb.set("/teach/rejected", [])
        self.bb.set("/teach/fixations", [])
        self.bb.set("/teach/gaze_points", None)
        save_progress(self.get("/session/store"), self.get("/session/results") or [], rec)
        self.backend.teacher.begin_object(index)
        self.feedback_message = f"object {index + 1}"
        return Status.SUCCESS


class FinishObject(Leaf):
    """The dialogue's outcome into /session/results (its one writer): FAILURE when it was given
    up, else SUCCESS; progress.json saved.

    Reads: /teach/record, /teach/class_name. Writes: /session/results."""

    READS = ("/teach/record", "/teach/class_name")
    WRITES = ("/session/results",)

    def update(self):
        rec = self.get("/teach/record")
        rec["outcome"] = "FAILURE" if rec.get("failure") else "SUCCESS"
        rec["class"] = self.get("/teach/class_name")
        results = list(self.get("/session/results") or []) + [rec]
        self.bb.set("/session/results", results)
        save_progress(self.get("/session/store"), results)
        self.feedback_message = f"object {rec['index'] + 1}: {rec['outcome']}"
        return Status.SUCCESS


class OneMoreObject(Leaf):
    """Condition: does the person want to teach one more object? (Teacher.more_objects)"""

    def update(self):
        more = self.backend.teacher.more_objects()
        self.feedback_message = "yes" if more else "no more objects"
        return Status.SUCCESS if more else Status.FAILURE


class SessionFinished(Leaf):
    """Condition: a resumed session with nothing left to teach. It asks the person, through the
    teacher port of this tick (the console's when the operator teaches from the page), whether
    there is one more object after the ones already finished; a fresh session is never finished.

    Reads: /session/resume, /session/results."""

    READS = ("/session/resume", "/session/results")

    def update(self):
        resume = self.get("/session/resume")
        done = len(self.get("/session/results") or [])
        if not resume or not done:
            return Status.FAILURE
        if self.backend.teacher.more_objects():
            self.feedback_message = f"{done} object(s) done, one more to teach"
            return Status.FAILURE
        self.feedback_message = f"{done} object(s) done, no more to teach"
        return Status.SUCCESS
