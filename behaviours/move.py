"""The move-it-closer branch: ask the person to bring the object nearer the robot, wait until
they say it is done (the tree's timeout decides how long)."""

from py_trees.common import Status

from gazeteach.keys import TEACH_CLASS_NAME, TEACH_FAILURE

from .common import Leaf
from .prompts import say


class AskToMoveCloser(Leaf):
    """Ask the person to move the object closer (Teacher.request_move), saying how much of the
    way around it the arm reaches now.

    Reads: /teach/failure, /teach/class_name."""

    READS = (TEACH_FAILURE, TEACH_CLASS_NAME)

    def update(self):
        f = self.get(TEACH_FAILURE) or {}
        name = self.get(TEACH_CLASS_NAME) or "object"
        self.backend.teacher.request_move(say("move_closer", name=name, why=f.get("message", "out of reach")))
        return Status.SUCCESS


class AwaitMoved(Leaf):
    """RUNNING until the person says the object is moved (Teacher.moved), then SUCCESS."""

    def update(self):
        if self.backend.teacher.moved():
            self.feedback_message = "moved"
            return Status.SUCCESS
        self.feedback_message = f"waiting for the object to be moved ({self.elapsed():.0f} s)"
        return Status.RUNNING
