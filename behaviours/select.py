"""The IROS'23 opening (tree.dialogue iros23): the robot asks the person to say "select" while
looking at the object; Await Select waits for it (the tree's timeout decides how long). The
observation window that follows is Track Gaze's, with its countdown."""

from py_trees.common import Status

from .common import Leaf
from .prompts import say


class AskToSelect(Leaf):
    """Ask for "select" (Teacher.request_select), saying how long the observation will be."""

    def update(self):
        self.backend.teacher.request_select(say("select", s=self.cfg.gaze.observation_s))
        return Status.SUCCESS


class AwaitSelect(Leaf):
    """RUNNING until the person says "select" (Teacher.selected), then SUCCESS."""

    def update(self):
        if self.backend.teacher.selected():
            self.feedback_message = "selected"
            return Status.SUCCESS
        self.feedback_message = f'waiting for "select" ({self.elapsed():.0f} s)'
        return Status.RUNNING
