"""Live dashboard and operator console (``gazeteach teach --dashboard``, ``gazeteach replay``)."""

from .server import Dashboard, TeacherTee, console_ports, load_history

__all__ = ["Dashboard", "TeacherTee", "console_ports", "load_history"]
