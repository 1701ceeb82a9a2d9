"""The box question: Await Confirm waits for the person's answer to the shown box (the tree's
timeout decides how long), Show Box Again asks once more, Box Confirmed? turns a rejection into
the failure the re-gaze branch handles."""

from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import TEACH_ANSWER, TEACH_ESTIMATE, TEACH_REJECTED

from .common import Leaf
from .prompts import say


class AwaitConfirm(Leaf):
    """RUNNING until the person answers; then SUCCESS with /teach/answer True (confirmed) or False
    (rejected: the box joins /teach/rejected, which the next Segment excludes).

    Reads: /teach/estimate, /teach/rejected. Writes: /teach/answer, /teach/rejected."""

    READS = (TEACH_ESTIMATE, TEACH_REJECTED)
    WRITES = (TEACH_ANSWER, TEACH_REJECTED)
    PHASE = "Await Confirm"

    def on_initialise(self):
        self.bb.set(TEACH_ANSWER, None)

    def update(self):
        ans = self.backend.teacher.confirmation()
        if ans is None:
            self.feedback_message = f"waiting for confirm ({self.elapsed():.0f} s)"
            return Status.RUNNING
        self.bb.set(TEACH_ANSWER, bool(ans))
        if not ans:
            self.bb.set(TEACH_REJECTED, list(self.get(TEACH_REJECTED) or []) + [self.get(TEACH_ESTIMATE)])
        self.feedback_message = "confirmed" if ans else "rejected"
        return Status.SUCCESS


class ShowBoxAgain(Leaf):
    """Ask again: the same box shown once more, with a word to the person.

    Reads: /teach/estimate."""

    READS = (TEACH_ESTIMATE,)

    def update(self):
        self.backend.teacher.tell(say("confirm_again"), "prompt")
        self.backend.teacher.show_box(self.get(TEACH_ESTIMATE))
        return Status.SUCCESS


class BoxConfirmed(Leaf):
    """Condition: SUCCESS when the person confirmed the box; a rejection fails (retryable, reason
    ``rejected``) so the tree re-gazes.

    Reads: /teach/answer, /teach/rejected."""

    READS = (TEACH_ANSWER, TEACH_REJECTED)

    def update(self):
        if self.get(TEACH_ANSWER) is True:
            self.feedback_message = "confirmed"
            return Status.SUCCESS
        n = len(self.get(TEACH_REJECTED) or [])
        return self.fail(Reason.REJECTED, f"you rejected the box ({n} so far); I will not show it again")
