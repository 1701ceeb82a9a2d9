"""What the dashboard shows of the blackboard, and where its page lives: shared by the server
(``server.py``) and its routes (``routes.py``), so that neither imports the other's module for it."""

from __future__ import annotations

import os

import numpy as np

STATIC = os.path.join(os.path.dirname(__file__), "static")


def _summary(v, depth=0):
    if v is None or isinstance(v, (bool, int, str)):
        return v if not isinstance(v, str) or len(v) < 120 else v[:117] + "..."
    if isinstance(v, float):
        return round(v, 4)
    if isinstance(v, np.ndarray):
        return f"array {v.dtype} {list(v.shape)}" if v.size > 6 else [round(float(x), 4) for x in v.ravel()]
    if isinstance(v, (list, tuple)):
        if depth or len(v) > 6:
            return f"{type(v).__name__} of {len(v)}"
        return [_summary(x, depth + 1) for x in v]
    if isinstance(v, dict):
        if depth:
            return f"dict of {len(v)}"
        return {str(k): _summary(x, depth + 1) for k, x in list(v.items())[:12]}
    name = type(v).__name__
    if hasattr(v, "__dataclass_fields__") and not depth:
        return {"type": name, **{k: _summary(getattr(v, k), 1) for k in list(v.__dataclass_fields__)[:8]}}
    return name


def blackboard_listing() -> list[dict]:
    from py_trees.blackboard import Blackboard

    storage = dict(Blackboard.storage)
    meta = dict(Blackboard.metadata)
    clients = dict(Blackboard.clients)
    out = []
    for k in sorted(storage):
        m = meta.get(k)
        writers = sorted({clients.get(u, "?") for u in (m.write if m else ())})
        out.append({"key": k, "value": _summary(storage[k]), "writers": writers})
    return out
