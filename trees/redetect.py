"""The redetection tree: the person looks at an object, the robot names it with its trained
detector.

    [tree: redetect]
    Sequence "Redetect"
    ├─ Timeout "Calibration Timeout" ─ Await Calibration
    └─ Recovery "Until Named"
       ├─ Sequence "Look" ─ Track Gaze, Detect, Name
       └─ Sequence "Look Again" ─ Unclear?, Ask To Look Again
    [/tree]

Recovery "Until Named" looks again after a retryable failure; Detect runs the detector on the body
frame, Name picks the detection that holds the fixations (drawn by trees/drawing.py).
"""

from __future__ import annotations

import py_trees

from behaviours import FailureIs, Recovery, Tell
from behaviours.detect import Detect, Name
from gazeteach.config import SessionConfig

from .teach import await_calibration, track_gaze


def create_redetect_tree(cfg: SessionConfig) -> py_trees.behaviour.Behaviour:
    look = py_trees.composites.Sequence("Look", memory=True, children=[track_gaze(cfg), Detect("Detect"), Name("Name")])
    again = py_trees.composites.Sequence(
        "Look Again",
        memory=True,
        children=[
            FailureIs("Unclear?", retryable=True),
            Tell("Ask To Look Again", "look_again"),
        ],
    )
    return py_trees.composites.Sequence(
        "Redetect",
        memory=True,
        children=[
            await_calibration(cfg),
            Recovery("Until Named", look, again, retries=max(cfg.tree.gaze_attempts - 1, 0)),
        ],
    )
