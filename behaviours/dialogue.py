"""The dialogue's small leaves: conditions the recovery branches start with, telling the person,
giving an object up, and the per-object bookkeeping under the session's repeat."""

from __future__ import annotations

from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import (
    DIALOGUE,
    DIALOGUE_START,
    SESSION_RESULTS,
    SESSION_RESUME,
    SESSION_STORE,
    TEACH_CLASS_NAME,
    TEACH_FAILURE,
    TEACH_RECORD,
)

from .common import PHASES, Leaf, save_progress
from .prompts import prompt, say


class FailureIs(Leaf):
    """Condition: SUCCESS when the last failure (/teach/failure) is one this branch handles: its
    reason is in ``reasons``, or (``retryable=True``) it is retryable and not in ``unless``.

    Reads: /teach/failure."""

    READS = (TEACH_FAILURE,)

    def __init__(self, name: str, reasons=(), retryable: bool = False, unless=()):
        super().__init__(name)
        # Reason(...) refuses a string that is no reason: a typo fails when the tree is built
        self.reasons, self.unless = {Reason(r) for r in reasons}, {Reason(r) for r in unless}
        self.retryable = retryable

    def update(self):
        f = self.get(TEACH_FAILURE) or {}
        r = f.get("reason")
        ok = r in self.reasons or (self.retryable and f.get("retryable") and r not in self.unless)
        self.feedback_message = f"last failure: {r}"
        return Status.SUCCESS if ok else Status.FAILURE


class Tell(Leaf):
    """Say one thing to the person: the prompt ``key`` (behaviours/prompts.py), where ``{failure}``
    is the last failure's message. An unknown key fails when the tree is built.

    Reads: /teach/failure."""

    READS = (TEACH_FAILURE,)

    def __init__(self, name: str, key: str, level: str = "warning"):
        super().__init__(name)
        self.key, self.message, self.level = key, prompt(key), level

    def update(self):
        f = self.get(TEACH_FAILURE) or {}
        text = say(self.key, failure=f.get("message", "").rstrip("."))
        self.backend.teacher.tell(text, level=self.level)
        self.feedback_message = text[:80]
        return Status.SUCCESS


class GiveUpObject(Leaf):
    """The object cannot be taught: tell the person why (the last failure), keep it in the record.
    SUCCESS: the session goes on to the next object.

    Reads: /teach/failure. Writes: /teach/record."""

    READS = (TEACH_FAILURE,)
    WRITES = (TEACH_RECORD,)

    def update(self):
        f = dict(
            self.get(TEACH_FAILURE)
            or {"phase": "?", "reason": Reason.UNKNOWN, "message": "it failed", "retryable": False}
        )
        self.update_record(failure=f)
        self.backend.teacher.tell(say("give_up", phase=f.get("phase"), message=f.get("message")), level="error")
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
    """A new dialogue: a fresh record for object len(/session/results), every other key of the
    dialogue (gazeteach.keys.DIALOGUE) cleared, the person asked to look.

    Reads: /session/results. Writes: /teach/record, /teach/failure, /teach/calibration,
    /teach/gaze_frame, /teach/gaze_live, /teach/headset_view, /teach/fixations, /teach/gaze_points,
    /teach/estimate, /teach/rejected, /teach/answer, /teach/raw_name, /teach/class_name, /teach/plan,
    /teach/object_dir, /teach/frames, /teach/last_view, /teach/labels."""

    READS = (SESSION_RESULTS,)
    WRITES = (TEACH_RECORD,) + DIALOGUE

    def update(self):
        index = len(self.get(SESSION_RESULTS) or [])
        rec = new_record(index)
        self.bb.set(TEACH_RECORD, rec)
        for k in DIALOGUE:
            start = DIALOGUE_START.get(k)
            self.bb.set(k, list(start) if start is not None else None)
        save_progress(self.get(SESSION_STORE), self.get(SESSION_RESULTS) or [], rec)
        self.backend.teacher.begin_object(index)
        self.feedback_message = f"object {index + 1}"
        return Status.SUCCESS


class FinishObject(Leaf):
    """The dialogue's outcome into /session/results (its one writer): FAILURE when it was given
    up, else SUCCESS; progress.json saved.

    Reads: /teach/record, /teach/class_name. Writes: /session/results."""

    READS = (TEACH_RECORD, TEACH_CLASS_NAME)
    WRITES = (SESSION_RESULTS,)

    def update(self):
        rec = dict(self.get(TEACH_RECORD))  # the finished record goes to the results, a new value
        rec["outcome"] = "FAILURE" if rec.get("failure") else "SUCCESS"
        rec["class"] = self.get(TEACH_CLASS_NAME)
        results = list(self.get(SESSION_RESULTS) or []) + [rec]
        self.bb.set(SESSION_RESULTS, results)
        save_progress(self.get(SESSION_STORE), results)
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

    READS = (SESSION_RESUME, SESSION_RESULTS)

    def update(self):
        resume = self.get(SESSION_RESUME)
        done = len(self.get(SESSION_RESULTS) or [])
        if not resume or not done:
            return Status.FAILURE
        if self.backend.teacher.more_objects():
            self.feedback_message = f"{done} object(s) done, one more to teach"
            return Status.FAILURE
        self.feedback_message = f"{done} object(s) done, no more to teach"
        return Status.SUCCESS
