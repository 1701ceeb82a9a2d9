"""Live dashboard and operator console (``gazeteach teach --dashboard``, ``gazeteach replay``)."""
from .server import Dashboard, TeacherTee, attach_console, load_history

__all__ = ["Dashboard", "TeacherTee", "attach_console", "load_history"]
