"""Await Confirm: the person confirms the shown box (SUCCESS) or rejects it (retryable FAILURE:
the tree goes back to Track Gaze). With 2D proposals (segment.method proposals) a rejected box
is followed by the next of /teach/candidates, so the person picks among the first few (IROS'20).
No answer within tree.confirm_timeout_s fails for good."""
from py_trees.common import Status

from .common import Leaf


class AwaitConfirm(Leaf):
    READS = ("/teach/candidates",)
    WRITES = ("/teach/estimate", "/teach/candidates")

    def update(self):
        ans = self.backend.teacher.confirmation()
        if ans is True:
            self.feedback_message = "confirmed"
            return Status.SUCCESS
        nxt = self.get("/teach/candidates") or []
        if ans is False and nxt:
            est, rest = nxt[0], nxt[1:]
            self.bb.set("/teach/estimate", est)
            self.bb.set("/teach/candidates", rest)
            self.backend.teacher.tell(f"showing the next box ({len(rest)} more after it)")
            self.backend.teacher.show_box(est)
            self.t0 = self.now()               # the person gets the full time for each box
            self.feedback_message = "rejected; next box shown"
            return Status.RUNNING
        if ans is False:
            return self.fail("rejected", "you rejected the box; look at the object again", retryable=True)
        t = self.cfg.tree.confirm_timeout_s
        if self.elapsed() > t:
            return self.fail("confirm_timeout", f"no confirmation within {t:.0f} s; stopped teaching this object")
        self.feedback_message = f"waiting for confirm ({self.elapsed():.0f}/{t:.0f} s)"
        return Status.RUNNING
