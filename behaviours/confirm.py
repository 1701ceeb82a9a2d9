"""The box question: Await Confirm waits for the person's answer to the shown box (the tree's
timeout decides how long), Show Box Again asks once more, Box Confirmed? turns a rejection into
the failure the re-gaze branch handles."""

from py_trees.common import Status

from gazeteach.failures import Reason

from .common import Leaf


class AwaitConfirm(Leaf):
    """RUNNING until the person answers; then SUCCESS with /teach/answer True (confirmed) or False
    (rejected: the box joins /teach/rejected, which the next Segment excludes).

    Reads: /teach/estimate, /teach/rejected. Writes: /teach/answer, /teach/rejected."""

    READS = ("/teach/estimate", "/teach/rejected")
    WRITES = ("/teach/answer", "/teach/rejected")
    PHASE = "Await Confirm"

    def on_initialise(self):
        self.bb.set("/teach/answer", None)

    def update(self):
        ans = self.backend.teacher.confirmation()
        if ans is None:
            self.feedback_message = f"waiting for confirm ({self.elapsed():.0f} s)"
            return Status.RUNNING
        self.bb.set("/teach/answer", bool(ans))
        if not ans:
            self.bb.set("/teach/rejected", list(self.get("/teach/rejected") or []) + [self.get("/teach/estimate")])
        self.feedback_message = "confirmed" if ans else "rejected"
        return Status.SUCCESS


class ShowBoxAgain(Leaf):
    """Ask again: the same box shown once more, with a word to the person.

    Reads: /teach/estimate."""

    READS = ("/teach/estimate",)

    def update(self):
        self.backend.teacher.tell("I did not get an answer: is this the object? Confirm or reject the box", "prompt")
        self.backend.teacher.show_box(self.get("/teach/estimate"))
        return Status.SUCCESS


class BoxConfirmed(Leaf):
    """Condition: SUCCESS when the person confirmed the box; a rejection fails (retryable, reason
    ``rejected``) so the tree re-gazes.

    Reads: /teach/answer, /teach/rejected."""

    READS = ("/teach/answer", "/teach/rejected")

    def update(self):
        if self.get("/teach/answer") is True:
            self.feedback_message = "confirmed"
            return Status.SUCCESS
        n = len(self.get("/teach/rejected") or [])
        return self.fail(Reason.REJECTED, f"you rejected the box ({n} so far); I will not show it again")
