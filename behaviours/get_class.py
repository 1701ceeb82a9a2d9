"""Get Class: ask for the object's name and validate it (gazeteach.names). An invalid name is
explained to the person and asked for again, up to tree.class_name_attempts. Writes
/teach/class_name."""
from py_trees.common import Status

from gazeteach.names import ClassNameError, validate_class_name

from .common import Leaf

PROMPT = "What is this object called?"


class GetClass(Leaf):
    WRITES = ("/teach/class_name",)

    def on_initialise(self):
        self.invalid = 0
        self.asked_at = self.now()
        self.backend.teacher.request_class_name(PROMPT)

    def update(self):
        cfg = self.cfg.tree
        raw = self.backend.teacher.class_name()
        if raw is None:
            if self.now() - self.asked_at > cfg.class_name_timeout_s:
                return self.fail("class_name_timeout", f"no class name within {cfg.class_name_timeout_s:.0f} s; "
                                 "stopped teaching this object")
            self.feedback_message = "waiting for a class name"
            return Status.RUNNING
        try:
            name = validate_class_name(raw)
        except ClassNameError as e:
            self.invalid += 1
            if self.invalid >= cfg.class_name_attempts:
                return self.fail("invalid_class_name", f"{e} (gave up after {self.invalid} names)")
            self.backend.teacher.tell(f"{e}", level="warning")
            self.backend.teacher.request_class_name(PROMPT)
            self.asked_at = self.now()
            self.feedback_message = f"invalid name {raw!r}, asked again"
            return Status.RUNNING
        self.bb.set("/teach/class_name", name)
        self.feedback_message = f"class {name!r}"
        return Status.SUCCESS
