"""Await Confirm: the person confirms the shown box (SUCCESS) or rejects it (retryable FAILURE:
the tree goes back to Track Gaze). No answer within tree.confirm_timeout_s fails for good."""
from py_trees.common import Status

from .common import Leaf


class AwaitConfirm(Leaf):
    def update(self):
        ans = self.backend.teacher.confirmation()
        if ans is True:
            self.feedback_message = "confirmed"
            return Status.SUCCESS
        if ans is False:
            return self.fail("rejected", "you rejected the box; look at the object again", retryable=True)
        t = self.cfg.tree.confirm_timeout_s
        if self.elapsed() > t:
            return self.fail("confirm_timeout", f"no confirmation within {t:.0f} s; stopped teaching this object")
        self.feedback_message = f"waiting for confirm ({self.elapsed():.0f}/{t:.0f} s)"
        return Status.RUNNING
