"""The name question: Ask Class Name prompts, Get Class waits for the answer (the tree's timeout
decides how long), Validate Name checks it (gazeteach.names) and explains what is wrong; the tree
asks again."""

from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import TEACH_CLASS_NAME, TEACH_RAW_NAME
from gazeteach.names import ClassNameError, validate_class_name

from .common import Leaf
from .prompts import say


class AskClassName(Leaf):
    """Prompt the person for the object's name (``again``: after a silence)."""

    def __init__(self, name: str, again: bool = False):
        super().__init__(name)
        self.again = again

    def update(self):
        self.backend.teacher.request_class_name(say("class_name_again" if self.again else "class_name"))
        return Status.SUCCESS


class GetClass(Leaf):
    """RUNNING until the person types or says a name; SUCCESS with it in /teach/raw_name.

    Writes: /teach/raw_name."""

    WRITES = (TEACH_RAW_NAME,)
    PHASE = "Get Class"

    def update(self):
        raw = self.backend.teacher.class_name()
        if raw is None:
            self.feedback_message = f"waiting for a class name ({self.elapsed():.0f} s)"
            return Status.RUNNING
        self.bb.set(TEACH_RAW_NAME, raw)
        self.feedback_message = f"heard {raw!r}"
        return Status.SUCCESS


class ValidateName(Leaf):
    """/teach/raw_name as a class name: SUCCESS into /teach/class_name, or FAILURE (reason
    ``invalid_class_name``) with what is wrong, for the tree to explain and ask again.

    Reads: /teach/raw_name. Writes: /teach/class_name."""

    READS = (TEACH_RAW_NAME,)
    WRITES = (TEACH_CLASS_NAME,)

    def update(self):
        raw = self.get(TEACH_RAW_NAME)
        try:
            name = validate_class_name(raw)
        except ClassNameError as e:
            return self.fail(Reason.INVALID_CLASS_NAME, str(e))
        self.bb.set(TEACH_CLASS_NAME, name)
        self.feedback_message = f"class {name!r}"
        return Status.SUCCESS


class NameKnown(Leaf):
    """Condition: the dialogue already has a valid class name (kept when the object is moved and
    located again).

    Reads: /teach/class_name."""

    READS = (TEACH_CLASS_NAME,)

    def update(self):
        name = self.get(TEACH_CLASS_NAME)
        self.feedback_message = f"{name!r}" if name else "not yet"
        return Status.SUCCESS if name else Status.FAILURE
